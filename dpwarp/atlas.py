"""The sensitivity atlas: one map kind over a grid of parameter combinations, drawn as one
figure, with every panel's raw map saved beside it so it can be re-drawn without
re-integrating.

``--out NAME`` gives ``NAME.png`` (the figure) and the folder ``NAME.atlas/``:

``atlas.json``                 map kind, sweeps, grid shape, render settings, panel list
``panel_NNN.npy``              the panel's map, float64 (H, W) (``--res W,H``), dpwarp grid convention
``panel_NNN.status.npy``       its status codes, int32 (H, W)
``panel_NNN.json``             its RunParams, MapOptions, value meaning/units, run statistics

Sweeps (``KEY=V1,V2,…``): the first sweep runs along the columns, the others (their
product, in order) down the rows.  Keys: ``m2/m1`` and ``l2/l1`` (ratios: m2 = r·m1,
l2 = r·l1), ``model``, ``integrator``, ``precision``, any of ``m1 m2 l1 l2 g omega1
omega2 dt t_max``, and the map options ``delta0 tol renorm trust_tol``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from . import figure, typeset
from .kernels.solvers import SOLVERS
from .kernels.models import MODELS
from .kinds import spec_of
from .maps import MAP_KINDS, ColorScale, MapOptions, check_options, color_scale, compute_map, fixed_scale, map_image
from .maps import describe as describe_map
from .maps import status_counts
from .output import OutputError, OutputPlan, encode_png, parse_json, write_bytes
from .params import PRECISIONS, ParamError, RunParams
from .progress import Progress
from .render import COLORMAPS

FORMAT = "dpwarp-atlas"
VERSION = 1
MAX_PANELS = 144
DATA_SUFFIX = ".atlas"

_FLOAT_PARAMS = ("m1", "m2", "l1", "l2", "g", "omega1", "omega2", "dt", "t_max")
#: the map options that take numbers (every kind's), by name: their OptionSpec
_OPTION_NUMBERS = {f.name: spec_of(f) for f in dataclasses.fields(MapOptions) if spec_of(f).number}
_OPTION_KEYS = (tuple(k for k, s in _OPTION_NUMBERS.items() if s.number in ("float", "float0"))
                + tuple(k for k, s in _OPTION_NUMBERS.items() if s.number == "int"))
_CHOICES = {"model": tuple(MODELS), "integrator": tuple(SOLVERS), "precision": PRECISIONS}
SWEEP_KEYS = ("m2/m1", "l2/l1") + tuple(_CHOICES) + _FLOAT_PARAMS + _OPTION_KEYS
#: which RunParams / MapOptions field each key sets (two keys setting one field clash)
_TARGET = {"m2/m1": "m2", "l2/l1": "l2"}


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One swept key and its values (floats, ints or names), in the order given."""

    key: str
    values: tuple

    def to_list(self) -> list:
        return [self.key, list(self.values)]


def parse_sweep(text: str) -> Sweep:
    """``'m2/m1=0.5,1,2'`` → Sweep; raises ParamError naming ``--sweep``."""
    if "=" not in text:
        raise ParamError("--sweep", f"expected KEY=V1,V2,..., got {text!r}")
    key, _, vals = text.partition("=")
    key = key.strip()
    if key not in SWEEP_KEYS:
        raise ParamError("--sweep", f"unknown key {key!r}; choose from {', '.join(SWEEP_KEYS)}")
    items = [v.strip() for v in vals.split(",")]
    if not items or any(v == "" for v in items):
        raise ParamError("--sweep", f"{key}: expected a comma list of values, got {vals!r}")
    out: list = []
    for v in items:
        if key in _CHOICES:
            if v not in _CHOICES[key]:
                raise ParamError("--sweep", f"{key}: unknown value {v!r}; choose from {', '.join(_CHOICES[key])}")
            out.append(v)
        elif key in _OPTION_NUMBERS and _OPTION_NUMBERS[key].number == "int":
            unit = _OPTION_NUMBERS[key].unit
            try:
                out.append(int(v))
            except ValueError:
                raise ParamError("--sweep", f"{key}: expected whole numbers{' of ' + unit if unit else ''}, "
                                 f"got {v!r}") from None
        else:
            try:
                x = float(v)
            except ValueError:
                raise ParamError("--sweep", f"{key}: expected numbers, got {v!r}") from None
            if not math.isfinite(x):
                raise ParamError("--sweep", f"{key}: values must be finite, got {v!r}")
            if key in _TARGET and x <= 0:
                raise ParamError("--sweep", f"{key}: ratios must be > 0, got {v!r}")
            out.append(x)
    if len(set(out)) != len(out):
        raise ParamError("--sweep", f"{key}: a value is repeated in {vals!r}")
    return Sweep(key, tuple(out))


def check_sweeps(sweeps: list[Sweep]) -> None:
    seen: dict[str, str] = {}
    for s in sweeps:
        target = _TARGET.get(s.key, s.key)
        if target in seen:
            raise ParamError("--sweep", f"{s.key} and {seen[target]} both set {target}; sweep it once")
        seen[target] = s.key
    n = math.prod(len(s.values) for s in sweeps) if sweeps else 1
    if n > MAX_PANELS:
        raise ParamError("--sweep", f"{n} panels is more than {MAX_PANELS}; sweep fewer values")


def grid_shape(sweeps: list[Sweep]) -> tuple[int, int]:
    """``(rows, cols)``: the first sweep along the columns, the product of the rest down the rows."""
    if not sweeps:
        return 1, 1
    return math.prod(len(s.values) for s in sweeps[1:]), len(sweeps[0].values)


def fmt_value(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


@dataclasses.dataclass(frozen=True)
class Panel:
    """One panel: its place on the grid, its swept values and the run it shows."""

    index: int
    row: int
    col: int
    combo: tuple  # ((key, value), ...)
    params: RunParams
    options: MapOptions

    @property
    def label(self) -> str:
        return "  ".join(f"{k}={fmt_value(v)}" for k, v in self.combo)

    @property
    def name(self) -> str:
        return f"panel_{self.index:03d}"


def apply_combo(base: RunParams, options: MapOptions, combo) -> tuple[RunParams, MapOptions]:
    """The run of one panel: ``base``/``options`` with the swept values set."""
    changes: dict = {}
    ochanges: dict = {}
    for key, v in combo:
        if key == "m2/m1":
            changes["m2"] = v * base.m1
        elif key == "l2/l1":
            changes["l2"] = v * base.l1
        elif key in _OPTION_NUMBERS:
            ochanges[key] = v
        else:
            changes[key] = v
    label = ", ".join(f"{k}={fmt_value(v)}" for k, v in combo)
    try:
        params = base.replace(**changes) if changes else base
        opts = dataclasses.replace(options, **ochanges) if ochanges else options
    except ParamError as e:
        raise ParamError("--sweep", f"{label}: {e.option}: {e.message}") from None
    return params, opts


def plan(kind: str, base: RunParams, options: MapOptions, sweeps: list[Sweep]) -> list[Panel]:
    """Every panel of the atlas, validated (a bad combination raises ParamError naming --sweep)."""
    check_sweeps(sweeps)
    rows, cols = grid_shape(sweeps)
    first = [((sweeps[0].key, v),) for v in sweeps[0].values] if sweeps else [()]
    rest = list(itertools.product(*[[(s.key, v) for v in s.values] for s in sweeps[1:]]))
    panels = []
    for r, tail in enumerate(rest):
        for c, head in enumerate(first):
            combo = tuple(head) + tuple(tail)
            params, opts = apply_combo(base, options, combo)
            try:
                check_options(kind, params, opts)
            except ParamError as e:
                if combo:
                    label = ", ".join(f"{k}={fmt_value(v)}" for k, v in combo)
                    raise ParamError("--sweep", f"{label}: {e.option}: {e.message}") from None
                raise
            panels.append(Panel(len(panels), r, c, combo, params, opts))
    assert len(panels) == rows * cols
    return panels


# ------------------------------------------------------------------------------------------
# render settings, titles


@dataclasses.dataclass(frozen=True)
class RenderSettings:
    """How the figure is drawn: ``panel`` map edge in px (about), ``colormap`` (None: the map
    kind's default), ``scale`` ``shared`` (one colour range for every panel) or ``panel``;
    ``range``: ``(lo, hi)`` in the map's units, one colour scale fixed by hand for every
    panel (with ``scale`` shared; None: fitted to the values)."""

    panel: int = 256
    colormap: str | None = None
    scale: str = "shared"
    range: tuple | None = None

    def __post_init__(self):
        if self.range is not None:
            r = self.range
            if not (isinstance(r, (list, tuple)) and len(r) == 2 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in r)):
                raise ParamError("--scale", f"expected LO,HI (two finite numbers), got {r!r}")
            if self.scale != "shared":
                raise ParamError("--scale", "a scale fixed by hand is one scale for every panel (shared)")
            object.__setattr__(self, "range", (float(r[0]), float(r[1])))
        if isinstance(self.panel, bool) or not isinstance(self.panel, int) or not 32 <= self.panel <= 4096:
            raise ParamError("--panel", f"must be a whole number of pixels between 32 and 4096, got {self.panel!r}")
        if self.colormap is not None and self.colormap not in COLORMAPS:
            raise ParamError("--colormap", f"unknown colormap {self.colormap!r}; choose from {', '.join(COLORMAPS)}")
        if self.scale not in ("shared", "panel"):
            raise ParamError("--scale", f"unknown value {self.scale!r}; choose from shared, panel")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if self.range is None:
            del d["range"]  # as before fixed scales: a fitted atlas's JSON is unchanged
        else:
            d["range"] = list(self.range)
        return d


def figure_titles(kind: str, base: RunParams, options: MapOptions, sweeps: list[Sweep]) -> tuple[str, str]:
    """Figure title (the map and the system, each once; the model where it is not swept) and
    a subtitle listing, typeset, the settings shared by every panel."""
    swept = {_TARGET.get(s.key, s.key) for s in sweeps}
    title = figure.map_title(kind, None if "model" in swept else base.model)
    return title, figure.figure_subtitle(base, kind, options, swept)


#: how a panel title writes each swept key (choices are written as their value)
_SYMBOLS = {"m2/m1": "m₂/m₁", "l2/l1": "l₂/l₁", "m1": "m₁", "m2": "m₂", "l1": "l₁", "l2": "l₂", "g": "g",
            "omega1": "ω₁(0)", "omega2": "ω₂(0)", "dt": "Δt", "t_max": "tₘₐₓ", "delta0": "δ₀", "tol": "tol",
            "renorm": "renorm", "trust_tol": "tol"}


def _unit_of(kind: str, key: str, params: RunParams, options) -> str:
    """The typeset unit of swept ``key``'s values in a panel of ``params`` ("" if none)."""
    t = typeset.unit(params.time_unit_label)
    if key in ("t_max", "dt"):
        return t
    if key in ("omega1", "omega2"):
        return f"rad/{t}"
    if key in ("delta0", "tol"):
        return "rad"
    if key == "trust_tol":
        mk = MAP_KINDS[kind]
        return typeset.unit(mk.units(params, mk.options_of(options)))
    if params.time_unit == "seconds" and key in ("l1", "l2", "g"):
        return "m" if key != "g" else "m/s²"
    if key in _OPTION_NUMBERS:
        return _OPTION_NUMBERS[key].unit
    return ""


def panel_title(kind: str, combo, params: RunParams, options) -> str:
    """A panel's title: its swept values, typeset with their units (``m₂/m₁ = 0.5, tₘₐₓ =
    30 √(l₁/g)``); empty without sweeps (the figure's title names the map)."""
    parts = []
    for key, v in combo:
        if key in _CHOICES:
            parts.append(f"{v} model" if key == "model" else str(v))
            continue
        unit = _unit_of(kind, key, params, options)
        text = typeset.number(v) if isinstance(v, float) else str(v)
        parts.append(f"{_SYMBOLS.get(key, key)} = {text}" + (f" {unit}" if unit else ""))
    return ", ".join(parts)


# ------------------------------------------------------------------------------------------
# computing and saving


@dataclasses.dataclass
class PanelData:
    """A panel's saved map: ``values`` float64 and ``status`` int32 (H, W), and its JSON."""

    meta: dict
    values: np.ndarray
    status: np.ndarray


@dataclasses.dataclass
class AtlasData:
    """Everything the figure is drawn from (what ``NAME.atlas/`` holds)."""

    meta: dict
    panels: list[PanelData]

    @property
    def kind(self) -> str:
        return self.meta["map"]


def compute_atlas(kind: str, panels: list[Panel], sweeps: list[Sweep], base: RunParams, options: MapOptions,
                  render: RenderSettings, device: str = "auto", tile_size: int | None = None,
                  progress: bool = False, log=None) -> AtlasData:
    """Integrate every panel (one :func:`dpwarp.maps.compute_map` run each) into an AtlasData."""
    out = []
    for p in panels:
        n_tiles = len(_tiles_of(p.params, tile_size, device))
        bar = Progress(n_tiles * p.params.n_steps, f"panel {p.index + 1}/{len(panels)}", enabled=progress, tiles=n_tiles)
        r = compute_map(kind, p.params, p.options, device, tile_size=tile_size, progress=bar)
        meta = {
            "panel": p.index, "row": p.row, "col": p.col, "label": p.label,
            "combo": [[k, v] for k, v in p.combo],
            "params": p.params.to_dict(), "options": p.options.to_dict(),
            "n_steps": p.params.n_steps, "step": p.params.h, "time_unit": p.params.time_unit_label,
            **describe_map(kind, p.params, p.options),
            "grid": "column j: theta1 increasing left to right; row i: theta2 decreasing top to bottom; pixel centres",
            "theta1_range": list(p.params.theta1_edges()), "theta2_range": list(p.params.theta2_edges()),
            "elapsed_s": r.elapsed_s, "pendulum_steps": r.pendulum_steps,
            "pendulum_steps_per_s": r.steps_per_second, "devices": r.devices, "tile_size": r.tile_size,
            "status_counts": status_counts(kind, r.status),
        }
        if log:
            log(f"panel {p.index + 1}/{len(panels)} ({p.label or kind}): {r.pendulum_steps:.3e} pendulum-steps in "
                f"{r.elapsed_s:.2f} s = {r.steps_per_second:.3e} steps/s")
        out.append(PanelData(meta, r.values, r.status))
    title, subtitle = figure_titles(kind, base, options, sweeps)
    rows, cols = grid_shape(sweeps)
    meta = {
        "format": FORMAT, "version": VERSION, "map": kind, "title": title, "subtitle": subtitle,
        "rows": rows, "cols": cols, "sweeps": [s.to_list() for s in sweeps],
        "base_params": base.to_dict(), "base_options": options.to_dict(), "render": render.to_dict(),
        "panels": [{"file": p.name, "label": p.label, "row": p.row, "col": p.col} for p in panels],
    }
    return AtlasData(meta, out)


def _tiles_of(params, tile_size, device):
    from .devices import resolve
    from .engine import default_tile_size
    from .grid import tiles

    return tiles(params.res, tile_size or default_tile_size(resolve(device)[0], params.res))


def data_folder(prefix: Path) -> Path:
    """``NAME`` → ``NAME.atlas`` (the folder beside ``NAME.png``)."""
    prefix = Path(prefix)
    return prefix.with_name(prefix.name + DATA_SUFFIX)


def check_out(prefix: Path) -> None:
    """Fail early, before any work: ``NAME.atlas`` must be absent or an atlas data folder (it
    would be replaced)."""
    folder = data_folder(Path(prefix))
    if folder.exists() and not (folder.is_dir() and (folder / "atlas.json").is_file()):
        raise OutputError(f"{str(folder)!r} exists and is not an atlas data folder; choose another --out")


def _npy_bytes(a: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode()


def _jsonable(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def output_plan(prefix: Path) -> OutputPlan:
    """The atlas's :class:`~dpwarp.output.OutputPlan`: ``NAME.png`` and the ``NAME.atlas/``
    data folder (which must be absent or an atlas data folder: :func:`check_out`)."""
    prefix = Path(prefix)
    check_out(prefix)
    return OutputPlan(prefix, [prefix.name + ".png"], [data_folder(prefix).name])


def write_atlas(prefix: Path, data: AtlasData, png: bytes, layout: dict) -> list[Path]:
    """Write ``NAME.atlas/`` and ``NAME.png`` all or nothing (:func:`output_plan`): both are
    built under temporary names, then renamed together (an older atlas of the same name
    survives any failure)."""
    prefix = Path(prefix)
    with output_plan(prefix) as plan:
        plan.write(prefix.name + ".png", png)
        tmp = plan.temp_dir(data_folder(prefix).name)
        meta = dict(data.meta, layout=layout)
        for pd, entry in zip(data.panels, data.meta["panels"]):
            write_bytes(tmp / f"{entry['file']}.npy", _npy_bytes(pd.values))
            write_bytes(tmp / f"{entry['file']}.status.npy", _npy_bytes(pd.status))
            write_bytes(tmp / f"{entry['file']}.json", _json_bytes(pd.meta))
        write_bytes(tmp / "atlas.json", _json_bytes(meta))
        return plan.commit()


def resolve_data(path: str | os.PathLike) -> Path:
    """The data folder named by ``--from-data``: ``NAME.atlas``, ``NAME`` or ``NAME.png``."""
    p = Path(path).expanduser()
    cands = [p]
    if p.suffix == ".png":
        cands.append(data_folder(p.with_suffix("")))
    if p.suffix != DATA_SUFFIX:
        cands.append(data_folder(p))
    for c in cands:
        if c.is_dir() and (c / "atlas.json").is_file():
            return c
    raise ParamError("--from-data", f"no atlas data at {str(path)!r} (expected a NAME{DATA_SUFFIX}/ folder with atlas.json)")


_PANEL_FILE_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")  # a plain name: no folder, no "..", stays inside NAME.atlas/


def _bad(folder: Path, what: str) -> ParamError:
    return ParamError("--from-data", f"{folder / 'atlas.json'}: {what}")


def _check_fields(folder: Path, where: str, obj, required: dict, optional: dict = None) -> None:
    """``obj`` must be a dict holding every ``required`` key with a value of its type(s),
    and nothing but ``required`` and ``optional`` keys."""
    optional = optional or {}
    if not isinstance(obj, dict):
        raise _bad(folder, f"{where} is a JSON {type(obj).__name__}, expected an object")
    missing = sorted(set(required) - set(obj))
    if missing:
        raise _bad(folder, f"{where} lacks {', '.join(missing)}")
    unknown = sorted(set(obj) - set(required) - set(optional))
    if unknown:
        raise _bad(folder, f"{where} has unknown keys {', '.join(unknown)} (written by another version?)")
    for k, types in {**required, **optional}.items():
        if k in obj and (not isinstance(obj[k], types) or (isinstance(obj[k], bool) and bool not in
                                                            (types if isinstance(types, tuple) else (types,)))):
            raise _bad(folder, f"{where}: {k} is {obj[k]!r}, of the wrong type")


_ATLAS_KEYS = {"format": str, "version": int, "map": str, "title": str, "rows": int, "cols": int, "render": dict,
               "panels": list}
_ATLAS_OPTIONAL = {"subtitle": str, "sweeps": list, "base_params": dict, "base_options": dict, "layout": dict}
_ENTRY_KEYS = {"file": str}
_ENTRY_OPTIONAL = {"label": (str, type(None)), "row": int, "col": int}


def load_atlas(path: str | os.PathLike) -> AtlasData:
    """Read an atlas data folder back.  Checks everything the figure is drawn from: the
    format, every key and its type (unknown keys are refused), the grid (1 … MAX_PANELS
    panels, rows × cols), that panel files are plain names inside the folder, each panel's
    parameters (a valid RunParams) and array shapes.  Any fault is a
    :class:`~dpwarp.params.ParamError` naming ``--from-data``."""
    folder = resolve_data(path)
    try:
        meta = parse_json((folder / "atlas.json").read_text())
    except (OSError, ValueError) as e:
        raise ParamError("--from-data", f"{folder / 'atlas.json'}: unreadable ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise ParamError("--from-data", f"{folder}: not a version-{VERSION} {FORMAT} folder")
    _check_fields(folder, "atlas.json", meta, _ATLAS_KEYS, _ATLAS_OPTIONAL)
    if meta["map"] not in MAP_KINDS:
        raise _bad(folder, f"unknown map kind {meta['map']!r}")
    rows, cols, entries = meta["rows"], meta["cols"], meta["panels"]
    if not 1 <= len(entries) <= MAX_PANELS:
        raise _bad(folder, f"{len(entries)} panels (expected 1 to {MAX_PANELS})")
    if not (1 <= rows and 1 <= cols and len(entries) <= rows * cols <= MAX_PANELS):
        raise _bad(folder, f"a grid of {rows} x {cols} cannot hold its {len(entries)} panels")
    _check_fields(folder, "render", meta["render"], {}, {"panel": int, "colormap": (str, type(None)), "scale": str,
                                                        "range": list})
    try:
        RenderSettings(**meta["render"])
    except ParamError as e:
        raise _bad(folder, f"render: {e.message}") from None
    panels = []
    names = set()
    for k, entry in enumerate(entries):
        _check_fields(folder, f"panel {k}", entry, _ENTRY_KEYS, _ENTRY_OPTIONAL)
        name = entry["file"]
        if not _PANEL_FILE_RE.match(name) or name in names:
            raise _bad(folder, f"panel {k}: file name {name!r} is not a plain, unique name inside {folder}")
        names.add(name)
        try:
            pm = parse_json((folder / f"{name}.json").read_text())
            values = np.load(folder / f"{name}.npy", allow_pickle=False)
            status = np.load(folder / f"{name}.status.npy", allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise ParamError("--from-data", f"{folder}: panel {name} unreadable ({e})") from None
        if not isinstance(pm, dict) or not isinstance(pm.get("params"), dict):
            raise ParamError("--from-data", f"{folder}: {name}.json has no parameters")
        try:
            params = RunParams.from_dict(pm["params"])
        except (ParamError, TypeError) as e:
            raise ParamError("--from-data", f"{folder}: {name}.json: bad parameters ({e})") from None
        for key, types in (("options", dict), ("label", (str, type(None))), ("map_units", str)):
            if key in pm and not isinstance(pm[key], types):
                raise ParamError("--from-data", f"{folder}: {name}.json: {key} is {pm[key]!r}, of the wrong type")
        combo = pm.get("combo")
        if combo is not None and not (isinstance(combo, list) and all(
                isinstance(c, list) and len(c) == 2 and c[0] in SWEEP_KEYS and isinstance(c[1], (str, int, float))
                and not isinstance(c[1], bool) for c in combo)):
            raise ParamError("--from-data", f"{folder}: {name}.json: combo is {combo!r}, expected [[key, value], ...]")
        for axis in ("theta1_range", "theta2_range"):
            r = pm.get(axis)
            if not (isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                                 and math.isfinite(x) for x in r) and r[0] < r[1]):
                raise ParamError("--from-data", f"{folder}: {name}.json: {axis} is {r!r}, expected [low, high]")
        shape = params.map_shape
        ch = MAP_KINDS[meta["map"]].channels(params)  # a map of several values a pixel is (H, W, C)
        if values.shape != (shape if ch == 1 else shape + (ch,)) or status.shape != shape or \
                values.dtype != np.float64 or not np.issubdtype(status.dtype, np.integer):
            raise ParamError("--from-data", f"{folder}: panel {name} arrays do not match res "
                             f"{params.width}x{params.height}")
        panels.append(PanelData(pm, values, status))
    return AtlasData(meta, panels)


# ------------------------------------------------------------------------------------------
# drawing


def _bar_scales(data: AtlasData, render: RenderSettings) -> list[ColorScale]:
    kind = data.kind
    if render.range is not None:  # fixed by hand: the same for every panel
        return [fixed_scale(kind, *render.range, colormap=render.colormap)] * len(data.panels)
    params = [RunParams.from_dict(pd.meta["params"]) for pd in data.panels]
    if render.scale == "panel" or MAP_KINDS[kind].categorical:
        return [color_scale(kind, [pd.values], p, render.colormap) for pd, p in zip(data.panels, params)]
    longest = max(params, key=lambda p: (p.t_max, -p.h))
    shared = color_scale(kind, [pd.values for pd in data.panels], longest, render.colormap)
    return [shared] * len(data.panels)


def _key_of(kind: str, scale: ColorScale, pd: PanelData) -> tuple:
    """What a panel's key shows, hashable, without its NaN swatch: ``("legend", entries,
    title)`` or ``("bar", BarSpec)`` (two panels with equal keys can share one)."""
    mk = MAP_KINDS[kind]
    own = _saved_options(mk, pd)
    title = mk.key_title(pd.meta.get("map_units", ""), own)
    if mk.legend is not None:
        # the panel's own run: a swept integrator changes the codes it can give
        entries = mk.legend(RunParams.from_dict(pd.meta["params"]), own)
        return ("legend", tuple((tuple(int(c) for c in color), label) for _, color, label in entries), title)
    return ("bar", figure.BarSpec(scale.lo, scale.hi, scale.log, scale.colormap, title))


def _draw_key(kind: str, key: tuple, pds: list[PanelData], height: int):
    """The key ``key`` (from :func:`_key_of`) ``height`` px tall for the panels ``pds``: a
    colourbar gets a NaN swatch where one of them has NaN pixels."""
    if key[0] == "legend":
        return figure.legend(list(key[1]), height, key[2])
    mk = MAP_KINDS[kind]
    missing = (mk.missing_color, mk.missing_label) if any(np.isnan(pd.values).any() for pd in pds) else None
    return figure.colorbar(dataclasses.replace(key[1], missing=missing), height)


def _saved_options(mk, pd: PanelData):
    """The kind's own options saved with a panel (the defaults where none are saved)."""
    saved = pd.meta.get("options")
    try:
        return mk.options_of(saved if isinstance(saved, dict) else None)
    except (ParamError, TypeError) as e:
        raise ParamError("--from-data", f"panel {pd.meta.get('panel')}: bad map options ({e})") from None


def _panel_title(kind: str, pd: PanelData) -> str:
    """The panel's title from its saved sweep values (its saved label where there are none
    saved, as in older data folders)."""
    combo = pd.meta.get("combo")
    if combo is None:
        return pd.meta.get("label") or ""
    return panel_title(kind, [tuple(c) for c in combo], RunParams.from_dict(pd.meta["params"]),
                       _saved_options(MAP_KINDS[kind], pd))


def render_atlas(data: AtlasData, render: RenderSettings | None = None) -> tuple[np.ndarray, dict]:
    """Draw the atlas figure from its data alone; returns (BGR image, layout dict with the
    boxes ``[x, y, w, h]`` of the title, of every panel's map and title, and of the keys:
    ``bar``, the one key of every panel where all panels' keys are the same (a shared
    colour scale, the same legend), else each panel's own ``bar``)."""
    render = render or RenderSettings(**data.meta["render"])
    kind = data.kind
    scales = _bar_scales(data, render)
    keys = [_key_of(kind, sc, pd) for pd, sc in zip(data.panels, scales)]
    shared = len(set(keys)) == 1
    panels = []
    n, cols = len(data.panels), data.meta["cols"]
    for k, (pd, sc, key) in enumerate(zip(data.panels, scales, keys)):
        h, w = pd.values.shape[:2]
        disp = figure.display_size(w if w == h else (w, h), render.panel)
        img = map_image(kind, pd.values, pd.status, sc)
        side = None if shared else _draw_key(kind, key, [pd], figure.display_dims(disp)[1])
        # the axes are named once a row (left column) and once a column (lowest panel)
        x_label = figure.X_LABEL if k + cols >= n else ""
        y_label = figure.Y_LABEL if k % cols == 0 else ""
        panels.append(figure.panel(img, _panel_title(kind, pd), tuple(pd.meta["theta1_range"]),
                                   tuple(pd.meta["theta2_range"]), side, disp, x_label, y_label))
    one = (lambda height: _draw_key(kind, keys[0], data.panels, height)) if shared else None
    fig, lays, tbox, bar = figure.grid_figure(panels, data.meta["rows"], data.meta["cols"], data.meta["title"],
                                              data.meta.get("subtitle", ""), key=one)
    layout = {
        "figure_size": [fig.shape[1], fig.shape[0]],
        "title": tbox.to_list(),
        "bar": bar.to_list() if bar is not None else None,
        "panels": [{"map": lay.map.to_list(), "title": lay.title.to_list(),
                    **({"bar": lay.bar.to_list()} if lay.bar is not None else {})} for lay in lays],
        "color_scales": [sc.to_dict() for sc in scales],
        "render": render.to_dict(),
    }
    return fig, layout


def png_bytes(image: np.ndarray) -> bytes:
    return encode_png(image)
