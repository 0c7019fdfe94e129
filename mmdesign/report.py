"""``mmdesign report``: one self-contained HTML page per spec, for the reviewer of a design.

The page is rendered from ``templates/report.html.j2`` (inline CSS, inline SVG figures, no
script and no network): the spec and its partial models, the design (gains, poles, margins,
observer certificate, supervisor, detector), every scenario with its figures and metrics, the
generated C (files, SHA-256, op counts, firmware figures where the build ran, the verify result),
the MISRA C:2012 findings with the deviation record, and the traceability of each equation of
docs/method.md to the C lines that implement it. The same design gives the same bytes.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from . import misra
from .version import __version__
from .analysis import RunMetrics, loop_margins, run_metrics
from .build import build_library
from .codegen import operation_count, render
from .templating import environment
from .design import Design
from .figures import firmware_figures
from .model import activation_function
from .reference import Trajectory, simulate
from .report_values import (c_files, fmt, fmt_complex, listing, misra_summary, model_names, observer,  # noqa: F401
                            partial_models, supervisor_settings, trace_rows, units, verify_rows, warnings_of)
from .spec import UNIT_FALLBACK
from .verify import VerifyReport, verify_design


def controllers(d: Design) -> list[dict]:
    out = []
    for i, (b, name) in enumerate(zip(d.bank, model_names(d))):
        m = loop_margins(d.mm.Aa[i], d.mm.Ba[i], b.K, d.mm.T)
        out.append({"name": name, "K": ", ".join(fmt(k) for k in b.K),
                    "poles": ", ".join(fmt_complex(p) for p in b.poles), "rho": fmt(b.spectral_radius),
                    "gm": fmt(m.gain_margin, 4), "gm_db": fmt(m.gain_margin_db, 4),
                    "w_gm": fmt(m.phase_crossover, 4), "pm": fmt(m.phase_margin, 4),
                    "w_pm": fmt(m.gain_crossover, 4), "sm": fmt(m.stability_margin, 4)})
    return out


def scenario_runs(d: Design) -> list[tuple[object, Trajectory, Trajectory | None]]:
    """Each scenario in the spec's compensation mode, and with compensation off beside it."""
    mode = d.spec.compensation if d.spec.compensation != "gated" or d.detector is not None else "always"
    return [(sc, simulate(d, sc, ftc=mode), simulate(d, sc, ftc="off") if mode != "off" else None)
            for sc in d.spec.scenarios]


def metrics_row(m: RunMetrics, T: float) -> dict:
    return {"rms": fmt(m.rms, 4), "overshoot": f"{m.overshoot:.3g} %",
            "settling": "not settled" if m.settling is None else f"{m.settling} ({fmt(m.settling * T, 4)})",
            "switches": m.switches, "delay": "n/a" if m.detection_delay is None else str(m.detection_delay),
            "f_hat_rms": fmt(m.f_hat_rms, 4)}


def context(d: Design, verified: VerifyReport | None = None, firmware: Path | None = None) -> dict:
    """Every value the template shows."""
    from .svgplot import activation_figure, scenario_figure  # matplotlib: 0.3 s that no other verb needs

    u = units(d)
    files = {k: v for k, v in render(d, firmware=firmware).items() if k.endswith((".c", ".h"))}
    runs = scenario_runs(d)
    lo, hi = d.spec.controller.u_min, d.spec.controller.u_max
    grid = np.linspace(lo, hi, 401)
    mu = np.asarray(activation_function(d.mm).map(len(grid))(grid[None, :])).T
    names = model_names(d)
    T = d.mm.T
    scenarios = []
    for sc, run, off in runs:
        t = np.arange(run.steps) * T
        m = run_metrics(run.y_ref, run.y_true, run.active, run.f, run.f_hat, run.detected)
        scenarios.append({"name": sc.name, "steps": sc.steps, "description": getattr(sc, "description", None),
                          "mode": run.meta["ftc"], "figure": scenario_figure(t, run, off, u, names),
                          "metrics": metrics_row(m, T),
                          "off": None if off is None else metrics_row(
                              run_metrics(off.y_ref, off.y_true, off.active, off.f, off.f_hat, off.detected), T)})
    if verified is None:
        with tempfile.TemporaryDirectory(prefix="mmdesign-report-") as tmp:
            verified = verify_design(d, build_library(files, d, folder=Path(tmp)))
    findings = misra.check_sources(files) if misra.available() else None
    return {
        "name": d.spec.name, "source": Path(d.spec.source).name, "sha256": d.spec.sha256, "version": __version__,
        "T": fmt(T), "units": {k: v or UNIT_FALLBACK for k, v in u.items()}, "time_given": u["time"] is not None, "precision": d.spec.precision,
        "compensation": d.spec.compensation, "Nm": d.mm.Nm, "n": d.mm.n,
        "warnings": warnings_of(d, runs),
        "models": partial_models(d), "activation_figure": activation_figure(grid, mu, names, u["u"]),
        "sigma": fmt(d.mm.sigma), "controllers": controllers(d), "observer": observer(d),
        "supervisor": supervisor_settings(d.spec.supervisor),
        "detector": None if d.detector is None else [(k, fmt(v) if isinstance(v, float) else str(v))
                                                     for k, v in d.detector.as_dict().items()],
        "scenarios": scenarios,
        "files": c_files(files), "ops": sorted(operation_count(d).items()),
        "firmware": firmware_figures(firmware, d),
        "verify": verify_rows(verified),
        "verified": verified.ok,
        "misra": None if findings is None else misra_summary(findings),
        "trace": trace_rows(files),
        "listing": listing(files),
        "mimo": None,  # a MIMO spec's extra rows (mmdesign.report_mimo)
    }


def render_report(d: Design, verified: VerifyReport | None = None, firmware: Path | None = None) -> str:
    """The report's HTML text. ``verified``: the verification already run on this design's C (else it
    is built and verified here); ``firmware``: a firmware.json to take flash, RAM and stack from. A MIMO
    design's values come from :func:`mmdesign.report_mimo.context_mimo`."""
    if not d.spec.is_siso:
        from .report_mimo import context_mimo

        return environment().get_template("report.html.j2").render(**context_mimo(d, verified, firmware))
    return environment().get_template("report.html.j2").render(**context(d, verified, firmware))
