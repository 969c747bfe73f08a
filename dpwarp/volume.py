"""Flip volumes: the flip time of every start in a cube of three angles (systems of three or more links).

A volume is a stack of flip maps: the map's plane (``params.plane``, its window and ``res``)
is swept along a third angle (``axis``, 1-based), ``res`` slices at the pixel centres of
``[center − span, center + span]`` (the same rule as the map's pixels, so a centred range
mirrors exactly), every other angle at ``params.fixed`` and every velocity at rest but the
plane's ``omega1``/``omega2``.  Slice ``k`` is an ordinary tiled, resumable flip map in
``NAME.slices/KKKK.tiles/``; the volume is assembled slice by slice into

* ``NAME.npy``: float64 (res, res, res), ``[k, i, j]`` the flip time (time units; NaN: no
  flip by t_max or too little energy) of slice k (third angle increasing with k), row i (the
  plane's second angle decreasing), column j (its first angle increasing);
* ``NAME.status.npy``: int8 (res, res, res), the :class:`~dpwarp.kernels.status.Status` codes;

so host memory holds one slice at a time whatever ``res`` is.

**Symmetry.**  At rest, with a centred plane, a centred depth range and every other angle at
0, the flow commutes with θ → −θ, so slice ``res − 1 − k`` is slice ``k`` turned by 180°, bit
for bit (the swept angles of the two are exact negatives, as the pixels' are): only the first
half of the slices is integrated (:func:`mirror_refusal` says when not).

**Slabs.**  A slice of 256² starts is a quarter of the threads an H100 keeps resident, so on
CUDA whole slices are integrated several at a time as one tile job (:class:`FlipSlab`, about
2048² starts, the 2-D maps' CUDA tile): its rows are the slices' rows one slice after another,
each band started from its own slice's plane by the maps' own start kernel, then advanced by
one launch of the maps' own kernel.  No pixel's arithmetic depends on where it sits in a tile,
so every slice is bit for bit the map it would be alone; each is saved to its own tile folder,
so a resume does not care how the slices were grouped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from . import figure
from .engine import compile_notice, default_tile_size, run_jobs, run_map, warm_up
from .grid import Tile
from .kernels.options import KernelOptions
from .kinds import mirror_refusal as kind_mirror_refusal
from .map_jobs import FlipTile
from .tile_job import TileResult
from .params import ParamError, RunParams
from .tilestore import TileStore

#: the most voxels one volume may have (a 1024³ float64 volume is 8 GiB on disk)
MAX_VOXELS = 1 << 31


@dataclasses.dataclass(frozen=True)
class VolumeSpec:
    """What a volume sweeps: ``params`` the slice plane (a system of three or more links),
    ``axis`` the third angle (1-based, not in ``params.plane``; its start value in
    ``params.fixed`` is ignored), ``center`` and ``span`` its range (radians)."""

    params: RunParams
    axis: int
    center: float = 0.0
    span: float = 3.0

    def __post_init__(self):
        p = self.params
        n = p.system.n
        if n < 3:
            raise ParamError("--system", f"a volume sweeps three angles; {p.model} has {n}")
        others = self.others
        if self.axis not in others:
            raise ParamError("--axis", f"the swept angle must be one of {', '.join(map(str, others))} "
                             f"(not in the plane {p.plane[0]},{p.plane[1]}), got {self.axis}")
        for name, v in (("center", self.center), ("span", self.span)):
            if not math.isfinite(v):
                raise ParamError("--depth", f"{name} must be a finite number, got {v!r}")
        if not self.span > 0:
            raise ParamError("--depth", f"the half-width must be > 0, got {self.span:g}")
        if self.center - self.span <= -math.pi or self.center + self.span >= math.pi:
            raise ParamError("--depth", f"θ{self.axis} ∈ [{self.center - self.span:.6g}, {self.center + self.span:.6g}] "
                             "leaves (−π, π); shrink the half-width or move the centre")
        if not p.square:
            raise ParamError("--res", f"a volume is res³ voxels (every slice res × res, res slices): give one "
                             f"size N, got {p.width},{p.height}")
        if p.res ** 3 > MAX_VOXELS:
            raise ParamError("--res", f"{p.res}³ = {p.res ** 3:.3g} voxels is more than {MAX_VOXELS:.3g}")

    @property
    def others(self) -> list[int]:
        """The angles (1-based) not in the plane, in order: where ``params.fixed`` goes."""
        return [i for i in range(1, self.params.system.n + 1) if i not in self.params.plane]

    def angles(self) -> np.ndarray:
        """The swept angle of each slice: float64 (res,), radians, increasing."""
        res = self.params.res
        d = 2.0 * self.span / res
        return self.center + (np.arange(res) - 0.5 * (res - 1)) * d

    def slice_params(self, k: int) -> RunParams:
        """The flip map of slice ``k``: the plane with the swept angle at :meth:`angles` ``[k]``."""
        base = self.params.start_state()
        fixed = [float(self.angles()[k]) if i == self.axis else float(base[i - 1]) for i in self.others]
        return self.params.replace(fixed=tuple(fixed))


def mirror_refusal(spec: VolumeSpec) -> str | None:
    """Why the volume's second half of slices cannot be the first half turned by 180° (None
    when it can): a centred depth range, the other angles at 0, and a plane the flip map
    itself could mirror (:func:`dpwarp.kinds.mirror_refusal`)."""
    if spec.center != 0.0:
        return "the depth range is not centred on 0"
    base = spec.params.start_state()
    if any(base[i - 1] != 0.0 for i in spec.others if i != spec.axis):
        return "an angle outside the cube is not 0"
    return kind_mirror_refusal("flip", spec.params.replace(fixed=()))


#: starts a slab of slices should hold on CUDA: the 2-D maps' CUDA tile (2048²)
SLAB_PIXELS = 2048 * 2048


def slab_slices(devices: list[str], res: int) -> int:
    """How many slices one :class:`FlipSlab` integrates at once: on CUDA as many whole
    ``res``² slices as make about :data:`SLAB_PIXELS` starts (1 for a slice that already
    fills a tile); on the CPU 1, whose workers share a slice's quarter tiles instead."""
    if any(d.startswith("cuda") for d in devices) and res * res < SLAB_PIXELS:
        return max(1, SLAB_PIXELS // (res * res))
    return 1


class FlipSlab(FlipTile):
    """The flip maps of several slices (``slices``: their :class:`RunParams`, one plane and
    ``res``, each its own fixed angles) as one tile job of ``len(slices) · res`` rows ×
    ``res`` columns: rows ``s·res … s·res + res − 1`` are slice ``s``.  :meth:`start` fills
    each band of rows with the maps' start kernel for its slice (:meth:`fill_starts`); the maps' advance kernel then
    runs over the whole slab.  :meth:`slice_results` gives each slice's :class:`TileResult`
    (values float64 (res, res), flip time in time units or NaN)."""

    def __init__(self, slices: list[RunParams], device: str, kernel: KernelOptions = KernelOptions()):
        if not slices or any(p.res != slices[0].res or p.replace(fixed=()) != slices[0].replace(fixed=())
                             for p in slices):
            raise ValueError("a slab holds slices of one plane, res and run: only their fixed angles differ")
        res = slices[0].res
        super().__init__(slices[0], Tile(0, 0, 0, res * len(slices), res), device, kernel)
        self.slices = list(slices)

    def fill_starts(self) -> None:
        res = self.params.res
        one = Tile(0, 0, 0, res, res)
        ts = self.state
        for s, p in enumerate(self.slices):
            band = self.kernels.TileState()
            for name in ("z", "ov", "status", "steps"):  # what the start kernel writes: this slice's rows
                setattr(band, name, getattr(ts, name)[s * res:(s + 1) * res])
            for name in ("active", "counter", "work", "order"):
                setattr(band, name, getattr(ts, name))
            self.launch_start(p, one, band)

    def slice_results(self) -> list[TileResult]:
        res = self.params.res
        status, ov, _ = self.arrays()
        steps = self.state.steps.numpy().astype(np.int64)
        rejected = self.state.rejected.numpy().astype(np.int64) if self.adaptive else None
        rhs = self.state.rhs.numpy().astype(np.int64) if self.adaptive else None
        out = []
        for s in range(len(self.slices)):
            b = slice(s * res, (s + 1) * res)
            out.append(TileResult(np.where(status[b] == self.valid, self.value(ov[b]), np.nan), status[b],
                                  int(steps[b].sum()),
                                  rejected=int(rejected[b].sum()) * self.kernels.pendulums if self.adaptive else 0,
                                  rhs_evaluations=int(rhs[b].sum()) if self.adaptive else 0))
        return out


def run_slabs(slabs: list[list[RunParams]], devices: list[str], on_slab: Callable[[int, list[TileResult], str], None],
              log: Callable[[str], None] = lambda msg: None, launch_seconds: float = 0.25) -> float:
    """Integrate each slab (a list of slices' :class:`RunParams`) as one :class:`FlipSlab`,
    the slabs dealt to one worker thread per device (the next slab to whichever is free);
    ``on_slab(index, results, device)`` in the worker after each.  Returns the seconds taken."""
    with compile_notice(log):
        for d in devices:
            warm_up(FlipTile, slabs[0][0], d)
    t0 = time.perf_counter()
    run_jobs(range(len(slabs)), devices, lambda i, dev: FlipSlab(slabs[i], dev),
             lambda i, job, r, dev: on_slab(i, job.slice_results(), dev), workers=1,
             launch_seconds=launch_seconds, name="dpwarp-slab")
    return time.perf_counter() - t0


def volume_tile_size(devices: list[str], res: int) -> int:
    """The tile edge of a volume's slices: the maps' own on CUDA; on the CPU a quarter of the
    slice (at least 16 px), so that a slice of 128² keeps every core busy (the maps' 128 px
    tile would make it one tile, on one core)."""
    if any(d.startswith("cuda") for d in devices):
        return default_tile_size("cuda", res)
    return max(16, min(default_tile_size("cpu", res), -(-res // 4)))


def slices_folder(prefix) -> Path:
    """``NAME.slices``: the tile folders of a volume's slices."""
    prefix = Path(prefix)
    return prefix.with_name(prefix.name + ".slices")


@dataclasses.dataclass
class VolumeStats:
    """What a volume run did: steps and seconds of this call, slices and counts."""

    pendulum_steps: int = 0
    elapsed_s: float = 0.0
    slices_computed: int = 0
    slices_reused: int = 0
    slices_mirrored: int = 0
    status_counts: dict = dataclasses.field(default_factory=dict)
    finite_min: float | None = None
    finite_max: float | None = None


def compute_volume(spec: VolumeSpec, prefix, values_path, status_path, devices: list[str],
                   tile_size: int | None = None, force: bool = False,
                   on_slice: Callable[[int, VolumeStats], None] | None = None,
                   log: Callable[[str], None] = lambda msg: None, symmetry: bool = True,
                   slab: int | None = None) -> VolumeStats:
    """Compute every slice of ``spec`` (resuming the tiles in ``NAME.slices/``) and write the
    volume into the ``.npy`` files ``values_path`` (float64) and ``status_path`` (int8), created
    here (shape (res, res, res)).  ``on_slice(k, stats)`` after each slice (progress).
    ``symmetry``: where :func:`mirror_refusal` allows, the second half of the slices is the
    first half turned by 180°.  ``slab``: slices integrated together as one :class:`FlipSlab`
    (default :func:`slab_slices`; 1: one slice at a time, as a tiled map).  Slabs take the
    slices whose tile folders are new, with one whole-slice tile; the others run alone."""
    p = spec.params
    res = p.res
    folder = slices_folder(prefix)
    folder.mkdir(exist_ok=True)
    values = np.lib.format.open_memmap(values_path, mode="w+", dtype=np.float64, shape=(res, res, res))
    status = np.lib.format.open_memmap(status_path, mode="w+", dtype=np.int8, shape=(res, res, res))
    stats = VolumeStats()
    per = slab_slices(devices, res) if slab is None else int(slab)
    if per < 1:
        raise ValueError(f"slab must be ≥ 1 slices, got {slab!r}")
    default = res if per > 1 else volume_tile_size(devices, res)
    mirrored = symmetry and mirror_refusal(spec) is None
    computed = [k for k in range(res) if not (mirrored and k >= (res + 1) // 2)]

    def count(codes_counts):
        for code, n in codes_counts:
            stats.status_counts[int(code)] = stats.status_counts.get(int(code), 0) + int(n)

    def assemble(k: int, store) -> None:
        for row0, v, s in store.iter_slabs():
            values[k, row0:row0 + len(v)] = v
            status[k, row0:row0 + len(s)] = s
        st = store.stats()
        count(st.status_counts.items())
        if st.finite_min is not None:
            stats.finite_min = st.finite_min if stats.finite_min is None else min(stats.finite_min, st.finite_min)
        if st.finite_max is not None:
            stats.finite_max = st.finite_max if stats.finite_max is None else max(stats.finite_max, st.finite_max)
        if on_slice is not None:
            on_slice(k, stats)

    try:
        # a group of slices is open at once: its new ones are split into slabs, one per device
        group_size = per * len(devices)
        for g0 in range(0, len(computed), group_size):
            group = computed[g0:g0 + group_size]
            with contextlib.ExitStack() as held:
                stores = {}
                for k in group:
                    key = {"map": "flip_time", "params": spec.slice_params(k).to_dict()}
                    stores[k] = held.enter_context(TileStore.open(folder / f"{k:04d}.tiles", key, res, tile_size,
                                                                  default, force, log))
                fresh = [k for k in group if per > 1 and stores[k].n_done == 0 and len(stores[k].tiles) == 1]
                if len(fresh) > 1:
                    n_slabs = min(len(devices), len(fresh))
                    slabs = [fresh[i::n_slabs] for i in range(n_slabs)]
                    lock = threading.Lock()

                    def on_slab(i, results, dev, slabs=slabs, stores=stores):
                        for k, r in zip(slabs[i], results):
                            stores[k].save(stores[k].tiles[0], r.values, r.status, r.steps, dev,
                                           rejected=r.rejected, rhs_evaluations=r.rhs_evaluations)
                            with lock:
                                stats.pendulum_steps += r.steps

                    stats.elapsed_s += run_slabs([[spec.slice_params(k) for k in ks] for ks in slabs], devices,
                                                 on_slab, log)
                    stats.slices_computed += len(fresh)
                else:
                    fresh = []
                for k in group:
                    store = stores[k]
                    if k not in fresh:
                        if store.n_done < len(store.tiles):
                            r = run_map(spec.slice_params(k), FlipTile, devices, store=store, keep_map=False,
                                        progress=False, description="flip map", log=log)
                            stats.pendulum_steps += r.pendulum_steps
                            stats.elapsed_s += r.elapsed_s
                            stats.slices_computed += 1
                        else:
                            stats.slices_reused += 1
                    assemble(k, store)
        for k in sorted(set(range(res)) - set(computed)):
            src = res - 1 - k
            values[k] = values[src, ::-1, ::-1]
            status[k] = status[src, ::-1, ::-1]
            count(zip(*np.unique(status[k], return_counts=True)))
            stats.slices_mirrored += 1
            if on_slice is not None:
                on_slice(k, stats)
        values.flush()
        status.flush()
    finally:
        del values, status
    for path in (values_path, status_path):  # on disk before the outputs are renamed into place
        with open(path, "rb+") as f:
            os.fsync(f.fileno())
    return stats


def gallery(volume: np.ndarray, spec: VolumeSpec, render: Callable[[np.ndarray], np.ndarray], count: int = 16,
            size: int = 256, first: int = 0) -> np.ndarray:
    """A BGR uint8 image of ``count`` slices of ``volume`` (evenly spaced, first and last
    included) in a square grid, each ``size`` px and labelled with its swept angle;
    ``render(values)`` draws one slice (res, res) float64 as BGR.  ``first``: the index in the
    whole volume of ``volume[0]`` (``volume`` may be a range of its slices)."""
    import cv2

    res = volume.shape[0]
    count = max(1, min(count, res))
    ks = np.unique(np.round(np.linspace(0, res - 1, count)).astype(int))
    cols = math.ceil(math.sqrt(len(ks)))
    rows = math.ceil(len(ks) / cols)
    label_h, gap = 24, 4
    img = np.full((rows * (size + label_h + gap) - gap, cols * (size + gap) - gap, 3), 255, np.uint8)
    angles = spec.angles()[first:]
    for n, k in enumerate(ks):
        r, c = divmod(n, cols)
        tile = cv2.resize(render(np.asarray(volume[k])), (size, size), interpolation=cv2.INTER_NEAREST)
        y0, x0 = r * (size + label_h + gap), c * (size + gap)
        img[y0 + label_h:y0 + label_h + size, x0:x0 + size] = tile
        figure.put_text(img, f"{figure.angle_symbol(spec.axis)} = {angles[k]:.3f} rad", x0 + size // 2,
                        y0 + label_h // 2, align="center", valign="middle")
    return img
