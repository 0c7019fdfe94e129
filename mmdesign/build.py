"""Stage 6: C sources -> a compiled host library, loaded with ctypes.

The library is built with the strict flags of the C contract plus ``-fPIC -shared``.
A small ABI probe (``templates/abi_probe.c.j2``), compiled beside it (not part of the generated library), reports
``sizeof`` and field offsets so that the ctypes layout is checked, not assumed.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .design import Design
from .errors import BuildError
from .templating import environment

STRICT_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wshadow", "-Wfloat-equal",
                "-Werror"]
FLOAT_FLAGS = ["-Wdouble-promotion"]
LIBRARY_FLAGS = ["-Wpadded"]
"""For the generated library itself (not the programs around it): its structs have no padding
(the state puts every real before the 32-bit integers; the double out_t names its last 4 bytes)."""

OUT_FIELDS = ("u", "f_hat", "active", "status", "xhat", "u_i", "J", "detected")
"""The fields of ``<name>_out_t`` in order; the ABI probe (templates/abi_probe.c.j2) reports their offsets."""


def compiler() -> str:
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler '{cc}' on PATH; install gcc or set CC")
    return cc


def compile_shared(sources: list[Path], include: Path, out: Path, extra: list[str] = ()) -> None:
    """Compile ``sources`` into the shared library ``out`` with the strict flags."""
    cmd = [compiler(), *STRICT_FLAGS, *extra, "-fPIC", "-shared", f"-I{include}", "-o", str(out),
           *map(str, sources), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildError("the generated C did not compile (a bug of mmdesign):\n" + " ".join(cmd) + "\n"
                         + res.stderr)


class ControllerLib:
    """ctypes view of one compiled controller library, SISO or MIMO: ``Out``, the ctypes layout of its
    ``<name>_out_t``, checked against the sizeof and the offsets of ``fields`` that the ABI probe
    reports; the state buffer, ``<name>_init`` and ``<name>_set_compensation``."""

    def __init__(self, path: Path, name: str, Out: type, fields: tuple[str, ...]) -> None:
        self.dll = ctypes.CDLL(str(path))
        abi = self.dll.mmd_abi
        abi.restype, abi.argtypes = ctypes.c_size_t, [ctypes.c_int]
        expected = [ctypes.sizeof(Out)] + [getattr(Out, f).offset for f in fields]
        got = [abi(1)] + [abi(2 + i) for i in range(len(fields))]
        if expected != got:
            raise BuildError(f"ABI mismatch of {name}_out_t: ctypes {expected}, C {got}")
        self.Out, self.out = Out, Out()
        self.state = ctypes.create_string_buffer(abi(0))
        self.init = self.function(f"{name}_init", [ctypes.c_void_p], None)
        self.set_comp = self.function(f"{name}_set_compensation", [ctypes.c_void_p, ctypes.c_int32], ctypes.c_int32)

    def function(self, symbol: str, argtypes: list, restype: type | None):
        """The library's function ``symbol``, with its C signature."""
        f = getattr(self.dll, symbol)
        f.argtypes, f.restype = argtypes, restype
        return f


class _Lib(ControllerLib):
    """ctypes view of one compiled SISO controller library."""

    def __init__(self, path: Path, name: str, nx: int, nm: int, real: type) -> None:
        self.nx, self.nm, self.real = nx, nm, real

        class Out(ctypes.Structure):
            _fields_ = [("u", real), ("f_hat", real), ("active", ctypes.c_int32), ("status", ctypes.c_uint32),
                        ("xhat", real * nx), ("u_i", real * nm), ("J", real * nm), ("detected", ctypes.c_int32)]

        super().__init__(path, name, Out, OUT_FIELDS)
        self.reset_fn = self.function(f"{name}_reset", [ctypes.c_void_p, real, real], None)
        self.track_fn = self.function(f"{name}_track", [ctypes.c_void_p, real, real], None)
        self.step_fn = self.function(f"{name}_step", [ctypes.c_void_p, real, real, ctypes.POINTER(Out)], None)


@dataclass
class CompiledLibrary:
    """A compiled controller (SISO or MIMO), driven one sample at a time."""

    lib: ControllerLib
    folder: Path

    def reset(self, ftc: bool | str = True) -> None:
        """``<name>_init``, then ``<name>_set_compensation`` in mode ``ftc``."""
        from .reference import mode_code

        self.lib.init(self.lib.state)
        if self.lib.set_comp(self.lib.state, mode_code(ftc)) != 0:
            raise BuildError(f"the library refused compensation mode {ftc!r} (no calibrated detector?)")


@dataclass
class CompiledController(CompiledLibrary):
    """A compiled controller, driven one sample at a time (see reference.StepController)."""

    lib: _Lib
    folder: Path

    def step(self, y_meas: float, y_ref: float):
        L = self.lib
        L.step_fn(L.state, y_meas, y_ref, ctypes.byref(L.out))
        o = L.out
        return (float(o.u), float(o.f_hat), int(o.active), int(o.status), np.array(o.xhat[:], dtype=float),
                np.array(o.u_i[:], dtype=float), np.array(o.J[:], dtype=float), int(o.detected))


def build_library(sources: dict[str, str], d: Design, precision: str | None = None,
                  folder: Path | None = None) -> CompiledController:
    """Write ``sources`` to a folder, compile them with the ABI probe and load the library."""
    name = d.spec.name
    precision = precision or d.spec.precision
    folder, lib_path = compile_with_probe(sources, name, precision, folder, OUT_FIELDS)
    real = ctypes.c_float if precision == "float" else ctypes.c_double
    return CompiledController(_Lib(lib_path, name, d.mm.N1, d.mm.Nm, real), folder)


def compile_with_probe(sources: dict[str, str], name: str, precision: str, folder: Path | None,
                       fields: tuple[str, ...]) -> tuple[Path, Path]:
    """Write ``sources`` to ``folder`` (default a new temporary one) with the ABI probe of the out_t
    ``fields`` and compile them into ``lib<name>.so`` with the library's flags; (folder, library)."""
    folder = Path(folder or tempfile.mkdtemp(prefix=f"mmdesign-{name}-"))
    folder.mkdir(parents=True, exist_ok=True)
    for fname, text in sources.items():
        (folder / fname).write_text(text)
    probe = environment().get_template("abi_probe.c.j2").render(name=name, fields=fields)
    (folder / "abi_probe.c").write_text(probe)
    c_files = [folder / f for f in sources if f.endswith(".c")] + [folder / "abi_probe.c"]
    lib_path = folder / f"lib{name}.so"
    compile_shared(c_files, folder, lib_path, [*LIBRARY_FLAGS, *(FLOAT_FLAGS if precision == "float" else [])])
    return folder, lib_path


def compiled_controller(d: Design, precision: str | None = None) -> CompiledController:
    """Render and compile the design's C library in a temporary folder (SISO: a MIMO design's library
    has another ABI, mmdesign.build_mimo.compiled_mimo)."""
    from .codegen import render

    if not d.spec.is_siso:
        raise BuildError("compiled_controller() takes a SISO design; a MIMO design's library is "
                         "mmdesign.build_mimo.compiled_mimo()")

    return build_library(render(d, precision), d, precision)
