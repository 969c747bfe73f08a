"""Tile store: the work folder ``NAME.tiles/`` that lets a killed map run resume.

Layout::

    NAME.tiles/
        manifest.json     what the run computes (its *key*: map kind + RunParams) and the tiling

The one run using a folder holds an exclusive ``flock`` on the folder itself (not on a
file inside it, which could be deleted or replaced under a running job and admit a
second writer); the OS drops it on SIGKILL.  Each tile save checks that the path still
names the locked folder.  Where a file system cannot lock a folder, a ``lock`` file is
locked instead and its inode checked against the path after locking.
        tiles/000017.tile one file per finished tile

A tile file is self-describing and checksummed::

    b"DPWTILE1" | uint32 LE header length | 32-byte SHA-256 of the header | header (JSON)
    | zero padding to a multiple of 64 bytes | values | status

``values`` are the tile's map values, float64 little-endian (rows, cols) row-major, or
(rows, cols, C) for a map of C values a pixel (the header's ``channels``, absent for 1);
``status`` the per-pixel status codes (rows, cols), int8 when they fit, else int32.
The header holds the store key's hash, the tile geometry, SHA-256 of ``values`` and
of ``status``, the pendulum-steps taken and summary statistics (finite min/max/count,
status counts; of channel 0 where there are several, the channel the map is drawn by)
that let an image be coloured before any pixel is read.

Every file is written to a temporary name in ``tiles/`` and renamed into place, so a
file under its final name is complete unless the disk lost it afterwards; that, a
truncation or any flipped bit is caught by the sizes and checksums (header on open,
payload when the tile is read), and such a tile is deleted and computed again.  No
``fsync`` per tile: a SIGKILL cannot lose renamed data, and a power cut can only
produce tiles the checks reject.

A run is identified by its *key*, a JSON-able dict given by the caller (for flipmap:
map kind and all :class:`~dpwarp.params.RunParams` fields).  Opening a folder whose
manifest has another key is refused with a :class:`StoreError` that names the
differences (or, with ``force=True``, the old tiles are deleted).  Device, worker
count and rendering options are not part of the key: a run started on a GPU can be
finished on the CPU, and re-colouring a finished run recomputes nothing.

A *mirrored* store (``mirror=True``, recorded in the manifest; the key must say so too)
holds only the tiles of the map's top half (:func:`~dpwarp.grid.mirror_tiles`) and reads
back the whole map, the other half reflected (pixel (i, j) = (H−1−i, W−1−j)): a
point-symmetric map is computed once per pixel pair, and the folder only ever holds
computed tiles.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import stat
import struct
import threading
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from .grid import Tile, mirror_tiles, mirror_weight, mirrored_rows, tiles
from .memory import check_memory
from .output import atomic_write, parse_json
from .params import ParamError, normalise_res, res_dims
from .version import __version__

FORMAT = "dpwarp-tiles"
VERSION = 1
MAGIC = b"DPWTILE1"
_PREFIX = struct.Struct("<8sI32s")
_ALIGN = 64
_MAX_HEADER = 1 << 20
_MANIFEST_TEMP_RE = re.compile(r"^\.manifest\.json\.dpw-tile-(?:\d+-)?[0-9a-f]{8}\.tmp$")
_TILE_RE = re.compile(r"^(\d{6,})\.tile$")


class StoreError(ParamError):
    """The work folder cannot be used as asked (``option`` names the option to change).

    A :class:`~dpwarp.params.ParamError`, so the command-line tools report it in one line
    and exit 2."""


class CorruptTile(Exception):
    """A tile file failed its checksum while being read; it has been deleted."""

    def __init__(self, index: int, path: Path, why: str):
        super().__init__(f"tile {index} ({path}) is damaged: {why}; it was deleted and will be recomputed")
        self.index = index


def key_hash(key: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of ``key``."""
    return hashlib.sha256(_canonical(key)).hexdigest()


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


@dataclasses.dataclass(frozen=True, slots=True)
class TileRecord:
    """What a tile file's header says (verified against its SHA-256)."""

    index: int
    row0: int
    col0: int
    rows: int
    cols: int
    steps: int
    device: str
    values_dtype: str
    status_dtype: str
    payload_offset: int
    values_sha256: str
    status_sha256: str
    finite_min: float | None
    finite_max: float | None
    finite_count: int
    status_counts: dict  # {code (int): pixels}
    rejected: int = 0  # rejected steps (adaptive runs)
    rhs_evaluations: int = 0  # right-hand-side evaluations (adaptive runs; 0: steps × the integrator's)
    channels: int = 1  # values a pixel

    @property
    def values_bytes(self) -> int:
        return self.rows * self.cols * self.channels * np.dtype(self.values_dtype).itemsize

    @property
    def values_shape(self) -> tuple:
        return (self.rows, self.cols) if self.channels == 1 else (self.rows, self.cols, self.channels)

    @property
    def status_bytes(self) -> int:
        return self.rows * self.cols * np.dtype(self.status_dtype).itemsize

    @property
    def file_size(self) -> int:
        return self.payload_offset + self.values_bytes + self.status_bytes


@dataclasses.dataclass(frozen=True)
class StoreStats:
    """Totals over the finished tiles: ``finite_min``/``finite_max`` of the values (None
    when no value is finite), ``finite_count``, ``status_counts`` {code: pixels},
    ``steps`` (pendulum-steps), ``tiles_done``; ``rejected`` / ``rhs_evaluations`` of adaptive runs;
    ``pixels_computed`` (integrated) and ``pixels_covered`` (of the map: twice as many, less
    the middle row, where a mirrored store reflects its tiles), ``covered_steps`` (the
    pendulum-steps of the covered pixels: ``steps`` unless mirrored)."""

    finite_min: float | None
    finite_max: float | None
    finite_count: int
    status_counts: dict
    steps: int
    tiles_done: int
    rejected: int = 0
    rhs_evaluations: int = 0
    pixels_computed: int = 0
    pixels_covered: int = 0
    covered_steps: int = 0


class TileStore:
    """An open work folder (see the module docstring).  Use :meth:`open`; close it (or use
    it as a context manager) to release the lock.  :meth:`save` may be called from several
    threads at once."""

    def __init__(self, folder: Path, key: dict, res: int | tuple[int, int], tile_size: int, lock_fd: int,
                 log: Callable[[str], None], mirror: bool = False):
        self.folder = folder
        self.key = key
        self.key_sha256 = key_hash(key)
        #: the map's size: N (N × N) or (W, H), as :func:`~dpwarp.params.normalise_res` keeps it
        self.res = normalise_res(res)
        self.width, self.height = res_dims(self.res)
        self.tile_size = tile_size
        self.mirror = bool(mirror)
        self.tiles: list[Tile] = mirror_tiles(self.res, tile_size) if mirror else tiles(self.res, tile_size)
        # per-tile bookkeeping in flat arrays (a few dozen bytes a tile, whatever the count);
        # digests and offsets are read back from each tile's header when it is read
        n = len(self.tiles)
        self._done = np.zeros(n, dtype=bool)
        self._steps = np.zeros(n, dtype=np.int64)
        self._rejected = np.zeros(n, dtype=np.int64)
        self._rhs = np.zeros(n, dtype=np.int64)
        self._fmin = np.full(n, np.nan)
        self._fmax = np.full(n, np.nan)
        self._fcount = np.zeros(n, dtype=np.int64)
        self._codes: list[int] = []  # status code of each column of _counts
        self._counts = np.zeros((n, 0), dtype=np.int64)
        # full-map pixels a tile's pixel stands for (2 in a mirrored store, 1 in its middle row)
        self._weights = np.array([mirror_weight(self.res, t) if mirror else 1 for t in self.tiles], dtype=np.int64)
        self._pixels = np.array([t.pixels for t in self.tiles], dtype=np.int64)
        self._lock_fd = lock_fd
        self._lock_is_dir = stat.S_ISDIR(os.fstat(lock_fd).st_mode)
        self._mutex = threading.Lock()
        self._log = log
        self.tile_dir = folder / "tiles"

    # opening -------------------------------------------------------------------------

    @classmethod
    def open(
        cls,
        folder: str | os.PathLike,
        key: dict,
        res: int | tuple[int, int],
        tile_size: int | None = None,
        default_tile_size: int = 128,
        force: bool = False,
        log: Callable[[str], None] | None = None,
        mirror: bool = False,
    ) -> "TileStore":
        """Open (creating if needed) the work folder ``folder`` for a run with ``key`` of a map of
        ``res`` pixels (N: N × N; (W, H): W wide, H high).

        ``tile_size`` None: keep the folder's tiling, or ``default_tile_size`` for a new
        folder.  A folder holding another key, another tiling or a damaged manifest is
        refused (:class:`StoreError`) unless ``force``, which deletes its tiles first.
        A folder that another live process holds is always refused.  ``mirror``: the
        store holds only the tiles of :func:`~dpwarp.grid.mirror_tiles` (the top half of
        a point-symmetric map) and reads back the whole map; the caller's ``key`` must say
        so, since a folder's tiles are only reused for the same key.
        """
        folder = Path(folder)
        log = log or (lambda msg: None)
        _canonical(key)  # must be JSON-able, finite
        res = normalise_res(res)
        if not folder.exists():
            check_memory(res, tile_size or min(max(res_dims(res)), default_tile_size), keep_map=False)
        try:
            folder.mkdir(exist_ok=True)
        except FileExistsError:
            raise StoreError("--out", f"{folder} exists and is not a folder; pick another --out") from None
        except OSError as e:
            raise StoreError("--out", f"cannot create {folder}: {e.strerror or e}") from None
        if not folder.is_dir():
            raise StoreError("--out", f"{folder} exists and is not a folder; pick another --out")
        lock_fd = _lock(folder)
        try:
            store = cls._open_locked(folder, key, res, tile_size, default_tile_size, force, log, lock_fd, bool(mirror))
        except BaseException:
            os.close(lock_fd)
            raise
        return store

    @classmethod
    def _open_locked(cls, folder, key, res, tile_size, default_tile_size, force, log, lock_fd, mirror):
        manifest_path = folder / "manifest.json"
        tile_dir = folder / "tiles"
        if tile_dir.is_symlink() or (tile_dir.exists() and not tile_dir.is_dir()):
            raise StoreError("--out", f"{tile_dir} is not a folder; delete it (or the whole {folder}) to start afresh")
        manifest = None
        recovered = None
        damaged = None  # why an existing manifest cannot be used
        if manifest_path.exists() or manifest_path.is_symlink():
            try:
                if not manifest_path.is_file():
                    raise ValueError("not a file")
                manifest = parse_json(manifest_path.read_text())
                if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or not isinstance(manifest.get("key"), dict):
                    raise ValueError("not a dpwarp tile manifest")
                if manifest.get("version") != VERSION:
                    raise ValueError(f"tile format version {manifest.get('version')} (this dpwarp reads {VERSION})")
                ts = manifest.get("tile_size")
                if isinstance(ts, bool) or not isinstance(ts, int) or ts < 1:
                    raise ValueError(f"tile size {ts!r}")
            except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
                if not force:
                    raise StoreError(
                        "--out", f"{manifest_path} is unreadable ({e}); use --force to rebuild it from the tiles' own "
                        f"headers (those of this run are kept, the others deleted), or delete {folder} to start afresh"
                    ) from None
                manifest = None
                damaged = str(e)
                _delete(manifest_path)
        # The lock is held, so a temporary of the manifest is a write cut short by a killed run.
        for p in folder.iterdir():
            if _MANIFEST_TEMP_RE.match(p.name):
                _delete(p)
        if manifest is None:
            extra = sorted(p.name for p in folder.iterdir() if p.name not in ("lock", "tiles", "manifest.json"))
            if extra:
                raise StoreError("--out", f"{folder} is not a dpwarp tile folder (it holds {extra[0]!r}); pick another --out")
            if tile_dir.is_dir():
                # the manifest is missing or damaged: the tiles' own headers say which run they belong to
                recovered = _tile_size_from_headers(tile_dir, key_hash(key), max(res_dims(res)))
        how = "missing" if damaged is None else f"unreadable ({damaged})"

        fresh = manifest is None or force
        if manifest is not None and not force:
            if manifest["key"] != key:
                raise StoreError("--out", f"{folder} holds a run with other parameters ({_diff(manifest['key'], key)}); "
                                 "use --force to overwrite it, or another --out")
            if bool(manifest.get("mirror")) != mirror:
                raise StoreError("--no-symmetry", f"{folder} holds a run {'with' if manifest.get('mirror') else 'without'} "
                                 "the mirror; use --force to start afresh, or another --out")
            if tile_size is not None and int(manifest["tile_size"]) != tile_size:
                raise StoreError("--tile", f"{folder} was started with --tile {manifest['tile_size']}; "
                                 "leave --tile out to resume it, or use --force to start afresh")
        retiled = False
        if recovered is not None and tile_size is not None and recovered != tile_size:
            log(f"{folder}: its manifest is {how} and its tiles were made with --tile {recovered}; "
                f"they are discarded for --tile {tile_size}")
            recovered, retiled = None, True
        edge = max(res_dims(res))  # no tile is larger than the map's longer side
        if fresh:
            ts = recovered or tile_size or min(edge, default_tile_size)
        else:
            ts = int(manifest["tile_size"])
        if not 1 <= ts <= edge:
            ts = max(1, min(ts, edge))
        check_memory(res, ts, keep_map=False)
        store = cls(folder, key, res, ts, lock_fd, log, mirror)
        try:
            tile_dir.mkdir(exist_ok=True)
        except FileExistsError:
            raise StoreError("--out", f"{tile_dir} is not a folder; delete it to start afresh") from None
        if fresh and recovered is None:
            removed = store._wipe()
            if removed and manifest is not None:
                log(f"{folder}: deleted {removed} tiles of the earlier run (--force)")
            elif removed and not retiled:
                log(f"{folder}: its manifest was {how} and none of its {removed} tiles belong to this run; "
                    "they were deleted")
        store._scan()
        if fresh:
            store._write_manifest()
        if recovered is not None:
            log(f"{folder}: its manifest was {how}; kept the {store.n_done} tiles whose headers show they belong "
                "to this run, and wrote a new manifest")
        return store

    def _write_manifest(self) -> None:
        m = {
            "format": FORMAT,
            "version": VERSION,
            "key": self.key,
            "key_sha256": self.key_sha256,
            "res": list(self.res) if isinstance(self.res, tuple) else self.res,  # N, or [W, H]
            "tile_size": self.tile_size,
            "n_tiles": len(self.tiles),
            "tile_files": "tiles/NNNNNN.tile, row-major tile index; see dpwarp/tilestore.py",
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "dpwarp_version": __version__,
        }
        if self.mirror:
            if isinstance(self.res, tuple):
                m["mirror"] = ("(theta1, theta2) -> (-theta1, -theta2): the tiles hold the top H // 2 rows of the W x H "
                               "map (and the middle row of an odd H); row i below them is row H - 1 - i, columns "
                               "reversed")
            else:  # the words every square store's manifest has
                m["mirror"] = ("(theta1, theta2) -> (-theta1, -theta2): the tiles hold the top res // 2 rows (and the "
                               "middle row of an odd res); row i below them is row res - 1 - i, columns reversed")
        data = (json.dumps(m, indent=2, sort_keys=True) + "\n").encode()
        _write_atomic(self.folder / "manifest.json", data, fsync=True)

    def _wipe(self) -> int:
        """Delete every tile file (and leftover temporary) in ``tiles/``; return how many tiles."""
        n = 0
        for p in self.tile_dir.iterdir():
            if _TILE_RE.match(p.name) or (p.name.startswith(".") and p.name.endswith(".tmp")):
                n += bool(_TILE_RE.match(p.name))
                _delete(p)
        return n

    def _scan(self) -> None:
        """Record every tile file whose header checks out; delete the rest."""
        foreign = 0
        by_index = {t.index: t for t in self.tiles}
        for p in self.tile_dir.iterdir():
            if p.name.startswith(".") and p.name.endswith(".tmp"):  # a write cut short by a kill
                _delete(p)
                continue
            m = _TILE_RE.match(p.name)
            if not m:
                continue
            idx = int(m.group(1))
            try:
                if idx not in by_index:
                    raise ValueError("no such tile in this tiling")
                rec = self._read_header(p, by_index[idx])
            except _Foreign:
                foreign += 1
                _delete(p)
                continue
            except (OSError, ValueError) as e:
                self._log(f"{p}: damaged ({e}); it will be recomputed")
                _delete(p)
                continue
            self._note(rec)
        if foreign:
            self._log(f"{self.tile_dir}: deleted {foreign} tiles of another run")

    def _read_header(self, path: Path, tile: Tile) -> TileRecord:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            raise ValueError("not a regular file")
        with open(path, "rb") as f:
            head = f.read(_PREFIX.size)
            if len(head) < _PREFIX.size:
                raise ValueError("truncated header")
            magic, hlen, digest = _PREFIX.unpack(head)
            if magic != MAGIC:
                raise ValueError("not a dpwarp tile file")
            if hlen > _MAX_HEADER:
                raise ValueError("implausible header length")
            hbytes = f.read(hlen)
            size = os.fstat(f.fileno()).st_size
        if len(hbytes) != hlen or hashlib.sha256(hbytes).digest() != digest:
            raise ValueError("header checksum mismatch")
        try:
            h = parse_json(hbytes)
        except UnicodeDecodeError as e:
            raise ValueError(f"header is not JSON ({e})") from None
        if not isinstance(h, dict):
            raise ValueError("header is not a JSON object")
        if h.get("key_sha256") != self.key_sha256:
            raise _Foreign("tile of another run")
        try:
            rec = self._record(h)
        except (KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"header field missing or of the wrong type ({e})") from None
        if (rec.index, rec.row0, rec.col0, rec.rows, rec.cols) != (tile.index, tile.row0, tile.col0, tile.rows, tile.cols):
            raise ValueError("tile geometry does not match the manifest")
        if rec.values_dtype != "<f8" or rec.status_dtype not in ("|i1", "<i4"):
            raise ValueError("unexpected dtypes")
        if not 1 <= rec.channels <= 64:
            raise ValueError(f"implausible channel count {rec.channels}")
        if size != rec.file_size:
            raise ValueError(f"size {size} bytes, expected {rec.file_size} (truncated?)")
        return rec

    @staticmethod
    def _record(h: dict) -> TileRecord:
        return TileRecord(
            index=int(h["index"]), row0=int(h["row0"]), col0=int(h["col0"]), rows=int(h["rows"]), cols=int(h["cols"]),
            steps=int(h["steps"]), device=str(h["device"]), values_dtype=str(h["values_dtype"]),
            status_dtype=str(h["status_dtype"]), payload_offset=int(h["payload_offset"]),
            values_sha256=str(h["values_sha256"]), status_sha256=str(h["status_sha256"]),
            finite_min=h["finite_min"], finite_max=h["finite_max"], finite_count=int(h["finite_count"]),
            status_counts={int(k): int(v) for k, v in h["status_counts"].items()},
            rejected=int(h.get("rejected", 0)), rhs_evaluations=int(h.get("rhs_evaluations", 0)),
            channels=int(h.get("channels", 1)),
        )

    # state ---------------------------------------------------------------------------

    def _note(self, rec: TileRecord) -> None:
        with self._mutex:
            i = rec.index
            self._done[i] = True
            self._steps[i] = rec.steps
            self._rejected[i] = rec.rejected
            self._rhs[i] = rec.rhs_evaluations
            self._fmin[i] = np.nan if rec.finite_min is None else rec.finite_min
            self._fmax[i] = np.nan if rec.finite_max is None else rec.finite_max
            self._fcount[i] = rec.finite_count
            self._counts[i] = 0
            for code, c in rec.status_counts.items():
                if code not in self._codes:
                    self._codes.append(code)
                    self._counts = np.pad(self._counts, ((0, 0), (0, 1)))
                self._counts[i, self._codes.index(code)] = c

    @property
    def n_done(self) -> int:
        return int(self._done.sum())

    def missing(self) -> list[Tile]:
        """Tiles without a (header-valid) file, in row-major order."""
        with self._mutex:
            return [t for t, d in zip(self.tiles, self._done) if not d]

    def record(self, index: int) -> TileRecord:
        """The header of finished tile ``index``, read back and checked (a bad one is
        deleted and raises :class:`CorruptTile`)."""
        path = self.path(index)
        try:
            return self._read_header(path, self.tiles[index])
        except (OSError, ValueError) as e:
            self.discard(index)
            raise CorruptTile(index, path, str(e)) from None

    @property
    def complete(self) -> bool:
        return not self.missing()

    @property
    def channels(self) -> int:
        """Values a pixel of the finished tiles (1 when none is finished)."""
        with self._mutex:
            done = [i for i, d in enumerate(self._done) if d]
        return self.record(done[0]).channels if done else 1

    def path(self, index: int) -> Path:
        return self.tile_dir / f"{index:06d}.tile"

    def stats(self) -> StoreStats:
        """Totals over the finished tiles.  Of a mirrored store, the counts of pixels
        (``finite_count``, ``status_counts``, ``pixels_covered``) are those of the map the
        tiles stand for (each tile and its reflection); the costs (``steps``, ``rejected``,
        ``rhs_evaluations``, ``pixels_computed``) are what was integrated, and
        ``covered_steps`` what integrating every covered pixel would have cost."""
        with self._mutex:
            d = self._done
            fmin, fmax = self._fmin[d], self._fmax[d]
            has = np.isfinite(fmin)
            w = self._weights[d]
            counts = {code: int((w * self._counts[d, k]).sum()) for k, code in enumerate(self._codes)}
            px = self._pixels[d]
            return StoreStats(
                finite_min=float(fmin[has].min()) if has.any() else None,
                finite_max=float(fmax[has].max()) if has.any() else None,
                finite_count=int((w * self._fcount[d]).sum()),
                status_counts={c: n for c, n in counts.items() if n},
                steps=int(self._steps[d].sum()),
                tiles_done=int(d.sum()),
                rejected=int(self._rejected[d].sum()),
                rhs_evaluations=int(self._rhs[d].sum()),
                pixels_computed=int(px.sum()),
                pixels_covered=int((w * px).sum()),
                covered_steps=int((w * self._steps[d]).sum()),
            )

    # writing -------------------------------------------------------------------------

    def save(self, tile: Tile, values: np.ndarray, status: np.ndarray, steps: int, device: str = "", *,
             rejected: int = 0, rhs_evaluations: int = 0) -> TileRecord:
        """Write one finished tile: ``values`` float64 (rows, cols) or (rows, cols, C),
        ``status`` integer codes (rows, cols), ``steps`` pendulum-steps taken (``rejected``
        steps and ``rhs_evaluations`` of adaptive runs); atomically (temporary file + rename)."""
        shape = (tile.rows, tile.cols)
        v = np.ascontiguousarray(values, dtype="<f8")
        s = np.asarray(status)
        if v.shape[:2] != shape or v.ndim not in (2, 3) or s.shape != shape:
            raise ValueError(f"tile {tile.index}: arrays {v.shape}/{s.shape}, expected {shape}")
        channels = 1 if v.ndim == 2 else v.shape[2]
        small = s.size == 0 or (int(s.min()) >= -128 and int(s.max()) <= 127)
        s = np.ascontiguousarray(s, dtype="|i1" if small else "<i4")
        v0 = v if channels == 1 else v[..., 0]  # the statistics of the channel the map is drawn by
        finite = np.isfinite(v0)
        n_fin = int(finite.sum())
        codes, counts = np.unique(s, return_counts=True)
        vb, sb = v.tobytes(), s.tobytes()
        header = {
            "key_sha256": self.key_sha256,
            "index": tile.index, "row0": tile.row0, "col0": tile.col0, "rows": tile.rows, "cols": tile.cols,
            "steps": int(steps), "device": str(device),
            "values_dtype": "<f8", "status_dtype": s.dtype.str,
            "values_sha256": hashlib.sha256(vb).hexdigest(), "status_sha256": hashlib.sha256(sb).hexdigest(),
            "finite_min": float(v0[finite].min()) if n_fin else None,
            "finite_max": float(v0[finite].max()) if n_fin else None,
            "finite_count": n_fin,
            "status_counts": {str(int(c)): int(n) for c, n in zip(codes, counts)},
        }
        if channels > 1:
            header["channels"] = channels
        if rejected or rhs_evaluations:
            header["rejected"] = int(rejected)
            header["rhs_evaluations"] = int(rhs_evaluations)
        # the payload offset depends on the header length, which depends on the offset's digits
        header["payload_offset"] = 0
        for _ in range(3):
            hb = json.dumps(header, sort_keys=True).encode()
            off = -(-(_PREFIX.size + len(hb)) // _ALIGN) * _ALIGN
            if header["payload_offset"] == off:
                break
            header["payload_offset"] = off
        hb = json.dumps(header, sort_keys=True).encode()
        prefix = _PREFIX.pack(MAGIC, len(hb), hashlib.sha256(hb).digest())
        pad = b"\0" * (header["payload_offset"] - _PREFIX.size - len(hb))
        path = self.path(tile.index)
        self._check_folder()
        _write_atomic(path, [prefix, hb, pad, vb, sb], fsync=False)
        rec = self._read_header(path, tile)
        self._note(rec)
        return rec

    def _check_folder(self) -> None:
        """The folder path must still name the folder this store locked (not one that was
        deleted, or renamed away, and made anew by another run)."""
        try:
            ok = _same_file(os.stat(self.folder), os.fstat(self._lock_fd)) if self._lock_is_dir else \
                _same_file(os.stat(self.folder / "lock"), os.fstat(self._lock_fd))
        except OSError:
            ok = False
        if not ok:
            raise StoreError("--out", f"{self.folder} was deleted or replaced while this run used it; "
                             "its tiles are no longer where this run writes them: rerun the command")

    def discard(self, index: int) -> None:
        """Forget and delete one tile (it will be recomputed)."""
        with self._mutex:
            self._done[index] = False
            self._steps[index] = self._fcount[index] = 0
            self._rejected[index] = self._rhs[index] = 0
            self._fmin[index] = self._fmax[index] = np.nan
            self._counts[index] = 0
        with contextlib.suppress(FileNotFoundError):
            self.path(index).unlink()

    # reading -------------------------------------------------------------------------

    def load(self, index: int) -> tuple[np.ndarray, np.ndarray, int]:
        """``(values float64 (rows, cols), status int32 (rows, cols), steps)`` of a finished
        tile, checksums verified (raises :class:`CorruptTile` after deleting a bad file)."""
        rec = self.record(index)
        path = self.path(index)
        try:
            with open(path, "rb") as f:
                f.seek(rec.payload_offset)
                vb = f.read(rec.values_bytes)
                sb = f.read(rec.status_bytes)
        except OSError as e:
            self.discard(index)
            raise CorruptTile(index, path, str(e)) from None
        why = _check(rec, vb, sb)
        if why:
            self.discard(index)
            raise CorruptTile(index, path, why)
        shape = (rec.rows, rec.cols)
        return (np.frombuffer(vb, "<f8").reshape(rec.values_shape).copy(),
                np.frombuffer(sb, rec.status_dtype).reshape(shape).astype(np.int32), rec.steps)

    def iter_slabs(self, max_bytes: int = 32 << 20) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Stream the finished map top to bottom in slabs of whole image rows.

        Yields ``(row0, values float64 (n, W) or (n, W, C), status int32 (n, W))`` (W: the map's
        width) with about ``max_bytes`` of values per slab (at least one row), so memory stays bounded
        whatever the resolution.  Every tile's checksums are verified before the last
        slab holding its rows is yielded; a damaged tile raises :class:`CorruptTile`
        (its file deleted) and the caller should recompute and start again.  A mirrored
        store (:attr:`mirror`) yields the whole W × H map: its own rows, then
        the rest as its top rows reflected (read bottom up, rows and columns reversed;
        each tile's checksums verified again before its rows are read).
        """
        if not self.complete:
            raise RuntimeError(f"{len(self.missing())} tiles are not finished")
        width, height = self.width, self.height
        slab_rows = max(1, int(max_bytes) // (width * 8 * self.channels))
        by_row: dict[int, list[Tile]] = {}
        for t in self.tiles:
            by_row.setdefault(t.row0, []).append(t)
        for row0 in sorted(by_row):
            for s0, values, status in self._band_slabs(by_row[row0], slab_rows, reverse=False):
                yield row0 + s0, values, status
        if self.mirror:
            for row0 in sorted((r for r in by_row if r < mirrored_rows(self.res)), reverse=True):
                band = by_row[row0]
                for s0, values, status in self._band_slabs(band, slab_rows, reverse=True):
                    n = values.shape[0]
                    yield (height - row0 - s0 - n, np.ascontiguousarray(values[::-1, ::-1]),
                           np.ascontiguousarray(status[::-1, ::-1]))

    def _band_slabs(self, band: list[Tile], slab_rows: int, reverse: bool):
        """``(s0, values, status)`` slabs of ``slab_rows`` rows (from row ``s0`` of the band) of
        one band of tiles side by side, top down (checksums verified before the last slab is
        yielded) or, with ``reverse``, bottom up (checksums verified first)."""
        width = self.width
        files = []
        try:
            recs = [self.record(t.index) for t in band]
            for t in band:
                try:
                    files.append(open(self.path(t.index), "rb"))
                except OSError as e:
                    self.discard(t.index)
                    raise CorruptTile(t.index, self.path(t.index), str(e)) from None
            if reverse:
                for t, rec, f in zip(band, recs, files):
                    self._verify(t, rec, f)
            hv = [hashlib.sha256() for _ in band]
            hs = [hashlib.sha256() for _ in band]
            band_rows = band[0].rows
            starts = list(range(0, band_rows, slab_rows))
            for s0 in (reversed(starts) if reverse else starts):
                n = min(slab_rows, band_rows - s0)
                ch = recs[0].channels
                values = np.empty((n, width) if ch == 1 else (n, width, ch), dtype=np.float64)
                status = np.empty((n, width), dtype=np.int32)
                for k, (t, rec, f) in enumerate(zip(band, recs, files)):
                    if rec.channels != ch:
                        self.discard(t.index)
                        raise CorruptTile(t.index, self.path(t.index), "channel count differs from the other tiles'")
                    cs = slice(t.col0, t.col0 + t.cols)
                    vsz = np.dtype(rec.values_dtype).itemsize * ch  # bytes of one pixel's values
                    ssz = np.dtype(rec.status_dtype).itemsize
                    f.seek(rec.payload_offset + s0 * t.cols * vsz)
                    vb = f.read(n * t.cols * vsz)
                    f.seek(rec.payload_offset + rec.values_bytes + s0 * t.cols * ssz)
                    sb = f.read(n * t.cols * ssz)
                    if len(vb) != n * t.cols * vsz or len(sb) != n * t.cols * ssz:
                        self.discard(t.index)
                        raise CorruptTile(t.index, self.path(t.index), "file shorter than its header says")
                    hv[k].update(vb)
                    hs[k].update(sb)
                    values[:, cs] = np.frombuffer(vb, "<f8").reshape(values[:, cs].shape)
                    status[:, cs] = np.frombuffer(sb, rec.status_dtype).reshape(n, t.cols)
                if not reverse and s0 + n >= band_rows:
                    for k, (t, rec) in enumerate(zip(band, recs)):
                        if hv[k].hexdigest() != rec.values_sha256 or hs[k].hexdigest() != rec.status_sha256:
                            self.discard(t.index)
                            raise CorruptTile(t.index, self.path(t.index), "checksum mismatch")
                yield s0, values, status
        finally:
            for f in files:
                f.close()

    def _verify(self, tile: Tile, rec: TileRecord, f, chunk: int = 8 << 20) -> None:
        """Check a tile file's payload against its header's digests, reading ``chunk`` bytes at a
        time (raises :class:`CorruptTile` after deleting a bad file)."""
        for offset, size, want in ((rec.payload_offset, rec.values_bytes, rec.values_sha256),
                                   (rec.payload_offset + rec.values_bytes, rec.status_bytes, rec.status_sha256)):
            h = hashlib.sha256()
            f.seek(offset)
            left = size
            while left:
                b = f.read(min(chunk, left))
                if not b:
                    self.discard(tile.index)
                    raise CorruptTile(tile.index, self.path(tile.index), "file shorter than its header says")
                h.update(b)
                left -= len(b)
            if h.hexdigest() != want:
                self.discard(tile.index)
                raise CorruptTile(tile.index, self.path(tile.index), "checksum mismatch")

    # closing -------------------------------------------------------------------------

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def remove(self) -> None:
        """Delete the whole work folder (its tiles, manifest and lock) and close the store."""
        self._wipe()
        with contextlib.suppress(OSError):
            self.tile_dir.rmdir()
        for name in ("manifest.json", "lock"):
            _delete(self.folder / name)
        self.close()
        with contextlib.suppress(OSError):
            self.folder.rmdir()

    def __enter__(self) -> "TileStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check(rec: TileRecord, vb: bytes, sb: bytes) -> str | None:
    if len(vb) != rec.values_bytes or len(sb) != rec.status_bytes:
        return "file shorter than its header says"
    if hashlib.sha256(vb).hexdigest() != rec.values_sha256 or hashlib.sha256(sb).hexdigest() != rec.status_sha256:
        return "checksum mismatch"
    return None


class _Foreign(ValueError):
    """A tile file of another run (another key)."""


def _same_file(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _delete(p: Path) -> None:
    """Remove a file, link or (a stray) folder of our work folder; missing is fine."""
    with contextlib.suppress(FileNotFoundError):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _busy(folder: Path) -> StoreError:
    return StoreError("--out", f"{folder} is in use by another running job; wait for it or pick another --out")


def _lock(folder: Path) -> int:
    """An fd holding an exclusive flock on ``folder`` itself (see the module docstring);
    a ``lock`` file, inode-checked, where the file system cannot lock a folder."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        if not _same_file(os.stat(folder), os.fstat(fd)):
            raise _busy(folder)  # the folder was swapped while we opened it
        return fd
    except OSError as e:
        os.close(fd)
        if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise _busy(folder) from None
        if e.errno not in (errno.EBADF, errno.EINVAL, errno.ENOLCK, errno.EOPNOTSUPP):
            raise
    except BaseException:
        os.close(fd)
        raise
    return _lock_file(folder)


def _lock_file(folder: Path) -> int:
    path = folder / "lock"
    for _ in range(10):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as e:
            raise StoreError("--out", f"cannot use {path} as a lock ({e.strerror or e}); delete it") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise StoreError("--out", f"{path} is not a file; delete it")
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise _busy(folder) from None
            raise
        except BaseException:
            os.close(fd)
            raise
        try:
            same = _same_file(os.stat(path), os.fstat(fd))
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)  # the file was replaced between open and flock: lock the new one
    raise _busy(folder)


def _write_atomic(path: Path, data, fsync: bool) -> None:
    """Write ``data`` (bytes or a list of bytes) to a temporary file beside ``path``, then
    rename.  The temporary is created with mode 0666 so the kernel applies the umask
    (the process umask is never touched: tiles are saved from several threads at once)."""
    parts = [data] if isinstance(data, (bytes, bytearray, memoryview)) else data

    def write(f):
        for part in parts:
            f.write(part)

    atomic_write(path, write, fsync, "tile")


def _tile_size_from_headers(tile_dir: Path, key_sha256: str, edge: int) -> int | None:
    """The tile edge of the tiles in ``tile_dir`` that belong to run ``key_sha256`` (read
    from their headers: the largest tile edge, at most the map's longer side ``edge``), or
    None when none does."""
    best = 0
    for p in tile_dir.iterdir():
        if not _TILE_RE.match(p.name):
            continue
        try:
            if not stat.S_ISREG(os.lstat(p).st_mode):
                continue
            with open(p, "rb") as f:
                magic, hlen, digest = _PREFIX.unpack(f.read(_PREFIX.size))
                hb = f.read(min(hlen, _MAX_HEADER))
            if magic != MAGIC or hashlib.sha256(hb).digest() != digest:
                continue
            h = parse_json(hb)
            if isinstance(h, dict) and h.get("key_sha256") == key_sha256:
                best = max(best, int(h["rows"]), int(h["cols"]))
        except (OSError, ValueError, KeyError, TypeError, struct.error):
            continue
    return min(best, edge) if best else None


def manifest_key(folder) -> dict | None:
    """The key in ``folder``'s manifest, read without taking the lock (None when there is no
    readable manifest); for choosing how to open it, which checks it again under the lock."""
    try:
        m = parse_json((Path(folder) / "manifest.json").read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return m.get("key") if isinstance(m, dict) and isinstance(m.get("key"), dict) else None


def tiles_folder(prefix) -> Path:
    """The work folder of output prefix ``NAME``: ``NAME.tiles``."""
    p = Path(prefix)
    return p.with_name(p.name + ".tiles")


def _diff(old: dict, new: dict, prefix: str = "") -> str:
    """Short human description of how two keys differ: ``t_max 100 there, 50 here; …``."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<unset>"), new.get(k, "<unset>")
        if isinstance(a, dict) and isinstance(b, dict):
            sub = _diff(a, b, prefix + k + ".")
            if sub:
                out.append(sub)
        elif a != b:
            out.append(f"{prefix}{k} {a!r} there, {b!r} here")
    return "; ".join(out[:4]) + ("; …" if len(out) > 4 else "")
