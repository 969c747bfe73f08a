"""The trust map of the value maps: ``--map trust --trust-on ftle|lyapunov|megno``.

The kernel variants are the default suite's own (the point model's rk4 float64 tangent,
spectrum and MEGNO observers, its float32 tangent, the rod's dopri54 tangent, the triple's
generated tangent FTLE; one CPU lane); the spectrum and MEGNO of more links, in float32 and
with dopri54 are in the matrix.  Stated tolerances (measured values in brackets, CPU float64,
point model, one pixel, dt = 0.02 against dt/2, default trust_tol 1e-3):

* a regular start (0.3, −0.2) rad at T = 200: trusted, difference < 1e-5 [FTLE and
  spectrum 1.7e-9, MEGNO 4e-7];
* the chaotic start (2, 2) rad: trusted at T = 20 [6.3e-6, 6.3e-6, 2.0e-5]; at T = 50
  untrusted at dt = 0.02 [5.3e-2, 7.3e-2, 0.32], the FTLE and spectrum trusted at dt = 0.005
  [5.8e-4] while MEGNO is not [3.1e-3]; at T = 200 untrusted [3.5e-2, 3.5e-2, 0.80]: the
  run and its reference have separated, the finite-time values of the two paths differ;
* the renormalisation period doubled: the same to rounding on every start [< 1e-13].
"""

import sys

import numpy as np
import pytest

from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.kernels.status import MapStatus, Status
from dpwarp.kinds import MAP_KINDS, mirror_refusal
from dpwarp.kinds.trust import TRUST_ON, TRUST_PALETTE, VALUE_TRUST, legend, value_trust_status
from dpwarp.maps import MapOptions, compute_map, describe
from dpwarp.params import RunParams

TRUSTED, UNTRUSTED, DONE = int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED), int(MapStatus.DONE)


def one_pixel(theta1, theta2, **kw):
    """A 1×1 map whose only pixel centre is exactly (theta1, theta2)."""
    return RunParams(model="point", res=1, center1=theta1, center2=theta2, span1=0.01, span2=0.01, **kw)


def trust(params, device, **opts):
    r = compute_map("trust", params, MapOptions(**opts), device)
    return r.status[0, 0], r.values[0, 0]


def distance(a, b):
    """|a − b|, the largest over the channels of a spectrum (the test's own arithmetic)."""
    d = np.abs(a - b)
    return d.max(axis=-1) if d.ndim == 3 else d


# ------------------------------------------------------------------------- the verdicts


@pytest.mark.parametrize("on", list(VALUE_TRUST))
def test_a_regular_start_is_trusted_and_a_chaotic_one_at_large_T_is_not(device, on):
    s, v = trust(one_pixel(0.3, -0.2, t_max=200, dt=0.02), device, trust_on=on)
    assert s == TRUSTED and v < 1e-5
    s, v = trust(one_pixel(2.0, 2.0, t_max=20, dt=0.02), device, trust_on=on)
    assert s == TRUSTED and v < 1e-4  # chaotic, but the run and dt/2 still agree at T = 20
    s, v = trust(one_pixel(2.0, 2.0, t_max=200, dt=0.02), device, trust_on=on)
    assert s == UNTRUSTED and v > 1e-2
    # renormalising half as often changes nothing but rounding, on the chaotic start too
    s, v = trust(one_pixel(2.0, 2.0, t_max=200, dt=0.02), device, trust_on=on, trust_ref="renorm")
    assert s == TRUSTED and v < 1e-12


@pytest.mark.parametrize("on, trusted_at_small_dt", [("ftle", True), ("lyapunov", True), ("megno", False)])
def test_a_dt_too_large_for_the_tolerance_is_untrusted(device, on, trusted_at_small_dt):
    """At T = 50 the chaotic start's FTLE moves by 5e-2 from dt = 0.02 to 0.01, by 6e-4 from
    0.005 to 0.0025: untrusted, then trusted at 1e-3; its MEGNO (≈ λT/2) moves 5× more."""
    s, v = trust(one_pixel(2.0, 2.0, t_max=50, dt=0.02), device, trust_on=on)
    assert s == UNTRUSTED and v > 1e-2
    s, v = trust(one_pixel(2.0, 2.0, t_max=50, dt=0.005), device, trust_on=on)
    assert (s == TRUSTED) == trusted_at_small_dt and 1e-4 < v < 1e-2
    assert trust(one_pixel(2.0, 2.0, t_max=50, dt=0.005), device, trust_on=on, trust_tol=1e-2)[0] == TRUSTED


@pytest.mark.parametrize("on", list(VALUE_TRUST))
def test_the_verdict_is_the_two_maps_computed_apart_compared(device, on):
    """The trust map at dt against dt/2 is the judged map computed twice with its own command's
    options, at dt and at dt/2 with --renorm doubled (renormalised at the same times), bit for bit;
    with --trust-ref renorm, at --renorm R and 2R."""
    p = RunParams(model="point", res=6, t_max=20, dt=0.02)
    tol = 1e-5
    a = compute_map(on, p, MapOptions(), device)
    assert (a.status == DONE).all()
    for ref, b_params, b_opts in (("halfdt", p.replace(dt=0.01), MapOptions(renorm=20)),
                                  ("renorm", p, MapOptions(renorm=20))):
        b = compute_map(on, b_params, b_opts, device)
        t = compute_map("trust", p, MapOptions(trust_on=on, trust_ref=ref, trust_tol=tol), device)
        d = distance(a.values, b.values)
        want = d <= tol
        if on == "megno":
            want &= (a.values > 3.0) == (b.values > 3.0)
        assert np.array_equal(t.status, np.where(want, TRUSTED, UNTRUSTED))
        assert np.array_equal(t.values, d)  # (every pixel compared: the difference, bit for bit)
        if ref == "halfdt":
            assert (t.status == TRUSTED).any() and (t.status == UNTRUSTED).any(), np.sort(d.ravel())
        assert t.pendulum_steps == a.pendulum_steps + b.pendulum_steps


def test_megno_trust_needs_the_same_class_besides_the_value(device):
    """A start whose ⟨Y⟩ at dt and dt/2 agree within tol but straddle the threshold is untrusted:
    the threshold put between the two values of one pixel turns it, and only it, untrusted."""
    p = RunParams(model="point", res=6, t_max=20, dt=0.02)
    a = compute_map("megno", p, MapOptions(), device).values
    b = compute_map("megno", p.replace(dt=0.01), MapOptions(renorm=20), device).values
    d = np.abs(a - b)
    tol = 1e-3
    close = (d > 0) & (d <= tol)
    i = np.unravel_index(np.argmax(np.where(close, d, -1)), d.shape)
    assert close[i]
    thr = (a[i] + b[i]) / 2
    straddle = (a > thr) != (b > thr)
    assert straddle[i]
    base = compute_map("trust", p, MapOptions(trust_on="megno", trust_tol=tol), device)
    moved = compute_map("trust", p, MapOptions(trust_on="megno", trust_tol=tol, megno_threshold=thr), device)
    assert base.status[i] == TRUSTED and moved.status[i] == UNTRUSTED
    want = np.where((d <= tol) & ~straddle, TRUSTED, UNTRUSTED)
    assert np.array_equal(moved.status, want)
    assert np.array_equal(moved.values, base.values)  # the threshold classifies, it changes no value


def test_the_status_rule_on_hand_made_runs():
    """Both DONE: the distance and the class decide; a non-finite run wins over the comparison,
    a step limit over both; the value maps' codes only."""
    opts = MAP_KINDS["trust"].options_of(MapOptions(trust_on="megno", trust_tol=0.1, megno_threshold=3.0))
    nf, sl = int(Status.NONFINITE), int(Status.STEP_LIMIT)
    va = np.array([[2.0, 2.95, 2.0, 2.0, np.nan, np.nan, 2.0]])
    vb = np.array([[2.05, 3.05, 2.5, 2.0, 2.0, np.nan, np.nan]])
    sa = np.array([[DONE, DONE, DONE, DONE, nf, sl, DONE]])
    sb = np.array([[DONE, DONE, DONE, DONE, DONE, nf, sl]])
    status, diff = value_trust_status(opts, (va, sa), (vb, sb))
    assert status.tolist() == [[TRUSTED, UNTRUSTED, UNTRUSTED, TRUSTED, nf, sl, sl]]
    assert diff[0, :4] == pytest.approx([0.05, 0.1, 0.5, 0.0])
    ftle = MAP_KINDS["trust"].options_of(MapOptions(trust_on="ftle", trust_tol=0.1))
    assert value_trust_status(ftle, (va, sa), (vb, sb))[0][0, 1] == TRUSTED  # no class for the FTLE
    lam_a = np.array([[[0.3, 0.0, 0.0, -0.3]]])
    lam_b = np.array([[[0.3, 0.0, 0.2, -0.3]]])  # one exponent of four off
    lyap = MAP_KINDS["trust"].options_of(MapOptions(trust_on="lyapunov", trust_tol=0.1))
    st, d = value_trust_status(lyap, (lam_a, np.array([[DONE]])), (lam_b, np.array([[DONE]])))
    assert st[0, 0] == UNTRUSTED and d[0, 0] == pytest.approx(0.2)


def test_float32_against_float64_is_the_two_maps_compared(device):
    p = RunParams(model="point", res=6, span1=0.5, span2=0.5, t_max=20, dt=0.02, precision="float32")
    a = compute_map("ftle", p, MapOptions(), device)
    b = compute_map("ftle", p.replace(precision="float64"), MapOptions(), device)
    t = compute_map("trust", p, MapOptions(trust_on="ftle", trust_ref="fp64", trust_tol=1e-4), device)
    d = np.abs(a.values - b.values)
    assert np.array_equal(t.values, d)
    assert np.array_equal(t.status, np.where(d <= 1e-4, TRUSTED, UNTRUSTED))


def test_adaptive_steps_are_judged_against_rtol_over_10(device):
    p = RunParams(model="rod", res=8, span1=2.9, span2=2.9, t_max=6.0, dt=0.5, integrator="dopri54", rtol=1e-8,
                  atol=1e-10)
    a = compute_map("ftle", p, MapOptions(), device)
    b = compute_map("ftle", p.replace(rtol=1e-9), MapOptions(), device)
    t = compute_map("trust", p, MapOptions(trust_on="ftle", trust_tol=1e-9), device)
    d = np.abs(a.values - b.values)
    assert np.array_equal(t.values, d)
    assert np.array_equal(t.status, np.where(d <= 1e-9, TRUSTED, UNTRUSTED))
    assert t.rejected_steps == a.rejected_steps + b.rejected_steps
    assert describe("trust", p, MapOptions(trust_on="ftle"))["reference"]["rtol"] == pytest.approx(1e-9)


def test_more_links_the_triple_pendulum(device):
    """The triple's FTLE (its generated tangent equations) judged at dt/2: the two maps compared,
    mirrored as the FTLE map is."""
    p = RunParams(model="triple", res=4, t_max=3.0, dt=0.002, span1=2.0, span2=2.0)
    a = compute_map("ftle", p, MapOptions(), device)
    b = compute_map("ftle", p.replace(dt=0.001), MapOptions(renorm=20), device)
    t = compute_map("trust", p, MapOptions(trust_on="ftle", trust_tol=1e-9), device)
    d = np.abs(a.values - b.values)
    assert np.array_equal(t.values, d)
    assert np.array_equal(t.status, np.where(d <= 1e-9, TRUSTED, UNTRUSTED))
    assert mirror_refusal("trust", p, MapOptions(trust_on="ftle")) is None
    half = compute_map("trust", p, MapOptions(trust_on="ftle", trust_tol=1e-9), device, symmetry=True)
    assert half.mirrored and half.values.tobytes() == t.values.tobytes() and half.status.tobytes() == t.status.tobytes()


@pytest.mark.matrix  # (new kernel variants: the triple's spectrum and MEGNO)
@pytest.mark.parametrize("on", ["lyapunov", "megno"])
def test_more_links_spectrum_and_megno(device, on):
    p = RunParams(model="triple", res=4, t_max=3.0, dt=0.002, span1=2.0, span2=2.0)
    a = compute_map(on, p, MapOptions(), device)
    b = compute_map(on, p.replace(dt=0.001), MapOptions(renorm=20), device)
    t = compute_map("trust", p, MapOptions(trust_on=on, trust_tol=1e-9), device)
    d = distance(a.values, b.values)
    want = d <= 1e-9
    if on == "megno":
        want &= (a.values > 3.0) == (b.values > 3.0)
    assert np.array_equal(t.values, d)
    assert np.array_equal(t.status, np.where(want, TRUSTED, UNTRUSTED))


@pytest.mark.matrix  # (new kernel variants: float32 and dopri54 spectra and MEGNO)
@pytest.mark.parametrize("on", ["lyapunov", "megno"])
def test_float32_and_adaptive_spectrum_and_megno(device, on):
    p = RunParams(model="point", res=4, span1=0.5, span2=0.5, t_max=10, dt=0.02, precision="float32")
    a = compute_map(on, p, MapOptions(), device)
    b = compute_map(on, p.replace(precision="float64"), MapOptions(), device)
    t = compute_map("trust", p, MapOptions(trust_on=on, trust_ref="fp64", trust_tol=1e-4), device)
    d = distance(a.values, b.values)
    assert np.array_equal(t.values, d)
    want = (d <= 1e-4) & (((a.values > 3.0) == (b.values > 3.0)) if on == "megno" else True)
    assert np.array_equal(t.status, np.where(want, TRUSTED, UNTRUSTED))
    p = RunParams(model="rod", res=4, span1=2.9, span2=2.9, t_max=6.0, dt=0.5, integrator="dopri54", rtol=1e-8,
                  atol=1e-10)
    a = compute_map(on, p, MapOptions(), device)
    b = compute_map(on, p.replace(rtol=1e-9), MapOptions(), device)
    t = compute_map("trust", p, MapOptions(trust_on=on, trust_tol=1e-9), device)
    d = distance(a.values, b.values)
    assert np.array_equal(t.values, d)
    want = (d <= 1e-9) & (((a.values > 3.0) == (b.values > 3.0)) if on == "megno" else True)
    assert np.array_equal(t.status, np.where(want, TRUSTED, UNTRUSTED))


def test_mirrored_where_the_judged_map_is(device):
    p = RunParams(model="point", res=6, t_max=20, dt=0.02)
    for on in VALUE_TRUST:
        o = MapOptions(trust_on=on)
        full = compute_map("trust", p, o, device)
        half = compute_map("trust", p, o, device, symmetry=True)
        assert half.mirrored and half.values.tobytes() == full.values.tobytes()
        assert half.status.tobytes() == full.status.tobytes()
    why = mirror_refusal("trust", p, MapOptions(trust_on="ftle", ftle_method="twin", twin_offset="plus"))
    assert why is not None and "twin" in why
    assert mirror_refusal("trust", p, MapOptions(trust_on="flip", ftle_method="twin", twin_offset="plus")) is None


# ------------------------------------------------------------------------- what it says


def test_the_json_defines_the_comparison_and_the_legend_only_its_codes():
    p = RunParams(model="point", res=6, t_max=20, dt=0.02)
    for on, unit in (("ftle", "1/sqrt(l1/g)"), ("lyapunov", "1/sqrt(l1/g)"), ("megno", "")):
        o = MapOptions(trust_on=on)
        d = describe("trust", p, o)
        assert d["map_units"] == d["trust_tol_units"] == unit and d["compared_map"] == on
        assert d["run"]["dt"] == 0.02 and d["reference"]["dt"] == 0.01
        assert d["reference"]["renorm_steps"] == 2 * d["run"]["renorm_steps"] == 20
        codes = {c for c, _, _ in legend(p, MAP_KINDS["trust"].options_of(o))}
        assert codes == {TRUSTED, UNTRUSTED, int(Status.NONFINITE)}
        assert len(d["palette_bgr"]) == 3
    d = describe("trust", p, MapOptions(trust_on="megno", trust_ref="renorm", megno_threshold=4.0))
    assert d["compared_options"]["megno_threshold"] == 4.0 and d["reference"]["dt"] == d["run"]["dt"]
    assert "megno_threshold" in d["definition"] and d["run"]["renorm_steps"] == 10
    # the tile-store key: the judged map's options where read, none for the flip comparison
    key = MAP_KINDS["trust"].store_key(p, MapOptions(trust_on="megno", megno_threshold=4.0))["options"]
    assert key == {"trust_on": "megno", "trust_ref": "halfdt", "trust_tol": 1e-3, "renorm": 10, "megno_value": "mean",
                   "megno_threshold": 4.0}
    flip = MAP_KINDS["trust"].store_key(p, MapOptions(renorm=7, megno_threshold=4.0))["options"]
    assert flip == {"trust_on": "flip", "trust_ref": "halfdt", "trust_tol": 1e-3}


def test_the_legend_lists_exactly_the_codes_the_run_can_give():
    """A step limit only with adaptive steps (a fixed-step run has no step to fall below a
    minimum), low energy only where the flip comparison skips the starts below the flip
    energy; the JSON's palette is the legend's, for every comparison."""
    sl, le, nf = int(Status.STEP_LIMIT), int(Status.LOW_ENERGY), int(Status.NONFINITE)
    flip_codes = [TRUSTED, int(MapStatus.TRUSTED_NO_FLIP), le, UNTRUSTED, int(MapStatus.UNTRUSTED_ONE_FLIP), nf]
    fixed = RunParams(model="point", res=6, t_max=20, dt=0.02)
    for integrator in ("dopri54", "dop853"):
        adaptive = fixed.replace(integrator=integrator)
        for on in TRUST_ON:
            o = MapOptions(trust_on=on)
            own = MAP_KINDS["trust"].options_of(o)
            f, a = ([c for c, _, _ in legend(p, own)] for p in (fixed, adaptive))
            assert f == (flip_codes if on == "flip" else [TRUSTED, UNTRUSTED, nf]), on
            assert a == f + [sl], on
            for p in (fixed, adaptive):
                assert describe("trust", p, o)["palette_bgr"] == {lbl: list(c) for _, c, lbl in legend(p, own)}
    own = MAP_KINDS["trust"].options_of(MapOptions())
    assert le not in [c for c, _, _ in legend(fixed.replace(energy_skip=False), own)]
    # the step limit's swatch is its own colour, which the image draws it in
    color = dict((c, col) for c, col, _ in legend(fixed.replace(integrator="dopri54"), own))[sl]
    img = MAP_KINDS["trust"].image(np.zeros((1, 1)), np.full((1, 1), sl, np.int32), None, (0, 0, 0))
    assert tuple(img[0, 0]) == color and len(set(dict((c, col) for c, col, _ in TRUST_PALETTE).values())) == 7


def test_the_adaptive_flip_comparison_on_hand_made_runs():
    """Two adaptive runs compared at their ends: a non-finite run gives NONFINITE (it has no
    flip time), a step limit wins over it, low energy over both."""
    from dpwarp.map_jobs import adaptive_trust_status

    fl, nof, nf, sl, le = (int(Status.FLIPPED), int(Status.NO_FLIP), int(Status.NONFINITE), int(Status.STEP_LIMIT),
                           int(Status.LOW_ENERGY))
    sa = np.array([fl, fl, nof, fl, nf, nf, sl, le])
    sb = np.array([fl, fl, nof, nof, fl, sl, nf, le])
    ta = np.array([1.0, 1.0, np.nan, 2.0, np.nan, np.nan, np.nan, np.nan])
    tb = np.array([1.0 + 1e-4, 1.5, np.nan, np.nan, 3.0, np.nan, np.nan, np.nan])
    st, diff = adaptive_trust_status(1e-3, sa, ta, sb, tb)
    assert st.tolist() == [TRUSTED, UNTRUSTED, int(MapStatus.TRUSTED_NO_FLIP), int(MapStatus.UNTRUSTED_ONE_FLIP),
                           nf, sl, sl, le]
    assert diff[:2] == pytest.approx([1e-4, 0.5])


@pytest.mark.parametrize("argv, flag", [
    (["--trust-on", "flip", "--trust-ref", "renorm"], "--trust-ref"),
    (["--trust-on", "state", "--trust-ref", "renorm"], "--trust-ref"),
    (["--trust-on", "ftle", "--trust-ref", "fp64"], "--trust-ref"),  # (float64 already)
    (["--trust-on", "ftle", "--trust-ref", "renorm", "--renorm", "1800"], "--trust-ref"),  # 2 × 18 time units
    (["--trust-on", "lyapunov", "--renorm", "4000"], "--renorm"),
    (["--trust-on", "megno", "--trust-tol", "0"], "--trust-tol"),
    (["--trust-on", "ftle", "--ftle-method", "twin", "--delta0", "1e-20"], "--delta0"),
    (["--trust-on", "spectrum"], "--trust-on"),
])
def test_bad_option_combinations_are_one_line_and_exit_2(tmp_path, capsys, argv, flag):
    with pytest.raises(SystemExit) as e:  # (argparse's own errors exit from inside the parser)
        sys.exit(flipmap_entry(["--res", "8", "--quiet", "--device", "cpu", "--system", "point", "--map", "trust",
                                *argv, "--out", str(tmp_path / "bad")]))
    err = capsys.readouterr().err
    assert e.value.code == 2 and flag in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())
