"""The Lyapunov-spectrum observer of the advance driver: all 2n exponents of each start.

One pixel = one start (θ1, θ2) of the tile grid (angles in radians, times in the run's time
unit).  The pixel carries the ``spectrum`` system (:mod:`~dpwarp.kernels.pixel_state`): the
state ``y`` (2n components) and a basis of m = 2n tangent vectors ``v_1 … v_m`` (each 2n),
stepped together by the solver with the right-hand side ``(f(y), J(y) v_1, …, J(y) v_m)``.
They start as the unit vectors ``v_j(0) = e_j``.

Benettin's method (Benettin, Galgani, Giorgilli and Strelcyn 1980; Shimada and Nagashima
1979).  After every global accepted step that is a multiple of ``renorm``, and after the
last, the basis is re-orthonormalised by modified Gram–Schmidt, the QR factorisation
``V = Q R`` (``V`` the 2n × m matrix of the vectors as columns), in float64 whatever the
state's precision::

    for j = 1 … m:   r_jj = ‖v_j‖,  q_j = v_j / r_jj,  sum_j += ln r_jj
                     v_k -= (q_j · v_k) q_j   for k = j+1 … m

and the ``v_j`` are replaced by the ``q_j``.  The per-pixel values (float64) are the m sums;
the exponents are ``λ_j = sum_j / T`` (1/time unit), T the integrated time (the host divides:
:class:`dpwarp.map_jobs.LyapunovTile`).

Norm.  ``NORM_OMEGA`` (the default) orthonormalises in the Euclidean norm of (δθ, δω), the
FTLE map's.  ``NORM_CANONICAL`` (two-link systems) in that of (δθ, δp), p = M(θ) ω the
canonical momenta: at each QR every vector is mapped to (δθ, δp) by P = ∂(θ, p)/∂(θ, ω),
orthonormalised there, and mapped back by P⁻¹.  The flow in (θ, p) is symplectic, so its
backward Lyapunov vectors come in symplectic pairs (q_{2n} = ±J q_1) in that Euclidean norm
and Σ λ_j = 0 with no metric term; with the (δθ, δω) norm the sums carry the bounded
end-point terms ln(‖q1‖/‖Ω q1‖) (Ω = PᵀJP) and ln det M(θ), O(1)/T in the residual for
any T.  The exponents are the same for T → ∞ in either norm.

Transient.  A QR at a global step ``index_end ≤ start`` (``LyapunovParams.start``, a multiple
of ``renorm``; 0: none) re-orthonormalises the basis but adds nothing to the sums, so the sums
are those of the steps ``start … n_total`` only, taken from the basis the transient has turned
towards the Lyapunov vectors, and ``T = (n_total − start) h``.  Started from the unit vectors,
column j's sum carries ``ln`` of the projection of ``e_j`` on the expanding directions, a
constant that makes ``λ_j + λ_{2n+1−j}`` an O(1)/T term no longer T removes; after the
transient ``q_{2n}`` is the symplectic partner of ``q_1`` and that term is gone
(docs/lyapunov.md: the measurement).  With ``start = 0`` every QR adds, as before, bit for bit.  The norm is the Euclidean norm of
(δθ1, …, δω_n) in integration units, that of the FTLE map: ``v_1`` is renormalised exactly
as the FTLE map's tangent vector (the same start e_1, the same arithmetic in float64), so
λ1 is the FTLE map's λ for the same T and ``renorm``.

For a Hamiltonian flow the exponents pair, λ_j + λ_{2n+1−j} → 0, two of them vanish (the
flow's direction and the energy's gradient), and Σ λ_j = 0 (phase-space volume: the flow in
(θ, ω) is that of (θ, p) times the bounded Jacobian of p = M(θ) ω).  Finite T leaves a
residual of order 1/T.

Status: ``DONE`` at t_max; ``NONFINITE`` where the state, a tangent vector or an ``r_jj`` is
not finite or an ``r_jj`` is 0 (a basis that lost its rank), as the FTLE map.

Mirror symmetry.  ``f`` is odd, so ``J(−y) = J(y)``: the mirrored start's trajectory is the
bitwise negative of the original and its tangent basis, started from the same e_j, bitwise
the same; the map is exactly symmetric under (θ1, θ2) → (−θ1, −θ2).
"""

import dataclasses
from typing import Any

import warp as wp

from .flip import finite_flag_of
from .observer import Observer, ObserverHooks
from .status import ACTIVE, DONE, NONFINITE


#: ``LyapunovParams.norm``: the Euclidean norm of (δθ, δω), the FTLE map's
NORM_OMEGA = 0
#: ``LyapunovParams.norm``: the Euclidean norm of (δθ, δp), p = M(θ) ω the canonical momenta (n = 2)
NORM_CANONICAL = 1


@wp.struct
class LyapunovParams:
    """Parameters of the spectrum observer: ``renorm`` the QR period (global accepted steps ≥ 1);
    ``start`` the global step (a multiple of ``renorm``, ≥ 0) after which the ln r_jj are summed
    (the transient: QRs at steps ≤ start add nothing); ``norm`` :data:`NORM_OMEGA` or
    :data:`NORM_CANONICAL`, with ``a, b, c`` (float64, integration units) the two-link mass
    matrix's coefficients M = [[a, c cos Δ], [c cos Δ, b]] that the canonical norm reads."""

    renorm: wp.int32
    start: wp.int64
    norm: wp.int32
    a: wp.float64
    b: wp.float64
    c: wp.float64


@wp.func
def _to_canonical(op: LyapunovParams, y: Any, w: Any, j: int):
    """Row ``j`` of ``w`` (a tangent vector (δθ1, δθ2, δω1, δω2), float64) as (δθ, δp):
    δp = M δω + (∂(M ω)/∂θ) δθ, with ∂p1/∂θ = −c sin Δ ω2 (1, −1), ∂p2/∂θ = −c sin Δ ω1 (1, −1)."""
    delta = wp.float64(y[0]) - wp.float64(y[1])
    cc = op.c * wp.cos(delta)
    sn = op.c * wp.sin(delta)
    dd = w[j, 0] - w[j, 1]
    dw1 = w[j, 2]
    dw2 = w[j, 3]
    w[j, 2] = op.a * dw1 + cc * dw2 - sn * wp.float64(y[3]) * dd
    w[j, 3] = cc * dw1 + op.b * dw2 - sn * wp.float64(y[2]) * dd
    return w


@wp.func
def _from_canonical(op: LyapunovParams, y: Any, w: Any, j: int):
    """The inverse of :func:`_to_canonical`: δω = M⁻¹ (δp − (∂(M ω)/∂θ) δθ) (Cramer's rule)."""
    delta = wp.float64(y[0]) - wp.float64(y[1])
    cc = op.c * wp.cos(delta)
    sn = op.c * wp.sin(delta)
    dd = w[j, 0] - w[j, 1]
    r1 = w[j, 2] + sn * wp.float64(y[3]) * dd
    r2 = w[j, 3] + sn * wp.float64(y[2]) * dd
    inv = wp.float64(1.0) / (op.a * op.b - cc * cc)
    w[j, 2] = (op.b * r1 - cc * r2) * inv
    w[j, 3] = (op.a * r2 - cc * r1) * inv
    return w


@wp.func
def _keep(op: LyapunovParams, y: Any, w: Any, j: int):
    """The canonical transforms of a system other than two-link: none (the host refuses the norm)."""
    return w


@wp.func
def _period(op: LyapunovParams):
    return int(op.renorm)


@wp.func
def _finish(op: LyapunovParams, ov: Any, z: Any):
    return ov, DONE


@dataclasses.dataclass(frozen=True)
class LyapunovSpectrum(Observer):
    """All ``dim`` = 2n Lyapunov exponents by the tangent basis and its QR every ``renorm``
    steps; values (dim,) float64: the sums of ln r_jj (see the module docstring)."""

    dim: int = 4

    system = "spectrum"
    Params = LyapunovParams

    @property
    def nv(self) -> int:
        return self.dim

    def build(self, model, scalar, trig, clock):
        d = model.dim
        if d != self.dim:
            raise ValueError(f"the {self.name} observer is built for 2n = {self.dim}, the model has 2n = {d}")
        m = d
        D = d * (1 + m)
        vec = wp.types.vector(D, scalar)
        ovec = wp.types.vector(m, wp.float64)
        basis = wp.types.matrix((m, d), wp.float64)
        finite = finite_flag_of(D)
        # the canonical norm's transforms exist for the two-link systems (2n = 4) only
        to_canonical, from_canonical = (_to_canonical, _from_canonical) if d == 4 else (_keep, _keep)

        @wp.func
        def start(op: LyapunovParams, p: Any, y0: Any):
            z = vec()
            for i in range(wp.static(d)):
                z[i] = scalar(y0[i])
            for j in range(wp.static(m)):
                z[wp.static(d) + j * wp.static(d) + j] = scalar(1.0)
            return z, ovec(), ACTIVE

        @wp.func
        def checkpoint(op: LyapunovParams, ov: Any, z: Any, index: wp.int64, last: bool):
            if finite(z) == 0:
                return ov, z, NONFINITE
            w = basis()
            for j in range(wp.static(m)):
                for i in range(wp.static(d)):
                    w[j, i] = wp.float64(z[wp.static(d) + j * wp.static(d) + i])
            canonical = op.norm == NORM_CANONICAL
            if canonical:
                for j in range(wp.static(m)):
                    w = to_canonical(op, z, w, j)
            o = ov
            ok = bool(True)
            add = index > op.start  # (the transient's QRs turn the basis and sum nothing)
            for j in range(wp.static(m)):
                r2 = wp.float64(0.0)
                for i in range(wp.static(d)):
                    r2 = r2 + w[j, i] * w[j, i]
                r = wp.sqrt(r2)
                if not (wp.isfinite(r) and r > wp.float64(0.0)):
                    ok = False
                if add:
                    o[j] = o[j] + wp.log(r)
                inv = wp.float64(1.0) / r  # (a product with 1/r, as the FTLE map's renormalisation)
                for i in range(wp.static(d)):
                    w[j, i] = w[j, i] * inv
                for k in range(j + 1, wp.static(m)):
                    dot = wp.float64(0.0)
                    for i in range(wp.static(d)):
                        dot = dot + w[j, i] * w[k, i]
                    for i in range(wp.static(d)):
                        w[k, i] = w[k, i] - dot * w[j, i]
            if not ok:
                return ov, z, NONFINITE
            if canonical:
                for j in range(wp.static(m)):
                    w = from_canonical(op, z, w, j)
            zn = vec()
            for i in range(wp.static(d)):
                zn[i] = z[i]
            for j in range(wp.static(m)):
                for i in range(wp.static(d)):
                    zn[wp.static(d) + j * wp.static(d) + i] = scalar(w[j, i])
            return o, zn, ACTIVE

        return ObserverHooks.of(start, _finish, period=_period, checkpoint=checkpoint)


def spectrum_observer(dim: int) -> LyapunovSpectrum:
    """The spectrum observer of a model whose state has ``dim`` = 2n components."""
    return LyapunovSpectrum("lyapunov", dim)
