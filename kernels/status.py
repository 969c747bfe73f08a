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
