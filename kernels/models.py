"""Equations of motion of the double pendulum, one ``@wp.func`` per model.

Both arms hang from a fixed pivot and swing in a vertical plane; ``θ1`` and ``θ2``
(radians) are measured from the downward vertical, counter-clockwise positive.
The state of one pendulum is ``y = (θ1, θ2, ω1, ω2)`` (radians, radians per time
unit), held in a Warp ``vector(4, float32|float64)``.  Every function here is
generic in the scalar type: the same source serves float32 and float64.

Both models have a Lagrangian of the same shape::

    L = T - V
    T = ½ a ω1² + ½ b ω2² + c ω1 ω2 cos(θ1 - θ2)
    V = -d cos θ1 - e cos θ2

so their Euler–Lagrange equations are the 2×2 linear system::

    | a          c cos Δ | |α1|   | -c ω2² sin Δ - d sin θ1 |
    | c cos Δ    b       | |α2| = |  c ω1² sin Δ - e sin θ2 |,   Δ = θ1 - θ2

which :func:`two_link_rhs` solves by Cramer's rule.  A model is the map from its
physical constants to ``(a, b, c, d, e)``:

``point`` (the paper's system: point masses m1, m2 on massless rods l1, l2)::

    a = (m1 + m2) l1²   b = m2 l2²   c = m2 l1 l2   d = (m1 + m2) g l1   e = m2 g l2

``rod`` (uniform rods of masses m1, m2 and lengths l1, l2; rod 1 turns about its
end, I = m l²/12 about each rod's centre)::

    a = (m1/3 + m2) l1²   b = m2 l2²/3   c = m2 l1 l2/2   d = (m1/2 + m2) g l1   e = m2 g l2/2

For identical rods this is Wikipedia's L = (1/6) m l² (ω2² + 4ω1² + 3ω1ω2 cos Δ)
+ (1/2) m g l (3 cos θ1 + cos θ2).

To add a model, write its ``<name>_coefficients`` ``@wp.func`` and register a
:class:`Model` in :data:`MODELS`; the host layer and the integrators need no change.
"""


import dataclasses
import functools
from typing import Any

import warp as wp


@wp.struct
class PendulumParams:
    """Physical constants of one double pendulum (float64 on the host and device).

    Masses in any consistent unit (only ratios matter to the motion), lengths in
    metres (or any unit), ``g`` in length per time unit squared.  Kernels cast to
    their own scalar type when they read them.
    """

    m1: wp.float64
    m2: wp.float64
    l1: wp.float64
    l2: wp.float64
    g: wp.float64


# --- sin and cos together -------------------------------------------------------------
#
# Every right-hand side needs sin and cos of both angles.  ``sincos_native`` asks the
# platform's maths library for both at once (CUDA ``sincosf``/``sincos``: one range
# reduction for the pair; Warp's separate ``wp.sin``/``wp.cos`` cost two, which made a
# Warp RK4 ~25 % slower than the same CUDA C).  ``sincos_poly`` is branch-free
# Cody–Waite reduction and minimax polynomials written in Warp itself: no library call,
# so the CPU compiler can vectorise it across pixels (see :mod:`dpwarp.kernels.flip`).

_SINCOS_NATIVE = """
#if defined(__CUDA_ARCH__)
    {c} s, c;
    {fn}(x, &s, &c);
    return wp::vec_t<2, wp::{t}>(s, c);
#else
    return wp::vec_t<2, wp::{t}>(wp::sin(x), wp::cos(x));
#endif
"""


@wp.func_native(_SINCOS_NATIVE.format(t="float32", c="float", fn="sincosf"))
def sincos_native(x: wp.float32) -> wp.vec2f:
    """``(sin x, cos x)`` from the platform library (CUDA ``sincosf``; on the CPU, sinf/cosf, which clang fuses)."""
    ...


@wp.func_native(_SINCOS_NATIVE.format(t="float64", c="double", fn="sincos"))
def sincos_native(x: wp.float64) -> wp.vec2d:
    """``(sin x, cos x)`` from the platform library (CUDA ``sincos``; on the CPU, sin/cos)."""
    ...


@wp.func(inline=True)
def _quadrant(q: int, s: Any, c: Any):
    """``(sin, cos)`` of ``r + q·π/2`` from ``s = sin r``, ``c = cos r``; selects only (no branches)."""
    swap = (q & 1) != 0
    ss = wp.where(swap, c, s)
    cc = wp.where(swap, s, c)
    ss = wp.where((q & 2) != 0, -ss, ss)
    cc = wp.where(((q + 1) & 2) != 0, -cc, cc)
    return wp.vector(ss, cc)


@wp.func(inline=True)
def sincos_poly(x: wp.float32) -> wp.vec2f:
    """``(sin x, cos x)`` in float32 without a library call or a branch (radians).

    ``x`` is reduced by the nearest multiple j·π/2 (j rounded by the 1.5·2²³ trick, π/2
    in three parts, Cody–Waite), then Cephes' minimax polynomials on [−π/4, π/4] give
    sin and cos.  Max error ≈ 1 ulp for |x| < 100 rad, growing ∝ |x| beyond (the
    reduction's j·π/2 is not exact there); odd/even in x bit for bit, so mirrored
    starts stay mirrored.  Measured in ``tests/test_optimised_kernels.py``.
    """
    big = wp.float32(12582912.0)
    j = x * wp.float32(0.636619772367581343) + big
    j = j - big
    r = x - j * wp.float32(1.5703125)
    r = r - j * wp.float32(4.837512969970703125e-4)
    r = r - j * wp.float32(7.54978995489188216e-8)
    z = r * r
    s = ((wp.float32(-1.9515295891e-4) * z + wp.float32(8.3321608736e-3)) * z + wp.float32(-1.6666654611e-1)) * z * r + r
    c = ((wp.float32(2.443315711809948e-5) * z + wp.float32(-1.388731625493765e-3)) * z + wp.float32(4.166664568298827e-2)) * z * z
    c = c - wp.float32(0.5) * z + wp.float32(1.0)
    return _quadrant(wp.int32(j), s, c)


@wp.func(inline=True)
def sincos_poly(x: wp.float64) -> wp.vec2d:
    """``(sin x, cos x)`` in float64 without a library call or a branch (radians).

    Same scheme as the float32 version with fdlibm's degree-13/14 kernels and π/2 in
    three 33-bit parts; ≈ 1 ulp for |x| < 10⁵ rad.
    """
    big = wp.float64(6755399441055744.0)
    j = x * wp.float64(0.636619772367581343) + big
    j = j - big
    r = x - j * wp.float64(1.57079632673412561417e00)
    r = r - j * wp.float64(6.07710050630396597660e-11)
    r = r - j * wp.float64(2.02226624871116645580e-21)
    z = r * r
    ps = wp.float64(8.33333333332248946124e-03) + z * (
        wp.float64(-1.98412698298579493134e-04)
        + z * (wp.float64(2.75573137070700676789e-06) + z * (wp.float64(-2.50507602534068634195e-08) + z * wp.float64(1.58969099521155010221e-10)))
    )
    s = r + (z * r) * (wp.float64(-1.66666666666666324348e-01) + z * ps)
    pc = z * (
        wp.float64(4.16666666666666019037e-02)
        + z * (
            wp.float64(-1.38888888888741095749e-03)
            + z * (wp.float64(2.48015872894767294178e-05) + z * (wp.float64(-2.75573143513906633035e-07) + z * (wp.float64(2.08757232129817482790e-09) + z * wp.float64(-1.13596475577881948265e-11))))
        )
    )
    hz = wp.float64(0.5) * z
    w = wp.float64(1.0) - hz
    c = w + (((wp.float64(1.0) - w) - hz) + z * pc)
    return _quadrant(wp.int32(j), s, c)


SINCOS = {"native": sincos_native, "poly": sincos_poly}
"""Ways to compute ``(sin x, cos x)``, by name (``make_flip_kernels(trig=...)``)."""


@wp.func(inline=True)
def two_link_accelerations(y: Any, s1: Any, c1: Any, s2: Any, c2: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """``(α1, α2)`` at ``y`` from sin/cos of θ1 and θ2 (Cramer's rule on the 2×2 system):
    ``sin Δ`` and ``cos Δ`` from the angle-difference identities, one division."""
    sd = s1 * c2 - c1 * s2
    cd = c1 * c2 + s1 * s2
    w1 = y[2]
    w2 = y[3]
    m12 = c * cd
    f1 = -c * w2 * w2 * sd - d * s1
    f2 = c * w1 * w1 * sd - e * s2
    inv_det = type(a)(1.0) / (a * b - m12 * m12)
    return (b * f1 - m12 * f2) * inv_det, (a * f2 - m12 * f1) * inv_det


def _make_two_link_rhs(sincos, inline):
    @wp.func(inline=inline)
    def two_link_rhs(y: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
        """Time derivative ``(ω1, ω2, α1, α2)`` of ``y`` for the coefficients ``a..e`` (two
        sin/cos pairs, of θ1 and θ2, and one division)."""
        sc1 = sincos(y[0])
        sc2 = sincos(y[1])
        alpha1, alpha2 = two_link_accelerations(y, sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)
        return type(y)(y[2], y[3], alpha1, alpha2)

    return two_link_rhs


two_link_rhs = _make_two_link_rhs(sincos_native, None)
"""``two_link_rhs(y, a, b, c, d, e)``: time derivative ``(ω1, ω2, α1, α2)`` of ``y`` for the
coefficients ``a..e`` (two sin/cos pairs, one division; platform sin/cos)."""


@functools.lru_cache(maxsize=None)
def coefficient_rhs(trig: str = "native"):
    """``@wp.func rhs(y, k)`` with the coefficients precomputed: ``k = vector(a, b, c, d, e)``.

    The same arithmetic as :func:`two_link_rhs` (``trig`` picks :data:`SINCOS`), forced
    inline, for kernels that compute ``k`` once per thread and not once per stage.
    It fits ``integrator.build``: ``build(coefficient_rhs())`` gives ``step(y, h, k)``.
    """
    rhs5 = _make_two_link_rhs(SINCOS[trig], True)

    @wp.func(inline=True)
    def rhs(y: Any, k: Any):
        return rhs5(y, k[0], k[1], k[2], k[3], k[4])

    return rhs


def _make_two_link_energy(cos, inline=None):
    @wp.func(inline=inline)
    def two_link_energy(y: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
        """Total energy ``T + V`` of ``y`` for the coefficients ``a..e`` (zero of V at the pivot)."""
        w1 = y[2]
        w2 = y[3]
        half = type(a)(0.5)
        t = half * a * w1 * w1 + half * b * w2 * w2 + c * w1 * w2 * cos(y[0] - y[1])
        return t - d * cos(y[0]) - e * cos(y[1])

    return two_link_energy


two_link_energy = _make_two_link_energy(wp.cos)


@functools.lru_cache(maxsize=None)
def coefficient_energy(trig: str = "native"):
    """``@wp.func energy(y, k)``: the total energy with ``k = vector(a, b, c, d, e)``.

    ``native``: :func:`two_link_energy` (library cos of θ1 − θ2, θ1, θ2).  ``poly``: one
    :func:`sincos_poly` pair per angle and cos(θ1 − θ2) = cos θ1 cos θ2 + sin θ1 sin θ2
    (vectorisable, two reductions instead of three; equal to the library form to a few ulps
    of the energy).  Inlined: the energy map evaluates it in the vectorised lane loop,
    where a call would keep the lanes in memory.
    """
    if trig == "native":
        energy5 = _make_two_link_energy(wp.cos, True)

        @wp.func(inline=True)
        def energy(y: Any, k: Any):
            return energy5(y, k[0], k[1], k[2], k[3], k[4])

        return energy

    @wp.func(inline=True)
    def energy_poly(y: Any, k: Any):
        sc1 = sincos_poly(y[0])
        sc2 = sincos_poly(y[1])
        w1 = y[2]
        w2 = y[3]
        half = type(k[0])(0.5)
        cd = sc1[1] * sc2[1] + sc1[0] * sc2[0]
        t = half * k[0] * w1 * w1 + half * k[1] * w2 * w2 + k[2] * w1 * w2 * cd
        return t - k[3] * sc1[1] - k[4] * sc2[1]

    return energy_poly


# --- tangent (variational) equations --------------------------------------------------
#
# Differentiating ``M α = F`` along a tangent vector ``v = (δθ1, δθ2, δω1, δω2)`` gives
# ``M δα = δF − (δM) α``: one more 2×2 solve with the same matrix.  With δΔ = δθ1 − δθ2::
#
#     δF1 = −c ω2² cos Δ δΔ − d cos θ1 δθ1 − 2 c ω2 sin Δ δω2
#     δF2 =  c ω1² cos Δ δΔ − e cos θ2 δθ2 + 2 c ω1 sin Δ δω1
#     δM  = −c sin Δ δΔ · [[0, 1], [1, 0]]
#     r   = δF − δM α = δF + c sin Δ δΔ (α2, α1)
#     J v = (δω1, δω2, M⁻¹ r)
#
# Only the coefficient form enters, so every model gets its exact Jacobian.  ``f`` is
# odd, so ``J`` is even: a mirrored trajectory carries a bitwise identical tangent.


@wp.func
def _jvp_from_trig(y: Any, v: Any, al1: Any, al2: Any, s1: Any, c1: Any, s2: Any, c2: Any,
                   a: Any, b: Any, c: Any, d: Any, e: Any):
    """``J(y) v`` given the accelerations ``al1, al2`` and sin/cos of θ1, θ2 at ``y``."""
    sd = s1 * c2 - c1 * s2
    cd = c1 * c2 + s1 * s2
    w1 = y[2]
    w2 = y[3]
    two = type(a)(2.0)
    m12 = c * cd
    dd = v[0] - v[1]
    csd = c * sd * dd
    r1 = -c * w2 * w2 * cd * dd - d * c1 * v[0] - two * c * w2 * sd * v[3] + csd * al2
    r2 = c * w1 * w1 * cd * dd - e * c2 * v[1] + two * c * w1 * sd * v[2] + csd * al1
    inv_det = type(a)(1.0) / (a * b - m12 * m12)
    da1 = (b * r1 - m12 * r2) * inv_det
    da2 = (a * r2 - m12 * r1) * inv_det
    return type(y)(v[2], v[3], da1, da2)


@wp.func
def two_link_jvp(y: Any, v: Any, f: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """``J(y) v`` (``d/dε f(y + ε v)`` at ε = 0) for the coefficients ``a..e``; ``f`` must be
    ``two_link_rhs(y, a..e)``.  Same vector type as ``y``."""
    sc1 = sincos_native(y[0])
    sc2 = sincos_native(y[1])
    return _jvp_from_trig(y, v, f[2], f[3], sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)


@wp.func
def two_link_jacobian(y: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """The 4×4 Jacobian ``∂f/∂y`` (row i = component i of f, column j = component j of y)."""
    f = two_link_rhs(y, a, b, c, d, e)
    one = type(a)(1.0)
    zero = type(a)(0.0)
    j0 = two_link_jvp(y, type(y)(one, zero, zero, zero), f, a, b, c, d, e)
    j1 = two_link_jvp(y, type(y)(zero, one, zero, zero), f, a, b, c, d, e)
    j2 = two_link_jvp(y, type(y)(zero, zero, one, zero), f, a, b, c, d, e)
    j3 = two_link_jvp(y, type(y)(zero, zero, zero, one), f, a, b, c, d, e)
    m = wp.matrix(shape=(4, 4), dtype=type(a))
    for i in range(4):
        m[i, 0] = j0[i]
        m[i, 1] = j1[i]
        m[i, 2] = j2[i]
        m[i, 3] = j3[i]
    return m


@functools.lru_cache(maxsize=None)
def coefficient_rhs_tangent(trig: str = "native", m: int = 1):
    """``@wp.func rhs(z, k)`` of the state and ``m`` tangent vectors, ``z = (y, v_1, …, v_m)``
    (4 + 4m components): ``(f(y), J(y) v_1, …, J(y) v_m)`` with one sin/cos pair per angle
    and one evaluation of the accelerations for all of them; ``k = vector(a, b, c, d, e)``.

    ``m = 1`` is the FTLE map's 8-vector ``(y, v)``; ``m = 4`` the Lyapunov spectrum's
    20-vector (a full tangent basis, :mod:`~dpwarp.kernels.lyapunov`).  ``f`` is computed with
    the expressions of :func:`two_link_rhs`, in the same order, and each ``J(y) v_j`` with
    those of the ``m = 1`` form, so the state part of a step is bitwise the plain step and
    each tangent vector's part bitwise the FTLE map's step of that vector.
    """
    if not isinstance(m, int) or isinstance(m, bool) or not 1 <= m <= 4:
        raise ValueError(f"a two-link model has 1 to 4 tangent vectors, got m = {m!r}")
    sincos = SINCOS[trig]
    if m > 1:
        return _rhs_tangents(sincos, m)

    @wp.func(inline=True)
    def rhs_tangent(z: Any, k: Any):
        a = k[0]
        b = k[1]
        c = k[2]
        d = k[3]
        e = k[4]
        y = wp.vector(z[0], z[1], z[2], z[3])
        v = wp.vector(z[4], z[5], z[6], z[7])
        sc1 = sincos(y[0])
        sc2 = sincos(y[1])
        alpha1, alpha2 = two_link_accelerations(y, sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)
        jv = _jvp_from_trig(y, v, alpha1, alpha2, sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)
        return type(z)(z[2], z[3], alpha1, alpha2, jv[0], jv[1], jv[2], jv[3])

    return rhs_tangent


def _rhs_tangents(sincos, m: int):
    """:func:`coefficient_rhs_tangent` for ``m`` > 1 tangent vectors (one ``_jvp_from_trig`` each)."""

    @wp.func(inline=True)
    def rhs_tangents(z: Any, k: Any):
        a = k[0]
        b = k[1]
        c = k[2]
        d = k[3]
        e = k[4]
        y = wp.vector(z[0], z[1], z[2], z[3])
        sc1 = sincos(y[0])
        sc2 = sincos(y[1])
        alpha1, alpha2 = two_link_accelerations(y, sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)
        out = type(z)()
        out[0] = z[2]
        out[1] = z[3]
        out[2] = alpha1
        out[3] = alpha2
        for j in range(wp.static(m)):
            o = 4 + 4 * j
            v = wp.vector(z[o], z[o + 1], z[o + 2], z[o + 3])
            jv = _jvp_from_trig(y, v, alpha1, alpha2, sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)
            out[o] = jv[0]
            out[o + 1] = jv[1]
            out[o + 2] = jv[2]
            out[o + 3] = jv[3]
        return out

    return rhs_tangents


@wp.func(inline=True)
def point_coefficients(p: PendulumParams, like: Any):
    """``(a, b, c, d, e)`` of the point-mass model, in the scalar type of ``like``."""
    m1 = type(like)(p.m1)
    m2 = type(like)(p.m2)
    l1 = type(like)(p.l1)
    l2 = type(like)(p.l2)
    g = type(like)(p.g)
    return (m1 + m2) * l1 * l1, m2 * l2 * l2, m2 * l1 * l2, (m1 + m2) * g * l1, m2 * g * l2


@wp.func(inline=True)
def rod_coefficients(p: PendulumParams, like: Any):
    """``(a, b, c, d, e)`` of the uniform-rod model, in the scalar type of ``like``."""
    m1 = type(like)(p.m1)
    m2 = type(like)(p.m2)
    l1 = type(like)(p.l1)
    l2 = type(like)(p.l2)
    g = type(like)(p.g)
    third = type(like)(1.0) / type(like)(3.0)  # not a literal 1/3: that would be float32
    half = type(like)(0.5)
    return (
        (m1 * third + m2) * l1 * l1,
        m2 * l2 * l2 * third,
        half * m2 * l1 * l2,
        (half * m1 + m2) * g * l1,
        half * m2 * g * l2,
    )


@dataclasses.dataclass(frozen=True)
class Model:
    """A double-pendulum model: its coefficient function and the device functions built on it.

    ``coefficients`` is a ``@wp.func (PendulumParams, like) -> (a, b, c, d, e)``;
    :meth:`host_coefficients` runs the same function in Python float64 (Warp functions
    are callable from Python), so host and device never disagree on a model.
    """

    name: str
    description: str
    coefficients: Any
    rhs: Any = dataclasses.field(init=False, repr=False, compare=False)
    #: coordinates (angles); the state is a vector(2n)
    n = 2
    #: the device struct of the physical constants
    Params = PendulumParams
    energy: Any = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        coefficients = self.coefficients

        @wp.func
        def rhs(y: Any, p: PendulumParams):
            a, b, c, d, e = coefficients(p, y[0])
            return two_link_rhs(y, a, b, c, d, e)

        @wp.func
        def energy(y: Any, p: PendulumParams):
            a, b, c, d, e = coefficients(p, y[0])
            return two_link_energy(y, a, b, c, d, e)

        object.__setattr__(self, "rhs", rhs)
        object.__setattr__(self, "energy", energy)

    @functools.cached_property
    def coefficient_vector(self):
        """``@wp.func (PendulumParams, like) -> vector(a, b, c, d, e)`` in ``like``'s scalar type
        (computed once per thread by the map kernels, not once per stage)."""
        coefficients = self.coefficients

        @wp.func(inline=True)
        def coefficient_vector(p: PendulumParams, like: Any):
            a, b, c, d, e = coefficients(p, like)
            return wp.vector(a, b, c, d, e)

        return coefficient_vector

    dim = 4

    def coefficient_rhs(self, trig: str = "native"):
        """``@wp.func rhs(y, k)`` on :attr:`coefficient_vector`'s ``k`` (the two-link form, shared by both models)."""
        return coefficient_rhs(trig)

    def coefficient_energy(self, trig: str = "native"):
        """``@wp.func energy(y, k)`` on :attr:`coefficient_vector`'s ``k``."""
        return coefficient_energy(trig)

    def coefficient_rhs_tangent(self, trig: str = "native", m: int = 1):
        """``@wp.func rhs(z, k)`` of the state and ``m`` tangent vectors on
        :attr:`coefficient_vector`'s ``k`` (:func:`coefficient_rhs_tangent`, the two-link form)."""
        return coefficient_rhs_tangent(trig, m)

    def host_coefficients(self, m1: float, m2: float, l1: float, l2: float, g: float) -> tuple:
        """``(a, b, c, d, e)`` in Python float64: the device function itself, run on the host."""
        p = PendulumParams()
        p.m1, p.m2, p.l1, p.l2, p.g = float(m1), float(m2), float(l1), float(l2), float(g)
        return tuple(float(x) for x in self.coefficients(p, 0.0))

    def flip_energy(self, m1: float, m2: float, l1: float, l2: float, g: float) -> float:
        """Least total energy at which either arm can reach the upright position.

        Energy is conserved by the exact dynamics and T ≥ 0, so an arm can stand
        upright only where V ≤ E.  With θ1 = π the least V is d − e (θ2 = 0); with
        θ2 = π it is e − d (θ1 = 0).  Below ``min(d − e, e − d) = −|d − e|`` neither
        arm can ever flip.  Same energy unit as :attr:`energy`.
        """
        _, _, _, d, e = self.host_coefficients(m1, m2, l1, l2, g)
        return -abs(d - e)


POINT = Model(
    "point",
    "point masses m1, m2 on massless rods l1, l2 (the paper's system)",
    point_coefficients,
)
ROD = Model(
    "rod",
    "uniform rods of masses m1, m2 and lengths l1, l2 (Wikipedia's flip-time image)",
    rod_coefficients,
)

MODELS: dict[str, Model] = {m.name: m for m in (POINT, ROD)}


@dataclasses.dataclass(frozen=True, eq=False)
class ChainModel:
    """A system of ``n`` coordinates whose device functions were generated from its Lagrangian
    (:mod:`dpwarp.lagrangian`); the same interface as :class:`Model` where it is shared.

    ``Params``: the ``@wp.struct`` of its float64 ``parameters`` (names in device order);
    ``rhs(y, p)`` and ``energy(y, p)`` for a state ``y = (q, w)``, vector(2n, scalar);
    ``coefficient_vector(p, like)`` the parameters and their products as a vector of
    ``like``'s scalar type, computed once per thread; ``coefficient_rhs(trig)`` and
    ``coefficient_energy(trig)`` factories of ``rhs(y, k)`` / ``energy(y, k)`` on that vector;
    ``coefficient_rhs_tangent(trig, m)`` the factory of ``rhs(z, k)`` for the state followed by
    ``m`` tangent vectors (``m`` = 1 or 2n): ``(f(y), J(y) v_1, ..., J(y) v_m)``.
    Compared by identity: one value per generated module.
    """

    name: str
    n: int
    parameters: tuple
    Params: Any
    rhs: Any
    energy: Any
    coefficient_vector: Any
    coefficient_rhs: Any
    coefficient_energy: Any
    coefficient_rhs_tangent: Any

    @property
    def dim(self) -> int:
        """State length 2n."""
        return 2 * self.n

    def params_struct(self, values: dict):
        """The device struct of ``values`` (``{name: float}``, every parameter)."""
        p = self.Params()
        for name in self.parameters:
            setattr(p, name, float(values[name]))
        return p
