"""What a generated right-hand side depends on: its `Structure` (sizes and the parsed
expressions, parameters by index), whose digest names the compiled code.

Kept apart from `delay_env.codegen` so that loading a scenario, or finding its cached code,
never imports sympy: only generating new code does.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

#: bumped when the generated source changes for the same structure (a new cache key)
GENERATOR_VERSION = 2
#: the last line of a generated module starts so, followed by the digest of the lines above it
SEAL = "# sha256 "


@dataclass(frozen=True)
class Structure:
    """What the generated code depends on: the sizes and the expressions with parameters by
    index (their values are arguments).

    Attributes
    ----------
    states, inputs, params : int
        n, p and P (the scenario's parameters, in order: ``pv``'s layout).
    trees : tuple
        f_j's parsed tree per state, parameters as ``("param", index)``.
    lookups : tuple
        The distinct delayed values ``(kind, entry, delay tree)``, in order: y_0 ... y_{L-1}.
    """

    states: int
    inputs: int
    params: int
    trees: tuple
    lookups: tuple

    @property
    def key(self) -> str:
        """A digest of the structure and the generator's version: the compiled code's name."""
        text = repr((GENERATOR_VERSION, self.states, self.inputs, self.params, self.trees))
        return hashlib.sha256(text.encode()).hexdigest()[:20]


def index_params(tree, index: dict[str, int]):
    """`tree` with every ``("param", name)`` replaced by ``("param", index[name])``."""
    if not isinstance(tree, tuple):
        return tree
    if tree[0] == "param":
        return ("param", index[tree[1]])
    return tuple(index_params(part, index) for part in tree)


def sealed(source: str) -> str:
    """`source` (ending in a newline) with a last line holding its digest (`SEAL`)."""
    return f"{source}{SEAL}{hashlib.sha256(source.encode()).hexdigest()}\n"


def unsealed(text: str) -> str | None:
    """`text` when it is a `sealed` source whose digest matches (written whole, unchanged since),
    else None."""
    body, _, last = text.rstrip("\n").rpartition("\n")
    body += "\n"
    if last != f"{SEAL}{hashlib.sha256(body.encode()).hexdigest()}":
        return None
    return text
