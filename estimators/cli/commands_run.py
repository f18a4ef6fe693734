"""``delay-id demo``, ``run``, ``fit``, ``list`` and ``check``: one episode, one data file, the
built-in names, one identifiability analysis.

Nothing heavy at import: the environments, the estimators and their kernels are imported by the
command that runs them, so ``delay-id --help`` and ``delay-id list`` answer at once.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .assignments import parse_assignments, parse_columns
from .catalogue import builtin_estimators, builtin_scenarios, estimator_names
from .usage import UsageError, seed_value

__all__ = ["add_run_parsers", "check_estimator_params", "check_guesses", "run_one"]


def check_estimator_params(name: str | None, params: dict[str, Any]) -> None:
    """Refuse ``--set`` values the estimator cannot take, naming the option (`UsageError`)."""
    if name is None:
        return
    from estimators.base import available, check_params, estimator_class

    if name not in available():
        raise UsageError(
            f"--estimator {name}: unknown estimator; available: {', '.join(available())}"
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


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _warn_if_not_identifiable(scenario, seed: int) -> None:
    from delay_env.identifiability import check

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
    import numpy as np

    from delay_env.env import resolve_scenario
    from estimators.runner import run_batch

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
        result["unknowns"], result["truth"], result["estimate"], result["abs_error"], strict=True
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
    from estimators.fit import fit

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
    print("Built-in scenarios:")
    for name, (unknowns, description) in builtin_scenarios().items():
        first = " ".join(description.split())[:90]
        print(f"  {name:<12} unknowns {', '.join(unknowns):<12} {first}")
    print("\nEstimators:")
    for name, summary in builtin_estimators().items():
        print(f"  {name:<20} {summary}")
    return 0


def cmd_check(args) -> int:
    from delay_env.env import resolve_scenario
    from delay_env.identifiability import check

    sc = resolve_scenario(args.scenario)
    if sc.data is not None:
        # recorded data: the analysis of the data at the default fit's estimate
        from estimators.fit import fit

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


def _add_estimator_options(p: argparse.ArgumentParser, set_help: str) -> None:
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=set_help)
    p.add_argument(
        "--guess",
        action="append",
        metavar="NAME=VALUE",
        help="override an unknown's initial guess (repeatable)",
    )


def _add_common_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a built-in name (delay-id list) or a path to a .toml file")


def add_run_parsers(sub) -> None:
    """Add ``demo``, ``run``, ``fit``, ``list`` and ``check`` to an argparse subparsers object;
    each sets ``func`` (looked up when the parser is built, so a replaced command is used)."""
    p = sub.add_parser("demo", help="run Example 1 with Algorithm A and print a summary")
    p.add_argument("--log-dir", default="runs", help="where the .rrd and .mcap logs go (./runs)")
    p.add_argument("--seed", type=seed_value, default=0)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("run", help="run one estimator on one scenario")
    _add_common_scenario(p)
    p.add_argument(
        "--estimator", default="algorithm_a", help=f"one of: {', '.join(estimator_names())}"
    )
    _add_estimator_options(p, "an estimator parameter (repeatable), e.g. --set gain=0.3")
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
    _add_estimator_options(p, "an estimator parameter (repeatable)")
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
