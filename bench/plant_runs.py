"""Issue 16's acceptance run by run, with why a run fails (docs/method.md, "Not on reactor_plant").

Each SPEC on the Monte Carlo campaign engine (``mmdesign.campaign_engine``: the same drawn plants and
noise for every spec, seed S, runs 0..N-1, the compiled closed loop of its generated C), scenarios
``no_fault``, ``sensor_step`` and ``slow_drift`` of its campaign, compensation off and gated. Per run,
besides the campaign's figures: the first sample detection is armed (the detector replayed on the
gated run's recorded residual, :func:`mmdesign.detector.replay`), the applied controller at k = 299
and y - y_c there, and the residual's motion over the 4 h window after the fault in the fault-free,
noise-free run with compensation off: RMS of r(k) - r(299), k = 300..419 (the compensation r - b of a
fault detected at k = 300 is wrong by that much, whatever the detector). One table, the specs side by side.

    .venv/bin/python bench/plant_runs.py SPEC [SPEC ...] [--runs 200] [--seed 1] [--workers 2] [--json OUT]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mmdesign.campaign_command import campaign_job, scenarios_of  # noqa: E402
from mmdesign.campaign_engine import (Job, check_substeps, column, draw, metrics, run_one,  # noqa: E402
                                      settled_samples)
from mmdesign.campaign_loop import load, loop_sources, nonlinear_plant_functions  # noqa: E402
from mmdesign.detector import DetectorDesign, replay  # noqa: E402
from mmdesign.pipeline import design  # noqa: E402
from mmdesign.spec import load_spec  # noqa: E402

CASES = ("no_fault", "sensor_step", "slow_drift")
FAULT_START = 300  # the campaign's faults start at k = 300 (10 h, during the hold)
WINDOW = 120  # samples of rms_after (4 h)
_WORKER: dict = {}


def _init(job: Job, det: DetectorDesign) -> None:
    _WORKER["job"], _WORKER["det"] = job, det
    load(job.sources)


def _clean(v: float) -> float | None:
    return None if isinstance(v, float) and math.isnan(v) else float(v)


def one_run(run: int) -> dict:
    """The figures of run ``run`` (in a worker: :func:`_init` set the job and the detector)."""
    job, det = _WORKER["job"], _WORKER["det"]
    cols = job.sources.columns
    dr = draw(job, run)
    out: dict = {"run": run, **{k: float(v) for k, v in dr.values.items()}}
    for si, sc in enumerate(job.scenarios):
        if sc.name not in CASES:
            continue
        mask = settled_samples(sc.reference_signal(), job.settle)
        for mode in ("off", "gated"):
            rows, status = run_one(job, dr, si, mode)
            m = {k: _clean(v) for k, v in metrics(rows, status, sc, mask, job.centers, job.u_initial, job.window,
                                                   cols).items()}
            if mode == "gated":
                rep = replay(det, column(rows, cols, "f_hat"), column(rows, cols, "y_meas"), column(rows, cols, "y_ref"))
                armed = np.flatnonzero(rep.armed[:FAULT_START])
                m["armed_at"] = int(armed[0]) if len(armed) else None
                m["active_299"] = int(column(rows, cols, "active")[FAULT_START - 1])
                m["error_299"] = float(column(rows, cols, "y_true")[FAULT_START - 1] - column(rows, cols, "y_ref")[FAULT_START - 1])
            out[f"{sc.name}/{mode}"] = m
    out["residual_motion"] = residual_motion(job, run)
    return out


def residual_motion(job: Job, run: int) -> float:
    """RMS of r(k) - r(299), k = 300..419, in run ``run``'s no_fault scenario without noise, compensation
    off: how far the fault-free residual moves in the 4 h after the campaign's faults start."""
    si = [sc.name for sc in job.scenarios].index("no_fault")
    scs = list(job.scenarios)
    scs[si] = dataclasses.replace(scs[si], noise_std=0.0)
    rows, status = run_one(dataclasses.replace(job, scenarios=tuple(scs)), draw(job, run), si, "off")
    r = column(rows, job.sources.columns, "f_hat")
    return math.nan if status else float(np.sqrt(np.mean((r[FAULT_START:FAULT_START + WINDOW] - r[FAULT_START - 1]) ** 2)))


def job_of(d, seed: int) -> Job:
    """The campaign job of design ``d`` against its plant: section (modes off and gated), its RK4 step count
    checked against CVODES as ``mmdesign campaign`` does, the loop compiled."""
    spec = d.spec
    sources = loop_sources(d, nonlinear_plant_functions(spec.plant), "")
    job = campaign_job(d, sources, scenarios_of(spec), ("off", "gated"), seed, spec.campaign.settle, spec.plant)
    span = max(1.0, max(float(np.max(np.abs(v))) for sc in job.scenarios for _, v in sc.reference))
    job = dataclasses.replace(job, substeps=check_substeps(job, 1e-6 * span)[0])
    load(sources)
    return job


def runs_of(path: str, runs: int, seed: int, workers: int) -> tuple[DetectorDesign, list[dict]]:
    d = design(load_spec(path))
    job = job_of(d, seed)
    with Pool(workers, initializer=_init, initargs=(job, d.detector)) as pool:
        return d.detector, pool.map(one_run, range(runs), chunksize=max(1, runs // (8 * workers)))


def summary(det: DetectorDesign, rows: list[dict]) -> dict[str, str]:
    """Issue 16's acceptance figures and the classification of the runs."""
    n = len(rows)

    def fig(case: str, mode: str, key: str) -> np.ndarray:
        return np.array([np.nan if r[f"{case}/{mode}"][key] is None else r[f"{case}/{mode}"][key] for r in rows])

    pct = lambda c: f"{int(np.sum(c))} ({100.0 * np.mean(c):.1f}%)"  # noqa: E731
    delay = fig("sensor_step", "gated", "detection_delay")
    ra, ro = fig("sensor_step", "gated", "rms_after"), fig("sensor_step", "off", "rms_after")
    armed = np.array([r["sensor_step/gated"]["armed_at"] is not None for r in rows])
    zone = np.array([r["sensor_step/gated"]["active_299"] for r in rows])
    drift = fig("slow_drift", "gated", "detection_delay")
    motion = np.array([r["residual_motion"] for r in rows])
    found = drift[np.isfinite(drift)]
    q = "/".join(f"{v:.0f}" for v in np.percentile(found, [50, 95, 99])) + f"/{found.max():.0f}" if len(found) else "-"
    return {
        "detector nu / kappa / h, K": f"{det.nu:.3f} / {det.creep_gain:.2f} / {det.h:.3f}",
        "no fault: runs with a false alarm": pct(fig("no_fault", "gated", "false_alarm") > 0),
        "no fault: gated RMS > off + 0.05 K": pct(fig("no_fault", "gated", "rms") > fig("no_fault", "off", "rms") + 0.05),
        "no fault, off: rms_settled <= 0.5 K": pct(fig("no_fault", "off", "rms_settled") <= 0.5),
        "step: armed before k = 300": pct(armed),
        "step: detected within 10 samples": pct(np.nan_to_num(delay, nan=1e9) <= 10),
        "step: RMS after <= 0.3 K": pct(ra <= 0.3),
        "step: gated RMS after < off's": pct(ra < ro),
        "1 K/h drift: detected; delay 50/95/99%/max": f"{len(found)}; {q}",
        "1 K/h drift: gated run RMS > off's": pct(fig("slow_drift", "gated", "rms") > fig("slow_drift", "off", "rms")),
        "applied controller at k = 299 (runs)": ", ".join(f"{int(i)}: {int(np.sum(zone == i))}" for i in np.unique(zone)),
        "residual motion after k = 300, median, K": ", ".join(
            f"controller {int(i)}: {np.median(motion[zone == i]):.3f}" for i in np.unique(zone)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="+")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", help="write every run's figures there")
    a = ap.parse_args(argv)
    table, dump = {}, {}
    for path in a.spec:
        det, rows = runs_of(path, a.runs, a.seed, a.workers)
        table[path], dump[path] = summary(det, rows), {"detector": dataclasses.asdict(det), "runs": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(dump))
    print(f"| {a.runs} plants, seed {a.seed} | " + " | ".join(f"`{p}`" for p in a.spec) + " |")
    print("|---|" + "---|" * len(a.spec))
    for key in next(iter(table.values())):
        print(f"| {key} | " + " | ".join(table[p][key] for p in a.spec) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
