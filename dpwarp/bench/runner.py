"""The benchmark: what is measured, in which order, and the report it produces.

Units: throughput in pendulum-steps per second (one integrator step of one pendulum),
times in seconds, angles in radians, the step ``h`` in natural time units √(l1/g).
Every timing is a median over ``repeats`` runs after a warm-up run (compilation is
excluded and reported separately); runs return only after the device finished.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import platform
import resource
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .. import __version__, devices
from ..engine import run_map
from ..flipmap import SCALARS, pendulum_params
from ..grid import Tile, axes
from ..kernels.flip import REFERENCE, KernelOptions, make_fixed_kernel, make_flip_kernels
from ..kernels.integrators import INTEGRATORS
from ..kernels.models import MODELS
from ..params import RunParams
from . import baselines, driver_rows, floor, timing
from .jobs import FixedTile, OptionFlipTile, factory

SUITES = ("main", "variants", "driver")


@dataclasses.dataclass
class Settings:
    """What to run.  ``res`` is pixels per side of the standard window θ ∈ [−3, 3]², at rest."""

    quick: bool = False
    suite: str = "main"
    devices: tuple = ()
    res_cpu: int = 256
    res_cuda: int = 2048
    integrators: tuple = tuple(INTEGRATORS)
    models: tuple = tuple(MODELS)
    precisions: tuple = ("float32", "float64")
    repeats: int = 5
    target_s_cpu: float = 1.0
    target_s_cuda: float = 0.3
    flip_t_max: float = 20.0
    dt: float = 0.01
    sweep_cpu: tuple = (64, 128, 256, 512)
    sweep_cuda: tuple = (256, 512, 1024, 2048, 4096)
    baselines: tuple = tuple(baselines.IMPLS)
    accuracy_steps: int = 200
    budget_s: float | None = None  # stop starting new measurements after this many seconds
    old_src: str | None = None  # driver suite: a source tree of an older revision, measured beside
    driver_res_cpu: int = 128
    driver_res_cuda: int = 1024
    driver_t_max: float = 20.0
    driver_long: tuple = ((128, 100.0, "rod"), (64, 10000.0, "rod"))  # CPU flip rows: (res, t_max, model)
    driver_long_cuda: tuple = ((1024, 100.0, "rod"), (1024, 10000.0, "rod"))
    refill_t_max_cpu: tuple = (100.0,)
    refill_t_max_cuda: tuple = (100.0, 10000.0)
    refill_res_cpu: int = 128
    refill_res_cuda: int = 1024
    occupancy_res_cuda: tuple = (1024, 512, 256, 180, 128, 90, 64)  # fixed-length rate by pixels in flight

    @classmethod
    def quick_settings(cls, **kw) -> "Settings":
        base = dict(quick=True, res_cpu=32, res_cuda=256, integrators=("rk4",), models=("rod",), precisions=("float32",),
                    driver_res_cpu=16, driver_res_cuda=64, driver_t_max=2.0, driver_long=((16, 4.0, "rod"),),
                    driver_long_cuda=((64, 4.0, "rod"),), refill_t_max_cpu=(4.0,), refill_t_max_cuda=(4.0,),
                    refill_res_cpu=16, refill_res_cuda=64, occupancy_res_cuda=(64, 32),
                    repeats=2, target_s_cpu=0.05, target_s_cuda=0.05, flip_t_max=2.0, sweep_cpu=(16, 32),
                    sweep_cuda=(128, 256), baselines=("dpwarp-kernel", "numpy", "cuda-c"), accuracy_steps=50)
        base.update(kw)
        return cls(**base)

    def res(self, device):
        return self.res_cuda if device.startswith("cuda") else self.res_cpu

    def target(self, device):
        return self.target_s_cuda if device.startswith("cuda") else self.target_s_cpu

    def sweep(self, device):
        return self.sweep_cuda if device.startswith("cuda") else self.sweep_cpu


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def available_devices() -> tuple[list[str], list[dict]]:
    """Devices Warp can compile for here, and the reasons for those it cannot."""
    devices.init()
    out, skipped = [], []
    if wp.is_cpu_available():
        try:  # the GPU machines may ship Warp without its CPU compiler
            k = make_fixed_kernel(MODELS["rod"], INTEGRATORS["rk4"], wp.float32)
            k.module.load(wp.get_device("cpu"))
            out.append("cpu")
        except Exception as e:  # noqa: BLE001
            skipped.append({"device": "cpu", "reason": f"Warp cannot compile CPU kernels here: {e}"})
    else:
        skipped.append({"device": "cpu", "reason": "Warp's CPU device is not available"})
    out.extend(devices.cuda_devices())
    return out, skipped


def precisions_for(device: str, settings: Settings) -> list[tuple[str, bool]]:
    """(precision, fast_math) pairs measured on ``device``: fast math only means something on CUDA."""
    out = [(p, False) for p in settings.precisions]
    if device.startswith("cuda") and "float32" in settings.precisions:
        out.append(("float32", True))
    return out


def standard_params(res: int, settings: Settings, **kw) -> RunParams:
    return RunParams(model=kw.pop("model", "rod"), res=res, dt=settings.dt, t_max=kw.pop("t_max", settings.flip_t_max), **kw)


def grid_states(res: int) -> np.ndarray:
    """(res², 4) float64 starts of the standard window, row-major (row = θ2 from +3 down)."""
    th1, th2 = axes(RunParams(res=res))
    y = np.zeros((res, res, 4))
    y[..., 0] = th1[None, :]
    y[..., 1] = th2[:, None]
    return y.reshape(-1, 4)


class Bench:
    def __init__(self, settings: Settings):
        self.s = settings
        self.t_start = time.monotonic()
        self.records: list[dict] = []
        self.compile: list[dict] = []
        self.skipped: list[dict] = []
        self.floors: list[dict] = []
        self.peaks: list[dict] = []
        self.sweeps: list[dict] = []
        self.accuracy: list[dict] = []
        self.variants: list[dict] = []
        self.divergence: list[dict] = []
        self.driver_maps: list[dict] = []
        self.driver_refill: list[dict] = []

    def out_of_time(self, what: str) -> bool:
        """True (and noted once per ``what``) when the run's time budget is spent."""
        if self.s.budget_s is None or time.monotonic() - self.t_start < self.s.budget_s:
            return False
        if not any(s.get("what") == what and s.get("reason") == "time budget" for s in self.skipped):
            self.skipped.append({"what": what, "reason": "time budget"})
            log(f"time budget spent: skipping the rest of {what}")
        return True

    # ------------------------------------------------------------------ compilation

    def compile_all(self, device: str) -> None:
        """Build every dpwarp kernel this run uses on ``device`` (in parallel on CUDA:
        Warp compiles modules concurrently), timing each load."""
        jobs = []
        for prec, fast in precisions_for(device, self.s):
            sc = SCALARS[prec]
            for integ in self.s.integrators:
                for model in self.s.models:
                    m, i = MODELS[model], INTEGRATORS[integ]
                    fk = make_flip_kernels(m, i, sc, device=device, fast_math=fast)
                    jobs.append((f"flip_advance {model} {integ} {prec}{' fast' if fast else ''}", fk.advance))
                    jobs.append((f"fixed_advance {model} {integ} {prec}{' fast' if fast else ''}",
                                 make_fixed_kernel(m, i, sc, device=device, fast_math=fast)))
                    jobs.append((f"flip_start {model} {integ} {prec}", fk.start))
        self.load_kernels(device, jobs)

    def load_kernels(self, device: str, jobs: list) -> None:
        """Load ``[(name, kernel), …]`` on ``device`` (each module once), in parallel threads on CUDA."""
        dev = wp.get_device(device)
        unique = {}
        for name, k in jobs:
            unique.setdefault(id(k.module), (name, k))
        jobs = list(unique.values())

        def load(job):
            name, k = job
            t0 = time.perf_counter()
            k.module.load(dev)
            return {"kernel": name, "device": device, "load_s": time.perf_counter() - t0}

        workers = min(16, os.cpu_count() or 1) if device.startswith("cuda") else 1
        t0 = time.perf_counter()
        with ThreadPoolExecutor(workers) as ex:
            got = list(ex.map(load, jobs))
        self.compile.extend(got)
        log(f"{device}: {len(jobs)} kernel modules built or loaded from the cache in {time.perf_counter() - t0:.1f} s")

    # ----------------------------------------------------------------- engine runs

    def engine_run(self, device, params, mode, options=None, repeats=None, keep_map=True):
        """Median over repeats of one ``run_map`` (fixed or flip) on ``device``."""
        cls = FixedTile if mode == "fixed" else OptionFlipTile
        fac = factory(cls, options)
        results = []

        def once():
            results.append(run_map(params, fac, device, keep_map=keep_map))

        once()  # warm-up: kernels loaded, memory pools filled
        times = []
        for _ in range(repeats or self.s.repeats):
            once()
            times.append(results[-1].elapsed_s)
        st = timing.stats(times)
        r = results[-1]
        st.update(pendulum_steps=int(r.pendulum_steps), steps_per_s=r.pendulum_steps / st["median_s"], tile_size=r.tile_size)
        return st, r

    def fixed_steps(self, device, res, prec, fast, integ):
        """Steps per pixel such that a fixed run on ``device`` takes about the target time."""
        impl = baselines.DpwarpKernelImpl(device, prec, fast, self.s.dt, (1,) * 5, model="rod", integrator=integ,
                                          params=pendulum_params(RunParams()))
        n = min(res, 256)
        impl.load(grid_states(n), (n, n))
        steps = timing.calibrate(impl.run, self.s.target(device) / 4, start=4)
        return max(8, int(steps * (n * n) / (res * res) * 4))

    def main_engine(self, device: str) -> None:
        res = self.s.res(device)
        for prec, fast in precisions_for(device, self.s):
            for integ in self.s.integrators:
                if self.out_of_time("engine runs"):
                    return
                n_fixed = self.fixed_steps(device, res, prec, fast, integ)
                reps = self.s.repeats if integ == "rk4" else max(2, self.s.repeats // 2)
                for model in self.s.models:
                    opts = {"fast_math": fast} if fast else None
                    p = standard_params(res, self.s, model=model, precision=prec, integrator=integ, t_max=n_fixed * self.s.dt)
                    st, _ = self.engine_run(device, p, "fixed", opts, repeats=reps)
                    self.add("dpwarp-engine", device, prec, fast, integ, model, "fixed", res, p.n_steps, st)
                    pf = standard_params(res, self.s, model=model, precision=prec, integrator=integ)
                    st, r = self.engine_run(device, pf, "flip", opts, repeats=reps)
                    counts = {int(k): int(v) for k, v in zip(*np.unique(r.status, return_counts=True))}
                    self.add("dpwarp-engine", device, prec, fast, integ, model, "flip", res, pf.n_steps, st, status_counts=counts)

    def add(self, impl, device, prec, fast, integ, model, mode, res, steps, st, **extra):
        rec = dict(impl=impl, device=device, device_name=devices.describe(device) if impl.startswith("dpwarp") else device,
                   precision=prec, fast_math=bool(fast), integrator=integ, model=model, mode=mode, res=res,
                   steps=int(steps), **st, **extra)
        rec.setdefault("steps_per_s", rec.get("pendulum_steps", res * res * steps) / rec["median_s"])
        self.records.append(rec)
        log(f"{impl:14s} {device:7s} {prec}{'+fast' if fast else '     '} {integ:6s} {model:5s} {mode:5s} res {res:5d}: "
            f"{rec['steps_per_s']:.3e} steps/s (spread {rec['spread']:.0%})")
        return rec

    # ------------------------------------------------------------------ baselines

    def main_baselines(self, device: str) -> None:
        """The same RK4 on the same grid, each implementation timed with the same steps,
        alternating with dpwarp repeat by repeat (fair on a shared, noisy machine)."""
        res = self.s.res(device)
        y0 = grid_states(res)
        params = RunParams(model="rod")
        coeffs = MODELS["rod"].host_coefficients(*params.physical_constants())
        for prec, fast in precisions_for(device, self.s):
            if self.out_of_time("baselines"):
                return
            ref = baselines.make("dpwarp-kernel", device, prec, fast, self.s.dt, coeffs, model="rod", params=pendulum_params(params))
            ref.load(y0, (res, res))
            steps = timing.calibrate(ref.run, self.s.target(device), start=4)
            others = []
            for name in self.s.baselines:
                if name == "dpwarp-kernel":
                    continue
                try:
                    impl = baselines.make(name, device, prec, fast, self.s.dt, coeffs)
                    impl.load(y0)
                except baselines.Unavailable as e:
                    self.skipped.append({"impl": name, "device": device, "precision": prec, "fast_math": fast, "reason": str(e)})
                    log(f"skip {name} on {device} {prec}{' fast' if fast else ''}: {e}")
                    continue
                # slow implementations get fewer steps: same per-step work, a bounded wall time
                t0 = time.perf_counter()
                try:
                    impl.run(1)
                except Exception as e:  # noqa: BLE001 - e.g. a compiler missing at run time
                    self.skipped.append({"impl": name, "device": device, "precision": prec, "fast_math": fast, "reason": f"failed: {e}"})
                    log(f"skip {name} on {device} {prec}: failed: {e}")
                    continue
                one = time.perf_counter() - t0
                isteps = int(max(1, min(steps, self.s.target(device) / max(one, 1e-9))))
                others.append((impl, isteps))
            times = {id(ref): []}
            for impl, _ in others:
                times[id(impl)] = []
            ref.run(steps)
            for impl, isteps in others:
                impl.run(isteps)
            for _ in range(self.s.repeats):
                t0 = time.perf_counter()
                ref.run(steps)
                times[id(ref)].append(time.perf_counter() - t0)
                for impl, isteps in others:
                    t0 = time.perf_counter()
                    impl.run(isteps)
                    times[id(impl)].append(time.perf_counter() - t0)
            rref = self.add("dpwarp-kernel", device, prec, fast, "rk4", "rod", "fixed", res, steps, timing.stats(times[id(ref)]),
                            pendulum_steps=res * res * steps, compile_s=ref.compile_s)
            for impl, isteps in others:
                st = timing.stats(times[id(impl)])
                rec = self.add(impl.name, device, prec, fast, "rk4", "rod", "fixed", res, isteps, st,
                               pendulum_steps=res * res * isteps, compile_s=impl.compile_s,
                               registers=getattr(impl, "registers", None),
                               runs_on="host CPU" if impl.name == "numpy" else device)
                rec["dpwarp_over_this"] = rref["steps_per_s"] / rec["steps_per_s"]
            self.accuracy_check(device, prec, fast, [ref] + [i for i, _ in others], y0, coeffs, res)

    def accuracy_check(self, device, prec, fast, impls, y0, coeffs, res):
        """Each implementation's state after ``accuracy_steps`` steps (t = steps·h, inside the
        predictable horizon) against dpwarp float64 with the REFERENCE kernel options, on the
        timing grid (same shapes: nothing recompiles); NumPy on every k-th start only."""
        ref = baselines.DpwarpKernelImpl(device, "float64", False, self.s.dt, coeffs, model="rod",
                                         params=pendulum_params(RunParams()), options=dataclasses.asdict(REFERENCE))
        ref.load(y0, (res, res))
        ref.run(self.s.accuracy_steps)
        want = ref.state()
        for impl in impls:
            idx = np.arange(len(y0))
            if impl.name == "numpy" and len(y0) > 16384:
                idx = idx[:: len(y0) // 16384][:16384]
            try:
                if isinstance(impl, baselines.DpwarpKernelImpl):
                    impl.load(y0, (res, res))
                else:
                    impl.load(y0[idx])
                impl.run(self.s.accuracy_steps)
                err = np.abs(impl.state()[:, :2] - want[idx, :2]).max(axis=1)
            except Exception as e:  # noqa: BLE001
                self.skipped.append({"impl": impl.name, "device": device, "what": "accuracy", "reason": str(e)})
                continue
            self.accuracy.append(dict(impl=impl.name, device=device, precision=prec, fast_math=fast, steps=self.s.accuracy_steps,
                                      t=self.s.accuracy_steps * self.s.dt, pixels=len(idx),
                                      median_abs_err_rad=float(np.median(err)), p99_abs_err_rad=float(np.quantile(err, 0.99)),
                                      max_abs_err_rad=float(err.max())))

    # ------------------------------------------------------------------ floor

    def main_floor(self, device: str) -> None:
        for prec, fast in precisions_for(device, self.s):
            try:
                pk = floor.measure_peaks(device, prec, fast, target_s=0.02 if self.s.quick else 0.1)
            except Exception as e:  # noqa: BLE001
                self.skipped.append({"what": "peaks", "device": device, "precision": prec, "reason": str(e)})
                continue
            self.peaks.append(dict(device=device, precision=prec, fast_math=fast, **pk))
            opt = KernelOptions(fast_math=fast)
            trig = opt.trig_for(device.startswith("cuda"))
            k = make_fixed_kernel(MODELS["rod"], INTEGRATORS["rk4"], SCALARS[prec], device=device, fast_math=fast)
            ops = floor.count_step_ops(k, trig)
            if ops is None:
                self.skipped.append({"what": "op count", "device": device, "reason": "kernel source not in Warp's cache"})
                continue
            fl = floor.floor(ops, pk)
            got = [r for r in self.records if r["impl"] == "dpwarp-kernel" and r["device"] == device and r["precision"] == prec and r["fast_math"] == fast]
            eng = [r for r in self.records if r["impl"] == "dpwarp-engine" and r["device"] == device and r["precision"] == prec
                   and r["fast_math"] == fast and r["integrator"] == "rk4" and r["mode"] == "fixed"]
            measured = got[0]["steps_per_s"] if got else (eng[0]["steps_per_s"] if eng else None)
            extra = {}
            if not device.startswith("cuda"):
                extra = self._cpu_floor_code(k, ops, prec, pk, measured)
            self.floors.append(dict(device=device, precision=prec, fast_math=fast, trig=trig, ops_per_step=ops, peaks=pk, **fl,
                                    measured_steps_per_s=measured,
                                    achieved=(measured / fl["steps_per_s"]) if measured else None, **extra))
            log(f"floor {device} {prec}{'+fast' if fast else ''}: {ops['flops']} flop + {ops['div']} div + {ops['sincos']} sincos per step "
                f"-> {fl['steps_per_s']:.3e} steps/s at peak; measured {measured or float('nan'):.3e} "
                f"({(measured or 0) / fl['steps_per_s']:.0%})")

    def _cpu_floor_code(self, kernel, ops, prec, pk, measured) -> dict:
        """The CPU floor's evidence: the lane kernel's hot loop as compiled (vector widths,
        FMAs), the count-based check that the floor cannot be beaten, the fraction of the
        theoretical FMA limit reached."""
        from . import objcode

        lanes = kernel_lanes(prec)
        out = {"fma_limit_fraction": (measured * ops["flops"] / pk["theoretical_flops"]) if measured else None}
        try:
            loop = objcode.kernel_hot_loop(kernel)
        except (objcode.ObjdumpMissing, OSError, subprocess.CalledProcessError) as e:
            self.skipped.append({"what": "object code", "device": "cpu", "reason": str(e)})
            return out
        out["kernel_code"] = dict(loop or {}, lanes=lanes, arith_per_step=(loop["arith"] / lanes) if loop else None)
        if loop and pk["code"].get("flops"):
            out["code_check"] = floor.code_check(loop, ops["flops"], lanes, pk["code"]["flops"])
        th, code = pk["theoretical"], pk["code"].get("flops") or {}
        log(f"peak cpu {prec}: measured {pk['flops']:.3e} flop/s on {pk['cores']} cores ({pk['flops_one_core']:.3e} on one: "
            f"{pk['fma_per_cycle_one_core']:.2f} FMA/cycle, scaling {pk['core_scaling']:.2f}x); theoretical {th['flops']:.3e} = "
            f"{th['cores']} cores x {th['fma_ports']} FMA pipes x {th['lanes']} lanes x 2 flop x {th['clock_hz'] / 1e9:.2f} GHz; "
            f"peak loop {code.get('fma', 0)} FMA at {sorted(code.get('widths_bits', {}))} bits; kernel loop "
            f"{(loop or {}).get('arith', 0)} arith ({(loop or {}).get('fma', 0)} FMA) at {sorted((loop or {}).get('widths_bits', {}))} bits per {lanes} lanes")
        return out

    # ------------------------------------------------------------------ sweep

    def main_sweep(self, device: str) -> None:
        """Resolution sweep, rk4 float32 rod: fixed runs (cost ∝ pixels × steps) and flip maps,
        with the peak device memory, through the engine with ``keep_map=False``."""
        base_steps = self.fixed_steps(device, max(self.s.sweep(device)), "float32", False, "rk4")
        for res in self.s.sweep(device):
            if self.out_of_time("sweep"):
                return
            for mode in ("fixed", "flip"):
                tmax = base_steps * self.s.dt if mode == "fixed" else self.s.flip_t_max
                p = standard_params(res, self.s, precision="float32", t_max=tmax)
                st, r = self.engine_run(device, p, mode, repeats=max(1, self.s.repeats // 2), keep_map=False)
                mem = None
                if device.startswith("cuda"):
                    mem = int(wp.get_mempool_used_mem_high(device))
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
                tile = r.tile_size
                self.sweeps.append(dict(device=device, mode=mode, res=res, steps=p.n_steps, tile_size=tile,
                                        pendulum_steps=st["pendulum_steps"], median_s=st["median_s"], spread=st["spread"],
                                        steps_per_s=st["steps_per_s"], ns_per_pixel_step=1e9 * st["median_s"] / st["pendulum_steps"],
                                        device_mem_high_bytes=mem, host_maxrss_bytes=rss,
                                        tile_state_bytes=tile * tile * (4 * np.dtype(np.float32).itemsize + 4 + 8 + 4)))
                log(f"sweep {device} {mode:5s} res {res:5d}: {st['steps_per_s']:.3e} steps/s, "
                    f"{1e9 * st['median_s'] / st['pendulum_steps']:.3f} ns per pixel-step")

    # ------------------------------------------------------------------ variants

    def variant_runs(self, device: str) -> None:
        """Evidence of what limits the kernel: each variant removes or changes one suspected cost."""
        res = self.s.res(device)
        cuda = device.startswith("cuda")
        n_fixed = self.fixed_steps(device, res, "float32", False, "rk4")
        base = dict(fast_math=False, trig="auto", layout="patch", lanes=None)
        vs = [("default", {}), ("trig=native", {"trig": "native"}), ("trig=poly", {"trig": "poly"})]
        if cuda:
            vs += [("fast_math", {"fast_math": True}), ("fast_math+poly", {"fast_math": True, "trig": "poly"}),
                   ("layout=rows", {"layout": "rows"})]
        else:
            vs += [("lanes=1", {"lanes": 1}), ("lanes=1 trig=native (reference)", {"lanes": 1, "trig": "native", "layout": "rows"})]
        todo = []
        for prec in self.s.precisions:
            for name, ch in vs:
                opts = dict(base, **ch)
                if not (prec == "float64" and opts["fast_math"]):
                    todo.append((prec, name, opts))
        jobs = []
        for prec, name, opts in todo:
            sc = SCALARS[prec]
            fk = make_flip_kernels(MODELS["rod"], INTEGRATORS["rk4"], sc, device=device, **opts)
            jobs += [(f"flip_advance {prec} {name}", fk.advance),
                     (f"fixed_advance {prec} {name}", make_fixed_kernel(MODELS["rod"], INTEGRATORS["rk4"], sc, device=device, **opts)),
                     (f"flip_start {prec}", fk.start)]
        self.load_kernels(device, jobs)
        for prec, name, opts in todo:
            if self.out_of_time("variants"):
                break
            for mode in ("fixed", "flip"):
                tmax = n_fixed * self.s.dt if mode == "fixed" else self.s.flip_t_max
                p = standard_params(res, self.s, precision=prec, t_max=tmax)
                st, _ = self.engine_run(device, p, mode, opts, repeats=max(2, self.s.repeats // 2))
                self.variants.append(dict(device=device, variant=name, options=opts, precision=prec, mode=mode, res=res,
                                          steps=p.n_steps, **st))
                log(f"variant {device} {prec} {mode:5s} {name:32s}: {st['steps_per_s']:.3e} steps/s")

    def launch_sizes(self, device: str) -> None:
        """Launch overhead: one fixed run of the whole grid cut into launches of 1 … 4096 steps."""
        res = self.s.res(device)
        n_fixed = self.fixed_steps(device, res, "float32", False, "rk4")
        p = standard_params(res, self.s, precision="float32", t_max=min(n_fixed, 4096) * self.s.dt)
        for per in (1, 4, 16, 64, 256, 1024, 4096):
            if per > p.n_steps:
                break
            times = []
            job = FixedTile(p, _whole(res), device)
            for _ in range(2):
                job.start()
                t0 = time.perf_counter()
                while job.steps_done < job.n_total:
                    job.step(per)
                times.append(time.perf_counter() - t0)
            st = timing.stats(times[1:] or times)
            self.variants.append(dict(device=device, variant=f"steps_per_launch={per}", precision="float32", mode="fixed", res=res,
                                      steps=p.n_steps, steps_per_s=res * res * p.n_steps / st["median_s"], **st))
            log(f"variant {device} launches of {per:5d} steps: {res * res * p.n_steps / st['median_s']:.3e} steps/s")

    def lane_efficiency(self, device: str) -> None:
        """Useful lane-steps / computed lane-steps of a flip map for each patch shape, from its
        per-pixel step counts (the divergence an early exit leaves in a warp or a lane group)."""
        res = self.s.res(device) if not device.startswith("cuda") else min(self.s.res(device), 1024)
        for tmax in (self.s.flip_t_max, 5 * self.s.flip_t_max):
            p = standard_params(res, self.s, precision="float32", t_max=tmax)
            job = OptionFlipTile(p, _whole(res), device)
            job.start()
            while job.steps_done < job.n_total:
                if job.step(job.n_total) == 0:
                    break
            steps = job.state.steps.numpy().astype(np.float64)
            for ph, pw in ((1, 32), (4, 8), (8, 4), (1, 16), (4, 4), (2, 4), (16, 16), (1, 256)):
                if res % ph or res % pw:
                    continue
                g = steps.reshape(res // ph, ph, res // pw, pw).max(axis=(1, 3))
                eff = steps.sum() / max(1.0, g.sum() * ph * pw)
                self.divergence.append(dict(device=device, res=res, t_max=tmax, patch=f"{ph}x{pw}", useful_fraction=float(eff)))
            log(f"lane efficiency {device} t_max {tmax:g}: " + ", ".join(
                f"{d['patch']} {d['useful_fraction']:.2f}" for d in self.divergence if d["t_max"] == tmax and d["device"] == device))

    # ------------------------------------------------------------------ all

    def section(self, name: str, fn, device: str) -> None:
        """Run one part of the benchmark; a failure is reported (and the traceback logged)
        and the others still run, so one machine session always ends with a report."""
        try:
            fn(device)
        except Exception as e:  # noqa: BLE001 - recorded, not hidden
            import traceback

            traceback.print_exc(file=sys.stderr)
            self.skipped.append({"what": name, "device": device, "reason": f"failed: {type(e).__name__}: {e}"})
            log(f"{name} on {device} failed: {e}")

    def run(self, devs: list[str]) -> None:
        for d in devs:
            log(f"device {devices.describe(d)}")
            if self.s.suite == "main":
                for name, fn in (("compile", self.compile_all), ("baselines", self.main_baselines), ("floor", self.main_floor),
                                 ("sweep", self.main_sweep), ("engine runs", self.main_engine)):  # the long matrix last
                    self.section(name, fn, d)
            elif self.s.suite == "driver":
                for name, fn in (("driver refill", self.driver_refill_rows), ("driver maps", self.driver_map_rows)):
                    self.section(name, fn, d)
            else:
                for name, fn in (("variants", self.variant_runs), ("launch sizes", self.launch_sizes),
                                 ("lane efficiency", self.lane_efficiency)):
                    self.section(name, fn, d)

    # ------------------------------------------------------------------ driver

    def driver_map_rows(self, device: str) -> None:
        """Every map kind's rate (rk4, point model), beside the same runs of ``old_src``."""
        cuda = device.startswith("cuda")
        res = self.s.driver_res_cuda if cuda else self.s.driver_res_cpu
        reps = max(1, self.s.repeats // 2)
        stop = lambda: self.out_of_time("driver maps")  # noqa: E731
        for lres, ltmax, lmodel in (self.s.driver_long_cuda if cuda else self.s.driver_long):
            # the flip map where refill matters: long runs (Wikipedia's image is rod, t_max 10000)
            self.driver_maps += driver_rows.map_rates(device, lres, ltmax, 1 if ltmax > 1000 else reps, self.s.old_src,
                                                      log, precisions=("float32",), kinds=(("flip", {}),), stop=stop,
                                                      model=lmodel)
        self.driver_maps += driver_rows.map_rates(device, res, self.s.driver_t_max, reps, self.s.old_src, log,
                                                  precisions=self.s.precisions, stop=stop)

    def driver_refill_rows(self, device: str) -> None:
        """The flip map with lane refill on and off: effective vs fixed-length rate, useful lanes."""
        cuda = device.startswith("cuda")
        res = self.s.refill_res_cuda if cuda else self.s.refill_res_cpu
        tmaxes = self.s.refill_t_max_cuda if cuda else self.s.refill_t_max_cpu
        self.driver_refill += driver_rows.refill_rows(device, res, tmaxes, max(1, self.s.repeats // 2), log,
                                                      stop=lambda: self.out_of_time("driver refill"))
        if cuda:  # what the last launches' few pixels can reach
            self.driver_refill += driver_rows.occupancy_rows(device, self.s.occupancy_res_cuda, max(1, self.s.repeats // 2),
                                                             log, stop=lambda: self.out_of_time("driver refill"))

    def report(self, command: list[str]) -> dict:
        versions = {"dpwarp": __version__, "warp": wp.config.version, "numpy": np.__version__, "python": platform.python_version()}
        for mod in ("torch", "cupy", "jax", "cv2"):
            m = sys.modules.get(mod)
            if m is not None:
                versions[mod] = getattr(m, "__version__", "?")
        return {
            "schema": "dpwarp-bench/1",
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command,
            "machine": {"host": platform.node(), "platform": platform.platform(), "cpu": _cpu_name(), "cpu_count": os.cpu_count()},
            "devices": [devices.describe(d) for d in self.s.devices],
            "versions": versions,
            "settings": dataclasses.asdict(self.s),
            "units": {"steps_per_s": "pendulum-steps per second", "times": "seconds", "h": "natural time units sqrt(l1/g)"},
            "compile": self.compile,
            "records": self.records,
            "accuracy": self.accuracy,
            "peaks": self.peaks,
            "floor": self.floors,
            "sweep": self.sweeps,
            "variants": self.variants,
            "lane_efficiency": self.divergence,
            "driver_maps": self.driver_maps,
            "driver_refill": self.driver_refill,
            "skipped": self.skipped,
        }


def kernel_lanes(prec: str) -> int:
    """Pixels per CPU thread of the default rk4 kernel in ``prec``."""
    return KernelOptions().resolved(INTEGRATORS["rk4"], SCALARS[prec]).lanes


def _whole(res):
    return Tile(0, 0, 0, res, res)


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for ln in f:
                if ln.startswith("model name"):
                    return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def table(rep: dict) -> str:
    """The short table printed last: throughput of every main record, ratios, floors."""
    lines = []
    recs = rep["records"]
    if recs:
        lines.append(f"{'impl':14s} {'device':7s} {'prec':12s} {'integ':6s} {'model':5s} {'mode':5s} {'res':>5s} {'Msteps/s':>10s} {'spread':>7s} {'dpwarp/x':>8s}")
        for r in recs:
            ratio = r.get("dpwarp_over_this")
            host = r.get("runs_on") == "host CPU" and r["device"] != "cpu"
            lines.append(f"{r['impl'] + ('@host' if host else ''):14s} {r['device']:7s} {r['precision'] + ('+fast' if r['fast_math'] else ''):12s} {r['integrator']:6s} "
                         f"{r['model']:5s} {r['mode']:5s} {r['res']:5d} {r['steps_per_s'] / 1e6:10.1f} {r['spread']:6.0%} "
                         f"{(f'{ratio:8.2f}' if ratio else '       -')}")
    for a in rep["accuracy"]:
        lines.append(f"accuracy {a['impl']:14s} {a['device']:7s} {a['precision'] + ('+fast' if a['fast_math'] else ''):12s} "
                     f"t={a['t']:g}: median |Δθ| {a['median_abs_err_rad']:.1e} rad, p99 {a['p99_abs_err_rad']:.1e}")
    for p in rep["peaks"]:
        th = p.get("theoretical")
        lines.append(f"peak  {p['device']:7s} {p['precision'] + ('+fast' if p['fast_math'] else ''):12s} measured {p['flops'] / 1e9:8.1f} Gflop/s"
                     + (f", theoretical {th['flops'] / 1e9:.1f} = {th['cores']} cores x {th['fma_ports']} FMA x {th['lanes']} lanes x 2 x "
                        f"{th['clock_hz'] / 1e9:.2f} GHz ({p['flops'] / th['flops']:.0%}); one core {p['fma_per_cycle_one_core']:.2f} FMA/cycle, "
                        f"2 cores {p['core_scaling']:.2f}x; peak loop {(p['code'].get('flops') or {}).get('fma', '?')} FMA "
                        f"{_bits((p['code'].get('flops') or {}).get('widths_bits', {}))} bit" if th else ""))
    for f in rep["floor"]:
        kc = f.get("kernel_code")
        lines.append(f"floor {f['device']:7s} {f['precision'] + ('+fast' if f['fast_math'] else ''):12s} {f['ops_per_step']['flops']} flop "
                     f"+ {f['ops_per_step']['div']} div + {f['ops_per_step']['sincos']} sincos/step: limit {f['steps_per_s'] / 1e6:.1f} "
                     f"Msteps/s, achieved " + (f"{f['achieved']:.0%}" if f["achieved"] is not None else "- (kernel not timed)")
                     + (f", FMA limit {f['fma_limit_fraction']:.0%}" if f.get("fma_limit_fraction") else "")
                     + (f"; kernel loop {kc['arith']} arith ({kc['fma']} FMA, {_bits(kc['widths_bits'])} bit) per {kc['lanes']} lanes" if kc else ""))
    for v in rep["variants"]:
        lines.append(f"variant {v['device']:7s} {v['precision']:8s} {v['mode']:5s} {v['variant']:34s} {v['steps_per_s'] / 1e6:10.1f} Msteps/s")
    lines += driver_rows.table_lines(rep)
    for s in rep["skipped"]:
        lines.append(f"skipped {s.get('impl', s.get('what', s.get('device', '?')))}: {s['reason'][:110]}")
    return "\n".join(lines)


def _bits(widths: dict) -> list[int]:
    """Register widths of a counted loop, ascending (JSON keys are strings)."""
    return sorted(int(b) for b in widths)


def chart_series(rep: dict) -> dict:
    series = {}
    for s in rep["sweep"]:
        series.setdefault(f"dpwarp {s['device']} f32 rk4 {s['mode']}", []).append((s["res"], s["steps_per_s"]))
    for r in rep["records"]:
        if r["impl"] != "dpwarp-engine" and r["integrator"] == "rk4" and r["mode"] == "fixed":
            key = f"{r['impl']} {r['device']} {r['precision'][-2:]}{'+fast' if r['fast_math'] else ''}"
            series.setdefault(key, []).append((r["res"], r["steps_per_s"]))
    return series

