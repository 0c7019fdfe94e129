"""Input/output records for identification: the excitation of the ``plant:`` section, and CSV files."""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import Problem, SpecError
from ..plant.simulator import NonlinearPlant
from ..validate import DOCUMENT
from .settings import ExciteSpec



@dataclass(frozen=True)
class Record:
    """An input/output record sampled at T: u(k) applied over [kT, (k+1)T), y(k) measured at kT.

    The record is taken to start at rest: u(-1) = u(0), and each partial model starts at its
    steady state for u(0).
    """

    u: np.ndarray  # (N,) with one input; (N, m) for a MIMO spec
    y: np.ndarray  # (N,) with one output; (N, p) for a MIMO spec
    source: str

    @property
    def steps(self) -> int:
        return len(self.u)

    @property
    def mimo(self) -> bool:
        """The record of a MIMO spec: u and y are columns (N x m, N x p), even with m = 1 or p = 1."""
        return self.u.ndim == 2

    @property
    def m(self) -> int:
        return 1 if self.u.ndim == 1 else int(self.u.shape[1])

    @property
    def p(self) -> int:
        return 1 if self.y.ndim == 1 else int(self.y.shape[1])


def excite(plant: NonlinearPlant, settings: ExciteSpec, u_limits: tuple[Any, Any], u_initial: Any,
           centers: np.ndarray | None = None, sigma: np.ndarray | None = None) -> Record:
    """A seeded multi-level step record of ``plant``.

    The input is held at ``u_initial`` for the first ``hold[0]`` samples (so that the record
    starts at rest, as the plant's initial state is), then at levels drawn in strata: each
    round visits every one of ``m`` equal bins of the level range once, in a random order, at
    a uniform position in the bin (m = 6), so that the whole range is covered evenly. Each
    level is held for a uniform integer number of samples in ``hold``. Gaussian noise of
    ``noise_std`` is added to the output. The same seed gives the same record.

    A MIMO plant (m inputs, p outputs; ``centers`` Nm x m and ``sigma`` m, the activation's) is excited
    around its operating points: the bins are those of the path through the centers (the polyline
    c_0 -> c_1 -> ..., by length, run on past the first and the last center by |sigma| so that they are
    inside it), each level a uniform point of its bin plus, input by input, a uniform deviation in
    [-sigma_l, sigma_l], clipped to ``levels`` (else the controller's limits): the inputs
    move together along the operating points and independently about them, and stay where the local
    models are meant to hold (an excitation of the whole box of inputs visits corners no center
    describes). The noise is p independent series.
    """
    rng = np.random.default_rng(settings.seed)
    lo, hi = settings.levels or u_limits
    if plant.spec.is_siso:
        uu = _levels(rng, settings, float(lo), float(hi), float(u_initial))
        _, y = plant.simulate(uu)
        y = y + settings.noise_std * rng.standard_normal(len(y))
        shown = f"levels in [{lo:g}, {hi:g}]"
    else:
        assert centers is not None and sigma is not None
        m = plant.n_inputs
        lo_v, hi_v, u0_v, s_v = (np.broadcast_to(np.asarray(v, dtype=float).ravel(), (m,))
                                 for v in (lo, hi, u_initial, sigma))
        uu = _path_levels(rng, settings, np.asarray(centers, dtype=float).reshape(-1, m), s_v, lo_v, hi_v, u0_v)
        _, y = plant.simulate(uu)
        y = np.asarray(y, dtype=float).reshape(len(uu), -1)
        y = y + settings.noise_std * rng.standard_normal(y.shape)
        shown = (f"{m} input{'s' if m > 1 else ''} about the path through the centers, +-sigma each, within "
                 + ", ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo_v, hi_v)))
    return Record(uu, y, f"excitation of the plant (seed {settings.seed}, {settings.steps} samples, "
                         f"{shown}, holds of {settings.hold[0]}-{settings.hold[1]} samples, "
                         f"noise {settings.noise_std:g})")


def _path_levels(rng: np.random.Generator, settings: ExciteSpec, centers: np.ndarray, sigma: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray, u_initial: np.ndarray) -> np.ndarray:
    """The MIMO levels of :func:`excite`: N x m."""
    bins = 6
    if len(centers) > 1:  # the path runs on past the first and the last center by one sigma each
        first = centers[0] - centers[1]
        last = centers[-1] - centers[-2]
        reach = float(np.linalg.norm(sigma))
        centers = np.vstack([centers[0] + first / max(np.linalg.norm(first), 1e-300) * reach, centers,
                             centers[-1] + last / max(np.linalg.norm(last), 1e-300) * reach])
    seg = np.linalg.norm(np.diff(centers, axis=0), axis=1)
    ends = np.concatenate([[0.0], np.cumsum(seg)])
    u = [u_initial.copy()] * settings.hold[0]
    while len(u) < settings.steps:
        for b in rng.permutation(bins):
            s = (b + rng.uniform()) / bins * ends[-1]
            i = min(int(np.searchsorted(ends, s, side="right")) - 1, len(seg) - 1) if len(seg) else 0
            base = centers[i] + ((s - ends[i]) / seg[i] * (centers[i + 1] - centers[i]) if len(seg) and seg[i] > 0
                                 else 0.0)
            level = np.clip(base + sigma * rng.uniform(-1.0, 1.0, size=len(sigma)), lo, hi)
            u += [level] * int(rng.integers(settings.hold[0], settings.hold[1] + 1))
    return np.array(u[: settings.steps])


def _levels(rng: np.random.Generator, settings: ExciteSpec, lo: float, hi: float, u_initial: float) -> np.ndarray:
    """One input's multi-level sequence (see :func:`excite`)."""
    bins = 6
    u = [float(u_initial)] * settings.hold[0]
    while len(u) < settings.steps:
        for b in rng.permutation(bins):
            level = lo + (b + rng.uniform()) / bins * (hi - lo)
            u += [float(level)] * int(rng.integers(settings.hold[0], settings.hold[1] + 1))
    return np.array(u[: settings.steps])


RECORD_COLUMNS = ("k", "t", "u", "y")


def record_columns(m: int | None = None, p: int | None = None) -> tuple[str, ...]:
    """The CSV header: ``k,t,u,y`` (SISO, ``m`` None), or ``k,t,u_0..u_{m-1},y_0..y_{p-1}`` for a MIMO spec
    (the ``u_j`` of the closed-loop CSV of ``simulate``)."""
    if m is None:
        return RECORD_COLUMNS
    return ("k", "t", *(f"u_{l}" for l in range(m)), *(f"y_{j}" for j in range(p or 1)))


def write_record(record: Record, path: Path, T: float, comments: Sequence[str] = ()) -> None:
    """CSV: ``# `` comment lines, then the header (:func:`record_columns`) and one row per sample (exact doubles)."""
    with open(path, "w", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh, lineterminator="\n")
        if record.mimo:
            w.writerow(record_columns(record.m, record.p))
            for k, (u, y) in enumerate(zip(record.u, record.y)):
                w.writerow([k, repr(k * T), *(repr(float(v)) for v in u), *(repr(float(v)) for v in y)])
            return
        w.writerow(RECORD_COLUMNS)
        for k, (u, y) in enumerate(zip(record.u, record.y)):
            w.writerow([k, repr(k * T), repr(float(u)), repr(float(y))])


def read_record(path: str | Path, T: float, m: int | None = None, p: int | None = None) -> Record:
    """Read a CSV record: ``#`` comment lines, a header naming at least ``u`` and ``y``
    (optionally ``k`` and/or ``t``, in s), one row per sample. Every problem is a located
    :class:`SpecError` (exit status 2).

    For a MIMO spec (``m`` inputs, ``p`` outputs given) the header names ``u_0`` .. ``u_{m-1}`` and
    ``y_0`` .. ``y_{p-1}`` instead (:func:`record_columns`), and no other ``u_*`` or ``y_*`` column: a
    record of another shape is one problem at the header.
    """
    file = str(path)
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(file, [Problem(DOCUMENT, f"cannot be read ({getattr(exc, 'strerror', None) or exc})",
                                       "a readable CSV file", 1, 1)]) from None
    problems: list[Problem] = []
    rows: list[tuple[int, list[str]]] = []
    for ln, line in enumerate(text.splitlines(), 1):
        if line.strip() and not line.lstrip().startswith("#"):
            rows.append((ln, next(csv.reader([line]))))
    if not rows:
        raise SpecError(file, [Problem(DOCUMENT, "has no header and no data", "a header 'k,t,u,y' and rows", 1, 1)])
    hl, header = rows[0]
    header = [h.strip() for h in header]
    if m is None:
        wanted = ("u", "y")
        missing = [c for c in wanted if c not in header]
        if missing:
            raise SpecError(file, [Problem("<header>", f"has no column {', '.join(repr(m) for m in missing)}",
                                           "a header naming the columns u and y (and optionally k, t)", hl, 1)])
    else:
        wanted = record_columns(m, p)[2:]
        what = (f"a header naming the columns {', '.join(wanted)} (the spec's m = {m} inputs and p = {p} "
                "outputs; optionally k, t)")
        missing = [c for c in wanted if c not in header]
        extra = [h for h in header if h not in wanted and re.fullmatch(r"[uy](_[0-9]+)?", h)]
        if missing or extra:
            said = (f"has no column {', '.join(repr(c) for c in missing)}" if missing else "") + \
                   ("; " if missing and extra else "") + \
                   (f"has column {', '.join(repr(c) for c in extra)} beyond the spec's shape" if extra else "")
            raise SpecError(file, [Problem("<header>", said, what, hl, 1)])
    cols = {name: header.index(name) for name in ("k", "t", *wanted) if name in header}
    data: dict[str, list[float]] = {name: [] for name in cols}
    for ln, row in rows[1:]:
        if len(row) != len(header):
            problems.append(Problem("<row>", f"has {len(row)} fields where the header has {len(header)}",
                                    f"{len(header)} comma-separated fields", ln, 1))
            continue
        for name, j in cols.items():
            try:
                v = float(row[j])
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                problems.append(Problem(name, f"'{row[j].strip()[:30]}' is not a finite number", "a finite number",
                                        ln, 1 + sum(len(f) + 1 for f in row[:j])))
            data[name].append(v)
        if len(problems) > 20:
            break
    n = len(rows) - 1
    if not problems and n < 20:
        problems.append(Problem(DOCUMENT, f"has {n} samples", "at least 20 samples", hl, 1))
    if not problems and "k" in data and any(k != i for i, k in enumerate(data["k"])):
        i = next(i for i, k in enumerate(data["k"]) if k != i)
        problems.append(Problem("k", f"is {data['k'][i]:g} at row {i}", f"consecutive samples k = 0, 1, ... ({i})",
                                rows[1 + i][0], 1))
    if not problems and "t" in data:
        t = np.array(data["t"])
        bad = np.flatnonzero(np.abs(np.diff(t) - T) > 1e-6 * T)
        if bad.size:
            i = int(bad[0]) + 1
            problems.append(Problem("t", f"steps by {t[i] - t[i - 1]:g} s at row {i}",
                                    f"uniform sampling at the spec's T = {T:g} s", rows[1 + i][0], 1))
    if problems:
        raise SpecError(file, problems)
    if m is None:
        return Record(np.array(data["u"]), np.array(data["y"]), f"{file} ({n} samples)")
    return Record(np.column_stack([data[f"u_{l}"] for l in range(m)]),
                  np.column_stack([data[f"y_{j}"] for j in range(p or 1)]), f"{file} ({n} samples)")
