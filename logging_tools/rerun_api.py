"""The one module of the project that imports rerun-sdk (written against rerun-sdk 0.41).

Rerun's Python API changes with every minor release, so everything else reaches rerun through
the small surface below: :class:`EpisodeRecording` (one ``RecordingStream`` per episode with its
own file sink, no global recording state), :func:`make_blueprint` (a view layout described with
plain data), :func:`read_chunks` and :func:`application_id` (the file reader), and
:func:`rerun_command` (the bundled command line).

The default path uses rerun's public API only (``RecordingStream.log``, ``send_columns`` with
``TimeColumn`` and ``Scalars.columns``, ``send_blueprint``, ``save``). A private fast path
(``rerun.bindings``) is taken automatically when every private function it needs is there with
the signature it was written against (:data:`PRIVATE_SIGNATURES`); it pays for two things
(``benchmarks/rerun_calls.py`` measures both):

- native threads: in rerun-sdk 0.41 every finished recording keeps two native threads alive
  until a private sweep runs, and every public ``send_blueprint`` leaves two more behind that no
  sweep frees; a long run of short episodes would pile up thousands of threads;
- time per episode: the public ``send_blueprint`` builds the blueprint anew (milliseconds per
  episode), the fast path sends one cached copy.

Setting the environment variable :data:`PUBLIC_API_VARIABLE` to ``1`` forces the public path
(the tests run it so); :func:`private_bindings` says which path a new recording takes.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys
import threading
import warnings
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

#: Environment variable that, set to ``1``, makes new recordings use rerun's public API only.
PUBLIC_API_VARIABLE = "DELAY_ID_RERUN_PUBLIC_API"

#: The private functions of ``rerun.bindings`` that the fast path calls, with the signatures it
#: was written against (rerun-sdk 0.41). Any difference and the public path is taken.
PRIVATE_SIGNATURES = {
    "log_arrow_msg": "(entity_path, components, static_, recording=None)",
    "send_arrow_chunk": "(entity_path, timelines, components, recording=None)",
    "new_blueprint": (
        "(application_id, make_default=True, make_thread_default=True, default_enabled=True)"
    ),
    "send_blueprint": "(blueprint, make_active=False, make_default=True, recording=None)",
    "flush_and_cleanup_orphaned_recordings": "()",
}
#: Private methods of rerun's Python classes that the fast path calls.
PRIVATE_METHODS = (
    (rrb.Blueprint, "_log_to_stream"),
    (rr.RecordingStream, "_from_native"),
)

#: Largest number of values in one column sent without ``send_columns`` (int32 list offsets).
_MAX_DIRECT_COLUMN_VALUES = 2**31 - 1


def missing_private_functions() -> list[str]:
    """The private functions of the fast path that this rerun-sdk lacks or has changed."""
    bindings = getattr(rr, "bindings", None)
    missing = [
        name
        for name, signature in PRIVATE_SIGNATURES.items()
        if getattr(getattr(bindings, name, None), "__text_signature__", None) != signature
    ]
    missing += [
        f"{owner.__name__}.{name}" for owner, name in PRIVATE_METHODS if not hasattr(owner, name)
    ]
    return missing


@functools.lru_cache(maxsize=1)
def _bindings_if_complete() -> Any | None:
    return None if missing_private_functions() else rr.bindings


def private_bindings() -> Any | None:
    """``rerun.bindings`` when the fast path is taken, else None (the public path).

    The fast path is taken unless :data:`PUBLIC_API_VARIABLE` is ``1`` or a function of
    :data:`PRIVATE_SIGNATURES` is missing or changed.
    """
    if os.environ.get(PUBLIC_API_VARIABLE) == "1":
        return None
    return _bindings_if_complete()


class _RecordingThreads:
    """Frees the native threads of finished recordings (fast path only).

    In rerun-sdk 0.41 a ``RecordingStream`` keeps two native threads alive after ``disconnect()``
    and after the Python object is gone, until a sweep of orphaned recordings runs. The sweep
    flushes every open recording (about 0.2 ms each), so it runs once per batch of finished
    recordings: when their number reaches a quarter of the open ones (at least 8).
    """

    open = 0
    finished_since_sweep = 0

    @classmethod
    def opened(cls) -> None:
        cls.open += 1

    @classmethod
    def finished(cls) -> None:
        cls.open -= 1
        cls.finished_since_sweep += 1
        if cls.finished_since_sweep >= max(8, cls.open // 4):
            cls.finished_since_sweep = 0
            bindings = private_bindings()
            if bindings is not None:
                bindings.flush_and_cleanup_orphaned_recordings()


class _LoggedMessages:
    """Stands in for a ``RecordingStream`` and keeps what is logged to it, as arrow arrays.

    ``log`` takes what ``RecordingStream.log`` takes; :meth:`replay` logs the same components
    again to a real stream through ``log_arrow_msg``, without the archetypes' conversion.
    """

    def __init__(self) -> None:
        self.messages: list[tuple[str, dict[Any, pa.Array], bool]] = []

    def log(
        self,
        entity_path: str,
        entity: Any,
        *extra: Any,
        static: bool = False,
        strict: bool | None = None,
    ) -> None:
        if not isinstance(entity_path, str):
            raise TypeError(f"entity path {entity_path!r} is not a string")
        components: dict[Any, pa.Array] = {}
        for item in (entity, *extra):
            as_batches = getattr(item, "as_component_batches", None)
            for batch in as_batches() if as_batches is not None else item:
                array = batch.as_arrow_array()
                if array is not None:
                    components.setdefault(batch.component_descriptor(), array)
        self.messages.append((entity_path, components, bool(static)))

    def replay(self, stream: rr.RecordingStream, bindings: Any) -> None:
        """Log every kept message to ``stream``."""
        native = stream.to_native()
        for entity_path, components, static in self.messages:
            bindings.log_arrow_msg(
                entity_path, components=components, static_=static, recording=native
            )


@dataclasses.dataclass(frozen=True)
class SeriesView:
    """A time-series view: ``origin`` and below, or only ``contents``; ``visible`` maps an
    entity to which of its components are drawn."""

    name: str
    origin: str
    contents: tuple[str, ...] | None = None
    visible: tuple[tuple[str, tuple[bool, ...]], ...] = ()


@dataclasses.dataclass(frozen=True)
class TextView:
    """A text-document view of the entity ``origin``."""

    name: str
    origin: str


@dataclasses.dataclass(frozen=True)
class BlueprintLayout:
    """Side-by-side columns of stacked views, then one column of tabs; the time panel on
    ``timeline``."""

    columns: tuple[tuple[SeriesView, ...], ...]
    tabs: tuple[SeriesView | TextView, ...]
    timeline: str


def _view(view: SeriesView | TextView) -> Any:
    if isinstance(view, TextView):
        return rrb.TextDocumentView(name=view.name, origin=view.origin)
    overrides = {
        entity: rr.SeriesLines.from_fields(visible_series=list(shown))
        for entity, shown in view.visible
    }
    options: dict[str, Any] = {"overrides": overrides} if overrides else {}
    if view.contents is not None:
        options["contents"] = list(view.contents)
    return rrb.TimeSeriesView(name=view.name, origin=view.origin, **options)


def make_blueprint(layout: BlueprintLayout) -> rrb.Blueprint:
    """The rerun blueprint of ``layout`` (panels expanded)."""
    columns = [rrb.Vertical(*(_view(view) for view in column)) for column in layout.columns]
    columns.append(rrb.Tabs(*(_view(view) for view in layout.tabs)))
    return rrb.Blueprint(
        rrb.Horizontal(*columns), rrb.TimePanel(timeline=layout.timeline), collapse_panels=False
    )


class _CachedBlueprint:
    """A default blueprint logged once, sent to any number of recordings (fast path).

    ``RecordingStream.send_blueprint`` builds the blueprint in a temporary stream each time
    (about 4 ms: the archetypes, a stream and its threads), and that stream is never
    disconnected, which leaves two native threads behind per call (rerun-sdk 0.41). This keeps
    one blueprint stream and the blueprint's components as arrow arrays: :meth:`send` logs them
    again into a fresh in-memory sink of that stream and hands the sink's messages to the
    recording (rerun's send consumes them), well under a millisecond.

    Every file then holds the same blueprint (same store id, same contents): a viewer that opens
    several episodes of one layout sees one blueprint.
    """

    def __init__(self, blueprint: rrb.Blueprint, application_id: str, bindings: Any) -> None:
        self._bindings = bindings
        self._messages = _LoggedMessages()
        blueprint.to_blueprint()._log_to_stream(self._messages)
        self._stream = rr.RecordingStream._from_native(
            bindings.new_blueprint(
                application_id=application_id,
                make_default=False,
                make_thread_default=False,
                default_enabled=True,
            )
        )
        self._lock = threading.Lock()
        _RecordingThreads.opened()

    def send(self, recording: rr.RecordingStream) -> None:
        """Send the blueprint to ``recording`` as its active default."""
        with self._lock:
            stream = self._stream
            stream.set_time("blueprint", sequence=0)  # a per-thread setting: set it every time
            self._messages.replay(stream, self._bindings)
            memory = stream.memory_recording()  # takes over what the stream holds
            self._bindings.send_blueprint(
                memory.storage, True, True, recording=recording.to_native()
            )


#: Blueprints kept for reuse, most recently used last: at most this many layouts.
MAX_CACHED_BLUEPRINTS = 8

_blueprints: OrderedDict[tuple, _CachedBlueprint] = OrderedDict()
_blueprints_lock = threading.Lock()
# Blueprints made before a fork: a forked child never touches (nor frees) their streams.
_inherited_blueprints: list[_CachedBlueprint] = []


def _cached_blueprint(
    layout: BlueprintLayout, application_id: str, bindings: Any
) -> _CachedBlueprint:
    """The :class:`_CachedBlueprint` of ``layout``, made once per layout and process.

    A blueprint dropped from the cache is left to the sweep of orphaned recordings (see
    :class:`_RecordingThreads`), since another thread may still be sending it.
    """
    key = (os.getpid(), application_id, layout)
    with _blueprints_lock:
        for stale in [other for other in _blueprints if other[0] != key[0]]:
            _inherited_blueprints.append(_blueprints.pop(stale))
        cached = _blueprints.get(key)
        if cached is not None:
            _blueprints.move_to_end(key)
            return cached
    made = _CachedBlueprint(make_blueprint(layout), application_id, bindings)
    with _blueprints_lock:
        cached = _blueprints.setdefault(key, made)  # another thread may have made it meanwhile
        evicted = len(_blueprints) - MAX_CACHED_BLUEPRINTS
        while len(_blueprints) > MAX_CACHED_BLUEPRINTS:
            _blueprints.popitem(last=False)
    for _ in range(max(evicted, 0) + (cached is not made)):
        _RecordingThreads.finished()
    return cached


@functools.lru_cache(maxsize=16)
def _series_styles(styles: tuple[tuple[str, tuple[str, ...], tuple[tuple[int, ...], ...]], ...]):
    """The static ``SeriesLines`` of :meth:`EpisodeRecording.log_series_styles`, as arrow."""
    messages = _LoggedMessages()
    for entity, names, colors in styles:
        messages.log(entity, rr.SeriesLines(names=list(names), colors=list(colors)), static=True)
    return messages


@functools.lru_cache(maxsize=1)
def _document_descriptors(json_component: str) -> tuple[Any, Any, Any]:
    """Descriptors of a ``TextDocument``'s text and media type, and of the ``AnyValues`` JSON."""
    messages = _LoggedMessages()
    messages.log(
        "/",
        rr.TextDocument("-", media_type=rr.MediaType.MARKDOWN),
        rr.AnyValues(**{json_component: "{}"}),
    )
    by_name = {descriptor.component: descriptor for descriptor in messages.messages[0][1]}
    return by_name["TextDocument:text"], by_name["TextDocument:media_type"], by_name[json_component]


@functools.lru_cache(maxsize=1)
def _scalars_descriptor() -> Any:
    """Rerun's component descriptor of ``Scalars:scalars``."""
    return next(iter(rr.Scalars.columns(scalars=np.zeros(1)))).component_descriptor()


@functools.lru_cache(maxsize=32)
def _list_offsets(count: int, width: int) -> pa.Array:
    """Offsets of ``count`` lists of ``width`` values each, as an int32 arrow array."""
    return pa.array(np.arange(count + 1, dtype=np.int32) * np.int32(width), pa.int32())


def _scalars_column(values: np.ndarray) -> pa.Array:
    """Values of shape (k, width) as the arrow array ``Scalars.columns`` makes: k lists of width."""
    count, width = values.shape
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1), pa.float64())
    return pa.ListArray.from_arrays(_list_offsets(count, width), flat)


class _DurationColumn(rr.TimeColumnLike):
    """A ``TimeColumnLike`` (rerun's public protocol) of nanosecond durations.

    ``rr.TimeColumn(duration=...)`` spends about a millisecond per 4096 rows inside pyarrow's
    timedelta conversion; wrapping the int64 buffer as durations copies nothing.
    """

    def __init__(self, timeline: str, nanoseconds: np.ndarray) -> None:
        self._timeline = timeline
        values = np.ascontiguousarray(nanoseconds, dtype=np.int64)
        self._times = pa.Array.from_buffers(
            pa.duration("ns"), len(values), [None, pa.py_buffer(values)]
        )

    def timeline_name(self) -> str:
        return self._timeline

    def as_arrow_array(self) -> pa.Array:
        return self._times


class TimeColumns:
    """The time columns of a block of rows: a duration timeline and a sequence timeline.

    Parameters
    ----------
    duration_timeline, sequence_timeline : str
        Names of the timelines.
    nanoseconds : numpy.ndarray of int64, shape (k,)
        Durations in nanoseconds (exact: no float seconds on the way).
    sequence : numpy.ndarray of int64, shape (k,)
        Sequence numbers.
    """

    def __init__(
        self,
        duration_timeline: str,
        nanoseconds: np.ndarray,
        sequence_timeline: str,
        sequence: np.ndarray,
    ) -> None:
        self.indexes = (
            _DurationColumn(duration_timeline, nanoseconds),
            rr.TimeColumn(sequence_timeline, sequence=sequence),
        )
        self.arrays = {column.timeline_name(): column.as_arrow_array() for column in self.indexes}


class EpisodeRecording:
    """One ``RecordingStream`` writing one ``.rrd`` file.

    Parameters
    ----------
    path : str
        File (or pipe) that rerun's file sink opens and writes.
    application_id, recording_id, recording_name : str
        Rerun's application id, recording id and the name shown in the viewer.
    """

    def __init__(
        self, path: str, *, application_id: str, recording_id: str, recording_name: str
    ) -> None:
        self._bindings = private_bindings()
        self.application_id = application_id
        self._recording: rr.RecordingStream | None = rr.RecordingStream(
            application_id,
            recording_id=recording_id,
            make_default=False,
            make_thread_default=False,
            send_properties=False,  # the default properties carry a wall-clock start time
            batcher_config=rr.ChunkBatcherConfig.NEVER(),  # our columns are already batched
        )
        self._recording.save(path)
        self._recording.send_recording_name(recording_name)
        _RecordingThreads.opened()

    @property
    def uses_private_api(self) -> bool:
        """Whether this recording takes the private fast path."""
        return self._bindings is not None

    def log_series_styles(
        self, styles: tuple[tuple[str, tuple[str, ...], tuple[tuple[int, ...], ...]], ...]
    ) -> None:
        """Log static ``SeriesLines``: (entity path, component names, RGB colours) each."""
        if self._bindings is not None:
            _series_styles(styles).replay(self._recording, self._bindings)
            return
        for entity, names, colors in styles:
            self._recording.log(
                entity, rr.SeriesLines(names=list(names), colors=list(colors)), static=True
            )

    def log_document(self, entity: str, markdown: str, json_component: str, text: str) -> None:
        """Log (or replace) a static markdown ``TextDocument`` with ``text`` as the
        ``AnyValues`` component ``json_component`` beside it."""
        if self._bindings is None:
            self._recording.log(
                entity,
                rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN),
                rr.AnyValues(**{json_component: text}),
                static=True,
            )
            return
        text_descriptor, media_type, json_descriptor = _document_descriptors(json_component)
        components = {
            text_descriptor: pa.array([markdown], pa.utf8()),
            media_type: pa.array(["text/markdown"], pa.utf8()),
            json_descriptor: pa.array([text], pa.utf8()),
        }
        # What log(TextDocument(...), AnyValues(...)) sends, without the archetypes' conversions.
        self._bindings.log_arrow_msg(
            entity, components=components, static_=True, recording=self._recording.to_native()
        )

    def send_scalars(self, entity: str, times: TimeColumns, values: np.ndarray) -> None:
        """Send ``Scalars`` of shape (k, width) at the ``k`` rows of ``times``."""
        if self._bindings is not None and values.size <= _MAX_DIRECT_COLUMN_VALUES:
            # What send_columns(Scalars.columns(...)) sends, without its per-call conversions.
            self._bindings.send_arrow_chunk(
                entity,
                timelines=times.arrays,
                components={_scalars_descriptor(): _scalars_column(values)},
                recording=self._recording.to_native(),
            )
            return
        self._recording.send_columns(
            entity, indexes=times.indexes, columns=rr.Scalars.columns(scalars=values)
        )

    def send_blueprint(self, layout: BlueprintLayout) -> None:
        """Send the blueprint of ``layout`` as the recording's active default."""
        if self._bindings is not None:
            _cached_blueprint(layout, self.application_id, self._bindings).send(self._recording)
        else:
            self._recording.send_blueprint(
                make_blueprint(layout), make_active=True, make_default=True
            )

    def flush(self) -> None:
        """Block until everything sent so far is handed to the file sink."""
        self._recording.flush()

    def disconnect(self) -> None:
        """Flush and close the file (writes rerun's footer); the stream is dropped after."""
        try:
            self._recording.disconnect()
        finally:
            self._recording = None  # the last reference: lets the sweep free its threads
            _RecordingThreads.finished()


def read_chunks(path: Path) -> list[Any]:
    """Every chunk of the file's recording (``rerun.chunk`` chunks, in file order).

    Raises
    ------
    RuntimeError
        When rerun cannot decode a message.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "RRD file has no footer" for unfinished files
        return list(RrdReader(path).stream())


def application_id(path: Path) -> str | None:
    """The application id of the file's first recording, None when it has none or rerun cannot
    read the file."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            recordings = RrdReader(path).recordings()
    except (RuntimeError, ValueError):
        return None
    return recordings[0].application_id if recordings else None


def rerun_command() -> list[str]:
    """The command that runs the rerun CLI bundled with rerun-sdk."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.exists():
            return [str(binary)]
    except ImportError:
        pass
    return [sys.executable, "-m", "rerun"]
