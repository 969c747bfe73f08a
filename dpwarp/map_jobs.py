"""Tile jobs of every map kind for :func:`dpwarp.engine.run_map`: one driver job, one observer each.

A job follows the engine's protocol (arrays on the device in ``__init__``, ``start()``,
``step(n) -> active`` (synchronises), ``steps_done``, ``result() -> TileResult``).
:class:`ObserverTile` runs the advance driver (:mod:`dpwarp.kernels.driver`) with one
observer; the map classes below only say which observer, with which parameters, and
how its per-pixel values become the map.  The trust map is two observer runs of the
judged map's own kernels (the run at ``dt`` and the reference at ``dt/2`` or in
float64), compared per pixel.

Map values are float64 (rows, cols), NaN wherever the status says the value is not
defined; statuses are :class:`~dpwarp.kernels.status.Status` /
:class:`~dpwarp.kernels.status.MapStatus` codes.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import warp as wp

from .engine import TileResult
from .grid import Tile, tile_grid
from .kernels.driver import KernelOptions, device_kind, make_map_kernels
from .kernels.flip import FLIP, FlipParams
from .kernels.integrators import INTEGRATORS
from .kernels.models import MODELS, PendulumParams
from .kernels.sensitivity import ENERGY, FINAL, FTLE, HORIZON, TWIN_FTLE, TWIN_OUTWARD, TWIN_PLUS, SensitivityParams
from .kernels.status import MapStatus, Status
from .map_options import MapOptions
from .params import RunParams

SCALARS = {"float32": wp.float32, "float64": wp.float64}

#: CUDA threads per streaming multiprocessor that a refilling launch keeps busy (each takes
#: new pixels from the tile's counter as its pixels finish); ``DPWARP_REFILL_THREADS_PER_SM``
#: overrides it (``scripts/gpu_driver.sh`` sweeps it).
REFILL_THREADS_PER_SM = int(os.environ.get("DPWARP_REFILL_THREADS_PER_SM", "1024"))


def pendulum_params(params: RunParams) -> PendulumParams:
    """The device struct of ``params``' physical constants, in integration units."""
    p = PendulumParams()
    p.m1, p.m2, p.l1, p.l2, p.g = params.physical_constants()
    return p


def flip_energy_bound(params: RunParams) -> float:
    """Energy below which no start can flip (integration units); −inf when the skip is off.

    A relative margin of 1e-12 keeps the test conservative against rounding in E(0).
    """
    if not params.energy_skip:
        return float("-inf")
    e = MODELS[params.model].flip_energy(*params.physical_constants())
    _, _, _, d, ee = MODELS[params.model].host_coefficients(*params.physical_constants())
    return e - 1e-12 * (abs(d) + abs(ee))


def _resident_threads(device: str) -> int:
    d = wp.get_device(device)
    return max(1, d.sm_count) * REFILL_THREADS_PER_SM if d.is_cuda else 1


class ObserverTile:
    """One tile of one observer's run on one device.

    Arrays (rows, cols) in :attr:`state` (the driver's ``TileState``): ``z`` the system
    state, ``ov`` the observer's float64 values, ``status`` and ``steps`` int32.
    ``precision`` and ``substeps`` (steps of ``h / substeps`` per step of the run, e.g. the
    trust map's dt/2 reference) default to the run's own; ``kernel`` are the
    :class:`~dpwarp.kernels.driver.KernelOptions` (``params.fast_math`` is added).
    """

    def __init__(self, params: RunParams, tile: Tile, device: str, observer, op, kernel: KernelOptions = KernelOptions(),
                 *, precision: str | None = None, substeps: int = 1):
        self.params = params
        self.tile = tile
        self.device = device
        self.observer = observer
        self.op = op
        self.scalar = SCALARS[precision or params.precision]
        self.substeps = substeps
        self.h = params.h / substeps
        self.n_total = params.n_steps * substeps
        kernel = dataclasses.replace(kernel, fast_math=bool(kernel.fast_math or params.fast_math))
        self.kernels = make_map_kernels(MODELS[params.model], INTEGRATORS[params.integrator], self.scalar, observer,
                                        device_kind(device), kernel)
        k = self.kernels
        self.shape = (tile.rows, tile.cols)
        ts = k.TileState()
        ts.z = wp.empty(self.shape, dtype=wp.types.vector(k.dim, self.scalar), device=device)
        ts.ov = wp.zeros(self.shape, dtype=wp.types.vector(k.nv, wp.float64), device=device)
        ts.status = wp.empty(self.shape, dtype=wp.int32, device=device)
        ts.steps = wp.empty(self.shape, dtype=wp.int32, device=device)
        ts.active = wp.zeros(1, dtype=wp.int32, device=device)
        ts.counter = wp.zeros(1, dtype=wp.int32, device=device)
        self.state = ts
        self.sa = k.StepArgs()
        self.sa.params = pendulum_params(params)
        self.sa.h = self.scalar(self.h)
        self.sa.n_total = self.n_total
        self.threads = k.threads(tile.rows, tile.cols, _resident_threads(device))
        ts.work = wp.zeros(self.threads, dtype=wp.int64, device=device)
        self._counter0 = np.array([self.threads * k.options.lanes], dtype=np.int32)
        self._step0 = 0

    @property
    def steps_done(self) -> int:
        return self._step0

    def start(self) -> None:
        wp.launch(self.kernels.start, dim=self.shape, inputs=[tile_grid(self.params, self.tile), self.sa.params,
                                                              self.op, self.state], device=self.device)
        self._step0 = 0

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self._step0))
        ts = self.state
        ts.active.zero_()
        ts.counter.assign(self._counter0)
        self.sa.step0 = self._step0
        self.sa.n_steps = n
        wp.launch(self.kernels.advance, dim=self.threads, inputs=[self.sa, ts, self.op], device=self.device)
        self._step0 += n
        return int(ts.active.numpy()[0])

    def arrays(self):
        """``(status, values (rows, cols, nv) float64, steps int64 total)`` on the host."""
        ts = self.state
        steps = int(ts.steps.numpy().astype(np.int64).sum())  # pendulum-steps (twins count two)
        return ts.status.numpy(), ts.ov.numpy().reshape(self.shape + (self.kernels.nv,)), steps

    def states(self) -> np.ndarray:
        """The system states (rows, cols, D) as float64."""
        return self.state.z.numpy().reshape(self.shape + (self.kernels.dim,)).astype(np.float64)


def _flip_params(params: RunParams, skip: bool = True) -> FlipParams:
    op = FlipParams()
    op.e_flip = flip_energy_bound(params) if skip else float("-inf")
    return op


def _sensitivity_params(params: RunParams, options: MapOptions) -> SensitivityParams:
    op = SensitivityParams()
    op.renorm = options.renorm
    op.delta0 = options.delta0
    op.tol = options.tol
    op.twin_mode = TWIN_OUTWARD if options.twin_offset == "outward" else TWIN_PLUS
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
        return TileResult(np.where(status == self.valid, self.value(ov), np.nan), status, steps)


class FlipTile(_MapTile):
    """Flip-time map tile: values = flip time (time units) where ``FLIPPED``."""

    valid = int(Status.FLIPPED)

    def __init__(self, params: RunParams, tile: Tile, device: str, kernel: KernelOptions = KernelOptions()):
        super().__init__(params, tile, device, FLIP, _flip_params(params), kernel)


class FTLETile(_MapTile):
    """FTLE by the tangent equations: λ = ln-growth / t_max (1/time unit) where ``DONE``."""

    def __init__(self, params, tile, device, options: MapOptions = MapOptions(), kernel: KernelOptions = KernelOptions()):
        self.options = options
        super().__init__(params, tile, device, FTLE, _sensitivity_params(params, options), kernel)

    def value(self, ov):
        return ov[..., 0] / (self.n_total * self.params.h)


class TwinFTLETile(FTLETile):
    """FTLE from a twin ``delta0`` away, pulled back every ``renorm`` steps (cross-check)."""

    def __init__(self, params, tile, device, options: MapOptions = MapOptions(), kernel: KernelOptions = KernelOptions()):
        self.options = options
        _MapTile.__init__(self, params, tile, device, TWIN_FTLE, _sensitivity_params(params, options), kernel)

class HorizonTile(_MapTile):
    """Predictability horizon: the time (time units) the twin left ``tol``, where ``SEPARATED``."""

    valid = int(MapStatus.SEPARATED)

    def __init__(self, params, tile, device, options: MapOptions = MapOptions(), kernel: KernelOptions = KernelOptions()):
        self.options = options
        super().__init__(params, tile, device, HORIZON, _sensitivity_params(params, options), kernel)


def energy_scale(params: RunParams, options: MapOptions) -> float:
    """Energy scale of the drift map (model energy unit): ``range`` = max V − min V = 2(d + e)
    in the integration's units; ``absolute`` = 1."""
    if options.energy_scale == "absolute":
        return 1.0
    _, _, _, d, e = MODELS[params.model].host_coefficients(*params.physical_constants())
    return 2.0 * (d + e)


class EnergyTile(_MapTile):
    """Energy drift: max |E(t) − E(0)| (model energy unit) / :func:`energy_scale`, where ``DONE``."""

    def __init__(self, params, tile, device, options: MapOptions = MapOptions(), kernel: KernelOptions = KernelOptions()):
        self.options = options
        super().__init__(params, tile, device, ENERGY, _sensitivity_params(params, options), kernel)

    def value(self, ov):
        return ov[..., 1] / energy_scale(self.params, self.options)


def _wrap_angle(x: np.ndarray) -> np.ndarray:
    """``x`` reduced to [−π, π] as the device's ``x − 2π·round(x / 2π)`` (round half away from zero)."""
    two_pi = 2.0 * 3.14159265358979323846
    q = x / two_pi
    t = np.trunc(q)
    r = np.where(np.abs(q - t) >= 0.5, t + np.sign(q), t)
    return x - two_pi * r


def torus_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of the (θ1, θ2) parts (…, 4) on the torus, each difference wrapped to [−π, π] (rad)."""
    d1 = _wrap_angle(a[..., 0] - b[..., 0])
    d2 = _wrap_angle(a[..., 1] - b[..., 1])
    return np.sqrt(d1 * d1 + d2 * d2)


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


class TrustTile:
    """Numerical trust: the judged map's own run (its dt and precision, its kernels) against
    a reference run (dt/2 in the same precision, or float64 at the same dt), per pixel.

    ``trust_on="flip"``: two flip-map runs, compared by :func:`trust_status`; the value is
    |ta − tb| (time units) where both flipped.  ``"state"``: two runs to t_max (the
    final-state observer); the value is the torus distance of the final (θ1, θ2) (rad),
    ``TRUSTED`` if ≤ ``trust_tol``.  ``steps`` counts both runs' pendulum-steps.
    """

    def __init__(self, params, tile, device, options: MapOptions = MapOptions(), kernel: KernelOptions = KernelOptions()):
        self.params, self.tile, self.device, self.options = params, tile, device, options
        if options.trust_ref == "fp64":
            prec_b, self.sub = "float64", 1
        else:
            prec_b, self.sub = params.precision, 2
        self.on_state = options.trust_on == "state"
        if self.on_state:
            obs, op = FINAL, _sensitivity_params(params, options)
        else:
            obs, op = FLIP, _flip_params(params)
        self.a = ObserverTile(params, tile, device, obs, op, kernel)
        self.b = ObserverTile(params, tile, device, obs, op, kernel, precision=prec_b, substeps=self.sub)
        self.n_total = params.n_steps

    @property
    def steps_done(self) -> int:
        return self.a.steps_done

    def start(self) -> None:
        self.a.start()
        self.b.start()

    def step(self, n: int) -> int:
        n = int(min(n, self.n_total - self.a.steps_done))
        return self.a.step(n) + self.b.step(n * self.sub)

    def result(self) -> TileResult:
        sa, ova, stepsa = self.a.arrays()
        sb, ovb, stepsb = self.b.arrays()
        za, zb = self.a.states(), self.b.states()
        steps = stepsa + stepsb
        if self.on_state:
            d = torus_distance(za, zb)
            bad = (sa == Status.NONFINITE) | (sb == Status.NONFINITE)
            status = np.where(d <= self.options.trust_tol, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
            status = np.where(bad, int(Status.NONFINITE), status).astype(np.int32)
            compared = ~bad
            return TileResult(np.where(compared, d, np.nan), status, steps)
        na = self.a.state.steps.numpy()
        nb = self.b.state.steps.numpy()
        ha = float(self.a.sa.h)
        status, diff = trust_status(self.params, self.options.trust_tol, ha, self.sub,
                                    (sa, ova[..., 0], na, np.isfinite(za).all(axis=-1)),
                                    (sb, ovb[..., 0], nb, np.isfinite(zb).all(axis=-1)))
        compared = (status == MapStatus.TRUSTED) | (status == MapStatus.UNTRUSTED)
        return TileResult(np.where(compared, diff, np.nan), status, steps)

