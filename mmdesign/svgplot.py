"""Figures of the design report as inline SVG text: reproducible bytes, text kept as text.

matplotlib writes SVG with a date and random element ids by default; both are fixed here
(``metadata={'Date': None}``, ``svg.hashsalt``) so the same design gives the same report.
"""
from __future__ import annotations

import io
import re
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .spec import unit_label as label  # noqa: E402

STYLE = {"svg.hashsalt": "mmdesign", "svg.fonttype": "none", "font.size": 9, "axes.grid": True,
         "grid.alpha": 0.3}


def to_svg(fig) -> str:
    """The figure as an ``<svg>`` element (no XML prolog or doctype), then closed."""
    buf = io.StringIO()
    with matplotlib.rc_context(STYLE):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    text = buf.getvalue()
    text = re.sub(r"\s*<metadata>.*?</metadata>", "", text, flags=re.S)  # RDF about the file, not the figure
    return text[text.index("<svg"):]


def activation_figure(u: np.ndarray, mu: np.ndarray, names: Sequence[str], u_unit: str | None) -> str:
    """mu_i(nu) of eq. (3) over the decision variable's range."""
    with matplotlib.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.0, 2.4))
        for i, name in enumerate(names):
            ax.plot(u, mu[:, i], lw=1.4, label=name)
        ax.set_xlabel(label("decision variable nu = u(k-1)", u_unit))
        ax.set_ylabel("activation mu_i")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
    return to_svg(fig)


def scenario_figure(t: np.ndarray, run, off, units: dict[str, str | None], names: Sequence[str]) -> str:
    """Output and reference, input, fault and estimate, applied controller and detection."""
    with matplotlib.rc_context(STYLE):
        fig, ax = plt.subplots(4, 1, figsize=(7.0, 7.2), sharex=True)
        ax[0].plot(t, run.y_ref, "k--", lw=1, label="reference y_c")
        ax[0].plot(t, run.y_true, lw=1.3, label="true output")
        ax[0].plot(t, run.y_meas, lw=0.6, alpha=0.6, label="measured output")
        if off is not None:
            ax[0].plot(t, off.y_true, lw=0.9, label="true output, compensation off")
        ax[0].set_ylabel(label("output y", units["y"]))
        ax[0].legend(fontsize=7, loc="best")
        ax[1].step(t, run.u, where="post", lw=1, label="u")
        ax[1].set_ylabel(label("input u", units["u"]))
        ax[2].plot(t, run.f, "k", lw=1, label="fault f")
        ax[2].plot(t, run.f_hat, "--", lw=1, label="estimate f-hat")
        ax[2].set_ylabel(label("sensor fault", units["y"]))
        ax[2].legend(fontsize=7, loc="best")
        ax[3].step(t, run.active, where="post", lw=1, label="applied controller")
        if run.detected is not None:
            ax[3].step(t, run.detected * (len(names) - 1 or 1) * 0.5, where="post", lw=0.8,
                       label="fault detected")
        ax[3].set_yticks(range(len(names)), list(names))
        ax[3].set_ylabel("controller")
        ax[3].legend(fontsize=7, loc="best")
        ax[3].set_xlabel(label("time", units["time"]))
        fig.tight_layout()
    return to_svg(fig)
