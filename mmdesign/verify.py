"""Stage 7: the compiled C against the Python reference, in closed loop, sample by sample.

Each scenario runs twice per compensation mode, once with the C controller and
once with the Python reference, against the same plant and the same fault and
noise sequences. A signal passes when max_k |c - py| <= tol * scale, where scale is
the range of the Python signal, floored at 1e-3 of its channel's span (u: u_max -
u_min; estimates: the output span) so that a signal that stays at zero is judged
in its channel's units. ``active`` must be identical at every sample.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .build import CompiledController, compiled_controller
from .design import Design
from .reference import Plant, Trajectory, simulate, simulate_with

TOLERANCE = 1e-9


@dataclass(frozen=True)
class SignalCheck:
    signal: str
    max_abs: float
    scale: float

    @property
    def relative(self) -> float:
        return self.max_abs / self.scale


@dataclass
class RunCheck:
    scenario: str
    ftc: bool
    signals: list[SignalCheck]
    active_mismatches: int
    tolerance: float

    @property
    def ok(self) -> bool:
        return self.active_mismatches == 0 and all(s.relative <= self.tolerance for s in self.signals)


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
        for r in self.runs:
            worst = max(r.signals, key=lambda s: s.relative)
            lines.append(f"  {'PASS' if r.ok else 'FAIL'} {r.scenario} ({'ftc' if r.ftc else 'no ftc'}): "
                         + ", ".join(f"{s.signal} {s.max_abs:.3g}" for s in r.signals if not s.signal.startswith("xhat"))
                         + f", xhat max {max(s.max_abs for s in r.signals if s.signal.startswith('xhat')):.3g}"
                         + f"; worst relative {worst.relative:.3g} ({worst.signal}); active mismatches "
                         + f"{r.active_mismatches}")
        lines.append("verified" if self.ok else "VERIFICATION FAILED")
        return "\n".join(lines)


def compare(py: Trajectory, c: Trajectory, d: Design, tolerance: float = TOLERANCE) -> RunCheck:
    """Largest differences per signal between two runs of the same scenario."""
    ctrl = d.spec.controller
    out_span = max(float(np.ptp(np.concatenate([py.y_true, py.y_ref]))), 1e-300)
    pairs = [("u", py.u, c.u, ctrl.u_max - ctrl.u_min), ("f_hat", py.f_hat, c.f_hat, out_span),
             ("y_true", py.y_true, c.y_true, out_span)]
    pairs += [(f"xhat_{j}", py.xhat[:, j], c.xhat[:, j], out_span) for j in range(py.xhat.shape[1])]
    checks = []
    for name, a, b, span in pairs:
        scale = max(float(np.ptp(a)), 1e-3 * span)
        diff = np.abs(a - b)
        max_abs = float(np.max(diff)) if np.all(np.isfinite(diff)) else float("inf")
        checks.append(SignalCheck(name, max_abs, scale))
    return RunCheck(py.meta.get("scenario", ""), bool(py.meta.get("ftc")), checks,
                    int(np.sum(py.active != c.active)), tolerance)


def verify_design(d: Design, controller: CompiledController | None = None, plant: Plant | None = None,
                  tolerance: float = TOLERANCE) -> VerifyReport:
    """Run every scenario with and without compensation, C against Python."""
    controller = controller or compiled_controller(d)
    report = VerifyReport(d.spec.name)
    for sc in d.spec.scenarios:
        for ftc in (True, False):
            py = simulate(d, sc, ftc=ftc, plant=plant)
            c = simulate_with(controller, d, sc, ftc=ftc, plant=plant)
            report.runs.append(compare(py, c, d, tolerance))
    return report


verify_spec = verify_design
