"""Fixtures for the ``logging_tools`` tests: toy envs and episode runners."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
if str(REPOSITORY_ROOT) not in sys.path:  # the package may not be installed
    sys.path.insert(0, str(REPOSITORY_ROOT))

from logging_toy_envs import TRUTH  # noqa: E402


def constant_policy(step_index: int) -> np.ndarray:
    """A deterministic 'estimate' that moves towards the truth, shape (2,)."""
    return TRUTH + 0.5 * np.exp(-0.05 * step_index) * np.array([1.0, -1.0])


def run_logged_episode(env, seed: int, max_steps: int = 10_000) -> dict:
    """Run one episode and return what the env gave, stacked: the expected log content."""
    observation, _ = env.reset(seed=seed)
    record = {"obs": [], "action": [], "reward": [], "info": [], "initial": observation}
    for step_index in range(max_steps):
        action = constant_policy(step_index)
        observation, reward, terminated, truncated, info = env.step(action)
        record["obs"].append(observation)
        record["action"].append(action)
        record["reward"].append(reward)
        record["info"].append(info)
        if terminated or truncated:
            break
    return record


@pytest.fixture
def log_dir(tmp_path: Path) -> Path:
    directory = tmp_path / "logs"
    return directory
