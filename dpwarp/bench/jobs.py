"""Tile jobs for the engine (:func:`dpwarp.engine.run_map`) that the benchmark drives.

``FixedTile``: every pixel of the tile advances exactly ``n_steps`` steps (no test, no
exit): the pure integration throughput through the real engine (tiles, one worker
thread per CPU core or one per CUDA device, launches sized to ~0.25 s).
``OptionFlipTile``: :class:`dpwarp.flipmap.FlipTile` with kernel options (fast math,
trig, layout, lanes, refill) — the real flip map, early exit and energy skip as configured.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..tile_job import TileResult
from ..flipmap import FlipTile
from ..grid import Tile
from ..kernels.fixed import make_fixed_kernel
from ..kernels.options import KernelOptions
from ..kernels.models import MODELS
from ..kernels.solvers import SOLVERS
from ..params import RunParams


class FixedTile:
    """One tile integrated for exactly ``params.n_steps`` steps; ``values`` = final θ1 (rad)."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options: dict | None = None):
        self.params, self.tile, self.device = params, tile, device
        self._start = FlipTile(params.replace(energy_skip=False), tile, device)
        self.scalar = self._start.scalar
        model, integ = MODELS[params.model], SOLVERS[params.integrator]
        self.kernel = make_fixed_kernel(model, integ, self.scalar, device=device, **(options or {}))
        self.y = self._start.state.z
        self.p = self._start.sa.params
        self.n_total = params.n_steps
        self.launch_seconds = None
        self._done = 0

    @property
    def steps_done(self) -> int:
        return self._done

    def start(self) -> None:
        self._start.start()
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
    """:class:`~dpwarp.flipmap.FlipTile` whose kernels are built with ``options`` (a dict of
    :class:`~dpwarp.kernels.options.KernelOptions` fields)."""

    def __init__(self, params: RunParams, tile: Tile, device: str, options: dict | None = None):
        super().__init__(params, tile, device, KernelOptions(**(options or {})))


def factory(cls, options: dict | None):
    """A ``job_factory(params, tile, device)`` for :func:`~dpwarp.engine.run_map`."""

    def make(params, tile, device):
        return cls(params, tile, device, options)

    return make
