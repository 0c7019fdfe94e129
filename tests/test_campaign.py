"""The fault-scenario campaign (issue 5): compensation is never worse than none on tracking RMS."""
from __future__ import annotations

import pytest

from mmdesign.campaign import campaign_cases, report_markdown, run_campaign

from .conftest import ROOT, SHIPPED

pytestmark = pytest.mark.slow  # runs the campaigns


@pytest.fixture(scope="module")
def results(designs):
    return {name: run_campaign(designs[name]) for name in SHIPPED}


@pytest.mark.parametrize("name", SHIPPED)
def test_campaign_covers_the_required_cases(designs, name):
    cases = {sc.name: sc for sc, _ in campaign_cases(designs[name])}
    shapes = {sc.fault.shape for sc in cases.values() if sc.fault}
    assert {"step", "ramp", "sine", "intermittent"} <= shapes
    assert len({sc.noise_std for sc in cases.values()} - {0.0}) >= 3
    assert any(sc.x0 is not None for sc in cases.values())
    change = [k for k, _ in designs[name].spec.scenarios[0].reference if k > 0][0]
    assert cases["fault_at_reference_change"].fault.start == change


@pytest.mark.parametrize("name", SHIPPED)
def test_compensation_is_never_worse_than_none(results, name):
    for r in results[name]:
        assert r.rms_ftc <= r.rms_nominal, r
        assert r.peak_ftc <= r.peak_nominal, r


def test_report_lists_every_case(results):
    flat = [r for rs in results.values() for r in rs]
    text = report_markdown(flat, "campaign")
    for r in flat:
        assert f"| {r.case} |" in text and f"campaign/{r.spec}_{r.case}.png" in text


def test_committed_campaign_report_is_current(results, plant_campaign, gated_reactor):
    """docs/campaign.md is written by `make campaign`; it must match a fresh run of both parts."""
    from mmdesign.campaign import plant_report_markdown

    flat = [r for rs in results.values() for r in rs]
    plant_part = plant_report_markdown(list(plant_campaign.values()), gated_reactor[0].spec, "campaign")
    from mmdesign.campaign_report import STUDIES_HEADING

    from mmdesign.campaign_baseline import BEFORE_AFTER_HEADING

    committed = (ROOT / "docs" / "campaign.md").read_text()
    # the supervisor's before/after table and the Monte Carlo studies follow
    scenario_part = committed.split("\n" + STUDIES_HEADING)[0].split("\n" + BEFORE_AFTER_HEADING)[0]
    assert scenario_part.rstrip("\n") + "\n" == \
        "\n".join([report_markdown(flat, "campaign"), plant_part]).rstrip("\n") + "\n"
