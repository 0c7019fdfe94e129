"""The MIMO C's sensor-loss guard, manual mode (``<name>_track``) and ``<name>_reset`` (issue 19), against
their Python twins (mmdesign.reference_mimo): the same y fed to both, sample by sample, u, f-hat, x-hat equal
to 1e-9 and ``active``, ``status`` and ``detected`` identical; on the duo (gated, every mode) and on a
perturbed plant it was not designed on."""
from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from mmdesign.build_mimo import compiled_mimo
from mmdesign.codes import (STATUS_ESTIMATE_INVALID, STATUS_INPUT_INVALID, STATUS_SENSOR_LOST,
                            STATUS_STATE_INVALID)
from mmdesign.model_mimo import MimoPlant, build_mimo_multimodel
from mmdesign.reference_mimo import (controller_step_mimo, controller_track_mimo, initial_state_mimo,
                                     reset_state_mimo)
from mmdesign.spec import parse_spec
from mmdesign.verify import TOLERANCE

from .conftest import require_tool
from .test_codegen_mimo import GATED_DUO
from .test_mimo import DUO

GUARD = ("  u_initial: 0\n", "  u_initial: 0\n  max_hold: 10\n  u_safe: [0.5, -0.5]\n")


@pytest.fixture(scope="module")
def guarded():
    from mmdesign.pipeline import design

    require_tool("gcc")
    d = design(parse_spec(DUO.replace(*GATED_DUO).replace(*GUARD), "duo.yaml"))
    return d, compiled_mimo(d)


def _perturbed(d):
    """The duo's multimodel with every A_i scaled by 1.04 and B_i by 0.95: a plant the design did not see."""
    models = tuple(dataclasses.replace(m, A=1.04 * m.A, B=0.95 * m.B) for m in d.spec.partial_models)
    return MimoPlant(build_mimo_multimodel(dataclasses.replace(d.spec, partial_models=models)))


def _run(d, lib, mode: str, events: dict, steps: int = 300, plant=None, noise: float = 0.002):
    """Python and C side by side on the same y (the plant driven by Python's u); ``events`` per sample k:
    ('y', j) y_j NaN, ('yinf', j) y_j beyond the limit, ('ref', j) reference j NaN, ('track', u) manual mode,
    ('reset',) a reset at the sample's y and the last u, ('corrupt',) z[0] = NaN in both states. Returns the
    rows (k, Python output, C output), the C output None for a manual sample."""
    mm = d.mm
    plant = plant or MimoPlant(mm)
    sc = d.spec.scenarios[0]
    refs = np.asarray(sc.reference_signal(), dtype=float).reshape(sc.steps, -1)
    rng = np.random.default_rng(7)
    x = plant.initial_state(sc)
    u_prev = np.zeros(mm.m)
    s = initial_state_mimo(d)
    lib.reset(mode)
    rows = []
    for k in range(steps):
        y = plant.output(x, u_prev) + noise * rng.standard_normal(mm.p)
        r = refs[k].copy()
        ev = events.get(k, ())
        if ev and ev[0] == "y":
            y[ev[1]] = np.nan
        if ev and ev[0] == "yinf":
            y[ev[1]] = 2.0 * d.spec.controller.input_limit
        if ev and ev[0] == "ref":
            r[ev[1]] = np.nan
        if ev and ev[0] == "reset":
            s = reset_state_mimo(d, y, u_prev)
            lib.reset_at(y, u_prev)
        if ev and ev[0] == "corrupt":
            s = dataclasses.replace(s, z=np.where(np.arange(s.z.size) == 0, np.nan, s.z))
            ctypes.cast(lib.lib.state, ctypes.POINTER(lib.lib.real))[0] = float("nan")  # z[0], the first field
        if ev and ev[0] == "track":
            s, o = controller_track_mimo(d, s, y, np.asarray(ev[1], dtype=float), mode)
            lib.track(y, np.asarray(ev[1], dtype=float))
            rows.append((k, o, None))
        else:
            s, o = controller_step_mimo(d, s, y, r, mode)
            rows.append((k, o, lib.step(y, r)))
        u_prev = np.array(o.u, dtype=float)
        x = plant.update(x, u_prev)
    return rows


def _same(d, rows) -> None:
    """C = Python to 1e-9 (u against each input's span, f-hat and x-hat against 1) with active, status and
    detected identical at every automatic sample."""
    span = np.broadcast_to(np.asarray(d.spec.controller.u_max, float) - np.asarray(d.spec.controller.u_min, float),
                           (d.mm.m,))
    for k, py, c in rows:
        if c is None:
            continue
        assert (py.active, py.status, py.detected) == (c.active, c.status, c.detected), k
        assert np.all(np.abs(py.u - c.u) <= TOLERANCE * span), k
        assert np.max(np.abs(py.f_hat - c.f_hat)) <= TOLERANCE and np.max(np.abs(py.xhat - c.xhat)) <= TOLERANCE, k


@pytest.mark.parametrize("mode", ["always", "off", "gated"])
def test_a_short_gap_of_one_sensor_is_bridged_by_the_prediction_in_c_and_python(guarded, mode):
    d, lib = guarded
    events = {k: ("y", 1) for k in range(150, 158)} | {160: ("yinf", 0), 120: ("ref", 0)}
    rows = _run(d, lib, mode, events)
    _same(d, rows)
    status = np.array([py.status for _, py, _ in rows])
    lost = np.array([k in events and events[k][0] in ("y", "yinf") for k, _, _ in rows])
    assert np.all(status[lost] & STATUS_INPUT_INVALID) and np.all(status[lost] & STATUS_ESTIMATE_INVALID)
    assert status[120] == STATUS_INPUT_INVALID  # an invalid reference: its last valid value, nothing else
    assert not np.any(status & STATUS_SENSOR_LOST)
    assert not np.any(status[:150] & STATUS_ESTIMATE_INVALID) and np.flatnonzero(status[:150] & STATUS_INPUT_INVALID) == [120]
    assert status[158] & STATUS_ESTIMATE_INVALID  # recovering after the gap
    u = np.array([py.u for _, py, _ in rows])
    assert np.all(np.isfinite(u)) and np.max(np.abs(u[150:158] - u[149])) < 0.5  # no kick from the gap


def test_a_gap_longer_than_max_hold_latches_sensor_lost_and_u_safe_until_reset_in_c_and_python(guarded):
    d, lib = guarded
    hold = d.spec.controller.max_hold
    events = {k: ("y", 0) for k in range(100, 100 + hold + 5)} | {200: ("reset",)}
    rows = _run(d, lib, "gated", events)
    _same(d, rows)
    status = np.array([py.status for _, py, _ in rows])
    u = np.array([py.u for _, py, _ in rows])
    latched = slice(100 + hold - 1, 200)
    assert np.all(status[latched] & STATUS_SENSOR_LOST) and not np.any(status[:latched.start] & STATUS_SENSOR_LOST)
    assert np.all(u[latched] == np.array([0.5, -0.5]))
    assert not np.any(status[200:] & STATUS_SENSOR_LOST)  # the reset clears it
    assert np.max(np.abs(u[201] - u[199])) < 1.0 and np.all(np.isfinite(u[200:]))


def test_a_corrupted_state_gives_u_safe_and_state_invalid_until_reset_in_c_and_python(guarded):
    d, lib = guarded
    rows = _run(d, lib, "always", {120: ("corrupt",), 140: ("reset",)})
    _same(d, rows)
    status = np.array([py.status for _, py, _ in rows])
    assert np.all(status[120:140] == STATUS_STATE_INVALID) and not np.any(status[140:] & STATUS_STATE_INVALID)
    assert all(np.array_equal(py.u, [0.5, -0.5]) and not np.any(py.f_hat) for _, py, _ in rows[120:140])


@pytest.mark.parametrize("perturbed", [False, True])
def test_manual_mode_then_automatic_is_bumpless_in_c_and_python(guarded, perturbed):
    """50 samples of manual mode at u_applied, then automatic: the first automatic u is within a few
    percent of the span of u_applied, on the design's plant and on a perturbed one; C = Python throughout."""
    d, lib = guarded
    u_man = np.array([0.6, 0.3])
    events = {k: ("track", u_man) for k in range(80, 130)}
    plant = _perturbed(d) if perturbed else None
    rows = _run(d, lib, "always", events, plant=plant)
    _same(d, rows)
    first = rows[130][1].u
    assert np.all(np.abs(first - u_man) <= 0.05 * np.abs(u_man).max()), first
    # not vacuous: without manual mode the loop is far from u_applied at that sample
    free = _run(d, lib, "always", {}, plant=plant)
    assert np.max(np.abs(free[130][1].u - u_man)) > 10 * np.max(np.abs(first - u_man))


def test_track_takes_a_bad_u_applied_as_the_last_u_and_a_reset_at_a_bad_reading_stays_invalid(guarded):
    d, lib = guarded
    events = {80: ("track", [np.nan, 0.2]), 81: ("track", [np.inf, 0.2])}
    rows = _run(d, lib, "always", events, steps=120)
    _same(d, rows)
    assert rows[80][1].status & STATUS_INPUT_INVALID and rows[80][1].u[0] == rows[79][1].u[0]
    s = reset_state_mimo(d, np.array([np.nan, 0.0]), np.zeros(2))
    assert s.invalid
    lib.reset("always")
    lib.reset_at(np.array([np.nan, 0.0]), np.zeros(2))
    c = lib.step(np.zeros(2), np.zeros(2))
    assert c.status == STATUS_STATE_INVALID and np.array_equal(c.u, [0.5, -0.5])
    assert controller_step_mimo(d, s, np.zeros(2), np.zeros(2))[1].status == STATUS_STATE_INVALID
