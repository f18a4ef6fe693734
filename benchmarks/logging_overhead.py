"""Wall-time overhead of episode logging, and bytes per step of each format.

Runs the same episodes (same seeds, same estimator) without logging and with each sink, in the
same process, and prints a Markdown table. The configurations take turns episode by episode, in
a shuffled order each round, so a slower spell of a shared machine falls on all of them alike.
Per configuration: the best time per step, the median over rounds of its ratio to the episode
without logging of the same round (target: at most 1.3 with both sinks) with the quartiles, the
same median ratio in process CPU time, and the bytes per step of the files. Nothing is asserted.

Uses ``gym.make("delay_env/Example1-v0")`` driven by ``estimators.make("algorithm_a")`` when
those packages import, else a small toy env of the same shape (``--toy`` forces it). Each
configuration keeps one env (and one logger) for all its episodes, as a long run would::

    python benchmarks/logging_overhead.py [--rounds 60] [--flush-every 4096] [--toy]
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from logging_tools import EpisodeLogger  # noqa: E402

CONFIGURATIONS: dict[str, tuple[str, ...] | None] = {
    "no logging": None,
    "rrd": ("rrd",),
    "mcap": ("mcap",),
    "rrd + mcap": ("rrd", "mcap"),
}


class ToyDelayEnv(gym.Env):
    """Stand-in with the delay envs' interface: obs ``t``, ``x``, ``xdot`` (1,); action ``h``."""

    def __init__(self, dt: float = 1e-3, duration: float = 10.0) -> None:
        self.dt, self.steps = dt, int(round(duration / dt))
        self.unknowns = ["h"]
        box = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)
        self.observation_space = gym.spaces.Dict({"t": box, "x": box, "xdot": box})
        self.action_space = gym.spaces.Box(0.0, 2.0, (1,), np.float64)

    def log_metadata(self) -> dict[str, Any]:
        return {"scenario": "toy", "unknowns": self.unknowns, "dt": self.dt}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._k, self._x = 0, np.array([1.0])
        return self._observation(np.zeros(1)), {"model": {"dt": self.dt}}

    def _observation(self, xdot):
        return {"t": np.array([self._k * self.dt]), "x": self._x.copy(), "xdot": xdot}

    def step(self, action):
        xdot = -0.5 * self._x
        self._x = self._x + self.dt * xdot
        self._k += 1
        info = {"truth": np.array([1.0]), "residual": xdot - action, "error": action - 1.0}
        return (
            self._observation(xdot),
            -abs(float(action[0]) - 1.0),
            False,
            self._k >= self.steps,
            info,
        )


def make_workload(
    force_toy: bool,
) -> tuple[str, Callable[[], gym.Env], Callable[[], Any], str | None]:
    """(description, env factory, estimator factory or None, estimator name)."""
    if not force_toy:
        try:
            import delay_env  # noqa: F401
            import estimators

            return (
                "delay_env/Example1-v0 with algorithm_a",
                lambda: gym.make("delay_env/Example1-v0"),
                lambda: estimators.make("algorithm_a"),
                "algorithm_a",
            )
        except ImportError:
            pass
    reason = "--toy" if force_toy else "delay_env or estimators not importable"
    return f"toy env ({reason})", ToyDelayEnv, lambda: None, None


def mcap_chunk_and_index_bytes(path: Path) -> tuple[int, int]:
    """Bytes of a finished MCAP file's chunk records and of its message index records."""
    import mcap.reader

    with open(path, "rb") as stream:
        summary = mcap.reader.make_reader(stream).get_summary()
    chunks = sum(index.chunk_length for index in summary.chunk_indexes)
    indexes = sum(index.message_index_length for index in summary.chunk_indexes)
    return chunks, indexes


def run_episode(env: gym.Env, make_estimator: Callable[[], Any], seed: int) -> int:
    """Run one episode; return its number of steps."""
    observation, info = env.reset(seed=seed)
    estimator = make_estimator()
    action = estimator.reset(info["model"], seed=seed) if estimator is not None else np.array([0.8])
    steps = 0
    while True:
        observation, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if estimator is not None:
            action = estimator(observation)
        if terminated or truncated:
            return steps


def run_episodes(env: gym.Env, make_estimator: Callable[[], Any], seeds: list[int]) -> int:
    """Run one episode per seed; return the number of steps."""
    return sum(run_episode(env, make_estimator, seed) for seed in seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=60, help="episodes per configuration")
    parser.add_argument("--flush-every", type=int, default=4096)
    parser.add_argument(
        "--toy", action="store_true", help="use the toy env even if delay_env imports"
    )
    arguments = parser.parse_args()
    description, make_env, make_estimator, estimator_name = make_workload(arguments.toy)
    run_episodes(make_env(), make_estimator, [0])  # warm up (compilation, caches)
    wall: dict[str, list[float]] = {name: [] for name in CONFIGURATIONS}
    cpu: dict[str, list[float]] = {name: [] for name in CONFIGURATIONS}
    sizes: dict[str, int] = {}
    logged_steps = 0
    order = random.Random(0)
    with tempfile.TemporaryDirectory() as scratch:
        envs = {}
        for name, formats in CONFIGURATIONS.items():
            env = make_env()
            if formats is not None:
                log_dir = Path(scratch) / name.replace(" + ", "_")
                env = EpisodeLogger(
                    env,
                    log_dir,
                    formats,
                    estimator=estimator_name,
                    flush_every=arguments.flush_every,
                )
            envs[name] = env
        for round_index in range(arguments.rounds + 1):  # round 0 warms up each logger
            names = list(CONFIGURATIONS)
            order.shuffle(names)
            for name in names:
                env = envs[name]
                start, start_cpu = time.perf_counter(), time.process_time()
                steps = run_episode(env, make_estimator, seed=round_index % 3)
                if round_index:
                    wall[name].append((time.perf_counter() - start) / steps)
                    cpu[name].append((time.process_time() - start_cpu) / steps)
                if CONFIGURATIONS[name] is not None:
                    for path in list(env.files):  # finished at the episode's end
                        if len(CONFIGURATIONS[name]) == 2 and round_index == 1:
                            sizes[path.suffix] = sizes.get(path.suffix, 0) + path.stat().st_size
                            if path.suffix == ".mcap":
                                chunk_bytes, index_bytes = mcap_chunk_and_index_bytes(path)
                                sizes["chunks"] = sizes.get("chunks", 0) + chunk_bytes
                                sizes["indexes"] = sizes.get("indexes", 0) + index_bytes
                            logged_steps = steps
                        path.unlink()  # keeps the scratch space small
                    env.files.clear()
        for env in envs.values():
            env.close()
    baseline_wall = np.array(wall["no logging"])
    baseline_cpu = np.array(cpu["no logging"])
    print(
        f"Logging overhead: {description}; {arguments.rounds} rounds of one episode per "
        f"configuration ({logged_steps} steps each), flush_every={arguments.flush_every}\n"
    )
    print(
        "| configuration | best µs / step | overhead µs / step | ratio to no logging (median) "
        "| quartiles | CPU ratio (median) | bytes / step |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, formats in CONFIGURATIONS.items():
        ratios = np.array(wall[name]) / baseline_wall
        cpu_ratios = np.array(cpu[name]) / baseline_cpu
        low, high = np.quantile(ratios, [0.25, 0.75])
        best = min(wall[name]) * 1e6
        extra = best - min(baseline_wall) * 1e6
        size = (
            ""
            if formats is None
            else f"{sum(sizes.get('.' + f, 0) for f in formats) / logged_steps:.1f}"
        )
        print(
            f"| {name} | {best:.2f} | {extra:.2f} | {np.median(ratios):.2f} | {low:.2f}–{high:.2f} "
            f"| {np.median(cpu_ratios):.2f} | {size} |"
        )
    print(
        f"\nMCAP bytes per step: {sizes.get('chunks', 0) / logged_steps:.1f} in zstd chunks, "
        f"{sizes.get('indexes', 0) / logged_steps:.1f} in message indexes (16 bytes per "
        "message), the rest metadata and summary."
    )
    print(
        "Ratios are per round (each episode over the unlogged episode of the same round), then the "
        "median over rounds; CPU: process CPU time, rerun's own threads included."
    )


if __name__ == "__main__":
    main()
