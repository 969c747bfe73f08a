"""The MEGNO map: the time-averaged Mean Exponential Growth factor of Nearby Orbits ⟨Y⟩ at
t_max (Cincotta & Simó 2000), a fast regular/chaotic indicator from one tangent vector.

Why MEGNO (and not SALI/GALI): it needs one tangent vector — the ``tangent`` pixel system
the FTLE map already carries (state and δ, 8 components for two links) — where SALI needs
two; it has sharp numbers to classify by (⟨Y⟩ → 2 on quasi-periodic orbits, → 0 on stable
periodic ones, ⟨Y⟩ ≈ λt/2 growing linearly on chaotic ones), and it gives λ as a by-product
(the same renormalised ln-growth as the FTLE map).  The definitions and the quadrature are
in :mod:`dpwarp.kernels.megno`.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import warp as wp

from ..kernels.megno import CLOCK, GROWTH, MEGNO_OBSERVER, Y_LAST, Y_MEAN_INTEGRAL
from ..kernels.options import KernelOptions
from ..kernels.sensitivity import SensitivityParams
from ..kernels.status import MapStatus, Status
from ..map_jobs import ObserverTile
from ..tile_job import TileResult
from .base import ColorScale, KindOptions, MapKind, always_mirrored, check_renorm, option, renorm_option

MEGNO_VALUES = ("mean", "last")

#: the colour scale's range (dimensionless): with the ``megno`` colormap, whose colours
#: change from blues to yellows a quarter of the way up, 2 (the quasi-periodic value) is the
#: divide between regular and chaotic starts
SCALE = (0.0, 8.0)

#: the classification's default threshold: chaotic where the map's value exceeds it.  A
#: regular start's ⟨Y⟩ approaches 2 from below and stays below 3 (the 1004 starts with
#: λ1(10³) < 0.01 of ``dpwarp bench --suite megno``'s 64² map, at T = 50, 100, 200: at most
#: 2.86, 99 % below 2.3), while a chaotic one passes 3 once λT/2 does: docs/megno.md
DEFAULT_THRESHOLD = 3.0


@dataclasses.dataclass(frozen=True)
class MEGNOOptions(KindOptions):
    """``renorm`` the tangent vector's renormalisation period, steps (as the FTLE map's;
    MEGNO does not depend on it but for rounding); ``megno_value`` ``mean`` (⟨Y⟩ at t_max)
    or ``last`` (Y at t_max); ``megno_threshold`` (dimensionless, > 0): a start is
    classified chaotic where the map's value exceeds it (the JSON's fraction)."""

    renorm: int = renorm_option()
    megno_value: str = option("mean", "megno: mean = the time-averaged MEGNO <Y>(t_max) (the indicator), last = "
                              "Y(t_max) itself (default %(default)s)", choices=MEGNO_VALUES)
    megno_threshold: float = option(DEFAULT_THRESHOLD, "megno: a start is counted chaotic where the value exceeds "
                                    "this (2 on quasi-periodic orbits, about lambda t/2 on chaotic ones; default "
                                    "%(default)g)", number="float")

    def store_key(self) -> dict:
        d = self.to_dict()
        del d["megno_threshold"]  # classifies the values, changes none
        return d


class MEGNOTile(ObserverTile):
    """One tile of the MEGNO map: the value is ⟨Y⟩(t_max) (``megno_value="mean"``) or
    Y(t_max) (``"last"``), dimensionless, where ``DONE``; :meth:`megno` gives all of them.
    ``run``: :class:`~dpwarp.map_jobs.ObserverTile`'s ``precision``, ``substeps``, ``rtol``
    (the trust map's reference run)."""

    def __init__(self, params, tile, device, options: MEGNOOptions, kernel: KernelOptions = KernelOptions(), **run):
        self.options = options
        op = SensitivityParams()
        op.renorm = options.renorm  # (the observer reads nothing else of it)
        super().__init__(params, tile, device, MEGNO_OBSERVER, op, kernel, **run)

    def megno(self, arrays=None) -> dict:
        """Per pixel (rows, cols) float64, NaN where the status is not ``DONE``: ``mean``
        ⟨Y⟩, ``last`` Y, ``lambda`` λ (1/time unit: the FTLE map's value, the same
        arithmetic), ``t`` the time reached (time units); and ``status`` int32.  ``arrays``:
        :meth:`arrays` if already read."""
        status, ov, _ = arrays or self.arrays()
        if self.adaptive:
            t = ov[..., CLOCK]
            lam = ov[..., GROWTH] / self.params.t_max
        else:
            # the device's own clock: k · h, h rounded to the state's precision as the kernel has it
            t = ov[..., CLOCK] * float(np.float32(self.h) if self.scalar is wp.float32 else self.h)
            lam = ov[..., GROWTH] / (self.n_total * self.h)
        ok = status == int(MapStatus.DONE)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = {"mean": ov[..., Y_MEAN_INTEGRAL] / t, "last": ov[..., Y_LAST], "lambda": lam, "t": t}
        out = {k: np.where(ok, v, np.nan) for k, v in out.items()}
        out["status"] = status
        return out

    def result(self) -> TileResult:
        arrays = self.arrays()
        m = self.megno(arrays)
        rejected, rhs = self.costs()
        steps = arrays[2]
        return TileResult(m[self.options.megno_value], m["status"], steps, rejected=rejected, rhs_evaluations=rhs)


def _job(options: MEGNOOptions):
    return functools.partial(MEGNOTile, options=options)


def _check(params, options: MEGNOOptions) -> None:
    check_renorm(params, options.renorm)


def _fit(finite, params, cmap):
    return ColorScale(*SCALE, False, cmap)


def _fit_range(lo, hi, params, cmap):
    return ColorScale(*SCALE, False, cmap)


def _details(params, options: MEGNOOptions) -> dict:
    what = "<Y>(t_max), the time average of Y" if options.megno_value == "mean" else "Y(t_max)"
    return {"definition": ("MEGNO (Cincotta & Simo 2000): Y(t) = (2/t) int_0^t s (d'.d)/(d.d) ds, <Y>(t) = "
                           "(1/t) int_0^t Y ds, d the tangent vector, d(0) = d(theta1); the map holds " + what),
            "regular_value": "2 on quasi-periodic orbits, 0 on stable periodic ones",
            "chaotic_value": "about lambda t / 2, growing linearly",
            "value": options.megno_value, "renorm_steps": options.renorm,
            "threshold": options.megno_threshold}


def _summary(slabs, params, options: MEGNOOptions) -> dict:
    """The fraction of the integrated starts classified chaotic (value above the threshold),
    counted slab by slab."""
    done = chaotic = 0
    for values, status in slabs:
        ok = status == int(MapStatus.DONE)
        done += int(ok.sum())
        chaotic += int((ok & (values > options.megno_threshold)).sum())
    return {"classification": {"threshold": options.megno_threshold, "chaotic_pixels": chaotic, "done_pixels": done,
                               "fraction_chaotic": chaotic / done if done else None,
                               "rule": f"chaotic where the {options.megno_value} MEGNO exceeds the threshold"}}


def _key_head(unit, options: MEGNOOptions) -> str:
    return "MEGNO ⟨Y⟩" if options.megno_value == "mean" else "MEGNO Y(tₘₐₓ)"


MEGNO = MapKind(
    "megno", "MEGNO chaos indicator", "megno", MEGNOOptions, _job, lambda p, o: "",
    nan_means="state or tangent became non-finite", scale="linear", colormap="megno", missing_color=(255, 255, 255),
    status_codes=(Status.ACTIVE, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.DONE), missing_label="non-finite",
    fit=_fit, fit_range=_fit_range, details=_details, check=_check, key_head=_key_head, summary=_summary,
    subtitle=lambda params, o: [("renorm", f"renormalised every {o.renorm} steps")],
    explore_fields=("megno_value",),
    # the tangent's start d(theta1) maps to -d(theta1) on the mirrored start: same growth
    mirror=always_mirrored,
)
