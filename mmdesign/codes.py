"""What the Python reference and the generated C share: mode and status codes, unit roundoffs.

One definition: :mod:`mmdesign.reference` uses the numbers, :mod:`mmdesign.codegen` feeds the
names, numbers and descriptions to the headers (``templates/controller.h.j2``, ``controller_mimo.h.j2``), whose
shared macro (``templates/_controller_common.j2``, ``codes_and_real_type``) writes them as the
``<NAME>_COMPENSATION_*`` and ``<NAME>_STATUS_*`` macros of the header.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Code:
    """One named code: its spec/Python name, its C macro suffix, its value and what it means."""

    name: str
    macro: str
    value: int
    meaning: str


COMPENSATION = (
    Code("off", "COMPENSATION_OFF", 0, "nominal bank (4)-(6): integrators integrate y_c - y_meas"),
    Code("always", "COMPENSATION_ALWAYS", 1, "the paper's laws (46)-(49): integrate y_c - (y_meas - F f-hat)"),
    Code("gated", "COMPENSATION_GATED", 2, "compensate only while the fault detector reports a fault"),
)
"""Compensation modes of ``<name>_set_compensation()`` and of the reference step's ``ftc`` input."""

MODES = {c.name: c.value for c in COMPENSATION}
"""Compensation mode name -> code."""

STATUS = (
    Code("input_invalid", "STATUS_INPUT_INVALID", 1,
         "y_meas or y_ref NaN or beyond +-{input_limit}: y(k) is the observer's prediction, y_c(k) the last valid one"),
    Code("saturated", "STATUS_SATURATED", 2, "the active law was clipped to [u_min, u_max]"),
    Code("integrator_held", "STATUS_INTEGRATOR_HELD", 4, "anti-windup held the integrator (bumpless: or back-calculated it to the limit)"),
    Code("sensor_lost", "STATUS_SENSOR_LOST", 8,
         "max_hold invalid samples in a row: u = u_safe until a valid sample and _reset()"),
    Code("estimate_invalid", "STATUS_ESTIMATE_INVALID", 16,
         "the observer predicts without y, or has not re-converged since the sensor came back"),
    Code("state_invalid", "STATUS_STATE_INVALID", 32,
         "the state is not finite (corrupted): u = u_safe until _reset()"),
)
"""Bits of ``<name>_out_t.status`` and of the reference step's ``status`` output. A meaning may
name a design value in braces (``{input_limit}``), filled in by :mod:`mmdesign.codegen`."""

(STATUS_INPUT_INVALID, STATUS_SATURATED, STATUS_INTEGRATOR_HELD, STATUS_SENSOR_LOST, STATUS_ESTIMATE_INVALID,
 STATUS_STATE_INVALID) = (c.value for c in STATUS)

UNIT_ROUNDOFF = {"float": 2.0 ** -24, "double": 2.0 ** -53}
"""Unit roundoff of the two precisions of a build: IEEE single (5.96e-8) and double (1.11e-16)."""
