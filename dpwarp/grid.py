"""The (θ1, θ2) pixel grid and its tiles.

Convention (every map and image of dpwarp): image column ``j`` ↦ θ1 increasing
left to right, row ``i`` ↦ θ2 decreasing top to bottom (row 0 is the largest θ2),
values at pixel centres.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .kernels.grid import TileGrid
from .params import RunParams, res_dims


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


def tiles(res: int | tuple[int, int], tile_size: int) -> list[Tile]:
    """Cover an image of ``res`` (N: N × N; (W, H): W columns, H rows) with tiles of at most
    ``tile_size`` × ``tile_size``, row-major."""
    if tile_size < 1:
        raise ValueError("tile_size must be at least 1")
    width, height = res_dims(res)
    out = []
    for r0 in range(0, height, tile_size):
        for c0 in range(0, width, tile_size):
            out.append(Tile(len(out), r0, c0, min(tile_size, height - r0), min(tile_size, width - c0)))
    return out


def pixel_size(params: RunParams) -> tuple[float, float]:
    """Pixel pitch ``(dθ1, dθ2)`` in radians: ``2 span1 / width``, ``2 span2 / height``."""
    return (2.0 * params.span1 / params.width, 2.0 * params.span2 / params.height)


def axes(params: RunParams) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre angles: ``theta1[j]`` for the ``width`` W columns and ``theta2[i]`` for the
    ``height`` H rows (radians, float64 (W,) and (H,)): ``center1 + (j − (W − 1)/2) dθ1`` and
    ``center2 − (i − (H − 1)/2) dθ2``."""
    d1, d2 = pixel_size(params)
    return params.center1 + _offsets(params.width) * d1, params.center2 - _offsets(params.height) * d2


def _offsets(n: int) -> np.ndarray:
    """Pixel centres of ``n`` pixels counted from the middle (float64 (n,): half-integers for even ``n``)."""
    return np.arange(n, dtype=np.float64) - 0.5 * (n - 1)


def tile_grid(params: RunParams, tile: Tile) -> TileGrid:
    """The device-side description of ``tile``'s pixel centres and initial velocities."""
    d1, d2 = pixel_size(params)
    g = TileGrid()
    g.center1 = params.center1
    g.center2 = params.center2
    g.col_offset = tile.col0 - 0.5 * (params.width - 1)
    g.row_offset = tile.row0 - 0.5 * (params.height - 1)
    g.dtheta1 = d1
    g.dtheta2 = d2
    g.omega1 = params.omega1
    g.omega2 = params.omega2
    return g


# --- the point mirror (θ1, θ2) → (−θ1, −θ2) ----------------------------------------------


def mirror_tiles(res: int | tuple[int, int], tile_size: int) -> list[Tile]:
    """The tiles of a mirrored run of an image of ``res`` (N × N, or (W, H): W columns, H rows):
    the top ``H // 2`` rows in bands of at most ``tile_size`` rows, and for odd ``H`` the
    middle row (its own mirror, computed whole) as a last band of one row; columns as
    :func:`tiles`, row-major.  Row ``i`` of the rest of the image is row ``H − 1 − i`` of these,
    its ``W`` columns reversed (:func:`mirrored_rows`)."""
    if tile_size < 1:
        raise ValueError("tile_size must be at least 1")
    width, height = res_dims(res)
    out = []
    bands = [(r0, min(tile_size, height // 2 - r0)) for r0 in range(0, height // 2, tile_size)]
    if height % 2:
        bands.append((height // 2, 1))
    for r0, rows in bands:
        for c0 in range(0, width, tile_size):
            out.append(Tile(len(out), r0, c0, rows, min(tile_size, width - c0)))
    return out


def mirrored_rows(res: int | tuple[int, int]) -> int:
    """How many rows of an image of ``res`` (N × N or (W, H)) a mirrored run fills by
    reflection (``H // 2``)."""
    return res_dims(res)[1] // 2


def mirror_weight(res: int | tuple[int, int], tile: Tile) -> int:
    """Pixels of the full image one pixel of ``tile`` of a mirrored run stands for: 2, or 1 in
    the middle row of an odd height ``H`` (its own mirror)."""
    return 1 if tile.row0 >= res_dims(res)[1] // 2 else 2


def mirror_refusal(params: RunParams) -> str | None:
    """Why the pixel grid of ``params`` is not point-symmetric bit for bit, or None when it is.

    A mirrored pixel ``(H − 1 − i, W − 1 − j)`` must start at exactly ``(−θ1, −θ2, −ω1,
    −ω2)`` of pixel ``(i, j)`` (and, for more links, the negated angles of the coordinates
    the plane does not sweep: only zero ones can be) for the reflection of the dynamics to
    give its value.  This
    evaluates the device's own formula (:func:`dpwarp.kernels.grid.initial_state`: float64
    ``center + (offset + c) · dθ``, then rounded to the run's precision) for every row and
    column and compares the bits, rather than trusting the window's numbers."""
    if params.omega1 != 0.0 or params.omega2 != 0.0:
        return (f"the start velocities ({params.omega1:g}, {params.omega2:g}) are not zero: the mirrored start "
                "would need the opposite velocities")
    if not params.system.chain:
        return (f"{params.model} is a system from its own Lagrangian, whose symmetry under (theta, omega) -> "
                "(-theta, -omega) is not known")
    if params.fixed:
        return (f"the fixed start angles {', '.join(f'{a:g}' for a in params.fixed)} are not zero: the mirrored start "
                "would need them negated")
    if params.center1 != 0.0 or params.center2 != 0.0:
        return f"the window is centred on ({params.center1:g}, {params.center2:g}), not on (0, 0)"
    d1, d2 = pixel_size(params)
    cast = np.float32 if params.precision == "float32" else np.float64
    th1 = (params.center1 + _offsets(params.width) * d1).astype(cast)
    th2 = (params.center2 - _offsets(params.height) * d2).astype(cast)
    for name, th in (("theta1", th1), ("theta2", th2)):
        if not np.array_equal(th[::-1], -th):
            return f"the {name} pixel centres are not exact negatives of their mirrors"
    return None
