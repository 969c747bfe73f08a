"""The registry of map kinds, :data:`MAP_KINDS`, and what is asked of a kind by name.

Each kind is one :class:`~dpwarp.kinds.base.MapKind` value in a module of its own
(:mod:`.flip`, :mod:`.ftle`, :mod:`.horizon`, :mod:`.energy`, :mod:`.trust`,
:mod:`.lyapunov`, :mod:`.megno`) that holds
everything about it — its options (a frozen, validated dataclass: they alone enter its
tile-store key), status codes, colour scale, image, legend, title, command-line arguments
(declared by its option fields), the fields the explorer offers, its JSON details and its
tile job — so that code outside the kinds asks the kind instead of branching on its name
(one exception: ``flipmap`` writes the flip map in its own long-standing format, with
Wikipedia's bands, and every other kind through one writer).  One module a kind keeps
a kind's parts side by side and its imports to what it uses; this package's ``__init__``
is the one place they are put together.

Adding a kind takes two files: ``dpwarp/kinds/NAME.py`` (its MapKind value and options;
a tile job of its own, where none of :mod:`dpwarp.map_jobs` fits, is a subclass of
:class:`dpwarp.map_jobs.ObserverTile` in the same module, running an observer of the
device code) and one entry in :data:`MAP_KINDS` below.  Commands, figures,
atlases, the explorer and the user-facing :class:`MapOptions` (built from every kind's
option fields) pick it up from here.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..grid import mirror_refusal as mirror_refusal_of_grid
from ..params import ParamError, RunParams
from . import base
from .base import TWIN_OFFSETS, ColorScale, KindOptions, MapKind, NoOptions, flag_of, headline, spec_of, time_label  # noqa: F401
from .energy import ENERGY, ENERGY_SCALES, EnergyOptions  # noqa: F401
from .flip import FLIP
from .ftle import FTLE, FTLE_METHODS, FTLEOptions  # noqa: F401
from .horizon import HORIZON, HorizonOptions  # noqa: F401
from .lyapunov import LYAPUNOV, LyapunovOptions, pairing_residual  # noqa: F401
from .megno import MEGNO, MEGNO_VALUES, MEGNOOptions, MEGNOTile  # noqa: F401
from .trust import TRUST, TRUST_ON, TRUST_PALETTE, TRUST_REFS, TRUST_STATE_CODES, TRUSTED_CODES, TrustOptions  # noqa: F401

#: Every map kind dpwarp draws, by name, in the order the commands list them.
MAP_KINDS: dict[str, MapKind] = {k.name: k for k in (FLIP, FTLE, HORIZON, ENERGY, TRUST, LYAPUNOV, MEGNO)}

KIND_NAMES = tuple(MAP_KINDS)


def _option_fields(kinds) -> list[dataclasses.Field]:
    """The option fields of ``kinds``, each once (two kinds may share a field: same default and spec)."""
    seen: dict[str, dataclasses.Field] = {}
    for k in kinds:
        for f in k.option_fields():
            if f.name in seen:
                if (seen[f.name].default, spec_of(seen[f.name])) != (f.default, spec_of(f)):
                    raise ValueError(f"{k.name}: option {f.name} differs from another kind's option of that name")
                continue
            seen[f.name] = f
    return list(seen.values())


def _bundle(kinds) -> type:
    """The user-facing options of every kind in one frozen dataclass (keyword arguments only)."""
    fields = _option_fields(kinds)

    def __post_init__(self):
        for k in kinds:  # each kind checks (and normalises) its own
            own = k.options_of(self)
            for f in k.option_fields():
                object.__setattr__(self, f.name, getattr(own, f.name))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    lines = [f"``{f.name}`` [{flag_of(f.name)}] {spec_of(f).help}".replace("%(default)g", repr(f.default))
             .replace("%(default)s", str(f.default)) for f in fields]
    doc = ("Settings of the map kinds, each kind reading its own (:meth:`MapKind.options_of`); "
           "built from the option fields of every registered kind, checked by each kind.\n\n" + "\n".join(lines))
    cls = dataclasses.make_dataclass(
        "MapOptions", [(f.name, f.type, dataclasses.field(default=f.default, metadata=f.metadata)) for f in fields],
        frozen=True, kw_only=True, namespace={"__post_init__": __post_init__, "to_dict": to_dict, "__doc__": doc})
    cls.__module__ = __name__
    return cls


#: Settings of every map kind in one frozen, validated dataclass (what users pass to
#: :func:`dpwarp.compute_map`); each kind reads its own fields from it.
MapOptions = _bundle(tuple(MAP_KINDS.values()))


def kind_of(kind: str) -> MapKind:
    """The :class:`MapKind` named ``kind``; ParamError naming ``--map`` for an unknown name."""
    if kind not in MAP_KINDS:
        raise ParamError("--map", f"unknown map {kind!r}; choose from {', '.join(MAP_KINDS)}")
    return MAP_KINDS[kind]


def check_options(kind: str, params: RunParams, options=None) -> None:
    """Cross-checks of ``options`` (MapOptions, or the kind's own) against ``params`` for map
    ``kind``; raises ParamError."""
    mk = kind_of(kind)
    if not (mk.any_system or params.two_link):
        raise ParamError("--system", f"the {kind} map is built for the two-link systems (point, rod), not for "
                         f"{params.model} ({params.system.n} links); its flip map is")
    mk.check(params, mk.options_of(options))


def mirror_refusal(kind: str, params: RunParams, options=None) -> str | None:
    """Why a ``kind`` map of ``params`` with ``options`` cannot be computed on one half and
    mirrored onto the other, or None when it can: the kind must declare the options
    symmetric (:attr:`MapKind.mirror`), fast math must be off (CUDA's approximate sin/cos
    are not odd bit for bit), and the grid must be point-symmetric bit for bit (zero start
    velocities, a window centred on (0, 0): :func:`dpwarp.grid.mirror_refusal`)."""
    mk = kind_of(kind)
    why = mk.mirror(mk.options_of(options))
    if why is not None:
        return f"the {kind} map is not symmetric: {why}"
    if params.fast_math:
        return "--fast-math is on (approximate sin/cos need not be odd bit for bit)"
    return mirror_refusal_of_grid(params)


def fixed_scale(kind: str, lo: float, hi: float, colormap: str | None = None, option: str = "--scale") -> ColorScale:
    """The colour scale ``[lo, hi]`` given by hand for map ``kind`` (in the map's units: time
    units for flip and horizon, 1/time unit for ftle, the energy drift's unit for energy),
    log where the kind's scale is; ParamError naming ``option`` when lo/hi are not finite,
    lo ≥ hi, lo ≤ 0 on a log scale, outside what the kind's image draws, or the kind is
    categorical (it has no value scale)."""
    mk = kind_of(kind)
    if mk.categorical:
        raise ParamError(option, f"the {kind} map is drawn in the categories of its status, it has no value scale")
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ParamError(option, f"LO and HI must be finite numbers, got {lo!r}, {hi!r}")
    if not lo < hi:
        raise ParamError(option, f"LO must be below HI, got {lo:g},{hi:g}")
    log = mk.scale == "log"
    if log and lo <= 0:
        raise ParamError(option, f"the {kind} map has a log scale: LO must be > 0, got {lo:g}")
    why = mk.scale_limits(float(lo), float(hi))
    if why:
        raise ParamError(option, why)
    return ColorScale(float(lo), float(hi), log, colormap or mk.colormap)


def job_factory(kind: str, options=None, kernel=None):
    """``(params, tile, device) -> job`` for map ``kind`` with ``options`` (MapOptions, or the
    kind's own; None: the defaults) and kernel options."""
    mk = MAP_KINDS[kind]
    job = mk.job(mk.options_of(options))
    return job if kernel is None else functools.partial(job, kernel=kernel)


def store_key(kind: str, params: RunParams, options=None) -> dict:
    """The tile-store key of a ``kind`` map of ``params``: the kind, the parameters and the
    kind's own options (those of other kinds do not enter)."""
    return MAP_KINDS[kind].store_key(params, options)


def categorical_image(status: np.ndarray, palette=TRUST_PALETTE, other=(128, 128, 128)) -> np.ndarray:
    """(rows, cols, 3) uint8 BGR: each status code in its ``palette`` colour (``(code, bgr,
    label)`` entries; default the trust map's), unknown codes grey."""
    return base.categorical_image(status, palette, other)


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
    maps = [headline(m) for m in maps]  # a map of several values a pixel is scaled by its first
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
    """The plain map image of ``kind`` (one image pixel per map pixel, BGR uint8); a map of
    several values a pixel (rows, cols, C) is drawn by its first (:func:`headline`)."""
    mk = MAP_KINDS[kind]
    return mk.image(headline(values), status, scale, mk.missing_color if missing_color is None else missing_color)


def status_counts(kind: str, status: np.ndarray) -> dict[str, int]:
    """``{code name (lower case): pixel count}`` for every code ``kind`` can produce."""
    return {s.name.lower(): int((status == int(s)).sum()) for s in MAP_KINDS[kind].status_codes}


def describe(kind: str, params: RunParams, options=None) -> dict:
    """What the values of a ``kind`` map mean, for the JSON beside it."""
    mk = MAP_KINDS[kind]
    own = mk.options_of(options)
    d = {
        "map": kind,
        "title": mk.title,
        "map_units": mk.units(params, own),
        "map_dtype": "float64",
        "map_channels": mk.channels(params),
        "map_nan_means": mk.nan_means,
        "status_codes": {s.name.lower(): int(s) for s in mk.status_codes},
    }
    d.update(mk.details(params, own))
    return d


def summary(kind: str, slabs, params: RunParams, options=None) -> dict:
    """The JSON fields ``kind`` computes from a finished map (:attr:`MapKind.summary`);
    ``slabs``: ``(values, status)`` pairs covering the map once."""
    mk = MAP_KINDS[kind]
    return mk.summary(slabs, params, mk.options_of(options))


def add_map_arguments(group) -> None:
    """Add every kind's options to an argparse parser or group (an option two kinds share, once)."""
    done: set = set()
    for mk in MAP_KINDS.values():
        mk.add_arguments(group, done)


def options_from_args(namespace) -> "MapOptions":
    """The MapOptions of parsed arguments (every kind's options, checked)."""
    return MapOptions(**{f.name: getattr(namespace, f.name) for f in dataclasses.fields(MapOptions)})
