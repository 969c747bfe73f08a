"""The flip-time map: an observer of the one advance driver (:mod:`~dpwarp.kernels.driver`).

A flip is the first time either arm passes through the upright position, i.e.
its continuous angle reaches an odd multiple of π.  Starts lie inside (−π, π),
so the first flip is the first time ``|θ1|`` or ``|θ2|`` reaches π.  Its time is
found inside the step by a root of the cubic Hermite interpolant of θ(t) through
both step ends (θ and θ' = ω are in the state), accurate to O(h⁴); with an adaptive
pair, by a root of the pair's own dense output (order 4 for dopri54, 7 for dop853).

**Grazes.**  An arm may pass π and fall back inside one step, so that neither step end is
past it.  Where an angle's velocity changes sign in a step and its end values plus a bound
on the interpolant's overshoot (``GRAZE_MARGIN``) reach π, the observer says
``LOOK_INSIDE``; ``resolve`` then finds the extremum of that angle's interpolant (the
Hermite cubic, or the pair's dense output) and, where it reaches ±π, the crossing before
it.  A flip is the first time |θ| reaches π, not the first step end past it.

Starts whose energy (float64, from the angles as rounded to the run's precision) is
below the flip bound ``e_flip`` can never flip and get ``LOW_ENERGY`` without being
integrated.  Per pixel the observer keeps one float64: the flip time (time units).

How the kernels are made fast is the driver's business (:class:`~dpwarp.kernels.options.KernelOptions`:
trig, CUDA patch layout, CPU lanes, fast math, refill); :data:`~dpwarp.kernels.options.REFERENCE` names the plain
one-pixel-per-thread form that ``tests/test_optimised_kernels.py`` checks them against.
"""


import functools
from typing import Any

import warp as wp

from .driver import make_map_kernels
from .embedded import make_dense_crossing
from .observer import Observer, ObserverHooks
from .options import KernelOptions, device_kind
from .status import ACTIVE, FLIPPED, LOOK_INSIDE, LOW_ENERGY, NO_FLIP, NONFINITE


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


@functools.lru_cache(maxsize=None)
def flip_fraction_of(n: int):
    """:func:`flip_fraction` for a state of ``n`` angles and ``n`` velocities (n = 2: that function)."""
    if n == 2:
        return flip_fraction

    @wp.func
    def flip_fraction_n(yc: Any, yn: Any, h: Any):
        pi = type(h)(wp.pi)
        s = type(h)(1.0)
        for i in range(wp.static(n)):
            if wp.abs(yn[i]) >= pi:
                s = wp.min(s, hermite_crossing(yc[i], yn[i], h * yc[i + wp.static(n)], h * yn[i + wp.static(n)],
                                               wp.sign(yn[i]) * pi))
        return s

    return flip_fraction_n


@functools.lru_cache(maxsize=None)
def finite_flag_of(dim: int):
    """:func:`finite_flag` over all ``dim`` components (dim = 4: that function)."""
    if dim == 4:
        return finite_flag

    @wp.func(inline=True)
    def finite_flag_n(z: Any):
        zero = type(z[0])(0.0)
        acc = z[0] * zero
        for j in range(1, wp.static(dim)):
            acc = acc + z[j] * zero
        return wp.where(acc == zero, 1, 0)

    return finite_flag_n


#: an angle is looked at inside the step (a possible graze) where its velocity changes sign
#: and ``max(|θ0|, |θ1|) + GRAZE_MARGIN · h (|ω0| + |ω1|)`` reaches π.  The cubic Hermite
#: interpolant overshoots its end values by at most (4/27) h (|ω0| + |ω1|) (its slope weights
#: s (1 − s)² and s² (1 − s) peak at 4/27); 1/4 leaves room for a pair's dense output, which
#: differs from the Hermite cubic by a higher order in h.
GRAZE_MARGIN = 0.25


@functools.lru_cache(maxsize=None)
def graze_flag_of(n: int):
    """``@wp.func graze_flag(z0, z1, h) -> int``: 1 where some angle of the step ``z0 → z1``
    (length ``h``) may reach ±π inside it (see :data:`GRAZE_MARGIN`); no branch."""

    @wp.func(inline=True)
    def graze_flag(z0: Any, z1: Any, h: Any):
        pi = type(h)(wp.pi)
        zero = type(h)(0.0)
        margin = type(h)(wp.static(GRAZE_MARGIN))
        g = int(0)
        for i in range(wp.static(n)):
            w0 = z0[i + wp.static(n)]
            w1 = z1[i + wp.static(n)]
            near = wp.max(wp.abs(z0[i]), wp.abs(z1[i])) + margin * h * (wp.abs(w0) + wp.abs(w1))
            g = g | (wp.where(w0 * w1 < zero, 1, 0) & wp.where(near >= pi, 1, 0))
        return g

    return graze_flag


@wp.func
def hermite_graze(a0: Any, a1: Any, b0: Any, b1: Any):
    """Fraction s ∈ [0, 1] of a step where the cubic Hermite interpolant (end values ``a0``,
    ``a1`` inside (−π, π), end slopes times the step ``b0``, ``b1`` of opposite signs) reaches
    ±π at its extremum's side, or 2 where it stays inside.  The extremum by bisection on the
    interpolant's slope; the crossing before it as the Hermite root of the cubic restricted to
    [0, extremum] (a cubic's piece is the Hermite cubic of its own ends).  Exactly odd in the
    angles: mirrored starts stay mirrored."""
    one = type(a0)(1.0)
    zero = type(a0)(0.0)
    two = type(a0)(2.0)
    three = type(a0)(3.0)
    six = type(a0)(6.0)
    pi = type(a0)(wp.pi)
    s = two
    if b0 * b1 < zero and wp.abs(a0) < pi and wp.abs(a1) < pi:
        lo = zero
        hi = one
        for _ in range(40):
            x = type(a0)(0.5) * (lo + hi)
            d = six * (x * x - x) * (a0 - a1) + (three * x * x - type(a0)(4.0) * x + one) * b0 + (three * x * x - two * x) * b1
            if d * b0 > zero:
                lo = x
            else:
                hi = x
        x = type(a0)(0.5) * (lo + hi)
        x2 = x * x
        x3 = x2 * x
        pm = (two * x3 - three * x2 + one) * a0 + (x3 - two * x2 + x) * b0 + (three * x2 - two * x3) * a1 + (x3 - x2) * b1
        if wp.abs(pm) >= pi:
            s = x * hermite_crossing(a0, pm, b0 * x, zero, wp.sign(pm) * pi)
    return s


@functools.lru_cache(maxsize=None)
def make_dense_graze(dense_eval):
    """``@wp.func dense_graze(F, th0, q) -> x``: like :func:`hermite_graze` on
    component ``q`` of a pair's dense output ``F`` (start value ``th0``): the fraction of the
    step where it reaches ±π before its extremum, or 2 where it stays inside (−π, π)."""

    @wp.func
    def dense_graze(F: Any, th0: Any, q: int):
        one = type(th0)(1.0)
        zero = type(th0)(0.0)
        two = type(th0)(2.0)
        pi = type(th0)(wp.pi)
        x = two
        _v0, d0 = dense_eval(F, zero)
        end, d1 = dense_eval(F, one)
        th1 = th0 + end[q]
        if d0[q] * d1[q] < zero and wp.abs(th0) < pi and wp.abs(th1) < pi:
            lo = zero
            hi = one
            for _ in range(40):
                m = type(th0)(0.5) * (lo + hi)
                _v, dv = dense_eval(F, m)
                if dv[q] * d0[q] > zero:
                    lo = m
                else:
                    hi = m
            xm = type(th0)(0.5) * (lo + hi)
            vm, _dm = dense_eval(F, xm)
            pm = th0 + vm[q]
            if wp.abs(pm) >= pi:
                target = wp.sign(pm) * pi
                sg = wp.sign(pm)  # mirror a falling angle (keeps θ → −θ symmetry exact)
                lo = zero
                hi = xm
                y = xm * wp.clamp((target - th0) / (pm - th0), zero, one)
                for _ in range(24):
                    v, dv = dense_eval(F, y)
                    g = sg * (th0 + v[q] - target)
                    dg = sg * dv[q]
                    if g < zero:
                        lo = y
                    else:
                        hi = y
                    yn = y - g / dg
                    if dg == zero or yn < lo or yn > hi:
                        yn = type(th0)(0.5) * (lo + hi)
                    y = yn
                x = y
        return x

    return dense_graze


@functools.lru_cache(maxsize=None)
def _graze_fraction(clock, n: int):
    """``@wp.func graze(F, z0, z1, h)``: the least fraction of the step ``z0 → z1`` where an
    angle grazes ±π inside it (2 for none): :func:`hermite_graze` for fixed steps, the pair's
    dense output ``F`` for adaptive ones."""
    if not clock.adaptive:

        @wp.func
        def hermite_grazes(F: Any, z0: Any, z1: Any, h: Any):
            s = type(h)(2.0)
            for i in range(wp.static(n)):
                s = wp.min(s, hermite_graze(z0[i], z1[i], h * z0[i + wp.static(n)], h * z1[i + wp.static(n)]))
            return s

        return hermite_grazes
    graze = make_dense_graze(clock.dense_eval)

    @wp.func
    def dense_grazes(F: Any, z0: Any, z1: Any, h: Any):
        s = type(h)(2.0)
        for i in range(wp.static(n)):
            s = wp.min(s, graze(F, z0[i], i))
        return s

    return dense_grazes


@functools.lru_cache(maxsize=None)
def _flip_resolve(clock, n: int):
    """``resolve`` of the flip observer for ``n`` angles: at ``FLIPPED`` the first end
    crossing or an earlier graze; at ``LOOK_INSIDE`` a graze, if any (``FLIPPED``), else
    ``ACTIVE``."""
    time_at = clock.time_at
    fraction = _flip_fraction(clock, n)
    grazes = _graze_fraction(clock, n)

    @wp.func
    def resolve(op: FlipParams, ov: Any, z0: Any, z1: Any, F: Any, index: wp.int64, t0: wp.float64, h: Any,
                code: int):
        o = ov
        c = code
        if code == FLIPPED or code == LOOK_INSIDE:
            s = type(h)(2.0)
            if code == FLIPPED:
                s = fraction(F, z0, z1, h)
            s = wp.min(s, grazes(F, z0, z1, h))
            if s <= type(h)(1.0):
                o[0] = time_at(index, t0, h, s)
                c = FLIPPED
            else:
                c = ACTIVE
        return o, c

    return resolve


@wp.struct
class FlipParams:
    """``e_flip``: energy below which a start cannot flip (float64, model energy unit; −inf: no skip)."""

    e_flip: wp.float64


@wp.func(inline=True)
def finite_flag(z: Any):
    """1 if the first four components of ``z`` are finite, else 0, without a call or a branch
    (x·0 is 0 for finite x and NaN otherwise)."""
    zero = type(z[0])(0.0)
    return wp.where(z[0] * zero + z[1] * zero + z[2] * zero + z[3] * zero == zero, 1, 0)


class FlipObserver(Observer):
    """Flip time: the first crossing of any |θ_i| = π (a graze inside a step included), the
    time by the Hermite root or the pair's dense output."""

    system = "plain"
    nv = 1
    Params = FlipParams

    def build(self, model, scalar, trig, clock):
        return _flip_funcs(model, scalar, clock)


FLIP = FlipObserver("flip")


def _flip_fraction(clock, n: int = 2):
    """``@wp.func fraction(F, z0, z1, h)``: where in the step ``z0 → z1`` an arm reaches ±π:
    the Hermite root for fixed steps, the root of the pair's dense output ``F`` (order 4 or
    7, as accurate as the solution) for adaptive ones; ``n`` angles."""
    if not clock.adaptive:
        fraction = flip_fraction_of(n)

        @wp.func
        def hermite_fraction(F: Any, z0: Any, z1: Any, h: Any):
            return fraction(z0, z1, h)

        return hermite_fraction
    crossing = make_dense_crossing(clock.dense_eval)
    if n != 2:

        @wp.func
        def dense_fraction_n(F: Any, z0: Any, z1: Any, h: Any):
            pi = type(h)(wp.pi)
            x = type(h)(1.0)
            for i in range(wp.static(n)):
                if wp.abs(z1[i]) >= pi:
                    x = wp.min(x, crossing(F, z0[i], i, wp.sign(z1[i]) * pi))
            return x

        return dense_fraction_n

    @wp.func
    def dense_fraction(F: Any, z0: Any, z1: Any, h: Any):
        pi = type(h)(wp.pi)
        x = type(h)(1.0)
        if wp.abs(z1[0]) >= pi:
            x = wp.min(x, crossing(F, z0[0], 0, wp.sign(z1[0]) * pi))
        if wp.abs(z1[1]) >= pi:
            x = wp.min(x, crossing(F, z0[1], 1, wp.sign(z1[1]) * pi))
        return x

    return dense_fraction


def _flip_funcs(model, scalar, clock):
    if model.n != 2:
        return _flip_funcs_n(model, scalar, clock)
    resolve = _flip_resolve(clock, 2)
    graze_flag = graze_flag_of(2)
    energy = model.energy
    vec = wp.types.vector(4, scalar)
    ovec = wp.types.vector(1, wp.float64)

    @wp.func
    def start(op: FlipParams, p: Any, y0: Any):
        z = vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]))
        # energy in float64 whatever the run's precision (library cos): the skip must be exact
        e0 = energy(wp.vector(wp.float64(z[0]), wp.float64(z[1]), y0[2], y0[3]), p)
        st = ACTIVE
        if e0 < op.e_flip:
            st = LOW_ENERGY
        return z, ovec(wp.float64(0.0)), st

    @wp.func(inline=True)
    def observe(op: FlipParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
        pi = scalar(wp.pi)
        up = wp.where(wp.abs(z1[0]) >= pi, 1, 0) | wp.where(wp.abs(z1[1]) >= pi, 1, 0)
        inside = wp.where(graze_flag(z0, z1, h) != 0, LOOK_INSIDE, ACTIVE)
        code = wp.where(up != 0, FLIPPED, wp.where(finite_flag(z1) != 0, inside, NONFINITE))
        return ov, code

    @wp.func
    def finish(op: FlipParams, ov: Any, z: Any):
        return ov, NO_FLIP

    return ObserverHooks.of(start, finish, observe=observe, resolve=resolve)


def _flip_funcs_n(model, scalar, clock):
    """The flip observer of a model of ``n`` angles: the first time any |θ_i| reaches π."""
    n, dim = model.n, model.dim
    resolve = _flip_resolve(clock, n)
    graze_flag = graze_flag_of(n)
    finite = finite_flag_of(dim)
    energy = model.energy
    vec = wp.types.vector(dim, scalar)
    vec64 = wp.types.vector(dim, wp.float64)
    ovec = wp.types.vector(1, wp.float64)

    @wp.func
    def start(op: FlipParams, p: Any, y0: Any):
        z = vec()
        y = vec64()
        for j in range(wp.static(dim)):
            z[j] = scalar(y0[j])
        for j in range(wp.static(n)):  # the angles as rounded to the run's precision
            y[j] = wp.float64(z[j])
            y[j + wp.static(n)] = y0[j + wp.static(n)]
        # energy in float64 whatever the run's precision: the skip must be exact
        st = ACTIVE
        if energy(y, p) < op.e_flip:
            st = LOW_ENERGY
        return z, ovec(wp.float64(0.0)), st

    @wp.func(inline=True)
    def observe(op: FlipParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
        pi = scalar(wp.pi)
        up = int(0)
        for i in range(wp.static(n)):
            up = up | wp.where(wp.abs(z1[i]) >= pi, 1, 0)
        inside = wp.where(graze_flag(z0, z1, h) != 0, LOOK_INSIDE, ACTIVE)
        code = wp.where(up != 0, FLIPPED, wp.where(finite(z1) != 0, inside, NONFINITE))
        return ov, code

    @wp.func
    def finish(op: FlipParams, ov: Any, z: Any):
        return ov, NO_FLIP

    return ObserverHooks.of(start, finish, observe=observe, resolve=resolve)


def make_flip_kernels(model, integrator, scalar, *, device="cpu", fast_math=False, trig="auto", layout="patch",
                      lanes=None, lane_rows=None, refill=True, cuda_registers=None):
    """The flip map's :class:`~dpwarp.kernels.driver.MapKernels` for ``device`` (``"cpu"``,
    ``"cuda"`` or a device name): ``start`` and ``advance`` of :func:`make_map_kernels`
    with the flip observer (``op``: :class:`FlipParams`).  Keywords: :class:`KernelOptions`."""
    opt = KernelOptions(trig, layout, lanes, lane_rows, bool(fast_math), refill, cuda_registers)
    return make_map_kernels(model, integrator, scalar, FLIP, device_kind(device), opt)
