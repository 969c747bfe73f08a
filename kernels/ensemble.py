"""Plain ensemble kernels: evaluate a model or advance a list of states (no maps, no early exit).

Used by :mod:`dpwarp.trajectory` (array-in, array-out helpers) and by the tests
that check the physics against symbolic and SciPy references.
"""

import functools

import warp as wp

from .models import PendulumParams


@functools.lru_cache(maxsize=None)
def make_rhs_kernel(model, scalar):
    """``rhs_eval(params, y, dy)``: ``dy[i] = model.rhs(y[i])``; arrays of vector(4, scalar)."""
    vec = wp.types.vector(4, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def rhs_eval(params: PendulumParams, y: wp.array(dtype=vec), dy: wp.array(dtype=vec)):
        i = wp.tid()
        dy[i] = model.rhs(y[i], params)

    return rhs_eval


@functools.lru_cache(maxsize=None)
def make_energy_kernel(model, scalar):
    """``energy_eval(params, y, e)``: ``e[i] = model.energy(y[i])`` (scalar array)."""
    vec = wp.types.vector(4, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def energy_eval(params: PendulumParams, y: wp.array(dtype=vec), e: wp.array(dtype=scalar)):
        i = wp.tid()
        e[i] = model.energy(y[i], params)

    return energy_eval


@functools.lru_cache(maxsize=None)
def make_advance_kernel(model, integrator, scalar):
    """``advance(params, h, n, y)``: ``n`` steps of ``h`` for every state in ``y`` (in place)."""
    vec = wp.types.vector(4, scalar)
    step = integrator.build(model.rhs)

    @wp.kernel(enable_backward=False, module="unique")
    def advance(params: PendulumParams, h: scalar, n: wp.int32, y: wp.array(dtype=vec)):
        i = wp.tid()
        yi = y[i]
        for _k in range(n):
            yi = step(yi, h, params)
        y[i] = yi

    return advance
