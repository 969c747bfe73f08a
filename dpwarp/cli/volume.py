"""``volume``: the flip times of a cube of starts of a triple pendulum (or a longer chain), written as NPY + a gallery PNG + JSON.

A stack of flip maps along a third angle (see :mod:`dpwarp.volume`): ``--res`` slices of
``--res`` × ``--res`` starts, each a resumable tiled map in OUT.slices/; OUT.npy is float64
(res, res, res) ``[slice, row, column]``, OUT.status.npy int8 status codes, OUT.png a gallery
of slices, OUT.json the run's parameters; with ``--video`` also OUT.mp4, the slices one after
the other (a sweep of the third angle).
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from ..engine import resolve_devices
from ..kernels.status import Status
from ..output import OutputError, OutputPlan, check_writable, encode_png
from ..params import ParamError
from ..progress import Progress
from ..render import COLORMAPS, flip_time_image
from ..volume import VolumeSpec, compute_volume, gallery, mirror_refusal, slab_slices, slices_folder
from .common import (CleanParser, add_integration, add_physics, add_window, check_tile, pair, params_from_args,
                     run_cli, run_metadata_fields)

PROG = "dpwarp volume"


def build_parser() -> CleanParser:
    p = CleanParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    add_physics(p, default_model="triple")
    add_window(p, default_res=64, res_help="starts per side: N × N per slice, N slices (one number: a cube)")
    add_integration(p, default_t_max=20.0)
    g = p.add_argument_group("volume")
    g.add_argument("--axis", type=int, default=None, metavar="I",
                   help="the third angle the volume sweeps (default: the first not in --plane, θ3 for the default "
                   "plane); the other angles not in the plane take --fixed")
    g.add_argument("--depth", type=pair, default=(0.0, 3.0), metavar="C,S",
                   help="centre and half-width of the third angle's range in rad (default 0,3: [−3, 3], "
                   "--res slices at the pixel centres)")
    g.add_argument("--gallery", type=int, default=16, metavar="N", help="slices shown in OUT.png (default 16)")
    g.add_argument("--colormap", choices=sorted(COLORMAPS), default="viridis", help="default %(default)s")
    g.add_argument("--video", action="store_true",
                   help="also write OUT.mp4 (H.264): the slices one after the other, labelled with the swept angle "
                   "(needs pip install 'dpwarp[video]')")
    g.add_argument("--video-size", type=int, default=512, metavar="PX", help="the video's frame edge (even; default 512)")
    g.add_argument("--fps", type=float, default=24.0, help="video frames (slices) per second (default 24)")
    g.add_argument("--no-symmetry", action="store_true",
                   help="integrate every slice (by default, at rest in a centred cube, the second half of the "
                   "slices is the first half turned by 180°, bit for bit)")
    g.add_argument("--slab", type=int, default=None, metavar="K",
                   help="slices integrated together as one launch (default: on CUDA enough for about 2048² starts, "
                   "on the CPU 1); each slice is still its own resumable map, the same bit for bit")
    g.add_argument("--force", action="store_true", help="discard OUT.slices/ and start afresh")
    g.add_argument("--out", default="volume", help="output prefix (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    check_tile(a)
    if a.slab is not None and not 1 <= a.slab <= 4096:
        raise ParamError("--slab", f"must be between 1 and 4096 slices, got {a.slab}")
    if not 1 <= a.gallery <= 256:
        raise ParamError("--gallery", f"must be between 1 and 256 slices, got {a.gallery}")
    if a.video and not (16 <= a.video_size <= 4096 and a.video_size % 2 == 0):
        raise ParamError("--video-size", f"must be an even number of pixels from 16 to 4096, got {a.video_size}")
    if a.video and not (0.1 <= a.fps <= 240):
        raise ParamError("--fps", f"must be between 0.1 and 240, got {a.fps:g}")
    params = params_from_args(a)
    if params.system.n < 3:
        raise ParamError("--system", f"a volume sweeps three angles; {params.model} has {params.system.n} "
                         "(use triple, triple-rod, chain-4 or chain-5)")
    others = [i for i in range(1, params.system.n + 1) if i not in params.plane]
    axis = others[0] if a.axis is None else a.axis
    spec = VolumeSpec(params, axis, a.depth[0], a.depth[1])
    prefix = check_writable(a.out)
    names = [prefix.name + s for s in (".npy", ".status.npy", ".png", ".json")]
    video_name = prefix.name + ".mp4"
    if a.video:
        from ..videofile import VideoError, check_encoder, video_format

        try:
            check_encoder(video_format(video_name))  # before any work: PyAV and its H.264 encoder
        except VideoError as e:
            raise OutputError(str(e)) from None
    plan = OutputPlan(prefix, names + ([video_name] if a.video else []), checked=(slices_folder(prefix).name,),
                      stale=(video_name,))
    devices = resolve_devices(a.device)
    log = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    res = params.res
    log(f"{res}³ starts of {params.physics_label()}, θ{axis} ∈ [{a.depth[0] - a.depth[1]:g}, "
        f"{a.depth[0] + a.depth[1]:g}], t_max {params.t_max:g} {params.time_unit_label}, {params.integrator} "
        f"{params.precision}, on {', '.join(devices)}")
    with plan:
        fd_v, values_path = plan.temp_file(names[0])
        fd_s, status_path = plan.temp_file(names[1])
        for fd in (fd_v, fd_s):  # np.lib.format.open_memmap reopens them by name
            os.close(fd)
        bar = Progress(res, "flip volume (slices)", enabled=not a.quiet)
        done = {"steps": 0}

        def on_slice(k, stats):
            bar.tile_done(stats.pendulum_steps - done["steps"])
            done["steps"] = stats.pendulum_steps
            bar.update(1)

        try:
            stats = compute_volume(spec, prefix, values_path, status_path, devices, a.tile, a.force, on_slice, log,
                                   symmetry=not a.no_symmetry, slab=a.slab)
        finally:
            bar.close()
        volume = np.load(values_path, mmap_mode="r")
        t_min = stats.finite_min if stats.finite_min is not None else params.t_max * 1e-4
        img = gallery(volume, spec, lambda v: flip_time_image(v, params.t_max, a.colormap, never_color=(0, 0, 0), t_min=t_min), a.gallery)
        plan.write(names[2], encode_png(img))
        if a.video:
            _write_video(plan, prefix.with_name(video_name), volume, spec, params, a, t_min, argv)
        counts = {s.name.lower(): int(stats.status_counts.get(int(s), 0)) for s in Status}
        meta = {
            **run_metadata_fields(PROG, argv, params),
            "map": "flip_time_volume",
            "map_units": params.time_unit_label,
            "map_dtype": "float64",
            "map_nan_means": "no flip within t_max (or energy too low to ever flip)",
            "shape": [res, res, res],
            "axes": {"0": f"theta{axis} increasing (slices)", "1": f"theta{params.plane[1]} decreasing (rows)",
                     "2": f"theta{params.plane[0]} increasing (columns)"},
            "slice_angles": spec.angles().tolist(),
            "depth_range": [a.depth[0] - a.depth[1], a.depth[0] + a.depth[1]],
            "status_counts": counts,
            "status_file": names[1],
            "slices": {"folder": str(slices_folder(prefix)), "computed_this_run": stats.slices_computed,
                       "reused": stats.slices_reused, "mirrored": stats.slices_mirrored},
            "symmetry": ({"mirrored_slices": stats.slices_mirrored} if stats.slices_mirrored else
                         {"mirrored_slices": 0, "why_not": "--no-symmetry" if a.no_symmetry else mirror_refusal(spec)}),
            "devices": devices,
            "slab_slices": slab_slices(devices, res) if a.slab is None else a.slab,
            "elapsed_s": stats.elapsed_s,
            "pendulum_steps": stats.pendulum_steps,
            "pendulum_steps_per_s": stats.pendulum_steps / stats.elapsed_s if stats.elapsed_s > 0 else None,
        }
        plan.write(names[3], (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())
        del volume
        written = plan.commit()
    rate = f", {meta['pendulum_steps_per_s']:.3g} pendulum-steps/s" if meta["pendulum_steps_per_s"] else ""
    log(f"{counts['flipped']} of {res ** 3} starts flipped; {stats.slices_computed} slices computed now, "
        f"{stats.slices_reused} reused, {stats.slices_mirrored} mirrored; {stats.pendulum_steps:.4g} pendulum-steps in {stats.elapsed_s:.1f} s{rate}")
    log("wrote " + ", ".join(str(p) for p in written))
    return 0


def _write_video(plan, path, volume, spec, params, a, t_min, argv) -> None:
    """OUT.mp4: every slice in turn at ``--video-size`` px, labelled with its swept angle (committed with the rest)."""
    from ..videofile import VideoError, VideoWriter

    size = a.video_size
    command = [PROG] + (sys.argv[1:] if argv is None else list(argv))
    try:
        writer = VideoWriter(path, size, size + 24, a.fps, metadata={"comment": "dpwarp " + " ".join(command)})
    except VideoError as e:
        raise OutputError(str(e)) from None
    try:
        for k in range(volume.shape[0]):
            frame = gallery(volume[k:k + 1], spec, lambda v: flip_time_image(v, params.t_max, a.colormap,
                                                                             never_color=(0, 0, 0), t_min=t_min),
                            1, size, first=k)
            writer.write(np.ascontiguousarray(frame[..., ::-1]))  # BGR -> RGB
        plan.add(writer.finish(), path.name)
    except BaseException as e:
        writer.abort()
        if isinstance(e, VideoError):
            raise OutputError(str(e)) from None
        raise


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv, resumes=True)


if __name__ == "__main__":
    sys.exit(entry())
