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
    """The figures of an identification, as printed by ``mmdesign identify``."""
    f = ident.figures
    uu = f" {unit_u}" if unit_u else ""
    uy = f" {unit_y}" if unit_y else ""
    lines = [
        f"data: {ident.record.source}; training samples 0-{ident.n_train - 1}, validation "
        f"{ident.n_train}-{ident.record.steps - 1}",
        f"input range covered: training [{f['u_train_min']:.6g}, {f['u_train_max']:.6g}]{uu}, validation "
        f"[{f['u_val_min']:.6g}, {f['u_val_max']:.6g}]{uu}; activation shares "
        + ", ".join(f"{s:.3f}" for s in ident.shares),
        f"fit: validation NRMSE {f['nrmse_validation']:.4f} (training {f['nrmse_training']:.4f}), "
        f"RMSE {f['rmse_validation']:.4g}{uy}, peak error {f['peak_error']:.4g}{uy} at k = {int(f['peak_k'])}",
        f"IPOPT: {ident.status}, {ident.iterations} iterations, solve {ident.solve_time:.3f} s, "
        f"build {ident.build_time:.3f} s",
        f"activation: centers [{', '.join(f'{c:.6g}' for c in ident.centers)}], sigma {ident.sigma:.6g}",
    ]
    for i, m in enumerate(ident.models):
        lines.append(f"partial model {i}: order {len(m.A)}, eigenvalues {eigenvalue_text(m.eigenvalues)}, "
                     f"DC gain {m.dc_gain:.6g}")
    return "\n".join(lines)


def eigenvalue_text(ev: np.ndarray) -> str:
    """Eigenvalues as the reports print them: [0.98, 0.5+0.1j]."""
    return "[" + ", ".join(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.3g}j" for z in ev) + "]"


def check_identified(ident: Identified, nrmse_max: float, unit_u: str = "", unit_y: str = "") -> None:
    """Refuse (exit status 3) a model above the NRMSE threshold, or whose data missed the centers."""
    reasons = coverage_problems(ident)
    f = ident.figures
    if not f["nrmse_validation"] <= nrmse_max:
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

    def label(what: str, key: str) -> str:
        return units.label(what, key) if units is not None else what

    k = np.arange(ident.record.steps)
    time_unit = units.given_unit("time") if units is not None else None
    if time_unit == "s":
        t, t_label = k * T / 3600.0, "time [h]"
    else:
        t, t_label = k * T, label("time", "time") if time_unit else f"time (k T, T = {T:g})"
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
