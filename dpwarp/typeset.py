"""Text for figures: Unicode labels (θ₁, √(l₁/g), λ, 10⁻⁶) drawn anti-aliased with the
bundled DejaVu Sans, through Pillow's FreeType, onto OpenCV/numpy BGR uint8 images.

The font ships inside the package (``dpwarp/fonts/DejaVuSans.ttf``, its licence beside
it) and is the only one used: no system font is looked up, so a figure's pixels depend on
the package and Pillow's FreeType alone.  Layout is Pillow's basic one (no shaping
library), which left-to-right Latin and Greek labels need no more than.  Sizes are in
pixels (the font's em height); positions are pixels with the origin at the top left.

Also here, as plain functions of strings: :func:`number` (a value the way a physicist
writes it: ``10⁻⁹``, ``2×10⁻³``, ``−0.5``) and :func:`unit` (dpwarp's ASCII unit names,
as its JSON files keep them, in their typeset form: ``sqrt(l1/g)`` → ``√(l₁/g)``).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

FONT_FILE = "DejaVuSans.ttf"

#: dpwarp's ASCII unit names (``RunParams.time_unit_label``, the kinds' ``units``) → typeset.
UNITS = {
    "sqrt(l1/g)": "√(l₁/g)",
    "1/sqrt(l1/g)": "√(g/l₁)",
    "s": "s",
    "1/s": "1/s",
    "rad": "rad",
    "maxV-minV": "max V − min V",
    "energy unit": "energy unit",
}

_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


class FontError(OSError):
    """The bundled figure font is missing or unreadable; the message is one line naming the
    file and what to do."""


def font_path() -> Path:
    """The bundled font file, inside the installed package (never a system font)."""
    return Path(__file__).resolve().parent / "fonts" / FONT_FILE


@functools.lru_cache(maxsize=None)
def font(size: int):
    """The bundled DejaVu Sans at ``size`` px (a Pillow FreeTypeFont, basic layout); a
    missing or damaged file raises :class:`FontError`.  The file's bytes are handed to
    FreeType (given a file name, Pillow would look for a font of that name in the system's
    font folders when the file cannot be read)."""
    import io

    from PIL import ImageFont

    path = font_path()
    try:
        data = path.read_bytes()
        return ImageFont.truetype(io.BytesIO(data), int(size), layout_engine=ImageFont.Layout.BASIC)
    except OSError as e:  # missing or unreadable file; Pillow: "unknown file format" (damaged)
        why = e.strerror or str(e)
        raise FontError(f"the figure font {path} is missing or damaged ({why}); reinstall dpwarp") from None


def check_font() -> None:
    """Load the font once (raises :class:`FontError`): commands call it before any work."""
    font(12)


@functools.lru_cache(maxsize=None)
def metrics(size: int) -> tuple[int, int, int]:
    """``(ascent, descent, cap height)`` in px of the font at ``size``: a line's room above
    and below the baseline (the same for every text, so lines align) and the height of a
    capital, which centres text on a tick."""
    f = font(size)
    ascent, descent = f.getmetrics()
    cap = -f.getbbox("H", anchor="ls")[1]
    return ascent, descent, cap


#: Unicode sub- and superscript characters → the character drawn small, lowered or raised (the
#: font's own sub/superscript glyphs are too small to read at figure sizes)
SUBSCRIPTS = dict(zip("₀₁₂₃₄₅₆₇₈₉₊₋ₐₑₒₓₕₖₗₘₙₚₛₜ", "0123456789+−aeoxhklmnpst"))
SUPERSCRIPTS = dict(zip("⁰¹²³⁴⁵⁶⁷⁸⁹⁺⁻", "0123456789+−"))
SCRIPT_SCALE = 0.72  #: a sub/superscript's size, of the text's
SUB_DROP = 0.2  #: how far a subscript's baseline sits below the text's, of the text's size
SUP_RISE = 0.36  #: how far a superscript's baseline sits above it


def runs(text: str, size: int) -> list[tuple[str, int, int]]:
    """``text`` cut into ``(characters, size px, baseline shift px (down > 0))`` runs: its
    sub- and superscript characters (:data:`SUBSCRIPTS`, :data:`SUPERSCRIPTS`) become
    plain characters at a smaller size, lowered or raised."""
    small = max(1, round(size * SCRIPT_SCALE))
    shift = {"": (size, 0), "sub": (small, round(size * SUB_DROP)), "sup": (small, -round(size * SUP_RISE))}
    out: list[list] = []
    for ch in text:
        kind = "sub" if ch in SUBSCRIPTS else "sup" if ch in SUPERSCRIPTS else ""
        ch = SUBSCRIPTS.get(ch) or SUPERSCRIPTS.get(ch) or ch
        if out and out[-1][3] == kind:
            out[-1][0] += ch
        else:
            out.append([ch, *shift[kind], kind])
    return [(t, sz, dy) for t, sz, dy, _ in out]


def width(text: str, size: int) -> int:
    """Advance width of ``text`` in px at ``size`` px (how far the next text would start)."""
    return int(math.ceil(sum(font(sz).getlength(t) for t, sz, _ in runs(text, size))))


def glyph_mask(text: str, size: int) -> tuple[np.ndarray, int, int]:
    """``(alpha, dx, dy)``: the anti-aliased coverage (uint8, 0–255, shape (h, w)) of one
    run of ``text`` (no sub/superscripts) at ``size`` px and the offset of its top-left
    corner from the run's origin on the baseline."""
    from PIL import Image, ImageDraw

    f = font(size)
    left, top, right, bottom = f.getbbox(text, anchor="ls") if text else (0, 0, 0, 0)
    if right <= left or bottom <= top:
        return np.zeros((0, 0), np.uint8), 0, 0
    im = Image.new("L", (right - left, bottom - top), 0)
    ImageDraw.Draw(im).text((-left, -top), text, fill=255, font=f, anchor="ls")
    return np.asarray(im, dtype=np.uint8), left, top


def _blend(img: np.ndarray, alpha: np.ndarray, x0: int, y0: int, color) -> None:
    h, w = alpha.shape
    a0, b0 = max(0, -y0), max(0, -x0)
    a1, b1 = min(h, img.shape[0] - y0), min(w, img.shape[1] - x0)
    if a1 <= a0 or b1 <= b0:
        return
    a = alpha[a0:a1, b0:b1, None].astype(np.uint32)
    region = img[y0 + a0:y0 + a1, x0 + b0:x0 + b1]
    ink = np.asarray(color, dtype=np.uint32)
    region[:] = ((region.astype(np.uint32) * (255 - a) + ink * a + 127) // 255).astype(np.uint8)


def draw(img: np.ndarray, text: str, x: int, y: int, size: int, color=(0, 0, 0)) -> None:
    """Blend ``text`` at ``size`` px in ``color`` (BGR) into ``img`` (h, w, 3) uint8, in
    place, with its origin (left end of the baseline) at ``(x, y)``; sub- and superscripts
    as :func:`runs` cuts them; what falls outside the image is clipped."""
    pos = float(x)
    for t, sz, dy in runs(text, size):
        alpha, mx, my = glyph_mask(t, sz)
        _blend(img, alpha, int(round(pos)) + mx, int(y) + dy + my, color)
        pos += font(sz).getlength(t)


def number(v: float, digits: int = 3, power: bool | None = None) -> str:
    """``v`` as a figure shows it: up to ``digits`` significant digits, a true minus sign,
    powers of ten as ``10⁻⁹`` or ``2×10⁻³`` (``power``: always, never, or where None, outside
    [10⁻³, 10⁴))."""
    if v == 0 or not math.isfinite(v):
        return "0" if v == 0 else str(v)
    if power is False or (power is None and 1e-3 <= abs(v) < 1e4):
        whole = max(1, math.floor(math.log10(abs(v))) + 1)  # 1234 keeps its 4 digits, not 1.23e+03
        return f"{v:.{max(digits, whole)}g}".replace("-", "−")
    mant, _, exp = f"{v:.{digits - 1}e}".partition("e")
    mant = mant.rstrip("0").rstrip(".")
    power = "10" + str(int(exp)).translate(_SUPERSCRIPT)
    sign = "−" if mant.startswith("-") else ""
    mant = mant.lstrip("-")
    return sign + (power if mant == "1" else f"{mant}×{power}")


def unit(name: str) -> str:
    """The typeset form of one of dpwarp's ASCII unit names (:data:`UNITS`); others as given."""
    return UNITS.get(name, name)
