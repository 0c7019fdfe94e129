"""Stage 1: YAML text -> validated, typed :class:`Spec`.

Every problem is collected with its YAML position and reported together, in the
form ``FILE:LINE:COL: <field path>: <what is wrong>, expected <what>``. The keys
and their meanings are documented in ``docs/spec.md``.
"""
from __future__ import annotations

import difflib
import hashlib
import keyword
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import Problem, SpecError
from .yamlpos import Located, YamlSyntaxError, load_located

# Documented size limits (docs/spec.md). Beyond them the LMI design is slow and
# the generated tables large; they are refused rather than attempted.
MAX_MODELS = 16
MAX_ORDER = 8
MAX_STEPS = 1_000_000
MAX_NAME = 31

C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int "
    "long register restrict return short signed sizeof static struct switch typedef union unsigned void "
    "volatile while _Bool _Complex _Imaginary main".split()
)
FAULT_SHAPES = ("step", "ramp", "sine", "intermittent")
COMPENSATION_MODES = ("always", "off")


@dataclass(frozen=True)
class PartialModel:
    """One partial model (A_i, B_i, C_i) of eq. (1): x(k+1) = A x(k) + B u(k), y_i = C x."""

    A: np.ndarray
    B: np.ndarray  # column, shape (n_i,)
    C: np.ndarray  # row, shape (n_i,)

    @property
    def n(self) -> int:
        return int(self.A.shape[0])


@dataclass(frozen=True)
class Activation:
    """Normalized Gaussian activations of eq. (3) in the decision variable nu = u(k-1)."""

    variable: str
    centers: tuple[float, ...]
    sigma: float


@dataclass(frozen=True)
class ObserverSpec:
    """UIMO synthesis: decay rate alpha of Theorem 1 (None means 'max', by bisection)."""

    decay_rate: float | None
    synthesis: str = "lmi"


@dataclass(frozen=True)
class ControllerSpec:
    """LQ weights of the augmented pairs (A_ai, B_ai), eq. (5), and actuator limits."""

    Q: tuple[np.ndarray, ...]  # one (n_i+1)x(n_i+1) weight per partial model
    R: float
    u_min: float
    u_max: float
    u_initial: float


@dataclass(frozen=True)
class SupervisorSpec:
    """Tuning of the switching criterion J_i of eq. (50)."""

    zeta: float
    beta: float
    delta: float


@dataclass(frozen=True)
class FaultSignal:
    """A sensor fault f(k), zero before ``start`` and from ``stop`` on."""

    shape: str
    start: int
    magnitude: float
    stop: int | None = None
    duration: int = 1  # ramp: samples to reach the magnitude
    period: float = 100.0  # sine and intermittent: samples
    duty: float = 0.5  # intermittent: fraction of the period that the fault is on

    def value(self, k: np.ndarray) -> np.ndarray:
        """f(k) for an array of samples k."""
        k = np.asarray(k, dtype=float)
        t = k - self.start
        if self.shape == "step":
            f = np.full_like(t, self.magnitude)
        elif self.shape == "ramp":
            f = self.magnitude * np.clip((t + 1.0) / self.duration, 0.0, 1.0)
        elif self.shape == "sine":
            f = self.magnitude * np.sin(2.0 * np.pi * t / self.period)
        else:  # intermittent
            f = np.where(np.mod(t, self.period) < self.duty * self.period, self.magnitude, 0.0)
        on = (k >= self.start) & ((k < self.stop) if self.stop is not None else True)
        return np.where(on, f, 0.0)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run: reference, fault, measurement noise and initial states."""

    name: str
    steps: int
    reference: tuple[tuple[int, float], ...]
    fault: FaultSignal | None
    noise_std: float
    seed: int
    x0: tuple[np.ndarray, ...] | None

    def reference_signal(self) -> np.ndarray:
        """y_c(k), k = 0..steps-1: piecewise constant from the [k_start, y_c] list."""
        y = np.empty(self.steps)
        for (k0, value), nxt in zip(self.reference, list(self.reference[1:]) + [(self.steps, 0.0)]):
            y[k0 : nxt[0]] = value
        return y

    def fault_signal(self) -> np.ndarray:
        """f(k), k = 0..steps-1."""
        k = np.arange(self.steps)
        return self.fault.value(k) if self.fault else np.zeros(self.steps)

    def noise_signal(self) -> np.ndarray:
        """White Gaussian measurement noise, reproducible from ``seed``."""
        rng = np.random.default_rng(self.seed)
        return self.noise_std * rng.standard_normal(self.steps)


@dataclass(frozen=True)
class Spec:
    """A validated spec. ``source`` is the file it came from, ``sha256`` its hash."""

    name: str
    sampling_time: float
    partial_models: tuple[PartialModel, ...]
    activation: Activation
    F: float
    observer: ObserverSpec
    controller: ControllerSpec
    supervisor: SupervisorSpec
    scenarios: tuple[Scenario, ...]
    precision: str = "double"
    compensation: str = "always"
    source: str = "<string>"
    sha256: str = ""

    @property
    def Nm(self) -> int:
        return len(self.partial_models)

    @property
    def orders(self) -> tuple[int, ...]:
        return tuple(m.n for m in self.partial_models)

    def scenario(self, name: str) -> Scenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise KeyError(name)


# --------------------------------------------------------------------------- validation

_SCHEMA: dict[tuple[str, ...], tuple[set[str], set[str]]] = {
    # path pattern (with '*' for list items): (required keys, optional keys)
    (): ({"name", "sampling_time", "partial_models", "activation", "fault", "observer", "controller",
          "supervisor"}, {"scenarios", "precision", "compensation", "description"}),
    ("partial_models", "*"): ({"A", "B", "C"}, {"name"}),
    ("activation",): ({"variable", "centers", "sigma"}, set()),
    ("fault",): ({"F"}, set()),
    ("observer",): ({"decay_rate"}, {"synthesis"}),
    ("controller",): ({"Q", "R", "u_min", "u_max", "u_initial"}, set()),
    ("supervisor",): ({"zeta", "beta", "delta"}, set()),
    ("scenarios", "*"): ({"name", "steps", "reference"}, {"fault", "noise_std", "seed", "x0", "description"}),
    ("scenarios", "*", "fault"): ({"shape", "start", "magnitude"}, {"stop", "duration", "period", "duty"}),
}


class _Checker:
    """Collects located problems while reading values out of the YAML tree."""

    def __init__(self, doc: Located) -> None:
        self.doc = doc
        self.problems: list[Problem] = []

    def fail(self, path: tuple[Any, ...], message: str, expected: str) -> None:
        line, col = self.doc.at(path)
        self.problems.append(Problem(_dotted(path), message, expected, line, col))

    def get(self, path: tuple[Any, ...]) -> Any:
        node = self.doc.data
        for key in path:
            node = node[key]
        return node

    def keys(self, path: tuple[Any, ...], pattern: tuple[str, ...]) -> bool:
        """Check that the mapping at ``path`` has exactly the schema's keys."""
        value = self.get(path)
        if not isinstance(value, dict):
            self.fail(path, f"is {_kind(value)}", "a mapping")
            return False
        required, optional = _SCHEMA[pattern]
        allowed = required | optional
        for key in value:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                self.fail(path + (key,), f"unknown key '{key}'{hint}", "one of " + ", ".join(sorted(allowed)))
        ok = True
        for key in sorted(required - set(value)):
            self.fail(path, f"missing key '{key}'", f"'{key}' in this mapping")
            ok = False
        return ok

    def number(self, path: tuple[Any, ...], *, low: float | None = None, high: float | None = None,
               low_open: bool = False, high_open: bool = False, what: str = "a number") -> float | None:
        value = self.get(path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(path, f"is {_kind(value)}", what)
            return None
        x = float(value)
        if not math.isfinite(x):
            self.fail(path, f"is {x}", f"a finite number")
            return None
        if low is not None and (x < low or (low_open and x == low)):
            self.fail(path, f"is {x:g}", what)
            return None
        if high is not None and (x > high or (high_open and x == high)):
            self.fail(path, f"is {x:g}", what)
            return None
        return x

    def integer(self, path: tuple[Any, ...], *, low: int, high: int, what: str) -> int | None:
        value = self.get(path)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"is {_kind(value)}", what)
            return None
        if not low <= value <= high:
            self.fail(path, f"is {value}", what)
            return None
        return int(value)

    def matrix(self, path: tuple[Any, ...], what: str) -> np.ndarray | None:
        """A matrix as a list of equal-length rows of finite numbers (a scalar is 1x1)."""
        value = self.get(path)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [[value]]
        if not isinstance(value, list) or not value:
            self.fail(path, f"is {_kind(value)}", what)
            return None
        rows = [r if isinstance(r, list) else [r] for r in value]
        width = len(rows[0])
        ok = width > 0
        for i, row in enumerate(rows):
            if len(row) != width:
                self.fail(path + (i,), f"has {len(row)} entries where row 0 has {width} (ragged matrix)", what)
                return None
            for j, x in enumerate(row):
                p = path + (i, j) if isinstance(value[i], list) else path + (i,)
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                    self.fail(p, f"is {_kind(x)}", "a finite number")
                    ok = False
        if not ok:
            if width == 0:
                self.fail(path, "is an empty matrix", what)
            return None
        return np.array(rows, dtype=float)


def _kind(value: Any) -> str:
    if value is None:
        return "empty (null)"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ('{value[:40]}')"
    if isinstance(value, (int, float)):
        return f"the number {value}"
    if isinstance(value, list):
        return f"a list of {len(value)} entries"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


def _dotted(path: tuple[Any, ...]) -> str:
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file. Raises :class:`SpecError` with every problem found."""
    path = Path(path)
    file = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SpecError(file, [Problem("", f"cannot be read ({exc.strerror})", "a readable YAML file", 1, 1)])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(file, [Problem("", "is not UTF-8 text", "a UTF-8 YAML file", 1, 1)])
    return parse_spec(text, file, hashlib.sha256(raw).hexdigest())


def parse_spec(text: str, file: str = "<string>", sha256: str = "") -> Spec:
    """Validate a spec given as YAML text (see :func:`load_spec`)."""
    if not sha256:
        sha256 = hashlib.sha256(text.encode()).hexdigest()
    try:
        doc = load_located(text)
    except YamlSyntaxError as exc:
        raise SpecError(file, [Problem("", f"YAML syntax error: {exc.message}", "valid YAML", exc.line, exc.col)])
    if doc.data is None:
        raise SpecError(file, [Problem("", "the file is empty", "a YAML mapping with the spec's keys", 1, 1)])
    ck = _Checker(doc)
    for dup_path, (line, col) in doc.duplicates:
        ck.problems.append(Problem(_dotted(dup_path), "duplicate key", "each key once", line, col))
    if not isinstance(doc.data, dict):
        ck.fail((), f"the top level is {_kind(doc.data)}", "a mapping with the spec's keys")
        raise SpecError(file, ck.problems)
    spec = _read_spec(ck, file, sha256)
    if ck.problems or spec is None:
        raise SpecError(file, sorted(ck.problems, key=lambda p: (p.line, p.col)))
    return spec


def _read_spec(ck: _Checker, file: str, sha256: str) -> Spec | None:
    ck.keys((), ())
    d = ck.doc.data
    name = _read_name(ck) if "name" in d else None
    T = ck.number(("sampling_time",), low=0.0, low_open=True, what="a sampling time T > 0") \
        if "sampling_time" in d else None
    precision = _read_choice(ck, ("precision",), ("double", "float"), "double")
    compensation = _read_choice(ck, ("compensation",), COMPENSATION_MODES, "always")
    models = _read_models(ck) if "partial_models" in d else None
    activation = _read_activation(ck, models) if "activation" in d and ck.keys(("activation",), ("activation",)) \
        else None
    F = None
    if "fault" in d and ck.keys(("fault",), ("fault",)):
        F = ck.number(("fault", "F"), what="a finite number")
        if F is not None and F == 0.0:
            ck.fail(("fault", "F"), "is 0, which violates the rank condition (31)", "a nonzero F")
            F = None
    observer = _read_observer(ck) if "observer" in d and ck.keys(("observer",), ("observer",)) else None
    controller = _read_controller(ck, models) if "controller" in d and ck.keys(("controller",), ("controller",)) \
        else None
    supervisor = None
    if "supervisor" in d and ck.keys(("supervisor",), ("supervisor",)):
        vals = [ck.number(("supervisor", k), low=0.0, low_open=True, what=f"{k} > 0")
                for k in ("zeta", "beta", "delta")]
        supervisor = SupervisorSpec(*vals) if None not in vals else None  # type: ignore[arg-type]
    scenarios = _read_scenarios(ck, models) if "scenarios" in d else ()
    if models is not None and controller is not None:
        _check_stabilisable(ck, models, T)
    parts = (name, T, models, activation, F, observer, controller, supervisor, scenarios)
    if any(p is None for p in parts):
        return None
    return Spec(name, T, models, activation, F, observer, controller, supervisor, scenarios,  # type: ignore[arg-type]
                precision=precision or "double", compensation=compensation or "always", source=file, sha256=sha256)


def _read_name(ck: _Checker) -> str | None:
    value = ck.get(("name",))
    what = f"a C identifier of at most {MAX_NAME} characters that is not a C keyword"
    if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", value):
        ck.fail(("name",), f"is {_kind(value)}, not a C identifier", what)
        return None
    if value in C_KEYWORDS or keyword.iskeyword(value) or len(value) > MAX_NAME:
        ck.fail(("name",), f"'{value}' is a reserved word or too long", what)
        return None
    return value


def _read_choice(ck: _Checker, path: tuple[str, ...], choices: tuple[str, ...], default: str) -> str | None:
    if path[0] not in ck.doc.data:
        return default
    value = ck.get(path)
    if value not in choices:
        ck.fail(path, f"is {_kind(value)}", " or ".join(choices))
        return None
    return str(value)


def _read_models(ck: _Checker) -> tuple[PartialModel, ...] | None:
    value = ck.get(("partial_models",))
    what = f"a list of 1 to {MAX_MODELS} partial models"
    if not isinstance(value, list) or not value:
        ck.fail(("partial_models",), f"is {_kind(value)}", what)
        return None
    if len(value) > MAX_MODELS:
        ck.fail(("partial_models",), f"has {len(value)} partial models, beyond the limit", what)
        return None
    models: list[PartialModel] = []
    for i in range(len(value)):
        p = ("partial_models", i)
        if not ck.keys(p, ("partial_models", "*")):
            continue
        A = ck.matrix(p + ("A",), "a square matrix A_i (list of rows)")
        B = ck.matrix(p + ("B",), "a column B_i with one row per state (SISO: one input)")
        C = ck.matrix(p + ("C",), "a row C_i with one entry per state (SISO: one output)")
        if A is None or B is None or C is None:
            continue
        n = A.shape[0]
        ok = True
        if A.shape[0] != A.shape[1]:
            ck.fail(p + ("A",), f"is {A.shape[0]}x{A.shape[1]}, not square", "a square matrix A_i")
            ok = False
        elif n > MAX_ORDER:
            ck.fail(p + ("A",), f"has order {n}, beyond the limit", f"at most {MAX_ORDER} states per partial model")
            ok = False
        if B.shape == (1, n) and n > 1:
            B = B.T  # a row written for a column
        if B.shape[1] != 1:
            ck.fail(p + ("B",), f"has {B.shape[1]} input columns", "one input column (the method is SISO)")
            ok = False
        elif B.shape[0] != n:
            ck.fail(p + ("B",), f"has {B.shape[0]} rows where A has {n}", f"{n} rows")
            ok = False
        if C.shape[0] != 1 and C.shape[1] == 1 and C.shape[0] == n and n > 1:
            ck.fail(p + ("C",), f"is a column of {n} entries", f"a row [c_1, ..., c_{n}] (one output)")
            ok = False
        elif C.shape[0] != 1:
            ck.fail(p + ("C",), f"has {C.shape[0]} output rows", "one output row (the method is SISO)")
            ok = False
        elif C.shape[1] != n:
            ck.fail(p + ("C",), f"has {C.shape[1]} columns where A has {n}", f"{n} columns")
            ok = False
        if ok:
            models.append(PartialModel(A, B[:, 0].copy(), C[0].copy()))
    return tuple(models) if len(models) == len(value) else None


def _read_activation(ck: _Checker, models: tuple[PartialModel, ...] | None) -> Activation | None:
    var = ck.get(("activation", "variable"))
    ok = True
    if var != "u":
        ck.fail(("activation", "variable"), f"is {_kind(var)}", "'u' (the applied input u(k-1))")
        ok = False
    centers = ck.get(("activation", "centers"))
    cs: list[float] = []
    if not isinstance(centers, list) or not centers:
        ck.fail(("activation", "centers"), f"is {_kind(centers)}", "a list of centers c_i, one per partial model")
        ok = False
    else:
        for i in range(len(centers)):
            c = ck.number(("activation", "centers", i))
            ok = ok and c is not None
            if c is not None:
                if c in cs:
                    ck.fail(("activation", "centers", i), f"duplicates center {c:g}", "distinct centers")
                    ok = False
                cs.append(c)
        if models is not None and len(centers) != len(models):
            ck.fail(("activation", "centers"), f"has {len(centers)} centers for {len(models)} partial models",
                    f"{len(models)} centers, one per partial model")
            ok = False
    sigma = ck.number(("activation", "sigma"), low=0.0, low_open=True, what="a dispersion sigma > 0")
    if not ok or sigma is None:
        return None
    return Activation("u", tuple(cs), sigma)


def _read_observer(ck: _Checker) -> ObserverSpec | None:
    value = ck.get(("observer", "decay_rate"))
    synthesis = "lmi"
    if "synthesis" in ck.get(("observer",)):
        synthesis = ck.get(("observer", "synthesis"))
        if synthesis not in ("lmi", "structured"):
            ck.fail(("observer", "synthesis"), f"is {_kind(synthesis)}", "'lmi' or 'structured'")
            return None
    if value == "max":
        return ObserverSpec(None, synthesis)
    if isinstance(value, str):
        ck.fail(("observer", "decay_rate"), f"is {_kind(value)}", "a decay rate alpha in (0, 0.5), or 'max'")
        return None
    alpha = ck.number(("observer", "decay_rate"), low=0.0, high=0.5, low_open=True, high_open=True,
                      what="a decay rate alpha in (0, 0.5), or 'max'")
    return ObserverSpec(alpha, synthesis) if alpha is not None else None


def _weight(value: Any, size: int) -> np.ndarray | None:
    """One LQ weight of size ``size`` from a scalar, a diagonal, a full matrix or {state, integral}."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return float(value) * np.eye(size)
    if isinstance(value, dict) and set(value) == {"state", "integral"}:
        q = [value["state"]] * (size - 1) + [value["integral"]]
        return _weight(q, size)
    if isinstance(value, list) and len(value) == size:
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            return np.diag(np.array(value, dtype=float))
        if all(isinstance(r, list) and len(r) == size and
               all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r) for r in value):
            return np.array(value, dtype=float)
    return None


def _psd_problem(M: np.ndarray, strict: bool) -> str | None:
    if not np.all(np.isfinite(M)):
        return "has entries that are not finite"
    if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1.0, np.abs(M).max())):
        return "is not symmetric"
    lam = float(np.linalg.eigvalsh(M).min())
    tol = 1e-12 * max(1.0, float(np.abs(M).max()))
    if (strict and lam <= tol) or (not strict and lam < -tol):
        return f"has smallest eigenvalue {lam:.3g}"
    return None


def _read_controller(ck: _Checker, models: tuple[PartialModel, ...] | None) -> ControllerSpec | None:
    base = ("controller",)
    Qs: list[np.ndarray] = []
    qv = ck.get(base + ("Q",))
    what_q = ("a weight per augmented model (size n_i+1): a number, a diagonal list, a full matrix, "
              "{state: q, integral: q}, or a list of these with one per partial model")
    if models is not None:
        shared = [_weight(qv, m.n + 1) for m in models]
        if all(q is not None for q in shared):
            Qs = shared  # type: ignore[assignment]
            paths = [base + ("Q",)] * len(models)
        elif isinstance(qv, list) and len(qv) == len(models):
            paths = [base + ("Q", i) for i in range(len(models))]
            for i, m in enumerate(models):
                q = _weight(qv[i], m.n + 1)
                if q is None:
                    ck.fail(paths[i], f"does not fit partial model {i} (n = {m.n})", what_q)
                Qs.append(q)  # type: ignore[arg-type]
        else:
            ck.fail(base + ("Q",), "does not fit every partial model", what_q)
            paths = []
        for i, (q, p) in enumerate(zip(Qs, paths)):
            if q is not None and (msg := _psd_problem(q, strict=False)):
                ck.fail(p, f"{msg} (for partial model {i})", "Q positive semidefinite")
    rv = ck.get(base + ("R",))
    if isinstance(rv, list) and len(rv) == 1:
        rv = rv[0][0] if isinstance(rv[0], list) and len(rv[0]) == 1 else rv[0]
    R = None
    if isinstance(rv, bool) or not isinstance(rv, (int, float)) or not math.isfinite(float(rv)):
        ck.fail(base + ("R",), f"is {_kind(rv)}", "R > 0 (one input: a positive number)")
    elif rv <= 0:
        ck.fail(base + ("R",), f"is {rv:g}, not positive definite", "R > 0")
    else:
        R = float(rv)
    u_min = ck.number(base + ("u_min",))
    u_max = ck.number(base + ("u_max",))
    u0 = ck.number(base + ("u_initial",))
    if u_min is not None and u_max is not None and u_min >= u_max:
        ck.fail(base + ("u_max",), f"u_max = {u_max:g} is not above u_min = {u_min:g}", "u_min < u_max")
        return None
    if u0 is not None and u_min is not None and u_max is not None and not u_min <= u0 <= u_max:
        ck.fail(base + ("u_initial",), f"is {u0:g}, outside the limits", f"u_initial in [{u_min:g}, {u_max:g}]")
        return None
    if models is None or len(Qs) != len(models) or any(q is None for q in Qs) or None in (R, u_min, u_max, u0):
        return None
    if any(_psd_problem(q, strict=False) for q in Qs):
        return None
    return ControllerSpec(tuple(Qs), R, u_min, u_max, u0)  # type: ignore[arg-type]


def augmented_pair(m: PartialModel, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_ai, B_ai) of eq. (5): the partial model with the comparator integrator (4)."""
    n = m.n
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = m.A
    A[n, :n] = -T * (m.C @ m.A)
    A[n, n] = 1.0
    B = np.concatenate([m.B, [-T * float(m.C @ m.B)]])
    return A, B


def _check_stabilisable(ck: _Checker, models: tuple[PartialModel, ...], T: float | None) -> None:
    """PBH test of (A_ai, B_ai) for the modes on or outside the unit circle."""
    if T is None:
        return
    for i, m in enumerate(models):
        A, B = augmented_pair(m, T)
        for lam in np.linalg.eigvals(A):
            if abs(lam) >= 1.0 - 1e-9:
                M = np.hstack([A - lam * np.eye(m.n + 1), B[:, None]])
                if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.abs(M).max())) < m.n + 1:
                    ck.fail(("partial_models", i),
                            f"the augmented pair (A_a{i}, B_a{i}) cannot be stabilised (mode {lam:.4g} "
                            "is not reachable; at z = 1 this means zero DC gain C_i (I - A_i)^-1 B_i = 0)",
                            "a stabilisable augmented pair")
                    break


def _read_scenarios(ck: _Checker, models: tuple[PartialModel, ...] | None) -> tuple[Scenario, ...] | None:
    value = ck.get(("scenarios",))
    if not isinstance(value, list):
        ck.fail(("scenarios",), f"is {_kind(value)}", "a list of scenarios")
        return None
    out: list[Scenario] = []
    names: set[str] = set()
    ok = True
    for i in range(len(value)):
        p = ("scenarios", i)
        if not ck.keys(p, ("scenarios", "*")):
            ok = False
            continue
        sc = ck.get(p)
        name = sc["name"]
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
            ck.fail(p + ("name",), f"is {_kind(name)}", "a scenario name of letters, digits, '_', '-', '.'")
            ok = False
        elif name in names:
            ck.fail(p + ("name",), f"duplicates scenario name '{name}'", "unique scenario names")
            ok = False
        else:
            names.add(name)
        steps = ck.integer(p + ("steps",), low=1, high=MAX_STEPS, what=f"an integer number of steps in [1, {MAX_STEPS}]")
        ref = _read_reference(ck, p + ("reference",), steps)
        fault = _read_fault(ck, p + ("fault",), steps) if "fault" in sc and sc["fault"] is not None else None
        if "fault" in sc and sc["fault"] is not None and fault is None:
            ok = False
        noise = ck.number(p + ("noise_std",), low=0.0, what="a noise standard deviation >= 0") \
            if "noise_std" in sc else 0.0
        seed = ck.integer(p + ("seed",), low=0, high=2**32 - 1, what="an integer seed >= 0") if "seed" in sc else 0
        x0 = _read_x0(ck, p + ("x0",), models) if "x0" in sc else None
        if "x0" in sc and x0 is None:
            ok = False
        if None in (steps, ref, noise, seed) or not ok:
            ok = False
            continue
        out.append(Scenario(name, steps, ref, fault, noise, seed, x0))  # type: ignore[arg-type]
    return tuple(out) if ok else None


def _read_reference(ck: _Checker, p: tuple[Any, ...], steps: int | None) -> tuple[tuple[int, float], ...] | None:
    value = ck.get(p)
    what = "a list of [k_start, y_c] pairs with increasing k_start, the first at k = 0"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [[0, value]]
    if not isinstance(value, list) or not value:
        ck.fail(p, f"is {_kind(value)}", what)
        return None
    out: list[tuple[int, float]] = []
    for j, entry in enumerate(value):
        if not (isinstance(entry, list) and len(entry) == 2):
            ck.fail(p + (j,), f"is {_kind(entry)}", "a pair [k_start, y_c]")
            return None
        k = ck.integer(p + (j, 0), low=0, high=MAX_STEPS, what="an integer sample index k_start >= 0")
        y = ck.number(p + (j, 1))
        if k is None or y is None:
            return None
        if steps is not None and k >= steps:
            ck.fail(p + (j, 0), f"k_start = {k} is outside the run of {steps} steps", f"k_start < {steps}")
            return None
        if (j == 0 and k != 0) or (out and k <= out[-1][0]):
            ck.fail(p + (j, 0), f"k_start = {k} is out of order", what)
            return None
        out.append((k, y))
    return tuple(out)


def _read_fault(ck: _Checker, p: tuple[Any, ...], steps: int | None) -> FaultSignal | None:
    if not ck.keys(p, ("scenarios", "*", "fault")):
        return None
    d = ck.get(p)
    shape = d["shape"]
    if shape not in FAULT_SHAPES:
        close = difflib.get_close_matches(str(shape), FAULT_SHAPES, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        ck.fail(p + ("shape",), f"unknown fault shape {_kind(shape)}{hint}", " | ".join(FAULT_SHAPES))
        return None
    hi = (steps - 1) if steps else MAX_STEPS
    start = ck.integer(p + ("start",), low=0, high=hi, what=f"a start sample inside the run, in [0, {hi}]")
    mag = ck.number(p + ("magnitude",))
    kw: dict[str, Any] = {}
    if "stop" in d:
        kw["stop"] = ck.integer(p + ("stop",), low=(start or 0) + 1, high=MAX_STEPS,
                                what="a stop sample after the start")
    if "duration" in d:
        kw["duration"] = ck.integer(p + ("duration",), low=1, high=MAX_STEPS, what="a ramp duration >= 1 sample")
    if "period" in d:
        kw["period"] = ck.number(p + ("period",), low=0.0, low_open=True, what="a period > 0 samples")
    if "duty" in d:
        kw["duty"] = ck.number(p + ("duty",), low=0.0, high=1.0, low_open=True, high_open=True,
                               what="a duty cycle in (0, 1)")
    if start is None or mag is None or any(v is None for v in kw.values()):
        return None
    return FaultSignal(shape, start, mag, **kw)


def _read_x0(ck: _Checker, p: tuple[Any, ...], models: tuple[PartialModel, ...] | None) -> tuple[np.ndarray, ...] | None:
    value = ck.get(p)
    if models is None:
        return None
    what = "one list of initial states per partial model, of sizes " + ", ".join(str(m.n) for m in models)
    if not isinstance(value, list) or len(value) != len(models):
        ck.fail(p, f"is {_kind(value)}", what)
        return None
    out = []
    for i, m in enumerate(models):
        row = value[i]
        if not isinstance(row, list) or len(row) != m.n:
            ck.fail(p + (i,), f"is {_kind(row)}", f"{m.n} initial states of partial model {i}")
            return None
        vals = [ck.number(p + (i, j)) for j in range(m.n)]
        if None in vals:
            return None
        out.append(np.array(vals, dtype=float))
    return tuple(out)
