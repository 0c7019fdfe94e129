"""Can the calibrated fault detector see the faults of the spec's own scenarios?

A detector calibrated on fault-free runs sets its drift nu above the model error and the noise
(mmdesign/calibrate.py). When nu ends up above the faults the spec itself describes, gated
compensation never engages and the design is a silent ``off``: :func:`check_detectable` refuses
it (exit status 3) with the smallest fault that can be detected and what to change.

Each faulty scenario is run once in gated mode with the detector under test; a fault counts as
detected when ``detected`` rises at or after its start. The smallest detectable step is the
CUSUM's: a step of size m adds m - nu per armed sample to g, so it crosses h within the L armed
samples after the fault's start when m > nu + h / L.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .design import Design
from .detector import DetectorDesign, replay
from .errors import DesignError
from .reference import simulate


def smallest_detectable(det: DetectorDesign, r: np.ndarray, y_meas: np.ndarray, y_ref: np.ndarray, start: int,
                        stop: int | None = None) -> float:
    """nu + h / L: the smallest step in f-hat that crosses h within the L armed samples of [start, stop)
    (armed as the detector of the step arms itself, replayed on the residual r = f-hat)."""
    armed = replay(det, r, y_meas, y_ref).armed[start:stop]
    L = int(np.count_nonzero(armed))
    return float("inf") if L == 0 else det.nu + det.h / L


def undetected(d: Design, det: DetectorDesign, plant=None) -> list[tuple[str, float, float]]:
    """(scenario, fault magnitude, smallest detectable step) of every scenario whose fault ``det`` misses."""
    dd = dataclasses.replace(d, detector=det)
    missed = []
    for sc in d.spec.scenarios:
        if sc.fault is None or sc.fault.magnitude == 0.0:
            continue
        tr = simulate(dd, sc, ftc="gated", plant=plant)
        if not np.any(tr.detected[sc.fault.start:] > 0):
            low = smallest_detectable(det, tr.f_hat, tr.y_meas, tr.y_ref, sc.fault.start, sc.fault.stop)
            missed.append((sc.name, sc.fault.magnitude, low))
    return missed


def check_detectable(d: Design, det: DetectorDesign, plant=None) -> None:
    """Refuse (DesignError, exit 3) a gated design whose detector misses a fault of its own scenarios."""
    missed = undetected(d, det, plant)
    if not missed:
        return
    cases = "; ".join(f"scenario '{name}': fault {mag:g}, smallest detectable step about {low:.3g}"
                      for name, mag, low in missed)
    raise DesignError(
        f"compensation: gated, but the calibrated detector never detects the fault of {len(missed)} of its own "
        f"scenario(s) ({cases}). Its drift nu = {det.nu:.4g} covers the model error {det.nu_model:.3g} seen on "
        f"armed samples plus the noise (sigma_d = {det.sigma_d:.3g}), and its threshold is h = {det.h:.4g}. To "
        "detect smaller faults: lower the noise (detector.noise_std, the scenarios' noise_std), let the baseline "
        "follow the model error (larger detector.forgetting) or arm later after reference changes (larger "
        "detector.settle), or accept more false alarms (larger detector.false_alarm_rate); or use compensation: "
        "always. --force accepts this design anyway")
