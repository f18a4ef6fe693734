"""Quality of the sliding-mode estimators with their DEFAULT parameters, per scenario family.

For every scenario family and every estimator (``algorithm_a``, ``algorithm_b``,
``algorithm_c``, ``distributed``), one vector env runs all seeds at once and one estimator
object, built with no parameter at all (``estimators.make(name)``: the normalised default gains
of `estimators.sliding_mode`), follows it (`estimators.runner.run_batch`). The table gives, per
cell, over the seeds:

- the median t_converged: the first time after which every unknown stays within
  tol_k = max(0.01 |truth_k|, 0.001 (max_k - min_k)) of its truth to the end of the episode
  (for a time-varying delay: tracking within the tolerance); a seed that never converges
  counts as +inf, so the median is "never" when fewer than half converge;
- the median final relative error, max_k |estimate_k - truth_k| / |truth_k| at the last step;
- how many seeds converged.

A cell is ``n/a`` when the estimator refuses the scenario at reset (`estimators.NotApplicable`),
with the reason listed below the table.

The families (`FAMILIES`) are TOML files in ``benchmarks/scenarios/``: the comparison
benchmark's ``family_*.toml`` where one fits, and this benchmark's own ``quality_*.toml`` for
the rest (the paper's three examples, measurement noise of 1e-3 of the signal, a distributed
kernel); each file's ``description`` says what it is. None gives a ``guess``: each seed draws
its initial guesses uniformly in the unknown's [min, max], which the files set to about +-25%
around the truth (+-50% for family_parameters), so the seeds differ in their guesses (and in
their random inputs).

    python benchmarks/estimator_quality.py                    # 20 seeds, every family
    python benchmarks/estimator_quality.py --quick            # 5 seeds, half-length episodes
    python benchmarks/estimator_quality.py --families example1 family_joint --estimators algorithm_a

The table is printed and written to ``benchmarks/results/estimator_quality.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import dataclasses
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
from delay_env.scenario_types import Scenario  # noqa: E402
from estimators import NotApplicable  # noqa: E402
from estimators.runner import EpisodeBatch, run_batch  # noqa: E402

HERE = Path(__file__).resolve().parent
SCENARIO_DIR = HERE / "scenarios"
DEFAULT_OUT = HERE / "results" / "estimator_quality.md"

#: family file stem -> what it tests, in row order. ``quality_*`` files are this benchmark's;
#: ``family_*`` files are the comparison benchmark's (`benchmarks/comparison.py`), reused.
FAMILIES: dict[str, str] = {
    "quality_example1": "paper's Example 1 (h)",
    "quality_example2": "paper's Example 2 (state h1, input h2)",
    "quality_example3": "paper's Example 3 (a and h)",
    "family_input_delay": "one state, input delay",
    "family_state_delay_2states": "two states, state delay",
    "family_3states": "three states, state + input delay",
    "family_state_input_2states": "two states, state + input delay",
    "family_off_grid": "state delay at 14.69 steps (dt 0.05)",
    "family_input_delay_steps": "input delay off grid, piecewise-constant u",
    "family_time_varying": "time-varying delay h(t) (tracking)",
    "family_joint": "joint a, b, h (U = 3 > n = 1)",
    "family_parameters": "parameters a, b, known delay",
    "quality_noisy_xdot": "x, x' noise 1e-3 of RMS",
    "family_noisy_xdot": "x, x' noise 2-3% of RMS",
    "family_no_xdot": "x only, noise-free",
    "quality_no_xdot_noisy": "x only, noise 1e-3 of RMS",
    "family_no_xdot_noisy": "x only, noise 0.6% of RMS",
    "quality_distributed": "distributed kernel, 3 unknown grid weights",
}

ESTIMATORS = ("algorithm_a", "algorithm_b", "algorithm_c", "distributed")

#: --quick: seeds, and the fraction of each family's duration (at least QUICK_MIN_SECONDS)
QUICK_SEEDS = 5
QUICK_FRACTION = 0.5
QUICK_MIN_SECONDS = 5.0


@dataclasses.dataclass
class Cell:
    """One (family, estimator) result over the seeds."""

    family: str
    estimator: str
    applicable: bool
    reason: str = ""
    seeds: int = 0
    converged: int = 0
    median_t: float = math.nan  # +inf: fewer than half converged
    slowest_t: float = math.nan  # +inf: some seed never converged
    duration: float = math.nan
    median_error: float = math.nan
    worst_error: float = math.nan
    diverged: int = 0
    wall: float = 0.0
    steps_per_second: float = math.nan


def family_path(name: str) -> Path:
    """The file of a family: a stem (``quality_example1``, ``family_joint``), a stem without
    its prefix (``example1``, ``joint``: ``quality_`` is tried first), or a path."""
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    for stem in (name, f"quality_{name}", f"family_{name}"):
        path = SCENARIO_DIR / f"{stem}.toml"
        if path.exists():
            return path
    raise SystemExit(
        f"estimator_quality: no family {name!r} in {SCENARIO_DIR.name}/; "
        f"families: {', '.join(FAMILIES)}"
    )


def family_scenario(path: Path, quick: bool) -> Scenario:
    """The family's scenario; with `quick`, its episode cut short."""
    sc = load_scenario(path)
    if quick:
        short = max(QUICK_MIN_SECONDS, QUICK_FRACTION * sc.duration)
        sc = dataclasses.replace(sc, duration=min(sc.duration, short))
    return sc


def relative_final_error(batch: EpisodeBatch) -> np.ndarray:
    """max_k |estimate_k - truth_k| / |truth_k| at the last step, shape (N,) (a zero truth is
    measured against its range instead)."""
    truth = batch.truths[-1]
    scale = np.where(np.abs(truth) > 0, np.abs(truth), batch.high - batch.low)
    return (batch.final_error() / scale).max(axis=1)


def median_with_never(t: np.ndarray) -> float:
    """Median of convergence times, a NaN (never) counting as +inf."""
    return float(np.median(np.where(np.isnan(t), np.inf, t)))


def run_cell(family: str, sc: Scenario, estimator: str, seeds: list[int]) -> Cell:
    start = time.perf_counter()
    try:
        batch = run_batch(sc, estimator, seeds)  # default parameters: none given
    except NotApplicable as exc:
        return Cell(family, estimator, False, reason=str(exc))
    t = batch.t_converged()
    err = relative_final_error(batch)
    return Cell(
        family,
        estimator,
        True,
        seeds=len(seeds),
        converged=int(np.isfinite(t).sum()),
        median_t=median_with_never(t),
        slowest_t=float(np.where(np.isnan(t), np.inf, t).max()),
        duration=sc.duration,
        median_error=float(np.median(err)),
        worst_error=float(err.max()),
        diverged=int(batch.diverged.sum()),
        wall=time.perf_counter() - start,
        steps_per_second=batch.steps_per_second,
    )


def format_cell(c: Cell) -> str:
    if not c.applicable:
        return "n/a"
    t = "never" if math.isinf(c.median_t) else f"{c.median_t:.2f} s"
    text = f"{t} / {c.median_error:.1e} ({c.converged}/{c.seeds})"
    if c.diverged:
        text += f" {c.diverged} diverged"
    return f"**{text}**" if c.converged < c.seeds else text


def table(
    cells: list[Cell], families: list[str], names: list[str], scenarios: dict[str, Scenario]
) -> list[str]:
    by = {(c.family, c.estimator): c for c in cells}
    lines = [
        "| family | what | n | U | dt, duration | " + " | ".join(f"`{e}`" for e in names) + " |",
        "|---|---|---|---|---|" + "---|" * len(names),
    ]
    for f in families:
        sc = scenarios[f]
        what = FAMILIES.get(f, " ".join(sc.description.split())[:40])
        row = [
            f"`{f}`",
            what,
            str(sc.states),
            str(sc.action_size),
            f"{sc.dt:g} s, {sc.duration:g} s",
        ]
        row += [format_cell(by[(f, e)]) for e in names]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per cell (0..N-1; 20)")
    parser.add_argument(
        "--families",
        nargs="+",
        default=None,
        metavar="FAMILY",
        help=f"family names (default all: {' '.join(FAMILIES)}) or .toml paths",
    )
    parser.add_argument(
        "--estimators",
        nargs="+",
        default=list(ESTIMATORS),
        metavar="NAME",
        help=f"estimators (default: {' '.join(ESTIMATORS)})",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_SEEDS} seeds, episodes cut to {QUICK_FRACTION:g} of their "
        f"duration (at least {QUICK_MIN_SECONDS:g} s)",
    )
    parser.add_argument(
        "--out", default=str(DEFAULT_OUT), help="Markdown file to write the table to ('-': none)"
    )
    args = parser.parse_args(argv)
    seeds = list(range(QUICK_SEEDS if args.quick else args.seeds))
    if not seeds:
        parser.error("--seeds must be at least 1")
    known = set(estimators.available())
    bad = [e for e in args.estimators if e not in known]
    if bad:
        parser.error(f"unknown estimator(s) {bad}; available: {', '.join(sorted(known))}")
    if args.families:
        paths = {family_path(f).stem: family_path(f) for f in args.families}
        missing = []
    else:  # every family whose file is there (the family_* files are another benchmark's)
        paths = {f: SCENARIO_DIR / f"{f}.toml" for f in FAMILIES}
        missing = [f for f, path in paths.items() if not path.exists()]
        paths = {f: path for f, path in paths.items() if path.exists()}
    families = list(paths)
    scenarios = {f: family_scenario(paths[f], args.quick) for f in families}

    cells: list[Cell] = []
    start = time.perf_counter()
    for f in families:
        for e in args.estimators:
            cell = run_cell(f, scenarios[f], e, seeds)
            cells.append(cell)
            status = (
                f"{cell.converged}/{cell.seeds} converged, {cell.wall:.1f} s"
                if cell.applicable
                else "n/a"
            )
            print(f"  {f:<28} {e:<12} {status}", file=sys.stderr, flush=True)
    total = time.perf_counter() - start

    mode = " (--quick: short episodes)" if args.quick else ""
    out = [
        f"## Estimator quality with default parameters ({len(seeds)} seeds per cell{mode})",
        "",
        "Each cell: median t_converged / median final relative error (seeds converged / "
        "seeds). t_converged: the first time after which every unknown stays within "
        "max(1% of its truth, 0.1% of its range) to the end (a time-varying truth: tracking); "
        "a seed that never converges counts as +inf. Final relative error: "
        "max over the unknowns of |estimate - truth| / |truth| at the last step. "
        "A median t_converged close to the duration means the estimate keeps leaving the "
        "tolerance (it wanders by about the tolerance) until late. "
        "Bold: not every seed converged. n/a: the estimator refuses the scenario at reset. "
        "Guesses are drawn per seed, uniformly in each unknown's [min, max] (about +-25% "
        "around the truth); families are `benchmarks/scenarios/<family>.toml`.",
        "",
        *table(cells, families, args.estimators, scenarios),
        "",
    ]
    reasons = sorted({(c.estimator, c.reason) for c in cells if not c.applicable})
    if reasons:
        out.append("Not applicable:")
        out.append("")
        for e, r in reasons:
            fams = ", ".join(c.family for c in cells if c.estimator == e and c.reason == r)
            out.append(f"- on {fams}: {r}")
        out.append("")
    worst = [c for c in cells if c.applicable and c.converged < c.seeds]
    if worst:
        out.append("Cells where some seed did not converge (worst final relative error):")
        out.append("")
        for c in worst:
            out.append(
                f"- {c.family} / {c.estimator}: {c.seeds - c.converged} of {c.seeds} "
                f"seeds never converged; worst final relative error {c.worst_error:.1e}"
            )
        out.append("")
    if missing:
        out += [f"Families skipped (file not in benchmarks/scenarios/): {', '.join(missing)}.", ""]
    late = [
        c
        for c in cells
        if c.applicable and c.converged == c.seeds and c.slowest_t > 0.5 * c.duration
    ]
    if late:
        out.append(
            "Cells where every seed converged, the slowest only in the second half of the episode:"
        )
        out.append("")
        for c in late:
            out.append(
                f"- {c.family} / {c.estimator}: slowest seed at {c.slowest_t:.2f} s of "
                f"{c.duration:g} s"
            )
        out.append("")
    out.append(
        f"Wall time {total:.0f} s for {len(cells)} cells (Python {platform.python_version()}, "
        f"numpy {np.__version__}, {os.cpu_count()} CPUs shared, {platform.machine()})."
    )
    text = "\n".join(out)
    print(text)
    if args.out != "-":
        path = Path(args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
        print(f"\nwrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
