"""Stage 7: the compiled C against the Python reference, in closed loop, sample by sample.

Each scenario runs twice per compensation mode, once with the C controller and
once with the Python reference, against the same plant and the same fault and
noise sequences. A signal passes when max_k |c - py| <= tol * scale, where scale is
the range of the Python signal, floored at 1e-3 of its channel's span (u: u_max -
u_min; estimates: the output span) so that a signal that stays at zero is judged
in its channel's units. ``active`` must be identical at every sample.

Double builds are held to TOLERANCE = 1e-9 with no tie allowance. A float build
(``precision="float"``) is held to :func:`float_tolerance` of the design, and a
differing ``active`` is excused only at a sample k whose deciding criteria
J_i(k-1) of the Python run are within the relative FLOAT_TIE_MARGIN (the two smallest,
or the candidate and the hysteresis threshold); both come from the error analysis in
docs/firmware.md.
"""
from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass, field

import numpy as np

from . import progress
from .build import CompiledController, compiled_controller
from .codes import UNIT_ROUNDOFF
from .design import Design
from .errors import DesignError
from .reference import Plant, Trajectory, modes, simulate, simulate_with

TOLERANCE = 1e-9

FLOAT_TOLERANCE_CAP = 1e-4
"""The largest float tolerance the firmware issue allows (relative to the signal range)."""
FLOAT_ROUNDING_FACTOR = 16.0
"""Per-sample rounding contributions, in units of u, times the safety factor (docs/firmware.md)."""
FLOAT_TIE_MARGIN = 1e-3
"""Relative tie margin on the criteria J_i for float builds (docs/firmware.md)."""


def float_amplification(d: Design) -> float:
    """kappa = 1 / (1 - rho*): how many samples a per-sample rounding error persists.

    rho* is the slowest certified contraction of the loop: the observer error contracts by
    sqrt(1 - 2 alpha) per sample in the X-norm (eq. (23)); each LQ closed loop
    A_ai - B_ai K_i by its spectral radius. See docs/firmware.md.
    """
    rho = max([float(np.sqrt(1.0 - 2.0 * d.observer.alpha))] + [float(b.spectral_radius) for b in d.bank])
    return 1.0 / (1.0 - rho)


def float_tolerance(d: Design) -> float:
    """Tolerance of a float build relative to the signal range: min(1e-4, 16 kappa u)."""
    return min(FLOAT_TOLERANCE_CAP, FLOAT_ROUNDING_FACTOR * float_amplification(d) * UNIT_ROUNDOFF["float"])


def tolerances(d: Design, precision: str) -> tuple[float, float]:
    """(tolerance, tie margin) of a build of ``precision``: (1e-9, 0) in double."""
    if precision == "float":
        return float_tolerance(d), FLOAT_TIE_MARGIN
    return TOLERANCE, 0.0


@dataclass(frozen=True)
class SignalCheck:
    signal: str
    max_abs: float
    scale: float
    first_over: int | None = None  # first sample k where |c - py| > tolerance * scale (or is not finite)
    first_over_abs: float = 0.0  # |c - py| at that sample

    @property
    def relative(self) -> float:
        return self.max_abs / self.scale


@dataclass
class RunCheck:
    scenario: str
    ftc: bool | str  # the compensation mode: True (always), False (off) or 'gated'
    signals: list[SignalCheck]
    active_mismatches: int
    tolerance: float
    tie_margin: float = 0.0
    ties_excused: int = 0  # samples where active differs at a tie of J(k-1) (not counted as mismatches)
    first_mismatch: int | None = None  # first sample where active differs, not excused by a tie

    @property
    def ok(self) -> bool:
        return self.active_mismatches == 0 and all(s.relative <= self.tolerance for s in self.signals)

    seconds: float = 0.0  # wall time of the C and Python runs and their comparison

    @property
    def mode(self) -> str:
        """The compensation mode as ``modes`` names it: always, off or gated."""
        return self.ftc if isinstance(self.ftc, str) else ("always" if self.ftc else "off")

    def worst(self) -> SignalCheck:
        return max(self.signals, key=lambda s: s.relative)

    def first_failure(self) -> tuple[int, str] | None:
        """The first sample k where the run leaves its tolerance, and what happened there."""
        events = [(s.first_over, f"{s.signal}: |C - Python| = {s.first_over_abs:.3g} > tolerance * scale = "
                   f"{self.tolerance:.3g} * {s.scale:.3g}") for s in self.signals if s.first_over is not None]
        if self.first_mismatch is not None:
            events.append((self.first_mismatch, "active: the C applies another controller than Python"))
        return min(events, key=lambda e: e[0]) if events else None


@dataclass
class VerifyReport:
    name: str
    runs: list[RunCheck] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.runs) and all(r.ok for r in self.runs)

    def worst(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for r in self.runs:
            for s in r.signals:
                out[s.signal] = max(out.get(s.signal, 0.0), s.relative)
        return out

    def text(self) -> str:
        lines = [f"verify '{self.name}': C against the Python reference, tolerance {self.runs[0].tolerance:g} "
                 "relative to each signal's range" if self.runs else f"verify '{self.name}': no scenario to run"]
        if self.runs and self.runs[0].tie_margin > 0:
            lines[0] += f" (float build; active may differ only at ties of J within {self.runs[0].tie_margin:g})"
        for r in self.runs:
            worst = max(r.signals, key=lambda s: s.relative)
            label = mode_label(r.ftc)
            lines.append(f"  {'PASS' if r.ok else 'FAIL'} {r.scenario} ({label}): "
                         + ", ".join(f"{s.signal} {s.max_abs:.3g}" for s in r.signals if not s.signal.startswith("xhat"))
                         + f", xhat max {max(s.max_abs for s in r.signals if s.signal.startswith('xhat')):.3g}"
                         + f"; worst relative {worst.relative:.3g} ({worst.signal}); active mismatches "
                         + f"{r.active_mismatches}" + (f", ties excused {r.ties_excused}" if r.tie_margin > 0 else ""))
        if self.runs and self.runs[0].tie_margin > 0:
            worst = self.worst()
            grouped = {k: max((v for name, v in worst.items() if name == k or name.startswith(k + "_")), default=None)
                       for k in ("u", "y_true", "f_hat")}  # MIMO channels are u_0, u_1, ...
            lines.append("  worst relative deviations: " + ", ".join(
                f"{k} {v:.3g}" for k, v in grouped.items() if v is not None)
                + (f", xhat {max(v for k, v in worst.items() if k.startswith('xhat')):.3g}"
                   if any(k.startswith("xhat") for k in worst) else "")
                + f" (tolerance {self.runs[0].tolerance:.3g})")
        lines.append("verified" if self.ok else "VERIFICATION FAILED")
        return "\n".join(lines)


def tie_samples(py: Trajectory, tie_margin: float, hysteresis: float = 0.0) -> np.ndarray:
    """Samples k whose supervisor decision is a tie in the Python run, judged on J(k-1):

    * the candidate: the two smallest J_i(k-1) differ by at most ``tie_margin`` times the
      larger of them (J(-1) = 0, so k = 0 is a tie);
    * the switch, when the candidate is not the applied controller a = active(k-1): its J is
      within ``tie_margin`` of the threshold (1 - hysteresis) J_a(k-1), relative to the larger.
    """
    steps = len(py.active)
    ties = np.zeros(steps, dtype=bool)
    if tie_margin <= 0 or steps == 0 or py.J.shape[1] < 2:
        return ties
    J_prev = np.vstack([np.zeros((1, py.J.shape[1])), py.J[:-1]])
    Js = np.sort(J_prev, axis=1)
    ties |= (Js[:, 1] - Js[:, 0]) <= tie_margin * np.abs(Js[:, 1])
    a_prev = np.concatenate([[0], py.active[:-1]]).astype(int)
    cand = np.argmin(J_prev, axis=1)
    threshold = (1.0 - hysteresis) * J_prev[np.arange(steps), a_prev]
    best = J_prev[np.arange(steps), cand]
    ties |= (cand != a_prev) & (np.abs(best - threshold) <= tie_margin * np.maximum(np.abs(best), np.abs(threshold)))
    return ties


SIGNALS = ("u", "f_hat", "y_true", "xhat")


def compare(py: Trajectory, c: Trajectory, d: Design, tolerance: float = TOLERANCE, tie_margin: float = 0.0,
            signals: tuple[str, ...] = SIGNALS, magnitude: bool = False) -> RunCheck:
    """Largest differences per signal between two runs of the same scenario.

    With ``magnitude`` (float builds), a signal is judged relative to the larger of its range and
    the magnitude of what it is computed from (:func:`magnitudes`): a float carries an error
    proportional to its size, not to its range (docs/firmware.md, "Error analysis").

    ``signals`` selects the compared channels (``"xhat"`` stands for every x-hat entry), for
    runs that record only some (the PIL harness prints u, f_hat, active and y_true). With
    ``tie_margin`` > 0, a differing ``active`` at a tie of J(k-1) (:func:`tie_samples`, with the
    spec's hysteresis) is counted in ``ties_excused`` instead of ``active_mismatches``.
    """
    ctrl = d.spec.controller
    out_span = max(float(np.ptp(np.concatenate([py.y_true, py.y_ref]))), 1e-300)
    pairs = [("u", py.u, c.u, ctrl.u_max - ctrl.u_min), ("f_hat", py.f_hat, c.f_hat, out_span),
             ("y_true", py.y_true, c.y_true, out_span)]
    pairs = [p for p in pairs if p[0] in signals]
    if "xhat" in signals:
        pairs += [(f"xhat_{j}", py.xhat[:, j], c.xhat[:, j], out_span) for j in range(py.xhat.shape[1])]
    checks = []
    sizes = magnitudes(py) if magnitude else {}
    for name, a, b, span in pairs:
        scale = max(float(np.ptp(a)), 1e-3 * span, sizes.get(name, 0.0))
        if len(a) != len(b):
            checks.append(SignalCheck(name, float("inf"), scale, min(len(a), len(b)), float("inf")))
            continue
        diff = np.abs(a - b)
        max_abs = float(np.max(diff)) if np.all(np.isfinite(diff)) else float("inf")
        over = np.flatnonzero(~(diff / scale <= tolerance))  # as RunCheck.ok judges; NaN is over
        first = int(over[0]) if over.size else None
        checks.append(SignalCheck(name, max_abs, scale, first, float(diff[first]) if first is not None else 0.0))
    if len(py.active) != len(c.active):
        return RunCheck(py.meta.get("scenario", ""), _mode(py.meta.get("ftc")), checks, len(py.active),
                        tolerance, tie_margin, first_mismatch=min(len(py.active), len(c.active)))
    differs = py.active != c.active
    excused = differs & tie_samples(py, tie_margin, d.spec.supervisor.hysteresis)
    counted = np.flatnonzero(differs & ~excused)
    return RunCheck(py.meta.get("scenario", ""), _mode(py.meta.get("ftc")), checks,
                    int(counted.size), tolerance, tie_margin, int(np.sum(excused)),
                    int(counted[0]) if counted.size else None)


def magnitudes(py: Trajectory) -> dict[str, float]:
    """The size of what each compared signal is computed from, for the float rule of :func:`compare`:
    u, y_true and each state estimate their own largest |value|; f-hat (also the last entry of
    x-hat) the largest |y_meas|, since the observer computes it from the measured output
    (f-hat ~ y - y-hat: a difference of output-sized numbers)."""
    y = float(np.max(np.abs(py.y_meas)))
    n1 = py.xhat.shape[1]
    out = {"u": float(np.max(np.abs(py.u))), "y_true": float(np.max(np.abs(py.y_true))), "f_hat": y}
    out.update({f"xhat_{j}": float(np.max(np.abs(py.xhat[:, j]))) if j < n1 - 1 else y for j in range(n1)})
    return out


def build_precision(controller: CompiledController | None, d: Design, precision: str | None = None) -> str:
    """The precision under test: explicit, else that of the compiled library, else the spec's."""
    if precision:
        return precision
    if controller is not None:
        return "float" if controller.lib.real is ctypes.c_float else "double"
    return d.spec.precision


def mode_label(ftc: bool | str) -> str:
    """The compensation mode as the spec and the CLI name it: off, always or gated (a run records
    True/False for always/off)."""
    return ftc if isinstance(ftc, str) else ("always" if ftc else "off")


def _mode(ftc) -> bool | str:
    """The mode as recorded in a run: True/False for always/off, 'gated' as is."""
    if isinstance(ftc, str):
        return {"always": True, "off": False}.get(ftc, ftc)
    return bool(ftc)


def verify_design(d: Design, controller: CompiledController | None = None, plant: Plant | None = None,
                  tolerance: float | None = None, *, precision: str | None = None,
                  tie_margin: float | None = None) -> VerifyReport:
    """Run every scenario with and without compensation, C against Python.

    The tolerance and the tie margin default to those of the build's precision
    (:func:`tolerances`): 1e-9 and none in double, the documented float ones in float.
    """
    precision = build_precision(controller, d, precision)
    controller = controller or compiled_controller(d, precision)
    default_tol, default_tie = tolerances(d, precision)
    tolerance = default_tol if tolerance is None else tolerance
    tie_margin = default_tie if tie_margin is None else tie_margin
    report = VerifyReport(d.spec.name)
    for sc in progress.iterate(d.spec.scenarios, f"verify {d.spec.name}", unit="scenario"):
        for mode in modes(d):  # always, off, and gated when the design has a detector
            start = time.perf_counter()
            py = simulate(d, sc, ftc=mode, plant=plant)
            check_reference_is_insensitive(d, sc, mode, plant, py, default_tol, precision)
            c = simulate_with(controller, d, sc, ftc=mode, plant=plant)
            run = compare(py, c, d, tolerance, tie_margin, magnitude=precision == "float")
            run.seconds = time.perf_counter() - start
            report.runs.append(run)
    return report


PROBE = 1e-12  # relative change of the reference in the sensitivity probe
ROUNDING_MARGIN = 10.0  # rounding errors accumulated over a run, in unit roundoffs


def check_reference_is_insensitive(d: Design, scenario, mode, plant: Plant | None, py: Trajectory,
                                   tolerance: float, precision: str = "double") -> float:
    """Run the reference again with the reference signal changed by 1e-12 of its size. In a closed
    loop that is stable along the run the change stays of that order; where it grows beyond a tenth
    of the tolerance, rounding differences grow the same way, so no implementation can match the
    reference sample by sample: that is a design problem (exit 3), not a C one. Returns the gain
    (growth per unit of relative change); refused when gain * 10 unit roundoffs > tolerance."""
    import dataclasses

    span = max(max(abs(v) for _, v in scenario.reference), 1.0)
    ref = tuple((k, v * (1.0 + PROBE) + PROBE * span) for k, v in scenario.reference)
    probe = simulate(d, dataclasses.replace(scenario, reference=ref), ftc=mode, plant=plant)
    u_span = d.spec.controller.u_max - d.spec.controller.u_min
    gain = float(np.max(np.abs(probe.u - py.u))) / u_span / PROBE
    refuse_sensitive(gain, scenario.name, mode, tolerance, precision)
    return gain


def refuse_sensitive(gain: float, scenario: str, mode, tolerance: float, precision: str) -> None:
    """The verdict of the sensitivity probe (:func:`check_reference_is_insensitive`, and its MIMO twin):
    refused (exit 3) when ``gain`` * 10 unit roundoffs exceeds the tolerance."""
    # the build rounds at its unit roundoff, the double reference at its own
    unit = UNIT_ROUNDOFF[precision] + UNIT_ROUNDOFF["double"]
    if not np.isfinite(gain) or gain * ROUNDING_MARGIN * unit > tolerance:
        label = mode_label(mode)
        raise DesignError(
            f"the closed loop of scenario '{scenario}' ({label}) is not stable along the run: it amplifies "
            f"a small change of the reference {gain:.2g} times, so rounding differences grow the same way and "
            "the C cannot be verified sample by sample. Make the loop gentler (larger controller.R or smaller "
            "controller.Q), the blending smoother (larger activation.sigma), or the scenario milder")


verify_spec = verify_design
