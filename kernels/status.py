"""Named per-pixel status codes, kept in a separate int32 array beside every map.

Maps never mix sentinels into their values: a pixel's number means what the map
says only where its status says so.
"""

import enum

import warp as wp


class Status(enum.IntEnum):
    ACTIVE = 0  #: still being integrated
    FLIPPED = 1  #: an arm passed the upright position; the map holds the time
    LOW_ENERGY = 2  #: energy below the flip bound: can never flip, not integrated
    NO_FLIP = 3  #: integrated to t_max without a flip
    NONFINITE = 4  #: the state became NaN/inf (step too large for this start)
    STEP_LIMIT = 12  #: adaptive step fell below its minimum: the tolerance cannot be met


ACTIVE = wp.constant(int(Status.ACTIVE))
FLIPPED = wp.constant(int(Status.FLIPPED))
LOW_ENERGY = wp.constant(int(Status.LOW_ENERGY))
NO_FLIP = wp.constant(int(Status.NO_FLIP))
NONFINITE = wp.constant(int(Status.NONFINITE))
STEP_LIMIT = wp.constant(int(Status.STEP_LIMIT))
#: an observer's event code that is never a status: something may happen inside the step (an
#: angle's velocity changes sign near ±π); its ``resolve`` looks and returns the status
LOOK_INSIDE = wp.constant(-1)


class MapStatus(enum.IntEnum):
    """Status codes of the sensitivity maps (numbered after :class:`Status`, so one int32
    status array can hold any map's codes)."""

    DONE = 5  #: integrated to t_max; the value is valid (ftle, energy)
    SEPARATED = 6  #: horizon: the twin separated by more than tol; the value is that time
    NOT_SEPARATED = 7  #: horizon: still within tol at t_max; value NaN
    TRUSTED = 8  #: trust: both runs agree within tol; the value is their difference
    TRUSTED_NO_FLIP = 9  #: trust (flip): neither run flipped within t_max; value NaN
    UNTRUSTED = 10  #: trust: both runs ended (flipped / reached t_max) but differ by more than tol
    UNTRUSTED_ONE_FLIP = 11  #: trust (flip): one run flipped, the other not within tol of it or of t_max


DONE = wp.constant(int(MapStatus.DONE))
SEPARATED = wp.constant(int(MapStatus.SEPARATED))
NOT_SEPARATED = wp.constant(int(MapStatus.NOT_SEPARATED))
