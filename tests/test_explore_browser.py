"""The explorer's page in a real headless Chromium: it loads, zooms three levels computing new
tiles for the deeper window, copies the command of the view, animates a clicked pendulum (saying
that its kernels are being built the first time), and logs no console error.

Kept to seconds of CPU: 64-pixel tiles, t_max = 4 √(l/g), a small viewport."""

from __future__ import annotations

import base64
import json
import urllib.request

import cv2
import numpy as np
import pytest

pytest.importorskip("aiohttp")

from browser_support import tiles_settled  # noqa: E402

from dpwarp.explore.server import Explorer, ServerThread  # noqa: E402
from dpwarp.explore.view import Limits  # noqa: E402

TILE = 64
START = "?map=flip&t_max=4&c=2.1,0.8&z=3"  # the edge of a flip lobe

# every tile of the current zoom level has its full pass drawn
_SETTLED = tiles_settled(TILE)


@pytest.fixture
def explorer_url():
    st = ServerThread(Explorer(Limits(tile_px=TILE), device="cpu"))
    yield st
    st.stop()


def _canvas_tile(page, z, x, y):
    """BGR pixels of the page's canvas of tile (z, x, y)."""
    url = page.evaluate(f"""() => {{
      const t = Object.values(window.dpExplore.layer()._tiles)
        .find((t) => t.coords.z === {z} && t.coords.x === {x} && t.coords.y === {y});
      return t ? t.el.toDataURL('image/png') : null;
    }}""")
    assert url is not None, (z, x, y)
    return cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)


def test_explorer_page_zooms_computes_and_animates(browser_page, explorer_url, tmp_path):
    page = browser_page
    st = explorer_url
    page.set_viewport_size({"width": 640, "height": 420})
    page.goto(st.url + START)
    page.wait_for_function(_SETTLED, timeout=120_000)
    page.screenshot(path=str(tmp_path / "explore-start.png"))
    z0 = page.evaluate("dpExplore.map.getZoom()")
    for k in range(1, 4):
        page.click(".leaflet-control-zoom-in")
        page.wait_for_function(f"dpExplore.map.getZoom() === {z0 + k}", timeout=60_000)  # the zoom has started
        page.wait_for_function(_SETTLED, timeout=120_000)
    z = page.evaluate("dpExplore.map.getZoom()")
    assert z == z0 + 3
    page.screenshot(path=str(tmp_path / "explore-zoomed.png"))

    # the server computed full-resolution tiles for the deeper window
    stats = json.loads(urllib.request.urlopen(st.url + "api/stats", timeout=60).read())
    deep = [t for t in stats["computed"] if t["z"] == z and t["res"] == TILE]
    assert deep, stats["computed"][-5:]

    # ... and they show structure that the coarse zoom's tile, upscaled, does not have
    q = page.evaluate("dpExplore.layer().options.query")
    k = 1 << (z - z0)
    s = TILE // k
    shown = page.evaluate(f"Object.values(dpExplore.layer()._tiles).filter((t) => t.coords.z === {z})"
                          ".map((t) => [t.coords.x, t.coords.y])")
    differ = []
    for x, y in shown:
        fine = _canvas_tile(page, z, x, y)
        assert fine.shape == (TILE, TILE, 3)
        png = urllib.request.urlopen(f"{st.url}tile/{z0}/{x // k}/{y // k}.png?{q}&res={TILE}", timeout=60).read()
        coarse = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)  # cached: the page showed it
        part = coarse[(y % k) * s:(y % k + 1) * s, (x % k) * s:(x % k + 1) * s]
        upscaled = cv2.resize(part, (TILE, TILE), interpolation=cv2.INTER_NEAREST)
        differ.append(np.any(fine != upscaled, axis=2).mean())
    assert np.mean(differ) > 0.02, f"only {np.mean(differ):.1%} of the deep pixels differ from the upscaled coarse tiles"

    # the URL holds the view
    assert f"z={z}" in page.url and "map=flip" in page.url

    # the copied command: the installed dpwarp flipmap, the view's full-resolution pixels (--res W,H:
    # the map's width and height in screen pixels), the legend's scale, an --out named after the view
    page.click("#copy")
    page.wait_for_function("document.getElementById('cmd').value.startsWith('dpwarp flipmap ')", timeout=60_000)
    words = page.input_value("#cmd").split()
    opts = dict(w[2:].split("=", 1) for w in words[2:])
    size = page.evaluate("dpExplore.map.getSize()")
    w, h = (int(v) for v in opts["res"].split(",")) if "," in opts["res"] else (int(opts["res"]),) * 2
    assert w in (size["x"], size["x"] + 1) and h in (size["y"], size["y"] + 1), (opts, size)
    lg = page.evaluate("dpExplore.legend()")
    assert tuple(float(v) for v in opts["scale"].split(",")) == (lg["lo"], lg["hi"])
    assert opts["out"].startswith("view-flip-")
    assert opts["out"].endswith(f"-z{z}")
    assert f"the {w} × {h} full-resolution pixels of zoom {z}" in page.inner_text("#cmd-note")

    # click a start: the pendulum and its plots appear; the first start of its kernels says it built them
    from dpwarp.explore import compute

    compute._trajectory_built.discard(("rod", "rk4", "float64", False))  # as in a fresh server process
    box = page.locator("#map").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.6)
    page.mouse.click(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.6)
    page.wait_for_selector("#pendulum:not([hidden])", timeout=120_000)
    assert "pendulum kernels for rod · rk4 · float64 built in" in page.inner_text("#message")
    page.wait_for_timeout(500)
    n = page.evaluate("dpExplore.pendulum().t.length")
    assert n > 10
    ink = page.evaluate("""() => {
      const c = document.getElementById('plot-sep'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let lit = 0; for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 300) lit++;
      return lit;
    }""")
    assert ink > 100  # the separation curve and its labels are drawn
    assert page.inner_text("#r-val") != "–"  # the cursor readout got a value
    page.screenshot(path=str(tmp_path / "explore-pendulum.png"))
    assert page.console_errors == []


BOUNDARY = "?map=flip&t_max=10&c=1.5458,0.7606&z=7"  # zoom 7 on the edge of a no-flip region


def test_a_zoomed_boundary_view_on_the_cpu_completes_with_no_503(browser_page):
    """A zoom-7 view of the flip map's boundary, on the CPU, with a slice limit far below a tile's
    cost: every tile is answered 200 slice by slice (undecided pixels shown marked while they
    last), and every tile of the view ends final, the map of its window bit for bit.  (Kept to
    seconds: 64-pixel tiles, t_max = 10, a 0.2 s slice limit in place of the default 5 s.)"""
    from dpwarp.explore.view import parse_layer
    from dpwarp.maps import ColorScale, MapOptions, compute_map, map_image

    st = ServerThread(Explorer(Limits(tile_px=TILE, slice_seconds=0.2), device="cpu"))
    try:
        page = browser_page
        responses = []
        page.on("response", lambda r: responses.append((r.url, r.status, r.headers)) if "/tile/" in r.url else None)
        page.set_viewport_size({"width": 480, "height": 320})  # a map of about 4 x 5 tiles
        page.goto(st.url + BOUNDARY)
        page.wait_for_function(_SETTLED, timeout=300_000)
        page.wait_for_function("document.getElementById('progress-text').textContent.startsWith('view final')",
                               timeout=60_000)
        assert responses and all(s == 200 for _, s, _ in responses), [r[:2] for r in responses if r[1] != 200]
        partial = [h for _, _, h in responses if h.get("x-tile-done") == "0" and int(h.get("x-tile-undecided", 0)) > 0]
        assert partial, "no tile was shown before it was final"
        assert any(float(h["x-tile-time"]) < float(h["x-tile-t-max"]) for h in partial)
        assert "failed" not in page.inner_text("#progress-text")
        z = page.evaluate("dpExplore.map.getZoom()")
        assert z == 7
        # every tile of the view is the map of its window, coloured by the legend's scale
        lg = page.evaluate("dpExplore.legend()")
        layer = parse_layer({"t_max": "10"}, Limits(tile_px=TILE))
        shown = page.evaluate(f"Object.values(dpExplore.layer()._tiles).filter((t) => t.coords.z === {z})"
                              ".map((t) => [t.coords.x, t.coords.y])")
        assert len(shown) >= 4
        for x, y in shown[:3]:
            ref = compute_map("flip", layer.tile_params(z, x, y, TILE), MapOptions(), device="cpu")
            want = map_image("flip", ref.values, ref.status, ColorScale(lg["lo"], lg["hi"], True, lg["colormap"]))
            np.testing.assert_array_equal(_canvas_tile(page, z, x, y), want)
        assert page.console_errors == []
    finally:
        st.stop()
