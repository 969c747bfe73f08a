"""Every call of the explorer into dpwarp's compute API, in one place.

The explorer computes nothing itself: a tile is the engine's own tile job of the map kind
(:func:`dpwarp.maps.job_factory`, the kernels of :func:`dpwarp.maps.compute_map`) on a
:class:`~dpwarp.params.RunParams` whose window is the tile, coloured by
:func:`dpwarp.maps.map_image` with a :class:`~dpwarp.maps.ColorScale`, and a clicked
start is integrated by :func:`dpwarp.trajectory.integrate` (an adaptive solver's by
:func:`~dpwarp.trajectory.integrate_adaptive`).  What the engine lacks for
an interactive use is built here around it:

* progressive tiles (:class:`TileRun`): a band of a tile advanced in time slices, in
  launches of :data:`LAUNCH_SECONDS`, stopped by a time limit or a cancel flag between
  launches with its state kept (and written to disk and read back, :meth:`TileRun.save`,
  :meth:`TileRun.restore`), so that slices end bit for bit as the one-shot tile; what a
  tile means before t_max (:func:`partial_mode`), its bands put together
  (:func:`assemble`), undecided pixels marked in its PNG (:func:`pass_png`), and the tile
  whose point mirror it is (:func:`mirror_partner`);
* a one-shot tile with cancellation and a time limit (:func:`compute_tile`, the legend's
  overview): the engine calls its progress sink after every launch from the worker
  thread; :class:`_Watch` raises there when the request was dropped or ran out of time,
  and ``run_map`` stops the tile and re-raises it in the caller;
* one compile per kernel variant: the first tile of a (map, model, integrator,
  precision) variant compiles its kernels under a lock, so that parallel tiles do
  not race to build the same module.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import warp as wp

from .. import devices
from ..devices import DeviceError
from ..engine import warm_up
from ..grid import Tile
from ..kernels.status import MapStatus, Status
from ..kernels.models import MODELS
from ..kernels.solvers import SOLVERS
from ..map_jobs import EnergyTile, FTLETile, PairTile
from ..maps import (MAP_KINDS, ColorScale, MapOptions, check_options, color_scale_from_range, compute_map,
                    energy_scale, job_factory, map_image, mirror_refusal)
from ..kinds import headline
from ..params import PRECISIONS, ParamError, RunParams
from ..progress import Progress
from ..render import COLORMAPS, colormap_lut, flip_bands_image
from ..tilestore import StoreError, TileStore, key_hash
from ..trajectory import advance_adaptive, energies, integrate, integrate_adaptive
from ..animate import arm_lengths
from ..map_jobs import device_model
from ..kernels.ensemble import make_advance_kernel, make_energy_kernel

__all__ = [
    "COLORMAPS", "DeviceError", "MAP_KINDS", "MODELS", "PRECISIONS", "ColorScale", "MapOptions",
    "ParamError", "RunParams", "PassData", "TileCancelled", "TileData", "TileRun", "TileTimeout", "assemble", "bands",
    "band_of_final", "first_of_final", "first_of_pass", "first_pixels", "sample_offset",
    "blank_png", "catalogue", "check", "compute_tile", "load_final", "mirror_partner", "partial_mode", "pass_png",
    "save_final",
    "ensure_compiled", "legend", "scale_from_overview", "resolve_devices", "tile_png", "trajectory",
    "trajectory_compiled",
]

#: Seconds one launch of a tile aims at: a dropped tile stops within about this long.
LAUNCH_SECONDS = 0.15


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
    """Compile and load ``kind``'s kernels for ``params`` on ``device`` once (a one-pixel job, one step)."""
    v = _variant(kind, params, options, device)
    if v in _compiled:
        return
    with _compile_lock:
        if v in _compiled:
            return
        # the engine's own warm-up: a one-pixel job of these params and options, one step (a run of
        # t_max = one step would be refused by an option that needs a longer run, a transient)
        warm_up(job_factory(kind, options), params, device)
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
        d["categories"] = [{"rgb": _rgb(c), "label": label} for _, c, label in mk.legend(params, own)]
    else:
        d["lut_rgb"] = [_rgb(c) for c in colormap_lut(scale.colormap)]
    return d


def _fields_by(mk) -> dict | None:
    """A kind's :attr:`~dpwarp.kinds.base.MapKind.explore_by` for the page: ``{"option":
    name, "fields": {value: [fields]}}``, or None where its fields depend on no option."""
    if not mk.explore_by:
        return None
    name, table = mk.explore_by
    return {"option": name, "fields": {v: list(f) for v, f in table}}


def _choices_by(mk) -> dict | None:
    """``{"option", "field", "choices": {value: [choice, ...]}}``: the choices of ``field`` for each
    value of ``option`` (:attr:`~dpwarp.kinds.base.MapKind.explore_choices_by`), or None."""
    if not mk.explore_choices_by:
        return None
    name, field, table = mk.explore_choices_by
    return {"option": name, "field": field, "choices": {v: list(c) for v, c in table}}


def catalogue() -> dict:
    """The choices the page offers: map kinds (each with its ``fields``, the options it may
    read, and ``fields_by``, which of them a map reads for the value of one of them, or
    None), models, every solver (``integrators``: name → ``{"description", "adaptive"}``),
    precisions, colour maps."""
    return {
        "maps": {k: {"title": m.title, "colormap": m.colormap, "scale": m.scale, "fields": list(m.explore_fields),
                     "fields_by": _fields_by(m), "choices_by": _choices_by(m)}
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

    A system of n ≠ 2 links (or the generated equations): the start is on the map's plane (the
    other angles at ``params.fixed``), integrated by its generated equations with any solver
    (an adaptive one as above).

    Returns JSON-able lists sampled ``frames`` + 1 times: ``t`` (time units), ``a``/``b``
    states (θ1..θn, ω1..ωn) of the start and the twin (rad, rad per time unit; continuous
    angles), ``energy_error`` |E − E0| / (max V − min V) of each, ``separation`` the
    Euclidean distance of the twins' angles, rad; ``lengths`` the arms relative to the
    first, ``axes`` the plane's coordinates (0-based); and from the map kernels themselves
    ``flip_time`` of each and the ``horizon`` (None where there is none within t_max);
    ``compile_seconds``: the seconds its kernels took to build first (None when this process
    had built them already; see :func:`trajectory_compiled`).
    """
    built = _build_trajectory(params, options, device)
    return {**_trajectory(params, options, th1, th2, t_end, frames, device), "compile_seconds": built}


def _chain_states(params: RunParams, options: MapOptions, th1: float, th2: float, t_end: float, frames: int,
                  device: str):
    """``(t, states (frames+1, 2, 2n), energy error (frames+1, 2))`` of a start on the plane of a
    system of n ≠ 2 links and its twin, by its generated equations: a constant-step solver's own
    step (:mod:`dpwarp.kernels.ensemble`, the tests' advance kernels), or an adaptive pair on the
    maps' driver (:func:`dpwarp.trajectory.advance_adaptive`) at ``params.rtol`` / ``atol``,
    restarted at each sample as the two-link click is.  The samples are every ``k`` steps of
    ``params.h`` (time units) in both cases, so the animation's frames are at the same times."""
    model = device_model(params)
    n = params.system.n
    i1, i2 = (a - 1 for a in params.plane)
    y = np.array([params.start_state(), params.start_state()])
    for row, a in zip(y, (th1, th1 + _twin_sign(th1, th2) * options.delta0)):
        row[i1], row[i2], row[n + i1], row[n + i2] = a, th2, params.omega1, params.omega2
    scalar = wp.float64 if params.precision == "float64" else wp.float32
    vec = wp.types.vector(2 * n, scalar)
    ys = wp.array(y.astype(np.float64 if scalar is wp.float64 else np.float32), dtype=vec, device=device)
    p = model.params_struct(params.system_values())
    adaptive = params.solver.adaptive
    advance = None if adaptive else make_advance_kernel(model, SOLVERS[params.integrator], scalar)
    h = params.h
    n_total = max(1, min(params.n_steps, math.ceil(t_end / h - 1e-9)))
    k = max(1, math.ceil(n_total / frames))
    states, t, done = [y], [0.0], 0
    while done < n_total:
        m = min(k, n_total - done)
        if adaptive:
            advance_adaptive(model, p, ys, m * h, params.integrator, params.rtol, params.atol, device)
        else:
            wp.launch(advance, dim=2, inputs=[p, scalar(h), m, ys], device=device)
        done += m
        states.append(ys.numpy().astype(np.float64))
        t.append(done * h)
    s = np.stack(states)
    y64 = wp.array(s.reshape(-1, 2 * n), dtype=wp.types.vector(2 * n, wp.float64), device=device)
    e = wp.zeros(y64.shape[0], dtype=wp.float64, device=device)
    wp.launch(make_energy_kernel(model, wp.float64), dim=y64.shape[0], inputs=[p, y64, e], device=device)
    e = e.numpy().reshape(len(t), 2)
    return t, s, np.abs(e - e[0]) / energy_scale(params, MapOptions(energy_scale="range"))


def _trajectory(params: RunParams, options: MapOptions, th1: float, th2: float, t_end: float, frames: int,
                device: str) -> dict:
    if not params.two_link or params.generated:
        return _trajectory_of(params, options, th1, th2, *_chain_states(params, options, th1, th2, t_end, frames, device),
                              device)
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
    return _trajectory_of(params, options, th1, th2, t, s, np.abs(e - e[0]) / scale, device)


def _trajectory_of(params: RunParams, options: MapOptions, th1: float, th2: float, t: list, s: np.ndarray,
                   err: np.ndarray, device: str) -> dict:
    """:func:`trajectory`'s answer from the times ``t``, the states ``s`` (frames+1, 2, 2n) of
    the start and its twin and their energy errors ``err`` (frames+1, 2)."""
    n = params.system.n
    sg = _twin_sign(th1, th2)
    h = params.h
    k = round(t[1] / h) if len(t) > 1 else 1
    if n == 2:
        sep = np.hypot(s[:, 0, 0] - s[:, 1, 0], s[:, 0, 1] - s[:, 1, 1])
    else:
        sep = np.sqrt(np.sum((s[:, 0, :n] - s[:, 1, :n]) ** 2, axis=-1))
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
        "lengths": [x / arm_lengths(params)[0] for x in arm_lengths(params)],
        "axes": [a - 1 for a in params.plane],
        "model": params.model,
    }


# ------------------------------------------------------------------------------------------
# progressive tiles: a tile's state kept between time slices

#: how a tile's state reads before t_max: ``decided`` (an event map: a pixel whose event
#: happened holds its final value, the others are undecided), ``so_far`` (the value up to
#: the time reached: FTLE, energy drift), None (no meaning before the end: the trust map)
PARTIAL_DECIDED, PARTIAL_SO_FAR = "decided", "so_far"

#: the fields of a tile's device state (``TileState``) that carry it from one launch to the
#: next: the system, the observer, status and steps; an adaptive pair's clock besides
_STATE_FIELDS = ("z", "ov", "status", "steps", "f", "t", "h", "err", "rejected", "rhs")


def _observer_tiles(job) -> list:
    """The :class:`~dpwarp.map_jobs.ObserverTile` runs of a tile job (a trust map has two: a
    :class:`~dpwarp.map_jobs.PairTile`)."""
    return [job.a, job.b] if isinstance(job, PairTile) else [job]


def partial_mode(job) -> str | None:
    """What a tile job's values mean before t_max (:data:`PARTIAL_DECIDED`, :data:`PARTIAL_SO_FAR`
    or None).  An event map's pixel is final once its status leaves ACTIVE (a flip, a
    separation: ``valid`` is not DONE); the FTLE of fixed steps so far is its log-growth at
    the last renormalisation over that time (slices end on renormalisations); the energy drift
    so far is the largest drift yet.  An adaptive FTLE (each pixel on its own clock) and the
    trust map (two runs compared at their ends) have no partial value."""
    if isinstance(job, FTLETile):
        return None if job.adaptive else PARTIAL_SO_FAR
    if isinstance(job, EnergyTile):
        return PARTIAL_SO_FAR
    if getattr(job, "valid", int(MapStatus.DONE)) != int(MapStatus.DONE):  # an event's status ends the pixel
        return PARTIAL_DECIDED
    return None


def step_alignment(job) -> int:
    """Steps a slice's end must be a multiple of: the FTLE's renormalisation period (its value
    so far is defined there), else 1."""
    if isinstance(job, FTLETile) and not job.adaptive:
        return max(1, int(job.options.renorm))
    return 1


@dataclasses.dataclass
class BandSnapshot:
    """A band of a tile as it stands: ``values`` float64 (rows, cols) in the map's units (NaN
    where no value; an undecided pixel of a ``decided`` map is NaN with status ACTIVE, of a
    ``so_far`` map its value so far), ``status`` int32 (rows, cols); None both while a map with
    no partial meaning is not finished.  ``steps_done`` global steps reached (0 … ``n_total``),
    ``finished`` (t_max reached or every pixel decided), ``pendulum_steps`` integrated so
    far in total, ``steps_now`` / ``seconds_now`` of the call that returned it."""

    tile: Tile
    values: np.ndarray | None
    status: np.ndarray | None
    steps_done: int
    n_total: int
    finished: bool
    pendulum_steps: int
    steps_now: int
    seconds_now: float
    partial: str | None
    device: str = ""
    target: int = 0

    @property
    def undecided_fraction(self) -> float:
        """Fraction of the band's pixels still ACTIVE (1.0 while the status is not shown, 0.0
        once finished): how much of its work is left, for the scheduler's order."""
        if self.finished:
            return 0.0
        if self.status is None:
            return 1.0
        return float(np.mean(self.status == int(Status.ACTIVE)))


#: the status a pixel is set aside with while the other pixels of its band run (never a code of a
#: kernel: the driver integrates ACTIVE pixels only and leaves every other pixel's state as it is)
PARKED = -2


def sample_offset(sample: int) -> int:
    """Row and column (mod ``sample``) of the pixels a tile's first picture shows: the pixel of each
    ``sample`` × ``sample`` block nearest its centre from above and left (1 for blocks of 4)."""
    return (sample - 1) // 2


def first_pixels(band: Tile, sample: int) -> tuple[np.ndarray, np.ndarray, Tile | None]:
    """``(rows, cols, tile)``: the band's rows and columns (int arrays, band-local) of the first
    picture of blocks ``sample`` × ``sample`` (:func:`sample_offset`), and where they sit in that
    picture (None when the band holds no such row)."""
    o = sample_offset(sample)
    rows = np.nonzero((np.arange(band.rows) + band.row0) % sample == o)[0]
    cols = np.nonzero((np.arange(band.cols) + band.col0) % sample == o)[0]
    if not (rows.size and cols.size):
        return rows, cols, None
    tile = Tile(band.index, (band.row0 + int(rows[0])) // sample, (band.col0 + int(cols[0])) // sample,
                rows.size, cols.size)
    return rows, cols, tile


class TileRun:
    """One band (a rectangle of rows) of a tile pass, advanced in slices on one device.

    The band is a tile job of :func:`dpwarp.maps.job_factory` (the engine's own, on
    :class:`~dpwarp.grid.Tile` ``band`` of the window ``params``); its state between slices
    is the job's device arrays (``TileState``: z, ov, status, steps, an adaptive clock) and
    its step index, so a band advanced in any number of slices, spilled to disk and restored
    between them, ends bit for bit as the one-shot run (the driver's launches may be cut
    anywhere: a pixel's arithmetic does not depend on where a launch ends).

    **The first picture at no cost** (:meth:`advance_first`): before the band's first slice,
    its pixels of every ``sample``-th row and column (:func:`sample_offset`) can run ahead
    alone, the others *parked* (status :data:`PARKED`, which the driver does not integrate):
    those pixels are a coarse picture of the tile, ``sample``² times fewer, that are the full
    pass's own pixels.  When the full pass is asked for, the first pixels are parked in turn at
    the step they reached (``first_step``), the others run from step 0 to it, and the band goes
    on whole (:meth:`advance`).  No pixel is integrated twice and each one's arithmetic is its
    own, so the pass ends bit for bit as the one-shot tile with the same pendulum-steps.
    ``phase`` is None (the whole band), ``"first"`` or ``"rest"`` (the others catching up).
    """

    def __init__(self, kind: str, params: RunParams, options: MapOptions, band: Tile, device: str, start: bool = True):
        ensure_compiled(kind, params, options, device)
        self.kind, self.params, self.options, self.band, self.device = kind, params, options, band, device
        self.job = job_factory(kind, options)(params, band, device)
        self.partial = partial_mode(self.job)
        self.align = step_alignment(self.job)
        self.finished = False
        self.chunk = 16
        self.phase: str | None = None
        self.sample = 0  # rows and columns of a block of the first picture (phases "first" and "rest")
        self.first_step = 0  # the step the first pixels reached (phase "rest")
        self.first_ended = False  # no first pixel is active any more (phase "first")
        self._held: list[np.ndarray] | None = None  # each observer run's statuses of its parked pixels (host)
        self._first_steps: list[int] = []  # each observer run's step index where the first pixels stopped
        self._first_picture: tuple | None = None  # (values, status) of the band when the first pixels stopped
        if start:
            self.job.start()

    @property
    def n_total(self) -> int:
        return self.job.n_total

    @property
    def steps_done(self) -> int:
        return self.job.steps_done

    @property
    def nbytes(self) -> int:
        """Bytes of the state kept between slices (device arrays, and the host arrays of a first picture)."""
        total = 0
        for o in _observer_tiles(self.job):
            for name in _STATE_FIELDS:
                a = getattr(o.state, name, None)
                if a is not None:
                    total += a.capacity
        for a in (self._held or []):
            total += a.nbytes
        for a in (self._first_picture or ()):
            total += 0 if a is None else a.nbytes
        return total

    def target_step(self, t: float) -> int:
        """The step a slice ending at time ``t`` (time units) stops at: ⌈t/h⌉ up to a multiple of
        :attr:`align`, at most n_total."""
        n = self.n_total
        k = min(n, max(1, math.ceil(t / self.params.h - 1e-9)))
        if self.align > 1 and k < n:
            k = min(n, -(-k // self.align) * self.align)
        return k

    # ---- launches ----------------------------------------------------------------------

    def _launches(self, target: int, cancel: threading.Event, t0: float, limit_s: float) -> bool:
        """Launches toward global step ``target`` until it is reached or ``limit_s`` seconds have
        passed since ``t0``; True when the run has ended (no pixel active, or n_total reached)."""
        job = self.job
        while job.steps_done < target:
            if cancel.is_set():
                raise TileCancelled()
            n = min(self.chunk, target - job.steps_done)
            end = job.steps_done + n
            if self.align > 1 and end < target:  # stop on a renormalisation: the value so far is defined there
                end = max(job.steps_done + self.align, end // self.align * self.align)
                n = min(end, target) - job.steps_done
            t = time.perf_counter()
            active = job.step(n)
            dt = time.perf_counter() - t
            if active == 0 or job.steps_done >= self.n_total:
                return True
            self.chunk = int(max(1, min(1 << 20, self.chunk * min(4.0, LAUNCH_SECONDS / max(dt, 1e-6)))))
            if time.perf_counter() - t0 > limit_s:
                break
        return False

    def advance(self, target: int, cancel: threading.Event, limit_s: float) -> tuple[int, float]:
        """Advance toward global step ``target`` in launches of about :data:`LAUNCH_SECONDS`
        until it is reached, every pixel is decided, or ``limit_s`` seconds have passed (the
        state stays where it got: the next call continues).  A band whose first pixels ran
        ahead (:meth:`advance_first`) first brings the others to them.  Raises
        :class:`TileCancelled` when ``cancel`` is set (after the launch in flight; the state is
        kept).  Returns the pendulum-steps integrated and the seconds taken."""
        t0 = time.perf_counter()
        before = self._pendulum_steps()
        target = min(int(target), self.n_total)
        if self.phase == "first":
            self._to_rest()
        if self.phase == "rest":
            caught_up = self._launches(self.first_step, cancel, t0, limit_s) or self.steps_done >= self.first_step
            if not caught_up:  # the limit came first: the next call goes on
                return self._pendulum_steps() - before, time.perf_counter() - t0
            self._merge()
            if self.finished or time.perf_counter() - t0 > limit_s:
                return self._pendulum_steps() - before, time.perf_counter() - t0
        if not self.finished and self._launches(target, cancel, t0, limit_s):
            self.finished = True
        return self._pendulum_steps() - before, time.perf_counter() - t0

    # ---- the first picture ---------------------------------------------------------------

    def first_mask(self, sample: int) -> np.ndarray:
        """bool (rows, cols): the band's pixels in the first picture of blocks ``sample`` × ``sample``
        (:func:`first_pixels`)."""
        rows, cols, _ = first_pixels(self.band, sample)
        mask = np.zeros((self.band.rows, self.band.cols), dtype=bool)
        mask[np.ix_(rows, cols)] = True
        return mask

    def advance_first(self, sample: int, target: int, cancel: threading.Event, limit_s: float) -> tuple[int, float]:
        """Advance the band's first pixels (blocks ``sample`` × ``sample``) toward ``target``, the
        others parked, as :meth:`advance` does the band.  A band already past its start (its full
        pass began without a first picture) advances whole: its first pixels are among its own; in
        phase ``"rest"`` the first pixels are where they stopped (nothing to do).  Returns the
        pendulum-steps integrated and the seconds taken."""
        target = min(int(target), self.n_total)
        if self.phase is None and not self.finished and self.steps_done == 0:
            self._park(self.first_mask(sample))
            self.phase, self.sample, self.first_ended = "first", sample, False
        if self.phase == "first":
            t0 = time.perf_counter()
            before = self._pendulum_steps()
            if not self.first_ended and self._launches(target, cancel, t0, limit_s):
                self.first_ended = True
            return self._pendulum_steps() - before, time.perf_counter() - t0
        if self.phase == "rest":
            return 0, 0.0
        return self.advance(target, cancel, limit_s)

    def _park(self, run: np.ndarray) -> None:
        """Set aside every pixel outside ``run`` (bool (rows, cols)): its status goes to the host
        and PARKED takes its place on the device."""
        self._held = []
        for o in _observer_tiles(self.job):
            st = o.state.status.numpy().copy()
            self._held.append(st)
            o.state.status.assign(np.where(run, st, PARKED).astype(np.int32))
            o._active = None  # the launch sizes of the refilling kernels follow the pixels active

    def _to_rest(self) -> None:
        """Phase "first" → "rest": the first pixels' picture kept, they are parked where they stopped,
        the others get their statuses back and their runs start again at step 0."""
        first = self.first_mask(self.sample)
        self._first_picture = self._first_values()
        self.first_step = self.steps_done
        obs = _observer_tiles(self.job)
        self._first_steps = [o.steps_done for o in obs]
        held = []
        for o, h in zip(obs, self._held):
            st = o.state.status.numpy().copy()
            held.append(st)
            o.state.status.assign(np.where(first, PARKED, h).astype(np.int32))
            o._step0, o._active = 0, None
        self._held = held
        self.phase = "rest"

    def _merge(self) -> None:
        """Phase "rest" → whole: the first pixels get their statuses back; every pixel is at
        ``first_step`` (or decided)."""
        first = self.first_mask(self.sample)
        for o, h, k in zip(_observer_tiles(self.job), self._held, self._first_steps):
            st = o.state.status.numpy()
            o.state.status.assign(np.where(first, h, st).astype(np.int32))
            o._step0, o._active = k, None
        self._held, self._first_picture, self._first_steps = None, None, []
        self.phase, self.sample, self.first_ended = None, 0, False
        if self.steps_done >= self.n_total or not any(
                (o.state.status.numpy() == int(Status.ACTIVE)).any() for o in _observer_tiles(self.job)):
            self.finished = True

    def _first_values(self) -> tuple:
        """``(values, status)`` of the band as it stands (as :meth:`snapshot`), with the values of
        a map without a partial meaning once its first pixels have all ended (phase "first")."""
        if self.phase == "first" and self.first_ended and self.partial is None:
            r = self.job.result()
            return r.values, r.status
        snap = self.snapshot()
        return snap.values, snap.status

    def first_snapshot(self, sample: int, steps_now: int = 0, seconds_now: float = 0.0) -> BandSnapshot:
        """The band's pixels of the first picture (blocks ``sample`` × ``sample``) as a
        :class:`BandSnapshot` of the ``res/sample`` picture (its ``tile`` in that picture's rows and
        columns): where they stopped in phase "rest", as they stand otherwise."""
        if self.phase == "rest":
            values, status = self._first_picture
            k, finished = self.first_step, self.first_step >= self.n_total or self.first_ended
        else:
            values, status = self._first_values()
            k = self.steps_done
            finished = self.finished or (self.phase == "first" and self.first_ended)
        rows, cols, tile = first_pixels(self.band, sample)
        if values is not None:
            values, status = values[rows][:, cols], status[rows][:, cols]
        return BandSnapshot(tile, values, status, k, self.n_total, bool(finished), self._pendulum_steps(),
                            steps_now, seconds_now, self.partial, self.device)

    def _pendulum_steps(self) -> int:
        return sum(int(o.state.steps.numpy().astype(np.int64).sum()) for o in _observer_tiles(self.job))

    def snapshot(self, steps_now: int = 0, seconds_now: float = 0.0) -> BandSnapshot:
        """The band as it stands (see :class:`BandSnapshot`); in phase "rest" its first pixels as
        they stopped."""
        job = self.job
        values = status = None
        if self.finished:
            r = job.result()
            values, status = r.values, r.status
        elif self.partial is not None:
            st, ov, _ = job.arrays()
            r = job.result()
            values, status = r.values, r.status
            if self.partial == PARTIAL_SO_FAR:
                active = st == int(Status.ACTIVE)
                if isinstance(job, FTLETile):
                    k = job.steps_done
                    so_far = ov[..., 0] / (k * job.params.h) if k > 0 else np.full(st.shape, np.nan)
                else:
                    so_far = job.value(ov)
                values = np.where(active, so_far, values)
            if self.phase == "rest" and self._first_picture[0] is not None:
                first = self.first_mask(self.sample)
                fv, fs = self._first_picture
                values = np.where(first[(...,) + (None,) * (values.ndim - 2)], fv, values)
                status = np.where(first, fs, status)
        return BandSnapshot(self.band, values, status, job.steps_done, self.n_total, self.finished,
                            self._pendulum_steps(), steps_now, seconds_now, self.partial, self.device)

    # ---- spilled to disk and back ---------------------------------------------------

    def save(self, path: Path, key_text: str) -> None:
        """Write the state to ``path`` (.npz, atomically: a temporary file renamed into place),
        with ``key_text`` to check on :meth:`restore`."""
        arrays = {"key": np.array(key_text), "finished": np.array(self.finished), "chunk": np.array(self.chunk),
                  "phase": np.array(self.phase or ""), "sample": np.array(self.sample),
                  "first_step": np.array(self.first_step), "first_ended": np.array(self.first_ended),
                  "first_steps": np.array(self._first_steps, dtype=np.int64)}
        for i, h in enumerate(self._held or []):
            arrays[f"held.{i}"] = h
        if self._first_picture is not None and self._first_picture[0] is not None:
            arrays["first_values"], arrays["first_status"] = self._first_picture
        for i, o in enumerate(_observer_tiles(self.job)):
            arrays[f"{i}.step0"] = np.array(o._step0, dtype=np.int64)
            arrays[f"{i}.active"] = np.array(-1 if o._active is None else o._active, dtype=np.int64)
            for name in _STATE_FIELDS:
                a = getattr(o.state, name, None)
                if a is not None:
                    arrays[f"{i}.{name}"] = a.numpy()
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    @classmethod
    def restore(cls, path: Path, key_text: str, kind: str, params: RunParams, options: MapOptions, band: Tile,
                device: str) -> "TileRun":
        """The run saved at ``path`` by :meth:`save`, on ``device``; ValueError when the file is
        not a state of ``key_text`` (another tile, or damaged)."""
        run = cls(kind, params, options, band, device, start=False)
        with np.load(path, allow_pickle=False) as d:
            if str(d["key"]) != key_text:
                raise ValueError(f"{path} holds the state of another tile")
            run.finished = bool(d["finished"])
            run.chunk = int(d["chunk"])
            run.phase = str(d["phase"]) or None
            run.sample, run.first_step = int(d["sample"]), int(d["first_step"])
            run.first_ended = bool(d["first_ended"])
            run._first_steps = [int(k) for k in d["first_steps"]]
            obs = _observer_tiles(run.job)
            if run.phase is not None:
                run._held = [d[f"held.{i}"] for i in range(len(obs))]
            if run.phase == "rest":
                run._first_picture = ((d["first_values"], d["first_status"]) if "first_values" in d.files
                                      else (None, None))
            for i, o in enumerate(obs):
                o._step0 = int(d[f"{i}.step0"])
                active = int(d[f"{i}.active"])
                o._active = None if active < 0 else active
                for name in _STATE_FIELDS:
                    a = getattr(o.state, name, None)
                    if a is not None:
                        a.assign(d[f"{i}.{name}"])
        return run


#: pixels a band has at least: a smaller one pays its lanes' tail (the last few pixels of a
#: band run with idle SIMD lanes) and its per-request bookkeeping more often than it gains
MIN_BAND_PIXELS = 8192


def bands(res: int, n: int, min_pixels: int = MIN_BAND_PIXELS) -> list[Tile]:
    """A ``res``² tile cut into at most ``n`` bands of whole rows, each of at least
    ``min_pixels`` pixels (one band for a small tile)."""
    n = max(1, min(n, res, res * res // max(1, min_pixels)))
    edges = [round(k * res / n) for k in range(n + 1)]
    return [Tile(k, edges[k], 0, edges[k + 1] - edges[k], res) for k in range(n)]


def band_of_final(final: "PassData", band: Tile, n_total: int) -> BandSnapshot:
    """The rows of ``band`` in a finished pass ``final`` as a finished :class:`BandSnapshot`
    (nothing computed: ``pendulum_steps``, ``steps_now`` and ``seconds_now`` 0)."""
    rs, cs = band.slices
    return BandSnapshot(band, final.values[rs, cs], final.status[rs, cs], n_total, n_total, True, 0, 0, 0.0,
                        final.partial, final.device, n_total)


def first_of_final(final: "PassData", band: Tile, sample: int, n_total: int) -> BandSnapshot:
    """The first-picture pixels (blocks ``sample`` × ``sample``) of ``band`` in a finished pass
    ``final`` as a finished :class:`BandSnapshot` of that picture (nothing computed)."""
    rows, cols, tile = first_pixels(band, sample)
    rs, cs = band.slices
    v, st = final.values[rs, cs][rows][:, cols], final.status[rs, cs][rows][:, cols]
    return BandSnapshot(tile, v, st, n_total, n_total, True, 0, 0, 0.0, final.partial, final.device, n_total)


def first_of_pass(final: "PassData", sample: int) -> "PassData":
    """The first picture (blocks ``sample`` × ``sample``, :func:`sample_offset`) of a finished pass:
    its pixels of every ``sample``-th row and column, final."""
    o = sample_offset(sample)
    return dataclasses.replace(final, values=final.values[o::sample, o::sample].copy(),
                               status=final.status[o::sample, o::sample].copy(), steps_now=0, seconds_now=0.0)


@dataclasses.dataclass
class PassData(TileData):
    """A tile pass (one tile at one resolution) as it stands, assembled from its bands.

    Beyond :class:`TileData`: ``t_reached`` the time every band has reached (time units),
    ``t_max``; ``done`` (every band finished: the values are final); ``undecided`` pixels
    still ACTIVE; ``partial`` as :func:`partial_mode`; ``shown`` False while a map with no
    partial meaning is unfinished (``values``/``status`` then hold nothing to draw);
    ``steps_now`` / ``seconds_now`` the work of the request that returned it; ``mirrored``:
    served as the point reflection of the tile (−θ1, −θ2)."""

    t_reached: float = 0.0
    t_max: float = 0.0
    done: bool = False
    undecided: int = 0
    partial: str | None = None
    shown: bool = True
    steps_now: int = 0
    seconds_now: float = 0.0
    mirrored: bool = False

    def reflected(self) -> "PassData":
        """The same pass read as its point mirror: pixel (i, j) ↦ (res−1−i, res−1−j)."""
        return dataclasses.replace(self, values=self.values[::-1, ::-1].copy(), status=self.status[::-1, ::-1].copy(),
                                   mirrored=not self.mirrored)


def assemble(parts: list[BandSnapshot], params: RunParams, device: str) -> PassData:
    """The pass of ``params.res``² from the snapshots of its bands (values (res, res) float64, or
    (res, res, k) for a map of k values a pixel)."""
    res = params.res
    h = params.h
    shown = all(p.values is not None for p in parts)
    # (a map of several values a pixel, the Lyapunov spectrum's, has them along a third axis)
    extra = parts[0].values.shape[2:] if shown else ()
    values = np.full((res, res) + extra, np.nan)
    status = np.zeros((res, res), dtype=np.int32)
    if shown:
        for p in parts:
            rs, cs = p.tile.slices
            values[rs, cs], status[rs, cs] = p.values, p.status
    done = all(p.finished for p in parts)
    reached = min(p.n_total if p.finished else p.steps_done for p in parts)
    n_total = parts[0].n_total
    t_reached = params.t_max if reached >= n_total else reached * h
    undecided = int((status == int(Status.ACTIVE)).sum()) if shown else res * res
    return PassData(values, status, sum(p.pendulum_steps for p in parts), max(p.seconds_now for p in parts), device,
                    t_reached=t_reached, t_max=params.t_max, done=done, undecided=0 if done else undecided,
                    partial=parts[0].partial, shown=shown or done, steps_now=sum(p.steps_now for p in parts),
                    seconds_now=max(p.seconds_now for p in parts))


#: BGR of the two greys that mark an undecided pixel (a checkerboard, so that it reads as
#: "no value yet" against any colour map and the black of "no flip by t_max")
UNDECIDED_BGR = ((92, 92, 92), (150, 150, 150))


def pass_png(kind: str, data: PassData, scale: ColorScale | None, render: str = "log") -> bytes:
    """PNG bytes of a pass: :func:`tile_png` of its values (``render`` as there), its undecided
    pixels (a ``decided`` map before its end) marked by a grey checkerboard."""
    img = flip_bands_image(data.values) if render == "bands" else map_image(kind, data.values, data.status, scale)
    if not data.done and data.partial == PARTIAL_DECIDED:
        mask = data.status == int(Status.ACTIVE)
        r, c = np.indices(mask.shape)
        dark = ((r + c) & 1) == 0
        img[mask & dark] = UNDECIDED_BGR[0]
        img[mask & ~dark] = UNDECIDED_BGR[1]
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def mirror_partner(kind: str, layer_params: RunParams, options: MapOptions, z: int, x: int, y: int):
    """``(x', y')`` of the tile whose pixels are this one's point reflection bit for bit, when the
    map of ``layer_params`` (the whole plane, centred on (0, 0)) is point-symmetric bit for bit
    (:func:`dpwarp.maps.mirror_refusal`), else None.  Tile (z, x, y) and (z, 2^z−1−x, 2^z−1−y)
    have centres ±(c1, c2) and the same pitch, and a pixel's start is computed as centre +
    offset × pitch with offsets that change sign exactly, so their starts are exact negations."""
    if mirror_refusal(kind, layer_params, options) is not None:
        return None
    n = 1 << z
    return n - 1 - x, n - 1 - y


def blank_png(res: int) -> bytes:
    """A fully transparent ``res``² PNG (the body of a pass that has nothing to draw yet)."""
    ok, buf = cv2.imencode(".png", np.zeros((res, res, 4), np.uint8))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _final_store(cache_dir: Path, kind: str, params: RunParams, options: MapOptions):
    key = store_key(kind, params, options)
    try:
        return TileStore.open(Path(cache_dir) / key_hash(key)[:32], key, params.res, tile_size=params.res)
    except StoreError:
        return None  # held by another process, or damaged: go without it


def load_final(cache_dir: Path, kind: str, params: RunParams, options: MapOptions) -> PassData | None:
    """The finished pass of ``params`` from the disk cache's one-tile store, or None."""
    store = _final_store(cache_dir, kind, params, options)
    if store is None:
        return None
    try:
        if store.missing():
            return None
        values, status, steps = store.load(0)
    except Exception:  # noqa: BLE001 - a damaged file: computed again
        return None
    finally:
        store.close()
    return PassData(values, status, steps, 0.0, "disk cache", from_store=True, t_reached=params.t_max,
                    t_max=params.t_max, done=True, partial=None)


def save_final(cache_dir: Path, kind: str, params: RunParams, options: MapOptions, data: PassData) -> None:
    """Keep a finished pass in the disk cache (a one-tile :class:`~dpwarp.tilestore.TileStore`)."""
    store = _final_store(cache_dir, kind, params, options)
    if store is None:
        return
    try:
        store.save(Tile(0, 0, 0, params.res, params.res), data.values, data.status, data.steps, data.device)
    except OSError:
        pass  # a full disk: the tile stays in memory only
    finally:
        store.close()
