"""Video frame kernels: advance a grid of pendulums between frames, and colour pixels.

Device code only.  Three families:

* :func:`make_grid_kernels` — ``grid_start`` fills a (rows, cols) array of states
  from a :class:`~dpwarp.kernels.grid.TileGrid`; ``grid_advance`` takes ``n`` fixed
  steps of ``h`` for every pixel that is still finite (the frame interval of a video).
  Steps ``integrator.build(model.rhs)``, the model's own right-hand side (the maps step its
  coefficient form, :func:`~dpwarp.kernels.pixel_state.system_step`: the same equations, the
  last bits may differ).
* :func:`make_angle_colour_kernel` — ``colour_angles``: every pixel's current
  ``(θ1, θ2)`` through :func:`torus_rgb`, a colour wheel of the 2-torus (tabulated once
  by ``fill_torus_lut``, read bilinearly).
* ``colour_flips`` — a flip map growing with a clock: pixels whose flip time is
  ``≤ t_now`` take the colour of their flip time (the log scale of the still flip map),
  the others a pending colour, with an optional white flash that fades as they flip.

Colour images are ``wp.array3d(dtype=wp.uint8)`` of shape (rows, cols, 3) in **RGB**
order (the encoder's order; OpenCV images elsewhere in dpwarp are BGR).
"""

import functools

import warp as wp

from .grid import TileGrid, initial_state, plane_state_of, start_plane
from .models import PendulumParams
from .status import ACTIVE, FLIPPED, NONFINITE

TWO_PI = wp.constant(wp.float64(6.283185307179586))


@wp.func
def _srgb_gamma(x: wp.float32):
    """Linear light ``x`` ∈ [0, 1] → sRGB-encoded value (IEC 61966-2-1)."""
    x = wp.clamp(x, 0.0, 1.0)
    if x <= 0.0031308:
        return 12.92 * x
    return 1.055 * wp.pow(x, 1.0 / 2.4) - 0.055


@wp.func
def oklab_to_srgb(lab: wp.vec3f):
    """OKLab ``(L, a, b)`` → sRGB in [0, 1] (clipped), Björn Ottosson's matrices (2020)."""
    l_ = lab[0] + 0.3963377774 * lab[1] + 0.2158037573 * lab[2]
    m_ = lab[0] - 0.1055613458 * lab[1] - 0.0638541728 * lab[2]
    s_ = lab[0] - 0.0894841775 * lab[1] - 1.2914855480 * lab[2]
    l3 = l_ * l_ * l_
    m3 = m_ * m_ * m_
    s3 = s_ * s_ * s_
    r = 4.0767416621 * l3 - 3.3077115913 * m3 + 0.2309699292 * s3
    g = -1.2684380046 * l3 + 2.6097574011 * m3 - 0.3413193965 * s3
    b = -0.0041960863 * l3 - 0.7034186147 * m3 + 1.7076147010 * s3
    return wp.vec3f(_srgb_gamma(r), _srgb_gamma(g), _srgb_gamma(b))


@wp.func
def torus_rgb(th1: wp.float32, th2: wp.float32):
    """Colour (sRGB in [0, 1]) of the configuration ``(θ1, θ2)`` (radians, any turn count).

    A torus in the OKLab colour space wound round its grey axis: the hue is θ1,
    and θ2 turns a small circle in the (lightness, chroma) plane,

        L = 0.66 + 0.17 sin θ2,   C = 0.095 + 0.05 cos θ2,   (a, b) = C (cos θ1, sin θ1).

    Both angles are periodic, so the colour is continuous on the 2-torus, and
    distinct configurations get distinct colours (C > 0) up to sRGB clipping of the
    most saturated light blues.  The hanging rest state (0, 0) is a mid-light red.
    """
    lab = wp.vec3f(0.66 + 0.17 * wp.sin(th2), 0.0, 0.0)
    c = 0.095 + 0.05 * wp.cos(th2)
    lab[1] = c * wp.cos(th1)
    lab[2] = c * wp.sin(th1)
    return oklab_to_srgb(lab)


@wp.func
def wrap_angle(th: wp.float64):
    """``th`` reduced to [−π, π) in float64 (before a float32 colour is taken of it)."""
    return th - TWO_PI * wp.floor(th / TWO_PI + wp.float64(0.5))


@wp.func
def store_rgb(rgb: wp.array3d(dtype=wp.uint8), r: int, c: int, colour: wp.vec3f):
    """Write ``colour`` (components in [0, 1]) to pixel ``(r, c)`` as 8-bit RGB, rounded."""
    for k in range(3):
        rgb[r, c, k] = wp.uint8(wp.int32(wp.clamp(colour[k], 0.0, 1.0) * 255.0 + 0.5))


@wp.func
def _finite4(y: wp.types.vector(4, wp.float64)):
    return wp.isfinite(y[0]) and wp.isfinite(y[1]) and wp.isfinite(y[2]) and wp.isfinite(y[3])


@functools.lru_cache(maxsize=None)
def make_grid_kernels(model, integrator, scalar):
    """``(grid_start, grid_advance)`` for ``model`` stepped by ``integrator`` in ``scalar``.

    ``grid_start(grid, y, status)``: ``y[r, c]`` = the initial state of pixel ``(r, c)``
    (``vector(4, scalar)``: θ1, θ2 in radians, ω1, ω2 in radians per time unit),
    ``status`` = ACTIVE.

    ``grid_advance(params, h, n, y, status)``: ``n`` steps of ``h`` (time units) for every
    ACTIVE pixel.  A pixel whose state is no longer finite after the ``n`` steps keeps
    its state of before the call and is marked NONFINITE (it is not advanced again).
    Works on any (rows, cols) array, also a (1, N) list of pendulums.

    A model of n ≠ 2 links (state vector(2n, scalar)) takes its own parameter struct, and
    ``grid_start(grid, plane, y, status)`` a :func:`~dpwarp.kernels.grid.start_plane`
    ``plane`` as well: the grid's angles and velocities go to the plane's two coordinates, the
    others are the plane's base state (as the maps' starts).
    """
    if model.dim != 4:
        return _grid_kernels_n(model, integrator, scalar)
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)

    @wp.kernel(enable_backward=False, module="unique")
    def grid_start(grid: TileGrid, y: wp.array2d(dtype=vec), status: wp.array2d(dtype=wp.int32)):
        r, c = wp.tid()
        y[r, c] = initial_state(grid, r, c, scalar(0.0))
        status[r, c] = ACTIVE

    @wp.kernel(enable_backward=False, module="unique")
    def grid_advance(
        params: PendulumParams,
        h: scalar,
        n: wp.int32,
        y: wp.array2d(dtype=vec),
        status: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        y0 = y[r, c]
        yi = y0
        for _k in range(n):
            yi = step(yi, h, params)
        yd = wp.vector(wp.float64(yi[0]), wp.float64(yi[1]), wp.float64(yi[2]), wp.float64(yi[3]))
        if _finite4(yd):
            y[r, c] = yi
        else:
            status[r, c] = NONFINITE

    return grid_start, grid_advance


def _grid_kernels_n(model, integrator, scalar):
    dim = model.dim
    vec = wp.types.vector(dim, scalar)
    vec64 = wp.types.vector(dim, wp.float64)
    step = integrator.build(model.rhs, dim)
    Plane = start_plane(dim)
    plane_state = plane_state_of(dim)
    Params = model.Params

    @wp.kernel(enable_backward=False, module="unique")
    def grid_start_n(grid: TileGrid, plane: Plane, y: wp.array2d(dtype=vec), status: wp.array2d(dtype=wp.int32)):
        r, c = wp.tid()
        y0 = plane_state(plane, grid, r, c)
        out = vec()
        for i in range(wp.static(dim)):
            out[i] = scalar(y0[i])
        y[r, c] = out
        status[r, c] = ACTIVE

    @wp.kernel(enable_backward=False, module="unique")
    def grid_advance_n(params: Params, h: scalar, n_steps: wp.int32, y: wp.array2d(dtype=vec),
                       status: wp.array2d(dtype=wp.int32)):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        yi = y[r, c]
        for _k in range(n_steps):
            yi = step(yi, h, params)
        finite = int(1)
        for i in range(wp.static(dim)):
            if not wp.isfinite(wp.float64(yi[i])):
                finite = 0
        if finite != 0:
            y[r, c] = yi
        else:
            status[r, c] = NONFINITE

    return grid_start_n, grid_advance_n


TORUS_LUT_SIZE = 256
"""Cells per turn of the colour wheel's table.  Bilinear between cells, 99.5 % of channel values
equal :func:`torus_rgb`'s and 99.96 % are within one 8-bit level; the worst (5 levels) sit on the
kinks where sRGB clipping bends the wheel (200 000 random angles).  Colouring a 256² frame on
the shared 2-core CPU took 3–7 ms with the table, 9–11 ms evaluating OKLab per pixel."""


@wp.kernel(enable_backward=False)
def fill_torus_lut(lut: wp.array3d(dtype=wp.float32)):
    """``lut[i, j]`` = :func:`torus_rgb` at ``θ1 = −π + 2π i / N``, ``θ2 = −π + 2π j / N``
    (``N = lut.shape[0] = lut.shape[1]``; ``lut`` is (N, N, 3) float32, sRGB in [0, 1])."""
    i, j = wp.tid()
    n = wp.float32(lut.shape[0])
    colour = torus_rgb(-wp.pi + 2.0 * wp.pi * wp.float32(i) / n, -wp.pi + 2.0 * wp.pi * wp.float32(j) / n)
    for k in range(3):
        lut[i, j, k] = colour[k]


@wp.func
def torus_lut_rgb(lut: wp.array3d(dtype=wp.float32), th1: wp.float64, th2: wp.float64):
    """:func:`torus_rgb` of ``(θ1, θ2)`` (radians, any turn count) from the periodic table
    ``lut`` of :func:`fill_torus_lut`, bilinear between its cells."""
    n = lut.shape[0]
    inv_cell = wp.float64(n) / TWO_PI
    u1 = (wrap_angle(th1) + wp.float64(wp.pi)) * inv_cell
    u2 = (wrap_angle(th2) + wp.float64(wp.pi)) * inv_cell
    f1 = wp.floor(u1)
    f2 = wp.floor(u2)
    a = wp.float32(u1 - f1)
    b = wp.float32(u2 - f2)
    i0 = wp.int32(f1) % n
    j0 = wp.int32(f2) % n
    if i0 < 0:
        i0 += n
    if j0 < 0:
        j0 += n
    i1 = (i0 + 1) % n
    j1 = (j0 + 1) % n
    c = wp.vec3f()
    for k in range(3):
        lo = (1.0 - a) * lut[i0, j0, k] + a * lut[i1, j0, k]
        hi = (1.0 - a) * lut[i0, j1, k] + a * lut[i1, j1, k]
        c[k] = (1.0 - b) * lo + b * hi
    return c


@functools.lru_cache(maxsize=None)
def make_angle_colour_kernel(scalar, dim: int = 4, axes: tuple = (0, 1)):
    """``colour_angles(y, status, lut, nonfinite, rgb)``: pixel ``(r, c)`` of ``rgb`` (rows, cols, 3)
    = the colour wheel (:func:`torus_lut_rgb` of the table ``lut``) at the angles of the
    coordinates ``axes`` (0-based: the map's plane; (θ1, θ2) for two links) of ``y[r, c]``, a
    vector(dim, scalar); NONFINITE pixels, and pixels whose state is not finite (an advance
    that keeps no status), get ``nonfinite``."""
    vec = wp.types.vector(dim, scalar)
    a1, a2 = axes

    @wp.kernel(enable_backward=False, module="unique")
    def colour_angles(
        y: wp.array2d(dtype=vec),
        status: wp.array2d(dtype=wp.int32),
        lut: wp.array3d(dtype=wp.float32),
        nonfinite: wp.vec3f,
        rgb: wp.array3d(dtype=wp.uint8),
    ):
        r, c = wp.tid()
        colour = nonfinite
        yi = y[r, c]
        finite = int(1)
        for i in range(wp.static(dim)):
            if not wp.isfinite(wp.float64(yi[i])):
                finite = 0
        if status[r, c] != NONFINITE and finite != 0:
            colour = torus_lut_rgb(lut, wp.float64(yi[wp.static(a1)]), wp.float64(yi[wp.static(a2)]))
        store_rgb(rgb, r, c, colour)

    return colour_angles


@wp.kernel(enable_backward=False)
def colour_flips(
    t_flip: wp.array2d(dtype=wp.float64),
    status: wp.array2d(dtype=wp.int32),
    t_now: wp.float64,
    log_lo: wp.float64,
    log_hi: wp.float64,
    lut: wp.array2d(dtype=wp.uint8),
    pending: wp.vec3f,
    flash: wp.float64,
    log_clock: wp.int32,
    rgb: wp.array3d(dtype=wp.uint8),
):
    """A flip map at clock ``t_now`` (time units): pixel ``(r, c)`` of ``rgb`` (rows, cols, 3).

    FLIPPED pixels with ``t_flip ≤ t_now`` take ``lut[i]`` (a (256, 3) RGB table) at
    ``i = round(255 · clip((log10 t_flip − log_lo) / (log_hi − log_lo), 0, 1))``, the
    still flip map's log scale; every other pixel takes ``pending`` (RGB in [0, 1]).
    With ``flash > 0`` a pixel that flipped a clock interval ``a < flash`` ago is mixed
    toward white by ``1 − a / flash``: pixels light up as they flip.  The interval is
    ``t_now − t_flip`` (time units), or ``log10 t_now − log10 t_flip`` when ``log_clock``
    is 1 (a clock that runs evenly in log t).
    """
    r, c = wp.tid()
    colour = pending
    tf = t_flip[r, c]
    if status[r, c] == FLIPPED and tf <= t_now:
        u = wp.float64(0.0)
        if log_hi > log_lo:
            u = wp.clamp((wp.log10(wp.max(tf, wp.float64(1e-300))) - log_lo) / (log_hi - log_lo), wp.float64(0.0), wp.float64(1.0))
        i = wp.int32(wp.round(u * wp.float64(255.0)))
        inv = 1.0 / 255.0
        colour = wp.vec3f(wp.float32(lut[i, 0]) * inv, wp.float32(lut[i, 1]) * inv, wp.float32(lut[i, 2]) * inv)
        if flash > wp.float64(0.0):
            age = (t_now - tf) / flash
            if log_clock != 0:
                age = (wp.log10(t_now) - wp.log10(wp.max(tf, wp.float64(1e-300)))) / flash
            if age < wp.float64(1.0):
                w = wp.float32(wp.float64(1.0) - age)
                colour = colour + w * (wp.vec3f(1.0, 1.0, 1.0) - colour)
    store_rgb(rgb, r, c, colour)
