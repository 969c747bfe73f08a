"""The explorer's page in headless Chromium, beyond loading and zooming (test_explore_browser.py):
the axes and the scale bar against the view's window after a zoom (one wheel notch, one level),
the readout's digits, the colour scale fitted to the view (and carried by the copied command), a
lo without a hi, nice legend ticks, the pendulum panel (time axis, flip labels apart, dragged and
resized), the solver, velocity, rendering and map-option controls reaching the server, the error
that says which parameters the map still shows, and a system of three links with its fixed angle.

Kept to seconds of CPU: 64-pixel tiles, t_max = 2 or 4 √(l/g), small viewports, kernel variants
the suite builds anyway."""

from __future__ import annotations

import math
import urllib.parse

import numpy as np
import pytest

pytest.importorskip("aiohttp")

from browser_support import tiles_settled  # noqa: E402

from dpwarp.explore.server import Explorer, ServerThread  # noqa: E402
from dpwarp.explore.view import WORLD_HALF, Limits, parse_layer  # noqa: E402
from dpwarp.kernels.solvers import SOLVERS  # noqa: E402

TILE = 64
START = "?map=flip&t_max=2&c=2.1,0.8&z=3"

_SETTLED = tiles_settled(TILE)


@pytest.fixture
def st():
    # (named before browser_page in each test, so the browser closes first and drops its requests)
    s = ServerThread(Explorer(Limits(tile_px=TILE), device="cpu"))
    yield s
    s.stop()


def _open(page, st, query=START, size=(900, 600)):
    page.set_viewport_size({"width": size[0], "height": size[1]})
    page.goto(st.url + query)
    page.wait_for_function(_SETTLED, timeout=180_000)


def _clean(page, refused: int = 0) -> None:
    """The page logged no error but the ``refused`` 400s it asked for (Chromium logs each response
    of status 400 as a console error)."""
    bad = [e for e in page.console_errors if "status of 400" not in e]
    assert bad == [] and len(page.console_errors) == refused, page.console_errors


def _nice(step: float) -> bool:
    m = step / 10 ** math.floor(math.log10(step) + 1e-9)
    return any(abs(m - k) < 1e-6 for k in (1, 2, 5))


def _check_axes(page):
    """Every tick of both axes sits where the view's window puts its value, on a nice step."""
    ax = page.evaluate("dpExplore.axes()")
    v = page.evaluate("""() => { const m = dpExplore.map, b = m.getBounds(), s = m.getSize();
      return {w: b.getWest(), e: b.getEast(), s: b.getSouth(), n: b.getNorth(), x: s.x, y: s.y}; }""")
    assert len(ax["x"]) >= 2 and len(ax["y"]) >= 2, ax
    for key, lo, hi, px, flip in (("x", v["w"], v["e"], v["x"], False), ("y", v["s"], v["n"], v["y"], True)):
        step = ax["stepX" if key == "x" else "stepY"]
        assert _nice(step), step
        prev = None
        for t in ax[key]:
            # the label reads back as the value, to the step's digits; the value is a multiple of the step
            assert abs(float(t["label"]) - t["value"]) <= step * 1e-6, t
            assert abs(t["value"] / step - round(t["value"] / step)) < 1e-6, (t, step)
            frac = (t["value"] - lo) / (hi - lo)
            want = (1 - frac) * px if flip else frac * px
            assert abs(t["px"] - want) < 1.0, (key, t, want)
            if prev is not None:
                assert t["value"] - prev == pytest.approx(step, rel=1e-6)
            prev = t["value"]
        # ticks every step across the window (a corner kept for the axis names)
        assert ax[key][0]["value"] - lo < step + (80 if key == "x" else 34) * (hi - lo) / px
    # the scale bar: a nice length, drawn at the view's scale
    rad = float(page.get_attribute("#scalebar", "data-rad"))
    width = page.evaluate("document.getElementById('scalebar-bar').getBoundingClientRect().width")
    assert _nice(rad) and abs(width - rad / ((v["e"] - v["w"]) / v["x"])) < 1.5
    assert page.inner_text("#scalebar-text").endswith(" rad")
    return ax, v


def test_axes_follow_a_wheel_zoom_and_the_readout_digits_match_it(st, browser_page):
    page = browser_page
    _open(page, st, size=(640, 420))
    z0 = page.evaluate("dpExplore.map.getZoom()")
    _check_axes(page)
    # the progress line and a long message keep clear of the zoom control
    rects = page.evaluate("""() => {
      const r = (id) => { const b = document.querySelector(id).getBoundingClientRect();
        return [b.left, b.top, b.right, b.bottom]; };
      document.getElementById('progress').hidden = false;
      document.getElementById('message').textContent = 'a long message '.repeat(80);
      const out = [r('.leaflet-control-zoom-in'), r('.leaflet-control-zoom-out'), r('#progress'), r('#message')];
      document.getElementById('message').textContent = '';
      return out; }""")
    for ctl in rects[:2]:
        for strip in rects[2:]:
            assert ctl[2] <= strip[0] or strip[2] <= ctl[0] or ctl[3] <= strip[1] or strip[3] <= ctl[1], (ctl, strip)
    box = page.locator("#map").bounding_box()
    at = (box["x"] + 200, box["y"] + 200)
    page.mouse.move(*at)
    page.wait_for_function("document.getElementById('r-val').textContent !== '–'", timeout=60_000)
    before = page.inner_text("#r-t1")
    # one wheel notch (100 px in Chromium): one zoom level, about the cursor
    page.mouse.wheel(0, -100)
    page.wait_for_function(f"dpExplore.map.getZoom() === {z0 + 1}", timeout=30_000)
    page.wait_for_timeout(800)
    assert page.evaluate("dpExplore.map.getZoom()") == z0 + 1
    page.wait_for_function(_SETTLED, timeout=180_000)
    ax, v = _check_axes(page)
    # the readout followed the zoom without a mouse move: the digits of the new pixel, the point under the cursor
    pitch = 2 * WORLD_HALF / (TILE * 2 ** (z0 + 1))
    digits = max(0, math.ceil(-math.log10(pitch) - 1e-9))
    t1 = page.inner_text("#r-t1")
    assert len(t1.split(".")[1]) == digits and len(before.split(".")[1]) == max(0, math.ceil(-math.log10(2 * pitch)))
    cursor = page.evaluate(f"dpExplore.map.containerPointToLatLng([{at[0] - box['x']}, {at[1] - box['y']}]).lng")
    assert float(t1) == pytest.approx(cursor, abs=0.5 * 10 ** -digits)
    # and its value is the full pass's, asked again once it landed (no mouse move)
    page.wait_for_function("!/coarse|not computed/.test(document.getElementById('r-val').textContent)", timeout=60_000)
    # a deep zoom: tick labels with the digits of a window of 1e-8 rad, still at their values
    page.goto(st.url + "?map=flip&t_max=2&c=2.0000000123,0.7000000456&z=28")
    page.wait_for_function("dpExplore.axes().x.length >= 2 && dpExplore.map.getZoom() === 28", timeout=60_000)
    ax, v = _check_axes(page)
    assert ax["stepX"] < 1e-7 and len({t["label"] for t in ax["x"]}) == len(ax["x"])
    _clean(page)


def _visible_values(st, layer, z, v):
    """The full-resolution values the server holds for the view's window (pixel centres inside it)."""
    from dpwarp.explore.view import pixel_center

    vals = []
    n = 1 << z
    for x in range(n):
        for y in range(n):
            d = st.explorer.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, TILE))
            if d is None:
                continue
            p = layer.tile_params(z, x, y, TILE)
            for r in range(TILE):
                for c in range(TILE):
                    t1, t2 = pixel_center(p, r, c)
                    if v["w"] <= t1 <= v["e"] and v["s"] <= t2 <= v["n"]:
                        vals.append(d.values[r, c])
    return np.array(vals)


def test_fit_to_view_sets_the_scale_to_the_visible_values_and_the_command_carries_it(st, browser_page):
    page = browser_page
    _open(page, st, "?map=flip&t_max=2&c=-1.5,2.6&z=5", size=(640, 420))
    plane = page.evaluate("dpExplore.legend()")
    assert plane["fitted"] is True
    page.click("#fit")
    page.wait_for_function("dpExplore.legend() && dpExplore.legend().fitted === false", timeout=60_000)
    page.wait_for_function(_SETTLED, timeout=180_000)
    lg = page.evaluate("dpExplore.legend()")
    assert (lg["lo"], lg["hi"]) != (plane["lo"], plane["hi"])
    assert float(page.input_value("input[name=lo]")) == lg["lo"] and float(page.input_value("input[name=hi]")) == lg["hi"]
    assert "fitted to the view" in page.inner_text("#legend")
    v = page.evaluate("""() => { const b = dpExplore.map.getBounds();
      return {w: b.getWest(), e: b.getEast(), s: b.getSouth(), n: b.getNorth()}; }""")
    z = page.evaluate("dpExplore.map.getZoom()")
    layer = parse_layer({"map": "flip", "t_max": "2"}, Limits(tile_px=TILE))
    vals = _visible_values(st, layer, z, v)
    vals = vals[np.isfinite(vals)]
    assert vals.size > 1000
    # the scale spans the view's values: inside their range, and nearly all of them inside it
    assert vals.min() <= lg["lo"] < lg["hi"] <= vals.max()
    inside = ((vals >= lg["lo"]) & (vals <= lg["hi"])).mean()
    assert 0.97 <= inside <= 0.995, inside
    assert lg["lo"] == pytest.approx(np.percentile(vals, 0.5), rel=1e-9)
    assert lg["hi"] == pytest.approx(np.percentile(vals, 99.5), rel=1e-9)
    # the copied command carries it
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.startsWith('dpwarp flipmap ')", timeout=60_000)
    opts = dict(w[2:].split("=", 1) for w in page.input_value("#cmd").split()[2:])
    assert tuple(float(s) for s in opts["scale"].split(",")) == (lg["lo"], lg["hi"])
    # a lo without a hi is said, with what the map still shows
    page.fill("input[name=hi]", "")
    page.press("input[name=hi]", "Enter")
    page.wait_for_function("document.getElementById('message').textContent.includes('both lo and hi')", timeout=30_000)
    msg = page.inner_text("#message")
    assert msg.startswith("hi: ") and "still shows" in msg and f"hi {lg['hi']!r}" in msg.replace("'", "")
    assert "bad" in page.get_attribute("input[name=hi]", "class")
    assert page.evaluate("dpExplore.legend()")["hi"] == lg["hi"]  # the tiles still drawn on the fitted scale
    _clean(page, 1)


def test_legend_ticks_fall_on_nice_numbers(st, browser_page):
    page = browser_page
    _open(page, st, "?map=ftle&t_max=4&c=0,0&z=0", size=(700, 500))
    lg = page.evaluate("dpExplore.legend()")
    vals = [float(x) for x in page.eval_on_selector_all("#legend-ticks span", "els => els.map(e => e.dataset.value)")]
    assert len(vals) >= 3
    steps = np.diff(vals)
    assert np.allclose(steps, steps[0], rtol=1e-6) and _nice(steps[0]), vals
    assert all(abs(x / steps[0] - round(x / steps[0])) < 1e-6 for x in vals)
    assert lg["lo"] <= vals[0] and vals[-1] <= lg["hi"]
    _clean(page)


def test_pendulum_panel_has_a_time_axis_moves_and_resizes(st, browser_page):
    page = browser_page
    _open(page, st, "?map=flip&t_max=4&c=-1.5,2.4&z=4", size=(720, 480))
    # a start in a flipping lobe: the start and its twin flip at nearly the same time
    layer = parse_layer({"map": "flip", "t_max": "4"}, Limits(tile_px=TILE))
    box = page.locator("#map").bounding_box()
    target = None
    for fx in np.linspace(0.2, 0.8, 13):
        for fy in np.linspace(0.2, 0.8, 13):
            ll = page.evaluate(f"dpExplore.map.containerPointToLatLng([{box['width'] * fx}, {box['height'] * fy}])")
            z = page.evaluate("dpExplore.map.getZoom()")
            from dpwarp.explore.view import locate

            x, y, r, c = locate(z, TILE, ll["lng"], ll["lat"])
            d = st.explorer.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, TILE))
            if d is not None and np.isfinite(d.values[r, c]) and 0.5 < d.values[r, c] < 3.5:
                target = (box["x"] + box["width"] * fx, box["y"] + box["height"] * fy)
                break
        if target:
            break
    assert target is not None
    page.mouse.click(*target)
    page.wait_for_selector("#pendulum:not([hidden])", timeout=180_000)
    page.wait_for_timeout(300)
    pb = page.locator("#pendulum").bounding_box()
    assert pb["width"] * pb["height"] < box["width"] * box["height"] / 4  # a quarter of the map at most
    d = page.evaluate("dpExplore.pendulum()")
    ticks = page.evaluate("dpExplore.plotTicks('plot-sep')")
    assert _nice(ticks["tstep"]) and ticks["t"][0] == 0 and len(ticks["t"]) >= 3
    assert ticks["t"][-1] <= d["t"][-1] + 1e-9 and d["t"][-1] - ticks["t"][-1] < ticks["tstep"]
    assert len(page.evaluate("dpExplore.plotTicks('plot-angles')")["y"]) >= 2
    # both flips marked, their labels apart
    labels = page.evaluate("dpExplore.plotLabels('plot-angles')")
    assert [lb["label"].split()[0] for lb in labels] == ["start", "twin"], labels
    a, b = labels
    assert a["row"] != b["row"] or a["x1"] + 2 < b["x0"] or b["x1"] + 2 < a["x0"], labels
    # dragged by its header
    head = page.locator("#pend-head").bounding_box()
    page.mouse.move(head["x"] + 20, head["y"] + head["height"] / 2)
    page.mouse.down()
    page.mouse.move(head["x"] - 130, head["y"] + head["height"] / 2 + 100, steps=6)
    page.mouse.up()
    moved = page.locator("#pendulum").bounding_box()
    assert moved["x"] == pytest.approx(pb["x"] - 150, abs=1.5) and moved["y"] == pytest.approx(pb["y"] + 100, abs=1.5)
    # resized by its corner: the plots follow
    grip = page.locator("#pend-grip").bounding_box()
    page.mouse.move(grip["x"] + 7, grip["y"] + 7)
    page.mouse.down()
    page.mouse.move(grip["x"] + 87, grip["y"] + 47, steps=6)
    page.mouse.up()
    big = page.locator("#pendulum").bounding_box()
    assert big["width"] == pytest.approx(moved["width"] + 80, abs=1.5)
    assert big["height"] == pytest.approx(moved["height"] + 40, abs=1.5)
    cw = page.evaluate("document.getElementById('plot-sep').getBoundingClientRect().width")
    assert cw == pytest.approx(big["width"] - 10, abs=2)
    _clean(page)


def _requests(page, path):
    seen = []
    page.on("request", lambda r: seen.append(urllib.parse.urlparse(r.url)) if path in r.url else None)
    return seen


def test_controls_reach_the_server_and_an_error_says_what_is_still_shown(st, browser_page):
    page = browser_page
    tiles = _requests(page, "/tile/")
    _open(page, st, "?map=flip&t_max=4&c=0,0&z=0", size=(900, 700))
    # every solver of the registry is offered; an adaptive one shows its tolerances and reaches the tiles
    offered = page.eval_on_selector_all("select[name=integrator] option", "els => els.map(e => e.value)")
    assert offered == list(SOLVERS)
    assert page.is_hidden("input[name=rtol]")
    page.select_option("select[name=integrator]", "dopri54")
    assert page.is_visible("input[name=rtol]") and page.is_visible("input[name=atol]")
    page.fill("input[name=rtol]", "1e-7")
    page.press("input[name=rtol]", "Enter")
    page.wait_for_function("(dpExplore.shown() || '').includes('rtol=1e-7')", timeout=60_000)
    page.wait_for_function(_SETTLED, timeout=240_000)
    q = [dict(urllib.parse.parse_qsl(u.query)) for u in tiles]
    assert any(t.get("integrator") == "dopri54" and t.get("rtol") == "1e-7" for t in q)
    # the tiles were computed with it: the server's cache holds them under its key
    layer = parse_layer({"map": "flip", "t_max": "4", "integrator": "dopri54", "rtol": "1e-7"}, Limits(tile_px=TILE))
    page_layer = parse_layer(dict(urllib.parse.parse_qsl(page.evaluate("dpExplore.shown()"))), Limits(tile_px=TILE))
    assert page_layer.compute_key() == layer.compute_key(), (page_layer, layer)
    shown = page.evaluate("Object.values(dpExplore.layer()._tiles).map((t) => [t.coords.z, t.coords.x, t.coords.y])")
    assert shown and all(st.explorer.scheduler.cache.get(("tile", layer.compute_key(), *c, TILE)) is not None
                         for c in shown), shown
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.includes('--integrator=dopri54')", timeout=60_000)
    assert "--rtol=1e-07" in page.input_value("#cmd")
    page.select_option("select[name=integrator]", "rk4")
    page.wait_for_function("(dpExplore.shown() || '').includes('integrator=rk4')", timeout=60_000)

    # start velocities
    page.fill("input[name=omega1]", "0.25")
    page.press("input[name=omega1]", "Enter")
    page.wait_for_function("(dpExplore.shown() || '').includes('omega1=0.25')", timeout=60_000)
    page.wait_for_function(_SETTLED, timeout=180_000)
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.includes('--omega1=0.25')", timeout=60_000)
    page.fill("input[name=omega1]", "0")
    page.press("input[name=omega1]", "Enter")

    # Wikipedia's bands: a categorical legend of the bands a flip by t_max = 4 can reach, tiles in their colours
    page.select_option("select[name=render]", "bands")
    page.wait_for_function("dpExplore.legend() && dpExplore.legend().scale === 'categorical'", timeout=60_000)
    assert page.is_disabled("input[name=lo]") and page.is_disabled("#fit")
    lg = page.evaluate("dpExplore.legend()")
    assert [c["label"] for c in lg["categories"]] == ["flip in (0, 4] sqrt(l1/g)", "no flip by t_max"]
    page.wait_for_function(_SETTLED, timeout=180_000)
    px = page.evaluate("""() => { const t = Object.values(dpExplore.layer()._tiles)[0].el;
      return Array.from(t.getContext('2d').getImageData(0, 0, t.width, t.height).data); }""")
    colours = {tuple(px[i:i + 3]) for i in range(0, len(px), 4)}
    assert colours <= {tuple(c["rgb"]) for c in lg["categories"]}, colours
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.includes('--render=bands')", timeout=60_000)
    assert "--scale" not in page.input_value("#cmd") and "--colormap" not in page.input_value("#cmd")

    # the trust map's options are offered; one that does not fit is refused in one line, naming what is shown
    page.select_option("select[name=map]", "trust")
    page.wait_for_function("dpExplore.legend() && dpExplore.legend().map === 'trust'", timeout=60_000)
    for name in ("trust_on", "trust_ref", "trust_tol"):  # (a value map's own with its trust_on: the next test)
        assert page.is_visible(f"[name={name}]")
    assert page.is_hidden("[name=energy_scale]") and page.is_hidden("[name=renorm]")
    page.select_option("select[name=trust_ref]", "fp64")
    page.wait_for_function("document.getElementById('message').textContent.startsWith('trust_ref:')", timeout=30_000)
    msg = page.inner_text("#message")
    assert "float32" in msg and "still shows the last parameters that worked: trust_ref halfdt." in msg, msg
    assert "trust_ref=halfdt" in page.url  # the URL keeps what is shown
    page.select_option("select[name=map]", "ftle")
    page.wait_for_function("dpExplore.legend() && dpExplore.legend().map === 'ftle'", timeout=120_000)
    for name in ("ftle_method", "renorm", "delta0", "twin_offset"):
        assert page.is_visible(f"[name={name}]")
    assert page.inner_text("#message") == ""
    _clean(page, 1)


#: the trust map's own options, and those it reads for each trust_on (the comparison's, then the judged map's)
TRUST_FIELDS = ("trust_on", "trust_ref", "trust_tol", "renorm", "ftle_method", "delta0", "twin_offset", "megno_value",
                "megno_threshold", "spectrum_norm", "transient")
TRUST_READS = {"flip": (), "state": (), "ftle": ("renorm", "ftle_method", "delta0", "twin_offset"),
               "lyapunov": ("renorm", "spectrum_norm", "transient"), "megno": ("renorm", "megno_value", "megno_threshold")}


def test_the_trust_maps_options_follow_trust_on(st, browser_page):
    """The trust map shows the comparison's options and those of the map it judges, no others:
    for each trust_on the fields shown, the trust map's options in the query the page sends
    (the one the map shows, its tiles' and the URL's) and the copied command's flags are the
    same set; a value typed for the FTLE's renorm is kept, unsent, while the flip comparison is
    chosen, and sent again with the spectrum.  (The point model: the suite's own kernels of its
    five observers.)"""
    page = browser_page
    tiles = _requests(page, "/tile/")
    _open(page, st, "?map=trust&model=point&t_max=2&c=0,0&z=0", size=(900, 700))
    for on in ("ftle", "flip", "lyapunov", "state", "megno"):
        want = ("trust_on", "trust_ref", "trust_tol") + TRUST_READS[on]
        page.select_option("select[name=trust_on]", on)
        page.wait_for_function(f"(dpExplore.shown() || '').includes('trust_on={on}')", timeout=120_000)
        if on == "ftle":  # a renorm of its own, for the spectrum later
            page.fill("input[name=renorm]", "7")
            page.press("input[name=renorm]", "Enter")
            page.wait_for_function("(dpExplore.shown() || '').includes('renorm=7')", timeout=120_000)
        shown = [name for name in TRUST_FIELDS if page.is_visible(f"[name={name}]")]
        assert shown == list(want), (on, shown)
        # the references this comparison can have: renorm only for a value map
        refs = page.eval_on_selector_all("select[name=trust_ref] option", "os => os.map((o) => o.value)")
        assert refs == (["halfdt", "fp64", "renorm"] if TRUST_READS[on] else ["halfdt", "fp64"]), (on, refs)
        sent = dict(urllib.parse.parse_qsl(page.evaluate("dpExplore.shown()")))
        assert [k for k in TRUST_FIELDS if k in sent] == list(want), (on, sent)
        assert ("renorm=7" in page.evaluate("dpExplore.shown()")) == ("renorm" in want), on
        url = dict(urllib.parse.parse_qsl(urllib.parse.urlparse(page.url).query))
        assert [k for k in TRUST_FIELDS if k in url] == list(want), (on, url)
        page.click("#copy")
        page.wait_for_function(f"document.getElementById('cmd').value.includes('--trust-on={on}')", timeout=60_000)
        flags = {w.split("=")[0] for w in page.input_value("#cmd").split()}
        assert [k for k in TRUST_FIELDS if "--" + k.replace("_", "-") in flags] == list(want), (on, flags)
    # every tile request the page made carried only the options of its trust_on
    for u in tiles:
        q = dict(urllib.parse.parse_qsl(u.query))
        assert {k for k in TRUST_FIELDS if k in q} == {"trust_on", "trust_ref", "trust_tol", *TRUST_READS[q["trust_on"]]}
    assert tiles and page.inner_text("#message") in ("", "command copied")  # (no error line)
    _clean(page)


def test_a_system_of_three_links_offers_its_plane_and_a_slider_for_the_fixed_angle(st, browser_page):
    page = browser_page
    scales = _requests(page, "/api/scale")
    _open(page, st, "?map=flip&t_max=4&c=0,0&z=0", size=(900, 700))
    assert page.is_hidden("#fixed-angles")
    page.select_option("select[name=model]", "triple")
    page.wait_for_function("(dpExplore.shown() || '').includes('model=triple')", timeout=240_000)
    assert page.eval_on_selector_all(".fixed-angle input[type=range]", "els => els.length") == 1
    assert page.inner_text(".fixed-angle span") == "θ3"
    # the slider's angle reaches the server
    page.eval_on_selector(".fixed-angle input[type=range]",
                          "el => { el.value = '0.5'; el.dispatchEvent(new Event('input', {bubbles: true}));"
                          " el.dispatchEvent(new Event('change', {bubbles: true})); }")
    page.wait_for_function("(dpExplore.shown() || '').includes('fixed=0.5')", timeout=240_000)
    assert any(dict(urllib.parse.parse_qsl(u.query)).get("fixed") == "0.5" for u in scales)
    page.wait_for_function(_SETTLED, timeout=240_000)
    # the plane: sweep θ1 and θ3, θ2 fixed
    page.select_option("select[name=plane-y]", "3")
    page.wait_for_function("(dpExplore.shown() || '').includes('plane=1%2C3')", timeout=240_000)
    assert page.inner_text(".fixed-angle span") == "θ2"
    assert page.evaluate("dpExplore.axes().names") == ["θ1", "θ3"]
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.includes('--system=triple')", timeout=60_000)
    assert "--plane=1,3" in page.input_value("#cmd")
    # a click: the animated pendulum of three links, its angle plot naming the plane's angles
    box = page.locator("#map").bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2 + 40, box["y"] + box["height"] / 2 - 30)
    page.wait_for_selector("#pendulum:not([hidden])", timeout=180_000)
    d = page.evaluate("dpExplore.pendulum()")
    assert len(d["lengths"]) == 3 and d["axes"] == [0, 2] and len(d["a"][0]) == 6
    _clean(page, 0)
