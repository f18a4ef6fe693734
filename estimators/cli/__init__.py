"""The ``delay-id`` command line.

    delay-id demo                     Example 1 with Algorithm A, logs in ./runs/, a summary
    delay-id run SCENARIO [--estimator NAME] [--set key=value]... [--guess name=value]...
                 [--seed N] [--log-dir DIR] [--method rk4|euler] [--json]
    delay-id compare SCENARIO... --estimator NAME... --seeds N --out DIR
    delay-id fit DATA --model MODEL [--estimator NAME] [--guess k=v]... [--set k=v]...
                 [--columns t=TimeStamp,x0=...] [--seed N] [--log-dir DIR] [--json]
    delay-id list                     built-in scenarios and estimators
    delay-id check SCENARIO [--json]  is the scenario identifiable?
    delay-id figures --out DIR        the paper's figures 2-7 and 9-12
    delay-id show-code SCENARIO [--path]
                                      the Python generated for a nonlinear rhs

A bad argument or file: exit code 2 and one line that says what and where.

Modules: `main` (the parser and the exit codes), `usage` (`UsageError`, the one-line parser),
`assignments` (``key=value`` and ``--columns``), `catalogue` (the built-in estimators, read
without importing them), and one ``commands_*`` module per group of subcommands. Importing
this package imports only the standard library.
"""

from .assignments import parse_assignments, parse_columns, parse_value
from .main import main
from .usage import UsageError

__all__ = ["UsageError", "main", "parse_assignments", "parse_columns", "parse_value"]
