"""How close a flip map's schedule comes to what the device allows: its wall time beside two floors.

No schedule of a map's pixels can finish sooner than

* **work**: the pixel-steps the map needs ÷ the device's best fixed-length rate (every
  pixel in flight);
* **critical path**: the longest pixel's steps ÷ the rate of one pixel alone (its steps run
  one after another; measured with few pixels in flight, where no thread waits for another).

Between the two, while ``n`` pixels are still running the device does at most ``R(n)``
steps/s, the occupancy curve (the fixed-length kernel's rate with ``n`` pixels in flight,
interpolated in log-log; one pixel's top rate below the smallest size).  If every running
pixel advanced at the same pace (an ideal refill), the map would take

    T = Σ_k (s_k − s_{k−1}) · n_k / R(n_k)

with ``s_k`` the distinct per-pixel step counts in increasing order and ``n_k`` the pixels
that need at least ``s_k`` steps.  That is a model (equal pace is not always the best order
when R bends), printed beside the two floors, which are strict.

    python -m tools.tail_bound measure --device cuda:0 --out tail      # on the GPU machine
    python -m tools.tail_bound report tail                              # anywhere

``measure`` writes ``tail/tail.json`` (occupancy rows, each map's wall time) and
``tail/steps.npz`` (each map's per-pixel pendulum-steps, int32 (res, res); 0 for skipped
starts).  The maps are flip maps (rod, float32, dt 0.01) with the engine's default schedule.
"""

import argparse
import json
import sys
import time
import zipfile
from pathlib import Path

import numpy as np


def measure(device: str, res: int, t_maxes, sizes, out: Path) -> None:
    from tools.lab.driver_rows import occupancy_rows
    from dpwarp.engine import run_map
    from dpwarp.map_jobs import FlipTile
    from dpwarp.params import RunParams

    out.mkdir(parents=True, exist_ok=True)
    log = lambda m: print(m, flush=True)  # noqa: E731
    occ = occupancy_rows(device, sizes, 2, log)  # (1024²: 20000 steps, 0.35 s on an H100)
    maps, steps = [], {}
    for t_max in t_maxes:
        p = RunParams(model="rod", res=res, t_max=t_max, dt=0.01, precision="float32")
        run_map(p.replace(t_max=1.0), FlipTile, device)  # warm-up: the same kernels compiled and loaded
        walls = []
        for _ in range(2):
            jobs = []

            def keep(pp, t, d):
                jobs.append(FlipTile(pp, t, d))
                return jobs[-1]

            r = run_map(p, keep, device)
            walls.append(r.elapsed_s)
        s = np.zeros((res, res), np.int32)
        for j in jobs:
            s[j.tile.slices] = j.state.steps.numpy()
        steps[f"t{t_max:g}"] = s
        maps.append(dict(res=res, t_max=t_max, wall_s=float(np.median(walls)), walls=walls,
                         pendulum_steps=int(r.pendulum_steps), tile_size=r.tile_size))
        log(f"flip {res}² t_max {t_max:g}: {np.median(walls):.3f} s, {r.pendulum_steps:.3e} pendulum-steps")
    (out / "tail.json").write_text(json.dumps(dict(device=device, created=time.strftime("%Y-%m-%d %H:%M:%S"),
                                                   occupancy=occ, maps=maps), indent=1))
    np.savez_compressed(out / "steps.npz", **steps)
    log(f"wrote {out / 'tail.json'}, {out / 'steps.npz'}")


def rate_curve(occupancy: list[dict]):
    """``R(n)``: steps/s with ``n`` pixels in flight (vectorised), from the occupancy rows."""
    n = np.array([r["pixels"] for r in occupancy], float)
    rate = np.array([r["steps_per_s"] for r in occupancy], float)
    order = np.argsort(n)
    n, rate = n[order], rate[order]
    one = max(r / k for r, k in zip(rate, n))  # one pixel's top rate

    def R(m):  # log-log between the rows, held beyond them; never above m pixels at one pixel's top rate
        m = np.asarray(m, float)
        inside = np.exp(np.interp(np.log(np.maximum(m, 1.0)), np.log(n), np.log(rate)))
        return np.minimum(inside, m * one)

    return R, one, rate.max()


def bounds(steps: np.ndarray, occupancy: list[dict]) -> dict:
    """The work and critical-path floors and the equal-pace estimate (seconds) of a map's per-pixel steps."""
    s = np.sort(steps[steps > 0].astype(np.int64))
    R, one, best = rate_curve(occupancy)
    levels, first = np.unique(s, return_index=True)
    remaining = len(s) - first  # pixels that need at least levels[k] steps
    widths = np.diff(np.concatenate([[0], levels]))
    model = float(np.sum(widths * remaining / R(remaining)))
    return dict(pixel_steps=int(s.sum()), pixels=int(len(s)), longest=int(s[-1]), work_s=float(s.sum() / best),
                critical_s=float(s[-1] / one), equal_pace_s=model, one_pixel_rate=one, best_rate=best)


def report(folder: Path) -> None:
    d = json.loads((folder / "tail.json").read_text())
    steps = np.load(folder / "steps.npz")
    print(f"device {d['device']}, measured {d['created']}")
    for r in d["occupancy"]:
        print(f"  {r['pixels']:8d} pixels in flight: {r['steps_per_s']:.3e} steps/s, {r['per_pixel_steps_per_s']:.3e} per pixel")
    print("| map | wall s | work floor s | critical path s | equal-pace model s | wall ÷ max floor | wall ÷ model |")
    print("|---|---|---|---|---|---|---|")
    for m in d["maps"]:
        b = bounds(steps[f"t{m['t_max']:g}"], d["occupancy"])
        floor = max(b["work_s"], b["critical_s"])
        print(f"| {m['res']}², t_max {m['t_max']:g} | {m['wall_s']:.3f} | {b['work_s']:.3f} | {b['critical_s']:.3f} | "
              f"{b['equal_pace_s']:.3f} | {m['wall_s'] / floor:.2f} | {m['wall_s'] / b['equal_pace_s']:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("measure", help="on the device: occupancy curve, maps' walls and per-pixel steps")
    m.add_argument("--device", default="cuda:0")
    m.add_argument("--res", type=int, default=1024)
    m.add_argument("--t-max", type=float, action="append", help="map t_max (repeatable; default 100 and 10000)")
    m.add_argument("--sizes", default="1024,724,512,362,256,181,128,90,64,45,32", help="occupancy tile sizes")
    m.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("report", help="the floors and the model beside the measured walls")
    r.add_argument("folder", type=Path)
    a = ap.parse_args(argv)
    try:
        if a.cmd == "measure":
            measure(a.device, a.res, a.t_max or [100.0, 10000.0], [int(x) for x in a.sizes.split(",")], a.out)
        else:
            report(a.folder)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        print(f"tail_bound: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
