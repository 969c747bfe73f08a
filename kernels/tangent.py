"""Tangent (variational) equations of the double pendulum, for every model, and their step.

A model's vector field is ``f(y) = (ω1, ω2, α1, α2)`` with ``α = M⁻¹ F`` (see
:mod:`dpwarp.kernels.models`)::

    M = | a        c cos Δ |     F = | -c ω2² sin Δ - d sin θ1 |     Δ = θ1 - θ2
        | c cos Δ  b       |         |  c ω1² sin Δ - e sin θ2 |

Differentiating ``M α = F`` along a tangent vector ``v = (δθ1, δθ2, δω1, δω2)``
gives ``M δα = δF - (δM) α``, so the Jacobian-vector product ``J(y) v`` needs one
more 2×2 solve with the same matrix.  With ``δΔ = δθ1 - δθ2``::

    δF1 = -c ω2² cos Δ δΔ - d cos θ1 δθ1 - 2 c ω2 sin Δ δω2
    δF2 =  c ω1² cos Δ δΔ - e cos θ2 δθ2 + 2 c ω1 sin Δ δω1
    δM  = -c sin Δ δΔ · [[0, 1], [1, 0]]
    r   = δF - δM α = δF + c sin Δ δΔ (α2, α1)
    J v = (δω1, δω2, M⁻¹ r)

Only the coefficient form ``(a, b, c, d, e)`` enters, so every model of
:data:`~dpwarp.kernels.models.MODELS` gets its exact Jacobian with no per-model
code.  ``f`` is odd (``f(−y) = −f(y)``), so ``J`` is even: a mirrored trajectory
carries a bitwise identical tangent vector.

:func:`build_tangent_step` applies an integrator's own Runge–Kutta tableau to the
combined system ``(y' = f(y), v' = J(y) v)``.  For explicit tableaux, and for the
fixed number of fixed-point sweeps of the Gauss–Legendre method, this is exactly
the derivative of the numerical step map (differentiation commutes with the
stages), and the ``y`` part is the same arithmetic as ``integrator.build(rhs)``.
Everything is generic in the scalar type (float32 / float64).
"""


import functools
from typing import Any

import warp as wp

from .integrators import _needed_stages
from .models import PendulumParams, sincos_native, two_link_rhs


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
    """``J(y) v`` for the coefficients ``a..e``; ``f`` must be ``two_link_rhs(y, a..e)``.

    ``y`` = (θ1, θ2, ω1, ω2) (rad, rad per time unit), ``v`` a tangent vector in the
    same units; the result is ``d/dε f(y + ε v)`` at ε = 0 (rad per time unit,
    rad per time unit²).  Same vector type as ``y``.
    """
    sc1 = sincos_native(y[0])
    sc2 = sincos_native(y[1])
    return _jvp_from_trig(y, v, f[2], f[3], sc1[0], sc1[1], sc2[0], sc2[1], a, b, c, d, e)


@wp.func
def two_link_rhs_tangent(y: Any, v: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """``(f(y), J(y) v)`` with one sin/cos pair per angle for both.

    ``f`` is computed with the same expressions, in the same order, as
    :func:`~dpwarp.kernels.models.two_link_rhs` (tests check the two agree), so the
    state part of a tangent step follows the plain step.
    """
    sc1 = sincos_native(y[0])
    sc2 = sincos_native(y[1])
    s1 = sc1[0]
    c1 = sc1[1]
    s2 = sc2[0]
    c2 = sc2[1]
    sd = s1 * c2 - c1 * s2
    cd = c1 * c2 + s1 * s2
    w1 = y[2]
    w2 = y[3]
    m12 = c * cd
    f1 = -c * w2 * w2 * sd - d * s1
    f2 = c * w1 * w1 * sd - e * s2
    inv_det = type(a)(1.0) / (a * b - m12 * m12)
    alpha1 = (b * f1 - m12 * f2) * inv_det
    alpha2 = (a * f2 - m12 * f1) * inv_det
    f = type(y)(w1, w2, alpha1, alpha2)
    return f, _jvp_from_trig(y, v, alpha1, alpha2, s1, c1, s2, c2, a, b, c, d, e)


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
def tangent_functions(model):
    """``(rhs_tangent, jacobian)`` device functions of ``model``.

    ``rhs_tangent(y, v, p) -> (f(y), J(y) v)``; ``jacobian(y, p) -> mat(4, 4)``.
    ``p`` is a :class:`~dpwarp.kernels.models.PendulumParams`.
    """
    coefficients = model.coefficients

    @wp.func
    def rhs_tangent(y: Any, v: Any, p: PendulumParams):
        a, b, c, d, e = coefficients(p, y[0])
        return two_link_rhs_tangent(y, v, a, b, c, d, e)

    @wp.func
    def jacobian(y: Any, p: PendulumParams):
        a, b, c, d, e = coefficients(p, y[0])
        return two_link_jacobian(y, a, b, c, d, e)

    return rhs_tangent, jacobian


def build_tangent_step(model, integrator):
    """``@wp.func step(y, v, h, p) -> (y_next, v_next)``: one step of ``h`` time units of the
    state and of its tangent vector with ``integrator``'s tableau (see the module docstring)."""
    tab = integrator.tableau
    if tab.explicit:
        return _explicit_tangent_step(model, tab)
    iterations = getattr(integrator, "iterations", None)
    if iterations is None:
        raise TypeError(f"integrator {integrator.name!r}: implicit tableau without a fixed iteration count")
    return _gauss_tangent_step(model, tab, int(iterations))


@functools.lru_cache(maxsize=None)
def _explicit_tangent_step(model, tab):
    rhs_tangent, _ = tangent_functions(model)
    s = tab.stages
    need = _needed_stages(tab)
    a, b = tab.a, tab.b

    @wp.func
    def explicit_rk_tangent_step(y: Any, v: Any, h: Any, p: Any):
        k = wp.matrix(shape=(s, 4), dtype=type(h))
        kv = wp.matrix(shape=(s, 4), dtype=type(h))
        for i in range(wp.static(s)):
            if wp.static(need[i]):
                yi = y
                vi = v
                for j in range(wp.static(i)):
                    if wp.static(a[i][j] != 0.0):
                        yi = yi + (h * type(h)(wp.static(a[i][j]))) * k[j]
                        vi = vi + (h * type(h)(wp.static(a[i][j]))) * kv[j]
                fi, ji = rhs_tangent(yi, vi, p)
                k[i] = fi
                kv[i] = ji
        out = y
        outv = v
        for i in range(wp.static(s)):
            if wp.static(b[i] != 0.0):
                out = out + (h * type(h)(wp.static(b[i]))) * k[i]
                outv = outv + (h * type(h)(wp.static(b[i]))) * kv[i]
        return out, outv

    return explicit_rk_tangent_step


@functools.lru_cache(maxsize=None)
def _gauss_tangent_step(model, tab, iterations):
    rhs_tangent, _ = tangent_functions(model)
    s = tab.stages
    a, b = tab.a, tab.b

    @wp.func
    def gauss_legendre_tangent_step(y: Any, v: Any, h: Any, p: Any):
        k = wp.matrix(shape=(s, 4), dtype=type(h))
        kv = wp.matrix(shape=(s, 4), dtype=type(h))
        f0, j0 = rhs_tangent(y, v, p)
        for i in range(wp.static(s)):
            k[i] = f0
            kv[i] = j0
        for _it in range(wp.static(iterations)):
            knew = wp.matrix(shape=(s, 4), dtype=type(h))
            kvnew = wp.matrix(shape=(s, 4), dtype=type(h))
            for i in range(wp.static(s)):
                yi = y
                vi = v
                for j in range(wp.static(s)):
                    yi = yi + (h * type(h)(wp.static(a[i][j]))) * k[j]
                    vi = vi + (h * type(h)(wp.static(a[i][j]))) * kv[j]
                fi, ji = rhs_tangent(yi, vi, p)
                knew[i] = fi
                kvnew[i] = ji
            k = knew
            kv = kvnew
        out = y
        outv = v
        for i in range(wp.static(s)):
            out = out + (h * type(h)(wp.static(b[i]))) * k[i]
            outv = outv + (h * type(h)(wp.static(b[i]))) * kv[i]
        return out, outv

    return gauss_legendre_tangent_step
