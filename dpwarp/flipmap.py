"""Flip-time maps: the time until either arm first passes the upright position."""

from __future__ import annotations

import numpy as np
import warp as wp

from .engine import MapResult, TileResult, run_map
from .grid import Tile, tile_grid
from .kernels.flip import make_flip_kernels
from .kernels.integrators import INTEGRATORS
from .kernels.models import MODELS, PendulumParams
from .kernels.status import Status
from .params import RunParams

SCALARS = {"float32": wp.float32, "float64": wp.float64}


def pendulum_params(params: RunParams) -> PendulumParams:
    """The device struct of ``params``' physical constants, in integration units."""
    p = PendulumParams()
    p.m1, p.m2, p.l1, p.l2, p.g = params.physical_constants()
    return p


def flip_energy_bound(params: RunParams) -> float:
    """Energy below which no start can flip (integration units); −inf when the skip is off.

    A relative margin of 1e-12 keeps the test conservative against rounding in E(0).
    """
    if not params.energy_skip:
        return float("-inf")
    e = MODELS[params.model].flip_energy(*params.physical_constants())
    _, _, _, d, ee = MODELS[params.model].host_coefficients(*params.physical_constants())
    return e - 1e-12 * (abs(d) + abs(ee))


class FlipTile:
    """One tile of a flip-time map on one device.

    Arrays (rows, cols): ``y`` state vector(4, precision), ``status`` int32,
    ``t_flip`` float64 (time units), ``steps`` int32 steps taken per pixel.
    """

    def __init__(self, params: RunParams, tile: Tile, device: str):
        self.params = params
        self.tile = tile
        self.device = device
        self.scalar = SCALARS[params.precision]
        self.start_kernel, self.advance_kernel = make_flip_kernels(
            MODELS[params.model], INTEGRATORS[params.integrator], self.scalar, fast_math=params.fast_math
        )
        shape = (tile.rows, tile.cols)
        vec = wp.types.vector(4, self.scalar)
        self.y = wp.empty(shape, dtype=vec, device=device)
        self.status = wp.empty(shape, dtype=wp.int32, device=device)
        self.t_flip = wp.empty(shape, dtype=wp.float64, device=device)
        self.steps = wp.empty(shape, dtype=wp.int32, device=device)
        self.active = wp.zeros(1, dtype=wp.int32, device=device)
        self.p = pendulum_params(params)
        self.n_total = params.n_steps
        self._step0 = 0

    @property
    def steps_done(self) -> int:
        return self._step0

    def start(self) -> None:
        wp.launch(
            self.start_kernel,
            dim=(self.tile.rows, self.tile.cols),
            inputs=[tile_grid(self.params, self.tile), self.p, flip_energy_bound(self.params)],
            outputs=[self.y, self.status, self.t_flip, self.steps],
            device=self.device,
        )
        self._step0 = 0

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._step0))
        self.active.zero_()
        wp.launch(
            self.advance_kernel,
            dim=(self.tile.rows, self.tile.cols),
            inputs=[self.p, self.scalar(self.params.h), self._step0, n, self.n_total],
            outputs=[self.y, self.status, self.t_flip, self.steps, self.active],
            device=self.device,
        )
        self._step0 += n
        return int(self.active.numpy()[0])

    def result(self) -> TileResult:
        status = self.status.numpy()
        t = self.t_flip.numpy()
        values = np.where(status == Status.FLIPPED, t, np.nan)
        return TileResult(values, status, int(self.steps.numpy().astype(np.int64).sum()))


def flip_job(params: RunParams, tile: Tile, device: str):
    """The flip-map tile job of ``params``: :class:`FlipTile` (fixed step) or, for an
    embedded pair, :class:`~dpwarp.adaptive.AdaptiveFlipTile` (adaptive steps)."""
    from .adaptive import AdaptiveFlipTile, is_adaptive

    return AdaptiveFlipTile(params, tile, device) if is_adaptive(params) else FlipTile(params, tile, device)


def compute_flip_map(params: RunParams, device: str | None = "auto", **kw) -> MapResult:
    """Flip-time map of ``params``: ``values[i, j]`` = flip time (time units) or NaN.

    Keyword arguments go to :func:`dpwarp.engine.run_map` (tile_size, progress, workers …).
    """
    return run_map(params, flip_job, device, description="flip map", **kw)
