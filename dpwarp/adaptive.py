"""Flip-time maps with adaptive steps: every pendulum has its own step size (embedded pairs).

:class:`AdaptiveFlipTile` is a tile job of :mod:`dpwarp.engine` (the same protocol as
:class:`~dpwarp.flipmap.FlipTile`): ``step(n)`` advances every unfinished pixel by whole
accepted steps until its clock passes the end of the next ``n`` progress segments of
``t_max / n_steps`` (``--dt``: progress and launch granularity only, not a step).  A pixel's steps never depend on where a launch ends (the kernels keep
the whole controller state per pixel), so the map is the same under any tiling, launch
size or resume.  See :mod:`dpwarp.kernels.adaptive` and :mod:`dpwarp.kernels.embedded`.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .engine import TileResult
from .grid import Tile, tile_grid
from .kernels.adaptive import AdaptiveClock, make_adaptive_flip_kernels
from .kernels.embedded import EMBEDDED
from .kernels.models import MODELS
from .kernels.status import Status
from .params import RunParams

SCALARS = {"float32": wp.float32, "float64": wp.float64}

def is_adaptive(params: RunParams) -> bool:
    return params.integrator in EMBEDDED


def step_control(params: RunParams, rtol: float | None = None):
    """The kernels' :class:`~dpwarp.kernels.embedded.StepControl` of ``params`` (``rtol`` overrides).

    ``h_min`` is ``1e-12 · t_max``, ``h_max`` is ``t_max``: steps are set by the tolerances only.
    """
    pair = EMBEDDED[params.integrator]
    return pair.control(params.rtol if rtol is None else rtol, params.atol, 1e-12 * params.t_max, params.t_max)


class AdaptiveFlipTile:
    """One tile of an adaptive flip-time map on one device.

    Arrays (rows, cols): ``y``/``f`` state and its slope, vector(4, precision); ``clock``
    (:class:`~dpwarp.kernels.adaptive.AdaptiveClock`: t, h, err_prev float64, accepted,
    rejected int32); ``status`` int32; ``t_flip`` float64 (time units).
    ``rtol`` overrides ``params.rtol`` (the trust map's second run); ``lanes``: CPU pixels per
    thread (default :func:`~dpwarp.kernels.adaptive.default_lanes`; the map does not depend on it).
    """

    def __init__(self, params: RunParams, tile: Tile, device: str, rtol: float | None = None,
                 lanes: int | None = None):
        from .flipmap import flip_energy_bound, pendulum_params

        self.params = params
        self.tile = tile
        self.device = device
        self.pair = EMBEDDED[params.integrator]
        self.scalar = SCALARS[params.precision]
        cuda = wp.get_device(device).is_cuda
        self.start_kernel, self.advance_kernel = make_adaptive_flip_kernels(
            MODELS[params.model], self.pair, self.scalar, cuda, lanes)
        shape = (tile.rows, tile.cols)
        vec = wp.types.vector(4, self.scalar)
        self.y = wp.empty(shape, dtype=vec, device=device)
        self.f = wp.empty(shape, dtype=vec, device=device)
        self.clock = AdaptiveClock()
        self.clock.t = wp.empty(shape, dtype=wp.float64, device=device)
        self.clock.h = wp.empty(shape, dtype=wp.float64, device=device)
        self.clock.err_prev = wp.empty(shape, dtype=wp.float64, device=device)
        self.clock.accepted = wp.empty(shape, dtype=wp.int32, device=device)
        self.clock.rejected = wp.empty(shape, dtype=wp.int32, device=device)
        self.status = wp.empty(shape, dtype=wp.int32, device=device)
        self.t_flip = wp.empty(shape, dtype=wp.float64, device=device)
        self.active = wp.zeros(1, dtype=wp.int32, device=device)
        self.p = pendulum_params(params)
        self.ctl = step_control(params, rtol)
        self.e_flip = flip_energy_bound(params)
        self.n_total = params.n_steps
        self._seg = 0

    @property
    def steps_done(self) -> int:
        return self._seg

    def start(self) -> None:
        wp.launch(
            self.start_kernel, dim=(self.tile.rows, self.tile.cols),
            inputs=[tile_grid(self.params, self.tile), self.p, self.ctl, self.e_flip, float(self.params.t_max)],
            outputs=[self.y, self.f, self.clock, self.status, self.t_flip], device=self.device,
        )
        self._seg = 0

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._seg))
        self._seg += n
        t_max = float(self.params.t_max)
        t_seg = t_max if self._seg >= self.n_total else t_max * self._seg / self.n_total
        self.active.zero_()
        wp.launch(
            self.advance_kernel, dim=(self.tile.rows, self.tile.cols),
            inputs=[self.p, self.ctl, t_seg, t_max],
            outputs=[self.y, self.f, self.clock, self.status, self.t_flip, self.active], device=self.device,
        )
        return int(self.active.numpy()[0])

    def result(self) -> TileResult:
        status = self.status.numpy()
        t = self.t_flip.numpy()
        acc = int(self.clock.accepted.numpy().astype(np.int64).sum())
        rej = int(self.clock.rejected.numpy().astype(np.int64).sum())
        started = int((status != Status.LOW_ENERGY).sum())
        flipped = int((status == Status.FLIPPED).sum())
        # f(y0) and the initial-step probe per integrated pixel, the FSAL pair's evaluations per
        # attempted step, the extra dense-output stages once per flip
        rhs = 2 * started + self.pair.rhs_per_step * (acc + rej) + self.pair.dense_evaluations * flipped
        return TileResult(np.where(status == Status.FLIPPED, t, np.nan), status, acc, rejected=rej, rhs_evaluations=rhs)


class AdaptiveTrustTile:
    """Numerical trust of an adaptive flip map: run A (the map's ``rtol``) against run B (``rtol/10``,
    or ``trust_ref="fp64"``: float64 at the same ``rtol``), per pixel; same codes as the fixed-step
    trust map: both flip within ``trust_tol`` → ``TRUSTED`` (value |t_A − t_B|), both flip
    farther apart → ``UNTRUSTED``, neither by t_max → ``TRUSTED_NO_FLIP``, only one →
    ``UNTRUSTED_ONE_FLIP``; ``LOW_ENERGY`` as in the flip map, ``STEP_LIMIT`` where either
    run hit the minimum step.  Both runs are the flip map's own adaptive tile jobs."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options=None):
        from .maps import MapOptions

        self.options = options or MapOptions()
        if self.options.trust_on != "flip":
            from .params import ParamError

            raise ParamError("--trust-on", "adaptive integrators judge flip times (--trust-on flip)")
        self.a = AdaptiveFlipTile(params, tile, device)
        if self.options.trust_ref == "fp64":
            self.b = AdaptiveFlipTile(params.replace(precision="float64"), tile, device)
        else:
            self.b = AdaptiveFlipTile(params, tile, device, rtol=params.rtol / 10)
        self.params = params
        self.n_total = self.a.n_total

    @property
    def steps_done(self) -> int:
        return self.a.steps_done

    def start(self) -> None:
        self.a.start()
        self.b.start()

    def step(self, n: int) -> int:
        return self.a.step(n) + self.b.step(n)

    def result(self) -> TileResult:
        from .kernels.status import MapStatus

        ra, rb = self.a.result(), self.b.result()
        sa, sb = ra.status, rb.status
        fa, fb = sa == Status.FLIPPED, sb == Status.FLIPPED
        diff = np.abs(ra.values - rb.values)
        st = np.full(sa.shape, int(MapStatus.UNTRUSTED_ONE_FLIP), dtype=np.int32)
        st[fa & fb] = np.where(diff[fa & fb] <= self.options.trust_tol, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
        st[(sa == Status.NO_FLIP) & (sb == Status.NO_FLIP)] = int(MapStatus.TRUSTED_NO_FLIP)
        st[(sa == Status.STEP_LIMIT) | (sb == Status.STEP_LIMIT)] = int(Status.STEP_LIMIT)
        st[sa == Status.LOW_ENERGY] = int(Status.LOW_ENERGY)
        values = np.where(fa & fb, diff, np.nan)
        return TileResult(values, st, ra.steps + rb.steps, rejected=ra.rejected + rb.rejected,
                          rhs_evaluations=ra.rhs_evaluations + rb.rhs_evaluations)
