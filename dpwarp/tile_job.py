"""The tile-job protocol: what the engine asks of a job that owns one tile's state on one device.

A *tile job* (like the small classes of Warp's examples: arrays in ``__init__``, a
``step()``) exposes:

``start()``             fill the initial states;
``step(n) -> int``      advance every unfinished pixel by at most ``n`` steps, return
                        how many pixels are still unfinished (this synchronises);
``steps_done -> int``   global steps already taken by the tile (0 … ``n_total``);
``result() -> TileResult``.

The map kinds' jobs are in :mod:`dpwarp.map_jobs`; :mod:`dpwarp.engine` runs them.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np

from .grid import Tile
from .params import RunParams


@dataclasses.dataclass
class TileResult:
    """One tile's maps: ``values`` float64 (rows, cols), ``status`` int32 (rows, cols)
    with :class:`~dpwarp.kernels.status.Status` codes, ``steps`` = pendulum-steps taken
    (accepted steps of an adaptive run; ``rejected`` its rejected steps and
    ``rhs_evaluations`` its right-hand-side evaluations, 0 for fixed steps)."""

    values: np.ndarray
    status: np.ndarray
    steps: int
    rejected: int = 0
    rhs_evaluations: int = 0


class TileJob(Protocol):
    n_total: int
    #: seconds the job's launches should take, if it wants shorter ones than the engine's
    #: ``launch_seconds`` (a refilling CUDA launch: see ``map_jobs.REFILL_LAUNCH_SECONDS``); None: no wish
    launch_seconds: float | None

    def start(self) -> None: ...

    def step(self, n: int) -> int: ...

    @property
    def steps_done(self) -> int: ...

    def result(self) -> TileResult: ...


JobFactory = Callable[[RunParams, Tile, str], TileJob]
