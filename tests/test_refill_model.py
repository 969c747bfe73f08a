"""The warp-schedule model of ``tools/refill_model.py`` on maps whose answer is known."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = str(Path(__file__).resolve().parents[1])
if ROOT not in sys.path:  # the lab tools (tools/) are importable from the repository root
    sys.path.insert(0, ROOT)

from tools import refill_model as model  # noqa: E402


def test_patch_order_is_a_bijection():
    r, c = model.patch_order(32)
    assert len(set(zip(r.tolist(), c.tolist()))) == 32 * 32


@pytest.mark.parametrize("mode", ["nested", "flat", "list"])
def test_equal_pixels_use_every_lane(mode):
    assert model.useful_fraction(np.full((32, 32), 7), 64, 100, mode) == pytest.approx(1.0)


def test_one_long_pixel_per_warp():
    """Pixels of 1 step and, once per warp of the first launch, one of 100: a warp waits 100 for it."""
    steps = np.ones((16, 16), np.int64)
    r, c = model.patch_order(16)
    steps[r[::32], c[::32]] = 100  # the first pixel of each of the 8 warps (256 threads: one pixel each)
    used = 248 + 800
    assert model.useful_fraction(steps, 256, 1000, "flat") == pytest.approx(used / (32 * 8 * 100))
    # launches of 1 step: after the first, the 8 long pixels stay in 8 warps (one lane busy in each),
    # while a compacted list puts them in one warp (8 lanes busy)
    assert model.useful_fraction(steps, 256, 1, "flat") == pytest.approx(used / (32 * (8 + 99 * 8)))
    assert model.useful_fraction(steps, 256, 1, "list") == pytest.approx(used / (32 * (8 + 99)))
