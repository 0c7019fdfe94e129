"""Random specs from hypothesis through the whole pipeline (issue 5): each one either verifies
or is refused with a clean error (SpecError, DesignError); none ends in another exception or
in C that does not compile (BuildError). MIMO specs (issue 19) draw m, p, q in 1..3: each designs and
runs its Python reference and verifies its C, or is refused cleanly."""
from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmdesign.errors import DesignError, SpecError
from mmdesign.pipeline import generate
from mmdesign.reference import STATUS_INPUT_INVALID, controller_step, initial_state
from mmdesign.spec import parse_spec

from .conftest import SPECS, require_tool

number = st.one_of(st.floats(-2, 2), st.sampled_from([0.0, 1e-9, -1e-9, 1e6, 0.999, -1.0]))


def _matrix(draw, rows: int, cols: int) -> list:
    return [[draw(number) for _ in range(cols)] for _ in range(rows)]


@st.composite
def spec_texts(draw, mimo: bool = False) -> str:
    """A random spec; ``mimo``: m, p, q drawn in 1..3, not all 1 (smaller models, so that the MIMO LMIs
    stay fast)."""
    m = p = q = 1
    if mimo:  # q <= p mostly (q > p violates the rank condition (31): refused, drawn now and then)
        m, p = draw(st.tuples(st.integers(1, 3), st.integers(1, 3)).filter(lambda c: c != (1, 1)))
        q = draw(st.one_of(st.integers(1, p), st.integers(1, 3)))
    Nm = draw(st.integers(1, 3 if mimo else 4))
    models = []
    for _ in range(Nm):
        n = draw(st.integers(min(p, 3), 3)) if mimo else draw(st.integers(1, 4))  # n_i >= p_t, or no DC rank
        scale = draw(st.sampled_from([0.0, 0.5, 0.95, 1.2]))  # includes unstable and nilpotent models
        A = np.array(draw(st.lists(st.lists(number, min_size=n, max_size=n), min_size=n, max_size=n)))
        rho = max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12) if np.all(np.isfinite(A)) else 1.0
        A = (A * scale / rho).round(8)
        B = [[draw(number)] for _ in range(n)] if m == 1 else _matrix(draw, n, m)
        C = [[draw(number) for _ in range(n)]] if p == 1 else _matrix(draw, p, n)
        point = ""
        if mimo and draw(st.booleans()):  # an operating point with m inputs and p outputs
            u0 = [draw(st.floats(-1, 1)) for _ in range(m)]
            y0 = [draw(st.floats(-2, 2)) for _ in range(p)]
            point = f", operating_point: {{u: {u0 if m > 1 else u0[0]}, y: {y0 if p > 1 else y0[0]}}}"
        elif not mimo and draw(st.booleans()):  # a model at an operating point (issue 14)
            x_op = [draw(st.floats(-2, 2)) for _ in range(n)] if draw(st.booleans()) else None
            point = f", operating_point: {{u: {draw(st.floats(-1, 1))}, y: {draw(st.floats(-2, 2))}" + (
                f", x: {x_op}}}" if x_op is not None else "}")
        models.append(f"  - {{A: {A.tolist()}, B: {B}, C: {C}{point}}}")
    centers = sorted(set(draw(st.lists(st.floats(0, 1), min_size=Nm, max_size=Nm))))
    if mimo:  # distinct by construction
        centers = [i / Nm + draw(st.floats(0, 0.5 / Nm)) for i in range(Nm)]
    if m > 1:
        centers = [[c] + [draw(st.floats(0, 1)) for _ in range(m - 1)] for c in centers]
    sigma = draw(st.sampled_from([0.05, 0.3, 2.0]))
    F = draw(st.sampled_from([1.0, -2.0, 0.5]))
    if p > 1 or q > 1:  # the identity's first q columns (one fault per sensor), or random (maybe rank-deficient)
        F = _matrix(draw, p, q) if draw(st.integers(0, 3)) == 0 else np.eye(p, q).tolist()
    alpha = draw(st.sampled_from(["0.01", "0.2", "0.45"]))  # 'max' (a bisection) is tested elsewhere
    kind = draw(st.sampled_from(["", ", kind: pimo", ", kind: filtered", ", kind: filtered, fault_variation: 2.0"]))
    hyst = draw(st.sampled_from(["", ", hysteresis: 0.1, dwell: 3"]))
    crit = draw(st.sampled_from(["criterion: fictitious_reference, zeta: 1.0, beta: 1.0, delta: 0.2",
                                 "criterion: prediction, zeta: 1.0, beta: 1.0, delta: 0.2", "criterion: activation"]))
    crit += draw(st.sampled_from(["", ", transfer: none"]))
    x0 = [[0.1] * len(eval(mo.split("B: ")[1].split(", C:")[0])) for mo in models]  # noqa: S307 (own text)
    tracked = [0]
    if mimo:  # sometimes every output, which m < p refuses
        tracked = list(range(p)) if draw(st.integers(0, 3)) == 0 else list(range(min(m, p)))
    ref0, ref1 = ("0.1", "-0.1") if len(tracked) == 1 else (str([0.1] * len(tracked)), str([-0.1] * len(tracked)))
    magnitude = "0.05" if q == 1 else str([0.05] * q)
    limits = "u_min: -1.0, u_max: 1.0, u_initial: 0.0" if m == 1 else f"u_min: -1.0, u_max: {[1.0] * m}, u_initial: 0.0"
    sampling_time = draw(st.sampled_from([0.1, 1.0, 60.0]))
    if mimo:  # observer.kind other than uimo is refused for MIMO: drawn, not used
        kind, limits = "", f"{limits}, tracked: {tracked}"
    compensation = f"compensation: {draw(st.sampled_from(['always', 'off', 'gated']))}\n" if mimo else ""
    return f"""name: rnd
sampling_time: {sampling_time}
partial_models:
{chr(10).join(models)}
activation: {{variable: u, centers: {centers}, sigma: {sigma}}}
fault: {{F: {F}}}
observer: {{decay_rate: {alpha}{kind}}}
controller: {{Q: {{state: 1.0, integral: 0.1}}, R: 1.0, {limits}}}
supervisor: {{{crit}{hyst}}}
{compensation}scenarios:
  - {{name: run, steps: 120, reference: [[0, {ref0}], [60, {ref1}]], fault: {{shape: step, start: 30, magnitude: {magnitude}}},
     noise_std: 0.001, seed: 1, x0: {x0}}}
"""


# derandomized under CI, so that a run is reproducible; locally every run explores new specs
@pytest.mark.slow
@settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=bool(os.environ.get("CI")))
@given(spec_texts())
def test_random_specs_verify_or_are_refused_cleanly(tmp_path_factory, text):
    require_tool("gcc")
    out = tmp_path_factory.mktemp("gen") / "rnd"
    try:
        spec = parse_spec(text, "rnd.yaml")
        report = generate(spec, out)
    except (SpecError, DesignError) as exc:
        assert str(exc).strip()
        assert not out.exists()
        return
    assert "verified" in report
    assert sorted(p.name for p in out.iterdir()) == sorted(["README.md", "design.json", "modelDescription.xml", "rnd.c",
                                                            "rnd.h", "rnd_fmi2.c", "report.html"])


@pytest.mark.slow
@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck),
          derandomize=bool(os.environ.get("CI")))
@given(spec_texts(mimo=True))
def test_random_mimo_specs_design_simulate_and_verify_or_are_refused_cleanly(tmp_path_factory, text):
    from mmdesign.pipeline import design
    from mmdesign.reference_mimo import simulate_mimo

    out = tmp_path_factory.mktemp("gen") / "rnd"
    try:
        spec = parse_spec(text, "rnd.yaml")
        d = design(spec)
    except (SpecError, DesignError) as exc:
        assert str(exc).strip() and "\n" not in str(exc).strip() or isinstance(exc, SpecError)
        return
    assert not spec.is_siso
    sc = spec.scenarios[0]
    run = simulate_mimo(d, sc, spec.compensation)
    for a in (run.u, run.f_hat, run.y_meas, run.xhat):
        assert np.all(np.isfinite(a))
    assert np.all(run.u >= -1.0 - 1e-12) and np.all(run.u <= 1.0 + 1e-12)
    try:  # the MIMO C: verified against the reference, or refused cleanly (a loop too sensitive to verify)
        report = generate(spec, out)
    except DesignError as exc:
        assert str(exc).strip() and "\n" not in str(exc).strip()
        assert not out.exists()
        return
    assert "verified" in report
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "design.json", "modelDescription.xml", "report.html",
                                                     "rnd.c", "rnd.h", "rnd_fmi2.c"]


def test_compensation_off_is_the_string_off():
    """YAML 1.1 reads a bare `off` as false; the spec contract says `compensation: off`."""
    text = (SPECS / "numerical.yaml").read_text().replace("fault: {F: 1.0}", "fault: {F: 1.0}\ncompensation: off")
    assert parse_spec(text).compensation == "off"


def test_measurement_beyond_the_input_limit_is_invalid(designs):
    d = designs["numerical"]
    limit = d.spec.controller.input_limit
    step = controller_step(d)
    s = initial_state(d)
    for y in (limit * 1.5, -limit * 1.5, 1e308):
        out = step(s, y, 0.2, 1.0)
        assert int(out[4]) & STATUS_INPUT_INVALID and np.all(np.isfinite(np.array(out[0])))
    assert not int(step(s, limit, 0.2, 1.0)[4]) & STATUS_INPUT_INVALID
    # the limit is the spec's: with input_limit 0.5, y = 0.6 is invalid and y = 0.4 is not
    small = dataclasses.replace(d, spec=dataclasses.replace(
        d.spec, controller=dataclasses.replace(d.spec.controller, input_limit=0.5)))
    step_small = controller_step(small)
    out = step_small(s, 0.6, 0.2, 1.0)
    assert int(out[4]) & STATUS_INPUT_INVALID and np.all(np.isfinite(np.array(out[0])))
    assert not int(step_small(s, 0.4, 0.2, 1.0)[4]) & STATUS_INPUT_INVALID
    assert int(step_small(s, 0.4, 0.6, 1.0)[4]) & STATUS_INPUT_INVALID  # the reference is checked too
    assert not int(step(s, 0.6, 0.2, 1.0)[4]) & STATUS_INPUT_INVALID
