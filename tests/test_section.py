"""Poincaré sections (dpwarp section): seeds on the energy shell, crossings located inside the
step against SciPy's event location, the energy at every crossing, a regular orbit's crossings
on one closed curve, the device histogram against the crossings, the command's outputs and
its one-line errors.  Small runs: point model, RK4, float64 (two kernel variants: the section
observer and the FTLE tangent observer)."""

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dpwarp import section
from dpwarp.cli import section as cli
from dpwarp.params import ParamError

from physics_reference import reference_rhs, symbolic

CONSTANTS = (1.0, 1.0, 1.0, 1.0, 1.0)  # m1, m2, l1, l2, g: the section's units


def _run(device, energy, starts, crossings=40, t_max=300.0, **kw):
    params = section.section_run_params("point", t_max=t_max)
    spec = section.SectionSpec(params, energy, orbits=len(starts[0]), crossings=crossings, res=64,
                               indicator_time=kw.pop("indicator_time", 100.0), **kw)
    recs = []
    r = section.run_section(spec, device, on_crossings=lambda first, rec: recs.append((first, rec)), starts=starts)
    assert [f for f, _ in recs] == sorted(f for f, _ in recs)
    return r, np.concatenate([rec for _, rec in recs])


def test_seeds_lie_on_the_shell_inside_the_allowed_region():
    k = section.coefficients(section.section_run_params("point"))
    th2, p2 = section.seeds(20000, -1.0, k, seed=3)
    assert np.all(np.abs(p2) <= section.p2_bound(th2, -1.0, k))
    y = section.section_states(th2, p2, -1.0, k)
    assert np.all(y[:, 0] == 0) and np.all(y[:, 2] >= 0)
    np.testing.assert_allclose(section.energy_of(y, k), -1.0, atol=1e-12)
    np.testing.assert_allclose(section.momenta(y, k)[1], p2, atol=1e-12)
    # uniform over the region: the share of seeds with |θ2| < 1 is that part's area share
    grid = np.linspace(-np.pi, np.pi, 200001)
    width = 2 * section.p2_bound(grid, -1.0, k)
    share = np.trapezoid(np.where(np.abs(grid) < 1, width, 0), grid) / np.trapezoid(width, grid)
    assert abs(np.mean(np.abs(th2) < 1) - share) < 4 * np.sqrt(share * (1 - share) / th2.size)
    again = section.seeds(20000, -1.0, k, seed=3)
    assert np.array_equal(again[0], th2) and np.array_equal(again[1], p2)


def _scipy_crossings(y0, t_end):
    """(t, θ2, p2) of the upward passages of θ1 through multiples of 2π, by SciPy's event location
    on DOP853 at rtol 1e-12 with the symbolic equations; p2 = ∂E/∂ω2 by central differences of the
    symbolic energy (exact for a quadratic in ω2)."""
    _, energy = symbolic("point")
    ev = lambda t, y: np.sin(y[0])  # noqa: E731
    ev.direction = 1
    sol = solve_ivp(reference_rhs("point", CONSTANTS), (0, t_end), y0, method="DOP853", rtol=1e-12, atol=1e-12,
                    events=ev)
    t, y = sol.t_events[0], sol.y_events[0]
    up = np.cos(y[:, 0]) > 0  # sin θ1 rises through 0 at θ1 = 2πk with ω1 > 0 (and at π + 2πk with ω1 < 0)
    t, y = t[up & (t > 1e-9)], y[up & (t > 1e-9)]
    d = 1e-3
    p2 = (energy(y[:, 0], y[:, 1], y[:, 2], y[:, 3] + d, *CONSTANTS)
          - energy(y[:, 0], y[:, 1], y[:, 2], y[:, 3] - d, *CONSTANTS)) / (2 * d)
    return t, np.angle(np.exp(1j * y[:, 1])), p2


def test_crossings_match_scipy_event_location(device):
    # a regular orbit (E = -2.5: RK4's global error at dt = 0.01 over t = 60 is ~1e-8; measured 8e-9)
    # and one in the chaotic sea (E = -1, where errors grow ~e^(λt): measured 1e-6): the crossings'
    # (t, θ2, p2) agree to 1e-7 and 1e-5; the step-end values would be off by up to h |ω| ~ 1e-2
    for energy, start, tol in ((-2.5, (0.3, 0.0), 1e-7), (-1.0, (0.0, 0.0), 1e-5)):
        r, rec = _run(device, energy, (np.array([start[0]]), np.array([start[1]])), crossings=8, t_max=60.0)
        k = section.coefficients(section.section_run_params("point"))
        y0 = section.section_states(np.array([start[0]]), np.array([start[1]]), energy, k)[0]
        t, th2, p2 = _scipy_crossings(y0, 60.0)
        got = rec[0][np.isfinite(rec[0, :, 0])]
        n = min(len(t), len(got))
        assert n >= 5 and n == r.made[0]
        np.testing.assert_allclose(got[:n, 0], t[:n], rtol=0, atol=tol)
        np.testing.assert_allclose(got[:n, 1], th2[:n], rtol=0, atol=tol)
        np.testing.assert_allclose(got[:n, 2], p2[:n], rtol=0, atol=tol)


@pytest.mark.matrix
def test_dense_output_crossings_match_scipy(device):
    # an adaptive pair locates the crossing on its own dense output (order 7 for dop853): on the
    # regular orbit the crossings agree with SciPy's to its tolerance (rtol 1e-10 here: measured 3e-9)
    params = section.section_run_params("point", t_max=60.0, integrator="dop853", rtol=1e-10)
    spec = section.SectionSpec(params, -2.5, orbits=1, crossings=8, res=64, indicator_time=50.0)
    recs = []
    section.run_section(spec, device, on_crossings=lambda first, rec: recs.append(rec),
                        starts=(np.array([0.3]), np.array([0.0])))
    k = section.coefficients(params)
    t, th2, p2 = _scipy_crossings(section.section_states(np.array([0.3]), np.array([0.0]), -2.5, k)[0], 60.0)
    got = recs[0][0]
    np.testing.assert_allclose(got[:, 0], t[:8], rtol=0, atol=1e-7)
    np.testing.assert_allclose(got[:, 1], th2[:8], rtol=0, atol=1e-7)
    np.testing.assert_allclose(got[:, 2], p2[:8], rtol=0, atol=1e-7)


def test_energy_at_every_crossing(device):
    # the interpolated state's energy at each crossing: RK4 at dt = 0.01 conserves E to a few
    # 1e-7 of the well's depth (6 m1 g l1) over t = 300, and the Hermite cubic adds O(h⁴) ~ 1e-9;
    # 3e-6 m1 g l1 = 5e-7 of the depth bounds both (measured on the CPU: 1.4e-6, chaotic orbits
    # drifting most; the SciPy test above checks where the crossings are)
    k = section.coefficients(section.section_run_params("point"))
    th2, p2 = section.seeds(24, -1.0, k, seed=1)
    r, rec = _run(device, -1.0, (th2, p2), crossings=40, t_max=300.0)
    e = rec[..., 3][np.isfinite(rec[..., 0])]
    assert e.size == r.total_crossings >= 24 * 30
    assert np.max(np.abs(e + 1.0)) < 3e-6
    # every crossing lies on the plane: θ2 wrapped, |p2| inside the allowed region
    ok = np.isfinite(rec[..., 0])
    assert np.all(np.abs(rec[..., 2][ok]) <= section.p2_bound(rec[..., 1][ok], -1.0 + 3e-6, k) + 1e-9)
    assert np.all((rec[..., 1][ok] >= -np.pi) & (rec[..., 1][ok] < np.pi))


def _curve_residual(th, p):
    """Max distance (in units of the points' spread) of the points from one smooth closed curve
    r(φ) around their centroid (a Fourier series of 8 harmonics, least squares)."""
    x, y = (th - th.mean()) / th.std(), (p - p.mean()) / p.std()
    phi, r = np.arctan2(y, x), np.hypot(x, y)
    a = np.column_stack([np.ones_like(phi)] + [f(j * phi) for j in range(1, 9) for f in (np.cos, np.sin)])
    c, *_ = np.linalg.lstsq(a, r, rcond=None)
    return float(np.max(np.abs(a @ c - r)))


def test_a_regular_orbit_crosses_on_one_closed_curve(device):
    r, rec = _run(device, -2.5, (np.array([0.3, 0.0]), np.array([0.0, 0.0])), crossings=300, t_max=3000.0,
                  indicator_time=500.0)
    # (0.3, 0) at E = -2.5 lies on a KAM torus: its 300 crossings fill one closed curve to 1e-3 of its
    # size, and its indicator calls it regular; a start in the chaotic sea at E = -1 (below) fills an area
    assert r.made[0] == 300 and not r.chaotic[0]
    assert _curve_residual(rec[0, :, 1], rec[0, :, 2]) < 1e-3
    _, sea = _run(device, -1.0, (np.array([0.0]), np.array([0.0])), crossings=300, t_max=3000.0)
    assert _curve_residual(sea[0, :, 1], sea[0, :, 2]) > 0.1


def test_the_histogram_counts_every_crossing(device):
    k = section.coefficients(section.section_run_params("point"))
    th2, p2 = section.seeds(30, -1.0, k, seed=2)
    r, rec = _run(device, -1.0, (th2, p2), crossings=20, t_max=200.0, threshold=0.03)
    spec = r.spec
    assert r.hist.sum() == r.total_crossings == np.isfinite(rec[..., 0]).sum()
    lo, hi = spec.p2_range
    for cls in (0, 1):
        mine = rec[r.chaotic == bool(cls)]
        mine = mine[np.isfinite(mine[..., 0])]
        col = np.floor((mine[:, 1] + np.pi) / (2 * np.pi) * spec.res).astype(int)
        row = np.floor((hi - mine[:, 2]) / (hi - lo) * spec.res).astype(int)
        want = np.zeros((spec.res, spec.res), np.int64)
        np.add.at(want, (row, col), 1)
        assert np.array_equal(r.hist[cls], want)
    np.testing.assert_array_equal(r.chaotic, ~(r.ftle < 0.03))


def test_command_writes_figure_histograms_and_crossings(tmp_path, capsys):
    out = tmp_path / "s"
    assert cli.entry(["--out", str(out), "--orbits", "16", "--per-orbit", "10", "--res", "32", "--device", "cpu",
                      "--indicator-time", "50", "--crossings", "--quiet"]) == 0
    meta = json.loads((tmp_path / "s.json").read_text())
    hist = np.load(tmp_path / "s.npy")
    rec = np.load(tmp_path / "s.crossings.npy")
    assert hist.shape == (2, 32, 32) and hist.dtype == np.int64 and rec.shape == (16, 10, 4)
    assert meta["crossings"] == hist.sum() == np.isfinite(rec[..., 0]).sum() == 160
    assert meta["units"]["momentum"] == "m1 l1^2 sqrt(g/l1)" and meta["energy"] == -1.0
    assert meta["orbits_regular"] + meta["orbits_chaotic"] == 16 and meta["crossings_per_s"] > 0
    import cv2

    img = cv2.imread(str(tmp_path / "s.png"))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100


def test_energy_sweep_video(tmp_path):
    pytest.importorskip("av")
    from dpwarp.videofile import probe

    out, video = tmp_path / "sweep", tmp_path / "sweep.mp4"
    assert cli.entry(["--out", str(out), "--orbits", "8", "--per-orbit", "5", "--res", "32", "--device", "cpu",
                      "--indicator-time", "20", "--video", str(video), "--energies=-2,-1,2", "--quiet"]) == 0
    info, _ = probe(video)
    assert info.frames == 2
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert meta["energies"] == [-2.0, -1.0] and [f["energy"] for f in meta["frames"]] == [-2.0, -1.0]


@pytest.mark.parametrize("argv, option", [
    (["--energy=-5"], "--energy"),
    (["--orbits", "0"], "--orbits"),
    (["--per-orbit", "0"], "--per-orbit"),
    (["--threshold", "0"], "--threshold"),
    (["--start", "0,0,0,0", "--energy", "1"], "--start"),
    (["--video", "x.mp4"], "--energies"),
    (["--m2", "-1"], "--m2"),
    (["--video", "nowhere/x.mp4", "--energies=-2,-1,2"], "--video"),
    (["--video", "x.avi", "--energies=-2,-1,2"], "--video"),
    (["--video", "x.mp4", "--energies=-2,-1,1"], "--energies"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, option):
    assert cli.entry(argv + ["--out", str(tmp_path / "s"), "--device", "cpu", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dpwarp section: error: {option}:"), err
    assert not list(tmp_path.iterdir())


def test_unknown_system_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as e:
        cli.entry(["--system", "triple"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--system" in err[0]


def test_starts_outside_the_region_are_refused():
    spec = section.SectionSpec(section.section_run_params("point", t_max=10.0), -2.5, orbits=1, crossings=1)
    with pytest.raises(ParamError, match="allowed region"):
        section.run_section(spec, "cpu", starts=(np.array([0.0]), np.array([5.0])))


def _hermite(a0, a1, b0, b1, s):
    return ((2 * s**3 - 3 * s**2 + 1) * a0 + (s**3 - 2 * s**2 + s) * b0 + (3 * s**2 - 2 * s**3) * a1
            + (s**3 - s**2) * b1), ((6 * s**2 - 6 * s) * (a0 - a1) + (3 * s**2 - 4 * s + 1) * b0 + (3 * s**2 - 2 * s) * b1)


def test_observer_counts_upward_passages_inside_one_step(device):
    # the observer's hooks on hand-made steps of h = 0.01 (θ1, θ2, ω1, ω2): a passage between the
    # step ends; passages at a turning point inside the step (up through 0 and back, down through
    # 2π and back up); a turning point that stays short of the level; a downward passage
    import warp as wp

    from dpwarp.kernels.models import POINT
    from dpwarp.kernels.observer import FIXED_CLOCK
    from dpwarp.kernels.section import SECTION, SectionParams

    hooks = SECTION.build(POINT, wp.float64, "native", FIXED_CLOCK)
    observe, resolve = hooks.observe, hooks.resolve

    @wp.kernel
    def probe(op: SectionParams, z0s: wp.array(dtype=wp.vec4d), z1s: wp.array(dtype=wp.vec4d), h: wp.float64,
              codes: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.float64)):
        i = wp.tid()
        z0 = z0s[i]
        z1 = z1s[i]
        ov = wp.vec3d(wp.float64(0.0), wp.float64(i), wp.float64(0.0))
        o, c = observe(op, ov, z0, z1, op.k, h)
        if c != 0:
            o, c = resolve(op, o, z0, z1, z0, wp.int64(0), wp.float64(0.0), h, c)
        codes[i] = c
        counts[i] = o[2]

    h = 0.01
    tp = 2 * np.pi
    z0 = np.array([[-0.005, 0.2, 1.0, 0.1], [-0.0011, 0.2, 1.0, 0.1], [tp + 0.0011, 0.2, -1.0, 0.1],
                   [-0.004, 0.2, 1.0, 0.1], [0.005, 0.2, -1.0, 0.1]])
    z1 = np.array([[0.005, 0.21, 1.0, 0.1], [-0.0012, 0.21, -1.0, 0.1], [tp + 0.0012, 0.21, 1.0, 0.1],
                   [-0.004, 0.21, -1.0, 0.1], [-0.005, 0.21, -1.0, 0.1]])
    k = section.coefficients(section.section_run_params("point"))
    op = SectionParams()
    op.k = wp.types.vector(5, wp.float64)(*k)
    op.n_cross = 10
    op.th2_lo, op.th2_hi, op.p2_lo, op.p2_hi, op.res = -np.pi, np.pi, -3.0, 3.0, 8
    op.hist = wp.zeros((2, 8, 8), dtype=wp.int32, device=device)
    op.keep = 1
    op.out = wp.full((5, 10), value=wp.vec4d(np.nan, np.nan, np.nan, np.nan), dtype=wp.vec4d, device=device)
    codes = wp.zeros(5, dtype=wp.int32, device=device)
    counts = wp.zeros(5, dtype=wp.float64, device=device)
    wp.launch(probe, dim=5, inputs=[op, wp.array(z0, dtype=wp.vec4d, device=device),
                                    wp.array(z1, dtype=wp.vec4d, device=device), h, codes, counts], device=device)
    assert counts.numpy().tolist() == [1, 1, 1, 0, 0] and np.all(codes.numpy() == 0)
    out = op.out.numpy()
    assert op.hist.numpy().sum() == 3
    for i, level, side in ((0, 0.0, None), (1, 0.0, "before the top"), (2, tp, "after the bottom")):
        s = out[i, 0, 0] / h  # t = (index + s) h with index 0
        theta, slope = _hermite(z0[i, 0], z1[i, 0], h * z0[i, 2], h * z1[i, 2], s)
        assert abs(theta - level) < 1e-12 and slope > 0, (i, s, theta, slope)
        if side == "before the top":
            assert s < 0.5
        if side == "after the bottom":
            assert s > 0.5
