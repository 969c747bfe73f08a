"""The bounded tile queue of the explorer: worker threads per device, shared jobs, cancellation
when no request waits any more, and an in-memory LRU cache of finished results.

A request awaits :meth:`TileScheduler.run` with a key (what it computes) and a
function ``fn(device, cancel) -> result``.  Requests with the same key share one job.
A job waits in a priority queue (lower first: the page's coarse pass before its full
pass) and runs on the first free worker.  When every request waiting for a job has
gone (the browser aborted the fetch because the tile left the screen; aiohttp then
cancels the handler), the job's ``cancel`` event is set: a queued job is dropped
without running, a running one stops after its current launch
(:class:`~dpwarp.explore.compute.TileCancelled`).  At most ``max_queue`` jobs wait or
run at once; beyond that a request is refused (:class:`Busy`) instead of queued.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import os
import queue
import threading
from typing import Any, Callable, Hashable


class Busy(Exception):
    """The queue is full; the request was not queued."""


class LRUCache:
    """Results by key, least recently used dropped first beyond ``max_bytes`` (each value's
    ``nbytes`` attribute, or 1 KiB for values without one).  Thread-safe."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self._d: collections.OrderedDict[Hashable, tuple[Any, int]] = collections.OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            item = self._d.get(key)
            if item is None:
                return None
            self._d.move_to_end(key)
            return item[0]

    def put(self, key, value) -> None:
        size = int(getattr(value, "nbytes", 1024))
        with self._lock:
            old = self._d.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            self._d[key] = (value, size)
            self._bytes += size
            while self._bytes > self.max_bytes and len(self._d) > 1:
                _, (_, s) = self._d.popitem(last=False)
                self._bytes -= s

    def __len__(self) -> int:
        return len(self._d)

    @property
    def nbytes(self) -> int:
        return self._bytes


class _Job:
    __slots__ = ("key", "fn", "cache", "cancel", "waiters", "done")

    def __init__(self, key, fn, cache: bool):
        self.key = key
        self.fn = fn
        self.cache = cache
        self.cancel = threading.Event()
        self.waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Future]] = []
        self.done = False


def default_workers(device: str) -> int:
    """Worker threads of a device: one per core on the CPU (Warp's CPU launches are
    single-threaded and release the GIL); one per GPU, as the engine uses (launches of
    one device share its stream, so a second thread would mostly wait)."""
    return max(1, os.cpu_count() or 1) if device == "cpu" else 1


class TileScheduler:
    """Worker threads over ``devices`` (``workers`` each, or :func:`default_workers`)."""

    def __init__(self, devices: list[str], max_queue: int, cache_bytes: int = 512 << 20,
                 workers: int | None = None):
        self.max_queue = max_queue
        self.cache = LRUCache(cache_bytes)
        self._q: queue.PriorityQueue = queue.PriorityQueue()
        self._seq = itertools.count()
        self._jobs: dict[Hashable, _Job] = {}
        self._lock = threading.Lock()
        self.counts = collections.Counter()  # computed, cancelled, dropped, failed, cache_hits, shared
        self.running = 0
        self._threads = [threading.Thread(target=self._work, args=(d,), name=f"explore-{d}-{k}", daemon=True)
                         for d in devices for k in range(workers or default_workers(d))]
        for t in self._threads:
            t.start()

    # ---- the asyncio side ----------------------------------------------------------

    async def run(self, key: Hashable, priority: float, fn: Callable[[str, threading.Event], Any],
                  cache: bool = True):
        """The result of ``fn`` for ``key`` (from the cache, a job already queued, or a new job)."""
        hit = self.cache.get(key)
        if hit is not None:
            self.counts["cache_hits"] += 1
            return hit
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        with self._lock:
            job = self._jobs.get(key)
            if job is None:
                if len(self._jobs) >= self.max_queue:
                    raise Busy(f"{len(self._jobs)} tiles are queued or running (--max-queue {self.max_queue})")
                job = _Job(key, fn, cache)
                self._jobs[key] = job
                self._q.put((priority, next(self._seq), job))
            else:
                self.counts["shared"] += 1
            job.waiters.append((loop, fut))
        try:
            return await fut
        except asyncio.CancelledError:
            with self._lock:
                job.waiters = [w for w in job.waiters if w[1] is not fut]
                if not job.waiters and not job.done:
                    job.cancel.set()
                    if self._jobs.get(key) is job:
                        del self._jobs[key]
            raise

    def pending(self) -> int:
        """Jobs queued or running."""
        with self._lock:
            return len(self._jobs)

    def close(self) -> None:
        """Cancel every job and stop the workers (waits for running launches to end)."""
        with self._lock:
            for job in self._jobs.values():
                job.cancel.set()
        for _ in self._threads:
            self._q.put((float("-inf"), next(self._seq), None))
        for t in self._threads:
            t.join(timeout=30)

    # ---- the worker side -------------------------------------------------------------

    def _work(self, device: str) -> None:
        while True:
            _, _, job = self._q.get()
            if job is None:
                return
            if job.cancel.is_set():
                self.counts["dropped"] += 1
                continue
            with self._lock:
                self.running += 1
            try:
                result, error = job.fn(device, job.cancel), None
            except BaseException as e:  # noqa: BLE001 - handed to the waiting requests
                result, error = None, e
            with self._lock:
                self.running -= 1
                job.done = True
                if self._jobs.get(job.key) is job:
                    del self._jobs[job.key]
                waiters, job.waiters = job.waiters, []
            if error is None:
                self.counts["computed"] += 1
                if job.cache:
                    self.cache.put(job.key, result)
            elif job.cancel.is_set():
                self.counts["cancelled"] += 1
            else:
                self.counts["failed"] += 1
            for loop, fut in waiters:
                loop.call_soon_threadsafe(_settle, fut, result, error)


def _settle(fut: asyncio.Future, result, error) -> None:
    if fut.done():
        return
    if error is None:
        fut.set_result(result)
    else:
        fut.set_exception(error)
