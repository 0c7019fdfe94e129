"""The MIMO campaign and the MIMO design report (issue 19): docs/campaign_mimo.md, generated/three_tank/report.html."""
from __future__ import annotations

import dataclasses
import hashlib
import math
import re
from pathlib import Path

import numpy as np
import pytest

from mmdesign.campaign_mimo import run_mimo_campaign, sensor_cases
from mmdesign.cli import main
from mmdesign.pipeline import design
from mmdesign.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
THREE_TANK = ROOT / "specs" / "three_tank.yaml"
THREE_TANK_PLANT = ROOT / "specs" / "three_tank_plant.yaml"


def steps_and_others(spec):
    """Each sensor's step case, and every case without a sensor fault (the leak)."""
    return [(sc, j) for sc, j in sensor_cases(spec) if j is None or sc.fault.shape == "step"]


def check_isolation(rows, q: int, leak: bool) -> None:
    """Acceptance of issue 19: each sensor step isolated to its bit within 10 samples, no other bit, no
    false alarm; its estimate within 5% of the fault from 50 samples on (its shift from the level before);
    with gated compensation both levels within 2% of their references; the leak flags no bit."""
    gated = {r.case: r for r in rows if r.mode == "gated"}
    off = {r.case: r for r in rows if r.mode == "off"}
    for j in range(q):
        r = gated[f"step_{j}"]
        assert r.sensor == j and r.delay is not None and r.delay <= 10, r
        assert r.wrong_bits == () and r.false_alarms == 0, r
        assert r.f_hat_relative < 5.0, r
        assert r.end_error < 2.0, r
    assert off["step_0"].end_error > 2.0  # without compensation the h1 sensor's fault moves h1 by 2 cm
    others = [r for r in gated.values() if r.sensor is None]
    assert others and all(r.wrong_bits == () and r.false_alarms == 0 for r in others), others
    if leak:
        assert any(r.case == "leak_t1" for r in others)


def test_the_cases_are_each_shape_on_each_sensor_and_the_spec_runs_without_a_sensor_fault():
    spec = load_spec(THREE_TANK_PLANT)
    cases = sensor_cases(spec)
    names = [sc.name for sc, _ in cases]
    assert names[:4] == ["step_0", "ramp_0", "sine_0", "intermittent_0"] and names[-1] == "leak_t1"
    for sc, j in cases:
        if j is None:
            assert sc.fault is None
            continue
        mag = np.asarray(sc.fault.magnitude)
        assert mag.shape == (3,) and np.flatnonzero(mag).tolist() == [j] and abs(mag[j]) == 2.0
    # the sign of the spec's own scenario for the sensor: fault_h3 is a -2 cm step
    assert dict((sc.name, sc.fault.magnitude) for sc, j in cases if j is not None)["step_2"] == (0.0, 0.0, -2.0)


@pytest.fixture(scope="module")
def three_tank():
    return design(load_spec(THREE_TANK))


def test_three_tank_multimodel_isolates_each_sensor_step_to_its_bit(three_tank):
    rows = run_mimo_campaign(three_tank, None, seeds=(1,), cases=steps_and_others(three_tank.spec))
    check_isolation(rows, 3, leak=False)


@pytest.mark.slow
@pytest.mark.parametrize("perturbed", [False, True])
def test_three_tank_plant_isolates_each_sensor_step_and_the_leak_flags_no_bit(perturbed):
    """On the nonlinear plant the models were linearised from, and on a perturbed plant inside its declared
    uncertainty that is none of the calibration's (its corners and draws): az_13 and az_20 2.5% high,
    az_32 2.5% low."""
    from mmdesign.campaign_mimo import mimo_plant
    from mmdesign.uncertainty import with_parameters

    spec = load_spec(THREE_TANK_PLANT)
    d = design(spec)
    if perturbed:
        nominal = dict(spec.plant.parameters)
        moved = {"az_13": 1.025 * nominal["az_13"], "az_32": 0.975 * nominal["az_32"], "az_20": 1.025 * nominal["az_20"]}
        spec = dataclasses.replace(spec, plant=with_parameters(spec.plant, moved))
    rows = run_mimo_campaign(d, mimo_plant(spec), seeds=(1, 2), cases=steps_and_others(spec))
    check_isolation(rows, 3, leak=True)


def test_a_malformed_campaign_flag_on_a_mimo_spec_is_one_line_exit_2(tmp_path, capsys):
    cases = [
        (["campaign", str(THREE_TANK), "--locked-in", str(ROOT / "specs" / "tank.yaml"), "--out", str(tmp_path / "c.md")],
         "--locked-in"),
        (["campaign", str(THREE_TANK), str(ROOT / "specs" / "tank.yaml"), "--out", str(tmp_path / "c.md")],
         "a MIMO spec in one campaign with the SISO spec"),
        (["campaign", str(THREE_TANK), "--design", "a.json", "--design", "b.json", "--out", str(tmp_path / "c.md")],
         "--design"),
        (["campaign", str(THREE_TANK), "--out", str(tmp_path / "missing" / "c.md")], "--out"),
        (["campaign", str(THREE_TANK), "--runs", "0", "--out", str(tmp_path / "mc")], "--runs: 0"),
        (["campaign", str(THREE_TANK), "--runs", "2"], "--out: --runs writes a folder"),
    ]
    for argv, what in cases:
        code = main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and what in err[0], (argv, err)
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.slow
def test_the_campaign_verb_writes_the_mimo_report_not_docs_campaign_md(tmp_path, capsys):
    out = tmp_path / "campaign_mimo.md"
    plots = tmp_path / "plots"
    plots.mkdir()
    assert main(["campaign", str(THREE_TANK), "--out", str(out), "--plots", str(plots), "--quiet"]) == 0
    text = out.read_text()
    assert text.startswith("# Fault-scenario campaign of the MIMO specs") and "## three_tank:" in text
    rows = [line for line in text.splitlines() if line.startswith("| step_")]
    assert len(rows) == 9  # 3 sensors x 3 modes
    assert sorted(p.name for p in plots.iterdir()) == sorted(
        [f"three_tank_step_{j}.png" for j in range(3)] + ["three_tank_tracking.png"])


def test_the_committed_mimo_campaign_is_the_makefiles():
    make = (ROOT / "Makefile").read_text()
    studies = ("three_tank_plant_mc", "reactor2_plant_mc")
    assert "--out docs/campaign_mimo.md --plots docs/campaign/mimo --studies " \
        + " ".join(f"docs/campaign/{s}" for s in studies) in make
    for study in studies:
        assert (ROOT / "docs" / "campaign" / study / "results.csv").is_file()
    text = (ROOT / "docs" / "campaign_mimo.md").read_text()
    for name in ("three_tank", "three_tank_plant", "reactor2_plant"):
        assert f"## {name}: off / always / gated compensation" in text
    for img in re.findall(r"\]\((campaign/mimo/[^)]+\.png)\)", text):
        assert (ROOT / "docs" / img).is_file(), img
    assert "campaign_mimo" not in (ROOT / "docs" / "campaign.md").read_text()
    for study in studies:
        assert f"## Isolation over the drawn plants: `campaign/{study}`" in text


def test_the_three_tank_report_holds_the_mimo_figures_and_is_of_the_committed_sources():
    """generated/three_tank/report.html (make generate): the spec's and the C's SHA-256, one panel per
    tracked output, each fault's estimate and bit, the isolation table with each sensor's bit."""
    spec = load_spec(THREE_TANK)
    folder = ROOT / "generated" / "three_tank"
    html = (folder / "report.html").read_text(encoding="utf-8")
    assert spec.sha256 in html
    for src in ("three_tank.c", "three_tank.h"):
        assert hashlib.sha256((folder / src).read_bytes()).hexdigest() in html
    assert html.count("<svg") == 1 + len(spec.scenarios)  # the activations, one figure per scenario
    for label in ("output y_0", "output y_1", "estimate f-hat_2", "bit 2 detected", "m = 2 inputs, p = 3 outputs"):
        assert label in html, label
    iso = html[html.index('id="isolation"'):]
    for j, name in enumerate(("fault_h1", "fault_h2", "fault_h3")):
        row = re.search(rf"<tr><td>{name}</td><td>sensor {j}</td>.*?</tr>", iso).group(0)
        assert f"<td>{j} (k = 300" in row and "<td>none</td>" in row and 'class="pass">yes' in row, row


# --------------------------------------------------------------------------- the Monte Carlo campaign


def _mc_job(d, plant_spec, modes=("off", "always", "gated"), seed=3):
    from mmdesign.campaign_command import campaign_job, scenarios_of
    from mmdesign.campaign_loop import loop_sources, multimodel_plant_functions, nonlinear_plant_functions

    funcs = nonlinear_plant_functions(plant_spec) if plant_spec is not None else multimodel_plant_functions(d)
    return campaign_job(d, loop_sources(d, funcs), scenarios_of(d.spec), modes, seed, d.spec.detector.settle,
                        plant_spec)


def test_the_mimo_compiled_loop_is_the_reference_loop(three_tank):
    """The engine's compiled loop (the MIMO C and the multimodel in CasADi C) against simulate_mimo, the
    Python reference, with the same noise: the same loop up to rounding, the same active and bits."""
    from mmdesign.campaign_engine import column, draw, run_one
    from mmdesign.reference_mimo import simulate_mimo

    job = _mc_job(three_tank, None)
    assert job.mimo and job.sources.sizes == (3, 2, 3)
    for si in (1, 3):  # the h1 and the h3 sensor's step
        sc = job.scenarios[si]
        rows, status = run_one(job, dataclasses.replace(draw(job, 0), noise_seed=sc.seed), si, "gated")
        tr = simulate_mimo(three_tank, sc, "gated")
        assert status == 0
        cols = job.sources.columns
        for name in ("y_true", "y_meas", "u", "f_hat"):
            ref = getattr(tr, name)
            assert np.max(np.abs(column(rows, cols, name) - ref)) <= 1e-9 * max(1.0, np.ptp(ref)), name
        assert np.array_equal(column(rows, cols, "active"), tr.active)
        assert np.array_equal(column(rows, cols, "detected"), tr.detected)


def test_mimo_run_figures_name_the_faulted_sensor_and_the_wrong_bits(three_tank):
    from mmdesign.campaign_engine import draw, metrics, run_one, settled_samples

    job = _mc_job(three_tank, None, modes=("gated",))
    dr = draw(job, 0)
    for si, sc in enumerate(job.scenarios):
        rows, status = run_one(job, dr, si, "gated")
        m = metrics(rows, status, sc, settled_samples(sc.reference_signal(), job.settle), job.centers, job.u_initial,
                    job.window, job.sources.columns, job.tracked, job.sigma)
        assert set(job.metrics) <= set(m) and "rms_after_y1" in job.metrics
        assert m["wrong_bits"] == 0 and m["false_alarm"] == 0, (sc.name, m)
        if sc.fault is not None:
            assert m["isolated"] == 1 and m["detected"] == 1 and m["detection_delay"] <= 10, (sc.name, m)
        else:
            assert math.isnan(m["isolated"]) and m["detected"] == 0


@pytest.mark.slow
def test_mimo_monte_carlo_on_dask_gives_the_in_process_rows_and_isolates_on_drawn_plants(tmp_path):
    """three_tank_plant.yaml over its declared uncertainty (+-5% on the outflow coefficients): the command
    on a local Dask cluster of 2 workers (127.0.0.1, in a subprocess bounded to 15 min) writes the rows of
    the in-process engine, bit for bit; on every drawn plant each sensor step is isolated to its bit
    within 10 samples and the leak sets none."""
    import csv
    import subprocess
    import sys

    from mmdesign.campaign_engine import execute
    from mmdesign.campaign_report import write_csv

    spec = load_spec(THREE_TANK_PLANT)
    out = tmp_path / "mc"
    res = subprocess.run([sys.executable, "-m", "mmdesign", "campaign", str(THREE_TANK_PLANT), "--runs", "6",
                          "--seed", "3", "--modes", "gated", "--workers", "2", "--chunk", "2", "--quiet",
                          "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    assert "RK4 1 step(s) per sample" in res.stdout  # the in-process job below takes the same step count
    job = _mc_job(design(spec), spec.plant, modes=("gated",))
    write_csv(tmp_path / "here.csv", job.columns, execute(job, 6))
    assert (tmp_path / "here.csv").read_text() == (out / "results.csv").read_text()
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 * len(spec.scenarios)
    for r in rows:
        if r["scenario"].startswith("fault_h"):
            assert r["isolated"] == "1" and float(r["detection_delay"]) <= 10, r
        else:
            assert r["wrong_bits"] == "0" and r["false_alarm"] == "0", r
