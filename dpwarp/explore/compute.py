"""Every call of the explorer into dpwarp's compute API, in one place.

The explorer computes nothing itself: a tile is a small map run
(:func:`dpwarp.maps.compute_map` on a :class:`~dpwarp.params.RunParams` whose window is
the tile, through :func:`dpwarp.engine.run_map`), coloured by
:func:`dpwarp.maps.map_image` with a :class:`~dpwarp.maps.ColorScale`, and a clicked
start is integrated by :func:`dpwarp.trajectory.integrate` (an adaptive solver's by
:func:`~dpwarp.trajectory.integrate_adaptive`).  What the engine lacks for
an interactive use is built here around it:

* cancellation and a time limit of a running tile: the engine calls its progress sink
  after every launch from the worker thread; :class:`_Watch` raises there when the
  request was dropped or ran out of time, and ``run_map`` stops the tile and re-raises
  it in the caller (the launch in flight finishes first, so a launch is kept short);
* one compile per kernel variant: the first tile of a (map, model, integrator,
  precision) variant compiles its kernels under a lock, so that parallel tiles do
  not race to build the same module.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from .. import devices
from ..devices import DeviceError
from ..kernels.models import MODELS
from ..kernels.solvers import SOLVERS
from ..maps import (MAP_KINDS, ColorScale, MapOptions, check_options, color_scale_from_range, compute_map,
                    energy_scale, map_image)
from ..kinds import headline
from ..params import PRECISIONS, ParamError, RunParams
from ..progress import Progress
from ..render import COLORMAPS, colormap_lut, flip_bands_image
from ..tilestore import StoreError, TileStore, key_hash
from ..trajectory import energies, integrate, integrate_adaptive

__all__ = [
    "COLORMAPS", "DeviceError", "MAP_KINDS", "MODELS", "PRECISIONS", "ColorScale", "MapOptions",
    "ParamError", "RunParams", "TileCancelled", "TileData", "TileTimeout", "catalogue", "check", "compute_tile",
    "ensure_compiled", "legend", "scale_from_overview", "resolve_devices", "tile_png", "trajectory",
    "trajectory_compiled",
]

#: Seconds one launch of a tile aims at: a dropped tile stops within about this long.
LAUNCH_SECONDS = 0.05


class TileCancelled(Exception):
    """The request for a tile went away while it was being computed."""


class TileTimeout(Exception):
    """A tile ran longer than its time limit (seconds in ``args[0]``)."""


@dataclasses.dataclass
class TileData:
    """One computed tile: ``values`` float64 (res, res) in the map's units (NaN where the
    status says so), ``status`` int32 codes, ``steps`` pendulum-steps taken, ``seconds``
    of computing (0 when it came from the disk cache), ``device`` the Warp device."""

    values: np.ndarray
    status: np.ndarray
    steps: int
    seconds: float
    device: str
    from_store: bool = False

    @property
    def nbytes(self) -> int:
        return self.values.nbytes + self.status.nbytes


class _Watch(Progress):
    """A silent progress sink that stops the engine when ``cancel`` is set or the tile has
    run longer than ``limit_s`` (counted from the first launch, so a compile is not
    charged to the tile)."""

    def __init__(self, cancel: threading.Event, limit_s: float):
        super().__init__(0, enabled=False)
        self.cancel = cancel
        self.limit_s = limit_s
        self.t0: float | None = None

    def update(self, n: int) -> None:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        if self.cancel.is_set():
            raise TileCancelled()
        if now - self.t0 > self.limit_s:
            raise TileTimeout(self.limit_s)


def resolve_devices(spec: str) -> list[str]:
    """Warp device names for ``spec`` (``auto``, ``cpu``, ``cuda:N``, ``all``, comma list)."""
    return devices.resolve(spec)


def describe_device(device: str) -> str:
    return devices.describe(device)


def check(kind: str, params: RunParams, options: MapOptions) -> None:
    """Raise :class:`ParamError` when ``options`` do not fit ``params`` for map ``kind``."""
    check_options(kind, params, options)


_compiled: set = set()
_compile_lock = threading.Lock()


def _variant(kind: str, params: RunParams, options: MapOptions, device: str) -> tuple:
    own = MAP_KINDS[kind].options_of(options).store_key()
    return (kind, params.model, params.integrator, params.precision, params.fast_math,
            tuple(sorted(own.items())), device)


def ensure_compiled(kind: str, params: RunParams, options: MapOptions, device: str) -> None:
    """Compile and load ``kind``'s kernels for ``params`` on ``device`` once (a one-pixel run)."""
    v = _variant(kind, params, options, device)
    if v in _compiled:
        return
    with _compile_lock:
        if v in _compiled:
            return
        one = params.replace(res=1, t_max=params.h, dt=params.h)
        compute_map(kind, one, options, device=device, workers=1)
        _compiled.add(v)


def store_key(kind: str, params: RunParams, options: MapOptions) -> dict:
    """What a cached tile depends on: the map kind, its own options and the tile's RunParams."""
    return {"explorer_tile": 1, **MAP_KINDS[kind].store_key(params, options)}


def compute_tile(kind: str, params: RunParams, options: MapOptions, device: str, cancel: threading.Event,
                 limit_s: float, cache_dir: Path | None = None) -> TileData:
    """Map ``kind`` over the window of ``params`` (one ``params.res``² tile) on ``device``.

    Raises :class:`TileCancelled` once ``cancel`` is set, :class:`TileTimeout` after
    ``limit_s`` seconds of integration.  With ``cache_dir`` the tile is kept in a
    :class:`~dpwarp.tilestore.TileStore` folder named for its key (and read from it
    when it is there)."""
    ensure_compiled(kind, params, options, device)
    store = None
    if cache_dir is not None:
        key = store_key(kind, params, options)
        try:
            store = TileStore.open(Path(cache_dir) / key_hash(key)[:32], key, params.res, tile_size=params.res)
        except StoreError:
            store = None  # held by another process, or damaged: compute without it
    try:
        t0 = time.perf_counter()
        r = compute_map(kind, params, options, device=device, tile_size=params.res, workers=1,
                        launch_seconds=LAUNCH_SECONDS, progress=_Watch(cancel, limit_s), store=store)
        seconds = time.perf_counter() - t0
    finally:
        if store is not None:
            store.close()
    # a map of several values a pixel is shown (and probed) by the one it is drawn by
    return TileData(headline(r.values), r.status, r.pendulum_steps, seconds, device, from_store=r.tiles_reused > 0)


def scale_from_overview(kind: str, overview: TileData, params: RunParams, colormap: str | None) -> ColorScale:
    """The colour scale of every tile of a parameter set, fitted to a coarse map of the whole
    plane (``overview``), so that tiles computed apart agree and the legend holds for all."""
    finite = MAP_KINDS[kind].scale_values(overview.values[np.isfinite(overview.values)])
    lo = float(finite.min()) if finite.size else None
    hi = float(finite.max()) if finite.size else None
    return color_scale_from_range(kind, lo, hi, params, colormap)


def tile_png(kind: str, values: np.ndarray, status: np.ndarray, scale: ColorScale | None,
             render: str = "log") -> bytes:
    """PNG bytes of a tile, coloured exactly as ``flipmap`` colours its images (``render``
    ``bands``: a flip map in Wikipedia's bands, as ``flipmap --render bands``; no scale)."""
    img = flip_bands_image(values) if render == "bands" else map_image(kind, values, status, scale)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _rgb(bgr) -> list[int]:
    return [int(bgr[2]), int(bgr[1]), int(bgr[0])]


def legend(kind: str, params: RunParams, options: MapOptions, scale: ColorScale) -> dict:
    """What the page needs to draw the colour legend of ``kind`` (RGB colours)."""
    mk = MAP_KINDS[kind]
    own = mk.options_of(options)
    d = {"map": kind, "title": mk.title, "quantity": mk.quantity, "units": mk.units(params, own),
         "scale": "categorical" if mk.categorical else ("log" if scale.log else "linear"),
         "lo": scale.lo, "hi": scale.hi, "colormap": scale.colormap,
         "missing_rgb": _rgb(mk.missing_color), "missing_label": mk.missing_label or mk.nan_means}
    if mk.legend is not None:
        d["categories"] = [{"rgb": _rgb(c), "label": label} for _, c, label in mk.legend(own)]
    else:
        d["lut_rgb"] = [_rgb(c) for c in colormap_lut(scale.colormap)]
    return d


def catalogue() -> dict:
    """The choices the page offers: map kinds, models, every solver (``integrators``: name →
    ``{"description", "adaptive"}``), precisions, colour maps."""
    return {
        "maps": {k: {"title": m.title, "colormap": m.colormap, "scale": m.scale, "fields": list(m.explore_fields)}
                 for k, m in MAP_KINDS.items()},
        "models": list(MODELS),
        "integrators": {k: {"description": v.description, "adaptive": v.adaptive} for k, v in SOLVERS.items()},
        "precisions": list(PRECISIONS),
        "colormaps": list(COLORMAPS),
    }


def _twin_sign(th1: float, th2: float) -> float:
    """The θ1 offset sign of the maps' outward twin (kernels.divergence.twin_offset_sign)."""
    if th1 > 0.0:
        return 1.0
    if th1 < 0.0:
        return -1.0
    return -1.0 if th2 < 0.0 else 1.0


def _point_value(kind: str, params: RunParams, options: MapOptions, th1: float, th2: float, device: str):
    """Map ``kind`` at the single start (θ1, θ2): the same kernels as a tile's pixel."""
    one = params.replace(center1=th1, center2=th2, span1=1e-12, span2=1e-12, res=1)
    r = compute_map(kind, one, options, device=device, workers=1)
    v = float(headline(r.values)[0, 0])
    return v if math.isfinite(v) else None


def _finite_list(a: np.ndarray) -> list:
    """``a.tolist()`` with None for non-finite entries (JSON has no NaN)."""
    return np.where(np.isfinite(a), a, None).tolist()


_trajectory_built: set = set()


def _trajectory_variant(params: RunParams) -> tuple:
    return (params.model, params.integrator, params.precision, params.fast_math)


def trajectory_compiled(params: RunParams) -> bool:
    """Whether this process has built the kernels of a clicked start of ``params``' model,
    integrator and precision (the first :func:`trajectory` of a variant compiles them, or loads
    them from Warp's kernel cache)."""
    return _trajectory_variant(params) in _trajectory_built


def _build_trajectory(params: RunParams, options: MapOptions, device: str) -> float | None:
    """Build the kernels of :func:`trajectory` for ``params`` once, under the compile lock, by
    a trajectory of one step; the seconds that took, or None when they were built already."""
    v = _trajectory_variant(params)
    if v in _trajectory_built:
        return None
    with _compile_lock:
        if v in _trajectory_built:
            return None
        t0 = time.perf_counter()
        one = params.replace(t_max=params.h, dt=params.h)
        _trajectory(one, options, 1.0, 1.0, one.h, 1, device)
        _trajectory_built.add(v)
        return time.perf_counter() - t0


def trajectory(params: RunParams, options: MapOptions, th1: float, th2: float, t_end: float, frames: int,
               device: str) -> dict:
    """A start (θ1, θ2) and its twin ``options.delta0`` rad away in θ1 (outward, as the maps'
    twin), integrated with ``params``' model, integrator, precision and step to ``t_end``
    (an adaptive solver: at ``params.rtol`` / ``atol``, restarted at each sample).

    Returns JSON-able lists sampled ``frames`` + 1 times: ``t`` (time units), ``a``/``b``
    states (θ1, θ2, ω1, ω2) of the start and the twin (rad, rad per time unit; continuous
    angles), ``energy_error`` |E − E0| / (max V − min V) of each, ``separation`` the
    Euclidean distance of the twins in (θ1, θ2), rad; and from the map kernels themselves
    ``flip_time`` of each and the ``horizon`` (None where there is none within t_max);
    ``compile_seconds``: the seconds its kernels took to build first (None when this process
    had built them already; see :func:`trajectory_compiled`).
    """
    built = _build_trajectory(params, options, device)
    return {**_trajectory(params, options, th1, th2, t_end, frames, device), "compile_seconds": built}


def _trajectory(params: RunParams, options: MapOptions, th1: float, th2: float, t_end: float, frames: int,
                device: str) -> dict:
    h = params.h
    n_total = max(1, min(params.n_steps, math.ceil(t_end / h - 1e-9)))
    k = max(1, math.ceil(n_total / frames))
    sg = _twin_sign(th1, th2)
    y = np.array([[th1, th2, params.omega1, params.omega2],
                  [th1 + sg * options.delta0, th2, params.omega1, params.omega2]], dtype=np.float64)
    consts = params.physical_constants()
    states = [y]
    t = [0.0]
    done = 0
    while done < n_total:
        n = min(k, n_total - done)
        if params.solver.adaptive:
            y, _, _, _ = integrate_adaptive(params.model, y, n * h, consts, params.integrator, params.rtol, params.atol,
                                            params.precision, device)
        else:
            y = integrate(params.model, y, n * h, h, consts, params.integrator, params.precision, device)
        done += n
        states.append(y)
        t.append(done * h)
    s = np.stack(states)  # (frames+1, 2, 4)
    e = energies(params.model, s.reshape(-1, 4), consts, "float64", device).reshape(len(t), 2)
    scale = energy_scale(params, MapOptions(energy_scale="range"))
    err = np.abs(e - e[0]) / scale
    sep = np.hypot(s[:, 0, 0] - s[:, 1, 0], s[:, 0, 1] - s[:, 1, 1])
    return {
        "t": t,
        "a": _finite_list(s[:, 0, :]),
        "b": _finite_list(s[:, 1, :]),
        "energy_error": _finite_list(err.T),
        "separation": _finite_list(sep),
        "theta1": th1,
        "theta2": th2,
        "twin_theta1": th1 + sg * options.delta0,
        "delta0": options.delta0,
        "tol": options.tol,
        "flip_time": [_point_value("flip", params, options, th1, th2, device),
                      _point_value("flip", params, options, th1 + sg * options.delta0, th2, device)],
        "horizon": _point_value("horizon", params, options, th1, th2, device),
        "t_max": params.t_max,
        "step": h,
        "steps_per_frame": k,
        "time_unit": params.time_unit_label,
        "lengths": [1.0, params.l2 / params.l1],
        "model": params.model,
    }
