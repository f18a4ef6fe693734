"""Every ``.rrd`` holds the default blueprint, also when it is built once and sent again."""

from __future__ import annotations

import re

import numpy as np
from logging_toy_envs import (
    SharedRowToyEnv,
    ToyDelayEnv,
    ToyDelayVectorEnv,
    run_logged_episode,
)
from rerun.chunk import RrdReader

from logging_tools import EpisodeLogger, VectorEpisodeLogger, read_episode
from logging_tools.rerun_adapter import build_blueprint
from logging_tools.rerun_api import _LoggedMessages
from logging_tools.series import layout_from_json

_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def blueprint_in_file(path) -> tuple[list[str], list[str]]:
    """(entity paths with ids replaced, view and container names) of the file's one blueprint."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    paths, names = [], []
    for chunk in reader.stream(store=store):
        paths.append(_UUID.sub("ID", chunk.entity_path.lstrip("/")))
        batch = chunk.to_record_batch()
        for column in batch.schema.names:
            if column.endswith("display_name"):
                names += [value[0] for value in batch.column(column).to_pylist() if value]
    return sorted(paths), sorted(names)


def fresh_blueprint(path) -> tuple[list[str], list[str]]:
    """The same of the blueprint built anew from the file's layout and metadata."""
    meta = read_episode(path).meta
    layout = layout_from_json(meta["series"])  # the views' order does not matter here
    messages = _LoggedMessages()
    build_blueprint(layout, meta).to_blueprint()._log_to_stream(messages)
    paths = sorted(
        _UUID.sub("ID", entity_path.lstrip("/")) for entity_path, _, _ in messages.messages
    )
    names = sorted(
        array.to_pylist()[0]
        for _, components, _ in messages.messages
        for descriptor, array in components.items()
        if descriptor.component.endswith("display_name")
    )
    return paths, names


def test_every_episode_file_holds_the_default_blueprint(tmp_path):
    files = []
    for env_class, directory in ((ToyDelayEnv, "a"), (SharedRowToyEnv, "b"), (ToyDelayEnv, "c")):
        env = EpisodeLogger(
            env_class(episode_steps=12), tmp_path / directory, formats=("rrd",), flush_every=5
        )
        for seed in range(3):
            run_logged_episode(env, seed=seed)
        env.close()
        files += env.files
    expected = fresh_blueprint(files[0])
    assert "h: estimate vs truth" in expected[1] and "state x" in expected[1]
    for path in files:
        assert blueprint_in_file(path) == expected, path.name
        assert blueprint_in_file(path) == fresh_blueprint(path), path.name


def test_a_layout_of_its_own_gets_its_own_blueprint(tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=4), tmp_path / "toy", formats=("rrd",))
    run_logged_episode(env, seed=0)
    env.close()

    class OneUnknown(ToyDelayEnv):
        def log_metadata(self):
            return {**super().log_metadata(), "unknowns": ["h only"]}

    other = EpisodeLogger(OneUnknown(episode_steps=4), tmp_path / "other", formats=("rrd",))
    run_logged_episode(other, seed=0)
    other.close()
    names = blueprint_in_file(env.files[0])[1]
    other_names = blueprint_in_file(other.files[0])[1]
    assert "h: estimate vs truth" in names and "h: estimate vs truth" not in other_names
    assert blueprint_in_file(other.files[0]) == fresh_blueprint(other.files[0])


def test_vector_episodes_hold_the_blueprint_too(tmp_path):
    venv = VectorEpisodeLogger(
        ToyDelayVectorEnv(num_envs=3, episode_steps=6), tmp_path, formats=("rrd",)
    )
    venv.reset(seed=0)
    for _ in range(20):
        venv.step(np.tile([0.7, 1.3], (3, 1)))
    venv.close()
    expected = fresh_blueprint(venv.files[0])
    assert len(venv.files) >= 6
    for path in venv.files:
        assert blueprint_in_file(path) == expected, path.name


def test_the_public_api_path_sends_the_same_blueprint(tmp_path, monkeypatch):
    monkeypatch.setenv("DELAY_ID_RERUN_PUBLIC_API", "1")
    env = EpisodeLogger(ToyDelayEnv(episode_steps=8), tmp_path, formats=("rrd",), flush_every=5)
    for seed in range(2):
        run_logged_episode(env, seed=seed)
    env.close()
    for path in env.files:
        assert blueprint_in_file(path) == fresh_blueprint(path), path.name
