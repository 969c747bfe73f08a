"""Turn maps into images: plain-array functions, BGR uint8 out (OpenCV's channel order).

Every function takes a map of shape (H, W) in dpwarp's grid convention
(row 0 = largest θ2, column 0 = smallest θ1) and returns an (H, W, 3) uint8
BGR image of the same size: one image pixel per map pixel, nothing drawn on top.
BGR is what ``cv2.imwrite``/``cv2.imencode`` expect; for matplotlib, PIL or a notebook
pass the image through :func:`to_rgb`, or use :meth:`dpwarp.MapResult.image`, which
returns RGB.  Colours given to these functions (``never_color``, ``missing_color``) are
BGR too, as :func:`parse_color` returns them.
"""

from __future__ import annotations

import numpy as np
import cv2

#: Colour maps by name: the perceptual ones OpenCV ships (name → cv2 constant) and dpwarp's
#: own (:data:`CUSTOM_LUTS`, name → None).
COLORMAPS = {
    "viridis": cv2.COLORMAP_VIRIDIS,
    "inferno": cv2.COLORMAP_INFERNO,
    "magma": cv2.COLORMAP_MAGMA,
    "plasma": cv2.COLORMAP_PLASMA,
    "cividis": cv2.COLORMAP_CIVIDIS,
    "twilight": cv2.COLORMAP_TWILIGHT,
    "turbo": cv2.COLORMAP_TURBO,
}

def _ramp(stops: list[tuple[int, tuple[int, int, int]]]) -> np.ndarray:
    """(n, 3) uint8 BGR: linear in RGB between ``(index, (r, g, b))`` stops (first index 0)."""
    out = []
    for (i0, c0), (i1, c1) in zip(stops, stops[1:]):
        u = np.arange(i1 - i0)[:, None] / max(i1 - i0, 1)
        out.append((1 - u) * np.array(c0, float) + u * np.array(c1, float))
    out.append(np.array([stops[-1][1]], float))
    return np.rint(np.concatenate(out))[:, ::-1].astype(np.uint8)


#: Colour maps of dpwarp's own, 256 BGR entries each.  ``megno``: diverging about a quarter
#: of the way up, so that on the MEGNO map's scale 0…8 the divide is 2, the value of
#: quasi-periodic orbits: blues below (indices 0-63: stable periodic, 0, in dark blue), near
#: white at 2 on both sides (a regular start's ⟨Y⟩ scatters a little about 2 at a finite
#: t_max: it stays pale either way), then yellow, orange and dark red (64-255): chaotic
#: starts, the hotter the faster ⟨Y⟩ grows.
CUSTOM_LUTS = {
    "megno": np.concatenate([
        _ramp([(0, (20, 40, 120)), (40, (100, 160, 230)), (63, (236, 242, 250))]),
        _ramp([(0, (255, 248, 215)), (46, (255, 200, 60)), (106, (235, 100, 30)), (191, (120, 0, 20))]),
    ]),
}
assert all(lut.shape == (256, 3) for lut in CUSTOM_LUTS.values())
COLORMAPS.update({name: None for name in CUSTOM_LUTS})

#: Wikipedia's flip-time bands: upper bound of the band (time units) → BGR colour.
WIKIPEDIA_BANDS = (
    (10.0, (0, 200, 0)),  # green: flips within 10 √(l/g)
    (100.0, (0, 0, 220)),  # red: within 100
    (1000.0, (200, 0, 160)),  # purple: within 1000
    (10000.0, (220, 90, 0)),  # blue: within 10000
)

NEVER_COLOR = (255, 255, 255)  # white: no flip within t_max (or cannot flip)


def reachable_bands(t_max: float, bands=WIKIPEDIA_BANDS) -> list[tuple[float, float, tuple[int, int, int]]]:
    """The bands a flip time up to ``t_max`` (time units) can fall in, as ``(low, high,
    bgr)`` with low < t ≤ high: each band whose lower bound is below ``t_max``, the last
    one's high end cut at ``t_max`` (a flip after the last band's bound is drawn as no flip)."""
    if not t_max > 0:
        raise ValueError(f"t_max must be > 0, got {t_max!r}")
    out, low = [], 0.0
    for bound, color in bands:
        if low >= t_max:
            break
        out.append((low, min(bound, t_max), color))
        low = bound
    return out


def to_rgb(image: np.ndarray) -> np.ndarray:
    """An RGB copy of a BGR (n, m, 3) image (and the reverse: the swap is its own inverse)."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (n, m, 3) image, got shape {img.shape}")
    return np.ascontiguousarray(img[:, :, ::-1])


def parse_color(text: str) -> tuple[int, int, int]:
    """``'#rrggbb'`` or ``'r,g,b'`` (0–255) → BGR tuple. Raises ValueError."""
    t = text.strip()
    if t.startswith("#") and len(t) == 7:
        r, g, b = (int(t[i : i + 2], 16) for i in (1, 3, 5))
    else:
        parts = t.split(",")
        if len(parts) != 3:
            raise ValueError(f"colour {text!r} is neither #rrggbb nor r,g,b")
        r, g, b = (int(p) for p in parts)
    if not all(0 <= v <= 255 for v in (r, g, b)):
        raise ValueError(f"colour {text!r} has a component outside 0–255")
    return (b, g, r)


def colormap_lut(name: str) -> np.ndarray:
    """(256, 3) uint8 BGR lookup table of an OpenCV colormap."""
    if name not in COLORMAPS:
        raise ValueError(f"unknown colormap {name!r}; choose from {', '.join(COLORMAPS)}")
    if name in CUSTOM_LUTS:
        return CUSTOM_LUTS[name].copy()
    return cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], COLORMAPS[name])[:, 0, :]


def scalar_to_bgr(
    values: np.ndarray,
    lo: float,
    hi: float,
    colormap: str = "viridis",
    log: bool = False,
    missing_color: tuple[int, int, int] = NEVER_COLOR,
) -> np.ndarray:
    """Colour ``values`` linearly (or in log10) between ``lo`` and ``hi``; NaN gets ``missing_color``."""
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    if log:
        if lo <= 0 or hi <= 0:
            raise ValueError("log scale needs positive bounds")
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.log10(np.where(ok & (v > 0), v, lo))
        lo, hi = np.log10(lo), np.log10(hi)
    u = np.clip((v - lo) / (hi - lo) if hi > lo else np.zeros_like(v), 0.0, 1.0)
    idx = np.where(ok, np.rint(u * 255.0), 0).astype(np.uint8)
    img = colormap_lut(colormap)[idx]
    img[~ok] = missing_color
    return img


def flip_time_image(
    t_flip: np.ndarray,
    t_max: float,
    colormap: str = "twilight",
    never_color: tuple[int, int, int] = NEVER_COLOR,
    t_min: float | None = None,
) -> np.ndarray:
    """Log-scaled flip time (time units) from ``t_min`` (default: the map's
    smallest flip time, or t_max/1e4) to ``t_max``; NaN (never flips) in ``never_color``."""
    finite = t_flip[np.isfinite(t_flip)]
    lo = t_min if t_min is not None else (float(finite.min()) if finite.size else t_max * 1e-4)
    lo = max(min(lo, t_max * 0.999), t_max * 1e-6)
    return scalar_to_bgr(t_flip, lo, t_max, colormap, log=True, missing_color=never_color)


def flip_bands_image(
    t_flip: np.ndarray,
    bands=WIKIPEDIA_BANDS,
    never_color: tuple[int, int, int] = NEVER_COLOR,
) -> np.ndarray:
    """Wikipedia-style bands: the colour of the first band whose bound the flip time is within."""
    img = np.empty(t_flip.shape + (3,), dtype=np.uint8)
    img[:] = never_color
    done = ~np.isfinite(t_flip)
    for bound, color in bands:
        sel = ~done & (t_flip <= bound)
        img[sel] = color
        done |= sel
    return img
