"""Figure drawing: panels with a title, axes in radians and a colourbar (or a legend) with
units, laid out on a grid, on OpenCV/numpy images.

Every function returns BGR uint8 images (OpenCV's channel order) and, where useful, the
boxes ``(x, y, w, h)`` in pixels of what it drew, so callers (and tests) know where the
map, the colourbar and the title are.  Text is Unicode (θ₁, √(l₁/g), 10⁻⁶), drawn
anti-aliased with the bundled DejaVu Sans (:mod:`dpwarp.typeset`); lines and frames with
OpenCV.  Drawing is deterministic: the same inputs give the same pixels (and the same PNG
bytes) with the same Pillow and OpenCV builds.  Text sizes are in px (the font's em).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import cv2
import numpy as np

from . import systems
from . import typeset
from .kinds import MAP_KINDS
from .render import NEVER_COLOR, WIKIPEDIA_BANDS, colormap_lut, reachable_bands

INK = (25, 25, 25)
PAPER = (255, 255, 255)
FRAME = (90, 90, 90)
TEXT_SIZE = 13  #: tick labels, axis names, keys, subtitles (px)
TITLE_SIZE = 14  #: panel titles
FIGURE_TITLE_SIZE = 17  #: the figure's title

X_LABEL = "θ₁ [rad]"
Y_LABEL = "θ₂ [rad]"

_SUBSCRIPT = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def angle_symbol(i: int) -> str:
    """The typeset name of angle ``i`` (1-based): ``θ₃``."""
    return f"θ{str(i).translate(_SUBSCRIPT)}"


def axis_labels(params) -> tuple[str, str]:
    """The axis labels of a map of ``params``: the two angles its plane sweeps (``θ₁ [rad]``, ``θ₃ [rad]``)."""
    return tuple(f"{angle_symbol(a)} [rad]" for a in params.plane)


def _fixed_angles(p, n) -> list[str]:
    """``θ₃(0) = 0.5``: the start angles of a run's angles outside its plane (``n``: the number format)."""
    start = p.start_state()
    return [f"{angle_symbol(i + 1)}(0) = {n(start[i])}" for i in range(p.system.n) if i + 1 not in p.plane]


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


def text_size(text: str, size: int = TEXT_SIZE) -> tuple[int, int, int]:
    """``(width, room above the baseline, room below)`` of ``text`` in px at ``size`` px
    (the font's ascent and descent: the same for every text, so lines align)."""
    ascent, descent, _ = typeset.metrics(size)
    return typeset.width(text, size), ascent, descent


def put_text(img, text, x, y, size=TEXT_SIZE, color=INK, align="left", valign="baseline"):
    """Draw ``text`` (``size`` px) with its anchor at ``(x, y)``: ``align`` left/center/right,
    ``valign`` baseline/top/middle (middle: a capital's middle at ``y``).  Returns the box the
    text's line occupies (width × ascent + descent)."""
    w, h, base = text_size(text, size)
    if align == "center":
        x -= w // 2
    elif align == "right":
        x -= w
    if valign == "top":
        y += h
    elif valign == "middle":
        y += typeset.metrics(size)[2] // 2
    typeset.draw(img, text, int(x), int(y), size, color)
    return Box(int(x), int(y - h), w, h + base)


def vertical_text(text: str, size: int = TEXT_SIZE) -> np.ndarray:
    """``text`` drawn on white and turned 90° counter-clockwise (reads bottom to top)."""
    w, h, base = text_size(text, size)
    img = blank(h + base + 2, w + 2)
    typeset.draw(img, text, 1, h + 1, size, INK)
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
    """Shortest text that tells ``ticks`` apart, typeset: a true minus sign, powers of ten
    as ``10⁻⁶`` (``2×10⁻⁶``) where the ticks are large or small."""
    if v == 0:
        return "0"
    big = max(abs(t) for t in ticks)
    if big >= 1e4 or big < 1e-2:
        return typeset.number(v, 1, power=True)
    step = min((abs(b - a) for a, b in zip(ticks, ticks[1:])), default=1.0) or 1.0
    digits = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{v:.{digits}f}".replace("-", "−")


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
    """A colourbar: values ``lo`` … ``hi`` (log10 if ``log``) through OpenCV colormap
    ``colormap``; ``title`` (the quantity and its unit, typeset) is printed above it."""

    lo: float
    hi: float
    log: bool
    colormap: str
    title: str
    missing: tuple | None = None  #: ((b, g, r), label) of a swatch under the bar, e.g. for NaN


def bar_fraction(spec: BarSpec, v: float) -> float:
    if spec.log:
        return (math.log10(v) - math.log10(spec.lo)) / (math.log10(spec.hi) - math.log10(spec.lo))
    return (v - spec.lo) / (spec.hi - spec.lo)


def colorbar(spec: BarSpec, height: int, bar_width: int = 14) -> tuple[np.ndarray, Box]:
    """A vertical colourbar ``height`` px tall (top = ``hi``) with ticks, tick labels and,
    above, its title.  The bar's colours are the colormap's own 256 entries, chosen exactly
    as :func:`dpwarp.render.scalar_to_bgr` chooses them.  Returns (image, box of the bar)."""
    lut = colormap_lut(spec.colormap)
    ticks = log_ticks(spec.lo, spec.hi) if spec.log else nice_ticks(spec.lo, spec.hi, 6)
    labels = [format_tick(t, ticks) for t in ticks]
    hw, hh, hb = text_size(spec.title)
    lw = max((text_size(s)[0] for s in labels), default=0)
    top = hh + hb + 6
    width = max(hw + 4, bar_width + 6 + lw + 4)
    foot = 0
    if spec.missing is not None:
        mw, mh, mb = text_size(spec.missing[1])
        foot = 10 + max(bar_width, mh + mb)
        width = max(width, bar_width + 6 + mw + 2)
    img = blank(top + height + 8 + foot, width)
    put_text(img, spec.title, 1, hh + 1)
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
    """Colour swatches with labels (categorical maps), top-aligned in ``height`` px.
    Returns (image, box of the swatch column)."""
    sw = 12
    _, ha, hd = text_size("")
    line = max(ha + hd + 3, sw + 4)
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


def display_size(res: int | tuple[int, int], target: int) -> int | tuple[int, int]:
    """Size in px of a map of ``res`` pixels shown at about ``target`` px along its longer side.

    A square map (``res`` = N): the edge, an integer multiple of N (nearest-neighbour, every
    map pixel a square block) or ``target`` if N is larger.  A W × H map (``res`` = (W, H)):
    ``(width, height)``, both sides the same multiple k of W and H (k = ⌊target / max(W, H)⌋ ≥ 1),
    or, where the longer side exceeds ``target``, shrunk to ``target`` with the map's aspect
    (the other side ``round(target · short / long)``, at least 1)."""
    if not isinstance(res, tuple):
        if res >= target:
            return target
        return res * max(1, target // res)
    w, h = res
    long = max(w, h)
    if long >= target:
        return (max(1, round(target * w / long)), max(1, round(target * h / long)))
    k = max(1, target // long)
    return (w * k, h * k)


def display_dims(display: int | tuple[int, int]) -> tuple[int, int]:
    """``(width, height)`` in px of a :func:`display_size` (an int: a square)."""
    return tuple(display) if isinstance(display, tuple) else (display, display)


def scale_map(image: np.ndarray, size: int | tuple[int, int]) -> np.ndarray:
    """Resize a map image (H, W, 3) to ``size`` (an edge, or (width, height) px): pixel blocks
    when enlarging, area average when shrinking."""
    w, h = display_dims(size)
    if image.shape[:2] == (h, w):
        return image.copy()
    interp = cv2.INTER_NEAREST if w > image.shape[1] or h > image.shape[0] else cv2.INTER_AREA
    return cv2.resize(image, (w, h), interpolation=interp)


@dataclasses.dataclass
class PanelLayout:
    """Boxes inside one panel image: the map, the colourbar/legend bar (None where the
    figure draws one key for every panel), the title text."""

    map: Box
    bar: Box | None
    title: Box
    size: tuple[int, int]


def panel(map_image: np.ndarray, title: str, x_range: tuple[float, float], y_range: tuple[float, float],
          side: tuple[np.ndarray, Box] | None, display: int | tuple[int, int], x_label: str = X_LABEL,
          y_label: str = Y_LABEL) -> tuple[np.ndarray, PanelLayout]:
    """One panel: ``title`` on top (none if empty), the map (shown ``display`` px: an edge, or
    (width, height); θ₁ along x, θ₂ up along y) framed, with ticks and tick labels of both axes in radians and
    their names (an empty name is left out, with its room: a grid names the axes on its
    outer panels only), and ``side`` (a colourbar or legend image and the box of its bar;
    None: no key, the figure has one for every panel) on the right."""
    shown = scale_map(map_image, display)
    dw, dh = display_dims(display)
    # at most one label per 24 px (a 48-px map gets one)
    xt = axis_ticks(*x_range, max(2, min(7, dw // 24)))
    yt = axis_ticks(*y_range, max(2, min(7, dh // 24)))
    xl = [format_tick(t, xt) for t in xt]
    yl = [format_tick(t, yt) for t in yt]
    ylab = vertical_text(y_label) if y_label else np.zeros((0, 0, 3), np.uint8)
    tick_w = max(text_size(s)[0] for s in yl)
    _, th, tb = text_size("0")
    ttw, tth, ttb = text_size(title, TITLE_SIZE)
    left = (ylab.shape[1] + 4 if y_label else 2) + tick_w + 8
    top = tth + ttb + 8 if title else 8
    bottom = 6 + th + tb + (4 + th + tb if x_label else 0) + 6
    side_img, side_bar = side if side is not None else (np.zeros((0, 0, 3), np.uint8), Box(0, 0, 0, 0))
    right = 14 + side_img.shape[1] + 6 if side is not None else 10
    # the title is centred over the map where it fits, else it ends short of the key (or of the
    # panel's right edge) and the panel widens to the left to hold it
    title_x = dw // 2 - ttw // 2  # from the map's left edge
    title_end = dw + (8 if side is not None else right - 2)
    title_x = min(title_x, title_end - ttw)
    left = max(left, 2 - title_x)
    sy = max(0, top - side_bar.y)  # the bar's top sits level with the map's top
    h = max(top + dh + bottom, sy + side_img.shape[0] + 4)
    w = left + dw + right
    img = blank(h, w)
    title_box = (put_text(img, title, left + title_x, top - ttb - 6, TITLE_SIZE) if title
                 else Box(left + dw // 2, 0, 0, 0))
    mbox = paste(img, shown, left, top)
    cv2.rectangle(img, (left - 1, top - 1), (left + dw, top + dh), FRAME, 1)
    # axes: x = theta1 left → right, y = theta2 bottom → top; ticks at value positions
    for t, s in zip(xt, xl):
        f = (t - x_range[0]) / (x_range[1] - x_range[0])
        x = left + int(round(f * (dw - 1)))
        cv2.line(img, (x, top + dh), (x, top + dh + 4), INK, 1)
        put_text(img, s, x, top + dh + 5, align="center", valign="top")
    for t, s in zip(yt, yl):
        f = (t - y_range[0]) / (y_range[1] - y_range[0])
        y = top + int(round((1.0 - f) * (dh - 1)))
        cv2.line(img, (left - 5, y), (left - 1, y), INK, 1)
        put_text(img, s, left - 7, y, align="right", valign="middle")
    if x_label:
        put_text(img, x_label, left + dw // 2, top + dh + 5 + th + tb + 4, align="center", valign="top")
    if y_label:
        paste(img, ylab, 1, top + max(0, (dh - ylab.shape[0]) // 2))
    bar = None
    if side is not None:
        sx = left + dw + 14
        paste(img, side_img, sx, sy)
        bar = side_bar.shifted(sx, sy)
    return img, PanelLayout(mbox, bar, title_box, (w, h))


def grid_figure(panels: list[tuple[np.ndarray, PanelLayout]], rows: int, cols: int, title: str,
                subtitle: str = "", gap: int = 10, key: Callable[[int], tuple[np.ndarray, Box]] | None = None
                ) -> tuple[np.ndarray, list[PanelLayout], Box, Box | None]:
    """Panels laid out row-major on a ``rows`` × ``cols`` grid (cells sized to the largest
    panel) under a figure ``title`` and ``subtitle``, and, where ``key`` is given, one key
    for every panel on the right: ``key(height)`` draws it (a colourbar or legend image and
    the box of its bar) for a bar spanning the maps from the first row's top to the last
    row's bottom.  Returns the figure, each panel's layout in figure coordinates, the
    title's box and the key's bar box (None without a key)."""
    if len(panels) > rows * cols:
        raise ValueError(f"{len(panels)} panels do not fit a {rows}×{cols} grid")
    cw = max(p[0].shape[1] for p in panels)
    ch = max(p[0].shape[0] for p in panels)
    tw, th, tb = text_size(title, FIGURE_TITLE_SIZE)
    sw, sh, sb = text_size(subtitle)
    head = 8 + th + tb + (4 + sh + sb if subtitle else 0) + 6
    grid_w = cols * cw + (cols + 1) * gap
    key_img = key_box = None
    if key is not None:
        used = (len(panels) + cols - 1) // cols
        first, last = panels[0][1].map, panels[(used - 1) * cols][1].map
        span = (used - 1) * (ch + gap) + last.y + last.h - first.y
        key_img, key_box = key(span)
        grid_w += key_img.shape[1] + gap
    width = max(grid_w, tw + 2 * gap, sw + 2 * gap if subtitle else 0)
    ox = (width - grid_w) // 2  # the grid (and its key) centred under a wider title
    height = head + rows * ch + (rows + 1) * gap
    kx = ky = 0
    if key is not None:
        kx = ox + cols * cw + (cols + 1) * gap
        ky = max(0, head + gap + panels[0][1].map.y - key_box.y)
        height = max(height, ky + key_img.shape[0] + gap)
    fig = blank(height, width)
    tbox = put_text(fig, title, width // 2, 8 + th, FIGURE_TITLE_SIZE, align="center")
    if subtitle:
        put_text(fig, subtitle, width // 2, 8 + th + tb + 4 + sh, align="center")
    out = []
    for k, (img, lay) in enumerate(panels):
        r, c = divmod(k, cols)
        x = ox + gap + c * (cw + gap) + (cw - img.shape[1]) // 2
        y = head + gap + r * (ch + gap)
        paste(fig, img, x, y)
        bar = lay.bar.shifted(x, y) if lay.bar is not None else None
        out.append(PanelLayout(lay.map.shifted(x, y), bar, lay.title.shifted(x, y), lay.size))
    bar = None
    if key is not None:
        paste(fig, key_img, kx, ky)
        bar = key_box.shifted(kx, ky)
    return fig, out, tbox, bar


# ------------------------------------------------------------------------------------------
# one map as a labelled figure (the flip map and the sensitivity maps; the atlas has many)


def bands_side(t_max: float, units: str, height: int, never_color=NEVER_COLOR, bands=WIKIPEDIA_BANDS):
    """The legend of a map drawn in flip-time ``bands``: only the bands a flip time up to
    ``t_max`` (``units``, dpwarp's ASCII name) can fall in, the last one cut at ``t_max``,
    and the colour of starts that did not flip by then (or flipped after the last band)."""
    reach = reachable_bands(t_max, bands)
    entries = [(color, f"t ≤ {typeset.number(hi)}" if lo == 0 else
                f"{typeset.number(lo)} < t ≤ {typeset.number(hi)}") for lo, hi, color in reach]
    entries.append((tuple(int(c) for c in never_color), f"no flip by t = {typeset.number(reach[-1][1])}"))
    return legend(entries, height, f"flip time t [{typeset.unit(units)}]")


def map_side(kind: str, lo: float, hi: float, log: bool, colormap: str, units: str, height: int,
             missing_color=None, render: str = "log", options=None, t_max: float | None = None,
             show_missing: bool = True, params=None) -> tuple[np.ndarray, Box]:
    """The key beside a map of ``kind``: a colourbar from ``lo`` to ``hi`` titled with the
    kind's :meth:`~dpwarp.kinds.base.MapKind.key_title` for ``units`` (dpwarp's ASCII unit
    name) and, where ``show_missing`` (the map has NaN pixels), a swatch for them in
    ``missing_color`` (BGR); for a categorical kind the legend of the status codes a map of
    run ``params`` (the map's :class:`~dpwarp.params.RunParams`, needed there) can give
    (:attr:`MapKind.legend` of ``params`` and ``options``, the map's MapOptions or the
    kind's own); for a map drawn with ``render="bands"`` the legend of the bands a flip by
    ``t_max`` can reach (:func:`bands_side`)."""
    mk = MAP_KINDS[kind]
    default = NEVER_COLOR if render == "bands" else mk.missing_color
    miss = default if missing_color is None else tuple(int(c) for c in missing_color)
    own = mk.options_of(options)
    if mk.legend is not None:
        if params is None:
            raise ValueError(f"the legend of the {kind} map needs the run's params")
        entries = [(color, label) for _, color, label in mk.legend(params, own)]
        return legend(entries, height, mk.key_title(units, own))
    if render == "bands":
        if t_max is None:
            raise ValueError("the bands legend needs t_max")
        return bands_side(t_max, units, height, miss)
    swatch = (miss, mk.missing_label) if show_missing else None
    spec = BarSpec(lo, hi, log, colormap, mk.key_title(units, own), swatch)
    return colorbar(spec, height)


def map_figure(map_image: np.ndarray, title: str, subtitle: str, x_range: tuple[float, float],
               y_range: tuple[float, float], side: tuple[np.ndarray, Box], display: int | tuple[int, int],
               labels: tuple[str, str] = (X_LABEL, Y_LABEL)) -> np.ndarray:
    """One map as a figure (BGR uint8): ``title`` and ``subtitle`` on top, the map shown
    ``display`` px (an edge, or (width, height): :func:`display_size`) with its axes
    (``labels``, default θ₁/θ₂) in radians, and ``side`` (from :func:`map_side`, as high as the map)."""
    fig, _, _, _ = grid_figure([panel(map_image, "", x_range, y_range, side, display, *labels)], 1, 1, title,
                               subtitle)
    return fig


def map_title(kind: str, model: str | None) -> str:
    """The figure title: the map and the system, each once (``model`` None: several
    models, named by the panels)."""
    what = MAP_KINDS[kind].title
    what = what[:1].upper() + what[1:]
    if model is None:
        return f"{what}: double pendulum"
    try:
        system = systems.get(model)
    except ValueError:
        return f"{what}: {model}"
    return f"{what}: {system.title or model}"


def settings(params, skip: frozenset | set = frozenset()) -> list[str]:
    """The settings of a run as typeset groups (masses and lengths | run | grid), leaving
    out what ``skip`` names (the atlas's swept keys: ``m2``, ``l2``, ``t_max``, ``dt``,
    ``integrator``, ``precision``, ``omega1`` …).  With the natural time unit only the
    ratios m₂/m₁ and l₂/l₁ matter and are shown; with seconds the masses, lengths (m) and g."""
    p = params
    n = typeset.number
    t_unit = typeset.unit(p.time_unit_label)
    system = []
    if not p.system.chain:
        system.append(", ".join(f"{k} = {n(v)}" for k, v in p.system_values().items() if k not in skip))
        fixed = _fixed_angles(p, n)
        system += [", ".join(fixed)] if fixed else []
    elif not p.two_link:
        natural = p.time_unit == "natural"
        ms = [m / p.masses[0] for m in p.masses] if natural else list(p.masses)
        ls = [x / p.lengths[0] for x in p.lengths] if natural else list(p.lengths)
        system.append(("m/m₁" if natural else "m") + " = " + ", ".join(n(x) for x in ms))
        system.append(("l/l₁" if natural else "l") + " = " + ", ".join(n(x) for x in ls) + ("" if natural else " m"))
        system.append(", ".join(_fixed_angles(p, n)))
    elif p.time_unit == "natural":
        if not {"m1", "m2"} & set(skip):
            system.append(f"m₂/m₁ = {n(p.m2 / p.m1)}")
        if not {"l1", "l2"} & set(skip):
            system.append(f"l₂/l₁ = {n(p.l2 / p.l1)}")
    else:
        system += [f"{sym} = {n(getattr(p, k))}{u}" for k, sym, u in
                   (("m1", "m₁", ""), ("m2", "m₂", ""), ("l1", "l₁", " m"), ("l2", "l₂", " m"), ("g", "g", " m/s²"))
                   if k not in skip]
    omegas = [(k, sym) for k, sym in (("omega1", "ω₁(0)"), ("omega2", "ω₂(0)")) if k not in skip]
    if any(getattr(p, k) for k, _ in omegas):
        system.append(", ".join(f"{sym} = {n(getattr(p, k))}" for k, sym in omegas) + f" rad/{t_unit}")
    run = []
    if "t_max" not in skip:
        run.append(f"tₘₐₓ = {n(p.t_max)} {t_unit}")
    if p.solver.adaptive:
        run.append(f"rtol = {n(p.rtol)}")
    elif "dt" not in skip:
        run.append(f"Δt = {n(p.h)}")
    run += [getattr(p, k) for k in ("integrator", "precision") if k not in skip]
    groups = [", ".join(system), ", ".join(run)]
    if "res" not in skip:
        groups.append(f"{p.width} × {p.height} pixels")
    return [g for g in groups if g]


def figure_subtitle(params, kind: str | None = None, options=None, skip: frozenset | set = frozenset()) -> str:
    """One line of the settings of a map run (typeset, for :func:`map_figure`) and of the
    map ``kind``'s own ``options`` (its :attr:`~dpwarp.kinds.base.MapKind.subtitle`),
    leaving out what ``skip`` names (:func:`settings`; option names for the kind's); the
    system is named by the title (:func:`map_title`)."""
    groups = settings(params, skip)
    if kind is not None:
        mk = MAP_KINDS[kind]
        words = [text for key, text in mk.subtitle(params, mk.options_of(options)) if key not in skip]
        if words:
            groups.insert(len(groups) - 1 if "res" not in skip else len(groups), ", ".join(words))
    return "  |  ".join(groups)
