"""The arithmetic floor: operations per step counted from the kernel, over peak rates.

``python -m tools.lab.floor [--device cpu] [--precision float32,float64] [--quick]``
measures the peaks, counts the default rk4 fixed-length kernel's operations, times that
kernel on a grid and prints how close it comes to the floor (docs/cpu-peak.md).

:func:`count_step_ops` reads the C++/CUDA source Warp generated for a compiled kernel
(Warp's kernel cache) and counts, in the integrator's step function and everything it
calls, the floating-point operations each line performs (``wp::add``/``sub``/``mul``
× the vector width of the result, ``wp::div``, native ``sincos`` calls).  One RK4 step
of one pendulum is one call of that function.

:func:`measure_peaks` times micro-kernels.  CUDA: per thread eight independent chains
of 8-vectors (multiply–add, division, native sincos), lanes distinct and all summed so
that the compiler can merge or drop none.  CPU: kernels in the lane kernels' shape, a
(12 chains × one register of lanes) matrix in an out-of-line loop, compiled with
:func:`peak_cpu_flags` (FMA contraction, full-width vectors); their hot loops are
counted in the object code (:mod:`.objcode`: the FMA loop is 12 FMAs of 512-bit
registers on an AVX-512 CPU), one launch per logical CPU at once and one alone; the
clock is measured with one dependent FMA chain.  :func:`theoretical_cpu_peak` gives
cores × FMA pipes × lanes × 2 flop × clock beside it (docs/cpu-peak.md).

The floor of a step is the largest of ``flops / peak_flops``, ``divs / peak_div`` and
``sincos / peak_sincos`` seconds (each alone a lower bound: that kind of operation at
its own peak and nothing else — memory, selects, integer work, idle lanes — costing
anything); the flop rate is the higher of the measured and theoretical peak.
``achieved = floor / measured time`` is the fraction of that limit reached;
:func:`code_check` shows from the object code that it cannot exceed 100 %.
"""

import functools
import glob
import os
import re
import subprocess
import threading
import time
from collections import Counter
from typing import Any

import numpy as np
import warp as wp

from dpwarp.kernels.models import sincos_native

_FUNC = re.compile(r"^static (?:CUDA_CALLABLE )?(?:WP_FORCEINLINE |WP_NOINLINE |inline )*(.+?)\s+(\w+)\(")
_DECL = re.compile(r"^\s+(?:const\s+)?(wp::[\w:]+(?:<[^>]*>)?)\s+(var_\w+)\s*[;=]")
_PARAM = re.compile(r"^\s+(wp::[\w:]+(?:<[^>]*>)?)\s*&?\s+(var_\w+)[,)]")
_OP = re.compile(r"(var_\w+) = wp::(add|sub|mul|div|neg|sin|cos|where)\(")
_CALL = re.compile(r"(?:var_\w+ = )?(\w+)\(")
FLOP_OPS = ("add", "sub", "mul")


def _width(t: str) -> int:
    m = re.match(r"wp::vec_t<(\d+),", t)
    if m:
        return int(m.group(1))
    m = re.match(r"wp::mat_t<(\d+),\s*(\d+),", t)
    if m:
        return int(m.group(1)) * int(m.group(2))
    return 1


def parse_functions(source: str) -> dict[str, dict]:
    """``{name: {"ops": Counter, "calls": Counter}}`` for every forward function of a
    Warp-generated source file (adjoints skipped)."""
    funcs: dict[str, dict] = {}
    lines = source.splitlines()
    i = 0
    while i < len(lines):
        m = _FUNC.match(lines[i])
        if not m or m.group(2).startswith("adj_"):
            i += 1
            continue
        name = m.group(2)
        widths: dict[str, int] = {}
        body = []
        j = i
        while j < len(lines) and not lines[j].startswith("{"):
            pm = _PARAM.match(lines[j])
            if pm:
                widths[pm.group(2)] = _width(pm.group(1))
            j += 1
        j += 1
        while j < len(lines) and not lines[j].startswith("}"):
            body.append(lines[j])
            j += 1
        ops: Counter = Counter()
        calls: Counter = Counter()
        for ln in body:
            dm = _DECL.match(ln)
            if dm:
                widths[dm.group(2)] = _width(dm.group(1))
                continue
            om = _OP.search(ln)
            if om:
                ops[om.group(2)] += widths.get(om.group(1), 1)
                continue
            s = ln.strip()
            if s.startswith("//"):
                continue
            cm = _CALL.search(s)
            if cm and not s.startswith("wp::") and "wp::" not in s.split("(")[0]:
                calls[cm.group(1)] += 1
        funcs[name] = {"ops": ops, "calls": calls}
        i = j
    return funcs


def total_ops(funcs: dict, name: str, _seen=None) -> Counter:
    """Operations of ``name`` and of everything it calls (a call of a native sincos
    counts as one ``sincos``)."""
    f = funcs[name]
    out = Counter(f["ops"])
    for callee, n in f["calls"].items():
        if callee.startswith("sincos_native"):
            out["sincos"] += n
        elif callee in funcs and callee != name:
            for k, v in total_ops(funcs, callee).items():
                out[k] += n * v
    return out


def kernel_source(kernel) -> str | None:
    """The generated source (.cu or .cpp) of a loaded kernel's module, from Warp's cache."""
    mid = kernel.module.get_module_identifier()
    for ext in ("cu", "cpp"):
        for path in glob.glob(os.path.join(wp.config.kernel_cache_dir, mid, f"*.{ext}")):
            with open(path, encoding="utf-8") as f:
                return f.read()
    return None


def count_step_ops(kernel, trig: str) -> dict | None:
    """Operations per pendulum-step of ``kernel``'s integrator step built with ``trig``
    (``native`` or ``poly``): ``{"flops", "div", "sincos", "select", "detail"}``, or None
    when the source is not in the cache."""
    src = kernel_source(kernel)
    if src is None:
        return None
    funcs = parse_functions(src)
    want = "sincos_native" if trig == "native" else "sincos_poly"
    for name in funcs:
        if "_rk_step" not in name and "_legendre_step" not in name:
            continue
        reach = _reachable(funcs, name)
        if any(r.startswith(want) for r in reach):
            ops = total_ops(funcs, name)
            return {
                "function": name,
                "flops": int(sum(ops[k] for k in FLOP_OPS)),
                "div": int(ops["div"]),
                "sincos": int(ops["sincos"] + max(ops["sin"], ops["cos"])),
                "select": int(ops["where"]),
                "detail": {k: int(v) for k, v in sorted(ops.items())},
            }
    return None


def _reachable(funcs, name, seen=None):
    seen = set() if seen is None else seen
    for callee in funcs.get(name, {"calls": {}})["calls"]:
        if callee not in seen:
            seen.add(callee)
            if callee in funcs:
                _reachable(funcs, callee, seen)
    return seen


# ------------------------------------------------------------------------------ peaks

# Two FMA pipes per core: every x86-64 core with FMA since Haswell (AVX2) and every
# AVX-512 Xeon core since Skylake-SP Gold/Platinum (ports 0+1 fused and port 5); Intel
# optimisation reference manual, uops.info.  The bench also measures what one core does
# (``fma_per_cycle_one_core``) and prints it beside this number.
FMA_PORTS = 2
# Latency of a dependent FMA on the same cores (4 cycles: Skylake through Granite Rapids,
# Zen 2–5): one dependent chain runs at clock / 4, which is how the clock is measured.
FMA_LATENCY_CYCLES = 4
CPU_CHAINS = 12  # independent FMA chains: ≥ latency 4 × 2 pipes, within the 32 vector registers
CLOCK_CHAIN = 8  # dependent FMAs per pass of the clock kernel's loop


def simd_bits() -> int:
    """Widest vector register of this CPU for floating-point arithmetic (x86-64 flags)."""
    flags = _cpuinfo_field("flags").split()
    if "avx512f" in flags:
        return 512
    if "avx2" in flags or "avx" in flags:
        return 256
    return 128


def peak_cpu_flags(bits: int | None = None) -> str:
    """Flags of the CPU peak kernels: the lanes' flags, contraction of a·b + c into FMA,
    and vectors as wide as the registers (clang prefers 256 bits on AVX-512 parts)."""
    return f"-march=native -mllvm=-slp-schedule-budget=1000000 -ffp-contract=fast -mprefer-vector-width={bits or simd_bits()}"


def _cpuinfo_field(name: str, cpu: int | None = None) -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            blocks = f.read().split("\n\n")
    except OSError:
        return ""
    for b in blocks:
        fields = dict((k.strip(), v.strip()) for k, _, v in (ln.partition(":") for ln in b.splitlines()))
        if cpu is None or fields.get("processor") == str(cpu):
            if name in fields:
                return fields[name]
    return ""


def physical_cores() -> tuple[int, int]:
    """(physical cores, logical CPUs) this process may run on, from /proc/cpuinfo's
    (physical id, core id) pairs; a core with two hyperthreads counts once."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    ids = {(_cpuinfo_field("physical id", c), _cpuinfo_field("core id", c)) for c in cpus}
    if ("", "") in ids:  # no topology in /proc/cpuinfo: count logical CPUs
        return len(cpus), len(cpus)
    return len(ids), len(cpus)


@functools.lru_cache(maxsize=None)
def _cpu_peak_kernels(scalar, bits: int):
    """CPU micro-kernels in the lane kernels' shape: a (chains, lanes) matrix updated
    component by component in an out-of-line ``while`` loop, lanes = one register."""
    W = bits // (8 * wp.types.type_size_in_bytes(scalar))
    C = CPU_CHAINS
    mat = wp.types.matrix((C, W), scalar)
    opts = {"cpu_compiler_flags": peak_cpu_flags(bits)}

    @wp.func(inline=False)
    def fma_chains(i: int, n: wp.int32, a: Any, b: Any):
        m = mat()
        for c in range(wp.static(C)):
            for l in range(wp.static(W)):  # distinct lanes: nothing for the compiler to merge
                m[c, l] = scalar(i) * scalar(1e-9) + scalar(wp.static(c * W + l)) * scalar(1e-6)
        k = wp.int32(0)
        while k < n:
            for c in range(wp.static(C)):
                for l in range(wp.static(W)):
                    m[c, l] = m[c, l] * a + b
            k += 1
        return m

    @wp.func(inline=False)
    def div_chains(i: int, n: wp.int32, a: Any, b: Any):
        m = mat()
        for c in range(wp.static(C)):
            for l in range(wp.static(W)):
                m[c, l] = scalar(1.0) + scalar(i) * scalar(1e-9) + scalar(wp.static(c * W + l)) * scalar(1e-6)
        k = wp.int32(0)
        while k < n:  # x → a/x → x: stays finite, only divisions
            for c in range(wp.static(C)):
                for l in range(wp.static(W)):
                    m[c, l] = a / m[c, l]
            k += 1
        return m

    @wp.func(inline=False)
    def dependent_chain(i: int, n: wp.int32, a: Any, b: Any):
        x = scalar(i) * scalar(1e-9)
        k = wp.int32(0)
        while k < n:
            for _j in range(wp.static(CLOCK_CHAIN)):
                x = x * a + b
            k += 1
        return x

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def cpu_peak_fma(n: wp.int32, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        m = fma_chains(i, n, a, b)
        acc = scalar(0.0)
        for c in range(wp.static(C)):
            for l in range(wp.static(W)):
                acc += m[c, l]
        out[i] = acc

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def cpu_peak_div(n: wp.int32, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        m = div_chains(i, n, a, b)
        acc = scalar(0.0)
        for c in range(wp.static(C)):
            for l in range(wp.static(W)):
                acc += m[c, l]
        out[i] = acc

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def cpu_clock(n: wp.int32, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        out[i] = dependent_chain(i, n, a, b)

    # (kernel, operations per loop pass, what an operation is)
    return {"flops": (cpu_peak_fma, 2 * C * W), "div": (cpu_peak_div, C * W), "clock": (cpu_clock, CLOCK_CHAIN)}


@functools.lru_cache(maxsize=None)
def _peak_kernels(scalar, fast_math: bool):
    """Per-thread micro-kernels (CUDA; the native sincos one also on the CPU): eight
    independent chains of 8-vectors with distinct lanes and a sum over every lane, so that
    no chain or lane can be merged or dropped by the compiler."""
    v8 = wp.types.vector(8, scalar)
    opts = {"cpu_compiler_flags": peak_cpu_flags()} if wp.is_cpu_available() else {}
    if fast_math:
        opts["fast_math"] = True

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_fma(n: int, lanes: v8, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        av = v8(a)
        bv = v8(b)
        x0 = lanes + v8(scalar(i) * scalar(1e-9))
        x1 = x0 + bv
        x2 = x1 + bv
        x3 = x2 + bv
        x4 = x3 + bv
        x5 = x4 + bv
        x6 = x5 + bv
        x7 = x6 + bv
        for _k in range(n):
            x0 = wp.cw_mul(x0, av) + bv
            x1 = wp.cw_mul(x1, av) + bv
            x2 = wp.cw_mul(x2, av) + bv
            x3 = wp.cw_mul(x3, av) + bv
            x4 = wp.cw_mul(x4, av) + bv
            x5 = wp.cw_mul(x5, av) + bv
            x6 = wp.cw_mul(x6, av) + bv
            x7 = wp.cw_mul(x7, av) + bv
        s = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7
        out[i] = wp.dot(s, v8(scalar(1.0)))

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_div(n: int, lanes: v8, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        bv = v8(b)
        x0 = v8(scalar(1.0)) + lanes + v8(scalar(i) * scalar(1e-9))
        x1 = x0 + bv
        x2 = x1 + bv
        x3 = x2 + bv
        x4 = x3 + bv
        x5 = x4 + bv
        x6 = x5 + bv
        x7 = x6 + bv
        for _k in range(n):
            x0 = a / (x0 + bv)
            x1 = a / (x1 + bv)
            x2 = a / (x2 + bv)
            x3 = a / (x3 + bv)
            x4 = a / (x4 + bv)
            x5 = a / (x5 + bv)
            x6 = a / (x6 + bv)
            x7 = a / (x7 + bv)
        s = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7
        out[i] = wp.dot(s, v8(scalar(1.0)))

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_sincos(n: int, lanes: v8, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        x0 = scalar(i) * scalar(1e-9) + lanes[0]
        x1 = x0 + b
        x2 = x1 + b
        x3 = x2 + b
        x4 = x3 + b
        x5 = x4 + b
        x6 = x5 + b
        x7 = x6 + b
        for _k in range(n):
            x0 = sincos_native(x0)[0] + b
            x1 = sincos_native(x1)[0] + b
            x2 = sincos_native(x2)[0] + b
            x3 = sincos_native(x3)[0] + b
            x4 = sincos_native(x4)[0] + b
            x5 = sincos_native(x5)[0] + b
            x6 = sincos_native(x6)[0] + b
            x7 = sincos_native(x7)[0] + b
        out[i] = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7

    return {"flops": (peak_fma, 128), "div": (peak_div, 64), "sincos": (peak_sincos, 8)}


def _best_rate(launch, work_per_n: float, launches: int, target_s: float, repeats: int, device: str, cpu_time: bool = False) -> float:
    """Best of ``repeats`` of ``launches`` concurrent launches (one OS thread each: Warp's
    CPU launches run in the calling thread and release the GIL), with n grown until one
    run takes ``target_s``.  ``cpu_time``: each launch is timed by its thread's CPU time
    (``time.thread_time``), so that time the thread spent descheduled for other processes
    on a shared machine does not count; two hyperthreads of one core still share its
    pipes while both run, so the rate of two launches still tells them from two cores."""
    clock = time.thread_time if cpu_time else time.perf_counter

    def run(n):
        took = [0.0] * launches

        def one(j):
            t0 = clock()
            launch(j, n)
            if cpu_time:
                took[j] = clock() - t0

        t0 = time.perf_counter()
        if launches == 1:
            one(0)
        else:
            ts = [threading.Thread(target=one, args=(j,)) for j in range(launches)]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
        wp.synchronize_device(device)
        wall = time.perf_counter() - t0
        rate = sum(n * work_per_n / t for t in took if t > 0) if cpu_time else launches * n * work_per_n / wall
        return wall, rate

    n = 16
    run(n)  # warm-up: a kernel's first launch is slow enough to end the calibration at once
    while True:
        wall, _ = run(n)
        if wall > target_s or n > 1 << 24:
            break
        n *= 4
    return max(run(n)[1] for _ in range(repeats))


def _lane_offsets(scalar):
    return wp.types.vector(8, scalar)(*[scalar(j * 1e-3) for j in range(8)])


def measure_peaks(device: str, precision: str, fast_math: bool = False, target_s: float = 0.1, repeats: int = 5) -> dict:
    """Measured peak rates on ``device``: ``{"flops": …/s, "div": …/s, "sincos": …/s}``
    (best of ``repeats``), with the thread counts used.  On the CPU also the clock, the
    peak of one core, the theoretical FMA peak with its factors (:func:`theoretical_cpu_peak`)
    and the counted hot loop of each micro-kernel (:mod:`objcode`)."""
    scalar = wp.float32 if precision == "float32" else wp.float64
    dev = wp.get_device(device)
    if dev.is_cuda:
        threads = int(getattr(dev, "sm_count", 0) or 108) * 2048 * 2
        out = {"threads": threads}
        lanes = _lane_offsets(scalar)
        for what, (kern, per_iter) in _peak_kernels(scalar, fast_math).items():
            kern.module.load(dev)
            buf = wp.zeros(threads, dtype=scalar, device=device)

            def launch(_j, n, kern=kern, buf=buf):
                wp.launch(kern, dim=threads, inputs=[int(n), lanes, scalar(0.999), scalar(0.001), buf], device=device)

            out[what] = _best_rate(launch, threads * per_iter, 1, target_s, repeats, device)
            np.asarray(buf.numpy())  # results are used: nothing was optimised away
        return out
    return _measure_cpu_peaks(device, scalar, target_s, repeats)


def _measure_cpu_peaks(device: str, scalar, target_s: float, repeats: int) -> dict:
    from . import objcode

    dev = wp.get_device(device)
    bits = simd_bits()
    cores, logical = physical_cores()
    threads = 4  # per launch: a CPU launch runs its threads one after another on one OS thread
    bufs = [wp.zeros(threads, dtype=scalar, device=device) for _ in range(logical)]
    out = {"threads": threads * logical, "cores": cores, "logical_cpus": logical, "simd_bits": bits, "cpu_flags": peak_cpu_flags(bits)}
    code = {}
    for what, (kern, per_pass) in _cpu_peak_kernels(scalar, bits).items():
        kern.module.load(dev)
        try:
            code[what] = objcode.kernel_hot_loop(kern)
        except (objcode.ObjdumpMissing, OSError, subprocess.CalledProcessError):
            code[what] = None
        # x → 0.999·x + 0.001 (FMA, clock) and x → 1.0001 / x (division) stay finite for any n
        a, b = (scalar(1.0001), scalar(0.0)) if what == "div" else (scalar(0.999), scalar(0.001))

        def launch(j, n, kern=kern, a=a, b=b):
            wp.launch(kern, dim=threads, inputs=[int(n), a, b, bufs[j]], device=device)

        one = _best_rate(launch, threads * per_pass, 1, target_s, repeats, device, cpu_time=True)
        if what == "clock":
            out["clock_hz"] = one * FMA_LATENCY_CYCLES
        else:
            out[what] = _best_rate(launch, threads * per_pass, logical, target_s, repeats, device, cpu_time=True)
            out[f"{what}_one_core"] = one
        np.asarray(bufs[0].numpy())  # results are used: nothing was optimised away
    sincos = _peak_kernels(scalar, False)["sincos"][0]
    sincos.module.load(dev)
    lanes = _lane_offsets(scalar)

    def launch_sincos(j, n):
        wp.launch(sincos, dim=threads, inputs=[int(n), lanes, scalar(0.999), scalar(0.001), bufs[j]], device=device)

    out["sincos"] = _best_rate(launch_sincos, threads * 8, logical, target_s, repeats, device, cpu_time=True)
    out["code"] = code
    th = theoretical_cpu_peak(scalar, out["clock_hz"], bits, cores)
    out["theoretical"] = th
    out["theoretical_flops"] = th["flops"]
    # what one core reached, in FMAs of full-width registers per cycle (the pipes, measured)
    out["fma_per_cycle_one_core"] = out["flops_one_core"] / (2 * th["lanes"] * out["clock_hz"])
    out["core_scaling"] = out["flops"] / out["flops_one_core"]  # ~2 for two cores, ~1 for two hyperthreads of one
    return out


def theoretical_cpu_peak(scalar, clock_hz: float, bits: int | None = None, cores: int | None = None) -> dict:
    """cores × FMA pipes × lanes × 2 flop × clock, each factor with where it came from."""
    bits = bits or simd_bits()
    cores = cores or physical_cores()[0]
    lanes = bits // (8 * wp.types.type_size_in_bytes(scalar))
    nominal = _cpuinfo_field("cpu MHz")
    return {
        "flops": cores * FMA_PORTS * lanes * 2 * clock_hz,
        "cores": cores,
        "fma_ports": FMA_PORTS,
        "lanes": lanes,
        "clock_hz": clock_hz,
        "sources": {
            "cores": "/proc/cpuinfo: distinct (physical id, core id) of the CPUs this process may use",
            "fma_ports": "two FMA pipes per x86-64 core (Haswell+/Skylake-SP+ AVX-512 Xeon, Zen); see fma_per_cycle_one_core",
            "lanes": f"{bits}-bit registers (/proc/cpuinfo flags) / {8 * wp.types.type_size_in_bytes(scalar)}-bit {scalar.__name__}",
            "clock_hz": f"measured: one dependent FMA chain on one core × {FMA_LATENCY_CYCLES}-cycle FMA latency"
                        + (f" (nominal {float(nominal) / 1e3:.2f} GHz in /proc/cpuinfo)" if nominal else ""),
        },
    }


def code_check(lane_loop: dict, flops_per_step: int, lanes: int, peak_loop: dict) -> dict:
    """Count-based sanity check of the floor: per floating-point arithmetic instruction of
    its hot loop, the lane kernel is credited ``flops_per_step × lanes / arith`` flops (its
    counted flops); the peak kernel performs ``flop_capacity / arith`` (every instruction an
    FMA of the widest register: the most any instruction does).  Credited ≤ peak means the
    counted flops fit in the instructions the compiler emitted at the peak's rate per
    instruction, so ``floor ≤ time`` and achieved ≤ 100 % hold whatever the load."""
    credited = flops_per_step * lanes / lane_loop["arith"]
    peak = peak_loop["flop_capacity"] / peak_loop["arith"]
    return {"credited_flops_per_arith": credited, "peak_flops_per_arith": peak, "ok": credited <= peak,
            "lane_loop_flop_capacity_per_step": lane_loop["flop_capacity"] / lanes}


def floor(ops: dict, peaks: dict) -> dict:
    """Seconds per pendulum-step at the peaks, split by kind, and its inverse.

    Each part alone is a lower bound of the step time (that kind of operation at its own
    peak, nothing else costing anything); the floor is the largest part, since the
    divider and the FMA pipes work side by side.  ``serial_seconds_per_step`` is their
    sum (no overlap at all).  The flop rate used is the higher of the measured and the
    theoretical peak (CPU), so that no run can beat the floor."""
    rate = max(peaks["flops"], peaks.get("theoretical_flops") or 0.0)
    parts = {
        "flops": ops["flops"] / rate,
        "div": ops["div"] / peaks["div"],
        "sincos": ops["sincos"] / peaks["sincos"] if ops["sincos"] else 0.0,
    }
    bound = max(parts.values())
    return {"seconds_per_step": bound, "serial_seconds_per_step": sum(parts.values()), "parts_s": parts,
            "flops_rate": rate, "steps_per_s": 1.0 / bound if bound > 0 else float("inf")}


# ------------------------------------------------------------------------------ the tool


def kernel_lanes(prec: str) -> int:
    """Pixels per CPU thread of the default rk4 kernel in ``prec``."""
    from dpwarp.flipmap import SCALARS
    from dpwarp.kernels.options import KernelOptions
    from dpwarp.kernels.solvers import SOLVERS

    return KernelOptions().resolved(SOLVERS["rk4"], SCALARS[prec]).lanes


def kernel_rate(device: str, precision: str, fast_math: bool, res: int, repeats: int, target_s: float) -> float:
    """Pendulum-steps/s of the default rk4 fixed-length kernel launched on a res² grid (the
    benchmark's ``dpwarp-kernel`` row: median of ``repeats`` after a warm-up)."""
    from dpwarp.bench import baselines, timing
    from dpwarp.bench.runner import grid_states
    from dpwarp.flipmap import pendulum_params
    from dpwarp.kernels.models import MODELS
    from dpwarp.params import RunParams

    params = RunParams(model="rod")
    coeffs = MODELS["rod"].host_coefficients(*params.physical_constants())
    impl = baselines.DpwarpKernelImpl(device, precision, fast_math, 0.01, coeffs, model="rod",
                                      params=pendulum_params(params))
    impl.load(grid_states(res), (res, res))
    steps = timing.calibrate(impl.run, target_s, start=4)
    st = timing.repeat(lambda: impl.run(steps), repeats)
    return res * res * steps / st["median_s"]


def measure_floor(device: str, precision: str, fast_math: bool = False, res: int = 256, repeats: int = 3,
                  quick: bool = False) -> dict:
    """Peaks, operation count, floor and the kernel's measured rate of one (device, precision)."""
    from dpwarp.flipmap import SCALARS
    from dpwarp.kernels.fixed import make_fixed_kernel
    from dpwarp.kernels.solvers import SOLVERS
    from dpwarp.kernels.models import MODELS

    pk = measure_peaks(device, precision, fast_math, target_s=0.02 if quick else 0.1)
    trig = "native" if device.startswith("cuda") else "poly"
    k = make_fixed_kernel(MODELS["rod"], SOLVERS["rk4"], SCALARS[precision], device=device, fast_math=fast_math)
    k.module.load(wp.get_device(device))
    measured = kernel_rate(device, precision, fast_math, res, repeats, 0.05 if quick else 1.0)
    ops = count_step_ops(k, trig)
    if ops is None:
        raise RuntimeError("the kernel's generated source is not in Warp's kernel cache")
    fl = floor(ops, pk)
    rec = dict(device=device, precision=precision, fast_math=fast_math, trig=trig, ops_per_step=ops, peaks=pk, **fl,
               res=res, measured_steps_per_s=measured, achieved=measured / fl["steps_per_s"])
    if not device.startswith("cuda"):
        from . import objcode

        lanes = kernel_lanes(precision)
        rec["fma_limit_fraction"] = measured * ops["flops"] / pk["theoretical_flops"]
        try:
            loop = objcode.kernel_hot_loop(k)
        except (objcode.ObjdumpMissing, OSError, subprocess.CalledProcessError) as e:
            rec["object_code"] = f"not counted: {e}"
        else:
            rec["kernel_code"] = dict(loop or {}, lanes=lanes, arith_per_step=(loop["arith"] / lanes) if loop else None)
            if loop and pk["code"].get("flops"):
                rec["code_check"] = code_check(loop, ops["flops"], lanes, pk["code"]["flops"])
    return rec


def _bits(widths: dict) -> list[int]:
    """Register widths of a counted loop, ascending (JSON keys are strings)."""
    return sorted(int(b) for b in widths)


def lines(rec: dict) -> list[str]:
    """The peak and floor lines of one record."""
    p, tag = rec["peaks"], rec["precision"] + ("+fast" if rec["fast_math"] else "")
    th, code = p.get("theoretical"), (p.get("code") or {}).get("flops") or {}
    out = [f"peak  {rec['device']:7s} {tag:12s} measured {p['flops'] / 1e9:8.1f} Gflop/s"
           + (f", theoretical {th['flops'] / 1e9:.1f} = {th['cores']} cores x {th['fma_ports']} FMA x {th['lanes']} lanes x 2 x "
              f"{th['clock_hz'] / 1e9:.2f} GHz ({p['flops'] / th['flops']:.0%}); one core {p['fma_per_cycle_one_core']:.2f} "
              f"FMA/cycle, {p['cores']} cores {p['core_scaling']:.2f}x; peak loop {code.get('fma', '?')} FMA "
              f"{_bits(code.get('widths_bits', {}))} bit" if th else "")]
    ops, kc = rec["ops_per_step"], rec.get("kernel_code")
    out.append(f"floor {rec['device']:7s} {tag:12s} {ops['flops']} flop + {ops['div']} div + {ops['sincos']} sincos/step: "
               f"limit {rec['steps_per_s'] / 1e6:.1f} Msteps/s, kernel {rec['measured_steps_per_s'] / 1e6:.1f} Msteps/s "
               f"({rec['res']}², wall clock), achieved {rec['achieved']:.0%}"
               + (f", FMA limit {rec['fma_limit_fraction']:.0%}" if rec.get("fma_limit_fraction") else "")
               + (f"; kernel loop {kc['arith']} arith ({kc['fma']} FMA, {_bits(kc['widths_bits'])} bit) per {kc['lanes']} lanes"
                  if kc else ""))
    return out


def main(argv=None) -> int:
    import argparse
    import json
    import sys

    from dpwarp import devices

    ap = argparse.ArgumentParser(prog="tools.lab.floor", description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu", help="cpu or cuda:N (default cpu)")
    ap.add_argument("--precision", default="float32,float64", help="comma list (default %(default)s)")
    ap.add_argument("--fast-math", action="store_true", help="also measure with fast math (CUDA --use_fast_math)")
    ap.add_argument("--res", type=int, default=256, help="grid the kernel is timed on (default %(default)s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="short calibration runs (seconds)")
    ap.add_argument("--json", default=None, help="also write the records to this file")
    a = ap.parse_args(argv)
    devices.init()
    recs = []
    try:
        for prec in a.precision.split(","):
            for fast in (False, True) if a.fast_math else (False,):
                recs.append(measure_floor(a.device, prec.strip(), fast, a.res, a.repeats, a.quick))
                print("\n".join(lines(recs[-1])), flush=True)
        if a.json:
            with open(a.json, "w", encoding="utf-8") as f:
                json.dump(recs, f, indent=1, default=float)
    except (RuntimeError, ValueError, KeyError, OSError) as e:
        print(f"tools.lab.floor: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
