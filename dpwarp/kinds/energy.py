"""The energy drift map: max over the run of |E(t) − E(0)| / scale."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..kernels.status import MapStatus, Status
from ..map_jobs import EnergyTile, energy_scale
from .base import ColorScale, KindOptions, MapKind, always_mirrored, option

ENERGY_SCALES = ("range", "absolute")


@dataclasses.dataclass(frozen=True)
class EnergyOptions(KindOptions):
    """``energy_scale`` ``range`` (divide by max V − min V = 2(d + e)) or ``absolute`` (the
    model's energy unit)."""

    energy_scale: str = option("range", "range: divide by max V - min V = 2(d+e); absolute: model energy unit "
                               "(default %(default)s)", choices=ENERGY_SCALES)


def _job(options: EnergyOptions):
    return functools.partial(EnergyTile, options=options)


def _fit(finite, params, cmap):
    pos = finite[finite > 0]
    if not pos.size:
        return ColorScale(1e-18, 1e-17, True, cmap)
    lo = max(float(np.percentile(pos, 0.5)), 1e-18)
    hi = float(pos.max())
    return ColorScale(lo, hi if hi > lo * 1.0001 else lo * 10.0, True, cmap)


def _fit_range(lo, hi, params, cmap):
    if lo is None or hi is None:
        return ColorScale(1e-18, 1e-17, True, cmap)
    a = max(lo, hi * 1e-12, 1e-18)
    return ColorScale(a, hi if hi > a * 1.0001 else a * 10.0, True, cmap)


def _details(params, options: EnergyOptions) -> dict:
    return {"definition": "max over the run of |E(t) - E(0)| / scale, E in float64 after every step",
            "energy_scale": options.energy_scale,
            "energy_scale_value": energy_scale(params, options),
            "energy_scale_means": ("max V - min V = 2(d + e) of the model" if options.energy_scale == "range"
                                   else "1 (model energy unit)")}


def _key_head(unit: str, options: EnergyOptions) -> str:
    """Drift relative to the potential's range is a pure number; in the model's energy unit it has one."""
    if options.energy_scale == "range":
        return "max |E − E₀| / (max V − min V)"
    return f"max |E − E₀| [{unit}]"


ENERGY = MapKind(
    "energy", "energy drift", "max|E-E0|", EnergyOptions, _job,
    lambda p, o: "maxV-minV" if o.energy_scale == "range" else "energy unit",
    nan_means="state became non-finite", scale="log", colormap="magma", missing_color=(255, 255, 255),
    status_codes=(Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), missing_label="non-finite",
    fit=_fit, fit_range=_fit_range, scale_values=lambda finite: finite[finite > 0], details=_details,
    key_head=_key_head, explore_fields=("energy_scale",),
    mirror=always_mirrored,
)
