"""Plots of a closed-loop run, as in the paper's figures (output, control, fault, states, switching).

Figures are built as ``matplotlib.figure.Figure`` objects, without pyplot: no backend is chosen
for the caller (a notebook keeps its own; ``import mmdesign`` imports this module), no window
opens and nothing needs closing.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.figure import Figure

from .reference import Trajectory
from .spec import Units


def state_labels(models: Sequence) -> list[str]:
    """One label per multimodel state x_j: the partial model it belongs to (its ``name:`` when
    given) and its index within that model, ``x_3: partial model 1 'high', state 2 of 3``."""
    labels = []
    for i, m in enumerate(models):
        for q in range(m.n):
            labels.append(f"{m.label(i)}, state {q + 1} of {m.n}")
    return labels


def axis_labels(spec=None) -> dict[str, str]:
    """The axis labels of the plots, with the units of the spec's ``units:`` mapping where it gives
    them (a unit it does not give is left out rather than guessed)."""
    units = getattr(spec, "units", None) or Units()
    F = np.asarray(getattr(spec, "F", 1.0), dtype=float)
    if F.size > 1:  # a MIMO spec's F (p x q): each fault in the units of its outputs
        fault = units.label("sensor faults f", "y")
    else:
        F = float(F)
        fault = units.label("sensor fault f", "y") if F == 1.0 \
            else f"sensor fault f ({units.label('F f', 'y')}, F = {F:g})"
    time_unit = f" {units.time}" if units.is_given("time") else ""
    T = f", T = {spec.sampling_time:g}{time_unit}" if spec is not None else ""
    return {"y": units.label("output y", "y"), "u": units.label("input u", "u"), "f": fault,
            "k": f"sample k{T}", "active": "active controller", "detected": "fault detected (0/1)",
            "state": " (units of the model's state)"}


def plot_run(ftc: Trajectory, nominal: Trajectory | None, path: Path, title: str, n_states: int,
             plant_states: Sequence[str] | None = None,
             labels: tuple[str, str] = ("with FTC", "without FTC"), spec=None) -> None:
    """Write :func:`run_figure` as a PNG."""
    run_figure(ftc, nominal, title, n_states, plant_states, labels, spec).savefig(path, dpi=80)


def run_figure(ftc: Trajectory, nominal: Trajectory | None, title: str, n_states: int,
               plant_states: Sequence[str] | None = None,
               labels: tuple[str, str] = ("with FTC", "without FTC"), spec=None) -> Figure:
    """The figure of a run: outputs of the run and of a comparison run, control, fault and
    estimate, every partial-model state with its estimate and error, and the active controller.

    ``labels`` name the run and the comparison run (their compensation modes). ``spec`` gives the
    axes their units (:func:`axis_labels`) and names the partial model of every state panel. ``plant_states`` names
    the states of a plant that is not the multimodel (a ``plant:`` section): the multimodel's
    estimates are then drawn alone, and the plant's own states on one more axis, since the two
    have no common coordinates.
    """
    main, other = labels
    names = state_labels(spec.partial_models) if spec is not None else \
        [f"partial-model state {j}" for j in range(n_states)]
    lab = axis_labels(spec)
    k = np.arange(ftc.steps)
    own = plant_states is None and ftc.x.shape[1] == n_states
    rows = 4 + n_states + (0 if own else 1)
    fig = Figure(figsize=(9, 2.0 * rows))
    ax = fig.subplots(rows, 1, sharex=True)
    ax[0].plot(k, ftc.y_ref, "k--", lw=1, label="reference $y_c$")
    ax[0].plot(k, ftc.y_true, lw=1.2, label=f"true output, {main}")
    if nominal is not None:
        ax[0].plot(k, nominal.y_true, lw=1, label=f"true output, {other}")
    ax[0].plot(k, ftc.y_meas, lw=0.6, alpha=0.6, label=f"measured output, {main}")
    ax[0].set_ylabel(lab["y"])
    ax[0].legend(fontsize=7, loc="best")
    ax[1].step(k, ftc.u, where="post", lw=1, label=f"u, {main}")
    if nominal is not None:
        ax[1].step(k, nominal.u, where="post", lw=0.8, label=f"u, {other}")
    ax[1].set_ylabel(lab["u"])
    ax[1].legend(fontsize=7)
    ax[2].plot(k, ftc.f, "k", lw=1, label="fault $f$")
    ax[2].plot(k, ftc.f_hat, "--", lw=1, label=r"estimate $\hat f$")
    ax[2].plot(k, ftc.f - ftc.f_hat, lw=0.8, label="error")
    ax[2].set_ylabel(lab["f"])
    ax[2].legend(fontsize=7)
    for j in range(n_states):
        a = ax[3 + j]
        if own:
            a.plot(k, ftc.x[:, j], lw=1, label=f"$x_{{{j}}}$")
            a.plot(k, ftc.xhat[:, j], "--", lw=1, label="estimate")
            a.plot(k, ftc.x[:, j] - ftc.xhat[:, j], lw=0.8, label="error")
        else:
            a.plot(k, ftc.xhat[:, j], "--", lw=1, label=f"multimodel estimate $\\hat x_{{{j}}}$")
        a.set_ylabel(f"$x_{{{j}}}$")
        a.set_title(f"$x_{{{j}}}$: {names[j]}{lab['state']}", fontsize=7, loc="left")
        a.legend(fontsize=6, loc="upper right")
    if not own:
        a = ax[3 + n_states]
        names = list(plant_states or [f"x_{j}" for j in range(ftc.x.shape[1])])
        for j in range(ftc.x.shape[1]):
            a.plot(k, ftc.x[:, j], lw=1, label=names[j] if j < len(names) else f"x_{j}")
        a.set_ylabel("plant states")
        a.legend(fontsize=6, loc="upper right")
    ax[-1].step(k, ftc.active, where="post")
    ax[-1].set_ylabel(lab["active"])
    ax[-1].set_xlabel(lab["k"])
    ax[0].set_title(title)
    fig.tight_layout()
    return fig


def plot_modes(runs: dict, path: Path, title: str, fault_start: int, spec=None) -> None:
    """Write a PNG comparing compensation modes on one run: true output and reference, control,
    fault and its estimate, and when the detector reports a fault; ``spec`` gives the units."""
    lab = axis_labels(spec)
    first = next(iter(runs.values()))
    k = np.arange(first.steps)
    fig = Figure(figsize=(9, 8))
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(k, first.y_ref, "k--", lw=1, label="reference")
    for mode, tr in runs.items():
        ax[0].plot(k, tr.y_true, lw=1, label=f"true output, {mode}")
        ax[1].step(k, tr.u, where="post", lw=0.8, label=mode)
        ax[2].plot(k, tr.f_hat, lw=0.8, label=f"f-hat, {mode}")
        if tr.detected is not None:
            ax[3].step(k, tr.detected, where="post", lw=1, label=mode)
    ax[2].plot(k, first.f, "k", lw=1.2, label="sensor fault f")
    for a in ax:
        a.axvline(fault_start, color="grey", lw=0.6, ls=":")
        a.legend(fontsize=7, loc="best")
    ax[0].set_ylabel(lab["y"])
    ax[1].set_ylabel(lab["u"])
    ax[2].set_ylabel(lab["f"])
    ax[3].set_ylabel(lab["detected"])
    ax[3].set_xlabel(lab["k"])
    ax[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
