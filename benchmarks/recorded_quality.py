"""Estimation quality on recorded data the project did not make.

Every data file here is a plant solved by an independent method (scipy's DOP853 by the method
of steps at rtol 1e-12, or the exact solution of a first-order plant with a piecewise-constant
input; `tests/support/recorded_cases.py`), sampled every ts seconds as an instrument would (x
and u, no x'), with Gaussian noise on x of a given fraction of its RMS. Each estimator is
fitted to the file with its data defaults (`estimators.fit`: A and B differentiate x with the
centred Savitzky-Golay fit and run on the shifted system (31), C needs no x'), from a guess
drawn uniformly within the model's bounds (about +-25 % around the truth).

Per cell (case x step x noise), over the noise seeds (one file and one guess each):

- **error**: the median of max_c |estimate_c - truth_c| / |truth_c|, the fitted estimate (the
  mean of the settled on-line estimate) against the truth;
- **t_c**: the median settling time (`estimators.fit`: within max(1 %, 3 x its jitter) of its
  final value to the end; "-" when fewer than half settle), seconds since the first sample;
- **cov**: the share of the seeds whose truth lies within 3 standard errors of the estimate in
  every unknown (the standard errors' coverage; "-" when they are infinite).

Targets (from the issue that added recorded data): on every cell where `least_squares`
succeeds (half its seeds settle, median error below 5 %), the sliding-mode estimators' median
error within 2x of its, and their t_c shorter. The last column lists the misses.

    python benchmarks/recorded_quality.py                 # 20 seeds, every cell
    python benchmarks/recorded_quality.py --quick         # 5 seeds, ts 0.01 and 0.1 only
    python benchmarks/recorded_quality.py --cases fopdt_delay --steps 0.01 --noise 0.01
    python benchmarks/recorded_quality.py --jobs 0            # rows in parallel, one per core

The table is printed and written to ``benchmarks/results/recorded_quality.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout
sys.path.insert(0, str(ROOT / "tests" / "support"))  # the independent data

from recorded_cases import CASES  # noqa: E402

import estimators  # noqa: E402
from delay_env import load_scenario  # noqa: E402
from delay_env.data_files import RawTable  # noqa: E402
from delay_env.recording import resample  # noqa: E402
from estimators import NotApplicable  # noqa: E402

ESTIMATORS = ("algorithm_a", "algorithm_b", "algorithm_c", "least_squares", "cross_correlation")
SLIDING = ("algorithm_a", "algorithm_b", "algorithm_c")
STEPS = (0.001, 0.01, 0.1)
NOISE = (0.0, 1e-3, 1e-2)
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "recorded_quality.md"


def recordings(case, ts: float, noise: float, seeds: int):
    """One recording per noise seed (the same samples for every seed without noise)."""
    out = []
    for seed in range(seeds):
        t, x, u = case.samples(ts, noise=noise, seed=seed)
        columns = {f"x{j}": x[:, j] for j in range(x.shape[1])}
        columns.update({f"u{m}": u[:, m] for m in range(u.shape[1])})
        table = RawTable(
            source=f"{case.name}_ts{ts:g}_noise{noise:g}_seed{seed}",
            time=t,
            columns=columns,
            start="0",
            t0=0.0,
            row_label="row",
            first_row=1,
            meta={},
            available=("t", *columns),
        )
        out.append(resample(table, states=x.shape[1], inputs=u.shape[1]))
    return out


def run_cell(case, model, estimator: str, recs) -> dict:
    truth = np.array([case.truth[name] for name in model.unknown_names])
    start = time.perf_counter()
    try:
        results = estimators.fit_batch(
            recs, model, estimator, seeds=range(len(recs)), pairwise=True, analyse=False
        )
    except NotApplicable as exc:
        return {"applicable": False, "reason": str(exc)}
    error = np.array([np.max(np.abs(r.estimate - truth) / np.abs(truth)) for r in results])
    settle = np.array([math.inf if r.t_converged is None else r.t_converged for r in results])
    finite = np.array([np.all(np.isfinite(r.stderr)) for r in results])
    inside = np.array([np.all(np.abs(r.estimate - truth) <= 3.0 * r.stderr) for r in results])
    return {
        "applicable": True,
        "error": float(np.median(error)),
        "t_c": float(np.median(settle)),
        "coverage": float(inside.mean()) if finite.any() else math.nan,
        "seconds": time.perf_counter() - start,
    }


def fmt_cell(cell: dict) -> str:
    if not cell["applicable"]:
        return "n/a"
    t = "-" if not math.isfinite(cell["t_c"]) else f"{cell['t_c']:.2f} s"
    cov = "-" if not math.isfinite(cell["coverage"]) else f"{100 * cell['coverage']:.0f}%"
    return f"{cell['error']:.1e} / {t} / {cov}"


def misses(cells: dict[str, dict]) -> list[str]:
    """The sliding-mode estimators that miss a target against least_squares on this row."""
    ls = cells.get("least_squares")
    if not ls or not ls["applicable"] or not (math.isfinite(ls["t_c"]) and ls["error"] < 0.05):
        return []
    out = []
    for name in SLIDING:
        c = cells.get(name)
        if not c or not c["applicable"]:
            continue
        why = []
        if not c["error"] <= 2.0 * ls["error"]:
            why.append(f"error {c['error'] / ls['error']:.1f}x")
        if not c["t_c"] < ls["t_c"]:
            why.append("slower")
        if why:
            out.append(f"{name.replace('algorithm_', '')}: {', '.join(why)}")
    return out


def run_row(name: str, ts: float, noise: float, seeds: int, names: list[str]):
    """Every estimator on one case x step x noise; returns the cells by estimator."""
    case = CASES[name]
    model = load_scenario(case.model_table)
    recs = recordings(case, ts, noise, seeds)
    return {est: run_cell(case, model, est, recs) for est in names}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--quick", action="store_true", help="5 seeds, steps 0.01 and 0.1")
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--steps", nargs="+", type=float, default=None)
    p.add_argument("--noise", nargs="+", type=float, default=list(NOISE))
    p.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    p.add_argument("--out", default=str(DEFAULT_OUT))
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="rows computed at once in worker processes (default 1; 0: one per core)",
    )
    args = p.parse_args(argv)
    seeds = 5 if args.quick else args.seeds
    steps = args.steps or ([0.01, 0.1] if args.quick else list(STEPS))
    header = ["case", "ts", "noise"] + [f"`{e}`" for e in args.estimators] + ["misses"]
    lines = [
        f"Recorded data, {seeds} noise seeds a cell; each cell: median relative error / median "
        "settling time / coverage of 3 standard errors (`python benchmarks/recorded_quality.py`"
        f"; {platform.machine()}, Python {platform.python_version()}).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    print("\n".join(lines), flush=True)
    reasons = {}
    all_misses = []
    rows = [(name, ts, noise) for name in args.cases for ts in steps for noise in args.noise]
    jobs = args.jobs or os.cpu_count() or 1
    columns = [list(c) for c in zip(*rows, strict=True)] + [
        [seeds] * len(rows),
        [args.estimators] * len(rows),
    ]
    with ProcessPoolExecutor(jobs) if jobs > 1 else contextlib.nullcontext() as pool:
        # both maps yield the rows in order, each as soon as it is done (the builtin lazily)
        results = pool.map(run_row, *columns) if pool else map(run_row, *columns)
        for (name, ts, noise), cells in zip(rows, results, strict=True):
            for est, cell in cells.items():
                if not cell["applicable"]:
                    reasons.setdefault((name, est), cell["reason"])
            miss = misses(cells)
            if miss:
                all_misses.append((name, ts, noise, miss))
            row = [f"`{name}`", f"{ts:g}", f"{noise:g}"] + [
                fmt_cell(cells[e]) for e in args.estimators
            ]
            row.append("; ".join(miss) or "")
            line = "| " + " | ".join(row) + " |"
            lines.append(line)
            print(line, flush=True)
    lines += ["", "Not applicable:", ""]
    lines += [f"- `{est}` on `{name}`: {reason}" for (name, est), reason in sorted(reasons.items())]
    lines += ["", f"Cells missing a target: {len(all_misses)}."]
    text = "\n".join(lines) + "\n"
    print("\n".join(lines[-(len(reasons) + 4) :]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
