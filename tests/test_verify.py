"""Verification: the compiled C against the Python reference, in closed loop (issue 3)."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mmdesign.build import build_library
from mmdesign.codegen import render
from mmdesign.pipeline import design
from mmdesign.errors import DesignError, SpecError
from mmdesign.junit import Suite, junit_xml
from mmdesign.spec import parse_spec
from mmdesign.verify import TOLERANCE, verify_design

from .conftest import SHIPPED, require_tool


@pytest.mark.parametrize("name", SHIPPED)  # fast: the designs and libraries are the session's (conftest)
def test_shipped_specs_verify(designs, libs, name):
    report = verify_design(designs[name], libs[name])
    print(report.text())
    assert report.ok
    assert len(report.runs) == 2 * len(designs[name].spec.scenarios)
    assert max(report.worst().values()) < TOLERANCE


@pytest.mark.slow
def test_verification_fails_on_a_perturbed_gain(designs, tmp_path):
    """A change of 1e-6 in one integral gain of the C must be caught (the check can fail).

    (A K-bar change would not be: with the multimodel as the plant the innovation y - y-hat is zero.)"""
    require_tool("gcc")
    d = designs["numerical"]
    files = render(d)
    c = files["numerical.c"]
    k = c.index("NUMERICAL_KE[")
    eq = c.index("{", k)
    files["numerical.c"] = c[:eq + 1] + " 1e-6 +" + c[eq + 1:]  # perturb k_e of controller 0
    lib = build_library({k2: v for k2, v in files.items() if k2.endswith((".c", ".h"))}, d, folder=tmp_path)
    report = verify_design(d, lib)
    assert not report.ok
    assert "FAIL" in report.text()
    # In JUnit every run is a failure case (controller 0 applies k_e from k = 0 in every scenario and
    # mode), each from its first sample; test_junit.py breaks only the compensated cases.
    root = ET.fromstring(junit_xml([Suite(report, "double")]))
    failures = {c.get("name"): c.find("failure").get("message") for c in root.iter("testcase")
                if c.find("failure") is not None}
    assert sorted(failures) == sorted(f"numerical.{r.scenario}.{r.mode}" for r in report.runs)
    assert len(failures) == 2 * len(d.spec.scenarios)
    assert all(m.startswith("first exceeded at sample k = 0: ") for m in failures.values())


# One supervisor per criterion and transfer, in turn over the random specs.
SUPERVISORS = ("{criterion: activation, hysteresis: 0.1, dwell: 2}",
               "{criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 0.1}",
               "{criterion: prediction, zeta: 1.0, beta: 1.0, delta: 0.1, dwell: 3}",
               "{criterion: blend}",
               "{criterion: fictitious_reference, zeta: 1.0, beta: 1.0, delta: 0.1}",
               "{criterion: activation, transfer: none}")


def random_spec_text(rng: np.random.Generator, index: int) -> str:
    """A random stable multimodel: Nm in 1..4, n_i in 1..4, random distinct centers."""
    Nm = int(rng.integers(1, 5))
    models, rho = [], 0.0
    for _ in range(Nm):
        n = int(rng.integers(1, 5))
        A = rng.normal(size=(n, n))
        A *= rng.uniform(0.3, 0.9) / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-9)
        rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(A)))))
        B = rng.normal(size=(n, 1))
        C = rng.normal(size=(1, n))
        models.append((A, B, C))
    centers = np.sort(rng.uniform(0.0, 1.0, Nm)).round(6)
    alpha = 0.9 * (1 - rho * rho) / 2
    q = ", ".join("{state: 1.0, integral: 0.1}" for _ in range(Nm))
    mlines = "\n".join(f"  - {{A: {A.round(6).tolist()}, B: {B.round(6).tolist()}, C: {C.round(6).tolist()}}}"
                       for A, B, C in models)
    return f"""name: rnd{index}
sampling_time: 1.0
partial_models:
{mlines}
activation: {{variable: u, centers: {centers.tolist()}, sigma: 0.3}}
fault: {{F: {float(rng.choice([1.0, -0.5, 2.0]))}}}
observer: {{decay_rate: {alpha:.6f}}}
controller: {{Q: [{q}], R: 1.0, u_min: -1.0, u_max: 1.0, u_initial: 0.0}}
supervisor: {SUPERVISORS[index % len(SUPERVISORS)]}
scenarios:
  - {{name: run, steps: 250, reference: [[0, 0.1], [120, -0.1]], fault: {{shape: step, start: 60, magnitude: 0.05}},
     noise_std: 0.001, seed: {index}, x0: {[[0.1] * m[0].shape[0] for m in models]}}}
"""


@pytest.mark.slow
def test_random_stable_specs_mostly_design_and_every_design_verifies():
    """Twelve seeded random stable multimodels: at least ten design (refusals must stay the
    exception, or the sweep would verify nothing), a refusal says what to change, and every
    design verifies C == Python. (Arbitrary specs, unstable and nilpotent ones included, go through
    the whole pipeline in test_pipeline_random.py.)"""
    require_tool("gcc")
    designed = 0
    for seed in range(12):
        text = random_spec_text(np.random.default_rng(1000 + seed), seed)
        try:
            d = design(parse_spec(text, f"rnd{seed}.yaml"))
        except (DesignError, SpecError) as exc:  # a clean refusal, with a message that says what to change
            assert str(exc).strip()
            continue
        designed += 1
        report = verify_design(d)
        assert report.ok, report.text()
    assert designed >= 10


UNSTABLE = """name: rnd
sampling_time: 60.0
partial_models:
  - {A: [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]], B: [[2.0], [0.0], [0.0], [0.0]], C: [[1.0, 0.0, 0.0, 0.0]]}
  - {A: [[0.0, 0.0], [0.0, 0.0]], B: [[0.0], [1.0]], C: [[0.0, 1.0]]}
  - {A: [[0.0]], B: [[1.0]], C: [[0.5]]}
activation: {variable: u, centers: [0.0, 0.5, 1.0], sigma: 0.05}
fault: {F: 1.0}
observer: {decay_rate: 0.01}
controller: {Q: {state: 1.0, integral: 0.1}, R: 1.0, u_min: -1.0, u_max: 1.0, u_initial: 0.0}
supervisor: {criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 0.2}
scenarios:
  - {name: run, steps: 120, reference: [[0, 0.1], [60, -0.1]], fault: {shape: step, start: 30, magnitude: 0.05},
     noise_std: 0.001, seed: 1, x0: [[0.1, 0.1, 0.1, 0.1], [0.1, 0.1], [0.1]]}
"""


def test_a_closed_loop_that_amplifies_rounding_is_refused_as_a_design_error():
    """Found by hypothesis: a certified design whose blended closed loop is unstable on its
    scenario. C and Python then part at the rounding level and the gap grows x10 every 3 samples;
    that is refused with a design error, not reported as a C mismatch."""
    with pytest.raises(DesignError, match="not stable along the run"):
        verify_design(design(parse_spec(UNSTABLE, "rnd.yaml")))
