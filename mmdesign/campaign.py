"""Fault-scenario campaign: what the compensation buys, case by case, with and without FTC.

(The Monte Carlo campaign over drawn plants is :mod:`mmdesign.campaign_engine`.)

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

from . import progress
from .design import Design
from .reference import Trajectory, simulate
from .switching import of_run
from .spec import FaultSignal, Scenario, Spec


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
    dominant_share: float  # share of the settled samples on the dominant model's controller, with compensation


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
    change = next((k for k, _ in ref if k > 0), steps // 2)
    x0 = tuple(0.2 * span / max(1.0, float(np.abs(m.C).sum())) * np.ones(m.n) for m in spec.partial_models)

    def case(name: str, fault: FaultSignal | None, noise: float = 0.0, x: tuple | None = None) -> Scenario:
        return dataclasses.replace(base, name=name, fault=fault, noise_std=noise, seed=7, x0=x)

    step = FaultSignal("step", start, mag)
    out = [(case(name, fault), text) for name, fault, text in fault_shapes(start, mag, steps, f"{mag:g}")]
    for level in (0.005, 0.02, 0.05):
        out.append((case(f"step_noise_{level:g}", step, noise=level * span),
                    f"sensor step with noise std {level * span:.3g} ({100 * level:g}% of the reference)"))
    out.append((case("step_mismatch", step, x=x0), "sensor step; plant starts away from the observer"))
    out.append((case("fault_at_reference_change", FaultSignal("step", change, mag)),
                f"sensor step at k = {change}, when the reference changes"))
    return out


def fault_shapes(start: int, mag: float | tuple[float, ...], steps: int, size: str
                 ) -> list[tuple[str, FaultSignal, str]]:
    """(name, fault, description) of the campaign's fault shapes from ``start`` in a run of ``steps``:
    a step, a ramp over steps/6, a sinusoid and an intermittent fault (30 % duty) of period
    max(steps/8, 8); ``mag`` a number, or a list of q (a MIMO spec); ``size`` its text."""
    period = max(steps / 8.0, 8.0)
    ramp = max(1, steps // 6)
    return [("step", FaultSignal("step", start, mag), f"sensor step of {size} at k = {start}"),
            ("ramp", FaultSignal("ramp", start, mag, duration=ramp),
             f"ramp to {size} over {ramp} samples from k = {start}"),
            ("sine", FaultSignal("sine", start, mag, period=period),
             f"sinusoid of amplitude {size}, period {period:g} samples, from k = {start}"),
            ("intermittent", FaultSignal("intermittent", start, mag, period=period, duty=0.3),
             f"fault of {size} on 30% of every {period:g} samples from k = {start}")]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0


def _share(x: float) -> str:
    return "-" if np.isnan(x) else f"{100 * x:.0f}%"


def run_case(d: Design, scenario: Scenario, description: str) -> tuple[CaseResult, Trajectory, Trajectory]:
    """One case: with compensation (in the spec's mode, as the generated _init starts; 'always' for a
    spec whose mode is 'off') and without, and the fault-free runs of both."""
    start = scenario.fault.start if scenario.fault else 0
    after = slice(start, scenario.steps)
    mode = compensated_mode(d)
    ftc, nom = simulate(d, scenario, ftc=mode), simulate(d, scenario, ftc="off")
    clean = dataclasses.replace(scenario, fault=None)
    ftc0, nom0 = simulate(d, clean, ftc=mode), simulate(d, clean, ftc="off")
    res = CaseResult(
        d.spec.name, scenario.name, description,
        _rms(ftc.y_true[after] - ftc.y_ref[after]), _rms(nom.y_true[after] - nom.y_ref[after]),
        float(np.max(np.abs(ftc.y_true[after] - ftc0.y_true[after]))),
        float(np.max(np.abs(nom.y_true[after] - nom0.y_true[after]))),
        _rms(ftc.f_hat[after] - ftc.f[after]), int(np.count_nonzero(np.diff(ftc.active))),
        of_run(d, ftc).dominant_share)
    return res, ftc, nom


def compensated_mode(d: Design) -> str:
    """The mode of the campaign's 'with compensation' runs: the spec's, or 'always' when it is 'off'."""
    return "gated" if d.spec.compensation == "gated" and d.detector is not None else "always"


def run_campaign(d: Design, plot_dir: Path | None = None) -> list[CaseResult]:
    """Every case of :func:`campaign_cases`; with ``plot_dir``, one PNG per case."""
    from .plots import plot_run

    results = []
    for scenario, description in progress.iterate(campaign_cases(d), f"campaign {d.spec.name}", unit="case"):
        res, ftc, nom = run_case(d, scenario, description)
        results.append(res)
        if plot_dir is not None:
            plot_dir.mkdir(parents=True, exist_ok=True)
            plot_run(ftc, nom, plot_dir / f"{d.spec.name}_{scenario.name}.png",
                     f"{d.spec.name}: {scenario.name} ({description})", 0,
                     labels=(f"compensation {compensated_mode(d)}", "compensation off"), spec=d.spec)
    return results


def report_markdown(results: list[CaseResult], plot_prefix: str | None = None) -> str:
    """The campaign table as Markdown (docs/campaign.md)."""
    lines = ["# Fault-scenario campaign", "",
             "Written by `mmdesign campaign` (`make campaign`); do not edit by hand.", "",
             "Figures are taken from the fault's start to the end of the run. *Tracking RMS*: of",
             "y_true - y_ref. *Peak deviation*: max |y_true - y_true of the same run without the fault|,",
             "i.e. what the fault itself does to the loop. *f-hat RMS*: of f-hat - f, with compensation.",
             "*Switches*: changes of the active controller, with compensation, over the whole run. *On dominant*:",
             "share of the settled samples (at least `detector.settle` after every reference change) on which",
             "the applied controller is the dominant model's (argmax mu(u(k-1))), with compensation.", ""]
    for spec in dict.fromkeys(r.spec for r in results):
        lines += [f"## {spec}", "",
                  "| case | what | tracking RMS, FTC | tracking RMS, no FTC | peak deviation, FTC | "
                  "peak deviation, no FTC | f-hat RMS | switches | on dominant |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in results if r.spec == spec):
            lines.append(f"| {r.case} | {r.description} | {r.rms_ftc:.3g} | {r.rms_nominal:.3g} | "
                         f"{r.peak_ftc:.3g} | {r.peak_nominal:.3g} | {r.f_hat_rms:.3g} | {r.switches} | "
                         f"{_share(r.dominant_share)} |")
        lines.append("")
        if plot_prefix is not None:
            for r in (r for r in results if r.spec == spec):
                lines.append(f"![{spec} {r.case}]({plot_prefix}/{spec}_{r.case}.png)")
            lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Validation on a nonlinear plant: off / always / gated compensation (docs/method.md, "Limits")

PLANT_SEEDS = (1, 2, 3, 4, 5)
MODE_NAMES = ("off", "always", "gated")


def plant_cases(spec: Spec) -> tuple[Scenario, ...]:
    """The scenarios of the off/always/gated comparison: the spec's campaign.scenarios, else its scenarios."""
    camp = spec.campaign
    return tuple(camp.scenarios) if camp is not None and camp.scenarios else tuple(spec.scenarios)


def phases(spec: Spec, steps: int) -> tuple[tuple[str, int, int], ...]:
    """(name, first sample, end) of the campaign's phases; one phase 'run' without campaign.phases."""
    named = spec.campaign.phases if spec.campaign is not None and spec.campaign.phases else (("run", 0),)
    ends = [k for _, k in named[1:]] + [steps]
    return tuple((name, min(k, steps), min(e, steps)) for (name, k), e in zip(named, ends))


@dataclass(frozen=True)
class PlantCaseResult:
    """One case and mode over the seeds: means of the per-seed figures, worst delay, summed alarms."""

    case: str
    description: str
    mode: str
    sensor_fault: bool
    rms: dict  # phase -> tracking RMS of y_true - y_ref (mean over seeds)
    rms_fault: float  # RMS from the fault's (or disturbance's) start to the end of its phase (NaN: neither)
    delay: int | None  # worst detection delay in samples over the seeds (None: not detected on some seed)
    false_alarms: int  # detections before the fault, or any in a case without a sensor fault
    f_hat_rms: float  # RMS of f_hat - f from the fault start on
    switches: float  # changes of the applied controller over the run (mean over seeds)
    dominant_share: float  # share of the settled samples on the dominant model's controller (mean over seeds)


def run_plant_campaign(d: Design, plant, plot_dir: Path | None = None,
                       seeds: tuple[int, ...] = PLANT_SEEDS) -> list[PlantCaseResult]:
    """Every case x mode x seed on ``plant`` (the Python reference loop); the design must have a
    calibrated detector."""
    from .plots import plot_modes

    if d.detector is None:
        raise ValueError("the plant campaign compares gated compensation: design with compensation: gated")
    out = []
    for base in progress.iterate(plant_cases(d.spec), f"campaign {d.spec.name}", unit="case"):
        k0 = base.fault.start if base.fault is not None else (base.disturbance.start if base.disturbance else 0)
        runs: dict[str, list[Trajectory]] = {m: [] for m in MODE_NAMES}
        for seed in seeds:
            sc = dataclasses.replace(base, seed=seed)
            for mode in MODE_NAMES:
                runs[mode].append(simulate(d, sc, ftc=mode, plant=plant))
        sensor = base.fault is not None
        for mode in MODE_NAMES:
            trs = runs[mode]
            rms = {ph: float(np.mean([_rms((t.y_true - t.y_ref)[a:b]) for t in trs]))
                   for ph, a, b in phases(d.spec, base.steps)}
            k1 = next((b for _, a, b in phases(d.spec, base.steps) if a <= k0 < b), base.steps)
            rms_fault = float(np.mean([_rms((t.y_true - t.y_ref)[k0:k1]) for t in trs])) \
                if (base.fault or base.disturbance) else float("nan")
            delays, alarms = [], 0
            for t in trs:
                onsets = np.nonzero(np.diff(np.concatenate([[0], t.detected])) == 1)[0]
                if sensor:
                    alarms += int(np.sum(onsets < k0))
                    after = onsets[onsets >= k0]
                    delays.append(int(after[0] - k0) if len(after) else None)
                else:
                    alarms += len(onsets)
            delay = None if (not delays or None in delays) else max(delays)
            sw = [of_run(d, t) for t in trs]
            out.append(PlantCaseResult(base.name, base.description, mode, sensor, rms, rms_fault, delay, alarms,
                                       float(np.mean([_rms((t.f_hat - t.f)[k0:]) for t in trs])),
                                       float(np.mean([s.switches for s in sw])),
                                       float(np.mean([s.dominant_share for s in sw]))))
        if plot_dir is not None:
            plot_dir.mkdir(parents=True, exist_ok=True)
            plot_modes({m: runs[m][0] for m in MODE_NAMES}, plot_dir / f"{d.spec.name}_{base.name}.png",
                       f"{d.spec.name} on its nonlinear plant: {base.description or base.name} (seed {seeds[0]})", k0,
                       spec=d.spec)
    return out


def plant_report_markdown(results: list[PlantCaseResult], spec: Spec, plot_prefix: str | None = None) -> str:
    """The nonlinear-plant part of docs/campaign.md; every text about the plant comes from the spec."""
    names = [ph for ph, *_ in phases(spec, max(sc.steps for sc in plant_cases(spec)))]
    y, T, tu = spec.units.y, spec.sampling_time, spec.units.time
    lines = [f"## {spec.name} on its nonlinear plant: off / always / gated compensation", "",
             f"The controller designed from the multimodel runs against the plant's `plant:` section, on the "
             f"scenarios of the spec's campaign section (measurement noise as each scenario says; "
             f"{len(PLANT_SEEDS)} noise seeds per case). Figures are means over the seeds, except the detection "
             f"delay (the worst seed, in samples of {T:g} {tu}) and the alarms (summed). *RMS <phase>*: of "
             f"y_true - y_ref over the phase, in {y}. *RMS after*: from the fault's (or the disturbance's) start "
             f"to the end of its phase. *False alarms*: detections before the fault, or any detection "
             f"in a case without a sensor fault. *f-hat error*: RMS of f-hat - f from the fault start on, in {y}. "
             f"*Switches*: changes of the applied controller over the run; *on dominant*: share of the settled "
             f"samples (at least `detector.settle` after every reference change) on which the applied controller "
             f"is the dominant model's (argmax mu(u(k-1))); both means over the seeds.",
             "", "| case | what | mode | " + " | ".join(f"RMS {n}" for n in names)
             + " | RMS after | detection delay | false alarms | f-hat error | switches | on dominant |",
             "|---|---|---|" + "---|" * len(names) + "---|---|---|---|---|---|"]
    for r in results:
        delay = "-" if not r.sensor_fault else ("not detected" if r.delay is None else str(r.delay))
        lines.append(f"| {r.case} | {r.description} | {r.mode} | " + " | ".join(f"{r.rms[n]:.3f}" for n in names)
                     + f" | {'-' if np.isnan(r.rms_fault) else f'{r.rms_fault:.3f}'} | {delay} | {r.false_alarms} | {r.f_hat_rms:.3f} | "
                     f"{r.switches:.3g} | {_share(r.dominant_share)} |")
    lines.append("")
    better = [(a, g) for a in results for g in results
              if a.case == g.case and a.mode == "always" and g.mode == "gated"]
    rows = []
    for a, g in better:
        for ph in names:
            if a.rms[ph] < g.rms[ph] - 1e-3:
                rows.append(f"| {a.case} | {ph} | {a.rms[ph]:.3f} | {g.rms[ph]:.3f} | {g.rms[ph] - a.rms[ph]:.3f} |")
    if rows:
        lines += ["Where always-on beats gated (docs/method.md, \"Limits\", says why):", "",
                  "| case | phase | always | gated | gated - always |", "|---|---|---|---|---|", *rows, ""]
    if plot_prefix is not None:
        for sc in plant_cases(spec):
            lines.append(f"![{spec.name} {sc.name}]({plot_prefix}/{spec.name}_{sc.name}.png)")
        lines.append("")
    return "\n".join(lines)
