"""Compile and load times as a user sees them: each measurement in a fresh Python process.

Prints one Markdown table (``--json``: one JSON object instead). Every measurement runs
``python -c ...`` in a new process whose ``NUMBA_CACHE_DIR`` (numba's cache of the core
kernels) and ``DELAY_ID_CACHE_DIR`` (the generated code of the nonlinear right-hand sides,
`delay_env.compiled_rhs`) point into a temporary directory, so that a cold case is really cold
and the user's own caches are neither read nor written. Times are the wall seconds of the whole
process, interpreter start and imports included (a baseline row, ``python -c 'import
delay_env, gymnasium'``, says how much of each that is).

- ``delay-id demo`` (``--log-dir`` in the temporary directory): first with both caches empty
  (it compiles the simulation core and the estimators), then again with them filled;
  ``--skip-demo`` leaves it out. A cold demo that runs longer than ``--demo-timeout`` seconds
  is stopped and reported as such; another run then finishes filling the caches (its seconds
  are printed below the table) before the cached run.
- Per built-in scenario: ``gym.make("delay_env/DelayID-v0", scenario=NAME)``, a reset and 10
  steps. A warm-up run of all of them first fills the temporary core cache; then each scenario
  runs with an empty generated-code directory of its own (cold: only its generated code is
  compiled) and again with it filled (cached: best of ``--repeats``).
- Per nonlinear scenario: `delay_env.nonlinear.compile_nonlinear` alone, its ``.seconds``
  (import and numba compile of the generated module, process start excluded), cold and cached.

Targets: a cached scenario loads in <= 0.5 s (judged on the cached wall time); the cold demo
takes <= 20 s end to end; a new structure compiles "in seconds" (judged as the cold
``compile_nonlinear`` seconds <= 5). Nothing is asserted: a report.

    python benchmarks/compile_time.py [--skip-demo] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCENARIOS = ("example1", "example2", "example3", "mackey_glass", "hutchinson", "saturation")
NONLINEAR = ("mackey_glass", "hutchinson", "saturation")

#: targets (seconds)
TARGET_CACHED_LOAD = 0.5
TARGET_COLD_DEMO = 20.0
TARGET_NEW_STRUCTURE = 5.0

BASELINE = "import delay_env, gymnasium"

#: make, reset and 10 steps; prints the seconds after the imports
ENV_CHILD = """
import json, time
import gymnasium as gym
import delay_env
start = time.perf_counter()
env = gym.make("delay_env/DelayID-v0", scenario={name!r})
obs, info = env.reset(seed=0)
guess = info["model"]["guess"]
for _ in range(10):
    env.step(guess)
env.close()
print(json.dumps({{"inside": time.perf_counter() - start}}))
"""

#: compile_nonlinear alone; prints its .seconds
COMPILE_CHILD = """
import json
from delay_env import load_scenario
from delay_env.nonlinear import compile_nonlinear
compiled = compile_nonlinear(load_scenario({name!r}).nonlinear)
print(json.dumps({{"inside": compiled.seconds}}))
"""


def run_child(args: list[str], numba_dir: Path, generated_dir: Path, cwd: Path, timeout: float):
    """Run `args` in a fresh process with the caches pointed at the temporary directories:
    (wall seconds, completed process), the process None when it ran out of `timeout`."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(numba_dir), DELAY_ID_CACHE_DIR=str(generated_dir))
    start = time.perf_counter()
    try:
        done = subprocess.run(
            args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return time.perf_counter() - start, None
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:3])} ... failed:\n{done.stderr[-2000:]}")
    return wall, done


def inside_seconds(done) -> float:
    """The seconds a child printed as its last line (``{"inside": s}``)."""
    return float(json.loads(done.stdout.strip().splitlines()[-1])["inside"])


def measure_demo(root: Path, numba_dir: Path, timeout: float, finish_timeout: float) -> dict:
    """Wall seconds of ``delay-id demo``: with empty caches, then with them filled. A cold run
    stopped after `timeout` is followed by an unmeasured one that finishes filling the caches
    (numba keeps what it had compiled; its seconds are in ``finish``), so that the cached run
    is cached."""
    generated = root / "demo-generated"
    args = [sys.executable, "-m", "estimators.cli", "demo", "--log-dir", str(root / "runs")]
    wall, done = run_child(args, numba_dir, generated, root, timeout)
    result = {"cold": None if done is None else wall, "finish": None}
    if done is None:
        result["finish"] = run_child(args, numba_dir, generated, root, finish_timeout)[0]
    wall, done = run_child(args, numba_dir, generated, root, timeout)
    result["cached"] = None if done is None else wall
    result["cached_said_compiling"] = done is not None and "compiling the simulation" in done.stderr
    return result


def measure_scenarios(root: Path, numba_dir: Path, repeats: int, timeout: float) -> dict:
    """Per scenario: make + reset + 10 steps cold (empty generated code, warm core) and cached
    (best of `repeats`), wall and inside the process; compile_nonlinear cold and cached."""
    code = {name: ENV_CHILD.format(name=name) for name in SCENARIOS}
    warmup_start = time.perf_counter()
    for name in SCENARIOS:  # fills the core cache (and a generated-code folder not used again)
        run_child([sys.executable, "-c", code[name]], numba_dir, root / "warmup", root, timeout)
    results = {"warmup_seconds": time.perf_counter() - warmup_start}
    for name in SCENARIOS:
        generated = root / f"generated-{name}"
        args = [sys.executable, "-c", code[name]]
        wall, done = run_child(args, numba_dir, generated, root, timeout)
        row = {"cold": wall, "cold_inside": inside_seconds(done)}
        cached = [run_child(args, numba_dir, generated, root, timeout) for _ in range(repeats)]
        row["cached"] = min(wall for wall, _ in cached)
        row["cached_inside"] = min(inside_seconds(done) for _, done in cached)
        if name in NONLINEAR:
            generated = root / f"compile-{name}"
            args = [sys.executable, "-c", COMPILE_CHILD.format(name=name)]
            row["compile_cold"] = inside_seconds(
                run_child(args, numba_dir, generated, root, timeout)[1]
            )
            row["compile_cached"] = min(
                inside_seconds(run_child(args, numba_dir, generated, root, timeout)[1])
                for _ in range(repeats)
            )
        results[name] = row
    return results


def measure_baseline(root: Path, numba_dir: Path, repeats: int, timeout: float) -> dict:
    """Wall seconds of ``python -c 'import delay_env, gymnasium'``: first and best of the rest."""
    args = [sys.executable, "-c", BASELINE]
    walls = [
        run_child(args, numba_dir, root / "baseline", root, timeout)[0] for _ in range(1 + repeats)
    ]
    return {"first": walls[0], "best": min(walls[1:])}


def seconds(value: float | None, timeout: float) -> str:
    return f"> {timeout:.0f} (stopped)" if value is None else f"{value:.2f}"


def table(results: dict, args) -> str:
    """The Markdown report of `results`."""

    def met(ok: bool) -> str:
        return "yes" if ok else "no"

    base = results["baseline"]
    lines = [
        "## Compile and load times (each in a fresh process, temporary caches)",
        "",
        f"Python {platform.python_version()}, {os.cpu_count()} CPUs (shared with other work), "
        f"{platform.machine()}; 1-minute load average {results['load_before']:.2f} before, "
        f"{results['load_after']:.2f} after. Wall seconds of the whole process (interpreter "
        f"start and imports included); cached: best of {args.repeats}.",
        "",
        "| what | cold s | cached s | target | met? |",
        "|---|---|---|---|---|",
        f'| baseline: `python -c "{BASELINE}"` | {base["first"]:.2f} | {base["best"]:.2f} '
        "| - | - |",
    ]
    demo = results.get("demo")
    if demo is not None:
        cold = demo["cold"]
        lines.append(
            f"| first `delay-id demo` (empty caches), then again | "
            f"{seconds(cold, args.demo_timeout)} | {seconds(demo['cached'], args.demo_timeout)} "
            f"| cold <= {TARGET_COLD_DEMO:.0f} s | "
            f"{met(cold is not None and cold <= TARGET_COLD_DEMO)} |"
        )
    for name in SCENARIOS:
        row = results["scenarios"][name]
        lines.append(
            f'| `gym.make("delay_env/DelayID-v0", scenario="{name}")`, reset, 10 steps | '
            f"{row['cold']:.2f} | {row['cached']:.2f} | cached <= {TARGET_CACHED_LOAD} s | "
            f"{met(row['cached'] <= TARGET_CACHED_LOAD)} |"
        )
        if name in NONLINEAR:
            lines.append(
                f"| `compile_nonlinear` of {name} (`.seconds`, in-process) | "
                f"{row['compile_cold']:.2f} | {row['compile_cached']:.3f} | "
                f"cold <= {TARGET_NEW_STRUCTURE:.0f} s | "
                f"{met(row['compile_cold'] <= TARGET_NEW_STRUCTURE)} |"
            )
    if demo is not None and demo["finish"] is not None:
        lines += [
            "",
            f"The cold demo was stopped after {args.demo_timeout:.0f} s; a second run that "
            f"finished the compile (numba had kept what it had compiled) took "
            f"{demo['finish']:.0f} s more: the cold demo takes up to about "
            f"{args.demo_timeout + demo['finish']:.0f} s here (an over-estimate: the compile "
            "the stop cut short is done again).",
        ]
    inside = ", ".join(
        f"{name} {results['scenarios'][name]['cold_inside']:.2f} / "
        f"{results['scenarios'][name]['cached_inside']:.2f}"
        for name in SCENARIOS
    )
    lines += [
        "",
        "Scenario rows: cold = an empty generated-code cache with the core kernels cached (only "
        "the scenario's own generated code compiles; the linear examples have none). The same "
        "after the imports (make + reset + 10 steps inside the process, cold / cached s): "
        f"{inside}. Warm-up run of the six scenarios that filled the core cache: "
        f"{results['scenarios']['warmup_seconds']:.0f} s"
        + (" (after the demo had compiled the core)." if demo is not None else "."),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-demo", action="store_true", help="leave the demo rows out")
    parser.add_argument("--repeats", type=int, default=3, help="cached runs; best kept (3)")
    parser.add_argument(
        "--demo-timeout", type=float, default=240.0, help="stop a demo run after this (240 s)"
    )
    parser.add_argument(
        "--timeout", type=float, default=900.0, help="stop any other run after this (900 s)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    repeats = max(1, args.repeats)

    results: dict = {"load_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="delay-id-compile-time-") as tmp:
        root = Path(tmp)
        numba_dir = root / "numba"
        if not args.skip_demo:  # first: it needs the core cache empty
            results["demo"] = measure_demo(root, numba_dir, args.demo_timeout, args.timeout)
        results["scenarios"] = measure_scenarios(root, numba_dir, repeats, args.timeout)
        results["baseline"] = measure_baseline(root, numba_dir, repeats, args.timeout)
    results["load_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(table(results, args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
