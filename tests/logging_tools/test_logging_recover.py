"""Recovering logs: a process killed with SIGKILL mid-episode (``delay-logs recover`` saves every
flushed step), a damaged file (``verify`` checks every file and says which failed; ``recover``
reads around the damaged part and says exactly which steps it lost)."""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import mcap.reader
import numpy as np
import pytest
from logging_toy_envs import ToyDelayEnv, constant_policy

from logging_tools import EpisodeLogger, NotALogFileError, read_episode
from logging_tools.cli import main
from logging_tools.conversion import recover

FLUSH_EVERY = 100

# the child imports the toy envs of this folder (the packages come from the installed project)
CHILD_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join(
        filter(None, [str(Path(__file__).parent), os.environ.get("PYTHONPATH")])
    ),
}

CHILD = """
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
        log_dir=str(tmp_path),
        flush_every=FLUSH_EVERY,
    )
    child = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=CHILD_ENV
    )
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
        assert (
            recovered.parent == path.parent
            and recovered.name == f"{path.stem}.recovered{path.suffix}"
        )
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

    env = EpisodeLogger(
        ToyDelayEnv(episode_steps=200), tmp_path / "full", formats=("mcap",), flush_every=50
    )
    env.reset(seed=1)
    for step in range(200):
        env.step(constant_policy(step))
    env.close()
    data = bytearray(env.files[0].read_bytes())
    with open(env.files[0], "rb") as stream:
        chunk = mcap.reader.make_reader(stream).get_summary().chunk_indexes[1]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= (
        0x04  # inside the compressed records
    )
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(
        NotALogFileError,
        match=rf"damaged\.mcap .*chunk at byte {chunk.chunk_start_offset} is damaged",
    ):
        read_episode(damaged)
    assert main(["verify", str(damaged)]) == 1  # a FAILED line (see the verify tests below)
    assert f"chunk at byte {chunk.chunk_start_offset} is damaged" in capsys.readouterr().out
    with (
        open(damaged, "rb") as stream,
        pytest.raises(zstandard.ZstdError),
    ):  # the mcap library sees it too
        for _ in mcap.reader.make_reader(stream).iter_messages():
            pass


# verify: every file checked, one line each


def damage_a_chunk(source, target, chunk_number: int = 1) -> int:
    """Copy ``source`` to ``target`` with one bit flipped inside a chunk's compressed records;
    returns the chunk's byte offset."""
    data = bytearray(source.read_bytes())
    with open(source, "rb") as stream:
        chunk = mcap.reader.make_reader(stream).get_summary().chunk_indexes[chunk_number]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x04
    target.write_bytes(bytes(data))
    return chunk.chunk_start_offset


@pytest.fixture(scope="module")
def three_files(tmp_path_factory):
    directory = tmp_path_factory.mktemp("verify")
    env = EpisodeLogger(ToyDelayEnv(episode_steps=200), directory, flush_every=50)
    env.reset(seed=1)
    for step in range(200):
        env.step(constant_policy(step))
    env.close()
    paths = {path.suffix: path for path in env.files}
    damaged = directory / "damaged.mcap"
    offset = damage_a_chunk(paths[".mcap"], damaged)
    return paths[".mcap"], damaged, paths[".rrd"], offset


def test_every_file_is_checked_and_a_damaged_one_fails(three_files, capsys):
    first, damaged, last, offset = three_files
    assert main(["verify", str(first), str(damaged), str(last)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3
    assert lines[0].startswith(f"{first}: ok")
    assert lines[1].startswith(f"{damaged}: FAILED: ")
    assert f"chunk at byte {offset} is damaged" in lines[1]
    assert lines[2].startswith(f"{last}: ok")


def test_a_missing_file_is_a_failed_line_too(three_files, tmp_path, capsys):
    first, _, last, _ = three_files
    missing = tmp_path / "missing.mcap"
    assert main(["verify", str(missing), str(first), str(last)]) == 1
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0] == f"{missing}: FAILED: no such file"
    assert lines[1].startswith(f"{first}: ok") and lines[2].startswith(f"{last}: ok")
    assert captured.err == ""


def test_every_file_ok_exits_0(three_files, capsys):
    first, _, last, _ = three_files
    assert main(["verify", str(first), str(last)]) == 0
    assert [line.split(": ")[1].split()[0] for line in capsys.readouterr().out.splitlines()] == [
        "ok",
        "ok",
    ]


def test_no_file_is_a_bad_command_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["verify"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


# recover: every part around a damaged one, and what was lost

STEPS = 2000
BLOCK = 100  # flush_every: 20 blocks, block k (from 0) holds steps 100 k + 1 to 100 (k + 1)


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    directory = tmp_path_factory.mktemp("salvage")
    env = EpisodeLogger(ToyDelayEnv(episode_steps=STEPS), directory, flush_every=BLOCK)
    env.reset(seed=2)
    for step in range(STEPS):
        env.step(constant_policy(step))
    env.close()
    files = {path.suffix: path for path in env.files}
    return files, read_episode(files[".mcap"])


def mcap_chunks(path):
    with open(path, "rb") as stream:
        return mcap.reader.make_reader(stream).get_summary().chunk_indexes


def rrd_data_messages(path):
    """(offset, payload length, entity, first step, last step) of each message that holds steps."""
    from rerun.chunk import RrdReader

    data = path.read_bytes()
    offset, messages = 12, []
    while True:
        kind, length = struct.unpack_from("<QQ", data, offset)
        if kind == 0:
            break
        messages.append((offset, kind, length))
        offset += 16 + length
    store_infos = b"".join(data[o : o + 16 + n] for o, kind, n in messages if kind == 1)
    found = []
    alone = path.with_name("alone.rrd")
    for offset, kind, length in messages:
        if kind != 2:
            continue
        alone.write_bytes(data[:12] + store_infos + data[offset : offset + 16 + length])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for chunk in RrdReader(alone).stream():
                if "step" in chunk.timeline_names:
                    steps = chunk.to_record_batch().column("step").to_numpy()
                    found.append(
                        (offset, length, chunk.entity_path, int(steps.min()), int(steps.max()))
                    )
    alone.unlink()
    return found


def damage(source, target, spans):
    """Copy ``source`` to ``target`` with each (offset, bytes) of ``spans`` written over it."""
    data = bytearray(source.read_bytes())
    for offset, replacement in spans:
        data[offset : offset + len(replacement)] = replacement
    target.write_bytes(bytes(data))


def lost_text(reference, first: int, last: int, places) -> str:
    t0, t1 = reference.time[first - 1], reference.time[last - 1]
    return f"lost steps {first}-{last} (t = {t0:g}-{t1:g} s): " + ", ".join(places)


def check_recovered(path, reference, lost_runs):
    """The recovered file holds every step but those of ``lost_runs``, with the logged values."""
    episode = read_episode(path)
    kept = np.ones(STEPS, bool)
    for first, last in lost_runs:
        kept[first - 1 : last] = False
    np.testing.assert_array_equal(episode.steps, reference.steps[kept])
    np.testing.assert_array_equal(episode.time, reference.time[kept])
    for name, values in reference.data.items():
        np.testing.assert_array_equal(episode.data[name], values[kept], err_msg=name)
    assert episode.complete and episode.meta["end"]["closed_by"] == "recovered"
    assert episode.meta["end"]["lost_steps"] == [list(run) for run in lost_runs]
    assert episode.meta["end"]["steps_logged"] == STEPS
    assert episode.meta["scenario"] == reference.meta["scenario"]


@pytest.mark.parametrize(
    ("chunk_numbers", "lost_runs"),
    [
        ([7], [(701, 800)]),  # one in the middle
        ([7, 8], [(701, 900)]),  # two side by side: one run of lost steps
        ([3, 12], [(301, 400), (1201, 1300)]),
        ([19], [(1901, 2000)]),  # the last one
        ([0], [(1, 100)]),  # the first one
    ],
)
def test_recover_reads_every_mcap_chunk_around_a_damaged_one(
    logged, tmp_path, capsys, chunk_numbers, lost_runs
):
    files, reference = logged
    chunks = mcap_chunks(files[".mcap"])
    assert len(chunks) == STEPS // BLOCK
    spans = []
    for number in chunk_numbers:  # flip a bit inside the compressed records
        place = chunks[number].chunk_start_offset + chunks[number].chunk_length // 2
        spans.append((place, bytes([files[".mcap"].read_bytes()[place] ^ 0x04])))
    damaged = tmp_path / "damaged.mcap"
    damage(files[".mcap"], damaged, spans)
    recovered = tmp_path / "damaged.recovered.mcap"
    assert main(["recover", str(damaged)]) == 0
    kept = STEPS - sum(last - first + 1 for first, last in lost_runs)
    places = {
        number: f"damaged chunk at byte {chunks[number].chunk_start_offset}"
        for number in chunk_numbers
    }
    runs = []
    for first, last in lost_runs:
        inside = [places[number] for number in chunk_numbers if first <= 100 * number + 1 <= last]
        runs.append(lost_text(reference, first, last, inside))
    expected = f"recovered {kept} of {STEPS} steps from {damaged} into {recovered}; " + "; ".join(
        runs
    )
    assert capsys.readouterr().out == expected + "\n"
    check_recovered(recovered, reference, lost_runs)
    assert main(["verify", str(recovered)]) == 0  # the lost steps are declared
    assert ": ok (" in capsys.readouterr().out


def test_recover_goes_on_after_a_damaged_mcap_record_header(logged, tmp_path, capsys):
    files, reference = logged
    chunk = mcap_chunks(files[".mcap"])[7]
    damaged = tmp_path / "damaged.mcap"
    damage(files[".mcap"], damaged, [(chunk.chunk_start_offset, b"\x77")])  # the chunk's opcode
    with pytest.raises(NotALogFileError, match="end record says 2000 steps, 1900 were read"):
        read_episode(damaged)  # a record of unknown kind is skipped, but the count tells
    assert main(["recover", str(damaged)]) == 0
    out = capsys.readouterr().out
    # The chunk's own times are lost with its header: those of the steps around it are said.
    when = f"after t = {reference.time[699]:g} s, before t = {reference.time[800]:g} s"
    assert f"lost steps 701-800 ({when}): damaged record at byte {chunk.chunk_start_offset}" in out
    check_recovered(tmp_path / "damaged.recovered.mcap", reference, [(701, 800)])


def test_recover_returns_what_was_lost(logged, tmp_path):
    files, reference = logged
    chunk = mcap_chunks(files[".mcap"])[7]
    place = chunk.chunk_start_offset + chunk.chunk_length // 2
    damaged = tmp_path / "damaged.mcap"
    damage(files[".mcap"], damaged, [(place, bytes([files[".mcap"].read_bytes()[place] ^ 0x04]))])
    result = recover(damaged)
    destination, steps = result  # the pair recover has always returned
    assert destination == tmp_path / "damaged.recovered.mcap" and steps == STEPS - 100
    assert result == (destination, steps) and result.total_steps == STEPS
    (run,) = result.lost
    assert (run.first, run.last, run.count) == (701, 800, 100)
    assert (run.start_time, run.end_time) == (reference.time[700], reference.time[799])
    assert [part.offset for part in run.parts] == [chunk.chunk_start_offset]


@pytest.fixture(scope="module")
def rrd_messages(logged):
    return rrd_data_messages(logged[0][".rrd"])


@pytest.mark.parametrize("where", ["payload", "header"])
def test_recover_reads_every_rrd_message_around_a_damaged_one(
    logged, rrd_messages, tmp_path, capsys, where
):
    files, reference = logged
    ((offset, length),) = [
        (o, n) for o, n, entity, first, last in rrd_messages if (entity, first) == ("/obs/x", 701)
    ]
    if where == "payload":  # rerun's LZ4 decoding fails on it
        spans = [(offset + 16 + length // 2, b"\xff" * 32)]
    else:  # a message kind that does not exist: the message header is damaged
        spans = [(offset, b"\x77")]
    damaged = tmp_path / "damaged.rrd"
    damage(files[".rrd"], damaged, spans)
    with pytest.raises(NotALogFileError, match="damaged"):
        read_episode(damaged)
    recovered = tmp_path / "damaged.recovered.rrd"
    assert main(["recover", str(damaged)]) == 0
    expected = (
        f"recovered {STEPS - 100} of {STEPS} steps from {damaged} into {recovered}; "
        + lost_text(reference, 701, 800, [f"damaged message at byte {offset}"])
    )
    assert capsys.readouterr().out == expected + "\n"
    check_recovered(recovered, reference, [(701, 800)])


def test_an_rrd_that_cannot_be_read_past_a_damaged_header_keeps_what_precedes(
    logged, rrd_messages, tmp_path, capsys
):
    """An unfinished file has no footer to find the messages after a damaged header by."""
    files, reference = logged
    (offset,) = [
        o for o, n, entity, first, last in rrd_messages if (entity, first) == ("/obs/x", 701)
    ]
    data = bytearray(files[".rrd"].read_bytes())
    data[offset] = 0x77
    damaged = tmp_path / "damaged.rrd"
    damaged.write_bytes(bytes(data[: len(data) - 100]))  # the trailer is gone too
    assert main(["recover", str(damaged)]) == 0
    recovered = tmp_path / "damaged.recovered.rrd"
    expected = (
        f"recovered 700 steps from {damaged} into {recovered}; "
        "nothing could be read from the damaged message"
    )
    assert capsys.readouterr().out == f"{expected} at byte {offset} on\n"
    episode = read_episode(recovered)
    np.testing.assert_array_equal(episode.steps, np.arange(1, 701))
    np.testing.assert_array_equal(episode.data["obs/x"], reference.data["obs/x"][:700])
