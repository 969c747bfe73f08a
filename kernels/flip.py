"""Flip-time map kernels: start every pixel, then advance it until an arm flips.

A flip is the first time either arm passes through the upright position, i.e.
its continuous angle reaches an odd multiple of π.  Starts lie inside (−π, π),
so the first flip is the first time ``|θ1|`` or ``|θ2|`` reaches π.  Its time is
found inside the step by a root of the cubic Hermite interpolant of θ(t) through
both step ends (θ and θ' = ω are in the state), accurate to O(h⁴).

How the advance kernels are made fast (each choice is a keyword of the factories;
:data:`REFERENCE` names the plain one-pixel-per-thread form they must reproduce):

* the model's five coefficients are computed once per thread, not once per stage
  (:func:`~dpwarp.kernels.models.coefficient_rhs`);
* ``trig``: sin and cos of an angle come together, CUDA ``sincosf``/``sincos``
  (``"native"``), or branch-free polynomials in Warp (``"poly"``, vectorisable);
  ``"auto"`` (default) is native on CUDA and poly on the CPU;
* CUDA, ``layout="patch"``: the threads of a warp take an 8×4 patch of pixels and
  a 256-thread block a 16×16 patch (``"rows"``: 1×32 strips, Warp's order), so
  that lanes flip at similar times and an early exit leaves fewer idle lanes;
* CPU, ``lanes``: one thread integrates a small patch of pixels in lock step
  (16 in float32, 8 in float64, 2 for gauss4; 1 = one pixel per thread), its state held
  component by component so that clang turns the unrolled lanes into SIMD code;
  finished lanes are masked, not branched around;
* ``fast_math``: Warp's ``fast_math`` module option (CUDA ``--use_fast_math``:
  approximate sin/cos/division, denormals flushed).  CUDA only: Warp's CPU compiler
  has no fast-math mode.  Off by default; its accuracy cost is measured by
  ``scripts/bench.py`` (see docs/performance.md).

None of this changes what a pixel computes except the last bits of sin/cos
(``trig``) and of ``fast_math``; ``tests/test_optimised_kernels.py`` checks every
combination against :data:`REFERENCE`.
"""


import dataclasses
import functools
from typing import Any

import warp as wp

from .grid import TileGrid, initial_state
from .models import PendulumParams, coefficient_rhs
from .status import ACTIVE, FLIPPED, LOW_ENERGY, NO_FLIP, NONFINITE


@wp.func
def hermite_crossing(th0: Any, th1: Any, d0: Any, d1: Any, target: Any):
    """Fraction s ∈ [0, 1] of a step where the cubic Hermite interpolant reaches ``target``.

    ``th0``/``th1`` are the angle at the step's start and end, ``d0``/``d1`` the
    angle's derivative times the step length (radians).  ``target`` must lie
    between ``th0`` and ``th1``.  Safeguarded Newton from the linear guess.
    """
    one = type(th0)(1.0)
    zero = type(th0)(0.0)
    two = type(th0)(2.0)
    three = type(th0)(3.0)
    # mirror a falling angle so that only the rising case is solved (keeps the map
    # exactly symmetric under θ → −θ)
    sg = one
    if th1 < th0:
        sg = -one
    a0 = sg * th0
    a1 = sg * th1
    b0 = sg * d0
    b1 = sg * d1
    tg = sg * target
    lo = zero
    hi = one
    s = wp.clamp((tg - a0) / (a1 - a0), zero, one)
    for _ in range(10):
        s2 = s * s
        s3 = s2 * s
        f = (two * s3 - three * s2 + one) * a0 + (s3 - two * s2 + s) * b0 + (three * s2 - two * s3) * a1 + (s3 - s2) * b1 - tg
        df = type(th0)(6.0) * (s2 - s) * (a0 - a1) + (three * s2 - type(th0)(4.0) * s + one) * b0 + (three * s2 - two * s) * b1
        if f < zero:
            lo = s
        else:
            hi = s
        sn = s - f / df
        if df == zero or sn < lo or sn > hi:
            sn = type(th0)(0.5) * (lo + hi)
        s = sn
    return s




@wp.func
def flip_fraction(yc: Any, yn: Any, h: Any):
    """Fraction of the step ``yc → yn`` (length ``h``) at which the first arm reaches ±π."""
    pi = type(h)(wp.pi)
    s = type(h)(1.0)
    if wp.abs(yn[0]) >= pi:
        s = wp.min(s, hermite_crossing(yc[0], yn[0], h * yc[2], h * yn[2], wp.sign(yn[0]) * pi))
    if wp.abs(yn[1]) >= pi:
        s = wp.min(s, hermite_crossing(yc[1], yn[1], h * yc[3], h * yn[3], wp.sign(yn[1]) * pi))
    return s


@wp.func(inline=False)
def flip_fraction_call(yc: Any, yn: Any, h: Any):
    """:func:`flip_fraction` kept out of line (the lane kernels call it once per lane and launch)."""
    return flip_fraction(yc, yn, h)


@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return true;
#else
    return false;
#endif
""")
def on_cuda() -> bool:
    """True in code compiled for a CUDA device (a compile-time constant: the other branch is dropped)."""
    ...


@wp.func
def patch_pixel(r: int, c: int, rows: int, cols: int):
    """Pixel ``(row, col)`` of a ``rows`` × ``cols`` tile given to 2D thread ``(r, c)``, patch order.

    Warp numbers the threads of a 2D launch row-major (thread ``r·cols + c``), so a
    32-thread warp would take a 1×32 strip.  Here thread ``i`` takes, inside full
    16×16 blocks of pixels (block-row-major), the pixel of an 8-row × 4-column patch
    per warp and a 16×16 patch per 256 threads (Warp's block size); the pixels right
    of and below the last full block follow row by row.  A bijection of the tile's
    pixels.  (Measured on a 256² map to t = 100: 51 % of a warp's lane-steps are
    useful in 8×4 patches, 30 % in 1×32 strips.)
    """
    i = r * cols + c
    rows16 = (rows // 16) * 16
    cols16 = (cols // 16) * 16
    n16 = rows16 * cols16
    rr = int(0)
    cc = int(0)
    if i < n16:
        blk = i // 256
        w = i - blk * 256
        br = blk // (cols16 // 16)
        bc = blk - br * (cols16 // 16)
        warp = w // 32
        lane = w - warp * 32
        rr = br * 16 + (warp // 4) * 8 + lane // 4
        cc = bc * 16 + (warp - (warp // 4) * 4) * 4 + (lane - (lane // 4) * 4)
    else:
        rem = i - n16
        wr = cols - cols16
        right = rows16 * wr
        if rem < right:
            rr = rem // wr
            cc = cols16 + rem - rr * wr
        else:
            rem = rem - right
            rr = rows16 + rem // cols
            cc = rem - (rem // cols) * cols
    return rr, cc


LAYOUTS = ("patch", "rows")
TRIGS = ("auto", "native", "poly")


@dataclasses.dataclass(frozen=True)
class KernelOptions:
    """How an advance kernel is built (see the module docstring).  Hashable: a cache key.

    ``lanes``: pixels per CPU thread, ``None`` for the default (16 in float32, 8 in
    float64, 2 for the implicit integrators); their patch is ``lane_rows`` ×
    ``lanes / lane_rows`` (default 4×4, 2×4, 1×2).
    """

    trig: str = "auto"
    layout: str = "patch"
    lanes: int | None = None
    lane_rows: int | None = None
    fast_math: bool = False

    def __post_init__(self):
        if self.trig not in TRIGS:
            raise ValueError(f"trig must be one of {TRIGS}, got {self.trig!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        if self.lanes is not None and not 1 <= self.lanes <= 64:
            raise ValueError(f"lanes must be between 1 and 64, got {self.lanes}")
        if self.lane_rows is not None and (self.lanes is None or self.lanes % self.lane_rows):
            raise ValueError("lane_rows needs lanes and must divide it")

    def resolved(self, integrator, scalar) -> "KernelOptions":
        lanes = self.lanes
        if lanes is None:
            explicit = getattr(integrator.tableau, "explicit", True)
            # implicit steps are ~5× longer: 4 lanes of gauss4 took minutes to compile
            lanes = (16 if scalar == wp.float32 else 8) if explicit else 2
        lane_rows = self.lane_rows
        if lane_rows is None:
            lane_rows = {16: 4, 8: 2, 4: 2}.get(lanes, 1)
        return dataclasses.replace(self, lanes=lanes, lane_rows=lane_rows)

    def trig_for(self, cuda: bool) -> str:
        if self.trig == "auto":
            return "native" if cuda else "poly"
        return self.trig


REFERENCE = KernelOptions(trig="native", layout="rows", lanes=1)
"""The plain form: one pixel per thread in Warp's order, platform sin/cos, accurate maths."""


def _options(fast_math, trig, layout, lanes, lane_rows, integrator, scalar) -> KernelOptions:
    return KernelOptions(trig, layout, lanes, lane_rows, bool(fast_math)).resolved(integrator, scalar)


# Warp 1.19's default CPU flags add ``-mllvm -slp-recursion-max-depth=4``, which stops
# clang's SLP vectoriser from packing the lanes' long expression trees (measured 5×
# slower); the lane kernels keep the host's features and LLVM's default depth, and raise
# the SLP scheduling budget (the default made dopri5's flip lanes scalar again: 4× slower).
LANE_CPU_FLAGS = "-march=native -mllvm=-slp-schedule-budget=1000000"


def _module_options(opt: KernelOptions) -> dict:
    options = {}
    if opt.fast_math:
        options["fast_math"] = True
    if opt.lanes > 1:
        options["cpu_compiler_flags"] = LANE_CPU_FLAGS
    return options


def make_flip_kernels(model, integrator, scalar, *, fast_math=False, trig="auto", layout="patch", lanes=None, lane_rows=None):
    """The two kernels of a flip-time map for ``model``, ``integrator`` and ``scalar`` type.

    ``flip_start(grid, params, e_flip, y, status, t_flip, steps)`` fills a tile:
    ``y`` (rows, cols) of vector(4, scalar), ``status`` int32, ``t_flip`` float64,
    ``steps`` int32.  Pixels with energy below ``e_flip`` get ``LOW_ENERGY``.

    ``flip_advance(params, h, step0, n_steps, n_total, y, status, t_flip, steps, active)``
    advances every active pixel by up to ``n_steps`` steps of ``h`` (time units),
    starting at global step ``step0``; a pixel that reaches step ``n_total``
    unflipped gets ``NO_FLIP``.  ``active[0]`` is incremented once per pixel still
    active at the end of the launch.

    Keywords (defaults: the fast form) are those of :class:`KernelOptions`; every
    combination computes the same map up to the last bits of sin/cos and fast math.
    """
    opt = _options(fast_math, trig, layout, lanes, lane_rows, integrator, scalar)
    return _flip_kernels(model, integrator, scalar, opt)


def make_fixed_kernel(model, integrator, scalar, *, fast_math=False, trig="auto", layout="patch", lanes=None, lane_rows=None):
    """``fixed_advance(params, h, n_steps, y)``: every pixel of ``y`` (rows, cols) of
    vector(4, scalar) advances exactly ``n_steps`` steps of ``h``, in place, with no test
    and no exit: the pure integration throughput of the flip kernels' inner loop
    (same options, same code)."""
    opt = _options(fast_math, trig, layout, lanes, lane_rows, integrator, scalar)
    return _fixed_kernel(model, integrator, scalar, opt)


@wp.func
def _all_finite(y: Any):
    return wp.isfinite(y[0]) and wp.isfinite(y[1]) and wp.isfinite(y[2]) and wp.isfinite(y[3])


def _pixel_funcs(model, integrator, scalar, trig):
    """One pixel per thread: ``advance_pixel`` (flip) and ``fixed_pixel`` (no exit)."""
    step = integrator.build(coefficient_rhs(trig))
    coefficients = model.coefficients

    @wp.func
    def coefficient_vector(params: PendulumParams):
        a, b, c, d, e = coefficients(params, scalar(0.0))
        return wp.vector(a, b, c, d, e)

    @wp.func
    def advance_pixel(
        r: int, c: int, kv: Any, h: Any, step0: wp.int64, n: wp.int32, n_total: wp.int64,
        y: Any, status: Any, t_flip: Any, steps: Any,
    ):
        if status[r, c] != ACTIVE:
            return 0
        pi = scalar(wp.pi)
        yc = y[r, c]
        yn = yc
        st = ACTIVE
        k = wp.int32(0)
        while k < n:
            yn = step(yc, h, kv)
            k += 1
            if wp.abs(yn[0]) >= pi or wp.abs(yn[1]) >= pi:
                st = FLIPPED
                break
            if not _all_finite(yn):
                st = NONFINITE
                break
            yc = yn
        if st == FLIPPED:
            t_flip[r, c] = (wp.float64(step0) + wp.float64(k - 1) + wp.float64(flip_fraction(yc, yn, h))) * wp.float64(h)
            yc = yn
        y[r, c] = yc
        steps[r, c] = steps[r, c] + k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = NO_FLIP
        status[r, c] = st
        if st == ACTIVE:
            return 1
        return 0

    @wp.func
    def fixed_pixel(r: int, c: int, kv: Any, h: Any, n: wp.int32, y: Any):
        yc = y[r, c]
        for _k in range(n):
            yc = step(yc, h, kv)
        y[r, c] = yc

    return coefficient_vector, advance_pixel, fixed_pixel


def _lane_funcs(integrator, scalar, trig, lanes, lane_rows):
    """A patch of ``lanes`` pixels per thread, integrated in lock step (CPU).

    The lane state is a (4, lanes) matrix, component-major: once the step is inlined
    for every lane, the same component of all lanes is contiguous and clang packs the
    lanes into SIMD registers.  Nothing may branch around the lane matrices (that
    stops the vectoriser: measured 4× slower), so per lane and step the updates are
    selects: a finished lane keeps computing and its results are dropped.  Lanes past
    the tile's edge duplicate the edge pixel (clamped index): they compute the same
    bits and write the same values, and are not counted.
    """
    step = integrator.build(coefficient_rhs(trig))
    L = lanes
    pw = lanes // lane_rows
    vec = wp.types.vector(4, scalar)
    mat = wp.types.matrix((4, L), scalar)
    ivec = wp.types.vector(L, wp.int32)
    dvec = wp.types.vector(L, wp.float64)

    @wp.func(inline=False)
    def loop_lanes(r0: int, c0: int, kv: Any, h: Any, n: wp.int32, y: Any, status: Any):
        # no call in here: a call anywhere in this function (even after the loop) made
        # clang keep the lanes in memory, 1.5× slower
        rows = y.shape[0]
        cols = y.shape[1]
        pi = scalar(wp.pi)
        zero = scalar(0.0)
        m = mat()
        prev = mat()
        act = ivec()
        taken = ivec()
        st = ivec()
        nact = int(0)
        for l in range(wp.static(L)):
            rr = wp.min(r0 + wp.static(l // pw), rows - 1)
            cc = wp.min(c0 + wp.static(l % pw), cols - 1)
            v = y[rr, cc]
            m[0, l] = v[0]
            m[1, l] = v[1]
            m[2, l] = v[2]
            m[3, l] = v[3]
            a = wp.where(status[rr, cc] == ACTIVE, 1, 0)
            act[l] = a
            nact += a
        live = act
        k = wp.int32(0)
        while k < n and nact > 0:
            nact = 0
            for l in range(wp.static(L)):
                yn = step(vec(m[0, l], m[1, l], m[2, l], m[3, l]), h, kv)
                a = act[l]
                up = wp.where(wp.abs(yn[0]) >= pi, 1, 0) | wp.where(wp.abs(yn[1]) >= pi, 1, 0)
                # x·0 is 0 for finite x and NaN otherwise: a finiteness test without a call
                fin = wp.where(yn[0] * zero + yn[1] * zero + yn[2] * zero + yn[3] * zero == zero, 1, 0)
                flip = a & up
                bad = a & (1 - up) & (1 - fin)
                keep = a & (up | fin)
                for q in range(4):
                    prev[q, l] = wp.where(flip != 0, m[q, l], prev[q, l])
                    m[q, l] = wp.where(keep != 0, yn[q], m[q, l])
                taken[l] = taken[l] + a
                st[l] = wp.where(flip != 0, FLIPPED, wp.where(bad != 0, NONFINITE, st[l]))
                act[l] = a & (1 - up) & fin
                nact += act[l]
            k += 1
        return m, prev, st, taken, live

    @wp.func
    def advance_lanes(
        r0: int, c0: int, kv: Any, h: Any, step0: wp.int64, n: wp.int32, n_total: wp.int64,
        y: Any, status: Any, t_flip: Any, steps: Any,
    ):
        m, prev, st, taken, live = loop_lanes(r0, c0, kv, h, n, y, status)
        rows = y.shape[0]
        cols = y.shape[1]
        # write back every lane, branch-free: a lane that was not active writes what it
        # read (its state did not move), a clamped duplicate the same bits as its original
        s0 = ivec()
        n0 = ivec()
        t0 = dvec()
        for l in range(wp.static(L)):
            rr = wp.min(r0 + wp.static(l // pw), rows - 1)
            cc = wp.min(c0 + wp.static(l % pw), cols - 1)
            s0[l] = status[rr, cc]
            n0[l] = steps[rr, cc]
            t0[l] = t_flip[rr, cc]
        last = wp.where(step0 + wp.int64(n) >= n_total, 1, 0)
        still = int(0)
        for l in range(wp.static(L)):
            r = r0 + wp.static(l // pw)
            c = c0 + wp.static(l % pw)
            rr = wp.min(r, rows - 1)
            cc = wp.min(c, cols - 1)
            yl = vec(m[0, l], m[1, l], m[2, l], m[3, l])
            lv = live[l]
            sl = st[l]
            t_new = t0[l]
            if lv != 0 and sl == FLIPPED:
                yp = vec(prev[0, l], prev[1, l], prev[2, l], prev[3, l])
                t_new = (wp.float64(step0) + wp.float64(taken[l] - 1) + wp.float64(flip_fraction_call(yp, yl, h))) * wp.float64(h)
            t_flip[rr, cc] = t_new
            y[rr, cc] = yl
            steps[rr, cc] = n0[l] + taken[l]
            on = lv * wp.where(sl == ACTIVE, 1, 0)
            sl = wp.where(on * last != 0, NO_FLIP, sl)
            status[rr, cc] = wp.where(lv != 0, sl, s0[l])
            still += on * (1 - last) * wp.where(r < rows, 1, 0) * wp.where(c < cols, 1, 0)
        return still

    # the same shape as loop_lanes (out of line, ``while``, state returned): written as a
    # ``for`` over range(n) with the stores in the same function, clang vectorised it
    # 2.3× worse in float64
    @wp.func(inline=False)
    def fixed_loop(r0: int, c0: int, kv: Any, h: Any, n: wp.int32, y: Any):
        rows = y.shape[0]
        cols = y.shape[1]
        m = mat()
        for l in range(wp.static(L)):
            v = y[wp.min(r0 + wp.static(l // pw), rows - 1), wp.min(c0 + wp.static(l % pw), cols - 1)]
            m[0, l] = v[0]
            m[1, l] = v[1]
            m[2, l] = v[2]
            m[3, l] = v[3]
        k = wp.int32(0)
        while k < n:
            for l in range(wp.static(L)):
                yn = step(vec(m[0, l], m[1, l], m[2, l], m[3, l]), h, kv)
                m[0, l] = yn[0]
                m[1, l] = yn[1]
                m[2, l] = yn[2]
                m[3, l] = yn[3]
            k += 1
        return m

    @wp.func
    def fixed_lanes(r0: int, c0: int, kv: Any, h: Any, n: wp.int32, y: Any):
        m = fixed_loop(r0, c0, kv, h, n, y)
        rows = y.shape[0]
        cols = y.shape[1]
        for l in range(wp.static(L)):
            y[wp.min(r0 + wp.static(l // pw), rows - 1), wp.min(c0 + wp.static(l % pw), cols - 1)] = vec(m[0, l], m[1, l], m[2, l], m[3, l])

    return advance_lanes, fixed_lanes


@functools.lru_cache(maxsize=None)
def _start_kernel(model, scalar):
    """``flip_start``: the same for every integrator and kernel option (one module)."""
    vec = wp.types.vector(4, scalar)
    energy = model.energy

    @wp.kernel(enable_backward=False, module="unique")
    def flip_start(
        grid: TileGrid,
        params: PendulumParams,
        e_flip: wp.float64,
        y: wp.array2d(dtype=vec),
        status: wp.array2d(dtype=wp.int32),
        t_flip: wp.array2d(dtype=wp.float64),
        steps: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        y0 = initial_state(grid, r, c, scalar(0.0))
        # energy in float64 whatever the run's precision: the skip must be exact
        e0 = energy(wp.vector(wp.float64(y0[0]), wp.float64(y0[1]), grid.omega1, grid.omega2), params)
        y[r, c] = y0
        steps[r, c] = 0
        t_flip[r, c] = wp.float64(0.0)
        if e0 < e_flip:
            status[r, c] = LOW_ENERGY
        else:
            status[r, c] = ACTIVE

    return flip_start


def _device_paths(model, integrator, scalar, opt: KernelOptions):
    """``(coefficient_vector, cuda_pixel, cpu_pixel, cpu_lanes)``: the per-thread code of each
    device; ``cpu_pixel`` is None when the CPU uses lanes, ``cpu_lanes`` None when it does not.
    Each is a pair (flip advance, fixed advance)."""
    coefficient_vector, cuda_flip, cuda_fixed = _pixel_funcs(model, integrator, scalar, opt.trig_for(True))
    cpu_trig = opt.trig_for(False)
    if opt.lanes > 1:
        return coefficient_vector, (cuda_flip, cuda_fixed), None, _lane_funcs(integrator, scalar, cpu_trig, opt.lanes, opt.lane_rows)
    if cpu_trig == opt.trig_for(True):
        return coefficient_vector, (cuda_flip, cuda_fixed), (cuda_flip, cuda_fixed), None
    _, cpu_flip, cpu_fixed = _pixel_funcs(model, integrator, scalar, cpu_trig)
    return coefficient_vector, (cuda_flip, cuda_fixed), (cpu_flip, cpu_fixed), None


@functools.lru_cache(maxsize=None)
def _flip_kernels(model, integrator, scalar, opt: KernelOptions):
    vec = wp.types.vector(4, scalar)
    coefficient_vector, (gpu_pixel, _), cpu_one, cpu_many = _device_paths(model, integrator, scalar, opt)
    cpu_pixel = cpu_one[0] if cpu_one else None
    cpu_lanes = cpu_many[0] if cpu_many else None
    patch = opt.layout == "patch"
    lanes = opt.lanes
    pr = opt.lane_rows
    pw = lanes // pr

    @wp.kernel(enable_backward=False, module="unique", module_options=_module_options(opt))
    def flip_advance(
        params: PendulumParams,
        h: scalar,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        y: wp.array2d(dtype=vec),
        status: wp.array2d(dtype=wp.int32),
        t_flip: wp.array2d(dtype=wp.float64),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        kv = coefficient_vector(params)
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        if on_cuda():
            rr = r
            cc = c
            if wp.static(patch):
                rr, cc = patch_pixel(r, c, y.shape[0], y.shape[1])
            if gpu_pixel(rr, cc, kv, h, step0, n, n_total, y, status, t_flip, steps) != 0:
                wp.atomic_add(active, 0, 1)
        else:
            if wp.static(lanes > 1):
                if r % wp.static(pr) == 0 and c % wp.static(pw) == 0:
                    still = cpu_lanes(r, c, kv, h, step0, n, n_total, y, status, t_flip, steps)
                    if still > 0:
                        wp.atomic_add(active, 0, still)
            else:
                if cpu_pixel(r, c, kv, h, step0, n, n_total, y, status, t_flip, steps) != 0:
                    wp.atomic_add(active, 0, 1)

    return _start_kernel(model, scalar), flip_advance


@functools.lru_cache(maxsize=None)
def _fixed_kernel(model, integrator, scalar, opt: KernelOptions):
    vec = wp.types.vector(4, scalar)
    coefficient_vector, (_, gpu_fixed), cpu_one, cpu_many = _device_paths(model, integrator, scalar, opt)
    cpu_fixed = cpu_one[1] if cpu_one else None
    cpu_lanes = cpu_many[1] if cpu_many else None
    patch = opt.layout == "patch"
    lanes = opt.lanes
    pr = opt.lane_rows
    pw = lanes // pr

    @wp.kernel(enable_backward=False, module="unique", module_options=_module_options(opt))
    def fixed_advance(params: PendulumParams, h: scalar, n_steps: wp.int32, y: wp.array2d(dtype=vec)):
        r, c = wp.tid()
        kv = coefficient_vector(params)
        if on_cuda():
            rr = r
            cc = c
            if wp.static(patch):
                rr, cc = patch_pixel(r, c, y.shape[0], y.shape[1])
            gpu_fixed(rr, cc, kv, h, n_steps, y)
        else:
            if wp.static(lanes > 1):
                if r % wp.static(pr) == 0 and c % wp.static(pw) == 0:
                    cpu_lanes(r, c, kv, h, n_steps, y)
            else:
                cpu_fixed(r, c, kv, h, n_steps, y)

    return fixed_advance
