"""Independent references for the tests: the equations of motion derived symbolically (sympy)
from the bodies' positions, evaluated with NumPy — no dpwarp or Warp code involved."""

import functools

import numpy as np
import sympy as sp


@functools.lru_cache(maxsize=None)
def symbolic(model):
    """Accelerations and energy of ``model`` from L = T − V built from body positions (sympy),
    as NumPy functions of ``(q1, q2, w1, w2, m1, m2, l1, l2, g)``."""
    args, (a1, a2), energy = equations(model)
    return sp.lambdify(args, [a1, a2], "numpy"), sp.lambdify(args, energy, "numpy")


@functools.lru_cache(maxsize=None)
def symbolic_variational(model):
    """``F(q1, q2, w1, w2, m1, m2, l1, l2, g) -> (f, J)``: the first-order field f = (ω1, ω2,
    α1, α2) of ``model`` and its (4, 4) Jacobian with respect to (θ1, θ2, ω1, ω2),
    differentiated by sympy (common subexpressions shared: fast enough for tight solve_ivp runs)."""
    args, accel, _ = equations(model)
    field = sp.Matrix([args[2], args[3], *accel])
    return sp.lambdify(args, [field, field.jacobian(sp.Matrix(args[:4]))], "numpy", cse=True)


@functools.lru_cache(maxsize=None)
def momentum_jacobian(model):
    """``P(q1, q2, w1, w2, m1, m2, l1, l2, g) -> (4, 4)``: the Jacobian ∂(θ1, θ2, p1, p2)/∂(θ1,
    θ2, ω1, ω2) of ``model``'s canonical momenta p_i = ∂T/∂ω_i (= ∂E/∂ω_i: V has no ω), from
    the symbolic energy."""
    args, _, energy = equations(model)
    q1, q2, w1, w2 = args[:4]
    coords = sp.Matrix([q1, q2, sp.diff(energy, w1), sp.diff(energy, w2)])
    return sp.lambdify(args, coords.jacobian(sp.Matrix(args[:4])), "numpy", cse=True)


@functools.lru_cache(maxsize=None)
def equations(model):
    """``(args, (α1, α2), energy)``: the symbols ``(q1, q2, w1, w2, m1, m2, l1, l2, g)`` and the
    sympy expressions of the accelerations and the energy of ``model``."""
    t = sp.Symbol("t")
    m1, m2, l1, l2, g = sp.symbols("m1 m2 l1 l2 g", positive=True)
    th1, th2 = sp.Function("th1")(t), sp.Function("th2")(t)
    # positions of the bodies' reference points (pivot at the origin, y up)
    x1, y1 = l1 * sp.sin(th1), -l1 * sp.cos(th1)
    x2, y2 = x1 + l2 * sp.sin(th2), y1 - l2 * sp.cos(th2)
    if model == "point":
        bodies = [(m1, x1, y1, 0, th1), (m2, x2, y2, 0, th2)]
    else:  # uniform rods: centres at mid-length, I = m l²/12 about the centre
        bodies = [
            (m1, x1 / 2, y1 / 2, m1 * l1**2 / 12, th1),
            (m2, x1 + (x2 - x1) / 2, y1 + (y2 - y1) / 2, m2 * l2**2 / 12, th2),
        ]
    T = sum(m * (sp.diff(x, t) ** 2 + sp.diff(y, t) ** 2) / 2 + inertia * sp.diff(th, t) ** 2 / 2 for m, x, y, inertia, th in bodies)
    V = sum(m * g * y for m, x, y, inertia, th in bodies)
    L = T - V
    eqs = [sp.diff(sp.diff(L, sp.diff(q, t)), t) - sp.diff(L, q) for q in (th1, th2)]
    a1, a2, w1, w2, q1, q2 = sp.symbols("a1 a2 w1 w2 q1 q2")
    subs = {sp.diff(th1, t, 2): a1, sp.diff(th2, t, 2): a2}
    eqs = [e.subs(subs) for e in eqs]
    subs = {sp.diff(th1, t): w1, sp.diff(th2, t): w2}
    eqs = [e.subs(subs).subs({th1: q1, th2: q2}) for e in eqs]
    sol = sp.solve(eqs, [a1, a2], dict=True)[0]
    energy = (T + V).subs(subs).subs({th1: q1, th2: q2})
    args = (q1, q2, w1, w2, m1, m2, l1, l2, g)
    return args, (sol[a1], sol[a2]), energy


def reference_rhs(model, constants):
    """``f(t, y)`` for SciPy's solve_ivp from the symbolic accelerations of ``model``."""
    accel, _ = symbolic(model)

    def f(_t, y):
        a1, a2 = accel(y[0], y[1], y[2], y[3], *constants)
        return np.array([y[2], y[3], a1, a2], dtype=np.float64)

    return f


@functools.lru_cache(maxsize=None)
def scalar_accelerations(model):
    """:func:`equations`' accelerations as one fast function of Python floats (``math``,
    common subexpressions once): ``(q1, q2, w1, w2, m1, m2, l1, l2, g) -> [α1, α2]``."""
    args, (a1, a2), _ = equations(model)
    return sp.lambdify(args, [a1, a2], "math", cse=True)


def reference_variational_rhs(model, constants, eps: float = 1e-6):
    """``f(t, z)`` for SciPy's solve_ivp of the state and a 4×4 tangent matrix ``V`` (its columns
    the tangent vectors; z = (y, V row-major), 20 components): ``(f(y), J(y) V)``, the
    Jacobian ``J`` by central differences of the symbolic accelerations (step ``eps`` times
    max(1, |y_j|); error ~1e-10 relative, far below what the tests compare)."""
    accel = scalar_accelerations(model)

    def f4(y):
        a1, a2 = accel(y[0], y[1], y[2], y[3], *constants)
        return np.array([y[2], y[3], a1, a2], dtype=np.float64)

    def f(_t, z):
        y = z[:4]
        J = np.empty((4, 4))
        for j in range(4):
            h = eps * max(1.0, abs(y[j]))
            d = np.zeros(4)
            d[j] = h
            J[:, j] = (f4(y + d) - f4(y - d)) / (2.0 * h)
        return np.concatenate([f4(y), (J @ z[4:].reshape(4, 4)).ravel()])

    return f


def lagranges_rhs(n, values):
    """``f(t, y)`` of a chain of point masses from SymPy's LagrangesMethod (Cartesian derivation)."""
    from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols

    t = dynamicsymbols._t
    q = dynamicsymbols(" ".join(f"q{i}" for i in range(n)), seq=True)
    x = y = sp.Integer(0)
    T = V = sp.Integer(0)
    for k in range(n):
        x, y = x + values[f"l{k + 1}"] * sp.sin(q[k]), y - values[f"l{k + 1}"] * sp.cos(q[k])
        T += values[f"m{k + 1}"] / 2 * (sp.diff(x, t) ** 2 + sp.diff(y, t) ** 2)
        V += values[f"m{k + 1}"] * values["g"] * y
    lm = LagrangesMethod(T - V, q)
    lm.form_lagranges_equations()
    args = list(q) + [sp.diff(qi, t) for qi in q]
    mass = sp.lambdify(args, lm.mass_matrix, "numpy")
    force = sp.lambdify(args, lm.forcing, "numpy")

    def f(_t, s):
        a = np.linalg.solve(np.array(mass(*s), float), np.array(force(*s), float).ravel())
        return np.concatenate([s[n:], a])

    return f


def scipy_flip_time(f, y0, n, t_max):
    """First time any of the ``n`` angles ``y[0:n]`` reaches ±π (radians) along ``dy/dt =
    f(t, y)`` from ``y0``, by SciPy's DOP853 event location (rtol = atol = 1e-12), or None
    when none does by ``t_max`` (time units)."""
    import math

    from scipy.integrate import solve_ivp

    events = []
    for i in range(n):
        for sign in (1.0, -1.0):
            ev = (lambda i, sign: lambda t, s: s[i] - sign * math.pi)(i, sign)
            ev.terminal = True
            events.append(ev)
    sol = solve_ivp(f, (0.0, t_max), y0, method="DOP853", rtol=1e-12, atol=1e-12, events=events)
    times = [e[0] for e in sol.t_events if len(e)]
    return min(times) if times else None
