import numpy as np
import pytest

from dpwarp.grid import axes, tile_grid, tiles
from dpwarp.params import RunParams


def test_tiles_cover_the_image_once():
    cover = np.zeros((100, 100), dtype=int)
    for t in tiles(100, 32):
        cover[t.slices] += 1
    assert (cover == 1).all()
    assert len(tiles(100, 32)) == 16


def test_axes_follow_the_convention():
    p = RunParams(res=4, span1=2.0, span2=1.0, center1=0.5)
    th1, th2 = axes(p)
    np.testing.assert_allclose(th1, 0.5 + np.array([-1.5, -0.5, 0.5, 1.5]))
    np.testing.assert_allclose(th2, [0.75, 0.25, -0.25, -0.75])  # row 0 is the largest θ2
    assert th1[0] > -1.5 and th1[-1] < 2.5  # pixel centres lie inside the window


def test_tile_grid_matches_axes():
    p = RunParams(res=10, span1=1.0, span2=2.0, center2=-0.3)
    th1, th2 = axes(p)
    t = tiles(10, 4)[5]  # row 1, column 1 of tiles
    g = tile_grid(p, t)
    assert g.center1 + g.col_offset * g.dtheta1 == pytest.approx(th1[t.col0])
    assert g.center2 - g.row_offset * g.dtheta2 == pytest.approx(th2[t.row0])
