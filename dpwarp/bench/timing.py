"""Wall-clock timing with warm-up and repeats: median and spread, never a single sample."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def stats(times: list[float]) -> dict:
    """``{"times_s", "median_s", "min_s", "max_s", "iqr_s", "spread"}`` of repeated timings
    (seconds); ``spread`` is (max − min) / median, the run-to-run variation."""
    ts = sorted(times)
    med = statistics.median(ts)
    if len(ts) >= 4:
        q = statistics.quantiles(ts, n=4)
        iqr = q[2] - q[0]
    else:
        iqr = ts[-1] - ts[0]
    return {
        "times_s": list(times),
        "median_s": med,
        "min_s": ts[0],
        "max_s": ts[-1],
        "iqr_s": iqr,
        "spread": (ts[-1] - ts[0]) / med if med > 0 else float("nan"),
    }


def repeat(fn: Callable[[], None], repeats: int, warmup: int = 1) -> dict:
    """Call ``fn`` ``warmup`` times untimed, then ``repeats`` times timed; ``fn`` must return
    only after the device has finished (it synchronises)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return stats(times)


def calibrate(run: Callable[[int], None], target_s: float, start: int = 4, max_steps: int = 1 << 22) -> int:
    """Steps ``n`` such that ``run(n)`` takes about ``target_s`` seconds: probes of
    ``start``, 16×, 256× … steps (each synchronised) until one takes ≥ target_s / 20."""
    n = max(1, start)
    while True:
        t0 = time.perf_counter()
        run(n)
        dt = time.perf_counter() - t0
        if dt >= target_s / 20 or n >= max_steps:
            break
        n = min(max_steps, n * 16)
    return int(min(max_steps, max(1, round(n * target_s / max(dt, 1e-9)))))
