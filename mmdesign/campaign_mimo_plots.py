"""The figure of one MIMO campaign case: the three compensation modes side by side (docs/campaign_mimo.md).

Rows: each tracked output against its reference, the inputs, each fault's estimate against the fault
applied, and the gated mode's detected bits (one step line per sensor). Units from the spec's ``units:``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure


def plot_mimo_modes(d, runs: dict, path: Path, title: str, fault_start: int) -> None:
    """Write a PNG of ``runs`` (mode -> :class:`mmdesign.verify_mimo.MimoRun`) of one case."""
    spec, mm = d.spec, d.mm
    units = spec.units
    first = next(iter(runs.values()))
    k = np.arange(len(first.active))
    tracked = list(mm.tracked)
    n_rows = len(tracked) + 3
    fig = Figure(figsize=(9, 2.0 * n_rows))
    ax = fig.subplots(n_rows, 1, sharex=True)
    for i, t in enumerate(tracked):
        ax[i].plot(k, first.y_ref[:, i], "k--", lw=1, label="reference")
        for mode, r in runs.items():
            ax[i].plot(k, r.y_true[:, t], lw=0.9, label=mode)
        ax[i].set_ylabel(units.label(f"y_{t} (true)", "y"), fontsize=8)
    a_u = ax[len(tracked)]
    for mode, r in runs.items():
        for j in range(mm.m):
            a_u.step(k, r.u[:, j], where="post", lw=0.7, label=f"u_{j}, {mode}")
    a_u.set_ylabel(units.label("inputs u", "u"), fontsize=8)
    a_f = ax[len(tracked) + 1]
    for j in range(mm.q):
        a_f.plot(k, first.f[:, j], "k", lw=1.0 if np.any(first.f[:, j]) else 0.4)
        a_f.plot(k, runs.get("gated", first).f_hat[:, j], lw=0.8, label=f"f-hat_{j} (gated)")
    a_f.set_ylabel(units.label("f (black), f-hat", "y"), fontsize=8)
    a_d = ax[-1]
    gated = runs.get("gated")
    if gated is not None:
        for j in range(mm.q):
            a_d.step(k, ((gated.detected.astype(np.int64) >> j) & 1) + 1.2 * j, where="post", lw=1,
                     label=f"bit {j} (sensor {j})")
    a_d.set_ylabel("detected bits\n(bit j offset 1.2 j)", fontsize=8)
    time_unit = f" {units.time}" if units.is_given("time") else ""
    a_d.set_xlabel(f"sample k, T = {spec.sampling_time:g}{time_unit}")
    for a in ax:
        a.axvline(fault_start, color="grey", lw=0.6, ls=":")
        a.legend(fontsize=6, loc="best", ncol=3)
        a.tick_params(labelsize=7)
    ax[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=72)


def plot_loop_trajectory_mimo(ctx, rows: np.ndarray, cols, title: str, path: Path) -> None:
    """One Monte Carlo run of a MIMO loop (its recorded rows, mmdesign.campaign_loop.loop_columns): each
    output and its reference, the inputs, each fault and its estimate, the detected bits and the applied
    controller; time in the spec's unit."""
    from .campaign_engine import column

    t = np.arange(rows.shape[0]) * ctx.T
    y_ref, y_true, y_meas = (column(rows, cols, n) for n in ("y_ref", "y_true", "y_meas"))
    u, f, f_hat = (column(rows, cols, n) for n in ("u", "f", "f_hat"))
    mask = np.nan_to_num(column(rows, cols, "detected")).astype(np.int64)
    p = y_true.shape[1]
    fig = Figure(figsize=(9, 2.0 * (p + 3)))
    ax = fig.subplots(p + 3, 1, sharex=True)
    for j in range(p):
        if np.any(np.isfinite(y_ref[:, j])):
            ax[j].plot(t, y_ref[:, j], "k--", lw=1, label="reference y_c")
        ax[j].plot(t, y_true[:, j], lw=1.2, label="true output")
        ax[j].plot(t, y_meas[:, j], lw=0.5, alpha=0.6, label="measured output")
        ax[j].set_ylabel(f"y_{j} ({ctx.units_y})", fontsize=8)
        ax[j].legend(fontsize=6)
    for j in range(u.shape[1]):
        ax[p].step(t, u[:, j], where="post", lw=1, label=f"u_{j}")
    ax[p].set_ylabel(f"inputs ({ctx.units_u})", fontsize=8)
    ax[p].legend(fontsize=6)
    for j in range(f.shape[1]):
        line, = ax[p + 1].plot(t, f[:, j], lw=1, label=f"f_{j}")
        ax[p + 1].plot(t, f_hat[:, j], "--", lw=1, color=line.get_color(), label=f"f-hat_{j}")
    ax[p + 1].set_ylabel(f"faults ({ctx.units_y})", fontsize=8)
    ax[p + 1].legend(fontsize=6, ncol=2)
    for j in range(f.shape[1]):
        ax[p + 2].step(t, ((mask >> j) & 1) * 0.4 + 0.05 * j, where="post", lw=1, label=f"bit {j}")
    ax[p + 2].step(t, column(rows, cols, "active"), where="post", lw=0.8, label="applied controller")
    ax[p + 2].set_ylabel("bits, controller", fontsize=8)
    ax[p + 2].legend(fontsize=6)
    ax[p + 2].set_xlabel(f"time ({ctx.units_time})")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
