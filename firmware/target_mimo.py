"""Firmware target of a MIMO design (issue 19): the MIMO controller cross-compiled for the Cortex-M4F,
run in closed loop with its multimodel under QEMU (``templates/pil_mimo_main.c.j2``) and compared
with the Python reference (:mod:`mmdesign.verify_mimo`, the same tolerances as the host verify).

The counterpart of :mod:`firmware.target`'s PIL functions, whose object build (:func:`target.cross_object`,
the strict warnings, ``-Wpadded``, ``-fstack-usage``) it uses as is: ``mmdesign.codegen.render``
renders a MIMO design's library.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import target  # firmware/target.py (the tests and report put firmware/ on sys.path)
from mmdesign.codes import MODES
from mmdesign.design.mimo import MimoDesign
from mmdesign.model_mimo import MimoPlant
from mmdesign.spec import Scenario
from mmdesign.templating import c_literal, environment
from mmdesign.verify import RunCheck, tolerances
from mmdesign.verify_mimo import MimoRun, closed_loop_mimo, compare_mimo, python_stepper

PIL_CHANNELS = ("u", "f_hat", "y_true")  # what the harness prints (besides k, active and detected)


def _columns(a, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, 1) * np.ones((1, width)) if a.ndim == 1 else a


def pil_context_mimo(d: MimoDesign, scenario: Scenario, precision: str, ftc: str) -> dict:
    """Template values of ``templates/pil_mimo_main.c.j2`` for a scenario in mode ``ftc``."""
    mm, spec = d.mm, d.spec
    models = spec.partial_models
    steps = scenario.steps
    tracked = list(mm.tracked)
    ref = np.full((steps, mm.p), np.nan)
    ref[:, tracked] = _columns(scenario.reference_signal(), len(tracked))
    c0 = [np.atleast_1d(m.c0) * np.ones(mm.p) for m in models]
    x0 = MimoPlant(mm).initial_state(scenario)
    return {
        "name": spec.name, "real_t_is_float": precision == "float", "Nm": mm.Nm, "n": [m.n for m in models],
        "x_off": [b.start for b in mm.blocks], "m": mm.m, "p": mm.p, "q": mm.q,
        "A": [m.A.ravel().tolist() for m in models], "B": [m.Bm.ravel().tolist() for m in models],
        "C": [m.Cm.ravel().tolist() for m in models], "a": [m.a.tolist() for m in models],
        "c0": [c.tolist() for c in c0], "F": mm.F.ravel().tolist(), "centers": mm.centers.ravel().tolist(),
        "sigma": mm.sigma.tolist(),
        "u_initial": np.broadcast_to(np.asarray(spec.controller.u_initial, dtype=float), (mm.m,)).tolist(),
        "x0": np.asarray(x0, dtype=float).tolist(), "steps": steps,
        "y_ref": ["NAN" if np.isnan(v) else c_literal(v) for v in ref.ravel()],
        "fault": _columns(scenario.fault_signal(), mm.q).ravel().tolist(),
        "noise": _columns(scenario.noise_signal(mm.p), mm.p).ravel().tolist(),
        "disturbance": _columns(scenario.disturbance_signal(), mm.m).ravel().tolist(),
        "mode": MODES[ftc],
    }


def pil_elf_mimo(d: MimoDesign, scenario: Scenario, ftc: str, co: target.ControllerObject) -> Path:
    """Render the MIMO harness of ``scenario`` (mode ``ftc``) and link it with the controller object."""
    main_c = co.folder / f"{d.spec.name}_{scenario.name}_{ftc}_pil_main.c"
    main_c.write_text(environment().get_template("pil_mimo_main.c.j2").render(
        pil_context_mimo(d, scenario, co.precision, ftc)))
    elf = co.folder / f"{co.name}_{scenario.name}_{ftc}_pil.elf"
    try:
        target.pil.cross_compile([main_c, co.obj], [co.folder], elf, list(target.CROSS_WARNINGS))
    except target.pil.CrossCompileError as exc:
        raise target.FirmwareError(str(exc)) from None
    return elf


@dataclass
class MimoPilRun:
    run: MimoRun  # the printed channels (xhat, u_i, J unrecorded: NaN)
    ticks: object  # pil.StepTicks


def parse_mimo_output(stdout: str, d: MimoDesign, scenario: Scenario, ftc: str) -> MimoRun:
    """The printed rows ``k u.. f_hat.. active detected y_true..`` as a :class:`MimoRun`."""
    mm = d.mm
    if "# done" not in stdout:
        raise target.FirmwareError(f"PIL output of {scenario.name} ({ftc}) has no '# done' line:\n{stdout[-2000:]}")
    rows = [line.split() for line in stdout.splitlines() if line and not line.startswith("#")]
    width = 1 + mm.m + mm.q + 2 + mm.p
    if any(len(r) != width for r in rows) or [int(r[0]) for r in rows] != list(range(len(rows))):
        raise target.FirmwareError(f"PIL output of {scenario.name} ({ftc}): malformed or out-of-order rows")
    a = np.array(rows, dtype=float)
    steps = len(rows)
    nan = lambda *shape: np.full(shape, np.nan)  # noqa: E731
    u, f_hat = a[:, 1:1 + mm.m], a[:, 1 + mm.m:1 + mm.m + mm.q]
    active, detected = a[:, 1 + mm.m + mm.q].astype(int), a[:, 2 + mm.m + mm.q].astype(int)
    y_true = a[:, 3 + mm.m + mm.q:]
    return MimoRun(scenario.name, ftc, _columns(scenario.reference_signal(), len(mm.tracked))[:steps], nan(steps, mm.p),
                   y_true, u, f_hat, nan(steps, mm.n + mm.q), nan(steps, mm.Nm, mm.m), nan(steps, mm.Nm), active,
                   detected)


def pil_check_mimo(d: MimoDesign, scenario: Scenario, ftc: str, precision: str, folder: Path,
                   co: target.ControllerObject | None = None) -> tuple[MimoPilRun, RunCheck]:
    """Cross-compile (unless ``co``), run ``scenario`` in mode ``ftc`` under QEMU -icount and compare the
    printed u, f-hat, y_true, active and detected with the Python reference at ``precision``'s tolerance."""
    co = co or target.cross_object(d, precision, folder)  # type: ignore[arg-type]
    res = target.pil.run_qemu_full(pil_elf_mimo(d, scenario, ftc, co), timeout_s=target.QEMU_TIMEOUT_S, icount=True)
    if res.status != 0:
        raise target.FirmwareError(f"PIL run of {scenario.name} ({ftc}) ended with QEMU status {res.status}:\n"
                                   f"{res.stdout[-2000:]}{res.stderr[-1000:]}")
    got = parse_mimo_output(res.stdout, d, scenario, ftc)
    py = closed_loop_mimo(d, scenario, python_stepper(d, ftc), ftc)
    tol, tie = tolerances(d, precision)  # type: ignore[arg-type]
    check = compare_mimo(py, got, d, tol, tie, magnitude=precision == "float", channels=PIL_CHANNELS)
    return MimoPilRun(got, target.pil.parse_step_ticks(res.stdout)), check


def output_span_mimo(d: MimoDesign) -> float:
    """The stack probe's output scale: the largest reference of the scenarios (as target.output_span)."""
    refs = [float(np.max(np.abs(sc.reference_signal()))) for sc in d.spec.scenarios]
    return max(refs) if refs and max(refs) > 0 else 1.0


def stack_probe_mimo(d: MimoDesign, co: target.ControllerObject) -> target.ProbeResult:
    """:func:`target.stack_probe` with vector y_meas and y_ref (firmware/stack_probe.c, PROBE_NY = p)."""
    return target.stack_probe(d, co, span=output_span_mimo(d), outputs=d.mm.p)  # type: ignore[arg-type]


def host_harness_mimo(d: MimoDesign, scenario: Scenario, precision: str, ftc: str, folder: Path) -> Path:
    """The MIMO PIL harness and the controller built for the host (gcc, the strict flags), for callgrind."""
    c_file, _ = target.write_sources(d, precision, folder)  # type: ignore[arg-type]
    main_c = folder / f"{d.spec.name}_{scenario.name}_{ftc}_host_main.c"
    main_c.write_text(environment().get_template("pil_mimo_main.c.j2").render(
        pil_context_mimo(d, scenario, precision, ftc)))
    exe = folder / f"{d.spec.name}_{scenario.name}_host"
    target.checked([target.host_compiler(), *target.STRICT_FLAGS, *target.FLOAT_FLAGS, f"-I{folder}", str(main_c),
                    str(c_file), "-o", str(exe), "-lm"], f"host build of {exe.name}")
    return exe
