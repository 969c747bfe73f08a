"""A pytest plugin that records which Warp modules each test builds or loads, and how long each took.

Enabled by ``DPWARP_COMPILE_LOG=FILE`` (see tests/conftest.py): one JSON line per module
load, ``{"test", "module", "device", "seconds"}``, and one per test with the kernel-cache
entries it added (its subprocesses' included) and its wall time.  With an empty kernel cache
(``WARP_CACHE_PATH`` at an empty folder) the seconds are compile times; this is how the
default suite is kept within its budget on a new machine (``python3 tests/compile_report.py
FILE``).
"""

from __future__ import annotations

import json
import os
import time


_current = {"test": None, "out": None, "seen": set(), "t0": 0.0}


def _cache_entries() -> set[str]:
    import warp as wp

    try:
        return set(os.listdir(wp.config.kernel_cache_dir))
    except (OSError, TypeError):
        return set()


def install(path: str) -> None:
    from warp._src import context

    original = context.Module.load
    out = open(path, "a", encoding="utf-8")

    def load(self, device, block_dim=None, *args, **kwargs):
        dev = context.runtime.get_device(device)
        bd = block_dim if block_dim is not None else self.options["block_dim"]
        fresh = self.execs.get((dev.context, bd)) is None
        t0 = time.perf_counter()
        result = original(self, device, block_dim, *args, **kwargs)
        if fresh:
            out.write(json.dumps({"test": _current["test"], "module": self.get_module_identifier(bd),
                                  "device": str(dev), "seconds": round(time.perf_counter() - t0, 3)}) + "\n")
            out.flush()
        return result

    context.Module.load = load
    _current["out"] = out


def pytest_runtest_setup(item):
    _current["test"] = item.nodeid
    _current["seen"] = _cache_entries()
    _current["t0"] = time.perf_counter()


def pytest_runtest_teardown(item):
    """Cache entries a test added, subprocesses' compiles included, and the test's wall time."""
    new = sorted(_cache_entries() - _current["seen"])
    _current["out"].write(json.dumps({"test": item.nodeid, "new_cache_entries": new,
                                      "wall": round(time.perf_counter() - _current["t0"], 3)}) + "\n")
    _current["out"].flush()
