"""Parameter uncertainty of a ``plant:`` section (``plant.uncertainty``) and plants drawn from it.

``plant.uncertainty`` maps parameter names to distributions::

    uncertainty:
      hA_i0: [24.0, 36.0]                              # uniform on [low, high]
      A_o: {normal: [0.35, 0.035], clip: [0.28, 0.42]} # normal (mean, std), clipped to [low, high]

Every name must be one of ``plant.parameters``. A draw replaces the named parameters' values and
re-evaluates, in order, every parameter written as an expression of them (a drawn parameter is
itself never re-evaluated); the definitions, derivatives and output are expressions of the
parameters, so they follow. ``clip`` is ``numpy.clip``: a draw beyond a bound is set to the bound.

Draws are reproducible: :func:`draw_values` takes a ``numpy.random.Generator``, and
:func:`draw_plant` a seed, from which the values follow in the order the names are written.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .expr import parse_expression
from .validate import Checker, is_finite, is_number, suggestion

if TYPE_CHECKING:
    from .plant import NonlinearPlantSpec

RANGE_WHAT = "a range [low, high] of two finite numbers with low < high"
NORMAL_WHAT = "{normal: [mean, std]} with std > 0, and optionally clip: [low, high]"
FORM_WHAT = f"{RANGE_WHAT} (uniform), or {NORMAL_WHAT}"


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high]."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    @property
    def bounds(self) -> tuple[float, float]:
        return self.low, self.high

    def text(self) -> str:
        return f"uniform on [{self.low:g}, {self.high:g}]"


@dataclass(frozen=True)
class Normal:
    """Normal of ``mean`` and ``std``, clipped to ``clip`` when given."""

    mean: float
    std: float
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> float:
        x = float(rng.normal(self.mean, self.std))
        return float(np.clip(x, *self.clip)) if self.clip else x

    @property
    def bounds(self) -> tuple[float, float]:
        return self.clip if self.clip else (self.mean - 4 * self.std, self.mean + 4 * self.std)

    def text(self) -> str:
        clip = f", clipped to [{self.clip[0]:g}, {self.clip[1]:g}]" if self.clip else ""
        return f"normal, mean {self.mean:g}, std {self.std:g}{clip}"


Distribution = Uniform | Normal


def _shown(x: Any) -> str:
    if isinstance(x, str):
        return f"a string ('{x[:40]}')"
    if isinstance(x, (list, dict)) or x is None or isinstance(x, bool):
        return {list: "a list", dict: "a mapping"}.get(type(x), f"{x!r}")
    return f"{x}"


def _pair(ck: Checker, path: tuple[Any, ...], value: Any, what: str, *, ordered: bool = True) -> tuple[float, float] | None:
    """A list of two finite numbers; with ``ordered``, low < high. One problem when not."""
    if not isinstance(value, list):
        ck.fail(path, f"is {_shown(value)}", what)
        return None
    if not value:
        ck.fail(path, "is an empty range []", what)
        return None
    if len(value) != 2:
        ck.fail(path, f"has {len(value)} entries", what)
        return None
    for j, x in enumerate(value):
        if not is_finite(x):
            ck.fail(path + (j,), f"is {'not finite (' + str(x) + ')' if is_number(x) else _shown(x)}", what)
            return None
    a, b = float(value[0]), float(value[1])
    if ordered and a > b:
        ck.fail(path, f"low {a:g} > high {b:g}", what)
        return None
    if ordered and a == b:
        ck.fail(path, f"is an empty range [{a:g}, {b:g}] (low = high)", what + " (a fixed value is a parameter)")
        return None
    return a, b


def _one(ck: Checker, path: tuple[Any, ...], value: Any) -> Distribution | None:
    if isinstance(value, list):
        pair = _pair(ck, path, value, RANGE_WHAT)
        return None if pair is None else Uniform(*pair)
    if not isinstance(value, dict):
        ck.fail(path, f"is {_shown(value)}", FORM_WHAT)
        return None
    before = len(ck.problems)
    ck.keys(path, set(), {"normal", "clip"})  # unknown keys, with the nearest suggested
    if len(ck.problems) > before:
        return None
    if "normal" not in value:
        ck.fail(path, "has no 'normal: [mean, std]'", NORMAL_WHAT)
        return None
    ms = _pair(ck, path + ("normal",), value["normal"], "[mean, std]: two finite numbers with std > 0",
               ordered=False)
    if ms is None:
        return None
    if ms[1] <= 0:
        ck.fail(path + ("normal", 1), f"std is {ms[1]:g}", "a standard deviation > 0")
        return None
    clip = None
    if "clip" in value:
        clip = _pair(ck, path + ("clip",), value["clip"], RANGE_WHAT)
        if clip is None:
            return None
        if not clip[0] <= ms[0] <= clip[1]:
            ck.fail(path + ("clip",), f"[{clip[0]:g}, {clip[1]:g}] does not contain the mean {ms[0]:g}",
                    "clip bounds around the mean")
            return None
    return Normal(ms[0], ms[1], clip)


def read_uncertainty(ck: Checker, path: tuple[Any, ...], parameters: list[str]) -> tuple[tuple[str, Distribution], ...] | None:
    """Validate ``plant.uncertainty`` at ``path``: (name, distribution) in the order written, or
    None after recording one located problem per wrong entry. ``parameters``: the declared names."""
    value = ck.get(path)
    if value is None:
        return ()
    if not isinstance(value, dict):
        ck.fail(path, f"is {_shown(value)}", "a mapping parameter: distribution, " + FORM_WHAT)
        return None
    out: list[tuple[str, Distribution]] = []
    ok = True
    for name, spec in value.items():
        p = path + (name,)
        if name not in parameters:
            hint = suggestion(str(name), parameters)
            known = ", ".join(parameters) if parameters else "none declared"
            ck.fail(p, f"'{name}' is not a parameter of the plant{hint}", f"one of plant.parameters ({known})",
                    at_key=True)
            ok = False
            continue
        dist = _one(ck, p, spec)
        if dist is None:
            ok = False
            continue
        out.append((str(name), dist))
    return tuple(out) if ok else None


# --------------------------------------------------------------------------- drawing


def draw_values(plant: NonlinearPlantSpec, rng: np.random.Generator) -> dict[str, float]:
    """One draw of every uncertain parameter, in the order written in ``plant.uncertainty``."""
    return {name: dist.draw(rng) for name, dist in plant.uncertainty}


def parameter_values(plant: NonlinearPlantSpec, drawn: dict[str, float]) -> tuple[tuple[str, float], ...]:
    """Every parameter's value with ``drawn`` substituted and the dependent ones re-evaluated.

    A parameter written as an expression of earlier parameters is evaluated again from its text;
    a drawn one keeps its drawn value. Raises ``ValueError`` if one becomes non-finite.
    """
    unknown = set(drawn) - {k for k, _ in plant.parameters}
    if unknown:
        raise ValueError(f"not parameters of the plant: {', '.join(sorted(unknown))}")
    texts = dict(plant.parameter_texts)
    names: dict[str, ca.SX] = {}
    out = []
    for name, value in plant.parameters:
        if name in drawn:
            x = float(drawn[name])
        elif name in texts:
            x = float(ca.evalf(parse_expression(texts[name], names)))
        else:
            x = value
        if not math.isfinite(x):
            raise ValueError(f"parameter {name} is {x} for the draw {drawn}")
        names[name] = ca.SX(x)
        out.append((name, x))
    return tuple(out)


def with_parameters(plant: NonlinearPlantSpec, drawn: dict[str, float]) -> NonlinearPlantSpec:
    """The plant section with ``drawn`` parameter values (dependents re-evaluated)."""
    return dataclasses.replace(plant, parameters=parameter_values(plant, drawn))


MAX_VERTEX_PARAMETERS = 5  # vertices() gives the 2^p corners of the box up to this many parameters


def vertices(plant: NonlinearPlantSpec) -> list[dict[str, float]]:
    """The corners of the box of the declared bounds (a uniform's low and high, a normal's clip or
    mean +- 4 std), every combination, the first parameter varying slowest; none beyond
    :data:`MAX_VERTEX_PARAMETERS` uncertain parameters (2^p would be too many runs)."""
    import itertools

    unc = plant.uncertainty
    if not unc or len(unc) > MAX_VERTEX_PARAMETERS:
        return []
    return [{name: float(v) for (name, _), v in zip(unc, corner)}
            for corner in itertools.product(*[dist.bounds for _, dist in unc])]


def draw_plant(plant: NonlinearPlantSpec, seed: int | np.random.Generator) -> tuple[NonlinearPlantSpec, dict[str, float]]:
    """A plant drawn from ``plant.uncertainty``: (the drawn plant section, the drawn values).

    ``seed`` is an integer (``numpy.random.default_rng(seed)``) or a Generator. A plant without
    uncertainty is returned unchanged, with no values.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    drawn = draw_values(plant, rng)
    return (with_parameters(plant, drawn) if drawn else plant), drawn
