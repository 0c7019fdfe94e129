"""Stage 5 for a MIMO spec (issue 19): certified MIMO design -> C sources, from
``templates/controller_mimo.{h,c}.j2``.

The library is the C twin of :mod:`mmdesign.reference_mimo`, block for block. What it covers is a
*positive* list (:func:`refuse_uncovered`): every field of the spec and of the design must be one
the templates are known to implement, or at its default; anything else (a feature added to the MIMO
design later, say) is refused with exit 3, one line naming it, until the C covers it.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .codegen_values import exp_constants, firmware_rows, library_files, seconds_text, unit_texts
from .codes import COMPENSATION, STATUS
from .design.mimo import MimoDesign
from .detector import REFERENCE_RESOLUTION
from .detector_mimo import CHANGE_TOLERANCE
from .errors import DesignError
from .model_mimo import MimoMultimodel
from .reference import recovery_samples
from .reference_mimo import equilibrium_offsets, initial_state_mimo
from .spec import ControllerSpec, DetectorSpec, ObserverSpec, Spec, SupervisorSpec
from .switching import uses_cost
from .version import __version__

ISSUE = "issue 19"

# ------------------------------------------------------------------ what the MIMO C covers (positive)

COVERED_VALUES: dict[str, tuple] = {
    "observer.kind": ("uimo",),
    "observer.synthesis": ("auto", "lmi"),
    "observer.harmonics": ((),),
    "supervisor.criterion": ("activation", "prediction", "fictitious_reference", "blend"),
    "supervisor.transfer": ("bumpless", "none"),
    "compensation": ("off", "always", "gated"),
    "detector.arming": ("fixed",),
}
"""Spec values the MIMO C implements; any other value of these keys is refused."""

WHY = {
    "detector.arming": "evidence arming of the detectors",
    "observer.harmonics": "internal-model oscillators",
}

COVERED_FIELDS: dict[type, frozenset[str]] = {
    Spec: frozenset({"name", "sampling_time", "partial_models", "activation", "F", "observer", "controller",
                     "supervisor", "scenarios", "precision", "compensation", "source", "sha256", "plant",
                     "identification", "detector", "units", "campaign",
                     "text"}),  # text: the YAML of mmdesign.api.Spec, not read by the C
    ObserverSpec: frozenset({"decay_rate", "synthesis", "kind", "fault_variation", "disturbance_input", "harmonics"}),
    ControllerSpec: frozenset({"Q", "R", "u_min", "u_max", "u_initial", "input_limit", "max_hold", "u_safe",
                               "tracked"}),
    SupervisorSpec: frozenset({"zeta", "beta", "delta", "hysteresis", "dwell", "criterion", "transfer"}),
    DetectorSpec: frozenset({"false_alarm_rate", "forgetting", "settle", "rearm", "noise_std", "seeds",
                             "reference_tolerance", "arming", "plants", "confirm", "confirm_drift", "confirm_spread"}),
    MimoDesign: frozenset({"spec", "mm", "bank", "observer", "certificate", "alpha_requested", "synthesis_reason",
                           "detector"}),
    MimoMultimodel: frozenset({"spec", "T", "F", "centers", "sigma", "tracked", "blocks", "Aa", "Ba", "Acf", "Bcf",
                               "Ccf", "Abar", "Bbar", "Tbar", "Cbar"}),
}
"""The fields of the spec and design classes whose meaning the MIMO C implements. A field not listed
(added since) must be at its default, or the spec is refused: the C would ignore it."""

MODEL_FIELDS = frozenset({"A", "B", "C", "name", "operating_point", "initial_state"})


def _refuse(what: str) -> DesignError:
    return DesignError(f"MIMO C generation: {what} is not implemented in the MIMO C yet ({ISSUE})")


def _uncovered_fields(obj, label: str, cls: type | None = None) -> None:
    """Refuse a field of ``obj`` outside the :data:`COVERED_FIELDS` of ``cls`` (default: the first class of
    its MRO listed there) that is not at its default."""
    cls = cls or next((c for c in type(obj).__mro__ if c in COVERED_FIELDS), None)
    if cls is None:
        raise _refuse(f"{label} of type {type(obj).__name__}")
    known = COVERED_FIELDS[cls]
    for f in dataclasses.fields(obj):
        if f.name in known:
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else dataclasses.MISSING)
        value = getattr(obj, f.name)
        if default is dataclasses.MISSING or not _same(value, default):
            raise _refuse(f"{label}.{f.name}")


def _same(a, b) -> bool:
    try:
        return bool(np.all(np.asarray(a == b)))
    except (TypeError, ValueError):
        return False


def refuse_uncovered(d: MimoDesign) -> None:
    """Exit 3 (DesignError), one line naming it, for anything of ``d`` the MIMO C does not implement."""
    refuse_uncovered_spec(d.spec)
    _uncovered_fields(d, "the design", MimoDesign)  # mmdesign.api wraps it in its Design, the same fields
    _uncovered_fields(d.mm, "the multimodel", MimoMultimodel)
    if d.detector is not None and any(det.arming != "fixed" for det in d.detector):
        raise _refuse("detector.arming: evidence (evidence arming of the detectors)")
    if d.spec.compensation == "gated" and d.detector is None:
        raise _refuse("compensation: gated without a calibrated detector")


def refuse_uncovered_spec(spec: Spec) -> None:
    """The spec's part of :func:`refuse_uncovered`, before any design work."""
    _uncovered_fields(spec, "spec")
    for label, obj in (("observer", spec.observer), ("controller", spec.controller),
                       ("supervisor", spec.supervisor), ("detector", spec.detector)):
        _uncovered_fields(obj, label)
    for i, m in enumerate(spec.partial_models):
        extra = {f.name for f in dataclasses.fields(m)} - MODEL_FIELDS
        if extra:
            raise _refuse(f"partial_models[{i}].{sorted(extra)[0]}")
    values = {"observer.kind": spec.observer.kind, "observer.synthesis": spec.observer.synthesis,
              "observer.harmonics": tuple(spec.observer.harmonics), "supervisor.criterion": spec.supervisor.criterion,
              "supervisor.transfer": spec.supervisor.transfer, "compensation": spec.compensation,
              "detector.arming": spec.detector.arming}
    for key, allowed in COVERED_VALUES.items():
        value = values[key]
        if not any(_same(value, a) and (a is None) == (value is None) for a in allowed):
            shown = "given" if key.startswith("controller.") else f"{value!r}"
            raise _refuse(f"{key}: {shown} ({WHY[key]})" if key in WHY else f"{key}: {shown}")


# ------------------------------------------------------------------ template values


def operation_count_mimo(d: MimoDesign) -> dict[str, int]:
    """Arithmetic of one sample on structural nonzeros (one per multiply-add, add, subtract, multiply or
    division; comparisons not counted), and its exponentials (Nm: mu(u(k)); mu(u(k-1)) is kept).

    Per model: A_i x + B_i u (nnz), C_i x and C_i w (2 nnz C_i), the law (nnz K_xi + nnz K_ei), the
    activation (3 m + 3), the blends of y-hat and C-bar w (2 p), the integrators (p_t); per sample:
    E-bar twice and K-bar (their nnz), F three times (3 nnz F), y~ and the increments (p + 2 p_t)."""
    mm, g, sup = d.mm, d.observer, d.spec.supervisor
    p, pt, m = mm.p, len(mm.tracked), mm.m
    madd = 0
    for model, lq in zip(d.spec.partial_models, d.bank):
        madd += int(np.count_nonzero(model.A)) + int(np.count_nonzero(model.B)) + 2 * int(np.count_nonzero(model.C))
        madd += int(np.count_nonzero(lq.k_x)) + int(np.count_nonzero(lq.k_e)) + 3 * m + 3 + 2 * p + pt
        if sup.transfer == "bumpless":
            madd += 2 * int(np.count_nonzero(np.linalg.pinv(lq.k_e)))
        if uses_cost(sup.criterion):
            madd += 3 * (p if sup.criterion == "prediction" else pt) + 4
    madd += 2 * int(np.count_nonzero(g.Ebar)) + int(np.count_nonzero(g.Kbar)) + 3 * int(np.count_nonzero(mm.F))
    madd += p + 2 * pt + m * pt
    return {"madd": madd, "exp": mm.Nm}


REAL_BYTES = {"double": 8, "float": 4}


def type_sizes_mimo(d: MimoDesign, precision: str) -> dict[str, int]:
    """``sizeof(<name>_state_t)`` and ``sizeof(<name>_out_t)`` in bytes (no padding: the template
    adds ``reserved`` where the 32-bit integers are odd in number in double)."""
    mm, r = d.mm, REAL_BYTES[precision]
    nx, nm, m, q, pt = mm.n + mm.q, mm.Nm, mm.m, mm.q, len(mm.tracked)
    det = d.detector is not None
    gate = det and d.spec.detector.confirm > 0  # the isolation gate's state
    guard = q + pt  # f-hat(k-1) and the last valid references (the sensor-loss guard)
    reals = nx + nm * pt + m + 3 * nm + guard + det * (pt + 1 + 8 * q) + gate * q
    ints = 3 + 4 + det * (2 + 3 * q) + gate * 2 * q
    state_reserved = precision == "double" and ints % 2 == 1
    out = r * (m + q + nx + nm * m + nm) + 4 * (3 + (precision == "double"))
    return {"state": r * reals + 4 * (ints + state_reserved), "out": out, "state_reserved": state_reserved}


def _lists(M) -> list:
    return np.asarray(M, dtype=float).tolist()


def context_mimo(d: MimoDesign, precision: str | None = None, firmware: Path | None = None) -> dict:
    """Template values of a MIMO design (``templates/controller_mimo.*.j2``)."""
    spec, mm, g = d.spec, d.mm, d.observer
    precision = precision or spec.precision
    real = "float" if precision == "float" else "double"
    suffix = "f" if real == "float" else ""
    ctrl, sup = spec.controller, spec.supervisor
    blocks = []
    xeq, xoff = equilibrium_offsets(d)
    for i, (model, blk, lq) in enumerate(zip(spec.partial_models, mm.blocks, d.bank)):
        affine = model.affine
        u_off = (np.asarray(model.operating_point.u, dtype=float) + lq.k_x @ model.operating_point.x) if affine else None
        blocks.append({"i": i, "n": model.n, "off": blk.start, "A": _lists(model.A), "B": _lists(model.Bm),
                       "C": _lists(model.Cm), "kx": _lists(lq.k_x), "ke": _lists(lq.k_e),
                       "kep": _lists(np.linalg.pinv(lq.k_e)),  # the back-calculations of _track and _reset too
                       "xeq": _lists(xeq[i]), "xoff": _lists(xoff[i]) if affine else None,
                       "a": _lists(model.a) if affine else None,
                       "c0": _lists(np.atleast_1d(model.c0) * np.ones(mm.p)) if affine else None,
                       "u_off": _lists(u_off) if affine else None})
    vec = lambda v: _lists(np.broadcast_to(np.asarray(v, dtype=float), (mm.m,)))  # noqa: E731
    sizes = type_sizes_mimo(d, real)
    tracked = list(mm.tracked)
    return {
        "name": spec.name, "NAME": spec.name.upper(), "version": __version__, "sha256": spec.sha256,
        "real": real, "exp": spec.name + "_exp", "exp_c": exp_constants(real), "fmin": "fmin" + suffix,
        "fmax": "fmax" + suffix, "fabs": "fabs" + suffix,
        "Nm": mm.Nm, "n": mm.n, "nx": mm.n + mm.q, "m": mm.m, "p": mm.p, "q": mm.q, "pt": len(tracked),
        "tracked": tracked, "tracked_text": "[" + ", ".join(str(j) for j in tracked) + "]",
        "orders": list(spec.orders), "blocks": blocks, "kep": True,
        "law_kept": sup.transfer == "bumpless" or sup.criterion == "fictitious_reference",  # u_law is read
        "centers": _lists(mm.centers), "sigma": _lists(mm.sigma), "Ebar": _lists(g.Ebar), "Kbar": _lists(g.Kbar),
        "F": _lists(mm.F), "z0": _lists(initial_state_mimo(d).z),
        "u_min": vec(ctrl.u_min), "u_max": vec(ctrl.u_max), "u_initial": vec(ctrl.u_initial),
        "u_safe": vec(ctrl.safe_input), "input_limit": ctrl.input_limit, "input_limit_text": f"{ctrl.input_limit:g}",
        "max_hold": int(ctrl.max_hold), "recover": recovery_samples(d),  # type: ignore[arg-type]
        "Fpinv": _lists(np.linalg.pinv(mm.F)),
        "T": mm.T, "T_text": f"{mm.T:g}", "alpha_text": f"{g.alpha:.6g}",
        "decay": float(np.exp(-sup.delta)), "zeta": sup.zeta, "beta": sup.beta, "keep": 1.0 - sup.hysteresis,
        "dwell": int(sup.dwell), "criterion": sup.criterion, "transfer": sup.transfer,
        "criterion_uses_mu": not uses_cost(sup.criterion),
        "ep_size": mm.p if sup.criterion == "prediction" else len(tracked),
        "compensation": next(c.macro for c in COMPENSATION if c.name == spec.compensation),
        "compensation_mode": spec.compensation,
        "modes": [{"macro": c.macro, "value": c.value, "meaning": c.meaning} for c in COMPENSATION],
        "status_bits": [{"macro": c.macro, "value": c.value,
                         "meaning": c.meaning.format(input_limit=f"{ctrl.input_limit:g}")} for c in STATUS],
        "detector": None if d.detector is None else [
            {"lam": det.forgetting, "nu": det.nu, "h": det.h, "settle": int(det.settle), "rearm": int(det.rearm)}
            for det in d.detector],
        "confirm": int(spec.detector.confirm) if d.detector is not None else 0,
        "confirm_drift": spec.detector.confirm_drift, "confirm_spread": spec.detector.confirm_spread,
        "ref_tol": spec.detector.reference_tolerance, "change_tol": CHANGE_TOLERANCE, "ref_res": REFERENCE_RESOLUTION,
        "ops": operation_count_mimo(d), "sizes": sizes, "state_reserved": sizes["state_reserved"],
        "unit": unit_texts(spec.units), "T_seconds": seconds_text(d), "firmware": firmware_rows(firmware, d),
    }


def render_mimo(d: MimoDesign, precision: str | None = None, firmware: Path | None = None) -> dict[str, str]:
    """File name -> text of the MIMO library: ``<name>.h``, ``<name>.c`` and ``README.md``; refused
    (exit 3) for what it does not cover (:func:`refuse_uncovered`)."""
    refuse_uncovered(d)
    return library_files(d.spec.name, context_mimo(d, precision, firmware), "controller_mimo.h.j2",
                         "controller_mimo.c.j2", "README_mimo.md.j2")
