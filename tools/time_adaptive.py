#!/usr/bin/env python3
"""Wall time of the adaptive flip map on the CPU: ``python -m tools.time_adaptive [RES]``.

Point model, RES² (default 128), t_max 30, float64, rtol 1e-10 (atol rtol/100), dop853 then
dopri54; each compiled first on an 8² map, then the best of two runs; prints wall seconds,
accepted and rejected steps and rhs evaluations (docs/adaptive.md).
"""

import sys
import time

from dpwarp.flipmap import compute_flip_map
from dpwarp.params import RunParams


def main(argv):
    res = int(argv[0]) if argv else 128
    for integ in ("dop853", "dopri54"):
        p = RunParams(model="point", res=res, t_max=30.0, dt=0.5, integrator=integ, rtol=1e-10, atol=1e-12,
                      precision="float64")
        compute_flip_map(p.replace(res=8), "cpu")  # compile and load
        best = None
        for _ in range(2):
            t0 = time.perf_counter()
            r = compute_flip_map(p, "cpu")
            w = time.perf_counter() - t0
            best = w if best is None else min(best, w)
        print(f"{integ} rtol 1e-10 {res}^2: wall {best:.2f} s  accepted {r.pendulum_steps}  rejected "
              f"{r.rejected_steps}  rhs {r.rhs_evaluations}  rhs/s {r.rhs_evaluations / best:.3g}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
