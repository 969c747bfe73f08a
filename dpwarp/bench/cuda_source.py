"""Hand-written CUDA C of dpwarp's RK4 step, for the CuPy RawKernel baseline.

The same arithmetic as :func:`dpwarp.kernels.models.two_link_rhs` and classic RK4 as
:mod:`dpwarp.kernels.integrators` builds it (``y + (h b_i) k_i`` summed in stage
order): two ``sincos`` per right-hand side, sin/cos of θ1 − θ2 by the difference
identities, one division by the 2×2 determinant, the five coefficients passed in.
State layout: ``y`` is (N, 4) row-major, ``(θ1, θ2, ω1, ω2)`` per pendulum, float32
or float64 (``REAL``).  One thread per pendulum, ``steps`` steps of ``h``: ``rk4_fixed`` with no exit,
``rk4_flip`` leaving at the pendulum's flip.

Compile accurate (CuPy/NVRTC defaults) or with ``--use_fast_math`` (what dpwarp's
``fast_math`` option passes to NVRTC).
"""

CUDA_RK4 = r"""
typedef __REAL__ real;

struct state { real t1, t2, w1, w2; };

__device__ __forceinline__ void sc(float x, float* s, float* c) { sincosf(x, s, c); }
__device__ __forceinline__ void sc(double x, double* s, double* c) { sincos(x, s, c); }

__device__ __forceinline__ state rhs(state y, real a, real b, real c, real d, real e)
{
    real s1, c1, s2, c2;
    sc(y.t1, &s1, &c1);
    sc(y.t2, &s2, &c2);
    real sd = s1 * c2 - c1 * s2;
    real cd = c1 * c2 + s1 * s2;
    real m12 = c * cd;
    real f1 = -c * y.w2 * y.w2 * sd - d * s1;
    real f2 = c * y.w1 * y.w1 * sd - e * s2;
    real inv_det = real(1) / (a * b - m12 * m12);
    state r;
    r.t1 = y.w1;
    r.t2 = y.w2;
    r.w1 = (b * f1 - m12 * f2) * inv_det;
    r.w2 = (a * f2 - m12 * f1) * inv_det;
    return r;
}

__device__ __forceinline__ state axpy(state y, real s, state k)
{
    state r;
    r.t1 = y.t1 + s * k.t1;
    r.t2 = y.t2 + s * k.t2;
    r.w1 = y.w1 + s * k.w1;
    r.w2 = y.w2 + s * k.w2;
    return r;
}

extern "C" __global__ void rk4_fixed(real* __restrict__ y, int n, int steps, real h,
                                     real a, real b, real c, real d, real e)
{
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= n) return;
    state s;
    s.t1 = y[4 * i]; s.t2 = y[4 * i + 1]; s.w1 = y[4 * i + 2]; s.w2 = y[4 * i + 3];
    real h2 = h * real(0.5);
    real h6 = h * real(1.0 / 6.0);
    real h3 = h * real(1.0 / 3.0);
    for (int k = 0; k < steps; ++k) {
        state k1 = rhs(s, a, b, c, d, e);
        state k2 = rhs(axpy(s, h2, k1), a, b, c, d, e);
        state k3 = rhs(axpy(s, h2, k2), a, b, c, d, e);
        state k4 = rhs(axpy(s, h, k3), a, b, c, d, e);
        s = axpy(axpy(axpy(axpy(s, h6, k1), h3, k2), h3, k3), h6, k4);
    }
    y[4 * i] = s.t1; y[4 * i + 1] = s.t2; y[4 * i + 2] = s.w1; y[4 * i + 3] = s.w2;
}

// The flip map as a plain CUDA kernel would write it: one thread per pendulum in row order,
// each stepping until an arm reaches |theta| >= pi (or the state is not finite) or `steps`
// steps are done, then leaving.  `active[i]` = 0 skips a start (dpwarp's energy bound);
// `flip[i]` = the step k (1-based) that crossed, 0 for none, -k for a state not finite at step k.
extern "C" __global__ void rk4_flip(const real* __restrict__ y, const int* __restrict__ active,
                                    int* __restrict__ flip, int n, int steps, real h,
                                    real a, real b, real c, real d, real e)
{
    int i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i >= n) return;
    if (!active[i]) { flip[i] = 0; return; }
    state s;
    s.t1 = y[4 * i]; s.t2 = y[4 * i + 1]; s.w1 = y[4 * i + 2]; s.w2 = y[4 * i + 3];
    real h2 = h * real(0.5);
    real h6 = h * real(1.0 / 6.0);
    real h3 = h * real(1.0 / 3.0);
    const real pi = real(3.14159265358979323846);
    int out = 0;
    for (int k = 1; k <= steps; ++k) {
        state k1 = rhs(s, a, b, c, d, e);
        state k2 = rhs(axpy(s, h2, k1), a, b, c, d, e);
        state k3 = rhs(axpy(s, h2, k2), a, b, c, d, e);
        state k4 = rhs(axpy(s, h, k3), a, b, c, d, e);
        s = axpy(axpy(axpy(axpy(s, h6, k1), h3, k2), h3, k3), h6, k4);
        if (fabs(s.t1) >= pi || fabs(s.t2) >= pi) { out = k; break; }
        if (!isfinite(s.t1 + s.t2 + s.w1 + s.w2)) { out = -k; break; }
    }
    flip[i] = out;
}
"""


def cuda_source(precision: str) -> str:
    """The kernel source for ``precision`` (``float32`` or ``float64``); kernels ``rk4_fixed`` and
    ``rk4_flip`` (the flip map with a per-thread early exit, the baseline of lane refill)."""
    real = {"float32": "float", "float64": "double"}[precision]
    return CUDA_RK4.replace("__REAL__", real)
