"""Poincaré sections: an observer of the one advance driver (:mod:`~dpwarp.kernels.driver`)
that finds each orbit's crossings of the section θ1 = 0 (mod 2π) with ω1 > 0 inside the step
and adds them to a device histogram over the section's plane (θ2, p2).

Two-link models only (:mod:`~dpwarp.kernels.models`: ``M = [[a, c cos Δ], [c cos Δ, b]]``,
``V = −d cos θ1 − e cos θ2``).  The canonical momentum of the second arm is
``p2 = ∂L/∂ω2 = c cos(θ1 − θ2) ω1 + b ω2`` (mass·length² per time unit, the units of the
coefficients ``a..e`` per time unit; see :mod:`dpwarp.section`).

**A crossing** is θ1, a continuous angle (radians), passing upward through a multiple of 2π
inside an accepted step ``z0 → z1``: ``⌊θ1(z1)/2π⌋ > ⌊θ1(z0)/2π⌋``.  ``observe`` flags it
(branch-free, :data:`~dpwarp.kernels.status.LOOK_INSIDE`); ``resolve`` finds the fraction
``s`` of the step where θ1 reaches the level ``2πk = 2π⌊θ1(z1)/2π⌋`` and the state there:

* fixed steps: the cubic Hermite interpolant of the whole state through both step ends,
  ``y(s) = h00 y0 + h10 h f(y0) + h01 y1 + h11 h f(y1)`` with the model's own right-hand side
  ``f`` (for θ1 it is the flip map's Hermite cubic, :func:`~dpwarp.kernels.flip.hermite_crossing`
  finds its root); O(h⁴) in the state;
* an adaptive pair: its own dense output (order 4 / 7), as the flip map does.

The crossing's ``(θ2, p2)`` (θ2 wrapped into [−π, π)) goes into ``op.hist[class, row, col]``
(``wp.atomic_add``; ``class`` = the orbit's indicator class, ``ov[0]``), and where
``op.keep`` is 1 the record ``(t, θ2, p2, E)`` (time units, rad, momentum units, energy of the
interpolated state in float64) into ``op.out[slot, j]`` (``slot`` = ``ov[1]``, ``j`` the
orbit's crossing number ``ov[2]``).  After ``op.n_cross`` crossings the orbit stops with
status ``DONE``; an orbit that reaches t_max first ends ``DONE`` too (``ov[2]`` says how many
it made).  A downward passage (ω1 < 0) is not a crossing; the start itself is not counted.

**Grazes.**  θ1 may pass a level and fall back within one step (or dip below it and come
back up), so that both step ends lie on one side: where θ1's velocity changes sign in the step
and an end plus the Hermite cubic's overshoot bound (the flip map's
:data:`~dpwarp.kernels.flip.GRAZE_MARGIN`) reaches a level, ``observe`` says ``LOOK_INSIDE``
and ``resolve`` finds the upward passage on the Hermite cubic of θ1
(:func:`graze_fraction`; an adaptive pair then takes the state there from its dense output), or
nothing, and the orbit goes on.
"""

from typing import Any

import warp as wp

from .embedded import make_dense_crossing
from .flip import GRAZE_MARGIN, finite_flag, hermite_crossing, hermite_graze
from .observer import Observer, ObserverHooks
from .status import ACTIVE, DONE, LOOK_INSIDE, NONFINITE

TWO_PI = 6.283185307179586

#: values per orbit (float64): class (0 regular, 1 chaotic: the histogram plane it adds to),
#: slot (row of ``op.out``), crossings so far
SECTION_VALUES = 3


@wp.struct
class SectionParams:
    """Parameters of the section observer.

    ``k``: the model's coefficients (a, b, c, d, e), float64, integration units; ``n_cross``
    int32 ≥ 1: crossings per orbit before it stops; the histogram's window: ``th2_lo``,
    ``th2_hi`` (rad) and ``p2_lo``, ``p2_hi`` (momentum units), ``res`` pixels a side
    (column j: θ2 increasing left to right; row i: p2 decreasing top to bottom);
    ``hist`` int32 (classes, res, res) counts; ``keep`` int32: 1 to write each crossing to
    ``out`` (slots, n_cross) of vector(4, float64) (t, θ2, p2, E), 0 to leave ``out`` alone
    (it may then be (1, 1))."""

    k: wp.types.vector(5, wp.float64)
    n_cross: wp.int32
    th2_lo: wp.float64
    th2_hi: wp.float64
    p2_lo: wp.float64
    p2_hi: wp.float64
    res: wp.int32
    hist: wp.array3d(dtype=wp.int32)
    keep: wp.int32
    out: wp.array2d(dtype=wp.vec4d)


@wp.func
def wrap_angle(x: wp.float64):
    """``x`` (rad) wrapped into [−π, π)."""
    two_pi = wp.float64(TWO_PI)
    return x - two_pi * wp.floor((x + wp.float64(0.5) * two_pi) / two_pi)


@wp.func
def section_momentum(y: Any, k: Any):
    """``p2 = c cos(θ1 − θ2) ω1 + b ω2`` of the state ``y`` (θ1, θ2, ω1, ω2), coefficients ``k``."""
    return k[2] * wp.cos(y[0] - y[1]) * y[2] + k[1] * y[3]


@wp.func
def hermite_state(y0: Any, f0: Any, y1: Any, f1: Any, h: Any, s: Any):
    """The cubic Hermite interpolant at fraction ``s`` of a step of length ``h`` through the
    states ``y0``, ``y1`` with derivatives ``f0``, ``f1`` (time units)."""
    one = type(s)(1.0)
    two = type(s)(2.0)
    three = type(s)(3.0)
    s2 = s * s
    s3 = s2 * s
    h00 = two * s3 - three * s2 + one
    h10 = s3 - two * s2 + s
    h01 = three * s2 - two * s3
    h11 = s3 - s2
    return h00 * y0 + (h10 * h) * f0 + h01 * y1 + (h11 * h) * f1


@wp.func
def graze_fraction(z0: Any, z1: Any, h: Any, level: Any):
    """Fraction s ∈ [0, 1] of the step ``z0 → z1`` (length ``h``) where θ1 passes ``level``
    upward at a turning point inside the step, or 2 for none.  Both ends lie on one side of
    the level and θ1's velocity changes sign: below it with ω1 going from + to − (up through
    the level and back: the crossing before the top), or above it with ω1 going from − to +
    (down through it and back up: the crossing after the bottom).  The flip map's
    :func:`~dpwarp.kernels.flip.hermite_graze` on the step's Hermite cubic of θ1, shifted so
    that the level is +π (or −π, with the step reversed in time for the crossing after the
    bottom)."""
    pi = type(h)(wp.pi)
    one = type(h)(1.0)
    s = type(h)(2.0)
    if z0[2] > type(h)(0.0):
        shift = pi - level
        s = hermite_graze(z0[0] + shift, z1[0] + shift, h * z0[2], h * z1[2])
    else:
        shift = -pi - level
        u = hermite_graze(z1[0] + shift, z0[0] + shift, -h * z1[2], -h * z0[2])
        if u <= one:
            s = one - u
    return s


class SectionObserver(Observer):
    """Crossings of θ1 = 0 (mod 2π), ω1 > 0, into a histogram of (θ2, p2) per orbit class."""

    system = "plain"
    nv = SECTION_VALUES
    Params = SectionParams

    def build(self, model, scalar, trig, clock):
        if model.n != 2:
            raise ValueError(f"Poincaré sections are built for two-link models, not {model.name} (n = {model.n})")
        vec = wp.types.vector(4, scalar)
        vec5 = wp.types.vector(5, scalar)
        ovec = wp.types.vector(SECTION_VALUES, wp.float64)
        rhs = model.coefficient_rhs(trig)
        energy = model.coefficient_energy("native")
        time_at = clock.time_at
        adaptive = clock.adaptive
        dense_eval = clock.dense_eval
        crossing = make_dense_crossing(dense_eval) if adaptive else None

        @wp.func
        def start(op: SectionParams, p: Any, y0: Any):
            # a seed is given as its state (the section's host writes the tile's states)
            return vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3])), ovec(), ACTIVE

        @wp.func(inline=True)
        def observe(op: SectionParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            inv = scalar(1.0 / TWO_PI)
            two_pi = scalar(TWO_PI)
            zero = scalar(0.0)
            f0 = wp.floor(z0[0] * inv)
            f1 = wp.floor(z1[0] * inv)
            up = wp.where(f1 > f0, 1, 0)
            # a turning point of θ1 inside the step near a level (a graze: see :func:`graze_fraction`)
            w0 = z0[2]
            w1 = z1[2]
            reach = scalar(GRAZE_MARGIN) * h * (wp.abs(w0) + wp.abs(w1))
            near_top = wp.where(w0 > zero, 1, 0) & wp.where(w1 < zero, 1, 0) & wp.where(
                wp.max(z0[0], z1[0]) + reach >= (f1 + scalar(1.0)) * two_pi, 1, 0)
            near_bottom = wp.where(w0 < zero, 1, 0) & wp.where(w1 > zero, 1, 0) & wp.where(
                wp.min(z0[0], z1[0]) - reach < f1 * two_pi, 1, 0)
            look = up | (wp.where(f1 == f0, 1, 0) & (near_top | near_bottom))
            code = wp.where(finite_flag(z1) != 0, wp.where(look != 0, LOOK_INSIDE, ACTIVE), NONFINITE)
            return ov, code

        @wp.func
        def locate(op: SectionParams, z0: Any, z1: Any, F: Any, h: Any):
            # (s, level, state at s) of the step's upward crossing of a level 2πk by θ1; s > 1: none
            two_pi = scalar(TWO_PI)
            inv = scalar(1.0 / TWO_PI)
            f0 = wp.floor(z0[0] * inv)
            f1 = wp.floor(z1[0] * inv)
            s = type(h)(2.0)
            level = f1 * two_pi
            if f1 > f0:  # the ends straddle the level
                if wp.static(adaptive):
                    s = crossing(F, z0[0], 0, level)
                else:
                    s = hermite_crossing(z0[0], z1[0], h * z0[2], h * z1[2], level)
            else:
                if z0[2] > scalar(0.0):  # up through the next level and back: the crossing before the top
                    level = (f1 + scalar(1.0)) * two_pi
                s = graze_fraction(z0, z1, h, level)
            y = z0
            if s <= type(h)(1.0):
                if wp.static(adaptive):
                    v, _dv = dense_eval(F, s)
                    y = z0 + v
                else:
                    kv = vec5(scalar(op.k[0]), scalar(op.k[1]), scalar(op.k[2]), scalar(op.k[3]), scalar(op.k[4]))
                    y = hermite_state(z0, rhs(z0, kv), z1, rhs(z1, kv), h, s)
            return s, level, y

        @wp.func
        def resolve(op: SectionParams, ov: Any, z0: Any, z1: Any, F: Any, index: wp.int64, t0: wp.float64, h: Any,
                    code: int):
            if code != LOOK_INSIDE:
                return ov, code
            s, level, y = locate(op, z0, z1, F, h)
            if s > type(h)(1.0):  # a turning point near a level that stayed short of it
                return ov, ACTIVE
            y64 = wp.vector(wp.float64(level), wp.float64(y[1]), wp.float64(y[2]), wp.float64(y[3]))
            th2 = wrap_angle(y64[1])
            p2 = section_momentum(y64, op.k)
            col = int(wp.floor((th2 - op.th2_lo) / (op.th2_hi - op.th2_lo) * wp.float64(op.res)))
            row = int(wp.floor((op.p2_hi - p2) / (op.p2_hi - op.p2_lo) * wp.float64(op.res)))
            if col >= 0 and col < op.res and row >= 0 and row < op.res:
                wp.atomic_add(op.hist, int(ov[0]), row, col, 1)
            o = ov
            j = int(ov[2])
            if op.keep != 0:
                op.out[int(ov[1]), j] = wp.vec4d(time_at(index, t0, h, s), th2, p2, energy(y64, op.k))
            o[2] = ov[2] + wp.float64(1.0)
            if j + 1 >= op.n_cross:
                return o, DONE
            return o, ACTIVE

        @wp.func
        def finish(op: SectionParams, ov: Any, z: Any):
            return ov, DONE

        return ObserverHooks.of(start, finish, observe=observe, resolve=resolve)


SECTION = SectionObserver("section")
