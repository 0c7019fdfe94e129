"""Warnings of ``mmdesign check``: specs that validate but that the tool can tell are wrong.

Each warning is a located :class:`~mmdesign.errors.Problem`, printed in the errors'
``FILE:LINE:COL:`` form; ``check --strict`` turns them into errors (exit 2). They are:

* a reference y_c beyond the steady-state reach of the input limits. At a constant input u the
  partial models settle at x_i = (I - A_i)^-1 B_i u, so the multimodel's output settles at
  y_ss(u) = sum_i mu_i(u) G_i u with G_i = C_i (I - A_i)^-1 B_i (eqs. (1)-(3)); over
  u_min <= u <= u_max it reaches [min y_ss, max y_ss] (y_ss is continuous). A segment outside
  it can never be tracked without error, whatever the tuning;
* a partial model with an eigenvalue on or outside the unit circle (``design`` refuses it: the
  UIMO bound (1 - rho^2)/2 needs every rho < 1);
* an unobservable partial model (PBH: rank [A_i - z I; C_i] < n_i for an eigenvalue z): the
  observer cannot tell that mode's state from zero;
* an ``observer.decay_rate`` above the UIMO's bound (1 - rho^2)/2 of the slowest partial-model pole
  (Nm >= 2; ``design`` refuses it);
* a gated detector calibrated on the nominal plant only (``detector.plants: 0``) while
  ``plant.uncertainty`` declares a set of plants.

Messages name a partial model by its ``name:`` when it has one.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .design.uimo import decay_bound, slowest_partial_pole
from .errors import Problem
from .model import activations
from .spec import Spec
from .yamlpos import YamlSyntaxError, load_located

REACH_GRID = 4001  # input levels sampled over [u_min, u_max]


def warning_text(problem: Problem, file: str) -> str:
    """``FILE:LINE:COL: warning: field: what is wrong, expected what`` (``check --strict`` prints
    the same problem as an error, without ``warning:``)."""
    where, _, rest = problem.format(file).partition(": ")
    return f"{where}: warning: {rest}"


def steady_state_reach(spec: Spec) -> tuple[float, float]:
    """[min, max] over u in [u_min, u_max] of y_ss(u) = sum_i mu_i(u) G_i u (None-free: NaN if a
    partial model has an eigenvalue at 1 and no steady state)."""
    c = spec.controller
    u = np.linspace(c.u_min, c.u_max, REACH_GRID)
    gains = []
    for m in spec.partial_models:
        try:
            gains.append(float(m.C @ np.linalg.solve(np.eye(m.n) - m.A, m.B)))
        except np.linalg.LinAlgError:
            return float("nan"), float("nan")
    nu = ca.SX.sym("nu")
    mu_f = ca.Function("mu", [nu], [activations(nu, spec.activation.centers, spec.activation.sigma)])
    mu = np.array(mu_f.map(REACH_GRID)(u[None, :]))  # (Nm, grid)
    y = np.array(gains) @ mu * u
    return float(np.min(y)), float(np.max(y))


def _z(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4g}" if abs(z.imag) < 1e-12 else f"{z.real:.4g}{z.imag:+.4g}j"


def lint(spec: Spec, text: str) -> list[Problem]:
    """The warnings of a valid ``spec`` whose YAML source is ``text``, in file order."""
    try:
        doc = load_located(text)
    except YamlSyntaxError:  # the spec was read from this text; nothing to locate otherwise
        return []
    out: list[Problem] = []

    def warn(path: tuple, field: str, message: str, expected: str) -> None:
        line, col = doc.at(path)
        out.append(Problem(field, message, expected, line, col))

    for i, m in enumerate(spec.partial_models):
        ev = np.linalg.eigvals(m.A)
        worst = ev[int(np.argmax(np.abs(ev)))]
        if abs(worst) >= 1.0:
            warn(("partial_models", i, "A"), f"partial_models[{i}].A",
                 f"{m.label(i)} is unstable: eigenvalue {_z(worst)} (|z| = {abs(worst):.4g} >= 1); design will "
                 "refuse it, since the observer bound (1 - rho^2)/2 needs every partial model stable",
                 "eigenvalues inside the unit circle")
        for z in ev:
            M = np.vstack([m.A - z * np.eye(m.n), m.Cm])
            scale = np.abs(M).max(axis=1, keepdims=True)
            if np.linalg.matrix_rank(M / np.where(scale > 0, scale, 1.0), tol=1e-9) < m.n:
                warn(("partial_models", i, "C"), f"partial_models[{i}].C",
                     f"{m.label(i)} is unobservable: the mode at eigenvalue {_z(z)} does not reach C_i "
                     "(PBH rank of [A_i - z I; C_i] below its order), so the observer cannot estimate it",
                     "an observable pair (A_i, C_i)")
                break
    m, tracked = spec.inputs, spec.tracked
    if m < len(tracked):  # design refuses it (mmdesign.design.mimo.require_inputs, exit 3)
        at = ("controller", "tracked") if spec.controller.tracked is not None else ("controller",)
        warn(at, "controller.tracked",
             f"has {len(tracked)} tracked output(s) {list(tracked)} (every output when not given) for m = {m} "
             "input(s); design will refuse it, since each integrator needs an input",
             f"at most {m} tracked output(s), e.g. controller.tracked: [{', '.join(map(str, tracked[:m]))}], or more inputs")
    alpha, bound = spec.observer.decay_rate, decay_bound(spec.partial_models)
    if spec.observer.kind == "uimo" and alpha is not None and bound is not None and alpha > bound:
        i, rho = slowest_partial_pole(spec.partial_models)
        warn(("observer", "decay_rate"), "observer.decay_rate",
             f"{alpha:g} is above the bound (1 - rho^2)/2 = {bound:.6g} that the slowest partial-model pole "
             f"rho = {rho:.6g} ({spec.partial_models[i].label(i)}) sets; design will refuse it",
             f"a decay rate below {bound:.6g}, or 'max'")
    if spec.compensation == "gated" and spec.plant is not None and spec.plant.uncertainty \
            and spec.detector.plants == 0:
        warn(("detector", "plants"), "detector.plants",
             "is 0: the gated detector is calibrated on the nominal plant only, though plant.uncertainty "
             "declares a set of plants; on the others the model error can look like a sensor fault (false alarms)",
             "detector.plants >= 1 (default 16), drawn from plant.uncertainty")
    # the reach of a scalar input (MIMO: the reach of a box of inputs is not checked yet, issue 19)
    stable = spec.is_siso and all(np.max(np.abs(np.linalg.eigvals(m.A))) < 1.0 for m in spec.partial_models)
    lo, hi = steady_state_reach(spec) if stable else (float("nan"), float("nan"))
    if np.isfinite(lo) and np.isfinite(hi):  # an unstable model has no steady state to reach
        tol = 1e-9 * max(hi - lo, abs(hi), abs(lo), 1e-300)
        c = spec.controller
        for s, sc in enumerate(spec.scenarios):
            for j, (k, value) in enumerate(sc.reference):
                if lo - tol <= value <= hi + tol:
                    continue
                warn(("scenarios", s, "reference", j, 1), f"scenarios[{s}].reference[{j}]",
                     f"scenario '{sc.name}', segment from k = {k}: y_c = {value:g} is beyond the steady-state reach "
                     f"of the input limits [{c.u_min:g}, {c.u_max:g}], which is [{lo:.4g}, {hi:.4g}]",
                     f"a reference within [{lo:.4g}, {hi:.4g}], or wider input limits")
    return sorted(out, key=lambda p: (p.line, p.col))
