"""Reading around damage: where the next whole part of a damaged file starts, and what was lost.

A flipped bit or a bad sector leaves most of a log readable. The readers, asked to salvage
(``read_columns(path, salvage=True)``), skip what does not decode and list it in
``RawColumns.damaged``; this module finds where reading can go on after a damaged record header
(:func:`next_mcap_chunk`, :func:`rrd_messages`), tells a series that lost a part from a cut
(:func:`series_gap`), says which steps were lost and when (:func:`lost_steps`), and describes a
recovery in one line (:class:`Recovery`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .columns import DamagedPart, RawColumns

# MCAP: a chunk record is opcode 0x06, its length (u64), start and end time, uncompressed size
# (u64 each) and CRC (u32), then its compression as a string (u32 length + text).
_MCAP_CHUNK_OPCODE = 0x06
_MCAP_CHUNK_PREFIX = struct.Struct("<BQQQQI")
_MCAP_COMPRESSIONS = (b"zstd", b"lz4")

# .rrd: a 12-byte file header, then messages (kind u64, payload length u64, payload); a finished
# file ends with the end message (kind 0, holding the footer) and a trailer whose first u64 is
# where that footer starts and whose last 12 bytes are "RRF2FOOT" and a version.
_RRD_FILE_HEADER_LENGTH = 12
_RRD_MESSAGE_HEADER = struct.Struct("<QQ")
_RRD_KINDS = (1, 2, 3)  # store info, arrow message, blueprint activation
_RRD_TRAILER = struct.Struct("<QQI8sI")
_RRD_TRAILER_MAGIC = b"RRF2FOOT"


def next_mcap_chunk(data: bytes | memoryview, start: int) -> int | None:
    """Offset of the first chunk record at or after ``start`` that is whole, or None."""
    size = len(data)
    raw = bytes(data) if isinstance(data, memoryview) else data
    candidates = []
    for compression in _MCAP_COMPRESSIONS:
        marker = struct.pack("<I", len(compression)) + compression
        position = raw.find(marker, start + _MCAP_CHUNK_PREFIX.size)
        while position >= 0:
            record = position - _MCAP_CHUNK_PREFIX.size
            if _is_mcap_chunk(raw, record, len(compression), size):
                candidates.append(record)
                break
            position = raw.find(marker, position + 1)
    return min(candidates) if candidates else None


def _is_mcap_chunk(data: bytes, record: int, compression_length: int, size: int) -> bool:
    if record < 0 or data[record] != _MCAP_CHUNK_OPCODE:
        return False
    _, length, *_ = _MCAP_CHUNK_PREFIX.unpack_from(data, record)
    records_at = record + _MCAP_CHUNK_PREFIX.size + 4 + compression_length
    if records_at + 8 > size:
        return False
    (records_length,) = struct.unpack_from("<Q", data, records_at)
    body_length = _MCAP_CHUNK_PREFIX.size - 9 + 4 + compression_length + 8 + records_length
    return length == body_length and record + 9 + length <= size


def rrd_messages(data: bytes) -> tuple[list[tuple[int, int, int]], bool, tuple[DamagedPart, ...]]:
    """The whole messages of an ``.rrd`` file, in order, without its end message.

    A message header that does not make sense inside a finished file (one whose trailer says
    where its footer starts) is damage: reading goes on at the next message from which the
    messages run exactly up to the footer. In an unfinished file, a message running past its
    end is where the writer was cut off; a message of unknown kind is damage, and nothing after
    it can be found (there is no footer to check a next message by): reading stops there.

    Returns
    -------
    messages : list of (offset, kind, payload length)
    complete : bool
        Whether the file ends with its end message (its writer finished it).
    damaged : tuple of DamagedPart
        The damaged message headers skipped; one with ``to_end`` when nothing after it fits.
    """
    footer = _rrd_footer_offset(data)
    limit = footer if footer is not None else len(data)
    messages: list[tuple[int, int, int]] = []
    damaged: list[DamagedPart] = []
    offset = _RRD_FILE_HEADER_LENGTH
    while offset + _RRD_MESSAGE_HEADER.size <= limit:
        kind, length = _RRD_MESSAGE_HEADER.unpack_from(data, offset)
        end = offset + _RRD_MESSAGE_HEADER.size + length
        if kind == 0 and footer is None:  # an end message without the trailer after it
            return messages, end <= len(data), tuple(damaged)
        if kind not in _RRD_KINDS or end > limit:
            if footer is None:
                if kind not in _RRD_KINDS:
                    damaged.append(
                        DamagedPart(offset, "message", "its header is damaged", to_end=True)
                    )
                break
            resume = _next_rrd_message(data, offset + 1, footer)
            damaged.append(
                DamagedPart(offset, "message", "its header is damaged", to_end=resume is None)
            )
            if resume is None:
                break
            offset = resume
            continue
        messages.append((offset, kind, length))
        offset = end
    return messages, footer is not None and offset == footer, tuple(damaged)


def _rrd_footer_offset(data: bytes) -> int | None:
    """Where the end message of a finished ``.rrd`` starts, from its trailer; None without one."""
    if len(data) < _RRD_FILE_HEADER_LENGTH + _RRD_MESSAGE_HEADER.size + _RRD_TRAILER.size:
        return None
    footer_payload, _, _, magic, _ = _RRD_TRAILER.unpack_from(data, len(data) - _RRD_TRAILER.size)
    offset = footer_payload - _RRD_MESSAGE_HEADER.size
    if magic != _RRD_TRAILER_MAGIC or not _RRD_FILE_HEADER_LENGTH <= offset < len(data):
        return None
    kind, _ = _RRD_MESSAGE_HEADER.unpack_from(data, offset)
    return offset if kind == 0 else None


def _next_rrd_message(data: bytes, start: int, footer: int) -> int | None:
    """The first offset from ``start`` from which whole messages run exactly up to ``footer``."""
    candidates = sorted(
        position
        for kind in _RRD_KINDS
        for position in _find_all(data, struct.pack("<Q", kind), start, footer)
    )
    for candidate in candidates:
        offset = candidate
        while offset + _RRD_MESSAGE_HEADER.size <= footer:
            kind, length = _RRD_MESSAGE_HEADER.unpack_from(data, offset)
            if kind not in _RRD_KINDS:
                break
            offset += _RRD_MESSAGE_HEADER.size + length
        if offset == footer:
            return candidate
    return None


def _find_all(data: bytes, pattern: bytes, start: int, stop: int) -> list[int]:
    found = []
    position = data.find(pattern, start, stop)
    while position >= 0:
        found.append(position)
        position = data.find(pattern, position + 1, stop)
    return found


def series_gap(series_steps: Mapping[str, np.ndarray]) -> tuple[str, int, int] | None:
    """A series that lacks steps another series has, below its own last step: (name, first
    and last step of its first gap); None when there is none.

    A killed writer may have sent some series of its last block and not others: that is a cut,
    not damage. A message lost in the middle leaves a gap in its series only.
    """
    unique = {name: np.unique(steps) for name, steps in series_steps.items() if len(steps)}
    if not unique:
        return None
    every_step = np.unique(np.concatenate(list(unique.values())))
    for name, steps in unique.items():
        expected = every_step[: np.searchsorted(every_step, steps[-1], side="right")]
        if len(expected) != len(steps):
            missing = np.setdiff1d(expected, steps, assume_unique=True)
            run_end = np.flatnonzero(np.diff(missing) > 1)
            last = missing[run_end[0]] if len(run_end) else missing[-1]
            return name, int(missing[0]), int(last)
    return None


@dataclass(frozen=True)
class LostSteps:
    """Steps ``first`` to ``last`` that a damaged file lost.

    Attributes
    ----------
    first, last : int
    start_time, end_time : float or None
        Simulation time of the first and the last lost step, when known.
    parts : tuple of DamagedPart
        The damaged parts that held them, when known.
    between : (float, float) or None
        When their own times are not known: the times of the steps read before and after them.
    """

    first: int
    last: int
    start_time: float | None = None
    end_time: float | None = None
    parts: tuple[DamagedPart, ...] = ()
    between: tuple[float, float] | None = None

    @property
    def count(self) -> int:
        return self.last - self.first + 1

    def describe(self) -> str:
        """``lost steps 4097-6928 (t = 4.097-6.928 s): damaged chunk at byte 123456``."""
        steps = (
            f"step {self.first}" if self.first == self.last else f"steps {self.first}-{self.last}"
        )
        when = ""
        if self.start_time is not None and self.end_time is not None:
            span = (
                f"{self.start_time:g}"
                if self.first == self.last
                else f"{self.start_time:g}-{self.end_time:g}"
            )
            when = f" (t = {span} s)"
        elif self.between is not None:
            bounds = [f"after t = {self.between[0]:g} s"] if math.isfinite(self.between[0]) else []
            bounds += (
                [f"before t = {self.between[1]:g} s"] if math.isfinite(self.between[1]) else []
            )
            when = f" ({', '.join(bounds)})" if bounds else ""
        where = ": " + ", ".join(_place(part) for part in self.parts) if self.parts else ""
        return f"lost {steps}{when}{where}"


def _place(part: DamagedPart) -> str:
    return part.place + (" (nothing after it could be read)" if part.to_end else "")


def lost_steps(columns: RawColumns) -> tuple[tuple[LostSteps, ...], tuple[DamagedPart, ...]]:
    """The runs of steps that a salvaging read did not get, and the damaged parts that lost none.

    Steps missing between 1 and the last step read are lost; so are those after it up to the
    step count of a finished file's end record.

    Returns
    -------
    lost : tuple of LostSteps
    other_damage : tuple of DamagedPart
        Damaged parts not matched to any lost step (metadata, a blueprint, ...).
    """
    steps = columns.steps
    last = int(steps[-1]) if len(steps) else 0
    total = declared_steps(columns)
    if total is not None:
        last = max(last, total)
    missing = np.setdiff1d(np.arange(1, last + 1, dtype=np.int64), steps)
    runs = np.split(missing, np.flatnonzero(np.diff(missing) > 1) + 1) if len(missing) else []
    known_times = _Times(columns)
    lost = []
    matched: set[DamagedPart] = set()
    for run in runs:
        first, final = int(run[0]), int(run[-1])
        before = known_times.get(first - 1, -math.inf)
        after = known_times.get(final + 1, math.inf)
        parts = tuple(
            part
            for part in columns.damaged
            if _holds(part, first, final, before, after, final == last)
        )
        matched.update(parts)
        start_time, end_time = known_times.get(first), known_times.get(final)
        timed = [
            part for part in parts if part.start_time is not None and part.end_time is not None
        ]
        if (start_time is None or end_time is None) and timed:
            start_time = min(part.start_time for part in timed)
            end_time = max(part.end_time for part in timed)
        if start_time is None or end_time is None:
            start_time, end_time = _times_from_dt(columns, first, final)
        lost.append(LostSteps(first, final, start_time, end_time, parts, (before, after)))
    others = tuple(part for part in columns.damaged if part not in matched)
    return tuple(lost), others


def declared_steps(columns: RawColumns) -> int | None:
    """The step count in the end record of a finished file (or the count before a recovery)."""
    end = columns.meta.get("end")
    if not isinstance(end, dict):
        return None
    total = end.get("steps_logged", end.get("steps") if columns.complete else None)
    return total if isinstance(total, int) and not isinstance(total, bool) else None


def _holds(
    part: DamagedPart, first: int, last: int, before: float, after: float, at_end: bool
) -> bool:
    """Whether ``part`` may have held steps ``first`` to ``last`` (times of their neighbours:
    ``before``, ``after``)."""
    if part.steps_within is not None:
        return part.steps_within[0] <= first and last <= part.steps_within[1]
    if part.start_time is not None and part.end_time is not None:
        return before < part.start_time and part.end_time < after
    if part.time_within is not None:
        return part.time_within[0] <= before and after <= part.time_within[1]
    return part.to_end and at_end


class _Times:
    """Simulation time of a step, where it was read (``get(step, default)``, like a dict)."""

    def __init__(self, columns: RawColumns) -> None:
        steps, times = (
            columns.step_times if columns.step_times is not None else (columns.steps, columns.time)
        )
        self._steps, first = np.unique(np.asarray(steps, np.int64), return_index=True)
        self._times = np.asarray(times, np.float64)[first]

    def get(self, step: int, default: float | None = None) -> float | None:
        index = int(np.searchsorted(self._steps, step))
        if index < len(self._steps) and self._steps[index] == step:
            return float(self._times[index])
        return default


def _times_from_dt(columns: RawColumns, first: int, last: int) -> tuple[float | None, float | None]:
    dt = columns.meta.get("dt")
    if columns.meta.get("time_source") == "dt" and isinstance(dt, (int, float)):
        return first * dt, last * dt
    return None, None


class Recovery(tuple):
    """What ``recover`` returns: the pair ``(destination, steps)`` it always has, and more.

    It unpacks, indexes and compares as that pair; the attributes say what was lost.

    Attributes
    ----------
    destination : pathlib.Path or None
        The finished file written (None when the source was finished and whole).
    steps : int
        Steps in it (or in the source, when nothing was written).
    source : pathlib.Path
    total_steps : int or None
        Steps the source held before the damage, when its end record says so.
    lost : tuple of LostSteps
        Steps that could not be read.
    other_damage : tuple of DamagedPart
        Damaged parts that held no step (metadata, a blueprint, ...).
    """

    destination: Path | None
    steps: int
    source: Path
    total_steps: int | None
    lost: tuple[LostSteps, ...]
    other_damage: tuple[DamagedPart, ...]

    def __new__(
        cls,
        destination: Path | None,
        steps: int,
        *,
        source: Path,
        total_steps: int | None = None,
        lost: Sequence[LostSteps] = (),
        other_damage: Sequence[DamagedPart] = (),
    ) -> Recovery:
        recovery = super().__new__(cls, (destination, steps))
        recovery.destination, recovery.steps, recovery.source = destination, steps, source
        recovery.total_steps, recovery.lost, recovery.other_damage = (
            total_steps,
            tuple(lost),
            tuple(other_damage),
        )
        return recovery

    @property
    def damaged(self) -> bool:
        """Whether the source had damaged parts (not only a missing end)."""
        return bool(self.lost or self.other_damage)

    @property
    def message(self) -> str:
        """One line, e.g. ``recovered 7168 of 10000 steps from X.mcap into X.recovered.mcap;
        lost steps 4097-6928 (t = 4.097-6.928 s): damaged chunk at byte 123456``."""
        if self.destination is None:
            return f"{self.source} is already finished ({self.steps} steps); nothing to recover"
        if not self.damaged:
            return f"recovered {self.steps} steps from {self.source} into {self.destination}"
        of = f" of {self.total_steps}" if self.total_steps is not None else ""
        parts = [f"recovered {self.steps}{of} steps from {self.source} into {self.destination}"]
        parts += [run.describe() for run in self.lost]
        for part in self.other_damage:
            if part.to_end:
                parts.append(f"nothing could be read from the {part.place} on")
            else:
                parts.append(f"no step lost in the {part.place}")
        return "; ".join(parts)
