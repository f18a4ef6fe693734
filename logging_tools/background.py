"""Jobs run off the caller's thread: opening and finishing an episode's ``.rrd``.

Rerun's file sink makes its caller wait for rerun's own threads: ``save`` (opening the file) and
``disconnect`` (flush, footer, joining the sink's threads) take one to two milliseconds each per
episode, almost all of it waiting. :class:`~logging_tools.rerun_adapter.RrdEpisodeWriter` hands
these two calls to the one daemon thread of this module, in order, so that the logger's caller
goes on stepping meanwhile. Everything else stays on the caller's thread, every block of steps
sent and flushed there included: while the caller computes, a job gets the GIL back only every
``sys.getswitchinterval()`` (5 ms), and each hand-over stalls the caller, so a job is worth it
only for a long wait between few Python calls. (For the same reason the last block of an
episode is sent to rerun in memory of arrow's own: rerun frees what it has written on its own
threads, and freeing numpy memory takes the GIL.)

At most :data:`MAX_PENDING_JOBS` jobs are queued or running: :func:`submit` waits for a free
place beyond that. :func:`wait_for_file` lets a reader in this process wait for a file that is
still being finished; :func:`drain` waits for every job (at interpreter exit). A job's error is
kept in the :class:`Job`, for its owner to raise; :func:`unreported_failures` lists those that
nobody raised.
"""

from __future__ import annotations

import collections
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: Most jobs queued or running at once (each holds one episode's ``.rrd`` until it is done).
MAX_PENDING_JOBS = 8


class Job:
    """One call to run on the worker thread; :meth:`wait` blocks until it has run.

    Attributes
    ----------
    error : BaseException or None
        What the call raised.
    """

    __slots__ = ("_call", "_done", "error", "file", "reported")

    def __init__(self, function: Callable[..., Any], arguments: tuple, file: Path | None = None) -> None:
        self._call: tuple | None = (function, arguments)
        self._done = threading.Event()
        self.error: BaseException | None = None
        self.file = file
        self.reported = False  # set by whoever raises the error

    @property
    def done(self) -> bool:
        """Whether the call has run."""
        return self._done.is_set()

    def wait(self) -> None:
        """Block until the call has run (its error, if any, is in :attr:`error`)."""
        self._done.wait()

    def run(self) -> None:
        call, self._call = self._call, None  # drop the references once run
        if call is None:
            return
        try:
            function, arguments = call
            function(*arguments)
        except BaseException as error:  # noqa: BLE001 - kept for the job's owner to raise
            self.error = error
        finally:
            self._done.set()

    def abandon(self, error: BaseException) -> None:
        """Mark a job that will never run (its worker is gone) as done with ``error``."""
        self._call = None
        self.error = error
        self._done = threading.Event()  # the old one's lock may be held by a thread that is gone
        self._done.set()


class _Worker:
    """One daemon thread running jobs in the order they were submitted."""

    def __init__(self) -> None:
        # Reentrant: a finaliser run by the garbage collector inside a locked section may submit.
        self._condition = threading.Condition(threading.RLock())
        self._queue: collections.deque[Job] = collections.deque()
        self._pending = 0  # queued or running
        self._running: Job | None = None
        self._thread: threading.Thread | None = None
        self._files: dict[str, Job] = {}  # file being finished -> the job that finishes it
        self._failed: list[Job] = []  # jobs that failed to finish their file

    def submit(self, function: Callable[..., Any], arguments: tuple, file: Path | None) -> Job:
        job = Job(function, arguments, file)
        with self._condition:
            # A finaliser run by the garbage collector inside a job may submit: it must not wait
            # for a place that only this thread can free (the bound is exceeded by those few).
            while self._pending >= MAX_PENDING_JOBS and threading.current_thread() is not self._thread:
                self._condition.wait()
            self._queue.append(job)
            self._pending += 1
            if file is not None:
                self._files[_file_key(file)] = job
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="logging_tools-rrd", daemon=True)
                self._thread.start()
            self._condition.notify_all()
        return job

    def _run(self) -> None:
        while True:
            with self._condition:
                while not self._queue:
                    self._condition.wait()
                job = self._running = self._queue.popleft()
            job.run()
            with self._condition:
                self._running = None
                self._pending -= 1
                for key in [key for key, other in self._files.items() if other is job]:
                    del self._files[key]
                if job.error is not None and job.file is not None:
                    self._failed = [other for other in self._failed if not other.reported]
                    self._failed.append(job)
                self._condition.notify_all()

    def drain(self) -> None:
        if threading.current_thread() is self._thread:
            return
        with self._condition:
            while self._pending:
                self._condition.wait()

    def job_for(self, file: Path) -> Job | None:
        if not self._files:
            return None
        with self._condition:
            return self._files.get(_file_key(file))

    def unreported_failures(self) -> list[Job]:
        with self._condition:
            self._failed = [job for job in self._failed if not job.reported]
            return list(self._failed)

    def abandon_all(self) -> None:
        """In a forked child: the jobs of the parent's thread will never run here."""
        error = RuntimeError("the process forked while this job was pending; the child cannot run it")
        for job in (*self._queue, *([self._running] if self._running is not None else [])):
            job.abandon(error)


def _file_key(file: Path) -> str:
    return os.path.abspath(file)


_worker = _Worker()


def _after_fork_in_child() -> None:
    global _worker
    old, _worker = _worker, _Worker()
    old.abandon_all()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def submit(function: Callable[..., Any], *arguments: Any, file: Path | None = None) -> Job:
    """Run ``function(*arguments)`` on the worker thread after every job submitted before.

    Waits while :data:`MAX_PENDING_JOBS` jobs are pending (except on the worker thread itself,
    where a finaliser may run).

    Parameters
    ----------
    file : pathlib.Path, optional
        The file this job finishes: :func:`wait_for_file` waits for it.
    """
    return _worker.submit(function, arguments, file)


def wait_for_file(file: str | os.PathLike[str]) -> None:
    """Wait until no job of this process is finishing ``file`` (returns at once if none is)."""
    job = _worker.job_for(Path(file))
    if job is not None:
        job.wait()


def drain() -> None:
    """Wait until every job submitted so far has run."""
    _worker.drain()


def on_worker_thread() -> bool:
    """Whether the caller is the worker thread (which must not wait for later jobs)."""
    return threading.current_thread() is _worker._thread


def unreported_failures() -> list[Job]:
    """Jobs that failed to finish their file and whose error nobody has raised (``reported``)."""
    return _worker.unreported_failures()
