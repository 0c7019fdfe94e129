"""Processor-in-the-loop (PIL) helpers: Cortex-M4F cross-build and QEMU run.

Standalone module: only :func:`render_pil_main` and :func:`c_double` import ``mmdesign`` (its one
template environment and literal formatter).  It builds bare-metal
Cortex-M4F programs with ``arm-none-eabi-gcc`` against newlib/librdimon
(ARM semihosting), using ``firmware/startup.c`` and ``firmware/link.ld``,
and runs them on QEMU's ``mps2-an386`` machine, where ``printf`` reaches the
host's stdout and ``exit(n)`` becomes QEMU's exit status.

Exit statuses of programs built here (see ``firmware/startup.c``):

* ``n`` for ``exit(n)`` / ``return n`` from ``main`` (taken modulo 256),
* 97 for a HardFault (bad memory access, undefined instruction,
  ``__builtin_trap()``, integer division by zero, stack overflow),
* 98 for any other unexpected exception or interrupt,
* 1 for ``abort()``.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "CPU_FLAGS",
    "BASE_CFLAGS",
    "LINK_FLAGS",
    "QEMU_COMMAND",
    "QEMU_ICOUNT",
    "INSTRUCTIONS_PER_TICK",
    "StepTicks",
    "EXIT_HARDFAULT",
    "EXIT_UNEXPECTED_EXCEPTION",
    "CrossCompileError",
    "QemuTimeoutError",
    "QemuResult",
    "toolchain_missing",
    "cross_compile",
    "elf_size",
    "run_qemu",
    "run_qemu_full",
    "c_double",
    "render_pil_main",
    "parse_pil_output",
    "parse_step_ticks",
    "icount_probe",
]

FIRMWARE_DIR: Path = Path(__file__).resolve().parent
"""Directory holding ``startup.c``, ``link.ld`` and this module."""


STARTUP_C: Path = FIRMWARE_DIR / "startup.c"
LINKER_SCRIPT: Path = FIRMWARE_DIR / "link.ld"

REQUIRED_TOOLS: tuple[str, ...] = ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")

CPU_FLAGS: tuple[str, ...] = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
"""Cortex-M4F code generation flags (single-precision FPU, hard-float ABI)."""

BASE_CFLAGS: tuple[str, ...] = (*CPU_FLAGS, "-O2", "-std=c99")
"""Compiler flags always used by :func:`cross_compile` (before ``extra_cflags``)."""

LINK_FLAGS: tuple[str, ...] = ("--specs=rdimon.specs", "-nostartfiles")
"""Link flags (``-T link.ld`` and ``-lm`` are added by :func:`cross_compile`)."""

QEMU_COMMAND: tuple[str, ...] = (
    "qemu-system-arm",
    "-machine", "mps2-an386",
    "-cpu", "cortex-m4",
    "-nographic",
    "-monitor", "none",
    "-semihosting-config", "enable=on,target=native",
)
"""QEMU invocation (``-kernel <elf>`` is appended by :func:`run_qemu`)."""

QEMU_ICOUNT: tuple[str, ...] = ("-icount", "shift=0")
"""Instruction-counting mode: QEMU's virtual clock advances exactly 2^0 = 1 ns per executed guest
instruction (TCG icount, precise mode), so a timer read from the guest measures instructions."""

SYSTICK_HZ: float = 25e6
"""The mps2-an386 processor clock (QEMU hw/arm/mps2.c, SYSCLK_FRQ), which drives SysTick with
CLKSOURCE = 1."""

INSTRUCTIONS_PER_TICK: float = 1e9 / SYSTICK_HZ
"""Under :data:`QEMU_ICOUNT`: 40 instructions per SysTick tick (checked on a known loop by
tests/test_firmware.py::test_icount_counts_a_known_loop)."""

EXIT_HARDFAULT: int = 97
"""QEMU exit status when the program takes a HardFault."""

EXIT_UNEXPECTED_EXCEPTION: int = 98
"""QEMU exit status for any other unexpected exception or interrupt."""


class CrossCompileError(RuntimeError):
    """The cross compiler (or linker) failed.

    Attributes:
        command: the command line that failed.
        output: combined stdout/stderr of the compiler.
        returncode: the compiler's exit status.
    """

    def __init__(self, command: Sequence[str], output: str, returncode: int) -> None:
        self.command = list(command)
        self.output = output
        self.returncode = returncode
        super().__init__(
            f"arm-none-eabi-gcc failed with status {returncode}\n"
            f"command: {' '.join(self.command)}\n"
            f"output:\n{output}"
        )


class QemuTimeoutError(RuntimeError):
    """QEMU did not terminate within the timeout (the program hung).

    Attributes:
        timeout_s: the timeout that expired.
        stdout: whatever the program printed before it was killed.
    """

    def __init__(self, elf: Path, timeout_s: float, stdout: str) -> None:
        self.timeout_s = timeout_s
        self.stdout = stdout
        tail = "\n".join(stdout.splitlines()[-5:])
        super().__init__(
            f"QEMU did not finish {elf} within {timeout_s} s (killed); "
            f"last output lines:\n{tail}"
        )


def toolchain_missing() -> list[str]:
    """Return the names of the required tools that are not on ``PATH``.

    The tools are ``arm-none-eabi-gcc``, ``arm-none-eabi-size`` and
    ``qemu-system-arm``; an empty list means the PIL flow can run.
    """
    return [tool for tool in REQUIRED_TOOLS if shutil.which(tool) is None]


def cross_compile(
    sources: Sequence[Path],
    include_dirs: Sequence[Path],
    out_elf: Path,
    extra_cflags: Sequence[str] = (),
) -> None:
    """Compile and link a bare-metal Cortex-M4F program in one compiler call.

    The command is::

        arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfloat-abi=hard
            -mfpu=fpv4-sp-d16 -O2 -std=c99 -I<dir>... <extra_cflags>
            <sources> firmware/startup.c -T firmware/link.ld
            --specs=rdimon.specs -nostartfiles -o <out_elf> -lm

    ``extra_cflags`` (e.g. ``-Wall -Werror``, ``-D...``) apply to every source,
    ``startup.c`` included (it is clean under ``-Wall -Wextra -Wpedantic
    -Wconversion -Wshadow -Wdouble-promotion -Werror``).

    Args:
        sources: C source files of the program (``main`` included).
        include_dirs: directories passed as ``-I``.
        out_elf: the ELF file to write (its parent directory is created).
        extra_cflags: additional compiler flags, placed after the base flags.

    Raises:
        FileNotFoundError: a source file, or the compiler, does not exist.
        CrossCompileError: the compiler or linker reported an error; the
            exception message contains the command and the compiler output.
    """
    compiler = shutil.which("arm-none-eabi-gcc")
    if compiler is None:
        raise FileNotFoundError("arm-none-eabi-gcc not found on PATH")
    for src in sources:
        if not Path(src).is_file():
            raise FileNotFoundError(f"source file not found: {src}")
    out_elf = Path(out_elf)
    out_elf.parent.mkdir(parents=True, exist_ok=True)

    command: list[str] = [compiler, *BASE_CFLAGS]
    command += [f"-I{Path(d)}" for d in include_dirs]
    command += [str(flag) for flag in extra_cflags]
    command += [str(Path(s)) for s in sources]
    command += [str(STARTUP_C), "-T", str(LINKER_SCRIPT), *LINK_FLAGS, "-o", str(out_elf), "-lm"]

    proc = subprocess.run(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        errors="replace",
        check=False,
    )
    if proc.returncode != 0:
        raise CrossCompileError(command, proc.stdout, proc.returncode)


def elf_size(elf: Path) -> dict[str, int]:
    """Return the ``text``, ``data`` and ``bss`` sizes (bytes) of an ELF file.

    Uses ``arm-none-eabi-size`` (Berkeley format).  Flash usage is
    ``text + data``; RAM usage is ``data + bss`` (bss includes the 16 KiB
    stack, the 1 KiB fault stack and the 64 KiB newlib pool).

    Raises:
        RuntimeError: ``arm-none-eabi-size`` failed or printed something
            unexpected.
    """
    proc = subprocess.run(
        ["arm-none-eabi-size", "-B", str(elf)],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        check=False,
    )
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or len(lines) < 2:
        raise RuntimeError(f"arm-none-eabi-size failed on {elf}: {proc.stderr.strip()}")
    fields = lines[1].split()
    return {"text": int(fields[0]), "data": int(fields[1]), "bss": int(fields[2])}


@dataclass(frozen=True)
class QemuResult:
    """Outcome of one QEMU run (see :func:`run_qemu_full`)."""

    status: int
    """QEMU's exit status (negative: killed by that signal, e.g. -6 on lockup)."""
    stdout: str
    """Program output (printf, fault reports)."""
    stderr: str
    """QEMU's own diagnostics (e.g. the register dump of a CPU lockup)."""
    elapsed_s: float
    """Wall-clock duration of the run."""


def run_qemu_full(elf: Path, timeout_s: float = 60, icount: bool = False) -> QemuResult:
    """Like :func:`run_qemu`, but also return QEMU's stderr and the run time; ``icount``: run with
    :data:`QEMU_ICOUNT` (one instruction per ns of virtual time: timers count instructions).

    Raises:
        FileNotFoundError: ``elf`` or ``qemu-system-arm`` does not exist.
        QemuTimeoutError: the program did not terminate within ``timeout_s``.
    """
    elf = Path(elf)
    if not elf.is_file():
        raise FileNotFoundError(f"ELF file not found: {elf}")
    if shutil.which(QEMU_COMMAND[0]) is None:
        raise FileNotFoundError(f"{QEMU_COMMAND[0]} not found on PATH")
    command = [*QEMU_COMMAND, *(QEMU_ICOUNT if icount else ()), "-kernel", str(elf)]
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            command,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            timeout=timeout_s,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        partial = exc.stdout.decode("utf-8", errors="replace") if exc.stdout else ""
        raise QemuTimeoutError(elf, timeout_s, partial) from None
    return QemuResult(
        status=proc.returncode,
        stdout=proc.stdout.decode("utf-8", errors="replace"),
        stderr=proc.stderr.decode("utf-8", errors="replace"),
        elapsed_s=time.perf_counter() - start,
    )


def run_qemu(elf: Path, timeout_s: float = 60) -> tuple[int, str]:
    """Run a program built by :func:`cross_compile` on QEMU ``mps2-an386``.

    The command is ``qemu-system-arm -machine mps2-an386 -cpu cortex-m4
    -nographic -monitor none -semihosting-config enable=on,target=native
    -kernel <elf>`` with stdin from ``/dev/null``, killed after ``timeout_s``.

    Args:
        elf: the ELF file to run.
        timeout_s: wall-clock limit; QEMU is killed when it expires.

    Returns:
        ``(status, stdout)``: QEMU's exit status (the program's ``exit``
        status, 97 on HardFault, see the module docstring) and everything the
        program printed on stdout, including a ``# PIL HARDFAULT ...`` line
        after a fault.  QEMU's own stderr is not returned (use
        :func:`run_qemu_full`); a negative status means QEMU died from that
        signal (-6 after a CPU lockup, i.e. a fault inside the fault handler).

    Raises:
        FileNotFoundError: ``elf`` or ``qemu-system-arm`` does not exist.
        QemuTimeoutError: the program did not terminate within ``timeout_s``
            (the partial stdout is kept in the exception).
    """
    result = run_qemu_full(elf, timeout_s)
    return result.status, result.stdout


def c_double(x: Any) -> str:
    """Format a number as a C double literal that round-trips exactly.

    :func:`mmdesign.templating.c_literal` in double, the one formatter of every template
    (shortest round-trip form, e.g. ``0.1``, ``1e-05``, ``-3.0``).

    Raises:
        ValueError: ``x`` is infinite or NaN (C has no such literals).
    """
    from mmdesign.templating import c_literal  # local import: the toolchain helpers need no mmdesign

    return c_literal(x, "double")


def _as_list(value: Any) -> list[Any]:
    """Convert numpy arrays (or any iterable) to nested Python lists."""
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return list(tolist())
    return list(value)


def _check_context(context: Mapping[str, Any]) -> None:
    """Check the shapes in a PIL template context; raise ValueError if bad."""
    nm = int(context["Nm"])
    n = [int(v) for v in _as_list(context["n"])]
    steps = int(context["steps"])
    problems: list[str] = []
    if nm < 1:
        problems.append(f"Nm must be >= 1, got {nm}")
    if len(n) != nm or any(v < 1 for v in n):
        problems.append(f"n must hold Nm={nm} sizes >= 1, got {n}")
    if steps < 1:
        problems.append(f"steps must be >= 1, got {steps}")
    if not problems:
        for key in ("A", "B", "C", "x0"):
            if len(_as_list(context[key])) != nm:
                problems.append(f"{key} must have Nm={nm} entries")
        for i, ni in enumerate(n):
            a_i = [_as_list(row) for row in _as_list(context["A"][i])]
            if len(a_i) != ni or any(len(row) != ni for row in a_i):
                problems.append(f"A[{i}] must be {ni}x{ni}")
            for key in ("B", "C", "x0"):
                if len(_as_list(context[key][i])) != ni:
                    problems.append(f"{key}[{i}] must have {ni} entries")
        if len(_as_list(context["centers"])) != nm:
            problems.append(f"centers must have Nm={nm} entries")
        for key in ("y_ref", "fault", "noise") + (("disturbance",) if context.get("disturbance") is not None else ()):
            if len(_as_list(context[key])) != steps:
                problems.append(f"{key} must have steps={steps} entries")
        if not float(context["sigma2"]) > 0.0:
            problems.append("sigma2 must be > 0")
    if problems:
        raise ValueError("invalid PIL harness context: " + "; ".join(problems))


def render_pil_main(context: Mapping[str, Any]) -> str:
    """Render ``templates/pil_main.c.j2`` into the PIL harness C source.

    The environment is the project's one renderer (:func:`mmdesign.templating.environment`:
    ``StrictUndefined``, ``trim_blocks``, ``lstrip_blocks``, the ``c_double`` filter).

    Args:
        context: template variables ``name``, ``real_t_is_float``, ``Nm``,
            ``n``, ``A``, ``B``, ``C``, ``F``, ``centers``, ``sigma2``,
            ``u_initial``, ``x0``, ``steps``, ``y_ref``, ``fault``, ``noise``
            (lists may also be numpy arrays); optionally ``affine`` (default False) with
            ``state_offsets`` (a_i per model) and ``output_offsets`` (c0_i) of models at operating points;
            optionally ``disturbance``, the input disturbance d(k) per sample (default None: none).

    Returns:
        The C source text.

    Raises:
        ValueError: inconsistent shapes, or a non-finite number.
        jinja2.UndefinedError: a template variable is missing.
    """
    from mmdesign.templating import environment  # local import: the toolchain helpers need no mmdesign

    _check_context(context)
    env = environment()
    return env.get_template("pil_main.c.j2").render(**{"affine": False, "disturbance": None, **dict(context)})



def parse_pil_output(stdout: str) -> list[tuple[int, float, float, int, float]]:
    """Parse the trajectory printed by the PIL harness.

    Args:
        stdout: the program output (see ``templates/pil_main.c.j2``).

    Returns:
        One ``(k, u, f_hat, active, y_true)`` tuple per sample.

    Raises:
        ValueError: the header or the final ``# done`` line is missing
            (e.g. the program crashed), or a data line is malformed.
    """
    lines = [line.strip() for line in stdout.splitlines() if line.strip()]
    if "# k u f_hat active y_true" not in lines:
        raise ValueError("PIL output has no '# k u f_hat active y_true' header")
    if not lines or lines[-1] != "# done":
        tail = "\n".join(lines[-3:])
        raise ValueError(f"PIL output does not end with '# done' (crash?); last lines:\n{tail}")
    rows: list[tuple[int, float, float, int, float]] = []
    for line in lines:
        if line.startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 5:
            raise ValueError(f"malformed PIL output line: {line!r}")
        rows.append((int(fields[0]), float(fields[1]), float(fields[2]), int(fields[3]), float(fields[4])))
    return rows


@dataclass(frozen=True)
class StepTicks:
    """The harness's ``# step_ticks`` line: SysTick ticks spent inside ``<name>_step``."""

    total: int
    calls: int
    largest: int

    @property
    def mean_instructions(self) -> float:
        """Mean instructions per call, valid for a run under :data:`QEMU_ICOUNT`. One tick is
        :data:`INSTRUCTIONS_PER_TICK` instructions, so a single window is known to +-40; the
        quantisation error of the mean shrinks with the number of calls (the windows start at
        every phase of the tick, the harness's printing in between varying in length)."""
        return self.total * INSTRUCTIONS_PER_TICK / self.calls

    @property
    def largest_instructions(self) -> float:
        """The longest single call, to one tick (+-40 instructions)."""
        return self.largest * INSTRUCTIONS_PER_TICK


def parse_step_ticks(stdout: str) -> StepTicks | None:
    """The ``# step_ticks <sum> <calls> <max>`` line of a Cortex-M harness run, or None without one."""
    for line in stdout.splitlines():
        fields = line.split()
        if fields[:2] == ["#", "step_ticks"]:
            if len(fields) != 5:
                raise ValueError(f"malformed step_ticks line: {line!r}")
            total, calls, largest = (int(f) for f in fields[2:])
            if calls < 1:
                raise ValueError(f"step_ticks line without calls: {line!r}")
            return StepTicks(total, calls, largest)
    return None


def icount_probe(folder: Path, iterations: Sequence[int], windows: int = 200) -> dict[int, StepTicks]:
    """Build ``templates/icount_probe.c.j2`` (a loop of N iterations of 4 known instructions, timed
    with the PIL harness's SysTick window ``windows`` times per N) and run it under
    :data:`QEMU_ICOUNT`; N -> its figures. The check of the instruction-count method."""
    from mmdesign.templating import environment  # local import: the toolchain helpers need no mmdesign

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / "icount_probe.c"
    src.write_text(environment().get_template("icount_probe.c.j2").render(
        iterations=[int(n) for n in iterations], windows=int(windows), body=ICOUNT_PROBE_BODY))
    elf = folder / "icount_probe.elf"
    cross_compile([src], [], elf, ("-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Werror"))
    res = run_qemu_full(elf, timeout_s=60, icount=True)
    if res.status != 0 or not res.stdout.rstrip().endswith("# done"):
        raise RuntimeError(f"icount probe failed (status {res.status}):\n{res.stdout[-1000:]}{res.stderr[-1000:]}")
    found = {}
    for line in res.stdout.splitlines():
        fields = line.split()
        if fields[:2] == ["#", "loop"]:
            n, total, calls, largest = (int(f) for f in fields[2:6])
            found[n] = StepTicks(total, calls, largest)
    return found


ICOUNT_PROBE_BODY: int = 4
"""Instructions per iteration of the probe's loop (adds, adds, subs, bne)."""
