"""The optional ``campaign:`` section of a spec: the scenarios a campaign runs, and how it judges them.

::

    campaign:
      settle: 150                  # samples after k = 0 and each reference change left out of
                                   # rms_settled and peak (default: detector.settle)
      phases: {heating: 0, hold: 150, cooling: 600}   # named from a first sample on (report only)
      tolerances: {rms_settled: 0.5, peak: 1.5, detection_delay: 60, false_alarm: 0}
      window: 120                  # samples of rms_after from the fault's (or disturbance's) start
                                   # (default: to the end of the run)
      scenarios:                   # the form of the spec's scenarios, plus `disturbance`
        - name: sensor_step
          description: +3 K sensor step during the hold
          ...

Without the section a campaign runs the spec's ``scenarios``. The scenarios are read by
:mod:`mmdesign.spec` (the same reader as ``scenarios``); this module reads the rest.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

METRICS = ("rms", "rms_settled", "peak", "detected", "detection_delay", "false_alarm", "f_hat_rms", "switches",
           "saturated_share", "dominant_share", "rms_after")
# figures that a tolerance bounds from above (detected is what the others judge; a share on the
# dominant model is better the larger it is)
TOLERABLE = tuple(m for m in METRICS if m not in ("detected", "dominant_share"))
MAX_PHASES = 50


@dataclass(frozen=True)
class CampaignSpec:
    """The validated ``campaign:`` section."""

    scenarios: tuple[Any, ...]  # spec.Scenario
    settle: int | None = None
    phases: tuple[tuple[str, int], ...] = ()
    tolerances: tuple[tuple[str, float], ...] = ()
    window: int | None = None  # samples of rms_after (None: from the fault's start to the end of the run)


class Checker(Protocol):
    def get(self, path: tuple[Any, ...]) -> Any: ...
    def fail(self, path: tuple[Any, ...], message: str, expected: str, *, at_key: bool = False) -> None: ...


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _shown(x: Any) -> str:
    if isinstance(x, str):
        return f"a string ('{x[:40]}')"
    if isinstance(x, bool) or x is None:
        return repr(x)
    return {list: "a list", dict: "a mapping"}.get(type(x), f"{x}")


def read_campaign_extras(ck: Checker, base: tuple[Any, ...], max_steps: int) -> tuple[Any, Any, Any, Any] | None:
    """(settle, phases, tolerances, window) of the section at ``base``, or None after located problems."""
    ok = True
    settle = ck.get(base + ("settle",)) if isinstance(ck.get(base), dict) and "settle" in ck.get(base) else None
    if settle is not None and not (_is_int(settle) and 0 <= settle <= max_steps):
        ck.fail(base + ("settle",), f"is {_shown(settle)}", f"an integer number of samples in [0, {max_steps}]")
        ok = False
    window = ck.get(base + ("window",)) if isinstance(ck.get(base), dict) and "window" in ck.get(base) else None
    if window is not None and not (_is_int(window) and 1 <= window <= max_steps):
        ck.fail(base + ("window",), f"is {_shown(window)}", f"an integer number of samples in [1, {max_steps}]")
        ok = False
    section = ck.get(base) if isinstance(ck.get(base), dict) else {}
    phases: list[tuple[str, int]] = []
    if "phases" in section:
        value = section["phases"]
        what = "a mapping phase name: first sample, from k = 0 on, increasing"
        if not isinstance(value, dict) or not value or len(value) > MAX_PHASES:
            ck.fail(base + ("phases",), f"is {_shown(value)}", what)
            ok = False
        else:
            for name, k in value.items():  # the first wrong phase is reported; the later ones depend on it
                p = base + ("phases", name)
                problem = None
                if not isinstance(name, str) or not name.strip():
                    ck.fail(p, f"'{name}' is not a phase name", "a name (a string)", at_key=True)
                    ok = False
                    break
                if not (_is_int(k) and 0 <= k <= max_steps):
                    problem = (f"is {_shown(k)}", f"the phase's first sample, an integer in [0, {max_steps}]")
                elif not phases and k != 0:
                    problem = (f"the first phase starts at k = {k}", "the first phase at k = 0")
                elif phases and k <= phases[-1][1]:
                    problem = (f"k = {k} is not after the previous phase's {phases[-1][1]}", what)
                if problem is not None:
                    ck.fail(p, *problem)
                    ok = False
                    break
                phases.append((name, int(k)))
    tolerances: list[tuple[str, float]] = []
    if "tolerances" in section:
        value = section["tolerances"]
        if not isinstance(value, dict) or not value:
            ck.fail(base + ("tolerances",), f"is {_shown(value)}", "a mapping figure: largest acceptable value, "
                    "figures among " + ", ".join(TOLERABLE))
            ok = False
        else:
            for name, limit in value.items():
                p = base + ("tolerances", name)
                if name not in TOLERABLE:
                    import difflib

                    close = difflib.get_close_matches(str(name), TOLERABLE, n=1)
                    hint = f" (did you mean '{close[0]}'?)" if close else ""
                    ck.fail(p, f"'{name}' is not a campaign figure{hint}", "one of " + ", ".join(TOLERABLE),
                            at_key=True)
                    ok = False
                elif not (isinstance(limit, (int, float)) and not isinstance(limit, bool)
                          and math.isfinite(float(limit)) and limit >= 0):
                    ck.fail(p, f"is {_shown(limit)}", "a finite largest acceptable value >= 0")
                    ok = False
                else:
                    tolerances.append((str(name), float(limit)))
    if not ok:
        return None
    return (None if settle is None else int(settle)), tuple(phases), tuple(tolerances), \
        (None if window is None else int(window))
