"""The ``delay-logs`` command line: inspect, check, convert, view and recover episode logs.

::

    delay-logs info FILE [--json]        steps, series, duration, metadata
    delay-logs verify FILE...            finished, readable, time strictly increasing (and
                                         ``rerun rrd verify`` for .rrd files): every file, one
                                         line each (``FILE: ok (...)`` or ``FILE: FAILED: why``)
    delay-logs convert FILE [-o OUT]     .mcap -> .rrd or .rrd -> .mcap
    delay-logs view FILE... [--web] [--dry-run] [--bind ADDRESS]
                                         open the files in the Rerun viewer; the web viewer when
                                         there is no display (``--dry-run`` prints the command)
    delay-logs recover FILE [-o OUT]     finish what a killed process left, or read around the
                                         damaged parts of a file, and say what was lost
                                         (FILE.recovered.rrd)

Exit codes: 0 success; 1 a file failed ``verify`` (a missing file, or one that is not one of our
logs, is a FAILED line too: ``verify`` always checks every file); 2 a bad command line, or bad
input to the other commands (missing file, not a log file, unwritable output) with one line on
stderr that says what and where.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from .errors import LoggingError

EXIT_OK = 0
EXIT_VERIFY_FAILED = 1
EXIT_BAD_INPUT = 2


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(EXIT_BAD_INPUT, f"delay-logs: {message}\n")


def _parser() -> argparse.ArgumentParser:
    parser = _ArgumentParser(
        prog="delay-logs", description="Inspect, verify, convert, view and recover episode logs."
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)
    info = commands.add_parser("info", help="steps, series, duration and metadata of a log file")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print one JSON object")
    verify = commands.add_parser(
        "verify",
        help="check that log files are finished and readable",
        description="Check every file, one line each: FILE: ok (...) or FILE: FAILED: why (a "
        "missing file, or one that is not an episode log of ours, too). Exit code 0 when every "
        "file is ok, 1 when any failed.",
    )
    verify.add_argument("files", type=Path, nargs="+")
    conversion = commands.add_parser("convert", help="convert .mcap <-> .rrd")
    conversion.add_argument("file", type=Path)
    conversion.add_argument("-o", "--output", type=Path, help="output file (default: beside FILE)")
    view = commands.add_parser("view", help="open log files in the Rerun viewer")
    view.add_argument("files", type=Path, nargs="+")
    view.add_argument("--web", action="store_true", help="serve the web viewer even with a display")
    view.add_argument(
        "--dry-run", action="store_true", help="print the viewer command instead of running it"
    )
    view.add_argument(
        "--bind",
        metavar="ADDRESS",
        help="address the web viewer listens on (rerun's default: 0.0.0.0)",
    )
    recovery = commands.add_parser(
        "recover",
        help="finish a file left by a killed process, or read around its damaged parts",
        description="Write a finished copy of FILE beside it with every step that can be read: "
        "all that a killed writer had flushed, and every chunk (MCAP) or message (.rrd) around "
        "a damaged one; say which steps were lost.",
    )
    recovery.add_argument("file", type=Path)
    recovery.add_argument(
        "-o", "--output", type=Path, help="output file (default: FILE.recovered.EXT)"
    )
    return parser


#: Metadata left out of ``info``'s output: long, and shown by ``view`` (the scenario text) or
#: already summarised (the series).
_LONG_META_KEYS = ("scenario_source", "series", "initial_observation", "env_metadata")


def _summary(path: Path) -> dict:
    from .episode import episode_from_columns, read_columns

    file_format, columns = read_columns(path)
    episode = episode_from_columns(columns, path)
    meta = episode.meta
    time = episode.time
    return {
        "file": str(path),
        "format": file_format,
        "complete": episode.complete,
        "steps": episode.num_steps,
        "start_time": float(time[0]) if len(time) else None,
        "end_time": float(time[-1]) if len(time) else None,
        "duration": float(time[-1] - time[0]) if len(time) else 0.0,
        "series": {name: list(values.shape[1:]) for name, values in episode.data.items()},
        "meta": {key: value for key, value in meta.items() if key not in _LONG_META_KEYS},
    }


def _info(arguments: argparse.Namespace) -> int:
    summary = _summary(arguments.file)
    if arguments.json:
        print(json.dumps(summary, sort_keys=True))
        return EXIT_OK
    meta = summary["meta"]
    status = "finished" if summary["complete"] else "UNFINISHED (run `delay-logs recover`)"
    print(f"{summary['file']}: {summary['format']}, {status}")
    print(f"steps: {summary['steps']}")
    if summary["steps"]:
        print(
            f"time: {summary['start_time']:g} .. {summary['end_time']:g} s "
            f"(duration {summary['duration']:g} s)"
        )
    print("series:")
    for name, shape in summary["series"].items():
        print(f"  {name}  {tuple(shape)}")
    print("metadata:")
    for key in (
        "name",
        "env_id",
        "scenario",
        "estimator",
        "estimator_params",
        "seed",
        "episode_index",
        "env_index",
        "time_source",
        "dt",
        "unknowns",
        "end",
    ):
        if meta.get(key) is not None:
            print(f"  {key}: {json.dumps(meta[key], sort_keys=True)}")
    return EXIT_OK


def _verify_one(path: Path) -> tuple[str | None, str]:
    """``(None, summary)`` when ``path`` passes, else ``(reason, "")``."""
    import numpy as np

    from .episode import read_columns
    from .mcap_reader import check_mcap_summary
    from .rerun_adapter import verify_rrd

    try:
        file_format, columns = read_columns(path)
    except LoggingError as error:
        return error.reason or str(error), ""
    if not columns.complete:
        return (
            "unfinished (its writer was killed?); `delay-logs recover` saves the complete steps",
            "",
        )
    time = columns.time
    if len(time) > 1 and not np.all(np.diff(time) > 0):
        return "time is not strictly increasing", ""
    end = columns.meta.get("end")
    declared_lost = _declared_lost_steps(end) if isinstance(end, dict) else []
    if len(columns.steps):
        expected = np.arange(1, int(columns.steps[-1]) + 1)
        for first, last in declared_lost:
            expected = expected[(expected < first) | (expected > last)]
        if not np.array_equal(columns.steps, expected):
            return "steps are not 1, 2, ..., n (steps missing)", ""
    if file_format == "rrd":
        ok, message = verify_rrd(path)
        if not ok:
            return f"rerun rrd verify: {message}", ""
    else:
        problem = check_mcap_summary(path)
        if problem:
            return problem, ""
    summary = f"{file_format}, {len(columns.steps)} steps"
    if len(time):
        summary += f", t = {time[0]:g}-{time[-1]:g} s"
    if declared_lost:
        runs = ", ".join(
            f"{first}-{last}" if first != last else f"{first}" for first, last in declared_lost
        )
        summary += f", steps {runs} lost (recovered)"
    return None, summary


def _declared_lost_steps(end: dict) -> list[tuple[int, int]]:
    """The ``lost_steps`` that a recovery wrote into the end record: [(first, last), ...]."""
    runs = end.get("lost_steps") if end.get("closed_by") == "recovered" else None
    if not isinstance(runs, list):
        return []
    return [(int(run[0]), int(run[1])) for run in runs if isinstance(run, list) and len(run) == 2]


def _verify(arguments: argparse.Namespace) -> int:
    """One line per file, each one checked whatever the others gave."""
    failed = False
    for path in arguments.files:
        reason, summary = _verify_one(path)
        if reason is None:
            print(f"{path}: ok ({summary})")
        else:
            failed = True
            print(f"{path}: FAILED: {reason}")
    return EXIT_VERIFY_FAILED if failed else EXIT_OK


def _convert(arguments: argparse.Namespace) -> int:
    from .conversion import convert

    destination, steps = convert(arguments.file, arguments.output)
    print(f"wrote {destination} ({steps} steps)")
    return EXIT_OK


def has_display() -> bool:
    """Whether a native viewer window can open (always on macOS and Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _view(arguments: argparse.Namespace) -> int:
    from .episode import detect_format
    from .rerun_adapter import viewer_command

    for path in arguments.files:
        detect_format(path)  # missing or not a log file: exit 2 before spawning anything
    web = arguments.web or not has_display()
    command = viewer_command(arguments.files, web=web)
    if web and arguments.bind:
        command += ["--bind", arguments.bind]
    if arguments.dry_run:
        print(shlex.join(command))
        return EXIT_OK
    if web:
        print("serving the Rerun web viewer (Ctrl-C stops it)", file=sys.stderr)
    return subprocess.call(command)


def _recover(arguments: argparse.Namespace) -> int:
    from .conversion import recover

    print(recover(arguments.file, arguments.output).message)
    return EXIT_OK


_COMMANDS = {
    "info": _info,
    "verify": _verify,
    "convert": _convert,
    "view": _view,
    "recover": _recover,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``delay-logs``; returns the exit code."""
    arguments = _parser().parse_args(argv)
    try:
        return _COMMANDS[arguments.command](arguments)
    except LoggingError as error:
        print(f"delay-logs {arguments.command}: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as error:
        where = f" {error.filename}" if error.filename else ""
        print(f"delay-logs {arguments.command}:{where} {error.strerror or error}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
