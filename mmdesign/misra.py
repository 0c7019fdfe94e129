"""MISRA C:2012 findings of the generated C, from cppcheck's ``misra`` addon, with the deviation record.

The addon reports rule numbers only (the rule texts are not free to ship), so the category of
each rule (mandatory, required, advisory) is given here for the rules it has ever reported on
our code. The generated C must have no finding of a mandatory or required rule. An advisory
finding stays only where :data:`DEVIATIONS` records why, as MISRA compliance asks (a deviation
record); each record names the construct it covers, and a finding on any other construct is new.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

# Categories from the MISRA C:2012 guidelines (Amendment 2 numbering) of the rules the addon checks
# and that it has reported on generated code; an unknown rule counts as required until classified.
CATEGORY = {
    "2.5": "advisory", "2.7": "advisory", "8.7": "advisory", "8.9": "advisory", "8.13": "advisory",
    "10.1": "required", "10.3": "required", "10.4": "required", "10.6": "required", "10.8": "required",
    "12.1": "advisory", "13.4": "advisory", "14.4": "required", "15.5": "advisory", "15.6": "required",
    "15.7": "required", "17.7": "required", "17.8": "advisory", "19.2": "advisory", "20.1": "advisory",
    "21.1": "required", "21.2": "required",
}


@dataclass(frozen=True)
class Deviation:
    """A recorded deviation: the rule, the source construct it covers (a regex on the line), why."""

    rule: str
    construct: str
    reason: str


DEVIATIONS = (
    Deviation("8.9", r"^static const (\w+_real_t|float|double) [A-Z0-9_]+(\[\d+\])*\s*=",
              "The design's constant tables (gains, model matrices, centers) are defined once at file "
              "scope, in the order of the paper's equations, so that a reviewer reads them in one "
              "place beside the design report; each is used by one function only. They are const and "
              "static (internal linkage, read-only memory), which is what rule 8.9 protects."),
    Deviation("8.9", r"^static const (\w+_real_t|unsigned int|uint32_t) [A-Z0-9_]+(\[\d+\])?\s*=",
              "Scalar design constants (sigma^2, limits, the supervisor's dwell, the detector's sample "
              "counts, per fault in a MIMO library) sit with the tables above, for the same reason."),
    Deviation("2.5", r"^#define [A-Z0-9_]+_N\b",
              "<NAME>_N (the order n of the compact multimodel) is part of the documented header API for "
              "the integrator's own buffers, even where the library itself does not use it."),
    Deviation("2.5", r"^#define [A-Z0-9_]+_COMPENSATION_[A-Z]+ ",
              "The compensation modes are the documented argument values of <name>_set_compensation; a "
              "MIMO design without a calibrated detector keeps COMPENSATION_GATED in its header (documented "
              "there as unavailable) so that one application source serves every design."),
    Deviation("15.5", r"^\s*return;",
              "The early return of a corrupted state (STATUS_STATE_INVALID: u_safe, flag) keeps that path "
              "short and visible at the top of the step; a single exit would nest the whole step inside "
              "one condition."),
)


@dataclass(frozen=True)
class Finding:
    file: str
    line: int
    rule: str
    text: str  # the source line

    @property
    def category(self) -> str:
        return CATEGORY.get(self.rule, "required")

    @property
    def deviation(self) -> Deviation | None:
        if self.category != "advisory":
            return None
        for dev in DEVIATIONS:
            if dev.rule == self.rule and re.search(dev.construct, self.text):
                return dev
        return None


FINDING = re.compile(r"^(?P<file>[^:\s]+):(?P<line>\d+):\d+: .*\[misra-c2012-(?P<rule>[\d.]+)\]$")


def available() -> bool:
    return shutil.which("cppcheck") is not None


def check_sources(files: dict[str, str]) -> list[Finding]:
    """Run the addon on the C sources ``{file name: text}`` and return every finding, sorted."""
    if not available():
        raise FileNotFoundError("cppcheck is not installed (Debian package cppcheck)")
    with tempfile.TemporaryDirectory(prefix="mmdesign-misra-") as tmp:
        folder = Path(tmp)
        for name, text in files.items():
            (folder / name).write_text(text)
        sources = sorted(n for n in files if n.endswith(".c"))
        proc = subprocess.run(["cppcheck", "--addon=misra", "--std=c99", "--quiet", f"-I{folder}", *sources],
                              cwd=folder, capture_output=True, text=True, timeout=300)
    out = []
    for line in proc.stderr.splitlines():
        m = FINDING.match(line.strip())
        if m:
            fname, lineno = Path(m["file"]).name, int(m["line"])
            src = files[fname].splitlines()[lineno - 1] if fname in files else ""
            out.append(Finding(fname, lineno, m["rule"], src))
    return sorted(set(out), key=lambda f: (f.file, f.line, f.rule))


def by_rule(findings: list[Finding]) -> list[tuple[str, str, int, int]]:
    """(rule, category, findings, of which deviated) per rule, in rule order."""
    total = Counter(f.rule for f in findings)
    deviated = Counter(f.rule for f in findings if f.deviation is not None)
    key = lambda r: tuple(int(p) for p in r.split("."))  # noqa: E731
    return [(r, CATEGORY.get(r, "required"), total[r], deviated[r]) for r in sorted(total, key=key)]


def undeviated(findings: list[Finding]) -> list[Finding]:
    """Findings that the deviation record does not cover: required or mandatory rules, or new constructs."""
    return [f for f in findings if f.deviation is None]
