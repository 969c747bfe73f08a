"""One tiled run, as the command-line tools use it: compute a map into ``NAME.tiles/``
(resuming what is there) on this process's devices or a Dask cluster, then assemble
``NAME.npy``/``.png``/pyramid from the tiles."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Callable

import numpy as np

from . import devices as devmod
from .cluster import connect, run_map_dask, worker_device
from .engine import RunResult, default_tile_size, resolve_devices, run_map
from .kinds import mirror_refusal
from .params import RunParams
from .pyramid import assemble, want_pyramid
from .tile_job import JobFactory
from .tilestore import CorruptTile, TileStore, manifest_key, tiles_folder


class TiledRun:
    """Compute a map into ``NAME.tiles/`` (resuming what is there) on this process's
    devices or a Dask cluster, then assemble ``NAME.npy``/``.png``/pyramid from the tiles.

    Open with :meth:`from_args` or the constructor, use as a context manager (releases
    the folder's lock and any Dask client).  :meth:`compute` runs the missing tiles;
    :meth:`write` assembles the outputs, recomputing any tile found damaged meanwhile.

    ``mirror``: the map is point-symmetric bit for bit (the caller asked
    :func:`dpwarp.kinds.mirror_refusal`), so only its top half is computed, into a mirrored
    store whose key is ``key`` with ``"symmetry": "mirror"``; the outputs are the whole map.
    A folder that already holds the unmirrored run of ``key`` (without ``force``) is
    resumed as it is, unmirrored.  ``no_mirror``: why the map is not mirrored, for the JSON.
    """

    def __init__(self, prefix, params: RunParams, key: dict, job_factory: JobFactory, *, device: str = "auto",
                 tile_size: int | None = None, force: bool = False, scheduler: str | None = None,
                 workers: int | None = None, pyramid: str = "auto", progress: bool = False,
                 description: str = "map", discard_tiles: bool = False, log: Callable[[str], None] | None = None,
                 mirror: bool = False, no_mirror: str | None = None):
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
            folder = tiles_folder(self.prefix)
            if mirror and not force and manifest_key(folder) == key:
                mirror, no_mirror = False, f"{folder} holds this map's unmirrored run, resumed as it is"
                self.log(f"{folder} holds this map computed without the mirror: resuming it so "
                         "(--force starts afresh with the mirror)")
            self.mirror, self.no_mirror = mirror, (None if mirror else no_mirror or "not asked for")
            self.store = self._stack.enter_context(TileStore.open(
                folder, {**key, "symmetry": "mirror"} if mirror else key, params.res, tile_size, default, force,
                self.log, mirror=mirror))
        except BaseException:
            self._stack.close()
            raise
        done, n = self.store.n_done, len(self.store.tiles)
        if done == n:
            self.log(f"{self.store.folder} holds every tile of this map: reusing them, nothing to compute "
                     "(--force, or deleting the folder, recomputes them)")
        elif done:
            self.log(f"{self.store.folder}: resuming, {done} of {n} tiles already done")
        self.results: list[RunResult] = []

    @classmethod
    def from_args(cls, a, prefix, params: RunParams, key: dict, job_factory: JobFactory, description: str = "map",
                  log: Callable[[str], None] | None = None, kind: str | None = None, options=None) -> "TiledRun":
        """From parsed options ``--device --tile --force --scheduler --workers --pyramid --quiet
        --discard-tiles --no-symmetry`` (see :func:`dpwarp.cli.common.add_scale`); a ``kind``
        map (with ``options``) is mirrored where :func:`dpwarp.kinds.mirror_refusal` allows it."""
        if a.no_symmetry:
            why = "--no-symmetry"
        else:
            why = "the map kind is not given" if kind is None else mirror_refusal(kind, params, options)
        if why is not None and not a.no_symmetry and log is not None and kind is not None:
            log(f"computing every pixel: {why}")
        return cls(prefix, params, key, job_factory, device=a.device, tile_size=a.tile, force=a.force,
                   scheduler=a.scheduler, workers=a.workers, pyramid=a.pyramid, progress=not a.quiet,
                   description=description, discard_tiles=a.discard_tiles, log=log, mirror=why is None, no_mirror=why)

    def where(self) -> str:
        """Where the tiles run, in words."""
        if self.client is not None:
            n = len(self.client.nthreads())
            what = f"Dask scheduler {self.scheduler}" if self.scheduler else "a local Dask cluster"
            return f"{what} ({n} workers, device {self.device})"
        return ", ".join(devmod.describe(d) for d in self.devices)

    def compute(self) -> RunResult:
        """Compute every tile the store lacks; returns this call's :class:`~dpwarp.engine.RunResult` (no map in memory)."""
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

    @property
    def covered_steps(self) -> int:
        """The pendulum-steps this run's tiles and their reflections stand for (``steps_computed``
        unless mirrored)."""
        return sum(r.covered_steps for r in self.results)

    def summary(self) -> str:
        """What this run computed, for the last line of a command: tiles, pendulum-steps and
        the rate, or that the map was reused from the tile folder."""
        n = len(self.store.tiles)
        if not self.tiles_computed:
            return (f"0 of {n} tiles computed now: the map was reused from {self.store.folder} "
                    "(--force recomputes it)")
        line = (f"{self.tiles_computed} of {n} tiles computed now, {self.steps_computed:.3e} pendulum-steps in "
                f"{self.elapsed_s:.2f} s = {self.steps_computed / self.elapsed_s:.3e} steps/s")
        if self.mirror:
            st = self.store.stats()
            line += (f"; mirrored: {st.pixels_computed} of {self.params.pixels} pixels integrated, this run's tiles "
                     f"cover {self.covered_steps:.3e} pendulum-steps = {self.covered_steps / self.elapsed_s:.3e} "
                     "covered steps/s")
        return line

    def symmetry_meta(self) -> dict:
        """What the JSON sidecar says about the mirror: whether it was used (else why not), and
        the pixels and pendulum-steps integrated against those the map covers."""
        st = self.store.stats()
        d = {"mirrored": self.mirror}
        if not self.mirror:
            d["why_not"] = self.no_mirror
            return d
        p = self.params
        d.update(
            reflection="(theta1, theta2) -> (-theta1, -theta2) at rest: pixel (i, j) = pixel "
                       + ("(res-1-i, res-1-j)" if p.square else "(height-1-i, width-1-j)"),
            top_rows_computed=p.height // 2, middle_row_computed=bool(p.height % 2),
            pixels_computed=st.pixels_computed, pixels_mirrored=st.pixels_covered - st.pixels_computed,
            pendulum_steps_integrated=st.steps, pendulum_steps_covered=st.covered_steps)
        return d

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
        about ``max_edge`` pixels along its longer side (every stride-th row and column, from
        the first), streamed from the tiles: memory stays bounded whatever the resolution."""
        width, height = self.store.width, self.store.height
        k = max(1, -(-max(width, height) // max(1, max_edge)))
        rows_n, cols_n = len(range(0, height, k)), len(range(0, width, k))
        ch = self.store.channels
        values = np.empty((rows_n, cols_n) if ch == 1 else (rows_n, cols_n, ch), dtype=np.float64)
        status = np.empty((rows_n, cols_n), dtype=np.int32)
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
