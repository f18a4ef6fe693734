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
other processes on a shared machine. No assertion is made on time: this is a report.

    python benchmarks/scaling.py [--seconds 1] [--json]
    python benchmarks/scaling.py --tables-from saved.json   # the tables of a --json run
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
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


def peak_rss_bytes() -> int:
    """The process's peak resident set size so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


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
    start = time.perf_counter()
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
    return {"steps_per_s": rate, "best_chunk_steps_per_s": best, "vector_steps": steps}


def measure(make, seconds: float) -> dict:
    """Time one env made by `make()`; adds ns per sub-env step, bytes per sub-env and the
    growth of the peak RSS from before the env was made."""
    rss_before = peak_rss_bytes()
    venv = make()
    guess = venv.reset(seed=0)[1]["model"][0]["guess"]
    actions = np.tile(np.asarray(guess, dtype=np.float64), (venv.num_envs, 1))
    row = time_steps(venv, actions, seconds)
    row["num_envs"] = venv.num_envs
    row["ns_per_sub_env_step"] = 1e9 / row["steps_per_s"]
    row["bytes_per_sub_env"] = plant_bytes_per_env(venv)
    row["ring_points"] = int(venv.unwrapped._plant.history_length)
    row["peak_rss_growth_bytes"] = peak_rss_bytes() - rss_before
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


def run(seconds: float, quick_n1: bool = True) -> dict:
    """All three tables' rows."""
    by_n = [measure(make_vec(n), seconds) for n in BATCH_SIZES]
    by_history = []
    for ratio in HISTORY_RATIOS:
        for n in (BATCH, 1) if quick_n1 else (BATCH,):
            row = measure(make_vec(n, history_scenario(ratio)), seconds)
            by_history.append({"h_max_over_dt": ratio, **row})
    by_terms = []
    for count in TERM_COUNTS:
        for nonlinear in (False, True):
            row = measure(make_vec(BATCH, terms_scenario(count, nonlinear)), seconds)
            by_terms.append(
                {"delayed_terms": count, "form": "rhs" if nonlinear else "terms", **row}
            )
    return {
        "seconds": seconds,
        "load_average": list(os.getloadavg()),
        "by_num_envs": by_n,
        "by_history": by_history,
        "by_delayed_terms": by_terms,
    }


def _mib(value: float) -> str:
    return f"{value / (1 << 20):,.1f}"


def print_tables(results: dict) -> None:
    seconds = results["seconds"]
    print(f"## Scaling of the simulation core (about {seconds:g} s of stepping per point)")
    print()
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"gymnasium {gym.__version__}, delay_env {delay_env.__version__}, "
        f"{os.cpu_count()} CPUs, {platform.machine()}, load average "
        f"{', '.join(f'{v:.2f}' for v in results['load_average'])} at the end"
    )
    print()
    print('### 1. Against N: `gym.make_vec("delay_env/Example1-v0", num_envs=N)`')
    print()
    print(
        "| N | env-steps/s | best chunk | ns/sub-env step | vector steps | "
        "bytes/sub-env | peak RSS growth (MiB) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in results["by_num_envs"]:
        print(
            f"| {r['num_envs']} | {r['steps_per_s']:,.0f} | {r['best_chunk_steps_per_s']:,.0f} | "
            f"{r['ns_per_sub_env_step']:,.0f} | {r['vector_steps']} | "
            f"{r['bytes_per_sub_env']:,.0f} | {_mib(r['peak_rss_growth_bytes'])} |"
        )
    print()
    print("### 2. Against h_max/dt: Example 1 with h = h_max = R dt, dt = 1e-3")
    print()
    print(
        "| h_max/dt | ring points M | N | env-steps/s | best chunk | ns/sub-env step | "
        "bytes/sub-env | peak RSS growth (MiB) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in results["by_history"]:
        print(
            f"| {r['h_max_over_dt']:,} | {r['ring_points']:,} | {r['num_envs']} | "
            f"{r['steps_per_s']:,.0f} | {r['best_chunk_steps_per_s']:,.0f} | "
            f"{r['ns_per_sub_env_step']:,.0f} | {r['bytes_per_sub_env']:,.0f} | "
            f"{_mib(r['peak_rss_growth_bytes'])} |"
        )
    print()
    print(f"### 3. Against delayed terms: x' = -x + sum_j (0.5/T) x(t - 0.1 j), N = {BATCH}")
    print()
    print("| T | form | env-steps/s | best chunk | ns/sub-env step | ns per delayed value |")
    print("|---|---|---|---|---|---|")
    base = {
        r["form"]: r["ns_per_sub_env_step"]
        for r in results["by_delayed_terms"]
        if r["delayed_terms"] == TERM_COUNTS[0]
    }
    for r in results["by_delayed_terms"]:
        extra = r["delayed_terms"] - TERM_COUNTS[0]
        per_value = f"{(r['ns_per_sub_env_step'] - base[r['form']]) / extra:,.1f}" if extra else "-"
        print(
            f"| {r['delayed_terms']} | `{r['form']}` | {r['steps_per_s']:,.0f} | "
            f"{r['best_chunk_steps_per_s']:,.0f} | {r['ns_per_sub_env_step']:,.0f} | "
            f"{per_value} |"
        )
    print()
    print(
        "ns per delayed value: (ns at T - ns at T = 1) / (T - 1), the marginal cost of one more "
        "delayed term in a sub-env step."
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds of stepping a point")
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
        results = run(args.seconds, quick_n1=not args.no_n1)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print_tables(results)


if __name__ == "__main__":
    main()
