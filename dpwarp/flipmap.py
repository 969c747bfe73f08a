"""Flip-time maps: the time until either arm first passes the upright position."""

from __future__ import annotations

from .engine import MapResult, run_map
from .grid import Tile
from .map_jobs import SCALARS, FlipTile, flip_energy_bound, pendulum_params  # noqa: F401  (the flip map's pieces)
from .params import RunParams


def flip_job(params: RunParams, tile: Tile, device: str, **kw):
    """The flip-map tile job of ``params``: :class:`FlipTile` (fixed steps, or an embedded
    pair's adaptive steps: the same driver)."""
    return FlipTile(params, tile, device, **kw)


def compute_flip_map(params: RunParams, device: str | None = "auto", **kw) -> MapResult:
    """Flip-time map of ``params``: ``values[i, j]`` = flip time (time units) or NaN.

    Keyword arguments go to :func:`dpwarp.engine.run_map` (tile_size, progress, workers …).
    """
    return run_map(params, flip_job, device, description="flip map", **kw)
