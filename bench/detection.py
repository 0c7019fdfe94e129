"""Detector variants on drawn plants (issue 16), on the Monte Carlo campaign engine.

The same drawn plants and noise (``mmdesign.campaign_engine``, seed S, runs 0..N-1; the detector's
calibration draws from ``CALIBRATION_SEED`` on, so none of these plants was seen by it), the
compiled closed loop of each variant's generated C, the spec's campaign scenarios ``no_fault``,
``sensor_step`` and ``slow_drift``, compensation off and gated. Each variant recalibrates the
detector of one synthesized design with other detector settings or another calibration set; the
table is what docs/method.md ("Detection on the real plant") records for the choice.

``--nominal`` adds the other half of the comparison: each variant on the spec's own plant, the
campaign's cases and noise seeds of docs/campaign.md (``mmdesign.campaign.run_plant_campaign``, the
Python reference loop), gated only: the figures that issue 16 asks to stay unchanged or better.

    .venv/bin/python bench/detection.py [SPEC] [--runs 200] [--seed 1] [--nominal] [--variants I,J]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mmdesign.calibrate import CALIBRATION_SEED, calibrate  # noqa: E402
from mmdesign.campaign import PLANT_SEEDS, phases, plant_cases, run_plant_campaign  # noqa: E402
from mmdesign.campaign_engine import Job, execute  # noqa: E402
from mmdesign.campaign_loop import loop_sources, nonlinear_plant_functions  # noqa: E402
from mmdesign.campaign_report import paired, table  # noqa: E402
from mmdesign.design import Design, synthesize  # noqa: E402
from mmdesign.plant import NonlinearPlant  # noqa: E402
from mmdesign.spec import load_spec  # noqa: E402
from mmdesign.uncertainty import draw_plant, vertices, with_parameters  # noqa: E402

SCENARIOS = ("no_fault", "sensor_step", "slow_drift", "heat_loss")
PROMPT = 10  # samples: the acceptance's "detected within 10 samples"


def _plants(spec, corners: bool, drawn: int) -> list:
    plants = [NonlinearPlant(spec.plant, spec.sampling_time)]
    if corners:
        plants += [NonlinearPlant(with_parameters(spec.plant, c), spec.sampling_time) for c in vertices(spec.plant)]
    plants += [NonlinearPlant(draw_plant(spec.plant, CALIBRATION_SEED + i)[0], spec.sampling_time) for i in range(drawn)]
    return plants


# (label, detector keys, corners in the calibration set, drawn calibration plants)
VARIANTS = (
    ("fixed settle 150, nominal plant (before issue 16)", {"arming": "fixed", "settle": 150, "threshold": "fixed",
                                                          "disturbance_window": 0}, False, 0),
    ("fixed settle 150, over 16 drawn plants and the 8 corners", {"arming": "fixed", "settle": 150,
                                                                  "threshold": "fixed", "disturbance_window": 0},
     True, 16),
    ("evidence arming, nominal plant only", {"arming": "evidence", "settle": 20, "threshold": "fixed",
                                             "disturbance_window": 0}, False, 0),
    ("evidence arming, over 16 drawn plants (last session's rule)", {"arming": "evidence", "settle": 20,
                                                                     "threshold": "fixed", "disturbance_window": 0},
     False, 16),
    ("evidence arming, over 16 drawn plants and the 8 corners (fixed threshold)",
     {"arming": "evidence", "settle": 20, "threshold": "fixed", "disturbance_window": 0}, True, 16),
    ("evidence arming, adaptive threshold, over 16 drawn plants and the 8 corners (shipped before)",
     {"arming": "evidence", "settle": 20, "threshold": "adaptive", "disturbance_window": 0}, True, 16),
    ("adaptive threshold and the disturbance test, W = 35 (shipped)",
     {"arming": "evidence", "settle": 20, "threshold": "adaptive", "disturbance_window": 35}, True, 16),
)


def variant(base: Design, keys: dict, corners: bool, drawn: int) -> Design:
    spec = dataclasses.replace(base.spec, detector=dataclasses.replace(base.spec.detector, **keys))
    d = dataclasses.replace(base, spec=spec, detector=None)
    return dataclasses.replace(d, detector=calibrate(d, _plants(spec, corners, drawn)))


def figures(d: Design, runs: int, seed: int) -> tuple[dict, float]:
    spec = d.spec
    scenarios = tuple(sc for sc in spec.campaign.scenarios if sc.name in SCENARIOS)
    job = Job(loop_sources(d, nonlinear_plant_functions(spec.plant)), scenarios, ("off", "gated"), seed,
              spec.sampling_time, 2, spec.campaign.settle or spec.detector.settle, spec.plant, tuple(spec.plant.x0),
              window=spec.campaign.window)
    t0 = time.perf_counter()
    rows = execute(job, runs)
    seconds = time.perf_counter() - t0
    cols = job.columns
    data = table(cols, rows)
    nf, st, dr, _ = (data[(s, "gated")] for s in SCENARIOS)
    heat = paired(cols, rows, "heat_loss", "rms_settled", "gated", "off")
    worst_nf = max(float(np.max(paired(cols, rows, "no_fault", f, "gated", "off"))) for f in ("rms", "rms_settled"))
    delay = dr["detection_delay"][np.isfinite(dr["detection_delay"])]
    sd = st["detection_delay"]
    return {
        "nu": d.detector.nu,
        "kappa": d.detector.creep_gain,
        "false_alarm_runs": int(np.sum(nf["false_alarm"] > 0)),
        "step_within": int(np.sum(np.nan_to_num(sd, nan=np.inf) <= PROMPT)),
        "step_undetected": int(np.sum(np.isnan(sd))),
        "step_after_max": float(np.max(st["rms_after"])),
        "drift_delay": (f"{np.quantile(delay, 0.5):.0f} / {np.quantile(delay, 0.95):.0f} / {np.max(delay):.0f}"
                        if len(delay) else "-"),
        "drift_undetected": int(np.sum(np.isnan(dr["detection_delay"]))),
        "drift_worse": float(np.max(paired(cols, rows, "slow_drift", "rms_after", "gated", "off"))),
        "worst_no_fault": worst_nf,
        "heat_loss": f"{np.median(heat):+.3f} / {np.max(heat):+.3f}",
    }, seconds


def nominal(d: Design, seeds: tuple[int, ...] = PLANT_SEEDS) -> list:
    """The gated rows of docs/campaign.md's nominal-plant table for the detector of ``d``."""
    rows = run_plant_campaign(d, NonlinearPlant(d.spec.plant, d.spec.sampling_time), seeds=seeds)
    return [r for r in rows if r.mode == "gated"]


def nominal_table(spec, results: list[tuple[str, list]]) -> list[str]:
    """Case by case, the variants' gated figures on the spec's plant, side by side."""
    names = [ph for ph, *_ in phases(spec, max(sc.steps for sc in plant_cases(spec)))]
    lines = [f"Gated on the nominal plant of {spec.name} (docs/campaign.md's cases and seeds):", "",
             "| case | variant | " + " | ".join(f"RMS {n}" for n in names) + " | RMS after | delay | false alarms |",
             "|---|---|" + "---|" * len(names) + "---|---|---|"]
    for i, case in enumerate(r.case for r in results[0][1]):
        for label, rows in results:
            r = rows[i]
            delay = "-" if not r.sensor_fault else ("not detected" if r.delay is None else str(r.delay))
            after = "-" if np.isnan(r.rms_fault) else f"{r.rms_fault:.3f}"
            lines.append(f"| {case} | {label} | " + " | ".join(f"{r.rms[n]:.3f}" for n in names)
                         + f" | {after} | {delay} | {r.false_alarms} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "specs" / "reactor_identified.yaml"))
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--nominal", action="store_true", help="also each variant on the spec's own plant, gated")
    ap.add_argument("--variants", help="comma-separated indices into VARIANTS (default: all)")
    a = ap.parse_args(argv)
    chosen = [VARIANTS[int(i)] for i in a.variants.split(",")] if a.variants else list(VARIANTS)
    spec = load_spec(Path(a.spec))
    base = synthesize(spec)
    lines = [f"Detector variants of {spec.name} on {a.runs} drawn plants (campaign engine, seed {a.seed}; "
             f"`bench/detection.py --runs {a.runs} --seed {a.seed}`):", "",
             f"| variant | nu, K | false-alarm runs, no fault | worst gated - off, no fault | step: within {PROMPT} / "
             "undetected | step: RMS after max | 1 K/h drift: delay 50% / 95% / max (undetected) | "
             "drift: worst gated - off, RMS after | heat loss: gated - off, settled RMS, median / max |",
             "|---|---|---|---|---|---|---|---|---|"]
    nominals = []
    for label, keys, corners, drawn in chosen:
        t0 = time.perf_counter()
        dv = variant(base, keys, corners, drawn)
        if a.nominal:
            nominals.append((label, nominal(dv)))
        f, seconds = figures(dv, a.runs, a.seed)
        print(f"{label}: calibration and runs {time.perf_counter() - t0:.1f} s (runs {seconds:.1f} s)", file=sys.stderr)
        lines.append(f"| {label} | {f['nu']:.3g} | {f['false_alarm_runs']} | {f['worst_no_fault']:+.3f} | "
                     f"{f['step_within']} / {f['step_undetected']} | {f['step_after_max']:.3f} | "
                     f"{f['drift_delay']} ({f['drift_undetected']}) | {f['drift_worse']:+.3f} | {f['heat_loss']} |")
    if nominals:
        lines += [""] + nominal_table(spec, nominals)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
