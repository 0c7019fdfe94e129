"""Load YAML while remembering where every value stands (line and column).

The spec validator reports each problem at its YAML line, so the loader keeps a
map from the path of every node (a tuple of keys and indices) to its 1-based
line and column.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import re

import yaml

Path = tuple[Any, ...]


class _Loader(yaml.SafeLoader):
    """The safe loader, reading ``1e-6`` as a float too (YAML 1.1 wants ``1.0e-6``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


@dataclass
class Located:
    """A YAML document as plain Python values, plus the position of each node."""

    data: Any
    marks: dict[Path, tuple[int, int]] = field(default_factory=dict)
    duplicates: list[tuple[Path, tuple[int, int]]] = field(default_factory=list)

    def at(self, path: Path) -> tuple[int, int]:
        """Position of ``path``, or of its nearest located ancestor."""
        p = tuple(path)
        while p and p not in self.marks:
            p = p[:-1]
        return self.marks.get(p, (1, 1))


class YamlSyntaxError(ValueError):
    """A YAML document that does not parse; carries its 1-based position."""

    def __init__(self, message: str, line: int, col: int) -> None:
        super().__init__(message)
        self.message, self.line, self.col = message, line, col


def load_located(text: str) -> Located:
    """Parse one YAML document with the safe loader, recording node positions."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        out = Located(data=None)
        if node is not None:
            out.data = _build(loader, node, (), out)
        return out
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        raise YamlSyntaxError(str(exc.problem or exc.context or "syntax error"), line, col) from None
    except yaml.YAMLError as exc:
        raise YamlSyntaxError(str(exc).splitlines()[0], 1, 1) from None
    finally:
        loader.dispose()


def _build(loader: _Loader, node: yaml.Node, path: Path, out: Located) -> Any:
    out.marks[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        result: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True)
            if isinstance(key, (list, dict)):
                key = str(key)
            if key in result:
                out.duplicates.append((path + (key,), (key_node.start_mark.line + 1, key_node.start_mark.column + 1)))
            result[key] = _build(loader, value_node, path + (key,), out)
        return result
    if isinstance(node, yaml.SequenceNode):
        return [_build(loader, child, path + (i,), out) for i, child in enumerate(node.value)]
    return loader.construct_object(node, deep=True)
