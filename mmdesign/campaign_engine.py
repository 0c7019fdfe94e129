"""Monte Carlo campaign engine: scenarios x modes x drawn runs, on the compiled closed loop, in
process or on Dask.

Nothing here knows a particular plant: the scenarios, their descriptions, tolerances and units come
from the spec (its ``campaign:`` section, else its ``scenarios``), the uncertainty from the plant's
``plant.uncertainty``.

Run ``i`` of a campaign of seed ``S`` draws its plant and its noise seed from
``numpy.random.default_rng([S, i])`` (the uncertain parameters in the order written, then the noise
seed), so a run's rows depend on (S, i) only: the same whatever the chunking, the number of workers
or the engine. Every scenario and mode of a run uses the same plant and noise (common random numbers).

Per-run figures (the columns of ``results.csv``), y the true output, y_c the reference:

- ``rms``: RMS of y - y_c over the run;
- ``rms_settled`` and ``peak``: RMS and max |y - y_c| over the settled samples, those at least
  ``settle`` samples after k = 0 and after the last reference change (NaN if there is none);
- ``detected``: 1 if the detector reports a fault at or after the sensor fault's start (any time, in
  a scenario without a sensor fault);
- ``detection_delay``: samples from the fault's start to the first detection onset at or after it
  (NaN without a fault or a detection);
- ``false_alarm``: detection onsets before the fault's start (every onset, without a sensor fault);
- ``f_hat_rms``: RMS of f-hat - f from the fault's start (over the run without a fault);
- ``switches``: changes of the applied controller; ``saturated_share``: share of samples with the
  input clipped to [u_min, u_max];
- ``dominant_share``: share of the settled samples on which the applied controller is the dominant
  model's, argmax mu(u(k-1)) (:func:`mmdesign.switching.dominant`; NaN without settled samples).
- ``rms_after``: RMS of y - y_c over ``window`` samples from the sensor fault's (else the input
  disturbance's) start, to the end of the run without a window (NaN in a scenario with neither).

A run whose plant state diverges has NaN figures from ``rms`` to ``peak`` and ``rms_after``.

A MIMO spec (issue 19) runs the MIMO C in the same engine, y - y_c the vector of the tracked outputs'
errors: ``rms``, ``rms_settled`` and ``rms_after`` are RMS over the samples and the tracked outputs
together, ``peak`` the largest |y_j - y_c,j|, ``f_hat_rms`` the RMS over the samples and the faults;
``detected`` and ``detection_delay`` are those of the faulted sensor's bit (with several faulted
sensors, or none, of any bit), ``false_alarm`` counts the onsets of any bit; the dominant model is
argmax mu(u(k-1)) in R^m. Its ``results.csv`` has these columns after the SISO ones
(:data:`MIMO_METRICS`): ``isolated`` (1: the faulted sensor's bit is set at or after the fault's start
and no other bit is; NaN without a single faulted sensor), ``wrong_bits`` (the mask of the other bits
set at or after the start; every bit set, without a sensor fault), then ``rms_y<j>`` and
``rms_after_y<j>`` per tracked output j.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .campaign_loop import COLUMNS, VECTOR_COLUMNS, LoopSources, load
from .model import initial_plant_state
from .reference import MODES, STATUS_SATURATED
from .spec import FaultSignal, Scenario
from .switching import dominant_share, settled_mask

METRICS = ("rms", "rms_settled", "peak", "detected", "detection_delay", "false_alarm", "f_hat_rms", "switches",
            "saturated_share", "dominant_share", "rms_after")  # results.csv's figures: extended at the end, never reordered
INTEGER_METRICS = {"detected", "false_alarm", "switches"}
MIMO_METRICS = ("isolated", "wrong_bits")  # then rms_y<j>, rms_after_y<j> per tracked output (Job.columns)
MODE_NAMES = tuple(MODES)  # off, always, gated
MAX_SUBSTEPS = 256
_COL = {name: j for j, name in enumerate(COLUMNS)}


@dataclass(frozen=True)
class Job:
    """What a worker needs to run any run of the campaign (picklable, sent once to each worker)."""

    sources: LoopSources
    scenarios: tuple[Scenario, ...]
    modes: tuple[str, ...]
    seed: int
    T: float
    substeps: int
    settle: int
    plant: Any  # the NonlinearPlantSpec drawn from, or None for the multimodel
    x0: tuple[float, ...] | None  # the plant's initial state (None: from each scenario's x0)
    models: tuple = ()  # the partial models, for the multimodel plant's x(0) (their initial_state)
    centers: tuple = ()  # the activation centers (eq. (3)), for dominant_share (none: NaN); m-tuples (MIMO)
    u_initial: float | tuple[float, ...] = 0.0  # u(-1), the decision variable of the first sample
    window: int | None = None  # samples of rms_after (None: to the end of the run)
    sigma: tuple[float, ...] = ()  # MIMO: the dispersion per input of the activations (eq. (3) in R^m)
    tracked: tuple[int, ...] = (0,)  # the outputs with an integrator (their y_c is the reference)

    @property
    def mimo(self) -> bool:
        return self.sources.columns != COLUMNS

    @property
    def parameters(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.plant.uncertainty) if self.plant is not None else ()

    @property
    def metrics(self) -> tuple[str, ...]:
        """The figures of a row: :data:`METRICS`, and for a MIMO loop :data:`MIMO_METRICS` and the
        per-output RMS."""
        if not self.mimo:
            return METRICS
        return (*METRICS, *MIMO_METRICS, *(f"rms_y{j}" for j in self.tracked),
                *(f"rms_after_y{j}" for j in self.tracked))

    @property
    def columns(self) -> tuple[str, ...]:
        return ("run", "scenario", "mode", "seed", *self.parameters, *self.metrics)


@dataclass(frozen=True)
class Draw:
    """The random part of run ``run``: the drawn parameter values and the noise seed."""

    run: int
    values: dict[str, float]
    p: np.ndarray  # every parameter of the plant, dependents re-evaluated
    noise_seed: int


def draw(job: Job, run: int) -> Draw:
    """Run ``run``'s plant and noise seed, from ``default_rng([seed, run])`` only."""
    from .uncertainty import draw_values, parameter_values

    rng = np.random.default_rng([job.seed, run])
    if job.plant is None:
        return Draw(run, {}, np.zeros(0), int(rng.integers(2**32)))
    values = draw_values(job.plant, rng)
    p = np.array([v for _, v in parameter_values(job.plant, values)], dtype=float)
    return Draw(run, values, p, int(rng.integers(2**32)))


def signals(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_c, f, d) of a scenario: reference, sensor fault and input disturbance, k = 0..steps-1."""
    k = np.arange(sc.steps)
    dist: FaultSignal | None = getattr(sc, "disturbance", None)
    return sc.reference_signal(), sc.fault_signal(), (dist.value(k) if dist is not None else np.zeros(sc.steps))


def initial_state(job: Job, sc: Scenario) -> np.ndarray:
    if job.x0 is not None:
        return np.array(job.x0, dtype=float)
    if job.models:
        return initial_plant_state(job.models, sc.x0)
    return np.concatenate(sc.x0) if sc.x0 is not None else np.zeros(job.sources.n_states)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def after_start(sc: Scenario) -> int | None:
    """The first sample of ``rms_after``: the sensor fault's start, else the disturbance's; None without."""
    if sc.fault is not None:
        return int(sc.fault.start)
    dist = getattr(sc, "disturbance", None)
    return int(dist.start) if dist is not None else None


def column(rows: np.ndarray, columns: Sequence[str], name: str, picks: Sequence[int] | None = None) -> np.ndarray:
    """Signal ``name`` of recorded rows: the column of a SISO loop (1-D), the columns ``name_j`` of a
    MIMO one (steps x width; ``picks``: only those j)."""
    if tuple(columns) == COLUMNS:
        return rows[:, _COL[name]]
    idx = {c: i for i, c in enumerate(columns)}
    if name not in VECTOR_COLUMNS:
        return rows[:, idx[name]]
    js = picks if picks is not None else [int(c.rsplit("_", 1)[1]) for c in columns
                                           if c.rsplit("_", 1)[0] == name]
    return rows[:, [idx[f"{name}_{j}"] for j in js]]


def _onsets(on: np.ndarray) -> np.ndarray:
    return np.nonzero(on & ~np.concatenate([[False], on[:-1]]))[0]


def faulted_sensors(sc: Scenario) -> tuple[int, ...]:
    """The faults j with a non-zero magnitude (a number: fault 0)."""
    if sc.fault is None:
        return ()
    return tuple(int(j) for j in np.flatnonzero(np.atleast_1d(np.asarray(sc.fault.magnitude, dtype=float))))


def metrics(rows: np.ndarray, status: int, sc: Scenario, settled: np.ndarray, centers: Sequence = (),
            u_initial: float | Sequence[float] = 0.0, window: int | None = None, columns: Sequence[str] = COLUMNS,
            tracked: Sequence[int] = (0,), sigma: Sequence[float] = ()) -> dict[str, float]:
    """The figures of one run from its recorded signals (see the module docstring); ``centers`` and
    ``u_initial`` name the dominant model of each sample (without centers, dominant_share is NaN);
    ``window``: the samples of rms_after; ``columns``, ``tracked`` and ``sigma`` those of a MIMO loop."""
    mimo = tuple(columns) != COLUMNS
    y_ref, y = column(rows, columns, "y_ref", tracked), column(rows, columns, "y_true", tracked)
    mask = rows[:, list(columns).index("detected")]
    sensor = sc.fault is not None
    faulted = faulted_sensors(sc)
    any_bit = np.nan_to_num(mask) > 0.5
    mine = ((np.nan_to_num(mask).astype(np.int64) >> faulted[0]) & 1) == 1 if (mimo and len(faulted) == 1) else any_bit
    onsets = _onsets(any_bit)
    k0 = sc.fault.start if sensor else 0
    after = _onsets(mine)
    after = after[after >= k0] if sensor else after
    err = y - y_ref
    if status:
        head = {"rms": math.nan, "rms_settled": math.nan, "peak": math.nan}
    else:
        s = err[settled]
        head = {"rms": _rms(err), "rms_settled": _rms(s), "peak": float(np.max(np.abs(s))) if len(s) else math.nan}
    fe = (column(rows, columns, "f_hat") - column(rows, columns, "f"))[k0:]
    active = column(rows, columns, "active")
    sat = (column(rows, columns, "status").astype(np.int64) & STATUS_SATURATED) != 0
    a = after_start(sc)
    span = slice(a, len(err) if window is None else (a or 0) + window)
    rms_after = math.nan if (status or a is None) else _rms(err[span])
    extra: dict[str, float] = {}
    if mimo:
        bits = np.nan_to_num(mask).astype(np.int64)[k0:]
        seen = int(np.bitwise_or.reduce(bits)) if len(bits) else 0
        others = seen & ~sum(1 << j for j in faulted) if sensor else seen
        extra = {"isolated": (int(bool(seen >> faulted[0] & 1) and others == 0) if len(faulted) == 1 else math.nan),
                 "wrong_bits": int(others)}
        for i, j in enumerate(tracked):
            extra[f"rms_y{j}"] = math.nan if status else _rms(err[:, i])
        for i, j in enumerate(tracked):
            extra[f"rms_after_y{j}"] = math.nan if (status or a is None) else _rms(err[span, i])
    return {**head,
            "detected": int(len(after) > 0),
            "detection_delay": float(after[0] - k0) if (sensor and len(after)) else math.nan,
            "false_alarm": int(np.sum(onsets < k0)) if sensor else int(len(onsets)),
            "f_hat_rms": _rms(fe) if np.all(np.isfinite(fe)) else math.nan,
            "switches": int(np.count_nonzero(np.diff(active))),
            "saturated_share": float(np.mean(sat)),
            "dominant_share": _dominant_share(column(rows, columns, "active"), column(rows, columns, "u"), settled,
                                              centers, u_initial, sigma),
            "rms_after": rms_after, **extra}


def _dominant_share(active: np.ndarray, u: np.ndarray, settled: np.ndarray, centers: Sequence,
                    u_initial: float | Sequence[float], sigma: Sequence[float] = ()) -> float:
    if not len(centers) or not np.all(np.isfinite(u)):
        return math.nan
    if np.ndim(u) == 1:
        return dominant_share(active, u, float(u_initial), np.asarray(centers, dtype=float), settled)  # type: ignore[arg-type]
    return dominant_share_mimo(active, u, u_initial, centers, sigma, settled)


def dominant_share_mimo(active: np.ndarray, u: np.ndarray, u_initial, centers, sigma, settled: np.ndarray) -> float:
    """:func:`mmdesign.switching.dominant_share` with u(k-1) in R^m: the dominant model is argmax mu,
    the nearest center in the distance scaled by sigma (eq. (3) in R^m); NaN without a settled sample."""
    if not np.any(settled):
        return math.nan
    u = np.asarray(u, dtype=float)
    u_prev = np.vstack([np.broadcast_to(np.asarray(u_initial, dtype=float), (u.shape[1],))[None, :], u[:-1]])
    c, sg = np.asarray(centers, dtype=float), np.asarray(sigma, dtype=float)
    dom = np.argmin(np.sum(((u_prev[:, None, :] - c[None, :, :]) / sg[None, None, :]) ** 2, axis=2), axis=1)
    return float(np.mean(np.asarray(active)[settled] == dom[settled]))


def settled_samples(y_ref: np.ndarray, settle: int) -> np.ndarray:
    """:func:`mmdesign.switching.settled_mask` of a reference; of every tracked reference at once (all
    settled) when ``y_ref`` is steps x p_t."""
    if np.ndim(y_ref) == 1:
        return settled_mask(y_ref, settle)
    return np.all([settled_mask(y_ref[:, j], settle) for j in range(y_ref.shape[1])], axis=0)


def mimo_signals(job: Job, sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y_c, f, d) of a MIMO loop: y_c steps x p (NaN where an output is not tracked), f steps x q, d steps x m."""
    ny, nu, nf = job.sources.sizes
    y_c, f, dist = signals(sc)
    full = np.full((sc.steps, ny), np.nan)
    full[:, list(job.tracked)] = np.asarray(y_c, dtype=float).reshape(sc.steps, -1)
    return (full, np.broadcast_to(np.asarray(f, dtype=float).reshape(sc.steps, -1), (sc.steps, nf)),
            np.broadcast_to(np.asarray(dist, dtype=float).reshape(sc.steps, -1), (sc.steps, nu)))


def run_one(job: Job, dr: Draw, si: int, mode: str) -> tuple[np.ndarray, int]:
    """The recorded signals of one run, scenario and mode (the compiled loop)."""
    sc = job.scenarios[si]
    if job.mimo:
        y_ref, f, dist = mimo_signals(job, sc)
        noise = sc.noise_std * np.random.default_rng(dr.noise_seed).standard_normal((sc.steps, job.sources.sizes[0]))
        return load(job.sources).run(dr.p, initial_state(job, sc), job.substeps, job.T, y_ref, f, noise, dist,
                                     MODES[mode])
    y_ref, f, dist = signals(sc)
    noise = sc.noise_std * np.random.default_rng(dr.noise_seed).standard_normal(sc.steps)
    return load(job.sources).run(dr.p, initial_state(job, sc), job.substeps, job.T, y_ref, f, noise, dist,
                                 MODES[mode])


def run_chunk(job: Job, first: int, stop: int) -> list[tuple]:
    """The rows of runs first..stop-1: every scenario and mode, in (run, scenario, mode) order."""
    out = []
    masks = [settled_samples(sc.reference_signal(), job.settle) for sc in job.scenarios]
    for run in range(first, stop):
        dr = draw(job, run)
        for si, sc in enumerate(job.scenarios):
            for mode in job.modes:
                rows, status = run_one(job, dr, si, mode)
                m = metrics(rows, status, sc, masks[si], job.centers, job.u_initial, job.window,
                            job.sources.columns, job.tracked, job.sigma)
                out.append((run, sc.name, mode, dr.noise_seed, *(dr.values[k] for k in job.parameters),
                            *(m[k] for k in job.metrics)))
    return out


def chunks(runs: int, size: int) -> list[tuple[int, int]]:
    return [(a, min(a + size, runs)) for a in range(0, runs, size)]


# --------------------------------------------------------------------------- execution


def execute(job: Job, runs: int, *, chunk: int = 0, workers: int | None = None, scheduler: str | None = None,
            progress: Callable[[int, int], None] | None = None,
            ready: Callable[[], None] | None = None) -> list[tuple]:
    """Every row of the campaign, in (run, scenario, mode) order.

    Neither ``workers`` nor ``scheduler``: in this process. ``workers``: a Dask ``LocalCluster`` of that
    many single-threaded worker processes, closed at the end. ``scheduler``: the Dask cluster at that
    address. A task is a chunk of runs; a chunk whose worker is lost is run again by Dask, and each
    chunk's rows are kept once, by its index. ``progress(done_runs, runs)`` is called as chunks finish.
    ``ready()`` is called once the engine can take runs: at once in this process; on Dask, when the
    workers are up and each has loaded the compiled loop, so that the time from ``ready`` to the return
    is the time of the runs alone (the cluster's start is a fixed cost, not the engine's throughput).
    """
    size = chunk or default_chunk(runs, workers or (2 if scheduler else 1))
    parts = chunks(runs, size)
    got: dict[int, list[tuple]] = {}
    done = 0

    def keep(i: int, rows: list[tuple]) -> None:
        nonlocal done
        if i in got:
            return  # a chunk recomputed after its result arrived: its rows are already kept
        got[i] = rows
        done += parts[i][1] - parts[i][0]
        if progress:
            progress(done, runs)

    if workers is None and scheduler is None:
        if ready:
            ready()
        for i, (a, b) in enumerate(parts):
            keep(i, run_chunk(job, a, b))
    else:
        _execute_dask(job, parts, keep, workers, scheduler, ready)
    missing = [i for i in range(len(parts)) if i not in got]
    if missing:
        raise RuntimeError(f"campaign chunks {missing} returned no rows")
    return [row for i in range(len(parts)) for row in got[i]]


def default_chunk(runs: int, workers: int) -> int:
    """About 8 chunks per worker (load balance, bounded re-run after a loss), 1..200 runs each."""
    return max(1, min(200, math.ceil(runs / (8 * max(1, workers)))))


def _warm(sources: LoopSources) -> None:
    """On a worker: compile (once per machine) and load the closed loop before the first chunk."""
    load(sources)


def _execute_dask(job: Job, parts: Sequence[tuple[int, int]], keep: Callable[[int, list], None],
                  workers: int | None, scheduler: str | None, ready: Callable[[], None] | None) -> None:
    import contextlib

    from dask.distributed import Client, LocalCluster, as_completed

    with contextlib.ExitStack() as stack:
        if scheduler:
            client = stack.enter_context(Client(scheduler, timeout="30s"))
        else:
            # no dashboard, and the scheduler's HTTP routes on a free local port: with dashboard_address=None
            # alone they still try port 8787 and warn when it is taken (dask/distributed issue 8136)
            cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                       dashboard_address=None, host="127.0.0.1",
                                                       scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}))
            client = stack.enter_context(Client(cluster))
            client.wait_for_workers(workers, timeout="120s")
        client.run(_warm, job.sources)
        job_f = client.scatter(job, broadcast=True, hash=False)
        if ready:
            ready()
        token = f"{job.sources.key}-{job.seed}-{len(parts)}-{id(job):x}"
        futures = {client.submit(run_chunk, job_f, a, b, key=f"mmdesign-chunk-{token}-{i}"): i
                   for i, (a, b) in enumerate(parts)}
        for fut, rows in as_completed(list(futures), with_results=True):
            keep(futures[fut], rows)
            fut.release()


# --------------------------------------------------------------------------- plant step count


def check_substeps(job: Job, tolerance: float, runs: Iterable[int] = (0, 1, 2)) -> tuple[int, float]:
    """The fewest RK4 steps per sample (1, 2, 4, ...) whose plant output stays within ``tolerance`` of
    CVODES (abstol = reltol = 1e-12) on the first scenario, in mode ``always``, for the nominal plant and
    the plants of ``runs``: (steps, the largest difference seen). Both integrate the same input sequence,
    the one the compiled loop applied. Raises ``ValueError`` beyond :data:`MAX_SUBSTEPS`."""
    from .plant import IntegratorSpec, NonlinearPlant
    from .uncertainty import with_parameters

    if job.plant is None:
        return 1, 0.0
    sc = job.scenarios[0]
    nominal = Draw(-1, {}, np.array([v for _, v in job.plant.parameters]), 0)
    cases = [nominal] + [draw(job, r) for r in runs]
    _, _, dist = mimo_signals(job, sc) if job.mimo else signals(sc)
    cols = job.sources.columns
    reference = []
    M = 1
    while True:
        trial = dataclasses.replace(job, substeps=M)
        worst = 0.0
        for i, dr in enumerate(cases):
            rows, status = run_one(trial, dataclasses.replace(dr, noise_seed=0), 0, "always")
            if status:
                worst = math.inf
                break
            if len(reference) <= i:  # CVODES under the input sequence of the first trial's loop
                u = column(rows, cols, "u") + dist
                spec = with_parameters(job.plant, dr.values) if dr.values else job.plant
                spec = dataclasses.replace(spec, integrator=IntegratorSpec("cvodes", abstol=1e-12, reltol=1e-12))
                reference.append((u, NonlinearPlant(spec, job.T)))
            u, plant = reference[i]
            _, y_cv = plant.simulate(u, np.array(job.x0))
            rows_u = column(rows, cols, "u") + dist
            if not np.array_equal(rows_u, u):  # another step count changed the loop: compare the same inputs
                _, y_cv = plant.simulate(rows_u, np.array(job.x0))
            worst = max(worst, float(np.max(np.abs(column(rows, cols, "y_true") - y_cv))))
        if worst <= tolerance:
            return M, worst
        if M >= MAX_SUBSTEPS:
            raise ValueError(f"RK4 with {M} steps per sample is {worst:.3g} from CVODES, above the tolerance "
                             f"{tolerance:.3g}")
        M *= 2
