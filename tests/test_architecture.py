"""The package's structure: no import cycle in mmdesign/, and no module imports another's private names.

The import graph is read from the source with :mod:`ast`, so it holds every import, also the
lazy ones inside functions (a lazy import usually hides a cycle). An edge A -> B means that
running A may run B:

* ``import a.b`` and ``from a.b import name``: A -> a.b, and A -> each package above a.b that is
  not also above A (importing ``mmdesign.identify.settings`` runs ``mmdesign/identify/__init__.py``);
* ``from a import b`` where ``a.b`` is a module: A -> a.b; where ``b`` is a name that
  ``a/__init__.py`` defines: A -> a, even when ``a`` is A's own package;
* imports under ``if TYPE_CHECKING:`` are for annotations only and never run: no edge.

The checker is run on a synthetic package too, so that it is shown to find what it claims.
"""
from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from .conftest import ROOT, require_tool

PACKAGE = ROOT / "mmdesign"


def module_names(package_dir: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file under ``package_dir`` (a package)."""
    root = package_dir.name
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = [root, *path.relative_to(package_dir).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement of ``tree``, at any depth, except those under ``if TYPE_CHECKING:``."""
    out: list[ast.Import | ast.ImportFrom] = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                stack.extend(child.orelse)  # the else branch does run
                continue
            stack.append(child)
    return out


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _base(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module that ``from <dots><node.module> import ...`` in ``module`` names."""
    if node.level == 0:
        return node.module or ""
    parts = module.split(".") if is_package else module.split(".")[:-1]
    parts = parts[:len(parts) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def import_graph(package_dir: Path) -> tuple[dict[str, set[str]], list[str]]:
    """(edges of the package's import graph, ``from X import _private`` across modules as texts)."""
    modules = module_names(package_dir)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    private: list[str] = []
    for module, path in modules.items():
        is_package = path.name == "__init__.py"
        own = set(_ancestors(module))

        def add(target: str) -> None:
            if target in modules and target != module:
                graph[module].add(target)
            for parent in _ancestors(target):  # the packages above the target run first
                if parent in modules and parent not in own and parent != module:
                    graph[module].add(parent)

        for node in _imports(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name)
                continue
            base = _base(module, is_package, node)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:
                    add(sub)
                    continue
                if base in modules and base != module:
                    graph[module].add(base)  # a name defined by that module (or package __init__)
                    add(base)
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        private.append(f"{module} imports {alias.name} from {base} "
                                       f"({path.relative_to(package_dir.parent)}:{node.lineno})")
    return graph, private


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if start in state:
            continue
        path = [start]
        iters = [iter(sorted(graph[start]))]
        state[start] = 1
        while iters:
            nxt = next(iters[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                iters.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                iters.append(iter(sorted(graph.get(nxt, ()))))
    return None


# --------------------------------------------------------------------------- mmdesign itself


def test_mmdesign_has_no_import_cycle():
    graph, _ = import_graph(PACKAGE)
    assert len(graph) >= 20 and sum(len(e) for e in graph.values()) >= 40  # the graph was read
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_module_imports_the_private_names_of_another():
    _, private = import_graph(PACKAGE)
    assert private == [], "\n".join(private)


def test_the_spec_reader_does_not_depend_on_a_later_stage():
    """spec (stage 1) reads with validate and the section readers; it never runs design, reference or C."""
    graph, _ = import_graph(PACKAGE)
    reach, todo = set(), ["mmdesign.spec"]
    while todo:
        for m in graph[todo.pop()]:
            if m not in reach:
                reach.add(m)
                todo.append(m)
    later = {"mmdesign.design", "mmdesign.reference", "mmdesign.codegen", "mmdesign.build", "mmdesign.verify",
             "mmdesign.identify.command", "mmdesign.cli"}
    assert not reach & later, sorted(reach & later)
    assert {"mmdesign.validate", "mmdesign.model", "mmdesign.plant.reader", "mmdesign.identify.settings"} <= reach


# --------------------------------------------------------------------------- the checker can fail


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    pkg = tmp_path / "pkg"
    for name, text in files.items():
        path = pkg / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return pkg


ACYCLIC = {
    "__init__.py": '"""A package."""\n__version__ = "1"\n',
    "a.py": "from .b import f\n",
    "b.py": "import math\n\ndef f():\n    from .c import g\n    return g\n",
    "c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import f\n\ndef g():\n    return 1\n",
    "sub/__init__.py": "",
    "sub/d.py": "from .. import __version__\nfrom ..c import g\n",
}


def test_checker_finds_no_cycle_in_an_acyclic_package(tmp_path):
    graph, private = import_graph(_package(tmp_path, ACYCLIC))
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.c"}  # the lazy import is an edge
    assert graph["pkg.c"] == set()  # the TYPE_CHECKING import is not
    assert graph["pkg.sub.d"] == {"pkg", "pkg.c"}  # a name from the package's __init__ is an edge to it
    assert find_cycle(graph) is None and private == []


@pytest.mark.parametrize("name, text, cycle", [
    # a lazy import inside a function closes a -> b -> c -> a
    ("c.py", "def g():\n    from .a import f\n    return f\n", ["pkg.a", "pkg.b", "pkg.c", "pkg.a"]),
    # a package __init__ that imports a module which imports the package's names
    ("__init__.py", "__version__ = '1'\nfrom .sub import d\n", ["pkg", "pkg.sub.d", "pkg"]),
])
def test_checker_finds_an_injected_cycle(tmp_path, name, text, cycle):
    files = dict(ACYCLIC)
    files[name] = text
    graph, _ = import_graph(_package(tmp_path, files))
    found = find_cycle(graph)
    assert found is not None, graph
    assert found == cycle and all(b in graph[a] for a, b in zip(found, found[1:]))


def test_checker_finds_an_injected_cycle_through_submodule_parents(tmp_path):
    files = dict(ACYCLIC)
    files["sub/__init__.py"] = "from . import d\n"
    files["c.py"] = "def g():\n    from .sub.d import x\n    return x\n"
    files["sub/d.py"] = "from ..a import f\nx = 1\n"
    graph, _ = import_graph(_package(tmp_path, files))
    assert "pkg.sub" in graph["pkg.c"]  # importing pkg.sub.d runs pkg/sub/__init__.py
    assert find_cycle(graph) is not None


def test_checker_finds_an_injected_private_import(tmp_path):
    files = dict(ACYCLIC)
    files["a.py"] = "from .b import f\nfrom .c import _hidden, g\n"
    files["c.py"] = "_hidden = 1\n\ndef g():\n    return 1\n"
    _, private = import_graph(_package(tmp_path, files))
    assert private == ["pkg.a imports _hidden from pkg.c (pkg/a.py:2)"]


# --------------------------------------------------------------------------- the README's layout

STAGES = ("spec", "model", "design/", "reference", "calibrate", "codegen", "build", "verify")


def layout_section(readme: str) -> str:
    """The text of the README's ``## Layout`` section, up to the next ``## `` heading."""
    start = readme.index("\n## Layout\n")
    end = readme.find("\n## ", start + 1)
    return readme[start:end if end >= 0 else None]


def layout_problems(section: str, package_dir: Path, folders: list[str]) -> list[str]:
    """What the layout section does not say: a module of ``package_dir`` that no row names (a module
    of a subpackage in the row of its folder), a top-level folder of the repository the text leaves
    out, or pipeline stages out of order."""
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    names = [set(re.findall(r"`([^`]+)`", row.split(" | ")[0])) for row in rows]  # the "where" column
    mentioned = [set(re.findall(r"`([^`]+)`", row)) for row in rows]  # a subpackage's row names its modules
    problems = []
    for path in sorted(package_dir.rglob("*")):
        rel = path.relative_to(package_dir)
        if path.suffix not in (".py", ".json") or "__pycache__" in rel.parts:
            continue
        if len(rel.parts) == 1:
            ok = any(rel.name in n for n in names)
        else:
            folder = rel.parts[0] + "/"
            ok = any(folder in n and (rel.name == "__init__.py" or rel.name in m) for n, m in zip(names, mentioned))
        if not ok:
            problems.append(f"{rel} is not in the README's layout")
    for folder in folders:
        if f"`{folder}/" not in section:
            problems.append(f"the folder {folder}/ is not in the README's layout")
    order = [next((i for i, n in enumerate(names) if stage in n or stage + ".py" in n), -1) for stage in STAGES]
    if -1 in order or order != sorted(order):
        problems.append("the stages are not in pipeline order: "
                        + ", ".join(f"{s} row {i}" for s, i in zip(STAGES, order)))
    return problems


def _tracked_folders() -> list[str]:
    """The repository's top-level folders that git tracks, but the package itself (the table)."""
    require_tool("git")
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return sorted({f.split("/")[0] for f in files.splitlines() if "/" in f} - {"mmdesign"})


def test_the_readme_layout_names_every_module_and_folder_in_pipeline_order():
    section = layout_section((ROOT / "README.md").read_text(encoding="utf-8"))
    assert layout_problems(section, PACKAGE, _tracked_folders()) == []


def test_the_layout_check_finds_a_missing_module_a_missing_folder_and_stages_out_of_order(tmp_path):
    section = layout_section((ROOT / "README.md").read_text(encoding="utf-8"))
    pkg = tmp_path / "mmdesign"
    shutil.copytree(PACKAGE, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "newstage.py").write_text('"""A module nobody listed."""\n')
    (pkg / "design" / "newsolver.py").write_text('"""Listed nowhere in the design/ row."""\n')
    problems = layout_problems(section, pkg, ["docs", "nowhere"])
    assert problems == ["design/newsolver.py is not in the README's layout",
                        "newstage.py is not in the README's layout", "the folder nowhere/ is not in the README's layout"]
    rows = section.splitlines()
    i, j = (next(k for k, r in enumerate(rows) if r.startswith(f"| `{m}.py`")) for m in ("codegen", "verify"))
    rows[i], rows[j] = rows[j], rows[i]
    assert layout_problems("\n".join(rows), PACKAGE, [])[0].startswith("the stages are not in pipeline order")
