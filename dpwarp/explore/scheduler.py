"""The bounded tile queue of the explorer: worker threads per device, shared jobs, cancellation
when no request waits any more, an in-memory LRU cache of finished results, and the
memory-bounded store of the states of unfinished tiles (:class:`StateStore`).

A request awaits :meth:`TileScheduler.run` with a key (what it computes) and a
function ``fn(device, cancel) -> result``.  Requests with the same key share one job.
A job waits in a priority queue (lower first: the page's coarse pass before its full
pass) and runs on the first free worker.  When every request waiting for a job has
gone (the browser aborted the fetch because the tile left the screen; aiohttp then
cancels the handler), the job's ``cancel`` event is set: a queued job is dropped
without running, a running one stops after its current launch
(:class:`~dpwarp.explore.compute.TileCancelled`).  At most ``max_queue`` jobs wait or
run at once; beyond that a request is refused (:class:`Busy`) instead of queued.
:meth:`TileScheduler.submit` queues a job nobody waits for yet (a tile's next time slice,
computed ahead while the page draws the last one).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import hashlib
import itertools
import os
import queue
import sys
import threading
import time
from pathlib import Path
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
        self.busy_s = 0.0  # seconds the workers spent in jobs, all together
        self.busy_cpu_s = 0.0  # CPU seconds of the worker threads in jobs, all together (below busy_s when descheduled)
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

    def submit(self, key: Hashable, priority: float, fn: Callable[[str, threading.Event], Any]) -> bool:
        """Queue ``fn`` for ``key`` with nobody waiting yet (work ahead: a tile's next slice), unless
        a job for ``key`` exists or the queue is half full; a request for ``key`` later shares it
        (and cancels it when it goes away).  Its result is not cached.  True if queued."""
        with self._lock:
            if key in self._jobs or len(self._jobs) >= self.max_queue // 2:
                return False
            job = _Job(key, fn, False)
            self._jobs[key] = job
            self._q.put((priority, next(self._seq), job))
            self.counts["ahead"] += 1
            return True

    def cancel_unwaited(self, key: Hashable) -> None:
        """Cancel the job of ``key`` if nobody waits for it (work ahead whose tile left the view)."""
        with self._lock:
            job = self._jobs.get(key)
            if job is not None and not job.waiters and not job.done:
                job.cancel.set()
                del self._jobs[key]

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
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                result, error = job.fn(device, job.cancel), None
            except BaseException as e:  # noqa: BLE001 - handed to the waiting requests
                result, error = None, e
            with self._lock:
                self.running -= 1
                self.busy_s += time.perf_counter() - t0
                self.busy_cpu_s += time.thread_time() - c0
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


class StateStore:
    """The states of unfinished tiles between their time slices: in memory up to ``max_bytes``
    (each state's ``nbytes``), least recently used spilled to ``folder`` beyond that, and on
    disk up to ``max_disk_bytes`` (default 8 × ``max_bytes``; the oldest files beyond it are
    deleted: their tiles start again when asked for).  Thread-safe.

    A state is used under :meth:`lease` (one user at a time per key; a second waits): it is
    taken from memory, or read back from its file, or created; afterwards it goes back to
    memory, and states over the limit are written out (``state.save(path, key_text)``, an
    atomic .npz) and dropped from memory.  A finished state is :meth:`discard`-ed (its file
    too).  Files are named by a hash of the key and hold the key's text, so a restored state
    is checked to be the one asked for; a file read back is deleted (the state is in memory
    again).  Files left by an earlier server in ``folder`` count towards the disk limit,
    oldest first."""

    def __init__(self, max_bytes: int, folder: Path, max_disk_bytes: int | None = None):
        self.max_bytes = max_bytes
        self.max_disk_bytes = 8 * max_bytes if max_disk_bytes is None else max_disk_bytes
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._mem: collections.OrderedDict[str, Any] = collections.OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._key_locks: dict[str, threading.Lock] = {}
        self._spilling: dict[str, tuple[Any, threading.Event]] = {}  # taken out of memory, being written
        self.counts = collections.Counter()  # created, restored, spilled, discarded, restore_failed, dropped_from_disk
        # spilled files by name, oldest first, with their sizes (an earlier server's too)
        self._disk: collections.OrderedDict[str, int] = collections.OrderedDict()
        for _, name, size in sorted((f.stat().st_mtime, f.name, f.stat().st_size) for f in self.folder.glob("*.npz")):
            self._disk[name] = size
        self._trim_disk()

    @staticmethod
    def key_text(key: Hashable) -> str:
        return repr(key)

    def path(self, text: str) -> Path:
        return self.folder / (hashlib.sha256(text.encode()).hexdigest()[:32] + ".npz")

    @contextlib.contextmanager
    def lease(self, key: Hashable, create: Callable[[], Any], restore: Callable[[Path, str], Any]):
        """``with store.lease(key, create, restore) as lease:`` ``lease.state`` is the key's state
        (``restore(path, key_text)`` of its file, or ``create()``); set ``lease.finished`` to
        drop it at the end instead of keeping it (or :meth:`discard` it later)."""
        text = self.key_text(key)
        with self._lock:
            klock = self._key_locks.setdefault(text, threading.Lock())
        with klock:
            with self._lock:
                state = self._mem.pop(text, None)
                if state is not None:
                    self._bytes -= state.nbytes
                spilling = self._spilling.get(text)
            if spilling is not None:  # being written out by another thread: wait, then take it back
                spilling[1].wait()
                state = spilling[0]
            path = self.path(text)
            if state is None and path.exists():
                try:
                    state = restore(path, text)
                    self.counts["restored"] += 1
                except (OSError, ValueError, KeyError) as e:  # damaged or foreign: start again
                    self.counts["restore_failed"] += 1
                    print(f"explore: state {path.name} not restored ({type(e).__name__}: {e}); started again",
                          file=sys.stderr)
                    state = None
                self._unlink(path)  # in memory again (or useless)
            if state is None:
                state = create()
                self.counts["created"] += 1
            lease = _Lease(state)
            try:
                yield lease
            finally:
                if lease.finished:
                    self.counts["discarded"] += 1
                    self._unlink(path)
                else:
                    self._keep(text, lease.state)

    def _keep(self, text: str, state) -> None:
        spill = []
        with self._lock:
            self._mem[text] = state
            self._bytes += state.nbytes
            while self._bytes > self.max_bytes and len(self._mem) > 1:
                t, st = self._mem.popitem(last=False)
                self._bytes -= st.nbytes
                self._spilling[t] = (st, threading.Event())
                spill.append(t)
        for t in spill:  # outside every lock: writing takes a while; a lease of t waits for it
            st, done = self._spilling[t]
            try:
                path = self.path(t)
                st.save(path, t)
                self.counts["spilled"] += 1
                with self._lock:
                    self._disk.pop(path.name, None)
                    self._disk[path.name] = path.stat().st_size
                self._trim_disk()
            except OSError as e:
                print(f"explore: a tile state was not spilled to {self.folder} ({e.strerror or e}); it is computed "
                      "again when asked", file=sys.stderr)
            finally:
                with self._lock:
                    del self._spilling[t]
                done.set()

    def discard(self, key: Hashable) -> None:
        """Drop the state of ``key`` from memory and disk (waits while it is leased)."""
        text = self.key_text(key)
        with self._lock:
            klock = self._key_locks.setdefault(text, threading.Lock())
        with klock:
            with self._lock:
                state = self._mem.pop(text, None)
                if state is not None:
                    self._bytes -= state.nbytes
                spilling = self._spilling.get(text)
                self._key_locks.pop(text, None)
            if spilling is not None:
                spilling[1].wait()
            if state is not None or spilling is not None or self.path(text).exists():
                self.counts["discarded"] += 1
            self._unlink(self.path(text))

    def _unlink(self, path: Path) -> None:
        with self._lock:
            self._disk.pop(path.name, None)
        path.unlink(missing_ok=True)

    def _trim_disk(self) -> None:
        """Delete the oldest spilled files while they take more than ``max_disk_bytes``."""
        drop = []
        with self._lock:
            total = sum(self._disk.values())
            while total > self.max_disk_bytes and self._disk:
                name, size = self._disk.popitem(last=False)
                total -= size
                drop.append(name)
        for name in drop:
            (self.folder / name).unlink(missing_ok=True)
            self.counts["dropped_from_disk"] += 1

    @property
    def disk_bytes(self) -> int:
        return sum(self._disk.values())

    def __len__(self) -> int:
        return len(self._mem)

    @property
    def nbytes(self) -> int:
        return self._bytes

    def files(self) -> int:
        return sum(1 for _ in self.folder.glob("*.npz"))


class _Lease:
    __slots__ = ("state", "finished")

    def __init__(self, state):
        self.state = state
        self.finished = False
