"""The rerun adapter's two paths: the private fast path is there, and the public one works.

A new rerun-sdk that drops or changes a private function of the fast path makes
``test_the_fast_path_has_every_private_function`` fail (the public path is then taken, which the
other tests show to write the same files).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import rerun
from logging_toy_envs import ToyDelayEnv, register_toy_env, run_logged_episode

from logging_tools import EpisodeLogger, read_episode, rerun_api
from logging_tools.rerun_adapter import RrdEpisodeWriter, verify_rrd
from logging_tools.series import TIME_SERIES, SeriesSpec, layout_to_json


@pytest.fixture
def fast_path(monkeypatch):
    monkeypatch.delenv(rerun_api.PUBLIC_API_VARIABLE, raising=False)


@pytest.fixture
def public_path(monkeypatch):
    monkeypatch.setenv(rerun_api.PUBLIC_API_VARIABLE, "1")


def test_the_fast_path_has_every_private_function(fast_path):
    missing = rerun_api.missing_private_functions()
    assert missing == [], (
        f"rerun-sdk {rerun.__version__} lacks or changed the private functions {missing}: "
        "every recording now takes the public path. Run benchmarks/rerun_calls.py, then adapt "
        "the fast path (and PRIVATE_SIGNATURES) or remove it."
    )
    assert rerun_api.private_bindings() is rerun.bindings


def test_the_variable_forces_the_public_path(public_path, tmp_path):
    assert rerun_api.private_bindings() is None
    recording = rerun_api.EpisodeRecording(
        str(tmp_path / "a.rrd"), application_id="delay_id", recording_id="a", recording_name="a"
    )
    assert not recording.uses_private_api
    recording.disconnect()


def test_a_changed_private_function_means_the_public_path(fast_path, monkeypatch, tmp_path):
    changed = {**rerun_api.PRIVATE_SIGNATURES, "send_arrow_chunk": "(entity_path, chunk)"}
    monkeypatch.setattr(rerun_api, "PRIVATE_SIGNATURES", changed)
    rerun_api._bindings_if_complete.cache_clear()
    try:
        assert rerun_api.missing_private_functions() == ["send_arrow_chunk"]
        assert rerun_api.private_bindings() is None
        path = tmp_path / "episode.rrd"
        writer = RrdEpisodeWriter(path, recording_id="episode", recording_name=path.name)
        layout = (SeriesSpec(TIME_SERIES, (), "float64", ("time",)),)
        layout += (SeriesSpec("obs/x", (2,), "float64", ("x0", "x1")),)
        meta = {"name": "episode", "time_source": "dt", "series": layout_to_json(layout)}
        writer.begin(layout, meta)
        steps = np.arange(1, 6, dtype=np.int64)
        x = np.c_[steps * 1.0, -steps * 0.5]
        writer.write_block(steps * 0.1, steps, [("obs/x", x)])
        writer.finish()
    finally:
        monkeypatch.undo()
        rerun_api._bindings_if_complete.cache_clear()
    assert verify_rrd(path)[0]
    episode = read_episode(path)
    np.testing.assert_array_equal(episode.steps, steps)
    np.testing.assert_array_equal(episode.time, steps * 0.1)
    np.testing.assert_array_equal(episode.data["obs/x"], x)


def logged_episodes(log_dir, seeds) -> list:
    env = EpisodeLogger(gym.make(register_toy_env()), log_dir, flush_every=16)
    for seed in seeds:
        run_logged_episode(env, seed=seed)
    env.close()
    return [path for path in env.files if path.suffix == ".rrd"]


def test_the_public_path_writes_the_files_of_the_fast_path(monkeypatch, tmp_path):
    monkeypatch.delenv(rerun_api.PUBLIC_API_VARIABLE, raising=False)
    fast = logged_episodes(tmp_path / "fast", [3, 4])
    monkeypatch.setenv(rerun_api.PUBLIC_API_VARIABLE, "1")
    public = logged_episodes(tmp_path / "public", [3, 4])
    ok, message = verify_rrd(*public)
    assert ok and message == "2 files verified without error.", message
    for fast_file, public_file in zip(fast, public, strict=True):
        expected, episode = read_episode(fast_file), read_episode(public_file)
        assert episode.complete and episode.data.keys() == expected.data.keys()
        np.testing.assert_array_equal(episode.steps, expected.steps)
        np.testing.assert_array_equal(episode.time, expected.time)
        for name, values in expected.data.items():
            np.testing.assert_array_equal(episode.data[name], values, err_msg=name)
            assert episode.data[name].dtype == values.dtype, name
        assert episode.meta == expected.meta


def test_public_path_episodes_of_a_toy_env_read_back(public_path, tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=40), tmp_path, formats=("rrd", "mcap"))
    record = run_logged_episode(env, seed=1)
    env.close()
    rrd, mcap = read_episode(env.files[0]), read_episode(env.files[1])
    np.testing.assert_array_equal(rrd.time, [obs["t"][0] for obs in record["obs"]])
    np.testing.assert_array_equal(rrd.data["action"], np.stack(record["action"]))
    for name in mcap.data:
        np.testing.assert_array_equal(rrd.data[name], mcap.data[name], err_msg=name)
