"""The explorer's HTTP server (aiohttp): the page, its tiles, legend, probe and trajectories.

Routes (every query value is checked by :mod:`dpwarp.explore.view`; a bad one gets
400 with ``{"error": "key: message"}``, a full queue or an over-long tile 503, never a
traceback):

``GET /``                         the page (``static/index.html``)
``GET /static/…``                 its scripts, styles and the vendored Leaflet
``GET /api/config``               choices, limits, deepest zoom per precision, device
``GET /api/scale?LAYER``          colour legend of a parameter set (fits a coarse overview)
``GET /tile/Z/X/Y.png?LAYER&res&lo&hi``  one tile, computed for that window at ``res``²
``GET /api/probe?LAYER&z&theta1&theta2``  pixel centre and value under the cursor (cached tiles only),
                                  and whether a click's trajectory kernels are built
``GET /api/trajectory?LAYER&theta1&theta2``  a start and its twin, integrated
``GET /api/command?LAYER&z&c1&c2&s1&s2&lo&hi``  the ``dpwarp flipmap`` command of a view
``GET /api/fit?LAYER&z&c1&c2&s1&s2``  a colour scale fitted to the values of a view's tiles
                                  (those computed so far; never computes)
``GET /api/stats``                queue, cache and the tiles computed so far

``LAYER`` is the parameter set: ``map model m2 l2 omega1 omega2 plane fixed t_max dt
integrator rtol atol precision cmap render`` and the map kinds' options the explorer offers
(m2 and l2 are the ratios m2/m1 and l2/l1; times in √(l1/g), velocities in rad per √(l1/g)).
"""

from __future__ import annotations

import asyncio
import collections
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
from aiohttp import web

from . import compute
from .compute import MAP_KINDS, ParamError, TileCancelled, TileTimeout
from .scheduler import Busy, TileScheduler
from ..systems import SYSTEMS
from .view import (DEFAULTS, LAYER_KEYS, OPTION_FIELDS, WORLD_HALF, Layer, Limits, bands_legend, check_keys, fit_view,
                   integer, locate, max_zoom, no_scale, number, option_specs, parse_layer, parse_scale, pixel_center,
                   view_command)

STATIC = Path(__file__).parent / "static"
TILE_KEYS = LAYER_KEYS + ("res", "lo", "hi")


def _error(status: int, message: str) -> web.Response:
    return web.json_response({"error": message}, status=status)


@web.middleware
async def _errors(request: web.Request, handler):
    """Expected failures become one-line JSON errors; anything else a 500 with one line."""
    try:
        return await handler(request)
    except ParamError as e:
        return _error(400, f"{e.option}: {e.message}")
    except Busy as e:
        return _error(503, f"busy: {e}; retry when the view has settled")
    except TileTimeout as e:
        return _error(503, f"the tile took longer than {e.args[0]:g} s (--tile-seconds); lower t_max or res")
    except TileCancelled:
        return _error(503, "the tile was cancelled: the server is shutting down")
    except web.HTTPException:
        raise
    except Exception as e:  # noqa: BLE001 - the page gets one line, the server log the type
        print(f"explore: {request.path}: {type(e).__name__}: {e}", file=sys.stderr)
        return _error(500, f"internal error: {type(e).__name__}: {e}")


class Explorer:
    """The application and its compute state: one :class:`TileScheduler` over ``devices``."""

    def __init__(self, limits: Limits = Limits(), device: str = "auto", cache_dir: str | Path | None = None,
                 cache_bytes: int = 512 << 20, workers: int | None = None, log=None):
        self.limits = limits
        self.devices = compute.resolve_devices(device)
        self.cache_dir = Path(cache_dir) if cache_dir else None
        if self.cache_dir is not None:
            try:
                self.cache_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise ParamError("--cache", f"cannot create {self.cache_dir}: {e.strerror or e}") from None
        self.scheduler = TileScheduler(self.devices, limits.max_queue, cache_bytes, workers)
        self.log = log or (lambda msg: None)
        self.computed: collections.deque = collections.deque(maxlen=2000)  # recent tiles: dicts
        self.app = web.Application(middlewares=[_errors])
        r = self.app.router
        r.add_get("/", self.index)
        r.add_static("/static/", STATIC, append_version=False)
        r.add_get("/api/config", self.config)
        r.add_get("/api/scale", self.scale)
        r.add_get(r"/tile/{z:\d+}/{x:\d+}/{y:\d+}.png", self.tile)
        r.add_get("/api/probe", self.probe)
        r.add_get("/api/trajectory", self.trajectory)
        r.add_get("/api/command", self.command)
        r.add_get("/api/fit", self.fit)
        r.add_get("/api/stats", self.stats)
        self.app.on_shutdown.append(self._shutdown)

    async def _shutdown(self, app) -> None:
        await asyncio.get_running_loop().run_in_executor(None, self.scheduler.close)

    # ---- pages -----------------------------------------------------------------------

    async def index(self, request):
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def config(self, request):
        lim = self.limits
        return web.json_response({
            **compute.catalogue(),
            "defaults": DEFAULTS,
            "layer_keys": list(LAYER_KEYS),
            "option_fields": list(OPTION_FIELDS),
            "options": option_specs(),
            "renders": {k: list(m.renders) if not m.categorical else ["log"] for k, m in MAP_KINDS.items()},
            "systems": {k: {"n": s.n, "description": s.description, "two_link": bool(s.hand)}
                        for k, s in SYSTEMS.items()},
            "world_half": WORLD_HALF,
            "tile_px": lim.tile_px,
            "coarse_res": lim.coarse_res,
            "max_res": lim.max_res,
            "max_zoom": {p: max_zoom(p, lim.tile_px) for p in compute.PRECISIONS},
            "max_t_max": lim.max_t_max,
            "traj_t_max": lim.traj_t_max,
            "devices": [compute.describe_device(d) for d in self.devices],
        })

    # ---- compute ---------------------------------------------------------------------

    def _layer(self, request, allowed) -> Layer:
        check_keys(request.query, allowed)
        return parse_layer(request.query, self.limits)

    async def _tile_data(self, layer: Layer, z: int, x: int, y: int, res: int, priority: float):
        params = layer.tile_params(z, x, y, res)
        limit = self.limits.tile_seconds

        def fn(device, cancel):
            d = compute.compute_tile(layer.kind, params, layer.options, device, cancel, limit, self.cache_dir)
            self.computed.append({"z": z, "x": x, "y": y, "res": res, "seconds": d.seconds, "steps": d.steps,
                                  "device": d.device, "from_store": d.from_store, "at": time.time()})
            return d

        return await self.scheduler.run(("tile", layer.compute_key(), z, x, y, res), priority, fn)

    async def _overview(self, layer: Layer):
        p = layer.params
        limit = self.limits.tile_seconds

        def fn(device, cancel):
            return compute.compute_tile(layer.kind, p, layer.options, device, cancel, limit, self.cache_dir)

        return await self.scheduler.run(("overview", layer.compute_key()), -1.0, fn)

    async def _scale(self, request, layer: Layer):
        given = parse_scale(request.query, layer)
        if given is not None:
            return given, False
        ov = await self._overview(layer)
        return compute.scale_from_overview(layer.kind, ov, layer.params, layer.colormap), True

    async def scale(self, request):
        layer = self._layer(request, TILE_KEYS)
        if layer.render == "bands":
            parse_scale(request.query, layer)  # refuses a lo/hi: the bands have no scale
            return web.json_response({**bands_legend(layer), "fitted": False,
                                      "max_zoom": max_zoom(layer.params.precision, self.limits.tile_px)})
        sc, fitted = await self._scale(request, layer)
        body = compute.legend(layer.kind, layer.params, layer.options, sc)
        body["fitted"] = fitted
        body["max_zoom"] = max_zoom(layer.params.precision, self.limits.tile_px)
        return web.json_response(body)

    def _tile_coords(self, request, layer: Layer) -> tuple[int, int, int]:
        z, x, y = (int(request.match_info[k]) for k in ("z", "x", "y"))
        zmax = max_zoom(layer.params.precision, self.limits.tile_px)
        if z > zmax:
            raise ParamError("z", f"zoom {z} is past the deepest zoom {zmax} that {layer.params.precision} resolves "
                             "(pixels would be fewer than 4 ulps apart)")
        n = 1 << z
        if not (0 <= x < n and 0 <= y < n):
            raise ParamError("x", f"tile ({x}, {y}) is outside zoom {z}'s {n}×{n} tiles")
        return z, x, y

    async def tile(self, request):
        layer = self._layer(request, TILE_KEYS)
        z, x, y = self._tile_coords(request, layer)
        res = integer(request.query, "res", 1, self.limits.max_res, default=str(self.limits.tile_px))
        sc = (await self._scale(request, layer))[0] if layer.render == "log" else None
        d = await self._tile_data(layer, z, x, y, res, priority=res)
        png = compute.tile_png(layer.kind, d.values, d.status, sc, layer.render)
        headers = {"Cache-Control": "no-store", "X-Tile-Seconds": f"{d.seconds:.4f}",
                   "X-Tile-Steps": str(d.steps), "X-Tile-Device": d.device}
        return web.Response(body=png, content_type="image/png", headers=headers)

    def _theta(self, request) -> tuple[float, float]:
        t1, t2 = number(request.query, "theta1"), number(request.query, "theta2")
        for k, v in (("theta1", t1), ("theta2", t2)):
            if not -WORLD_HALF <= v <= WORLD_HALF:
                raise ParamError(k, f"{v:g} rad is outside the plane shown, [−{WORLD_HALF}, {WORLD_HALF}]")
        return t1, t2

    async def probe(self, request):
        layer = self._layer(request, LAYER_KEYS + ("z", "theta1", "theta2", "lo", "hi"))
        t1, t2 = self._theta(request)
        z = integer(request.query, "z", 0, max_zoom(layer.params.precision, self.limits.tile_px))
        out = {"theta1": t1, "theta2": t2, "value": None, "status": None, "res": None,
               "units": MAP_KINDS[layer.kind].units(layer.params, MAP_KINDS[layer.kind].options_of(layer.options)),
               # whether a click's trajectory runs at once, or first builds its kernels (the page says so)
               "trajectory_compiled": compute.trajectory_compiled(layer.params)}
        for res in (self.limits.tile_px, self.limits.coarse_res):
            x, y, row, col = locate(z, res, t1, t2)
            d = self._cached(layer, z, x, y, res)
            if d is None:
                continue
            c1, c2 = pixel_center(layer.tile_params(z, x, y, res), row, col)
            v = float(d.values[row, col])
            out.update(theta1=c1, theta2=c2, value=v if math.isfinite(v) else None, status=int(d.status[row, col]),
                       res=res, pixel=2.0 * WORLD_HALF / ((1 << z) * res))
            break
        return web.json_response(out)

    def _cached(self, layer: Layer, z: int, x: int, y: int, res: int):
        """The computed tile (z, x, y) at ``res`` (a TileData) if it is in the cache, else None."""
        return self.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, res))

    async def trajectory(self, request):
        layer = self._layer(request, LAYER_KEYS + ("theta1", "theta2", "lo", "hi", "z"))
        t1, t2 = self._theta(request)
        if not layer.params.two_link:
            raise ParamError("model", f"the animated pendulum is drawn for the two-link systems (point, rod), not for "
                             f"{layer.params.model} ({layer.params.system.n} links); its map is shown")
        t_end = min(layer.params.t_max, self.limits.traj_t_max)
        frames = self.limits.traj_frames
        p = layer.params
        opts = layer.options

        def fn(device, cancel):
            return compute.trajectory(p, opts, t1, t2, t_end, frames, device)

        body = await self.scheduler.run(("trajectory", layer.compute_key(), t1, t2), -2.0, fn, cache=False)
        return web.json_response(body)

    async def command(self, request):
        layer = self._layer(request, LAYER_KEYS + ("c1", "c2", "s1", "s2", "lo", "hi", "z"))
        c1, c2, s1, s2 = (number(request.query, k) for k in ("c1", "c2", "s1", "s2"))
        z = integer(request.query, "z", 0, max_zoom(layer.params.precision, self.limits.tile_px))
        scale = None
        if layer.scaled:
            scale, _ = await self._scale(request, layer)  # the scale the view's tiles are drawn with
        bounds = (c1 - abs(s1), c1 + abs(s1), c2 - abs(s2), c2 + abs(s2))
        return web.json_response(view_command(layer, z, bounds, self.limits.tile_px, scale))

    async def fit(self, request):
        """A colour scale fitted to the values the view shows (:func:`~dpwarp.explore.view.fit_view`),
        from the tiles of zoom z under the view computed so far (each at its finest resolution
        cached: full, else coarse), the pixels whose centres lie inside the view's bounds."""
        layer = self._layer(request, LAYER_KEYS + ("c1", "c2", "s1", "s2", "z"))
        if not layer.scaled:
            raise ParamError("lo", no_scale(layer) + " to fit")
        c1, c2, s1, s2 = (number(request.query, k) for k in ("c1", "c2", "s1", "s2"))
        z = integer(request.query, "z", 0, max_zoom(layer.params.precision, self.limits.tile_px))
        west, east, south, north = c1 - abs(s1), c1 + abs(s1), c2 - abs(s2), c2 + abs(s2)
        n = 1 << z
        step = 2.0 * WORLD_HALF / n
        x0, x1 = (min(n - 1, max(0, math.floor((v + WORLD_HALF) / step))) for v in (west, east))
        y0, y1 = (min(n - 1, max(0, math.floor((WORLD_HALF - v) / step))) for v in (north, south))
        parts, counts = [], {"full": 0, "coarse": 0, "missing": 0}
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for res, name in ((self.limits.tile_px, "full"), (self.limits.coarse_res, "coarse")):
                    d = self._cached(layer, z, x, y, res)
                    if d is not None:
                        break
                else:
                    counts["missing"] += 1
                    continue
                counts[name] += 1
                # pixel centres of this tile (module docstring of view.py), kept where inside the view
                p = layer.tile_params(z, x, y, res)
                k = np.arange(res) - 0.5 * (res - 1)
                th1 = p.center1 + k * (2.0 * p.span1 / res)
                th2 = p.center2 - k * (2.0 * p.span2 / res)
                rows = (th2 >= south) & (th2 <= north)
                cols = (th1 >= west) & (th1 <= east)
                parts.append(d.values[np.ix_(rows, cols)].ravel())
        values = np.concatenate(parts) if parts else np.empty(0)
        scale, info = fit_view(layer, values)
        return web.json_response({"lo": scale.lo, "hi": scale.hi, "log": scale.log, **info, "tiles": counts})

    async def stats(self, request):
        s = self.scheduler
        return web.json_response({"pending": s.pending(), "running": s.running, "counts": dict(s.counts),
                                  "cache_entries": len(s.cache), "cache_bytes": s.cache.nbytes,
                                  "computed": list(self.computed)})

    # ---- serving -----------------------------------------------------------------------

    async def start(self, host: str = "127.0.0.1", port: int = 0) -> tuple[web.AppRunner, str]:
        """Listen on ``host:port`` (0: a free port); returns the runner and the page's URL.
        A browser's aborted fetch cancels its handler (``handler_cancellation``), which is
        what drops the tile from the queue."""
        runner = web.AppRunner(self.app, handler_cancellation=True, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except BaseException:
            await runner.cleanup()
            raise
        sock = site._server.sockets[0]  # the bound port when port was 0
        bound = sock.getsockname()[1]
        shown = f"[{host}]" if ":" in host else host
        return runner, f"http://{shown}:{bound}/"


class ServerThread:
    """An :class:`Explorer` served from a background thread with its own event loop (tests,
    benchmarks): ``url`` once started, :meth:`stop` to shut it down."""

    def __init__(self, explorer: Explorer, host: str = "127.0.0.1", port: int = 0):
        self.explorer = explorer
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.url = ""
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._serve, args=(host, port), name="explore-server", daemon=True)
        self._thread.start()
        self._ready.wait(60)
        if self._error is not None:
            raise self._error

    def _serve(self, host, port):
        asyncio.set_event_loop(self._loop)
        try:
            self._runner, self.url = self._loop.run_until_complete(self.explorer.start(host, port))
        except BaseException as e:  # noqa: BLE001 - re-raised in the starting thread
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        self._loop.run_forever()
        self._loop.run_until_complete(self._runner.cleanup())
        self._loop.close()

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(60)
