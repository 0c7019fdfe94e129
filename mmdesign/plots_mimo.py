"""The figure of a MIMO closed-loop run (issue 19): one panel per output, the inputs, the faults and
their estimates, the active controller and the detection bit mask.

Like :mod:`mmdesign.plots` it builds a ``matplotlib.figure.Figure`` without pyplot, its axes labelled
with the spec's ``units:`` (:func:`mmdesign.plots.axis_labels`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .plots import axis_labels
from .reference_mimo import MimoTrajectory


def mimo_run_figure(run: MimoTrajectory, nominal: MimoTrajectory | None, title: str, spec,
                    labels: tuple[str, str] = ("with FTC", "without FTC")) -> Figure:
    """Outputs y_j (true, measured, and the reference of a tracked output), the inputs u_j, every
    fault f_j with its estimate, the active controller and, for a gated run, the bit mask of the faults
    detected (bit j: fault j). ``nominal``: a run in another compensation mode, drawn beside this one."""
    main, other = labels
    lab = axis_labels(spec)
    p, m, q = run.y_true.shape[1], run.u.shape[1], run.f.shape[1]
    tracked = list(spec.tracked)
    k = np.arange(run.steps)
    rows = p + 3 + (1 if run.detected is not None else 0)
    fig = Figure(figsize=(9, 1.9 * rows))
    ax = fig.subplots(rows, 1, sharex=True)
    for j in range(p):
        a = ax[j]
        if j in tracked:
            a.plot(k, run.y_ref[:, tracked.index(j)], "k--", lw=1, label=f"reference $y_{{c,{j}}}$")
        a.plot(k, run.y_true[:, j], lw=1.2, label=f"true $y_{{{j}}}$, {main}")
        if nominal is not None:
            a.plot(k, nominal.y_true[:, j], lw=1, label=f"true $y_{{{j}}}$, {other}")
        a.plot(k, run.y_meas[:, j], lw=0.6, alpha=0.6, label=f"measured $y_{{{j}}}$, {main}")
        a.set_ylabel(lab["y"].replace("output y", f"output y_{j}"))
        a.set_title(f"output {j}" + (" (tracked)" if j in tracked else " (measured only)"), fontsize=7, loc="left")
        a.legend(fontsize=6, loc="best")
    a = ax[p]
    for j in range(m):
        a.step(k, run.u[:, j], where="post", lw=1, label=f"$u_{{{j}}}$, {main}")
        if nominal is not None:
            a.step(k, nominal.u[:, j], where="post", lw=0.8, alpha=0.7, label=f"$u_{{{j}}}$, {other}")
    a.set_ylabel(lab["u"])
    a.legend(fontsize=6, loc="best")
    a = ax[p + 1]
    for j in range(q):
        line = a.plot(k, run.f[:, j], lw=1, label=f"fault $f_{{{j}}}$")[0]
        a.plot(k, run.f_hat[:, j], "--", lw=1, color=line.get_color(), label=rf"estimate $\hat f_{{{j}}}$")
    a.set_ylabel(lab["f"])
    a.legend(fontsize=6, loc="best")
    ax[p + 2].step(k, run.active, where="post")
    ax[p + 2].set_ylabel(lab["active"])
    if run.detected is not None:
        a = ax[p + 3]
        for j in range(q):
            a.step(k, (np.asarray(run.detected, dtype=int) >> j) & 1, where="post", lw=1, label=f"fault {j}")
        a.set_ylabel("fault detected (bit j)")
        a.legend(fontsize=6, loc="best")
    ax[-1].set_xlabel(lab["k"])
    ax[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_mimo_run(run: MimoTrajectory, nominal: MimoTrajectory | None, path: Path, title: str, spec,
                  labels: tuple[str, str] = ("with FTC", "without FTC")) -> None:
    """Write :func:`mimo_run_figure` to ``path`` (its suffix picks the format)."""
    mimo_run_figure(run, nominal, title, spec, labels).savefig(path, dpi=80)
