"""Wall-time overhead of episode logging, and bytes per step of each format.

Runs the same episodes (same seeds, same estimator) without logging and with each sink, in the
same process, several times interleaved, and prints a Markdown table: the best wall time of each
configuration, the time per step, the ratio to no logging (target: at most 1.3 with both sinks),
the same ratio in process CPU time, and the bytes per step of the files. Nothing is asserted.

Uses ``gym.make("delay_env/Example1-v0")`` driven by ``estimators.make("algorithm_a")`` when
those packages import, else a small toy env of the same shape (``--toy`` forces it)::

    python benchmarks/logging_overhead.py [--episodes 3] [--repeats 3] [--flush-every 4096] [--toy]
"""

from __future__ import annotations

import argparse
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
        return self._observation(xdot), -abs(float(action[0]) - 1.0), False, self._k >= self.steps, info


def make_workload(force_toy: bool) -> tuple[str, Callable[[], gym.Env], Callable[[], Any], str | None]:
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


def run_episodes(env: gym.Env, make_estimator: Callable[[], Any], seeds: list[int]) -> int:
    """Run one episode per seed; return the number of steps."""
    steps = 0
    for seed in seeds:
        observation, info = env.reset(seed=seed)
        estimator = make_estimator()
        action = estimator.reset(info["model"], seed=seed) if estimator is not None else np.array([0.8])
        while True:
            observation, _, terminated, truncated, _ = env.step(action)
            steps += 1
            if estimator is not None:
                action = estimator(observation)
            if terminated or truncated:
                break
    return steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--flush-every", type=int, default=4096)
    parser.add_argument("--toy", action="store_true", help="use the toy env even if delay_env imports")
    arguments = parser.parse_args()
    description, make_env, make_estimator, estimator_name = make_workload(arguments.toy)
    seeds = list(range(arguments.episodes))
    run_episodes(make_env(), make_estimator, seeds[:1])  # warm up (compilation, caches)
    best = {name: np.inf for name in CONFIGURATIONS}
    best_cpu = {name: np.inf for name in CONFIGURATIONS}
    sizes: dict[str, int] = {}
    steps = 0
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(arguments.repeats):
            for name, formats in CONFIGURATIONS.items():
                env = make_env()
                if formats is not None:
                    log_dir = Path(scratch) / f"{name.replace(' + ', '_')}_{repeat}"
                    env = EpisodeLogger(
                        env, log_dir, formats, estimator=estimator_name, flush_every=arguments.flush_every
                    )
                start, start_cpu = time.perf_counter(), time.process_time()
                steps = run_episodes(env, make_estimator, seeds)
                env.close()
                best[name] = min(best[name], time.perf_counter() - start)
                best_cpu[name] = min(best_cpu[name], time.process_time() - start_cpu)
                if formats is not None and len(formats) == 2 and repeat == 0:
                    for path in env.files:
                        sizes[path.suffix] = sizes.get(path.suffix, 0) + path.stat().st_size
                        if path.suffix == ".mcap":
                            chunk_bytes, index_bytes = mcap_chunk_and_index_bytes(path)
                            sizes["chunks"] = sizes.get("chunks", 0) + chunk_bytes
                            sizes["indexes"] = sizes.get("indexes", 0) + index_bytes
    baseline = best["no logging"]
    print(f"Logging overhead: {description}; {arguments.episodes} episodes, {steps} steps, "
          f"flush_every={arguments.flush_every}, best of {arguments.repeats}\n")
    print(
        "| configuration | wall time (s) | µs / step | overhead µs / step | ratio to no logging "
        "| CPU ratio | bytes / step |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, formats in CONFIGURATIONS.items():
        seconds = best[name]
        per_step = seconds / steps * 1e6
        extra = (seconds - baseline) / steps * 1e6
        cpu_ratio = best_cpu[name] / best_cpu["no logging"]
        size = "" if formats is None else f"{sum(sizes.get('.' + f, 0) for f in formats) / steps:.1f}"
        print(
            f"| {name} | {seconds:.3f} | {per_step:.2f} | {extra:.2f} | {seconds / baseline:.2f} "
            f"| {cpu_ratio:.2f} | {size} |"
        )
    print(
        f"\nMCAP bytes per step: {sizes.get('chunks', 0) / steps:.1f} in zstd chunks, "
        f"{sizes.get('indexes', 0) / steps:.1f} in message indexes (16 bytes per message), the rest "
        "metadata and summary."
    )
    print(
        "CPU ratio: process CPU time (all threads, rerun's encoders included) over that of no "
        "logging; steadier than wall time on a busy machine."
    )


if __name__ == "__main__":
    main()
