"""Videos of the double pendulum: the whole grid moving, a flip map growing, pendulums as arms.

A *scene* yields RGB frames ``(height, width, 3)`` uint8 one at a time and counts where
its time goes; :func:`render` streams them to a :class:`~dpwarp.videofile.VideoWriter`
through a two-frame queue (a producer thread integrates and colours frame i+1 while the
encoder takes frame i), so memory is bounded by a few frames, never by the video.

* :class:`GridMotion` — every pixel a pendulum started at rest (or at ``omega1/2``) at its
  ``(θ1, θ2)``, advanced on the device by ``k`` steps between frames and coloured on the
  device by its current angles on a colour wheel of the 2-torus
  (:func:`dpwarp.kernels.frames.torus_rgb`).
* :class:`FlipGrowth` — the flip map of :func:`dpwarp.flipmap.compute_flip_map` (the
  same map ``flipmap.py`` writes), revealed by a clock: pixels light up when their
  flip time is reached.
* :class:`ArmsScene` — one or a few pendulums drawn as two arms with a fading trail of
  the tip, each optionally beside a twin started ``delta0`` away in θ1.

Times are in the run's time unit (√(l1/g) for ``natural``), angles in radians.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import math
import os
import queue
import threading
import time
from typing import Iterator, Protocol

import cv2
import numpy as np
import warp as wp

from . import devices
from .flipmap import compute_flip_map, pendulum_params
from .grid import Tile, tile_grid
from .map_jobs import device_model
from .params import ParamError, RunParams
from .render import colormap_lut

# Kernel internals used by the videos — kept in this one block, so that a reorganisation
# of kernels/ has a single place to re-point.
from .kernels.grid import start_plane  # noqa: E402
from .kernels.fixed import make_fixed_kernel  # noqa: E402  (the maps' fixed-step loop without tests)
from .kernels.frames import TORUS_LUT_SIZE, colour_flips, fill_torus_lut, make_angle_colour_kernel, make_grid_kernels  # noqa: E402
from .kernels.solvers import SOLVERS  # noqa: E402
from .kernels.status import Status  # noqa: E402

SCALARS = {"float32": wp.float32, "float64": wp.float64}
MAX_FRAMES = 100_000
#: most steps between two frames: the advance kernels count their steps in an int32
MAX_STEPS_PER_FRAME = 2**31 - 1
NONFINITE_RGB = (0.5, 0.5, 0.5)  # grey: a start whose state blew up (step too long)


def constant_step_solver(params: RunParams, what: str):
    """The solver of ``params`` for a video that steps every pendulum by the frame clock's
    constant steps (``what``: the video, for the message); raises
    :class:`~dpwarp.params.ParamError` (naming ``--integrator``) for an adaptive one, whose
    steps follow each pendulum's error instead (the flip video, a finished map, takes any)."""
    solver = SOLVERS[params.integrator]
    if solver.adaptive:
        fixed = ", ".join(k for k, v in SOLVERS.items() if not v.adaptive)
        raise ParamError("--integrator", f"{params.integrator} takes adaptive steps, but the {what} video advances "
                         f"every pendulum by constant steps of --dt between frames: use {fixed}, or --mode flip")
    return solver


# ---------------------------------------------------------------------------------------
# time


@dataclasses.dataclass(frozen=True)
class FrameClock:
    """Frame ``i`` (0 … ``frames − 1``) shows time ``i · steps_per_frame · h``; the last is ``t_max``.

    ``h = t_max / ((frames − 1) · steps_per_frame)`` is the longest step ``≤ dt`` that
    puts a whole number of steps between frames.
    """

    t_max: float
    frames: int
    steps_per_frame: int
    h: float

    @classmethod
    def make(cls, t_max: float, dt: float, frames: int) -> "FrameClock":
        if frames < 2:
            raise ValueError("a video needs at least 2 frames")
        k = max(1, math.ceil(t_max / ((frames - 1) * dt) - 1e-9))
        return cls(t_max, frames, k, t_max / ((frames - 1) * k))

    def time(self, i: int) -> float:
        return i * self.steps_per_frame * self.h

    def check_steps(self) -> None:
        """Raise :class:`~dpwarp.params.ParamError` (naming ``--t-max``) when a frame interval
        takes more steps than the advance kernels can count (:data:`MAX_STEPS_PER_FRAME`)."""
        if self.steps_per_frame > MAX_STEPS_PER_FRAME:
            raise ParamError("--t-max", f"t_max {self.t_max:g} over {self.frames - 1} frame intervals is "
                             f"{self.steps_per_frame:.3g} steps of {self.h:.3g} per frame, beyond the "
                             f"{MAX_STEPS_PER_FRAME} a frame can take: lower --t-max, raise --dt or make more "
                             "frames (--seconds, --fps)", argument="t_max")

    @property
    def total_steps(self) -> int:
        return (self.frames - 1) * self.steps_per_frame


def frame_count(fps: float, seconds: float) -> int:
    """Frames of a ``seconds`` long video at ``fps``: ``round(fps · seconds)``."""
    return int(round(fps * seconds))


# ---------------------------------------------------------------------------------------
# where the time goes


@dataclasses.dataclass
class Timings:
    """Busy seconds of each stage (they overlap: integration runs ahead of the encoder).

    ``integrate``: device steps (synchronised; for a flip video the flip map itself);
    ``colour``: colouring kernels and the copy of each frame to the host;
    ``compose``: host work on a frame (resize, clock, key, arms);
    ``encode``: RGB → yuv420p, encoding and muxing.  ``wall``: the whole video (for a
    flip video: the flip map, then the frames).
    """

    integrate: float = 0.0
    colour: float = 0.0
    compose: float = 0.0
    encode: float = 0.0
    wall: float = 0.0
    frames: int = 0
    pendulum_steps: int = 0

    def as_dict(self) -> dict:
        d = {f"{k}_s": round(v, 4) for k, v in dataclasses.asdict(self).items() if isinstance(v, float)}
        d["frames"] = self.frames
        d["pendulum_steps"] = self.pendulum_steps
        d["pendulum_steps_per_s_integrating"] = self.pendulum_steps / self.integrate if self.integrate > 0 else None
        d["frames_per_s"] = self.frames / self.wall if self.wall > 0 else None
        return d

    def summary(self) -> str:
        rate = f", {self.pendulum_steps / self.integrate:.3e} pendulum-steps/s" if self.integrate > 0 and self.pendulum_steps else ""
        return (f"{self.frames} frames in {self.wall:.2f} s ({self.frames / max(self.wall, 1e-9):.1f} frames/s); "
                f"busy: integrate {self.integrate:.2f} s{rate}, colour {self.colour:.2f} s, "
                f"compose {self.compose:.2f} s, encode {self.encode:.2f} s")


class _Stopwatch:
    def __init__(self, timings: Timings, stage: str):
        self.timings, self.stage = timings, stage

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc):
        setattr(self.timings, self.stage, getattr(self.timings, self.stage) + time.perf_counter() - self.t0)


class Scene(Protocol):
    width: int
    height: int
    clock: FrameClock
    timings: Timings

    def frames(self) -> Iterator[np.ndarray]: ...


# ---------------------------------------------------------------------------------------
# overlays drawn on the host


def _font_scale(height: int) -> float:
    return max(0.35, height / 720.0 * 0.7)


def put_label(img: np.ndarray, text: str, org: tuple[int, int], scale: float, colour=(255, 255, 255)) -> None:
    """Text with a dark outline (legible on any colour), in place on an RGB image."""
    thick = max(1, int(round(scale * 2)))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def clock_text(t: float, unit: str) -> str:
    return f"t = {t:7.2f} {unit}"


def resize_frame(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Pixels kept sharp when enlarged (nearest), averaged when shrunk (area)."""
    if img.shape[1] == width and img.shape[0] == height:
        return img
    up = width >= img.shape[1] and height >= img.shape[0]
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_NEAREST if up else cv2.INTER_AREA)


# ---------------------------------------------------------------------------------------
# the grid moving


class _Band:
    """Rows ``row0 … row0 + rows − 1`` of the grid on one device: states, status, RGB."""

    def __init__(self, params: RunParams, tile: Tile, device: str, kernels, scalar):
        self.tile = tile
        self.device = device
        dim = 2 * params.system.n
        vec = wp.types.vector(dim, scalar)
        self.y = wp.empty((tile.rows, tile.cols), dtype=vec, device=device)
        self.status = wp.empty((tile.rows, tile.cols), dtype=wp.int32, device=device)
        self.rgb = wp.empty((tile.rows, tile.cols, 3), dtype=wp.uint8, device=device)
        start, _ = kernels
        inputs = [tile_grid(params, tile)]
        if dim != 4:  # the plane through the angle space of n links, as the maps' starts
            plane = start_plane(dim)()
            plane.base = wp.types.vector(dim, wp.float64)(*params.start_state())
            plane.axis1, plane.axis2 = (a - 1 for a in params.plane)
            inputs.append(plane)
        wp.launch(start, dim=(tile.rows, tile.cols), inputs=inputs, outputs=[self.y, self.status], device=device)


class GridMotion:
    """The whole W × H grid (``params.width`` × ``params.height``) moving; frames coloured by the current angles.

    State stays on ``device`` (one band of rows per CPU core on ``cpu``: Warp's CPU
    launches are single-threaded and release the GIL, so the bands advance in
    parallel threads; one band on CUDA).  Frame ``i`` is the grid at ``clock.time(i)``.
    ``size``: the frame's ``(width, height)`` (default W × H); ``clock_label``
    and ``key`` draw the clock and an inset colour key.

    ``kernel``: ``fast`` advances with the flip kernels' fixed-step loop
    (:func:`~dpwarp.kernels.flip.make_fixed_kernel`: SIMD lanes on the CPU, 8×4 pixel
    patches per CUDA warp, the coefficient form of the equations; measured 4.5× the
    plain loop on this project's 2-core CPU); ``plain`` with
    :func:`~dpwarp.kernels.frames.make_grid_kernels` (``integrator.build(model.rhs)``,
    the step of :func:`dpwarp.trajectory.integrate`).  Both agree to rounding (the
    tests check both against an independent integration).  A start whose state stops
    being finite is drawn grey.
    """

    def __init__(self, params: RunParams, clock: FrameClock, device: str = "cpu", *,
                 size: tuple[int, int] | None = None, clock_label: bool = True, key: bool = True,
                 kernel: str = "fast"):
        if kernel not in ("fast", "plain"):
            raise ValueError("kernel must be fast or plain")
        clock.check_steps()
        devices.init()
        self.params, self.clock, self.device = params, clock, device
        self.width, self.height = size or (params.width, params.height)
        self.clock_label, self.key = clock_label, key
        self.timings = Timings()
        self.scalar = SCALARS[params.precision]
        model, integrator = device_model(params), constant_step_solver(params, "grid")
        self.kernels = make_grid_kernels(model, integrator, self.scalar)
        # (the fixed-step map loop is the two-link form's; n links advance by the plain loop)
        fast = kernel == "fast" and model.dim == 4
        self.fixed = make_fixed_kernel(model, integrator, self.scalar, fast_math=params.fast_math) if fast else None
        self.colour_kernel = make_angle_colour_kernel(self.scalar, model.dim, tuple(a - 1 for a in params.plane))
        self.lut = torus_lut(device)
        self.p = pendulum_params(params)
        width, height = params.width, params.height
        n_bands = 1 if wp.get_device(device).is_cuda else max(1, min(os.cpu_count() or 1, height // 8 or 1))
        rows = -(-height // n_bands)
        self.bands = [_Band(params, Tile(i, r0, 0, min(rows, height - r0), width), device, self.kernels, self.scalar)
                      for i, r0 in enumerate(range(0, height, rows))]
        self._pool = concurrent.futures.ThreadPoolExecutor(len(self.bands)) if len(self.bands) > 1 else None
        self._key_img = colour_key(device, self.scalar) if key else None
        # compile and load the kernels now, so that the timings hold no compile time
        b = self.bands[0]
        self._advance(b, 0)
        self._colour(b, np.empty((b.tile.rows, b.tile.cols, 3), dtype=np.uint8))

    def _each_band(self, fn) -> None:
        if self._pool is None:
            for b in self.bands:
                fn(b)
        else:
            for f in [self._pool.submit(fn, b) for b in self.bands]:
                f.result()

    def _advance(self, band: _Band, n: int | None = None) -> None:
        n = self.clock.steps_per_frame if n is None else n
        dim = (band.tile.rows, band.tile.cols)
        if self.fixed is not None:
            wp.launch(self.fixed, dim=dim, inputs=[self.p, self.scalar(self.clock.h), n], outputs=[band.y],
                      device=self.device)
        else:
            _, advance = self.kernels
            wp.launch(advance, dim=dim, inputs=[self.p, self.scalar(self.clock.h), n],
                      outputs=[band.y, band.status], device=self.device)

    def _colour(self, band: _Band, out: np.ndarray) -> None:
        wp.launch(self.colour_kernel, dim=(band.tile.rows, band.tile.cols),
                  inputs=[band.y, band.status, self.lut, wp.vec3f(*NONFINITE_RGB)], outputs=[band.rgb],
                  device=self.device)
        rs, _ = band.tile.slices
        out[rs] = band.rgb.numpy()

    def raw_frame(self) -> np.ndarray:
        """The grid's current colours, (H, W, 3) uint8 RGB, one pixel per pendulum."""
        out = np.empty(self.params.map_shape + (3,), dtype=np.uint8)
        self._each_band(lambda b: self._colour(b, out))
        return out

    def states(self) -> np.ndarray:
        """The grid's current states (H, W, 2n) float64 (θ1..θn, ω1..ωn)."""
        return np.concatenate([b.y.numpy().astype(np.float64) for b in self.bands], axis=0)

    def status(self) -> np.ndarray:
        return np.concatenate([b.status.numpy() for b in self.bands], axis=0)

    def advance_frame(self) -> None:
        """Advance every band by one frame interval (``clock.steps_per_frame`` steps)."""
        with _Stopwatch(self.timings, "integrate"):
            self._each_band(self._advance)
            wp.synchronize_device(self.device)
        self.timings.pendulum_steps += self.params.pixels * self.clock.steps_per_frame

    def frames(self) -> Iterator[np.ndarray]:
        try:
            for i in range(self.clock.frames):
                if i:
                    self.advance_frame()
                with _Stopwatch(self.timings, "colour"):
                    img = self.raw_frame()
                with _Stopwatch(self.timings, "compose"):
                    img = resize_frame(img, self.width, self.height)
                    self._decorate(img, i)
                self.timings.frames += 1
                yield img
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)

    def _decorate(self, img: np.ndarray, i: int) -> None:
        s = _font_scale(self.height)
        if self.clock_label:
            put_label(img, clock_text(self.clock.time(i), self.params.time_unit_label), (int(12 * s / 0.7), int(34 * s / 0.7)), s)
        if self._key_img is not None:
            k = max(32, min(self.width, self.height) // 6)
            key = cv2.resize(self._key_img, (k, k), interpolation=cv2.INTER_AREA)
            m = max(6, k // 10)
            y0, x0 = self.height - k - m, self.width - k - m
            if y0 > 0 and x0 > 0:
                img[y0:y0 + k, x0:x0 + k] = key
                cv2.rectangle(img, (x0 - 1, y0 - 1), (x0 + k, y0 + k), (255, 255, 255), 1)
                ks = s * 0.6
                a1, a2 = self.params.plane
                put_label(img, f"th{a1}", (x0, y0 - 6), ks)
                put_label(img, f"th{a2}", (x0 - int(34 * ks / 0.42), y0 + k // 2), ks)


def torus_lut(device: str, n: int = TORUS_LUT_SIZE) -> wp.array:
    """The colour wheel's table (n, n, 3) float32 on ``device`` (see ``fill_torus_lut``)."""
    lut = wp.empty((n, n, 3), dtype=wp.float32, device=device)
    wp.launch(fill_torus_lut, dim=(n, n), outputs=[lut], device=device)
    return lut


def colour_key(device: str, scalar=wp.float64, size: int = 128) -> np.ndarray:
    """The colour wheel itself: (size, size, 3) RGB of θ1 ∈ [−π, π] (left → right) and
    θ2 ∈ [−π, π] (bottom → top), coloured by the same kernel as the frames."""
    th = np.linspace(-np.pi, np.pi, size)
    y = np.zeros((size, size, 4))
    y[:, :, 0] = th[None, :]
    y[:, :, 1] = th[::-1, None]
    vec = wp.types.vector(4, scalar)
    ys = wp.array(y.astype(np.float32 if scalar is wp.float32 else np.float64), dtype=vec, device=device)
    st = wp.zeros((size, size), dtype=wp.int32, device=device)
    rgb = wp.empty((size, size, 3), dtype=wp.uint8, device=device)
    wp.launch(make_angle_colour_kernel(scalar), dim=(size, size), inputs=[ys, st, torus_lut(device), wp.vec3f(*NONFINITE_RGB)],
              outputs=[rgb], device=device)
    return rgb.numpy()


# ---------------------------------------------------------------------------------------
# a flip map growing


def flip_colour_bounds(t_flip: np.ndarray, t_max: float) -> tuple[float, float]:
    """``(t_lo, t_max)`` of the log colour scale, exactly as :func:`dpwarp.render.flip_time_image` takes it."""
    finite = t_flip[np.isfinite(t_flip)]
    lo = float(finite.min()) if finite.size else t_max * 1e-4
    return max(min(lo, t_max * 0.999), t_max * 1e-6), t_max


class FlipGrowth:
    """The flip map growing: at clock ``t`` the pixels that flipped by ``t`` show their flip
    time's colour (``colormap``, log scale from the map's first flip to ``t_max``, as the
    still map), the others ``pending`` (RGB 0–255).  ``flash``: frames over which a
    freshly flipped pixel fades from white to its colour (0: none).  ``time_scale``:
    ``linear`` (frame i at ``i·t_max/(frames−1)``) or ``log`` (from the first flip to
    ``t_max``, even in log t: the early flips get as much of the video as the late ones).

    ``flip_map``: ``(t_flip, status)`` float64/int32 (H, W) to reuse; by default the map
    is computed here with :func:`~dpwarp.flipmap.compute_flip_map` on ``map_device``
    (any spec it takes, ``all`` included), and frames are coloured on ``device``.
    """

    def __init__(self, params: RunParams, frames: int, device: str = "cpu", *, size=None, colormap="viridis",
                 pending=(0, 0, 0), flash: float = 0.0, time_scale: str = "log", clock_label: bool = True,
                 flip_map=None, map_device: str | None = None, tile_size: int | None = None, progress=False):
        devices.init()
        if time_scale not in ("linear", "log"):
            raise ValueError("time_scale must be linear or log")
        self.params, self.device = params, device
        self.width, self.height = size or (params.width, params.height)
        self.clock_label = clock_label
        self.timings = Timings()
        if flip_map is None:
            t0 = time.perf_counter()
            r = compute_flip_map(params, map_device or device, progress=progress, tile_size=tile_size)
            self.timings.integrate = self.timings.wall = time.perf_counter() - t0
            self.timings.pendulum_steps = int(r.pendulum_steps)
            flip_map = (r.values, r.status)
        t_flip, status = flip_map
        self.t_flip = np.asarray(t_flip, dtype=np.float64)
        self.status_map = np.asarray(status, dtype=np.int32)
        self.t_lo, self.t_hi = flip_colour_bounds(self.t_flip, params.t_max)
        self.lut = colormap_lut(colormap)[:, ::-1].copy()  # BGR → RGB
        self.pending = tuple(float(c) / 255.0 for c in pending)
        self.flash_frames = float(flash)
        self._sorted = np.sort(self.t_flip[(self.status_map == Status.FLIPPED) & np.isfinite(self.t_flip)])
        if time_scale == "log":
            t0 = min(self.t_lo, params.t_max)
            times = t0 * (params.t_max / t0) ** (np.arange(frames) / (frames - 1))
        else:
            times = np.arange(frames) * (params.t_max / (frames - 1))
        times[-1] = params.t_max
        self.times = times
        self.log_clock = time_scale == "log"
        # one frame's clock interval (time units, or decades for the log clock) × frames
        if self.log_clock:
            per_frame = math.log10(params.t_max / min(self.t_lo, params.t_max)) / (frames - 1)
        else:
            per_frame = params.t_max / (frames - 1)
        self.flash = self.flash_frames * per_frame
        self.clock = FrameClock(params.t_max, frames, 0, 0.0)
        self._t = wp.array(self.t_flip, dtype=wp.float64, device=device)
        self._s = wp.array(self.status_map, dtype=wp.int32, device=device)
        self._lut = wp.array(self.lut, dtype=wp.uint8, device=device)
        self._rgb = wp.empty(params.map_shape + (3,), dtype=wp.uint8, device=device)
        self.raw_frame(0.0)  # compile and load the kernel now: the timings hold no compile time

    def raw_frame(self, t_now: float) -> np.ndarray:
        """The map at clock ``t_now``: (H, W, 3) uint8 RGB."""
        wp.launch(colour_flips, dim=self.params.map_shape,
                  inputs=[self._t, self._s, float(t_now), math.log10(self.t_lo), math.log10(self.t_hi), self._lut,
                          wp.vec3f(*self.pending), self.flash, int(self.log_clock)], outputs=[self._rgb],
                  device=self.device)
        return np.array(self._rgb.numpy(), copy=True)  # on the CPU .numpy() is a view of the device buffer

    def frames(self) -> Iterator[np.ndarray]:
        n_pix = self.params.pixels
        for i, t in enumerate(self.times):
            with _Stopwatch(self.timings, "colour"):
                img = self.raw_frame(t)
            with _Stopwatch(self.timings, "compose"):
                img = resize_frame(img, self.width, self.height)
                if self.clock_label:
                    s = _font_scale(self.height)
                    done = int(np.searchsorted(self._sorted, t, side="right"))
                    x, y = int(12 * s / 0.7), int(34 * s / 0.7)
                    put_label(img, clock_text(t, self.params.time_unit_label), (x, y), s)
                    put_label(img, f"flipped {100.0 * done / n_pix:5.1f} %", (x, 2 * y), s)
            self.timings.frames += 1
            yield img


# ---------------------------------------------------------------------------------------
# pendulums as arms

BACKGROUND = (14, 16, 24)
ARM_RGB = (235, 235, 235)
TIP_RGB = (255, 150, 40)
TWIN_RGB = (70, 200, 255)


def arm_lengths(params: RunParams) -> list[float]:
    """The drawn length of each link (the system's ``l1..ln``, in the run's units; 1 each
    for a system without link lengths)."""
    if params.two_link:
        _, _, l1, l2, _ = params.physical_constants()
        return [l1, l2]
    values = params.system_values()
    return [float(values.get(f"l{k + 1}", 1.0)) for k in range(params.system.n)]


class ArmsScene:
    """Pendulums drawn as arms (pivot, joints, tip: one arm a link) with a fading trail of the tip.

    ``starts``: ``[(θ1, θ2), …]`` (radians; the velocities are ``params.omega1/2``), one
    panel each, laid out in a near-square grid; for a system of n links they are the angles
    of the plane's two coordinates (``params.plane``), the others at ``params.fixed``.
    ``delta0`` > 0 adds to each a twin started ``delta0`` away in the first of the two,
    drawn over it in another colour, with the twins' angle separation ``|Δθ|`` (all angles)
    printed: the motion is determined, yet the twins part.
    ``trail``: time units of tip history drawn.  ``substeps``: tip samples per frame.
    """

    def __init__(self, params: RunParams, clock: FrameClock, starts, device: str = "cpu", *, size=(720, 720),
                 delta0: float = 0.0, trail: float = 3.0, substeps: int = 4, clock_label: bool = True):
        clock.check_steps()
        devices.init()
        if not starts:
            raise ValueError("need at least one start")
        self.params, self.clock, self.device = params, clock, device
        self.width, self.height = size
        self.starts = [tuple(map(float, s)) for s in starts]
        self.delta0 = float(delta0)
        self.clock_label = clock_label
        self.timings = Timings()
        self.scalar = SCALARS[params.precision]
        model = device_model(params)
        _, self.advance = make_grid_kernels(model, constant_step_solver(params, "arms"), self.scalar)
        self.p = pendulum_params(params)
        n = params.system.n
        i1, i2 = (a - 1 for a in params.plane)
        y0 = []
        for th1, th2 in self.starts:
            for d in ((0.0, self.delta0) if self.delta0 > 0 else (0.0,)):
                y = params.start_state()
                y[i1], y[i2], y[n + i1], y[n + i2] = th1 + d, th2, params.omega1, params.omega2
                y0.append(y)
        y0 = np.asarray(y0, dtype=np.float64)[None]
        vec = wp.types.vector(2 * n, self.scalar)
        self.y = wp.array(y0.astype(np.float32 if self.scalar is wp.float32 else np.float64), dtype=vec, device=device)
        self.status = wp.zeros(self.y.shape, dtype=wp.int32, device=device)
        wp.launch(self.advance, dim=self.y.shape, inputs=[self.p, self.scalar(clock.h), 0],  # compile now
                  outputs=[self.y, self.status], device=device)
        k = clock.steps_per_frame
        sub = max(1, min(substeps, k))
        self.chunks = [k // sub + (1 if j < k % sub else 0) for j in range(sub)]
        sample_dt = clock.h * k / sub
        self.trail_len = max(2, int(round(trail / sample_dt)) + 1) if trail > 0 else 0
        self.trails = [collections.deque(maxlen=max(self.trail_len, 1)) for _ in range(y0.shape[1])]
        count = len(self.starts)
        self.cols = math.ceil(math.sqrt(count))
        self.rows = math.ceil(count / self.cols)
        self.n = n
        self.lengths = arm_lengths(params)

    @staticmethod
    def default_size(n: int) -> tuple[int, int]:
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        ph = 720 if rows == 1 else max(240, 1080 // rows // 2 * 2)
        return (ph * cols, ph * rows)

    def states(self) -> np.ndarray:
        """Current states (M, 2n) float64: start 0, its twin (if any), start 1, …"""
        return self.y.numpy().astype(np.float64)[0]

    def _panel(self, j: int):
        pw, ph = self.width // self.cols, self.height // self.rows
        return (j % self.cols) * pw, (j // self.cols) * ph, pw, ph

    def _points(self, y, j):
        """Pivot, joints and tip of state ``y`` in panel ``j`` (pixels; angles from the downward vertical)."""
        x0, y0, pw, ph = self._panel(j)
        s = 0.45 * min(pw, ph) / sum(self.lengths)
        pts = [(x0 + pw / 2.0, y0 + ph / 2.0)]
        for k, length in enumerate(self.lengths):
            px, py = pts[-1]
            pts.append((px + s * length * math.sin(y[k]), py + s * length * math.cos(y[k])))
        return pts

    def _sample(self, ys) -> None:
        per = 2 if self.delta0 > 0 else 1
        for m, y in enumerate(ys):
            if self.trail_len:
                self.trails[m].append(self._points(y, m // per)[-1])

    def frames(self) -> Iterator[np.ndarray]:
        ys = self.states()
        self._sample(ys)
        for i in range(self.clock.frames):
            if i:
                for n in self.chunks:
                    with _Stopwatch(self.timings, "integrate"):
                        wp.launch(self.advance, dim=self.y.shape, inputs=[self.p, self.scalar(self.clock.h), n],
                                  outputs=[self.y, self.status], device=self.device)
                        ys = self.states()
                    self.timings.pendulum_steps += n * ys.shape[0]
                    with _Stopwatch(self.timings, "compose"):
                        self._sample(ys)
            with _Stopwatch(self.timings, "compose"):
                img = self.draw(ys, self.clock.time(i))
            self.timings.frames += 1
            yield img

    def draw(self, ys: np.ndarray, t: float) -> np.ndarray:
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = BACKGROUND
        per = 2 if self.delta0 > 0 else 1
        sc = _font_scale(self.height / self.rows)
        sh = 16  # fixed-point bits for sub-pixel antialiased drawing
        f = float(1 << sh)

        def pt(p):
            return (int(round(p[0] * f)), int(round(p[1] * f)))

        width = max(2, int(round(min(self.width / self.cols, self.height / self.rows) / 120)))
        for m in range(ys.shape[0] - 1, -1, -1):  # twins first, under their pendulum
            twin = per == 2 and m % 2 == 1
            tip_c = TWIN_RGB if twin else TIP_RGB
            arm_c = TWIN_RGB if twin else ARM_RGB
            tr = np.asarray(self.trails[m], dtype=np.float64)
            if len(tr) > 1:  # fading trail: older parts closer to the background, in 16 single-colour pieces
                pts = np.rint(tr * f).astype(np.int32)
                bg = np.asarray(BACKGROUND, dtype=np.float64)
                edges = np.linspace(0, len(pts) - 1, min(17, len(pts))).astype(int)
                for q in range(len(edges) - 1):
                    a = (q + 1) / (len(edges) - 1)
                    col = tuple(int(v) for v in bg + (np.asarray(tip_c) - bg) * a * 0.8)
                    cv2.polylines(img, [pts[edges[q]:edges[q + 1] + 1]], False, col, max(1, width // 2), cv2.LINE_AA, sh)
            pts = self._points(ys[m], m // per)
            for a, b in zip(pts[:-1], pts[1:]):
                cv2.line(img, pt(a), pt(b), arm_c, width, cv2.LINE_AA, sh)
            for joint in pts[1:-1]:
                cv2.circle(img, pt(joint), int((width + 2) * f), arm_c, -1, cv2.LINE_AA, sh)
            cv2.circle(img, pt(pts[-1]), int((width + 3) * f), tip_c, -1, cv2.LINE_AA, sh)
            cv2.circle(img, pt(pts[0]), int((width + 1) * f), (150, 150, 150), -1, cv2.LINE_AA, sh)
        a1, a2 = self.params.plane
        for j, (th1, th2) in enumerate(self.starts):
            x0, y0, pw, ph = self._panel(j)
            lh = int(30 * sc / 0.7)
            put_label(img, f"start th{a1} {th1:+.4f}, th{a2} {th2:+.4f}", (x0 + 10, y0 + ph - 12), sc * 0.8)
            if per == 2:
                d = float(np.linalg.norm(ys[2 * j + 1, :self.n] - ys[2 * j, :self.n]))
                put_label(img, f"twin +{self.delta0:.0e}: |d th| = {d:.2e} rad", (x0 + 10, y0 + ph - 12 - lh), sc * 0.8,
                          TWIN_RGB)
        if self.clock_label:
            put_label(img, clock_text(t, self.params.time_unit_label), (10, int(34 * sc / 0.7)), sc)
        return img


# ---------------------------------------------------------------------------------------
# streaming to the encoder


class _Failed:
    def __init__(self, error: BaseException):
        self.error = error


_END = object()


def render(scene: Scene, writer, *, progress: bool = False, description: str = "animate") -> Timings:
    """Stream ``scene``'s frames into ``writer`` (a :class:`~dpwarp.videofile.VideoWriter`).

    A producer thread runs the scene (device work and host drawing) at most two frames
    ahead of the encoder.  ``progress``: a bar on stderr with the frame rate.  Returns
    the scene's :class:`Timings` with ``encode`` and ``wall`` filled in.
    """
    timings = scene.timings
    q: queue.Queue = queue.Queue(maxsize=2)
    stop = threading.Event()

    def produce():
        try:
            for frame in scene.frames():
                while not stop.is_set():
                    try:
                        q.put(frame, timeout=0.1)
                        break
                    except queue.Full:
                        pass
                if stop.is_set():
                    return
            q.put(_END)
        except BaseException as e:  # handed to the consumer, which raises it
            q.put(_Failed(e))

    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=scene.clock.frames, desc=description, unit="frame", file=sys.stderr, dynamic_ncols=True,
                   mininterval=0.5 if sys.stderr.isatty() else 10.0)
    t0 = time.perf_counter()
    worker = threading.Thread(target=produce, name="dpwarp-frames", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                break
            if isinstance(item, _Failed):
                raise item.error
            with _Stopwatch(timings, "encode"):
                writer.write(item)
            if bar is not None:
                if timings.integrate > 0 and timings.pendulum_steps:
                    bar.set_postfix_str(f"{timings.pendulum_steps / timings.integrate:.2e} steps/s", refresh=False)
                bar.update(1)
    finally:
        stop.set()
        while worker.is_alive():  # unblock a producer waiting on a full queue, then let it end
            try:
                q.get(timeout=0.1)
            except queue.Empty:
                pass
        if bar is not None:
            bar.close()
    timings.wall += time.perf_counter() - t0
    return timings
