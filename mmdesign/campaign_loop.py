"""The compiled closed loop of a campaign run: the generated controller C and the plant as
CasADi-generated C, in one host library called once per run through ctypes.

The plant is given as two CasADi functions of its parameters p (inputs, so that one library serves
every drawn plant): ``y(x, u_prev, p)`` and ``step(x, u, p, h)``, one step of length h with u held.
For a ``plant:`` section the step is one classical Runge-Kutta (RK4) step and a sample T is
``substeps`` of them (h = T / substeps, chosen and checked against CVODES by
:mod:`mmdesign.campaign_engine`); for the multimodel the step is the sample itself (substeps 1).

Libraries are compiled once per machine and content: they are kept under the temporary folder by
the SHA-256 of their sources, written atomically, so parallel workers load the same file.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .version import __version__
from .build import STRICT_FLAGS, FLOAT_FLAGS, compiler
from .design import Design
from .errors import BuildError
from .plant import NonlinearPlantSpec, plant_expressions

COLUMNS = ("y_ref", "y_meas", "y_true", "u", "f", "f_hat", "active", "status", "detected")
VECTOR_COLUMNS = COLUMNS[:6]  # one column per output (y_*), input (u) or fault (f, f_hat) in a MIMO loop


def loop_columns(ny: int = 1, nu: int = 1, nf: int = 1, mimo: bool = False) -> tuple[str, ...]:
    """The recorded signals of one sample: :data:`COLUMNS` for a SISO loop; for a MIMO loop (issue 19)
    ``y_ref_j``, ``y_meas_j``, ``y_true_j`` (j < ny), ``u_l`` (l < nu), ``f_j``, ``f_hat_j`` (j < nf),
    then ``active``, ``status`` and ``detected`` (the bit mask)."""
    if not mimo:
        return COLUMNS
    width = {"y_ref": ny, "y_meas": ny, "y_true": ny, "u": nu, "f": nf, "f_hat": nf}
    return tuple(f"{c}_{j}" for c in VECTOR_COLUMNS for j in range(width[c])) + COLUMNS[6:]
PLANT_FLAGS = ["-std=c99", "-O2", "-fPIC"]  # CasADi's C is not written for -Wconversion -Werror


@dataclass(frozen=True)
class PlantFunctions:
    """A plant with its parameters as inputs: ``y(x, u_prev, p)``, ``step(x, u, p, h)``."""

    output: ca.Function
    step: ca.Function
    parameter_names: tuple[str, ...]
    kind: str  # what one step is, for the C comment


def nonlinear_plant_functions(spec: NonlinearPlantSpec) -> PlantFunctions:
    """A ``plant:`` section with symbolic parameters: its output, and one RK4 step of length h (u and y
    vectors for a MIMO plant)."""
    names = tuple(k for k, _ in spec.parameters)
    p = ca.SX.sym("p", len(names))
    x, u, rhs, y = plant_expressions(spec, {k: p[i] for i, k in enumerate(names)})
    f = ca.Function("f", [x, u, p], [rhs])
    h = ca.SX.sym("h")
    k1 = f(x, u, p)
    k2 = f(x + h / 2 * k1, u, p)
    k3 = f(x + h / 2 * k2, u, p)
    k4 = f(x + h * k3, u, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)  # classical RK4, as casadi's 'rk' integrator
    u_prev = ca.SX.sym("u_prev", u.numel())
    out = ca.Function("mmd_plant_y", [x, u_prev, p], [y], ["x", "u_prev", "p"], ["y"])
    step = ca.Function("mmd_plant_step", [x, u, p, h], [x_next], ["x", "u", "p", "h"], ["x_next"])
    return PlantFunctions(out, step, names, "one classical RK4 step of the plant: section's ODE")


def multimodel_plant_functions(d: Design) -> PlantFunctions:
    """The design's multimodel (7) as the plant, without parameters; one step is one sample."""
    if not d.spec.is_siso:
        return multimodel_plant_functions_mimo(d)
    from .model import plant_functions

    out0, upd0 = plant_functions(d.mm)
    x = ca.SX.sym("x", d.mm.n)
    u, u_prev, h = ca.SX.sym("u"), ca.SX.sym("u_prev"), ca.SX.sym("h")
    p = ca.SX.sym("p", 0)
    out = ca.Function("mmd_plant_y", [x, u_prev, p], [out0(x, u_prev)], ["x", "u_prev", "p"], ["y"])
    step = ca.Function("mmd_plant_step", [x, u, p, h], [upd0(x, u)], ["x", "u", "p", "h"], ["x_next"])
    return PlantFunctions(out, step, (), "one sample of the multimodel (7)")


def multimodel_plant_functions_mimo(d) -> PlantFunctions:
    """A MIMO design's multimodel as the plant (:class:`mmdesign.model_mimo.MimoPlant` in CasADi):
    y = sum_i mu_i(u(k-1)) (C_i x_i + c0_i), mu of eq. (3) in R^m; x(k+1) = A_cf x + B_cf u + a."""
    from .model_mimo import mimo_offsets

    mm = d.mm
    a, c0 = mimo_offsets(d.spec)
    x = ca.SX.sym("x", mm.n)
    u, u_prev, h = ca.SX.sym("u", mm.m), ca.SX.sym("u_prev", mm.m), ca.SX.sym("h")
    p = ca.SX.sym("p", 0)
    dist = [ca.sumsqr((u_prev - ca.DM(np.asarray(c, dtype=float))) / ca.DM(np.asarray(mm.sigma, dtype=float)))
            for c in mm.centers]
    w = [ca.exp(-(di - ca.mmin(ca.vertcat(*dist)))) for di in dist]  # shifted as activations_mimo
    total = sum(w[1:], w[0])
    y = sum((w[i] / total * (ca.DM(pm.Cm) @ x[blk.start:blk.stop] + ca.DM(c0[i]))
             for i, (pm, blk) in enumerate(zip(d.spec.partial_models, mm.blocks))), ca.DM.zeros(mm.p))
    x_next = ca.DM(mm.Acf) @ x + ca.DM(mm.Bcf) @ u + ca.DM(np.concatenate(a))
    out = ca.Function("mmd_plant_y", [x, u_prev, p], [y], ["x", "u_prev", "p"], ["y"])
    step = ca.Function("mmd_plant_step", [x, u, p, h], [x_next], ["x", "u", "p", "h"], ["x_next"])
    return PlantFunctions(out, step, (), "one sample of the MIMO multimodel (7)")


@dataclass(frozen=True)
class LoopSources:
    """Everything a worker needs to build the library: C texts and sizes (picklable)."""

    controller: tuple[tuple[str, str], ...]  # (file name, text) of the generated controller
    plant_c: str
    plant_h: str
    loop_c: str
    n_states: int
    n_parameters: int
    columns: tuple[str, ...] = COLUMNS  # the recorded signals of one sample (loop_columns)
    sizes: tuple[int, int, int] = (1, 1, 1)  # (ny, nu, nf): outputs, inputs and faults per sample

    @property
    def key(self) -> str:
        h = hashlib.sha256()
        for name, text in (*self.controller, ("mmd_plant.c", self.plant_c), ("mmd_plant.h", self.plant_h),
                           ("campaign_loop.c", self.loop_c)):
            h.update(name.encode() + b"\0" + text.encode() + b"\0")
        return h.hexdigest()[:20]


def loop_sources(d: Design, plant: PlantFunctions, units: str = "") -> LoopSources:
    """Render the controller C (the build stage's sources), the plant C and the loop C."""
    from .codegen import render
    from .templating import environment

    mimo = not d.spec.is_siso
    if mimo:
        from .codegen_mimo import render_mimo

        controller = {k: v for k, v in render_mimo(d).items() if k.endswith((".c", ".h"))}
    else:
        controller = {k: v for k, v in render(d).items() if k.endswith((".c", ".h"))}
    with tempfile.TemporaryDirectory(prefix="mmdesign-plant-") as tmp:
        cg = ca.CodeGenerator("mmd_plant.c", {"with_header": True, "casadi_real": "double"})
        cg.add(plant.output)
        cg.add(plant.step)
        cg.generate(tmp + os.sep)
        plant_c = Path(tmp, "mmd_plant.c").read_text()
        plant_h = Path(tmp, "mmd_plant.h").read_text()
    fns = (plant.output, plant.step)
    nx = plant.step.size1_in(0)
    columns = loop_columns(d.mm.p, d.mm.m, d.mm.q, mimo) if mimo else COLUMNS
    ctx = {
        "version": __version__, "name": d.spec.name, "plant_kind": plant.kind, "units": units or "the spec's",
        "nx": nx, "np": max(1, len(plant.parameter_names)), "ncol": len(columns),
        "niw": max(f.sz_iw() for f in fns), "nw": max(f.sz_w() for f in fns),
        "n_arg": max(f.sz_arg() for f in fns), "n_res": max(f.sz_res() for f in fns), "mimo": mimo,
    }
    if mimo:
        ctx.update(F=np.asarray(d.mm.F, dtype=float).tolist(), ny=d.mm.p, nu=d.mm.m, nf=d.mm.q,
                   u_initial=np.broadcast_to(np.asarray(d.spec.controller.u_initial, dtype=float), (d.mm.m,)).tolist())
    else:
        ctx.update(F=float(d.mm.F), u_initial=float(d.spec.controller.u_initial))
    loop_c = environment().get_template("campaign_loop.c.j2").render(ctx)
    return LoopSources(tuple(sorted(controller.items())), plant_c, plant_h, loop_c, nx, len(plant.parameter_names),
                       columns, (d.mm.p, d.mm.m, d.mm.q) if mimo else (1, 1, 1))


def _cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / f"mmdesign-campaign-{os.getuid() if hasattr(os, 'getuid') else 0}"


def _compile(src: LoopSources, lib: Path) -> None:
    work = Path(tempfile.mkdtemp(prefix="build-", dir=lib.parent))
    try:
        for name, text in (*src.controller, ("mmd_plant.c", src.plant_c), ("mmd_plant.h", src.plant_h),
                           ("campaign_loop.c", src.loop_c)):
            (work / name).write_text(text)
        cc = compiler()
        obj = work / "mmd_plant.o"
        strict_c = [str(work / n) for n, _ in src.controller if n.endswith(".c")] + [str(work / "campaign_loop.c")]
        float_flags = FLOAT_FLAGS if any("typedef float" in t for n, t in src.controller if n.endswith(".h")) else []
        cmds = [[cc, *PLANT_FLAGS, "-c", str(work / "mmd_plant.c"), "-o", str(obj)],
                [cc, *STRICT_FLAGS, *float_flags, "-fPIC", "-shared", f"-I{work}", "-o", str(work / "lib.so"),
                 *strict_c, str(obj), "-lm"]]
        for cmd in cmds:
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise BuildError("the campaign's closed loop did not compile (a bug of mmdesign):\n"
                                 + " ".join(cmd) + "\n" + res.stderr)
        os.replace(work / "lib.so", lib)  # atomic: a parallel worker sees the whole file or none
    finally:
        for p in sorted(work.glob("*")):
            p.unlink()
        work.rmdir()


_LOADED: dict[str, "CompiledLoop"] = {}  # per process: the library of each source key


class CompiledLoop:
    """One loaded campaign library; :meth:`run` is one closed-loop run."""

    def __init__(self, path: Path, n_states: int, n_parameters: int, columns: tuple[str, ...] = COLUMNS,
                 sizes: tuple[int, int, int] = (1, 1, 1)) -> None:
        self.dll = ctypes.CDLL(str(path))
        self.n_states, self.n_parameters, self.columns, self.sizes = n_states, n_parameters, columns, sizes
        ncol = self.dll.mmd_campaign_ncol
        ncol.restype, ncol.argtypes = ctypes.c_int, []
        if ncol() != len(columns):
            raise BuildError(f"campaign library records {ncol()} signals, expected {len(columns)}")
        dp = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        fn = self.dll.mmd_campaign_run
        fn.restype = ctypes.c_int
        fn.argtypes = [dp, dp, ctypes.c_int, ctypes.c_double, ctypes.c_int, dp, dp, dp, dp, ctypes.c_int, dp]
        self._run = fn

    def run(self, p: np.ndarray, x0: np.ndarray, substeps: int, T: float, y_ref: np.ndarray, f: np.ndarray,
            noise: np.ndarray, dist: np.ndarray, mode: int) -> tuple[np.ndarray, int]:
        """(rows of shape (steps, len(columns)), 0 or the sample + 1 where the plant state diverged). In a
        MIMO loop y_ref and noise are steps x ny (y_ref NaN where an output is not tracked), f steps x nf and
        dist steps x nu."""
        steps = len(y_ref)
        rows = np.full((steps, len(self.columns)), np.nan)
        p = np.ascontiguousarray(p if len(p) else np.zeros(1), dtype=np.float64)
        arrays = [np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (x0, y_ref, f, noise, dist)]
        ny, nu, nf = self.sizes
        sizes = [steps * ny, steps * nf, steps * ny, steps * nu]
        if any(a.size != n for a, n in zip(arrays[1:], sizes)) or len(arrays[0]) != self.n_states:
            raise ValueError("campaign run: signal lengths or the initial state do not match")
        status = self._run(p, arrays[0], int(substeps), float(T) / int(substeps), steps, arrays[1], arrays[2],
                           arrays[3], arrays[4], int(mode), rows)
        if status < 0:
            raise ValueError(f"the controller refuses compensation mode {mode} (gated needs a calibrated detector)")
        return rows, int(status)


def load(src: LoopSources) -> CompiledLoop:
    """The library of ``src``, compiled on first use on this machine and loaded once per process."""
    key = src.key
    if key not in _LOADED:
        folder = _cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        lib = folder / f"loop-{key}.so"
        if not lib.exists():
            _compile(src, lib)
        _LOADED[key] = CompiledLoop(lib, src.n_states, src.n_parameters, src.columns, src.sizes)
    return _LOADED[key]
