"""The arithmetic floor: operations per step counted from the kernel, over measured peak rates.

:func:`count_step_ops` reads the C++/CUDA source Warp generated for a compiled kernel
(Warp's kernel cache) and counts, in the integrator's step function and everything it
calls, the floating-point operations each line performs (``wp::add``/``sub``/``mul``
× the vector width of the result, ``wp::div``, native ``sincos`` calls).  One RK4 step
of one pendulum is one call of that function.

:func:`measure_peaks` times Warp micro-kernels on a device: eight independent
multiply–add chains of 8-vectors (flop/s), eight independent division chains of 8-vectors
(div/s; vectorisable like the lanes' divisions), eight independent native sincos chains (sincos/s), with the same compiler
options as the map kernels (CUDA fast math on or off; on the CPU, one launch per core
at once, ``-march=native``).

The floor of a step is ``flops / peak_flops + divs / peak_div + sincos / peak_sincos``
seconds: what the step would cost if each kind of operation ran at its own measured
peak and nothing else (memory, branches, selects, integer work, idle lanes) cost
anything.  ``achieved = floor / measured time`` is the fraction of that limit reached.
"""

from __future__ import annotations

import functools
import glob
import os
import re
import threading
import time
from collections import Counter

import numpy as np
import warp as wp

from ..kernels.flip import LANE_CPU_FLAGS
from ..kernels.models import sincos_native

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


@functools.lru_cache(maxsize=None)
def _peak_kernels(scalar, fast_math: bool):
    v8 = wp.types.vector(8, scalar)
    opts = {"cpu_compiler_flags": LANE_CPU_FLAGS}
    if fast_math:
        opts["fast_math"] = True

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_fma(n: int, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        av = v8(a)
        bv = v8(b)
        x0 = v8(scalar(i) * scalar(1e-9))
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
        out[i] = s[0] + s[7]

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_div(n: int, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        av = v8(a)
        bv = v8(b)
        x0 = v8(scalar(1.0) + scalar(i) * scalar(1e-9))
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
        out[i] = s[0] + s[7]

    @wp.kernel(enable_backward=False, module="unique", module_options=opts)
    def peak_sincos(n: int, a: scalar, b: scalar, out: wp.array(dtype=scalar)):
        i = wp.tid()
        x0 = scalar(i) * scalar(1e-9)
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


def measure_peaks(device: str, precision: str, fast_math: bool = False, target_s: float = 0.1, repeats: int = 5) -> dict:
    """Measured peak rates on ``device``: ``{"flops": …/s, "div": …/s, "sincos": …/s}``
    (best of ``repeats``), with the thread counts used."""
    scalar = wp.float32 if precision == "float32" else wp.float64
    dev = wp.get_device(device)
    if dev.is_cuda:
        threads = int(getattr(dev, "sm_count", 0) or 108) * 2048 * 2
        launches = 1
    else:
        threads = 64
        launches = os.cpu_count() or 1
    out = {"threads": threads * launches}
    for what, (kern, per_iter) in _peak_kernels(scalar, fast_math).items():
        kern.module.load(dev)
        bufs = [wp.zeros(threads, dtype=scalar, device=device) for _ in range(launches)]

        def run(n):
            def one(buf):
                wp.launch(kern, dim=threads, inputs=[int(n), scalar(0.999), scalar(0.001), buf], device=device)

            if launches == 1:
                one(bufs[0])
            else:
                ts = [threading.Thread(target=one, args=(b,)) for b in bufs]
                for t in ts:
                    t.start()
                for t in ts:
                    t.join()
            wp.synchronize_device(device)

        n = 16
        while True:
            t0 = time.perf_counter()
            run(n)
            dt = time.perf_counter() - t0
            if dt > target_s or n > 1 << 24:
                break
            n *= 4
        best = 0.0
        for _ in range(repeats):
            t0 = time.perf_counter()
            run(n)
            dt = time.perf_counter() - t0
            best = max(best, threads * launches * n * per_iter / dt)
        out[what] = best
        np.asarray(bufs[0].numpy())  # results are used: nothing was optimised away
    return out


def floor(ops: dict, peaks: dict) -> dict:
    """Seconds per pendulum-step at the measured peaks, split by kind, and its inverse."""
    parts = {
        "flops": ops["flops"] / peaks["flops"],
        "div": ops["div"] / peaks["div"],
        "sincos": ops["sincos"] / peaks["sincos"] if ops["sincos"] else 0.0,
    }
    total = sum(parts.values())
    return {"seconds_per_step": total, "parts_s": parts, "steps_per_s": 1.0 / total if total > 0 else float("inf")}
