"""Run a map's tiles on a Dask cluster (optional extra: ``pip install 'dpwarp[dask]'``).

Each missing tile becomes one Dask task, :func:`compute_tile`, which runs the tile
job to completion on the worker's device and returns its :class:`TileResult`; the
client (the ``flipmap`` process) saves each result into its
:class:`~dpwarp.tilestore.TileStore` as it arrives, so the work folder and the
outputs live where the command runs and workers need no shared file system.

Dask does the distribution and the fault tolerance: a task whose worker dies is
rescheduled on another worker by the scheduler (up to ``distributed.scheduler.
allowed-failures`` times), a task that raises is retried ``retries`` times.  The
client keeps at most ``window`` tasks submitted and not yet collected (default two
per worker thread), so neither the workers nor the client hold more than that many
tiles of results at once, whatever the resolution.

Device on a worker: the ``device`` spec is resolved *on the worker*
(:func:`dpwarp.devices.resolve`), first device of the list; the environment
variable ``DPWARP_DEVICE`` on a worker overrides it.  For one worker per GPU, start
each worker with its own ``CUDA_VISIBLE_DEVICES`` (Slurm's ``--gpus-per-task=1``
does this) and leave ``--device auto``.  See docs/scale.md.
"""

from __future__ import annotations

import contextlib
import gc
import os
import socket
import threading
import time
import uuid
from typing import Callable, Iterator

from .engine import (JobFactory, MapResult, TileResult, plan_tiles, prefilled_map, resolve_devices, result_labels,
                     run_tile, warm_up)
from .grid import Tile
from .params import ParamError, RunParams
from .progress import Progress

INSTALL_HINT = "needs the optional Dask extra: pip install 'dpwarp[dask]'"


# worker side -----------------------------------------------------------------------

_worker_lock = threading.Lock()
_warm: set = set()
_chunks: dict[str, list[int]] = {}


def worker_device(spec: str) -> str:
    """The device a task runs on in this process: ``$DPWARP_DEVICE`` or ``spec``, first one."""
    return resolve_devices(os.environ.get("DPWARP_DEVICE") or spec)[0]


def compute_tile(
    params: RunParams,
    tile: Tile,
    job_factory: JobFactory,
    device: str = "auto",
    launch_seconds: float = 0.25,
    max_chunk: int = 1 << 20,
) -> tuple[TileResult, str]:
    """Dask task: one tile, to completion, on this worker's device. Returns ``(result,
    "host pid device")``."""
    import warp as wp

    dev = worker_device(device)
    warm_key = (job_factory, params.model, params.integrator, params.precision, dev)
    with _worker_lock:
        if warm_key not in _warm:
            with wp.ScopedDevice(dev):
                warm_up(job_factory, params, dev)
            _warm.add(warm_key)
        chunk = _chunks.setdefault(f"{dev}/{threading.get_ident()}", [16])
    with wp.ScopedDevice(dev):
        job = job_factory(params, tile, dev)
        r = run_tile(job, chunk, launch_seconds, max_chunk, lambda n: None, threading.Event())
    return r, f"{socket.gethostname()} pid {os.getpid()} {dev}"


# client side -----------------------------------------------------------------------


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None, threads_per_worker: int = 1,
            timeout: float = 30.0) -> Iterator:
    """A ``distributed.Client`` for ``scheduler`` (an address such as
    ``tcp://node1:8786`` or a scheduler JSON file), or for a new ``LocalCluster`` of
    ``workers`` processes on 127.0.0.1 (closed on exit).  Raises :class:`ParamError`
    naming ``--scheduler``/``--workers`` when Dask is missing or the scheduler cannot
    be reached."""
    option = "--scheduler" if scheduler else "--workers"
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ParamError(option, INSTALL_HINT) from None
    if scheduler:
        kw = {"scheduler_file": scheduler} if scheduler.endswith(".json") and os.path.exists(scheduler) else {"address": scheduler}
        why = None
        try:
            client = Client(timeout=timeout, **kw)
        except (OSError, TimeoutError, ValueError) as e:
            why = str(e)
        if why is not None:
            # finalise the half-built Client now: left to a later garbage collection, its
            # __del__ can run inside the next Client's start-up and deadlock on Dask's loop lock
            gc.collect()
            raise ParamError("--scheduler", f"cannot reach the Dask scheduler {scheduler!r}: {why}")
        try:
            yield client
        finally:
            client.close()
        return
    if workers is None or workers < 1:
        raise ParamError("--workers", f"must be at least 1, got {workers}")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0")
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def run_map_dask(
    params: RunParams,
    job_factory: JobFactory,
    client,
    device: str = "auto",
    *,
    store=None,
    tile_size: int | None = None,
    keep_map: bool | None = None,
    launch_seconds: float = 0.25,
    max_chunk: int = 1 << 20,
    progress: bool | Progress = False,
    description: str = "map",
    on_tile: Callable[[Tile, TileResult, str], None] | None = None,
    retries: int = 2,
    window: int | None = None,
) -> MapResult:
    """Like :func:`dpwarp.engine.run_map`, with every tile a task on ``client``'s cluster.

    ``store``: tiles it holds are skipped, results are saved into it as they arrive.
    ``keep_map`` (default: only without a store) assembles the map in memory.
    ``on_tile(tile, result, where)`` is called in this thread after each tile, ``where``
    naming the worker's host, pid and device.  ``MapResult.devices`` lists every
    distinct ``where``.
    """
    from distributed import as_completed

    res = params.res
    if keep_map is None:
        keep_map = store is None
    ts, all_tiles, pending = plan_tiles(res, store, tile_size, lambda: min(res, 128))
    pending = list(pending)
    values, status = prefilled_map(res, all_tiles, pending, store, keep_map)
    n_total = params.n_steps
    bar = progress if isinstance(progress, Progress) else Progress(len(pending) * n_total, description,
                                                                    enabled=bool(progress), tiles=len(pending))
    if window is None:
        window = max(4, 2 * sum(client.nthreads().values()))
    run_id = uuid.uuid4().hex[:8]
    ac = as_completed()
    queue = iter(pending)
    by_key: dict[str, Tile] = {}

    def submit_next() -> None:
        t = next(queue, None)
        if t is None:
            return
        fut = client.submit(compute_tile, params, t, job_factory, device, launch_seconds, max_chunk,
                            key=f"dpwarp-tile-{run_id}-{t.index}", pure=False, retries=retries)
        by_key[fut.key] = t
        ac.add(fut)

    where_all: list[str] = []
    steps = done = 0
    t0 = time.perf_counter()
    try:
        for _ in range(window):
            submit_next()
        for fut in ac:
            r, where = fut.result()
            t = by_key.pop(fut.key)
            fut.release()
            if store is not None:
                store.save(t, r.values, r.status, r.steps, where, rejected=r.rejected, rhs_evaluations=r.rhs_evaluations)
            if keep_map:
                rs, cs = t.slices
                values[rs, cs] = r.values
                status[rs, cs] = r.status
            steps += r.steps
            done += 1
            bar.tile_done(r.steps)
            if where not in where_all:
                where_all.append(where)
            bar.update(n_total)
            if on_tile is not None:
                on_tile(t, r, where)
            submit_next()
    except BaseException:
        for fut in list(ac.futures):
            with contextlib.suppress(Exception):
                fut.cancel()
        raise
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    kind, options = result_labels(description, job_factory)
    return MapResult(params, values, status, steps, elapsed, where_all, ts,
                     tiles_computed=done, tiles_reused=len(all_tiles) - len(pending), kind=kind, options=options)


# one tiled run, as the command-line tools use it ------------------------------------------


def tiles_folder(prefix) -> "Path":
    """The work folder of output prefix ``NAME``: ``NAME.tiles``."""
    from pathlib import Path

    p = Path(prefix)
    return p.with_name(p.name + ".tiles")


class TiledRun:
    """Compute a map into ``NAME.tiles/`` (resuming what is there) on this process's
    devices or a Dask cluster, then assemble ``NAME.npy``/``.png``/pyramid from the tiles.

    Open with :meth:`from_args` or the constructor, use as a context manager (releases
    the folder's lock and any Dask client).  :meth:`compute` runs the missing tiles;
    :meth:`write` assembles the outputs, recomputing any tile found damaged meanwhile.
    """

    def __init__(self, prefix, params: RunParams, key: dict, job_factory: JobFactory, *, device: str = "auto",
                 tile_size: int | None = None, force: bool = False, scheduler: str | None = None,
                 workers: int | None = None, pyramid: str = "auto", progress: bool = False,
                 description: str = "map", discard_tiles: bool = False, log: Callable[[str], None] | None = None):
        from pathlib import Path

        from .engine import default_tile_size
        from .tilestore import TileStore

        self.prefix = Path(prefix)
        self.params = params
        self.job_factory = job_factory
        self.device = device
        self.scheduler, self.workers = scheduler, workers
        self.pyramid = pyramid
        self.progress = progress
        self.description = description
        self.discard_tiles = discard_tiles
        self.log = log or (lambda msg: None)
        self._stack = contextlib.ExitStack()
        try:
            self.client = None
            if scheduler or workers:
                # the device is resolved on each worker; this host may have none of it
                self.client = self._stack.enter_context(connect(scheduler, workers))
                self.devices = sorted(set(self.client.run(worker_device, device).values())) or ["cpu"]
            else:
                self.devices = resolve_devices(device)
            default = default_tile_size("cuda" if any(d.startswith("cuda") for d in self.devices) else "cpu", params.res)
            self.store = self._stack.enter_context(TileStore.open(
                tiles_folder(self.prefix), key, params.res, tile_size, default, force, self.log))
        except BaseException:
            self._stack.close()
            raise
        done, n = self.store.n_done, len(self.store.tiles)
        if done == n:
            self.log(f"{self.store.folder} holds every tile of this map: reusing them, nothing to compute "
                     "(--force, or deleting the folder, recomputes them)")
        elif done:
            self.log(f"{self.store.folder}: resuming, {done} of {n} tiles already done")
        self.results: list[MapResult] = []

    @classmethod
    def from_args(cls, a, prefix, params: RunParams, key: dict, job_factory: JobFactory, description: str = "map",
                  log: Callable[[str], None] | None = None) -> "TiledRun":
        """From parsed options ``--device --tile --force --scheduler --workers --pyramid --quiet
        --discard-tiles`` (see :func:`dpwarp.cli.common.add_scale`)."""
        return cls(prefix, params, key, job_factory, device=a.device, tile_size=a.tile, force=a.force,
                   scheduler=a.scheduler, workers=a.workers, pyramid=a.pyramid, progress=not a.quiet,
                   description=description, discard_tiles=a.discard_tiles, log=log)

    def where(self) -> str:
        """Where the tiles run, in words."""
        from . import devices as devmod

        if self.client is not None:
            n = len(self.client.nthreads())
            what = f"Dask scheduler {self.scheduler}" if self.scheduler else "a local Dask cluster"
            return f"{what} ({n} workers, device {self.device})"
        return ", ".join(devmod.describe(d) for d in self.devices)

    def compute(self) -> MapResult:
        """Compute every tile the store lacks; returns this call's :class:`MapResult` (no map in memory)."""
        from .engine import run_map

        if self.client is not None:
            r = run_map_dask(self.params, self.job_factory, self.client, self.device, store=self.store,
                             progress=self.progress, description=self.description)
        else:
            r = run_map(self.params, self.job_factory, self.devices, store=self.store, keep_map=False,
                        progress=self.progress, description=self.description, log=self.log)
        self.results.append(r)
        return r

    @property
    def elapsed_s(self) -> float:
        return sum(r.elapsed_s for r in self.results)

    @property
    def steps_computed(self) -> int:
        return sum(r.pendulum_steps for r in self.results)

    @property
    def tiles_computed(self) -> int:
        return sum(r.tiles_computed for r in self.results)

    def summary(self) -> str:
        """What this run computed, for the last line of a command: tiles, pendulum-steps and
        the rate, or that the map was reused from the tile folder."""
        n = len(self.store.tiles)
        if not self.tiles_computed:
            return (f"0 of {n} tiles computed now: the map was reused from {self.store.folder} "
                    "(--force recomputes it)")
        return (f"{self.tiles_computed} of {n} tiles computed now, {self.steps_computed:.3e} pendulum-steps in "
                f"{self.elapsed_s:.2f} s = {self.steps_computed / self.elapsed_s:.3e} steps/s")

    def tiles_meta(self) -> dict:
        """What the JSON sidecar says about the tiles and where they ran."""
        st = self.store
        return {
            "folder": str(st.folder), "tile_size": st.tile_size, "n_tiles": len(st.tiles),
            "computed_this_run": self.tiles_computed,
            "reused": len(st.tiles) - self.tiles_computed,
            "ran_on": sorted({w for r in self.results for w in r.devices}),
            "dask_scheduler": self.scheduler if self.client is not None and self.scheduler else
            ("LocalCluster" if self.client is not None else None),
        }

    def preview(self, max_edge: int):
        """``(values, status)`` of the finished map subsampled by a whole stride to at most
        about ``max_edge`` pixels a side (every stride-th row and column, from the first),
        streamed from the tiles: memory stays bounded whatever the resolution."""
        import numpy as np

        res = self.store.res
        k = max(1, -(-res // max(1, max_edge)))
        n = len(range(0, res, k))
        values = np.empty((n, n), dtype=np.float64)
        status = np.empty((n, n), dtype=np.int32)
        for row0, v, s in self.store.iter_slabs():
            first = -(-row0 // k) * k
            rows = np.arange(first, row0 + v.shape[0], k)
            values[rows // k] = v[rows - row0, ::k]
            status[rows // k] = s[rows - row0, ::k]
        return values, status

    def write(self, render, extra: dict | None = None, axes: dict | None = None, attempts: int = 3,
              status_npy: bool = False) -> list:
        """Assemble the outputs (see :func:`dpwarp.pyramid.assemble`); ``extra`` = {suffix:
        bytes, or a function returning them (called after the tiles are complete, e.g. to
        draw a figure from :meth:`preview`)} written and renamed with them (e.g. the JSON
        sidecar).  A tile that fails its checksum is recomputed and the assembly started
        again."""
        from .pyramid import assemble, want_pyramid
        from .tilestore import CorruptTile

        for attempt in range(attempts):
            if not self.store.complete:
                self.compute()
            try:
                files = {k: (v() if callable(v) else v) for k, v in (extra or {}).items()}
                written = assemble(self.store, self.prefix, render, pyramid=want_pyramid(self.params.res, self.pyramid),
                                   axes=axes, extra=files, status_npy=status_npy)
            except CorruptTile as e:
                self.log(str(e))
                if attempt + 1 == attempts:
                    raise
                continue
            if self.discard_tiles:
                self.store.remove()
            return written
        raise AssertionError("unreachable")

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> "TiledRun":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
