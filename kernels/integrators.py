"""Time integrators as values: a frozen, validated Butcher tableau and a device step built from it.

An integrator turns a model's right-hand side ``rhs(y, p) -> dy/dt`` (see
:mod:`dpwarp.kernels.models`) into a ``@wp.func step(y, h, p) -> y_next`` that
advances one pendulum by one step of ``h`` time units.  The step is generic in the
scalar type (float32 / float64): one source for both.

* :class:`ExplicitRK` unrolls an explicit tableau at code-generation time
  (``wp.static``), dropping zero coefficients, so classic RK4 compiles to the
  same arithmetic as a hand-written RK4.
* :class:`GaussLegendre` is the implicit, symplectic s-stage Gauss–Legendre
  collocation method (order 2s); its stage equations are solved by a fixed number
  of fixed-point sweeps (converges for ``h · ‖∂f/∂y‖ < 1``).

The builders are generic in the state length (``dim``): the tangent (variational)
step is the same tableau applied to the 8-vector ``(y, v)`` with the right-hand side
``(f(y), J(y) v)`` (:func:`~dpwarp.kernels.models.coefficient_rhs_tangent`).  For an
explicit tableau, and for the fixed number of fixed-point sweeps of the Gauss–Legendre
method, that is exactly the derivative of the numerical step map (differentiation
commutes with the stages), and its ``y`` part is the plain step's arithmetic.

To add an integrator, add an instance to :data:`INTEGRATORS` (for an explicit or
Gauss method, its tableau is all it takes).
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

# Dormand & Prince (1980), the fifth-order solution of RK5(4)7M; the seventh (FSAL)
# stage only feeds the embedded error estimate, so a fixed step evaluates six.
DOPRI5_TABLEAU = ButcherTableau(
    a=(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0, 0.0),
        (44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0, 0.0),
        (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0, 0.0),
        (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0, 0.0),
        (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0),
    ),
    b=(35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0),
    c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0),
    order=5,
)

_R3 = math.sqrt(3.0)
GAUSS4_TABLEAU = ButcherTableau(
    a=((0.25, 0.25 - _R3 / 6.0), (0.25 + _R3 / 6.0, 0.25)),
    b=(0.5, 0.5),
    c=(0.5 - _R3 / 6.0, 0.5 + _R3 / 6.0),
    order=4,
    explicit=False,
)


def _needed_stages(tab: ButcherTableau) -> tuple[bool, ...]:
    """Stage i is needed if its slope enters the result or a later stage that is needed."""
    s = tab.stages
    need = [False] * s
    for i in reversed(range(s)):
        need[i] = tab.b[i] != 0.0 or any(need[j] and tab.a[j][i] != 0.0 for j in range(i + 1, s))
    return tuple(need)


@dataclasses.dataclass(frozen=True)
class ExplicitRK:
    """Explicit Runge–Kutta method given by its tableau (fixed step)."""

    name: str
    tableau: ButcherTableau
    description: str = ""

    @property
    def order(self) -> int:
        return self.tableau.order

    @property
    def rhs_evaluations(self) -> int:
        """Right-hand-side evaluations per step (pendulum-step cost unit)."""
        return sum(_needed_stages(self.tableau))

    @property
    def implicit(self) -> bool:
        return False

    def cpu_lanes(self, scalar) -> int:
        """Pixels per CPU thread that suit this step: one 512-bit register of states."""
        return 16 if scalar == wp.float32 else 8

    @property
    def cuda_registers(self) -> int:
        """Register cap of this step's CUDA map kernels (:data:`CUDA_REGISTERS`)."""
        return CUDA_REGISTERS

    def build(self, rhs, dim: int = 4):
        """``@wp.func step(y, h, p)`` for the right-hand side ``rhs(y, p)`` of ``dim`` components."""
        return _build_explicit(self.tableau, rhs, dim)

    def build_tangent(self, rhs_tangent):
        """``step(z, h, p)`` of the 8-vector ``z = (y, v)``: state and tangent vector together
        (``rhs_tangent(z, p) = (f(y), J(y) v)``; see the module docstring)."""
        return _build_explicit(self.tableau, rhs_tangent, 8)


@dataclasses.dataclass(frozen=True)
class GaussLegendre:
    """Implicit Gauss–Legendre collocation (symplectic, order 2s), fixed-point stage solve."""

    name: str
    tableau: ButcherTableau
    iterations: int = 10
    description: str = ""

    def __post_init__(self):
        if self.iterations < 1:
            raise ValueError("iterations must be at least 1")

    @property
    def order(self) -> int:
        return self.tableau.order

    @property
    def rhs_evaluations(self) -> int:
        return self.tableau.stages * (self.iterations + 1)

    @property
    def implicit(self) -> bool:
        return True

    def cpu_lanes(self, scalar) -> int:
        """Two lanes: the step is ~5× longer than RK4's, and 4 lanes took minutes to compile."""
        return 2

    @property
    def cuda_registers(self) -> int:
        """Register cap of this step's CUDA map kernels (:data:`CUDA_REGISTERS`)."""
        return CUDA_REGISTERS

    def build(self, rhs, dim: int = 4):
        return _build_gauss(self.tableau, self.iterations, rhs, dim)

    def build_tangent(self, rhs_tangent):
        return _build_gauss(self.tableau, self.iterations, rhs_tangent, 8)


@functools.lru_cache(maxsize=None)
def _build_explicit(tab: ButcherTableau, rhs, dim: int):
    s = tab.stages
    need = _needed_stages(tab)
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
def _build_gauss(tab: ButcherTableau, iterations: int, rhs, dim: int):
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


RK4 = ExplicitRK("rk4", RK4_TABLEAU, "classic fourth-order Runge–Kutta (the paper's method)")
DOPRI5 = ExplicitRK("dopri5", DOPRI5_TABLEAU, "Dormand–Prince fifth-order, fixed step (6 slopes)")
GAUSS4 = GaussLegendre("gauss4", GAUSS4_TABLEAU, 10, "2-stage Gauss–Legendre, symplectic, order 4")

INTEGRATORS: dict[str, ExplicitRK | GaussLegendre] = {m.name: m for m in (RK4, DOPRI5, GAUSS4)}
