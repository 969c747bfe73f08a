"""The finite-time Lyapunov exponent map: λ(t_max) = ln(‖v(T)‖/‖v(0)‖)/T, by the tangent
equations (default) or a renormalised twin."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..kernels.status import MapStatus, Status
from ..map_jobs import FTLETile, TwinFTLETile
from ..typeset import number
from .base import (ColorScale, KindOptions, MapKind, check_renorm, check_twin_offset, delta0_option, option,
                   renorm_option, time_label, twin_mirror, twin_offset_option)

FTLE_METHODS = ("tangent", "twin")


@dataclasses.dataclass(frozen=True)
class FTLEOptions(KindOptions):
    """``renorm`` renormalisation period, steps (≥ 1); ``ftle_method`` ``tangent``
    (variational equations) or ``twin``; ``delta0`` (rad) and ``twin_offset`` place the twin
    of the twin method (the tangent method reads neither)."""

    renorm: int = renorm_option()
    ftle_method: str = option("tangent", "tangent: variational equations (exact Jacobian); twin: renormalised twin "
                              "(default %(default)s)", choices=FTLE_METHODS)
    delta0: float = delta0_option()
    twin_offset: str = twin_offset_option()

    def store_key(self) -> dict:
        d = self.to_dict()
        if self.ftle_method == "tangent":
            del d["delta0"], d["twin_offset"]
        return d


def _job(options: FTLEOptions):
    return functools.partial(TwinFTLETile if options.ftle_method == "twin" else FTLETile, options=options)


def _check(params, options: FTLEOptions) -> None:
    if options.ftle_method == "twin":
        check_twin_offset(params, options.delta0)
    # (adaptive: renorm counts accepted steps, whose length the tolerance sets)
    check_renorm(params, options.renorm)


def _fit(finite, params, cmap):
    if not finite.size:
        return ColorScale(0.0, 1.0, False, cmap)
    lo = min(0.0, float(np.percentile(finite, 0.5)))
    hi = float(np.percentile(finite, 99.5))
    return ColorScale(lo, hi if hi > lo else lo + 1.0, False, cmap)


def _fit_range(lo, hi, params, cmap):
    if lo is None or hi is None:
        return ColorScale(0.0, 1.0, False, cmap)
    a = min(0.0, lo)
    return ColorScale(a, hi if hi > a else a + 1.0, False, cmap)


def _details(params, options: FTLEOptions) -> dict:
    d = {"method": options.ftle_method,
         "definition": ("largest finite-time Lyapunov exponent ln(|v(T)|/|v(0)|)/T, T = t_max, v(0) = d(theta1), "
                        f"Euclidean norm of (d theta1..d theta{params.system.n}, d omega1..d omega{params.system.n}) "
                        "in integration units"),
         "renorm_steps": options.renorm}
    if options.ftle_method == "twin":
        d["delta0_rad"] = options.delta0
    return d


def _subtitle(params, options: FTLEOptions) -> list:
    out = [("ftle_method", "tangent equations" if options.ftle_method == "tangent" else "renormalised twin")]
    if options.ftle_method == "twin":
        out.append(("delta0", f"δ₀ = {number(options.delta0)} rad"))
    return out + [("renorm", f"renormalised every {options.renorm} steps")]


FTLE = MapKind(
    "ftle", "finite-time Lyapunov exponent", "lambda", FTLEOptions, _job, lambda p, o: "1/" + time_label(p),
    nan_means="state or tangent became non-finite", scale="linear", colormap="inferno", missing_color=(255, 255, 255),
    status_codes=(Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), missing_label="non-finite",
    fit=_fit, fit_range=_fit_range, details=_details, check=_check,
    symbol="λ", subtitle=_subtitle, explore_fields=("ftle_method", "renorm", "delta0", "twin_offset"),
    # the tangent's start d(theta1) maps to -d(theta1): same norm, same growth
    mirror=lambda o: twin_mirror(o.twin_offset) if o.ftle_method == "twin" else None,
)
