"""``delay-id show-code``: the Python generated for a nonlinear scenario's ``rhs``.

Nothing heavy at import: sympy (and numba, for ``--path``) are imported by the command.
"""

from __future__ import annotations

from typing import Any

from .usage import UsageError

__all__ = ["add_show_code_parser", "cmd_show_code"]


def cmd_show_code(args) -> int:
    """Print the generated module (or, with ``--path``, its cached file); a scenario without
    ``rhs`` is one line and exit 2."""
    from delay_env.show_code import NothingGenerated, generated_code, generated_code_path

    try:
        if args.path:
            print(generated_code_path(args.scenario))
        else:
            print(generated_code(args.scenario), end="")
    except NothingGenerated as exc:
        raise UsageError(str(exc)) from None
    return 0


def add_show_code_parser(subparsers) -> Any:
    """Add ``delay-id show-code`` to an argparse subparsers object; sets ``func``."""
    p = subparsers.add_parser(
        "show-code",
        help="print the Python generated for a scenario's nonlinear rhs",
        description="Print the module generated from a scenario's rhs expressions: the "
        "equations as comments, delay() and rhs() with its derivatives in the parameters. "
        "numba compiles it once per structure and caches it (DELAY_ID_CACHE_DIR, else "
        "~/.cache/delay-id).",
    )
    p.add_argument("scenario", help="a built-in name (delay-id list) or a path to a .toml file")
    p.add_argument(
        "--path",
        action="store_true",
        help="print only the cached file's path (compiling it first if needed)",
    )
    p.set_defaults(func=cmd_show_code)
    return p
