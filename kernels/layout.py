"""Which pixel a thread takes: the pixel orders of the one-pixel loop (rows, or 8×4 patches per
CUDA warp) and the refilling loop's list of the pixels still active (built between launches:
:data:`active_flags`, an inclusive scan, :data:`active_order`)."""

import warp as wp

from .status import ACTIVE

@wp.func
def block_pixel(i: int, rows: int, cols: int, br: int, bc: int):
    """Pixel ``(row, col)`` number ``i`` of a ``rows`` × ``cols`` tile in ``br`` × ``bc`` block order.

    Inside the full blocks (block-row-major) the pixels of a block are consecutive
    (row-major inside it); the pixels right of and below the last full block follow row
    by row.  A bijection of ``0 … rows·cols − 1`` onto the tile's pixels.
    """
    rows_b = (rows // br) * br
    cols_b = (cols // bc) * bc
    nb = rows_b * cols_b
    rr = int(0)
    cc = int(0)
    if i < nb:
        size = br * bc
        blk = i // size
        w = i - blk * size
        per_row = cols_b // bc
        b_r = blk // per_row
        b_c = blk - b_r * per_row
        rr = b_r * br + w // bc
        cc = b_c * bc + w - (w // bc) * bc
    else:
        rem = i - nb
        wr = cols - cols_b
        right = rows_b * wr
        if rem < right:
            rr = rem // wr
            cc = cols_b + rem - rr * wr
        else:
            rem = rem - right
            rr = rows_b + rem // cols
            cc = rem - (rem // cols) * cols
    return rr, cc


@wp.func
def patch_index(i: int, rows: int, cols: int):
    """Pixel of thread ``i``: 16×16 pixel blocks per 256 threads, an 8-row × 4-column patch per
    32-thread warp; the pixels right of and below the last full block follow row by row.
    A bijection.  (Measured on a 256² map to t = 100: 51 % of a warp's lane-steps are useful
    in 8×4 patches, 30 % in 1×32 strips.)"""
    rows16 = (rows // 16) * 16
    cols16 = (cols // 16) * 16
    rr = int(0)
    cc = int(0)
    if i < rows16 * cols16:
        blk = i // 256
        w = i - blk * 256
        br = blk // (cols16 // 16)
        bc = blk - br * (cols16 // 16)
        warp = w // 32
        lane = w - warp * 32
        rr = br * 16 + (warp // 4) * 8 + lane // 4
        cc = bc * 16 + (warp - (warp // 4) * 4) * 4 + (lane - (lane // 4) * 4)
    else:
        rr, cc = block_pixel(i, rows, cols, 16, 16)
    return rr, cc


@wp.func
def patch_pixel(r: int, c: int, rows: int, cols: int):
    """:func:`patch_index` of the thread ``(r, c)`` of a 2D launch (Warp numbers it ``r·cols + c``)."""
    return patch_index(r * cols + c, rows, cols)


@wp.func
def loop_pixel(i: int, rows: int, cols: int, patch: int):
    """Pixel ``(r, c)`` of index ``i`` of the one-pixel loop: row order, or :func:`patch_index`
    if ``patch`` (≠ 0)."""
    r = i // cols
    c = i - r * cols
    if patch != 0:
        r, c = patch_index(i, rows, cols)
    return r, c


# --- the refilling one-pixel loop's list of active pixels (built between launches) -----------


@wp.kernel(enable_backward=False)
def active_flags(status: wp.array2d(dtype=wp.int32), patch: int, flags: wp.array(dtype=wp.int32)):
    """``flags[i]`` = 1 where the pixel of loop index ``i`` (:func:`loop_pixel`) is ACTIVE,
    else 0; dim rows·cols."""
    i = wp.tid()
    r, c = loop_pixel(i, status.shape[0], status.shape[1], patch)
    flags[i] = wp.where(status[r, c] == ACTIVE, 1, 0)


@wp.kernel(enable_backward=False)
def active_order(flags: wp.array(dtype=wp.int32), rank: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32)):
    """``order``: the flagged loop indices in increasing order, then −1 (``rank``: the inclusive
    prefix sum of ``flags``); dim rows·cols.  The flagged indices fill the slots below their
    count and thread ``i`` writes −1 to slot ``i`` above it: every slot is written once."""
    i = wp.tid()
    if flags[i] != 0:
        order[rank[i] - 1] = i
    if i >= rank[flags.shape[0] - 1]:
        order[i] = -1
