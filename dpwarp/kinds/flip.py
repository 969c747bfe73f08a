"""The flip-time map: the time until either arm first passes the upright position."""

from __future__ import annotations

from ..kernels.status import Status
from ..map_jobs import FlipTile
from ..render import flip_time_image
from .base import MapKind, NoOptions, always_mirrored, time_label, time_scale


def _image(values, status, scale, miss):
    """Flip times on the log scale exactly as :func:`dpwarp.render.flip_time_image` draws them."""
    return flip_time_image(values, scale.hi, scale.colormap, never_color=miss, t_min=scale.lo)


def _job(options):
    return FlipTile


def _scale_limits(lo, hi):
    """flip_time_image draws its log scale from max(min(lo, 0.999·hi), 1e-6·hi) to hi."""
    if lo < hi * 1e-6 or lo > hi * 0.999:
        return f"the flip map's log scale is drawn from HI/1e6 to 0.999·HI: LO must be between {hi * 1e-6:g} and " \
               f"{hi * 0.999:g}, got {lo:g}"
    return ""


_fit, _fit_range = time_scale(lambda p: p.t_max * 1e-6, lambda p: p.t_max * 1e-4)

FLIP = MapKind(
    "flip", "flip time", "flip time", NoOptions, _job, lambda p, o: time_label(p),
    nan_means="no flip within t_max (or energy too low to ever flip)", scale="log", colormap="viridis",
    missing_color=(0, 0, 0), status_codes=tuple(Status), missing_label="no flip by tₘₐₓ",
    symbol="flip time",
    fit=_fit, fit_range=_fit_range, image=_image, renders=("log", "bands"),
    mirror=always_mirrored,
    scale_limits=_scale_limits,
)
