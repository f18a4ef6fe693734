"""Gymnasium environments for on-line delay identification in time-delay systems.

The plants of Drakunov, Perruquetti, Richard and Belkoura, "Delay identification in time-delay
systems using variable structure observers" (Annual Reviews in Control 30(2), 2006): discrete
(17), per-equation (44), time-varying (22) and distributed (18, 21) delays with a known forcing
(Remark 1), described by scenario files (``docs/scenarios.md``).

Importing the package registers ``delay_env/Example1-v0``, ``delay_env/Example2-v0``,
``delay_env/Example3-v0``, ``delay_env/DelayID-v0`` (kwarg ``scenario=``) and
``delay_env/Recorded-v0`` (kwargs ``scenario=`` a model, ``data=`` a data file: measured
samples instead of a simulation); each has a ``vector_entry_point``, so
``gym.make_vec(id, num_envs=N)`` gives the native batched env.
"""

from __future__ import annotations

from .data_files import DataError
from .env import DelayIdEnv
from .plant import Plant, Trajectory, simulate
from .recorded_env import RecordedEnv, RecordedVectorEnv
from .recording import Recording, load_recording
from .registration import ENV_IDS, RECORDED_ENV_ID, register_envs
from .scenario import ScenarioError, list_builtin_scenarios, load_scenario, scenario_to_dict
from .scenario_types import Scenario
from .signals import InputSignal
from .vector_env import DelayIdVectorEnv

__all__ = [
    "DataError",
    "DelayIdEnv",
    "DelayIdVectorEnv",
    "InputSignal",
    "RecordedEnv",
    "RecordedVectorEnv",
    "Recording",
    "load_recording",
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
    "RECORDED_ENV_ID",
]

__version__ = "0.1.0"

register_envs()
