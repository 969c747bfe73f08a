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
from typing import Any, Callable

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


@wp.func
def two_link_rhs(y: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """Time derivative ``(ω1, ω2, α1, α2)`` of ``y`` for the coefficients ``a..e``.

    Uses two sin/cos pairs (of θ1 and θ2); ``sin Δ`` and ``cos Δ`` follow from the
    angle-difference identities.
    """
    s1 = wp.sin(y[0])
    c1 = wp.cos(y[0])
    s2 = wp.sin(y[1])
    c2 = wp.cos(y[1])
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
    return type(y)(w1, w2, alpha1, alpha2)


@wp.func
def two_link_energy(y: Any, a: Any, b: Any, c: Any, d: Any, e: Any):
    """Total energy ``T + V`` of ``y`` for the coefficients ``a..e`` (zero of V at the pivot)."""
    w1 = y[2]
    w2 = y[3]
    half = type(a)(0.5)
    t = half * a * w1 * w1 + half * b * w2 * w2 + c * w1 * w2 * wp.cos(y[0] - y[1])
    return t - d * wp.cos(y[0]) - e * wp.cos(y[1])


@wp.func
def point_coefficients(p: PendulumParams, like: Any):
    """``(a, b, c, d, e)`` of the point-mass model, in the scalar type of ``like``."""
    m1 = type(like)(p.m1)
    m2 = type(like)(p.m2)
    l1 = type(like)(p.l1)
    l2 = type(like)(p.l2)
    g = type(like)(p.g)
    return (m1 + m2) * l1 * l1, m2 * l2 * l2, m2 * l1 * l2, (m1 + m2) * g * l1, m2 * g * l2


@wp.func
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
    ``host_coefficients`` computes the same five numbers in Python float64 (used for
    the energy bound and for documentation; tests check that both agree).
    """

    name: str
    description: str
    coefficients: Any
    host_coefficients: Callable[[float, float, float, float, float], tuple]
    rhs: Any = dataclasses.field(init=False, repr=False, compare=False)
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

    def flip_energy(self, m1: float, m2: float, l1: float, l2: float, g: float) -> float:
        """Least total energy at which either arm can reach the upright position.

        Energy is conserved by the exact dynamics and T ≥ 0, so an arm can stand
        upright only where V ≤ E.  With θ1 = π the least V is d − e (θ2 = 0); with
        θ2 = π it is e − d (θ1 = 0).  Below ``min(d − e, e − d) = −|d − e|`` neither
        arm can ever flip.  Same energy unit as :attr:`energy`.
        """
        _, _, _, d, e = self.host_coefficients(m1, m2, l1, l2, g)
        return -abs(d - e)


def _point_host(m1, m2, l1, l2, g):
    return ((m1 + m2) * l1 * l1, m2 * l2 * l2, m2 * l1 * l2, (m1 + m2) * g * l1, m2 * g * l2)


def _rod_host(m1, m2, l1, l2, g):
    return (
        (m1 / 3.0 + m2) * l1 * l1,
        m2 * l2 * l2 / 3.0,
        0.5 * m2 * l1 * l2,
        (0.5 * m1 + m2) * g * l1,
        0.5 * m2 * g * l2,
    )


POINT = Model(
    "point",
    "point masses m1, m2 on massless rods l1, l2 (the paper's system)",
    point_coefficients,
    _point_host,
)
ROD = Model(
    "rod",
    "uniform rods of masses m1, m2 and lengths l1, l2 (Wikipedia's flip-time image)",
    rod_coefficients,
    _rod_host,
)

MODELS: dict[str, Model] = {m.name: m for m in (POINT, ROD)}
