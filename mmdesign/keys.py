"""Every spec key, described once: type, range, default, meaning and the paper's symbol.

This registry is the one source of the spec's keys. From it

* the checker takes the required and optional keys of every section and the text of a
  "missing key" problem (:func:`key_sets`, :func:`required_what`);
* ``mmdesign schema`` writes a JSON Schema, draft 2020-12 (:func:`json_schema`), shipped as
  ``mmdesign/spec.schema.json`` for the editor;
* the key tables of ``docs/spec.md`` are generated (:func:`markdown_tables`).

A schema cannot express everything that ``mmdesign check`` verifies: sizes that depend on
the orders n_i, indices that must fall within a run, values tied to other values, and the
properties of the matrices (symmetry, definiteness, stabilisability). Such checks are
named in :attr:`Key.check_only` and in the schema's descriptions; ``check`` stays the
authority. This module imports nothing from mmdesign, so that every reader may use it.
"""
from __future__ import annotations

import json
import keyword
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

# Documented size limits (docs/spec.md). Beyond them the LMI design is slow and the generated
# tables large; they are refused rather than attempted.
MAX_MODELS = 16
MAX_ORDER = 8
MAX_STEPS = 1_000_000
MAX_NAME = 31
MAX_INPUTS = 8  # m: inputs u (columns of B_i)
MAX_OUTPUTS = 8  # p: measured outputs y (rows of C_i)
MAX_SCENARIO_NAME = 64
MAX_SEED = 2**32 - 1
MAX_PLANT_STATES = 32
MAX_RK_STEPS = 10_000
DEFAULT_TOLERANCE = 1e-10  # cvodes abstol and reltol
DEFAULT_RK_STEPS = 4
DEFAULT_MAX_HOLD = 50  # controller.max_hold: lost samples in a row before u_safe

C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int "
    "long register restrict return short signed sizeof static struct switch typedef union unsigned void "
    "volatile while _Bool _Complex _Imaginary main".split()
)
FAULT_SHAPES = ("step", "ramp", "sine", "intermittent")
COMPENSATION_MODES = ("always", "gated", "off")
PRECISIONS = ("double", "float")
SYNTHESES = ("auto", "lmi", "structured", "lmi_reduced")
OBSERVER_KINDS = ("uimo", "pimo", "filtered")
KIND_KEYS: dict[str, frozenset[str]] = {
    "uimo": frozenset({"synthesis"}),
    "pimo": frozenset({"harmonics"}),
    "filtered": frozenset({"fault_variation", "disturbance_input", "harmonics"}),
}
"""The observer keys each kind uses besides kind and decay_rate; another is refused with its line."""
FAULT_VARIATION_DEFAULT = 0.15
MAX_HARMONICS = 8  # observer.harmonics: oscillators of at most 2 states each
INTEGRATORS = ("cvodes", "rk")
INITIALS = ("arx", "spec")
SHAPE_PARAMS = {"step": (), "ramp": ("duration",), "sine": ("period",), "intermittent": ("period", "duty")}
"""The optional fault parameters that each shape uses (the others are refused)."""
CRITERIA = ("activation", "prediction", "fictitious_reference", "blend")
DEFAULT_CRITERION = "activation"  # chosen by measurement: docs/spec.md, "supervisor"
TRANSFERS = ("bumpless", "none")
DEFAULT_TRANSFER = "bumpless"
CRITERION_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "activation": (frozenset(), frozenset({"hysteresis", "dwell"})),
    "prediction": (frozenset({"zeta", "beta", "delta"}), frozenset({"hysteresis", "dwell"})),
    "fictitious_reference": (frozenset({"zeta", "beta", "delta"}), frozenset({"hysteresis", "dwell"})),
    "blend": (frozenset(), frozenset()),
}
"""The supervisor keys each criterion uses, (required, optional); criterion and transfer go with all."""

NAME_PATTERN = "^[A-Za-z][A-Za-z0-9_]*$"
SCENARIO_NAME_PATTERN = "^[A-Za-z0-9_][A-Za-z0-9_.\\-]*$"
SIGMA_MIN = 1.4916681462400413e-154  # sigma^2 is the smallest normal float, 2.2e-308
SIGMA_MAX = 1.3407807929942596e154  # sigma^2 is the largest float
FLOAT_MAX = 1.7976931348623157e308

NO_DEFAULT = object()


@dataclass(frozen=True)
class Key:
    """One key of a spec section.

    ``schema`` is the JSON Schema of the value (for a section, built from ``keys``);
    ``type`` its short form for the documentation. ``keys`` are the keys of a mapping
    value, ``item_keys`` those of each item of a list value. ``expected`` is what the
    checker says a missing required key holds. ``check_only`` says what ``mmdesign check``
    verifies about the value beyond the schema.
    """

    name: str
    type: str
    meaning: str
    schema: dict[str, Any] = field(default_factory=dict)
    required: bool = False
    default: Any = NO_DEFAULT
    default_doc: str = ""
    symbol: str = ""
    expected: str = ""
    check_only: str = ""
    keys: tuple[Key, ...] = ()
    item_keys: tuple[Key, ...] = ()
    conditions: tuple[dict[str, Any], ...] = ()  # extra allOf entries of the section's object schema

    def default_text(self) -> str:
        if self.default_doc:
            return self.default_doc
        if self.default is NO_DEFAULT:
            return "-"
        return "`" + (json.dumps(self.default) if not isinstance(self.default, str) else self.default) + "`"


# --------------------------------------------------------------------------- value helpers

def _num(**bounds: float) -> dict[str, Any]:
    """A finite number with optional JSON Schema bounds (minimum, exclusiveMinimum, ...)."""
    return {"$ref": "#/$defs/number", **bounds}


def _int(low: int, high: int) -> dict[str, Any]:
    return {"type": "integer", "minimum": low, "maximum": high}


def _enum(choices: tuple[str, ...]) -> dict[str, Any]:
    return {"enum": list(choices)}


def _choice_type(choices: tuple[str, ...]) -> str:
    return ", ".join(f"`{c}`" for c in choices[:-1]) + f" or `{choices[-1]}`" if len(choices) > 1 else f"`{choices[0]}`"


STRING = {"type": "string"}
EXPRESSION = {"anyOf": [{"type": "string", "minLength": 1, "maxLength": 10_000}, {"$ref": "#/$defs/number"}]}
NAMES = {"pattern": NAME_PATTERN}

DEFS: dict[str, Any] = {
    "number": {"type": "number", "minimum": -FLOAT_MAX, "maximum": FLOAT_MAX,
               "description": "A finite number (YAML integer or float; not a boolean, string, null or .inf)."},
    "matrix": {
        "description": "A matrix: a number (1x1), a flat list of numbers, or a list of rows of numbers.",
        "anyOf": [{"$ref": "#/$defs/number"},
                  {"type": "array", "minItems": 1, "maxItems": MAX_ORDER, "items": {"$ref": "#/$defs/number"}},
                  {"type": "array", "minItems": 1, "maxItems": MAX_ORDER,
                   "items": {"type": "array", "minItems": 1, "maxItems": MAX_ORDER,
                             "items": {"$ref": "#/$defs/number"}}}]},
    "weight": {
        "description": "One LQ weight: q (q I), {state, integral} (diag(q_x, ..., q_x, q_e)), a diagonal list "
                       "or a full matrix.",
        "anyOf": [{"$ref": "#/$defs/number", "minimum": 0},
                  {"type": "object", "required": ["state", "integral"], "additionalProperties": False,
                   "properties": {"state": {"$ref": "#/$defs/number", "minimum": 0},
                                  "integral": {"$ref": "#/$defs/number", "minimum": 0}}},
                  {"type": "array", "minItems": 2, "maxItems": MAX_ORDER + MAX_OUTPUTS,
                   "items": {"$ref": "#/$defs/number", "minimum": 0}},
                  {"type": "array", "minItems": 2, "maxItems": MAX_ORDER + MAX_OUTPUTS,
                   "items": {"type": "array", "minItems": 2, "maxItems": MAX_ORDER + MAX_OUTPUTS,
                             "items": {"$ref": "#/$defs/number"}}}]},
}


def _mapping(name: str, meaning: str, keys: tuple[Key, ...], **kw: Any) -> Key:
    return Key(name, kw.pop("type", "mapping"), meaning, keys=keys, **kw)


# --------------------------------------------------------------------------- the sections

PARTIAL_MODEL = (
    Key("A", "matrix", "the state matrix of x_i(k+1) = A_i x_i(k) + B_i u(k), eq. (1): n_i x n_i, "
        f"1 <= n_i <= `MAX_ORDER` = {MAX_ORDER}", {"$ref": "#/$defs/matrix"}, required=True, symbol="A_i",
        expected="the state matrix A_i (a list of rows)",
        check_only="square; rows of equal length"),
    Key("B", "matrix n_i x m", "the input matrix, n_i x m: one row per state, one column per input u_1..u_m "
        f"(1 <= m <= `MAX_INPUTS` = {MAX_INPUTS}, the same m in every partial model); with one input a flat list "
        "`[b_1, ..., b_n]` is read as the column", {"anyOf": [{"$ref": "#/$defs/number"},
                              {"type": "array", "minItems": 1, "maxItems": MAX_ORDER, "items": {"$ref": "#/$defs/number"}},
                              {"type": "array", "minItems": 1, "maxItems": MAX_ORDER,
                               "items": {"type": "array", "minItems": 1, "maxItems": MAX_INPUTS,
                                         "items": {"$ref": "#/$defs/number"}}}]},
        required=True, symbol="B_i", expected="the input matrix B_i (n_i x m)",
        check_only="n_i rows, as A_i; the same m columns in every partial model"),
    Key("C", "matrix p x n_i", "the output matrix, p x n_i: one row per measured output y_1..y_p, one column per "
        f"state (1 <= p <= `MAX_OUTPUTS` = {MAX_OUTPUTS}, the same p in every partial model); with one output a "
        "flat list `[c_1, ..., c_n]` is read as the row",
        {"anyOf": [{"$ref": "#/$defs/number"},
                   {"type": "array", "minItems": 1, "maxItems": MAX_ORDER, "items": {"$ref": "#/$defs/number"}},
                   {"type": "array", "minItems": 1, "maxItems": MAX_OUTPUTS,
                    "items": {"type": "array", "minItems": 1, "maxItems": MAX_ORDER,
                              "items": {"$ref": "#/$defs/number"}}}]},
        required=True, symbol="C_i", expected="the output matrix C_i (p x n_i)",
        check_only="n_i columns, as A_i; the same p rows in every partial model"),
    Key("name", "string", "a label: messages, warnings and plots name the model by it (`partial model 2 'high'`)",
        STRING),
    Key("operating_point", "mapping {u, x, y}", "the point (u0, x0, y0) about which the model is a linearisation, in "
        "the plant's absolute coordinates: x_i(k+1) = x0 + A_i (x_i(k) - x0) + B_i (u(k) - u0), y_i(k) = y0 + "
        "C_i (x_i(k) - x0); see below", {"type": "object"}, default_doc="none: x_i(k+1) = A_i x_i + B_i u, "
        "y_i = C_i x_i (the paper's form)", symbol="(u0_i, x0_i, y0_i)", keys=(
            Key("u", "number, or m numbers", "u0, the input of the operating point, in units of u (one per input "
                "with m > 1)", {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                                                   "items": _num()}]}, required=True,
                symbol="u0_i", expected="the operating point's input u0", check_only="m entries when a list"),
            Key("x", "list of n_i numbers", "x0, the state of the operating point (an equilibrium of the model at "
                "u0); a bare number for n_i = 1", {"anyOf": [_num(), {"type": "array", "minItems": 1,
                                                                    "maxItems": MAX_ORDER, "items": _num()}]},
                default_doc="zeros: the states are deviations from the operating point", symbol="x0_i",
                check_only="n_i entries"),
            Key("y", "number, or p numbers", "y0, the output of the operating point, in units of y (one per output "
                "with p > 1)", {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_OUTPUTS,
                                                   "items": _num()}]},
                default_doc="C_i x0", symbol="y0_i", check_only="p entries when a list"),
        )),
    Key("initial_state", "list of n_i numbers", "x_i(0) of the scenarios that give no `x0`, in the model's own "
        "coordinates (the plant's absolute ones for a model at an operating point); a bare number for n_i = 1",
        {"anyOf": [_num(), {"type": "array", "minItems": 1, "maxItems": MAX_ORDER, "items": _num()}]},
        default_doc="zeros", symbol="x_i(0)", check_only="n_i entries"),
)

ACTIVATION = (
    Key("variable", "`u`", "the decision variable: the applied input u(k-1) (the only one supported)",
        {"const": "u"}, required=True, symbol="nu, eq. (3)", expected="'u'"),
    Key("centers", "list of numbers (m = 1) or of m-vectors", "the centers, one per partial model, in the order of "
        "`partial_models`, all distinct, in units of u; with m > 1 inputs each center is a list of m numbers, a point "
        "of R^m", {"type": "array", "minItems": 1, "maxItems": MAX_MODELS, "uniqueItems": True,
                   "items": {"anyOf": [{"$ref": "#/$defs/number"},
                                       {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                                        "items": {"$ref": "#/$defs/number"}}]}},
        required=True, symbol="c_i, eq. (3)", expected="one activation center per partial model",
        check_only="one center per partial model; m numbers each when m > 1"),
    Key("sigma", "number > 0, or m numbers > 0", "the dispersion, in units of u; with m > 1 inputs a number (the same "
        "for every input) or a list of m dispersions, one per input (a Gaussian in R^m with diagonal covariance); "
        "sigma^2 must be a normal float (about 1e-154 <= sigma <= 1e154)",
        {"anyOf": [_num(minimum=SIGMA_MIN, maximum=SIGMA_MAX),
                   {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                    "items": _num(minimum=SIGMA_MIN, maximum=SIGMA_MAX)}]}, required=True, symbol="sigma, eq. (3)",
        expected="the activation dispersion sigma > 0", check_only="m entries when a list"),
)

FAULT = (
    Key("F", "number != 0, or a p x q matrix of rank q", "the gain of the sensor faults f(k) in y(k): a number for one "
        "output and one fault (nonzero), else a p x q matrix, one row per output and one column per sensor fault "
        "f_1..f_q, of full column rank q <= p (the rank condition (31); F = I for one fault per sensor)",
        {"anyOf": [_num(**{"not": {"const": 0}}),
                   {"type": "array", "minItems": 1, "maxItems": MAX_OUTPUTS,
                    "items": {"type": "array", "minItems": 1, "maxItems": MAX_OUTPUTS,
                              "items": {"$ref": "#/$defs/number"}}}]},
        required=True, symbol="F, eq. (7)", expected="the sensor fault gain F (nonzero, or p x q of rank q)",
        check_only="p rows, as C_i; rank q"),
)

OBSERVER = (
    Key("decay_rate", "number in (0, 0.5), or `max`", "the decay rate of Theorem 1; `max` bisects for the largest "
        "certified one (bounded by (1 - rho^2)/2, rho the largest pole modulus of the A_i)",
        {"anyOf": [_num(exclusiveMinimum=0, exclusiveMaximum=0.5), {"const": "max"}]}, required=True,
        symbol="alpha, Theorem 1", expected="a decay rate in (0, 0.5) or 'max'"),
    Key("synthesis", _choice_type(SYNTHESES),
        "how the gains are computed: the LMIs (23)-(24) in full (the paper's formulation), the structured "
        "solution (W-bar = 0, X-bar from Lyapunov equations), or the same LMIs with a block-diagonal X-bar in "
        "small exact cones (fast for large Nm; docs/method.md, \"Design-time reformulations\"). `auto` runs "
        "`lmi` while Nm^2 (n+1)^2 <= 441, where one full solve took under 1 s, and `lmi_reduced` above "
        "(docs/benchmarks.md, \"Where auto switches\"); `design` prints which ran and why",
        _enum(SYNTHESES), default="auto", symbol="eqs. (23)-(24)"),
    Key("kind", _choice_type(OBSERVER_KINDS), "the multiobserver: the paper's unknown-input one (`uimo`, f-hat "
        "from y(k) at once), the proportional-integral one it compares with (`pimo`), or `filtered`, a PI "
        "multiobserver whose gain minimises the certified RMS gain from measurement noise to f-hat - f "
        "(docs/method.md, \"Observer kinds\"); `synthesis` is for `uimo`, `fault_variation` and "
        "`disturbance_input` for `filtered`, `harmonics` for `pimo` and `filtered`",
        _enum(OBSERVER_KINDS), default="uimo", symbol="eq. (25) with E-bar = 0 for pimo, filtered"),
    Key("fault_variation", "number > 0", "`filtered` only: the expected change of the fault per sample, as a "
        "multiple of the noise's standard deviation. Small filters more and follows a fault more slowly; "
        "large approaches the `uimo`", _num(exclusiveMinimum=0, maximum=1e6),
        default_doc=f"`{FAULT_VARIATION_DEFAULT}`", symbol="sigma_w / sigma_v"),
    Key("disturbance_input", "one list per partial model (sizes n_i)", "`filtered` only: the direction B_d,i in which "
        "a white process disturbance enters each x_i (its standard deviation per sample that of the noise); the "
        "gain then also minimises what it does to f-hat", {"type": "array", "minItems": 1, "maxItems": MAX_MODELS,
                                                           "items": {"anyOf": [_num(), {"type": "array",
                                                                                        "items": _num()}]}},
        default_doc="none", symbol="B_d", check_only="one list of n_i numbers per partial model"),
    Key("harmonics", "list of numbers >= 2 (samples)", "`pimo` and `filtered`: the periods of sinusoidal "
        "disturbances that enter the plant's states along `disturbance_input` (or the input, B_i, without it), as "
        "the scenarios' `disturbance` does. Each adds an oscillator w(k+1) = R(2 pi / period) w(k) to the "
        "observer, so the harmonic is estimated instead of being taken for a sensor fault; `design` refuses "
        "(exit 3) a period the sensor cannot tell from the fault (docs/method.md, \"Harmonic disturbances\")",
        {"type": "array", "minItems": 1, "maxItems": MAX_HARMONICS, "uniqueItems": True,
         "items": _num(minimum=2, maximum=MAX_STEPS)},
        default_doc="none", symbol="w, R(2 pi / period)",
        check_only=f"distinct periods, at most {MAX_HARMONICS}"),
)

CONTROLLER = (
    Key("Q", "weight(s), see below", "the LQ state weight of each augmented pair [x_i; e_i], size n_i + 1 (n_i + p_t "
        "with p_t tracked outputs, one integrator each), symmetric positive semidefinite", {"anyOf": [{"$ref": "#/$defs/weight"},
                                                      {"type": "array", "minItems": 1, "maxItems": MAX_MODELS,
                                                       "items": {"$ref": "#/$defs/weight"}}]},
        required=True, symbol="Q_i, eq. (6)", expected="the LQ state weights",
        check_only="size n_i + p_t per model; symmetric positive semidefinite"),
    Key("R", "number > 0 (also `[r]` or `[[r]]`), or m x m", "the LQ input weight: a number (r I with m inputs), a "
        "list of m numbers (a diagonal) or an m x m symmetric positive definite matrix",
        {"anyOf": [_num(exclusiveMinimum=0),
                   {"type": "array", "minItems": 1, "maxItems": MAX_INPUTS, "items": _num(exclusiveMinimum=0)},
                   {"type": "array", "minItems": 1, "maxItems": 1,
                    "items": {"type": "array", "minItems": 1, "maxItems": 1, "items": _num(exclusiveMinimum=0)}},
                   {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                    "items": {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS, "items": _num()}}]},
        required=True, symbol="R_i, eq. (6)", expected="the LQ input weight R > 0",
        check_only="m entries or m x m; positive definite"),
    Key("u_min", "number, or m numbers", "the lower actuator limit, in units of u; with m > 1 inputs a number (every "
        "input) or one per input", {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                                                       "items": _num()}]}, required=True, symbol="u_min",
        expected="the lower input limit", check_only="m entries when a list"),
    Key("u_max", "number > `u_min`, or m numbers", "the upper actuator limit, in units of u; a number or one per "
        "input", {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS, "items": _num()}]},
        required=True, symbol="u_max", expected="the upper input limit", check_only="above u_min, input by input"),
    Key("u_initial", "number in [`u_min`, `u_max`], or m numbers", "u(-1): the input before the first sample, which "
        "also sets the first activations; a number or one per input",
        {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS, "items": _num()}]},
        required=True, symbol="u(-1)", expected="the input u(-1) before the first sample",
        check_only="within [u_min, u_max], input by input"),
    Key("tracked", "list of output indices", "the outputs that the integrators regulate (indices 0..p-1 of the rows of "
        "C_i, increasing): each controller has one integrator per tracked output, and a scenario's y_c gives one "
        "reference per tracked output. The LQ-integral design needs at least as many inputs as tracked outputs "
        "(m >= len(tracked)); the other outputs are measured for the observer only",
        {"type": "array", "minItems": 1, "maxItems": MAX_OUTPUTS, "items": _int(0, MAX_OUTPUTS - 1)},
        default_doc="every output", symbol="y_c", check_only="indices below p, increasing"),
    Key("input_limit", "number in (0, 1e30]", "a y_meas or y_ref that is NaN, infinite or beyond +-input_limit "
        "(output units) is an invalid input (`STATUS_INPUT_INVALID`; finite but huge values would overflow inside "
        "the observer): a lost y_meas is replaced by the observer's prediction, a lost y_ref by the last valid one "
        "(see `max_hold`)", _num(exclusiveMinimum=0, maximum=1e30), default=1e9, default_doc="`1e9`"),
    Key("max_hold", "integer >= 1, samples", "after this many invalid y_meas in a row the sensor is lost: u = "
        "`u_safe` and `STATUS_SENSOR_LOST` latch until a valid sample and `<name>_reset()`. Before that the "
        "controller runs on the observer's prediction of y (applied u, no innovation, f-hat held; "
        "docs/firmware.md, \"Sensor loss and state integrity\") with `STATUS_ESTIMATE_INVALID`, which stays set "
        "for ceil(ln 100 / -ln sqrt(1 - 2 alpha)) samples after the sensor is back", _int(1, MAX_STEPS),
        default=DEFAULT_MAX_HOLD),
    Key("u_safe", "number in [`u_min`, `u_max`], input units", "the input of a lost sensor and of a corrupted "
        "(non-finite) state (`STATUS_STATE_INVALID`, latched until `<name>_reset()`)", _num(),
        default_doc="`u_min`", check_only="within [u_min, u_max]"),
)

_COST_ONLY = "; `prediction` and `fictitious_reference` only, and required by them"
_SWITCHING_ONLY = "; not with `blend`"

SUPERVISOR = (
    Key("criterion", _choice_type(CRITERIA), "the rule that picks the applied controller: `activation` the dominant "
        "model's, argmax mu_i(u(k-1)) (J_i = 1 - mu_i); `prediction` the partial model that best predicts the "
        "regulated output (J_i by (50) of y~ - C_i x-hat_i); `fictitious_reference` the paper's (50)-(51); `blend` "
        "applies sum_i mu_i(u(k-1)) u_i and reports argmax mu as `active`", _enum(CRITERIA),
        default=DEFAULT_CRITERION, symbol="eqs. (50)-(52)", check_only="a key the criterion does not use is refused"),
    Key("transfer", _choice_type(TRANSFERS), "`bumpless`: every integrator is back-calculated each sample so that "
        "its law gives the applied u (no bump at a switch); `none`: one integrator shared by the bank, the "
        "behaviour before `transfer` existed", _enum(TRANSFERS), default=DEFAULT_TRANSFER),
    Key("zeta", "number > 0", "weight of the instantaneous error" + _COST_ONLY, _num(exclusiveMinimum=0),
        symbol="zeta, eq. (50)", expected="zeta > 0", default_doc="-"),
    Key("beta", "number > 0", "weight of the discounted sum" + _COST_ONLY, _num(exclusiveMinimum=0),
        symbol="beta, eq. (50)", expected="beta > 0", default_doc="-"),
    Key("delta", "number > 0", "forgetting rate, per sample" + _COST_ONLY, _num(exclusiveMinimum=0),
        symbol="delta, eq. (50)", expected="delta > 0", default_doc="-"),
    Key("hysteresis", "number in [0, 1)", "switch to the argmin candidate c only if J_c(k-1) < (1 - hysteresis) "
        "J_active(k-1)" + _SWITCHING_ONLY, _num(minimum=0, exclusiveMaximum=1), default=0, default_doc="`0`"),
    Key("dwell", "integer >= 0", "minimum number of samples a controller stays applied before the next switch"
        + _SWITCHING_ONLY, _int(0, MAX_STEPS), default=0),
)
SUPERVISOR_KEYS = frozenset(k.name for k in SUPERVISOR)

# JSON Schema of what the checker refuses: the keys a criterion does not use, those it requires
_CRITERION_CONDITIONS = tuple(
    {"if": ({"properties": {"criterion": {"const": c}}, "required": ["criterion"]} if c != DEFAULT_CRITERION else
            {"anyOf": [{"properties": {"criterion": {"const": c}}, "required": ["criterion"]},
                       {"not": {"required": ["criterion"]}}]}),
     "then": {"properties": {k: False for k in sorted(SUPERVISOR_KEYS - req - opt - {"criterion", "transfer"})},
              **({"required": sorted(req)} if req else {})}}
    for c, (req, opt) in CRITERION_KEYS.items())

DETECTOR = (
    Key("false_alarm_rate", "number in (0, 0.1]", "false alarms per sample that the threshold h is designed for "
        "(two-sided CUSUM, Siegmund's approximation)", _num(exclusiveMinimum=0, maximum=0.1), default=1e-6,
        default_doc="`1e-6`"),
    Key("forgetting", "number in (0, 1]", "lambda of the baseline b(k) = b(k-1) + lambda (r(k) - b(k-1))",
        _num(exclusiveMinimum=0, maximum=1), default=0.02, symbol="lambda"),
    Key("settle", "integer >= 0", "`arming: fixed`: samples with detection inhibited after k = 0 and after each "
        "reference change; `arming: evidence`: settled samples in a row that arm it", _int(0, MAX_STEPS), default=150),
    Key("arming", "`fixed` or `evidence`", "when detection is armed after a reference change: after a fixed count, "
        "or on the evidence of the measurement's settling, the baseline following the residual until then (latched "
        "until the next change; "
        "docs/method.md, \"Detection on the real plant\")", _enum(("evidence", "fixed")), default="fixed",
        default_doc="`fixed`"),
    Key("plants", "integer 0 to 1000", "plants drawn from `plant.uncertainty` (seeds 20000, 20001, ...) that the "
        "calibration runs on besides the spec's own plant and, when this is > 0, the 2^p corners of the declared box "
        "(p <= 5 uncertain parameters), so that the false-alarm rate holds over the declared set; ignored without "
        "`plant.uncertainty`", _int(0, 1000), default=16),
    Key("threshold", "`fixed` or `adaptive`", "the CUSUM drift: one calibrated nu, or, with `arming: evidence`, "
        "nu + kappa \\|m_r\\| set at each arming from the residual's own creep there (its smoothed lag m_r) and "
        "frozen until the next: the spec's own plant gets about its own nu and a mismatched plant a larger one "
        "(docs/method.md, \"Adaptive threshold\")", _enum(("adaptive", "fixed")), default="fixed",
        default_doc="`fixed`"),
    Key("disturbance_window", "integer: 0, or 3 or more samples", "with `arming: evidence`, the disturbance test: "
        "over the first this many samples of a detection, the residual is fitted as a sensor fault's step or ramp "
        "and as an input disturbance's free response (the multimodel's slowest pole); when the free response "
        "explains it to the noise and better, the detection is withdrawn (not a sensor fault: the compensation is "
        "released and detection re-arms on the measurement's settling; docs/method.md, \"Disturbance test\"). "
        "0: no test", _int(0, MAX_STEPS), default=0),
    Key("rearm", "integer >= 1", "consecutive samples with \\|r - baseline\\| < nu that end a detection (the fault "
        "is gone)", _int(1, MAX_STEPS), default=30),
    Key("noise_std", "number >= 0", "measurement noise of the calibration runs", _num(minimum=0),
        default_doc="the largest `noise_std` of the scenarios"),
    Key("seeds", "integer 1 to 100", "calibration runs per scenario (noise seeds) on the spec's plant; one per "
        "scenario on each drawn plant", _int(1, 100), default=3),
    Key("reference_tolerance", "number >= 0, output units", "a change of the reference by more than this from one "
        "sample to the next is a reference change (restarts `settle`); set it above the dither or quantisation of a "
        "reference, or a dithered reference inhibits detection forever. The C compares \\|y_c(k) - y_c(k-1)\\| "
        "with it plus 2^-20 max(\\|y_c(k)\\|, \\|y_c(k-1)\\|) (no exact float comparison: a change below the float "
        "resolution of the reference is no change, in double and float alike). `specs/reactor_identified.yaml` uses "
        "0.01 K", _num(minimum=0), default=0, default_doc="`0` (any change above 2^-20 \\|y_c\\|)"),
    Key("confirm", "integer 0 to 10", "MIMO specs only (q > 1): samples from a detection's onset to the isolation "
        "decision. 0: each fault's bit as its detector reports it. W > 0: the residual pattern decides at onset + W "
        "whether the event is a fault of that sensor alone (its estimate steady, every other residual flat: its bit "
        "and its compensation from then) or a process fault or several faults (no bit, no compensation until the "
        "detector re-arms); docs/method.md, \"Leak isolation\"", _int(0, 10), default=0),
    Key("confirm_drift", "number in (0, 1)", "`confirm` > 0: the largest change of the fault's estimate over the "
        "confirmation, relative to the estimate at onset, of a sensor fault (a step stays, a process fault moves "
        "on)", _num(exclusiveMinimum=0, exclusiveMaximum=1), default=0.2),
    Key("confirm_spread", "number in (0, 1)", "`confirm` > 0: the largest deviation of another residual from its "
        "baseline, relative to the fault's estimate, of a sensor fault (the UIMO decouples the sensor faults, a "
        "process fault moves several residuals)", _num(exclusiveMinimum=0, exclusiveMaximum=1), default=0.25),
)

_SHAPE_CONDITIONS = tuple(
    {"if": {"properties": {"shape": {"const": shape}}, "required": ["shape"]},
     "then": {"properties": {p: False for p in ("duration", "period", "duty") if p not in used}}}
    for shape, used in SHAPE_PARAMS.items())

SCENARIO_FAULT = (
    Key("shape", " | ".join(f"`{s}`" for s in FAULT_SHAPES), "the fault's form", _enum(FAULT_SHAPES),
        required=True, expected=" | ".join(FAULT_SHAPES)),
    Key("start", "integer in [0, steps-1]", "the first sample where the fault may be nonzero", _int(0, MAX_STEPS - 1),
        required=True, expected="the first faulty sample", check_only="before the scenario's steps"),
    Key("magnitude", "number, or q numbers", "M, in units of y / F; with q > 1 sensor faults one magnitude per "
        "fault, f(k) = M s(k) with the shape s(k) below", {"anyOf": [_num(), {"type": "array", "minItems": 2,
                                                                              "maxItems": MAX_OUTPUTS,
                                                                              "items": _num()}]},
        required=True, symbol="M", expected="the fault size", check_only="q entries when a list"),
    Key("stop", "integer in [start+1, `MAX_STEPS`]", "the fault is zero from this sample on (it may be >= steps: "
        "never stops within the run)", _int(1, MAX_STEPS), default_doc="none", check_only="after start"),
    Key("duration", "integer in [1, `MAX_STEPS`]", "ramp only: D, the samples to reach the magnitude",
        _int(1, MAX_STEPS), default=1, symbol="D"),
    Key("period", "number in (0, `MAX_STEPS`]", "sine and intermittent only: P, in samples",
        _num(exclusiveMinimum=0, maximum=MAX_STEPS), default=100, symbol="P"),
    Key("duty", "number in (0, 1)", "intermittent only: the fraction of each period that the fault is on",
        _num(exclusiveMinimum=0, exclusiveMaximum=1), default=0.5),
)

SCENARIO_DISTURBANCE = tuple(
    Key("magnitude", "number, or m numbers", "M, in units of u (added to the plant's input); with m > 1 inputs one "
        "per input", {"anyOf": [_num(), {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS, "items": _num()}]},
        required=True, symbol="M", expected="the disturbance's size", check_only="m entries when a list")
    if k.name == "magnitude" else
    Key("start", "integer in [0, steps-1]", "the first sample where the disturbance may be nonzero",
        _int(0, MAX_STEPS - 1), required=True, expected="the first disturbed sample",
        check_only="before the scenario's steps") if k.name == "start" else k
    for k in SCENARIO_FAULT)

SCENARIO = (
    Key("name", "string", f"unique among the scenarios; at most {MAX_SCENARIO_NAME} letters, digits, `_`, `-`, `.`, "
        "not starting with `-` or `.`", {"type": "string", "pattern": SCENARIO_NAME_PATTERN,
                                         "maxLength": MAX_SCENARIO_NAME},
        required=True, expected="a scenario name", check_only="unique among the scenarios"),
    Key("description", "string", "one line saying what the scenario is; the campaign's reports print it", STRING),
    Key("steps", f"integer in [1, `MAX_STEPS` = {MAX_STEPS}]", "the number of samples k = 0 .. steps-1",
        _int(1, MAX_STEPS), required=True, expected="the number of samples of the run"),
    Key("reference", "list of `[k_start, y_c]` or `[k_start, y_c, ramp]`, or a number", "the reference: y_c from "
        "k_start until the next entry's k_start; with `ramp` (samples >= 1, not on the first entry) it moves linearly "
        "from the value before k_start and reaches y_c at k_start + ramp - 1. Integer k_start, the first 0, strictly "
        "increasing, each < steps. A number y is `[[0, y]]`. With several tracked outputs (`controller.tracked`) y_c "
        "is a list with one reference per tracked output (a number: the same for all)",
        {"anyOf": [_num(), {"type": "array", "minItems": 1, "items": {
            "type": "array", "prefixItems": [_int(0, MAX_STEPS), {"anyOf": [_num(), {
                "type": "array", "minItems": 2, "maxItems": MAX_OUTPUTS, "items": _num()}]}, _int(1, MAX_STEPS)],
            "items": False, "minItems": 2}}]},
        required=True, symbol="y_c(k)", expected="a list of [k_start, y_c] pairs",
        check_only="k_start the first 0, strictly increasing, each before steps"),
    _mapping("fault", "the sensor fault f(k), see below; absent or `null`: f = 0", SCENARIO_FAULT,
             type="mapping or `null`", default_doc="no fault", symbol="f(k), eq. (7)",
             conditions=_SHAPE_CONDITIONS, schema={"nullable": True}),
    _mapping("disturbance", "an unmeasured input disturbance d(k): the plant gets u(k) + d(k) (a heat loss, a "
             "leak); the keys and shapes of `fault`, the magnitude in units of u; absent or `null`: d = 0",
             SCENARIO_DISTURBANCE, type="mapping or `null`", default_doc="none", symbol="d(k)",
             conditions=_SHAPE_CONDITIONS, schema={"nullable": True}),
    Key("noise_std", "number >= 0", "standard deviation of the measurement noise v(k), in units of y",
        _num(minimum=0), default=0, symbol="v(k)"),
    Key("seed", "integer in [0, 2^32 - 1]", "seed of the noise", _int(0, MAX_SEED), default=0),
    Key("x0", "list of lists", "the plant's initial states: one list per partial model, in order, with n_i numbers "
        "each (`x0: [[0.2, -0.1], [0.1, 0.05, -0.1]]`; for n_i = 1 a bare number is accepted)",
        {"type": "array", "minItems": 1, "maxItems": MAX_MODELS, "items": {"anyOf": [
            _num(), {"type": "array", "minItems": 1, "maxItems": MAX_ORDER, "items": _num()}]}},
        default_doc="all zero", symbol="x_i(0)", check_only="one list per partial model, n_i numbers each"),
)

INTEGRATOR = (
    Key("method", _choice_type(INTEGRATORS), "`cvodes` (SUNDIALS, adaptive, through `casadi.integrator`) or `rk` "
        "(fixed-step classical Runge-Kutta, 4th order)", _enum(INTEGRATORS), default="cvodes"),
    Key("abstol", "number > 0", "cvodes only: absolute tolerance", _num(exclusiveMinimum=0),
        default=DEFAULT_TOLERANCE, default_doc=f"`{DEFAULT_TOLERANCE:g}`"),
    Key("reltol", "number > 0", "cvodes only: relative tolerance", _num(exclusiveMinimum=0),
        default=DEFAULT_TOLERANCE, default_doc=f"`{DEFAULT_TOLERANCE:g}`"),
    Key("steps", f"integer in [1, {MAX_RK_STEPS}]", "rk only: steps per sample", _int(1, MAX_RK_STEPS),
        default=DEFAULT_RK_STEPS),
)

_INTEGRATOR_CONDITIONS = (
    {"if": {"properties": {"method": {"const": "rk"}}, "required": ["method"]},
     "then": {"properties": {"abstol": False, "reltol": False}},
     "else": {"properties": {"steps": False}}},
)

_NAMED_VALUES = {"type": ["object", "null"], "propertyNames": NAMES, "additionalProperties": EXPRESSION}

PLANT = (
    Key("parameters", "mapping name: value", "constants, in order; a value is a number or an expression of earlier "
        "parameters (`R_wj: 1/40`)", _NAMED_VALUES, default_doc="none",
        check_only="expressions parse and use earlier parameters only"),
    Key("input", "name, or a list of m names", "the input u (the controller's output, in the units of "
        "`controller.u_min`/`u_max`); with m > 1 inputs (a MIMO spec) the list of their names, in the order of "
        "the columns of B_i", {"anyOf": [{"type": "string", "pattern": NAME_PATTERN},
                                        {"type": "array", "minItems": 2, "maxItems": MAX_INPUTS,
                                         "items": {"type": "string", "pattern": NAME_PATTERN}}]},
        required=True, symbol="u", expected="the name of the input u (a name)",
        check_only="as many names as the partial models' inputs"),
    Key("states", "mapping name: number", f"the states, in order, with their initial values (in the plant's own "
        f"units); 1 to {MAX_PLANT_STATES} states", {"type": "object", "minProperties": 1,
                                                    "maxProperties": MAX_PLANT_STATES, "propertyNames": NAMES,
                                                    "additionalProperties": _num()},
        required=True, symbol="x", expected="a mapping state name: initial value"),
    Key("definitions", "mapping name: expression", "intermediate quantities, evaluated in the order written; each may "
        "use the parameters, the states, the input and earlier definitions", _NAMED_VALUES, default_doc="none",
        check_only="expressions parse and use defined names"),
    Key("derivatives", "mapping state: expression", "dx/dt of each state (every state exactly once, in any order), "
        "per second", {"type": "object", "minProperties": 1, "maxProperties": MAX_PLANT_STATES,
                       "propertyNames": NAMES, "additionalProperties": EXPRESSION},
        required=True, symbol="f(x, u)", expected="a mapping state name: expression of dx/dt",
        check_only="one per state; expressions parse; finite at the initial state"),
    Key("output", "expression, or a list of p expressions", "y = h(x); it may not depend on the input (that would "
        "make the loop algebraic). With p > 1 outputs (a MIMO spec) the list of the p measured outputs, in the order "
        "of the rows of C_i", {"anyOf": [EXPRESSION, {"type": "array", "minItems": 2, "maxItems": MAX_OUTPUTS,
                                                      "items": EXPRESSION}]},
        required=True, symbol="h(x)", expected="the output y = h(x), an expression",
        check_only="parses; does not depend on the input; as many as the partial models' outputs"),
    _mapping("integrator", "how one sample T is integrated, see below", INTEGRATOR, default_doc="cvodes, 1e-10",
             conditions=_INTEGRATOR_CONDITIONS),
    Key("uncertainty", "mapping parameter: distribution", "the parameters' uncertainty, drawn by `mmdesign "
        "campaign --runs N`: `[low, high]` (uniform) or `{normal: [mean, std], clip: [low, high]}` (clip "
        "optional); see below", {"type": "object", "propertyNames": NAMES, "additionalProperties": {"anyOf": [
            {"type": "array", "prefixItems": [_num(), _num()], "items": False, "minItems": 2},
            {"type": "object", "required": ["normal"], "additionalProperties": False, "properties": {
                "normal": {"type": "array", "prefixItems": [_num(), _num(exclusiveMinimum=0)], "items": False,
                           "minItems": 2},
                "clip": {"type": "array", "prefixItems": [_num(), _num()], "items": False, "minItems": 2}}}]}},
        default_doc="none", check_only="each name a parameter; low < high; the clip contains the mean"),
    Key("description", "string", "free text", STRING),
)

EXCITE = (
    Key("steps", "integer in [20, 1000000]", "record length, in samples", _int(20, 1_000_000), default=1800),
    Key("hold", "`[min, max]`, integers >= 1", "each level is held a uniform random number of samples in [min, max]",
        {"type": "array", "prefixItems": [_int(1, MAX_STEPS), _int(1, MAX_STEPS)], "items": False, "minItems": 2},
        default=[30, 120], check_only="min <= max"),
    Key("levels", "`[low, high]`, low < high", "range of the levels, in the units of u",
        {"type": "array", "prefixItems": [_num(), _num()], "items": False, "minItems": 2},
        default_doc="`[controller.u_min, controller.u_max]`", check_only="low < high"),
    Key("noise_std", "number >= 0", "Gaussian measurement noise added to y", _num(minimum=0), default=0),
    Key("seed", "integer in [0, 2^32 - 1]", "seed of the levels, the holds and the noise", _int(0, MAX_SEED),
        default=0),
)

# identification.spec: the sections of the identified spec that are its own, not copied from the source
# (mmdesign/specwrite.py); each is given whole, in the form of the spec's section of that name.
OVERLAY_SECTIONS = ("observer", "controller", "supervisor", "compensation", "detector", "precision")
_OWN = "the written spec's `{0}`, in place of the source's (the whole section, in the form of `{0}` above)"
SPEC_OVERLAY = (
    _mapping("observer", _OWN.format("observer"), OBSERVER, default_doc="the source's"),
    _mapping("controller", _OWN.format("controller"), CONTROLLER, default_doc="the source's"),
    _mapping("supervisor", _OWN.format("supervisor"), SUPERVISOR, default_doc="the source's",
             conditions=_CRITERION_CONDITIONS),
    Key("compensation", _choice_type(COMPENSATION_MODES), _OWN.format("compensation"), _enum(COMPENSATION_MODES),
        default_doc="the source's"),
    _mapping("detector", _OWN.format("detector"), DETECTOR, default_doc="the source's"),
    Key("precision", _choice_type(PRECISIONS), _OWN.format("precision"), _enum(PRECISIONS),
        default_doc="the source's"),
)
assert tuple(k.name for k in SPEC_OVERLAY) == OVERLAY_SECTIONS

IDENTIFICATION = (
    Key("orders", f"list of integers in [1, {MAX_ORDER}]", "the order of each partial model, one per activation "
        "center", {"type": "array", "minItems": 1, "maxItems": MAX_MODELS, "items": _int(1, MAX_ORDER)},
        default_doc="the orders of `partial_models`", symbol="n_i", check_only="one per activation center"),
    Key("nrmse_max", "number > 0", "refuse (exit status 3) a model whose validation NRMSE is above",
        _num(exclusiveMinimum=0), default=0.1),
    Key("fit_centers", "`true` or `false`", "also fit the activation centers and sigma (and write them); otherwise "
        "keep the spec's", {"type": "boolean"}, default=False),
    Key("offsets", "`true` or `false`", "also fit an output offset per partial model and write each model at its "
        "operating point (u0 = its center, y0 the fitted offset, x0 such that the zero state is the record's rest at its first input, where the scenarios start): the affine form of "
        "docs/method.md, \"Operating points\"; otherwise the paper's offset-free form (1)", {"type": "boolean"},
        default=False),
    Key("validation_fraction", "number in [0.05, 0.9]", "the last part of the record that validates; the rest trains",
        _num(minimum=0.05, maximum=0.9), default=0.3),
    Key("max_pole", "number in (0, 1)", "every pole of every partial model is constrained inside \\|z\\| <= max_pole",
        _num(exclusiveMinimum=0, exclusiveMaximum=1), default=0.9995),
    Key("initial", _choice_type(INITIALS), "the NLP's starting point: a weighted least-squares ARX fit per partial "
        "model, or the spec's partial models (same orders)", _enum(INITIALS), default="arx"),
    Key("max_iter", "integer in [1, 100000]", "IPOPT iteration limit", _int(1, 100_000), default=300),
    _mapping("excite", "the excitation of `--excite`, below", EXCITE, type="mapping", default_doc="all defaults",
             schema={"nullable": True}),
    _mapping("spec", "sections of the identified spec that are its own: each replaces the source's section of that "
             "name in the written spec, which leaves this key out; below", SPEC_OVERLAY, default_doc="none: every "
             "section but `partial_models` is the source's", check_only="each section, in the written spec"),
)

MAX_UNIT = 32
UNIT_KEYS = ("u", "y", "time")
UNIT_PATTERN = "^(?!.*(/\\*|\\*/|\\\\))[!-~]([ -~]*[!-~])?$"  # printable ASCII, no comment delimiter or backslash
_UNIT = {"type": "string", "pattern": UNIT_PATTERN, "maxLength": MAX_UNIT}
_UNIT_TYPE = "unit text"
_UNIT_DEFAULT = '"the unit of the spec"'

UNITS = (
    Key("u", _UNIT_TYPE, "the unit of the input u (and of `u_min`, `u_max`, the activation centers, sigma)", _UNIT,
        default_doc=_UNIT_DEFAULT, symbol="u"),
    Key("y", _UNIT_TYPE, "the unit of the output y (and of the reference, the fault F f, the noise)", _UNIT,
        default_doc=_UNIT_DEFAULT, symbol="y"),
    Key("time", _UNIT_TYPE, "the unit of time (of `sampling_time`, and of time axes)", _UNIT,
        default_doc=_UNIT_DEFAULT, symbol="t"),
)

CAMPAIGN_FIGURES = ("rms", "rms_settled", "peak", "detection_delay", "false_alarm", "f_hat_rms", "switches",
                    "saturated_share", "rms_after")  # the figures a tolerance may bound (mmdesign.campaign_spec.TOLERABLE)

CAMPAIGN = (
    Key("scenarios", "list", "the campaign's scenarios, in the form of `scenarios` (with `description` and "
        "`disturbance`); they are neither verified nor used by the detector's calibration",
        {"nullable": True}, default_doc="the spec's `scenarios`", item_keys=SCENARIO),
    Key("settle", "integer in [0, `MAX_STEPS`]", "samples after k = 0 and after each reference change that "
        "`rms_settled` and `peak` leave out", _int(0, MAX_STEPS), default_doc="`detector.settle`"),
    Key("phases", "mapping name: first sample", "named stretches of the run, the first at k = 0, then increasing: "
        "the scenario report's RMS per phase", {"type": "object", "minProperties": 1, "maxProperties": 50,
                                                 "additionalProperties": _int(0, MAX_STEPS)},
        default_doc="one phase, `run`", check_only="the first at 0, increasing"),
    Key("tolerances", "mapping figure: limit", "the largest acceptable value of some of the campaign's figures "
        f"({', '.join(f'`{m}`' for m in CAMPAIGN_FIGURES)}); `summary.md` gives the probability of meeting each "
        "and all", {"type": "object", "minProperties": 1, "propertyNames": {"enum": list(CAMPAIGN_FIGURES)},
                    "additionalProperties": _num(minimum=0)}, default_doc="none"),
    Key("window", "integer in [1, `MAX_STEPS`]", "samples from the sensor fault's (or the disturbance's) start "
        "that `rms_after` covers (the RMS of y - y_c after the fault; NaN in a scenario with neither)",
        _int(1, MAX_STEPS), default_doc="to the end of the run"),
)

_RESERVED = sorted(C_KEYWORDS | set(keyword.kwlist))

TOP = (
    Key("name", "string", "the controller's name, used as the prefix of every generated C identifier and file "
        f"(`<name>.h`, `<name>_step`). A C identifier: a letter, then letters, digits or `_`; at most `MAX_NAME` = "
        f"{MAX_NAME} characters; not a C keyword (`int`, `static`, ..., also `main`) nor a Python keyword",
        {"type": "string", "pattern": NAME_PATTERN, "maxLength": MAX_NAME, "not": {"enum": _RESERVED}},
        required=True, expected="the controller's name, a C identifier"),
    Key("description", "string", "free text", STRING),
    Key("sampling_time", "number > 0", "the sampling period, in seconds; it scales the integrator (4)",
        _num(exclusiveMinimum=0), required=True, symbol="T", expected="the sampling time T > 0 in seconds"),
    Key("partial_models", "list", f"1 to `MAX_MODELS` = {MAX_MODELS} partial models (A_i, B_i, C_i), see below",
        {"minItems": 1, "maxItems": MAX_MODELS}, required=True, symbol="(A_i, B_i, C_i), eq. (1)",
        expected="a list of partial models {A, B, C}", item_keys=PARTIAL_MODEL,
        check_only="each augmented pair (A_ai, B_ai) of eq. (5) stabilisable"),
    _mapping("activation", "the activations (3), see below", ACTIVATION, required=True, symbol="mu_i, eq. (3)",
             expected="a mapping {variable, centers, sigma}"),
    _mapping("fault", "`{F: number}`: the sensor fault, see below", FAULT, required=True, symbol="F f(k), eq. (7)",
             expected="a mapping {F}"),
    _mapping("observer", "the unknown-input multiobserver, see below", OBSERVER, required=True,
             symbol="UIMO, eqs. (14)-(25)", expected="a mapping {decay_rate}"),
    _mapping("controller", "the LQ bank and the actuator, see below", CONTROLLER, required=True,
             symbol="eqs. (4)-(6)", expected="a mapping {Q, R, u_min, u_max, u_initial}"),
    _mapping("supervisor", "the switching supervisor: its rule and the integrators' transfer, see below", SUPERVISOR,
             required=True, symbol="J_i, eq. (50)", expected="a mapping {criterion, transfer, ...}",
             conditions=_CRITERION_CONDITIONS),
    Key("scenarios", "list", "closed-loop runs, see below; absent or `null`: no scenario",
        {"nullable": True}, default=[], item_keys=SCENARIO),
    Key("precision", _choice_type(PRECISIONS), "the C floating-point type of the generated code", _enum(PRECISIONS),
        default="double"),
    Key("compensation", _choice_type(COMPENSATION_MODES), "whether the integrators use the fault-compensated output "
        "y - F f-hat (`always`, the paper's scheme), the raw output (`off`), or y - F (f-hat - baseline) only while "
        "the fault detector reports a fault (`gated`; see `detector`)", _enum(COMPENSATION_MODES),
        default="always", symbol="eqs. (47)-(49)"),
    _mapping("detector", "the fault detector that gates the compensation, see below", DETECTOR,
             default_doc="defaults"),
    _mapping("plant", "a nonlinear continuous-time plant, for `simulate --plant`, `verify --plant`, "
             "`identify --excite` and `linearize`; see \"The plant section\" below", PLANT, default_doc="none",
             symbol="dx/dt = f(x, u), y = h(x)"),
    _mapping("identification", "settings of `mmdesign identify`; see \"The identification section\" below",
             IDENTIFICATION, default_doc="all defaults", schema={"nullable": True}),
    _mapping("units", "the units of u, y and time, as labels for plots, reports and generated comments; see below",
             UNITS, default_doc=_UNIT_DEFAULT),
    _mapping("campaign", "what `mmdesign campaign` runs and how it judges the runs: scenarios, settling, phases, "
             "tolerances; see below", CAMPAIGN, default_doc="the spec's scenarios"),
)

SPEC = Key("", "mapping", "an mmdesign spec", keys=TOP)

SECTIONS: dict[str, tuple[tuple[str, ...], tuple[Key, ...]]] = {
    # the name of a documented table: (path pattern with '*' for list items, its keys)
    "top": ((), TOP),
    "partial_models": (("partial_models", "*"), PARTIAL_MODEL),
    "partial_models.operating_point": (("partial_models", "*", "operating_point"),
                                       next(k.keys for k in PARTIAL_MODEL if k.name == "operating_point")),
    "activation": (("activation",), ACTIVATION),
    "fault": (("fault",), FAULT),
    "observer": (("observer",), OBSERVER),
    "controller": (("controller",), CONTROLLER),
    "supervisor": (("supervisor",), SUPERVISOR),
    "detector": (("detector",), DETECTOR),
    "scenarios": (("scenarios", "*"), SCENARIO),
    "scenarios.fault": (("scenarios", "*", "fault"), SCENARIO_FAULT),
    "scenarios.disturbance": (("scenarios", "*", "disturbance"), SCENARIO_DISTURBANCE),
    "plant": (("plant",), PLANT),
    "plant.integrator": (("plant", "integrator"), INTEGRATOR),
    "identification": (("identification",), IDENTIFICATION),
    "identification.excite": (("identification", "excite"), EXCITE),
    "identification.spec": (("identification", "spec"), SPEC_OVERLAY),
    "units": (("units",), UNITS),
    "campaign": (("campaign",), CAMPAIGN),
}


# --------------------------------------------------------------------------- for the checker

def key_sets() -> dict[tuple[str, ...], tuple[set[str], set[str]]]:
    """Path pattern -> (required keys, optional keys) of every section."""
    return {path: ({k.name for k in keys if k.required}, {k.name for k in keys if not k.required})
            for path, keys in SECTIONS.values()}


def required_what() -> dict[tuple[str, ...], dict[str, str]]:
    """Path pattern -> {required key: what it holds}, the 'expected' text of a missing key."""
    return {path: {k.name: k.expected for k in keys if k.required} for path, keys in SECTIONS.values()}


def _under(path: tuple[str, ...], top: str | None) -> bool:
    """Whether a section belongs to the spec's own reader (top None) or to the ``top`` section's."""
    return path[:1] == (top,) if top else path[:1] not in (("plant",), ("identification",))


def spec_key_sets(top: str | None = None) -> dict[tuple[str, ...], tuple[set[str], set[str]]]:
    """The :func:`key_sets` of one reader: the spec's (``top`` None), the plant's or the identification's."""
    return {p: v for p, v in key_sets().items() if _under(p, top)}


def spec_required_what(top: str | None = None) -> dict[str, str]:
    """{required key: what it holds} of one reader's sections (the checker's table is keyed by name;
    a name required in two sections, such as ``name``, keeps the text of the first)."""
    out: dict[str, str] = {}
    for path, texts in required_what().items():
        if _under(path, top):
            for name, text in texts.items():
                out.setdefault(name, text)
    return out


def walk(keys: tuple[Key, ...] = TOP, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Key]]:
    """Every key with its path pattern ('*' for a list item), depth first."""
    for k in keys:
        yield path + (k.name,), k
        if k.keys:
            yield from walk(k.keys, path + (k.name,))
        if k.item_keys:
            yield from walk(k.item_keys, path + (k.name, "*"))


# --------------------------------------------------------------------------- JSON Schema

SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"

CHECK_ONLY = (
    "A spec that this schema accepts may still be refused by `mmdesign check`, which is the authority: the schema "
    "cannot express sizes that depend on the orders n_i (B, C, Q, x0, the centers), indices that must fall within a "
    "run (reference k_start, fault start and stop), values tied to other values (u_min < u_max, unique scenario "
    "names), the properties of the matrices (square A_i, symmetric positive semidefinite Q, stabilisable augmented "
    "pairs), the plant's expressions, duplicate YAML keys, integers written as floats (100.0) and .nan. Each "
    "key's description names what check adds.")


def _description(k: Key) -> str:
    text = k.meaning
    if k.symbol:
        text += f" (paper: {k.symbol})"
    text += "."
    if k.default is not NO_DEFAULT or k.default_doc:
        text += f" Default: {k.default_text().strip('`')}."
    if k.check_only:
        text += f" Checked by `mmdesign check`, not by this schema: {k.check_only}."
    return text.replace("\\|", "|")


def _object(keys: tuple[Key, ...], conditions: tuple[dict[str, Any], ...] = ()) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": {k.name: _value_schema(k) for k in keys},
                           "additionalProperties": False}
    required = [k.name for k in keys if k.required]
    if required:
        out["required"] = required
    if conditions:
        out["allOf"] = list(conditions)
    return out


def _value_schema(k: Key) -> dict[str, Any]:
    extra = dict(k.schema)
    nullable = extra.pop("nullable", False)
    if k.keys:
        body = _object(k.keys, k.conditions)
    elif k.item_keys:
        body = {"type": "array", "items": _object(k.item_keys, k.conditions), **extra}
        extra = {}
    else:
        body = {}
    body.update(extra)
    if nullable:
        body = {"anyOf": [body, {"type": "null"}]}
    out = {"description": _description(k), **body}
    if k.default is not NO_DEFAULT:
        out["default"] = k.default
    return out


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a spec."""
    body = _object(TOP)
    return {"$schema": SCHEMA_URI, "title": "mmdesign spec",
            "description": "A spec of mmdesign: a plant as a decoupled multimodel, the controller, observer and "
                           "supervisor settings, and closed-loop scenarios (docs/spec.md). " + CHECK_ONLY,
            **body, "$defs": DEFS}


def schema_text() -> str:
    """The schema as written by ``mmdesign schema`` and shipped as ``mmdesign/spec.schema.json``."""
    return json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n"


# --------------------------------------------------------------------------- docs/spec.md

def markdown_table(section: str) -> str:
    """The key table of one section of docs/spec.md."""
    _, keys = SECTIONS[section]
    lines = ["| key | required | type | default | paper | meaning |", "|---|---|---|---|---|---|"]
    for k in keys:
        meaning = k.meaning
        if k.check_only:
            meaning += f" (`check` only: {k.check_only})"
        lines.append(f"| `{k.name}` | {'yes' if k.required else 'no'} | {k.type} | {k.default_text()} | "
                     f"{k.symbol or '-'} | {meaning} |")
    return "\n".join(lines)


BEGIN = "<!-- keys:{section} (generated from mmdesign/keys.py: make schema) -->"
END = "<!-- keys:end -->"


def update_markdown(text: str) -> str:
    """``text`` (docs/spec.md) with every marked key table regenerated; a missing marker is an error."""
    for section in SECTIONS:
        begin = BEGIN.format(section=section)
        start = text.find(begin)
        if start < 0:
            raise ValueError(f"docs/spec.md has no marker {begin}")
        stop = text.find(END, start)
        if stop < 0:
            raise ValueError(f"docs/spec.md: no {END} after {begin}")
        text = text[:start] + begin + "\n" + markdown_table(section) + "\n" + text[stop:]
    return text



def main(argv: list[str] | None = None) -> int:
    """``python -m mmdesign.keys``: rewrite the shipped schema and docs/spec.md's key tables (``make schema``)."""
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    args = sys.argv[1:] if argv is None else argv
    doc = Path(args[0]) if args else root / "docs" / "spec.md"
    (Path(__file__).with_name("spec.schema.json")).write_text(schema_text(), encoding="utf-8")
    doc.write_text(update_markdown(doc.read_text(encoding="utf-8")), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
