"""The design report: margins against python-control, the HTML as a browser and a parser see it,
the MISRA findings of every shipped spec, and traceability of the method's equations to the C."""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from mmdesign import misra
from mmdesign.analysis import loop_margins, loop_polynomials, run_metrics
from mmdesign.codegen import render
from mmdesign.trace import numbers, trace

from .conftest import ROOT, SPECS, require_module, require_tool

SPEC_FILES = sorted(p.name for p in (ROOT / "specs").glob("*.yaml"))


@pytest.fixture(scope="module")
def reactor_html(designs, tmp_path_factory):
    from mmdesign.report import render_report

    page = tmp_path_factory.mktemp("report") / "report.html"
    page.write_text(render_report(designs["reactor"]), encoding="utf-8")
    return page


def test_loop_polynomials_are_the_loop_transfer_function(designs):
    """n(z)/d(z) equals K (zI - A)^-1 B at points off the unit circle."""
    d = designs["numerical"]
    for i, b in enumerate(d.bank):
        num, den = loop_polynomials(d.mm.Aa[i], d.mm.Ba[i], b.K)
        for z in (0.3 + 0.4j, -1.7, 2.0j):
            direct = b.K @ np.linalg.solve(z * np.eye(len(b.K)) - d.mm.Aa[i], d.mm.Ba[i])
            assert np.polyval(num, z) / np.polyval(den, z) == pytest.approx(direct, rel=1e-12)


@pytest.mark.parametrize("name", ["numerical", "reactor"])
def test_margins_and_poles_agree_with_python_control(designs, name):
    """Gain and phase margins, their frequencies and the closed-loop poles of every local loop equal
    python-control's to 1e-9. python-control also counts the integrator's pole at z = 1 (w = 0) as a
    phase crossing and can miss the one at the Nyquist frequency; the gain margins are compared
    over the crossings both find away from w = 0."""  # noqa: D205
    control = require_module("control")
    d = designs[name]
    T = d.mm.T
    for i, b in enumerate(d.bank):
        A, B = d.mm.Aa[i], d.mm.Ba[i]
        ours = loop_margins(A, B, b.K, T)
        loop = control.ss(A, B.reshape(-1, 1), b.K.reshape(1, -1), 0.0, T)
        gm, pm, sm, w180, wc, ws = control.stability_margins(control.tf(loop), returnall=True)
        assert ours.phase_margin == pytest.approx(pm[np.argmin(np.abs(pm))], rel=1e-9, abs=1e-9)
        assert ours.gain_crossover == pytest.approx(wc[np.argmin(np.abs(pm))], rel=1e-9)
        # python-control's stability margin comes from polynomial roots that lose digits near z = 1;
        # ours is a refined minimum of |1 + L| on the circle, so it is never above python-control's.
        assert ours.stability_margin <= np.min(sm) + 1e-12
        assert ours.stability_margin == pytest.approx(np.min(sm), rel=1e-6)
        away = w180 > 1e-6 / T
        if np.any(away) and ours.phase_crossover < 0.999 * np.pi / T:
            g = np.argmin(np.abs(np.log(gm[away])))
            assert ours.gain_margin == pytest.approx(gm[away][g], rel=1e-9)
            assert ours.phase_crossover == pytest.approx(w180[away][g], rel=1e-9)
        closed = control.ss(A - np.outer(B, b.K), B.reshape(-1, 1), b.K.reshape(1, -1), 0.0, T)
        assert np.sort_complex(control.poles(closed)) == pytest.approx(np.sort_complex(b.poles), abs=1e-9)


def test_nyquist_frequency_crossing_is_a_gain_margin():
    """A loop whose phase reaches -180 degrees only at w = pi/T: L(-1) real negative gives the margin."""
    A, B, K = np.array([[0.5]]), np.array([1.0]), np.array([0.8])  # L(z) = 0.8 / (z - 0.5)
    m = loop_margins(A, B, K, 1.0)
    assert m.phase_crossover == pytest.approx(np.pi)
    assert m.gain_margin == pytest.approx(1.5 / 0.8)  # |L(-1)| = 0.8 / 1.5


def test_metrics_of_a_known_step_response():
    """An exponential approach with a 10 % overshoot bump, one switch and a detection 3 samples late."""
    k = np.arange(200)
    y_ref = np.where(k < 50, 0.0, 2.0)
    y = np.where(k < 50, 0.0, 2.0 * (1.0 - np.exp(-(k - 50) / 5.0)))
    y[70] = 2.2  # 10 % overshoot
    active = np.where(k < 120, 0, 1)
    f = np.where(k >= 100, 0.5, 0.0)
    detected = np.where(k >= 103, 1, 0)
    m = run_metrics(y_ref, y, active, f, f, detected)
    assert m.overshoot == pytest.approx(10.0)
    settle = int(np.flatnonzero(np.abs(y[50:] - 2.0) > 0.04)[-1]) + 1
    assert m.settling == settle and m.switches == 1 and m.detection_delay == 3 and m.f_hat_rms == 0.0
    never = run_metrics(y_ref, np.where(k < 50, 0.0, 1.0), active, f, f, None)
    assert never.settling is None and never.detection_delay is None


def test_a_ramp_into_a_hold_is_one_move_whose_overshoot_is_a_share_of_the_whole_ramp():
    """Heating along a ramp from 0 to 35 over 100 samples, then a hold: the output passes 35 by 0.5 after the ramp.
    The overshoot is 0.5 / 35 of the move (1.43 %), not of the ramp's last increment (0.35: 143 %, or 1e17 %
    when floating-point increments are tiny); a step elsewhere in the run is still its own move."""
    k = np.arange(400)
    y_ref = np.clip(np.arange(400) * 0.35, 0.0, 35.0)
    y_ref[300:] = 20.0  # a step down at k = 300
    y = y_ref.copy()
    y[130] = 35.5
    y[310] = 20.0 - 0.3  # 0.3 / 15 = 2 % beyond the step down
    zero = np.zeros(400)
    m = run_metrics(y_ref, y, np.zeros(400, dtype=int), zero, zero, None)
    assert m.overshoot == pytest.approx(100.0 * 0.3 / 15.0)  # the larger of 1.43 % (ramp) and 2 % (step)
    y[310] = 20.0
    assert run_metrics(y_ref, y, np.zeros(400, dtype=int), zero, zero, None).overshoot == pytest.approx(100 * 0.5 / 35)
    # a ramp whose last increment is a rounding residue (1e-12 K): the old reading took it for a step of 1e-12
    y_ref2 = np.concatenate([np.zeros(10), np.linspace(0.0, 35.0, 100), np.full(101, 35.0 + 1e-12)])
    z2 = np.zeros(len(y_ref2))
    m2 = run_metrics(y_ref2, np.where(np.arange(len(y_ref2)) == 150, 35.7, y_ref2), z2, z2, z2, None)
    assert m2.overshoot == pytest.approx(2.0, rel=1e-9)  # 0.7 K of a 35 K move


def test_equation_numbers_are_read_from_citations():
    assert numbers("eqs. (47)-(49) and eq. (25)") == (47, 48, 49, 25)
    assert numbers("(2)-(3), (17)") == (2, 3, 17)


@pytest.mark.slow
def test_report_is_valid_html_with_an_svg_figure_for_each_plot(reactor_html, designs):
    html5lib = require_module("html5lib")
    text = reactor_html.read_text(encoding="utf-8")
    parser = html5lib.HTMLParser(strict=True, namespaceHTMLElements=False)
    doc = parser.parse(text)
    assert not parser.errors
    local = lambda e: e.tag.rsplit("}", 1)[-1]  # noqa: E731  (SVG elements are in the SVG namespace)
    svgs = [e for e in doc.iter() if local(e) == "svg"]
    assert len(svgs) == 1 + len(designs["reactor"].spec.scenarios)
    for svg in svgs:
        drawn = [e for e in svg.iter() if local(e) in ("path", "use", "polyline", "line", "text")]
        assert len(drawn) > 20, "an empty figure"
    links = [v for e in doc.iter() for k, v in e.attrib.items() if k.rsplit("}", 1)[-1] in ("href", "src")]
    assert links and all(v.startswith("#") for v in links), "a link that leaves the page"
    assert re.sub(r'xmlns(:\w+)?="http://www\.w3\.org/[^"]+"', "", text).count("://") == 0
    assert "<script" not in text


@pytest.mark.slow
def test_report_loads_in_chromium_without_errors_or_requests_and_is_not_blank(reactor_html, tmp_path):
    require_tool("chromium")
    from matplotlib.image import imread

    from mmdesign.browser import load

    got = load(reactor_html, tmp_path / "shot.png")
    assert got.console == [] and got.requests == []
    pixels = imread(got.screenshot)[..., :3]
    assert pixels.std() > 0.05 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50


@pytest.mark.slow
def test_the_browser_check_sees_a_console_error_and_a_request(tmp_path):
    """The can-fail twin: a page with a script error and a remote image is caught (the host name is
    .invalid and resolution is off, so nothing leaves the machine)."""
    require_tool("chromium")
    from mmdesign.browser import load

    page = tmp_path / "bad.html"
    page.write_text('<!DOCTYPE html><html><head><title>t</title></head><body><img src="http://report.invalid/a.png">'
                    "<script>undefinedFunction();</script></body></html>")
    got = load(page, tmp_path / "bad.png")
    assert any("undefinedFunction" in m for m in got.console)
    assert got.requests == ["http://report.invalid/a.png"]


@pytest.mark.slow
def test_report_is_reproducible(designs, reactor_html):
    from mmdesign.report import render_report

    assert render_report(designs["reactor"]) == reactor_html.read_text(encoding="utf-8")


@pytest.mark.parametrize("spec_file", SPEC_FILES)
def test_committed_report_describes_the_committed_sources(spec_file):
    """generated/<name>/report.html is of the committed spec and C: its SHA-256s are theirs."""
    from mmdesign.spec import load_spec

    spec = load_spec(ROOT / "specs" / spec_file)
    page = ROOT / "generated" / spec.name / "report.html"
    text = page.read_text(encoding="utf-8")
    assert spec.sha256 in text, f"{page} is stale: run make generate"
    for src in sorted((ROOT / "generated" / spec.name).glob(f"{spec.name}.[ch]")):
        assert hashlib.sha256(src.read_bytes()).hexdigest() in text, f"{page} is stale: run make generate"


@pytest.mark.slow
@pytest.mark.parametrize("spec_file", SPEC_FILES)
def test_generated_c_has_no_misra_finding_outside_the_deviation_record(spec_file):
    """cppcheck's MISRA C:2012 addon: no required or mandatory finding, and every advisory one is a
    recorded deviation of the construct it names."""
    require_tool("cppcheck")
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    d = design(load_spec(ROOT / "specs" / spec_file))
    for precision in ("double", "float"):
        files = {k: v for k, v in render(d, precision).items() if k.endswith((".c", ".h"))}
        findings = misra.check_sources(files)
        assert misra.undeviated(findings) == [], f"{spec_file} ({precision})"


@pytest.mark.slow
def test_misra_check_finds_a_new_violation(designs):
    """The can-fail twin: a required-rule violation (10.6, a composite expression assigned to a
    wider type) and an advisory one outside its recorded construct are both reported."""
    require_tool("cppcheck")
    files = {k: v for k, v in render(designs["numerical"]).items() if k.endswith((".c", ".h"))}
    files["numerical.c"] += ("\nvoid numerical_extra(unsigned short a, unsigned short b, unsigned long *out);\n"
                             "void numerical_extra(unsigned short a, unsigned short b, unsigned long *out)\n"
                             "{\n    *out = a + b;\n}\n")
    new = misra.undeviated(misra.check_sources(files))
    assert any(f.rule == "10.6" and f.category == "required" for f in new)


def test_every_equation_the_c_implements_is_cited_in_the_c(designs):
    """Traceability: each row of docs/method.md's map whose C column is not '-' has C lines citing it."""
    for name, d in designs.items():
        files = {k: v for k, v in render(d).items() if k.endswith((".c", ".h"))}
        rows = trace(files)
        assert len(rows) >= 10
        missing = [row.label for row, sites in rows if row.in_c and not sites]
        assert missing == [], f"{name}: equations of the map not cited in the C: {missing}"
        for row, sites in rows:
            for s in sites:
                assert numbers(files[s.file].splitlines()[s.line - 1]) or s.function is not None


@pytest.mark.slow
def test_report_verb_writes_the_page(tmp_path, capsys):
    from mmdesign.cli import main

    out = tmp_path / "r.html"
    assert main(["report", str(ROOT / "specs" / "numerical.yaml"), "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert "wrote" in capsys.readouterr().out


def test_the_supervisor_table_shows_only_the_keys_its_criterion_reads():
    """The report showed zeta, beta and delta under criterion activation, keys the spec refuses there."""
    from mmdesign.report import supervisor_settings
    from mmdesign.spec import load_spec

    shown = dict(supervisor_settings(load_spec(SPECS / "reactor.yaml").supervisor))
    assert shown["criterion"] == "activation" and {"hysteresis", "dwell", "transfer"} <= set(shown)
    assert not {"zeta", "beta", "delta"} & set(shown)
    tank = dict(supervisor_settings(load_spec(SPECS / "tank.yaml").supervisor))
    assert tank["criterion"] == "fictitious_reference" and {"zeta", "beta", "delta"} <= set(tank)
