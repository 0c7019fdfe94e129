"""The MIMO campaign and the MIMO design report (issue 19): docs/campaign_mimo.md, generated/three_tank/report.html."""
from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from mmdesign.campaign_mimo import run_mimo_campaign, sensor_cases
from mmdesign.cli import main
from mmdesign.pipeline import design
from mmdesign.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
THREE_TANK = ROOT / "specs" / "mimo" / "three_tank.yaml"
THREE_TANK_PLANT = ROOT / "specs" / "mimo" / "three_tank_plant.yaml"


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
    assert "--out docs/campaign_mimo.md --plots docs/campaign/mimo" in make
    text = (ROOT / "docs" / "campaign_mimo.md").read_text()
    for name in ("three_tank", "three_tank_plant", "reactor2_plant"):
        assert f"## {name}: off / always / gated compensation" in text
    for img in re.findall(r"\]\((campaign/mimo/[^)]+\.png)\)", text):
        assert (ROOT / "docs" / img).is_file(), img
    assert "campaign_mimo" not in (ROOT / "docs" / "campaign.md").read_text()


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
