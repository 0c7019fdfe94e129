"""The fault-scenario campaign of a MIMO spec (issue 19): each sensor's fault in turn, off / always / gated.

The cases are the SISO campaign's fault shapes (:func:`mmdesign.campaign.fault_shapes`: step, ramp,
sine, intermittent) on each of the q sensors in turn, the magnitude a list of q numbers with one
entry non-zero, built from the spec's first scenario with a sensor fault (its reference, start and
the size of its magnitude, with the sign of the spec's own scenario for that sensor where it has one);
then every scenario of the spec (``campaign.scenarios``, else ``scenarios``) without a sensor fault:
a process fault such as a leak (an input disturbance) or a fault-free run. Each case runs in the three
compensation modes and over :data:`mmdesign.campaign.PLANT_SEEDS` noise seeds, with the generated MIMO
C (its ctypes library, :mod:`mmdesign.build_mimo`) in the loop of :func:`mmdesign.verify_mimo.closed_loop_mimo`
around the spec's ``plant:`` section, or the multimodel without one.

Figures, from the fault's (or the disturbance's) start to the end of the run, means over the seeds
unless said: the tracking RMS of each tracked output; the end error, max over the tracked outputs of
the mean |y - y_c| over the last :data:`END_WINDOW` samples in % of |y_c|; the f-hat error of each
fault, the RMS of f-hat_j - f_j from :data:`ESTIMATE_SETTLE` samples after the start, and the faulted
sensor's shift error, the same RMS of f-hat_j minus its mean over the :data:`PRE_WINDOW` samples before
the start (the estimate's bias on a plant the multimodel does not match exactly, which the detector's
baseline removes before compensating), in % of the magnitude; in gated mode the
isolation delay (samples from the start to the first sample with the faulted sensor's bit set, the
worst seed), the wrong bits (any other bit set after the start, on any seed) and the false alarms
(bit onsets before the start, summed); switches of the applied controller and the share of the
settled samples on the dominant model's controller (argmax mu(u(k-1)), eq. (3) in R^m).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import progress
from .campaign import MODE_NAMES, PLANT_SEEDS, fault_shapes, plant_cases
from .spec import FaultSignal, Scenario, Spec

ESTIMATE_SETTLE = 50  # samples after the fault's start from which the f-hat error is taken (issue 19: "after 50")
END_WINDOW = 50  # samples at the end of a run over which the end error is taken
PRE_WINDOW = 50  # samples before the fault whose mean f-hat is the estimate's level without it (its bias)


@dataclass(frozen=True)
class MimoCaseResult:
    """One case and mode over the seeds (module docstring)."""

    case: str
    description: str
    mode: str
    sensor: int | None  # the faulted sensor (fault index j), None for a process fault or no fault
    rms: tuple[float, ...]  # per tracked output, from the start to the end
    end_error: float  # % of |y_c|: the largest of the tracked outputs over the last END_WINDOW samples
    f_hat_error: tuple[float, ...]  # per fault: RMS of f-hat_j - f_j from ESTIMATE_SETTLE after the start
    f_hat_relative: float  # the faulted sensor's shift error in % of its magnitude (NaN without one)
    delay: int | None  # gated: worst isolation delay over the seeds (None: not isolated on some seed)
    wrong_bits: tuple[int, ...]  # gated: bits other than the faulted sensor's set after the start
    false_alarms: int  # gated: bit onsets before the start (any bit), summed over the seeds
    switches: float
    dominant_share: float


def sensor_cases(spec: Spec) -> list[tuple[Scenario, int | None]]:
    """The campaign's scenarios (module docstring), each with its faulted sensor (None: none)."""
    scenarios = plant_cases(spec)
    faulted = [s for s in scenarios if s.fault is not None]
    if not scenarios:
        raise ValueError("the spec has no scenario to build the campaign from")
    base = faulted[0] if faulted else scenarios[0]
    q = spec.faults
    size = float(np.max(np.abs(base.fault.magnitude))) if faulted else \
        0.1 * max(float(np.max(np.abs(v))) for _, v in base.reference)
    start = base.fault.start if faulted else base.steps // 2
    out: list[tuple[Scenario, int | None]] = []
    for j in range(q):
        own = [s for s in faulted if np.atleast_1d(s.fault.magnitude)[j] != 0]
        sign = float(np.sign(np.atleast_1d(own[0].fault.magnitude)[j])) if own else 1.0
        mag = tuple(sign * size if i == j else 0.0 for i in range(q))
        for name, fault, text in fault_shapes(start, mag, base.steps, f"{sign * size:+g}"):
            out.append((dataclasses.replace(base, name=f"{name}_{j}", fault=fault, disturbance=None,
                                            description=f"sensor {j}: {text}"), j))
    out += [(s, None) for s in scenarios if s.fault is None]
    return out


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def start_of(sc: Scenario) -> int:
    """The sample the figures start from: the sensor fault's, else the disturbance's, else 0."""
    sig: FaultSignal | None = sc.fault or sc.disturbance
    return int(sig.start) if sig is not None else 0


def dominant_share_mimo(d, run) -> float:
    """Share of the settled samples (every tracked reference constant for ``detector.settle``) on which
    the applied controller is argmax mu(u(k-1)) (eq. (3) in R^m); NaN without a settled sample. The
    Monte Carlo engine's figure (:func:`mmdesign.campaign_engine.dominant_share_mimo`)."""
    from .campaign_engine import dominant_share_mimo as share, settled_samples

    return share(run.active, run.u, d.spec.controller.u_initial, d.mm.centers, d.mm.sigma,
                 settled_samples(run.y_ref, d.spec.detector.settle))


def bit_onsets(detected: np.ndarray, j: int) -> np.ndarray:
    """Samples where bit j of the detected masks turns on."""
    b = (np.asarray(detected, dtype=np.int64) >> j) & 1
    return np.nonzero(np.diff(np.concatenate([[0], b])) == 1)[0]


def case_figures(d, sc: Scenario, sensor: int | None, mode: str, runs: list) -> MimoCaseResult:
    """:class:`MimoCaseResult` of the runs (one per seed) of one case and mode."""
    mm = d.mm
    k0 = start_of(sc)
    tracked = list(mm.tracked)
    rms = tuple(float(np.mean([_rms(r.y_true[k0:, t] - r.y_ref[k0:, i]) for r in runs]))
                for i, t in enumerate(tracked))
    end = float(np.mean([max(float(np.mean(np.abs(r.y_true[-END_WINDOW:, t] - r.y_ref[-END_WINDOW:, i])))
                             / max(float(np.mean(np.abs(r.y_ref[-END_WINDOW:, i]))), 1e-12)
                             for i, t in enumerate(tracked)) for r in runs])) * 100.0
    a = k0 + ESTIMATE_SETTLE if (sc.fault or sc.disturbance) else 0
    fe = tuple(float(np.mean([_rms(r.f_hat[a:, j] - r.f[a:, j]) for r in runs])) for j in range(mm.q))
    rel = float("nan")
    if sensor is not None:  # the estimate's shift from its level before the fault, against the fault
        size = abs(float(np.atleast_1d(sc.fault.magnitude)[sensor]))
        shift = [_rms(r.f_hat[a:, sensor] - np.mean(r.f_hat[max(0, k0 - PRE_WINDOW):k0, sensor]) - r.f[a:, sensor])
                 for r in runs]
        rel = 100.0 * float(np.mean(shift)) / size if size > 0 else float("nan")
    delay, wrong, alarms = None, (), 0
    if mode == "gated":
        delays, bits = [], set()
        for r in runs:
            for j in range(mm.q):
                on = bit_onsets(r.detected, j)
                alarms += int(np.sum(on < k0)) if (sc.fault or sc.disturbance) else len(on)
                if j == sensor:
                    after = on[on >= k0]
                    delays.append(int(after[0] - k0) if len(after) else None)
                elif np.any(((r.detected[k0:].astype(np.int64) >> j) & 1) == 1):
                    bits.add(j)
        delay = None if (not delays or None in delays) else max(delays)
        wrong = tuple(sorted(bits))
    return MimoCaseResult(sc.name, sc.description, mode, sensor, rms, end, fe, rel, delay, wrong, alarms,
                          float(np.mean([np.count_nonzero(np.diff(r.active)) for r in runs])),
                          float(np.mean([dominant_share_mimo(d, r) for r in runs])))


def mimo_plant(spec: Spec):
    """The loop's plant: the ``plant:`` section (numbers in, numbers out), or None for the multimodel."""
    if spec.plant is None:
        return None
    from .plant import MimoNonlinearPlant, NonlinearPlant

    return MimoNonlinearPlant(NonlinearPlant(spec.plant, spec.sampling_time))


def run_mimo_campaign(d, plant=None, plot_dir: Path | None = None, seeds: tuple[int, ...] = PLANT_SEEDS,
                      cases: list[tuple[Scenario, int | None]] | None = None) -> list[MimoCaseResult]:
    """Every case x mode x seed with the generated C (module docstring); the design must be gated."""
    from .build_mimo import compiled_mimo
    from .verify_mimo import c_stepper, closed_loop_mimo

    if d.detector is None:
        raise ValueError("the MIMO campaign compares gated compensation: design with compensation: gated")
    lib = compiled_mimo(d)
    out = []
    for sc, sensor in progress.iterate(cases if cases is not None else sensor_cases(d.spec),
                                       f"campaign {d.spec.name}", unit="case"):
        runs = {mode: [closed_loop_mimo(d, dataclasses.replace(sc, seed=seed), c_stepper(lib, mode), mode, plant)
                       for seed in seeds] for mode in MODE_NAMES}
        out += [case_figures(d, sc, sensor, mode, runs[mode]) for mode in MODE_NAMES]
        if plot_dir is not None and plotted(sc, sensor):
            from .campaign_mimo_plots import plot_mimo_modes

            plot_dir.mkdir(parents=True, exist_ok=True)
            plot_mimo_modes(d, {m: runs[m][0] for m in MODE_NAMES}, plot_dir / f"{d.spec.name}_{sc.name}.png",
                            f"{d.spec.name}: {sc.description or sc.name} (seed {seeds[0]})", start_of(sc))
    return out


def plotted(sc: Scenario, sensor: int | None) -> bool:
    """Whether a case gets a figure: each sensor's step, and every case without a sensor fault."""
    return sensor is None or sc.fault.shape == "step"


def _f(x: float, digits: str = ".3f") -> str:
    return "-" if x is None or np.isnan(x) else format(x, digits)


def mimo_report_markdown(results: list[MimoCaseResult], d, plant_text: str, seeds: int,
                         plot_prefix: str | None = None, cases: tuple[str, ...] = ()) -> str:
    """The part of docs/campaign_mimo.md of one spec (``cases``: those with a figure under ``plot_prefix``);
    every text about the plant comes from the spec."""
    spec, mm = d.spec, d.mm
    y, T, tu = spec.units.y, spec.sampling_time, spec.units.time
    names = [f"RMS y_{t}" for t in mm.tracked]
    fcols = [f"f-hat error f_{j}" for j in range(mm.q)]
    lines = [f"## {spec.name}: off / always / gated compensation", "",
             f"{plant_text} Each case runs in the three modes with {seeds} noise seeds (the scenario's "
             f"noise_std); figures are means over the seeds, except the isolation delay (the worst seed, in "
             f"samples of {T:g} {tu}), the wrong bits (any seed) and the false alarms (summed). *RMS y_j*: of "
             f"y_j - y_c,j from the fault's (or the disturbance's) start, in {y}. *End*: the largest mean "
             f"|y_j - y_c,j| over the last {END_WINDOW} samples, in % of |y_c,j|. *f-hat error f_j*: RMS of "
             f"f-hat_j - f_j from {ESTIMATE_SETTLE} samples after the start, in {y}; *shift error*: the faulted "
             f"sensor's, with f-hat_j taken from its mean over the {PRE_WINDOW} samples before the start (its "
             f"bias, which the detector's baseline removes before compensating), in % of the fault. *Isolation delay*: samples from the start to the faulted "
             f"sensor's bit (gated only: the detectors run in gated mode); *wrong bits*: other sensors' bits "
             f"set after the start; *false alarms*: bit onsets before the start. *Switches*, *on dominant*: "
             f"changes of the applied controller, and the share of the settled samples on argmax "
             f"mu(u(k-1)).", "",
             "| case | what | mode | " + " | ".join(names) + " | end | " + " | ".join(fcols)
             + " | shift error | isolation delay | wrong bits | false alarms | switches | on dominant |",
             "|---|---|---|" + "---|" * (len(names) + 1 + len(fcols)) + "---|---|---|---|---|---|"]
    for r in results:
        if r.mode != "gated":
            delay, wrong, alarms = "-", "-", "-"
        else:
            delay = "-" if r.sensor is None else ("not isolated" if r.delay is None else str(r.delay))
            wrong = ", ".join(str(b) for b in r.wrong_bits) or "none"
            alarms = str(r.false_alarms)
        lines.append(f"| {r.case} | {r.description} | {r.mode} | " + " | ".join(_f(v) for v in r.rms)
                     + f" | {_f(r.end_error, '.2f')}% | " + " | ".join(_f(v) for v in r.f_hat_error)
                     + f" | {_f(r.f_hat_relative, '.1f')}{'' if np.isnan(r.f_hat_relative) else '%'} | {delay} | {wrong} | {alarms} | {r.switches:.3g} | "
                     + ("-" if np.isnan(r.dominant_share) else f"{100 * r.dominant_share:.0f}%") + " |")
    lines.append("")
    if plot_prefix is not None:
        for name in cases:
            lines.append(f"![{spec.name} {name}]({plot_prefix}/{spec.name}_{name}.png)")
        lines.append("")
    return "\n".join(lines)


def plant_text_of(spec: Spec) -> str:
    return ("The generated MIMO C runs against the spec's `plant:` section (its integrator, one sample T per "
            "step)." if spec.plant is not None else
            "The generated MIMO C runs against the design's own multimodel (the spec has no `plant:` section).")
