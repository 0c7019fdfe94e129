"""``design.json``: the certified design as plain JSON (matrices as nested lists)."""
from __future__ import annotations

import json
from typing import Any

import numpy as np

from .. import __version__
from . import Design


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, complex):
        return [x.real, x.imag]
    return x


def design_record(d: Design) -> dict[str, Any]:
    """The fields of design.json; matrices are nested lists, numbers round-trip (repr)."""
    mm, g = d.mm, d.observer
    return {
        "name": d.spec.name,
        "tool_version": __version__,
        "spec_sha256": d.spec.sha256,
        "sampling_time": mm.T,
        "orders": list(d.spec.orders),
        "F": mm.F,
        "centers": mm.centers.tolist(),
        "sigma": mm.sigma,
        "alpha": g.alpha,
        "alpha_requested": "max" if d.alpha_requested is None else d.alpha_requested,
        "synthesis": g.synthesis,
        "X": _plain(g.X),
        "S": _plain(g.S.reshape(-1, 1)),
        "W": _plain(g.W.reshape(-1, 1)),
        "Kbar": _plain(g.Kbar.reshape(-1, 1)),
        "Ebar": _plain(g.Ebar.reshape(-1, 1)),
        "Abar": _plain(mm.Abar),
        "Bbar": _plain(mm.Bbar.reshape(-1, 1)),
        "Tbar": _plain(mm.Tbar.reshape(-1, 1)),
        "Cbar": [_plain(c) for c in mm.Cbar],
        "K": [_plain(b.K) for b in d.bank],
        "k_x": [_plain(b.k_x) for b in d.bank],
        "k_e": [b.k_e for b in d.bank],
        "controller_poles": [[_plain(complex(p)) for p in b.poles] for b in d.bank],
        "controller_spectral_radius": [b.spectral_radius for b in d.bank],
        "certificate": {k: _plain(v) for k, v in d.certificate.as_dict().items()},
        "compensation": d.spec.compensation,
        "detector": None if d.detector is None else {k: _plain(v) for k, v in d.detector.as_dict().items()},
    }


def design_json(d: Design) -> str:
    """design.json text: sorted keys, 2-space indent, a final newline (byte-reproducible)."""
    return json.dumps(design_record(d), indent=2, sort_keys=True, allow_nan=False) + "\n"


def summary(d: Design) -> str:
    """Human-readable summary printed by ``mmdesign design``."""
    c, g = d.certificate, d.observer
    lines = [f"design '{d.spec.name}': Nm = {d.mm.Nm}, orders {list(d.spec.orders)}, n = {d.mm.n}, "
             f"T = {d.mm.T:g}",
             f"observer: alpha = {g.alpha:.6g}"
             + (" (largest certified, by bisection)" if d.alpha_requested is None else "")
             + f", synthesis {g.synthesis} ({g.solver}), |Kbar|_max = {np.abs(g.Kbar).max():.3g}",
             f"certificate: {c.pairs} LMI blocks, min eig {c.lmi_min_eig:.3g} (relative {c.lmi_min_eig_relative:.3g}); "
             f"max rho(N_ij) = {c.max_spectral_radius:.6g} < sqrt(1-2 alpha) = {c.rate_bound:.6g}; "
             f"cond(X) = {c.X_cond:.3g}; (24) residual {c.equality_residual:.2g}"]
    if d.detector is not None:
        det = d.detector
        lines.append(f"detector: CUSUM drift nu = {det.nu:.4g}, threshold h = {det.h:.4g} (noise-driven sigma_d "
                     f"= {det.sigma_d:.3g}, model error {det.nu_model:.3g}), baseline lambda {det.forgetting:g}, "
                     f"settle {det.settle}, re-arm {det.rearm}; {det.calibration_runs} fault-free calibration "
                     f"runs, {det.calibration_alarms} alarms")
    for i, b in enumerate(d.bank):
        poles = ", ".join(f"{p.real:.4g}{p.imag:+.3g}j" if abs(p.imag) > 1e-12 else f"{p.real:.4g}" for p in b.poles)
        lines.append(f"controller {i}: K = [{', '.join(f'{k:.6g}' for k in b.K)}], "
                     f"rho = {b.spectral_radius:.4g}, poles {poles}")
    return "\n".join(lines)
