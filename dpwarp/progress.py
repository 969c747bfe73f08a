"""Progress bar on stderr (tqdm), safe to update from worker threads.

It counts work units toward ``total`` (the engine counts tile-steps: every tile weighs
``n_steps``) and shows, after the bar, the tiles finished, the measured rate in
pendulum-steps per second (from the finished tiles) and the time elapsed.  Its clock
starts at the first unit of work, not when it is made, so a kernel compile before the
run does not dilute the rate (the bar itself appears at that moment, so a compile
notice printed before it is not overwritten); an ETA is shown only once it rests on enough of the run
(:data:`ETA_MIN_FRACTION` of the work and :data:`ETA_MIN_SECONDS`), not on the first
launch, whose cost says little about the rest (early tiles may flip or skip at once).
"""

from __future__ import annotations

import sys
import threading
import time

#: an ETA is shown once this fraction of the work is done ...
ETA_MIN_FRACTION = 0.05
#: ... and the run has gone on this long (seconds)
ETA_MIN_SECONDS = 3.0


def format_seconds(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def _bar_class():
    from tqdm import tqdm

    class Bar(tqdm):
        """tqdm with one more field for ``bar_format``: ``{status}``."""

        def __init__(self, *a, status: str = "", **kw):
            self.status = status  # read by the first display, inside tqdm's __init__
            super().__init__(*a, **kw)

        @property
        def format_dict(self):
            d = super().format_dict
            d["status"] = self.status
            return d

    return Bar


class Progress:
    """Counts work units toward ``total``; silent when ``enabled`` is False.  ``tiles``:
    how many tiles the run computes (shown as ``done/tiles tiles``)."""

    def __init__(self, total: int, description: str = "", enabled: bool = True, tiles: int | None = None):
        self._lock = threading.Lock()
        self._bar = None
        self._enabled = bool(enabled) and int(total) > 0
        self.description = description
        self.total = max(int(total), 0)
        self.tiles = tiles
        self.tiles_done = 0
        self.pendulum_steps = 0
        self.done = 0
        self._t0: float | None = None

    @property
    def enabled(self) -> bool:
        return self._enabled

    def _start(self) -> None:
        if self._bar is None and self._enabled:
            self._t0 = time.perf_counter()
            self._bar = _bar_class()(
                total=self.total,
                desc=self.description,
                file=sys.stderr,
                dynamic_ncols=True,
                mininterval=0.5 if sys.stderr.isatty() else 10.0,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {status}",
                status=self._status(),
            )

    def _status(self) -> str:
        parts = []
        if self.tiles:
            parts.append(f"{self.tiles_done}/{self.tiles} tiles")
        elapsed = 0.0 if self._t0 is None else time.perf_counter() - self._t0
        if self.pendulum_steps and elapsed > 0:
            parts.append(f"{self.pendulum_steps / elapsed:.3g} pendulum-steps/s")
        parts.append(format_seconds(elapsed))
        f = self.done / self.total if self.total else 0.0
        if 0 < f < 1 and f >= ETA_MIN_FRACTION and elapsed >= ETA_MIN_SECONDS:
            parts.append(f"ETA {format_seconds(elapsed * (1 - f) / f)}")
        return ", ".join(parts)

    def update(self, n: int) -> None:
        """``n`` more work units are done."""
        if self._enabled and n:
            with self._lock:
                self._start()
                self.done += n
                self._bar.status = self._status()
                self._bar.update(n)

    def tile_done(self, pendulum_steps: int) -> None:
        """A tile finished, having taken ``pendulum_steps`` (for the rate)."""
        if self._enabled:
            with self._lock:
                self._start()
                self.tiles_done += 1
                self.pendulum_steps += int(pendulum_steps)
                self._bar.status = self._status()

    def close(self) -> None:
        if self._bar is not None:
            with self._lock:
                self._bar.status = self._status()
                self._bar.close()
                self._bar = None
