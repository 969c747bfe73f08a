"""The Lyapunov spectrum map (``--map lyapunov``): all four exponents of each start.

One kernel variant in the default suite (point model, rk4, float64, the tangent basis of
20 components); small grids, and the long runs (T = 10³) on few pixels.  Stated tolerances
(measured values in brackets, CPU float64, dt = 0.01):

* λ1 equals the FTLE map's λ for the same T and renorm: bit for bit [bit for bit];
* against an independent SciPy run (DOP853, rtol 1e-12, the variational equations of the
  symbolic accelerations, Jacobian by central differences, its own QR every 0.5): |Δλ| <
  5e-6 on a chaotic start, 1e-8 on a regular one, T = 20 [4.5e-7, 4e-10];
* pairing residual max_j |λ_j + λ_{5−j}| at T = 10³ on the chaotic starts of a 4×4 grid
  (λ1 > 0.1): < 5e-3 each, median < 2e-3 [point: max 2.3e-3, median 0.9e-3; rod: 1.9e-3,
  1.0e-3]; T × residual stays bounded (end-point terms, O(1/T): the unit vectors' start and
  the (δθ, δω) norm; docs/lyapunov.md), so the median falls ≥ 4× from T = 100 to 10³ [15×];
  |Σ λ_j| < 1e-3 [4e-4] (phase volume: ln det M(θ) at the two ends);
* with ``transient=100`` (summed over T = 10³ after it): every chaotic start of the 4×4 grid
  within 1e-3 [max 5.5e-4] where without it several are not [4 of 12]; the sums are those of
  the window, T λ_j = t_max λ_j(t_max) − t_s λ_j(t_s) to 1e-12 (λ1 the FTLE map's growth over
  it); ``transient=0`` is the map without one, bit for bit;
* ``spectrum_norm="canonical"`` (the QR in (δθ, δp)) against SciPy's: |Δλ| < 5e-6 [3.8e-7]
  (point), 2e-5 [4.1e-6] (rod), T = 20; with the transient the pairing at T = 10³ is rk4's
  error: max < 1e-3 [1.2e-4], median < 1e-6 [1.2e-8], falling > 8× at dt/2 [11×];
* a small oscillation (0.05, 0.05) rad: max_j |λ_j| < 1e-3 at T = 800 [6.9e-4] and T ×
  max_j |λ_j| constant within 1.5× over T = 50, 200, 800 [0.63, 0.63, 0.55]: → 0 like 1/T;
* renorm 1, 10 and 50 steps: the same spectrum to 1e-9 relative (QR every step or every 50
  gives the same R diagonal in exact arithmetic);
* dt = 0.02 against 0.01 on a 4×4 grid, T = 20: |Δλ| < 1e-4, median < 1e-5 [2.7e-5, 9e-7]:
  the integration error, far below the pairing residual at any T the map is drawn for.
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dpwarp.grid import Tile
from dpwarp.kernels.status import MapStatus
from dpwarp.kinds import MAP_KINDS, pairing_residual
from dpwarp.maps import MapOptions, compute_map
from dpwarp.params import ParamError, RunParams
from dpwarp.tilestore import TileStore
from physics_reference import momentum_jacobian, reference_variational_rhs


def one_pixel(theta1, theta2, **kw):
    """A 1×1 map whose only pixel centre is exactly (theta1, theta2)."""
    return RunParams(res=1, center1=theta1, center2=theta2, span1=0.01, span2=0.01, **kw)


def spectrum(params, device, **opts):
    r = compute_map("lyapunov", params, MapOptions(**opts), device)
    assert r.values.shape == (params.res, params.res, 4)
    assert (r.status == MapStatus.DONE).all()
    return r.values


def scipy_spectrum(model, constants, y0, t_max, every, canonical=False):
    """The spectrum by SciPy alone: DOP853 on the 4 + 16 variational equations, QR every ``every``
    (time units of the integration: the run's ``constants`` (m1, m2, l1, l2, g)); ``canonical``:
    the QR of the vectors mapped to (δθ, δp) by the symbolic ∂(θ, p)/∂(θ, ω), mapped back after."""
    rhs = reference_variational_rhs(model, constants)
    jac = momentum_jacobian(model)
    z = np.concatenate([y0, np.eye(4).ravel()])
    sums = np.zeros(4)
    n = int(round(t_max / every))
    for k in range(n):
        sol = solve_ivp(rhs, (k * every, (k + 1) * every), z, method="DOP853", rtol=1e-12, atol=1e-12)
        z = sol.y[:, -1]
        P = np.array(jac(*z[:4], *constants), float) if canonical else np.eye(4)
        q, r = np.linalg.qr(P @ z[4:].reshape(4, 4))
        sums += np.log(np.abs(np.diag(r)))
        z = np.concatenate([z[:4], np.linalg.solve(P, q * np.sign(np.diag(r))).ravel()])
    return sums / t_max


# ------------------------------------------------------------------------- the numbers


@pytest.mark.parametrize("start, tol", [((2.0, 2.0), 5e-6), ((0.4, -0.3), 1e-8)])
def test_spectrum_matches_an_independent_scipy_run(device, start, tol):
    p = one_pixel(*start, model="point", t_max=20, dt=0.01)
    ours = spectrum(p, device, renorm=50)[0, 0]
    ref = scipy_spectrum("point", p.physical_constants(), np.array([start[0], start[1], 0.0, 0.0]), 20.0, 0.5)
    assert np.abs(ours - ref).max() < tol


@pytest.mark.parametrize("model, tol", [("point", 5e-6), pytest.param("rod", 2e-5, marks=pytest.mark.slow)])
def test_the_canonical_norm_matches_an_independent_scipy_run(device, model, tol):
    """``spectrum_norm="canonical"``: the QR in (δθ, δp) against SciPy's, its ∂(θ, p)/∂(θ, ω)
    from the symbolic energy (the rod's other mass matrix too: slow, SymPy takes 8 s to derive
    the rod); T = 20, |Δλ| < 5e-6 [3.8e-7] (point), 2e-5 [4.1e-6] (rod: rk4's error at dt =
    0.01 on its faster swing); the (δθ, δω) norm's spectrum differs by far more [2.7e-2,
    5.9e-2]."""
    p = one_pixel(2.0, 2.0, model=model, t_max=20, dt=0.01)
    ours = spectrum(p, device, renorm=50, spectrum_norm="canonical")[0, 0]
    y0 = np.array([2.0, 2.0, 0.0, 0.0])
    ref = scipy_spectrum(model, p.physical_constants(), y0, 20.0, 0.5, canonical=True)
    assert np.abs(ours - ref).max() < tol
    other = spectrum(p, device, renorm=50)[0, 0]
    assert np.abs(ours - other).max() > 1e-3  # (the norms give other finite-time values)


def test_largest_exponent_is_the_ftle_map_bit_for_bit(device):
    p = RunParams(model="point", res=8, t_max=30, dt=0.01)
    for renorm in (10, 3):
        lam = spectrum(p, device, renorm=renorm)
        ftle = compute_map("ftle", p, MapOptions(renorm=renorm), device).values
        assert np.array_equal(lam[..., 0], ftle)


def test_spectrum_does_not_depend_on_the_qr_period(device):
    p = one_pixel(2.0, 2.0, model="point", t_max=100, dt=0.01)
    ref = spectrum(p, device, renorm=1)[0, 0]
    for k in (10, 50):
        assert spectrum(p, device, renorm=k)[0, 0] == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_halving_dt_moves_the_spectrum_by_the_integration_error_only(device):
    """How far the spectrum can be trusted: the same map at dt and dt/2 (rk4, 4th order) agree to
    far below the pairing residual, on chaotic starts too (T = 20)."""
    p = RunParams(model="point", res=4, t_max=20, dt=0.02)
    a = spectrum(p, device)
    b = spectrum(p.replace(dt=0.01), device, renorm=20)  # QR at the same times
    assert np.abs(a - b).max() < 1e-4
    assert np.median(np.abs(a - b)) < 1e-5


def test_exponents_pair_on_chaotic_starts_at_T_1000(device):
    res = {}
    for t in (100, 1000):
        lam = spectrum(RunParams(model="point", res=4, t_max=t, dt=0.01), device)
        chaotic = lam[..., 0] > 0.1
        assert chaotic.sum() >= 6
        res[t] = pairing_residual(lam)[chaotic]
        assert np.abs(lam.sum(axis=-1)).max() < (1e-3 if t == 1000 else 1e-2)
    assert res[1000].max() < 5e-3
    assert np.median(res[1000]) < 2e-3
    assert np.median(res[1000]) < np.median(res[100]) / 4


def test_a_transient_brings_the_pairing_within_1e_3_at_T_1000(device):
    """Summed over T = 10³ after a transient of 100, every chaotic start of the 4×4 grid pairs
    within 1e-3 [max 5.5e-4], where summed from t = 0 several do not [4 of 12 above, max
    2.3e-3]: the transient removes the O(1) term of the unit vectors' start, not a fitted one
    (T × residual drops, median 0.9 → 0.2 here; docs/lyapunov.md: 0.6 on 62 starts)."""
    plain = spectrum(RunParams(model="point", res=4, t_max=1000, dt=0.01), device)
    after = spectrum(RunParams(model="point", res=4, t_max=1100, dt=0.01), device, transient=100.0)
    chaotic = (plain[..., 0] > 0.1) & (after[..., 0] > 0.1)
    assert chaotic.sum() >= 6
    r0, r1 = pairing_residual(plain)[chaotic], pairing_residual(after)[chaotic]
    assert (r0 > 1e-3).sum() >= 2
    assert r1.max() < 1e-3
    assert np.median(r1) < np.median(r0) / 2
    assert np.abs(after.sum(axis=-1)).max() < 1e-3  # the volume part (ln det M at the window's ends) stays


def test_in_the_canonical_norm_the_pairing_is_the_integration_error(device):
    """With ``spectrum_norm="canonical"`` and a transient the end-point terms of the (δθ, δω)
    norm are gone: at T = 10³ every chaotic start pairs within 1e-3 by far [max 1.2e-4, median
    1.2e-8], Σ λ_j within 1e-6 [3e-8], and what is left is rk4's error, falling with dt: the
    median below 1/8 at dt/2 [1/11 here; 1/33 on the 62 starts of docs/lyapunov.md] (rk4 is
    not symplectic); the exponents are those of the (δθ, δω) norm to the O(1)/T of the ends
    [max |Δλ| 8.7e-4]."""
    opts = dict(transient=100.0, spectrum_norm="canonical")
    p = RunParams(model="point", res=4, t_max=1100, dt=0.01)
    canon = spectrum(p, device, **opts)
    omega = spectrum(p, device, transient=100.0)
    chaotic = omega[..., 0] > 0.1
    assert chaotic.sum() >= 6
    r = pairing_residual(canon)[chaotic]
    assert r.max() < 1e-3 and np.median(r) < 1e-6
    assert np.abs(canon.sum(axis=-1))[chaotic].max() < 1e-6
    assert np.abs(canon - omega)[chaotic].max() < 3e-3
    half = pairing_residual(spectrum(p.replace(dt=0.005), device, renorm=20, **opts))[chaotic]
    assert np.median(half) < np.median(r) / 8


def test_a_transient_sums_the_window_after_it(device):
    """With a transient t_s the sums are those of the QRs after t_s: T λ_j(transient t_s) =
    t_max λ_j(t_max) − t_s λ_j(t_s) for every exponent, to rounding (the basis at t_s is the
    same in both runs); so λ1 is the FTLE map's growth over the same window."""
    p = RunParams(model="point", res=4, t_max=30, dt=0.01)
    whole, head = spectrum(p, device), spectrum(p.replace(t_max=10.0), device)
    after = spectrum(p, device, transient=10.0)
    assert np.abs(after * 20.0 - (whole * 30.0 - head * 10.0)).max() < 1e-12
    ftle = [compute_map("ftle", p.replace(t_max=t), MapOptions(), device).values for t in (30.0, 10.0)]
    assert np.abs(after[..., 0] * 20.0 - (ftle[0] * 30.0 - ftle[1] * 10.0)).max() < 1e-12
    assert not np.allclose(after, whole, rtol=0, atol=1e-3)  # (the window is another one)


def test_a_transient_of_zero_is_no_transient(device):
    """``transient=0`` is the map without one bit for bit (λ1 the FTLE map's), and keeps the tile
    store's key (a map made before the option resumes); a transient rounds to the nearest QR time."""
    p = RunParams(model="point", res=4, t_max=30, dt=0.01)
    plain = spectrum(p, device)
    assert spectrum(p, device, transient=0.0).tobytes() == plain.tobytes()
    assert np.array_equal(plain[..., 0], compute_map("ftle", p, MapOptions(), device).values)
    mk = MAP_KINDS["lyapunov"]
    assert mk.store_key(p, MapOptions(transient=0.0, spectrum_norm="omega"))["options"] == {"renorm": 10}
    assert mk.store_key(p, MapOptions(spectrum_norm="canonical"))["options"]["spectrum_norm"] == "canonical"
    assert mk.store_key(p, MapOptions(transient=10.0))["options"]["transient"] == 10.0
    from dpwarp.map_jobs import transient_start

    assert transient_start(0.01, 10, 10.04) == 1000 and transient_start(0.01, 10, 10.06) == 1010
    assert transient_start(0.005, 20, 10.04) == 2000  # dt/2 with renorm doubled: the same time


def test_a_bad_transient_is_one_param_error():
    from dpwarp.kinds import check_options

    for bad in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(ParamError, match="--transient"):
            MapOptions(transient=bad)
    with pytest.raises(ParamError, match="--transient.*no QR period"):
        check_options("lyapunov", RunParams(t_max=100), MapOptions(transient=100.0))
    with pytest.raises(ParamError, match="--transient.*fixed steps"):
        check_options("lyapunov", RunParams(t_max=100, integrator="dop853"), MapOptions(transient=10.0))
    check_options("lyapunov", RunParams(t_max=100, integrator="dop853"), MapOptions())
    with pytest.raises(ParamError, match="--spectrum-norm"):
        MapOptions(spectrum_norm="theta-p")
    for model, generated in (("triple", False), ("point", True)):
        with pytest.raises(ParamError, match="--spectrum-norm.*two-link"):
            check_options("lyapunov", RunParams(model=model, generated=generated), MapOptions(spectrum_norm="canonical"))
    # the trust map's renorm reference (QR every 2 renorm) must meet the transient's start
    with pytest.raises(ParamError, match="--trust-ref.*transient"):
        check_options("trust", RunParams(t_max=100), MapOptions(trust_on="lyapunov", trust_ref="renorm", transient=10.1))
    check_options("trust", RunParams(t_max=100), MapOptions(trust_on="lyapunov", trust_ref="renorm", transient=10.2))
    check_options("trust", RunParams(t_max=100), MapOptions(trust_on="lyapunov", trust_ref="halfdt", transient=10.1))


def test_the_trust_map_judges_the_spectrum_with_its_transient_and_norm(device):
    """Its references sum from the same QR: at dt/2 (renorm doubled, the same QR times) every
    exponent within 1e-4 [1.5e-5], with the QR half as often within 1e-9 [8e-14]; a reference
    summing from one QR later would differ by up to 1.2e-2 here (measured)."""
    p = RunParams(model="point", res=4, t_max=30, dt=0.01)
    for ref, tol in (("halfdt", 1e-4), ("renorm", 1e-9)):
        o = MapOptions(trust_on="lyapunov", trust_ref=ref, trust_tol=tol, transient=10.0, spectrum_norm="canonical")
        r = compute_map("trust", p, o, device)
        assert (r.status == MapStatus.TRUSTED).all() and np.nanmax(r.values) < tol


def test_a_small_oscillation_has_every_exponent_going_to_zero(device):
    ts = np.array([50.0, 200.0, 800.0])
    lams = np.array([np.abs(spectrum(one_pixel(0.05, 0.05, model="point", t_max=t, dt=0.01), device)[0, 0]).max()
                     for t in ts])
    assert lams[0] < 0.05 and lams[2] < 1e-3
    assert (np.diff(lams) < 0).all()
    growth = ts * lams  # ~ constant: every exponent goes to zero like 1/T
    assert growth.max() < 1.5 * growth.min()


@pytest.mark.parametrize("norm", ["omega", "canonical"])
def test_the_spectrum_map_is_mirror_symmetric_bit_for_bit(device, norm):
    """(The canonical map ∂(θ, p)/∂(θ, ω) is even in y too: cos Δ, and sin Δ times ω.)"""
    p = RunParams(model="point", res=6, t_max=20, dt=0.01)
    o = MapOptions(spectrum_norm=norm, transient=5.0 if norm == "canonical" else 0.0)
    full = compute_map("lyapunov", p, o, device)
    half = compute_map("lyapunov", p, o, device, symmetry=True)
    assert half.mirrored and not full.mirrored
    assert np.array_equal(full.values, full.values[::-1, ::-1])
    assert full.values.tobytes() == half.values.tobytes()
    assert full.status.tobytes() == half.status.tobytes()


def test_pairing_residual_definition():
    lam = np.array([[[0.5, 0.01, -0.02, -0.49], [np.nan, 0.0, 0.0, 0.0]]])
    r = pairing_residual(lam)
    assert r[0, 0] == pytest.approx(0.01)
    assert np.isnan(r[0, 1])


# ------------------------------------------------------------------------- the kind


def test_the_kind_declares_four_channels_and_checks_its_options():
    mk = MAP_KINDS["lyapunov"]
    assert mk.channels(RunParams()) == 4
    assert mk.mirror(mk.options_of(None)) is None
    with pytest.raises(ParamError, match="--renorm"):
        MapOptions(renorm=0)
    from dpwarp.kinds import check_options

    with pytest.raises(ParamError, match="--renorm"):
        check_options("lyapunov", RunParams(dt=1.0, t_max=100), MapOptions(renorm=1000))


def test_a_triple_pendulum_has_six_exponents(device):
    """The generated chains carry their own tangent equations: the triple pendulum's map has six
    exponents a pixel, λ1 is its FTLE map's bit for bit, and the exponents pair (T = 200:
    residual < 2e-2 [1.0e-2], |Σ λ_j| < 3e-3 [1.1e-3])."""
    p = RunParams(model="triple", res=2, t_max=200, dt=0.01)
    assert MAP_KINDS["lyapunov"].channels(p) == 6
    r = compute_map("lyapunov", p, MapOptions(), device)
    assert r.values.shape == (2, 2, 6) and (r.status == MapStatus.DONE).all()
    assert np.array_equal(r.values[..., 0], compute_map("ftle", p, MapOptions(), device).values)
    assert (r.values[..., 0] > 0.2).all()
    assert pairing_residual(r.values).max() < 2e-2
    assert np.abs(r.values.sum(axis=-1)).max() < 3e-3


def test_tile_store_keeps_several_values_a_pixel(tmp_path):
    key = {"map": "test", "channels": 3}
    rng = np.random.default_rng(1)
    with TileStore.open(tmp_path / "t.tiles", key, 6, tile_size=4) as st:
        full = rng.normal(size=(6, 6, 3))
        full[1, 2, 0] = np.nan
        for t in st.tiles:
            rs, cs = t.slices
            st.save(t, full[rs, cs], np.full((t.rows, t.cols), 5, dtype=np.int32), t.pixels)
        assert st.channels == 3
        v, s, _ = st.load(0)
        assert v.shape == (4, 4, 3) and np.array_equal(v, full[:4, :4], equal_nan=True)
        got = np.concatenate([v for _, v, _ in st.iter_slabs(max_bytes=6 * 8 * 3)])
        assert np.array_equal(got, full, equal_nan=True)
        stats = st.stats()  # the statistics are those of channel 0, the one the map is drawn by
        assert stats.finite_count == 35
        assert stats.finite_min == np.nanmin(full[..., 0]) and stats.finite_max == np.nanmax(full[..., 0])


# ------------------------------------------------------------------------- the command


def _flipmap(args, cwd):
    return subprocess.run([sys.executable, "-m", "dpwarp", "flipmap", *args], cwd=cwd, capture_output=True, text=True)


def test_flipmap_writes_the_spectrum_its_images_and_the_pairing_residual(tmp_path):
    out = tmp_path / "ly"
    args = ["--map", "lyapunov", "--model", "point", "--res", "8", "--t-max", "30", "--dt", "0.01",
            "--device", "cpu", "--out", str(out), "--quiet", "--figure"]
    r = _flipmap(args, tmp_path)
    assert r.returncode == 0, r.stderr
    lam = np.load(f"{out}.npy")
    assert lam.shape == (8, 8, 4) and lam.dtype == np.float64
    ref = compute_map("lyapunov", RunParams(model="point", res=8, t_max=30, dt=0.01), MapOptions(), "cpu")
    assert np.array_equal(lam, ref.values)
    assert (np.load(f"{out}.status.npy") == MapStatus.DONE).all()
    residual = np.load(f"{out}.pairing.npy")
    assert np.array_equal(residual, pairing_residual(lam))
    meta = json.loads((tmp_path / "ly.json").read_text())
    assert meta["map"] == "lyapunov" and meta["map_channels"] == 4
    assert meta["pairing_residual"]["max"] == pytest.approx(residual.max())
    assert meta["pairing_residual"]["median"] == pytest.approx(np.median(residual))
    assert meta["exponents"]["lambda2"]["max"] == pytest.approx(lam[..., 1].max())
    assert meta["symmetry"]["mirrored"] is True
    import cv2

    for suffix in (".png", ".lambda2.png", ".pairing.png"):
        img = cv2.imread(f"{out}{suffix}")
        assert img is not None and img.shape == (8, 8, 3)
    assert not np.array_equal(cv2.imread(f"{out}.png"), cv2.imread(f"{out}.lambda2.png"))
    assert cv2.imread(f"{out}.figure.png") is not None
    again = _flipmap(args, tmp_path)  # resumed from the tiles: nothing computed, the same map
    assert again.returncode == 0 and np.array_equal(np.load(f"{out}.npy"), lam)


def test_flipmap_writes_the_transient_and_its_window(tmp_path):
    out = tmp_path / "tr"
    r = _flipmap(["--map", "lyapunov", "--model", "point", "--res", "4", "--t-max", "30", "--dt", "0.01",
                  "--transient", "10", "--device", "cpu", "--out", str(out), "--quiet"], tmp_path)
    assert r.returncode == 0, r.stderr
    ref = compute_map("lyapunov", RunParams(model="point", res=4, t_max=30, dt=0.01), MapOptions(transient=10.0), "cpu")
    assert np.array_equal(np.load(f"{out}.npy"), ref.values)
    meta = json.loads((tmp_path / "tr.json").read_text())
    assert meta["transient"] == 10.0
    assert meta["accumulation"]["start"] == pytest.approx(10.0) and meta["accumulation"]["span"] == pytest.approx(20.0)
    bad = _flipmap(["--map", "lyapunov", "--transient", "-1", "--out", str(tmp_path / "x")], tmp_path)
    assert bad.returncode == 2 and "--transient" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 or "usage" in bad.stderr
    assert not (tmp_path / "x.json").exists()


def test_flipmap_refuses_a_bad_renorm_in_one_line(tmp_path):
    r = _flipmap(["--map", "lyapunov", "--renorm", "0", "--out", str(tmp_path / "x")], tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip().splitlines()[-1]]
    assert "--renorm" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


def test_an_atlas_of_spectra_is_saved_and_redrawn_bit_for_bit(tmp_path):
    out = tmp_path / "atl"
    cmd = [sys.executable, "-m", "dpwarp", "atlas", "--map", "lyapunov", "--model", "point", "--res", "6",
           "--t-max", "5", "--sweep", "m2/m1=0.5,1", "--device", "cpu", "--quiet", "--out", str(out)]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    panel = np.load(tmp_path / "atl.atlas" / "panel_000.npy")
    assert panel.shape == (6, 6, 4)
    again = subprocess.run([sys.executable, "-m", "dpwarp", "atlas", "--from-data", str(tmp_path / "atl.atlas"),
                            "--out", str(tmp_path / "re")], cwd=tmp_path, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "re.png").read_bytes() == (tmp_path / "atl.png").read_bytes()
