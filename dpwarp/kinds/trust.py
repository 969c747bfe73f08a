"""The numerical trust map: where the run at dt and a reference (dt/2, or float64; rtol/10
for adaptive steps) agree, as a mask of status codes."""

from __future__ import annotations

import dataclasses
import functools

from ..kernels.status import MapStatus, Status
from ..map_jobs import TrustTile, is_adaptive
from ..params import ParamError
from ..typeset import number
from .base import KindOptions, MapKind, always_mirrored, categorical_image, option, time_label

TRUST_ON = ("flip", "state")
TRUST_REFS = ("halfdt", "fp64")

TRUSTED_CODES = (int(MapStatus.TRUSTED), int(MapStatus.TRUSTED_NO_FLIP), int(Status.LOW_ENERGY))
#: the codes a trust map compared on the final state (``trust_on="state"``) can take
TRUST_STATE_CODES = (int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED), int(Status.NONFINITE))

#: Categorical colours of the trust mask (BGR) and their labels (ASCII: the JSON beside a map keys
#: its palette by them; :func:`legend` words them for the comparison made).
TRUST_PALETTE = (
    (int(MapStatus.TRUSTED), (90, 170, 40), "trusted: same flip/state"),
    (int(MapStatus.TRUSTED_NO_FLIP), (200, 225, 185), "trusted: no flip in either"),
    (int(Status.LOW_ENERGY), (235, 235, 235), "trusted: energy too low to flip"),
    (int(MapStatus.UNTRUSTED), (60, 40, 215), "untrusted: results differ"),
    (int(MapStatus.UNTRUSTED_ONE_FLIP), (0, 150, 255), "untrusted: only one run flipped"),
    (int(Status.NONFINITE), (0, 0, 0), "non-finite state"),
)


@dataclasses.dataclass(frozen=True)
class TrustOptions(KindOptions):
    """``trust_on``: compare ``flip`` times or the final ``state``; ``trust_ref``: the
    reference run, ``halfdt`` (dt/2, same precision) or ``fp64`` (same dt in float64; needs
    float32); ``trust_tol``: agreement tolerance, time units (flip) or rad (state)."""

    trust_on: str = option("flip", "compare the flip times or the final state (default %(default)s)", choices=TRUST_ON)
    trust_ref: str = option("halfdt", "halfdt: against dt/2 in the same precision; fp64: float32 run against float64 "
                            "at the same dt (default %(default)s)", choices=TRUST_REFS)
    trust_tol: float = option(1e-3, "agreement tolerance: time units (--trust-on flip) or rad (state) "
                              "(default %(default)g)", number="float")


def _job(options: TrustOptions):
    return functools.partial(TrustTile, options=options)


def _check(params, options: TrustOptions) -> None:
    if options.trust_ref == "fp64" and params.precision != "float32":
        raise ParamError("--trust-ref", "fp64 compares a float32 run with float64; it needs --precision float32")


#: the legend's labels where they depend on what is compared (else :data:`TRUST_PALETTE`'s)
_LABELS = {
    "flip": {int(MapStatus.TRUSTED): "trusted: same flip time",
             int(MapStatus.UNTRUSTED): "untrusted: flip times differ"},
    "state": {int(MapStatus.TRUSTED): "trusted: same final angles",
              int(MapStatus.UNTRUSTED): "untrusted: angles differ"},
}


def legend(options: TrustOptions) -> tuple:
    """The ``(code, bgr, label)`` entries of the trust mask's key: every code of
    :data:`TRUST_PALETTE`, or those a comparison of final states can give, each labelled
    for the comparison made."""
    labels = _LABELS[options.trust_on]
    return tuple((c, color, labels.get(c, label)) for c, color, label in TRUST_PALETTE
                 if options.trust_on == "flip" or c in TRUST_STATE_CODES)


def _key_head(unit: str, options: TrustOptions) -> str:
    """The tolerance is where the trust map's unit means something."""
    what = "flip times" if options.trust_on == "flip" else "final angles"
    return f"{what} agree within {number(options.trust_tol)} {unit}"


def _subtitle(options: TrustOptions) -> list:
    return [("trust_ref", "reference: half the step" if options.trust_ref == "halfdt" else "reference: float64")]


def _image(values, status, scale, miss):
    return categorical_image(status, TRUST_PALETTE)


def _details(params, options: TrustOptions) -> dict:
    if is_adaptive(params):
        ref = "rtol/10" if options.trust_ref == "halfdt" else "float64 at the same rtol"
        run = "run at rtol vs "
    else:
        ref = "dt/2" if options.trust_ref == "halfdt" else "float64 at the same dt"
        run = "run at dt vs "
    return {"definition": (run + ref
                           + (": |flip time difference|" if options.trust_on == "flip" else
                              ": torus distance of the final (theta1, theta2)")),
            "trust_on": options.trust_on, "trust_ref": options.trust_ref, "trust_tol": options.trust_tol,
            "trusted_codes": list(TRUSTED_CODES),
            "palette_bgr": {label: list(color) for _, color, label in TRUST_PALETTE}}


TRUST = MapKind(
    "trust", "numerical trust", "trust", TrustOptions, _job,
    lambda p, o: (time_label(p) if o.trust_on == "flip" else "rad"),
    nan_means="not compared (no flip in one or both runs, low energy, or non-finite)", scale="categorical",
    colormap="", missing_color=(0, 0, 0),
    status_codes=(Status.ACTIVE, Status.LOW_ENERGY, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.TRUSTED,
                  MapStatus.TRUSTED_NO_FLIP, MapStatus.UNTRUSTED, MapStatus.UNTRUSTED_ONE_FLIP),
    image=_image, legend=legend, details=_details, check=_check,
    key_head=_key_head, subtitle=_subtitle, explore_fields=("trust_on", "trust_ref", "trust_tol"),
    # both runs are mirrored with the start; the wrapped angle difference is odd bit for bit
    mirror=always_mirrored,
)
