"""``animate``: videos of the double pendulum (H.264 in MP4 or VP9 in WebM) that play in browsers.

Three kinds (``--mode``): the whole (θ1, θ2) grid moving, coloured by every pixel's
current angles; the flip map growing with a clock; one or a few pendulums drawn as
arms with trails, optionally beside twins.  See docs/videos.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from pathlib import Path

from .. import devices
from ..animate import MAX_FRAMES, ArmsScene, FlipGrowth, FrameClock, GridMotion, constant_step_solver, frame_count, render
from ..output import OutputError, OutputPlan, check_writable
from ..params import ParamError, parse_res, res_dims, res_text
from ..render import COLORMAPS, parse_color
from ..videofile import FORMATS, PRESETS, VideoError, VideoWriter, check_encoder, video_format
from .common import CleanParser, add_integration, add_physics, add_window, finite_float, params_from_args, run_cli

PROG = "dpwarp animate"
MAX_SIZE = 8192  # H.264's largest level (6.2) stops at 8192 × 4320


def size_arg(text: str) -> tuple[int, int]:
    parts = text.lower().replace("×", "x").split("x")
    try:
        if len(parts) == 1:
            w = h = int(parts[0])
        elif len(parts) == 2:
            w, h = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT or N (pixels), got {text!r}") from None
    return (w, h)


def start_arg(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected TH1,TH2 in radians, got {text!r}")
    return (finite_float(parts[0]), finite_float(parts[1]))


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Videos of the double pendulum. grid: every pixel of the (θ1, θ2) window is a pendulum "
        "started there, coloured by its current angles on a colour wheel of the torus (key in the corner); "
        "flip: the flip map growing, pixels lighting up as they flip, with a clock; arms: one or a few "
        "pendulums drawn as arms with trails, optionally beside twins started --twin away. The video covers "
        "t = 0 … --t-max in --seconds at --fps. Writes OUT (.mp4: H.264, .webm: VP9; both play in browsers) "
        "and OUT.json (e.g. animate.mp4.json: parameters and where the time went).",
    )
    p.add_argument("--mode", choices=("grid", "flip", "arms"), default="grid", help="what to show (default %(default)s)")
    add_physics(p)
    add_window(p, default_res=512)
    add_integration(p, default_t_max=20.0)
    g = p.add_argument_group("video")
    g.add_argument("--out", default="animate.mp4",
                   help="video file: .mp4 (H.264, yuv420p) or .webm (VP9); default %(default)s")
    g.add_argument("--fps", type=finite_float, default=30.0, help="frames per second of video (default %(default)s)")
    g.add_argument("--seconds", type=finite_float, default=10.0,
                   help="length of the video in seconds; it shows t = 0 … --t-max (default %(default)s)")
    g.add_argument("--size", type=size_arg, default=None, metavar="WxH or N",
                   help="frame size in pixels, even numbers (default: the --res W × H for grid and flip, pixels "
                   "enlarged sharp or shrunk by averaging; 720 high for arms)")
    g.add_argument("--quality", type=int, default=None,
                   help="constant-quality factor (CRF), lower is better and bigger: " +
                   ", ".join(f"{f.label} {f.quality_range[0]}–{f.quality_range[1]}, default {f.quality}" for f in FORMATS.values()))
    g.add_argument("--preset", choices=PRESETS, default="medium",
                   help="encoder speed: faster presets make bigger files (default %(default)s)")
    g.add_argument("--advance", choices=("fast", "plain"), default="fast",
                   help="grid mode: fast = the flip kernels' fixed-step loop (SIMD lanes on the CPU, pixel patches "
                   "on CUDA); plain = one pendulum per thread, the step of dpwarp.trajectory (default %(default)s)")
    g.add_argument("--bare", action="store_true", help="no clock, key or labels drawn on the frames")
    g.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    f = p.add_argument_group("flip mode")
    f.add_argument("--colormap", choices=sorted(COLORMAPS), default="viridis",
                   help="colour of the flip time, log scale as flipmap.py draws it (default %(default)s)")
    f.add_argument("--pending-color", default="#000000",
                   help="colour of pixels that have not flipped (yet), #rrggbb or r,g,b (default %(default)s)")
    f.add_argument("--flash", type=finite_float, default=6.0,
                   help="frames over which a pixel that flips fades from white to its colour; 0: no flash "
                   "(default %(default)s)")
    f.add_argument("--time-scale", choices=("log", "linear"), default="log",
                   help="log: the clock runs evenly in log t from the first flip to --t-max (flip times span "
                   "decades); linear: evenly in t (default %(default)s)")
    a = p.add_argument_group("arms mode")
    a.add_argument("--start", type=start_arg, action="append", default=None, metavar="TH1,TH2",
                   help="a pendulum's starting angles in rad (repeat for several panels; default 2.0,2.6)")
    a.add_argument("--twin", type=finite_float, default=0.0, metavar="DELTA0",
                   help="also draw a twin of each pendulum started DELTA0 rad away in θ1 (e.g. 1e-6; default 0: none)")
    a.add_argument("--trail", type=finite_float, default=3.0, help="time units of the tip's trail (default %(default)s; 0: none)")
    return p


def _check(a) -> tuple[int, Path]:
    if not 0 < a.fps <= 240:
        raise ParamError("--fps", f"must be in (0, 240], got {a.fps:g}")
    if a.seconds <= 0:
        raise ParamError("--seconds", f"must be > 0, got {a.seconds:g}")
    frames = frame_count(a.fps, a.seconds)
    if not 2 <= frames <= MAX_FRAMES:
        raise ParamError("--seconds", f"{a.fps:g} fps × {a.seconds:g} s is {frames} frames; need 2 … {MAX_FRAMES}")
    if a.size is not None:
        w, h = a.size
        if not (2 <= w <= MAX_SIZE and 2 <= h <= MAX_SIZE) or w % 2 or h % 2:
            raise ParamError("--size", f"{w}x{h}: width and height must be even and within 2 … {MAX_SIZE} "
                             "(4:2:0 video halves the chroma resolution)")
    elif a.mode != "arms" and any(n % 2 for n in res_dims(parse_res(a.res))):
        raise ParamError("--res", f"{res_text(parse_res(a.res), 'x')} has an odd side; 4:2:0 video needs an even frame "
                         "size: give an even --res or a --size")
    if a.mode != "arms" and max(res_dims(parse_res(a.res))) > MAX_SIZE:
        raise ParamError("--res", f"at most {MAX_SIZE} a side for a video, got {res_text(parse_res(a.res), 'x')}")
    if a.twin < 0 or a.twin >= 1:
        raise ParamError("--twin", f"must be in [0, 1) rad, got {a.twin:g}")
    if a.trail < 0:
        raise ParamError("--trail", f"must be >= 0, got {a.trail:g}")
    if a.flash < 0:
        raise ParamError("--flash", f"must be >= 0, got {a.flash:g}")
    if a.start and len(a.start) > 16:
        raise ParamError("--start", f"at most 16 pendulums, got {len(a.start)}")
    for s in a.start or ():
        if not all(-math.pi < v < math.pi for v in s):
            raise ParamError("--start", f"{s[0]:g},{s[1]:g}: angles must lie inside (−π, π)")
    if a.tile is not None and not 1 <= a.tile <= 16384:
        raise ParamError("--tile", f"must be between 1 and 16384, got {a.tile}")
    if a.quality is not None:
        lo, hi = FORMATS[Path(a.out).suffix.lower()].quality_range
        if not lo <= a.quality <= hi:
            raise ParamError("--quality", f"must be within {lo} … {hi} for {Path(a.out).suffix}, got {a.quality}")
    return frames, Path(a.out)


def _main(argv: list[str] | None) -> int:
    a = build_parser().parse_args(argv)
    try:
        fmt = video_format(a.out)
    except VideoError as e:
        raise ParamError("--out", str(e)) from None
    frames, out = _check(a)
    params = params_from_args(a)
    clock = FrameClock.make(params.t_max, params.dt, frames)
    if a.mode != "flip":  # the flip video shows a finished map (any solver): no steps between its frames
        constant_step_solver(params, a.mode)
        clock.check_steps()
    try:
        pending = parse_color(a.pending_color)[::-1]  # BGR → RGB
    except ValueError as e:
        raise ParamError("--pending-color", str(e)) from None
    # every output is checked before any work (and a killed run's temporaries removed); both
    # are committed together at the end
    out = check_writable(out, suffix_room=len(".json"))
    sidecar = out.with_name(out.name + ".json")
    plan = OutputPlan(out, [out.name, sidecar.name])
    try:
        check_encoder(fmt)
    except VideoError as e:
        raise OutputError(str(e)) from None
    listed = devices.resolve(a.device)
    if a.mode != "flip" and len(listed) > 1:
        raise ParamError("--device", f"{a.mode} videos run on one device; got {', '.join(listed)}")
    device = listed[0]
    say = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    overlays = not a.bare
    unit = params.time_unit_label
    where = ", ".join(devices.describe(d) for d in listed)
    if a.mode == "grid":
        size = a.size or (params.width, params.height)
        say(f"grid {params.width}×{params.height} {params.model} model, t = 0 … {params.t_max:g} {unit} in {frames} frames "
            f"({clock.steps_per_frame} steps of {clock.h:.4g} per frame), {params.integrator} {params.precision}, "
            f"on {where} → {out} ({fmt.label}, {size[0]}×{size[1]})")
        scene = GridMotion(params, clock, device, size=size, clock_label=overlays, key=overlays, kernel=a.advance)
    elif a.mode == "flip":
        size = a.size or (params.width, params.height)
        say(f"flip map {params.width}×{params.height} {params.model} model to t_max {params.t_max:g} {unit}, "
            f"{params.integrator} {params.precision}, on {where}; {frames} frames, {a.time_scale} clock → {out} "
            f"({fmt.label}, {size[0]}×{size[1]})")
        scene = FlipGrowth(params, frames, device, size=size, colormap=a.colormap, pending=pending, flash=a.flash,
                           time_scale=a.time_scale, clock_label=overlays, map_device=a.device, tile_size=a.tile,
                           progress=not a.quiet)
    else:
        starts = a.start or [(2.0, 2.6)]
        size = a.size or ArmsScene.default_size(len(starts))
        say(f"{len(starts)} pendulum{'s' if len(starts) > 1 else ''}{' with twins' if a.twin > 0 else ''}, "
            f"{params.model} model, t = 0 … {params.t_max:g} {unit} in {frames} frames, {params.integrator} "
            f"{params.precision}, on {where} → {out} ({fmt.label}, {size[0]}×{size[1]})")
        scene = ArmsScene(params, clock, starts, device, size=size, delta0=a.twin, trail=a.trail, clock_label=overlays)
    command = [PROG] + (sys.argv[1:] if argv is None else list(argv))
    try:
        writer = VideoWriter(out, size[0], size[1], a.fps, quality=a.quality, preset=a.preset,
                             metadata={"comment": "dpwarp " + " ".join(command)})
    except VideoError as e:
        raise OutputError(str(e)) from None
    try:
        timings = render(scene, writer, progress=not a.quiet)
        video = writer.finish()
        plan.add(video, out.name)
        meta = _metadata(a, command, params, clock, scene, timings, fmt, size, frames, out, where)
        plan.write(sidecar.name, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())
        mb = video.stat().st_size / 1e6
        plan.commit()  # both renamed, or neither: an older video and its JSON survive any failure
    except BaseException as e:
        writer.abort()
        plan.discard()
        if isinstance(e, VideoError):
            raise OutputError(str(e)) from None
        raise
    say(timings.summary())
    say(f"wrote {out} ({mb:.2f} MB) and {sidecar}")
    return 0


def _metadata(a, command, params, clock, scene, timings, fmt, size, frames, out, where) -> dict:
    meta = {
        "program": PROG,
        "command": command,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "mode": a.mode,
        "params": params.to_dict(),
        "time_unit": params.time_unit_label,
        "video": {"file": out.name, "format": fmt.label, "codec": fmt.codec, "pix_fmt": "yuv420p",
                  "width": size[0], "height": size[1], "fps": a.fps, "frames": frames, "seconds": frames / a.fps,
                  "quality": a.quality if a.quality is not None else fmt.quality, "preset": a.preset},
        "device": where,
        "advance": a.advance if a.mode == "grid" else None,
        "timings": timings.as_dict(),
    }
    if a.mode == "flip":
        meta["clock"] = {"scale": a.time_scale, "t_first": float(scene.times[0]), "t_last": float(scene.times[-1]),
                         "colour_log_range": [scene.t_lo, scene.t_hi], "colormap": a.colormap, "flash_frames": a.flash}
    else:
        meta["clock"] = {"steps_per_frame": clock.steps_per_frame, "step": clock.h,
                         "frame_interval": clock.steps_per_frame * clock.h}
    if a.mode == "arms":
        meta["arms"] = {"starts": [list(s) for s in (a.start or [(2.0, 2.6)])], "twin_delta0": a.twin, "trail": a.trail}
    return meta


def main(argv: list[str] | None = None) -> int:
    """Run ``animate`` with ``argv`` (default ``sys.argv[1:]``); bad input and faults give one
    line on stderr and exit status 2 (130 when interrupted), never a traceback."""
    return run_cli(PROG, _main, argv)


entry = main

if __name__ == "__main__":
    sys.exit(main())
