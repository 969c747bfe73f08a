"""``flipmap``: a flip-time map of the double pendulum (or --map ftle|horizon|energy|trust|lyapunov), written as PNG + NPY + JSON."""

from __future__ import annotations

import json
import sys

from ..kernels.status import Status
from ..map_jobs import FlipTile
from ..maps import MAP_KINDS, fixed_scale
from ..tiled_run import TiledRun
from .map_args import add_map_arguments, options_from_args
from ..output import check_writable
from ..params import ParamError
from ..render import COLORMAPS, flip_bands_image, flip_time_image, parse_color
from .common import (FIGURE_SUFFIX, CleanParser, add_color_range, add_figure, add_integration, add_physics, add_scale,
                     add_window, check_map_outputs, check_scale, check_tile, figure_writer, params_from_args, run_cli,
                     run_metadata)

PROG = "dpwarp flipmap"


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Flip-time map of the double pendulum: for each start (θ1, θ2) at rest, the time until "
        "either arm first passes upright. Writes NAME.png (the fractal, W × H pixels: --res), NAME.npy "
        "(float64 (H, W) flip times in the time unit, NaN = no flip within t_max) and NAME.json (everything needed to "
        "reproduce the run).",
    )
    add_physics(p)
    add_window(p)
    add_integration(p)
    add_map_arguments(p)
    g = p.add_argument_group("image and output")
    g.add_argument("--render", choices=("log", "bands"), default="log",
                   help="log: log-scaled flip time through --colormap; bands: Wikipedia's bands "
                   "(green ≤ 10, red ≤ 100, purple ≤ 1000, blue ≤ 10000 time units). Default %(default)s")
    g.add_argument("--colormap", choices=sorted(COLORMAPS), default=None,
                   help="for --render log (default: the map kind's own, "
                   + ", ".join(f"{k.colormap} for {k.name}" for k in MAP_KINDS.values() if k.colormap) + ")")
    g.add_argument("--never-color", default=None,
                   help="colour of starts that do not flip within t_max, #rrggbb or r,g,b (default black for log, white for bands)")
    g.add_argument("--no-energy-skip", action="store_true",
                   help="integrate even the starts whose energy is too low to ever flip (for checking)")
    add_color_range(g, "--render log: a fixed colour scale from LO to HI in the map's units, log10 where the map's "
                    "scale is (flip: flip time in time units, LO from HI/1e6 to 0.999*HI; horizon: time units; "
                    "energy: its drift unit, LO > 0; ftle: 1/time unit, linear). Default: fitted to the map's values. "
                    "A negative LO is written --scale=-0.1,0.5")
    add_figure(g)
    g.add_argument("--out", default="flipmap", help="output prefix: writes OUT.png, OUT.npy, OUT.json (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    add_scale(p)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.render == "bands" and a.colormap is not None:
        raise ParamError("--colormap", f"{a.colormap} applies to --render log; --render bands draws Wikipedia's "
                         "fixed band colours (leave --colormap out, or use --render log)")
    if a.colormap is None:
        a.colormap = MAP_KINDS[a.map].colormap
    if a.scale is not None and a.render != "log":
        raise ParamError("--scale", f"applies to --render log; --render {a.render} draws fixed band colours")
    # the scale given by hand, checked against the map kind before any work
    fixed = fixed_scale(a.map, *a.scale, colormap=a.colormap) if a.scale is not None else None
    params = params_from_args(a, energy_skip=not a.no_energy_skip)
    check_tile(a)
    check_scale(a)
    options = options_from_args(a)  # checks the --map options even for the flip map
    if a.map != "flip":
        from .atlas import sensitivity_main  # the sensitivity maps share the atlas CLI module

        return sensitivity_main(PROG, a, argv, params, options, fixed)
    try:
        never = parse_color(a.never_color if a.never_color is not None else
                            ("#ffffff" if a.render == "bands" else "#000000"))
    except ValueError as e:
        raise ParamError("--never-color", str(e)) from None
    prefix = check_writable(a.out)
    check_map_outputs(a, prefix, params)
    log = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    # tiles go to OUT.tiles/ (resumable); the outputs are assembled from them (docs/scale.md)
    run = TiledRun.from_args(a, prefix, params, {"map": "flip_time", "params": params.to_dict()}, FlipTile,
                             description="flip map", log=log, kind="flip")
    with run:
        return _compute_and_write(a, argv, params, never, prefix, run, fixed)


def _compute_and_write(a, argv, params, never, prefix, run, fixed=None) -> int:
    if not a.quiet:
        print(f"{PROG}: {params.width}×{params.height} {params.physics_label()}, t_max {params.t_max:g} "
              f"{params.time_unit_label}, {params.integrator} {params.precision}, on {run.where()}",
              file=sys.stderr)
    r = run.compute()
    st = run.store.stats()

    # the colour scale's lower end is the whole map's smallest flip time, as flip_time_image takes it,
    # its upper end t_max (or both as given by --scale)
    t_min = st.finite_min if st.finite_min is not None else params.t_max * 1e-4
    t_top = params.t_max
    if fixed is not None:
        t_min, t_top = fixed.lo, fixed.hi
    if a.render == "bands":
        def render(v, s):
            return flip_bands_image(v, never_color=never)
    else:
        def render(v, s):
            return flip_time_image(v, t_top, a.colormap, never_color=never, t_min=t_min)
    counts = {s.name.lower(): int(st.status_counts.get(int(s), 0)) for s in Status}
    meta = {
        **run_metadata(PROG, argv, params, run, r, st, counts),
        "map": "flip_time",
        "map_units": params.time_unit_label,
        "map_dtype": "float64",
        "map_nan_means": "no flip within t_max (or energy too low to ever flip)",
        "render": {"mode": a.render, "colormap": a.colormap, "never_color_bgr": list(never)},
    }
    if a.render == "log":  # the log scale drawn (flip time, time units): fitted, or fixed by --scale
        meta["render"]["scale"] = {"lo": max(min(t_min, t_top * 0.999), t_top * 1e-6), "hi": t_top, "log": True,
                                   "fixed": fixed is not None}
    axes = {"x": list(params.theta1_edges()), "y": list(params.theta2_edges()), "x_label": "θ1", "y_label": "θ2"}
    extra = {".json": (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()}
    if a.figure:
        lo = max(min(t_min, t_top * 0.999), t_top * 1e-6)  # as flip_time_image clamps it
        extra[FIGURE_SUFFIX] = figure_writer(run, params, render, "flip", lo, t_top, True, a.colormap,
                                             params.time_unit_label, never, mode=a.render)
    written = run.write(render, extra, axes)
    if not a.quiet:
        flipped = counts["flipped"]
        print(f"{PROG}: {flipped} of {params.pixels} starts flipped; {run.summary()}", file=sys.stderr)
        print(f"{PROG}: wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv, resumes=True)  # every map kind runs through NAME.tiles/


if __name__ == "__main__":
    sys.exit(entry())
