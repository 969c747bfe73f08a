"""MEGNO observer of the advance driver: the Mean Exponential Growth factor of Nearby Orbits
(Cincotta & Simó 2000), a chaos indicator from one tangent vector.

One pixel = one start (θ1, θ2) of the tile grid; it carries the ``tangent`` system of
:mod:`~dpwarp.kernels.pixel_state` (state and tangent vector δ, 2 × 2n components for n links,
8 for two, the FTLE map's), stepped by the solver's own tangent step.  Times in the run's time unit.

Definitions (δ the tangent vector, δ̇ = J(y) δ, L(t) = ln ‖δ(t)‖, so L' = (δ̇·δ)/(δ·δ))::

    Y(t)   = (2/t) ∫₀ᵗ s L'(s) ds                       the MEGNO
    ⟨Y⟩(t) = (1/t) ∫₀ᵗ Y(s) ds                          its time average (the map's value)

⟨Y⟩ → 2 on quasi-periodic orbits (‖δ‖ grows linearly), → 0 on stable periodic ones
(‖δ‖ bounded), and ⟨Y⟩ ≈ λ t / 2 grows linearly on chaotic ones (‖δ‖ ∝ e^{λt}).

Values (float64, ``ov``)::

    ov[0] = G      Σ ln‖δ‖ at the renormalisations (the FTLE map's ln-growth, same
                   arithmetic: λ = G / t at the end)
    ov[1] = clock  fixed steps: the steps taken k (an integer, t = k · h);
                   adaptive: the time t reached (Σ of the accepted steps h)
    ov[2] = y      ∫₀ᵗ s dL                               (Y = 2 y / t)
    ov[3] = W      ∫₀ᵗ Y ds                               (⟨Y⟩ = W / t)
    ov[4] = Y      Y at the last step

Quadrature, per accepted step t₀ → t₁ = t₀ + h::

    ΔL = ½ ln(‖δ₁‖² / ‖δ₀‖²)                    exact: the step's growth of ln‖δ‖
    y₁ = y₀ + ½ (t₀ + t₁) ΔL                    midpoint in s of ∫ s dL
    Y₁ = 2 y₁ / t₁
    W₁ = W₀ + ½ h (Y₀ + Y₁)                     trapezoid (Y(0) = 0)

ΔL is the exact growth of ln‖δ‖ across the step whatever the renormalisations (they rescale
δ between steps, never inside one), so L is known exactly at every step end.  The rule for
y is the trapezoid rule on A(t) = ∫₀ᵗ L ds in disguise (y = t L − A, and t₁L₁ − t₀L₀ −
½h(L₀ + L₁) = ½(t₀ + t₁)ΔL), so both integrals are composite trapezoid rules: second
order, error −h²/12 · f'' per unit time.  With fixed steps the Euler–Maclaurin formula
makes the whole error a boundary term, h²/12 · (f'(t) − f'(0)) + O(h⁴), which does not
grow with t: Y is off by at most h²/6 · |L'(t) − L'(0)| / t and ⟨Y⟩ by the same order
(≲ 1e-5 at h = 0.01, where |L'| ≤ 10, after one time unit; the tests compare with an
independent SciPy integration).  A higher order needs L' at the step ends: one more
tangent right-hand side a step (a quarter more work for RK4), for an error already far
below the solver's own.  With adaptive steps the error per unit time is h²/12 · L'' at the
local step (no cancellation), still far below the regular/chaotic divide (⟨Y⟩ = 2 against
λt/2).

Everything is per accepted step and stored in float64 between launches, so the values
never depend on how the run is cut into launches; the renormalisation (every ``renorm``
accepted steps and after the last, as the FTLE observer) is keyed to the global step
index.  A non-finite state or ΔL ends the pixel with ``NONFINITE``; else ``DONE``.

Mirror symmetry: the mirrored start's trajectory is the bitwise negative and its tangent
vector bitwise the same (see :mod:`~dpwarp.kernels.sensitivity`), so every value is.
"""

from typing import Any

import warp as wp

from .observer import Observer, ObserverHooks
from .sensitivity import SensitivityParams, finish_done, parts_of, renorm_period, tangent_renormalise, tangent_start
from .status import ACTIVE, NONFINITE

#: the components of the values, as the host reads them (see the module docstring)
GROWTH, CLOCK, Y_INTEGRAL, Y_MEAN_INTEGRAL, Y_LAST = range(5)

# ln x without a library call, for the CPU's SIMD lanes: the driver's vectorised inner loop
# must hold no call (a call to libm's log there keeps clang from packing the lanes: the MEGNO
# map ran at about half the FTLE map's speed with it on the 2-core CPU).  fdlibm's e_log.c
# kernel: x = 2^k · m with m ∈ [√2/2, √2) read from the bits, f = m − 1, s = f / (2 + f),
# ln(1 + f) = f − f²/2 + s (f²/2 + R(s²)) with fdlibm's degree-14 minimax R (error < 2^-58.45),
# ln 2 in two parts; < 1 ulp.  Selects only, no branch.  x outside [DBL_MIN, DBL_MAX] (0, a
# subnormal, negative, inf, NaN) gives NaN (the observer's non-finite test then ends the pixel).
# CUDA: the device's own log (a device function, not a library call).
_LOG_FREE = """
#if defined(__CUDA_ARCH__)
    return ::log(x);
#else
    unsigned long long b;
    __builtin_memcpy(&b, &x, 8);
    long long k = (long long)((b >> 52) & 0x7ffULL) - 1023;
    unsigned long long mb = (b & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL;
    double m;
    __builtin_memcpy(&m, &mb, 8);
    const bool up = m > 1.41421356237309504880;
    m = up ? 0.5 * m : m;
    const double dk = (double)(up ? k + 1 : k);
    const double f = m - 1.0;
    const double s = f / (2.0 + f);
    const double z = s * s;
    const double w = z * z;
    const double t1 = w * (3.999999999940941908e-01 + w * (2.222219843214978396e-01 + w * 1.531383769920937332e-01));
    const double t2 = z * (6.666666666666735130e-01 + w * (2.857142874366239149e-01
                      + w * (1.818357216161805012e-01 + w * 1.479819860511658591e-01)));
    const double r = t2 + t1;
    const double hfsq = 0.5 * f * f;
    const double v = dk * 6.93147180369123816490e-01 - ((hfsq - (s * (hfsq + r) + dk * 1.90821492927058770002e-10)) - f);
    const bool ok = x >= 2.2250738585072014e-308 && x <= 1.7976931348623157e308;
    return ok ? v : __builtin_nan("");
#endif
"""


@wp.func_native(_LOG_FREE)
def log_free(x: wp.float64) -> wp.float64:
    """ln x (float64) without a library call or a branch on the CPU (see above); NaN outside
    [DBL_MIN, DBL_MAX]."""
    ...


class MEGNO(Observer):
    """MEGNO by the tangent equations; values in the module docstring, δ(0) = δθ1 (unit)."""

    system = "tangent"
    nv = 5
    Params = SensitivityParams

    def build(self, model, scalar, trig, clock):
        ovec = wp.types.vector(5, wp.float64)
        adaptive = clock.adaptive
        P = parts_of(model.dim)
        first, second, finite = P.first, P.second, P.finite

        @wp.func(inline=True)
        def observe(op: SensitivityParams, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
            v0 = second(z0)
            v1 = second(z1)
            n0 = wp.float64(wp.dot(v0, v0))
            n1 = wp.float64(wp.dot(v1, v1))
            half = wp.float64(0.5)
            dl = half * log_free(n1 / n0)
            hd = wp.float64(h)
            t0 = ov[1]
            t1 = t0 + hd
            c1 = t1
            if wp.static(not adaptive):  # the clock counts steps: t = k h exactly as the driver's
                c1 = ov[1] + wp.float64(1.0)
                t0 = ov[1] * hd
                t1 = c1 * hd
            y1 = ov[2] + half * (t0 + t1) * dl
            big_y = wp.float64(2.0) * y1 / t1
            w1 = ov[3] + half * (t1 - t0) * (ov[4] + big_y)
            fin = wp.where(dl * wp.float64(0.0) == wp.float64(0.0), 1, 0) & finite(first(z1))
            return ovec(ov[0], c1, y1, w1, big_y), wp.where(fin != 0, ACTIVE, NONFINITE)

        return ObserverHooks.of(tangent_start(scalar, model.dim, 5), finish_done, observe=observe,
                                period=renorm_period, checkpoint=tangent_renormalise(scalar, model.dim))


MEGNO_OBSERVER = MEGNO("megno")
