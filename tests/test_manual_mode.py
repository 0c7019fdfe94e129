"""Manual mode (issue 21): ``<name>_track`` and its twin ``reference.controller_track``. The operator
applies a u for 100 samples, then the controller takes over: the first automatic u is within 1% of
the input range of the last manual one, in C and Python alike, on the design's own plant, on a
perturbed one and on the nonlinear reactor it was not tuned on."""
from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from mmdesign.build import compiled_controller
from mmdesign.codes import STATUS_INPUT_INVALID, STATUS_SENSOR_LOST
from mmdesign.pipeline import design
from mmdesign.reference import MultimodelPlant, controller_step, controller_track, initial_state, mode_code

MANUAL = 100


def _run(d, plant, lib, ftc, k_auto: int, offset: float, manual: int = MANUAL, track_py=None):
    """k_auto automatic samples, ``manual`` samples at u_man = the last automatic u + offset x the
    input range (clipped), one automatic sample; the Python reference and the C side by side on the
    same plant (the Python run drives it). Returns (u of every sample Python, C, u_man)."""
    ctrl, sc = d.spec.controller, d.spec.scenarios[0]
    span = ctrl.u_max - ctrl.u_min
    y_ref = sc.reference_signal()
    step, track = controller_step(d), track_py or controller_track(d)
    out_f, upd_f = plant.output(), plant.update()
    x, u = plant.initial_state(sc), ctrl.u_initial
    s = initial_state(d)
    lib.init(lib.state)
    assert lib.set_comp(lib.state, mode_code(ftc)) == 0
    py, c, u_man = [], [], None
    for k in range(k_auto + manual + 1):
        y = float(out_f(x, u))
        if k_auto <= k < k_auto + manual:
            if u_man is None:
                u_man = float(np.clip(u + offset * span, ctrl.u_min, ctrl.u_max))
            out = track(s, y, u_man, mode_code(ftc))
            lib.track_fn(lib.state, y, u_man)
            c.append(u_man)
        else:
            out = step(s, y, y_ref[k], mode_code(ftc))
            lib.step_fn(lib.state, y, y_ref[k], ctypes.byref(lib.out))
            c.append(float(lib.out.u))
        s = np.array(out[0]).ravel()
        u = float(out[1])
        py.append(u)
        x = np.array(upd_f(x, u)).ravel()
    return np.array(py), np.array(c), u_man


def _check(d, py, c, u_man, label):
    span = d.spec.controller.u_max - d.spec.controller.u_min
    bump = abs(py[-1] - u_man) / span
    print(f"{label}: u_man {u_man:.6g}, first automatic u Python {py[-1]:.6g}, C {c[-1]:.6g}: "
          f"{100 * bump:.4f} % of the range")
    assert np.max(np.abs(py - c)) <= 1e-9 * span  # C == Python on every sample
    assert bump <= 0.01
    return bump


@pytest.mark.parametrize("name,k_auto,offset", [("reactor", 450, 0.1), ("reactor", 450, -0.2), ("numerical", 150, 0.1)])
def test_manual_for_100_samples_then_automatic_is_bumpless_in_c_and_python(designs, libs, name, k_auto, offset):
    d = designs[name]
    py, c, u_man = _run(d, MultimodelPlant(d), libs[name].lib, True, k_auto, offset)
    _check(d, py, c, u_man, f"{name} {offset:+}")


def test_manual_mode_can_fail_without_the_back_calculation(designs, libs):
    """The can-fail twin: steps at the operator's u instead of tracks (the controller's state never
    learns the applied u, as before issue 21) give a first automatic u far from u_man."""
    d = designs["reactor"]
    step = controller_step(d)
    y_ref = float(d.spec.scenarios[0].reference_signal()[450])

    def blind(s, y, u_man, ftc):  # an automatic step whose u is not applied: the plant gets u_man
        out = step(s, y, y_ref, ftc)
        return [out[0], u_man, *out[2:]]

    py, _, u_man = _run(d, MultimodelPlant(d), libs["reactor"].lib, True, 450, 0.1, track_py=blind)
    span = d.spec.controller.u_max - d.spec.controller.u_min
    assert abs(py[-1] - u_man) / span > 0.01


@pytest.mark.slow
def test_manual_mode_is_bumpless_on_the_gated_reactor_against_its_nonlinear_plant(gated_reactor):
    """A plant the design was not tuned on (the identified models against the nonlinear reactor),
    gated compensation: operator's u 10% of the range above, after the heat-up."""
    d, plant = gated_reactor
    lib = compiled_controller(d).lib
    py, c, u_man = _run(d, plant, lib, "gated", 250, 0.1)
    _check(d, py, c, u_man, "reactor_identified gated, nonlinear plant")


@pytest.mark.slow
def test_manual_mode_is_bumpless_on_a_perturbed_plant_and_with_one_shared_integrator(designs, design_of):
    """reactor against its multimodel with every pole moved by -0.005 and the input gains off by
    +15%; and the two-tank spec (fictitious_reference, transfer none: one shared integrator)."""
    d = designs["reactor"]
    models = tuple(dataclasses.replace(m, A=m.A - 0.005 * np.eye(m.n), B=m.B * 1.15) for m in d.spec.partial_models)
    plant = MultimodelPlant(design(dataclasses.replace(d.spec, partial_models=models)))
    # compensation off: with it on, f-hat absorbs the model error and the loop follows the model
    py, c, u_man = _run(d, plant, compiled_controller(d).lib, False, 450, 0.1)
    _check(d, py, c, u_man, "reactor, perturbed plant, compensation off")
    tank = design_of("tank")
    assert tank.spec.supervisor.transfer == "none"
    sc = tank.spec.scenarios[0]
    py, c, u_man = _run(tank, MultimodelPlant(tank), compiled_controller(tank).lib, True, min(400, sc.steps // 2), 0.1)
    _check(tank, py, c, u_man, "tank, transfer none")


def test_track_handles_sensor_loss_and_a_bad_u_applied(designs, libs):
    """A NaN u_applied is taken as u(k-1) (INPUT_INVALID); max_hold lost samples during manual mode
    latch SENSOR_LOST, seen by the next step; C and Python alike."""
    d, lib = designs["reactor"], libs["reactor"].lib
    track, step = controller_track(d), controller_step(d)
    s = initial_state(d)
    lib.init(lib.state)
    lib.set_comp(lib.state, 1)
    for k in range(30):
        out = step(s, 0.5 * k, 20.0, 1)
        s = np.array(out[0]).ravel()
        lib.step_fn(lib.state, 0.5 * k, 20.0, ctypes.byref(lib.out))
    u_last = float(out[1])
    bad = track(s, 15.0, float("nan"), 1)
    assert float(bad[1]) == u_last and int(bad[4]) & STATUS_INPUT_INVALID
    for _ in range(d.spec.controller.max_hold):
        out = track(s, float("nan"), 60.0, 1)
        s = np.array(out[0]).ravel()
        lib.track_fn(lib.state, float("nan"), 60.0)
    assert int(out[4]) & STATUS_SENSOR_LOST and float(out[1]) == 60.0
    out = step(s, 15.0, 20.0, 1)
    lib.step_fn(lib.state, 15.0, 20.0, ctypes.byref(lib.out))
    assert int(out[4]) & STATUS_SENSOR_LOST and lib.out.status & STATUS_SENSOR_LOST
    assert float(out[1]) == d.spec.controller.safe_input == lib.out.u
