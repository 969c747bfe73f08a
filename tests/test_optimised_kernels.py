"""Every speed-up of the flip kernels keeps the map: the optimised kernels against REFERENCE.

REFERENCE is the plain form (one pixel per thread in Warp's order, platform sin/cos).
Vectorised CPU lanes, the CUDA patch order and lane refill change no bit of a pixel's
arithmetic, so they must match the one-pixel form with the same sin/cos exactly, for
every map kind.  The polynomial
sin/cos differ from the platform's in the last bits: flip times then agree closely
inside the predictable horizon (chaos amplifies the difference later), and the same
pixels flip.
"""

import dataclasses

import numpy as np
import pytest
import warp as wp

from dpwarp.bench.jobs import OptionFlipTile, factory
from dpwarp.engine import run_map
from dpwarp.kernels.fixed import make_fixed_kernel
from dpwarp.kernels.layout import loop_pixel, patch_pixel
from dpwarp.kernels.options import REFERENCE, KernelOptions
from dpwarp.maps import MapOptions, compute_map
from dpwarp.kernels.models import MODELS, sincos_native, sincos_poly
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.kernels.status import Status
from dpwarp.flipmap import pendulum_params
from dpwarp.params import RunParams

REF = dataclasses.asdict(REFERENCE)
MAP = RunParams(model="rod", res=40, t_max=12.0, dt=0.01)


def flip_map(params, device, options, **kw):
    return run_map(params, factory(OptionFlipTile, options), device, **kw)


@wp.kernel
def order_kernel(rows: int, cols: int, hits: wp.array2d(dtype=wp.int32)):
    r, c = wp.tid()
    rr, cc = patch_pixel(r, c, rows, cols)
    wp.atomic_add(hits, rr, cc, 1)


@pytest.mark.parametrize("shape", [(16, 16), (33, 50), (7, 100), (100, 7), (1, 1), (48, 32), (17, 16)])
def test_patch_order_is_a_bijection(shape, device):
    hits = wp.zeros(shape, dtype=wp.int32, device=device)
    wp.launch(order_kernel, dim=shape, inputs=[shape[0], shape[1], hits], device=device)
    assert (hits.numpy() == 1).all()


def test_patch_order_gives_warps_compact_patches():
    @wp.kernel
    def where(rows: int, cols: int, out: wp.array(dtype=wp.vec2i)):
        r, c = wp.tid()
        rr, cc = patch_pixel(r, c, rows, cols)
        out[r * cols + c] = wp.vec2i(rr, cc)

    out = wp.zeros(32 * 32, dtype=wp.vec2i, device="cpu")
    wp.launch(where, dim=(32, 32), inputs=[32, 32, out], device="cpu")
    coords = out.numpy()
    for w in range(0, 32 * 32, 32):  # every warp: an 8-row × 4-column patch
        rr, cc = coords[w : w + 32, 0], coords[w : w + 32, 1]
        assert rr.max() - rr.min() == 7 and cc.max() - cc.min() == 3
    for b in range(0, 32 * 32, 256):  # every block of 256 threads: a 16 × 16 patch
        rr, cc = coords[b : b + 256, 0], coords[b : b + 256, 1]
        assert rr.max() - rr.min() == 15 and cc.max() - cc.min() == 15


def _sincos_values(fn, scalar, x, device):
    v2 = wp.types.vector(2, scalar)

    @wp.kernel(enable_backward=False, module="unique")
    def k(x: wp.array(dtype=scalar), out: wp.array(dtype=v2)):
        i = wp.tid()
        out[i] = fn(x[i])

    out = wp.zeros(len(x), dtype=v2, device=device)
    wp.launch(k, dim=len(x), inputs=[wp.array(x, dtype=scalar, device=device), out], device=device)
    return out.numpy()


@pytest.mark.parametrize("precision, tol", [("float32", 1.2e-7), ("float64", 2.5e-16)])
def test_polynomial_sincos_is_accurate_and_exactly_odd_even(precision, tol, device):
    t = np.float32 if precision == "float32" else np.float64
    scalar = wp.float32 if precision == "float32" else wp.float64
    x = np.concatenate([np.random.default_rng(1).uniform(-100.0, 100.0, 20000), np.linspace(-4, 4, 2001)]).astype(t)
    got = _sincos_values(sincos_poly, scalar, x, device)
    want = np.stack([np.sin(x.astype(np.longdouble)), np.cos(x.astype(np.longdouble))], axis=1)
    assert np.abs(got - want).max() < tol
    mirrored = _sincos_values(sincos_poly, scalar, -x, device)
    np.testing.assert_array_equal(mirrored[:, 0], -got[:, 0])
    np.testing.assert_array_equal(mirrored[:, 1], got[:, 1])
    native = _sincos_values(sincos_native, scalar, x, device)
    assert np.abs(native - want).max() < tol  # the library's, for scale: same order


def _compare(ref, opt, horizon, tol, min_agree):
    flipped_ref = ref.status == Status.FLIPPED
    early = flipped_ref & (ref.values < horizon)
    assert early.sum() >= 50
    # inside the horizon: the same pixels flip, at the same times within tol
    assert (opt.status[early] == Status.FLIPPED).all()
    assert np.abs(opt.values[early] - ref.values[early]).max() < tol
    early_opt = (opt.status == Status.FLIPPED) & (opt.values < horizon - tol)
    assert (ref.status[early_opt] == Status.FLIPPED).all()
    # the energy skip is exact, whatever the kernel
    np.testing.assert_array_equal(ref.status == Status.LOW_ENERGY, opt.status == Status.LOW_ENERGY)
    assert (ref.status == opt.status).mean() >= min_agree


@pytest.mark.parametrize("model", ["rod", "point"])
def test_optimised_flip_map_reproduces_the_reference_float64(model, device):
    """float64: flip times within 1e-9 time units up to t = 12 (the sin/cos differ by ~1 ulp)."""
    p = MAP.replace(model=model, precision="float64")
    ref = flip_map(p, device, REF)
    opt = flip_map(p, device, {})
    _compare(ref, opt, horizon=p.t_max, tol=1e-9, min_agree=1.0)
    assert ref.pendulum_steps == opt.pendulum_steps


def test_optimised_flip_map_reproduces_the_reference_float32(device):
    """float32: within 1e-3 time units up to t = 6 (beyond, single-precision chaos takes over)."""
    p = MAP.replace(precision="float32")
    ref = flip_map(p, device, REF)
    opt = flip_map(p, device, {})
    _compare(ref, opt, horizon=6.0, tol=1e-3, min_agree=0.98)


@pytest.mark.parametrize("precision", [pytest.param("float32", marks=pytest.mark.matrix), "float64"])
def test_lanes_and_pixel_order_change_no_bit(precision, device):
    """Same sin/cos, different lanes / order / tiles (partial lane groups at tile edges): identical maps."""
    p = MAP.replace(precision=precision, res=30, t_max=6.0)
    one = flip_map(p, device, {"trig": "poly", "lanes": 1, "layout": "rows"})
    own = SOLVERS["rk4"].cpu_lanes(wp.float32 if precision == "float32" else wp.float64)  # the solver's lanes
    for opts, kw in (({"trig": "poly", "lanes": own}, {}), ({"trig": "poly", "lanes": 8, "lane_rows": 1}, {"tile_size": 7}),
                     ({"trig": "poly", "refill": False}, {"tile_size": 11}),
                     ({"trig": "poly", "layout": "patch"}, {"tile_size": 13, "launch_seconds": 1e-4})):
        other = flip_map(p, device, opts, **kw)
        np.testing.assert_array_equal(one.values, other.values)
        np.testing.assert_array_equal(one.status, other.status)
        assert one.pendulum_steps == other.pendulum_steps


def test_optimised_map_is_exactly_mirror_symmetric(device):
    r = flip_map(MAP.replace(precision="float32", res=25), device, {})
    np.testing.assert_array_equal(r.values, r.values[::-1, ::-1])
    np.testing.assert_array_equal(r.status, r.status[::-1, ::-1])


def test_fixed_kernel_matches_the_reference_fixed_kernel(device):
    """The pure-throughput kernel integrates what the reference does (float64, 200 steps)."""
    res = 24
    params = RunParams(model="point")
    p = pendulum_params(params)
    rng = np.random.default_rng(3)
    y0 = np.concatenate([rng.uniform(-3, 3, (res, res, 2)), rng.uniform(-1, 1, (res, res, 2))], axis=2)
    out = []
    for opts in (REF, {}):
        k = make_fixed_kernel(MODELS["point"], SOLVERS["rk4"], wp.float64, device=device, **opts)
        y = wp.array(y0, dtype=wp.vec4d, device=device)
        wp.launch(k, dim=(res, res), inputs=[p, wp.float64(0.01), 200, y], device=device)
        out.append(y.numpy())
    assert np.abs(out[0] - out[1]).max() < 1e-9


@pytest.mark.parametrize("kind, opts", [("ftle", {}),
                                        pytest.param("horizon", dict(delta0=1e-3, tol=3e-3), marks=pytest.mark.matrix),
                                        pytest.param("energy", {}, marks=pytest.mark.matrix),
                                        pytest.param("trust", dict(trust_tol=1e-4), marks=pytest.mark.matrix)])
def test_every_map_is_the_same_with_and_without_refill_and_lanes(kind, opts, device):
    """The sensitivity maps get the same lanes and refill as the flip map: bitwise the same map
    with 8 SIMD lanes, with refill off, and with one pixel per thread (same sin/cos), cut into
    odd tiles."""
    p = RunParams(model="rod", precision="float32", res=20, t_max=4.0, dt=0.02)
    mo = MapOptions(**opts)
    base = compute_map(kind, p, mo, device, kernel=KernelOptions(trig="poly", lanes=8), tile_size=20)
    for ko, kw in ((KernelOptions(trig="poly", refill=False), {"tile_size": 9}),
                   (KernelOptions(trig="poly", lanes=1, layout="rows"), {"tile_size": 7, "launch_seconds": 1e-4})):
        other = compute_map(kind, p, mo, device, kernel=ko, **kw)
        np.testing.assert_array_equal(base.values, other.values)
        np.testing.assert_array_equal(base.status, other.status)
        assert base.pendulum_steps == other.pendulum_steps


def test_fast_math_keeps_early_flips(device):
    """Fast math keeps the early flips.  CUDA (approximate sin/cos/division, float32): within
    1e-2 time units.  CPU (FMA contraction in the float64 lanes: one rounding instead of two
    per fused operation): within 1e-9, since before t = 3 the chaos has amplified the last
    bits by far less than 1e6."""
    if device.startswith("cuda"):
        p, tol = MAP.replace(precision="float32"), 1e-2
        ref = flip_map(p, device, REF)
    else:
        p, tol = MAP, 1e-9
        ref = flip_map(p, device, {})
    fast = flip_map(p, device, {"fast_math": True})
    _compare(ref, fast, horizon=3.0, tol=tol, min_agree=0.95)
    if not device.startswith("cuda"):
        assert not np.array_equal(ref.values, fast.values, equal_nan=True)  # the flags took effect


def test_options_are_validated():
    with pytest.raises(ValueError, match="trig"):
        KernelOptions(trig="fast")
    with pytest.raises(ValueError, match="layout"):
        KernelOptions(layout="hilbert")
    with pytest.raises(ValueError, match="lanes"):
        KernelOptions(lanes=0)
    with pytest.raises(ValueError, match="lane_rows"):
        KernelOptions(lanes=8, lane_rows=3)


@pytest.mark.parametrize("integrator", ["rk4", "dop853"])
def test_refill_launches_shrink_to_the_active_pixels_and_change_no_bit(integrator, device):
    """A refilling launch with many threads gets no more threads than the pixels the last launch
    left active (so they fill whole warps); the map is bitwise the one of a single thread."""
    from dpwarp.grid import Tile
    from dpwarp.map_jobs import FlipTile

    p = RunParams(model="rod", precision="float64", res=24, t_max=6.0, dt=0.02, integrator=integrator)
    tile = Tile(0, 0, 0, 24, 24)

    def run(threads):
        job = FlipTile(p, tile, device, KernelOptions(trig="poly", lanes=1, layout="rows"))
        if threads:
            job.threads = threads
            job.state.work = wp.zeros(threads, dtype=wp.int64, device=device)
        job.start()
        launched, active = [], []
        while job.steps_done < job.n_total:
            active.append(job.step(20))
            launched.append(job.launch_threads)
            if active[-1] == 0:
                break
        return job.arrays(), launched, active

    (s0, v0, n0), _, _ = run(None)
    (s1, v1, n1), launched, active = run(500)
    np.testing.assert_array_equal(s0, s1)
    np.testing.assert_array_equal(v0, v1)
    assert n0 == n1
    assert launched[0] == 500
    assert launched[1:] == [max(1, min(500, a)) for a in active[:-1]]
    assert min(launched) < 500  # the launches did shrink


@wp.kernel
def loop_pixel_kernel(rows: int, cols: int, patch: int, out: wp.array2d(dtype=wp.int32)):
    i = wp.tid()
    r, c = loop_pixel(i, rows, cols, patch)
    out[i, 0] = r
    out[i, 1] = c


@pytest.mark.parametrize("patch", [0, 1])
@pytest.mark.parametrize("share", [0.0, 0.3, 1.0])
def test_the_refill_list_holds_the_active_pixels_in_loop_order(patch, share, device):
    """The list a refilling one-pixel launch draws from: the loop indices of the ACTIVE pixels,
    increasing, then −1 to the end (odd tile, so the patch order has a row-ordered rim)."""
    from dpwarp.kernels.layout import active_flags, active_order

    rows, cols = 37, 50
    n = rows * cols
    rng = np.random.default_rng(7)
    status = np.where(rng.random((rows, cols)) < share, int(Status.ACTIVE), int(Status.FLIPPED)).astype(np.int32)
    flags, rank, order = (wp.empty(n, dtype=wp.int32, device=device) for _ in range(3))
    wp.launch(active_flags, dim=n, inputs=[wp.array(status, device=device), patch, flags], device=device)
    wp.utils.array_scan(flags, rank, inclusive=True)
    wp.launch(active_order, dim=n, inputs=[flags, rank, order], device=device)
    rc = wp.zeros((n, 2), dtype=wp.int32, device=device)
    wp.launch(loop_pixel_kernel, dim=n, inputs=[rows, cols, patch, rc], device=device)
    rc = rc.numpy()
    want = np.flatnonzero(status[rc[:, 0], rc[:, 1]] == int(Status.ACTIVE))
    got = order.numpy()
    np.testing.assert_array_equal(got[: len(want)], want)
    assert (got[len(want):] == -1).all()
    assert len(want) == int(round(share * n)) or 0 < share < 1


def test_cuda_register_cap_is_validated_and_reaches_the_cuda_code(tmp_path):
    """``cuda_registers`` is checked; None takes the solver's cap (128 for fixed steps, none for
    the adaptive pairs), 0 none, and CPU kernels never get one; a cap is compiled into the CUDA
    kernels as ``.maxnreg`` (NVRTC, no GPU needed)."""
    from dpwarp.kernels.driver import make_map_kernels
    from dpwarp.kernels.flip import FLIP
    from dpwarp.kernels.integrators import CUDA_REGISTERS

    with pytest.raises(ValueError, match="cuda_registers"):
        KernelOptions(cuda_registers=8)
    rk4, pair = SOLVERS["rk4"], SOLVERS["dopri54"]
    cuda = KernelOptions().resolved(rk4, wp.float32, "cuda")
    assert cuda.cuda_registers == CUDA_REGISTERS == 128
    assert cuda.resolved(rk4, wp.float32, "cuda") == cuda  # resolving twice changes nothing
    assert KernelOptions().resolved(pair, wp.float32, "cuda").cuda_registers == 0
    assert KernelOptions(cuda_registers=0).resolved(rk4, wp.float32, "cuda").cuda_registers == 0
    assert KernelOptions(cuda_registers=96).resolved(pair, wp.float64, "cuda").cuda_registers == 96
    assert KernelOptions().resolved(rk4, wp.float32, "cpu").cuda_registers == 0
    ptx = {}
    for cap in (None, 0):
        k = make_map_kernels(MODELS["rod"], rk4, wp.float32, FLIP, "cuda", KernelOptions(cuda_registers=cap))
        out = tmp_path / str(cap)
        try:
            wp.compile_aot_module(k.advance.module, arch=90, module_dir=str(out), use_ptx=True)
        except Exception as e:  # noqa: BLE001 - a Warp build without NVRTC cannot make CUDA code
            pytest.skip(f"no CUDA compiler in this Warp: {e}")
        ptx[cap] = "".join(p.read_text() for p in out.glob("*.ptx"))
    assert f".maxnreg {CUDA_REGISTERS}" in ptx[None]
    assert ".maxnreg" not in ptx[0]
