"""Adaptive steps (embedded pairs): tableaux, SciPy agreement, orders, dense output, energy,
flip times against SciPy's DOP853, invariance of the map under tiling, launch size and lanes."""

import dataclasses
import json

import numpy as np
import pytest
import warp as wp
from scipy.integrate import solve_ivp

from dpwarp.flipmap import compute_flip_map
from dpwarp.kernels.embedded import make_dense_probe_kernel
from dpwarp.kernels.embedded import (DOP853_TABLEAU, DOPRI54_TABLEAU, EMBEDDED, SCIPY_CONTROLLER, EmbeddedTableau,
                                     StepController)
from dpwarp.kernels.models import MODELS, PendulumParams
from dpwarp.kernels.status import Status
from dpwarp.params import ParamError, RunParams
from dpwarp.trajectory import energies, integrate, integrate_adaptive
from physics_reference import reference_rhs

C = (1.3, 0.7, 1.1, 0.9, 9.81)  # non-default constants (m1, m2, l1, l2, g), seconds
REGULAR = (0.3, -0.2, 0.1, 0.0)
SCIPY_METHOD = {"dopri54": "RK45", "dop853": "DOP853"}


def random_starts(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-2.5, 2.5, (n, 2)), rng.uniform(-1.0, 1.0, (n, 2))])


def test_tableaux_are_validated():
    assert DOPRI54_TABLEAU.stages == 7 and DOP853_TABLEAU.stages == 13
    assert EMBEDDED["dopri54"].rhs_per_step == 6 and EMBEDDED["dop853"].rhs_per_step == 12
    assert EMBEDDED["dop853"].dense_evaluations == 3
    bad_b = list(DOPRI54_TABLEAU.b)
    bad_b[2] += 1e-9
    with pytest.raises(ValueError, match="quadrature|FSAL"):
        dataclasses.replace(DOPRI54_TABLEAU, b=tuple(bad_b))
    rows = [list(r) for r in DOP853_TABLEAU.dense_rows]
    rows[4][13] += 1e-6  # one digit of D wrong
    with pytest.raises(ValueError, match="dense output"):
        dataclasses.replace(DOP853_TABLEAU, dense_rows=tuple(tuple(r) for r in rows))
    e = list(DOP853_TABLEAU.errors[0])
    e[5] += 1e-6
    with pytest.raises(ValueError, match="sum to 0"):
        dataclasses.replace(DOP853_TABLEAU, errors=(tuple(e), DOP853_TABLEAU.errors[1]))
    with pytest.raises(ValueError, match="max_factor"):
        StepController(min_factor=0.5, max_factor=0.9)
    with pytest.raises(Exception):  # frozen
        DOP853_TABLEAU.order = 7
    assert isinstance(DOP853_TABLEAU, EmbeddedTableau)


@pytest.mark.parametrize("name", ["dopri54", "dop853"])
@pytest.mark.parametrize("model", ["point", "rod"])
def test_adaptive_takes_scipys_steps(name, model, device):
    """With SciPy's controller, the same accepted steps and rhs evaluations as ``solve_ivp``
    (same pair, same rule) on random chaotic starts, and the same answer to 1 % of its error.

    The error is measured against DOP853 at rtol 1e-13; the two codes differ only in the
    rounding of the right-hand side.
    """
    y0 = random_starts(2, 7)
    t, tol = 2.0, 1e-10
    y, acc, rej, st = integrate_adaptive(model, y0, t, C, name, rtol=tol, atol=tol, device=device,
                                         controller=SCIPY_CONTROLLER)
    assert (st == Status.NO_FLIP).all()
    pair = EMBEDDED[name]
    for k in range(len(y0)):
        sol = solve_ivp(reference_rhs(model, C), (0, t), y0[k], method=SCIPY_METHOD[name], rtol=tol, atol=tol)
        ref = solve_ivp(reference_rhs(model, C), (0, t), y0[k], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        assert acc[k] == len(sol.t) - 1
        assert pair.rhs_per_step * (acc[k] + rej[k]) + 2 == sol.nfev
        err = np.abs(sol.y[:, -1] - ref).max()
        assert np.abs(y[k] - sol.y[:, -1]).max() <= 0.01 * err + 1e-12, (k, err)


@pytest.mark.parametrize("name, order", [("dopri54", 5), ("dop853", 8)])
def test_adaptive_error_scales_with_tolerance(name, order, device):
    """Global error ∝ tol (tolerance proportionality) and ∝ N^(−order) in the number of steps N
    (fits of log error; measured slopes 1.00 / −5.46 for dopri54, 1.03 / −8.80 for dop853)."""
    t = 4.0
    ref = solve_ivp(reference_rhs("point", C), (0, t), REGULAR, method="DOP853", rtol=2.3e-14, atol=1e-14).y[:, -1]
    tols = np.logspace(-5, -10, 6) if name == "dopri54" else np.logspace(-6, -12, 7)
    errs, cost = [], []
    for tol in tols:
        y, acc, rej, _ = integrate_adaptive("point", [REGULAR], t, C, name, rtol=tol, atol=tol, device=device)
        errs.append(np.abs(y[0] - ref).max())
        cost.append(acc[0] + rej[0])
    slope_tol = np.polyfit(np.log(tols), np.log(errs), 1)[0]
    slope_n = np.polyfit(np.log(cost), np.log(errs), 1)[0]
    assert abs(slope_tol - 1.0) < 0.15, (errs, slope_tol)
    assert abs(-slope_n - order) < 1.0, (errs, cost, slope_n)


@pytest.mark.parametrize("name, dense_order", [("dopri54", 4), ("dop853", 7)])
def test_adaptive_dense_output_order(name, dense_order, device):
    """Inside one step of h the interpolant's error is O(h^(q+1)) (q: its order; fit of log
    error against log h at x = 0.3, 0.5, 0.8), and it meets the step's ends exactly."""
    pair = EMBEDDED[name]
    model = MODELS["point"]
    p = PendulumParams()
    p.m1, p.m2, p.l1, p.l2, p.g = C
    xs = np.array([0.0, 0.3, 0.5, 0.8, 1.0])
    hs = np.array([0.16, 0.12, 0.09, 0.065]) if name == "dop853" else np.array([0.1, 0.07, 0.05, 0.035])
    y0 = np.array([[1.0, -0.5, 0.4, 0.2]])
    kernel = make_dense_probe_kernel(model, pair, wp.float64)
    errs = []
    for h in hs:
        ys = wp.array(y0, dtype=wp.vec4d, device=device)
        y1 = wp.empty(1, dtype=wp.vec4d, device=device)
        yx = wp.empty((1, len(xs)), dtype=wp.vec4d, device=device)
        wp.launch(kernel, dim=1, inputs=[p, float(h), wp.array(xs, dtype=wp.float64, device=device), ys, y1, yx], device=device)
        got = yx.numpy()[0]
        assert np.array_equal(got[0], y0[0])
        assert np.abs(got[-1] - y1.numpy()[0]).max() < 1e-14
        sol = solve_ivp(reference_rhs("point", C), (0, h), y0[0], method="DOP853", rtol=2.3e-14, atol=1e-15,
                        dense_output=True)
        exact = sol.sol(xs[1:-1] * h).T
        errs.append(np.abs(got[1:-1] - exact).max())
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - (dense_order + 1)) < 0.6, (errs, slope)


def test_adaptive_energy_drift_beats_rk4_at_equal_cost(device):
    """Energy error of dop853 at rtol 1e-10 against RK4 with the fixed step that costs the same
    number of rhs evaluations, over 20 s of a chaotic start of both models (measured: dop853
    is 10³–10⁴ × closer).  Scale: d + e, the depth of the potential well."""
    y0 = np.array([[2.0, 1.2, 0.0, 0.5]])
    t = 20.0
    for model in ("point", "rod"):
        _, _, _, d, e = MODELS[model].host_coefficients(*C)
        e0 = energies(model, y0, C, device=device)[0]
        y, acc, rej, _ = integrate_adaptive(model, y0, t, C, "dop853", rtol=1e-10, atol=1e-10, device=device)
        rhs = 12 * (acc[0] + rej[0]) + 2
        drift_adaptive = abs(energies(model, y, C, device=device)[0] - e0) / (d + e)
        yr = integrate(model, y0, t, t / (rhs / 4), C, "rk4", device=device)
        drift_rk4 = abs(energies(model, yr, C, device=device)[0] - e0) / (d + e)
        assert drift_adaptive * 100 < drift_rk4, (model, drift_adaptive, drift_rk4, rhs)


def test_adaptive_step_limit_status(device):
    """A minimum step that the tolerance needs to undercut ends the pendulum with STEP_LIMIT."""
    y, acc, rej, st = integrate_adaptive("point", [(2.0, 2.0, 0.0, 0.0), REGULAR], 5.0, C, "dopri54", rtol=1e-12,
                                         atol=1e-12, device=device, h_min=0.02)
    assert list(st) == [Status.STEP_LIMIT, Status.STEP_LIMIT]
    _, _, _, st = integrate_adaptive("point", [(2.0, 2.0, 0.0, 0.0)], 5.0, C, "dopri54", rtol=1e-6, atol=1e-6,
                                     device=device, h_min=1e-4)
    assert st[0] == Status.NO_FLIP


def _flip_params(**kw):
    base = dict(model="point", m1=1.3, m2=0.7, l1=1.1, l2=0.9, g=9.81, time_unit="seconds", res=6,
                center1=0.4, center2=-0.3, span1=2.5, span2=2.5, t_max=4.0, dt=0.05, integrator="dop853",
                rtol=1e-12, atol=1e-12)
    base.update(kw)
    return RunParams(**base)


def _scipy_flip_times(params, rtol, todo):
    """Flip time of the pixels ``todo`` of ``params``' window from SciPy's DOP853 with a root event."""
    from dpwarp.grid import axes

    th1, th2 = axes(params)
    f = reference_rhs(params.model, params.physical_constants())
    out = np.full((params.res, params.res), np.nan)

    def ev(q):
        def e(_t, y):
            return abs(y[q]) - np.pi
        e.terminal = True
        return e

    for i, b in enumerate(th2):
        for j, a in enumerate(th1):
            if not todo[i, j]:
                continue
            sol = solve_ivp(f, (0, params.t_max), [a, b, params.omega1, params.omega2], method="DOP853",
                            rtol=rtol, atol=rtol, events=[ev(0), ev(1)])
            hits = [t[0] for t in sol.t_events if len(t)]
            if hits:
                out[i, j] = min(hits)
    return out


@pytest.mark.parametrize("model", ["point", "rod"])
def test_adaptive_flip_times_match_scipy_dop853(model, device):
    """Flip times of a dop853 map at rtol 1e-12 against SciPy's DOP853 event at rtol 1e-12.

    Bound from the tolerance: the error is ∝ tol (tested above), so the map at 1e-11 and 1e-12
    differ by about the 1e-11 map's error, ten times that of either code at 1e-12; the two may
    differ by that much plus 1e-11 of root rounding.  Pixels where the 1e-11 and 1e-12 maps
    differ by more than 1e-6 are past the predictable horizon and skipped.
    """
    params = _flip_params(model=model, res=4, t_max=3.0)
    r = compute_flip_map(params, device)
    ours = r.values
    ours11 = compute_flip_map(params.replace(rtol=1e-11, atol=1e-11), device).values
    todo = r.status != Status.LOW_ENERGY  # energy conservation: these can never flip
    ref = _scipy_flip_times(params, 1e-12, todo)
    assert np.array_equal(np.isnan(ours), np.isnan(ref))
    both = ~np.isnan(ref) & (np.abs(ours - ours11) < 1e-6)
    assert both.sum() >= 5
    bound = np.abs(ours - ours11)[both] + 1e-11
    assert (np.abs(ours - ref)[both] <= bound).all(), np.abs(ours - ref)[both] / bound


@pytest.mark.parametrize("name", ["dopri54", "dop853"])
def test_adaptive_float32_flip_times(name, device):
    """float32 at rtol 1e-5: flip times within 1e-3 s of the float64 map where the float64 maps
    at rtol 1e-10 and 1e-11 agree (predictable pixels); same pixels flip."""
    p32 = _flip_params(precision="float32", integrator=name, rtol=1e-5, atol=1e-7, t_max=3.0)
    a = compute_flip_map(p32, device).values
    b = compute_flip_map(p32.replace(precision="float64", rtol=1e-10, atol=1e-10), device).values
    c = compute_flip_map(p32.replace(precision="float64", rtol=1e-11, atol=1e-11), device).values
    good = ~np.isnan(b) & (np.abs(b - c) < 1e-7)
    assert good.sum() >= 8
    assert np.nanmax(np.abs(a - b)[good]) < 1e-3


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_adaptive_map_invariant_under_tiling_launches_and_lanes(precision, device):
    """Bitwise the same map under tile size, launch length and (CPU) lanes per thread."""
    from dpwarp.engine import run_map
    from dpwarp.map_jobs import FlipTile  # the driver's flip job, here with adaptive steps

    params = _flip_params(precision=precision, res=10, rtol=1e-5 if precision == "float32" else 1e-9, atol=1e-8,
                          t_max=6.0, integrator="dopri54")
    a = run_map(params, FlipTile, device, tile_size=10)
    b = run_map(params, FlipTile, device, tile_size=3, max_chunk=1, workers=1)
    c = run_map(params, FlipTile, device, tile_size=4, launch_seconds=1e-6, max_chunk=7)
    for r in (b, c):
        assert np.array_equal(a.values, r.values, equal_nan=True)
        assert np.array_equal(a.status, r.status)
        assert a.pendulum_steps == r.pendulum_steps
    if device == "cpu" and precision == "float64":
        import functools

        from dpwarp.kernels.driver import KernelOptions

        d = run_map(params, functools.partial(FlipTile, kernel=KernelOptions(lanes=1)), device, tile_size=10)
        assert np.array_equal(a.values, d.values, equal_nan=True)
        assert np.array_equal(a.status, d.status)


def test_adaptive_params_and_cli(tmp_path, python_exe):
    """--integrator dop853 --rtol/--atol reach the run; the JSON holds the step counts; bad
    tolerances get one line and exit 2."""
    import subprocess

    with pytest.raises(ParamError, match="rtol"):
        RunParams(integrator="dop853", precision="float32", rtol=1e-7)
    with pytest.raises(ParamError, match="atol"):
        RunParams(integrator="dop853", atol=0.0)
    assert RunParams(precision="float32", rtol=1e-9).rtol == 1e-9  # fixed steps ignore it
    assert (RunParams(precision="float32").rtol, RunParams().rtol, RunParams(rtol=1e-6).atol) == (1e-5, 1e-8, 1e-8)
    out = tmp_path / "m"
    cmd = [python_exe, "scripts/flipmap.py", "--res", "8", "--t-max", "3", "--integrator", "dop853", "--rtol", "1e-9",
           "--atol", "1e-11", "--device", "cpu", "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "m.json").read_text())
    ad = meta["adaptive"]
    assert meta["params"]["rtol"] == 1e-9 and meta["params"]["atol"] == 1e-11
    assert ad["accepted_steps"] == meta["pendulum_steps"] > 0
    assert ad["rejected_steps"] >= 0
    assert ad["rhs_evaluations"] >= 12 * (ad["accepted_steps"] + ad["rejected_steps"])
    r = subprocess.run(cmd + ["--rtol", "-1"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--rtol" in r.stderr


def test_adaptive_trust_map_compares_rtol_with_rtol_over_10(device):
    """The trust map of an adaptive run: the map's rtol against rtol/10, each the flip map's own
    job; early flips are trusted, their difference is the flip-time difference of the two maps."""
    from dpwarp.engine import run_map
    from dpwarp.kernels.status import MapStatus
    from dpwarp.maps import MapOptions, check_options, job_factory

    params = _flip_params(res=6, rtol=1e-7, atol=1e-9, t_max=5.0, integrator="dopri54")
    options = MapOptions(trust_tol=1e-4)
    check_options("trust", params, options)
    r = run_map(params, job_factory("trust", options), device, tile_size=4)
    a = compute_flip_map(params, device).values
    b = compute_flip_map(params.replace(rtol=1e-8), device).values  # the same atol
    trusted = r.status == MapStatus.TRUSTED
    assert trusted.sum() >= 5
    assert np.array_equal(r.values[trusted], np.abs(a - b)[trusted])
    assert (r.values[trusted] <= 1e-4).all()
    both_none = np.isnan(a) & np.isnan(b) & (r.status != Status.LOW_ENERGY)
    assert (r.status[both_none] == MapStatus.TRUSTED_NO_FLIP).all()
