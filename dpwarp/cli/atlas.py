"""``atlas``: one map kind over a sweep of parameters, drawn as one figure (PNG) with every
panel's raw map saved beside it; ``--from-data`` re-draws a saved atlas without integrating."""

from __future__ import annotations

import argparse
import sys

from .. import devices
from ..atlas import (
    SWEEP_KEYS,
    RenderSettings,
    compute_atlas,
    load_atlas,
    parse_sweep,
    plan,
    png_bytes,
    render_atlas,
    write_atlas,
)
from ..atlas import output_plan as atlas_output_plan
from .map_args import add_map_arguments, options_from_args
from ..output import OutputPlan, check_writable
from ..maps import fixed_scale
from ..params import ParamError
from ..render import COLORMAPS
from ..typeset import check_font
from .common import (FIGURE_SUFFIX, CleanParser, given_options, add_integration, add_physics, add_window, check_map_outputs,
                     check_tile, figure_writer, params_from_args, run_cli, run_metadata, scale_range)

PROG = "dpwarp atlas"

#: options that still apply with --from-data (everything else is fixed by the saved data)
_RENDER_DESTS = {"out", "panel", "colormap", "scale", "quiet", "from_data", "help"}


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Sensitivity atlas: one map (--map) for every combination of the --sweep values, side by "
        "side in one figure with titles, axes in radians and a colourbar (or legend) with units, one for "
        "every panel where they share it. Writes OUT.png and "
        "OUT.atlas/ (atlas.json + panel_NNN.npy/.status.npy/.json); --from-data OUT.atlas re-draws it.",
    )
    add_physics(p)
    add_window(p, default_res=64)
    add_integration(p, default_t_max=50.0)
    add_map_arguments(p)
    p.set_defaults(map="ftle")
    g = p.add_argument_group("atlas")
    g.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a swept parameter (repeat for a grid: the first along the columns, the next down the rows). "
                   f"Keys: {', '.join(SWEEP_KEYS)}; m2/m1 and l2/l1 are ratios (m2 = r*m1, l2 = r*l1)")
    g.add_argument("--no-energy-skip", action="store_true",
                   help="trust/flip maps: integrate even the starts whose energy is too low to ever flip")
    g.add_argument("--from-data", default=None, metavar="DIR",
                   help="re-draw a saved atlas (OUT.atlas/, or OUT / OUT.png) without integrating; only --out, "
                   "--panel, --colormap and --scale may be given with it")
    g.add_argument("--panel", type=int, default=None, help="map size in the figure, px (about; default 256)")
    g.add_argument("--colormap", choices=sorted(COLORMAPS), default=None, help="default: the map kind's own")
    g.add_argument("--scale", type=_scale_arg, default=None, metavar="shared|panel|LO,HI",
                   help="shared: one colour range for every panel, fitted to all of them (default); panel: each "
                   "its own; LO,HI: one range fixed by hand for every panel, in the map's units, log10 where the "
                   "map's scale is (LO > 0 then; a negative LO is written --scale=-0.1,0.5)")
    g.add_argument("--out", default="atlas", help="output prefix: OUT.png and OUT.atlas/ (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _scale_arg(text: str):
    """``--scale``: ``shared``, ``panel`` or ``LO,HI`` (a tuple)."""
    if text in ("shared", "panel"):
        return text
    try:
        return scale_range(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"expected shared, panel or LO,HI ({e})") from None


def _render_changes(a) -> dict:
    d = {k: v for k, v in (("panel", a.panel), ("colormap", a.colormap)) if v is not None}
    if isinstance(a.scale, tuple):
        d.update(scale="shared", range=a.scale)
    elif a.scale is not None:
        d.update(scale=a.scale, range=None)  # a saved fixed range gives way to the mode asked for
    return d


def _given(argv: list[str] | None) -> set[str]:
    """The destinations of the options written on the command line (defaults left out)."""
    return given_options(build_parser, argv)


def _check_from_data_alone(p: CleanParser, argv) -> None:
    given = _given(argv)
    for action in p._actions:
        if action.dest in given and action.dest not in _RENDER_DESTS and action.option_strings:
            raise ParamError(action.option_strings[0], "cannot be combined with --from-data (the saved data fixes it)")


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    log = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    check_font()  # the figure's font: a missing or damaged file is one line before any work
    if a.from_data is not None:
        _check_from_data_alone(p, argv)
        data = load_atlas(a.from_data)
        render = RenderSettings(**{**data.meta["render"], **_render_changes(a)})
        if render.range is not None:
            fixed_scale(data.kind, *render.range)
        prefix = check_writable(a.out)
        with OutputPlan(prefix, [prefix.name + ".png"]) as out:  # checked (and a killed run's temporary removed)
            image, _ = render_atlas(data, render)
            out.write(prefix.name + ".png", png_bytes(image))
            (path,) = out.commit()
        log(f"re-drew {len(data.panels)} panels from saved data; wrote {path}")
        return 0

    render = RenderSettings(**_render_changes(a))
    if render.range is not None:
        fixed_scale(a.map, *render.range)  # checked against the map kind before any work
    base = params_from_args(a, energy_skip=not a.no_energy_skip)
    check_tile(a)
    options = options_from_args(a)
    sweeps = [parse_sweep(s) for s in a.sweep]
    panels = plan(a.map, base, options, sweeps)
    prefix = check_writable(a.out)
    atlas_output_plan(prefix)  # checked before any work (and a killed run's temporaries removed)
    dev = devices.resolve(a.device)[0]
    log(f"{a.map} atlas: {len(panels)} panels of {base.width}x{base.height}, on {devices.describe(dev)}")
    data = compute_atlas(a.map, panels, sweeps, base, options, render, dev, a.tile, progress=not a.quiet, log=log)
    image, layout = render_atlas(data, render)
    written = write_atlas(prefix, data, png_bytes(image), layout)
    log("wrote " + ", ".join(str(w) for w in written))
    return 0


# ------------------------------------------------------------------------------------------
# flipmap --map ftle|horizon|energy|trust: one sensitivity map, written like the flip map

#: above this size (its square: pixels) NAME.status.npy is not assembled (it stays in NAME.tiles/)
STATUS_NPY_MAX_RES = 16384


def sensitivity_main(prog: str, a, argv, params, options=None, fixed=None) -> int:
    """``flipmap --map KIND`` for the sensitivity maps: NAME.png (the map, W × H), NAME.npy
    (float64 values, NaN where undefined), NAME.status.npy (int8 status codes) and NAME.json,
    computed through the same resumable tile store as the flip map (NAME.tiles/).  ``fixed``:
    the colour scale given by ``--scale`` (None: fitted to the map's values)."""
    import json

    from ..tiled_run import TiledRun
    from ..maps import (MAP_KINDS, check_options, color_scale_from_range, describe, job_factory, map_image, store_key,
                        summary)
    from ..render import parse_color

    kind = a.map
    mk = MAP_KINDS[kind]
    options = options or options_from_args(a)
    check_options(kind, params, options)
    if a.render not in mk.renders:
        raise ParamError("--render", f"{a.render} does not apply to --map {kind} (it draws {', '.join(mk.renders)})")
    try:
        missing = parse_color(a.never_color) if a.never_color is not None else mk.missing_color
    except ValueError as e:
        raise ParamError("--never-color", str(e)) from None
    prefix = check_writable(a.out)
    status_npy = params.pixels <= STATUS_NPY_MAX_RES ** 2
    check_map_outputs(a, prefix, params, status_npy=status_npy, extra=mk.extra_files)
    log = (lambda msg: None) if a.quiet else (lambda msg: print(f"{prog}: {msg}", file=sys.stderr))
    key = store_key(kind, params, options)  # the kind's own options only: others' options change no tile
    run = TiledRun.from_args(a, prefix, params, key, job_factory(kind, options), description=f"{kind} map", log=log,
                             kind=kind, options=options)
    with run:
        log(f"{params.width}x{params.height} {kind} map, {params.model} model, t_max {params.t_max:g} "
            f"{params.time_unit_label}, {params.integrator} {params.precision}, on {run.where()}")
        r = run.compute()
        st = run.store.stats()
        scale = fixed or color_scale_from_range(kind, st.finite_min, st.finite_max, params, a.colormap)

        def render(v, s):
            return map_image(kind, v, s, scale, missing)

        extra, more = {}, {}
        if mk.extra_files:  # what the kind writes beside the map, from the whole map
            values, status = _whole_map(run.store)
            extra, more = mk.extras(values, status, params, mk.options_of(options), scale, prefix.name)
            del values, status
        counts = {s.name.lower(): int(st.status_counts.get(int(s), 0)) for s in mk.status_codes}
        meta = {
            **run_metadata(prog, argv, params, run, r, st, counts),
            "options": options.to_dict(),
            **describe(kind, params, options),
            **summary(kind, ((v, s) for _, v, s in run.store.iter_slabs()), params, options),
            "status_file": (prefix.name + ".status.npy") if status_npy else None,
            "status_dtype": "int8",
            "render": {**scale.to_dict(), "missing_color_bgr": list(missing), "fixed": fixed is not None},
            **more,
        }
        extra[".json"] = (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()
        if a.figure:
            extra[FIGURE_SUFFIX] = figure_writer(run, params, render, kind, scale.lo, scale.hi, scale.log, scale.colormap,
                                                 mk.units(params, mk.options_of(options)), missing, options=options)
        axes = {"x": list(params.theta1_edges()), "y": list(params.theta2_edges()), "x_label": "θ1", "y_label": "θ2"}
        written = run.write(render, extra, axes, status_npy=status_npy)
    log(f"{kind}: " + ", ".join(f"{k} {v}" for k, v in counts.items() if v) + f"; {run.summary()}")
    log("wrote " + ", ".join(str(w) for w in written))
    return 0


def _whole_map(store):
    """``(values, status)`` of a finished store's whole map, read slab by slab (values (H, W)
    or (H, W, C) float64, status (H, W) int32): what a kind's ``extras`` draws from
    (W · H · (C + 1) · 8 bytes in memory)."""
    import numpy as np

    shape = (store.height, store.width)
    ch = store.channels
    values = np.empty(shape if ch == 1 else shape + (ch,), dtype=np.float64)
    status = np.empty(shape, dtype=np.int32)
    for row0, v, s in store.iter_slabs():
        values[row0:row0 + v.shape[0]] = v
        status[row0:row0 + v.shape[0]] = s
    return values, status


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv)


if __name__ == "__main__":
    sys.exit(entry())
