"""Stage 5: certified design -> C sources, rendered from the Jinja2 templates in ``templates/``.

All C text lives in the templates; this module only prepares their values. The templates are
rendered by the one environment of :mod:`mmdesign.templating`, whose literals are the shortest
round-trip form (``f`` suffix in float); the mode and status codes come from :mod:`mmdesign.codes`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .codegen_mimo import render_mimo
from .codegen_values import EXP_BOUND, EXP_RANGE, exp_constants, firmware_rows, library_files, seconds_text, unit_texts
from .codes import COMPENSATION, STATUS
from .version import __version__
from .design import Design
from .design.lq import law_offset
from .detector import REFERENCE_RESOLUTION, disturbance_constants
from .figures import type_sizes
from .reference import equilibrium_gain, equilibrium_offset, recovery_samples
from .switching import uses_cost
from .templating import environment

__all__ = ["EXP_BOUND", "EXP_RANGE", "context", "environment", "exp_constants", "operation_count", "render"]


PER_MODEL_FIXED = 1 + 1 + 2 + 5  # e_i + delta_e, k_ei e_i, the two blends, one activation
PER_SAMPLE_FIXED = 10  # x-hat_f, y~, delta_e, y~ - y_c, blend starts, y - y-hat, E_f y_next, law, 1/sum
# per model, by criterion: 1 - mu_i; (50) of y~ - C_i x-hat_i; (50)-(51)
PER_MODEL_CRITERION = {"activation": 1, "blend": 1, "prediction": 6, "fictitious_reference": 6}
PER_MODEL_BLEND = 2  # mu_i u_i and mu_i k_ei
PER_MODEL_BUMPLESS = 3  # e_i + (u_i - u) / k_ei


def operation_count(d: Design) -> dict[str, int]:
    """Arithmetic of one sample on structural nonzeros, and its exponentials.

    One operation per multiply-add, lone add, subtract, multiply or division; comparisons are not
    counted. Per partial model m: A_m x-hat_m + B_m u (nnz A_m + nnz B_m), C_m x-hat_m and C_m w_m
    (2 nnz C_m), the law (nnz k_xm + 1), the two blends (2), the K-bar correction (nnz K-bar_m),
    the activation (5) and the criterion (6); once per sample, 12 scalar operations and the fault
    row of K-bar. mu(u(k-1)) is kept from the previous sample, so a sample evaluates Nm
    exponentials. This is the structural lower bound that docs/benchmarks.md compares the
    generated step against.
    """
    madd = 0
    sup = d.spec.supervisor
    Kbar = d.observer.Kbar
    for m, g, blk in zip(d.spec.partial_models, d.bank, d.mm.blocks):
        madd += int(np.count_nonzero(m.A)) + int(np.count_nonzero(m.B)) + 2 * int(np.count_nonzero(m.C))
        madd += int(np.count_nonzero(g.k_x)) + int(np.count_nonzero(Kbar[blk])) + PER_MODEL_FIXED
        madd += PER_MODEL_CRITERION[sup.criterion] + PER_MODEL_BLEND * (sup.criterion == "blend")
        madd += PER_MODEL_BUMPLESS * (sup.transfer == "bumpless")
    madd += PER_SAMPLE_FIXED + int(Kbar[d.mm.n] != 0.0)
    if d.mm.nh:  # observer.harmonics: the sum d-hat, B_h,i d-hat, the rotations R_h and their K-bar rows
        osc = slice(d.mm.n + 1, d.mm.N1)
        madd += len(d.mm.harmonic_blocks) - 1 + int(np.count_nonzero(d.mm.harmonic_input))
        madd += int(np.count_nonzero(d.mm.Abar[osc, osc])) + int(np.count_nonzero(Kbar[osc]))
    return {"madd": madd, "exp": d.mm.Nm}


def context(d: Design, precision: str | None = None, firmware: Path | None = None) -> dict:
    """Template values of a design; ``firmware``: the firmware.json whose Cortex-M4F figures the
    README and the header state (docs/firmware.json, when ``make firmware`` ran on this spec)."""
    spec, mm, g = d.spec, d.mm, d.observer
    precision = precision or spec.precision
    real = "float" if precision == "float" else "double"
    suffix = "f" if real == "float" else ""
    blocks = []
    for i, (m, blk, lq) in enumerate(zip(spec.partial_models, mm.blocks, d.bank)):
        blocks.append({"i": i, "n": m.n, "off": blk.start, "A": m.A.tolist(), "B": m.B.tolist(),
                       "C": m.C.tolist(), "kx": lq.k_x.tolist(),
                       # a model at an operating point: its affine terms (docs/method.md, "Operating points")
                       "a": m.a.tolist() if m.affine else None, "c0": m.c0,
                       "u_off": law_offset(lq, m) if m.affine else 0.0,
                       "xeq": equilibrium_gain(m).tolist(),
                       "xoff": equilibrium_offset(m).tolist() if m.affine else None,
                       "bh": mm.harmonic_input[blk].tolist() if mm.nh else None})
    assert np.count_nonzero(np.delete(g.Ebar, mm.n)) == 0, "E-bar is -e_(n+1)/F by eq. (32)"
    ctrl, sup = spec.controller, spec.supervisor
    return {
        "name": spec.name, "NAME": spec.name.upper(), "version": __version__, "sha256": spec.sha256,
        "real": real, "exp": spec.name + "_exp", "exp_c": exp_constants(real), "fmin": "fmin" + suffix, "fmax": "fmax" + suffix,
        "fabs": "fabs" + suffix, "input_limit": ctrl.input_limit, "input_limit_text": f"{ctrl.input_limit:g}",
        "Nm": mm.Nm, "n": mm.n, "nx": mm.N1, "orders": list(spec.orders), "blocks": blocks,
        "harmonics": [{"i": h, "off": b.start, "size": b.stop - b.start, "R": mm.Abar[b, b].tolist(),
                       "period_text": f"{p:g}"} for h, (p, b) in enumerate(zip(spec.observer.harmonics,
                                                                                mm.harmonic_blocks))],
        "affine": any(m.affine for m in spec.partial_models),
        "ke": [b.k_e for b in d.bank], "keT": [b.k_e * mm.T for b in d.bank],
        "centers": mm.centers.tolist(), "Kbar": g.Kbar.tolist(), "E_f": float(g.Ebar[mm.n]),
        "F": mm.F, "T": mm.T, "sigma2": mm.sigma * mm.sigma,
        "u_min": ctrl.u_min, "u_max": ctrl.u_max, "u_initial": ctrl.u_initial,
        "decay": float(np.exp(-sup.delta)), "zeta": sup.zeta, "beta": sup.beta,
        "keep": 1.0 - sup.hysteresis, "dwell": int(sup.dwell),
        "compensation": next(c.macro for c in COMPENSATION if c.name == spec.compensation),
        "modes": [{"macro": c.macro, "value": c.value, "meaning": c.meaning} for c in COMPENSATION],
        "status_bits": [{"macro": c.macro, "value": c.value,
                         "meaning": c.meaning.format(input_limit=f"{ctrl.input_limit:g}")} for c in STATUS],
        "criterion": sup.criterion, "transfer": sup.transfer, "criterion_uses_mu": not uses_cost(sup.criterion),
        "compensation_mode": spec.compensation,
        "detector": None if d.detector is None else {
            "lam": d.detector.forgetting, "nu": d.detector.nu, "h": d.detector.h,
            "settle": int(d.detector.settle), "rearm": int(d.detector.rearm),
            "ref_tol": d.detector.reference_tolerance, "ref_res": REFERENCE_RESOLUTION,
            "evidence": d.detector.arming == "evidence", "arm_bound": d.detector.arm_bound,
            "arm_lam": d.detector.arm_forgetting, "adaptive": d.detector.threshold == "adaptive",
            "creep_gain": d.detector.creep_gain, **disturbance_constants(d.detector)},
        "T_text": f"{mm.T:g}", "alpha_text": f"{g.alpha:.6g}", "u_initial_text": f"{ctrl.u_initial:g}",
        "ops": operation_count(d), "certificate": d.certificate.as_dict(),
        "bank": [{"K": b.K.tolist(), "rho": b.spectral_radius} for b in d.bank],
        "u_min_text": f"{ctrl.u_min:g}", "u_max_text": f"{ctrl.u_max:g}",
        "unit": unit_texts(spec.units),
        "u_safe": ctrl.safe_input, "u_safe_text": f"{ctrl.safe_input:g}", "max_hold": int(ctrl.max_hold), "recover": recovery_samples(d),
        "sizes": type_sizes(d, real), "sizes_all": {p: type_sizes(d, p) for p in ("double", "float")},
        "T_seconds": seconds_text(d), "firmware": firmware_rows(firmware, d),
    }


def render(d: Design, precision: str | None = None, firmware: Path | None = None) -> dict[str, str]:
    """File name -> text of the generated library: ``<name>.h``, ``<name>.c`` and ``README.md``;
    ``firmware``: docs/firmware.json, whose figures the README and the header quote (the C does not
    depend on it). A MIMO design gets the MIMO library (:func:`mmdesign.codegen_mimo.render_mimo`), or is
    refused (exit 3) where it uses what that library does not cover yet (issue 19)."""
    if not d.spec.is_siso:
        return render_mimo(d, precision, firmware)  # type: ignore[arg-type]
    return library_files(d.spec.name, context(d, precision, firmware), "controller.h.j2", "controller.c.j2",
                         "README.md.j2")
