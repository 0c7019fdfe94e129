"""Tests for mmdesign.expr: values, hostile inputs, limits, messages."""

from __future__ import annotations

import ast
import builtins

import casadi
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mmdesign.expr import (
    ALLOWED_FUNCTIONS,
    MAX_AST_DEPTH,
    MAX_EXPRESSION_LENGTH,
    MAX_NESTING_DEPTH,
    ExprError,
    parse_expression,
)

NAMES_ORDER = ["x", "y", "z", "k0", "Ea", "R", "T", "temp", "a", "b"]
SYMS = {name: casadi.SX.sym(name) for name in NAMES_ORDER}


def evaluate(expr: casadi.SX, values: dict[str, float]) -> float:
    """Numerically evaluate `expr` with casadi.Function at `values`."""
    assert isinstance(expr, casadi.SX)
    f = casadi.Function("f", [SYMS[n] for n in NAMES_ORDER], [expr])
    return float(f(*[values.get(n, 0.0) for n in NAMES_ORDER]))


INPUTS = [
    {"x": 0.7, "y": -1.3, "z": 2.0, "k0": 1e6, "Ea": 5e4, "R": 8.314, "T": 350.0,
     "temp": 1.0, "a": 3.0, "b": -2.0},
    {"x": -2.5, "y": 0.1, "z": 0.5, "k0": 3.2e3, "Ea": 2e4, "R": 8.314, "T": 290.0,
     "temp": -4.0, "a": -1.0, "b": 1.0},
    {"x": 1.0, "y": 4.0, "z": -3.0, "k0": 7.0, "Ea": 1e3, "R": 1.0, "T": 1e3,
     "temp": 0.0, "a": 0.25, "b": 0.25},
]

VALUE_CASES = [
    ("k0*exp(-Ea/(R*T))", lambda v: v["k0"] * np.exp(-v["Ea"] / (v["R"] * v["T"]))),
    ("-x**2", lambda v: -(v["x"] ** 2)),
    ("2**3**2", lambda v: 512.0),
    ("(2**3)**2", lambda v: 64.0),
    ("-2**2", lambda v: -4.0),
    ("x**-1", lambda v: 1.0 / v["x"]),
    ("fmin(a, b) + fmax(a, b)", lambda v: min(v["a"], v["b"]) + max(v["a"], v["b"])),
    ("fmin(a, b) - 2*fmax(a, b)", lambda v: min(v["a"], v["b"]) - 2 * max(v["a"], v["b"])),
    ("pow(fabs(x), 0.25)", lambda v: abs(v["x"]) ** 0.25),
    ("pow(z, 2)", lambda v: v["z"] ** 2),
    ("fabs(-x)", lambda v: abs(v["x"])),
    ("1.5e-3 * x + 2E3 - .5 + 1e+2", lambda v: 1.5e-3 * v["x"] + 2e3 - 0.5 + 1e2),
    ("7/2", lambda v: 3.5),
    ("x - y - z", lambda v: v["x"] - v["y"] - v["z"]),
    ("x / y / z", lambda v: v["x"] / v["y"] / v["z"]),
    ("+x - -y", lambda v: v["x"] + v["y"]),
    ("sqrt(fabs(y)) + log(1 + x**2)", lambda v: np.sqrt(abs(v["y"])) + np.log(1 + v["x"] ** 2)),
    ("sin(x)*cos(y) - tanh(z)", lambda v: np.sin(v["x"]) * np.cos(v["y"]) - np.tanh(v["z"])),
    ("  x +\t1", lambda v: v["x"] + 1),
    ("(x +\n y)", lambda v: v["x"] + v["y"]),
]


@pytest.mark.parametrize(("text", "reference"), VALUE_CASES, ids=[c[0] for c in VALUE_CASES])
def test_values_match_numpy(text, reference):
    expr = parse_expression(text, SYMS)
    for values in INPUTS:
        assert evaluate(expr, values) == pytest.approx(reference(values), rel=1e-12, abs=1e-12)


def test_numbers_become_float_sx_constants():
    expr = parse_expression("2", {})
    assert isinstance(expr, casadi.SX)
    assert expr.is_constant()
    assert float(casadi.DM(expr)) == 2.0
    assert float(casadi.DM(parse_expression("1/4", {}))) == 0.25


def test_names_may_be_expressions_and_plain_numbers():
    x = SYMS["x"]
    expr = parse_expression("q + c", {"q": 2 * x, "c": 1.5})
    assert evaluate(expr, {"x": 3.0}) == 7.5


def test_bad_name_value_type_is_a_type_error():
    with pytest.raises(TypeError):
        parse_expression("x", {"x": "os"})


def test_allowed_functions_table():
    assert {name: arity for name, (arity, _) in ALLOWED_FUNCTIONS.items()} == {
        "exp": 1, "log": 1, "sqrt": 1, "pow": 2, "sin": 1, "cos": 1, "tanh": 1,
        "fabs": 1, "fmin": 2, "fmax": 2}


def test_documented_limits():
    assert (MAX_EXPRESSION_LENGTH, MAX_NESTING_DEPTH, MAX_AST_DEPTH) == (10_000, 100, 200)


# --- hostile inputs -----------------------------------------------------------

HOSTILE = [
    "x.__class__",
    "().__class__.__bases__",
    "open('f')",
    "eval('1')",
    "exec('x = 1')",
    "lambda: 1",
    "[x for x in y]",
    "{x: 1}",
    "(x, y)",
    "x[0]",
    "'abc'",
    "b'abc'",
    "f'{x}'",
    "x if y else z",
    "x < y",
    "x and y",
    "not x",
    "~x",
    "x % 2",
    "x // 2",
    "x ^ 2",
    "x @ y",
    "abs(x)",
    "exp(x, y)",
    "pow(x)",
    "exp()",
    "exp",
    "fmin + 1",
    "exp(x=1)",
    "exp(**{'x': 1})",
    "exp(*[x])",
    "(y := 1)",
    "True",
    "None",
    "...",
    "1j",
    "1e999",
    "_x",
    "__builtins__",
    "foo + 1",
    "x.real(1)",
    "",
    "   ",
    "x +",
    "x y",
    "x\x00",
    "x = 1",
    "import os",
    "\ud800",
    "exp(x)(y)",
]


class Spy:
    """While active: record imports, fail on eval/exec."""

    def __init__(self) -> None:
        self.active = False
        self.imported: list[str] = []
        self.evaluated: list[str] = []

    def __enter__(self) -> Spy:
        self.active = True
        return self

    def __exit__(self, *exc) -> None:
        self.active = False


def assert_nothing_run(spy: Spy) -> None:
    """No eval/exec and no imports (casadi's wrapper lazily imports numpy)."""
    assert spy.evaluated == []
    assert set(spy.imported) <= {"numpy"}, spy.imported


@pytest.fixture
def spy(monkeypatch):
    watcher = Spy()
    real_import = builtins.__import__

    def spy_import(name, *args, **kwargs):
        if watcher.active:
            watcher.imported.append(name)
        return real_import(name, *args, **kwargs)

    def forbidden(kind):
        real = getattr(builtins, kind)

        def wrapper(*args, **kwargs):
            if watcher.active:
                watcher.evaluated.append(kind)
                raise AssertionError(f"{kind} called")
            return real(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(builtins, "__import__", spy_import)
    monkeypatch.setattr(builtins, "eval", forbidden("eval"))
    monkeypatch.setattr(builtins, "exec", forbidden("exec"))
    return watcher


@pytest.mark.parametrize("text", HOSTILE, ids=[ascii(t)[:40] for t in HOSTILE])
def test_hostile_inputs_refused(text, spy):
    names = {"x": SYMS["x"], "y": SYMS["y"], "z": SYMS["z"]}
    with pytest.raises(ExprError) as info, spy:
        parse_expression(text, names)
    assert info.value.message
    assert isinstance(info.value.col, int) and 0 <= info.value.col <= len(text)
    assert_nothing_run(spy)


def test_import_system_not_executed(tmp_path, spy):
    target = tmp_path / "pwned_mmdesign"
    text = f"__import__('os').system('touch {target}')"
    with pytest.raises(ExprError) as info, spy:
        parse_expression(text, SYMS)
    assert not target.exists()
    assert_nothing_run(spy)
    assert "exp(x)" in info.value.expected  # says which functions are allowed


def test_spy_detects_imports_and_eval(spy):
    with spy:
        import json  # noqa: F401
        with pytest.raises(AssertionError):
            eval("1")
    assert spy.imported == ["json"] and spy.evaluated == ["eval"]


def test_valid_parse_does_not_eval(spy):
    with spy:
        expr = parse_expression("exp(x) + 1", SYMS)
    assert_nothing_run(spy)
    assert evaluate(expr, {"x": 0.0}) == 2.0


def test_plain_import_call_refused():
    with pytest.raises(ExprError) as info:
        parse_expression("__import__('os')", SYMS)
    assert "__import__" in info.value.message
    assert "fmin(x, y)" in info.value.expected


def test_non_whitelisted_function_message():
    with pytest.raises(ExprError) as info:
        parse_expression("abs(x)", SYMS)
    assert "'abs'" in info.value.message
    assert "did you mean 'fabs'?" in info.value.message
    for name in ALLOWED_FUNCTIONS:
        assert name in info.value.expected


def test_wrong_arity_message():
    with pytest.raises(ExprError) as info:
        parse_expression("x + exp(x, y)", SYMS)
    assert "takes 1 argument, got 2" in info.value.message
    assert info.value.expected == "exp(x)"
    assert info.value.col == 4


def test_function_without_call():
    with pytest.raises(ExprError) as info:
        parse_expression("2*exp", SYMS)
    assert "without a call" in info.value.message
    assert info.value.col == 2


def test_keyword_argument_refused():
    with pytest.raises(ExprError) as info:
        parse_expression("exp(x=1)", SYMS)
    assert "keyword" in info.value.message
    assert info.value.col == 4


def test_bool_and_complex_refused():
    for text, word in [("True", "boolean"), ("False + 1", "boolean"), ("1j", "complex"),
                       ("2 + 3j", "complex")]:
        with pytest.raises(ExprError) as info:
            parse_expression(text, SYMS)
        assert word in info.value.message


# --- names, suggestions, columns ----------------------------------------------

def test_unknown_name_with_suggestion():
    names = {"temp": SYMS["temp"], "x": SYMS["x"]}
    with pytest.raises(ExprError) as info:
        parse_expression("x + tempp", names)
    err = info.value
    assert "unknown name 'tempp'" in err.message
    assert "did you mean 'temp'?" in err.message
    assert err.expected == "one of the defined names: temp, x"
    assert err.col == 4
    assert "column 4" in str(err)


def test_unknown_name_without_suggestion():
    with pytest.raises(ExprError) as info:
        parse_expression("foo + 1", {"x": SYMS["x"]})
    assert info.value.message == "unknown name 'foo'"
    assert "x" in info.value.expected
    assert info.value.col == 0


def test_many_names_are_abbreviated_sorted():
    names = {f"v{i:03d}": casadi.SX.sym(f"v{i:03d}") for i in range(50)}
    with pytest.raises(ExprError) as info:
        parse_expression("qqq", names)
    expected = info.value.expected
    assert expected.startswith("one of the defined names: v000, v001, v002")
    assert "(30 more)" in expected
    assert "v049" not in expected


def test_underscore_names_refused_even_if_defined():
    with pytest.raises(ExprError) as info:
        parse_expression("_hidden + 1", {"_hidden": SYMS["x"]})
    assert "underscore" in info.value.message


def test_column_counts_characters_not_bytes():
    with pytest.raises(ExprError) as info:
        parse_expression("éé + foo", {"éé": SYMS["x"]})
    assert info.value.col == 5


def test_column_with_leading_whitespace_and_lines():
    with pytest.raises(ExprError) as info:
        parse_expression("   x + foo", SYMS)
    assert info.value.col == 7
    with pytest.raises(ExprError) as info:
        parse_expression("(x +\n  foo)", SYMS)
    assert info.value.col == 7


def test_syntax_error_column():
    with pytest.raises(ExprError) as info:
        parse_expression("x + * y", SYMS)
    assert "syntax" in info.value.message
    assert info.value.col == 4
    with pytest.raises(ExprError) as info:
        parse_expression("  x + * y", SYMS)
    assert info.value.col == 6


def test_non_string_refused():
    with pytest.raises(ExprError):
        parse_expression(3, SYMS)  # type: ignore[arg-type]


# --- limits ---------------------------------------------------------------------

def test_deep_parentheses_refused():
    text = "(" * 10_000 + "x" + ")" * 10_000
    with pytest.raises(ExprError) as info:
        parse_expression(text, SYMS)
    assert "too long" in info.value.message or "nested" in info.value.message


def test_nesting_limit_boundary():
    ok = "(" * MAX_NESTING_DEPTH + "x" + ")" * MAX_NESTING_DEPTH
    assert evaluate(parse_expression(ok, SYMS), {"x": 2.0}) == 2.0
    bad = "(" * (MAX_NESTING_DEPTH + 1) + "x" + ")" * (MAX_NESTING_DEPTH + 1)
    with pytest.raises(ExprError) as info:
        parse_expression(bad, SYMS)
    assert "nested too deeply" in info.value.message
    assert info.value.col == MAX_NESTING_DEPTH
    with pytest.raises(ExprError):
        parse_expression("[" * 101 + "x" + "]" * 101, SYMS)


def test_huge_sum_refused():
    text = "+".join(["1"] * 100_000)
    with pytest.raises(ExprError) as info:
        parse_expression(text, SYMS)
    assert "too long" in info.value.message


def test_length_limit_boundary():
    ok = "x" + " " * (MAX_EXPRESSION_LENGTH - 1)
    assert evaluate(parse_expression(ok, SYMS), {"x": 1.0}) == 1.0
    with pytest.raises(ExprError) as info:
        parse_expression(ok + " ", SYMS)
    assert "too long" in info.value.message


def test_ast_depth_limit():
    terms = MAX_AST_DEPTH - 10
    expr = parse_expression("+".join(["x"] * terms), SYMS)
    assert evaluate(expr, {"x": 1.0}) == terms
    with pytest.raises(ExprError) as info:
        parse_expression("+".join(["x"] * (MAX_AST_DEPTH + 10)), SYMS)
    assert "nested too deeply" in info.value.message


@pytest.mark.parametrize("text", [
    "-" * 9_999 + "x",
    "x**" * 3_333 + "x",
    "x+" * 4_999 + "x",
    "x" + ".a" * 4_999,
    "exp" + "(x)" * 3_000,
    "x" + "[0]" * 3_000,
    "not " * 2_499 + "x",
    "lambda:" * 1_428 + "x",
    "x<" * 4_999 + "x",
    "exp(" * 100 + "x" + ")" * 100 + "+x" * 4_000,
])
def test_pathological_inputs_within_length_limit(text):
    assert len(text) <= MAX_EXPRESSION_LENGTH
    with pytest.raises(ExprError):
        parse_expression(text, SYMS)


# --- property-based: random expressions vs. independent numpy evaluation -----------

HYP_NAMES = ["x", "y", "z"]

leaf = st.one_of(
    st.sampled_from(HYP_NAMES).map(lambda n: ("name", n)),
    st.integers(-5, 5).map(lambda i: ("num", i)),
    st.floats(-3, 3, allow_nan=False, allow_infinity=False).map(lambda f: ("num", f)),
    st.sampled_from([1.5e-3, 2e2, 1e-7, 0.25]).map(lambda f: ("num", f)),
)


def _safe_div(t):
    num, den = t
    return ("bin", "/", num, ("bin", "+", ("num", 1.5), ("call", "fabs", [den])))


def _safe_pow(t):
    base, exponent, as_call = t
    safe_base = ("bin", "+", ("num", 0.5), ("call", "fabs", [base]))
    if as_call:
        return ("call", "pow", [safe_base, ("num", exponent)])
    return ("bin", "**", safe_base, ("num", exponent))


def _extend(children):
    return st.one_of(
        st.tuples(st.sampled_from(["+", "-", "*"]), children, children)
        .map(lambda t: ("bin", t[0], t[1], t[2])),
        st.tuples(children, children).map(_safe_div),
        st.tuples(children, st.sampled_from([-2, -1.5, 0.5, 1, 2, 3]), st.booleans())
        .map(_safe_pow),
        st.tuples(st.sampled_from(["-", "+"]), children).map(lambda t: ("unary", t[0], t[1])),
        st.tuples(st.sampled_from(["sin", "cos", "tanh", "fabs"]), children)
        .map(lambda t: ("call", t[0], [t[1]])),
        st.tuples(st.sampled_from(["fmin", "fmax"]), children, children)
        .map(lambda t: ("call", t[0], [t[1], t[2]])),
        children.map(lambda c: ("call", "exp", [("call", "tanh", [c])])),
        children.map(lambda c: ("call", "sqrt", [("call", "fabs", [c])])),
        children.map(lambda c: ("call", "log", [("bin", "+", ("num", 1), ("call", "fabs", [c]))])),
    )


trees = st.recursive(leaf, _extend, max_leaves=12)

_NP_BINARY = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "**": np.power}
_NP_FUNCS = {"exp": np.exp, "log": np.log, "sqrt": np.sqrt, "pow": np.power, "sin": np.sin,
             "cos": np.cos, "tanh": np.tanh, "fabs": np.fabs, "fmin": np.fmin, "fmax": np.fmax}


def np_eval(tree, env: dict[str, float], magnitudes: list[float]) -> np.float64:
    """Independent numpy evaluation; records magnitudes of intermediates."""
    kind = tree[0]
    if kind == "num":
        value = np.float64(tree[1])
    elif kind == "name":
        value = np.float64(env[tree[1]])
    elif kind == "unary":
        inner = np_eval(tree[2], env, magnitudes)
        value = -inner if tree[1] == "-" else inner
    elif kind == "bin":
        value = _NP_BINARY[tree[1]](np_eval(tree[2], env, magnitudes),
                                    np_eval(tree[3], env, magnitudes))
    else:
        value = _NP_FUNCS[tree[1]](*[np_eval(a, env, magnitudes) for a in tree[2]])
    magnitudes.append(abs(float(value)))
    return value


def render_parenthesised(tree) -> str:
    """Fully parenthesised rendering."""
    kind = tree[0]
    if kind == "num":
        return f"({tree[1]!r})"
    if kind == "name":
        return tree[1]
    if kind == "unary":
        return f"({tree[1]}{render_parenthesised(tree[2])})"
    if kind == "bin":
        return f"({render_parenthesised(tree[2])} {tree[1]} {render_parenthesised(tree[3])})"
    return f"{tree[1]}({', '.join(render_parenthesised(a) for a in tree[2])})"


_AST_BINARY = {"+": ast.Add, "-": ast.Sub, "*": ast.Mult, "/": ast.Div, "**": ast.Pow}


def to_ast(tree) -> ast.expr:
    kind = tree[0]
    if kind == "num":
        const = ast.Constant(abs(tree[1]))
        return ast.UnaryOp(ast.USub(), const) if tree[1] < 0 or str(tree[1])[0] == "-" else const
    if kind == "name":
        return ast.Name(tree[1], ast.Load())
    if kind == "unary":
        return ast.UnaryOp(ast.USub() if tree[1] == "-" else ast.UAdd(), to_ast(tree[2]))
    if kind == "bin":
        return ast.BinOp(to_ast(tree[2]), _AST_BINARY[tree[1]](), to_ast(tree[3]))
    return ast.Call(ast.Name(tree[1], ast.Load()), [to_ast(a) for a in tree[2]], [])


def render_minimal(tree) -> str:
    """Rendering with only the parentheses precedence requires (via ast.unparse)."""
    return ast.unparse(ast.Expression(to_ast(tree)))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=trees,
       env=st.fixed_dictionaries({n: st.floats(-3, 3, allow_nan=False) for n in HYP_NAMES}))
def test_random_expressions_match_numpy(tree, env):
    magnitudes: list[float] = []
    with np.errstate(all="ignore"):
        expected = float(np_eval(tree, env, magnitudes))
    assume(np.isfinite(expected) and max(magnitudes) < 1e100)
    tolerance = 1e-10 * max(magnitudes) + 1e-12
    for text in (render_parenthesised(tree), render_minimal(tree)):
        got = evaluate(parse_expression(text, SYMS), env)
        assert np.isclose(got, expected, rtol=1e-9, atol=tolerance, equal_nan=True), (
            text, got, expected)
