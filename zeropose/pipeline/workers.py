"""Worker processes for the per-candidate pose searches of a frame (and the embedding of its
proposal crops when the visual backend is process-safe, :mod:`zeropose.pipeline.embed_task`).

Registration is many small numpy steps and numba kernels, all holding the GIL (before the
kernels, two threads ran it 0.55-0.81x as fast as one), so candidates are searched in parallel
in worker *processes*. Workers are started with the ``spawn`` method (safe in a multi-threaded
server: nothing is forked), load the compiled kernels from numba's disk cache at start and are
kept warm; each task carries its own data (about 2 MB per candidate: 56 MB pickled for the 27
searches of a 3-object YCB-V frame, ~30 ms to dump, as long again to load), and the result is
the same bits as in-process (:func:`zeropose.pipeline.search.search_pose` is pure).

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
from concurrent.futures import ProcessPoolExecutor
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
    import zeropose.pipeline.embed_task  # noqa: F401  (the imports a task needs, done once per worker)
    import zeropose.pipeline.search  # noqa: F401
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

    def imap(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        """``fn(x)`` for each item, in order, each as soon as it is done (all are submitted at
        once, so the caller can work on the first results while the workers go on)."""
        items = list(items)
        if not items:
            return
        ex = self._get()
        futures = [ex.submit(fn, x) for x in items]
        try:
            for i, fut in enumerate(futures):
                try:
                    out = fut.result()
                except BrokenProcessPool as exc:
                    log.warning("a worker process died (%s); finishing this call in-process and restarting the pool", exc)
                    self._discard(ex)
                    for x in items[i:]:
                        yield fn(x)
                    return
                yield out
        finally:
            for fut in futures:  # the caller stopped early: drop what has not started
                fut.cancel()

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        """``[fn(x) for x in items]``, computed by the workers."""
        return list(self.imap(fn, items))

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
