"""python-control in and out: from_control -> design -> closed_loop() gives the poles `mmdesign design` reports."""
from __future__ import annotations

import json

import control
import numpy as np
import pytest
import yaml
from scipy.optimize import linear_sum_assignment

import mmdesign
from mmdesign.cli import main

from .conftest import SPECS



def same_poles(a, b) -> float:
    """Largest distance between two pole sets, matched one to one."""
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def models():
    """Three partial models of different orders: a lag, a resonance and a lag with a zero."""
    g1 = control.ss([[0.9]], [[0.1]], [[1.0]], 0, dt=2.0)
    g2 = control.ss([[1.2, -0.5], [1.0, 0.0]], [[1.0], [0.0]], [[0.2, 0.15]], 0, dt=2.0)
    g3 = control.c2d(control.ss(control.tf([0.5, 1.0], [4.0, 5.0, 1.0])), 2.0)
    return [g1, g2, g3]


def test_round_trip_poles_equal_those_design_writes_and_prints(tmp_path, capsys):
    spec = mmdesign.from_control(models(), centers=[0.2, 0.5, 0.8], sigma=0.25, u_min=0.0, u_max=1.0,
                                 name="three_lags", Q={"state": 1.0, "integral": 0.1}, R=2.0, decay_rate=0.02)
    path = spec.save(tmp_path / "three_lags.yaml")
    assert main(["design", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    rec = json.loads((tmp_path / "out" / "design.json").read_text())
    d = mmdesign.design(mmdesign.load_spec(path))
    for i, poles in enumerate(rec["controller_poles"]):
        cl = d.controller(i).closed_loop()
        assert isinstance(cl, control.StateSpace) and cl.dt == 2.0 and cl.nstates == spec.orders[i] + 1
        assert same_poles(cl.poles(), [complex(re, im) for re, im in poles]) <= 1e-9
        assert abs(float(control.dcgain(cl)) - 1.0) < 1e-9  # integral action
        line = next(x for x in printed.splitlines() if x.startswith(f"controller {i}:"))
        shown = line.split("poles ", 1)[1].replace("j", "j,").rstrip(",")
        assert len(shown.split(", ")) == len(poles)
    # and the partial models come back as they went in
    for i, g in enumerate(models()):
        back = d.spec.partial_model(i).to_control()
        assert np.array_equal(back.A, g.A) and np.array_equal(back.B, g.B) and np.array_equal(back.C, g.C)
        assert back.dt == g.dt


def test_the_closed_loop_step_response_is_the_reference_closed_loop_without_saturation():
    """closed_loop() is the law of the reference on its own partial model: a step of y_c moves y as
    the unsaturated closed loop of eqs. (4)-(6) does, sample by sample."""
    d = mmdesign.design(mmdesign.from_control(models()[:1], centers=[0.5], sigma=0.3, u_min=-100.0, u_max=100.0,
                                              decay_rate=0.02))
    c = d.controller(0)
    x, e, ys = np.zeros(1), 0.0, []
    for _ in range(60):  # y_c = 1 from k = 0 on
        y = float(c.C @ x)
        ys.append(y)
        e = e + d.mm.T * (1.0 - y)
        u = -float(c.gain.k_x @ x) - c.gain.k_e * e
        x = d.spec.partial_models[0].A @ x + d.spec.partial_models[0].B * u
    t, yout = control.forced_response(c.closed_loop(), T=np.arange(60) * 2.0, U=np.ones(60))
    # the state-space input at k is y_c(k+1): its response is the loop above one sample later
    assert yout[0] == 0.0 and np.max(np.abs(yout[1:] - np.array(ys[:-1]))) < 1e-12
    assert abs(ys[-1] - 1.0) < 1e-6


def test_only_discrete_systems_with_one_dt_one_shape_and_no_feedthrough_are_accepted():
    g = control.ss([[0.9]], [[0.1]], [[1.0]], 0, dt=0.5)
    cases = [
        ([g, control.ss([[0.9]], [[0.1]], [[1.0]], 0, dt=1.0)], ValueError, r"systems\[1\]: has dt = 1.0"),
        ([control.ss([[-1.0]], [[1.0]], [[1.0]], 0)], ValueError, r"systems\[0\]: is continuous-time"),
        ([control.ss([[0.9]], [[0.1]], [[1.0]], 0, dt=True)], ValueError, "unspecified sampling time"),
        ([g, control.ss([[0.9]], [[0.1, 0.2]], [[1.0]], 0, dt=0.5)], ValueError,
         r"systems\[1\]: has 2 input\(s\) and 1 output\(s\), but systems\[0\] has 1 and 1"),
        ([control.ss([[0.9]], [[0.1]], [[1.0], [2.0]], [[0.0], [0.4]], dt=0.5)], ValueError,
         "has feedthrough D = 0.4, expected D = 0"),
        ([control.ss([[0.9]], [[0.1]], [[1.0]], 0.3, dt=0.5)], ValueError, "expected D = 0"),
        ([control.tf([1.0], [1.0, -0.9], 0.5)], TypeError, r"convert a TransferFunction with control.ss\(\)"),
        (g, TypeError, "non-empty list"),
        ([], TypeError, "non-empty list"),
    ]
    for systems, exc, msg in cases:
        with pytest.raises(exc, match=msg):
            mmdesign.from_control(systems, [0.5], 0.3, u_min=0.0, u_max=1.0)
    with pytest.raises(mmdesign.SpecError) as err:  # the rest of the spec is checked as a file is
        mmdesign.from_control([g, g], [0.5], 0.3, u_min=0.0, u_max=1.0)
    assert err.value.field.startswith("activation.centers")


def test_a_shipped_spec_s_partial_models_and_loops_work_with_python_control():
    d = mmdesign.design(SPECS / "reactor.yaml")
    for i in range(d.mm.Nm):
        g = d.spec.partial_model(i).to_control()
        assert g.dt == d.mm.T and np.array_equal(g.A, d.spec.partial_models[i].A)
        cl = d.controller(i).closed_loop()
        assert same_poles(cl.poles(), d.bank[i].poles) <= 1e-12
        assert np.all(np.abs(cl.poles()) < 1) and abs(float(control.dcgain(cl)) - 1.0) < 1e-9
        step = control.step_response(cl, T=np.arange(3000) * d.mm.T)
        assert abs(float(step.outputs[-1]) - 1.0) < 1e-6  # tracks a step of the reference
        mag, _, _ = control.frequency_response(cl, [1e-6])
        assert abs(float(np.ravel(mag)[0]) - 1.0) < 1e-3


def test_a_mimo_spec_goes_through_python_control_in_and_out():
    """The three-tank's partial models out as 2-input 3-output StateSpace, back in through from_control: the same
    LQ bank; each controller's closed loop has the design's poles and an identity DC gain from y_ref_j to the
    tracked y_j, and its step response is the unsaturated MIMO law of eqs. (4)-(6) sample by sample."""
    spec = mmdesign.load_spec(SPECS / "three_tank.yaml")
    d = mmdesign.design(spec)
    systems = [spec.partial_model(i).to_control() for i in range(spec.Nm)]
    assert [(g.ninputs, g.noutputs) for g in systems] == [(2, 3)] * 3
    assert systems[0].input_labels == ["u_0", "u_1"] and systems[0].output_labels == ["y_0", "y_1", "y_2"]
    doc = yaml.safe_load(spec.text)
    again = mmdesign.from_control(systems, centers=doc["activation"]["centers"], sigma=doc["activation"]["sigma"],
                                  u_min=0.0, u_max=100.0, u_initial=[30, 30], tracked=[0, 1],
                                  Q=doc["controller"]["Q"], R=doc["controller"]["R"], name="again")
    assert again.faults == 3 and np.array_equal(again.Fm, np.eye(3))  # F = 1.0 means one fault per sensor
    bank = mmdesign.design(again).bank
    for i in range(spec.Nm):
        assert np.array_equal(bank[i].K, d.bank[i].K)
        c = d.controller(i)
        cl = c.closed_loop()
        assert cl.input_labels == ["y_ref_0", "y_ref_1"] and cl.output_labels == ["y_0", "y_1", "y_2"]
        assert same_poles(cl.poles(), d.bank[i].poles) <= 1e-9
        assert np.abs(control.dcgain(cl)[:2] - np.eye(2)).max() < 1e-9
    c, m = d.controller(1), spec.partial_models[1]
    x, e, ys = np.zeros(m.n), np.zeros(2), []
    for _ in range(40):  # y_c = (1, -0.5) from k = 0 on, no saturation
        y = m.C @ x
        ys.append(y)
        e = e + d.mm.T * (np.array([1.0, -0.5]) - y[:2])
        u = -c.K @ np.concatenate([x, e])
        x = m.A @ x + m.B @ u
    resp = control.forced_response(c.closed_loop(), T=np.arange(40) * d.mm.T, U=np.outer([1.0, -0.5], np.ones(40)))
    assert np.max(np.abs(resp.outputs[:, 1:].T - np.array(ys[:-1]))) < 1e-9
