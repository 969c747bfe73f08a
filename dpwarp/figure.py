"""Figure drawing with OpenCV only: panels with a title, axes in radians and a colourbar
(or a legend) with units, laid out on a grid.

Every function returns BGR uint8 images (OpenCV's channel order) and, where useful, the
boxes ``(x, y, w, h)`` in pixels of what it drew, so callers (and tests) know where the
map, the colourbar and the title are.  Drawing is deterministic: the same inputs give
the same pixels (and the same PNG bytes) on the same OpenCV build.  Text uses OpenCV's
Hershey fonts, which are ASCII only: write "theta1", not "θ1".
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from .kinds import MAP_KINDS
from .render import NEVER_COLOR, WIKIPEDIA_BANDS, colormap_lut

FONT = cv2.FONT_HERSHEY_SIMPLEX
INK = (25, 25, 25)
PAPER = (255, 255, 255)
FRAME = (90, 90, 90)
TEXT_SCALE = 0.42
TITLE_SCALE = 0.5
FIGURE_TITLE_SCALE = 0.6


@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle in pixels: left ``x``, top ``y``, width ``w``, height ``h``."""

    x: int
    y: int
    w: int
    h: int

    def shifted(self, dx: int, dy: int) -> "Box":
        return Box(self.x + dx, self.y + dy, self.w, self.h)

    def slices(self) -> tuple[slice, slice]:
        return slice(self.y, self.y + self.h), slice(self.x, self.x + self.w)

    def to_list(self) -> list[int]:
        return [self.x, self.y, self.w, self.h]


def blank(h: int, w: int) -> np.ndarray:
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[:] = PAPER
    return img


def text_size(text: str, scale: float = TEXT_SCALE, thickness: int = 1) -> tuple[int, int, int]:
    """``(width, height above baseline, depth below baseline)`` of ``text`` in pixels."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, thickness)
    return w, h, base


def put_text(img, text, x, y, scale=TEXT_SCALE, color=INK, thickness=1, align="left", valign="baseline"):
    """Draw ``text`` with its anchor at ``(x, y)``: ``align`` left/center/right, ``valign``
    baseline/top/middle.  Returns the box the text occupies."""
    w, h, base = text_size(text, scale, thickness)
    if align == "center":
        x -= w // 2
    elif align == "right":
        x -= w
    if valign == "top":
        y += h
    elif valign == "middle":
        y += h // 2
    cv2.putText(img, text, (int(x), int(y)), FONT, scale, color, thickness, cv2.LINE_AA)
    return Box(int(x), int(y - h), w, h + base)


def vertical_text(text: str, scale: float = TEXT_SCALE, thickness: int = 1) -> np.ndarray:
    """``text`` drawn on white and turned 90° counter-clockwise (reads bottom to top)."""
    w, h, base = text_size(text, scale, thickness)
    img = blank(h + base + 2, w + 2)
    cv2.putText(img, text, (1, h + 1), FONT, scale, INK, thickness, cv2.LINE_AA)
    return cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE)


def paste(dst: np.ndarray, src: np.ndarray, x: int, y: int) -> Box:
    h, w = src.shape[:2]
    dst[y:y + h, x:x + w] = src
    return Box(x, y, w, h)


# ------------------------------------------------------------------------------------------
# ticks


def nice_ticks(lo: float, hi: float, max_ticks: int = 7) -> list[float]:
    """Round tick values (1, 2, 5 × 10^k steps) inside [lo, hi], at most ``max_ticks``."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    span = hi - lo
    for step in _steps(span / max_ticks):
        first = math.ceil(lo / step - 1e-9)
        last = math.floor(hi / step + 1e-9)
        if last - first + 1 <= max_ticks:
            return [round(k * step, 12) + 0.0 for k in range(first, last + 1)]
    return [lo, hi]


def _steps(minimum: float):
    k = math.floor(math.log10(minimum))
    while True:
        for m in (1.0, 2.0, 5.0):
            s = m * 10.0 ** k
            if s >= minimum * (1 - 1e-12):
                yield s
        k += 1


def axis_ticks(lo: float, hi: float, max_ticks: int = 7) -> list[float]:
    """Round ticks inside [lo, hi] plus both ends of the range (unless a round tick sits
    within half a tick step of an end), so an axis always shows its range."""
    ticks = nice_ticks(lo, hi, max_ticks)
    step = (ticks[1] - ticks[0]) if len(ticks) > 1 else (hi - lo)
    out = list(ticks)
    if min(abs(t - lo) for t in ticks) > 0.5 * step:
        out.insert(0, lo)
    if min(abs(t - hi) for t in ticks) > 0.5 * step:
        out.append(hi)
    return out


def format_tick(v: float, ticks: list[float]) -> str:
    """Shortest fixed or scientific text that tells ``ticks`` apart."""
    if v == 0:
        return "0"
    big = max(abs(t) for t in ticks)
    if big >= 1e4 or big < 1e-2:
        return f"{v:.0e}".replace("e-0", "e-").replace("e+0", "e").replace("e+", "e")
    step = min((abs(b - a) for a, b in zip(ticks, ticks[1:])), default=1.0) or 1.0
    digits = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{v:.{digits}f}"


def log_ticks(lo: float, hi: float, max_ticks: int = 7) -> list[float]:
    """Powers of ten in [lo, hi] (every n-th if too many); with fewer than two, 1-2-5 steps."""
    a, b = math.log10(lo), math.log10(hi)
    exps = list(range(math.ceil(a - 1e-9), math.floor(b + 1e-9) + 1))
    if len(exps) >= 2:
        stride = max(1, math.ceil(len(exps) / max_ticks))
        return [10.0 ** e for e in exps[::stride]]
    out = [m * 10.0 ** e for e in range(math.floor(a) - 1, math.ceil(b) + 1) for m in (1, 2, 5)]
    out = [v for v in out if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)]
    if len(out) >= 3:
        return out
    # less than a decade: round linear ticks, placed on the log scale
    return [v for v in nice_ticks(lo, hi, 5) if v > 0] or [lo, hi]


# ------------------------------------------------------------------------------------------
# colourbar and legend


@dataclasses.dataclass(frozen=True)
class BarSpec:
    """A colourbar: values ``lo`` … ``hi`` (log10 if ``log``) through OpenCV colormap ``colormap``;
    ``label`` (quantity) and ``units`` are printed above it."""

    lo: float
    hi: float
    log: bool
    colormap: str
    label: str
    units: str
    missing: tuple | None = None  #: ((b, g, r), label) of a swatch under the bar, e.g. for NaN


def bar_fraction(spec: BarSpec, v: float) -> float:
    if spec.log:
        return (math.log10(v) - math.log10(spec.lo)) / (math.log10(spec.hi) - math.log10(spec.lo))
    return (v - spec.lo) / (spec.hi - spec.lo)


def colorbar(spec: BarSpec, height: int, bar_width: int = 14) -> tuple[np.ndarray, Box]:
    """A vertical colourbar ``height`` px tall (top = ``hi``) with ticks, tick labels and, above,
    ``label [units]``.  The bar's colours are the colormap's own 256 entries, chosen exactly
    as :func:`dpwarp.render.scalar_to_bgr` chooses them.  Returns (image, box of the bar)."""
    lut = colormap_lut(spec.colormap)
    ticks = log_ticks(spec.lo, spec.hi) if spec.log else nice_ticks(spec.lo, spec.hi, 6)
    labels = [format_tick(t, ticks) for t in ticks]
    head = f"{spec.label} [{spec.units}]" if spec.units else spec.label
    hw, hh, hb = text_size(head)
    lw = max((text_size(s)[0] for s in labels), default=0)
    top = hh + hb + 8
    width = max(hw + 4, bar_width + 6 + lw + 4)
    foot = 0
    if spec.missing is not None:
        mw, mh, mb = text_size(spec.missing[1])
        foot = 10 + max(bar_width, mh + mb)
        width = max(width, bar_width + 6 + mw + 2)
    img = blank(top + height + 8 + foot, width)
    put_text(img, head, 1, hh + 2)
    x0 = 1
    u = 1.0 - np.arange(height, dtype=np.float64) / max(height - 1, 1)
    idx = np.rint(np.clip(u, 0.0, 1.0) * 255.0).astype(np.uint8)
    img[top:top + height, x0:x0 + bar_width] = lut[idx][:, None, :]
    cv2.rectangle(img, (x0 - 1, top - 1), (x0 + bar_width, top + height), FRAME, 1)
    for t, s in zip(ticks, labels):
        f = bar_fraction(spec, t)
        if not 0.0 <= f <= 1.0 + 1e-9:
            continue
        y = top + int(round((1.0 - f) * (height - 1)))
        cv2.line(img, (x0 + bar_width, y), (x0 + bar_width + 3, y), INK, 1)
        put_text(img, s, x0 + bar_width + 6, y, valign="middle")
    if spec.missing is not None:
        color, text = spec.missing
        y = top + height + 10
        cv2.rectangle(img, (x0, y), (x0 + bar_width - 1, y + bar_width - 1), tuple(int(c) for c in color), -1)
        cv2.rectangle(img, (x0 - 1, y - 1), (x0 + bar_width, y + bar_width), FRAME, 1)
        put_text(img, text, x0 + bar_width + 6, y + bar_width // 2, valign="middle")
    return img, Box(x0, top, bar_width, height)


def legend(entries: list[tuple[tuple[int, int, int], str]], height: int, title: str = "") -> tuple[np.ndarray, Box]:
    """Colour swatches with labels (categorical maps), top-aligned in ``height`` px."""
    sw = 12
    line = max(text_size("Ag")[1] + text_size("Ag")[2] + 6, sw + 4)
    width = max([text_size(lbl)[0] + sw + 8 for _, lbl in entries] + [text_size(title)[0] + 2])
    rows = len(entries) + (1 if title else 0)
    img = blank(max(height, rows * line + 4), width + 2)
    y = 2
    if title:
        put_text(img, title, 1, y, valign="top")
        y += line
    top = y
    for color, lbl in entries:
        cv2.rectangle(img, (1, y), (1 + sw, y + sw), color, -1)
        cv2.rectangle(img, (1, y), (1 + sw, y + sw), FRAME, 1)
        put_text(img, lbl, sw + 6, y + sw // 2, valign="middle")
        y += line
    return img, Box(1, top, sw, y - top)


# ------------------------------------------------------------------------------------------
# panels and figures


def display_size(res: int, target: int) -> int:
    """Edge of a ``res``-pixel map shown at about ``target`` px: an integer multiple of
    ``res`` (nearest-neighbour, every map pixel a square block) or ``target`` if res is larger."""
    if res >= target:
        return target
    return res * max(1, target // res)


def scale_map(image: np.ndarray, size: int) -> np.ndarray:
    """Resize a square map image to ``size``: pixel blocks when enlarging, area average when shrinking."""
    res = image.shape[0]
    if res == size:
        return image.copy()
    interp = cv2.INTER_NEAREST if size > res else cv2.INTER_AREA
    return cv2.resize(image, (size, size), interpolation=interp)


@dataclasses.dataclass
class PanelLayout:
    """Boxes inside one panel image: the map, the colourbar/legend bar, the title text."""

    map: Box
    bar: Box
    title: Box
    size: tuple[int, int]


def panel(map_image: np.ndarray, title: str, x_range: tuple[float, float], y_range: tuple[float, float],
          side: tuple[np.ndarray, Box], display: int, x_label: str = "theta1 [rad]",
          y_label: str = "theta2 [rad]") -> tuple[np.ndarray, PanelLayout]:
    """One panel: ``title`` on top, the map (shown ``display`` px wide, θ1 along x, θ2 up
    along y) framed, with ticks and tick labels of both axes in radians and their names,
    and ``side`` (a colourbar or legend image and the box of its bar) on the right."""
    shown = scale_map(map_image, display)
    n_ticks = max(3, min(7, display // 36))  # about one label per 36 px
    xt = axis_ticks(*x_range, n_ticks)
    yt = axis_ticks(*y_range, n_ticks)
    xl = [format_tick(t, xt) for t in xt]
    yl = [format_tick(t, yt) for t in yt]
    ylab = vertical_text(y_label)
    tick_w = max(text_size(s)[0] for s in yl)
    _, th, tb = text_size("0")
    _, tth, ttb = text_size(title, TITLE_SCALE)
    left = ylab.shape[1] + 4 + tick_w + 8
    top = tth + ttb + 10
    bottom = 6 + th + tb + 6 + th + tb + 6
    side_img, side_bar = side
    right = 14 + side_img.shape[1] + 6
    sy = max(0, top - side_bar.y)  # the bar's top sits level with the map's top
    h = max(top + display + bottom, sy + side_img.shape[0] + 4)
    w = left + display + right
    img = blank(h, w)
    title_box = put_text(img, title, left + display // 2, top - ttb - 6, TITLE_SCALE, align="center")
    mbox = paste(img, shown, left, top)
    cv2.rectangle(img, (left - 1, top - 1), (left + display, top + display), FRAME, 1)
    # axes: x = theta1 left → right, y = theta2 bottom → top; ticks at value positions
    for t, s in zip(xt, xl):
        f = (t - x_range[0]) / (x_range[1] - x_range[0])
        x = left + int(round(f * (display - 1)))
        cv2.line(img, (x, top + display), (x, top + display + 4), INK, 1)
        put_text(img, s, x, top + display + 6, align="center", valign="top")
    for t, s in zip(yt, yl):
        f = (t - y_range[0]) / (y_range[1] - y_range[0])
        y = top + int(round((1.0 - f) * (display - 1)))
        cv2.line(img, (left - 5, y), (left - 1, y), INK, 1)
        put_text(img, s, left - 7, y, align="right", valign="middle")
    put_text(img, x_label, left + display // 2, top + display + 6 + th + tb + 6, align="center", valign="top")
    paste(img, ylab, 1, top + max(0, (display - ylab.shape[0]) // 2))
    sx = left + display + 14
    paste(img, side_img, sx, sy)
    return img, PanelLayout(mbox, side_bar.shifted(sx, sy), title_box, (w, h))


def grid_figure(panels: list[tuple[np.ndarray, PanelLayout]], rows: int, cols: int, title: str,
                subtitle: str = "", gap: int = 10) -> tuple[np.ndarray, list[PanelLayout], Box]:
    """Panels laid out row-major on a ``rows`` × ``cols`` grid (cells sized to the largest
    panel) under a figure ``title`` and ``subtitle``.  Returns the figure, each panel's
    layout in figure coordinates, and the title's box."""
    if len(panels) > rows * cols:
        raise ValueError(f"{len(panels)} panels do not fit a {rows}×{cols} grid")
    cw = max(p[0].shape[1] for p in panels)
    ch = max(p[0].shape[0] for p in panels)
    _, th, tb = text_size(title, FIGURE_TITLE_SCALE)
    _, sh, sb = text_size(subtitle or "A")
    head = 8 + th + tb + (6 + sh + sb if subtitle else 0) + 8
    width = max(cols * cw + (cols + 1) * gap, text_size(title, FIGURE_TITLE_SCALE)[0] + 2 * gap,
                text_size(subtitle)[0] + 2 * gap if subtitle else 0)
    height = head + rows * ch + (rows + 1) * gap
    fig = blank(height, width)
    tbox = put_text(fig, title, width // 2, 8 + th, FIGURE_TITLE_SCALE, align="center")
    if subtitle:
        put_text(fig, subtitle, width // 2, 8 + th + tb + 6 + sh, align="center")
    out = []
    for k, (img, lay) in enumerate(panels):
        r, c = divmod(k, cols)
        x = gap + c * (cw + gap) + (cw - img.shape[1]) // 2
        y = head + gap + r * (ch + gap)
        paste(fig, img, x, y)
        out.append(PanelLayout(lay.map.shifted(x, y), lay.bar.shifted(x, y), lay.title.shifted(x, y), lay.size))
    return fig, out, tbox


# ------------------------------------------------------------------------------------------
# one map as a labelled figure (the flip map and the sensitivity maps; the atlas has many)


def map_side(kind: str, lo: float, hi: float, log: bool, colormap: str, units: str, height: int,
             missing_color=None, render: str = "log", options=None) -> tuple[np.ndarray, Box]:
    """The key beside a map of ``kind``: a colourbar from ``lo`` to ``hi`` with the quantity
    and ``units``, and a swatch for NaN pixels in ``missing_color`` (BGR); for a categorical
    kind the legend of its status codes (:attr:`MapKind.legend` of ``options``, the map's
    MapOptions or the kind's own); for a map drawn with ``render="bands"`` the legend of
    the bands."""
    mk = MAP_KINDS[kind]
    default = NEVER_COLOR if render == "bands" else mk.missing_color
    miss = default if missing_color is None else tuple(int(c) for c in missing_color)
    if mk.legend is not None:
        entries = [(color, label) for _, color, label in mk.legend(mk.options_of(options))]
        return legend(entries, height, f"{mk.quantity} [{units}]")
    if render == "bands":
        entries, low = [], 0.0
        for bound, color in WIKIPEDIA_BANDS:
            entries.append((color, f"{low:g} < t <= {bound:g}"))
            low = bound
        entries.append((miss, mk.missing_label))
        return legend(entries, height, f"{mk.quantity} [{units}]")
    return colorbar(BarSpec(lo, hi, log, colormap, mk.quantity, units, (miss, "NaN: " + mk.missing_label)), height)


def map_figure(map_image: np.ndarray, title: str, subtitle: str, x_range: tuple[float, float],
               y_range: tuple[float, float], side: tuple[np.ndarray, Box], display: int) -> np.ndarray:
    """One map as a figure (BGR uint8): ``title`` and ``subtitle`` on top, the map shown
    ``display`` px wide with θ1/θ2 axes in radians, and ``side`` (from :func:`map_side`)."""
    fig, _, _ = grid_figure([panel(map_image, "", x_range, y_range, side, display)], 1, 1, title, subtitle)
    return fig


def figure_subtitle(params) -> str:
    """One line of the settings of a single map run (ASCII, for :func:`map_figure`)."""
    p = params
    return (f"{p.physics_label()} | t_max={p.t_max:g} "
            f"{p.time_unit_label} dt={p.h:g} {p.integrator} {p.precision} | {p.res}x{p.res} px")
