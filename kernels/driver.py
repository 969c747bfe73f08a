"""The one advance driver of every map: a solver advances each pixel, an observer watches it.

A map kernel is built from four values (:func:`make_map_kernels`):

* a **model** (:mod:`~dpwarp.kernels.models`): the right-hand side, from five coefficients
  computed once per thread;
* a **solver** (an integrator of :mod:`~dpwarp.kernels.integrators`): it owns its step,
  for the plain state and for the tangent system;
* an **observer** (:class:`Observer`: the flip map in :mod:`~dpwarp.kernels.flip`, the
  sensitivity maps in :mod:`~dpwarp.kernels.sensitivity`): which system the pixel carries
  (``plain`` state, ``tangent`` state + tangent vector, or ``twin`` state + twin), its
  per-pixel values and what it does at each accepted step;
* :class:`KernelOptions` and the **device kind** (``"cpu"`` or ``"cuda"``, a compile-time
  switch: each module holds only its own device's code).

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
``(step0 + k − 1 + s) · h`` (:func:`fixed_step_time`) however the run is cut into
launches, and periodic work is keyed to it (adaptive: each pixel's accepted steps).

**Adaptive pairs** (:data:`~dpwarp.kernels.embedded.EMBEDDED`): each pixel also keeps its
FSAL slope and clock (``TileState`` fields ``f``, ``t``, ``h``, ``err``, ``rejected``,
``rhs``), loaded and stored beside ``z``; one attempt per loop pass, observers see accepted
steps only (``index`` = accepted steps, ``last`` = the step that reached t_max), events
are located on the pair's dense output at ``t0 + s·h`` (:class:`StepClock`), and a launch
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

from .embedded import EmbeddedRK, StepControl, dense_eval_for, propose_step
from .grid import TileGrid, initial_state
from .models import PendulumParams, coefficient_rhs, coefficient_rhs_tangent
from .status import ACTIVE, NONFINITE, STEP_LIMIT

# Warp 1.19's default CPU flags add ``-mllvm -slp-recursion-max-depth=4``, which stops
# clang's SLP vectoriser from packing the lanes' long expression trees (measured 5×
# slower); the lane kernels keep the host's features and LLVM's default depth, and raise
# the SLP scheduling budget (the default made dopri5's flip lanes scalar again: 4× slower).
LANE_CPU_FLAGS = "-march=native -mllvm=-slp-schedule-budget=1000000"

# ``fast_math`` on the CPU: let clang fuse a·b + c into one FMA (Warp writes one C++ statement
# per operation, which clang's default contraction never fuses) and use 512-bit vectors where
# the core has them.  Counted in the rk4 lanes' hot loop: float32 784 256-bit instructions with
# no FMA became 256 512-bit ones, 136 of them FMAs; float64 1026 became 328 (184 FMAs); rates
# 1.5-2x (docs/cpu-peak.md).  An FMA rounds once where a·b + c rounds twice, so the last bits
# change: it is the CPU half of fast math, off by default.  Contraction without the 512-bit
# vectors made the float64 flip lanes 3x slower, so the two go together.  Float64 only: the
# float32 flip lanes ran 3x slower with them (128² rod flip map, t_max 100, 2-core CPU: 9.6e7
# → 3.2e7 steps/s, while float64 went 4.6e7 → 5.6e7 and its fixed-length kernel 3.1e7 → 9.1e7).
FAST_CPU_FLAGS = "-ffp-contract=fast -mprefer-vector-width=512"

LAYOUTS = ("patch", "rows")
TRIGS = ("auto", "native", "poly")
DEVICE_KINDS = ("cpu", "cuda")


@dataclasses.dataclass(frozen=True)
class KernelOptions:
    """How an advance kernel is built (see the module docstring).  Hashable: a cache key.

    ``trig``: ``native`` (platform sin/cos, CUDA ``sincosf``), ``poly`` (branch-free
    polynomials in Warp, vectorisable) or ``auto`` (native on CUDA, poly on the CPU).
    ``layout``: CUDA thread order, ``patch`` (8×4 per warp) or ``rows``.
    ``lanes``: pixels per CPU thread, ``None`` for the solver's default
    (:meth:`cpu_lanes`); their patch is ``lane_rows`` × ``lanes / lane_rows``.
    ``fast_math``: CUDA ``--use_fast_math`` (Warp's ``fast_math`` module option); on the
    CPU, FMA contraction and 512-bit vectors (:data:`FAST_CPU_FLAGS`); both change the
    last bits.  ``refill``: finished lanes take new pixels.  ``cuda_registers``: at most
    this many registers per thread of a CUDA kernel (``__maxnreg__``): more threads fit on an
    SM, at the price of spills; it changes no bit of the arithmetic.  None: the solver's
    ``cuda_registers`` (128 for fixed steps, :data:`~dpwarp.kernels.integrators.CUDA_REGISTERS`;
    the compiler's choice for adaptive pairs); 0: the compiler's choice.  CPU kernels ignore it.
    """

    trig: str = "auto"
    layout: str = "patch"
    lanes: int | None = None
    lane_rows: int | None = None
    fast_math: bool = False
    refill: bool = True
    cuda_registers: int | None = None

    def __post_init__(self):
        if self.trig not in TRIGS:
            raise ValueError(f"trig must be one of {TRIGS}, got {self.trig!r}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        if self.lanes is not None and not 1 <= self.lanes <= 64:
            raise ValueError(f"lanes must be between 1 and 64, got {self.lanes}")
        if self.lane_rows is not None and (self.lanes is None or self.lanes % self.lane_rows):
            raise ValueError("lane_rows needs lanes and must divide it")
        if self.cuda_registers not in (None, 0) and not 24 <= self.cuda_registers <= 255:
            raise ValueError(f"cuda_registers must be 0 or between 24 and 255, got {self.cuda_registers}")

    def resolved(self, integrator, scalar, device_kind: str = "cpu", dim: int = 4) -> "KernelOptions":
        """Defaults filled in; on CUDA ``lanes`` is 1 and ``trig`` never ``auto``; ``cuda_registers``
        the cap or 0 (none; always 0 on the CPU).  Systems of
        ``dim`` = 8 components (tangent, twin) get at most 8 lanes by default (16 float32
        lanes of 8 components took minutes to compile; 4 float64 lanes ran ~1.5× slower
        than 8 in the horizon map, measured on the 2-core CPU)."""
        if device_kind not in DEVICE_KINDS:
            raise ValueError(f"device kind must be one of {DEVICE_KINDS}, got {device_kind!r}")
        lanes = self.lanes if self.lanes is not None else integrator.cpu_lanes(scalar)
        if self.lanes is None and dim > 4:
            lanes = min(lanes, 8)
        if device_kind == "cuda":
            lanes = 1
        lane_rows = self.lane_rows
        if lane_rows is None or device_kind == "cuda":
            lane_rows = {16: 4, 8: 2, 4: 2}.get(lanes, 1)
        trig = self.trig
        if trig == "auto":
            trig = "native" if device_kind == "cuda" else "poly"
        regs = integrator.cuda_registers if self.cuda_registers is None else self.cuda_registers
        if device_kind != "cuda" or not regs:
            regs = 0  # resolved, 0 is no cap (so resolving twice changes nothing)
        return dataclasses.replace(self, trig=trig, lanes=lanes, lane_rows=lane_rows, fast_math=bool(self.fast_math),
                                   cuda_registers=regs)

    def trig_for(self, cuda: bool) -> str:
        if self.trig == "auto":
            return "native" if cuda else "poly"
        return self.trig


REFERENCE = KernelOptions(trig="native", layout="rows", lanes=1, refill=False)
"""The plain form: one pixel per thread in Warp's order, platform sin/cos, accurate maths, no refill."""


def cpu_flags(lanes: int, fast_math: bool, scalar=wp.float64) -> str | None:
    """clang flags of a CPU module (None: Warp's defaults); see :data:`LANE_CPU_FLAGS` and
    :data:`FAST_CPU_FLAGS`."""
    if fast_math and scalar == wp.float64:
        return LANE_CPU_FLAGS + " " + FAST_CPU_FLAGS
    return LANE_CPU_FLAGS if lanes > 1 else None


def module_options(opt: KernelOptions, scalar=wp.float64) -> dict:
    """Warp module options of a kernel built with ``opt`` for ``scalar`` (a CUDA module
    ignores the CPU flags)."""
    options = {}
    if opt.fast_math:
        options["fast_math"] = True
    flags = cpu_flags(opt.lanes, opt.fast_math, scalar)
    if flags:
        options["cpu_compiler_flags"] = flags
    return options


def device_kind(device) -> str:
    """``"cuda"`` or ``"cpu"`` for a Warp device or its name."""
    return "cuda" if str(device).startswith("cuda") else "cpu"


# --- pixel orders -------------------------------------------------------------------------


@wp.func
def block_pixel(i: int, rows: int, cols: int, br: int, bc: int):
    """Pixel ``(row, col)`` number ``i`` of a ``rows`` × ``cols`` tile in ``br`` × ``bc`` block order.

    Inside the full blocks (block-row-major) the pixels of a block are consecutive
    (row-major inside it); the pixels right of and below the last full block follow row
    by row.  A bijection of ``0 … rows·cols − 1`` onto the tile's pixels.
    """
    rows_b = (rows // br) * br
    cols_b = (cols // bc) * bc
    nb = rows_b * cols_b
    rr = int(0)
    cc = int(0)
    if i < nb:
        size = br * bc
        blk = i // size
        w = i - blk * size
        per_row = cols_b // bc
        b_r = blk // per_row
        b_c = blk - b_r * per_row
        rr = b_r * br + w // bc
        cc = b_c * bc + w - (w // bc) * bc
    else:
        rem = i - nb
        wr = cols - cols_b
        right = rows_b * wr
        if rem < right:
            rr = rem // wr
            cc = cols_b + rem - rr * wr
        else:
            rem = rem - right
            rr = rows_b + rem // cols
            cc = rem - (rem // cols) * cols
    return rr, cc


@wp.func
def patch_index(i: int, rows: int, cols: int):
    """Pixel of thread ``i``: 16×16 pixel blocks per 256 threads, an 8-row × 4-column patch per
    32-thread warp; the pixels right of and below the last full block follow row by row.
    A bijection.  (Measured on a 256² map to t = 100: 51 % of a warp's lane-steps are useful
    in 8×4 patches, 30 % in 1×32 strips.)"""
    rows16 = (rows // 16) * 16
    cols16 = (cols // 16) * 16
    rr = int(0)
    cc = int(0)
    if i < rows16 * cols16:
        blk = i // 256
        w = i - blk * 256
        br = blk // (cols16 // 16)
        bc = blk - br * (cols16 // 16)
        warp = w // 32
        lane = w - warp * 32
        rr = br * 16 + (warp // 4) * 8 + lane // 4
        cc = bc * 16 + (warp - (warp // 4) * 4) * 4 + (lane - (lane // 4) * 4)
    else:
        rr, cc = block_pixel(i, rows, cols, 16, 16)
    return rr, cc


@wp.func
def patch_pixel(r: int, c: int, rows: int, cols: int):
    """:func:`patch_index` of the thread ``(r, c)`` of a 2D launch (Warp numbers it ``r·cols + c``)."""
    return patch_index(r * cols + c, rows, cols)


@wp.func
def loop_pixel(i: int, rows: int, cols: int, patch: int):
    """Pixel ``(r, c)`` of index ``i`` of the one-pixel loop: row order, or :func:`patch_index`
    if ``patch`` (≠ 0)."""
    r = i // cols
    c = i - r * cols
    if patch != 0:
        r, c = patch_index(i, rows, cols)
    return r, c


# --- the refilling one-pixel loop's list of active pixels (built between launches) -----------


@wp.kernel(enable_backward=False)
def active_flags(status: wp.array2d(dtype=wp.int32), patch: int, flags: wp.array(dtype=wp.int32)):
    """``flags[i]`` = 1 where the pixel of loop index ``i`` (:func:`loop_pixel`) is ACTIVE,
    else 0; dim rows·cols."""
    i = wp.tid()
    r, c = loop_pixel(i, status.shape[0], status.shape[1], patch)
    flags[i] = wp.where(status[r, c] == ACTIVE, 1, 0)


@wp.kernel(enable_backward=False)
def active_order(flags: wp.array(dtype=wp.int32), rank: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32)):
    """``order``: the flagged loop indices in increasing order, then −1 (``rank``: the inclusive
    prefix sum of ``flags``); dim rows·cols.  The flagged indices fill the slots below their
    count and thread ``i`` writes −1 to slot ``i`` above it: every slot is written once."""
    i = wp.tid()
    if flags[i] != 0:
        order[rank[i] - 1] = i
    if i >= rank[flags.shape[0] - 1]:
        order[i] = -1


# --- systems: what a pixel carries and how the solver steps it -------------------------------


SYSTEMS = {"plain": (4, 1), "tangent": (8, 1), "twin": (8, 2)}
"""``name: (state length D, pendulum-steps per step)``: ``plain`` (θ1, θ2, ω1, ω2);
``tangent`` the state and its tangent vector; ``twin`` the state and a twin start."""


@functools.lru_cache(maxsize=None)
def system_step(system: str, integrator, trig: str):
    """``@wp.func step(z, h, kv)`` of ``system`` with ``integrator`` (``kv`` the model's coefficient vector)."""
    if system == "plain":
        return integrator.build(coefficient_rhs(trig))
    if system == "tangent":
        return integrator.build_tangent(coefficient_rhs_tangent(trig))
    if system != "twin":
        raise ValueError(f"unknown system {system!r}")
    step = integrator.build(coefficient_rhs(trig))

    @wp.func(inline=True)
    def twin_step(z: Any, h: Any, kv: Any):
        a = step(wp.vector(z[0], z[1], z[2], z[3]), h, kv)
        b = step(wp.vector(z[4], z[5], z[6], z[7]), h, kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_step


@functools.lru_cache(maxsize=None)
def system_rhs(system: str, trig: str):
    """``@wp.func rhs(z, kv)`` of ``system``'s whole state (the adaptive pairs step it as one vector)."""
    if system == "tangent":
        return coefficient_rhs_tangent(trig)
    rhs = coefficient_rhs(trig)
    if system == "plain":
        return rhs

    @wp.func(inline=True)
    def twin_rhs(z: Any, kv: Any):
        a = rhs(wp.vector(z[0], z[1], z[2], z[3]), kv)
        b = rhs(wp.vector(z[4], z[5], z[6], z[7]), kv)
        return type(z)(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])

    return twin_rhs


#: Pendulums an adaptive step's error norm controls (docs/adaptive.md): both of a twin; of the
#: tangent system the state only (the tangent vector follows the state's steps).
CONTROLLED = {"plain": 1, "tangent": 1, "twin": 2}


@wp.func
def fixed_step_time(index: wp.int64, t0: wp.float64, h: Any, s: Any):
    """Time at fraction ``s`` of the fixed step number ``index`` (0-based) of length ``h``:
    ``(index + s) · h`` in float64, bitwise the same however the run is cut (``t0`` unused)."""
    return (wp.float64(index) + wp.float64(s)) * wp.float64(h)


@wp.func
def adaptive_step_time(index: wp.int64, t0: wp.float64, h: Any, s: Any):
    """Time at fraction ``s`` of an adaptive step of length ``h`` from ``t0``: ``t0 + s · h`` (float64)."""
    return t0 + wp.float64(s) * wp.float64(h)


@dataclasses.dataclass(frozen=True)
class StepClock:
    """What an observer knows of the solver's steps: ``time_at(index, t0, h, s)`` the time
    (float64) at fraction ``s`` of step ``index`` (from ``t0``, length ``h``), and
    ``dense_eval`` (None for fixed steps) the pair's :func:`~dpwarp.kernels.embedded.make_dense_eval`
    for the dense output ``F`` that ``resolve`` receives on an event step."""

    time_at: Any
    dense_eval: Any = None

    @property
    def adaptive(self) -> bool:
        return self.dense_eval is not None


FIXED_CLOCK = StepClock(fixed_step_time)


@dataclasses.dataclass(frozen=True)
class Observer:
    """What a map observes along each pixel's run (a value; subclasses define the device code).

    ``system`` (see :data:`SYSTEMS`), ``nv`` float64 values per pixel, ``Params`` the
    ``@wp.struct`` of its parameters.  :meth:`build` (``clock``: a :class:`StepClock`)
    returns the device functions::

        start(op, p, y0) -> (z, ov, status)        y0: vector(4, float64), the pixel's start
        observe(op, ov, z0, z1, kv) -> (ov, code)  every accepted step; cheap and branch-free
        resolve(op, ov, z0, z1, F, index, t0, h, code) -> ov   at an event (code != ACTIVE)
        period(op) -> int                          checkpoint every period steps (0: none)
        checkpoint(op, ov, z, index_end, last) -> (ov, z, code)
        finish(op, ov, z) -> (ov, status)          at the run's last step, still ACTIVE

    ``resolve`` gets the step ``z0 → z1`` (number ``index``, from time ``t0``, length ``h``)
    and, with an adaptive clock, ``F`` the pair's dense output of that step (for any event
    but ``NONFINITE``; with fixed steps ``F`` is a placeholder); its times are
    ``clock.time_at(index, t0, h, s)``.  ``observe`` and ``start`` are compiled per
    ``trig``; ``observe`` is inlined into the vectorised lane loop, so it must not branch
    around its result (use ``wp.where``).
    """

    name: str = ""

    system = "plain"
    nv = 1
    Params = None

    def build(self, model, scalar, trig: str, clock: StepClock):
        raise NotImplementedError


@wp.func
def no_period(op: Any):
    """``period`` of an observer without checkpoints."""
    return int(0)


@wp.func
def no_checkpoint(op: Any, ov: Any, z: Any, index: wp.int64, last: bool):
    """``checkpoint`` that changes nothing."""
    return ov, z, ACTIVE


@wp.func
def no_event(op: Any, ov: Any, z0: Any, z1: Any, kv: Any):
    """``observe`` of an observer that only acts at checkpoints."""
    return ov, ACTIVE


@wp.func
def no_resolve(op: Any, ov: Any, z0: Any, z1: Any, F: Any, index: wp.int64, t0: wp.float64, h: Any, code: int):
    """``resolve`` of an observer whose events carry no value."""
    return ov


# --- the driver ---------------------------------------------------------------------------------


def _struct(name: str, fields: dict):
    cls = type(name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": name})
    return wp.struct(cls)


@functools.lru_cache(maxsize=None)
def step_args(scalar, adaptive: bool = False):
    """``StepArgs`` struct.  Fixed steps: ``params`` (PendulumParams), ``h`` (scalar, time
    units), ``step0`` (int64, global step of the launch's start), ``n_steps`` (int32 budget),
    ``n_total`` (int64).  Adaptive: ``params``, ``ctl`` (StepControl), ``t_seg`` (float64 time:
    the launch's budget, attempts while ``t < t_seg``), ``t_end`` (float64, t_max)."""
    if adaptive:
        return _struct(f"AdaptiveStepArgs_{scalar.__name__}", {
            "params": PendulumParams, "ctl": StepControl, "t_seg": wp.float64, "t_end": wp.float64,
        })
    return _struct(f"StepArgs_{scalar.__name__}", {
        "params": PendulumParams, "h": scalar, "step0": wp.int64, "n_steps": wp.int32, "n_total": wp.int64,
    })


@functools.lru_cache(maxsize=None)
def tile_state(scalar, dim: int, nv: int, adaptive: bool = False):
    """``TileState`` struct of a tile's arrays (rows, cols): ``z`` vector(dim, scalar), ``ov``
    vector(nv, float64), ``status`` and ``steps`` int32 (accepted pendulum-steps); ``active``
    and ``counter`` int32 (1,); ``work`` int64 (threads,): the lane-steps each thread computed
    in the last launch (a CPU lane group: lock-step iterations × lanes; a CUDA thread: its
    attempts); ``order`` int32 (rows·cols,): the refilling one-pixel loop's list of the
    pixels to take, as indices in the loop's pixel order, −1 after the last
    (:data:`active_flags`, a scan, :data:`active_order`; unused elsewhere, may then be empty).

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
        one-pixel loop): build it with :data:`active_flags` (``patch`` = :attr:`patch`), an
        inclusive scan and :data:`active_order` before each launch."""
        return self.options.refill and self.one_pixel

    @property
    def patch(self) -> bool:
        """True where the one-pixel loop runs its pixels in :func:`patch_index` order."""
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

    ``integrator``: a fixed-step solver (:data:`~dpwarp.kernels.integrators.INTEGRATORS`) or
    an adaptive pair (:data:`~dpwarp.kernels.embedded.EMBEDDED`).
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
    opt = options.resolved(integrator, scalar, device_kind, SYSTEMS[observer.system][0])
    return _make_map_kernels(model, integrator, scalar, observer, device_kind, opt)


def _clock(integrator) -> StepClock:
    if isinstance(integrator, EmbeddedRK):
        return StepClock(adaptive_step_time, dense_eval_for(integrator))
    return FIXED_CLOCK


@functools.lru_cache(maxsize=None)
def _start_kernel(model, scalar, observer, trig, adaptive):
    dim, _ = SYSTEMS[observer.system]
    TS = tile_state(scalar, dim, observer.nv, adaptive)
    start = observer.build(model, scalar, trig, FIXED_CLOCK)["start"]  # (start does not use the clock)

    @wp.kernel(enable_backward=False, module="unique")
    def map_start(grid: TileGrid, params: PendulumParams, op: observer.Params, ts: TS):
        r, c = wp.tid()
        z, o, st = start(op, params, initial_state(grid, r, c, wp.float64(0.0)))
        ts.z[r, c] = z
        ts.ov[r, c] = o
        ts.status[r, c] = st
        ts.steps[r, c] = 0

    return map_start


@functools.lru_cache(maxsize=None)
def _clock_kernel(model, integrator, scalar, system, nv, trig):
    dim, pend = SYSTEMS[system]
    TS = tile_state(scalar, dim, nv, True)
    rhs = system_rhs(system, trig)
    initial_step = integrator.build_initial_step(coefficient_rhs(trig))
    coefficient_vector = model.coefficient_vector
    vec = wp.types.vector(dim, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def clock_start(params: PendulumParams, ctl: StepControl, t_end: wp.float64, ts: TS):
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
            for g in range(wp.static(pend)):  # (a twin's two pendulums: the shorter step)
                y = wp.vector(z[4 * g], z[4 * g + 1], z[4 * g + 2], z[4 * g + 3])
                fy = wp.vector(f[4 * g], f[4 * g + 1], f[4 * g + 2], f[4 * g + 3])
                h0 = wp.min(wp.float64(initial_step(y, fy, kv, rtol, atol, scalar(t_end))), h0)
            n = 2 * wp.static(pend)
        ts.f[r, c] = f
        ts.h[r, c] = h0
        ts.rhs[r, c] = n

    return clock_start


@functools.lru_cache(maxsize=None)
def _make_map_kernels(model, integrator, scalar, observer, kind, opt):
    dim, pend = SYSTEMS[observer.system]
    nv = observer.nv
    adaptive = isinstance(integrator, EmbeddedRK)
    SA = step_args(scalar, adaptive)
    TS = tile_state(scalar, dim, nv, adaptive)
    funcs = observer.build(model, scalar, opt.trig, _clock(integrator))
    if adaptive:
        rhs = system_rhs(observer.system, opt.trig)
        solver = {"attempt": integrator.build_attempt(rhs, dim, CONTROLLED[observer.system]),
                  "dense": integrator.build_dense(rhs, dim), "rhs": rhs, "dense_rows": len(integrator.tableau.dense_rows),
                  "attempt_rhs": integrator.rhs_per_step * pend, "event_rhs": integrator.event_evaluations * pend}
    else:
        solver = {"step": system_step(observer.system, integrator, opt.trig)}
    coefficient_vector = model.coefficient_vector
    if _one_pixel(opt, kind):
        run = _pixels(solver, funcs, scalar, dim, nv, pend, _patch(opt, kind), opt.refill, adaptive)
    else:
        run = _lanes(solver, funcs, scalar, dim, nv, pend, opt.lanes, opt.lane_rows, opt.refill, adaptive)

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


def _pixels(solver, f, scalar, dim, nv, pend, patch, refill, adaptive):
    """One pixel per thread (CUDA; the CPU with ``lanes=1``), taking more pixels with ``refill``.

    One flat loop of steps: each pass steps the thread's current pixel (one attempt of an
    adaptive pair), and a pixel that finishes (or spends the launch's budget) is stored and
    replaced by the next one in the same pass.  A loop over pixels around a loop over steps
    would make a CUDA warp wait at the inner loop's end for its slowest lane before any
    lane took a new pixel: refill then gained little (measured on an H100, rod model, t_max
    10000: 0.34 of the fixed-length rate); here only the store and load diverge, the steps
    of all lanes stay together (adaptive lanes also diverge on accept / reject).
    """
    observe, resolve, period, checkpoint, finish = f["observe"], f["resolve"], f["period"], f["checkpoint"], f["finish"]
    step = solver.get("step")
    attempt, dense, sys_rhs = solver.get("attempt"), solver.get("dense"), solver.get("rhs")
    attempt_rhs, event_rhs = solver.get("attempt_rhs", 0), solver.get("event_rhs", 0)
    renormed = adaptive and dim > 4  # a checkpoint may move z: its FSAL slope is recomputed
    vec = wp.types.vector(dim, scalar)
    fmat = wp.types.matrix((solver.get("dense_rows", 1), dim), scalar)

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
                o1, code = observe(op, o, z, z1, kv)
                if code != ACTIVE:
                    if wp.static(adaptive):
                        F = fmat()
                        if code != NONFINITE:  # the pair's dense output locates the event
                            F = dense(z, fz, ht, kv)
                            nrhs += wp.static(event_rhs)
                        o = resolve(op, o1, z, z1, F, index - wp.int64(1), t, ht, code)
                    else:
                        o = resolve(op, o1, z, z1, z, index - wp.int64(1), t, ht, code)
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


def _lanes(solver, f, scalar, dim, nv, pend, L, lane_rows, refill, adaptive):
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
    observe, resolve, period, checkpoint, finish = f["observe"], f["resolve"], f["period"], f["checkpoint"], f["finish"]
    step = solver.get("step")
    attempt, dense, sys_rhs = solver.get("attempt"), solver.get("dense"), solver.get("rhs")
    attempt_rhs, event_rhs = solver.get("attempt_rhs", 0), solver.get("event_rhs", 0)
    renormed = adaptive and dim > 4
    pw = L // lane_rows
    vec = wp.types.vector(dim, scalar)
    ovec = wp.types.vector(nv, wp.float64)
    mat = wp.types.matrix((dim, L), scalar)
    omat = wp.types.matrix((nv, L), wp.float64)
    ivec = wp.types.vector(L, wp.int32)
    svec = wp.types.vector(L, scalar)
    dvec = wp.types.vector(L, wp.float64)
    fmat = wp.types.matrix((solver.get("dense_rows", 1), dim), scalar)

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
                o1, cd = observe(op, o0, z0, z1, kv)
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
                    elif st != ACTIVE:
                        if wp.static(adaptive):
                            F = fmat()
                            if st != NONFINITE:
                                f0 = vec()
                                for q in range(wp.static(dim)):
                                    f0[q] = pf[q, l]
                                F = dense(z0, f0, hs[l], kv)
                                extra[l] = extra[l] + wp.static(event_rhs)
                            o = resolve(op, o, z0, z1, F, index - wp.int64(1), pt[l], hs[l], st)
                        else:
                            o = resolve(op, o, z0, z1, z0, index - wp.int64(1), pt[l], h, st)
                    else:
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


# --- the fixed-length kernel (throughput benchmark) --------------------------------------------


def make_fixed_kernel(model, integrator, scalar, *, fast_math=False, trig="auto", layout="patch", lanes=None,
                      lane_rows=None, refill=True, cuda_registers=None, device="cpu"):
    """``fixed_advance(params, h, n_steps, y)``: every pixel of ``y`` (rows, cols) of
    vector(4, scalar) advances exactly ``n_steps`` steps of ``h``, in place, with no test and
    no exit: the pure integration throughput of the maps' inner loop (same options; launch
    it with dim (rows, cols))."""
    kind = device_kind(device)
    opt = KernelOptions(trig, layout, lanes, lane_rows, bool(fast_math), refill, cuda_registers).resolved(
        integrator, scalar, kind)
    return _fixed_kernel(model, integrator, scalar, kind, opt)


@functools.lru_cache(maxsize=None)
def _fixed_kernel(model, integrator, scalar, kind, opt: KernelOptions):
    vec = wp.types.vector(4, scalar)
    step = system_step("plain", integrator, opt.trig)
    coefficient_vector = model.coefficient_vector
    L = opt.lanes
    pr = opt.lane_rows
    pw = L // pr
    mat = wp.types.matrix((4, L), scalar)
    patch = opt.layout == "patch"
    pixel_path = kind == "cuda" or L == 1

    # the same shape as the maps' ``inner`` (out of line, ``while``, state returned): written
    # as a ``for`` over range(n) with the stores in the same function, clang vectorised it
    # 2.3× worse in float64
    @wp.func(inline=False)
    def fixed_loop(r0: int, c0: int, kv: Any, h: Any, n: wp.int32, y: Any):
        rows = y.shape[0]
        cols = y.shape[1]
        m = mat()
        for l in range(wp.static(L)):
            v = y[wp.min(r0 + wp.static(l // pw), rows - 1), wp.min(c0 + wp.static(l % pw), cols - 1)]
            for q in range(4):
                m[q, l] = v[q]
        k = wp.int32(0)
        while k < n:
            for l in range(wp.static(L)):
                yn = step(vec(m[0, l], m[1, l], m[2, l], m[3, l]), h, kv)
                for q in range(4):
                    m[q, l] = yn[q]
            k += 1
        return m

    @wp.kernel(enable_backward=False, module="unique", module_options=module_options(opt, scalar),
               cuda_max_registers=opt.cuda_registers or None)
    def fixed_advance(params: PendulumParams, h: scalar, n_steps: wp.int32, y: wp.array2d(dtype=vec)):
        r, c = wp.tid()
        kv = coefficient_vector(params, scalar(0.0))
        if wp.static(pixel_path):
            rr = r
            cc = c
            if wp.static(patch and kind == "cuda"):
                rr, cc = patch_pixel(r, c, y.shape[0], y.shape[1])
            yc = y[rr, cc]
            for _k in range(n_steps):
                yc = step(yc, h, kv)
            y[rr, cc] = yc
        else:
            if r % wp.static(pr) == 0 and c % wp.static(pw) == 0:
                m = fixed_loop(r, c, kv, h, n_steps, y)
                rows = y.shape[0]
                cols = y.shape[1]
                for l in range(wp.static(L)):
                    y[wp.min(r + wp.static(l // pw), rows - 1), wp.min(c + wp.static(l % pw), cols - 1)] = vec(
                        m[0, l], m[1, l], m[2, l], m[3, l])

    return fixed_advance
