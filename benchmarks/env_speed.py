"""Steps per second of the delay-identification envs beside Gymnasium's CartPole-v1.

Prints one Markdown table: `DelayIdEnv` through ``gym.make("delay_env/Example1-v0")`` beside
``gym.make("CartPole-v1")``, and `DelayIdVectorEnv` through ``gym.make_vec(..., num_envs=N)``
beside CartPole's own vector env (``vectorization_mode="vector_entry_point"``), with the ratios
and the targets (single >= 1.0x CartPole, vector >= 0.5x). Each has a row for Example 1 and
one for a nonlinear right-hand side, the Mackey-Glass scenario through
``gym.make("delay_env/DelayID-v0", scenario="mackey_glass")`` (its generated code called by
the core). Then the accuracy line: |x(10) - exact| on Example 1 at dt = 1e-3 through the same
env.

Every env steps a constant action (the scenario's guess; CartPole pushes right) and is reset
when its episode ends; the time of those resets is counted, as a user's loop would pay it.
Vector rates are env-steps per second (N per vector step). Each env is warmed up first (numba's
compile is cached on disk and excluded). The six measurements are interleaved and repeated
(``--repeats``), and each rate is the best of its repeats, so that a burst of load from other
processes on the machine hurts both sides of a ratio alike. No assertion is made on time:
this is a report, not a test.

    python benchmarks/env_speed.py --seconds 3 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import delay_env

#: targets from the design: the single env at least CartPole's rate, the vector env half of it
TARGET_SINGLE = 1.0
TARGET_VECTOR = 0.5
#: the scenario of the nonlinear rows (Mackey-Glass, a generated right-hand side)
NONLINEAR = "mackey_glass"

REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "example1_exact.json"


def rate_single(env, action, seconds: float, warmup: int = 2000) -> float:
    """Steps per second of a single env under a constant action, resetting at episode ends."""
    env.reset(seed=0)

    def run(count):
        for _ in range(count):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                env.reset()

    run(warmup)
    steps, start = 0, time.perf_counter()
    while True:
        run(500)
        steps += 500
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps / elapsed


def rate_vector(
    venv, actions, seconds: float, episode_steps: int | None, warmup: int = 20
) -> float:
    """Env-steps per second of a vector env (N per call) under constant actions.

    `episode_steps`: reset the whole batch explicitly after that many steps instead of relying
    on autoreset (all sub-envs end together under a constant action, so this is the same work
    as the autoreset step; None relies on the env's own autoreset)."""
    venv.reset(seed=0)
    n = venv.num_envs
    count = 0

    def run(k):
        nonlocal count
        for _ in range(k):
            if episode_steps is not None and count == episode_steps:
                venv.reset()
                count = 0
            venv.step(actions)
            count += 1

    run(warmup)
    steps, start = 0, time.perf_counter()
    while True:
        run(10)
        steps += 10
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps * n / elapsed


def example1_accuracy() -> tuple[float, float]:
    """(|x(10) - exact|, x(10)) through gym.make("delay_env/Example1-v0") at its dt = 1e-3."""
    path = REFERENCE
    if not path.exists():
        raise FileNotFoundError(f"{path}: the exact solution of Example 1 is missing")
    exact = {float(v["t"]): float(v["x"]) for v in json.loads(path.read_text())["values"]}[10.0]
    env = gym.make("delay_env/Example1-v0")
    obs, info = env.reset(seed=0)
    guess = info["model"]["guess"]
    trunc = False
    while not trunc:
        obs, _, _, trunc, _ = env.step(guess)
    env.close()
    return abs(float(obs["x"][0]) - exact), float(obs["x"][0])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds; best kept")
    parser.add_argument("--num-envs", type=int, default=1024, help="N of the vector envs")
    args = parser.parse_args(argv)
    N = args.num_envs

    env = gym.make("delay_env/Example1-v0")
    guess = env.reset(seed=0)[1]["model"]["guess"]
    cart = gym.make("CartPole-v1")
    venv = gym.make_vec("delay_env/Example1-v0", num_envs=N)
    cvenv = gym.make_vec("CartPole-v1", num_envs=N, vectorization_mode="vector_entry_point")
    actions_n = np.tile(guess, (N, 1))
    # a nonlinear right-hand side: generated code, called by the core through its address
    mg_env = gym.make("delay_env/DelayID-v0", scenario=NONLINEAR)
    mg_guess = mg_env.reset(seed=0)[1]["model"]["guess"]
    mg_venv = gym.make_vec("delay_env/DelayID-v0", num_envs=N, scenario=NONLINEAR)
    mg_actions_n = np.tile(mg_guess, (N, 1))
    ours_1 = cart_1 = ours_n = cart_n = mg_1 = mg_n = 0.0
    for _ in range(max(1, args.repeats)):
        ours_1 = max(ours_1, rate_single(env, guess, args.seconds))
        cart_1 = max(cart_1, rate_single(cart, 1, args.seconds))
        mg_1 = max(mg_1, rate_single(mg_env, mg_guess, args.seconds))
        # explicit resets at the episode's end (10,000 steps): see rate_vector
        ours_n = max(ours_n, rate_vector(venv, actions_n, args.seconds, venv.scenario.n_steps))
        cart_n = max(cart_n, rate_vector(cvenv, np.ones(N, dtype=np.int64), args.seconds, None))
        mg_n = max(mg_n, rate_vector(mg_venv, mg_actions_n, args.seconds, mg_venv.scenario.n_steps))
    for e in (env, cart, venv, cvenv, mg_env, mg_venv):
        e.close()

    err, x10 = example1_accuracy()
    mg_single = f'DelayIdEnv `gym.make("delay_env/DelayID-v0", scenario="{NONLINEAR}")`'
    mg_vector = f'DelayIdVectorEnv `gym.make_vec("delay_env/DelayID-v0", scenario="{NONLINEAR}")`'

    def row(name, n, ours, theirs, target):
        ratio = ours / theirs
        met = "yes" if ratio >= target else "no"
        return (
            f"| {name} | {n} | {ours:,.0f} | {theirs:,.0f} | {ratio:.2f}x | "
            f">= {target:.1f}x | {met} |"
        )

    print(f"## Environment speed (best of {args.repeats} x {args.seconds:g} s per measurement)")
    print()
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"gymnasium {gym.__version__}, delay_env {delay_env.__version__}, "
        f"{os.cpu_count()} CPUs, {platform.machine()}"
    )
    print()
    print("| env | N | steps/s | CartPole-v1 steps/s | ratio | target | met |")
    print("|---|---|---|---|---|---|---|")
    print(row('DelayIdEnv `gym.make("delay_env/Example1-v0")`', 1, ours_1, cart_1, TARGET_SINGLE))
    print(row(mg_single, 1, mg_1, cart_1, TARGET_SINGLE))
    print(
        row(
            'DelayIdVectorEnv `gym.make_vec("delay_env/Example1-v0")`',
            N,
            ours_n,
            cart_n,
            TARGET_VECTOR,
        )
    )
    print(row(mg_vector, N, mg_n, cart_n, TARGET_VECTOR))
    print()
    print(
        f"Accuracy: Example 1 at dt = 1e-3 (RK4): |x(10) - exact| = {err:.1e} (x(10) = {x10:.15f})"
    )


if __name__ == "__main__":
    main()
