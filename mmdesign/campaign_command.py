"""``mmdesign campaign SPEC --runs N --seed S --out DIR``: the Monte Carlo campaign command.

The design is done once; the closed loop is compiled once (per machine); the runs go to
:func:`mmdesign.campaign_engine.execute`; the outputs are written only when every run is back,
each file atomically, so a failed campaign leaves earlier outputs as they were.
"""
from __future__ import annotations

import dataclasses
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import progress
from .errors import UsageError

RK_TOLERANCE = 1e-6  # default: largest |y_RK4 - y_CVODES| relative to the reference's span


def scenarios_of(spec) -> tuple:
    camp = getattr(spec, "campaign", None)
    return tuple(camp.scenarios) if camp is not None and camp.scenarios else tuple(spec.scenarios)


def _modes(text: list[str] | None) -> tuple[str, ...]:
    from .campaign_engine import MODE_NAMES

    if not text:
        return MODE_NAMES
    out = []
    for m in ",".join(text).split(","):
        m = m.strip()
        if m not in MODE_NAMES:
            raise UsageError(f"--modes: '{m}' is not a mode, expected some of {', '.join(MODE_NAMES)}")
        if m not in out:
            out.append(m)
    return tuple(out)


def campaign_job(d, sources, scenarios: tuple, modes: tuple[str, ...], seed: int, settle: int, plant_spec):
    """The :class:`mmdesign.campaign_engine.Job` of a design, as the command makes it (substeps 1, checked
    later); a MIMO design's centers and u(-1) are m-vectors, with a dispersion per input and its tracked
    outputs (issue 19)."""
    from .campaign_engine import Job

    spec = d.spec
    camp = getattr(spec, "campaign", None)
    if spec.is_siso:
        shape: dict = dict(centers=tuple(float(c) for c in d.mm.centers), u_initial=float(spec.controller.u_initial))
    else:
        shape = dict(centers=tuple(tuple(float(v) for v in c) for c in d.mm.centers),
                     u_initial=tuple(float(v) for v in np.broadcast_to(np.asarray(spec.controller.u_initial,
                                                                                  dtype=float), (d.mm.m,))),
                     sigma=tuple(float(v) for v in d.mm.sigma), tracked=tuple(int(j) for j in d.mm.tracked))
    return Job(sources, tuple(scenarios), tuple(modes), seed, spec.sampling_time, 1, settle, plant_spec,
               tuple(plant_spec.x0) if plant_spec is not None else None, tuple(spec.partial_models),
               window=camp.window if camp is not None else None, **shape)


def run(args: Any, load_plant_spec, make_design=None) -> int:
    """The command; ``load_plant_spec(path, spec, spec_path)`` reads --plant and ``make_design(spec)``
    designs (or reads --design) as every other verb does."""
    from .campaign_engine import check_substeps, execute, run_one, draw
    from .campaign_loop import load, loop_sources, multimodel_plant_functions, nonlinear_plant_functions
    from .campaign_report import Context, plot_histograms, plot_trajectory, summary_markdown, write_csv
    from .pipeline import design
    from .outputs import atomic_file
    from .spec import load_spec

    args.quiet = getattr(args, "quiet", False)
    if len(args.spec) != 1:
        raise UsageError(f"--out {args.out}: a Monte Carlo campaign (--runs) takes one SPEC, got {len(args.spec)}")
    if args.runs is None or args.runs < 1:
        raise UsageError(f"--runs: {args.runs} is not a number of runs, expected an integer >= 1")
    if args.seed < 0 or args.seed >= 2**63:
        raise UsageError(f"--seed: {args.seed} is out of range, expected an integer in [0, 2^63)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: {args.workers} is not a number of workers, expected an integer >= 1")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers and --scheduler: give one (a local cluster of W workers, or an existing one)")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a folder, expected a folder (or a .md file for the "
                         "scenario report)")
    modes = _modes(args.modes)
    path = args.spec[0]
    spec = load_spec(path)
    scenarios = scenarios_of(spec)
    if not scenarios:
        raise UsageError(f"{path}: the spec has no scenarios (nor campaign.scenarios) to run")
    plant_spec = load_plant_spec(args.plant, spec, path) if args.plant else spec.plant
    if "gated" in modes and spec.compensation != "gated":  # the gated mode needs a calibrated detector
        spec = dataclasses.replace(spec, compensation="gated")
    t0 = time.perf_counter()
    d = make_design(spec) if make_design is not None else design(spec)
    units = spec.units
    funcs = nonlinear_plant_functions(plant_spec) if plant_spec is not None else multimodel_plant_functions(d)
    sources = loop_sources(d, funcs, f"y {units.y}, u {units.u}, time {units.time}")
    camp = getattr(spec, "campaign", None)
    settle = camp.settle if camp is not None and camp.settle is not None else spec.detector.settle
    job = campaign_job(d, sources, scenarios, modes, int(args.seed), settle, plant_spec)
    span = max(1.0, max(float(np.max(np.abs(v))) for sc in scenarios for _, v in sc.reference))
    tol = args.rk_tolerance * span
    substeps, err = check_substeps(job, tol)
    job = dataclasses.replace(job, substeps=substeps)
    load(sources)  # compiled (once per machine) before the runs are timed
    t_setup = time.perf_counter() - t0
    bar = progress.counter(args.runs, "campaign", unit="run")
    clock = {"start": time.perf_counter()}
    t_call = clock["start"]

    def ready() -> None:  # the engine can take runs: the runs' clock starts here
        clock["start"] = time.perf_counter()

    try:
        rows = execute(job, args.runs, chunk=args.chunk or 0, workers=args.workers, scheduler=args.scheduler,
                       progress=bar.update, ready=ready)
    finally:
        bar.close()
    t_runs = time.perf_counter() - clock["start"]
    t_engine = clock["start"] - t_call  # the cluster's start and its workers' loading of the loop
    if plant_spec is not None:
        plant_text = (f"The plant is its `plant:` section, integrated by {substeps} classical RK4 step(s) per "
                      f"sample, compiled with the generated controller; on the first scenario the RK4 output is "
                      f"within {err:.2g} {units.y} of CVODES (abstol = reltol = 1e-12) for the nominal plant and "
                      f"three drawn ones, the tolerance being {tol:.2g} {units.y} ({args.rk_tolerance:g} of the "
                      f"reference's span).")
    else:
        plant_text = "The plant is the design's own multimodel, compiled with the generated controller."
    faulted = frozenset(sc.name for sc in scenarios if sc.fault is not None)
    from .campaign_engine import after_start
    from .campaign_engine import settled_samples

    unsettled = frozenset(sc.name for sc in scenarios if not settled_samples(sc.reference_signal(), settle).any())
    ctx = Context(spec.name, args.runs, int(args.seed), modes, tuple((sc.name, getattr(sc, "description", "") or "")
                                                                    for sc in scenarios),
                  faulted, unsettled, tuple((n, dist.text()) for n, dist in (plant_spec.uncertainty if plant_spec
                                                                             else ())),
                  tuple(camp.tolerances) if camp is not None else (), units.y, units.u, units.time,
                  spec.sampling_time, plant_text, settle, "mmdesign campaign " + " ".join(
                      shlex.quote(a) for a in _command_args(args)),
                  frozenset(sc.name for sc in scenarios if after_start(sc) is not None),
                  camp.window if camp is not None else None)
    # the worst run: the largest RMS (a diverged run first)
    cols = job.columns
    i_rms = cols.index("rms")
    worst = max(range(len(rows)), key=lambda i: (math.isnan(rows[i][i_rms]), np.nan_to_num(rows[i][i_rms])))
    w = rows[worst]
    si = next(i for i, sc in enumerate(scenarios) if sc.name == w[1])
    traj, _ = run_one(job, draw(job, w[0]), si, w[2])
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    for metric in ("rms_settled", "peak", "detection_delay"):
        with atomic_file(out / f"hist_{metric}.png") as tmp:
            plot_histograms(ctx, cols, rows, metric, tmp.with_suffix(".png"))
            tmp.with_suffix(".png").replace(tmp)
        figures.append(f"hist_{metric}.png")
    with atomic_file(out / "worst_run.png") as tmp:
        values = ", ".join(f"{k} = {v:.4g}" for k, v in zip(job.parameters, w[4:4 + len(job.parameters)]))
        if job.mimo:
            from .campaign_mimo_plots import plot_loop_trajectory_mimo

            plot = plot_loop_trajectory_mimo
        else:
            plot = plot_trajectory
        plot(ctx, traj, sources.columns, f"{spec.name}: worst run (largest RMS {w[i_rms]:.4g} {units.y}): "
                        f"run {w[0]}, {w[1]}, {w[2]}" + (f"; {values}" if values else ""), tmp.with_suffix(".png"))
        tmp.with_suffix(".png").replace(tmp)
    figures.append("worst_run.png")
    with atomic_file(out / "summary.md") as tmp:
        tmp.write_text(summary_markdown(ctx, cols, rows, figures))
    with atomic_file(out / "results.csv") as tmp:
        write_csv(tmp, cols, rows)
    samples = sum(sc.steps for sc in scenarios) * len(modes) * args.runs
    print(f"wrote {out}/results.csv ({len(rows)} rows), summary.md and {len(figures)} figures; "
          f"{samples} closed-loop samples in {t_runs:.1f} s ({samples / max(t_runs, 1e-9):.3g} samples/s), "
          f"setup {t_setup:.1f} s, engine start {t_engine:.1f} s; " + (f"RK4 {substeps} step(s) per sample" if plant_spec is not None
                                         else "the multimodel as the plant"))
    return 0


def _command_args(args: Any) -> list[str]:
    out = [*args.spec]
    if args.plant:
        out += ["--plant", args.plant]
    out += ["--runs", str(args.runs), "--seed", str(args.seed)]
    if args.modes:
        out += ["--modes", ",".join(args.modes)]
    out += ["--out", str(args.out)]
    return out
