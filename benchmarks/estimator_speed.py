"""Steps per second of the sliding-mode estimators beside the env step they follow.

The policy loop of the design, ``obs = env.step(estimate); estimate = est(obs)``, runs with the
env and the estimator timed separately inside the same loop (`time.perf_counter` around each
call), so both rates come from the same steps under the same machine load:

- single: ``gym.make("delay_env/Example1-v0")`` (N = 1, a user's loop through the wrappers)
  and the estimator fed that env's unbatched observation;
- batched: ``gym.make_vec(..., num_envs=1024)`` (the native `DelayIdVectorEnv`) and one
  estimator over the whole batch. Rates are sub-env steps per second (N per call).

The ratio is estimator steps/s divided by env steps/s; the target is a ratio >= 1 for the
batched estimator: its step costs no more than the env step it follows. Both are compiled loops
over the batch on one thread (the vector env's threaded step, ``parallel=True``, is off by
default and not used here).
Estimators run with their default parameters on the paper's Examples 1, 2 and 3 (and
``distributed`` on the distributed-kernel quality family, ``algorithm_a`` on the nonlinear
Mackey-Glass scenario through ``gym.make("delay_env/DelayID-v0", scenario="mackey_glass")``).

Each measurement starts with a warm-up chunk of steps (numba's compile caches are on disk; the
first call loads them), then times chunks of ``--steps`` steps (``--steps-batched`` at
N = 1024) for ``--seconds`` (at least ``--min-chunks`` of them), resetting env and estimator,
untimed, when an episode has no room left; each rate is the best chunk's (best of k, k in the
table), so that bursts of load from other processes on a shared machine count as little as
possible. Nothing is asserted: a report.

    python benchmarks/estimator_speed.py [--seconds 2] [--steps 300] [--steps-batched 30]

The table is printed and written to ``benchmarks/results/estimator_speed.md`` (``--out``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import delay_env  # noqa: E402
import estimators  # noqa: E402
from delay_env import DelayIdVectorEnv, load_scenario  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "results" / "estimator_speed.md"

ESTIMATORS = ("algorithm_a", "algorithm_b", "algorithm_c")
KERNEL_ESTIMATORS = ("distributed",)
#: the estimator of the nonlinear row (the laws built on linear terms refuse an rhs)
NONLINEAR_ESTIMATORS = ("algorithm_a",)

#: (label, env id or None, scenario, estimators run on it) measured
CASES = (
    ("Example 1", "delay_env/Example1-v0", "example1", ESTIMATORS),
    ("Example 2", "delay_env/Example2-v0", "example2", ESTIMATORS),
    ("Example 3", "delay_env/Example3-v0", "example3", ESTIMATORS),
    (
        "distributed kernel",
        None,
        str(HERE / "scenarios" / "quality_distributed.toml"),
        KERNEL_ESTIMATORS,
    ),
    ("Mackey-Glass", None, "mackey_glass", NONLINEAR_ESTIMATORS),
)

#: the batch target: estimator steps/s >= env steps/s
TARGET = 1.0


def make_env(env_id, scenario, num_envs: int):
    if num_envs == 1:
        if env_id is not None:
            return gym.make(env_id)
        return gym.make("delay_env/DelayID-v0", scenario=scenario)
    if env_id is not None:
        return gym.make_vec(env_id, num_envs=num_envs)
    return DelayIdVectorEnv(num_envs, scenario)


def timed_chunk(env, est, estimate, steps: int):
    """`steps` policy-loop steps, env and estimator timed apart: (estimate, env s, est s)."""
    clock = time.perf_counter
    t_env = t_est = 0.0
    for _ in range(steps):
        t0 = clock()
        obs, *_ = env.step(estimate)
        t1 = clock()
        estimate = est(obs)
        t2 = clock()
        t_env += t1 - t0
        t_est += t2 - t1
    return estimate, t_env, t_est


def measure(
    env_id, scenario, estimator: str, num_envs: int, steps: int, seconds: float, min_chunks: int
) -> tuple[float, float, int]:
    """Best-chunk (env steps/s, estimator steps/s) in sub-env steps per second, and the number
    of chunks timed: after a warm-up chunk, chunks of `steps` steps run until `seconds` have
    passed and at least `min_chunks` were timed; env and estimator are reset (untimed) when
    the episode has no room for the next chunk."""
    sc = load_scenario(scenario)
    env = make_env(env_id, scenario, num_envs)
    est = estimators.make(estimator)
    steps = max(1, min(steps, (sc.n_steps - 1) // 2))
    episode = 0

    def reset():
        obs, info = env.reset(seed=episode)
        return est.reset(list(info["model"]) if num_envs > 1 else info["model"], seed=episode)

    estimate = reset()
    estimate, _, _ = timed_chunk(env, est, estimate, steps)  # warm-up (compile caches)
    done = steps
    best_env = best_est = 0.0
    chunks = 0
    start = time.perf_counter()
    while chunks < min_chunks or time.perf_counter() - start < seconds:
        if done + steps > sc.n_steps - 1:
            episode += 1
            estimate, done = reset(), 0
        estimate, t_env, t_est = timed_chunk(env, est, estimate, steps)
        done += steps
        chunks += 1
        best_env = max(best_env, steps * num_envs / t_env)
        best_est = max(best_est, steps * num_envs / t_est)
    env.close()
    return best_env, best_est, chunks


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--seconds",
        type=float,
        default=2.0,
        help="seconds of timed chunks per measurement (2); the best chunk counts",
    )
    parser.add_argument("--min-chunks", type=int, default=5, help="at least this many chunks (5)")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per chunk, N = 1")
    parser.add_argument(
        "--steps-batched", type=int, default=30, help="timed steps per chunk, N = --num-envs"
    )
    parser.add_argument("--num-envs", type=int, default=1024, help="batch size (1024)")
    parser.add_argument(
        "--out", default=str(DEFAULT_OUT), help="Markdown file to write the table to ('-': none)"
    )
    args = parser.parse_args(argv)
    N = args.num_envs

    rows = []
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    for label, env_id, scenario, names in CASES:
        for name in names:
            for n, steps in ((1, args.steps), (N, args.steps_batched)):
                env_rate, est_rate, chunks = measure(
                    env_id, scenario, name, n, steps, args.seconds, args.min_chunks
                )
                rows.append((label, name, n, env_rate, est_rate, chunks))
                print(
                    f"  {label:<18} {name:<12} N={n:<5} env {env_rate:12,.0f}/s  "
                    f"estimator {est_rate:12,.0f}/s",
                    file=sys.stderr,
                    flush=True,
                )
    total = time.perf_counter() - start

    out = [
        "## Estimator speed (default parameters; best chunk of each measurement)",
        "",
        f"Python {platform.python_version()}, numpy {np.__version__}, gymnasium "
        f"{gym.__version__}, delay_env {delay_env.__version__}, {os.cpu_count()} CPUs "
        f"(shared with other work), {platform.machine()}. Sub-env steps per second; env and "
        f"estimator timed in the same loop. Ratio = estimator / env: >= {TARGET:.1f} means the "
        f"estimator step costs no more than the env step it follows (the target at N = {N}).",
        "",
        "| scenario | estimator | N | env steps/s | estimator steps/s | ratio | target met "
        "| chunks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, name, n, env_rate, est_rate, chunks in rows:
        ratio = est_rate / env_rate
        met = ("yes" if ratio >= TARGET else "no") if n > 1 else "-"
        out.append(
            f"| {label} | `{name}` | {n} | {env_rate:,.0f} | {est_rate:,.0f} | "
            f"{ratio:.2f}x | {met} | {chunks} |"
        )
    out += [
        "",
        f"Steps per timed chunk: {args.steps} (N = 1), {args.steps_batched} "
        f"(N = {N}); {args.seconds:g} s of chunks per measurement (at least "
        f"{args.min_chunks}); wall time {total:.0f} s; 1-minute load average "
        f"{load_before:.1f} before, {os.getloadavg()[0]:.1f} after.",
    ]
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
