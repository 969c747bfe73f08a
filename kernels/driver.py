"""The one advance driver of every map: a solver advances each pixel, an observer watches it.

A map kernel is built from four values (:func:`make_map_kernels`):

* a **model** (:mod:`~dpwarp.kernels.models`): the right-hand side, from five coefficients
  computed once per thread;
* a **solver** (:data:`~dpwarp.kernels.solvers.SOLVERS`, at constant step or adaptive, as its
  controller says): it owns its step, seen here as :class:`SolverHooks` for
  the system the pixel carries (:mod:`~dpwarp.kernels.pixel_state`: ``plain`` state,
  ``tangent`` state + tangent vector, or ``twin`` state + twin);
* an **observer** (:class:`~dpwarp.kernels.observer.Observer`, whose hooks are
  :class:`~dpwarp.kernels.observer.ObserverHooks`: the flip map in :mod:`~dpwarp.kernels.flip`,
  the sensitivity maps in :mod:`~dpwarp.kernels.sensitivity`): which system the pixel
  carries, its per-pixel values and what it does at each accepted step;
* :class:`~dpwarp.kernels.options.KernelOptions` and the **device kind** (``"cpu"`` or
  ``"cuda"``, a compile-time switch: each module holds only its own device's code).

The pixel orders and the refill list are in :mod:`~dpwarp.kernels.layout`; the
fixed-length kernel (no observer, no exit) in :mod:`~dpwarp.kernels.fixed`.

Per pixel the tile keeps (kernel arguments bundled in the ``TileState`` struct):
``z`` the system state, vector(D, scalar), D = 4 or 8; ``ov`` the observer's values,
vector(NV, float64); ``status`` int32 (:mod:`~dpwarp.kernels.status`); ``steps`` int32
accepted steps of this pixel.  The observer's own parameters are one ``@wp.struct`` (its
``Params``), the step's are :class:`StepArgs`-like (model constants, ``h``, ``step0``,
``n_steps``, ``n_total``).

What the driver does for every pixel, one launch (``advance``)::

    load z, ov                                # status must be ACTIVE
    repeat up to n = min(n_steps, n_total - step0) times (adaptive: while t < t_seg):
        z1 = solver step of z                 # adaptive: an attempt; a rejection retries
        ov, code = observe(op, ov, z, z1, kv)      # cheap, branch-free: an event?
        if code != ACTIVE:                    # event inside the step: flip, separation, NaN
            ov = resolve(op, ov, z, z1, F, index, t0, h, code)    # e.g. the Hermite root
            stop with status code
        z = z1
        if index + 1 is a multiple of period(op) or the last step:
            ov, z, code = checkpoint(op, ov, z, index + 1, last)   # FTLE renormalisation
        if the last step: ov, status = finish(op, ov, z)
    store z, ov, status, steps

``index`` is the pixel's clock: the global index of the accepted step (0-based at its
start).  The fixed-step solver's clock is the global step index, so times are bitwise
``(step0 + k − 1 + s) · h`` (:func:`~dpwarp.kernels.observer.fixed_step_time`) however the run is cut into
launches, and periodic work is keyed to it (adaptive: each pixel's accepted steps).

**Adaptive solvers** (those whose ``adaptive`` is true): each pixel also keeps its
FSAL slope and clock (``TileState`` fields ``f``, ``t``, ``h``, ``err``, ``rejected``,
``rhs``), loaded and stored beside ``z``; one attempt per loop pass, observers see accepted
steps only (``index`` = accepted steps, ``last`` = the step that reached t_max), events
are located on the pair's dense output at ``t0 + s·h`` (:class:`~dpwarp.kernels.observer.StepClock`), and a launch
advances a pixel while its ``t`` is below ``t_seg``, so its step sequence never depends on
where a launch ends.  In the CPU lanes accepting is a select per lane (a rejected lane
keeps its state), so lanes with different step sizes stay in lock step.

**Layouts.**  CUDA (and the CPU with ``lanes=1``): one pixel per thread, in 8×4 warp
patches (``layout="patch"``) or Warp's row order.  CPU, ``lanes`` > 1: one thread
integrates ``lanes`` pixels in lock step, held component by component in (D, lanes)
matrices so that clang packs the lanes into SIMD registers; the vectorised inner loop
(:func:`_lanes` ``inner``) has no call and no branch around the lanes, and leaves as
soon as one lane has something to do (an event, a checkpoint, its last step or the
launch's budget), which the scalar outer loop handles.

**Refill.**  With ``refill`` (default) a lane or thread whose pixel finished takes the
next unfinished pixel of the tile from an atomic counter (``TileState.counter``), so no
lane idles while work remains.  A pixel's arithmetic does not depend on its lane or on
when it is taken, so maps are bitwise the same with and without refill.  On CUDA the
host launches fewer threads than pixels (about as many as the GPU keeps resident); on
the CPU one thread per tile takes every pixel.

Kernel options change no bit of a pixel's arithmetic except the last bits of sin/cos
(``trig``) and of ``fast_math``.
"""

import dataclasses
import functools
from typing import Any

import warp as wp

from .embedded import StepControl, dense_eval_for, propose_step
from .grid import TileGrid, initial_state, plane_state_of, start_plane
from .layout import block_pixel, loop_pixel
from .models import Model, PendulumParams
from .observer import FIXED_CLOCK, Observer, StepClock, adaptive_step_time
from .options import KernelOptions, module_options
from .status import ACTIVE, NONFINITE, STEP_LIMIT
from .pixel_state import CONTROLLED, system_dims, system_rhs, system_step

def _struct(name: str, fields: dict):
    cls = type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": name})
    return wp.struct(cls)


@functools.lru_cache(maxsize=None)
def step_args(scalar, adaptive: bool = False, params_struct=PendulumParams, tag: str = ""):
    """``StepArgs`` struct.  Fixed steps: ``params`` (the model's ``Params``, ``tag`` its name
    where it is not :class:`~dpwarp.kernels.models.PendulumParams`), ``h`` (scalar, time
    units), ``step0`` (int64, global step of the launch's start), ``n_steps`` (int32 budget),
    ``n_total`` (int64).  Adaptive: ``params``, ``ctl`` (StepControl), ``t_seg`` (float64 time:
    the launch's budget, attempts while ``t < t_seg``), ``t_end`` (float64, t_max)."""
    if adaptive:
        return _struct(f"AdaptiveStepArgs_{scalar.__name__}{tag}", {
            "params": params_struct, "ctl": StepControl, "t_seg": wp.float64, "t_end": wp.float64,
        })
    return _struct(f"StepArgs_{scalar.__name__}{tag}", {
        "params": params_struct, "h": scalar, "step0": wp.int64, "n_steps": wp.int32, "n_total": wp.int64,
    })


@functools.lru_cache(maxsize=None)
def tile_state(scalar, dim: int, nv: int, adaptive: bool = False):
    """``TileState`` struct of a tile's arrays (rows, cols): ``z`` vector(dim, scalar), ``ov``
    vector(nv, float64), ``status`` and ``steps`` int32 (accepted pendulum-steps); ``active``
    and ``counter`` int32 (1,); ``work`` int64 (threads,): the lane-steps each thread computed
    in the last launch (a CPU lane group: lock-step iterations × lanes; a CUDA thread: its
    attempts); ``order`` int32 (rows·cols,): the refilling one-pixel loop's list of the
    pixels to take, as indices in the loop's pixel order, −1 after the last
    (:data:`~dpwarp.kernels.layout.active_flags`, a scan, :data:`~dpwarp.kernels.layout.active_order`;
    unused elsewhere, may then be empty).

    Adaptive steps add each pixel's clock: ``f`` vector(dim, scalar) the FSAL slope ``rhs(z)``;
    ``t``, ``h`` float64 time reached and next trial step (time units); ``err`` float64 the PI
    memory (last accepted squared error norm, ≥ 1e-8); ``rejected`` int32 rejected attempts;
    ``rhs`` int32 rhs evaluations (pendulum units: a twin's evaluation counts two)."""
    fields = {
        "z": wp.array2d(dtype=wp.types.vector(dim, scalar)),
        "ov": wp.array2d(dtype=wp.types.vector(nv, wp.float64)),
        "status": wp.array2d(dtype=wp.int32),
        "steps": wp.array2d(dtype=wp.int32),
        "active": wp.array(dtype=wp.int32),
        "counter": wp.array(dtype=wp.int32),
        "work": wp.array(dtype=wp.int64),
        "order": wp.array(dtype=wp.int32),
    }
    if adaptive:
        fields.update(f=wp.array2d(dtype=wp.types.vector(dim, scalar)), rejected=wp.array2d(dtype=wp.int32),
                      rhs=wp.array2d(dtype=wp.int32), **{k: wp.array2d(dtype=wp.float64) for k in ("t", "h", "err")})
    return _struct(f"TileState_{scalar.__name__}_{dim}_{nv}{'_adaptive' if adaptive else ''}", fields)


@dataclasses.dataclass(frozen=True)
class SolverHooks:
    """A solver's device functions for one system, as the driver's loops call them.

    Fixed steps: ``step(z, h, kv) -> z1``.  An adaptive pair: ``attempt(z, f, h, kv, rtol,
    atol) -> (z1, f1, err)`` (``f`` the FSAL slope, ``err`` the squared error norm),
    ``dense(z, f, h, kv) -> F`` its dense output of the step (``dense_rows`` rows), ``rhs(z,
    kv)`` the system's right-hand side, and what an attempt and an event's dense output cost
    in rhs evaluations (pendulum units)."""

    step: Any = None
    attempt: Any = None
    dense: Any = None
    rhs: Any = None
    dense_rows: int = 1
    attempt_rhs: int = 0
    event_rhs: int = 0

    @classmethod
    def of(cls, solver, system: str, trig: str, model=None) -> "SolverHooks":
        """The hooks of ``solver`` (a :class:`~dpwarp.kernels.solvers.Solver`: its builders,
        constant-step or adaptive as it says) stepping ``system`` of ``model`` (None: a two-link
        model) with ``trig``'s sin/cos."""
        if isinstance(model, Model):
            model = None  # the two-link form: the same functions for both hand-written models
        if not solver.adaptive:
            return cls(step=system_step(system, solver, trig, model))
        dim, pend = _dims(system, model)
        rhs = system_rhs(system, trig, model)
        width = 4 if model is None else model.dim
        return cls(attempt=solver.build_attempt(rhs, dim, CONTROLLED[system], width),
                   dense=solver.build_dense(rhs, dim),
                   rhs=rhs, dense_rows=solver.dense_rows,
                   attempt_rhs=solver.rhs_evaluations * pend, event_rhs=solver.event_evaluations * pend)


@dataclasses.dataclass(frozen=True)
class MapKernels:
    """A map's kernels and structs; see :func:`make_map_kernels`."""

    start: Any
    advance: Any
    StepArgs: Any
    TileState: Any
    options: KernelOptions
    device_kind: str
    dim: int
    nv: int
    pendulums: int
    clock_start: Any = None

    @property
    def adaptive(self) -> bool:
        return self.clock_start is not None

    @property
    def one_pixel(self) -> bool:
        """True where a thread steps one pixel at a time (CUDA, or one CPU lane)."""
        return _one_pixel(self.options, self.device_kind)

    @property
    def listed(self) -> bool:
        """True where ``advance`` takes its pixels from the list ``ts.order`` (refill on the
        one-pixel loop): build it with :data:`~dpwarp.kernels.layout.active_flags` (``patch`` =
        :attr:`patch`), an inclusive scan and :data:`~dpwarp.kernels.layout.active_order` before
        each launch."""
        return self.options.refill and self.one_pixel

    @property
    def patch(self) -> bool:
        """True where the one-pixel loop runs its pixels in :func:`~dpwarp.kernels.layout.patch_index` order."""
        return _patch(self.options, self.device_kind)

    def threads(self, rows: int, cols: int, resident: int) -> int:
        """Threads of one ``advance`` launch for a tile; ``resident``: threads the device keeps
        running at once (CUDA; refill takes effect only when a tile has more pixels)."""
        npix = rows * cols
        lanes = self.options.lanes
        if not self.options.refill:
            return (npix + lanes - 1) // lanes
        if self.device_kind == "cpu":
            return 1
        return max(1, min(npix, resident))


def _one_pixel(opt: KernelOptions, kind: str) -> bool:
    return opt.lanes == 1 or kind == "cuda"


def _patch(opt: KernelOptions, kind: str) -> bool:
    return opt.layout == "patch" and kind == "cuda"


def make_map_kernels(model, integrator, scalar, observer: Observer, device_kind: str = "cpu",
                     options: KernelOptions = KernelOptions()) -> MapKernels:
    """The ``start`` and ``advance`` kernels of ``observer``'s map (cached).

    ``integrator``: a solver of :data:`~dpwarp.kernels.solvers.SOLVERS` (constant-step or adaptive).
    ``start(grid: TileGrid, params: PendulumParams, op: observer.Params, ts: TileState)``,
    dim (rows, cols): every pixel's initial ``z``, ``ov`` and status; ``steps`` = 0.  An
    adaptive pair's kernels have ``clock_start(params, ctl: StepControl, t_end: float64,
    ts)`` too, launched after ``start`` (or on states written by the caller): the clock of
    every ACTIVE pixel from its ``z``: ``f = rhs(z)``, ``t = 0``, the initial trial step
    (Hairer's rule, at most ``ctl.h_max``; the smaller of a twin's two), ``err = 1e-8``,
    ``rejected = 0``, ``rhs`` = 2 per pendulum.

    ``advance(sa: StepArgs, ts: TileState, op)``, dim ``MapKernels.threads(...)``: fixed steps:
    every active pixel advances by up to ``sa.n_steps`` steps from global step ``sa.step0``;
    adaptive: every active pixel whose ``t`` is below ``sa.t_seg`` takes attempts until it
    is not.  ``ts.active[0]`` (zeroed by the host) counts the pixels still active at the
    end; ``ts.counter[0]`` must hold ``threads × lanes`` (the first pixel left for refill),
    and where :attr:`MapKernels.listed`, ``ts.order`` the list of the pixels left active.
    """
    opt = options.resolved(integrator, scalar, device_kind, system_dims(observer.system, model)[0])
    return _make_map_kernels(model, integrator, scalar, observer, device_kind, opt)


def _dims(system: str, model) -> tuple[int, int]:
    """:func:`~dpwarp.kernels.pixel_state.system_dims` (None: a two-link model)."""
    if model is None:
        from .models import POINT

        model = POINT
    return system_dims(system, model)


def _step_args(scalar, adaptive, model):
    if model.Params is PendulumParams:
        return step_args(scalar, adaptive)
    return step_args(scalar, adaptive, model.Params, "_" + model.name)


def _clock(integrator) -> StepClock:
    if integrator.adaptive:
        return StepClock(adaptive_step_time, dense_eval_for(integrator))
    return FIXED_CLOCK


@functools.lru_cache(maxsize=None)
def _start_kernel(model, scalar, observer, trig, adaptive):
    dim, _ = system_dims(observer.system, model)
    TS = tile_state(scalar, dim, observer.nv, adaptive)
    start = observer.build(model, scalar, trig, FIXED_CLOCK).start  # (start does not use the clock)
    Params = model.Params
    if model.dim == 4:

        @wp.kernel(enable_backward=False, module="unique")
        def map_start(grid: TileGrid, params: Params, op: observer.Params, ts: TS):
            r, c = wp.tid()
            z, o, st = start(op, params, initial_state(grid, r, c, wp.float64(0.0)))
            ts.z[r, c] = z
            ts.ov[r, c] = o
            ts.status[r, c] = st
            ts.steps[r, c] = 0

        return map_start

    Plane = start_plane(model.dim)
    plane_state = plane_state_of(model.dim)

    @wp.kernel(enable_backward=False, module="unique")
    def map_start_plane(grid: TileGrid, params: Params, op: observer.Params, ts: TS, plane: Plane):
        r, c = wp.tid()
        z, o, st = start(op, params, plane_state(plane, grid, r, c))
        ts.z[r, c] = z
        ts.ov[r, c] = o
        ts.status[r, c] = st
        ts.steps[r, c] = 0

    return map_start_plane


@functools.lru_cache(maxsize=None)
def _clock_kernel(model, integrator, scalar, system, nv, trig):
    dim, pend = system_dims(system, model)
    TS = tile_state(scalar, dim, nv, True)
    two_link = model.dim == 4
    rhs = system_rhs(system, trig, None if isinstance(model, Model) else model)
    initial_step = integrator.build_initial_step(model.coefficient_rhs(trig), model.dim)
    coefficient_vector = model.coefficient_vector
    vec = wp.types.vector(dim, scalar)
    sd = model.dim  # one pendulum's state: 2n
    svec = wp.types.vector(sd, scalar)
    Params = model.Params

    @wp.kernel(enable_backward=False, module="unique")
    def clock_start(params: Params, ctl: StepControl, t_end: wp.float64, ts: TS):
        r, c = wp.tid()
        z = ts.z[r, c]
        ts.t[r, c] = wp.float64(0.0)
        ts.err[r, c] = wp.float64(1e-8)
        ts.rejected[r, c] = 0
        f = vec()
        h0 = ctl.h_max
        n = int(0)
        if ts.status[r, c] == ACTIVE:  # f(z0) and the initial-step probe: one rhs each per pendulum
            kv = coefficient_vector(params, scalar(0.0))
            f = rhs(z, kv)
            rtol = scalar(ctl.rtol)
            atol = scalar(ctl.atol)
            if wp.static(two_link):
                for g in range(wp.static(pend)):  # (a twin's two pendulums: the shorter step)
                    y = wp.vector(z[4 * g], z[4 * g + 1], z[4 * g + 2], z[4 * g + 3])
                    fy = wp.vector(f[4 * g], f[4 * g + 1], f[4 * g + 2], f[4 * g + 3])
                    h0 = wp.min(wp.float64(initial_step(y, fy, kv, rtol, atol, scalar(t_end))), h0)
            elif wp.static(dim == sd):  # a plain state of 2n components
                h0 = wp.min(wp.float64(initial_step(z, f, kv, rtol, atol, scalar(t_end))), h0)
            else:  # each pendulum's own 2n components (a tangent's or a twin's state): the shorter step
                for g in range(wp.static(pend)):
                    y = svec()
                    fy = svec()
                    for i in range(wp.static(sd)):
                        y[i] = z[wp.static(sd) * g + i]
                        fy[i] = f[wp.static(sd) * g + i]
                    h0 = wp.min(wp.float64(initial_step(y, fy, kv, rtol, atol, scalar(t_end))), h0)
            n = 2 * wp.static(pend)
        ts.f[r, c] = f
        ts.h[r, c] = h0
        ts.rhs[r, c] = n

    return clock_start


@functools.lru_cache(maxsize=None)
def _make_map_kernels(model, integrator, scalar, observer, kind, opt):
    dim, pend = system_dims(observer.system, model)
    nv = observer.nv
    adaptive = integrator.adaptive
    SA = _step_args(scalar, adaptive, model)
    TS = tile_state(scalar, dim, nv, adaptive)
    funcs = observer.build(model, scalar, opt.trig, _clock(integrator))
    solver = SolverHooks.of(integrator, observer.system, opt.trig, model)
    coefficient_vector = model.coefficient_vector
    # a checkpoint may move z (the FTLE renormalisation): its FSAL slope is then recomputed
    renormed = adaptive and observer.system != "plain"
    if _one_pixel(opt, kind):
        run = _pixels(solver, funcs, scalar, dim, nv, pend, _patch(opt, kind), opt.refill, adaptive, renormed)
    else:
        run = _lanes(solver, funcs, scalar, dim, nv, pend, opt.lanes, opt.lane_rows, opt.refill, adaptive, renormed)

    @wp.kernel(enable_backward=False, module="unique", module_options=module_options(opt, scalar),
               cuda_max_registers=opt.cuda_registers or None)
    def map_advance(sa: SA, ts: TS, op: observer.Params):
        tid = wp.tid()
        kv = coefficient_vector(sa.params, scalar(0.0))
        n = wp.int32(0)
        if wp.static(not adaptive):
            n = wp.int32(wp.min(wp.int64(sa.n_steps), sa.n_total - sa.step0))
        still, work = run(tid, sa, ts, op, kv, n)
        ts.work[tid] = work
        if still > 0:
            wp.atomic_add(ts.active, 0, still)

    clock = _clock_kernel(model, integrator, scalar, observer.system, nv, opt.trig) if adaptive else None
    return MapKernels(_start_kernel(model, scalar, observer, opt.trig, adaptive), map_advance, SA, TS, opt, kind, dim,
                      nv, pend, clock)


def _taker(where, adaptive, listed=False):
    """``take(ts, first, refill_now, t_seg) -> (i, passed)``: the first ACTIVE pixel (adaptive:
    ``t < t_seg``) from index ``first`` on (``where(i, rows, cols)`` its pixel), then from the
    counter if ``refill_now``; −1 for none.  ``passed``: ACTIVE pixels skipped at ``t_seg``.
    ``listed``: the indices run over the list ``ts.order`` of the pixels left active (up to
    its −1), so that no thread draws a finished pixel from the counter only to pass it."""

    @wp.func
    def take(ts: Any, first: int, refill_now: int, t_seg: wp.float64):
        rows = ts.status.shape[0]
        cols = ts.status.shape[1]
        j = first
        passed = int(0)
        while j >= 0 and j < rows * cols:
            i = j
            if wp.static(listed):
                i = ts.order[j]
                if i < 0:
                    return -1, passed
            r, c = where(i, rows, cols)
            if ts.status[r, c] == ACTIVE:
                if wp.static(adaptive):
                    if ts.t[r, c] < t_seg:
                        return i, passed
                    passed += 1
                else:
                    return i, passed
            if refill_now == 0:
                return -1, passed
            j = wp.atomic_add(ts.counter, 0, 1)
        return -1, passed

    return take


def _loader(vec, scalar, pend, adaptive):
    """``load(ts, sa, r, c, per)``: pixel ``(r, c)``'s ``z``, ``ov``, clock (``f, t, h, err,
    rejected, rhs``; fixed: ``sa.h``), accepted steps and phase in the checkpoint period."""

    @wp.func
    def load(ts: Any, sa: Any, r: int, c: int, per: int):
        fz = vec()
        t = wp.float64(0.0)
        h = scalar(0.0)
        ep = scalar(0.0)
        rej = int(0)
        nrhs = int(0)
        index0 = wp.int64(0)
        if wp.static(adaptive):
            fz = ts.f[r, c]
            t = ts.t[r, c]
            h = scalar(ts.h[r, c])
            ep = scalar(ts.err[r, c])
            rej = ts.rejected[r, c]
            nrhs = ts.rhs[r, c]
            index0 = wp.int64(ts.steps[r, c] // wp.static(pend))
        else:
            h = sa.h
            index0 = sa.step0
        ph = int(0)
        if per > 0:
            ph = wp.int32(index0 % wp.int64(per))
        return ts.z[r, c], ts.ov[r, c], fz, t, h, ep, rej, nrhs, index0, ph

    return load


def _storer(pend, adaptive):
    """``store(ts, r, c, z, o, k, st, fz, t, h, ep, rej, nrhs)``: pixel ``(r, c)`` back after ``k``
    accepted steps of this launch, with status ``st``; adaptive: its clock too (``fz`` the FSAL
    slope, ``t``, ``h``, ``ep`` the PI memory, ``rej`` rejected attempts, ``nrhs`` rhs
    evaluations so far; all unused with fixed steps).  The twin of :func:`_loader`."""

    @wp.func
    def store(ts: Any, r: int, c: int, z: Any, o: Any, k: wp.int32, st: int, fz: Any, t: wp.float64, h: Any, ep: Any,
              rej: int, nrhs: int):
        ts.z[r, c] = z
        ts.ov[r, c] = o
        ts.steps[r, c] = ts.steps[r, c] + k * wp.static(pend)
        ts.status[r, c] = st
        if wp.static(adaptive):
            ts.f[r, c] = fz
            ts.t[r, c] = t
            ts.h[r, c] = wp.float64(h)
            ts.err[r, c] = wp.float64(ep)
            ts.rejected[r, c] = rej
            ts.rhs[r, c] = nrhs

    return store


def _pixels(solver, f, scalar, dim, nv, pend, patch, refill, adaptive, renormed):
    """One pixel per thread (CUDA; the CPU with ``lanes=1``), taking more pixels with ``refill``.

    One flat loop of steps: each pass steps the thread's current pixel (one attempt of an
    adaptive pair), and a pixel that finishes (or spends the launch's budget) is stored and
    replaced by the next one in the same pass.  A loop over pixels around a loop over steps
    would make a CUDA warp wait at the inner loop's end for its slowest lane before any
    lane took a new pixel: refill then gained little (measured on an H100, rod model, t_max
    10000: 0.34 of the fixed-length rate); here only the store and load diverge, the steps
    of all lanes stay together (adaptive lanes also diverge on accept / reject).
    """
    observe, resolve, period, checkpoint, finish = f.observe, f.resolve, f.period, f.checkpoint, f.finish
    step = solver.step
    attempt, dense, sys_rhs = solver.attempt, solver.dense, solver.rhs
    attempt_rhs, event_rhs = solver.attempt_rhs, solver.event_rhs
    vec = wp.types.vector(dim, scalar)
    fmat = wp.types.matrix((solver.dense_rows, dim), scalar)

    @wp.func
    def where(i: int, rows: int, cols: int):
        return loop_pixel(i, rows, cols, wp.static(1 if patch else 0))

    take = _taker(where, adaptive, refill)
    load = _loader(vec, scalar, pend, adaptive)
    store = _storer(pend, adaptive)

    @wp.func
    def run(tid: int, sa: Any, ts: Any, op: Any, kv: Any, n: wp.int32):
        rows = ts.status.shape[0]
        cols = ts.status.shape[1]
        still = int(0)
        work = wp.int64(0)
        t_seg = wp.float64(0.0)
        if wp.static(adaptive):
            t_seg = sa.t_seg
        i, still = take(ts, tid, wp.static(1 if refill else 0), t_seg)
        if i < 0:
            return still, work
        per = period(op)
        rtol = scalar(0.0)
        atol = scalar(0.0)
        if wp.static(adaptive):
            rtol = scalar(sa.ctl.rtol)
            atol = scalar(sa.ctl.atol)
        r, c = where(i, rows, cols)
        z, o, fz, t, h, ep, rej, nrhs, index0, ph = load(ts, sa, r, c, per)
        rjf = bool(False)
        k = wp.int32(0)
        attempts = wp.int32(0)
        while i >= 0:
            st = ACTIVE
            done = bool(False)
            ok = bool(True)
            last = bool(False)
            ht = h
            z1 = z
            f1 = fz
            hn = h
            en = ep
            if wp.static(adaptive):
                last = wp.float64(h) >= sa.t_end - t
                if last:
                    ht = scalar(sa.t_end - t)
                z1, f1, err = attempt(z, fz, ht, kv, rtol, atol)
                ok, hn, en = propose_step(ht, err, ep, rjf, sa.ctl)
                nrhs += wp.static(attempt_rhs)
            else:
                z1 = step(z, h, kv)
            attempts += 1
            if ok:
                k += 1
                index = index0 + wp.int64(k)
                if wp.static(not adaptive):
                    last = index == sa.n_total
                o1, code = observe(op, o, z, z1, kv, ht)
                if code != ACTIVE:  # an event, or LOOK_INSIDE: resolve says which status
                    if wp.static(adaptive):
                        F = fmat()
                        if code != NONFINITE:  # the pair's dense output locates the event
                            F = dense(z, fz, ht, kv)
                            nrhs += wp.static(event_rhs)
                        o1, code = resolve(op, o1, z, z1, F, index - wp.int64(1), t, ht, code)
                    else:
                        o1, code = resolve(op, o1, z, z1, z, index - wp.int64(1), t, ht, code)
                if code != ACTIVE:
                    o = o1
                    st = code
                    done = True
                else:
                    o = o1
                    ph += 1
                    if ph == per or last:
                        ph = 0
                        o, z1, st = checkpoint(op, o, z1, index, last)
                        if st != ACTIVE:
                            done = True
                        elif wp.static(renormed):
                            if not last:
                                f1 = sys_rhs(z1, kv)
                                nrhs += wp.static(pend)
                    if last and not done:
                        o, st = finish(op, o, z1)
                        done = True
                z = z1
                if wp.static(adaptive):
                    fz = f1
                    ep = en
                    rjf = False
                    if last:
                        t = sa.t_end
                    else:
                        t = t + wp.float64(ht)
                        h = hn
                        if st == ACTIVE and wp.float64(hn) < sa.ctl.h_min:
                            st = STEP_LIMIT
                            done = True
            elif wp.static(adaptive):  # rejected: the pixel keeps its state, tries a shorter step
                rej += 1
                rjf = True
                h = hn
                if wp.float64(hn) < sa.ctl.h_min:
                    st = STEP_LIMIT
                    done = True
            budget = k == n
            if wp.static(adaptive):
                budget = t >= t_seg
            if done or budget:
                store(ts, r, c, z, o, k, st, fz, t, h, ep, rej, nrhs)
                if st == ACTIVE:
                    still += 1
                work += wp.int64(attempts)
                i = -1
                if wp.static(refill):
                    i, passed = take(ts, wp.atomic_add(ts.counter, 0, 1), 1, t_seg)
                    still += passed
                if i >= 0:
                    r, c = where(i, rows, cols)
                    z, o, fz, t, h, ep, rej, nrhs, index0, ph = load(ts, sa, r, c, per)
                    rjf = False
                    k = wp.int32(0)
                    attempts = wp.int32(0)
        return still, work

    return run


def _lanes(solver, f, scalar, dim, nv, pend, L, lane_rows, refill, adaptive, renormed):
    """A patch of ``L`` pixels per CPU thread in lock step; finished lanes take new pixels.

    The lane state is a (dim, L) matrix, component-major: once the step is inlined for
    every lane, the same component of all lanes is contiguous and clang packs the lanes
    into SIMD registers.  Nothing in ``inner`` branches around the lane matrices and
    nothing there is a call (either stops the vectoriser: measured 4× and 1.5× slower),
    so per lane and step the updates are selects; an idle lane keeps computing and its
    results are dropped.  With an adaptive pair every lane attempts its own step size and
    accepting or rejecting is a select too (a rejected lane keeps its state): lanes with
    different steps stay in lock step, masked, not serialised.
    """
    observe, resolve, period, checkpoint, finish = f.observe, f.resolve, f.period, f.checkpoint, f.finish
    step = solver.step
    attempt, dense, sys_rhs = solver.attempt, solver.dense, solver.rhs
    attempt_rhs, event_rhs = solver.attempt_rhs, solver.event_rhs
    pw = L // lane_rows
    vec = wp.types.vector(dim, scalar)
    ovec = wp.types.vector(nv, wp.float64)
    mat = wp.types.matrix((dim, L), scalar)
    omat = wp.types.matrix((nv, L), wp.float64)
    ivec = wp.types.vector(L, wp.int32)
    svec = wp.types.vector(L, scalar)
    dvec = wp.types.vector(L, wp.float64)
    fmat = wp.types.matrix((solver.dense_rows, dim), scalar)

    @wp.func(inline=False)
    def inner(m0: mat, fm0: mat, ov0: omat, tv0: dvec, hv0: svec, ev0: svec, rjf0: ivec, rej0: ivec, k0: ivec,
              ph0: ivec, live: ivec, per: int, step0: wp.int64, n: wp.int32, n_total: wp.int64, h: scalar,
              t_seg: wp.float64, t_end: wp.float64, kv: Any, op: Any, ctl: Any):
        # one step (adaptive: one attempt) per lane and pass, until a live lane has an event,
        # a checkpoint, its last step, the launch's budget or (adaptive) a step below h_min;
        # fixed steps use neither the clocks (fm0 … rej0, t_seg, t_end) nor ``ctl``
        m = m0
        prev = m0
        ov = ov0
        k = k0
        ph = ph0
        code = ivec()
        flag = ivec()
        fm = fm0
        pf = fm0
        tv = tv0
        pt = tv0
        hv = hv0
        hs = hv0
        ev = ev0
        rjf = rjf0
        rej = rej0
        okv = ivec()
        lastv = ivec()
        rtol = scalar(0.0)
        atol = scalar(0.0)
        if wp.static(adaptive):
            rtol = scalar(ctl.rtol)
            atol = scalar(ctl.atol)
        go = int(0)
        it = int(0)
        for l in range(wp.static(L)):
            go += live[l]
        while go > 0:
            it += 1
            prev = m
            if wp.static(adaptive):
                pf = fm
                pt = tv
            nflag = int(0)
            for l in range(wp.static(L)):
                z0 = vec()
                f0 = vec()
                for q in range(wp.static(dim)):
                    z0[q] = m[q, l]
                    if wp.static(adaptive):
                        f0[q] = fm[q, l]
                o0 = ovec()
                for q in range(wp.static(nv)):
                    o0[q] = ov[q, l]
                a = live[l]
                acc = a
                z1 = z0
                f1 = f0
                t = wp.float64(0.0)
                hl = h
                ht = h
                hn = h
                en = h
                last = int(0)
                if wp.static(adaptive):
                    t = tv[l]
                    hl = hv[l]
                    last = wp.where(wp.float64(hl) >= t_end - t, 1, 0)
                    ht = wp.where(last != 0, scalar(t_end - t), hl)
                    z1, f1, err = attempt(z0, f0, ht, kv, rtol, atol)
                    ok, hn, en = propose_step(ht, err, ev[l], rjf[l] != 0, ctl)
                    acc = a * wp.where(ok, 1, 0)
                else:
                    z1 = step(z0, h, kv)
                o1, cd = observe(op, o0, z0, z1, kv, ht)
                kk = k[l] + acc
                pp = ph[l] + acc
                ck = wp.where(pp == per, 1, 0)
                ph[l] = wp.where(ck != 0, 0, pp)
                k[l] = kk
                fl = int(0)
                if wp.static(adaptive):
                    bad = a - acc
                    tn = wp.where(last != 0, t_end, t + wp.float64(ht))
                    for q in range(wp.static(dim)):
                        fm[q, l] = wp.where(acc != 0, f1[q], fm[q, l])
                    tv[l] = wp.where(acc != 0, tn, t)
                    ev[l] = wp.where(acc != 0, en, ev[l])
                    hv[l] = wp.where(a * (1 - acc * last) != 0, hn, hl)
                    hs[l] = ht
                    rej[l] = rej[l] + bad
                    rjf[l] = wp.where(acc != 0, 0, wp.where(bad != 0, 1, rjf[l]))
                    lim = wp.where(wp.float64(hn) < ctl.h_min, 1, 0)
                    evt = wp.where(cd != ACTIVE, 1, 0) | ck | last | wp.where(tn >= t_seg, 1, 0) | lim
                    fl = (acc & evt) | (bad & lim)
                    okv[l] = acc
                    lastv[l] = last
                else:
                    ev_ = wp.where(cd != ACTIVE, 1, 0) | ck | wp.where(step0 + wp.int64(kk) == n_total, 1, 0) | wp.where(kk == n, 1, 0)
                    fl = a & ev_
                for q in range(wp.static(dim)):
                    m[q, l] = wp.where(acc != 0, z1[q], m[q, l])
                for q in range(wp.static(nv)):
                    ov[q, l] = wp.where(acc != 0, o1[q], ov[q, l])
                code[l] = wp.where(acc != 0, cd, ACTIVE)
                flag[l] = fl
                nflag += fl
            if nflag > 0:
                go = 0
        return m, fm, prev, pf, ov, tv, pt, hv, hs, ev, rjf, rej, k, ph, code, okv, lastv, flag, it

    @wp.func
    def where(i: int, rows: int, cols: int):
        return block_pixel(i, rows, cols, wp.static(lane_rows), wp.static(pw))

    take = _taker(where, adaptive)
    load = _loader(vec, scalar, pend, adaptive)
    store = _storer(pend, adaptive)

    @wp.func
    def run(tid: int, sa: Any, ts: Any, op: Any, kv: Any, n: wp.int32):
        rows = ts.status.shape[0]
        cols = ts.status.shape[1]
        per = period(op)
        h = scalar(0.0)
        t_seg = wp.float64(0.0)
        if wp.static(adaptive):
            t_seg = sa.t_seg
        else:
            h = sa.h
        m = mat()
        ov = omat()
        k = ivec()
        ph = ivec()
        live = ivec()
        pix = ivec()
        # the adaptive lanes' clocks (unused with fixed steps)
        fm = mat()
        tv = dvec()
        hv = svec()
        ev = svec()
        rjf = ivec()
        rej = ivec()
        rej_in = ivec()
        acc_in = ivec()
        extra = ivec()
        need = ivec()
        for l in range(wp.static(L)):
            need[l] = 1
        first = int(1)
        nlive = int(0)
        still = int(0)
        work = wp.int64(0)
        while nlive >= 0:  # (left by the break below, once no lane holds a pixel)
            # every lane that needs one takes a pixel (its own on the first pass, then with
            # refill the counter's next); the per-lane bookkeeping is scalar code: ``while``
            # loops (never unrolled) keep it one copy, not one per lane (unrolled, the module
            # took minutes to compile)
            l = int(0)
            while l < wp.static(L):
                if need[l] != 0:
                    need[l] = 0
                    j = int(-1)
                    passed = int(0)
                    if first != 0:
                        j, passed = take(ts, tid * wp.static(L) + l, wp.static(1 if refill else 0), t_seg)
                    elif wp.static(refill):
                        j, passed = take(ts, wp.atomic_add(ts.counter, 0, 1), 1, t_seg)
                    still += passed
                    pix[l] = j
                    if j >= 0:
                        r, c = where(j, rows, cols)
                        z, o, g, t0, h0, e0, rj, _n, a0, p0 = load(ts, sa, r, c, per)
                        tv[l] = t0
                        hv[l] = h0
                        ev[l] = e0
                        ph[l] = p0
                        rej[l] = rj
                        rej_in[l] = rj
                        acc_in[l] = wp.int32(a0)
                        rjf[l] = 0
                        extra[l] = 0
                        for q in range(wp.static(dim)):
                            m[q, l] = z[q]
                            fm[q, l] = g[q]
                        for q in range(wp.static(nv)):
                            ov[q, l] = o[q]
                        live[l] = 1
                        k[l] = 0
                        nlive += 1
                l += 1
            first = 0
            if nlive == 0:
                break
            if wp.static(adaptive):
                m, fm, prev, pf, ov, tv, pt, hv, hs, ev, rjf, rej, k, ph, code, okv, lastv, flag, it = inner(
                    m, fm, ov, tv, hv, ev, rjf, rej, k, ph, live, per, wp.int64(0), n, wp.int64(0), h, t_seg, sa.t_end,
                    kv, op, sa.ctl)
            else:
                m, fm, prev, pf, ov, tv, pt, hv, hs, ev, rjf, rej, k, ph, code, okv, lastv, flag, it = inner(
                    m, fm, ov, tv, hv, ev, rjf, rej, k, ph, live, per, sa.step0, n, sa.n_total, h, t_seg, t_seg, kv, op,
                    kv)
            work += wp.int64(it) * wp.int64(L)
            l = int(0)
            while l < wp.static(L):
                if flag[l] != 0:
                    z1 = vec()
                    z0 = vec()
                    f1 = vec()
                    for q in range(wp.static(dim)):
                        z1[q] = m[q, l]
                        z0[q] = prev[q, l]
                        f1[q] = fm[q, l]
                    o = ovec()
                    for q in range(wp.static(nv)):
                        o[q] = ov[q, l]
                    index = wp.int64(acc_in[l] + k[l])
                    last = bool(False)
                    accepted = bool(True)
                    if wp.static(adaptive):
                        last = lastv[l] != 0
                        accepted = okv[l] != 0
                    else:
                        index = sa.step0 + wp.int64(k[l])
                        last = index == sa.n_total
                    st = code[l]
                    if not accepted:
                        st = STEP_LIMIT  # a rejected lane is flagged only for that
                    elif st != ACTIVE:  # an event, or LOOK_INSIDE: resolve says which status
                        if wp.static(adaptive):
                            F = fmat()
                            if st != NONFINITE:
                                f0 = vec()
                                for q in range(wp.static(dim)):
                                    f0[q] = pf[q, l]
                                F = dense(z0, f0, hs[l], kv)
                                extra[l] = extra[l] + wp.static(event_rhs)
                            o, st = resolve(op, o, z0, z1, F, index - wp.int64(1), pt[l], hs[l], st)
                        else:
                            o, st = resolve(op, o, z0, z1, z0, index - wp.int64(1), pt[l], h, st)
                    if accepted and st == ACTIVE:
                        if ph[l] == 0 and per > 0 or last:
                            o, z1, st = checkpoint(op, o, z1, index, last)
                            if wp.static(renormed):
                                if st == ACTIVE and not last:
                                    f1 = sys_rhs(z1, kv)
                                    extra[l] = extra[l] + wp.static(pend)
                        if st == ACTIVE and last:
                            o, st = finish(op, o, z1)
                        if wp.static(adaptive):
                            if st == ACTIVE and not last and wp.float64(hv[l]) < sa.ctl.h_min:
                                st = STEP_LIMIT
                    budget = k[l] == n
                    if wp.static(adaptive):
                        budget = tv[l] >= t_seg
                    if st != ACTIVE or budget:
                        r, c = where(pix[l], rows, cols)
                        nrhs = int(0)
                        if wp.static(adaptive):
                            nrhs = ts.rhs[r, c] + (k[l] + rej[l] - rej_in[l]) * wp.static(attempt_rhs) + extra[l]
                        store(ts, r, c, z1, o, k[l], st, f1, tv[l], hv[l], ev[l], rej[l], nrhs)
                        if st == ACTIVE:
                            still += 1
                        live[l] = 0
                        nlive -= 1
                        need[l] = 1
                    else:
                        for q in range(wp.static(dim)):
                            m[q, l] = z1[q]
                            fm[q, l] = f1[q]
                        for q in range(wp.static(nv)):
                            ov[q, l] = o[q]
                l += 1
        return still, work

    return run
