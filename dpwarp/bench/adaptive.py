"""Cost of a reference-grade flip map: fixed-step RK4 against the adaptive pairs at equal accuracy
(any solver may take part: a constant-step one searches its step, an adaptive one its rtol).

For one window (point model by default, t_max 30) the benchmark

1. computes a reference with dop853 at rtol = atol = 1e-12 and a check at 1e-13 (float64);
   *trusted* pixels are those where both agree on flipping and, if they flip, on the time to
   within ``target / 100``;
2. for each method, searches the coarsest setting that brings the largest flip-time error on
   trusted pixels under ``target`` (and the same flip / no-flip verdict there): a constant
   step (error ∝ dt^order, RK4's dt⁴) or an adaptive solver's rtol (error ∝ rtol, atol =
   rtol / 100), each next guess
   extrapolated from the last measured error, then three geometric bisections between the
   last setting that missed and the first that reached it (the cheapest one that reaches it
   is reported);
3. reports for the run that reaches it: wall time, pendulum-steps, rejected steps and
   right-hand-side evaluations (the fair unit between fixed and adaptive steps).

All runs go through :func:`dpwarp.flipmap.compute_flip_map` (the map's own kernels) on one
device in one process, so the numbers compare like with like.  ``dpwarp bench --suite
adaptive`` runs it (:meth:`dpwarp.bench.runner.Bench.adaptive_rows`).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..flipmap import compute_flip_map
from ..kernels.solvers import SOLVERS
from ..kernels.status import Status
from ..params import RunParams


@dataclasses.dataclass
class Row:
    method: str
    setting: str
    max_error: float
    mismatches: int
    wall_s: float
    pendulum_steps: int
    rejected_steps: int
    rhs_evaluations: int
    reached: bool


def _run(params: RunParams, device: str):
    r = compute_flip_map(params, device)
    if not params.solver.adaptive:
        rhs = r.pendulum_steps * params.solver.rhs_evaluations
    else:
        rhs = r.rhs_evaluations
    return r, rhs


def _error(r, ref_t, ref_s, trusted):
    flipped = r.status == Status.FLIPPED
    ref_f = ref_s == Status.FLIPPED
    mism = int((trusted & (flipped != ref_f)).sum())
    both = trusted & flipped & ref_f
    err = float(np.abs(r.values - ref_t)[both].max()) if both.any() else 0.0
    return err, mism


def measure(base: RunParams, device: str, target: float, methods, log=print, max_tries: int = 6):
    t0 = time.perf_counter()
    ref, _ = _run(base.replace(integrator="dop853", rtol=1e-12, atol=1e-12, precision="float64"), device)
    chk, _ = _run(base.replace(integrator="dop853", rtol=1e-13, atol=1e-13, precision="float64"), device)
    same = ref.status == chk.status
    flipped = ref.status == Status.FLIPPED
    close = np.where(flipped, np.abs(np.nan_to_num(ref.values) - np.nan_to_num(chk.values)) <= target / 100, True)
    trusted = same & close & (ref.status != Status.LOW_ENERGY)
    log(f"reference: {int(trusted.sum())} of {base.res ** 2} pixels trusted "
        f"({int((trusted & flipped).sum())} flip), {time.perf_counter() - t0:.1f} s")
    rows = []
    for method in methods:
        fixed = not SOLVERS[method].adaptive
        if fixed:
            setting, order = 0.01, float(SOLVERS[method].order)
        else:
            setting, order = 1e-8, 1.0

        def attempt(setting):
            if fixed:
                p = base.replace(integrator=method, dt=setting)
                label = f"dt={p.h:.3g}"
            else:
                p = base.replace(integrator=method, rtol=setting, atol=setting / 100)
                label = f"rtol={setting:.3g}"
            r, rhs = _run(p, device)
            err, mism = _error(r, ref.values, ref.status, trusted)
            ok = err <= target and mism == 0
            log(f"  {method:8s} {label:14s} max error {err:.2e}, {mism} verdicts differ, {r.elapsed_s:.2f} s, "
                f"{rhs:.3e} rhs")
            return Row(method, label, err, mism, r.elapsed_s, r.pendulum_steps, r.rejected_steps, rhs, ok)

        best, miss, hit = None, None, None
        for _ in range(max_tries):
            row = attempt(setting)
            if row.reached:
                best, hit = row, setting
                break
            best, miss = row, setting
            # next guess from the measured error (aim at a third of the target)
            ratio = max(row.max_error, target) / (target / 3)
            # (at most 100× at a time: a loose run may miss a crossing entirely, a huge error)
            setting *= max(0.01, min(0.5, ratio ** (-1.0 / order))) if row.max_error > 0 else 0.5
            if not fixed and setting < 1e-13:
                break
        if hit is not None and miss is not None:
            for _ in range(3):
                mid = math.sqrt(hit * miss)
                row = attempt(mid)
                if row.reached:
                    hit = mid
                    if row.rhs_evaluations <= best.rhs_evaluations:
                        best = row
                else:
                    miss = mid
        rows.append(best)
    return rows, int(trusted.sum())


def table(rows: list[Row]) -> str:
    rk4 = next((r for r in rows if r.method == "rk4" and r.reached), None)
    lines = ["| method | setting | max flip-time error | wall s | pendulum-steps | rejected | rhs evaluations | "
             "rhs vs rk4 | wall vs rk4 |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rel = f"{rk4.rhs_evaluations / r.rhs_evaluations:.1f}×" if rk4 and r.rhs_evaluations else "-"
        relw = f"{rk4.wall_s / r.wall_s:.1f}×" if rk4 and r.wall_s else "-"
        flag = "" if r.reached else " (target not reached)"
        lines.append(f"| {r.method} | {r.setting}{flag} | {r.max_error:.2e} | {r.wall_s:.2f} | {r.pendulum_steps:.3e} | "
                     f"{r.rejected_steps:.3e} | {r.rhs_evaluations:.3e} | {rel} | {relw} |")
    return "\n".join(lines)
