"""The explorer's server: tile geometry, tiles equal to the map API's output, caps and 4xx
messages, cancellation of tiles nobody waits for, the disk cache, and the command line.
(The page itself is tested in a real browser in test_explore_browser.py.)"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("aiohttp")

from dpwarp.explore import compute  # noqa: E402
from dpwarp.explore.scheduler import Busy, TileScheduler  # noqa: E402
from dpwarp.explore.server import SLICE_FRACTIONS, Explorer, ServerThread, band_priority  # noqa: E402
from dpwarp.explore.view import WORLD_HALF, Limits, locate, max_zoom, parse_layer, pixel_center  # noqa: E402
from dpwarp.maps import ColorScale, MapOptions, compute_map, map_image  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FAST = "t_max=2&dt=0.01"


@pytest.fixture(scope="module")
def server():
    st = ServerThread(Explorer(Limits(tile_px=16, max_res=64, max_queue=8), device="cpu"))
    yield st
    st.stop()


def get(server, path):
    try:
        with urllib.request.urlopen(server.url + path, timeout=120) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read(), dict(e.headers)


def test_tiles_cover_the_plane_and_locate_inverts_pixel_centres():
    layer = parse_layer({}, Limits())
    z, res = 3, 8
    n = 1 << z
    left = [layer.tile_params(z, x, 0, res).theta1_edges() for x in range(n)]
    assert left[0][0] == pytest.approx(-WORLD_HALF, abs=1e-15) and left[-1][1] == pytest.approx(WORLD_HALF, abs=1e-15)
    for (a0, a1), (b0, b1) in zip(left, left[1:]):
        assert a1 == pytest.approx(b0, abs=1e-15)
    rows = [layer.tile_params(z, 0, y, res).theta2_edges() for y in range(n)]
    assert rows[0][1] == pytest.approx(WORLD_HALF, abs=1e-15)  # row 0 is the top of the plane
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, y, r, c = int(rng.integers(n)), int(rng.integers(n)), int(rng.integers(res)), int(rng.integers(res))
        t1, t2 = pixel_center(layer.tile_params(z, x, y, res), r, c)
        assert locate(z, res, t1, t2) == (x, y, r, c)


def test_deepest_zoom_keeps_pixels_several_ulps_apart():
    for precision, dtype in (("float64", np.float64), ("float32", np.float32)):
        z = max_zoom(precision, 256)
        pixel = 2 * WORLD_HALF / (256 * 2 ** z)
        ulp = float(np.spacing(dtype(WORLD_HALF)))
        assert 4 * ulp <= pixel < 8 * ulp
    assert max_zoom("float64", 256) >= 36  # windows of 1e-10 rad (zoom ~36) and below are reachable


def test_tile_png_is_the_map_api_output_for_that_window(server):
    status, body, headers = get(server, f"tile/2/0/0.png?{FAST}&res=16&lo=0.5&hi=2")
    assert status == 200 and headers["Content-Type"] == "image/png"
    png = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    layer = parse_layer({"t_max": "2"}, Limits(tile_px=16))
    p = layer.tile_params(2, 0, 0, 16)
    ref = compute_map("flip", p, MapOptions(), device="cpu")
    assert np.isfinite(ref.values).any()  # the window holds flips: the comparison means something
    want = map_image("flip", ref.values, ref.status, ColorScale(0.5, 2.0, True, "viridis"))
    np.testing.assert_array_equal(png, want)
    cached = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), 2, 0, 0, 16))
    np.testing.assert_array_equal(cached.values, ref.values)  # bitwise: the same kernels on the same starts
    assert float(headers["X-Tile-Seconds"]) > 0 and int(headers["X-Tile-Steps"]) == ref.pendulum_steps


def test_a_spectrum_tile_with_a_transient_in_the_canonical_norm_is_that_map(server):
    """The spectrum's own options reach the tile: a transient and the canonical norm give the
    lyapunov map of those options over the tile's window, bit for bit; a transient that leaves
    nothing to sum is one 400 line naming it."""
    q = "map=lyapunov&t_max=3&spectrum_norm=canonical&transient=1"
    status, _, headers = get(server, f"tile/2/0/0.png?{q}&res=16&lo=0&hi=1")
    assert status == 200 and headers["X-Tile-Done"] == "1"
    layer = parse_layer({"map": "lyapunov", "t_max": "3", "spectrum_norm": "canonical", "transient": "1"},
                        Limits(tile_px=16))
    assert (layer.options.spectrum_norm, layer.options.transient) == ("canonical", 1.0)
    ref = compute_map("lyapunov", layer.tile_params(2, 0, 0, 16), layer.options, device="cpu")
    plain = compute_map("lyapunov", layer.tile_params(2, 0, 0, 16), MapOptions(), device="cpu")
    assert not np.array_equal(ref.values, plain.values, equal_nan=True)  # the options changed the map
    cached = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), 2, 0, 0, 16))
    np.testing.assert_array_equal(cached.values, ref.values)
    status, body, _ = get(server, "tile/2/0/0.png?map=lyapunov&t_max=3&transient=5&res=16&lo=0&hi=1")
    assert status == 400 and json.loads(body)["error"].startswith("transient")


def test_compute_tile_is_compute_map_on_each_device(device):
    layer = parse_layer({"t_max": "2"}, Limits(tile_px=16))
    p = layer.tile_params(2, 0, 0, 16)
    d = compute.compute_tile("flip", p, MapOptions(), device, threading.Event(), limit_s=600)
    ref = compute_map("flip", p, MapOptions(), device=device)
    np.testing.assert_array_equal(d.values, ref.values)
    np.testing.assert_array_equal(d.status, ref.status)
    assert d.device == device and d.steps == ref.pendulum_steps > 0
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(compute.TileCancelled):
        compute.compute_tile("ftle", _slow_tile(), MapOptions(), device, cancel, limit_s=600)


@pytest.mark.parametrize("kind", ["ftle", "horizon", "energy", "trust", "lyapunov"])
def test_every_map_kind_serves_a_legend_and_tiles(server, kind):
    status, body, _ = get(server, f"api/scale?map={kind}&{FAST}")
    assert status == 200, body
    lg = json.loads(body)
    assert lg["map"] == kind and lg["units"]
    assert ("categories" in lg) if kind == "trust" else (len(lg["lut_rgb"]) == 256 and lg["lo"] < lg["hi"])
    status, body, _ = get(server, f"tile/1/0/0.png?map={kind}&{FAST}&res=8")
    assert status == 200 and cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR).shape == (8, 8, 3)


@pytest.mark.parametrize("path, key", [
    ("tile/1/0/0.png?map=bogus", "map"),
    ("tile/1/0/0.png?t_max=nan", "t_max"),
    ("tile/1/0/0.png?t_max=-1", "t_max"),
    ("tile/1/0/0.png?t_max=1e9", "t_max"),
    ("tile/1/0/0.png?t_max=100&dt=1e-6", "t_max"),  # 1e8 steps a pixel: over the per-tile work cap
    ("tile/1/0/0.png?res=100000", "res"),
    ("tile/1/0/0.png?res=abc", "res"),
    ("tile/1/5/0.png", "x"),
    ("tile/99/0/0.png", "z"),
    ("tile/1/0/0.png?foo=1", "foo"),
    ("tile/1/0/0.png?model=spring", "model"),
    ("tile/1/0/0.png?lo=3&hi=1", "hi"),
    ("tile/1/0/0.png?map=horizon&precision=float32", "delta0"),
    ("tile/1/0/0.png?cmap=rainbow", "cmap"),
    ("api/probe?theta1=9&theta2=0&z=0", "theta1"),
    ("api/trajectory?theta1=1", "theta2"),
    ("api/command?c1=0&c2=0&s1=1&s2=1", "z"),
    ("api/command?c1=0&c2=0&s1=1&s2=1&z=99", "z"),
    ("api/command?c1=9&c2=0&s1=1&s2=1&z=2", "c1"),
    ("api/command?c1=0&c2=0&s1=1&s2=1&z=2&lo=1e-9&hi=2", "lo"),  # below what the flip image draws
])
def test_bad_queries_get_400_with_a_message(server, path, key):
    status, body, _ = get(server, path)
    assert status == 400
    msg = json.loads(body)["error"]
    assert msg.startswith(key + ":") and "Traceback" not in msg


def test_probe_and_trajectory_agree_with_the_tile(server):
    q = f"{FAST}&m2=1"
    assert get(server, f"tile/3/0/1.png?{q}&res=16")[0] == 200
    layer = parse_layer({"t_max": "2", "m2": "1"}, Limits(tile_px=16))
    vals = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), 3, 0, 1, 16)).values
    r, c = np.argwhere(np.isfinite(vals))[0]
    t1, t2 = pixel_center(layer.tile_params(3, 0, 1, 16), int(r), int(c))
    status, body, _ = get(server, f"api/probe?{q}&z=3&theta1={t1 + 1e-4!r}&theta2={t2 - 1e-4!r}")
    pr = json.loads(body)
    assert status == 200 and pr["res"] == 16 and (pr["theta1"], pr["theta2"]) == (t1, t2)
    assert pr["value"] == vals[r, c]
    status, body, _ = get(server, f"api/trajectory?{q}&theta1={t1!r}&theta2={t2!r}")
    tr = json.loads(body)
    assert status == 200
    assert tr["flip_time"][0] == vals[r, c]  # the flip time shown is the map's own value
    assert len(tr["t"]) == len(tr["a"]) == len(tr["separation"]) > 10 and tr["t"][-1] == pytest.approx(2.0)
    assert tr["separation"][0] == pytest.approx(1e-9, rel=1e-6)
    assert tr["energy_error"][0][0] == 0 and max(tr["energy_error"][0]) < 1e-3
    a = np.array(tr["a"])
    ref = compute.integrate("rod", a[:1], tr["t"][-1], 0.01, (1, 1, 1, 1, 1))
    np.testing.assert_allclose(a[-1], ref[0], atol=1e-9)


def test_a_clicked_start_says_whether_its_kernels_are_built(server, monkeypatch):
    """The probe before a click tells the page whether the trajectory will first build its kernels;
    the first trajectory of a variant says how long that took, later ones do not build again."""
    monkeypatch.setattr(compute, "_trajectory_built", set())  # as in a fresh server process
    q = f"{FAST}&theta1=1.0&theta2=0.5"
    assert json.loads(get(server, f"api/probe?{q}&z=0")[1])["trajectory_compiled"] is False
    status, body, _ = get(server, f"api/trajectory?{q}")
    assert status == 200 and json.loads(body)["compile_seconds"] > 0
    assert json.loads(get(server, f"api/probe?{q}&z=0")[1])["trajectory_compiled"] is True
    assert json.loads(get(server, f"api/trajectory?{q}")[1])["compile_seconds"] is None
    # another integrator is another set of kernels, not built yet
    assert json.loads(get(server, f"api/probe?{q}&z=0&integrator=gauss4")[1])["trajectory_compiled"] is False


def _command(server, query):
    status, body, _ = get(server, "api/command?" + query)
    assert status == 200, body
    return json.loads(body)


def test_command_gives_the_views_window_options_and_a_name(server):
    from dpwarp.cli.common import params_from_args
    from dpwarp.cli.flipmap import build_parser

    # a view 20 x 12 full-resolution pixels of zoom 30 (16-px tiles), left of θ1 = 0
    z, T = 30, 16
    pitch = 2 * WORLD_HALF / (T << z)
    cmd = _command(server, f"map=horizon&t_max=50&l2=0.5&z={z}&c1=-0.25&c2=-1.5&s1={10 * pitch!r}&s2={6 * pitch!r}"
                   "&lo=0.01&hi=50")
    argv = cmd["argv"]
    assert argv[:2] == ["dpwarp", "flipmap"]  # the installed command, not a script of a source checkout
    assert all(w.startswith("--") and "=" in w for w in argv[2:])  # no value can be read as an option
    assert cmd["text"] == " ".join(argv)  # nothing to quote
    a = build_parser().parse_args(argv[2:])
    p = params_from_args(a)
    # the whole pixels covering the view: 20 x 12 (one more where an edge falls inside a pixel), W wide, H high
    assert (p.width, p.height) == (cmd["width"], cmd["height"]) and p.width in (20, 21) and p.height in (12, 13)
    assert p.res == tuple(cmd["res"]) == (p.width, p.height) and "--res=%d,%d" % p.res in argv
    assert p.span1 == p.width * pitch / 2 and p.span2 == p.height * pitch / 2
    assert p.center1 - p.span1 <= -0.25 - 10 * pitch + 1e-6 * pitch and p.center1 + p.span1 >= -0.25 + 10 * pitch
    assert abs(p.center2 + 1.5) <= pitch
    for c, s_ in ((p.center1, p.span1), (p.center2, p.span2)):  # edges on the zoom's pixel edges
        assert ((c - s_ + WORLD_HALF) / pitch) == round((c - s_ + WORLD_HALF) / pitch)
    assert (a.map, p.t_max, p.l2, a.delta0, a.tol, a.scale) == ("horizon", 50, 0.5, 1e-9, 0.01, (0.01, 50.0))
    assert a.out == cmd["out"] and a.out.startswith("view-horizon-m") and a.out.endswith(f"-z{z}")
    c1, c2 = (float(t.replace("m", "-")) for t in a.out.split("-")[2].split("_"))  # the centre, to a pixel
    assert abs(c1 - p.center1) < pitch and abs(c2 - p.center2) < pitch
    assert set(a.out) <= set("abcdefghijklmnopqrstuvwxyz0123456789._-")
    assert f"the {p.width} × {p.height} full-resolution pixels of zoom {z}" in cmd["note"]
    # another view, another name; numbers are written in full
    other = _command(server, f"t_max=12.3456789&z=5&c1=0.5&c2=0.5&s1=0.05&s2=0.05")
    assert other["out"] != a.out and build_parser().parse_args(other["argv"][2:]).t_max == 12.3456789
    # a zoomed-out view is clipped to the plane: the whole plane at its full resolution
    cmd = _command(server, "z=1&c1=0&c2=0&s1=5&s2=4")
    p = params_from_args(build_parser().parse_args(cmd["argv"][2:]))
    assert (p.center1, p.center2, p.span1, p.span2, p.res) == (0.0, 0.0, WORLD_HALF, WORLD_HALF, 32)
    assert "--res=32" in cmd["argv"] and f"--span={WORLD_HALF!r}" in cmd["argv"]  # a square: one number each
    # a categorical map has no --scale
    assert not any(w.startswith("--scale") for w in _command(server, "map=trust&z=2&c1=1&c2=1&s1=0.1&s2=0.1")["argv"])


# (zoom, centre, half-widths in pixels of that zoom, (width, height) of the map: the whole pixels covering the view)
VIEWS = {"left of theta1 = 0, wider than tall, off the pixel edges": (3, (-0.83, 2.2), (18.7, 11.3), (38, 24)),
         "taller than wide, odd by even": (3, (1.2, -2.0), (6.2, 13.6), (13, 28)),
         "zoomed out: the whole plane (a square map mirrored about (0, 0))": (1, (0.0, 0.0), (40.0, 25.0), (32, 32))}


@pytest.mark.parametrize("view", VIEWS.values(), ids=VIEWS.keys())
def test_copied_command_computes_the_views_full_resolution_tiles(server, tmp_path, view):
    """The command of a view, run as a user runs it: its NAME.npy is the full-resolution tiles'
    values bit for bit, its PNG their colours (the scale carried)."""
    import subprocess
    import sys

    z, (c1, c2), (h1, h2), (W, H) = view
    T = 16
    n = T << z
    pitch = 2 * WORLD_HALF / n
    status, body, _ = get(server, f"api/scale?{FAST}")
    lg = json.loads(body)
    scale = f"lo={lg['lo']!r}&hi={lg['hi']!r}"
    cmd = _command(server, f"{FAST}&z={z}&c1={c1!r}&c2={c2!r}&s1={h1 * pitch!r}&s2={h2 * pitch!r}&{scale}")
    assert any(w.startswith(f"--center={c1:.1f}") for w in cmd["argv"])
    assert f"--scale={lg['lo']!r},{lg['hi']!r}" in cmd["argv"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "dpwarp", *cmd["argv"][1:], "--device=cpu", "--quiet"], cwd=tmp_path,
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    values = np.load(tmp_path / f"{cmd['out']}.npy")
    png = cv2.imread(str(tmp_path / f"{cmd['out']}.png"))
    assert values.shape == (H, W) and (cmd["width"], cmd["height"]) == (W, H)  # rows: theta2, columns: theta1
    # the same pixels from the explorer's full-resolution tiles, through its tile endpoint
    (a1, _), (_, b2) = cmd["window"]["theta1"], cmd["window"]["theta2"]
    i0, r0 = round((a1 + WORLD_HALF) / pitch), round((WORLD_HALF - b2) / pitch)  # first column, top row
    layer = parse_layer({"t_max": "2", "dt": "0.01"}, server.explorer.limits)
    want_v = np.empty((H, W))
    want_png = np.empty((H, W, 3), np.uint8)
    for y in range(r0 // T, (r0 + H - 1) // T + 1):
        for x in range(i0 // T, (i0 + W - 1) // T + 1):
            status, body, _ = get(server, f"tile/{z}/{x}/{y}.png?{FAST}&res={T}&{scale}")
            assert status == 200
            tile_png = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
            tile_v = server.explorer.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, T)).values
            rows = slice(max(r0, y * T), min(r0 + H, (y + 1) * T))
            cols = slice(max(i0, x * T), min(i0 + W, (x + 1) * T))
            tr, tc = slice(rows.start - y * T, rows.stop - y * T), slice(cols.start - x * T, cols.stop - x * T)
            mr, mc = slice(rows.start - r0, rows.stop - r0), slice(cols.start - i0, cols.stop - i0)
            want_v[mr, mc] = tile_v[tr, tc]
            want_png[mr, mc] = tile_png[tr, tc]
    assert np.isfinite(want_v).any() and np.isnan(want_v).any()  # flips and non-flips: the comparison means something
    np.testing.assert_array_equal(values, want_v)  # bitwise, NaN where the tiles have NaN
    np.testing.assert_array_equal(png, want_png)
    meta = json.loads((tmp_path / f"{cmd['out']}.json").read_text())
    assert meta["render"]["scale"] == {"lo": lg["lo"], "hi": lg["hi"], "log": True, "fixed": True}


def _slow_tile(res=16, t_max=1600.0):
    """An FTLE tile: every pixel runs to t_max (seconds of work on a CPU core)."""
    layer = parse_layer({"map": "ftle", "t_max": str(t_max)}, Limits(tile_px=16))
    return layer.tile_params(4, 11, 3, res)


def test_a_running_tile_stops_when_cancelled_or_over_its_time():
    p = _slow_tile()
    cancel = threading.Event()
    threading.Timer(0.3, cancel.set).start()
    with pytest.raises(compute.TileCancelled):
        compute.compute_tile("ftle", p, MapOptions(), "cpu", cancel, limit_s=600)
    with pytest.raises(compute.TileTimeout):
        compute.compute_tile("ftle", p, MapOptions(), "cpu", threading.Event(), limit_s=0.2)


def test_scheduler_shares_jobs_drops_abandoned_ones_and_caps_the_queue():
    sched = TileScheduler(["cpu"], max_queue=3, workers=1)
    release = threading.Event()
    calls = []

    def blocking(device, cancel):
        calls.append("block")
        release.wait(30)
        return "A"

    def other(device, cancel):
        calls.append("other")
        return "B"

    async def scenario():
        a1 = asyncio.ensure_future(sched.run("a", 0, blocking))
        a2 = asyncio.ensure_future(sched.run("a", 0, blocking))  # same key: shares the job
        await asyncio.sleep(0.2)
        b = asyncio.ensure_future(sched.run("b", 1, other))
        c = asyncio.ensure_future(sched.run("c", 1, other))
        await asyncio.sleep(0.1)
        with pytest.raises(Busy):
            await sched.run("d", 1, other)  # a (running), b, c: the queue is full
        b.cancel()  # the page no longer shows b: it is dropped before it runs
        await asyncio.sleep(0.1)
        release.set()
        assert await a1 == await a2 == "A"
        assert await c == "B"
        with pytest.raises(asyncio.CancelledError):
            await b
        assert await sched.run("a", 0, blocking) == "A"  # from the cache

    asyncio.run(scenario())
    sched.close()
    assert calls == ["block", "other"]
    assert sched.counts["dropped"] == 1 and sched.counts["shared"] == 1 and sched.counts["cache_hits"] == 1


def test_a_request_that_goes_away_stops_its_tile(server):
    """A client that closes the connection (a browser aborting a fetch) cancels the tile."""
    before = dict(server.explorer.scheduler.counts)
    host, port = server.url.split("//")[1].rstrip("/").split(":")
    s = socket.create_connection((host, int(port)))
    # 64² pixels × 2e5 steps: minutes of work on a CPU, so the tile is still running when the client leaves
    s.sendall("GET /tile/4/11/3.png?map=ftle&t_max=2000&res=64&lo=0&hi=1 HTTP/1.1\r\nHost: x\r\n\r\n".encode())
    for _ in range(100):
        if server.explorer.scheduler.running >= 1:  # (its bands: one per worker at a time)
            break
        time.sleep(0.1)
    assert server.explorer.scheduler.running >= 1
    s.close()
    for _ in range(100):
        if server.explorer.scheduler.pending() == 0 and server.explorer.scheduler.running == 0:
            break
        time.sleep(0.1)
    counts = server.explorer.scheduler.counts
    assert counts["cancelled"] + counts["dropped"] > before.get("cancelled", 0) + before.get("dropped", 0)
    assert server.explorer.scheduler.pending() == 0


def _advance_in_slices(store, key, kind, p, options, band, t, limit_s, sample=None):
    """Advance the band's state in ``store`` (a StateStore) to time ``t``, each call stopped after
    ``limit_s`` and made through a lease (between calls the store may spill the state to disk and
    read it back).  Returns the last snapshot.  ``sample``: advance the band's first pixels
    (blocks ``sample`` × ``sample``) instead, and return their snapshot."""
    def create():
        return compute.TileRun(kind, p, options, band, "cpu")

    def restore(path, text):
        return compute.TileRun.restore(path, text, kind, p, options, band, "cpu")

    while True:
        with store.lease(key, create, restore) as lease:
            run = lease.state
            target = run.target_step(t)
            if sample is None:
                run.advance(target, threading.Event(), limit_s)
                snap = run.snapshot()
            else:
                run.advance_first(sample, target, threading.Event(), limit_s)
                snap = run.first_snapshot(sample)
            lease.finished = run.finished
        if snap.finished or snap.steps_done >= target:
            return snap


def _assert_the_one_shot_tile(store, snaps, p, ref):
    """The bands' last snapshots, spilled and read back on the way, are the one-shot map ``ref`` of
    ``p`` bit for bit with its pendulum-steps, and leave nothing in the store."""
    assert store.counts["spilled"] > 0 and store.counts["restored"] > 0
    d = compute.assemble(snaps, p, "cpu")
    assert d.done and d.t_reached == p.t_max and d.undecided == 0
    np.testing.assert_array_equal(d.values, ref.values)
    np.testing.assert_array_equal(d.status, ref.status)
    assert d.steps == ref.pendulum_steps
    assert store.files() == 0 and len(store) == 0  # a finished state leaves nothing behind


@pytest.mark.parametrize("kind, query", [("flip", {}), ("ftle", {}), ("trust", {}), ("trust", {"trust_on": "ftle"})])
def test_a_tile_advanced_in_slices_and_spilled_between_them_is_the_one_shot_tile(kind, query, tmp_path):
    """A tile's bands advanced in time slices of a few milliseconds each, every state but the
    one in use written to disk and read back between them (a store of 1 byte), end bit for bit
    as the one-shot map of the same window (the trust map of the FTLE: both its FTLE runs)."""
    from dpwarp.explore.scheduler import StateStore

    layer = parse_layer({"map": kind, "t_max": "6" if kind == "flip" else "3", **query}, Limits(tile_px=16))
    p = layer.tile_params(2, 3, 0, 16)  # flips and no flips by t_max
    ref = compute_map(kind, p, layer.options, device="cpu")
    store = StateStore(1, tmp_path / "states", max_disk_bytes=1 << 30)
    bands = compute.bands(16, 2, min_pixels=64)
    assert len(bands) == 2
    snaps = [None] * len(bands)
    for f in (0.25, 0.5, 1.0):  # the bands in turn, slice by slice, as the bands of two tiles share the workers
        for i, band in enumerate(bands):
            snaps[i] = _advance_in_slices(store, ("state", i), kind, p, layer.options, band, f * p.t_max, 0.002)
    _assert_the_one_shot_tile(store, snaps, p, ref)


@pytest.mark.parametrize("kind, query", [("flip", {}), ("ftle", {}), ("trust", {}), ("trust", {"trust_on": "ftle"})])
def test_a_first_picture_costs_the_tile_nothing_and_the_tile_ends_as_the_one_shot_tile(kind, query, tmp_path):
    """The first picture of a tile is its own pixels of every 4th row and column run ahead, the
    others parked: what it shows is the one-shot map's value at those pixels (decided ones; the
    trust map's once it is final), and the tile's full pass afterwards (the other pixels brought
    to them, then all together), in slices of a few milliseconds, spilled to disk and read back
    between them, ends bit for bit as the one-shot map with the same pendulum-steps: no pixel is
    integrated twice."""
    from dpwarp.explore.scheduler import StateStore

    layer = parse_layer({"map": kind, "t_max": "6" if kind == "flip" else "3", **query}, Limits(tile_px=16))
    p = layer.tile_params(2, 3, 0, 16)
    ref = compute_map(kind, p, layer.options, device="cpu")
    store = StateStore(1, tmp_path / "states", max_disk_bytes=1 << 30)
    bands = compute.bands(16, 2, min_pixels=64)
    o = compute.sample_offset(4)
    t_first = p.t_max if compute.partial_mode(compute.TileRun(kind, p, layer.options, bands[0], "cpu").job) is None \
        else p.t_max / 4
    firsts = [_advance_in_slices(store, ("state", i), kind, p, layer.options, b, t_first, 0.002, sample=4)
              for i, b in enumerate(bands)]
    first = compute.assemble(firsts, p.replace(res=4), "cpu")
    sub_v, sub_s = ref.values[o::4, o::4], ref.status[o::4, o::4]
    if first.partial is None:  # shown once final: the map's pixels
        assert first.done
        np.testing.assert_array_equal(first.values, sub_v)
        np.testing.assert_array_equal(first.status, sub_s)
    elif first.partial == compute.PARTIAL_DECIDED:  # the decided pixels are final
        decided = first.status != 0
        assert decided.any() and (~decided).any() and first.steps < ref.pendulum_steps / 4
        np.testing.assert_array_equal(first.values[decided], sub_v[decided])
        np.testing.assert_array_equal(first.status[decided], sub_s[decided])
    else:  # the value so far: the map of t_max = the time reached, at those pixels
        assert first.steps < ref.pendulum_steps / 4
        so_far = compute_map(kind, p.replace(t_max=first.t_reached), layer.options, device="cpu")
        np.testing.assert_array_equal(first.values, so_far.values[o::4, o::4])
    snaps = [None] * len(bands)
    for f in (0.25, 0.5, 1.0):
        for i, band in enumerate(bands):
            snaps[i] = _advance_in_slices(store, ("state", i), kind, p, layer.options, band, f * p.t_max, 0.002)
            if f == 0.25 and first.partial == compute.PARTIAL_DECIDED:  # the first pixels as they stopped
                rows, cols, _ = compute.first_pixels(band, 4)
                dec = snaps[i].status[rows][:, cols] != 0
                np.testing.assert_array_equal(snaps[i].values[rows][:, cols][dec],
                                              firsts[i].values[dec])
    _assert_the_one_shot_tile(store, snaps, p, ref)


def test_spilled_states_are_bounded_on_disk(tmp_path):
    """Beyond ``max_disk_bytes`` the oldest spilled states are deleted (their tiles start again when
    asked for: the same values, bit for bit, as the store's test above shows for a kept state);
    a state read back leaves no file; files of an earlier server count, oldest first."""
    from dpwarp.explore.scheduler import StateStore

    layer = parse_layer({"t_max": "6"}, Limits(tile_px=16))
    p = layer.tile_params(2, 3, 0, 16)
    band = compute.bands(16, 1)[0]
    one = compute.TileRun("flip", p, layer.options, band, "cpu")
    one.advance(one.target_step(1.0), threading.Event(), 600)
    store = StateStore(1, tmp_path / "s", max_disk_bytes=10 ** 9)
    for k in range(3):  # three states: each new one spills the one before
        with store.lease(("s", k), lambda: compute.TileRun("flip", p, layer.options, band, "cpu"), None) as lease:
            lease.state.advance(lease.state.target_step(1.0), threading.Event(), 600)
    assert store.files() == 2 and len(store) == 1
    size = store.disk_bytes // 2
    first = store.path(store.key_text(("s", 0)))
    os.utime(first, (first.stat().st_atime, first.stat().st_mtime - 60))  # written first, a minute before
    small = StateStore(1, tmp_path / "s", max_disk_bytes=size)  # a restart with room for one file
    assert small.files() == 1 and small.counts["dropped_from_disk"] == 1
    kept = next((tmp_path / "s").glob("*.npz"))
    assert kept.name == small.path(small.key_text(("s", 1))).name  # the newer one

    def restore(path, text):
        return compute.TileRun.restore(path, text, "flip", p, layer.options, band, "cpu")

    with small.lease(("s", 1), None, restore) as lease:
        assert lease.state.steps_done == one.steps_done
        np.testing.assert_array_equal(lease.state.snapshot().status, one.snapshot().status)
    assert small.files() == 0 and small.counts["restored"] == 1


def test_a_partial_tile_is_the_map_of_the_time_reached():
    """What a tile shows at time t is final: its flipped pixels are those of the flip map with
    t_max = t, bit for bit, its undecided ones that map's no-flips; the FTLE so far is the FTLE
    map of t_max = t."""
    for kind, t_max, t in (("flip", "12", 6.0), ("ftle", "4", 2.0)):
        layer = parse_layer({"map": kind, "t_max": t_max}, Limits(tile_px=16))
        p = layer.tile_params(2, 3, 0, 16)
        run = compute.TileRun(kind, p, layer.options, compute.bands(16, 1)[0], "cpu")
        run.advance(run.target_step(t), threading.Event(), 600)
        snap = run.snapshot()
        assert not snap.finished and snap.steps_done * p.h == pytest.approx(t)
        ref = compute_map(kind, p.replace(t_max=t), layer.options, device="cpu")
        if kind == "flip":
            assert snap.partial == compute.PARTIAL_DECIDED
            assert (ref.status == 1).sum() > 10 and (ref.status == 3).sum() > 10  # both kinds of pixel
            np.testing.assert_array_equal(snap.values, ref.values)
            np.testing.assert_array_equal(snap.status == 0, ref.status == 3)
            np.testing.assert_array_equal(snap.status[snap.status != 0], ref.status[snap.status != 0])
        else:
            assert snap.partial == compute.PARTIAL_SO_FAR
            np.testing.assert_array_equal(snap.values, ref.values)


def test_a_tile_and_its_point_mirror_are_reflections_bit_for_bit():
    layer = parse_layer({"t_max": "6"}, Limits(tile_px=16))
    assert compute.mirror_partner("flip", layer.params, layer.options, 2, 3, 0) == (0, 3)
    a = compute_map("flip", layer.tile_params(2, 3, 0, 16), layer.options, device="cpu")
    b = compute_map("flip", layer.tile_params(2, 0, 3, 16), layer.options, device="cpu")
    assert np.isfinite(a.values).sum() > 10
    np.testing.assert_array_equal(a.values, b.values[::-1, ::-1])
    np.testing.assert_array_equal(a.status, b.status[::-1, ::-1])
    moving = parse_layer({"t_max": "6"}, Limits(tile_px=16)).params.replace(omega1=0.1)
    assert compute.mirror_partner("flip", moving, layer.options, 2, 3, 0) is None  # starts in motion: no mirror


def test_a_slow_tile_comes_in_slices_never_a_503_and_ends_as_the_one_shot_tile(tmp_path):
    """With a slice limit far below a tile's cost, every request answers 200 with the tile as it
    stands (undecided pixels counted, time reached growing), and asking again continues it until
    it is final: the map of the window bit for bit; states spilled to the cache folder come back."""
    st = ServerThread(Explorer(Limits(tile_px=16, slice_seconds=0.02), device="cpu", cache_dir=tmp_path / "cache",
                               state_bytes=1, state_disk_bytes=1 << 30))
    try:
        q = "t_max=40&res=64&lo=0.5&hi=12"  # 4096 pixels x 4000 steps: a second or so of work (launches of 0.15 s)
        times, undecided, n = [], [], 0
        while True:
            assert get(st, f"tile/2/3/1.png?{q}")[0] == 200  # another tile between: two states, one spilled
            status, body, headers = get(st, f"tile/2/3/0.png?{q}")
            assert status == 200, body
            n += 1
            times.append(float(headers["X-Tile-Time"]))
            undecided.append(int(headers["X-Tile-Undecided"]))
            if headers["X-Tile-Done"] == "1":
                break
            assert headers["X-Tile-Partial"] == "decided" and headers["X-Tile-Shown"] == "1"
            assert n < 10000
        assert n > 2 and times == sorted(times) and times[-1] == 40.0 and undecided[-1] == 0
        assert max(undecided[:-1]) > 0
        layer = parse_layer({"t_max": "40"}, Limits(tile_px=16))
        ref = compute_map("flip", layer.tile_params(2, 3, 0, 64), MapOptions(), device="cpu")
        d = st.explorer.scheduler.cache.get(("tile", layer.compute_key(), 2, 3, 0, 64))
        np.testing.assert_array_equal(d.values, ref.values)
        np.testing.assert_array_equal(d.status, ref.status)
        png = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(png, map_image("flip", ref.values, ref.status, ColorScale(0.5, 12.0, True, "viridis")))
        # the point mirror of the tile is served from it, reflected, without computing
        status, body, headers = get(st, f"tile/2/0/3.png?{q}")
        assert status == 200 and headers["X-Tile-Mirrored"] == "1" and headers["X-Tile-Steps"] == "0"
        assert headers["X-Tile-Done"] == "1"
        counts = st.explorer.states.counts
        assert counts["spilled"] > 0 and counts["restored"] > 0
        # the finished tile's state is gone from memory and disk (the other tile's may still be there)
        text = st.explorer.states.key_text(("state", layer.compute_key(), 2, 3, 0, 64, 0))
        assert not st.explorer.states.path(text).exists() and text not in st.explorer.states._mem
        assert st.explorer.scheduler.counts["failed"] == 0
    finally:
        st.stop()


def test_disk_cache_serves_tiles_again_after_a_restart(tmp_path):
    bodies = []
    for expect_store in (False, True):
        st = ServerThread(Explorer(Limits(tile_px=16), device="cpu", cache_dir=tmp_path / "cache"))
        try:
            status, body, _ = get(st, f"tile/2/0/1.png?{FAST}&res=16&lo=0.5&hi=2")
            assert status == 200
            assert [t["from_store"] for t in st.explorer.computed] == [expect_store]
            bodies.append(body)
        finally:
            st.stop()
    assert bodies[0] == bodies[1]


def test_cli_rejects_bad_options_in_one_line(python_exe, capsys):
    """One line and exit 2 for each bad option: the script once, then the same entry point in
    this process (a new interpreter per case would only repeat the start-up)."""
    from dpwarp.cli.explore import main

    p = subprocess.run([python_exe, "scripts/explore.py", "--tile-px", "100"], cwd=ROOT, capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert p.returncode == 2 and "--tile-px" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    for args, word in ((["--device", "nope"], "--device"), (["--port", "70000"], "--port"),
                       (["--max-queue", "0"], "--max-queue")):
        capsys.readouterr()
        try:
            rc = main(args)
        except SystemExit as e:
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2 and word in err and "Traceback" not in err, (args, err)
        assert len(err.strip().splitlines()) == 1, err


def test_cli_serves_on_loopback_and_stops_on_ctrl_c(python_exe):
    p = subprocess.Popen([python_exe, "scripts/explore.py", "--port", "0", "--device", "cpu"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        line = p.stdout.readline()
        assert line.startswith("dpwarp explore: open http://127.0.0.1:"), line
        url = line.split()[-1]
        with urllib.request.urlopen(url + "api/config", timeout=60) as r:
            assert json.loads(r.read())["tile_px"] == 256
        with urllib.request.urlopen(url, timeout=60) as r:
            assert b"leaflet.js" in r.read()
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    assert p.returncode == 0 and "Traceback" not in err, err


def test_vendored_viewer_is_present_with_its_licence():
    vendor = ROOT / "dpwarp" / "explore" / "static" / "vendor" / "leaflet"
    assert (vendor / "leaflet.js").stat().st_size > 100_000
    assert "BSD 2-Clause" in (vendor / "LICENSE").read_text() and "1.9.4" in (vendor / "VERSION").read_text()
    html = (ROOT / "dpwarp" / "explore" / "static" / "index.html").read_text()
    assert "http://" not in html and "https://" not in html  # works offline: nothing from a CDN
    # just inside (−π, π), and a number of few bits: pixel edges and centres of every zoom are exact doubles
    assert math.isclose(WORLD_HALF, math.pi, abs_tol=1e-3) and WORLD_HALF < math.pi and (WORLD_HALF * 64).is_integer()



@contextlib.contextmanager
def _two_band_explorer(tile_px: int):
    """An explorer of one CPU worker whose passes are cut into two bands, served on a thread."""
    ex = Explorer(Limits(tile_px=tile_px), device="cpu", workers=1)
    ex.bands = 2
    st = ServerThread(ex)
    try:
        yield ex, st
    finally:
        st.stop()


def test_band_jobs_of_a_finished_pass_are_served_from_it_not_integrated_again():
    """Work for a pass that another request finished meanwhile (a slice queued ahead, the point
    mirror's request in flight) runs after the pass's band states are gone: it is served from the
    finished pass — no band state created, no step integrated — where it used to start the bands
    again from t = 0 and integrate them all over (measured on the 512² whole plane at t_max 100:
    4 to 13 of its 16 bands again, 12-85 % more pendulum-steps than flipmap's map)."""
    with _two_band_explorer(16) as (ex, st):
        q = "t_max=5&res=128&lo=0.5&hi=5"
        status, body, headers = get(st, f"tile/2/3/0.png?{q}")
        assert status == 200 and headers["X-Tile-Done"] == "1"
        layer = parse_layer({"t_max": "5"}, Limits(tile_px=16))
        params = layer.tile_params(2, 3, 0, 128)
        final = ex.scheduler.cache.get(("final", layer.compute_key(), 2, 3, 0, 128))
        created = ex.states.counts["created"]
        # the band jobs of that pass once more, as a request that raced its end would run them
        fut = asyncio.run_coroutine_threadsafe(ex._advance(layer, layer.compute_key(), 2, 3, 0, params, 5.0), st._loop)
        d = fut.result(timeout=120)
        assert ex.states.counts["created"] == created and d.steps_now == 0 and d.done
        assert d.steps == final.steps and np.array_equal(d.values, final.values, equal_nan=True)
        assert np.array_equal(d.status, final.status)
        # and its rows as a finished band
        band = compute.bands(128, 2)[1]
        snap = compute.band_of_final(final, band, params.n_steps)
        assert snap.finished and snap.steps_now == 0 and np.array_equal(snap.status, final.status[64:])


def test_the_queue_runs_coarse_passes_first_then_slices_in_order_and_the_longest_bands_first():
    """A band's priority orders the queue: any coarse pass before any full one, an earlier slice
    before a later one whatever the bands' work left, and within one slice the band with more
    pixels undecided first (its work is longest: started last, it would run alone at the end)."""
    weights = (0.0, 0.3, 1.0)
    for coarse, full in ((64, 256), (128, 512)):
        assert max(band_priority(coarse, f, u) for f in SLICE_FRACTIONS for u in weights) < \
            min(band_priority(full, f, u) for f in SLICE_FRACTIONS for u in weights)
    for a, b in zip(SLICE_FRACTIONS, SLICE_FRACTIONS[1:]):
        assert max(band_priority(256, a, u) for u in weights) < min(band_priority(256, b, u) for u in weights)
    for f in SLICE_FRACTIONS:
        assert band_priority(256, f, 0.9) < band_priority(256, f, 0.2) < band_priority(256, f, 0.0)
        assert band_priority(256, f, 5.0) == band_priority(256, f, 1.0)  # a share is at most 1


def test_a_finished_pass_forgets_its_bands_work_left():
    """The bands' shares of undecided pixels are kept per pass while it runs, and dropped when it is
    final (a long session visits many tiles)."""
    with _two_band_explorer(16) as (ex, st):
        q = "t_max=5&res=128&lo=0.5&hi=5"
        status, _, headers = get(st, f"tile/2/3/0.png?{q}&t=0.4&ahead=0")
        assert status == 200 and headers["X-Tile-Done"] == "0"
        (work,) = ex._band_work.values()
        assert set(work) == {0, 1} and all(0.0 <= u <= 1.0 for u in work.values()) and max(work.values()) > 0
        status, _, headers = get(st, f"tile/2/3/0.png?{q}")
        assert status == 200 and headers["X-Tile-Done"] == "1"
        assert ex._band_work == {}


def test_a_views_coarse_pictures_are_its_own_pixels_and_cost_nothing():
    """The page's coarse pass (``&from=``: the full pass's pixels of every 4th row and column, run
    ahead) shows pixels of the full map; then the full passes, slice by slice, end as flipmap's map of
    the same window bit for bit, and every request of the view together (coarse ones included)
    integrated exactly that map's pendulum-steps."""
    with _two_band_explorer(128) as (ex, st):
        q, t_max = "t_max=8&lo=0.5&hi=8", 8.0
        layer = parse_layer({"t_max": "8"}, Limits(tile_px=128))
        steps, o = 0, compute.sample_offset(4)
        status, _, h = get(st, f"tile/2/3/0.png?{q}&res=32&from=128&t={t_max / 16!r}&ahead=0")
        assert status == 200 and h["X-Tile-Done"] == "0" and h["X-Tile-Pixels"] == str(32 * 32)
        steps += int(h["X-Tile-Steps"])
        coarse = ex.scheduler.cache.get(("tile", layer.compute_key(), 2, 3, 0, 32))
        for t in (0.125, 0.25, 0.5, 1.0):
            status, _, h = get(st, f"tile/2/3/0.png?{q}&res=128&t={t * t_max!r}&ahead=0")
            assert status == 200
            steps += int(h["X-Tile-Steps"])
        assert h["X-Tile-Done"] == "1"
        ref = compute_map("flip", layer.tile_params(2, 3, 0, 128), layer.options, device="cpu")
        full = ex.scheduler.cache.get(("final", layer.compute_key(), 2, 3, 0, 128))
        np.testing.assert_array_equal(full.values, ref.values)
        np.testing.assert_array_equal(full.status, ref.status)
        assert steps == ref.pendulum_steps
        decided = coarse.status != 0
        assert decided.any() and (~decided).any()
        np.testing.assert_array_equal(coarse.values[decided], ref.values[o::4, o::4][decided])
        # asked again once the pass is final: its pixels, nothing integrated
        status, _, h = get(st, f"tile/2/3/0.png?{q}&res=32&from=128")
        assert status == 200 and h["X-Tile-Done"] == "1" and h["X-Tile-Steps"] == "0"
        again = ex.scheduler.cache.get(("tile", layer.compute_key(), 2, 3, 0, 32))
        np.testing.assert_array_equal(again.values, ref.values[o::4, o::4])
        for bad in ("from=100", "from=32", "from=99999"):
            status, body, _ = get(st, f"tile/2/3/0.png?{q}&res=32&{bad}")
            assert status == 400 and b"from" in body
