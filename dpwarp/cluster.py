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

import warp as wp

from .engine import RunResult, TileSink, plan_tiles, resolve_devices, result_labels, run_tile, warm_up
from .grid import Tile
from .params import ParamError, RunParams
from .progress import Progress
from .tile_job import JobFactory, TileResult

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
) -> RunResult:
    """Like :func:`dpwarp.engine.run_map`, with every tile a task on ``client``'s cluster.

    ``store``: tiles it holds are skipped, results are saved into it as they arrive.
    ``keep_map`` (default: only without a store) assembles the map in memory.
    ``on_tile(tile, result, where)`` is called in this thread after each tile, ``where``
    naming the worker's host, pid and device.  The result's ``devices`` lists every
    distinct ``where``.
    """
    from distributed import as_completed

    res = params.res
    if keep_map is None:
        keep_map = store is None
    ts, all_tiles, pending = plan_tiles(res, store, tile_size, lambda: min(max(params.width, params.height), 128))
    pending = list(pending)
    sink = TileSink(params, all_tiles, pending, store, keep_map, ts, on_tile, store is not None and store.mirror)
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

    t0 = time.perf_counter()
    try:
        for _ in range(window):
            submit_next()
        for fut in ac:
            r, where = fut.result()
            t = by_key.pop(fut.key)
            fut.release()
            sink.add(t, r, where)
            bar.tile_done(r.steps)
            bar.update(n_total)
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
    return sink.result(elapsed, list(sink.where), kind, options)
