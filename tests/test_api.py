"""The public Python API (mmdesign/__init__.py, docs/api.md): a shell over the stages that gives their numbers."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import mmdesign
from mmdesign.cli import main

from .conftest import SPECS


@pytest.fixture(scope="module")
def numerical():
    spec = mmdesign.load_spec(SPECS / "numerical.yaml")
    return spec, mmdesign.design(spec)


def test_the_package_exports_the_documented_api():
    for name in ("load_spec", "design", "load_design", "simulate", "generate", "verify", "from_control",
                 "SpecError", "DesignError", "VerifyError"):
        assert name in mmdesign.__all__ and hasattr(mmdesign, name), name
    assert mmdesign.SpecError.exit_status == 2 and mmdesign.DesignError.exit_status == 3
    assert mmdesign.VerifyError.exit_status == 4


def test_a_mapping_reads_as_the_file_it_was_loaded_from(numerical):
    spec, _ = numerical
    again = mmdesign.load_spec(yaml.safe_load((SPECS / "numerical.yaml").read_text()))
    for f in ("name", "sampling_time", "activation", "F", "observer", "supervisor", "scenarios", "compensation"):
        assert repr(getattr(again, f)) == repr(getattr(spec, f)), f
    for a, b in zip(again.partial_models, spec.partial_models):
        assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B) and np.array_equal(a.C, b.C)
    assert again.source == "<dict>" and again.sha256 != spec.sha256


def test_a_spec_error_locates_its_first_problem_in_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((SPECS / "numerical.yaml").read_text().replace("  R: 1.0", "  R: -1.0"))
    line = next(i for i, t in enumerate(bad.read_text().splitlines(), 1) if "R: -1.0" in t)
    with pytest.raises(mmdesign.SpecError) as exc:
        mmdesign.load_spec(bad)
    e = exc.value
    assert (e.file, e.line, e.field) == (str(bad), line, "controller.R") and e.column == 6
    assert str(e).startswith(f"{bad}:{line}:6: controller.R: ")
    assert main(["check", str(bad)]) == 2


@pytest.mark.slow
def test_the_cli_maps_design_and_verify_errors_to_3_and_4(tmp_path, monkeypatch, capsys):
    """The typed exceptions of the API are what the CLI turns into its exit statuses; the
    verification failure is a real failing report (a deviation beyond the tolerance)."""
    import mmdesign.pipeline
    from mmdesign.verify import RunCheck, SignalCheck, VerifyReport

    tight = tmp_path / "tight.yaml"
    tight.write_text((SPECS / "numerical.yaml").read_text().replace("decay_rate: max", "decay_rate: 0.3"))
    with pytest.raises(mmdesign.DesignError):
        mmdesign.design(tight)
    assert main(["design", str(tight), "--out", str(tmp_path / "d")]) == 3

    def failing(d, lib, **kw):
        return VerifyReport(d.spec.name, [RunCheck("step_fault", True, [SignalCheck("u", 1e-3, 1.0),
                                                                          SignalCheck("xhat_0", 0.0, 1.0)], 0, 1e-9)])

    monkeypatch.setattr(mmdesign.pipeline, "verify_design", failing)
    with pytest.raises(mmdesign.VerifyError) as exc:
        mmdesign.generate(SPECS / "numerical.yaml", tmp_path / "g")
    assert exc.value.report is not None and not exc.value.report.ok
    assert main(["generate", str(SPECS / "numerical.yaml"), "--out", str(tmp_path / "g2")]) == 4
    assert "VERIFICATION FAILED" in capsys.readouterr().err
    assert not (tmp_path / "g").exists() and not (tmp_path / "g2").exists()


def test_a_saved_design_loads_back_equal_and_is_refused_for_another_spec(numerical, tmp_path):
    from mmdesign.design.artifact import design_json

    spec, d = numerical
    path = d.save(tmp_path / "design.json")
    back = mmdesign.load_design(path, SPECS / "numerical.yaml")
    assert isinstance(back, mmdesign.Design) and design_json(back) == path.read_text()
    assert np.array_equal(back.observer.Kbar, d.observer.Kbar) and back.observer.alpha == d.observer.alpha
    run, again = mmdesign.simulate(d, "ramp_fault"), mmdesign.simulate(back, "ramp_fault")
    assert np.array_equal(run.u, again.u)
    with pytest.raises(mmdesign.UsageError, match="designed from a spec with SHA-256"):
        mmdesign.load_design(path, SPECS / "reactor.yaml")
    # can fail: an edited observer gain is caught by the certificate
    rec = json.loads(path.read_text())
    rec["Kbar"][0][0] *= 1e6
    path.write_text(json.dumps(rec, indent=2, sort_keys=True) + "\n")
    with pytest.raises((mmdesign.UsageError, mmdesign.DesignError)):
        mmdesign.load_design(path, spec)


def test_simulate_runs_the_reference_or_the_c_with_the_spec_s_mode_by_default(numerical):
    spec, d = numerical
    run = mmdesign.simulate(d)
    assert run.meta["scenario"] == "step_fault" and run.meta["ftc"] == "always"
    c = mmdesign.simulate(d, spec.scenario("noisy_mismatch"), backend="c")
    py = mmdesign.simulate(d, "noisy_mismatch")
    assert c.meta["backend"] == "c" and np.max(np.abs(c.u - py.u)) < 1e-12 and np.array_equal(c.active, py.active)
    off = mmdesign.simulate(d, "step_fault", compensation="off")
    assert abs(off.y_true[-1] - 0.1) < 1e-6 and abs(run.y_true[-1] - 0.2) < 1e-9  # 0.1 sensor fault, ref 0.2
    with pytest.raises(ValueError, match="expected one of step_fault, noisy_mismatch, ramp_fault"):
        mmdesign.simulate(d, "nope")
    with pytest.raises(ValueError, match="'gated' needs compensation: gated"):
        mmdesign.simulate(d, compensation="gated")
    with pytest.raises(ValueError, match="backend"):
        mmdesign.simulate(d, backend="fortran")
    with pytest.raises(ValueError, match="no plant: section"):
        mmdesign.simulate(d, plant=SPECS / "numerical.yaml")


@pytest.mark.slow
def test_against_the_nonlinear_plant_the_api_equals_the_cli_run(gated_reactor, tmp_path):
    d, _ = gated_reactor
    run = mmdesign.simulate(d, "step_fault", plant=SPECS / "reactor_plant.yaml")  # the spec's mode, as the CLI
    out = tmp_path / "run.csv"
    args = ["simulate", str(SPECS / "reactor_identified.yaml"), "--scenario", run.meta["scenario"], "--out", str(out),
            "--plant", str(SPECS / "reactor_plant.yaml")]
    assert main(args) == 0
    import pandas as pd

    cli = pd.read_csv(out).set_index("k")
    df = run.to_dataframe()
    assert list(df.columns[1:]) == list(cli.columns)
    assert np.array_equal(df["u"].to_numpy(), cli["u"].to_numpy())  # the CSV writes repr: exact
    fig = run.plot()
    assert run.meta["plant_states"] and len(fig.axes) == 4 + d.mm.n + 1
    assert [a.get_ylabel() for a in fig.axes[:3]] == ["output y [K]", "input u [W]", "sensor fault f [K]"]  # units:


def test_plot_returns_a_figure_and_writes_nothing(numerical, tmp_path, monkeypatch):
    import matplotlib.figure
    import matplotlib.pyplot as plt

    _, d = numerical
    monkeypatch.chdir(tmp_path)
    open_before = plt.get_fignums()
    fig = mmdesign.simulate(d, "step_fault").plot()
    assert isinstance(fig, matplotlib.figure.Figure)
    assert fig.axes[0].get_title() == "numerical: step_fault" and fig.axes[-1].get_ylabel() == "active controller"
    assert fig.axes[0].get_ylabel() == "output y"  # numerical.yaml gives no units:
    assert list(tmp_path.iterdir()) == [] and plt.get_fignums() == open_before  # no file, no pyplot figure


def test_the_summary_is_the_cli_s_text_and_an_html_table(numerical, capsys, tmp_path):
    _, d = numerical
    assert main(["design", str(SPECS / "numerical.yaml"), "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert str(d.summary()) in printed
    html = d.summary()._repr_html_()
    assert html.count("<tr>") == 4 + d.mm.Nm and "controller 1" in html and "0.148224" in html


def test_indices_out_of_range_are_refused_with_the_count(numerical):
    spec, d = numerical
    with pytest.raises(IndexError, match="expected 0 to 1"):
        d.controller(2)
    with pytest.raises(IndexError, match="expected 0 to 1"):
        spec.partial_model(-1)


def test_a_dict_spec_saves_to_a_file_with_its_hash(numerical, tmp_path):
    spec = mmdesign.load_spec(yaml.safe_load((SPECS / "numerical.yaml").read_text()))
    path = spec.save(tmp_path / "copy.yaml")
    assert mmdesign.load_spec(path).sha256 == spec.sha256


@pytest.fixture(scope="module")
def three_tank():
    return mmdesign.design(SPECS / "three_tank.yaml")


def test_a_mimo_run_has_the_cli_s_table_and_a_figure_with_units(three_tank, tmp_path, capsys):
    import matplotlib.figure

    d = three_tank
    run = mmdesign.simulate(d, "fault_h1")
    assert isinstance(run, mmdesign.MimoTrajectory) and run.f_hat.shape == (600, 3)
    frame = run.to_dataframe()
    spec_path = str(SPECS / "three_tank.yaml")
    assert main(["simulate", spec_path, "--scenario", "fault_h1", "--out", str(tmp_path / "r.csv"),
                 "--plot", str(tmp_path / "r.svg")]) == 0
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert list(frame.columns) == ["t"] + header[1:] and frame.index.name == "k"
    assert np.allclose(frame["t"].to_numpy(), np.arange(600) * d.mm.T)
    assert (tmp_path / "r.svg").read_text().lstrip().startswith("<?xml")  # the suffix picks the format
    assert f"wrote {tmp_path / 'r.svg'}" in capsys.readouterr().out
    fig = run.plot(mmdesign.simulate(d, "fault_h1", compensation="off"))
    assert isinstance(fig, matplotlib.figure.Figure)
    p = d.spec.outputs
    assert len(fig.axes) == p + 4  # every output, u, the faults, the active controller, the detected bits
    assert [a.get_ylabel() for a in fig.axes[:p]] == [f"output y_{j} [cm]" for j in range(p)]
    assert fig.axes[p].get_ylabel() == "input u [ml/s]" and fig.axes[-1].get_xlabel() == "sample k, T = 5 s"
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("compensation gated" in x for x in labels) and any("compensation off" in x for x in labels)
