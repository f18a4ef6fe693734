"""What the private fast path of ``logging_tools.rerun_api`` buys over rerun's public API.

Writes the same short episodes (the series of a delay env: ``obs/t``, ``obs/x``, ``obs/u``,
``action``, ``info/truth``, ...) through ``RrdEpisodeWriter`` once with the fast path and once
with the public path only (``DELAY_ID_RERUN_PUBLIC_API=1``), each in a fresh process, the two
taking turns round by round. Per path it prints the median time of each part of an episode
(``begin``: styling, metadata and blueprint; sending one block of ``--block`` rows of every
series, which the env's thread waits for, and waiting until rerun's threads wrote it;
``finish``) and the native threads the process holds after all its episodes (each finished
recording should leave none). Nothing is asserted::

    python benchmarks/rerun_calls.py [--rounds 3] [--episodes 40] [--block 4096]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

PATHS = {"private fast path": "0", "public API only": "1"}


def layout():
    """The series of a delay env with two unknowns, as ``EpisodeLogger`` lays them out."""
    from logging_tools.series import TIME_SERIES, SeriesSpec

    def spec(name: str, width: int) -> SeriesSpec:
        shape = (width,) if width > 1 else ()
        return SeriesSpec(name, shape, "float64", tuple(f"{name}[{i}]" for i in range(width)))

    widths = {"obs/x": 2, "obs/u": 1, "action": 2, "reward": 1, "info/truth": 2}
    widths.update({"info/residual": 2, "info/error": 2, "info/diverged": 1})
    return (spec(TIME_SERIES, 1), *(spec(name, width) for name, width in widths.items()))


def measure(episodes: int, block: int, directory: Path) -> dict[str, float]:
    """Write ``episodes`` episodes of two blocks each; the median seconds of each part."""
    from logging_tools.rerun_adapter import RrdEpisodeWriter
    from logging_tools.rerun_api import private_bindings
    from logging_tools.series import layout_to_json

    series = layout()
    meta = {"name": "bench", "unknowns": ["h1", "h2"], "time_source": "dt", "dt": 1e-3}
    meta["series"] = layout_to_json(series)
    parts: dict[str, list[float]] = {"begin": [], "send": [], "wait": [], "finish": []}
    rows = np.random.default_rng(0).normal(size=(2 * block, 16))
    for episode in range(episodes):
        path = directory / f"episode{episode}.rrd"
        writer = RrdEpisodeWriter(path, recording_id=f"bench{episode}", recording_name=path.name)
        start = time.perf_counter()
        writer.begin(series, meta)
        parts["begin"].append(time.perf_counter() - start)
        for first in (0, block):
            steps = np.arange(first + 1, first + block + 1, dtype=np.int64)
            columns, offset = [], 0
            for spec in series[1:]:
                columns.append(
                    (spec.name, rows[first : first + block][:, offset:][:, : spec.width])
                )
                offset += spec.width
            start = time.perf_counter()
            writer.write_block(steps * 1e-3, steps, columns)
            sent = time.perf_counter()
            writer.wait()
            parts["send"].append(sent - start)
            parts["wait"].append(time.perf_counter() - sent)
        start = time.perf_counter()
        writer.finish()
        parts["finish"].append(time.perf_counter() - start)
        path.unlink()
    result = {name: float(np.median(times)) for name, times in parts.items()}
    task_directory = Path("/proc/self/task")
    result["threads"] = len(os.listdir(task_directory)) if task_directory.exists() else -1
    result["private"] = private_bindings() is not None
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="processes per path")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per process")
    parser.add_argument("--block", type=int, default=4096, help="rows per block")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.worker:
        with tempfile.TemporaryDirectory() as directory:
            result = measure(arguments.episodes, arguments.block, Path(directory))
        print(json.dumps(result))
        return
    results: dict[str, list[dict[str, float]]] = {name: [] for name in PATHS}
    for _ in range(arguments.rounds):
        for name, public in PATHS.items():
            command = [sys.executable, __file__, "--worker", "--episodes", str(arguments.episodes)]
            command += ["--block", str(arguments.block)]
            environment = {**os.environ, "DELAY_ID_RERUN_PUBLIC_API": public}
            output = subprocess.run(
                command, env=environment, capture_output=True, text=True, check=True
            ).stdout
            results[name].append(json.loads(output.strip().splitlines()[-1]))
    print(
        f"rerun calls: {arguments.rounds} processes per path, {arguments.episodes} episodes of "
        f"2 blocks of {arguments.block} rows (9 series, 16 values per row) each\n"
    )
    print(
        "| path | fast path taken | begin ms / episode | send ms / block | wait ms / block "
        "| finish ms "
        "| native threads after the episodes |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for name, runs in results.items():
        median = {key: float(np.median([run[key] for run in runs])) for key in runs[0]}
        taken = "yes" if all(run["private"] for run in runs) else "no (public)"
        print(
            f"| {name} | {taken} | {median['begin'] * 1e3:.2f} | {median['send'] * 1e3:.2f} "
            f"| {median['wait'] * 1e3:.2f} "
            f"| {median['finish'] * 1e3:.2f} | {median['threads']:.0f} |"
        )
    print("\nTimes: median over all episodes of a process, then over processes.")


if __name__ == "__main__":
    main()
