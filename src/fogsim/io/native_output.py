"""What native decoders print: caught, so a bad file still gives one line.

libjpeg (inside OpenCV) prints ``Corrupt JPEG data: ...`` on the process's stderr, and OpenEXR
prints ``Warning: Exception raised reading pixel data ...`` on its stdout and its own errors on
stderr, straight to the file descriptors, past Python's ``sys.stdout``/``sys.stderr``. A corrupt
file then gave two or three lines, one of them on stdout (where ``--json`` output goes). Readers
run such calls inside :func:`native_output`, which points descriptors 1 and 2 at a temporary file
for the call (and ``sys.stdout``/``sys.stderr`` at a buffer: bindings can print through Python)
and hands back what was printed, and report it themselves: in the one-line error when
the read fails, as a one-line :class:`DecoderWarning` naming the file when it succeeds.

The descriptors are process-wide: a lock keeps two captures apart, so captured decodes (JPEG,
TIFF, PNG and the other formats whose decoders print, EXR) run one at a time across the threads of a process; decode in parallel with processes, as fogsim's
dataset engine does. Output of another thread during the call (a short decode) lands in the
capture and is reported with it, not lost.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import io
import os
import sys
import tempfile
import threading
from collections.abc import Iterator

_LOCK = threading.RLock()  # re-entrant: a capture inside a capture nests
_MAX_CHARS = 300


class DecoderWarning(UserWarning):
    """A native decoder reported damage in a file it still decoded (once per read)."""


class NativeOutput:
    """Text the native code printed during a :func:`native_output` block (set on exit)."""

    def __init__(self) -> None:
        self.text = ""

    def line(self) -> str:
        """The text as one line (whitespace runs joined, at most 300 characters)."""
        s = " ".join(self.text.split())
        return s if len(s) <= _MAX_CHARS else s[:_MAX_CHARS - 3] + "..."


@functools.lru_cache(maxsize=1)
def _c_fflush():
    try:
        return ctypes.CDLL(None).fflush
    except (OSError, AttributeError):  # pragma: no cover - no libc symbol table (Windows)
        return None


def _flush_c_stdio() -> None:
    """Flush C stdio's buffers (and C++ iostreams synced with it) into the descriptors."""
    fflush = _c_fflush()
    if fflush is not None:
        fflush(None)


@contextlib.contextmanager
def native_output() -> Iterator[NativeOutput]:
    """Point file descriptors 1 and 2 at a temporary file, and ``sys.stdout``/``sys.stderr`` at a
    buffer, for the block; ``.text`` holds what was printed there once the block ends. Without usable descriptors 1 and 2 (a closed stream),
    nothing is captured and the block runs as is."""
    out = NativeOutput()
    with _LOCK:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        saved: list[int] = []
        try:
            for fd in (1, 2):
                saved.append(os.dup(fd))
        except OSError:
            for fd in saved:
                os.close(fd)
            yield out
            return
        tmp = tempfile.TemporaryFile()
        try:
            _flush_c_stdio()
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            said = io.StringIO()  # bindings may print through Python's sys.stdout (pybind11)
            try:
                with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
                    yield out
            finally:
                _flush_c_stdio()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                tmp.seek(0)
                out.text = tmp.read().decode("utf-8", "replace") + said.getvalue()
        finally:
            os.close(saved[0])
            os.close(saved[1])
            tmp.close()
