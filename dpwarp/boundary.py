"""The fractal dimension of a flip map's basin boundaries, from the uncertainty exponent.

Grebogi, McDonald, Ott and Yorke (1983): the fraction ``f(ε)`` of starts whose outcome
changes when the start is moved by ``ε`` scales as ``ε^α`` for small ``ε``, and the
boundary between the outcomes has (box) dimension ``D = 2 − α`` in the (θ1, θ2) plane.
``α = 1`` is a smooth curve (``D = 1``); ``α → 0`` a boundary that fills the plane, where
better resolution of the start hardly buys better prediction (halving ``ε`` removes only a
fraction ``1 − 2^−α`` of the uncertain starts).

Outcomes (:func:`outcome_classes`) are read from a flip map (float64 (ny, nx) flip times in
time units, NaN = no flip within t_max):

``flipped``  whether the start flipped by t_max (two classes);
``bands``    the flip-time band the flip image draws (:data:`dpwarp.render.WIKIPEDIA_BANDS`:
             ≤ 10, ≤ 100, ≤ 1000, ≤ 10000 time units, and "no flip"), one class each.

Pairs ``ε`` apart (:func:`grid_scaling`): on the map's grid, pixel ``(i, j)`` and its
neighbours ``k`` pixels along θ1 and along θ2, for lags ``k`` on a geometric range
(:func:`geometric_lags`); ``ε = k · pitch`` in radians per axis.  Every lag uses the same
base starts (those at least ``k_max`` pixels from the far edge of each axis), so ``f(ε)``
is one set of starts perturbed by different amounts (a boundary inside the map whose runs
of pixels are longer than the lags, such as a disc, gives ``f ∝ ε`` exactly; where a
boundary crosses the base region's ends, within ``k_max`` of them, ``f`` bends by a
fraction of order k_max/res, 1e-5 in D for a straight line).  The grid reaches down to one pixel;
finer pairs (sub-pixel ``ε``) come from :func:`window_scaling`, which integrates small
windows of genuinely finer grids at random places of the map through the engine (the same
tile job as the map), so ``ε`` down to any pitch is measured, not interpolated.

The exponent of a real map need not be one number over all scales: large separations see
the map's big smooth regions (the starts of too little energy to flip, the broad early-flip
bands), small ones the fine structure, and a map integrated to a finite ``t_max`` is smooth
below some scale (which shrinks roughly as e^(−λ t_max), so far below any pixel for long
runs).  :attr:`Scaling.local_slopes` gives the exponent at each scale of the table, so the
scaling range can be read off and chosen (``eps_min``/``eps_max`` of :func:`fit_exponent`).

The fit (:func:`fit_exponent`) is ordinary least squares of ``ln f`` on ``ln ε`` over the
chosen ``ε`` range, with a Student-t interval for ``α`` (and so ``D = 2 − α``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .render import WIKIPEDIA_BANDS

OUTCOMES = ("flipped", "bands")

# ------------------------------------------------------------------------------------------
# outcomes and pairs


def outcome_classes(t_flip: np.ndarray, outcome: str = "flipped", bands=WIKIPEDIA_BANDS) -> np.ndarray:
    """The outcome of every start: int16 array of ``t_flip``'s shape.

    ``t_flip``: flip times (time units, NaN = no flip).  ``flipped``: 1 where it flipped, 0
    where not.  ``bands``: the index of the first band of ``bands`` ((upper bound in time
    units, colour) pairs, the flip image's) whose bound the flip time is within, and
    ``len(bands)`` for no flip or a flip after the last bound, exactly as
    :func:`dpwarp.render.flip_bands_image` colours them.
    """
    t = np.asarray(t_flip, dtype=np.float64)
    if outcome == "flipped":
        return np.isfinite(t).astype(np.int16)
    if outcome == "bands":
        out = np.full(t.shape, len(bands), dtype=np.int16)
        done = ~np.isfinite(t)
        for k, (bound, _) in enumerate(bands):
            sel = ~done & (t <= bound)
            out[sel] = k
            done |= sel
        return out
    raise ValueError(f"outcome: expected one of {', '.join(OUTCOMES)}, got {outcome!r}")


def geometric_lags(k_min: int, k_max: int, n: int) -> np.ndarray:
    """About ``n`` whole pixel lags from ``k_min`` to ``k_max`` (both kept), evenly spaced in
    log k (int64, increasing, no repeats)."""
    if not (1 <= k_min <= k_max):
        raise ValueError(f"lags: need 1 <= k_min <= k_max, got {k_min}, {k_max}")
    if n < 1:
        raise ValueError(f"lags: need at least one, got {n}")
    return np.unique(np.rint(np.geomspace(k_min, k_max, n)).astype(np.int64))


def pair_counts(classes: np.ndarray, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(changed, pairs)`` int64 (len(lags),): of the pairs ``k`` pixels apart along either
    axis of ``classes`` (ny, nx), how many have different outcomes, and how many there are.

    The base starts are the same for every lag: pixel ``(i, j)`` pairs with ``(i, j + k)``
    for ``j < nx − max(lags)`` and with ``(i + k, j)`` for ``i < ny − max(lags)``."""
    c = np.asarray(classes)
    if c.ndim != 2:
        raise ValueError(f"classes: expected a (ny, nx) array, got shape {c.shape}")
    lags = np.asarray(lags, dtype=np.int64)
    ny, nx = c.shape
    kmax = int(lags.max())
    if kmax >= min(ny, nx):
        raise ValueError(f"lag {kmax} px does not fit a {ny} x {nx} map (at most {min(ny, nx) - 1})")
    base_x, base_y = nx - kmax, ny - kmax
    changed = np.empty(len(lags), dtype=np.int64)
    for n, k in enumerate(lags):
        k = int(k)
        h = np.count_nonzero(c[:, :base_x] != c[:, k:k + base_x])
        v = np.count_nonzero(c[:base_y, :] != c[k:k + base_y, :])
        changed[n] = h + v
    pairs = np.full(len(lags), ny * base_x + base_y * nx, dtype=np.int64)
    return changed, pairs


@dataclasses.dataclass(frozen=True)
class Scaling:
    """The uncertain fraction ``f(ε)``, one row a separation, increasing ``ε``.

    ``eps`` float64 (n,): the separation in radians (the geometric mean of the θ1 and θ2
    separations, which differ only for non-square pixels; a constant factor does not change
    the exponent); ``eps1``/``eps2`` float64 (n,): along θ1 and θ2 (radians); ``changed``
    and ``pairs`` int64 (n,): pairs with different outcomes and all pairs; ``source``:
    ``"grid"`` (the map's pixels) or ``"window"`` (finer windows, :func:`window_scaling`)
    for each row."""

    eps: np.ndarray
    eps1: np.ndarray
    eps2: np.ndarray
    changed: np.ndarray
    pairs: np.ndarray
    source: tuple

    @property
    def f(self) -> np.ndarray:
        """``changed / pairs`` float64 (n,): the fraction of pairs whose outcome differs."""
        return self.changed / np.maximum(self.pairs, 1)

    @property
    def local_slopes(self) -> np.ndarray:
        """float64 (n,): ``Δ ln f / Δ ln ε`` from each row to the next larger ``ε`` of the same
        source (NaN for the last row of a source, and where f = 0): the exponent the table
        shows at each scale."""
        out = np.full(len(self.eps), np.nan)
        src = np.asarray(self.source)
        with np.errstate(divide="ignore", invalid="ignore"):
            lf = np.where(self.changed > 0, np.log(self.f), np.nan)
            for s in dict.fromkeys(self.source):
                idx = np.flatnonzero(src == s)
                idx = idx[np.argsort(self.eps[idx], kind="stable")]
                out[idx[:-1]] = np.diff(lf[idx]) / np.diff(np.log(self.eps[idx]))
        return out

    def __add__(self, other: "Scaling") -> "Scaling":
        """Both tables' rows, ordered by ``eps``."""
        cat = {f.name: np.concatenate([np.asarray(getattr(self, f.name)), np.asarray(getattr(other, f.name))])
               for f in dataclasses.fields(self)}
        order = np.argsort(cat["eps"], kind="stable")
        return Scaling(**{k: (tuple(v[order]) if k == "source" else v[order]) for k, v in cat.items()})

    def rows(self) -> list[dict]:
        """The table as JSON-ready dicts (radians, counts, fraction, local slope to the next row)."""
        slopes = self.local_slopes
        return [{"eps": float(e), "eps_theta1": float(e1), "eps_theta2": float(e2), "changed": int(c),
                 "pairs": int(p), "f": float(c / p) if p else None, "source": s,
                 "slope_to_next": (float(sl) if math.isfinite(sl) else None)}
                for e, e1, e2, c, p, s, sl in zip(self.eps, self.eps1, self.eps2, self.changed, self.pairs,
                                                  self.source, slopes)]


def grid_scaling(classes: np.ndarray, pitch: tuple[float, float], lags: np.ndarray) -> Scaling:
    """``f(ε)`` of an outcome map ``classes`` (ny, nx) (row ``i`` along θ2, column ``j``
    along θ1) with pixel ``pitch`` ``(dθ1, dθ2)`` in radians, at the whole-pixel ``lags``
    (:func:`pair_counts`)."""
    lags = np.asarray(lags, dtype=np.int64)
    changed, pairs = pair_counts(classes, lags)
    e1, e2 = lags * float(pitch[0]), lags * float(pitch[1])
    return Scaling(np.sqrt(e1 * e2), e1, e2, changed, pairs, ("grid",) * len(lags))


def window_params(params, pitch: float, res: int, windows: int, seed: int = 0) -> list:
    """The :class:`~dpwarp.params.RunParams` of ``⌈√windows⌉²`` square windows of ``res`` ×
    ``res`` pixels of pitch ``pitch`` (radians, both axes), centred uniformly at random
    (NumPy's default generator seeded with ``seed``) inside the window of ``params``, with
    ``params``' physics and integration."""
    if not (isinstance(pitch, (int, float)) and math.isfinite(pitch) and pitch > 0):
        raise ValueError(f"window pitch must be a finite number > 0 rad, got {pitch!r}")
    if windows < 1 or res < 2:
        raise ValueError(f"need at least one window of at least 2 px, got {windows} of {res} px")
    side = int(math.ceil(math.sqrt(windows)))
    half = 0.5 * res * pitch
    lo1, hi1 = params.theta1_edges()
    lo2, hi2 = params.theta2_edges()
    if 2 * half >= min(hi1 - lo1, hi2 - lo2):
        raise ValueError(f"a window of {res} px of {pitch:.3g} rad does not fit the map's window")
    rng = np.random.default_rng(seed)
    c1 = rng.uniform(lo1 + half, hi1 - half, side * side)
    c2 = rng.uniform(lo2 + half, hi2 - half, side * side)
    return [params.replace(center1=float(a), center2=float(b), span1=half, span2=half, res=res)
            for a, b in zip(c1, c2)]


def window_maps(windows: list, device: str | None = "auto", **run_kw) -> np.ndarray:
    """Flip maps float64 (n, res, res) (time units, NaN = no flip) of ``windows`` (n
    :class:`~dpwarp.params.RunParams` of one ``res``, n a square number, as
    :func:`window_params` makes them), each the map :func:`dpwarp.flipmap.compute_flip_map`
    would give it.  They run as the tiles of one engine run (:func:`dpwarp.engine.run_map`
    on a mosaic of √n × √n tiles, each a :class:`~dpwarp.map_jobs.FlipTile` of its own
    window), so they share the map's compiled kernel and the engine's workers.  ``run_kw``
    goes to ``run_map``."""
    from .engine import run_map
    from .grid import Tile
    from .map_jobs import FlipTile

    n = len(windows)
    side = math.isqrt(n)
    res = windows[0].res if n else 0
    if n == 0 or side * side != n or any(w.res != res for w in windows):
        raise ValueError(f"need a square number of windows of one res, got {n}")

    def job(_, tile, dev):
        return FlipTile(windows[tile.index], Tile(0, 0, 0, tile.rows, tile.cols), dev)

    run = run_map(windows[0].replace(res=side * res), job, device, tile_size=res, description="fine windows",
                  kind="flip", **run_kw)
    return run.values.reshape(side, res, side, res).transpose(0, 2, 1, 3).reshape(n, res, res)


def window_scaling(params, pitch: float, res: int, windows: int, lags: np.ndarray, outcome: str = "flipped",
                   seed: int = 0, device: str | None = "auto", **run_kw) -> Scaling:
    """``f(ε)`` below the map's pixel: the :func:`window_maps` of :func:`window_params`
    (``windows`` windows of ``res`` px of pitch ``pitch`` radians at random places of
    ``params``' window), with the pairs ``lags`` pixels apart counted inside each window as
    :func:`pair_counts` counts them and summed (ε = lag · pitch).  The windows are placed
    uniformly, so the sum estimates the same f(ε) as the map's grid pairs would; its noise is
    that of the few windows that hold a boundary."""
    maps = window_maps(window_params(params, pitch, res, windows, seed), device, **run_kw)
    lags = np.asarray(lags, dtype=np.int64)
    changed = np.zeros(len(lags), dtype=np.int64)
    pairs = np.zeros(len(lags), dtype=np.int64)
    for m in maps:
        ch, pr = pair_counts(outcome_classes(m, outcome), lags)
        changed += ch
        pairs += pr
    e = (lags * float(pitch)).astype(np.float64)
    return Scaling(e, e.copy(), e.copy(), changed, pairs, ("window",) * len(lags))


# ------------------------------------------------------------------------------------------
# Student's t (NumPy has no quantile function and SciPy is no dependency)


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return h


def regularized_beta(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b) for a, b > 0, 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(ln_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(ln_front) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, dof: float) -> float:
    """P(T <= t) for Student's t with ``dof`` degrees of freedom."""
    tail = 0.5 * regularized_beta(0.5 * dof, 0.5, dof / (dof + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, dof: float) -> float:
    """The ``p`` quantile of Student's t with ``dof`` degrees of freedom (bisection on
    :func:`t_cdf` to 1e-12 relative)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability must lie in (0, 1), got {p!r}")
    if not dof > 0:
        raise ValueError(f"degrees of freedom must be > 0, got {dof!r}")
    if p < 0.5:
        return -t_quantile(1.0 - p, dof)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, dof) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, dof) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


# ------------------------------------------------------------------------------------------
# the fit


@dataclasses.dataclass(frozen=True)
class DimensionFit:
    """α and D = 2 − α with their intervals, from :func:`fit_exponent`.

    ``used``: bool (n,) rows of the table in the fit; ``eps_range``: the fitted rows' first
    and last ε (radians); ``intercept``: ln f at ε = 1 rad of the fitted line;
    ``alpha_se``: the slope's standard error; ``t``: the t quantile of the interval with
    ``dof`` = points − 2 degrees of freedom; ``residual_rms``: of ln f about the line."""

    alpha: float
    alpha_se: float
    alpha_interval: tuple[float, float]
    dimension: float
    dimension_interval: tuple[float, float]
    confidence: float
    t: float
    dof: int
    intercept: float
    residual_rms: float
    used: np.ndarray
    eps_range: tuple[float, float]

    def to_dict(self) -> dict:
        return {"alpha": self.alpha, "alpha_se": self.alpha_se, "alpha_interval": list(self.alpha_interval),
                "dimension": self.dimension, "dimension_interval": list(self.dimension_interval),
                "confidence": self.confidence, "t_quantile": self.t, "dof": self.dof,
                "intercept_ln_f_at_1_rad": self.intercept, "residual_rms_ln_f": self.residual_rms,
                "points": int(self.used.sum()), "eps_range": list(self.eps_range)}


def fit_exponent(scaling: Scaling, eps_min: float | None = None, eps_max: float | None = None,
                 confidence: float = 0.95) -> DimensionFit:
    """Least squares of ln f on ln ε over the rows with ``eps_min <= ε <= eps_max`` (radians;
    None: no bound) and f > 0: slope α, D = 2 − α.

    The interval is ``α ± t · se(α)`` with ``t`` the ``(1 + confidence)/2`` quantile of
    Student's t on n − 2 degrees of freedom and ``se(α)`` the regression's standard error
    from the residuals.  Why this and not a bootstrap over pairs: on a grid every pair at
    every lag is counted, so the binomial noise of each f is tiny (millions of pairs) and a
    bootstrap over pairs would give an interval far narrower than the real uncertainty,
    which is the departure of f from a pure power law (the log-periodic wiggles of a
    self-similar boundary, the pixel scale at the bottom and the finite t_max and window at
    the ends).  That departure is exactly the residual scatter about the line, and the
    t-interval from it widens with it.  The rows share their starts, so the residuals are
    not independent: the interval is a measure of how well one power law fits the chosen
    range, nominally at ``confidence``, not an exact coverage probability.  Needs at least
    three rows with f > 0 in the range (else ValueError)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    eps = np.asarray(scaling.eps, dtype=np.float64)
    used = scaling.changed > 0
    if eps_min is not None:
        used &= eps >= eps_min * (1 - 1e-12)
    if eps_max is not None:
        used &= eps <= eps_max * (1 + 1e-12)
    n = int(used.sum())
    if n < 3:
        raise ValueError(f"the fit needs at least 3 separations with f > 0 in its range, has {n}: widen the ε range "
                         "or use more lags")
    x = np.log(eps[used])
    y = np.log(scaling.f[used])
    xm, ym = x.mean(), y.mean()
    sxx = float(((x - xm) ** 2).sum())
    if sxx <= 0:
        raise ValueError("the fit needs at least two different separations")
    alpha = float(((x - xm) * (y - ym)).sum() / sxx)
    intercept = float(ym - alpha * xm)
    resid = y - (intercept + alpha * x)
    dof = n - 2
    s2 = float((resid ** 2).sum()) / dof if dof else 0.0
    se = math.sqrt(s2 / sxx)
    t = t_quantile(0.5 * (1.0 + confidence), dof) if dof else float("inf")
    lo, hi = alpha - t * se, alpha + t * se
    return DimensionFit(alpha, se, (lo, hi), 2.0 - alpha, (2.0 - hi, 2.0 - lo), confidence, t, dof, intercept,
                        float(np.sqrt((resid ** 2).mean())), used, (float(eps[used].min()), float(eps[used].max())))


def flip_map_scaling(t_flip: np.ndarray, pitch: tuple[float, float], outcome: str = "flipped",
                     k_min: int = 1, k_max: int | None = None, n_lags: int = 12) -> Scaling:
    """``f(ε)`` of a flip map ``t_flip`` float64 (ny, nx) (time units, NaN = no flip) with pixel
    ``pitch`` (dθ1, dθ2) radians, at about ``n_lags`` whole-pixel lags from ``k_min`` to
    ``k_max`` (default: a sixteenth of the smaller side, at least ``k_min + 2``)."""
    t = np.asarray(t_flip)
    if t.ndim != 2:
        raise ValueError(f"flip map: expected a (ny, nx) array, got shape {t.shape}")
    if k_max is None:
        k_max = max(k_min + 2, min(t.shape) // 16)
    return grid_scaling(outcome_classes(t, outcome), pitch, geometric_lags(k_min, k_max, n_lags))


# ------------------------------------------------------------------------------------------
# the figure: log-log f(ε) with the fitted line (OpenCV, BGR uint8)

_GRID_COLOR = (180, 90, 20)  # BGR: blue dots, the map's pixels
_WINDOW_COLOR = (20, 120, 230)  # orange: the finer windows
_LINE_COLOR = (40, 40, 200)  # red: the fit
_LIGHT = (225, 225, 225)


def dimension_figure(scaling: Scaling, fit: DimensionFit, title: str, subtitle: str = "",
                     size: tuple[int, int] = (640, 440)) -> np.ndarray:
    """f(ε) against ε (radians) on log–log axes: the table's points (filled: in the fit;
    open: outside its range), the fitted line over the fitted range, and the estimate
    ``D = … [lo, hi]`` in the corner.  BGR uint8 (h, w, 3) image, ``size`` = (w, h) px of
    the plot area's figure."""
    import cv2

    from . import figure as fg

    w, h = size
    img = fg.blank(h, w)
    _, th, tb = fg.text_size(title)
    _, sh, sb = fg.text_size(subtitle or "A")
    top = 8 + th + tb + (6 + sh + sb if subtitle else 0) + 12
    fg.put_text(img, title, w // 2, 8 + th, align="center")
    if subtitle:
        fg.put_text(img, subtitle, w // 2, 8 + th + tb + 6 + sh, align="center")
    ok = scaling.changed > 0
    eps = np.asarray(scaling.eps, dtype=np.float64)
    f = scaling.f
    xs = eps[ok] if ok.any() else eps
    ys = f[ok] if ok.any() else np.array([1e-3, 1.0])
    x0, x1 = _padded_log_range(float(xs.min()), float(xs.max()))
    y0, y1 = _padded_log_range(float(ys.min()), float(ys.max()))
    yt = fg.log_ticks(y0, y1)
    yl = [fg.format_tick(v, yt) for v in yt]
    ylab = fg.vertical_text("f(eps): fraction of pairs with different outcomes")
    left = ylab.shape[1] + 6 + max(fg.text_size(s)[0] for s in yl) + 10
    _, th0, tb0 = fg.text_size("0")
    bottom = 6 + th0 + tb0 + 8 + th0 + tb0 + 8
    pw, ph = w - left - 16, h - top - bottom
    if pw < 40 or ph < 40:
        raise ValueError(f"figure size {size} leaves no room for the plot")

    def px(e):
        return left + (math.log10(e) - math.log10(x0)) / (math.log10(x1) - math.log10(x0)) * (pw - 1)

    def py(v):
        return top + (1.0 - (math.log10(v) - math.log10(y0)) / (math.log10(y1) - math.log10(y0))) * (ph - 1)

    xt = fg.log_ticks(x0, x1)
    xl = [fg.format_tick(v, xt) for v in xt]
    for v, s in zip(xt, xl):
        x = int(round(px(v)))
        cv2.line(img, (x, top), (x, top + ph - 1), _LIGHT, 1)
        cv2.line(img, (x, top + ph), (x, top + ph + 4), fg.INK, 1)
        fg.put_text(img, s, x, top + ph + 6, align="center", valign="top")
    for v, s in zip(yt, yl):
        y = int(round(py(v)))
        cv2.line(img, (left, y), (left + pw - 1, y), _LIGHT, 1)
        cv2.line(img, (left - 5, y), (left - 1, y), fg.INK, 1)
        fg.put_text(img, s, left - 7, y, align="right", valign="middle")
    cv2.rectangle(img, (left - 1, top - 1), (left + pw, top + ph), fg.FRAME, 1)
    fg.put_text(img, "eps [rad]: separation of the two starts", left + pw // 2, top + ph + 6 + th0 + tb0 + 8,
                align="center", valign="top")
    fg.paste(img, ylab, 2, top + max(0, (ph - ylab.shape[0]) // 2))
    # the fitted line over the fitted range
    a, b = fit.eps_range
    p0 = (int(round(px(a))), int(round(py(math.exp(fit.intercept) * a ** fit.alpha))))
    p1 = (int(round(px(b))), int(round(py(math.exp(fit.intercept) * b ** fit.alpha))))
    cv2.line(img, p0, p1, _LINE_COLOR, 2, cv2.LINE_AA)
    for e, v, c, used, src in zip(eps, f, scaling.changed, fit.used, scaling.source):
        if c <= 0:
            continue
        color = _WINDOW_COLOR if src == "window" else _GRID_COLOR
        centre = (int(round(px(e))), int(round(py(v))))
        cv2.circle(img, centre, 4, color, -1 if used else 1, cv2.LINE_AA)
    lines = [f"D = 2 - alpha = {fit.dimension:.3f}  [{fit.dimension_interval[0]:.3f}, {fit.dimension_interval[1]:.3f}]",
             f"alpha = {fit.alpha:.3f} +- {fit.t * fit.alpha_se:.3f} ({100 * fit.confidence:g}%, t, {fit.dof} dof)"]
    legend = [(_GRID_COLOR, "map pixels")] + ([(_WINDOW_COLOR, "finer windows")] if "window" in scaling.source else [])
    y = top + 8
    for s in lines:
        fg.put_text(img, s, left + 10, y, valign="top")
        y += th0 + tb0 + 8
    for color, s in legend:
        cv2.circle(img, (left + 14, y + 5), 4, color, -1, cv2.LINE_AA)
        fg.put_text(img, s, left + 24, y + 5, valign="middle")
        y += th0 + tb0 + 8
    return img


def _padded_log_range(lo: float, hi: float) -> tuple[float, float]:
    """A range around [lo, hi] (> 0), a tenth of its decades wider each side (a decade if it is one value)."""
    a, b = math.log10(lo), math.log10(hi)
    pad = 0.1 * (b - a) if b > a else 0.5
    return 10.0 ** (a - pad), 10.0 ** (b + pad)
