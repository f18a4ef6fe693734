"""The expression grammar of nonlinear right-hand sides: trees, values, refusals, round trips."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from delay_env.expressions import (
    FUNCTIONS,
    MAX_DEPTH,
    MAX_LENGTH,
    RESERVED,
    ExpressionError,
    evaluate,
    is_reserved,
    lookups,
    params_used,
    parse_expression,
    to_text,
)

PARAMS = ("beta", "tau", "n", "gamma", "r", "K", "b", "h", "a")
STATES, INPUTS = 2, 1


def parse(text: str, states: int = STATES, inputs: int = INPUTS, params=PARAMS) -> tuple:
    return parse_expression(text, states=states, inputs=inputs, params=params)


def refusal(text: str, **sizes) -> ExpressionError:
    with pytest.raises(ExpressionError) as caught:
        parse(text, **sizes)
    return caught.value


# ---------------------------------------------------------------------------------------------
# Node forms

MACKEY_GLASS = "beta*x0(t - tau)/(1 + x0(t - tau)**n) - gamma*x0"


def test_mackey_glass_tree_and_its_one_lookup():
    lagged = ("delayed", "x", 0, ("param", "tau"))
    assert parse(MACKEY_GLASS) == (
        "sub",
        (
            "div",
            ("mul", ("param", "beta"), lagged),
            ("add", ("num", 1.0), ("pow", lagged, ("param", "n"))),
        ),
        ("mul", ("param", "gamma"), ("x", 0)),
    )
    tree = parse(MACKEY_GLASS)
    assert lookups(tree) == (("x", 0, ("param", "tau")),)  # the two x0(t - tau) are one
    assert params_used(tree) == ("beta", "tau", "n", "gamma")


def test_hutchinson_and_a_delayed_input_in_a_function():
    assert parse("r*x0*(1 - x0(t - tau)/K)") == (
        "mul",
        ("mul", ("param", "r"), ("x", 0)),
        ("sub", ("num", 1.0), ("div", ("delayed", "x", 0, ("param", "tau")), ("param", "K"))),
    )
    tree = parse("b*tanh(u0(t - h))")
    assert tree == ("mul", ("param", "b"), ("call", "tanh", (("delayed", "u", 0, ("param", "h")),)))
    assert lookups(tree) == (("u", 0, ("param", "h")),)


def test_a_time_varying_delay_keeps_its_tree():
    tree = parse("x0(t - (1 + 0.2*sin(t)))")
    delay = ("add", ("num", 1.0), ("mul", ("num", 0.2), ("call", "sin", (("t",),))))
    assert tree == ("delayed", "x", 0, delay)
    assert params_used(tree) == ()


@pytest.mark.parametrize(
    ("text", "tree"),
    [
        ("2", ("num", 2.0)),
        ("1e-3", ("num", 0.001)),
        ("t", ("t",)),
        ("x1", ("x", 1)),
        ("u0", ("u", 0)),
        ("a", ("param", "a")),
        ("-x0", ("neg", ("x", 0))),
        ("+x0", ("x", 0)),
        ("-(1)", ("neg", ("num", 1.0))),  # outside a delay nothing is folded
        ("x0 + x1", ("add", ("x", 0), ("x", 1))),
        ("x0 - x1", ("sub", ("x", 0), ("x", 1))),
        ("x0 * x1", ("mul", ("x", 0), ("x", 1))),
        ("x0 / x1", ("div", ("x", 0), ("x", 1))),
        ("x0 ** 2", ("pow", ("x", 0), ("num", 2.0))),
        ("-x0 ** 2", ("neg", ("pow", ("x", 0), ("num", 2.0)))),
        ("x0 ** x1 ** 2", ("pow", ("x", 0), ("pow", ("x", 1), ("num", 2.0)))),
        ("min(x0, x1, 3)", ("call", "min", (("x", 0), ("x", 1), ("num", 3.0)))),
        ("max(a, t)", ("call", "max", (("param", "a"), ("t",)))),
        ("abs(x0)", ("call", "abs", (("x", 0),))),
        ("x1(t)", ("x", 1)),  # the current value
        ("x0(t - 0)", ("x", 0)),
        ("x0(t - (2 - 2))", ("x", 0)),
        ("x0(t - 2*1.5)", ("delayed", "x", 0, ("num", 3.0))),  # folded
        ("x0(t - (2 - 3 + tau))", ("delayed", "x", 0, ("add", ("num", -1.0), ("param", "tau")))),
        ("x0(t - 2**3)", ("delayed", "x", 0, ("pow", ("num", 2.0), ("num", 3.0)))),  # not folded
        ("u0(t - a*t)", ("delayed", "u", 0, ("mul", ("param", "a"), ("t",)))),
        ("x0(\n  t - 1)", ("delayed", "x", 0, ("num", 1.0))),
        ("  x0", ("x", 0)),
    ],
)
def test_node_forms(text, tree):
    assert parse(text) == tree


def test_lookups_and_params_in_order_of_first_appearance():
    tree = parse("x1(t - h) * u0(t - a) + x0(t - h) + x1(t - h) + n * x1(t - b*t)")
    assert lookups(tree) == (
        ("x", 1, ("param", "h")),
        ("u", 0, ("param", "a")),
        ("x", 0, ("param", "h")),
        ("x", 1, ("mul", ("param", "b"), ("t",))),
    )
    assert params_used(tree) == ("h", "a", "n", "b")


def test_reserved_names():
    assert RESERVED == frozenset({"t", *FUNCTIONS})
    assert FUNCTIONS["exp"] == (1, 1) and FUNCTIONS["max"] == (2, None)
    for name in ("t", "exp", "min", "x0", "x12", "u3"):
        assert is_reserved(name)
    for name in ("tau", "x", "xa", "u", "x0a", "beta"):
        assert not is_reserved(name)


# ---------------------------------------------------------------------------------------------
# Values


def no_lookup(kind, j, s):
    raise AssertionError("no delayed value expected")


def test_evaluate_mackey_glass_by_hand():
    params = {"beta": 2.0, "tau": 1.5, "n": 10.0, "gamma": 1.0}
    calls = []

    def delayed(kind, j, s):
        calls.append((kind, j, s))
        return 1.2

    value = evaluate(
        parse(MACKEY_GLASS), t=4.0, x=[0.9, 0.0], u=[0.0], params=params, delayed=delayed
    )
    assert value == pytest.approx(2.0 * 1.2 / (1 + 1.2**10) - 1.0 * 0.9, rel=1e-15)
    assert calls == [("x", 0, 2.5), ("x", 0, 2.5)]


def test_evaluate_time_varying_delay_and_functions():
    def delayed(kind, j, s):
        return {"x": 10.0, "u": 100.0}[kind] + j + s

    tree = parse("x1(t - (1 + 0.2*sin(t))) + exp(-x0) * sqrt(u0) - max(a, 3, t) / log(2)")
    value = evaluate(tree, t=2.0, x=[0.5, 7.0], u=[4.0], params={"a": 5.0}, delayed=delayed)
    lag = 2.0 - (1 + 0.2 * math.sin(2.0))
    assert value == pytest.approx(11.0 + lag + math.exp(-0.5) * 2.0 - 5.0 / math.log(2))


def test_evaluate_pow_neg_and_abs():
    tree = parse("-x0 ** 2 + abs(x1) + tanh(t) / cos(a) + tan(u0)")
    value = evaluate(tree, t=0.3, x=[3.0, -2.0], u=[0.1], params={"a": 0.4}, delayed=no_lookup)
    assert value == pytest.approx(-9.0 + 2.0 + math.tanh(0.3) / math.cos(0.4) + math.tan(0.1))
    with pytest.raises(ValueError):  # math.pow: no complex result
        evaluate(parse("x0 ** 0.5"), t=0, x=[-1.0, 0], u=[0], params={}, delayed=no_lookup)


# ---------------------------------------------------------------------------------------------
# Refusals


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("x0 + y", 6, "unknown name 'y' (allowed: t, x0..x1, u0, the parameters"),
        ("x0(t + 1)", 4, "x0(...) takes one argument of the form t - delay"),
        ("x0(2)", 4, "of the form t - delay"),
        ("1 + x0(t - x1)", 12, "a delay may not depend on the state (x1)"),
        ("x0(t - u0)", 8, "a delay may not depend on the input (u0)"),
        ("x0(t - x1(t - 1))", 8, "a delay may not depend on the state"),
        ("x0()", 1, "takes one argument"),
        ("x0(t-1, t-2)", 1, "takes one argument"),
        ("x0(t - tau - 1)", 4, "write t - (a + b)"),
        ("x0(t - -1)", 8, "a delay must be >= 0, got -1"),
        ("x0(t - (1 - 3))", 9, "a delay must be >= 0, got -2"),
        ("x0(t - sin(4))", 8, "a delay must be >= 0"),
        ("x0(t - 1/0)", 9, "division by zero"),
        ("x0(t - log(0))", 8, "math domain error"),
        ("x0 % 2", 4, "'%' is not allowed (allowed operators: + - * / **)"),
        ("x0 // 2", 4, "'//' is not allowed"),
        ("x0 @ x1", 4, "'@' is not allowed"),
        ("x0 ^ x1", 4, "'^' is not allowed"),
        ("(x0) & (x1)", 6, "'&' is not allowed"),
        ("~x0", 1, "'~' is not allowed"),
        ("not x0", 1, "'not' is not allowed"),
        ("x5", 1, "'x5' is not defined (states: x0..x1)"),
        ("2 * u1", 5, "'u1' is not defined (inputs: u0)"),
        ("x01", 1, "'x01' is not defined"),
        ("exp", 1, "'exp' is a function"),
        ("1 + a(2)", 5, "'a' is a parameter, not a function"),
        ("t(1)", 1, "'t' is time"),
        ("foo(1)", 1, "unknown function 'foo'"),
        ("exp(1, 2)", 1, "exp(...) takes one argument"),
        ("min(1)", 1, "min(...) takes 2 or more arguments"),
        ("exp(x=1)", 1, "positional only"),
        ("max(*x0)", 1, "positional only"),
        ("math.exp(1)", 1, "attribute access is not allowed"),
        ("x0[0]", 1, "a subscript is not allowed"),
        ("x0 < 1", 1, "a comparison is not allowed"),
        ("x0 and x1", 1, "'and'/'or' is not allowed"),
        ("lambda: 1", 1, "a lambda is not allowed"),
        ("1, 2", 1, "a tuple is not allowed"),
        ("x0 + 'a'", 6, "a string is not allowed"),
        ("True", 1, "a boolean is not allowed"),
        ("2j", 1, "a complex is not allowed"),
        ("1e999", 1, "a number must be finite"),
        ("(1)(2)", 1, "only a named function may be called"),
        ("", 1, "the expression is empty"),
        ("   ", 1, "the expression is empty"),
        ("x0 +", None, "syntax error:"),  # the column is the Python parser's
        ("  (x0", 3, "syntax error: '(' was never closed"),
        ("(x0 +\n y + 1))", 14, "syntax error: unmatched ')'"),
        ("(x0(t - 1) +\n y)", 15, "unknown name 'y'"),
    ],
)
def test_refusals_name_the_column(text, column, words):
    error = refusal(text)
    assert words in error.reason
    if column is not None:
        assert error.column == column
    assert str(error) == f"column {error.column}: {error.reason}"
    assert "\n" not in str(error)


def test_column_counts_characters_not_bytes():
    assert refusal("é % 2").column == 3  # 'é' is one character, two UTF-8 bytes
    assert refusal("(x0 +\n  é % y)").column == 11


def test_too_long_too_deep_and_not_a_string():
    assert "longer than 2000" in refusal("x0 + " * 400 + "x0").reason
    assert refusal("1+" * (MAX_LENGTH // 2 - 1) + "1").reason.startswith("the expression is nested")
    assert "nested" in refusal("-" * (MAX_DEPTH + 5) + "x0").reason
    assert "must be a string" in refusal(3).reason


def test_no_inputs_and_one_state():
    error = refusal("x0 + u0", states=1, inputs=0)
    assert "the scenario has no inputs" in error.reason and error.column == 6
    assert "(allowed: t, x0, the parameters" in refusal("z", states=1, inputs=0).reason


def test_reserved_parameter_names_are_refused_and_non_identifiers_ignored():
    assert "reserved name" in refusal("x0", params=("tau", "exp")).reason
    assert "reserved name" in refusal("x0", params=("x3",)).reason
    assert parse("x0", params=("a-b", "tau")) == ("x", 0)
    assert "unknown name 'b'" in refusal("a - b", params=("a-b", "a")).reason


def test_errors_pickle():
    import pickle

    error = pickle.loads(pickle.dumps(ExpressionError(3, "bad")))
    assert (error.column, error.reason, str(error)) == (3, "bad", "column 3: bad")


# ---------------------------------------------------------------------------------------------
# Properties

NAMES = ("tau", "beta", "k_2")
BINARY = ("add", "sub", "mul", "div", "pow")
FOLDED = ("add", "sub", "mul", "div")


def pure(node: tuple) -> bool:
    """Whether the parser folds `node` inside a delay: numbers under + - * / and unary minus."""
    if node[0] == "num":
        return True
    if node[0] == "neg":
        return pure(node[1])
    return node[0] in FOLDED and pure(node[1]) and pure(node[2])


def has_name(node: tuple) -> bool:
    if node[0] in ("t", "param"):
        return True
    if node[0] == "call":
        children = node[2]
    elif node[0] == "neg":
        children = (node[1],)
    else:
        children = node[1:] if node[0] in BINARY else ()
    return any(has_name(child) for child in children)


numbers = st.floats(min_value=0, max_value=1e6, allow_nan=False, allow_infinity=False)


def calls(children: st.SearchStrategy) -> st.SearchStrategy:
    one = st.tuples(st.sampled_from([f for f, (low, _) in FUNCTIONS.items() if low == 1]), children)
    many = st.tuples(st.sampled_from(["min", "max"]), st.lists(children, min_size=2, max_size=3))
    return st.one_of(
        one.map(lambda pair: ("call", pair[0], (pair[1],))),
        many.map(lambda pair: ("call", pair[0], tuple(pair[1]))),
    )


def unfoldable(node: tuple) -> tuple:
    """`node`, or a name when it is a pure-number part (the parser would fold its negation)."""
    return ("param", "tau") if pure(node) else node


def delay_binary(parts) -> tuple:
    tag, left, right = parts
    if tag in FOLDED and pure(left) and pure(right):
        right = ("param", "beta")
    return (tag, left, right)


delay_leaves = st.one_of(
    numbers.map(lambda v: ("num", v)),
    numbers.filter(lambda v: v > 0).map(lambda v: ("num", -v)),
    st.just(("t",)),
    st.sampled_from(NAMES).map(lambda name: ("param", name)),
)
delay_trees = st.recursive(
    delay_leaves,
    lambda children: st.one_of(
        st.tuples(st.sampled_from(BINARY), children, children).map(delay_binary),
        children.map(lambda node: ("neg", unfoldable(node))),
        calls(children),
    ),
    max_leaves=6,
)


def whole_delay(node: tuple) -> tuple:
    """A delay as the parser keeps it: a positive number, or one with a name in it."""
    if has_name(node):
        return node
    value = abs(node[1]) if node[0] == "num" else 0.0
    return ("num", value if value > 0 else 1.5)


leaves = st.one_of(
    numbers.map(lambda v: ("num", v)),
    st.just(("t",)),
    st.integers(0, 2).map(lambda j: ("x", j)),
    st.integers(0, 1).map(lambda j: ("u", j)),
    st.sampled_from(NAMES).map(lambda name: ("param", name)),
    st.tuples(st.sampled_from("xu"), st.integers(0, 1), delay_trees).map(
        lambda parts: ("delayed", parts[0], parts[1], whole_delay(parts[2]))
    ),
)
trees = st.recursive(
    leaves,
    lambda children: st.one_of(
        st.tuples(st.sampled_from(BINARY), children, children),
        children.map(lambda node: ("neg", node)),
        calls(children),
    ),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(trees)
def test_round_trip_through_text(tree):
    text = to_text(tree)
    assert parse_expression(text, states=3, inputs=2, params=NAMES) == tree, text


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.sampled_from(list("x0u1t()+-*/%,. e^@[]'\n")),
            st.sampled_from(["tau", "exp", "min", "**", "x0(t - ", "lambda", "1e9", "if"]),
            st.characters(),
        ),
        max_size=30,
    ).map("".join)
)
def test_junk_parses_or_raises_expression_error(text):
    try:
        tree = parse_expression(text, states=2, inputs=1, params=NAMES)
    except ExpressionError as error:
        assert 1 <= error.column <= len(text) + 1
        assert "\n" not in str(error)
    else:
        assert parse_expression(to_text(tree), states=2, inputs=1, params=NAMES) == tree
