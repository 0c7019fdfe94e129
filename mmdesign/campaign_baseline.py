"""Supervisor before and after: every scenario of a spec, run with the spec's supervisor and with the
locked-in supervisor it replaced (the paper's (50)-(51) on one shared integrator; docs/method.md,
"Supervisor"), side by side. `mmdesign campaign --locked-in SPEC ...` writes the table into
docs/campaign.md. *Before* is the spec as it was shipped before, when given (``--before DIR``:
DIR/<name>.yaml, its partial models, controller and supervisor), else the spec itself with
:data:`LOCKED_IN`; both run the spec's scenarios.

The runs are the spec's own scenarios (noise, faults and initial states as written), in the modes off,
always and (for a gated spec) gated, on the multimodel and, for a spec with a ``plant:`` section, on
that plant too. Figures, of y_true - y_ref: RMS over the run, RMS from the fault's start to the end
(the campaign's measure), RMS over the settled samples (at least ``detector.settle`` after every
reference change).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .campaign import CaseResult, PlantCaseResult
from .reference import Trajectory, simulate
from .spec import Spec, SupervisorSpec
from .switching import of_run, settled_mask

LOCKED_IN = SupervisorSpec(criterion="fictitious_reference", transfer="none")
"""The supervisor before the switching one: (50)-(51) with zeta = beta = 1, delta = 0.1 (the shipped
specs' tuning), no hysteresis or dwell, one integrator for the bank."""

FIGURES = ("run", "after fault", "settled")
WORSE = 1e-3  # a figure counts as worse when it grows by more than this fraction ...
FLOOR = 1e-5  # ... and is above this fraction of the reference's size (below, both are converged)


@dataclass(frozen=True)
class Comparison:
    """One scenario, plant and mode: the figures (:data:`FIGURES`) before and after, and the switching."""

    spec: str
    scenario: str
    plant: str  # "multimodel" or "plant"
    mode: str
    before: tuple[float, ...]
    after: tuple[float, ...]
    switches: tuple[int, int]  # before, after
    dominant: tuple[float, float]  # share of the settled samples on the dominant model, before, after
    span: float  # max |y_ref|, for the floor

    def worse(self) -> tuple[str, ...]:
        """The figures that are worse after than before (see :data:`WORSE`, :data:`FLOOR`)."""
        return worse(FIGURES, self.before, self.after, self.span)


def worse(names, before, after, span: float) -> tuple[str, ...]:
    """The ``names`` whose figure ``after`` is worse than ``before``: more than :data:`WORSE` above it
    and above :data:`FLOOR` of ``span`` (the reference's size). The one rule of both before/after tables."""
    return tuple(name for name, b, a in zip(names, before, after) if a > b * (1 + WORSE) and a > FLOOR * span)


def locked_in(spec: Spec) -> Spec:
    """``spec`` with the supervisor it had before: :data:`LOCKED_IN`."""
    return dataclasses.replace(spec, supervisor=LOCKED_IN)


def before_spec(spec: Spec, before: Spec | None = None) -> Spec:
    """The locked-in loop of ``spec``: ``before`` (the spec as shipped before) on ``spec``'s scenarios and
    campaign: section, or, without one, :func:`locked_in` of ``spec``."""
    if before is None:
        return locked_in(spec)
    return dataclasses.replace(before, scenarios=spec.scenarios, campaign=spec.campaign)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def _figures(tr: Trajectory, start: int, settled: np.ndarray) -> tuple[float, ...]:
    err = tr.y_true - tr.y_ref
    return _rms(err), _rms(err[start:]), _rms(err[settled])


def compare(spec: Spec, plant=None, before: Spec | None = None, designs=None) -> list[Comparison]:
    """Every scenario x plant x mode of ``spec``, before and after; ``plant`` is the spec's ``plant:``
    section as a plant (or None: the multimodel only); ``before`` the spec as shipped before (default:
    :func:`locked_in` of ``spec``), run on ``spec``'s scenarios; ``designs``: the designs (after, before)
    of ``spec`` and :func:`before_spec`, when already made (default: designed here)."""
    from .pipeline import design

    after, before = designs if designs is not None else (design(spec), design(before_spec(spec, before)))
    modes = ("off", "always") + (("gated",) if after.detector is not None else ())
    plants = (("multimodel", None),) + ((("plant", plant),) if plant is not None else ())
    out = []
    for plant_name, pl in plants:
        for sc in spec.scenarios:
            start = sc.fault.start if sc.fault is not None else 0
            settled = settled_mask(sc.reference_signal(), spec.detector.settle)
            span = float(np.max(np.abs(sc.reference_signal()))) or 1.0
            for mode in modes:
                a, b = simulate(after, sc, ftc=mode, plant=pl), simulate(before, sc, ftc=mode, plant=pl)
                sa, sb = of_run(after, a), of_run(before, b)
                out.append(Comparison(spec.name, sc.name, plant_name, mode, _figures(b, start, settled),
                                      _figures(a, start, settled), (sb.switches, sa.switches),
                                      (sb.dominant_share, sa.dominant_share), span))
    return out


BEFORE_AFTER_HEADING = "## Supervisor: before and after"


def _pct(x: float) -> str:
    return "-" if np.isnan(x) else f"{100 * x:.0f}%"


def markdown(rows: list[Comparison], supervisors: dict[str, str]) -> str:
    """The before/after section of docs/campaign.md; ``supervisors``: spec name -> what was compared."""
    lines = [BEFORE_AFTER_HEADING, "",
             "Every scenario of the specs below, as written (noise, faults, initial states), run with the "
             "spec's supervisor (*after*) and with the locked-in one it replaced (*before*: `criterion: "
             "fictitious_reference`, `transfer: none`, zeta = beta = 1, delta = 0.1, no hysteresis or dwell; "
             "where the spec's controller was retuned with the change, the spec as it was shipped before, "
             "docs/campaign/before/<name>.yaml, on today's scenarios), "
             "on the multimodel and, for a spec with a `plant:` section, on that plant. Tracking RMS of "
             "y_true - y_ref: over the *run*; *after fault*: from the fault's start to the end (the measure of "
             "the tables above); *settled*: at least `detector.settle` samples after every reference change. "
             f"*Worse*: a figure more than {100 * WORSE:g}% above before (and above {FLOOR:g} of the reference's "
             "size); docs/method.md, \"Supervisor\", says why where there is one. *On dominant*: share of the "
             "settled samples on the dominant model's controller.", ""]
    for spec in dict.fromkeys(r.spec for r in rows):
        lines += [f"### {spec}", "", supervisors.get(spec, ""), "",
                  "| scenario | plant | mode | RMS run, before | after | RMS after fault, before | after | "
                  "RMS settled, before | after | switches, before | after | on dominant, before | after | worse |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r.spec == spec):
            cells = " | ".join(f"{b:.4g} | {a:.4g}" for b, a in zip(r.before, r.after))
            lines.append(f"| {r.scenario} | {r.plant} | {r.mode} | {cells} | {r.switches[0]} | {r.switches[1]} | "
                         f"{_pct(r.dominant[0])} | {_pct(r.dominant[1])} | {', '.join(r.worse()) or '-'} |")
        lines.append("")
    return "\n".join(lines)


def supervisor_text(spec: Spec) -> str:
    """The supervisor of ``spec`` as a flow mapping of the keys its criterion uses."""
    from .switching import CRITERION_KEYS

    sup = spec.supervisor
    required, optional = CRITERION_KEYS[sup.criterion]
    keys = ("criterion", "transfer", *sorted(required), *sorted(optional))
    return "{" + ", ".join(f"{k}: {v:g}" if not isinstance(v := getattr(sup, k), str) else f"{k}: {v}"
                           for k in keys) + "}"


# ---------------------------------------------------------------------------------------------
# The fault-compensation tables (mmdesign.campaign), run with the locked-in loop too

CASE_FIGURES = ("tracking RMS, FTC", "tracking RMS, no FTC", "peak deviation, FTC", "peak deviation, no FTC",
                "f-hat RMS")
COMPENSATION_HEADING = "## Fault compensation: before and after"


@dataclass(frozen=True)
class CaseComparison:
    """One case (and, on a plant, one mode) of the fault-compensation tables, before and after: the
    figures ``names``, compared by :func:`worse`."""

    spec: str
    case: str
    mode: str  # "" for a multimodel case (its figures hold both modes); off, always or gated on a plant
    names: tuple[str, ...]
    before: tuple[float, ...]
    after: tuple[float, ...]
    span: float

    def worse(self) -> tuple[str, ...]:
        return worse(self.names, self.before, self.after, self.span)


def _case_figures(r: CaseResult) -> tuple[float, ...]:
    return r.rms_ftc, r.rms_nominal, r.peak_ftc, r.peak_nominal, r.f_hat_rms


def compare_cases(before: list[CaseResult], after: list[CaseResult], span: float) -> list[CaseComparison]:
    """The cases of :func:`mmdesign.campaign.run_campaign`, before and after, paired by name."""
    old = {r.case: r for r in before}
    return [CaseComparison(r.spec, r.case, "", CASE_FIGURES, _case_figures(old[r.case]), _case_figures(r), span)
            for r in after]


def _plant_figures(r: PlantCaseResult) -> tuple[float, ...]:
    delay = float("nan") if not r.sensor_fault else (float("inf") if r.delay is None else float(r.delay))
    return (*r.rms.values(), r.rms_fault, r.f_hat_rms, delay, float(r.false_alarms))


def compare_plant_cases(before: list[PlantCaseResult], after: list[PlantCaseResult],
                        span: float) -> list[CaseComparison]:
    """The cases and modes of :func:`mmdesign.campaign.run_plant_campaign`, before and after (a detection
    delay: samples, infinite when not detected on some seed; the false alarms: a count)."""
    old = {(r.case, r.mode): r for r in before}
    return [CaseComparison("", r.case, r.mode, (*(f"RMS {ph}" for ph in r.rms), "RMS after", "f-hat error",
                                                 "detection delay", "false alarms"),
                           _plant_figures(old[(r.case, r.mode)]), _plant_figures(r), span) for r in after]


def _cell(x: float) -> str:
    return "-" if np.isnan(x) else ("not detected" if np.isinf(x) else f"{x:.4g}")


def cases_markdown(sections: list[tuple[str, str, list[CaseComparison]]]) -> str:
    """The section of docs/campaign.md that runs the tables above with the locked-in loop too;
    ``sections``: (title, which specs were compared, rows)."""
    lines = [COMPENSATION_HEADING, "",
             "The fault-compensation tables above (the cases built from each spec's first scenario; on the plant, "
             "the spec's campaign scenarios over the same noise seeds, off / always / gated), run again with the "
             "locked-in loop of \"Supervisor: before and after\" (*before*: the spec as shipped before, "
             "docs/campaign/before/<name>.yaml, else the spec with the locked-in supervisor) and with the spec "
             f"(*after*, the figures above). *Worse*: the rule of that section, a figure more than {100 * WORSE:g}% "
             f"above before and above {FLOOR:g} of the reference's size (a detection delay: samples, 'not "
             "detected' on some seed counting as the worst; false alarms: a count).", ""]
    for title, what, rows in sections:
        if not rows:
            continue
        names = rows[0].names
        mode = bool(rows[0].mode)
        lines += [f"### {title}", "", what, "",
                  "| case | " + ("mode | " if mode else "") + " | ".join(f"{n}, before | after" for n in names)
                  + " | worse |", "|---|" + ("---|" if mode else "") + "---|---|" * len(names) + "---|"]
        for r in rows:
            cells = " | ".join(f"{_cell(b)} | {_cell(a)}" for b, a in zip(r.before, r.after))
            lines.append(f"| {r.case} | " + (f"{r.mode} | " if mode else "") + f"{cells} | "
                         f"{', '.join(r.worse()) or '-'} |")
        lines.append("")
    return "\n".join(lines)
