"""Tile jobs of every map kind for :func:`dpwarp.engine.run_map`: one driver job, one observer each.

A job follows :mod:`dpwarp.tile_job` (arrays on the device in ``__init__``, ``start()``,
``step(n) -> active`` (synchronises), ``steps_done``, ``result() -> TileResult``).
:class:`ObserverTile` runs the advance driver (:mod:`dpwarp.kernels.driver`) with one
observer; the map classes below only say which observer, with which parameters, and
how its per-pixel values become the map.  The trust map is two observer runs of the
judged map's own kernels (the run at ``dt`` and the reference at ``dt/2`` or in
float64), compared per pixel.

A map job's ``options`` are its kind's own (:mod:`dpwarp.kinds`): the fields it reads.

Map values are float64 (rows, cols), or (rows, cols, C) for a map of C values a pixel
(the Lyapunov spectrum: C = 2n), NaN wherever the status says the value is not defined; statuses are :class:`~dpwarp.kernels.status.Status` /
:class:`~dpwarp.kernels.status.MapStatus` codes.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import warp as wp

from .tile_job import TileResult
from .grid import Tile, tile_grid
from .kernels.driver import make_map_kernels
from .kernels.grid import start_plane
from .kernels.layout import active_flags, active_order
from .kernels.options import KernelOptions, device_kind
from .kernels.flip import FLIP, FlipParams
from .kernels.lyapunov import NORM_CANONICAL, NORM_OMEGA, LyapunovParams, spectrum_observer
from .kernels.models import MODELS, PendulumParams
from .kernels.sensitivity import FINAL, FTLE, HORIZON, TWIN_FTLE, TWIN_OUTWARD, TWIN_PLUS, SensitivityParams, energy_observer
from .kernels.status import MapStatus, Status
from .params import RunParams

SCALARS = {"float32": wp.float32, "float64": wp.float64}

#: CUDA threads per streaming multiprocessor that a refilling launch keeps busy (each takes
#: new pixels from the tile's counter as its pixels finish); ``DPWARP_REFILL_THREADS_PER_SM``
#: overrides it (``tools/gpu_driver.sh`` sweeps it).
REFILL_THREADS_PER_SM = int(os.environ.get("DPWARP_REFILL_THREADS_PER_SM", "1024"))

#: seconds a refilling CUDA launch aims at (the engine's launches otherwise grow to 0.25 s):
#: a warp runs as long as its busiest thread once no pixels are left to draw, so launches
#: are short next to the spread of the pixels' lifetimes (useful lanes 0.66 at 10000 steps a
#: launch, 0.96 at 156: ``tools/refill_model.py``).  ``DPWARP_REFILL_LAUNCH_S`` overrides it.
REFILL_LAUNCH_SECONDS = float(os.environ.get("DPWARP_REFILL_LAUNCH_S", "0.01"))


def device_model(params: RunParams):
    """The device model ``params`` runs: the hand-written two-link kernels of
    :data:`~dpwarp.kernels.models.MODELS`, or the equations generated from the system's
    Lagrangian (systems of more links, or ``params.generated``)."""
    if params.two_link and not params.generated:
        return MODELS[params.model]
    return params.system.generated


def pendulum_params(params: RunParams):
    """The device struct of ``params``' physical constants, in integration units: a
    :class:`~dpwarp.kernels.models.PendulumParams` for the hand-written kernels, else the
    generated model's ``Params``."""
    model = device_model(params)
    if model.Params is PendulumParams:
        p = PendulumParams()
        p.m1, p.m2, p.l1, p.l2, p.g = params.physical_constants()
        return p
    return model.params_struct(params.system_values())


def flip_energy_bound(params: RunParams) -> float:
    """Energy below which no start can flip (integration units); −inf when the skip is off.

    A relative margin of 1e-12 keeps the test conservative against rounding in E(0).
    """
    if not params.energy_skip:
        return float("-inf")
    if not params.two_link:
        values = params.system_values()
        e = params.system.flip_energy(values)
        if e is None:
            return float("-inf")
        return e - 1e-12 * sum(abs(c) for c in params.system.weights(params.system.n, values))
    e = MODELS[params.model].flip_energy(*params.physical_constants())
    _, _, _, d, ee = MODELS[params.model].host_coefficients(*params.physical_constants())
    return e - 1e-12 * (abs(d) + abs(ee))


def _resident_threads(device: str) -> int:
    d = wp.get_device(device)
    return max(1, d.sm_count) * REFILL_THREADS_PER_SM if d.is_cuda else 1


def is_adaptive(params: RunParams) -> bool:
    """Whether ``params``' solver takes adaptive steps (its ``adaptive``, :data:`~dpwarp.kernels.solvers.SOLVERS`)."""
    return params.solver.adaptive


def step_control(params: RunParams, rtol: float | None = None):
    """The kernels' :class:`~dpwarp.kernels.embedded.StepControl` of ``params`` (``rtol`` overrides).

    ``h_min`` is ``1e-12 · t_max``, ``h_max`` is ``t_max`` (time units): steps are set by the
    tolerances only.
    """
    return params.solver.control(params.rtol if rtol is None else rtol, params.atol, 1e-12 * params.t_max, params.t_max)


class ObserverTile:
    """One tile of one observer's run on one device.

    Arrays (rows, cols) in :attr:`state` (the driver's ``TileState``): ``z`` the system
    state, ``ov`` the observer's float64 values, ``status`` and ``steps`` int32 (accepted
    pendulum-steps).  ``precision`` and ``substeps`` (steps of ``h / substeps`` per step of
    the run, e.g. the trust map's dt/2 reference) default to the run's own; ``kernel`` are
    the :class:`~dpwarp.kernels.driver.KernelOptions` (``params.fast_math`` is added).

    With an adaptive integrator (an embedded pair) every pixel keeps its own clock in the
    state as well (``f``, ``t``, ``h``, ``err``, ``rejected``, ``rhs``: see
    :func:`~dpwarp.kernels.driver.tile_state`), ``rtol`` overrides ``params.rtol`` (the
    trust map's reference), ``substeps`` must be 1, and ``step(n)`` advances every
    unfinished pixel by whole accepted steps until its clock passes the end of the next
    ``n`` progress segments of ``t_max / n_steps`` time units (``--dt``: progress and launch
    granularity, never a step).  A pixel's steps never depend on where a launch ends, so
    the map is the same under any tiling, launch size or resume.
    """

    def __init__(self, params: RunParams, tile: Tile, device: str, observer, op, kernel: KernelOptions = KernelOptions(),
                 *, precision: str | None = None, substeps: int = 1, rtol: float | None = None):
        self.params = params
        self.tile = tile
        self.device = device
        self.observer = observer
        self.op = op
        self.scalar = SCALARS[precision or params.precision]
        self.adaptive = is_adaptive(params)
        if self.adaptive and substeps != 1:
            raise ValueError("adaptive steps take no substeps (their reference is a tighter rtol)")
        self.substeps = substeps
        self.h = params.h / substeps
        self.n_total = params.n_steps * substeps
        kernel = dataclasses.replace(kernel, fast_math=bool(kernel.fast_math or params.fast_math))
        self.kernels = make_map_kernels(device_model(params), params.solver, self.scalar, observer, device_kind(device),
                                        kernel)
        k = self.kernels
        self.shape = (tile.rows, tile.cols)
        ts = k.TileState()
        vec = wp.types.vector(k.dim, self.scalar)
        ts.z = wp.empty(self.shape, dtype=vec, device=device)
        ts.ov = wp.zeros(self.shape, dtype=wp.types.vector(k.nv, wp.float64), device=device)
        ts.status = wp.empty(self.shape, dtype=wp.int32, device=device)
        ts.steps = wp.empty(self.shape, dtype=wp.int32, device=device)
        ts.active = wp.zeros(1, dtype=wp.int32, device=device)
        ts.counter = wp.zeros(1, dtype=wp.int32, device=device)
        self.sa = k.StepArgs()
        self.sa.params = pendulum_params(params)
        if self.adaptive:
            ts.f = wp.empty(self.shape, dtype=vec, device=device)
            for name in ("t", "h", "err"):
                setattr(ts, name, wp.empty(self.shape, dtype=wp.float64, device=device))
            ts.rejected = wp.empty(self.shape, dtype=wp.int32, device=device)
            ts.rhs = wp.empty(self.shape, dtype=wp.int32, device=device)
            self.ctl = step_control(params, rtol)
            self.sa.ctl = self.ctl
            self.sa.t_end = float(params.t_max)
        else:
            self.sa.h = self.scalar(self.h)
            self.sa.n_total = self.n_total
        self.state = ts
        self.threads = k.threads(tile.rows, tile.cols, _resident_threads(device))
        self.launch_threads = self.threads  # threads of the last launch (see step)
        ts.work = wp.zeros(self.threads, dtype=wp.int64, device=device)
        ts.order = wp.empty(tile.pixels if k.listed else 1, dtype=wp.int32, device=device)
        if k.listed:
            self._flags = wp.empty(tile.pixels, dtype=wp.int32, device=device)
            self._rank = wp.empty(tile.pixels, dtype=wp.int32, device=device)
        #: the launch length this job asks the engine for (seconds; None: the engine's own)
        self.launch_seconds = REFILL_LAUNCH_SECONDS if k.listed and k.device_kind == "cuda" else None
        self._active = None
        self._step0 = 0

    @property
    def steps_done(self) -> int:
        return self._step0

    def start(self) -> None:
        self.fill_starts()
        if self.adaptive:
            wp.launch(self.kernels.clock_start, dim=self.shape,
                      inputs=[self.sa.params, self.ctl, float(self.params.t_max), self.state], device=self.device)
        self._active = None
        self._step0 = 0

    def fill_starts(self) -> None:
        """The initial states and observer values of every pixel (:meth:`start` then starts the
        adaptive clocks): the tile's pixels of ``params``' map; a job of other starts overrides it."""
        self.launch_start(self.params, self.tile, self.state)

    def launch_start(self, params: RunParams, tile: Tile, ts) -> None:
        """Fill ``ts`` (this job's ``TileState``, or one whose per-pixel arrays are a band of
        rows of it, shape (tile.rows, tile.cols)) with the starts of ``tile`` of ``params``'
        map: the pixels' angles and velocities, and the observer's initial values."""
        inputs = [tile_grid(params, tile), self.sa.params, self.op, ts]
        if params.system.n != 2:  # the map's plane through the angle space
            plane = start_plane(2 * params.system.n)()
            plane.base = wp.types.vector(2 * params.system.n, wp.float64)(*params.start_state())
            plane.axis1, plane.axis2 = (a - 1 for a in params.plane)
            inputs.append(plane)
        wp.launch(self.kernels.start, dim=(tile.rows, tile.cols), inputs=inputs, device=self.device)

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._step0))
        ts = self.state
        ts.active.zero_()
        # A refilling launch with many threads (CUDA) gets no more threads than the pixels left
        # active by the last launch: its threads draw those pixels in order from the list of the
        # active ones (ts.order, built below), so
        # the few long-running pixels of a map's last launches fill whole warps instead of
        # sitting one per warp in every warp (the flat loop over a compacted list of
        # tools/refill_model.py: useful lanes 0.94 against 0.85 on Wikipedia's t_max 10000
        # map, 25000 steps per launch).  No pixel's arithmetic depends on its thread.
        threads = self.threads
        if self.kernels.options.refill and self._active is not None:
            threads = max(1, min(threads, self._active))
        self.launch_threads = threads
        ts.counter.assign(np.array([threads * self.kernels.options.lanes], dtype=np.int32))
        if self.kernels.listed:  # the still-active pixels in the loop's order: threads draw no finished one
            npix = self.tile.pixels
            wp.launch(active_flags, dim=npix, inputs=[ts.status, int(self.kernels.patch), self._flags], device=self.device)
            wp.utils.array_scan(self._flags, self._rank, inclusive=True)
            wp.launch(active_order, dim=npix, inputs=[self._flags, self._rank, ts.order], device=self.device)
        if self.adaptive:
            seg = self._step0 + n
            t_max = float(self.params.t_max)
            self.sa.t_seg = t_max if seg >= self.n_total else t_max * seg / self.n_total
        else:
            self.sa.step0 = self._step0
            self.sa.n_steps = n
        wp.launch(self.kernels.advance, dim=threads, inputs=[self.sa, ts, self.op], device=self.device)
        self._step0 += n
        self._active = int(ts.active.numpy()[0])
        return self._active

    def arrays(self):
        """``(status, values (rows, cols, nv) float64, steps int64 total)`` on the host."""
        ts = self.state
        steps = int(ts.steps.numpy().astype(np.int64).sum())  # pendulum-steps (twins count two)
        return ts.status.numpy(), ts.ov.numpy().reshape(self.shape + (self.kernels.nv,)), steps

    def costs(self) -> tuple[int, int]:
        """``(rejected pendulum-steps, rhs evaluations)`` of an adaptive run (pendulum units:
        a twin's step or evaluation counts two); ``(0, 0)`` for fixed steps."""
        if not self.adaptive:
            return 0, 0
        ts = self.state
        rej = int(ts.rejected.numpy().astype(np.int64).sum()) * self.kernels.pendulums
        return rej, int(ts.rhs.numpy().astype(np.int64).sum())

    def states(self) -> np.ndarray:
        """The system states (rows, cols, D) as float64."""
        return self.state.z.numpy().reshape(self.shape + (self.kernels.dim,)).astype(np.float64)


def _flip_params(params: RunParams, skip: bool = True) -> FlipParams:
    op = FlipParams()
    op.e_flip = flip_energy_bound(params) if skip else float("-inf")
    return op


def _sensitivity_params(params: RunParams, options, Params=SensitivityParams):
    """The observer struct of a sensitivity map: ``options`` (the map kind's own) give
    ``renorm`` (steps), ``delta0``, ``tol`` (rad) and ``twin_offset`` where the kind has
    them; the observers of the kinds that lack one never read it (it takes 1 / 0.0).
    ``params`` holds the model's constants where the struct (``Params``) has room for them:
    the two-link models' in :class:`SensitivityParams`, a generated model's in its energy
    observer's own struct (the other observers never read them)."""
    op = Params()
    op.renorm = getattr(options, "renorm", 1)
    op.delta0 = getattr(options, "delta0", 0.0)
    op.tol = getattr(options, "tol", 0.0)
    op.twin_mode = TWIN_PLUS if getattr(options, "twin_offset", "outward") == "plus" else TWIN_OUTWARD
    if Params is not SensitivityParams or device_model(params).Params is PendulumParams:
        op.params = pendulum_params(params)
    return op


class _MapTile(ObserverTile):
    """An :class:`ObserverTile` whose value is component 0 of the observer's values where the
    status is ``valid``; subclasses set the observer and the parameters."""

    valid: int = int(MapStatus.DONE)

    def value(self, ov: np.ndarray) -> np.ndarray:
        return ov[..., 0]

    def result(self) -> TileResult:
        status, ov, steps = self.arrays()
        rejected, rhs = self.costs()
        return TileResult(np.where(status == self.valid, self.value(ov), np.nan), status, steps, rejected=rejected,
                          rhs_evaluations=rhs)


class FlipTile(_MapTile):
    """Flip-time map tile: values = flip time (time units) where ``FLIPPED``."""

    valid = int(Status.FLIPPED)

    def __init__(self, params: RunParams, tile: Tile, device: str, kernel: KernelOptions = KernelOptions()):
        super().__init__(params, tile, device, FLIP, _flip_params(params), kernel)


class FTLETile(_MapTile):
    """FTLE by the tangent equations: λ = ln-growth / t_max (1/time unit) where ``DONE``.

    ``run``: :class:`ObserverTile`'s ``precision``, ``substeps`` and ``rtol`` (the trust
    map's reference run of this map); T is ``n_total · h`` (= ``n_steps · dt`` bit for bit
    at any power-of-two ``substeps``)."""

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions(), **run):
        self.options = options
        super().__init__(params, tile, device, FTLE, _sensitivity_params(params, options), kernel, **run)

    def value(self, ov):
        if self.adaptive:
            return ov[..., 0] / self.params.t_max
        return ov[..., 0] / (self.n_total * self.h)


def transient_start(h: float, renorm: int, transient: float) -> int:
    """The step after which a spectrum with a ``transient`` (time units) sums its QRs: the QR
    step nearest it, ``renorm · round(transient / (renorm · h))`` (``h`` the step, time units).
    A run at ``h/2`` with ``2 renorm`` (the trust map's reference: the same QR times) starts
    at the same time, at twice the step."""
    return int(renorm) * int(round(float(transient) / (int(renorm) * float(h))))


class LyapunovTile(ObserverTile):
    """The Lyapunov spectrum: values (rows, cols, 2n) float64, λ_j = (sum of ln r_jj) / T
    (1/time unit, T = (n_total − start)·h, or t_max for adaptive steps) where ``DONE``, NaN
    elsewhere; the QR every ``options.renorm`` steps in the norm ``options.spectrum_norm``
    (``omega`` or ``canonical``), summed after step ``start`` = :func:`transient_start` of
    ``options.transient`` (0: from the first; :mod:`~dpwarp.kernels.lyapunov`); ``run`` as
    :class:`FTLETile`'s."""

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions(), **run):
        self.options = options
        op = LyapunovParams()
        op.renorm = options.renorm
        super().__init__(params, tile, device, spectrum_observer(device_model(params).dim), op, kernel, **run)
        transient = getattr(options, "transient", 0.0)
        if transient and self.adaptive:
            raise ValueError("a transient needs fixed steps")
        self.start_step = transient_start(self.h, options.renorm, transient) if transient else 0
        if self.start_step >= self.n_total:
            raise ValueError(f"the transient {transient:g} leaves no step to sum")
        op.start = self.start_step
        if getattr(options, "spectrum_norm", "omega") == "canonical":
            if not (params.two_link and not params.generated):
                raise ValueError("the canonical norm needs a two-link system's mass matrix")
            op.norm = NORM_CANONICAL
            op.a, op.b, op.c, _, _ = MODELS[params.model].host_coefficients(*params.physical_constants())
        else:
            op.norm = NORM_OMEGA

    def result(self) -> TileResult:
        status, ov, steps = self.arrays()
        rejected, rhs = self.costs()
        span = self.params.t_max if self.adaptive else (self.n_total - self.start_step) * self.h
        done = (status == int(MapStatus.DONE))[..., None]
        return TileResult(np.where(done, ov / span, np.nan), status, steps, rejected=rejected, rhs_evaluations=rhs)


class TwinFTLETile(FTLETile):
    """FTLE from a twin ``delta0`` away, pulled back every ``renorm`` steps (cross-check)."""

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions(), **run):
        self.options = options
        _MapTile.__init__(self, params, tile, device, TWIN_FTLE, _sensitivity_params(params, options), kernel, **run)


class HorizonTile(_MapTile):
    """Predictability horizon: the time (time units) the twin left ``tol``, where ``SEPARATED``."""

    valid = int(MapStatus.SEPARATED)

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions()):
        self.options = options
        super().__init__(params, tile, device, HORIZON, _sensitivity_params(params, options), kernel)


def energy_scale(params: RunParams, options) -> float:
    """Energy scale of the drift map (model energy unit) for ``options.energy_scale``:
    ``range`` = max V − min V = 2(d + e) in the integration's units; ``absolute`` = 1."""
    if options.energy_scale == "absolute":
        return params.mass_scale  # integration energy per given energy: 1 unless huge or tiny masses were replaced by their ratio
    if not params.two_link:  # V = −Σ c_k cos θ_k: its range is 2 Σ c_k
        weights = params.system.weights(params.system.n, params.system_values())
        if weights is None:
            raise ValueError(f"the energy range of {params.system.name} is not known: use --energy-scale absolute")
        return 2.0 * sum(weights)
    _, _, _, d, e = MODELS[params.model].host_coefficients(*params.physical_constants())
    return 2.0 * (d + e)


class EnergyTile(_MapTile):
    """Energy drift: max |E(t) − E(0)| (model energy unit) / :func:`energy_scale`, where ``DONE``."""

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions()):
        self.options = options
        observer = energy_observer(device_model(params))
        super().__init__(params, tile, device, observer, _sensitivity_params(params, options, observer.Params), kernel)

    def value(self, ov):
        return ov[..., 1] / energy_scale(self.params, self.options)


def _wrap_angle(x: np.ndarray) -> np.ndarray:
    """``x`` reduced to [−π, π] as the device's ``x − 2π·round(x / 2π)`` (round half away from zero)."""
    two_pi = 2.0 * 3.14159265358979323846
    q = x / two_pi
    t = np.trunc(q)
    r = np.where(np.abs(q - t) >= 0.5, t + np.sign(q), t)
    return x - two_pi * r


def torus_distance(a: np.ndarray, b: np.ndarray, n: int = 2) -> np.ndarray:
    """Distance of the angle parts (θ1..θn) of states (…, 2n) on the torus, each difference
    wrapped to [−π, π] (rad)."""
    if n == 2:  # (the two-link maps' arithmetic, term by term)
        d1 = _wrap_angle(a[..., 0] - b[..., 0])
        d2 = _wrap_angle(a[..., 1] - b[..., 1])
        return np.sqrt(d1 * d1 + d2 * d2)
    d = _wrap_angle(a[..., :n] - b[..., :n])
    return np.sqrt(np.sum(d * d, axis=-1))


_NEVER = np.int64(1) << 62


def _event_steps(status, steps, sub, finite_end):
    """A-step indices (0-based) of a run's flip and of its non-finite state (``_NEVER`` if none)."""
    g = (steps.astype(np.int64) - 1) // sub
    flip = np.where(status == Status.FLIPPED, g, _NEVER)
    bad = np.where(status == Status.NONFINITE, g, _NEVER)
    # a flip detected on a non-finite state leaves a non-finite state behind
    bad = np.where((status == Status.FLIPPED) & ~finite_end, g, bad)
    return flip, bad


def _first_step_after(t: np.ndarray, tol: float, ha: float, g0: np.ndarray) -> np.ndarray:
    """Smallest step g ≥ g0 with (g + 1)·ha > t + tol (float64, as the run's clock)."""
    thr = t + tol
    with np.errstate(invalid="ignore", over="ignore"):
        est = np.floor(np.where(np.isfinite(thr), thr / ha, 0.0)) - 2.0
    g = np.maximum(g0, np.clip(est, 0, float(_NEVER)).astype(np.int64))
    for _ in range(8):
        g = np.where((g + 1).astype(np.float64) * ha > thr, g, g + 1)
    return g


def trust_status(params: RunParams, tol: float, ha: float, sub: int, a, b) -> tuple[np.ndarray, np.ndarray]:
    """``(status, diff)`` of the flip-mode trust map from the two runs ``a``, ``b`` (each
    ``(status, flip time, steps, final state finite)``), exactly as if both were advanced in
    lock step, one step of A and ``sub`` of B at a time, and compared after each step.

    After step g (0-based, time (g+1)·ha): a non-finite state → ``NONFINITE``; both flipped
    → ``TRUSTED`` if |ta − tb| ≤ tol else ``UNTRUSTED``; one flipped and the other not yet
    although the time is past the flip + tol → ``UNTRUSTED_ONE_FLIP``; at t_max: neither
    flipped → ``TRUSTED_NO_FLIP``, else ``UNTRUSTED_ONE_FLIP``.  Starts A skips for low
    energy keep ``LOW_ENERGY``.
    """
    sa, ta, na, fina = a
    sb, tb, nb, finb = b
    fa, bad_a = _event_steps(sa, na, 1, fina)
    fb, bad_b = _event_steps(sb, nb, sub, finb)
    n_total = params.n_steps
    bad = np.minimum(bad_a, bad_b)
    both = np.where((fa < _NEVER) & (fb < _NEVER), np.maximum(fa, fb), _NEVER)
    one = np.full(sa.shape, _NEVER, dtype=np.int64)
    a_first = (fa < fb)
    b_first = (fb < fa)
    one = np.where(a_first, _first_step_after(ta, tol, ha, np.where(a_first, fa, 0)), one)
    one = np.where(b_first, _first_step_after(tb, tol, ha, np.where(b_first, fb, 0)), one)
    status = np.full(sa.shape, int(MapStatus.UNTRUSTED_ONE_FLIP), dtype=np.int32)
    flipped_any = (fa < n_total) | (fb < n_total)
    status = np.where(~flipped_any, int(MapStatus.TRUSTED_NO_FLIP), status)
    first = np.minimum(np.minimum(bad, both), one)
    in_run = first < n_total
    diff = np.abs(ta - tb)
    compared = np.where(diff <= tol, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
    # at the same step the non-finite test comes first, then both-flipped, then one-flip
    status = np.where(in_run & (one == first), int(MapStatus.UNTRUSTED_ONE_FLIP), status)
    status = np.where(in_run & (both == first), compared, status)
    status = np.where(in_run & (bad == first), int(Status.NONFINITE), status)
    status = np.where(sa == Status.LOW_ENERGY, int(Status.LOW_ENERGY), status).astype(np.int32)
    return status, diff


class PairTile:
    """Two runs of one tile advanced side by side, ``a`` (the judged run) and ``b`` (its
    reference), each an :class:`ObserverTile`: a step of ``n`` global steps is ``n`` of ``a``
    and ``n · sub`` of ``b`` (``sub`` = 2 for a dt/2 reference, else 1), so both reach each
    global step's time together.  ``steps_done`` and ``n_total`` are ``a``'s (the run's
    ``params.n_steps``).  Subclasses build ``a``, ``b`` and ``sub`` and compare them in
    ``result``."""

    a: ObserverTile
    b: ObserverTile
    sub: int = 1

    def _pair(self, a: ObserverTile, b: ObserverTile, sub: int) -> None:
        self.a, self.b, self.sub = a, b, sub
        self.n_total = a.n_total
        self.launch_seconds = a.launch_seconds

    @property
    def steps_done(self) -> int:
        return self.a.steps_done

    def start(self) -> None:
        self.a.start()
        self.b.start()

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self.a.steps_done))
        return self.a.step(n) + self.b.step(n * self.sub)


class TrustTile(PairTile):
    """Numerical trust: the judged map's own run (its dt and precision, its kernels) against
    a reference run (dt/2 in the same precision, or float64 at the same dt), per pixel.
    With an adaptive integrator the reference is the same pair at ``rtol/10`` (same atol),
    or float64 at the same tolerances.

    ``trust_on="flip"``: two flip-map runs, compared by :func:`trust_status` (fixed steps)
    or :func:`adaptive_trust_status`; the value is |ta − tb| (time units) where both
    flipped.  ``"state"``: two runs to t_max (the final-state observer); the value is the
    torus distance of the final angles (θ1..θn) (rad), ``TRUSTED`` if ≤ ``trust_tol``.  ``steps``
    counts both runs' pendulum-steps (and rejected steps, rhs evaluations: both runs').
    """

    def __init__(self, params, tile, device, options, kernel: KernelOptions = KernelOptions()):
        self.params, self.tile, self.device, self.options = params, tile, device, options
        adaptive = is_adaptive(params)
        rtol_b = None
        if options.trust_ref == "fp64":
            prec_b, sub = "float64", 1
        elif adaptive:
            prec_b, sub, rtol_b = params.precision, 1, params.rtol / 10
        else:
            prec_b, sub = params.precision, 2
        self.on_state = options.trust_on == "state"
        if self.on_state:
            obs, op = FINAL, _sensitivity_params(params, options)
        else:
            obs, op = FLIP, _flip_params(params)
        self._pair(ObserverTile(params, tile, device, obs, op, kernel),
                   ObserverTile(params, tile, device, obs, op, kernel, precision=prec_b, substeps=sub, rtol=rtol_b), sub)

    def result(self) -> TileResult:
        sa, ova, stepsa = self.a.arrays()
        sb, ovb, stepsb = self.b.arrays()
        za, zb = self.a.states(), self.b.states()
        steps = stepsa + stepsb
        cost = [x + y for x, y in zip(self.a.costs(), self.b.costs())]
        if self.on_state:
            d = torus_distance(za, zb, self.params.system.n)
            bad = (sa == Status.NONFINITE) | (sb == Status.NONFINITE)
            status = np.where(d <= self.options.trust_tol, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
            status = np.where(bad, int(Status.NONFINITE), status)
            limit = (sa == Status.STEP_LIMIT) | (sb == Status.STEP_LIMIT)
            status = np.where(limit, int(Status.STEP_LIMIT), status).astype(np.int32)
            compared = ~bad & ~limit
            return TileResult(np.where(compared, d, np.nan), status, steps, *cost)
        if self.a.adaptive:
            status, diff = adaptive_trust_status(self.options.trust_tol, sa, ova[..., 0], sb, ovb[..., 0])
        else:
            na = self.a.state.steps.numpy()
            nb = self.b.state.steps.numpy()
            ha = float(self.a.sa.h)
            status, diff = trust_status(self.params, self.options.trust_tol, ha, self.sub,
                                        (sa, ova[..., 0], na, np.isfinite(za).all(axis=-1)),
                                        (sb, ovb[..., 0], nb, np.isfinite(zb).all(axis=-1)))
        compared = (status == MapStatus.TRUSTED) | (status == MapStatus.UNTRUSTED)
        return TileResult(np.where(compared, diff, np.nan), status, steps, *cost)


def adaptive_trust_status(tol: float, sa, ta, sb, tb) -> tuple[np.ndarray, np.ndarray]:
    """``(status, diff)`` of the flip-mode trust map of two adaptive runs (statuses ``sa``,
    ``sb``, flip times ``ta``, ``tb``): both flipped within ``tol`` of each other →
    ``TRUSTED`` (diff = |ta − tb|), farther apart → ``UNTRUSTED``, neither by t_max →
    ``TRUSTED_NO_FLIP``, only one → ``UNTRUSTED_ONE_FLIP``; ``NONFINITE`` where either run's
    state became non-finite (such a run has no flip time to compare; as with fixed steps),
    ``STEP_LIMIT`` where either run hit the minimum step (over ``NONFINITE``, as in the state
    and value comparisons), ``LOW_ENERGY`` as in the flip map.  (The runs' steps have no
    common clock, so unlike :func:`trust_status` both are compared at their ends.)"""
    fa, fb = sa == Status.FLIPPED, sb == Status.FLIPPED
    diff = np.abs(ta - tb)
    st = np.full(sa.shape, int(MapStatus.UNTRUSTED_ONE_FLIP), dtype=np.int32)
    st[fa & fb] = np.where(diff[fa & fb] <= tol, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
    st[(sa == Status.NO_FLIP) & (sb == Status.NO_FLIP)] = int(MapStatus.TRUSTED_NO_FLIP)
    st[(sa == Status.NONFINITE) | (sb == Status.NONFINITE)] = int(Status.NONFINITE)
    st[(sa == Status.STEP_LIMIT) | (sb == Status.STEP_LIMIT)] = int(Status.STEP_LIMIT)
    st[sa == Status.LOW_ENERGY] = int(Status.LOW_ENERGY)
    return st, diff
