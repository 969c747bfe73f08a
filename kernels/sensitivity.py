"""Sensitivity-map observers of the advance driver: FTLE (tangent or twin), predictability
horizon, energy drift, and the final state that the trust map compares.

One pixel = one start (θ1, θ2) of the tile grid (a plane through the angle space of a
system of n links: the state y = (θ, ω) has 2n components).  Angles in radians, times in the run's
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
``growth += ln‖v‖`` and ``v /= ‖v‖`` (Euclidean norm of (δθ, δω), 2n components in
integration units; Benettin et al. 1980), v(0) = δθ1; λ = growth / (n_total h).  Twin FTLE: at the
same steps ``growth += ln(‖yt − y‖ / dist)``, the twin is pulled back to ``delta0``
along ``yt − y`` and ``dist`` becomes the new actual (rounded) separation.  Horizon: the
first step where the (θ1, θ2) distance of twin and state (continuous angles, float64)
(all n angles for a system of n links) exceeds ``tol``; the time is interpolated linearly in the distance inside the step (with
an adaptive pair: the root of the distance along the pair's dense output).
Energy: after every step ``drift = max(drift, |E(y) − E(0)|)`` in float64.

Mirror symmetry.  ``f(−y) = −f(y)`` and IEEE arithmetic is sign-symmetric, so the
trajectory of the mirrored start is the bitwise negative of the original and its tangent
vector bitwise the same: FTLE, energy and trust maps are exactly symmetric under
(θ1, θ2) → (−θ1, −θ2).  A twin displaced by a fixed +δ0 in θ1 is not mirrored, so by
default the twin is displaced *outward* (:func:`twin_offset_sign`), which makes horizon
and twin-FTLE maps exactly symmetric too; ``TWIN_PLUS`` uses +δ0 everywhere.
"""

import functools
from typing import Any

import warp as wp

from .flip import finite_flag, finite_flag_of
from .models import PendulumParams
from .observer import Observer, ObserverHooks
from .pixel_state import halves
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


@wp.func(inline=True)
def join_halves(z: Any, a: Any, b: Any):
    return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])


class Parts:
    """The pieces of a state of ``dim`` components (two-link: dim 4) the observers use:
    ``as64(y)`` in float64, ``first(z)`` / ``second(z)`` / ``join(z, a, b)`` the halves of a
    twin or tangent state, ``distance(z)`` the twin's angle distance, ``finite(y)`` the
    finite flag of a state."""

    def __init__(self, dim: int):
        self.dim = dim
        if dim == 4:
            self.as64, self.first, self.second, self.join = as_float64, first_half, second_half, join_halves
            self.distance, self.finite = angle_distance, finite_flag
            return
        n = dim // 2
        self.first, self.second, self.join = halves(dim)
        self.finite = finite_flag_of(dim)

        @wp.func(inline=True)
        def as64(y: Any):
            out = wp.vector(length=wp.static(dim), dtype=wp.float64)
            for i in range(wp.static(dim)):
                out[i] = wp.float64(y[i])
            return out

        @wp.func(inline=True)
        def distance(z: Any):
            acc = wp.float64(0.0)
            for i in range(wp.static(n)):
                d = wp.float64(z[wp.static(dim) + i]) - wp.float64(z[i])
                acc = acc + d * d
            return wp.sqrt(acc)

        self.as64, self.distance = as64, distance


@functools.lru_cache(maxsize=None)
def parts_of(dim: int) -> Parts:
    return Parts(dim)


@wp.func
def finish_done(op: Any, ov: Any, z: Any):
    return ov, DONE


@wp.func
def renorm_period(op: SensitivityParams):
    return int(op.renorm)


def _funcs(start, **kw) -> ObserverHooks:
    """The hooks of a sensitivity observer: ``finish`` marks the pixel DONE unless given."""
    return ObserverHooks.of(start, kw.pop("finish", finish_done), **kw)


def _plain_start(scalar, nv, dim=4):
    vec = wp.types.vector(dim, scalar)
    ovec = wp.types.vector(nv, wp.float64)
    if dim == 4:
        @wp.func
        def start(op: Any, p: Any, y0: Any):
            return vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3])), ovec(), ACTIVE

        return start

    @wp.func
    def start_n(op: Any, p: Any, y0: Any):
        z = vec()
        for i in range(wp.static(dim)):
            z[i] = scalar(y0[i])
        return z, ovec(), ACTIVE

    return start_n


def _start_with(scalar, dim, head: int):
    """``@wp.func (y0) -> z``: the state ``y0`` (vector(dim) float64) in ``scalar``, twice
    (a twin) or followed by the unit vector δθ1 (a tangent) — ``head`` 0 or 1."""
    vec = wp.types.vector(2 * dim, scalar)

    @wp.func(inline=True)
    def start_state(y0: Any):
        z = vec()
        for i in range(wp.static(dim)):
            z[i] = scalar(y0[i])
            if wp.static(head == 0):
                z[wp.static(dim) + i] = scalar(y0[i])
        if wp.static(head == 1):
            z[wp.static(dim)] = scalar(1.0)
        return z

    return start_state


def _twin_start(scalar, nv, dim=4):
    vec8 = wp.types.vector(8, scalar)
    ovec = wp.types.vector(nv, wp.float64)
    P = parts_of(dim)
    as64, first, second = P.as64, P.first, P.second
    if dim == 4:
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

    both = _start_with(scalar, dim, 0)
    n = dim // 2

    @wp.func(inline=True)
    def offset_sign(y0: Any, mode: int):
        # the sign of the first nonzero start angle (θ1, then θ2, ...): the mirrored start
        # (all angles negated) gets the opposite sign, as twin_offset_sign gives two links
        sg = wp.float64(1.0)
        decided = int(0)
        if mode != TWIN_PLUS:
            for i in range(wp.static(n)):
                if decided == 0 and y0[i] != wp.float64(0.0):
                    sg = wp.where(y0[i] < wp.float64(0.0), wp.float64(-1.0), wp.float64(1.0))
                    decided = 1
        return sg

    @wp.func
    def start_n(op: SensitivityParams, p: Any, y0: Any):
        sg = offset_sign(y0, op.twin_mode)
        z = both(y0)
        z[wp.static(dim)] = scalar(y0[0] + sg * op.delta0)
        o = ovec()
        if wp.static(nv > 1):
            o[1] = wp.length(as64(second(z)) - as64(first(z)))
        return z, o, ACTIVE

    return start_n


def tangent_start(scalar, dim: int, nv: int):
    """``start`` of a tangent-system observer (FTLE, MEGNO) of a model with ``dim`` = 2n state
    components: the state and the unit tangent δ(0) = δθ1, ``nv`` values zero."""
    ovec = wp.types.vector(nv, wp.float64)
    if dim == 4:
        vec8 = wp.types.vector(8, scalar)

        @wp.func
        def start(op: SensitivityParams, p: Any, y0: Any):
            one = scalar(1.0)
            zero = scalar(0.0)
            z = vec8(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]), one, zero, zero, zero)
            return z, ovec(), ACTIVE

        return start
    start_state = _start_with(scalar, dim, 1)

    @wp.func
    def start_n(op: SensitivityParams, p: Any, y0: Any):
        return start_state(y0), ovec(), ACTIVE

    return start_n


def tangent_renormalise(scalar, dim: int):
    """``checkpoint`` of a tangent-system observer (FTLE, MEGNO): ``ov[0] += ln‖v‖`` (float64)
    and ``v /= ‖v‖``; ``NONFINITE`` where ‖v‖ or the state is not finite or ‖v‖ = 0."""
    P = parts_of(dim)
    first, second, join, finite = P.first, P.second, P.join, P.finite

    @wp.func
    def checkpoint(op: SensitivityParams, ov: Any, z: Any, index: wp.int64, last: bool):
        v = second(z)
        nv = wp.length(v)
        if not (wp.isfinite(nv) and nv > scalar(0.0) and finite(first(z)) != 0):
            return ov, z, NONFINITE
        o = ov
        o[0] = ov[0] + wp.log(wp.float64(nv))
        v = v * (scalar(1.0) / nv)
        return o, join(z, first(z), v), ACTIVE

    return checkpoint


class TangentFTLE(Observer):
    """Largest FTLE by the tangent equations; value 0 = accumulated ln‖v‖, v(0) = (1, 0, 0, 0)."""

    system = "tangent"
    nv = 1
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        return _funcs(start=tangent_start(scalar, model.dim, 1), period=renorm_period,
                      checkpoint=tangent_renormalise(scalar, model.dim))


class TwinFTLE(Observer):
    """Largest FTLE from a renormalised twin ``delta0`` away; values (ln-growth, twin distance)."""

    system = "twin"
    nv = 2
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        dim = model.dim
        P = parts_of(dim)
        first, second, join, finite, as64 = P.first, P.second, P.join, P.finite, P.as64
        vec = wp.types.vector(dim, scalar)

        @wp.func(inline=True)
        def to_scalar(y: Any):
            out = vec()
            for i in range(wp.static(dim)):
                out[i] = scalar(y[i])
            return out

        @wp.func
        def checkpoint(op: SensitivityParams, ov: Any, z: Any, index: wp.int64, last: bool):
            ya = first(z)
            dv = as64(second(z)) - as64(ya)
            nd = wp.length(dv)
            if not (wp.isfinite(nd) and nd > wp.float64(0.0) and finite(ya) != 0):
                return ov, z, NONFINITE
            o = ov
            o[0] = ov[0] + wp.log(nd / ov[1])
            yad = as64(ya)
            ybd = yad + dv * (op.delta0 / nd)
            zb = join(z, ya, to_scalar(ybd))
            d0 = wp.length(as64(second(zb)) - yad)
            o[1] = d0
            if d0 == wp.float64(0.0):
                return o, zb, NONFINITE
            return o, zb, ACTIVE

        return _funcs(start=_twin_start(scalar, 2, dim), period=renorm_period, checkpoint=checkpoint)


def _separation_fraction(clock, distance=angle_distance):
    """``@wp.func fraction(op, F, z0, z1) -> s`` (float64): where in the step ``z0 → z1`` the
    twin's (θ1, θ2) distance reaches ``op.tol``: linear in the distance for fixed steps; for
    adaptive ones the crossing of the distance along the pair's dense output ``F``
    (bisection to 2⁻⁴⁰ of the step: once per pixel, no derivative to go wrong)."""

    @wp.func
    def linear(op: SensitivityParams, F: Any, z0: Any, z1: Any):
        d_prev = distance(z0)
        return (op.tol - d_prev) / (distance(z1) - d_prev)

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
            if distance(z0 + v) < op.tol:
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
        P = parts_of(model.dim)
        first, second, finite, distance = P.first, P.second, P.finite, P.distance

        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            d = distance(z1)
            fin = wp.where(d * wp.float64(0.0) == wp.float64(0.0), 1, 0) & finite(first(z1)) & finite(second(z1))
            code = wp.where(fin == 0, NONFINITE, wp.where(d > op.tol, SEPARATED, ACTIVE))
            return ov, code

        time_at = clock.time_at
        fraction = _separation_fraction(clock, distance)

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

        return _funcs(start=_twin_start(scalar, 1, model.dim), observe=observe, resolve=resolve, finish=finish)


class EnergyDrift(Observer):
    """Largest energy error: values (E(0), max |E − E(0)|), E in float64 after every step
    (``op.params``: the model's parameters; see :func:`energy_observer`)."""

    system = "plain"
    nv = 2
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        energy = model.coefficient_energy(trig)
        coefficient_vector = model.coefficient_vector
        ovec = wp.types.vector(2, wp.float64)
        as64 = parts_of(model.dim).as64
        plain = _plain_start(scalar, 2, model.dim)

        @wp.func
        def start(op: Any, p: Any, y0: Any):
            z, o, st = plain(op, p, y0)
            e0 = energy(as64(z), coefficient_vector(p, wp.float64(0.0)))
            return z, ovec(e0, wp.float64(0.0)), ACTIVE

        @wp.func(inline=True)
        def observe(op: Any, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            e = energy(as64(z1), coefficient_vector(op.params, wp.float64(0.0)))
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
        finite = parts_of(model.dim).finite

        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            return ov, wp.where(finite(z1) != 0, ACTIVE, NONFINITE)

        return _funcs(start=_plain_start(scalar, 1, model.dim), observe=observe)


FTLE = TangentFTLE("ftle")
TWIN_FTLE = TwinFTLE("twin_ftle")
HORIZON = Horizon("horizon")
ENERGY = EnergyDrift("energy")
FINAL = FinalState("final")


@functools.lru_cache(maxsize=None)
def energy_observer(model) -> Observer:
    """The energy-drift observer of ``model``: :data:`ENERGY` for the two-link models, else an
    :class:`EnergyDrift` whose parameter struct carries the generated model's own ``Params``
    (its float64 energy needs the float64 parameters, not the state's coefficient vector)."""
    if model.Params is PendulumParams:
        return ENERGY
    fields = {"renorm": wp.int32, "delta0": wp.float64, "tol": wp.float64, "twin_mode": wp.int32,
              "params": model.Params}
    name = f"SensitivityParams_{model.name.replace('-', '_')}"
    Params = wp.struct(type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": name}))
    cls = type(f"EnergyDrift_{model.name.replace('-', '_')}", (EnergyDrift,), {"Params": Params})
    return cls(f"energy_{model.name}")
