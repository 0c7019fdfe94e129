"""Stage 1: YAML text -> validated, typed :class:`Spec`.

Every problem is collected with its YAML position and reported together, in the
form ``FILE:LINE:COL: <field path>: <what is wrong>, expected <what>``. The keys
and their meanings are documented in ``docs/spec.md``.
"""
from __future__ import annotations

import hashlib
import keyword
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import Problem, SpecError
from .identify.settings import IdentificationSpec, read_identification
# The documented size limits (docs/spec.md) and choices are the key registry's, re-exported here.
# Beyond the limits the LMI design is slow and the generated tables large; they are refused.
from .keys import (C_KEYWORDS, COMPENSATION_MODES, DEFAULT_MAX_HOLD, FAULT_SHAPES, MAX_MODELS, MAX_NAME,  # noqa: F401
                   MAX_ORDER, MAX_STEPS, MAX_UNIT, PRECISIONS, SHAPE_PARAMS, SYNTHESES, UNIT_KEYS, spec_key_sets,
                   spec_required_what)
from .model import OperatingPoint, PartialModel, augmented_modes, augmented_pair, pbh_unreachable
from .plant.reader import NonlinearPlantSpec, read_plant
from .validate import (DOCUMENT, MISSING, Checker, dotted, is_finite, is_number, kind, number_text, oneline,
                       plural, suggestion, to_float)
from .validate import unknown_keys  # noqa: F401  (re-exported: mmdesign.spec.unknown_keys)
from .keys import CRITERIA, CRITERION_KEYS, DEFAULT_CRITERION, DEFAULT_TRANSFER, SUPERVISOR_KEYS, TRANSFERS
from .keys import FAULT_VARIATION_DEFAULT, KIND_KEYS, OBSERVER_KINDS
from .yamlpos import YamlSyntaxError, load_located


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
    synthesis: str = "auto"  # 'auto': the full LMIs while fast, lmi_reduced above (design/synthesis.py)
    kind: str = "uimo"  # uimo | pimo | filtered (design/pimo.py)
    fault_variation: float = FAULT_VARIATION_DEFAULT  # filtered: sigma_w / sigma_v
    disturbance_input: tuple[np.ndarray, ...] | None = None  # filtered: B_d,i, one per partial model


@dataclass(frozen=True)
class ControllerSpec:
    """LQ weights of the augmented pairs (A_ai, B_ai), eq. (5), and actuator limits."""

    Q: tuple[np.ndarray, ...]  # one (n_i+1)x(n_i+1) weight per partial model
    R: float
    u_min: float
    u_max: float
    u_initial: float
    input_limit: float = 1e9  # |y_meas| or |y_ref| beyond it is an invalid input, like NaN
    max_hold: int = DEFAULT_MAX_HOLD  # consecutive invalid samples after which u = u_safe, SENSOR_LOST
    u_safe: float | None = None  # the safe input of a lost sensor or a corrupted state; None: u_min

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
    description: str = ""
    disturbance: FaultSignal | None = None  # d(k), added to the plant's input u(k), unmeasured
    ramps: tuple[int, ...] = ()  # per reference entry: samples to reach y_c linearly (0: a step)

    def reference_signal(self) -> np.ndarray:
        """y_c(k), k = 0..steps-1: from the [k_start, y_c] list, piecewise constant, except that an entry
        [k_start, y_c, ramp] moves linearly from the value before k_start to y_c, reaching it at
        k_start + ramp - 1."""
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

    def fault_signal(self) -> np.ndarray:
        """f(k), k = 0..steps-1."""
        k = np.arange(self.steps)
        return self.fault.value(k) if self.fault else np.zeros(self.steps)

    def disturbance_signal(self) -> np.ndarray:
        """d(k), k = 0..steps-1: the unmeasured input disturbance (zero without one)."""
        k = np.arange(self.steps)
        return self.disturbance.value(k) if self.disturbance else np.zeros(self.steps)

    def noise_signal(self) -> np.ndarray:
        """White Gaussian measurement noise, reproducible from ``seed``."""
        rng = np.random.default_rng(self.seed)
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
    F: float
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

    def scenario(self, name: str) -> Scenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise KeyError(name)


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
    models = _read_models(ck)
    if models is not None and T is not None:
        _check_stabilisable(ck, models, T)
    activation = _read_activation(ck, models)
    F = None
    if ck.section(("fault",), ("fault",)) is not None:
        F = ck.number(("fault", "F"), what="a finite number F")
        if F is not None and F == 0.0:
            ck.fail(("fault", "F"), "is 0, which violates the rank condition (31)", "a nonzero F")
            F = None
    observer = _read_observer(ck, models)
    controller = _read_controller(ck, models)
    supervisor = _read_supervisor(ck)
    scenarios = _read_scenarios(ck, models) if "scenarios" in d else ()
    detector = _read_detector(ck) if "detector" in d else DetectorSpec()
    units = _read_units(ck) if "units" in d else Units()
    campaign, campaign_ok = _read_campaign(ck, models) if "campaign" in d else (None, True)
    parts = (name, T, models, activation, F, observer, controller, supervisor, scenarios, precision, compensation,
             detector, units)
    plant, identification, extra_ok = _read_plant_sections(ck, text, activation)
    if any(p is None for p in parts) or not extra_ok or not campaign_ok:
        return None
    return Spec(name, T, models, activation, F, observer, controller, supervisor, scenarios,  # type: ignore[arg-type]
                precision=precision, compensation=compensation, source=file, sha256=sha256,  # type: ignore[arg-type]
                plant=plant, identification=identification, detector=detector,  # type: ignore[arg-type]
                units=units, campaign=campaign)  # type: ignore[arg-type]


def _read_campaign(ck: Checker, models: tuple[PartialModel, ...] | None) -> tuple[Any, bool]:
    """The optional campaign: section: its scenarios (read as the spec's), settle, phases, tolerances."""
    from .campaign_spec import CampaignSpec, read_campaign_extras

    if ck.section(("campaign",), ("campaign",)) is None:
        return None, False
    sec = ck.get(("campaign",))
    scenarios = _read_scenarios(ck, models, ("campaign", "scenarios")) if "scenarios" in sec else ()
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


def _read_models(ck: Checker) -> tuple[PartialModel, ...] | None:
    value = ck.get(("partial_models",))
    if value is MISSING:
        return None
    what = f"a list of 1 to {MAX_MODELS} partial models, each a mapping {{A, B, C}}"
    if not isinstance(value, list) or not value:
        ck.fail(("partial_models",), f"is {kind(value)}", what)
        return None
    if len(value) > MAX_MODELS:
        ck.fail(("partial_models",), f"has {len(value)} partial models, beyond the limit", what)
        return None
    models: list[PartialModel] = []
    for i in range(len(value)):
        p = ("partial_models", i)
        d = ck.section(p, ("partial_models", "*"))
        if d is None:
            continue
        label = ck.string(p + ("name",), "a label (a string)") if "name" in d else None
        A = ck.matrix(p + ("A",), "a square matrix A_i (a list of rows)")
        B = ck.matrix(p + ("B",), "a column B_i with one row per state (SISO: one input)", flat="column")
        C = ck.matrix(p + ("C",), "a row C_i with one entry per state (SISO: one output)", flat="row")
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
        if B is None:
            ok = False
        elif B.shape[1] != 1:
            if B.shape[0] == 1 and B.shape[1] == n:
                ck.fail(p + ("B",), f"is a row of {n} entries",
                        f"a column [[b_1], ..., [b_{n}]] (one input; the method is SISO)")
            else:
                ck.fail(p + ("B",), f"has {B.shape[1]} input columns", "one input column (the method is SISO)")
            ok = False
        elif n is not None and B.shape[0] != n:
            ck.fail(p + ("B",), f"has {plural(B.shape[0], 'row')} where A has {n}", f"{n} rows, one per state")
            ok = False
        if C is None:
            ok = False
        elif C.shape[0] != 1:
            if C.shape[1] == 1 and C.shape[0] == n and n > 1:
                ck.fail(p + ("C",), f"is a column of {n} entries", f"a row [[c_1, ..., c_{n}]] (one output)")
            else:
                ck.fail(p + ("C",), f"has {C.shape[0]} output rows", "one output row (the method is SISO)")
            ok = False
        elif n is not None and C.shape[1] != n:
            ck.fail(p + ("C",), f"has {plural(C.shape[1], 'column')} where A has {n}",
                    f"{n} columns, one per state")
            ok = False
        op, x_init = None, None
        if ok and n is not None and "operating_point" in d:
            op = _read_operating_point(ck, p + ("operating_point",), n, C[0])
            ok = op is not None
        if ok and n is not None and "initial_state" in d:
            x_init = _read_vector(ck, p + ("initial_state",), n, "initial state", " (the model's order)")
            ok = x_init is not None
        if ok and A is not None and B is not None and C is not None:
            models.append(PartialModel(A, B[:, 0].copy(), C[0].copy(), label, op, x_init))
    return tuple(models) if len(models) == len(value) else None


def _read_activation(ck: Checker, models: tuple[PartialModel, ...] | None) -> Activation | None:
    base = ("activation",)
    if ck.section(base, base) is None:
        return None
    ok = ck.complete(base, base)
    var = ck.get(base + ("variable",))
    if var is not MISSING and var != "u":
        ck.fail(base + ("variable",), f"is {kind(var)}", "'u' (the applied input u(k-1))")
        ok = False
    centers = ck.get(base + ("centers",))
    cs: list[float] = []
    if centers is MISSING:
        pass
    elif not isinstance(centers, list) or not centers:
        ck.fail(base + ("centers",), f"is {kind(centers)}", "a list of centers c_i, one per partial model")
        ok = False
    else:
        for i in range(len(centers)):
            c = ck.number(base + ("centers", i), what="a center c_i (a finite number, in the units of u)")
            if c is None:
                ok = False
            elif c in cs:
                ck.fail(base + ("centers", i), f"duplicates center {c:g}", "distinct centers")
                ok = False
            else:
                cs.append(c)
        if models is not None and len(centers) != len(models):
            ck.fail(base + ("centers",), f"has {len(centers)} centers for {len(models)} partial models",
                    f"{len(models)} centers, one per partial model")
            ok = False
    sigma = ck.number(base + ("sigma",), low=0.0, low_open=True, what="a dispersion sigma > 0")
    if sigma is not None and not (0.0 < sigma * sigma < math.inf and sigma * sigma >= 2.2250738585072014e-308):
        # (nu - c)^2 / sigma^2 in (3) would divide by zero or infinity
        ck.fail(base + ("sigma",), f"is {number_text(sigma)}, whose square is not a normal float",
                "a dispersion sigma in [1e-154, 1e154]")
        sigma = None
    if not ok or sigma is None:
        return None
    return Activation("u", tuple(cs), sigma)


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
    if refused or variation is None:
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
    return ObserverSpec(alpha, synthesis, kind_, variation, disturbance) if synthesis is not None else None


def _weight(value: Any, size: int) -> np.ndarray | None:
    """One LQ weight of size ``size`` from a scalar, a diagonal, a full matrix or {state, integral}."""
    if is_number(value):
        return to_float(value) * np.eye(size)
    if isinstance(value, dict) and set(value) == {"state", "integral"}:
        if not (is_number(value["state"]) and is_number(value["integral"])):
            return None
        return np.diag([to_float(value["state"])] * (size - 1) + [to_float(value["integral"])])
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


def _read_controller(ck: Checker, models: tuple[PartialModel, ...] | None) -> ControllerSpec | None:
    base = ("controller",)
    if ck.section(base, base) is None:
        return None
    ok = ck.complete(base, base)
    Qs: list[np.ndarray | None] = []
    qv = ck.get(base + ("Q",))
    what_q = ("a weight per augmented model (size n_i+1): a number, a diagonal list, a full matrix, "
              "{state: q, integral: q}, or a list of these with one per partial model")
    if models is None or qv is MISSING:
        ok = False
    else:
        shared = [_weight(qv, m.n + 1) for m in models]
        if all(q is not None for q in shared):
            Qs = shared
            paths = [base + ("Q",)] * len(models)
        elif isinstance(qv, list) and len(qv) == len(models):
            paths = [base + ("Q", i) for i in range(len(models))]
            for i, m in enumerate(models):
                q = _weight(qv[i], m.n + 1)
                if q is None:
                    ck.fail(paths[i], f"is {kind(qv[i])}, which does not fit partial model {i} (n = {m.n})",
                            what_q)
                Qs.append(q)
        else:
            sizes = ", ".join(str(m.n + 1) for m in models)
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
    rv = ck.get(base + ("R",))
    R = None
    if rv is not MISSING:
        r = rv
        if isinstance(r, list) and len(r) == 1:  # [r] or [[r]]: a 1x1 matrix
            r = r[0][0] if isinstance(r[0], list) and len(r[0]) == 1 else r[0]
        if isinstance(rv, list) and not is_number(r):
            ck.fail(base + ("R",), f"is {kind(rv)}, not a 1x1 matrix", "R > 0 (one input: a positive finite number)")
        elif not is_finite(r):
            ck.fail(base + ("R",), f"is {kind(r)}", "R > 0 (one input: a positive finite number)")
        elif r <= 0:
            ck.fail(base + ("R",), f"is {number_text(r)}, not positive definite", "R > 0")
        else:
            R = to_float(r)
    u_min = ck.number(base + ("u_min",), what="a finite lower input limit")
    u_max = ck.number(base + ("u_max",), what="a finite upper input limit")
    u0 = ck.number(base + ("u_initial",), what="a finite initial input")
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
        u_safe = ck.number(base + ("u_safe",), what="a finite safe input within [u_min, u_max]")
        if u_safe is None:
            ok = False
    if u_min is not None and u_max is not None and u_min >= u_max:
        ck.fail(base + ("u_max",), f"u_max = {u_max:g} is not above u_min = {u_min:g}", "u_min < u_max")
        ok = False
    elif u0 is not None and u_min is not None and u_max is not None and not u_min <= u0 <= u_max:
        ck.fail(base + ("u_initial",), f"is {u0:g}, outside the limits", f"u_initial in [{u_min:g}, {u_max:g}]")
        ok = False
    if u_safe is not None and u_min is not None and u_max is not None and u_min < u_max \
            and not u_min <= u_safe <= u_max:
        ck.fail(base + ("u_safe",), f"is {u_safe:g}, outside the limits", f"u_safe in [{u_min:g}, {u_max:g}]")
        ok = False
    if not ok or None in (R, u_min, u_max, u0, limit, max_hold) or len(Qs) != len(models or ()):
        return None
    return ControllerSpec(tuple(Qs), R, u_min, u_max, u0, limit, max_hold, u_safe)  # type: ignore[arg-type]


def _check_stabilisable(ck: Checker, models: tuple[PartialModel, ...], T: float) -> None:
    """Every augmented pair (A_ai, B_ai) of eq. (5) stabilisable: the PBH test of mmdesign.model
    on the modes on or outside the unit circle."""
    for i, m in enumerate(models):
        p = ("partial_models", i)
        with np.errstate(all="ignore"):
            A, B = augmented_pair(m, T)
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
                ck.fail(p, f"the augmented pair (A_a{i}, B_a{i}) overflows (T C_i A_i is not finite)",
                        "entries of A_i, B_i, C_i and T of moderate size")
                continue
            try:
                modes = augmented_modes(m)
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
                    ck.fail(p, f"{m.label(i)}: the augmented pair (A_a{i}, B_a{i}) cannot be stabilised (mode z = {z} "
                            "is not reachable; at z = 1 this means zero DC gain C_i (I - A_i)^-1 B_i = 0)",
                            "a stabilisable augmented pair (nonzero DC gain, unstable modes reachable)")
                    break


def _read_scenarios(ck: Checker, models: tuple[PartialModel, ...] | None,
                    base: tuple[str, ...] = ("scenarios",)) -> tuple[Scenario, ...] | None:
    """The list of scenarios at ``base`` (``scenarios``, or ``campaign.scenarios``)."""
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
        ref = _read_reference(ck, p + ("reference",), steps)
        fault = disturbance = None
        if sc.get("fault") is not None:
            fault = _read_fault(ck, p + ("fault",), steps)
            good = good and fault is not None
        if sc.get("disturbance") is not None:
            disturbance = _read_fault(ck, p + ("disturbance",), steps, ("scenarios", "*", "disturbance"))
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


def _read_reference(ck: Checker, p: tuple[Any, ...], steps: int | None
                    ) -> tuple[tuple[tuple[int, float], ...], tuple[int, ...]] | None:
    """The reference list: ([k_start, y_c] pairs, the ramp of each entry in samples, 0 for a step)."""
    value = ck.get(p)
    if value is MISSING:
        return None
    what = "a list of [k_start, y_c] pairs (or [k_start, y_c, ramp]) with increasing k_start, the first at k = 0"
    if is_number(value):  # a constant reference
        y = ck.number(p, what="a finite reference value y_c")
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
        y = ck.number(p + (j, 1), what="a finite reference value y_c")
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


def _read_fault(ck: Checker, p: tuple[Any, ...], steps: int | None,
                pattern: tuple[str, ...] = ("scenarios", "*", "fault")) -> FaultSignal | None:
    """A fault signal (``fault``), or an input disturbance of the same shapes (``disturbance``)."""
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
    mag = ck.number(p + ("magnitude",), what="a finite fault magnitude")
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


def _read_operating_point(ck: Checker, p: tuple[Any, ...], n: int, C: np.ndarray) -> OperatingPoint | None:
    """operating_point: {u, x, y} of a partial model of order n: x defaults to zeros, y to C x0."""
    d = ck.section(p, ("partial_models", "*", "operating_point"))
    if d is None or "u" not in d:
        return None
    u0 = ck.number(p + ("u",), what="the operating point's input u0")
    x0 = np.zeros(n) if "x" not in d else _read_vector(ck, p + ("x",), n, "state", " (x0, the model's order)")
    if x0 is None:
        return None
    y0 = ck.number(p + ("y",), what="the operating point's output y0") if "y" in d \
        else float(C @ x0)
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
