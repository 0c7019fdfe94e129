"""The sensitivity probe of `verify` (issue 19): a loop that amplifies rounding beyond what can be matched
sample by sample is refused (exit 3, one line), whichever path the rounding takes, and the shipped loops
are far from that limit."""
from __future__ import annotations

import pytest

from mmdesign.build_mimo import compiled_mimo
from mmdesign.codes import UNIT_ROUNDOFF
from mmdesign.pipeline import design
from mmdesign.reference import simulate, simulate_with
from mmdesign.spec import parse_spec
from mmdesign.verify import (ROUNDING_MARGIN, TOLERANCE, RoundingProbe, compare, nudge_reference, probe_gain,
                             refuse_sensitive)
from mmdesign.verify_mimo import c_stepper, closed_loop_mimo, compare_mimo, python_stepper, rounding_probe_mimo

from .conftest import require_tool, run_cli

LIMIT = TOLERANCE / (ROUNDING_MARGIN * 2 * UNIT_ROUNDOFF["double"])  # the largest gain verified in double

# Found by hypothesis (tests/test_pipeline_random.py, the MIMO test, not derandomized), its 1e6 entry of C_0
# scaled to 3e7: the second output weighs x_2 3e7 times, so the observer carries numbers 3e7 times larger
# than the output's range, and their rounding reaches y_true, u and f-hat through the observer. A change
# of the reference does not go that way (its gain stays far below the limit); the C differs from Python
# by more than 1e-9 of the range.
ILL_CONDITIONED = """name: illcond
sampling_time: 60.0
partial_models:
  - {A: [[-0.25048251, 0.38068492], [0.21122028, 0.88301995]], B: [[0.0, -0.2844457796428448], [-1.800504466046685, -1e-09]], C: [[1e-09, 0.0], [1.5459923202350527, 3e7]]}
  - {A: [[-0.5, 0.0], [0.23298694, -0.10092314]], B: [[0.0, -0.5643295182072696], [0.8576716007109737, 0.47587290865582643]], C: [[1.9894172244801354, -1e-05], [0.0, -0.617390454186294]]}
activation: {variable: u, centers: [[0.0, 0.0], [0.5, 0.0]], sigma: 0.05}
fault: {F: [[0.25612702746574484], [0.22661141073952845]]}
observer: {decay_rate: 0.01}
controller: {Q: {state: 1.0, integral: 0.1}, R: 1.0, u_min: -1.0, u_max: [1.0, 1.0], u_initial: 0.0, tracked: [0, 1]}
supervisor: {criterion: fictitious_reference, zeta: 1.0, beta: 1.0, delta: 0.2}
compensation: always
scenarios:
  - {name: run, steps: 120, reference: [[0, [0.1, 0.1]], [60, [-0.1, -0.1]]], fault: {shape: step, start: 30, magnitude: 0.05},
     noise_std: 0.001, seed: 1, x0: [[0.1, 0.1], [0.1, 0.1]]}
"""


@pytest.fixture(scope="module")
def ill_conditioned():
    return design(parse_spec(ILL_CONDITIONED, "illcond.yaml"))


@pytest.mark.slow
def test_a_loop_that_amplifies_rounding_through_its_observer_is_refused_in_one_line(tmp_path):
    require_tool("gcc")
    spec = tmp_path / "illcond.yaml"
    spec.write_text(ILL_CONDITIONED)
    res = run_cli("verify", "--quiet", spec)
    assert res.returncode == 3, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "scenario 'run' (always) is not stable along the run: it amplifies a rounding-sized error" in lines[0]
    assert "models better scaled" in lines[0]  # what to change
    assert "verified" not in res.stdout


@pytest.mark.slow
def test_the_reference_probe_alone_misses_the_loop_whose_c_cannot_match(ill_conditioned):
    """What the rounding probe adds: the reference probe's gain is far below the limit, the rounding
    probe's far above it, and the C indeed leaves 1e-9 (what a verification without the refusal reports)."""
    require_tool("gcc")
    d = ill_conditioned
    sc = d.spec.scenarios[0]
    py = closed_loop_mimo(d, sc, python_stepper(d, "always"), "always")
    reference = probe_gain(compare_mimo(py, closed_loop_mimo(d, nudge_reference(sc), python_stepper(d, "always"),
                                                             "always"), d, TOLERANCE))
    rounding = probe_gain(compare_mimo(py, closed_loop_mimo(d, sc, rounding_probe_mimo(d, "always"), "always"), d,
                                       TOLERANCE))
    assert reference < LIMIT / 10 and rounding > LIMIT * 10, (reference, rounding)
    c = closed_loop_mimo(d, sc, c_stepper(compiled_mimo(d), "always"), "always")
    check = compare_mimo(py, c, d, TOLERANCE)
    assert not check.ok and check.worst().relative > 2 * TOLERANCE, check.worst()


def test_the_verdict_takes_the_larger_gain_and_says_which_probe_found_it():
    assert refuse_sensitive(3.0, 4e5, "run", "off", TOLERANCE, "double") == 4e5  # under the limit: the gain
    for reference, rounding, what in ((5e5, 1.0, "a small change of the reference"),
                                      (1.0, 5e5, "a rounding-sized error"), (float("nan"), 1.0, "")):
        with pytest.raises(Exception, match=f"it amplifies {what}") as exc:
            refuse_sensitive(reference, rounding, "run", "off", TOLERANCE, "double")
        assert "\n" not in str(exc.value) and type(exc.value).__name__ == "DesignError"
    # float builds: the float unit roundoff, against the float tolerance
    with pytest.raises(Exception, match="not stable along the run"):
        refuse_sensitive(1.0, 200.0, "run", "always", 1e-4, "float")
    assert refuse_sensitive(1.0, 100.0, "run", "always", 1e-4, "float") == 100.0


@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_the_shipped_loops_are_far_from_the_limit_on_both_probes(designs, name):
    """SISO: both probes of every scenario and mode stay 1000 times below the limit (measured: at most a
    gain of 5 for the reference, 113 for rounding)."""
    d = designs[name]
    for sc in d.spec.scenarios:
        for mode in ("always", "off"):
            py = simulate(d, sc, ftc=mode)
            reference = probe_gain(compare(py, simulate(d, nudge_reference(sc), ftc=mode), d))
            rounding = probe_gain(compare(py, simulate_with(RoundingProbe(d), d, sc, ftc=mode, backend="probe"), d))
            assert 0 < reference < LIMIT / 1000 and 0 < rounding < LIMIT / 1000, (sc.name, mode, reference, rounding)
