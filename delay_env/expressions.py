"""The expressions of a nonlinear right-hand side: ``rhs = ["beta * x0(t - tau) / ..."]``.

One string per state is added to the linear terms and kernels, giving the paper's model (23),
x'(t) = f(t, x(t), x(t - h), u(t - h)). The text is parsed by `ast.parse` in ``eval`` mode and the
resulting syntax tree is walked against a whitelist; nothing of it is ever evaluated or compiled
as Python. The result is a small tree of nested tuples (see `parse_expression`) that the symbolic
derivatives, the code generator and the plain interpreter `evaluate` all read.

The grammar:

- numbers (int or float literals), ``t``, ``x0 .. x{n-1}``, ``u0 .. u{p-1}``, parameter names;
- delayed values ``x0(t - D)`` and ``u1(t - D)``, where D is a delay expression: numbers,
  parameters, ``t``, operators and functions, but no state, input or delayed value. A delay
  with no name in it must be >= 0; a delay that folds to 0 is the current value;
- binary ``+ - * / **``, unary ``-`` and ``+``, parentheses;
- ``exp log sqrt sin cos tan tanh abs`` of one argument, ``min max`` of two or more.

Anything else is an `ExpressionError` naming the 1-based column of the offending part.
"""

from __future__ import annotations

import ast
import math
import re
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

__all__ = [
    "FUNCTIONS",
    "MAX_DEPTH",
    "MAX_LENGTH",
    "RESERVED",
    "ExpressionError",
    "evaluate",
    "is_reserved",
    "lookups",
    "params_used",
    "parse_expression",
    "to_text",
]

#: The functions an expression may call: name -> (fewest arguments, most or None for no limit).
FUNCTIONS: dict[str, tuple[int, int | None]] = {
    "exp": (1, 1),
    "log": (1, 1),
    "sqrt": (1, 1),
    "sin": (1, 1),
    "cos": (1, 1),
    "tan": (1, 1),
    "tanh": (1, 1),
    "abs": (1, 1),
    "min": (2, None),
    "max": (2, None),
}
#: Names a parameter may not take; ``x<j>`` and ``u<j>`` are reserved too (see `is_reserved`).
RESERVED: frozenset[str] = frozenset({"t", *FUNCTIONS})
#: Longest text accepted, in characters.
MAX_LENGTH = 2000
#: Deepest nesting of the tree accepted: every reader of the tree recurses, so keep them all
#: far from Python's recursion limit.
MAX_DEPTH = 100

_ENTRY = re.compile(r"([xu])([0-9]+)")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_BINARY = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul", ast.Div: "div", ast.Pow: "pow"}
_REFUSED_OPERATORS = {
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.MatMult: "@",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.BitAnd: "&",
}
_REFUSED_UNARY = {ast.Not: "not", ast.Invert: "~"}
# What each refused construct is called in a message.
_CONSTRUCTS = {
    ast.Attribute: "attribute access",
    ast.Subscript: "a subscript",
    ast.Compare: "a comparison",
    ast.BoolOp: "'and'/'or'",
    ast.IfExp: "'if ... else'",
    ast.Lambda: "a lambda",
    ast.Tuple: "a tuple",
    ast.List: "a list",
    ast.Set: "a set",
    ast.Dict: "a dict",
    ast.JoinedStr: "an f-string",
    ast.NamedExpr: "':='",
    ast.Starred: "'*'",
    ast.Slice: "a slice",
}
_ALLOWED_OPERATORS = "(allowed operators: + - * / **)"
_FUNCTION_LIST = " ".join(FUNCTIONS)
_NUMERIC_OPS = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b,
}
_MATH = {
    "exp": math.exp,
    "log": math.log,
    "sqrt": math.sqrt,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "tanh": math.tanh,
    "abs": math.fabs,
    "min": min,
    "max": max,
}


class ExpressionError(ValueError):
    """One thing wrong in an expression.

    Parameters
    ----------
    column : int
        1-based position in the text (over all its lines) of the offending part.
    reason : str
        What is wrong and what is allowed, one line.
    """

    def __init__(self, column: int, reason: str) -> None:
        self.column = column
        self.reason = " ".join(str(reason).split())
        super().__init__(f"column {column}: {self.reason}")

    def __reduce__(self):
        return type(self), (self.column, self.reason)


def is_reserved(name: str) -> bool:
    """Whether `name` is ``t``, a function name, or of the form ``x<digits>`` / ``u<digits>``."""
    return name in RESERVED or _ENTRY.fullmatch(name) is not None


# ---------------------------------------------------------------------------------------------
# Parsing


class _Source:
    """The text being parsed, and how to turn the parser's (line, byte column) into a column."""

    def __init__(self, text: str, lead: int) -> None:
        self.text = text
        self.lead = lead  # characters of leading whitespace stripped before parsing
        self.lines = text.split("\n")
        self.starts = [0]
        for line in self.lines[:-1]:
            self.starts.append(self.starts[-1] + len(line) + 1)

    def column(self, lineno: int | None, byte_offset: int | None) -> int:
        """1-based column in the original text of a (1-based line, 0-based UTF-8 byte) position."""
        if lineno is None or not 1 <= lineno <= len(self.lines):
            return self.lead + 1
        line = self.lines[lineno - 1]
        chars = len(line.encode("utf-8")[: max(byte_offset or 0, 0)].decode("utf-8", "ignore"))
        return self.lead + self.starts[lineno - 1] + chars + 1

    def char_column(self, lineno: int | None, offset: int | None) -> int:
        """1-based column in the original text of a (1-based line, 1-based character) position."""
        if lineno is None or not 1 <= lineno <= len(self.lines):
            lineno = 1
        column = self.lead + self.starts[lineno - 1] + max(offset or 1, 1)
        return min(column, self.lead + len(self.text) + 1)

    def at(self, node: ast.AST) -> int:
        return self.column(getattr(node, "lineno", None), getattr(node, "col_offset", None))

    def operator_at(self, node: ast.BinOp, symbol: str) -> int:
        """The column of the operator of `node` (the node's own column when it is not found)."""
        start = self.at(node.left) - self.lead - 1
        start += _span(self, node.left)
        end = self.at(node.right) - self.lead - 1
        found = self.text.find(symbol, start, max(end, start))
        return self.lead + found + 1 if found >= 0 else self.at(node)


def _span(source: _Source, node: ast.AST) -> int:
    """Characters from the start of `node` to its end (0 when the parser gave no end)."""
    end_line, end_col = getattr(node, "end_lineno", None), getattr(node, "end_col_offset", None)
    if end_line is None or end_col is None:
        return 0
    return max(source.column(end_line, end_col) - source.at(node), 0)


class _Parser:
    """The whitelist walk of one syntax tree."""

    def __init__(self, source: _Source, states: int, inputs: int, params: frozenset[str]) -> None:
        self.source = source
        self.states = states
        self.inputs = inputs
        self.params = params

    def fail(self, node: ast.AST, reason: str) -> ExpressionError:
        return ExpressionError(self.source.at(node), reason)

    def allowed_names(self) -> str:
        """The names this expression may use, for the message about an unknown one."""
        parts = ["t", _range_text("x", self.states)]
        if self.inputs:
            parts.append(_range_text("u", self.inputs))
        if self.params:
            names = sorted(self.params)
            shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
            parts.append(f"the parameters {shown}")
        return ", ".join(parts) + f", and {_FUNCTION_LIST}"

    def build(self, node: ast.AST, depth: int, in_delay: bool = False) -> tuple:
        """The tree of `node`; `in_delay` when it is part of a delay."""
        if depth > MAX_DEPTH:
            raise self.fail(node, f"the expression is nested more than {MAX_DEPTH} deep")
        if isinstance(node, ast.Constant):
            return self.number(node)
        if isinstance(node, ast.Name):
            return self.name(node, in_delay)
        if isinstance(node, ast.BinOp):
            return self.binary(node, depth, in_delay)
        if isinstance(node, ast.UnaryOp):
            return self.unary(node, depth, in_delay)
        if isinstance(node, ast.Call):
            return self.call(node, depth, in_delay)
        what = _CONSTRUCTS.get(type(node), "this construct")
        raise self.fail(
            node, f"{what} is not allowed (allowed: numbers, names, + - * / **, function calls)"
        )

    def number(self, node: ast.Constant) -> tuple:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = {bool: "a boolean", str: "a string", bytes: "a string", complex: "a complex"}
            what = kind.get(type(value), repr(value))
            raise self.fail(node, f"{what} is not allowed (allowed: int and float numbers)")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.fail(node, "a number must be finite (at most about 1.8e308)")
        return ("num", number)

    def name(self, node: ast.Name, in_delay: bool) -> tuple:
        name = node.id
        if name == "t":
            return ("t",)
        entry = _ENTRY.fullmatch(name)
        if entry:
            kind, index = entry.group(1), self.entry_index(node, name)
            if in_delay:
                what = "state" if kind == "x" else "input"
                raise self.fail(node, f"a delay may not depend on the {what} ({name})")
            return (kind, index)
        if name in self.params:
            return ("param", name)
        if name in FUNCTIONS:
            raise self.fail(node, f"'{name}' is a function: call it, as in {name}(...)")
        raise self.fail(node, f"unknown name '{name}' (allowed: {self.allowed_names()})")

    def entry_index(self, node: ast.AST, name: str) -> int:
        """j of a name ``x<j>`` or ``u<j>``, checked against the number of states or inputs."""
        kind, digits = name[0], name[1:]
        count = self.states if kind == "x" else self.inputs
        what = "states" if kind == "x" else "inputs"
        if count == 0:
            raise self.fail(node, f"'{name}' is not defined: the scenario has no {what}")
        index = int(digits)
        if digits != str(index) or index >= count:
            allowed = _range_text(kind, count)
            raise self.fail(node, f"'{name}' is not defined ({what}: {allowed})")
        return index

    def binary(self, node: ast.BinOp, depth: int, in_delay: bool) -> tuple:
        tag = _BINARY.get(type(node.op))
        if tag is None:
            symbol = _REFUSED_OPERATORS.get(type(node.op), type(node.op).__name__)
            column = self.source.operator_at(node, symbol)
            raise ExpressionError(column, f"'{symbol}' is not allowed {_ALLOWED_OPERATORS}")
        left = self.build(node.left, depth + 1, in_delay)
        right = self.build(node.right, depth + 1, in_delay)
        if in_delay and tag in _NUMERIC_OPS and left[0] == right[0] == "num":
            return self.fold(node, tag, left[1], right[1])
        return (tag, left, right)

    def fold(self, node: ast.BinOp, tag: str, left: float, right: float) -> tuple:
        """A pure-number part of a delay, computed."""
        if tag == "div" and right == 0:
            raise ExpressionError(self.source.operator_at(node, "/"), "division by zero in a delay")
        value = _NUMERIC_OPS[tag](left, right)
        if not math.isfinite(value):
            raise self.fail(node, "this part of a delay is not a finite number")
        return ("num", value)

    def unary(self, node: ast.UnaryOp, depth: int, in_delay: bool) -> tuple:
        if isinstance(node.op, ast.UAdd):
            return self.build(node.operand, depth + 1, in_delay)
        if not isinstance(node.op, ast.USub):
            symbol = _REFUSED_UNARY.get(type(node.op), type(node.op).__name__)
            raise self.fail(node, f"'{symbol}' is not allowed {_ALLOWED_OPERATORS}")
        operand = self.build(node.operand, depth + 1, in_delay)
        if in_delay and operand[0] == "num":
            return ("num", -operand[1])
        return ("neg", operand)

    def call(self, node: ast.Call, depth: int, in_delay: bool) -> tuple:
        if isinstance(node.func, (ast.Attribute, ast.Subscript)):
            self.build(node.func, depth + 1, in_delay)  # raises, naming the construct
        if not isinstance(node.func, ast.Name):
            raise self.fail(node, f"only a named function may be called ({_FUNCTION_LIST})")
        name = node.func.id
        if _ENTRY.fullmatch(name):
            if in_delay:
                what = "state" if name[0] == "x" else "input"
                raise self.fail(node, f"a delay may not depend on the {what} ({name}(...))")
            return self.delayed(node, name, depth)
        if name in self.params:
            raise self.fail(node, f"'{name}' is a parameter, not a function")
        if name == "t":
            raise self.fail(node, "'t' is time, not a function")
        if name not in FUNCTIONS:
            raise self.fail(node, f"unknown function '{name}' (allowed: {_FUNCTION_LIST})")
        fewest, most = FUNCTIONS[name]
        count = len(node.args)
        starred = any(isinstance(arg, ast.Starred) for arg in node.args)
        if node.keywords or starred or count < fewest or (most is not None and count > most):
            wanted = "one argument" if most == 1 else f"{fewest} or more arguments"
            raise self.fail(node, f"{name}(...) takes {wanted}, positional only")
        args = tuple(self.build(arg, depth + 1, in_delay) for arg in node.args)
        return ("call", name, args)

    def delayed(self, node: ast.Call, name: str, depth: int) -> tuple:
        """``x_j(t - D)``, ``x_j(t)``: a delayed value, or the current one when D folds to 0."""
        kind = name[0]
        index = self.entry_index(node.func, name)
        form = f"{name}(...) takes one argument of the form t - delay"
        if node.keywords or len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
            raise self.fail(node, form)
        arg = node.args[0]
        if isinstance(arg, ast.Name) and arg.id == "t":
            return (kind, index)
        is_t = isinstance(getattr(arg, "left", None), ast.Name) and arg.left.id == "t"
        if not (isinstance(arg, ast.BinOp) and isinstance(arg.op, ast.Sub) and is_t):
            if isinstance(arg, ast.BinOp) and isinstance(arg.op, ast.Add) and is_t:
                raise self.fail(arg, f"{form} (a value ahead of t is not known)")
            chained = isinstance(getattr(arg, "left", None), ast.BinOp)
            is_chain = chained and isinstance(arg.left.left, ast.Name) and arg.left.left.id == "t"
            raise self.fail(arg, f"{form} (write t - (a + b) for a sum)" if is_chain else form)
        delay = self.build(arg.right, depth + 1, True)
        if not params_used(delay) and not _uses_time(delay):
            value = self.delay_value(arg.right, delay)
            if value < 0:
                raise self.fail(arg.right, f"a delay must be >= 0, got {value:g}")
            if delay[0] == "num" and value == 0:
                return (kind, index)
        return ("delayed", kind, index, delay)

    def delay_value(self, node: ast.AST, delay: tuple) -> float:
        """The value of a delay without names (not all of it folds: ``exp(1)``, ``2**3``)."""
        if delay[0] == "num":
            return delay[1]
        try:
            value = _evaluate(delay, _NO_VALUES)
        except (ArithmeticError, ValueError) as error:
            reason = f"a delay must be a number >= 0; this one fails ({error})"
            raise self.fail(node, reason) from None
        if not math.isfinite(value):
            raise self.fail(node, "a delay must be a finite number >= 0")
        return value


def _range_text(kind: str, count: int) -> str:
    return f"{kind}0" if count == 1 else f"{kind}0..{kind}{count - 1}"


def parse_expression(text: str, *, states: int, inputs: int, params: Iterable[str]) -> tuple:
    """The tree of one right-hand-side expression, checked against the grammar.

    Parameters
    ----------
    text : str
        The expression, at most `MAX_LENGTH` characters; it may span lines.
    states, inputs : int
        n and p: the names ``x0 .. x{n-1}`` and ``u0 .. u{p-1}`` exist.
    params : iterable of str
        The parameter names the expression may use. Names that are not identifiers cannot
        appear in an expression and are ignored.

    Returns
    -------
    tuple
        Nested tuples, the first element of each a tag: ``("num", float)``, ``("t",)``,
        ``("x", j)``, ``("u", j)``, ``("param", name)``, ``("delayed", "x" | "u", j, delay)``,
        ``("neg", a)``, ``("add" | "sub" | "mul" | "div" | "pow", a, b)``,
        ``("call", fname, (arg, ...))``. Numbers are >= 0 except inside a delay, whose
        pure-number parts (``+ - * /`` and unary minus of numbers) are folded into one number.

    Raises
    ------
    ExpressionError
        For the first thing outside the grammar, with its column; also when a parameter has a
        reserved name (`is_reserved`), which would be ambiguous.
    """
    if not isinstance(text, str):
        raise ExpressionError(1, f"an expression must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(MAX_LENGTH + 1, f"the expression is longer than {MAX_LENGTH} chars")
    names = frozenset(name for name in params if _IDENTIFIER.fullmatch(name))
    for name in sorted(names):
        if is_reserved(name):
            raise ExpressionError(
                1, f"the parameter '{name}' has a reserved name (t, x<j>, u<j>, {_FUNCTION_LIST})"
            )
    body = text.lstrip()
    source = _Source(body, len(text) - len(body))
    if not body:
        raise ExpressionError(1, "the expression is empty")
    for position, char in enumerate(text):
        if "\ud800" <= char <= "\udfff" or char == "\x00":
            raise ExpressionError(position + 1, f"the character {char!r} is not allowed")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SyntaxWarnings of odd junk are not our messages
            tree = ast.parse(body, mode="eval")
    except SyntaxError as error:
        column = source.char_column(error.lineno, error.offset)
        raise ExpressionError(column, f"syntax error: {error.msg}") from None
    except (ValueError, RecursionError, MemoryError) as error:
        raise ExpressionError(1, f"syntax error: {error}") from None
    parser = _Parser(source, states, inputs, names)
    return parser.build(tree.body, 1)


# ---------------------------------------------------------------------------------------------
# Reading a tree


def _children(node: tuple) -> tuple:
    tag = node[0]
    if tag in ("add", "sub", "mul", "div", "pow"):
        return node[1:]
    if tag == "neg":
        return (node[1],)
    if tag == "delayed":
        return (node[3],)
    if tag == "call":
        return node[2]
    return ()


def _walk(node: tuple) -> Iterator[tuple]:
    """Every node of the tree, depth-first, left to right, the node before its children."""
    yield node
    for child in _children(node):
        yield from _walk(child)


def _uses_time(node: tuple) -> bool:
    return any(part[0] == "t" for part in _walk(node))


def lookups(tree: tuple) -> tuple[tuple[str, int, tuple], ...]:
    """The distinct delayed values ``(kind, j, delay)`` of `tree`, in order of first appearance.

    Depth-first, left to right. A delay that is ``("num", 0.0)`` never occurs: the parser turns
    ``x0(t - 0)`` into the current value ``("x", 0)``.
    """
    found = (node[1:] for node in _walk(tree) if node[0] == "delayed")
    return tuple(dict.fromkeys(found))


def params_used(tree: tuple) -> tuple[str, ...]:
    """The distinct parameter names of `tree`, delays included, in order of first appearance."""
    return tuple(dict.fromkeys(node[1] for node in _walk(tree) if node[0] == "param"))


class _Values:
    """What `evaluate` reads the names from."""

    def __init__(self, t, x, u, params, delayed) -> None:
        self.t, self.x, self.u, self.params, self.delayed = t, x, u, params, delayed


def _no_lookup(kind: str, j: int, s: float) -> float:
    raise ValueError("a delay has no delayed values")


_NO_VALUES = _Values(0.0, (), (), {}, _no_lookup)


def evaluate(
    tree: tuple,
    *,
    t: float,
    x: Any,
    u: Any,
    params: Mapping[str, float],
    delayed: Callable[[str, int, float], float],
) -> float:
    """The value of `tree`: a plain recursive interpreter over its tags (no ``eval``).

    Parameters
    ----------
    tree : tuple
        A tree of `parse_expression`.
    t : float
        The time.
    x : array_like, shape (n,)
        The current state x(t).
    u : array_like, shape (p,)
        The current input u(t).
    params : mapping of str to float
        The value of every parameter the tree uses (`params_used`).
    delayed : callable
        ``delayed(kind, j, s)`` returns x_j(s) (kind ``"x"``) or u_j(s) (``"u"``), called for a
        delayed value at time ``s = t - delay``.

    Returns
    -------
    float
        The value, with the `math` module's functions; ``**`` is `math.pow`, so a negative
        base with a fractional exponent raises `ValueError` rather than giving a complex.

    Raises
    ------
    ValueError, ArithmeticError
        As `math` raises them (``log(0)``, ``sqrt(-1)``, overflow, division by zero).
    """
    return _evaluate(tree, _Values(t, x, u, params, delayed))


def _evaluate(node: tuple, values: _Values) -> float:
    tag = node[0]
    if tag == "num":
        return node[1]
    if tag == "t":
        return float(values.t)
    if tag == "x":
        return float(values.x[node[1]])
    if tag == "u":
        return float(values.u[node[1]])
    if tag == "param":
        return float(values.params[node[1]])
    if tag == "delayed":
        delay = _evaluate(node[3], values)
        return float(values.delayed(node[1], node[2], float(values.t) - delay))
    if tag == "neg":
        return -_evaluate(node[1], values)
    if tag == "pow":
        return math.pow(_evaluate(node[1], values), _evaluate(node[2], values))
    if tag in _NUMERIC_OPS:
        return _NUMERIC_OPS[tag](_evaluate(node[1], values), _evaluate(node[2], values))
    if tag == "call":
        return float(_MATH[node[1]](*(_evaluate(arg, values) for arg in node[2])))
    raise ValueError(f"not an expression node: {tag!r}")


# ---------------------------------------------------------------------------------------------
# Writing a tree back

# Binding strength of each tag, for the fewest parentheses that keep the tree.
_PRECEDENCE = {"add": 1, "sub": 1, "mul": 2, "div": 2, "neg": 3, "pow": 4}
_SYMBOLS = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "**"}
_ATOM = 5


def _precedence(node: tuple) -> int:
    if node[0] == "num" and math.copysign(1.0, node[1]) < 0:
        return _ATOM  # written in parentheses by _text
    return _PRECEDENCE.get(node[0], _ATOM)


def _wrapped(node: tuple, parenthesise: bool) -> str:
    text = _text(node)
    return f"({text})" if parenthesise else text


def _text(node: tuple) -> str:
    tag = node[0]
    if tag == "num":
        size = abs(node[1])
        # whole numbers without ".0", exactly (2**53 and beyond are not all whole in a float)
        written = repr(int(size)) if size.is_integer() and size < 2**53 else repr(size)
        return f"(-{written})" if math.copysign(1.0, node[1]) < 0 else written
    if tag == "t":
        return "t"
    if tag in ("x", "u"):
        return f"{tag}{node[1]}"
    if tag == "param":
        return node[1]
    if tag == "delayed":
        delay = node[3]
        return f"{node[1]}{node[2]}(t - {_wrapped(delay, _precedence(delay) < 2)})"
    if tag == "neg":
        return "-" + _wrapped(node[1], _precedence(node[1]) < 3)
    if tag == "call":
        return f"{node[1]}({', '.join(_text(arg) for arg in node[2])})"
    strength = _PRECEDENCE[tag]
    left, right = node[1], node[2]
    if tag == "pow":  # right-associative: (a ** b) ** c, a ** b ** c; -a ** b is -(a ** b)
        left_text = _wrapped(left, _precedence(left) <= strength)
        right_text = _wrapped(right, _precedence(right) < strength)
    else:  # left-associative: a - (b - c) keeps its parentheses
        left_text = _wrapped(left, _precedence(left) < strength)
        right_text = _wrapped(right, _precedence(right) <= strength)
    return f"{left_text} {_SYMBOLS[tag]} {right_text}"


def to_text(tree: tuple) -> str:
    """A canonical readable form of `tree`, with the parentheses its structure needs.

    ``parse_expression(to_text(tree), ...) == tree`` for every tree the parser produces.
    """
    return _text(tree)
