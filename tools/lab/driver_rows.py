"""Lab rows of the advance driver (:mod:`tools.lab.driver`, ``tools/gpu_driver.sh``, ``tools/gpu_registers.sh``).

* **map rates**: every map kind's pendulum-steps per second through the engine (rk4,
  point model, float32 and float64), with the same numbers measured by the code of an
  older revision in a subprocess right after each (``--old-src DIR``: a source tree of
  that revision, e.g. ``git archive REV | tar -x -C DIR``), so that both share the
  machine's load of the moment;
* **refill**: the flip map at a long ``t_max`` with lane refill on and off: the
  effective rate (pixel-steps the map needs ÷ wall time) against the same kernel's
  fixed-length rate (every pixel integrated ``n`` steps, no test, no exit), and the
  useful fraction of the lane-steps computed (counted by the kernel: per CUDA warp
  32 × its busiest lane, per CPU lane group the lock-step iterations × lanes);
* **CUDA C early exit** (CUDA with CuPy): the same flip map's steps by the hand-written RK4
  of :mod:`~dpwarp.bench.cuda_source` with a plain per-thread exit at the flip (row order,
  no refill), the baseline refill has to beat on a real map.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from dpwarp.bench import timing
from dpwarp.bench.jobs import FixedTile, factory
from dpwarp.engine import run_map
from dpwarp.grid import Tile
from dpwarp.kernels.options import KernelOptions
from dpwarp.kernels.status import Status
from dpwarp.map_jobs import FlipTile
from dpwarp.maps import MapOptions, compute_map
from dpwarp.params import RunParams

KINDS = (("flip", {}), ("ftle", {}), ("horizon", {}), ("energy", {}), ("trust", {}))

_OLD_SNIPPET = r"""
import json, sys, time
from dpwarp.params import RunParams
kind, params, reps, device, opts = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3]), sys.argv[4], json.loads(sys.argv[5])
p = RunParams(**params)
if kind == "flip":
    from dpwarp.flipmap import compute_flip_map
    run = lambda: compute_flip_map(p, device)
else:
    from dpwarp.maps import MapOptions, compute_map
    run = lambda: compute_map(kind, p, MapOptions(**opts), device)
run()
out = []
for _ in range(reps):
    r = run()
    out.append((r.elapsed_s, r.pendulum_steps))
print(json.dumps(out))
"""


def _median_run(fn, repeats, warm_up=None):
    """``fn()`` (a map run) timed ``repeats`` times after a warm-up (``warm_up()``, else one more
    ``fn()``): the stats of the walls with the last run's pendulum-steps and rate, and that run."""
    (warm_up or fn)()  # warm-up: kernels compiled and loaded
    runs = [fn() for _ in range(repeats)]
    st = timing.stats([r.elapsed_s for r in runs])
    st.update(pendulum_steps=int(runs[-1].pendulum_steps), steps_per_s=runs[-1].pendulum_steps / st["median_s"])
    return st, runs[-1]


def old_rate(old_src: str, kind: str, params: RunParams, opts: dict, repeats: int, device: str) -> dict:
    """The same map computed by the source tree ``old_src`` in a subprocess: median of ``repeats``."""
    env = dict(os.environ, PYTHONPATH=old_src)
    cmd = [sys.executable, "-c", _OLD_SNIPPET, kind, json.dumps(params.to_dict()), str(repeats), device, json.dumps(opts)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600, cwd=old_src)
    if out.returncode != 0:
        raise RuntimeError(f"old code failed: {out.stderr.strip().splitlines()[-1] if out.stderr.strip() else out.returncode}")
    runs = json.loads(out.stdout.strip().splitlines()[-1])
    st = timing.stats([t for t, _ in runs])
    st.update(pendulum_steps=int(runs[-1][1]), steps_per_s=runs[-1][1] / st["median_s"])
    return st


def map_rates(device: str, res: int, t_max: float, repeats: int, old_src: str | None, log, precisions=("float32", "float64"),
              kinds=KINDS, stop=lambda: False, model="point") -> list[dict]:
    rows = []
    for prec in precisions:
        for kind, opts in kinds:
            if stop():
                return rows
            if kind == "horizon" and prec == "float32":
                opts = dict(opts, delta0=1e-3, tol=1e-1)  # a float32 twin needs δ0 ≥ 1024 ulps of π
            p = RunParams(model=model, res=res, t_max=t_max, dt=0.01, precision=prec)
            st, r = _median_run(lambda: compute_map(kind, p, MapOptions(**opts), device), repeats)
            row = dict(device=device, kind=kind, model=model, precision=prec, res=res, t_max=t_max, code="new", **st)
            rows.append(row)
            msg = f"map {kind:7s} {model:5s} {prec} {res}² t_max {t_max:g}: new {st['steps_per_s']:.3e} steps/s"
            if old_src:
                try:
                    so = old_rate(old_src, kind, p, opts, repeats, device)
                    rows.append(dict(device=device, kind=kind, model=model, precision=prec, res=res, t_max=t_max, code="old", **so))
                    row["speedup_over_old"] = st["steps_per_s"] / so["steps_per_s"]
                    msg += f", old {so['steps_per_s']:.3e}: {row['speedup_over_old']:.2f}x"
                except Exception as e:  # noqa: BLE001 - reported in the row
                    row["old_error"] = str(e)
                    msg += f", old failed: {e}"
            log(msg)
    return rows


class CountingFlipTile(FlipTile):
    """A flip tile that also sums the lane-steps its launches computed (see the module docstring)."""

    def __init__(self, params, tile, device, kernel=KernelOptions()):
        super().__init__(params, tile, device, kernel)
        self.lane_steps = 0

    def step(self, n):
        active = super().step(n)
        work = self.state.work.numpy()[: self.launch_threads].astype(np.int64)
        if self.kernels.device_kind == "cuda" and self.kernels.options.lanes == 1:
            pad = (-len(work)) % 32
            w = np.concatenate([work, np.zeros(pad, dtype=np.int64)]).reshape(-1, 32)
            self.lane_steps += int(32 * w.max(axis=1).sum())
        else:
            self.lane_steps += int(work.sum())
        return active


def _fixed_rate(p: RunParams, device: str, repeats: int, target_s: float = 0.25) -> dict:
    """The fixed-length rate of ``p``'s kernel on its whole map, timed over at least about
    ``target_s`` (t_max 20 first, longer where that runs shorter: 1024² on an H100 ran 35 ms
    and read 4.5e10–5.8e10 steps/s, against 7.4e10 over 0.25 s)."""
    pf = p.replace(t_max=min(p.t_max, 20.0))
    st, _ = _median_run(lambda: run_map(pf, factory(FixedTile, None), device), repeats)
    if st["median_s"] < target_s:
        scale = min(50.0, target_s / max(st["median_s"], 1e-6))
        pf = pf.replace(t_max=round(pf.t_max * scale, 2))
        st, _ = _median_run(lambda: run_map(pf, factory(FixedTile, None), device), repeats)
    return st


def refill_rows(device: str, res: int, t_maxes, repeats: int, log, precision="float32", model="rod",
                stop=lambda: False) -> list[dict]:
    """Flip map with refill on and off at each ``t_max``: effective and fixed-length rates, useful lane fraction."""
    rows = []
    for t_max in t_maxes:
        if stop():
            return rows
        p = RunParams(model=model, res=res, t_max=t_max, dt=0.01, precision=precision)
        stf = _fixed_rate(p, device, repeats)
        for refill in (False, True):
            ko = KernelOptions(refill=refill)
            st, r = _median_run(lambda: run_map(p, lambda pp, t, d: FlipTile(pp, t, d, ko), device), repeats)
            # the lane-steps counted on the engine's own launch schedule (the count's read-back
            # per launch is left out of the timed runs above)
            jobs = []

            def counting(pp, t, d):
                jobs.append(CountingFlipTile(pp, t, d, ko))
                return jobs[-1]

            counted = run_map(p, counting, device)
            lane_steps = sum(j.lane_steps for j in jobs if j.tile.pixels > 1)  # (not the one-pixel warm-up)
            frac = counted.pendulum_steps / max(1, lane_steps)
            row = dict(device=device, precision=precision, model=model, res=res, t_max=t_max, refill=refill,
                       effective_steps_per_s=st["steps_per_s"], fixed_steps_per_s=stf["steps_per_s"],
                       effective_over_fixed=st["steps_per_s"] / stf["steps_per_s"], useful_lane_fraction=frac,
                       wall_s=st["median_s"], spread=st["spread"], pendulum_steps=st["pendulum_steps"])
            rows.append(row)
            log(f"refill={'on ' if refill else 'off'} {device} {precision} {res}² t_max {t_max:g}: effective "
                f"{row['effective_steps_per_s']:.3e} vs fixed {row['fixed_steps_per_s']:.3e} steps/s "
                f"({row['effective_over_fixed']:.2f}), useful lanes {frac:.2f}, wall {st['median_s']:.2f} s")
            if refill and device.startswith("cuda"):
                flipped = counted.status == int(Status.FLIPPED)
                try:
                    cc = cuda_c_flip_row(device, p, repeats, log, flipped)
                except Exception as e:  # noqa: BLE001 - a baseline that cannot run must not stop the refill rows
                    log(f"cuda-c early exit skipped: {type(e).__name__}: {e}")
                else:
                    row["over_cuda_c_early_exit"] = cc["wall_s"] / st["median_s"]
                    cc["fixed_steps_per_s"] = stf["steps_per_s"]
                    rows.append(cc)
    return rows


def register_rows(device: str, res: int, cases, caps, repeats: int, log, model="rod", integrator="rk4") -> list[dict]:
    """Each map of ``cases`` (``(kind, precision, t_max)``; refill on) under each register cap
    (``KernelOptions.cuda_registers``; 0: the compiler's choice, None: the solver's): wall time (median of
    ``repeats`` after a warm-up), needed pixel-steps/s, and whether the map is bitwise the
    one of the first cap (a cap moves registers to memory, never a bit of the arithmetic).
    A cap lets more threads onto an SM (ptxas for sm_90 gives the float32 flip kernel 138
    registers, one 256-thread block per SM; the fixed-length kernel 48)."""
    rows = []
    for kind, precision, t_max in cases:
        p = RunParams(model=model, res=res, t_max=t_max, dt=0.01, precision=precision, integrator=integrator)
        first = None
        for cap in caps:
            ko = KernelOptions(cuda_registers=cap)
            st, r = _median_run(lambda: compute_map(kind, p, MapOptions(), device, kernel=ko), repeats)
            same = first is None or (np.array_equal(r.values, first.values, equal_nan=True)
                                     and np.array_equal(r.status, first.status))
            if first is None:
                first = r
            rows.append(dict(device=device, kind=kind, precision=precision, model=model, integrator=integrator, res=res,
                             t_max=t_max, cuda_registers=cap, wall_s=st["median_s"], spread=st["spread"],
                             pendulum_steps=st["pendulum_steps"], effective_steps_per_s=st["steps_per_s"],
                             same_map=bool(same)))
            label = "auto" if cap == 0 else "solver's" if cap is None else cap
            log(f"registers {label:>4} {device} {kind} {integrator} {precision} {res}² t_max {t_max:g}: wall "
                f"{st['median_s']:.3f} s, {st['steps_per_s']:.3e} needed steps/s, map {'the same' if same else 'DIFFERS'}")
    return rows


def occupancy_rows(device: str, sizes, repeats: int, log, precision="float32", model="rod", t_max=200.0,
                   stop=lambda: False, max_steps: int = 1_500_000) -> list[dict]:
    """The fixed-length kernel's rate on one tile of each ``res`` in ``sizes`` (res² pixels
    in flight): how many independent pixels the device needs for its full rate.  A map's
    last launches run only the pixels that have not flipped (on Wikipedia's t_max 10000
    map, about 3 % of the starts never flip and take 90 % of the steps), so where they are
    fewer than that, no schedule can run them at the fixed-length rate.

    Every size runs the pixel-steps of ``sizes[0]`` at ``t_max`` (a smaller tile runs longer,
    at most ``max_steps`` steps), so that a small tile is timed over its steps, not over
    the engine's per-launch costs (a 64² tile timed over 3.5 ms on an H100 read 2.5× too slow).  ``per_pixel_steps_per_s`` is one pixel's rate: its top over
    the sizes is what one thread can do, the critical path of a map's longest pixel."""
    rows = []
    budget = sizes[0] ** 2 * round(t_max / 0.01) if sizes else 0
    for res in sizes:
        if stop():
            break
        n = max(1, min(max_steps, budget // (res * res)))
        p = RunParams(model=model, res=res, t_max=n * 0.01, dt=0.01, precision=precision)
        st, _ = _median_run(lambda: run_map(p, factory(FixedTile, None), device, tile_size=res), repeats,
                            warm_up=lambda: run_map(p.replace(t_max=0.01), factory(FixedTile, None), device, tile_size=res))
        rate = st["steps_per_s"]
        rows.append(dict(device=device, precision=precision, model=model, res=res, t_max=p.t_max, code="fixed, by pixels",
                         pixels=res * res, wall_s=st["median_s"], spread=st["spread"], steps_per_s=rate,
                         per_pixel_steps_per_s=rate / (res * res)))
    top = max((r["steps_per_s"] for r in rows), default=0.0)
    for r in rows:
        r["of_best"] = r["steps_per_s"] / top
        log(f"fixed-length {device} {precision} {r['pixels']:8d} pixels in flight: {r['steps_per_s']:.3e} steps/s "
            f"({r['of_best']:.2f} of the best; {r['per_pixel_steps_per_s']:.3e} per pixel, {r['wall_s']:.2f} s)")
    return rows


def cuda_c_flip_row(device: str, p: RunParams, repeats: int, log, flipped_new: np.ndarray | None = None) -> dict:
    """The flip map of ``p`` by the hand-written CUDA C kernel ``rk4_flip`` (CuPy), from dpwarp's
    own starts and energy skip: wall time (median of ``repeats`` after a warm-up launch), the
    pixel-steps it needed ÷ wall, and the fraction of starts whose flipped/unflipped verdict
    agrees with dpwarp's (``flipped_new``, bool (res, res)).  Raises
    :class:`~dpwarp.bench.baselines.Unavailable` without CuPy."""
    from dpwarp.kernels.models import MODELS
    from dpwarp.bench.baselines import cuda_c_kernel

    cupy, index, kernel, _ = cuda_c_kernel(device, p.precision, "rk4_flip")

    job = FlipTile(p, Tile(0, 0, 0, p.res, p.res), device)
    job.start()
    y0 = job.state.z.numpy().reshape(-1, 4)
    active = (job.state.status.numpy().reshape(-1) == int(Status.ACTIVE)).astype(np.int32)
    real = np.float32 if p.precision == "float32" else np.float64
    coeffs = MODELS[p.model].host_coefficients(*p.physical_constants())
    n = len(y0)
    with cupy.cuda.Device(index):
        y = cupy.asarray(np.ascontiguousarray(y0, dtype=real))
        act = cupy.asarray(active)
        out = cupy.zeros(n, dtype=np.int32)
        args = (y, act, out, np.int32(n), np.int32(p.n_steps), real(p.h)) + tuple(real(c) for c in coeffs)

        def launch():
            t0 = time.perf_counter()
            kernel(((n + 255) // 256,), (256,), args)
            cupy.cuda.Device(index).synchronize()
            return time.perf_counter() - t0

        launch()
        walls = [launch() for _ in range(repeats)]
        flip = cupy.asnumpy(out)
    st = timing.stats(walls)
    needed = int(np.where(flip != 0, np.abs(flip), p.n_steps * active).astype(np.int64).sum())
    row = dict(device=device, precision=p.precision, model=p.model, res=p.res, t_max=p.t_max, code="cuda-c early exit",
               wall_s=st["median_s"], spread=st["spread"], pendulum_steps=needed, effective_steps_per_s=needed / st["median_s"])
    if flipped_new is not None:
        row["verdict_agreement"] = float(np.mean((flip > 0) == flipped_new.reshape(-1)))
    log(f"cuda-c early exit {device} {p.precision} {p.res}² t_max {p.t_max:g}: {row['effective_steps_per_s']:.3e} "
        f"needed steps/s, wall {st['median_s']:.2f} s" + (f", verdicts agree {row['verdict_agreement']:.4f}" if flipped_new is not None else ""))
    return row


def table_lines(rep: dict) -> list[str]:
    lines = []
    for r in rep.get("driver_maps", []):
        if r["code"] != "new":
            continue
        sp = r.get("speedup_over_old")
        lines.append(f"map {r['kind']:7s} {r['model']:5s} {r['device']:7s} {r['precision']} {r['res']}² t_max {r['t_max']:g}: "
                     f"{r['steps_per_s'] / 1e6:9.1f} Msteps/s" + (f"  {sp:5.2f}x the old code" if sp else ""))
    for r in rep.get("driver_refill", []):
        if r.get("code") == "fixed, by pixels":
            lines.append(f"fixed-length {r['device']:7s} {r['precision']} {r['pixels']:8d} pixels in flight: "
                         f"{r['steps_per_s'] / 1e6:9.1f} Msteps/s ({r['of_best']:.2f} of the best)")
            continue
        if r.get("code") == "cuda-c early exit":
            lines.append(f"cuda-c early exit {r['device']:7s} {r['precision']} {r['res']}² t_max {r['t_max']:g}: "
                         f"wall {r['wall_s']:.3f} s, {r['effective_steps_per_s'] / 1e6:.1f} Msteps/s")
            continue
        lines.append(f"refill {'on ' if r['refill'] else 'off'} {r['device']:7s} {r['precision']} {r['res']}² t_max {r['t_max']:g}: "
                     f"effective/fixed {r['effective_over_fixed']:.2f}, useful lanes {r['useful_lane_fraction']:.2f}, "
                     f"{r['effective_steps_per_s'] / 1e6:.1f} Msteps/s"
                     + (f", {r['over_cuda_c_early_exit']:.2f}x the CUDA C early exit" if "over_cuda_c_early_exit" in r else ""))
    return lines


