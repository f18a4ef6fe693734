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

A bad argument or file: exit code 2 and one line that says what and where.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "parse_value", "parse_assignments", "parse_columns"]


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


def check_estimator_params(name: str | None, params: dict[str, Any]) -> None:
    """Refuse ``--set`` values the estimator cannot take, naming the option (`UsageError`)."""
    if name is None:
        return
    import estimators

    from .base import check_params, estimator_class

    if name not in estimators.available():
        raise UsageError(
            f"--estimator {name}: unknown estimator; available: {', '.join(estimators.available())}"
        )
    try:
        check_params(estimator_class(name), params)
    except ValueError as exc:
        key = next((k for k in params if f" {k} " in f" {exc} "), None)
        shown = f"--set {key}={params[key]!r}: " if key is not None else "--set: "
        raise UsageError(shown + str(exc)) from None


def check_guesses(guess: dict[str, Any]) -> None:
    """``--guess`` values are finite numbers (the bounds are the environment's check)."""
    for name, value in guess.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise UsageError(f"--guess {name}={value!r}: a guess is a finite number")


def parse_value(text: str) -> Any:
    """A command-line value as data (never evaluated as code): a number, true/false/none, a
    comma-separated list of numbers, or else the string itself."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    if "," in text:
        return [parse_value(part) for part in text.split(",")]
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_assignments(items: Sequence[str] | None, flag: str) -> dict[str, Any]:
    """``["key=value", ...]`` to a dict; a malformed item is a `UsageError` naming it."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise UsageError(f"{flag} {item!r}: expected key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise UsageError(f"{flag} {item!r}: empty key")
        out[key] = parse_value(value)
    return out


def parse_columns(text: str | None) -> dict[str, str]:
    """``"t=TimeStamp,x0=temperature"`` to ``{"t": "TimeStamp", "x0": "temperature"}`` (the
    file's names are kept as text); a malformed item is a `UsageError` naming it."""
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        role, sep, name = item.partition("=")
        if not sep or not role.strip() or not name.strip():
            raise UsageError(f"--columns {item!r}: expected role=column (e.g. t=TimeStamp)")
        out[role.strip()] = name.strip()
    return out


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _warn_if_not_identifiable(scenario, seed: int) -> None:
    try:
        from delay_env.identifiability import check
    except ImportError:
        return
    try:
        report = check(scenario, seed=seed)
    except Exception as exc:  # the warning is advice; never stop a run for it
        print(f"warning: identifiability check failed: {exc}", file=sys.stderr)
        return
    if not report.identifiable:
        reasons = "; ".join(report.reasons) or "see `delay-id check`"
        print(f"warning: {scenario.name} may not be identifiable: {reasons}", file=sys.stderr)


def run_one(
    scenario,
    estimator: str,
    *,
    params: dict[str, Any],
    guess: dict[str, float],
    seed: int,
    log_dir=None,
    method: str = "rk4",
) -> dict[str, Any]:
    """Run one episode and return the ``run --json`` object."""
    from delay_env.env import resolve_scenario

    from .runner import run_batch

    sc = resolve_scenario(scenario)
    batch = run_batch(
        sc, estimator, [seed], params=params, guess=guess or None, method=method, log_dir=log_dir
    )
    truth = batch.truths[-1, 0]
    estimate = batch.estimates[-1, 0]
    t_conv = batch.t_converged()[0]
    return {
        "scenario": sc.name,
        "estimator": estimator,
        "params": {k: v for k, v in batch.params.items()},
        "seed": seed,
        "unknowns": list(batch.unknowns),
        "truth": [float(v) for v in truth],
        "estimate": [float(v) for v in estimate],
        "abs_error": [float(v) for v in np.abs(estimate - truth)],
        "t_converged": _finite_or_none(float(t_conv)),
        "diverged": bool(batch.diverged[0]),
        "duration": sc.duration,
        "estimator_steps_per_second": batch.steps_per_second,
        "files": list(batch.files),
        "log_errors": list(batch.log_errors),
    }


def _print_summary(result: dict[str, Any]) -> None:
    print(f"scenario {result['scenario']}  estimator {result['estimator']}  seed {result['seed']}")
    print(f"{'unknown':>10} {'truth':>12} {'estimate':>14} {'|error|':>10}")
    for name, tr, est, err in zip(
        result["unknowns"], result["truth"], result["estimate"], result["abs_error"]
    ):
        print(f"{name:>10} {tr:12.6g} {est:14.8g} {err:10.2e}")
    tc = result["t_converged"]
    print(
        f"converged (within 1% to the end) at t = {tc:.3f} s"
        if tc is not None
        else "did not converge within the episode"
    )
    if result.get("diverged"):
        print("the plant diverged: the episode ended early")


def _report_log_errors(command: str, errors: Sequence[str]) -> int:
    """Print each log file that could not be written (after the result), one line each;
    exit code 1 when there is one (the result itself is complete)."""
    sys.stdout.flush()
    for message in errors:
        print(f"delay-id {command}: {message}", file=sys.stderr)
    return 1 if errors else 0


def _fit_and_report(data, model, args, *, estimator, params, guess, columns=None) -> int:
    """Fit `model` to `data` and print the result (``fit``, and ``run`` of a model with data)."""
    from .fit import fit

    log_dir = args.log_dir if args.log_dir is not None else "runs"
    result = fit(
        data,
        model,
        estimator,
        seed=args.seed,
        guess=guess or None,
        params=params,
        columns=columns or None,
        log_dir=log_dir,
        plot=True,
        progress=not args.json,
    )
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(result.format())
        for f in result.files:
            print(f"wrote {f}")
    return _report_log_errors(args.command, result.log_errors)


# -- subcommands -----------------------------------------------------------------------------
def _estimator_options(args) -> tuple[dict, dict]:
    """``--set`` and ``--guess`` parsed, and checked against the estimator and its unknowns."""
    params = parse_assignments(args.set, "--set")
    guess = parse_assignments(args.guess, "--guess")
    check_estimator_params(args.estimator, params)
    check_guesses(guess)
    return params, guess


def cmd_fit(args) -> int:
    from delay_env.env import resolve_scenario

    params, guess = _estimator_options(args)
    columns = parse_columns(args.columns)
    model = resolve_scenario(args.model)
    if args.data is None and model.data is None:
        raise UsageError("DATA: give a data file (or a model whose [data] table names one)")
    return _fit_and_report(
        args.data,
        model,
        args,
        estimator=args.estimator,
        params=params,
        guess=guess,
        columns=columns,
    )


def cmd_run(args) -> int:
    from delay_env.env import resolve_scenario

    params, guess = _estimator_options(args)
    sc = resolve_scenario(args.scenario)
    if sc.data is not None:  # a model with its data: fit it
        return _fit_and_report(None, sc, args, estimator=args.estimator, params=params, guess=guess)
    if not args.json:
        _warn_if_not_identifiable(sc, args.seed)
    result = run_one(
        sc,
        args.estimator,
        params=params,
        guess=guess,
        seed=args.seed,
        log_dir=args.log_dir,
        method=args.method,
    )
    if args.json:
        print(json.dumps(result))
    else:
        _print_summary(result)
        for f in result["files"]:
            print(f"wrote {f}")
    return _report_log_errors("run", result["log_errors"])


def cmd_demo(args) -> int:
    log_dir = Path(args.log_dir)
    print("Example 1 of Drakunov et al. (2006): x'(t) = -0.5 x(t) + x(t - h), h = 1, guess 0.8")
    print("Algorithm A (eq. 36), implicit sliding-mode discretisation, default gains\n")
    result = run_one(
        "example1", "algorithm_a", params={}, guess={}, seed=args.seed, log_dir=log_dir
    )
    _print_summary(result)
    rrd = [f for f in result["files"] if f.endswith(".rrd")]
    mcap = [f for f in result["files"] if f.endswith(".mcap")]
    print()
    for f in rrd:
        print(f"Rerun log:  {f}\n  open it:  delay-logs view {f}   (or: rerun {f})")
    for f in mcap:
        print(f"MCAP log:   {f}\n  open it in Foxglove (Open local file), or: delay-logs info {f}")
    return _report_log_errors("demo", result["log_errors"])


def cmd_list(args) -> int:
    import estimators
    from delay_env import list_builtin_scenarios, load_scenario
    from estimators.base import estimator_class

    print("Built-in scenarios:")
    for name in list_builtin_scenarios():
        sc = load_scenario(name)
        first = " ".join(sc.description.split())[:90]
        print(f"  {name:<12} unknowns {', '.join(sc.unknown_names):<12} {first}")
    print("\nEstimators:")
    for name in estimators.available():
        doc = (estimator_class(name).__doc__ or "").strip().splitlines()
        print(f"  {name:<20} {doc[0] if doc else ''}")
    return 0


def cmd_check(args) -> int:
    from delay_env.env import resolve_scenario

    try:
        from delay_env.identifiability import check
    except ImportError as exc:  # pragma: no cover - the module ships with the package
        raise UsageError(f"identifiability analysis unavailable: {exc}") from None
    sc = resolve_scenario(args.scenario)
    if sc.data is not None:
        # recorded data: the analysis of the data at the default fit's estimate
        from .fit import fit

        report = fit(None, sc, seed=args.seed).identifiability
        if report is None:
            raise UsageError(f"{sc.name}: the data cannot be analysed at the estimate")
    else:
        report = check(sc, seed=args.seed)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print(report.format())
    return 0


def _add_common_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a built-in name (delay-id list) or a path to a .toml file")


def build_parser() -> argparse.ArgumentParser:
    import estimators

    parser = OneLineParser(
        prog="delay-id",
        description="On-line delay identification in time-delay systems "
        "(Drakunov, Perruquetti, Richard, Belkoura 2006).",
        epilog="Exit codes: 0 done; 1 done, but a log file could not be written (or a compare "
        "cell failed); 2 a bad argument, file or data (one line says what and where).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    sub.required = True

    p = sub.add_parser("demo", help="run Example 1 with Algorithm A and print a summary")
    p.add_argument("--log-dir", default="runs", help="where the .rrd and .mcap logs go (./runs)")
    p.add_argument("--seed", type=seed_value, default=0)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("run", help="run one estimator on one scenario")
    _add_common_scenario(p)
    p.add_argument(
        "--estimator", default="algorithm_a", help=f"one of: {', '.join(estimators.available())}"
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="an estimator parameter (repeatable), e.g. --set gain=0.3",
    )
    p.add_argument(
        "--guess",
        action="append",
        metavar="NAME=VALUE",
        help="override an unknown's initial guess (repeatable)",
    )
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--log-dir", default=None, help="write .rrd and .mcap logs there")
    p.add_argument("--method", choices=("rk4", "euler"), default="rk4")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "fit",
        help="fit a model to recorded data (CSV, Parquet, npz, .mcap, .rrd)",
        description="Run an on-line estimator over a data file's samples: the estimate of "
        "the model's unknowns with standard errors, the settling time, the data's "
        "identifiability at the estimate, the logs and a plot.",
    )
    p.add_argument(
        "data", nargs="?", default=None, help="the data file (default: the model's [data] file)"
    )
    p.add_argument(
        "--model",
        required=True,
        metavar="MODEL",
        help="a model file (a scenario of the plant's structure) or a built-in name",
    )
    p.add_argument(
        "--estimator",
        default=None,
        help="default: algorithm_c without x' or with a held input, else algorithm_a",
    )
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="an estimator parameter (repeatable)"
    )
    p.add_argument(
        "--guess",
        action="append",
        metavar="NAME=VALUE",
        help="override an unknown's initial guess (repeatable)",
    )
    p.add_argument(
        "--columns",
        default=None,
        metavar="ROLE=NAME,...",
        help="the file's names of the columns, e.g. t=TimeStamp,x0=temperature,u0=heater",
    )
    p.add_argument(
        "--seed", type=seed_value, default=0, help="draws the guesses the model leaves open"
    )
    p.add_argument(
        "--log-dir", default=None, help="where the .rrd and .mcap logs and the plot go (./runs)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("list", help="built-in scenarios and estimators")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("check", help="is the scenario identifiable over its episode?")
    _add_common_scenario(p)
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_check)

    try:
        from .compare import add_compare_parser
    except ImportError:
        add_compare_parser = None
    if add_compare_parser is not None:
        add_compare_parser(sub)
    try:
        from .figures import add_figures_parser
    except ImportError:
        add_figures_parser = None
    if add_figures_parser is not None:
        add_figures_parser(sub)
    return parser


#: the subcommands that step environments and estimators (and so need the compiled kernels)
COMPILING = ("demo", "run", "fit", "compare", "check", "figures")


def _one_line_warnings() -> None:
    """Show a scenario's warnings as one line on stderr, like the errors."""
    import warnings

    from delay_env.scenario import ScenarioWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, ScenarioWarning):
            print(f"warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``delay-id``; returns the exit code."""
    from delay_env import DataError, ScenarioError
    from logging_tools import LoggingError

    from .base import NotApplicable

    _one_line_warnings()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command in COMPILING:
            from .warmup import ensure_compiled

            ensure_compiled()
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that went away shows here, not at exit
        return code
    except BrokenPipeError:
        # the reader went away (``delay-id check x | head``): stop quietly, as Unix tools do
        # (before OSError below: a broken pipe is one)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ScenarioError, DataError, NotApplicable, UsageError, LoggingError) as exc:
        print(f"delay-id {args.command}: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            f"delay-id {args.command}: out of memory (a smaller scenario, fewer seeds, or a "
            "larger memory budget: DELAY_ID_MEMORY_BUDGET)",
            file=sys.stderr,
        )
        return 2
    except (ValueError, TypeError, OSError) as exc:
        # bad parameters, unwritable directories, missing files: one line, exit 2
        text = " ".join(str(exc).split())
        print(f"delay-id {args.command}: {type(exc).__name__}: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
