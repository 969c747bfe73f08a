"""Plain ensemble kernels: evaluate a model or advance a list of states (no maps, no early exit).

Used by :mod:`dpwarp.trajectory` (array-in, array-out helpers) and by the tests
that check the physics against symbolic and SciPy references.

A model is a hand-written two-link :class:`~dpwarp.kernels.models.Model` or a generated
:class:`~dpwarp.kernels.models.ChainModel`: states are vector(2n, scalar), ``params`` the
model's ``Params`` struct.
"""

import functools

import warp as wp


@functools.lru_cache(maxsize=None)
def make_rhs_kernel(model, scalar):
    """``rhs_eval(params, y, dy)``: ``dy[i] = model.rhs(y[i])``; arrays of vector(2n, scalar)."""
    vec = wp.types.vector(2 * model.n, scalar)
    Params = model.Params

    @wp.kernel(enable_backward=False, module="unique")
    def rhs_eval(params: Params, y: wp.array(dtype=vec), dy: wp.array(dtype=vec)):
        i = wp.tid()
        dy[i] = model.rhs(y[i], params)

    return rhs_eval


@functools.lru_cache(maxsize=None)
def make_energy_kernel(model, scalar):
    """``energy_eval(params, y, e)``: ``e[i] = model.energy(y[i])`` (scalar array)."""
    vec = wp.types.vector(2 * model.n, scalar)
    Params = model.Params

    @wp.kernel(enable_backward=False, module="unique")
    def energy_eval(params: Params, y: wp.array(dtype=vec), e: wp.array(dtype=scalar)):
        i = wp.tid()
        e[i] = model.energy(y[i], params)

    return energy_eval


@functools.lru_cache(maxsize=None)
def make_advance_kernel(model, integrator, scalar):
    """``advance(params, h, n, y)``: ``n`` steps of ``h`` for every state in ``y`` (in place)."""
    vec = wp.types.vector(2 * model.n, scalar)
    step = integrator.build(model.rhs, 2 * model.n)
    Params = model.Params

    @wp.kernel(enable_backward=False, module="unique")
    def advance(params: Params, h: scalar, n: wp.int32, y: wp.array(dtype=vec)):
        i = wp.tid()
        yi = y[i]
        for _k in range(n):
            yi = step(yi, h, params)
        y[i] = yi

    return advance
