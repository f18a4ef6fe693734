"""What every ``delay-id`` subcommand shares: the one-line usage error, the parser that reports
its errors on one line, the seed option, and the check for an optional library."""

from __future__ import annotations

import argparse
import importlib.util

__all__ = ["OneLineParser", "UsageError", "require", "seed_value"]


class UsageError(ValueError):
    """A bad argument: reported on one line with exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``delay-id run: --seed -1: ...``) and
    exit code 2, like every other error of the command line."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {' '.join(message.split())} (see {self.prog} --help)\n")


def seed_value(text: str) -> int:
    """An episode seed: an integer >= 0 (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer seed (>= 0)") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; a seed is an integer >= 0")
    return value


def require(where: str, extra: str, *modules: str) -> None:
    """Refuse `where` (a subcommand or an option) when one of the optional `modules` is not
    installed, naming the extra that brings it (`UsageError`).

    Checked before the work starts, so a missing library is one line, not a traceback after
    minutes of compiling; nothing is imported here."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise UsageError(
            f"{where} needs {', '.join(missing)}: install delay-id[{extra}] "
            f"(pip install 'delay-id[{extra}]')"
        )
