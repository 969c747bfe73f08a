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
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

from . import figure
from .engine import default_tile_size, run_map
from .kinds import mirror_refusal as kind_mirror_refusal
from .map_jobs import FlipTile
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
                   log: Callable[[str], None] = lambda msg: None, symmetry: bool = True) -> VolumeStats:
    """Compute every slice of ``spec`` (resuming the tiles in ``NAME.slices/``) and write the
    volume into the ``.npy`` files ``values_path`` (float64) and ``status_path`` (int8), created
    here (shape (res, res, res)).  ``on_slice(k, stats)`` after each slice (progress).
    ``symmetry``: where :func:`mirror_refusal` allows, the second half of the slices is the
    first half turned by 180°."""
    p = spec.params
    res = p.res
    folder = slices_folder(prefix)
    folder.mkdir(exist_ok=True)
    values = np.lib.format.open_memmap(values_path, mode="w+", dtype=np.float64, shape=(res, res, res))
    status = np.lib.format.open_memmap(status_path, mode="w+", dtype=np.int8, shape=(res, res, res))
    stats = VolumeStats()
    default = volume_tile_size(devices, res)
    mirrored = symmetry and mirror_refusal(spec) is None
    try:
        for k in range(res):
            if mirrored and k >= (res + 1) // 2:
                src = res - 1 - k
                values[k] = values[src, ::-1, ::-1]
                status[k] = status[src, ::-1, ::-1]
                codes, counts = np.unique(status[k], return_counts=True)
                for code, count in zip(codes, counts):
                    stats.status_counts[int(code)] = stats.status_counts.get(int(code), 0) + int(count)
                stats.slices_mirrored += 1
                if on_slice is not None:
                    on_slice(k, stats)
                continue
            pk = spec.slice_params(k)
            key = {"map": "flip_time", "params": pk.to_dict()}
            with TileStore.open(folder / f"{k:04d}.tiles", key, res, tile_size, default, force, log) as store:
                before = store.n_done
                if before < len(store.tiles):
                    r = run_map(pk, FlipTile, devices, store=store, keep_map=False, progress=False,
                                description="flip map", log=log)
                    stats.pendulum_steps += r.pendulum_steps
                    stats.elapsed_s += r.elapsed_s
                    stats.slices_computed += 1
                else:
                    stats.slices_reused += 1
                for row0, v, s in store.iter_slabs():
                    values[k, row0:row0 + len(v)] = v
                    status[k, row0:row0 + len(s)] = s
                st = store.stats()
                for code, count in st.status_counts.items():
                    stats.status_counts[int(code)] = stats.status_counts.get(int(code), 0) + int(count)
                if st.finite_min is not None:
                    stats.finite_min = st.finite_min if stats.finite_min is None else min(stats.finite_min, st.finite_min)
                if st.finite_max is not None:
                    stats.finite_max = st.finite_max if stats.finite_max is None else max(stats.finite_max, st.finite_max)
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
