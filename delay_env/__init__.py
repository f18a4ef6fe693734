"""Gymnasium environments for on-line delay identification in time-delay systems.

The plants of Drakunov, Perruquetti, Richard and Belkoura, "Delay identification in time-delay
systems using variable structure observers" (Annual Reviews in Control 30(2), 2006): discrete
(17), per-equation (44), time-varying (22) and distributed (18, 21) delays with a known forcing
(Remark 1), described by scenario files (``SCENARIOS.md``).

Importing the package registers ``delay_env/Example1-v0``, ``delay_env/Example2-v0``,
``delay_env/Example3-v0`` and ``delay_env/DelayID-v0`` (kwarg ``scenario=``); each has a
``vector_entry_point``, so ``gym.make_vec(id, num_envs=N)`` gives the native batched env.
"""

from __future__ import annotations

import gymnasium as gym

from .env import DelayIdEnv
from .plant import Plant, Trajectory, simulate
from .scenario import ScenarioError, list_builtin_scenarios, load_scenario, scenario_to_dict
from .scenario_types import Scenario
from .signals import InputSignal
from .vector_env import DelayIdVectorEnv

__all__ = [
    "DelayIdEnv",
    "DelayIdVectorEnv",
    "InputSignal",
    "Plant",
    "Scenario",
    "ScenarioError",
    "Trajectory",
    "list_builtin_scenarios",
    "load_scenario",
    "register_envs",
    "scenario_to_dict",
    "simulate",
    "ENV_IDS",
]

__version__ = "0.1.0"

#: registered ids and their built-in scenario (None: the ``scenario`` kwarg is required)
ENV_IDS = {
    "delay_env/Example1-v0": "example1",
    "delay_env/Example2-v0": "example2",
    "delay_env/Example3-v0": "example3",
    "delay_env/DelayID-v0": None,
}


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    for env_id, scenario in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="delay_env.env:DelayIdEnv",
            vector_entry_point="delay_env.vector_env:DelayIdVectorEnv",
            kwargs={} if scenario is None else {"scenario": scenario},
        )


register_envs()
