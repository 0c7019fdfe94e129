"""``mmdesign generate``: design -> calibrate -> render -> compile -> verify -> write, as one composition.

:func:`design` is the spec -> calibrated design part of it, for every caller that needs a design.

Outputs are assembled in a temporary folder and swapped in for ``generated/<name>/``
only when every stage has passed, so a failed or interrupted run leaves the
previous folder as it was.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .build import build_library
from .build_mimo import build_mimo_library
from .codegen import render
from .codegen_mimo import refuse_uncovered_spec
from .calibrate import calibrated, calibration_plant
from .calibrate_mimo import calibrated_mimo
from .design import Design, synthesize
from .design.artifact import design_json
from .detectability import check_detectable
from .errors import VerifyError
from .fmu import committed_sources
from .outputs import atomic_dir
from .report import render_report
from .spec import Spec
from .verify import verify_design
from .verify_mimo import verify_mimo


def design(spec: Spec) -> Design:
    """The certified design of a spec (stage 3), its detector calibrated on the reference closed
    loop (stage 4b) when compensation is 'gated' (a MIMO spec's per-fault detectors: calibrate_mimo)."""
    d = synthesize(spec)
    return calibrated(d) if spec.is_siso else calibrated_mimo(d)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Stages:
    """What a SISO and a MIMO ``generate`` do differently: the stage functions. The order of the
    stages and what is printed are :func:`generate`'s, one sequence for both."""

    admit: Callable[[Spec], None]  # before the design: refuse what the C does not cover
    check: Callable[[Spec, Design, bool], None]  # after the design (the bool: ``force``)
    build: Callable[[dict[str, str], Design, Path], Any]  # the compiled library of the C sources
    verify: Callable[[Design, Any], Any]  # the compiled library against the Python reference
    label: Callable[[Spec], str]  # after the spec's name on the first line printed


def _check_detectable(spec: Spec, d: Design, force: bool) -> None:
    """A gated design whose detector misses its own scenarios' faults is refused unless ``force``."""
    if d.detector is not None and not force:
        check_detectable(d, d.detector, calibration_plant(spec))


SISO = _Stages(admit=lambda spec: None, check=_check_detectable,
               build=lambda library, d, folder: build_library(library, d, folder=folder),
               verify=lambda d, lib: verify_design(d, lib), label=lambda spec: "")
MIMO = _Stages(admit=refuse_uncovered_spec, check=lambda spec, d, force: None,
               build=lambda library, d, folder: build_mimo_library(library, d, folder=folder),  # type: ignore[arg-type]
               verify=lambda d, lib: verify_mimo(d, lib),  # type: ignore[arg-type]
               label=lambda spec: f" (MIMO: m = {spec.inputs}, p = {spec.outputs}, q = {spec.faults})")


def generate(spec: Spec, out: Path, verify: bool = True, force: bool = False, firmware: Path | None = None) -> str:
    """Generate ``out`` (``<name>.h``, ``<name>.c``, ``design.json``, ``README.md``, the FMU's
    ``modelDescription.xml`` and ``<name>_fmi2.c`` and, when verified, ``report.html``); return a
    summary whose first line counts the files written. ``firmware``: the firmware.json whose figures
    the report, the README and the header show.

    The C is compiled with the strict flags (also with ``verify`` off: a C that does not compile is never
    written) and verified against the Python reference (mmdesign.verify); a gated SISO design whose
    detector misses its own scenarios' faults is refused unless ``force``. A MIMO spec (issue 19) gets
    the MIMO library, verified against its reference (mmdesign.verify_mimo); its C is refused (exit 3) where the spec uses what
    the MIMO C does not cover (mmdesign.codegen_mimo.refuse_uncovered), before the design."""
    stages = SISO if spec.is_siso else MIMO
    stages.admit(spec)
    d = design(spec)
    stages.check(spec, d, force)
    files = render(d, firmware=firmware)
    files["design.json"] = design_json(d)
    library = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    files.update(committed_sources(d))  # the FMU's description and FMI wrapper (mmdesign fmu builds the FMU)
    checks: list[str] = []
    with tempfile.TemporaryDirectory(prefix="mmdesign-build-") as tmp:  # compiled also when not verified
        lib = stages.build(library, d, Path(tmp))
        if verify:
            report = stages.verify(d, lib)
            checks.append(report.text())
            if not report.ok:
                raise VerifyError(report.text(), report)
            files["report.html"] = render_report(d, report, firmware)
    with atomic_dir(out) as folder:
        for fname, text in sorted(files.items()):
            (folder / fname).write_text(text)
    return "\n".join([f"generated '{spec.name}'{stages.label(spec)}: alpha = {d.observer.alpha:.6g}, "
                      f"{len(files)} files", *checks, f"wrote {out}/: " + ", ".join(sorted(files))])
