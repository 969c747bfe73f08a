"""The Lyapunov spectrum's pairing residual on a fixed set of chaotic starts (docs/lyapunov.md).

The starts: the 14 × 7 pixel centres of θ1 ∈ [−3, 3], θ2 ∈ [0, 3] rad at rest (the upper half
of the standard window, so no start is another's mirror image), those with λ1 > 0.1 at T = 100
(the FTLE map's λ).  CPU, float64, rk4.

    python3 tools/lyapunov_pairing.py table     # residual vs T, dt, --transient; both models
    python3 tools/lyapunov_pairing.py endpoints  # the residual against its endpoint formula

``table`` prints, per model, dt and transient t_s (time units) (``--norm``: the map's
``--spectrum-norm``), for the accumulation window
T = t_max − t_s: the residual r = max_j |λ_j + λ_{5−j}| (1/time unit; median, 95th
percentile, max), T·r, the fraction of starts with r < 1e-3, the share of starts where
|λ1 + λ4| is the larger pair, and max T·|Σ λ_j| (the phase volume's part).

``endpoints`` checks what the residual is made of.  For an exactly symplectic flow, with the
Euclidean norm of (δθ, δω) and after a transient (once q4 ∝ Ω q1, Ω = PᵀJP the symplectic
form in (θ, ω), P = ∂(θ, p)/∂(θ, ω)):

    T (λ1 + λ4) = g(t_s + T) − g(t_s),   g = ln(‖q1‖ / ‖Ω q1‖)
    T Σ λ_j     = ln det M(θ(t_s)) − ln det M(θ(t_s + T))

(q1 the first QR vector, M the mass matrix), and λ2 + λ3 = Σ λ_j − (λ1 + λ4): the whole
residual is a difference of two bounded functions of the state at the window's ends.  It
prints the largest deviation of the measured sums from the formula (what is left is the
integration's part: rk4 is not symplectic) and the alignment |cos(q4, Ω q1)| at t_s.
"""

import argparse
import sys

import numpy as np

T_WINDOWS = (100.0, 300.0, 1000.0, 3000.0)


def _params(model: str, t_max: float, dt: float):
    from dpwarp.params import RunParams

    return RunParams(model=model, res=(14, 7), center1=0.0, span1=3.0, center2=1.5, span2=1.5, t_max=t_max, dt=dt)


def _chaotic(model: str) -> np.ndarray:
    from dpwarp.maps import MapOptions, compute_map

    return compute_map("ftle", _params(model, 100.0, 0.01), MapOptions(), "cpu").values > 0.1


def table(models, dts, transients, norm: str = "omega") -> None:
    from dpwarp.kinds import pairing_residual
    from dpwarp.maps import MapOptions, compute_map

    print(f"--spectrum-norm {norm}")
    print("model  dt     t_s   T     | r median  p95       max      | T*r med  p95   max  | r<1e-3 | l1+l4 larger "
          "| max T|sum|")
    for model in models:
        chaotic = _chaotic(model)
        for dt in dts:
            for ts in transients:
                for T in T_WINDOWS:
                    lam = compute_map("lyapunov", _params(model, ts + T, dt), MapOptions(transient=ts, spectrum_norm=norm),
                                      "cpu").values
                    lam = lam[chaotic]
                    r = pairing_residual(lam)
                    p14, p23 = np.abs(lam[:, 0] + lam[:, 3]), np.abs(lam[:, 1] + lam[:, 2])
                    q50, q95 = np.percentile(r, [50, 95])
                    print(f"{model:6s} {dt:<6g} {ts:<5g} {T:<5g} | {q50:.2e}  {q95:.2e}  {r.max():.2e} | "
                          f"{T * q50:5.2f}  {T * q95:5.2f}  {T * r.max():5.2f} | {np.mean(r < 1e-3):5.0%}  | "
                          f"{np.mean(p14 >= p23):5.0%}        | {T * np.abs(lam.sum(axis=1)).max():.2f}", flush=True)
        print(f"({model}: {int(chaotic.sum())} chaotic starts of {chaotic.size})")


def _snapshots(model: str, dt: float, times):
    """Sums of ln R_jj and states (rows, cols, 20) at ``times`` (multiples of the QR period) of one run."""
    from dpwarp.grid import Tile
    from dpwarp.kinds import LyapunovOptions
    from dpwarp.map_jobs import LyapunovTile

    p = _params(model, max(times), dt)
    job = LyapunovTile(p, Tile(0, 0, 0, p.height, p.width), "cpu", LyapunovOptions())
    job.start()
    out = {}
    for t in sorted(times):
        job.step(int(round(t / job.h)) - job.steps_done)
        _, ov, _ = job.arrays()
        out[t] = (ov.copy(), job.states())
    return out


def endpoints(models, dt: float, transients, T: float) -> None:
    from dpwarp.kernels.models import MODELS

    for model in models:
        chaotic = _chaotic(model)
        a, b, c, _, _ = MODELS[model].host_coefficients(*_params(model, 1.0, dt).physical_constants())

        def form(y):
            """Ω (…, 4, 4) of PᵀJP at states y (…, ≥4) and ln det M."""
            delta = y[..., 0] - y[..., 1]
            cc, s = c * np.cos(delta), c * np.sin(delta) * (y[..., 2] + y[..., 3])
            om = np.zeros(y.shape[:-1] + (4, 4))
            om[..., 0, 1], om[..., 1, 0] = s, -s
            om[..., 0, 2], om[..., 0, 3], om[..., 1, 2], om[..., 1, 3] = a, cc, cc, b
            om[..., 2:, :2] = -om[..., :2, 2:].swapaxes(-1, -2)
            return om, np.log(a * b - cc ** 2)

        def g(y):
            om, logdet = form(y)
            q1 = y[..., 4:8]
            return np.log(np.linalg.norm(q1, axis=-1) / np.linalg.norm(np.einsum("...ij,...j->...i", om, q1), axis=-1)), logdet

        snaps = _snapshots(model, dt, sorted({*transients, *(ts + T for ts in transients)}))
        for ts in transients:
            (s0, y0), (s1, y1) = snaps[ts], snaps[ts + T]
            d = (s1 - s0)[chaotic]
            g0, ld0 = g(y0)
            g1, ld1 = g(y1)
            om, _ = form(y0)
            w = np.einsum("...ij,...j->...i", om, y0[..., 4:8])
            align = (np.abs((w * y0[..., 16:20]).sum(-1)) / np.linalg.norm(w, axis=-1))[chaotic]
            dev14 = np.abs(d[:, 0] + d[:, 3] - (g1 - g0)[chaotic])
            devsum = np.abs(d.sum(axis=1) - (ld0 - ld1)[chaotic])
            print(f"{model} dt {dt:g} t_s {ts:g} T {T:g}: max |T(l1+l4) - dg| {dev14.max():.1e} "
                  f"(median |T(l1+l4)| {np.median(np.abs(d[:, 0] + d[:, 3])):.2f}); max |T sum - d ln det M| "
                  f"{devsum.max():.1e}; min |cos(q4, Omega q1)| at t_s {align.min():.3f}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/lyapunov_pairing.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("table", "endpoints"))
    ap.add_argument("--models", default="point,rod")
    ap.add_argument("--dt", default="0.01,0.005", help="comma list of steps, time units (endpoints: the first)")
    ap.add_argument("--transients", default="0,100", help="comma list of t_s, time units (endpoints: each > 0)")
    ap.add_argument("--norm", default="omega", choices=("omega", "canonical"), help="table: --spectrum-norm")
    ap.add_argument("--T", type=float, default=1000.0, help="endpoints: the window, time units")
    a = ap.parse_args(argv)
    models = a.models.split(",")
    dts = [float(x) for x in a.dt.split(",")]
    transients = [float(x) for x in a.transients.split(",")]
    if a.what == "table":
        table(models, dts, transients, a.norm)
    else:
        endpoints(models, dts[0], [t for t in transients if t > 0] or [100.0], a.T)
    return 0


if __name__ == "__main__":
    sys.exit(main())
