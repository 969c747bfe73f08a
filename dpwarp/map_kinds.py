"""The registry of map kinds: for each, its tile job, its colour scale, its image and what its
values mean (the JSON description).  Values and statuses: :mod:`dpwarp.map_jobs`."""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import numpy as np

from .kernels.solvers import EMBEDDED
from .kernels.status import MapStatus, Status
from .map_jobs import EnergyTile, FlipTile, FTLETile, HorizonTile, TrustTile, TwinFTLETile, energy_scale
from .map_options import KIND_NAMES, MapOptions
from .params import RunParams
from .render import flip_time_image, scalar_to_bgr

TRUSTED_CODES = (int(MapStatus.TRUSTED), int(MapStatus.TRUSTED_NO_FLIP), int(Status.LOW_ENERGY))
#: the codes a trust map compared on the final state (``trust_on="state"``) can take
TRUST_STATE_CODES = (int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED), int(Status.NONFINITE))

#: Categorical colours of the trust mask (BGR) and their legend labels (ASCII, for OpenCV).
TRUST_PALETTE = (
    (int(MapStatus.TRUSTED), (90, 170, 40), "trusted: same flip/state"),
    (int(MapStatus.TRUSTED_NO_FLIP), (200, 225, 185), "trusted: no flip in either"),
    (int(Status.LOW_ENERGY), (235, 235, 235), "trusted: energy too low to flip"),
    (int(MapStatus.UNTRUSTED), (60, 40, 215), "untrusted: results differ"),
    (int(MapStatus.UNTRUSTED_ONE_FLIP), (0, 150, 255), "untrusted: only one run flipped"),
    (int(Status.NONFINITE), (0, 0, 0), "non-finite state"),
)


@dataclasses.dataclass(frozen=True)
class ColorScale:
    """How values become colours: ``lo``/``hi`` in the map's units, ``log`` (base 10)."""

    lo: float
    hi: float
    log: bool
    colormap: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def time_label(params: RunParams) -> str:
    return params.time_unit_label


# --- colour scales, one pair per kind: (from all finite values, from their range only) -------


def _time_scale(floor, first):
    """Log scale [smallest time, t_max] of the flip and horizon maps."""

    def fit(finite, params, cmap):
        lo = float(finite.min()) if finite.size else first(params)
        return ColorScale(max(min(lo, params.t_max * 0.999), floor(params)), params.t_max, True, cmap)

    def fit_range(lo, hi, params, cmap):
        return fit(np.array([lo]) if lo is not None else np.empty(0), params, cmap)

    return fit, fit_range


def _ftle_fit(finite, params, cmap):
    if not finite.size:
        return ColorScale(0.0, 1.0, False, cmap)
    lo = min(0.0, float(np.percentile(finite, 0.5)))
    hi = float(np.percentile(finite, 99.5))
    return ColorScale(lo, hi if hi > lo else lo + 1.0, False, cmap)


def _ftle_fit_range(lo, hi, params, cmap):
    if lo is None or hi is None:
        return ColorScale(0.0, 1.0, False, cmap)
    a = min(0.0, lo)
    return ColorScale(a, hi if hi > a else a + 1.0, False, cmap)


def _energy_fit(finite, params, cmap):
    pos = finite[finite > 0]
    if not pos.size:
        return ColorScale(1e-18, 1e-17, True, cmap)
    lo = max(float(np.percentile(pos, 0.5)), 1e-18)
    hi = float(pos.max())
    return ColorScale(lo, hi if hi > lo * 1.0001 else lo * 10.0, True, cmap)


def _energy_fit_range(lo, hi, params, cmap):
    if lo is None or hi is None:
        return ColorScale(1e-18, 1e-17, True, cmap)
    a = max(lo, hi * 1e-12, 1e-18)
    return ColorScale(a, hi if hi > a * 1.0001 else a * 10.0, True, cmap)


def _categorical(*args):
    return ColorScale(0.0, 1.0, False, "")


# --- descriptions: the kind-specific JSON fields ----------------------------------------------


def _ftle_details(params, options):
    d = {"method": options.ftle_method,
         "definition": ("largest finite-time Lyapunov exponent ln(|v(T)|/|v(0)|)/T, T = t_max, v(0) = d(theta1), "
                        "Euclidean norm of (d theta1, d theta2, d omega1, d omega2) in integration units"),
         "renorm_steps": options.renorm}
    if options.ftle_method == "twin":
        d["delta0_rad"] = options.delta0
    return d


def _horizon_details(params, options):
    return {"definition": ("first time the twin started delta0 away in theta1 is more than tol away in "
                           "(theta1, theta2) (Euclidean, continuous angles)"),
            "delta0_rad": options.delta0, "tol_rad": options.tol, "twin_offset": options.twin_offset}


def _energy_details(params, options):
    return {"definition": "max over the run of |E(t) - E(0)| / scale, E in float64 after every step",
            "energy_scale": options.energy_scale,
            "energy_scale_value": energy_scale(params, options),
            "energy_scale_means": ("max V - min V = 2(d + e) of the model" if options.energy_scale == "range"
                                   else "1 (model energy unit)")}


def _trust_details(params, options):
    if params.integrator in EMBEDDED:
        ref = "rtol/10" if options.trust_ref == "halfdt" else "float64 at the same rtol"
        run = "run at rtol vs "
    else:
        ref = "dt/2" if options.trust_ref == "halfdt" else "float64 at the same dt"
        run = "run at dt vs "
    return {"definition": (run + ref
                           + (": |flip time difference|" if options.trust_on == "flip" else
                              ": torus distance of the final (theta1, theta2)")),
            "trust_on": options.trust_on, "trust_ref": options.trust_ref, "trust_tol": options.trust_tol,
            "trusted_codes": list(TRUSTED_CODES),
            "palette_bgr": {label: list(color) for _, color, label in TRUST_PALETTE}}


# --- images -----------------------------------------------------------------------------------


def categorical_image(status: np.ndarray, palette=TRUST_PALETTE, other=(128, 128, 128)) -> np.ndarray:
    """(rows, cols, 3) uint8 BGR: each status code in its palette colour, unknown codes grey."""
    img = np.empty(status.shape + (3,), dtype=np.uint8)
    img[:] = other
    for code, color, _ in palette:
        img[status == code] = color
    return img


def _scalar_image(values, status, scale, miss):
    return scalar_to_bgr(values, scale.lo, scale.hi, scale.colormap, log=scale.log, missing_color=miss)


def _flip_image(values, status, scale, miss):
    return flip_time_image(values, scale.hi, scale.colormap, never_color=miss, t_min=scale.lo)


def _trust_image(values, status, scale, miss):
    return categorical_image(status)


@dataclasses.dataclass(frozen=True)
class MapKind:
    """One kind of map: how to compute it and how to show it.

    ``job(options)`` gives the engine's ``(params, tile, device)`` factory (it takes a
    ``kernel=`` :class:`~dpwarp.kernels.driver.KernelOptions` keyword).  ``units(params,
    options)`` is the value unit (ASCII), ``quantity`` a short name for colourbars,
    ``scale`` ``linear`` / ``log`` / ``categorical``, ``colormap`` the default.
    ``fit(finite, params, cmap)`` / ``fit_range(lo, hi, params, cmap)`` give the colour
    scale, ``image(values, status, scale, missing_color)`` the BGR image and
    ``details(params, options)`` the kind's own JSON fields.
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
    fit: Callable = _categorical
    fit_range: Callable = _categorical
    image: Callable = _scalar_image
    details: Callable = lambda params, options: {}


def _bind(cls):
    return lambda options: functools.partial(cls, options=options)


def _trust_job(options):
    return functools.partial(TrustTile, options=options)


def _ftle_job(options):
    return functools.partial(TwinFTLETile if options.ftle_method == "twin" else FTLETile, options=options)


_flip_fit, _flip_fit_range = _time_scale(lambda p: p.t_max * 1e-6, lambda p: p.t_max * 1e-4)
_horizon_fit, _horizon_fit_range = _time_scale(lambda p: p.h * 1e-3, lambda p: p.h)

MAP_KINDS: dict[str, MapKind] = {
    k.name: k
    for k in (
        MapKind("flip", "flip time", "flip time", lambda options: FlipTile, lambda p, o: time_label(p),
                "no flip within t_max (or energy too low to ever flip)", "log", "viridis", (0, 0, 0),
                tuple(Status), "no flip by t_max", _flip_fit, _flip_fit_range, _flip_image),
        MapKind("ftle", "finite-time Lyapunov exponent", "lambda", _ftle_job, lambda p, o: "1/" + time_label(p),
                "state or tangent became non-finite", "linear", "inferno", (255, 255, 255),
                (Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), "non-finite", _ftle_fit, _ftle_fit_range,
                details=_ftle_details),
        MapKind("horizon", "predictability horizon", "horizon", _bind(HorizonTile), lambda p, o: time_label(p),
                "twin still within tol at t_max (or non-finite)", "log", "viridis", (215, 215, 215),
                (Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.SEPARATED, MapStatus.NOT_SEPARATED), "> t_max",
                _horizon_fit, _horizon_fit_range, details=_horizon_details),
        MapKind("energy", "energy drift", "max|E-E0|", _bind(EnergyTile),
                lambda p, o: "maxV-minV" if o.energy_scale == "range" else "energy unit",
                "state became non-finite", "log", "magma", (255, 255, 255),
                (Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), "non-finite", _energy_fit, _energy_fit_range,
                details=_energy_details),
        MapKind("trust", "numerical trust", "trust", _trust_job,
                lambda p, o: (time_label(p) if o.trust_on == "flip" else "rad"),
                "not compared (no flip in one or both runs, low energy, or non-finite)", "categorical", "", (0, 0, 0),
                (Status.ACTIVE, Status.LOW_ENERGY, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.TRUSTED,
                 MapStatus.TRUSTED_NO_FLIP,
                 MapStatus.UNTRUSTED, MapStatus.UNTRUSTED_ONE_FLIP), image=_trust_image, details=_trust_details),
    )
}
assert tuple(MAP_KINDS) == KIND_NAMES


def job_factory(kind: str, options: MapOptions = MapOptions(), kernel=None):
    """``(params, tile, device) -> job`` for map ``kind`` with ``options`` (and kernel options)."""
    job = MAP_KINDS[kind].job(options)
    return job if kernel is None else functools.partial(job, kernel=kernel)


def trusted_mask(status: np.ndarray) -> np.ndarray:
    """Boolean mask (same shape) of the pixels a trust map marks as trusted."""
    return np.isin(status, TRUSTED_CODES)


def color_scale(kind: str, maps: list[np.ndarray], params: RunParams, colormap: str | None = None) -> ColorScale:
    """A colour scale for ``kind`` that fits every map of ``maps`` (so panels compare).

    flip: log, [smallest flip time, t_max]; ftle: linear, [min(0, 0.5th percentile),
    99.5th percentile]; horizon: log, [max(smallest, step), t_max]; energy: log,
    [max(0.5th percentile of positive values, 1e-18), largest]; trust: categorical.
    """
    mk = MAP_KINDS[kind]
    finite = np.concatenate([m[np.isfinite(m)].ravel() for m in maps]) if maps else np.empty(0)
    return mk.fit(finite, params, colormap or mk.colormap)


def color_scale_from_range(kind: str, lo: float | None, hi: float | None, params: RunParams,
                           colormap: str | None = None) -> ColorScale:
    """A colour scale for ``kind`` from the smallest and largest finite value only (None: no
    finite value), for maps assembled tile by tile: flip/horizon log [lo, t_max]; ftle
    linear [min(0, lo), hi]; energy log [max(lo, hi·1e-12, 1e-18), hi]; trust categorical."""
    mk = MAP_KINDS[kind]
    return mk.fit_range(lo, hi, params, colormap or mk.colormap)


def map_image(kind: str, values: np.ndarray, status: np.ndarray, scale: ColorScale,
              missing_color: tuple[int, int, int] | None = None) -> np.ndarray:
    """The plain map image of ``kind`` (one image pixel per map pixel, BGR uint8)."""
    mk = MAP_KINDS[kind]
    return mk.image(values, status, scale, mk.missing_color if missing_color is None else missing_color)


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
    d.update(mk.details(params, options))
    return d
