"""Firmware target of a design: Cortex-M4F object, sizes, stack, PIL and host checks.

Used by ``firmware/report.py`` (``make firmware``) and ``tests/test_firmware.py``.
Unlike ``firmware/pil.py`` (toolchain helpers only), this module imports
``mmdesign``: it renders a design's controller in a given precision and

* cross-compiles it to an object with the C contract's strict warnings plus
  ``-fstack-usage -fcallgraph-info=su`` (:func:`cross_object`), whose size, undefined
  symbols and static worst-case stack of ``<name>_step`` it reads;
* links it alone with newlib's libm (:func:`link_alone`), to see every symbol the
  controller pulls in (no ``malloc``/``free``);
* builds the PIL harness (``templates/pil_main.c.j2``) of a scenario, runs it under
  QEMU and turns its output into a :class:`mmdesign.reference.Trajectory`
  (:func:`pil_elf`, :func:`run_pil`), compared with the Python reference by
  :func:`mmdesign.verify.compare`;
* builds the same harness for the host, with sanitizers (:func:`host_harness`) or for
  ``valgrind --tool=callgrind`` (:func:`callgrind_instructions`).

All artefacts go to a caller-chosen folder (``build/firmware/`` for the report).
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np

from mmdesign.build import FLOAT_FLAGS, LIBRARY_FLAGS, STRICT_FLAGS
from mmdesign.codegen import render
from mmdesign.design import Design
from mmdesign.model import initial_plant_state
from mmdesign.reference import Trajectory, scenario_signals, simulate
from mmdesign.spec import Scenario
from mmdesign.verify import RunCheck, compare, tolerances

FIRMWARE_DIR = Path(__file__).resolve().parent
STACK_PROBE_C = FIRMWARE_DIR / "stack_probe.c"

#: Warnings of the cross build: the host contract (mmdesign.build.STRICT_FLAGS) and
#: -Wdouble-promotion in both precisions.
CROSS_WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wdouble-promotion", "-Wfloat-equal",
                  "-Werror")
SANITIZE_FLAGS = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g")
HEAP_SYMBOLS = ("malloc", "calloc", "realloc", "free")
PIL_SIGNALS = ("u", "f_hat", "y_true")  # what the harness prints (besides k and active)
QEMU_TIMEOUT_S = 120.0


def _load_pil() -> ModuleType:
    """firmware/pil.py, a standalone module, shared with tests/test_pil_harness.py."""
    if "pil" in sys.modules and getattr(sys.modules["pil"], "FIRMWARE_DIR", None) == FIRMWARE_DIR:
        return sys.modules["pil"]
    spec = importlib.util.spec_from_file_location("pil", FIRMWARE_DIR / "pil.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["pil"] = module
    spec.loader.exec_module(module)
    return module


pil = _load_pil()


class FirmwareError(RuntimeError):
    """A build or run of the firmware flow failed; the message has the command and its output."""


def run(cmd: list[str], timeout: float = 120.0, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, errors="replace", timeout=timeout, cwd=cwd,
                          stdin=subprocess.DEVNULL, check=False)


def checked(cmd: list[str], what: str, **kw) -> subprocess.CompletedProcess:
    res = run(cmd, **kw)
    if res.returncode != 0:
        raise FirmwareError(f"{what} failed (status {res.returncode}):\n{' '.join(cmd)}\n{res.stdout}{res.stderr}")
    return res


# ---------------------------------------------------------------------------------- sources


def write_sources(d: Design, precision: str, folder: Path) -> tuple[Path, Path]:
    """Render the controller library of ``d`` in ``precision`` into ``folder``; (``.c``, ``.h``)."""
    folder.mkdir(parents=True, exist_ok=True)
    name = d.spec.name
    for fname, text in render(d, precision).items():
        if fname.endswith((".c", ".h")):
            (folder / fname).write_text(text)
    return folder / f"{name}.c", folder / f"{name}.h"


# ---------------------------------------------------------------------------------- object


@dataclass(frozen=True)
class StackFrame:
    function: str
    bytes: int
    qualifier: str  # "static", "dynamic" or "dynamic,bounded" (gcc -fstack-usage)


@dataclass(frozen=True)
class StackReport:
    """Worst-case stack of an entry point from the .su frames and the .ci call graph."""

    entry: str
    bytes: int  # sum of the frames along the deepest path inside the object
    path: tuple[str, ...]  # that path, entry first
    all_static: bool  # every frame reachable from the entry is "static"
    external: tuple[str, ...]  # callees outside the object (libm), not in the .su figure
    frames: tuple[StackFrame, ...]  # every reachable frame


@dataclass
class ControllerObject:
    """A cross-compiled controller: ``<name>.o`` with its .su/.ci files."""

    name: str
    precision: str
    folder: Path
    c_file: Path
    obj: Path
    text: int = 0
    data: int = 0
    bss: int = 0
    frames: dict[str, StackFrame] = field(default_factory=dict)
    edges: dict[str, set[str]] = field(default_factory=dict)
    undefined: tuple[str, ...] = ()
    defined: tuple[str, ...] = ()

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss

    def stack(self, entry: str | None = None) -> StackReport:
        """Worst-case stack of ``entry`` (default ``<name>_step``): the deepest path of frames."""
        entry = entry or f"{self.name}_step"
        if entry not in self.frames:
            raise FirmwareError(f"no -fstack-usage entry for {entry} in {self.obj}")
        external: set[str] = set()
        reachable: dict[str, StackFrame] = {}

        def deepest(fn: str, seen: tuple[str, ...]) -> tuple[int, tuple[str, ...]]:
            if fn in seen:
                raise FirmwareError(f"recursion through {fn} in {self.obj}: no static stack bound")
            frame = self.frames[fn]
            reachable[fn] = frame
            best, best_path = 0, ()
            for callee in sorted(self.edges.get(fn, ())):
                if callee not in self.frames:
                    external.add(callee)
                    continue
                b, p = deepest(callee, seen + (fn,))
                if b > best:
                    best, best_path = b, p
            return frame.bytes + best, (fn,) + best_path

        total, path = deepest(entry, ())
        return StackReport(entry, total, path, all(f.qualifier == "static" for f in reachable.values()),
                           tuple(sorted(external)), tuple(reachable.values()))


def parse_su(path: Path) -> dict[str, StackFrame]:
    frames = {}
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        loc, size, qualifier = line.rsplit("\t", 2)
        fn = loc.rsplit(":", 1)[-1]
        frames[fn] = StackFrame(fn, int(size), qualifier.strip())
    return frames


def parse_ci(path: Path) -> dict[str, set[str]]:
    """Edges of a gcc -fcallgraph-info file (VCG); node titles 'file.c:fn' are reduced to 'fn'."""
    edges: dict[str, set[str]] = {}
    strip = lambda t: t.rsplit(":", 1)[-1]  # noqa: E731
    for m in re.finditer(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"', path.read_text()):
        edges.setdefault(strip(m.group(1)), set()).add(strip(m.group(2)))
    return edges


def nm_symbols(obj: Path, *flags: str) -> list[str]:
    res = checked(["arm-none-eabi-nm", *flags, str(obj)], "arm-none-eabi-nm")
    return [line.split()[-1] for line in res.stdout.splitlines() if line.strip()]


def cross_object(d: Design, precision: str, folder: Path) -> ControllerObject:
    """Render and cross-compile ``d``'s controller to ``folder/<name>.o`` for Cortex-M4F.

    Flags: ``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -O2 -std=c99``, the
    strict warnings with ``-Wdouble-promotion -Werror``, ``-Wpadded`` (``LIBRARY_FLAGS``),
    ``-fstack-usage -fcallgraph-info=su``.
    """
    c_file, _ = write_sources(d, precision, folder)
    name = d.spec.name
    obj = folder / f"{name}.o"
    cmd = ["arm-none-eabi-gcc", *pil.BASE_CFLAGS, *CROSS_WARNINGS, *LIBRARY_FLAGS, "-fstack-usage", "-fcallgraph-info=su",
           f"-I{folder}", "-c", str(c_file), "-o", str(obj)]
    checked(cmd, f"cross-compiling {c_file.name} ({precision})", cwd=folder)
    co = ControllerObject(name, precision, folder, c_file, obj)
    sizes = pil.elf_size(obj)
    co.text, co.data, co.bss = sizes["text"], sizes["data"], sizes["bss"]
    co.frames = parse_su(folder / f"{name}.su")
    co.edges = parse_ci(folder / f"{name}.ci")
    co.undefined = tuple(nm_symbols(obj, "-u"))
    co.defined = tuple(nm_symbols(obj, "--defined-only"))
    return co


def link_alone(co: ControllerObject) -> Path:
    """Link the controller object alone with newlib (libm, libc, libgcc); entry ``<name>_step``.

    ``--gc-sections`` keeps only what the three API functions reach, so the symbols of the
    result are the controller and exactly the library code it needs.
    """
    elf = co.folder / f"{co.name}_alone.elf"
    n = co.name
    cmd = ["arm-none-eabi-gcc", *pil.CPU_FLAGS, "-nostdlib", "-nostartfiles", "-Wl,--gc-sections",
           f"-Wl,-e,{n}_step", f"-Wl,-u,{n}_init", f"-Wl,-u,{n}_set_compensation", str(co.obj),
           "-Wl,--start-group", "-lm", "-lc", "-lgcc", "-Wl,--end-group", "-o", str(elf)]
    checked(cmd, f"linking {co.obj.name} alone")
    return elf


def elf_symbols(elf: Path) -> list[str]:
    """Every symbol name of an ELF (``arm-none-eabi-nm``)."""
    return nm_symbols(elf)


def heap_symbols(symbols: list[str] | tuple[str, ...]) -> list[str]:
    """The dynamic-memory functions among ``symbols`` (also their reentrant ``_*_r`` forms)."""
    heap = set(HEAP_SYMBOLS) | {f"_{s}_r" for s in HEAP_SYMBOLS}
    return sorted(s for s in symbols if s in heap)


def soft_double_symbols(symbols: list[str] | tuple[str, ...]) -> list[str]:
    """The ARM EABI soft-double helpers (``__aeabi_d*``) among ``symbols``."""
    return sorted(s for s in symbols if s.startswith("__aeabi_d"))


# ---------------------------------------------------------------------------------- stack probe


@dataclass(frozen=True)
class ProbeResult:
    stack: int  # measured high-water mark of <name>_step, libm included (bytes)
    state: int  # sizeof(<name>_state_t) on the target
    out: int  # sizeof(<name>_out_t) on the target


def output_span(d: Design) -> float:
    """A scale of the output for the probe's input sweep: the largest reference of the scenarios."""
    refs = [np.max(np.abs(scenario_signals(sc)[0])) for sc in d.spec.scenarios]
    return float(max(refs)) if refs and max(refs) > 0 else 1.0


def stack_probe(d: Design, co: ControllerObject, span: float | None = None, outputs: int | None = None) -> ProbeResult:
    """Measure ``<name>_step``'s real stack (and the sizes of the state and out types) under QEMU;
    ``outputs``: p of a MIMO controller (vector arguments), ``span`` its output scale."""
    elf = co.folder / f"{co.name}_stack_probe.elf"
    flags = list(CROSS_WARNINGS) + [f"-DPROBE_NAME={co.name}", f'-DPROBE_HEADER="{co.name}.h"',
                                    f"-DPROBE_SCALE={output_span(d) if span is None else span!r}"]
    if outputs is not None:
        flags.append(f"-DPROBE_NY={int(outputs)}")
    try:
        pil.cross_compile([STACK_PROBE_C, co.obj], [co.folder], elf, flags)
    except pil.CrossCompileError as exc:
        raise FirmwareError(str(exc)) from None
    status, out = pil.run_qemu(elf, timeout_s=QEMU_TIMEOUT_S)
    m = re.search(r"# stack (\d+) state (\d+) out (\d+)", out)
    if status != 0 or m is None:
        raise FirmwareError(f"stack probe of {co.name} ({co.precision}) failed, status {status}:\n{out[-2000:]}")
    return ProbeResult(int(m.group(1)), int(m.group(2)), int(m.group(3)))


# ---------------------------------------------------------------------------------- PIL


def pil_context(d: Design, scenario: Scenario, precision: str, steps: int | None = None) -> dict:
    """Template values of ``templates/pil_main.c.j2`` for a scenario (its first ``steps`` samples)."""
    models = d.spec.partial_models
    y_ref, f, noise = scenario_signals(scenario)
    steps = int(steps or scenario.steps)
    x_all = initial_plant_state(models, scenario.x0)
    x0 = np.split(x_all, np.cumsum([m.n for m in models])[:-1])
    return {
        "affine": any(m.affine for m in models), "state_offsets": [m.a for m in models],
        "output_offsets": [m.c0 for m in models],
        "name": d.spec.name, "real_t_is_float": precision == "float", "Nm": d.mm.Nm,
        "n": [m.n for m in models], "A": [m.A for m in models], "B": [m.B for m in models],
        "C": [m.C for m in models], "F": d.mm.F, "centers": d.mm.centers, "sigma2": d.mm.sigma * d.mm.sigma,
        "u_initial": d.spec.controller.u_initial, "x0": x0, "steps": steps,
        "y_ref": y_ref[:steps], "fault": f[:steps], "noise": noise[:steps],
        "disturbance": scenario.disturbance_signal()[:steps] if scenario.disturbance is not None else None,
    }


def write_harness(d: Design, scenario: Scenario, precision: str, folder: Path) -> Path:
    """Render the PIL harness main of ``scenario`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    main_c = folder / f"{d.spec.name}_{scenario.name}_pil_main.c"
    main_c.write_text(pil.render_pil_main(pil_context(d, scenario, precision)))
    return main_c


def pil_elf(d: Design, scenario: Scenario, co: ControllerObject) -> Path:
    """Cross-compile the PIL harness of ``scenario`` and link it with the controller object."""
    main_c = write_harness(d, scenario, co.precision, co.folder)
    elf = co.folder / f"{co.name}_{scenario.name}_pil.elf"
    try:
        pil.cross_compile([main_c, co.obj], [co.folder], elf, list(CROSS_WARNINGS))
    except pil.CrossCompileError as exc:
        raise FirmwareError(str(exc)) from None
    return elf


def trajectory_from_output(stdout: str, d: Design, scenario: Scenario, ftc: bool, backend: str) -> Trajectory:
    """The printed ``k u f_hat active y_true`` rows as a Trajectory (unrecorded signals are NaN)."""
    rows = pil.parse_pil_output(stdout)
    if [r[0] for r in rows] != list(range(len(rows))):
        raise FirmwareError(f"{backend} output of {scenario.name}: samples out of order")
    k = len(rows)
    col = lambda i: np.array([r[i] for r in rows], dtype=float)  # noqa: E731
    nan = lambda *shape: np.full(shape, np.nan)  # noqa: E731
    y_ref, f, _ = scenario_signals(scenario)
    Nm, n1 = d.mm.Nm, d.mm.n + 1
    return Trajectory(y_ref=y_ref[:k], y_meas=nan(k), y_true=col(4), u=col(1), f=f[:k], f_hat=col(2),
                      active=np.array([r[3] for r in rows], dtype=int), status=np.zeros(k, dtype=int),
                      xhat=nan(k, n1), x=nan(k, d.mm.n), J=nan(k, Nm), u_i=nan(k, Nm),
                      meta={"backend": backend, "scenario": scenario.name, "ftc": ftc})


def reference_ftc(d: Design) -> str:
    """The compensation mode that <name>_init() selects ('always', 'gated' or 'off'), hence the
    Python run to compare with."""
    return d.spec.compensation


def run_pil(elf: Path, d: Design, scenario: Scenario) -> Trajectory:
    """Run a PIL ELF under QEMU in instruction-counting mode (``-icount shift=0``); a non-zero exit
    status (fault, abort) is a FirmwareError. ``meta["step_ticks"]``: the harness's SysTick figures
    (:class:`pil.StepTicks`, instructions inside ``<name>_step``)."""
    res = pil.run_qemu_full(elf, timeout_s=QEMU_TIMEOUT_S, icount=True)
    if res.status != 0:
        raise FirmwareError(f"PIL run of {elf.name} ended with QEMU status {res.status}:\n{res.stdout[-2000:]}"
                            f"{res.stderr[-1000:]}")
    traj = trajectory_from_output(res.stdout, d, scenario, reference_ftc(d), "pil")
    traj.meta["step_ticks"] = pil.parse_step_ticks(res.stdout)
    return traj


def compare_to_reference(d: Design, scenario: Scenario, got: Trajectory, precision: str,
                         py: Trajectory | None = None) -> RunCheck:
    """:func:`mmdesign.verify.compare` of a printed run against the Python reference, with the
    tolerance and tie margin of ``precision``, on the signals the harness prints."""
    py = py or simulate(d, scenario, ftc=reference_ftc(d))
    if len(got.u) != len(py.u):
        raise FirmwareError(f"{scenario.name}: {len(got.u)} samples printed, the reference has {len(py.u)}")
    tol, tie = tolerances(d, precision)
    return compare(py, got, d, tol, tie, signals=PIL_SIGNALS, magnitude=precision == "float")



def pil_check(d: Design, scenario: Scenario, precision: str, folder: Path,
              py: Trajectory | None = None) -> tuple[Trajectory, RunCheck]:
    """Cross-compile the controller of ``d`` in ``precision`` into ``folder``, run ``scenario``'s PIL image
    under QEMU and compare it with the Python reference (``py``, else simulated here): the printed run and
    its :class:`RunCheck`."""
    got = run_pil(pil_elf(d, scenario, cross_object(d, precision, folder)), d, scenario)
    return got, compare_to_reference(d, scenario, got, precision, py)

# ---------------------------------------------------------------------------------- host builds


def host_compiler() -> str:
    return shutil.which("gcc") or shutil.which("cc") or "gcc"


def host_harness(d: Design, scenario: Scenario, precision: str, folder: Path, sanitize: bool = False) -> Path:
    """The PIL harness and the controller built for the host (gcc), optionally under ASan/UBSan."""
    c_file, _ = write_sources(d, precision, folder)
    main_c = write_harness(d, scenario, precision, folder)
    exe = folder / f"{d.spec.name}_{scenario.name}_{'asan' if sanitize else 'host'}"
    flags = [*STRICT_FLAGS, *FLOAT_FLAGS] + (list(SANITIZE_FLAGS) if sanitize else [])
    cmd = [host_compiler(), *flags, f"-I{folder}", str(main_c), str(c_file), "-o", str(exe), "-lm"]
    checked(cmd, f"host build of {exe.name}")
    return exe


@dataclass(frozen=True)
class HostRun:
    status: int
    stdout: str
    stderr: str


def run_host(exe: Path, timeout: float = 120.0) -> HostRun:
    env_opts = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:halt_on_error=1",
                "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
    res = subprocess.run([str(exe)], capture_output=True, text=True, errors="replace", timeout=timeout,
                         stdin=subprocess.DEVNULL, env={**os.environ, **env_opts}, check=False)
    return HostRun(res.returncode, res.stdout, res.stderr)


def callgrind_instructions(exe: Path, name: str, steps: int) -> float:
    """Mean instructions (Ir) per ``<name>_step`` call, callees included, under callgrind."""
    out = exe.with_suffix(".callgrind")
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
           f"--toggle-collect={name}_step", str(exe)]
    res = run(cmd, timeout=300.0)
    if res.returncode != 0:
        raise FirmwareError(f"callgrind failed (status {res.returncode}):\n{res.stderr[-2000:]}")
    m = re.search(r"^(?:summary|totals):\s*(\d+)", out.read_text(), re.M)
    if m is None:
        raise FirmwareError(f"no instruction total in {out}")
    return int(m.group(1)) / steps
