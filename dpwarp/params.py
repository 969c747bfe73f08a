"""Validated run parameters: one frozen value holds everything a map run needs."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .kernels.embedded import EMBEDDED
from .kernels.integrators import INTEGRATORS
from .kernels.models import MODELS

PRECISIONS = ("float32", "float64")
TIME_UNITS = ("natural", "seconds")
MAX_RES = 1 << 17  # 131072² pixels: beyond any sensible run, catches typos like 10**9


class ParamError(ValueError):
    """A parameter is out of its domain. ``option`` names the command-line option."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message


def _finite(option: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParamError(option, f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ParamError(option, f"must be a finite number, got {value!r}")
    return x


def _positive(option: str, value: Any) -> float:
    x = _finite(option, value)
    if x <= 0.0:
        raise ParamError(option, f"must be > 0, got {value!r}")
    return x


@dataclasses.dataclass(frozen=True)
class RunParams:
    """Everything that defines a (θ1, θ2) map run.

    Angles in radians. Times (``t_max``, ``dt``) in the run's time unit:
    ``natural`` is √(l1/g) (Wikipedia's unit; the run is integrated with l1 = g = 1
    and l2 → l2/l1, which is the same motion in that unit), ``seconds`` uses
    g and the lengths as given (SI when g = 9.81 m/s² and lengths in metres).

    The window is ``theta1 ∈ [center1 − span1, center1 + span1]`` and likewise for
    θ2, ``res`` × ``res`` pixels (pixel centres); it must lie inside (−π, π).
    ``dt`` is an upper bound: the run uses ``t_max / ceil(t_max / dt)``.
    ``fast_math`` compiles the flip kernels with CUDA fast math (approximate sin/cos
    and division; about 10× the float32 error, see docs/performance.md).
    """

    model: str = "rod"
    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    g: float = 9.81
    omega1: float = 0.0
    omega2: float = 0.0
    center1: float = 0.0
    center2: float = 0.0
    span1: float = 3.0
    span2: float = 3.0
    res: int = 256
    t_max: float = 100.0
    dt: float = 0.01
    integrator: str = "rk4"
    precision: str = "float64"
    time_unit: str = "natural"
    energy_skip: bool = True
    fast_math: bool = False
    # adaptive integrators (EMBEDDED: dopri54, dop853): per-pendulum error tolerances, state
    # units (radians, radians per time unit); None: 1e-8 (float64) or 1e-5 (float32), atol = rtol/100.
    # With them --dt sets only the progress granularity.
    rtol: float | None = None
    atol: float | None = None

    def __post_init__(self):
        if self.rtol is None:
            object.__setattr__(self, "rtol", 1e-5 if self.precision == "float32" else 1e-8)
        object.__setattr__(self, "rtol", _positive("--rtol", self.rtol))
        object.__setattr__(self, "atol", _positive("--atol", self.rtol / 100 if self.atol is None else self.atol))
        eps = 2.0**-23 if self.precision == "float32" else 2.0**-52
        if self.integrator in EMBEDDED and self.rtol < 10 * eps:
            raise ParamError("--rtol", f"{self.rtol:g} is below 10 ulp of {self.precision} ({10 * eps:.3g}): unreachable")
        if self.model not in MODELS:
            raise ParamError("--model", f"unknown model {self.model!r}; choose from {', '.join(MODELS)}")
        if self.integrator not in INTEGRATORS and self.integrator not in EMBEDDED:
            raise ParamError(
                "--integrator", f"unknown integrator {self.integrator!r}; choose from {', '.join([*INTEGRATORS, *EMBEDDED])}"
            )
        if self.precision not in PRECISIONS:
            raise ParamError("--precision", f"unknown precision {self.precision!r}; choose from {', '.join(PRECISIONS)}")
        if self.time_unit not in TIME_UNITS:
            raise ParamError("--time-unit", f"unknown time unit {self.time_unit!r}; choose from {', '.join(TIME_UNITS)}")
        for name in ("m1", "m2", "l1", "l2", "g", "t_max", "dt"):
            object.__setattr__(self, name, _positive("--" + name.replace("_", "-"), getattr(self, name)))
        for name in ("omega1", "omega2", "center1", "center2"):
            object.__setattr__(self, name, _finite("--" + name, getattr(self, name)))
        for name in ("span1", "span2"):
            object.__setattr__(self, name, _positive("--" + name, getattr(self, name)))
        for k in ("1", "2"):
            c, s = getattr(self, "center" + k), getattr(self, "span" + k)
            if c - s <= -math.pi or c + s >= math.pi:
                raise ParamError(
                    "--span" + k,
                    f"window θ{k} ∈ [{c - s:.6g}, {c + s:.6g}] leaves (−π, π); shrink the span or move the centre",
                )
        if isinstance(self.res, bool) or not isinstance(self.res, int):
            try:
                res = int(self.res)
            except (TypeError, ValueError):
                raise ParamError("--res", f"expected a whole number of pixels, got {self.res!r}") from None
            if res != self.res:
                raise ParamError("--res", f"expected a whole number of pixels, got {self.res!r}")
            object.__setattr__(self, "res", res)
        if not 1 <= self.res <= MAX_RES:
            raise ParamError("--res", f"must be between 1 and {MAX_RES}, got {self.res}")
        if self.dt > self.t_max:
            raise ParamError("--dt", f"step {self.dt} is longer than --t-max {self.t_max}")
        if self.n_steps > 2**62:
            raise ParamError("--dt", f"{self.n_steps} steps is absurd; raise --dt or lower --t-max")

    # derived values -------------------------------------------------------------------

    @property
    def n_steps(self) -> int:
        """Number of equal steps that reach ``t_max`` with a step no longer than ``dt``."""
        return max(1, math.ceil(self.t_max / self.dt - 1e-9))

    @property
    def h(self) -> float:
        """The step actually used (time units)."""
        return self.t_max / self.n_steps

    @property
    def time_unit_label(self) -> str:
        return "sqrt(l1/g)" if self.time_unit == "natural" else "s"

    def physical_constants(self) -> tuple[float, float, float, float, float]:
        """``(m1, m2, l1, l2, g)`` in the integration's units (l1 = g = 1 for ``natural``)."""
        if self.time_unit == "natural":
            return (self.m1, self.m2, 1.0, self.l2 / self.l1, 1.0)
        return (self.m1, self.m2, self.l1, self.l2, self.g)

    def theta1_edges(self) -> tuple[float, float]:
        return (self.center1 - self.span1, self.center1 + self.span1)

    def theta2_edges(self) -> tuple[float, float]:
        return (self.center2 - self.span2, self.center2 + self.span2)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def replace(self, **changes) -> "RunParams":
        return dataclasses.replace(self, **changes)
