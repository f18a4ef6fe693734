"""A file that is MCAP or ``.rrd`` but not one of our episode logs is named as such."""

from __future__ import annotations

import json

import numpy as np
import pytest
from logging_toy_envs import ToyDelayEnv

from logging_tools import EpisodeLogger, NotALogFileError, read_episode
from logging_tools.cli import main

NOT_OURS_MCAP = "not an episode log of this project (it holds topics: /foo)"
NOT_OURS_RRD = "not an episode log of this project (it holds entities: /foo, /points)"


@pytest.fixture
def foreign_mcap(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="someone else")
        schema_id = writer.register_schema("Foo", "jsonschema", b'{"type": "object"}')
        channel_id = writer.register_channel("/foo", "json", schema_id)
        for index in range(2):
            writer.add_message(
                channel_id, index * 1000, json.dumps({"value": index}).encode(), index * 1000
            )
        writer.finish()
    return path


@pytest.fixture
def foreign_rrd(tmp_path):
    import rerun as rr

    path = tmp_path / "foreign.rrd"
    recording = rr.RecordingStream("someone_else", make_default=False, make_thread_default=False)
    recording.save(str(path))
    for frame in range(3):
        recording.set_time("frame", sequence=frame)
        recording.log("/foo", rr.Scalars([float(frame)]))
        recording.log("/points", rr.Points3D([[0.0, 0.0, float(frame)]]))
    recording.disconnect()
    return path


@pytest.fixture(params=["mcap", "rrd"])
def foreign(request):
    if request.param == "mcap":
        return request.getfixturevalue("foreign_mcap"), NOT_OURS_MCAP
    return request.getfixturevalue("foreign_rrd"), NOT_OURS_RRD


def test_read_episode_refuses_it(foreign):
    path, text = foreign
    with pytest.raises(NotALogFileError) as error:
        read_episode(path)
    assert str(path) in str(error.value) and text in str(error.value)


@pytest.mark.parametrize("command", ["info", "convert", "recover"])
def test_info_convert_and_recover_exit_2_with_one_line(foreign, command, capsys, tmp_path):
    path, text = foreign
    arguments = [command, str(path)]
    if command == "convert":
        arguments += ["-o", str(tmp_path / "converted.rrd")]
    assert main(arguments) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert str(path) in captured.err and text in captured.err
    assert not (tmp_path / "converted.rrd").exists()


def test_verify_fails_it(foreign, capsys):
    path, text = foreign
    assert main(["verify", str(path)]) == 1
    assert capsys.readouterr().out == f"{path}: FAILED: {text}\n"


def test_a_log_started_but_never_stepped_is_ours(tmp_path):
    """Killed between ``reset`` and the first step: only the MCAP header names our writer."""
    env = EpisodeLogger(ToyDelayEnv(), tmp_path, formats=("mcap",))
    env.reset(seed=0)
    started = tmp_path / "started.mcap"
    started.write_bytes(env.files[0].read_bytes())
    env.close()
    episode = read_episode(started, allow_incomplete=True)
    assert episode.num_steps == 0 and not episode.complete
    np.testing.assert_array_equal(episode.steps, np.zeros(0))
