"""A process killed with SIGKILL mid-episode: ``delay-logs recover`` saves every flushed step."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from logging_toy_envs import REPOSITORY_ROOT, ToyDelayEnv, constant_policy

from logging_tools import read_episode
from logging_tools.cli import main

FLUSH_EVERY = 100

CHILD = """
import sys
sys.path[:0] = [{root!r}, {tests!r}]
from logging_toy_envs import ToyDelayEnv, constant_policy
from logging_tools import EpisodeLogger
env = EpisodeLogger(ToyDelayEnv(episode_steps=10**9), {log_dir!r}, flush_every={flush_every})
env.reset(seed=5)
step = 0
while True:
    env.step(constant_policy(step))
    step += 1
    if step % {flush_every} == 0:
        print("flushed", step, flush=True)
"""


def replay(steps: int) -> dict[str, np.ndarray]:
    """The first ``steps`` steps of the child's episode, recomputed without logging."""
    env = ToyDelayEnv(episode_steps=10**9)
    env.reset(seed=5)
    t, x = [], []
    for step in range(steps):
        observation, *_ = env.step(constant_policy(step))
        t.append(observation["t"][0])
        x.append(observation["x"])
    return {"t": np.array(t), "x": np.array(x)}


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_recover_saves_every_step_up_to_the_last_flush(tmp_path, capsys):
    script = textwrap.dedent(CHILD).format(
        root=str(REPOSITORY_ROOT), tests=str(Path(__file__).parent), log_dir=str(tmp_path), flush_every=FLUSH_EVERY
    )
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    reported = 0
    try:
        for line in child.stdout:
            reported = int(line.split()[1])
            if reported >= 20 * FLUSH_EVERY:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    files = sorted(tmp_path.iterdir())
    assert [path.suffix for path in files] == [".mcap", ".rrd"]
    saved = {}
    for path in files:
        assert not read_episode(path, allow_incomplete=True).complete
        assert main(["recover", str(path)]) == 0
        message = capsys.readouterr().out
        match = re.search(r"recovered (\d+) steps from .* into (\S+)", message)
        assert match, message
        steps, recovered = int(match.group(1)), Path(match.group(2))
        assert recovered.parent == path.parent and recovered.name == f"{path.stem}.recovered{path.suffix}"
        assert steps >= reported and steps % FLUSH_EVERY == 0
        episode = read_episode(recovered)
        assert episode.complete and episode.num_steps == steps
        assert np.all(np.diff(episode.time) > 0)
        np.testing.assert_array_equal(episode.steps, np.arange(1, steps + 1))
        expected = replay(steps)
        np.testing.assert_array_equal(episode.time, expected["t"])
        np.testing.assert_array_equal(episode.data["obs/x"], expected["x"])
        assert episode.meta["end"]["closed_by"] == "recovered"
        assert main(["verify", str(recovered)]) == 0
        saved[path.suffix] = steps
    capsys.readouterr()


@pytest.mark.parametrize("suffix", [".rrd", ".mcap"])
@pytest.mark.parametrize("fraction", [0.35, 0.6, 0.85])
def test_a_file_cut_anywhere_recovers_its_whole_blocks(tmp_path, suffix, fraction, capsys):
    from logging_tools import EpisodeLogger

    env = EpisodeLogger(ToyDelayEnv(episode_steps=200), tmp_path / "full", flush_every=20)
    env.reset(seed=1)
    for step in range(200):
        env.step(constant_policy(step))
    env.close()
    full = next(path for path in env.files if path.suffix == suffix)
    reference = read_episode(full)
    data = full.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(data[: int(len(data) * fraction)])
    assert main(["recover", str(cut)]) == 0
    steps = int(re.search(r"recovered (\d+) steps", capsys.readouterr().out).group(1))
    assert steps % 20 == 0 and 0 < steps <= 200
    episode = read_episode(cut.with_name(f"cut.recovered{suffix}"))
    np.testing.assert_array_equal(episode.time, reference.time[:steps])
    for name, values in reference.data.items():
        np.testing.assert_array_equal(episode.data[name], values[:steps])


def test_a_damaged_mcap_chunk_is_reported_with_its_place(tmp_path, capsys):
    """Chunks are zstd frames with a content checksum: one flipped bit is caught on reading."""
    import mcap.reader
    import zstandard

    from logging_tools import EpisodeLogger
    from logging_tools.errors import NotALogFileError

    env = EpisodeLogger(ToyDelayEnv(episode_steps=200), tmp_path / "full", formats=("mcap",), flush_every=50)
    env.reset(seed=1)
    for step in range(200):
        env.step(constant_policy(step))
    env.close()
    data = bytearray(env.files[0].read_bytes())
    with open(env.files[0], "rb") as stream:
        chunk = mcap.reader.make_reader(stream).get_summary().chunk_indexes[1]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x04  # inside the compressed records
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(NotALogFileError, match=rf"damaged\.mcap .*chunk at byte {chunk.chunk_start_offset} is damaged"):
        read_episode(damaged)
    assert main(["verify", str(damaged)]) == 2
    assert f"chunk at byte {chunk.chunk_start_offset} is damaged" in capsys.readouterr().err
    with open(damaged, "rb") as stream, pytest.raises(zstandard.ZstdError):  # the mcap library sees it too
        for _ in mcap.reader.make_reader(stream).iter_messages():
            pass
