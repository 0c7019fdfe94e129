"""``mmdesign generate``: design -> calibrate -> render -> compile -> verify -> write, as one composition.

:func:`design` is the spec -> calibrated design part of it, for every caller that needs a design.

Outputs are assembled in a temporary folder and swapped in for ``generated/<name>/``
only when every stage has passed, so a failed or interrupted run leaves the
previous folder as it was.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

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


def generate(spec: Spec, out: Path, verify: bool = True, force: bool = False, firmware: Path | None = None) -> str:
    """Generate ``out`` (``<name>.h``, ``<name>.c``, ``design.json``, ``README.md``, the FMU's
    ``modelDescription.xml`` and ``<name>_fmi2.c`` and, when verified, ``report.html``); return a
    summary. ``firmware``: the firmware.json whose figures the report, the README and the header show.

    A gated design whose detector misses its own scenarios' faults is refused unless ``force``. A MIMO spec
    gets the MIMO library (:func:`generate_mimo`)."""
    if not spec.is_siso:
        return generate_mimo(spec, out, verify, firmware)
    d = design(spec)
    if d.detector is not None and not force:
        check_detectable(d, d.detector, calibration_plant(spec))
    files = render(d, firmware=firmware)
    files["design.json"] = design_json(d)
    library = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    files.update(committed_sources(d))  # the FMU's description and FMI wrapper (mmdesign fmu builds the FMU)
    with tempfile.TemporaryDirectory(prefix="mmdesign-build-") as tmp:
        lib = build_library(library, d, folder=Path(tmp))
        lines = [f"generated '{spec.name}': alpha = {d.observer.alpha:.6g}, {{files}} files"]  # counted when written
        if verify:
            report = verify_design(d, lib)
            lines.append(report.text())
            if not report.ok:
                raise VerifyError(report.text(), report)
            files["report.html"] = render_report(d, report, firmware)
    with atomic_dir(out) as folder:
        for fname, text in sorted(files.items()):
            (folder / fname).write_text(text)
    lines[0] = lines[0].replace("{files}", str(len(files)))  # report.html is added after the first line
    lines.append(f"wrote {out}/: " + ", ".join(sorted(files)))
    return "\n".join(lines)


def generate_mimo(spec: Spec, out: Path, verify: bool = True, firmware: Path | None = None) -> str:
    """``generate`` of a MIMO spec (issue 19): ``<name>.h``, ``<name>.c``, ``README.md``, ``design.json`` and
    the FMU's ``modelDescription.xml`` and ``<name>_fmi2.c``, verified against the Python reference
    (mmdesign.verify_mimo) before anything is written, and when verified ``report.html``
    (mmdesign.report_mimo). ``firmware``: the firmware.json whose figures the README, the header and the
    report quote (``make firmware`` measures the MIMO specs of generated/ too). The C is refused
    (exit 3) where the spec uses what the MIMO C does not cover (mmdesign.codegen_mimo.refuse_uncovered),
    before the design."""
    refuse_uncovered_spec(spec)
    d = design(spec)
    files = render(d, firmware=firmware)
    files["design.json"] = design_json(d)
    library = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    files.update(committed_sources(d))  # the FMU's description and FMI wrapper (mmdesign fmu builds the FMU)
    lines = [f"generated '{spec.name}' (MIMO: m = {spec.inputs}, p = {spec.outputs}, q = {spec.faults}): "
             f"alpha = {d.observer.alpha:.6g}, {len(files)} files"]
    if verify:
        with tempfile.TemporaryDirectory(prefix="mmdesign-build-") as tmp:
            report = verify_mimo(d, build_mimo_library(library, d, folder=Path(tmp)))  # type: ignore[arg-type]
        lines.append(report.text())
        if not report.ok:
            raise VerifyError(report.text(), report)
        files["report.html"] = render_report(d, report, firmware)
    with atomic_dir(out) as folder:
        for fname, text in sorted(files.items()):
            (folder / fname).write_text(text)
    lines.append(f"wrote {out}/: " + ", ".join(sorted(files)))
    return "\n".join(lines)
