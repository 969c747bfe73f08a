"""The observer protocol: what a map watches along each pixel's run, as device hooks the driver
calls (:class:`ObserverHooks`), and the solver's clock that tells an observer the time of a
point inside a step (:class:`StepClock`).

The flip map's observer is in :mod:`~dpwarp.kernels.flip`, the sensitivity maps' in
:mod:`~dpwarp.kernels.sensitivity`; :mod:`~dpwarp.kernels.driver` runs them.
"""

import dataclasses
from typing import Any

import warp as wp

from .status import ACTIVE

@wp.func
def fixed_step_time(index: wp.int64, t0: wp.float64, h: Any, s: Any):
    """Time at fraction ``s`` of the fixed step number ``index`` (0-based) of length ``h``:
    ``(index + s) · h`` in float64, bitwise the same however the run is cut (``t0`` unused)."""
    return (wp.float64(index) + wp.float64(s)) * wp.float64(h)


@wp.func
def adaptive_step_time(index: wp.int64, t0: wp.float64, h: Any, s: Any):
    """Time at fraction ``s`` of an adaptive step of length ``h`` from ``t0``: ``t0 + s · h`` (float64)."""
    return t0 + wp.float64(s) * wp.float64(h)


@dataclasses.dataclass(frozen=True)
class StepClock:
    """What an observer knows of the solver's steps: ``time_at(index, t0, h, s)`` the time
    (float64) at fraction ``s`` of step ``index`` (from ``t0``, length ``h``), and
    ``dense_eval`` (None for fixed steps) the pair's :func:`~dpwarp.kernels.embedded.make_dense_eval`
    for the dense output ``F`` that ``resolve`` receives on an event step."""

    time_at: Any
    dense_eval: Any = None

    @property
    def adaptive(self) -> bool:
        return self.dense_eval is not None


FIXED_CLOCK = StepClock(fixed_step_time)


@dataclasses.dataclass(frozen=True)
class Observer:
    """What a map observes along each pixel's run (a value; subclasses define the device code).

    ``system`` (see :data:`~dpwarp.kernels.pixel_state.SYSTEMS`), ``nv`` float64 values per pixel, ``Params`` the
    ``@wp.struct`` of its parameters.  :meth:`build` (``clock``: a :class:`StepClock`)
    returns the device functions as :class:`ObserverHooks`::

        start(op, p, y0) -> (z, ov, status)        y0: vector(2n, float64), the pixel's start
        observe(op, ov, z0, z1, kv, h) -> (ov, code)   every accepted step (length h); cheap, branch-free
        resolve(op, ov, z0, z1, F, index, t0, h, code) -> (ov, code)   at an event (code != ACTIVE)
        period(op) -> int                          checkpoint every period steps (0: none)
        checkpoint(op, ov, z, index_end, last) -> (ov, z, code)
        finish(op, ov, z) -> (ov, status)          at the run's last step, still ACTIVE

    ``resolve`` gets the step ``z0 → z1`` (number ``index``, from time ``t0``, length ``h``)
    and, with an adaptive clock, ``F`` the pair's dense output of that step (for any event
    but ``NONFINITE``; with fixed steps ``F`` is a placeholder); its times are
    ``clock.time_at(index, t0, h, s)``.  ``resolve`` returns the pixel's status: the event's
    code, or ``ACTIVE`` where ``observe`` said :data:`~dpwarp.kernels.status.LOOK_INSIDE` and
    nothing happened after all (the pixel goes on as if there had been no event).
    ``observe`` and ``start`` are compiled per
    ``trig``; ``observe`` is inlined into the vectorised lane loop, so it must not branch
    around its result (use ``wp.where``).
    """

    name: str = ""

    system = "plain"
    nv = 1
    Params = None

    def build(self, model, scalar, trig: str, clock: StepClock) -> "ObserverHooks":
        raise NotImplementedError


@wp.func
def no_period(op: Any):
    """``period`` of an observer without checkpoints."""
    return int(0)


@wp.func
def no_checkpoint(op: Any, ov: Any, z: Any, index: wp.int64, last: bool):
    """``checkpoint`` that changes nothing."""
    return ov, z, ACTIVE


@wp.func
def no_event(op: Any, ov: Any, z0: Any, z1: Any, kv: Any, h: Any):
    """``observe`` of an observer that only acts at checkpoints."""
    return ov, ACTIVE


@wp.func
def no_resolve(op: Any, ov: Any, z0: Any, z1: Any, F: Any, index: wp.int64, t0: wp.float64, h: Any, code: int):
    """``resolve`` of an observer whose events carry no value."""
    return ov, code


@dataclasses.dataclass(frozen=True)
class ObserverHooks:
    """An observer's device functions, what :meth:`Observer.build` returns (signatures in
    :class:`Observer`).  :meth:`of` fills in the hooks of an observer that has no events
    (:func:`no_event`, :func:`no_resolve`) or no checkpoints (:func:`no_period`,
    :func:`no_checkpoint`)."""

    start: Any
    observe: Any
    resolve: Any
    period: Any
    checkpoint: Any
    finish: Any

    @classmethod
    def of(cls, start, finish, *, observe=no_event, resolve=no_resolve, period=no_period,
           checkpoint=no_checkpoint) -> "ObserverHooks":
        return cls(start, observe, resolve, period, checkpoint, finish)
