"""The explorer's whole-plane view against ``dpwarp flipmap`` of the same pixels (``--suite explore``).

:func:`page_view` asks an explorer server for every tile of a view the way the page does
(``static/app.js``): each tile's coarse pass (the full pass's own pixels of every 4th row and column run
ahead, ``&from=``, until it first shows), then its full pass slice by slice in time
(the fractions of t_max the server's ``/api/config`` lists, the same slice again when a
request stopped at ``--slice-seconds``), until every pass is final; at most 6 requests at once
(Chromium's connections per host).  :func:`measure` serves a fresh explorer in this process for
each repeat (cold caches), times the view until every full tile is final, and times
:func:`dpwarp.maps.compute_map` of the same window and resolution with flipmap's defaults
(``symmetry``: the top half integrated, mirrored) in alternation with it, and checks that the
explorer's final tiles are that map's pixels bit for bit.

Beside the wall-clock times each repeat records CPU seconds: the process's during the view
(``explorer_cpu_s``: the workers, the server's event loop and the page's client, all in this
process), the workers' in their jobs (``worker_cpu_s``, thread CPU time) and the process's
during ``compute_map`` (``flipmap_cpu_s``).  On a machine shared with other jobs the wall-clock
ratio moves with the others' load from one run to the next; the CPU ratio says whether the
explorer did more work for the same pixels or got less of the cores.
"""

from __future__ import annotations

import asyncio
import json
import time
import urllib.request

import numpy as np


async def _pass(session, url: str, z: int, x: int, y: int, res: int, query: str, t_max: float, fractions, stats,
                first_only: bool = False, of: int | None = None):
    s, last = 0, -1.0
    while True:
        t = fractions[s] * t_max
        ahead = ("&ahead=0" if first_only else "") + (f"&from={of}" if of else "")
        async with session.get(f"{url}tile/{z}/{x}/{y}.png?{query}&res={res}&t={t!r}{ahead}") as r:
            await r.read()
            if r.status != 200:
                raise RuntimeError(f"tile {z}/{x}/{y} res {res} t {t:g}: HTTP {r.status}")
            h = r.headers
            stats["requests"] += 1
            stats["steps"] += int(h["X-Tile-Steps"])
            reached = float(h["X-Tile-Time"])
            if h["X-Tile-Done"] == "1":
                return
            stats["partial"] += 1
            if first_only and h["X-Tile-Shown"] == "1" and h["X-Tile-Partial"] != "none":
                return
        while s < len(fractions) - 1 and fractions[s] * t_max <= reached * (1 + 1e-9):
            s += 1
        if reached <= last:
            await asyncio.sleep(0.05)
        last = reached


async def _view(url: str, z: int, xs, ys, query: str, coarse: int, full: int, t_max: float, fractions) -> dict:
    import aiohttp

    stats = {"requests": 0, "partial": 0, "steps": 0}
    t0 = time.perf_counter()
    marks = {}

    async def tile(session, x, y):
        await _pass(session, url, z, x, y, coarse, query, t_max, fractions, stats, first_only=True, of=full)
        marks.setdefault("first_coarse_s", time.perf_counter() - t0)
        await _pass(session, url, z, x, y, full, query, t_max, fractions, stats)

    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=6),
                                     timeout=aiohttp.ClientTimeout(total=None)) as session:  # a view may take minutes
        await asyncio.gather(*(tile(session, x, y) for y in ys for x in xs))
    return {"view_s": time.perf_counter() - t0, **marks, **stats}


def page_view(url: str, z: int, xs, ys, query: str, coarse: int, full: int, t_max: float, fractions) -> dict:
    """Seconds until every tile (z, x, y) of ``xs`` × ``ys`` is final at ``full``² pixels, asked
    for as the page asks (see the module docstring); with the requests made, those answered
    before the pass was final, and the pendulum-steps the server reported."""
    return asyncio.run(_view(url, z, xs, ys, query, coarse, full, t_max, fractions))


def measure(device: str, view: int, tile_px: int, t_max: float, repeats: int, log=print) -> dict:
    """The whole plane at ``view``² pixels (``tile_px`` tiles, zoom log2(view/tile_px)) in the explorer
    and in one ``compute_map`` (flipmap's defaults, mirrored), alternated ``repeats`` times."""
    from ..explore.server import Explorer, ServerThread
    from ..explore.view import WORLD_HALF, Limits, parse_layer
    from ..maps import compute_map

    n = view // tile_px
    z = n.bit_length() - 1
    limits = Limits(tile_px=tile_px, max_res=max(512, tile_px))
    q = {"map": "flip", "t_max": f"{t_max!r}"}
    query = "&".join(f"{k}={v}" for k, v in q.items())
    layer = parse_layer(q, limits)
    whole = layer.params.replace(center1=0.0, center2=0.0, span1=WORLD_HALF, span2=WORLD_HALF, res=view)
    compute_map("flip", whole.replace(res=8), layer.options, device=device)  # kernels built and loaded first
    explorer_s, flipmap_s, rows = [], [], []
    same = True
    for k in range(repeats):
        ex = Explorer(limits, device=device)
        st = ServerThread(ex)
        try:
            cfg = json.loads(urllib.request.urlopen(st.url + "api/config", timeout=600).read())
            sc = json.loads(urllib.request.urlopen(st.url + "api/scale?" + query, timeout=600).read())
            tq = query + f"&lo={sc['lo']!r}&hi={sc['hi']!r}"
            busy0, cpu0, c0 = ex.scheduler.busy_s, ex.scheduler.busy_cpu_s, time.process_time()
            steps0 = ex.pendulum_steps
            r = page_view(st.url, z, range(n), range(n), tq, limits.coarse_res, tile_px, t_max, cfg["slice_fractions"])
            r["explorer_cpu_s"] = time.process_time() - c0
            r["worker_busy_s"] = ex.scheduler.busy_s - busy0
            r["integrated_steps"] = ex.pendulum_steps - steps0  # each job once (``steps``: as the answers said)
            r["worker_cpu_s"] = ex.scheduler.busy_cpu_s - cpu0
            r["jobs"] = dict(ex.scheduler.counts)
            ck = layer.compute_key()
            tiles = {(x, y): ex.scheduler.cache.get(("tile", ck, z, x, y, tile_px)) for y in range(n) for x in range(n)}
        finally:
            st.stop()
        explorer_s.append(r["view_s"])
        t, c0 = time.perf_counter(), time.process_time()
        m = compute_map("flip", whole, layer.options, device=device, symmetry=True)
        flipmap_s.append(time.perf_counter() - t)
        r["flipmap_cpu_s"] = time.process_time() - c0
        r["flipmap_steps"] = int(m.pendulum_steps)
        for (x, y), d in tiles.items():
            part = m.values[y * tile_px:(y + 1) * tile_px, x * tile_px:(x + 1) * tile_px]
            same = same and d is not None and d.done and part.tobytes() == d.values.tobytes()
        rows.append(dict(r, flipmap_s=flipmap_s[-1]))
        log(f"explore {device} repeat {k + 1}: whole plane {view}² in the explorer {r['view_s']:.1f} s "
            f"({r['requests']} requests, {r['partial']} partial, {r['integrated_steps']:.4g} pendulum-steps against flipmap's "
            f"{r['flipmap_steps']:.4g}, workers busy {r['worker_busy_s']:.1f} s, "
            f"CPU {r['explorer_cpu_s']:.1f} s of which the workers' jobs {r['worker_cpu_s']:.1f} s), "
            f"compute_map (flipmap, mirrored) {flipmap_s[-1]:.1f} s (CPU {r['flipmap_cpu_s']:.1f} s)")
    ratio = float(np.median(explorer_s) / np.median(flipmap_s))
    cpu_ratio = float(sum(r["explorer_cpu_s"] for r in rows) / max(1e-9, sum(r["flipmap_cpu_s"] for r in rows)))
    return {"view_px": view, "tile_px": tile_px, "zoom": z, "t_max": t_max, "map": "flip", "repeats": rows,
            "explorer_median_s": float(np.median(explorer_s)), "flipmap_median_s": float(np.median(flipmap_s)),
            "explorer_over_flipmap": ratio, "explorer_cpu_over_flipmap": cpu_ratio, "same_pixels": bool(same),
            "explorer_steps_over_flipmap": float(sum(r["integrated_steps"] for r in rows)
                                                 / max(1, sum(r["flipmap_steps"] for r in rows))),
            "slice_seconds": limits.slice_seconds}
