"""The same RK4 on the same grid, written the ways a user might pick instead of dpwarp.

Every implementation integrates ``N`` pendulums (states (N, 4): θ1, θ2 in radians,
ω1, ω2 in radians per time unit) for a fixed number of steps of ``h`` time units,
with the coefficients ``(a, b, c, d, e)`` of :mod:`dpwarp.kernels.models`, and the
arithmetic of :func:`~dpwarp.kernels.models.two_link_rhs` (two sin/cos pairs,
difference identities, one division) and of classic RK4 (``y + (h b_i) k_i`` in
stage order).  No early exit: pure throughput.

Interface of an implementation (``Impl``): ``load(y0)`` puts float64 states (N, 4)
on its device (after one untimed warm-up step, the state is ``y0`` again), ``run(steps)`` advances them and returns after the device finished,
``state()`` gives them back as float64 (N, 4).  ``compile_s`` is the one-off
compilation time, measured on the first call and not counted in any throughput.

:func:`make` builds one by name, or raises :class:`Unavailable` with the reason
(package not installed, no CUDA device, ...): the benchmark reports it and goes on.
"""

from __future__ import annotations

import time

import numpy as np

from .cuda_source import cuda_source

IMPLS = ("dpwarp-kernel", "numpy", "torch-eager", "torch-compile", "jax-jit", "cuda-c")
"""Implementation names; ``dpwarp-kernel`` is dpwarp's fixed-length kernel launched directly."""


class Unavailable(Exception):
    """This implementation cannot run here; the message says why."""


class Impl:
    name = "?"

    def __init__(self, device: str, precision: str, fast_math: bool, h: float, coefficients):
        self.device = device
        self.precision = precision
        self.fast_math = fast_math
        self.h = h
        self.coefficients = tuple(float(c) for c in coefficients)
        self.compile_s: float | None = None
        self.n = 0

    def load(self, y0: np.ndarray) -> None:
        raise NotImplementedError

    def run(self, steps: int) -> None:
        raise NotImplementedError

    def state(self) -> np.ndarray:
        raise NotImplementedError


def _dtype(precision):
    return np.float32 if precision == "float32" else np.float64


# --------------------------------------------------------------------------- array code
# One source for NumPy, PyTorch and JAX: ``xp`` supplies sin/cos; scalars are already
# of the array's precision, so no operation promotes float32 to float64.


def _rhs(xp, y, a, b, c, d, e, one):
    t1, t2, w1, w2 = y
    s1, c1, s2, c2 = xp.sin(t1), xp.cos(t1), xp.sin(t2), xp.cos(t2)
    sd = s1 * c2 - c1 * s2
    cd = c1 * c2 + s1 * s2
    m12 = c * cd
    f1 = -c * w2 * w2 * sd - d * s1
    f2 = c * w1 * w1 * sd - e * s2
    inv_det = one / (a * b - m12 * m12)
    return (w1, w2, (b * f1 - m12 * f2) * inv_det, (a * f2 - m12 * f1) * inv_det)


def _rk4(xp, y, h, k5, one):
    t = type(h)  # float, or a NumPy scalar type: the literals keep h's precision
    h2, h3, h6 = h * t(0.5), h * t(1.0 / 3.0), h * t(1.0 / 6.0)
    k1 = _rhs(xp, y, *k5, one)
    k2 = _rhs(xp, tuple(u + h2 * v for u, v in zip(y, k1)), *k5, one)
    k3 = _rhs(xp, tuple(u + h2 * v for u, v in zip(y, k2)), *k5, one)
    k4 = _rhs(xp, tuple(u + h * v for u, v in zip(y, k3)), *k5, one)
    return tuple(u + h6 * q1 + h3 * q2 + h3 * q3 + h6 * q4 for u, q1, q2, q3, q4 in zip(y, k1, k2, k3, k4))


class NumpyImpl(Impl):
    """Vectorised NumPy on the host CPU (one core: NumPy does not thread elementwise maths).
    Compared with a CUDA device it still runs on the host: what the GPU buys over it."""

    name = "numpy"

    def __init__(self, device, precision, fast_math, h, coefficients):
        if fast_math:
            raise Unavailable("NumPy has no fast-math mode")
        super().__init__(device, precision, fast_math, h, coefficients)
        t = _dtype(precision)
        self._h = t(h)
        self._k5 = tuple(t(c) for c in self.coefficients)
        self._one = t(1.0)

    def load(self, y0):
        t = _dtype(self.precision)
        self.n = len(y0)
        self.y = tuple(np.ascontiguousarray(y0[:, i], dtype=t) for i in range(4))

    def run(self, steps):
        y = self.y
        for _ in range(steps):
            y = _rk4(np, y, self._h, self._k5, self._one)
        self.y = y

    def state(self):
        return np.stack([np.asarray(c, dtype=np.float64) for c in self.y], axis=1)


class TorchImpl(Impl):
    """PyTorch on a CUDA device: eager (one kernel per operation) or ``torch.compile``
    (TorchInductor fuses a whole step into one Triton kernel; called once per step)."""

    def __init__(self, device, precision, fast_math, h, coefficients, compiled: bool):
        if not device.startswith("cuda"):
            raise Unavailable("PyTorch baselines run on CUDA devices only")
        if fast_math:
            raise Unavailable("PyTorch has no fast-math switch for elementwise maths")
        try:
            import torch
        except ImportError as e:
            raise Unavailable(f"PyTorch not installed ({e})") from None
        if not torch.cuda.is_available():
            raise Unavailable("PyTorch sees no CUDA device")
        super().__init__(device, precision, fast_math, h, coefficients)
        self.name = "torch-compile" if compiled else "torch-eager"
        self.torch = torch
        self.dev = torch.device(device)
        self.dt = torch.float32 if precision == "float32" else torch.float64
        k5 = self.coefficients
        hh = float(h)
        one = 1.0
        if precision == "float32":  # Python scalars would be float32 in a float32 graph, but
            hh = float(np.float32(h))  # round them here as the other implementations do
            k5 = tuple(float(np.float32(c)) for c in k5)

        def step(t1, t2, w1, w2):
            return _rk4(torch, (t1, t2, w1, w2), hh, k5, one)

        self._step = step
        if compiled:
            try:
                self._step = torch.compile(step, fullgraph=True, dynamic=False)
            except Exception as e:  # noqa: BLE001 - any failure means "not available here"
                raise Unavailable(f"torch.compile failed: {e}") from None
        self._compiled = compiled

    def load(self, y0):
        t = self.torch
        self.n = len(y0)
        arr = t.as_tensor(np.ascontiguousarray(y0.T), dtype=self.dt, device=self.dev)
        self.y = tuple(arr[i].contiguous() for i in range(4))
        t0 = time.perf_counter()
        try:
            out = self._step(*self.y)  # first call compiles (compiled) or warms up (eager)
        except Exception as e:  # noqa: BLE001
            raise Unavailable(f"{self.name} failed on first call: {e}") from None
        t.cuda.synchronize(self.dev)
        if self._compiled:
            self.compile_s = time.perf_counter() - t0
        del out

    def run(self, steps):
        y = self.y
        for _ in range(steps):
            y = self._step(*y)
        self.torch.cuda.synchronize(self.dev)
        self.y = y

    def state(self):
        return np.stack([c.double().cpu().numpy() for c in self.y], axis=1)


class JaxImpl(Impl):
    """JAX: ``jit`` of ``lax.fori_loop`` over the steps (XLA fuses the step body)."""

    name = "jax-jit"

    def __init__(self, device, precision, fast_math, h, coefficients):
        if not device.startswith("cuda"):
            raise Unavailable("JAX baseline runs on CUDA devices only")
        if fast_math:
            raise Unavailable("JAX has no fast-math switch")
        try:
            import jax
        except ImportError as e:
            raise Unavailable(f"JAX not installed ({e})") from None
        try:
            gpus = jax.devices("gpu")
        except RuntimeError as e:
            raise Unavailable(f"JAX has no GPU backend ({e})") from None
        index = int(device.split(":")[1]) if ":" in device else 0
        if index >= len(gpus):
            raise Unavailable(f"JAX sees {len(gpus)} GPU(s), not {device}")
        if precision == "float64":
            jax.config.update("jax_enable_x64", True)
        super().__init__(device, precision, fast_math, h, coefficients)
        import jax.numpy as jnp
        from jax import lax

        self.jax, self.jnp, self.gpu = jax, jnp, gpus[index]
        t = _dtype(precision)
        hh, k5, one = t(h), tuple(t(c) for c in self.coefficients), t(1.0)

        def body(_i, y):
            return _rk4(jnp, y, hh, k5, one)

        self._run = jax.jit(lambda y, n: lax.fori_loop(0, n, body, y))

    def load(self, y0):
        t = _dtype(self.precision)
        self.n = len(y0)
        self.y = tuple(self.jax.device_put(np.ascontiguousarray(y0[:, i], dtype=t), self.gpu) for i in range(4))
        t0 = time.perf_counter()
        out = self._run(self.y, 1)
        self.jax.block_until_ready(out)
        self.compile_s = time.perf_counter() - t0

    def run(self, steps):
        self.y = self._run(self.y, steps)
        self.jax.block_until_ready(self.y)

    def state(self):
        return np.stack([np.asarray(c, dtype=np.float64) for c in self.y], axis=1)


def cuda_c_kernel(device: str, precision: str, name: str, fast_math: bool = False):
    """``(cupy, device index, kernel, compile seconds)``: kernel ``name`` of
    :func:`~dpwarp.bench.cuda_source.cuda_source` built by CuPy's NVRTC for ``device``
    (``cuda:N``), accurate or with ``--use_fast_math``; :class:`Unavailable` where it cannot be."""
    if not device.startswith("cuda"):
        raise Unavailable("CUDA C runs on CUDA devices only")
    try:
        import cupy
    except ImportError as e:
        raise Unavailable(f"CuPy not installed ({e})") from None
    index = int(device.split(":")[1]) if ":" in device else 0
    options = ("--std=c++17",) + (("--use_fast_math",) if fast_math else ())
    with cupy.cuda.Device(index):
        t0 = time.perf_counter()
        try:
            kernel = cupy.RawModule(code=cuda_source(precision), options=options).get_function(name)
            kernel.attributes  # forces compilation and load
        except Exception as e:  # noqa: BLE001
            raise Unavailable(f"CuPy could not build the kernel: {e}") from None
        return cupy, index, kernel, time.perf_counter() - t0


class CudaCImpl(Impl):
    """The hand-written CUDA C of :mod:`dpwarp.bench.cuda_source` through CuPy's RawKernel."""

    name = "cuda-c"

    def __init__(self, device, precision, fast_math, h, coefficients):
        cp, index, kernel, compile_s = cuda_c_kernel(device, precision, "rk4_fixed", fast_math)
        super().__init__(device, precision, fast_math, h, coefficients)
        self.cp, self.index, self.kernel, self.compile_s = cp, index, kernel, compile_s
        t = _dtype(precision)
        self._args = (t(h),) + tuple(t(c) for c in self.coefficients)

    @property
    def registers(self) -> int | None:
        try:
            return int(self.kernel.attributes["num_regs"])
        except Exception:  # noqa: BLE001
            return None

    def load(self, y0):
        self.n = len(y0)
        with self.cp.cuda.Device(self.index):
            host = np.ascontiguousarray(y0, dtype=_dtype(self.precision))
            self.y = self.cp.asarray(host)
            self.run(1)  # warm-up (module load), then back to the starts
            self.y = self.cp.asarray(host)

    def run(self, steps):
        with self.cp.cuda.Device(self.index):
            block = 256
            grid = (self.n + block - 1) // block
            self.kernel((grid,), (block,), (self.y, np.int32(self.n), np.int32(steps)) + self._args)
            self.cp.cuda.Device(self.index).synchronize()

    def state(self):
        return self.cp.asnumpy(self.y).astype(np.float64)


class DpwarpKernelImpl(Impl):
    """dpwarp's fixed-length kernel (:func:`dpwarp.kernels.flip.make_fixed_kernel`) launched
    directly on the whole grid, as the baselines are: no tiles, no engine.  On the CPU the
    grid is cut into one band of rows per core, launched from one thread each."""

    name = "dpwarp-kernel"

    def __init__(self, device, precision, fast_math, h, coefficients, *, model, integrator="rk4",
                 params=None, options=None, workers=None):
        import os

        import warp as wp

        from .. import devices
        from ..flipmap import SCALARS
        from ..kernels.fixed import make_fixed_kernel
        from ..kernels.models import MODELS
        from ..kernels.solvers import SOLVERS

        devices.init()
        super().__init__(device, precision, fast_math, h, coefficients)
        self.wp = wp
        self.scalar = SCALARS[precision]
        opts = dict(options or {})
        opts.setdefault("fast_math", fast_math)
        self.kernel = make_fixed_kernel(MODELS[model], SOLVERS[integrator], self.scalar, device=device, **opts)
        self.p = params
        self.workers = 1 if device.startswith("cuda") else (workers or os.cpu_count() or 1)
        self.vec = wp.types.vector(4, self.scalar)

    def load(self, y0, shape=None):
        wp = self.wp
        self.n = len(y0)
        rows, cols = shape if shape is not None else (1, len(y0))
        y = y0.reshape(rows, cols, 4).astype(_dtype(self.precision))
        bands = np.array_split(np.arange(rows), min(self.workers, rows))
        bands = [np.ascontiguousarray(y[b]) for b in bands if len(b)]
        t0 = time.perf_counter()
        self.kernel.module.load(wp.get_device(self.device))
        self.compile_s = time.perf_counter() - t0
        self.bands = [wp.array(b, dtype=self.vec, device=self.device) for b in bands]
        self.run(1)  # warm-up, then back to the starts
        self.bands = [wp.array(b, dtype=self.vec, device=self.device) for b in bands]

    def _launch(self, arr, steps):
        self.wp.launch(self.kernel, dim=arr.shape, inputs=[self.p, self.scalar(self.h), int(steps), arr], device=self.device)

    def run(self, steps):
        wp = self.wp
        if len(self.bands) == 1:
            self._launch(self.bands[0], steps)
        else:
            import threading

            threads = [threading.Thread(target=self._launch, args=(a, steps)) for a in self.bands]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        wp.synchronize_device(self.device)

    def state(self):
        return np.concatenate([a.numpy().reshape(-1, 4) for a in self.bands]).astype(np.float64)


def make(name: str, device: str, precision: str, fast_math: bool, h: float, coefficients, **kw) -> Impl:
    """The implementation ``name`` (one of :data:`IMPLS`), or :class:`Unavailable`."""
    if name == "numpy":
        return NumpyImpl(device, precision, fast_math, h, coefficients)
    if name in ("torch-eager", "torch-compile"):
        return TorchImpl(device, precision, fast_math, h, coefficients, compiled=name == "torch-compile")
    if name == "jax-jit":
        return JaxImpl(device, precision, fast_math, h, coefficients)
    if name == "cuda-c":
        return CudaCImpl(device, precision, fast_math, h, coefficients)
    if name == "dpwarp-kernel":
        return DpwarpKernelImpl(device, precision, fast_math, h, coefficients, **kw)
    raise ValueError(f"unknown implementation {name!r}")
