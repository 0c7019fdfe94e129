"""plant.uncertainty: the distributions, their located problems, and plants drawn from them."""
from __future__ import annotations


import numpy as np
import pytest

from mmdesign.plant import NonlinearPlant, parse_plant
from mmdesign.uncertainty import Normal, Uniform, draw_plant, parameter_values

from .conftest import SPECS, run_cli
from .test_plant import SMALL, _line_of, _problems

UNCERTAIN = SMALL.replace("  input: u\n", "  uncertainty:\n    tau: [80.0, 120.0]\n"
                                           "    k: {normal: [2.0, 0.2], clip: [1.5, 2.5]}\n  input: u\n")
DEPENDENT = UNCERTAIN.replace("    k: 2.0\n", "    k: 2.0\n    k2: 2*k + tau\n")


def test_both_forms_are_read_in_order():
    p = parse_plant(UNCERTAIN)
    assert p.uncertainty == (("tau", Uniform(80.0, 120.0)), ("k", Normal(2.0, 0.2, (1.5, 2.5))))


def test_shipped_reactor_plants_declare_the_issue_16_ranges():
    for name in ("reactor_plant.yaml", "reactor_identified.yaml"):
        p = parse_plant((SPECS / name).read_text())
        u = dict(p.uncertainty)
        nominal = dict(p.parameters)
        for key in ("hA_i0", "A_o"):
            lo, hi = u[key].bounds
            assert lo <= 0.8 * nominal[key] + 1e-12 and hi >= 1.2 * nominal[key] - 1e-12, (name, key)
        assert u["Qr_ref"].bounds[0] <= 10.0 and u["Qr_ref"].bounds[1] >= 25.0


def test_draws_are_reproducible_within_bounds_and_change_the_plant():
    p = parse_plant(UNCERTAIN)
    a, va = draw_plant(p, 7)
    b, vb = draw_plant(p, 7)
    c, vc = draw_plant(p, 8)
    assert va == vb and va != vc and a == b
    many = [draw_plant(p, s)[1] for s in range(300)]
    taus = np.array([v["tau"] for v in many])
    ks = np.array([v["k"] for v in many])
    assert taus.min() >= 80.0 and taus.max() <= 120.0 and taus.std() > 5.0
    assert ks.min() >= 1.5 and ks.max() <= 2.5 and abs(ks.mean() - 2.0) < 0.05
    # the drawn plant's dynamics follow the draw: the steady state of x1 is k u
    x = NonlinearPlant(a, 1.0).steady_state(1.0)
    assert x[0] == pytest.approx(va["k"], rel=1e-9)


def test_dependent_parameters_are_re_evaluated_per_draw():
    p = parse_plant(DEPENDENT)
    q, v = draw_plant(p, 3)
    values = dict(q.parameters)
    assert values["k2"] == pytest.approx(2 * v["k"] + v["tau"], rel=1e-15)
    assert dict(p.parameters)["k2"] == 2 * 2.0 + 100.0
    # a parameter that is itself drawn keeps its draw even when written as an expression
    assert dict(parameter_values(p, {"k2": 5.0}))["k2"] == 5.0


def test_a_plant_without_uncertainty_is_unchanged():
    p = parse_plant(SMALL)
    assert draw_plant(p, 1) == (p, {})


@pytest.mark.parametrize("entry,message", [
    ("    taux: [80.0, 120.0]", "'taux' is not a parameter of the plant (did you mean 'tau'?)"),
    ("    tau: []", "is an empty range []"),
    ("    tau: [100.0, 100.0]", "is an empty range [100, 100] (low = high)"),
    ("    tau: [120.0, 80.0]", "low 120 > high 80"),
    ("    tau: [80.0, .inf]", "is not finite (inf)"),
    ("    tau: [.nan, 1.0]", "is not finite (nan)"),
    ("    tau: [1.0, 2.0, 3.0]", "has 3 entries"),
    ("    tau: 80.0", "is 80.0"),
    ("    tau: {normal: [100.0, 0.0]}", "std is 0"),
    ("    tau: {normal: [100.0, -1.0]}", "std is -1"),
    ("    tau: {normal: [.nan, 1.0]}", "is not finite (nan)"),
    ("    tau: {normal: [100.0, 1.0], clip: [120.0, 80.0]}", "low 120 > high 80"),
    ("    tau: {normal: [100.0, 1.0], clip: [110.0, 120.0]}", "does not contain the mean 100"),
    ("    tau: {normal: [100.0, 1.0], clamp: [80.0, 120.0]}", "unknown key 'clamp' (did you mean 'clip'?)"),
    ("    tau: {uniform: [80.0, 120.0]}", "unknown key 'uniform'"),
    ("    tau: {clip: [80.0, 120.0]}", "has no 'normal: [mean, std]'"),
])
def test_bad_entries_are_one_located_problem_each(entry, message):
    text = SMALL.replace("  input: u\n", f"  uncertainty:\n{entry}\n  input: u\n")
    problems = _problems(text)
    assert len(problems) == 1, problems
    (p,) = problems
    assert message in p.message, p
    assert p.line == _line_of(text, entry.strip()) and p.col > 0
    assert p.path.startswith("plant.uncertainty.tau")


def test_two_bad_entries_are_two_lines():
    text = SMALL.replace("  input: u\n", "  uncertainty:\n    tau: [2.0, 1.0]\n    q: [0.0, 1.0]\n  input: u\n")
    problems = _problems(text)
    assert sorted(p.line for p in problems) == [_line_of(text, "tau: [2.0"), _line_of(text, "q: [0.0")]


def test_check_reports_one_line_and_exit_2(tmp_path):
    spec = (SPECS / "reactor_plant.yaml").read_text().replace("Qr_ref: [10.0, 25.0]", "Qr_ref: [25.0, 10.0]")
    path = tmp_path / "bad.yaml"
    path.write_text(spec)
    res = run_cli("check", path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    line = _line_of(spec, "Qr_ref: [25.0, 10.0]")
    assert lines[0].startswith(f"{path}:{line}:") and "plant.uncertainty.Qr_ref: low 25 > high 10" in lines[0]
