"""Where episode files go: checking the log directory and claiming file names atomically.

Names are claimed with ``O_CREAT | O_EXCL``, so two processes (or two loggers) never write the
same file: whoever creates the file first owns it. An existing file is never overwritten unless
the logger was built with ``overwrite=True``; otherwise the next free suffix is taken
(``stem.rrd`` taken -> ``stem-1.rrd``, then ``stem-2.rrd``, ...), the same one for every format
of the episode.
"""

from __future__ import annotations

import itertools
import os
import uuid
from collections.abc import Sequence
from pathlib import Path

from .errors import LogDirectoryError

#: File-name extension of each supported format.
EXTENSIONS = {"rrd": ".rrd", "mcap": ".mcap"}


def check_log_directory(log_dir: str | os.PathLike[str]) -> Path:
    """Create ``log_dir`` if needed and check that files can be created in it.

    Raises
    ------
    LogDirectoryError
        Naming the directory, when it cannot be created or written to.
    """
    directory = Path(log_dir)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise LogDirectoryError(
            f"cannot create log directory {directory}: {error.strerror or error}"
        ) from error
    if not directory.is_dir():
        raise LogDirectoryError(f"log directory {directory} is not a directory")
    probe = directory / f".delay-logs-probe-{os.getpid()}-{uuid.uuid4().hex}"
    try:
        descriptor = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        raise LogDirectoryError(
            f"cannot write to log directory {directory}: {error.strerror or error}"
        ) from error
    return directory


def claim_episode_files(
    directory: Path, stem: str, formats: Sequence[str], *, overwrite: bool
) -> dict[str, tuple[Path, int]]:
    """Create one empty file per format for the episode ``stem`` and return them, opened.

    Parameters
    ----------
    directory : pathlib.Path
        The (checked) log directory.
    stem : str
        File name without extension, e.g. ``example1__algorithm_a__seed7__ep0``.
    formats : sequence of str
        Keys of :data:`EXTENSIONS`.
    overwrite : bool
        Replace existing files of that name instead of picking the next free suffix.

    Returns
    -------
    dict of str to (pathlib.Path, int)
        Per format, the path and an open, exclusively created write descriptor.
    """
    for attempt in itertools.count():
        name = stem if attempt == 0 else f"{stem}-{attempt}"
        claimed: dict[str, tuple[Path, int]] = {}
        try:
            for file_format in formats:
                path = directory / (name + EXTENSIONS[file_format])
                if overwrite:
                    try:
                        path.unlink()
                    except FileNotFoundError:
                        pass
                descriptor = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                claimed[file_format] = (path, descriptor)
        except FileExistsError:
            release(claimed)
            if overwrite:
                raise LogDirectoryError(
                    f"{directory / name} is being written by another logger"
                ) from None
            continue
        except OSError as error:
            release(claimed)
            raise LogDirectoryError(
                f"cannot create episode files in {directory}: {error.strerror or error}"
            ) from error
        return claimed
    raise AssertionError("unreachable")


def release(claimed: dict[str, tuple[Path, int]]) -> None:
    """Close and delete files claimed by :func:`claim_episode_files` but not used."""
    for path, descriptor in claimed.values():
        try:
            os.close(descriptor)
        finally:
            try:
                path.unlink()
            except FileNotFoundError:
                pass
