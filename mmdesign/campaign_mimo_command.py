"""``mmdesign campaign`` on MIMO specs (issue 19): the scenario report (docs/campaign_mimo.md).

The SISO report (docs/campaign.md) and the MIMO one are separate files: a campaign takes SISO specs or
MIMO specs, not both, and the default ``--out`` is ``docs/campaign_mimo.md`` for MIMO specs.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Callable

from .errors import UsageError

DEFAULT_OUT = "docs/campaign.md"
DEFAULT_OUT_MIMO = "docs/campaign_mimo.md"
HEADER = ["# Fault-scenario campaign of the MIMO specs", "",
          "Written by `mmdesign campaign` on MIMO specs (`make campaign`); do not edit by hand. The SISO "
          "specs' campaign is docs/campaign.md.", ""]


def default_out(specs: list, runs: int | None) -> str | None:
    """``--out`` when not given: the scenario report's file (SISO or MIMO); none for --runs (a folder)."""
    if runs is not None:
        return None
    return DEFAULT_OUT if all(s.is_siso for s in specs) else DEFAULT_OUT_MIMO


def check_kinds(paths: list[str], specs: list, args: Any) -> None:
    """Refuse (exit 2) a campaign that mixes SISO and MIMO specs, or a SISO-only flag on a MIMO spec."""
    mimo = [p for p, s in zip(paths, specs) if not s.is_siso]
    siso = [p for p, s in zip(paths, specs) if s.is_siso]
    if mimo and siso:
        raise UsageError(f"{mimo[0]}: a MIMO spec in one campaign with the SISO spec {siso[0]}; run them "
                         "separately (the reports are docs/campaign.md and docs/campaign_mimo.md)")
    if mimo and getattr(args, "locked_in", None):
        raise UsageError(f"--locked-in: the supervisor's before/after table is for SISO specs, and {mimo[0]} is "
                         "MIMO; expected no --locked-in with MIMO specs")


def run(args: Any, paths: list[str], specs: list, make_design: Callable, plant_spec_of: Callable) -> int:
    """The MIMO scenario report into ``args.out``: every spec's off/always/gated campaign."""
    from .campaign import PLANT_SEEDS
    from .campaign_mimo import mimo_report_markdown, plant_text_of, plotted, run_mimo_campaign, sensor_cases
    from .outputs import atomic_file
    from .plant import MimoNonlinearPlant, NonlinearPlant

    plots = Path(args.plots) if args.plots else None
    out = Path(args.out)
    prefix = Path(os.path.relpath(plots, out.parent)).as_posix() if plots is not None else None
    if args.design and len(args.design) != len(paths):
        raise UsageError(f"--design: given {len(args.design)} time(s) for {len(paths)} spec(s); give one "
                         "--design per spec, in the same order, or none")
    parts = []
    for i, (path, spec) in enumerate(zip(paths, specs)):
        pspec = plant_spec_of(args.plant, spec, path) if args.plant else spec.plant
        plant = MimoNonlinearPlant(NonlinearPlant(pspec, spec.sampling_time)) if pspec is not None else None
        if spec.compensation != "gated":  # the comparison needs a calibrated detector per fault
            spec = dataclasses.replace(spec, compensation="gated")
        d = make_design(spec, i)
        if d.detector is None:
            raise UsageError(f"--design: {args.design[i]} has no detector; the off/always/gated campaign needs "
                             "a gated design")
        cases = sensor_cases(spec)
        rows = run_mimo_campaign(d, plant, plots, cases=cases)
        text = plant_text_of(dataclasses.replace(spec, plant=pspec))
        parts.append(mimo_report_markdown(rows, d, text, len(PLANT_SEEDS), prefix,
                                          tuple(sc.name for sc, j in cases if plotted(sc, j))))
        for r in rows:
            delay = "-" if r.delay is None else r.delay
            print(f"{spec.name:>16} {r.case:<16} {r.mode:<7} RMS " + " ".join(f"{v:.3f}" for v in r.rms)
                  + f"  end {r.end_error:.2f}%  delay {delay}  wrong bits {list(r.wrong_bits)}  "
                  f"false alarms {r.false_alarms}  switches {r.switches:.3g}")
    text = "\n".join(HEADER + parts)
    if args.studies:
        from .campaign_report import studies_markdown

        folders = [Path(f) for f in args.studies]
        text = text.rstrip("\n") + "\n\n" + "\n".join(isolation_markdown(f, out.parent) for f in folders) \
            + "\n" + studies_markdown(folders, out.parent)
    with atomic_file(out) as tmp:
        tmp.write_text(text.rstrip("\n") + "\n")
    print(f"wrote {out}")
    return 0


def isolation_markdown(folder: Path, doc_dir: Path) -> str:
    """The isolation over the drawn plants of a MIMO Monte Carlo study (its results.csv, the columns
    ``isolated`` and ``wrong_bits`` of mmdesign.campaign_engine): per scenario and mode, the runs, the
    isolated ones, those with a wrong bit or a false alarm, the detection delay and the RMS after."""
    import csv

    import numpy as np

    with open(folder / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "isolated" not in rows[0]:
        return ""
    rel = Path(os.path.relpath(folder, doc_dir)).as_posix()
    per = [c for c in rows[0] if c.startswith("rms_after_y")]
    lines = [f"## Isolation over the drawn plants: `{rel}`", "",
             f"From `{rel}/results.csv` ({len({r['run'] for r in rows})} drawn plants and noise seeds). *Isolated*: "
             "runs whose faulted sensor's bit is set at or after the fault's start and no other bit; *wrong bit*: "
             "runs with another sensor's bit set from the start on (any bit, without a sensor fault); *false "
             "alarm*: runs with a bit onset before the start. *Delay*: samples to the faulted sensor's bit, "
             "median / max over the runs that detect. *RMS after y_j*: median over the runs, of y_j - y_c,j "
             "from the fault's (or the disturbance's) start.", "",
             "| scenario | mode | runs | isolated | wrong bit | false alarm | delay 50% / max | "
             + " | ".join(f"RMS after y_{c[len('rms_after_y'):]}" for c in per) + " |",
             "|---|---|---|---|---|---|---|" + "---|" * len(per)]
    keys = list(dict.fromkeys((r["scenario"], r["mode"]) for r in rows))
    for sc, mode in keys:
        g = [r for r in rows if r["scenario"] == sc and r["mode"] == mode]
        iso = [float(r["isolated"]) for r in g]
        isolated = "-" if all(np.isnan(iso)) else str(int(np.nansum(iso)))
        wrong = sum(1 for r in g if int(float(r["wrong_bits"])) != 0)
        alarm = sum(1 for r in g if int(float(r["false_alarm"])) > 0)
        d = np.array([float(r["detection_delay"]) for r in g])
        d = d[np.isfinite(d)]
        delay = f"{np.median(d):.0f} / {np.max(d):.0f}" if len(d) else "-"
        vals = [np.array([float(r[c]) for r in g]) for c in per]
        after = " | ".join(f"{np.median(v[np.isfinite(v)]):.3f}" if np.any(np.isfinite(v)) else "-" for v in vals)
        lines.append(f"| {sc} | {mode} | {len(g)} | {isolated} | {wrong} | {alarm} | {delay} | {after} |")
    return "\n".join(lines) + "\n"
