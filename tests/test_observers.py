"""observer.kind: the paper's UIMO, the PIMO it compares with, and the noise-filtering PI multiobserver.

Every kind is certified in numpy, runs through the same reference, C and PIL (eq. (25) with E-bar = 0
for pimo and filtered), and the paper's one comparative claim (section 5, Fig. 9) and the
speed-noise trade-off are measured here, noise-free and with noise, on the paper's numerical example
and the reactor.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from mmdesign.errors import SpecError
from mmdesign.spec import parse_spec

from .conftest import ROOT, require_tool, run_cli
from .test_spec import MINIMAL, mutate

KINDS = ("uimo", "pimo", "filtered")


def _problem(text: str) -> str:
    with pytest.raises(SpecError) as info:
        parse_spec(text, "s.yaml")
    assert len(info.value.problems) == 1, str(info.value)
    return info.value.problems[0].format("s.yaml")


@pytest.mark.parametrize("observer, where, message", [
    ("{decay_rate: 0.1, kind: luenberger}", "s.yaml:16:", "observer.kind: "),
    ("{decay_rate: 0.1, fault_variation: 0.2}", "s.yaml:16:", "is not used by observer kind 'uimo' (the default)"),
    ("{decay_rate: 0.1, kind: pimo, synthesis: lmi}", "s.yaml:16:", "is not used by observer kind 'pimo'"),
    ("{decay_rate: 0.1, kind: filtered, fault_variation: 0}", "s.yaml:16:", "fault_variation"),
])
def test_bad_observer_keys_are_one_located_line(observer, where, message):
    line = _problem(mutate("observer:\n  decay_rate: 0.1\n", f"observer: {observer}\n"))
    assert line.startswith(where) and message in line, line


def test_kind_and_its_keys_are_read():
    spec = parse_spec(mutate("observer:\n  decay_rate: 0.1\n",
                             "observer: {decay_rate: 0.1, kind: filtered, fault_variation: 0.3}\n"), "s.yaml")
    assert (spec.observer.kind, spec.observer.fault_variation) == ("filtered", 0.3)
    assert parse_spec(MINIMAL, "s.yaml").observer.kind == "uimo"


def test_unknown_kind_exits_2_with_the_line(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(mutate("observer:\n  decay_rate: 0.1\n", "observer: {decay_rate: 0.1, kind: kalman}\n"))
    r = run_cli("check", path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and f"{path}:16:" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


# ----------------------------------------------------------------- designs of every kind


def _with_kind(spec, kind: str, **kw):
    return dataclasses.replace(spec, observer=dataclasses.replace(spec.observer, kind=kind, **kw))


@pytest.fixture(scope="module")
def kinds_of():
    """``kinds_of(name)``: {kind: synthesized design} of specs/<name>.yaml."""
    from mmdesign.design import synthesize
    from mmdesign.spec import load_spec

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            spec = load_spec(ROOT / "specs" / f"{name}.yaml")
            cache[name] = {k: synthesize(_with_kind(spec, k)) for k in KINDS}
        return cache[name]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_every_kind_is_certified_in_numpy(kinds_of, name):
    from mmdesign.design.certificate import vertex_matrices
    from mmdesign.design.pimo import h2_blocks

    for kind, d in kinds_of(name).items():
        g, c = d.observer, d.certificate
        assert g.synthesis == kind if kind != "uimo" else g.synthesis in ("lmi", "structured", "lmi_reduced")
        rho = max(float(np.max(np.abs(np.linalg.eigvals(N)))) for row in vertex_matrices(d.mm, g) for N in row)
        assert rho < np.sqrt(1 - 2 * g.alpha) and c.max_spectral_radius == pytest.approx(rho, rel=1e-12)
        if kind == "uimo":
            assert np.any(g.Ebar != 0) and c.noise_gain is None
        else:  # the PI kinds: E-bar = 0, so x-bar-hat = z and f-hat is predicted from y(0..k-1)
            assert not np.any(g.Ebar) and not np.any(g.S)
        if kind == "filtered":
            assert all(np.linalg.eigvalsh(B)[0] > 0 for B in h2_blocks(d.mm, g))
            assert c.noise_gain == pytest.approx(float(np.sqrt(g.Kbar @ g.X @ g.Kbar)), rel=1e-12)
            assert c.noise_gain < 1.0  # the UIMO's f-hat takes all the noise (gain 1)


PI_KINDS = ("pimo", "filtered")


def assert_c_verifies(design_of_kind, label: str = "") -> None:
    """The C of each PI kind's design (``design_of_kind(kind)``) equals the Python reference in every
    scenario and mode, ``active`` at every sample too."""
    from mmdesign.verify import verify_design

    for kind in PI_KINDS:
        report = verify_design(design_of_kind(kind))
        assert report.ok, f"{label}{kind}: {report}"
        assert all(r.active_mismatches == 0 for r in report.runs)


def assert_runs_processor_in_the_loop(design_of_kind, precision: str, folder: Path) -> None:
    """Each PI kind's design (``design_of_kind(kind)``) in ``precision`` on the Cortex-M4F under QEMU
    (firmware/target.py): its first scenario, every sample, equals the reference."""
    require_tool("arm-none-eabi-gcc", "qemu-system-arm")
    sys.path.insert(0, str(ROOT / "firmware"))
    import target  # firmware/target.py

    for kind in PI_KINDS:
        d = design_of_kind(kind)
        d = dataclasses.replace(d, spec=dataclasses.replace(d.spec, precision=precision))
        sc = d.spec.scenarios[0]
        traj, rc = target.pil_check(d, sc, precision, folder / f"{kind}-{precision}")
        assert len(traj.u) == sc.steps and rc.ok, f"{kind} {precision}: {[(s.signal, s.relative) for s in rc.signals]}"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_every_kind_verifies_c_against_python(kinds_of, name):
    assert_c_verifies(kinds_of(name).__getitem__, f"{name} ")


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
def test_pi_kinds_run_processor_in_the_loop(kinds_of, precision, tmp_path):
    assert_runs_processor_in_the_loop(kinds_of("numerical").__getitem__, precision, tmp_path)


# ----------------------------------------------------------------- the claims, measured


def _fault_error(d, scenario, start: int) -> float:
    from mmdesign.reference import simulate

    tr = simulate(d, scenario, True)
    return float(np.sqrt(np.mean((tr.f_hat[start:] - tr.f[start:]) ** 2)))


@pytest.mark.slow
@pytest.mark.parametrize("shape, params", [("sine", {"period": 150.0}), ("ramp", {"duration": 200})])
def test_uimo_estimates_a_time_varying_fault_far_better_than_the_pimo(kinds_of, shape, params):
    """The paper's section 5 claim (Fig. 9), noise-free on its numerical example: f-hat error RMS of the
    UIMO at most a tenth of the PIMO's. (The UIMO takes f-hat from y(k) itself; the PIMO integrates it.)"""
    ds = kinds_of("numerical")
    sc = ds["uimo"].spec.scenarios[0]
    sc = dataclasses.replace(sc, fault=dataclasses.replace(sc.fault, shape=shape, **params), noise_std=0.0)
    e = {k: _fault_error(ds[k], sc, sc.fault.start) for k in ("uimo", "pimo")}
    assert e["pimo"] > 1e-4 * sc.fault.magnitude  # the PIMO lags: a real error, not rounding
    assert e["uimo"] <= 0.1 * e["pimo"], e


@pytest.mark.slow
def test_filtered_trades_speed_for_noise_on_the_reactor(kinds_of):
    """Reactor, 0.05 K white noise, no fault, a long hold: filtered's f-hat error RMS at most 0.3x the
    UIMO's on the same seed; noise-free, a +3 K sensor step is estimated within 5% after 20 samples."""
    ds = kinds_of("reactor")
    sc = ds["uimo"].spec.scenarios[0]
    hold = dataclasses.replace(sc, steps=2400, reference=((0, 0.0), (1, 28.0), (121, 35.0)), fault=None,
                               noise_std=0.05)
    for seed in (1, 2):
        run = dataclasses.replace(hold, seed=seed)
        uimo, filtered = (_fault_error(ds[k], run, 400) for k in ("uimo", "filtered"))
        assert uimo == pytest.approx(0.05, rel=0.1)  # all of the noise enters the UIMO's f-hat
        assert filtered <= 0.3 * uimo, (seed, filtered, uimo)
        assert filtered <= ds["filtered"].certificate.noise_gain * 0.05 * 1.1  # the certified gain holds
    from mmdesign.reference import simulate

    step = dataclasses.replace(sc, fault=dataclasses.replace(sc.fault, shape="step", magnitude=3.0), noise_std=0.0)
    tr = simulate(ds["filtered"], step, True)
    k0 = step.fault.start
    assert abs(tr.f_hat[k0 + 20] - 3.0) <= 0.05 * 3.0
    assert np.all(np.abs(tr.f_hat[k0 + 20:] - 3.0) <= 0.05 * 3.0)


@pytest.mark.slow
def test_the_gated_detector_of_the_filtered_observer_has_a_lower_threshold():
    """The detector is calibrated on the chosen observer: filtering the noise out of f-hat lowers its
    threshold h; the +3 K step of reactor_identified is still detected, within a few samples."""
    from mmdesign.pipeline import design
    from mmdesign.reference import simulate
    from mmdesign.spec import load_spec

    spec = load_spec(ROOT / "specs" / "reactor_identified.yaml")
    d = {k: design(_with_kind(spec, k)) for k in ("uimo", "filtered")}
    assert d["filtered"].detector.h < 0.5 * d["uimo"].detector.h
    for sc in spec.scenarios:
        if sc.fault is None or sc.fault.shape != "step":
            continue
        tr = simulate(d["filtered"], sc, "gated")
        k0 = sc.fault.start
        assert not np.any(tr.detected[:k0]), sc.name
        assert np.any(tr.detected[k0:k0 + 10]), sc.name


@pytest.mark.slow
@pytest.mark.parametrize("corner", [{"hA_i0": 0.8, "A_o": 1.2, "Qr_ref": 25.0}, {"hA_i0": 1.2, "A_o": 0.8, "Qr_ref": 10.0}],
                         ids=["weak_film_big_jacket_hot_reaction", "strong_film_small_jacket_mild_reaction"])
def test_filtering_holds_on_a_perturbed_nonlinear_plant(corner):
    """The plant is not the model: reactor_identified against its first-principles plant at two corners of
    its declared uncertainty (+-20% heat transfer, reaction heat 10 or 25 W). The noise that reaches f-hat
    (the difference of runs with and without 0.05 K noise, same plant) stays below the design's certified
    noise gain (computed on the model) times the UIMO's, which passes all of the noise."""
    from mmdesign.pipeline import design
    from mmdesign.plant import NonlinearPlant
    from mmdesign.reference import simulate
    from mmdesign.spec import load_spec
    from mmdesign.uncertainty import with_parameters

    spec = load_spec(ROOT / "specs" / "reactor_identified.yaml")
    base = dict(spec.plant.parameters)
    values = {k: (v if k == "Qr_ref" else base[k] * v) for k, v in corner.items()}
    plant = NonlinearPlant(with_parameters(spec.plant, values), spec.sampling_time)
    sc = dataclasses.replace(spec.scenarios[0], fault=None, steps=1500)
    noise, gain = {}, None
    for kind in ("uimo", "filtered"):
        d = design(_with_kind(spec, kind))
        noisy = simulate(d, dataclasses.replace(sc, noise_std=0.05, seed=4), "gated", plant=plant)
        clean = simulate(d, dataclasses.replace(sc, noise_std=0.0), "gated", plant=plant)
        noise[kind] = float(np.sqrt(np.mean((noisy.f_hat[300:] - clean.f_hat[300:]) ** 2)))
        gain = d.certificate.noise_gain if kind == "filtered" else gain
    assert noise["uimo"] == pytest.approx(0.05, rel=0.15)
    # measured 0.302 and 0.305 of the UIMO's at the two corners against the certified 0.321 of
    # reactor_identified's filtered design (the 0.3 of reactor.yaml's acceptance is another design's figure)
    assert gain is not None and gain < 0.35
    assert noise["filtered"] <= gain * noise["uimo"], (noise, gain)


def test_disturbance_input_of_the_wrong_size_is_one_located_line():
    text = mutate("observer:\n  decay_rate: 0.1\n",
                  "observer: {decay_rate: 0.1, kind: filtered, disturbance_input: [[1.0], [1.0]]}\n")
    line = _problem(text)
    assert line.startswith("s.yaml:16:") and "disturbance_input[1]" in line and "2 disturbance gains" in line, line
    line = _problem(mutate("observer:\n  decay_rate: 0.1\n",
                           "observer: {decay_rate: 0.1, kind: pimo, disturbance_input: [1.0, [1.0, 0.5]]}\n"))
    assert "is not used by observer kind 'pimo'" in line, line
    ok = parse_spec(mutate("observer:\n  decay_rate: 0.1\n",
                           "observer: {decay_rate: 0.1, kind: filtered, disturbance_input: [1.0, [1.0, 0.5]]}\n"))
    assert [b.tolist() for b in ok.observer.disturbance_input] == [[1.0], [1.0, 0.5]]


@pytest.mark.slow
def test_a_declared_process_disturbance_lowers_its_certified_gain_to_f_hat(kinds_of):
    """observer.disturbance_input adds B-bar_d' X B-bar_d to the filtered synthesis: the certified H2 bound
    from that disturbance to f-hat - f, sqrt(B-bar_d' X B-bar_d), is lower than the design that ignores it."""
    from mmdesign.design import synthesize
    from mmdesign.design.pimo import disturbance_column, h2_blocks

    plain = kinds_of("numerical")["filtered"]
    B = tuple(10.0 * np.ravel(m.B) for m in plain.spec.partial_models)
    told = synthesize(_with_kind(plain.spec, "filtered", disturbance_input=B))
    Bd = disturbance_column(told.mm)
    assert all(np.linalg.eigvalsh(M)[0] > 0 for M in h2_blocks(told.mm, told.observer))
    bound = {k: float(np.sqrt(Bd @ d.observer.X @ Bd)) for k, d in (("plain", plain), ("told", told))}
    assert bound["told"] < 0.9 * bound["plain"], bound
