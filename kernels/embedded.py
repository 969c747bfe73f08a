"""Embedded Runge–Kutta pairs: a validated tableau, its error estimate, its dense output, and
the PI step-size controller that together give per-pendulum adaptive steps (the solvers made
of them are in :mod:`~dpwarp.kernels.solvers`).

One step of an embedded pair from ``(t, y)`` with step ``h`` (time units) computes the
stages ``k_i = f(y + h Σ_j a_ij k_j)`` and two answers from the same stages: the
propagated solution ``y1 = y + h Σ b_i k_i`` (order p) and an error estimate
``err_vec = h Σ e_i k_i`` (the difference to a lower-order solution).  With Hairer's
RMS norm (Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.4)::

    sc_j = atol + rtol · max(|y_j|, |y1_j|)      err = sqrt( (1/4) Σ_j (err_vec_j / sc_j)² )

the step is accepted when ``err ≤ 1`` and the next step is ``h · fac`` with the
PI controller (Hairer §IV.2 / Gustafsson)::

    fac = clamp(safety · err^(−α) · err_prev^β, min_factor, max_factor),   α = 1/(q+1) − 0.75 β

(``q`` the estimator's order, ``err_prev`` the last accepted ``err``, at least 1e-4; the
kernels carry squared norms, which needs no square root); after
a rejection the factor is at most 1 until the next accepted step.  β = 0 is the plain
I-controller of SciPy's ``solve_ivp``.  A proposed step below ``h_min`` (after an accepted
or a rejected step; not the last step, clipped to ``t_max``) ends the pendulum with status
``STEP_LIMIT``: the tolerance needs steps shorter than the run allows.
A non-finite trial state counts as ``err = ∞`` (rejected, step shrunk): a step that blew
up was too long, not the pendulum wrong.

Both pairs are FSAL (first same as last: the last stage is ``f(y1)``, the next step's
first stage), so an attempted step costs ``stages − 1`` right-hand-side evaluations.

* :data:`DOPRI54_TABLEAU`: Dormand–Prince RK5(4)7M (6 evaluations per step) with Shampine's
  4th-order dense output (SciPy's RK45 interpolant).
* :data:`DOP853_TABLEAU`: Dormand–Prince 8(5,3) (12 evaluations per step; Hairer's error estimate
  mixes the 5th- and 3rd-order estimates so that it scales as h⁸), with the 7th-order
  dense output that needs 3 more evaluations, paid only on the step where an event (the
  flip) is located.  Chosen over a Verner 8(7) pair because it is the reference the tests
  trust (SciPy's DOP853, Hairer's code) and its coefficients, error estimator and dense
  output are published together and installed here to check against, digit for digit.

The device functions are generic in the scalar type (float32/float64, one source) and are
built from a model right-hand side ``rhs(y, p)`` like the fixed steps of
:mod:`~dpwarp.kernels.integrators`: :func:`build_attempt` gives
``attempt(y, f0, h, p, rtol, atol) -> (y1, f1, err)``, :func:`build_dense` the
dense-output coefficients of an accepted step, which :func:`make_dense_eval` evaluates.
"""


import dataclasses
import functools
import math
from typing import Any

import warp as wp

from . import dop853_coefficients as _d853

_TOL = 1e-12


def _quadrature_defect(w, c, k):
    """``Σ w_i c_i^(k−1) − 1/k`` (zero when the weights integrate t^(k−1) exactly)."""
    return math.fsum(wi * ci ** (k - 1) for wi, ci in zip(w, c)) - 1.0 / k


@dataclasses.dataclass(frozen=True)
class EmbeddedTableau:
    """Coefficients of an explicit embedded pair with dense output, checked on creation.

    ``a`` s×s strictly lower triangular, ``b`` and ``c`` length s: the propagated
    solution (order ``order``).  ``fsal``: the last stage is evaluated at ``y1`` (its
    ``a`` row equals ``b``, ``c = 1``).  ``errors``: one or two weight vectors ``e``
    (length s) with ``err_vec = h Σ e_i k_i``; two means Hairer's DOP853 combination
    ``err = ‖e5‖² / sqrt(‖e5‖² + 0.01 ‖e3‖²)`` (first vector e5).  ``error_order``: the
    estimate behaves as h^(error_order+1) (the controller's exponent).

    Dense output: ``dense_a``/``dense_c`` are extra stages (rows of length s + their
    index) evaluated after an accepted step, ``dense_rows`` the weight vectors F_0…F_m over
    all s + extra stages, and the interpolant at x = (t − t0)/h ∈ [0, 1] is::

        y(x) = y0 + h · m_0(x)(F_0 + m_1(x)(F_1 + … + m_m(x) F_m))

    with ``m_j(x) = x`` (``dense_alternating=False``: monomials) or ``x`` for even and
    ``1 − x`` for odd j (Hairer's form).  Checks: shapes, explicitness, row sums = c,
    the quadrature conditions Σ b_i c_i^(k−1) = 1/k for k ≤ order, of ``b − e`` for k ≤
    the embedded order(s), Σ e = 0, y(1) = y1, and of the dense weights at
    x ∈ {0.3, 0.7} for k ≤ ``dense_order`` (to 1e-12).
    """

    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]
    order: int
    errors: tuple[tuple[float, ...], ...]
    embedded_orders: tuple[int, ...]
    error_order: int
    dense_a: tuple[tuple[float, ...], ...]
    dense_c: tuple[float, ...]
    dense_rows: tuple[tuple[float, ...], ...]
    dense_alternating: bool
    dense_order: int
    fsal: bool = True

    def __post_init__(self):
        s = len(self.b)
        if s == 0 or len(self.c) != s or len(self.a) != s or any(len(r) != s for r in self.a):
            raise ValueError(f"tableau shapes disagree: a is {len(self.a)} rows, b has {s}, c has {len(self.c)}")
        for i, (row, ci) in enumerate(zip(self.a, self.c)):
            if any(row[j] != 0.0 for j in range(i, s)):
                raise ValueError(f"embedded pair must be explicit: a[{i}][j] nonzero for j >= {i}")
            if abs(math.fsum(row) - ci) > _TOL:
                raise ValueError(f"tableau row {i} sums to {math.fsum(row)!r}, but c[{i}] = {ci!r}")
        for k in range(1, self.order + 1):
            if abs(_quadrature_defect(self.b, self.c, k)) > _TOL:
                raise ValueError(f"weights b fail the order-{k} quadrature condition")
        if self.fsal and (tuple(self.a[-1]) != tuple(self.b) or self.c[-1] != 1.0):
            raise ValueError("FSAL pair: the last row of a must equal b and c[-1] must be 1")
        if len(self.errors) not in (1, 2) or len(self.embedded_orders) != len(self.errors):
            raise ValueError("one or two error weight vectors, each with its embedded order")
        for e, q in zip(self.errors, self.embedded_orders):
            if len(e) != s:
                raise ValueError(f"error weights have length {len(e)}, expected {s}")
            if abs(math.fsum(e)) > _TOL:
                raise ValueError("error weights must sum to 0 (both solutions consistent)")
            low = [bi - ei for bi, ei in zip(self.b, e)]
            for k in range(1, q + 1):
                if abs(_quadrature_defect(low, self.c, k)) > _TOL:
                    raise ValueError(f"embedded weights b − e fail the order-{k} quadrature condition")
        n = s + len(self.dense_c)
        if len(self.dense_a) != len(self.dense_c) or any(len(r) != n for r in self.dense_a):
            raise ValueError("dense-output stages: rows of length s + extra stages, one per c")
        for i, (row, ci) in enumerate(zip(self.dense_a, self.dense_c)):
            if any(row[j] != 0.0 for j in range(s + i, n)) or abs(math.fsum(row) - ci) > _TOL:
                raise ValueError(f"dense-output stage {i} is not explicit or its row does not sum to c")
        if not self.dense_rows or any(len(r) != n for r in self.dense_rows):
            raise ValueError("dense_rows: weight vectors over every stage")
        cc = self.c + self.dense_c
        if max(abs(w - bi) for w, bi in zip(self.dense_weights(1.0), self.b + (0.0,) * len(self.dense_c))) > _TOL:
            raise ValueError("dense output does not reach y1 at x = 1")
        for x in (0.3, 0.7):
            w = self.dense_weights(x)
            for k in range(1, self.dense_order + 1):
                if abs(math.fsum(wi * ci ** (k - 1) for wi, ci in zip(w, cc)) - x**k / k) > _TOL:
                    raise ValueError(f"dense output fails the order-{k} quadrature condition at x = {x}")
        if self.error_order < 1 or self.dense_order < 1:
            raise ValueError("orders must be at least 1")

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def dense_stages(self) -> int:
        return len(self.dense_c)

    def dense_weights(self, x: float) -> list[float]:
        """Weights w_i(x) with ``y(x) = y0 + h Σ w_i k_i`` (host, for checks)."""
        n = self.stages + self.dense_stages
        m = len(self.dense_rows)
        mult = [x if (not self.dense_alternating or j % 2 == 0) else 1.0 - x for j in range(m)]
        u = list(self.dense_rows[-1])
        for j in range(m - 1, 0, -1):
            u = [self.dense_rows[j - 1][i] + mult[j] * u[i] for i in range(n)]
        return [mult[0] * ui for ui in u]


def _rows(entries: dict, n_rows: int, n_cols: int, row0: int = 0):
    return tuple(tuple(float(entries.get((row0 + i, j), 0.0)) for j in range(n_cols)) for i in range(n_rows))


def _dopri54() -> EmbeddedTableau:
    a = (
        (0.0,) * 7,
        (1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0, 0.0),
        (44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0, 0.0),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0, 0.0),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0, 0.0),
        (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0),
    )
    # e = b − b̂ (Dormand & Prince 1980); P: Shampine's (1986) 4th-order interpolant in
    # monomials x, x², x³, x⁴, with its optimal c6 (the numbers of SciPy's RK45.P)
    e = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
    p = (
        (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
        (0.0, 0.0, 0.0, 0.0),
        (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
        (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
        (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632),
        (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
        (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423),
    )
    return EmbeddedTableau(
        a=a, b=a[6], c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0), order=5,
        errors=(e,), embedded_orders=(4,), error_order=4,
        dense_a=(), dense_c=(), dense_rows=tuple(tuple(p[i][j] for i in range(7)) for j in range(4)),
        dense_alternating=False, dense_order=4,
    )


def _dop853() -> EmbeddedTableau:
    s, n = 13, 16  # 12 stages + f(y1); 3 more for the dense output
    A = _rows(_d853.A_ENTRIES, n, n)
    a = tuple(row[:s] for row in A[:s])
    b = a[12]
    e5 = tuple(float(_d853.E5_ENTRIES.get(i, 0.0)) for i in range(s))
    e3 = tuple(b[i] - float(_d853.E3_SUBTRACT.get(i, 0.0)) for i in range(s))
    # F_0 = Δy = hΣ b k,  F_1 = h k_0 − Δy,  F_2 = 2Δy − h(k_0 + k_12),  F_3…6 = h D k
    bx = b + (0.0,) * 3
    unit = lambda i: tuple(1.0 if j == i else 0.0 for j in range(n))  # noqa: E731
    f1 = tuple(u - v for u, v in zip(unit(0), bx))
    f2 = tuple(2.0 * v - u - w for v, u, w in zip(bx, unit(0), unit(12)))
    return EmbeddedTableau(
        a=a, b=b, c=tuple(_d853.C[:s]), order=8,
        errors=(e5, e3), embedded_orders=(5, 3), error_order=7,
        dense_a=A[s:], dense_c=tuple(_d853.C[s:]),
        dense_rows=(bx, f1, f2) + _rows(_d853.D_ENTRIES, 4, n),
        dense_alternating=True, dense_order=7,
    )


DOPRI54_TABLEAU = _dopri54()
DOP853_TABLEAU = _dop853()


@wp.struct
class StepControl:
    """Run-time settings of the adaptive step (float64; kernels cast to their scalar).

    ``rtol``/``atol`` (state units: radians, radians per time unit), the controller's
    ``safety``, ``min_factor``, ``max_factor``, exponents ``alpha``/``beta`` (see the
    module docstring), ``h_min`` (time units: a smaller step ends the pendulum with
    ``STEP_LIMIT``) and ``h_max`` (time units, the longest step).
    """

    rtol: wp.float64
    atol: wp.float64
    safety: wp.float64
    min_factor: wp.float64
    max_factor: wp.float64
    alpha: wp.float64
    beta: wp.float64
    h_min: wp.float64
    h_max: wp.float64


@dataclasses.dataclass(frozen=True)
class StepController:
    """Host value of the PI step-size controller (see the module docstring): the step
    controller of the adaptive solvers (:mod:`~dpwarp.kernels.solvers`; the constant step is
    :data:`~dpwarp.kernels.solvers.CONSTANT`).

    ``beta = 0`` is the I-controller (SciPy's); Hairer's codes use 0.04 (DOPRI5) and 0
    (DOP853), with factor limits [0.2, 10] and [0.333, 6].  Its device side is
    :func:`propose_step`, which reads the :class:`StepControl` that :meth:`settings` makes.
    """

    #: the step follows the error estimate (the constant step's is False)
    adaptive = True
    name = "pi"

    safety: float = 0.9
    min_factor: float = 0.2
    max_factor: float = 10.0
    beta: float = 0.0

    def __post_init__(self):
        if not 0.0 < self.safety <= 1.0:
            raise ValueError(f"safety must be in (0, 1], got {self.safety}")
        if not 0.0 < self.min_factor < 1.0 < self.max_factor:
            raise ValueError("need 0 < min_factor < 1 < max_factor")
        if not 0.0 <= self.beta < 0.2:
            raise ValueError(f"beta must be in [0, 0.2), got {self.beta}")

    def settings(self, error_order: int, rtol: float, atol: float, h_min: float, h_max: float) -> StepControl:
        """The kernels' :class:`StepControl` for a pair whose error estimate behaves as
        h^(error_order+1), with tolerances ``rtol`` / ``atol`` (state units) and steps within
        [``h_min``, ``h_max``] (time units); raises ValueError for a value out of its domain."""
        for name, v in (("rtol", rtol), ("atol", atol), ("h_max", h_max)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(h_min) and 0.0 <= h_min < h_max):
            raise ValueError(f"h_min must be in [0, h_max), got {h_min!r}")
        s = StepControl()
        s.rtol, s.atol = float(rtol), float(atol)
        s.safety, s.min_factor, s.max_factor = self.safety, self.min_factor, self.max_factor
        s.alpha = 1.0 / (error_order + 1) - 0.75 * self.beta
        s.beta = self.beta
        s.h_min, s.h_max = float(h_min), float(h_max)
        return s


@functools.lru_cache(maxsize=None)
def _rms_scaled_of(width: int):
    """``rms_scaled(ev, y0, y1, rtol, atol, j0)``: ``Σ_j (ev_j / (atol + rtol·max(|y0_j|, |y1_j|)))²``
    over the ``width`` components ``j0 … j0 + width − 1`` (one pendulum of a system's state, 2n
    components; not yet divided by ``width``)."""

    @wp.func(inline=True)
    def rms_scaled(ev: Any, y0: Any, y1: Any, rtol: Any, atol: Any, j0: int):
        acc = type(rtol)(0.0)
        for j in range(wp.static(width)):
            sc = atol + rtol * wp.max(wp.abs(y0[j0 + j]), wp.abs(y1[j0 + j]))
            q = ev[j0 + j] / sc
            acc = acc + q * q
        return acc

    return rms_scaled


@functools.lru_cache(maxsize=None)
def _build_stages(tab: EmbeddedTableau, rhs, dim: int = 4):
    """``stages(y, f0, h, p) -> k`` (s × dim matrix; k[0] = f0, k[s−1] = f(y1) for FSAL pairs).

    For an FSAL pair the last stage's argument *is* y1 (same sums in the same order), so
    that ``f1`` is exactly ``rhs(y1)``.
    """
    s = tab.stages
    a = tab.a

    @wp.func(inline=True)
    def stages(y: Any, f0: Any, h: Any, p: Any):
        k = wp.matrix(shape=(s, dim), dtype=type(h))
        k[0] = f0
        for i in range(1, wp.static(s)):
            yi = y
            for j in range(wp.static(i)):
                if wp.static(a[i][j] != 0.0):
                    yi = yi + (h * type(h)(wp.static(a[i][j]))) * k[j]
            k[i] = rhs(yi, p)
        return k

    return stages


@functools.lru_cache(maxsize=None)
def build_attempt(tab: EmbeddedTableau, rhs, dim: int = 4, groups: int = 1, width: int = 4):
    """``@wp.func attempt(y, f0, h, p, rtol, atol) -> (y1, f1, err2)`` of the pair ``tab`` for
    ``rhs(y, p)`` on states of ``dim`` components.

    ``f0 = rhs(y, p)``; ``y1`` the propagated solution, ``f1 = rhs(y1, p)`` (FSAL),
    ``err2`` the *square* of the scaled error norm (accept when ≤ 1; +inf when a
    controlled component of ``y1`` is not finite): no square root, so the CPU lanes stay
    free of calls.  Hairer's RMS over each of the first ``groups`` pendulums (``width`` = 2n
    components each: 0–3, 4–7 for two links), the largest; later components (a tangent
    vector) are not controlled.
    """
    _rms_scaled = _rms_scaled_of(width)
    s = tab.stages
    b = tab.b
    fsal = tab.fsal
    errors = tab.errors
    two = len(errors) == 2
    e0 = errors[0]
    e1 = errors[1] if two else errors[0]
    stages = _build_stages(tab, rhs, dim)

    @wp.func(inline=True)
    def attempt(y: Any, f0: Any, h: Any, p: Any, rtol: Any, atol: Any):
        k = stages(y, f0, h, p)
        zero = type(h)(0.0)
        y1 = y
        for i in range(wp.static(s)):
            if wp.static(b[i] != 0.0):
                y1 = y1 + (h * type(h)(wp.static(b[i]))) * k[i]
        f1 = k[wp.static(s - 1)]
        if wp.static(not fsal):
            f1 = rhs(y1, p)
        ev = type(y)()
        for i in range(wp.static(s)):
            if wp.static(e0[i] != 0.0):
                ev = ev + type(h)(wp.static(e0[i])) * k[i]
        ev3 = type(y)()
        if wp.static(two):
            for i in range(wp.static(s)):
                if wp.static(e1[i] != 0.0):
                    ev3 = ev3 + type(h)(wp.static(e1[i])) * k[i]
        err = zero
        for g in range(wp.static(groups)):  # each controlled pendulum; the step must satisfy all
            e = zero
            if wp.static(two):
                # Hairer's DOP853 estimate: e5 (order 5) damped by e3 (order 3) so that the
                # result behaves as h⁸; |h| ‖e5‖² / sqrt(4 (‖e5‖² + 0.01 ‖e3‖²))
                n5 = _rms_scaled(ev, y, y1, rtol, atol, wp.static(width) * g)
                n3 = _rms_scaled(ev3, y, y1, rtol, atol, wp.static(width) * g)
                den = n5 + type(h)(0.01) * n3
                e = wp.where(den > zero, h * h * n5 * n5 / (type(h)(wp.static(float(width))) * den), zero)
            else:
                e = h * h * _rms_scaled(ev, y, y1, rtol, atol, wp.static(width) * g) * type(h)(wp.static(1.0 / width))
            err = wp.max(err, e)
        # selects, no branch (the CPU lanes inline this); x·0 is 0 for finite x, NaN otherwise;
        # over the controlled components (a tangent vector's overflow is the observer's business)
        chk = err * zero
        for j in range(wp.static(width * groups)):
            chk = chk + y1[j] * zero
        fin = chk == zero
        return y1, f1, wp.where(fin, err, type(h)(wp.inf))

    return attempt


@functools.lru_cache(maxsize=None)
def build_dense(tab: EmbeddedTableau, rhs, dim: int = 4):
    """``@wp.func dense(y, f0, h, p) -> F`` (matrix ``len(tab.dense_rows)`` × dim): the
    interpolant of the step ``y → y1`` of length ``h``; evaluate with :func:`make_dense_eval`.
    Recomputes the step's stages (same code as the attempt, so the same values: ``stages − 1``
    rhs evaluations) and the extra dense stages (``tab.dense_stages``)."""
    s = tab.stages
    n = s + tab.dense_stages
    da = tab.dense_a
    rows = tab.dense_rows
    m = len(rows)
    stages = _build_stages(tab, rhs, dim)

    @wp.func
    def dense(y: Any, f0: Any, h: Any, p: Any):
        k = stages(y, f0, h, p)
        kx = wp.matrix(shape=(n, dim), dtype=type(h))
        for i in range(wp.static(s)):
            kx[i] = k[i]
        for i in range(wp.static(n - s)):
            yi = y
            for j in range(wp.static(s + i)):
                if wp.static(da[i][j] != 0.0):
                    yi = yi + (h * type(h)(wp.static(da[i][j]))) * kx[j]
            kx[wp.static(s) + i] = rhs(yi, p)
        F = wp.matrix(shape=(m, dim), dtype=type(h))
        for r in range(wp.static(m)):
            acc = type(y)()
            for i in range(wp.static(n)):
                if wp.static(rows[r][i] != 0.0):
                    acc = acc + type(h)(wp.static(rows[r][i])) * kx[i]
            F[r] = h * acc
        return F

    return dense


@functools.lru_cache(maxsize=None)
def make_dense_eval(alternating: bool, m: int):
    """``dense_eval(F, x) -> (Δy, dΔy/dx)``: the interpolant ``y(x) − y0`` of :func:`build_dense`
    and its derivative in x (multiply by 1/h for d/dt), at x ∈ [0, 1]."""

    @wp.func
    def dense_eval(F: Any, x: Any):
        one = type(x)(1.0)
        u = F[wp.static(m - 1)]
        du = type(u)()
        for jj in range(wp.static(m - 1)):
            j = wp.static(m - 1) - jj  # m−1 … 1
            mj = x
            dmj = one
            if wp.static(alternating):
                if j % 2 == 1:
                    mj = one - x
                    dmj = -one
            du = dmj * u + mj * du
            u = F[j - 1] + mj * u
        return x * u, u + x * du

    return dense_eval


def dense_eval_for(pair):
    """:func:`make_dense_eval` of an adaptive solver (anything with an :class:`EmbeddedTableau` as ``tableau``)."""
    return make_dense_eval(pair.tableau.dense_alternating, len(pair.tableau.dense_rows))


@functools.lru_cache(maxsize=None)
def make_dense_crossing(dense_eval):
    """``@wp.func dense_crossing(F, th0, q, target) -> x``: the fraction x ∈ [0, 1] of a step
    where component ``q`` of the dense output ``F`` (start value ``th0``) reaches ``target``,
    which lies between its values at x = 0 and 1; safeguarded Newton (16 iterations)."""

    @wp.func
    def dense_crossing(F: Any, th0: Any, q: int, target: Any):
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
def _rms_of(width: int):
    """``rms(v, sc)``: the RMS of ``v_j / sc_j`` over the first ``width`` components."""

    @wp.func
    def rms(v: Any, sc: Any):
        acc = type(v[0])(0.0)
        for j in range(wp.static(width)):
            q = v[j] / sc[j]
            acc = acc + q * q
        return wp.sqrt(acc * type(v[0])(wp.static(1.0 / width)))

    return rms


@functools.lru_cache(maxsize=None)
def build_initial_step(error_order: int, rhs, width: int = 4):
    """``@wp.func initial_step(y, f0, p, rtol, atol, t_span) -> h0`` (time units) for a pair whose
    error estimate behaves as h^(error_order+1): Hairer's / SciPy's rule, one rhs evaluation,
    on one pendulum's state of ``width`` (2n) components."""
    inv = 1.0 / (error_order + 1)
    _rms4 = _rms_of(width)

    @wp.func
    def initial_step(y: Any, f0: Any, p: Any, rtol: Any, atol: Any, t_span: Any):
        # Hairer, Nørsett & Wanner §II.4 as in SciPy's select_initial_step
        sc = type(y)()
        for j in range(wp.static(width)):
            sc[j] = atol + wp.abs(y[j]) * rtol
        d0 = _rms4(y, sc)
        d1 = _rms4(f0, sc)
        h0 = type(rtol)(1e-6)
        if not (d0 < type(rtol)(1e-5) or d1 < type(rtol)(1e-5)):
            h0 = type(rtol)(0.01) * d0 / d1
        h0 = wp.min(h0, t_span)
        f1 = rhs(y + h0 * f0, p)
        d2 = _rms4(f1 - f0, sc) / h0
        h1 = wp.max(type(rtol)(1e-6), h0 * type(rtol)(1e-3))
        if not (d1 <= type(rtol)(1e-15) and d2 <= type(rtol)(1e-15)):
            h1 = wp.pow(type(rtol)(0.01) / wp.max(d1, d2), type(rtol)(wp.static(inv)))
        return wp.min(wp.min(type(rtol)(100.0) * h0, h1), t_span)

    return initial_step


_SH = (64.0, 32.0, 16.0, 8.0, 4.0, 2.0, 1.0)
_ATANH = tuple(1.0 / (2 * j + 1) for j in range(9, -1, -1))  # 1/19 … 1/1
_TAYLOR = tuple(1.0 / math.factorial(15 - i) for i in range(16))  # 1/15! … 1/0!


@wp.func(inline=True)
def log2_positive(x: Any):
    """log2 x for x > 0, clamped to [1e-30, 1e30], in plain arithmetic and selects (no call,
    no branch: vectorisable).  Binary range reduction to m ∈ [1/2, 2), then
    ln m = 2 atanh((m − 1)/(m + 1)) by its series to u²¹ (relative error < 1e-11)."""
    m = wp.clamp(x, type(x)(1e-30), type(x)(1e30))
    e = type(x)(0.0)
    for k in range(7):
        sh = type(x)(wp.static(_SH[k]))
        big = type(x)(wp.static(2.0 ** _SH[k]))
        inv = type(x)(wp.static(2.0 ** -_SH[k]))
        up = m >= big
        m = wp.where(up, m * inv, m)
        e = wp.where(up, e + sh, e)
        dn = m < inv
        m = wp.where(dn, m * big, m)
        e = wp.where(dn, e - sh, e)
    u = (m - type(x)(1.0)) / (m + type(x)(1.0))
    u2 = u * u
    acc = type(x)(wp.static(1.0 / 21.0))
    for j in range(10):
        acc = acc * u2 + type(x)(wp.static(_ATANH[j]))
    return e + type(x)(wp.static(2.0 / math.log(2.0))) * u * acc


@wp.func(inline=True)
def exp2_bounded(z: Any):
    """2^z for |z| < 64 in plain arithmetic and selects (no call, no branch): binary
    reduction to |w| < 1, then exp(w ln 2) by Taylor to degree 16 (relative error < 1e-14)."""
    w = wp.clamp(z, type(z)(-63.0), type(z)(63.0))
    r = type(z)(1.0)
    for k in range(6):
        sh = type(z)(wp.static(_SH[k + 1]))
        big = type(z)(wp.static(2.0 ** _SH[k + 1]))
        inv = type(z)(wp.static(2.0 ** -_SH[k + 1]))
        up = w >= sh
        w = wp.where(up, w - sh, w)
        r = wp.where(up, r * big, r)
        dn = w <= -sh
        w = wp.where(dn, w + sh, w)
        r = wp.where(dn, r * inv, r)
    x = w * type(z)(wp.static(math.log(2.0)))
    acc = type(z)(wp.static(1.0 / math.factorial(16)))
    for j in range(16):
        acc = acc * x + type(z)(wp.static(_TAYLOR[j]))
    return r * acc


@wp.func(inline=True)
def propose_step(h: Any, err2: Any, err_prev2: Any, rejected: bool, ctl: StepControl):
    """``(accept, h_next, err_prev2_next)`` after a trial step of ``h`` whose squared error
    norm is ``err2`` (``err_prev2``: the last accepted one, the PI memory).

    Accept when err ≤ 1; the factor is ``safety · err^(−α) · err_prev^β`` clamped to
    [min_factor, max_factor] (``max_factor`` at err = 0, at most 1 right after a rejection,
    ``min_factor`` when err is not finite), and the step is capped at ``h_max``.  Selects
    only, with :func:`log2_positive` / :func:`exp2_bounded` for the powers (Warp's pow is a
    library call, which keeps clang from vectorising the CPU lanes).
    """
    one = type(h)(1.0)
    accept = err2 <= one
    lo = type(h)(ctl.min_factor)
    hi = type(h)(ctl.max_factor)
    half = type(h)(0.5)
    z = -half * type(h)(ctl.alpha) * log2_positive(err2) + half * type(h)(ctl.beta) * log2_positive(err_prev2)
    fac = wp.clamp(type(h)(ctl.safety) * exp2_bounded(z), lo, hi)
    fac = wp.where(err2 > type(h)(0.0), fac, hi)
    fac = wp.where(err2 <= type(h)(1e30), fac, lo)  # inf or NaN
    fac = wp.where(accept, wp.where(rejected, wp.min(fac, one), fac), fac)
    e_next = wp.where(accept, wp.max(err2, type(h)(1e-8)), err_prev2)
    return accept, wp.min(h * fac, type(h)(ctl.h_max)), e_next


SCIPY_CONTROLLER = StepController(0.9, 0.2, 10.0, 0.0)
"""The controller of SciPy's ``solve_ivp`` (RK45, DOP853): same steps as SciPy up to rounding."""
