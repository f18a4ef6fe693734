"""Every estimator on the paper's three examples and the scenario families: who converges
fastest and most accurately where, and at what compute cost; multi_delay's cost against m.

The scenarios are the built-in ``example1``, ``example2``, ``example3`` and the families
``benchmarks/scenarios/family_*.toml`` (one to three states, state and input delays, delays off
the dt grid, a time-varying delay, joint parameters and delay, parameters with a known delay,
noisy measurements with and without x'; each file's ``description`` says what it is and why it
is identifiable). Every estimator runs with its default parameters on every scenario: one
`estimators.compare` cell (one vector env, one batched estimator) per pair, all seeds at once.

Columns, per scenario and estimator, over the seeds:

- conv: seeds converged / seeds (t_converged: the first time after which every unknown stays
  within max(1 % of its truth, 0.1 % of its range) of it to the end);
- t_conv: the median t_converged in seconds over the converged seeds (``-``: none);
- error: the median final error, max over the unknowns of |estimate - truth| / (max - min);
- steps/s: the estimator's throughput in sub-env steps per second with all seeds batched
  (the env's own stepping excluded).

A cell is ``n/a`` when the estimator refuses the scenario at reset (`NotApplicable`, reasons
listed below the table). The best estimator per scenario is the fastest among those that
converge on at least half of the seeds (ties: the more accurate). Then multi_delay's cost
against its grid size m = 5, 11, 21, 41 on Example 1: batched throughput, the microseconds per
step of a single env (N = 1), and the accuracy.

    python benchmarks/comparison.py                  # 20 seeds, everything (a few minutes)
    python benchmarks/comparison.py --quick          # 4 seeds, episodes cut to 5 s
    python benchmarks/comparison.py --scenarios example1 family_joint --estimators gradient

The table is printed and written to ``benchmarks/results/comparison.md`` (``--out``); the full
per-seed results, summary and plots of `estimators.compare` go to ``--results DIR`` if given.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import estimators  # noqa: E402
from delay_env import load_scenario  # noqa: E402
from estimators.compare import compare  # noqa: E402
from estimators.runner import run_batch  # noqa: E402

HERE = Path(__file__).resolve().parent
EXAMPLES = ("example1", "example2", "example3")
FAMILIES = tuple(sorted(p.stem for p in (HERE / "scenarios").glob("family_*.toml")))
M_VALUES = (5, 11, 21, 41)


def scenario_path(name: str):
    return name if name in EXAMPLES else str(HERE / "scenarios" / f"{name}.toml")


def _fmt(v, digits=3) -> str:
    if v is None or not np.isfinite(v):
        return "-"
    if v == 0:
        return "0"
    if abs(v) >= 1e4 or abs(v) < 1e-3:
        return f"{v:.1e}"
    return f"{v:.{digits}g}"


def _cells(table):
    """(scenario, estimator) -> summary dict."""
    out = {}
    for (scenario, estimator), g in table.groupby(["scenario", "estimator"], sort=False):
        if not g["applicable"].all():
            out[scenario, estimator] = {"na": True, "reason": str(g["reason"].iloc[0])}
            continue
        if (g["status"] == "error").all():
            out[scenario, estimator] = {"na": True, "reason": "error: " + str(g["reason"].iloc[0])}
            continue
        tc = g["t_converged"].to_numpy(dtype=float)
        conv = np.isfinite(tc)
        out[scenario, estimator] = {
            "na": False,
            "conv": int(conv.sum()),
            "n": int(len(g)),
            "t": float(np.median(tc[conv])) if conv.any() else math.nan,
            "err": float(np.nanmedian(g["final_error"].to_numpy(dtype=float))),
            "sps": float(np.nanmedian(g["steps_per_second"].to_numpy(dtype=float))),
        }
    return out


def main_table(table, scenarios, names) -> tuple[list[str], dict]:
    cells = _cells(table)
    lines = [
        "| scenario | " + " | ".join(names) + " | best |",
        "|---|" + "---|" * len(names) + "---|",
    ]
    reasons: dict[str, dict[str, list[str]]] = {}
    winners = {}
    for sc in scenarios:
        row = [sc]
        good = []
        for name in names:
            c = cells.get((sc, name))
            if c is None:
                row.append("")
                continue
            if c["na"]:
                row.append("n/a")
                text = " ".join(c["reason"].split())
                if text.startswith(name + ": "):
                    text = text[len(name) + 2 :]
                reasons.setdefault(name, {}).setdefault(text, []).append(sc)
                continue
            row.append(
                f"{c['conv']}/{c['n']}, {_fmt(c['t'])} s, {_fmt(c['err'])}, {_fmt(c['sps'])}/s"
            )
            if c["conv"] * 2 >= c["n"]:
                good.append((c["t"], c["err"], name))
        if good:
            good.sort()
            winners[sc] = good[0][2]
            row.append(f"**{good[0][2]}**")
        else:
            row.append("none")
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    lines.append(
        "Each cell: converged seeds, median t_conv, median final error (normalised by the "
        "range), estimator steps per second (batched). n/a reasons:"
    )
    lines.append("")
    for name in names:
        for reason, where in reasons.get(name, {}).items():
            lines.append(f"- {name} on {', '.join(where)}: {reason}")
    return lines, {"cells": cells, "winners": winners}


def per_scenario_summary(cells, scenarios, names) -> list[str]:
    """Who is fastest, most accurate and cheapest (among the convergers) per scenario."""
    lines = [
        "| scenario | fastest (median t_conv) | most accurate (median final error) | "
        "cheapest converging (steps/s) |",
        "|---|---|---|---|",
    ]
    for sc in scenarios:
        ok = [(n, cells[sc, n]) for n in names if (sc, n) in cells and not cells[sc, n]["na"]]
        conv = [(n, c) for n, c in ok if c["conv"] * 2 >= c["n"]]
        fast = min(conv, key=lambda nc: (nc[1]["t"], nc[1]["err"]), default=None)
        acc = min(ok, key=lambda nc: nc[1]["err"], default=None)
        cheap = max(conv, key=lambda nc: nc[1]["sps"], default=None)
        fast_s = f"{fast[0]} ({_fmt(fast[1]['t'])} s)" if fast else "none"
        acc_s = f"{acc[0]} ({_fmt(acc[1]['err'])})" if acc else "-"
        cheap_s = f"{cheap[0]} ({_fmt(cheap[1]['sps'])}/s)" if cheap else "-"
        lines.append(f"| {sc} | {fast_s} | {acc_s} | {cheap_s} |")
    return lines


def multi_delay_cost(seeds: int, quick: bool) -> list[str]:
    sc = load_scenario("example1")
    if quick:
        sc = dataclasses.replace(sc, duration=5.0)
    t = compare([sc], ["multi_delay"], seeds, grid={"m": list(M_VALUES)}, progress=False)
    lines = [
        f"| m | steps/s (batched, {seeds} seeds) | us per sub-env step (batched) | "
        "us per step (N = 1) | converged | median final error |",
        "|---|---|---|---|---|---|",
    ]
    single = dataclasses.replace(sc, duration=min(sc.duration, 2.0))
    for m in M_VALUES:
        g = t[t["params"] == json.dumps({"m": m})]
        run_batch(single, "multi_delay", [0], params={"m": m})  # warm: numba dispatch
        best = math.inf
        for _ in range(5):
            b = run_batch(single, "multi_delay", [0], params={"m": m})
            best = min(best, b.estimator_seconds / b.times.size)
        conv = int(np.isfinite(g["t_converged"]).sum())
        sps = float(g["steps_per_second"].median())
        lines.append(
            f"| {m} | {_fmt(sps)} | {1e6 / sps:.1f} | {best * 1e6:.1f} | "
            f"{conv}/{len(g)} | {_fmt(float(g['final_error'].median()))} |"
        )
    lines += [
        "",
        "The batched column is the cost of the update law (m delayed lookups per step, an "
        "m x m least-squares gain); at N = 1 the fixed per-call overhead of a Python step "
        "(a few tens of microseconds) dominates.",
    ]
    return lines


def warm_up(names) -> None:
    """Load every compiled kernel once (numba's cache), so timings measure steady state."""
    short = {"example1": 0.05, "example2": 0.05, "example3": 0.05}
    for sc_name, d in short.items():
        sc = dataclasses.replace(load_scenario(sc_name), duration=d)
        compare([sc], names, 1, progress=False)
    fam = dataclasses.replace(load_scenario(scenario_path("family_joint")), duration=0.05)
    compare(
        [
            fam,
            dataclasses.replace(load_scenario(scenario_path("family_input_delay")), duration=0.05),
        ],
        names,
        1,
        progress=False,
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="4 seeds, episodes of at most 5 s")
    parser.add_argument("--scenarios", nargs="+", default=list(EXAMPLES + FAMILIES))
    parser.add_argument("--estimators", nargs="+", default=estimators.available())
    parser.add_argument(
        "--workers", type=int, default=1, help="local processes (timings are cleaner with 1)"
    )
    parser.add_argument("--ray", nargs="?", const="local", default=None)
    parser.add_argument("--out", default=str(HERE / "results" / "comparison.md"))
    parser.add_argument("--results", default=None, help="also write compare()'s outputs there")
    args = parser.parse_args(argv)
    seeds = 4 if args.quick else args.seeds
    names = list(args.estimators)
    scenarios = []
    for s in args.scenarios:
        sc = load_scenario(scenario_path(s))
        if args.quick:
            sc = dataclasses.replace(sc, duration=min(sc.duration, 5.0))
        scenarios.append(sc)
    warm_up(names)
    start = time.perf_counter()
    table = compare(
        scenarios, names, seeds, workers=args.workers, ray=args.ray, out=args.results, progress=True
    )
    wall = time.perf_counter() - start
    order = [sc.name for sc in scenarios]
    body, info = main_table(table, order, names)
    lines = [
        "# Estimator comparison",
        "",
        f"`python benchmarks/comparison.py{' --quick' if args.quick else ''}`: {seeds} seeds per "
        f"cell, default parameters, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"comparison wall time {wall:.0f} s.",
        "",
        "## All estimators, all scenarios",
        "",
        *body,
        "",
        "## Who wins where",
        "",
        *per_scenario_summary(info["cells"], order, names),
        "",
        "## multi_delay: cost against the grid size m (Example 1)",
        "",
        *multi_delay_cost(seeds, args.quick),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
