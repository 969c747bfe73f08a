"""The (θ1, θ2) pixel grid and its tiles.

Convention (every map and image of dpwarp): image column ``j`` ↦ θ1 increasing
left to right, row ``i`` ↦ θ2 decreasing top to bottom (row 0 is the largest θ2),
values at pixel centres.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .kernels.grid import TileGrid
from .params import RunParams


@dataclasses.dataclass(frozen=True)
class Tile:
    """A rectangle of the full image: rows ``row0 … row0+rows−1``, columns ``col0 … col0+cols−1``."""

    index: int
    row0: int
    col0: int
    rows: int
    cols: int

    @property
    def pixels(self) -> int:
        return self.rows * self.cols

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.row0, self.row0 + self.rows), slice(self.col0, self.col0 + self.cols)


def tiles(res: int, tile_size: int) -> list[Tile]:
    """Cover a ``res`` × ``res`` image with tiles of at most ``tile_size`` × ``tile_size``, row-major."""
    if tile_size < 1:
        raise ValueError("tile_size must be at least 1")
    out = []
    for r0 in range(0, res, tile_size):
        for c0 in range(0, res, tile_size):
            out.append(Tile(len(out), r0, c0, min(tile_size, res - r0), min(tile_size, res - c0)))
    return out


def pixel_size(params: RunParams) -> tuple[float, float]:
    """Pixel pitch ``(dθ1, dθ2)`` in radians."""
    return (2.0 * params.span1 / params.res, 2.0 * params.span2 / params.res)


def axes(params: RunParams) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre angles: ``theta1[j]`` for columns and ``theta2[i]`` for rows (radians, float64)."""
    d1, d2 = pixel_size(params)
    k = np.arange(params.res, dtype=np.float64) - 0.5 * (params.res - 1)
    return params.center1 + k * d1, params.center2 - k * d2


def tile_grid(params: RunParams, tile: Tile) -> TileGrid:
    """The device-side description of ``tile``'s pixel centres and initial velocities."""
    d1, d2 = pixel_size(params)
    g = TileGrid()
    g.center1 = params.center1
    g.center2 = params.center2
    g.col_offset = tile.col0 - 0.5 * (params.res - 1)
    g.row_offset = tile.row0 - 0.5 * (params.res - 1)
    g.dtheta1 = d1
    g.dtheta2 = d2
    g.omega1 = params.omega1
    g.omega2 = params.omega2
    return g
