"""Balanced observer coordinates (mmdesign/design/scaling.py) for MIMO specs, and the balancing's guard.

A random MIMO draw with states of 2.2e6 (C entry 1e6) verified at 1.01e-9 against the 1e-9 bound: the
MIMO design kept the spec's coordinates where the SISO one balances them. Both now call
``scaling.balanced_observer``. A random SISO draw made scipy's ``matrix_balance`` warn "invalid value
encountered in cast" (a factor beyond 2^63, a state that barely couples): the factors are clipped."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import yaml

from mmdesign.spec import parse_spec

from .conftest import SPECS, require_tool

TWO_TANKS = SPECS.parent / "tests" / "data" / "two_tanks.yaml"


def _mimo_two_tanks(factors: tuple[float, float], rate: float) -> str:
    """tests/data/two_tanks.yaml with both levels measured (p = 2), a fault on each sensor (q = 2), the
    level of tank 2 tracked, and its states in other units x = D x_new (A_new = D^-1 A D, B_new = D^-1 B,
    C_new = C D): the same plant, as a model written in SI units looks."""
    doc = yaml.safe_load(TWO_TANKS.read_text())
    d = np.array(factors)
    for m in doc["partial_models"]:
        A, B = (np.array(m[k], dtype=float) for k in ("A", "B"))
        m["A"], m["B"], m["C"] = ((A * d[None, :] / d[:, None]).tolist(), (B / d[:, None]).tolist(),
                                  np.diag(d).tolist())
    doc["fault"] = {"F": [[1.0, 0.0], [0.0, 1.0]]}
    doc["controller"]["tracked"] = [1]
    doc["observer"] = {"decay_rate": rate}
    doc["compensation"] = "always"
    doc.pop("detector")
    for sc in doc["scenarios"]:
        sc["fault"]["magnitude"] = [0.0, sc["fault"]["magnitude"]]
    return yaml.safe_dump(doc, sort_keys=False)


def test_a_badly_scaled_mimo_spec_is_designed_in_balanced_coordinates_and_verifies_at_1e_9(tmp_path):
    """The two tanks as a MIMO spec, states in 1e4 and 1e2 of their units: in the spec's coordinates the
    LMIs have no solution at alpha = 0.05 (as written the bound is 0.0535); balanced, the design certifies
    there, the gains are in the spec's coordinates, and its C equals the reference to 1e-9."""
    from mmdesign.design import synthesize
    from mmdesign.design.certificate import vertex_matrices
    from mmdesign.design.mimo import solve_lmi_mimo
    from mmdesign.design.scaling import state_scaling
    from mmdesign.model_mimo import build_mimo_multimodel
    from mmdesign.pipeline import generate

    require_tool("gcc")
    good = parse_spec(_mimo_two_tanks((1.0, 1.0), 0.05), "good.yaml")
    bad = parse_spec(_mimo_two_tanks((1.0e4, 1.0e2), 0.05), "bad.yaml")
    assert not bad.is_siso and state_scaling(good) is None
    d = state_scaling(bad)
    assert d is not None and float(np.max(np.abs(np.log2(d)))) > 4
    assert solve_lmi_mimo(build_mimo_multimodel(bad), 0.05) is None  # the case is real
    des = synthesize(bad)
    assert des.observer.scaling is not None and "balanced state coordinates" in des.synthesis_reason
    assert des.certificate.alpha == 0.05
    rho = max(float(np.max(np.abs(np.linalg.eigvals(N)))) for row in vertex_matrices(des.mm, des.observer) for N in row)
    assert rho == pytest.approx(des.certificate.max_spectral_radius, rel=1e-9) and rho < des.certificate.rate_bound
    report = generate(bad, tmp_path / "bad")  # raises VerifyError beyond 1e-9
    assert "verified" in report and "FAIL" not in report
    assert "observer_scaling" in (tmp_path / "bad" / "design.json").read_text()


def test_shipped_mimo_specs_are_designed_as_written():
    """Every shipped MIMO spec's balancing factors are within 16 of 1: its design and C are unchanged."""
    from mmdesign.design.scaling import state_scaling

    shipped = [p for p in sorted(SPECS.glob("*.yaml")) if not parse_spec(p.read_text(), str(p)).is_siso]
    assert len(shipped) == 4
    for path in shipped:
        assert state_scaling(parse_spec(path.read_text(), str(path))) is None, path.name


BARELY_COUPLED = """name: coupled
sampling_time: 1.0
partial_models:
  - {A: [[0.0, 1.0e6, 0.0], [0.0, -0.5, 0.0], [0.25, -1.0e-8, 1.0e-8]], B: [[1.0], [1.0], [1.0]], C: [[0.0, -0.5, 0.0]]}
activation: {variable: u, centers: [0.5], sigma: 0.3}
fault: {F: 1.0}
observer: {decay_rate: 0.01}
controller: {Q: {state: 1.0, integral: 0.1}, R: 1.0, u_min: -1.0, u_max: 1.0, u_initial: 0.0}
supervisor: {criterion: activation}
scenarios:
  - {name: run, steps: 120, reference: [[0, 0.1], [60, -0.1]], fault: {shape: step, start: 30, magnitude: 0.05},
     noise_std: 0.001, seed: 1}
"""


def test_a_barely_coupled_state_is_balanced_without_warning_and_its_factor_clipped(tmp_path):
    """A random spec whose balancing factor exceeded 2^63 (scipy warned 'invalid value encountered in cast'):
    no warning now, the factors are clipped to 2^26, and the design verifies."""
    from mmdesign.design.scaling import SCALE_CLIP, balancing_factors, state_scaling
    from mmdesign.pipeline import generate

    require_tool("gcc")
    from scipy.linalg import matrix_balance

    spec = parse_spec(BARELY_COUPLED, "coupled.yaml")
    m = spec.partial_models[0]
    M = np.zeros((4, 4))
    M[:3, :3], M[3, :3] = m.A, m.Cm[0]
    with np.errstate(invalid="ignore"):
        raw = matrix_balance(M, permute=False, separate=True)[1][0]
    assert float(np.max(raw)) > 2.0 ** 63  # the case is real: the factor scipy's cast overflowed on
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = state_scaling(spec)
    assert d is not None and np.all(np.isfinite(d))
    assert float(np.max(np.abs(np.log2(d)))) == SCALE_CLIP  # clipped: unclipped it is beyond 2^63
    assert np.array_equal(d, balancing_factors(m.A, m.Cm))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        report = generate(spec, tmp_path / "coupled")
    assert "verified" in report and "FAIL" not in report
