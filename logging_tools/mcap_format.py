"""Episode logs as MCAP: one protobuf channel per series, chunked, zstd-compressed, indexed.

Encoding
--------
Every series is one channel (topic ``/obs/x``, ``/action``, ``/info/truth``, ...) with message
encoding ``protobuf`` and one shared schema, ``delay_id.Series``::

    syntax = "proto3";
    package delay_id;
    message Series {
      double t = 1;              // simulation time, seconds
      fixed64 step = 2;          // number of step() calls so far (1 for the first step)
      repeated double values = 3; // the series' values at this step, flattened (C order)
    }

Protobuf was chosen because both consumers decode it into values: Foxglove plots
``/info/truth.values[0]``, and ``rerun mcap convert`` turns each message into a struct column
``delay_id.Series:message`` with fields ``t``, ``step`` and ``values`` (a JSON channel would come
out of the converter as raw bytes). A message's log time is its simulation time in nanoseconds,
its ``sequence`` the step index.

Every field has a fixed width (``fixed64``, not a varint, for ``step``), so all messages of a
channel have the same length and a block of steps is encoded with numpy in one go: one
structured array row per step holding every channel's complete MCAP message record. The writer
emits the records itself (the ``mcap`` package's ``Writer`` costs microseconds per message) and
uses ``mcap.records`` for everything else. Each chunk is one zstd frame with a content checksum,
which every zstd decoder verifies; the chunk's own CRC field is 0 (MCAP's "not computed"). Per episode: a ``delay_id.episode`` metadata record
(every value JSON-encoded), the scenario file as an attachment, and at the end a
``delay_id.episode_end`` metadata record; a summary with schemas, channels, statistics and
chunk, attachment and metadata indexes.

The reader parses records itself so that it also reads what a killed writer left: every chunk
that was written whole.
"""

from __future__ import annotations

import functools
import json
import math
import struct
import threading
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from .columns import DamagedPart, RawColumns, align_series, seconds_to_nanoseconds
from .errors import foreign_file_error
from .salvage import next_mcap_chunk
from .series import TIME_SERIES, SeriesSpec

MCAP_MAGIC = b"\x89MCAP0\r\n"
SCHEMA_NAME = "delay_id.Series"
EPISODE_METADATA = "delay_id.episode"
EPISODE_END_METADATA = "delay_id.episode_end"
LIBRARY = "delay-id logging_tools"
_COMPRESSION = "zstd"

# Protobuf field keys: (field number << 3) | wire type; 1 = 64-bit, 2 = length-delimited.
_KEY_T = (1 << 3) | 1
_KEY_STEP = (2 << 3) | 1
_KEY_VALUES = (3 << 3) | 2
_MESSAGE_FIXED_LENGTH = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_RECORD_HEADER = struct.Struct("<BQ")
_CHUNK_HEADER = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc


def series_file_descriptor_set() -> bytes:
    """The ``delay_id.Series`` schema as a serialised ``FileDescriptorSet`` (MCAP schema data)."""
    descriptor_set = descriptor_pb2.FileDescriptorSet()
    file = descriptor_set.file.add()
    file.name = "delay_id/series.proto"
    file.package = "delay_id"
    file.syntax = "proto3"
    message = file.message_type.add()
    message.name = "Series"
    field_type = descriptor_pb2.FieldDescriptorProto
    for number, (name, kind, label) in enumerate(
        (
            ("t", field_type.TYPE_DOUBLE, field_type.LABEL_OPTIONAL),
            ("step", field_type.TYPE_FIXED64, field_type.LABEL_OPTIONAL),
            ("values", field_type.TYPE_DOUBLE, field_type.LABEL_REPEATED),
        ),
        start=1,
    ):
        field = message.field.add()
        field.name, field.number, field.type, field.label = name, number, kind, label
    return descriptor_set.SerializeToString()


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _record(record: Any) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _metadata_values(values: Mapping[str, Any]) -> dict[str, str]:
    return {str(key): json.dumps(value, sort_keys=True) for key, value in values.items()}


def meta_from_metadata_records(records: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    """Episode metadata from the ``delay_id.episode`` and ``delay_id.episode_end`` records.

    Parameters
    ----------
    records : mapping of record name to its key/value strings (values JSON-encoded)
    """

    def decode(values: Mapping[str, str]) -> dict[str, Any]:
        decoded = {}
        for key, text in values.items():
            try:
                decoded[key] = json.loads(text)
            except ValueError:
                decoded[key] = text
        return decoded

    meta = decode(records.get(EPISODE_METADATA, {}))
    if EPISODE_END_METADATA in records:
        meta["end"] = decode(records[EPISODE_END_METADATA])
    return meta


def _row_dtype(channels: Sequence[tuple[int, int]]) -> tuple[np.dtype, list[int]]:
    """Structured dtype of one step: every channel's whole MCAP message record, back to back.

    Parameters
    ----------
    channels : sequence of (channel id, width)

    Returns
    -------
    dtype : numpy.dtype
        Packed (unaligned) dtype with fields ``c{i}_<part>``.
    offsets : list of int
        Byte offset of each channel's record inside a row.
    """
    fields: list[tuple[str, Any]] = []
    offsets = []
    position = 0
    for index, (_, width) in enumerate(channels):
        prefix = f"c{index}_"
        length_bytes = _varint(8 * width)
        part: list[tuple[str, Any]] = [
            (prefix + "opcode", "u1"),
            (prefix + "length", "<u8"),
            (prefix + "channel", "<u2"),
            (prefix + "sequence", "<u4"),
            (prefix + "log_time", "<u8"),
            (prefix + "publish_time", "<u8"),
            (prefix + "key_t", "u1"),
            (prefix + "t", "<f8"),
            (prefix + "key_step", "u1"),
            (prefix + "step", "<u8"),
        ]
        if width:
            part += [
                (prefix + "key_values", "u1"),
                (prefix + "values_length", "u1", (len(length_bytes),)),
                (prefix + "values", "<f8", (width,)),
            ]
        offsets.append(position)
        position += np.dtype(part).itemsize
        fields += part
    return np.dtype(fields), offsets


# The part of a message record that changes from step to step and is the same in every channel:
# sequence, log time and publish time (the record's fixed fields), then the protobuf fields t
# and step with their keys.
_STEP_FIELDS = np.dtype(
    [
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
        ("key_t", "u1"),
        ("t", "<f8"),
        ("key_step", "u1"),
        ("step", "<u8"),
    ]
)
_STEP_FIELDS_OFFSET = _RECORD_HEADER.size + 2  # after opcode, record length and channel id


class _RowTemplate:
    """Rows of message records with their constant fields filled in: one row per step.

    Shared by every writer of the same channels (a vector env's episodes), which is safe because
    :meth:`McapEpisodeWriter.write_block` sets every varying field of the rows it uses, and
    compresses them, while holding :attr:`lock`.

    Attributes
    ----------
    rows : numpy.ndarray, shape (capacity,)
        Packed structured rows (see :func:`_row_dtype`).
    record_offsets : list of int
        Byte offset of each channel's record inside a row.
    step_fields : numpy.ndarray, shape (capacity,)
        One block's :data:`_STEP_FIELDS`, filled once per block and copied into every channel.
    step_field_slots, value_slots : list of numpy.ndarray
        Per channel, views of ``rows``: its step fields (as raw bytes) and its values (None for
        a channel of width 0).
    lock : threading.Lock
    """

    def __init__(self, channels: tuple[tuple[int, int], ...], capacity: int) -> None:
        dtype, self.record_offsets = _row_dtype(channels)
        self.rows = rows = np.zeros(capacity, dtype)
        for index, (channel_id, width) in enumerate(channels):
            prefix = f"c{index}_"
            rows[prefix + "opcode"] = int(Opcode.MESSAGE)
            rows[prefix + "length"] = (
                _MESSAGE_FIXED_LENGTH
                + 18
                + (1 + len(_varint(8 * width)) + 8 * width if width else 0)
            )
            rows[prefix + "channel"] = channel_id
            if width:
                rows[prefix + "key_values"] = _KEY_VALUES
                rows[prefix + "values_length"] = np.frombuffer(_varint(8 * width), np.uint8)
        self.step_fields = np.zeros(capacity, _STEP_FIELDS)
        self.step_fields["key_t"] = _KEY_T
        self.step_fields["key_step"] = _KEY_STEP
        raw = np.dtype((np.void, _STEP_FIELDS.itemsize))
        self.step_fields_raw = self.step_fields.view(raw)
        self.step_field_slots = [
            np.ndarray((capacity,), raw, rows, offset + _STEP_FIELDS_OFFSET, (dtype.itemsize,))
            for offset in self.record_offsets
        ]
        self.value_slots = [
            rows[f"c{index}_values"] if width else None for index, (_, width) in enumerate(channels)
        ]
        self.channel_ids = [channel_id for channel_id, _ in channels]
        self.lock = threading.Lock()
        self._indexes: dict[int, np.ndarray] = {}

    def message_indexes(self, count: int) -> np.ndarray:
        """The message index records of a block of ``count`` steps, one per channel, with every
        field but the log times filled in (those of the last two lengths are kept: full blocks
        and an episode's last, shorter one)."""
        indexes = self._indexes
        index = indexes.pop(count, None)  # put back last: most recently used
        if index is None:
            index_dtype = np.dtype(
                [
                    ("opcode", "u1"),
                    ("length", "<u8"),
                    ("channel", "<u2"),
                    ("pairs_length", "<u4"),
                    ("pairs", "<u8", (count, 2)),
                ]
            )
            index = np.empty(len(self.channel_ids), index_dtype)
            index["opcode"] = int(Opcode.MESSAGE_INDEX)
            index["length"] = index_dtype.itemsize - _RECORD_HEADER.size
            index["channel"] = self.channel_ids
            index["pairs_length"] = 16 * count
            row_offsets = np.arange(count, dtype=np.uint64) * np.uint64(self.rows.dtype.itemsize)
            index["pairs"][:, :, 1] = (
                row_offsets[None, :] + np.asarray(self.record_offsets, np.uint64)[:, None]
            )
            while len(indexes) > 1:
                del indexes[next(iter(indexes))]
        indexes[count] = index
        return index


@functools.lru_cache(maxsize=8)
def _row_template(channels: tuple[tuple[int, int], ...], capacity: int) -> _RowTemplate:
    """The :class:`_RowTemplate` of these channels (ids and widths) and block capacity."""
    return _RowTemplate(channels, capacity)


@dataclass(frozen=True)
class _LayoutRecords:
    """The schema and channel records of one layout, encoded once (see :func:`_layout_records`)."""

    schema: Schema
    channels: tuple[Channel, ...]
    schema_data: bytes
    data: bytes  # the channel records
    widths: tuple[tuple[int, int], ...]  # (channel id, width) per channel


@functools.lru_cache(maxsize=16)
def _layout_records(layout: tuple[SeriesSpec, ...]) -> _LayoutRecords:
    """The ``delay_id.Series`` schema and one channel per series of ``layout`` (time excluded)."""
    schema = Schema(id=1, name=SCHEMA_NAME, encoding="protobuf", data=series_file_descriptor_set())
    channels = []
    widths = []
    for spec in layout:
        if spec.name == TIME_SERIES:
            continue
        channel = Channel(
            id=len(channels) + 1,
            topic="/" + spec.name,
            message_encoding="protobuf",
            schema_id=schema.id,
            metadata={
                "shape": json.dumps(list(spec.shape)),
                "dtype": spec.dtype,
                "labels": json.dumps(list(spec.labels)),
            },
        )
        channels.append(channel)
        widths.append((channel.id, spec.width))
    data = b"".join(_record(channel) for channel in channels)
    return _LayoutRecords(schema, tuple(channels), _record(schema), data, tuple(widths))


class McapEpisodeWriter:
    """Streams one episode into one MCAP file, one chunk per block of steps.

    Parameters
    ----------
    stream : binary file object
        Open for writing at position 0 (the caller created the file exclusively).
    path : pathlib.Path
        The file's path, for error messages.
    capacity : int
        Most steps in one block (the logger's ``flush_every``).
    compression_level : int
        zstd level; the fast level -1 compresses these regular records within 10 % of level 3
        at a third of its cost.
    """

    def __init__(
        self, stream: IO[bytes], path: Path, *, capacity: int, compression_level: int = -1
    ) -> None:
        self.path = Path(path)
        self._stream = stream
        self._capacity = int(capacity)
        self._compressor = zstandard.ZstdCompressor(level=compression_level, write_checksum=True)
        self._offset = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._message_count = 0
        self._channel_message_counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time = 0
        self._rows: _RowTemplate | None = None
        self._names: list[str] = []
        self._channel_records = b""  # encoded once per layout, written again in the summary
        self._closed = False
        self._write(MCAP_MAGIC + _record(Header(profile="", library=LIBRARY)))
        self._stream.flush()

    def _write(self, data: bytes | memoryview) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def begin(self, layout: Sequence[SeriesSpec], meta: Mapping[str, Any]) -> None:
        """Register the schema and one channel per series; write the metadata and attachment."""
        records = _layout_records(tuple(layout))
        self._schemas.append(records.schema)
        self._channels.extend(records.channels)
        self._channel_records = records.data
        for channel in records.channels:
            self._channel_message_counts[channel.id] = 0
        self._names.extend(channel.topic[1:] for channel in records.channels)
        widths = records.widths
        self._write(records.schema_data + records.data)
        self._prepare_rows(widths)
        self.write_metadata(EPISODE_METADATA, meta)
        source = meta.get("scenario_source")
        if source:
            name = f"{meta.get('scenario') or 'scenario'}.toml"
            self._write_attachment(name, "application/toml", str(source).encode())
        self._stream.flush()

    def _prepare_rows(self, channels: Sequence[tuple[int, int]]) -> None:
        self._rows = _row_template(tuple(channels), self._capacity)

    def write_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Write a metadata record (every value JSON-encoded) and index it."""
        data = _record(Metadata(name=name, metadata=_metadata_values(values)))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._offset, length=len(data), name=name)
        )
        self._write(data)
        self._stream.flush()

    def _write_attachment(self, name: str, media_type: str, payload: bytes) -> None:
        attachment = Attachment(
            create_time=0, log_time=0, name=name, media_type=media_type, data=payload
        )
        data = _record(attachment)
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=self._offset,
                length=len(data),
                create_time=0,
                log_time=0,
                data_size=len(payload),
                name=name,
                media_type=media_type,
            )
        )
        self._write(data)

    def write_block(
        self,
        time: np.ndarray,
        steps: np.ndarray,
        columns: Sequence[tuple[str, np.ndarray]],
        nanoseconds: np.ndarray | None = None,
    ) -> None:
        """Write ``k`` steps of every series as one compressed chunk and its message indexes.

        Parameters
        ----------
        time : numpy.ndarray, shape (k,)
            Simulation time in seconds (log time = round(time * 1e9) ns, clipped at 0).
        steps : numpy.ndarray of int64, shape (k,)
            Step indices.
        columns : sequence of (str, numpy.ndarray of shape (k, width))
            Series values, in the order of the layout given to :meth:`begin`.
        nanoseconds : numpy.ndarray of int64, shape (k,), optional
            ``seconds_to_nanoseconds(time)``, when the caller has it already.
        """
        count = len(time)
        template = self._rows
        if count == 0 or template is None:
            return
        if count > len(template.rows):
            raise ValueError(
                f"a block of {count} steps is longer than the capacity {len(template.rows)}"
            )
        log_time = (seconds_to_nanoseconds(time) if nanoseconds is None else nanoseconds).view(
            np.uint64
        )
        start_time, end_time = int(log_time.min()), int(log_time.max())
        with template.lock:
            step_fields = template.step_fields[:count]
            step_fields["sequence"] = steps & 0xFFFFFFFF
            step_fields["log_time"] = log_time
            step_fields["publish_time"] = log_time
            step_fields["t"] = time
            step_fields["step"] = steps
            step_fields_raw = template.step_fields_raw[:count]
            for slot in template.step_field_slots:
                slot[:count] = step_fields_raw
            for slot, (_, values) in zip(template.value_slots, columns):
                if slot is not None:
                    slot[:count] = values
            records = memoryview(template.rows[:count]).cast("B")
            compressed = self._compressor.compress(records)
            # The chunk's CRC field is 0 ("not computed", which MCAP allows): the zstd frame
            # carries a checksum of its content instead, verified by every zstd decoder at a
            # quarter of a CRC32's cost.
            records_length, records_crc = len(records), 0
            compressed_length = len(compressed)
            chunk_start = self._offset
            chunk_body_length = _CHUNK_HEADER.size + 4 + len(_COMPRESSION) + 8 + compressed_length
            header = (
                _RECORD_HEADER.pack(Opcode.CHUNK, chunk_body_length)
                + _CHUNK_HEADER.pack(start_time, end_time, records_length, records_crc)
                + struct.pack("<I", len(_COMPRESSION))
                + _COMPRESSION.encode()
                + struct.pack("<Q", compressed_length)
            )
            self._write(header)
            self._write(compressed)
            index_start = self._offset
            # One message index record per channel, all at once: (log time, offset) pairs.
            indexes = template.message_indexes(count)
            indexes["pairs"][:, :, 0] = log_time
            index_data = memoryview(indexes).cast("B")
            index_length = len(index_data)
            self._write(index_data)
        index_offsets = {
            channel.id: index_start + i * indexes.dtype.itemsize
            for i, channel in enumerate(self._channels)
        }
        for channel in self._channels:
            self._channel_message_counts[channel.id] += count
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_time,
                message_end_time=end_time,
                chunk_start_offset=chunk_start,
                chunk_length=index_start - chunk_start,
                message_index_offsets=index_offsets,
                message_index_length=index_length,
                compression=_COMPRESSION,
                compressed_size=compressed_length,
                uncompressed_size=records_length,
            )
        )
        self._message_count += count * len(self._channels)
        self._start_time = (
            start_time if self._start_time is None else min(self._start_time, start_time)
        )
        self._end_time = max(self._end_time, end_time)
        self._stream.flush()

    def wait(self) -> None:
        """Nothing to wait for: :meth:`write_block` returns once its chunk is in the file."""

    def abort(self) -> None:
        """Stop writing after a failed write: close the file as it is, raising nothing for it.

        What reached the file stays: every whole chunk can be read back (``delay-logs recover``).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.close()
        except OSError:
            pass

    def finish(self) -> None:
        """Write the data end, the summary and the footer; close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._offset
        groups: list[tuple[Opcode, bytes]] = [
            (Opcode.SCHEMA, b"".join(_record(schema) for schema in self._schemas)),
            (Opcode.CHANNEL, self._channel_records),
            (
                Opcode.STATISTICS,
                _record(
                    Statistics(
                        message_count=self._message_count,
                        schema_count=len(self._schemas),
                        channel_count=len(self._channels),
                        attachment_count=len(self._attachment_indexes),
                        metadata_count=len(self._metadata_indexes),
                        chunk_count=len(self._chunk_indexes),
                        message_start_time=self._start_time or 0,
                        message_end_time=self._end_time,
                        channel_message_counts=dict(self._channel_message_counts),
                    )
                ),
            ),
            (Opcode.CHUNK_INDEX, b"".join(_record(index) for index in self._chunk_indexes)),
            (
                Opcode.ATTACHMENT_INDEX,
                b"".join(_record(index) for index in self._attachment_indexes),
            ),
            (Opcode.METADATA_INDEX, b"".join(_record(index) for index in self._metadata_indexes)),
        ]
        summary = bytearray()
        offsets = []
        for opcode, data in groups:
            if data:
                offsets.append(
                    SummaryOffset(
                        group_opcode=opcode,
                        group_start=summary_start + len(summary),
                        group_length=len(data),
                    )
                )
                summary += data
        summary_offset_start = summary_start + len(summary)
        for offset in offsets:
            summary += _record(offset)
        crc = zlib.crc32(bytes(summary))
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc
        )
        self._write(bytes(summary))
        self._write(
            _record(
                Footer(
                    summary_start=summary_start,
                    summary_offset_start=summary_offset_start,
                    summary_crc=crc,
                )
            )
        )
        self._write(MCAP_MAGIC)
        self._stream.flush()
        self._stream.close()


@dataclass
class _ChannelMessages:
    """A channel's message payloads as read: blocks of equal-length payloads, shape (m, length),
    from regular chunks, or single payloads."""

    topic: str
    schema_id: int
    blocks: list[np.ndarray | memoryview]


def _regular_chunk_payloads(records: memoryview) -> list[tuple[int, np.ndarray]] | None:
    """The payloads of a chunk written by :class:`McapEpisodeWriter`, without a loop per message.

    Such a chunk is a repetition of one row: one message record per channel, with the same
    lengths and channel ids in every row. Returns ``(channel id, payloads of shape (rows,
    length))`` per channel, or None for any other chunk.
    """
    size = len(records)
    layout = []
    seen = set()
    offset = 0
    while offset + _RECORD_HEADER.size + 2 <= size:
        opcode, length = _RECORD_HEADER.unpack_from(records, offset)
        if opcode != Opcode.MESSAGE or length < _MESSAGE_FIXED_LENGTH:
            return None
        (channel_id,) = struct.unpack_from("<H", records, offset + _RECORD_HEADER.size)
        if channel_id in seen:
            break
        seen.add(channel_id)
        layout.append((offset, length, channel_id))
        offset += _RECORD_HEADER.size + length
    period = offset
    if period == 0 or size % period:
        return None
    rows = np.frombuffer(records, np.uint8).reshape(size // period, period)
    header_length = _RECORD_HEADER.size + 2  # opcode, length, channel id
    for record_offset, _, _ in layout:
        headers = rows[:, record_offset : record_offset + header_length]
        if not (headers == headers[0]).all():
            return None
    payload_start = _RECORD_HEADER.size + _MESSAGE_FIXED_LENGTH
    return [
        (
            channel_id,
            rows[:, record_offset + payload_start : record_offset + _RECORD_HEADER.size + length],
        )
        for record_offset, length, channel_id in layout
    ]


def read_mcap_columns(path: Path, *, salvage: bool = False) -> RawColumns:
    """Read an episode MCAP file, finished or not.

    Parameters
    ----------
    path : pathlib.Path
    salvage : bool, default False
        Skip a chunk that fails to decode (and, in a finished file, a damaged record header, up
        to the next chunk) instead of raising; every part skipped is in ``damaged``.

    Returns
    -------
    RawColumns
        Steps, time, values per series and metadata; ``complete`` is False for a file whose
        writer never wrote the footer (every whole chunk is still read).

    Raises
    ------
    ValueError
        When the file is not MCAP or a record is malformed (without ``salvage``).
    NotALogFileError
        When the file is MCAP but not one of our logs (see :mod:`logging_tools.episode`).
    """
    data = memoryview(Path(path).read_bytes())
    if bytes(data[: len(MCAP_MAGIC)]) != MCAP_MAGIC:
        raise ValueError("not an MCAP file (bad magic)")
    schemas: dict[int, tuple[str, str, bytes]] = {}
    channels: dict[int, _ChannelMessages] = {}
    metadata: dict[str, dict[str, str]] = {}
    library: list[str] = []
    damaged: list[DamagedPart] = []
    complete = False
    offset = len(MCAP_MAGIC)
    size = len(data)
    # A finished file ends with the magic: a record running past its end is damage, not a cut.
    ends_with_magic = size >= 2 * len(MCAP_MAGIC) and bytes(data[-len(MCAP_MAGIC) :]) == MCAP_MAGIC
    decompressor = zstandard.ZstdDecompressor()

    def handle(opcode: int, body: memoryview) -> None:
        if opcode == Opcode.SCHEMA:
            schema_id, name_length = struct.unpack_from("<HI", body, 0)
            position = 6
            name = bytes(body[position : position + name_length]).decode()
            position += name_length
            (encoding_length,) = struct.unpack_from("<I", body, position)
            position += 4
            encoding = bytes(body[position : position + encoding_length]).decode()
            position += encoding_length
            (data_length,) = struct.unpack_from("<I", body, position)
            position += 4
            schemas[schema_id] = (name, encoding, bytes(body[position : position + data_length]))
        elif opcode == Opcode.CHANNEL:
            channel_id, schema_id, topic_length = struct.unpack_from("<HHI", body, 0)
            topic = bytes(body[8 : 8 + topic_length]).decode()
            channels.setdefault(channel_id, _ChannelMessages(topic, schema_id, []))
        elif opcode == Opcode.METADATA:
            (name_length,) = struct.unpack_from("<I", body, 0)
            name = bytes(body[4 : 4 + name_length]).decode()
            position = 4 + name_length
            (map_length,) = struct.unpack_from("<I", body, position)
            position += 4
            end = position + map_length
            values = {}
            while position < end:
                (key_length,) = struct.unpack_from("<I", body, position)
                key = bytes(body[position + 4 : position + 4 + key_length]).decode()
                position += 4 + key_length
                (value_length,) = struct.unpack_from("<I", body, position)
                values[key] = bytes(body[position + 4 : position + 4 + value_length]).decode()
                position += 4 + value_length
            metadata[name] = values
        elif opcode == Opcode.HEADER:
            (profile_length,) = struct.unpack_from("<I", body, 0)
            position = 4 + profile_length
            (library_length,) = struct.unpack_from("<I", body, position)
            library.append(bytes(body[position + 4 : position + 4 + library_length]).decode())

    def handle_chunk(chunk_offset: int, body: memoryview) -> None:
        """Hand every message of a chunk to its channel; nothing at all if the chunk is damaged."""
        records = _chunk_records(chunk_offset, body, decompressor)
        regular = _regular_chunk_payloads(records)
        if regular is not None:
            for channel_id, block in regular:
                if channel_id in channels:
                    channels[channel_id].blocks.append(block)
            return
        found: list[tuple[_ChannelMessages, memoryview]] = []
        inner = 0
        while inner + _RECORD_HEADER.size <= len(records):
            inner_opcode, inner_length = _RECORD_HEADER.unpack_from(records, inner)
            inner_body = inner + _RECORD_HEADER.size
            if inner_opcode == Opcode.MESSAGE:
                (channel_id,) = struct.unpack_from("<H", records, inner_body)
                channel = channels.get(channel_id)
                if channel is not None:
                    found.append(
                        (
                            channel,
                            records[inner_body + _MESSAGE_FIXED_LENGTH : inner_body + inner_length],
                        )
                    )
            else:
                handle(inner_opcode, records[inner_body : inner_body + inner_length])
            inner = inner_body + inner_length
        for channel, payload in found:
            channel.blocks.append(payload)

    last_chunk_end = -math.inf  # time of the last step of the chunks passed so far
    while offset + _RECORD_HEADER.size <= size:
        opcode, length = _RECORD_HEADER.unpack_from(data, offset)
        body_start = offset + _RECORD_HEADER.size
        unknown = salvage and opcode not in _OUR_OPCODES
        if unknown or body_start + length > size:
            # Past the end of an unfinished file: cut off by a killed writer. Anything else is a
            # damaged record header: go on at the next chunk that reads as one.
            if unknown or (salvage and ends_with_magic):
                resume = next_mcap_chunk(data, offset + 1)
                next_start = math.inf
                if resume is not None:
                    next_start = (
                        _CHUNK_HEADER.unpack_from(data, resume + _RECORD_HEADER.size)[0] / 1e9
                    )
                within = (last_chunk_end, next_start)
                damaged.append(
                    DamagedPart(
                        offset,
                        "record",
                        "its header is damaged",
                        time_within=within,
                        to_end=resume is None,
                    )
                )
                if resume is not None:
                    offset = resume
                    continue
            break
        body = data[body_start : body_start + length]
        record_offset, offset = offset, body_start + length
        if opcode == Opcode.DATA_END:
            complete = ends_with_magic
            break
        try:
            if opcode == Opcode.CHUNK:
                if length >= _CHUNK_HEADER.size:
                    last_chunk_end = max(
                        last_chunk_end, _CHUNK_HEADER.unpack_from(body, 0)[1] / 1e9
                    )
                handle_chunk(record_offset, body)
            elif opcode == Opcode.MESSAGE:
                (channel_id,) = struct.unpack_from("<H", body, 0)
                channel = channels.get(channel_id)
                if channel is not None:
                    channel.blocks.append(body[_MESSAGE_FIXED_LENGTH:])
            else:
                handle(opcode, body)
        except (ValueError, struct.error) as error:  # UnicodeDecodeError is a ValueError
            if not salvage:
                raise ValueError(str(error)) from None
            what = "chunk" if opcode == Opcode.CHUNK else "record"
            start_time = end_time = None
            if opcode == Opcode.CHUNK and length >= _CHUNK_HEADER.size:
                start_time, end_time = (
                    value / 1e9 for value in _CHUNK_HEADER.unpack_from(body, 0)[:2]
                )
            damaged.append(
                DamagedPart(record_offset, what, _damage_text(error), start_time, end_time)
            )

    if not _is_our_mcap(schemas, channels, metadata, library):
        raise foreign_file_error(
            path, "topics", sorted({channel.topic for channel in channels.values()})
        )
    per_series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    time_parts: tuple[np.ndarray, np.ndarray] | None = None
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        if schema is None or schema[0] != SCHEMA_NAME:
            continue
        steps, times, values = _decode_series(channel.blocks, schema[2])
        per_series[channel.topic.lstrip("/")] = (steps, values)
        if time_parts is None:
            time_parts = (steps, times.reshape(-1, 1))
    if time_parts is not None:
        per_series[TIME_SERIES] = time_parts
    steps, values = align_series(per_series)
    time_values = values.pop(TIME_SERIES, None)
    time = time_values[:, 0] if time_values is not None else steps.astype(np.float64)
    return RawColumns(
        steps=steps,
        time=time,
        values=values,
        meta=meta_from_metadata_records(metadata),
        complete=complete,
        damaged=tuple(damaged),
    )


#: Opcodes of the records our writer writes (a salvaging read takes any other as damage).
_OUR_OPCODES = frozenset(
    {
        Opcode.HEADER,
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.MESSAGE,
        Opcode.CHUNK,
        Opcode.MESSAGE_INDEX,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT,
        Opcode.ATTACHMENT_INDEX,
        Opcode.STATISTICS,
        Opcode.METADATA,
        Opcode.METADATA_INDEX,
        Opcode.SUMMARY_OFFSET,
        Opcode.DATA_END,
        Opcode.FOOTER,
    }
)


def _chunk_records(chunk_offset: int, body: memoryview, decompressor: Any) -> memoryview:
    """The records of a chunk, decompressed and checked.

    Raises
    ------
    ValueError
        For a damaged chunk (its zstd frame, its checksum or its CRC fails), naming its offset.
    """
    _, _, uncompressed_size, crc = _CHUNK_HEADER.unpack_from(body, 0)
    position = _CHUNK_HEADER.size
    (compression_length,) = struct.unpack_from("<I", body, position)
    position += 4
    compression = bytes(body[position : position + compression_length]).decode()
    position += compression_length
    (records_length,) = struct.unpack_from("<Q", body, position)
    position += 8
    compressed = body[position : position + records_length]
    if compression == "zstd":
        try:
            records = memoryview(
                decompressor.decompress(compressed, max_output_size=uncompressed_size)
            )
        except zstandard.ZstdError as error:  # a damaged frame, or its checksum fails
            raise ValueError(f"chunk at byte {chunk_offset} is damaged: {error}") from None
    elif compression == "":
        records = compressed
    elif compression == "lz4":
        import lz4.frame

        records = memoryview(lz4.frame.decompress(bytes(compressed)))
    else:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    if crc and zlib.crc32(records) != crc:
        raise ValueError(f"chunk at byte {chunk_offset} fails its CRC check")
    return records


def _damage_text(error: Exception) -> str:
    """Why a part is damaged, without the "chunk at byte N is damaged" the report says anyway."""
    text = str(error)
    return text.split(" is damaged: ", 1)[-1] if " is damaged: " in text else text


def _is_our_mcap(
    schemas: Mapping[int, tuple[str, str, bytes]],
    channels: Mapping[int, _ChannelMessages],
    metadata: Mapping[str, Any],
    library: Sequence[str],
) -> bool:
    """Whether what was read is one of our logs (see :mod:`logging_tools.episode`)."""
    if EPISODE_METADATA in metadata:
        return True
    if any(
        schemas.get(channel.schema_id, ("",))[0] == SCHEMA_NAME for channel in channels.values()
    ):
        return True
    return not channels and LIBRARY in library


def _decode_series(
    blocks: Sequence[np.ndarray | memoryview], schema_data: bytes
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode ``delay_id.Series`` payloads into (steps (m,), t (m,), values (m, width)).

    Payloads in the writer's fixed layout are decoded with numpy in one go; anything else
    (another protobuf writer's field order, varints, ...) goes through protobuf itself.

    Parameters
    ----------
    blocks : sequence of numpy.ndarray of uint8, shape (rows, length), or memoryview
        Payloads, in file order.
    schema_data : bytes
        The channel's schema (a serialised ``FileDescriptorSet``), for the general case.
    """
    if not blocks:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 0))
    lengths = {block.shape[1] if isinstance(block, np.ndarray) else len(block) for block in blocks}
    if len(lengths) == 1:
        length = lengths.pop()
        rows = np.concatenate(
            [
                block
                if isinstance(block, np.ndarray)
                else np.frombuffer(block, np.uint8).reshape(1, -1)
                for block in blocks
            ]
        )
        decoded = _decode_fixed_layout(np.ascontiguousarray(rows), length)
        if decoded is not None:
            return decoded
    payloads: list[bytes] = []
    for block in blocks:
        if isinstance(block, np.ndarray):
            payloads.extend(row.tobytes() for row in block)
        else:
            payloads.append(bytes(block))
    message_class = _message_class(schema_data)
    steps, times, values = [], [], []
    for payload in payloads:
        message = message_class.FromString(payload)
        steps.append(message.step)
        times.append(message.t)
        values.append(list(message.values))
    width = len(values[0])
    count = len(payloads)
    return (
        np.asarray(steps, np.int64),
        np.asarray(times, np.float64),
        np.asarray(values, np.float64).reshape(count, width),
    )


def _decode_fixed_layout(
    rows: np.ndarray, length: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Decode payloads of shape (m, length) written by :class:`McapEpisodeWriter`, else None."""
    count = len(rows)
    if length < 18:
        return None
    width_bytes = length - 18
    prefix = b""
    width = 0
    if width_bytes:
        for varint_length in (1, 2, 3):  # key byte, varint byte length, 8 bytes per value
            candidate, remainder = divmod(width_bytes - 1 - varint_length, 8)
            if remainder == 0 and candidate > 0 and len(_varint(8 * candidate)) == varint_length:
                width, prefix = candidate, bytes([_KEY_VALUES]) + _varint(8 * candidate)
                break
        else:
            return None
    fields: list[tuple[str, Any]] = [
        ("key_t", "u1"),
        ("t", "<f8"),
        ("key_step", "u1"),
        ("step", "<u8"),
    ]
    if width:
        fields += [("prefix", "u1", (len(prefix),)), ("values", "<f8", (width,))]
    decoded = rows.view(np.dtype(fields)).reshape(count)
    if not ((decoded["key_t"] == _KEY_T).all() and (decoded["key_step"] == _KEY_STEP).all()):
        return None
    if width and not (decoded["prefix"] == np.frombuffer(prefix, np.uint8)).all():
        return None
    values = decoded["values"].reshape(count, width) if width else np.zeros((count, 0))
    return (
        decoded["step"].astype(np.int64),
        decoded["t"].astype(np.float64),
        values.astype(np.float64),
    )


def _message_class(schema_data: bytes) -> Any:
    descriptor_set = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_set.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(SCHEMA_NAME))


def check_mcap_summary(path: Path) -> str | None:
    """Check an MCAP file with the ``mcap`` package's indexed reader.

    Returns
    -------
    str or None
        What is wrong (no summary, message counts that disagree with the statistics, a chunk
        that fails to decode), or None when the file is sound.
    """
    import mcap.reader
    from mcap.exceptions import McapError

    try:
        with open(path, "rb") as stream:
            reader = mcap.reader.make_reader(stream)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return "the MCAP summary (or its statistics) is missing"
            count = sum(1 for _ in reader.iter_messages(log_time_order=False))
    except (McapError, ValueError, struct.error) as error:
        return f"the mcap library cannot read it: {error}"
    if count != summary.statistics.message_count:
        return f"{count} messages, the statistics say {summary.statistics.message_count}"
    return None
