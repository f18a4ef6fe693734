"""Same seed, same content; never overwrite; finish files on errors; bad constructor input."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from logging_toy_envs import FailingToyEnv, ToyDelayEnv, run_logged_episode

from logging_tools import EpisodeLogger, LoggingError, read_episode
from logging_tools.errors import IncompleteLogError

# the child imports the toy envs of this folder (the packages come from the installed project)
CHILD_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join(
        filter(None, [str(Path(__file__).parent), os.environ.get("PYTHONPATH")])
    ),
}


def content(path: Path):
    episode = read_episode(path)
    return episode.time, episode.data, episode.meta


def test_same_seed_gives_identical_content(tmp_path):
    paths = []
    for run in ("a", "b"):
        env = EpisodeLogger(ToyDelayEnv(episode_steps=40), tmp_path / run, flush_every=16)
        run_logged_episode(env, seed=11)
        env.close()
        paths.append(env.files)
    for first, second in zip(*paths, strict=True):
        time_a, data_a, meta_a = content(first)
        time_b, data_b, meta_b = content(second)
        np.testing.assert_array_equal(time_a, time_b)
        assert data_a.keys() == data_b.keys()
        for name in data_a:
            np.testing.assert_array_equal(data_a[name], data_b[name])
        assert meta_a == meta_b


def test_existing_files_are_never_overwritten(tmp_path):
    names = []
    for _ in range(2):
        env = EpisodeLogger(ToyDelayEnv(episode_steps=5), tmp_path)
        run_logged_episode(env, seed=1)
        env.close()
        names.append([path.name for path in env.files])
    assert names[0] == ["toy__seed1__ep0.rrd", "toy__seed1__ep0.mcap"]
    assert names[1] == ["toy__seed1__ep0-1.rrd", "toy__seed1__ep0-1.mcap"]
    (tmp_path / "toy__seed1__ep0-1.mcap").unlink()
    env = EpisodeLogger(ToyDelayEnv(episode_steps=5), tmp_path)  # .rrd of -1 still there
    run_logged_episode(env, seed=1)
    env.close()
    assert [path.name for path in env.files] == ["toy__seed1__ep0-2.rrd", "toy__seed1__ep0-2.mcap"]


def test_overwrite_replaces(tmp_path):
    for steps in (5, 8):
        env = EpisodeLogger(ToyDelayEnv(episode_steps=steps), tmp_path, overwrite=True)
        run_logged_episode(env, seed=1)
        env.close()
    assert sorted(path.name for path in tmp_path.iterdir()) == [
        "toy__seed1__ep0.mcap",
        "toy__seed1__ep0.rrd",
    ]
    assert read_episode(tmp_path / "toy__seed1__ep0.mcap").num_steps == 8


def test_an_exception_in_step_finishes_the_files(tmp_path):
    env = EpisodeLogger(FailingToyEnv(fail_at=30, episode_steps=100), tmp_path, flush_every=8)
    with pytest.raises(RuntimeError, match="blew up"):
        run_logged_episode(env, seed=2)
    for path in env.files:
        episode = read_episode(path)
        assert episode.complete and episode.num_steps == 29
        assert episode.meta["end"]["closed_by"] == "exception in step"


def test_close_and_garbage_collection_finish_an_unfinished_episode(tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path / "closed", flush_every=8)
    env.reset(seed=0)
    for _ in range(13):
        env.step(np.zeros(2))
    env.close()
    assert read_episode(env.files[1]).num_steps == 13
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path / "dropped", flush_every=8)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(2))
    files = env.files
    del env
    gc.collect()
    assert read_episode(files[0]).meta["end"]["closed_by"] == "garbage collected"
    assert read_episode(files[0]).num_steps == 5


def test_interpreter_exit_finishes_the_files(tmp_path):
    script = textwrap.dedent(
        f"""
        import numpy as np
        from logging_toy_envs import ToyDelayEnv
        from logging_tools import EpisodeLogger
        env = EpisodeLogger(ToyDelayEnv(episode_steps=1000), {str(tmp_path)!r}, flush_every=64)
        env.reset(seed=0)
        for _ in range(100):
            env.step(np.zeros(2))
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120, env=CHILD_ENV)
    for path in sorted(tmp_path.iterdir()):
        episode = read_episode(path)
        assert episode.num_steps == 100 and episode.meta["end"]["closed_by"] == "interpreter exit"


def test_an_unwritable_directory_is_an_error_at_construction(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with pytest.raises(LoggingError, match=str(blocker)):
        EpisodeLogger(ToyDelayEnv(), blocker / "logs")
    with pytest.raises(LoggingError, match="is not a directory|cannot"):
        EpisodeLogger(ToyDelayEnv(), blocker)


@pytest.mark.parametrize(
    ("keyword", "value", "message"),
    [
        ("formats", ("csv",), "formats"),
        ("formats", (), "formats"),
        ("flush_every", 0, "flush_every"),
        ("flush_every", 10**6, "flush_every"),
        ("flush_every", 2.5, "flush_every"),
    ],
)
def test_bad_constructor_arguments(tmp_path, keyword, value, message):
    with pytest.raises(LoggingError, match=message):
        EpisodeLogger(ToyDelayEnv(), tmp_path, **{keyword: value})


def test_an_unfinished_file_is_refused_unless_asked(tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path, formats=("mcap",), flush_every=8)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(2))
    with pytest.raises(IncompleteLogError, match="recover"):
        read_episode(env.files[0])
    assert read_episode(env.files[0], allow_incomplete=True).num_steps == 16
    env.close()


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="counts threads through /proc")
def test_finished_episodes_leave_no_threads_behind(tmp_path):
    def thread_count() -> int:
        return len(list(Path("/proc/self/task").iterdir()))

    env = EpisodeLogger(ToyDelayEnv(episode_steps=3), tmp_path)
    run_logged_episode(env, seed=0)
    before = thread_count()
    for seed in range(1, 41):
        run_logged_episode(env, seed=seed)
    env.close()
    assert thread_count() <= before + 16  # two per finished recording would be 80


def test_two_processes_never_write_the_same_file(tmp_path):
    script = textwrap.dedent(
        f"""
        from logging_toy_envs import ToyDelayEnv, run_logged_episode
        from logging_tools import EpisodeLogger
        for _ in range(2):
            env = EpisodeLogger(ToyDelayEnv(episode_steps=100), {str(tmp_path)!r}, flush_every=25)
            run_logged_episode(env, seed=9)
            env.close()
        """
    )
    children = [subprocess.Popen([sys.executable, "-c", script], env=CHILD_ENV) for _ in range(2)]
    assert [child.wait(timeout=120) for child in children] == [0, 0]
    names = sorted(path.name for path in tmp_path.iterdir())
    stems = ["toy__seed9__ep0"] + [f"toy__seed9__ep0-{i}" for i in range(1, 4)]
    assert names == sorted(f"{stem}{suffix}" for stem in stems for suffix in (".mcap", ".rrd"))
    reference = read_episode(tmp_path / "toy__seed9__ep0.mcap")
    for path in tmp_path.iterdir():
        episode = read_episode(path)
        np.testing.assert_array_equal(episode.data["obs/x"], reference.data["obs/x"])
