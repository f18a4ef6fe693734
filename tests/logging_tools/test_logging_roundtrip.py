"""Values written equal values read, from both formats, for a single env."""

from __future__ import annotations

import json

import gymnasium as gym
import mcap.reader
import numpy as np
import pytest
from logging_toy_envs import SCENARIO_SOURCE, ToyDelayEnv, register_toy_env, run_logged_episode
from mcap_protobuf.decoder import DecoderFactory

from logging_tools import EpisodeLogger, read_episode
from logging_tools.rerun_adapter import convert_mcap_to_rrd_with_rerun, verify_rrd


def expected_series(record: dict) -> dict[str, np.ndarray]:
    obs = record["obs"]
    expected = {f"obs/{key}": np.stack([o[key] for o in obs]) for key in ("t", "x", "u")}
    expected["action"] = np.stack(record["action"])
    expected["reward"] = np.asarray(record["reward"])
    for key in ("truth", "residual", "error"):
        expected[f"info/{key}"] = np.stack([info[key] for info in record["info"]])
    expected["info/diverged"] = np.array([info["diverged"] for info in record["info"]])
    return expected


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """Two episodes of 50 steps with flush_every=16 (blocks of 16 and a partial block)."""
    log_dir = tmp_path_factory.mktemp("roundtrip")
    env = EpisodeLogger(
        gym.make(register_toy_env()),
        log_dir,
        estimator="algorithm_a",
        estimator_params={"L": 2.0, "h0": 0.5},
        flush_every=16,
    )
    records = [run_logged_episode(env, seed=7), run_logged_episode(env, seed=8)]
    env.close()
    return env, records


def test_one_file_per_episode_and_format(logged):
    env, _ = logged
    names = [path.name for path in env.files]
    assert names == [
        "toy__algorithm_a__seed7__ep0.rrd",
        "toy__algorithm_a__seed7__ep0.mcap",
        "toy__algorithm_a__seed8__ep1.rrd",
        "toy__algorithm_a__seed8__ep1.mcap",
    ]


@pytest.mark.parametrize("file_index", [0, 1, 2, 3])
def test_values_written_equal_values_read(logged, file_index):
    env, records = logged
    episode = read_episode(env.files[file_index])
    expected = expected_series(records[file_index // 2])
    assert episode.complete
    assert set(episode.data) == set(expected)
    for name, values in expected.items():
        np.testing.assert_array_equal(episode.data[name], values, err_msg=name)
        assert episode.data[name].dtype == values.dtype, name
    np.testing.assert_array_equal(episode.time, expected["obs/t"][:, 0])
    np.testing.assert_array_equal(episode.steps, np.arange(1, 51))
    assert episode.data["info/diverged"].dtype == bool


def test_both_formats_give_the_same_episode(logged):
    env, _ = logged
    from_rrd, from_mcap = read_episode(env.files[0]), read_episode(env.files[1])
    np.testing.assert_array_equal(from_rrd.time, from_mcap.time)
    assert from_rrd.data.keys() == from_mcap.data.keys()
    for name in from_rrd.data:
        np.testing.assert_array_equal(from_rrd.data[name], from_mcap.data[name])
    assert from_rrd.meta == from_mcap.meta


def test_metadata(logged):
    env, records = logged
    meta = read_episode(env.files[1]).meta
    assert meta["env_id"] == "logging_toy/ToyDelay-v0"
    assert meta["env_kwargs"] == {"dt": 0.01, "episode_steps": 50}
    assert meta["scenario"] == "toy" and meta["scenario_source"] == SCENARIO_SOURCE
    assert meta["env_metadata"]["unknowns"] == ["h", "k"]
    assert meta["estimator"] == "algorithm_a" and meta["estimator_params"] == {"L": 2.0, "h0": 0.5}
    assert meta["seed"] == 7 and meta["episode_index"] == 0
    assert meta["time_source"] == "obs/t"
    assert {"python", "numpy", "gymnasium", "rerun-sdk", "mcap"} <= set(meta["versions"])
    assert meta["series"]["action"]["labels"] == ["h estimate", "k estimate"]
    assert meta["initial_observation"]["x"] == records[0]["initial"]["x"].tolist()
    assert meta["end"]["steps"] == 50 and meta["end"]["truncated"] and not meta["end"]["terminated"]
    assert meta["end"]["return"] == pytest.approx(sum(records[0]["reward"]))
    json.dumps(meta)  # JSON-serialisable


def test_rerun_verifies_every_rrd(logged):
    env, _ = logged
    ok, message = verify_rrd(*(path for path in env.files if path.suffix == ".rrd"))
    assert ok and message == "2 files verified without error.", message


def test_mcap_is_readable_by_the_mcap_library_with_protobuf(logged):
    env, records = logged
    with open(env.files[1], "rb") as stream:
        reader = mcap.reader.make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 50 * 9
        assert {chunk.compression for chunk in summary.chunk_indexes} == {"zstd"}
        truth = [
            (message.log_time, list(decoded.values))
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=["/info/truth"])
        ]
        attachments = list(reader.iter_attachments())
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert len(truth) == 50 and truth[0][1] == [0.7, 1.3]
    assert truth[0][0] == 10_000_000  # log time = simulation time in ns (t = 0.01 s)
    assert [attachment.name for attachment in attachments] == ["toy.toml"]
    assert attachments[0].data.decode() == SCENARIO_SOURCE
    assert json.loads(metadata["delay_id.episode"]["seed"]) == 7
    assert json.loads(metadata["delay_id.episode_end"]["steps"]) == 50


def test_rerun_mcap_convert_yields_the_logged_values(logged, tmp_path):
    env, _ = logged
    converted = tmp_path / "converted.rrd"
    result = convert_mcap_to_rrd_with_rerun(env.files[1], converted)
    assert result.returncode == 0, result.stderr
    from_rerun = read_episode(converted)
    original = read_episode(env.files[1])
    np.testing.assert_array_equal(from_rerun.time, original.time)
    for name, values in original.data.items():
        np.testing.assert_array_equal(from_rerun.data[name], values, err_msg=name)
    assert from_rerun.meta["scenario_source"] == SCENARIO_SOURCE


def test_memory_is_bounded_by_flush_every(tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=300), tmp_path, flush_every=32)
    run_logged_episode(env, seed=1)
    assert all(buffer.values.shape[0] == 32 for buffer in env._open.buffers)
    env.close()
    assert read_episode(env.files[0]).num_steps == 300


def test_time_from_dt_when_the_observation_has_no_t(tmp_path):
    env = EpisodeLogger(gym.make("Pendulum-v1", max_episode_steps=7), tmp_path, formats=("mcap",))
    env.reset(seed=0)
    for _ in range(7):
        env.step(env.action_space.sample())
    env.close()
    episode = read_episode(env.files[0])
    assert episode.meta["time_source"] == "dt"
    np.testing.assert_allclose(episode.time, 0.05 * np.arange(1, 8))
    assert episode.data["obs"].shape == (7, 3) and episode.data["obs"].dtype == np.float32


def test_mcap_written_by_another_protobuf_writer_is_read_too(tmp_path):
    """proto3 leaves out zero fields, so payload lengths vary: the reader decodes with protobuf."""
    from mcap.writer import Writer

    from logging_tools.mcap_reader import _message_class
    from logging_tools.mcap_schema import SCHEMA_NAME, series_file_descriptor_set

    schema = series_file_descriptor_set()
    series = _message_class(schema)
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema_id = writer.register_schema(SCHEMA_NAME, "protobuf", schema)
        channel_id = writer.register_channel("/obs/x", "protobuf", schema_id)
        for step in range(1, 6):
            message = series(t=0.1 * (step - 1), step=step, values=[float(step), 0.0])
            writer.add_message(channel_id, int(1e8 * (step - 1)), message.SerializeToString(), 0)
        writer.finish()
    episode = read_episode(path)
    np.testing.assert_array_equal(episode.steps, np.arange(1, 6))
    np.testing.assert_array_equal(episode.time, 0.1 * np.arange(5))
    np.testing.assert_array_equal(episode.data["obs/x"], np.c_[np.arange(1.0, 6.0), np.zeros(5)])
