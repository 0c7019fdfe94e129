"""Sensor loss, state integrity and bumpless reset (issue 21): the acceptance points, in the Python
reference and the generated C alike."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest

from mmdesign.build import compiled_controller
from mmdesign.codes import (STATUS_ESTIMATE_INVALID, STATUS_INPUT_INVALID, STATUS_SATURATED, STATUS_SENSOR_LOST,
                            STATUS_STATE_INVALID)
from mmdesign.reference import (MultimodelPlant, controller_step, initial_state, layout, mode_code, reset_state,
                                simulate, simulate_with)


def _gap(steps, start, length):
    """Measurement noise that is NaN for ``length`` samples from ``start``: a lost sensor."""
    noise = np.zeros(steps)
    noise[start:start + length] = np.nan
    return noise


@pytest.fixture(scope="module")
def gated_lib(gated_reactor):
    return compiled_controller(gated_reactor[0])


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_40_sample_nan_gap_during_heat_up_is_not_taken_for_a_fault(gated_reactor, gated_lib, backend):
    """The gated reactor on its nonlinear plant (a plant the design was not tuned on: identified
    models), y = NaN for k = 50..89 during the heat-up: on recovery (10 samples) |f-hat| <= 0.5 K,
    no detection before the fault, the peak within 1 K of the run without the gap; C == Python."""
    d, plant = gated_reactor
    sc = d.spec.scenarios[0]
    fault_start = sc.fault.start
    gap = _gap(sc.steps, 50, 40)

    def run(noise):
        if backend == "python":
            return simulate(d, sc, ftc="gated", plant=plant, noise=noise)
        return simulate_with(gated_lib, d, sc, ftc="gated", plant=plant, noise=noise)

    ref, tr = run(None), run(gap)
    recovery = slice(90, 100)
    print(f"{backend}: max |f-hat| on recovery {np.max(np.abs(tr.f_hat[recovery])):.3f} K, peak "
          f"{np.max(tr.y_true[:fault_start]):.2f} K against {np.max(ref.y_true[:fault_start]):.2f} K")
    assert np.all(tr.status[50:90] & STATUS_INPUT_INVALID) and np.all(tr.status[50:90] & STATUS_ESTIMATE_INVALID)
    assert not np.any(tr.status & STATUS_SENSOR_LOST)
    assert np.max(np.abs(tr.f_hat[recovery])) <= 0.5
    assert not tr.detected[:fault_start].any()
    assert abs(np.max(tr.y_true[:fault_start]) - np.max(ref.y_true[:fault_start])) <= 1.0
    if backend == "c":
        py = simulate(d, sc, ftc="gated", plant=plant, noise=gap)
        assert np.array_equal(py.active, tr.active) and np.array_equal(py.detected, tr.detected)
        assert np.array_equal(py.status, tr.status)
        assert np.max(np.abs(py.u - tr.u)) <= 1e-9 * (d.spec.controller.u_max - d.spec.controller.u_min)


def test_holding_u_through_the_gap_would_overshoot(gated_reactor):
    """The can-fail twin of the gap test: the old behaviour, u(k-1) held through the same gap (the
    plant driven by the gap-free run's u, with the last u before the gap held for k = 50..89),
    overshoots the run without the gap by more than 1 K."""
    d, plant = gated_reactor
    sc = d.spec.scenarios[0]
    ref = simulate(d, sc, ftc="gated", plant=plant)
    out_f, upd_f = plant.output(), plant.update()
    x, u = plant.initial_state(sc), d.spec.controller.u_initial
    peak = -np.inf
    for k in range(min(sc.steps, sc.fault.start)):
        y = float(out_f(x, u))
        peak = max(peak, y)
        u = ref.u[k] if not 50 <= k < 90 else ref.u[49]
        x = np.array(upd_f(x, u)).ravel()
    print(f"u(k-1) held through the gap: peak {peak:.2f} K against {np.max(ref.y_true[:sc.fault.start]):.2f} K")
    assert peak - np.max(ref.y_true[:sc.fault.start]) > 1.0


def test_a_gap_longer_than_max_hold_gives_u_safe_and_latches_sensor_lost_in_c_and_python(designs, libs):
    d = designs["reactor"]
    sc = d.spec.scenarios[0]
    hold, start = d.spec.controller.max_hold, 100
    noise = _gap(sc.steps, start, hold + 10)
    py = simulate(d, sc, ftc=True, noise=noise)
    c = simulate_with(libs["reactor"], d, sc, ftc=True, noise=noise)
    lost = slice(start + hold - 1, sc.steps)  # the max_hold-th invalid sample and every later one
    for tr in (py, c):
        assert np.all(tr.status[lost] & STATUS_SENSOR_LOST) and not np.any(tr.status[:lost.start] & STATUS_SENSOR_LOST)
        assert np.all(tr.u[lost] == d.spec.controller.safe_input)
        assert np.all(tr.status[start:lost.start] & STATUS_INPUT_INVALID)
    assert np.array_equal(py.active, c.active) and np.array_equal(py.status, c.status)
    assert np.max(np.abs(py.u - c.u)) <= 1e-9 * (d.spec.controller.u_max - d.spec.controller.u_min)
    assert np.max(np.abs(py.f_hat - c.f_hat)) <= 1e-9 * max(np.ptp(py.y_true), 1.0)


def _py_steps(d, s, ys, ftc=1):
    step = controller_step(d)
    out = None
    for y, yr in ys:
        out = step(s, y, yr, ftc)
        s = np.array(out[0]).ravel()
    return s, out


def test_a_nan_in_the_state_gives_state_invalid_and_u_safe_never_a_silent_zero(designs, libs):
    d, lib = designs["reactor"], libs["reactor"].lib
    u_safe = d.spec.controller.safe_input
    ys = [(0.3 * k, 35.0) for k in range(20)]
    # Python: corrupt z[0] after 20 samples
    s, _ = _py_steps(d, initial_state(d), ys)
    s[0] = np.nan
    s, out = _py_steps(d, s, [(6.0, 35.0)])
    assert int(out[4]) == STATUS_STATE_INVALID and float(out[1]) == u_safe
    s, out = _py_steps(d, s, [(6.0, 35.0)] * 5)  # latched
    assert int(out[4]) == STATUS_STATE_INVALID and float(out[1]) == u_safe
    # C: the same through the state's bytes (z[0] is the first field)
    lib.init(lib.state)
    lib.set_comp(lib.state, 1)
    for y, yr in ys:
        lib.step_fn(lib.state, y, yr, ctypes.byref(lib.out))
    ctypes.cast(lib.state, ctypes.POINTER(lib.real))[0] = float("nan")
    for _ in range(6):
        lib.step_fn(lib.state, 6.0, 35.0, ctypes.byref(lib.out))
        assert lib.out.status == STATUS_STATE_INVALID and lib.out.u == u_safe
    lib.reset_fn(lib.state, 6.0, 50.0)  # _reset is the way out
    lib.step_fn(lib.state, 6.0, 35.0, ctypes.byref(lib.out))
    assert not lib.out.status & STATUS_STATE_INVALID and np.isfinite(lib.out.u)


def test_the_state_check_can_fail(designs):
    """Twin: without the corruption the same samples are not STATE_INVALID."""
    d = designs["reactor"]
    s, out = _py_steps(d, initial_state(d), [(0.3 * k, 35.0) for k in range(21)])
    assert not int(out[4]) & STATUS_STATE_INVALID


@pytest.mark.parametrize("name", ["reactor", "numerical", pytest.param("reactor_linearized", marks=pytest.mark.slow)])
def test_reset_mid_run_is_bumpless_and_the_c_matches_python(design_of, name):
    """After 400 samples of the first scenario, _reset(y, u) at the applied u: the first step after
    it gives a u within 1% of the input range of u, in C and Python alike (1e-9); reactor_linearized
    has its partial models at operating points (affine terms in the equilibria and the laws)."""
    d = design_of(name)
    lib = compiled_controller(d).lib
    ctrl = d.spec.controller
    span = ctrl.u_max - ctrl.u_min
    sc = d.spec.scenarios[0]
    y_ref = sc.reference_signal()
    plant = MultimodelPlant(d)
    out_f, upd_f = plant.output(), plant.update()
    x, u = plant.initial_state(sc), ctrl.u_initial
    lib.init(lib.state)
    lib.set_comp(lib.state, mode_code(True))
    k_reset = min(400, sc.steps - 5)
    for k in range(k_reset):
        y = float(out_f(x, u))
        lib.step_fn(lib.state, y, y_ref[k], ctypes.byref(lib.out))
        u = float(lib.out.u)
        x = np.array(upd_f(x, u)).ravel()
    y = float(out_f(x, u))
    lib.reset_fn(lib.state, y, u)
    lib.step_fn(lib.state, y, y_ref[k_reset], ctypes.byref(lib.out))
    s, out = _py_steps(d, reset_state(d, y, u), [(y, y_ref[k_reset])])
    print(f"{name}: u before {u:.6g}, after reset C {lib.out.u:.6g}, Python {float(out[1]):.6g}")
    assert abs(lib.out.u - u) <= 0.01 * span
    assert abs(float(out[1]) - lib.out.u) <= 1e-9 * span and int(out[3]) == lib.out.active
    # the reset clears a latched SENSOR_LOST
    s_lost = reset_state(d, y, u)
    s_lost, _ = _py_steps(d, s_lost, [(float("nan"), y_ref[k_reset])] * ctrl.max_hold)
    _, lost = _py_steps(d, s_lost, [(y, y_ref[k_reset])])
    assert int(lost[4]) & STATUS_SENSOR_LOST
    _, back = _py_steps(d, reset_state(d, y, u), [(y, y_ref[k_reset])])
    assert not int(back[4]) & STATUS_SENSOR_LOST


def test_an_invalid_sample_keeps_the_laws_and_the_saturated_bit_in_c_and_python(designs, libs):
    """Issue 21, API details: the invalid-input path runs the whole step on the prediction, so u_i are
    the laws (not zeroed) and a clipped u keeps STATUS_SATURATED."""
    d, lib = designs["reactor"], libs["reactor"].lib
    step = controller_step(d)
    s = initial_state(d)
    lib.init(lib.state)
    lib.set_comp(lib.state, 1)
    for y in (0.0, 0.0, float("nan")):
        out = step(s, y, 999.0, 1)  # a far reference: the law is beyond u_max
        s = np.array(out[0]).ravel()
        lib.step_fn(lib.state, y, 999.0, ctypes.byref(lib.out))
    assert int(out[4]) & STATUS_INPUT_INVALID and int(out[4]) & STATUS_SATURATED
    assert lib.out.status == int(out[4]) and float(out[1]) == lib.out.u == d.spec.controller.u_max
    u_i = np.array(out[6]).ravel()
    assert np.all(u_i > d.spec.controller.u_max) and np.allclose(list(lib.out.u_i), u_i, rtol=1e-12)


@pytest.mark.parametrize("name", ["reactor", "numerical"])
def test_state_invalid_outputs_no_estimate_and_the_reset_out_of_it_is_bumpless_in_c_and_python(design_of, name):
    """STATE_INVALID (a NaN in z[0] after 300 samples, ten samples at u_safe): f-hat, x-hat, u_i and J are
    output as 0 in C and Python alike, the integrators e_i are left as found; _reset(y, u_safe) with the
    plant at u_safe rebuilds them, so the first step after it is u_safe plus the one sample of integral
    action the reset documents, -k_e T (y_c - y~) of the applied law (clipped to the limits), to 1% of the
    range (bumpless: no jump from the lost integrators), C == Python within 1e-9 on every sample, the
    state finite after the reset."""
    d = design_of(name)
    lib = compiled_controller(d).lib
    ctrl, sc = d.spec.controller, d.spec.scenarios[0]
    span, u_safe = ctrl.u_max - ctrl.u_min, ctrl.safe_input
    y_ref = sc.reference_signal()
    plant = MultimodelPlant(d)
    out_f, upd_f = plant.output(), plant.update()
    step = controller_step(d)
    x, u = plant.initial_state(sc), ctrl.u_initial
    s = initial_state(d)
    lib.init(lib.state)
    lib.set_comp(lib.state, mode_code(True))
    k_bad, k_reset = 300, 310
    for k in range(k_reset + 5):
        y = float(out_f(x, u))
        if k == k_bad:
            s[0] = np.nan
            ctypes.cast(lib.state, ctypes.POINTER(lib.real))[0] = float("nan")  # z[0] is the first field
        if k == k_reset:
            s = reset_state(d, y, u)
            lib.reset_fn(lib.state, y, u)
            assert np.all(np.isfinite(s))
            assert u == u_safe  # the plant is at u_safe
        out = step(s, y, y_ref[k], mode_code(True))
        s = np.array(out[0]).ravel()
        lib.step_fn(lib.state, y, y_ref[k], ctypes.byref(lib.out))
        assert abs(float(out[1]) - lib.out.u) <= 1e-9 * span and int(out[4]) == lib.out.status
        if k_bad <= k < k_reset:
            assert lib.out.status == STATUS_STATE_INVALID and lib.out.u == u_safe
            assert lib.out.f_hat == 0.0 and not any(lib.out.xhat) and not any(lib.out.u_i) and not any(lib.out.J)
            assert float(out[2]) == 0.0 and not np.any(np.array(out[5])) and not np.any(np.array(out[6]))
        if k == k_reset:
            y_tilde = y - d.mm.F * lib.out.f_hat  # compensation always
            step_i = -d.bank[lib.out.active].k_e * d.mm.T * (y_ref[k] - y_tilde)
            expected = min(max(u_safe + step_i, ctrl.u_min), ctrl.u_max)
            bump = abs(lib.out.u - expected) / span
            print(f"{name}: first step after the reset out of STATE_INVALID: u {lib.out.u:.6g}, u_safe {u_safe:.6g} "
                  f"+ one sample of integral action {step_i:.6g}: {100 * bump:.4f} % of the range off")
            assert bump <= 0.01 and not lib.out.status & STATUS_STATE_INVALID
        u = float(lib.out.u)
        x = np.array(upd_f(x, u)).ravel()


def test_a_reset_at_an_invalid_reading_keeps_state_invalid_in_c_and_python(designs, libs):
    """_reset(NaN, u) or _reset(y, inf): STATE_INVALID and u_safe on the next step in C and Python; a valid
    _reset then clears it. An operator's u beyond the limits is taken at the nearest limit."""
    d, lib = designs["reactor"], libs["reactor"].lib
    ctrl = d.spec.controller
    lib.init(lib.state)
    assert lib.set_comp(lib.state, 1) == 0  # _py_steps's mode
    for y, u in ((float("nan"), 50.0), (6.0, float("inf")), (2e9, 50.0)):
        s, out = _py_steps(d, reset_state(d, y, u), [(6.0, 35.0)])
        lib.reset_fn(lib.state, y, u)
        lib.step_fn(lib.state, 6.0, 35.0, ctypes.byref(lib.out))
        assert int(out[4]) == lib.out.status == STATUS_STATE_INVALID
        assert float(out[1]) == lib.out.u == ctrl.safe_input
    s0 = reset_state(d, 6.0, 1e12)  # beyond u_max: at u_max
    assert s0[layout(d).u_prev] == ctrl.u_max and np.all(np.isfinite(s0))
    s, out = _py_steps(d, s0, [(6.0, 35.0)])
    lib.reset_fn(lib.state, 6.0, 1e12)
    lib.step_fn(lib.state, 6.0, 35.0, ctypes.byref(lib.out))
    assert not lib.out.status & STATUS_STATE_INVALID and int(out[4]) == lib.out.status
    assert abs(float(out[1]) - lib.out.u) <= 1e-9 * (ctrl.u_max - ctrl.u_min)
