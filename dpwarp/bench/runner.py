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
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .. import __version__, devices
from ..engine import run_map
from ..flipmap import SCALARS, pendulum_params
from ..grid import Tile, axes
from ..kernels.fixed import make_fixed_kernel
from ..kernels.options import cpu_lanes_setting
from ..kernels.flip import make_flip_kernels
from ..kernels.options import REFERENCE
from ..kernels.solvers import SOLVERS
from ..kernels.models import MODELS
from ..kinds import mirror_refusal
from ..params import RunParams
from . import adaptive, baselines, megno, timing
from .jobs import FixedTile, OptionFlipTile, factory

PROG = "dpwarp bench"
SUITES = ("main", "variants", "adaptive", "systems", "symmetry", "kinds", "megno", "explore")


@dataclasses.dataclass
class Settings:
    """What to run.  ``res`` is pixels per side of the standard window θ ∈ [−3, 3]², at rest."""

    quick: bool = False
    suite: str = "main"
    devices: tuple = ()
    res_cpu: int = 256
    res_cuda: int = 2048
    # the main suite times constant steps (the fixed-length kernel); the adaptive suite takes every solver
    integrators: tuple = tuple(k for k, v in SOLVERS.items() if not v.adaptive)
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
    # adaptive suite: a reference-grade flip map (point model, float64), RK4 against the adaptive pairs
    adaptive_res_cpu: int = 64
    adaptive_res_cuda: int = 512
    adaptive_t_max: float = 30.0
    adaptive_target: float = 1e-8  # largest flip-time error allowed on the trusted pixels
    adaptive_methods: tuple = ("rk4", "dopri54", "dop853")
    # systems suite: the flip map of every built-in system (rk4), the two-link ones hand-written
    # and generated from the Lagrangian, in one run
    systems_res_cpu: int = 128
    systems_res_cuda: int = 1024
    systems_t_max: float = 20.0
    # and the triple pendulum's flip volume, in slabs of slices and one slice at a time
    volume_res_cpu: int = 32
    volume_res_cuda: int = 256
    volume_t_max: float = 20.0
    volume_precision: str = "float32"
    # symmetry suite: the main job (flipmap's defaults: rod, rk4, float64, [-3, 3]², at rest, t_max 100)
    # integrated whole and on its top half, mirrored
    symmetry_res_cpu: int = 512
    symmetry_res_cuda: int = 1024
    symmetry_t_max: float = 100.0
    # kinds suite: every registered map kind (dpwarp.kinds.MAP_KINDS) with its default options on one
    # job (flipmap's defaults: rod, rk4, float64, [-3, 3]², at rest), each against the flip map
    kinds_res_cpu: int = 64
    kinds_res_cuda: int = 1024
    kinds_t_max: float = 20.0
    # megno suite: the MEGNO map's shortest T that classifies regular/chaotic as the FTLE map at
    # T = 10³ does (dpwarp.bench.megno), rod model, rk4, float64, mirrored
    megno_res_cpu: int = 64
    megno_res_cuda: int = 512
    megno_t_ref: float = 1000.0
    megno_t_list: tuple = (10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0)
    megno_lambda_threshold: float = 0.02
    # explore suite: the explorer's whole plane (the page's requests, every tile final) against
    # compute_map of the same pixels with flipmap's defaults (mirrored), alternated
    explore_view: int = 512
    explore_tile_px: int = 256
    explore_t_max: float = 100.0
    explore_repeats: int = 3

    @classmethod
    def quick_settings(cls, **kw) -> "Settings":
        base = dict(quick=True, res_cpu=32, res_cuda=256, integrators=("rk4",), models=("rod",), precisions=("float32",),
                    adaptive_res_cpu=16, adaptive_res_cuda=64, adaptive_t_max=5.0, symmetry_res_cpu=24, symmetry_res_cuda=64,
                    kinds_res_cpu=16, kinds_res_cuda=64, kinds_t_max=2.0,
                    symmetry_t_max=5.0, explore_view=64, explore_tile_px=32, explore_t_max=5.0,
                    explore_repeats=1, megno_res_cpu=16, megno_res_cuda=64, megno_t_ref=20.0,
                    megno_t_list=(5.0, 10.0, 20.0), repeats=2, target_s_cpu=0.05, target_s_cuda=0.05, flip_t_max=2.0, sweep_cpu=(16, 32),
                    sweep_cuda=(128, 256), baselines=("dpwarp-kernel", "numpy", "cuda-c"), accuracy_steps=50)
        base.update(kw)
        return cls(**base)

    def res(self, device):
        return self.res_cuda if device.startswith("cuda") else self.res_cpu

    def target(self, device):
        return self.target_s_cuda if device.startswith("cuda") else self.target_s_cpu

    def sweep(self, device):
        return self.sweep_cuda if device.startswith("cuda") else self.sweep_cpu

    def adaptive_res(self, device):
        return self.adaptive_res_cuda if device.startswith("cuda") else self.adaptive_res_cpu

    def symmetry_res(self, device):
        return self.symmetry_res_cuda if device.startswith("cuda") else self.symmetry_res_cpu

    def megno_res(self, device):
        return self.megno_res_cuda if device.startswith("cuda") else self.megno_res_cpu


def log(msg: str) -> None:
    print(f"{PROG}: {time.strftime('%H:%M:%S')} {msg}", file=sys.stderr, flush=True)


def available_devices() -> tuple[list[str], list[dict]]:
    """Devices Warp can compile for here, and the reasons for those it cannot."""
    devices.init()
    out, skipped = [], []
    if wp.is_cpu_available():
        try:  # the GPU machines may ship Warp without its CPU compiler
            k = make_fixed_kernel(MODELS["rod"], SOLVERS["rk4"], wp.float32)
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
        self.sweeps: list[dict] = []
        self.accuracy: list[dict] = []
        self.variants: list[dict] = []
        self.divergence: list[dict] = []
        self.adaptive: list[dict] = []
        self.systems: list[dict] = []
        self.volumes: list[dict] = []
        self.symmetry: list[dict] = []
        self.kinds: list[dict] = []
        self.megno: list[dict] = []
        self.explore: list[dict] = []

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
                    m, i = MODELS[model], SOLVERS[integ]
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
            fk = make_flip_kernels(MODELS["rod"], SOLVERS["rk4"], sc, device=device, **opts)
            jobs += [(f"flip_advance {prec} {name}", fk.advance),
                     (f"fixed_advance {prec} {name}", make_fixed_kernel(MODELS["rod"], SOLVERS["rk4"], sc, device=device, **opts)),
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
        lanes = cpu_lanes_setting()
        if lanes is not None and "cpu" in devs:
            log(f"DPWARP_CPU_LANES={lanes}: CPU kernels run {lanes} pixel(s) per thread, not the solvers' SIMD lanes; "
                "these CPU rates are not the default build's")
        for d in devs:
            log(f"device {devices.describe(d)}")
            if self.s.suite == "main":
                for name, fn in (("compile", self.compile_all), ("baselines", self.main_baselines),
                                 ("sweep", self.main_sweep), ("engine runs", self.main_engine)):  # the long matrix last
                    self.section(name, fn, d)
            elif self.s.suite == "adaptive":
                self.section("adaptive", self.adaptive_rows, d)
            elif self.s.suite == "systems":
                self.section("systems", self.system_rows, d)
                self.section("volume", self.volume_rows, d)
            elif self.s.suite == "symmetry":
                self.section("symmetry", self.symmetry_rows, d)
            elif self.s.suite == "kinds":
                self.section("kinds", self.kind_rows, d)
            elif self.s.suite == "megno":
                self.section("megno", self.megno_rows, d)
            elif self.s.suite == "explore":
                self.section("explore", self.explore_rows, d)
            else:
                for name, fn in (("variants", self.variant_runs), ("launch sizes", self.launch_sizes),
                                 ("lane efficiency", self.lane_efficiency)):
                    self.section(name, fn, d)

    # ------------------------------------------------------------------ adaptive

    def adaptive_rows(self, device: str) -> None:
        """The cheapest setting of each method that reaches ``adaptive_target`` on a reference-grade
        flip map, with its wall time and rhs evaluations (:func:`dpwarp.bench.adaptive.measure`)."""
        if self.out_of_time("adaptive"):
            return
        res = self.s.adaptive_res(device)
        base = RunParams(model="point", res=res, t_max=self.s.adaptive_t_max, dt=0.01, precision="float64")
        log(f"adaptive {device}: {res}² point flip map, t_max {base.t_max:g}, float64, target {self.s.adaptive_target:g}")
        rows, trusted = adaptive.measure(base, device, self.s.adaptive_target, self.s.adaptive_methods, log=log)
        self.adaptive.append(dict(device=device, device_name=devices.describe(device), res=res, t_max=base.t_max,
                                  model=base.model, precision=base.precision, target=self.s.adaptive_target,
                                  trusted_pixels=trusted, rows=[dataclasses.asdict(r) for r in rows]))

    # ------------------------------------------------------------------ systems

    def system_rows(self, device: str) -> None:
        """The flip map of every built-in system on the standard window (rk4, at rest): the
        two-link systems with their hand-written kernels and with the equations generated from
        their Lagrangians (the ratio is ``generated_over_hand``), the chains of 3-5 links on
        the plane (θ1, θ2) with the others at 0.  Each run is the median of the repeats."""
        from ..systems import SYSTEMS

        res = self.s.systems_res_cuda if device.startswith("cuda") else self.s.systems_res_cpu
        if self.s.quick:
            res = min(res, 32)
        cases = []
        for name, system in SYSTEMS.items():
            cases += [(name, False)] + ([(name, True)] if system.n == 2 else [])
        for prec in self.s.precisions:
            hand = {}
            for name, gen in cases:
                if self.out_of_time("systems"):
                    return
                p = standard_params(res, self.s, model=name, precision=prec, t_max=self.s.systems_t_max,
                                    generated=gen)
                st, r = self.engine_run(device, p, "flip", None, repeats=max(2, self.s.repeats // 2))
                counts = {int(k): int(v) for k, v in zip(*np.unique(r.status, return_counts=True))}
                row = dict(device=device, device_name=devices.describe(device), system=name, n=p.system.n,
                           equations="generated" if gen or p.system.n != 2 else "hand-written", precision=prec,
                           res=res, t_max=p.t_max, steps=p.n_steps, status_counts=counts, **st)
                if p.system.n == 2 and not gen:
                    hand[name] = row["steps_per_s"]
                elif name in hand:
                    row["generated_over_hand"] = row["steps_per_s"] / hand[name]
                self.systems.append(row)
                ratio = f", {row['generated_over_hand']:.2f}× the hand-written" if "generated_over_hand" in row else ""
                log(f"system {device} {prec} {name:10s} {row['equations']:12s} res {res}: "
                    f"{row['steps_per_s']:.3e} steps/s{ratio}")

    def volume_rows(self, device: str) -> None:
        """The triple pendulum's flip volume (RES³, float32 by default, at rest, mirrored) computed with
        the slices in slabs (:func:`dpwarp.volume.slab_slices`: CUDA's default; on the CPU 4
        slices) and one slice at a time, fresh each time, timed in alternation (the wall time of
        the whole computation, tile folders and assembly included; ``integrating_s`` the part
        spent in the kernels' loops); the rates are pendulum-steps per second of the integrated
        half, and whether the volumes are the same bytes."""
        import tempfile
        from pathlib import Path

        from ..volume import VolumeSpec, compute_volume, slab_slices

        if self.out_of_time("volume"):
            return
        res = self.s.volume_res_cuda if device.startswith("cuda") else self.s.volume_res_cpu
        if self.s.quick:
            res = min(res, 16)
        spec = VolumeSpec(RunParams(model="triple", res=res, t_max=self.s.volume_t_max,
                                    precision=self.s.volume_precision), 3)
        slab = slab_slices([device], res)
        modes = {"slabs": slab if slab > 1 else 4, "alone": 1}
        runs = {m: [] for m in modes}
        data = {}
        with tempfile.TemporaryDirectory(prefix="dpwarp_bench_volume_") as tmp:
            for repeat in range(1 + max(2, self.s.repeats // 2)):  # repeat 0: warm-up
                for mode, k in modes.items():
                    if repeat and self.out_of_time("volume"):
                        return
                    d = Path(tmp) / f"{mode}{repeat}"
                    d.mkdir()
                    t0 = time.perf_counter()
                    st = compute_volume(spec, d / "v", d / "v.npy", d / "s.npy", [device], slab=k)
                    if repeat:
                        runs[mode].append((time.perf_counter() - t0, st))
                    data[mode] = ((d / "v.npy").read_bytes(), (d / "s.npy").read_bytes())
        rec = dict(device=device, device_name=devices.describe(device), system="triple", res=res,
                   t_max=spec.params.t_max, precision=spec.params.precision, integrator=spec.params.integrator,
                   slab_slices=modes["slabs"], same_volume=bool(data["slabs"] == data["alone"]))
        for mode in modes:
            st = timing.stats([wall for wall, _ in runs[mode]])
            steps = runs[mode][-1][1].pendulum_steps
            rec[mode] = dict(st, pendulum_steps=int(steps), steps_per_s=steps / st["median_s"],
                             integrating_s=[r.elapsed_s for _, r in runs[mode]])
        rec["slabs_speedup"] = rec["alone"]["median_s"] / rec["slabs"]["median_s"]
        self.volumes.append(rec)
        log(f"volume {device} triple {res}³ {spec.params.precision}: slabs of {modes['slabs']} {rec['slabs']['median_s']:.2f} s, "
            f"one slice at a time {rec['alone']['median_s']:.2f} s (speed-up {rec['slabs_speedup']:.2f}), "
            f"same volume {rec['same_volume']}")

    # ------------------------------------------------------------------ symmetry

    def symmetry_rows(self, device: str) -> None:
        """The main job's flip map integrated whole and on its top half (mirrored), timed in
        alternation repeat by repeat: the rate of each in pendulum-steps per second of the
        pixels the map covers (the whole run's steps over each run's median time), the
        mirrored run's integrated rate, the speed-up of the medians and of the fastest runs,
        and whether the two maps are the same bit for bit."""
        if self.out_of_time("symmetry"):
            return
        p = RunParams(model="rod", res=self.s.symmetry_res(device), t_max=self.s.symmetry_t_max, dt=self.s.dt)
        why = mirror_refusal("flip", p)
        if why is not None:
            self.skipped.append({"what": "symmetry", "device": device, "reason": why})
            return
        fac = factory(OptionFlipTile, None)
        runs = {False: [], True: []}
        for mirror in (False, True):  # warm-up: kernels loaded, memory pools filled
            run_map(p, fac, device, mirror=mirror)
        for _ in range(self.s.repeats):
            for mirror in (False, True):
                runs[mirror].append(run_map(p, fac, device, mirror=mirror))
        full, half = runs[False][-1], runs[True][-1]
        same = (full.values.tobytes() == half.values.tobytes() and full.status.tobytes() == half.status.tobytes())
        st_full = timing.stats([r.elapsed_s for r in runs[False]])
        st_half = timing.stats([r.elapsed_s for r in runs[True]])
        covered = full.pendulum_steps
        rec = dict(device=device, device_name=devices.describe(device), res=p.res, t_max=p.t_max, dt=p.dt,
                   model=p.model, integrator=p.integrator, precision=p.precision, tile_size=full.tile_size,
                   covered_steps=int(covered), same_map=bool(same),
                   covered_steps_match=bool(half.covered_steps == covered),
                   full=dict(st_full, pendulum_steps=int(full.pendulum_steps), steps_per_s=covered / st_full["median_s"]),
                   mirrored=dict(st_half, pendulum_steps=int(half.pendulum_steps),
                                 integrated_steps_per_s=half.pendulum_steps / st_half["median_s"],
                                 steps_per_s=covered / st_half["median_s"]),
                   speedup=st_full["median_s"] / st_half["median_s"],
                   # the fastest runs: what other jobs on a shared machine disturb least
                   speedup_of_fastest=st_full["min_s"] / st_half["min_s"])
        self.symmetry.append(rec)
        log(f"symmetry {device} {p.res}² flip map t_max {p.t_max:g}: full {rec['full']['steps_per_s']:.3e}, mirrored "
            f"{rec['mirrored']['steps_per_s']:.3e} covered steps/s ({rec['mirrored']['integrated_steps_per_s']:.3e} "
            f"integrated), speed-up {rec['speedup']:.2f} (fastest runs {rec['speedup_of_fastest']:.2f}), same map: {same}")

    # ------------------------------------------------------------------ kinds

    def kind_rows(self, device: str) -> None:
        """Every registered map kind with its default options on the same job, in one run: each
        kind's first run (with the kernels' build where they were not cached), then ``repeats``
        rounds of one run of every kind in turn, so that a load that drifts on a shared machine
        falls on all kinds alike.  Per kind: the median rate (pendulum-steps per second: the
        steps its pixels integrated, a twin's or the trust map's two runs counted twice, a
        tangent system's step once), its ratio to the flip map's median rate, and the ratio of
        the fastest runs (what other jobs disturb least).  Every pixel is integrated (no
        mirror), so the rates compare the kernels.  After the kinds' defaults, the trust map
        of each value map it judges (``--trust-on ftle`` …: that map's kernels twice, at dt
        and dt/2), a row each (``case`` ``trust:NAME``, its ``options``)."""
        from ..kinds.trust import VALUE_TRUST
        from ..maps import MAP_KINDS, MapOptions, compute_map

        res = self.s.kinds_res_cuda if device.startswith("cuda") else self.s.kinds_res_cpu
        p = RunParams(model="rod", res=res, t_max=self.s.kinds_t_max, dt=self.s.dt)
        # flip first: the others are measured against it
        cases = {k: (k, {}) for k in MAP_KINDS} | {f"trust:{on}": ("trust", {"trust_on": on}) for on in VALUE_TRUST}
        first, runs = {}, {c: [] for c in cases}
        for case, (kind, opts) in cases.items():
            if self.out_of_time("kinds"):
                return
            t0 = time.perf_counter()
            compute_map(kind, p, MapOptions(**opts), device)  # warm-up: kernels built or loaded
            first[case] = time.perf_counter() - t0
            log(f"kind {device} {case}: first run {first[case]:.1f} s")
        for _ in range(self.s.repeats):
            if self.out_of_time("kinds"):
                break
            for case, (kind, opts) in cases.items():
                runs[case].append(compute_map(kind, p, MapOptions(**opts), device))
        if not runs["flip"]:
            return
        done = [c for c in cases if runs[c]]
        stats = {c: timing.stats([r.elapsed_s for r in runs[c]]) for c in done}
        rate = {c: runs[c][-1].pendulum_steps / stats[c]["median_s"] for c in done}
        fastest = {c: runs[c][-1].pendulum_steps / stats[c]["min_s"] for c in done}
        for case in done:
            kind, opts = cases[case]
            row = dict(device=device, device_name=devices.describe(device), case=case, kind=kind, options=opts,
                       res=res, t_max=p.t_max, dt=p.dt, model=p.model, integrator=p.integrator, precision=p.precision,
                       pendulum_steps=int(runs[case][-1].pendulum_steps), first_run_s=first[case],
                       steps_per_s=rate[case], over_flip=rate[case] / rate["flip"],
                       fastest_over_flip=fastest[case] / fastest["flip"], **stats[case])
            self.kinds.append(row)
            log(f"kind {device} {case:14s} {res}² t_max {p.t_max:g}: {rate[case]:.3e} steps/s, "
                f"{row['over_flip']:.2f}× the flip map (fastest runs {row['fastest_over_flip']:.2f}×)")

    # ------------------------------------------------------------------ megno

    def megno_rows(self, device: str) -> None:
        """The MEGNO map's shortest T agreeing with the FTLE map's classification at
        ``megno_t_ref`` on 95 % of the pixels, and the time ratio (:func:`dpwarp.bench.megno.measure`)."""
        if self.out_of_time("megno"):
            return
        base = RunParams(model="rod", res=self.s.megno_res(device), dt=self.s.dt, precision="float64")
        log(f"megno {device}: {base.res}² {base.model} map, ftle at T = {self.s.megno_t_ref:g} against megno at "
            f"T = {', '.join(f'{t:g}' for t in self.s.megno_t_list)}")
        rec = megno.measure(base, device, self.s.megno_t_ref, self.s.megno_t_list, self.s.megno_lambda_threshold,
                            log=log, out_of_time=lambda: self.out_of_time("megno"))
        self.megno.append(dict(device=device, device_name=devices.describe(device), **rec))

    # ------------------------------------------------------------------ explore

    def explore_rows(self, device: str) -> None:
        """The explorer's whole plane at ``explore_view``² pixels, asked for as the page asks
        (coarse pass, then the full pass slice by slice, until every tile is final), against
        ``compute_map`` of the same pixels with flipmap's defaults (the top half integrated,
        mirrored), alternated repeat by repeat (:func:`dpwarp.bench.explore.measure`)."""
        if self.out_of_time("explore"):
            return
        from . import explore

        rec = explore.measure(device, self.s.explore_view, self.s.explore_tile_px, self.s.explore_t_max,
                              self.s.explore_repeats, log=log)
        rec.update(device=device, device_name=devices.describe(device))
        self.explore.append(rec)
        log(f"explore {device} whole plane {rec['view_px']}² t_max {rec['t_max']:g}: explorer {rec['explorer_median_s']:.1f} s, "
            f"flipmap {rec['flipmap_median_s']:.1f} s (explorer/flipmap {rec['explorer_over_flipmap']:.2f}, "
            f"CPU {rec['explorer_cpu_over_flipmap']:.2f}), same pixels: {rec['same_pixels']}")

    def report(self, command: list[str]) -> dict:
        versions = {"dpwarp": __version__, "warp": wp.config.version, "numpy": np.__version__, "python": platform.python_version()}
        for mod in ("torch", "cupy", "jax", "cv2"):
            m = sys.modules.get(mod)
            if m is not None:
                versions[mod] = getattr(m, "__version__", "?")
        return {
            "schema": "dpwarp-bench/2",
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command,
            "machine": {"host": platform.node(), "platform": platform.platform(), "cpu": _cpu_name(), "cpu_count": os.cpu_count()},
            "devices": [devices.describe(d) for d in self.s.devices],
            "versions": versions,
            "settings": dict(dataclasses.asdict(self.s), cpu_lanes_setting=cpu_lanes_setting()),
            "units": {"steps_per_s": "pendulum-steps per second", "times": "seconds", "h": "natural time units sqrt(l1/g)"},
            "compile": self.compile,
            "records": self.records,
            "accuracy": self.accuracy,
            "sweep": self.sweeps,
            "variants": self.variants,
            "lane_efficiency": self.divergence,
            "adaptive": self.adaptive,
            "systems": self.systems,
            "volumes": self.volumes,
            "symmetry": self.symmetry,
            "kinds": self.kinds,
            "megno": self.megno,
            "explore": self.explore,
            "skipped": self.skipped,
        }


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
    """The short table printed last: throughput of every record, ratios, accuracy, variants, adaptive rows."""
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
    for v in rep["variants"]:
        lines.append(f"variant {v['device']:7s} {v['precision']:8s} {v['mode']:5s} {v['variant']:34s} {v['steps_per_s'] / 1e6:10.1f} Msteps/s")
    for a in rep.get("adaptive", []):
        lines.append(f"adaptive {a['device']} {a['res']}² {a['model']} flip map, t_max {a['t_max']:g}, {a['precision']}: "
                     f"flip times within {a['target']:g} on {a['trusted_pixels']} trusted pixels")
        lines.append(adaptive.table([adaptive.Row(**r) for r in a["rows"]]))
    for r in rep.get("systems", []):
        ratio = f"{r['generated_over_hand']:6.2f}× hand" if "generated_over_hand" in r else ""
        lines.append(f"system {r['device']:7s} {r['precision']:8s} {r['system']:10s} n={r['n']} {r['equations']:12s} "
                     f"res {r['res']:5d} {r['steps_per_s'] / 1e6:10.1f} Msteps/s {ratio}")
    for v in rep.get("volumes", []):
        lines.append(f"volume {v['device']:7s} triple {v['res']}³ {v['precision']} t_max {v['t_max']:g}: slabs of {v['slab_slices']} "
                     f"{v['slabs']['median_s']:.2f} s ({v['slabs']['steps_per_s'] / 1e6:.1f} Msteps/s), one slice at a "
                     f"time {v['alone']['median_s']:.2f} s ({v['alone']['steps_per_s'] / 1e6:.1f} Msteps/s), speed-up "
                     f"{v['slabs_speedup']:.2f}, same volume {v['same_volume']}")
    for s in rep.get("symmetry", []):
        lines.append(f"symmetry {s['device']:7s} {s['res']}² {s['model']} flip map t_max {s['t_max']:g} {s['precision']}: "
                     f"full {s['full']['steps_per_s'] / 1e6:.1f}, mirrored {s['mirrored']['steps_per_s'] / 1e6:.1f} "
                     f"Msteps/s of covered pixels ({s['mirrored']['integrated_steps_per_s'] / 1e6:.1f} integrated), "
                     f"speed-up {s['speedup']:.2f} (fastest runs {s['speedup_of_fastest']:.2f}), same map {s['same_map']}")
    for k in rep.get("kinds", []):
        lines.append(f"kind {k['device']:7s} {k.get('case', k['kind']):14s} {k['model']} {k['integrator']} {k['precision']} res {k['res']:5d} "
                     f"t_max {k['t_max']:g}: {k['steps_per_s'] / 1e6:10.2f} Msteps/s {k['over_flip']:6.2f}× flip "
                     f"(fastest runs {k['fastest_over_flip']:.2f}×)")
    for m in rep.get("megno", []):
        lines.append(megno.table(m))
    for e in rep.get("explore", []):
        lines.append(f"explore {e['device']:7s} whole plane {e['view_px']}² ({e['tile_px']}² tiles) flip map t_max {e['t_max']:g}: "
                     f"explorer {e['explorer_median_s']:.1f} s to every tile final, flipmap {e['flipmap_median_s']:.1f} s "
                     f"(explorer/flipmap {e['explorer_over_flipmap']:.2f}, CPU "
                     f"{e['explorer_cpu_over_flipmap']:.2f}, pendulum-steps {e.get('explorer_steps_over_flipmap', float('nan')):.4f}), "
                     f"same pixels {e['same_pixels']}")
    for s in rep["skipped"]:
        lines.append(f"skipped {s.get('impl', s.get('what', s.get('device', '?')))}: {s['reason'][:110]}")
    return "\n".join(lines)


def chart_series(rep: dict) -> dict:
    series = {}
    for s in rep["sweep"]:
        series.setdefault(f"dpwarp {s['device']} f32 rk4 {s['mode']}", []).append((s["res"], s["steps_per_s"]))
    for r in rep["records"]:
        if r["impl"] != "dpwarp-engine" and r["integrator"] == "rk4" and r["mode"] == "fixed":
            key = f"{r['impl']} {r['device']} {r['precision'][-2:]}{'+fast' if r['fast_math'] else ''}"
            series.setdefault(key, []).append((r["res"], r["steps_per_s"]))
    return series

