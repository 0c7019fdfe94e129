"""The facts a firmware team needs beside the generated C (issue 21): the sizes of its types, the
sampling time in seconds, and the Cortex-M4F figures that ``make firmware`` measured.

The sizes follow from the layout of ``<name>_state_t`` and ``<name>_out_t`` (templates/controller.h.j2):
every real comes before the 32-bit integers and their number is even, so neither struct has padding
(``-Wpadded`` is one of the library's flags, mmdesign.build.LIBRARY_FLAGS) and the sizes are the same
on any target where the real is 4 or 8 bytes with its natural alignment: the x86-64 host and the
Cortex-M4F (AAPCS) alike. tests/test_firmware_product.py holds them against the compiler's sizeof.
"""
from __future__ import annotations

import json
from pathlib import Path

from .design import Design

REAL_BYTES = {"double": 8, "float": 4}
STATE_SCALARS = 11  # e, u_prev, f_hat_prev, det_b, det_bs, det_bf, det_gp, det_gm, det_y_ref, det_held, ref_prev
EVIDENCE_SCALARS = 3  # det_sr, det_sy, det_my: the evidence-arming detector's followers (after the integers)
ADAPTIVE_SCALARS = 2  # det_mr, det_nu_a: the adaptive threshold's creep measure and increment
DISTURBANCE_SCALARS = 6  # det_wn, det_wp, det_we, det_wne, det_wpe, det_wee: the disturbance test's window
STATE_INTEGERS = 10  # active_prev, since_switch, compensation, det_since, det_count, detected, hold_count,
#                      sensor_lost, state_invalid, recover
OUT_INTEGERS = 3  # active, status, detected (+ reserved in double, which rounds the struct to 8 bytes)

SECONDS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0}
"""Time units whose seconds are known (units.time)."""


def type_sizes(d: Design, precision: str) -> dict[str, int]:
    """``sizeof(<name>_state_t)`` and ``sizeof(<name>_out_t)`` in bytes, in ``precision``."""
    nx, nm, r = d.mm.N1, d.mm.Nm, REAL_BYTES[precision]
    evidence = d.detector is not None and d.detector.arming == "evidence"
    adaptive = d.detector is not None and d.detector.threshold == "adaptive"
    disturbance = d.detector is not None and d.detector.disturbance_window > 0
    state = r * (nx + 4 * nm + STATE_SCALARS + EVIDENCE_SCALARS * evidence + ADAPTIVE_SCALARS * adaptive
                 + DISTURBANCE_SCALARS * disturbance) \
        + 4 * STATE_INTEGERS
    out = r * (2 + nx + 2 * nm) + 4 * (OUT_INTEGERS + (precision == "double"))
    return {"state": state, "out": out}


def sampling_seconds(d: Design) -> float | None:
    """T in seconds, or None when the spec's time unit is not given or not one of :data:`SECONDS`."""
    units = d.spec.units
    if not units.is_given("time") or units.time not in SECONDS:
        return None
    return d.mm.T * SECONDS[units.time]


def firmware_figures(path: Path | None, d: Design) -> dict | None:
    """This spec's entry of the ``firmware.json`` that ``make firmware`` writes (docs/firmware.json),
    when it was measured on this very spec (same SHA-256); None otherwise."""
    if path is None or not path.is_file():
        return None
    entry = json.loads(path.read_text()).get(d.spec.name)
    return entry if entry is not None and entry.get("spec_sha256") == d.spec.sha256 else None
