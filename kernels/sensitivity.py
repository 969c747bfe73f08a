"""Sensitivity-map observers of the advance driver: FTLE (tangent or twin), predictability
horizon, energy drift, and the final state that the trust map compares.

One pixel = one start (θ1, θ2) of the tile grid.  Angles in radians, times in the run's
time unit, energies in the model's energy unit (:mod:`~dpwarp.kernels.models`).  The
per-pixel values are float64 whatever the state's precision; periodic work
(renormalisation) is keyed to the global accepted-step index, so results never depend on
how the run is cut into launches.  (The trust map is two runs of the flip or final-state
observer, compared on the host: :mod:`dpwarp.map_jobs`.)

=============  ========  ==========================================  =====================
observer       system    values (float64)                            statuses
=============  ========  ==========================================  =====================
``FTLE``       tangent   ln-growth of ‖v‖                            DONE, NONFINITE
``TWIN_FTLE``  twin      ln-growth, actual twin distance             DONE, NONFINITE
``HORIZON``    twin      separation time                             SEPARATED, NOT_SEP…
``ENERGY``     plain     E(0), max |E − E(0)|                        DONE, NONFINITE
``FINAL``      plain     (unused)                                    DONE, NONFINITE
=============  ========  ==========================================  =====================

FTLE: after every global step that is a multiple of ``renorm``, and after the last,
``growth += ln‖v‖`` and ``v /= ‖v‖`` (Euclidean norm of (δθ1, δθ2, δω1, δω2) in
integration units; Benettin et al. 1980); λ = growth / (n_total h).  Twin FTLE: at the
same steps ``growth += ln(‖yt − y‖ / dist)``, the twin is pulled back to ``delta0``
along ``yt − y`` and ``dist`` becomes the new actual (rounded) separation.  Horizon: the
first step where the (θ1, θ2) distance of twin and state (continuous angles, float64)
exceeds ``tol``; the time is interpolated linearly in the distance inside the step (with
an adaptive pair: the root of the distance along the pair's dense output).
Energy: after every step ``drift = max(drift, |E(y) − E(0)|)`` in float64.

Mirror symmetry.  ``f(−y) = −f(y)`` and IEEE arithmetic is sign-symmetric, so the
trajectory of the mirrored start is the bitwise negative of the original and its tangent
vector bitwise the same: FTLE, energy and trust maps are exactly symmetric under
(θ1, θ2) → (−θ1, −θ2).  A twin displaced by a fixed +δ0 in θ1 is not mirrored, so by
default the twin is displaced *outward* (:func:`twin_offset_sign`), which makes horizon
and twin-FTLE maps exactly symmetric too; ``TWIN_PLUS`` uses +δ0 everywhere.
"""

from typing import Any

import warp as wp

from .observer import Observer, ObserverHooks
from .flip import finite_flag
from .models import PendulumParams, coefficient_energy
from .status import ACTIVE, DONE, NONFINITE, NOT_SEPARATED, SEPARATED

TWIN_OUTWARD = 0  #: twin displaced away from θ1 = 0 (exactly mirror-symmetric maps)
TWIN_PLUS = 1  #: twin displaced by +δ0 in θ1 everywhere


@wp.struct
class SensitivityParams:
    """Parameters of the sensitivity observers: ``renorm`` FTLE period (steps ≥ 1), ``delta0``
    twin offset (rad), ``tol`` horizon tolerance (rad), ``twin_mode`` (``TWIN_OUTWARD`` /
    ``TWIN_PLUS``), ``params`` the model's constants (the energy map's float64 energy)."""

    renorm: wp.int32
    delta0: wp.float64
    tol: wp.float64
    twin_mode: wp.int32
    params: PendulumParams


@wp.func
def twin_offset_sign(th1: wp.float64, th2: wp.float64, mode: int):
    """Sign (±1.0, float64) of the twin's θ1 offset for a start (θ1, θ2); see the module docstring."""
    one = wp.float64(1.0)
    if mode == TWIN_PLUS:
        return one
    if th1 > wp.float64(0.0):
        return one
    if th1 < wp.float64(0.0):
        return -one
    if th2 < wp.float64(0.0):
        return -one
    return one


@wp.func(inline=True)
def as_float64(y: Any):
    return wp.vector(wp.float64(y[0]), wp.float64(y[1]), wp.float64(y[2]), wp.float64(y[3]))


@wp.func(inline=True)
def first_half(z: Any):
    return wp.vector(z[0], z[1], z[2], z[3])


@wp.func(inline=True)
def second_half(z: Any):
    return wp.vector(z[4], z[5], z[6], z[7])


@wp.func(inline=True)
def angle_distance(z: Any):
    """Distance of the (θ1, θ2) parts of the twin and the state of ``z`` (continuous angles, float64 rad)."""
    d1 = wp.float64(z[4]) - wp.float64(z[0])
    d2 = wp.float64(z[5]) - wp.float64(z[1])
    return wp.sqrt(d1 * d1 + d2 * d2)


@wp.func
def finish_done(op: SensitivityParams, ov: Any, z: Any):
    return ov, DONE


@wp.func
def renorm_period(op: SensitivityParams):
    return int(op.renorm)


def _funcs(start, **kw) -> ObserverHooks:
    """The hooks of a sensitivity observer: ``finish`` marks the pixel DONE unless given."""
    return ObserverHooks.of(start, kw.pop("finish", finish_done), **kw)


def _plain_start(scalar, nv):
    vec = wp.types.vector(4, scalar)
    ovec = wp.types.vector(nv, wp.float64)

    @wp.func
    def start(op: SensitivityParams, p: Any, y0: Any):
        return vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3])), ovec(), ACTIVE

    return start


def _twin_start(scalar, nv):
    vec8 = wp.types.vector(8, scalar)
    ovec = wp.types.vector(nv, wp.float64)

    @wp.func
    def start(op: SensitivityParams, p: Any, y0: Any):
        sg = twin_offset_sign(y0[0], y0[1], op.twin_mode)
        z = vec8(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]),
                 scalar(y0[0] + sg * op.delta0), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]))
        o = ovec()
        if wp.static(nv > 1):
            o[1] = wp.length(as_float64(second_half(z)) - as_float64(first_half(z)))
        return z, o, ACTIVE

    return start


class TangentFTLE(Observer):
    """Largest FTLE by the tangent equations; value 0 = accumulated ln‖v‖, v(0) = (1, 0, 0, 0)."""

    system = "tangent"
    nv = 1
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        vec8 = wp.types.vector(8, scalar)
        ovec = wp.types.vector(1, wp.float64)

        @wp.func
        def start(op: SensitivityParams, p: Any, y0: Any):
            one = scalar(1.0)
            zero = scalar(0.0)
            z = vec8(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]), one, zero, zero, zero)
            return z, ovec(), ACTIVE

        @wp.func
        def checkpoint(op: SensitivityParams, ov: Any, z: Any, index: wp.int64, last: bool):
            v = second_half(z)
            nv = wp.length(v)
            if not (wp.isfinite(nv) and nv > scalar(0.0) and finite_flag(z) != 0):
                return ov, z, NONFINITE
            o = ov
            o[0] = ov[0] + wp.log(wp.float64(nv))
            v = v * (scalar(1.0) / nv)
            return o, vec8(z[0], z[1], z[2], z[3], v[0], v[1], v[2], v[3]), ACTIVE

        return _funcs(start=start, period=renorm_period, checkpoint=checkpoint)


class TwinFTLE(Observer):
    """Largest FTLE from a renormalised twin ``delta0`` away; values (ln-growth, twin distance)."""

    system = "twin"
    nv = 2
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        vec8 = wp.types.vector(8, scalar)

        @wp.func
        def checkpoint(op: SensitivityParams, ov: Any, z: Any, index: wp.int64, last: bool):
            ya = first_half(z)
            dv = as_float64(second_half(z)) - as_float64(ya)
            nd = wp.length(dv)
            if not (wp.isfinite(nd) and nd > wp.float64(0.0) and finite_flag(ya) != 0):
                return ov, z, NONFINITE
            o = ov
            o[0] = ov[0] + wp.log(nd / ov[1])
            yad = as_float64(ya)
            ybd = yad + dv * (op.delta0 / nd)
            zb = vec8(z[0], z[1], z[2], z[3], scalar(ybd[0]), scalar(ybd[1]), scalar(ybd[2]), scalar(ybd[3]))
            d0 = wp.length(as_float64(second_half(zb)) - yad)
            o[1] = d0
            if d0 == wp.float64(0.0):
                return o, zb, NONFINITE
            return o, zb, ACTIVE

        return _funcs(start=_twin_start(scalar, 2), period=renorm_period, checkpoint=checkpoint)


def _separation_fraction(clock):
    """``@wp.func fraction(op, F, z0, z1) -> s`` (float64): where in the step ``z0 → z1`` the
    twin's (θ1, θ2) distance reaches ``op.tol``: linear in the distance for fixed steps; for
    adaptive ones the crossing of the distance along the pair's dense output ``F``
    (bisection to 2⁻⁴⁰ of the step: once per pixel, no derivative to go wrong)."""

    @wp.func
    def linear(op: SensitivityParams, F: Any, z0: Any, z1: Any):
        d_prev = angle_distance(z0)
        return (op.tol - d_prev) / (angle_distance(z1) - d_prev)

    if not clock.adaptive:
        return linear
    dense_eval = clock.dense_eval

    @wp.func
    def dense_root(op: SensitivityParams, F: Any, z0: Any, z1: Any):
        lo = wp.float64(0.0)
        hi = wp.float64(1.0)
        for _ in range(40):
            x = wp.float64(0.5) * (lo + hi)
            v, _dv = dense_eval(F, type(z0[0])(x))
            if angle_distance(z0 + v) < op.tol:
                lo = x
            else:
                hi = x
        return wp.float64(0.5) * (lo + hi)

    return dense_root


class Horizon(Observer):
    """Predictability horizon: the first time the twin is more than ``tol`` away in (θ1, θ2)."""

    system = "twin"
    nv = 1
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            d = angle_distance(z1)
            fin = wp.where(d * wp.float64(0.0) == wp.float64(0.0), 1, 0) & finite_flag(first_half(z1)) & finite_flag(second_half(z1))
            code = wp.where(fin == 0, NONFINITE, wp.where(d > op.tol, SEPARATED, ACTIVE))
            return ov, code

        time_at = clock.time_at
        fraction = _separation_fraction(clock)

        @wp.func
        def resolve(op: SensitivityParams, ov: Any, z0: Any, z1: Any, F: Any, index: wp.int64, t0: wp.float64,
                    h: Any, code: int):
            o = ov
            if code == SEPARATED:
                o[0] = time_at(index, t0, h, fraction(op, F, z0, z1))
            return o, code

        @wp.func
        def finish(op: SensitivityParams, ov: Any, z: Any):
            return ov, NOT_SEPARATED

        return _funcs(start=_twin_start(scalar, 1), observe=observe, resolve=resolve, finish=finish)


class EnergyDrift(Observer):
    """Largest energy error: values (E(0), max |E − E(0)|), E in float64 after every step."""

    system = "plain"
    nv = 2
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        energy = coefficient_energy(trig)
        coefficient_vector = model.coefficient_vector
        vec = wp.types.vector(4, scalar)
        ovec = wp.types.vector(2, wp.float64)

        @wp.func
        def start(op: SensitivityParams, p: Any, y0: Any):
            z = vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]))
            e0 = energy(as_float64(z), coefficient_vector(p, wp.float64(0.0)))
            return z, ovec(e0, wp.float64(0.0)), ACTIVE

        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            e = energy(as_float64(z1), coefficient_vector(op.params, wp.float64(0.0)))
            fin = e * wp.float64(0.0) == wp.float64(0.0)
            o = ov
            o[1] = wp.where(fin, wp.max(ov[1], wp.abs(e - ov[0])), ov[1])
            return o, wp.where(fin, ACTIVE, NONFINITE)

        return _funcs(start=start, observe=observe)


class FinalState(Observer):
    """Runs to t_max and keeps the state (the trust map's state comparison); NONFINITE on NaN/inf."""

    system = "plain"
    nv = 1
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            return ov, wp.where(finite_flag(z1) != 0, ACTIVE, NONFINITE)

        return _funcs(start=_plain_start(scalar, 1), observe=observe)


FTLE = TangentFTLE("ftle")
TWIN_FTLE = TwinFTLE("twin_ftle")
HORIZON = Horizon("horizon")
ENERGY = EnergyDrift("energy")
FINAL = FinalState("final")
