"""Flip-time maps: the time until either arm first passes the upright position."""

from __future__ import annotations

from .engine import run_map
from .kinds import mirror_refusal
from .map_jobs import SCALARS, FlipTile, flip_energy_bound, pendulum_params  # noqa: F401  (the flip map's pieces)
from .params import RunParams
from .result import MapResult


def compute_flip_map(params: RunParams, device: str | None = "auto", symmetry: bool = False, **kw) -> MapResult:
    """Flip-time map of ``params``: ``values[i, j]`` = flip time (time units) or NaN.

    The tile job is :class:`~dpwarp.map_jobs.FlipTile` (fixed steps, or an embedded pair's
    adaptive steps: the same driver).  ``symmetry``: compute one half and mirror the other
    where :func:`dpwarp.kinds.mirror_refusal` finds none (the same map bit for bit; the
    result's ``mirrored`` says whether it was).  Keyword arguments go to
    :func:`dpwarp.engine.run_map` (tile_size, progress, workers …).
    """
    mirror = symmetry and mirror_refusal("flip", params) is None
    return MapResult.of(run_map(params, FlipTile, device, description="flip map", mirror=mirror, **kw))
