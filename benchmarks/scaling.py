"""How the simulation core's cost scales: with N, with the history's length, with delayed terms.

Prints three Markdown tables (``--json``: the same rows as JSON):

1. `DelayIdVectorEnv` through ``gym.make_vec("delay_env/Example1-v0", num_envs=N)`` for
   N = 1 ... 65536: env-steps/s (N per vector step), ns per sub-env step, the bytes per sub-env
   of the plant's arrays (history ring ``hist`` (M, N, 5, n), ``work``, ``sigs``, ``noise``,
   ``kstep`` and the output rows, ``.nbytes`` of the live env's arrays / N) and the growth of
   the process's peak RSS while the point ran.
2. Example 1 with the delay h, its unknown's max and guess set to h_max = R dt for
   R = h_max/dt = 10 ... 10^5 (dt = 1e-3), at N = 1024 and N = 1.
3. x' = -x + sum_{j=1..T} a_j x(t - h_j), a_j = 0.5/T, h_j = 0.1 j s, for T = 1 ... 16 delayed
   terms at N = 1024: once as ``[[terms]]`` (the packed linear core), once as one nonlinear
   ``rhs`` expression (generated code the core calls through its address).

How a point is timed: the env is reset and stepped a few times (numba's compile, cached on
disk, is excluded), then fast-forwarded past its longest delay: every ring point of the history
is written (zeros, so every page is really mapped) and every sub-env's grid point set to
h_max/dt + 8, so that each delayed lookup reads the ring, as it does for all but the first
h_max of an episode, instead of the initial function. Stepping then runs a constant action
(the scenario's guess) for about ``--seconds`` and at least 3 vector steps, in chunks; the
env's own autoreset (NEXT_STEP) resets sub-envs at the episode's end, and that time is
counted. The rate is the mean over the window; "best chunk" is the fastest chunk, less hurt by
other processes on a shared machine. Every point is measured in ``--repeats`` interleaved
rounds and the fastest round kept; the RSS growth is that of the current RSS from before the
env was made to the end of its window. No assertion is made on time: this is a report.

    python benchmarks/scaling.py [--seconds 1] [--repeats 3] [--tables 1,2,3] [--json]
    python benchmarks/scaling.py --tables-from saved.json   # the tables of a --json run
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np

import delay_env
from delay_env.scenario_writer import scenario_to_dict

#: batch sizes of table 1
BATCH_SIZES = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)
#: h_max / dt of table 2
HISTORY_RATIOS = (10, 100, 1000, 10_000, 100_000)
#: numbers of delayed terms of table 3
TERM_COUNTS = (1, 2, 4, 8, 16)
#: sub-env steps per timing chunk (a chunk is at least one vector step)
CHUNK_SUB_STEPS = 1 << 14
#: vector steps before timing: the compile and the first reset's effects
WARMUP_STEPS = 3
#: the batch of tables 2 and 3
BATCH = 1024


def rss_bytes() -> int:
    """The process's resident set size now (Linux: the second field of /proc/self/statm)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def plant_bytes_per_env(venv) -> float:
    """Bytes per sub-env of the live env's per-sub-env arrays: history ring, work rows, input
    rows, noise blocks, grid points and the last output rows."""
    env = venv.unwrapped
    plant = env._plant
    arrays = (plant.hist, plant.work, plant.sigs, plant.noise, plant.kstep, env._last_rows)
    return sum(a.nbytes for a in arrays) / env.num_envs


def fast_forward(venv) -> None:
    """Write every ring point and move every sub-env past h_max (module docstring)."""
    env = venv.unwrapped
    plant = env._plant
    plant.hist.fill(0.0)
    k = int(np.ceil(env.scenario.h_max / env.scenario.dt)) + 8
    if k >= plant.n_steps:
        raise ValueError(f"the episode ({plant.n_steps} steps) must outlast h_max ({k} steps)")
    plant.kstep[:] = k


def time_steps(venv, actions: np.ndarray, seconds: float, min_steps: int = 3) -> dict:
    """Env-steps per second of `venv` under constant `actions` (module docstring)."""
    n = venv.num_envs
    venv.reset(seed=0)
    for _ in range(WARMUP_STEPS):
        venv.step(actions)
    fast_forward(venv)
    chunk = max(1, CHUNK_SUB_STEPS // n)
    steps, best = 0, 0.0
    start, cpu_start = time.perf_counter(), time.process_time()
    while True:
        begin = time.perf_counter()
        for _ in range(chunk):
            venv.step(actions)
        now = time.perf_counter()
        best = max(best, chunk * n / (now - begin))
        steps += chunk
        if now - start >= seconds and steps >= min_steps:
            break
    rate = steps * n / (now - start)
    return {
        "steps_per_s": rate,
        "best_chunk_steps_per_s": best,
        "vector_steps": steps,
        # below 1 when other processes took the CPU from this one during the window
        "cpu_share": (time.process_time() - cpu_start) / (now - start),
    }


def measure(make, seconds: float) -> dict:
    """Time one env made by `make()`; adds ns per sub-env step, bytes per sub-env and the
    growth of the RSS from before the env was made to the end of its timing."""
    rss_before = rss_bytes()
    venv = make()
    guess = venv.reset(seed=0)[1]["model"][0]["guess"]
    actions = np.tile(np.asarray(guess, dtype=np.float64), (venv.num_envs, 1))
    row = time_steps(venv, actions, seconds)
    row["num_envs"] = venv.num_envs
    row["ns_per_sub_env_step"] = 1e9 / row["steps_per_s"]
    row["bytes_per_sub_env"] = plant_bytes_per_env(venv)
    row["ring_points"] = int(venv.unwrapped._plant.history_length)
    row["rss_growth_bytes"] = rss_bytes() - rss_before
    venv.close()
    return row


def history_scenario(ratio: int) -> dict:
    """Example 1 with h = its unknown's max = its guess = ratio dt (table 2)."""
    d = scenario_to_dict(delay_env.load_scenario("example1"))
    h = ratio * d["dt"]
    d["name"] = f"example1_hmax_{ratio}dt"
    d["params"]["h"] = h
    d["unknown"]["h"] = {"guess": h, "min": 0.0, "max": h}
    # long enough that the timed window, past h_max, rarely meets the episode's end
    d["duration"] = h + 100.0
    return d


def terms_scenario(count: int, nonlinear: bool) -> dict:
    """x' = -x + sum_j a_j x(t - h_j) with `count` distinct delays (table 3), as [[terms]] or
    as one rhs expression. The unknown is h1 (max 2 s, so every count has the same ring)."""
    a = 0.5 / count
    params: dict = {"a0": -1.0, "a": a}
    params.update({f"h{j}": round(0.1 * j, 10) for j in range(1, count + 1)})
    d: dict = {
        "name": f"terms_{count}_{'rhs' if nonlinear else 'linear'}",
        "dt": 1e-3,
        "duration": 20.0,
        "states": 1,
        "inputs": 0,
        "params": params,
        "initial": {"past": [1.0], "x0": [1.0]},
        "unknown": {"h1": {"guess": 0.1, "min": 0.0, "max": 2.0}},
    }
    if nonlinear:
        delayed = " + ".join(f"a * x0(t - h{j})" for j in range(1, count + 1))
        d["rhs"] = [f"a0 * x0 + {delayed}"]
    else:
        d["terms"] = [{"delay": 0.0, "A": [["a0"]]}] + [
            {"delay": f"h{j}", "A": [["a"]]} for j in range(1, count + 1)
        ]
    return d


def make_vec(num_envs: int, scenario=None):
    if scenario is None:
        return lambda: gym.make_vec("delay_env/Example1-v0", num_envs=num_envs)
    return lambda: gym.make_vec("delay_env/DelayID-v0", num_envs=num_envs, scenario=scenario)


def best_of(rows: list[dict]) -> dict:
    """One point's rounds merged: the fastest rates (the least disturbed round), the largest
    RSS growth, and the CPU share of the round with the fastest mean."""
    fastest = max(rows, key=lambda r: r["steps_per_s"])
    merged = dict(fastest)
    merged["best_chunk_steps_per_s"] = max(r["best_chunk_steps_per_s"] for r in rows)
    merged["rss_growth_bytes"] = max(r["rss_growth_bytes"] for r in rows)
    merged["ns_per_sub_env_step"] = 1e9 / merged["steps_per_s"]
    merged["best_chunk_ns"] = 1e9 / merged["best_chunk_steps_per_s"]
    merged["rounds"] = len(rows)
    return merged


TABLES = ("by_num_envs", "by_history", "by_delayed_terms")


def run(seconds: float, repeats: int = 3, quick_n1: bool = True, tables=TABLES) -> dict:
    """The rows of `tables`; every point is measured in `repeats` interleaved rounds."""
    points: list[tuple[str, dict, object]] = [("by_num_envs", {}, make_vec(n)) for n in BATCH_SIZES]
    for ratio in HISTORY_RATIOS:
        for n in (BATCH, 1) if quick_n1 else (BATCH,):
            points.append(
                ("by_history", {"h_max_over_dt": ratio}, make_vec(n, history_scenario(ratio)))
            )
    for count in TERM_COUNTS:
        for nonlinear in (False, True):
            key = {"delayed_terms": count, "form": "rhs" if nonlinear else "terms"}
            points.append(
                ("by_delayed_terms", key, make_vec(BATCH, terms_scenario(count, nonlinear)))
            )
    points = [point for point in points if point[0] in tables]
    rounds: list[list[dict]] = [[] for _ in points]
    for _ in range(max(1, repeats)):
        for measured, (_, _, make) in zip(rounds, points, strict=True):
            measured.append(measure(make, seconds))
    results: dict = {"seconds": seconds, "repeats": max(1, repeats)}
    for table in tables:
        results[table] = [
            {**key, **best_of(measured)}
            for (name, key, _), measured in zip(points, rounds, strict=True)
            if name == table
        ]
    results["load_average"] = list(os.getloadavg())
    return results


def _mib(value: float) -> str:
    return f"{value / (1 << 20):,.1f}"


def _rates(r: dict) -> str:
    """The columns every table shares: rates, ns per sub-env step and the CPU share."""
    return (
        f"{r['steps_per_s']:,.0f} | {r['best_chunk_steps_per_s']:,.0f} | "
        f"{r['ns_per_sub_env_step']:,.0f} | {r['best_chunk_ns']:,.0f} | {r['cpu_share']:.2f}"
    )


RATE_HEADER = "env-steps/s | best chunk | ns/sub-env step | ns, best chunk | CPU share"


def print_tables(results: dict) -> None:
    seconds = results["seconds"]
    print(
        f"## Scaling of the simulation core (about {seconds:g} s of stepping per point, "
        f"best of {results['repeats']} interleaved rounds)"
    )
    print()
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"gymnasium {gym.__version__}, delay_env {delay_env.__version__}, "
        f"{os.cpu_count()} CPUs, {platform.machine()}, load average "
        f"{', '.join(f'{v:.2f}' for v in results['load_average'])} at the end. "
        "CPU share: this process's CPU time / wall time in the timed window of the round kept."
    )
    print()
    for table, printer in (
        ("by_num_envs", _print_by_num_envs),
        ("by_history", _print_by_history),
        ("by_delayed_terms", _print_by_delayed_terms),
    ):
        if table in results:
            printer(results[table])


def _print_by_num_envs(rows: list[dict]) -> None:
    print('### 1. Against N: `gym.make_vec("delay_env/Example1-v0", num_envs=N)`')
    print()
    print(f"| N | {RATE_HEADER} | vector steps | bytes/sub-env | RSS growth (MiB) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['num_envs']} | {_rates(r)} | {r['vector_steps']} | "
            f"{r['bytes_per_sub_env']:,.0f} | {_mib(r['rss_growth_bytes'])} |"
        )
    print()


def _print_by_history(rows: list[dict]) -> None:
    print("### 2. Against h_max/dt: Example 1 with h = h_max = R dt, dt = 1e-3")
    print()
    print(f"| h_max/dt | ring points M | N | {RATE_HEADER} | bytes/sub-env | RSS growth (MiB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['h_max_over_dt']:,} | {r['ring_points']:,} | {r['num_envs']} | {_rates(r)} | "
            f"{r['bytes_per_sub_env']:,.0f} | {_mib(r['rss_growth_bytes'])} |"
        )
    print()


def _print_by_delayed_terms(rows: list[dict]) -> None:
    print(f"### 3. Against delayed terms: x' = -x + sum_j (0.5/T) x(t - 0.1 j), N = {BATCH}")
    print()
    print(f"| T | form | {RATE_HEADER} | ns per delayed value |")
    print("|---|---|---|---|---|---|---|---|")
    base = {r["form"]: r["best_chunk_ns"] for r in rows if r["delayed_terms"] == TERM_COUNTS[0]}
    for r in rows:
        extra = r["delayed_terms"] - TERM_COUNTS[0]
        per_value = f"{(r['best_chunk_ns'] - base[r['form']]) / extra:,.1f}" if extra else "-"
        print(f"| {r['delayed_terms']} | `{r['form']}` | {_rates(r)} | {per_value} |")
    print()
    print(
        "ns per delayed value: (best-chunk ns at T - at T = 1) / (T - 1), the marginal cost of "
        "one more delayed term in a sub-env step."
    )
    print()


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds of stepping a point")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds; best kept")
    parser.add_argument(
        "--tables", default="1,2,3", help="which tables to measure, e.g. 3 or 1,2 (default all)"
    )
    parser.add_argument("--no-n1", action="store_true", help="skip table 2's N = 1 rows")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument(
        "--tables-from", metavar="FILE", help="print the tables of a saved --json output"
    )
    args = parser.parse_args(argv)
    if args.tables_from:
        with open(args.tables_from) as f:
            results = json.load(f)
    else:
        tables = [TABLES[int(i) - 1] for i in args.tables.split(",")]
        results = run(args.seconds, args.repeats, quick_n1=not args.no_n1, tables=tables)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print_tables(results)


if __name__ == "__main__":
    main()
