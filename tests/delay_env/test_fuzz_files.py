"""A mutation fuzzer over scenario files: 1,200 broken variants of the shipped scenarios, each
written to a file and loaded as a user would. The only acceptable outcomes: `ScenarioError` in
one line, or a scenario that loads and then resets and steps (or is refused, still with
`ScenarioError`, for what it lacks)."""

from __future__ import annotations

import random
import re
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from delay_env import DelayIdEnv, ScenarioError, load_scenario

FILES = 1200
BENCHMARK_SCENARIOS = Path(__file__).parents[2] / "benchmarks" / "scenarios"

#: values a mutation puts where a number was
ODD_VALUES = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "1e-320",
    "12345678901234567890123",
    '"abc"',
    "true",
    "[]",
    "[[]]",
    "{}",
    '"-"',
    '"h"',
    "0x10",
    "1_000",
    "[1, [2]]",
    "{ mean = 1 }",
    '"" ',
    "[" * 40 + "]" * 40,
]


def seeds() -> list[str]:
    folder = resources.files("delay_env").joinpath("scenarios")
    texts = [f.read_text(encoding="utf-8") for f in folder.iterdir() if f.name.endswith(".toml")]
    texts += [p.read_text(encoding="utf-8") for p in sorted(BENCHMARK_SCENARIOS.glob("*.toml"))]
    return texts


def mutate(text: str, rng: random.Random) -> str | bytes:
    lines = text.splitlines()
    kind = rng.randrange(10)
    if kind == 0 and lines:  # drop a line
        del lines[rng.randrange(len(lines))]
    elif kind == 1 and lines:  # repeat a line (a duplicate key or table)
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    elif kind == 2:  # an odd value for a number
        numbers = list(re.finditer(r"(?<![\w.])-?\d+(\.\d+)?(e-?\d+)?", text))
        if numbers:
            m = rng.choice(numbers)
            return text[: m.start()] + rng.choice(ODD_VALUES) + text[m.end() :]
    elif kind == 3 and lines:  # a key renamed
        i = rng.randrange(len(lines))
        lines[i] = re.sub(r"^(\s*)(\w+)", lambda m: m.group(1) + m.group(2)[::-1], lines[i])
    elif kind == 4:  # cut short
        return text[: rng.randrange(len(text) + 1)]
    elif kind == 5:  # bytes that are not UTF-8
        data = bytearray(text.encode())
        for _ in range(rng.randrange(1, 4)):
            data.insert(rng.randrange(len(data) + 1), rng.randrange(128, 256))
        return bytes(data)
    elif kind == 6 and lines:  # a string where a name was
        i = rng.randrange(len(lines))
        lines[i] = lines[i].replace('"', "", 1)
    elif kind == 7:  # brackets
        i = rng.randrange(len(text) + 1)
        return text[:i] + rng.choice(["[", "]", "[[", "]]", "{", "}", "[" * 5000]) + text[i:]
    elif kind == 8 and lines:  # a line swapped with another
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    else:  # two mutations
        first = mutate(text, rng)
        return mutate(first, rng) if isinstance(first, str) else first
    return "\n".join(lines) + "\n"


def test_mutated_scenario_files_load_cleanly_or_fail_in_one_line(tmp_path):
    rng = random.Random(20261218)
    texts = seeds()
    outcomes = {"error": 0, "stepped": 0, "refused": 0}
    for k in range(FILES):
        variant = mutate(rng.choice(texts), rng)
        while isinstance(variant, str) and rng.random() < 0.3:
            variant = mutate(variant, rng)
        path = tmp_path / f"fuzz{k}.toml"
        if isinstance(variant, bytes):
            path.write_bytes(variant)
        else:
            path.write_text(variant, encoding="utf-8")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                sc = load_scenario(path)
            except ScenarioError as exc:
                assert len(str(exc).splitlines()) == 1, (k, str(exc))
                outcomes["error"] += 1
                continue
            try:
                env = DelayIdEnv(sc)
            except ScenarioError as exc:  # what it lacks to be simulated, or memory
                assert len(str(exc).splitlines()) == 1, (k, str(exc))
                outcomes["refused"] += 1
                continue
            obs, info = env.reset(seed=k)
            action = (env.action_space.low + env.action_space.high) / 2
            for _ in range(3):
                obs, reward, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            assert np.isfinite(reward)
            outcomes["stepped"] += 1
    assert sum(outcomes.values()) == FILES
    assert outcomes["error"] > FILES // 3 and outcomes["stepped"] > FILES // 10, outcomes
