"""A file that another library's writer fills through a pipe, so that its write errors are ours.

Rerun's file sink writes on its own thread and handles a failed write badly (rerun-sdk 0.41): it
logs the error to stderr, drops the file, and the next flush may wait forever. Given the path of
a pipe instead (``/dev/fd/N``), it never sees an error: a thread here copies what comes out of
the pipe into the real file, keeps the first ``OSError`` (a full disk, an I/O error, ...) for the
caller and from then on reads and drops the rest, so the writer always runs to its end.

Only where a pipe can be opened by path (``/dev/fd``, as on Linux: see :data:`SUPPORTED`).
"""

from __future__ import annotations

import array
import errno
import os
import select
import threading
from typing import IO

try:
    import fcntl
    import termios
except ImportError:  # Windows
    fcntl = termios = None  # type: ignore[assignment]

#: Whether this platform has pipes that can be opened by path.
SUPPORTED = fcntl is not None and hasattr(select, "poll") and os.path.isdir("/dev/fd")

#: Bytes read from the pipe at once, and the pipe's capacity where it can be set (Linux).
_READ_SIZE = 1 << 20

_thread_state = threading.local()


def in_copying_thread() -> bool:
    """Whether this is the thread of a :class:`PipedFile` (where waiting for one may never end:
    a garbage collection that runs here must not finish a file)."""
    return getattr(_thread_state, "copying", False)


class PipedFile:
    """Copies everything written into a pipe to ``stream``, on a thread of its own.

    Parameters
    ----------
    stream : binary file object
        The real file, opened for writing; closed by :meth:`close`.
    name : str
        Name of the copying thread.

    Attributes
    ----------
    error : OSError or None
        The first error of a write to (or the close of) ``stream``; nothing more is written
        to it after one.
    """

    def __init__(self, stream: IO[bytes], name: str = "piped-file") -> None:
        self.error: OSError | None = None
        self._stream: IO[bytes] | None = stream
        self._read_end, self._write_end = os.pipe()
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            try:
                fcntl.fcntl(self._write_end, fcntl.F_SETPIPE_SZ, _READ_SIZE)
            except OSError:  # above the system's limit: keep the default size
                pass
        os.set_blocking(self._read_end, False)
        self._condition = threading.Condition()
        self._ended = False  # the read end is at its end of file, or closed
        self._thread = threading.Thread(target=self._copy, name=name, daemon=True)
        self._thread.start()

    @property
    def writer_path(self) -> str:
        """The path the writer opens: the pipe's write end."""
        return f"/dev/fd/{self._write_end}"

    def writer_opened(self) -> None:
        """Drop this object's own write end once the writer has opened the pipe itself.

        The writer closing its end is then the end of the file.
        """
        if self._write_end >= 0:
            os.close(self._write_end)
            self._write_end = -1

    def drain(self) -> None:
        """Block until every byte written into the pipe so far is in the file (or dropped)."""
        with self._condition:
            while not self._ended and self._unread() > 0:
                self._condition.wait()

    def close(self) -> None:
        """Drain, then close the file. Call after the writer has written its last byte.

        The copying thread ends when the writer closes its end of the pipe; until then (a
        forked child may hold a copy of it) it drops whatever it reads.
        """
        self.writer_opened()
        self.drain()
        with self._condition:
            stream, self._stream = self._stream, None
            if stream is not None:
                try:
                    stream.close()
                except OSError as error:
                    self.error = self.error or error

    def _unread(self) -> int:
        count = array.array("i", [0])
        fcntl.ioctl(self._read_end, termios.FIONREAD, count)
        return count[0]

    def _copy(self) -> None:
        _thread_state.copying = True
        read_end = self._read_end
        poller = select.poll()  # not select(): descriptors may be numbered past FD_SETSIZE
        poller.register(read_end, select.POLLIN)
        try:
            while True:
                poller.poll()  # without the lock: drain() may wait meanwhile
                with self._condition:
                    # Read and write under the lock: drain() sees an empty pipe only once what
                    # was read from it is in the file.
                    try:
                        data = os.read(read_end, _READ_SIZE)
                    except BlockingIOError:
                        continue
                    if not data:
                        break
                    self._write(data)
                    self._condition.notify_all()
        finally:
            with self._condition:
                self._ended = True
                os.close(read_end)
                self._condition.notify_all()

    def _write(self, data: bytes) -> None:
        stream = self._stream
        if stream is None or self.error is not None:
            return
        view = memoryview(data)
        try:
            while view:
                written = stream.write(view)
                if written == 0:
                    raise OSError(errno.EIO, "the file took no bytes")
                view = view[len(view) if written is None else written :]
        except OSError as error:
            self.error = error
