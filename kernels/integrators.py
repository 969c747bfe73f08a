"""Fixed-step Runge–Kutta: a frozen, validated Butcher tableau and the device step built from it.

The builders turn a model's right-hand side ``rhs(y, p) -> dy/dt`` (see
:mod:`dpwarp.kernels.models`) into a ``@wp.func step(y, h, p) -> y_next`` that
advances one pendulum by one step of ``h`` time units.  The step is generic in the
scalar type (float32 / float64): one source for both.

* :func:`build_explicit` unrolls an explicit tableau at code-generation time
  (``wp.static``), dropping zero coefficients and stages whose slope nothing uses, so
  classic RK4 compiles to the same arithmetic as a hand-written RK4.  Any value with
  ``a``, ``b`` (and ``stages``) will do: a :class:`ButcherTableau` or an embedded pair's
  :class:`~dpwarp.kernels.embedded.EmbeddedTableau` (its propagated solution at a constant step).
* :func:`build_gauss` is the implicit, symplectic s-stage Gauss–Legendre collocation
  method (order 2s); its stage equations are solved by a fixed number of fixed-point
  sweeps (converges for ``h · ‖∂f/∂y‖ < 1``).

The builders are generic in the state length (``dim``): the tangent (variational)
step is the same tableau applied to the 8-vector ``(y, v)`` with the right-hand side
``(f(y), J(y) v)`` (:func:`~dpwarp.kernels.models.coefficient_rhs_tangent`).  For an
explicit tableau, and for the fixed number of fixed-point sweeps of the Gauss–Legendre
method, that is exactly the derivative of the numerical step map (differentiation
commutes with the stages), and its ``y`` part is the plain step's arithmetic.

The solvers built on these steps, and their registry, are in :mod:`~dpwarp.kernels.solvers`.
"""


import dataclasses
import functools
import math
from typing import Any

import warp as wp

_TOL = 1e-14

# Registers per thread of a fixed-step solver's CUDA map kernels (``__maxnreg__``): uncapped,
# ptxas gave them 138-248 and one 256-thread block fitted on an SM; at 128 two fit, and the
# rk4 maps ran 1.05-1.44× faster on an H100, bitwise the same (tools/NOTEBOOK.md, CUDA).
CUDA_REGISTERS = 128


@dataclasses.dataclass(frozen=True)
class ButcherTableau:
    """Runge–Kutta coefficients ``(a, b, c)`` for ``s`` stages, checked on creation.

    ``a`` is s×s, ``b`` and ``c`` have length s.  Checks: consistent shapes,
    ``Σ b = 1`` and ``c_i = Σ_j a_ij`` (to 1e-14), and for ``explicit=True`` a
    strictly lower-triangular ``a``.
    """

    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]
    order: int
    explicit: bool = True

    def __post_init__(self):
        s = len(self.b)
        if s == 0 or len(self.c) != s or len(self.a) != s or any(len(row) != s for row in self.a):
            raise ValueError(f"tableau shapes disagree: a is {len(self.a)} rows, b has {s}, c has {len(self.c)}")
        if abs(math.fsum(self.b) - 1.0) > _TOL:
            raise ValueError(f"tableau weights sum to {math.fsum(self.b)!r}, not 1")
        for i, (row, ci) in enumerate(zip(self.a, self.c)):
            if abs(math.fsum(row) - ci) > _TOL:
                raise ValueError(f"tableau row {i} sums to {math.fsum(row)!r}, but c[{i}] = {ci!r}")
            if self.explicit and any(row[j] != 0.0 for j in range(i, s)):
                raise ValueError(f"explicit tableau has a nonzero a[{i}][j] with j >= {i}")
        if self.order < 1:
            raise ValueError("order must be at least 1")

    @property
    def stages(self) -> int:
        return len(self.b)


RK4_TABLEAU = ButcherTableau(
    a=((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
    b=(1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0),
    c=(0.0, 0.5, 0.5, 1.0),
    order=4,
)

_R3 = math.sqrt(3.0)
GAUSS4_TABLEAU = ButcherTableau(
    a=((0.25, 0.25 - _R3 / 6.0), (0.25 + _R3 / 6.0, 0.25)),
    b=(0.5, 0.5),
    c=(0.5 - _R3 / 6.0, 0.5 + _R3 / 6.0),
    order=4,
    explicit=False,
)


def needed_stages(tab) -> tuple[bool, ...]:
    """Which stages an explicit step evaluates: stage i is needed if its slope enters the result or a later stage that is needed."""
    s = tab.stages
    need = [False] * s
    for i in reversed(range(s)):
        need[i] = tab.b[i] != 0.0 or any(need[j] and tab.a[j][i] != 0.0 for j in range(i + 1, s))
    return tuple(need)


@functools.lru_cache(maxsize=None)
def build_explicit(tab, rhs, dim: int):
    """``@wp.func step(y, h, p)`` of the explicit tableau ``tab`` for ``rhs(y, p)`` on states of
    ``dim`` components (``h`` in time units, the scalar type of ``y``)."""
    s = tab.stages
    need = needed_stages(tab)
    a, b = tab.a, tab.b

    @wp.func(inline=True)  # one call site per kernel loop; inlining lets the CPU vectorise lanes
    def explicit_rk_step(y: Any, h: Any, p: Any):
        k = wp.matrix(shape=(s, dim), dtype=type(h))
        for i in range(wp.static(s)):
            if wp.static(need[i]):
                yi = y
                for j in range(wp.static(i)):
                    if wp.static(a[i][j] != 0.0):
                        yi = yi + (h * type(h)(wp.static(a[i][j]))) * k[j]
                k[i] = rhs(yi, p)
        out = y
        for i in range(wp.static(s)):
            if wp.static(b[i] != 0.0):
                out = out + (h * type(h)(wp.static(b[i]))) * k[i]
        return out

    return explicit_rk_step


@functools.lru_cache(maxsize=None)
def build_gauss(tab: ButcherTableau, iterations: int, rhs, dim: int):
    """``@wp.func step(y, h, p)`` of the Gauss–Legendre tableau ``tab``, ``iterations`` fixed-point
    sweeps of its stage equations, for ``rhs(y, p)`` on states of ``dim`` components."""
    s = tab.stages
    a, b = tab.a, tab.b

    @wp.func(inline=True)
    def gauss_legendre_step(y: Any, h: Any, p: Any):
        k = wp.matrix(shape=(s, dim), dtype=type(h))
        f0 = rhs(y, p)
        for i in range(wp.static(s)):
            k[i] = f0
        for _it in range(wp.static(iterations)):
            knew = wp.matrix(shape=(s, dim), dtype=type(h))
            for i in range(wp.static(s)):
                yi = y
                for j in range(wp.static(s)):
                    yi = yi + (h * type(h)(wp.static(a[i][j]))) * k[j]
                knew[i] = rhs(yi, p)
            k = knew
        out = y
        for i in range(wp.static(s)):
            out = out + (h * type(h)(wp.static(b[i]))) * k[i]
        return out

    return gauss_legendre_step
