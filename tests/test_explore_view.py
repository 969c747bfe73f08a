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

from dpwarp.explore.server import Explorer, ServerThread  # noqa: E402
from dpwarp.explore.view import Limits, fit_view, parse_layer, pixel_center  # noqa: E402
from dpwarp.kernels.solvers import SOLVERS  # noqa: E402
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
    (f"api/trajectory?{FAST}&model=triple&integrator=dop853&theta1=1&theta2=1", "integrator", "constant-step"),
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
