"""``flipmap``: compute a flip-time map of the double pendulum and write PNG + NPY + JSON."""

from __future__ import annotations

import datetime
import platform
import sys

import numpy as np
import warp as wp

from .. import __version__, devices
from ..flipmap import compute_flip_map
from ..kernels.status import Status
from ..output import check_writable, write_json, write_npy, write_outputs, write_png
from ..params import ParamError
from ..render import COLORMAPS, flip_bands_image, flip_time_image, parse_color
from .common import CleanParser, add_integration, add_physics, add_window, check_tile, params_from_args, run_cli

PROG = "flipmap"


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Flip-time map of the double pendulum: for each start (θ1, θ2) at rest, the time until "
        "either arm first passes upright. Writes NAME.png (the fractal, res × res), NAME.npy (float64 "
        "flip times in the time unit, NaN = no flip within t_max) and NAME.json (everything needed to "
        "reproduce the run).",
    )
    add_physics(p)
    add_window(p)
    add_integration(p)
    g = p.add_argument_group("image and output")
    g.add_argument("--render", choices=("log", "bands"), default="log",
                   help="log: log-scaled flip time through --colormap; bands: Wikipedia's bands "
                   "(green ≤ 10, red ≤ 100, purple ≤ 1000, blue ≤ 10000 time units). Default %(default)s")
    g.add_argument("--colormap", choices=sorted(COLORMAPS), default="viridis", help="for --render log (default %(default)s)")
    g.add_argument("--never-color", default=None,
                   help="colour of starts that do not flip within t_max, #rrggbb or r,g,b (default black for log, white for bands)")
    g.add_argument("--no-energy-skip", action="store_true",
                   help="integrate even the starts whose energy is too low to ever flip (for checking)")
    g.add_argument("--out", default="flipmap", help="output prefix: writes OUT.png, OUT.npy, OUT.json (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    params = params_from_args(a, energy_skip=not a.no_energy_skip)
    check_tile(a)
    try:
        never = parse_color(a.never_color or ("#ffffff" if a.render == "bands" else "#000000"))
    except ValueError as e:
        raise ParamError("--never-color", str(e)) from None
    prefix = check_writable(a.out)
    devs = devices.resolve(a.device)
    dev = devs[0]
    if not a.quiet:
        print(f"{PROG}: {params.res}×{params.res} {params.model} model, t_max {params.t_max:g} "
              f"{params.time_unit_label}, {params.integrator} {params.precision}, on {devices.describe(dev)}",
              file=sys.stderr)
    r = compute_flip_map(params, dev, tile_size=a.tile, progress=not a.quiet)

    if a.render == "bands":
        image = flip_bands_image(r.values, never_color=never)
    else:
        image = flip_time_image(r.values, params.t_max, a.colormap, never_color=never)
    counts = {s.name.lower(): int((r.status == s).sum()) for s in Status}
    meta = {
        "program": PROG,
        "dpwarp_version": __version__,
        "warp_version": wp.config.version,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": [PROG] + (sys.argv[1:] if argv is None else list(argv)),
        "params": params.to_dict(),
        "n_steps": params.n_steps,
        "step": params.h,
        "time_unit": params.time_unit_label,
        "map": "flip_time",
        "map_units": params.time_unit_label,
        "map_dtype": "float64",
        "map_nan_means": "no flip within t_max (or energy too low to ever flip)",
        "grid": "column j: theta1 increasing left to right; row i: theta2 decreasing top to bottom; pixel centres",
        "theta1_range": list(params.theta1_edges()),
        "theta2_range": list(params.theta2_edges()),
        "render": {"mode": a.render, "colormap": a.colormap, "never_color_bgr": list(never)},
        "device": devices.describe(dev),
        "dtype": params.precision,
        "tile_size": r.tile_size,
        "elapsed_s": r.elapsed_s,
        "pendulum_steps": r.pendulum_steps,
        "pendulum_steps_per_s": r.steps_per_second,
        "status_counts": counts,
        "host": platform.node(),
        "python": platform.python_version(),
    }
    written = write_outputs(prefix, {
        ".npy": lambda p: write_npy(p, r.values),
        ".png": lambda p: write_png(p, image),
        ".json": lambda p: write_json(p, meta),
    })
    if not a.quiet:
        flipped = counts["flipped"]
        print(f"{PROG}: {flipped} of {params.res ** 2} starts flipped; {r.pendulum_steps:.3e} pendulum-steps in "
              f"{r.elapsed_s:.2f} s = {r.steps_per_second:.3e} steps/s", file=sys.stderr)
        print(f"{PROG}: wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    return 0


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv)


if __name__ == "__main__":
    sys.exit(entry())
