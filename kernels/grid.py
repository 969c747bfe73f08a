"""Device-side pixel ↦ initial state mapping shared by every map kernel."""

from typing import Any

import warp as wp


@wp.struct
class TileGrid:
    """Where a tile's pixels sit in the (θ1, θ2) plane (radians, float64).

    Pixel ``(r, c)`` of the tile (row r, column c) has its centre at
    ``θ1 = center1 + (col_offset + c) · dtheta1`` and
    ``θ2 = center2 − (row_offset + r) · dtheta2`` (row 0 is the largest θ2), where
    the offsets count pixels from the image centre (half-integers for even sizes).
    Mirror pixels of a centred window therefore get exactly opposite angles.
    ``omega1``/``omega2`` are the initial angular velocities of every pixel
    (radians per time unit).
    """

    center1: wp.float64
    center2: wp.float64
    col_offset: wp.float64
    row_offset: wp.float64
    dtheta1: wp.float64
    dtheta2: wp.float64
    omega1: wp.float64
    omega2: wp.float64


@wp.func
def initial_state(grid: TileGrid, r: int, c: int, like: Any):
    """Initial ``(θ1, θ2, ω1, ω2)`` of tile pixel ``(r, c)`` as a vector of ``like``'s scalar type."""
    th1 = grid.center1 + (grid.col_offset + wp.float64(c)) * grid.dtheta1
    th2 = grid.center2 - (grid.row_offset + wp.float64(r)) * grid.dtheta2
    return wp.vector(type(like)(th1), type(like)(th2), type(like)(grid.omega1), type(like)(grid.omega2))
