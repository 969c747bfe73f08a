"""The explorer's non-tile routes and the parameters a page may set: the colour scale fitted to a
view (/api/fit), a lo without a hi, the bands rendering, start velocities, an adaptive solver's
tolerances, a system of three links (plane, fixed angles) and the kinds' options, each reaching
the copied ``dpwarp flipmap`` command as flipmap reads it.  (The page: test_explore_ui_browser.py.)"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

pytest.importorskip("aiohttp")

from dpwarp.explore import compute  # noqa: E402
from dpwarp.explore.server import Explorer, ServerThread  # noqa: E402
from dpwarp.explore.view import Limits, fit_view, parse_layer, pixel_center  # noqa: E402
from dpwarp.kernels.solvers import SOLVERS  # noqa: E402
from dpwarp.kernels.status import Status  # noqa: E402
from dpwarp.render import flip_bands_image  # noqa: E402
from dpwarp.systems import SYSTEMS  # noqa: E402

FAST = "t_max=2&dt=0.01"
TILE = 16


@pytest.fixture(scope="module")
def server():
    st = ServerThread(Explorer(Limits(tile_px=TILE, max_res=64, max_queue=8), device="cpu"))
    yield st
    st.stop()


def get(server, path):
    try:
        with urllib.request.urlopen(server.url + path, timeout=120) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def test_config_lists_systems_solvers_renderings_and_option_specs(server):
    cfg = json.loads(get(server, "api/config")[1])
    assert list(cfg["systems"]) == list(SYSTEMS) and cfg["systems"]["triple"]["n"] == 3
    assert list(cfg["integrators"]) == list(SOLVERS)
    assert {k for k, v in cfg["integrators"].items() if v["adaptive"]} == {k for k, s in SOLVERS.items() if s.adaptive}
    assert cfg["renders"]["flip"] == ["log", "bands"] and cfg["renders"]["trust"] == ["log"]
    assert cfg["options"]["trust_ref"]["choices"] == ["halfdt", "fp64", "renorm"] and cfg["options"]["renorm"]["number"] == "int"
    for key in ("omega1", "omega2", "plane", "fixed", "rtol", "atol", "render", "trust_tol", "ftle_method"):
        assert key in cfg["layer_keys"]


def test_the_trust_maps_options_follow_trust_on(server):
    """The catalogue says which options a trust map reads for each trust_on (the comparison's,
    then the judged map's own); the server refuses one it does not read, in one line naming
    it, and the view's command holds only those it reads."""
    from dpwarp.kinds.trust import TRUST_ON

    by = json.loads(get(server, "api/config")[1])["maps"]["trust"]["fields_by"]
    comparison = ["trust_on", "trust_ref", "trust_tol"]
    assert by["option"] == "trust_on" and list(by["fields"]) == list(TRUST_ON)
    assert by["fields"] == {"flip": comparison, "state": comparison,
                            "ftle": comparison + ["renorm", "ftle_method", "delta0", "twin_offset"],
                            "lyapunov": comparison + ["renorm", "spectrum_norm", "transient"],
                            "megno": comparison + ["renorm", "megno_value", "megno_threshold"]}
    assert json.loads(get(server, "api/config")[1])["maps"]["ftle"]["fields_by"] is None
    # the references each comparison can have (the page offers those; the server refuses the others)
    cb = json.loads(get(server, "api/config")[1])["maps"]["trust"]["choices_by"]
    assert (cb["option"], cb["field"]) == ("trust_on", "trust_ref")
    assert cb["choices"] == {on: ["halfdt", "fp64"] + (["renorm"] if on not in ("flip", "state") else [])
                             for on in TRUST_ON}
    assert json.loads(get(server, "api/config")[1])["maps"]["ftle"]["choices_by"] is None
    status, body = get(server, f"tile/1/0/0.png?{FAST}&map=trust&trust_on=flip&trust_ref=renorm&res=8")
    assert status == 400 and json.loads(body)["error"].startswith("trust_ref")
    for query, key in (("map=trust&renorm=10", "renorm"), ("map=trust&trust_on=state&delta0=1e-9", "delta0"),
                       ("map=trust&trust_on=lyapunov&ftle_method=twin", "ftle_method"),
                       ("map=trust&trust_on=ftle&megno_threshold=3", "megno_threshold")):
        status, body = get(server, f"api/scale?{FAST}&{query}")
        msg = json.loads(body)["error"]
        assert status == 400 and msg.startswith(key + ": the trust map reads it only with trust_on=") and \
            "\n" not in msg, msg
    # what another kind reads passes (the page sends the twin's delta0 and tol whatever the map)
    assert get(server, f"api/command?{FAST}&map=trust&tol=0.05&z=2&c1=0.5&c2=0.5&s1=0.1&s2=0.1")[0] == 200
    assert get(server, f"api/command?{FAST}&trust_on=state&renorm=5&z=2&c1=0.5&c2=0.5&s1=0.1&s2=0.1")[0] == 200
    argv = json.loads(get(server, f"api/command?{FAST}&map=trust&trust_on=lyapunov&renorm=5&z=2&c1=0.5&c2=0.5"
                                  "&s1=0.1&s2=0.1")[1])["argv"]
    flags = {w.split("=")[0] for w in argv}
    assert {"--trust-on", "--trust-ref", "--trust-tol", "--renorm"} <= flags
    assert not flags & {"--ftle-method", "--delta0", "--twin-offset", "--megno-value", "--megno-threshold"}


def test_the_trust_legend_keys_the_step_limit_of_an_adaptive_run():
    """The page's legend of a trust map lists the step limit only where the solver is
    adaptive (the explorer's legend is the figures' and the JSON's)."""
    from dpwarp.kinds import MAP_KINDS

    for integrator, keyed in (("rk4", False), ("dopri54", True)):
        layer = parse_layer({"map": "trust", "integrator": integrator, "t_max": "2"}, Limits())
        lg = compute.legend("trust", layer.params, layer.options, MAP_KINDS["trust"].fit_range(None, None, None, ""))
        labels = [c["label"] for c in lg["categories"]]
        assert any(lbl.startswith("step limit") for lbl in labels) == keyed and len(labels) == 6 + keyed


def test_fit_spans_the_percentiles_of_the_views_computed_pixels(server):
    z = 2
    # nothing computed yet at this zoom for this parameter set: said, not guessed
    status, body = get(server, f"api/fit?{FAST}&m2=0.9&z={z}&c1=-1.5&c2=2.6&s1=0.3&s2=0.4")
    assert status == 400 and json.loads(body)["error"].startswith("lo: ") and "no flip time value" in body.decode()
    for x, y in ((0, 0), (1, 0)):
        assert get(server, f"tile/{z}/{x}/{y}.png?{FAST}&m2=0.9&res={TILE}")[0] == 200
    status, body = get(server, f"api/fit?{FAST}&m2=0.9&z={z}&c1=-1.5&c2=2.6&s1=0.3&s2=0.4")
    fit = json.loads(body)
    assert status == 200, fit
    # the same pixels picked here: centres inside θ1 ∈ [−1.8, −1.2], θ2 ∈ [2.2, 3.0]
    layer = parse_layer({"t_max": "2", "m2": "0.9"}, Limits(tile_px=TILE))
    vals = []
    for x, y in ((0, 0), (1, 0)):
        d = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, TILE))
        p = layer.tile_params(z, x, y, TILE)
        for r in range(TILE):
            for c in range(TILE):
                t1, t2 = pixel_center(p, r, c)
                if -1.8 <= t1 <= -1.2 and 2.2 <= t2 <= 3.0:
                    vals.append(d.values[r, c])
    vals = np.array(vals)
    finite = vals[np.isfinite(vals)]
    assert fit["pixels"] == finite.size > 10 and fit["tiles"] == {"full": 2, "coarse": 0, "missing": 0}
    lo, hi = np.percentile(finite, [0.5, 99.5])
    assert (fit["lo"], fit["hi"]) == (max(lo, hi * 1e-6), hi) and fit["log"] is True
    # the fitted scale is one the tiles and flipmap --scale take
    assert get(server, f"tile/{z}/0/0.png?{FAST}&m2=0.9&res={TILE}&lo={fit['lo']!r}&hi={fit['hi']!r}")[0] == 200


def test_fit_view_of_one_value_and_of_a_linear_kind():
    flat = parse_layer({"map": "ftle"}, Limits())
    sc, info = fit_view(flat, np.full((4, 4), 0.25))
    assert sc.lo < 0.25 < sc.hi and not sc.log and info["pixels"] == 16
    sc, _ = fit_view(flat, np.linspace(-1.0, 3.0, 2001))
    assert (sc.lo, sc.hi) == pytest.approx((-0.98, 2.98))
    with pytest.raises(Exception, match="no lambda value"):
        fit_view(flat, np.full(4, np.nan))


@pytest.mark.parametrize("path, key, words", [
    (f"api/scale?{FAST}&lo=0.5", "hi", "both lo and hi"),
    (f"api/scale?{FAST}&hi=2", "lo", "both lo and hi"),
    (f"api/scale?{FAST}&render=bands&lo=0.5&hi=2", "lo", "band colours"),
    (f"api/scale?{FAST}&map=ftle&render=bands", "render", "drawn log"),
    (f"api/fit?{FAST}&map=trust&z=0&c1=0&c2=0&s1=1&s2=1", "lo", "categories"),
    (f"api/scale?{FAST}&model=triple&plane=1,1", "plane", "two different angles"),
    (f"api/scale?{FAST}&model=triple&fixed=4", "fixed", "inside"),
    (f"api/scale?{FAST}&model=triple&fixed=0.1,0.2", "fixed", "give 1"),
    (f"api/scale?{FAST}&model=rod&plane=1,3", "plane", ""),
    (f"api/scale?{FAST}&fixed=a", "fixed", "numbers"),
    (f"api/scale?{FAST}&omega1=x", "omega1", "number"),
    (f"api/scale?{FAST}&integrator=dop853&rtol=1e-30", "rtol", "unreachable"),
    (f"api/scale?{FAST}&map=trust&trust_ref=fp64", "trust_ref", "float32"),
    (f"api/scale?{FAST}&map=ftle&renorm=0", "renorm", "between 1 and"),
])
def test_refusals_name_their_key(server, path, key, words):
    status, body = get(server, path)
    assert status == 400, body
    msg = json.loads(body)["error"]
    assert msg.startswith(key + ": ") and words in msg and "Traceback" not in msg and "\n" not in msg


def test_a_triple_pendulums_click_is_its_chain_of_three_arms(server):
    """A clicked start of a triple pendulum on the plane (θ1, θ3), θ2 fixed: six-component states
    from its generated equations, against SciPy's DOP853 on the independent LagrangesMethod
    equations (rk4 at dt 0.01 over 2 time units: 1e-6)."""
    from physics_reference import lagranges_rhs
    from scipy.integrate import solve_ivp

    status, body = get(server, f"api/trajectory?{FAST}&model=triple&plane=1,3&fixed=0.3&theta1=1.2&theta2=-0.7")
    assert status == 200, body
    d = json.loads(body)
    assert len(d["lengths"]) == 3 and d["axes"] == [0, 2] and len(d["a"][0]) == 6
    start = np.array([1.2, 0.3, -0.7, 0.0, 0.0, 0.0])
    assert np.array_equal(d["a"][0], start)
    assert d["b"][0][0] == pytest.approx(1.2 + d["delta0"]) and d["b"][0][1:] == d["a"][0][1:]
    params = parse_layer({"model": "triple", "plane": "1,3", "fixed": "0.3", "t_max": "2", "dt": "0.01"},
                         Limits(tile_px=TILE)).params
    ref = solve_ivp(lagranges_rhs(3, params.system_values()), (0.0, d["t"][-1]), start, method="DOP853",
                    rtol=1e-11, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(d["a"][-1], ref, rtol=0, atol=1e-6)
    assert max(d["energy_error"][0]) < 1e-6


@pytest.mark.parametrize("model, fixed, integrator", [
    ("triple", "0.3", "dopri54"),
    pytest.param("triple", "0.3", "dop853", marks=pytest.mark.slow),
    pytest.param("chain-4", "2.0,1.5", "dop853", marks=pytest.mark.slow),
    pytest.param("chain-5", "2.0,1.5,-1.0", "dopri54", marks=pytest.mark.slow),
])
def test_an_adaptive_click_of_more_links_follows_scipy_and_flips_at_the_maps_value(server, model, fixed, integrator):
    """A clicked start of a system of n ≥ 3 links with an adaptive pair at rtol 1e-10 (atol
    1e-12), on the plane (θ1, θ3): every sample of its states against SciPy's DOP853 (rtol =
    atol = 1e-12) on the independent LagrangesMethod equations within 1e-8 (measured for the
    triple with dopri54 over its 4 time units, restarted at each of its 400 samples: 3e-11, the
    tolerance times the steps times the chaos' growth), its flip time the map's value of the
    pixel whose centre it is (the same kernels at the same start: equal), and SciPy's event
    location within 1e-8 (measured 8e-11); the horizon of its twin (δ0 = 1e-4, tol 1e-3) where the
    sampled twins' separation first passes the tolerance."""
    from physics_reference import lagranges_rhs, scipy_flip_time

    query = {"model": model, "plane": "1,3", "fixed": fixed, "t_max": "4", "dt": "0.01", "integrator": integrator,
             "rtol": "1e-10", "delta0": "1e-4", "tol": "1e-3"}
    q = "&".join(f"{k}={v}" for k, v in query.items())
    z, x, y = 1, 1, 0
    layer = parse_layer(query, Limits(tile_px=TILE))
    # the variant's kernels built here first: a new one compiles for minutes on a busy CPU, past a request's timeout
    for kind in ("flip", "horizon"):
        compute.ensure_compiled(kind, layer.params, layer.options, "cpu")
    compute.trajectory(layer.params, layer.options, 1.0, 1.0, layer.params.h, 1, "cpu")
    assert get(server, f"tile/{z}/{x}/{y}.png?{q}&res={TILE}")[0] == 200
    d = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, TILE))
    assert d is not None and d.done
    flipped = np.where(d.status == int(Status.FLIPPED), d.values, np.inf)
    r, c = np.unravel_index(np.argmin(flipped), flipped.shape)
    assert np.isfinite(flipped[r, c]), "the tile has a start that flips by t_max"
    t1, t2 = (float(v) for v in pixel_center(layer.tile_params(z, x, y, TILE), r, c))
    status, body = get(server, f"api/trajectory?{q}&theta1={t1!r}&theta2={t2!r}")
    assert status == 200, body
    tr = json.loads(body)
    params = layer.params
    n = params.system.n
    assert len(tr["a"][0]) == 2 * n and tr["axes"] == [0, 2] and len(tr["t"]) > 100
    assert tr["a"][0][0] == t1 and tr["a"][0][2] == t2
    assert tr["flip_time"][0] == d.values[r, c]
    f = lagranges_rhs(n, params.system_values())
    from scipy.integrate import solve_ivp

    ref = solve_ivp(f, (0.0, tr["t"][-1]), np.array(tr["a"][0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=tr["t"]).y.T
    np.testing.assert_allclose(np.array(tr["a"]), ref, rtol=0, atol=1e-8)
    assert tr["flip_time"][0] == pytest.approx(scipy_flip_time(f, np.array(tr["a"][0]), n, params.t_max), abs=1e-8)
    assert max(tr["energy_error"][0]) < 1e-8
    # the horizon (the twin's own adaptive run, the twin state's step clock) where the sampled twins part
    t, sep = np.array(tr["t"]), np.array(tr["separation"])
    if tr["horizon"] is None:  # (the chains' starts here: their twins stay within 6e-4)
        assert model != "triple" and sep.max() <= tr["tol"]
    else:
        assert 0 < tr["horizon"] < params.t_max
        assert (sep[t < tr["horizon"]] <= tr["tol"]).all() and sep[t > tr["horizon"]][0] > tr["tol"]


def test_bands_tiles_and_legend_are_flipmaps_bands(server):
    lg = json.loads(get(server, f"api/scale?{FAST}&render=bands")[1])
    assert lg["scale"] == "categorical" and [c["label"] for c in lg["categories"]] == [
        "flip in (0, 2] sqrt(l1/g)", "no flip by t_max"]  # only the band a flip by t_max = 2 can reach
    status, png = get(server, f"tile/1/1/0.png?{FAST}&render=bands&res={TILE}")
    assert status == 200
    layer = parse_layer({"t_max": "2"}, Limits(tile_px=TILE))
    d = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), 1, 1, 0, TILE))
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(img, flip_bands_image(d.values))


def _argv(server, query):
    from dpwarp.cli.common import params_from_args
    from dpwarp.cli.flipmap import build_parser
    from dpwarp.cli.map_args import options_from_args

    status, body = get(server, f"api/command?{query}&z=2&c1=0.5&c2=0.5&s1=0.1&s2=0.1")
    assert status == 200, body
    argv = json.loads(body)["argv"]
    a = build_parser().parse_args(argv[2:])
    return argv, a, params_from_args(a), options_from_args(a)


def test_the_copied_command_carries_every_parameter_the_page_sets(server):
    argv, a, p, _ = _argv(server, f"{FAST}&omega1=0.25&omega2=-0.5&integrator=dopri54&rtol=1e-7")
    assert (p.omega1, p.omega2, p.integrator, p.rtol, p.atol) == (0.25, -0.5, "dopri54", 1e-7, 1e-7 / 100)
    assert any(w.startswith("--scale=") for w in argv)
    argv, a, p, _ = _argv(server, f"{FAST}&render=bands")
    assert a.render == "bands" and a.scale is None and a.colormap is None
    argv, a, p, _ = _argv(server, f"{FAST}&model=triple&plane=1,3&fixed=0.5&m2=2")
    assert (p.model, p.plane, p.fixed, p.masses) == ("triple", (1, 3), (0.5,), (1.0, 2.0, 1.0))
    layer = parse_layer({"t_max": "2", "model": "triple", "plane": "1,3", "fixed": "0.5", "m2": "2"}, Limits())
    assert layer.params.replace(center1=p.center1, center2=p.center2, span1=p.span1, span2=p.span2, res=p.res) == p
    argv, a, p, o = _argv(server, f"{FAST}&map=ftle&ftle_method=twin&delta0=1e-7&renorm=5&twin_offset=plus")
    assert (o.ftle_method, o.delta0, o.renorm, o.twin_offset) == ("twin", 1e-7, 5, "plus")
    argv, a, p, o = _argv(server, f"{FAST}&map=trust&trust_on=state&trust_tol=0.01")
    assert (o.trust_on, o.trust_tol) == ("state", 0.01) and not any(w.startswith("--scale") for w in argv)
    argv, a, p, o = _argv(server, f"{FAST}&map=trust&trust_on=megno&trust_ref=renorm&renorm=5&megno_threshold=4")
    assert (o.trust_on, o.trust_ref, o.renorm, o.megno_threshold) == ("megno", "renorm", 5, 4.0)
