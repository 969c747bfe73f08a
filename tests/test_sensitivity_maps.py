"""Sensitivity maps: FTLE, predictability horizon, energy drift, numerical trust.

Small grids and short runs: the whole file stays well under a minute on 2 CPU cores.
Stated tolerances (measured values in brackets, CPU float64):

* FTLE renormalisation period 1 / 7 / 50 steps: same λ to 1e-9 relative [~1e-14];
* FTLE at θ1 = θ2 = 2 rad, point model: λ(T) within ±15 % of its mean over T = 200 … 800
  [0.40–0.42 per √(l1/g)];
* tangent vs twin (δ0 = 1e-7, renormalised every 10 steps): |Δλ| < 1e-3 [5e-5];
* horizon × λ / ln(tol/δ0) in [1/2, 2] on every chaotic pixel, median in [0.8, 1.25] [0.8–1.25, ~1.0];
* energy drift order under dt halving: RK4 in [3.8, 5.2] [4.5–4.9: the h⁵ term of the
  near-harmonic motion still dominates], Gauss–Legendre 4 within 0.15 [4.00].
"""

import numpy as np
import pytest

from dpwarp.flipmap import compute_flip_map
from dpwarp.grid import Tile
from dpwarp.kernels.status import MapStatus, Status
from dpwarp.maps import (
    MAP_KINDS,
    FTLETile,
    MapOptions,
    compute_map,
    energy_scale,
    job_factory,
    trusted_mask,
)
from dpwarp.params import RunParams


def one_pixel(theta1, theta2, **kw):
    """A 1×1 map whose only pixel centre is exactly (theta1, theta2)."""
    return RunParams(res=1, center1=theta1, center2=theta2, span1=0.01, span2=0.01, **kw)


def lam(params, device, **opts):
    r = compute_map("ftle", params, MapOptions(**opts), device)
    assert (r.status == MapStatus.DONE).all()
    return r.values


def mirrored(a):
    return a[::-1, ::-1]


# ------------------------------------------------------------------------------ FTLE


def test_ftle_of_a_small_oscillation_goes_to_zero(device):
    lams = [lam(one_pixel(0.05, 0.05, model="point", t_max=t, dt=0.02), device)[0, 0] for t in (50, 200, 800)]
    assert lams[0] < 0.05
    assert lams[2] < 0.25 * lams[0]
    assert abs(lams[2]) < 2e-3


def test_ftle_of_a_chaotic_start_is_positive_and_settles(device):
    lams = np.array([lam(one_pixel(2.0, 2.0, model="point", t_max=t, dt=0.02), device)[0, 0] for t in (200, 400, 800)])
    assert (lams > 0.2).all()
    assert np.abs(lams / lams.mean() - 1).max() < 0.15


@pytest.mark.parametrize("model", ["point", "rod"])
def test_ftle_does_not_depend_on_the_renormalisation_period(device, model):
    p = one_pixel(2.0, 2.0, model=model, t_max=200, dt=0.02)
    ref = lam(p, device, renorm=1)[0, 0]
    for k in (7, 50):
        assert lam(p, device, renorm=k)[0, 0] == pytest.approx(ref, rel=1e-9)
    assert ref > 0.1


@pytest.mark.parametrize("model", ["point", "rod"])
def test_tangent_and_twin_estimates_agree(device, model):
    p = RunParams(model=model, res=12, t_max=30, dt=0.01)
    tangent = lam(p, device)
    twin = compute_map("ftle", p, MapOptions(ftle_method="twin", delta0=1e-7), device).values
    assert np.isfinite(twin).all()
    assert np.abs(tangent - twin).max() < 1e-3
    assert np.median(np.abs(tangent - twin)) < 1e-5
    assert tangent.max() > 0.3  # the window holds chaotic starts: the check is not about zeros


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_ftle_map_is_mirror_symmetric(device, precision):
    for model in ("point", "rod"):
        p = RunParams(model=model, res=10, t_max=20, dt=0.02, precision=precision)
        v = lam(p, device)
        np.testing.assert_array_equal(v, mirrored(v))
        assert np.ptp(v) > 0.1


def test_twin_ftle_map_is_mirror_symmetric(device):
    p = RunParams(model="point", res=10, t_max=20, dt=0.02)
    v = compute_map("ftle", p, MapOptions(ftle_method="twin"), device).values
    np.testing.assert_array_equal(v, mirrored(v))


def test_ftle_does_not_depend_on_how_the_run_is_cut_into_launches(device):
    p = RunParams(model="rod", res=6, t_max=5, dt=0.01)
    opts = MapOptions(renorm=7)
    tile = Tile(0, 0, 0, 6, 6)

    def run(chunks):
        job = FTLETile(p, tile, device, opts)
        job.start()
        i = 0
        while job.steps_done < job.n_total:
            job.step(chunks[i % len(chunks)])
            i += 1
        return job.result()

    a = run([p.n_steps])
    b = run([1, 13, 3, 64])
    np.testing.assert_array_equal(a.values, b.values)
    assert a.steps == b.steps == 36 * p.n_steps


def test_ftle_float32_follows_float64_on_regular_starts(device):
    p = RunParams(model="point", res=6, span1=0.5, span2=0.5, t_max=20, dt=0.02)
    v64 = lam(p, device)
    v32 = lam(p.replace(precision="float32"), device)
    np.testing.assert_allclose(v32, v64, atol=1e-3)


# ------------------------------------------------------------------------------ horizon


def test_horizon_matches_log_ratio_over_lyapunov_exponent(device):
    p = RunParams(model="point", res=16, t_max=100, dt=0.01)
    lam_map = lam(p, device)
    r = compute_map("horizon", p, MapOptions(delta0=1e-9, tol=1e-2), device)
    chaotic = np.isfinite(r.values) & (lam_map > 0.1)
    assert chaotic.sum() > 50
    ratio = r.values[chaotic] * lam_map[chaotic] / np.log(1e-2 / 1e-9)
    assert 0.5 < ratio.min() and ratio.max() < 2.0
    assert 0.8 < np.median(ratio) < 1.25
    assert (r.status[chaotic] == MapStatus.SEPARATED).all()


def test_horizon_grows_as_delta0_shrinks(device):
    p = RunParams(model="point", res=12, t_max=80, dt=0.01)
    h = [compute_map("horizon", p, MapOptions(delta0=d), device).values for d in (1e-6, 1e-9, 1e-12)]
    both = np.isfinite(h[0]) & np.isfinite(h[1]) & np.isfinite(h[2])
    assert both.sum() > 40
    assert (h[1][both] > h[0][both]).all() and (h[2][both] > h[1][both]).all()
    # starts that separate with the small offset also separate with the larger ones
    assert not (np.isfinite(h[2]) & ~np.isfinite(h[0])).any()


def test_horizon_of_regular_starts_is_nan_with_status(device):
    p = RunParams(model="point", res=8, span1=0.3, span2=0.3, t_max=30, dt=0.02)
    r = compute_map("horizon", p, MapOptions(), device)
    assert np.isnan(r.values).all()
    assert (r.status == MapStatus.NOT_SEPARATED).all()
    assert r.pendulum_steps == 2 * 64 * p.n_steps  # base and twin, to t_max


def test_horizon_symmetry(device):
    """Outward twins: exactly symmetric.  A +δ0 twin everywhere is not mirrored, but the
    horizon it measures changes by far less than a time step on most pixels."""
    p = RunParams(model="rod", res=12, t_max=60, dt=0.01)
    out = compute_map("horizon", p, MapOptions(twin_offset="outward"), device)
    np.testing.assert_array_equal(out.values, mirrored(out.values))
    np.testing.assert_array_equal(out.status, mirrored(out.status))
    plus = compute_map("horizon", p, MapOptions(twin_offset="plus"), device).values
    both = np.isfinite(plus) & np.isfinite(mirrored(plus))
    assert both.sum() > 20
    rel = np.abs(plus - mirrored(plus))[both] / plus[both]
    assert not np.array_equal(plus, mirrored(plus), equal_nan=True)
    assert np.median(rel) < 0.02 and np.percentile(rel, 90) < 0.2
    # the half of the map where θ1 > 0 is the same in both modes
    half = slice(p.res // 2, None)
    np.testing.assert_array_equal(out.values[:, half], plus[:, half])


# ------------------------------------------------------------------------------ energy drift


def _drift(device, integrator, dt):
    p = one_pixel(1.0, 0.0, model="point", t_max=40, dt=dt, integrator=integrator)
    r = compute_map("energy", p, MapOptions(), device)
    assert r.status[0, 0] == MapStatus.DONE
    return r.values[0, 0]


@pytest.mark.parametrize("integrator,lo,hi", [("rk4", 3.8, 5.2), ("gauss4", 3.85, 4.15)])
def test_energy_drift_falls_as_dt_to_the_fourth(device, integrator, lo, hi):
    drifts = [_drift(device, integrator, dt) for dt in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert ((orders > lo) & (orders < hi)).all(), orders
    assert drifts[-1] < 1e-8


def test_energy_drift_scale_and_symmetry(device):
    p = RunParams(model="rod", res=8, t_max=10, dt=0.05)
    rel = compute_map("energy", p, MapOptions(energy_scale="range"), device).values
    ab = compute_map("energy", p, MapOptions(energy_scale="absolute"), device).values
    np.testing.assert_allclose(ab, rel * energy_scale(p, MapOptions()), rtol=1e-15)
    np.testing.assert_array_equal(rel, mirrored(rel))
    assert (rel > 0).all() and (rel < 1e-2).all()
    # rod model, natural units: d = 3/2, e = 1/2, so max V − min V = 4
    assert energy_scale(p, MapOptions()) == pytest.approx(4.0)


# ------------------------------------------------------------------------------ trust


@pytest.mark.parametrize("on", ["flip", "state"])
@pytest.mark.parametrize("ref", ["halfdt", "fp64"])
def test_trust_is_total_on_a_low_energy_region(device, on, ref):
    p = RunParams(model="point", res=8, span1=0.6, span2=0.6, t_max=60, dt=0.02, energy_skip=False,
                  precision="float32" if ref == "fp64" else "float64")
    r = compute_map("trust", p, MapOptions(trust_on=on, trust_ref=ref), device)
    assert trusted_mask(r.status).all()
    want = MapStatus.TRUSTED_NO_FLIP if on == "flip" else MapStatus.TRUSTED
    assert (r.status == want).all()
    if on == "state":  # the final angles of dt and dt/2 (or fp32 and fp64) were compared
        assert np.isfinite(r.values).all() and (r.values <= 1e-3).all() and (r.values > 0).any()


def test_trust_fails_on_the_chaotic_band_where_flips_come_late(device):
    p = RunParams(model="point", res=16, center1=2.0, center2=2.0, span1=0.6, span2=0.6, t_max=100, dt=0.04)
    r = compute_map("trust", p, MapOptions(trust_on="flip"), device)
    flip = compute_flip_map(p, device).values
    untrusted = ~trusted_mask(r.status)
    assert untrusted.mean() > 0.05
    assert (np.isin(r.status[untrusted], [MapStatus.UNTRUSTED, MapStatus.UNTRUSTED_ONE_FLIP])).all()
    # run A is the flip map's own run: quick flips are predictions, late ones are noise
    assert (flip[untrusted] > 5.0).all()
    assert trusted_mask(r.status[np.nan_to_num(flip, nan=1e9) < 5.0]).all()
    both = r.status == MapStatus.TRUSTED
    assert (r.values[both] <= 1e-3).all()
    assert (r.values[r.status == MapStatus.UNTRUSTED] > 1e-3).all()
    # final states after t = 100 on the chaotic band: numerical noise nearly everywhere
    s = compute_map("trust", p, MapOptions(trust_on="state"), device)
    assert (s.status == MapStatus.UNTRUSTED).mean() > 0.9


def test_trust_keeps_low_energy_starts_out_of_the_run(device):
    p = RunParams(model="point", res=8, span1=0.6, span2=0.6, t_max=60, dt=0.02)
    r = compute_map("trust", p, MapOptions(), device)
    assert (r.status == Status.LOW_ENERGY).all() and trusted_mask(r.status).all()
    assert r.pendulum_steps == 0


def test_trust_map_is_mirror_symmetric(device):
    p = RunParams(model="rod", res=10, t_max=40, dt=0.04)
    r = compute_map("trust", p, MapOptions(), device)
    np.testing.assert_array_equal(r.status, mirrored(r.status))
    np.testing.assert_array_equal(r.values, mirrored(r.values))


# ------------------------------------------------------------------------------ registry


def test_every_map_kind_runs_through_the_engine(device):
    p = RunParams(model="point", res=5, t_max=2, dt=0.05)
    for kind in MAP_KINDS:
        r = compute_map(kind, p, MapOptions(), device)
        channels = MAP_KINDS[kind].channels(p)
        assert r.values.shape == ((5, 5) if channels == 1 else (5, 5, channels)) and r.status.shape == (5, 5)
        assert r.values.dtype == np.float64 and r.status.dtype == np.int32
        codes = {int(s) for s in MAP_KINDS[kind].status_codes}
        assert set(np.unique(r.status).tolist()) <= codes
        assert callable(job_factory(kind))
