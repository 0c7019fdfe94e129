"""The fault detector of a MIMO spec (issue 19): one residual per sensor fault, and isolation.

Fault j's residual is r_j(k) = f-hat_j(k), the j-th fault estimate of the UIMO, and each runs the
SISO detector (:func:`mmdesign.detector.detector_block`, the same CUSUM, baseline, settle and re-arm,
with its own drift nu_j and threshold h_j). Fault j is *isolated* when its detector alone reports:
``detected`` is the bit mask sum_j 2^j detected_j. The UIMO decouples the q faults from one another
exactly (P(k+1) T-bar = 0 with E-bar from (32)), so on the multimodel a fault of sensor j moves
r_j only; the model error moves every r_j, and each nu_j is calibrated over it
(:func:`mmdesign.calibrate_mimo.calibrate_mimo`, the steps of :mod:`mmdesign.calibrate`).

A reference change of any tracked output (by more than ``detector.reference_tolerance``) restarts
the settle of every detector: the blocks get the count of reference changes as their "reference",
which changes by 1 at each change (and a tolerance of 0.5). Only ``arming: fixed`` so far.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from .detector import PARAMETERS, STATE_SIZE, DetectorDesign, detector_block

CHANGE_TOLERANCE = 0.5  # the blocks see the reference-change count, which moves by 1


@lru_cache(maxsize=1)
def _block() -> ca.Function:
    """One sample of one fault's detector, the parameters as inputs (fixed arming)."""
    q, r, y, yc = ca.SX.sym("q", STATE_SIZE), ca.SX.sym("r"), ca.SX.sym("y"), ca.SX.sym("yc")
    p = ca.SX.sym("p", len(PARAMETERS))
    q_next, detected, comp, armed = detector_block(q, r, y, yc, tuple(p[i] for i in range(len(PARAMETERS))), False)
    return ca.Function("detector_mimo", [q, r, y, yc, p], [q_next, ca.vertcat(detected, comp, armed)])


def block_parameters(det: DetectorDesign) -> list[float]:
    """The block's parameters of fault detector ``det``: its own, with the change count's tolerance."""
    return [CHANGE_TOLERANCE if name == "reference_tolerance" else float(getattr(det, name)) for name in PARAMETERS]


def step_detectors(dets: tuple[DetectorDesign, ...], Q: np.ndarray, f_hat: np.ndarray, y: np.ndarray,
                   changes: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample of every fault's detector: (next states STATE_SIZE x q, detected_j, correction_j)."""
    block = _block()
    Q_next, det, comp = np.empty_like(Q), np.zeros(len(dets), dtype=int), np.zeros(len(dets))
    for j, dj in enumerate(dets):
        qn, row = block(Q[:, j], f_hat[j], y[j] if j < len(y) else 0.0, changes, block_parameters(dj))
        Q_next[:, j] = np.asarray(qn).ravel()
        row = np.asarray(row).ravel()
        det[j], comp[j] = int(row[0]), float(row[1])
    return Q_next, det, comp


def change_counts(y_ref: np.ndarray, tolerance: float) -> np.ndarray:
    """The number of reference changes up to each sample: a change is any tracked output's y_c moving by
    more than ``tolerance`` from one sample to the next."""
    y_ref = np.asarray(y_ref, dtype=float).reshape(len(y_ref), -1)
    moved = np.concatenate([[False], np.max(np.abs(np.diff(y_ref, axis=0)), axis=1) > tolerance])
    return np.cumsum(moved).astype(float)
