"""The pipe through which rerun's file sink writes an ``.rrd``: its write errors are ours."""

from __future__ import annotations

import errno
import io
import os
import threading
import time

import numpy as np
import pytest
from logging_toy_envs import ToyDelayEnv

from logging_tools import EpisodeLogger, logger_core, piped_file, read_episode

pytestmark = pytest.mark.skipif(
    not piped_file.SUPPORTED, reason="pipes cannot be opened by path here"
)


class Full(io.RawIOBase):
    """Takes ``budget`` bytes, then fails like a full disk."""

    def __init__(self, budget: int) -> None:
        self.data = bytearray()
        self.budget = budget

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        if len(self.data) + len(data) > self.budget:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data += data
        return len(data)


def test_what_is_written_into_the_pipe_reaches_the_file():
    target = io.BytesIO()
    target.close = lambda: None  # keep the bytes readable
    piped = piped_file.PipedFile(target)
    with open(piped.writer_path, "wb", buffering=0) as writer:
        piped.writer_opened()
        payload = os.urandom(3 << 20)  # more than the pipe holds
        writer.write(payload)
        piped.drain()
        assert target.getvalue() == payload
        writer.write(b"tail")
    piped.close()
    assert target.getvalue() == payload + b"tail" and piped.error is None


def test_a_failed_write_is_kept_and_the_writer_never_blocks():
    target = Full(budget=1000)
    piped = piped_file.PipedFile(target)
    with open(piped.writer_path, "wb", buffering=0) as writer:
        piped.writer_opened()
        for _ in range(8):  # 8 MiB after the error: the pipe is emptied all the same
            writer.write(bytes(1 << 20))
    piped.close()
    assert isinstance(piped.error, OSError) and piped.error.errno == errno.ENOSPC
    assert len(target.data) <= 1000


def test_a_collection_in_the_copying_thread_finishes_the_files_in_another(tmp_path):
    env = EpisodeLogger(ToyDelayEnv(episode_steps=100), tmp_path, flush_every=8)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(2))

    def collect_here():  # what the garbage collector would do in a copying thread
        piped_file._thread_state.copying = True
        logger_core.close_garbage_collected(env._open)

    thread = threading.Thread(target=collect_here)
    thread.start()
    thread.join(timeout=30)
    deadline = time.monotonic() + 30
    while True:
        try:
            episodes = [read_episode(path) for path in env.files]
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    assert [episode.meta["end"]["closed_by"] for episode in episodes] == ["garbage collected"] * 2
    assert all(episode.num_steps == 20 for episode in episodes)
    env.close()
