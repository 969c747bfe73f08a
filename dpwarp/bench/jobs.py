"""Tile jobs for the engine (:func:`dpwarp.engine.run_map`) that the benchmark drives.

``FixedTile``: every pixel of the tile advances exactly ``n_steps`` steps (no test, no
exit): the pure integration throughput through the real engine (tiles, one worker
thread per CPU core or one per CUDA device, launches sized to ~0.25 s).
``OptionFlipTile``: :class:`dpwarp.flipmap.FlipTile` with kernel options (fast math,
trig, layout, lanes) — the real flip map, early exit and energy skip as configured.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..engine import TileResult
from ..flipmap import SCALARS, FlipTile, pendulum_params
from ..grid import Tile, tile_grid
from ..kernels.flip import make_fixed_kernel, make_flip_kernels
from ..kernels.integrators import INTEGRATORS
from ..kernels.models import MODELS
from ..params import RunParams


class FixedTile:
    """One tile integrated for exactly ``params.n_steps`` steps; ``values`` = final θ1 (rad)."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options: dict | None = None):
        self.params, self.tile, self.device = params, tile, device
        self.scalar = SCALARS[params.precision]
        model, integ = MODELS[params.model], INTEGRATORS[params.integrator]
        self.start_kernel, _ = make_flip_kernels(model, integ, self.scalar)
        self.kernel = make_fixed_kernel(model, integ, self.scalar, **(options or {}))
        shape = (tile.rows, tile.cols)
        self.y = wp.empty(shape, dtype=wp.types.vector(4, self.scalar), device=device)
        self._status = wp.empty(shape, dtype=wp.int32, device=device)
        self._t = wp.empty(shape, dtype=wp.float64, device=device)
        self._steps = wp.empty(shape, dtype=wp.int32, device=device)
        self.p = pendulum_params(params)
        self.n_total = params.n_steps
        self._done = 0

    @property
    def steps_done(self) -> int:
        return self._done

    def start(self) -> None:
        wp.launch(self.start_kernel, dim=self.y.shape,
                  inputs=[tile_grid(self.params, self.tile), self.p, float("-inf")],
                  outputs=[self.y, self._status, self._t, self._steps], device=self.device)
        self._done = 0

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._done))
        wp.launch(self.kernel, dim=self.y.shape, inputs=[self.p, self.scalar(self.params.h), n, self.y], device=self.device)
        wp.synchronize_device(self.device)
        self._done += n
        return self.tile.pixels if self._done < self.n_total else 0

    def result(self) -> TileResult:
        values = self.y.numpy()[..., 0].astype(np.float64)
        return TileResult(values, np.zeros(values.shape, dtype=np.int32), self.tile.pixels * self._done)


class OptionFlipTile(FlipTile):
    """:class:`~dpwarp.flipmap.FlipTile` whose kernels are built with ``options``."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options: dict | None = None):
        super().__init__(params, tile, device)
        if options:
            self.start_kernel, self.advance_kernel = make_flip_kernels(
                MODELS[params.model], INTEGRATORS[params.integrator], self.scalar, **options
            )


def factory(cls, options: dict | None):
    """A ``job_factory(params, tile, device)`` for :func:`~dpwarp.engine.run_map`."""

    def make(params, tile, device):
        return cls(params, tile, device, options)

    return make
