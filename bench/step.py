"""The controller step, ours against CasADi's own code generation of the same step.

Ours: the generated library (``mmdesign.codegen.render``, templates/controller.c.j2).
Peer: :func:`mmdesign.reference.controller_step` (the same sample: observer, bank,
supervisor, identical outputs) as a CasADi SX Function, written to C by
``casadi.CodeGenerator``. Both are compiled by the same compiler with the same flags
(:data:`FLAGS`) into one small driver each, which feeds them the same recorded
(y_meas, y_ref) sequence of a closed-loop scenario and can

* ``dump`` every output of every sample (the outputs are compared before anything is timed),
* ``count``: run the sequence once, for ``valgrind --tool=callgrind --toggle-collect=<step>``
  (instructions executed inside the step function and its callees, libm included),
* ``time``: best of 5 wall-clock runs, ns per step (secondary: it varies with the machine load).
"""
from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from mmdesign.codegen import render
from mmdesign.design import Design
from mmdesign.reference import StateLayout, initial_state, simulate

FLAGS = ["-std=c99", "-O2"]  # the optimisation flags of mmdesign.build.STRICT_FLAGS, for both
TIME_TARGET_S = 0.25  # approximate duration of one timed run

_COMMON = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static long K;
static double *Y, *R;

static void load(const char *path)
{
    FILE *fp = fopen(path, "rb");
    double k;
    if (fp == NULL || fread(&k, sizeof k, 1, fp) != 1) { exit(2); }
    K = (long)k;
    Y = malloc((size_t)K * sizeof *Y);
    R = malloc((size_t)K * sizeof *R);
    if (fread(Y, sizeof *Y, (size_t)K, fp) != (size_t)K || fread(R, sizeof *R, (size_t)K, fp) != (size_t)K) { exit(2); }
    fclose(fp);
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
"""

_MAIN = r"""
int main(int argc, char **argv)
{
    long k, p, reps;
    double best = 1e300, sink = 0.0;
    int run;
    if (argc < 3) { return 2; }
    load(argv[2]);
    if (argv[1][0] == 'd') {          /* dump: every output of every sample */
        FILE *fp = fopen(argv[3], "wb");
        reset();
        for (k = 0; k < K; ++k) { step(Y[k], R[k]); dump(fp); }
        fclose(fp);
        return 0;
    }
    if (argv[1][0] == 'c') {          /* count: the sequence once (under callgrind) */
        reset();
        for (k = 0; k < K; ++k) { step(Y[k], R[k]); sink += result(); }
        printf("%.17g\n", sink);
        return 0;
    }
    reps = (argc > 3) ? atol(argv[3]) : 1;  /* time: best of 5 runs of reps passes */
    for (run = 0; run < 6; ++run) {
        double t0;
        reset();
        t0 = now();
        for (p = 0; p < reps; ++p) {
            for (k = 0; k < K; ++k) { step(Y[k], R[k]); sink += result(); }
        }
        if (run > 0 && now() - t0 < best) { best = now() - t0; }  /* run 0 warms the caches */
    }
    printf("%.6f %.17g\n", 1e9 * best / (double)(K * reps), sink);
    return 0;
}
"""

_OURS = r"""
#include "{name}.h"
static {name}_state_t st;
static {name}_out_t out;
static void reset(void) {{ {name}_init(&st); {name}_set_compensation(&st, 1); }}
static void step(double y, double r) {{ {name}_step(&st, y, r, &out); }}
static double result(void) {{ return out.u; }}
static void dump(FILE *fp)
{{
    double row[4 + {NX} + 2 * {NM}];
    int i;
    row[0] = out.u; row[1] = out.f_hat; row[2] = (double)out.active; row[3] = (double)out.status;
    for (i = 0; i < {NX}; ++i) {{ row[4 + i] = out.xhat[i]; }}
    for (i = 0; i < {NM}; ++i) {{ row[4 + {NX} + i] = out.u_i[i]; row[4 + {NX} + {NM} + i] = out.J[i]; }}
    fwrite(row, sizeof row, 1, fp);
}}
"""

_PEER = r"""
#include "peer.h"
static const double S0[{NS}] = {{ {s0} }};
static double s_a[{NS}], s_b[{NS}], y_in, r_in, ftc_in = 1.0;
static double u, fhat, act, stat, xhat[{NX}], ui[{NM}], J[{NM}];
static double *s_cur = s_a, *s_nxt = s_b;
static const casadi_real **arg;
static casadi_real **res, *w;
static casadi_int *iw;
static void reset(void)
{{
    casadi_int n_arg, n_res, n_iw, n_w, k, n_out = controller_step_n_out();
    int i;
    controller_step_work(&n_arg, &n_res, &n_iw, &n_w);
    arg = calloc((size_t)n_arg + 4, sizeof *arg);
    res = calloc((size_t)n_res + (size_t)n_out + 8, sizeof *res);
    iw = calloc((size_t)n_iw + 1, sizeof *iw);
    w = calloc((size_t)n_w + 1, sizeof *w);
    for (i = 0; i < {NS}; ++i) {{ s_a[i] = S0[i]; }}
    s_cur = s_a; s_nxt = s_b;
    arg[1] = &y_in; arg[2] = &r_in; arg[3] = &ftc_in;
    res[1] = &u; res[2] = &fhat; res[3] = &act; res[4] = &stat; res[5] = xhat; res[6] = ui; res[7] = J;
    for (k = 8; k < n_out; ++k) {{  /* any further output gets a buffer too: the peer computes all */
        const casadi_int *sp = controller_step_sparsity_out(k);
        res[k] = calloc((size_t)sp[2 + sp[1]] + 1, sizeof(double));
    }}
}}
static void step(double y, double r)
{{
    double *tmp;
    y_in = y; r_in = r; arg[0] = s_cur; res[0] = s_nxt;
    controller_step(arg, res, iw, w, 0);
    tmp = s_cur; s_cur = s_nxt; s_nxt = tmp;
}}
static double result(void) {{ return u; }}
static void dump(FILE *fp)
{{
    double row[4 + {NX} + 2 * {NM}];
    int i;
    row[0] = u; row[1] = fhat; row[2] = act; row[3] = stat;
    for (i = 0; i < {NX}; ++i) {{ row[4 + i] = xhat[i]; }}
    for (i = 0; i < {NM}; ++i) {{ row[4 + {NX} + i] = ui[i]; row[4 + {NX} + {NM} + i] = J[i]; }}
    fwrite(row, sizeof row, 1, fp);
}}
"""


@dataclass
class StepProgram:
    """One compiled driver: ``exe`` runs ``symbol`` (the step function) on the recorded inputs."""

    label: str
    exe: Path
    symbol: str
    folder: Path


def _compile(folder: Path, sources: list[str], exe: str) -> Path:
    cc = os.environ.get("CC", "gcc")
    cmd = [cc, *FLAGS, "-I.", "-o", exe, *sources, "-lm"]
    res = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(" ".join(cmd) + "\n" + res.stderr)
    return folder / exe


def build_ours(d: Design, folder: Path) -> StepProgram:
    """The generated library of ``d`` and its driver."""
    folder.mkdir(parents=True, exist_ok=True)
    name = d.spec.name
    for fname, text in render(d).items():
        (folder / fname).write_text(text)
    drv = _COMMON + _OURS.format(name=name, NX=d.mm.n + 1, NM=d.mm.Nm) + _MAIN
    (folder / "drive_ours.c").write_text(drv)
    exe = _compile(folder, [f"{name}.c", "drive_ours.c"], "ours")
    return StepProgram("ours", exe, f"{name}_step", folder)


def build_peer(d: Design, folder: Path) -> StepProgram:
    """CasADi's C code of :func:`mmdesign.reference.controller_step` and its driver."""
    from mmdesign.reference import controller_step

    folder.mkdir(parents=True, exist_ok=True)
    f = controller_step(d)
    expected = ["s_next", "u", "f_hat", "active", "status", "xhat", "u_i", "J"]
    if f.name_in() != ["s", "y_meas", "y_ref", "ftc"] or f.name_out()[:len(expected)] != expected:
        raise RuntimeError(f"controller_step changed its signature: {f.name_in()} -> {f.name_out()}; "
                           "update the peer driver in bench/step.py")
    cwd = os.getcwd()
    try:  # CodeGenerator writes into the current folder
        os.chdir(folder)
        cg = ca.CodeGenerator("peer.c", {"with_header": True})
        cg.add(f)
        cg.generate()
    finally:
        os.chdir(cwd)
    s0 = initial_state(d)
    drv = _COMMON + _PEER.format(NS=len(s0), NX=d.mm.n + 1, NM=d.mm.Nm,
                                 s0=", ".join(repr(float(x)) for x in s0)) + _MAIN
    (folder / "drive_peer.c").write_text(drv)
    exe = _compile(folder, ["peer.c", "drive_peer.c"], "peer")
    return StepProgram("casadi", exe, "controller_step", folder)


def write_inputs(d: Design, folder: Path, steps: int | None = None) -> Path:
    """The (y_meas, y_ref) sequence of the spec's first scenario, from the Python reference loop."""
    sc = d.spec.scenarios[0]
    if steps is not None:
        sc = dataclasses.replace(sc, steps=steps)
    tr = simulate(d, sc, ftc=True)
    path = folder / "inputs.bin"
    np.concatenate([[float(sc.steps)], tr.y_meas, tr.y_ref]).astype("<f8").tofile(path)
    return path


def dump(prog: StepProgram, inputs: Path, d: Design) -> np.ndarray:
    out = prog.folder / f"dump_{prog.label}.bin"
    subprocess.run([str(prog.exe), "dump", str(inputs), str(out)], check=True)
    width = 4 + (d.mm.n + 1) + 2 * d.mm.Nm
    return np.fromfile(out, dtype="<f8").reshape(-1, width)


@dataclass(frozen=True)
class Match:
    """Ours against the peer on every output of every sample."""

    samples: int
    max_relative: float  # max over outputs of max_k |ours - peer| / scale (verify.py's scale rule)
    active_mismatches: int
    status_mismatches: int

    @property
    def ok(self) -> bool:
        return self.active_mismatches == 0 and self.status_mismatches == 0 and self.max_relative <= 1e-9


def compare_outputs(a: np.ndarray, b: np.ndarray, d: Design) -> Match:
    """Relative difference per output column, scaled like :mod:`mmdesign.verify` (range, floored)."""
    ctrl = d.spec.controller
    u_span = ctrl.u_max - ctrl.u_min
    worst = 0.0
    for col in [0, 1] + list(range(4, a.shape[1])):
        x, y = a[:, col], b[:, col]
        span = u_span if col == 0 or 4 + d.mm.n + 1 <= col < 4 + d.mm.n + 1 + d.mm.Nm else 1.0
        scale = max(float(np.ptp(x)), 1e-3 * span, 1e-300)
        diff = np.abs(x - y)
        worst = max(worst, float(np.max(diff)) / scale if np.all(np.isfinite(diff)) else np.inf)
    return Match(a.shape[0], worst, int(np.sum(a[:, 2] != b[:, 2])), int(np.sum(a[:, 3] != b[:, 3])))


def callgrind(prog: StepProgram, inputs: Path, steps: int) -> dict[str, float]:
    """Instructions per step inside the step function (inclusive), and per libm exp call."""
    out = prog.folder / f"callgrind_{prog.label}.out"
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={prog.symbol}",
           str(prog.exe), "count", str(inputs)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    text = out.read_text()
    m = re.search(r"^summary:\s+(\d+)", text, re.M) or re.search(r"^totals:\s+(\d+)", text, re.M)
    total = int(m.group(1))
    exp_ir, exp_calls = _exp_cost(out)
    return {"instructions": total / steps, "exp_instructions": exp_ir / exp_calls if exp_calls else float("nan"),
            "exp_calls": exp_calls / steps}


def _exp_cost(out: Path) -> tuple[int, int]:
    """Inclusive instructions and calls of libm's exp in a callgrind file (summed over call sites).

    Format: ``cfn=(id) name`` (the name only at an id's first use), then ``calls=<count> ...``
    and one cost line whose second field is the inclusive Ir of those calls.
    """
    names: dict[str, str] = {}
    ir = calls = 0
    current = None
    pending = False
    for line in out.read_text().splitlines():
        m = re.match(r"^c?fn=\((\d+)\)(?: (.*))?$", line)
        if m:
            if m.group(2):
                names[m.group(1)] = m.group(2)
            current = names.get(m.group(1), "") if line.startswith("cfn=") else None
            continue
        if line.startswith("calls=") and current is not None and re.match(r"^exp(@|$)", current):
            calls += int(line.split("=")[1].split()[0])
            pending = True
            continue
        if pending:
            ir += int(line.split()[1])
            pending = False
            current = None
    return ir, calls


def ns_per_step(prog: StepProgram, inputs: Path, steps: int, calibrate: float | None = None) -> float:
    """Best-of-5 wall time per step (ns); the pass count is chosen for about TIME_TARGET_S per run."""
    reps = 1
    t0 = time.perf_counter()
    subprocess.run([str(prog.exe), "time", str(inputs), "1"], check=True, capture_output=True, text=True)
    one = (time.perf_counter() - t0) / 6
    reps = max(1, int(TIME_TARGET_S / max(one, 1e-6)))
    res = subprocess.run([str(prog.exe), "time", str(inputs), str(reps)], check=True, capture_output=True, text=True)
    return float(res.stdout.split()[0])


def state_size(d: Design) -> int:
    return StateLayout(d.mm.n, d.mm.Nm).size
