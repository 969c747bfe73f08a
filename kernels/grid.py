"""Device-side pixel ↦ initial state mapping shared by every map kernel."""

import functools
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


@functools.lru_cache(maxsize=None)
def start_plane(dim: int):
    """``StartPlane`` struct of a model with ``dim`` = 2n > 4: where the map's plane lies in its
    state space.  ``base`` vector(dim, float64): the start of every pixel (radians, radians per
    time unit); ``axis1``, ``axis2`` int32: the coordinates (0-based) the tile's grid sweeps as
    its θ1 and θ2 (their velocities are the grid's ω1, ω2)."""
    name = f"StartPlane_{dim}"
    fields = {"base": wp.types.vector(dim, wp.float64), "axis1": wp.int32, "axis2": wp.int32}
    return wp.struct(type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": name}))


@functools.lru_cache(maxsize=None)
def plane_state_of(dim: int):
    """``@wp.func plane_state(plane, grid, r, c)``: the start (vector(dim), float64) of tile
    pixel ``(r, c)`` on ``plane`` (a :func:`start_plane`): the plane's base state with the
    pixel's two angles and velocities (:func:`initial_state`) in the plane's coordinates."""
    n = dim // 2

    @wp.func
    def plane_state(plane: Any, grid: TileGrid, r: int, c: int):
        g = initial_state(grid, r, c, wp.float64(0.0))
        y0 = plane.base
        y0[plane.axis1] = g[0]
        y0[plane.axis2] = g[1]
        y0[wp.static(n) + plane.axis1] = g[2]
        y0[wp.static(n) + plane.axis2] = g[3]
        return y0

    return plane_state
