"""Stage 3: multimodel -> certified design (LQ bank, UIMO gains, certificate).

:func:`synthesize` is the pure function of this stage; :mod:`.artifact` writes it as ``design.json``.
The detector of gated compensation is calibrated after the reference exists
(:mod:`mmdesign.calibrate`); ``mmdesign.pipeline.design`` composes both.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import DesignError
from ..detector import DetectorDesign
from ..model import Multimodel, build_multimodel
from ..spec import Spec
from .certificate import Certificate, certify
from .harmonics import check_separable
from .lq import LqGain, design_bank
from .scaling import balanced_observer
from .synthesis import choose_synthesis
from .uimo import ObserverGains, SolverFailure, bound_explanation, largest_feasible, solve_lmi, solve_structured
from .pimo import PI_KINDS, solve_filtered, solve_pimo
from .uimo_fast import solve_lmi_reduced
from .mimo import synthesize_mimo

SOLVERS = {"lmi": solve_lmi, "structured": solve_structured, "lmi_reduced": solve_lmi_reduced,
           "pimo": solve_pimo, "filtered": solve_filtered}


@dataclass(frozen=True)
class Design:
    """Everything the reference and the code generator need, certified.

    ``mm`` is the multimodel (1)-(3) of ``spec``; ``bank`` the controller gains K_i of (6), one per
    partial model; ``observer`` the UIMO gains of Theorem 1 and (25); ``certificate`` the figures the
    numpy check of (23) found; ``detector`` the gated compensation's calibration (None otherwise).
    """

    spec: Spec
    mm: Multimodel
    bank: tuple[LqGain, ...]
    observer: ObserverGains
    certificate: Certificate
    alpha_requested: float | None  # None: 'max'
    detector: DetectorDesign | None = None  # calibrated when compensation is 'gated'
    synthesis_reason: str = ""  # why this synthesis ran (observer.synthesis, or the choice of 'auto')


def design_observer(mm: Multimodel, synthesis: str | None = None) -> ObserverGains:
    """Solve Theorem 1 at the spec's decay rate, or at the largest feasible one for 'max', with
    ``synthesis`` (default: :func:`choose_synthesis` of the spec's ``observer.synthesis``).

    A solver failure at the requested rate (Clarabel can fail numerically beyond the bound) is
    followed by the bisection, so the message gives the largest certified rate when there is one."""
    obs = mm.spec.observer
    synthesis = synthesis or choose_synthesis(mm)[0]
    if mm.nh and synthesis not in PI_KINDS:  # the spec refuses it too (KIND_KEYS): a caller's choice here
        raise DesignError(f"synthesis {synthesis} is the UIMO's, which takes no observer.harmonics (docs/method.md, "
                          "\"Harmonic disturbances\"); use observer.kind: pimo or filtered")
    solve = SOLVERS[synthesis]
    failure: SolverFailure | None = None
    if obs.decay_rate is not None:
        try:
            g = solve(mm, obs.decay_rate)
        except SolverFailure as exc:
            g, failure = None, exc
        if g is not None:
            return g
    best = largest_feasible(mm, solve)
    if best is None:
        if failure is not None:
            raise DesignError(
                f"the LMI solver failed ({failure}) and no decay rate could be certified: "
                f"{bound_explanation(mm)}. Try observer.synthesis: lmi_reduced or structured, or states "
                "scaled to similar magnitudes")
        raise DesignError(f"the LMIs (23)-(24) are infeasible for every decay rate: {bound_explanation(mm)}")
    if obs.decay_rate is None:
        return best
    if best.alpha >= obs.decay_rate:  # the solver failed where a faster rate certifies
        raise DesignError(
            f"the LMI solver failed at observer.decay_rate = {obs.decay_rate:g} ({failure}), although "
            f"{best.alpha:.6g} certifies; set observer.decay_rate to {best.alpha:.6g} or 'max', or try "
            "observer.synthesis: lmi_reduced or structured")
    note = " (the solver did not converge there)" if failure is not None else ""
    raise DesignError(
        f"the LMIs (23)-(24) are infeasible at observer.decay_rate = {obs.decay_rate:g}{note}; the largest "
        f"certified decay rate is {best.alpha:.6g}, because {bound_explanation(mm)}. Set "
        f"observer.decay_rate below {best.alpha:.6g} or to 'max'")


def synthesize(spec: Spec) -> Design:
    """Controller bank (4)-(6), observer gains (23)-(25) and their certificate; no detector yet. A MIMO
    spec (issue 19) gets a :class:`.mimo.MimoDesign` (docs/method.md, "MIMO")."""
    if not spec.is_siso:
        return synthesize_mimo(spec)  # type: ignore[return-value]
    mm = build_multimodel(spec)
    check_separable(mm)  # observer.harmonics: refused before any LMI when a vertex cannot observe one
    bank = design_bank(mm)
    synthesis, reason = choose_synthesis(mm)
    # badly scaled states: the observer is designed in balanced coordinates (the MIMO design does the same)
    gains, note = balanced_observer(
        spec, lambda s: design_observer(mm if s is spec else build_multimodel(s), synthesis), mm.Abar.shape[0])
    reason += note
    cert = certify(mm, gains)
    return Design(spec, mm, bank, gains, cert, spec.observer.decay_rate, synthesis_reason=reason)
