"""Safe parsing of user-written arithmetic expressions into CasADi SX.

The plant specification (YAML) contains formulas such as
``k0*exp(-Ea/(R*T))`` as strings.  :func:`parse_expression` turns such a
string into a ``casadi.SX`` expression in terms of caller-supplied symbols.
Nothing is ever evaluated as Python: the text is parsed with
``ast.parse(text, mode="eval")`` and the syntax tree is walked (iteratively)
against a whitelist.  Anything outside the grammar below raises
:class:`ExprError`.

Grammar
-------
* numbers: ``2``, ``0.5``, ``1.5e-3`` (finite; not ``True``/``False``,
  not complex, not strings),
* names that are keys of the ``names`` mapping (no leading underscore),
* binary ``+ - * / **`` and unary ``+ -`` with Python precedence
  (``**`` is right-associative and ``-x**2`` means ``-(x**2)``),
* parentheses,
* calls of :data:`ALLOWED_FUNCTIONS` with exactly their number of
  positional arguments.

Limits
------
Checked before ``ast.parse`` (which may fail badly on pathological input):

* :data:`MAX_EXPRESSION_LENGTH` = 10 000 characters,
* :data:`MAX_NESTING_DEPTH` = 100 levels of brackets ``( [ {``.

Checked during the walk:

* :data:`MAX_AST_DEPTH` = 200 levels of syntax tree; e.g. a sum of more
  than about 200 terms written as one chain ``a + b + ...`` is refused.

``RecursionError``, ``MemoryError``, ``SyntaxError`` and ``ValueError``
raised by ``ast.parse`` are reported as :class:`ExprError`.
"""

from __future__ import annotations

import ast
import difflib
import math
import operator
import re
import warnings
from collections.abc import Callable, Mapping

import casadi

__all__ = [
    "ALLOWED_FUNCTIONS",
    "MAX_AST_DEPTH",
    "MAX_EXPRESSION_LENGTH",
    "MAX_NESTING_DEPTH",
    "ExprError",
    "parse_expression",
]

MAX_EXPRESSION_LENGTH = 10_000
"""Longest accepted expression, in characters."""

MAX_NESTING_DEPTH = 100
"""Deepest accepted bracket nesting, counted before parsing."""

MAX_AST_DEPTH = 200
"""Deepest accepted syntax tree (operators, calls), counted while walking."""

ALLOWED_FUNCTIONS: dict[str, tuple[int, Callable[..., casadi.SX]]] = {
    "exp": (1, casadi.exp),
    "log": (1, casadi.log),
    "sqrt": (1, casadi.sqrt),
    "pow": (2, casadi.power),
    "sin": (1, casadi.sin),
    "cos": (1, casadi.cos),
    "tanh": (1, casadi.tanh),
    "fabs": (1, casadi.fabs),
    "fmin": (2, casadi.fmin),
    "fmax": (2, casadi.fmax),
}
"""Callable functions: name -> (number of arguments, CasADi implementation)."""

_BINARY: dict[type, Callable[[casadi.SX, casadi.SX], casadi.SX]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: casadi.power,
}
_UNARY: dict[type, Callable[[casadi.SX], casadi.SX]] = {
    ast.UAdd: operator.pos,
    ast.USub: operator.neg,
}
_OP_SYMBOLS: dict[type, str] = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**",
    ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@", ast.LShift: "<<",
    ast.RShift: ">>", ast.BitOr: "|", ast.BitXor: "^", ast.BitAnd: "&",
    ast.UAdd: "+", ast.USub: "-", ast.Not: "not", ast.Invert: "~",
}
_DESCRIPTIONS: dict[type, str] = {
    ast.Attribute: "attribute access ('.')",
    ast.Subscript: "indexing ('[...]')",
    ast.Lambda: "a lambda",
    ast.ListComp: "a list comprehension",
    ast.SetComp: "a set comprehension",
    ast.DictComp: "a dict comprehension",
    ast.GeneratorExp: "a generator expression",
    ast.Compare: "a comparison",
    ast.BoolOp: "a boolean operator ('and'/'or')",
    ast.IfExp: "a conditional expression ('if'/'else')",
    ast.JoinedStr: "an f-string",
    ast.NamedExpr: "an assignment expression (':=')",
    ast.Starred: "a starred argument ('*')",
    ast.List: "a list",
    ast.Tuple: "a tuple",
    ast.Set: "a set",
    ast.Dict: "a dict",
    ast.Await: "'await'",
    ast.Yield: "'yield'",
    ast.YieldFrom: "'yield from'",
}

_OPERAND = ("a number, a defined name, a parenthesised expression, "
            "an operator (+ - * / **) or a call of an allowed function")
_FUNCTIONS = "one of the functions " + ", ".join(
    f"{name}({', '.join('xyz'[:arity])})"
    for name, (arity, _) in ALLOWED_FUNCTIONS.items())
_MAX_LISTED_NAMES = 20


class ExprError(ValueError):
    """A bad expression.

    Parameters
    ----------
    message : str
        What is wrong.
    expected : str, optional
        What would have been accepted instead.
    col : int, optional
        0-based character index in the expression string where the problem
        is, or 0 when unknown.

    Attributes
    ----------
    message, expected, col
        As given.
    """

    def __init__(self, message: str, expected: str = "", col: int = 0) -> None:
        self.message = message
        self.expected = expected
        self.col = col
        text = f"column {col}: {message}"
        if expected:
            text += f" (expected {expected})"
        super().__init__(text)


def parse_expression(text: str, names: Mapping[str, casadi.SX]) -> casadi.SX:
    """Parse `text` into an SX expression in terms of `names`.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"k0*exp(-Ea/(R*T))"``.
    names : Mapping[str, casadi.SX]
        The names the expression may use and the SX symbols or expressions
        they stand for (plain ``int``/``float`` values are also accepted).

    Returns
    -------
    casadi.SX
        The expression; numbers become float SX constants.

    Raises
    ------
    ExprError
        If `text` is not a string, is empty, too long, too deeply nested,
        not valid syntax, or uses anything outside the grammar of this
        module (unknown names, forbidden functions, attributes, ...).
    """
    if not isinstance(text, str):
        raise ExprError(f"expression must be a string, not {type(text).__name__}",
                        "a string such as 'k0*exp(-Ea/(R*T))'")
    if len(text) > MAX_EXPRESSION_LENGTH:
        raise ExprError(f"expression too long ({len(text)} characters)",
                        f"at most {MAX_EXPRESSION_LENGTH} characters")
    _check_nesting(text)
    body = text.lstrip()
    if not body.strip():
        raise ExprError("empty expression", _OPERAND, len(text))
    shift = len(text) - len(body)  # ast.parse refuses leading whitespace
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(body, mode="eval")
    except SyntaxError as err:
        col = _line_start(body, err.lineno or 1) + max((err.offset or 1) - 1, 0)
        raise ExprError(f"syntax error: {err.msg}", _OPERAND,
                        shift + min(col, len(body))) from None
    except (RecursionError, MemoryError):
        raise ExprError("expression too complex to parse",
                        f"at most {MAX_AST_DEPTH} levels of nested operations") from None
    except ValueError as err:  # e.g. null bytes or lone surrogates
        raise ExprError(f"invalid expression text: {err}", _OPERAND) from None
    return _Walker(body, shift, names).build(tree)


def _check_nesting(text: str) -> None:
    """Refuse bracket nesting deeper than MAX_NESTING_DEPTH (simple loop)."""
    depth = 0
    for i, char in enumerate(text):
        if char in "([{":
            depth += 1
            if depth > MAX_NESTING_DEPTH:
                raise ExprError("parentheses nested too deeply",
                                f"at most {MAX_NESTING_DEPTH} levels of parentheses", i)
        elif char in ")]}" and depth > 0:
            depth -= 1


def _line_start(text: str, lineno: int) -> int:
    """Character index where 1-based line `lineno` of `text` starts."""
    starts = [0] + [m.end() for m in re.finditer(r"\r\n|\r|\n", text)]
    return starts[min(max(lineno, 1), len(starts)) - 1]


def _suggest(word: str, candidates: list[str]) -> str:
    """Return "; did you mean 'x'?" for a close match, else ""."""
    close = difflib.get_close_matches(word, candidates, n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


class _Walker:
    """Iterative whitelist walk of an ``ast.Expression`` building SX."""

    def __init__(self, text: str, shift: int, names: Mapping[str, casadi.SX]) -> None:
        self.text = text
        self.shift = shift
        self.names = names

    def col(self, node: ast.AST) -> int:
        """Character index in the original text of `node` (0 if unknown)."""
        lineno = getattr(node, "lineno", None)
        byte_col = getattr(node, "col_offset", None)
        if lineno is None or byte_col is None:
            return 0
        start = _line_start(self.text, lineno)
        line = self.text[start:].split("\n", 1)[0]
        prefix = line.encode("utf-8", "surrogatepass")[:byte_col]
        return self.shift + start + len(prefix.decode("utf-8", "ignore"))

    def error(self, node: ast.AST, message: str, expected: str = _OPERAND) -> ExprError:
        return ExprError(message, expected, self.col(node))

    def build(self, tree: ast.Expression) -> casadi.SX:
        """Validate and convert `tree`; the walk uses an explicit stack."""
        values: list[casadi.SX] = []
        stack: list[tuple[ast.AST, int, bool]] = [(tree.body, 1, False)]
        while stack:
            node, depth, children_done = stack.pop()
            if children_done:
                values.append(self.combine(node, values))
                continue
            if depth > MAX_AST_DEPTH:
                raise self.error(node, "expression nested too deeply",
                                 f"at most {MAX_AST_DEPTH} levels of nested operations")
            children = self.visit(node)
            if isinstance(children, list):
                stack.append((node, depth, True))
                stack.extend((child, depth + 1, False) for child in reversed(children))
            else:
                values.append(children)
        return values[0]

    def visit(self, node: ast.AST) -> list[ast.AST] | casadi.SX:
        """Check one node; return its children to convert, or its SX value."""
        if isinstance(node, ast.BinOp):
            if type(node.op) not in _BINARY:
                hint = " (use '**' for powers)" if isinstance(node.op, ast.BitXor) else ""
                raise self.error(node, f"operator '{_OP_SYMBOLS.get(type(node.op), '?')}' "
                                 f"is not allowed{hint}", "one of the operators + - * / **")
            return [node.left, node.right]
        if isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                raise self.error(node, f"operator '{_OP_SYMBOLS.get(type(node.op), '?')}' "
                                 "is not allowed", "unary + or -")
            return [node.operand]
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        what = _DESCRIPTIONS.get(type(node), f"Python syntax '{type(node).__name__}'")
        raise self.error(node, f"{what} is not allowed")

    def constant(self, node: ast.Constant) -> casadi.SX:
        value = node.value
        if type(value) not in (int, float):  # excludes bool, complex, str, None
            kind = {bool: "boolean", complex: "complex number", str: "string",
                    bytes: "bytes"}.get(type(value), type(value).__name__)
            raise self.error(node, f"{kind} constant {value!r} is not allowed",
                             "a real number such as 2, 0.5 or 1.5e-3")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.error(node, f"number {self.segment(node)} is too large",
                             "a finite number")
        return casadi.SX(number)

    def name(self, node: ast.Name) -> casadi.SX:
        name = node.id
        if name.startswith("_"):
            raise self.error(node, f"name '{name}' is not allowed (leading underscore)",
                             "a defined name")
        if name in self.names:
            value = self.names[name]
            if isinstance(value, casadi.SX):
                return value
            if type(value) in (int, float):
                return casadi.SX(float(value))
            raise TypeError(f"names[{name!r}] must be a casadi.SX, "
                            f"not {type(value).__name__}")
        if name in ALLOWED_FUNCTIONS:
            arity = ALLOWED_FUNCTIONS[name][0]
            raise self.error(node, f"function '{name}' used without a call",
                             f"a call such as {name}({', '.join('xyz'[:arity])})")
        defined = sorted(self.names)
        listed = ", ".join(defined[:_MAX_LISTED_NAMES])
        if len(defined) > _MAX_LISTED_NAMES:
            listed += f", ... ({len(defined) - _MAX_LISTED_NAMES} more)"
        expected = f"one of the defined names: {listed}" if defined else "no names are defined"
        raise self.error(node, f"unknown name '{name}'{_suggest(name, defined)}", expected)

    def call(self, node: ast.Call) -> list[ast.AST]:
        func = node.func
        if not isinstance(func, ast.Name):
            raise self.error(node, "only calls of a function by its name are allowed",
                             _FUNCTIONS)
        if func.id not in ALLOWED_FUNCTIONS:
            raise self.error(node, f"function '{func.id}' is not allowed"
                             f"{_suggest(func.id, list(ALLOWED_FUNCTIONS))}", _FUNCTIONS)
        arity = ALLOWED_FUNCTIONS[func.id][0]
        signature = f"{func.id}({', '.join('xyz'[:arity])})"
        if node.keywords:
            raise self.error(node.keywords[0], f"keyword arguments to '{func.id}' "
                             "are not allowed", f"positional arguments: {signature}")
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.error(arg, f"starred argument to '{func.id}' is not allowed",
                                 f"positional arguments: {signature}")
        if len(node.args) != arity:
            raise self.error(node, f"'{func.id}' takes {arity} argument"
                             f"{'s' if arity != 1 else ''}, got {len(node.args)}", signature)
        return list(node.args)

    def combine(self, node: ast.AST, values: list[casadi.SX]) -> casadi.SX:
        """Apply `node`'s operation to its converted children on `values`."""
        try:
            if isinstance(node, ast.BinOp):
                right = values.pop()
                left = values.pop()
                return _BINARY[type(node.op)](left, right)
            if isinstance(node, ast.UnaryOp):
                return _UNARY[type(node.op)](values.pop())
            assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            arity, function = ALLOWED_FUNCTIONS[node.func.id]
            args = values[len(values) - arity:]
            del values[len(values) - arity:]
            return function(*args)
        except (RuntimeError, NotImplementedError, TypeError) as err:  # e.g. shape mismatch
            raise self.error(node, f"cannot build '{self.segment(node)}': {err}",
                             "operands of compatible shapes") from None

    def segment(self, node: ast.AST) -> str:
        """Source text of `node`, shortened for messages."""
        source = ast.get_source_segment(self.text, node) or "?"
        return source if len(source) <= 60 else source[:57] + "..."
