"""Systems from their Lagrangians: the generated equations against independent derivations.

* the accelerations against ``sympy.physics.mechanics.LagrangesMethod`` run on the chains'
  Cartesian positions (an independent derivation: no closed form of T is shared), n = 2, 3;
* the generated two-link code against the hand-written kernels it can stand for;
* energy conservation, the order of convergence and the small-angle normal modes for n = 3;
* the shipped generated modules are what the generator writes today.
"""

import math

import numpy as np
import pytest
import warp as wp

from dpwarp import systems
from dpwarp.kernels.ensemble import make_advance_kernel, make_energy_kernel, make_rhs_kernel
from dpwarp.kernels.models import MODELS, PendulumParams
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.lagrangian import Lagrangian, LagrangianError, derive, emit, load, symbols

sp = pytest.importorskip("sympy")

VALUES3 = {"m1": 1.0, "m2": 0.8, "m3": 0.6, "l1": 1.0, "l2": 0.9, "l3": 1.2, "g": 9.81}


def struct_of(model, values):
    if model.Params is PendulumParams:
        p = PendulumParams()
        for k in ("m1", "m2", "l1", "l2", "g"):
            setattr(p, k, float(values[k]))
        return p
    return model.params_struct(values)


def run_rhs(model, values, states, device):
    vec = wp.types.vector(2 * model.n, wp.float64)
    y = wp.array(states, dtype=vec, device=device)
    dy = wp.zeros_like(y)
    wp.launch(make_rhs_kernel(model, wp.float64), dim=len(states), inputs=[struct_of(model, values), y, dy],
              device=device)
    return dy.numpy()


def run_energy(model, values, states, device):
    vec = wp.types.vector(2 * model.n, wp.float64)
    y = wp.array(states, dtype=vec, device=device)
    e = wp.zeros(len(states), dtype=wp.float64, device=device)
    wp.launch(make_energy_kernel(model, wp.float64), dim=len(states), inputs=[struct_of(model, values), y, e],
              device=device)
    return e.numpy()


def advance(model, values, states, h, n_steps, device, solver="rk4"):
    vec = wp.types.vector(2 * model.n, wp.float64)
    y = wp.array(states, dtype=vec, device=device)
    wp.launch(make_advance_kernel(model, SOLVERS[solver], wp.float64), dim=len(states),
              inputs=[struct_of(model, values), wp.float64(h), int(n_steps), y], device=device)
    return y.numpy()


def random_states(n, count, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, (count, n))
    w = rng.normal(0.0, 2.0, (count, n))
    return np.concatenate([q, w], axis=1)


def lagranges_method_accelerations(n, rods, values, states):
    """Accelerations from SymPy's LagrangesMethod on the Cartesian positions of the chain."""
    from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols

    t = dynamicsymbols._t
    q = dynamicsymbols(" ".join(f"q{i}" for i in range(n)), seq=True)
    m = [sp.Float(values[f"m{i + 1}"], 30) for i in range(n)]
    l = [sp.Float(values[f"l{i + 1}"], 30) for i in range(n)]
    g = sp.Float(values["g"], 30)
    x = y = sp.Integer(0)
    T = V = sp.Integer(0)
    for k in range(n):
        if rods:
            xc, yc = x + l[k] / 2 * sp.sin(q[k]), y - l[k] / 2 * sp.cos(q[k])
            T += m[k] / 2 * (sp.diff(xc, t) ** 2 + sp.diff(yc, t) ** 2) + m[k] * l[k] ** 2 / 24 * sp.diff(q[k], t) ** 2
            V += m[k] * g * yc
        x, y = x + l[k] * sp.sin(q[k]), y - l[k] * sp.cos(q[k])
        if not rods:
            T += m[k] / 2 * (sp.diff(x, t) ** 2 + sp.diff(y, t) ** 2)
            V += m[k] * g * y
    lm = LagrangesMethod(T - V, q)
    lm.form_lagranges_equations()
    qd = [sp.diff(qi, t) for qi in q]
    args = list(q) + qd
    mass = sp.lambdify(args, lm.mass_matrix, "numpy")
    force = sp.lambdify(args, lm.forcing, "numpy")
    out = []
    for s in states:
        out.append(np.linalg.solve(np.array(mass(*s), float), np.array(force(*s), float).ravel()))
    return np.array(out)


@pytest.mark.parametrize("name, rods, values", [
    ("point", False, {"m1": 1.3, "m2": 0.7, "l1": 0.9, "l2": 1.4, "g": 9.81}),
    ("rod", True, {"m1": 1.0, "m2": 2.0, "l1": 1.0, "l2": 0.5, "g": 1.0}),
    ("triple", False, VALUES3),
    ("triple-rod", True, VALUES3),
])
def test_generated_accelerations_match_lagranges_method(name, rods, values, device):
    system = systems.get(name)
    states = random_states(system.n, 24, seed=len(name))
    got = run_rhs(system.generated, values, states, device)
    ref = lagranges_method_accelerations(system.n, rods, values, states)
    np.testing.assert_array_equal(got[:, :system.n], states[:, system.n:])
    np.testing.assert_allclose(got[:, system.n:], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def run_tangent(model, values, states, vectors, device):
    """``(f(y), J(y) v_1..v_m)`` of the generated tangent for ``states`` (count, 2n) and
    ``vectors`` (count, m, 2n); returns (count, 1 + m, 2n)."""
    count, m, d = vectors.shape
    vec = wp.types.vector(d * (1 + m), wp.float64)
    rhs_tangent = model.coefficient_rhs_tangent("native", m)
    coefficient_vector = model.coefficient_vector

    @wp.kernel(enable_backward=False, module="unique")
    def tangent_eval(params: model.Params, z: wp.array(dtype=vec), dz: wp.array(dtype=vec)):
        i = wp.tid()
        dz[i] = rhs_tangent(z[i], coefficient_vector(params, wp.float64(0.0)))

    z = wp.array(np.concatenate([states[:, None, :], vectors], axis=1).reshape(count, -1), dtype=vec, device=device)
    dz = wp.zeros_like(z)
    wp.launch(tangent_eval, dim=count, inputs=[struct_of(model, values), z, dz], device=device)
    return dz.numpy().reshape(count, 1 + m, d)


@pytest.mark.parametrize("name, rods, values, m", [
    ("point", False, {"m1": 1.3, "m2": 0.7, "l1": 0.9, "l2": 1.4, "g": 9.81}, 1),
    ("triple-rod", True, VALUES3, 6),
])
def test_generated_tangent_is_the_derivative_of_lagranges_method_accelerations(name, rods, values, m, device):
    """J v of the generated tangent equations against central differences of the independent
    LagrangesMethod accelerations (step 1e-5: truncation ~1e-10, rounding ~1e-11 relative)."""
    system = systems.get(name)
    n = system.n
    states = random_states(n, 6, seed=11)
    states[:, n:] *= 0.5
    rng = np.random.default_rng(5)
    vectors = rng.normal(size=(len(states), m, 2 * n))
    got = run_tangent(system.generated, values, states, vectors, device)
    np.testing.assert_allclose(got[:, 0], run_rhs(system.generated, values, states, device), rtol=0, atol=0)
    eps = 1e-5
    for j in range(m):
        up = lagranges_method_accelerations(n, rods, values, states + eps * vectors[:, j])
        down = lagranges_method_accelerations(n, rods, values, states - eps * vectors[:, j])
        ref = (up - down) / (2 * eps)
        np.testing.assert_array_equal(got[:, 1 + j, :n], vectors[:, j, n:])
        np.testing.assert_allclose(got[:, 1 + j, n:], ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())


@pytest.mark.parametrize("name", ["point", "rod"])
def test_generated_two_link_code_matches_the_hand_written_kernels(name, device):
    system = systems.get(name)
    values = {"m1": 1.1, "m2": 0.6, "l1": 1.0, "l2": 1.3, "g": 9.81}
    states = random_states(2, 64, seed=7)
    gen = run_rhs(system.generated, values, states, device)
    hand = run_rhs(MODELS[system.hand], values, states, device)
    np.testing.assert_allclose(gen, hand, rtol=1e-12, atol=1e-12 * np.abs(hand).max())
    e_gen = run_energy(system.generated, values, states, device)
    e_hand = run_energy(MODELS[system.hand], values, states, device)
    np.testing.assert_allclose(e_gen, e_hand, rtol=1e-12, atol=1e-12 * np.abs(e_hand).max())


def test_triple_pendulum_conserves_energy_and_converges_at_order_four(device):
    model = systems.get("triple").generated
    y0 = random_states(3, 4, seed=3)
    y0[:, 3:] *= 0.5
    e0 = run_energy(model, VALUES3, y0, device)
    t_end = 1.0
    errors, drift = [], []
    ref = advance(model, VALUES3, y0, t_end / 6400, 6400, device)
    hs = [t_end / 200, t_end / 400, t_end / 800]
    for h in hs:
        y = advance(model, VALUES3, y0, h, round(t_end / h), device)
        errors.append(np.abs(y - ref).max())
        drift.append(np.abs(run_energy(model, VALUES3, y, device) - e0).max())
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert 3.7 < slope < 4.3, (slope, errors)
    assert drift[-1] < 1e-6 * np.abs(e0).max(), drift
    assert drift[-1] < drift[0] / 8


def test_small_oscillations_have_the_normal_mode_frequencies(device):
    """Started along an eigenvector of M(0)⁻¹K with a tiny amplitude, the triple pendulum
    oscillates at that mode's frequency (V ≈ ½ Σ C_j θ_j²: K = diag C)."""
    system = systems.get("triple")
    v = VALUES3
    n = 3
    mu = lambda i, j: sum(v[f"m{k + 1}"] for k in range(max(i, j), n))  # noqa: E731
    M0 = np.array([[mu(i, j) * v[f"l{i + 1}"] * v[f"l{j + 1}"] for j in range(n)] for i in range(n)])
    K = np.diag(systems._point_weights(n, v))
    lam, vecs = np.linalg.eig(np.linalg.solve(M0, K))
    omegas = np.sqrt(lam.real)
    eps = 1e-6
    states = np.array([np.concatenate([eps * vecs[:, k].real / np.abs(vecs[:, k]).max(), np.zeros(n)])
                       for k in range(n)])
    # integrate one period of the slowest mode in fine steps, sampled
    period = 2 * math.pi / omegas.min()
    steps, samples = 4000, 400
    h = period * 1.5 / steps
    traj = [states]
    y = states
    for _ in range(samples):
        y = advance(system.generated, v, y, h, steps // samples, device)
        traj.append(y)
    traj = np.array(traj)  # (samples + 1, modes, 2n)
    dt = h * (steps // samples)
    for k in range(n):
        th = traj[:, k, int(np.argmax(np.abs(vecs[:, k].real)))]
        # the first downward zero crossing is a quarter period (started at rest at the maximum)
        i = int(np.argmax(th * np.sign(th[0]) < 0))
        t0 = dt * (i - 1 + th[i - 1] / (th[i - 1] - th[i]))
        assert t0 * 4 == pytest.approx(2 * math.pi / omegas[k], rel=1e-4), k


def test_flip_energy_is_the_least_upright_energy():
    """No state with an arm at ±π has energy below flip_energy (random search), and it is reached."""
    for name in ("triple", "triple-rod", "chain-4"):
        system = systems.get(name)
        v = system.values()
        bound = system.flip_energy(v)
        c = (systems._rod_weights if "rod" in name else systems._point_weights)(system.n, v)
        k = int(np.argmin([ck - (sum(c) - ck) for ck in c]))
        q = np.zeros(system.n)
        q[k] = math.pi
        assert -(np.array(c) @ np.cos(q)) == pytest.approx(bound)
        rng = np.random.default_rng(1)
        for _ in range(200):
            q = rng.uniform(-math.pi, math.pi, system.n)
            q[rng.integers(system.n)] = math.pi
            assert -(np.array(c) @ np.cos(q)) >= bound - 1e-12


def test_shipped_generated_modules_are_up_to_date():
    import pathlib

    folder = pathlib.Path(systems.__file__).resolve().parent.parent / "kernels" / "generated"
    if not folder.is_dir():
        pytest.skip("an installed package: the sources are checked in a checkout")
    for system in systems.SYSTEMS.values():
        path = folder / (system.module.rpartition(".")[2] + ".py")
        assert path.read_text(encoding="utf-8") == systems.generated_source(system), \
            f"{path.name} is stale: python -m tools.generate_systems"


def test_a_new_lagrangian_is_derived_once_and_cached(tmp_path, device):
    """A spring pendulum-like system of one angle (T = ½ m l² ω², V = −m g l cos θ + ½ k θ²):
    generated into the cache folder, loaded again from it, and correct."""
    (th,), (om,), (m, l, g, k) = symbols(1, ("m", "l", "g", "k"))
    lag = Lagrangian("torsion", m * l**2 * om**2 / 2, -m * g * l * sp.cos(th) + k * th**2 / 2, (th,), (om,),
                     (m, l, g, k))
    mod = load(lag, tmp_path)
    files = list(tmp_path.glob("torsion_*.py"))
    assert len(files) == 1 and mod.KEY == lag.key()
    assert load(lag, tmp_path) is mod
    values = {"m": 2.0, "l": 0.5, "g": 9.81, "k": 0.3}
    states = np.array([[0.7, 1.5], [-2.0, 0.1]])
    got = run_rhs(mod.MODEL, values, states, device)
    want = (-2.0 * 9.81 * 0.5 * np.sin(states[:, 0]) - 0.3 * states[:, 0]) / (2.0 * 0.25)
    np.testing.assert_allclose(got[:, 1], want, rtol=1e-13)


def test_bad_lagrangians_are_refused_with_a_reason():
    (th,), (om,), (m, l, g) = symbols(1, ("m", "l", "g"))
    with pytest.raises(LagrangianError, match="quadratic"):
        derive(Lagrangian("bad", m * om**3, -g * sp.cos(th), (th,), (om,), (m, l, g)))
    with pytest.raises(LagrangianError, match="velocities"):
        Lagrangian("bad", m * om**2, om * sp.cos(th), (th,), (om,), (m, l, g))
    x = sp.Symbol("x")
    with pytest.raises(LagrangianError, match="neither"):
        Lagrangian("bad", m * om**2 * x, sp.cos(th), (th,), (om,), (m, l, g))
    with pytest.raises(LagrangianError, match="identifier"):
        Lagrangian("bad name", m * om**2, sp.cos(th), (th,), (om,), (m, l, g))
    assert "def make_rhs" in emit(derive(Lagrangian("fine", m * om**2, -sp.cos(th), (th,), (om,), (m, l, g))))


CARTESIAN_POINT = '''
"""The paper's double pendulum written from the bodies' positions (no closed form)."""
import sympy as sp

q = sp.symbols("a b", real=True)
w = sp.symbols("wa wb", real=True)
m1, m2, l1, l2, g = sp.symbols("m1 m2 l1 l2 g", positive=True)
params = {m1: 1.0, m2: 1.0, l1: 1.0, l2: 1.0, g: 1.0}
x1, y1 = l1 * sp.sin(q[0]), -l1 * sp.cos(q[0])
x2, y2 = x1 + l2 * sp.sin(q[1]), y1 - l2 * sp.cos(q[1])
v = lambda x: sum(sp.diff(x, qi) * wi for qi, wi in zip(q, w))
T = m1 * (v(x1) ** 2 + v(y1) ** 2) / 2 + m2 * (v(x2) ** 2 + v(y2) ** 2) / 2
V = m1 * g * y1 + m2 * g * y2
NAME = "cartesian_point"
'''


def test_a_system_file_reproduces_the_hand_written_map(tmp_path, device):
    """--system FILE.py: T and V from the bodies' positions, derived on first use; its map is the
    hand-written point model's (same statuses, the energy skip found from V's form, early flips
    to 1e-10), a parameter set by name changes it, and the run's key names the Lagrangian."""
    from dpwarp.flipmap import compute_flip_map
    from dpwarp.params import ParamError, RunParams

    path = tmp_path / "cartesian_point.py"
    path.write_text(CARTESIAN_POINT)
    os_env = {"DPWARP_CACHE": str(tmp_path / "cache")}
    import os
    old = {k: os.environ.get(k) for k in os_env}
    os.environ.update(os_env)
    try:
        p = RunParams(model=str(path), res=40, t_max=15.0, values=(("m2", 0.7),))
        hand = RunParams(model="point", res=40, t_max=15.0, m2=0.7)  # natural units: l1 = g = 1
        a = compute_flip_map(p, device=device, progress=False)
        b = compute_flip_map(hand, device=device, progress=False)
        assert (a.status == b.status).mean() >= 0.999
        early = (a.status == 1) & (b.status == 1) & (b.values < 5.0)
        assert early.sum() > 50
        np.testing.assert_allclose(a.values[early], b.values[early], rtol=0, atol=1e-10)
        assert p.to_dict()["system_key"] == p.system.key and len(list((tmp_path / "cache").rglob("*.py"))) == 1
        with pytest.raises(ParamError) as e:
            RunParams(model=str(path), values=(("k", 1.0),))
        assert e.value.option == "--param" and "no parameter" in e.value.message
        with pytest.raises(ParamError) as e:
            RunParams(model=str(path), masses=(1.0, 2.0))
        assert e.value.option == "--m"
        bad = tmp_path / "bad.py"
        bad.write_text("import sympy as sp\nq = (sp.Symbol('a'),)\n")
        with pytest.raises(ParamError) as e:
            RunParams(model=str(bad))
        assert e.value.option == "--system" and "must define" in e.value.message
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
