"""The environment ids and their entry points.

``delay_env/Example1-v0`` ... ``Example3-v0`` simulate the paper's examples, ``DelayID-v0`` any
scenario (kwarg ``scenario=``), ``Recorded-v0`` steps recorded data (kwargs ``scenario=`` the
model and ``data=`` the file). A scenario whose ``[data]`` table names a data file is recorded
data wherever it is given: ``DelayID-v0`` then makes the recorded environment too.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "RECORDED_ENV_ID", "make_env", "make_vector_env", "register_envs"]

#: the simulated environments' ids and their built-in scenario (None: ``scenario=`` required)
ENV_IDS = {
    "delay_env/Example1-v0": "example1",
    "delay_env/Example2-v0": "example2",
    "delay_env/Example3-v0": "example3",
    "delay_env/DelayID-v0": None,
}
#: the recorded-data environment's id (kwargs ``scenario=`` the model, ``data=`` the file)
RECORDED_ENV_ID = "delay_env/Recorded-v0"


def make_env(scenario=None, data=None, **kwargs) -> gym.Env:
    """`RecordedEnv` for data (``data=`` or a model with ``[data]``), else `DelayIdEnv`."""
    from .env import DelayIdEnv, resolve_scenario

    sc = resolve_scenario(scenario)
    if data is not None or sc.data is not None:
        from .recorded_env import RecordedEnv  # reads files with pandas: only for data

        return RecordedEnv(sc, data, **kwargs)
    return DelayIdEnv(sc, **kwargs)


def make_vector_env(num_envs: int = 1, scenario=None, data=None, **kwargs):
    """`RecordedVectorEnv` for data, else `DelayIdVectorEnv` (as `make_env`)."""
    from .env import resolve_scenario
    from .vector_env import DelayIdVectorEnv

    sc = resolve_scenario(scenario)
    if data is not None or sc.data is not None:
        from .recorded_env import RecordedVectorEnv

        return RecordedVectorEnv(num_envs, sc, data, **kwargs)
    return DelayIdVectorEnv(num_envs, sc, **kwargs)


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    for env_id, scenario in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        if scenario is None:  # any scenario, recorded data included
            entry = "delay_env.registration:make_env"
            vector = "delay_env.registration:make_vector_env"
        else:
            entry, vector = "delay_env.env:DelayIdEnv", "delay_env.vector_env:DelayIdVectorEnv"
        gym.register(
            id=env_id,
            entry_point=entry,
            vector_entry_point=vector,
            kwargs={} if scenario is None else {"scenario": scenario},
        )
    if RECORDED_ENV_ID not in gym.registry:
        gym.register(
            id=RECORDED_ENV_ID,
            entry_point="delay_env.recorded_env:RecordedEnv",
            vector_entry_point="delay_env.recorded_env:RecordedVectorEnv",
        )
