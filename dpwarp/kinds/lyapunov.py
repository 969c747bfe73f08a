"""The Lyapunov spectrum map: all 2n exponents λ1 … λ2n of each start by Benettin's method
(a tangent basis re-orthonormalised by QR every ``renorm`` steps), and their pairing residual.

Values (H, W, 2n) float64 in 1/time unit, λ_j = (1/T) Σ ln r_jj over the QR steps (T =
t_max, or t_max − t_s with a ``transient``: the sums start at the QR time t_s nearest it;
:mod:`dpwarp.kernels.lyapunov`), in the order of the QR's columns (for long T the
descending order).  The map is drawn by λ1 (the headline channel; it is the FTLE map's λ for
the same T and ``renorm``); the commands write the image of λ2 beside it and the pairing
residual ``max_j |λ_j + λ_{2n+1−j}|`` (j = 1 … n) as a map, an image and statistics in the
JSON: for a Hamiltonian flow the exponents pair (λ_j + λ_{2n+1−j} → 0 as T → ∞, two of them
→ 0), so the residual is a check of the numerics and of T that FTLE alone cannot give.
"""

from __future__ import annotations

import dataclasses
import functools
import io

import numpy as np

from ..kernels.status import MapStatus, Status
from ..kernels.pixel_state import has_tangent_equations
from ..map_jobs import LyapunovTile, device_model, transient_start
from ..output import encode_png
from ..params import ParamError
from .base import (ColorScale, KindOptions, MapKind, always_mirrored, check_renorm, option, renorm_option, scalar_image,
                   time_label)
from .ftle import _fit, _fit_range


#: the norms the spectrum's tangent basis is orthonormalised in (``--spectrum-norm``)
SPECTRUM_NORMS = ("omega", "canonical")


@dataclasses.dataclass(frozen=True)
class LyapunovOptions(KindOptions):
    """``renorm``: the QR period, steps (≥ 1; the FTLE map's ``--renorm``, shared);
    ``spectrum_norm``: ``omega`` (the Euclidean norm of (δθ, δω), the FTLE map's) or
    ``canonical`` (of (δθ, δp), p = M(θ) ω; the two-link systems);
    ``transient``: time units (≥ 0) integrated before the exponents are summed — the tangent
    basis is advanced and re-orthonormalised but its growth not counted, so λ_j are averages
    over [t_s, t_max], t_s the QR time nearest ``transient`` (:func:`~dpwarp.map_jobs.transient_start`);
    fixed steps only; 0 (the default) sums from the start, bit for bit as without it."""

    renorm: int = renorm_option()
    spectrum_norm: str = option("omega", "lyapunov: the norm the tangent basis is orthonormalised in: omega = the "
                                "Euclidean norm of (d theta, d omega), the FTLE map's (lambda1 is its lambda); "
                                "canonical = that of (d theta, d p), p = M(theta) omega the canonical momenta (point, "
                                "rod): with --transient the exponents then pair to the integration's error (default "
                                "%(default)s)", choices=SPECTRUM_NORMS)
    transient: float = option(0.0, "lyapunov: time units integrated before the exponents are summed (the tangent "
                              "basis turns towards the Lyapunov vectors, its growth not counted; rounded to the "
                              "nearest QR time, renorm x dt; fixed steps only). 100 takes the pairing residual of "
                              "chaotic starts from about 1.2/T to 0.6/T (T = t_max - transient), and with "
                              "--spectrum-norm canonical to rk4's error (about 1e-8 at dt 0.01); default "
                              "%(default)g: summed from t = 0, lambda1 the FTLE map's", number="float0")

    def store_key(self) -> dict:
        d = self.to_dict()
        # (a map of the defaults has the key it had before these options existed)
        if not self.transient:
            del d["transient"]
        if self.spectrum_norm == "omega":
            del d["spectrum_norm"]
        return d


def _job(options: LyapunovOptions):
    return functools.partial(LyapunovTile, options=options)


def _channels(params) -> int:
    return 2 * params.system.n


def _check(params, options: LyapunovOptions) -> None:
    model = device_model(params)
    if not has_tangent_equations(model):
        raise ParamError("--map", f"the lyapunov map needs the tangent equations of the system; {params.model} "
                         f"({params.system.n} links{', generated' if params.generated else ''}) has none yet")
    check_renorm(params, options.renorm)
    if options.spectrum_norm == "canonical" and not (params.two_link and not params.generated):
        raise ParamError("--spectrum-norm", f"canonical reads the mass matrix of the two-link systems (point, rod); "
                         f"{params.model}{' (generated)' if params.generated else ''} has none here")
    if options.transient:
        if params.solver.adaptive:
            raise ParamError("--transient", f"needs fixed steps: {params.integrator} counts its QR periods in accepted "
                             "steps, which end at different times on each pixel")
        start = transient_start(params.h, options.renorm, options.transient)
        if start >= params.n_steps:
            raise ParamError("--transient", f"{options.transient:g} leaves no QR period of the run to sum (t_max "
                             f"{params.t_max:g}, QR every {options.renorm * params.h:g} time units)")


def pairing_residual(values: np.ndarray) -> np.ndarray:
    """``max_j |λ_j + λ_{2n+1−j}|`` (j = 1 … n) of a spectrum map (…, 2n) float64: (…) float64,
    NaN where any exponent is NaN (1/time unit)."""
    n = values.shape[-1] // 2
    return np.abs(values[..., :n] + values[..., ::-1][..., :n]).max(axis=-1)  # (max keeps a NaN)


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a, dtype="<f8"))
    return buf.getvalue()


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"pixels": 0}
    q = np.percentile(x, [50, 90, 99])
    return {"pixels": int(x.size), "min": float(x.min()), "median": float(q[0]), "p90": float(q[1]),
            "p99": float(q[2]), "max": float(x.max())}


def _residual_scale(res: np.ndarray, cmap: str) -> ColorScale:
    pos = res[np.isfinite(res) & (res > 0)]
    if not pos.size:
        return ColorScale(1e-12, 1.0, True, cmap)
    hi = float(pos.max())
    return ColorScale(max(float(np.percentile(pos, 0.5)), hi * 1e-9), hi * (1 + 1e-12) if hi > 0 else 1.0, True, cmap)


def _extras(values, status, params, options, scale, name: str) -> tuple[dict, dict]:
    """NAME.lambda2.png (λ2 through its own linear scale), NAME.pairing.npy (the residual map,
    float64 (H, W), NaN where not DONE), NAME.pairing.png (log scale) and the JSON's
    ``exponents`` and ``pairing_residual`` statistics (1/time unit)."""
    miss = LYAPUNOV.missing_color
    l2 = values[..., 1]
    s2 = _fit(l2[np.isfinite(l2)], params, scale.colormap)
    res = pairing_residual(values)
    sr = _residual_scale(res, "viridis")
    files = {
        ".lambda2.png": encode_png(scalar_image(l2, status, s2, miss)),
        ".pairing.npy": _npy_bytes(res),
        ".pairing.png": encode_png(scalar_image(res, status, sr, miss)),
    }
    unit = "1/" + time_label(params)
    n2 = values.shape[-1]
    meta = {
        "exponents": {f"lambda{j + 1}": _stats(values[..., j]) for j in range(n2)},
        "exponent_sum": _stats(np.abs(values.sum(axis=-1))),
        "pairing_residual": {
            "definition": f"max over j = 1..{n2 // 2} of |lambda_j + lambda_({n2 + 1} - j)| per pixel, {unit}; "
                          "-> 0 as T -> infinity for a Hamiltonian flow",
            "file": name + ".pairing.npy", "image": name + ".pairing.png", "units": unit, **_stats(res),
            "scale": sr.to_dict(),
        },
        "lambda2_image": {"file": name + ".lambda2.png", "scale": s2.to_dict()},
    }
    return files, meta


def _window(params, options: LyapunovOptions) -> tuple[float, float]:
    """``(t_s, T)``: the time the sums start and the time they cover (time units)."""
    if not options.transient:
        return 0.0, float(params.t_max)
    start = transient_start(params.h, options.renorm, options.transient)
    return start * params.h, (params.n_steps - start) * params.h


def _details(params, options: LyapunovOptions) -> dict:
    n2 = _channels(params)
    t_s, span = _window(params, options)
    if options.transient:
        window = (f"T = t_max - t_s, the ln R_jj of the QRs after t_s = {t_s!r} (the QR time nearest the transient; "
                  "the basis is advanced and re-orthonormalised before it, its growth not counted)")
    else:
        window = "T = t_max"
    d = {
        "definition": (f"Lyapunov spectrum lambda_1..lambda_{n2} = (1/T) sum ln R_jj of the QR (modified Gram-Schmidt, "
                       f"float64) of {n2} tangent vectors started as the unit vectors, every renorm steps and after "
                       f"the last, {window}; " + ("Euclidean norm of (d theta, d omega) in integration units (the "
                                                  "FTLE map's: lambda_1 is its lambda" +
                                                  (")" if not options.transient else
                                                   " from t = 0 only without a transient)")
                                                  if options.spectrum_norm == "omega" else
                                                  "Euclidean norm of (d theta, d p) in integration units, p = M(theta) "
                                                  "omega, the vectors mapped there and back at each QR")),
        "channels": [f"lambda{j + 1}" for j in range(n2)],
        # a square map says it as it always has; a W × H one gives its numbers
        "map_shape": "(res, res, %d)" % n2 if params.square else "(%d, %d, %d)" % (params.height, params.width, n2),
        "renorm_steps": options.renorm,
        "spectrum_norm": options.spectrum_norm,
        "norm": ("Euclidean norm of (d theta, d omega), integration units" if options.spectrum_norm == "omega" else
                 "Euclidean norm of (d theta, d p), p = M(theta) omega the canonical momenta, integration units"),
        "transient": options.transient,
        "image": "NAME.png draws lambda1",
    }
    if options.transient:
        d["accumulation"] = {"start": t_s, "span": span, "units": time_label(params)}
    return d


def _subtitle(params, options: LyapunovOptions) -> list:
    out = [("renorm", f"QR every {options.renorm} steps")]
    if options.spectrum_norm != "omega":
        out.append(("spectrum_norm", f"{options.spectrum_norm} norm"))
    if options.transient:
        out.append(("transient", f"summed after t = {options.transient:g}"))
    return out


LYAPUNOV = MapKind(
    "lyapunov", "Lyapunov spectrum (largest exponent)", "lambda1", LyapunovOptions, _job,
    lambda p, o: "1/" + time_label(p),
    nan_means="state or tangent basis became non-finite", scale="linear", colormap="inferno",
    missing_color=(255, 255, 255),
    status_codes=(Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), missing_label="non-finite",
    fit=_fit, fit_range=_fit_range, details=_details, check=_check, symbol="λ₁", subtitle=_subtitle,
    mirror=always_mirrored, channels=_channels, extras=_extras,
    extra_files=(".lambda2.png", ".pairing.npy", ".pairing.png"), explore_fields=("renorm", "spectrum_norm", "transient"),
)
