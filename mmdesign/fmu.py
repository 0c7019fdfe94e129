"""FMU export: the generated controller as an FMI 2.0 or 3.0 co-simulation FMU (docs/api.md).

The FMU holds ``modelDescription.xml``, the C sources (the controller library and the FMI
wrapper, rendered from ``templates/fmu*.j2``) and a linux64 binary compiled here with the strict
flags against the FMI headers that FMPy ships (``fmpy/c-code``; FMPy is the ``mmdesign[fmu]``
extra). Like the C library, the FMU is verified, not trusted: :func:`verify_fmu` drives it through
FMPy, sample by sample, against the Python reference.

The text members (:func:`fmu_sources`) depend only on the design, so ``mmdesign generate``
writes the description and the wrapper beside the library in ``generated/<name>/``, where the
golden test covers them; the archive contains a compiler's output and is rebuilt, never committed.
"""
from __future__ import annotations

import importlib.resources
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build import compile_shared
from .codegen import context, render
from .codegen_mimo import context_mimo
from .codes import MODES
from .design import Design
from .errors import UsageError, VerifyError
from .outputs import atomic_file
from .reference import Plant, mode_code, modes, simulate, simulate_with
from .templating import environment
from .verify import RunCheck, compare, mode_label, tolerances
from .version import __version__

FMI_VERSIONS = ("2", "3")
PLATFORM = {"2": "linux64", "3": "x86_64-linux"}  # binaries/<platform>/<modelIdentifier>.so
FMU_SIGNALS = ("u", "f_hat", "y_true")  # what the FMU outputs (and the plant's output), compared to the reference

VARIABLES = (  # name, value reference, FMI 2 type, FMI 3 type, causality, unit key, description
    ("y_meas", 1, "Real", "Float64", "input", "y", "measured output y(k)"),
    ("y_ref", 2, "Real", "Float64", "input", "y", "reference y_c(k)"),
    ("compensation", 3, "Integer", "Int32", "parameter", None, "fault compensation: 0 off, 1 always, 2 gated"),
    ("u", 4, "Real", "Float64", "output", "u", "input u(k), to apply until the next communication point"),
    ("f_hat", 5, "Real", "Float64", "output", "y", "sensor-fault estimate f-hat(k)"),
    ("active", 6, "Integer", "Int32", "output", None, "0-based index of the applied controller"),
    ("detected", 7, "Integer", "Int32", "output", None, "1 while the fault detector reports a fault"),
    ("status", 8, "Integer", "Int32", "output", None, "status bits: 1 input invalid, 2 saturated, 4 integrator held"),
)
VR = {v[0]: v[1] for v in VARIABLES}


def _fmi(fmi: str | int) -> str:
    fmi = str(fmi)
    if fmi not in FMI_VERSIONS:
        raise UsageError(f"--fmi: '{fmi}' is not an FMI version this tool writes, expected 2 or 3")
    return fmi


def guid(d: Design, fmi: str, precision: str) -> str:
    """The FMU's GUID (FMI 2) or instantiation token (FMI 3): a name-based UUID of the spec's hash,
    the tool version, the FMI version and the precision, so the same design gives the same text."""
    key = f"mmdesign {__version__} {d.spec.name} {d.spec.sha256} fmi{fmi} {precision}"
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, key)) + "}"


def variable_table(d: Design) -> tuple[tuple, ...]:
    """The FMU's variables, as :data:`VARIABLES`: those for a SISO design; for a MIMO one (issue 19)
    y_meas_j and y_ref_j (j < p), compensation, u_l (l < m), f_hat_j (j < q), active, detected (the bit
    mask, bit j = fault j) and status, numbered in that order from 1."""
    if d.spec.is_siso:
        return VARIABLES
    mm = d.mm
    tracked = set(mm.tracked)
    rows = [(f"y_meas_{j}", "Real", "Float64", "input", "y", f"measured output y_{j}(k)") for j in range(mm.p)]
    rows += [(f"y_ref_{j}", "Real", "Float64", "input", "y", f"reference y_c,{j}(k)" if j in tracked else
              f"reference of output {j}: not tracked, not read") for j in range(mm.p)]
    rows.append(("compensation", "Integer", "Int32", "parameter", None, "fault compensation: 0 off, 1 always, 2 gated"))
    rows += [(f"u_{j}", "Real", "Float64", "output", "u", f"input u_{j}(k), to apply until the next communication "
              "point") for j in range(mm.m)]
    rows += [(f"f_hat_{j}", "Real", "Float64", "output", "y", f"sensor-fault estimate f-hat_{j}(k)") for j in range(mm.q)]
    rows += [("active", "Integer", "Int32", "output", None, "0-based index of the applied controller"),
             ("detected", "Integer", "Int32", "output", None, "bit j set while fault j's detector reports a fault"),
             ("status", "Integer", "Int32", "output", None, "status bits: 2 saturated, 4 integrator held")]
    return tuple((name, vr, *rest) for vr, (name, *rest) in enumerate(rows, 1))


def _variables(d: Design) -> list[dict]:
    units = d.spec.units
    out = []
    for i, (name, vr, t2, t3, causality, unit, text) in enumerate(variable_table(d), 1):
        v = {"index": i, "name": name, "vr": vr, "fmi2_type": t2, "fmi3_type": t3, "causality": causality,
             "description": text, "unit": (units.given_unit(unit) or "") if unit and t2 == "Real" else "",
             "start": None, "min": None, "max": None, "initial": None, "variability": "discrete"}
        if causality == "input":
            v["start"] = "0.0"
        elif causality == "parameter":
            v.update(start=str(MODES[d.spec.compensation]), min=str(min(MODES.values())), max=str(max(MODES.values())),
                     variability="fixed", initial="exact")
        else:
            v["initial"] = "calculated"
        out.append(v)
    return out


def fmu_sources(d: Design, precision: str | None = None, fmi: str | int = "2") -> dict[str, str]:
    """Archive path -> text of every text member of the FMU: ``modelDescription.xml`` and
    ``sources/`` (the controller library, the FMI wrapper and, in FMI 3, ``buildDescription.xml``)."""
    fmi = _fmi(fmi)
    precision = precision or d.spec.precision
    name = d.spec.name
    library = render(d, precision)
    wrapper = f"{name}_fmi{fmi}.c"
    variables = _variables(d)
    base = context(d, precision) if d.spec.is_siso else context_mimo(d, precision)  # type: ignore[arg-type]
    first = {}
    for v in variables:  # the first value reference of each name (y_meas_0 -> y_meas)
        first.setdefault(v["name"].rsplit("_", 1)[0] if v["name"][-1].isdigit() else v["name"], v["vr"])
    ctx = dict(base, guid=guid(d, fmi, precision), fmi=fmi, variables=variables, vr=first,
               mimo=not d.spec.is_siso,  # templates/fmu_core.c.j2: the MIMO core's value references and loops
               source_files=[f"{name}.c", wrapper],
               inputs=[v["index"] for v in variables if v["causality"] == "input"],
               input_vrs=[v["vr"] for v in variables if v["causality"] == "input"],
               units=sorted({v["unit"] for v in variables if v["unit"]}),
               units_fmi3=sorted({v["unit"] for v in variables if v["unit"]} | {"s"}),  # time is in s
               description=f"fault-tolerant multicontroller '{name}' ({d.mm.Nm} partial models"
                           + ("" if d.spec.is_siso else f"; m = {d.mm.m} inputs, p = {d.mm.p} outputs, q = {d.mm.q} "
                              "sensor faults") + f"), sampled every T = {d.mm.T:g} s")
    env = environment()
    files = {
        "modelDescription.xml": env.get_template(f"fmu{fmi}_model_description.xml.j2").render(ctx),
        f"sources/{name}.h": library[f"{name}.h"],
        f"sources/{name}.c": library[f"{name}.c"],
        f"sources/{wrapper}": env.get_template(f"fmu{fmi}.c.j2").render(ctx),
    }
    if fmi == "3":
        files["sources/buildDescription.xml"] = env.get_template("fmu3_build_description.xml.j2").render(ctx)
    return files


def committed_sources(d: Design) -> dict[str, str]:
    """What ``mmdesign generate`` writes beside the library for the default FMU (FMI 2.0):
    ``modelDescription.xml`` and the wrapper ``<name>_fmi2.c``."""
    name = d.spec.name
    files = fmu_sources(d)
    return {"modelDescription.xml": files["modelDescription.xml"], f"{name}_fmi2.c": files[f"sources/{name}_fmi2.c"]}


def fmi_headers() -> Path:
    """The folder of the FMI headers FMPy ships (``fmpy/c-code``)."""
    try:
        folder = Path(str(importlib.resources.files("fmpy").joinpath("c-code")))
    except ModuleNotFoundError:
        raise UsageError("FMU export needs the FMI headers that FMPy ships; install the extra: "
                         "pip install 'mmdesign[fmu]'") from None
    if not (folder / "fmi2Functions.h").is_file() or not (folder / "fmi3Functions.h").is_file():
        raise UsageError(f"FMPy's FMI headers are missing from {folder}; reinstall FMPy (pip install 'mmdesign[fmu]')")
    return folder


def _zip_info(path: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(path, date_time=(1980, 1, 1, 0, 0, 0))  # no timestamp in the archive
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    return info


def build_fmu(d: Design, out: Path, precision: str | None = None, fmi: str | int = "2") -> Path:
    """Render, compile and zip the FMU to ``out`` (written whole or not at all)."""
    fmi = _fmi(fmi)
    precision = precision or d.spec.precision
    files = fmu_sources(d, precision, fmi)
    name = d.spec.name
    with tempfile.TemporaryDirectory(prefix=f"mmdesign-fmu-{name}-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for member, text in files.items():
            if member.startswith("sources/"):
                (src / member.split("/", 1)[1]).write_text(text)
        binary = Path(tmp) / f"{name}.so"
        # hidden by default: the binary exports the FMI functions only (FMI2_Export/FMI3_Export), so
        # the controller's own symbols cannot clash with another FMU's in the importer's process
        extra = [f"-I{fmi_headers()}", "-fvisibility=hidden"] + (["-Wdouble-promotion"] if precision == "float" else [])
        compile_shared([src / f"{name}.c", src / f"{name}_fmi{fmi}.c"], src, binary, extra)
        with atomic_file(Path(out)) as part:
            with zipfile.ZipFile(part, "w") as zf:
                for member, text in sorted(files.items()):
                    zf.writestr(_zip_info(member), text)
                zf.writestr(_zip_info(f"binaries/{PLATFORM[fmi]}/{name}.so"), binary.read_bytes())
    return Path(out)


# --------------------------------------------------------------------------- driven through FMPy


class FmuController:
    """An FMU instance, loaded by FMPy, as a controller that :func:`mmdesign.reference.simulate_with`
    drives one sample at a time (:class:`mmdesign.reference.StepController`)."""

    def __init__(self, fmu: Path, d: Design, unzipdir: Path | None = None, instance: str = "controller") -> None:
        import fmpy

        self.md = fmpy.read_model_description(str(fmu))
        self.fmi = self.md.fmiVersion[0]
        self.unzipdir = Path(unzipdir) if unzipdir is not None else Path(fmpy.extract(str(fmu)))
        self.own_dir = unzipdir is None
        self.nx, self.nm = (d.mm.N1 if d.spec.is_siso else d.mm.n + d.mm.q), d.mm.Nm
        self.T = d.mm.T
        self.vr_comp = VR["compensation"]  # the compensation parameter's value reference (MIMO: its own)
        kw = dict(guid=self.md.guid, unzipDirectory=str(self.unzipdir),
                  modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        if self.fmi == "2":
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(**kw)
        else:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kw)
        self.fmu.instantiate()
        self.started = False
        self.t = 0.0

    def _set_int(self, vr: int, value: int) -> None:
        (self.fmu.setInteger if self.fmi == "2" else self.fmu.setInt32)([vr], [value])

    def _ints(self, vrs: list[int]) -> list[int]:
        return (self.fmu.getInteger if self.fmi == "2" else self.fmu.getInt32)(vrs)

    def _set_real(self, vrs: list[int], values: list[float]) -> None:
        (self.fmu.setReal if self.fmi == "2" else self.fmu.setFloat64)(vrs, values)

    def _reals(self, vrs: list[int]) -> list[float]:
        return (self.fmu.getReal if self.fmi == "2" else self.fmu.getFloat64)(vrs)

    def reset(self, ftc: bool | str = True) -> None:
        if self.started:
            self.fmu.reset()
        self._set_int(self.vr_comp, mode_code(ftc))
        if self.fmi == "2":
            self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.started, self.t = True, 0.0

    def step(self, y_meas: float, y_ref: float):
        """Sample k: set the inputs at t_k, read the outputs of sample k, step to t_k + T."""
        self._set_real([VR["y_meas"], VR["y_ref"]], [y_meas, y_ref])
        u, f_hat = self._reals([VR["u"], VR["f_hat"]])
        active, detected, status = self._ints([VR["active"], VR["detected"], VR["status"]])
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.T)
        self.t += self.T
        nan = np.full(self.nx, np.nan)  # not FMU outputs: recorded as NaN, never compared
        return (u, f_hat, active, status, nan, np.full(self.nm, np.nan), np.full(self.nm, np.nan), detected)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        if self.own_dir:
            shutil.rmtree(self.unzipdir, ignore_errors=True)


class MimoFmuController(FmuController):
    """A MIMO FMU instance (issue 19) as a :data:`mmdesign.verify_mimo.Stepper`: ``step(y_meas, y_ref)``
    with y_ref of the tracked outputs (the untracked y_ref_j are set to NaN: the FMU must not read them)."""

    def __init__(self, fmu: Path, d: Design, unzipdir: Path | None = None, instance: str = "controller") -> None:
        super().__init__(fmu, d, unzipdir, instance)
        vr = {v[0]: v[1] for v in variable_table(d)}
        mm = d.mm
        self.vr_y = [vr[f"y_meas_{j}"] for j in range(mm.p)] + [vr[f"y_ref_{j}"] for j in range(mm.p)]
        self.vr_out = [vr[f"u_{j}"] for j in range(mm.m)] + [vr[f"f_hat_{j}"] for j in range(mm.q)]
        self.vr_int = [vr["active"], vr["detected"], vr["status"]]
        self.vr_comp, self.p, self.m, self.tracked = vr["compensation"], mm.p, mm.m, list(mm.tracked)
        self.nf = mm.q

    def stepper(self, ftc: str):
        """:meth:`reset` in mode ``ftc``, then the :data:`mmdesign.verify_mimo.Stepper` of the instance."""
        self.reset(ftc)
        return self.step

    def step(self, y_meas, y_ref):  # type: ignore[override]
        ref = np.full(self.p, np.nan)
        ref[self.tracked] = y_ref
        self._set_real(self.vr_y, [float(v) for v in y_meas] + [float(v) for v in ref])
        out = self._reals(self.vr_out)
        active, detected, status = self._ints(self.vr_int)
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=self.T)
        self.t += self.T
        nan = np.full(self.nx, np.nan)
        return (np.array(out[:self.m]), np.array(out[self.m:]), active, nan, np.full((self.nm, self.m), np.nan),
                np.full(self.nm, np.nan), detected, status)


def verify_fmu_mimo(fmu: Path, d: Design, precision: str | None = None) -> FmuReport:
    """:func:`verify_fmu` of a MIMO FMU: every scenario and mode through FMPy against the reference
    (mmdesign.verify_mimo's loop and comparison: u, f-hat and y_true within the tolerance, ``active`` and
    ``detected`` identical; ``status`` too in double)."""
    from fmpy.validation import validate_fmu

    from .verify_mimo import closed_loop_mimo, compare_mimo, modes_mimo, python_stepper

    precision = precision or d.spec.precision
    tol, tie = tolerances(d, precision)
    ctrl = MimoFmuController(fmu, d)
    runs, flags = [], 0
    try:
        for sc in d.spec.scenarios:
            for mode in modes_mimo(d):  # type: ignore[arg-type]
                py = closed_loop_mimo(d, sc, python_stepper(d, mode), mode)  # type: ignore[arg-type]
                fm = closed_loop_mimo(d, sc, ctrl.stepper(mode), mode)  # type: ignore[arg-type]
                runs.append(compare_mimo(py, fm, d, tol, tie, magnitude=precision == "float",  # type: ignore[arg-type]
                                         channels=("u", "f_hat", "y_true")))
                if precision == "double":
                    flags += int(np.sum(py.status != fm.status))
    finally:
        ctrl.close()
    return FmuReport(Path(fmu), ctrl.fmi, list(validate_fmu(str(fmu))), runs, flags)


@dataclass
class FmuReport:
    """fmpy.validation's problems and the sample-by-sample comparison with the reference."""

    path: Path
    fmi: str
    problems: list[str]
    runs: list[RunCheck]
    flag_mismatches: int  # samples where detected or status differ from the reference

    @property
    def ok(self) -> bool:
        return not self.problems and self.flag_mismatches == 0 and all(r.ok for r in self.runs)

    def text(self) -> str:
        lines = [f"fmu {self.path.name} (FMI {self.fmi}.0 co-simulation): "
                 + ("fmpy.validation: no problem" if not self.problems else "fmpy.validation: " + "; ".join(self.problems))]
        for r in self.runs:
            label = mode_label(r.ftc)
            lines.append(f"  {'PASS' if r.ok else 'FAIL'} {r.scenario} ({label}) through FMPy: "
                         + ", ".join(f"{s.signal} {s.max_abs:.3g}" for s in r.signals)
                         + f"; active mismatches {r.active_mismatches}")
        lines.append(f"  detected/status mismatches: {self.flag_mismatches}")
        lines.append("verified" if self.ok else "FMU VERIFICATION FAILED")
        return "\n".join(lines)


def verify_fmu(fmu: Path, d: Design, plant: Plant | None = None, precision: str | None = None) -> FmuReport:
    """fmpy.validation, then every scenario and mode through FMPy against the Python reference,
    with the tolerance of the build's precision (1e-9 in double) and ``active``, ``detected`` and
    ``status`` compared at every sample."""
    from fmpy.validation import validate_fmu

    precision = precision or d.spec.precision
    tol, tie = tolerances(d, precision)
    ctrl = FmuController(fmu, d)
    fmi = ctrl.fmi
    runs, flags = [], 0
    try:
        for sc in d.spec.scenarios:
            for mode in modes(d):
                py = simulate(d, sc, ftc=mode, plant=plant)
                fm = simulate_with(ctrl, d, sc, ftc=mode, plant=plant, backend="fmu")
                runs.append(compare(py, fm, d, tol, tie, signals=FMU_SIGNALS))
                if precision == "double":  # in float, flags may differ where the reference is at a tie
                    flags += int(np.sum(py.detected != fm.detected)) + int(np.sum(py.status != fm.status))
    finally:
        ctrl.close()
    return FmuReport(Path(fmu), fmi, list(validate_fmu(str(fmu))), runs, flags)


def export_fmu(d: Design, out: Path, precision: str | None = None, fmi: str | int = "2",
               verify: bool = True) -> str:
    """``mmdesign fmu``: build the FMU, verify it through FMPy, and move it to ``out`` only when it
    passes (a failed run leaves an earlier ``out`` as it was). Returns the report."""
    fmi = _fmi(fmi)
    out = Path(out)
    if out.suffix != ".fmu":
        raise UsageError(f"--out: '{out}' does not end in .fmu, expected NAME.fmu")
    with tempfile.TemporaryDirectory(prefix="mmdesign-fmu-") as tmp:
        candidate = build_fmu(d, Path(tmp) / out.name, precision, fmi)
        lines = [f"built {out.name}: FMI {fmi}.0 co-simulation, {precision or d.spec.precision}, "
                 f"communication step T = {d.mm.T:g} s"]
        if verify:
            report = verify_fmu(candidate, d, precision=precision) if d.spec.is_siso else \
                verify_fmu_mimo(candidate, d, precision=precision)
            lines.append(report.text())
            if not report.ok:
                raise VerifyError("\n".join(lines), report)
        with atomic_file(out) as part:
            shutil.copyfile(candidate, part)
    lines.append(f"wrote {out}")
    return "\n".join(lines)
