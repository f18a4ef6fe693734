"""Reading an episode MCAP file (see :mod:`logging_tools.mcap_schema`), finished or not.

Records are parsed with the ``mcap`` package's record classes (``mcap.records``). The reader
walks the file's records itself, rather than through ``mcap.stream_reader.StreamReader``, so that
it also reads what a killed writer left (every chunk that was written whole) and, asked to
salvage, goes on after a damaged part. The messages of a chunk our writer wrote are not read one
by one: such a chunk repeats one row of message records, which numpy cuts into one block of
payloads per channel, and a block of ``delay_id.Series`` payloads is decoded in one go.
"""

from __future__ import annotations

import io
import math
import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, McapRecord, Message, Metadata, Schema

from .columns import DamagedPart, RawColumns, align_series
from .errors import foreign_file_error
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
    meta_from_metadata_records,
    varint,
)
from .salvage import next_mcap_chunk
from .series import TIME_SERIES

#: A chunk's fields before its compression: start time, end time, uncompressed size, CRC.
_CHUNK_FIXED_LENGTH = 8 + 8 + 8 + 4

#: The records whose content the reader takes (messages aside); it skips the indexes, the
#: attachments and the summary.
_RECORD_CLASSES: dict[int, Any] = {
    Opcode.HEADER: Header,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
}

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


class _RecordStream(ReadDataStream):
    """A ``ReadDataStream`` over one record's body, ``data[start : start + length]``.

    Reading past the body's end raises ``ValueError`` (``ReadDataStream`` itself would read on
    into the next record, or return fewer bytes at the end of ``data``).
    """

    def __init__(self, data: bytes, start: int, length: int) -> None:
        stream = io.BytesIO(data)  # shares the bytes, copies nothing
        stream.seek(start)
        super().__init__(stream)
        self._start, self._length = start, length

    def read(self, length: int) -> bytes:
        if self.count + length > self._length:
            raise ValueError(f"the record at byte {self._start - RECORD_HEADER.size} is cut short")
        return super().read(length)


def _read_record(opcode: int, data: bytes, start: int, length: int) -> McapRecord | None:
    """The record of ``opcode`` whose body is ``data[start : start + length]``, parsed by
    ``mcap.records``; None for a record the reader skips.

    Raises
    ------
    ValueError
        For a malformed record (a field past its end, text that is not UTF-8, ...).
    """
    stream = _RecordStream(data, start, length)
    if opcode == Opcode.MESSAGE:
        if length < MESSAGE_FIXED_LENGTH:
            raise ValueError(
                f"the message record at byte {start - RECORD_HEADER.size} is cut short"
            )
        return Message.read(stream, length)
    record_class = _RECORD_CLASSES.get(opcode)
    return record_class.read(stream) if record_class is not None else None


def _chunk_times(data: bytes, offset: int, length: int) -> tuple[float, float] | None:
    """Start and end time in seconds of the chunk record at ``offset``, when its fixed fields are
    whole (whatever follows them)."""
    if length < _CHUNK_FIXED_LENGTH:
        return None
    stream = _RecordStream(data, offset + RECORD_HEADER.size, length)
    return stream.read8() / 1e9, stream.read8() / 1e9


@dataclass
class _ChannelMessages:
    """A channel's message payloads as read: blocks of equal-length payloads, shape (m, length),
    from regular chunks, or single payloads."""

    topic: str
    schema_id: int
    blocks: list[np.ndarray | bytes]


class _Scan:
    """One pass over the records of an MCAP file: what it holds, and the parts that are damaged.

    Parameters
    ----------
    data : bytes
        The whole file.
    salvage : bool
        See :func:`read_mcap_columns`.
    """

    def __init__(self, data: bytes, salvage: bool) -> None:
        self.data = data
        self.salvage = salvage
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _ChannelMessages] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.library: list[str] = []
        self.damaged: list[DamagedPart] = []
        self.complete = False
        self._decompressor = zstandard.ZstdDecompressor()
        self._last_chunk_end = -math.inf  # time of the last step of the chunks passed so far

    def run(self) -> None:
        """Read every record up to the data end (or as far as the file goes)."""
        data, size = self.data, len(self.data)
        # A finished file ends with the magic: a record running past its end is damage, not a cut.
        ends_with_magic = size >= 2 * len(MCAP_MAGIC) and data[-len(MCAP_MAGIC) :] == MCAP_MAGIC
        offset = len(MCAP_MAGIC)
        while offset + RECORD_HEADER.size <= size:
            opcode, length = RECORD_HEADER.unpack_from(data, offset)
            body_start = offset + RECORD_HEADER.size
            unknown = self.salvage and opcode not in _OUR_OPCODES
            if unknown or body_start + length > size:
                # Past the end of an unfinished file: cut off by a killed writer. Anything else is
                # a damaged record header: go on at the next chunk that reads as one.
                if not (unknown or (self.salvage and ends_with_magic)):
                    break
                resume = self._skip_damaged_header(offset)
                if resume is None:
                    break
                offset = resume
                continue
            if opcode == Opcode.DATA_END:
                self.complete = ends_with_magic
                break
            self._read(opcode, offset, length)
            offset = body_start + length

    def _skip_damaged_header(self, offset: int) -> int | None:
        """Note the damaged record header at ``offset``; the offset of the next whole chunk."""
        resume = next_mcap_chunk(self.data, offset + 1)
        next_start = math.inf
        if resume is not None:
            _, length = RECORD_HEADER.unpack_from(self.data, resume)
            chunk = Chunk.read(_RecordStream(self.data, resume + RECORD_HEADER.size, length))
            next_start = chunk.message_start_time / 1e9
        self.damaged.append(
            DamagedPart(
                offset,
                "record",
                "its header is damaged",
                time_within=(self._last_chunk_end, next_start),
                to_end=resume is None,
            )
        )
        return resume

    def _read(self, opcode: int, offset: int, length: int) -> None:
        """Take the record at ``offset``; a damaged one raises, or is noted when salvaging."""
        try:
            if opcode == Opcode.CHUNK:
                self._read_chunk(offset, length)
            else:
                self._take(_read_record(opcode, self.data, offset + RECORD_HEADER.size, length))
        except (ValueError, struct.error, McapError) as error:  # UnicodeDecodeError: ValueError
            if not self.salvage:
                raise ValueError(str(error)) from None
            what, start_time, end_time = "record", None, None
            if opcode == Opcode.CHUNK:
                what = "chunk"
                times = _chunk_times(self.data, offset, length)
                if times is not None:
                    start_time, end_time = times
                    self._last_chunk_end = max(self._last_chunk_end, end_time)
            self.damaged.append(
                DamagedPart(offset, what, _damage_text(error), start_time, end_time)
            )

    def _take(self, record: McapRecord | None) -> None:
        """Keep what the reader needs of a parsed record (None: a record it skips)."""
        if isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            if channel is not None:
                channel.blocks.append(record.data)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels.setdefault(
                record.id, _ChannelMessages(record.topic, record.schema_id, [])
            )
        elif isinstance(record, Metadata):
            self.metadata[record.name] = record.metadata
        elif isinstance(record, Header):
            self.library.append(record.library)

    def _read_chunk(self, offset: int, length: int) -> None:
        """Hand every message of a chunk to its channel; nothing at all if the chunk is damaged."""
        chunk = Chunk.read(_RecordStream(self.data, offset + RECORD_HEADER.size, length))
        self._last_chunk_end = max(self._last_chunk_end, chunk.message_end_time / 1e9)
        records = _chunk_records(offset, chunk, self._decompressor)
        regular = _regular_chunk_payloads(records)
        if regular is not None:
            for channel_id, block in regular:
                if channel_id in self.channels:
                    self.channels[channel_id].blocks.append(block)
            return
        messages = []
        inner = 0
        while inner + RECORD_HEADER.size <= len(records):
            opcode, inner_length = RECORD_HEADER.unpack_from(records, inner)
            record = _read_record(opcode, records, inner + RECORD_HEADER.size, inner_length)
            if isinstance(record, Message):
                messages.append(record)
            else:
                self._take(record)
            inner += RECORD_HEADER.size + inner_length
        for message in messages:
            self._take(message)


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
    data = Path(path).read_bytes()
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise ValueError("not an MCAP file (bad magic)")
    scan = _Scan(data, salvage)
    scan.run()
    if not _is_our_mcap(scan.schemas, scan.channels, scan.metadata, scan.library):
        raise foreign_file_error(
            path, "topics", sorted({channel.topic for channel in scan.channels.values()})
        )
    per_series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    time_parts: tuple[np.ndarray, np.ndarray] | None = None
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        if schema is None or schema.name != SCHEMA_NAME:
            continue
        steps, times, values = _decode_series(channel.blocks, schema.data)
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
        meta=meta_from_metadata_records(scan.metadata),
        complete=scan.complete,
        damaged=tuple(scan.damaged),
    )


def _chunk_records(chunk_offset: int, chunk: Chunk, decompressor: Any) -> bytes:
    """The records of a chunk, decompressed and checked.

    Raises
    ------
    ValueError
        For a damaged chunk (its zstd frame, its checksum or its CRC fails), naming its offset.
    """
    if chunk.compression == "zstd":
        try:
            records = decompressor.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        except zstandard.ZstdError as error:  # a damaged frame, or its checksum fails
            raise ValueError(f"chunk at byte {chunk_offset} is damaged: {error}") from None
    elif chunk.compression == "":
        records = chunk.data
    elif chunk.compression == "lz4":
        import lz4.frame

        records = lz4.frame.decompress(chunk.data)
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
        raise ValueError(f"chunk at byte {chunk_offset} fails its CRC check")
    return records


def _damage_text(error: Exception) -> str:
    """Why a part is damaged, without the "chunk at byte N is damaged" the report says anyway."""
    text = str(error)
    return text.split(" is damaged: ", 1)[-1] if " is damaged: " in text else text


def _is_our_mcap(
    schemas: Mapping[int, Schema],
    channels: Mapping[int, _ChannelMessages],
    metadata: Mapping[str, Any],
    library: Sequence[str],
) -> bool:
    """Whether what was read is one of our logs (see :mod:`logging_tools.episode`)."""
    if EPISODE_METADATA in metadata:
        return True
    if any(
        channel.schema_id in schemas and schemas[channel.schema_id].name == SCHEMA_NAME
        for channel in channels.values()
    ):
        return True
    return not channels and LIBRARY in library


def _regular_chunk_payloads(records: bytes) -> list[tuple[int, np.ndarray]] | None:
    """The payloads of a chunk written by :class:`McapEpisodeWriter`, without a loop per message.

    Such a chunk is a repetition of one row: one message record per channel, with the same
    lengths and channel ids in every row. Returns ``(channel id, payloads of shape (rows,
    length))`` per channel, or None for any other chunk.
    """
    size = len(records)
    layout = []
    seen = set()
    offset = 0
    while offset + RECORD_HEADER.size + 2 <= size:
        opcode, length = RECORD_HEADER.unpack_from(records, offset)
        if opcode != Opcode.MESSAGE or length < MESSAGE_FIXED_LENGTH:
            return None
        (channel_id,) = struct.unpack_from("<H", records, offset + RECORD_HEADER.size)
        if channel_id in seen:
            break
        seen.add(channel_id)
        layout.append((offset, length, channel_id))
        offset += RECORD_HEADER.size + length
    period = offset
    if period == 0 or size % period:
        return None
    rows = np.frombuffer(records, np.uint8).reshape(size // period, period)
    header_length = RECORD_HEADER.size + 2  # opcode, length, channel id
    for record_offset, _, _ in layout:
        headers = rows[:, record_offset : record_offset + header_length]
        if not (headers == headers[0]).all():
            return None
    payload_start = RECORD_HEADER.size + MESSAGE_FIXED_LENGTH
    return [
        (
            channel_id,
            rows[:, record_offset + payload_start : record_offset + RECORD_HEADER.size + length],
        )
        for record_offset, length, channel_id in layout
    ]


def _decode_series(
    blocks: Sequence[np.ndarray | bytes], schema_data: bytes
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode ``delay_id.Series`` payloads into (steps (m,), t (m,), values (m, width)).

    Payloads in the writer's fixed layout are decoded with numpy in one go; anything else
    (another protobuf writer's field order, varints, ...) goes through protobuf itself.

    Parameters
    ----------
    blocks : sequence of numpy.ndarray of uint8, shape (rows, length), or bytes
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
    if length < SERIES_FIXED_LENGTH:
        return None
    width_bytes = length - SERIES_FIXED_LENGTH
    prefix = b""
    width = 0
    if width_bytes:
        for varint_length in (1, 2, 3):  # key byte, varint byte length, 8 bytes per value
            candidate, remainder = divmod(width_bytes - 1 - varint_length, 8)
            if remainder == 0 and candidate > 0 and len(varint(8 * candidate)) == varint_length:
                width, prefix = candidate, bytes([KEY_VALUES]) + varint(8 * candidate)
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
    if not ((decoded["key_t"] == KEY_T).all() and (decoded["key_step"] == KEY_STEP).all()):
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
