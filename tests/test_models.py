"""The device equations of motion equal an independent symbolic Euler–Lagrange derivation."""

import numpy as np
import pytest
from physics_reference import symbolic

from dpwarp.kernels.models import MODELS
from dpwarp.trajectory import derivatives, energies

CONSTANTS = [(1.0, 1.0, 1.0, 1.0, 9.81), (0.7, 2.3, 1.4, 0.6, 3.7), (3.0, 0.25, 0.5, 2.0, 1.0)]


def random_states(n, seed):
    rng = np.random.default_rng(seed)
    y = np.empty((n, 4))
    y[:, :2] = rng.uniform(-np.pi, np.pi, (n, 2))
    y[:, 2:] = rng.uniform(-4.0, 4.0, (n, 2))
    return y


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("constants", CONSTANTS)
def test_accelerations_match_euler_lagrange(model, constants, device):
    accel, _ = symbolic(model)
    y = random_states(200, seed=hash((model, constants)) % 2**32)
    want = np.array(accel(y[:, 0], y[:, 1], y[:, 2], y[:, 3], *constants)).T
    got = derivatives(model, y, constants, device=device)
    np.testing.assert_array_equal(got[:, :2], y[:, 2:])  # θ' = ω exactly
    scale = np.abs(want).max()
    np.testing.assert_allclose(got[:, 2:], want, rtol=1e-11, atol=1e-12 * scale)
    got32 = derivatives(model, y, constants, precision="float32", device=device)
    np.testing.assert_allclose(got32[:, 2:], want, rtol=1e-4, atol=1e-5 * scale)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_energy_matches_lagrangian(model, device):
    _, energy = symbolic(model)
    constants = CONSTANTS[1]
    y = random_states(100, seed=7)
    want = energy(y[:, 0], y[:, 1], y[:, 2], y[:, 3], *constants)
    np.testing.assert_allclose(energies(model, y, constants, device=device), want, rtol=1e-12, atol=1e-12)


def test_identical_rods_are_wikipedias_lagrangian(device):
    """For identical rods, T = (1/6) m l² (ω2² + 4ω1² + 3ω1ω2 cos Δ), V = −(1/2) m g l (3 cos θ1 + cos θ2)."""
    m, l, g = 1.3, 0.8, 9.81
    y = random_states(50, seed=3)
    q1, q2, w1, w2 = y.T
    want = m * l * l / 6 * (w2**2 + 4 * w1**2 + 3 * w1 * w2 * np.cos(q1 - q2)) - 0.5 * m * g * l * (3 * np.cos(q1) + np.cos(q2))
    np.testing.assert_allclose(energies("rod", y, (m, m, l, l, g), device=device), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_host_coefficients_agree_with_device_energy(model, device):
    """host_coefficients (used for the energy bound) describe the same V as the device."""
    constants = CONSTANTS[2]
    _, _, _, d, e = MODELS[model].host_coefficients(*constants)
    y = random_states(20, seed=11)
    y[:, 2:] = 0.0
    np.testing.assert_allclose(energies(model, y, constants, device=device), -d * np.cos(y[:, 0]) - e * np.cos(y[:, 1]), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_flip_energy_is_the_least_energy_of_an_upright_arm(model):
    """Brute force over a fine grid of configurations at rest: min V with either arm upright."""
    constants = CONSTANTS[1]
    q = np.linspace(-np.pi, np.pi, 2001)
    _, energy = symbolic(model)
    rest = lambda a, b: energy(a, b, 0 * a, 0 * b, *constants)  # noqa: E731
    up1 = rest(np.full_like(q, np.pi), q).min()
    up2 = rest(q, np.full_like(q, np.pi)).min()
    assert MODELS[model].flip_energy(*constants) == pytest.approx(min(up1, up2), abs=1e-9)
