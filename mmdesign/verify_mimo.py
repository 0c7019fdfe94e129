"""Stage 7 for a MIMO spec (issue 19): the compiled MIMO C against the Python reference, in closed loop.

Each scenario runs once per compensation mode (always, off, and gated with a calibrated detector)
with the C controller and once with :func:`mmdesign.reference_mimo.controller_step_mimo`, through the
same loop (:func:`closed_loop_mimo`: the same plant, fault, disturbance and noise sequences as
:func:`mmdesign.reference_mimo.simulate_mimo`, which a test checks sample for sample). The rule of
:mod:`mmdesign.verify`: a signal passes when max_k |C - Python| <= tol * scale, the scale its range
floored at 1e-3 of its channel's span (u_l: u_max,l - u_min,l; the estimates and outputs: the span of
the outputs and references); ``active`` and the ``detected`` bit masks must be identical at every
sample. Double builds are held to 1e-9; float builds to :func:`mmdesign.verify.float_tolerance`,
judged against the larger of range and magnitude as in SISO, a differing ``active`` excused only at
a tie of J(k-1).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import progress
from .build_mimo import CompiledMimo, compiled_mimo
from .design.mimo import MimoDesign
from .errors import DesignError
from .model_mimo import MimoPlant
from .reference_mimo import MimoTrajectory, controller_step_mimo, initial_state_mimo
from .spec import Scenario
from .verify import PROBE, RunCheck, SignalCheck, VerifyReport, refuse_sensitive, tie_samples, tolerances


@dataclass
class MimoRun:
    """One closed-loop MIMO run through :func:`closed_loop_mimo`, one row per sample k."""

    scenario: str
    ftc: str
    y_ref: np.ndarray  # steps x p_t
    y_meas: np.ndarray  # steps x p
    y_true: np.ndarray  # steps x p
    u: np.ndarray  # steps x m
    f_hat: np.ndarray  # steps x q
    xhat: np.ndarray  # steps x (n + q)
    u_i: np.ndarray  # steps x Nm x m
    J: np.ndarray  # steps x Nm
    active: np.ndarray  # steps
    detected: np.ndarray  # steps: bit masks
    status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    f: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # steps x q: the sensor faults applied
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # steps x n: the plant's state

    def trajectory(self, backend: str) -> MimoTrajectory:
        """The run as the reference's :class:`~mmdesign.reference_mimo.MimoTrajectory` (its CSV columns)."""
        return MimoTrajectory(self.y_ref, self.y_meas, self.y_true, self.u, self.f, self.f_hat, self.active, self.xhat,
                              self.x, {"backend": backend, "scenario": self.scenario, "ftc": self.ftc},
                              self.detected if self.ftc == "gated" else None)


def _columns(a, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, 1) * np.ones((1, width)) if a.ndim == 1 else a


Stepper = Callable[[np.ndarray, np.ndarray], tuple]
"""One sample of a controller: (y_meas, y_ref of the tracked outputs) -> (u, f_hat, active, xhat, u_i,
J, detected, status)."""


def python_stepper(d: MimoDesign, ftc: str) -> Stepper:
    """The Python reference as a :data:`Stepper` (status: the C's bits, mmdesign.codes.STATUS)."""
    state = [initial_state_mimo(d)]

    def step(y: np.ndarray, y_ref: np.ndarray) -> tuple:
        state[0], o = controller_step_mimo(d, state[0], y, y_ref, ftc)
        return o.u, o.f_hat, o.active, o.xhat, o.u_i, o.J, o.detected, o.status
    return step


def c_stepper(lib: CompiledMimo, ftc: str) -> Stepper:
    """The compiled C as a :data:`Stepper`, from ``<name>_init`` and the mode ``ftc``."""
    lib.reset(ftc)

    def step(y: np.ndarray, y_ref: np.ndarray) -> tuple:
        o = lib.step(y, y_ref)
        return o.u, o.f_hat, o.active, o.xhat, o.u_i, o.J, o.detected, o.status
    return step


def closed_loop_mimo(d: MimoDesign, scenario: Scenario, step: Stepper, ftc: str, plant=None) -> MimoRun:
    """The loop of :func:`mmdesign.reference_mimo.simulate_mimo` around any controller ``step``: the
    plant (default the multimodel) from its initial state, y_meas = y_true + F f + v, u + d applied."""
    mm = d.mm
    plant = plant or MimoPlant(mm)
    y_ref = _columns(scenario.reference_signal(), len(mm.tracked))
    f = _columns(scenario.fault_signal(), mm.q)
    dist = _columns(scenario.disturbance_signal(), mm.m)
    noise = _columns(scenario.noise_signal(mm.p), mm.p)
    x = plant.initial_state(scenario)
    u_prev = np.broadcast_to(np.asarray(d.spec.controller.u_initial, dtype=float), (mm.m,)).astype(float)
    rows: dict[str, list] = {k: [] for k in ("y_meas", "y_true", "u", "f_hat", "active", "xhat", "u_i", "J",
                                             "detected", "status", "x")}
    for k in range(scenario.steps):
        rows["x"].append(np.array(x, dtype=float))
        y_true = plant.output(x, u_prev)
        y_meas = y_true + mm.F @ f[k] + noise[k]
        u, f_hat, active, xhat, u_i, J, detected, status = step(y_meas, y_ref[k])
        u_prev = np.array(u, dtype=float)
        x = plant.update(x, u_prev + dist[k])
        for key, v in (("y_meas", y_meas), ("y_true", y_true), ("u", u_prev), ("f_hat", f_hat), ("active", active),
                       ("xhat", xhat), ("u_i", u_i), ("J", J), ("detected", detected), ("status", status)):
            rows[key].append(np.array(v, dtype=float) if key not in ("active", "detected", "status") else int(v))
    arr = {k: np.array(v) for k, v in rows.items()}
    return MimoRun(scenario.name, ftc, y_ref, arr["y_meas"], arr["y_true"], arr["u"], arr["f_hat"], arr["xhat"],
                   arr["u_i"], arr["J"], arr["active"].astype(int), arr["detected"].astype(int),
                   arr["status"].astype(int), f, arr["x"])


def simulate_mimo_c(d: MimoDesign, scenario: Scenario, ftc: str = "always", lib: CompiledMimo | None = None,
                    plant=None) -> MimoTrajectory:
    """A closed-loop run of the generated MIMO C (compiled here unless ``lib``), as the reference's
    trajectory (``simulate --backend c``)."""
    if ftc == "gated" and d.detector is None:
        raise ValueError("compensation 'gated' needs a calibrated detector (a spec with compensation: gated)")
    lib = lib or compiled_mimo(d)
    return closed_loop_mimo(d, scenario, c_stepper(lib, ftc), ftc, plant).trajectory("c")


def modes_mimo(d: MimoDesign) -> tuple[str, ...]:
    return ("always", "off", "gated") if d.detector is not None else ("always", "off")


def _channels(py: MimoRun, c: MimoRun, d: MimoDesign, magnitude: bool) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """(name, Python, C, scale) of every compared channel."""
    ctrl = d.spec.controller
    span_u = np.broadcast_to(np.asarray(ctrl.u_max, dtype=float) - np.asarray(ctrl.u_min, dtype=float), (d.mm.m,))
    out_span = max(float(np.ptp(np.concatenate([py.y_true.ravel(), py.y_ref.ravel()]))), 1e-300)
    y_size = float(np.max(np.abs(py.y_meas)))
    chans = [(f"u_{j}", py.u[:, j], c.u[:, j], float(span_u[j]), float(np.max(np.abs(py.u[:, j]))))
             for j in range(d.mm.m)]
    chans += [(f"f_hat_{j}", py.f_hat[:, j], c.f_hat[:, j], out_span, y_size) for j in range(d.mm.q)]
    chans += [(f"y_true_{j}", py.y_true[:, j], c.y_true[:, j], out_span, float(np.max(np.abs(py.y_true[:, j]))))
              for j in range(d.mm.p)]
    chans += [(f"xhat_{j}", py.xhat[:, j], c.xhat[:, j], out_span,
               float(np.max(np.abs(py.xhat[:, j]))) if j < d.mm.n else y_size) for j in range(py.xhat.shape[1])]
    return [(name, a, b, max(float(np.ptp(a)), 1e-3 * span, size if magnitude else 0.0))
            for name, a, b, span, size in chans]


CHANNELS = ("u", "f_hat", "y_true", "xhat")


def compare_mimo(py: MimoRun, c: MimoRun, d: MimoDesign, tolerance: float, tie_margin: float = 0.0,
                 magnitude: bool = False, channels: tuple[str, ...] = CHANNELS) -> RunCheck:
    """Largest differences per channel (of the groups ``channels``: a run printed by the PIL harness
    has no x-hat); ``active`` and ``detected`` compared sample by sample (a ``detected`` channel of 0/1
    per sample, judged at scale 1, so any difference fails)."""
    checks = []
    for name, a, b, scale in _channels(py, c, d, magnitude):
        if name.rsplit("_", 1)[0] not in channels:
            continue
        diff = np.abs(a - b)
        max_abs = float(np.max(diff)) if np.all(np.isfinite(diff)) else float("inf")
        over = np.flatnonzero(~(diff / scale <= tolerance))
        first = int(over[0]) if over.size else None
        checks.append(SignalCheck(name, max_abs, scale, first, float(diff[first]) if first is not None else 0.0))
    det = (py.detected != c.detected).astype(float)
    over = np.flatnonzero(det > 0)
    checks.append(SignalCheck("detected", float(det.max(initial=0.0)), 1.0, int(over[0]) if over.size else None,
                              1.0 if over.size else 0.0))
    differs = py.active != c.active
    excused = differs & tie_samples(py, tie_margin, d.spec.supervisor.hysteresis)
    counted = np.flatnonzero(differs & ~excused)
    return RunCheck(py.scenario, {"always": True, "off": False}.get(py.ftc, py.ftc), checks, int(counted.size),
                    tolerance, tie_margin, int(np.sum(excused)), int(counted[0]) if counted.size else None)


def verify_mimo(d: MimoDesign, controller: CompiledMimo | None = None, plant=None, *,
                precision: str | None = None) -> VerifyReport:
    """Every scenario in every mode, C against Python (the tolerances of :func:`mmdesign.verify.tolerances`)."""
    precision = precision or d.spec.precision
    controller = controller or compiled_mimo(d, precision)
    tolerance, tie_margin = tolerances(d, precision)  # type: ignore[arg-type]
    report = VerifyReport(d.spec.name)
    for sc in progress.iterate(d.spec.scenarios, f"verify {d.spec.name}", unit="scenario"):
        for mode in modes_mimo(d):
            start = time.perf_counter()
            py = closed_loop_mimo(d, sc, python_stepper(d, mode), mode, plant)
            check_reference_is_insensitive_mimo(d, sc, mode, plant, py, tolerance, precision)
            c = closed_loop_mimo(d, sc, c_stepper(controller, mode), mode, plant)
            run = compare_mimo(py, c, d, tolerance, tie_margin, magnitude=precision == "float")
            run.seconds = time.perf_counter() - start
            report.runs.append(run)
    return report


def check_reference_is_insensitive_mimo(d: MimoDesign, scenario: Scenario, mode: str, plant, py: MimoRun,
                                        tolerance: float, precision: str = "double") -> float:
    """:func:`mmdesign.verify.check_reference_is_insensitive` for a MIMO loop: the reference run again
    with every y_c changed by 1e-12 of its size; refused (exit 3) when the inputs move by more than
    rounding can be matched at (the gain, per unit of relative change and of each input's span)."""
    import dataclasses

    span = max(max(float(np.max(np.abs(v))) for _, v in scenario.reference), 1.0)
    nudge = lambda v: v * (1.0 + PROBE) + PROBE * span  # noqa: E731
    ref = tuple((k, nudge(v) if np.ndim(v) == 0 else tuple(nudge(x) for x in v)) for k, v in scenario.reference)
    probe = closed_loop_mimo(d, dataclasses.replace(scenario, reference=ref), python_stepper(d, mode), mode, plant)
    ctrl = d.spec.controller
    u_span = np.broadcast_to(np.asarray(ctrl.u_max, dtype=float) - np.asarray(ctrl.u_min, dtype=float), (d.mm.m,))
    gain = float(np.max(np.abs(probe.u - py.u) / u_span)) / PROBE
    if gain == 0.0:  # the probe is blind: no input answers the reference (saturated, or y_c not reachable)
        raise DesignError(
            f"the closed loop of scenario '{scenario.name}' ({mode}) does not move any input when the reference "
            "moves (the inputs are saturated throughout, or the reference does not reach them), so its "
            "sensitivity to rounding cannot be measured and the C cannot be verified sample by sample; widen "
            "controller.u_min/u_max, rescale the models (B_i, C_i), or make the scenario reachable")
    refuse_sensitive(gain, scenario.name, mode, tolerance, precision)
    return gain
