"""Comparison loops: estimators x scenarios x seeds (x parameter grids), locally or on Ray.

Every cell of the comparison (one scenario variant, one estimator with one parameter set, all
seeds) is one vector env and one batched estimator (`runner.run_batch`): N seeds cost one
estimator object, not N Python loops. Cells are independent, so they run one after the other,
in local processes (``workers``) or as Ray tasks (``ray``), with identical results.

    >>> from estimators.compare import compare
    >>> table = compare(["example1"], ["algorithm_a", "least_squares"], seeds=4,
    ...                 grid={"measurement.noise_std": [0.0, 0.01]},
    ...                 out="results")  # doctest: +SKIP

The table has one row per (scenario variant, estimator, parameter set, seed): see `COLUMNS`.
``out`` gets ``results.csv``, ``results.parquet``, ``summary.md`` (median and inter-quartile
range per estimator and scenario) and, per scenario, ``plots/<scenario>_estimates.png`` (the
estimate against time, median and 10-90 % band over seeds, truth dashed) and
``plots/<scenario>_errors.png`` (the normalised error against time, log scale); those tables
and plots are `estimators.report`'s, and ``delay-id compare`` is `estimators.cli.commands_compare`.

Grid and setting keys
---------------------
A key is an estimator parameter (``gain``), a scenario override written as the path of the
key in the scenario file (``measurement.noise_std``, ``dt``, ``params.h``,
``unknown.h.guess``, ``input.amplitude``; ``scenario.`` may prefix it), or ``method`` (the
env's integrator, ``"rk4"`` or ``"euler"``). ``estimator.`` forces the estimator reading. An
estimator parameter applies to the estimators that have it; for the others the grid point
collapses (their cells are not repeated).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from delay_env.scenario_parser import TOP_KEYS

from .base import Estimator, NotApplicable, estimator_class
from .report import canonical_json, slug, write_outputs

__all__ = [
    "compare",
    "Cell",
    "build_cells",
    "classify_key",
    "run_cell",
    "COLUMNS",
    "TIMING_COLUMNS",
]

#: first components of a key that make it a scenario override: the scenario file's top-level
#: keys but its name and its data
SCENARIO_KEYS = frozenset(TOP_KEYS) - {"name", "data"}

#: the integrators of the env
METHODS = ("rk4", "euler")

#: columns every row has (per-unknown columns ``final_error_<u>``, ``abs_error_<u>``,
#: ``estimate_<u>``, ``truth_<u>`` follow)
COLUMNS = (
    "scenario",
    "estimator",
    "params",
    "overrides",
    "seed",
    "applicable",
    "status",
    "reason",
    "t_converged",
    "final_error",
    "iae",
    "chattering",
    "diverged",
    "steps_per_second",
    "wall_seconds",
    "dt",
    "duration",
    "unknowns",
    "log_errors",
)

#: columns that depend on the machine, not on the computation
TIMING_COLUMNS = ("steps_per_second", "wall_seconds")

#: time points kept per cell for the plots
PLOT_POINTS = 400


# =========================================================================================
# Cells
# =========================================================================================
@dataclasses.dataclass(frozen=True)
class Cell:
    """One unit of work: a scenario variant, an estimator and its parameters, all seeds.

    Attributes
    ----------
    index : int
        Position in the comparison (rows come out in this order).
    scenario : Scenario
        With the overrides applied.
    estimator : str
        Registered name.
    params : dict
        Estimator parameters given explicitly (the rest are defaults).
    overrides : dict
        Scenario overrides and ``method``, as given.
    seeds : tuple of int
    method : str
    log_dir : str or None
    """

    index: int
    scenario: Any
    estimator: str
    params: Mapping[str, Any]
    overrides: Mapping[str, Any]
    seeds: tuple[int, ...]
    method: str = "rk4"
    log_dir: str | None = None


def _cell_dir(
    base: str, cell_scenario: str, estimator: str, params: Mapping, overrides: Mapping
) -> str:
    label = estimator
    extra = {**dict(params), **dict(overrides)}
    if extra:
        text = canonical_json(extra)
        digest = hashlib.sha1(text.encode()).hexdigest()[:8]
        pairs = "_".join(f"{k}={v}" for k, v in sorted(extra.items()))
        label = f"{estimator}__{slug(pairs)}__{digest}"
    return str(Path(base) / slug(cell_scenario) / label)


def _quantiles(values: np.ndarray) -> np.ndarray:
    """10 %, 50 % and 90 % over axis 1 of (T, N, U), NaN-aware: (3, T, U)."""
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanquantile(values, [0.1, 0.5, 0.9], axis=1)


def _applicability(sc, est: Estimator, seed: int, method: str) -> str | None:
    """The NotApplicable reason, or None: one sub-env's reset, before any log file exists."""
    from delay_env import DelayIdVectorEnv

    venv = DelayIdVectorEnv(1, sc, method=method)
    _, infos = venv.reset(seed=[seed])
    try:
        est.clone().reset(list(infos["model"]), seed=seed)
    except NotApplicable as exc:
        return str(exc)
    return None


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell; returns ``{"index", "rows", "series", "span"}`` (rows: list of dicts, one
    per seed; series: what the plots need, or None; span: its start and end, wall-clock
    seconds). Never raises for a cell that does not apply (status "not applicable") or fails
    (status "error", the exception in ``reason``)."""
    began = time.time()
    result = _run_cell(cell)
    result["span"] = (began, time.time())
    return result


def _run_cell(cell: Cell) -> dict[str, Any]:
    from . import make
    from .runner import run_batch

    sc = cell.scenario
    names = sc.unknown_names
    base = {
        "scenario": sc.name,
        "estimator": cell.estimator,
        "params": canonical_json(cell.params),
        "overrides": canonical_json(cell.overrides),
        "dt": sc.dt,
        "duration": sc.duration,
        "unknowns": ",".join(names),
    }
    start = time.perf_counter()

    def failed(status: str, reason: str) -> dict[str, Any]:
        rows = []
        for seed in cell.seeds:
            row = {
                **base,
                "seed": int(seed),
                "applicable": status != "not applicable",
                "status": status,
                "reason": reason,
                "t_converged": math.nan,
                "final_error": math.nan,
                "iae": math.nan,
                "chattering": math.nan,
                "diverged": False,
                "steps_per_second": math.nan,
                "wall_seconds": time.perf_counter() - start,
                "log_errors": "",
            }
            for u in names:
                row.update(
                    {
                        f"final_error_{u}": math.nan,
                        f"abs_error_{u}": math.nan,
                        f"estimate_{u}": math.nan,
                        f"truth_{u}": math.nan,
                    }
                )
            rows.append(row)
        return {"index": cell.index, "rows": rows, "series": None}

    try:
        est = make(cell.estimator, **dict(cell.params))
        if sc.data is not None:  # a model with recorded data: one fit per seed (guess)
            return _recorded_cell(cell, est, base, start)
        reason = _applicability(sc, est, cell.seeds[0], cell.method)
        if reason is not None:
            return failed("not applicable", reason)
        batch = run_batch(sc, est, list(cell.seeds), method=cell.method, log_dir=cell.log_dir)
    except NotApplicable as exc:
        return failed("not applicable", str(exc))
    except Exception as exc:  # a failing cell must not end a long comparison
        return failed("error", f"{type(exc).__name__}: {' '.join(str(exc).split())}")
    wall = time.perf_counter() - start
    span = batch.high - batch.low
    est_end, truth_end = batch.estimates[-1], batch.truths[-1]
    abs_err = np.abs(est_end - truth_end)  # (N, U)
    norm_err = abs_err / span
    t_conv = batch.t_converged()
    iae = batch.iae()
    chat = (batch.chattering() / span).max(axis=1)
    rows = []
    for k, seed in enumerate(batch.seeds):
        diverged = bool(batch.diverged[k])
        row = {
            **base,
            "seed": int(seed),
            "applicable": True,
            "status": "diverged" if diverged else "ok",
            "reason": "",
            "t_converged": float(t_conv[k]),
            "final_error": float(norm_err[k].max()),
            "iae": float(iae[k]),
            "chattering": float(chat[k]),
            "diverged": diverged,
            "steps_per_second": float(batch.steps_per_second),
            "wall_seconds": wall,
            "log_errors": "; ".join(batch.log_errors),
        }
        for c, u in enumerate(names):
            row.update(
                {
                    f"final_error_{u}": float(norm_err[k, c]),
                    f"abs_error_{u}": float(abs_err[k, c]),
                    f"estimate_{u}": float(est_end[k, c]),
                    f"truth_{u}": float(truth_end[k, c]),
                }
            )
        rows.append(row)
    S = batch.times.size
    idx = np.unique(np.linspace(0, S - 1, min(S, PLOT_POINTS)).round().astype(np.int64))
    err = np.abs(batch.estimates[idx] - batch.truths[idx]) / span
    series = {
        "t": batch.times[idx],
        "estimate": _quantiles(batch.estimates[idx]),
        "error": _quantiles(err),
        "truth": np.median(batch.truths[idx], axis=1),
        "unknowns": list(names),
    }
    return {"index": cell.index, "rows": rows, "series": series}


def _recorded_cell(cell: Cell, est: Estimator, base: dict, start: float) -> dict[str, Any]:
    """`run_cell` for a model with recorded data: `fit_batch` over the seeds (each drawing
    its guesses); t_converged is the fit's settling time, the errors are against the truth
    when the data or the model give one (else NaN)."""
    from .fit import fit_batch

    results = fit_batch(
        None, cell.scenario, est, seeds=list(cell.seeds), log_dir=cell.log_dir, analyse=False
    )
    wall = time.perf_counter() - start
    first = results[0]
    span = first.high - first.low
    rows = []
    for r in results:
        truth = r.truth if r.truth is not None else np.full(len(r.unknowns), np.nan)
        abs_err = np.abs(r.estimate - truth)
        norm_err = abs_err / span
        tail = r.estimates[int(0.8 * len(r.estimates)) :]
        row = {
            **base,
            "seed": r.seed,
            "applicable": True,
            "status": "ok",
            "reason": "",
            "t_converged": math.nan if r.t_converged is None else r.t_converged,
            "final_error": float(np.max(norm_err)),
            "iae": math.nan,
            "chattering": float(np.nanmax(np.nanstd(tail, axis=0) / span)),
            "diverged": False,
            "steps_per_second": r.samples * len(results) / wall,
            "wall_seconds": wall,
            "dt": r.dt,
            "duration": float(r.times[-1]),
            "log_errors": "; ".join(r.log_errors),
        }
        for c, u in enumerate(r.unknowns):
            row.update(
                {
                    f"final_error_{u}": float(norm_err[c]),
                    f"abs_error_{u}": float(abs_err[c]),
                    f"estimate_{u}": float(r.estimate[c]),
                    f"truth_{u}": float(truth[c]),
                }
            )
        rows.append(row)
    idx = np.unique(
        np.linspace(0, len(first.times) - 1, min(len(first.times), PLOT_POINTS))
        .round()
        .astype(np.int64)
    )
    stack = np.stack([r.estimates[idx] for r in results], axis=1)  # (T, N, U)
    truths = np.stack(
        [
            np.broadcast_to(r.truth if r.truth is not None else np.nan, (len(r.unknowns),))
            for r in results
        ]
    )
    err = np.abs(stack - truths[None]) / span
    series = {
        "t": first.times[idx],
        "estimate": _quantiles(stack),
        "error": _quantiles(err),
        "truth": np.median(np.broadcast_to(truths, stack.shape), axis=1),
        "unknowns": list(first.unknowns),
    }
    return {"index": cell.index, "rows": rows, "series": series}


# =========================================================================================
# Building the cells
# =========================================================================================
def classify_key(key: str) -> tuple[str, str]:
    """("scenario" | "estimator" | "method", key without its prefix)."""
    if key.startswith("scenario."):
        return "scenario", key[len("scenario.") :]
    if key.startswith("estimator."):
        return "estimator", key[len("estimator.") :]
    if key == "method":
        return "method", key
    if key.split(".")[0] in SCENARIO_KEYS:
        return "scenario", key
    return "estimator", key


def apply_overrides(scenario, overrides: Mapping[str, Any]):
    """The scenario with ``path.to.key = value`` overrides applied (through its TOML dict, so
    the result is validated like a file). Raises ValueError naming the key."""
    from delay_env import load_scenario, scenario_to_dict

    if not overrides:
        return scenario
    data = scenario_to_dict(scenario)
    for key, value in overrides.items():
        parts = key.split(".")
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                try:
                    node = node[int(part)]
                except (ValueError, IndexError):
                    raise ValueError(
                        f"{key}: {'.'.join(parts[: depth + 1])} is not an index of "
                        f"a list of {len(node)}"
                    ) from None
            else:
                if part not in node:
                    node[part] = {}
                node = node[part]
                if not isinstance(node, (dict, list)):
                    raise ValueError(f"{key}: {'.'.join(parts[: depth + 1])} is not a table")
        last = parts[-1]
        if isinstance(node, list):
            try:
                node[int(last)] = value
            except (ValueError, IndexError):
                raise ValueError(
                    f"{key}: {last} is not an index of a list of {len(node)}"
                ) from None
        else:
            node[last] = value
    out = load_scenario(data)
    return dataclasses.replace(out, origin=getattr(scenario, "origin", "<dict>"))


def _estimator_specs(estimators) -> list[tuple[str, dict[str, Any]]]:
    if isinstance(estimators, (str, Estimator)):
        estimators = [estimators]
    specs = []
    for item in estimators:
        if isinstance(item, Estimator):
            specs.append((item.name, dict(item.get_params())))
        elif isinstance(item, str):
            estimator_class(item)
            specs.append((item, {}))
        elif isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str):
            estimator_class(item[0])
            specs.append((item[0], dict(item[1] or {})))
        else:
            raise TypeError(f"an estimator is a name, an Estimator or (name, params), got {item!r}")
    return specs


def _grid_points(grid: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    if not grid:
        return [{}]
    keys = list(grid)
    values = []
    for key in keys:
        v = grid[key]
        v = list(v) if isinstance(v, (list, tuple, np.ndarray)) else [v]
        if not v:
            raise ValueError(f"grid[{key!r}] has no values")
        values.append(v)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]


def build_cells(
    scenarios, estimators, seeds, *, grid=None, log_dir=None, method="rk4"
) -> list[Cell]:
    """The cells of a comparison, in the order their rows come out (scenarios, then grid points,
    then estimators). Raises ValueError (bad key, override, parameter name) before any run."""
    from delay_env.env import resolve_scenario

    if isinstance(scenarios, (str, Path, dict)) or hasattr(scenarios, "unknown_names"):
        scenarios = [scenarios]
    scs = [resolve_scenario(s) for s in scenarios]
    if not scs:
        raise ValueError("compare needs at least one scenario")
    specs = _estimator_specs(estimators)
    if not specs:
        raise ValueError("compare needs at least one estimator")
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        seeds = tuple(range(int(seeds)))
    else:
        seeds = tuple(int(s) for s in seeds)
        if not seeds:
            raise ValueError("seeds is empty")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    points = _grid_points(grid)
    for key in grid or {}:
        kind, name = classify_key(key)
        if kind == "estimator" and not any(
            name in estimator_class(e)._param_names() for e, _ in specs
        ):
            raise ValueError(
                f"grid key {key!r} is neither a scenario key nor a parameter of "
                f"{', '.join(e for e, _ in specs)}"
            )
        if kind == "method":
            bad = [v for v in _grid_points({key: grid[key]}) if v[key] not in METHODS]
            if bad:
                raise ValueError(f"grid key 'method': values must be in {METHODS}")
    cells: list[Cell] = []
    seen: set[tuple] = set()
    variants: dict[tuple[int, str], Any] = {}
    for s_idx, sc in enumerate(scs):
        for point in points:
            over = {
                classify_key(k)[1]: v for k, v in point.items() if classify_key(k)[0] == "scenario"
            }
            run_method = point.get("method", method)
            vkey = (s_idx, canonical_json(over))
            if vkey not in variants:
                try:
                    variants[vkey] = apply_overrides(sc, over)
                except Exception as exc:
                    raise ValueError(
                        f"scenario {sc.name}: override {canonical_json(over)}: {exc}"
                    ) from None
            variant = variants[vkey]
            shown = dict(over)
            if "method" in point:
                shown["method"] = run_method
            for name, base in specs:
                valid = set(estimator_class(name)._param_names())
                params = dict(base)
                for k, v in point.items():
                    kind, pname = classify_key(k)
                    if kind == "estimator" and pname in valid:
                        params[pname] = v
                bad = [k for k in params if k not in valid]
                if bad:
                    raise ValueError(
                        f"{name}: unknown parameter(s) {', '.join(bad)}; its "
                        f"parameters are: {', '.join(sorted(valid)) or '(none)'}"
                    )
                key = (s_idx, canonical_json(shown), name, canonical_json(params))
                if key in seen:
                    continue
                seen.add(key)
                cdir = (
                    None
                    if log_dir is None
                    else _cell_dir(str(log_dir), variant.name, name, params, shown)
                )
                cells.append(
                    Cell(len(cells), variant, name, params, shown, seeds, run_method, cdir)
                )
    return cells


# =========================================================================================
# Running them
# =========================================================================================
def _bar(total: int, progress: bool, desc: str):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="cell", file=sys.stderr)


def _run_local(cells: list[Cell], workers: int, bar) -> list[dict]:
    results: dict[int, dict] = {}
    if workers <= 1 or len(cells) <= 1:
        for cell in cells:
            if bar is not None:
                bar.set_postfix_str(f"{cell.scenario.name} / {cell.estimator}", refresh=False)
            results[cell.index] = run_cell(cell)
            if bar is not None:
                bar.update(1)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(cells)), mp_context=ctx) as pool:
            futures = [pool.submit(run_cell, cell) for cell in cells]
            for fut in as_completed(futures):
                res = fut.result()
                results[res["index"]] = res
                if bar is not None:
                    bar.update(1)
    return [results[c.index] for c in cells]


#: Ray's switch for clusters of several machines; off, its node address is the loopback's
_RAY_CLUSTER_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def start_local_ray(workers: int | None = None) -> None:
    """A Ray cluster on this machine: `workers` CPUs (None: all its cores), bound to 127.0.0.1
    only (nothing listens on the machine's network address).

    On Linux Ray replaces a loopback node address by the machine's own unless its
    multi-machine switch is off; a local cluster needs no other machine, so it is switched
    off (for this process and the cluster's)."""
    os.environ[_RAY_CLUSTER_SWITCH] = "0"
    import ray as ray_module
    from ray._private import ray_constants  # read at import: set it if ray came first

    ray_constants.ENABLE_RAY_CLUSTER = False
    ray_module.init(
        num_cpus=workers or os.cpu_count() or 1,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        _node_ip_address="127.0.0.1",
    )


def _run_ray(cells: list[Cell], address: str, bar, workers: int | None = None) -> list[dict]:
    """The cells as Ray tasks, at most `workers` in flight (None: as many as the cluster's
    CPUs). A local cluster (``address`` "local") gets `workers` CPUs, or the machine's, and
    binds to 127.0.0.1 only."""
    try:
        import ray as ray_module
    except ImportError as exc:  # pragma: no cover - ray is an optional dependency
        raise RuntimeError("ray is not installed: pip install 'delay-id[ray]'") from exc
    started = False
    if not ray_module.is_initialized():
        if address in (None, "", "local"):
            start_local_ray(workers)
        else:
            ray_module.init(address=address, log_to_driver=False, configure_logging=False)
        started = True
    try:
        task = ray_module.remote(num_cpus=1)(run_cell)
        queue = list(cells)
        limit = workers or len(queue)
        pending = [task.remote(queue.pop(0)) for _ in range(min(limit, len(queue)))]
        results: dict[int, dict] = {}
        while pending:
            done, pending = ray_module.wait(pending, num_returns=1)
            for ref in done:
                res = ray_module.get(ref)
                results[res["index"]] = res
                if bar is not None:
                    bar.update(1)
                if queue:
                    pending.append(task.remote(queue.pop(0)))
        return [results[c.index] for c in cells]
    finally:
        if started:
            ray_module.shutdown()


def compare(
    scenarios,
    estimators,
    seeds,
    *,
    grid: Mapping[str, Any] | None = None,
    workers: int | None = None,
    ray: str | None = None,
    log_dir=None,
    out=None,
    progress: bool = True,
    method: str = "rk4",
):
    """Run estimators x scenarios x seeds (x grid) and return the results table.

    Parameters
    ----------
    scenarios : scenario or sequence of scenarios
        Built-in names, paths, parsed dicts or `Scenario` objects.
    estimators : sequence
        Registered names, `Estimator` instances (their parameters are used), or
        ``(name, params)`` pairs.
    seeds : int or sequence of int
        n means seeds 0..n-1; every cell runs all of them in one vector env.
    grid : dict, optional
        key -> list of values; the comparison runs the product of all lists. Keys: estimator
        parameters, scenario overrides (``measurement.noise_std``, ``dt``, ...) or ``method``
        (see the module docstring). A single value is a fixed setting.
    workers : int, optional
        Cells run at once: local processes (``concurrent.futures.ProcessPoolExecutor``,
        spawned; None or 1 runs in this process), or Ray tasks in flight (None: as many as the
        cluster has CPUs).
    ray : str, optional
        Run the cells as Ray tasks instead: an address (``"auto"``, ``"ray://host:10001"``) or
        ``"local"`` for a local cluster on this machine (`workers` CPUs, or all of its cores;
        bound to 127.0.0.1). Same rows as local runs.
    log_dir : path, optional
        Write each cell's episodes (.rrd and .mcap) to
        ``log_dir/<scenario>/<estimator>[__<params>__<hash>]/``.
    out : path, optional
        Write ``results.csv``, ``results.parquet``, ``summary.md`` and ``plots/*.png`` there.
    progress : bool
        A progress bar over cells (tqdm, on stderr).
    method : {"rk4", "euler"}
        The env's integrator when the grid does not set ``method``.

    Returns
    -------
    pandas.DataFrame
        One row per (scenario variant, estimator, parameter set, seed); columns `COLUMNS` and
        per unknown ``final_error_<u>`` (normalised by max - min), ``abs_error_<u>``,
        ``estimate_<u>``, ``truth_<u>``. ``t_converged`` is NaN when never (tolerance of
        `metrics.tolerance`), ``final_error`` the largest normalised final error, ``iae`` the
        integral of the mean normalised error (minus the env's return), ``chattering`` the
        largest std of an estimate over the last 20 % divided by its range,
        ``steps_per_second`` the cell's estimator throughput (sub-env steps per second).
        A cell whose estimator does not apply has ``applicable`` False, ``status``
        "not applicable" and the reason; one that failed has ``status`` "error".
    """
    import pandas as pd

    if workers is not None and (
        not isinstance(workers, (int, np.integer)) or isinstance(workers, bool) or workers < 1
    ):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    cells = build_cells(scenarios, estimators, seeds, grid=grid, log_dir=log_dir, method=method)
    bar = _bar(len(cells), progress, "compare")
    try:
        if ray is not None:
            results = _run_ray(cells, ray, bar, None if workers is None else int(workers))
        else:
            results = _run_local(cells, int(workers or 1), bar)
    finally:
        if bar is not None:
            bar.close()
    rows = [row for res in results for row in res["rows"]]
    table = pd.DataFrame(rows)
    ordered = [c for c in COLUMNS if c in table.columns]
    table = table[ordered + [c for c in table.columns if c not in ordered]]
    if out is not None:
        write_outputs(table, results, cells, out)
    return table
