"""`mmdesign verify --junit`: JUnit XML for the user's CI (issue 22).

The file is read back with the standard library and with junitparser, an independent JUnit
reader (the test extra installs it), so that the format is checked by code that is not ours.
"""
from __future__ import annotations

import importlib
import xml.etree.ElementTree as ET

import pytest

from mmdesign.build import build_library
from mmdesign.cli import main
from mmdesign.codegen import render
from mmdesign.junit import Suite, junit_xml
from mmdesign.reference import modes
from mmdesign.verify import verify_design

from .conftest import SPECS, require_tool

verify = importlib.import_module("mmdesign.verify")  # the module: the package's mmdesign.verify is the API function

pytestmark = pytest.mark.slow  # verifies the C of the shipped specs


def _reader():
    """junitparser (the test extra installs it; imported here so that a venv made before it was added
    fails these tests only, with `make venv` as the fix, not the whole collection)."""
    import junitparser

    return junitparser


def _props(case: ET.Element) -> dict[str, str]:
    return {p.get("name"): p.get("value") for p in case.iter("property")}


def test_verify_junit_of_the_reactor(designs, tmp_path, capsys):
    require_tool("gcc")
    out = tmp_path / "ci" / "reactor.xml"
    assert main(["verify", str(SPECS / "reactor.yaml"), "--junit", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    d = designs["reactor"]
    expected = [f"reactor.{sc.name}.{m}" for sc in d.spec.scenarios for m in modes(d)]

    root = ET.parse(out).getroot()
    cases = root.findall("./testsuite/testcase")
    assert [c.get("name") for c in cases] == expected  # one per scenario and mode, in run order
    assert root.get("tests") == str(len(expected)) and root.get("failures") == "0"
    for case in cases:
        props = _props(case)
        assert float(props["tolerance"]) == 1e-9
        assert 0.0 <= float(props["worst_relative_deviation"]) <= 1e-9
        assert props["worst_signal"] and props["precision"] == "double"
        assert case.find("failure") is None

    xml = _reader().JUnitXml.fromfile(str(out))
    read = [(c.name, c.classname, c.is_passed) for suite in xml for c in suite]
    assert read == [(n, n.rsplit(".", 1)[0], True) for n in expected]


def _broken(d, tmp_path, old: str, new: str):
    """The controller of ``d`` with one expression of its C changed."""
    files = render(d)
    name = f"{d.spec.name}.c"
    assert files[name].count(old) == 1, f"the C no longer contains {old!r}; update this negative control"
    files[name] = files[name].replace(old, new)
    return build_library({k: v for k, v in files.items() if k.endswith((".c", ".h"))}, d, folder=tmp_path)


def _failures(text: str) -> dict[str, str]:
    """Failing test case name -> failure message, read by junitparser."""
    junitparser = _reader()
    xml = junitparser.JUnitXml.fromstring(text.encode("utf-8"))  # bytes: over lxml (FMPy brings it) a str
    return {c.name: r.message for suite in xml for c in suite for r in c.result  # with a declaration is refused
            if isinstance(r, junitparser.Failure)}


def test_a_broken_compensation_fails_exactly_the_compensated_cases(designs, tmp_path, monkeypatch):
    """F f-hat in the compensated branch of the C, off by 1e-6: only the runs that compensate
    (mode always) differ from Python, and in the noiseless scenarios whose observer starts on
    the plant only once f-hat is nonzero, that is from the fault's start."""
    require_tool("gcc")
    d = designs["numerical"]
    lib = _broken(d, tmp_path, "y_tilde = y - (NUMERICAL_F * xhat[5]);",
                  "y_tilde = y - ((1.0 + 1e-6) * NUMERICAL_F * xhat[5]);")
    monkeypatch.setattr(verify, "compiled_controller", lambda design, precision: lib)
    out = tmp_path / "numerical.xml"
    assert main(["verify", str(SPECS / "numerical.yaml"), "--junit", str(out)]) == 4  # written on failure too
    text = out.read_text(encoding="utf-8")
    failures = _failures(text)
    assert sorted(failures) == sorted(f"numerical.{sc.name}.always" for sc in d.spec.scenarios)
    root = ET.fromstring(text)
    assert root.get("failures") == str(len(d.spec.scenarios))
    assert root.get("tests") == str(len(d.spec.scenarios) * len(modes(d)))
    for sc in d.spec.scenarios:
        if sc.noise_std == 0.0 and sc.x0 is None:
            k = int(failures[f"numerical.{sc.name}.always"].split("k = ")[1].split(":")[0])
            assert sc.fault.start <= k < sc.steps, (sc.name, k)


def test_junit_names_carry_the_precision_when_asked(designs, libs):
    """A PIL report covers both precisions: the names then end in the precision."""
    d = designs["numerical"]
    report = verify_design(d, libs["numerical"])
    text = junit_xml([Suite(report, "double", precision_in_name=True)])
    names = [c.get("name") for c in ET.fromstring(text).iter("testcase")]
    assert names == [f"numerical.{r.scenario}.{r.mode}.double" for r in report.runs]
