"""Host memory: what is available, and the refusal of a run that would not fit, before any work."""

from __future__ import annotations

import os

from .params import ParamError, res_dims, res_text

#: host memory a run needs per tile for its bookkeeping (the tile list, the store's
#: per-tile arrays, the assembly's row index): 216 bytes measured for 2²⁰ tiles, ×2 margin
BYTES_PER_TILE = 432


def available_memory() -> int | None:
    """Bytes of host memory available now (Linux ``MemAvailable``), else the physical total, else None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def check_memory(res: int | tuple[int, int], tile_size: int, keep_map: bool) -> None:
    """Refuse (:class:`~dpwarp.params.ParamError` naming ``tile_size``/``--tile`` or
    ``keep_map``/``--res``) a run whose host memory, estimated before any work, exceeds
    what is available: ``BYTES_PER_TILE`` per tile, plus 12 bytes a pixel when the whole
    map is kept in memory (float64 values + int32 status).  ``res``: N (N × N) or (W, H)."""
    avail = available_memory()
    if avail is None:
        return
    width, height = res_dims(res)
    n_tiles = (-(-width // tile_size)) * (-(-height // tile_size))
    need_tiles = n_tiles * BYTES_PER_TILE
    if need_tiles > avail:
        raise ParamError("--tile", f"{n_tiles:.3g} tiles of {tile_size}² would need about {_gib(need_tiles)} of memory "
                         f"for their bookkeeping, {_gib(avail)} is available; use a larger tile", argument="tile_size")
    need_map = width * height * 12 if keep_map else 0
    if need_tiles + need_map > avail:
        raise ParamError("--res", f"a {res_text(res)} map in memory needs about {_gib(need_tiles + need_map)}, {_gib(avail)} is "
                         "available; use a smaller res, or keep_map=False with a tile store (the command-line tools do)",
                         argument="keep_map")
