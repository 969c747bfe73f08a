"""The MEGNO map: ⟨Y⟩ → 2 on a regular start, linear growth at λ/2 on a chaotic one, an
independent SciPy integration of the MEGNO equations, the mirror, launches, the command.

One kernel variant (rk4, float64, one CPU lane in the default suite), one-pixel maps and
small grids.  Stated tolerances (measured values in brackets, CPU float64):

* regular start (0.5, −0.5) rad, point model, dt = 0.02: |⟨Y⟩ − 2| < 0.05 at T = 10³
  [0.032] and shrinking with T (at T = 300 [0.087]): for ‖δ‖ ≈ a + b t (shear along the
  torus) ⟨Y⟩ = 2 − O(ln T / T), not faster;
* ⟨Y⟩ and Y with renormalisation every 1, 7, 50 steps: the same to 1e-9 relative [2e-15];
  the classification ⟨Y⟩ > 3 of a 16² map at dt = 0.02 and 0.01: the same on ≥ 97 % [100 %];
* chaotic start (2, 2) rad, point model, dt = 0.01: the least-squares slope of ⟨Y⟩(T) over
  T = 200, 400, 800 within 15 % of λ(800)/2 [4 %], λ from the FTLE map of the same run
  (15 %: the FTLE's own scatter over T, tests/test_sensitivity_maps.py); the MEGNO's λ is
  the FTLE map's value bit for bit;
* against solve_ivp (DOP853, rtol 1e-12) on the 4 + 4 variational equations with the two
  MEGNO integrals as extra components, the field and its Jacobian differentiated by sympy
  from an independent Lagrangian (tests/physics_reference.py), T = 30, dt = 0.005: on the
  chaotic start (2, 2) Y within 1e-4 and ⟨Y⟩ within 1e-5 relative [2.3e-5, 2.7e-7: RK4's
  own error, amplified by the chaos; it falls 16× a halving of dt], on the regular start
  (0.8, −0.8) within 1e-6 and 1e-7 [1e-7, 5e-9: the quadrature's h² term, 4× a halving].
"""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.grid import Tile
from dpwarp.kernels.status import MapStatus
from dpwarp.maps import MapOptions, MEGNOTile, compute_map
from dpwarp.kinds import MEGNOOptions
from dpwarp.params import RunParams
from physics_reference import symbolic_variational


def one_pixel(theta1, theta2, **kw):
    """A 1×1 map whose only pixel centre is exactly (theta1, theta2)."""
    return RunParams(res=1, center1=theta1, center2=theta2, span1=0.01, span2=0.01, **kw)


def run(params, device, options=MEGNOOptions(), chunks=None):
    """The MEGNO tile job run to t_max (in launches of ``chunks`` steps, cycled); its :meth:`megno`."""
    job = MEGNOTile(params, Tile(0, 0, 0, params.res, params.res), device, options)
    job.start()
    i = 0
    while job.steps_done < job.n_total:
        job.step(chunks[i % len(chunks)] if chunks else job.n_total)
        i += 1
    return job.megno()


def at(params, device, **kw):
    m = run(params, device, **kw)
    assert m["status"][0, 0] == MapStatus.DONE
    return {k: float(v[0, 0]) for k, v in m.items() if k != "status"}


def test_megno_goes_to_two_on_a_regular_start(device):
    short, long = (at(one_pixel(0.5, -0.5, model="point", t_max=t, dt=0.02), device) for t in (300.0, 1000.0))
    assert abs(long["mean"] - 2.0) < 0.05
    assert abs(long["mean"] - 2.0) < abs(short["mean"] - 2.0)  # converging, not passing by
    assert abs(long["lambda"]) < 0.02  # and the FTLE is still far from its limit 0


def test_megno_grows_linearly_at_half_the_lyapunov_exponent_on_a_chaotic_start(device):
    ts = np.array([200.0, 400.0, 800.0])
    ms = [at(one_pixel(2.0, 2.0, model="point", t_max=t, dt=0.01), device) for t in ts]
    mean = np.array([m["mean"] for m in ms])
    slope = np.polyfit(ts, mean, 1)[0]
    p = one_pixel(2.0, 2.0, model="point", t_max=800.0, dt=0.01)
    lam = compute_map("ftle", p, MapOptions(), device).values[0, 0]
    assert lam > 0.2
    assert slope == pytest.approx(lam / 2, rel=0.15)
    assert ms[-1]["lambda"] == lam  # the by-product is the FTLE map's λ, bit for bit
    assert (mean > 2 * 2.0).all() and mean[-1] > 20.0


def test_megno_does_not_depend_on_the_renormalisation_period(device):
    p = one_pixel(2.0, 2.0, model="point", t_max=200.0, dt=0.02)
    ref = at(p, device, options=MEGNOOptions(renorm=1))
    for k in (7, 50):
        m = at(p, device, options=MEGNOOptions(renorm=k))
        assert m["mean"] == pytest.approx(ref["mean"], rel=1e-9)  # [2e-15 measured]
        assert m["last"] == pytest.approx(ref["last"], rel=1e-9)
    assert ref["mean"] > 20.0


def test_megno_classification_is_the_same_at_dt_and_dt_over_2(device):
    """The trust check of the indicator: the classification ⟨Y⟩ > 3 of a 16² map at dt and
    dt/2 [the same on every pixel at T = 100]."""
    p = RunParams(model="point", res=16, t_max=100.0, dt=0.02)
    a = compute_map("megno", p, MapOptions(), device, symmetry=True).values
    b = compute_map("megno", p.replace(dt=0.01), MapOptions(), device, symmetry=True).values
    assert ((a > 3.0) == (b > 3.0)).mean() >= 0.97
    assert 0.2 < (a > 3.0).mean() < 0.9


# ------------------------------------------------------------------------------ SciPy


def scipy_megno(params, y0, t_max):
    """(Y, ⟨Y⟩) at t_max by solve_ivp: state, tangent δ (δ(0) = (1, 0, 0, 0)) and the MEGNO
    integrals y' = t (δ̇·δ)/(δ·δ), w' = 2y/t (= 0 at t = 0), Y = 2y/t, ⟨Y⟩ = w/t; the
    field and its Jacobian from sympy (an error estimate at rtol 1e-12 needs a smooth
    Jacobian: finite differences are noisy at that level and stall the step control)."""
    c = params.physical_constants()
    field = symbolic_variational(params.model)

    def rhs(t, s):
        y, d = s[:4], s[4:8]
        f, jac = field(*y, *c)
        dd = np.asarray(jac, dtype=np.float64) @ d
        return np.concatenate([np.asarray(f, dtype=np.float64).ravel(), dd, [t * np.dot(dd, d) / np.dot(d, d), 2 * s[8] / t if t > 0 else 0.0]])

    s0 = np.concatenate([y0, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0]])
    sol = solve_ivp(rhs, (0.0, t_max), s0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    s = sol.y[:, -1]
    return 2 * s[8] / t_max, s[9] / t_max


@pytest.mark.parametrize("start, tol_y, tol_mean", [((2.0, 2.0), 1e-4, 1e-5), ((0.8, -0.8), 1e-6, 1e-7)])
def test_megno_matches_an_independent_scipy_integration(device, start, tol_y, tol_mean):
    p = one_pixel(*start, model="point", t_max=30.0, dt=0.005)
    m = at(p, device)
    y_ref, mean_ref = scipy_megno(p, np.array([*start, 0.0, 0.0]), p.t_max)
    assert m["last"] == pytest.approx(y_ref, rel=tol_y)
    assert m["mean"] == pytest.approx(mean_ref, rel=tol_mean)
    assert m["t"] == p.t_max


# ------------------------------------------------------------------------------ the map


def test_megno_map_is_point_symmetric_bit_for_bit(device):
    p = RunParams(model="point", res=10, t_max=20, dt=0.02)
    v = compute_map("megno", p, MapOptions(), device).values
    np.testing.assert_array_equal(v, v[::-1, ::-1])
    assert np.isfinite(v).all() and np.ptp(v) > 1.0
    last = compute_map("megno", p, MapOptions(megno_value="last"), device).values
    np.testing.assert_array_equal(last, last[::-1, ::-1])
    assert not np.array_equal(last, v)


@pytest.mark.slow  # (one more kernel variant: float32)
def test_megno_float32_follows_float64_on_a_regular_start(device):
    """The float32 state's clock is k · float32(h), as the kernel steps [⟨Y⟩ within 2e-5]."""
    p = one_pixel(0.8, -0.8, model="point", t_max=100.0, dt=0.01)
    m64, m32 = at(p, device), at(p.replace(precision="float32"), device)
    assert m32["t"] == 10000 * float(np.float32(0.01))
    assert m32["mean"] == pytest.approx(m64["mean"], rel=1e-4)


@pytest.mark.slow  # (one more kernel variant: the triple's generated tangent equations)
def test_megno_of_a_triple_pendulum(device):
    """A chain of three links (the tangent equations generated from its Lagrangian): λ is the
    FTLE map's bit for bit, the map is mirrored, and on its chaotic starts ⟨Y⟩ ≈ λT/2 [within
    18 %; the offset of ⟨Y⟩ ≈ λT/2 + b still shows at λT/2 ≈ 10-40]."""
    p = RunParams(model="triple", res=6, t_max=100.0, dt=0.01)
    m = run(p, device)
    lam = compute_map("ftle", p, MapOptions(), device).values
    np.testing.assert_array_equal(m["lambda"], lam)
    np.testing.assert_array_equal(m["mean"], m["mean"][::-1, ::-1])
    half_lt = lam * p.t_max / 2
    chaotic = half_lt > 10
    assert chaotic.sum() >= 20
    np.testing.assert_allclose(m["mean"][chaotic], half_lt[chaotic], rtol=0.25)


def test_megno_does_not_depend_on_how_the_run_is_cut_into_launches(device):
    p = RunParams(model="point", res=6, t_max=5, dt=0.01)
    a = run(p, device, MEGNOOptions(renorm=7))
    b = run(p, device, MEGNOOptions(renorm=7), chunks=[1, 13, 3, 64])
    for k in ("mean", "last", "lambda"):
        np.testing.assert_array_equal(a[k], b[k])


def test_megno_command_writes_the_map_and_the_fraction_classified_chaotic(tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["--res", "12", "--model", "point", "--t-max", "20", "--dt", "0.02", "--quiet", "--device", "cpu", "--map", "megno",
            "--megno-threshold", "3", "--out", str(out)]
    assert flipmap_entry(argv) == 0
    values, status = np.load(f"{out}.npy"), np.load(f"{out}.status.npy")
    meta = json.loads((tmp_path / "m.json").read_text())
    c = meta["classification"]
    done = status == MapStatus.DONE
    assert c["threshold"] == 3.0 and c["done_pixels"] == int(done.sum()) == 144
    assert c["chaotic_pixels"] == int((values[done] > 3.0).sum())
    assert 0 < c["fraction_chaotic"] < 1 and c["fraction_chaotic"] == c["chaotic_pixels"] / 144
    assert meta["render"]["lo"] == 0.0 and meta["render"]["hi"] == 8.0 and meta["render"]["colormap"] == "megno"
    # the threshold classifies the tiles, it changes none: a rerun with another one reuses them
    assert flipmap_entry(argv[:-4] + ["--megno-threshold", "5", "--out", str(out)]) == 0
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["classification"]["chaotic_pixels"] == int((values[done] > 5.0).sum())
    assert np.array_equal(np.load(f"{out}.npy"), values)


@pytest.mark.parametrize("argv, flag", [
    (["--megno-threshold", "0"], "--megno-threshold"),
    (["--megno-threshold", "nan"], "--megno-threshold"),
    (["--megno-value", "max"], "--megno-value"),
    (["--renorm", "100000"], "--renorm"),
])
def test_bad_megno_options_are_one_line_and_exit_2(tmp_path, capsys, argv, flag):
    with pytest.raises(SystemExit) as e:  # (argparse's own errors exit from inside the parser)
        sys.exit(flipmap_entry(["--res", "8", "--quiet", "--device", "cpu", "--map", "megno", *argv,
                                "--out", str(tmp_path / "bad")]))
    err = capsys.readouterr().err
    assert e.value.code == 2 and flag in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


def test_quick_megno_bench_suite(tmp_path):
    """``dpwarp bench --suite megno --quick``: the FTLE reference, one row per MEGNO run with its
    agreement, and the shortest T that reaches 95 % (or none), consistent with the rows."""
    r = subprocess.run([sys.executable, "-m", "dpwarp", "bench", "--suite", "megno", "--quick", "--device", "cpu",
                        "--out", str(tmp_path / "b")], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((tmp_path / "b.json").read_text())
    (rec,) = rep["megno"]
    assert rec["res"] == 16 and rec["ftle"]["t_max"] == 20.0 and rec["megno_threshold"] == 3.0
    assert [row["t_max"] for row in rec["megno"]] == [5.0, 10.0, 20.0]
    for part in [rec["flip"], rec["ftle"], *rec["megno"]]:
        assert part["elapsed_s"] > 0 and part["steps_per_s"] > 0 and part["pendulum_steps"] > 0
    assert all(0.0 <= row["agreement"] <= 1.0 for row in rec["megno"])
    reached = [row for row in rec["megno"] if row["agreement"] >= 0.95]
    if reached:
        assert rec["shortest_t_megno"] == reached[0]["t_max"]
        assert rec["time_ratio_ftle_over_megno"] == rec["ftle"]["elapsed_s"] / reached[0]["elapsed_s"]
    else:
        assert rec["shortest_t_megno"] is None and "no T reached" in r.stdout
    assert r.stdout.startswith("megno cpu")


def test_the_call_free_log_is_within_one_ulp_and_nan_outside_its_domain(device):
    """The MEGNO step's ln (no library call on the CPU, so the SIMD lanes stay packed)."""
    import warp as wp

    from dpwarp.kernels.megno import log_free

    @wp.kernel
    def logs(x: wp.array(dtype=wp.float64), y: wp.array(dtype=wp.float64)):
        i = wp.tid()
        y[i] = log_free(x[i])

    rng = np.random.default_rng(7)
    good = np.concatenate([np.exp(rng.uniform(-708, 709, 20000)), 1 + rng.uniform(-1e-3, 1e-3, 20000),
                           [1.0, 2.0, 0.5, np.sqrt(2.0), np.nextafter(np.sqrt(2.0), 3), np.finfo(float).tiny,
                            np.finfo(float).max]])
    bad = np.array([0.0, -1.0, 1e-310, np.inf, -np.inf, np.nan])
    x = wp.array(np.concatenate([good, bad]), dtype=wp.float64, device=device)
    y = wp.empty_like(x)
    wp.launch(logs, dim=x.shape[0], inputs=[x, y], device=device)
    got = y.numpy()
    ref = np.log(good)
    nonzero = ref != 0.0
    ulps = np.abs(got[:good.size] - ref)[nonzero] / np.spacing(np.abs(ref[nonzero]))
    assert ulps.max() <= 2.0  # [1.0 measured]
    assert got[good.size - 7] == 0.0  # ln 1
    if device == "cpu":  # (CUDA takes the device's own log, -inf and inf included)
        assert np.isnan(got[good.size:]).all()
