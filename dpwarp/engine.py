"""Tile scheduler: deals tiles of the pixel grid to devices and advances them in bounded launches.

The jobs it runs follow :mod:`dpwarp.tile_job` (one tile's state on one device, a
``step(n)``).  :func:`run_map` keeps state on the device between launches, sizes launches
so each takes about ``launch_seconds`` (a long run shows progress and never trips a GPU
watchdog), stops a tile as soon as all its pixels are finished, and assembles the full
map.  On the CPU it runs one worker thread per core (Warp releases the GIL during CPU
launches); on CUDA one worker per device, for every device listed (``--device all`` or
``cuda:0,cuda:1``).  Tiles are dealt dynamically from one queue, so faster devices take
more tiles.

Every finished tile goes through one :class:`TileSink` (here and in
:func:`dpwarp.cluster.run_map_dask`): saved to a :class:`~dpwarp.tilestore.TileStore` if
there is one (resume after a kill), copied into the map if it is kept in memory, and
counted.  With ``keep_map=False`` the whole map is never held, so host memory is bounded
by the tiles in flight at any resolution.  See docs/scale.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import os
import queue
import sys
import threading
import time
from typing import Callable

import numpy as np
import warp as wp

from . import devices as devmod
from .grid import Tile, mirror_tiles, mirror_weight, mirrored_rows, tiles
from .memory import check_memory
from .params import ParamError, RunParams, res_dims, res_text
from .progress import Progress
from .tile_job import JobFactory, TileJob, TileResult


@dataclasses.dataclass(repr=False)
class RunResult:
    """What a run computed: ``values`` float64 (H, W) (``params.map_shape``: rows, columns), or
    (H, W, C) for a map of C values a pixel (the Lyapunov spectrum), ``status`` int32 (H, W).

    ``values``/``status`` are None when the run was asked not to keep the map in memory
    (``keep_map=False``: the tiles are in a :class:`~dpwarp.tilestore.TileStore`).
    ``pendulum_steps`` and ``elapsed_s`` count this call's work only (``tiles_computed``
    tiles); ``tiles_reused`` tiles came from the store.  ``kind`` is the map kind
    (``flip``, ``ftle``, ``horizon``, ``energy``, ``trust``; None for a job the registry
    does not know) and ``options`` its :class:`~dpwarp.kinds.MapOptions` (or the kind's own options), if any.
    ``rejected_steps`` and ``rhs_evaluations``: an adaptive run's rejected steps and
    right-hand-side evaluations (this call's tiles; 0 for fixed steps).  ``mirrored``: only
    the tiles of :func:`~dpwarp.grid.mirror_tiles` were computed and the rest of the map is
    their reflection; ``covered_steps`` is then what this call's tiles and their reflections
    stand for (the pendulum-steps a full run would have integrated for them), else
    ``pendulum_steps``; ``steps_per_second`` counts integrated steps, ``covered_steps_per_second``
    covered ones.

    :class:`dpwarp.result.MapResult` is the same with images and a figure.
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
    kind: str | None = None
    options: object | None = None
    rejected_steps: int = 0
    rhs_evaluations: int = 0
    mirrored: bool = False
    covered_steps: int | None = None

    def __post_init__(self):
        if self.covered_steps is None:
            self.covered_steps = self.pendulum_steps

    @property
    def steps_per_second(self) -> float:
        return self.pendulum_steps / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    @property
    def covered_steps_per_second(self) -> float:
        return self.covered_steps / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    def __repr__(self) -> str:
        kept = "" if self.values is not None else ", map not kept in memory"
        return (f"{type(self).__name__}({self.kind or 'map'}, {res_text(self.params.res, 'x')} px, "
                f"{self.pendulum_steps:.3e} pendulum-steps in {self.elapsed_s:.3g} s on {', '.join(self.devices)}"
                f"{kept})")


class TileSink:
    """Where every finished tile of a run goes (thread-safe): into ``store`` (if any), into
    the full-size map when ``keep_map`` (prefilled with the store's finished tiles), and
    into the run's counts.  ``where`` names the device (or Dask worker) that computed it.
    ``mirror``: the tiles are those of :func:`~dpwarp.grid.mirror_tiles`; the map's other
    half is their reflection (filled in by :meth:`result`)."""

    def __init__(self, params: RunParams, all_tiles, pending, store, keep_map: bool, tile_size: int,
                 on_tile: Callable[[Tile, TileResult, str], None] | None = None, mirror: bool = False,
                 channels: int = 1):
        self.params = params
        self.mirror = mirror
        self.covered = 0
        self.store = store
        self.keep_map = keep_map
        self.tile_size = tile_size
        self.on_tile = on_tile
        self.n_reused = len(all_tiles) - len(pending)
        self.values, self.status = prefilled_map(params.res, all_tiles, pending, store, keep_map, channels)
        self.steps = self.rejected = self.rhs_evaluations = self.done = 0
        self.where: list[str] = []
        self._lock = threading.Lock()

    def add(self, tile: Tile, r: TileResult, where: str) -> None:
        if self.store is not None:
            self.store.save(tile, r.values, r.status, r.steps, where, rejected=r.rejected,
                            rhs_evaluations=r.rhs_evaluations)
        if self.keep_map:
            rs, cs = tile.slices
            self.values[rs, cs] = r.values
            self.status[rs, cs] = r.status
        with self._lock:
            self.steps += r.steps
            self.covered += r.steps * (mirror_weight(self.params.res, tile) if self.mirror else 1)
            self.rejected += r.rejected
            self.rhs_evaluations += r.rhs_evaluations
            self.done += 1
            if where not in self.where:
                self.where.append(where)
        if self.on_tile is not None:
            self.on_tile(tile, r, where)

    def result(self, elapsed_s: float, devices: list[str], kind: str | None, options) -> RunResult:
        if self.mirror and self.keep_map:
            m = mirrored_rows(self.params.res)
            for a in (self.values, self.status):
                a[a.shape[0] - m:] = a[:m][::-1, ::-1]
        return RunResult(self.params, self.values, self.status, self.steps, elapsed_s, devices, self.tile_size,
                         tiles_computed=self.done, tiles_reused=self.n_reused, kind=kind, options=options,
                         rejected_steps=self.rejected, rhs_evaluations=self.rhs_evaluations, mirrored=self.mirror,
                         covered_steps=self.covered)


def default_tile_size(device: str, res: int | tuple[int, int]) -> int:
    """CUDA: large tiles that fill the GPU (2048² pendulums, ~200 MB of state);
    CPU: 128² so that every core gets tiles to balance; at most the map's longer side
    (``res``: N for N × N, or (W, H))."""
    return min(max(res_dims(res)), 2048 if device.startswith("cuda") else 128)


def workers_per_device(device: str) -> int:
    return 1 if device.startswith("cuda") else max(1, os.cpu_count() or 1)


class _Cancelled(Exception):
    pass


def run_tile(job: TileJob, chunk: list[int], launch_seconds: float, max_chunk: int, on_launch, stop) -> TileResult:
    """Drive one job to completion; ``chunk`` is a one-item list the worker keeps between tiles."""
    job.start()
    if job.launch_seconds is not None:
        launch_seconds = min(launch_seconds, job.launch_seconds)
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


#: seconds a warm-up may take before the compile notice is shown (a cached module loads
#: in about 0.1 s on the CPU; a first compile takes 5-30 s)
COMPILE_NOTICE_AFTER_S = 1.0


@contextlib.contextmanager
def compile_notice(log: Callable[[str], None], after_s: float = COMPILE_NOTICE_AFTER_S):
    """Around a warm-up: if it is still running after ``after_s`` seconds, say that the
    kernels are being compiled (Warp caches them, so only the first run of a kernel
    variant waits), then how long it took."""
    t0 = time.perf_counter()
    said = threading.Event()

    def notice():
        said.set()
        where = getattr(wp.config, "kernel_cache_dir", None)
        log("compiling kernels (first run only" + (f"; cached in {where}" if where else "") + ") ...")

    timer = threading.Timer(after_s, notice)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if said.is_set():
            log(f"kernels compiled in {time.perf_counter() - t0:.1f} s")


def warm_up(job_factory: JobFactory, params: RunParams, device: str) -> None:
    """Compile and load ``job_factory``'s kernels on ``device`` with a one-pixel tile."""
    warm = job_factory(params, Tile(0, 0, 0, 1, 1), device)
    warm.start()
    warm.step(1)


def plan_tiles(res: int | tuple[int, int], store, tile_size: int | None, default_size: Callable[[], int], mirror: bool = False):
    """``(tile_size, all_tiles, pending)``: the store's tiling and missing tiles when there is a
    store (``tile_size``, if given, must agree with it), else ``tile_size or default_size()``
    (``mirror``: the tiles of :func:`~dpwarp.grid.mirror_tiles`)."""
    if store is not None:
        if store.res != res:
            raise ValueError(f"store is for res {store.res}, params have res {res}")
        if tile_size is not None and tile_size != store.tile_size:
            raise ValueError(f"store has tile size {store.tile_size}, asked for {tile_size}")
        return store.tile_size, store.tiles, store.missing()
    ts = tile_size or default_size()
    all_tiles = mirror_tiles(res, ts) if mirror else tiles(res, ts)
    return ts, all_tiles, all_tiles


def prefilled_map(res: int | tuple[int, int], all_tiles, pending, store, keep_map: bool, channels: int = 1):
    """``(values, status)`` full-size arrays of a map of ``res`` (N × N, or (W, H)) (NaN / 0;
    values (H, W), or (H, W, ``channels``) for more than one value a pixel) with the store's
    finished tiles filled in, or ``(None, None)`` when ``keep_map`` is False."""
    if not keep_map:
        return None, None
    width, height = res_dims(res)
    values = np.full((height, width) if channels == 1 else (height, width, channels), np.nan, dtype=np.float64)
    status = np.zeros((height, width), dtype=np.int32)
    if store is not None:
        todo_idx = {t.index for t in pending}
        for t in all_tiles:
            if t.index not in todo_idx:
                rs, cs = t.slices
                values[rs, cs], status[rs, cs], _ = store.load(t.index)
    return values, status


def run_workers(threads, stop: threading.Event, cleanup: Callable[[], None] = lambda: None) -> None:
    """Start the worker ``threads`` and wait for them, waking every 0.2 s so that Ctrl-C reaches
    the main thread; on an interrupt (or any error here) set ``stop``, wait until every worker
    has finished its launch, call ``cleanup`` and re-raise."""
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
        cleanup()
        raise


def run_jobs(items, devices: list[str], make_job: Callable, on_done: Callable, *, workers: int | None = None,
             launch_seconds: float = 0.25, max_chunk: int = 1 << 20, on_launch: Callable[[int], None] = lambda n: None,
             cleanup: Callable[[], None] = lambda: None, name: str = "dpwarp") -> None:
    """Run one tile job per item of ``items`` on ``devices``: worker threads (``workers`` a
    device, default :func:`workers_per_device`) each take the next item when free, so faster
    devices do more; ``make_job(item, device)`` builds its job, :func:`run_tile` drives it to
    the end (``on_launch(steps)`` after each launch) and ``on_done(item, job, result, device)``
    is called in the worker thread.  The first error in a worker, or Ctrl-C here, stops every
    worker after its launch (``cleanup`` then) and is re-raised in the caller's thread."""
    todo: queue.Queue = queue.Queue()
    for it in items:
        todo.put(it)
    stop = threading.Event()
    errors: list[BaseException] = []

    def worker(dev: str):
        chunk = [16]  # the launch length, kept from one job to the next
        try:
            with wp.ScopedDevice(dev):
                while not stop.is_set():
                    try:
                        it = todo.get_nowait()
                    except queue.Empty:
                        return
                    job = make_job(it, dev)
                    r = run_tile(job, chunk, launch_seconds, max_chunk, on_launch, stop)
                    on_done(it, job, r, dev)
                    del job
        except _Cancelled:
            return
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(e)
            stop.set()

    threads = [threading.Thread(target=worker, args=(d,), name=f"{name}-{d}-{k}", daemon=True)
               for d in devices for k in range(workers or workers_per_device(d))]
    run_workers(threads, stop, cleanup)
    if errors:
        raise errors[0]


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
    kind: str | None = None,
    options=None,
    log: Callable[[str], None] | None = None,
    mirror: bool = False,
    channels: int = 1,
) -> RunResult:
    """Compute a full ``params.width`` × ``params.height`` map with ``job_factory``'s tile jobs on ``device``.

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
    device)`` is called in the worker thread after each computed tile.  ``kind`` and
    ``options`` label the result (default: from ``description`` "KIND map" and from the
    ``options`` bound into ``job_factory``).  ``log(message)`` gets the notice that kernels
    are being compiled (default: stderr when ``progress`` is on).

    ``mirror``: compute only the tiles of :func:`~dpwarp.grid.mirror_tiles` (the top half
    and an odd height's middle row) and fill the rest of the map with their reflection
    (pixel (i, j) = (H−1−i, W−1−j)).  Only for a map known to be point-symmetric bit for
    bit (:func:`dpwarp.kinds.mirror_refusal` says which are; :func:`dpwarp.maps.compute_map`
    asks it); with a ``store`` the store's own tiling decides.

    ``channels``: values a pixel of the jobs' results (a map kind's
    :attr:`~dpwarp.kinds.MapKind.channels`); the map is then (H, W, channels).
    """
    if not isinstance(params, RunParams):
        raise TypeError(f"params: expected a RunParams, got {type(params).__name__}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or not 1 <= workers <= 4096):
        raise ParamError("--workers", f"threads per device must be a whole number from 1 to 4096 (or None for the "
                         f"default), got {workers!r}", argument="workers")
    if tile_size is not None and (isinstance(tile_size, bool) or not isinstance(tile_size, numbers.Integral) or tile_size < 1):
        raise ParamError("--tile", f"must be a whole number of pixels ≥ 1 (or None), got {tile_size!r}", argument="tile_size")
    devs = resolve_devices(device)
    res = params.res
    check_memory(res, store.tile_size if store is not None else tile_size or default_tile_size(devs[0], res), keep_map)
    if store is not None:
        mirror = store.mirror
    ts, all_tiles, pending = plan_tiles(res, store, tile_size, lambda: default_tile_size(devs[0], res), mirror)
    if isinstance(channels, bool) or not isinstance(channels, numbers.Integral) or channels < 1:
        raise ValueError(f"channels must be a whole number ≥ 1, got {channels!r}")
    sink = TileSink(params, all_tiles, pending, store, keep_map, ts, on_tile, mirror, int(channels))
    n_total = params.n_steps
    bar = progress if isinstance(progress, Progress) else Progress(len(pending) * n_total, description,
                                                                    enabled=bool(progress), tiles=len(pending))

    # compile and load every kernel once, before threads race to do it
    if pending:
        loud = progress.enabled if isinstance(progress, Progress) else bool(progress)
        say = log if log is not None else ((lambda m: print(m, file=sys.stderr)) if loud else (lambda m: None))
        with compile_notice(say):
            for d in devs:
                warm_up(job_factory, params, d)

    def done(t: Tile, job, r: TileResult, dev: str) -> None:
        sink.add(t, r, dev)
        bar.tile_done(r.steps)

    t0 = time.perf_counter()
    run_jobs(pending, devs, lambda t, dev: job_factory(params, t, dev), done, workers=workers,
             launch_seconds=launch_seconds, max_chunk=max_chunk, on_launch=bar.update, cleanup=bar.close)
    elapsed = time.perf_counter() - t0
    bar.close()
    kind, options = result_labels(description, job_factory, kind, options)
    return sink.result(elapsed, devs, kind, options)


def result_labels(description: str, job_factory, kind: str | None = None, options=None):
    """``(kind, options)`` of a run: as given, else the kind from a description "KIND map"
    and the options bound into a ``functools.partial`` job factory."""
    if kind is None and description.endswith(" map"):
        kind = description[: -len(" map")]
    if options is None:
        options = (getattr(job_factory, "keywords", None) or {}).get("options")
    return kind, options
