"""The Monte Carlo campaign engine: the compiled closed loop is the reference loop, draws are
reproducible whatever the chunking, the step count is checked against CVODES, the figures are right,
and the command writes what the issue fixes."""
from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from mmdesign.campaign_engine import METRICS, Job, check_substeps, draw, execute, metrics, run_one
from mmdesign.campaign_loop import COLUMNS, loop_sources, multimodel_plant_functions, nonlinear_plant_functions
from mmdesign.plant import IntegratorSpec, NonlinearPlant
from mmdesign.switching import settled_mask
from mmdesign.reference import simulate
from mmdesign.spec import FaultSignal, Scenario
from mmdesign.uncertainty import with_parameters

from .conftest import SPECS, run_cli

COLUMNS_FIXED = ["run", "scenario", "mode", "seed"]
FIGURES = ["rms", "rms_settled", "peak", "detected", "detection_delay", "false_alarm", "f_hat_rms", "switches",
           "saturated_share", "dominant_share", "rms_after"]


@pytest.fixture(scope="module")
def reactor_job(gated_reactor):
    d, _ = gated_reactor
    spec = d.spec
    src = loop_sources(d, nonlinear_plant_functions(spec.plant))
    return Job(src, tuple(spec.campaign.scenarios), ("off", "always", "gated"), 11, spec.sampling_time, 1,
               spec.campaign.settle if spec.campaign.settle is not None else spec.detector.settle, spec.plant,
               tuple(spec.plant.x0), centers=tuple(d.mm.centers), u_initial=spec.controller.u_initial,
               window=spec.campaign.window)  # as the command makes it


def _text(rows):
    """Rows as their exact text (NaN equals NaN), for bit-for-bit comparisons."""
    return [tuple(repr(v) for v in r) for r in rows]


@pytest.mark.slow
def test_compiled_loop_is_the_reference_loop_on_a_drawn_plant(gated_reactor, reactor_job):
    """The generated C with the CasADi RK4 plant against reference.simulate with CasADi's own rk
    integrator on the same drawn plant: the same loop up to rounding. The detector arms on evidence
    (the measurement's settling): the compiled loop runs the same detector as the reference."""
    d, _ = gated_reactor
    assert d.detector.arming == "evidence"
    job = dataclasses.replace(reactor_job, substeps=2)
    dr = draw(job, 4)
    assert dr.values and set(dr.values) == {"hA_i0", "A_o", "Qr_ref"}
    for si in (1, 4):  # a sensor step, and the input disturbance
        sc = job.scenarios[si]
        rows, status = run_one(job, dr, si, "gated")
        assert status == 0
        plant = dataclasses.replace(with_parameters(d.spec.plant, dr.values), integrator=IntegratorSpec("rk", steps=2))
        noise = sc.noise_std * np.random.default_rng(dr.noise_seed).standard_normal(sc.steps)
        tr = _simulate_with_noise(d, sc, noise, plant)
        c = {n: j for j, n in enumerate(COLUMNS)}
        for name in ("y_true", "u", "f_hat", "y_meas"):
            ref = getattr(tr, name)
            assert np.max(np.abs(rows[:, c[name]] - ref)) <= 1e-9 * max(1.0, np.ptp(ref)), name
        assert np.array_equal(rows[:, c["active"]], tr.active) and np.array_equal(rows[:, c["detected"]], tr.detected)


def _simulate_with_noise(d, sc, noise, plant_spec):
    """reference.simulate with a given noise sequence (its own comes from the scenario's seed)."""

    class Fixed(Scenario):
        def noise_signal(self):  # noqa: D102
            return noise

    fixed = Fixed(**{f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)})
    return simulate(d, fixed, ftc="gated", plant=NonlinearPlant(plant_spec, d.spec.sampling_time))


def test_multimodel_loop_is_the_reference_loop(designs, specs):
    d = designs["numerical"]
    src = loop_sources(d, multimodel_plant_functions(d))
    sc = specs["numerical"].scenarios[0]
    job = Job(src, (sc,), ("always",), 0, d.spec.sampling_time, 1, 10, None, None)
    dr = draw(job, 0)
    rows, status = run_one(job, dataclasses.replace(dr, noise_seed=sc.seed), 0, "always")
    tr = simulate(d, sc, ftc="always")
    assert status == 0
    assert np.max(np.abs(rows[:, COLUMNS.index("u")] - tr.u)) <= 1e-9 * max(1.0, np.ptp(tr.u))


@pytest.mark.slow
def test_rows_depend_on_the_seed_and_run_only(reactor_job):
    job = dataclasses.replace(reactor_job, scenarios=reactor_job.scenarios[:2], modes=("gated",))
    whole = execute(job, 5, chunk=5)
    pieces = execute(job, 5, chunk=2)
    assert _text(whole) == _text(pieces)
    assert [r[0] for r in whole] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    again = execute(dataclasses.replace(job, seed=12), 2, chunk=1)
    assert again[0][3] != whole[0][3]
    # each run draws its own plant inside the declared ranges
    draws = [draw(job, i).values for i in range(50)]
    for name, dist in job.plant.uncertainty:
        v = np.array([x[name] for x in draws])
        assert dist.bounds[0] <= v.min() and v.max() <= dist.bounds[1] and v.std() > 0


@pytest.mark.slow
def test_rk_step_count_is_checked_against_cvodes(reactor_job):
    M, err = check_substeps(reactor_job, 1e-6)
    assert M >= 1 and err <= 1e-6
    with pytest.raises(ValueError, match="above the tolerance"):
        check_substeps(dataclasses.replace(reactor_job, plant=reactor_job.plant), 1e-300)


def test_figures_of_a_known_run():
    steps = 40
    sc = Scenario("s", steps, ((0, 1.0), (10, 2.0)), FaultSignal("step", 20, 1.0), 0.0, 0, None)
    rows = np.zeros((steps, len(COLUMNS)))
    c = {n: j for j, n in enumerate(COLUMNS)}
    rows[:, c["y_ref"]] = sc.reference_signal()
    rows[:, c["y_true"]] = sc.reference_signal() + 0.5
    rows[:, c["f"]] = sc.fault_signal()
    rows[:, c["f_hat"]] = sc.fault_signal()
    rows[[5, 6, 25, 26, 27, 33], c["detected"]] = 1  # an onset before the fault, two after it
    rows[[3, 4, 30], c["active"]] = 1  # four switches
    rows[[1, 2], c["status"]] = 2  # saturated
    mask = settled_mask(rows[:, c["y_ref"]], 5)
    assert mask.sum() == 5 + 25  # k in [5, 10) and [15, 40)
    m = metrics(rows, 0, sc, mask)
    assert list(m) == FIGURES and list(METRICS) == FIGURES
    assert m["rms"] == pytest.approx(0.5) and m["rms_settled"] == pytest.approx(0.5) and m["peak"] == 0.5
    assert m["detected"] == 1 and m["detection_delay"] == 5 and m["false_alarm"] == 1
    assert m["f_hat_rms"] == 0 and m["switches"] == 4 and m["saturated_share"] == pytest.approx(2 / steps)
    assert m["rms_after"] == pytest.approx(0.5)  # from the fault's start to the end
    rows[20:25, c["y_true"]] += 1.5  # 2 K off for the 5 samples after the fault, 0.5 K later
    assert metrics(rows, 0, sc, mask, window=5)["rms_after"] == pytest.approx(2.0)
    assert metrics(rows, 0, sc, mask, window=10)["rms_after"] == pytest.approx(math.sqrt((5 * 4 + 5 * 0.25) / 10))
    assert math.isnan(m["dominant_share"])  # no activation centers given
    rows[:, c["u"]] = 1.0  # u(k-1) = u_initial = 1 for every k: model 0 (center 0) dominates throughout
    m = metrics(rows, 0, sc, mask, centers=(0.0, 5.0), u_initial=1.0)
    assert m["dominant_share"] == pytest.approx(1 - 1 / 30)  # of the 30 settled samples, k = 30 is on 1
    rows[12:, c["u"]] = 4.0  # from k = 13 on, model 1 dominates; controller 1 is applied at k = 30 only
    m = metrics(rows, 0, sc, mask, centers=(0.0, 5.0), u_initial=1.0)
    assert m["dominant_share"] == pytest.approx(6 / 30)  # k = 5..9 (on 0, dominant 0) and k = 30 (on 1)
    clean = dataclasses.replace(sc, fault=None)
    m = metrics(rows, 0, clean, mask)
    assert math.isnan(m["detection_delay"]) and m["false_alarm"] == 3 and math.isnan(m["rms_after"])
    disturbed = dataclasses.replace(clean, disturbance=FaultSignal("step", 30, -1.0))
    assert metrics(rows, 0, disturbed, mask)["rms_after"] == pytest.approx(0.5)  # from the disturbance's start
    m = metrics(rows, 7, sc, mask)  # a diverged run
    assert math.isnan(m["rms"]) and math.isnan(m["peak"]) and math.isnan(m["rms_after"])


def _run_cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "mmdesign", "campaign", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def cli_campaign(tmp_path_factory):
    """One in-process `mmdesign campaign --runs` of the reactor (its design done once), for the tests
    of its outputs and for the comparison with a run through a Dask scheduler."""
    out = tmp_path_factory.mktemp("campaign") / "local"
    res = _run_cli(SPECS / "reactor_identified.yaml", *CLI_ARGS, "--out", out)
    assert res.returncode == 0, res.stderr
    return out


CLI_ARGS = ("--runs", 4, "--seed", 9, "--modes", "off", "gated")


@pytest.mark.slow
def test_campaign_command_writes_results_summary_and_figures(cli_campaign, reactor_job):
    out = cli_campaign
    with open(out / "results.csv") as fh:
        table = list(csv.reader(fh))
    assert table[0] == COLUMNS_FIXED + ["hA_i0", "A_o", "Qr_ref"] + FIGURES
    assert len(table) == 1 + 4 * len(reactor_job.scenarios) * 2
    shares = [float(r[table[0].index("dominant_share")]) for r in table[1:]]
    assert all(0.0 <= v <= 1.0 for v in shares) and max(shares) > 0.5  # every run has settled samples
    assert [r[:3] for r in table[1:4]] == [["0", "no_fault", "off"], ["0", "no_fault", "gated"],
                                           ["0", "sensor_step", "off"]]
    summary = (out / "summary.md").read_text()
    assert "Probability of meeting the tolerances" in summary and "| sensor_step | gated |" in summary
    assert "| hA_i0 | uniform on [24, 36] |" in summary and "within" in summary
    # gated against off on the same runs: one row per scenario, the paired differences from results.csv
    assert "## Gated against off, run by run" in summary
    i = {n: j for j, n in enumerate(table[0])}
    step = {r[2]: r for r in table[1:] if r[0] == "0" and r[1] == "sensor_step"}
    paired = [ln for ln in summary.splitlines() if ln.startswith("| sensor_step | 4 |")]
    assert len(paired) == 1
    runs = {m: [float(r[i["rms_after"]]) for r in table[1:] if r[1] == "sensor_step" and r[2] == m]
            for m in ("off", "gated")}
    worst = max(g - o for g, o in zip(runs["gated"], runs["off"]))
    assert paired[0].rstrip(" |").endswith(f"/ {worst:+.3f}") and float(step["gated"][i["rms_after"]]) < \
        float(step["off"][i["rms_after"]])
    for png in ("hist_rms_settled.png", "hist_peak.png", "hist_detection_delay.png", "worst_run.png"):
        assert (out / png).stat().st_size > 10_000
    # the rows are the engine's: the same job in this process, gated only, gives the gated rows
    span = max(abs(v) for sc in reactor_job.scenarios for _, v in sc.reference)
    M, _ = check_substeps(reactor_job, 1e-6 * span)  # as the command chooses it
    job = dataclasses.replace(reactor_job, seed=9, modes=("gated",), substeps=M)
    rows = execute(job, 4)
    text = [[str(v) if isinstance(v, (int, str)) else repr(v) for v in r] for r in rows]
    assert text == [r for r in table[1:] if r[2] == "gated"]


@pytest.mark.parametrize("args,message", [
    (["--runs", "0"], "--runs: 0 is not a number of runs"),
    (["--runs", "2", "--modes", "sometimes"], "--modes: 'sometimes' is not a mode"),
    (["--runs", "2", "--workers", "0"], "--workers: 0"),
    (["--runs", "2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "give one"),
])
def test_bad_campaign_arguments_are_one_line(tmp_path, args, message):
    res = run_cli("campaign", SPECS / "numerical.yaml", *args, "--out", tmp_path / "x")
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "x").exists()


def test_a_campaign_out_named_like_a_file_is_refused(tmp_path):
    """--runs writes a folder: --out x.csv made a folder named x.csv (an outside review)."""
    for name in ("x.csv", "x.md", "x.json"):
        res = run_cli("campaign", SPECS / "numerical.yaml", "--runs", "2", "--out", tmp_path / name)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and "expected --out DIR" in lines[0], res.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_scenario_report_out_without_md_is_refused(tmp_path):
    """Without --runs the report is one Markdown file: --out camp (a new user's folder-like name) wrote a
    file named camp without an extension (a fresh-eyes MIMO review); now one line, exit 2, nothing written."""
    for name in ("camp", "camp.csv"):
        res = run_cli("campaign", SPECS / "numerical.yaml", "--out", tmp_path / name)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and "expected --out FILE.md" in lines[0], res.stderr
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- Dask


def test_the_local_cluster_keeps_quiet_when_the_dashboard_port_is_taken(tmp_path):
    """Every `campaign --workers N` printed Dask's "Port 8787 is already in use" (with a source path)
    while another cluster ran: the local cluster runs no dashboard and its HTTP routes take a free port."""
    import socket

    with socket.socket() as busy:
        busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            busy.bind(("127.0.0.1", 8787))
        except OSError:
            pass  # already taken by someone else: the case under test all the same
        else:
            busy.listen()
        res = run_cli("campaign", SPECS / "numerical.yaml", "--runs", "2", "--workers", "1", "--quiet",
                      "--modes", "off", "--out", tmp_path / "c")
    assert res.returncode == 0, res.stderr
    assert "8787" not in res.stderr and "UserWarning" not in res.stderr, res.stderr


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli() -> list[str]:
    from pathlib import Path
    import shutil

    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else ([shutil.which("dask")] if shutil.which("dask") else
                                            [sys.executable, "-m", "dask"])


@pytest.fixture
def dask_cluster(tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1 (no nanny: a killed worker stays
    dead), always stopped at the end."""
    import os
    import signal

    from dask.distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "w")
    procs = [subprocess.Popen([*_dask_cli(), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen([*_dask_cli(), "worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                                           "--no-nanny", "--no-dashboard", "--name", f"w{i}", "--death-timeout", "120"],
                                          stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=180)
        yield addr, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=20)
        log.close()


@pytest.mark.slow
def test_campaign_through_a_scheduler_gives_the_in_process_rows(tmp_path, dask_cluster, cli_campaign):
    addr, _ = dask_cluster
    remote = _run_cli(SPECS / "reactor_identified.yaml", *CLI_ARGS, "--scheduler", addr, "--chunk", 1,
                      "--out", tmp_path / "remote")
    assert remote.returncode == 0, remote.stderr
    a = (cli_campaign / "results.csv").read_bytes()
    assert a == (tmp_path / "remote" / "results.csv").read_bytes()
    assert a.count(b"\n") == 1 + 4 * 6 * 2  # 4 runs x 6 scenarios x 2 modes


@pytest.mark.slow
def test_a_worker_killed_mid_campaign_loses_and_duplicates_no_row(dask_cluster, reactor_job):
    import signal

    from dask.distributed import Client

    addr, workers = dask_cluster
    job = dataclasses.replace(reactor_job, modes=("off", "gated"))
    runs = 24
    expected = execute(job, runs, chunk=runs)
    killed = []

    def kill_one(done, total):
        if not killed:
            workers[1].send_signal(signal.SIGKILL)
            workers[1].wait(timeout=30)
            killed.append(done)

    rows = execute(job, runs, chunk=2, scheduler=addr, progress=kill_one)
    assert killed and killed[0] < runs  # killed while chunks were still out
    with Client(addr, timeout="30s") as c:
        assert len(c.scheduler_info()["workers"]) == 1
    keys = [(r[0], r[1], r[2]) for r in rows]
    assert len(keys) == len(set(keys)) == runs * len(job.scenarios) * len(job.modes)
    assert _text(rows) == _text(expected)


def test_shipped_studies_are_in_the_campaign_report():
    """docs/campaign.md carries the reactor study over its declared uncertainty and a tank study whose
    text has no reactor word; their results.csv have the columns of the issue."""
    from mmdesign.campaign_report import STUDIES_HEADING

    from .conftest import ROOT

    doc = (ROOT / "docs" / "campaign.md").read_text()
    studies = doc.split("\n" + STUDIES_HEADING)[1]
    reactor, tank = studies.split("### Campaign: tank")
    assert "### Campaign: reactor_identified" in reactor and "| hA_i0 | uniform on [24, 36] |" in reactor
    for word in ("reactor", "heat", "jacket", "temperature"):
        assert word not in tank.lower(), word
    assert "(K)" not in tank and "(m)" in tank
    for name, params in (("reactor_identified", ["hA_i0", "A_o", "Qr_ref"]), ("tank", ["A_0", "R_out"])):
        with open(ROOT / "docs" / "campaign" / f"{name}_mc" / "results.csv") as fh:
            header = next(csv.reader(fh))
        assert header == COLUMNS_FIXED + params + FIGURES
