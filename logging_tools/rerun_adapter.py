"""Episode ``.rrd`` files: our layout written, read back and checked.

Every call into rerun-sdk goes through :mod:`logging_tools.rerun_api`; this module holds what
the layout means: :class:`RrdEpisodeWriter` (one recording per episode, each with its own file
sink), :func:`read_rrd_columns` (reads our own layout and the layout ``rerun mcap convert``
makes of our MCAP files), :func:`complete_prefix_length` (the part of an unfinished ``.rrd``
that holds whole messages) and the bundled command line (:func:`run_rerun`).

Layout of an episode ``.rrd``:

- timelines ``sim_time`` (a duration: simulation seconds, never the wall clock) and ``step``
  (a sequence: the number of ``step()`` calls, 1 for the first step);
- one ``Scalars`` entity per series (``/obs/x``, ``/action``, ``/info/truth``, ...), written in
  columns with ``send_columns``, plus ``/time`` holding simulation time as exact float64 (left
  out when time is the observation's ``t``: ``/obs/t`` holds the same values);
- static ``SeriesLines`` (names and colours) per entity;
- static ``/meta``: a ``TextDocument`` (markdown, for people) and the component
  ``episode_json`` (the metadata as JSON, for :func:`logging_tools.read_episode`);
- a default blueprint: estimate vs truth per unknown, the switching function Delta, state, input.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import struct
import subprocess
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from .columns import DamagedPart, RawColumns, align_series, seconds_to_nanoseconds
from .errors import foreign_file_error
from .mcap_schema import EPISODE_METADATA, meta_from_metadata_records
from .piped_file import SUPPORTED as PIPES_SUPPORTED
from .piped_file import PipedFile
from .rerun_api import (
    BlueprintLayout,
    EpisodeRecording,
    SeriesView,
    TextView,
    TimeColumns,
    make_blueprint,
    read_chunks,
    rerun_command,
)
from .rerun_api import application_id as recording_application_id
from .salvage import rrd_messages, series_gap
from .series import TIME_SERIES, SeriesSpec

APPLICATION_ID = "delay_id"
SIM_TIME_TIMELINE = "sim_time"
STEP_TIMELINE = "step"
META_ENTITY = "/meta"
META_COMPONENT = "episode_json"
SCALARS_COMPONENT = "Scalars:scalars"
#: Component that ``rerun mcap convert`` makes of our protobuf ``delay_id.Series`` messages.
CONVERTED_MCAP_COMPONENT = "delay_id.Series:message"
CONVERTED_MCAP_METADATA_ENTITY = "/__mcap_metadata"

#: First bytes of every ``.rrd`` file (Rerun's file header, 12 bytes long).
RRD_MAGIC = b"RRF2"
_RRD_FILE_HEADER_LENGTH = 12
_RRD_MESSAGE_HEADER = struct.Struct("<QQ")  # (kind, payload length)
_RRD_KIND_END = 0
_RRD_KINDS = (0, 1, 2, 3)  # end, store info, arrow message, blueprint activation
#: A finished file ends with rerun's trailer: "RRF2FOOT" and a u32 version, the last 12 bytes.
_RRD_TRAILER_MAGIC = b"RRF2FOOT"
_RRD_TRAILER_TAIL = 12

#: Colour of every ``info/truth`` line, so that an estimate (in colour) stands out against it.
TRUTH_COLOR = (200, 200, 200)

#: Colours of the series' components, in order (matplotlib's tab10).
PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def entity_path(series_name: str) -> str:
    """Rerun entity path of a series: ``"obs/x"`` -> ``"/obs/x"``."""
    return "/" + series_name


@functools.lru_cache(maxsize=16)
def _series_styles(layout: tuple[SeriesSpec, ...]) -> tuple:
    """(entity path, component names, colours) of every series of ``layout`` but the time."""
    styles = []
    for spec in layout:
        if spec.name == TIME_SERIES:
            continue
        if spec.name == "info/truth":
            colors = (TRUTH_COLOR,) * spec.width
        else:
            colors = tuple(PALETTE[i % len(PALETTE)] for i in range(spec.width))
        styles.append((entity_path(spec.name), tuple(spec.labels), colors))
    return tuple(styles)


class RrdEpisodeWriter:
    """Streams one episode into one ``.rrd`` file through its own ``RecordingStream``.

    Parameters
    ----------
    path : pathlib.Path
        File to write; already reserved (created empty) by the caller.
    recording_id : str
        Rerun recording id (derived from the file's path: stable, and unique per file).
    recording_name : str
        Name shown in the viewer's recording list.
    stream : binary file object, optional
        ``path`` opened for writing. Rerun's file sink then writes into a pipe and the bytes
        reach the file through this stream (see :mod:`logging_tools.piped_file`), so that a
        failed write raises an ``OSError`` here (from :meth:`wait` or :meth:`finish`) instead of
        being logged by rerun. Without it (or where pipes cannot be opened by path) rerun opens
        ``path`` itself.
    """

    def __init__(
        self, path: Path, *, recording_id: str, recording_name: str, stream: IO[bytes] | None = None
    ) -> None:
        self.path = Path(path)
        self._piped: PipedFile | None = None
        names = {"application_id": APPLICATION_ID, "recording_id": recording_id}
        names["recording_name"] = recording_name
        if stream is not None and PIPES_SUPPORTED:
            self._piped = PipedFile(stream, name=f"rrd-file {self.path.name}")
            try:
                self._recording = EpisodeRecording(self._piped.writer_path, **names)
            finally:
                self._piped.writer_opened()
        else:
            if stream is not None:
                stream.close()
            self._recording = EpisodeRecording(str(self.path), **names)
        self._closed = False
        self._send_time = True

    def _raise_write_error(self) -> None:
        """Raise the error of a failed write to the file, if there was one."""
        if self._piped is not None and self._piped.error is not None:
            raise self._piped.error

    def begin(self, layout: Sequence[SeriesSpec], meta: Mapping[str, Any]) -> None:
        """Log the static styling, the metadata and the default blueprint."""
        self._send_time = meta.get("time_source") != "obs/t"
        self._recording.log_series_styles(_series_styles(tuple(layout)))
        self.write_meta(meta)
        self._recording.send_blueprint(default_views(layout, meta))

    def write_meta(self, meta: Mapping[str, Any]) -> None:
        """Log (or replace) the static metadata document and its JSON form."""
        self._recording.log_document(
            META_ENTITY, metadata_markdown(meta), META_COMPONENT, json.dumps(meta, sort_keys=True)
        )

    def write_block(
        self,
        time: np.ndarray,
        steps: np.ndarray,
        columns: Sequence[tuple[str, np.ndarray]],
        nanoseconds: np.ndarray | None = None,
    ) -> None:
        """Send ``k`` steps of every series as columns and start writing them to the file.

        The encoding runs on rerun's own threads (the batcher is off: every chunk goes straight
        to the file sink's thread); :meth:`wait` blocks until the data is in the file, so other
        work (the MCAP chunk) can be done in between.

        Parameters
        ----------
        time : numpy.ndarray, shape (k,)
            Simulation time in seconds.
        steps : numpy.ndarray of int64, shape (k,)
            Step indices.
        columns : sequence of (str, numpy.ndarray of shape (k, width))
            Series name and values.
        nanoseconds : numpy.ndarray of int64, shape (k,), optional
            ``seconds_to_nanoseconds(time)``, when the caller has it already.
        """
        self._raise_write_error()  # stop sending once the file cannot take more
        if nanoseconds is None:
            nanoseconds = seconds_to_nanoseconds(time)
        times = TimeColumns(SIM_TIME_TIMELINE, nanoseconds, STEP_TIMELINE, steps)
        series = [(TIME_SERIES, time.reshape(-1, 1))] if self._send_time else []
        for name, values in [*series, *columns]:
            self._recording.send_scalars(entity_path(name), times, values)

    def wait(self) -> None:
        """Block until everything sent so far is written to the file.

        Raises
        ------
        OSError
            When a write to the file failed (then nothing more is written to it).
        """
        self._raise_write_error()
        self._recording.flush()
        if self._piped is not None:
            self._piped.drain()
            self._raise_write_error()

    def finish(self) -> None:
        """Flush everything and close the file (writes Rerun's footer). Idempotent.

        Raises
        ------
        OSError
            When a write to the file failed (the file holds what was written before).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._recording.disconnect()  # flushes first, then closes the file sink
        finally:
            if self._piped is not None:
                self._piped.close()
        self._raise_write_error()

    def abort(self) -> None:
        """Stop writing after a failed write: close the file as it is, raising nothing for it."""
        try:
            self.finish()
        except OSError:
            pass


def default_views(layout: Sequence[SeriesSpec], meta: Mapping[str, Any]) -> BlueprintLayout:
    """The default view layout of an episode.

    Estimate vs truth per unknown (component k of ``action`` beside component k of
    ``info/truth``), the switching function Delta (``info/residual``), the state ``obs/x``, the
    input ``obs/u``, every other series in tabs, and the metadata document.
    """
    by_name = {spec.name: spec for spec in layout}
    estimate_views: list[SeriesView] = []
    action, truth = by_name.get("action"), by_name.get("info/truth")
    if action is not None and truth is not None and action.width == truth.width:
        unknowns = list(meta.get("unknowns") or [])
        names = unknowns if len(unknowns) == action.width else list(action.labels)
        for k, unknown in enumerate(names):
            visible = tuple(j == k for j in range(action.width))
            estimate_views.append(
                SeriesView(
                    name=f"{unknown}: estimate vs truth",
                    origin="/",
                    contents=("/action", "/info/truth"),
                    visible=(("/action", visible), ("/info/truth", visible)),
                )
            )
    elif action is not None:
        estimate_views.append(SeriesView(name="action (estimate)", origin="/action"))
    named_views = {
        "info/residual": "Δ switching function (info/residual)",
        "obs/x": "state x",
        "obs/u": "input u",
    }
    main_views = [
        SeriesView(name=title, origin=entity_path(name))
        for name, title in named_views.items()
        if name in by_name
    ]
    shown = {"action", "info/truth", TIME_SERIES, "obs/t", *named_views}
    other_views = [
        SeriesView(name=spec.name, origin=entity_path(spec.name))
        for spec in layout
        if spec.name not in shown
    ]
    if truth is not None and not estimate_views:
        other_views.insert(0, SeriesView(name="truth", origin="/info/truth"))
    text_view = TextView(name="metadata", origin=META_ENTITY)
    left = tuple(estimate_views + main_views[:1])
    right = tuple(main_views[1:])
    return BlueprintLayout(
        columns=tuple(column for column in (left, right) if column),
        tabs=(text_view, *other_views),
        timeline=SIM_TIME_TIMELINE,
    )


def build_blueprint(layout: Sequence[SeriesSpec], meta: Mapping[str, Any]) -> Any:
    """The rerun blueprint of :func:`default_views` (a ``rerun.blueprint.Blueprint``)."""
    return make_blueprint(default_views(layout, meta))


def metadata_markdown(meta: Mapping[str, Any]) -> str:
    """The metadata as a markdown document for the viewer's text view."""
    lines = [f"# {meta.get('name', 'episode')}", ""]
    summary_keys = (
        "env_id",
        "scenario",
        "estimator",
        "seed",
        "episode_index",
        "env_index",
        "time_source",
        "dt",
    )
    lines += ["| key | value |", "|---|---|"]
    lines += [f"| {key} | {meta[key]} |" for key in summary_keys if meta.get(key) is not None]
    end = meta.get("end")
    if end:
        lines += [
            f"| {key} | {value} |"
            for key, value in end.items()
            if not isinstance(value, (dict, list))
        ]
    for title, key in (("Estimator parameters", "estimator_params"), ("Env kwargs", "env_kwargs")):
        if meta.get(key):
            lines += [
                "",
                f"## {title}",
                "",
                "```json",
                json.dumps(meta[key], indent=2, sort_keys=True),
                "```",
            ]
    if meta.get("scenario_source"):
        lines += ["", "## Scenario", "", "```toml", str(meta["scenario_source"]).rstrip(), "```"]
    if meta.get("versions"):
        lines += ["", "## Versions", ""] + [
            f"- {name}: {version}" for name, version in meta["versions"].items()
        ]
    return "\n".join(lines) + "\n"


def read_rrd_columns(path: Path, *, salvage: bool = False) -> RawColumns:
    """Read an episode ``.rrd``: our own layout, or ``rerun mcap convert``'s of our MCAP files.

    Parameters
    ----------
    path : pathlib.Path
        The file; a file without a footer (unfinished) is read too, with ``complete=False``.
    salvage : bool, default False
        Read every message that decodes, skipping those that do not (and, in a finished file,
        a damaged message header, up to the next message); what was skipped is in ``damaged``.

    Raises
    ------
    RuntimeError
        When rerun cannot decode the file (without ``salvage``).
    NotALogFileError
        When the file is an ``.rrd`` but not one of our logs (see :mod:`logging_tools.episode`).
    """
    damaged: tuple[DamagedPart, ...] = ()
    if salvage:
        chunks, complete, damaged, application_id = _salvaged_chunks(path)
    else:
        chunks, complete, readable_length = _read_chunks(path)
    per_series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    converted_time: list[tuple[np.ndarray, np.ndarray]] = []
    latest_meta: tuple[bytes, str] | None = None
    mcap_metadata: dict[str, tuple[bytes, dict[str, str]]] = {}
    foreign_entities: set[str] = set()
    for chunk in chunks:
        batch = chunk.to_record_batch()
        names = batch.schema.names
        entity = chunk.entity_path
        if chunk.is_static:
            row_ids = batch.column(0).to_pylist()
            if entity == META_ENTITY and META_COMPONENT in names:
                for row_id, value in zip(
                    row_ids, batch.column(META_COMPONENT).to_pylist(), strict=True
                ):
                    if value and (latest_meta is None or row_id > latest_meta[0]):
                        latest_meta = (row_id, value[0])
            elif entity == CONVERTED_MCAP_METADATA_ENTITY:
                for name in names[1:]:
                    for row_id, value in zip(row_ids, batch.column(name).to_pylist(), strict=True):
                        if value and (name not in mcap_metadata or row_id > mcap_metadata[name][0]):
                            mcap_metadata[name] = (
                                row_id,
                                {pair["first"]: pair["second"] for pair in value[0]},
                            )
            elif not entity.startswith("/__") and not _is_series_styling(names):
                foreign_entities.add(entity)
            continue
        series_name = entity.lstrip("/")
        if SCALARS_COMPONENT in names and STEP_TIMELINE in names:
            steps = batch.column(STEP_TIMELINE).to_numpy(zero_copy_only=False).astype(np.int64)
            lists = batch.column(SCALARS_COMPONENT)
            flat = lists.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
            width = flat.size // max(len(steps), 1) if len(steps) else 0
            per_series.setdefault(series_name, []).append((steps, flat.reshape(len(steps), width)))
        elif CONVERTED_MCAP_COMPONENT in names:
            messages = batch.column(CONVERTED_MCAP_COMPONENT).flatten()
            steps = messages.field("step").to_numpy(zero_copy_only=False).astype(np.int64)
            times = messages.field("t").to_numpy(zero_copy_only=False).astype(np.float64)
            flat = (
                messages.field("values").flatten().to_numpy(zero_copy_only=False).astype(np.float64)
            )
            width = flat.size // max(len(steps), 1) if len(steps) else 0
            per_series.setdefault(series_name, []).append((steps, flat.reshape(len(steps), width)))
            converted_time.append((steps, times.reshape(-1, 1)))
        elif not entity.startswith("/__"):
            foreign_entities.add(entity)
    if not (latest_meta is not None or converted_time or EPISODE_METADATA in mcap_metadata):
        # Not said by the content: ours only with nothing foreign in it, under our application id.
        if not salvage:
            application_id = _application_id(path, readable_length)
        if foreign_entities or application_id != APPLICATION_ID:
            raise foreign_file_error(
                path, "entities", sorted(foreign_entities | {"/" + name for name in per_series})
            )
    if converted_time:
        per_series[TIME_SERIES] = converted_time
    merged = {
        name: (np.concatenate([s for s, _ in parts]), np.concatenate([v for _, v in parts]))
        for name, parts in per_series.items()
    }
    if not salvage:
        # rerun's reader skips a message it cannot read without a word (rerun-sdk 0.41).
        gap = series_gap({name: steps for name, (steps, _) in merged.items()})
        if gap is not None:
            name, first, last = gap
            raise ValueError(
                f"/{name} lacks steps {first}-{last} that other series have (a damaged message)"
            )
    meta: dict[str, Any] = {}
    if latest_meta is not None:
        meta = json.loads(latest_meta[1])
    else:
        meta = meta_from_metadata_records(
            {name: record for name, (_, record) in mcap_metadata.items()}
        )
    time_name = TIME_SERIES if TIME_SERIES in merged else "obs/t"
    step_times = None
    if salvage and time_name in merged:
        step_times = (merged[time_name][0], merged[time_name][1][:, 0])
    steps, values = align_series(merged)
    time_values = values.pop(TIME_SERIES, None)
    if time_values is None and meta.get("time_source") == "obs/t" and "obs/t" in values:
        time_values = values["obs/t"]
    time = time_values[:, 0].copy() if time_values is not None else steps.astype(np.float64)
    return RawColumns(
        steps=steps,
        time=time,
        values=values,
        meta=meta,
        complete=complete,
        damaged=damaged,
        step_times=step_times,
    )


@contextlib.contextmanager
def _without_file_name() -> Iterator[None]:
    """Drop rerun's "Failed to read RRD file at PATH: " from its errors (the caller names it)."""
    try:
        yield
    except RuntimeError as error:
        text = str(error)
        raise RuntimeError(
            text.split(": ", 1)[1] if text.startswith("Failed to read RRD file at ") else text
        ) from None


def _is_series_styling(component_names: Sequence[str]) -> bool:
    """Whether a static chunk is the ``SeriesLines`` styling that goes with a series."""
    return any(name.startswith("SeriesLines:") for name in component_names)


def _read_chunks(path: Path) -> tuple[list[Any], bool, int]:
    """Every chunk of the file's recording, whether the file was finished, and the length of
    the leading part made of whole messages (what was read).

    Raises
    ------
    ValueError
        For a message header that makes no sense (see :func:`_scan_frames`).
    RuntimeError
        When rerun cannot decode a message.
    """
    prefix_length, complete, damaged_at = _scan_frames(path)
    if damaged_at is not None:
        raise ValueError(f"message at byte {damaged_at} is damaged (its header makes no sense)")
    with _without_file_name():
        if complete or prefix_length == os.path.getsize(path):
            return read_chunks(path), complete, prefix_length
        # Cut inside a message by a killed writer: read the whole messages only.
        with tempfile.TemporaryDirectory() as directory:
            prefix_path = Path(directory) / "prefix.rrd"
            with open(path, "rb") as source, open(prefix_path, "wb") as target:
                target.write(source.read(prefix_length))
            return read_chunks(prefix_path), complete, prefix_length


def _application_id(path: Path, length: int | None = None) -> str | None:
    """The application id of the file's first recording (in its first ``length`` bytes), None
    when it has none."""
    with tempfile.TemporaryDirectory() as directory:
        if length is not None and length != os.path.getsize(path):
            prefix_path = Path(directory) / "prefix.rrd"
            with open(path, "rb") as source:
                prefix_path.write_bytes(source.read(length))
            path = prefix_path
        return recording_application_id(path)


def _salvaged_chunks(path: Path) -> tuple[list[Any], bool, tuple[DamagedPart, ...], str | None]:
    """Every chunk of the recording that can be read, whether the file was finished, the
    damaged parts skipped and the recording's application id.

    The whole messages (see :func:`logging_tools.salvage.rrd_messages`) are read at once; when
    that fails, or a series lost steps that others have, each message is read on its own and
    those that rerun cannot decode are left out.
    """
    data = Path(path).read_bytes()
    messages, complete, damaged = rrd_messages(data)
    header = data[:_RRD_FILE_HEADER_LENGTH]
    # Every message needs the store infos (kind 1) before it to be read alone.
    store_infos = b"".join(
        data[offset : offset + _RRD_MESSAGE_HEADER.size + length]
        for offset, kind, length in messages
        if kind == 1
    )
    with tempfile.TemporaryDirectory() as directory:
        part_path = Path(directory) / "part.rrd"

        def read(body: bytes) -> list[Any]:
            part_path.write_bytes(header + body)
            return read_chunks(part_path)

        whole = b"".join(
            data[offset : offset + _RRD_MESSAGE_HEADER.size + length]
            for offset, _, length in messages
        )
        part_path.write_bytes(header + store_infos)
        application_id = _application_id(part_path)  # read alone, as the messages will be
        try:
            chunks = read(whole)
        except (RuntimeError, ValueError):
            chunks = None
        if chunks is not None and not damaged and _series_agree(chunks):
            return chunks, complete, (), application_id
        chunks = []
        readable: list[
            tuple[int, tuple[int, int]]
        ] = []  # (offset, first and last step) of data messages
        unreadable: list[tuple[int, str]] = []
        for offset, kind, length in messages:
            if kind == 1:
                continue
            try:
                found = read(
                    store_infos + data[offset : offset + _RRD_MESSAGE_HEADER.size + length]
                )
            except (RuntimeError, ValueError) as error:
                unreadable.append((offset, str(error).split(": ", 1)[-1]))
                continue
            chunks.extend(found)
            spans = [_step_span(chunk) for chunk in found]
            spans = [span for span in spans if span is not None]
            if spans:
                readable.append((offset, (min(a for a, _ in spans), max(b for _, b in spans))))

    def steps_within(offset: int) -> tuple[int, int]:
        """The steps of the nearest readable data messages before and after ``offset``."""
        before = [span for place, span in readable if place < offset]
        after = [span for place, span in readable if place > offset]
        return (before[-1][0] if before else 1, after[0][1] if after else 2**62)

    parts = [dataclasses.replace(part, steps_within=steps_within(part.offset)) for part in damaged]
    parts += [
        DamagedPart(offset, "message", error, steps_within=steps_within(offset))
        for offset, error in unreadable
    ]
    return chunks, complete, tuple(sorted(parts, key=lambda part: part.offset)), application_id


def _step_span(chunk: Any) -> tuple[int, int] | None:
    """The first and last step of a chunk on the step timeline, None when it has none."""
    if chunk.is_static or STEP_TIMELINE not in chunk.timeline_names:
        return None
    steps = chunk.to_record_batch().column(STEP_TIMELINE).to_numpy(zero_copy_only=False)
    return (int(steps.min()), int(steps.max())) if len(steps) else None


def _series_agree(chunks: Sequence[Any]) -> bool:
    """Whether no series of these chunks lacks steps that another has.

    See :func:`logging_tools.salvage.series_gap`.
    """
    per_series: dict[str, list[np.ndarray]] = {}
    for chunk in chunks:
        if _step_span(chunk) is not None:
            steps = chunk.to_record_batch().column(STEP_TIMELINE).to_numpy(zero_copy_only=False)
            per_series.setdefault(chunk.entity_path, []).append(steps)
    return series_gap({name: np.concatenate(parts) for name, parts in per_series.items()}) is None


def has_footer(path: Path) -> bool:
    """Whether an ``.rrd`` file ends with Rerun's end-of-stream message (it was finished).

    Walks the message headers; a file cut inside a message, or without the end marker, is
    unfinished.
    """
    return _scan_frames(path)[1]


def complete_prefix_length(path: Path) -> int:
    """Length in bytes of the leading part of an ``.rrd`` made of whole messages.

    A process killed while writing leaves a file that may end inside a message; rerun's reader
    rejects such a file whole, so recovery reads this prefix only.
    """
    return _scan_frames(path)[0]


def _scan_frames(path: Path) -> tuple[int, bool, int | None]:
    """Walk the message headers: (length of the leading whole messages, whether the end message
    was reached, offset of a message header that does not make sense or None).

    A header of an unknown kind, or one that runs past the end of a file that has rerun's
    trailer (so was finished), is damage; a message running past the end of a file without the
    trailer is where a killed writer stopped.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as stream:
        header = stream.read(_RRD_FILE_HEADER_LENGTH)
        if len(header) < _RRD_FILE_HEADER_LENGTH or not header.startswith(RRD_MAGIC):
            return 0, False, None
        offset = _RRD_FILE_HEADER_LENGTH
        while offset + _RRD_MESSAGE_HEADER.size <= size:
            stream.seek(offset)
            kind, length = _RRD_MESSAGE_HEADER.unpack(stream.read(_RRD_MESSAGE_HEADER.size))
            end = offset + _RRD_MESSAGE_HEADER.size + length
            if kind not in _RRD_KINDS:
                return offset, False, offset
            if end > size:
                stream.seek(max(size - _RRD_TRAILER_TAIL, 0))
                finished = stream.read(len(_RRD_TRAILER_MAGIC)) == _RRD_TRAILER_MAGIC
                return offset, False, offset if finished else None
            if kind == _RRD_KIND_END:
                return offset, True, None
            offset = end
        return offset, False, None


def run_rerun(
    arguments: Sequence[str], *, timeout: float = 120.0
) -> subprocess.CompletedProcess[str]:
    """Run the bundled rerun CLI with ``arguments`` and capture its output."""
    return subprocess.run(
        [*rerun_command(), *arguments], capture_output=True, text=True, timeout=timeout
    )


def verify_rrd(*paths: Path) -> tuple[bool, str]:
    """``rerun rrd verify PATH...``: whether rerun loads every file, and the last line it said."""
    result = run_rerun(["rrd", "verify", *(str(path) for path in paths)])
    output = (result.stdout + result.stderr).strip()
    return result.returncode == 0, output.splitlines()[-1] if output else ""


def convert_mcap_to_rrd_with_rerun(
    source: Path, destination: Path
) -> subprocess.CompletedProcess[str]:
    """``rerun mcap convert SOURCE -o DESTINATION`` with a duration timeline (simulation time)."""
    return run_rerun(
        ["mcap", "convert", str(source), "-o", str(destination), "--timeline-type", "duration"]
    )


def viewer_command(paths: Sequence[Path], *, web: bool) -> list[str]:
    """The command that opens ``paths`` in the Rerun viewer.

    With ``web``, ``--web-viewer`` serves the viewer over HTTP.
    """
    command = [*rerun_command(), *(str(path) for path in paths)]
    if web:
        command.append("--web-viewer")
    return command
