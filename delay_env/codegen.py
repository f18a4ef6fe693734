"""Source code generated for a nonlinear right-hand side: parsed expressions -> sympy -> Python
that numba compiles to two C callbacks.

For a scenario's ``rhs`` (one expression per state, `delay_env.expressions`) the generated module
defines

- ``delay(l, t, pv)``: d_l(t, p), the delay of the l-th delayed value;
- ``rhs(t, x, y, yd, pv, f, gj, want_jac)``: ``f[j] += f_j(t, x, y, p)`` (23) and, when
  ``want_jac``, ``gj[j * P + k] = d f_j / d p_k`` with the chain rule through the delays
  (35, generalised to a nonlinear f)::

      d f_j / d p_k = (d f_j / d p_k)|_y - sum_l (d f_j / d y_l) y_l' (d d_l / d p_k)

  y_l = z_l(t - d_l) being the l-th delayed value and y_l' = z_l'(t - d_l) its derivative.

The derivatives are taken by sympy, once per structure, and common subexpressions shared
(`sympy.cse`). Only the structure is in the source: the parameters are read from ``pv`` at run
time, so a new parameter value, guess or seed compiles nothing. No text of the scenario file
reaches the source: symbols are named by the generator (``x_0``, ``y_0``, ``p_0``), numbers are
printed from floats, and the expressions' readable form (names and numbers only) is written in
comments.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .structure import Structure, index_params, sealed

__all__ = ["Structure", "generate_source", "index_params"]

#: integer-valued numbers up to this size stay integers (x**10 is a product, not a pow call)
_EXACT_INTEGER = 2**31

_FUNCTIONS = {
    "exp": sp.exp,
    "log": sp.log,
    "sqrt": sp.sqrt,
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "tanh": sp.tanh,
    "abs": sp.Abs,
}
_BINARY = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b,
    "pow": lambda a, b: a**b,
}


class _Builder:
    """Sympy expressions of indexed trees: symbols t, x_j, u_j, p_k, y_l and c_m (a number
    that is not a small integer, printed exactly in the preamble)."""

    def __init__(self, lookups: tuple):
        self.t = sp.Symbol("t", real=True)
        self.lookup_index = {lk: m for m, lk in enumerate(lookups)}
        self.constants: dict[float, sp.Symbol] = {}
        self.params_seen: set[int] = set()

    def symbol(self, name: str) -> sp.Symbol:
        return sp.Symbol(name, real=True)

    def number(self, value: float):
        if value.is_integer() and abs(value) < _EXACT_INTEGER:
            return sp.Integer(int(value))
        if value not in self.constants:
            self.constants[value] = self.symbol(f"c_{len(self.constants)}")
        return self.constants[value]

    def build(self, node):
        tag = node[0]
        if tag == "num":
            return self.number(float(node[1]))
        if tag == "t":
            return self.t
        if tag in ("x", "u"):
            return self.symbol(f"{tag}_{node[1]}")
        if tag == "param":
            self.params_seen.add(node[1])
            return self.symbol(f"p_{node[1]}")
        if tag == "delayed":
            return self.symbol(f"y_{self.lookup_index[node[1:]]}")
        if tag == "neg":
            return -self.build(node[1])
        if tag in _BINARY:
            return _BINARY[tag](self.build(node[1]), self.build(node[2]))
        if tag == "call":
            args = [self.build(a) for a in node[2]]
            if node[1] == "min":
                return sp.Min(*args)
            if node[1] == "max":
                return sp.Max(*args)
            return _FUNCTIONS[node[1]](*args)
        raise ValueError(f"unknown expression node {tag!r}")


class _Printer(PythonCodePrinter):
    """Python for numba: math functions qualified, numbers as floats where sympy makes
    rationals (1/2 stays exact in binary, and numba needs no int/float unification)."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": True})

    def _print_Rational(self, expr):
        return repr(float(expr))

    def _print_Half(self, expr):
        return "0.5"


def _assignments(exprs: list, targets: list[str], op: str, printer: _Printer, indent: str):
    """Lines computing `exprs` into `targets` with shared subexpressions (sympy.cse)."""
    temporaries, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("s_"), optimizations="basic")
    lines = [f"{indent}{sym} = {printer.doprint(value)}" for sym, value in temporaries]
    for target, value in zip(targets, reduced, strict=True):
        lines.append(f"{indent}{target} {op} {printer.doprint(value)}")
    return lines


def generate_source(structure: Structure, comments: tuple[str, ...] = ()) -> str:
    """The Python module (numba C callbacks ``delay`` and ``rhs``) of a structure.

    `comments` are the readable equations written at the top (`to_text` of the trees with
    names): they are comments only."""
    n, P = structure.states, structure.params
    build = _Builder(structure.lookups)
    f = [build.build(tree) for tree in structure.trees]
    delays = [build.build(lk[2]) for lk in structure.lookups]
    printer = _Printer()
    ys = [build.symbol(f"y_{m}") for m in range(len(structure.lookups))]
    yds = [build.symbol(f"yd_{m}") for m in range(len(structure.lookups))]
    ps = {k: build.symbol(f"p_{k}") for k in sorted(build.params_seen)}
    jac, targets = [], []
    for j in range(n):
        for k in range(P):
            targets.append(f"gj[{j * P + k}]")
            if k not in ps:
                jac.append(sp.Integer(0))
                continue
            g = sp.diff(f[j], ps[k])
            for m, d in enumerate(delays):
                dd = sp.diff(d, ps[k])
                if dd != 0:
                    # (35): y_m = z(t - d_m) moves by -z'(t - d_m) d d_m / d p_k
                    g -= sp.diff(f[j], ys[m]) * yds[m] * dd
            jac.append(g)
    constants = [f"{sym} = {float(value)!r}" for value, sym in build.constants.items()]
    head = [
        '"""Generated by delay_env.codegen: do not edit (the cache may replace it)."""',
        "",
        f"# structure {structure.key}: {n} states, {structure.inputs} inputs, {P} parameters,",
        f"# {len(structure.lookups)} delayed values",
    ]
    head += [f"# {line}" for line in comments]
    head += [
        "",
        "import math",
        "",
        "from numba import cfunc, config, types",
        "",
        "_P = types.CPointer(types.float64)",
        "_DELAY = types.float64(types.int64, types.float64, _P)",
        "_RHS = types.void(types.float64, _P, _P, _P, _P, _P, _P, types.int64)",
        "",
        *constants,
        *([""] if constants else []),
        "",
        "def delay(lookup, t, pv):",
        '    """d_l(t, p) of delayed value `lookup` (y_l = z_l(t - d_l))."""',
    ]
    body = []
    delay_symbols = set().union(*(d.free_symbols for d in delays)) if delays else set()
    for k in sorted(build.params_seen):
        if ps[k] in delay_symbols:
            body.append(f"    p_{k} = pv[{k}]")
    for m, d in enumerate(delays):
        kind, entry = structure.lookups[m][:2]
        body.append(f"    if lookup == {m}:  # y_{m} = {kind}{entry}(t - d_{m})")
        body.append(f"        return {printer.doprint(d)}")
    body.append("    return 0.0")
    rhs = [
        "",
        "",
        "def rhs(t, x, y, yd, pv, f, gj, want_jac):",
        '    """f[j] += f_j(t, x, y, p), model (23); gj[j*P + k] = d f_j / d p_k (35)."""',
    ]
    rhs += [f"    x_{j} = x[{j}]" for j in range(n)]
    rhs += [f"    y_{m} = y[{m}]" for m in range(len(ys))]
    rhs += [f"    p_{k} = pv[{k}]" for k in sorted(build.params_seen)]
    rhs += _assignments(f, [f"f[{j}]" for j in range(n)], "+=", printer, "    ")
    rhs.append("    if want_jac:")
    rhs += [f"        yd_{m} = yd[{m}]" for m in range(len(yds))]
    if jac:
        rhs += _assignments(jac, targets, "=", printer, "        ")
    else:
        rhs.append("        pass")
    tail = [
        "",
        "",
        "if not config.DISABLE_JIT:",
        '    delay_callback = cfunc(_DELAY, cache=True, error_model="numpy")(delay)',
        '    rhs_callback = cfunc(_RHS, cache=True, error_model="numpy")(rhs)',
        "",
    ]
    return sealed("\n".join(head + body + rhs + tail))
