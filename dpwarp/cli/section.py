"""``section``: Poincaré sections θ1 = 0, ω1 > 0 of the double pendulum at one energy (or an energy sweep as a video), coloured regular / chaotic.

Seeds ``--orbits`` orbits uniformly over the allowed part of the section plane (θ2, p2) at
``--energy`` (or the energy of ``--start``), classifies each by its finite-time Lyapunov
exponent, integrates them all in parallel and adds each crossing, located inside its step,
to a per-class density image on the device (see :mod:`dpwarp.section`).  Writes OUT.png
(the labelled figure), OUT.npy (int64 (2, res, res) crossings per class and pixel: regular,
chaotic; row i: p2 decreasing top to bottom, column j: θ2 from −π to π) and OUT.json, all or
nothing; ``--crossings`` also OUT.crossings.npy, every crossing, streamed batch by batch;
``--video FILE`` an energy sweep (``--energies E0,E1,N``).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..kernels.solvers import SOLVERS
from ..kinds.base import finite_float
from ..output import OutputError, OutputPlan, check_writable, encode_png, json_bytes
from ..params import PRECISIONS, ParamError
from .common import CleanParser, device_spec, run_cli, run_metadata_fields

PROG = "dpwarp section"
CROSSINGS_SUFFIX = ".crossings.npy"


def _floats(n: int, what: str):
    def parse(text: str) -> tuple[float, ...]:
        parts = text.split(",")
        if len(parts) != n:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return tuple(finite_float(x) for x in parts)

    return parse


def energy_sweep(text: str) -> tuple[float, float, int]:
    """``--energies E0,E1,N``: N energies from E0 to E1 (both included)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected E0,E1,N (two energies and a frame count), got {text!r}")
    try:
        n = int(parts[2])
    except ValueError:
        raise argparse.ArgumentTypeError(f"N must be a whole number of frames, got {parts[2]!r}") from None
    return (finite_float(parts[0]), finite_float(parts[1]), n)


def build_parser() -> CleanParser:
    from ..section import SECTION_SYSTEMS

    p = CleanParser(
        prog=PROG,
        description="Poincaré section theta1 = 0 (mod 2 pi), omega1 > 0 of the double pendulum on one energy shell, in "
        "the units of arm 1: energy in m1 g l1, momenta in m1 l1^2 sqrt(g/l1), time in sqrt(l1/g). Orbits are seeded "
        "uniformly over the allowed part of the plane (theta2, p2), each classified regular or chaotic by its "
        "largest finite-time Lyapunov exponent, integrated in parallel; each crossing is located inside its step "
        "(the step's cubic Hermite interpolant, or an adaptive pair's dense output) and counted into a per-class "
        "density image on the device.",
    )
    g = p.add_argument_group("physics (the units of arm 1)")
    g.add_argument("--system", "--model", dest="model", choices=SECTION_SYSTEMS, default="point",
                   help="point: point masses on massless rods (the paper's); rod: uniform rods (default %(default)s)")
    g.add_argument("--m2", type=finite_float, default=1.0, help="mass of arm 2 in units of m1 (default 1)")
    g.add_argument("--l2", type=finite_float, default=1.0, help="length of arm 2 in units of l1 (default 1)")
    g.add_argument("--energy", type=finite_float, default=None,
                   help="the energy shell, m1 g l1, zero of V at the pivot (the well's bottom is -d - e: -3 for "
                   "equal point masses and lengths, -2 for equal rods); default -1, or the energy of --start")
    g.add_argument("--start", type=_floats(4, "theta1,theta2,omega1,omega2 (rad, rad per time unit)"), default=None,
                   metavar="T1,T2,W1,W2", help="take the energy of this state instead of --energy")
    g = p.add_argument_group("the section")
    g.add_argument("--orbits", type=int, default=2000, help="orbits seeded on the section (default %(default)s)")
    g.add_argument("--per-orbit", type=int, default=200,
                   help="crossings of each orbit to collect; an orbit stops after them (default %(default)s)")
    g.add_argument("--res", type=int, default=256, help="density image, res x res pixels (default %(default)s)")
    g.add_argument("--seed", type=int, default=0, help="seed of the orbits' starts (default 0)")
    g.add_argument("--indicator-time", type=finite_float, default=500.0,
                   help="time over which each orbit's finite-time Lyapunov exponent is measured, sqrt(l1/g) "
                   "(default %(default)s)")
    g.add_argument("--renorm", type=int, default=10, help="steps between the tangent vector's renormalisations "
                   "(default %(default)s)")
    g.add_argument("--threshold", type=finite_float, default=0.03,
                   help="an orbit is chaotic where its exponent is at least this, sqrt(g/l1) (default %(default)s: "
                   "between regular orbits' ln(CT)/T and the chaotic sea at T = 500; docs/sections.md)")
    g = p.add_argument_group("integration (times in sqrt(l1/g))")
    g.add_argument("--t-max", type=finite_float, default=None,
                   help="the longest an orbit is followed (default 40 per crossing asked: --per-orbit x 40)")
    g.add_argument("--dt", type=finite_float, default=0.01, help="largest step (default %(default)s)")
    g.add_argument("--integrator", choices=sorted(SOLVERS), default="rk4", help="default %(default)s")
    g.add_argument("--rtol", type=finite_float, default=None, help="adaptive pairs: relative tolerance (default 1e-8)")
    g.add_argument("--precision", choices=PRECISIONS, default="float64", help="default %(default)s")
    g.add_argument("--device", default="auto", type=device_spec, help="auto, cpu, cuda, cuda:N (default auto)")
    g.add_argument("--batch", type=int, default=None,
                   help="orbits per job (default: four jobs per CPU core, or up to 2^20 on CUDA; with --crossings "
                   "at most 256 MB of crossings a batch)")
    g = p.add_argument_group("output")
    g.add_argument("--out", default="section",
                   help="output prefix: OUT.png, OUT.npy, OUT.json (default %(default)s)")
    g.add_argument("--crossings", action="store_true",
                   help=f"also write OUT{CROSSINGS_SUFFIX}: float64 (orbits, per-orbit, 4) records (t, theta2, p2, E) of "
                   "every crossing, NaN after an orbit's last; streamed to disk batch by batch")
    g.add_argument("--video", default=None, metavar="FILE",
                   help="write an energy sweep instead: one section per energy of --energies, as a video (.mp4 or "
                   ".webm), beside OUT.json")
    g.add_argument("--energies", type=energy_sweep, default=None, metavar="E0,E1,N",
                   help="with --video: N energies from E0 to E1, m1 g l1")
    g.add_argument("--fps", type=finite_float, default=4.0, help="with --video: frames per second (default 4)")
    g.add_argument("--quiet", action="store_true", help="no progress messages")
    return p


def _spec(a, energy: float):
    from ..section import SectionSpec, section_run_params

    if not 1 <= a.per_orbit <= 1 << 24:
        raise ParamError("--per-orbit", f"must be a whole number from 1 to {1 << 24}, got {a.per_orbit}")
    t_max = a.t_max if a.t_max is not None else 40.0 * a.per_orbit
    params = section_run_params(a.model, a.m2, a.l2, t_max=t_max, dt=a.dt, integrator=a.integrator,
                                precision=a.precision, rtol=a.rtol)
    return SectionSpec(params, energy, orbits=a.orbits, crossings=a.per_orbit, res=a.res,
                       indicator_time=a.indicator_time, renorm=a.renorm, threshold=a.threshold, seed=a.seed)


def _energy(a, k) -> float:
    from ..section import energy_of

    if a.start is not None:
        if a.energy is not None:
            raise ParamError("--start", "give either --energy or --start (whose energy is taken), not both")
        return float(energy_of(np.array(a.start), k))
    return -1.0 if a.energy is None else a.energy


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    from .. import section
    from ..typeset import check_font

    a = build_parser().parse_args(argv)
    if a.batch is not None and not 1 <= a.batch <= 1 << 27:
        raise ParamError("--batch", f"must be a whole number from 1 to {1 << 27}, got {a.batch}")
    if not a.fps > 0:
        raise ParamError("--fps", f"must be > 0, got {a.fps:g}")
    if (a.video is None) != (a.energies is None):
        raise ParamError("--video" if a.video is None else "--energies",
                         "--video and --energies go together (an energy sweep needs both)")
    k = section.coefficients(section.section_run_params(a.model, a.m2, a.l2))
    base = _spec(a, _energy(a, k))
    say = (lambda m: None) if a.quiet else (lambda m: print(f"{PROG}: {m}", file=sys.stderr))
    check_font()
    prefix = check_writable(a.out)
    if a.video is not None:
        return _sweep(a, argv, base, prefix, say)
    files = [prefix.name + s for s in (".png", ".npy", ".json")] + ([prefix.name + CROSSINGS_SUFFIX] if a.crossings else [])
    with OutputPlan(prefix, files, stale=[prefix.name + CROSSINGS_SUFFIX]) as plan:
        sink = None
        if a.crossings:
            fd, tmp = plan.temp_file(prefix.name + CROSSINGS_SUFFIX)
            os.close(fd)
            records = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float64,
                                                shape=(base.orbits, base.crossings, 4))

            def sink(first: int, rec: np.ndarray) -> None:
                records[first:first + rec.shape[0]] = rec
        say(f"{base.orbits} orbits at E = {base.energy:g} m1 g l1, up to {base.crossings} crossings each "
            f"(t_max {base.params.t_max:g} sqrt(l1/g)), {base.res}x{base.res} px")
        result = section.run_section(base, a.device, progress=not a.quiet, batch=a.batch, on_crossings=sink, log=say)
        if a.crossings:
            records.flush()
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            del records
        meta = {**run_metadata_fields(PROG, argv, base.params), **_result_fields(result, a)}
        plan.write(prefix.name + ".png", encode_png(section.section_figure(result)))
        plan.write(prefix.name + ".npy", _npy_bytes(result.hist))
        plan.write(prefix.name + ".json", json_bytes(meta))
        written = plan.commit()
    s = result.summary()
    say(f"{s['crossings']:.4g} crossings in {s['elapsed_s']:.3g} s ({s['crossings_per_s']:.3g} crossings/s, "
        f"{s['pendulum_steps_per_s']:.3g} pendulum-steps/s); {s['orbits_chaotic']} of {base.orbits} orbits chaotic")
    say("wrote " + ", ".join(str(w) for w in written))
    return 0


def _result_fields(result, a) -> dict:
    from .. import devices
    from ..section import CLASSES

    return {
        "section": "theta1 = 0 (mod 2 pi), omega1 > 0; coordinates (theta2, p2)",
        "units": {"energy": "m1 g l1", "momentum": "m1 l1^2 sqrt(g/l1)", "time": "sqrt(l1/g)", "angle": "rad",
                  "ftle": "sqrt(g/l1)"},
        "histogram": {"file": "OUT.npy", "dtype": "int64", "shape": [len(CLASSES), result.spec.res, result.spec.res],
                      "classes": list(CLASSES), "theta2_range": [-math.pi, math.pi],
                      "p2_range": list(result.spec.p2_range),
                      "grid": "column j: theta2 increasing left to right; row i: p2 decreasing top to bottom"},
        "indicator": {"method": "largest finite-time Lyapunov exponent of the tangent equations (Benettin), "
                                "renormalised every renorm steps", "time": result.spec.indicator_time,
                      "threshold": result.spec.threshold},
        "crossings_file": ({"file": "OUT" + CROSSINGS_SUFFIX, "dtype": "float64",
                            "shape": [result.spec.orbits, result.spec.crossings, 4], "record": ["t", "theta2", "p2", "E"]}
                           if a.crossings else None),
        "device": ", ".join(devices.describe(d) for d in result.devices),
        **result.summary(),
    }


def _sweep(a, argv, base, prefix, say) -> int:
    """The energy sweep: one section per energy into a video, the runs' summaries in OUT.json."""
    import dataclasses

    import cv2

    from .. import section
    from ..videofile import VideoError, VideoWriter, check_encoder, video_format

    e0, e1, n = a.energies
    if not 2 <= n <= 10000:
        raise ParamError("--energies", f"N must be from 2 to 10000 frames, got {n}")
    e_min = section.least_energy(base.k)
    if not min(e0, e1) > e_min:
        raise ParamError("--energies", f"every energy must lie above the bottom of the well ({e_min:g} m1 g l1)")
    if a.crossings:
        raise ParamError("--crossings", "a sweep writes no crossing records; leave out --crossings or --video")
    try:
        check_encoder(video_format(a.video))
    except VideoError as e:  # an unknown suffix, or no encoder for it
        raise ParamError("--video", str(e)) from None
    try:
        check_writable(Path(a.video).with_suffix(""))  # its folder, before any work
    except OutputError as e:
        raise ParamError("--video", str(e)) from None
    energies = np.linspace(e0, e1, n)
    specs = [dataclasses.replace(base, energy=float(e)) for e in energies]
    frames_meta = []
    with OutputPlan(prefix, [prefix.name + ".json"]) as plan:
        video = None
        try:
            for i, spec in enumerate(specs):
                r = section.run_section(spec, a.device, batch=a.batch, log=say)
                fig = section.section_figure(r)
                if video is None:  # the first figure sets the frame size (with room for wider titles)
                    video = VideoWriter(a.video, *_even(fig.shape[1::-1]), a.fps)
                video.write(cv2.cvtColor(_fit(fig, (video.width, video.height)), cv2.COLOR_BGR2RGB))
                frames_meta.append(r.summary())
                say(f"frame {i + 1}/{n}: E = {spec.energy:g} m1 g l1, {r.total_crossings} crossings in "
                    f"{r.elapsed_s:.3g} s ({r.total_crossings / max(r.elapsed_s, 1e-9):.3g} crossings/s)")
            meta = {**run_metadata_fields(PROG, argv, base.params), "video": str(a.video), "fps": a.fps,
                    "energies": [float(e) for e in energies], "frames": frames_meta}
            plan.write(prefix.name + ".json", json_bytes(meta))
            video.close()
        except BaseException:
            if video is not None:
                video.abort()
            raise
        written = plan.commit()
    say("wrote " + ", ".join(str(w) for w in [a.video, *written]))
    return 0


def _even(wh) -> tuple[int, int]:
    """A frame size with room for every energy's figure: the first one's, widened by 10 %, even."""
    w, h = int(wh[0] * 1.1), int(wh[1])
    return w + (w % 2), h + (h % 2)


def _fit(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``img`` centred on a white canvas of ``size`` (w, h), cut where it is larger."""
    w, h = size
    out = np.full((h, w, 3), 255, np.uint8)
    ih, iw = img.shape[:2]
    cw, ch = min(w, iw), min(h, ih)
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    out[y0:y0 + ch, x0:x0 + cw] = img[:ch, :cw]
    return out


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv)


if __name__ == "__main__":
    sys.exit(entry())
