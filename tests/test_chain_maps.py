"""Flip maps of systems of any number of links, through the one advance driver.

* a triple pendulum's flip times, on a plane through its angle space with a fixed third
  angle, against SciPy's DOP853 with event location on independently derived equations
  (SymPy's LagrangesMethod on the Cartesian positions);
* the equations generated for the two-link systems against the hand-written kernels, on
  whole maps: the same statuses (≥ 99.9 %) and the early flips to 1e-10;
* the mirror symmetry of a triple map; every other kind of map of a triple pendulum: its FTLE
  against SciPy neighbours, horizon, energy drift and trust.
"""

import math

import numpy as np
import pytest

from physics_reference import lagranges_rhs, scipy_flip_time

from dpwarp.flipmap import compute_flip_map
from dpwarp.kernels.status import MapStatus, Status
from dpwarp.kinds import MapOptions
from dpwarp.maps import compute_map
from dpwarp.params import ParamError, RunParams

scipy_integrate = pytest.importorskip("scipy.integrate")
sp = pytest.importorskip("sympy")


def pixel_angles(params):
    """Start angles of the window's pixel centres (θ on the x axis, θ on the y axis)."""
    res = params.res
    d1, d2 = 2 * params.span1 / res, 2 * params.span2 / res
    x = params.center1 + (np.arange(res) - 0.5 * (res - 1)) * d1
    y = params.center2 - (np.arange(res) - 0.5 * (res - 1)) * d2
    return x, y


def test_triple_pendulum_flip_times_match_scipy_event_location(device):
    params = RunParams(model="triple", masses=(1.0, 0.8, 0.6), lengths=(1.0, 0.9, 1.2), plane=(1, 3), fixed=(0.5,),
                       res=6, t_max=6.0, dt=0.002, span1=2.8, span2=2.8)
    m = compute_flip_map(params, device=device, progress=False)
    f = lagranges_rhs(3, params.system_values())
    xs, ys = pixel_angles(params)
    checked = 0
    for r in range(params.res):
        for c in range(params.res):
            y0 = np.zeros(6)
            y0[0], y0[2], y0[1] = xs[c], ys[r], 0.5
            ref = scipy_flip_time(f, y0, 3, params.t_max)
            if m.status[r, c] == Status.LOW_ENERGY:
                assert ref is None
                continue
            if ref is None:
                assert m.status[r, c] == Status.NO_FLIP, (r, c, m.values[r, c])
                continue
            assert m.status[r, c] == Status.FLIPPED, (r, c, ref)
            # rk4 at h = 0.002 and a cubic Hermite root: measured within 1e-9 on these starts
            assert m.values[r, c] == pytest.approx(ref, abs=1e-7), (r, c)
            checked += 1
    assert checked >= 6


@pytest.mark.parametrize("integrator", ["rk4", "dopri54"])
def test_generated_two_link_maps_match_the_hand_written_kernels(integrator, device):
    base = RunParams(model="point", m2=0.7, l2=1.3, res=48, t_max=20.0, dt=0.01, integrator=integrator)
    hand = compute_flip_map(base, device=device, progress=False)
    gen = compute_flip_map(base.replace(generated=True), device=device, progress=False)
    same = (hand.status == gen.status).mean()
    assert same >= 0.999, same
    early = (hand.status == Status.FLIPPED) & (gen.status == Status.FLIPPED) & (hand.values < 5.0)
    assert early.sum() > 100
    np.testing.assert_allclose(gen.values[early], hand.values[early], rtol=0, atol=1e-10)


def test_triple_map_is_mirror_symmetric_and_skips_low_energy(device):
    m = compute_flip_map(RunParams(model="triple", res=20, t_max=4.0, dt=0.01), device=device, progress=False)
    assert np.array_equal(m.status, m.status[::-1, ::-1])
    assert np.array_equal(np.nan_to_num(m.values, nan=-1), np.nan_to_num(m.values[::-1, ::-1], nan=-1))
    # near the bottom no arm can reach the top: skipped without integrating
    assert m.status[10, 10] == Status.LOW_ENERGY and (m.status == Status.FLIPPED).any()


def test_triple_ftle_matches_the_growth_of_scipy_neighbours(device):
    """The triple pendulum's FTLE by its generated tangent equations against ln‖δ(T)‖/T of two
    SciPy DOP853 neighbours ±ε δθ1 of the independent LagrangesMethod equations (central
    difference: relative error ~ε² e^{2λT}, rounding ~1e-12/ε)."""
    params = RunParams(model="triple", res=4, t_max=3.0, dt=0.002, span1=2.0, span2=2.0)
    m = compute_map("ftle", params, device=device, progress=False)
    assert (m.status == int(MapStatus.DONE)).all()
    f = lagranges_rhs(3, params.system_values())
    xs, ys = pixel_angles(params)
    eps = 1e-6
    for r, c in [(0, 0), (1, 2), (3, 1)]:
        y0 = np.zeros(6)
        y0[0], y0[1] = xs[c], ys[r]
        ends = []
        for sgn in (1.0, -1.0):
            y = y0.copy()
            y[0] += sgn * eps
            ends.append(scipy_integrate.solve_ivp(f, (0.0, params.t_max), y, method="DOP853", rtol=1e-12,
                                                  atol=1e-12).y[:, -1])
        ref = math.log(np.linalg.norm((ends[0] - ends[1]) / (2 * eps))) / params.t_max
        assert m.values[r, c] == pytest.approx(ref, rel=1e-5, abs=1e-6), (r, c)


def test_every_kind_maps_a_triple_pendulum(device):
    """Horizon, energy drift and trust of a triple pendulum: mirror-symmetric bit for bit where
    the kind is, the drift falling at the solver's order, the twin leaving its tolerance."""
    params = RunParams(model="triple", res=6, t_max=4.0, dt=0.01, span1=2.5, span2=2.5)
    h = compute_map("horizon", params.replace(t_max=20.0), MapOptions(delta0=1e-5), device=device, progress=False)
    assert (h.status == int(MapStatus.SEPARATED)).any()
    assert np.array_equal(h.status, h.status[::-1, ::-1])
    assert np.array_equal(np.nan_to_num(h.values, nan=-1), np.nan_to_num(h.values[::-1, ::-1], nan=-1))
    e1 = compute_map("energy", params, device=device, progress=False)
    e2 = compute_map("energy", params.replace(dt=0.005), device=device, progress=False)
    assert (e1.status == int(MapStatus.DONE)).all()
    calm = e1.values > 1e-13  # (starts whose drift is above rounding)
    ratio = np.median(e1.values[calm] / e2.values[calm])
    assert 12 < ratio < 20, ratio  # rk4: 2⁴ = 16
    t = compute_map("trust", params, device=device, progress=False)
    assert set(np.unique(t.status)) <= {int(c) for c in MapStatus} | {int(c) for c in Status}
    assert (t.status == int(MapStatus.TRUSTED)).any() or (t.status == int(MapStatus.TRUSTED_NO_FLIP)).any()


@pytest.mark.matrix
def test_adaptive_sensitivity_maps_of_a_triple_pendulum(device):
    """The embedded pairs carry the tangent and the twin of n links too: the triple pendulum's
    FTLE at a tight rtol equals the fixed-step map's (rk4 at dt 0.002: error ~1e-9) within
    1e-6, and its horizon map gives the same separation times within 1e-3 (a time found to a
    step of the pair, on a trajectory that agrees with rk4's to rtol)."""
    params = RunParams(model="triple", res=4, t_max=3.0, dt=0.002, span1=2.0, span2=2.0)
    fixed = compute_map("ftle", params, device=device, progress=False)
    pair = compute_map("ftle", params.replace(integrator="dopri54", rtol=1e-11, atol=1e-13), device=device,
                       progress=False)
    assert (pair.status == int(MapStatus.DONE)).all()
    assert np.allclose(pair.values, fixed.values, rtol=0, atol=1e-6), np.abs(pair.values - fixed.values).max()
    opts = MapOptions(delta0=1e-5)
    hp = params.replace(t_max=20.0, dt=0.01)
    h_fixed = compute_map("horizon", hp.replace(dt=0.002), opts, device=device, progress=False)
    h_pair = compute_map("horizon", hp.replace(integrator="dopri54", rtol=1e-11, atol=1e-13), opts, device=device,
                         progress=False)
    assert np.array_equal(h_pair.status, h_fixed.status)
    both = np.isfinite(h_fixed.values)
    assert both.any() and np.allclose(h_pair.values[both], h_fixed.values[both], rtol=0, atol=1e-3)
