"""Bad input of every kind is one clear line, never a hang, a traceback or a silent surprise:
memory, nesting, special files, actions, and delays the step cannot resolve."""

from __future__ import annotations

import os
import threading
import warnings

import gymnasium as gym
import numpy as np
import pytest

import delay_env
from delay_env import DelayIdEnv, DelayIdVectorEnv, ScenarioError, load_scenario, scenario_to_dict
from delay_env.resources import MEMORY_VARIABLE, memory_budget
from delay_env.scenario import ScenarioWarning


def example1(**edits):
    d = scenario_to_dict(load_scenario("example1"))
    for key, value in edits.items():
        target = d
        *path, last = key.split(".")
        for part in path:
            target = target[part]
        target[last] = value
    return d


def one_line(exc) -> str:
    text = str(exc)
    assert len(text.splitlines()) == 1, text
    return text


# -- resources ------------------------------------------------------------------------------
def test_a_history_beyond_the_memory_budget_is_refused_before_allocating():
    """A delay bound of 9e5 s at dt = 1e-3 would need about 40 GiB of history."""
    with pytest.raises(ScenarioError) as info:
        DelayIdEnv(example1(**{"unknown.h.max": 9e5}))
    text = one_line(info.value)
    assert info.value.where == "unknown.h.max and dt"
    assert "GiB" in text and "memory budget" in text and MEMORY_VARIABLE in text


def test_a_record_beyond_the_budget_is_refused_and_the_budget_is_overridable(monkeypatch):
    from estimators.runner import run_batch

    with pytest.raises(ScenarioError) as info:
        run_batch(example1(dt=1e-8, duration=9.0), "algorithm_a", [0])
    assert info.value.where == "duration and dt" and "memory budget" in one_line(info.value)
    monkeypatch.setenv(MEMORY_VARIABLE, "1M")
    assert memory_budget() == 1 << 20
    DelayIdVectorEnv(1, "example1")  # 40 KiB of history fits in 1 MiB
    with pytest.raises(ScenarioError, match="4096 sub-envs"):
        DelayIdVectorEnv(4096, "example1")  # 160 MiB does not
    monkeypatch.setenv(MEMORY_VARIABLE, "lots")
    with pytest.raises(ValueError, match=MEMORY_VARIABLE):
        memory_budget()


# -- files ----------------------------------------------------------------------------------
def test_deeply_nested_arrays_are_one_line_naming_the_key(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text('name = "x"\n[[terms]]\ndelay = 0.0\nA = ' + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.where == "A" and "nested" in one_line(info.value)


def test_special_files_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    outcome = {}

    def load(path, key):
        try:
            load_scenario(path)
        except ScenarioError as exc:
            outcome[key] = exc

    for key, path in (("fifo", str(fifo)), ("zero", "/dev/zero"), ("dir", str(tmp_path))):
        worker = threading.Thread(target=load, args=(path, key), daemon=True)
        worker.start()
        worker.join(timeout=10)
        assert not worker.is_alive(), f"{key}: loading blocked"
    assert "not a regular file (a FIFO)" in one_line(outcome["fifo"])
    assert "character device" in one_line(outcome["zero"])
    assert "is a directory" in one_line(outcome["dir"])


def test_a_file_over_the_size_cap_is_refused_unread(tmp_path, monkeypatch):
    from delay_env import scenario

    monkeypatch.setattr(scenario, "MAX_FILE_BYTES", 100)
    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * 200 + "\n")
    with pytest.raises(ScenarioError, match="more than"):
        load_scenario(path)


# -- actions and the vector env ---------------------------------------------------------------
@pytest.mark.parametrize(
    "bad",
    [np.array([1.0 + 0.5j]), np.array([True]), [True], ["1.0"]],
    ids=["complex", "bool-array", "bool-list", "string"],
)
def test_a_complex_boolean_or_text_action_is_refused_like_a_nan(bad):
    env = gym.make("delay_env/Example1-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        env.step(bad)
    env.step(np.array([1.0]))  # nothing changed: the episode goes on
    venv = DelayIdVectorEnv(2, "example1")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.array([bad, bad]).reshape(2, 1) if not isinstance(bad, list) else [bad, bad])


def test_the_native_vector_env_refuses_step_before_reset_as_gymnasium_does():
    venv = DelayIdVectorEnv(2, "example1")
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.ones((2, 1)))
    sync = gym.vector.SyncVectorEnv([lambda: gym.make("delay_env/Example1-v0")] * 2)
    with pytest.raises(gym.error.ResetNeeded):  # gymnasium's own
        sync.step(np.ones((2, 1)))


# -- a delay shorter than the step ---------------------------------------------------------------
def test_a_delay_shorter_than_dt_warns_and_check_says_it_is_not_identifiable():
    d = example1(**{"params.h": 0.0005, "unknown.h.min": 0.0})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load_scenario(d)
    shown = [str(w.message) for w in caught if issubclass(w.category, ScenarioWarning)]
    assert len(shown) == 1 and "params.h" in shown[0] and "shorter than dt" in shown[0]
    from delay_env.identifiability import check

    report = check(sc, duration=2.0)
    assert not report.identifiable
    assert "shorter than the step" in report.reasons[0]
    assert delay_env.load_scenario("example1")  # the built-ins warn nothing
