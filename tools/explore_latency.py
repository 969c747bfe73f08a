#!/usr/bin/env python3
"""Tile latency of the explorer, request to pixels, as the page asks for a new view.

Starts the explorer's server in this process (cold tile cache, kernels compiled first and
timed apart), then, for each view, asks for every tile of a ``--view``² pixel window the way
the page does: each tile's coarse pass (a quarter of the resolution), then its full pass, all
tiles at once through at most 6 connections (Chromium's limit per host).  It reports the time
to the first coarse tile, to the whole coarse view, and to the whole full view, per-tile
latencies, and pendulum-steps per second; and as the baseline, measured in the same run,
``compute_map`` of the same window in one call with the engine's default tiling.

    python3 -m tools.explore_latency --device cpu --view 512 --out latency.json
    python3 -m tools.explore_latency --device cuda:0 --view 1024 --t-max 100   # the GPU target: about 1 s
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import statistics
import sys
import time
import urllib.request

import aiohttp

from dpwarp.explore import compute
from dpwarp.explore.server import Explorer, ServerThread
from dpwarp.explore.view import WORLD_HALF, Limits, parse_layer


async def _view(url: str, z: int, xs: range, ys: range, query: str, coarse: int, full: int) -> dict:
    t0 = time.perf_counter()
    lat = {"coarse": [], "full": []}
    first = []
    steps = [0]

    async def one(session, x, y):
        for kind, res in (("coarse", coarse), ("full", full)):
            t = time.perf_counter()
            async with session.get(f"{url}tile/{z}/{x}/{y}.png?{query}&res={res}") as r:
                body = await r.read()
                if r.status != 200:
                    raise RuntimeError(f"tile {z}/{x}/{y} res {res}: HTTP {r.status} {body[:200]!r}")
                steps[0] += int(r.headers["X-Tile-Steps"])
            now = time.perf_counter()
            lat[kind].append(now - t)
            if kind == "coarse" and not first:
                first.append(now - t0)
        return time.perf_counter() - t0

    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=6)) as session:
        # the coarse view is complete when every tile's first pass is back
        tasks = [asyncio.ensure_future(one(session, x, y)) for y in ys for x in xs]
        coarse_done = None
        while True:
            done = len(lat["coarse"])
            if done == len(tasks) and coarse_done is None:
                coarse_done = time.perf_counter() - t0
            if all(t.done() for t in tasks):
                break
            await asyncio.sleep(0.005)
        for t in tasks:
            t.result()
    total = time.perf_counter() - t0
    return {"first_coarse_s": first[0], "coarse_view_s": coarse_done, "full_view_s": total,
            "tiles": len(tasks), "pendulum_steps": steps[0], "steps_per_s": steps[0] / total,
            "coarse_tile_s": {"median": statistics.median(lat["coarse"]), "max": max(lat["coarse"])},
            "full_tile_s": {"median": statistics.median(lat["full"]), "max": max(lat["full"])}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--view", type=int, default=1024, help="view edge in pixels (a multiple of --tile-px)")
    ap.add_argument("--tile-px", type=int, default=256)
    ap.add_argument("--map", default="flip")
    ap.add_argument("--t-max", type=float, default=100.0)
    ap.add_argument("--precision", default="float64")
    ap.add_argument("--deep", type=int, default=3, help="zoom levels below the whole plane of the second view")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    a = ap.parse_args(argv)
    if a.view % a.tile_px:
        ap.error("--view must be a multiple of --tile-px")
    n = a.view // a.tile_px
    z_whole = int(math.log2(n))
    if 1 << z_whole != n:
        ap.error("--view / --tile-px must be a power of two")
    limits = Limits(tile_px=a.tile_px, max_res=max(512, a.tile_px))
    ex = Explorer(limits, device=a.device)
    dev = ex.devices[0]
    q = {"map": a.map, "t_max": f"{a.t_max:g}", "precision": a.precision}
    layer = parse_layer(q, limits)
    query = "&".join(f"{k}={v}" for k, v in q.items())
    t = time.perf_counter()
    compute.ensure_compiled(layer.kind, layer.params, layer.options, dev)
    compile_s = time.perf_counter() - t
    st = ServerThread(ex)
    try:
        # the legend's colour scale (a coarse overview of the plane) comes first, as on the page
        t = time.perf_counter()
        sc = json.loads(urllib.request.urlopen(st.url + "api/scale?" + query).read())
        scale_s = time.perf_counter() - t
        tq = query + (f"&lo={sc['lo']!r}&hi={sc['hi']!r}" if sc["scale"] != "categorical" else "")
        views = {}
        # 1: the whole plane at view² pixels; 2: a view `deep` levels down, centred on a lobe's edge
        views["whole plane"] = (z_whole, range(n), range(n))
        zd = z_whole + a.deep
        m = 1 << zd
        cx = int((2.1 + WORLD_HALF) / (2 * WORLD_HALF) * m) - n // 2
        cy = int((WORLD_HALF - 0.8) / (2 * WORLD_HALF) * m) - n // 2
        views[f"zoom +{a.deep}"] = (zd, range(cx, cx + n), range(cy, cy + n))
        results = {}
        for name, (z, xs, ys) in views.items():
            results[name] = asyncio.run(_view(st.url, z, xs, ys, tq, limits.coarse_res, a.tile_px))
            results[name]["zoom"] = z
            results[name]["window_rad"] = 2 * WORLD_HALF / (1 << z) * n
        # baseline, same run: the same windows in one compute_map call (engine's default tiling)
        for name, (z, xs, ys) in views.items():
            p0 = layer.tile_params(z, xs[0], ys[0], a.tile_px)
            p1 = layer.tile_params(z, xs[-1], ys[-1], a.tile_px)
            c1 = (p0.center1 + p1.center1) / 2
            c2 = (p0.center2 + p1.center2) / 2
            win = layer.params.replace(center1=c1, center2=c2, span1=p0.span1 * n, span2=p0.span2 * n, res=a.view)
            t = time.perf_counter()
            r = compute.compute_map(layer.kind, win, layer.options, device=dev)
            wall = time.perf_counter() - t
            results[name]["baseline_compute_map_s"] = wall
            results[name]["baseline_steps_per_s"] = r.pendulum_steps / wall
    finally:
        st.stop()
    out = {"device": compute.describe_device(dev), "map": a.map, "t_max": a.t_max, "precision": a.precision,
           "view_px": a.view, "tile_px": a.tile_px, "coarse_px": limits.coarse_res, "compile_s": compile_s,
           "legend_scale_s": scale_s, "views": results}
    print(f"explorer latency on {out['device']}: {a.map} map, {a.view}² view, t_max {a.t_max:g}, {a.precision}, "
          f"tiles {a.tile_px}² (coarse {limits.coarse_res}²); kernels compiled/loaded in {compile_s:.2f} s, "
          f"legend overview {scale_s:.2f} s")
    for name, r in results.items():
        print(f"  {name:12s} zoom {r['zoom']:2d} ({r['window_rad']:.3g} rad): first coarse tile {r['first_coarse_s']:.3f} s, "
              f"coarse view {r['coarse_view_s']:.3f} s, full view {r['full_view_s']:.3f} s "
              f"({r['tiles']} tiles, {r['steps_per_s']:.3g} steps/s); baseline compute_map of the same window "
              f"{r['baseline_compute_map_s']:.3f} s ({r['baseline_steps_per_s']:.3g} steps/s)")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
