"""What a Monte Carlo campaign writes: ``results.csv``, ``summary.md`` and the figures.

Every text and label comes from the spec: its name, the scenarios' descriptions, the ``units:`` of
u, y and time, the campaign's tolerances and the plant's declared uncertainty.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .campaign_spec import METRICS

QUANTILES = (0.05, 0.5, 0.95)
# what each figure is, and whether it carries the unit of y
FIGURES = {
    "rms": ("RMS of y - y_c over the run", True),
    "rms_settled": ("RMS of y - y_c, settled samples", True),
    "peak": ("max abs(y - y_c), settled samples", True),
    "detected": ("fault detected (0/1)", False),
    "detection_delay": ("detection delay, samples", False),
    "false_alarm": ("false alarms (onsets)", False),
    "f_hat_rms": ("RMS of f-hat - f", True),
    "switches": ("controller switches", False),
    "saturated_share": ("share of samples saturated", False),
    "dominant_share": ("share of settled samples on the dominant model", False),
    "rms_after": ("RMS of y - y_c after the fault", True),
}
# the figures compared run by run between two modes (gated against off), and the quantiles shown
PAIRED = ("rms", "rms_settled", "rms_after")
PAIRED_QUANTILES = (0.5, 0.95, 0.99)
PROMPT = 10  # samples: a detection at most this late after the fault's start is counted as prompt


@dataclass(frozen=True)
class Context:
    """What the report says about the campaign (all from the spec and the command)."""

    spec_name: str
    runs: int
    seed: int
    modes: tuple[str, ...]
    scenarios: tuple[tuple[str, str], ...]  # (name, description)
    faulted: frozenset[str]  # scenarios with a sensor fault
    unsettled: frozenset[str]  # scenarios without settled samples
    uncertainty: tuple[tuple[str, str], ...]  # (parameter, distribution text)
    tolerances: tuple[tuple[str, float], ...]
    units_y: str
    units_u: str
    units_time: str
    T: float
    plant_text: str  # how the plant was integrated and checked
    settle: int
    command: str
    windowed: frozenset[str] = frozenset()  # scenarios with a fault or a disturbance: they have rms_after
    window: int | None = None  # samples of rms_after (None: to the end of the run)


def _fmt(x: Any) -> str:
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    return repr(x) if math.isfinite(x) else ("nan" if math.isnan(x) else repr(x))


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[tuple]) -> None:
    """One row per run, scenario and mode; floats in their shortest round-trip form."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for row in rows:
            w.writerow([v if isinstance(v, str) else _fmt(v) for v in row])


def _label(metric: str, ctx: Context) -> str:
    text, with_unit = FIGURES[metric]
    return f"{text} ({ctx.units_y})" if with_unit else text


def _unit(metric: str, ctx: Context) -> str:
    if FIGURES[metric][1]:
        return f" {ctx.units_y}"
    return " samples" if metric == "detection_delay" else ""


def _met(values: dict[str, np.ndarray], ctx: Context, scenario: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per tolerance, whether each run meets it (None where it does not apply), and all of them."""
    out = {}
    for name, limit in ctx.tolerances:
        if name == "detection_delay" and scenario not in ctx.faulted:
            continue
        if name in ("rms_settled", "peak") and scenario in ctx.unsettled:
            continue
        if name == "rms_after" and scenario not in ctx.windowed:
            continue
        v = values[name]
        out[name] = np.where(np.isnan(v), False, v <= limit)  # a missing figure (no detection) fails
    n = len(next(iter(values.values())))
    every = np.ones(n, dtype=bool)
    for ok in out.values():
        every &= ok
    return out, every


def table(columns: Sequence[str], rows: Sequence[tuple]) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """(scenario, mode) -> figure -> the runs' values."""
    idx = {c: j for j, c in enumerate(columns)}
    groups: dict[tuple[str, str], list[tuple]] = {}
    for r in rows:
        groups.setdefault((r[idx["scenario"]], r[idx["mode"]]), []).append(r)
    return {key: {m: np.array([float(r[idx[m]]) for r in g]) for m in METRICS} for key, g in groups.items()}


def paired(columns: Sequence[str], rows: Sequence[tuple], scenario: str, figure: str, mode: str,
           against: str) -> np.ndarray:
    """figure(mode) - figure(against) of each run of ``scenario`` that has both (the same plant and noise)."""
    idx = {c: j for j, c in enumerate(columns)}
    by: dict[str, dict[int, float]] = {mode: {}, against: {}}
    for r in rows:
        if r[idx["scenario"]] == scenario and r[idx["mode"]] in by:
            by[r[idx["mode"]]][int(r[idx["run"]])] = float(r[idx[figure]])
    runs = sorted(set(by[mode]) & set(by[against]))
    d = np.array([by[mode][i] - by[against][i] for i in runs])
    return d[np.isfinite(d)]


def paired_markdown(ctx: Context, columns: Sequence[str], rows: Sequence[tuple], mode: str = "gated",
                    against: str = "off") -> list[str]:
    """The run-by-run comparison of ``mode`` with ``against``: per scenario, the false-alarm runs and the
    detection delay quantiles of ``mode``, and the quantiles and the largest of the difference of each
    figure of :data:`PAIRED` (negative: ``mode`` better on every run)."""
    if mode not in ctx.modes or against not in ctx.modes:
        return []
    data = table(columns, rows)
    window = f"{ctx.window} samples" if ctx.window is not None else "the end of the run"
    qs = " / ".join(f"{100 * q:g}%" for q in PAIRED_QUANTILES)
    lines = [f"## {mode.capitalize()} against {against}, run by run", "",
             f"Each run is one drawn plant and noise in both modes. *False-alarm runs*: runs of {mode} with a "
             f"detection before the sensor fault's start (any, without a sensor fault). *Delay*: samples from the "
             f"fault's start to {mode}'s first detection ({qs} / max over the runs that detect; *within {PROMPT}*: runs "
             f"detecting in at most {PROMPT} samples). *RMS after*: of y - y_c from the fault's (or the disturbance's) "
             f"start to {window}, in {ctx.units_y}. *{mode} - {against}*: the difference of a figure on the same "
             f"run, {qs} / max over the runs ({ctx.units_y}; a negative max: {mode} better on every run).", "",
             f"| scenario | runs | false-alarm runs | delay {qs} / max | within {PROMPT} | undetected | "
             f"RMS after, {mode}: {qs} / max | RMS after, {against}: 50% | runs {mode} RMS after < {against} | "
             + " | ".join(f"{mode} - {against}, {f}" for f in PAIRED) + " |",
             "|---|---|---|---|---|---|---|---|---|" + "---|" * len(PAIRED)]

    def qtext(v: np.ndarray, digits: str) -> str:
        if not len(v):
            return "-"
        return " / ".join(format(x, digits) for x in (*np.quantile(v, PAIRED_QUANTILES), np.max(v)))

    for name, _ in ctx.scenarios:
        g, o = data.get((name, mode)), data.get((name, against))
        if g is None or o is None:
            continue
        n = len(g["rms"])
        fa = int(np.sum(g["false_alarm"] > 0))
        if name in ctx.faulted:
            delay = g["detection_delay"][np.isfinite(g["detection_delay"])]
            dcells = [qtext(delay, ".0f"), str(int(np.sum(delay <= PROMPT))), str(n - len(delay))]
        else:
            dcells = ["-", "-", "-"]
        if name in ctx.windowed:
            ra = g["rms_after"][np.isfinite(g["rms_after"])]
            diff = paired(columns, rows, name, "rms_after", mode, against)
            acells = [qtext(ra, ".3f"), f"{np.median(o['rms_after'][np.isfinite(o['rms_after'])]):.3f}",
                      str(int(np.sum(diff < 0)))]
        else:
            acells = ["-", "-", "-"]
        pcells = []
        for f in PAIRED:
            diff = paired(columns, rows, name, f, mode, against)
            pcells.append(" / ".join(f"{x:+.3f}" for x in (*np.quantile(diff, PAIRED_QUANTILES), np.max(diff)))
                          if len(diff) else "-")
        lines.append(f"| {name} | {n} | {fa} | " + " | ".join(dcells + acells + pcells) + " |")
    return lines + [""]


def summary_markdown(ctx: Context, columns: Sequence[str], rows: Sequence[tuple], figures: Sequence[str]) -> str:
    data = table(columns, rows)
    lines = [f"# Campaign: {ctx.spec_name}", "",
             f"Written by `{ctx.command}`; do not edit by hand.", "",
             f"{ctx.runs} runs x {len(ctx.scenarios)} scenarios x {len(ctx.modes)} modes "
             f"({', '.join(ctx.modes)}) = {len(rows)} closed-loop runs, seed {ctx.seed}. "
             f"Sampling time T = {ctx.T:g} {ctx.units_time}; y in {ctx.units_y}, u in {ctx.units_u}.", ""]
    if ctx.uncertainty:
        lines += ["Each run draws the plant's parameters (the same draw in every scenario and mode of the run):", "",
                  "| parameter | distribution |", "|---|---|", *[f"| {p} | {d} |" for p, d in ctx.uncertainty], ""]
    else:
        lines += ["The plant has no declared uncertainty: the runs differ in their noise only.", ""]
    lines += [ctx.plant_text, "",
              f"*Settled*: samples at least {ctx.settle} after k = 0 and after the last reference change. "
              "Quantiles and means are over the runs that have the figure (`n`); a detection delay exists "
              "only where the fault was detected.", ""]
    if ctx.tolerances:
        lines += ["Tolerances (a run meets one if its figure is at most the limit; a missing figure fails it): "
                  + ", ".join(f"{n} <= {v:g}{_unit(n, ctx)}" for n, v in ctx.tolerances) + ".", ""]
        lines += ["## Probability of meeting the tolerances", "",
                  "| scenario | mode | " + " | ".join(n for n, _ in ctx.tolerances) + " | all |",
                  "|---|---|" + "---|" * (len(ctx.tolerances) + 1)]
        for name, _ in ctx.scenarios:
            for mode in ctx.modes:
                if (name, mode) not in data:
                    continue
                met, every = _met(data[(name, mode)], ctx, name)
                cells = [f"{np.mean(met[n]):.3f}" if n in met else "-" for n, _ in ctx.tolerances]
                lines.append(f"| {name} | {mode} | " + " | ".join(cells) + f" | {np.mean(every):.3f} |")
        lines.append("")
    lines += paired_markdown(ctx, columns, rows)
    for name, description in ctx.scenarios:
        lines += [f"## {name}", "", description or "(no description)", "",
                  "| mode | figure | mean | 5% | 50% | 95% | n |", "|---|---|---|---|---|---|---|"]
        for mode in ctx.modes:
            vals = data.get((name, mode))
            if vals is None:
                continue
            for m in METRICS:
                v = vals[m][~np.isnan(vals[m])]
                if len(v):
                    q = np.quantile(v, QUANTILES)
                    lines.append(f"| {mode} | {_label(m, ctx)} | {np.mean(v):.4g} | {q[0]:.4g} | {q[1]:.4g} | "
                                 f"{q[2]:.4g} | {len(v)} |")
                else:
                    lines.append(f"| {mode} | {_label(m, ctx)} | - | - | - | - | 0 |")
        lines.append("")
    if figures:
        lines += ["## Figures", "", *[f"![{Path(f).stem}]({Path(f).name})" for f in figures], ""]
    return "\n".join(lines)


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_histograms(ctx: Context, columns: Sequence[str], rows: Sequence[tuple], metric: str, path: Path) -> None:
    """One axis per scenario, the runs' ``metric`` by mode."""
    plt = _pyplot()
    data = table(columns, rows)
    n = len(ctx.scenarios)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n + 0.6), squeeze=False)
    for ax, (name, _) in zip(axes[:, 0], ctx.scenarios):
        allv = [data[(name, m)][metric] for m in ctx.modes if (name, m) in data]
        finite = np.concatenate([v[np.isfinite(v)] for v in allv]) if allv else np.zeros(0)
        bins = np.histogram_bin_edges(finite, bins=30) if len(finite) else 10
        for mode in ctx.modes:
            if (name, mode) in data:
                v = data[(name, mode)][metric]
                ax.hist(v[np.isfinite(v)], bins=bins, alpha=0.5, label=mode)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("runs")
        ax.set_xlabel(_label(metric, ctx))
        ax.legend(fontsize=7)
    fig.suptitle(f"{ctx.spec_name}: {FIGURES[metric][0]} over {ctx.runs} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_trajectory(ctx: Context, rows: np.ndarray, cols: Sequence[str], title: str, path: Path) -> None:
    """One run's output and reference, input, fault and its estimate, detection; time in the spec's unit."""
    plt = _pyplot()
    c = {n: j for j, n in enumerate(cols)}
    t = np.arange(rows.shape[0]) * ctx.T
    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, rows[:, c["y_ref"]], "k--", lw=1, label="reference $y_c$")
    ax[0].plot(t, rows[:, c["y_true"]], lw=1.2, label="true output y")
    ax[0].plot(t, rows[:, c["y_meas"]], lw=0.5, alpha=0.6, label="measured output")
    ax[0].set_ylabel(f"output ({ctx.units_y})")
    ax[0].legend(fontsize=7)
    ax[1].step(t, rows[:, c["u"]], where="post", lw=1)
    ax[1].set_ylabel(f"input u ({ctx.units_u})")
    ax[2].plot(t, rows[:, c["f"]], "k", lw=1, label="sensor fault f")
    ax[2].plot(t, rows[:, c["f_hat"]], "--", lw=1, label=r"estimate $\hat f$")
    ax[2].set_ylabel(f"fault ({ctx.units_y})")
    ax[2].legend(fontsize=7)
    ax[3].step(t, rows[:, c["detected"]], where="post", lw=1, label="detected")
    ax[3].step(t, rows[:, c["active"]], where="post", lw=0.8, label="applied controller")
    ax[3].set_ylabel("detection, controller")
    ax[3].legend(fontsize=7)
    ax[3].set_xlabel(f"time ({ctx.units_time})")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


STUDIES_HEADING = "## Monte Carlo studies"


def studies_markdown(folders: Sequence[Path], doc_dir: Path) -> str:
    """The Monte Carlo studies written by ``campaign --runs ... --out DIR``, for a Markdown file in
    ``doc_dir``: each folder's summary.md with its headings two levels down and its links made
    relative to ``doc_dir``."""
    import os
    import re

    lines = [STUDIES_HEADING, "",
             "Each study below is the `summary.md` of one `mmdesign campaign SPEC --runs N --seed S --out DIR` "
             "(its command is in its first line); the runs, one row each, are in the folder's `results.csv`.", ""]
    for folder in folders:
        folder = Path(folder)
        rel = Path(os.path.relpath(folder, doc_dir)).as_posix()
        text = (folder / "summary.md").read_text()
        text = re.sub(r"^(#+) ", lambda m: "#" * (len(m.group(1)) + 2) + " ", text, flags=re.M)
        text = re.sub(r"\]\(([^)/]+\.png)\)", lambda m: f"]({rel}/{m.group(1)})", text)
        lines += [text.rstrip("\n"), "", f"Runs: [{rel}/results.csv]({rel}/results.csv).", ""]
    return "\n".join(lines)
