"""Structural lower bound of one controller sample: multiply-adds on structural nonzeros, Nm exponentials.

What any implementation of the sample must compute, counting one operation per multiply-add
(an FMA: a*b + c), per lone add, subtract or multiply, and per division; comparisons (argmin,
fmin, saturation), the anti-windup branch and the fault detector of the gated compensation mode
(a few scalar operations) are not counted. mu(nu_{k-1}) = mu(u(k-1)) was
computed at the previous sample as mu(u(k)), so a sample needs only Nm exponentials.

Per partial model m:

    w_m = A_m x-hat_m + B_m u ............................ nnz(A_m) + nnz(B_m)
    C_m x-hat_m and C_m w_m (C-bar(k) x-hat, C-bar(k+1) w)  2 nnz(C_m)
    u_m = -k_xm x-hat_m - k_em e ........................... nnz(k_xm) + 1
    the two blends mu_m(k-1) c_m, mu_m(k) cw_m ............. 2
    z_m = w_m + K-bar_m (y - y-hat) ........................ nnz(K-bar_m)
    activation: (u - c_m)^2 / sigma^2, shift, sum, scale .. 5
    criterion: e_pm, e_pm^2, S_m, J_m ..................... 6

Once per sample: x-hat_f, y~, delta_e (2), e, y~ - y_c, the two blend starts F x-hat_f and
F w_f, y - y-hat, the rank-one fault update E_f y_next, the anti-windup law and 1/sum(w): 12,
plus the fault row of K-bar.

The instruction bound converts this with one instruction per operation (x86-64 scalar code
without FMA needs two for a multiply-add, so this is generous to the bound) plus the measured
instructions of one libm ``exp`` call per exponential.
"""
from __future__ import annotations

import numpy as np

from mmdesign.codegen import operation_count
from mmdesign.design import Design

def structural_count(d: Design) -> dict[str, int]:
    """Multiply-adds on structural nonzeros and exponentials of one sample: the count that
    :func:`mmdesign.codegen.operation_count` implements (one piece of code for both)."""
    return dict(operation_count(d))


def shipped_count(d: Design) -> dict[str, int]:
    """:func:`mmdesign.codegen.operation_count` as shipped (printed in the generated C's header comment)."""
    return dict(operation_count(d))


def instruction_bound(count: dict[str, int], exp_instructions: float) -> float:
    """Instructions of the structural count: one per operation, ``exp_instructions`` per exponential."""
    return count["madd"] + count["exp"] * exp_instructions
