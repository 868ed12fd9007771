"""Worker processes for the per-candidate poses of a frame (search and verification,
:mod:`zeropose.pipeline.candidate`) and the embedding of its proposal crops when the visual
backend is process-safe (:mod:`zeropose.pipeline.embed_task`).

Registration is many small numpy steps and numba kernels, all holding the GIL (before the
kernels, two threads ran it 0.55-0.81x as fast as one), so candidates are worked on in parallel
in worker *processes*. Workers are started with the ``spawn`` method (safe in a multi-threaded
server: nothing is forked), load the compiled kernels from numba's disk cache at start and are
kept warm; each task carries its own data (about 2 MB per candidate, its template clouds; the
frame goes once per frame through shared memory, :mod:`zeropose.pipeline.shared_frame`), and
the result is the same bits as in-process (the task functions are pure).

As with any ``spawn`` pool, a script that makes one must guard its entry point with
``if __name__ == "__main__":``. A worker that dies (killed, out of memory) does not fail the
frame: that call is finished in-process and the pool is rebuilt for the next one. Workers
leave by themselves when the process that started them dies, even by SIGKILL.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterator, Sequence

log = logging.getLogger("zeropose.workers")


def _exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Worker initializer: leave as soon as the process that started us is gone (a parent killed
    with SIGKILL cannot stop its workers; without this they would linger, blocked, holding memory)."""
    import time

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(0)

    threading.Thread(target=watch, name="zeropose-parent-watch", daemon=True).start()


def _warm(_: int) -> bool:
    import zeropose.pipeline.candidate  # noqa: F401  (the imports a task needs, done once per worker)
    import zeropose.pipeline.embed_task  # noqa: F401
    import zeropose.visual.handcrafted  # noqa: F401
    from zeropose.registration import warm_kernels

    warm_kernels()  # the compiled registration kernels, loaded from numba's disk cache
    return True


class WorkerPool:
    """``processes`` warm worker processes. Thread-safe; share one among estimators.

    ``map(fn, items)`` returns ``[fn(x) for x in items]`` in order, ``imap`` yields them as they
    come (``fn`` must be a module-level function). ``close()`` stops the workers (also on
    ``with`` exit).
    """

    def __init__(self, processes: int) -> None:
        if int(processes) < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        self.processes = int(processes)
        self._lock = threading.Lock()
        self._executor: ProcessPoolExecutor | None = None
        self._closed = False

    def _get(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise RuntimeError("the worker pool is closed")
            if self._executor is None:
                self._executor = ProcessPoolExecutor(self.processes, mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=_exit_with_parent, initargs=(os.getpid(),))
            return self._executor

    def start(self) -> None:
        """Start every worker and import the pipeline in it (a few seconds, once)."""
        ex = self._get()
        list(ex.map(_warm, range(self.processes)))

    def pids(self) -> tuple[int, ...]:
        """Process ids of the running workers (empty before the first use or after close)."""
        with self._lock:
            ex = self._executor
        procs = getattr(ex, "_processes", None) or {}
        return tuple(sorted(int(pid) for pid in procs))

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any], *, ahead: int | None = None,
             keep: Callable[[int], bool] | None = None) -> "TaskStream":
        """``fn(x)`` for each item, in order, each as soon as it is done (a :class:`TaskStream`).

        ``ahead``: how many items, besides the one the caller waits for, are in the workers at a
        time (None: all are sent at once). ``keep(i)``: whether item i is still wanted, asked
        when it would be sent and again when its turn comes; an item not wanted is neither
        computed nor waited for and yields None. Once False for an item, ``keep`` must stay
        False for it (the caller's skip rule only grows), so a bounded ``ahead`` spares the items
        the caller would drop.
        """
        return TaskStream(self, fn, items, ahead, keep)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[fn(x) for x in items]``, computed by the workers."""
        return list(self.imap(fn, items))

    def run(self, fn: Callable[[Any], Any], item: Any) -> Any:
        """``fn(item)``, computed by a worker (in this process if the worker dies)."""
        return self.map(fn, [item])[0]

    def _broken(self, ex: ProcessPoolExecutor, exc: BaseException) -> None:
        log.warning("a worker process died (%s); finishing this call in-process and restarting the pool", exc)
        self._discard(ex)

    def _discard(self, ex: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._executor is ex:
                self._executor = None
        ex.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            ex, self._executor = self._executor, None
        if ex is not None:
            ex.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TaskStream:
    """The results of ``fn`` over items, in order, from a :class:`WorkerPool` (see
    :meth:`WorkerPool.imap`). Iterate it; ``run(fn2, x)`` computes one more task while the
    stream keeps its window of items in the workers (so they do not idle while the caller waits
    on it); ``close()`` (also on leaving an iteration early) drops what has not started.
    Single-threaded: use it from the thread that made it. When a worker dies, the stream's
    remaining items (and ``run``) are computed in this process.
    """

    def __init__(self, pool: WorkerPool, fn: Callable[[Any], Any], items: Sequence[Any], ahead: int | None,
                 keep: Callable[[int], bool] | None) -> None:
        if ahead is not None and int(ahead) < 0:
            raise ValueError(f"ahead must be >= 0 or None, got {ahead}")
        self._pool, self._fn, self._items = pool, fn, list(items)
        n = len(self._items)
        self._window = n if ahead is None else int(ahead)
        self._keep = keep if keep is not None else (lambda i: True)
        self._futures: list[Future | None] = [None] * n
        self._sent = 0  # items up to here were sent (or passed over as not wanted)
        self._next = 0  # the item the caller gets next
        self._ex: ProcessPoolExecutor | None = pool._get() if n else None
        self._closed = False

    def __iter__(self) -> "TaskStream":
        return self

    def _in_flight(self) -> list[Future]:
        return [f for f in self._futures[self._next:self._sent] if f is not None and not f.done()]

    def _top_up(self) -> None:
        """Send the next wanted items while fewer than ``ahead`` + 1 are in the workers."""
        if self._ex is None:
            return
        busy = len(self._in_flight())
        while self._sent < len(self._items) and busy <= self._window:
            i = self._sent
            if self._keep(i):
                self._futures[i] = self._ex.submit(self._fn, self._items[i])
                busy += 1
            self._sent += 1

    def _wait(self, fut: Future) -> None:
        """Until ``fut`` is done, keeping the window full as the others finish."""
        while not fut.done():
            self._top_up()
            wait([fut] + self._in_flight(), return_when=FIRST_COMPLETED)

    def _fall_back(self, exc: BaseException) -> None:
        if self._ex is not None:
            self._pool._broken(self._ex, exc)
            self._ex = None
            for f in self._futures:
                if f is not None:
                    f.cancel()

    def __next__(self) -> Any:
        if self._closed or self._next >= len(self._items):
            raise StopIteration
        i = self._next
        try:
            if self._ex is not None:
                self._top_up()
                if self._keep(i):
                    fut = self._futures[i]
                    if fut is None:  # passed over when sent, wanted now: not per keep's contract
                        fut = self._futures[i] = self._ex.submit(self._fn, self._items[i])
                    self._wait(fut)
                    out = fut.result()
                    self._next += 1
                    return out
        except BrokenProcessPool as exc:
            self._fall_back(exc)
        self._next += 1
        if not self._keep(i):
            f = self._futures[i]
            if f is not None:
                f.cancel()
            return None
        return self._fn(self._items[i])  # the pool broke: in this process

    def run(self, fn: Callable[[Any], Any], item: Any) -> Any:
        """``fn(item)`` in a worker, the stream's window kept full meanwhile."""
        if self._ex is not None:
            try:
                fut = self._ex.submit(fn, item)
                self._wait(fut)
                return fut.result()
            except BrokenProcessPool as exc:
                self._fall_back(exc)
        return fn(item)

    def close(self) -> None:
        self._closed = True
        for f in getattr(self, "_futures", ()):  # the caller stopped early: drop what has not started
            if f is not None:
                f.cancel()

    def __del__(self) -> None:
        self.close()
