"""``dpwarp bench --suite megno``: the time MEGNO needs for the regular/chaotic classification
that the FTLE map gives at T = 10³.

On one map (the standard window θ ∈ [−3, 3]², at rest, rk4, float64, mirrored), the FTLE
map at ``t_ref`` classifies a start chaotic where λ1 > ``lambda_threshold``; the MEGNO map
at each T of ``t_megno`` classifies it chaotic where ⟨Y⟩(T) > ``megno_threshold`` (the kind's
default).  The suite reports, for each T, the agreement (the fraction of the pixels both
maps integrated to the end that are classified alike) and the run time, and the shortest T
whose agreement reaches ``agreement`` (95 %), with the ratio of the FTLE run's time to that
MEGNO run's.  The flip map of the same grid (t_max 100) is timed in the same run, so the
pendulum-steps/s of the three kinds stand side by side (the tangent kinds step 8
components where the flip map steps 4).

Each map's time excludes compiling (a warm-up run of one step first); runs under 5 s are the
median of three.  Why λ1 > 0.02 at T = 10³: a regular start's finite-time exponent decays like ln(T)/T
(‖δ‖ grows linearly along its torus): 0.003-0.007 per time unit at T = 10³ on the regular
starts of tests/test_megno.py; chaotic starts of the double pendulum have λ1 ≈ 0.1-1.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..kernels.status import MapStatus
from ..kinds.megno import DEFAULT_THRESHOLD
from ..maps import MapOptions, compute_map
from ..params import RunParams


@dataclasses.dataclass
class Row:
    """One MEGNO run: ``t_max`` (time units), ``elapsed_s`` (compile excluded), its
    pendulum-steps (integrated: the mirrored half is not) and their rate, ``agreement`` with
    the FTLE classification, ``chaotic_fraction`` (of the pixels compared)."""

    t_max: float
    elapsed_s: float
    pendulum_steps: int
    steps_per_s: float
    agreement: float
    chaotic_fraction: float


#: runs shorter than this (seconds) are repeated ``SHORT_REPEATS`` times and their median
#: taken: on a shared machine a short run's time is the noisiest
SHORT_S = 5.0
SHORT_REPEATS = 3


def _timed(kind: str, params: RunParams, device: str, options: MapOptions):
    """The map and the elapsed seconds of a run after a warm-up of the same kernels (a run
    of one step's length, so compiling is not timed); a run under :data:`SHORT_S` is the
    median of :data:`SHORT_REPEATS`."""
    compute_map(kind, params.replace(t_max=params.h), options, device, symmetry=True, progress=False)
    runs = [compute_map(kind, params, options, device, symmetry=True, progress=False)]
    if runs[0].elapsed_s < SHORT_S:
        runs += [compute_map(kind, params, options, device, symmetry=True, progress=False)
                 for _ in range(SHORT_REPEATS - 1)]
    return runs[-1], float(np.median([r.elapsed_s for r in runs]))


def measure(base: RunParams, device: str, t_ref: float, t_megno: tuple, lambda_threshold: float,
            megno_threshold: float = DEFAULT_THRESHOLD, agreement: float = 0.95, log=print,
            out_of_time=lambda: False) -> dict:
    """The suite's record for one device (see the module docstring)."""
    options = MapOptions(megno_threshold=megno_threshold)
    flip, t_flip = _timed("flip", base.replace(t_max=100.0), device, options)
    log(f"megno {device}: flip map {base.res}² t_max 100: {t_flip:.2f} s, {flip.pendulum_steps / t_flip:.3e} steps/s")
    ftle, t_ftle = _timed("ftle", base.replace(t_max=t_ref), device, options)
    log(f"megno {device}: ftle map t_max {t_ref:g}: {t_ftle:.2f} s, {ftle.pendulum_steps / t_ftle:.3e} steps/s")
    ftle_ok = ftle.status == int(MapStatus.DONE)
    ftle_chaotic = ftle.values > lambda_threshold
    rows: list[Row] = []
    for t in t_megno:
        if out_of_time():
            break
        m, el = _timed("megno", base.replace(t_max=t), device, options)
        both = ftle_ok & (m.status == int(MapStatus.DONE))
        chaotic = m.values > megno_threshold
        agree = float((chaotic == ftle_chaotic)[both].mean()) if both.any() else float("nan")
        rows.append(Row(t, el, int(m.pendulum_steps), m.pendulum_steps / el, agree,
                        float(chaotic[both].mean()) if both.any() else float("nan")))
        log(f"megno {device}: megno map t_max {t:g}: {el:.2f} s, {rows[-1].steps_per_s:.3e} steps/s, agreement "
            f"{agree:.3f}")
    enough = [r for r in rows if r.agreement >= agreement]
    best = min(enough, key=lambda r: r.t_max) if enough else None
    return {
        "res": base.res, "model": base.model, "integrator": base.integrator, "precision": base.precision, "dt": base.dt,
        "window_rad": [list(base.theta1_edges()), list(base.theta2_edges())], "mirrored": True,
        "lambda_threshold": lambda_threshold, "megno_threshold": megno_threshold, "agreement_needed": agreement,
        "flip": {"t_max": 100.0, "elapsed_s": t_flip, "pendulum_steps": int(flip.pendulum_steps),
                 "steps_per_s": flip.pendulum_steps / t_flip},
        "ftle": {"t_max": t_ref, "elapsed_s": t_ftle, "pendulum_steps": int(ftle.pendulum_steps),
                 "steps_per_s": ftle.pendulum_steps / t_ftle, "done_pixels": int(ftle_ok.sum()),
                 "chaotic_fraction": float(ftle_chaotic[ftle_ok].mean()) if ftle_ok.any() else None},
        "megno": [dataclasses.asdict(r) for r in rows],
        "shortest_t_megno": best.t_max if best else None,
        "time_ratio_ftle_over_megno": t_ftle / best.elapsed_s if best else None,
    }


def table(rec: dict) -> str:
    """The suite's lines of the printed table."""
    f, e = rec["flip"], rec["ftle"]
    lines = [f"megno {rec['device']} {rec['res']}² {rec['model']} {rec['integrator']} {rec['precision']}: flip map "
             f"t_max 100 {f['steps_per_s'] / 1e6:.1f} Msteps/s; ftle t_max {e['t_max']:g} {e['elapsed_s']:.2f} s "
             f"{e['steps_per_s'] / 1e6:.1f} Msteps/s, chaotic (lambda > {rec['lambda_threshold']:g}) "
             f"{e['chaotic_fraction']:.3f}"]
    for r in rec["megno"]:
        lines.append(f"megno   t_max {r['t_max']:7g} {r['elapsed_s']:8.2f} s {r['steps_per_s'] / 1e6:8.1f} Msteps/s "
                     f"agreement {r['agreement']:.3f} (<Y> > {rec['megno_threshold']:g}: {r['chaotic_fraction']:.3f})")
    if rec["shortest_t_megno"] is not None:
        lines.append(f"megno   shortest T with >= {rec['agreement_needed']:.0%} agreement: {rec['shortest_t_megno']:g}, "
                     f"{rec['time_ratio_ftle_over_megno']:.1f}x faster than the ftle map at T = {e['t_max']:g}")
    else:
        lines.append(f"megno   no T reached {rec['agreement_needed']:.0%} agreement")
    return "\n".join(lines)
