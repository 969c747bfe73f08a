"""The predictability horizon: the first time a twin started ``delta0`` rad away (in θ1) is
more than ``tol`` rad away in (θ1, θ2)."""

from __future__ import annotations

import dataclasses
import functools
import math

from ..kernels.status import MapStatus, Status
from ..map_jobs import HorizonTile
from ..params import ParamError
from ..typeset import number
from .base import (KindOptions, MapKind, check_twin_offset, delta0_option, option, time_label, time_scale, twin_mirror,
                   twin_offset_option)


@dataclasses.dataclass(frozen=True)
class HorizonOptions(KindOptions):
    """``delta0`` twin offset in θ1, rad; ``tol`` tolerance in angle space, rad, δ0 < tol < π;
    ``twin_offset`` ``outward`` (mirror-symmetric) or ``plus`` (+δ0 everywhere)."""

    delta0: float = delta0_option()
    tol: float = option(1e-2, "horizon tolerance: angle-space distance in rad, delta0 < tol < pi (default %(default)g)",
                        number="float")
    twin_offset: str = twin_offset_option()

    def check(self) -> None:
        if self.tol >= math.pi:
            raise ParamError("--tol", f"must be below π (angle-space distance), got {self.tol!r}")
        if self.delta0 >= self.tol:
            raise ParamError("--delta0", f"twin offset {self.delta0!r} rad must be smaller than --tol {self.tol!r} rad")


def _job(options: HorizonOptions):
    return functools.partial(HorizonTile, options=options)


def _check(params, options: HorizonOptions) -> None:
    check_twin_offset(params, options.delta0)


def _details(params, options: HorizonOptions) -> dict:
    return {"definition": ("first time the twin started delta0 away in theta1 is more than tol away in "
                           "(theta1, theta2) (Euclidean, continuous angles)"),
            "delta0_rad": options.delta0, "tol_rad": options.tol, "twin_offset": options.twin_offset}


_fit, _fit_range = time_scale(lambda p: p.h * 1e-3, lambda p: p.h)

HORIZON = MapKind(
    "horizon", "predictability horizon", "horizon", HorizonOptions, _job, lambda p, o: time_label(p),
    nan_means="twin still within tol at t_max (or non-finite)", scale="log", colormap="viridis",
    missing_color=(215, 215, 215),
    status_codes=(Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.SEPARATED, MapStatus.NOT_SEPARATED),
    missing_label="still within tol at tₘₐₓ", symbol="horizon time", fit=_fit, fit_range=_fit_range, details=_details,
    check=_check,
    subtitle=lambda params, o: [("delta0", f"δ₀ = {number(o.delta0)} rad"), ("tol", f"tol = {number(o.tol)} rad")],
    explore_fields=("delta0", "tol", "twin_offset"),
    mirror=lambda o: twin_mirror(o.twin_offset),
)
