"""What a control engineer hit on a plant of their own (issue 13): each mistake gets its message,
and no command prints a traceback. The plant is tests/data/two_tanks.yaml, a two-tank spec
written for these tests (three partial models from a ZOH linearisation), not tuned with the tool."""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mmdesign import progress
from mmdesign.cli import build_parser
from mmdesign.errors import DesignError

from .conftest import ROOT, SPECS, run_cli, run_module, shipped_specs

DATA = Path(__file__).resolve().parent / "data"
TANKS = DATA / "two_tanks.yaml"
TANKS_PLANT = DATA / "two_tanks_plant.yaml"
LOCATED = re.compile(r"^[^:]+:\d+:\d+: ")
NO_WRITE = "/proc/1"  # an existing folder that nobody can write into, root included


_run = run_cli  # in this process; the entry point (python -m mmdesign) is tested by test_help_says_what_the_tool_does


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _one_line_error(res: subprocess.CompletedProcess, status: int) -> str:
    assert res.returncode == status, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    return lines[0]


def _mutate(tmp_path: Path, old: str, new: str, name: str = "spec.yaml", src: Path = TANKS) -> Path:
    text = src.read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


class _InitOnly:
    """The compiled controller started by ``<name>_init`` alone: the mode the firmware runs by default."""

    def __init__(self, lib) -> None:
        self.lib = lib

    def reset(self, ftc) -> None:
        self.lib.lib.init(self.lib.lib.state)

    def step(self, y_meas: float, y_ref: float):
        return self.lib.step(y_meas, y_ref)


@pytest.fixture(scope="module")
def tanks_design(tmp_path_factory):
    """The two-tank spec designed once from the CLI (its design.json is reused with --design)."""
    out = tmp_path_factory.mktemp("tanks")
    res = _run("design", TANKS, "--out", out)
    assert res.returncode == 0, res.stderr
    from mmdesign.design.artifact import load_design
    from mmdesign.spec import load_spec

    return out, load_design(out, load_spec(TANKS)), res.stdout


# ----------------------------------------------------------------- 1. the spec's compensation mode


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_gated_spec_simulated_from_the_cli_is_the_reference_gated_run_and_the_c_run_started_by_init(
        tmp_path, backend, gated_reactor):
    """reactor_identified.yaml is compensation: gated; the CLI runs its mode without being told, on the
    multimodel and on the nonlinear plant (where always-on also compensates the model error)."""
    from mmdesign.build import compiled_controller
    from mmdesign.reference import simulate, simulate_with

    d, plant = gated_reactor
    out = tmp_path / "run.csv"
    res = _run("simulate", SPECS / "reactor_identified.yaml", "--out", out, "--backend", backend,
               "--design", ROOT / "generated" / "reactor_identified", "--plant", SPECS / "reactor_identified.yaml")
    assert res.returncode == 0, res.stderr
    assert "compensation gated (the spec's)" in res.stdout
    cli = _read_csv(out)
    sc = d.spec.scenarios[0]
    py = simulate(d, sc, ftc="gated", plant=plant)
    c_init = simulate_with(_InitOnly(compiled_controller(d)), d, sc, ftc="gated", plant=plant)
    always = simulate(d, sc, ftc="always", plant=plant)
    span = d.spec.controller.u_max - d.spec.controller.u_min
    assert np.max(np.abs(cli["u"] - py.u)) <= 1e-9 * span
    assert np.max(np.abs(c_init.u - py.u)) <= 1e-9 * span
    assert np.array_equal(cli["detected"], py.detected) and np.any(py.detected)
    assert np.max(np.abs(always.u - py.u)) > 1e-3 * span  # the mode matters: always-on is another run


def test_on_the_untuned_tank_the_cli_default_is_gated_and_compensation_overrides_it(tmp_path, tanks_design):
    from mmdesign.reference import simulate

    folder, d, _ = tanks_design
    runs = {}
    for label, flags in {"default": [], "always": ["--compensation", "always"], "off": ["--compensation", "off"],
                         "no-ftc": ["--no-ftc"]}.items():
        out = tmp_path / f"{label}.csv"
        res = _run("simulate", TANKS, "--out", out, "--design", folder, *flags)
        assert res.returncode == 0, res.stderr
        runs[label] = _read_csv(out)
    sc = d.spec.scenarios[0]
    for label, mode in (("default", "gated"), ("always", "always"), ("off", "off"), ("no-ftc", "off")):
        assert np.array_equal(runs[label]["u"], simulate(d, sc, ftc=mode).u), label
    assert np.max(np.abs(runs["default"]["u"] - runs["off"]["u"])) > 0.1  # the detector engaged
    both = _run("simulate", TANKS, "--out", tmp_path / "x.csv", "--no-ftc", "--compensation", "gated")
    assert "not allowed with" in _one_line_error(both, 2)


def test_the_campaign_and_its_plots_compare_the_specs_own_mode_with_off(tanks_design):
    from mmdesign.campaign import compensated_mode

    _, d, _ = tanks_design
    assert compensated_mode(d) == "gated"
    assert compensated_mode(dataclasses.replace(d, spec=dataclasses.replace(d.spec, compensation="always"))) \
        == "always"


# ----------------------------------------------------------------- 2. a detector that can never fire


def test_design_refuses_a_gated_spec_whose_detector_cannot_see_its_own_faults(tmp_path):
    spec = _mutate(tmp_path, "noise_std: 0.05\n    seed: 1", "noise_std: 1.0\n    seed: 1")
    spec.write_text(spec.read_text().replace("magnitude: 2.0", "magnitude: 1.5").replace(
        "noise_std: 0.05, seeds: 2", "noise_std: 1.0, seeds: 2"))
    res = _run("design", spec, "--out", tmp_path / "out")
    assert res.returncode == 3 and "Traceback" not in res.stderr
    assert "never detects the fault" in res.stderr and "smallest detectable step about" in res.stderr
    assert "detector.noise_std" in res.stderr and "false_alarm_rate" in res.stderr and "--force" in res.stderr
    assert not (tmp_path / "out").exists()
    forced = _run("design", spec, "--out", tmp_path / "out", "--force")
    assert forced.returncode == 0, forced.stderr
    assert json.loads((tmp_path / "out" / "design.json").read_text())["detector"]["nu"] > 1.5


@pytest.mark.slow  # its fixtures design the gated reactor and the tank, calibrated over drawn plants and corners
def test_the_detector_of_the_shipped_gated_spec_and_of_the_tank_sees_their_faults(gated_reactor, tanks_design):
    from mmdesign.detectability import undetected

    d, plant = gated_reactor
    assert undetected(d, d.detector, plant) == []
    _, dt, _ = tanks_design
    assert undetected(dt, dt.detector) == []


# ----------------------------------------------------------------- 3. warnings of check


@pytest.mark.parametrize("old, new, says", [
    ("[200, 25.0]", "[200, 80.0]", "segment from k = 200: y_c = 80 is beyond the steady-state reach"),
    ("[600, 15.0]", "[600, -5.0]", "segment from k = 600: y_c = -5 is beyond the steady-state reach"),
    ("0.9449498925759299]]", "1.02]]", "partial model 2 'high' is unstable: eigenvalue 1.02"),
    ("    C: [[0.0, 1.0]]\n  - name: mid", "    C: [[1.0, 0.0]]\n  - name: mid",
     "partial model 0 'low' is unobservable: the mode at eigenvalue 0.8438"),
])
def test_check_warns_on_what_the_tool_can_tell_is_wrong(tmp_path, old, new, says):
    spec = _mutate(tmp_path, old, new)
    res = _run("check", spec)
    line = _one_line_error(res, 0)
    assert line.startswith(f"{spec}:") and LOCATED.match(line) and ": warning: " in line and says in line
    assert "1 warning(s)" in res.stdout
    if "reach" in says:
        assert "which is [0, 30.77]" in line  # the reachable range of u in [0, 70]
    strict = _run("check", spec, "--strict")
    err = _one_line_error(strict, 2)
    assert says in err and LOCATED.match(err) and "warning" not in err


def test_check_warns_on_a_decay_rate_above_the_bound_and_a_nominal_only_detector(tmp_path):
    """Two warnings a new user's specs needed: a decay rate design must refuse, and a gated detector
    calibrated on the nominal plant alone while plant.uncertainty declares a set (it false-alarmed on
    16 of 20 drawn plants in that user's campaign)."""
    from mmdesign.design.uimo import decay_bound
    from mmdesign.spec import load_spec

    bound = decay_bound(load_spec(TANKS).partial_models)
    fast = _mutate(tmp_path, "observer: {decay_rate: 0.05}", f"observer: {{decay_rate: {bound * 1.01:.6g}}}",
                   name="fast.yaml")
    line = _one_line_error(_run("check", fast), 0)
    assert LOCATED.match(line) and f"is above the bound (1 - rho^2)/2 = {bound:.6g}" in line, line
    assert _run("check", fast, "--strict").returncode == 2
    assert _run("design", fast).returncode == 3  # what the warning says design does
    nominal = _mutate(tmp_path, "parameters: {A_t: 154.0, a_1: 0.5, a_2: 0.4, g: 981.0}",
                      "parameters: {A_t: 154.0, a_1: 0.5, a_2: 0.4, g: 981.0}\n  uncertainty: {a_1: [0.45, 0.55]}",
                      name="nominal.yaml", src=TANKS_PLANT)
    assert _run("check", nominal, "--strict").returncode == 0  # default: 16 drawn calibration plants
    nominal.write_text(nominal.read_text().replace("seeds: 2}", "seeds: 2, plants: 0}"))
    line = _one_line_error(_run("check", nominal), 0)
    assert LOCATED.match(line) and "detector.plants: is 0: the gated detector is calibrated on the nominal" in line


def test_check_is_silent_on_the_shipped_specs_and_the_tank():
    for spec in sorted(SPECS.glob("*.yaml")) + [TANKS, TANKS_PLANT]:
        res = _run("check", spec, "--strict")
        assert res.returncode == 0 and res.stderr == "", (spec, res.stderr)


def test_messages_name_a_partial_model_by_its_name(tmp_path):
    from mmdesign.design.uimo import bound_explanation
    from mmdesign.model import build_multimodel
    from mmdesign.spec import load_spec

    spec = load_spec(_mutate(tmp_path, "0.9449498925759299]]", "1.02]]"))
    assert "partial model 2 'high' has a pole of modulus 1.02" in bound_explanation(build_multimodel(spec))
    stuck = _mutate(tmp_path, "    B: [[0.02851593913004857], [0.003732488054740518]]",
                    "    B: [[0.0], [0.0]]", "zero_gain.yaml")
    assert "partial_models[0]: partial model 0 'low': the augmented pair" in _one_line_error(_run("check", stuck), 2)


# ----------------------------------------------------------------- 4. paths, before any work

BAD_PATHS = {
    "file where a folder is expected": ("file", "{file}"),
    "missing parent folder": ("missing", "{tmp}/no/such/folder/x"),
    "no write permission": ("readonly", NO_WRITE + "/x"),
    "a folder where a file is expected": ("folder", "{tmp}"),
}


def _cases(tmp_path: Path) -> list[tuple[str, list[str], str]]:
    """(verb, arguments, what is wrong) for every path argument of every verb."""
    file = tmp_path / "junk.csv"
    file.write_text("k,t,u,y\n")
    num, plant = str(SPECS / "numerical.yaml"), str(SPECS / "reactor_plant.yaml")
    missing = str(tmp_path / "no" / "such" / "x.csv")
    ro = NO_WRITE + "/x"
    cases = [
        ("check", [str(tmp_path / "none.yaml")], "No such file or directory"),
        ("check", [str(tmp_path)], "Is a directory"),
        ("schema", ["--out", str(tmp_path)], "is a folder, expected a file name"),
        ("schema", ["--out", str(file) + "/s.json"], "is a file, expected a folder"),
        ("schema", ["--out", ro], "cannot be written"),
        ("design", [num, "--out", str(file)], "is a file, expected a folder"),
        ("design", [num, "--out", str(tmp_path / "no" / "such" / "dir")], "does not exist"),
        ("design", [num, "--out", ro], "cannot be written"),
        ("simulate", [num, "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("simulate", [num, "--out", missing], "does not exist"),
        ("simulate", [num, "--out", ro], "cannot be written"),
        ("simulate", [num, "--out", str(tmp_path / "a.csv"), "--plot", missing], "does not exist"),
        ("simulate", [num, "--out", str(tmp_path / "a.csv"), "--plot", str(tmp_path / "p.jpgg")], "has no figure suffix"),
        ("simulate", [num, "--out", str(tmp_path / "a.csv"), "--plant", missing], "does not exist"),
        ("simulate", [num, "--out", str(tmp_path / "a.csv"), "--design", str(tmp_path / "nope")], "does not exist"),
        ("generate", [num, "--out", str(file)], "is a file, expected a folder"),
        ("generate", [num, "--out", ro], "cannot be written"),
        ("campaign", [num, "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("campaign", [num, "--out", str(tmp_path / "c.md"), "--plots", str(file)], "is a file, expected a folder"),
        ("campaign", [num, "--out", ro], "cannot be written"),
        ("campaign", [num, "--out", str(tmp_path / "c.md"), "--design", str(file)], "not a readable design.json"),
        ("verify", [num, "--plant", str(tmp_path)], "is a folder, expected a file"),
        ("verify", [num, "--design", missing], "does not exist"),
        ("verify", [num, "--junit", str(file) + "/r.xml"], "is a file, expected a folder"),
        ("verify", [num, "--junit", ro], "cannot be written"),
        ("identify", [plant, "--excite", "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("identify", [plant, "--excite", "--out", missing], "does not exist"),
        ("identify", [plant, "--data", missing, "--out", str(tmp_path / "n.yaml")], "does not exist"),
        ("identify", [plant, "--excite", "--out", str(tmp_path / "n.yaml"), "--plot", ro], "cannot be written"),
        ("identify", [plant, "--excite", "--out", str(tmp_path / "n.yaml"), "--plot", str(tmp_path / "f")],
         "has no figure suffix"),
        ("identify", [plant, "--excite", "--out", str(tmp_path / "n.yaml"), "--record", missing], "does not exist"),
        ("linearize", [plant, "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("linearize", [plant, "--out", ro], "cannot be written"),
        ("fmu", [num, "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("fmu", [num, "--out", missing], "does not exist"),
        ("fmu", [num, "--out", ro], "cannot be written"),
        ("report", [num, "--out", str(tmp_path)], "is a folder, expected a file name"),
        ("report", [num, "--out", ro], "cannot be written"),
        ("report", [num, "--out", str(tmp_path / "r.html"), "--firmware", missing], "does not exist"),
        ("report", [num, "--out", str(tmp_path / "r.html"), "--design", str(file)], "not a readable design.json"),
    ]
    return cases


def test_every_verb_refuses_bad_paths_in_one_line_before_any_work(tmp_path):
    verbs = set(build_parser()._subparsers._group_actions[0].choices)
    cases = _cases(tmp_path)
    assert verbs == {v for v, _, _ in cases}, "a verb without a bad-path case: add it here"
    before = sorted(p.name for p in tmp_path.iterdir())
    for verb, args, says in cases:
        res = _run(verb, *args)
        line = _one_line_error(res, 2)
        assert says in line, (verb, args, line)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, (verb, args)  # nothing half-written


def test_no_verb_writes_over_its_own_inputs_or_replaces_a_folder_it_did_not_write(tmp_path):
    """``simulate spec.yaml --out spec.yaml`` replaced the spec with a CSV (found by a new user), and
    ``generate spec.yaml --out .`` would replace the user's project folder whole."""
    spec = tmp_path / "plant.yaml"
    shutil.copy(SPECS / "numerical.yaml", spec)
    original = spec.read_bytes()
    for verb, args in (("simulate", [spec, "--out", spec]),
                       ("identify", [spec, "--excite", "--out", spec]),
                       ("report", [spec, "--out", spec])):
        line = _one_line_error(_run(verb, *args), 2)
        assert "is also an input of this command" in line, (verb, line)
    project = tmp_path / "project"
    project.mkdir()
    (project / "notes.txt").write_text("mine\n")
    line = _one_line_error(_run("generate", spec, "--out", project, "--no-verify"), 2)
    assert "files that mmdesign did not write" in line, line
    assert (project / "notes.txt").read_text() == "mine\n" and spec.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plant.yaml", "project"]  # nothing half-written
    gen = tmp_path / "gen"  # an earlier generated folder is replaced, as before
    for _ in range(2):
        res = _run("generate", spec, "--out", gen, "--no-verify")
        assert res.returncode == 0, res.stderr
    assert (gen / "design.json").is_file()


def test_the_plot_is_written_in_the_format_its_name_says(tmp_path):
    """--plot x.svg wrote PNG data under an .svg name (an outside review)."""
    for suffix, magic in ((".svg", b"<?xml"), (".png", b"\x89PNG"), (".pdf", b"%PDF")):
        plot = tmp_path / f"run{suffix}"
        res = _run("simulate", SPECS / "numerical.yaml", "--out", tmp_path / "a.csv", "--plot", plot,
                   "--compensation", "off")
        assert res.returncode == 0, res.stderr
        assert plot.read_bytes().startswith(magic), suffix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "run.pdf", "run.png", "run.svg"]


def test_design_out_on_an_existing_file_is_one_line_not_a_traceback(tmp_path):
    junk = tmp_path / "junk.csv"
    junk.write_text("x\n")
    line = _one_line_error(_run("design", SPECS / "numerical.yaml", "--out", junk), 2)
    assert line == f"mmdesign: --out: {junk} is a file, expected a folder"
    assert junk.read_text() == "x\n"


def test_a_bad_flag_is_one_line(tmp_path):
    line = _one_line_error(_run("simulate", SPECS / "numerical.yaml", "--out", tmp_path / "a.csv",
                                "--compensation", "sometimes"), 2)
    assert "invalid choice: 'sometimes'" in line and "usage:" in line


# ----------------------------------------------------------------- 5. --design, progress, CSV size


@pytest.mark.slow
def test_design_json_is_reused_by_simulate_verify_and_campaign_and_refused_for_another_spec(tmp_path, designs):
    from mmdesign.reference import simulate

    gen = ROOT / "generated" / "numerical"
    b = tmp_path / "b.csv"
    res = _run("simulate", SPECS / "numerical.yaml", "--out", b, "--design", gen / "design.json")
    assert res.returncode == 0, res.stderr
    assert np.array_equal(_read_csv(b)["u"], simulate(designs["numerical"], designs["numerical"].spec.scenarios[0]).u)
    assert _run("verify", SPECS / "numerical.yaml", "--design", gen).returncode == 0
    res = _run("campaign", SPECS / "numerical.yaml", "--out", tmp_path / "c.md", "--design", gen)
    assert res.returncode == 0, res.stderr
    for verb, extra in (("simulate", ["--out", tmp_path / "x.csv"]), ("verify", []),
                        ("campaign", ["--out", tmp_path / "x.md"])):
        line = _one_line_error(_run(verb, SPECS / "reactor.yaml", *extra, "--design", gen), 2)
        assert "was designed from a spec with SHA-256" in line and "run mmdesign design" in line
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.md").exists()
    edited = _mutate(tmp_path, "seed: 0", "seed: 5", src=SPECS / "numerical.yaml")  # one byte changes the hash
    assert "SHA-256" in _one_line_error(_run("verify", edited, "--design", gen), 2)
    twice = _run("campaign", SPECS / "numerical.yaml", SPECS / "reactor.yaml", "--out", tmp_path / "x.md",
                 "--design", gen)
    assert "once per spec" not in twice.stderr and "one --design per spec" in _one_line_error(twice, 2)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_shows_on_a_terminal_only_and_quiet_silences_it():
    def run(stream, quiet: bool) -> str:
        progress.configure(quiet=quiet, stream=stream, delay=0.0)
        try:
            assert list(progress.iterate(range(5), "simulate demo")) == list(range(5))
        finally:
            progress.configure(quiet=True)
        return stream.getvalue()

    assert "simulate demo" in run(_Terminal(), quiet=False)
    assert run(_Terminal(), quiet=True) == ""
    assert run(io.StringIO(), quiet=False) == ""  # a pipe or a log file: nothing


def test_a_counter_bar_follows_out_of_order_completions_on_a_terminal_only():
    """The campaign's bar: chunks come back from the cluster in any order, each reporting runs done."""
    def run(stream, quiet: bool) -> str:
        progress.configure(quiet=quiet, stream=stream, delay=0.0)
        try:
            bar = progress.counter(10, "campaign", unit="run")
            for done in (3, 7, 10):
                bar.update(done, 10)
            bar.close()
        finally:
            progress.configure(quiet=True)
        return stream.getvalue()

    shown = run(_Terminal(), quiet=False)
    assert "campaign" in shown and "10/10" in shown
    assert run(_Terminal(), quiet=True) == "" and run(io.StringIO(), quiet=False) == ""


@pytest.mark.slow
def test_a_long_simulate_prints_the_csv_size_and_no_progress_into_a_pipe(tmp_path):
    spec = _mutate(tmp_path, "    steps: 1200\n", "    steps: 100001\n", src=SPECS / "numerical.yaml")
    res = _run("simulate", spec, "--out", tmp_path / "long.csv")
    assert res.returncode == 0, res.stderr
    assert re.search(r"100001 samples, \d+\.\d MB", res.stdout) and res.stderr == ""
    small = _run("simulate", SPECS / "numerical.yaml", "--out", tmp_path / "short.csv")
    assert "MB" not in small.stdout and "kB" not in small.stdout


# ----------------------------------------------------------------- 6. the default synthesis


def test_auto_runs_the_full_lmis_while_small_and_lmi_reduced_above_and_says_why(tanks_design):
    from bench.synth import synthetic_spec
    from mmdesign.design.artifact import summary
    from mmdesign.design.synthesis import AUTO_LMI_MAX_SIZE, choose_synthesis, lmi_size
    from mmdesign.model import build_multimodel

    big = build_multimodel(synthetic_spec(6, 4, synthesis="auto"))
    assert lmi_size(big) > AUTO_LMI_MAX_SIZE and choose_synthesis(big)[0] == "lmi_reduced"
    _, d, printed = tanks_design
    assert lmi_size(d.mm) == 9 * 49 and choose_synthesis(d.mm)[0] == "lmi"
    assert "synthesis: lmi, because auto: the full LMIs, size Nm^2 (n+1)^2 = 441 <= 441" in printed
    assert "synthesis: lmi, because read from" in summary(d)


SMALL = ("numerical", "reactor", "two_tanks")  # the others' LMIs take seconds each: slow


@pytest.mark.parametrize("path", [p if p.stem in SMALL else pytest.param(p, marks=pytest.mark.slow)
                                  for p in shipped_specs(siso=True) + [TANKS]], ids=lambda p: p.stem)
def test_the_default_synthesis_certifies_the_alpha_of_lmi_on_every_shipped_spec(path):
    """The SISO specs (the MIMO observer's synthesis has one path: tests/test_mimo.py)."""
    from mmdesign.design import design_observer
    from mmdesign.model import build_multimodel
    from mmdesign.spec import load_spec

    spec = load_spec(path)
    assert spec.observer.synthesis == "auto"
    mm = build_multimodel(spec)
    if spec.observer.harmonics:  # the UIMO's LMIs take no oscillators: forcing them is refused, not garbled
        with pytest.raises(DesignError, match="takes no observer.harmonics"):
            design_observer(mm, "lmi")
        return
    default, full = design_observer(mm), design_observer(mm, "lmi")
    assert abs(default.alpha - full.alpha) <= 1e-6


# ----------------------------------------------------------------- 7. solver output captured


def test_linearize_captures_the_casadi_warning_and_quotes_it_on_failure(tmp_path):
    res = _run("linearize", TANKS_PLANT, "--out", tmp_path / "lin.yaml")
    assert res.returncode == 3 and "Traceback" not in res.stderr
    assert not res.stderr.startswith("CasADi") and res.stdout == ""
    assert "solver output (--verbose shows it all): CasADi" in res.stderr and "Inf detected" in res.stderr
    assert sum("jac_g_x failed" in ln for ln in res.stderr.splitlines()) == 1
    loud = _run("linearize", TANKS_PLANT, "--out", tmp_path / "lin.yaml", "--verbose")
    assert loud.returncode == 3 and loud.stderr.startswith("CasADi") and "solver output (--verbose" not in loud.stderr
    assert not (tmp_path / "lin.yaml").exists()


def test_a_failed_identification_still_writes_the_plot_marked_failed(tmp_path):
    png, out = tmp_path / "fit.png", tmp_path / "new.yaml"
    res = _run("identify", TANKS_PLANT, "--excite", "--out", out, "--plot", png)
    assert res.returncode == 3 and "Traceback" not in res.stderr
    assert "identified model refused" in res.stderr and "Maximum_Iterations_Exceeded" in res.stderr
    assert f"wrote {png} (marked failed)" in res.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not out.exists()
    assert "EXIT" not in res.stdout and "Ipopt" not in res.stdout + res.stderr


# ----------------------------------------------------------------- 8. labels and help text


def test_state_panels_name_their_partial_model():
    from mmdesign.plots import state_labels
    from mmdesign.spec import load_spec

    labels = state_labels(load_spec(TANKS).partial_models)
    assert labels[0] == "partial model 0 'low', state 1 of 2" and labels[5] == "partial model 2 'high', state 2 of 2"
    assert state_labels(load_spec(SPECS / "numerical.yaml").partial_models)[2] == "partial model 1, state 1 of 3"


def test_help_says_what_the_tool_does():
    res = run_module("--help")
    assert res.returncode == 0 and "thin shell" not in res.stdout
    assert "fault-tolerant multimodel control" in res.stdout


def test_every_axis_carries_the_units_of_the_spec(tmp_path):
    import matplotlib.pyplot as plt

    from mmdesign import plots
    from mmdesign.spec import load_spec

    spec = load_spec(SPECS / "reactor.yaml")
    lab = plots.axis_labels(spec)
    assert (lab["y"], lab["u"], lab["f"], lab["k"]) == ("output y [K]", "input u [W]", "sensor fault f [K]",
                                                       "sample k, T = 120 s")
    assert plots.axis_labels(load_spec(SPECS / "numerical.yaml"))["y"] == "output y"  # no units: none invented
    seen: list[str] = []
    real = plt.Figure.savefig

    def record(fig, *args, **kw):
        seen.extend(a.get_ylabel() for a in fig.axes)
        seen.extend(a.get_title(loc="left") for a in fig.axes)
        return real(fig, *args, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plt.Figure, "savefig", record)
        from mmdesign.design.artifact import load_design
        from mmdesign.reference import simulate

        d = load_design(ROOT / "generated" / "reactor", spec)
        tr = simulate(d, spec.scenarios[0])
        plots.plot_run(tr, tr, tmp_path / "r.png", "reactor", d.mm.n, spec=spec, labels=("always", "off"))
    assert {"output y [K]", "input u [W]", "sensor fault f [K]"} <= set(seen)
    assert "$x_{4}$: partial model 2, state 1 of 1 (units of the model's state)" in seen


# ----------------------------------------------------------------- 9. the float margin


@pytest.mark.slow
def test_the_tank_float_build_keeps_a_wide_margin_where_the_range_rule_failed(tmp_path):
    """A 0.75 cm fault at a 30 cm level: the float f-hat error is about kappa u |y|, so judged against
    the fault's range it exceeded the tolerance (the can-fail twin); judged against the size of the
    output it is computed from, it stays far below (docs/firmware.md, "Each signal relative to its size")."""
    from mmdesign.build import compiled_controller
    from mmdesign.pipeline import design
    from mmdesign.reference import modes, simulate, simulate_with
    from mmdesign.spec import load_spec
    from mmdesign.verify import compare, tolerances, verify_design

    from .conftest import require_tool

    require_tool("gcc")
    higher = _mutate(tmp_path, "[200, 25.0]", "[200, 30.0]")
    spec = load_spec(_mutate(tmp_path, "magnitude: 2.0", "magnitude: 0.75", "small_fault.yaml", src=higher))
    d = design(spec)
    report = verify_design(d, precision="float")
    tol = report.runs[0].tolerance
    assert report.ok and max(report.worst().values()) <= 0.5 * tol
    lib = compiled_controller(d, "float")
    sc = spec.scenarios[0]
    by_range = [compare(simulate(d, sc, ftc=m), simulate_with(lib, d, sc, ftc=m), d, *tolerances(d, "float"))
                for m in modes(d)]
    assert not all(r.ok for r in by_range) and max(r.worst().relative for r in by_range) > tol


def test_the_identification_plot_carries_the_units_of_the_spec():
    """The fit figure's axes: y and u in the spec's units, time in hours when its unit is s, and
    k T without a unit when the spec gives none."""
    from types import SimpleNamespace

    from mmdesign.identify.report import fit_figure
    from mmdesign.spec import load_spec

    steps = 40
    record = SimpleNamespace(steps=steps, y=np.linspace(0.0, 1.0, steps), u=np.ones(steps))
    ident = SimpleNamespace(record=record, y_model=np.linspace(0.0, 0.9, steps), centers=(0.5,), n_train=20,
                            figures={"nrmse_validation": 0.1})
    reactor = load_spec(SPECS / "reactor.yaml").units
    fig = fit_figure(ident, "fit", 120.0, reactor)
    labels = [a.get_ylabel() for a in fig.axes] + [fig.axes[-1].get_xlabel()]
    assert labels == ["output y [K]", "y - y_MM [K]", "input u [W] (centers dotted)", "time [h]"]
    assert fig.axes[-1].lines[0].get_xdata()[-1] == pytest.approx((steps - 1) * 120.0 / 3600.0)
    bare = fit_figure(ident, "fit", 2.0, load_spec(SPECS / "numerical.yaml").units)
    assert [a.get_ylabel() for a in bare.axes][0] == "output y" and bare.axes[-1].get_xlabel() == "time (k T, T = 2)"
