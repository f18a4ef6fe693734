"""Writing an episode that was read back: format conversion, and recovery of unfinished or
damaged files.

Both go through the readers and the same writers the loggers use, so a converted or recovered
file has the standard layout (series, metadata, blueprint, attachment) of its format.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from .columns import RawColumns
from .episode import read_columns
from .errors import LogDirectoryError, LogFileExistsError, LoggingError
from .files import EXTENSIONS
from .mcap_schema import EPISODE_END_METADATA
from .mcap_writer import McapEpisodeWriter
from .rerun_adapter import RrdEpisodeWriter
from .salvage import Recovery, declared_steps, lost_steps
from .series import TIME_SERIES, SeriesSpec, default_labels, layout_from_json

#: Steps per written block when rewriting a file.
BLOCK_STEPS = 4096


def layout_of(columns: RawColumns) -> tuple[SeriesSpec, ...]:
    """The series layout: from the metadata, else guessed from the columns (width only)."""
    known = {spec.name: spec for spec in layout_from_json(columns.meta.get("series", {}))}
    layout = [known.get(TIME_SERIES, SeriesSpec(TIME_SERIES, (), "float64", ("time",)))]
    for name, values in columns.values.items():
        width = values.shape[1] if values.ndim == 2 else 1
        spec = known.get(name)
        if spec is None or spec.width != width:
            shape = (width,)
            spec = SeriesSpec(name, shape, "float64", default_labels(name, shape))
        layout.append(spec)
    return tuple(layout)


def write_columns(
    columns: RawColumns, destination: Path, file_format: str, meta: dict[str, Any]
) -> None:
    """Write ``columns`` as a finished file of ``file_format`` at ``destination`` (created new).

    Raises
    ------
    LogFileExistsError
        When ``destination`` exists.
    LogDirectoryError
        When it cannot be created.
    """
    layout = layout_of(columns)
    try:
        descriptor = os.open(destination, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise LogFileExistsError(f"{destination} already exists") from None
    except OSError as error:
        raise LogDirectoryError(
            f"cannot create {destination}: {error.strerror or error}"
        ) from error
    end = dict(meta.get("end") or {})
    try:
        if file_format == "rrd":
            recording_id = str(uuid.uuid5(uuid.NAMESPACE_URL, destination.resolve().as_uri()))
            stream = os.fdopen(descriptor, "wb", buffering=0)
            writer: Any = RrdEpisodeWriter(
                destination,
                recording_id=recording_id,
                recording_name=destination.stem,
                stream=stream,
            )
        else:
            writer = McapEpisodeWriter(
                os.fdopen(descriptor, "wb"), destination, capacity=BLOCK_STEPS
            )
        writer.begin(layout, meta)
        names = [spec.name for spec in layout if spec.name != TIME_SERIES]
        for start in range(0, len(columns.steps), BLOCK_STEPS):
            stop = start + BLOCK_STEPS
            blocks = [
                (name, np.ascontiguousarray(columns.values[name][start:stop])) for name in names
            ]
            writer.write_block(columns.time[start:stop], columns.steps[start:stop], blocks)
        if isinstance(writer, RrdEpisodeWriter):
            writer.write_meta(meta)
        else:
            writer.write_metadata(EPISODE_END_METADATA, end)
        writer.finish()
    except LoggingError:
        raise
    except Exception as error:
        destination.unlink(missing_ok=True)
        text = error.strerror if isinstance(error, OSError) and error.strerror else error
        raise LoggingError(f"cannot write {destination}: {text}") from error


def convert(source: Path, destination: Path | None = None) -> tuple[Path, int]:
    """Convert an episode log between ``.rrd`` and ``.mcap``.

    Parameters
    ----------
    source : pathlib.Path
        A finished log file.
    destination : pathlib.Path, optional
        Output file; its extension picks the format. Default: ``source`` with the other
        format's extension.

    Returns
    -------
    (pathlib.Path, int)
        The file written and its number of steps.
    """
    source_format, columns = read_columns(source)
    if destination is None:
        target_format = "mcap" if source_format == "rrd" else "rrd"
        destination = source.with_suffix(EXTENSIONS[target_format])
    else:
        target_format = {".rrd": "rrd", ".mcap": "mcap"}.get(destination.suffix.lower())
        if target_format is None:
            raise LoggingError(
                f"cannot tell the output format from {destination}: use .rrd or .mcap"
            )
    write_columns(columns, destination, target_format, dict(columns.meta))
    return destination, len(columns.steps)


def recovered_path(source: Path) -> Path:
    """Where :func:`recover` writes: ``name.recovered.rrd`` beside ``name.rrd``."""
    return source.with_name(f"{source.stem}.recovered{source.suffix}")


def recover(source: Path, destination: Path | None = None) -> Recovery:
    """Turn a file left by a killed writer, or a damaged one, into a finished file beside it.

    Every step that reached the file whole (everything up to the writer's last flush) is kept,
    and every step around a damaged part: an MCAP chunk that fails to decode is skipped and the
    chunks after it are read; an ``.rrd`` message that rerun cannot decode is left out, and
    after a damaged message header reading goes on at the next whole message (in a finished
    file; an unfinished one ends there). What was lost, steps and simulation time, is in the
    result and in the new file's ``end`` record (``lost_steps``, ``steps_logged``).

    Returns
    -------
    Recovery
        The pair ``(destination, steps)``: the finished file (None when ``source`` was finished
        and whole) and its number of steps; its attributes say what was lost and its
        ``message`` says it in one line.
    """
    source = Path(source)
    source_format, columns = read_columns(source, salvage=True)
    lost, other_damage = lost_steps(columns)
    total = declared_steps(columns)
    steps = int(len(columns.steps))
    if columns.complete and not columns.damaged and not lost:
        return Recovery(None, steps, source=source)
    meta = dict(columns.meta)
    meta["end"] = {
        "steps": steps,
        "final_time": float(columns.time[-1]) if len(columns.time) else None,
        "closed_by": "recovered",
        "recovered_from": source.name,
    }
    if lost:
        meta["end"]["lost_steps"] = [[run.first, run.last] for run in lost]
        meta["end"]["steps_logged"] = max(
            total or 0, lost[-1].last, int(columns.steps[-1]) if steps else 0
        )
    if "reward" in columns.values:
        meta["end"]["return"] = float(np.nansum(columns.values["reward"]))
    destination = destination or recovered_path(source)
    write_columns(columns, destination, source_format, meta)
    return Recovery(
        destination, steps, source=source, total_steps=total, lost=lost, other_damage=other_damage
    )
