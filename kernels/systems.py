"""What a pixel carries and how a solver steps it: ``plain`` (θ1, θ2, ω1, ω2), ``tangent`` (the
state and a tangent vector, for the FTLE map) and ``twin`` (the state and a twin start)."""

import functools
from typing import Any

import warp as wp

from .models import coefficient_rhs, coefficient_rhs_tangent

SYSTEMS = {"plain": (4, 1), "tangent": (8, 1), "twin": (8, 2)}
"""``name: (state length D, pendulum-steps per step)``: ``plain`` (θ1, θ2, ω1, ω2);
``tangent`` the state and its tangent vector; ``twin`` the state and a twin start."""


@functools.lru_cache(maxsize=None)
def system_step(system: str, integrator, trig: str):
    """``@wp.func step(z, h, kv)`` of ``system`` with ``integrator`` (``kv`` the model's coefficient vector)."""
    if system == "plain":
        return integrator.build(coefficient_rhs(trig))
    if system == "tangent":
        return integrator.build_tangent(coefficient_rhs_tangent(trig))
    if system != "twin":
        raise ValueError(f"unknown system {system!r}")
    step = integrator.build(coefficient_rhs(trig))

    @wp.func(inline=True)
    def twin_step(z: Any, h: Any, kv: Any):
        a = step(wp.vector(z[0], z[1], z[2], z[3]), h, kv)
        b = step(wp.vector(z[4], z[5], z[6], z[7]), h, kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_step


@functools.lru_cache(maxsize=None)
def system_rhs(system: str, trig: str):
    """``@wp.func rhs(z, kv)`` of ``system``'s whole state (the adaptive pairs step it as one vector)."""
    if system == "tangent":
        return coefficient_rhs_tangent(trig)
    rhs = coefficient_rhs(trig)
    if system == "plain":
        return rhs

    @wp.func(inline=True)
    def twin_rhs(z: Any, kv: Any):
        a = rhs(wp.vector(z[0], z[1], z[2], z[3]), kv)
        b = rhs(wp.vector(z[4], z[5], z[6], z[7]), kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_rhs


#: Pendulums an adaptive step's error norm controls (docs/adaptive.md): both of a twin; of the
#: tangent system the state only (the tangent vector follows the state's steps).
CONTROLLED = {"plain": 1, "tangent": 1, "twin": 2}
