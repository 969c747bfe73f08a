"""dpwarp.boundary on sets of known dimension: its interval must hold the true D and refuse a wrong one.

Outcome maps are built on an n × n grid of pixel centres of the unit square (pitch 1/n):
smooth boundaries (a tilted half-plane, a disc: D = 1) and constructed fractal ones
(a Cantor set times a line: D = 1 + log 2 / log 3, the middle-half Cantor set times a line:
D = 1.5, the Sierpinski carpet: D = log 8 / log 3), each outcome the level at which the
construction removes the start, so every removed piece is one class.
"""

import math

import numpy as np
import pytest

from dpwarp import boundary
from dpwarp.render import WIKIPEDIA_BANDS, flip_bands_image

L = 7
N = 3**L  # pixels a side: the ternary constructions are exact at pixel centres
CANTOR3 = 1 + math.log(2) / math.log(3)
CANTOR4 = 1.5
CARPET = math.log(8) / math.log(3)


def digits(n_levels: int, base: int) -> np.ndarray:
    """(n_levels, base**n_levels) int: the base-``base`` digits 1 … n_levels of pixel centre j."""
    j = np.arange(base**n_levels)
    return np.stack([(j // base ** (n_levels - lev)) % base for lev in range(1, n_levels + 1)])


def removal_level(removed: np.ndarray) -> np.ndarray:
    """The first level whose digit is removed ((levels, n) bool), levels + 1 if none: int16 (n,)."""
    levels, n = removed.shape
    out = np.full(n, levels + 1, dtype=np.int16)
    for lev in range(levels, 0, -1):
        out[removed[lev - 1]] = lev
    return out


def cantor_times_line(base: int, middle: tuple[int, ...], n_levels: int) -> np.ndarray:
    """Outcome (n, n): the level at which θ1's base-``base`` digit first falls in ``middle``
    (the removed middle of every interval); constant along θ2."""
    lev = removal_level(np.isin(digits(n_levels, base), middle))
    return np.broadcast_to(lev[None, :], (lev.size, lev.size))


def carpet() -> np.ndarray:
    """Outcome (N, N): the level at which both ternary digits are 1 (the carpet's removed squares)."""
    m = digits(L, 3) == 1
    out = np.full((N, N), L + 1, dtype=np.int16)
    for lev in range(L, 0, -1):
        out[np.ix_(m[lev - 1], m[lev - 1])] = lev
    return out


def smooth(kind: str) -> np.ndarray:
    x = (np.arange(N) + 0.5) / N
    X, Y = np.meshgrid(x, x)
    if kind == "half-plane":
        return (Y > 0.3 * X + 0.31).astype(np.int16)
    return ((X - 0.5) ** 2 + (Y - 0.47) ** 2 < 0.3**2).astype(np.int16)


def estimate(classes, k_min, k_max, n_lags=16):
    s = boundary.grid_scaling(classes, (1.0 / classes.shape[1], 1.0 / classes.shape[0]),
                              boundary.geometric_lags(k_min, k_max, n_lags))
    return s, boundary.fit_exponent(s)


def inside(x, interval):
    return interval[0] <= x <= interval[1]


def test_disc_boundary_has_dimension_one():
    # lags up to 32 px: the disc's shortest runs of pixels (its top and bottom rows) are
    # longer than the smaller lags, where f ∝ ε exactly, and its curvature bends f beyond
    s, fit = estimate(smooth("disc"), 1, 32)
    assert inside(1.0, fit.dimension_interval), fit
    assert fit.alpha_se > 0  # not an exact line: the interval has a width to hold 1 in
    assert not inside(1.05, fit.dimension_interval) and not inside(0.95, fit.dimension_interval)
    assert np.all(np.abs(s.local_slopes[:-1] - 1) < 1e-3)


def test_half_plane_boundary_has_dimension_one():
    # a straight line leaves the map at its edges, where the pairs within k_max of the base
    # region's end bend f by a fraction of order k_max/res: D is 1 to 1e-4, and the interval,
    # from residuals that small, lies within 1e-4 of 1
    s, fit = estimate(smooth("half-plane"), 1, 64)
    assert abs(fit.dimension - 1) < 1e-4
    assert fit.dimension_interval[0] - 1e-4 < 1.0 < fit.dimension_interval[1] + 1e-4
    assert not inside(1.05, fit.dimension_interval) and not inside(0.95, fit.dimension_interval)
    assert np.all(np.abs(s.local_slopes[:-1] - 1) < 1e-3)


def test_cantor_times_line():
    s, fit = estimate(cantor_times_line(3, (1,), L), 3, 3**5)
    assert inside(CANTOR3, fit.dimension_interval), fit
    for wrong in (1.0, CANTOR4, 1.75, 2.0):
        assert not inside(wrong, fit.dimension_interval), (wrong, fit)


def test_middle_half_cantor_times_line():
    # base 4, digits 1 and 2 removed: two pieces of a quarter each, D = 1 + log 2 / log 4
    s, fit = estimate(cantor_times_line(4, (1, 2), 6), 4, 4**4)
    assert inside(CANTOR4, fit.dimension_interval), fit
    for wrong in (1.0, CANTOR3, 2.0):
        assert not inside(wrong, fit.dimension_interval), (wrong, fit)


def test_sierpinski_carpet():
    s, fit = estimate(carpet(), 3, 3**5)
    assert inside(CARPET, fit.dimension_interval), fit
    for wrong in (CANTOR3, 2.0):
        assert not inside(wrong, fit.dimension_interval), (wrong, fit)


def test_pair_counts_by_hand():
    c = np.array([[0, 0, 1, 1],
                  [0, 1, 1, 0],
                  [1, 1, 0, 0],
                  [0, 0, 0, 0]])
    changed, pairs = boundary.pair_counts(c, np.array([1, 2]))
    # base starts: columns 0-1 for the θ1 pairs, rows 0-1 for the θ2 pairs (the largest lag is 2);
    # lag 1: θ1 pairs 1 + 1 + 1 + 0, θ2 pairs 2 + 2; lag 2: θ1 pairs 2 + 2 + 2 + 0, θ2 pairs 4 + 2
    assert changed.tolist() == [7, 12] and pairs.tolist() == [16, 16]
    with pytest.raises(ValueError):
        boundary.pair_counts(c, np.array([4]))


def test_outcomes_are_the_flip_image_colours():
    t = np.array([[np.nan, 0.5, 10.0, 10.5], [99.0, 100.0, 150.0, 20000.0]])
    assert boundary.outcome_classes(t, "flipped").tolist() == [[0, 1, 1, 1], [1, 1, 1, 1]]
    bands = boundary.outcome_classes(t, "bands")
    assert bands.tolist() == [[4, 0, 0, 1], [1, 1, 2, 4]]
    img = flip_bands_image(t)
    for k in np.unique(bands):  # one class, one colour of the image, and the reverse
        colours = {tuple(p) for p in img[bands == k]}
        assert len(colours) == 1
        assert colours == {tuple(WIKIPEDIA_BANDS[k][1])} if k < len(WIKIPEDIA_BANDS) else colours == {(255, 255, 255)}
    with pytest.raises(ValueError, match="outcome"):
        boundary.outcome_classes(t, "colour")


@pytest.mark.parametrize("p,dof,want", [(0.975, 1, 12.706204736), (0.975, 2, 4.302652730), (0.975, 5, 2.570581836),
                                        (0.975, 10, 2.228138852), (0.995, 30, 2.749995654), (0.9, 3, 1.637744354),
                                        (0.975, 1000, 1.962339081)])
def test_t_quantile_matches_the_tables(p, dof, want):
    assert boundary.t_quantile(p, dof) == pytest.approx(want, rel=1e-8)
    assert boundary.t_quantile(1 - p, dof) == pytest.approx(-want, rel=1e-8)
    assert boundary.t_cdf(want, dof) == pytest.approx(p, abs=1e-10)


def test_fit_recovers_a_noisy_power_law_and_its_interval_covers():
    # ln f = ln 0.3 + 0.4 ln ε + N(0, 0.05²): the 95% t-interval must hold 0.4 about 95% of the time
    rng = np.random.default_rng(1)
    eps = np.geomspace(1e-3, 1e-1, 8)
    hits = 0
    for _ in range(400):
        f = 0.3 * eps**0.4 * np.exp(rng.normal(0, 0.05, eps.size))
        pairs = np.full(eps.size, 10**12)
        s = boundary.Scaling(eps, eps, eps, np.rint(f * pairs).astype(np.int64), pairs, ("grid",) * eps.size)
        hits += inside(0.4, boundary.fit_exponent(s).alpha_interval)
    assert 0.92 <= hits / 400 <= 0.98


def test_fit_range_and_its_errors():
    eps = np.geomspace(1e-3, 1.0, 10)
    f = np.where(eps < 0.03, 0.5 * eps**0.2, 0.5 * 0.03**0.2 * (eps / 0.03) ** 0.8)  # a kink at 0.03 rad
    pairs = np.full(eps.size, 10**12)
    s = boundary.Scaling(eps, eps, eps, np.rint(f * pairs).astype(np.int64), pairs, ("grid",) * eps.size)
    low = boundary.fit_exponent(s, eps_max=0.03)
    high = boundary.fit_exponent(s, eps_min=0.03)
    assert low.alpha == pytest.approx(0.2, abs=1e-6) and high.alpha == pytest.approx(0.8, abs=1e-6)
    assert low.eps_range[1] <= 0.03 and high.eps_range[0] >= 0.03 * (1 - 1e-9)
    assert low.dimension == pytest.approx(1.8, abs=1e-6)
    with pytest.raises(ValueError, match="at least 3"):
        boundary.fit_exponent(s, eps_min=0.5)
    zero = boundary.Scaling(eps, eps, eps, np.zeros(eps.size, dtype=np.int64), pairs, ("grid",) * eps.size)
    with pytest.raises(ValueError, match="at least 3"):
        boundary.fit_exponent(zero)


def test_geometric_lags():
    assert boundary.geometric_lags(1, 64, 7).tolist() == [1, 2, 4, 8, 16, 32, 64]
    assert boundary.geometric_lags(1, 3, 12).tolist() == [1, 2, 3]
    with pytest.raises(ValueError):
        boundary.geometric_lags(0, 4, 3)


def test_figure_draws_the_points_and_the_line():
    s, fit = estimate(cantor_times_line(3, (1,), 5), 1, 27, 8)
    img = boundary.dimension_figure(s, fit, "Cantor set times a line", "test")
    assert img.dtype == np.uint8 and img.shape == (440, 640, 3)
    line = np.all(img == boundary._LINE_COLOR, axis=2).sum()
    dots = np.all(img == boundary._GRID_COLOR, axis=2).sum()
    assert line > 100 and dots > 8 * 20
