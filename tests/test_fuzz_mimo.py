"""Fuzzing the MIMO controller API (issue 19) under AddressSanitizer and UndefinedBehaviorSanitizer.

Hypothesis draws sequences of ``<name>_step`` (y_meas[NY], y_ref[NY], each entry NaN, infinite, subnormal,
huge or ordinary), ``_set_compensation`` with any mode, ``_init``, ``_reset`` and ``_track`` (u_applied from
the y_ref entries). The sanitized harness (templates/fuzz_mimo_main.c.j2) runs every call on two states,
the second with the untracked references zeroed, and checks after every step: the same output bytes
(untracked references are not read), each u_l within its limits, the active index and the detected mask
in range, and every output finite whatever the inputs (the sensor-loss guard and the state check,
docs/method.md, "The MIMO C"); any sanitizer report aborts it.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmdesign.build import FLOAT_FLAGS, STRICT_FLAGS
from mmdesign.codegen import render
from mmdesign.codegen_mimo import context_mimo
from mmdesign.templating import environment

from .conftest import require_tool
from .test_codegen_mimo import GATED_DUO
from .test_mimo import DUO, duo

pytestmark = pytest.mark.slow  # fuzzes the compiled step

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]
STEP, SET_COMPENSATION, INIT, RESET, TRACK = range(5)
TRACK_FIRST = (("controller:\n  Q:", "controller:\n  tracked: [0]\n  Q:"),  # y_ref[1] is then not read
               ("reference: [[0, [0.5, 0.2]], [60, [0.8, 0.6], 10]]", "reference: [[0, 0.5], [60, 0.8, 10]]"))
CASES = {"duo_gated": (GATED_DUO,), "duo_tracked": (*TRACK_FIRST, GATED_DUO)}
EXTREMES = [0.0, -0.0, float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324, 1e9, -1e9, 3.4e38, 1e-38]


def spec_of(case: str):
    text = DUO
    for old, new in CASES[case]:
        text = text.replace(old, new, 1)
    from mmdesign.spec import parse_spec

    return parse_spec(text, "duo.yaml")


def harness_source(d, precision: str) -> str:
    ctx = context_mimo(d, precision)
    return environment().get_template("fuzz_mimo_main.c.j2").render(ctx)


def build_harness(d, precision: str, folder: Path, c_text: str | None = None, sanitize: bool = True) -> Path:
    require_tool("gcc")
    files = render(d, precision)
    name = d.spec.name
    if c_text is not None:
        files[f"{name}.c"] = c_text
    for fname, text in files.items():
        (folder / fname).write_text(text)
    (folder / "fuzz_main.c").write_text(harness_source(d, precision))
    extra = (FLOAT_FLAGS if precision == "float" else []) + (SANITIZE if sanitize else [])
    res = subprocess.run(["gcc", *STRICT_FLAGS, *extra, "fuzz_main.c", f"{name}.c", "-o", "fuzz", "-lm"],
                         cwd=folder, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return folder / "fuzz"


@pytest.fixture(scope="module")
def harnesses(tmp_path_factory):
    from mmdesign.pipeline import design

    out = {}
    for case in CASES:
        d = design(spec_of(case))
        for precision in ("double", "float"):
            out[(case, precision)] = (d, build_harness(d, precision, tmp_path_factory.mktemp(f"{case}-{precision}")))
    return out


def _run(exe: Path, records, precision: str, ftc: bool = True) -> subprocess.CompletedProcess:
    data = np.asarray(records, dtype=np.float32 if precision == "float" else np.float64).tobytes()
    return subprocess.run([str(exe), "1" if ftc else "0"], input=data, capture_output=True, timeout=60)


def values(scale: float) -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(min_value=-3 * scale, max_value=3 * scale))


def records(p: int, scale: float) -> st.SearchStrategy[list]:
    vec = st.lists(values(scale), min_size=p, max_size=p)
    calm = st.lists(st.floats(-2 * scale, 2 * scale), min_size=p, max_size=p)
    return st.one_of(
        st.tuples(st.just(STEP), vec, vec), st.tuples(st.just(STEP), calm, calm),
        st.tuples(st.just(SET_COMPENSATION), st.lists(st.integers(-3, 9).map(float), min_size=p, max_size=p),
                  st.just([0.0] * p)),
        st.tuples(st.just(INIT), st.just([0.0] * p), st.just([0.0] * p)),
        st.tuples(st.sampled_from([RESET, TRACK]), vec, vec), st.tuples(st.sampled_from([RESET, TRACK]), calm, calm),
    ).map(lambda r: [r[0], *r[1], *r[2]])


COMBOS = [(c, p) for c in CASES for p in ("double", "float")]


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c))
def test_fuzz_mimo_api_keeps_its_invariants(harnesses, combo):
    d, exe = harnesses[combo]
    precision = combo[1]

    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck),
              derandomize=bool(os.environ.get("CI")))
    @given(st.lists(records(d.mm.p, 1.0), min_size=1, max_size=300), st.booleans())
    def run(calls, ftc):
        with np.errstate(over="ignore"):
            res = _run(exe, np.array(calls, dtype=float), precision, ftc)
        assert res.returncode == 0, (res.stdout + res.stderr)[-2000:]
        assert res.stdout.startswith(b"ok ")

    run()


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c))
def test_long_calm_runs_stay_finite_and_within_limits(harnesses, combo):
    d, exe = harnesses[combo]
    rng = np.random.default_rng(7)
    calls = np.column_stack([np.zeros(5000), rng.uniform(-2, 2, (5000, 2 * d.mm.p))])
    for ftc in (True, False):
        res = _run(exe, calls, combo[1], ftc)
        assert res.returncode == 0 and res.stdout.strip() == b"ok 5000", (res.stdout + res.stderr)[-2000:]


@pytest.mark.parametrize("bug, calls", [
    ("untracked reference read", [[STEP, 0.1, 0.2, 0.3, 0.4]]),
    ("mode check", [[SET_COMPENSATION, 7.0, 0.0, 0.0, 0.0]]),
])
def test_fuzz_mimo_invariants_can_fail(tmp_path, bug, calls):
    """Each invariant catches its bug: a step that reads an untracked y_ref entry, a set_compensation
    that accepts any mode."""
    from mmdesign.pipeline import design

    d = design(spec_of("duo_tracked"))
    c = render(d)["duo.c"]
    mutated = {"untracked reference read": c.replace("s->ref_valid[0] = second[0];",
                                                     "s->ref_valid[0] = second[0] + second[1];"),
               "mode check": c.replace("        result = -1;\n", "        s->compensation = mode;\n")}[bug]
    assert mutated != c
    exe = build_harness(d, "double", tmp_path, mutated, sanitize=False)
    assert _run(exe, [[STEP, 0.1, 0.2, 0.3, 0.0]] * 3, "double").returncode == 0
    res = _run(exe, calls, "double")
    assert res.returncode == 2 and res.stdout.startswith(b"bad "), res.stdout
