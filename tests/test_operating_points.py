"""Partial models at operating points (issue 14): x_i(k+1) = x0 + A (x - x0) + B (u - u0),
y_i = y0 + C (x - x0), through spec, model, design, reference, C, verify, PIL, linearize and the campaign.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from mmdesign.errors import SpecError
from mmdesign.spec import parse_spec

from bench.multimodels import on_plant

from .conftest import ROOT, SPECS, require_tool
from .test_spec import MINIMAL, mutate

SECOND_C = "    C: [[1.0, 0.0]]\n"


def _with_point(point: str, text: str = MINIMAL) -> str:
    return mutate(SECOND_C, SECOND_C + f"    {point}\n", text)


def _problem(text: str) -> str:
    with pytest.raises(SpecError) as info:
        parse_spec(text, "s.yaml")
    assert len(info.value.problems) == 1, str(info.value)
    return info.value.problems[0].format("s.yaml")


def test_an_operating_point_is_read_with_its_affine_terms():
    spec = parse_spec(_with_point("operating_point: {u: 0.8, x: [1.0, 2.0], y: 1.5}"), "s.yaml")
    m = spec.partial_models[1]
    np.testing.assert_allclose(m.a, m.operating_point.x - m.A @ m.operating_point.x - m.B * 0.8, rtol=0, atol=0)
    assert m.c0 == 1.5 - float(m.C @ m.operating_point.x) and m.affine
    assert not spec.partial_models[0].affine and spec.partial_models[0].c0 == 0.0
    dflt = parse_spec(_with_point("operating_point: {u: 0.8}"), "s.yaml").partial_models[1]
    assert dflt.operating_point.x.tolist() == [0.0, 0.0] and dflt.operating_point.y == 0.0  # deviations, y0 = C x0


@pytest.mark.parametrize("point, message", [
    ("operating_point: {u: 0.8, x: [1.0]}", "operating_point.x: is a list of 1 entry, expected 2 states"),
    ("operating_point: {u: .inf}", "operating_point.u: is infinite"),
    ("operating_point: {u: 0.1, x: [1.0, .nan]}", "operating_point.x[1]: is not a number (.nan)"),
    ("operating_point: {u: 0.1, y: [1.0]}", "operating_point.y: is a list"),
    ("operating_point: {x: [1.0, 2.0]}", "missing key 'u'"),
    ("initial_state: [1.0, 2.0, 3.0]", "initial_state: is a list of 3 entries, expected 2 initial states"),
])
def test_bad_operating_points_are_one_located_line(point, message):
    line = _problem(_with_point(point))
    assert line.startswith("s.yaml:10:") and message in line, line


def test_bad_operating_point_exits_2_through_the_cli(tmp_path):
    from .conftest import run_cli

    path = tmp_path / "s.yaml"
    path.write_text(_with_point("operating_point: {u: 0.8, x: [1.0]}"))
    r = run_cli("check", path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr


def test_a_spec_without_operating_points_generates_no_affine_code():
    """The paper's form is generated as before (the golden tests hold every byte of generated/)."""
    for name in ("numerical", "reactor", "reactor_plant"):
        text = (ROOT / "generated" / name / f"{name}.c").read_text()
        assert "AOFF" not in text and "UOFF" not in text and "y_off" not in text, name
    for name in ("reactor_linearized", "reactor_identified"):  # operating points: linearised, identified
        text = (ROOT / "generated" / name / f"{name}.c").read_text()
        assert f"{name.upper()}_UOFF[3]" in text and "y_off" in text, name


# ----------------------------------------------------------------- an affine multimodel of our own

AFFINE = (SPECS / "numerical.yaml").read_text().replace("name: numerical", "name: numaff").replace(
    "    C: [[0.7, 0.4]]\n", "    C: [[0.7, 0.4]]\n    operating_point: {u: 0.25, x: [0.1, -0.05], y: 0.12}\n", 1).replace(
    "    C: [[0.3, 0.0, 0.5]]\n", "    C: [[0.3, 0.0, 0.5]]\n    operating_point: {u: 0.75, y: 0.3}\n", 1)


@pytest.fixture(scope="module")
def affine_design():
    from mmdesign.pipeline import design

    return design(parse_spec(AFFINE, "numaff.yaml"))


@pytest.mark.slow
def test_the_fault_estimate_does_not_absorb_the_offsets(affine_design):
    """Against its own affine multimodel: f-hat equals the fault after the transient, tracking is offset-free,
    and the supervisor switches as the reference crosses the zones."""
    from mmdesign.reference import simulate

    d = affine_design
    for sc in d.spec.scenarios:
        if sc.noise_std:
            continue
        tr = simulate(d, sc, True)
        assert np.max(np.abs(tr.f_hat[100:] - tr.f[100:])) < 1e-12, sc.name
        for k0, k1 in ((250, 300), (850, 900)):  # settled windows before reference changes
            assert np.sqrt(np.mean((tr.y_true[k0:k1] - tr.y_ref[k0:k1]) ** 2)) < 1e-6, (sc.name, k0)
        assert np.count_nonzero(np.diff(tr.active)) >= 2, sc.name


@pytest.mark.slow
def test_affine_c_equals_python(affine_design):
    from mmdesign.verify import verify_design

    report = verify_design(affine_design)
    assert report.ok and all(r.active_mismatches == 0 for r in report.runs), report


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["double", "float"])
def test_affine_controller_runs_processor_in_the_loop(affine_design, precision, tmp_path):
    require_tool("arm-none-eabi-gcc", "qemu-system-arm")
    sys.path.insert(0, str(ROOT / "firmware"))
    import target  # firmware/target.py

    d = affine_design
    sc = d.spec.scenarios[0]
    traj, rc = target.pil_check(d, sc, precision, tmp_path / precision)
    assert len(traj.u) == sc.steps and rc.ok, [(s.signal, s.relative) for s in rc.signals]


# ----------------------------------------------------------------- the linearised and identified reactors on their plant


@pytest.mark.slow
def test_the_linearised_reactor_on_its_nonlinear_plant(design_of):
    """specs/reactor_linearized.yaml (make generate: linearize at the centers, operating points kept)
    against the first-principles reactor: |f-hat bias| <= 0.3 K, tracking RMS <= 0.05 K, a +3 K step
    estimated within 0.3 K after 50 samples. The offset-free Jacobian multimodel, for comparison, is
    biased by several K (the observer takes the dropped offsets for a sensor fault)."""
    from mmdesign.linearize import linearize_spec
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    spec = load_spec(SPECS / "reactor_linearized.yaml")
    p = on_plant(spec, design_of("reactor_linearized"))
    assert abs(p.bias) <= 0.3 and p.rms <= 0.05 and p.step_error <= 0.3, p
    src = load_spec(SPECS / "reactor_plant.yaml")
    text, _ = linearize_spec(src, (SPECS / "reactor_plant.yaml").read_text(), max_offset=10.0, name="jacobian")
    free = parse_spec(text, "jacobian.yaml")
    assert abs(on_plant(free, design(free)).bias) > 3.0


@pytest.mark.slow
def test_the_identified_reactor_on_its_nonlinear_plant(design_of):
    """The shipped specs/reactor_identified.yaml (make generate: identify --excite with
    identification {offsets: true, orders: [2, 2, 2]}) meets the same acceptance against its plant:
    |f-hat bias| <= 0.3 K and tracking RMS <= 0.05 K at the settled hold with 0.05 K noise, a +3 K
    step estimated within 0.3 K after 50 samples."""
    from mmdesign.spec import load_spec

    spec = load_spec(SPECS / "reactor_identified.yaml")
    assert spec.identification.offsets and all(m.operating_point is not None for m in spec.partial_models)
    p = on_plant(spec, design_of("reactor_identified"))
    assert abs(p.bias) <= 0.3 and p.rms <= 0.05 and p.step_error <= 0.3, p


@pytest.mark.slow
def test_the_shipped_linearised_spec_is_what_linearize_writes():
    from mmdesign.linearize import linearize_spec
    from mmdesign.spec import load_spec

    src = SPECS / "reactor_plant.yaml"
    text, models = linearize_spec(load_spec(src), src.read_text(), name="reactor_linearized",
                                  label="specs/reactor_plant.yaml")
    shipped = (SPECS / "reactor_linearized.yaml").read_text()
    strip = lambda t: [ln for ln in t.splitlines() if "sha256" not in ln]  # noqa: E731
    assert strip(text) == strip(shipped), "run make generate"
    assert all(m.operating_point is not None for m in parse_spec(shipped).partial_models)


@pytest.mark.slow
def test_the_two_tanks_on_their_nonlinear_plant(design_of):
    """specs/tanks.yaml, linearised at three levels with operating points, against its own plant:
    the supervisor crosses the zones, the f-hat bias is small against the 2 cm sensor step, and gated
    compensation keeps the level on the reference through the fault where no compensation is 2 cm off."""
    from mmdesign.plant import NonlinearPlant
    from mmdesign.reference import simulate
    from mmdesign.spec import load_spec

    spec = load_spec(SPECS / "tanks.yaml")
    assert all(m.operating_point is not None for m in spec.partial_models)
    d = design_of("tanks")
    plant = NonlinearPlant(spec.plant, spec.sampling_time)
    sc = spec.scenario("noisy")
    runs = {mode: simulate(d, sc, mode, plant=plant) for mode in ("gated", "off")}
    g, off = runs["gated"], runs["off"]
    rms = lambda tr, a, b: float(np.sqrt(np.mean((tr.y_true[a:b] - tr.y_ref[a:b]) ** 2)))  # noqa: E731
    assert abs(np.mean(g.f_hat[200:300])) <= 0.15 * sc.fault.magnitude  # before the fault: model error only
    assert abs(np.mean(g.f_hat[400:600]) - sc.fault.magnitude) <= 0.15 * sc.fault.magnitude
    assert rms(g, 400, 600) <= 0.05 * rms(off, 400, 600) and rms(off, 400, 600) > 0.5 * sc.fault.magnitude
    assert np.count_nonzero(np.diff(g.active)) >= 2 and set(np.unique(g.active)) == {0, 1, 2}
