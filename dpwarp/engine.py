"""Tile scheduler: deals tiles of the pixel grid to devices and advances them in bounded launches.

A *tile job* owns one tile's state on one device (like the small classes of Warp's
examples: arrays in ``__init__``, a ``step()``), and exposes:

``start()``             fill the initial states;
``step(n) -> int``      advance every unfinished pixel by at most ``n`` steps, return
                        how many pixels are still unfinished (this synchronises);
``steps_done -> int``   global steps already taken by the tile (0 … ``n_total``);
``result() -> TileResult``.

:func:`run_map` keeps state on the device between launches, sizes launches so each
takes about ``launch_seconds`` (a long run shows progress and never trips a GPU
watchdog), stops a tile as soon as all its pixels are finished, and assembles the
full map.  On the CPU it runs one worker thread per core (Warp releases the GIL
during CPU launches); on CUDA one worker per device, for every device listed
(``--device all`` or ``cuda:0,cuda:1``).  Tiles are dealt dynamically from one
queue, so faster devices take more tiles.

With a :class:`~dpwarp.tilestore.TileStore` it computes only the tiles the store
lacks and saves each one as it finishes (resume after a kill), and with
``keep_map=False`` it never holds the whole map, so host memory is bounded by the
tiles in flight at any resolution.  :mod:`dpwarp.cluster` runs the same tile jobs as
Dask tasks.  See docs/scale.md.
"""

from __future__ import annotations

import dataclasses
import os
import queue
import threading
import time
from typing import Callable, Protocol

import numpy as np
import warp as wp

from . import devices as devmod
from .grid import Tile, tiles
from .params import RunParams
from .progress import Progress


@dataclasses.dataclass
class TileResult:
    """One tile's maps: ``values`` float64 (rows, cols), ``status`` int32 (rows, cols)
    with :class:`~dpwarp.kernels.status.Status` codes, ``steps`` = pendulum-steps taken
    (accepted steps of an adaptive run; ``rejected`` its rejected steps and
    ``rhs_evaluations`` its right-hand-side evaluations, 0 for fixed steps)."""

    values: np.ndarray
    status: np.ndarray
    steps: int
    rejected: int = 0
    rhs_evaluations: int = 0


class TileJob(Protocol):
    n_total: int

    def start(self) -> None: ...

    def step(self, n: int) -> int: ...

    @property
    def steps_done(self) -> int: ...

    def result(self) -> TileResult: ...


JobFactory = Callable[[RunParams, Tile, str], TileJob]


@dataclasses.dataclass
class MapResult:
    """A whole map: ``values`` float64 (res, res), ``status`` int32 (res, res).

    ``values``/``status`` are None when the run was asked not to keep the map in memory
    (``keep_map=False``: the tiles are in a :class:`~dpwarp.tilestore.TileStore`).
    ``pendulum_steps`` and ``elapsed_s`` count this call's work only (``tiles_computed``
    tiles); ``tiles_reused`` tiles came from the store.
    """

    params: RunParams
    values: np.ndarray | None
    status: np.ndarray | None
    pendulum_steps: int
    elapsed_s: float
    devices: list[str]
    tile_size: int
    tiles_computed: int = 0
    tiles_reused: int = 0
    rejected_steps: int = 0  # adaptive runs: rejected steps and rhs evaluations (this call's tiles)
    rhs_evaluations: int = 0

    @property
    def steps_per_second(self) -> float:
        return self.pendulum_steps / self.elapsed_s if self.elapsed_s > 0 else float("nan")


def default_tile_size(device: str, res: int) -> int:
    """CUDA: large tiles that fill the GPU (2048² pendulums, ~200 MB of state);
    CPU: 128² so that every core gets tiles to balance."""
    return min(res, 2048 if device.startswith("cuda") else 128)


def workers_per_device(device: str) -> int:
    return 1 if device.startswith("cuda") else max(1, os.cpu_count() or 1)


class _Cancelled(Exception):
    pass


def run_tile(job: TileJob, chunk: list[int], launch_seconds: float, max_chunk: int, on_launch, stop) -> TileResult:
    """Drive one job to completion; ``chunk`` is a one-item list the worker keeps between tiles."""
    job.start()
    while job.steps_done < job.n_total:
        if stop.is_set():
            raise _Cancelled()
        n = min(chunk[0], job.n_total - job.steps_done)
        t0 = time.perf_counter()
        before = job.steps_done
        active = job.step(n)
        dt = time.perf_counter() - t0
        on_launch(job.steps_done - before)
        if active == 0:
            on_launch(job.n_total - job.steps_done)
            break
        # aim each launch at about launch_seconds, growing at most 4× at a time
        scale = min(4.0, launch_seconds / max(dt, 1e-6))
        chunk[0] = int(max(1, min(max_chunk, chunk[0] * scale)))
    return job.result()


def resolve_devices(device: str | list[str] | tuple[str, ...] | None) -> list[str]:
    """Device names for a :func:`dpwarp.devices.resolve` spec, or for a list of such specs."""
    if isinstance(device, (list, tuple)):
        out: list[str] = []
        for d in device:
            out.extend(devmod.resolve(d))
        return out
    return devmod.resolve(device)


def warm_up(job_factory: JobFactory, params: RunParams, device: str) -> None:
    """Compile and load ``job_factory``'s kernels on ``device`` with a one-pixel tile."""
    warm = job_factory(params, Tile(0, 0, 0, 1, 1), device)
    warm.start()
    warm.step(1)


def plan_tiles(res: int, store, tile_size: int | None, default_size: Callable[[], int]):
    """``(tile_size, all_tiles, pending)``: the store's tiling and missing tiles when there is a
    store (``tile_size``, if given, must agree with it), else ``tile_size or default_size()``."""
    if store is not None:
        if store.res != res:
            raise ValueError(f"store is for res {store.res}, params have res {res}")
        if tile_size is not None and tile_size != store.tile_size:
            raise ValueError(f"store has tile size {store.tile_size}, asked for {tile_size}")
        return store.tile_size, store.tiles, store.missing()
    ts = tile_size or default_size()
    all_tiles = tiles(res, ts)
    return ts, all_tiles, all_tiles


def prefilled_map(res: int, all_tiles, pending, store, keep_map: bool):
    """``(values, status)`` full-size arrays (NaN / 0) with the store's finished tiles filled in,
    or ``(None, None)`` when ``keep_map`` is False."""
    if not keep_map:
        return None, None
    values = np.full((res, res), np.nan, dtype=np.float64)
    status = np.zeros((res, res), dtype=np.int32)
    if store is not None:
        todo_idx = {t.index for t in pending}
        for t in all_tiles:
            if t.index not in todo_idx:
                rs, cs = t.slices
                values[rs, cs], status[rs, cs], _ = store.load(t.index)
    return values, status


def run_map(
    params: RunParams,
    job_factory: JobFactory,
    device: str | list[str] | None = "auto",
    *,
    tile_size: int | None = None,
    launch_seconds: float = 0.25,
    max_chunk: int = 1 << 20,
    progress: bool | Progress = False,
    workers: int | None = None,
    description: str = "map",
    store=None,
    keep_map: bool = True,
    on_tile: Callable[[Tile, TileResult, str], None] | None = None,
) -> MapResult:
    """Compute a full ``params.res``² map with ``job_factory``'s tile jobs on ``device``.

    ``device``: as :func:`dpwarp.devices.resolve` (``auto``, ``cpu``, ``cuda:N``, ``all``,
    comma list), or a list of such names.  Tiles are dealt dynamically: each worker
    thread takes the next unstarted tile when it finishes one, so faster devices do
    more tiles.  ``workers``: threads per device (default: one per CPU core on
    ``cpu``, one per CUDA device).  ``progress``: True for a progress bar on stderr.

    ``store``: a :class:`~dpwarp.tilestore.TileStore`; tiles it already holds are not
    computed again, each finished tile is saved to it (from the worker thread, as soon
    as the tile is done), and its tiling overrides ``tile_size``.  ``keep_map=False``
    does not assemble the map in memory (``values``/``status`` None), so host memory
    stays bounded by the tiles in flight whatever ``res`` is.  ``on_tile(tile, result,
    device)`` is called in the worker thread after each computed tile.
    """
    devs = resolve_devices(device)
    res = params.res
    ts, all_tiles, pending = plan_tiles(res, store, tile_size, lambda: default_tile_size(devs[0], res))
    values, status = prefilled_map(res, all_tiles, pending, store, keep_map)
    n_total = params.n_steps
    bar = progress if isinstance(progress, Progress) else Progress(len(pending) * n_total, description, enabled=bool(progress))

    todo: queue.Queue[Tile] = queue.Queue()
    for t in pending:
        todo.put(t)
    stop = threading.Event()
    errors: list[BaseException] = []
    steps_total = [0]
    adaptive_total = [0, 0]  # rejected steps, rhs evaluations
    done = [0]
    lock = threading.Lock()

    # compile and load every kernel once, before threads race to do it
    if pending:
        for d in devs:
            warm_up(job_factory, params, d)

    def worker(dev: str):
        chunk = [16]
        try:
            with wp.ScopedDevice(dev):
                while not stop.is_set():
                    try:
                        t = todo.get_nowait()
                    except queue.Empty:
                        return
                    job = job_factory(params, t, dev)
                    r = run_tile(job, chunk, launch_seconds, max_chunk, bar.update, stop)
                    del job
                    if store is not None:
                        store.save(t, r.values, r.status, r.steps, dev, rejected=r.rejected, rhs_evaluations=r.rhs_evaluations)
                    if keep_map:
                        rs, cs = t.slices
                        values[rs, cs] = r.values
                        status[rs, cs] = r.status
                    with lock:
                        steps_total[0] += r.steps
                        adaptive_total[0] += r.rejected
                        adaptive_total[1] += r.rhs_evaluations
                        done[0] += 1
                    if on_tile is not None:
                        on_tile(t, r, dev)
        except _Cancelled:
            return
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(e)
            stop.set()

    per = workers or None
    threads = [
        threading.Thread(target=worker, args=(d,), name=f"dpwarp-{d}-{k}", daemon=True)
        for d in devs
        for k in range(per or workers_per_device(d))
    ] if pending else []
    t0 = time.perf_counter()
    try:
        for th in threads:
            th.start()
        for th in threads:
            while th.is_alive():
                th.join(0.2)
    except BaseException:
        stop.set()
        for th in threads:
            th.join()
        bar.close()
        raise
    elapsed = time.perf_counter() - t0
    bar.close()
    if errors:
        raise errors[0]
    return MapResult(params, values, status, steps_total[0], elapsed, devs, ts,
                     tiles_computed=done[0], tiles_reused=len(all_tiles) - len(pending),
                     rejected_steps=adaptive_total[0], rhs_evaluations=adaptive_total[1])
