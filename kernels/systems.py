"""What a pixel carries and how a solver steps it: ``plain`` (the state ``y = (θ, ω)`` of the
model, 2n components), ``tangent`` (the state and a tangent vector, for the FTLE map) and
``twin`` (the state and a twin start).

The two-link models (:mod:`~dpwarp.kernels.models`) have n = 2; the generated chains
(:class:`~dpwarp.kernels.models.ChainModel`) any n.  ``tangent`` and ``twin`` are built for
the two-link models (their tangent equations are hand-written).
"""

import functools
from typing import Any

import warp as wp

from .models import coefficient_rhs_tangent

SYSTEMS = {"plain": (1, 1), "tangent": (2, 1), "twin": (2, 2)}
"""``name: (state length in units of the model's 2n, pendulum-steps per step)``: ``plain``
the state; ``tangent`` the state and its tangent vector; ``twin`` the state and a twin start."""

#: Pendulums an adaptive step's error norm controls (docs/adaptive.md): both of a twin; of the
#: tangent system the state only (the tangent vector follows the state's steps).
CONTROLLED = {"plain": 1, "tangent": 1, "twin": 2}


def system_dims(system: str, model) -> tuple[int, int]:
    """``(D, pendulums)``: the state length of ``system`` for ``model`` and the pendulum-steps a step is."""
    if system not in SYSTEMS:
        raise ValueError(f"unknown system {system!r}")
    per, pend = SYSTEMS[system]
    if system != "plain" and model.n != 2:
        raise ValueError(f"the {system} state is built for two-link models, not {model.name} (n = {model.n})")
    return per * model.dim, pend


@functools.lru_cache(maxsize=None)
def system_step(system: str, integrator, trig: str, model=None):
    """``@wp.func step(z, h, kv)`` of ``system`` with ``integrator`` (``kv`` the model's coefficient
    vector; ``model`` None: the two-link form)."""
    rhs = _model_rhs(model, trig)
    if system == "plain":
        return integrator.build(rhs, 4 if model is None else model.dim)
    if system == "tangent":
        return integrator.build_tangent(coefficient_rhs_tangent(trig))
    if system != "twin":
        raise ValueError(f"unknown system {system!r}")
    step = integrator.build(rhs)

    @wp.func(inline=True)
    def twin_step(z: Any, h: Any, kv: Any):
        a = step(wp.vector(z[0], z[1], z[2], z[3]), h, kv)
        b = step(wp.vector(z[4], z[5], z[6], z[7]), h, kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_step


def _model_rhs(model, trig):
    if model is None:
        from .models import coefficient_rhs

        return coefficient_rhs(trig)
    return model.coefficient_rhs(trig)


@functools.lru_cache(maxsize=None)
def system_rhs(system: str, trig: str, model=None):
    """``@wp.func rhs(z, kv)`` of ``system``'s whole state (the adaptive pairs step it as one vector)."""
    if system == "tangent":
        return coefficient_rhs_tangent(trig)
    rhs = _model_rhs(model, trig)
    if system == "plain":
        return rhs

    @wp.func(inline=True)
    def twin_rhs(z: Any, kv: Any):
        a = rhs(wp.vector(z[0], z[1], z[2], z[3]), kv)
        b = rhs(wp.vector(z[4], z[5], z[6], z[7]), kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_rhs
