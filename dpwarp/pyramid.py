"""Large outputs, built slab by slab from a tile store in bounded memory.

* ``NAME.npy``: the map's values, float64 (H, W) (or (H, W, C)), written as a standard ``.npy``
  header (:func:`numpy.lib.format.write_array_header_1_0`, the same bytes
  :func:`numpy.save` writes) followed by the rows streamed from the tiles.
* ``NAME.png``: 8-bit RGB PNG, streamed: rows are fed to zlib (level 6) as they come,
  so no full image is ever in memory.  Every row uses PNG filter 0 (None): colormapped
  maps have few distinct colours, and deflate finds their repeats better unfiltered
  (on flip maps 30–50 % smaller than Sub/Up/Paeth or OpenCV's default, and free).  Written for images up to
  :data:`PNG_MAX_PIXELS` = 2³⁰ pixels (32768²), the largest image OpenCV reads back
  (its ``CV_IO_MAX_IMAGE_PIXELS``); beyond that only the pyramid is written.
* ``NAME.dzi`` + ``NAME_files/LEVEL/COL_ROW.png``: a Deep Zoom image pyramid (the
  format OpenSeadragon and other zoomable viewers open), 256-pixel tiles, no overlap.
  Level ``L`` (0 … ``max_level`` = ⌈log2(max(W, H))⌉) is ⌈W / 2^(max_level − L)⌉ pixels
  wide and ⌈H / 2^(max_level − L)⌉ high; each level is the 2×2 box average (rounded, edge pixel repeated at odd
  sizes) of the one above.  ``NAME.html`` beside it is a dependency-free viewer
  (drag to pan, wheel to zoom, θ1/θ2 under the cursor, the view kept in the URL as
  ``#x=…&y=…&z=…``) that works from ``file://``.

Every output is written under a temporary name and renamed into place only when all
of them are complete, so a kill at any moment leaves either the previous outputs or
the new ones, never a partial file under a final name.
"""

from __future__ import annotations

import contextlib
import html
import json
import math
import os
import queue
import struct
import threading
import zlib
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from .output import OutputPlan
from .params import res_dims

PNG_MAX_PIXELS = 1 << 30
#: ``pyramid="auto"`` writes a pyramid for images above this many pixels (16384²).
PYRAMID_AUTO_PIXELS = 1 << 28
DZI_TILE = 256

Render = Callable[[np.ndarray, np.ndarray], np.ndarray]


# PNG -------------------------------------------------------------------------------


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


class PngStreamWriter:
    """Write an 8-bit RGB PNG of ``width`` × ``height`` to the binary file ``f`` row band by
    row band (:meth:`write_rows` with BGR uint8 (n, width, 3) arrays, top to bottom),
    then :meth:`close`.  Memory: a few copies of the rows passed in."""

    ROWS_PER_BATCH = 32

    def __init__(self, f, width: int, height: int, level: int = 6):
        if not (1 <= width < 2**31 and 1 <= height < 2**31):
            raise ValueError(f"PNG size {width}×{height} out of range")
        self.f, self.width, self.height = f, width, height
        self.rows_written = 0
        self._z = zlib.compressobj(level, zlib.DEFLATED, 15, 9)
        self._out = bytearray()
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)))

    def write_rows(self, bgr: np.ndarray) -> None:
        if bgr.ndim != 3 or bgr.shape[1:] != (self.width, 3) or bgr.dtype != np.uint8:
            raise ValueError(f"expected uint8 (n, {self.width}, 3), got {bgr.dtype} {bgr.shape}")
        if self.rows_written + bgr.shape[0] > self.height:
            raise ValueError("more rows than the PNG's height")
        for r0 in range(0, bgr.shape[0], self.ROWS_PER_BATCH):
            rows = bgr[r0 : r0 + self.ROWS_PER_BATCH]
            raw = np.zeros((rows.shape[0], 1 + self.width * 3), dtype=np.uint8)  # filter byte 0: None
            raw[:, 1:] = rows[:, :, ::-1].reshape(rows.shape[0], -1)
            self._out += self._z.compress(raw.data)
            if len(self._out) >= 1 << 20:
                self.f.write(_chunk(b"IDAT", bytes(self._out)))
                self._out.clear()
        self.rows_written += bgr.shape[0]

    def close(self) -> None:
        if self.rows_written != self.height:
            raise ValueError(f"PNG got {self.rows_written} of {self.height} rows")
        self._out += self._z.flush()
        self.f.write(_chunk(b"IDAT", bytes(self._out)))
        self._out.clear()
        self.f.write(_chunk(b"IEND", b""))


# Deep Zoom -------------------------------------------------------------------------


def dzi_levels(width: int, height: int) -> list[tuple[int, int]]:
    """``[(width, height)]`` of Deep Zoom levels 0 … max (level 0 is 1×1, the last is full size)."""
    top = max(0, math.ceil(math.log2(max(width, height))))
    return [(-(-width // 2 ** (top - L)), -(-height // 2 ** (top - L))) for L in range(top + 1)]


def _halve(rows: np.ndarray) -> np.ndarray:
    """2×2 box average of (2k, w, 3) uint8 rows → (k, ⌈w/2⌉, 3), rounding half up."""
    if rows.shape[1] % 2:
        rows = np.concatenate([rows, rows[:, -1:]], axis=1)
    a = rows[0::2].astype(np.uint16)
    a += rows[1::2]
    s = a[:, 0::2]
    s += a[:, 1::2]
    s += 2
    s >>= 2
    return s.astype(np.uint8)


class DeepZoomWriter:
    """Build a Deep Zoom tile pyramid in ``folder`` (the ``NAME_files`` folder) from BGR
    uint8 rows fed top to bottom (:meth:`write_rows`), then :meth:`close`.

    Each level keeps one band of ``tile`` rows plus one pending row, so memory is about
    ``2 · tile · width · 3`` bytes for the whole pyramid."""

    def __init__(self, folder: Path, width: int, height: int, tile: int = DZI_TILE):
        self.folder = Path(folder)
        self.width, self.height, self.tile = width, height, tile
        self.levels = dzi_levels(width, height)
        self.max_level = len(self.levels) - 1
        self._buf: list[np.ndarray | None] = [None] * len(self.levels)  # one band of `tile` rows per level
        self._nbuf = [0] * len(self.levels)
        self._band = [0] * len(self.levels)  # tile rows already written per level
        self._pending: list[np.ndarray | None] = [None] * len(self.levels)
        self._rows_in = [0] * len(self.levels)
        self.files = 0

    def write_rows(self, bgr: np.ndarray) -> None:
        if bgr.ndim != 3 or bgr.shape[1:] != (self.width, 3) or bgr.dtype != np.uint8:
            raise ValueError(f"expected uint8 (n, {self.width}, 3), got {bgr.dtype} {bgr.shape}")
        self._feed(self.max_level, bgr)

    def _feed(self, L: int, rows: np.ndarray) -> None:
        if rows.shape[0] == 0:
            return
        self._rows_in[L] += rows.shape[0]
        if L > 0:
            both = rows if self._pending[L] is None else np.concatenate([self._pending[L], rows])
            k = both.shape[0] // 2 * 2
            self._pending[L] = both[k:].copy() if both.shape[0] > k else None
            if k:
                self._feed(L - 1, _halve(both[:k]))
        if self._buf[L] is None:
            self._buf[L] = np.empty((self.tile, self.levels[L][0], 3), dtype=np.uint8)
        i = 0
        while i < rows.shape[0]:
            n = min(self.tile - self._nbuf[L], rows.shape[0] - i)
            self._buf[L][self._nbuf[L] : self._nbuf[L] + n] = rows[i : i + n]
            self._nbuf[L] += n
            i += n
            if self._nbuf[L] == self.tile:
                self._emit(L)

    def _emit(self, L: int) -> None:
        out = self._buf[L][: self._nbuf[L]]
        d = self.folder / str(L)
        d.mkdir(parents=True, exist_ok=True)
        r = self._band[L]
        for c, c0 in enumerate(range(0, out.shape[1], self.tile)):
            ok, buf = cv2.imencode(".png", np.ascontiguousarray(out[:, c0 : c0 + self.tile]))
            if not ok:
                raise OSError("OpenCV could not encode a pyramid tile")
            (d / f"{c}_{r}.png").write_bytes(buf.tobytes())
            self.files += 1
        self._band[L] += 1
        self._nbuf[L] = 0

    def close(self) -> None:
        for L in range(self.max_level, -1, -1):
            if L > 0 and self._pending[L] is not None:
                row = self._pending[L]
                self._pending[L] = None
                self._feed(L - 1, _halve(np.concatenate([row, row])))
            if self._nbuf[L]:
                self._emit(L)
            self._buf[L] = None
            if self._rows_in[L] != self.levels[L][1]:
                raise ValueError(f"pyramid level {L} got {self._rows_in[L]} of {self.levels[L][1]} rows")

    def dzi_xml(self, fmt: str = "png") -> str:
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<Image xmlns="http://schemas.microsoft.com/deepzoom/2008" Format="{fmt}" Overlap="0" TileSize="{self.tile}">\n'
            f'  <Size Width="{self.width}" Height="{self.height}"/>\n'
            "</Image>\n"
        )


def viewer_html(name: str, width: int, height: int, tile: int = DZI_TILE, axes: dict | None = None) -> str:
    """A self-contained HTML page that shows the pyramid ``NAME_files/`` beside it.

    ``axes``: optional ``{"x": [lo, hi], "y": [lo, hi], "x_label": …, "y_label": …}``
    (x left→right, y bottom→top) to show coordinates under the cursor."""
    cfg = {"width": width, "height": height, "tile": tile, "maxLevel": len(dzi_levels(width, height)) - 1,
           "files": f"{name}_files/", "axes": axes}
    return _VIEWER.replace("@TITLE@", html.escape(name)).replace("@CONFIG@", json.dumps(cfg))


_VIEWER = """<!doctype html>
<html><head><meta charset="utf-8"><title>@TITLE@</title>
<style>
html,body{margin:0;height:100%;overflow:hidden;background:#202020}
canvas{display:block;width:100vw;height:100vh;cursor:grab;touch-action:none}
#info{position:fixed;left:8px;bottom:8px;color:#ddd;font:12px monospace;background:rgba(0,0,0,.6);padding:3px 6px}
</style></head>
<body><canvas id="c"></canvas><div id="info"></div>
<script>
"use strict";
const C = @CONFIG@;
const cv = document.getElementById("c"), ctx = cv.getContext("2d"), info = document.getElementById("info");
const cache = new Map();
let scale = 1, ox = 0, oy = 0, dpr = 1, mouse = null;  // screen px per image px; image coords at the top-left corner
function dims(l) { const f = 2 ** (C.maxLevel - l); return [Math.ceil(C.width / f), Math.ceil(C.height / f), f]; }
function fit() { scale = Math.min(cv.width / C.width, cv.height / C.height); ox = (C.width - cv.width / scale) / 2; oy = (C.height - cv.height / scale) / 2; }
function resize() { dpr = window.devicePixelRatio || 1; cv.width = Math.round(innerWidth * dpr); cv.height = Math.round(innerHeight * dpr); }
function tileImage(l, c, r) {
  const k = l + "/" + c + "_" + r;
  let im = cache.get(k);
  if (!im) {
    im = new Image(); im.onload = draw; im.src = C.files + k + ".png"; cache.set(k, im);
    if (cache.size > 600) { cache.delete(cache.keys().next().value); }
  }
  return im;
}
function draw() {
  ctx.fillStyle = "#202020"; ctx.fillRect(0, 0, cv.width, cv.height);
  ctx.imageSmoothingEnabled = scale < 1;
  const top = Math.max(0, Math.min(C.maxLevel, C.maxLevel + Math.ceil(Math.log2(scale) - 1e-9)));
  for (let l = 0; l <= top; l++) {
    const [w, h, f] = dims(l), t = C.tile * f;
    const c0 = Math.max(0, Math.floor(ox / t)), c1 = Math.min(Math.ceil(w / C.tile) - 1, Math.floor((ox + cv.width / scale) / t));
    const r0 = Math.max(0, Math.floor(oy / t)), r1 = Math.min(Math.ceil(h / C.tile) - 1, Math.floor((oy + cv.height / scale) / t));
    for (let r = r0; r <= r1; r++) for (let c = c0; c <= c1; c++) {
      const im = tileImage(l, c, r);
      if (im.complete && im.naturalWidth) {
        ctx.drawImage(im, (c * t - ox) * scale, (r * t - oy) * scale, im.naturalWidth * f * scale, im.naturalHeight * f * scale);
      }
    }
  }
  let s = "level " + top + " of " + C.maxLevel + ", zoom " + scale.toPrecision(3);
  if (mouse && C.axes) {
    const x = ox + mouse[0] / scale, y = oy + mouse[1] / scale, a = C.axes;
    if (x >= 0 && y >= 0 && x <= C.width && y <= C.height) {
      s += "  " + a.x_label + " = " + (a.x[0] + (a.x[1] - a.x[0]) * x / C.width).toFixed(6) +
           "  " + a.y_label + " = " + (a.y[1] - (a.y[1] - a.y[0]) * y / C.height).toFixed(6);
    }
  }
  info.textContent = s;
  toHash();
}
function zoomAt(px, py, k) { const x = ox + px / scale, y = oy + py / scale; scale *= k; ox = x - px / scale; oy = y - py / scale; draw(); }
let drag = null;
cv.addEventListener("pointerdown", e => { drag = [e.clientX, e.clientY]; cv.setPointerCapture(e.pointerId); cv.style.cursor = "grabbing"; });
cv.addEventListener("pointerup", e => { drag = null; cv.style.cursor = "grab"; });
cv.addEventListener("pointermove", e => {
  mouse = [e.clientX * dpr, e.clientY * dpr];
  if (drag) { ox -= (e.clientX - drag[0]) * dpr / scale; oy -= (e.clientY - drag[1]) * dpr / scale; drag = [e.clientX, e.clientY]; }
  draw();
});
cv.addEventListener("wheel", e => { e.preventDefault(); zoomAt(e.clientX * dpr, e.clientY * dpr, Math.exp(-e.deltaY * 0.002)); }, { passive: false });
cv.addEventListener("dblclick", e => zoomAt(e.clientX * dpr, e.clientY * dpr, 2));
addEventListener("keydown", e => {
  if (e.key === "+" || e.key === "=") zoomAt(cv.width / 2, cv.height / 2, 1.5);
  else if (e.key === "-") zoomAt(cv.width / 2, cv.height / 2, 1 / 1.5);
  else if (e.key === "0") { fit(); draw(); }
});
// the view lives in the URL (#x=…&y=…&z=…: image pixel at the centre, screen px per image px) so it can be shared
function fromHash() {
  const q = new URLSearchParams(location.hash.slice(1)), x = +q.get("x"), y = +q.get("y"), z = +q.get("z");
  if (!(z > 0) || !isFinite(x) || !isFinite(y)) return false;
  scale = z * dpr; ox = x - cv.width / 2 / scale; oy = y - cv.height / 2 / scale; return true;
}
let hashTimer = null;
function toHash() {
  clearTimeout(hashTimer);
  hashTimer = setTimeout(() => history.replaceState(null, "", "#x=" + (ox + cv.width / 2 / scale).toFixed(1) +
    "&y=" + (oy + cv.height / 2 / scale).toFixed(1) + "&z=" + (scale / dpr).toPrecision(4)), 300);
}
addEventListener("resize", () => {  // keep the centre and the zoom
  const cx = ox + cv.width / 2 / scale, cy = oy + cv.height / 2 / scale, z = scale / dpr;
  resize(); scale = z * dpr; ox = cx - cv.width / 2 / scale; oy = cy - cv.height / 2 / scale; draw();
});
addEventListener("hashchange", () => { if (fromHash()) draw(); });
resize(); if (!fromHash()) fit(); draw();
</script></body></html>
"""


# assembly --------------------------------------------------------------------------


class _Feeder:
    """Run ``write(rows)`` calls of one writer in its own thread, at most ``depth`` slabs
    queued (zlib and OpenCV release the GIL, so the PNG, the pyramid and the rendering
    overlap on several cores)."""

    def __init__(self, write: Callable[[np.ndarray], None], depth: int = 2):
        self._write = write
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._t = threading.Thread(target=self._run, daemon=True, name="dpwarp-writer")
        self._t.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._write(item)
                except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
                    self._error = e

    def put(self, rows: np.ndarray) -> None:
        if self._error is not None:
            raise self._error
        self._q.put(rows)

    def finish(self) -> None:
        """Wait for every queued slab; re-raise the writer's error, if any."""
        self._q.put(None)
        self._t.join()
        if self._error is not None:
            raise self._error

    def abandon(self) -> None:
        self._error = self._error or RuntimeError("abandoned")
        with contextlib.suppress(queue.Full):
            while True:  # drain so the thread sees the end marker
                try:
                    self._q.get_nowait()
                except queue.Empty:
                    break
            self._q.put_nowait(None)
        self._t.join(timeout=60)


def output_names(name: str, *, npy: bool = True, png: bool = True, status_npy: bool = False, pyramid: bool = False,
                 extra: Iterable[str] = ()) -> tuple[list[str], list[str]]:
    """``(files, folders)``: the final names :func:`assemble` writes for prefix ``name``."""
    files = [name + s for s, on in ((".npy", npy), (".status.npy", status_npy), (".png", png)) if on]
    files += [name + s for s in extra]
    folders = []
    if pyramid:
        files += [name + ".dzi", name + ".html"]
        folders.append(name + "_files")
    return files, folders


def output_plan(prefix: Path, checked: tuple[str, ...] = (), stale: tuple[str, ...] = (), **kw) -> OutputPlan:
    """The :class:`~dpwarp.output.OutputPlan` of what :func:`assemble` writes for ``prefix``
    (keyword arguments as :func:`output_names`; ``checked``/``stale`` as the plan's): made
    before any work, it refuses a final path that cannot be replaced and removes a killed
    assembly's temporaries (those of every output it may write)."""
    prefix = Path(prefix)
    files, folders = output_names(prefix.name, **kw)
    every = [prefix.name + s for s in (".npy", ".status.npy", ".png", ".dzi", ".html", ".json", "_files")]
    return OutputPlan(prefix, files, folders, checked=checked, stale=[*every, *stale])


def want_png(res: int | tuple[int, int]) -> bool:
    """Whether a map of ``res`` (N × N, or (W, H)) gets a PNG: up to :data:`PNG_MAX_PIXELS`."""
    w, h = res_dims(res)
    return w * h <= PNG_MAX_PIXELS


def want_pyramid(res: int | tuple[int, int], mode: str) -> bool:
    """``mode``: ``on``, ``off`` or ``auto`` (on above :data:`PYRAMID_AUTO_PIXELS`, and
    always when no PNG can be written)."""
    if mode == "on":
        return True
    if mode == "off":
        return not want_png(res)
    w, h = res_dims(res)
    return w * h > PYRAMID_AUTO_PIXELS or not want_png(res)


def assemble(
    store,
    prefix: Path,
    render: Render,
    *,
    npy: bool = True,
    png: bool = True,
    status_npy: bool = False,
    pyramid: bool = False,
    axes: dict | None = None,
    max_slab_bytes: int = 8 << 20,
    png_level: int = 6,
    extra: dict[str, bytes] | None = None,
) -> list[Path]:
    """Write ``prefix``.npy / .status.npy / .png / .dzi + _files/ + .html from the finished
    tiles of ``store`` in one streaming pass.

    ``render(values (n, W) float64 (or (n, W, C) for C values a pixel), status (n, W)
    int32) -> (n, W, 3) uint8 BGR`` (W, H: the map's width and height)
    colours one slab; it must be pixelwise (a pixel's colour may depend only on that
    pixel and on constants fixed before the pass) so slabs join seamlessly.
    ``status_npy``: also ``NAME.status.npy``, the status codes as int8 (H, W).
    ``extra``: ``{suffix: bytes}`` more files (e.g. ``".json"``) renamed into place with
    the others.  All or nothing: every file is written under a temporary name and the
    set is renamed together (:class:`~dpwarp.output.Commit`), so a failure at any point
    (a damaged tile, a full disk, a kill) leaves the old outputs untouched.  Raises
    :class:`~dpwarp.tilestore.CorruptTile` if a tile fails its checksum: recompute the
    missing tiles and call again.  Returns the paths written.
    """
    prefix = Path(prefix)
    name = prefix.name
    res = store.res
    width, height = store.width, store.height
    png = png and want_png(res)
    plan = output_plan(prefix, npy=npy, png=png, status_npy=status_npy, pyramid=pyramid, extra=list(extra or {}))
    files = []
    feeders: list[_Feeder] = []

    def temp(suffix: str):
        fd, _ = plan.temp_file(name + suffix)
        f = os.fdopen(fd, "wb")
        files.append(f)
        return f

    try:
        npy_f = status_f = png_w = dzi_w = None
        if npy:
            npy_f = temp(".npy")
            ch = store.channels  # a map of several values a pixel is (H, W, C)
            np.lib.format.write_array_header_1_0(npy_f, {"descr": "<f8", "fortran_order": False,
                                                         "shape": (height, width) if ch == 1 else (height, width, ch)})
        if status_npy:
            status_f = temp(".status.npy")
            np.lib.format.write_array_header_1_0(status_f, {"descr": "|i1", "fortran_order": False,
                                                            "shape": (height, width)})
        if png:
            png_w = PngStreamWriter(temp(".png"), width, height, level=png_level)
        for suffix, data in (extra or {}).items():
            temp(suffix).write(data)
        if pyramid:
            dzi_w = DeepZoomWriter(plan.temp_dir(name + "_files"), width, height)
        if png_w is not None:
            feeders.append(_Feeder(png_w.write_rows))
        if dzi_w is not None:
            feeders.append(_Feeder(dzi_w.write_rows))
        for _, values, status in store.iter_slabs(max_slab_bytes):
            if npy_f is not None:
                npy_f.write(np.ascontiguousarray(values, dtype="<f8").data)
            if status_f is not None:
                if status.size and (status.min() < -128 or status.max() > 127):
                    raise ValueError("status codes do not fit int8")
                status_f.write(np.ascontiguousarray(status, dtype="|i1").data)
            if feeders:
                img = render(values, status)
                for fd in feeders:
                    fd.put(img)
        while feeders:
            feeders.pop(0).finish()
        if png_w is not None:
            png_w.close()
        if dzi_w is not None:
            dzi_w.close()
            temp(".dzi").write(dzi_w.dzi_xml().encode())
            temp(".html").write(viewer_html(name, width, height, dzi_w.tile, axes).encode())
        for f in files:
            f.flush()
            os.fsync(f.fileno())
            f.close()
        files.clear()
        return plan.commit()
    except BaseException:
        for fd in feeders:
            fd.abandon()
        for f in files:
            with contextlib.suppress(OSError):
                f.close()
        plan.discard()
        raise
