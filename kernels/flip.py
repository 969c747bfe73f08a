"""Flip-time map kernels: start every pixel, then advance it until an arm flips.

A flip is the first time either arm passes through the upright position, i.e.
its continuous angle reaches an odd multiple of π.  Starts lie inside (−π, π),
so the first flip is the first time ``|θ1|`` or ``|θ2|`` reaches π.  Its time is
found inside the step by a root of the cubic Hermite interpolant of θ(t) through
both step ends (θ and θ' = ω are in the state), accurate to O(h⁴).
"""


import functools
from typing import Any

import warp as wp

from .grid import TileGrid, initial_state
from .models import PendulumParams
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


@functools.lru_cache(maxsize=None)
def make_flip_kernels(model, integrator, scalar):
    """The two kernels of a flip-time map for ``model``, ``integrator`` and ``scalar`` type.

    ``flip_start(grid, params, e_flip, y, status, t_flip, steps)`` fills a tile:
    ``y`` (rows, cols) of vector(4, scalar), ``status`` int32, ``t_flip`` float64,
    ``steps`` int32.  Pixels with energy below ``e_flip`` get ``LOW_ENERGY``.

    ``flip_advance(params, h, step0, n_steps, n_total, y, status, t_flip, steps, active)``
    advances every active pixel by up to ``n_steps`` steps of ``h`` (time units),
    starting at global step ``step0``; a pixel that reaches step ``n_total``
    unflipped gets ``NO_FLIP``.  ``active[0]`` is incremented once per pixel still
    active at the end of the launch.
    """
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)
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

    @wp.kernel(enable_backward=False, module="unique")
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
        if status[r, c] != ACTIVE:
            return
        pi = scalar(wp.pi)
        yc = y[r, c]
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        while k < n:
            yn = step(yc, h, params)
            k += 1
            if wp.abs(yn[0]) >= pi or wp.abs(yn[1]) >= pi:
                s = scalar(1.0)
                if wp.abs(yn[0]) >= pi:
                    s = wp.min(s, hermite_crossing(yc[0], yn[0], h * yc[2], h * yn[2], wp.sign(yn[0]) * pi))
                if wp.abs(yn[1]) >= pi:
                    s = wp.min(s, hermite_crossing(yc[1], yn[1], h * yc[3], h * yn[3], wp.sign(yn[1]) * pi))
                t_flip[r, c] = (wp.float64(step0) + wp.float64(k - 1) + wp.float64(s)) * wp.float64(h)
                st = FLIPPED
                yc = yn
                break
            if not (wp.isfinite(yn[0]) and wp.isfinite(yn[1]) and wp.isfinite(yn[2]) and wp.isfinite(yn[3])):
                st = NONFINITE
                break
            yc = yn
        y[r, c] = yc
        steps[r, c] = steps[r, c] + k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = NO_FLIP
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return flip_start, flip_advance
