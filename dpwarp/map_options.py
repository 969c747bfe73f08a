"""Settings of the sensitivity maps (:class:`MapOptions`) and their cross-checks against a run."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .kernels.solvers import EMBEDDED
from .params import ParamError, RunParams

#: The map kinds dpwarp draws (the registry, :data:`dpwarp.map_kinds.MAP_KINDS`, holds one of each).
KIND_NAMES = ("flip", "ftle", "horizon", "energy", "trust")

FTLE_METHODS = ("tangent", "twin")
TWIN_OFFSETS = ("outward", "plus")
ENERGY_SCALES = ("range", "absolute")
TRUST_ON = ("flip", "state")
TRUST_REFS = ("halfdt", "fp64")

#: Largest growth exponent assumed between renormalisations (λ · renorm · dt must keep ‖v‖ finite).
_LAMBDA_BOUND = 10.0
_MAX_RENORM_TIME = {"float64": 700.0 / _LAMBDA_BOUND / 2.0, "float32": 88.0 / _LAMBDA_BOUND / 2.0}
#: A twin offset must be at least this many ulps of π in the state's precision (offset
#: rounding then changes it by < 1/2048 relative).
_DELTA0_ULPS = 1024


@dataclasses.dataclass(frozen=True)
class MapOptions:
    """Settings of the sensitivity maps (each has the command-line option in brackets).

    ``delta0`` [--delta0] twin offset in θ1, rad (horizon, twin FTLE).
    ``tol`` [--tol] horizon tolerance in angle space, rad, δ0 < tol < π.
    ``renorm`` [--renorm] FTLE renormalisation period, steps (≥ 1).
    ``ftle_method`` [--ftle-method] ``tangent`` (variational equations) or ``twin``.
    ``twin_offset`` [--twin-offset] ``outward`` (mirror-symmetric) or ``plus`` (+δ0 everywhere).
    ``energy_scale`` [--energy-scale] ``range`` (max V − min V) or ``absolute``.
    ``trust_on`` [--trust-on] compare ``flip`` times or the final ``state``.
    ``trust_ref`` [--trust-ref] reference run: ``halfdt`` (dt/2, same precision) or
    ``fp64`` (same dt in float64; needs --precision float32).
    ``trust_tol`` [--trust-tol] agreement tolerance: time units (flip) or rad (state).
    """

    delta0: float = 1e-9
    tol: float = 1e-2
    renorm: int = 10
    ftle_method: str = "tangent"
    twin_offset: str = "outward"
    energy_scale: str = "range"
    trust_on: str = "flip"
    trust_ref: str = "halfdt"
    trust_tol: float = 1e-3

    def __post_init__(self):
        for name, choices in (("ftle_method", FTLE_METHODS), ("twin_offset", TWIN_OFFSETS),
                              ("energy_scale", ENERGY_SCALES), ("trust_on", TRUST_ON), ("trust_ref", TRUST_REFS)):
            if getattr(self, name) not in choices:
                raise ParamError(_opt(name), f"unknown value {getattr(self, name)!r}; choose from {', '.join(choices)}")
        for name in ("delta0", "tol", "trust_tol"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x <= 0:
                raise ParamError(_opt(name), f"must be a finite number > 0, got {x!r}")
            object.__setattr__(self, name, float(x))
        if self.tol >= math.pi:
            raise ParamError("--tol", f"must be below π (angle-space distance), got {self.tol!r}")
        if self.delta0 >= self.tol:
            raise ParamError("--delta0", f"twin offset {self.delta0!r} rad must be smaller than --tol {self.tol!r} rad")
        if isinstance(self.renorm, bool) or not isinstance(self.renorm, (int, np.integer)) or self.renorm < 1:
            raise ParamError("--renorm", f"must be a whole number of steps ≥ 1, got {self.renorm!r}")
        if self.renorm >= 2**30:
            raise ParamError("--renorm", f"must be below 2**30 steps, got {self.renorm!r}")
        object.__setattr__(self, "renorm", int(self.renorm))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _opt(field: str) -> str:
    return "--" + field.replace("_", "-")


def check_options(kind: str, params: RunParams, options: MapOptions) -> None:
    """Cross-checks of ``options`` against ``params`` for map ``kind``; raises ParamError."""
    if kind not in KIND_NAMES:
        raise ParamError("--map", f"unknown map {kind!r}; choose from {', '.join(KIND_NAMES)}")
    uses_twin = kind == "horizon" or (kind == "ftle" and options.ftle_method == "twin")
    if uses_twin:
        eps = float(np.finfo(np.float32 if params.precision == "float32" else np.float64).eps)
        need = _DELTA0_ULPS * eps * math.pi
        if options.delta0 < need:
            raise ParamError("--delta0", f"{options.delta0:g} rad is too small for {params.precision} states "
                             f"(at least {need:.1e} rad, {_DELTA0_ULPS} ulps of π); raise it or use --precision float64")
    if kind == "ftle" and params.integrator not in EMBEDDED:
        # (adaptive: renorm counts accepted steps, whose length the tolerance sets; a
        # tangent that overflows between renormalisations ends its pixel with NONFINITE)
        span = options.renorm * params.h
        limit = _MAX_RENORM_TIME[params.precision]
        if span > limit:
            raise ParamError("--renorm", f"{options.renorm} steps of {params.h:g} = {span:g} time units between "
                             f"renormalisations may overflow {params.precision}; keep it ≤ {limit:g}")
    if kind == "trust" and options.trust_ref == "fp64" and params.precision != "float32":
        raise ParamError("--trust-ref", "fp64 compares a float32 run with float64; it needs --precision float32")
