"""A file that cannot be written (a full disk, an I/O error) stops being written; the run and the
other format's file go on, nothing raises and nothing is printed; ``logger.failures`` says so."""

from __future__ import annotations

import errno

import numpy as np
import pytest
from logging_toy_envs import ToyDelayEnv, ToyDelayVectorEnv, constant_policy

from logging_tools import EpisodeLogger, LogFailure, LoggingError, VectorEpisodeLogger, read_episode
from logging_tools.cli import main
from logging_tools.mcap_writer import McapEpisodeWriter
from logging_tools.piped_file import SUPPORTED as PIPES_SUPPORTED
from logging_tools.rerun_adapter import RrdEpisodeWriter

STEPS = 200
FLUSH_EVERY = 20


class FailingStream:
    """A binary stream that takes ``budget`` bytes, then fails like a full disk.

    The write that crosses the budget writes what fits and raises ``error``, and so does every
    later one.
    """

    def __init__(self, stream, budget: int, error: Exception | None = None) -> None:
        self._stream = stream
        self._budget = budget
        self._error = error or OSError(errno.ENOSPC, "No space left on device")

    def write(self, data) -> int:
        data = memoryview(data).cast("B")
        if len(data) > self._budget:
            if self._budget:
                self._stream.write(data[: self._budget])
            self._budget = 0
            raise self._error
        self._budget -= len(data)
        return self._stream.write(data)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def fail_mcap_writes(monkeypatch, budget: int, error: Exception | None = None) -> None:
    original = McapEpisodeWriter.__init__

    def init(self, stream, path, **kwargs):
        original(self, FailingStream(stream, budget, error), path, **kwargs)

    monkeypatch.setattr(McapEpisodeWriter, "__init__", init)


def fail_rrd_writes(monkeypatch, budget: int) -> None:
    original = RrdEpisodeWriter.__init__

    def init(self, path, *, stream=None, **kwargs):
        original(self, path, stream=FailingStream(stream, budget), **kwargs)

    monkeypatch.setattr(RrdEpisodeWriter, "__init__", init)


def run_episode(env, steps: int = STEPS, seed: int = 3) -> None:
    env.reset(seed=seed)
    for step in range(steps):
        env.step(constant_policy(step))


def expected_x(steps: int, seed: int = 3) -> np.ndarray:
    env = ToyDelayEnv(episode_steps=steps)
    env.reset(seed=seed)
    return np.array([env.step(constant_policy(step))[0]["x"] for step in range(steps)])


@pytest.mark.parametrize(
    "failing",
    [
        "mcap",
        pytest.param(
            "rrd",
            marks=pytest.mark.skipif(not PIPES_SUPPORTED, reason="rerun writes the .rrd itself"),
        ),
    ],
)
def test_a_failing_writer_is_dropped_and_the_other_format_is_finished(
    tmp_path, monkeypatch, capfd, failing
):
    # Part-way through the blocks (the .mcap holds about 40 kB, the .rrd 290 kB, its first 45 kB
    # the blueprint).
    if failing == "mcap":
        fail_mcap_writes(monkeypatch, budget=20_000)
    else:
        fail_rrd_writes(monkeypatch, budget=120_000)
    env = EpisodeLogger(ToyDelayEnv(episode_steps=STEPS), tmp_path, flush_every=FLUSH_EVERY)
    run_episode(env)
    env.close()
    paths = {path.suffix[1:]: path for path in env.files}
    assert env.failures == [LogFailure(paths[failing], failing, "No space left on device")]
    assert env.failures[0].message == f"cannot write {paths[failing]}: No space left on device"
    other = read_episode(paths["rrd" if failing == "mcap" else "mcap"])
    assert other.complete and other.num_steps == STEPS
    np.testing.assert_array_equal(other.data["obs/x"], expected_x(STEPS))
    assert other.meta["end"]["steps"] == STEPS
    # What reached the failed file stays: whole blocks of it can be recovered.
    partial = read_episode(paths[failing], allow_incomplete=True)
    assert not partial.complete and 0 < partial.num_steps < STEPS
    np.testing.assert_array_equal(partial.data["obs/x"], expected_x(STEPS)[: partial.num_steps])
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_the_next_episode_gets_new_files_and_tries_again(tmp_path, monkeypatch):
    fail_mcap_writes(monkeypatch, budget=20_000)
    env = EpisodeLogger(
        ToyDelayEnv(episode_steps=STEPS), tmp_path, formats=("mcap",), flush_every=FLUSH_EVERY
    )
    run_episode(env, seed=1)
    run_episode(env, seed=2)
    env.close()
    assert [failure.path for failure in env.failures] == env.files
    assert all(failure.format == "mcap" for failure in env.failures)


def test_a_vector_logger_records_failures_too(tmp_path, monkeypatch, capfd):
    fail_mcap_writes(monkeypatch, budget=3_000)
    env = VectorEpisodeLogger(
        ToyDelayVectorEnv(num_envs=2, episode_steps=30), tmp_path, flush_every=8
    )
    env.reset(seed=0)
    for step in range(40):
        env.step(np.tile(constant_policy(step), (2, 1)))
    env.close()
    failed = {failure.path for failure in env.failures}
    assert failed and all(path.suffix == ".mcap" for path in failed)
    for path in env.files:
        if path.suffix == ".rrd":
            assert read_episode(path).complete
    assert capfd.readouterr().err == ""


def test_an_error_that_is_not_an_os_error_still_raises(tmp_path, monkeypatch):
    fail_mcap_writes(monkeypatch, budget=20_000, error=ValueError("a bug"))
    env = EpisodeLogger(ToyDelayEnv(episode_steps=STEPS), tmp_path, flush_every=FLUSH_EVERY)
    with pytest.raises(LoggingError, match="a bug"):
        run_episode(env)
    with pytest.raises(LoggingError, match="a bug"):  # finishing the file meets it again
        env.close()
    assert env.failures == []


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs mounted on a directory under ``tmp_path`` (root only)."""
    from disks import small_tmpfs as mounted

    with mounted(tmp_path / "small_disk") as mount_point:
        yield mount_point


def test_a_full_disk_is_recorded_and_the_run_goes_on(small_tmpfs, tmp_path, capfd):
    steps = 3000  # more than 0.5 MB per format: far more than the disk holds
    env = EpisodeLogger(ToyDelayEnv(episode_steps=steps), small_tmpfs, flush_every=20)
    run_episode(env, steps=steps)
    env.close()
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert env.failures
    for failure in env.failures:
        assert failure.path in env.files and failure.error == "No space left on device"
        assert failure.message == f"cannot write {failure.path}: No space left on device"
    reference = expected_x(steps)
    failed = {failure.path for failure in env.failures}
    for path in env.files:
        if path not in failed:  # the other format got its file in
            episode = read_episode(path)
            assert episode.complete and episode.num_steps == steps
            continue
        # The failed file holds whole blocks that `delay-logs recover` saves (elsewhere: the
        # small disk is full).
        target = tmp_path / f"recovered{path.suffix}"
        assert main(["recover", str(path), "-o", str(target)]) == 0
        recovered = read_episode(target)
        if recovered.num_steps:
            np.testing.assert_array_equal(recovered.data["obs/x"], reference[: recovered.num_steps])
    capfd.readouterr()
