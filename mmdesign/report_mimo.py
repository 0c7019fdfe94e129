"""The design report of a MIMO spec (issue 19): the values of ``templates/report.html.j2``.

The same page as the SISO report (:mod:`mmdesign.report`), its values computed on the MIMO design:
partial models with their DC gain matrices, the Gaussian activations in R^m drawn along the diagonal
of the input box, the LQ-integral gains and poles (the SISO loop margins need one input: n/a), the
observer's certificate, the detectors (one per fault, a value per fault), every scenario with one
panel per tracked output, the inputs, each fault and its estimate, the applied controller and the
detected bits, and the isolation summary (which bit each scenario's fault sets, and any other);
the generated MIMO C with its verification against the Python reference.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import run_metrics  # noqa: E402
from .model_mimo import activations_mimo  # noqa: E402
from .report_values import (c_files, fmt, fmt_complex, listing, misra_summary, model_names, observer,  # noqa: E402
                            partial_models, supervisor_settings, trace_rows, units, value_text, verify_rows,
                            warnings_of)
from .spec import unit_label as label  # noqa: E402

GRID = 401  # points of the activation figure


def controllers_mimo(d) -> list[dict]:
    na = "n/a"
    return [{"name": name, "K": value_text(b.K), "poles": ", ".join(fmt_complex(p) for p in b.poles),
             "rho": fmt(float(np.max(np.abs(b.poles)))), "gm": na, "gm_db": "-", "w_gm": na, "pm": na, "w_pm": na,
             "sm": na} for b, name in zip(d.bank, model_names(d))]


def activation_figure_mimo(d, u_unit: str | None) -> str:
    """mu_i of eq. (3) in R^m along the diagonal u = u_min + s (u_max - u_min) of the input box."""
    from .svgplot import STYLE, to_svg

    mm, ctrl = d.mm, d.spec.controller
    lo = np.broadcast_to(np.asarray(ctrl.u_min, dtype=float), (mm.m,))
    hi = np.broadcast_to(np.asarray(ctrl.u_max, dtype=float), (mm.m,))
    s = np.linspace(0.0, 1.0, GRID)
    mu = np.array([activations_mimo(lo + t * (hi - lo), mm.centers, mm.sigma) for t in s])
    with matplotlib.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.0, 2.4))
        for i, name in enumerate(model_names(d)):
            ax.plot(s, mu[:, i], lw=1.4, label=name)
        ax.set_xlabel(f"s: nu = u(k-1) = u_min + s (u_max - u_min), u from {value_text(lo, 3)} to {value_text(hi, 3)}"
                      + (f" {u_unit}" if u_unit else ""))
        ax.set_ylabel("activation mu_i")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
    return to_svg(fig)


def scenario_figure_mimo(d, t: np.ndarray, run, off, units: dict, names) -> str:
    """One panel per tracked output, the inputs, faults and estimates, applied controller and bits."""
    from .svgplot import STYLE, to_svg

    mm = d.mm
    tracked = list(mm.tracked)
    rows = len(tracked) + 3
    with matplotlib.rc_context(STYLE):
        fig, ax = plt.subplots(rows, 1, figsize=(7.0, 1.8 * rows), sharex=True)
        for i, j in enumerate(tracked):
            ax[i].plot(t, run.y_ref[:, i], "k--", lw=1, label="reference y_c")
            ax[i].plot(t, run.y_true[:, j], lw=1.3, label="true output")
            ax[i].plot(t, run.y_meas[:, j], lw=0.6, alpha=0.6, label="measured output")
            if off is not None:
                ax[i].plot(t, off.y_true[:, j], lw=0.9, label="true output, compensation off")
            ax[i].set_ylabel(label(f"output y_{j}", units["y"]))
            ax[i].legend(fontsize=6, loc="best")
        a = ax[len(tracked)]
        for j in range(mm.m):
            a.step(t, run.u[:, j], where="post", lw=1, label=f"u_{j}")
        a.set_ylabel(label("inputs u", units["u"]))
        a.legend(fontsize=6, loc="best")
        a = ax[len(tracked) + 1]
        for j in range(mm.q):
            line, = a.plot(t, run.f[:, j], lw=1, label=f"fault f_{j}")
            a.plot(t, run.f_hat[:, j], "--", lw=1, color=line.get_color(), label=f"estimate f-hat_{j}")
        a.set_ylabel(label("sensor faults", units["y"]))
        a.legend(fontsize=6, loc="best", ncol=2)
        a = ax[-1]
        a.step(t, run.active, where="post", lw=1, label="applied controller")
        if run.detected is not None:
            for j in range(mm.q):
                a.step(t, ((run.detected.astype(np.int64) >> j) & 1) * 0.4 + 0.05 * j, where="post", lw=0.8,
                       label=f"bit {j} detected")
        a.set_yticks(range(len(names)), list(names))
        a.set_ylabel("controller")
        a.legend(fontsize=6, loc="best")
        a.set_xlabel(label("time", units["time"]))
        fig.tight_layout()
    return to_svg(fig)


def _bits(detected: np.ndarray | None, q: int, k0: int) -> dict[int, int]:
    """bit j -> first sample at or after ``k0`` it is set (bits never set left out)."""
    if detected is None:
        return {}
    out = {}
    for j in range(q):
        on = np.flatnonzero(((detected[k0:].astype(np.int64) >> j) & 1) == 1)
        if len(on):
            out[j] = int(on[0]) + k0
    return out


def metrics_mimo(d, sc, run) -> dict:
    """The scenario table's cells: per tracked output (RMS, overshoot, settling), per fault (f-hat RMS,
    detection delay of its bit)."""
    mm = d.mm
    faulted = [j for j in range(mm.q) if np.any(run.f[:, j] != 0)]
    per = [run_metrics(run.y_ref[:, i], run.y_true[:, t], run.active, np.zeros(run.steps), np.zeros(run.steps), None)
           for i, t in enumerate(mm.tracked)]
    T = mm.T
    settle = ["not settled" if m.settling is None else f"{m.settling} ({fmt(m.settling * T, 4)})" for m in per]
    delays = []
    for j in faulted:
        k0 = int(np.flatnonzero(run.f[:, j])[0])
        first = _bits(run.detected, mm.q, k0).get(j)
        delays.append(f"bit {j}: " + ("n/a" if first is None else str(first - k0)))
    f_rms = [fmt(float(np.sqrt(np.mean((run.f[:, j] - run.f_hat[:, j]) ** 2))), 4) for j in range(mm.q)]
    return {"rms": ", ".join(f"y_{t} {fmt(m.rms, 4)}" for t, m in zip(mm.tracked, per)),
            "overshoot": ", ".join(f"{m.overshoot:.3g} %" for m in per), "settling": ", ".join(settle),
            "switches": int(np.count_nonzero(np.diff(run.active))),
            "delay": ", ".join(delays) if delays else "n/a", "f_hat_rms": ", ".join(f_rms)}


def isolation_rows(d, runs) -> list[dict]:
    """Per scenario: the faulted sensors, the bits set from the fault's (or disturbance's) start, and the
    wrong ones (bits of sensors without a fault)."""
    q = d.mm.q
    out = []
    for sc, run, _ in runs:
        if run.detected is None:
            continue
        faulted = [j for j in range(q) if np.any(run.f[:, j] != 0)]
        sig = sc.fault or sc.disturbance
        k0 = int(sig.start) if sig is not None else 0
        bits = _bits(run.detected, q, k0)
        kind = ("sensor " + ", ".join(str(j) for j in faulted)) if faulted else \
            ("process fault (input disturbance)" if sc.disturbance is not None else "none")
        out.append({"scenario": sc.name, "fault": kind, "start": k0,
                    "bits": ", ".join(f"{j} (k = {k}, delay {k - k0})" for j, k in bits.items()) or "none",
                    "wrong": ", ".join(str(j) for j in bits if j not in faulted) or "none",
                    "ok": all(j in bits for j in faulted) and all(j in faulted for j in bits)})
    return out


def detector_rows(d) -> list[tuple[str, str]] | None:
    """(key, 'value of fault 0 | value of fault 1 | ...') of the per-fault detectors."""
    if d.detector is None:
        return None
    dicts = [det.as_dict() for det in d.detector]
    return [(f"{k} (fault 0 | ... | {len(dicts) - 1})",
             " | ".join(fmt(x[k]) if isinstance(x[k], float) else str(x[k]) for x in dicts)) for k in dicts[0]]


def context_mimo(d, verified=None, firmware: Path | None = None) -> dict:
    """Every value ``templates/report.html.j2`` shows, for a MIMO design."""
    from . import misra
    from .build_mimo import build_mimo_library
    from .codegen_mimo import operation_count_mimo, render_mimo
    from .figures import firmware_figures
    from .reference_mimo import simulate_mimo
    from .spec import UNIT_FALLBACK
    from .verify_mimo import verify_mimo
    from .version import __version__

    u = units(d)
    files = {k: v for k, v in render_mimo(d, firmware=firmware).items() if k.endswith((".c", ".h"))}
    mode = d.spec.compensation if d.spec.compensation != "gated" or d.detector is not None else "always"
    runs = [(sc, simulate_mimo(d, sc, mode), simulate_mimo(d, sc, "off") if mode != "off" else None)
            for sc in d.spec.scenarios]
    names = model_names(d)
    T = d.mm.T
    scenarios = []
    for sc, run, off in runs:
        t = np.arange(run.steps) * T
        scenarios.append({"name": sc.name, "steps": sc.steps, "description": getattr(sc, "description", None),
                          "mode": run.meta["ftc"], "figure": scenario_figure_mimo(d, t, run, off, u, names),
                          "metrics": metrics_mimo(d, sc, run),
                          "off": None if off is None else metrics_mimo(d, sc, off)})
    if verified is None:
        with tempfile.TemporaryDirectory(prefix="mmdesign-report-") as tmp:
            verified = verify_mimo(d, build_mimo_library(files, d, folder=Path(tmp)))
    findings = misra.check_sources(files) if misra.available() else None
    mm = d.mm
    return {
        "name": d.spec.name, "source": Path(d.spec.source).name, "sha256": d.spec.sha256, "version": __version__,
        "T": fmt(T), "units": {k: v or UNIT_FALLBACK for k, v in u.items()}, "time_given": u["time"] is not None,
        "precision": d.spec.precision, "compensation": d.spec.compensation, "Nm": mm.Nm, "n": mm.n,
        "warnings": warnings_of(d, runs),
        "models": partial_models(d), "activation_figure": activation_figure_mimo(d, u["u"]),
        "sigma": value_text(mm.sigma), "controllers": controllers_mimo(d), "observer": observer(d),
        "supervisor": supervisor_settings(d.spec.supervisor), "detector": detector_rows(d),
        "scenarios": scenarios, "files": c_files(files), "ops": sorted(operation_count_mimo(d).items()),
        "firmware": firmware_figures(firmware, d),
        "verify": verify_rows(verified), "verified": verified.ok,
        "misra": None if findings is None else misra_summary(findings), "trace": trace_rows(files),
        "listing": listing(files),
        "mimo": {"m": mm.m, "p": mm.p, "q": mm.q, "tracked": ", ".join(str(j) for j in mm.tracked),
                 "isolation": isolation_rows(d, runs)},
    }
