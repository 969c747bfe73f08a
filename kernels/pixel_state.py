"""What a pixel carries and how a solver steps it: ``plain`` (the state ``y = (θ, ω)`` of the
model, 2n components), ``tangent`` (the state and a tangent vector, for the FTLE map),
``twin`` (the state and a twin start) and ``spectrum`` (the state and a full basis of 2n
tangent vectors, for the Lyapunov spectrum: 2n(1 + 2n) components, 20 for n = 2).

The two-link models (:mod:`~dpwarp.kernels.models`) have n = 2 and hand-written tangent
equations; the generated chains (:class:`~dpwarp.kernels.models.ChainModel`) any n, with the
tangent equations generated from their Lagrangian (``coefficient_rhs_tangent(trig, m)``).
"""

import functools
from typing import Any

import warp as wp

from .models import Model, coefficient_rhs_tangent

SYSTEMS = {"plain": (1, 1), "tangent": (2, 1), "twin": (2, 2), "spectrum": (None, 1)}
"""``name: (state length in units of the model's 2n, pendulum-steps per step)``: ``plain``
the state; ``tangent`` the state and its tangent vector; ``twin`` the state and a twin start;
``spectrum`` the state and 2n tangent vectors (1 + 2n units, ``None`` here).  A tangent
system's step counts as one pendulum-step: its cost is in the rate, not in the count."""

#: Pendulums an adaptive step's error norm controls (docs/adaptive.md): both of a twin; of the
#: tangent systems the state only (the tangent vectors follow the state's steps).
CONTROLLED = {"plain": 1, "tangent": 1, "twin": 2, "spectrum": 1}


def has_tangent_equations(model) -> bool:
    """Whether ``model`` (None: a two-link model) can carry the ``spectrum`` state: the
    hand-written two-link models, and any model with a ``coefficient_rhs_tangent(trig, m)``."""
    return model is None or isinstance(model, Model) or callable(getattr(model, "coefficient_rhs_tangent", None))


def system_dims(system: str, model) -> tuple[int, int]:
    """``(D, pendulums)``: the state length of ``system`` for ``model`` and the pendulum-steps a step is."""
    if system not in SYSTEMS:
        raise ValueError(f"unknown system {system!r}")
    per, pend = SYSTEMS[system]
    if system == "spectrum":
        if not has_tangent_equations(model):
            raise ValueError(f"the spectrum state needs the tangent equations of {model.name} (n = {model.n}), "
                             "which it does not have")
        return model.dim * (1 + model.dim), pend
    return per * model.dim, pend


def _spectrum_rhs(model, trig):
    """``rhs(z, kv)`` of the state and a full tangent basis (m = 2n vectors) of ``model``
    (None or a hand-written model: the two-link form)."""
    if model is None or isinstance(model, Model):
        return coefficient_rhs_tangent(trig, 4)
    return model.coefficient_rhs_tangent(trig, model.dim)


@functools.lru_cache(maxsize=None)
def system_step(system: str, integrator, trig: str, model=None):
    """``@wp.func step(z, h, kv)`` of ``system`` with ``integrator`` (``kv`` the model's coefficient
    vector; ``model`` None: the two-link form)."""
    rhs = _model_rhs(model, trig)
    dim = 4 if model is None else model.dim
    if system == "plain":
        return integrator.build(rhs, dim)
    if system == "tangent":
        if model is None:
            return integrator.build_tangent(coefficient_rhs_tangent(trig))
        return integrator.build(model.coefficient_rhs_tangent(trig, 1), 2 * dim)
    if system == "spectrum":
        return integrator.build(_spectrum_rhs(model, trig), dim * (1 + dim))
    if system != "twin":
        raise ValueError(f"unknown system {system!r}")
    return _pair_of(integrator.build(rhs, dim), dim, with_h=True)


def _pair_of(f, dim: int, with_h: bool):
    """``g(z, [h,] kv)`` applying ``f`` to both halves of ``z`` (a twin: state, twin state)."""
    if dim == 4:  # the two-link form, written out (the kernels of the reference maps)
        if with_h:
            @wp.func(inline=True)
            def twin_step(z: Any, h: Any, kv: Any):
                a = f(wp.vector(z[0], z[1], z[2], z[3]), h, kv)
                b = f(wp.vector(z[4], z[5], z[6], z[7]), h, kv)
                return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

            return twin_step

        @wp.func(inline=True)
        def twin_rhs(z: Any, kv: Any):
            a = f(wp.vector(z[0], z[1], z[2], z[3]), kv)
            b = f(wp.vector(z[4], z[5], z[6], z[7]), kv)
            return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

        return twin_rhs

    first, second, join = halves(dim)
    if with_h:
        @wp.func(inline=True)
        def twin_step_n(z: Any, h: Any, kv: Any):
            return join(z, f(first(z), h, kv), f(second(z), h, kv))

        return twin_step_n

    @wp.func(inline=True)
    def twin_rhs_n(z: Any, kv: Any):
        return join(z, f(first(z), kv), f(second(z), kv))

    return twin_rhs_n


@functools.lru_cache(maxsize=None)
def halves(dim: int):
    """``(first(z), second(z), join(z, a, b))`` for a state ``z`` of two vector(dim) halves:
    the halves as vector(dim)s of ``z``'s scalar type, and ``(a, b)`` as ``z``'s type."""

    @wp.func(inline=True)
    def first(z: Any):
        out = wp.vector(length=wp.static(dim), dtype=type(z[0]))
        for i in range(wp.static(dim)):
            out[i] = z[i]
        return out

    @wp.func(inline=True)
    def second(z: Any):
        out = wp.vector(length=wp.static(dim), dtype=type(z[0]))
        for i in range(wp.static(dim)):
            out[i] = z[wp.static(dim) + i]
        return out

    @wp.func(inline=True)
    def join(z: Any, a: Any, b: Any):
        out = z
        for i in range(wp.static(dim)):
            out[i] = a[i]
            out[wp.static(dim) + i] = b[i]
        return out

    return first, second, join


def _model_rhs(model, trig):
    if model is None:
        from .models import coefficient_rhs

        return coefficient_rhs(trig)
    return model.coefficient_rhs(trig)


@functools.lru_cache(maxsize=None)
def system_rhs(system: str, trig: str, model=None):
    """``@wp.func rhs(z, kv)`` of ``system``'s whole state (the adaptive pairs step it as one vector)."""
    if system == "tangent":
        return coefficient_rhs_tangent(trig) if model is None else model.coefficient_rhs_tangent(trig, 1)
    if system == "spectrum":
        return _spectrum_rhs(model, trig)
    rhs = _model_rhs(model, trig)
    if system == "plain":
        return rhs
    if system != "twin":
        raise ValueError(f"unknown system {system!r}")
    return _pair_of(rhs, 4 if model is None else model.dim, with_h=False)
