"""The explorer's HTTP server (aiohttp): the page, its tiles, legend, probe and trajectories.

Routes (every query value is checked by :mod:`dpwarp.explore.view`; a bad one gets
400 with ``{"error": "key: message"}``, a full queue 503, never a traceback):

``GET /``                         the page (``static/index.html``)
``GET /static/…``                 its scripts, styles and the vendored Leaflet
``GET /api/config``               choices, limits, deepest zoom per precision, device
``GET /api/scale?LAYER``          colour legend of a parameter set (fits a coarse overview)
``GET /tile/Z/X/Y.png?LAYER&res&t&ahead&lo&hi``  one tile, computed for that window at ``res``² up to
                                  time ``t`` (default t_max) or ``--slice-seconds``, its
                                  state kept for the next request (see :meth:`Explorer.tile`)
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
import dataclasses
import math
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from aiohttp import web

from . import compute
from .compute import MAP_KINDS, ParamError, TileCancelled, TileTimeout
from .scheduler import Busy, StateStore, TileScheduler, default_workers
from ..systems import SYSTEMS
from .view import (DEFAULTS, LAYER_KEYS, OPTION_FIELDS, WORLD_HALF, Layer, Limits, bands_legend, check_keys, fit_view,
                   integer, locate, max_zoom, no_scale, number, option_specs, parse_layer, parse_scale, pixel_center,
                   view_command)

STATIC = Path(__file__).parent / "static"
TILE_KEYS = LAYER_KEYS + ("res", "lo", "hi", "t", "ahead", "from")

#: the time slices of a tile, as fractions of t_max: the page asks for each in turn (each
#: request also stops after ``--slice-seconds``; the page then asks for the same slice again)
SLICE_FRACTIONS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)

#: how far a band's share of undecided pixels (0 … 1) moves it up the queue within its slice: less
#: than the gap between two slices' priorities (0.5 × the smallest step of SLICE_FRACTIONS), so that
#: it orders the bands of one slice and never puts a later slice first
_BAND_ORDER = 0.4 * 0.5 * min(b - a for a, b in zip(SLICE_FRACTIONS, SLICE_FRACTIONS[1:]))

def band_priority(res: int, fraction: float, undecided: float) -> float:
    """The scheduler's priority (lower first) of a band's job: a pass of ``res``² pixels advanced
    to ``fraction`` of t_max, the band's share ``undecided`` (0 … 1) of pixels still undecided at
    its last answer (1 before it has one).  Coarse passes before full ones, earlier slices first,
    and within a slice the bands with the most work left first, so that the last slice's bands end
    together on all workers instead of one long band running alone at the end."""
    return res + 0.5 * fraction - _BAND_ORDER * min(1.0, max(0.0, undecided))


#: seconds a band that reached its slice quickly goes on into the next slices within one request
#: (a cheap tile is not asked for slice by slice, which would cost more in requests than in work)
QUICK_SLICE_SECONDS = 0.25

#: seconds the legend's overview (a coarse map of the whole plane, one shot) may integrate
OVERVIEW_SECONDS = 120.0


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
        return _error(503, f"the legend's overview took longer than {e.args[0]:g} s; lower t_max")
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
                 cache_bytes: int = 512 << 20, workers: int | None = None, log=None, state_bytes: int = 256 << 20,
                 state_disk_bytes: int | None = None):
        self.limits = limits
        self.devices = compute.resolve_devices(device)
        self.cache_dir = Path(cache_dir) if cache_dir else None
        if self.cache_dir is not None:
            try:
                self.cache_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise ParamError("--cache", f"cannot create {self.cache_dir}: {e.strerror or e}") from None
        self.scheduler = TileScheduler(self.devices, limits.max_queue, cache_bytes, workers)
        # unfinished tiles' states: spilled to the cache folder, or to a temporary one removed at shutdown
        self._state_tmp = None if self.cache_dir else tempfile.mkdtemp(prefix="dpwarp-explore-states-")
        self.states = StateStore(state_bytes, self.cache_dir / "states" if self.cache_dir else self._state_tmp,
                                 state_disk_bytes)
        # bands per tile: on the CPU a tile's rows are cut into bands that the cores advance side by side
        # (four per worker, so that unequal bands even out); a GPU takes a tile whole
        n_workers = sum(workers or default_workers(d) for d in self.devices)
        self.bands = 4 * n_workers if all(d == "cpu" for d in self.devices) else 1
        self._ahead: dict[tuple, set] = {}  # jobs queued ahead for a pass (dropped with its request)
        self._band_work: dict[tuple, dict] = {}  # a pass's bands: their share of undecided pixels, last seen
        self.pendulum_steps = 0  # integrated by the tiles' band jobs, each counted once (shared jobs too)
        self._steps_lock = threading.Lock()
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
        if self._state_tmp is not None:
            shutil.rmtree(self._state_tmp, ignore_errors=True)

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
            "slice_fractions": list(SLICE_FRACTIONS),
            "slice_seconds": lim.slice_seconds,
            "traj_t_max": lim.traj_t_max,
            "devices": [compute.describe_device(d) for d in self.devices],
        })

    # ---- compute ---------------------------------------------------------------------

    def _layer(self, request, allowed) -> Layer:
        check_keys(request.query, allowed)
        return parse_layer(request.query, self.limits)

    def _slice_times(self, t_max: float) -> list[float]:
        return [f * t_max for f in SLICE_FRACTIONS]

    async def _tile_data(self, layer: Layer, z: int, x: int, y: int, res: int, t: float | None = None,
                         ahead: bool = True, of: int | None = None):
        """The pass (z, x, y, res) advanced toward time ``t`` (default t_max) for at most
        ``--slice-seconds``: a :class:`~dpwarp.explore.compute.PassData`.  A finished pass comes
        from memory or the disk cache; a tile whose point mirror is the same map bit for bit
        is served from the mirror's pass (one of each pair is computed).  ``ahead``: work past
        ``t`` while the page draws (see :meth:`_advance`); off for a pass that the page asks
        for once (the coarse pass's first slice).  ``of``: the ``res``² picture is the first
        picture of the ``of``² pass, its pixels of every (of/res)-th row and column run ahead of
        the others (:meth:`_first_picture`): they cost the full pass nothing."""
        p = layer.params
        t = p.t_max if t is None else min(t, p.t_max)
        ck = layer.compute_key()
        cx, cy, mirrored = x, y, False
        partner = compute.mirror_partner(layer.kind, p, layer.options, z, x, y)
        if partner is not None and (partner[1], partner[0]) < (y, x):
            cx, cy, mirrored = partner[0], partner[1], True
        if of is not None:
            d = await self._first_picture(layer, ck, z, cx, cy, res, of, t)
        else:
            params = layer.tile_params(z, cx, cy, res)
            fkey = ("final", ck, z, cx, cy, res)
            d = await self._final(layer, fkey, params)
            if d is not None:
                d = dataclasses.replace(d, steps_now=0, seconds_now=0.0)  # nothing computed for this request
            else:
                d = await self._advance(layer, ck, z, cx, cy, params, t, ahead)
                if d.done:
                    self.scheduler.cache.put(fkey, d)
                    if self.cache_dir is not None:
                        await asyncio.get_running_loop().run_in_executor(
                            None, compute.save_final, self.cache_dir, layer.kind, params, layer.options, d)
        if mirrored:
            d = d.reflected()
        self.scheduler.cache.put(("tile", ck, z, x, y, res), d)  # as it stands: what the probe reads
        self.computed.append({"z": z, "x": x, "y": y, "res": res, "seconds": d.seconds_now, "steps": d.steps_now,
                              "device": d.device, "from_store": d.from_store, "t": d.t_reached, "done": d.done,
                              "undecided": d.undecided, "mirrored": d.mirrored, "at": time.time()})
        return d

    async def _advance(self, layer: Layer, ck, z: int, x: int, y: int, params, t: float, ahead: bool = True):
        """Every band of pass (z, x, y, params.res) advanced toward ``t`` (one scheduler job each,
        so that the workers share a tile); an unfinished band gets its next slice queued ahead
        (:meth:`TileScheduler.submit`; the same slice again when the limit stopped it short), so
        that no band waits for the page to ask again while its tile's other bands finish; when the
        request is cancelled (the tile left the view) the jobs queued ahead for the pass that
        nobody waits for are cancelled too.  Without ``ahead`` neither that nor the quick run into
        later slices happens."""
        res, t_max = params.res, params.t_max
        limit = self.limits.slice_seconds
        times = self._slice_times(t_max)
        kind, options = layer.kind, layer.options
        fkey = ("final", ck, z, x, y, res)

        pkey = (ck, z, x, y, res)
        weights = self._band_work.setdefault(pkey, {})

        def priority(tt, band):
            return band_priority(res, tt / t_max, weights.get(band.index, 1.0))

        def job(band, tt):
            skey = ("state", ck, z, x, y, res, band.index)

            def fn(device, cancel):
                final = self.scheduler.cache.get(fkey)
                if final is not None:  # finished by another request (work ahead, the mirror tile's): its rows
                    return compute.band_of_final(final, band, params.n_steps)
                with self._band_lease(skey, kind, params, options, band, device) as lease:
                    run = lease.state
                    target = run.target_step(tt)
                    steps, seconds = run.advance(target, cancel, limit)
                    for t_next in (u for u in times if u > tt and ahead):  # quick so far: on into the next slices
                        if run.finished or run.steps_done < target or seconds >= QUICK_SLICE_SECONDS:
                            break
                        target = run.target_step(t_next)
                        more, sec = run.advance(target, cancel, min(limit, QUICK_SLICE_SECONDS) - seconds)
                        steps, seconds = steps + more, seconds + sec
                    self._integrated(steps)
                    snap = run.snapshot(steps, seconds)
                    snap.target = target
                # (a finished band's state is kept until every band of the tile is: see below)
                return snap

            return ("band", ck, z, x, y, res, band.index, tt), fn

        async def one(band):
            key, fn = job(band, t)
            snap = await self.scheduler.run(key, priority(t, band), fn, cache=False)
            weights[band.index] = snap.undecided_fraction
            if ahead and not snap.finished:  # its next slice (the same one when the limit stopped it short)
                reached = snap.steps_done * params.h
                nxt = next((u for u in times if u > reached * (1 + 1e-9)), None)
                if nxt is not None:
                    k2, f2 = job(band, nxt)
                    if self.scheduler.submit(k2, priority(nxt, band), f2):
                        self._ahead.setdefault(pkey, set()).add(k2)
            return snap

        tile_bands = compute.bands(res, self.bands)
        try:
            parts = await asyncio.gather(*(one(b) for b in tile_bands))
        except asyncio.CancelledError:  # the page let the tile go: so does the work queued ahead for it
            self._band_work.pop(pkey, None)
            for k in self._ahead.pop(pkey, ()):
                self.scheduler.cancel_unwaited(k)
            raise
        ahead_keys = self._ahead.get(pkey)
        if ahead_keys:  # forget those that have run or been taken up by this request
            ahead_keys.difference_update([k for k in ahead_keys if k[-1] <= t])
        final = self.scheduler.cache.get(fkey)
        if final is not None:  # finished meanwhile by another request: that pass
            return dataclasses.replace(final, steps_now=sum(p.steps_now for p in parts),
                                       seconds_now=max(p.seconds_now for p in parts))
        d = compute.assemble(list(parts), params, parts[0].device)
        if d.done:
            # the tile is final: kept before its bands' states go, so that a request or a job queued ahead
            # that comes later is served from it (a band started again would integrate it all again);
            # the work still queued ahead for it is dropped
            self.scheduler.cache.put(fkey, d)
            self._band_work.pop(pkey, None)
            for k in self._ahead.pop(pkey, ()):
                self.scheduler.cancel_unwaited(k)
            loop = asyncio.get_running_loop()
            for b in tile_bands:
                await loop.run_in_executor(None, self.states.discard, ("state", ck, z, x, y, res, b.index))
        return d

    def _band_lease(self, skey, kind: str, params, options, band, device: str):
        """The state store's lease of a band's :class:`~dpwarp.explore.compute.TileRun` (created,
        or read back from its spilled file)."""
        return self.states.lease(skey, lambda: compute.TileRun(kind, params, options, band, device),
                                 lambda path, text: compute.TileRun.restore(path, text, kind, params, options, band,
                                                                            device))

    async def _final(self, layer: Layer, fkey, params):
        """The finished pass ``fkey`` (a tile of ``params``) from memory, or from the disk cache
        (then kept in memory too); None when it is not finished."""
        d = self.scheduler.cache.get(fkey)
        if d is None and self.cache_dir is not None:
            d = await asyncio.get_running_loop().run_in_executor(
                None, compute.load_final, self.cache_dir, layer.kind, params, layer.options)
            if d is not None:
                self.scheduler.cache.put(fkey, d)
        return d

    async def _first_picture(self, layer: Layer, ck, z: int, x: int, y: int, res: int, of: int, t: float):
        """The ``res``² first picture of pass (z, x, y, ``of``) advanced toward ``t`` for at most
        ``--slice-seconds``: its pixels of every k-th row and column (k = of/res,
        :func:`~dpwarp.explore.compute.sample_offset`), which run ahead of the others in the
        pass's own band states (:meth:`~dpwarp.explore.compute.TileRun.advance_first`), so the
        full pass later integrates each pixel once; from the finished pass when there is one."""
        sample = of // res
        fkey = ("final", ck, z, x, y, res, of)
        d = self.scheduler.cache.get(fkey)
        if d is not None:
            return dataclasses.replace(d, steps_now=0, seconds_now=0.0)
        params = layer.tile_params(z, x, y, of)
        full_key = ("final", ck, z, x, y, of)
        full = await self._final(layer, full_key, params)
        if full is not None:
            d = compute.first_of_pass(full, sample)
            self.scheduler.cache.put(fkey, d)
            return d
        kind, options, limit, t_max = layer.kind, layer.options, self.limits.slice_seconds, params.t_max

        def job(band):
            skey = ("state", ck, z, x, y, of, band.index)

            def fn(device, cancel):
                final = self.scheduler.cache.get(full_key)
                if final is not None:  # the pass finished meanwhile: its pixels
                    return compute.first_of_final(final, band, sample, params.n_steps)
                with self._band_lease(skey, kind, params, options, band, device) as lease:
                    run = lease.state
                    steps, seconds = run.advance_first(sample, run.target_step(t), cancel, limit)
                    self._integrated(steps)
                    return run.first_snapshot(sample, steps, seconds)

            return ("first", ck, z, x, y, of, band.index, t), fn

        async def one(band):
            key, fn = job(band)
            return await self.scheduler.run(key, band_priority(res, t / t_max, 1.0), fn, cache=False)

        tile_bands = [b for b in compute.bands(of, self.bands) if compute.first_pixels(b, sample)[2] is not None]
        parts = await asyncio.gather(*(one(b) for b in tile_bands))
        d = compute.assemble(list(parts), layer.tile_params(z, x, y, res), parts[0].device)
        if d.done:
            self.scheduler.cache.put(fkey, d)
        return d

    def _integrated(self, steps: int) -> None:
        with self._steps_lock:
            self.pendulum_steps += int(steps)

    async def _overview(self, layer: Layer):
        p = layer.params
        limit = OVERVIEW_SECONDS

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
        """One pass of a tile (``res``² pixels) as it stands after advancing toward time ``t``
        (time units, default t_max) for at most ``--slice-seconds``; its state is kept, so the
        next request continues where this one stopped.  The PNG marks undecided pixels (a flip
        or horizon map before its end) with a grey checkerboard; an FTLE or energy map shows its
        value so far.  Headers: ``X-Tile-Time`` the time every pixel has reached, ``X-Tile-T-Max``,
        ``X-Tile-Done`` 1 when the values are final, ``X-Tile-Undecided`` / ``X-Tile-Pixels``,
        ``X-Tile-Partial`` (decided, so_far, none), ``X-Tile-Shown`` 0 when a map without a
        partial meaning (trust) is not finished (the PNG is then not the map), ``X-Tile-Steps``
        / ``X-Tile-Seconds`` this request's pendulum-steps and seconds, ``X-Tile-Total-Steps``,
        ``X-Tile-Mirrored``, ``X-Tile-Device``.  ``ahead=0``: no work past ``t`` for this pass
        (the page's coarse pass, of which it draws the first slice only).  ``from=N``: the
        ``res``² picture is the first picture of the N² pass (its pixels of every (N/res)-th row
        and column, run ahead of the others: the page's coarse pass, at no cost to the full one)."""
        layer = self._layer(request, TILE_KEYS)
        z, x, y = self._tile_coords(request, layer)
        res = integer(request.query, "res", 1, self.limits.max_res, default=str(self.limits.tile_px))
        t = None
        if "t" in request.query:
            t = number(request.query, "t")
            if not t > 0:
                raise ParamError("t", f"must be a time > 0 (time units), got {t:g}")
        ahead = integer(request.query, "ahead", 0, 1, default="1") == 1
        of = None
        if "from" in request.query:
            of = integer(request.query, "from", 2, self.limits.max_res)
            if of % res or of // res < 2:
                raise ParamError("from", f"must be a multiple (2 or more) of res {res}, got {of}")
        sc = (await self._scale(request, layer))[0] if layer.render == "log" else None
        d = await self._tile_data(layer, z, x, y, res, t, ahead, of)
        png = compute.pass_png(layer.kind, d, sc, layer.render) if d.shown else compute.blank_png(res)
        headers = {"Cache-Control": "no-store", "X-Tile-Seconds": f"{d.seconds_now:.4f}",
                   "X-Tile-Steps": str(d.steps_now), "X-Tile-Total-Steps": str(d.steps), "X-Tile-Device": d.device,
                   "X-Tile-Time": repr(d.t_reached), "X-Tile-T-Max": repr(d.t_max), "X-Tile-Done": str(int(d.done)),
                   "X-Tile-Undecided": str(d.undecided), "X-Tile-Pixels": str(res * res),
                   "X-Tile-Partial": d.partial or "none", "X-Tile-Shown": str(int(d.shown)),
                   "X-Tile-Mirrored": str(int(d.mirrored))}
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
            if d is None or not d.shown:
                continue
            undecided = not d.done and int(d.status[row, col]) == 0 and d.partial != compute.PARTIAL_SO_FAR
            if undecided:  # not decided yet at this resolution: a coarser pass may have its value
                out["undecided_by"] = d.t_reached
                continue
            c1, c2 = pixel_center(layer.tile_params(z, x, y, res), row, col)
            v = float(d.values[row, col])
            out.update(theta1=c1, theta2=c2, value=v if math.isfinite(v) else None, status=int(d.status[row, col]),
                       res=res, pixel=2.0 * WORLD_HALF / ((1 << z) * res), final=d.done, t_reached=d.t_reached)
            break
        return web.json_response(out)

    def _cached(self, layer: Layer, z: int, x: int, y: int, res: int):
        """The computed tile (z, x, y) at ``res`` (a TileData) if it is in the cache, else None."""
        return self.scheduler.cache.get(("tile", layer.compute_key(), z, x, y, res))

    async def trajectory(self, request):
        layer = self._layer(request, LAYER_KEYS + ("theta1", "theta2", "lo", "hi", "z"))
        t1, t2 = self._theta(request)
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
        st = self.states
        return web.json_response({"pending": s.pending(), "running": s.running, "counts": dict(s.counts),
                                  "pendulum_steps": self.pendulum_steps,
                                  "cache_entries": len(s.cache), "cache_bytes": s.cache.nbytes,
                                  "states": {"in_memory": len(st), "bytes": st.nbytes, "files": st.files(),
                                             "disk_bytes": st.disk_bytes,
                                             "counts": dict(st.counts)},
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
