"""Firmware a team can put on a product (issue 21): the API contract, the libm-free exponential,
the reference-change tolerance of the detector, the symbol prefix."""
from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from mmdesign.build import FLOAT_FLAGS, STRICT_FLAGS, compiled_controller
from mmdesign.codegen import EXP_BOUND, EXP_RANGE, render
from mmdesign.codes import STATUS_SENSOR_LOST
from mmdesign.figures import type_sizes
from mmdesign.reference import simulate, simulate_with

from .conftest import ROOT, SHIPPED, require_tool, run_cli


def _gcc(args, cwd):
    require_tool("gcc")
    return subprocess.run(["gcc", *args], cwd=cwd, capture_output=True, text=True)


# ------------------------------------------------------------------ _set_compensation


@pytest.mark.parametrize("name", SHIPPED)
def test_set_compensation_returns_minus_one_and_keeps_the_mode_for_an_invalid_or_unavailable_one(libs, designs,
                                                                                                 name):
    lib = libs[name].lib
    gated = designs[name].detector is not None
    lib.init(lib.state)
    assert lib.set_comp(lib.state, 0) == 0 and lib.set_comp(lib.state, 1) == 0
    assert lib.set_comp(lib.state, 2) == (0 if gated else -1)
    for bad in (7, -1, 3, 2**31 - 1):
        assert lib.set_comp(lib.state, bad) == -1

    def run(modes):
        lib.init(lib.state)
        for m in modes:
            lib.set_comp(lib.state, m)
        us = []
        for k in range(40):
            lib.step_fn(lib.state, 0.5 + 0.01 * k, 1.0, ctypes.byref(lib.out))
            us.append(lib.out.u)
        return us

    assert run([0, 7]) == run([0]) and run([0, 7]) != run([1])  # 7 left OFF as it was
    assert run([1, -1]) == run([1])


def test_the_api_uses_fixed_width_types(designs):
    header = render(designs["reactor"])["reactor.h"]
    assert "#include <stdint.h>" in header
    assert "int32_t reactor_set_compensation(reactor_state_t *s, int32_t mode);" in header
    code = re.sub(r"/\*.*?\*/", "", header, flags=re.S)
    assert re.search(r"\b(unsigned )?int\b", code) is None


# ------------------------------------------------------------------ the exponential


@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_exp_calls_no_libm_and_meets_its_stated_accuracy(designs, tmp_path, precision):
    """<name>_exp against the host's exp on 200001 points of its range; the bound it states."""
    files = render(designs["reactor"], precision)
    body = re.sub(r"/\*.*?\*/", "", files["reactor.c"], flags=re.S)
    assert re.search(r"\bexpf?\(", body) is None
    assert f"relative error at most {EXP_BOUND[precision]:.2g}" in files["reactor.c"]
    for fname, text in files.items():
        (tmp_path / fname).write_text(text)
    lo = EXP_RANGE[precision][0]
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "reactor.c"\nint main(void)\n{\n    long i;\n'
        "    for (i = 0; i < 200001L; ++i) {\n"
        f"        reactor_real_t x = (reactor_real_t)({lo!r} * ((double)i / 200000.0));\n"
        '        printf("%a %a\\n", (double)x, (double)reactor_exp(x));\n    }\n    return 0;\n}\n')
    res = _gcc(["-std=c99", "-O2", "main.c", "-o", "exp_test", "-lm"], tmp_path)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(tmp_path / "exp_test")], capture_output=True, text=True, check=True).stdout
    worst = 0.0
    for line in out.splitlines():
        x, y = (float.fromhex(v) for v in line.split())
        if x > lo:
            worst = max(worst, abs(y - math.exp(x)) / math.exp(x))
        else:
            assert y == 0.0
    print(f"{precision}: worst relative error of reactor_exp {worst:.3g} (bound {EXP_BOUND[precision]:.3g})")
    assert 0.0 < worst <= EXP_BOUND[precision]


# ------------------------------------------------------------------ reference-change tolerance


def _dithered(sc, amplitude):
    y = sc.reference_signal()
    return dataclasses.replace(sc, name=sc.name + "_dithered",
                               reference=tuple((k, float(y[k] + amplitude * (-1) ** k)) for k in range(sc.steps)))


def _delay(tr, start):
    hits = np.flatnonzero(tr.detected[start:])
    return int(hits[0]) if len(hits) else None


def test_a_dithered_reference_still_arms_the_detector_in_python_and_c(gated_reactor):
    """+-1e-3 K dither on the reference of the gated reactor: the +3 K sensor step is still detected
    within 10 samples (reference_tolerance 0.01 K); the C agrees with the reference."""
    d, plant = gated_reactor
    assert d.detector.reference_tolerance == 0.01
    sc = _dithered(d.spec.scenarios[0], 1e-3)
    start = sc.fault.start
    py = simulate(d, sc, ftc="gated", plant=plant)
    print(f"dithered reference: +3 K step detected {_delay(py, start)} samples after its start")
    assert _delay(py, start) is not None and _delay(py, start) <= 10
    assert not py.detected[:start].any()
    c = simulate_with(compiled_controller(d), d, sc, ftc="gated", plant=plant)
    assert np.array_equal(c.detected, py.detected) and np.array_equal(c.active, py.active)
    assert np.max(np.abs(c.u - py.u)) <= 1e-9 * (d.spec.controller.u_max - d.spec.controller.u_min)


def test_without_the_tolerance_a_dithered_reference_never_arms_the_detector(gated_reactor):
    """The can-fail twin: with reference_tolerance 0 every dithered sample is a new reference."""
    d, plant = gated_reactor
    exact = dataclasses.replace(d, detector=dataclasses.replace(d.detector, reference_tolerance=0.0))
    sc = _dithered(d.spec.scenarios[0], 1e-3)
    assert not simulate(exact, sc, ftc="gated", plant=plant).detected.any()


# ------------------------------------------------------------------ --prefix


@pytest.mark.slow
def test_prefix_links_the_float_and_double_builds_of_one_spec_into_one_image(tmp_path):
    for prefix, precision in (("reactor_d", "double"), ("reactor_f", "float")):
        res = subprocess.run([sys.executable, "-m", "mmdesign", "generate", str(ROOT / "specs" / "reactor.yaml"),
                              "--prefix", prefix, "--precision", precision, "--out", str(tmp_path / prefix)],
                             capture_output=True, text=True, cwd=ROOT)
        assert res.returncode == 0, res.stderr
        assert (tmp_path / prefix / f"{prefix}.h").exists()
    (tmp_path / "main.c").write_text(
        '#include "reactor_d.h"\n#include "reactor_f.h"\nint main(void)\n{\n'
        "    reactor_d_state_t a;\n    reactor_f_state_t b;\n    reactor_d_out_t oa;\n    reactor_f_out_t ob;\n"
        "    reactor_d_init(&a);\n    reactor_f_init(&b);\n"
        "    reactor_d_step(&a, 1.0, 2.0, &oa);\n    reactor_f_step(&b, 1.0f, 2.0f, &ob);\n"
        "    return ((oa.u - (double)ob.u) < 1e-3 && (oa.u - (double)ob.u) > -1e-3) ? 0 : 1;\n}\n")
    res = _gcc([*STRICT_FLAGS, *FLOAT_FLAGS, f"-I{tmp_path / 'reactor_d'}", f"-I{tmp_path / 'reactor_f'}",
                "main.c", str(tmp_path / "reactor_d" / "reactor_d.c"), str(tmp_path / "reactor_f" / "reactor_f.c"),
                "-o", "app", "-lm"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert subprocess.run([str(tmp_path / "app")]).returncode == 0


def test_a_bad_prefix_is_one_line_and_exit_2(tmp_path):
    res = run_cli("generate", ROOT / "specs" / "numerical.yaml", "--prefix", "int", "--out", tmp_path / "x", cwd=ROOT)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "--prefix" in res.stderr and "keyword" in res.stderr and not (tmp_path / "x").exists()


# ------------------------------------------------------------------ the facts in the README and the header


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", SHIPPED + ("reactor_identified",))  # its evidence-arming detector has 3 more reals
def test_stated_sizes_are_the_compilers_sizeof(design_of, name, precision):
    """type_sizes (what the README and the header state) against sizeof of the host build (the ABI
    probe); there is no padding, so the Cortex-M4F has the same sizes (firmware.json records them)."""
    d = design_of(name)
    lib = compiled_controller(d, precision).lib
    abi = lib.dll.mmd_abi
    sizes = type_sizes(d, precision)
    assert (abi(0), abi(1)) == (sizes["state"], sizes["out"])
    files = render(d, precision)
    assert f"sizeof({name}_state_t) = {sizes['state']} B" in files[f"{name}.h"]
    assert f"sizeof({name}_out_t) = {sizes['out']} B" in files[f"{name}.h"]


def test_readme_and_header_state_units_seconds_timing_and_the_sensor_loss_procedure(designs):
    files = render(designs["reactor"])
    readme, header = files["README.md"], files["reactor.h"]
    assert "y, y_ref and f-hat in K; u in W; time in s. T = 120 s." in readme
    assert "every T = 120 s." in header and "Units: y, y_ref and f-hat in K, u in W." in header
    for text in (readme, header):
        assert "latency" in text and "reactor_reset(" in text and "reactor_track(" in text
        assert "SENSOR_LOST" in text
    numerical = render(designs["numerical"])["README.md"]
    assert "the seconds are not known" in numerical  # numerical.yaml gives no time unit


def test_firmware_figures_are_quoted_when_measured_on_this_spec_and_said_absent_otherwise(designs, tmp_path):
    d = designs["reactor"]
    rows = [{"precision": "double", "flash": 4100, "ram": 0, "stack": 330, "stack_static": 240, "stack_measured": 330,
             "state": 272, "out": 128, "instructions": 600, "instructions_m4": 15100, "instructions_m4_max": 15360},
            {"precision": "float", "flash": 2300, "ram": 0, "stack": 130, "stack_static": 110, "stack_measured": 130,
             "state": 156, "out": 68, "instructions": 520, "instructions_m4": 641, "instructions_m4_max": 720}]
    fw = tmp_path / "firmware.json"
    fw.write_text(json.dumps({"reactor": {"spec_sha256": d.spec.sha256, "rows": rows}}))
    files = render(d, firmware=fw)
    assert "| double | 4100 | 330 | 400 | 15100 | 15360 | 600 |" in files["README.md"]
    assert "| float | 2300 | 130 | 224 | 641 | 720 | 520 |" in files["README.md"]
    assert ("flash 4100 B, stack of reactor_step()\n * 330 B; 15100 instructions per step on the Cortex-M4 "
            "(mean over the PIL runs under\n * QEMU -icount, the longest step 15360), 600 on the host (x86-64).") \
        in files["reactor.h"]
    assert "not measured" not in files["reactor.h"] and "not measured" not in files["README.md"]
    float_h = render(d, "float", firmware=fw)["reactor.h"]
    assert float_h.count("stack of reactor_step()\n * 130 B; 641 instructions per step on the Cortex-M4") == 1
    # figures of a run before the M4 count existed: the M4 count is said to be absent, the rest quoted
    old = [{k: v for k, v in r.items() if not k.startswith("instructions_m4")} for r in rows]
    fw.write_text(json.dumps({"reactor": {"spec_sha256": d.spec.sha256, "rows": old}}))
    files = render(d, firmware=fw)
    assert "| double | 4100 | 330 | 400 | not measured | not measured | 600 |" in files["README.md"]
    assert "600 instructions per step on the host (x86-64; the M4 count is not measured)" in files["reactor.h"]
    fw.write_text(json.dumps({"reactor": {"spec_sha256": "0" * 64, "rows": rows}}))  # another spec's figures
    for text in render(d, firmware=fw).values():
        assert "4100" not in text
    assert "not measured for this spec" in render(d, firmware=fw)["README.md"]
    assert "not measured for this spec" in render(d)["reactor.h"]


# ------------------------------------------------------------------ the integration example of docs/firmware.md

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "reactor.h"

void control_start(reactor_real_t y_now, reactor_real_t u_now);
void control_sample(void);
void control_restart(reactor_real_t u_applied);
reactor_real_t read_sensor(void);
reactor_real_t reference(void);
int32_t manual_selected(void);
reactor_real_t operator_u(void);
void write_actuator(reactor_real_t u);
void raise_alarm(uint32_t status);

/* A first-order stand-in for the reactor: 0.5 K/W, pole 0.98 per sample (not the design's model). */
static double y_plant = 20.0;
static double u_applied = 40.0;
static long k;
static int alarms;
static uint32_t last_status;

reactor_real_t read_sensor(void) { return (k >= 400 && k < 470) ? (reactor_real_t)NAN : (reactor_real_t)y_plant; }
reactor_real_t reference(void) { return 30.0; }
int32_t manual_selected(void) { return (k >= 200 && k < 300) ? 1 : 0; }
reactor_real_t operator_u(void) { return 90.0; }
void write_actuator(reactor_real_t u) { u_applied = (double)u; }
void raise_alarm(uint32_t status) { alarms = alarms + 1; last_status = status; }

int main(void)
{
    int alarms_before_restart;
    control_start((reactor_real_t)y_plant, (reactor_real_t)u_applied);
    for (k = 0; k < 600; ++k) {
        if (k == 500) {
            alarms_before_restart = alarms;
            control_restart((reactor_real_t)u_applied);
        }
        control_sample();
        if (k == 299 || k == 300 || k == 469 || k == 599) {
            printf("%ld %.17g %d %u\n", k, u_applied, alarms, (unsigned)last_status);
        }
        y_plant = 0.98 * y_plant + 0.01 * u_applied;
    }
    printf("restart %d %d\n", alarms_before_restart, alarms);
    return 0;
}
"""


def _example() -> str:
    text = (ROOT / "docs" / "firmware.md").read_text()
    block = text.split("<!-- integration-example:begin -->", 1)[1].split("<!-- integration-example:end -->", 1)[0]
    return block.split("```c\n", 1)[1].split("```", 1)[0]


def test_the_integration_example_of_the_firmware_doc_compiles_and_switches_bumplessly(designs, tmp_path):
    d = designs["reactor"]
    for fname, text in render(d).items():
        (tmp_path / fname).write_text(text)
    (tmp_path / "example.c").write_text(_example())
    (tmp_path / "harness.c").write_text(HARNESS)
    res = _gcc([*STRICT_FLAGS, "-c", "example.c", "-o", "example.o"], tmp_path)
    assert res.returncode == 0 and res.stderr == "", res.stderr  # the example itself: strict-flag clean
    res = _gcc(["-std=c99", "-O2", "harness.c", "example.o", "reactor.c", "-o", "app", "-lm"], tmp_path)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(tmp_path / "app")], capture_output=True, text=True, check=True).stdout.splitlines()
    rows = {int(r.split()[0]): r.split()[1:] for r in out[:-1]}
    span = d.spec.controller.u_max - d.spec.controller.u_min
    u_manual, u_auto = float(rows[299][0]), float(rows[300][0])
    print(f"integration example: last manual u {u_manual:.6g} W, first automatic {u_auto:.6g} W "
          f"({100 * abs(u_auto - u_manual) / span:.3f} % of the range)")
    assert u_manual == 90.0 and abs(u_auto - u_manual) <= 0.01 * span
    assert int(rows[300][1]) == 0  # no alarm before the outage
    u_out, alarms, status = float(rows[469][0]), int(rows[469][1]), int(rows[469][2])
    assert alarms > 0 and status & STATUS_SENSOR_LOST and u_out == d.spec.controller.safe_input
    before, after = (int(v) for v in out[-1].split()[1:])
    assert after == before  # control_restart() cleared the latch: no alarm after it
    assert 0.0 < float(rows[599][0]) < d.spec.controller.u_max
