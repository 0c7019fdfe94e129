"""The command line: verbs, artifacts, exit statuses, and outputs that survive failures."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mmdesign.cli import main

from .conftest import SPECS

COLUMNS = ["k", "y_ref", "y_meas", "y_true", "u", "f", "f_hat", "active"]


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mmdesign", *args], capture_output=True, text=True, cwd=cwd)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.slow
def test_design_writes_design_json_and_prints_a_summary(tmp_path):
    res = _run("design", str(SPECS / "reactor.yaml"), "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    assert "alpha = 0.009" in res.stdout and "certificate" in res.stdout and "poles" in res.stdout
    rec = json.loads((tmp_path / "out" / "design.json").read_text())
    assert rec["alpha"] == 0.009 and len(rec["K"]) == 3


@pytest.mark.slow
def test_infeasible_design_exits_3_with_what_to_change(tmp_path):
    spec = tmp_path / "n.yaml"
    spec.write_text((SPECS / "numerical.yaml").read_text().replace("decay_rate: max", "decay_rate: 0.3"))
    res = _run("design", str(spec), "--out", str(tmp_path / "out"))
    assert res.returncode == 3
    assert "largest certified decay rate is 0.148" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["python", "c"])
def test_simulate_writes_the_csv_columns_and_a_plot(tmp_path, backend):
    out, png = tmp_path / "run.csv", tmp_path / "run.png"
    res = _run("simulate", str(SPECS / "numerical.yaml"), "--scenario", "step_fault", "--out", str(out),
               "--plot", str(png), "--backend", backend)
    assert res.returncode == 0, res.stderr
    data = _read_csv(out)
    assert list(data)[:8] == COLUMNS and len(data["k"]) == 1200
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(np.unique(data["active"])) <= {0.0, 1.0}


@pytest.mark.slow
def test_c_and_python_backends_agree_through_the_cli(tmp_path):
    for backend in ("python", "c"):
        assert _run("simulate", str(SPECS / "reactor.yaml"), "--no-ftc", "--out", str(tmp_path / f"{backend}.csv"),
                    "--backend", backend).returncode == 0
    a, b = _read_csv(tmp_path / "python.csv"), _read_csv(tmp_path / "c.csv")
    assert np.max(np.abs(a["u"] - b["u"])) <= 1e-9 * np.ptp(a["u"])
    assert np.array_equal(a["active"], b["active"])


@pytest.mark.slow
def test_unknown_scenario_is_an_argument_error(tmp_path):
    res = _run("simulate", str(SPECS / "numerical.yaml"), "--scenario", "nope", "--out", str(tmp_path / "x.csv"))
    assert res.returncode == 2 and "step_fault" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.slow
def test_generate_and_verify_through_the_cli(tmp_path):
    res = _run("generate", str(SPECS / "numerical.yaml"), "--out", str(tmp_path / "gen"))
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (tmp_path / "gen").iterdir()) == [
        "README.md", "design.json", "modelDescription.xml", "numerical.c", "numerical.h", "numerical_fmi2.c",
        "report.html"]
    assert main(["verify", str(SPECS / "numerical.yaml")]) == 0


@pytest.mark.slow
def test_verify_exit_status_4_on_mismatch(monkeypatch, designs):
    import importlib

    verify = importlib.import_module("mmdesign.verify")  # the module: mmdesign.verify is the API's function

    real = verify.simulate_with

    def broken(controller, *a, **kw):
        run = real(controller, *a, **kw)
        if kw.get("backend", "c") == "c":  # the compiled C only (not the sensitivity probes' Python runs)
            run.u = run.u + 1e-6  # a C controller that is off by 1e-6
        return run

    monkeypatch.setattr(verify, "simulate_with", broken)
    assert main(["verify", str(SPECS / "numerical.yaml")]) == 4


@pytest.mark.slow
def test_failed_generate_leaves_previous_output_intact(tmp_path):
    out = tmp_path / "gen"
    assert _run("generate", str(SPECS / "numerical.yaml"), "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = tmp_path / "bad.yaml"
    bad.write_text((SPECS / "numerical.yaml").read_text().replace("decay_rate: max", "decay_rate: 0.3"))
    assert _run("generate", str(bad), "--out", str(out)).returncode == 3
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.slow
def test_killed_generate_leaves_previous_output_intact(tmp_path):
    out = tmp_path / "gen"
    assert _run("generate", str(SPECS / "reactor.yaml"), "--out", str(out)).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for delay in (0.3, 1.0, 2.0):  # kill at several points: import, design, compile/verify
        proc = subprocess.Popen([sys.executable, "-m", "mmdesign", "generate", str(SPECS / "numerical.yaml"),
                                 "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
