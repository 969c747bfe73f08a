"""Atomic output files: each is written to a temporary name beside it, then renamed.

A failed or interrupted run leaves no half-written file under the final name, and a
set of files is committed all or nothing (:class:`Commit`).

Temporary names are ``.FINAL.dpw-TAG-PID-RANDOM.tmp``: ``RANDOM`` makes each unique to
the writer, ``TAG`` (a hash of the output prefix) marks whose they are and ``PID`` is the
writing process, so that :func:`remove_stale` deletes only what an earlier run of the
*same* prefix left behind when it was killed (its process is gone), never another
output's temporaries (``.a.npy.npy.x.tmp`` is not ``a``'s) nor those of a run still
going.  Temporaries are created with mode 0666 and ``O_EXCL``, so the kernel applies the
umask: the process umask is never read or changed (``os.umask`` is process-wide, and
worker threads write files at the same time).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
import shutil
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np


class OutputError(OSError):
    """The output location cannot be written."""


#: room :func:`check_writable` leaves after the output name for the longest suffix a command adds
#: (``.status.npy``, ``.figure.png``, ``.tiles``)
SUFFIX_ROOM = 16
#: the longest a temporary's name is beyond its final name: ``.`` + ``.dpw-TAG-PID-RANDOM.old.tmp``
#: (a PID of up to 7 digits: Linux's largest pid_max is 4194304)
TEMP_NAME_EXTRA = len(".") + len(".dpw-") + 8 + len("-") + 7 + len("-") + 8 + len(".old.tmp")


def _short(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[:n // 2] + "…" + text[-(n // 2):]


def check_writable(prefix: str | os.PathLike, suffix_room: int = SUFFIX_ROOM) -> Path:
    """Resolve an output prefix (``NAME`` → ``NAME.png`` …) and check its folder is writable
    now, and that ``NAME`` plus ``suffix_room`` characters of suffix and a temporary's
    extra characters fit in a file name there."""
    text = os.fspath(prefix)
    if text == "" or text.endswith(("/", os.sep)):
        raise OutputError(f"output name {text!r} names a folder, not a file prefix (write e.g. {text or './'}map)")
    p = Path(text).expanduser()
    if p.name in ("", ".", ".."):
        raise OutputError(f"output name {text!r} names a folder, not a file prefix")
    folder = p.parent if str(p.parent) else Path(".")
    try:
        is_dir = folder.is_dir()
    except OSError as e:
        raise OutputError(f"output folder {_short(str(folder))!r}: {e.strerror or e}") from None
    if not is_dir:
        raise OutputError(f"output folder {_short(str(folder))!r} does not exist")
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    longest = name_max - suffix_room - TEMP_NAME_EXTRA
    if len(os.fsencode(p.name)) > longest:
        raise OutputError(f"output name {_short(p.name)!r} is {len(os.fsencode(p.name))} bytes long; at most {longest} "
                          f"fit here (file names stop at {name_max} bytes, and the outputs add suffixes and "
                          "temporary names): pick a shorter --out")
    try:
        fd, probe = create_temp(folder, ".dpwarp-probe", "probe")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"cannot write in {str(folder)!r}: {e.strerror or e}") from None
    return p


def check_targets(paths: Iterable[Path], folders: Iterable[Path] = ()) -> None:
    """Fail early (:class:`OutputError`) if a final output path cannot be replaced by a
    file (``paths``: it is a folder, or another non-regular thing) or by a folder
    (``folders``: it exists and is not a folder).  Called before any work is done."""
    try:
        for p in paths:
            if p.is_symlink() and not p.exists():
                continue  # a dangling link is simply replaced
            if p.exists() and not p.is_file():
                what = "a folder" if p.is_dir() else "not a regular file"
                raise OutputError(f"{str(p)!r} is {what}; the run would replace it with a file: move it or pick another --out")
        for p in folders:
            if p.exists() and not p.is_dir():
                raise OutputError(f"{str(p)!r} exists and is not a folder; the run would replace it with one: "
                                  "move it or pick another --out")
    except OutputError:
        raise
    except OSError as e:
        raise OutputError(f"{_short(os.fspath(e.filename or p))!r}: {e.strerror or e}") from None


# temporaries -----------------------------------------------------------------------


def temp_tag(prefix: str | os.PathLike) -> str:
    """8 hex digits naming the output prefix ``prefix`` in its temporaries' names."""
    return hashlib.sha256(Path(prefix).name.encode("utf-8", "surrogateescape")).hexdigest()[:8]


def _temp_name(final_name: str, tag: str) -> str:
    return f".{final_name}.dpw-{tag}-{os.getpid()}-{secrets.token_hex(4)}.tmp"


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (this process counts as alive: its writers may be busy)."""
    if pid == os.getpid():
        return True
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except PermissionError:
        return True  # another user's process
    except (ProcessLookupError, OverflowError):
        return False
    return True


def create_temp(folder: Path, final_name: str, tag: str) -> tuple[int, Path]:
    """``(fd, path)`` of a new, empty temporary file for ``folder/final_name`` (mode
    0666 less the umask, opened for writing)."""
    for _ in range(100):
        path = Path(folder) / _temp_name(final_name, tag)
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666), path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "could not create a unique temporary file", str(folder))


def create_temp_dir(folder: Path, final_name: str, tag: str) -> Path:
    """A new, empty temporary folder for ``folder/final_name`` (mode 0777 less the umask)."""
    for _ in range(100):
        path = Path(folder) / _temp_name(final_name, tag)
        try:
            os.mkdir(path, 0o777)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "could not create a unique temporary folder", str(folder))


def remove_stale(folder: Path, final_names: Iterable[str], tag: str) -> int:
    """Delete the temporaries of ``final_names`` that carry ``tag`` and whose writing process
    is gone (left by a killed run of the same prefix), and those of this name that older
    versions wrote without a process id; others' temporaries, and those of a run still
    going, are left alone.  Returns how many were deleted."""
    n = 0
    pats = [re.compile(re.escape(f".{name}.dpw-{tag}-") + r"(?:(\d+)-)?[0-9a-f]{8}(?:\.old)?\.tmp$")
            for name in final_names]
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for e in entries:
        if not (e.name.startswith(".") and e.name.endswith(".tmp")):
            continue
        m = next((m for m in (p.match(e.name) for p in pats) if m), None)
        if m is None or (m.group(1) is not None and _process_alive(int(m.group(1)))):
            continue
        with contextlib.suppress(OSError):
            shutil.rmtree(e.path) if e.is_dir(follow_symlinks=False) else os.unlink(e.path)
            n += 1
    return n


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()


class Commit:
    """Rename a set of finished temporaries onto their final names, all or nothing.

    :meth:`add` ``(tmp, final)`` pairs (files or folders), then :meth:`run`: each final
    path that exists is first moved aside, then the temporary renamed onto it; if any
    step fails, the new ones are removed and the old ones put back, so the folder holds
    either every old output or every new one.  The set aside copies are deleted once all
    renames succeeded."""

    def __init__(self, tag: str):
        self.tag = tag
        self.pairs: list[tuple[Path, Path]] = []

    def add(self, tmp: Path, final: Path) -> None:
        self.pairs.append((Path(tmp), Path(final)))

    def run(self) -> list[Path]:
        done: list[tuple[Path, Path | None]] = []  # (final, set-aside old or None)
        try:
            for tmp, final in self.pairs:
                old = None
                if final.exists() or final.is_symlink():
                    old = final.with_name(_temp_name(final.name, self.tag)[:-4] + ".old.tmp")
                    os.replace(final, old)
                try:
                    os.replace(tmp, final)
                except BaseException:
                    if old is not None:
                        os.replace(old, final)
                    raise
                done.append((final, old))
        except BaseException:
            for final, old in reversed(done):
                with contextlib.suppress(OSError):
                    _remove(final)
                    if old is not None:
                        os.replace(old, final)
            for tmp, _ in self.pairs:
                _remove(tmp)
            raise
        for _, old in done:
            if old is not None:
                _remove(old)
        return [final for _, final in self.pairs]


# one command's outputs -------------------------------------------------------------------


class OutputPlan:
    """Every file (and folder) one command writes beside an output prefix, declared before any work.

    Making the plan checks each final path (:func:`check_targets`: a folder where a file goes,
    or a file where a folder goes, is refused with :class:`OutputError`) and deletes the
    temporaries that a killed run of the same prefix left behind (:func:`remove_stale`).
    The command then writes each output to a temporary (:meth:`temp_file`, :meth:`temp_dir`,
    or :meth:`add` for one made elsewhere) and :meth:`commit` renames them all onto their
    final names, all or nothing (:class:`Commit`): a failure at any point leaves the old set.
    As a context manager, an exception inside the block removes the temporaries.

    ``files``/``folders``: final names in ``prefix``'s folder (``NAME.png``, ``NAME_files``);
    ``checked``: more folders that must be folders if they exist but are not written
    (``NAME.tiles``, kept by the tile store); ``stale``: more names whose killed runs'
    temporaries are removed (outputs the command may write on some runs only).
    """

    def __init__(self, prefix: str | os.PathLike, files: Iterable[str], folders: Iterable[str] = (),
                 checked: Iterable[str] = (), stale: Iterable[str] = ()):
        self.prefix = Path(prefix)
        self.folder = self.prefix.parent if str(self.prefix.parent) else Path(".")
        self.tag = temp_tag(self.prefix)
        self.files = [self.folder / n for n in files]
        self.folders = [self.folder / n for n in folders]
        check_targets(self.files, self.folders + [self.folder / n for n in checked])
        remove_stale(self.folder, [p.name for p in self.files + self.folders] + list(stale), self.tag)
        self._commit = Commit(self.tag)

    @property
    def finals(self) -> list[Path]:
        """The final paths, files then folders."""
        return self.files + self.folders

    def _final(self, name: str) -> Path:
        final = self.folder / name
        if final not in self.finals:
            raise ValueError(f"{name!r} is not one of this plan's outputs")
        return final

    def temp_file(self, name: str) -> tuple[int, Path]:
        """``(fd, path)`` of a new temporary for the final file ``name`` (opened for writing)."""
        final = self._final(name)
        fd, tmp = create_temp(self.folder, final.name, self.tag)
        self._commit.add(tmp, final)
        return fd, tmp

    def temp_dir(self, name: str) -> Path:
        """A new temporary folder for the final folder ``name``."""
        final = self._final(name)
        tmp = create_temp_dir(self.folder, final.name, self.tag)
        self._commit.add(tmp, final)
        return tmp

    def write(self, name: str, data: bytes) -> None:
        """Write ``data`` to a new temporary for the final file ``name`` and flush it to disk."""
        fd, _ = self.temp_file(name)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    def add(self, tmp: Path, name: str) -> None:
        """A finished temporary made elsewhere (in this folder), to be renamed onto ``name``."""
        self._commit.add(Path(tmp), self._final(name))

    def commit(self) -> list[Path]:
        """Rename every temporary onto its final name, all or nothing; returns the final paths."""
        return self._commit.run()

    def discard(self) -> None:
        """Remove the temporaries made so far (the final paths are not touched)."""
        for tmp, _ in self._commit.pairs:
            _remove(tmp)
        self._commit.pairs.clear()

    def __enter__(self) -> "OutputPlan":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.discard()


# single files ------------------------------------------------------------------------


def atomic_write(path: Path, write: Callable[[object], None], fsync: bool = True, kind: str = "atomic") -> None:
    """Call ``write(f)`` on a new temporary file beside ``path`` (unique per writer, ``kind`` in
    its name), flush it to disk with ``fsync``, then rename it over ``path``; the temporary is
    removed on any failure."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    fd, tmp = create_temp(folder, path.name, kind)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def parse_json(text: str | bytes):
    """``json.loads``, with JSON nested too deeply to parse (a damaged or hostile file)
    reported as the ValueError of any other malformed JSON, not a RecursionError."""
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("JSON nested too deeply to read") from None


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of a BGR (OpenCV order) uint8 image."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OutputError("OpenCV could not encode the PNG")
    return buf.tobytes()


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    atomic_write(Path(path), lambda f: f.write(data))


def json_bytes(obj: dict) -> bytes:
    """``obj`` as indented, key-sorted JSON text (NumPy numbers and paths as JSON values)."""
    return (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode()


def write_json(path: Path, obj: dict) -> None:
    write_bytes(path, json_bytes(obj))


def _jsonable(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_outputs(prefix: Path, files: dict[str, Callable[[Path], None]]) -> list[Path]:
    """Write ``{suffix: writer}`` (e.g. ``{".png": …}``) beside ``prefix``, all or nothing
    (an :class:`OutputPlan`): every writer writes a temporary, then they are renamed together
    (an earlier output of the same name survives a failure)."""
    prefix = Path(prefix)
    with OutputPlan(prefix, [prefix.name + s for s in files]) as plan:
        for suffix, writer in files.items():
            fd, tmp = plan.temp_file(prefix.name + suffix)
            os.close(fd)
            writer(tmp)
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        return plan.commit()
