"""A log–log chart of throughput against resolution, drawn with OpenCV (BGR uint8)."""

from __future__ import annotations

import math

import cv2
import numpy as np

_COLORS = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
           (75, 86, 140), (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23)]


def throughput_chart(series: dict[str, list[tuple[int, float]]], title: str, width: int = 1000, height: int = 640) -> np.ndarray:
    """``series``: label → [(res, pendulum-steps per second), …].  x: res (pixels per side,
    log2 axis), y: steps/s (log10 axis).  Returns a (height, width, 3) uint8 BGR image."""
    img = np.full((height, width, 3), 255, np.uint8)
    pts = [(r, v) for s in series.values() for r, v in s if r > 0 and v > 0 and math.isfinite(v)]
    left, right, top, bottom = 90, 300, 50, 70
    x0, x1, y0, y1 = left, width - right, top, height - bottom
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (left, 30), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    if not pts:
        cv2.putText(img, "no data", (width // 2 - 40, height // 2), font, 0.7, (0, 0, 0), 1, cv2.LINE_AA)
        return img
    rlo, rhi = math.log2(min(p[0] for p in pts)), math.log2(max(p[0] for p in pts))
    vlo, vhi = math.floor(math.log10(min(p[1] for p in pts))), math.ceil(math.log10(max(p[1] for p in pts)))
    if rhi - rlo < 1:
        rlo, rhi = rlo - 0.5, rhi + 0.5
    if vhi - vlo < 1:
        vhi = vlo + 1

    def xy(r, v):
        x = x0 + (math.log2(r) - rlo) / (rhi - rlo) * (x1 - x0)
        y = y1 - (math.log10(v) - vlo) / (vhi - vlo) * (y1 - y0)
        return int(round(x)), int(round(y))

    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    for e in range(int(vlo), int(vhi) + 1):
        _, y = xy(2 ** rlo, 10.0**e)
        cv2.line(img, (x0, y), (x1, y), (225, 225, 225), 1)
        cv2.putText(img, f"1e{e}", (x0 - 55, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(int(math.ceil(rlo)), int(math.floor(rhi)) + 1):
        x, _ = xy(2.0**k, 10.0**vlo)
        cv2.line(img, (x, y0), (x, y1), (225, 225, 225), 1)
        cv2.putText(img, str(2**k), (x - 14, y1 + 20), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "resolution (pixels per side)", (x0 + (x1 - x0) // 2 - 110, height - 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "pendulum-steps/s", (10, y0 - 10), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (label, s) in enumerate(series.items()):
        color = _COLORS[i % len(_COLORS)]
        ps = [xy(r, v) for r, v in sorted(s) if r > 0 and v > 0 and math.isfinite(v)]
        for a, b in zip(ps, ps[1:]):
            cv2.line(img, a, b, color, 2, cv2.LINE_AA)
        for p in ps:
            cv2.circle(img, p, 4, color, -1, cv2.LINE_AA)
        ly = y0 + 10 + 22 * i
        cv2.line(img, (x1 + 15, ly), (x1 + 40, ly), color, 2, cv2.LINE_AA)
        cv2.putText(img, label[:34], (x1 + 45, ly + 5), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img
