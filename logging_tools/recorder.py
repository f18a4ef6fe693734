"""One episode's files: an ``.rrd`` and/or an ``.mcap``, written block by block.

:class:`EpisodeRecorder` claims the file names, opens one writer per format, passes every block
of steps to each and finishes them; a writer whose file fails (a full disk, ...) is dropped and
reported, the others go on. It knows nothing about Gymnasium; the loggers of
:mod:`logging_tools.episode_logger` and :mod:`logging_tools.vector_logger` feed it.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .columns import seconds_to_nanoseconds
from .errors import LoggingError
from .failures import LogFailure
from .files import claim_episode_files
from .mcap_schema import EPISODE_END_METADATA
from .mcap_writer import McapEpisodeWriter
from .rerun_adapter import RrdEpisodeWriter
from .series import SeriesSpec

#: Formats a logger can write.
FORMATS = ("rrd", "mcap")


def check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    """Validate the ``formats`` argument of a logger.

    Raises
    ------
    LoggingError
        For an unknown or repeated format, or none at all.
    """
    if isinstance(formats, str):
        formats = (formats,)
    chosen = tuple(formats)
    unknown = [name for name in chosen if name not in FORMATS]
    if unknown or not chosen or len(set(chosen)) != len(chosen):
        raise LoggingError(f"formats must be a non-empty selection of {FORMATS}, got {chosen!r}")
    return chosen


class EpisodeRecorder:
    """Writes one episode to one file per format.

    A writer that fails with an ``OSError`` (a full disk, an I/O error, ...) is dropped: its file
    keeps what was written, ``on_failure`` gets a :class:`~logging_tools.LogFailure`, and the
    other formats go on. Any other error raises :class:`~logging_tools.LoggingError`.

    Parameters
    ----------
    directory : pathlib.Path
        Checked log directory.
    stem : str
        Wanted file name without extension (a free suffix is added if it is taken).
    formats : tuple of str
        Subset of :data:`FORMATS`.
    overwrite : bool
        Replace existing files of the same name.
    flush_every : int
        Largest block of steps that will be written at once.
    on_failure : callable, optional
        Called with the :class:`~logging_tools.LogFailure` of each writer that failed.
    """

    def __init__(
        self,
        directory: Path,
        stem: str,
        formats: tuple[str, ...],
        *,
        overwrite: bool,
        flush_every: int,
        on_failure: Callable[[LogFailure], Any] | None = None,
    ) -> None:
        claimed = claim_episode_files(directory, stem, formats, overwrite=overwrite)
        self.paths: dict[str, Path] = {name: path for name, (path, _) in claimed.items()}
        self.stem = next(iter(self.paths.values())).stem
        self._on_failure = on_failure
        self._writers: list[Any] = []
        self._begun = False
        self._finished = False
        handed_over: set[str] = set()
        try:
            for file_format, (path, descriptor) in claimed.items():
                handed_over.add(file_format)
                stream = None
                try:
                    if file_format == "rrd":
                        stream = os.fdopen(descriptor, "wb", buffering=0)  # written in large pieces
                        # From the full path: the same file gets the same id, two files never share
                        # one (the viewer would merge them into one recording).
                        recording_id = str(uuid.uuid5(uuid.NAMESPACE_URL, path.resolve().as_uri()))
                        writer: Any = RrdEpisodeWriter(
                            path, recording_id=recording_id, recording_name=self.stem, stream=stream
                        )
                    else:
                        stream = os.fdopen(descriptor, "wb", buffering=1 << 20)
                        writer = McapEpisodeWriter(stream, path, capacity=flush_every)
                except OSError as error:  # the file stays, as far as it was written
                    _close_quietly(stream, descriptor)
                    self._failed(path, file_format, error)
                    continue
                self._writers.append(writer)
            # The .rrd first: rerun encodes on its own threads while the MCAP chunk is built.
            self._writers.sort(key=lambda writer: not isinstance(writer, RrdEpisodeWriter))
        except Exception as error:
            for writer in self._writers:
                try:
                    writer.finish()
                except Exception:
                    pass
            for file_format, (path, descriptor) in claimed.items():
                if file_format not in handed_over:
                    os.close(descriptor)
                path.unlink(missing_ok=True)
            raise LoggingError(
                f"cannot open episode files {self.stem} in {directory}: {error}"
            ) from error

    @property
    def begun(self) -> bool:
        """Whether :meth:`begin` has run."""
        return self._begun

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` has run."""
        return self._finished

    def begin(self, layout: Sequence[SeriesSpec], meta: Mapping[str, Any]) -> None:
        """Register the series and write the episode's metadata (static, at the start)."""
        self._begun = True
        self._call("begin", layout, meta)

    def write_block(
        self,
        time: np.ndarray,
        steps: np.ndarray,
        columns: Sequence[tuple[str, np.ndarray]],
        *,
        wait: bool = True,
    ) -> None:
        """Write ``k`` steps to every file; when this returns they are in the files.

        Parameters
        ----------
        time : numpy.ndarray, shape (k,)
            Simulation time in seconds.
        steps : numpy.ndarray of int64, shape (k,)
            Step indices.
        columns : sequence of (str, numpy.ndarray of shape (k, width))
            Series values in layout order (the time series excluded).
        wait : bool, default True
            Block until the ``.rrd`` has them too; False when :meth:`finish` follows at once
            (it flushes anyway).
        """
        if len(time):
            self._call("write_block", time, steps, columns, seconds_to_nanoseconds(time))
            if wait:  # the .mcap writer returns once its chunk is in the file: only the .rrd waits
                self._call("wait", only=RrdEpisodeWriter)

    def finish(self, meta: Mapping[str, Any], end: Mapping[str, Any]) -> None:
        """Write the end-of-episode metadata and close every file. Idempotent.

        Parameters
        ----------
        meta : mapping
            The full metadata including ``end`` (the ``.rrd`` replaces its static document).
        end : mapping
            The end-of-episode record alone (the ``.mcap`` appends it as a metadata record).

        Raises
        ------
        LoggingError
            For an error that is not an ``OSError`` (every file is closed first).
        """
        if self._finished:
            return
        self._finished = True
        errors = []
        for writer in list(self._writers):
            try:
                if isinstance(writer, RrdEpisodeWriter):
                    writer.write_meta(meta)
                else:
                    writer.write_metadata(EPISODE_END_METADATA, end)
            except OSError as error:
                self._drop(writer, error)
            except Exception as error:  # still close the file
                errors.append((writer.path, error))
        # The .rrd last: rerun writes what it was sent on its own threads meanwhile.
        for writer in reversed(list(self._writers)):
            try:
                writer.finish()
            except OSError as error:
                self._drop(writer, error)
            except Exception as error:
                errors.append((writer.path, error))
        self._writers.clear()
        if errors:
            path, error = errors[0]
            raise LoggingError(f"cannot finish {path}: {error}") from error

    def _call(self, method: str, *arguments: Any, only: type | None = None) -> None:
        for writer in list(self._writers):
            if only is not None and not isinstance(writer, only):
                continue
            try:
                getattr(writer, method)(*arguments)
            except OSError as error:
                self._drop(writer, error)
            except Exception as error:
                raise LoggingError(f"cannot write {writer.path}: {error}") from error

    def _drop(self, writer: Any, error: OSError) -> None:
        """Stop writing ``writer``'s file after ``error``; the other files go on."""
        self._writers.remove(writer)
        writer.abort()
        self._failed(writer.path, "rrd" if isinstance(writer, RrdEpisodeWriter) else "mcap", error)

    def _failed(self, path: Path, file_format: str, error: OSError) -> None:
        if self._on_failure is not None:
            self._on_failure(LogFailure.from_error(path, file_format, error))


def _close_quietly(stream: Any, descriptor: int) -> None:
    """Close a file whose writer could not be made (its stream, else its descriptor)."""
    try:
        if stream is not None:
            stream.close()
        else:
            os.close(descriptor)
    except OSError:
        pass
