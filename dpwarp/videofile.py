"""Video files that browsers and standard players play: H.264 in MP4, VP9 in WebM (PyAV).

Encoding runs in process through PyAV (FFmpeg's libraries; its wheels bundle libx264
and libvpx), frame by frame: :class:`VideoWriter` holds no more than the frame it is
given and the encoder's own look-ahead.  The file is written under a temporary name
beside the target (:mod:`dpwarp.output`'s names, which carry the writing process's id)
and renamed when complete, so a failed, interrupted or full-disk run leaves no
half-written video under the final name; temporaries that a killed run of the same
file left are deleted when the next writer starts.

Formats (chosen by the file's suffix):

``.mp4``   H.264 (libx264), yuv420p, ``+faststart`` (the index first: a browser starts
           playing before the whole file has arrived).  Quality: x264 CRF (default 20).
``.webm``  VP9 (libvpx-vp9), yuv420p, constant quality (default CRF 32), row multithreading.

Frame sizes must be even (4:2:0 chroma is subsampled by two in both directions).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path

import numpy as np

from .output import create_temp, remove_stale, temp_tag


class VideoError(OSError):
    """The video cannot be written (no encoder, bad size, full disk …)."""


@dataclasses.dataclass(frozen=True)
class VideoFormat:
    """One container + codec: ``codec`` is FFmpeg's encoder name, ``quality`` its CRF default."""

    suffix: str
    container: str
    codec: str
    label: str
    quality: int
    quality_range: tuple[int, int]
    mime: str


FORMATS: dict[str, VideoFormat] = {
    ".mp4": VideoFormat(".mp4", "mp4", "libx264", "H.264 in MP4", 20, (0, 51), 'video/mp4; codecs="avc1.640028"'),
    ".webm": VideoFormat(".webm", "webm", "libvpx-vp9", "VP9 in WebM", 32, (0, 63), 'video/webm; codecs="vp9"'),
}

#: x264 speed presets, fastest first (``--preset``); VP9 maps them onto ``cpu-used``.
PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
_VP9_CPU_USED = {"ultrafast": 8, "superfast": 8, "veryfast": 7, "faster": 6, "fast": 5, "medium": 4,
                 "slow": 2, "slower": 1, "veryslow": 0}


def video_format(path: str | os.PathLike) -> VideoFormat:
    """The format of ``path`` by its suffix; raises VideoError for any other suffix."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise VideoError(f"{str(path)!r}: the video file must end in {' or '.join(FORMATS)}")
    return FORMATS[suffix]


def _import_av():
    try:
        import av
    except ImportError:
        raise VideoError("videos need PyAV: pip install 'dpwarp[video]' (or pip install av)") from None
    return av


def check_encoder(fmt: VideoFormat) -> None:
    """Raise VideoError unless this PyAV build can encode ``fmt``."""
    av = _import_av()
    try:
        av.codec.Codec(fmt.codec, "w")
    except Exception:
        raise VideoError(f"this PyAV/FFmpeg build has no {fmt.codec} encoder for {fmt.label}; "
                         f"pip install -U av, or write {'.webm' if fmt.suffix == '.mp4' else '.mp4'}") from None


class VideoWriter:
    """Encode RGB frames (``(height, width, 3)`` uint8) into ``path`` at ``fps`` frames per second.

    Use as a context manager: on a clean exit the file is finished and renamed into
    place; on an exception the partial file is removed.  :meth:`finish` instead finishes
    the temporary file and leaves the rename to the caller (to commit it together with
    other files, :class:`dpwarp.output.Commit`).  ``quality`` is the CRF of the format
    (lower = better, bigger), ``preset`` one of :data:`PRESETS`.  ``metadata`` (str →
    str) goes into the container's tags (e.g. ``comment``).
    """

    def __init__(self, path, width: int, height: int, fps: float, *, quality: int | None = None,
                 preset: str = "medium", metadata: dict[str, str] | None = None):
        self.path = Path(path)
        self.format = video_format(self.path)
        if width < 2 or height < 2 or width % 2 or height % 2:
            raise VideoError(f"frame size {width}×{height}: width and height must be even and at least 2 "
                             "(4:2:0 video halves the chroma resolution)")
        if preset not in PRESETS:
            raise VideoError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
        q = self.format.quality if quality is None else int(quality)
        lo, hi = self.format.quality_range
        if not lo <= q <= hi:
            raise VideoError(f"quality {q} outside {lo}–{hi} for {self.format.label}")
        check_encoder(self.format)
        av = self._av = _import_av()
        self.width, self.height, self.fps = int(width), int(height), fps
        self.frames = 0
        self._finished = False
        folder = self.path.parent if str(self.path.parent) else Path(".")
        tag = temp_tag(self.path)
        remove_stale(folder, [self.path.name], tag)
        try:
            fd, self._tmp = create_temp(folder, self.path.name, tag)  # mode 0666 less the umask
        except OSError as e:
            raise VideoError(f"cannot write in {str(folder)!r}: {e.strerror or e}") from None
        os.close(fd)
        try:
            opts = {"movflags": "+faststart"} if self.format.container == "mp4" else {}
            self._container = av.open(str(self._tmp), "w", format=self.format.container, options=opts)
            for k, v in (metadata or {}).items():
                self._container.metadata[k] = v
            rate = _rate(fps)
            if self.format.codec == "libx264":
                codec_opts = {"crf": str(q), "preset": preset}
            else:
                codec_opts = {"crf": str(q), "b": "0", "row-mt": "1", "deadline": "good",
                              "cpu-used": str(_VP9_CPU_USED[preset])}
            self._stream = self._container.add_stream(self.format.codec, rate=rate, options=codec_opts)
            self._stream.width, self._stream.height = self.width, self.height
            self._stream.pix_fmt = "yuv420p"
            # BT.709 tags: what browsers assume for HD video, and what swscale's default matrix is not
            cc = self._stream.codec_context
            cc.color_range = 1  # MPEG (limited) range
            for attr, val in (("colorspace", 1), ("color_primaries", 1), ("color_trc", 1)):
                with contextlib.suppress(AttributeError, TypeError, ValueError):
                    setattr(cc, attr, val)
        except BaseException:
            self._discard()
            raise

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame: ``rgb`` (height, width, 3) uint8, RGB order."""
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise VideoError(f"frame of shape {rgb.shape} {rgb.dtype}, expected ({self.height}, {self.width}, 3) uint8")
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame = frame.reformat(format="yuv420p", dst_colorspace="ITU709", dst_color_range="MPEG")
        self._mux(self._stream.encode(frame))
        self.frames += 1

    def finish(self) -> Path:
        """Flush the encoder and finish the file under its temporary name, on disk (fsync);
        returns that name.  The caller renames it onto :attr:`path` (or calls :meth:`abort`)."""
        if self._finished:
            return self._tmp
        try:
            self._mux(self._stream.encode(None))
            self._container.close()
            with open(self._tmp, "rb+") as f:
                os.fsync(f.fileno())
        except BaseException as e:
            self._discard()
            if isinstance(e, OSError) and not isinstance(e, VideoError):
                raise VideoError(f"cannot finish {str(self.path)!r}: {e.strerror or e}") from None
            raise
        self._finished = True
        return self._tmp

    def close(self) -> Path:
        """Flush the encoder, finish the file and move it to ``path``; returns ``path``."""
        tmp = self.finish()
        try:
            os.replace(tmp, self.path)
        except BaseException as e:
            self._discard()
            if isinstance(e, OSError):
                raise VideoError(f"cannot finish {str(self.path)!r}: {e.strerror or e}") from None
            raise
        return self.path

    def abort(self) -> None:
        """Stop and remove the partial file."""
        self._discard()

    def _mux(self, packets) -> None:
        try:
            self._container.mux(packets)
        except OSError as e:
            raise VideoError(f"cannot write {str(self.path)!r}: {e.strerror or e}") from None

    def _discard(self) -> None:
        c = getattr(self, "_container", None)
        if c is not None:
            with contextlib.suppress(Exception):
                c.close()
        with contextlib.suppress(OSError):
            self._tmp.unlink()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _rate(fps: float):
    from fractions import Fraction

    return Fraction(fps).limit_denominator(1001)


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """What a decoder finds in a video: ``frames`` decoded, size in pixels, codec, fps, duration (s)."""

    frames: int
    width: int
    height: int
    codec: str
    pix_fmt: str
    fps: float
    duration_s: float


def probe(path, keep: tuple[int, ...] = ()) -> tuple[VideoInfo, dict[int, np.ndarray]]:
    """Decode every frame of ``path``; returns its :class:`VideoInfo` and the RGB frames
    (height, width, 3) uint8 whose indices are in ``keep`` (the others are dropped as
    they come, so memory stays bounded by one frame)."""
    av = _import_av()
    kept: dict[int, np.ndarray] = {}
    try:
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            n = 0
            for frame in c.decode(s):
                if n in keep:
                    kept[n] = frame.to_ndarray(format="rgb24", src_colorspace="ITU709")
                n += 1
            fps = float(s.average_rate) if s.average_rate else 0.0
            duration = float(c.duration / 1_000_000) if c.duration else 0.0
            info = VideoInfo(n, s.codec_context.width, s.codec_context.height, s.codec_context.name,
                             s.codec_context.pix_fmt or "", fps, duration)
    except av.error.FFmpegError as e:
        raise VideoError(f"cannot decode {str(path)!r}: {e}") from None
    return info, kept
