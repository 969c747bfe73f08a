"""Integrators: validated tableaux, measured order of convergence, energy drift, SciPy agreement."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dpwarp.kernels.integrators import RK4_TABLEAU, ButcherTableau, needed_stages
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.trajectory import energies, integrate
from physics_reference import reference_rhs

C = (1.0, 1.0, 1.0, 1.0, 9.81)  # the paper's system: m1 = m2 = l1 = l2 = 1, g = 9.81 (seconds)
REGULAR = (0.3, -0.2, 0.0, 0.0)  # small swing: regular, near-linear orbit
CHAOTIC = (2.0, 2.0, 0.0, 0.0)  # both arms at 2 rad, at rest: chaotic


def reference(y0, t, model="point", constants=C):
    return solve_ivp(reference_rhs(model, constants), (0.0, t), y0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]


def test_tableau_validation():
    with pytest.raises(ValueError, match="sum to"):
        ButcherTableau(a=((0.0,),), b=(0.5,), c=(0.0,), order=1)
    with pytest.raises(ValueError, match="row 1"):
        ButcherTableau(a=((0.0, 0.0), (0.4, 0.0)), b=(0.5, 0.5), c=(0.0, 0.5), order=2)
    with pytest.raises(ValueError, match="explicit"):
        ButcherTableau(a=((0.5, 0.0), (0.0, 0.5)), b=(0.5, 0.5), c=(0.5, 0.5), order=2)
    with pytest.raises(ValueError, match="shapes"):
        ButcherTableau(a=((0.0, 0.0),), b=(1.0,), c=(0.0,), order=1)
    with pytest.raises(Exception):  # frozen
        RK4_TABLEAU.order = 5


def test_unused_stages_are_dropped():
    assert SOLVERS["rk4"].rhs_evaluations == 4
    assert SOLVERS["dopri5"].rhs_evaluations == 6  # the FSAL stage feeds only the error estimate
    assert needed_stages(SOLVERS["dopri5"].tableau) == (True,) * 6 + (False,)


@pytest.mark.parametrize("name, dts, order", [
    ("rk4", (0.04, 0.02, 0.01, 0.005), 4),
    ("gauss4", (0.04, 0.02, 0.01, 0.005), 4),
    ("dopri5", (0.08, 0.04, 0.02, 0.01), 5),
])
def test_order_of_convergence(name, dts, order, device):
    """Slope of log(error) against log(dt) on a regular orbit, error against DOP853 at rtol 1e-13."""
    t = 2.0
    ref = reference(REGULAR, t)
    errs = [np.abs(integrate("point", [REGULAR], t, dt, C, name, device=device)[0] - ref).max() for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - order) < 0.3, (errs, slope)


@pytest.mark.parametrize("name, bound", [("rk4", 1e-6), ("dopri5", 1e-7), ("gauss4", 1e-8)])
def test_energy_drift_on_a_regular_orbit(name, bound, device):
    """max |E(t) − E(0)| / (d + e) over t ≤ 200 s at dt = 0.01 s stays below ``bound``.

    d + e = (m1 + m2) g l1 + m2 g l2 is the depth of the potential well. Measured: rk4 3.2e-7,
    dopri5 9.7e-9, gauss4 7.1e-10 (symplectic: no secular drift).
    """
    y = np.array([REGULAR])
    e0 = energies("point", y, C, device=device)[0]
    scale = 2 * 9.81 + 9.81
    drift = 0.0
    for _ in range(100):
        y = integrate("point", y, 2.0, 0.01, C, name, device=device)
        drift = max(drift, abs(energies("point", y, C, device=device)[0] - e0) / scale)
    assert drift < bound


@pytest.mark.parametrize("model", ["point", "rod"])
def test_short_chaotic_trajectory_matches_dop853(model, device):
    """RK4 at h = 1e-3 over 5 time units of a chaotic start agrees with DOP853 (rtol 1e-12).

    Tolerance: RK4's global error is C·h⁴; the Richardson estimate |y_h − y_{h/2}|·16/15
    measures it on this very trajectory, and the difference to DOP853 must not exceed
    twice that estimate (nor 1e-5 in absolute terms; measured 5e-8 point, 2e-6 rod).
    """
    t = 5.0
    ref = solve_ivp(reference_rhs(model, C), (0, t), CHAOTIC,
                    method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    yh = integrate(model, [CHAOTIC], t, 1e-3, C, "rk4", device=device)[0]
    yh2 = integrate(model, [CHAOTIC], t, 5e-4, C, "rk4", device=device)[0]
    richardson = np.abs(yh - yh2).max() * 16 / 15
    err = np.abs(yh - ref).max()
    assert err < 1e-5
    assert err < 2 * richardson
    # and the higher-order method is much closer still
    assert np.abs(integrate(model, [CHAOTIC], t, 1e-3, C, "dopri5", device=device)[0] - ref).max() < err / 10


def test_float32_and_float64_share_one_source(device):
    """Both precisions come from the same kernel factory and agree to float32 accuracy."""
    y64 = integrate("rod", [REGULAR], 1.0, 0.01, C, "rk4", "float64", device)
    y32 = integrate("rod", [REGULAR], 1.0, 0.01, C, "rk4", "float32", device)
    np.testing.assert_allclose(y32, y64, atol=1e-5)
