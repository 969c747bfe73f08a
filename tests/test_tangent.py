"""The hand-derived Jacobian and the tangent step, against finite differences and sympy."""

import functools
from typing import Any

import numpy as np
import pytest
import warp as wp

from dpwarp.flipmap import pendulum_params
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.kernels.models import MODELS, PendulumParams, coefficient_rhs_tangent, two_link_jacobian
from dpwarp.params import RunParams


@functools.lru_cache(maxsize=None)
def kernels(model_name, integrator_name, scalar):
    model = MODELS[model_name]
    vec = wp.types.vector(4, scalar)
    mat = wp.types.matrix((4, 4), scalar)
    rhs = model.rhs
    coefficients = model.coefficients

    @wp.func
    def jacobian(y: Any, p: PendulumParams):
        a, b, c, d, e = coefficients(p, y[0])
        return two_link_jacobian(y, a, b, c, d, e)

    coefficient_vector = model.coefficient_vector
    step = SOLVERS[integrator_name].build(rhs)
    tstep = SOLVERS[integrator_name].build_tangent(coefficient_rhs_tangent("native"))
    vec8 = wp.types.vector(8, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def eval_rhs_jac(p: PendulumParams, y: wp.array(dtype=vec), f: wp.array(dtype=vec), jac: wp.array(dtype=mat)):
        i = wp.tid()
        f[i] = rhs(y[i], p)
        jac[i] = jacobian(y[i], p)

    @wp.kernel(enable_backward=False, module="unique")
    def eval_steps(
        p: PendulumParams,
        h: scalar,
        y: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        y_plain: wp.array(dtype=vec),
        y_tan: wp.array(dtype=vec),
        v_tan: wp.array(dtype=vec),
    ):
        i = wp.tid()
        y_plain[i] = step(y[i], h, p)
        a = y[i]
        b = v[i]
        zn = tstep(vec8(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]), h, coefficient_vector(p, scalar(0.0)))
        y_tan[i] = vec(zn[0], zn[1], zn[2], zn[3])
        v_tan[i] = vec(zn[4], zn[5], zn[6], zn[7])

    return eval_rhs_jac, eval_steps


PARAM_SETS = [
    dict(m1=1.0, m2=1.0, l1=1.0, l2=1.0, g=1.0),
    dict(m1=2.0, m2=0.5, l1=1.0, l2=1.7, g=1.0),
    dict(m1=0.3, m2=3.0, l1=1.2, l2=0.4, g=9.81),
]


def _states(n=64, seed=1):
    rng = np.random.default_rng(seed)
    y = np.empty((n, 4))
    y[:, :2] = rng.uniform(-6.0, 6.0, (n, 2))
    y[:, 2:] = rng.uniform(-4.0, 4.0, (n, 2))
    return y


def _pp(d):
    return pendulum_params(RunParams(time_unit="seconds", **d))


def _rhs_and_jac(device, model, pp, y, scalar=wp.float64):
    k, _ = kernels(model, "rk4", scalar)
    vec = wp.types.vector(4, scalar)
    mat = wp.types.matrix((4, 4), scalar)
    ya = wp.array(y.astype(np.float64 if scalar == wp.float64 else np.float32), dtype=vec, device=device)
    f = wp.empty(len(y), dtype=vec, device=device)
    jac = wp.empty(len(y), dtype=mat, device=device)
    wp.launch(k, dim=len(y), inputs=[pp, ya], outputs=[f, jac], device=device)
    return f.numpy().astype(np.float64), jac.numpy().astype(np.float64)


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("pset", range(len(PARAM_SETS)))
def test_jacobian_matches_central_differences(device, model, pset):
    pp = _pp(PARAM_SETS[pset])
    y = _states()
    _, jac = _rhs_and_jac(device, model, pp, y)
    eps = 1e-5  # truncation ~eps²·f''' and rounding ~1e-16·|f|/eps both stay below 1e-9 here
    fd = np.empty_like(jac)
    for j in range(4):
        dy = np.zeros(4)
        dy[j] = eps
        fp, _ = _rhs_and_jac(device, model, pp, y + dy)
        fm, _ = _rhs_and_jac(device, model, pp, y - dy)
        fd[:, :, j] = (fp - fm) / (2 * eps)
    scale = np.abs(jac).max(axis=(1, 2), keepdims=True) + 1.0
    np.testing.assert_array_less(np.abs(jac - fd) / scale, 1e-8)
    # the kinematic rows are exact
    np.testing.assert_array_equal(jac[:, 0], np.tile([0.0, 0.0, 1.0, 0.0], (len(y), 1)))
    np.testing.assert_array_equal(jac[:, 1], np.tile([0.0, 0.0, 0.0, 1.0], (len(y), 1)))


@functools.lru_cache(maxsize=None)
def _sympy_jacobian():
    """∂f/∂y derived independently: Euler–Lagrange equations of the coefficient-form
    Lagrangian, solved for the accelerations, differentiated, all by sympy."""
    sp = pytest.importorskip("sympy")
    a, b, c, d, e = sp.symbols("a b c d e", positive=True)
    t1, t2, w1, w2, q1, q2 = sp.symbols("t1 t2 w1 w2 q1 q2")  # q = accelerations
    T = sp.Rational(1, 2) * a * w1**2 + sp.Rational(1, 2) * b * w2**2 + c * w1 * w2 * sp.cos(t1 - t2)
    V = -d * sp.cos(t1) - e * sp.cos(t2)
    L = T - V
    # d/dt ∂L/∂ω_i with θ' = ω, ω' = q (chain rule), minus ∂L/∂θ_i
    dot = lambda expr: sum(sp.diff(expr, s) * ds for s, ds in ((t1, w1), (t2, w2), (w1, q1), (w2, q2)))  # noqa: E731
    eqs = [sp.expand(dot(sp.diff(L, w)) - sp.diff(L, t)) for w, t in ((w1, t1), (w2, t2))]
    sol = sp.solve(eqs, [q1, q2], dict=True)[0]
    f = sp.Matrix([w1, w2, sol[q1], sol[q2]])
    jac = f.jacobian(sp.Matrix([t1, t2, w1, w2]))
    return sp.lambdify((t1, t2, w1, w2, a, b, c, d, e), jac, "numpy")


@pytest.mark.parametrize("model", sorted(MODELS))
def test_jacobian_matches_sympy(device, model):
    jfun = _sympy_jacobian()
    d = PARAM_SETS[1]
    coeff = MODELS[model].host_coefficients(d["m1"], d["m2"], d["l1"], d["l2"], d["g"])
    y = _states(16, seed=7)
    _, jac = _rhs_and_jac(device, model, _pp(d), y)
    for k in range(len(y)):
        ref = np.array(jfun(*y[k], *coeff), dtype=np.float64)
        np.testing.assert_allclose(jac[k], ref, rtol=1e-11, atol=1e-11 * (1 + np.abs(ref).max()))


@pytest.mark.parametrize("model", sorted(MODELS))
def test_jacobian_is_even(device, model):
    """f is odd, so J(−y) = J(y): bitwise (the basis of the FTLE map's exact symmetry)."""
    pp = _pp(PARAM_SETS[2])
    y = _states(32, seed=3)
    _, j_plus = _rhs_and_jac(device, model, pp, y)
    _, j_minus = _rhs_and_jac(device, model, pp, -y)
    np.testing.assert_array_equal(j_plus, j_minus)


def _steps(device, model, integrator, pp, y, v, h, scalar=wp.float64):
    _, k = kernels(model, integrator, scalar)
    vec = wp.types.vector(4, scalar)
    npt = np.float64 if scalar == wp.float64 else np.float32
    ya = wp.array(y.astype(npt), dtype=vec, device=device)
    va = wp.array(v.astype(npt), dtype=vec, device=device)
    outs = [wp.empty(len(y), dtype=vec, device=device) for _ in range(3)]
    wp.launch(k, dim=len(y), inputs=[pp, scalar(h), ya, va], outputs=outs, device=device)
    return [o.numpy().astype(np.float64) for o in outs]


@pytest.mark.parametrize("integrator", sorted(k for k, v in SOLVERS.items() if not v.adaptive))
@pytest.mark.parametrize("model", sorted(MODELS))
def test_tangent_step_is_the_derivative_of_the_step(device, model, integrator):
    pp = _pp(PARAM_SETS[1])
    rng = np.random.default_rng(11)
    y = _states(32, seed=5)
    y[:, 2:] *= 0.5  # keep h·‖J‖ small enough for the Gauss fixed-point sweeps
    v = rng.normal(size=y.shape)
    h = 0.05
    y_plain, y_tan, v_tan = _steps(device, model, integrator, pp, y, v, h)
    # the state part is the integrator's own step
    np.testing.assert_allclose(y_tan, y_plain, rtol=1e-14, atol=1e-14)
    eps = 1e-6
    yp, _, _ = _steps(device, model, integrator, pp, y + eps * v, v, h)
    ym, _, _ = _steps(device, model, integrator, pp, y - eps * v, v, h)
    fd = (yp - ym) / (2 * eps)
    np.testing.assert_allclose(v_tan, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_tangent_step_float32_follows_float64(device):
    pp = _pp(PARAM_SETS[0])
    y = _states(16, seed=9)
    y[:, 2:] *= 0.5
    v = np.random.default_rng(2).normal(size=y.shape)
    y64, yt64, vt64 = _steps(device, "point", "rk4", pp, y, v, 0.01)
    y32, yt32, vt32 = _steps(device, "point", "rk4", pp, y, v, 0.01, scalar=wp.float32)
    np.testing.assert_allclose(yt32, yt64, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(vt32, vt64, rtol=1e-4, atol=1e-4 * np.abs(vt64).max())
