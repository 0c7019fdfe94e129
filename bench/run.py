"""``make bench``: every benchmark beside its peer; writes docs/benchmarks.md.

    .venv/bin/python bench/run.py [--smoke] [--out PATH] [--baseline-timeout S]

1. Controller step: our generated C against CasADi's code generation of the same step
   (bench/step.py), instructions per step under callgrind and ns per step, beside the
   structural lower bound (bench/lower_bound.py); both shipped specs and synthetic specs with
   Nm = 2, 4, 8, 16, n_i = 4 (bench/synth.py).
2. Design time and peak memory per Nm = 2, 4, 6, 8, 16: the plain LMIs ('lmi', cvxpy + Clarabel)
   against 'lmi_reduced', one subprocess per design (bench/design_bench.py).
3. Reference simulation: 10^5 closed-loop samples of the reactor spec.
4. Where ``observer.synthesis: auto`` switches from the full LMIs to lmi_reduced, and the default
   design of a random Nm = 6, n_i = 4 spec (bench/synthesis_switch.py).
5. The Monte Carlo campaign (bench/campaign_bench.py): compiled loop against the Python loop,
   a 10^4-run campaign, LocalCluster 2 workers against 1 (not with --smoke).

``--smoke`` runs the same machinery at a tiny size (Nm = 2, short runs); tests/test_bench_smoke.py
uses it. The bench is not part of ``make test``.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from bench import lower_bound, step, synthesis_switch  # noqa: E402
from bench.design_bench import MEMORY_CAP_GB, DesignRun, run_design  # noqa: E402
from bench.markdown import replace_section  # noqa: E402
from bench.synth import synthetic_spec, with_synthesis  # noqa: E402

STEP_SIZES = (2, 4, 8, 16)
SHIPPED_DESIGNS = (("numerical", ROOT / "specs" / "numerical.yaml"), ("reactor", ROOT / "specs" / "reactor.yaml"),
                   ("zones", ROOT / "specs" / "zones.yaml"), ("reactor_identified", ROOT / "specs" / "reactor_identified.yaml"),
                   ("three_tank", ROOT / "specs" / "three_tank.yaml"),
                   ("three_tank_plant", ROOT / "specs" / "three_tank_plant.yaml"),
                   ("reactor2_plant", ROOT / "specs" / "reactor2_plant.yaml"))
MIMO_DESIGNS = ("three_tank", "three_tank_plant", "reactor2_plant")
DESIGN_SIZES = (2, 4, 6, 8, 16)
BASELINE_TIMEOUT_S = 120.0  # the plain formulation from Nm = 8 on
BASELINE_TIMEOUT_SMALL_S = 300.0  # Nm <= 6 (about 60-110 s expected at Nm = 6)
REDUCED_TIMEOUT_S = 600.0
REF_STEPS = 100_000
TARGETS = {"design_s": {6: 10.0, 8: 30.0, 16: 300.0}, "design_mb": {6: 1024.0}, "ref_s": 2.0,
           "lb_ratio": 3.0}


# --------------------------------------------------------------------------- step

@dataclasses.dataclass
class StepResult:
    spec: str
    Nm: int
    n: int
    steps: int
    ours: float  # instructions per step
    peer: float
    ours_ns: float | None
    peer_ns: float | None
    exp_instructions: float
    exp_calls_ours: float
    exp_calls_peer: float
    count: dict
    shipped_count: dict
    bound: float
    match: step.Match
    synthesis: str

    @property
    def lb_ratio(self) -> float:
        return self.ours / self.bound

    @property
    def peer_ratio(self) -> float:
        return self.peer / self.ours


def step_specs(smoke: bool):
    from mmdesign.spec import load_spec

    out = []
    if not smoke:
        out += [load_spec(ROOT / "specs" / "numerical.yaml"), load_spec(ROOT / "specs" / "reactor.yaml")]
    for Nm in ((2,) if smoke else STEP_SIZES):
        out.append(with_synthesis(synthetic_spec(Nm, steps=400 if smoke else 2000), "lmi_reduced"))
    return out


def bench_step(spec, work: Path, timing: bool = True) -> StepResult:
    """One spec: design, build ours and the CasADi peer, check their outputs, count and time."""
    from mmdesign.pipeline import design

    d = design(spec)
    folder = work / spec.name
    ours = step.build_ours(d, folder / "ours")
    peer = step.build_peer(d, folder / "peer")
    inputs = step.write_inputs(d, folder)
    K = spec.scenarios[0].steps
    match = step.compare_outputs(step.dump(ours, inputs, d), step.dump(peer, inputs, d), d)
    if not match.ok:
        raise RuntimeError(f"{spec.name}: the CasADi peer does not reproduce our outputs: {match}")
    co = step.callgrind(ours, inputs, K)
    cp = step.callgrind(peer, inputs, K)
    count = lower_bound.structural_count(d)
    # The generated step has its own exp (no libm, no errno), so it makes no libm exp call to time; the
    # bound's cost of one exponential is then libm's, measured in the CasADi peer, which calls it.
    exp_ir = co["exp_instructions"] if co["exp_calls"] else cp["exp_instructions"]
    bound = lower_bound.instruction_bound(count, exp_ir)
    ours_ns = step.ns_per_step(ours, inputs, K) if timing else None
    peer_ns = step.ns_per_step(peer, inputs, K) if timing else None
    return StepResult(spec.name, d.mm.Nm, d.mm.n, K, co["instructions"], cp["instructions"], ours_ns, peer_ns,
                      exp_ir, co["exp_calls"], cp["exp_calls"], count,
                      lower_bound.shipped_count(d), bound, match, d.observer.synthesis)


def growth(results: list[StepResult], attr: str) -> tuple[float, float]:
    """Least-squares exponent p of instructions ~ Nm^p over the synthetic specs, and the slope per model."""
    synth = [r for r in results if r.spec.startswith("synth")]
    if len(synth) < 2:
        return float("nan"), float("nan")
    x = np.array([r.Nm for r in synth], dtype=float)
    y = np.array([getattr(r, attr) for r in synth])
    p = float(np.polyfit(np.log(x), np.log(y), 1)[0])
    slope = float(np.polyfit(x, y, 1)[0])
    return p, slope


# --------------------------------------------------------------------------- reference simulation

def bench_reference(steps: int, old_too: bool) -> dict:
    """Wall time of mmdesign.reference.simulate on the reactor spec (best of 3), and of the old
    single-mapaccum form for comparison."""
    from mmdesign.pipeline import design
    from mmdesign.reference import MultimodelPlant, closed_loop_step, initial_state, scenario_signals, simulate
    from mmdesign.spec import load_spec

    d = design(load_spec(ROOT / "specs" / "reactor.yaml"))
    sc = dataclasses.replace(d.spec.scenarios[0], steps=steps)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        tr = simulate(d, sc)
        best = min(best, time.perf_counter() - t0)
    out = {"steps": steps, "seconds": best, "us_per_sample": 1e6 * best / steps, "finite": bool(np.all(np.isfinite(tr.u)))}
    if old_too:  # the previous implementation: one mapaccum over the whole run
        plant = MultimodelPlant(d)
        y_ref, f, noise = scenario_signals(sc)
        t0 = time.perf_counter()
        sim = closed_loop_step(d, plant).mapaccum("closed_loop", sc.steps)
        w0 = np.concatenate([plant.initial_state(sc), [d.spec.controller.u_initial], initial_state(d)])
        _, rows = sim(w0, y_ref[None, :], f[None, :], noise[None, :], 1.0)
        rows = np.array(rows)
        out["old_seconds"] = time.perf_counter() - t0
        new = np.vstack([tr.u, tr.f_hat])
        out["old_identical"] = bool(np.array_equal(rows[[3, 5], :], new))
    return out


# --------------------------------------------------------------------------- design

def bench_design(smoke: bool, baseline_timeout: float, baseline_timeout_small: float = BASELINE_TIMEOUT_SMALL_S
                 ) -> list[tuple[int | str, DesignRun, DesignRun]]:
    rows = []
    sizes = (2,) if smoke else DESIGN_SIZES
    for Nm in sizes:
        to_base = baseline_timeout if Nm >= 8 else baseline_timeout_small
        if smoke:
            to_base = 60.0
        ours = run_design(f"synth{Nm}", "lmi_reduced", REDUCED_TIMEOUT_S)
        base = run_design(f"synth{Nm}", "lmi", to_base)
        rows.append((Nm, base, ours))
        print(f"  design Nm={Nm}: lmi {base.time_text()} {base.memory_text()}, "
              f"lmi_reduced {ours.time_text()} {ours.memory_text()}", flush=True)
    return rows


def bench_shipped_designs(timeout_s: float = BASELINE_TIMEOUT_SMALL_S) -> list[tuple[str, DesignRun, DesignRun]]:
    """Design time of the shipped examples, SISO and MIMO, side by side in one run."""
    rows = []
    for name, path in SHIPPED_DESIGNS:
        base = run_design(str(path), "lmi", timeout_s)
        if name in MIMO_DESIGNS:  # issue 19: a MIMO spec has the plain LMIs only
            ours = DesignRun(str(path), "lmi_reduced", "n/a (MIMO: lmi only)", 0.0, None, None, 0.0)
        else:
            ours = run_design(str(path), "lmi_reduced", REDUCED_TIMEOUT_S)
        rows.append((name, base, ours))
        print(f"  design {name}: lmi {base.time_text()}, lmi_reduced {ours.time_text()}", flush=True)
    return rows


SHIPPED_SECTION = "## Design time of the shipped examples"


def shipped_section(rows: list[tuple[str, DesignRun, DesignRun]]) -> str:
    """The section of the shipped examples' design times (``make bench`` and ``make bench-design``)."""
    specs = ", ".join(f"`{Path(p).relative_to(ROOT)}`" for _, p in SHIPPED_DESIGNS)
    L = [SHIPPED_SECTION, "",
         f"The shipped examples ({specs}), measured as in \"Design time and memory\" (one fresh process per design, time of "
         "`mmdesign.design.synthesize`: LQ bank, observer LMIs and the numpy certificate). A MIMO spec "
         "(m, p or q > 1) is designed with the plain LMIs only: its UIMO with matrix F has no reduced "
         "formulation yet. Written by `make bench-design` (this section only) and by `make bench`; this run: "
         f"{datetime.date.today().isoformat()}, load average {os.getloadavg()[0]:.1f}.", ""]
    L += design_rows(rows)
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------- report

def _cmd(args: list[str]) -> str:
    try:
        return subprocess.run(args, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    except OSError:
        return "?"


def machine() -> list[str]:
    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f"{kb / 1024 ** 2:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    import casadi
    import clarabel
    import cvxpy

    gcc = _cmd([os.environ.get("CC", "gcc"), "--version"]).splitlines()
    vg = _cmd(["valgrind", "--version"]) if shutil.which("valgrind") else "not installed"
    commit = _cmd(["git", "rev-parse", "--short", "HEAD"])
    dirty = [ln[3:] for ln in _cmd(["git", "status", "--porcelain", "--untracked-files=no"]).splitlines()]
    relevant = [f for f in dirty if f.startswith(("templates/", "mmdesign/"))]
    return [
        f"- CPU: {cpu}, {os.cpu_count()} cores; memory {mem}; {platform.system()} {platform.release()}",
        f"- Compiler: {gcc[0] if gcc else '?'}, flags `{' '.join(step.FLAGS)}` for both step implementations; {vg}",
        f"- Python {platform.python_version()}, CasADi {casadi.__version__}, cvxpy {cvxpy.__version__}, "
        f"Clarabel {clarabel.__version__}, numpy {np.__version__}",
        f"- Source: commit {commit}" + (f", with uncommitted changes in {', '.join(relevant)} (measured as in the "
                                         "working tree)" if relevant else ""),
        f"- Date: {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}",
    ]


def _yes(ok: bool) -> str:
    return "met" if ok else "**not met**"


def design_rows(designs) -> list[str]:
    """The design table's rows (header included): one per (key, lmi run, lmi_reduced run)."""
    L = ["| spec | Nm | n | lmi time | lmi peak | lmi_reduced time | lmi_reduced peak | speed-up | alpha "
         "| certified (rel. LMI margin, max rho / bound) | max abs K-bar (lmi / reduced) |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, base, ours in designs:
        Nm = ours.info.get("Nm", base.info.get("Nm", key if isinstance(key, int) else "?"))
        n = ours.info.get("n", base.info.get("n", "?"))
        if base.status == "ok" and ours.status == "ok":
            speed = f"{base.design_s / ours.design_s:.0f}x"
        elif base.status == "timeout" and ours.status == "ok":
            speed = f"> {base.timeout_s / ours.design_s:.0f}x"
        else:
            speed = "-"
        cert = "-"
        shown = ours if ours.status == "ok" else base  # a MIMO row: the certificate of its lmi design
        if shown.status == "ok":
            i = shown.info
            cert = f"{i['lmi_min_eig_relative']:.1e}, {i['max_spectral_radius']:.4f} / {i['rate_bound']:.4f}"
        kb = (f"{base.info['Kbar_max']:.2g}" if base.status == "ok" else "-") + " / " + \
             (f"{ours.info['Kbar_max']:.2g}" if ours.status == "ok" else "-")
        alpha = f"{shown.info['alpha']:.5g}" if shown.status == "ok" else "-"
        label = key if isinstance(key, str) else f"synth{key}"
        L.append(f"| {label} | {Nm} | {n} | {base.time_text()} | {base.memory_text()} | {ours.time_text()} | "
                 f"{ours.memory_text()} | {speed} | {alpha} | {cert} | {kb} |")
    return L


def render_report(steps: list[StepResult], designs, ref: dict, seconds: float, smoke: bool,
                  timeouts: tuple[float, float] = (BASELINE_TIMEOUT_SMALL_S, BASELINE_TIMEOUT_S)) -> str:
    L: list[str] = []
    L.append("# Benchmarks")
    L.append("")
    L.append("Written by `make bench` (`.venv/bin/python bench/run.py`"
             + (" --smoke" if smoke else "") + f"), which took {seconds / 60:.1f} min. "
             "Reproduce with `make bench`; the tables are rewritten on each run. What is measured and how: "
             "`bench/run.py`, `bench/step.py`, `bench/lower_bound.py`, `bench/design_bench.py`.")
    L.append("")
    L.append("## Machine")
    L.append("")
    L += machine()
    L.append("")

    # ---- step
    L.append("## Controller step: ours against CasADi's code generation")
    L.append("")
    L.append("One sample of the controller (observer, bank of laws, supervisor). *Ours*: the generated "
             "library (`templates/controller.c.j2`). *CasADi*: `mmdesign.reference.controller_step(d)`, the "
             "same step as an SX Function, written to C by `casadi.CodeGenerator`. Both compiled with "
             f"`gcc {' '.join(step.FLAGS)}` and driven by the same recorded (y_meas, y_ref) sequence of the "
             "spec's first scenario (synthetic specs: 2000 samples, two reference levels, a sensor step "
             "fault, noise). Before anything is counted, every output of every sample (u, f-hat, active, "
             "status, x-hat, u_i, J) of the two is compared: *match* is the largest difference relative to "
             "each signal's range (verify.py's rule); active and status must be identical.")
    L.append("")
    L.append("Instructions: `valgrind --tool=callgrind --toggle-collect=<step function>`, everything "
             "executed inside the step function and its callees (libm included), divided by the number "
             "of samples; repeatable run to run. ns: best of 5 wall-clock runs of about 0.25 s each "
             "(secondary; it moves with the machine's load). Lower bound: `bench/lower_bound.py`, "
             "multiply-adds on structural nonzeros (one instruction each) plus Nm exponentials at the "
             "measured cost of one libm `exp` call.")
    L.append("")
    L.append("| spec | Nm | n | ours instr/step | CasADi instr/step | CasADi / ours | lower bound (madd + Nm exp = instr) "
             "| ours / bound | ours ns | CasADi ns | match |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in steps:
        ns_o = f"{r.ours_ns:.0f}" if r.ours_ns is not None else "-"
        ns_p = f"{r.peer_ns:.0f}" if r.peer_ns is not None else "-"
        L.append(f"| {r.spec} | {r.Nm} | {r.n} | {r.ours:.0f} | {r.peer:.0f} | {r.peer_ratio:.2f} | "
                 f"{r.count['madd']} + {r.count['exp']} x {r.exp_instructions:.0f} = {r.bound:.0f} | "
                 f"{r.lb_ratio:.2f} | {ns_o} | {ns_p} | {r.match.max_relative:.1e} |")
    L.append("")
    p_o, s_o = growth(steps, "ours")
    p_p, s_p = growth(steps, "peer")
    p_b, s_b = growth(steps, "bound")
    L.append(f"Growth over the synthetic specs (fit of instructions ~ Nm^p): ours p = {p_o:.2f} "
             f"({s_o:.0f} instructions per added model), CasADi p = {p_p:.2f} ({s_p:.0f} per model), "
             f"lower bound p = {p_b:.2f} ({s_b:.0f} per model).")
    L.append("")
    if steps:
        L.append("Exponentials per sample: ours " + ", ".join(f"{r.exp_calls_ours:.0f}" for r in steps)
                 + "; CasADi " + ", ".join(f"{r.exp_calls_peer:.0f}" for r in steps)
                 + " (specs in table order); the bound needs Nm, since mu(u(k-1)) was computed at the "
                   "previous sample as mu(u(k)).")
        L.append("")
        L.append("The operation count that `mmdesign.codegen.operation_count` reports (and the generated C's "
                 "header comment prints), against the structural count used here:")
        L.append("")
        L.append("| spec | operation_count madd | exp | structural madd | exp |")
        L.append("|---|---|---|---|---|")
        for r in steps:
            L.append(f"| {r.spec} | {r.shipped_count['madd']} | {r.shipped_count['exp']} | {r.count['madd']} | "
                     f"{r.count['exp']} |")
        L.append("")
        L.append("`operation_count` is the structural count itself (`bench/lower_bound.py` calls it), so the cost printed in every generated header is the bound the ratios above use; the two columns must agree.")
        L.append("")

    # ---- design
    L.append("## Design time and memory")
    L.append("")
    L.append("Spec to certified design (`mmdesign.design.synthesize`: LQ bank, observer LMIs, `certify`), one "
             "fresh process per design; time inside the process, peak resident set size of the process "
             "(Python and imports included, about 80-150 MB). *lmi*: the plain formulation, all Nm^2 blocks "
             "of (23) in X, S, W through cvxpy + Clarabel (`design.uimo.solve_lmi`). *lmi_reduced*: "
             "block-diagonal X, W free, exact small cones (`design.uimo_fast.solve_lmi_reduced`; "
             "docs/method.md, \"Design-time reformulations\"). Synthetic specs: n_i = 4, decay rate 0.9 of "
             "the bound (1 - rho_max^2)/2. Timeouts: "
             f"{timeouts[0]:.0f} s for lmi up to Nm = 6, {timeouts[1]:.0f} s from Nm = 8; "
             f"address space capped at {MEMORY_CAP_GB:.0f} GB per process (a formulation that needs more "
             "fails inside its own process, reported as out of memory).")
    L.append("")
    L += design_rows([r for r in designs if isinstance(r[0], int)])
    L.append("")

    # ---- reference
    L.append("## Reference simulation")
    L.append("")
    old = ""
    if "old_seconds" in ref:
        old = (f" The previous form, one mapaccum over the whole run, took {ref['old_seconds']:.2f} s for the "
               f"same run (outputs identical: {'yes' if ref['old_identical'] else 'NO'}); `simulate` now runs "
               "chunks of 2048 samples.")
    c_ns = next((r.ours_ns for r in steps if r.spec == "reactor"), None)
    c_text = f" The generated C step of the same spec takes {c_ns:.0f} ns per sample (table above)." \
        if c_ns is not None else ""
    L.append(f"`mmdesign.reference.simulate` on the reactor spec, {ref['steps']} closed-loop samples (plant "
             f"and controller), best of 3: **{ref['seconds']:.2f} s**, {ref['us_per_sample']:.1f} us per "
             f"sample.{old}{c_text}")
    L.append("")

    # ---- targets
    L.append("## Targets")
    L.append("")
    L.append("| target | measured | |")
    L.append("|---|---|---|")
    if steps:
        worst_peer = min(steps, key=lambda r: r.peer_ratio)
        L.append(f"| fewer instructions than the CasADi peer at every size | smallest CasADi / ours = "
                 f"{worst_peer.peer_ratio:.2f} ({worst_peer.spec}) | {_yes(all(r.peer_ratio > 1 for r in steps))} |")
        worst_lb = max(steps, key=lambda r: r.lb_ratio)
        L.append(f"| within 3x of the lower bound | largest ours / bound = {worst_lb.lb_ratio:.2f} ({worst_lb.spec}); "
                 + ", ".join(f"{r.spec} {r.lb_ratio:.2f}" for r in steps)
                 + f" | {_yes(all(r.lb_ratio <= TARGETS['lb_ratio'] for r in steps))} |")
        L.append(f"| growth in Nm close to linear | ours ~ Nm^{p_o:.2f} | {_yes(p_o <= 1.15)} |")
    by_nm = {k: (b, o) for k, b, o in designs if isinstance(k, int)}
    for Nm, limit in TARGETS["design_s"].items():
        if Nm in by_nm:
            o = by_nm[Nm][1]
            ok = o.status == "ok" and o.design_s <= limit
            L.append(f"| design Nm = {Nm} in at most {limit:.0f} s | {o.time_text()} | {_yes(ok)} |")
    for Nm, limit in TARGETS["design_mb"].items():
        if Nm in by_nm:
            o = by_nm[Nm][1]
            ok = o.status == "ok" and o.peak_mb is not None and o.peak_mb <= limit
            L.append(f"| design Nm = {Nm} in at most 1 GB | {o.memory_text()} | {_yes(ok)} |")
    L.append(f"| 10^5 reference samples in at most 2 s | {ref['seconds']:.2f} s for {ref['steps']} samples | "
             f"{_yes(ref['seconds'] <= TARGETS['ref_s'] and ref['steps'] >= REF_STEPS)} |")
    L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes: the machinery only (tests)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    ap.add_argument("--baseline-timeout", type=float, default=BASELINE_TIMEOUT_S, help="lmi from Nm = 8 on")
    ap.add_argument("--baseline-timeout-small", type=float, default=BASELINE_TIMEOUT_SMALL_S, help="lmi up to Nm = 6")
    ap.add_argument("--no-timing", action="store_true", help="skip the wall-clock ns per step")
    ap.add_argument("--designs-only", action="store_true",
                    help="only the design time of the shipped examples: rewrite that section of --out")
    args = ap.parse_args(argv)
    if args.designs_only:
        print("bench: design time of the shipped examples", flush=True)
        section = shipped_section(bench_shipped_designs(args.baseline_timeout_small))
        old = args.out.read_text() if args.out.exists() else "# Benchmarks\n"
        args.out.write_text(replace_section(old, SHIPPED_SECTION, section))
        print(f"bench: wrote the section {SHIPPED_SECTION[3:]!r} of {args.out}")
        return 0
    if shutil.which("valgrind") is None:
        print("bench: valgrind is required (apt-get install valgrind)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    print("bench: controller step", flush=True)
    steps = []
    with tempfile.TemporaryDirectory(prefix="mmdesign-bench-") as tmp:
        for spec in step_specs(args.smoke):
            r = bench_step(spec, Path(tmp), timing=not args.no_timing)
            steps.append(r)
            print(f"  {r.spec}: ours {r.ours:.0f}, CasADi {r.peer:.0f}, bound {r.bound:.0f} instructions/step",
                  flush=True)
    print("bench: reference simulation", flush=True)
    ref = bench_reference(2000 if args.smoke else REF_STEPS, old_too=not args.smoke)
    print(f"  {ref['steps']} samples in {ref['seconds']:.2f} s", flush=True)
    print("bench: design time and memory", flush=True)
    designs = bench_design(args.smoke, args.baseline_timeout, args.baseline_timeout_small)
    switch = ""
    if not args.smoke:
        print("bench: where observer.synthesis: auto switches; the default design at Nm = 6", flush=True)
        switch = synthesis_switch.section(synthesis_switch.switch_rows(5.0), synthesis_switch.default_designs())
    text = render_report(steps, designs, ref, time.perf_counter() - t0, args.smoke,
                         (args.baseline_timeout_small, args.baseline_timeout))
    if switch:
        text = replace_section(text, synthesis_switch.SECTION, switch).rstrip("\n")
    if not args.smoke:
        print("bench: design time of the shipped examples", flush=True)
        text = replace_section(text, SHIPPED_SECTION,
                               shipped_section(bench_shipped_designs(args.baseline_timeout_small))).rstrip("\n")
    if not args.smoke:  # minutes of campaigns: not in the smoke run
        from bench import campaign_bench

        text = text.rstrip("\n") + "\n\n" + campaign_bench.render(campaign_bench.run())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(f"bench: wrote {args.out} ({(time.perf_counter() - t0) / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
