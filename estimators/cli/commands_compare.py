"""``delay-id compare``: estimators x scenarios x seeds (x grids), its table, summary and plots.

The cells and their runners are `estimators.compare`, the tables and plots `estimators.report`;
this module turns the command line into their arguments and their results into output and an
exit code. Nothing heavy at import (pandas, matplotlib and ray come with the command).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from .assignments import assignment_pairs, parse_value
from .usage import UsageError, require

__all__ = ["add_compare_parser", "cmd_compare", "parse_compare_args"]


def parse_compare_args(args) -> dict[str, Any]:
    """The keyword arguments of `compare` from parsed ``delay-id compare`` arguments; raises
    `UsageError` (what and where) for a bad one."""
    from delay_env.env import resolve_scenario
    from delay_env.scenario import ScenarioError
    from estimators.base import available, estimator_class
    from estimators.compare import build_cells, classify_key

    names = []
    for name in args.estimator or []:
        if name not in available():
            raise UsageError(
                f"--estimator {name}: unknown estimator; available: {', '.join(available())}"
            )
        if name not in names:
            names.append(name)
    if not names:
        raise UsageError("--estimator: give at least one estimator")
    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: must be >= 1")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be >= 1")
    scenarios = []
    for s in args.scenario:
        try:
            scenarios.append(resolve_scenario(s))
        except ScenarioError as exc:
            raise UsageError(f"SCENARIO {s}: {exc}") from None
    params: dict[str, dict[str, Any]] = {n: {} for n in names}
    grid: dict[str, list[Any]] = {}
    for key, text in assignment_pairs(args.set, "--set"):
        value = parse_value(text)
        head, _, rest = key.partition(".")
        if head in params and rest:
            if rest not in estimator_class(head)._param_names():
                known = ", ".join(estimator_class(head)._param_names())
                raise UsageError(
                    f"--set {key}={text}: {head} has no parameter {rest!r}; its "
                    f"parameters are: {known}"
                )
            params[head][rest] = value
            continue
        kind, name = classify_key(key)
        if kind == "estimator":
            takers = [n for n in names if name in estimator_class(n)._param_names()]
            if not takers:
                raise UsageError(
                    f"--set {key}={text}: not a parameter of {', '.join(names)} nor a scenario key"
                )
            for n in takers:
                params[n][name] = value
        else:
            grid[key] = [value]
    for key, text in assignment_pairs(args.grid, "--grid"):
        parts = [p for p in text.split(",")]
        if not text.strip() or any(not p.strip() for p in parts):
            raise UsageError(f"--grid {key}={text}: expected comma-separated values v1,v2,...")
        grid[key] = [parse_value(p.strip()) for p in parts]
    try:
        cells = build_cells(scenarios, [(n, params[n]) for n in names], args.seeds, grid=grid)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    del cells
    return {
        "scenarios": scenarios,
        "estimators": [(n, params[n]) for n in names],
        "seeds": args.seeds,
        "grid": grid or None,
        "workers": args.workers,
        "ray": args.ray,
        "log_dir": args.log_dir,
        "out": args.out,
    }


def cmd_compare(args) -> int:
    """``delay-id compare``: exit 0, 1 when a cell failed, 2 for a bad argument."""
    from delay_env.scenario import ScenarioError

    try:
        require("delay-id compare", "compare", "pandas", "pyarrow", "matplotlib")
        if args.ray is not None:
            require("--ray", "ray", "ray")
        from estimators.compare import compare
        from estimators.report import summary_markdown, summary_table

        kwargs = parse_compare_args(args)
        out = Path(kwargs["out"])
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--out {out}: {exc.strerror or exc}") from None
        table = compare(**kwargs, progress=not args.json)
    except (UsageError, ScenarioError) as exc:
        print(f"delay-id compare: {exc}", file=sys.stderr)
        return 2
    errors = table[table["status"] == "error"]
    write_errors = list(table.attrs.get("write_errors", []))
    files = [
        str(out / f)
        for f in ("results.csv", "results.parquet", "summary.md")
        if not any(f"{out / f}:" in e for e in write_errors)
    ]
    files += sorted(str(p) for p in (out / "plots").glob("*.png"))
    if args.json:
        print(
            json.dumps(
                {
                    "out": str(out),
                    "rows": int(len(table)),
                    "files": files,
                    "summary": summary_table(table),
                },
                default=float,
            )
        )
    else:
        print(summary_markdown(table))
        for f in files:
            print(f"wrote {f}")
    sys.stdout.flush()
    # after the results: what failed, one line each (the finished cells are all in the table)
    for (scenario, estimator), sub in errors.groupby(["scenario", "estimator"], sort=False):
        print(
            f"delay-id compare: {scenario} / {estimator}: {sub['reason'].iloc[0]}", file=sys.stderr
        )
    logs = table[table["log_errors"].astype(str) != ""] if "log_errors" in table else table[:0]
    for (scenario, estimator), sub in logs.groupby(["scenario", "estimator"], sort=False):
        print(
            f"delay-id compare: {scenario} / {estimator}: {sub['log_errors'].iloc[0]}",
            file=sys.stderr,
        )
    for message in write_errors:
        print(f"delay-id compare: {message}", file=sys.stderr)
    return 1 if len(errors) or len(logs) or write_errors else 0


def add_compare_parser(subparsers) -> Any:
    """Add ``delay-id compare`` to an argparse subparsers object; sets ``func``."""
    p = subparsers.add_parser(
        "compare",
        help="estimators x scenarios x seeds (x grids): a results table, a summary and plots",
        description="Run every estimator on every scenario for every seed (one vector env per "
        "cell), locally or on Ray; write results.csv, results.parquet, summary.md and plots.",
    )
    p.add_argument("scenario", nargs="+", help="built-in names or paths to .toml files")
    p.add_argument(
        "--estimator",
        action="extend",
        nargs="+",
        required=True,
        metavar="NAME",
        help="one or more registered estimators (delay-id list)",
    )
    p.add_argument("--seeds", type=int, default=10, metavar="N", help="seeds 0..N-1 (10)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="an estimator parameter (NAME.key=value for one estimator) or a scenario "
        "override such as measurement.noise_std=0.01 (repeatable)",
    )
    p.add_argument(
        "--grid",
        action="append",
        metavar="KEY=V1,V2,...",
        help="run every value (repeatable: the product of all grids)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="where results and plots go")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="cells at once: local processes (default 1), or Ray tasks in flight "
        "(default: the cluster's CPUs)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run the cells as Ray tasks (no address: a local cluster on this "
        "machine's cores, or --workers of them, bound to 127.0.0.1)",
    )
    p.add_argument(
        "--log-dir", default=None, metavar="DIR", help="write every episode's .rrd and .mcap there"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_compare)
    return p
