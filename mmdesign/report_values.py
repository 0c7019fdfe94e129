"""The values the design report shows that do not depend on the plant's sizes: number formats, units,
the observer and supervisor tables, warnings, the C files and their listing, MISRA, traceability and
the verification rows (:mod:`mmdesign.report` for a SISO design, :mod:`mmdesign.report_mimo` for a MIMO one).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import asdict
from typing import TYPE_CHECKING

import numpy as np

from . import misra
from .keys import CRITERION_KEYS
from .spec import UNIT_KEYS
from .trace import trace
from .verify import VerifyReport

if TYPE_CHECKING:
    from .design import Design


def units(d: Design) -> dict[str, str | None]:
    """The spec's ``units:`` (u, y, time); None where it gives none."""
    return {k: d.spec.units.given_unit(k) for k in UNIT_KEYS}


def model_names(d: Design) -> list[str]:
    return [getattr(pm, "name", None) or f"model {i}" for i, pm in enumerate(d.spec.partial_models)]


def fmt(x: float, digits: int = 6) -> str:
    """A number for a table: ``digits`` significant digits, 'inf' and 'n/a' spelled out."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}"


def fmt_complex(p: complex) -> str:
    p = complex(p)
    return f"{p.real:.6g}" if abs(p.imag) < 1e-12 else f"{p.real:.6g} {'+' if p.imag >= 0 else '-'} {abs(p.imag):.6g}j"


def value_text(v, digits: int = 6) -> str:
    """A number, vector ``[a, b]`` or matrix ``[a, b; c, d]`` (rows separated by ';') for a table."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return fmt(float(a), digits)
    if a.ndim == 1:
        return "[" + ", ".join(fmt(float(x), digits) for x in a) + "]"
    return "[" + "; ".join(", ".join(fmt(float(x), digits) for x in row) for row in a) + "]"


def partial_models(d: Design) -> list[dict]:
    """Each partial model: order, poles, spectral radius, DC gain C_i (I - A_i)^-1 B_i (a matrix, rows
    outputs and columns inputs, for a MIMO spec) and its center (a vector in R^m)."""
    out = []
    for i, (pm, name) in enumerate(zip(d.spec.partial_models, model_names(d))):
        poles = np.linalg.eigvals(pm.A)
        try:
            g = pm.C @ np.linalg.solve(np.eye(pm.n) - pm.A, pm.B if d.spec.is_siso else pm.Bm)
            dc = fmt(float(g)) if d.spec.is_siso else value_text(g)
        except np.linalg.LinAlgError:
            dc = fmt(math.inf)
        center = d.mm.centers[i]
        out.append({"name": name, "order": pm.n, "center": fmt(center) if d.spec.is_siso else value_text(center),
                    "poles": ", ".join(fmt_complex(p) for p in poles),
                    "rho": fmt(float(np.max(np.abs(poles)))), "dc_gain": dc})
    return out


def observer(d: Design) -> dict:
    g, c = d.observer, d.certificate
    rho = max(float(np.max(np.abs(np.linalg.eigvals(pm.A)))) for pm in d.spec.partial_models)
    return {"kind": getattr(d.spec.observer, "kind", "uimo"), "synthesis": g.synthesis, "solver": g.solver,
            "alpha": fmt(g.alpha), "requested": "max" if d.alpha_requested is None else fmt(d.alpha_requested),
            "bound": fmt((1.0 - rho ** 2) / 2.0), "rho": fmt(rho),
            "kbar_max": fmt(float(np.abs(g.Kbar).max()), 3), "gamma": getattr(g, "gamma", None),
            "certificate": [(k, fmt(v) if isinstance(v, float) else str(v)) for k, v in c.as_dict().items()]}


def settings(obj, keys: set[str] | None = None) -> list[tuple[str, str]]:
    """(key, value) of a spec section's fields, only ``keys`` when given."""
    return [(k, fmt(v) if isinstance(v, float) else str(v)) for k, v in asdict(obj).items()
            if keys is None or k in keys]


def supervisor_settings(sup) -> list[tuple[str, str]]:
    """The supervisor keys the criterion in use reads (a spec may not set the others: mmdesign.spec)."""
    required, optional = CRITERION_KEYS[sup.criterion]
    return settings(sup, {"criterion", "transfer"} | set(required) | set(optional))


def warnings_of(d: Design, runs) -> list[str]:
    """What a reviewer must see first: controllers never applied, faults never detected."""
    out = []
    names = model_names(d)
    applied = set()
    for _, run, _ in runs:
        applied |= set(int(a) for a in np.unique(run.active))
    for i, name in enumerate(names):
        if i not in applied:
            out.append(f"controller {i} ({name}) is never applied in any scenario")
    if d.detector is not None:
        for sc, run, _ in runs:
            if sc.fault is not None and run.detected is not None and not run.detected[sc.fault.start:].any():
                out.append(f"scenario '{sc.name}': the detector never detects the scenario's fault "
                           f"(magnitude {magnitude_text(sc.fault.magnitude)})")
    return out


def magnitude_text(m) -> str:
    """A fault's magnitude: a number, or the list of one per fault (MIMO)."""
    return fmt(m, 4) if isinstance(m, (int, float)) else "[" + ", ".join(fmt(float(x), 4) for x in m) + "]"


def c_files(files: dict[str, str]) -> list[dict]:
    return [{"name": n, "sha256": hashlib.sha256(t.encode()).hexdigest(), "lines": t.count("\n"),
             "anchor": anchor(n)} for n, t in sorted(files.items())]


def anchor(fname: str, line: int | None = None) -> str:
    base = "src-" + fname.replace(".", "-")
    return base if line is None else f"{base}-L{line}"


def listing(files: dict[str, str]) -> list[dict]:
    return [{"name": n, "anchor": anchor(n),
             "lines": [(i, anchor(n, i), text) for i, text in enumerate(t.splitlines(), start=1)]}
            for n, t in sorted(files.items())]


def misra_summary(findings: list) -> dict:
    """The MISRA section's values: findings by rule, those no deviation covers, the deviations used."""
    return {"rules": misra.by_rule(findings), "total": len(findings),
            "undeviated": [(f.file, f.line, anchor(f.file, f.line), f.rule, f.category, f.text.strip())
                           for f in misra.undeviated(findings)],
            "deviations": [(dev.rule, dev.construct, dev.reason) for dev in misra.DEVIATIONS
                           if any(f.deviation is dev for f in findings)]}


def trace_rows(files: dict[str, str]) -> list[dict]:
    """Each equation of docs/method.md with the C lines that cite it."""
    return [{"label": row.label, "what": row.what, "in_c": row.in_c,
             "sites": [(s.file, s.line, s.function or "file scope", anchor(s.file, s.line)) for s in sites]}
            for row, sites in trace(files)]


def verify_rows(verified: VerifyReport) -> list[dict]:
    return [{"scenario": r.scenario, "mode": r.ftc if isinstance(r.ftc, str) else ("always" if r.ftc else "off"),
             "ok": r.ok, "worst": fmt(r.worst().relative, 3), "signal": r.worst().signal,
             "tolerance": fmt(r.tolerance, 3), "mismatches": r.active_mismatches} for r in verified.runs]
