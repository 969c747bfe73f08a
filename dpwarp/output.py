"""Atomic output files: each is written to a temporary name beside it, then renamed.

A failed or interrupted run leaves no half-written file under the final name.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np


class OutputError(OSError):
    """The output location cannot be written."""


def check_writable(prefix: str | os.PathLike) -> Path:
    """Resolve an output prefix (``NAME`` → ``NAME.png`` …) and check its folder is writable now."""
    p = Path(prefix).expanduser()
    if p.name in ("", ".", ".."):
        raise OutputError(f"output name {str(prefix)!r} names a folder, not a file prefix")
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"output folder {str(folder)!r} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=".dpwarp-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"cannot write in {str(folder)!r}: {e.strerror or e}") from None
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic(path: Path, write: Callable[[str], None]) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def encode_png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OutputError("OpenCV could not encode the PNG")
    return buf.tobytes()


def write_bytes(path: Path, data: bytes) -> None:
    def w(tmp):
        with open(tmp, "wb") as f:
            f.write(data)

    _atomic(Path(path), w)


def write_png(path: Path, image: np.ndarray) -> None:
    write_bytes(path, encode_png(image))


def write_npy(path: Path, array: np.ndarray) -> None:
    def w(tmp):
        with open(tmp, "wb") as f:
            np.save(f, array)

    _atomic(Path(path), w)


def write_json(path: Path, obj: dict) -> None:
    write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def _jsonable(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_outputs(prefix: Path, files: dict[str, Callable[[Path], None]]) -> list[Path]:
    """Write ``{suffix: writer}`` (e.g. ``{".png": …}``) beside ``prefix``; on failure remove
    those already written by this call, so a run leaves all its files or none."""
    done: list[Path] = []
    try:
        for suffix, writer in files.items():
            path = prefix.with_name(prefix.name + suffix)
            writer(path)
            done.append(path)
    except BaseException:
        for path in done:
            with contextlib.suppress(OSError):
                path.unlink()
        raise
    return done
