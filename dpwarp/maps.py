"""Every map kind dpwarp draws — flip time, FTLE, predictability horizon, energy drift,
numerical trust, Lyapunov spectrum, MEGNO — computed on the (θ1, θ2) grid: :func:`compute_map` and the names around it.

The pieces live in their own modules and are re-exported here: the tile jobs
(:mod:`dpwarp.map_jobs`, one advance-driver job per map), the kinds (:mod:`dpwarp.kinds`:
one module a kind with its options, colour scale, image, legend, command-line arguments
and description, and the registry with the user-facing :class:`MapOptions`) and the result
with its pictures (:mod:`dpwarp.result`).

Map values (NaN wherever the status says the value is not defined):

``flip``     time until either arm first passes the upright position (time units).
``ftle``     largest finite-time Lyapunov exponent λ(t_max) = ln(‖v(T)‖/‖v(0)‖)/T,
             1/(time unit); tangent method (default) or renormalised twin.
``horizon``  first time a twin started ``delta0`` rad away (in θ1) is more than ``tol``
             rad away in (θ1, θ2) (time units); NaN = still within tol at t_max.
``energy``   max over the run of |E(t) − E(0)| / scale: ``range`` scale = max V − min V
             = 2(d + e) (dimensionless), ``absolute`` = 1 (the model's energy unit).
``lyapunov`` all 2n Lyapunov exponents λ1 … λ2n of each start (values (H, W, 2n),
             1/(time unit)) by a tangent basis re-orthonormalised by QR every ``renorm``
             steps; drawn by λ1; the pairing residual max_j |λ_j + λ_{2n+1−j}| beside it.
``trust``    |Δ| between the run at dt and at dt/2 (or fp32 vs fp64): flip times (time
             units, where both flipped) or final angles (rad, torus distance), or the
             values of the ftle / lyapunov (largest |Δλ_j|, 1/time unit) / megno map
             (``trust_on``; ``trust_ref="renorm"``: renorm doubled); the status is the
             mask (TRUSTED… / UNTRUSTED…).
``megno``    the time-averaged MEGNO ⟨Y⟩(t_max) (dimensionless): 2 on quasi-periodic
             orbits, 0 on stable periodic ones, about λ t_max / 2 on chaotic ones;
             ``megno_value="last"``: Y(t_max).
"""

from __future__ import annotations

from .engine import run_map
from .kernels.status import MapStatus  # noqa: F401
from .map_jobs import (  # noqa: F401
    EnergyTile,
    FlipTile,
    FTLETile,
    HorizonTile,
    LyapunovTile,
    ObserverTile,
    TrustTile,
    TwinFTLETile,
    energy_scale,
)
from .kinds import (  # noqa: F401
    ENERGY_SCALES,
    FTLE_METHODS,
    KIND_NAMES,
    MAP_KINDS,
    MEGNO_VALUES,
    TRUST_ON,
    TRUST_PALETTE,
    TRUST_REFS,
    TRUSTED_CODES,
    TWIN_OFFSETS,
    ColorScale,
    KindOptions,
    MapKind,
    MapOptions,
    MEGNOTile,
    categorical_image,
    check_options,
    color_scale,
    color_scale_from_range,
    describe,
    fixed_scale,
    job_factory,
    map_image,
    mirror_refusal,
    status_counts,
    store_key,
    summary,
    time_label,
    trusted_mask,
)
from .params import RunParams
from .result import MapResult


def compute_map(kind: str, params: RunParams, options: MapOptions = MapOptions(), device: str | None = "auto",
                kernel=None, symmetry: bool = False, **kw) -> MapResult:
    """Map ``kind`` of ``params``: ``values[i, j]`` float64 in :func:`MapKind.units` (NaN where
    the status says so), ``status`` int32.  ``options``: :class:`MapOptions` (the kind reads
    its own fields) or the kind's own options.  ``kernel``: :class:`~dpwarp.kernels.driver.KernelOptions`
    (default: the fast form).  ``symmetry``: compute one half and mirror the other where
    :func:`mirror_refusal` finds none (the same map bit for bit; the result's ``mirrored``
    says whether it was).  Keyword arguments go to :func:`dpwarp.engine.run_map`."""
    check_options(kind, params, options)
    mirror = symmetry and mirror_refusal(kind, params, options) is None
    return MapResult.of(run_map(params, job_factory(kind, options, kernel), device, description=f"{kind} map",
                                kind=kind, options=options, mirror=mirror,
                                channels=MAP_KINDS[kind].channels(params), **kw))
