"""MIMO anti-windup with more inputs than tracked outputs (m > p_t; mmdesign.reference_mimo.spare_inputs).

A heat exchanger written from scratch by a new user (m = 3 heaters, p = 2 thermometers, both tracked):
the third, shared heater sits at its lower limit. Conditional integration froze every integrator while
any input was pushed further into a limit, and the bumpless back-calculation pulled the applied law's
integrators toward the clipped input: the loop settled at 147.0 / 124.5 K against 110 / 112 K, and
`generate` refused it (exit 3, "not stable along the run"). With two inputs free the outputs are
reachable, so the increment is kept and the applied law keeps its own integration."""
from __future__ import annotations

import numpy as np
import pytest

SPEC = """name: hx3in
description: two-zone heat exchanger, three heaters (the third shared, at its lower limit), two thermometers
sampling_time: 10.0
units: {u: W, y: K, time: s}
partial_models:
  - name: low
    operating_point: {u: [300, 300, 0], x: [54.8438, 56.04511]}
    A: [[0.9811335, 0.0097832], [0.0130443, 0.9755983]]
    B: [[0.00123816, 8.21e-06, 0.0006232], [8.21e-06, 0.00164623, 0.0008272]]
    C: [[1, 0], [0, 1]]
    initial_state: [54.8438, 56.04511]
  - name: mid
    operating_point: {u: [800, 800, 0], x: [111.31276, 113.4336]}
    A: [[0.976987, 0.0097345], [0.0129794, 0.9700155]]
    B: [[0.00123555, 8.19e-06, 0.0006218], [8.19e-06, 0.00164153, 0.0008248]]
    C: [[1, 0], [0, 1]]
    initial_state: [54.8438, 56.04511]
  - name: high
    operating_point: {u: [1400, 1100, 0], x: [154.76489, 146.96797, 1400.0]}
    A: [[0.9738083, 0.0097024, 0.0010908], [0.0129365, 0.9667681, 7.5e-06], [0.0, 0.0, 0.7788008]]
    B: [[0.00014271, 8.17e-06, 0.0006154], [6.4e-07, 0.0016388, 0.0008197], [0.22119924, 0.0, 0.0]]
    C: [[1, 0, 0], [0, 1, 0]]
    initial_state: [54.8438, 56.04511, 300]
activation:
  variable: u
  centers: [[300, 300, 0], [800, 800, 0], [1400, 1100, 0]]
  sigma: [350, 350, 500]
fault:
  F: [[1, 0], [0, 1]]
observer:
  decay_rate: max
controller:
  Q: {state: 0.01, integral: 0.001}
  R: [1.0e-4, 1.0e-4, 1.0e-3]
  u_min: 0
  u_max: [2000, 1800, 1000]
  u_initial: [300, 300, 0]
supervisor:
  hysteresis: 0.2
  dwell: 10
scenarios:
  - name: step
    steps: 600
    reference: [[0, [55, 56]], [50, [110, 112]]]
"""


@pytest.fixture(scope="module")
def hx3(tmp_path_factory):
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    path = tmp_path_factory.mktemp("aw") / "hx3in.yaml"
    path.write_text(SPEC)
    return path, design(load_spec(path))


def test_two_free_inputs_track_both_outputs_while_the_third_is_at_its_limit(hx3):
    from mmdesign.reference_mimo import simulate_mimo

    _, d = hx3
    run = simulate_mimo(d, d.spec.scenario("step"), "off")
    tail = slice(-50, None)
    assert np.all(run.u[tail, 2] == 0.0)  # the shared heater is held at u_min throughout the tail
    assert np.all((run.u[tail, :2] > 0.0) & (run.u[tail, :2] < [2000.0, 1800.0]))
    assert np.abs(run.y_true[tail] - [110.0, 112.0]).max() < 0.05, run.y_true[-1]


def test_spare_inputs_is_false_when_m_equals_p_t_or_for_the_blend():
    from mmdesign.reference_mimo import spare_inputs

    lo, hi = np.zeros(3), np.ones(3)
    assert spare_inputs(3, 2, "activation", np.array([0.5, 0.5, -1.0]), lo, hi)
    assert not spare_inputs(3, 2, "activation", np.array([0.5, 2.0, -1.0]), lo, hi)
    assert not spare_inputs(3, 2, "blend", np.array([0.5, 0.5, -1.0]), lo, hi)
    assert not spare_inputs(2, 2, "activation", np.array([0.5, -1.0]), lo[:2], hi[:2])


@pytest.mark.slow
def test_the_mimo_c_does_the_same_and_verifies(hx3, tmp_path):
    from .conftest import require_tool, run_cli

    require_tool("gcc")
    path, _ = hx3
    res = run_cli("generate", path, "--out", tmp_path / "gen")
    assert res.returncode == 0, res.stderr
    assert "verified" in res.stdout.splitlines() and "spare" in (tmp_path / "gen" / "hx3in.c").read_text()
    require_tool("cppcheck")
    from mmdesign import misra

    files = {p.name: p.read_text() for p in (tmp_path / "gen").glob("hx3in.[ch]")}
    assert misra.undeviated(misra.check_sources(files)) == []  # the m > p_t branch is MISRA-checked here
