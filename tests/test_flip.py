"""Flip-time maps: detection and interpolation, the energy skip, symmetry, tiling invariance."""

import numpy as np
import pytest
import warp as wp
from scipy.integrate import solve_ivp

from dpwarp.flipmap import compute_flip_map, flip_energy_bound
from dpwarp.grid import axes
from dpwarp.kernels.flip import hermite_crossing
from dpwarp.kernels.status import Status
from dpwarp.params import RunParams
from physics_reference import reference_rhs

ROD = RunParams(model="rod", res=24, t_max=12.0, dt=0.01)


@wp.kernel
def crossing_kernel(cases: wp.array(dtype=wp.vec4d), target: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    v = cases[i]
    out[i] = hermite_crossing(v[0], v[1], v[2], v[3], target[i])


def hermite(s, th0, th1, d0, d1):
    return (2 * s**3 - 3 * s**2 + 1) * th0 + (s**3 - 2 * s**2 + s) * d0 + (-2 * s**3 + 3 * s**2) * th1 + (s**3 - s**2) * d1


def test_hermite_crossing_finds_the_root_of_the_cubic(device):
    rng = np.random.default_rng(0)
    cases, targets, want = [], [], []
    while len(cases) < 200:
        th0 = rng.uniform(2.5, 3.1)
        th1 = rng.uniform(np.pi + 1e-6, 3.8)
        d0, d1 = rng.uniform(0.0, 1.5, 2)
        s = np.linspace(0, 1, 20001)
        f = hermite(s, th0, th1, d0, d1) - np.pi
        first = np.argmax(f >= 0)
        if np.any(np.diff(np.sign(f)) < 0):  # cubic dips back: not a single crossing
            continue
        sign = rng.choice([-1.0, 1.0])  # also falling through −π, the mirror case
        cases.append(sign * np.array([th0, th1, d0, d1]))
        targets.append(sign * np.pi)
        # refine the bracketing grid root by bisection in float64
        lo, hi = s[first - 1], s[first]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if hermite(mid, th0, th1, d0, d1) < np.pi else (lo, mid)
        want.append(0.5 * (lo + hi))
    out = wp.zeros(len(cases), dtype=wp.float64, device=device)
    wp.launch(crossing_kernel, len(cases), inputs=[wp.array(np.array(cases), dtype=wp.vec4d, device=device),
                                                   wp.array(np.array(targets), dtype=wp.float64, device=device)],
              outputs=[out], device=device)
    np.testing.assert_allclose(out.numpy(), want, atol=1e-12)


def reference_flip_time(model, y0, t_max, constants=(1.0, 1.0, 1.0, 1.0, 1.0)):
    f = reference_rhs(model, constants)
    events = [lambda _t, y, k=k, s=s: y[k] - s * np.pi for k in (0, 1) for s in (1, -1)]
    for e in events:
        e.terminal = True
    sol = solve_ivp(f, (0, t_max), y0, method="DOP853", rtol=1e-12, atol=1e-12, events=events)
    times = [t[0] for t in sol.t_events if len(t)]
    return min(times) if times else np.nan


@pytest.mark.parametrize("model", ["rod", "point"])
def test_flip_times_match_an_event_located_reference(model, device):
    """Early flips (t ≤ 6, well inside the predictable horizon) agree with DOP853 event location.

    RK4's state error at h = 0.01 is ~1e-8 here and the Hermite interpolant is O(h⁴): the
    flip time must agree to 1e-5 time units; a time rounded up to the step end would be off
    by up to h = 1e-2.
    """
    p = RunParams(model=model, res=12, t_max=4.0 if model == "rod" else 6.0, dt=0.01)
    r = compute_flip_map(p, device)
    th1, th2 = axes(p)
    flipped = np.argwhere(r.status == Status.FLIPPED)
    assert len(flipped) >= 20
    for i, j in flipped[::3]:
        ref = reference_flip_time(model, [th1[j], th2[i], 0.0, 0.0], p.t_max + 0.5)
        assert abs(r.values[i, j] - ref) < 1e-5, (i, j, r.values[i, j], ref)
    steps = r.values[np.isfinite(r.values)] / p.h
    assert np.abs(steps - np.round(steps)).max() > 0.1  # interpolated, not step ends


def test_statuses_and_values_agree(device):
    r = compute_flip_map(ROD, device)
    flipped = r.status == Status.FLIPPED
    assert np.isfinite(r.values[flipped]).all() and np.isnan(r.values[~flipped]).all()
    assert (r.values[flipped] > 0).all() and (r.values[flipped] <= ROD.t_max).all()
    assert set(np.unique(r.status)) <= {Status.FLIPPED, Status.LOW_ENERGY, Status.NO_FLIP}
    assert (r.status == Status.LOW_ENERGY).any() and (r.status == Status.NO_FLIP).any() and flipped.any()


def test_energy_skip_is_wikipedias_criterion_for_identical_rods(device):
    """For identical rods, a start at rest can never flip iff 3 cos θ1 + cos θ2 > 2."""
    r = compute_flip_map(ROD, device)
    th1, th2 = axes(ROD)
    T1, T2 = np.meshgrid(th1, th2)
    np.testing.assert_array_equal(r.status == Status.LOW_ENERGY, 3 * np.cos(T1) + np.cos(T2) > 2 + 1e-9)


@pytest.mark.parametrize("model, masses", [("rod", (1.0, 1.0)), ("point", (1.0, 3.0)), ("point", (2.0, 0.5))])
def test_energy_skip_never_skips_a_pixel_that_flips(model, masses, device):
    p = RunParams(model=model, m1=masses[0], m2=masses[1], res=32, t_max=20.0, dt=0.02)
    on = compute_flip_map(p, device)
    off = compute_flip_map(p.replace(energy_skip=False), device)
    skipped = on.status == Status.LOW_ENERGY
    assert skipped.any()
    assert not (off.status[skipped] == Status.FLIPPED).any()
    np.testing.assert_array_equal(on.values[~skipped], off.values[~skipped])
    assert off.pendulum_steps > on.pendulum_steps


def test_energy_bound_is_off_when_asked():
    assert flip_energy_bound(ROD.replace(energy_skip=False)) == -np.inf
    assert flip_energy_bound(ROD) == pytest.approx(-1.0)  # −|d − e| = −(3/2 − 1/2) m g l


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_map_is_symmetric_under_reflection(precision, device):
    """(θ1, θ2) → (−θ1, −θ2) is a symmetry of the dynamics; the grid mirrors exactly, so the map does too."""
    r = compute_flip_map(ROD.replace(precision=precision, res=25), device)
    np.testing.assert_array_equal(r.values, r.values[::-1, ::-1])
    np.testing.assert_array_equal(r.status, r.status[::-1, ::-1])


def test_tiles_and_launch_sizes_do_not_change_the_map(device):
    a = compute_flip_map(ROD, device, tile_size=24)
    b = compute_flip_map(ROD, device, tile_size=7, launch_seconds=1e-4, workers=3)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.pendulum_steps == b.pendulum_steps


def test_pendulum_steps_are_counted_exactly(device):
    p = RunParams(model="rod", res=6, t_max=1.0, dt=0.1, span1=0.2, span2=0.2)  # low energy everywhere...
    r = compute_flip_map(p.replace(energy_skip=False), device)  # ...but integrated anyway: none flips
    assert (r.status == Status.NO_FLIP).all()
    assert r.pendulum_steps == 36 * p.n_steps
