"""The MIMO C on the emulated Cortex-M4F (issue 19): cross-compiled with the strict warnings, run in closed
loop with its multimodel under QEMU -icount (templates/pil_mimo_main.c.j2), and compared with the Python
reference at the host's tolerances, in double and float; the instructions per step are counted."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from mmdesign.verify import TOLERANCE
from mmdesign.verify_mimo import closed_loop_mimo, compare_mimo, python_stepper

from .conftest import ROOT, require_tool
from .test_codegen_mimo import GATED_DUO, THREE_TANK
from .test_mimo import duo

sys.path.insert(0, str(ROOT / "firmware"))
import target  # noqa: E402  (firmware/target.py)
import target_mimo  # noqa: E402  (firmware/target_mimo.py)


@pytest.fixture(scope="module")
def duo_gated():
    from mmdesign.pipeline import design

    return design(duo(*GATED_DUO))


def _tools() -> None:
    require_tool("arm-none-eabi-gcc", "qemu-system-arm")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_mimo_pil_matches_the_reference_in_every_mode_and_counts_instructions(duo_gated, tmp_path, precision):
    _tools()
    co = target.cross_object(duo_gated, precision, tmp_path)
    assert co.data == 0 and co.bss == 0 and co.stack().all_static
    sc = duo_gated.spec.scenarios[0]
    for mode in ("always", "off", "gated"):
        run, check = target_mimo.pil_check_mimo(duo_gated, sc, mode, precision, tmp_path, co)
        assert check.ok and check.active_mismatches == 0, (mode, check.worst())
        if precision == "double":
            assert check.worst().relative <= TOLERANCE
        assert run.ticks is not None and run.ticks.calls == sc.steps and run.ticks.mean_instructions > 0
    if precision == "float":  # the hard-float build needs no soft-double helper
        assert target.soft_double_symbols(co.undefined) == []


def test_mimo_pil_comparison_can_fail(duo_gated, tmp_path):
    """The printed run of one mode against the reference of another: the fault is compensated in one
    and not the other, so the check fails (the comparison is not vacuous)."""
    _tools()
    sc = duo_gated.spec.scenarios[0]
    run, check = target_mimo.pil_check_mimo(duo_gated, sc, "off", "double", tmp_path)
    assert check.ok
    other = closed_loop_mimo(duo_gated, sc, python_stepper(duo_gated, "always"), "always")
    assert not compare_mimo(other, run.run, duo_gated, TOLERANCE, channels=target_mimo.PIL_CHANNELS).ok
    assert np.abs(other.u - run.run.u).max() > 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
def test_three_tank_pil_on_every_scenario(tmp_path, precision):
    """Every scenario of the three-tank in its own mode (gated; every mode: the duo above)."""
    _tools()
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    d = design(load_spec(THREE_TANK))
    co = target.cross_object(d, precision, tmp_path)
    for sc in d.spec.scenarios:
        run, check = target_mimo.pil_check_mimo(d, sc, "gated", precision, tmp_path, co)
        assert check.ok, (sc.name, check.worst())
        assert run.ticks.calls == sc.steps


@pytest.mark.parametrize("precision", ["double", "float"])
def test_mimo_stack_probe_sweeps_every_output_and_measures_the_stated_sizes(duo_gated, tmp_path, precision):
    """`make firmware` of a MIMO spec: the stack probe with vector y_meas and y_ref (PROBE_NY = p) runs under
    QEMU, measures at least the static figure's frames of <name>_step, and the sizes the header states."""
    _tools()
    from mmdesign.codegen_mimo import type_sizes_mimo

    co = target.cross_object(duo_gated, precision, tmp_path)
    probe = target_mimo.stack_probe_mimo(duo_gated, co)
    stated = type_sizes_mimo(duo_gated, precision)
    assert (probe.state, probe.out) == (stated["state"], stated["out"])
    assert 0 < probe.stack < 8192 and probe.stack >= co.stack().bytes  # libm leaves on top of the static path


def test_make_firmware_measures_the_committed_mimo_specs():
    """firmware/report.py's default specs: specs/*.yaml and the MIMO specs with generated C (three_tank),
    and its per-channel worst deviation of a MIMO report."""
    sys.path.insert(0, str(ROOT / "firmware"))
    import report  # noqa: E402  (firmware/report.py)

    specs = report.default_specs()
    assert THREE_TANK.resolve() in [p.resolve() for p in specs]
    assert all((ROOT / "generated" / p.stem).is_dir() for p in specs)
    assert len(specs) == len(set(p.resolve() for p in specs))  # specs/mimo/'s links are not measured twice
    worst = {"u_0": 1e-10, "u_1": 3e-10, "u_i": 9.0, "f_hat_0": 2e-11, "y_true_0": 0.0}
    assert report.worst_of(worst, "u") == 3e-10 and report.worst_of(worst, "f_hat") == 2e-11
    assert report.worst_of({"u": 5e-12, "y_true": 1e-12}, "u") == 5e-12
