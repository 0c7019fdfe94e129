"""Shared fixtures: the shipped specs and their designs, built once per session.

A test that needs the design of a spec in specs/ takes ``design_of`` and calls
``design_of("reactor_identified")``: every design is computed once per session and shared
(designs are frozen; a test that needs a variant builds it with ``dataclasses.replace``).
Tests that design, simulate long runs, cross-compile or sweep are marked ``slow``
(``make test-fast`` leaves them out; ``make test`` runs everything).
"""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import pytest

import mmdesign.blas  # noqa: F401  (before any test module imports numpy: the pinned OpenBLAS kernel, mmdesign/blas.py)

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"
SHIPPED = ("numerical", "reactor")


def shipped_specs(siso: bool | None = None) -> list[Path]:
    """The spec files of specs/ (SISO and MIMO since issue 19); ``siso`` keeps only the one kind."""
    from mmdesign.spec import load_spec

    every = sorted(SPECS.glob("*.yaml"))
    return every if siso is None else [p for p in every if load_spec(p).is_siso == siso]


def require_tool(*tools: str) -> None:
    """Skip when a tool is missing locally; with CI set, a missing tool is a failure."""
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        msg = f"missing tool(s): {', '.join(missing)} (.ci/run installs them)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def require_module(name: str):
    """Import an optional test dependency; skip when it is missing locally, fail under CI."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        msg = f"missing Python package: {name} (the test extra installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@contextlib.contextmanager
def _inside(folder: Path | None):
    """``contextlib.chdir`` (Python 3.11) for 3.10."""
    before = os.getcwd()
    os.chdir(folder or before)
    try:
        yield
    finally:
        os.chdir(before)


def run_cli(*args, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``mmdesign ARGS`` in this process, as a shell would see it: exit status, stdout, stderr.

    It saves the start of a new interpreter (about a second) per call; most CLI tests are bad-input
    checks that stop before any work. As in a new process, ``sys.stdout`` and ``sys.stderr`` write to
    file descriptors 1 and 2, and those are what is read back, so solver output printed past Python,
    and a verb's own capture of it (:mod:`mmdesign.capture`), behave as they do from a shell;
    warnings print on stderr under Python's default filters. The entry point itself
    (``python -m mmdesign``: imports, signals) is tested through :func:`run_module`.
    """
    from mmdesign.cli import main

    argv = [str(a) for a in args]
    streams = sys.stdout, sys.stderr

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err, _inside(cwd), \
            warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.simplefilter("ignore", category)
        warnings.showwarning = show
        for stream in streams:
            stream.flush()
        saved = [os.dup(1), os.dup(2)]
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        sys.stdout = open(1, "w", encoding="utf-8", closefd=False)
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", buffering=1, closefd=False)
        try:
            try:
                status = main(argv)
            except SystemExit as exc:  # argparse: --help, usage errors
                status = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        finally:
            for stream in (sys.stdout, sys.stderr):
                stream.close()  # flushes; fds 1 and 2 stay open (closefd=False)
            sys.stdout, sys.stderr = streams
            for fd, copy in ((1, saved[0]), (2, saved[1])):
                os.dup2(copy, fd)
                os.close(copy)
        text = [f.seek(0) or f.read().decode("utf-8", "replace") for f in (out, err)]
    return subprocess.CompletedProcess(["mmdesign", *argv], status, text[0], text[1])


def run_module(*args, cwd: Path | None = None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``python -m mmdesign ARGS`` in a new interpreter."""
    return subprocess.run([sys.executable, "-m", "mmdesign", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


@pytest.fixture(scope="session")
def specs():
    from mmdesign.spec import load_spec

    return {name: load_spec(SPECS / f"{name}.yaml") for name in SHIPPED}


@pytest.fixture(scope="session")
def design_of():
    """``design_of(name)``: the design of specs/<name>.yaml, computed once per session."""
    from mmdesign.pipeline import design
    from mmdesign.spec import load_spec

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = design(load_spec(SPECS / f"{name}.yaml"))
        return cache[name]

    return get


@pytest.fixture(scope="session")
def designs(design_of):
    return {name: design_of(name) for name in SHIPPED}


@pytest.fixture(scope="session")
def libs(designs):
    from mmdesign.build import compiled_controller

    return {name: compiled_controller(d) for name, d in designs.items()}


@pytest.fixture(scope="session")
def gated_reactor(design_of):
    """The identified reactor (compensation: gated) and its nonlinear plant."""
    from mmdesign.plant import NonlinearPlant

    d = design_of("reactor_identified")
    assert d.spec.compensation == "gated" and d.spec.plant is not None
    return d, NonlinearPlant(d.spec.plant, d.spec.sampling_time)


@pytest.fixture(scope="session")
def plant_campaign(gated_reactor):
    """The off / always / gated campaign on the nonlinear reactor (all cases, all seeds), run once."""
    from mmdesign.campaign import run_plant_campaign

    d, plant = gated_reactor
    return {(r.case, r.mode): r for r in run_plant_campaign(d, plant)}
