"""Sensitivity-map kernels: finite-time Lyapunov exponents, predictability horizon,
energy drift and numerical trust, one pixel = one start (θ1, θ2) of the tile grid.

Every map has a ``*_start`` kernel (fills a tile's initial states) and an
``*_advance`` kernel (advances every still-active pixel by up to ``n_steps`` steps
from global step ``step0``; the host calls it repeatedly, the state stays on the
device).  Results never depend on how the run is cut into launches: periodic
work (renormalisation) is keyed to the *global* step index.  ``active[0]`` is
incremented once per pixel still active at the end of a launch.

Angles in radians, times in the run's time unit (√(l1/g) "natural" or seconds),
energies in the model's energy unit (see :mod:`dpwarp.kernels.models`).  Each
kernel factory is cached on ``(model, integrator, scalar …)``; one source serves
float32 and float64.  Accumulators (log growth, times, energies) are float64
whatever the state's precision.

Status codes: the maps use ``ACTIVE``, ``LOW_ENERGY`` and ``NONFINITE`` of
:class:`~dpwarp.kernels.status.Status` and the codes of :class:`MapStatus`
(numbered after them, so one int32 status array can hold any map's codes).

Mirror symmetry.  ``f(−y) = −f(y)`` and IEEE arithmetic is sign-symmetric, so the
trajectory of the mirrored start (−θ1, −θ2) is the bitwise negative of the
original and its tangent vector is bitwise the same: FTLE, energy-drift and trust
maps are exactly symmetric under (θ1, θ2) → (−θ1, −θ2).  A twin displaced by a
fixed +δ0 in θ1 is not mirrored (the mirror of θ + δ0 e1 is −θ − δ0 e1), so by
default the twin is displaced *outward* — by ``+δ0`` where θ1 > 0, ``−δ0`` where
θ1 < 0 (on θ1 = 0, the sign of θ2; at the origin, +) — which makes horizon and
twin-FTLE maps exactly symmetric too.  ``twin_mode = TWIN_PLUS`` uses +δ0
everywhere (then the map is symmetric only to the accuracy of the measurement).
"""


import enum
import functools
from typing import Any

import warp as wp

from .flip import hermite_crossing
from .grid import TileGrid, initial_state
from .models import PendulumParams
from .status import ACTIVE, LOW_ENERGY, NONFINITE
from .tangent import build_tangent_step


class MapStatus(enum.IntEnum):
    """Status codes of the sensitivity maps (continuing :class:`~dpwarp.kernels.status.Status`)."""

    DONE = 5  #: integrated to t_max; the value is valid (ftle, energy)
    SEPARATED = 6  #: horizon: the twin separated by more than tol; the value is that time
    NOT_SEPARATED = 7  #: horizon: still within tol at t_max; value NaN
    TRUSTED = 8  #: trust: both runs agree within tol; the value is their difference
    TRUSTED_NO_FLIP = 9  #: trust (flip): neither run flipped within t_max; value NaN
    UNTRUSTED = 10  #: trust: both runs ended (flipped / reached t_max) but differ by more than tol
    UNTRUSTED_ONE_FLIP = 11  #: trust (flip): one run flipped, the other not within tol of it or of t_max


DONE = wp.constant(int(MapStatus.DONE))
SEPARATED = wp.constant(int(MapStatus.SEPARATED))
NOT_SEPARATED = wp.constant(int(MapStatus.NOT_SEPARATED))
TRUSTED = wp.constant(int(MapStatus.TRUSTED))
TRUSTED_NO_FLIP = wp.constant(int(MapStatus.TRUSTED_NO_FLIP))
UNTRUSTED = wp.constant(int(MapStatus.UNTRUSTED))
UNTRUSTED_ONE_FLIP = wp.constant(int(MapStatus.UNTRUSTED_ONE_FLIP))

TWIN_OUTWARD = 0  #: twin displaced away from θ1 = 0 (exactly mirror-symmetric maps)
TWIN_PLUS = 1  #: twin displaced by +δ0 in θ1 everywhere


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


@wp.func
def all_finite(y: Any):
    return wp.isfinite(y[0]) and wp.isfinite(y[1]) and wp.isfinite(y[2]) and wp.isfinite(y[3])


@wp.func
def angle_distance(ya: Any, yb: Any):
    """Euclidean distance of the (θ1, θ2) parts of two states, continuous angles (float64, rad)."""
    d1 = wp.float64(ya[0]) - wp.float64(yb[0])
    d2 = wp.float64(ya[1]) - wp.float64(yb[1])
    return wp.sqrt(d1 * d1 + d2 * d2)


@wp.func
def wrap_angle(x: wp.float64):
    """``x`` reduced to [−π, π] (float64); odd in x, so mirror symmetry is kept."""
    two_pi = wp.float64(2.0 * 3.14159265358979323846)
    return x - two_pi * wp.round(x / two_pi)


@wp.func
def torus_distance(ya: Any, yb: Any):
    """Distance of the (θ1, θ2) parts on the torus (each difference wrapped to [−π, π]), float64 rad."""
    d1 = wrap_angle(wp.float64(ya[0]) - wp.float64(yb[0]))
    d2 = wrap_angle(wp.float64(ya[1]) - wp.float64(yb[1]))
    return wp.sqrt(d1 * d1 + d2 * d2)


@wp.func
def as_float64(y: Any):
    return wp.vector(wp.float64(y[0]), wp.float64(y[1]), wp.float64(y[2]), wp.float64(y[3]))


# ------------------------------------------------------------------------------------------
# FTLE, tangent (variational) method


@functools.lru_cache(maxsize=None)
def make_ftle_kernels(model, integrator, scalar):
    """Largest finite-time Lyapunov exponent by the tangent equations (Benettin et al. 1980).

    ``ftle_start(grid, y, v, growth, status, steps)``: ``y`` state and ``v`` tangent
    vector (rows, cols) of vector(4, scalar); ``v = (1, 0, 0, 0)`` (a θ1 perturbation);
    ``growth`` float64 accumulated ``ln‖v‖``; ``status`` int32; ``steps`` int32.

    ``ftle_advance(params, h, step0, n_steps, n_total, renorm, y, v, growth, status, steps, active)``:
    state and tangent advance together with the integrator's tableau (the exact
    derivative of the numerical flow, :mod:`dpwarp.kernels.tangent`); after every
    global step that is a multiple of ``renorm`` (int64 ≥ 1), and after the last,
    ``growth += ln‖v‖`` and ``v /= ‖v‖`` (Euclidean norm of (δθ1, δθ2, δω1, δω2) in
    integration units).  At step ``n_total`` the status becomes ``DONE`` and
    λ = growth / (n_total h) is the exponent in 1/(time unit).  A NaN/inf state or
    tangent, or a vanishing tangent, gives ``NONFINITE``.
    """
    vec = wp.types.vector(4, scalar)
    tstep = build_tangent_step(model, integrator)

    @wp.kernel(enable_backward=False, module="unique")
    def ftle_start(
        grid: TileGrid,
        y: wp.array2d(dtype=vec),
        v: wp.array2d(dtype=vec),
        growth: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        y[r, c] = initial_state(grid, r, c, scalar(0.0))
        v[r, c] = vec(scalar(1.0), scalar(0.0), scalar(0.0), scalar(0.0))
        growth[r, c] = wp.float64(0.0)
        status[r, c] = ACTIVE
        steps[r, c] = 0

    @wp.kernel(enable_backward=False, module="unique")
    def ftle_advance(
        params: PendulumParams,
        h: scalar,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        renorm: wp.int64,
        y: wp.array2d(dtype=vec),
        v: wp.array2d(dtype=vec),
        growth: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        yc = y[r, c]
        vc = v[r, c]
        lg = growth[r, c]
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        rem = renorm - step0 % renorm  # steps to the next multiple of renorm (no division in the loop)
        while k < n:
            yn, vn = tstep(yc, vc, h, params)
            k += 1
            rem -= wp.int64(1)
            if rem == wp.int64(0) or step0 + wp.int64(k) == n_total:
                if rem == wp.int64(0):
                    rem = renorm
                nv = wp.length(vn)
                if not (wp.isfinite(nv) and nv > scalar(0.0) and all_finite(yn)):
                    st = NONFINITE
                    yc = yn
                    vc = vn
                    break
                lg += wp.log(wp.float64(nv))
                vn = vn * (scalar(1.0) / nv)
            yc = yn
            vc = vn
        y[r, c] = yc
        v[r, c] = vc
        growth[r, c] = lg
        steps[r, c] = steps[r, c] + k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = DONE
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return ftle_start, ftle_advance


# ------------------------------------------------------------------------------------------
# twin trajectories: FTLE cross-check and predictability horizon


@functools.lru_cache(maxsize=None)
def make_twin_start(scalar):
    """``twin_start(grid, delta0, twin_mode, y, yt, dist, status, steps)``.

    ``y`` is the pixel's start, ``yt`` its twin, displaced by ``±delta0`` (rad) in θ1
    (sign from :func:`twin_offset_sign`); both rounded to ``scalar``.  ``dist``
    (float64) receives the twin's actual initial distance (4-norm, after rounding).
    """
    vec = wp.types.vector(4, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def twin_start(
        grid: TileGrid,
        delta0: wp.float64,
        twin_mode: wp.int32,
        y: wp.array2d(dtype=vec),
        yt: wp.array2d(dtype=vec),
        dist: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        y0 = initial_state(grid, r, c, wp.float64(0.0))
        sg = twin_offset_sign(y0[0], y0[1], twin_mode)
        a = vec(scalar(y0[0]), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]))
        b = vec(scalar(y0[0] + sg * delta0), scalar(y0[1]), scalar(y0[2]), scalar(y0[3]))
        y[r, c] = a
        yt[r, c] = b
        dist[r, c] = wp.length(as_float64(b) - as_float64(a))
        status[r, c] = ACTIVE
        steps[r, c] = 0

    return twin_start


@functools.lru_cache(maxsize=None)
def make_twin_ftle_kernels(model, integrator, scalar):
    """Largest FTLE from a renormalised twin trajectory (the finite-difference cross-check).

    Start with :func:`make_twin_start` (``dist`` = actual initial separation).
    ``twin_ftle_advance(params, h, delta0, step0, n_steps, n_total, renorm, y, yt, dist,
    growth, status, steps, active)``: both trajectories advance with the integrator;
    after every global step that is a multiple of ``renorm``, and after the last,
    ``growth += ln(‖yt − y‖ / dist)``, the twin is pulled back to ``delta0`` along
    ``yt − y`` and ``dist`` becomes the new actual (rounded) separation.  λ =
    growth / (n_total h) at ``DONE``.  ``steps`` counts pendulum-steps (2 per step).
    """
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)

    @wp.kernel(enable_backward=False, module="unique")
    def twin_ftle_advance(
        params: PendulumParams,
        h: scalar,
        delta0: wp.float64,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        renorm: wp.int64,
        y: wp.array2d(dtype=vec),
        yt: wp.array2d(dtype=vec),
        dist: wp.array2d(dtype=wp.float64),
        growth: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        ya = y[r, c]
        yb = yt[r, c]
        d0 = dist[r, c]
        lg = growth[r, c]
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        rem = renorm - step0 % renorm
        while k < n:
            ya = step(ya, h, params)
            yb = step(yb, h, params)
            k += 1
            rem -= wp.int64(1)
            if rem == wp.int64(0) or step0 + wp.int64(k) == n_total:
                if rem == wp.int64(0):
                    rem = renorm
                dv = as_float64(yb) - as_float64(ya)
                nd = wp.length(dv)
                if not (wp.isfinite(nd) and nd > wp.float64(0.0) and all_finite(ya)):
                    st = NONFINITE
                    break
                lg += wp.log(nd / d0)
                yad = as_float64(ya)
                ybd = yad + dv * (delta0 / nd)
                yb = vec(scalar(ybd[0]), scalar(ybd[1]), scalar(ybd[2]), scalar(ybd[3]))
                d0 = wp.length(as_float64(yb) - yad)
                if d0 == wp.float64(0.0):
                    st = NONFINITE
                    break
        y[r, c] = ya
        yt[r, c] = yb
        dist[r, c] = d0
        growth[r, c] = lg
        steps[r, c] = steps[r, c] + 2 * k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = DONE
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return twin_ftle_advance


@functools.lru_cache(maxsize=None)
def make_horizon_kernels(model, integrator, scalar):
    """Predictability horizon: the first time a twin started ``delta0`` away leaves ``tol``.

    Start with :func:`make_twin_start`.  ``horizon_advance(params, h, tol, step0, n_steps,
    n_total, y, yt, t_sep, status, steps, active)``: both advance with the integrator;
    after each step the angle-space distance ``d = ‖(θ1, θ2)_twin − (θ1, θ2)‖``
    (continuous angles, float64 rad) is compared with ``tol`` (rad, < π, so the
    first crossing is the same as with wrapped angles).  At the first step where
    ``d > tol`` the crossing time is interpolated linearly in ``d`` inside the step,
    stored in ``t_sep`` (float64, time units) and the status becomes ``SEPARATED``;
    a pixel still within ``tol`` at step ``n_total`` gets ``NOT_SEPARATED``.
    ``steps`` counts pendulum-steps (2 per step).
    """
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)

    @wp.kernel(enable_backward=False, module="unique")
    def horizon_advance(
        params: PendulumParams,
        h: scalar,
        tol: wp.float64,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        y: wp.array2d(dtype=vec),
        yt: wp.array2d(dtype=vec),
        t_sep: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        ya = y[r, c]
        yb = yt[r, c]
        d_prev = angle_distance(yb, ya)
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        while k < n:
            ya = step(ya, h, params)
            yb = step(yb, h, params)
            k += 1
            d = angle_distance(yb, ya)
            if not (wp.isfinite(d) and all_finite(ya) and all_finite(yb)):
                st = NONFINITE
                break
            if d > tol:
                s = (tol - d_prev) / (d - d_prev)
                t_sep[r, c] = (wp.float64(step0) + wp.float64(k - 1) + s) * wp.float64(h)
                st = SEPARATED
                break
            d_prev = d
        y[r, c] = ya
        yt[r, c] = yb
        steps[r, c] = steps[r, c] + 2 * k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = NOT_SEPARATED
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return horizon_advance


# ------------------------------------------------------------------------------------------
# energy drift


@functools.lru_cache(maxsize=None)
def make_energy_kernels(model, integrator, scalar):
    """Largest energy error of each pixel's run.

    ``energy_start(grid, params, y, e0, drift, status, steps)``: ``e0`` (float64) is
    the energy of the start as rounded to ``scalar``, ``drift`` = 0.

    ``energy_advance(params, h, step0, n_steps, n_total, y, e0, drift, status, steps, active)``:
    after every step ``drift = max(drift, |E(y) − e0|)`` with E evaluated in float64
    (energy unit of the model); ``DONE`` at ``n_total``; a non-finite energy (any
    NaN/inf in the state) gives ``NONFINITE``.
    """
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)
    energy = model.energy

    @wp.kernel(enable_backward=False, module="unique")
    def energy_start(
        grid: TileGrid,
        params: PendulumParams,
        y: wp.array2d(dtype=vec),
        e0: wp.array2d(dtype=wp.float64),
        drift: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        y0 = initial_state(grid, r, c, scalar(0.0))
        y[r, c] = y0
        e0[r, c] = energy(as_float64(y0), params)
        drift[r, c] = wp.float64(0.0)
        status[r, c] = ACTIVE
        steps[r, c] = 0

    @wp.kernel(enable_backward=False, module="unique")
    def energy_advance(
        params: PendulumParams,
        h: scalar,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        y: wp.array2d(dtype=vec),
        e0: wp.array2d(dtype=wp.float64),
        drift: wp.array2d(dtype=wp.float64),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        yc = y[r, c]
        ez = e0[r, c]
        mx = drift[r, c]
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        while k < n:
            yc = step(yc, h, params)
            k += 1
            e = energy(as_float64(yc), params)
            if not wp.isfinite(e):
                st = NONFINITE
                break
            mx = wp.max(mx, wp.abs(e - ez))
        y[r, c] = yc
        drift[r, c] = mx
        steps[r, c] = steps[r, c] + k
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            st = DONE
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return energy_start, energy_advance


# ------------------------------------------------------------------------------------------
# numerical trust


@wp.func
def first_flip_fraction(ya: Any, yb: Any, h: Any):
    """Fraction of the step ``ya → yb`` (length ``h``) where |θ1| or |θ2| first reaches π, or −1."""
    pi = type(h)(wp.pi)
    s = type(h)(-1.0)
    if wp.abs(yb[0]) >= pi or wp.abs(yb[1]) >= pi:
        s = type(h)(1.0)
        if wp.abs(yb[0]) >= pi:
            s = wp.min(s, hermite_crossing(ya[0], yb[0], h * ya[2], h * yb[2], wp.sign(yb[0]) * pi))
        if wp.abs(yb[1]) >= pi:
            s = wp.min(s, hermite_crossing(ya[1], yb[1], h * ya[3], h * yb[3], wp.sign(yb[1]) * pi))
    return s


@functools.lru_cache(maxsize=None)
def make_trust_kernels(model, integrator, scalar_a, scalar_b, sub_b, on_state):
    """Two runs of every start, compared: run A in ``scalar_a`` with step ``h``, run B in
    ``scalar_b`` with ``sub_b`` sub-steps of ``h / sub_b`` per step of A (``sub_b = 2``:
    dt vs dt/2; ``scalar_a = float32, scalar_b = float64, sub_b = 1``: fp32 vs fp64).

    ``trust_start(grid, params, e_flip, ya, yb, ta, tb, flags, status, steps)``: both
    from the pixel's start; ``ta``/``tb`` float64 flip times, ``flags`` int32 (bit 0:
    A flipped, bit 1: B flipped).  In flip mode (``on_state`` False) starts with energy
    below ``e_flip`` get ``LOW_ENERGY`` (they can never flip: trusted by physics).

    ``trust_advance(params, ha, hb, tol, step0, n_steps, n_total, ya, yb, ta, tb, flags,
    status, steps, active)``:

    * flip mode: each run stops at its first flip (time found as in the flip map).
      Both flipped → ``TRUSTED`` if ``|ta − tb| ≤ tol`` (time units) else
      ``UNTRUSTED``; one flipped and the other still unflipped ``tol`` later or at
      t_max → ``UNTRUSTED_ONE_FLIP``; neither by t_max → ``TRUSTED_NO_FLIP``.
    * state mode: both run to t_max; ``ta`` receives the torus distance of their final
      (θ1, θ2) (rad, each difference wrapped to [−π, π]); ``TRUSTED`` if ≤ ``tol``.

    ``steps`` counts pendulum-steps of both runs (B's sub-steps each count one).
    """
    vec_a = wp.types.vector(4, scalar_a)
    vec_b = wp.types.vector(4, scalar_b)
    step_a = integrator.build(model.rhs)
    step_b = step_a
    energy = model.energy
    state_mode = bool(on_state)

    @wp.kernel(enable_backward=False, module="unique")
    def trust_start(
        grid: TileGrid,
        params: PendulumParams,
        e_flip: wp.float64,
        ya: wp.array2d(dtype=vec_a),
        yb: wp.array2d(dtype=vec_b),
        ta: wp.array2d(dtype=wp.float64),
        tb: wp.array2d(dtype=wp.float64),
        flags: wp.array2d(dtype=wp.int32),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
    ):
        r, c = wp.tid()
        y0 = initial_state(grid, r, c, wp.float64(0.0))
        ya[r, c] = vec_a(scalar_a(y0[0]), scalar_a(y0[1]), scalar_a(y0[2]), scalar_a(y0[3]))
        yb[r, c] = vec_b(scalar_b(y0[0]), scalar_b(y0[1]), scalar_b(y0[2]), scalar_b(y0[3]))
        ta[r, c] = wp.float64(0.0)
        tb[r, c] = wp.float64(0.0)
        flags[r, c] = 0
        steps[r, c] = 0
        status[r, c] = ACTIVE
        if wp.static(not state_mode):
            if energy(y0, params) < e_flip:
                status[r, c] = LOW_ENERGY

    @wp.kernel(enable_backward=False, module="unique")
    def trust_advance(
        params: PendulumParams,
        ha: scalar_a,
        hb: scalar_b,
        tol: wp.float64,
        step0: wp.int64,
        n_steps: wp.int32,
        n_total: wp.int64,
        ya: wp.array2d(dtype=vec_a),
        yb: wp.array2d(dtype=vec_b),
        ta: wp.array2d(dtype=wp.float64),
        tb: wp.array2d(dtype=wp.float64),
        flags: wp.array2d(dtype=wp.int32),
        status: wp.array2d(dtype=wp.int32),
        steps: wp.array2d(dtype=wp.int32),
        active: wp.array(dtype=wp.int32),
    ):
        r, c = wp.tid()
        if status[r, c] != ACTIVE:
            return
        a = ya[r, c]
        b = yb[r, c]
        fl = flags[r, c]
        n = wp.int32(wp.min(wp.int64(n_steps), n_total - step0))
        st = ACTIVE
        k = wp.int32(0)
        taken = wp.int32(0)
        while k < n:
            g = step0 + wp.int64(k)
            if (fl & 1) == 0:
                an = step_a(a, ha, params)
                taken += 1
                if wp.static(not state_mode):
                    s = first_flip_fraction(a, an, ha)
                    if s >= scalar_a(0.0):
                        ta[r, c] = (wp.float64(g) + wp.float64(s)) * wp.float64(ha)
                        fl = fl | 1
                a = an
            for j in range(wp.static(sub_b)):
                if (fl & 2) == 0:
                    bn = step_b(b, hb, params)
                    taken += 1
                    if wp.static(not state_mode):
                        sb = first_flip_fraction(b, bn, hb)
                        if sb >= scalar_b(0.0):
                            tb[r, c] = (wp.float64(g * wp.int64(sub_b) + wp.int64(j)) + wp.float64(sb)) * wp.float64(hb)
                            fl = fl | 2
                    b = bn
            k += 1
            if not (all_finite(a) and all_finite(b)):
                st = NONFINITE
                break
            if wp.static(not state_mode):
                t_now = wp.float64(g + wp.int64(1)) * wp.float64(ha)
                if fl == 3:
                    if wp.abs(ta[r, c] - tb[r, c]) <= tol:
                        st = TRUSTED
                    else:
                        st = UNTRUSTED
                    break
                if fl == 1 and t_now > ta[r, c] + tol:
                    st = UNTRUSTED_ONE_FLIP
                    break
                if fl == 2 and t_now > tb[r, c] + tol:
                    st = UNTRUSTED_ONE_FLIP
                    break
        ya[r, c] = a
        yb[r, c] = b
        flags[r, c] = fl
        steps[r, c] = steps[r, c] + taken
        if st == ACTIVE and step0 + wp.int64(n) >= n_total:
            if wp.static(state_mode):
                d = torus_distance(a, b)
                ta[r, c] = d
                if d <= tol:
                    st = TRUSTED
                else:
                    st = UNTRUSTED
            else:
                if fl == 0:
                    st = TRUSTED_NO_FLIP
                else:
                    st = UNTRUSTED_ONE_FLIP
        status[r, c] = st
        if st == ACTIVE:
            wp.atomic_add(active, 0, 1)

    return trust_start, trust_advance
