"""Sensitivity maps on the (θ1, θ2) grid — FTLE, predictability horizon, energy drift,
numerical trust — as tile jobs for :func:`dpwarp.engine.run_map`, and the registry of
every map kind dpwarp draws (the flip-time map included).

Each job follows :class:`~dpwarp.flipmap.FlipTile`: arrays on the device in
``__init__``, ``start()``, ``step(n) -> active`` (synchronises), ``steps_done``,
``result() -> TileResult`` (``values`` float64 (rows, cols), ``status`` int32 with
:class:`~dpwarp.kernels.status.Status` / :class:`~dpwarp.kernels.divergence.MapStatus`
codes, ``steps`` = pendulum-steps).  The map-specific settings are a
:class:`MapOptions`; :func:`job_factory` binds them into the engine's
``(params, tile, device)`` factory.

Map values (NaN wherever the status says the value is not defined):

``ftle``     largest finite-time Lyapunov exponent λ(t_max) = ln(‖v(T)‖/‖v(0)‖)/T,
             1/(time unit); tangent method (default) or renormalised twin.
``horizon``  first time a twin started ``delta0`` rad away (in θ1) is more than ``tol``
             rad away in (θ1, θ2) (time units); NaN = still within tol at t_max.
``energy``   max over the run of |E(t) − E(0)| / scale: ``range`` scale = max V − min V
             = 2(d + e) (dimensionless), ``absolute`` = 1 (the model's energy unit).
``trust``    |Δ| between the run at dt and at dt/2 (or fp32 vs fp64): flip times (time
             units, where both flipped) or final angles (rad, torus distance); the status
             is the mask (TRUSTED… / UNTRUSTED…).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable

import numpy as np
import warp as wp

from .engine import MapResult, TileResult, run_map
from .flipmap import SCALARS, FlipTile, flip_energy_bound, flip_job, pendulum_params
from .grid import Tile, tile_grid
from .kernels.divergence import (
    TWIN_OUTWARD,
    TWIN_PLUS,
    MapStatus,
    make_energy_kernels,
    make_ftle_kernels,
    make_horizon_kernels,
    make_trust_kernels,
    make_twin_ftle_kernels,
    make_twin_start,
)
from .kernels.embedded import EMBEDDED
from .kernels.integrators import INTEGRATORS
from .kernels.models import MODELS
from .kernels.status import Status
from .params import ParamError, RunParams
from .render import flip_time_image, scalar_to_bgr

FTLE_METHODS = ("tangent", "twin")
TWIN_OFFSETS = ("outward", "plus")
ENERGY_SCALES = ("range", "absolute")
TRUST_ON = ("flip", "state")
TRUST_REFS = ("halfdt", "fp64")

#: Largest growth exponent assumed between renormalisations (λ · renorm · dt must keep ‖v‖ finite).
_LAMBDA_BOUND = 10.0
_MAX_RENORM_TIME = {"float64": 700.0 / _LAMBDA_BOUND / 2.0, "float32": 88.0 / _LAMBDA_BOUND / 2.0}
#: A twin offset must be at least this many ulps of π in the state's precision (offset
#: rounding then changes it by < 1/2048 relative).
_DELTA0_ULPS = 1024


@dataclasses.dataclass(frozen=True)
class MapOptions:
    """Settings of the sensitivity maps (each has the command-line option in brackets).

    ``delta0`` [--delta0] twin offset in θ1, rad (horizon, twin FTLE).
    ``tol`` [--tol] horizon tolerance in angle space, rad, δ0 < tol < π.
    ``renorm`` [--renorm] FTLE renormalisation period, steps (≥ 1).
    ``ftle_method`` [--ftle-method] ``tangent`` (variational equations) or ``twin``.
    ``twin_offset`` [--twin-offset] ``outward`` (mirror-symmetric) or ``plus`` (+δ0 everywhere).
    ``energy_scale`` [--energy-scale] ``range`` (max V − min V) or ``absolute``.
    ``trust_on`` [--trust-on] compare ``flip`` times or the final ``state``.
    ``trust_ref`` [--trust-ref] reference run: ``halfdt`` (dt/2, same precision) or
    ``fp64`` (same dt in float64; needs --precision float32).
    ``trust_tol`` [--trust-tol] agreement tolerance: time units (flip) or rad (state).
    """

    delta0: float = 1e-9
    tol: float = 1e-2
    renorm: int = 10
    ftle_method: str = "tangent"
    twin_offset: str = "outward"
    energy_scale: str = "range"
    trust_on: str = "flip"
    trust_ref: str = "halfdt"
    trust_tol: float = 1e-3

    def __post_init__(self):
        for name, choices in (("ftle_method", FTLE_METHODS), ("twin_offset", TWIN_OFFSETS),
                              ("energy_scale", ENERGY_SCALES), ("trust_on", TRUST_ON), ("trust_ref", TRUST_REFS)):
            if getattr(self, name) not in choices:
                raise ParamError(_opt(name), f"unknown value {getattr(self, name)!r}; choose from {', '.join(choices)}")
        for name in ("delta0", "tol", "trust_tol"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x <= 0:
                raise ParamError(_opt(name), f"must be a finite number > 0, got {x!r}")
            object.__setattr__(self, name, float(x))
        if self.tol >= math.pi:
            raise ParamError("--tol", f"must be below π (angle-space distance), got {self.tol!r}")
        if self.delta0 >= self.tol:
            raise ParamError("--delta0", f"twin offset {self.delta0!r} rad must be smaller than --tol {self.tol!r} rad")
        if isinstance(self.renorm, bool) or not isinstance(self.renorm, (int, np.integer)) or self.renorm < 1:
            raise ParamError("--renorm", f"must be a whole number of steps ≥ 1, got {self.renorm!r}")
        object.__setattr__(self, "renorm", int(self.renorm))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _opt(field: str) -> str:
    return "--" + field.replace("_", "-")


def check_options(kind: str, params: RunParams, options: MapOptions) -> None:
    """Cross-checks of ``options`` against ``params`` for map ``kind``; raises ParamError."""
    if kind not in MAP_KINDS:
        raise ParamError("--map", f"unknown map {kind!r}; choose from {', '.join(MAP_KINDS)}")
    if kind not in ("flip", "trust") and params.integrator in EMBEDDED:
        raise ParamError("--integrator", f"{params.integrator} (adaptive) computes --map flip and trust; "
                         f"the {kind} map takes a fixed-step integrator ({', '.join(INTEGRATORS)})")
    if kind == "trust" and params.integrator in EMBEDDED and options.trust_on != "flip":
        raise ParamError("--trust-on", "adaptive integrators judge flip times (--trust-on flip)")
    uses_twin = kind == "horizon" or (kind == "ftle" and options.ftle_method == "twin")
    if uses_twin:
        eps = float(np.finfo(np.float32 if params.precision == "float32" else np.float64).eps)
        need = _DELTA0_ULPS * eps * math.pi
        if options.delta0 < need:
            raise ParamError("--delta0", f"{options.delta0:g} rad is too small for {params.precision} states "
                             f"(at least {need:.1e} rad, {_DELTA0_ULPS} ulps of π); raise it or use --precision float64")
    if kind == "ftle":
        span = options.renorm * params.h
        limit = _MAX_RENORM_TIME[params.precision]
        if span > limit:
            raise ParamError("--renorm", f"{options.renorm} steps of {params.h:g} = {span:g} time units between "
                             f"renormalisations may overflow {params.precision}; keep it ≤ {limit:g}")
    if kind == "trust" and options.trust_ref == "fp64" and params.precision != "float32":
        raise ParamError("--trust-ref", "fp64 compares a float32 run with float64; it needs --precision float32")


# ------------------------------------------------------------------------------------------
# tile jobs


class _Job:
    """Shared plumbing: the tile, device, physical constants and the active counter."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options: MapOptions):
        self.params = params
        self.tile = tile
        self.device = device
        self.options = options
        self.scalar = SCALARS[params.precision]
        self.vec = wp.types.vector(4, self.scalar)
        self.shape = (tile.rows, tile.cols)
        self.p = pendulum_params(params)
        self.model = MODELS[params.model]
        self.integrator = INTEGRATORS[params.integrator]
        self.n_total = params.n_steps
        self.status = wp.empty(self.shape, dtype=wp.int32, device=device)
        self.steps = wp.empty(self.shape, dtype=wp.int32, device=device)
        self.active = wp.zeros(1, dtype=wp.int32, device=device)
        self._step0 = 0

    def _empty(self, dtype):
        return wp.empty(self.shape, dtype=dtype, device=self.device)

    @property
    def steps_done(self) -> int:
        return self._step0

    def _launch(self, kernel, inputs):
        wp.launch(kernel, dim=self.shape, inputs=inputs, device=self.device)

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._step0))
        self.active.zero_()
        self._advance(n)
        self._step0 += n
        return int(self.active.numpy()[0])

    def _steps(self) -> int:
        return int(self.steps.numpy().astype(np.int64).sum())


class FTLETile(_Job):
    """FTLE by the tangent equations. Arrays (rows, cols): ``y``, ``v`` vector(4, precision),
    ``growth`` float64 (accumulated ln ‖v‖), ``status``, ``steps`` int32."""

    def __init__(self, params, tile, device, options=MapOptions()):
        super().__init__(params, tile, device, options)
        self.start_kernel, self.advance_kernel = make_ftle_kernels(self.model, self.integrator, self.scalar)
        self.y = self._empty(self.vec)
        self.v = self._empty(self.vec)
        self.growth = self._empty(wp.float64)

    def start(self) -> None:
        self._launch(self.start_kernel, [tile_grid(self.params, self.tile), self.y, self.v, self.growth,
                                         self.status, self.steps])
        self._step0 = 0

    def _advance(self, n):
        self._launch(self.advance_kernel, [self.p, self.scalar(self.params.h), self._step0, n, self.n_total,
                                           self.options.renorm, self.y, self.v, self.growth, self.status,
                                           self.steps, self.active])

    def result(self) -> TileResult:
        status = self.status.numpy()
        lam = self.growth.numpy() / (self.n_total * self.params.h)
        return TileResult(np.where(status == MapStatus.DONE, lam, np.nan), status, self._steps())


class _TwinJob(_Job):
    def __init__(self, params, tile, device, options):
        super().__init__(params, tile, device, options)
        self.twin_start = make_twin_start(self.scalar)
        self.y = self._empty(self.vec)
        self.yt = self._empty(self.vec)
        self.dist = self._empty(wp.float64)

    def start(self) -> None:
        mode = TWIN_OUTWARD if self.options.twin_offset == "outward" else TWIN_PLUS
        self._launch(self.twin_start, [tile_grid(self.params, self.tile), self.options.delta0, mode,
                                       self.y, self.yt, self.dist, self.status, self.steps])
        self._step0 = 0


class TwinFTLETile(_TwinJob):
    """FTLE from a twin ``delta0`` away, pulled back every ``renorm`` steps (cross-check)."""

    def __init__(self, params, tile, device, options=MapOptions()):
        super().__init__(params, tile, device, options)
        self.advance_kernel = make_twin_ftle_kernels(self.model, self.integrator, self.scalar)
        self.growth = wp.zeros(self.shape, dtype=wp.float64, device=device)

    def start(self) -> None:
        super().start()
        self.growth.zero_()

    def _advance(self, n):
        self._launch(self.advance_kernel, [self.p, self.scalar(self.params.h), self.options.delta0, self._step0, n,
                                           self.n_total, self.options.renorm, self.y, self.yt, self.dist,
                                           self.growth, self.status, self.steps, self.active])

    def result(self) -> TileResult:
        status = self.status.numpy()
        lam = self.growth.numpy() / (self.n_total * self.params.h)
        return TileResult(np.where(status == MapStatus.DONE, lam, np.nan), status, self._steps())


class HorizonTile(_TwinJob):
    """Predictability horizon: ``t_sep`` float64 (time units) where the twin left ``tol``."""

    def __init__(self, params, tile, device, options=MapOptions()):
        super().__init__(params, tile, device, options)
        self.advance_kernel = make_horizon_kernels(self.model, self.integrator, self.scalar)
        self.t_sep = wp.zeros(self.shape, dtype=wp.float64, device=device)

    def _advance(self, n):
        self._launch(self.advance_kernel, [self.p, self.scalar(self.params.h), self.options.tol, self._step0, n,
                                           self.n_total, self.y, self.yt, self.t_sep, self.status, self.steps,
                                           self.active])

    def result(self) -> TileResult:
        status = self.status.numpy()
        t = self.t_sep.numpy()
        return TileResult(np.where(status == MapStatus.SEPARATED, t, np.nan), status, self._steps())


def energy_scale(params: RunParams, options: MapOptions) -> float:
    """Energy scale of the drift map (model energy unit): ``range`` = max V − min V = 2(d + e)
    in the integration's units; ``absolute`` = 1."""
    if options.energy_scale == "absolute":
        return 1.0
    _, _, _, d, e = MODELS[params.model].host_coefficients(*params.physical_constants())
    return 2.0 * (d + e)


class EnergyTile(_Job):
    """Energy drift: ``drift`` float64 = max |E(t) − E(0)| (model energy unit), divided by
    :func:`energy_scale` in the result."""

    def __init__(self, params, tile, device, options=MapOptions()):
        super().__init__(params, tile, device, options)
        self.start_kernel, self.advance_kernel = make_energy_kernels(self.model, self.integrator, self.scalar)
        self.y = self._empty(self.vec)
        self.e0 = self._empty(wp.float64)
        self.drift = self._empty(wp.float64)

    def start(self) -> None:
        self._launch(self.start_kernel, [tile_grid(self.params, self.tile), self.p, self.y, self.e0, self.drift,
                                         self.status, self.steps])
        self._step0 = 0

    def _advance(self, n):
        self._launch(self.advance_kernel, [self.p, self.scalar(self.params.h), self._step0, n, self.n_total,
                                           self.y, self.e0, self.drift, self.status, self.steps, self.active])

    def result(self) -> TileResult:
        status = self.status.numpy()
        d = self.drift.numpy() / energy_scale(self.params, self.options)
        return TileResult(np.where(status == MapStatus.DONE, d, np.nan), status, self._steps())


class TrustTile(_Job):
    """Numerical trust: run A (the map's own dt and precision) against run B (dt/2, or
    float64 at the same dt), per pixel; see :func:`~dpwarp.kernels.divergence.make_trust_kernels`."""

    def __init__(self, params, tile, device, options=MapOptions()):
        super().__init__(params, tile, device, options)
        if options.trust_ref == "fp64":
            self.scalar_b, self.sub_b = wp.float64, 1
        else:
            self.scalar_b, self.sub_b = self.scalar, 2
        self.on_state = options.trust_on == "state"
        self.start_kernel, self.advance_kernel = make_trust_kernels(
            self.model, self.integrator, self.scalar, self.scalar_b, self.sub_b, self.on_state
        )
        self.ya = self._empty(self.vec)
        self.yb = self._empty(wp.types.vector(4, self.scalar_b))
        self.ta = self._empty(wp.float64)
        self.tb = self._empty(wp.float64)
        self.flags = self._empty(wp.int32)

    def start(self) -> None:
        e_flip = float("-inf") if self.on_state else flip_energy_bound(self.params)
        self._launch(self.start_kernel, [tile_grid(self.params, self.tile), self.p, e_flip, self.ya, self.yb,
                                         self.ta, self.tb, self.flags, self.status, self.steps])
        self._step0 = 0

    def _advance(self, n):
        h = self.params.h
        self._launch(self.advance_kernel, [self.p, self.scalar(h), self.scalar_b(h / self.sub_b),
                                           self.options.trust_tol, self._step0, n, self.n_total, self.ya, self.yb,
                                           self.ta, self.tb, self.flags, self.status, self.steps, self.active])

    def result(self) -> TileResult:
        status = self.status.numpy()
        ta = self.ta.numpy()
        if self.on_state:
            diff = ta
        else:
            diff = np.abs(ta - self.tb.numpy())
        compared = (status == MapStatus.TRUSTED) | (status == MapStatus.UNTRUSTED)
        return TileResult(np.where(compared, diff, np.nan), status, self._steps())


# ------------------------------------------------------------------------------------------
# the registry


TRUSTED_CODES = (int(MapStatus.TRUSTED), int(MapStatus.TRUSTED_NO_FLIP), int(Status.LOW_ENERGY))

#: Categorical colours of the trust mask (BGR) and their legend labels (ASCII, for OpenCV).
TRUST_PALETTE = (
    (int(MapStatus.TRUSTED), (90, 170, 40), "trusted: same flip/state"),
    (int(MapStatus.TRUSTED_NO_FLIP), (200, 225, 185), "trusted: no flip in either"),
    (int(Status.LOW_ENERGY), (235, 235, 235), "trusted: energy too low to flip"),
    (int(MapStatus.UNTRUSTED), (60, 40, 215), "untrusted: results differ"),
    (int(MapStatus.UNTRUSTED_ONE_FLIP), (0, 150, 255), "untrusted: only one run flipped"),
    (int(Status.NONFINITE), (0, 0, 0), "non-finite state"),
)


def time_label(params: RunParams) -> str:
    return params.time_unit_label


@dataclasses.dataclass(frozen=True)
class MapKind:
    """One kind of map: how to compute it and how to show it.

    ``job(options)`` gives the engine's ``(params, tile, device)`` factory.
    ``units(params, options)`` is the value unit (ASCII), ``quantity`` a short name for
    colourbars, ``scale`` ``linear`` / ``log`` / ``categorical``, ``colormap`` the default.
    """

    name: str
    title: str
    quantity: str
    job: Callable[[MapOptions], Callable]
    units: Callable[[RunParams, MapOptions], str]
    nan_means: str
    scale: str
    colormap: str
    missing_color: tuple[int, int, int]
    status_enum: tuple = ()
    missing_label: str = ""  #: short legend text for NaN pixels (ASCII)


def job_factory(kind: str, options: MapOptions = MapOptions()):
    """``(params, tile, device) -> job`` for map ``kind`` with ``options``."""
    return MAP_KINDS[kind].job(options)


def _bind(cls):
    return lambda options: functools.partial(cls, options=options)


def _trust_job(options):
    def job(params, tile, device):
        if params.integrator in EMBEDDED:  # rtol against rtol/10 (or float64 at the same rtol)
            from .adaptive import AdaptiveTrustTile

            return AdaptiveTrustTile(params, tile, device, options=options)
        return TrustTile(params, tile, device, options=options)

    return job


def _ftle_job(options):
    return functools.partial(TwinFTLETile if options.ftle_method == "twin" else FTLETile, options=options)


MAP_KINDS: dict[str, MapKind] = {
    k.name: k
    for k in (
        MapKind("flip", "flip time", "flip time", lambda options: flip_job, lambda p, o: time_label(p),
                "no flip within t_max (or energy too low to ever flip)", "log", "viridis", (0, 0, 0),
                tuple(Status), "no flip by t_max"),
        MapKind("ftle", "finite-time Lyapunov exponent", "lambda", _ftle_job, lambda p, o: "1/" + time_label(p),
                "state or tangent became non-finite", "linear", "inferno", (255, 255, 255),
                (Status.ACTIVE, Status.NONFINITE, MapStatus.DONE), "non-finite"),
        MapKind("horizon", "predictability horizon", "horizon", _bind(HorizonTile), lambda p, o: time_label(p),
                "twin still within tol at t_max (or non-finite)", "log", "viridis", (215, 215, 215),
                (Status.ACTIVE, Status.NONFINITE, MapStatus.SEPARATED, MapStatus.NOT_SEPARATED), "> t_max"),
        MapKind("energy", "energy drift", "max|E-E0|", _bind(EnergyTile),
                lambda p, o: "maxV-minV" if o.energy_scale == "range" else "energy unit",
                "state became non-finite", "log", "magma", (255, 255, 255),
                (Status.ACTIVE, Status.NONFINITE, MapStatus.DONE), "non-finite"),
        MapKind("trust", "numerical trust", "trust", _trust_job,
                lambda p, o: (time_label(p) if o.trust_on == "flip" else "rad"),
                "not compared (no flip in one or both runs, low energy, or non-finite)", "categorical", "", (0, 0, 0),
                (Status.ACTIVE, Status.LOW_ENERGY, Status.NONFINITE, MapStatus.TRUSTED, MapStatus.TRUSTED_NO_FLIP,
                 MapStatus.UNTRUSTED, MapStatus.UNTRUSTED_ONE_FLIP)),
    )
}


def compute_map(kind: str, params: RunParams, options: MapOptions = MapOptions(), device: str | None = "auto",
                **kw) -> MapResult:
    """Map ``kind`` of ``params``: ``values[i, j]`` float64 in :func:`MapKind.units` (NaN where
    the status says so), ``status`` int32.  Keyword arguments go to :func:`dpwarp.engine.run_map`."""
    check_options(kind, params, options)
    return run_map(params, job_factory(kind, options), device, description=f"{kind} map", **kw)


def trusted_mask(status: np.ndarray) -> np.ndarray:
    """Boolean mask (same shape) of the pixels a trust map marks as trusted."""
    return np.isin(status, TRUSTED_CODES)


# ------------------------------------------------------------------------------------------
# colour scales and images


@dataclasses.dataclass(frozen=True)
class ColorScale:
    """How values become colours: ``lo``/``hi`` in the map's units, ``log`` (base 10)."""

    lo: float
    hi: float
    log: bool
    colormap: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def color_scale(kind: str, maps: list[np.ndarray], params: RunParams, colormap: str | None = None) -> ColorScale:
    """A colour scale for ``kind`` that fits every map of ``maps`` (so panels compare).

    flip: log, [smallest flip time, t_max]; ftle: linear, [min(0, 0.5th percentile),
    99.5th percentile]; horizon: log, [max(smallest, step), t_max]; energy: log,
    [max(0.5th percentile of positive values, 1e-18), largest]; trust: categorical.
    """
    mk = MAP_KINDS[kind]
    cmap = colormap or mk.colormap
    finite = np.concatenate([m[np.isfinite(m)].ravel() for m in maps]) if maps else np.empty(0)
    if kind == "flip":
        lo = float(finite.min()) if finite.size else params.t_max * 1e-4
        lo = max(min(lo, params.t_max * 0.999), params.t_max * 1e-6)
        return ColorScale(lo, params.t_max, True, cmap)
    if kind == "ftle":
        if not finite.size:
            return ColorScale(0.0, 1.0, False, cmap)
        lo = min(0.0, float(np.percentile(finite, 0.5)))
        hi = float(np.percentile(finite, 99.5))
        return ColorScale(lo, hi if hi > lo else lo + 1.0, False, cmap)
    if kind == "horizon":
        lo = float(finite.min()) if finite.size else params.h
        lo = max(min(lo, params.t_max * 0.999), params.h * 1e-3)
        return ColorScale(lo, params.t_max, True, cmap)
    if kind == "energy":
        pos = finite[finite > 0]
        if not pos.size:
            return ColorScale(1e-18, 1e-17, True, cmap)
        lo = max(float(np.percentile(pos, 0.5)), 1e-18)
        hi = float(pos.max())
        return ColorScale(lo, hi if hi > lo * 1.0001 else lo * 10.0, True, cmap)
    return ColorScale(0.0, 1.0, False, "")


def color_scale_from_range(kind: str, lo: float | None, hi: float | None, params: RunParams,
                           colormap: str | None = None) -> ColorScale:
    """A colour scale for ``kind`` from the smallest and largest finite value only (None: no
    finite value), for maps assembled tile by tile: flip/horizon log [lo, t_max]; ftle
    linear [min(0, lo), hi]; energy log [max(lo, hi·1e-12, 1e-18), hi]; trust categorical."""
    mk = MAP_KINDS[kind]
    cmap = colormap or mk.colormap
    if kind == "trust":
        return ColorScale(0.0, 1.0, False, "")
    if kind in ("flip", "horizon"):
        floor = params.t_max * 1e-6 if kind == "flip" else params.h * 1e-3
        first = lo if lo is not None else (params.t_max * 1e-4 if kind == "flip" else params.h)
        return ColorScale(max(min(first, params.t_max * 0.999), floor), params.t_max, True, cmap)
    if lo is None or hi is None:
        return ColorScale(0.0, 1.0, False, cmap) if kind == "ftle" else ColorScale(1e-18, 1e-17, True, cmap)
    if kind == "ftle":
        a = min(0.0, lo)
        return ColorScale(a, hi if hi > a else a + 1.0, False, cmap)
    a = max(lo, hi * 1e-12, 1e-18)
    return ColorScale(a, hi if hi > a * 1.0001 else a * 10.0, True, cmap)


def categorical_image(status: np.ndarray, palette=TRUST_PALETTE, other=(128, 128, 128)) -> np.ndarray:
    """(rows, cols, 3) uint8 BGR: each status code in its palette colour, unknown codes grey."""
    img = np.empty(status.shape + (3,), dtype=np.uint8)
    img[:] = other
    for code, color, _ in palette:
        img[status == code] = color
    return img


def map_image(kind: str, values: np.ndarray, status: np.ndarray, scale: ColorScale,
              missing_color: tuple[int, int, int] | None = None) -> np.ndarray:
    """The plain map image of ``kind`` (one image pixel per map pixel, BGR uint8)."""
    mk = MAP_KINDS[kind]
    miss = mk.missing_color if missing_color is None else missing_color
    if kind == "trust":
        return categorical_image(status)
    if kind == "flip":
        return flip_time_image(values, scale.hi, scale.colormap, never_color=miss, t_min=scale.lo)
    return scalar_to_bgr(values, scale.lo, scale.hi, scale.colormap, log=scale.log, missing_color=miss)


def status_counts(kind: str, status: np.ndarray) -> dict[str, int]:
    """``{code name (lower case): pixel count}`` for every code ``kind`` can produce."""
    return {s.name.lower(): int((status == int(s)).sum()) for s in MAP_KINDS[kind].status_enum}


def describe(kind: str, params: RunParams, options: MapOptions) -> dict:
    """What the values of a ``kind`` map mean, for the JSON beside it."""
    mk = MAP_KINDS[kind]
    d = {
        "map": kind,
        "title": mk.title,
        "map_units": mk.units(params, options),
        "map_dtype": "float64",
        "map_nan_means": mk.nan_means,
        "status_codes": {s.name.lower(): int(s) for s in mk.status_enum},
    }
    if kind == "ftle":
        d["method"] = options.ftle_method
        d["definition"] = ("largest finite-time Lyapunov exponent ln(|v(T)|/|v(0)|)/T, T = t_max, v(0) = d(theta1), "
                           "Euclidean norm of (d theta1, d theta2, d omega1, d omega2) in integration units")
        d["renorm_steps"] = options.renorm
        if options.ftle_method == "twin":
            d["delta0_rad"] = options.delta0
    elif kind == "horizon":
        d["definition"] = ("first time the twin started delta0 away in theta1 is more than tol away in "
                           "(theta1, theta2) (Euclidean, continuous angles)")
        d["delta0_rad"] = options.delta0
        d["tol_rad"] = options.tol
        d["twin_offset"] = options.twin_offset
    elif kind == "energy":
        d["definition"] = "max over the run of |E(t) - E(0)| / scale, E in float64 after every step"
        d["energy_scale"] = options.energy_scale
        d["energy_scale_value"] = energy_scale(params, options)
        d["energy_scale_means"] = ("max V - min V = 2(d + e) of the model" if options.energy_scale == "range"
                                   else "1 (model energy unit)")
    elif kind == "trust":
        d["definition"] = ("run at dt vs " + ("dt/2" if options.trust_ref == "halfdt" else "float64 at the same dt")
                           + (": |flip time difference|" if options.trust_on == "flip" else
                              ": torus distance of the final (theta1, theta2)"))
        d["trust_on"] = options.trust_on
        d["trust_ref"] = options.trust_ref
        d["trust_tol"] = options.trust_tol
        d["trusted_codes"] = list(TRUSTED_CODES)
        d["palette_bgr"] = {label: list(color) for _, color, label in TRUST_PALETTE}
    return d


# ------------------------------------------------------------------------------------------
# command-line options shared by flipmap --map and atlas


def add_map_arguments(parser, with_map: bool = True) -> None:
    """Add the sensitivity-map options (and ``--map`` if ``with_map``) to an argparse parser."""
    from .cli.common import finite_float

    g = parser.add_argument_group("sensitivity maps (--map ftle|horizon|energy|trust)")
    if with_map:
        g.add_argument("--map", choices=tuple(MAP_KINDS), default="flip",
                       help="flip: flip time; ftle: largest finite-time Lyapunov exponent (1/time unit); horizon: "
                       "time until a twin --delta0 away leaves --tol; energy: max energy error / scale; trust: "
                       "where dt and dt/2 (or fp32 and fp64) agree. Default %(default)s")
    d = MapOptions()
    g.add_argument("--delta0", type=finite_float, default=d.delta0,
                   help="twin offset in theta1, rad (horizon, --ftle-method twin; default %(default)g). For the twin "
                   "FTLE 1e-7 is more accurate: below it, rounding of the states is a visible part of the separation "
                   "on fast-turning starts (measured: |lambda error| up to 7e-3 at 1e-9, 5e-5 at 1e-7)")
    g.add_argument("--tol", type=finite_float, default=d.tol,
                   help="horizon tolerance: angle-space distance in rad, delta0 < tol < pi (default %(default)g)")
    g.add_argument("--renorm", type=int, default=d.renorm,
                   help="FTLE renormalisation period in steps (default %(default)s)")
    g.add_argument("--ftle-method", choices=FTLE_METHODS, default=d.ftle_method,
                   help="tangent: variational equations (exact Jacobian); twin: renormalised twin (default %(default)s)")
    g.add_argument("--twin-offset", choices=TWIN_OFFSETS, default=d.twin_offset,
                   help="outward: twin moved away from theta1 = 0 (mirror-symmetric map); plus: +delta0 everywhere "
                   "(default %(default)s)")
    g.add_argument("--energy-scale", choices=ENERGY_SCALES, default=d.energy_scale,
                   help="range: divide by max V - min V = 2(d+e); absolute: model energy unit (default %(default)s)")
    g.add_argument("--trust-on", choices=TRUST_ON, default=d.trust_on,
                   help="compare the flip times or the final state (default %(default)s)")
    g.add_argument("--trust-ref", choices=TRUST_REFS, default=d.trust_ref,
                   help="halfdt: against dt/2 in the same precision; fp64: float32 run against float64 at the same "
                   "dt (default %(default)s)")
    g.add_argument("--trust-tol", type=finite_float, default=d.trust_tol,
                   help="agreement tolerance: time units (--trust-on flip) or rad (state) (default %(default)g)")


def options_from_args(a) -> MapOptions:
    return MapOptions(delta0=a.delta0, tol=a.tol, renorm=a.renorm, ftle_method=a.ftle_method,
                      twin_offset=a.twin_offset, energy_scale=a.energy_scale, trust_on=a.trust_on,
                      trust_ref=a.trust_ref, trust_tol=a.trust_tol)
