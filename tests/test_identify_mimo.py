"""MIMO identification (issue 19): output error with B n_i x m and C p x n_i, the SISO fit's code with
m = p = 1 as its special case; a known 2 x 2 linear plant recovered from a CSV, the record's CSV shape,
and the three-tank identified from its plant section (slow)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mmdesign.identify.fit import _matrices, _theta_from_model, fit
from mmdesign.identify.record import Record, read_record, record_columns, write_record
from mmdesign.identify.settings import IdentificationSpec
from mmdesign.model_mimo import simulate_multimodel_mimo

from .conftest import ROOT, run_cli

SPECS = ROOT / "specs"
NOISE = 0.002

# A linear 2 x 2 plant of order 2 (one partial model: the activation is 1), its spec complete so that
# identify can write it. Line numbers: 4-6 the model.
LINEAR = """\
name: lin2
sampling_time: 1.0
partial_models:
  - A: [[0.8, 0.1], [-0.05, 0.6]]
    B: [[1.0, 0.2], [0.1, 0.8]]
    C: [[1.0, 0.0], [0.3, 1.0]]
activation: {variable: u, centers: [[0, 0]], sigma: [1, 1]}
fault: {F: [[1, 0], [0, 1]]}
observer: {decay_rate: 0.1}
controller:
  Q: {state: 1.0, integral: 0.1}
  R: [1.0, 1.0]
  u_min: -2
  u_max: 2
  u_initial: 0
supervisor: {hysteresis: 0.1}
scenarios:
  - name: run
    steps: 200
    reference: [[0, [0.0, 0.0]], [50, [0.5, 0.3], 10]]
    fault: {shape: step, start: 120, magnitude: [0.1, -0.05]}
"""
A_TRUE = np.array([[0.8, 0.1], [-0.05, 0.6]])
B_TRUE = np.array([[1.0, 0.2], [0.1, 0.8]])
C_TRUE = np.array([[1.0, 0.0], [0.3, 1.0]])


def _markov(A: np.ndarray, B: np.ndarray, C: np.ndarray, n: int = 30) -> np.ndarray:
    """The impulse response C A^k B, k < n: what a realisation of the same transfer matrix shares."""
    out, M = [], B
    for _ in range(n):
        out.append(C @ M)
        M = A @ M
    return np.array(out)


def _linear_record(tmp_path: Path, noise: float = NOISE, steps: int = 800) -> tuple[Path, Path, np.ndarray]:
    """The spec and a CSV record of the linear plant: independent random steps on both inputs, noise."""
    spec = tmp_path / "lin2.yaml"
    spec.write_text(LINEAR)
    rng = np.random.default_rng(5)
    cols = []
    for _ in range(2):
        u: list[float] = [0.0] * 10
        while len(u) < steps:
            u += [rng.uniform(-1.0, 1.0)] * int(rng.integers(3, 15))
        cols.append(u[:steps])
    uu = np.array(cols).T
    y_true = simulate_multimodel_mimo([(A_TRUE, B_TRUE, C_TRUE)], np.zeros((1, 2)), np.ones(2), uu)
    y = y_true + noise * rng.standard_normal(y_true.shape)
    data = tmp_path / "lin2.csv"
    write_record(Record(uu, y, "lin2"), data, 1.0, ["a known 2 x 2 linear plant"])
    return spec, data, y_true


def test_the_sections_realise_a_mimo_model_exactly():
    """The parameterisation (output 0's row fixed per section) holds a generic 3 x 2 model of order 3:
    the model converted to its parameters and back has the same impulse response."""
    rng = np.random.default_rng(0)
    A = np.diag([0.9, 0.7, -0.4]) + 0.05 * rng.standard_normal((3, 3))
    B, C = rng.standard_normal((3, 2)), rng.standard_normal((3, 3))
    got = _matrices(_theta_from_model(A, B, C, 0.9995), 3, np, 2, 3)
    want = _markov(A, B, C)
    assert np.max(np.abs(_markov(*got) - want)) <= 1e-9 * np.max(np.abs(want))


def test_a_known_2x2_linear_plant_is_recovered_from_csv(tmp_path):
    """Acceptance of the MIMO fit, with the SISO known-multimodel test's criteria: the validation RMSE of
    every output within 2x the noise, below the noise against the noise-free output, the DC gain matrix
    within 1 % and the slowest pole within 0.02; and the impulse response within 2 % of its peak (800
    samples at a noise of 0.002 on outputs of about 1: the estimate's own error is about 1e-3 of the peak,
    so 2 % fails a wrong structure, not the noise)."""
    spec, data, y_true = _linear_record(tmp_path)
    rec = read_record(data, 1.0, 2, 2)
    assert rec.mimo and (rec.m, rec.p) == (2, 2)
    ident = fit(rec, [2], np.zeros((1, 2)), np.ones(2), IdentificationSpec(orders=(2,)))
    v = ident.validation
    for j in range(2):
        assert float(np.sqrt(np.mean((rec.y[v, j] - ident.y_model[v, j]) ** 2))) <= 2 * NOISE
        assert float(np.sqrt(np.mean((y_true[v, j] - ident.y_model[v, j]) ** 2))) <= 0.5 * NOISE
    (got,) = ident.models
    G = C_TRUE @ np.linalg.solve(np.eye(2) - A_TRUE, B_TRUE)
    assert got.dc_gain_matrix == pytest.approx(G, rel=0.01)
    assert np.max(np.abs(got.eigenvalues)) == pytest.approx(np.max(np.abs(np.linalg.eigvals(A_TRUE))), abs=0.02)
    want = _markov(A_TRUE, B_TRUE, C_TRUE)
    assert np.max(np.abs(_markov(got.A, got.B, got.C) - want)) <= 0.02 * np.max(np.abs(want))


def test_identify_writes_a_mimo_spec_that_checks_and_designs(tmp_path):
    """`identify --data` on a MIMO spec: the fit per output printed, the written spec's models n x m and
    p x n, and `check`, `design` and `generate` (the MIMO C verified against the reference) pass on it."""
    from mmdesign.spec import load_spec

    spec, data, _ = _linear_record(tmp_path)
    out = tmp_path / "lin2_identified.yaml"
    res = run_cli("identify", spec, "--data", data, "--out", out, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert "fit per output" in res.stdout and "y_0 0.0" in res.stdout and "y_1 0.0" in res.stdout
    got = load_spec(out)
    assert got.name == "lin2_identified" and (got.inputs, got.outputs) == (2, 2)
    assert got.partial_models[0].Bm.shape == (2, 2) and got.partial_models[0].Cm.shape == (2, 2)
    assert "Validation NRMSE per output" in out.read_text()
    assert run_cli("check", out, cwd=ROOT).returncode == 0
    res = run_cli("design", out, "--out", tmp_path / "design", cwd=ROOT)
    assert res.returncode == 0, res.stderr
    res = run_cli("generate", out, "--out", tmp_path / "c", cwd=ROOT)  # C, verified against the reference
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "c" / "lin2_identified.c").exists() and "verified" in res.stdout


def test_the_mimo_record_columns_extend_the_siso_ones(tmp_path):
    """k, t, u_0 .. u_{m-1}, y_0 .. y_{p-1} (the u_j of simulate's CSV); the SISO header is unchanged."""
    assert record_columns() == ("k", "t", "u", "y")
    assert record_columns(2, 3) == ("k", "t", "u_0", "u_1", "y_0", "y_1", "y_2")
    rec = Record(np.arange(40.0).reshape(20, 2), np.arange(60.0).reshape(20, 3), "x")
    path = tmp_path / "r.csv"
    write_record(rec, path, 2.0)
    back = read_record(path, 2.0, 2, 3)
    assert np.array_equal(back.u, rec.u) and np.array_equal(back.y, rec.y)


@pytest.mark.parametrize("header,message", [
    ("k,t,u_0,u_1,y_0", "has no column 'y_1'"),  # an output short
    ("k,t,u_0,u_1,y_0,y_1,y_2", "has column 'y_2' beyond the spec's shape"),  # one too many
    ("k,t,u,y", "has no column 'u_0', 'u_1', 'y_0', 'y_1'"),  # a SISO record for a MIMO spec
])
def test_a_wrong_shaped_record_is_one_located_error_exit_2(tmp_path, header, message):
    spec, _, _ = _linear_record(tmp_path, steps=40)
    width = len(header.split(","))
    data = tmp_path / "bad.csv"
    data.write_text("# a record of the wrong shape\n" + header + "\n"
                    + "".join(",".join([str(k), str(float(k))] + ["0.5"] * (width - 2)) + "\n" for k in range(30)))
    out = tmp_path / "never.yaml"
    res = run_cli("identify", spec, "--data", data, "--out", out, cwd=ROOT)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{data}:2:1: <header>: {message}"), res.stderr
    assert "m = 2 inputs and p = 2 outputs" in lines[0] and not out.exists()


def test_fit_centers_on_a_mimo_spec_is_refused_exit_3(tmp_path):
    spec, data, _ = _linear_record(tmp_path, steps=100)
    spec.write_text(LINEAR + "identification: {fit_centers: true}\n")
    res = run_cli("identify", spec, "--data", data, "--out", tmp_path / "x.yaml", cwd=ROOT)
    assert res.returncode == 3 and "fit_centers on a MIMO spec is not implemented yet (issue 19)" in res.stderr


# --------------------------------------------------------------------------- the three-tank (slow)

TANKS = SPECS / "three_tank_plant.yaml"
IDENTIFIED = SPECS / "three_tank_identified.yaml"


@pytest.mark.slow
def test_the_three_tank_is_identified_from_its_plant_as_committed(tmp_path):
    """`make specs/three_tank_identified.yaml`: every output's validation NRMSE under 0.1, and the same
    spec and record byte for byte (seeded excitation, deterministic IPOPT)."""
    out, rec = tmp_path / "three_tank_identified.yaml", tmp_path / "three_tank_excite.csv"
    res = run_cli("identify", TANKS, "--excite", "--out", out, "--record", rec, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert out.read_text() == IDENTIFIED.read_text()
    assert rec.read_text() == (SPECS / "data" / "three_tank_excite.csv").read_text()
    assert res.stdout.count(" %), RMSE") == 3  # the fit of each of the three levels
    back = read_record(rec, 5.0, 2, 3)
    assert back.u.shape == (2400, 2) and back.y.shape == (2400, 3)


@pytest.fixture(scope="module")
def identified_tanks():
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    return design(load_spec(IDENTIFIED))


def _plants(spec):
    from mmdesign.plant import MimoNonlinearPlant, NonlinearPlant
    from mmdesign.uncertainty import draw_plant

    drawn, _ = draw_plant(spec.plant, 777)  # a plant outside the calibration's draws
    return {"nominal": MimoNonlinearPlant(NonlinearPlant(spec.plant, spec.sampling_time)),
            "perturbed": MimoNonlinearPlant(NonlinearPlant(drawn, spec.sampling_time))}


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["nominal", "perturbed"])
def test_the_identified_three_tank_isolates_each_sensor_fault_and_tracks_on_its_plant(identified_tanks, plant):
    """The identified models' design, gated, against the Torricelli plant and a drawn one: each sensor's
    2 cm step isolated within 10 samples with its own bit only, h1 and h2 within 2 % of their references
    at the end; a leak of 2, 5 or 12 ml/s flags no sensor and ends no worse than without compensation;
    no alarm without a fault."""
    import dataclasses

    from mmdesign.reference_mimo import simulate_mimo

    d = identified_tanks
    p = _plants(d.spec)[plant]
    for sensor in range(3):
        sc = d.spec.scenario(f"fault_h{sensor + 1}")
        run = simulate_mimo(d, sc, "gated", plant=p)
        onset = int(np.flatnonzero(run.detected)[0])
        assert sc.fault.start <= onset < sc.fault.start + 10, (sensor, onset)
        assert set(run.detected.tolist()) == {0, 1 << sensor} and np.all(run.detected[onset:] == 1 << sensor)
        ref = run.y_ref[-1]
        assert np.all(np.abs(run.y_true[-50:, :2] - ref).max(axis=0) < 0.02 * ref), sensor
    for leak in (-2.0, -5.0, -12.0):
        sc = d.spec.scenario("leak_t1")
        sc = dataclasses.replace(sc, disturbance=dataclasses.replace(sc.disturbance, magnitude=(leak, 0.0)))
        run, off = simulate_mimo(d, sc, "gated", plant=p), simulate_mimo(d, sc, "off", plant=p)
        assert not run.detected.any(), leak
        ref = run.y_ref[-1]
        err, err_off = np.abs(run.y_true[-50:, :2] - ref).max(axis=0), np.abs(off.y_true[-50:, :2] - ref).max(axis=0)
        assert np.all(err < 0.02 * ref) and np.all(err <= err_off + 0.01), leak
    for seed in (5, 6):  # noise seeds the calibration did not use
        sc = dataclasses.replace(d.spec.scenario("fault_h1"), fault=None, seed=seed)
        assert not simulate_mimo(d, sc, "gated", plant=p).detected.any(), seed


@pytest.mark.slow
def test_the_two_sensor_reactor_is_identified_with_operating_points(tmp_path):
    """m = 1, p = 2 (specs/reactor2_plant.yaml with identification {offsets: true, initial: spec}): both
    thermometers fitted under the default NRMSE threshold, the written spec checks; without offsets (the
    shipped spec has no identification: section) the paper's offset-free form misses it and is refused,
    exit 3, with the fit of each output."""
    src = SPECS / "reactor2_plant.yaml"
    variant = tmp_path / "reactor2_plant.yaml"
    variant.write_text(src.read_text() + "identification:\n  offsets: true\n  initial: spec\n"
                       "  excite: {noise_std: 0.05, seed: 1}\n")
    out = tmp_path / "reactor2_identified.yaml"
    res = run_cli("identify", variant, "--excite", "--out", out, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert run_cli("check", out, cwd=ROOT).returncode == 0
    from mmdesign.spec import load_spec

    got = load_spec(out)
    assert all(m.Bm.shape == (2, 1) and m.Cm.shape == (2, 2) and m.affine for m in got.partial_models)
    refused = run_cli("identify", src, "--excite", "--out", tmp_path / "never.yaml", cwd=ROOT)
    assert refused.returncode == 3 and "of output y_0" in refused.stderr and not (tmp_path / "never.yaml").exists()


def test_a_miso_plant_with_an_offset_is_recovered_at_its_operating_point(tmp_path):
    """m = 2, p = 1 (MISO) with identification.offsets: the output offset 3.0 and the DC gains recovered
    (noise 0.002: within 1 %, as above), the operating point written with y0 a number, as the spec
    reads a one-output point; the written spec designs."""
    from mmdesign.spec import load_spec

    C = np.array([[1.0, 0.5]])
    text = (LINEAR.replace("name: lin2", "name: miso").replace("C: [[1.0, 0.0], [0.3, 1.0]]", "C: [[1.0, 0.5]]")
            .replace("fault: {F: [[1, 0], [0, 1]]}", "fault: {F: 1.0}")
            .replace("[[0, [0.0, 0.0]], [50, [0.5, 0.3], 10]]", "[[0, 3.0], [50, 3.5, 10]]")
            .replace("magnitude: [0.1, -0.05]", "magnitude: 0.1")) + "identification: {offsets: true}\n"
    spec = tmp_path / "miso.yaml"
    spec.write_text(text)
    rng = np.random.default_rng(5)
    uu = np.column_stack([np.repeat(rng.uniform(-1.0, 1.0, 80), 10) for _ in range(2)])
    uu[:10] = 0.0
    y = simulate_multimodel_mimo([(A_TRUE, B_TRUE, C)], np.zeros((1, 2)), np.ones(2), uu) + 3.0
    data = tmp_path / "miso.csv"
    write_record(Record(uu, y + NOISE * rng.standard_normal(y.shape), "miso"), data, 1.0)
    out = tmp_path / "miso_identified.yaml"
    res = run_cli("identify", spec, "--data", data, "--out", out, "--plot", tmp_path / "fit.png", cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "fit.png").stat().st_size > 0
    (got,) = load_spec(out).partial_models
    assert got.operating_point.y == pytest.approx(3.0, abs=0.01) and np.ndim(got.operating_point.y) == 0
    G = C @ np.linalg.solve(np.eye(2) - A_TRUE, B_TRUE)
    assert got.Cm @ np.linalg.solve(np.eye(2) - got.A, got.Bm) == pytest.approx(G, rel=0.01)
    assert run_cli("design", out, "--out", tmp_path / "d", cwd=ROOT).returncode == 0
