"""Identification: the model structure, a known multimodel recovered from a CSV, the shipped
reactor identified from its plant section, refusals, and the identified reactor verified."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmdesign.identify import (
    FittedModel,
    IdentificationSpec,
    Record,
    _matrices,
    _stability_constraints,
    _theta_from_tf,
    fit,
    read_record,
    simulate_multimodel,
    write_record,
)

from .conftest import ROOT, SPECS

NOISE = 0.002


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mmdesign", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT)


def _tf(A: np.ndarray, B: np.ndarray, C: np.ndarray, z: complex) -> complex:
    return complex(C @ np.linalg.solve(z * np.eye(len(A)) - A, B))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_parallel_sections_reproduce_a_stable_transfer_function(order, seed):
    rng = np.random.default_rng(seed)
    poles = []
    while len(poles) < order:  # distinct stable poles, real or in conjugate pairs
        if order - len(poles) >= 2 and rng.uniform() < 0.5:
            p = rng.uniform(0.1, 0.95) * np.exp(1j * rng.uniform(0.2, 3.0))
            poles += [p, np.conj(p)]
        else:
            poles.append(rng.uniform(-0.95, 0.95))
    den = np.real(np.poly(poles))
    num = rng.normal(size=order)
    theta = _theta_from_tf(num, den, order, 0.9995)
    A, B, C = _matrices(theta, order)
    assert np.max(np.abs(np.linalg.eigvals(A))) < 0.96
    for z in (1.0, 1.5j, -2.0, 0.3 + 1.1j):
        assert _tf(A, B, C, z) == pytest.approx(np.polyval(num, z) / np.polyval(den, z), rel=1e-7, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.5, 0.9999))
def test_stability_constraints_are_exactly_the_pole_radius(c1, c0, r):
    inside = all(g >= 0 for g in _stability_constraints([c1, c0, 1.0, 0.0], 2, r))
    rho = float(np.max(np.abs(np.roots([1.0, c1, c0]))))
    if inside:
        assert rho <= r * (1 + 1e-9)
    else:
        assert rho >= r * (1 - 1e-9)


def _known_record(tmp_path: Path) -> tuple[Path, np.ndarray, tuple]:
    """The paper's numerical multimodel (section 5) excited by random steps, plus white noise."""
    from mmdesign.spec import load_spec

    s = load_spec(SPECS / "numerical.yaml")
    models = [FittedModel(m.A, m.B, m.C) for m in s.partial_models]
    rng = np.random.default_rng(3)
    u: list[float] = [0.0] * 25
    while len(u) < 1500:
        u += [rng.uniform(0.0, 1.0)] * int(rng.integers(5, 25))
    uu = np.array(u[:1500])
    y_true = simulate_multimodel(models, s.activation.centers, s.activation.sigma, uu)
    y = y_true + NOISE * rng.standard_normal(len(uu))
    path = tmp_path / "known.csv"
    write_record(Record(uu, y, "known"), path, s.sampling_time, ["the numerical example, noise 0.002"])
    return path, y_true, (s, models)


def test_a_known_multimodel_is_recovered_from_csv(tmp_path):
    path, y_true, (s, models) = _known_record(tmp_path)
    rec = read_record(path, s.sampling_time)
    ident = fit(rec, s.orders, s.activation.centers, s.activation.sigma, IdentificationSpec(orders=s.orders))
    v = ident.validation
    rmse_measured = float(np.sqrt(np.mean((rec.y[v] - ident.y_model[v]) ** 2)))
    assert rmse_measured <= 2 * NOISE  # the acceptance criterion
    assert float(np.sqrt(np.mean((y_true[v] - ident.y_model[v]) ** 2))) <= 0.5 * NOISE  # below the noise
    for got, want in zip(ident.models, models):
        assert got.dc_gain == pytest.approx(want.dc_gain, rel=0.01)
        assert np.max(np.abs(got.eigenvalues)) == pytest.approx(np.max(np.abs(want.eigenvalues)), abs=0.02)


def test_csv_problems_are_located(tmp_path):
    from mmdesign.errors import SpecError

    good = "# a comment\nk,t,u,y\n" + "".join(f"{k},{k * 1.0},0.5,0.1\n" for k in range(30))
    cases = {
        "nan": (good.replace("5,5.0,0.5,0.1", "5,5.0,abc,0.1"), 8, "'abc' is not a finite number"),
        "fields": (good.replace("7,7.0,0.5,0.1", "7,7.0,0.5"), 10, "has 3 fields"),
        "time": (good.replace("9,9.0,", "9,9.5,"), 12, "uniform sampling"),
        "header": (good.replace("k,t,u,y", "k,t,input,y"), 2, "no column 'u'"),
    }
    for name, (text, line, message) in cases.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(text)
        with pytest.raises(SpecError) as exc:
            read_record(f, 1.0)
        p = exc.value.problems[0]
        assert (p.line, message in p.message or message in p.expected) == (line, True), (name, p)
