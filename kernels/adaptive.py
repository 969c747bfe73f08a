"""Adaptive (embedded-pair) kernels: every pendulum keeps its own clock and step size.

Per pixel the clock is ``t`` (float64, time units), the next trial step ``h`` (time
units), the last accepted error norm (PI controller memory) and the accepted / rejected
step counts, kept in an :class:`AdaptiveClock` of arrays between launches so that the
step sequence of a pendulum never depends on where a launch ends (tiling, launch size,
resume): a launch advances a pendulum by whole accepted steps while its ``t`` is below
the launch's ``t_seg``; only ``t_max`` clips a step.  The FSAL slope ``f = rhs(y)`` is
kept beside ``y`` for the same reason (a recomputed one could differ in the last bit).

Observers see accepted steps only: here the flip, the first time |θ1| or |θ2| reaches
π, located inside the accepted step by a root of the pair's own dense output
(order 4 for dopri54, 7 for dop853), so a flip time is as accurate as the solution.

* ``make_adaptive_flip_kernels``: ``adaptive_flip_start`` / ``adaptive_flip_advance`` of
  a flip-time tile (rows, cols).  On the CPU, ``lanes`` pixels per thread run in lock
  step with different step sizes: every lane attempts its own step, and accepting,
  rejecting, finishing are per-lane selects (masked, not serialised).
* ``make_adaptive_advance_kernel``: integrate a list of states to a common time (tests,
  :mod:`dpwarp.trajectory`).
* ``make_dense_probe_kernel``: one step and its dense output at given fractions (tests).
"""


import functools
from typing import Any

import warp as wp

from .driver import LANE_CPU_FLAGS  # the lane kernels' clang flags (why: see there)
from .embedded import StepControl, dense_eval_for, propose_step
from .grid import TileGrid, initial_state
from .models import PendulumParams, coefficient_rhs
from .status import ACTIVE, FLIPPED, LOW_ENERGY, NO_FLIP, STEP_LIMIT


@wp.struct
class AdaptiveClock:
    """Per-pixel clock of an adaptive tile, arrays of shape (rows, cols).

    ``t`` float64 time reached (time units); ``h`` float64 next trial step (time units);
    ``err_prev`` float64 last accepted squared error norm (≥ 1e-8, the PI memory);
    ``accepted`` / ``rejected`` int32 step counts.
    """

    t: wp.array2d(dtype=wp.float64)
    h: wp.array2d(dtype=wp.float64)
    err_prev: wp.array2d(dtype=wp.float64)
    accepted: wp.array2d(dtype=wp.int32)
    rejected: wp.array2d(dtype=wp.int32)


@functools.lru_cache(maxsize=None)
def _crossing(pair):
    dense_eval = dense_eval_for(pair)

    @wp.func
    def dense_crossing(F: Any, th0: Any, q: int, target: Any):
        """Fraction x ∈ [0, 1] of the step where component ``q`` of the dense output reaches
        ``target`` (which lies between its values at x = 0 and 1); safeguarded Newton."""
        one = type(th0)(1.0)
        zero = type(th0)(0.0)
        end, _d = dense_eval(F, one)
        th1 = th0 + end[q]
        sg = one
        if th1 < th0:  # mirror a falling angle (keeps θ → −θ symmetry exact)
            sg = -one
        lo = zero
        hi = one
        x = wp.clamp((target - th0) / (th1 - th0), zero, one)
        for _ in range(16):
            v, dv = dense_eval(F, x)
            g = sg * (th0 + v[q] - target)
            dg = sg * dv[q]
            if g < zero:
                lo = x
            else:
                hi = x
            xn = x - g / dg
            if dg == zero or xn < lo or xn > hi:  # (a converged x = hi or lo stays)
                xn = type(th0)(0.5) * (lo + hi)
            x = xn
        return x

    return dense_crossing


@functools.lru_cache(maxsize=None)
def _flip_time(model_rhs, pair):
    dense = pair.build_dense(model_rhs)
    crossing = _crossing(pair)

    @wp.func(inline=False)
    def flip_time(y0: Any, f0: Any, y1: Any, t0: wp.float64, h: Any, kv: Any):
        """Time (float64) at which the step ``y0 → y1`` of ``h`` from ``t0`` first reaches |θ| = π."""
        F = dense(y0, f0, h, kv)
        pi = type(h)(wp.pi)
        x = type(h)(1.0)
        if wp.abs(y1[0]) >= pi:
            x = wp.min(x, crossing(F, y0[0], 0, wp.sign(y1[0]) * pi))
        if wp.abs(y1[1]) >= pi:
            x = wp.min(x, crossing(F, y0[1], 1, wp.sign(y1[1]) * pi))
        return t0 + wp.float64(x) * wp.float64(h)

    return flip_time


def _coefficient_vector(model, scalar):
    coefficients = model.coefficients

    @wp.func
    def coefficient_vector(params: PendulumParams):
        a, b, c, d, e = coefficients(params, scalar(0.0))
        return wp.vector(a, b, c, d, e)

    return coefficient_vector


def _pixel_funcs(model, pair, scalar, trig):
    rhs = coefficient_rhs(trig)
    attempt = pair.build_attempt(rhs)
    flip_time = _flip_time(rhs, pair)

    @wp.func
    def advance_pixel(
        r: int, c: int, kv: Any, ctl: StepControl, t_seg: wp.float64, t_end: wp.float64,
        y: Any, f: Any, clock: AdaptiveClock, status: Any, t_flip: Any,
    ):
        if status[r, c] != ACTIVE:
            return 0
        pi = scalar(wp.pi)
        rtol = scalar(ctl.rtol)
        atol = scalar(ctl.atol)
        yc = y[r, c]
        fc = f[r, c]
        t = clock.t[r, c]
        h = scalar(clock.h[r, c])
        ep = scalar(clock.err_prev[r, c])
        acc = clock.accepted[r, c]
        rej = clock.rejected[r, c]
        st = ACTIVE
        rejected = bool(False)
        while t < t_seg and st == ACTIVE:
            last = wp.float64(h) >= t_end - t
            ht = h
            if last:
                ht = scalar(t_end - t)
            y1, f1, err = attempt(yc, fc, ht, kv, rtol, atol)
            ok, hn, en = propose_step(ht, err, ep, rejected, ctl)
            if ok:
                acc += 1
                if wp.abs(y1[0]) >= pi or wp.abs(y1[1]) >= pi:
                    t_flip[r, c] = flip_time(yc, fc, y1, t, ht, kv)
                    st = FLIPPED
                t = t + wp.float64(ht)
                if last:
                    t = t_end
                    if st == ACTIVE:
                        st = NO_FLIP
                yc = y1
                fc = f1
                ep = en
                rejected = False
                if not last:
                    h = hn
                    if st == ACTIVE and wp.float64(hn) < ctl.h_min:
                        st = STEP_LIMIT
            else:
                rej += 1
                rejected = True
                h = hn
                if wp.float64(hn) < ctl.h_min:
                    st = STEP_LIMIT
        y[r, c] = yc
        f[r, c] = fc
        clock.t[r, c] = t
        clock.h[r, c] = wp.float64(h)
        clock.err_prev[r, c] = wp.float64(ep)
        clock.accepted[r, c] = acc
        clock.rejected[r, c] = rej
        status[r, c] = st
        if st == ACTIVE:
            return 1
        return 0

    return advance_pixel


def _lane_funcs(model, pair, scalar, trig, lanes, lane_rows):
    """``lanes`` pixels per CPU thread in lock step, each with its own clock (see module doc).

    Lane state is held component-major ((4, L) matrices, length-L vectors) so that clang
    can pack the lanes into SIMD registers; every per-lane decision is a select.  A lane
    that is finished or past its launch's ``t_seg`` keeps computing a step whose results
    are dropped.  Lanes past the tile's edge duplicate the edge pixel (clamped index) and
    write the same bits.  The flip time is found after the loop, once per flipped lane,
    from the flipping step's start state and length kept per lane.
    """
    rhs = coefficient_rhs(trig)
    attempt = pair.build_attempt(rhs)
    flip_time = _flip_time(rhs, pair)
    L = lanes
    pw = lanes // lane_rows
    vec = wp.types.vector(4, scalar)
    mat = wp.types.matrix((4, L), scalar)
    ivec = wp.types.vector(L, wp.int32)
    svec = wp.types.vector(L, scalar)
    dvec = wp.types.vector(L, wp.float64)

    @wp.func(inline=False)
    def loop_lanes(
        r0: int, c0: int, kv: Any, ctl: StepControl, t_seg: wp.float64, t_end: wp.float64,
        y: Any, f: Any, clock: AdaptiveClock, status: Any,
    ):
        rows = y.shape[0]
        cols = y.shape[1]
        pi = scalar(wp.pi)
        zero = scalar(0.0)
        rtol = scalar(ctl.rtol)
        atol = scalar(ctl.atol)
        m = mat()
        fm = mat()
        pm = mat()  # start state of the flipping step
        pf = mat()
        tv = dvec()
        pt = dvec()
        hv = svec()
        ph = svec()
        ev = svec()
        acc = ivec()
        rej = ivec()
        st = ivec()
        act = ivec()
        rjf = ivec()
        nact = int(0)
        for l in range(wp.static(L)):
            rr = wp.min(r0 + wp.static(l // pw), rows - 1)
            cc = wp.min(c0 + wp.static(l % pw), cols - 1)
            v = y[rr, cc]
            g = f[rr, cc]
            for q in range(4):
                m[q, l] = v[q]
                fm[q, l] = g[q]
            tv[l] = clock.t[rr, cc]
            hv[l] = scalar(clock.h[rr, cc])
            ev[l] = scalar(clock.err_prev[rr, cc])
            acc[l] = clock.accepted[rr, cc]
            rej[l] = clock.rejected[rr, cc]
            s0 = status[rr, cc]
            st[l] = s0
            a = wp.where(s0 == ACTIVE, 1, 0) * wp.where(tv[l] < t_seg, 1, 0)
            act[l] = a
            nact += a
        while nact > 0:
            nact = 0
            for l in range(wp.static(L)):
                a = act[l]
                t = tv[l]
                h = hv[l]
                last = wp.where(wp.float64(h) >= t_end - t, 1, 0)
                ht = wp.where(last != 0, scalar(t_end - t), h)
                yl = vec(m[0, l], m[1, l], m[2, l], m[3, l])
                fl = vec(fm[0, l], fm[1, l], fm[2, l], fm[3, l])
                y1, f1, err = attempt(yl, fl, ht, kv, rtol, atol)
                ok, hn, en = propose_step(ht, err, ev[l], rjf[l] != 0, ctl)
                oki = wp.where(ok, 1, 0)
                okk = a * oki
                bad = a * (1 - oki)
                up = wp.where(wp.abs(y1[0]) >= pi, 1, 0) | wp.where(wp.abs(y1[1]) >= pi, 1, 0)
                flip = okk & up
                for q in range(4):
                    pm[q, l] = wp.where(flip != 0, m[q, l], pm[q, l])
                    pf[q, l] = wp.where(flip != 0, fm[q, l], pf[q, l])
                    m[q, l] = wp.where(okk != 0, y1[q], m[q, l])
                    fm[q, l] = wp.where(okk != 0, f1[q], fm[q, l])
                pt[l] = wp.where(flip != 0, t, pt[l])
                ph[l] = wp.where(flip != 0, ht, ph[l])
                tn = wp.where(last != 0, t_end, t + wp.float64(ht))
                tv[l] = wp.where(okk != 0, tn, t)
                ev[l] = wp.where(okk != 0, en, ev[l])
                hv[l] = wp.where(a * (1 - oki * last) != 0, hn, h)
                acc[l] = acc[l] + okk
                rej[l] = rej[l] + bad
                rjf[l] = wp.where(okk != 0, 0, wp.where(bad != 0, 1, rjf[l]))
                lim = (bad | (okk * (1 - last) * (1 - up))) * wp.where(wp.float64(hn) < ctl.h_min, 1, 0)
                done = okk * last
                s = st[l]
                s = wp.where(flip != 0, FLIPPED, s)
                s = wp.where(done * (1 - up) != 0, NO_FLIP, s)
                s = wp.where(lim != 0, STEP_LIMIT, s)
                st[l] = s
                a = a * wp.where(s == ACTIVE, 1, 0) * wp.where(tv[l] < t_seg, 1, 0)
                act[l] = a
                nact += a
        return m, fm, pm, pf, pt, ph, tv, hv, ev, acc, rej, st

    @wp.func
    def advance_lanes(
        r0: int, c0: int, kv: Any, ctl: StepControl, t_seg: wp.float64, t_end: wp.float64,
        y: Any, f: Any, clock: AdaptiveClock, status: Any, t_flip: Any,
    ):
        s_in = ivec()
        t_in = dvec()
        rows = y.shape[0]
        cols = y.shape[1]
        for l in range(wp.static(L)):
            rr = wp.min(r0 + wp.static(l // pw), rows - 1)
            cc = wp.min(c0 + wp.static(l % pw), cols - 1)
            s_in[l] = status[rr, cc]
            t_in[l] = t_flip[rr, cc]
        m, fm, pm, pf, pt, ph, tv, hv, ev, acc, rej, st = loop_lanes(r0, c0, kv, ctl, t_seg, t_end, y, f, clock, status)
        still = int(0)
        for l in range(wp.static(L)):
            r = r0 + wp.static(l // pw)
            c = c0 + wp.static(l % pw)
            rr = wp.min(r, rows - 1)
            cc = wp.min(c, cols - 1)
            yl = vec(m[0, l], m[1, l], m[2, l], m[3, l])
            tf = t_in[l]
            if s_in[l] == ACTIVE and st[l] == FLIPPED:
                tf = flip_time(vec(pm[0, l], pm[1, l], pm[2, l], pm[3, l]), vec(pf[0, l], pf[1, l], pf[2, l], pf[3, l]),
                               yl, pt[l], ph[l], kv)
            t_flip[rr, cc] = tf
            y[rr, cc] = yl
            f[rr, cc] = vec(fm[0, l], fm[1, l], fm[2, l], fm[3, l])
            clock.t[rr, cc] = tv[l]
            clock.h[rr, cc] = wp.float64(hv[l])
            clock.err_prev[rr, cc] = wp.float64(ev[l])
            clock.accepted[rr, cc] = acc[l]
            clock.rejected[rr, cc] = rej[l]
            status[rr, cc] = st[l]
            still += wp.where(st[l] == ACTIVE, 1, 0) * wp.where(r < rows, 1, 0) * wp.where(c < cols, 1, 0)
        return still

    return advance_lanes


def default_lanes(pair, scalar) -> int:
    """CPU pixels per thread: 8 in float32, 4 in float64 (dop853's 13-stage step is long:
    more lanes only lengthened compile time)."""
    return 8 if scalar == wp.float32 else 4


def make_adaptive_flip_kernels(model, pair, scalar, cuda: bool, lanes: int | None = None):
    """``(adaptive_flip_start, adaptive_flip_advance)`` of a flip-time tile.

    ``adaptive_flip_start(grid, params, ctl, e_flip, t_end, y, f, clock, status, t_flip)``:
    initial states from ``grid``, ``f = rhs(y)``, the initial step (Hairer's rule, one
    more rhs), clocks at 0; energy below ``e_flip`` gives ``LOW_ENERGY``.
    ``adaptive_flip_advance(params, ctl, t_seg, t_end, y, f, clock, status, t_flip, active)``:
    every active pixel takes accepted steps while its ``t < t_seg``; ``t_end`` (t_max)
    clips the last step and ends the pixel with ``NO_FLIP``; ``active[0]`` counts the
    pixels still active.  Arrays (rows, cols): ``y``/``f`` vector(4, scalar), ``status``
    int32, ``t_flip`` float64 (time units, valid where ``FLIPPED``).

    ``cuda`` picks the device code at compile time (one pixel per thread in 8×4 patches on
    CUDA, ``lanes`` per thread on the CPU; ``lanes=1`` one pixel per thread).
    """
    lanes = 1 if cuda else (lanes or default_lanes(pair, scalar))
    return _adaptive_flip_kernels(model, pair, scalar, cuda, lanes)


@functools.lru_cache(maxsize=None)
def _adaptive_flip_kernels(model, pair, scalar, cuda, lanes):
    from .driver import patch_pixel  # the CUDA 8×4 patch order of the driver

    vec = wp.types.vector(4, scalar)
    trig = "native" if cuda else "poly"
    lane_rows = {8: 2, 4: 2, 16: 4}.get(lanes, 1)
    pw = lanes // lane_rows
    coefficient_vector = _coefficient_vector(model, scalar)
    rhs = coefficient_rhs(trig)
    initial_step = pair.build_initial_step(rhs)
    pixel = _pixel_funcs(model, pair, scalar, trig)
    many = _lane_funcs(model, pair, scalar, trig, lanes, lane_rows) if lanes > 1 else None
    energy = model.energy
    options = {"cpu_compiler_flags": LANE_CPU_FLAGS} if lanes > 1 else {}

    @wp.kernel(enable_backward=False, module="unique", module_options=options)
    def adaptive_flip_start(
        grid: TileGrid, params: PendulumParams, ctl: StepControl, e_flip: wp.float64, t_end: wp.float64,
        y: wp.array2d(dtype=vec), f: wp.array2d(dtype=vec), clock: AdaptiveClock,
        status: wp.array2d(dtype=wp.int32), t_flip: wp.array2d(dtype=wp.float64),
    ):
        r, c = wp.tid()
        kv = coefficient_vector(params)
        y0 = initial_state(grid, r, c, scalar(0.0))
        e0 = energy(wp.vector(wp.float64(y0[0]), wp.float64(y0[1]), grid.omega1, grid.omega2), params)
        f0 = rhs(y0, kv)
        h0 = initial_step(y0, f0, kv, scalar(ctl.rtol), scalar(ctl.atol), scalar(t_end))
        y[r, c] = y0
        f[r, c] = f0
        clock.t[r, c] = wp.float64(0.0)
        clock.h[r, c] = wp.min(wp.float64(h0), ctl.h_max)
        clock.err_prev[r, c] = wp.float64(1e-8)
        clock.accepted[r, c] = 0
        clock.rejected[r, c] = 0
        t_flip[r, c] = wp.float64(0.0)
        if e0 < e_flip:
            status[r, c] = LOW_ENERGY
        else:
            status[r, c] = ACTIVE

    @wp.kernel(enable_backward=False, module="unique", module_options=options)
    def adaptive_flip_advance(
        params: PendulumParams, ctl: StepControl, t_seg: wp.float64, t_end: wp.float64,
        y: wp.array2d(dtype=vec), f: wp.array2d(dtype=vec), clock: AdaptiveClock,
        status: wp.array2d(dtype=wp.int32), t_flip: wp.array2d(dtype=wp.float64), active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        kv = coefficient_vector(params)
        if wp.static(cuda):
            rr, cc = patch_pixel(r, c, y.shape[0], y.shape[1])
            if pixel(rr, cc, kv, ctl, t_seg, t_end, y, f, clock, status, t_flip) != 0:
                wp.atomic_add(active, 0, 1)
        elif wp.static(lanes > 1):
            if r % wp.static(lane_rows) == 0 and c % wp.static(pw) == 0:
                still = many(r, c, kv, ctl, t_seg, t_end, y, f, clock, status, t_flip)
                if still > 0:
                    wp.atomic_add(active, 0, still)
        else:
            if pixel(r, c, kv, ctl, t_seg, t_end, y, f, clock, status, t_flip) != 0:
                wp.atomic_add(active, 0, 1)

    return adaptive_flip_start, adaptive_flip_advance


@functools.lru_cache(maxsize=None)
def make_adaptive_advance_kernel(model, pair, scalar):
    """``adaptive_advance(params, ctl, t_end, y, accepted, rejected, status)``: integrate every
    state of ``y`` (1D, vector(4, scalar)) from t = 0 to ``t_end`` adaptively, in place
    (initial step by Hairer's rule); ``status`` NO_FLIP when it reached ``t_end``,
    STEP_LIMIT when the step fell below ``ctl.h_min``.  No flip test."""
    vec = wp.types.vector(4, scalar)
    attempt = pair.build_attempt(model.rhs)
    initial_step = pair.build_initial_step(model.rhs)

    @wp.kernel(enable_backward=False, module="unique")
    def adaptive_advance(
        params: PendulumParams, ctl: StepControl, t_end: wp.float64, y: wp.array(dtype=vec),
        accepted: wp.array(dtype=wp.int32), rejected: wp.array(dtype=wp.int32), status: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        rtol = scalar(ctl.rtol)
        atol = scalar(ctl.atol)
        yc = y[i]
        fc = model.rhs(yc, params)
        h = wp.min(initial_step(yc, fc, params, rtol, atol, scalar(t_end)), scalar(ctl.h_max))
        t = wp.float64(0.0)
        ep = scalar(1e-8)
        acc = int(0)
        rej = int(0)
        st = ACTIVE
        rejected_now = bool(False)
        while st == ACTIVE:
            last = wp.float64(h) >= t_end - t
            ht = h
            if last:
                ht = scalar(t_end - t)
            y1, f1, err = attempt(yc, fc, ht, params, rtol, atol)
            ok, hn, en = propose_step(ht, err, ep, rejected_now, ctl)
            if ok:
                acc += 1
                t = t + wp.float64(ht)
                yc = y1
                fc = f1
                ep = en
                rejected_now = bool(False)
                if last:
                    st = NO_FLIP
                elif wp.float64(hn) < ctl.h_min:
                    st = STEP_LIMIT
            else:
                rej += 1
                rejected_now = True
                if wp.float64(hn) < ctl.h_min:
                    st = STEP_LIMIT
            h = hn
        y[i] = yc
        accepted[i] = acc
        rejected[i] = rej
        status[i] = st

    return adaptive_advance


@functools.lru_cache(maxsize=None)
def make_dense_probe_kernel(model, pair, scalar):
    """``dense_probe(params, h, x, y0, y1, yx)``: one step of ``h`` from each ``y0[i]`` (``y1[i]``
    its end) and the dense output at fractions ``x[j]``: ``yx[i, j]``."""
    vec = wp.types.vector(4, scalar)
    stages_attempt = pair.build_attempt(model.rhs)
    dense = pair.build_dense(model.rhs)
    dense_eval = dense_eval_for(pair)

    @wp.kernel(enable_backward=False, module="unique")
    def dense_probe(
        params: PendulumParams, h: scalar, x: wp.array(dtype=scalar), y0: wp.array(dtype=vec),
        y1: wp.array(dtype=vec), yx: wp.array2d(dtype=vec),
    ):
        i = wp.tid()
        yi = y0[i]
        fi = model.rhs(yi, params)
        yn, _f, _e = stages_attempt(yi, fi, h, params, scalar(1e-6), scalar(1e-6))
        y1[i] = yn
        F = dense(yi, fi, h, params)
        for j in range(x.shape[0]):
            v, _d = dense_eval(F, x[j])
            yx[i, j] = yi + v

    return dense_probe
