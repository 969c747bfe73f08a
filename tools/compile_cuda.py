"""Compile every CUDA path of the map kernels ahead of time (NVRTC, no GPU needed).

``python -m tools.compile_cuda [--arch 90] [--quick]``: builds the CUDA form of every
map's advance and start kernels (each observer, float32 and float64, refill on and off,
fast math on and off; ``--quick``: refill on, accurate maths only) and of the
fixed-length kernel, and compiles each module with ``wp.compile_aot_module``; a CUDA-only
compile error fails here, with the kernel's name.
"""

import argparse
import sys
import tempfile
import time

import warp as wp

from dpwarp.kernels.driver import make_map_kernels
from dpwarp.kernels.fixed import make_fixed_kernel
from dpwarp.kernels.options import KernelOptions
from dpwarp.kernels.flip import FLIP
from dpwarp.kernels.models import MODELS
from dpwarp.kernels.megno import MEGNO_OBSERVER
from dpwarp.kernels.sensitivity import ENERGY, FINAL, FTLE, HORIZON, TWIN_FTLE
from dpwarp.kernels.solvers import SOLVERS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--integrators", default="rk4")
    ap.add_argument("--pairs", default="dopri54,dop853", help="adaptive kernels (every observer) of these pairs ('' for none)")
    ap.add_argument("--system-solvers", default="rk4,dopri54", help="the solvers of --systems' kernels")
    ap.add_argument("--systems", default="rod,point,triple,chain-4",
                    help="systems whose spectrum, MEGNO, section (two links) and generated flip/FTLE/twin/energy "
                    "kernels are built too (with --system-solvers, float32 and float64; '' for none)")
    a = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    out = tempfile.mkdtemp(prefix="dpwarp_aot_")
    model = MODELS["rod"]
    jobs = []
    for name in a.integrators.split(","):
        integ = SOLVERS[name]
        for scalar in (wp.float32, wp.float64):
            for obs in (FLIP, FTLE, TWIN_FTLE, HORIZON, ENERGY, FINAL, MEGNO_OBSERVER):
                for refill in ((True,) if a.quick else (True, False)):
                    for fast in ((False,) if a.quick else (False, True)):
                        k = make_map_kernels(model, integ, scalar, obs, "cuda", KernelOptions(fast_math=fast, refill=refill))
                        tag = f"{obs.name} {name} {scalar.__name__} refill={refill} fast={fast}"
                        jobs.append((tag + " advance", k.advance))
                        jobs.append((tag + " start", k.start))
            jobs.append((f"fixed {name} {scalar.__name__}", make_fixed_kernel(model, integ, scalar, device="cuda")))
    from dpwarp.kernels.layout import active_flags, active_order

    jobs += [("refill list: active_flags", active_flags), ("refill list: active_order", active_order)]

    for name in filter(None, a.pairs.split(",")):  # adaptive pairs: the same driver, every observer
        for scalar in (wp.float32, wp.float64):
            for obs in (FLIP, FTLE, TWIN_FTLE, HORIZON, ENERGY, FINAL, MEGNO_OBSERVER):
                k = make_map_kernels(model, SOLVERS[name], scalar, obs, "cuda", KernelOptions())
                tag = f"adaptive {obs.name} {name} {scalar.__name__}"
                jobs += [(tag + " advance", k.advance), (tag + " start", k.start), (tag + " clock_start", k.clock_start)]
    jobs += _system_jobs(filter(None, a.systems.split(",")), a.system_solvers.split(","))
    seen = set()
    failed = 0
    for tag, kernel in jobs:
        if id(kernel.module) in seen:
            continue
        seen.add(id(kernel.module))
        t0 = time.perf_counter()
        try:
            wp.compile_aot_module(kernel.module, arch=a.arch, module_dir=out)
            print(f"ok   {tag} ({time.perf_counter() - t0:.1f} s)", flush=True)
        except Exception as e:  # noqa: BLE001 - report every failing kernel, then fail
            failed += 1
            print(f"FAIL {tag}: {e}", flush=True)
    print(f"{len(seen) - failed} of {len(seen)} modules compiled for sm_{a.arch}", flush=True)
    return 1 if failed else 0


def _system_jobs(names, solvers=("rk4", "dopri54")):
    """The kernels of the observers that carry more than one tangent vector or read a system's
    own structs: the Lyapunov spectrum, MEGNO, the Poincaré section (two links), and for the
    generated equations (``--system`` of more links, or a two-link system's ``generated``)
    the flip, FTLE, twin, horizon, final-state and energy maps."""
    from dpwarp.kernels.lyapunov import spectrum_observer
    from dpwarp.kernels.section import SECTION
    from dpwarp.kernels.sensitivity import energy_observer
    from dpwarp.map_jobs import device_model
    from dpwarp.params import RunParams

    jobs = []
    for name in names:
        p = RunParams(model=name)
        models = [device_model(p)] + ([device_model(p.replace(generated=True))] if p.two_link else [])
        for model in models:
            dim = model.dim
            gen = model is not MODELS.get(name)
            observers = [spectrum_observer(dim), MEGNO_OBSERVER]
            if gen:
                observers += [FLIP, FTLE, TWIN_FTLE, HORIZON, FINAL, energy_observer(model)]
            if dim == 4 and not gen:
                observers.append(SECTION)
            for integ in solvers:
                for scalar in (wp.float32, wp.float64):
                    for obs in observers:
                        k = make_map_kernels(model, SOLVERS[integ], scalar, obs, "cuda", KernelOptions())
                        tag = f"{name}{' generated' if gen and p.two_link else ''} {obs.name} {integ} {scalar.__name__}"
                        jobs += [(tag + " advance", k.advance), (tag + " start", k.start)]
                        if SOLVERS[integ].adaptive:
                            jobs.append((tag + " clock_start", k.clock_start))
    return jobs


if __name__ == "__main__":
    sys.exit(main())
