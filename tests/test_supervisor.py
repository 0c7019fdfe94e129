"""The switching supervisor (docs/method.md, "Supervisor"): the zone's controller applied, bumpless,
tracking kept; the criterion and transfer keys; the same supervisor in the C."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mmdesign.errors import SpecError
from mmdesign.reference import simulate
from mmdesign.spec import load_spec, parse_spec
from mmdesign.switching import CRITERIA, TRANSFERS, of_run, settled_mask

from .conftest import ROOT, SPECS, require_tool, run_cli

BUMP = 0.01  # of u_max - u_min: the largest |u_new(k) - u_old(k)| at a switch
DOMINANT = 0.9  # share of the settled samples on argmax mu(u(k-1))


def with_supervisor(spec, **kw):
    return dataclasses.replace(spec, supervisor=dataclasses.replace(spec.supervisor, **kw))


def today(spec):
    """The supervisor before this change: the paper's (50)-(51) on one shared integrator."""
    return with_supervisor(spec, criterion="fictitious_reference", transfer="none")


# --------------------------------------------------------------------------- spec keys

BASE = (SPECS / "reactor.yaml").read_text()
SUP_LINE = next(line for line in BASE.splitlines() if line.startswith("supervisor:"))


def _with(sup: str) -> str:
    return BASE.replace(SUP_LINE, f"supervisor: {sup}")


def _problems(text: str) -> list:
    with pytest.raises(SpecError) as exc:
        parse_spec(text, "s.yaml")
    return exc.value.problems


def test_every_criterion_and_transfer_reads():
    for crit in CRITERIA:
        for tr in TRANSFERS:
            keys = "zeta: 1.0, beta: 1.0, delta: 0.1, " if crit in ("prediction", "fictitious_reference") else ""
            spec = parse_spec(_with(f"{{criterion: {crit}, transfer: {tr}, {keys}}}"), "s.yaml")
            assert (spec.supervisor.criterion, spec.supervisor.transfer) == (crit, tr)


def test_default_criterion_and_transfer():
    spec = parse_spec(_with("{}"), "s.yaml")
    assert (spec.supervisor.criterion, spec.supervisor.transfer) == ("activation", "bumpless")


def test_unknown_criterion_is_located():
    (p,) = _problems(_with("{criterion: fictitous_reference}"))
    assert p.path == "supervisor.criterion" and "did you mean 'fictitious_reference'" in p.message
    assert p.line == BASE.splitlines().index(SUP_LINE) + 1


def test_a_key_the_criterion_does_not_use_is_refused():
    (p,) = _problems(_with("{criterion: activation, zeta: 1.0}"))
    assert p.path == "supervisor.zeta" and "not used by criterion 'activation'" in p.message
    assert "prediction" in p.expected and "fictitious_reference" in p.expected
    (p,) = _problems(_with("{criterion: blend, hysteresis: 0.1}"))
    assert p.path == "supervisor.hysteresis" and "'blend'" in p.message
    found = _problems(_with("{zeta: 1.0, beta: 1.0, delta: 0.1}"))  # the default does not use them
    assert sorted(p.path for p in found) == ["supervisor.beta", "supervisor.delta", "supervisor.zeta"]
    assert all("(the default)" in p.message for p in found)


def test_a_criterion_without_its_keys_is_refused():
    found = _problems(_with("{criterion: prediction, zeta: 1.0}"))
    assert sorted(p.path for p in found) == ["supervisor.beta", "supervisor.delta"]


def test_unknown_transfer_is_refused():
    (p,) = _problems(_with("{transfer: smooth}"))
    assert p.path == "supervisor.transfer" and "'bumpless' or 'none'" in p.expected


@pytest.mark.parametrize("sup,key", [("{criterion: activation, delta: 0.1}", "supervisor.delta"),
                                     ("{criterion: argmin_mu}", "supervisor.criterion")])
def test_cli_exit_2_with_one_located_line(tmp_path, sup, key):
    bad = tmp_path / "bad.yaml"
    bad.write_text(_with(sup))
    line_no = BASE.splitlines().index(SUP_LINE) + 1
    for verb in (["check"], ["design", "--out", tmp_path / "d"]):
        r = run_cli(verb[0], bad, *verb[1:], cwd=ROOT)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"{bad}:{line_no}:") and key in lines[0], lines
        assert "Traceback" not in r.stderr and not (tmp_path / "d").exists()


def test_reference_ramp_reads_and_is_linear():
    spec = load_spec(SPECS / "reactor.yaml")
    y = spec.scenarios[0].reference_signal()
    assert y[0] == 0.0 and y[120] == pytest.approx(28.0) and y[250] == pytest.approx(35.0)
    assert np.all(np.diff(y[:251]) > 0) and np.all(y[251:600] == 35.0) and np.all(y[600:] == 12.0)
    (p,) = _problems(BASE.replace("[[0, 0.0], [1, 28.0, 120]", "[[0, 0.0, 5], [1, 28.0, 120]", 1))
    assert p.path == "scenarios[0].reference[0][2]" and "no earlier value" in p.message


# --------------------------------------------------------------------------- shipped specs, default

@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_default_supervisor_follows_the_zones_bumpless(specs, designs, name):
    """Noise-free, default supervisor: the dominant model's controller on >= 90% of the settled
    samples, at least two switches (both examples cross zones), and every switch bumpless."""
    d = designs[name]
    assert d.spec.supervisor.criterion == "activation" and d.spec.supervisor.transfer == "bumpless"
    span = d.spec.controller.u_max - d.spec.controller.u_min
    for sc in (s for s in d.spec.scenarios if s.noise_std == 0.0):
        tr = simulate(d, sc, d.spec.compensation)
        sw = of_run(d, tr)
        assert sw.dominant_share >= DOMINANT, (sc.name, sw)
        assert sw.switches >= 2, (sc.name, sw)
        assert sw.max_bump <= BUMP * span, (sc.name, sw)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["numerical"])  # reactor: slower by design, see docs/method.md "Supervisor"
def test_settled_tracking_no_worse_than_the_locked_in_supervisor(specs, designs, name):
    """After every reference change has settled, the default tracks at least as well as the
    supervisor it replaces (the paper's (50)-(51) on a shared integrator), on every scenario and mode
    without its fault (with the fault, the recovery is compared in the campaign table).
    Below 1e-5 of the reference's size both loops are at their residual convergence, not compared."""
    from mmdesign.pipeline import design

    d, old = designs[name], design(today(specs[name]))
    for sc in (dataclasses.replace(s, fault=None) for s in d.spec.scenarios):
        for mode in ("always", "off"):
            new_tr, old_tr = simulate(d, sc, mode), simulate(old, sc, mode)
            mask = settled_mask(sc.reference_signal(), d.spec.detector.settle)
            rms = lambda tr: float(np.sqrt(np.mean((tr.y_true - tr.y_ref)[mask] ** 2)))  # noqa: E731
            floor = 1e-5 * float(np.max(np.abs(sc.reference_signal())))
            assert rms(new_tr) <= max(rms(old_tr), floor), (sc.name, mode, rms(new_tr), rms(old_tr))


def test_reactor_heating_overshoot_at_most_half_a_kelvin(designs):
    d = designs["reactor"]
    for sc in d.spec.scenarios:
        for mode in ("always", "off"):
            tr = simulate(d, sc, mode)
            heating = slice(0, sc.fault.start)  # the ramp and the hold up to the fault
            assert np.max(tr.y_true[heating]) - 35.0 <= 0.5, (sc.name, mode)
            assert np.max(tr.u[:250]) < d.spec.controller.u_max  # the ramp does not saturate the heater


def test_bumpless_transfer_is_what_removes_the_bump(specs, designs):
    """The same switching rule with one shared integrator (transfer: none) switches with a bump."""
    from mmdesign.pipeline import design

    d = designs["reactor"]
    sc = d.spec.scenarios[0]
    span = d.spec.controller.u_max - d.spec.controller.u_min
    bumpy = of_run(d, simulate(design(with_supervisor(specs["reactor"], transfer="none")), sc))
    smooth = of_run(d, simulate(d, sc))
    assert bumpy.switches >= 1 and bumpy.max_bump > BUMP * span > smooth.max_bump


# --------------------------------------------------------------------------- C == Python

@pytest.mark.slow
@pytest.mark.parametrize("criterion", CRITERIA)
@pytest.mark.parametrize("transfer", TRANSFERS)
def test_c_supervisor_matches_python(specs, criterion, transfer):
    """Every rule and transfer in the generated C: 1e-9 and `active` identical on every scenario and mode.
    On the reactor with one integral weight for the bank: with the shipped, faster controller 1,
    `fictitious_reference` amplifies a change of the reference 1e8-fold along the run and `blend` with
    `transfer: none` is in a limit cycle, loops that verify refuses to compare sample by sample
    (docs/method.md, "Supervisor"); the default rule on the shipped reactor is verified by make generate."""
    require_tool("gcc")
    from mmdesign.pipeline import design
    from mmdesign.verify import verify_design

    q = next(line for line in BASE.splitlines() if line.strip().startswith("Q:"))
    one_weight = parse_spec(BASE.replace(q, "  Q: {state: 0.01, integral: 1.0e-6}"), "reactor.yaml")

    kw: dict = {"criterion": criterion, "transfer": transfer}
    if criterion == "blend":
        kw.update(hysteresis=0.0, dwell=0)
    elif criterion in ("prediction", "fictitious_reference"):
        kw.update(zeta=1.0, beta=0.5, delta=0.2)
    report = verify_design(design(with_supervisor(one_weight, **kw)))
    assert report.ok, report.text()
    assert all(r.active_mismatches == 0 and r.ties_excused == 0 for r in report.runs), report.text()


# --------------------------------------------------------------------------- zones.yaml, random and perturbed plants

ZONE_SETTLE = 150  # samples after a reference change before a zone counts as settled


def zone_figures(d, tr) -> list[tuple[float, float, float]]:
    """(zone reference, settled tracking RMS / |reference|, u peak-to-peak / input range) per settled level."""
    span = d.spec.controller.u_max - d.spec.controller.u_min
    mask = settled_mask(tr.y_ref, ZONE_SETTLE)
    out = []
    for level in np.unique(tr.y_ref[mask]):
        m = mask & (tr.y_ref == level)
        rms = float(np.sqrt(np.mean((tr.y_true[m] - level) ** 2)))
        out.append((float(level), rms / abs(level), float(np.ptp(tr.u[m])) / span))
    return out


def assert_zones_followed(d, tr, levels: int = 3, bump: float = BUMP) -> None:
    span = d.spec.controller.u_max - d.spec.controller.u_min
    sw = of_run(d, tr)
    figures = zone_figures(d, tr)
    assert len(figures) >= levels, figures
    for level, rel_rms, rel_pp in figures:
        assert rel_rms <= 0.01 and rel_pp <= 0.01, (level, rel_rms, rel_pp)  # tracked, no limit cycle
    assert sw.switches >= 2 and sw.dominant_share >= DOMINANT, sw
    assert sw.max_bump <= bump * span, sw


@pytest.fixture(scope="module")
def zones(design_of):
    return design_of("zones")


def test_zones_spec_spreads_the_gains_tenfold():
    gains = [float(m.C @ np.linalg.solve(np.eye(m.n) - m.A, m.B)) for m in load_spec(SPECS / "zones.yaml").partial_models]
    assert max(gains) / min(gains) >= 10.0


@pytest.mark.slow
def test_zones_every_zone_tracked_and_switches_bumpless(zones):
    tr = simulate(zones, zones.spec.scenario("staircase"))
    assert_zones_followed(zones, tr)
    assert set(np.unique(tr.active)) == {0, 1, 2}


@pytest.mark.slow
def test_zones_one_fixed_controller_fails_somewhere(specs, zones):
    """The supervisor it replaces stays on controller 0, which is 25 times too aggressive in the high-gain
    zone: a zone is not tracked to 1%, or u cycles over more than 1% of its range."""
    from mmdesign.pipeline import design

    old = design(with_supervisor(today(zones.spec), zeta=1.0, beta=1.0, delta=0.1))
    tr = simulate(old, old.spec.scenario("staircase"))
    assert of_run(old, tr).switches == 0
    assert any(rel_rms > 0.01 or rel_pp > 0.01 for _, rel_rms, rel_pp in zone_figures(old, tr))


def random_zone_spec(rng: np.random.Generator) -> str:
    """Three first-order zones with random poles and gains spread 10x to 30x; the LQ integral weights
    follow the rule of zones.yaml (about 0.05 / g_i^2) and the reference is built from the static map."""
    spread = rng.uniform(10.0, 30.0)
    gains = np.sort(np.exp(rng.uniform(np.log(0.1), np.log(0.5))) * spread ** np.array([0.0, rng.uniform(0.35, 0.65), 1.0]))
    poles = rng.uniform(0.75, 0.92, 3)
    centers = np.array([2.0, 6.0, 10.0])
    sigma = 3.0

    def y_of(u: float) -> float:
        dist = (u - centers) ** 2 / sigma**2
        mu = np.exp(-(dist - dist.min()))
        return float(mu @ gains * u / mu.sum())

    y_low, y_b1, y_mid, y_b2, y_high = (y_of(u) for u in (1.5, 4.0, 6.0, 8.0, 10.5))
    models = "\n".join(f"  - {{A: [[{a:.6f}]], B: [[{g * (1 - a):.6f}]], C: [[1.0]]}}" for a, g in zip(poles, gains))
    q = ", ".join(f"{{state: 1.0, integral: {0.05 / g**2:.6g}}}" for g in gains)
    ref = (f"[[0, {y_low:.6g}], [400, {0.6 * y_b1 + 0.4 * y_low:.6g}, 50], [450, {1.4 * y_b1 - 0.4 * y_low:.6g}, 250], "
           f"[700, {y_mid:.6g}, 50], [1100, {0.75 * y_b2:.6g}, 60], [1160, {1.25 * y_b2:.6g}, 300], [1460, {y_high:.6g}, 80]]")
    return f"""name: rndzones
sampling_time: 1.0
partial_models:
{models}
activation: {{variable: u, centers: {centers.tolist()}, sigma: {sigma}}}
fault: {{F: 1.0}}
observer: {{decay_rate: max}}
controller: {{Q: [{q}], R: 1.0, u_min: 0.0, u_max: 12.0, u_initial: 0.0}}
supervisor: {{hysteresis: 0.2, dwell: 5}}
scenarios:
  - {{name: up, steps: 1800, reference: {ref}}}
"""


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_random_zone_plants_are_followed(seed):
    """Plants the spec was not tuned on: random poles and gains, the default supervisor."""
    from mmdesign.pipeline import design

    d = design(parse_spec(random_zone_spec(np.random.default_rng(500 + seed)), "rnd.yaml"))
    assert_zones_followed(d, simulate(d, d.spec.scenarios[0]))


@pytest.mark.slow
def test_zones_on_a_perturbed_plant(zones):
    """The plant's poles moved by +-0.01 and its DC gains off by +11% / -25% / +16%: the controller still
    follows the zones (as many switches as on its own plant) and tracks every one of them offset-free; the
    bumps grow with the mismatch (1.2% of the range here, measured), so they are held to 2%. Compensation off: with it on, the fault estimate
    absorbs the model error and the loop tracks the model, not the plant (docs/method.md, "Limits")."""
    from mmdesign.pipeline import design
    from mmdesign.reference import MultimodelPlant

    spec = zones.spec
    models = tuple(dataclasses.replace(m, A=m.A + da, B=m.B * fb)
                   for m, da, fb in zip(spec.partial_models, (0.01, -0.01, 0.01), (1.0, 0.8, 1.1)))
    plant = MultimodelPlant(design(dataclasses.replace(spec, partial_models=models)))
    tr = simulate(zones, spec.scenario("staircase"), ftc="off", plant=plant)
    assert_zones_followed(zones, tr, bump=2 * BUMP)
    assert of_run(zones, tr).switches == of_run(zones, simulate(zones, spec.scenario("staircase"), ftc="off")).switches


def test_a_reference_replaced_without_its_ramps_is_piecewise_constant(specs):
    sc = specs["reactor"].scenarios[0]
    assert sc.ramps == (0, 120, 130, 0)
    steps = dataclasses.replace(sc, reference=tuple((k, float(k % 7)) for k in range(20)))
    y = steps.reference_signal()
    assert np.all(np.isfinite(y)) and y[5] == 5.0 and y[19] == 5.0 and np.all(y[20:] == 5.0)


# --------------------------------------------------------------------------- design / simulate print the shares

def _shares(stdout: str) -> list[float]:
    import re

    line = next(x for x in stdout.splitlines() if x.startswith("applied controller"))
    return [float(v) / 100 for v in re.findall(r"\b\d+ (\d+\.\d)%", line)]


def test_design_prints_the_shares_and_warns_about_a_controller_never_applied(designs, tmp_path, capsys):
    """The reactor's scenarios never reach the zone of controller 2 (center 210 W): design says so on
    stderr, in one line naming it; the shares on stdout are those of the runs."""
    from mmdesign.cli import main

    assert main(["design", str(SPECS / "reactor.yaml"), "--out", str(tmp_path / "d")]) == 0
    out, err = capsys.readouterr()
    d = designs["reactor"]
    runs = [of_run(d, simulate(d, sc, d.spec.compensation)) for sc in d.spec.scenarios]
    expected = [np.mean([r.shares[i] for r in runs]) for i in range(d.mm.Nm)]  # the scenarios are equally long
    assert _shares(out) == pytest.approx(expected, abs=1e-3)
    never = [i for i, s in enumerate(expected) if s == 0.0]
    lines = err.strip().splitlines()
    assert never and len(lines) == len(never)
    for i, line in zip(never, lines):
        assert line.startswith(f"warning: controller {i} (partial model {i})") and "never applied" in line
        assert "step_fault, noisy_mismatch" in line


@pytest.mark.slow  # designs the numerical example (decay_rate: max, a bisection)
def test_design_of_a_spec_whose_controllers_are_all_applied_prints_shares_only(tmp_path, capsys):
    from mmdesign.cli import main

    assert main(["design", str(SPECS / "numerical.yaml"), "--out", str(tmp_path / "d")]) == 0
    out, err = capsys.readouterr()
    shares = _shares(out)
    assert len(shares) == 2 and min(shares) > 0.0 and sum(shares) == pytest.approx(1.0, abs=2e-3)
    assert err == ""


@pytest.mark.slow  # designs zones twice (the fixture and the CLI)
def test_simulate_warns_only_about_a_controller_that_no_scenario_applies(zones, tmp_path, capsys):
    """A scenario that stays in zone 0 prints 0% for controllers 1 and 2 but no warning: the staircase
    applies them. The reactor's controller 2 is applied in no scenario: simulate warns."""
    from mmdesign.cli import main

    low = zones.spec.scenario("staircase").reference[0][1]
    text = (SPECS / "zones.yaml").read_text() + f"  - {{name: low, steps: 300, reference: [[0, {low}]]}}\n"
    spec = tmp_path / "zones.yaml"
    spec.write_text(text)
    assert main(["simulate", str(spec), "--scenario", "low", "--out", str(tmp_path / "low.csv")]) == 0
    out, err = capsys.readouterr()
    assert _shares(out)[1:] == [0.0, 0.0] and "of low:" in out and err == ""
    assert main(["simulate", str(SPECS / "reactor.yaml"), "--out", str(tmp_path / "r.csv")]) == 0
    out, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert line.startswith("warning: controller 2 ") and "never applied in any scenario" in line


# --------------------------------------------------------------------------- reactor_identified, its plant, perturbed

def _assert_follows(d, tr, name):
    span = d.spec.controller.u_max - d.spec.controller.u_min
    sw = of_run(d, tr)
    assert sw.switches >= 2 and sw.dominant_share >= DOMINANT and sw.max_bump <= BUMP * span, (name, sw)


@pytest.mark.slow
def test_identified_reactor_follows_the_zones_on_the_multimodel_and_on_its_plant(gated_reactor):
    d, plant = gated_reactor
    assert d.spec.supervisor.criterion == "activation" and d.spec.supervisor.transfer == "bumpless"
    for sc in (s for s in d.spec.scenarios if s.noise_std == 0.0):
        _assert_follows(d, simulate(d, sc, d.spec.compensation), sc.name)
        _assert_follows(d, simulate(d, sc, d.spec.compensation, plant=plant), f"{sc.name} on the plant")


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_identified_reactor_follows_the_zones_on_a_perturbed_plant(gated_reactor, scale):
    """Every uncertain parameter of the plant (hA_i0, A_o, Qr_ref) moved by -10% / +10%: a plant the
    identification never saw; the supervisor still switches, on the dominant model, bumpless."""
    from mmdesign.plant import NonlinearPlant
    from mmdesign.uncertainty import with_parameters

    d, _ = gated_reactor
    nominal = dict(d.spec.plant.parameters)
    moved = {name: scale * nominal[name] for name, _ in d.spec.plant.uncertainty}
    plant = NonlinearPlant(with_parameters(d.spec.plant, moved), d.spec.sampling_time)
    for mode in ("off", d.spec.compensation):
        _assert_follows(d, simulate(d, d.spec.scenarios[0], mode, plant=plant), f"x{scale} {mode}")


def test_simulate_warns_when_the_supervisor_chatters_on_a_zone_boundary(tmp_path):
    """A new user's motor held on the stiction/mixed boundary with noise (tests/data/motor_boundary.yaml):
    with no hysteresis and no dwell the supervisor switches hundreds of times, and simulate says so and
    what to raise; with the hysteresis and dwell that user shipped it switches twice and is silent."""
    from mmdesign.switching import chattering

    src = ROOT / "tests" / "data" / "motor_boundary.yaml"
    res = run_cli("simulate", src, "--out", tmp_path / "a.csv")
    assert res.returncode == 0, res.stderr
    warned = [ln for ln in res.stderr.splitlines() if "the supervisor switched" in ln]
    assert len(warned) == 1 and "raise supervisor.hysteresis (now 0) or supervisor.dwell (now 0)" in warned[0]
    switches = int(warned[0].split("switched ")[1].split(" ")[0])
    assert chattering(switches, 1000) and switches > 100
    calm = tmp_path / "calm.yaml"
    calm.write_text(src.read_text().replace("{hysteresis: 0.0, dwell: 0}", "{hysteresis: 0.2, dwell: 10}"))
    res = run_cli("simulate", calm, "--out", tmp_path / "b.csv")
    assert res.returncode == 0 and "the supervisor switched" not in res.stderr, res.stderr
    assert not chattering(10, 100) and not chattering(20, 1000) and chattering(21, 1000)



# --------------------------------------------------------------------------- retuned reactor_plant, its linearisation

@pytest.mark.slow
@pytest.mark.parametrize("name", ["reactor_plant", "reactor_linearized"])
def test_retuned_paper_and_jacobian_reactors_are_no_worse_than_as_shipped_before(name):
    """docs/campaign.md, "Supervisor: before and after": every row of reactor_plant.yaml (its per-zone
    integral weights and hysteresis 0.5) and of reactor_linearized.yaml (which linearize writes with
    them) is no worse than the spec as shipped before with the locked-in supervisor, on the multimodel and
    on the plant; on the plant, gated, the 3 K step is detected in the sample it appears."""
    from mmdesign.campaign_baseline import compare
    from mmdesign.pipeline import design
    from mmdesign.plant import NonlinearPlant

    spec = load_spec(SPECS / f"{name}.yaml")
    before = load_spec(ROOT / "docs" / "campaign" / "before" / f"{name}.yaml")
    assert before.supervisor.criterion == "fictitious_reference" and before.supervisor.transfer == "none"
    plant = NonlinearPlant(spec.plant, spec.sampling_time)
    rows = compare(spec, plant, before)
    assert len(rows) == 12 and {r.plant for r in rows} == {"multimodel", "plant"}
    assert [(r.scenario, r.plant, r.mode, r.worse()) for r in rows if r.worse()] == []
    d = design(spec)
    for sc in spec.scenarios:
        tr = simulate(d, sc, "gated", plant=plant)
        assert tr.detected is not None and int(np.argmax(tr.detected > 0)) == sc.fault.start, sc.name


# --------------------------------------------------------------------------- numerical, reactor_identified, reactor: against the locked-in loop

def _before(name):
    """The spec as shipped before (docs/campaign/before/<name>.yaml), or None: the spec itself with the
    locked-in supervisor (campaign_baseline.before_spec)."""
    path = ROOT / "docs" / "campaign" / "before" / f"{name}.yaml"
    return load_spec(path) if path.is_file() else None


@pytest.fixture(scope="module")
def locked_reactor(gated_reactor):
    """The identified reactor's locked-in loop (its own spec with the locked-in supervisor, gated)."""
    from mmdesign.campaign_baseline import before_spec
    from mmdesign.pipeline import design

    d, _ = gated_reactor
    old = design(before_spec(d.spec, _before(d.spec.name)))
    assert old.detector is not None and old.spec.supervisor.criterion == "fictitious_reference"
    return old


@pytest.mark.slow
@pytest.mark.parametrize("name", ["numerical", "reactor_identified"])
def test_with_compensation_no_row_of_the_before_after_table_is_worse(request, design_of, name):
    """docs/campaign.md, "Supervisor: before and after": with compensation (always, gated), every scenario
    of the spec, on the multimodel and on its plant:, is no worse than the locked-in loop by the table's
    own rule (0.1%, campaign_baseline.worse). Without it, the rows after the fault are worse by design
    (docs/method.md, "Tracking before and after"); their run and settled figures are not."""
    from mmdesign.campaign_baseline import before_spec, compare
    from mmdesign.pipeline import design
    from mmdesign.plant import NonlinearPlant

    d = design_of(name)
    if name == "reactor_identified":
        old = request.getfixturevalue("locked_reactor")
        plant = NonlinearPlant(d.spec.plant, d.spec.sampling_time)
    else:
        old, plant = design(before_spec(d.spec, _before(name))), None
    rows = compare(d.spec, plant, _before(name), designs=(d, old))
    assert len(rows) == len(d.spec.scenarios) * (3 if d.detector is not None else 2) * (1 + (plant is not None))
    assert [(r.scenario, r.plant, r.mode, r.worse()) for r in rows if r.mode != "off" and r.worse()] == []
    assert [(r.scenario, r.plant, r.worse()) for r in rows
            if r.mode == "off" and set(r.worse()) - {"after fault"}] == []


@pytest.mark.slow
@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_fault_compensation_cases_no_worse_than_the_locked_in_loop(designs, name):
    """docs/campaign.md, "Fault compensation: before and after": on every case of the first tables the
    compensated figures (tracking RMS, peak deviation and f-hat RMS with FTC) are no worse than with the
    locked-in loop."""
    from mmdesign.campaign import run_campaign
    from mmdesign.campaign_baseline import CASE_FIGURES, before_spec, compare_cases
    from mmdesign.pipeline import design

    d = designs[name]
    span = max(abs(v) for _, v in d.spec.scenarios[0].reference)
    rows = compare_cases(run_campaign(design(before_spec(d.spec, _before(name)))), run_campaign(d), span)
    assert len(rows) == 9 and all(r.names == CASE_FIGURES for r in rows)
    compensated = {"tracking RMS, FTC", "peak deviation, FTC", "f-hat RMS"}
    assert [(r.case, r.worse(), r.before, r.after) for r in rows if compensated & set(r.worse())] == []


@pytest.mark.slow
def test_identified_reactor_detects_on_its_plant_as_the_locked_in_loop_does(gated_reactor, plant_campaign,
                                                                          locked_reactor):
    """The off / always / gated table on the nonlinear plant, run with the locked-in loop too: the gated
    detector detects every sensor fault no later and raises no more false alarms than the locked-in
    loop's (the tracking figures are in docs/campaign.md, "Fault compensation: before and after")."""
    from mmdesign.campaign import plant_cases, run_plant_campaign
    from mmdesign.campaign_baseline import compare_plant_cases

    d, plant = gated_reactor
    span = max(abs(v) for sc in plant_cases(d.spec) for _, v in sc.reference)
    rows = compare_plant_cases(run_plant_campaign(locked_reactor, plant), list(plant_campaign.values()), span)
    assert len(rows) == len(plant_campaign) and any(np.isfinite(r.after[-2]) for r in rows)
    assert [(r.case, r.mode, r.worse()) for r in rows
            if {"detection delay", "false alarms"} & set(r.worse())] == []


# --------------------------------------------------------------------------- the fault-compensation table, before and after

def test_the_compensation_table_marks_worse_by_the_before_after_rule():
    """One rule for both tables (campaign_baseline.worse): more than 0.1% above before and above 1e-5 of
    the reference's size; a detection lost on some seed is the worst delay; NaN (no such figure) is not."""
    from mmdesign.campaign import CaseResult, PlantCaseResult
    from mmdesign.campaign_baseline import CASE_FIGURES, cases_markdown, compare_cases, compare_plant_cases

    def case(name, rms_ftc, peak_ftc):
        return CaseResult("s", name, "what", rms_ftc, 0.1, peak_ftc, 0.1, 1e-3, 2, 1.0)

    before = [case("a", 0.0100, 1e-16), case("b", 0.0100, 1e-16)]
    after = [case("a", 0.01001, 2e-16), case("b", 0.01002, 1e-16)]  # a: +0.1% (not worse), b: +0.2%
    rows = compare_cases(before, after, 0.3)
    assert [r.worse() for r in rows] == [(), (CASE_FIGURES[0],)]  # the peaks are below the floor
    text = cases_markdown([("s", "After: x. Before: y.", rows)])
    assert "| b | 0.01 | 0.01002 | 0.1 | 0.1 |" in text and text.rstrip().endswith("| tracking RMS, FTC |")

    def plant(mode, delay, alarms, after_rms):
        return PlantCaseResult("step", "", mode, True, {"hold": 1.0}, after_rms, delay, alarms, 0.2, 3.0, 1.0)

    rows = compare_plant_cases([plant("gated", 2, 0, 0.5), plant("off", None, 0, 0.5)],
                               [plant("gated", None, 1, 0.5), plant("off", None, 0, 0.4)], 35.0)
    assert rows[0].names == ("RMS hold", "RMS after", "f-hat error", "detection delay", "false alarms")
    assert [r.worse() for r in rows] == [("detection delay", "false alarms"), ()]
    assert "| step | gated | 1 | 1 | 0.5 | 0.5 | 0.2 | 0.2 | 2 | not detected | 0 | 1 |" in cases_markdown(
        [("s", "", rows)])
