"""Whether the oscillators of ``observer.harmonics`` can be told from the sensor fault (docs/method.md,
"Harmonic disturbances").

With the harmonics, x-bar = [x_cf; f; w_1; ...; w_H] and A-bar holds the rotations R(2 pi / P_h) and the
coupling B_h of d(k) = sum_h w_h,1(k) into the states. The modes of A-bar on the unit circle are the
fault's (z = 1, eq. (12)) and the oscillators' (z = exp(+-2 pi i / P_h)); every other mode is a partial
model's, inside the circle. At vertex j (mu_j = 1) the output row is C-bar_j, so the error of a mode
that (A-bar, C-bar_j) cannot observe keeps its modulus 1 whatever the gain: the decay-rate LMI of every
kind (a common X for all vertices) is then infeasible at any alpha > 0, and the harmonic and the fault
cannot be separated by this sensor in that zone. The PBH test, rank [A-bar - z I; C-bar_j] = N1 at each
unit-circle mode z and every vertex j, says so before any LMI is solved, and names what to change.
"""
from __future__ import annotations

import numpy as np

from ..errors import DesignError
from ..model import Multimodel, pbh_unreachable

def unobservable(A: np.ndarray, C: np.ndarray, z: complex) -> bool:
    """PBH: whether the mode z of (A, C) is unobservable, rank [A - z I; C] < len(A): by duality the
    reachability test of (A', C') (rows scaled to unit size, as there)."""
    return pbh_unreachable(A.T, C, z)


def check_separable(mm: Multimodel) -> None:
    """Refuse (DesignError, exit 3) harmonics that a vertex cannot observe; nothing without harmonics."""
    periods = mm.spec.observer.harmonics
    if not periods:
        return
    models = mm.spec.partial_models
    along = "observer.disturbance_input" if mm.spec.observer.disturbance_input is not None else "the input (B_i)"
    for period, blk in zip(periods, mm.harmonic_blocks):
        z = complex(np.exp(2j * np.pi / period))
        for j, Cj in enumerate(mm.Cbar):
            if unobservable(mm.Abar, Cj, z):
                bh = mm.harmonic_input[mm.blocks[j]]
                g = complex(models[j].C @ np.linalg.solve(z * np.eye(models[j].n) - models[j].A, bh))
                raise DesignError(
                    f"observer.harmonics: the harmonic of period {period:g} samples cannot be told from the sensor "
                    f"fault where {models[j].label(j)} is active: entering along {along}, it reaches the output "
                    f"there with gain |C_j (zI - A_j)^-1 B_h,j| = {abs(g):.3g} at z = exp(2 pi i / {period:g}), so its "
                    "oscillator is unobservable from the one sensor and no observer gain makes its error decay. "
                    f"Give observer.disturbance_input a direction that reaches the output of {models[j].label(j)}, "
                    f"or remove the period {period:g}")
    for j, Cj in enumerate(mm.Cbar):  # the fault's own mode z = 1 (two oscillators can mask it only together)
        if unobservable(mm.Abar, Cj, 1.0):
            raise DesignError(f"observer.harmonics: with these oscillators the sensor fault is unobservable where "
                              f"{models[j].label(j)} is active; remove a period")
