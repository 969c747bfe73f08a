"""The solvers as values, their protocol, and the one registry :data:`SOLVERS`.

A solver is a method (a tableau and how its stages are solved) and a **step controller**,
itself a value: :data:`CONSTANT` (every step the run's ``h``, time units) or a PI
controller (:class:`~dpwarp.kernels.embedded.StepController`: each pendulum's steps follow
the error estimate of an embedded pair).  So the fixed-step ``dopri5`` is the ``dopri54``
pair's tableau (:data:`~dpwarp.kernels.embedded.DOPRI54_TABLEAU`, one tableau) at constant
step: its step is the pair's propagated solution, its maps bitwise those of the former
fixed-step copy of the tableau (the same coefficients, summed in the same order).

:class:`Solver` is the protocol every solver follows, and the one place it is written; the
driver (:mod:`~dpwarp.kernels.driver`) asks a solver for its builders and whether it is
``adaptive``, never for its class.  To add a solver, add a value to :data:`SOLVERS`: an
explicit tableau (:class:`~dpwarp.kernels.integrators.ButcherTableau`, or an
:class:`~dpwarp.kernels.embedded.EmbeddedTableau` for a PI controller) is all it takes.
"""

import abc
import dataclasses
import types
from typing import Any

import warp as wp

from . import embedded
from .embedded import DOP853_TABLEAU, DOPRI54_TABLEAU, EmbeddedTableau, StepControl, StepController
from .integrators import CUDA_REGISTERS, GAUSS4_TABLEAU, RK4_TABLEAU, ButcherTableau, build_explicit, build_gauss, \
    needed_stages


@dataclasses.dataclass(frozen=True)
class ConstantStep:
    """The constant step controller: every step of a run is its ``h`` (time units, ``--dt``);
    no error estimate, no rejected step.  The other controller is the PI one,
    :class:`~dpwarp.kernels.embedded.StepController`."""

    #: the step does not follow an error estimate
    adaptive = False
    name = "constant"


CONSTANT = ConstantStep()
"""The constant step (see :class:`ConstantStep`)."""


class Solver(abc.ABC):
    """What every solver is (the protocol the driver and the host code rely on).

    Attributes and properties:

    * ``name`` (str): its key in :data:`SOLVERS` and the ``--integrator`` value;
      ``description`` (str): one line for help texts and the explorer.
    * ``order`` (int): the order of the propagated solution.
    * ``controller``: :data:`CONSTANT` or a PI :class:`~dpwarp.kernels.embedded.StepController`;
      ``adaptive`` (bool) is ``controller.adaptive``.
    * ``implicit`` (bool): the step solves stage equations (Gauss–Legendre).
    * ``rhs_evaluations`` (int): right-hand-side evaluations of one pendulum per step (an
      adaptive solver: per attempted step, FSAL counted once): the cost unit.
    * ``cpu_lanes(scalar) -> int``: pixels one CPU thread advances in lock step by default
      (``scalar`` ``wp.float32`` or ``wp.float64``).
    * ``cuda_registers`` (int or None): the register cap per thread of its CUDA map kernels
      (``__maxnreg__``); None leaves it to the compiler.

    Builders (each returns a ``@wp.func``, generic in the scalar type; ``rhs(y, p)`` is a
    right-hand side on states of ``dim`` components, ``h`` in time units):

    * constant step (``adaptive`` False): ``build(rhs, dim=4)`` gives ``step(y, h, p) ->
      y1``; ``build_tangent(rhs_tangent)`` the same step of the 8-vector ``(y, v)`` (state
      and tangent vector, ``rhs_tangent(z, p) = (f(y), J(y) v)``).
    * adaptive: ``build_attempt(rhs, dim=4, groups=1)`` gives ``attempt(y, f0, h, p, rtol,
      atol) -> (y1, f1, err2)`` (``err2`` the squared error norm over the first ``groups``
      pendulums); ``build_dense(rhs, dim=4)`` gives ``dense(y, f0, h, p) -> F``, the dense
      output of a step (``dense_rows`` rows; costs ``event_evaluations`` rhs);
      ``build_initial_step(rhs)`` gives ``initial_step(y, f0, p, rtol, atol, t_span) -> h0``;
      ``control(rtol, atol, h_min, h_max, controller=None)`` the kernels'
      :class:`~dpwarp.kernels.embedded.StepControl`.  Its ``tableau`` is an
      :class:`~dpwarp.kernels.embedded.EmbeddedTableau`.

    A builder that does not apply (a constant-step builder of an adaptive solver, or the
    reverse) raises ValueError.  Solvers are frozen and hashable: kernel caches key on them.
    """

    name: str
    description: str
    controller: Any

    @property
    def adaptive(self) -> bool:
        """Whether each pendulum's steps follow an error estimate (the controller's)."""
        return self.controller.adaptive

    @property
    @abc.abstractmethod
    def order(self) -> int:
        """Order of the propagated solution."""

    @property
    @abc.abstractmethod
    def rhs_evaluations(self) -> int:
        """rhs evaluations of one pendulum per step (adaptive: per attempted step)."""

    @property
    def implicit(self) -> bool:
        return False

    @abc.abstractmethod
    def cpu_lanes(self, scalar) -> int:
        """Pixels per CPU thread that suit this step (``scalar``: ``wp.float32`` or ``wp.float64``)."""

    @property
    @abc.abstractmethod
    def cuda_registers(self) -> int | None:
        """Register cap of this solver's CUDA map kernels; None: the compiler's choice."""

    def _check_controller(self) -> None:
        if not isinstance(self.controller, (ConstantStep, StepController)):
            raise TypeError(f"{self.name}: controller must be CONSTANT or a StepController, got {self.controller!r}")

    def _requires(self, adaptive: bool, what: str) -> None:
        if self.adaptive != adaptive:
            kind = "adaptive steps" if self.adaptive else "constant steps"
            raise ValueError(f"{self.name} takes {kind}: it has no {what}")

    @abc.abstractmethod
    def build(self, rhs, dim: int = 4):
        """``@wp.func step(y, h, p) -> y1`` for ``rhs(y, p)`` on ``dim`` components (constant step)."""

    def build_tangent(self, rhs_tangent):
        """``step(z, h, p)`` of the 8-vector ``z = (y, v)``: state and tangent vector together."""
        return self.build(rhs_tangent, 8)

    def build_attempt(self, rhs, dim: int = 4, groups: int = 1, width: int = 4):
        """``@wp.func attempt(y, f0, h, p, rtol, atol) -> (y1, f1, err2)`` (adaptive)."""
        self._requires(True, "error estimate")
        return embedded.build_attempt(self.tableau, rhs, dim, groups, width)

    def build_dense(self, rhs, dim: int = 4):
        """``@wp.func dense(y, f0, h, p) -> F`` (:attr:`dense_rows` × dim), a step's dense output (adaptive)."""
        self._requires(True, "dense output")
        return embedded.build_dense(self.tableau, rhs, dim)

    def build_initial_step(self, rhs, width: int = 4):
        """``@wp.func initial_step(y, f0, p, rtol, atol, t_span) -> h0`` (adaptive; one rhs evaluation)."""
        self._requires(True, "initial step rule")
        return embedded.build_initial_step(self.tableau.error_order, rhs, width)

    @property
    def dense_rows(self) -> int:
        """Rows of the dense output ``F`` of one step (adaptive)."""
        self._requires(True, "dense output")
        return len(self.tableau.dense_rows)

    @property
    def dense_evaluations(self) -> int:
        """Extra rhs evaluations of the dense output beside the step's own stages (adaptive)."""
        self._requires(True, "dense output")
        return self.tableau.dense_stages

    @property
    def event_evaluations(self) -> int:
        """rhs evaluations of the dense output of one step (:meth:`build_dense`), paid on the
        step where an event (flip, separation) is located (adaptive)."""
        self._requires(True, "dense output")
        return self.tableau.stages - 1 + self.tableau.dense_stages

    def control(self, rtol: float, atol: float, h_min: float, h_max: float,
                controller: StepController | None = None) -> StepControl:
        """The kernels' :class:`~dpwarp.kernels.embedded.StepControl` for these tolerances (state
        units) and step bounds (time units); ``controller`` overrides the solver's (adaptive)."""
        self._requires(True, "step controller to set")
        ctl = controller or self.controller
        if not ctl.adaptive:
            raise ValueError(f"{self.name}: the controller of an adaptive step must be adaptive")
        return ctl.settings(self.tableau.error_order, rtol, atol, h_min, h_max)


@dataclasses.dataclass(frozen=True)
class ExplicitRK(Solver):
    """An explicit Runge–Kutta method given by its tableau, at the step its controller sets.

    ``tableau``: a :class:`~dpwarp.kernels.integrators.ButcherTableau` (constant step only)
    or an embedded pair's :class:`~dpwarp.kernels.embedded.EmbeddedTableau` (either: at
    constant step its propagated solution, with the PI controller adaptive steps).
    """

    name: str
    tableau: Any
    controller: Any = CONSTANT
    description: str = ""

    def __post_init__(self):
        self._check_controller()
        if isinstance(self.tableau, ButcherTableau) and not self.tableau.explicit:
            raise ValueError(f"{self.name}: an explicit method needs an explicit tableau")
        if self.controller.adaptive and not isinstance(self.tableau, EmbeddedTableau):
            raise ValueError(f"{self.name}: adaptive steps need an embedded pair's tableau (an error estimate)")

    @property
    def order(self) -> int:
        return self.tableau.order

    @property
    def rhs_evaluations(self) -> int:
        """Constant step: the stages whose slope the step uses (dopri5's FSAL stage only feeds
        the error estimate: 6 of 7); adaptive: ``stages − 1`` for an FSAL pair."""
        if self.adaptive:
            return self.tableau.stages - (1 if self.tableau.fsal else 0)
        return sum(needed_stages(self.tableau))

    def cpu_lanes(self, scalar) -> int:
        """Constant step: one 512-bit register of states (16 float32, 8 float64).  Adaptive: 8
        in float32, 4 in float64 (dop853's 13-stage step is long: more lanes only lengthened
        compile time)."""
        if self.adaptive:
            return 8 if scalar == wp.float32 else 4
        return 16 if scalar == wp.float32 else 8

    @property
    def cuda_registers(self) -> int | None:
        """Constant step: :data:`~dpwarp.kernels.integrators.CUDA_REGISTERS`.  Adaptive: None (the
        compiler's choice): a pair's sm_90 map kernels already take 234-255 registers and spill
        up to 2.2 KB; at 128 they would spill 0.4-4.6 KB more (ptxas), not timed on a GPU."""
        return None if self.adaptive else CUDA_REGISTERS

    def build(self, rhs, dim: int = 4):
        self._requires(False, "constant step")
        return build_explicit(self.tableau, rhs, dim)


@dataclasses.dataclass(frozen=True)
class GaussLegendre(Solver):
    """Implicit Gauss–Legendre collocation (symplectic, order 2s) at constant step, its stage
    equations solved by ``iterations`` fixed-point sweeps."""

    name: str
    tableau: ButcherTableau
    iterations: int = 10
    description: str = ""
    controller: Any = CONSTANT

    def __post_init__(self):
        self._check_controller()
        if self.iterations < 1:
            raise ValueError("iterations must be at least 1")
        if self.controller.adaptive:
            raise ValueError(f"{self.name}: a Gauss–Legendre method has no error estimate: constant steps only")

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
        """Register cap of this step's CUDA map kernels (:data:`~dpwarp.kernels.integrators.CUDA_REGISTERS`)."""
        return CUDA_REGISTERS

    def build(self, rhs, dim: int = 4):
        return build_gauss(self.tableau, self.iterations, rhs, dim)


RK4 = ExplicitRK("rk4", RK4_TABLEAU, CONSTANT, "classic fourth-order Runge–Kutta (the paper's method)")
DOPRI5 = ExplicitRK("dopri5", DOPRI54_TABLEAU, CONSTANT, "Dormand–Prince fifth-order, fixed step (6 slopes)")
GAUSS4 = GaussLegendre("gauss4", GAUSS4_TABLEAU, 10, "2-stage Gauss–Legendre, symplectic, order 4")
DOPRI54 = ExplicitRK("dopri54", DOPRI54_TABLEAU, StepController(0.9, 0.2, 10.0, 0.04),
                     "Dormand–Prince 5(4), adaptive (6 rhs per step), 4th-order dense output")
DOP853 = ExplicitRK("dop853", DOP853_TABLEAU, StepController(0.9, 0.333, 6.0, 0.0),
                    "Dormand–Prince 8(5,3), adaptive (12 rhs per step), 7th-order dense output")

SOLVERS: types.MappingProxyType = types.MappingProxyType({s.name: s for s in (RK4, DOPRI5, GAUSS4, DOPRI54, DOP853)})
"""Every solver, by name (read-only): the one registry of ``--integrator``."""

EMBEDDED: types.MappingProxyType = types.MappingProxyType({k: s for k, s in SOLVERS.items() if s.adaptive})
"""The adaptive solvers of :data:`SOLVERS` (a read-only view derived from it)."""
