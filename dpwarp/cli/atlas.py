"""``atlas``: one map kind over a sweep of parameters, drawn as one figure (PNG) with every
panel's raw map saved beside it; ``--from-data`` re-draws a saved atlas without integrating."""

from __future__ import annotations

import sys

from .. import devices
from ..atlas import (
    SWEEP_KEYS,
    RenderSettings,
    check_out,
    compute_atlas,
    load_atlas,
    parse_sweep,
    plan,
    png_bytes,
    render_atlas,
    write_atlas,
)
from ..maps import add_map_arguments, options_from_args
from ..output import check_writable, write_bytes
from ..params import ParamError
from ..render import COLORMAPS
from .common import CleanParser, add_integration, add_physics, add_window, check_tile, params_from_args, run_cli

PROG = "atlas"

#: options that still apply with --from-data (everything else is fixed by the saved data)
_RENDER_DESTS = {"out", "panel", "colormap", "scale", "quiet", "from_data", "help"}


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Sensitivity atlas: one map (--map) for every combination of the --sweep values, side by "
        "side in one figure with titles, axes in radians and colourbars with units. Writes OUT.png and "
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
    g.add_argument("--scale", choices=("shared", "panel"), default=None,
                   help="shared: one colour range for every panel (default); panel: each its own")
    g.add_argument("--out", default="atlas", help="output prefix: OUT.png and OUT.atlas/ (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _render_changes(a) -> dict:
    return {k: v for k, v in (("panel", a.panel), ("colormap", a.colormap), ("scale", a.scale)) if v is not None}


def _check_from_data_alone(p: CleanParser, a) -> None:
    for action in p._actions:
        dest = action.dest
        if dest in _RENDER_DESTS or not action.option_strings:
            continue
        if getattr(a, dest) != p.get_default(dest):
            raise ParamError(action.option_strings[0], "cannot be combined with --from-data (the saved data fixes it)")


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    log = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    if a.from_data is not None:
        _check_from_data_alone(p, a)
        data = load_atlas(a.from_data)
        render = RenderSettings(**{**data.meta["render"], **_render_changes(a)})
        prefix = check_writable(a.out)
        image, _ = render_atlas(data, render)
        path = prefix.with_name(prefix.name + ".png")
        write_bytes(path, png_bytes(image))
        log(f"re-drew {len(data.panels)} panels from saved data; wrote {path}")
        return 0

    render = RenderSettings(**_render_changes(a))
    base = params_from_args(a, energy_skip=not a.no_energy_skip)
    check_tile(a)
    options = options_from_args(a)
    sweeps = [parse_sweep(s) for s in a.sweep]
    panels = plan(a.map, base, options, sweeps)
    prefix = check_writable(a.out)
    check_out(prefix)
    dev = devices.resolve(a.device)[0]
    log(f"{a.map} atlas: {len(panels)} panels of {base.res}x{base.res}, on {devices.describe(dev)}")
    data = compute_atlas(a.map, panels, sweeps, base, options, render, dev, a.tile, progress=not a.quiet, log=log)
    image, layout = render_atlas(data, render)
    written = write_atlas(prefix, data, png_bytes(image), layout)
    log("wrote " + ", ".join(str(w) for w in written))
    return 0


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv)


if __name__ == "__main__":
    sys.exit(entry())
