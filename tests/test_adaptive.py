"""Adaptive steps (embedded pairs): tableaux, SciPy agreement, orders, dense output, energy,
flip times against SciPy's DOP853, invariance of the map under tiling, launch size and lanes."""

import dataclasses
import functools
import json

import numpy as np
import pytest
import warp as wp
from scipy.integrate import solve_ivp

from dpwarp.flipmap import compute_flip_map
from dpwarp.kernels.embedded import (DOP853_TABLEAU, DOPRI54_TABLEAU, SCIPY_CONTROLLER, EmbeddedTableau,
                                     StepController, dense_eval_for)
from dpwarp.kernels.models import MODELS, PendulumParams
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.kernels.status import Status
from dpwarp.params import ParamError, RunParams
from dpwarp.trajectory import energies, integrate, integrate_adaptive
from physics_reference import reference_rhs

#: the variant matrix (``-m matrix``): the combinations the default suite leaves out to stay
#: within its compile budget; each kind, pair and model stays in the default suite once
MATRIX = pytest.mark.matrix

C = (1.3, 0.7, 1.1, 0.9, 9.81)  # non-default constants (m1, m2, l1, l2, g), seconds
REGULAR = (0.3, -0.2, 0.1, 0.0)
SCIPY_METHOD = {"dopri54": "RK45", "dop853": "DOP853"}


def random_starts(n, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-2.5, 2.5, (n, 2)), rng.uniform(-1.0, 1.0, (n, 2))])


def test_tableaux_are_validated():
    assert DOPRI54_TABLEAU.stages == 7 and DOP853_TABLEAU.stages == 13
    assert SOLVERS["dopri54"].rhs_evaluations == 6 and SOLVERS["dop853"].rhs_evaluations == 12
    assert SOLVERS["dop853"].dense_evaluations == 3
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


@pytest.mark.parametrize("model, name", [("point", "dop853"), ("rod", "dopri54"),
                                         pytest.param("point", "dopri54", marks=MATRIX),
                                         pytest.param("rod", "dop853", marks=MATRIX)])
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
    pair = SOLVERS[name]
    for k in range(len(y0)):
        sol = solve_ivp(reference_rhs(model, C), (0, t), y0[k], method=SCIPY_METHOD[name], rtol=tol, atol=tol)
        ref = solve_ivp(reference_rhs(model, C), (0, t), y0[k], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
        assert acc[k] == len(sol.t) - 1
        assert pair.rhs_evaluations * (acc[k] + rej[k]) + 2 == sol.nfev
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


@functools.lru_cache(maxsize=None)
def make_dense_probe_kernel(model, pair, scalar):
    """``dense_probe(params, h, x, y0, y1, yx)``: one step of ``h`` from each ``y0[i]`` (``y1[i]``
    its end) and the dense output at fractions ``x[j]``: ``yx[i, j]``."""
    vec = wp.types.vector(4, scalar)
    stages_attempt = pair.build_attempt(model.rhs)
    dense = pair.build_dense(model.rhs)
    dense_eval = dense_eval_for(pair)

    @wp.kernel(enable_backward=False, module="unique")
    def dense_probe(
        params: PendulumParams, h: scalar, x: wp.array(dtype=scalar), y0: wp.array(dtype=vec),
        y1: wp.array(dtype=vec), yx: wp.array2d(dtype=vec),
    ):
        i = wp.tid()
        yi = y0[i]
        fi = model.rhs(yi, params)
        yn, _f, _e = stages_attempt(yi, fi, h, params, scalar(1e-6), scalar(1e-6))
        y1[i] = yn
        F = dense(yi, fi, h, params)
        for j in range(x.shape[0]):
            v, _d = dense_eval(F, x[j])
            yx[i, j] = yi + v

    return dense_probe


@pytest.mark.parametrize("name, dense_order", [("dopri54", 4), ("dop853", 7)])
def test_adaptive_dense_output_order(name, dense_order, device):
    """Inside one step of h the interpolant's error is O(h^(q+1)) (q: its order; fit of log
    error against log h at x = 0.3, 0.5, 0.8), and it meets the step's ends exactly."""
    pair = SOLVERS[name]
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


@pytest.mark.parametrize("model", ["point", pytest.param("rod", marks=MATRIX)])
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


@pytest.mark.parametrize("name", [pytest.param("dopri54", marks=MATRIX), "dop853"])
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

        from dpwarp.kernels.options import KernelOptions

        lanes = SOLVERS["dopri54"].cpu_lanes(wp.float64)  # the pair's own SIMD lanes against one lane
        d = run_map(params, functools.partial(FlipTile, kernel=KernelOptions(lanes=lanes)), device, tile_size=10)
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
    # fixed steps ignore tolerances: the defaults are kept, so a run's key does not depend on them
    assert RunParams(precision="float32", rtol=1e-9).rtol == RunParams(precision="float32").rtol == 1e-5
    assert (RunParams(precision="float32").rtol, RunParams().rtol) == (1e-5, 1e-8)
    assert RunParams(integrator="dop853", rtol=1e-6).atol == 1e-8  # atol defaults to rtol / 100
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


# --- every map kind on the advance driver ---------------------------------------------------

KIND_CASES = {  # name: (map kind, MapOptions fields)
    "flip": ("flip", {}),
    "ftle": ("ftle", {}),
    "twin_ftle": ("ftle", dict(ftle_method="twin", delta0=1e-7)),
    "horizon": ("horizon", dict(delta0=1e-3, tol=1e-2)),
    "energy": ("energy", {}),
    "trust_flip": ("trust", dict(trust_tol=1e-6)),
    "trust_state": ("trust", dict(trust_on="state", trust_tol=1e-6)),
    "trust_ftle": ("trust", dict(trust_on="ftle", trust_tol=1e-6)),
}


def _kind_params(name, precision="float64", **kw):
    rtol = 1e-5 if precision == "float32" else 1e-8
    base = dict(model="rod", res=8, span1=2.9, span2=2.9, t_max=6.0, dt=0.5, integrator=name, precision=precision,
                rtol=rtol, atol=rtol / 100)
    base.update(kw)
    return RunParams(**base)


def _same_map(a, b):
    assert np.array_equal(a.values, b.values, equal_nan=True)
    assert np.array_equal(a.status, b.status)
    assert (a.pendulum_steps, a.rejected_steps, a.rhs_evaluations) == (b.pendulum_steps, b.rejected_steps,
                                                                       b.rhs_evaluations)


@pytest.mark.parametrize("name, case", [
    (n, c) if n == "dopri54" or c in ("flip", "trust_flip") else pytest.param(n, c, marks=MATRIX)
    for n in ("dopri54", "dop853") for c in KIND_CASES])
def test_every_map_kind_is_adaptive_and_invariant(case, name, device):
    """Every map kind with an adaptive pair: every pixel ends (no ACTIVE left), the step counts
    reach the result (rhs evaluations ≥ the pair's per attempt), and the map is bitwise the
    same under tile size and launch length, and (CPU) one pixel per thread without refill
    against the default lanes with refill (one lane in the default suite, the pair's SIMD
    lanes under ``-m matrix``)."""
    from dpwarp.kernels.options import KernelOptions
    from dpwarp.maps import MapOptions, compute_map

    kind, fields = KIND_CASES[case]
    params, options = _kind_params(name), MapOptions(**fields)
    a = compute_map(kind, params, options, device, tile_size=8)
    assert not (a.status == Status.ACTIVE).any()
    assert a.pendulum_steps > 0 and a.rejected_steps >= 0
    assert a.rhs_evaluations >= SOLVERS[name].rhs_evaluations * (a.pendulum_steps + a.rejected_steps)
    if kind != "trust":
        assert np.isfinite(a.values).any()
    b = compute_map(kind, params, options, device, tile_size=3, max_chunk=1, workers=1)
    _same_map(a, b)
    if device == "cpu":
        c = compute_map(kind, params, options, device, kernel=KernelOptions(lanes=1, refill=False), tile_size=5,
                        launch_seconds=1e-6, max_chunk=3)
        _same_map(a, c)


@pytest.mark.parametrize("case", ["ftle", "horizon", "energy"])
def test_float32_map_kinds_match_float64(case, device):
    """float32 adaptive maps (dopri54, rtol 1e-5) against float64 (rtol 1e-10): FTLE within
    1e-3, horizon times within 3e-2 (median 2e-3) where both separated, energy drift of
    float32's size.

    The horizon bound: float32 rounds each twin apart at ~6e-8 per operation; uncorrelated
    between the twins, that reaches 1e-3..1e-2 of their separation by the threshold, and the
    crossing time moves by that over the separation's logarithmic growth rate (here about 1).
    Measured: the 2-core CPU (poly sin/cos) 8e-4, native sin/cos 2e-3; an H100 (sincosf, FMA
    contraction) 1.02e-2 at one pair of mirrored starts, ≤ 7e-4 elsewhere."""
    from dpwarp.maps import MapOptions, compute_map

    kind, fields = KIND_CASES[case]
    options = MapOptions(**fields)
    a = compute_map(kind, _kind_params("dopri54", "float32"), options, device)
    b = compute_map(kind, _kind_params("dopri54", "float64", rtol=1e-10, atol=1e-12), options, device)
    assert not (a.status == Status.ACTIVE).any()
    if case == "ftle":
        assert np.nanmax(np.abs(a.values - b.values)) < 1e-3
    elif case == "horizon":
        both = np.isfinite(a.values) & np.isfinite(b.values)
        d = np.abs(a.values - b.values)[both]
        assert both.sum() >= 3 and d.max() < 3e-2 and np.median(d) < 2e-3
    else:
        assert np.nanmax(a.values) < 1e-3 and np.nanmax(b.values) < 1e-7


def test_tangent_follows_the_states_accepted_steps(device):
    """The FTLE run controls the state's error only, so its state takes the steps of the plain
    run: the same accepted and rejected counts and, at t_max, bitwise the same state (the
    tangent rhs computes f(y) with the plain rhs's expressions; renormalisation rescales the
    tangent part of the FSAL slope by recomputing it)."""
    from dpwarp.grid import tiles
    from dpwarp.kernels.status import MapStatus
    from dpwarp.map_jobs import FINAL, FTLE, ObserverTile, _sensitivity_params
    from dpwarp.maps import MapOptions

    params = _kind_params("dop853", res=6, rtol=1e-9, atol=1e-11)
    op = _sensitivity_params(params, MapOptions(renorm=3))
    tile = tiles(params.res, params.res)[0]
    runs = []
    for obs in (FTLE, FINAL):
        job = ObserverTile(params, tile, device, obs, op)
        job.start()
        while job.steps_done < job.n_total:
            job.step(3)
        runs.append(job)
    ftle, plain = runs
    assert np.array_equal(ftle.state.steps.numpy(), plain.state.steps.numpy())
    assert np.array_equal(ftle.state.rejected.numpy(), plain.state.rejected.numpy())
    assert np.array_equal(ftle.states()[..., :4], plain.states())
    assert (ftle.state.status.numpy() == MapStatus.DONE).all()


def test_adaptive_ftle_and_horizon_match_fixed_steps_at_small_dt(device):
    """dop853 at rtol 1e-11 against RK4 at dt 1e-3 (both far more accurate than the maps'
    spread): the tangent FTLE within 1e-6; the twin FTLE within 1e-5 (a finite difference
    of δ0 = 1e-7 renormalised every 10 steps, at other times in each run: its own
    nonlinearity, measured 2e-6); horizon times within 1e-5 (RK4's separation time is
    interpolated linearly in the distance: O(dt²))."""
    from dpwarp.maps import MapOptions, compute_map

    ad = _kind_params("dop853", rtol=1e-11, atol=1e-13)
    fx = ad.replace(integrator="rk4", dt=1e-3)
    for case in ("ftle", "twin_ftle", "horizon"):
        kind, fields = KIND_CASES[case]
        options = MapOptions(**fields)
        a = compute_map(kind, ad, options, device)
        b = compute_map(kind, fx, options, device)
        assert np.array_equal(a.status, b.status), case
        ok = np.isfinite(b.values)
        assert ok.sum() >= (5 if case == "horizon" else 40), case
        bound = 1e-6 if case == "ftle" else 1e-5
        assert np.abs(a.values - b.values)[ok].max() < bound, (case, np.abs(a.values - b.values)[ok].max())
        assert a.rhs_evaluations < 12 * b.pendulum_steps  # and at a fraction of RK4's 4 rhs per step


def test_adaptive_trust_state_compares_rtol_with_rtol_over_10(device):
    """The state-mode trust map of an adaptive run: the final-state distance of the run at rtol
    and at rtol/10 falls with the tolerance (∝ rtol: the ratio between rtol 1e-7 and 1e-9 on
    the pixels trusted at both is near 100) and is far below the rtol/10 run's own error."""
    from dpwarp.kernels.status import MapStatus
    from dpwarp.maps import MapOptions, compute_map

    options = MapOptions(trust_on="state", trust_tol=1e-2)
    r7 = compute_map("trust", _kind_params("dopri54", t_max=2.0, rtol=1e-7, atol=1e-9), options, device)
    r9 = compute_map("trust", _kind_params("dopri54", t_max=2.0, rtol=1e-9, atol=1e-11), options, device)
    both = (r7.status == MapStatus.TRUSTED) & (r9.status == MapStatus.TRUSTED)
    assert both.sum() >= 40
    ratio = np.median(r7.values[both] / r9.values[both])
    assert 20 < ratio < 500, ratio
    assert r7.rejected_steps > 0 and r7.rhs_evaluations > r9.rhs_evaluations / 10


@pytest.mark.parametrize("on", ["flip", "ftle"])
def test_an_adaptive_trust_map_past_its_step_limit_keys_the_code(tmp_path, on):
    """A pixel whose tolerance asks for a step below the maps' minimum h_min = 1e-12 · t_max
    (the one bound on an adaptive map's steps) ends with STEP_LIMIT.  At t_max = 1e11 (h_min =
    0.1 time units) every start the rod's dopri54 run at rtol 1e-8 integrates asks for a
    shorter step after its first.  The flipmap run counts the code, its JSON palette keys it
    and its figure's legend has a swatch in its colour (an 11 × 11 square inside the swatch's
    frame; the map's pixels are blocks of 64 × 64 screen pixels)."""
    import cv2

    from dpwarp.cli.flipmap import entry
    from dpwarp.kinds.trust import TRUST_PALETTE

    out = tmp_path / "t"
    assert entry(["--map", "trust", "--trust-on", on, "--system", "rod", "--res", "8", "--span", "2.9",
                  "--integrator", "dopri54", "--rtol", "1e-8", "--t-max", "1e11", "--dt", "1e11", "--device", "cpu",
                  "--figure", "--quiet", "--out", str(out)]) == 0
    status = np.load(out.with_suffix(".status.npy"))
    meta = json.loads(out.with_suffix(".json").read_text())
    limited = int((status == Status.STEP_LIMIT).sum())
    assert limited >= 48 and meta["status_counts"]["step_limit"] == limited
    code, color, label = next(e for e in TRUST_PALETTE if e[0] == Status.STEP_LIMIT)
    assert meta["palette_bgr"][label] == list(color)
    fig = cv2.imread(str(tmp_path / "t.figure.png"))
    mask = np.all(fig == np.array(color, np.uint8), axis=-1).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=4)
    sizes = sorted((int(w), int(h)) for _, _, w, h, _ in stats[1:])
    assert (11, 11) in sizes, sizes  # the legend's swatch
    assert all(w >= 64 and h >= 64 for w, h in sizes if (w, h) != (11, 11))  # and the map's pixels


def test_adaptive_resume_reuses_tiles_and_counts(tmp_path, python_exe):
    """An adaptive FTLE map resumed from its tile store (half its tiles deleted) writes the
    same bytes and the same accepted / rejected / rhs counts as the uninterrupted run."""
    import subprocess
    from pathlib import Path

    out = tmp_path / "m"
    cmd = [python_exe, "scripts/flipmap.py", "--map", "ftle", "--res", "12", "--tile", "4", "--t-max", "3",
           "--integrator", "dopri54", "--rtol", "1e-8", "--device", "cpu", "--out", str(out), "--quiet"]
    assert subprocess.run(cmd, capture_output=True, text=True).returncode == 0
    ref = (out.with_suffix(".npy").read_bytes(), json.loads(out.with_suffix(".json").read_text())["adaptive"])
    assert ref[1]["rejected_steps"] >= 0 and ref[1]["rhs_evaluations"] > 6 * ref[1]["accepted_steps"]
    tiles = sorted((Path(str(out) + ".tiles") / "tiles").iterdir())
    assert len(tiles) == 6  # the top half's: the rest is mirrored
    for p in tiles[::2]:
        p.unlink()
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.with_suffix(".npy").read_bytes() == ref[0]
    assert json.loads(out.with_suffix(".json").read_text())["adaptive"] == ref[1]
