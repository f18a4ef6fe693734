"""The MCAP reader on record layouts our writer does not make (other compressions, no chunks,
messages of varying length) and on a damaged record that our writer does make."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from logging_tools.mcap_reader import _message_class, read_mcap_columns
from logging_tools.mcap_schema import RECORD_HEADER, SCHEMA_NAME, series_file_descriptor_set
from logging_tools.mcap_writer import McapEpisodeWriter
from logging_tools.series import SeriesSpec

STEPS = 40


def write_with_mcap_writer(path, compression: CompressionType, chunked: bool) -> None:
    """``/obs/x`` (two values, the second 0 at odd steps: proto3 leaves it out) and ``/reward``,
    written by the ``mcap`` package's writer in chunks of a few messages, or in none."""
    schema = series_file_descriptor_set()
    series = _message_class(schema)
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=compression, use_chunking=chunked, chunk_size=512)
        writer.start()
        schema_id = writer.register_schema(SCHEMA_NAME, "protobuf", schema)
        x_id = writer.register_channel("/obs/x", "protobuf", schema_id)
        reward_id = writer.register_channel("/reward", "protobuf", schema_id)
        for step in range(1, STEPS + 1):
            t = 0.1 * step
            for channel_id, values in ((x_id, [step, step % 2]), (reward_id, [-step])):
                message = series(t=t, step=step, values=values)
                writer.add_message(channel_id, round(t * 1e9), message.SerializeToString(), 0)
        writer.finish()


@pytest.mark.parametrize(
    ("compression", "chunked"),
    [
        (CompressionType.ZSTD, True),
        (CompressionType.LZ4, True),
        (CompressionType.NONE, True),
        (CompressionType.NONE, False),
    ],
)
def test_every_message_layout_of_the_mcap_writer_is_read(tmp_path, compression, chunked):
    path = tmp_path / "other.mcap"
    write_with_mcap_writer(path, compression, chunked)
    columns = read_mcap_columns(path)
    steps = np.arange(1, STEPS + 1)
    assert columns.complete and columns.damaged == ()
    np.testing.assert_array_equal(columns.steps, steps)
    np.testing.assert_allclose(columns.time, 0.1 * steps)
    np.testing.assert_array_equal(columns.values["obs/x"], np.c_[steps, steps % 2])
    np.testing.assert_array_equal(columns.values["reward"], -steps[:, None])


@pytest.fixture
def our_file(tmp_path):
    layout = [
        SeriesSpec("time", (), "float64", ("time",)),
        SeriesSpec("obs/x", (2,), "float64", ("x0", "x1")),
        SeriesSpec("reward", (), "float64", ("reward",)),
    ]
    path = tmp_path / "ours.mcap"
    with open(path, "xb") as stream:
        writer = McapEpisodeWriter(stream, path, capacity=10)
        writer.begin(layout, {"scenario": "toy", "dt": 0.1})
        for start in range(0, STEPS, 10):
            steps = np.arange(start + 1, start + 11)
            x = np.c_[steps, -steps].astype(float)
            writer.write_block(0.1 * steps, steps, [("obs/x", x), ("reward", steps[:, None] * 1.0)])
        writer.finish()
    return path


def record_offsets(data: bytes, opcode: int) -> list[int]:
    """Offsets of the data section's records of ``opcode``."""
    offsets, offset = [], 8
    while offset + RECORD_HEADER.size <= len(data):
        found, length = RECORD_HEADER.unpack_from(data, offset)
        if found == 0x0F:  # data end
            break
        if found == opcode:
            offsets.append(offset)
        offset += RECORD_HEADER.size + length
    return offsets


def test_a_channel_record_whose_fields_run_past_its_end_is_damage(our_file, tmp_path):
    """The whole record is parsed (by ``mcap.records``): a damaged length anywhere in it shows."""
    data = bytearray(our_file.read_bytes())
    channel = record_offsets(bytes(data), 0x04)[1]  # the /reward channel
    # Its message encoding's length, after channel id, schema id and the topic.
    body = channel + RECORD_HEADER.size
    (topic_length,) = struct.unpack_from("<I", data, body + 4)
    data[body + 8 + topic_length + 3] ^= 0x80
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"record at byte {channel} is cut short"):
        read_mcap_columns(damaged)
    columns = read_mcap_columns(damaged, salvage=True)
    assert [(part.offset, part.what) for part in columns.damaged] == [(channel, "record")]
    assert list(columns.values) == ["obs/x"]  # its channel is unknown: its messages are not read
    np.testing.assert_array_equal(columns.steps, np.arange(1, STEPS + 1))
