"""Smoke version of ``make bench`` (bench/run.py) at a tiny size, so that the bench cannot rot.

No timed assertions: instruction counts (callgrind, repeatable) and correctness only.
"""
from __future__ import annotations

import numpy as np
import pytest

from .conftest import require_tool

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::DeprecationWarning")]  # slow: runs the benchmarks


@pytest.fixture(scope="module")
def step_result(tmp_path_factory):
    require_tool("gcc", "valgrind")
    from bench.run import bench_step
    from bench.synth import synthetic_spec, with_synthesis

    spec = with_synthesis(synthetic_spec(2, steps=300), "lmi_reduced")
    return bench_step(spec, tmp_path_factory.mktemp("bench"), timing=False)


def test_synthetic_specs_are_validated_like_user_specs():
    from bench.synth import rho_max, synthetic_spec, synthetic_yaml
    from mmdesign.spec import parse_spec

    spec = synthetic_spec(4)
    assert spec.Nm == 4 and spec.orders == (4, 4, 4, 4)
    assert spec.observer.decay_rate < (1 - rho_max(spec) ** 2) / 2
    assert parse_spec(synthetic_yaml(4)).partial_models[0].A.tolist() == spec.partial_models[0].A.tolist()


def test_casadi_peer_reproduces_our_outputs(step_result):
    m = step_result.match
    assert m.ok, m
    assert m.samples == 300 and m.active_mismatches == 0 and m.status_mismatches == 0


def test_instruction_counts_and_lower_bound_ratio(step_result):
    r = step_result
    assert r.ours > 0 and r.peer > 0
    assert r.ours < r.peer, "the generated step must execute fewer instructions than CasADi's code"
    assert r.count == {"madd": r.count["madd"], "exp": 2}
    assert 0 < r.bound <= r.ours, "a lower bound cannot exceed what an implementation executes"
    assert np.isfinite(r.lb_ratio) and r.lb_ratio >= 1.0
    assert 20 < r.exp_instructions < 500  # one libm exp call, measured under callgrind


def test_structural_count_of_the_numerical_example(designs):
    from bench.lower_bound import structural_count
    from mmdesign.codegen import (PER_MODEL_BUMPLESS, PER_MODEL_CRITERION, PER_MODEL_FIXED, PER_SAMPLE_FIXED,
                                  operation_count)

    d = designs["numerical"]
    assert np.all(d.observer.Kbar != 0.0) and np.all(d.bank[0].k_x != 0.0) and np.all(d.bank[1].k_x != 0.0)
    # model 1: A 4, B 2, C 2 x 2, k_x 2, K-bar 2; model 2: A 9, B 3, C (one zero) 2 x 2, k_x 3, K-bar 3
    # the default supervisor: activation (1 - mu_i per model) and bumpless (back-calculation per model)
    assert (d.spec.supervisor.criterion, d.spec.supervisor.transfer) == ("activation", "bumpless")
    per_model = PER_MODEL_FIXED + PER_MODEL_CRITERION["activation"] + PER_MODEL_BUMPLESS
    expected = (4 + 2 + 4 + 2 + 2) + (9 + 3 + 4 + 3 + 3) + 2 * per_model + PER_SAMPLE_FIXED + 1
    assert structural_count(d) == operation_count(d) == {"madd": expected, "exp": 2}


def test_reduced_synthesis_is_certified_and_keeps_the_decay_rate(designs):
    from bench.synth import synthetic_spec, with_synthesis
    from mmdesign.pipeline import design
    from mmdesign.design.uimo import largest_feasible
    from mmdesign.design.uimo_fast import solve_lmi_reduced

    d = design(with_synthesis(synthetic_spec(3), "lmi_reduced"))
    assert d.observer.synthesis == "lmi_reduced" and d.certificate.lmi_min_eig > 0
    X = d.observer.X
    mask = np.zeros(X.shape, dtype=bool)
    for b in d.mm.blocks:
        mask[b, b] = True
    mask[-1, -1] = True
    assert np.all(X[~mask] == 0.0)  # block-diagonal X-bar
    assert np.any(d.observer.W != 0.0)  # W-bar is free, not forced to zero
    best = largest_feasible(designs["numerical"].mm, solve_lmi_reduced)
    assert abs(best.alpha - designs["numerical"].observer.alpha) <= 2e-5  # same 'max' as the plain LMIs


def test_design_runs_in_a_subprocess_with_its_peak_memory():
    from bench.design_bench import run_design

    r = run_design("synth2", "lmi_reduced", timeout_s=120)
    assert r.status == "ok", r
    assert r.peak_mb and r.peak_mb > 10 and r.info["X_block_diagonal"]
    t = run_design("synth2", "lmi", timeout_s=0.0)  # ended at the first poll, before the imports finish
    assert t.status == "timeout" and t.time_text().startswith(">")


def test_bench_report_is_written(tmp_path):
    require_tool("gcc", "valgrind")
    from bench.run import main

    out = tmp_path / "benchmarks.md"
    assert main(["--smoke", "--no-timing", "--out", str(out)]) == 0
    text = out.read_text()
    for heading in ("## Machine", "## Controller step", "## Design time and memory", "## Reference simulation",
                    "## Targets"):
        assert heading in text
    assert "| synth2 | 2 | 8 |" in text


def test_campaign_bench_runs_at_smoke_size(tmp_path):
    """bench/campaign_bench.py end to end at a tiny size: the compiled loop against the Python loop, the
    1- and 2-worker LocalCluster runs (byte-identical rows) and the section it writes into a report."""
    require_tool("gcc")
    from bench.campaign_bench import HEADING, main

    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\n## Other\n\nkept\n")
    assert main(["--smoke", "--into", str(doc)]) == 0
    text = doc.read_text()
    assert "## Other\n\nkept" in text and text.count(HEADING) == 1
    section = text[text.index(HEADING):]
    assert "results.csv byte-identical: yes" in section
    rows = [line for line in section.splitlines() if line.startswith("| ") and "target" not in line]
    assert len(rows) == 3  # throughput, 10^4-run campaign, scaling: each with its measured value
    ratio = float(section.split("samples/s**: **")[1].split("x**")[0])
    assert ratio > 1.0  # the compiled loop is faster than the Python loop even at smoke size
