"""A model of how CUDA warps spend their lane-steps on a flip map, from its per-pixel step counts.

Why: on a GPU a warp of 32 threads runs as long as its busiest thread, so the useful
fraction of its lane-steps depends on how pixels are handed to threads.  This script
replays a map's schedule on an idealised GPU (every warp advances one step per time
unit) for three ways of handing out pixels, launch by launch (each launch gives every
pixel at most ``--chunk`` steps, as the engine's launches do):

* ``nested``: a thread runs its pixel to the end before it takes the next one from the
  tile's counter, so a warp's threads take new pixels only when its slowest one ends;
* ``flat``: one loop of steps per thread; a finished pixel is replaced in the same pass;
* ``list``: ``flat`` over a compacted list of the still-active pixels, with only as many
  threads as active pixels (so the last launches run full warps): the driver's refilling
  ``_pixels`` (``TileState.order``, launches shrunk to the active count).

It prints the useful lane fraction of each (what ``python -m tools.lab.driver`` measures on
a GPU from the kernel's own counts).  Input: a ``.npy`` of per-pixel pendulum-steps
(int, (res, res); 0 for starts that were skipped), e.g. ``TileState.steps`` of a flip
tile; ``--threads`` defaults to an H100's 132 SMs × 1024 scaled to the tile's pixels
relative to 1024².

    python -m tools.refill_model steps.npy --chunk 25000 --chunk 100000
"""

import argparse
import heapq

import numpy as np


def patch_order(res: int):
    """Rows and columns of the driver's 8×4-patch thread order (``patch_index``) for res % 16 == 0."""
    i = np.arange(res * res)
    blk, w = i // 256, i % 256
    br, bc = blk // (res // 16), blk % (res // 16)
    warp, lane = w // 32, w % 32
    return br * 16 + (warp // 4) * 8 + lane // 4, bc * 16 + (warp % 4) * 4 + lane % 4


def _warp_busy(tot: np.ndarray) -> int:
    pad = np.zeros(-(-len(tot) // 32) * 32, np.int64)
    pad[: len(tot)] = tot
    return int(pad.reshape(-1, 32).max(axis=1).sum())


def launch(work: np.ndarray, first: np.ndarray, queue: list, threads: int, nested: bool) -> int:
    """Lane-step time units / 32 of one launch: thread t starts on pixel ``first[t]`` (−1: none),
    then takes ``queue`` in order; ``work`` the steps each pixel runs in this launch."""
    if nested:
        busy, heap, qi = 0, [], 0
        for w in range(-(-threads // 32)):
            js = [j for j in first[w * 32:(w + 1) * 32] if j >= 0]
            if js:
                heap.append((int(work[js].max()), w, len(js)))
        heapq.heapify(heap)
        while heap:
            tm, w, m = heapq.heappop(heap)
            js = queue[qi:qi + m]
            qi += len(js)
            if js:
                heapq.heappush(heap, (tm + int(work[js].max()), w, len(js)))
            else:
                busy += tm
        return busy
    tot = np.where(first >= 0, work[np.maximum(first, 0)], 0).astype(np.int64)
    heap = [(int(tot[t]), t) for t in range(threads) if first[t] >= 0]
    heapq.heapify(heap)
    qi = 0
    while heap:
        tm, t = heapq.heappop(heap)
        tot[t] = tm
        if qi < len(queue):
            heapq.heappush(heap, (tm + int(work[queue[qi]]), t))
            qi += 1
    return _warp_busy(tot)


def useful_fraction(steps: np.ndarray, threads: int, chunk: int, mode: str) -> float:
    r, c = patch_order(steps.shape[0])
    rem = steps[r, c].astype(np.int64)
    used = lanes = 0
    while (rem > 0).any():
        work = np.minimum(rem, chunk)
        active = np.nonzero(rem > 0)[0]
        if mode == "list":
            t = min(threads, len(active))
            first, queue = active[:t], list(active[t:])
        else:  # thread t starts on pixel t; threads whose pixel is done draw the active pixels ≥ threads
            t = threads
            first = np.where(rem[:t] > 0, np.arange(t), -1)
            rest = active[active >= t]
            idle = np.nonzero(first < 0)[0]
            m = min(len(idle), len(rest))
            first[idle[:m]] = rest[:m]
            queue = list(rest[m:])
        used += int(work[active].sum())
        lanes += 32 * launch(work, first, queue, t, mode == "nested")
        rem = rem - work
    return used / lanes


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("steps", help=".npy of per-pixel pendulum-steps, (res, res), res a multiple of 16")
    p.add_argument("--chunk", type=int, action="append", help="steps per launch (repeatable; default: the whole run)")
    p.add_argument("--threads", type=int, default=None, help="resident threads (default: 132 × 1024 scaled to the tile)")
    a = p.parse_args()
    steps = np.load(a.steps)
    if steps.ndim != 2 or steps.shape[0] != steps.shape[1] or steps.shape[0] % 16:
        raise SystemExit(f"{a.steps}: need a square (res, res) array with res a multiple of 16, got {steps.shape}")
    threads = a.threads or max(32, 132 * 1024 * steps.size // (1024 * 1024))
    for chunk in a.chunk or [int(steps.max())]:
        row = {m: useful_fraction(steps, threads, chunk, m) for m in ("nested", "flat", "list")}
        print(f"{a.steps}: {threads} threads, chunk {chunk}: useful lanes " + ", ".join(f"{m} {v:.3f}" for m, v in row.items()))


if __name__ == "__main__":
    main()
