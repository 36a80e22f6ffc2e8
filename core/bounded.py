"""Run a call with a time bound, in a child process that is killed when it is late.

OpenCV's detectors cannot be interrupted from Python (a signal handler runs only when the C call
returns), so a bound on their time is a child process. Two kinds of child, chosen per call:

- a **forked child**, when forking is safe: this process runs no other Python thread and holds
  no open video capture (:func:`capture_open`). A fork copies only the calling thread; a lock
  that another *running* thread holds at that moment (the allocator's, a decoder's) stays locked
  for ever in the child (POSIX allows only async-signal-safe calls there [1]_; Python 3.12 warns
  of it [2]_), which then hangs until it is killed: a time-out that depends on timing.
  That is what a threaded Dask worker (``threads_per_worker > 1``) or FFmpeg's decoding threads
  behind an open ``cv2.VideoCapture`` did to ChArUco detection (7 of 45 frames lost, 11x
  slower, views differing between runs);
- otherwise a **helper process**: a fresh interpreter (``subprocess``, i.e. fork + exec, which is
  safe in threaded processes) that imports what the call needs and runs calls sent over a pipe.
  One helper per thread is started on the first such call and reused; a late call kills it and
  the next call starts another. The function must then be picklable (a module-level function).

Both give the same result (the same code on the same data); only the time bound differs in cost:
a fork of a process holding a 24-MP image costs ~0.1 s of copy-on-write faults, a helper call
the pickling of its arguments (a 24-MP grey image: ~20 ms) after a one-off start of ~0.5 s.

References
----------
.. [1] POSIX ``fork()``: "the child process may only execute async-signal-safe operations" when
   the parent is multi-threaded (IEEE Std 1003.1-2017, fork, RATIONALE).
.. [2] Python documentation, ``os.fork``: DeprecationWarning for forking a multi-threaded
   process (Python 3.12).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["TimeLimitError", "call_with_time_limit", "capture_open", "fork_is_safe"]


class TimeLimitError(Exception):
    """The bounded call did not finish in time (its child was killed)."""


_captures = 0
_captures_lock = threading.Lock()


@contextlib.contextmanager
def capture_open() -> Iterator[None]:
    """Mark a block that holds a video capture open: calls bounded inside it never fork."""
    global _captures
    with _captures_lock:
        _captures += 1
    try:
        yield
    finally:
        with _captures_lock:
            _captures -= 1


def fork_is_safe() -> bool:
    """True when a fork cannot copy a lock held by another running thread (see the module doc)."""
    return hasattr(os, "fork") and sys.platform != "win32" and threading.active_count() == 1 and _captures == 0


def call_with_time_limit(fn: Callable[..., Any], seconds: float | None, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` in a child process; :class:`TimeLimitError` when it is late.

    ``seconds=None`` calls it here, without a bound (so does Windows, which has neither ``fork``
    nor inheritable pipes for the helper). The child's exception is raised again here with its
    type and message (or as a ``RuntimeError`` naming them, if it does not pickle).
    """
    if seconds is None or sys.platform == "win32":  # no fork, no fd passing: unbounded, as before
        return fn(*args, **kwargs)
    if fork_is_safe():
        return _forked(fn, seconds, args, kwargs)
    try:
        payload = pickle.dumps((fn, args, kwargs))
    except (pickle.PicklingError, AttributeError, TypeError):  # a closure: only a fork can run it
        return _forked(fn, seconds, args, kwargs)
    return _helper().call(payload, seconds)


def _pickled_outcome(fn: Callable[..., Any], args: Any, kwargs: Any) -> bytes:
    try:
        return pickle.dumps((True, fn(*args, **kwargs)))
    except BaseException as exc:  # every outcome goes back to the caller
        try:  # the exception itself, so the caller sees the same type and message
            data = pickle.dumps((False, exc))
            pickle.loads(data)
            return data
        except Exception:
            return pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


def _outcome(data: bytes) -> Any:
    if not data:
        raise RuntimeError("the bounded child process died without a result")
    ok, value = pickle.loads(data)
    if not ok:
        raise value
    return value


def _read_until(fd: int, deadline: float, n: int | None) -> bytes | None:
    """``n`` bytes (or everything to EOF when ``n`` is None) from ``fd``; ``None`` when late."""
    chunks: list[bytes] = []
    got = 0
    while n is None or got < n:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            continue
        b = os.read(fd, (1 << 20) if n is None else min(1 << 20, n - got))
        if not b:
            break
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def _forked(fn: Callable[..., Any], seconds: float, args: Any, kwargs: Any) -> Any:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        code = 0
        try:
            data = _pickled_outcome(fn, args, kwargs)
            with os.fdopen(w, "wb") as fh:
                fh.write(data)
        except BaseException:
            code = 1
        os._exit(code)
    os.close(w)
    try:
        got = _read_until(r, time.monotonic() + seconds, None)
        if got is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, 9)
            raise TimeLimitError(f"no result within {seconds:g} s")
    finally:
        os.close(r)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
    return _outcome(got)


# ------------------------------------------------------------------------------------------------
# helper processes (threaded processes, open captures)

_HEADER = struct.Struct("<Q")
#: How long a helper may take to start (import numpy and OpenCV) before the call is refused.
START_TIMEOUT_S = 120.0


class _Helper:
    """One helper interpreter and its two pipes."""

    def __init__(self) -> None:
        self.owner = os.getpid()  # a forked child inherits this object: it must not use the pipes
        to_child_r, self.to_child = os.pipe()
        self.from_child, from_child_w = os.pipe()
        code = "import sys; from camoptics.core.bounded import _serve; _serve(int(sys.argv[1]), int(sys.argv[2]))"
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code, str(to_child_r), str(from_child_w)],
            pass_fds=(to_child_r, from_child_w),
            stdin=subprocess.DEVNULL,
            stdout=sys.stderr.fileno() if _has_fileno(sys.stderr) else subprocess.DEVNULL,
            close_fds=True,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        ready = _read_until(self.from_child, time.monotonic() + START_TIMEOUT_S, 1)
        if ready != b"\x01":
            self.close()
            raise RuntimeError("the time-bound helper process did not start")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def call(self, payload: bytes, seconds: float) -> Any:
        """Run the pickled ``(fn, args, kwargs)`` in the helper; kill it when late."""
        try:
            os.write(self.to_child, _HEADER.pack(len(payload)))
            view = memoryview(payload)
            while view:
                view = view[os.write(self.to_child, view) :]
        except BrokenPipeError:
            self.close()
            raise RuntimeError("the time-bound helper process died") from None
        deadline = time.monotonic() + seconds
        head = _read_until(self.from_child, deadline, _HEADER.size)
        body = None if head is None or len(head) < _HEADER.size else _read_until(
            self.from_child, deadline, _HEADER.unpack(head)[0]
        )
        if head is None or body is None:
            self.close()
            raise TimeLimitError(f"no result within {seconds:g} s")
        if len(head) < _HEADER.size:
            self.close()
            raise RuntimeError("the bounded helper process died without a result")
        return _outcome(body)

    def close(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.proc.kill()
        with contextlib.suppress(Exception):
            self.proc.wait(timeout=5)
        self.forget()

    def forget(self) -> None:
        """Close this process's ends of the pipes and drop the helper from this thread."""
        for fd in (self.to_child, self.from_child):
            with contextlib.suppress(OSError):
                os.close(fd)
        if getattr(_local, "helper", None) is self:
            del _local.helper


def _has_fileno(stream: Any) -> bool:
    try:
        stream.fileno()
    except (AttributeError, OSError, ValueError):
        return False
    return True


_local = threading.local()


def _helper() -> _Helper:
    h = getattr(_local, "helper", None)
    if h is not None and h.owner != os.getpid():
        h.forget()  # inherited through a fork: the parent's helper
        h = None
    if h is None or not h.alive():
        h = _Helper()
        _local.helper = h
    return h


def _serve(read_fd: int, write_fd: int) -> None:  # pragma: no cover - runs in the helper process
    """The helper's loop: read (fn, args, kwargs), write the pickled outcome, until EOF."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    os.write(write_fd, b"\x01")
    with os.fdopen(read_fd, "rb", buffering=0) as rf:
        while True:
            head = _read_exact(rf, _HEADER.size)
            if head is None:
                return
            body = _read_exact(rf, _HEADER.unpack(head)[0])
            if body is None:
                return
            try:
                fn, args, kwargs = pickle.loads(body)
                out = _pickled_outcome(fn, args, kwargs)
            except BaseException as exc:  # an unpicklable call: say so
                out = pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}")))
            data = _HEADER.pack(len(out)) + out
            view = memoryview(data)
            while view:
                view = view[os.write(write_fd, view) :]


def _read_exact(fh: Any, n: int) -> bytes | None:
    chunks = []
    while n:
        b = fh.read(n)
        if not b:
            return None
        chunks.append(b)
        n -= len(b)
    return b"".join(chunks)
