"""Run one function over many inputs: processes, a progress bar, Dask, and no lost work.

Every batch command (corner detection over images, raw correction over files) goes through
:func:`run_batch`, so they all behave the same way:

- work is spread over ``workers`` processes, or over a Dask cluster when a scheduler address is
  given (``tcp://host:8786``; ``"local"`` starts a ``LocalCluster``);
- at most ``2 * workers`` items are in flight, so memory stays proportional to a few items, not
  to the batch;
- one failing item does not stop the batch: its error is kept and named at the end;
- results come back in input order.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from camoptics.core.limits import max_pixels

__all__ = [
    "BatchResult",
    "choose_workers",
    "default_workers",
    "failures_summary",
    "in_worker",
    "run_batch",
    "single_threaded_blas",
    "thread_pool",
    "threadpool_controller",
    "worker_mode",
]

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class BatchResult(Generic[R]):
    """The outcome of one item: its value, or the one-line error that stopped it."""

    item: Any
    value: R | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True when the item finished without error."""
        return self.error is None


def default_workers() -> int:
    """The number of processes to use by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _describe(exc: BaseException) -> str:
    """One line for a failed item: the message of an input error, the type and a bug label else."""
    from camoptics.core.errors import describe

    return describe(exc)


_IN_WORKER = False


_THREAD_POOLS: dict[tuple[str, int], ThreadPoolExecutor] = {}  # by (name, size), made on first use
if hasattr(os, "register_at_fork"):  # a forked child has the pools but not their threads
    os.register_at_fork(after_in_child=_THREAD_POOLS.clear)


def thread_pool(workers: int, name: str = "camoptics") -> ThreadPoolExecutor:
    """A persistent pool of ``workers`` threads for the GIL-free C kernels, one per ``name``.

    Starting threads costs ~0.5 ms a call, as much as a kernel's block of work, so the pool
    lives for the process; a forked child (which has the pools but not their threads) starts
    new ones.

    Parameters
    ----------
    workers : int
        Number of threads.
    name : str
        The kernel's name; also the threads' name prefix.

    Returns
    -------
    concurrent.futures.ThreadPoolExecutor
        The same pool for the same ``(name, workers)``.
    """
    key = (name, int(workers))
    if key not in _THREAD_POOLS:
        _THREAD_POOLS[key] = ThreadPoolExecutor(max_workers=key[1], thread_name_prefix=name)
    return _THREAD_POOLS[key]


_CONTROLLER: list[Any] = []  # one threadpoolctl.ThreadpoolController, made on first use


def threadpool_controller() -> Any | None:
    """The process's :class:`threadpoolctl.ThreadpoolController`, made once; ``None`` without
    threadpoolctl.

    ``threadpool_limits`` parses the process's memory map at every call (1-3 ms, as much as the
    small solve it wraps); a controller found once costs ~10 us a limit. SciPy is imported first,
    so that its own OpenBLAS is loaded and seen beside NumPy's.

    Returns
    -------
    threadpoolctl.ThreadpoolController or None
    """
    if not _CONTROLLER:
        try:
            import scipy.linalg  # noqa: F401  (loads SciPy's OpenBLAS, which the limits must reach)
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - a dependency; without it only slower
            return None
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


def single_threaded_blas() -> contextlib.AbstractContextManager[Any]:
    """One BLAS thread inside the block (every BLAS library the process loaded).

    The dense factorisations of a calibration, a rig solve or a response curve are small (a few
    hundred unknowns), and OpenBLAS's threads spinning on a loaded machine made them 10-100x
    slower than one thread (measured: a 180-parameter Cholesky 42 ms with threads on a busy
    2-core machine, under 1 ms without; lsmr's small dot products in a 40-frame rig 58 s against
    2.4 s).

    Returns
    -------
    contextlib.AbstractContextManager
        The limit (threadpoolctl's), restored on exit; a no-op without threadpoolctl.
    """
    controller = threadpool_controller()
    if controller is None:  # pragma: no cover
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


def in_worker() -> bool:
    """True inside a worker process (or Dask task) of :func:`run_batch`.

    Work that could use threads (tile decoding, say) uses one thread there: the batch already
    keeps every CPU busy with processes.
    """
    return _IN_WORKER


@contextlib.contextmanager
def worker_mode() -> Iterator[None]:
    """Run the enclosed code as a batch worker would: :func:`in_worker` is true inside.

    For measuring or testing a single process the way :func:`run_batch` runs its workers (one
    tile-decoding thread, say); the previous state is restored on exit.
    """
    global _IN_WORKER
    before = _IN_WORKER
    _IN_WORKER = True
    try:
        yield
    finally:
        _IN_WORKER = before


def _call(func: Callable[[T], R], item: T) -> tuple[R | None, str | None]:
    try:
        return func(item), None
    except Exception as exc:  # the batch keeps going; the error is reported by name
        return None, _describe(exc)


def _die_with_parent() -> None:
    """Worker initializer: end this process when the process that started the pool is gone.

    A killed CLI (``kill -9``) cannot shut its pool down, and a forked worker would otherwise go
    on writing for as long as its queue lasts. Linux delivers SIGKILL on the parent's death
    (``prctl(PR_SET_PDEATHSIG)``; the pool starts its workers from the thread that submits, the
    main thread of a CLI run); elsewhere a daemon thread polls the parent's id.
    """
    import signal
    import threading
    import time

    parent = os.getppid()
    armed = False
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    if armed:
        # no watching thread then: a worker without threads may fork its time-bounded searches
        # (camoptics.core.bounded.fork_is_safe)
        return

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="camoptics-parent-watch", daemon=True).start()


def _call_in_worker(func: Callable[[T], R], item: T, max_pixels: int | None = None) -> tuple[R | None, str | None]:
    """Run one item as a worker: :func:`in_worker` true, and the caller's pixel limit in force
    (a Dask worker is another process that has not seen ``--max-pixels``)."""
    from camoptics.core.limits import pixel_limit

    with worker_mode(), pixel_limit(max_pixels):
        return _call(func, item)


def run_batch(
    func: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    description: str = "working",
    label: Callable[[T], str] = str,
    memory_per_item: float | None = None,
) -> list[BatchResult[R]]:
    """Apply ``func`` to every item and return the results in input order.

    Parameters
    ----------
    func : callable
        A picklable (module-level) function of one item. Exceptions it raises are caught and
        reported per item.
    items : iterable
        The inputs (file paths, usually).
    workers : int, optional
        Processes to use; ``1`` runs in this process (no pickling); default: all CPUs, fewer
        when ``memory_per_item`` says that many would not fit in the free memory.
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:8786``), or ``"local"`` for a
        ``dask.distributed.LocalCluster`` with ``workers`` workers. Needs the ``dask`` extra.
    progress : bool
        Show a progress bar on stderr.
    description : str
        What the progress bar says.
    label : callable
        How an item is named in progress and errors.
    memory_per_item : float, optional
        Peak memory of one item, bytes (the caller's estimate, from the largest input's header).
        The default number of workers is then also bounded by the free memory
        (:func:`camoptics.core.limits.workers_for_memory`); an explicit ``workers`` that would
        not fit is kept, with a warning on stderr.

    Returns
    -------
    list of BatchResult
        One per item, in input order.
    """
    todo: Sequence[T] = list(items)
    n_workers = choose_workers(workers, memory_per_item, len(todo))
    results: list[BatchResult[R] | None] = [None] * len(todo)

    with _Progress(len(todo), description, enabled=progress) as bar:

        def done(i: int, value: R | None, error: str | None) -> None:
            results[i] = BatchResult(item=todo[i], value=value, error=error)
            bar.advance(label(todo[i]))

        if scheduler:
            _run_dask(func, todo, scheduler, n_workers, done)
        elif n_workers == 1 or len(todo) <= 1:
            for i, item in enumerate(todo):
                done(i, *_call(func, item))
        else:
            _run_processes(func, todo, n_workers, done)
    return [r for r in results if r is not None]


def choose_workers(workers: int | None, memory_per_item: float | None = None, n_items: int | None = None) -> int:
    """The number of processes of a batch: ``workers``, or CPUs and free memory permitting.

    Raises
    ------
    ValueError
        ``workers`` is not a positive whole number.
    """
    from camoptics.core.limits import available_memory, workers_for_memory

    if workers is not None:
        if isinstance(workers, bool) or int(workers) != workers or workers < 1:
            raise ValueError(f"--workers: expected a positive whole number of processes, got {workers}")
        n = int(workers)
        free = available_memory() if memory_per_item else None
        if free is not None and memory_per_item and n > 1 and n * memory_per_item > free:
            print(
                f"camoptics: warning: {n} workers need about {n * memory_per_item / 2**30:.1f} GiB, "
                f"{free / 2**30:.1f} GiB are free",
                file=sys.stderr,
            )
        return n
    n = workers_for_memory(default_workers(), memory_per_item)
    return n if n_items is None else max(1, min(n, max(n_items, 1)))


def _run_processes(
    func: Callable[[T], R],
    todo: Sequence[T],
    n_workers: int,
    done: Callable[[int, R | None, str | None], None],
) -> None:
    import multiprocessing as mp

    # "spawn" would re-import heavy modules per worker; fork is safe here because workers only
    # run pure functions on their own inputs. Python 3.14 changes the default, so be explicit.
    method = "fork" if sys.platform.startswith("linux") else None
    ctx = mp.get_context(method)
    with ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx, initializer=_die_with_parent) as pool:
        pending: dict[Future[tuple[R | None, str | None]], int] = {}
        it = iter(enumerate(todo))
        limit = 2 * n_workers
        while True:
            while len(pending) < limit:
                nxt = next(it, None)
                if nxt is None:
                    break
                pending[pool.submit(_call_in_worker, func, nxt[1], max_pixels())] = nxt[0]
            if not pending:
                break
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                i = pending.pop(fut)
                try:
                    done(i, *fut.result())
                except Exception as exc:  # a worker died (e.g. killed by the OOM killer)
                    done(i, None, f"its worker process died ({type(exc).__name__}; out of memory?)")


def _run_dask(
    func: Callable[[T], R],
    todo: Sequence[T],
    scheduler: str,
    n_workers: int,
    done: Callable[[int, R | None, str | None], None],
) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ValueError(
            "a Dask scheduler was given but dask.distributed is not installed; "
            "install the extra: pip install 'camoptics[dask]'"
        ) from None
    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = {}
        for i, item in enumerate(todo):
            futures[client.submit(_call_in_worker, func, item, max_pixels(), pure=False)] = i
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                done(i, *fut.result())
            except Exception as exc:
                done(i, None, _describe(exc))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def failures_summary(results: Iterable[BatchResult[Any]], label: Callable[[Any], str] = str) -> str | None:
    """One line naming the failed items and why, or ``None`` when all succeeded."""
    bad = [r for r in results if not r.ok]
    if not bad:
        return None
    names = "; ".join(f"{label(r.item)} ({r.error})" for r in bad[:10])
    more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
    return f"{len(bad)} input(s) failed: {names}{more}"


class _Progress:
    """A rich progress bar on stderr that does nothing when disabled or not on a terminal."""

    def __init__(self, total: int, description: str, *, enabled: bool) -> None:
        self.total = total
        self.description = description
        self.enabled = enabled and total > 1
        self._progress: Any = None
        self._task: Any = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            console = Console(stderr=True)
            if not console.is_terminal:
                self.enabled = False
                return self
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[item]}"),
                console=console,
                transient=True,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.description, total=self.total, item="")
        return self

    def advance(self, item: str) -> None:
        if self._progress is not None:
            self._progress.update(self._task, advance=1, item=os.path.basename(item))

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
