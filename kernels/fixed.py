"""The fixed-length kernel: every pixel advances exactly ``n`` steps with no test and no exit, the
pure integration throughput of the maps' inner loop (the benchmark's reference, and the
video's fast grid mode)."""

import functools
from typing import Any

import warp as wp

from .layout import patch_pixel
from .models import PendulumParams
from .options import KernelOptions, device_kind, module_options
from .pixel_state import system_step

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
