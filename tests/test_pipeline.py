"""``mmdesign generate`` (mmdesign.pipeline): one stage sequence for a SISO and a MIMO spec, and its
summary, whose first line counts the files it wrote."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from .conftest import SPECS, require_tool, run_cli
from .test_mimo import DUO


def _spec(tmp_path: Path, kind: str) -> Path:
    if kind == "siso":
        return SPECS / "numerical.yaml"
    path = tmp_path / "duo.yaml"
    path.write_text(DUO)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["siso", "mimo"])
@pytest.mark.parametrize("verify", [True, False], ids=["verified", "no-verify"])
def test_the_printed_file_count_is_the_files_written(tmp_path, kind, verify):
    """The count of the first line, the names of the last and the folder agree (the MIMO summary
    counted before report.html was added, one fewer than it wrote)."""
    require_tool("gcc")
    out = tmp_path / "gen"
    res = run_cli("generate", _spec(tmp_path, kind), "--out", out, *([] if verify else ["--no-verify"]))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    counted = re.fullmatch(r"generated '\w+'( \(MIMO: [^)]*\))?: alpha = \S+, (\d+) files", lines[0])
    assert counted is not None, lines[0]
    assert bool(counted.group(1)) == (kind == "mimo")
    written = sorted(p.name for p in out.iterdir())
    assert lines[-1] == f"wrote {out}/: " + ", ".join(written)
    assert int(counted.group(2)) == len(written)
    assert ("report.html" in written) == verify and ("verified" in lines) == verify


def test_generate_compiles_the_c_also_without_verification(tmp_path, monkeypatch):
    """--no-verify skips the closed-loop comparison, not the compiler: a MIMO spec's C is built as a SISO
    spec's is (it was not, until the two shared one stage sequence)."""
    require_tool("gcc")
    from mmdesign import pipeline
    from mmdesign.spec import load_spec

    built = []
    real = pipeline.build_mimo_library
    monkeypatch.setattr(pipeline, "build_mimo_library", lambda library, d, folder: built.append(sorted(library))
                        or real(library, d, folder=folder))
    spec = load_spec(_spec(tmp_path, "mimo"))
    pipeline.generate(spec, tmp_path / "gen", verify=False)
    assert built == [[f"{spec.name}.c", f"{spec.name}.h"]]
