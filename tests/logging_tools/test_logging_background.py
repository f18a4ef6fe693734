"""An episode's ``.rrd`` is opened and finished on a background thread: every file is complete
when the logger is closed, read, listed or the process exits, errors are raised, jobs are bounded."""

from __future__ import annotations

import gc
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from logging_toy_envs import (
    REPOSITORY_ROOT,
    ToyDelayEnv,
    ToyDelayVectorEnv,
    run_logged_episode,
)

from logging_tools import (
    EpisodeLogger,
    LoggingError,
    VectorEpisodeLogger,
    background,
    read_episode,
)
from logging_tools.rerun_adapter import RrdEpisodeWriter, has_footer


@pytest.fixture
def gated_finish(monkeypatch):
    """Make every background finish of an .rrd wait for ``gate`` (set at teardown at the latest)."""
    gate = threading.Event()
    started = threading.Event()
    finish_now = RrdEpisodeWriter._finish_now

    def gated(self):
        started.set()
        gate.wait(timeout=60)
        finish_now(self)

    monkeypatch.setattr(RrdEpisodeWriter, "_finish_now", gated)
    yield gate, started
    gate.set()
    background.drain()


@pytest.fixture
def failing_finish(monkeypatch):
    """Make the background finish of every .rrd fail after closing it, once ``gate`` is set
    (it is, unless the test clears it)."""
    gate = threading.Event()
    gate.set()
    finish_now = RrdEpisodeWriter._finish_now

    def failing(self):
        gate.wait(timeout=60)
        finish_now(self)
        raise OSError("the disk is full")

    monkeypatch.setattr(RrdEpisodeWriter, "_finish_now", failing)
    yield gate
    gate.set()
    background.drain()


def rrd_of(env) -> Path:
    return next(path for path in env._files if path.suffix == ".rrd")


def test_the_episode_end_does_not_wait_for_the_rrd_but_its_readers_do(tmp_path, gated_finish):
    gate, started = gated_finish
    env = EpisodeLogger(ToyDelayEnv(episode_steps=20), tmp_path, flush_every=8)
    run_logged_episode(env, seed=1)  # returns while the .rrd is being finished
    assert started.wait(timeout=30)
    path = rrd_of(env)
    assert not has_footer(path)
    threading.Timer(0.2, gate.set).start()
    episode = read_episode(path)  # waits for the file
    assert episode.complete and episode.num_steps == 20
    assert episode.meta["end"]["closed_by"] == "episode end"
    env.close()


def test_close_and_files_wait_for_the_files_being_finished(tmp_path, gated_finish):
    gate, started = gated_finish
    env = EpisodeLogger(ToyDelayEnv(episode_steps=10), tmp_path, flush_every=4)
    run_logged_episode(env, seed=2)
    assert started.wait(timeout=30)
    threading.Timer(0.2, gate.set).start()
    files = env.files
    assert all(path.suffix != ".rrd" or has_footer(path) for path in files)
    run_logged_episode(env, seed=3)
    env.close()
    for path in env.files:
        assert read_episode(path).complete


def test_an_error_finishing_an_rrd_in_the_background_is_raised_naming_the_file(tmp_path, failing_finish):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=6), tmp_path, flush_every=4)
    run_logged_episode(env, seed=1)
    first = rrd_of(env)
    background.drain()
    with pytest.raises(LoggingError, match=rf"cannot finish .*{first.name}.*the disk is full"):
        env.reset(seed=2)  # the next call after the failure
    run_logged_episode(env, seed=3)  # the logger goes on
    with pytest.raises(LoggingError, match="the disk is full"):
        env.close()  # the last episode's failure, raised once
    env.close()


def test_an_error_of_the_last_episode_is_raised_by_close(tmp_path, failing_finish):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=6), tmp_path, flush_every=4)
    run_logged_episode(env, seed=1)
    with pytest.raises(LoggingError, match=rf"cannot finish .*{rrd_of(env).name}"):
        env.close()


def test_an_error_of_an_earlier_episode_is_raised_at_the_next_episode_end(tmp_path, failing_finish):
    failing_finish.clear()
    env = EpisodeLogger(ToyDelayEnv(episode_steps=6), tmp_path, flush_every=8)  # no block mid-episode
    run_logged_episode(env, seed=1)
    first = rrd_of(env)
    env.reset(seed=2)  # the first finish is still running: nothing to raise yet
    for step in range(5):
        env.step(np.zeros(2))
    failing_finish.set()
    background.drain()
    with pytest.raises(LoggingError, match=rf"cannot finish .*{first.name}"):
        env.step(np.zeros(2))  # the end of episode 2
    assert read_episode(env._files[3]).complete  # that step was logged and its files finished
    with pytest.raises(LoggingError, match="the disk is full"):
        env.close()


def test_an_exception_in_step_is_kept_when_a_background_finish_failed(tmp_path, failing_finish):
    from logging_toy_envs import FailingToyEnv

    failing_finish.clear()
    toy = FailingToyEnv(fail_at=5, episode_steps=3)
    env = EpisodeLogger(toy, tmp_path, flush_every=4)
    run_logged_episode(env, seed=1)
    toy.episode_steps = 100  # the next episode fails at its fifth step
    env.reset(seed=2)
    failing_finish.set()
    background.drain()
    with pytest.raises(RuntimeError, match="blew up") as raised:
        for _ in range(10):
            env.step(np.zeros(2))
    notes = raised.value.__notes__  # the files were finished, waiting for every .rrd
    for name in ("toy__seed1__ep0.rrd", "toy__seed2__ep1.rrd"):
        assert any("cannot finish" in note and name in note for note in notes), notes
    env.close()  # nothing left to raise


def test_the_vector_logger_finishes_its_files_in_the_background_too(tmp_path, gated_finish):
    gate, started = gated_finish
    # A new episode's first block waits for the jobs submitted before its own, in order.
    threading.Timer(0.5, gate.set).start()
    venv = VectorEpisodeLogger(ToyDelayVectorEnv(num_envs=2, episode_steps=5), tmp_path, flush_every=4)
    venv.reset(seed=0)
    for _ in range(8):
        venv.step(np.tile([0.7, 1.3], (2, 1)))
    assert started.wait(timeout=30)
    venv.close()
    files = venv.files
    assert len(files) >= 6
    for path in files:
        assert read_episode(path).complete


def test_at_most_max_pending_jobs_wait_and_the_logger_waits_for_a_place(tmp_path, gated_finish):
    gate, started = gated_finish
    env = EpisodeLogger(ToyDelayEnv(episode_steps=2), tmp_path, flush_every=4)
    episodes = background.MAX_PENDING_JOBS + 4
    runner = threading.Thread(target=lambda: [run_logged_episode(env, seed=seed) for seed in range(episodes)])
    runner.start()
    assert started.wait(timeout=30)
    deadline = time.monotonic() + 30
    while background._worker._pending < background.MAX_PENDING_JOBS and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
    assert runner.is_alive()  # waiting for a place
    assert background._worker._pending == background.MAX_PENDING_JOBS
    gate.set()
    runner.join(timeout=60)
    assert not runner.is_alive()
    env.close()
    assert len(env.files) == 2 * episodes
    for path in env.files:
        assert read_episode(path).num_steps == 2


def test_a_garbage_collected_logger_is_finished_and_read_back(tmp_path, gated_finish):
    gate, _ = gated_finish
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path, flush_every=8)
    run_logged_episode(env, seed=0, max_steps=5)
    files = list(env._files)
    threading.Timer(0.3, gate.set).start()
    del env
    gc.collect()  # the finaliser waits for the background finish
    for path in files:
        episode = read_episode(path)
        assert episode.num_steps == 5 and episode.meta["end"]["closed_by"] == "garbage collected"


SCRIPT = """
import sys, time
sys.path[:0] = [{root!r}, {tests!r}]
from logging_toy_envs import ToyDelayEnv, run_logged_episode
from logging_tools import EpisodeLogger
from logging_tools.rerun_adapter import RrdEpisodeWriter
finish_now = RrdEpisodeWriter._finish_now
def slow(self):
    time.sleep(0.5)
    finish_now(self)
    if {fail!r}:
        raise OSError("the disk is full")
RrdEpisodeWriter._finish_now = slow
env = EpisodeLogger(ToyDelayEnv(episode_steps=30), {log_dir!r}, flush_every=8)
run_logged_episode(env, seed=4)  # the .rrd is still being finished when the script ends
{drop}
"""


@pytest.mark.parametrize("drop", ["", "del env"])
def test_interpreter_exit_waits_for_the_files_being_finished(tmp_path, drop):
    script = textwrap.dedent(SCRIPT).format(
        root=str(REPOSITORY_ROOT), tests=str(Path(__file__).parent), log_dir=str(tmp_path), fail=False, drop=drop
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120)
    for path in sorted(tmp_path.iterdir()):
        episode = read_episode(path)
        assert episode.complete and episode.num_steps == 30
        assert episode.meta["end"]["closed_by"] == "episode end"


@pytest.mark.parametrize("drop", ["", "del env"])
def test_an_error_finishing_at_interpreter_exit_is_reported(tmp_path, drop):
    script = textwrap.dedent(SCRIPT).format(
        root=str(REPOSITORY_ROOT), tests=str(Path(__file__).parent), log_dir=str(tmp_path), fail=True, drop=drop
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    rrd = next(path for path in tmp_path.iterdir() if path.suffix == ".rrd")
    assert "cannot finish" in result.stderr and rrd.name in result.stderr and "the disk is full" in result.stderr


def test_a_forked_child_logs_with_its_own_background_thread(tmp_path):
    import multiprocessing

    env = EpisodeLogger(ToyDelayEnv(episode_steps=10), tmp_path / "parent", flush_every=4)
    run_logged_episode(env, seed=1)
    with multiprocessing.get_context("fork").Pool(1) as pool:
        steps = pool.apply_async(_log_in_child, (tmp_path / "child",)).get(timeout=120)
    assert steps == [10, 10]
    env.close()
    assert [read_episode(path).num_steps for path in env.files] == [10, 10]


def _log_in_child(directory: Path) -> list[int]:
    env = EpisodeLogger(ToyDelayEnv(episode_steps=10), directory, flush_every=4)
    run_logged_episode(env, seed=2)
    env.close()
    return [read_episode(path).num_steps for path in env.files]


def test_many_short_episodes_in_a_row_hold_the_same_content_in_both_files(tmp_path):
    # Each .rrd is opened in the background while its first steps are already being sent.
    env = EpisodeLogger(ToyDelayEnv(episode_steps=3), tmp_path, flush_every=2)
    for seed in range(30):
        run_logged_episode(env, seed=seed)
    env.close()
    files = env.files
    assert len(files) == 60
    for rrd, mcap in zip(files[::2], files[1::2]):
        from_rrd, from_mcap = read_episode(rrd), read_episode(mcap)
        assert from_rrd.complete and from_rrd.num_steps == 3
        np.testing.assert_array_equal(from_rrd.time, from_mcap.time)
        for name, values in from_mcap.data.items():
            np.testing.assert_array_equal(from_rrd.data[name], values, err_msg=f"{rrd.name}: {name}")
        assert from_rrd.meta == from_mcap.meta


@pytest.mark.parametrize("num_envs", [1, 3])
def test_vector_episodes_hold_the_same_content_in_both_files(tmp_path, num_envs):
    venv = VectorEpisodeLogger(ToyDelayVectorEnv(num_envs=num_envs, episode_steps=3), tmp_path, flush_every=4)
    venv.reset(seed=0)
    for step in range(25):
        venv.step(np.tile([0.7 + 0.01 * step, 1.3], (num_envs, 1)))
    venv.close()
    files = venv.files
    assert len(files) >= 2 * 4 * num_envs
    for rrd, mcap in zip(files[::2], files[1::2]):
        assert (rrd.suffix, mcap.suffix, rrd.stem) == (".rrd", ".mcap", mcap.stem)
        from_rrd, from_mcap = read_episode(rrd), read_episode(mcap)
        assert from_rrd.complete
        np.testing.assert_array_equal(from_rrd.steps, from_mcap.steps)
        for name, values in from_mcap.data.items():
            np.testing.assert_array_equal(from_rrd.data[name], values, err_msg=f"{rrd.name}: {name}")
