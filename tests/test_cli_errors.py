"""The CLI on bad specs and bad arguments: exit status 2, located one-line problems, no traceback, no file."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

try:
    from .conftest import run_cli
    from .test_spec import MINIMAL, mutate
except ImportError:  # tests/ run as plain modules, not as a package
    from conftest import run_cli
    from test_spec import MINIMAL, mutate

SPEC_LINE = re.compile(r"^[^:]+:\d+:\d+: \S+: .+, expected .+$")


def run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """``mmdesign ARGS`` in tmp_path (so a stray default output folder would show up there)."""
    return run_cli(*args, cwd=tmp_path)


def files(tmp_path: Path) -> set[str]:
    return {str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")}


def write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


BAD_SPECS = {
    "types": (mutate("  R: 1.0", '  R: "abc"').replace("  sigma: 0.5", "  sigma: true"),
              [("activation.sigma", 13), ("controller.R", 20)]),
    "syntax": (mutate("  sigma: 0.5", "  sigma: 0.5: 1"), [("<document>", 13)]),
    "empty": ("", [("<document>", 1)]),
    "top_list": ("- 1\n- 2\n", [("<document>", 1)]),
    "typo_and_missing": (mutate("sampling_time: 1.0", "sampling_tme: 1.0"), [("sampling_time", 1), ("sampling_tme", 2)]),
    "unstabilisable": (mutate("    C: [[1.0]]", "    C: [[0.0]]"), [("partial_models[0]", 4)]),
}


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_check_bad_spec(tmp_path, case):
    text, where = BAD_SPECS[case]
    spec = write(tmp_path, text)
    before = files(tmp_path)
    r = run(tmp_path, "check", str(spec))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert lines, "no problem reported"
    for line in lines:
        assert SPEC_LINE.match(line), line
        assert line.startswith(f"{spec}:")
    got = [(m.group(2), int(m.group(1))) for m in (re.match(r"^[^:]+:(\d+):\d+: (\S+): ", ln) for ln in lines)]
    assert got == where
    assert files(tmp_path) == before == {"bad.yaml"}


def test_check_good_spec_passes(tmp_path):
    spec = write(tmp_path, MINIMAL, "good.yaml")
    r = run(tmp_path, "check", str(spec))
    assert r.returncode == 0, r.stderr
    assert "ok" in r.stdout and r.stderr == ""
    assert files(tmp_path) == {"good.yaml"}


def test_check_missing_file(tmp_path):
    r = run(tmp_path, "check", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and SPEC_LINE.match(lines[0]) and "cannot be read" in lines[0]
    assert files(tmp_path) == set()


def test_check_directory(tmp_path):
    (tmp_path / "dir.yaml").mkdir()
    r = run(tmp_path, "check", str(tmp_path / "dir.yaml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and SPEC_LINE.match(r.stderr.strip())


def test_check_not_utf8(tmp_path):
    spec = tmp_path / "bad.yaml"
    spec.write_bytes(MINIMAL.encode().replace(b"name: demo", b"name: d\xe9mo"))
    r = run(tmp_path, "check", str(spec))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert re.match(rf"^{re.escape(str(spec))}:1:8: \S+: .*UTF-8.*, expected .+$", r.stderr.strip())


@pytest.mark.parametrize("args, says", [(["frobnicate", "x.yaml"], "invalid choice"),
                                        (["check", "--bogus", "x.yaml"], "unrecognized arguments"),
                                        (["check"], "required")])
def test_bad_arguments(tmp_path, args, says):
    r = run(tmp_path, *args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert says in r.stderr and "usage:" in r.stderr
    assert files(tmp_path) == set()


def test_design_bad_spec_creates_nothing(tmp_path):
    spec = write(tmp_path, BAD_SPECS["types"][0])
    r = run(tmp_path, "design", str(spec), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert all(SPEC_LINE.match(line) for line in r.stderr.splitlines())
    assert not (tmp_path / "out").exists()
    assert files(tmp_path) == {"bad.yaml"}


def test_design_bad_spec_default_out_creates_nothing(tmp_path):
    spec = write(tmp_path, mutate("  F: 1.0", "  F: 0"))
    r = run(tmp_path, "design", str(spec))
    assert r.returncode == 2, r.stderr
    assert "rank condition (31)" in r.stderr and "Traceback" not in r.stderr
    assert files(tmp_path) == {"bad.yaml"}
