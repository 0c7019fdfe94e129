"""Stage 4b: the reference closed loop -> the calibrated fault detector of gated compensation.

The detector (:mod:`mmdesign.detector`) is calibrated after the reference exists: fault-free
closed-loop runs of the spec's scenarios (:func:`mmdesign.reference.simulate`, compensation off)
give the residual r = f-hat, and the detector's own CasADi block is replayed on it
(:func:`mmdesign.detector.replay`).

The runs are made on the spec's plant (its ``plant:`` section, else its multimodel) and, when
``plant.uncertainty`` is declared, on ``detector.plants`` plants drawn from it (seeds
CALIBRATION_SEED + i), so that the false-alarm rate holds over the declared set:

1. with ``arming: evidence``, the settling bound is ARM_SIGMAS standard deviations of the noise
   part of the measurement's smoothed lag m_y (noisy minus noise-free runs);
2. nu covers the largest |d| that the model error alone produces on armed samples (noise-free runs,
   on samples armed in any run of that plant and scenario), plus MEAN_MARGIN noise standard deviations;
3. h gives the false-alarm rate of the spec by Siegmund's approximation of the average run length;
4. the detector is replayed on the noisy calibration runs, and nu is raised until none of them alarms.

:func:`calibrated` is the stage; ``mmdesign.pipeline.design`` composes spec -> certified design ->
calibrated design.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import brentq

from .design import Design
from .detector import DetectorDesign, Replay, replay
from .errors import DesignError
from .reference import Plant, simulate
from .spec import Spec

SIEGMUND_SHIFT = 1.166  # Siegmund's correction of the threshold, in noise standard deviations
MEAN_MARGIN = 2.0  # the worst fault-free increment mean, -MEAN_MARGIN sigma below the drift
ARM_SIGMAS = 5.0  # the settling bound, in noise standard deviations of the smoothed lag m_y
ARM_FORGETTING = 0.1  # lambda_m of the settling filters
CALIBRATION_SEED = 20_000  # drawn calibration plants use seeds CALIBRATION_SEED + i
INF = float("inf")
CREEP_STEP = 0.1  # adaptive threshold: nu_0 rises by this many sigma_d per calibration alarm (kappa by 10 %)
CREEP_NOISE = 0.1  # |m_r| within CREEP_NOISE MEAN_MARGIN sigma_d of 0 is taken as no creep
DISTURBANCE_MARGIN = 25.0  # disturbance test: RSS_f - RSS_d above this many sigma_d^2 (a log-likelihood ratio of 12.5)
DISTURBANCE_FIT = 2.0  # disturbance test: RSS_d below this many W sigma_d^2 (the free response leaves only noise)


def calibrated(d: Design) -> Design:
    """The certified design ``d`` with its detector calibrated when compensation is 'gated'."""
    if d.spec.compensation != "gated":
        return d
    return dataclasses.replace(d, detector=calibrate(d))


def calibration_plant(spec: Spec) -> Plant | None:
    """The spec's own plant: its plant: section, else None (its multimodel)."""
    return calibration_plants(dataclasses.replace(spec, detector=dataclasses.replace(spec.detector, plants=0)))[0]


def calibration_plants(spec: Spec) -> list[Plant | None]:
    """The plants the detector is calibrated on: the spec's plant: section (else its multimodel,
    None), then, when ``plant.uncertainty`` is declared and ``detector.plants`` > 0, the corners of
    its box (:func:`mmdesign.uncertainty.vertices`: where the model error is largest, which random
    draws miss) and ``detector.plants`` plants drawn from it."""
    if spec.plant is None:
        return [None]
    from .plant import NonlinearPlant
    from .uncertainty import draw_plant, vertices, with_parameters

    plants: list[Plant | None] = [NonlinearPlant(spec.plant, spec.sampling_time)]
    if spec.plant.uncertainty and spec.detector.plants > 0:
        for corner in vertices(spec.plant):
            plants.append(NonlinearPlant(with_parameters(spec.plant, corner), spec.sampling_time))
        for i in range(spec.detector.plants):
            drawn, _ = draw_plant(spec.plant, CALIBRATION_SEED + i)
            plants.append(NonlinearPlant(drawn, spec.sampling_time))
    return plants


def increments(rep: Replay, r: np.ndarray) -> np.ndarray:
    """d(k) = r(k) - b(k-1) of a replay whose CUSUM never leaves rest (nu = h = inf), i.e. with an
    always-adapting baseline: the increments the CUSUM sees if nothing alarms."""
    return r - np.concatenate([[0.0], rep.baseline[:-1]])


def arming_episodes(rep: Replay) -> list[tuple[int, int, float]]:
    """(first, end) samples of every armed stretch of a replay, and |m_r| at its first sample: what the
    adaptive threshold measures the residual's creep by when detection arms."""
    a = np.concatenate([[0], rep.armed.astype(int), [0]])
    starts, ends = np.flatnonzero(np.diff(a) == 1), np.flatnonzero(np.diff(a) == -1)
    return [(int(i), int(j), float(abs(rep.creep[i]))) for i, j in zip(starts, ends)]


def creep_line(episodes: list[tuple[bool, float, float]], sigma_d: float) -> tuple[float, float]:
    """(nu_model, kappa) of the adaptive threshold nu_0 + kappa |m_r| from the armed stretches
    (own plant?, |m_r| at arming, largest model-error |d| of the stretch): nu_model covers the spec's own
    plant (and every stretch whose residual does not move at arming, |m_r| within the noise), kappa the
    excess of every other stretch over it, per unit of its |m_r|."""
    floor = MEAN_MARGIN * sigma_d * CREEP_NOISE  # |m_r| below this is noise: no creep measured
    base = max([need for own, _, need in episodes if own] + [0.0])
    base = max([base] + [need for _, x, need in episodes if x <= floor])
    kappa = max([(need - base) / x for _, x, need in episodes if x > floor and need > base] + [0.0])
    return base, kappa


def disturbance_test(d: Design, sigma_d: float) -> dict:
    """The disturbance test's parameters (``detector.disturbance_window`` W > 0, evidence arming): the pole
    of the free response, the multimodel's slowest (the dominant mode of an input disturbance's residual
    while the engaged compensation holds the input), and the two bounds from the noise of d."""
    w = d.spec.detector.disturbance_window if d.spec.detector.arming == "evidence" else 0
    if w <= 0:
        return {}
    pole = max(float(np.max(np.abs(np.linalg.eigvals(np.asarray(m.A, dtype=float))))) for m in d.spec.partial_models)
    return {"disturbance_window": int(w), "disturbance_pole": pole,
            "disturbance_margin": DISTURBANCE_MARGIN * sigma_d ** 2, "disturbance_fit": DISTURBANCE_FIT * w * sigma_d ** 2}


def siegmund_threshold(sigma: float, false_alarm_rate: float) -> float:
    """h such that a one-sided CUSUM with N(-MEAN_MARGIN sigma, sigma^2) increments has an average
    run length of 2 / false_alarm_rate (two sides share the rate): Siegmund's approximation
    ARL = (exp(2 m x) - 2 m x - 1) / (2 m^2), x = h / sigma + 1.166, m = MEAN_MARGIN."""
    m, arl = MEAN_MARGIN, 2.0 / false_alarm_rate
    x = brentq(lambda v: (np.exp(min(2 * m * v, 700.0)) - 2 * m * v - 1) / (2 * m * m) - arl, 1e-9, 150.0)
    return max(0.0, (x - SIEGMUND_SHIFT) * sigma)


def calibrate(d: Design, plants: list[Plant | None] | None = None) -> DetectorDesign:
    """Design the detector of a design ``d`` from fault-free runs of its scenarios on ``plants``
    (default: :func:`calibration_plants`)."""
    spec, ds = d.spec, d.spec.detector
    if not spec.scenarios:
        raise DesignError("compensation: gated needs at least one scenario to calibrate the detector on; "
                          "add one under 'scenarios'")
    plants = calibration_plants(spec) if plants is None else plants
    noise = ds.noise_std if ds.noise_std is not None else max(sc.noise_std for sc in spec.scenarios)
    evidence = ds.arming == "evidence"
    adaptive = evidence and ds.threshold == "adaptive"
    probe = DetectorDesign(ds.forgetting, INF, INF, ds.settle, ds.rearm, noise, 0.0, 0.0, ds.false_alarm_rate, 0, 0,
                           ds.reference_tolerance, ds.arming, INF if evidence else 0.0,
                           ARM_FORGETTING if evidence else 0.0, len(plants), ds.threshold if evidence else "fixed")
    # fault-free runs: per plant and scenario, one without noise and `seeds` with (one on drawn plants)
    groups, span = [], 0.0
    distinct = {(sc.steps, sc.reference, repr(sc.x0)): sc for sc in spec.scenarios}.values()  # fault-free, the same
    for i, plant in enumerate(plants):
        for sc in distinct:
            clean = dataclasses.replace(sc, fault=None, noise_std=0.0)
            tr0 = simulate(d, clean, ftc=False, plant=plant)
            span = max(span, float(np.ptp(tr0.y_true)))
            noisy = [simulate(d, dataclasses.replace(clean, noise_std=noise, seed=1000 + seed), ftc=False, plant=plant)
                     for seed in range(1, (ds.seeds if i == 0 else 1) + 1)]
            groups.append((tr0, noisy))
    if evidence:  # 1. the settling bound from the noise of the smoothed lags
        lags = []
        for tr0, noisy in groups:
            m0 = replay(probe, tr0.f_hat, tr0.y_meas, tr0.y_ref).settling
            lags += [replay(probe, t.f_hat, t.y_meas, t.y_ref).settling - m0 for t in noisy]
        sigma_m = float(np.std(np.concatenate(lags))) if lags else 0.0
        probe = dataclasses.replace(probe, arm_bound=max(ARM_SIGMAS * sigma_m, 1e-6 * max(span, 1.0)))
    nu_model, pooled, refs, episodes = 0.0, [], [], []
    for g, (tr0, noisy) in enumerate(groups):  # 2. the model error on armed samples, and the noise part of d
        rep0 = replay(probe, tr0.f_hat, tr0.y_meas, tr0.y_ref)
        d0 = increments(rep0, tr0.f_hat)
        reps = [replay(probe, t.f_hat, t.y_meas, t.y_ref) for t in noisy]
        armed = np.logical_or.reduce([rep0.armed] + [rp.armed for rp in reps]) if evidence else rep0.armed
        if armed.any():
            nu_model = max(nu_model, float(np.max(np.abs(d0[armed]))))
        for rp in [rep0] + reps:  # (|m_r| at arming, the largest |d| the model error leaves until disarmed)
            episodes += [(g < len(distinct), x, float(np.max(np.abs(d0[a:b])))) for a, b, x in arming_episodes(rp)]
        for t, rp in zip(noisy, reps):
            pooled.append((increments(rp, t.f_hat) - d0)[armed])
            refs.append(t)
    noise_d = np.concatenate(pooled) if pooled else np.zeros(1)
    sigma_d = max(float(np.std(noise_d)) if len(noise_d) else 0.0, 1e-9 * max(span, 1.0))
    h = siegmund_threshold(sigma_d, ds.false_alarm_rate)  # 3.
    kappa = 0.0
    if adaptive and episodes:  # 2b. nu_0 covers the spec's own plant, kappa |m_r| the creep of the others
        nu_model, kappa = creep_line(episodes, sigma_d)
    det = dataclasses.replace(probe, nu=nu_model + MEAN_MARGIN * sigma_d, h=h, sigma_d=sigma_d, nu_model=nu_model,
                              calibration_runs=len(refs), creep_gain=kappa, **disturbance_test(d, sigma_d))
    for _ in range(60):  # 4. replay the step's detector: raise nu until no calibration run alarms
        alarms = sum(int(replay(det, t.f_hat, t.y_meas, t.y_ref).detected.any()) for t in refs)
        if alarms == 0:
            return det
        if adaptive:  # the creep line is raised in small steps: the spec's own plant keeps a tight nu
            det = dataclasses.replace(det, nu=det.nu + CREEP_STEP * sigma_d, creep_gain=det.creep_gain * 1.1)
        else:
            det = dataclasses.replace(det, nu=det.nu * 1.1 + sigma_d)
    raise DesignError("the fault detector could not be calibrated without false alarms on fault-free runs; "
                      "raise detector.settle or detector.forgetting, or lower the noise")
