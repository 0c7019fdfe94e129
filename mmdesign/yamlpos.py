"""Load YAML while remembering where every value stands (line and column).

The spec validator reports each problem at its YAML line, so the loader keeps a
map from the path of every node (a tuple of keys and indices) to its 1-based
line and column, and a second map to the position of each mapping *key*.

Whatever the text, :func:`load_located` returns a :class:`Located` or raises
:class:`YamlSyntaxError` with a position: malformed YAML, values that a tag
cannot construct (``!!int x``, ``2001-13-45``), control characters, nesting
deeper than :data:`MAX_DEPTH`, recursive aliases and alias bombs (more nodes
than the text could hold without aliases) are all reported that way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import re

import yaml

Path = tuple[Any, ...]

# A spec nests at most 5 levels (scenarios[0].x0[0][1]); anything much deeper is
# not a spec, and the recursive composer of PyYAML must not hit Python's limit.
MAX_DEPTH = 32
# Aliases may repeat a node; beyond this many nodes over the text's length the
# document is an alias bomb ("billion laughs") and is refused.
ALIAS_ALLOWANCE = 10_000


class _Loader(yaml.SafeLoader):
    """The safe loader with two YAML 1.2 readings: ``1e-6`` is a float (YAML 1.1 wants ``1.0e-6``),
    and only true/false are booleans, so ``compensation: off`` stays the string 'off'."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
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
    key_marks: dict[Path, tuple[int, int]] = field(default_factory=dict)
    duplicates: list[tuple[Path, tuple[int, int]]] = field(default_factory=list)

    def at(self, path: Path) -> tuple[int, int]:
        """Position of ``path``, or of its nearest located ancestor."""
        p = tuple(path)
        while p and p not in self.marks:
            p = p[:-1]
        return self.marks.get(p, (1, 1))

    def key_at(self, path: Path) -> tuple[int, int]:
        """Position of the key that ends ``path`` (a mapping entry), else :meth:`at`."""
        return self.key_marks.get(tuple(path)) or self.at(path)


class YamlSyntaxError(ValueError):
    """A YAML document that does not parse; carries its 1-based position."""

    def __init__(self, message: str, line: int, col: int) -> None:
        super().__init__(message)
        self.message, self.line, self.col = message, line, col


def _position(text: str, index: int) -> tuple[int, int]:
    index = max(0, min(index, len(text)))
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def _mark(mark: Any) -> tuple[int, int]:
    return mark.line + 1, mark.column + 1


def load_located(text: str) -> Located:
    """Parse one YAML document with the safe loader, recording node positions."""
    loader = None
    try:
        loader = _Loader(text)  # the reader checks every character here
        node = loader.get_single_node()
        out = Located(data=None)
        if node is not None:
            budget = [len(text) + ALIAS_ALLOWANCE]
            out.data = _build(loader, node, (), out, budget)
        return out
    except YamlSyntaxError:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = _mark(mark) if mark else (1, 1)
        raise YamlSyntaxError(_first_line(exc.problem or exc.context or "syntax error"), line, col) from None
    except yaml.reader.ReaderError as exc:
        line, col = _position(text, exc.position)
        char = exc.character
        what = f"#x{ord(char):04x}" if isinstance(char, str) else repr(char)
        raise YamlSyntaxError(f"unacceptable character {what}", line, col) from None
    except yaml.YAMLError as exc:
        raise YamlSyntaxError(_first_line(str(exc)), 1, 1) from None
    except RecursionError:
        raise YamlSyntaxError(f"the document nests too deeply (more than {MAX_DEPTH} levels)", 1, 1) from None
    finally:
        if loader is not None:
            loader.dispose()


def _first_line(message: str) -> str:
    lines = str(message).strip().splitlines()
    return lines[0] if lines else "syntax error"


def _key(value: Any) -> Any:
    """Mapping keys as strings unless they are already (so any key is hashable and printable)."""
    if isinstance(value, str):
        return value
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    return str(value)


def _build(loader: _Loader, node: yaml.Node, path: Path, out: Located, budget: list[int]) -> Any:
    budget[0] -= 1
    if budget[0] < 0:
        raise YamlSyntaxError("aliases expand the document beyond any spec's size (alias bomb)",
                              *_mark(node.start_mark))
    if len(path) > MAX_DEPTH:
        raise YamlSyntaxError(f"the document nests too deeply (more than {MAX_DEPTH} levels, or a recursive alias)",
                              *_mark(node.start_mark))
    out.marks[path] = _mark(node.start_mark)
    if isinstance(node, yaml.MappingNode):
        result: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if isinstance(key_node, yaml.ScalarNode):
                key = _key(_scalar(loader, key_node))
            else:  # a list or mapping used as a key: keep its text, never construct it
                key = "<list>" if isinstance(key_node, yaml.SequenceNode) else "<mapping>"
            if key in result:
                out.duplicates.append((path + (key,), _mark(key_node.start_mark)))
            out.key_marks[path + (key,)] = _mark(key_node.start_mark)
            result[key] = _build(loader, value_node, path + (key,), out, budget)
        return result
    if isinstance(node, yaml.SequenceNode):
        return [_build(loader, child, path + (i,), out, budget) for i, child in enumerate(node.value)]
    return _scalar(loader, node)


def _scalar(loader: _Loader, node: yaml.Node) -> Any:
    try:
        return loader.construct_object(node, deep=True)
    except yaml.MarkedYAMLError:
        raise
    except Exception as exc:  # a tag whose constructor rejects the text: !!int x, 2001-13-45, !!timestamp x
        tag = node.tag.rsplit(":", 1)[-1] if isinstance(node.tag, str) else "value"
        detail = _first_line(str(exc)) or type(exc).__name__
        text = str(node.value)
        text = text if len(text) <= 40 else text[:37] + "..."
        raise YamlSyntaxError(f"cannot read '{text}' as {tag} ({detail})", *_mark(node.start_mark)) from None
