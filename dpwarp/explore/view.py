"""The tile pyramid over the (θ1, θ2) plane, and the validated parameters of a request.

The plane shown is the square ``θ1, θ2 ∈ [−L, L]`` with ``L = WORLD_HALF`` (3.140625 =
201/64 rad, just inside (−π, π), where every map window must lie).  Zoom level ``z`` cuts
it into ``2^z × 2^z`` tiles; tile ``(z, x, y)`` (column ``x`` from the left, row ``y``
from the top) is the window

    θ1 ∈ −L + [x, x + 1] · 2L/2^z,     θ2 ∈ L − [y + 1, y] · 2L/2^z,

computed at ``res × res`` pixels (pixel centres, row 0 the largest θ2, as every dpwarp
map).  Leaflet's tile numbering of a ``CRS.Simple`` with the transformation written in
``static/app.js`` is the same, so the page asks for exactly these tiles.

Float64 resolves a window down to a few ulps of the angle per pixel: at |θ| ≈ 2–3 rad
the doubles are 4.4e-16 rad apart, so a tile of 256 pixels stops resolving near zoom 43
(a tile 7e-13 rad wide, pixels 4 ulps apart); :func:`max_zoom` stops there (zoom 14 in
float32, whose states are 2.4e-7 rad apart near π).  See docs/explore.md.

L is a number of 8 significant bits, so the pixel pitch of every zoom, 2L/(tile_px · 2^z),
and every pixel edge and centre are exact doubles down to zoom 45 − log2(tile_px) (37 for
256-pixel tiles): a ``flipmap`` window whose edges are pixel edges of a zoom (as
:func:`view_command` writes it) computes each start (centre + offset × pitch) to the same
double as the tile holding that pixel, so its values are the tiles' bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import shlex
from typing import Mapping

import numpy as np

from ..kinds import fixed_scale, flag_of, spec_of
from ..render import reachable_bands
from ..systems import SYSTEMS
from .compute import COLORMAPS, MAP_KINDS, ColorScale, MapOptions, ParamError, RunParams, check

WORLD_HALF = 201 / 64  #: half-width L of the plane shown (rad): 3.140625, 8 significant bits
#: Smallest pixel pitch allowed, in ulps of L in the state's precision.
MIN_PIXEL_ULPS = 4.0
#: Leaflet places tiles by integer pixel coordinates held in doubles: tile_px · 2^z ≤ 2^52.
_MAX_PIXEL_EXPONENT = 52


@dataclasses.dataclass(frozen=True)
class Limits:
    """What one request may cost (the server's ``--max-*`` options).

    ``tile_px`` tile edge shown on screen (CSS pixels) and full resolution of a tile;
    ``max_res`` largest tile resolution a request may ask for; ``max_t_max`` longest
    integration (time units); ``max_tile_steps`` pendulum-steps of one tile at most
    (res² × steps); ``slice_seconds`` integration time of one request at most (a tile's
    state is kept between requests: the limit bounds a slice, not the tile); ``max_queue``
    tiles waiting or running at most; ``traj_t_max`` / ``traj_frames`` the longest
    animated trajectory (time units) and its samples.
    """

    tile_px: int = 256
    max_res: int = 512
    max_t_max: float = 10000.0
    max_tile_steps: float = 5e10
    slice_seconds: float = 5.0
    max_queue: int = 256
    traj_t_max: float = 200.0
    traj_frames: int = 1200
    overview_res: int = 48

    def __post_init__(self):
        if not 8 <= self.tile_px <= 1024 or self.tile_px & (self.tile_px - 1):
            raise ParamError("--tile-px", f"must be a power of two between 8 and 1024, got {self.tile_px}")
        if not self.tile_px <= self.max_res <= 4096:
            raise ParamError("--max-res", f"must be between --tile-px ({self.tile_px}) and 4096, got {self.max_res}")
        for name in ("max_t_max", "max_tile_steps", "slice_seconds", "traj_t_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParamError("--" + name.replace("_", "-"), f"must be a finite number > 0, got {v!r}")
        if not 1 <= self.max_queue <= 100000:
            raise ParamError("--max-queue", f"must be between 1 and 100000, got {self.max_queue}")

    @property
    def coarse_res(self) -> int:
        """Resolution of a tile's first, coarse pass."""
        return max(4, self.tile_px // 4)


def max_zoom(precision: str, tile_px: int) -> int:
    """Deepest zoom whose pixels are at least ``MIN_PIXEL_ULPS`` ulps of L apart."""
    ulp = float(np.spacing(np.float32(WORLD_HALF) if precision == "float32" else np.float64(WORLD_HALF)))
    z = math.floor(math.log2(2.0 * WORLD_HALF / (tile_px * MIN_PIXEL_ULPS * ulp)))
    return max(0, min(z, _MAX_PIXEL_EXPONENT - int(math.log2(tile_px))))


@dataclasses.dataclass(frozen=True)
class Layer:
    """One parameter set of the explorer: a map kind, its run parameters (window: the whole
    plane at ``params.res`` = the overview resolution), map options, colour map and
    ``render``, how the values become colours: ``log`` (through the colour scale) or, for a
    kind that offers it (:attr:`MapKind.renders`: the flip map), ``bands`` (Wikipedia's
    flip-time bands, a fixed palette)."""

    kind: str
    params: RunParams
    options: MapOptions
    colormap: str
    render: str = "log"

    @property
    def scaled(self) -> bool:
        """Whether the tiles are drawn through a colour scale (lo, hi): not for a categorical
        kind, nor in bands."""
        return not MAP_KINDS[self.kind].categorical and self.render == "log"

    def compute_key(self) -> tuple:
        """What the map values depend on (the colour map does not enter)."""
        return (self.kind, tuple(sorted((k, _hashable(v)) for k, v in self.params.to_dict().items())),
                tuple(sorted(self.options.to_dict().items())))

    def tile_params(self, z: int, x: int, y: int, res: int) -> RunParams:
        """The RunParams of tile ``(z, x, y)`` at ``res``² pixels (see the module docstring)."""
        half = WORLD_HALF / (1 << z)
        c1 = -WORLD_HALF + (2 * x + 1) * half
        c2 = WORLD_HALF - (2 * y + 1) * half
        return self.params.replace(center1=c1, center2=c2, span1=half, span2=half, res=res)

    def flipmap_args(self) -> list[str]:
        """The ``dpwarp flipmap`` options of this parameter set (window, scale and output excluded):
        the run's, the colour map (unless the kind is categorical) and the kind's options the
        explorer offers for these options (:meth:`~dpwarp.kinds.base.MapKind.explore_fields_of`:
        a trust map's judged options only where its ``trust_on`` reads them).  Each is one
        ``--option=value`` word (a value may start with '-') and every number is written in
        full (``repr``: it reads back as the same double)."""
        p, mk = self.params, MAP_KINDS[self.kind]
        args = [f"--map={self.kind}", f"--system={p.model}", f"--m2={_num(p.m2 / p.m1)}", f"--l2={_num(p.l2 / p.l1)}"]
        if p.omega1 or p.omega2:
            args += [f"--omega1={_num(p.omega1)}", f"--omega2={_num(p.omega2)}"]
        if p.system.n > 2:
            args.append(f"--plane={p.plane[0]},{p.plane[1]}")
            if p.fixed:
                args.append("--fixed=" + ",".join(_num(a) for a in p.fixed))
        args += [f"--t-max={_num(p.t_max)}", f"--dt={_num(p.dt)}", f"--integrator={p.integrator}"]
        if p.solver.adaptive:
            args += [f"--rtol={_num(p.rtol)}", f"--atol={_num(p.atol)}"]
        args.append(f"--precision={p.precision}")
        if self.render != "log":
            args.append(f"--render={self.render}")
        elif not mk.categorical:
            args.append(f"--colormap={self.colormap}")
        own = mk.options_of(self.options)
        for name in mk.explore_fields_of(own):
            v = getattr(own, name)
            args.append(f"{flag_of(name)}={_num(v) if isinstance(v, float) else v}")
        return args


def _hashable(v):
    """A value of ``RunParams.to_dict`` as a key part (its lists of masses, lengths, plane and fixed
    angles as tuples)."""
    return tuple(_hashable(x) for x in v) if isinstance(v, (list, tuple)) else v


def _num(v: float) -> str:
    """A number as the shortest text that reads back as the same double."""
    return repr(float(v))


def _covering(lo: float, hi: float, pitch: float, n: int) -> tuple[int, int]:
    """The pixels ``[i0, i1)`` of a zoom (``n`` pixels of ``pitch`` rad across the plane) that
    cover the interval [lo, hi] (rad), clipped to the plane; a sliver under 1e-6 pixel of a
    pixel at either end (the view's own rounding) does not count."""
    i0 = math.floor((lo + WORLD_HALF) / pitch + 1e-6)
    i1 = math.ceil((hi + WORLD_HALF) / pitch - 1e-6)
    return max(0, min(i0, n - 1)), min(n, max(i1, i0 + 1, 1))


def _name_part(c: float, decimals: int) -> str:
    return ("m" if c < 0 else "") + f"{abs(c):.{decimals}f}"


def view_command(layer: Layer, z: int, bounds: tuple[float, float, float, float], tile_px: int,
                 scale: ColorScale | None) -> dict:
    """The ``dpwarp flipmap`` command that computes a view of the page as one map.

    ``bounds`` ``(θ1 west, θ1 east, θ2 south, θ2 north)`` (rad) of the view at zoom ``z``
    (whose full-resolution pixels are ``2L / (tile_px · 2^z)`` rad).  The map's window is the
    rectangle of whole pixels of that zoom which covers the view (clipped to the plane), at
    ``--res W,H`` = its width and height in those pixels (``--res N`` and one ``--span`` where
    they are equal), so every pixel of the map is the pixel of a full-resolution tile (the same
    start, see the module docstring).  ``scale``: the colour scale the view's tiles are drawn
    with (``--scale``; None for a categorical kind).  ``--out`` names the view
    (``view-KIND-C1_C2-zZ``, ``m`` for a minus sign, digits enough to tell pixels apart).

    Returns ``argv`` (the words), ``text`` (one shell line), ``window`` (``theta1``/``theta2``
    edges, rad), ``width`` and ``height`` (pixels), ``res`` (``N``, or ``[W, H]`` where they
    differ), ``out`` and ``note`` (a sentence saying how the window was chosen).
    """
    n = tile_px << z
    pitch = 2.0 * WORLD_HALF / n
    west, east, south, north = bounds
    if not (west < east and south < north) or east <= -WORLD_HALF or west >= WORLD_HALF or \
            north <= -WORLD_HALF or south >= WORLD_HALF:
        raise ParamError("c1", "the view does not overlap the plane")
    i0, i1 = _covering(west, east, pitch, n)
    j0, j1 = _covering(south, north, pitch, n)
    width, height = i1 - i0, j1 - j0
    # edges, centres and half-widths are exact doubles (multiples of half a pitch, see above),
    # and so is each pitch 2 span / res the map computes back from them
    a1, b1 = -WORLD_HALF + i0 * pitch, -WORLD_HALF + i1 * pitch
    a2, b2 = -WORLD_HALF + j0 * pitch, -WORLD_HALF + j1 * pitch
    c1, c2, span1, span2 = (a1 + b1) / 2, (a2 + b2) / 2, (b1 - a1) / 2, (b2 - a2) / 2
    decimals = min(17, max(2, math.ceil(-math.log10(pitch)) + 1))
    out = f"view-{layer.kind}-{_name_part(c1, decimals)}_{_name_part(c2, decimals)}-z{z}"
    square = width == height
    args = layer.flipmap_args() + [
        f"--center={_num(c1)},{_num(c2)}",
        f"--span={_num(span1)}" if square else f"--span={_num(span1)},{_num(span2)}",
        f"--res={width}" if square else f"--res={width},{height}"]
    if scale is not None:
        args.append(f"--scale={_num(scale.lo)},{_num(scale.hi)}")
    args.append(f"--out={out}")
    argv = ["dpwarp", "flipmap"] + args
    note = (f"the {width} × {height} full-resolution pixels of zoom {z} that cover the view "
            f"(θ1 {a1!r} to {b1!r}, θ2 {a2!r} to {b2!r} rad), the pixels of its tiles")
    return {"argv": argv, "text": " ".join(shlex.quote(w) for w in argv), "width": width, "height": height,
            "res": width if square else [width, height], "out": out,
            "window": {"theta1": [a1, b1], "theta2": [a2, b2]}, "note": note}


def pixel_center(params: RunParams, row: int, col: int) -> tuple[float, float]:
    """(θ1, θ2) of pixel (row, col) of a window, in the order of operations of the kernels'
    ``initial_state`` (offset from the window centre times the pitch)."""
    d1 = 2.0 * params.span1 / params.width
    d2 = 2.0 * params.span2 / params.height
    return (params.center1 + (-0.5 * (params.width - 1) + col) * d1,
            params.center2 - (-0.5 * (params.height - 1) + row) * d2)


def locate(z: int, res: int, theta1: float, theta2: float) -> tuple[int, int, int, int]:
    """``(x, y, row, col)``: the tile of zoom ``z`` and its pixel (at ``res``) holding (θ1, θ2)."""
    n = 1 << z
    u = (theta1 + WORLD_HALF) / (2.0 * WORLD_HALF) * n
    v = (WORLD_HALF - theta2) / (2.0 * WORLD_HALF) * n
    x = min(n - 1, max(0, math.floor(u)))
    y = min(n - 1, max(0, math.floor(v)))
    col = min(res - 1, max(0, math.floor((u - x) * res)))
    row = min(res - 1, max(0, math.floor((v - y) * res)))
    return x, y, row, col


# ------------------------------------------------------------------------------------------
# query parsing: every value from the page is checked here, with a message naming it

#: the map options the explorer offers: every kind's ``explore_fields`` (the page shows those the
#: kind reads, :meth:`~dpwarp.kinds.base.MapKind.explore_fields_of`, and sends them all but the
#: kind's own that its options make unread, which :func:`parse_layer` refuses: the clicked start's
#: twin reads delta0 and tol whatever the map)
OPTION_FIELDS = tuple(f.name for f in dataclasses.fields(MapOptions)
                      if any(f.name in mk.explore_fields for mk in MAP_KINDS.values()))
LAYER_KEYS = ("map", "model", "m2", "l2", "omega1", "omega2", "plane", "fixed", "t_max", "dt", "integrator",
              "rtol", "atol", "precision", "cmap", "render") + OPTION_FIELDS
#: the query's defaults; an empty rtol/atol is the solver's default tolerance, an empty
#: ``fixed`` every angle not swept at 0
DEFAULTS = {"map": "flip", "model": "rod", "m2": "1", "l2": "1", "omega1": "0", "omega2": "0", "plane": "1,2",
            "fixed": "", "t_max": "100", "dt": "0.01", "integrator": "rk4", "rtol": "", "atol": "",
            "precision": "float64", "render": "log",
            **{f.name: f"{f.default:g}" if isinstance(f.default, float) else str(f.default)
               for f in dataclasses.fields(MapOptions) if f.name in OPTION_FIELDS}}
#: query key of each RunParams option, for error messages (a map option ``--name-x`` is ``name_x``)
_OPTION_KEYS = {"--m2": "m2", "--l2": "l2", "--t-max": "t_max", "--dt": "dt", "--model": "model", "--system": "model",
                "--integrator": "integrator", "--precision": "precision", "--map": "map", "--omega1": "omega1",
                "--omega2": "omega2", "--rtol": "rtol", "--atol": "atol", "--plane": "plane", "--fixed": "fixed",
                "--m": "m2", "--l": "l2"}


def query_error(option: str, message: str) -> ParamError:
    return ParamError(_OPTION_KEYS.get(option, option.lstrip("-").replace("-", "_")), message)


def _text(query: Mapping[str, str], key: str, default: str | None) -> str:
    """The query's value of ``key`` (or ``default``); a 400 naming ``key`` when neither is there."""
    text = query.get(key, default)
    if text is None:
        raise ParamError(key, "is missing")
    return text


def number(query: Mapping[str, str], key: str, default: str | None = None) -> float:
    text = _text(query, key, default)
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ParamError(key, f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ParamError(key, f"must be a finite number, got {text!r}")
    return v


def integer(query: Mapping[str, str], key: str, lo: int, hi: int, default: str | None = None) -> int:
    text = _text(query, key, default)
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise ParamError(key, f"expected a whole number, got {text!r}") from None
    if not lo <= v <= hi:
        raise ParamError(key, f"must be between {lo} and {hi}, got {v}")
    return v


def check_keys(query: Mapping[str, str], allowed) -> None:
    for k in query:
        if k not in allowed:
            raise ParamError(k, f"unknown parameter; known: {', '.join(allowed)}")


def _option_value(query: Mapping[str, str], name: str):
    """Map option ``name`` from the query as its kind declares it: a number or one of its names
    (checked in full when the options are built)."""
    spec = spec_of(next(f for f in dataclasses.fields(MapOptions) if f.name == name))
    if spec.number in ("float", "float0"):  # (> 0, ≥ 0: checked when the options are built)
        return number(query, name)
    if spec.number == "int":
        return integer(query, name, 1, 2**30 - 1)
    return _text(query, name, None)


def parse_layer(query: Mapping[str, str], limits: Limits) -> Layer:
    """The :class:`Layer` a page's query describes; :class:`ParamError` (naming the query
    key) when a value is missing, malformed, outside its domain or over ``limits``."""
    q = {**DEFAULTS, **{k: v for k, v in query.items() if k in LAYER_KEYS}}
    kind = q["map"]
    if kind not in MAP_KINDS:
        raise ParamError("map", f"unknown map {kind!r}; choose from {', '.join(MAP_KINDS)}")
    cmap = q.get("cmap") or MAP_KINDS[kind].colormap or "viridis"
    if cmap not in COLORMAPS:
        raise ParamError("cmap", f"unknown colour map {cmap!r}; choose from {', '.join(COLORMAPS)}")
    t_max = number(q, "t_max")
    if t_max > limits.max_t_max:
        raise ParamError("t_max", f"{t_max:g} is over this server's limit of {limits.max_t_max:g} (--max-t-max)")
    if q["model"] not in SYSTEMS:
        raise ParamError("model", f"unknown system {q['model']!r}; choose from {', '.join(SYSTEMS)}")
    render = q["render"]
    renders = MAP_KINDS[kind].renders if not MAP_KINDS[kind].categorical else ("log",)
    if render not in renders:
        raise ParamError("render", f"the {kind} map is drawn {' or '.join(renders)}, not {render!r}")
    try:
        params = RunParams(model=q["model"], m1=1.0, m2=number(q, "m2"), l1=1.0, l2=number(q, "l2"),
                           omega1=number(q, "omega1"), omega2=number(q, "omega2"),
                           plane=_numbers(q, "plane", int), fixed=_numbers(q, "fixed", float), t_max=t_max,
                           dt=number(q, "dt"), integrator=q["integrator"], precision=q["precision"],
                           rtol=number(q, "rtol") if q["rtol"].strip() else None,
                           atol=number(q, "atol") if q["atol"].strip() else None,
                           center1=0.0, center2=0.0, span1=WORLD_HALF, span2=WORLD_HALF, res=limits.overview_res)
        options = MapOptions(**{name: _option_value(q, name) for name in OPTION_FIELDS})
        check(kind, params, options)
    except ParamError as e:
        raise query_error(e.option, e.message) from None
    _refuse_unread(query, kind, options)
    steps = float(limits.max_res) ** 2 * params.n_steps
    if steps > limits.max_tile_steps:
        per_pixel = limits.max_tile_steps / limits.max_res ** 2
        raise ParamError("t_max", f"{params.n_steps} steps per pixel is over this server's limit of {per_pixel:.0f} "
                         "(--max-tile-steps); lower t_max or raise dt")
    return Layer(kind, params, options, cmap, render)


def _refuse_unread(query: Mapping[str, str], kind: str, options) -> None:
    """A 400 naming an option of ``kind``'s own that the query gives although the map's
    options make it unread (:attr:`~dpwarp.kinds.base.MapKind.explore_by`: a trust map's
    ``renorm`` with ``trust_on=flip``).  Other kinds' options pass: the page sends them for
    the clicked start's twin."""
    mk = MAP_KINDS[kind]
    if not mk.explore_by:
        return
    read = mk.explore_fields_of(options)
    by = mk.explore_by[0]
    value = getattr(mk.options_of(options), by)
    for name in mk.explore_fields:
        if name in query and name not in read:
            readers = [v for v, fields in mk.explore_by[1] if name in fields]
            only = ", ".join(readers[:-1]) + " or " + readers[-1] if len(readers) > 1 else readers[0]
            raise ParamError(name, f"the {kind} map reads it only with {by}={only}, not with {by}={value} "
                             f"(which reads {', '.join(read)}); leave it out")


def _numbers(query: Mapping[str, str], key: str, kind) -> tuple:
    """A comma-separated list of numbers (``kind`` int or float; empty text: none)."""
    text = _text(query, key, None).strip()
    if not text:
        return ()
    out = []
    for part in text.split(","):
        try:
            v = kind(part)
        except ValueError:
            what = "whole numbers" if kind is int else "numbers"
            raise ParamError(key, f"expected {what} separated by commas, got {text!r}") from None
        if kind is float and not math.isfinite(v):
            raise ParamError(key, f"must be finite numbers, got {text!r}")
        out.append(v)
    return tuple(out)


def no_scale(layer: Layer) -> str:
    """Why a layer drawn without a colour scale has none (a phrase)."""
    why = "is drawn in Wikipedia's fixed band colours" if layer.render == "bands" else \
        "is drawn in the categories of its status"
    return f"the {layer.kind} map {why}: it has no value scale"


def parse_scale(query: Mapping[str, str], layer: Layer) -> ColorScale | None:
    """The colour scale given as ``lo``/``hi`` (both or neither; None when neither)."""
    if "lo" not in query and "hi" not in query:
        return None
    if not layer.scaled:
        raise ParamError("lo", f"{no_scale(layer)}; leave lo and hi empty")
    for given, other in (("lo", "hi"), ("hi", "lo")):
        if given in query and other not in query:
            raise ParamError(other, f"a fixed scale takes both lo and hi: {given} is {query[given]}, {other} is not "
                             f"given (leave both empty for the scale fitted to the plane)")
    lo, hi = number(query, "lo"), number(query, "hi")
    log = MAP_KINDS[layer.kind].scale == "log"
    if not lo < hi:
        raise ParamError("hi", f"must be above lo ({lo:g}), got {hi:g}")
    if log and lo <= 0:
        raise ParamError("lo", f"the {layer.kind} map has a log scale: lo must be > 0, got {lo:g}")
    if MAP_KINDS[layer.kind].categorical:
        return ColorScale(lo, hi, log, "")
    # what flipmap --scale accepts, so that the command of every view runs
    return fixed_scale(layer.kind, lo, hi, layer.colormap, option="lo")


def bands_legend(layer: Layer) -> dict:
    """The legend of a map drawn in bands: the bands a flip by t_max can fall in (each
    ``low < t ≤ high``, time units) and the colour of no flip by t_max (RGB)."""
    unit = layer.params.time_unit_label
    cats = [{"rgb": [int(c[2]), int(c[1]), int(c[0])], "label": f"flip in ({lo:g}, {hi:g}] {unit}"}
            for lo, hi, c in reachable_bands(layer.params.t_max)]
    cats.append({"rgb": [255, 255, 255], "label": "no flip by t_max"})
    return {"map": layer.kind, "title": MAP_KINDS[layer.kind].title, "quantity": "flip time, Wikipedia's bands",
            "units": unit, "scale": "categorical", "lo": None, "hi": None, "colormap": "", "categories": cats,
            "missing_rgb": [255, 255, 255], "missing_label": "no flip by t_max"}


#: the percentiles of the visible values a scale "fit to view" spans
FIT_PERCENTILES = (0.5, 99.5)


def fit_view(layer: Layer, values: np.ndarray) -> tuple[ColorScale, dict]:
    """The colour scale that spans the values a view shows: from the 0.5th to the 99.5th
    percentile of ``values`` (float64, any shape, the map's units; NaN ignored, a log scale
    takes the kind's :attr:`~MapKind.scale_values`, e.g. positive ones), moved inside what
    the kind's image draws (:func:`dpwarp.kinds.fixed_scale` checks it, so that the copied
    command's ``--scale`` runs).  A view of one value gets a scale of ±0.05 % about it.

    Returns the scale and ``{"pixels", "percentiles"}`` (how many values it was fitted to).
    ParamError naming ``lo`` when no value is finite (nothing to fit to)."""
    mk = MAP_KINDS[layer.kind]
    finite = values[np.isfinite(values)]
    finite = mk.scale_values(finite) if finite.size else finite
    if not finite.size:
        raise ParamError("lo", f"the view holds no {mk.quantity} value to fit a scale to "
                               f"({mk.nan_means} everywhere, or no tile computed yet)")
    lo, hi = (float(v) for v in np.percentile(finite, FIT_PERCENTILES))
    log = mk.scale == "log"
    if not lo < hi:
        lo, hi = (lo * (1 - 5e-4), hi * (1 + 5e-4)) if log or lo != 0 else (-1e-12, 1e-12)
        if not log and lo > hi:
            lo, hi = hi, lo
    if layer.kind == "flip":  # its log scale is drawn from HI/1e6 to 0.999·HI (kinds/flip.py)
        lo = min(max(lo, hi * 1e-6), hi * 0.999)
    scale = fixed_scale(layer.kind, lo, hi, layer.colormap, option="lo")
    return scale, {"pixels": int(finite.size), "percentiles": list(FIT_PERCENTILES)}


def option_specs() -> dict:
    """What the page needs to draw a field for each map option it offers: ``{name: {"flag",
    "choices", "number" ("float"/"int"/""), "unit", "help", "default"}}``."""
    out = {}
    for f in dataclasses.fields(MapOptions):
        if f.name in OPTION_FIELDS:
            sp = spec_of(f)
            out[f.name] = {"flag": flag_of(f.name), "choices": list(sp.choices), "number": sp.number,
                           "unit": sp.unit, "help": sp.help.replace("%(default)g", repr(f.default))
                           .replace("%(default)s", str(f.default)), "default": DEFAULTS[f.name]}
    return out
