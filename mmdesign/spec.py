"""Stage 1: YAML text -> validated, typed :class:`Spec`.

Every problem is collected with its YAML position and reported together, in the
form ``FILE:LINE:COL: <field path>: <what is wrong>, expected <what>``. The keys
and their meanings are documented in ``docs/spec.md``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import keyword
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DesignError, Problem, SpecError
from .identify.settings import IdentificationSpec, read_identification
# The documented size limits (docs/spec.md) and choices are the key registry's, re-exported here.
# Beyond the limits the LMI design is slow and the generated tables large; they are refused.
from .keys import (C_KEYWORDS, COMPENSATION_MODES, DEFAULT_MAX_HOLD, FAULT_SHAPES, MAX_MODELS, MAX_NAME,  # noqa: F401
                   MAX_INPUTS, MAX_OUTPUTS, MAX_ORDER, MAX_STEPS, MAX_UNIT, PRECISIONS, SHAPE_PARAMS, SYNTHESES, UNIT_KEYS, spec_key_sets,
                   spec_required_what)
from .model import OperatingPoint, PartialModel, augmented_modes, augmented_pair, pbh_unreachable
from .plant.reader import NonlinearPlantSpec, read_plant
from .validate import (DOCUMENT, MISSING, Checker, dotted, is_finite, is_number, kind, number_text, oneline,
                       plural, suggestion, to_float)
from .validate import unknown_keys  # noqa: F401  (re-exported: mmdesign.spec.unknown_keys)
from .keys import CRITERIA, CRITERION_KEYS, DEFAULT_CRITERION, DEFAULT_TRANSFER, SUPERVISOR_KEYS, TRANSFERS
from .keys import FAULT_VARIATION_DEFAULT, KIND_KEYS, MAX_HARMONICS, OBSERVER_KINDS
from .yamlpos import YamlSyntaxError, load_located


@dataclass(frozen=True)
class Activation:
    """Normalized Gaussian activations of eq. (3) in the decision variable nu = u(k-1)."""

    variable: str
    centers: tuple[float, ...] | tuple[tuple[float, ...], ...]  # numbers (m = 1), else one m-vector each
    sigma: float | tuple[float, ...]  # a number (m = 1), else one dispersion per input

    @property
    def inputs(self) -> int:
        """m, the dimension of the decision variable u(k-1)."""
        return 1 if isinstance(self.sigma, float) else len(self.sigma)

    @property
    def center_matrix(self) -> np.ndarray:
        """The centers as an Nm x m array (the MIMO code's form)."""
        return np.array(self.centers, dtype=float).reshape(len(self.centers), self.inputs)

    @property
    def sigma_vector(self) -> np.ndarray:
        """The dispersions as an m-vector."""
        return np.atleast_1d(np.array(self.sigma, dtype=float))


@dataclass(frozen=True)
class ObserverSpec:
    """UIMO synthesis: decay rate alpha of Theorem 1 (None means 'max', by bisection)."""

    decay_rate: float | None
    synthesis: str = "auto"  # 'auto': the full LMIs while fast, lmi_reduced above (design/synthesis.py)
    kind: str = "uimo"  # uimo | pimo | filtered (design/pimo.py)
    fault_variation: float = FAULT_VARIATION_DEFAULT  # filtered: sigma_w / sigma_v
    disturbance_input: tuple[np.ndarray, ...] | None = None  # filtered: B_d,i, one per partial model
    harmonics: tuple[float, ...] = ()  # pimo, filtered: periods (samples) of internal-model oscillators


@dataclass(frozen=True)
class ControllerSpec:
    """LQ weights of the augmented pairs (A_ai, B_ai), eq. (5), and actuator limits."""

    Q: tuple[np.ndarray, ...]  # one (n_i+p_t)x(n_i+p_t) weight per partial model (p_t = 1 but in MIMO specs)
    R: float | np.ndarray  # a number with one input; m x m with m > 1
    u_min: float | np.ndarray  # numbers with one input; m-vectors with m > 1 (so are u_max, u_initial, u_safe)
    u_max: float | np.ndarray
    u_initial: float | np.ndarray
    input_limit: float = 1e9  # |y_meas| or |y_ref| beyond it is an invalid input, like NaN
    max_hold: int = DEFAULT_MAX_HOLD  # consecutive invalid samples after which u = u_safe, SENSOR_LOST
    u_safe: float | np.ndarray | None = None  # the safe input of a lost sensor or a corrupted state; None: u_min
    tracked: tuple[int, ...] | None = None  # the outputs the integrators regulate; None: every output

    @property
    def safe_input(self) -> float:
        """u_safe, or u_min when the spec does not give it."""
        return self.u_min if self.u_safe is None else self.u_safe


@dataclass(frozen=True)
class DetectorSpec:
    """Residual-based fault detector that gates the compensation (``compensation: gated``).

    A two-sided CUSUM on the fault estimate against a slow baseline; its drift and threshold are
    calibrated from fault-free reference runs (mmdesign/detector.py, mmdesign/calibrate.py)."""

    false_alarm_rate: float = 1e-6  # per sample, for the threshold design
    forgetting: float = 0.02  # lambda of the baseline b(k) = b(k-1) + lambda (r(k) - b(k-1))
    settle: int = 150  # samples after a reference change (and after k = 0) with detection inhibited
    rearm: int = 30  # samples back at the baseline that end a detection
    noise_std: float | None = None  # measurement noise for the calibration (default: the scenarios')
    seeds: int = 3  # fault-free calibration runs per scenario
    reference_tolerance: float = 0.0  # output units: a reference change larger than this restarts `settle`
    arming: str = "fixed"  # 'fixed': settle samples after a change; 'evidence': settle settled samples
    plants: int = 16  # plants drawn from plant.uncertainty for the calibration (when it is declared)
    confirm: int = 0  # MIMO: samples from a detection's onset to the isolation decision (0: none)
    confirm_drift: float = 0.2  # MIMO, confirm > 0: a sensor fault's estimate moves less than this (relative)
    confirm_spread: float = 0.25  # MIMO, confirm > 0: the other residuals stay below this (relative)
    threshold: str = "fixed"  # 'fixed': one calibrated drift nu; 'adaptive': nu + kappa |m_r| set at each arming
    disturbance_window: int = 0  # samples from a detection's onset to the disturbance test (0: no test; evidence)


@dataclass(frozen=True)
class SupervisorSpec:
    """The supervisor: the rule that picks the applied controller and the tuning of its criterion J_i
    (docs/spec.md, "supervisor"; mmdesign/switching.py lists the rules and the keys each uses)."""

    zeta: float = 1.0  # eq. (50), prediction and fictitious_reference only
    beta: float = 1.0
    delta: float = 0.1
    hysteresis: float = 0.0  # switch only if J_candidate < (1 - hysteresis) J_active
    dwell: int = 0  # samples a controller stays applied before another switch
    criterion: str = DEFAULT_CRITERION  # activation | prediction | fictitious_reference | blend
    transfer: str = DEFAULT_TRANSFER  # bumpless: every integrator tracks the applied u; none: one shared


@dataclass(frozen=True)
class FaultSignal:
    """A sensor fault f(k), zero before ``start`` and from ``stop`` on."""

    shape: str
    start: int
    magnitude: float | tuple[float, ...]  # a number, or one per fault (sensor faults) or per input (disturbance)
    stop: int | None = None
    duration: int = 1  # ramp: samples to reach the magnitude
    period: float = 100.0  # sine and intermittent: samples
    duty: float = 0.5  # intermittent: fraction of the period that the fault is on

    def value(self, k: np.ndarray) -> np.ndarray:
        """f(k) for an array of samples k; with a list of magnitudes M, shape (len(k), len(M)): the shape
        below times each magnitude."""
        if not isinstance(self.magnitude, (int, float)):
            unit = dataclasses.replace(self, magnitude=1.0).value(k)
            return np.multiply.outer(unit, np.asarray(self.magnitude, dtype=float))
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
    reference: tuple[tuple[int, float], ...]  # y_c a number, or a tuple of one per tracked output (MIMO)
    fault: FaultSignal | None
    noise_std: float
    seed: int
    x0: tuple[np.ndarray, ...] | None
    description: str = ""
    disturbance: FaultSignal | None = None  # d(k), added to the plant's input u(k), unmeasured
    ramps: tuple[int, ...] = ()  # per reference entry: samples to reach y_c linearly (0: a step)

    def reference_signal(self) -> np.ndarray:
        """y_c(k), k = 0..steps-1: from the [k_start, y_c] list, piecewise constant, except that an entry
        [k_start, y_c, ramp] moves linearly from the value before k_start to y_c, reaching it at
        k_start + ramp - 1."""
        if self.reference and not isinstance(self.reference[0][1], (int, float)):
            return self._vector_reference()
        y = np.empty(self.steps)
        # a reference replaced without its ramps (dataclasses.replace) has steps where none are given
        ramps = tuple(self.ramps[:len(self.reference)]) + (0,) * max(0, len(self.reference) - len(self.ramps))
        before = 0.0
        for (k0, value), nxt, ramp in zip(self.reference, list(self.reference[1:]) + [(self.steps, 0.0)], ramps):
            k1 = min(nxt[0], self.steps)
            if k0 >= k1:
                break
            y[k0:k1] = value
            if ramp > 0:
                j = np.arange(k0, min(k0 + ramp, k1))
                y[j] = before + (value - before) * (j - k0 + 1) / ramp
            before = float(y[k1 - 1])
        return y

    def _vector_reference(self) -> np.ndarray:
        """y_c(k) of every tracked output, shape (steps, p_t): :meth:`reference_signal` output by output."""
        cols = [dataclasses.replace(self, reference=tuple((k0, float(v[j])) for k0, v in self.reference))
                .reference_signal() for j in range(len(self.reference[0][1]))]
        return np.stack(cols, axis=1)

    def fault_signal(self) -> np.ndarray:
        """f(k), k = 0..steps-1 (shape (steps, q) with a list of q magnitudes)."""
        k = np.arange(self.steps)
        return self.fault.value(k) if self.fault else np.zeros(self.steps)

    def disturbance_signal(self) -> np.ndarray:
        """d(k), k = 0..steps-1: the unmeasured input disturbance (zero without one)."""
        k = np.arange(self.steps)
        return self.disturbance.value(k) if self.disturbance else np.zeros(self.steps)

    def noise_signal(self, outputs: int = 1) -> np.ndarray:
        """White Gaussian measurement noise, reproducible from ``seed``; with p > 1 ``outputs`` shape
        (steps, p), independent with the same standard deviation (row k is sample k)."""
        rng = np.random.default_rng(self.seed)
        if outputs > 1:
            return self.noise_std * rng.standard_normal((self.steps, outputs))
        return self.noise_std * rng.standard_normal(self.steps)


UNIT_FALLBACK = "the unit of the spec"  # the text of a unit that the units: mapping does not give


@dataclass(frozen=True)
class Units:
    """Units of the input u, the output y and time, from the optional ``units:`` mapping.

    They are labels: no number is converted. A unit the spec does not give reads
    :data:`UNIT_FALLBACK` ("the unit of the spec"); :attr:`given` names the ones it gives.
    """

    u: str = UNIT_FALLBACK
    y: str = UNIT_FALLBACK
    time: str = UNIT_FALLBACK
    given: frozenset[str] = frozenset()

    def is_given(self, key: str) -> bool:
        """Whether the spec gives the unit of ``key`` ('u', 'y' or 'time')."""
        return key in self.given

    def given_unit(self, key: str) -> str | None:
        """The unit the spec gives for ``key`` ('u', 'y' or 'time'); None where it gives none."""
        return getattr(self, key) if key in self.given else None

    def label(self, what: str, key: str) -> str:
        """``what [unit of key]``, or ``what`` alone where the spec gives none (:func:`unit_label`)."""
        return unit_label(what, self.given_unit(key))


def unit_label(what: str, unit: str | None) -> str:
    """An axis label: ``what [unit]``, or ``what`` alone where no unit is given (None). Every plot
    (closed-loop runs, identification, the design report's figures) labels its axes with it."""
    return f"{what} [{unit}]" if unit else what


@dataclass(frozen=True)
class Spec:
    """A validated spec. ``source`` is the file it came from, ``sha256`` its hash."""

    name: str
    sampling_time: float
    partial_models: tuple[PartialModel, ...]
    activation: Activation
    F: float | np.ndarray  # a number (one output, one fault), else the p x q matrix
    observer: ObserverSpec
    controller: ControllerSpec
    supervisor: SupervisorSpec
    scenarios: tuple[Scenario, ...]
    precision: str = "double"
    compensation: str = "always"
    source: str = "<string>"
    sha256: str = ""
    plant: NonlinearPlantSpec | None = None  # the optional plant: section (mmdesign.plant)
    identification: IdentificationSpec | None = None  # the optional identification: section
    detector: DetectorSpec = DetectorSpec()  # used when compensation is 'gated'
    units: Units = Units()  # the optional units: mapping (labels of u, y and time)
    campaign: Any = None  # the optional campaign: section (mmdesign.campaign_spec.CampaignSpec)

    @property
    def Nm(self) -> int:
        return len(self.partial_models)

    @property
    def orders(self) -> tuple[int, ...]:
        return tuple(m.n for m in self.partial_models)

    @property
    def inputs(self) -> int:
        """m, the number of inputs u."""
        return self.partial_models[0].inputs

    @property
    def outputs(self) -> int:
        """p, the number of measured outputs y."""
        return self.partial_models[0].outputs

    @property
    def Fm(self) -> np.ndarray:
        """F as a p x q matrix, whatever its form."""
        return np.array(self.F, dtype=float).reshape(self.outputs, -1)

    @property
    def faults(self) -> int:
        """q, the number of sensor faults (columns of F)."""
        return int(self.Fm.shape[1])

    @property
    def tracked(self) -> tuple[int, ...]:
        """The outputs the integrators regulate (``controller.tracked``, else every output)."""
        t = self.controller.tracked
        return tuple(range(self.outputs)) if t is None else t

    @property
    def is_siso(self) -> bool:
        """One input, one output, one sensor fault: the paper's method, and every stage of the tool.
        A MIMO spec (m, p or q > 1, issue 19) is designed and simulated in Python only so far."""
        return self.inputs == 1 and self.outputs == 1 and self.faults == 1

    def scenario(self, name: str) -> Scenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise KeyError(name)


def require_siso(spec: Spec, what: str) -> None:
    """Refuse (exit 3) ``what`` for a MIMO spec: issue 19 has the design and the Python reference so far,
    not the C, the plant, identification or campaigns; never silently wrong."""
    if not spec.is_siso:
        raise DesignError(f"{spec.source}: {what} is not implemented yet (issue 19); this spec has m = {spec.inputs} "
                          f"input(s), p = {spec.outputs} output(s), q = {spec.faults} sensor fault(s): check, design "
                          "and simulate --backend python run on it")


# --------------------------------------------------------------------------- validation

# Which keys each mapping has (path pattern with '*' for list items: required, optional), and what a
# missing required key holds: from the key registry (mmdesign/keys.py), where every key is described
# once. A new key is added there (then `make schema`). The checker (mmdesign/validate.py) reads them.
KEY_SETS = spec_key_sets()
REQUIRED_WHAT = spec_required_what()

def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file. Raises :class:`SpecError` with every problem found."""
    path = Path(path)
    file = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SpecError(file, [Problem(DOCUMENT, f"cannot be read ({reason})", "a readable YAML file", 1, 1)])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise SpecError(file, [Problem(DOCUMENT, f"is not UTF-8 text (byte 0x{raw[exc.start]:02x})",
                                       "a UTF-8 YAML file", line, col)])
    return parse_spec(text, file, hashlib.sha256(raw).hexdigest())


def parse_spec(text: str, file: str = "<string>", sha256: str = "") -> Spec:
    """Validate a spec given as YAML text (see :func:`load_spec`).

    Returns a :class:`Spec`, or raises :class:`SpecError` listing every problem
    found, sorted by line and column. No other exception escapes.
    """
    if not sha256:
        sha256 = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()
    try:
        doc = load_located(text)
    except YamlSyntaxError as exc:
        raise SpecError(file, [Problem(DOCUMENT, oneline(f"invalid YAML: {exc.message}"), "valid YAML",
                                       exc.line, exc.col)]) from None
    if doc.data is None:
        raise SpecError(file, [Problem(DOCUMENT, "the file is empty", "a YAML mapping with the spec's keys", 1, 1)])
    ck = Checker(doc, text, KEY_SETS, REQUIRED_WHAT)
    for dup_path, (line, col) in doc.duplicates:
        ck.problems.append(Problem(dotted(dup_path), "duplicate key (the later value would silently win)",
                                   "each key once in a mapping", line, col))
    if not isinstance(doc.data, dict):
        ck.fail((), f"the top level is {kind(doc.data)}", "a mapping with the spec's keys")
    else:
        spec = _read_spec(ck, file, sha256, text)
        if not ck.problems and spec is not None:
            return spec
        if not ck.problems:  # a reader refused a value without saying why: a bug, but never a silent one
            ck.fail((), "is invalid", "a valid spec")
    raise SpecError(file, sorted(ck.problems, key=lambda p: (p.line, p.col)))


def _read_spec(ck: Checker, file: str, sha256: str, text: str = "") -> Spec | None:
    ck.section((), ())
    d = ck.doc.data
    name = _read_name(ck)
    if "description" in d:
        ck.string(("description",), "a one-line description (a string)")
    T = ck.number(("sampling_time",), low=0.0, low_open=True, what="a sampling time T > 0 (seconds)")
    precision = _read_choice(ck, ("precision",), PRECISIONS, "double")
    compensation = _read_choice(ck, ("compensation",), COMPENSATION_MODES, "always")
    models, io = _read_models(ck)
    activation = _read_activation(ck, models, io[0])
    F = _read_fault_gain(ck, io[1]) if ck.section(("fault",), ("fault",)) is not None else None
    observer = _read_observer(ck, models)
    controller = _read_controller(ck, models, io)
    if models is not None and T is not None:
        _check_stabilisable(ck, models, T, None if controller is None else controller.tracked)
    supervisor = _read_supervisor(ck)
    channels = _channels(models, F, controller)
    scenarios = _read_scenarios(ck, models, channels=channels) if "scenarios" in d else ()
    detector = _read_detector(ck) if "detector" in d else DetectorSpec()
    units = _read_units(ck) if "units" in d else Units()
    campaign, campaign_ok = _read_campaign(ck, models, channels) if "campaign" in d else (None, True)
    parts = (name, T, models, activation, F, observer, controller, supervisor, scenarios, precision, compensation,
             detector, units)
    if detector is not None and detector.confirm and channels is not None and channels[2] == 1:
        ck.fail(("detector", "confirm"), "is for specs with several sensor faults (q > 1); this one has one",
                "0, or no confirm key (one sensor fault has no pattern to isolate)")
    plant, identification, extra_ok = _read_plant_sections(ck, text, activation)
    if plant is not None and models is not None:
        extra_ok = _check_plant_sizes(ck, plant, models[0].inputs, models[0].outputs) and extra_ok
    if any(p is None for p in parts) or not extra_ok or not campaign_ok:
        return None
    return Spec(name, T, models, activation, F, observer, controller, supervisor, scenarios,  # type: ignore[arg-type]
                precision=precision, compensation=compensation, source=file, sha256=sha256,  # type: ignore[arg-type]
                plant=plant, identification=identification, detector=detector,  # type: ignore[arg-type]
                units=units, campaign=campaign)  # type: ignore[arg-type]


def _channels(models: tuple[PartialModel, ...] | None, F: Any, controller: Any) -> tuple[int, int, int] | None:
    """(m, p_t, q): the sizes of a disturbance magnitude (inputs), of a reference y_c (tracked outputs)
    and of a fault magnitude (sensor faults); None when the sections they come from are invalid."""
    if models is None or F is None or controller is None:
        return None
    p_t = models[0].outputs if controller.tracked is None else len(controller.tracked)
    return models[0].inputs, p_t, 1 if isinstance(F, float) else int(F.shape[1])


def _read_fault_gain(ck: Checker, p: int) -> float | np.ndarray | None:
    """fault.F: a nonzero number (one output, one fault: the paper's F), else a p x q matrix of full
    column rank q (the rank condition (31): rank(C-bar_i T-bar) = rank(T F) = rank(T-bar) = q)."""
    path = ("fault", "F")
    value = ck.get(path)
    if value is MISSING:
        return None
    if is_number(value) or (isinstance(value, list) and len(value) == 1 and isinstance(value[0], list)
                            and len(value[0]) == 1):
        F = ck.number(path, what="a finite number F") if is_number(value) else \
            ck.number(path + (0, 0), what="a finite number F")
        if F is None:
            return None
        if p > 1:
            ck.fail(path, f"is a number, which means one output, but the partial models have {p} outputs",
                    f"a {p} x q matrix F ({p} rows, one column per sensor fault; F = I for one fault per sensor)")
            return None
        if F == 0.0:
            ck.fail(path, "is 0, which violates the rank condition (31)", "a nonzero F")
            return None
        return F
    M = ck.matrix(path, "a p x q matrix F (one row per output, one column per sensor fault)", flat="column")
    if M is None:
        return None
    if M.shape[0] != p:
        ck.fail(path, f"has {plural(M.shape[0], 'row')} where the partial models have {plural(p, 'output')}",
                f"{p} rows, one per output")
        return None
    q = M.shape[1]
    rank = int(np.linalg.matrix_rank(M / max(float(np.abs(M).max()), 1e-300), tol=1e-9))
    if q > p or rank < q:
        ck.fail(path, f"has rank {rank} for {plural(q, 'fault')}, which violates the rank condition (31) "
                "rank(C-bar_i T-bar) = rank(T-bar): two faults that the outputs cannot tell apart",
                f"a {p} x q matrix of full column rank q <= {p} (independent fault directions)")
        return None
    return M


def _read_campaign(ck: Checker, models: tuple[PartialModel, ...] | None,
                   channels: tuple[int, int, int] | None = (1, 1, 1)) -> tuple[Any, bool]:
    """The optional campaign: section: its scenarios (read as the spec's), settle, phases, tolerances."""
    from .campaign_spec import CampaignSpec, read_campaign_extras

    if ck.section(("campaign",), ("campaign",)) is None:
        return None, False
    sec = ck.get(("campaign",))
    scenarios = _read_scenarios(ck, models, ("campaign", "scenarios"), channels) if "scenarios" in sec else ()
    extras = read_campaign_extras(ck, ("campaign",), MAX_STEPS)
    if scenarios is None or extras is None:
        return None, False
    return CampaignSpec(scenarios, *extras), True


# A unit is a short label that is safe in a C comment, a CSV header and a plot label: printable
# ASCII, no comment delimiter, no backslash (a // comment ending in one would continue).
_UNIT = re.compile(r"[!-~]([ -~]*[!-~])?")


def _read_units(ck: Checker) -> Units | None:
    """The optional units: mapping {u, y, time}, each a short text such as 'W', 'K', 's'."""
    if ck.section(("units",), ("units",)) is None:
        return None
    sec = ck.get(("units",))
    what = (f"a unit of 1 to {MAX_UNIT} printable ASCII characters, without '/*', '*/' or a backslash "
            "(e.g. 'W', 'K', 's', 'm^3/s')")
    kw: dict[str, str] = {}
    ok = True
    for key in UNIT_KEYS:
        if key not in sec:
            continue
        text = ck.string(("units", key), what)
        if text is None:
            ok = False
        elif (len(text) > MAX_UNIT or not _UNIT.fullmatch(text) or "/*" in text or "*/" in text
              or "\\" in text):
            ck.fail(("units", key), f"is {kind(text)}", what)
            ok = False
        else:
            kw[key] = text
    return Units(**kw, given=frozenset(kw)) if ok else None


def _read_supervisor(ck: Checker) -> SupervisorSpec | None:
    """The supervisor: section: the criterion, the transfer, and the keys that criterion uses
    (mmdesign.switching.CRITERION_KEYS); a key the criterion does not use is refused."""
    p = ("supervisor",)
    if ck.section(p, p) is None:
        return None
    sup = ck.get(p)
    criterion = _read_choice(ck, p + ("criterion",), CRITERIA, DEFAULT_CRITERION)
    transfer = _read_choice(ck, p + ("transfer",), TRANSFERS, DEFAULT_TRANSFER)
    if criterion is None or transfer is None:
        return None
    required, optional = CRITERION_KEYS[criterion]
    named = "" if "criterion" in sup else " (the default)"
    ok = True
    for key in sorted(set(sup) & SUPERVISOR_KEYS - required - optional - {"criterion", "transfer"}):
        users = [c for c in CRITERIA if key in CRITERION_KEYS[c][0] | CRITERION_KEYS[c][1]]
        ck.fail(p + (key,), f"is not used by criterion '{criterion}'{named}",
                "no such key, or criterion: " + " | ".join(users), at_key=True)
        ok = False
    for key in sorted(required - set(sup)):
        ck.fail(p + (key,), f"missing key '{key}' in supervisor: criterion '{criterion}'{named} needs it",
                REQUIRED_WHAT.get(key, f"a '{key}' key"))
        ok = False
    kw: dict[str, Any] = {"criterion": criterion, "transfer": transfer}
    for k in ("zeta", "beta", "delta"):
        if k in sup:
            kw[k] = ck.number(p + (k,), low=0.0, low_open=True, what=f"{k} > 0")
    if "hysteresis" in sup:
        kw["hysteresis"] = ck.number(p + ("hysteresis",), low=0.0, high=1.0, high_open=True,
                                     what="a relative hysteresis in [0, 1)")
    if "dwell" in sup:
        kw["dwell"] = ck.integer(p + ("dwell",), low=0, high=MAX_STEPS, what="a minimum dwell time >= 0 samples")
    if not ok or None in kw.values():
        return None
    return SupervisorSpec(**kw)


def _read_detector(ck: Checker) -> DetectorSpec | None:
    """The optional detector: section (gated compensation)."""
    if ck.section(("detector",), ("detector",)) is None:
        return None
    sec = ck.get(("detector",))
    kw: dict[str, Any] = {}
    p = ("detector",)
    if "false_alarm_rate" in sec:
        kw["false_alarm_rate"] = ck.number(p + ("false_alarm_rate",), low=0.0, high=0.1, low_open=True,
                                           what="a false-alarm rate per sample in (0, 0.1]")
    if "forgetting" in sec:
        kw["forgetting"] = ck.number(p + ("forgetting",), low=0.0, high=1.0, low_open=True,
                                     what="a baseline forgetting factor lambda in (0, 1]")
    if "settle" in sec:
        kw["settle"] = ck.integer(p + ("settle",), low=0, high=MAX_STEPS, what="a settling time >= 0 samples")
    if "rearm" in sec:
        kw["rearm"] = ck.integer(p + ("rearm",), low=1, high=MAX_STEPS, what="a re-arm time >= 1 sample")
    if "noise_std" in sec:
        kw["noise_std"] = ck.number(p + ("noise_std",), low=0.0, what="a noise standard deviation >= 0")
    if "seeds" in sec:
        kw["seeds"] = ck.integer(p + ("seeds",), low=1, high=100, what="1 to 100 calibration runs")
    if "reference_tolerance" in sec:
        kw["reference_tolerance"] = ck.number(p + ("reference_tolerance",), low=0.0,
                                              what="a reference change tolerance >= 0 (output units)")
    if "arming" in sec:
        kw["arming"] = _read_choice(ck, p + ("arming",), ("evidence", "fixed"), "fixed")
    if "plants" in sec:
        kw["plants"] = ck.integer(p + ("plants",), low=0, high=1000, what="0 to 1000 drawn calibration plants")
    if "confirm" in sec:
        kw["confirm"] = ck.integer(p + ("confirm",), low=0, high=10, what="0 to 10 samples of confirmation")
    for key in ("confirm_drift", "confirm_spread"):
        if key in sec:
            kw[key] = ck.number(p + (key,), low=0.0, high=1.0, low_open=True, high_open=True,
                                what="a relative bound in (0, 1)")
    if "threshold" in sec:
        kw["threshold"] = _read_choice(ck, p + ("threshold",), ("adaptive", "fixed"), "fixed")
        if kw["threshold"] == "adaptive" and kw.get("arming", "fixed") != "evidence":
            ck.fail(p + ("threshold",), "is 'adaptive' with arming: fixed",
                    "arming: evidence (the adaptive threshold measures the residual's creep when detection arms)")
            kw["threshold"] = None
    if "disturbance_window" in sec:
        kw["disturbance_window"] = ck.integer(p + ("disturbance_window",), low=0, high=MAX_STEPS,
                                              what="0 (no test) or a window of at least 3 samples")
        if kw["disturbance_window"] is not None and 0 < kw["disturbance_window"] < 3:
            ck.fail(p + ("disturbance_window",), f"is {kw['disturbance_window']}",
                    "0 (no test) or a window of at least 3 samples (two fits of two parameters each)")
            kw["disturbance_window"] = None
        elif kw["disturbance_window"] and kw.get("arming", "fixed") != "evidence":
            ck.fail(p + ("disturbance_window",), "is set with arming: fixed",
                    "arming: evidence (a withdrawn detection is re-armed on the measurement's settling)")
            kw["disturbance_window"] = None
    if any(v is None for v in kw.values()):
        return None
    return DetectorSpec(**kw)


def _read_plant_sections(ck: Checker, text: str, activation: Activation | None) -> tuple[Any, Any, bool]:
    """The optional plant: and identification: sections (mmdesign.plant, mmdesign.identify)."""
    d = ck.doc.data
    plant = identification = None
    ok = True
    if "plant" in d:
        plant, problems = read_plant(ck.doc, text)
        ck.problems.extend(problems)
        ok = plant is not None
    if "identification" in d:
        identification, problems = read_identification(ck.doc, text)
        ck.problems.extend(problems)
        ok = ok and identification is not None and not problems
        if identification is not None and identification.orders and activation is not None \
                and len(identification.orders) != len(activation.centers):
            ck.fail(("identification", "orders"), f"has {len(identification.orders)} orders for "
                    f"{len(activation.centers)} activation centers", "one order per activation center")
            ok = False
    return plant, identification, ok


def _check_plant_sizes(ck: Checker, plant: NonlinearPlantSpec, m: int, p: int) -> bool:
    """The plant: section drives the partial models' inputs and gives their outputs: m input names and p
    output expressions (one and one for a SISO spec)."""
    ok = True
    for key, got, want, what in (("input", len(plant.inputs), m, "input name"),
                                 ("output", len(plant.outputs), p, "output expression")):
        if got != want:
            ck.fail(("plant", key), f"has {got} {what}{'s' if got != 1 else ''} where the partial models have "
                    f"{want} {key}{'s' if want != 1 else ''}", f"{want} {what}{'s' if want != 1 else ''}"
                    + (" (a list)" if want > 1 else ""))
            ok = False
    return ok


NAME_EXPECTED = (f"a C identifier (a letter, then letters, digits or '_') of at most {MAX_NAME} characters "
                 "that is not a C keyword")


def name_problem(value: str) -> str | None:
    """What is wrong with ``value`` as a controller name (the C symbol prefix), or None."""
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", value):
        return f"'{value}' is not a C identifier"
    if len(value) > MAX_NAME:
        return f"'{value[:MAX_NAME]}...' has {len(value)} characters, beyond the limit"
    if value in C_KEYWORDS or keyword.iskeyword(value):
        return f"'{value}' is a reserved word (C keyword)"
    return None


def _read_name(ck: Checker) -> str | None:
    value = ck.get(("name",))
    if value is MISSING:
        return None
    if not isinstance(value, str):
        ck.fail(("name",), f"is {kind(value)}, not a C identifier", NAME_EXPECTED)
        return None
    problem = name_problem(value)
    if problem is not None:
        ck.fail(("name",), problem, NAME_EXPECTED)
        return None
    return value


def _read_choice(ck: Checker, path: tuple[str, ...], choices: tuple[str, ...], default: str) -> str | None:
    value = ck.get(path)
    if value is MISSING:
        return default
    if not isinstance(value, str) or value not in choices:
        ck.fail(path, f"is {kind(value)}{suggestion(value, choices)}", " or ".join(f"'{c}'" for c in choices))
        return None
    return value


def _read_models(ck: Checker) -> tuple[tuple[PartialModel, ...] | None, tuple[int, int]]:
    """The partial models (None if any is wrong) and (m, p), the inputs and outputs of the first one that
    has them (1, 1 otherwise): the sizes the other sections are read with, so that one wrong model
    is one problem."""
    models, dims = _read_model_list(ck)
    return models, (dims.get(1, (1, 0))[0], dims.get(0, (1, 0))[0])


def _read_model_list(ck: Checker) -> tuple[tuple[PartialModel, ...] | None, dict[int, tuple[int, int]]]:
    value = ck.get(("partial_models",))
    dims: dict[int, tuple[int, int]] = {}  # axis -> (count, the first model that has it)
    if value is MISSING:
        return None, dims
    what = f"a list of 1 to {MAX_MODELS} partial models, each a mapping {{A, B, C}}"
    if not isinstance(value, list) or not value:
        ck.fail(("partial_models",), f"is {kind(value)}", what)
        return None, dims
    if len(value) > MAX_MODELS:
        ck.fail(("partial_models",), f"has {len(value)} partial models, beyond the limit", what)
        return None, dims
    dims.update(_majority_dims(ck, value))
    models: list[PartialModel] = []
    for i in range(len(value)):
        p = ("partial_models", i)
        d = ck.section(p, ("partial_models", "*"))
        if d is None:
            continue
        label = ck.string(p + ("name",), "a label (a string)") if "name" in d else None
        A = ck.matrix(p + ("A",), "a square matrix A_i (a list of rows)")
        B = ck.matrix(p + ("B",), "an n_i x m input matrix B_i (one row per state, one column per input)",
                      flat="column")
        C = ck.matrix(p + ("C",), "a p x n_i output matrix C_i (one row per output, one column per state)", flat="row")
        n: int | None = None
        ok = A is not None
        if A is not None:
            if A.shape[0] != A.shape[1]:
                ck.fail(p + ("A",), f"is {A.shape[0]}x{A.shape[1]}, not square", "a square matrix A_i")
                ok = False
            elif A.shape[0] > MAX_ORDER:
                ck.fail(p + ("A",), f"has order {A.shape[0]}, beyond the limit",
                        f"at most {MAX_ORDER} states per partial model")
                ok = False
            else:
                n = A.shape[0]
        ok = _check_io_matrix(ck, p + ("B",), B, n, dims, 1, "input column", "inputs", MAX_INPUTS) and ok
        ok = _check_io_matrix(ck, p + ("C",), C, n, dims, 0, "output row", "outputs", MAX_OUTPUTS) and ok
        op, x_init = None, None
        if ok and n is not None and "operating_point" in d:
            op = _read_operating_point(ck, p + ("operating_point",), n, C, B.shape[1])
            ok = op is not None
        if ok and n is not None and "initial_state" in d:
            x_init = _read_vector(ck, p + ("initial_state",), n, "initial state", " (the model's order)")
            ok = x_init is not None
        if ok and A is not None and B is not None and C is not None:
            # one input: B_i is the column (n_i,), one output: C_i the row (n_i,), as in the paper
            models.append(PartialModel(A, B[:, 0].copy() if B.shape[1] == 1 else B,
                                       C[0].copy() if C.shape[0] == 1 else C, label, op, x_init))
    return (tuple(models) if len(models) == len(value) else None), dims


def _raw_channels(raw: Any, axis: int) -> int | None:
    """The inputs (axis 1: columns of B_i) or outputs (axis 0: rows of C_i) that a raw YAML matrix
    has, before it is checked: a list of rows, a flat list (one channel) or a number (one); None
    for anything else (its own problem is reported where it is read)."""
    if isinstance(raw, list) and raw and all(isinstance(r, list) and r for r in raw):
        return len(raw[0]) if axis == 1 else len(raw)
    if (isinstance(raw, list) and raw) or is_number(raw):
        return 1
    return None


def _majority_dims(ck: Checker, value: list[Any]) -> dict[int, tuple[int, int]]:
    """The number of inputs and outputs most partial models have, and the first model with it, when
    that is more votes than the first model's own count: one model with a wrong B_i or C_i (even model 0)
    is then one problem at that model, not one at every other model and every m- or p-sized key. The
    first center (m coordinates when it is a list) and the rows of a matrix fault.F (p) vote too, so
    that two models that disagree are settled by the rest of the spec."""
    seeded: dict[int, tuple[int, int]] = {}
    center = ck.get(("activation", "centers", 0))
    F = ck.get(("fault", "F"))
    extra = {1: len(center) if isinstance(center, list) and center else None,
             0: len(F) if isinstance(F, list) and F and all(isinstance(r, list) for r in F) else None}
    for axis, key in ((1, "B"), (0, "C")):
        counts = [_raw_channels(d.get(key), axis) if isinstance(d, dict) else None for d in value]
        known = [c for c in counts if c is not None]
        if not known:
            continue
        votes = known + ([extra[axis]] if extra[axis] is not None else [])
        best = max(set(known), key=lambda c: (votes.count(c), c == known[0]))
        if votes.count(best) > votes.count(known[0]):
            seeded[axis] = (best, counts.index(best))
    return seeded


def _check_io_matrix(ck: Checker, p: tuple[Any, ...], M: np.ndarray | None, n: int | None,
                     dims: dict[int, tuple[int, int]], axis: int, noun: str, channels: str, limit: int) -> bool:
    """B_i (axis 1: its columns are the m inputs) or C_i (axis 0: its rows are the p outputs) of order
    ``n``: n_i rows (columns) and the same number of channels as the first partial model that had one."""
    if M is None:
        return False
    name = p[-1]
    count, states = M.shape[axis], M.shape[1 - axis]
    side = "rows" if axis == 1 else "columns"
    what = (f"an n_i x m matrix B_i: {n} rows (one per state), one column per input" if axis == 1 else
            f"a p x n_i matrix C_i: one row per output, {n} columns (one per state)")
    if n is not None and states != n:
        if axis == 1 and M.shape == (1, n) and n > 1:
            ck.fail(p, f"is a row of {n} entries", f"a column [[b_1], ..., [b_{n}]] for one input ({what})")
        elif axis == 0 and M.shape == (n, 1) and n > 1:
            ck.fail(p, f"is a column of {n} entries", f"a row [[c_1, ..., c_{n}]] for one output ({what})")
        else:
            ck.fail(p, f"has {plural(states, side[:-1])} where A has {n}", f"{n} {side}, one per state")
        return False
    if count > limit:
        ck.fail(p, f"has {plural(count, noun)}, beyond the limit", f"at most {limit} {channels}")
        return False
    if axis in dims and dims[axis][0] != count:
        first, j = dims[axis]
        ck.fail(p, f"has {plural(count, noun)} where partial model {j} has {first}",
                f"the same number of {channels} in every partial model ({first}, as partial model {j})")
        return False
    dims.setdefault(axis, (count, int(p[1])))
    return True


def _read_activation(ck: Checker, models: tuple[PartialModel, ...] | None, m: int = 1) -> Activation | None:
    base = ("activation",)
    if ck.section(base, base) is None:
        return None
    ok = ck.complete(base, base)
    var = ck.get(base + ("variable",))
    if var is not MISSING and var != "u":
        ck.fail(base + ("variable",), f"is {kind(var)}", "'u' (the applied input u(k-1))")
        ok = False
    centers = ck.get(base + ("centers",))
    cs: list[Any] = []
    if centers is MISSING:
        pass
    elif not isinstance(centers, list) or not centers:
        ck.fail(base + ("centers",), f"is {kind(centers)}", "a list of centers c_i, one per partial model")
        ok = False
    else:
        for i in range(len(centers)):
            if m == 1:
                c = ck.number(base + ("centers", i), what="a center c_i (a finite number, in the units of u)")
            else:  # a point of R^m: one coordinate per input
                v = _read_vector(ck, base + ("centers", i), m, "coordinate",
                                 f" (a center c_i in R^{m}: one per input, in the units of u)")
                c = None if v is None else tuple(float(x) for x in v)
            if c is None:
                ok = False
            elif c in cs:
                ck.fail(base + ("centers", i), f"duplicates center {_center_text(c)}", "distinct centers")
                ok = False
            else:
                cs.append(c)
        if models is not None and len(centers) != len(models):
            ck.fail(base + ("centers",), f"has {len(centers)} centers for {len(models)} partial models",
                    f"{len(models)} centers, one per partial model")
            ok = False
    what = "a dispersion sigma > 0" + ("" if m == 1 else f", or {m} of them (one per input)")
    value = ck.get(base + ("sigma",))
    if m > 1 and isinstance(value, list):
        vals = _read_vector(ck, base + ("sigma",), m, "dispersion", " (one per input)")
        sigmas = None if vals is None else [float(v) for v in vals]
        if sigmas is not None and min(sigmas) <= 0:
            j = int(np.argmin(sigmas))
            ck.fail(base + ("sigma", j), f"is {number_text(sigmas[j])}", what)
            sigmas = None
    else:
        sigma1 = ck.number(base + ("sigma",), low=0.0, low_open=True, what=what)
        sigmas = None if sigma1 is None else [sigma1] * m
    for j, sigma in enumerate(sigmas or []):
        if not (0.0 < sigma * sigma < math.inf and sigma * sigma >= 2.2250738585072014e-308):
            # (nu - c)^2 / sigma^2 in (3) would divide by zero or infinity
            at = base + ("sigma",) + ((j,) if isinstance(value, list) else ())
            ck.fail(at, f"is {number_text(sigma)}, whose square is not a normal float",
                    "a dispersion sigma in [1e-154, 1e154]")
            sigmas = None
            break
    if not ok or sigmas is None:
        return None
    return Activation("u", tuple(cs), sigmas[0] if m == 1 else tuple(sigmas))


def _center_text(c: Any) -> str:
    return f"{c:g}" if isinstance(c, float) else "[" + ", ".join(f"{x:g}" for x in c) + "]"


def _read_observer(ck: Checker, models: tuple[PartialModel, ...] | None) -> ObserverSpec | None:
    base = ("observer",)
    if ck.section(base, base) is None:
        return None
    synthesis = _read_choice(ck, base + ("synthesis",), SYNTHESES, "auto")
    kind_ = _read_choice(ck, base + ("kind",), OBSERVER_KINDS, "uimo")
    if kind_ is None:
        return None
    obs = ck.get(base)
    named = "" if "kind" in obs else " (the default)"
    users_of = {k: [c for c in OBSERVER_KINDS if k in KIND_KEYS[c]] for c in KIND_KEYS for k in KIND_KEYS[c]}
    refused = False
    for key in sorted(set(obs) & set(users_of) - KIND_KEYS[kind_]):
        ck.fail(base + (key,), f"is not used by observer kind '{kind_}'{named}",
                "no such key, or kind: " + " | ".join(users_of[key]), at_key=True)
        refused = True
    variation = FAULT_VARIATION_DEFAULT
    if "fault_variation" in obs and not refused:
        variation = ck.number(base + ("fault_variation",), low=0.0, low_open=True, high=1e6,
                              what="a fault variation > 0 (per sample, relative to the noise)")
    disturbance = None
    if "disturbance_input" in obs and not refused:
        disturbance = _read_per_model(ck, base + ("disturbance_input",), models, "disturbance gain")
        if disturbance is None:
            return None
    harmonics: tuple[float, ...] | None = ()
    if "harmonics" in obs and not refused:
        harmonics = _read_harmonics(ck, base + ("harmonics",))
    if refused or variation is None or harmonics is None:
        return None
    value = ck.get(base + ("decay_rate",))
    what = "a decay rate alpha in (0, 0.5), or 'max'"
    if value is MISSING:
        return None
    if value == "max":
        alpha = None
    elif isinstance(value, str):
        ck.fail(base + ("decay_rate",), f"is {kind(value)}", what)
        return None
    else:
        alpha = ck.number(base + ("decay_rate",), low=0.0, high=0.5, low_open=True, high_open=True, what=what)
        if alpha is None:
            return None
    return ObserverSpec(alpha, synthesis, kind_, variation, disturbance, harmonics) if synthesis is not None else None


def _read_harmonics(ck: Checker, p: tuple[Any, ...]) -> tuple[float, ...] | None:
    """observer.harmonics: distinct periods >= 2 samples (a shorter period aliases: z = exp(2 pi i / P)
    would stand for a period above 2), at most MAX_HARMONICS."""
    value = ck.get(p)
    what = f"a list of 1 to {MAX_HARMONICS} distinct periods in samples, each in [2, {MAX_STEPS}]"
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_HARMONICS:
        ck.fail(p, f"is {kind(value)}", what)
        return None
    out: list[float] = []
    for j in range(len(value)):
        period = ck.number(p + (j,), low=2.0, high=float(MAX_STEPS),
                           what=f"a period of at least 2 samples (shorter ones alias), at most {MAX_STEPS}")
        if period is None:
            return None
        if period in out:
            ck.fail(p + (j,), f"repeats the period {number_text(period)}",
                    "distinct periods (a repeated oscillator cannot be observed)")
            return None
        out.append(period)
    return tuple(out)


def _weight(value: Any, size: int, integrators: int = 1) -> np.ndarray | None:
    """One LQ weight of size ``size`` from a scalar, a diagonal, a full matrix or {state, integral}
    (the last ``integrators`` entries are the integral states)."""
    if is_number(value):
        return to_float(value) * np.eye(size)
    if isinstance(value, dict) and set(value) == {"state", "integral"}:
        if not (is_number(value["state"]) and is_number(value["integral"])):
            return None
        return np.diag([to_float(value["state"])] * (size - integrators) + [to_float(value["integral"])] * integrators)
    if isinstance(value, list) and len(value) == size:
        if all(is_number(x) for x in value):
            return np.diag([to_float(x) for x in value])
        if all(isinstance(r, list) and len(r) == size and all(is_number(x) for x in r) for r in value):
            return np.array([[to_float(x) for x in r] for r in value], dtype=float)
    return None


def _psd_problem(M: np.ndarray, strict: bool) -> str | None:
    if not np.all(np.isfinite(M)):
        return "has entries that are not finite"
    scale = float(np.abs(M).max())
    if scale > 1e150:
        return f"has entries as large as {scale:.3g}"
    if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1.0, scale)):
        return "is not symmetric"
    lam = float(np.linalg.eigvalsh(M).min())
    tol = 1e-12 * max(1.0, scale)
    if (strict and lam <= tol) or (not strict and lam < -tol):
        return f"has smallest eigenvalue {lam:.3g}"
    return None


def _read_controller(ck: Checker, models: tuple[PartialModel, ...] | None, io: tuple[int, int] = (1, 1)
                     ) -> ControllerSpec | None:
    base = ("controller",)
    if ck.section(base, base) is None:
        return None
    ok = ck.complete(base, base)
    Qs: list[np.ndarray | None] = []
    qv = ck.get(base + ("Q",))
    m_in = io[0]
    tracked = _read_tracked(ck, base + ("tracked",), io[1]) if "tracked" in ck.get(base) else None
    if "tracked" in ck.get(base) and tracked is None:
        ok = False
    pt = len(tracked) if tracked is not None else io[1]
    what_q = ("a weight per augmented model (size n_i+1): a number, a diagonal list, a full matrix, "
              "{state: q, integral: q}, or a list of these with one per partial model") if pt == 1 else (
              f"a weight per augmented model (size n_i+{pt}: the states, then {pt} integrators): a number, a "
              "diagonal list, a full matrix, {state: q, integral: q}, or a list of these with one per partial model")
    if models is None or qv is MISSING:
        ok = False
    else:
        shared = [_weight(qv, m.n + pt, pt) for m in models]
        if all(q is not None for q in shared):
            Qs = shared
            paths = [base + ("Q",)] * len(models)
        elif isinstance(qv, list) and len(qv) == len(models):
            paths = [base + ("Q", i) for i in range(len(models))]
            for i, m in enumerate(models):
                q = _weight(qv[i], m.n + pt, pt)
                if q is None:
                    ck.fail(paths[i], f"is {kind(qv[i])}, which does not fit partial model {i} (n = {m.n})",
                            what_q)
                Qs.append(q)
        else:
            sizes = ", ".join(str(m.n + pt) for m in models)
            ck.fail(base + ("Q",), f"is {kind(qv)}, which does not fit every partial model (sizes {sizes})",
                    what_q)
            paths = []
            ok = False
        for i, (q, p) in enumerate(zip(Qs, paths)):
            if q is None:
                ok = False
            elif msg := _psd_problem(q, strict=False):
                ck.fail(p, f"{msg} (for partial model {i})", "Q symmetric positive semidefinite")
                ok = False
    R = _read_input_weight(ck, base + ("R",), m_in)
    u_min = _read_input_value(ck, base + ("u_min",), m_in, "a finite lower input limit")
    u_max = _read_input_value(ck, base + ("u_max",), m_in, "a finite upper input limit")
    u0 = _read_input_value(ck, base + ("u_initial",), m_in, "a finite initial input")
    limit = 1e9
    if "input_limit" in ck.get(base):
        limit = ck.number(base + ("input_limit",), low=0.0, low_open=True, high=1e30,
                          what="an input limit > 0 (output units), at most 1e30")
    max_hold = DEFAULT_MAX_HOLD
    if "max_hold" in ck.get(base):
        max_hold = ck.integer(base + ("max_hold",), low=1, high=MAX_STEPS,
                              what="a number of samples >= 1 (invalid samples before u_safe)")
    u_safe = None
    if "u_safe" in ck.get(base):
        u_safe = _read_input_value(ck, base + ("u_safe",), m_in, "a finite safe input within [u_min, u_max]")
        if u_safe is None:
            ok = False
    if u_min is not None and u_max is not None and m_in > 1:  # input by input, the first wrong one named
        ok = _check_input_limits(ck, base, u_min, u_max, u0, u_safe) and ok
    elif u_min is not None and u_max is not None and u_min >= u_max:
        ck.fail(base + ("u_max",), f"u_max = {u_max:g} is not above u_min = {u_min:g}", "u_min < u_max")
        ok = False
    elif u0 is not None and u_min is not None and u_max is not None and not u_min <= u0 <= u_max:
        ck.fail(base + ("u_initial",), f"is {u0:g}, outside the limits", f"u_initial in [{u_min:g}, {u_max:g}]")
        ok = False
    if m_in == 1 and u_safe is not None and u_min is not None and u_max is not None and u_min < u_max \
            and not u_min <= u_safe <= u_max:
        ck.fail(base + ("u_safe",), f"is {u_safe:g}, outside the limits", f"u_safe in [{u_min:g}, {u_max:g}]")
        ok = False
    if not ok or any(v is None for v in (R, u_min, u_max, u0, limit, max_hold)) or len(Qs) != len(models or ()):
        return None
    return ControllerSpec(tuple(Qs), R, u_min, u_max, u0, limit, max_hold, u_safe, tracked)  # type: ignore[arg-type]


def _read_tracked(ck: Checker, p: tuple[Any, ...], outputs: int) -> tuple[int, ...] | None:
    """controller.tracked: increasing indices of the outputs that the integrators regulate."""
    value = ck.get(p)
    what = f"a list of increasing output indices in [0, {outputs - 1}] (the rows of C_i the integrators regulate)"
    if not isinstance(value, list) or not value:
        ck.fail(p, f"is {kind(value)}", what)
        return None
    out: list[int] = []
    for j in range(len(value)):
        k = ck.integer(p + (j,), low=0, high=outputs - 1, what=what)
        if k is None:
            return None
        if out and k <= out[-1]:
            ck.fail(p + (j,), f"index {k} is not above the one before ({out[-1]})", what)
            return None
        out.append(k)
    return tuple(out)


def _read_input_weight(ck: Checker, p: tuple[Any, ...], m: int) -> float | np.ndarray | None:
    """controller.R: r > 0 with one input (also [r] or [[r]]); with m inputs r I, a diagonal of m numbers or an
    m x m symmetric positive definite matrix."""
    rv = ck.get(p)
    if rv is MISSING:
        return None
    if m > 1:
        what = f"R > 0: a number (r I), {m} positive numbers (a diagonal) or a {m} x {m} positive definite matrix"
        if is_number(rv):
            r = ck.number(p, low=0.0, low_open=True, what=what)
            return None if r is None else r * np.eye(m)
        if isinstance(rv, list) and len(rv) == m and all(not isinstance(x, list) for x in rv):
            d = _read_vector(ck, p, m, "input weight")
            if d is not None and d.min() <= 0:
                ck.fail(p + (int(np.argmin(d)),), f"is {number_text(float(d.min()))}, not positive", what)
                return None
            return None if d is None else np.diag(d)
        M = ck.matrix(p, what)
        if M is None:
            return None
        if M.shape != (m, m):
            ck.fail(p, f"is {M.shape[0]}x{M.shape[1]}", what)
            return None
        if msg := _psd_problem(M, strict=True):
            ck.fail(p, msg, what)
            return None
        return M
    r = rv
    if isinstance(rv, list) and len(rv) == 1:  # [r] or [[r]]: a 1x1 matrix
        r = r[0][0] if isinstance(r[0], list) and len(r[0]) == 1 else r[0]
    if isinstance(rv, list) and not is_number(r):
        ck.fail(p, f"is {kind(rv)}, not a 1x1 matrix", "R > 0 (one input: a positive finite number)")
    elif not is_finite(r):
        ck.fail(p, f"is {kind(r)}", "R > 0 (one input: a positive finite number)")
    elif r <= 0:
        ck.fail(p, f"is {number_text(r)}, not positive definite", "R > 0")
    else:
        return to_float(r)
    return None


def _read_input_value(ck: Checker, p: tuple[Any, ...], m: int, what: str) -> float | np.ndarray | None:
    """A value in units of u: a number with one input; with m inputs a number (every input) or m numbers."""
    value = ck.get(p)
    if value is MISSING:
        return None
    if m == 1:
        return ck.number(p, what=what)
    if is_number(value):
        v = ck.number(p, what=what)
        return None if v is None else np.full(m, v)
    return _read_vector(ck, p, m, "input value", f" ({what}, one per input)")


def _check_input_limits(ck: Checker, base: tuple[str, ...], u_min: np.ndarray, u_max: np.ndarray,
                        u0: np.ndarray | None, u_safe: np.ndarray | None) -> bool:
    """u_min < u_max and u_initial, u_safe within them, input by input (m > 1)."""
    for key, v in (("u_max", u_max), ("u_initial", u0), ("u_safe", u_safe)):
        if v is None:
            continue
        bad = np.flatnonzero(v <= u_min if key == "u_max" else (v < u_min) | (v > u_max))
        if len(bad):
            j = int(bad[0])
            path = base + (key,) + ((j,) if isinstance(ck.get(base + (key,)), list) else ())
            if key == "u_max":
                ck.fail(path, f"u_max = {v[j]:g} is not above u_min = {u_min[j]:g} for input {j}", "u_min < u_max")
            else:
                ck.fail(path, f"is {v[j]:g} for input {j}, outside the limits",
                        f"{key} in [{u_min[j]:g}, {u_max[j]:g}]")
            return False
    return True


def _check_stabilisable(ck: Checker, models: tuple[PartialModel, ...], T: float,
                        tracked: tuple[int, ...] | None = None) -> None:
    """Every augmented pair (A_ai, B_ai) of eq. (5) stabilisable: the PBH test of mmdesign.model
    on the modes on or outside the unit circle. With fewer inputs than tracked outputs no pair is
    (the design refuses that with what to change: mmdesign.design.mimo)."""
    integrators = models[0].outputs if tracked is None else len(tracked)
    if models[0].inputs < integrators:
        return
    for i, m in enumerate(models):
        p = ("partial_models", i)
        with np.errstate(all="ignore"):
            A, B = augmented_pair(m, T, tracked)
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
                ck.fail(p, f"the augmented pair (A_a{i}, B_a{i}) overflows (T C_i A_i is not finite)",
                        "entries of A_i, B_i, C_i and T of moderate size")
                continue
            try:
                modes = augmented_modes(m, integrators)
            except np.linalg.LinAlgError:
                ck.fail(p + ("A",), "has eigenvalues that cannot be computed", "a matrix of moderate entries")
                continue
            for lam in modes:
                if not np.isfinite(lam):
                    ck.fail(p + ("A",), "has eigenvalues that are not finite", "a matrix of moderate entries")
                    break
                if abs(lam) < 1.0 - 1e-9:
                    continue
                if pbh_unreachable(A, B, lam):
                    z = f"{lam.real:.4g}" if abs(complex(lam).imag) < 1e-12 else f"{complex(lam):.4g}"
                    dc = ("zero DC gain C_i (I - A_i)^-1 B_i = 0" if integrators == 1 and m.inputs == 1 else
                          f"a DC gain C_t (I - A_i)^-1 B_i of rank below the {integrators} tracked output(s)")
                    ck.fail(p, f"{m.label(i)}: the augmented pair (A_a{i}, B_a{i}) cannot be stabilised (mode z = {z} "
                            f"is not reachable; at z = 1 this means {dc})",
                            "a stabilisable augmented pair (nonzero DC gain, unstable modes reachable)")
                    break


def _read_scenarios(ck: Checker, models: tuple[PartialModel, ...] | None,
                    base: tuple[str, ...] = ("scenarios",),
                    channels: tuple[int, int, int] | None = (1, 1, 1)) -> tuple[Scenario, ...] | None:
    """The list of scenarios at ``base`` (``scenarios``, or ``campaign.scenarios``). ``channels`` (m, p_t, q)
    are the sizes of a disturbance, a reference and a fault magnitude (None: unknown, not checked)."""
    m, pt, q = channels if channels is not None else (None, None, None)
    value = ck.get(base)
    if value is None or value is MISSING:  # 'scenarios:' with nothing under it: no scenario
        return ()
    if not isinstance(value, list):
        ck.fail(base, f"is {kind(value)}", "a list of scenarios")
        return None
    out: list[Scenario] = []
    names: set[str] = set()
    ok = True
    for i in range(len(value)):
        p = base + (i,)
        sc = ck.section(p, ("scenarios", "*"))
        if sc is None:
            ok = False
            continue
        good = ck.complete(p, ("scenarios", "*"))
        name = sc.get("name", MISSING)
        if name is MISSING:
            pass
        elif not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*", name) \
                or len(name) > 64:
            ck.fail(p + ("name",), f"is {kind(name)}",
                    "a scenario name of at most 64 letters, digits, '_', '-', '.' (not starting with '-' or '.')")
            good = False
        elif name in names:
            ck.fail(p + ("name",), f"duplicates scenario name '{name}'", "unique scenario names")
            good = False
        else:
            names.add(name)
        description = ""
        if "description" in sc:
            description = ck.string(p + ("description",), "a one-line description (a string)")
            good = good and description is not None
        steps = ck.integer(p + ("steps",), low=1, high=MAX_STEPS,
                           what=f"an integer number of steps in [1, {MAX_STEPS}]")
        ref = _read_reference(ck, p + ("reference",), steps, pt)
        fault = disturbance = None
        if sc.get("fault") is not None:
            fault = _read_fault(ck, p + ("fault",), steps, size=q)
            good = good and fault is not None
        if sc.get("disturbance") is not None:
            disturbance = _read_fault(ck, p + ("disturbance",), steps, ("scenarios", "*", "disturbance"), m)
            good = good and disturbance is not None
        noise = ck.number(p + ("noise_std",), low=0.0, what="a noise standard deviation >= 0") \
            if "noise_std" in sc else 0.0
        seed = ck.integer(p + ("seed",), low=0, high=2**32 - 1, what="an integer seed in [0, 2^32 - 1]") \
            if "seed" in sc else 0
        x0 = None
        if "x0" in sc:
            x0 = _read_x0(ck, p + ("x0",), models)
            good = good and x0 is not None
        if None in (steps, ref, noise, seed) or not good:
            ok = False
            continue
        out.append(Scenario(name, steps, ref[0], fault, noise, seed, x0, description or "",  # type: ignore[arg-type]
                            disturbance, ref[1]))
    return tuple(out) if ok else None


_REF_WHAT = "a finite reference value y_c"


def _read_reference(ck: Checker, p: tuple[Any, ...], steps: int | None, size: int | None = 1
                    ) -> tuple[tuple[tuple[int, float], ...], tuple[int, ...]] | None:
    """The reference list: ([k_start, y_c] pairs, the ramp of each entry in samples, 0 for a step). With
    ``size`` > 1 tracked outputs y_c is a tuple of that many numbers (a number: the same for every one)."""
    value = ck.get(p)
    if value is MISSING:
        return None
    what = "a list of [k_start, y_c] pairs (or [k_start, y_c, ramp]) with increasing k_start, the first at k = 0"
    if is_number(value):  # a constant reference
        y = _read_sized(ck, p, size, _REF_WHAT, "reference", "tracked output")
        return None if y is None else (((0, y),), (0,))
    if not isinstance(value, list) or not value:
        ck.fail(p, f"is {kind(value)}", what)
        return None
    out: list[tuple[int, float]] = []
    ramps: list[int] = []
    for j, entry in enumerate(value):
        if not (isinstance(entry, list) and len(entry) in (2, 3)):
            ck.fail(p + (j,), f"is {kind(entry)}", "a pair [k_start, y_c] or a triple [k_start, y_c, ramp]")
            return None
        k = ck.integer(p + (j, 0), low=0, high=MAX_STEPS, what="an integer sample index k_start >= 0")
        y = _read_sized(ck, p + (j, 1), size, _REF_WHAT if size != 1 or not isinstance(entry[1], list) else
                        _REF_WHAT + " (one number: the spec has one tracked output, controller.tracked)",
                        "reference", "tracked output")
        ramp = 0
        if len(entry) == 3:
            ramp = ck.integer(p + (j, 2), low=1, high=MAX_STEPS, what="a ramp duration >= 1 sample")
            if ramp is not None and j == 0:
                ck.fail(p + (j, 2), "ramps the first entry, which has no earlier value to start from",
                        "a pair [0, y_c] first, then [k_start, y_c, ramp]")
                return None
        if k is None or y is None or ramp is None:
            return None
        if steps is not None and k >= steps:
            ck.fail(p + (j, 0), f"k_start = {k} is outside the run of {steps} steps", f"k_start < {steps}")
            return None
        if j == 0 and k != 0:
            ck.fail(p + (j, 0), f"k_start = {k}: the reference does not start at k = 0", what)
            return None
        if out and k <= out[-1][0]:
            ck.fail(p + (j, 0), f"k_start = {k} is out of order (after k_start = {out[-1][0]})", what)
            return None
        out.append((k, y))
        ramps.append(ramp)
    return tuple(out), tuple(ramps)


def _read_sized(ck: Checker, p: tuple[Any, ...], size: int | None, what: str, noun: str, per: str
                ) -> float | tuple[float, ...] | None:
    """A number (``size`` 1), or with ``size`` > 1 a number (the same for all) or ``size`` numbers, as a tuple;
    ``size`` None (the sizes are unknown: another section is invalid) takes either unchecked."""
    value = ck.get(p)
    if size == 1 or (is_number(value) and size is not None) or (size is None and not isinstance(value, list)):
        v = ck.number(p, what=what)
        return v if size in (1, None) or v is None else (v,) * size
    n = size if size is not None else (len(value) if isinstance(value, list) and value else 1)
    vec = _read_vector(ck, p, n, noun, f" (one per {per})")
    return None if vec is None else tuple(float(x) for x in vec)


def _read_fault(ck: Checker, p: tuple[Any, ...], steps: int | None,
                pattern: tuple[str, ...] = ("scenarios", "*", "fault"), size: int | None = 1) -> FaultSignal | None:
    """A fault signal (``fault``), or an input disturbance of the same shapes (``disturbance``); ``size`` is
    the number of magnitudes (sensor faults q, or inputs m)."""
    d = ck.section(p, pattern)
    if d is None:
        return None
    ok = ck.complete(p, pattern)
    shape = d.get("shape", MISSING)
    if shape is not MISSING and shape not in FAULT_SHAPES:
        ck.fail(p + ("shape",), f"is {kind(shape)}, an unknown fault shape{suggestion(shape, FAULT_SHAPES)}", " | ".join(FAULT_SHAPES))
        ok = False
    elif shape in FAULT_SHAPES:
        for key in ("duration", "period", "duty"):
            if key in d and key not in SHAPE_PARAMS[shape]:
                uses = ", ".join(sorted(SHAPE_PARAMS[shape])) or "no parameter"
                ck.fail(p + (key,), f"'{key}' does not apply to a {shape} fault",
                        f"for a {shape} fault: {uses} besides shape, start, magnitude, stop", at_key=True)
                ok = False
    hi = (steps - 1) if steps else MAX_STEPS
    start = ck.integer(p + ("start",), low=0, high=hi, what=f"a start sample inside the run, in [0, {hi}]")
    per = "sensor fault" if pattern[-1] == "fault" else "input"
    mag = _read_sized(ck, p + ("magnitude",), size, "a finite fault magnitude", "magnitude", per)
    kw: dict[str, Any] = {}
    if "stop" in d:
        kw["stop"] = ck.integer(p + ("stop",), low=(start or 0) + 1, high=MAX_STEPS,
                                what=f"a stop sample after the start, in [{(start or 0) + 1}, {MAX_STEPS}]")
    if "duration" in d:
        kw["duration"] = ck.integer(p + ("duration",), low=1, high=MAX_STEPS,
                                    what=f"a ramp duration in [1, {MAX_STEPS}] samples")
    if "period" in d:
        kw["period"] = ck.number(p + ("period",), low=0.0, low_open=True, high=float(MAX_STEPS),
                                 what=f"a period in (0, {MAX_STEPS}] samples")
    if "duty" in d:
        kw["duty"] = ck.number(p + ("duty",), low=0.0, high=1.0, low_open=True, high_open=True,
                               what="a duty cycle in (0, 1)")
    if not ok or start is None or mag is None or any(v is None for v in kw.values()):
        return None
    return FaultSignal(shape, start, mag, **kw)


def _read_operating_point(ck: Checker, p: tuple[Any, ...], n: int, C: np.ndarray, m: int = 1
                          ) -> OperatingPoint | None:
    """operating_point: {u, x, y} of a partial model of order n (C its p x n output matrix, m inputs):
    x defaults to zeros, y to C x0; u and y are numbers with one input / output, else m- / p-vectors."""
    d = ck.section(p, ("partial_models", "*", "operating_point"))
    if d is None or "u" not in d:
        return None
    u0 = ck.number(p + ("u",), what="the operating point's input u0") if m == 1 \
        else _read_vector(ck, p + ("u",), m, "input", " (u0, one per input)")
    x0 = np.zeros(n) if "x" not in d else _read_vector(ck, p + ("x",), n, "state", " (x0, the model's order)")
    if x0 is None:
        return None
    if C.shape[0] == 1:
        y0 = ck.number(p + ("y",), what="the operating point's output y0") if "y" in d \
            else float(C[0] @ x0)
    else:
        y0 = _read_vector(ck, p + ("y",), C.shape[0], "output", " (y0, one per output)") if "y" in d \
            else C @ x0
    if u0 is None or y0 is None:
        return None
    return OperatingPoint(u0, x0, y0)


def _read_x0(ck: Checker, p: tuple[Any, ...], models: tuple[PartialModel, ...] | None) -> tuple[np.ndarray, ...] | None:
    return _read_per_model(ck, p, models, "initial state")


def _read_vector(ck: Checker, p: tuple[Any, ...], n: int, noun: str, whose: str = "") -> np.ndarray | None:
    """n finite numbers at ``p`` (a bare number when n = 1); one located problem otherwise."""
    row = ck.get(p)
    if is_number(row) and n == 1:
        vals = [ck.number(p, what=f"a finite {noun}")]
    elif not isinstance(row, list) or len(row) != n:
        ck.fail(p, f"is {kind(row)}", f"{plural(n, noun)}{whose}")
        return None
    else:
        vals = [ck.number(p + (j,), what=f"a finite {noun}") for j in range(n)]
    return None if None in vals else np.array(vals, dtype=float)


def _read_per_model(ck: Checker, p: tuple[Any, ...], models: tuple[PartialModel, ...] | None,
                    noun: str) -> tuple[np.ndarray, ...] | None:
    """One list of n_i finite numbers per partial model (a number for n_i = 1), e.g. x0."""
    value = ck.get(p)
    if models is None:
        return None
    what = f"one list of {noun}s per partial model, of sizes " + ", ".join(str(m.n) for m in models)
    if not isinstance(value, list) or len(value) != len(models):
        ck.fail(p, f"is {kind(value)}", what)
        return None
    out = []
    ok = True
    for i, m in enumerate(models):
        row = _read_vector(ck, p + (i,), m.n, noun, f" of partial model {i}")
        if row is None:
            ok = False
            continue
        out.append(row)
    return tuple(out) if ok else None
