"""Progress bar with ETA (tqdm) on stderr, safe to update from worker threads."""

from __future__ import annotations

import sys
import threading


class Progress:
    """Counts work units (tile-steps) toward ``total``; silent when ``enabled`` is False."""

    def __init__(self, total: int, description: str = "", enabled: bool = True):
        self._lock = threading.Lock()
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                desc=description,
                unit="step",
                unit_scale=True,
                file=sys.stderr,
                dynamic_ncols=True,
                mininterval=0.5 if sys.stderr.isatty() else 10.0,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]",
            )

    def update(self, n: int) -> None:
        if self._bar is not None and n:
            with self._lock:
                self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            with self._lock:
                self._bar.close()
                self._bar = None
