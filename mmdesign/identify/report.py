"""The figures of an identification: the text ``mmdesign identify`` prints, the refusal, the plot."""
from __future__ import annotations

from typing import TYPE_CHECKING

from pathlib import Path

import numpy as np

if TYPE_CHECKING:
    from ..spec import Units

from ..errors import ModelRefused
from .fit import Identified, coverage_problems


def report(ident: Identified, unit_u: str = "", unit_y: str = "") -> str:
    """The figures of an identification, as printed by ``mmdesign identify`` (a MIMO record's: the input
    ranges per input, the fit per output, the DC gain matrices)."""
    f = ident.figures
    rec = ident.record
    uu = f" {unit_u}" if unit_u else ""
    uy = f" {unit_y}" if unit_y else ""
    if rec.mimo:
        covered = ("input ranges covered: training " + ", ".join(
            f"u_{l} [{f[f'u_train_min_{l}']:.6g}, {f[f'u_train_max_{l}']:.6g}]" for l in range(rec.m)) + f"{uu}, "
            "validation " + ", ".join(f"u_{l} [{f[f'u_val_min_{l}']:.6g}, {f[f'u_val_max_{l}']:.6g}]"
                                      for l in range(rec.m)) + uu)
        fit = "fit per output (validation NRMSE, training NRMSE, fit = 100 (1 - NRMSE) %): " + fit_text(ident, unit_y)
        activation = (f"activation: centers [{', '.join(vector_text(c) for c in ident.centers)}], "
                      f"sigma {vector_text(ident.sigma)}")
        gains = [matrix_text(m.dc_gain_matrix) for m in ident.models]
    else:
        covered = (f"input range covered: training [{f['u_train_min']:.6g}, {f['u_train_max']:.6g}]{uu}, validation "
                   f"[{f['u_val_min']:.6g}, {f['u_val_max']:.6g}]{uu}")
        fit = (f"fit: validation NRMSE {f['nrmse_validation']:.4f} (training {f['nrmse_training']:.4f}), "
               f"RMSE {f['rmse_validation']:.4g}{uy}, peak error {f['peak_error']:.4g}{uy} at k = {int(f['peak_k'])}")
        activation = f"activation: centers [{', '.join(f'{c:.6g}' for c in ident.centers)}], sigma {ident.sigma:.6g}"
        gains = [f"{m.dc_gain:.6g}" for m in ident.models]
    lines = [
        f"data: {rec.source}; training samples 0-{ident.n_train - 1}, validation "
        f"{ident.n_train}-{rec.steps - 1}",
        covered + "; activation shares " + ", ".join(f"{s:.3f}" for s in ident.shares),
        fit,
        f"IPOPT: {ident.status}, {ident.iterations} iterations, solve {ident.solve_time:.3f} s, "
        f"build {ident.build_time:.3f} s",
        activation,
    ]
    for i, (m, gain) in enumerate(zip(ident.models, gains)):
        lines.append(f"partial model {i}: order {len(m.A)}, eigenvalues {eigenvalue_text(m.eigenvalues)}, "
                     f"DC gain {gain}")
    return "\n".join(lines)


def fit_text(ident: Identified, unit_y: str = "") -> str:
    """The fit of every output of a MIMO identification, one clause each: ``y_0 0.0123 (training 0.0110,
    fit 98.8 %), RMSE 0.05 cm, peak error 0.2 cm at k = 1400``."""
    f = ident.figures
    uy = f" {unit_y}" if unit_y else ""
    return "; ".join(
        f"y_{j} {f[f'nrmse_validation_{j}']:.4f} (training {f[f'nrmse_training_{j}']:.4f}, fit "
        f"{100.0 * (1.0 - f[f'nrmse_validation_{j}']):.1f} %), RMSE {f[f'rmse_validation_{j}']:.4g}{uy}, peak error "
        f"{f[f'peak_error_{j}']:.4g}{uy} at k = {int(f[f'peak_k_{j}'])}" for j in range(ident.record.p))


def vector_text(v) -> str:
    """A number as ``%.6g``, a vector as ``[a, b]``."""
    return f"{v:.6g}" if np.ndim(v) == 0 else "[" + ", ".join(f"{x:.6g}" for x in np.ravel(v)) + "]"


def matrix_text(M: np.ndarray) -> str:
    """A matrix as ``[[a, b]; [c, d]]`` (rows), for reports."""
    return "[" + "; ".join(vector_text(row) for row in np.atleast_2d(M)) + "]"


def eigenvalue_text(ev: np.ndarray) -> str:
    """Eigenvalues as the reports print them: [0.98, 0.5+0.1j]."""
    return "[" + ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.3g}j" for z in ev) + "]"


def check_identified(ident: Identified, nrmse_max: float, unit_u: str = "", unit_y: str = "") -> None:
    """Refuse (exit status 3) a model above the NRMSE threshold, or whose data missed the centers."""
    reasons = coverage_problems(ident)
    f = ident.figures
    if ident.record.mimo:  # every output's fit counts: the worst ones named
        bad = [j for j in range(ident.record.p) if not f[f"nrmse_validation_{j}"] <= nrmse_max]
        if bad:
            reasons.insert(0, "validation NRMSE " + ", ".join(f"{f[f'nrmse_validation_{j}']:.4f} of output y_{j}"
                                                              for j in bad)
                           + f" above identification.nrmse_max = {nrmse_max:g}")
    elif not f["nrmse_validation"] <= nrmse_max:
        reasons.insert(0, f"validation NRMSE {f['nrmse_validation']:.4f} is above identification.nrmse_max = "
                          f"{nrmse_max:g}")
    if not all(m.finite for m in ident.models):
        reasons.insert(0, "the solver returned non-finite parameters")
    if reasons:
        raise ModelRefused("identified model refused: " + "; ".join(reasons) + "\n" + report(ident, unit_u, unit_y))


def plot_fit(ident: Identified, path: Path, title: str, T: float, units: Units | None = None) -> None:
    """Write :func:`fit_figure` as a PNG."""
    import matplotlib.pyplot as plt

    fig = fit_figure(ident, title, T, units)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fit_figure(ident: Identified, title: str, T: float, units: Units | None = None):
    """Measured and simulated output, their error and the input, training and validation shaded;
    axes in the spec's ``units:`` where it gives them (time in hours when its unit is s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if np.ndim(ident.record.u) == 2:  # a MIMO record (Record.mimo)
        return _fit_figure_mimo(ident, title, T, units)

    def label(what: str, key: str) -> str:
        return units.label(what, key) if units is not None else what

    t, t_label = _time_axis(ident, T, units)
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    ax[0].plot(t, ident.record.y, lw=0.6, label="measured")
    ax[0].plot(t, ident.y_model, lw=1.0, label="multimodel (output error)")
    ax[0].set_ylabel(label("output y", "y"))
    ax[0].legend(fontsize=7)
    ax[1].plot(t, ident.record.y - ident.y_model, lw=0.7)
    ax[1].set_ylabel(label("y - y_MM", "y"))
    ax[2].step(t, ident.record.u, where="post", lw=0.8)
    for c in ident.centers:
        ax[2].axhline(c, color="k", lw=0.5, ls=":")
    ax[2].set_ylabel(label("input u", "u") + " (centers dotted)")
    ax[2].set_xlabel(t_label)
    for a in ax:
        a.axvspan(t[ident.n_train], t[-1], color="0.9", zorder=-1)
    ax[0].set_title(f"{title} (validation shaded: NRMSE {ident.figures['nrmse_validation']:.3f})")
    fig.tight_layout()
    return fig


def _time_axis(ident: Identified, T: float, units: Units | None) -> tuple[np.ndarray, str]:
    """The plots' time axis: hours when the spec's time unit is s, else k T."""
    k = np.arange(ident.record.steps)
    time_unit = units.given_unit("time") if units is not None else None
    if time_unit == "s":
        return k * T / 3600.0, "time [h]"
    return k * T, units.label("time", "time") if time_unit and units is not None else f"time (k T, T = {T:g})"


def _fit_figure_mimo(ident: Identified, title: str, T: float, units: Units | None = None):
    """:func:`fit_figure` of a MIMO identification: one panel per output (measured and multimodel), the
    errors, the inputs."""
    import matplotlib.pyplot as plt

    def label(what: str, key: str) -> str:
        return units.label(what, key) if units is not None else what

    rec = ident.record
    t, t_label = _time_axis(ident, T, units)
    fig, ax = plt.subplots(rec.p + 2, 1, figsize=(9, 2.0 + 1.6 * (rec.p + 2)), sharex=True)
    for j in range(rec.p):
        ax[j].plot(t, rec.y[:, j], lw=0.6, label="measured")
        ax[j].plot(t, ident.y_model[:, j], lw=1.0, label="multimodel (output error)")
        ax[j].set_ylabel(label(f"y_{j}", "y"))
        ax[j].set_title(f"y_{j}: validation NRMSE {ident.figures[f'nrmse_validation_{j}']:.3f}", fontsize=8)
    ax[0].legend(fontsize=7)
    for j in range(rec.p):
        ax[rec.p].plot(t, rec.y[:, j] - ident.y_model[:, j], lw=0.7, label=f"y_{j}")
    ax[rec.p].set_ylabel(label("y - y_MM", "y"))
    ax[rec.p].legend(fontsize=7)
    for l in range(rec.m):
        ax[-1].step(t, rec.u[:, l], where="post", lw=0.8, label=f"u_{l}")
    ax[-1].set_ylabel(label("inputs u", "u"))
    ax[-1].legend(fontsize=7)
    ax[-1].set_xlabel(t_label)
    for a in ax:
        a.axvspan(t[ident.n_train], t[-1], color="0.9", zorder=-1)
    fig.suptitle(f"{title} (validation shaded: worst NRMSE {ident.figures['nrmse_validation']:.3f})")
    fig.tight_layout()
    return fig
