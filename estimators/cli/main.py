"""The ``delay-id`` parser and entry point: one parser, the exit codes, one line per error.

Only the standard library is imported until a command runs: the parser's help and its errors
(and ``delay-id list``) never wait for numba, scipy, pandas or matplotlib.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from . import commands_code, commands_compare, commands_figures, commands_run
from .usage import OneLineParser, UsageError

__all__ = ["COMPILING", "OPTIONAL_EXTRAS", "build_parser", "main"]

#: the subcommands that step environments and estimators (and so need the compiled kernels)
COMPILING = ("demo", "run", "fit", "compare", "check", "figures")

#: optional libraries and the extra of delay-id that installs each
OPTIONAL_EXTRAS = {
    "matplotlib": "plot",
    "pandas": "compare",
    "pyarrow": "compare",
    "ray": "ray",
    "sympy": "identifiability",
}


def build_parser() -> OneLineParser:
    """The ``delay-id`` parser: every subcommand, each with its ``func``."""
    parser = OneLineParser(
        prog="delay-id",
        description="On-line delay identification in time-delay systems "
        "(Drakunov, Perruquetti, Richard, Belkoura 2006).",
        epilog="Exit codes: 0 done; 1 done, but a log file could not be written (or a compare "
        "cell failed); 2 a bad argument, file or data (one line says what and where).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True
    commands_run.add_run_parsers(sub)
    commands_compare.add_compare_parser(sub)
    commands_figures.add_figures_parser(sub)
    commands_code.add_show_code_parser(sub)
    return parser


def _one_line_warnings() -> None:
    """Show a scenario's warnings as one line on stderr, like the errors."""
    import warnings

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        # a ScenarioWarning's module is loaded once one is raised; not before (delay_env
        # imports gymnasium, which `--help` and `list` do without)
        errors = sys.modules.get("delay_env.scenario_errors")
        if errors is not None and issubclass(category, errors.ScenarioWarning):
            print(f"warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def _one_line(command: str, exc: Exception) -> int | None:
    """The exit code of a command that raised `exc`, after its one line on stderr; None when
    `exc` is not one of the command line's errors (a bug: its traceback is shown)."""
    from delay_env.data_files import DataError
    from delay_env.scenario import ScenarioError
    from estimators.base import NotApplicable
    from logging_tools.errors import LoggingError

    if isinstance(exc, (ScenarioError, DataError, NotApplicable, UsageError, LoggingError)):
        print(f"delay-id {command}: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, ModuleNotFoundError) and exc.name in OPTIONAL_EXTRAS:
        extra = OPTIONAL_EXTRAS[exc.name]
        print(
            f"delay-id {command}: {exc.name} is not installed: install delay-id[{extra}] "
            f"(pip install 'delay-id[{extra}]')",
            file=sys.stderr,
        )
        return 2
    if isinstance(exc, MemoryError):
        print(
            f"delay-id {command}: out of memory (a smaller scenario, fewer seeds, or a "
            "larger memory budget: DELAY_ID_MEMORY_BUDGET)",
            file=sys.stderr,
        )
        return 2
    if isinstance(exc, (ValueError, TypeError, OSError)):
        # bad parameters, unwritable directories, missing files: one line, exit 2
        text = " ".join(str(exc).split())
        print(f"delay-id {command}: {type(exc).__name__}: {text}", file=sys.stderr)
        return 2
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``delay-id``; returns the exit code."""
    args = build_parser().parse_args(argv)
    _one_line_warnings()
    try:
        if args.command in COMPILING:
            from estimators.warmup import ensure_compiled

            ensure_compiled()
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that went away shows here, not at exit
        return code
    except BrokenPipeError:
        # the reader went away (``delay-id check x | head``): stop quietly, as Unix tools do
        # (before OSError: a broken pipe is one)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        code = _one_line(args.command, exc)
        if code is None:
            raise
        return code
