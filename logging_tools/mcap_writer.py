"""Writing an episode MCAP file: one chunk per block of steps, its records encoded with numpy.

The layout is described in :mod:`logging_tools.mcap_schema`. Every field of a message has a fixed
width, so a block of steps is one structured array row per step holding every channel's
complete MCAP message record. The writer emits those records itself (the ``mcap`` package's
``Writer`` costs microseconds per message) and uses ``mcap.records`` for everything else.
"""

from __future__ import annotations

import functools
import json
import struct
import threading
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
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

from .columns import seconds_to_nanoseconds
from .mcap_schema import (
    EPISODE_METADATA,
    KEY_STEP,
    KEY_T,
    KEY_VALUES,
    LIBRARY,
    MCAP_MAGIC,
    MESSAGE_FIXED_LENGTH,
    RECORD_HEADER,
    SCHEMA_NAME,
    SERIES_FIXED_LENGTH,
    metadata_values,
    series_file_descriptor_set,
    varint,
)
from .series import TIME_SERIES, SeriesSpec

_COMPRESSION = "zstd"
_CHUNK_HEADER = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc


def _record(record: Any) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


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
        length_bytes = varint(8 * width)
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
_STEP_FIELDS_OFFSET = RECORD_HEADER.size + 2  # after opcode, record length and channel id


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
                MESSAGE_FIXED_LENGTH
                + SERIES_FIXED_LENGTH
                + (1 + len(varint(8 * width)) + 8 * width if width else 0)
            )
            rows[prefix + "channel"] = channel_id
            if width:
                rows[prefix + "key_values"] = KEY_VALUES
                rows[prefix + "values_length"] = np.frombuffer(varint(8 * width), np.uint8)
        self.step_fields = np.zeros(capacity, _STEP_FIELDS)
        self.step_fields["key_t"] = KEY_T
        self.step_fields["key_step"] = KEY_STEP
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
            index["length"] = index_dtype.itemsize - RECORD_HEADER.size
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
        data = _record(Metadata(name=name, metadata=metadata_values(values)))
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
            for slot, (_, values) in zip(template.value_slots, columns, strict=True):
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
                RECORD_HEADER.pack(Opcode.CHUNK, chunk_body_length)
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
