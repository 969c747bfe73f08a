"""How a map kernel is built: :class:`KernelOptions` (layout, lanes, sin/cos, fast maths, refill,
register cap), the compiler flags they imply, and the device kind (a compile-time switch:
each module holds only its own device's code).

Kernel options change no bit of a pixel's arithmetic except the last bits of sin/cos
(``trig``) and of ``fast_math``.
"""

import dataclasses
import os

import warp as wp

# The lane kernels keep the host's features and LLVM's default SLP depth (Warp's default
# -slp-recursion-max-depth=4 left the lanes unpacked, 5× slower) and raise the SLP budget
# (the default left dopri5's flip lanes scalar, 4× slower): tools/NOTEBOOK.md, CPU kernels.
LANE_CPU_FLAGS = "-march=native -mllvm=-slp-schedule-budget=1000000"

# ``fast_math`` on the CPU, float64 only: FMA contraction with 512-bit vectors (Warp writes one
# C++ statement per operation, which clang's default contraction never fuses); an FMA rounds
# once where a·b + c rounds twice, so the last bits change.  1.5-2× in float64; the float32
# lanes ran 3× slower with it, and contraction without 512-bit vectors 3× slower (docs/cpu-peak.md).
FAST_CPU_FLAGS = "-ffp-contract=fast -mprefer-vector-width=512"

LAYOUTS = ("patch", "rows")
TRIGS = ("auto", "native", "poly")
DEVICE_KINDS = ("cpu", "cuda")


def cpu_lanes_setting() -> int | None:
    """``$DPWARP_CPU_LANES``: pixels per CPU thread of every kernel whose caller named none
    (None, the default: the solver's, 8 or 16 SIMD lanes).  The lanes change no bit of a
    pixel's arithmetic, so maps are bitwise the same for any value; ``1`` compiles each
    kernel variant in seconds where the lane kernels take 10 s to minutes, and runs slower
    (the default test suite uses it).  ValueError for anything but 1 … 64."""
    text = os.environ.get("DPWARP_CPU_LANES", "").strip()
    if not text:
        return None
    if not text.isdigit() or not 1 <= int(text) <= 64:
        raise ValueError(f"must be a whole number from 1 to 64 (or unset), got {text!r}")
    return int(text)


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
        """Defaults filled in (``lanes``: :func:`cpu_lanes_setting`, else the solver's); on CUDA ``lanes`` is 1 and ``trig`` never ``auto``; ``cuda_registers``
        the cap or 0 (none; always 0 on the CPU).  Systems of
        ``dim`` = 8 components (tangent, twin) get at most 8 lanes by default (16 float32
        lanes of 8 components took minutes to compile; 4 float64 lanes ran ~1.5× slower
        than 8 in the horizon map, measured on the 2-core CPU)."""
        if device_kind not in DEVICE_KINDS:
            raise ValueError(f"device kind must be one of {DEVICE_KINDS}, got {device_kind!r}")
        lanes = self.lanes if self.lanes is not None else cpu_lanes_setting()
        if lanes is None:
            lanes = integrator.cpu_lanes(scalar)
            if dim > 4:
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
