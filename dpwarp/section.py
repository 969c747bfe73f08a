"""Poincaré sections of the two-link pendulums on an energy shell (``dpwarp section``).

**Units.**  The section runs in the natural units of the first arm: masses in m₁, lengths in
l₁, time in τ = √(l₁/g).  The model's coefficients (:mod:`~dpwarp.kernels.models`) are then
those of (m₁, m₂, l₁, l₂, g) = (1, m₂/m₁, 1, l₂/l₁, 1); energies are in m₁ g l₁ (zero of V at
the pivot), canonical momenta in m₁ l₁² / τ = m₁ l₁² √(g/l₁), angles in radians.

**The section.**  With ``T = ½ ωᵀ M ω``, ``M = [[a, c cos Δ], [c cos Δ, b]]``,
``V = −d cos θ1 − e cos θ2`` and ``p = M ω``, the plane is θ1 = 0 (mod 2π) with ω1 > 0 and its
coordinates are (θ2, p2).  On it ``H = ½ pᵀ M⁻¹ p + V`` is quadratic in p1::

    b p1² − 2 c cos θ2 p2 p1 + a p2² − 2 det M (E − V) = 0,    det M = a b − c² cos² θ2

with ``ω1 = (b p1 − c cos θ2 p2) / det M = ± √(det M (2 b (E − V) − p2²)) / det M``: the root
with ω1 > 0 is ``p1 = (c cos θ2 p2 + √(det M (2 b (E − V) − p2²))) / b``, and a real root
exists where ``p2² ≤ 2 b (E − V(0, θ2)) = 2 b (E + d + e cos θ2)``: the allowed region.  Seeds are
drawn uniformly over it by rejection from the box θ2 ∈ [−π, π), |p2| ≤ √(2 b (E + d + e))
(NumPy's PCG64 from ``seed``: the same seeds on every machine).

**The indicator.**  Each orbit's class comes from the largest finite-time Lyapunov
exponent of the same start (the FTLE map's tangent observer,
:data:`~dpwarp.kernels.sensitivity.FTLE`, renormalised every ``renorm`` steps) over
``indicator_time``: λ ≥ ``threshold`` is chaotic.  On a KAM torus the tangent vector grows
linearly, so λ(T) ≈ ln(C T)/T → 0 (≈ 0.01–0.03 at T = 500); in the chaotic sea λ settles at
its positive value (≈ 0.1–1 √(g/l₁) at the energies where the sea exists).  The default threshold
0.05 lies in the gap of the two (docs/sections.md shows the measured distribution).

**The run.**  Two passes of the one advance driver over the same seeds: the indicator, then
the crossings (:data:`~dpwarp.kernels.section.SECTION`), each orbit's into its class's
histogram ``(2, res, res)`` on the device, until it has made ``crossings`` of them or
reached ``t_max``.  Orbits are run in batches (one tile job each); with ``keep`` each batch's
crossings come back to the host as ``(orbits, crossings, 4)`` float64 records
``(t, θ2, p2, E)`` (NaN after an orbit's last), for a caller to stream to disk, so memory is
bounded by the batch.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import threading
import time
from typing import Callable

import numpy as np
import warp as wp

from . import devices as devmod
from .engine import compile_notice, run_jobs, workers_per_device
from .grid import Tile
from .kernels.models import MODELS
from .kernels.section import SECTION, SECTION_VALUES, SectionParams
from .kernels.sensitivity import FTLE, SensitivityParams
from .map_jobs import ObserverTile, pendulum_params
from .params import ParamError, RunParams
from .progress import Progress

#: systems a section is built for (the two-link kernels: the momenta need their mass matrix)
SECTION_SYSTEMS = tuple(MODELS)
#: indicator classes, in the order of the histogram's planes
CLASSES = ("regular", "chaotic")
#: orbits per batch when the crossings are kept: the batch's records are 32 bytes a crossing
KEEP_BYTES = 1 << 28


def _error(option: str, message: str) -> ParamError:
    return ParamError(option, message)


def _whole(option: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise _error(option, f"must be a whole number from {lo} to {hi}, got {value!r}")
    return int(value)


def _real(option: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise _error(option, f"must be a finite number, got {value!r}")
    if positive and not float(value) > 0:
        raise _error(option, f"must be > 0, got {value!r}")
    return float(value)


def section_run_params(model: str = "point", m2: float = 1.0, l2: float = 1.0, *, t_max: float = 5000.0,
                       dt: float = 0.01, integrator: str = "rk4", precision: str = "float64",
                       rtol: float | None = None) -> RunParams:
    """The :class:`~dpwarp.params.RunParams` of a section's crossing run in the section's units
    (m₁ = l₁ = 1, ``m2`` = m₂/m₁, ``l2`` = l₂/l₁, time in √(l₁/g)); raises ParamError naming the
    option (``--system``, ``--m2``, ...)."""
    if model not in SECTION_SYSTEMS:
        raise _error("--system", f"a section is built for the two-link systems ({', '.join(SECTION_SYSTEMS)}), "
                     f"not {model!r}")
    return RunParams(model=model, m1=1.0, m2=m2, l1=1.0, l2=l2, t_max=t_max, dt=dt, integrator=integrator,
                     precision=precision, time_unit="natural", rtol=rtol, energy_skip=False)


def coefficients(params: RunParams) -> tuple[float, float, float, float, float]:
    """``(a, b, c, d, e)`` of ``params``' model in the section's units (Python float64)."""
    return MODELS[params.model].host_coefficients(*params.physical_constants())


def energy_of(state, k) -> np.ndarray:
    """Total energy ``T + V`` (m₁ g l₁) of states (..., 4) (θ1, θ2, ω1, ω2), coefficients ``k``."""
    a, b, c, d, e = k
    y = np.asarray(state, dtype=np.float64)
    th1, th2, w1, w2 = y[..., 0], y[..., 1], y[..., 2], y[..., 3]
    return 0.5 * a * w1 ** 2 + 0.5 * b * w2 ** 2 + c * w1 * w2 * np.cos(th1 - th2) - d * np.cos(th1) - e * np.cos(th2)


def momenta(state, k) -> tuple[np.ndarray, np.ndarray]:
    """``(p1, p2) = M ω`` (m₁ l₁²/τ) of states (..., 4)."""
    a, b, c, _, _ = k
    y = np.asarray(state, dtype=np.float64)
    cd = np.cos(y[..., 0] - y[..., 1])
    return a * y[..., 2] + c * cd * y[..., 3], c * cd * y[..., 2] + b * y[..., 3]


def least_energy(k) -> float:
    """The bottom of the well, ``V(0, 0) = −d − e`` (m₁ g l₁): no section below it."""
    return -k[3] - k[4]


def p2_bound(theta2, energy: float, k) -> np.ndarray:
    """``√(2 b (E + d + e cos θ2))`` (0 where negative): the allowed region is ``|p2| ≤`` it."""
    _, b, _, d, e = k
    return np.sqrt(np.maximum(0.0, 2.0 * b * (energy + d + e * np.cos(theta2))))


def p2_limit(energy: float, k) -> float:
    """The largest |p2| on the section: :func:`p2_bound` at θ2 = 0."""
    return float(p2_bound(0.0, energy, k))


def section_states(theta2, p2, energy: float, k) -> np.ndarray:
    """States (N, 4) on the section θ1 = 0 with ω1 ≥ 0 at energy ``energy`` from ``(θ2, p2)``
    (N,) each inside the allowed region (module docstring)."""
    a, b, c, d, e = k
    th2 = np.asarray(theta2, dtype=np.float64)
    p2 = np.asarray(p2, dtype=np.float64)
    cos2 = np.cos(th2)
    det = a * b - (c * cos2) ** 2
    room = np.maximum(0.0, det * (2.0 * b * (energy + d + e * cos2) - p2 ** 2))
    w1 = np.sqrt(room) / det
    p1 = (c * cos2 * p2 + np.sqrt(room)) / b
    w2 = (a * p2 - c * cos2 * p1) / det
    return np.stack([np.zeros_like(th2), th2, w1, w2], axis=-1)


def seeds(n: int, energy: float, k, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points ``(θ2, p2)`` drawn uniformly over the allowed region (rejection from its
    bounding box; PCG64 from ``seed``)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    pmax = p2_limit(energy, k)
    out_t, out_p, got = [], [], 0
    while got < n:
        m = max(1024, int(1.3 * (n - got)) + 16)
        t = rng.uniform(-math.pi, math.pi, m)
        p = rng.uniform(-pmax, pmax, m)
        keep = np.abs(p) < p2_bound(t, energy, k)
        out_t.append(t[keep])
        out_p.append(p[keep])
        got += int(keep.sum())
    return np.concatenate(out_t)[:n], np.concatenate(out_p)[:n]


@dataclasses.dataclass(frozen=True)
class SectionSpec:
    """A Poincaré section run (frozen, validated; ParamError names the option).

    ``params``: the crossing run's physics and integration (:func:`section_run_params`;
    ``t_max`` the longest an orbit is followed, time units); ``energy`` (m₁ g l₁, above
    :func:`least_energy`); ``orbits`` seeds; ``crossings`` per orbit; ``res`` the histogram's
    pixels a side; ``indicator_time`` the FTLE's T (time units), ``renorm`` its steps between
    renormalisations, ``threshold`` the λ (1/time unit) from which an orbit is chaotic;
    ``seed`` the seeds' generator."""

    params: RunParams
    energy: float
    orbits: int = 2000
    crossings: int = 200
    res: int = 256
    indicator_time: float = 500.0
    renorm: int = 10
    threshold: float = 0.05
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.params, RunParams) or self.params.model not in SECTION_SYSTEMS:
            raise _error("--system", "a section needs the RunParams of a two-link system (section_run_params)")
        e = _real("--energy", self.energy)
        e_min = least_energy(coefficients(self.params))
        if not e > e_min:
            raise _error("--energy", f"{e:g} m1 g l1 is not above the bottom of the well ({e_min:g}): no orbit has it")
        object.__setattr__(self, "energy", e)
        object.__setattr__(self, "orbits", _whole("--orbits", self.orbits, 1, 1 << 27))
        object.__setattr__(self, "crossings", _whole("--crossings-per-orbit", self.crossings, 1, 1 << 24))
        object.__setattr__(self, "res", _whole("--res", self.res, 8, 8192))
        object.__setattr__(self, "indicator_time", _real("--indicator-time", self.indicator_time, True))
        object.__setattr__(self, "renorm", _whole("--renorm", self.renorm, 1, 1 << 20))
        object.__setattr__(self, "threshold", _real("--threshold", self.threshold, True))
        object.__setattr__(self, "seed", _whole("--seed", self.seed, 0, 2**63 - 1))

    @property
    def k(self) -> tuple[float, ...]:
        return coefficients(self.params)

    @property
    def p2_range(self) -> tuple[float, float]:
        p = p2_limit(self.energy, self.k)
        return (-p, p)

    def indicator_params(self) -> RunParams:
        """The indicator pass's RunParams: the crossing run's with ``t_max = indicator_time``."""
        return self.params.replace(t_max=self.indicator_time)

    def to_dict(self) -> dict:
        return {"energy": self.energy, "orbits": self.orbits, "crossings_per_orbit": self.crossings, "res": self.res,
                "indicator_time": self.indicator_time, "renorm": self.renorm, "threshold": self.threshold,
                "seed": self.seed}


@dataclasses.dataclass
class SectionResult:
    """What a section run made: ``hist`` int64 (2, res, res) crossings per class and pixel
    (row i: p2 decreasing top to bottom; column j: θ2 increasing), ``ftle`` float64 (N,) each
    orbit's λ (1/time unit; NaN: the tangent run failed), ``chaotic`` bool (N,), ``made``
    int32 (N,) crossings each orbit made, ``theta2``/``p2`` (N,) the seeds, ``steps`` the
    pendulum-steps of both passes, ``elapsed_s`` the wall time of the run (both passes),
    ``devices``."""

    spec: SectionSpec
    hist: np.ndarray
    ftle: np.ndarray
    chaotic: np.ndarray
    made: np.ndarray
    theta2: np.ndarray
    p2: np.ndarray
    steps: int
    indicator_steps: int
    elapsed_s: float
    devices: list

    @property
    def total_crossings(self) -> int:
        return int(self.made.astype(np.int64).sum())

    def summary(self) -> dict:
        """The JSON fields of the run (counts, rates, the indicator's split)."""
        s = self.spec
        n_ch = int(self.chaotic.sum())
        finite = np.isfinite(self.ftle)
        rate = self.total_crossings / self.elapsed_s if self.elapsed_s > 0 else None
        return {
            **s.to_dict(),
            "crossings": self.total_crossings,
            "crossings_in_window": int(self.hist.sum()),
            "orbits_complete": int((self.made >= s.crossings).sum()),
            "orbits_regular": int(self.chaotic.size - n_ch),
            "orbits_chaotic": n_ch,
            "orbits_indicator_failed": int((~finite).sum()),
            "ftle_quantiles": ([float(q) for q in np.quantile(self.ftle[finite], [0.0, 0.1, 0.5, 0.9, 1.0])]
                               if finite.any() else None),
            "elapsed_s": self.elapsed_s,
            "crossings_per_s": rate,
            "pendulum_steps": self.steps,
            "indicator_pendulum_steps": self.indicator_steps,
            "pendulum_steps_per_s": (self.steps + self.indicator_steps) / self.elapsed_s if self.elapsed_s > 0 else None,
        }


class _SeededTile(ObserverTile):
    """An :class:`ObserverTile` of one row of orbits whose start states are given (N, D)."""

    def __init__(self, params, states: np.ndarray, ov0: np.ndarray, device: str, observer, op):
        n = states.shape[0]
        super().__init__(params, Tile(0, 0, 0, 1, n), device, observer, op)
        self._z0 = states
        self._ov0 = ov0

    def fill_starts(self) -> None:
        ts = self.state
        ts.z.assign(self._z0.astype(np.float32 if self.scalar is wp.float32 else np.float64).reshape(self.shape + (-1,)))
        ts.ov.assign(self._ov0.reshape(self.shape + (-1,)))
        ts.status.zero_()  # ACTIVE
        ts.steps.zero_()

    def result(self):
        """``(status, values, steps)`` of :meth:`ObserverTile.arrays` (the engine's ``run_tile`` asks for it)."""
        return self.arrays()


def _indicator_job(spec: SectionSpec, states: np.ndarray, device: str) -> _SeededTile:
    op = SensitivityParams()
    op.renorm = spec.renorm
    op.delta0 = 0.0
    op.tol = 0.0
    op.twin_mode = 0
    op.params = pendulum_params(spec.params)
    z = np.concatenate([states, np.tile([1.0, 0.0, 0.0, 0.0], (states.shape[0], 1))], axis=1)
    return _SeededTile(spec.indicator_params(), z, np.zeros((states.shape[0], 1)), device, FTLE, op)


def _section_job(spec: SectionSpec, states: np.ndarray, chaotic: np.ndarray, device: str, keep: bool) -> _SeededTile:
    n = states.shape[0]
    op = SectionParams()
    op.k = wp.types.vector(5, wp.float64)(*spec.k)
    op.n_cross = spec.crossings
    op.th2_lo, op.th2_hi = -math.pi, math.pi
    op.p2_lo, op.p2_hi = spec.p2_range
    op.res = spec.res
    op.hist = wp.zeros((len(CLASSES), spec.res, spec.res), dtype=wp.int32, device=device)
    op.keep = int(keep)
    op.out = wp.full((n, spec.crossings) if keep else (1, 1), value=wp.vec4d(np.nan, np.nan, np.nan, np.nan),
                     dtype=wp.vec4d, device=device)
    ov = np.zeros((n, SECTION_VALUES))
    ov[:, 0] = chaotic
    ov[:, 1] = np.arange(n)
    return _SeededTile(spec.params, states, ov, device, SECTION, op)


def _batches(n: int, size: int) -> list[slice]:
    return [slice(i, min(n, i + size)) for i in range(0, n, size)]


def _run_jobs(make_job: Callable, batches: list[slice], devs: list[str], on_done: Callable, bar: Progress,
              launch_seconds: float = 0.25) -> None:
    """Run one job per batch on ``devs`` (worker threads per device as the engine's), calling
    ``on_done(batch, job)`` in the worker thread when a job has finished."""
    lock = threading.Lock()

    def done(b, job, r, dev):
        with lock:
            on_done(b, job)
        bar.tile_done(int(job.state.steps.numpy().astype(np.int64).sum()))

    run_jobs(batches, devs, make_job, done, launch_seconds=launch_seconds, on_launch=bar.update, name="dpwarp-section")


def default_batch(n: int, device: str, crossings: int, keep: bool) -> int:
    """Orbits per job: on the CPU about four jobs per core (every core busy to the end), on
    CUDA up to 2²⁰ a job; with ``keep`` at most :data:`KEEP_BYTES` of records a batch."""
    if device.startswith("cuda"):
        size = min(n, 1 << 20)
    else:
        size = max(1, math.ceil(n / (4 * workers_per_device(device))))
    if keep:
        size = min(size, max(1, KEEP_BYTES // (32 * crossings)))
    return size


def run_section(spec: SectionSpec, device: str = "auto", *, progress: bool = False, batch: int | None = None,
                on_crossings: Callable[[int, np.ndarray], None] | None = None,
                log: Callable[[str], None] | None = None, starts=None) -> SectionResult:
    """Run ``spec``: seeds, the indicator pass, the crossing pass (module docstring).

    ``on_crossings(first, records)``: called (in order of ``first``, from one thread at a time)
    with each batch's records float64 (orbits, crossings, 4) ``(t, θ2, p2, E)`` from orbit
    ``first`` on (NaN after an orbit's last crossing); None: the crossings are only counted
    into the histograms.  ``batch``: orbits per job (default :func:`default_batch`).
    ``starts``: ``(θ2, p2)``, two float64 arrays of ``spec.orbits`` points inside the allowed
    region, instead of the seeds (ParamError naming ``starts`` otherwise)."""
    devmod.init()
    devs = devmod.resolve(device)
    k = spec.k
    if starts is None:
        th2, p2 = seeds(spec.orbits, spec.energy, k, spec.seed)
    else:
        th2, p2 = (np.asarray(x, dtype=np.float64).reshape(-1) for x in starts)
        if th2.shape != (spec.orbits,) or p2.shape != (spec.orbits,):
            raise ParamError("starts", f"expected two arrays of {spec.orbits} values (theta2, p2), got shapes "
                             f"{th2.shape} and {p2.shape}")
        if not (np.all(np.isfinite(th2)) and np.all(np.abs(p2) <= p2_bound(th2, spec.energy, k))):
            raise ParamError("starts", f"every start must be finite and inside the allowed region |p2| <= "
                             f"sqrt(2 b (E + d + e cos theta2)) at E = {spec.energy:g}")
    states = section_states(th2, p2, spec.energy, k)
    keep = on_crossings is not None
    size = batch or default_batch(spec.orbits, devs[0], spec.crossings, keep)
    batches = _batches(spec.orbits, size)
    say = log or (lambda m: None)
    n = spec.orbits
    ftle = np.full(n, np.nan)
    made = np.zeros(n, dtype=np.int32)
    hist = np.zeros((len(CLASSES), spec.res, spec.res), dtype=np.int64)
    counted = {"indicator": 0, "section": 0}

    with compile_notice(say):
        for d in devs:
            with wp.ScopedDevice(d):
                for job in (_indicator_job(spec, states[:1], d), _section_job(spec, states[:1], np.zeros(1), d, keep)):
                    job.start()
                    job.step(1)

    t0 = time.perf_counter()
    ind = spec.indicator_params()
    bar = Progress(len(batches) * ind.n_steps, "indicator", enabled=progress, tiles=len(batches))

    def indicator_done(b: slice, job) -> None:
        status, ov, steps = job.arrays()
        lam = ov[0, :, 0] / (ind.t_max if job.adaptive else job.n_total * ind.h)
        ftle[b] = np.where(status[0] == 5, lam, np.nan)  # MapStatus.DONE
        counted["indicator"] += steps

    _run_jobs(lambda b, d: _indicator_job(spec, states[b], d), batches, devs, indicator_done, bar)
    bar.close()
    chaotic = ~(ftle < spec.threshold)  # a failed tangent run (NaN) is not called regular
    pending: dict[int, np.ndarray] = {}
    next_first = [0]

    def section_done(b: slice, job) -> None:
        status, ov, steps = job.arrays()
        made[b] = ov[0, :, 2].astype(np.int32)
        hist[...] += job.op.hist.numpy()
        counted["section"] += steps
        if keep:
            pending[b.start] = job.op.out.numpy().reshape(b.stop - b.start, spec.crossings, 4)
            while next_first[0] in pending:  # hand the batches over in order
                rec = pending.pop(next_first[0])
                on_crossings(next_first[0], rec)
                next_first[0] += rec.shape[0]

    bar = Progress(len(batches) * spec.params.n_steps, "crossings", enabled=progress, tiles=len(batches))
    _run_jobs(lambda b, d: _section_job(spec, states[b], chaotic[b], d, keep), batches, devs, section_done, bar)
    bar.close()
    elapsed = time.perf_counter() - t0
    return SectionResult(spec, hist, ftle, chaotic, made, th2, p2, counted["section"], counted["indicator"], elapsed,
                         devs)


# --- pictures ---------------------------------------------------------------------------------

#: BGR colours of the classes (regular: blue, chaotic: orange) and of the allowed region's edge
CLASS_COLORS = ((180, 90, 20), (20, 120, 235))
EDGE_COLOR = (150, 150, 150)


def section_image(hist: np.ndarray) -> np.ndarray:
    """BGR uint8 (res, res, 3) of the per-class histograms (2, res, res): white where no orbit
    crossed, else the classes' colours mixed by their counts, darker with the log of the
    pixel's count (scaled to the 99th percentile of the non-empty pixels)."""
    h = hist.astype(np.float64)
    total = h.sum(axis=0)
    img = np.full(total.shape + (3,), 255.0)
    hit = total > 0
    if hit.any():
        top = max(1.0, float(np.quantile(total[hit], 0.99)))
        a = np.clip(0.35 + 0.65 * np.log1p(total) / np.log1p(top), 0.0, 1.0)
        frac = np.divide(h[1], total, out=np.zeros_like(total), where=hit)
        col = (1.0 - frac)[..., None] * np.array(CLASS_COLORS[0]) + frac[..., None] * np.array(CLASS_COLORS[1])
        img = np.where(hit[..., None], (1.0 - a[..., None]) * 255.0 + a[..., None] * col, img)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def section_title(spec: SectionSpec) -> str:
    from . import typeset

    name = {"point": "double pendulum (point masses)", "rod": "double pendulum (rods)"}[spec.params.model]
    return f"Poincaré section θ₁ = 0, ω₁ > 0: {name}, E = {typeset.number(spec.energy)} m₁gl₁"


def section_subtitle(spec: SectionSpec, result: SectionResult | None = None) -> str:
    from . import typeset

    n = typeset.number
    p = spec.params
    parts = [f"m₂/m₁ = {n(p.m2)}, l₂/l₁ = {n(p.l2)}",
             f"{n(spec.orbits)} orbits × ≤ {n(spec.crossings)} crossings, tₘₐₓ = {n(p.t_max)} √(l₁/g)",
             (f"rtol = {n(p.rtol)}" if p.solver.adaptive else f"Δt = {n(p.h)}") + f", {p.integrator}, {p.precision}",
             f"chaotic: λ ≥ {n(spec.threshold)} √(g/l₁) over T = {n(spec.indicator_time)}"]
    if result is not None:
        parts.append(f"{int(result.chaotic.sum())} chaotic / {result.chaotic.size} orbits")
    return "  |  ".join(parts)


def section_figure(result: SectionResult, display: int = 512) -> np.ndarray:
    """The labelled figure (BGR uint8): the density image with θ₂ [rad] and p₂ [m₁l₁²√(g/l₁)]
    axes, the allowed region's edge, the classes' legend, title and settings."""
    import cv2

    from . import figure, typeset

    spec = result.spec
    shown = figure.scale_map(section_image(result.hist), figure.display_size(spec.res, display))
    size = shown.shape[0]
    lo, hi = spec.p2_range
    th = -math.pi + (np.arange(size) + 0.5) * (2 * math.pi / size)
    edge = p2_bound(th, spec.energy, spec.k)
    inside = np.flatnonzero(edge > 0)  # where θ2 is reachable at all (the whole circle above E = e − d)
    if inside.size:
        cols = np.arange(inside[0], inside[-1] + 1)  # (the reachable θ2 are one interval around 0)
        for sign in (1.0, -1.0):
            rows = (hi - sign * edge[cols]) / (hi - lo) * size
            pts = np.stack([cols, np.clip(rows, 0, size - 1)], axis=1).round().astype(np.int32)
            cv2.polylines(shown, [pts.reshape(-1, 1, 2)], False, EDGE_COLOR, 1, cv2.LINE_AA)
    n = typeset.number
    entries = [(CLASS_COLORS[0], f"regular: λ < {n(spec.threshold)}"), (CLASS_COLORS[1], "chaotic"),
               (EDGE_COLOR, "edge of the allowed region")]
    side = figure.legend(entries, size, "orbits")
    return figure.map_figure(shown, section_title(spec), section_subtitle(spec, result), (-math.pi, math.pi),
                             (lo, hi), side, size, ("θ₂ [rad]", "p₂ [m₁l₁²√(g/l₁)]"))
