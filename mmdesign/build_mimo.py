"""Stage 6 for a MIMO spec (issue 19): the MIMO C sources -> a host library, loaded with ctypes.

The same strict flags and the same ABI probe as :mod:`mmdesign.build` (``templates/abi_probe.c.j2``,
here with the fields of the MIMO ``<name>_out_t``), so that the ctypes layout is checked, not assumed.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build import CompiledLibrary, ControllerLib, compile_with_probe
from .codegen_mimo import render_mimo
from .design.mimo import MimoDesign

OUT_FIELDS_MIMO = ("u", "f_hat", "xhat", "u_i", "J", "active", "status", "detected")
"""The fields of the MIMO ``<name>_out_t`` in order (the probe reports their offsets)."""


@dataclass(frozen=True)
class MimoStep:
    """What one call of the C ``<name>_step`` wrote to ``out``."""

    u: np.ndarray  # m
    f_hat: np.ndarray  # q
    active: int
    status: int
    xhat: np.ndarray  # n + q
    u_i: np.ndarray  # Nm x m
    J: np.ndarray  # Nm
    detected: int  # bit j: fault j


class MimoLib(ControllerLib):
    """ctypes view of one compiled MIMO controller library."""

    def __init__(self, path: Path, d: MimoDesign, real: type) -> None:
        mm, name = d.mm, d.spec.name
        self.real, self.p, self.tracked = real, mm.p, tuple(mm.tracked)
        nx, nm, m, q = mm.n + mm.q, mm.Nm, mm.m, mm.q

        class Out(ctypes.Structure):
            _fields_ = [("u", real * m), ("f_hat", real * q), ("xhat", real * nx), ("u_i", (real * m) * nm),
                        ("J", real * nm), ("active", ctypes.c_int32), ("status", ctypes.c_uint32),
                        ("detected", ctypes.c_uint32)] + ([("reserved", ctypes.c_int32)]
                                                          if real is ctypes.c_double else [])

        super().__init__(path, name, Out, OUT_FIELDS_MIMO)
        self.Vec, self.VecU = real * mm.p, real * mm.m
        vec = ctypes.POINTER(real)
        self.step_fn = self.function(f"{name}_step", [ctypes.c_void_p, vec, vec, ctypes.POINTER(Out)], None)
        # (s, y_meas[NY], u_applied[NU])
        self.reset_fn = self.function(f"{name}_reset", [ctypes.c_void_p, vec, vec], None)
        self.track_fn = self.function(f"{name}_track", [ctypes.c_void_p, vec, vec], None)


UNTRACKED_REFERENCE = float("nan")
"""What the harness passes in the y_ref entries of untracked outputs: the C must not read them."""


@dataclass
class CompiledMimo(CompiledLibrary):
    """A compiled MIMO controller, driven one sample at a time."""

    lib: MimoLib
    folder: Path

    def step(self, y_meas: np.ndarray, y_ref: np.ndarray) -> MimoStep:
        """One sample: ``y_ref`` holds the references of the tracked outputs (p_t), placed at their
        outputs in the C's y_ref[NY], the other entries NaN."""
        L = self.lib
        full = np.full(L.p, UNTRACKED_REFERENCE)
        full[list(L.tracked)] = y_ref
        y = L.Vec(*map(float, y_meas))
        r = L.Vec(*map(float, full))
        L.step_fn(L.state, y, r, ctypes.byref(L.out))
        o = L.out
        return MimoStep(np.array(o.u[:], dtype=float), np.array(o.f_hat[:], dtype=float), int(o.active),
                        int(o.status), np.array(o.xhat[:], dtype=float), np.array([row[:] for row in o.u_i], dtype=float),
                        np.array(o.J[:], dtype=float), int(o.detected))


    def reset_at(self, y_meas: np.ndarray, u_applied: np.ndarray) -> None:
        """``<name>_reset(s, y_meas, u_applied)``: the bumpless re-initialisation (the mode is kept)."""
        L = self.lib
        L.reset_fn(L.state, L.Vec(*map(float, y_meas)), L.VecU(*map(float, u_applied)))

    def track(self, y_meas: np.ndarray, u_applied: np.ndarray) -> None:
        """``<name>_track(s, y_meas, u_applied)``: one sample of manual mode (no output)."""
        L = self.lib
        L.track_fn(L.state, L.Vec(*map(float, y_meas)), L.VecU(*map(float, u_applied)))


def build_mimo_library(sources: dict[str, str], d: MimoDesign, precision: str | None = None,
                       folder: Path | None = None) -> CompiledMimo:
    """Write ``sources`` to a folder, compile them with the ABI probe and load the library."""
    precision = precision or d.spec.precision
    folder, lib_path = compile_with_probe(sources, d.spec.name, precision, folder, OUT_FIELDS_MIMO)
    real = ctypes.c_float if precision == "float" else ctypes.c_double
    return CompiledMimo(MimoLib(lib_path, d, real), folder)


def compiled_mimo(d: MimoDesign, precision: str | None = None) -> CompiledMimo:
    """Render and compile the MIMO design's C library in a temporary folder."""
    return build_mimo_library(render_mimo(d, precision), d, precision)
