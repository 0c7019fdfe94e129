"""Fault-scenario campaign: what the compensation buys, case by case, with and without FTC.

The cases are built from a spec's first scenario (its reference and length): step,
ramp, sinusoidal and intermittent sensor faults; measurement noise at several levels;
an initial-state mismatch; a fault that starts during a reference change. Each case
runs with and without compensation, plus a fault-free run of the same mode to measure
the deviation that the fault causes.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .design import Design
from .reference import Trajectory, simulate
from .spec import FaultSignal, Scenario


@dataclass(frozen=True)
class CaseResult:
    """Figures of one case. RMS and peaks are taken from the fault's start to the end of the run."""

    spec: str
    case: str
    description: str
    rms_ftc: float  # RMS of y_true - y_ref with compensation
    rms_nominal: float  # the same without compensation
    peak_ftc: float  # max |y_true - y_true(fault-free run)| with compensation
    peak_nominal: float
    f_hat_rms: float  # RMS of f_hat - f with compensation
    switches: int  # changes of the active controller with compensation


def campaign_cases(d: Design) -> list[tuple[Scenario, str]]:
    """The campaign's scenarios for a design, each with a one-line description."""
    spec = d.spec
    base = spec.scenarios[0] if spec.scenarios else None
    if base is None:
        raise ValueError("the spec has no scenario to build the campaign from")
    steps = base.steps
    ref = base.reference
    faulted = [s for s in spec.scenarios if s.fault is not None]
    mag = abs(faulted[0].fault.magnitude) if faulted else 0.1 * max(abs(v) for _, v in ref) or 0.1
    start = faulted[0].fault.start if faulted else steps // 2
    span = max(abs(v) for _, v in ref) or 1.0
    period = max(steps / 8.0, 8.0)
    change = next((k for k, _ in ref if k > 0), steps // 2)
    x0 = tuple(0.2 * span / max(1.0, float(np.abs(m.C).sum())) * np.ones(m.n) for m in spec.partial_models)

    def case(name: str, fault: FaultSignal | None, noise: float = 0.0, x: tuple | None = None) -> Scenario:
        return dataclasses.replace(base, name=name, fault=fault, noise_std=noise, seed=7, x0=x)

    step = FaultSignal("step", start, mag)
    out = [
        (case("step", step), f"sensor step of {mag:g} at k = {start}"),
        (case("ramp", FaultSignal("ramp", start, mag, duration=max(1, steps // 6))),
         f"ramp to {mag:g} over {max(1, steps // 6)} samples from k = {start}"),
        (case("sine", FaultSignal("sine", start, mag, period=period)),
         f"sinusoid of amplitude {mag:g}, period {period:g} samples, from k = {start}"),
        (case("intermittent", FaultSignal("intermittent", start, mag, period=period, duty=0.3)),
         f"fault of {mag:g} on 30% of every {period:g} samples from k = {start}"),
    ]
    for level in (0.005, 0.02, 0.05):
        out.append((case(f"step_noise_{level:g}", step, noise=level * span),
                    f"sensor step with noise std {level * span:.3g} ({100 * level:g}% of the reference)"))
    out.append((case("step_mismatch", step, x=x0), "sensor step; plant starts away from the observer"))
    out.append((case("fault_at_reference_change", FaultSignal("step", change, mag)),
                f"sensor step at k = {change}, when the reference changes"))
    return out


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0


def run_case(d: Design, scenario: Scenario, description: str) -> tuple[CaseResult, Trajectory, Trajectory]:
    """One case: with and without compensation, and the fault-free runs of both modes."""
    start = scenario.fault.start if scenario.fault else 0
    after = slice(start, scenario.steps)
    ftc, nom = simulate(d, scenario, ftc=True), simulate(d, scenario, ftc=False)
    clean = dataclasses.replace(scenario, fault=None)
    ftc0, nom0 = simulate(d, clean, ftc=True), simulate(d, clean, ftc=False)
    res = CaseResult(
        d.spec.name, scenario.name, description,
        _rms(ftc.y_true[after] - ftc.y_ref[after]), _rms(nom.y_true[after] - nom.y_ref[after]),
        float(np.max(np.abs(ftc.y_true[after] - ftc0.y_true[after]))),
        float(np.max(np.abs(nom.y_true[after] - nom0.y_true[after]))),
        _rms(ftc.f_hat[after] - ftc.f[after]), int(np.count_nonzero(np.diff(ftc.active))))
    return res, ftc, nom


def run_campaign(d: Design, plot_dir: Path | None = None) -> list[CaseResult]:
    """Every case of :func:`campaign_cases`; with ``plot_dir``, one PNG per case."""
    from .plots import plot_run

    results = []
    for scenario, description in campaign_cases(d):
        res, ftc, nom = run_case(d, scenario, description)
        results.append(res)
        if plot_dir is not None:
            plot_dir.mkdir(parents=True, exist_ok=True)
            plot_run(ftc, nom, plot_dir / f"{d.spec.name}_{scenario.name}.png",
                     f"{d.spec.name}: {scenario.name} ({description})", 0)
    return results


def report_markdown(results: list[CaseResult], plot_prefix: str | None = None) -> str:
    """The campaign table as Markdown (docs/campaign.md)."""
    lines = ["# Fault-scenario campaign", "",
             "Written by `mmdesign campaign` (`make campaign`); do not edit by hand.", "",
             "Figures are taken from the fault's start to the end of the run. *Tracking RMS*: of",
             "y_true - y_ref. *Peak deviation*: max |y_true - y_true of the same run without the fault|,",
             "i.e. what the fault itself does to the loop. *f-hat RMS*: of f-hat - f, with compensation.",
             "*Switches*: changes of the active controller, with compensation.", ""]
    for spec in dict.fromkeys(r.spec for r in results):
        lines += [f"## {spec}", "",
                  "| case | what | tracking RMS, FTC | tracking RMS, no FTC | peak deviation, FTC | "
                  "peak deviation, no FTC | f-hat RMS | switches |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in (r for r in results if r.spec == spec):
            lines.append(f"| {r.case} | {r.description} | {r.rms_ftc:.3g} | {r.rms_nominal:.3g} | "
                         f"{r.peak_ftc:.3g} | {r.peak_nominal:.3g} | {r.f_hat_rms:.3g} | {r.switches} |")
        lines.append("")
        if plot_prefix is not None:
            for r in (r for r in results if r.spec == spec):
                lines.append(f"![{spec} {r.case}]({plot_prefix}/{spec}_{r.case}.png)")
            lines.append("")
    return "\n".join(lines)
