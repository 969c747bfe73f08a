"""Validated run parameters: one frozen value holds everything a map run needs."""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import Any

import numpy as np

from .kernels.models import MODELS
from .kernels.solvers import SOLVERS
from . import systems as _systems
from .systems import ALIASES, SYSTEMS

PRECISIONS = ("float32", "float64")
TIME_UNITS = ("natural", "seconds")
MAX_RES = 1 << 17  # 131072² pixels: beyond any sensible run, catches typos like 10**9
#: most steps a run may take (the device step counters are 64-bit; 2⁶² also keeps t/h exact enough)
MAX_STEPS = 2**62
#: m1 inside this range: the masses are integrated as given; outside it, as (1, m2/m1)
#: (see integration_masses)
MASS_RANGE = (2.0**-24, 2.0**24)


class ParamError(ValueError):
    """A parameter is out of its domain or of the wrong type.

    ``argument`` names the Python argument (``t_max``) and ``option`` the command-line
    option (``--t-max``) that set it; ``str(error)`` names the argument when there is one,
    and the command-line tools report the option."""

    def __init__(self, option: str, message: str, argument: str | None = None):
        super().__init__(f"{argument or option}: {message}")
        self.option = option
        self.message = message
        self.argument = argument


#: RunParams fields whose command-line option is not ``--`` + the name with ``-`` for ``_``
_OPTION_OF = {"center1": "--center", "center2": "--center", "span1": "--span", "span2": "--span", "model": "--system",
              "masses": "--m", "lengths": "--l", "values": "--param"}


def option_of(field: str) -> str:
    """The command-line option that sets RunParams field ``field``."""
    return _OPTION_OF.get(field, "--" + field.replace("_", "-"))


def _error(field: str, message: str) -> ParamError:
    return ParamError(option_of(field), message, argument=field)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _finite(field: str, value: Any) -> float:
    if not _is_real(value):
        raise _error(field, f"expected a number, got {value!r} ({type(value).__name__})")
    x = float(value)
    if not math.isfinite(x):
        raise _error(field, f"must be a finite number, got {value!r}")
    return x


def _positive(field: str, value: Any) -> float:
    x = _finite(field, value)
    if x <= 0.0:
        raise _error(field, f"must be > 0, got {value!r}")
    return x


def integration_masses(m1: float, m2: float) -> tuple[float, float]:
    """The masses the equations are integrated with: ``(m1, m2)`` as given when ``m1`` lies in
    :data:`MASS_RANGE`, else ``(1, m2/m1)``.

    The motion depends only on m2/m1.  Masses far from 1 would square out of range in the
    equations' coefficients (``a b`` of 1e200 masses overflows float64), so those are
    replaced by their ratio: equal masses of any size give the map of unit masses, bit for
    bit.  Masses inside the range are used as given, so their maps are what they always were.
    """
    if MASS_RANGE[0] <= m1 <= MASS_RANGE[1]:
        return m1, m2
    return 1.0, m2 / m1


def mass_scale(m1: float) -> float:
    """Integration masses per given mass (:func:`integration_masses`): 1 when ``m1`` lies in
    :data:`MASS_RANGE`, else ``1/m1``.  Energies in integration units are the given masses'
    energies times this factor."""
    if MASS_RANGE[0] <= m1 <= MASS_RANGE[1]:
        return 1.0
    return 1.0 / m1


def check_coefficients(model: str, precision: str, constants) -> str | None:
    """What is wrong with the equations' coefficients of ``constants`` ``(m1, m2, l1, l2, g)``
    (integration units) in ``precision`` (a phrase that follows "the coefficients"), or
    None when they can be used.

    The right-hand side multiplies coefficients in pairs (``a b − c² cos² Δ``, ``b F1``), so
    each must lie within 2^±(emax/2 − 8) of ``precision``; and ``a b − c²`` (Δ = 0) must
    exceed four ulps of ``a b``, or the 2×2 solve divides by a rounded zero."""
    info = np.finfo(np.float32 if precision == "float32" else np.float64)
    lo, hi = float(np.sqrt(info.tiny)) * 256.0, float(np.sqrt(info.max)) / 256.0
    try:
        k = MODELS[model].host_coefficients(*constants)
    except (OverflowError, ValueError, ZeroDivisionError):
        return "cannot be formed"
    for name, x in zip("abcde", k):
        if not (math.isfinite(x) and lo <= abs(x) <= hi):
            return f"reach {name} = {x:.3g}, outside the {lo:.2g} … {hi:.2g} that {precision} can multiply"
    a, b, c = (info.dtype.type(x) for x in k[:3])
    ab = a * b
    det = ab - c * c
    if not det > 4 * info.eps * ab:
        return f"make the mass matrix singular in {precision} (a b − c² = {float(det):.3g} of a b = {float(ab):.3g})"
    return None


def _whole_pixels(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def normalise_res(res: Any) -> int | tuple[int, int]:
    """The pixel size of a map as :class:`RunParams` keeps it: ``N`` (an int) for an N × N map,
    given as ``N`` or ``(N, N)``; ``(W, H)`` (a tuple of two ints) for a map ``W`` pixels wide
    (θ1, columns) and ``H`` high (θ2, rows), ``W ≠ H``.  A square map keeps the int, so its
    JSON and tile-store key are what they were before maps could be W × H.  Each side is
    1 … :data:`MAX_RES`; anything else is a :class:`ParamError` naming ``res``."""
    if _whole_pixels(res):
        sides = (int(res),)
    elif isinstance(res, (tuple, list)) and len(res) == 2 and all(_whole_pixels(x) for x in res):
        sides = (int(res[0]), int(res[1]))
    else:
        raise _error("res", f"expected a whole number of pixels N (N × N) or a pair W,H (W wide, H high), got "
                     f"{res!r}")
    for name, n in zip(("width", "height") if len(sides) == 2 else ("size",), sides):
        if not 1 <= n <= MAX_RES:
            raise _error("res", f"the {name} must be between 1 and {MAX_RES} pixels, got {n}")
    if len(sides) == 1 or sides[0] == sides[1]:
        return sides[0]
    return sides


def res_dims(res: int | tuple[int, int]) -> tuple[int, int]:
    """``(width, height)`` in pixels of a :func:`normalise_res` size: ``N`` → ``(N, N)``."""
    if isinstance(res, tuple):
        return res
    return (res, res)


def res_text(res: int | tuple[int, int], sep: str = "×") -> str:
    """A map's size in words: ``"720×640"`` (width × height; ``"256×256"`` for a square)."""
    w, h = res_dims(res)
    return f"{w}{sep}{h}"


def parse_res(text: str) -> int | tuple[int, int]:
    """``--res``: ``N`` (an N × N map) or ``W,H`` (W pixels wide, H high), normalised
    (:func:`normalise_res`); a :class:`ParamError` naming ``--res`` for anything else."""
    parts = [x.strip() for x in str(text).split(",")]
    try:
        sides = [int(x) for x in parts]
    except ValueError:
        sides = None
    if sides is None or len(sides) > 2:
        raise ParamError("--res", f"expected N (an N × N map) or W,H (W pixels wide, H high), got {text!r}")
    try:
        return normalise_res(sides[0] if len(sides) == 1 else tuple(sides))
    except ParamError as e:
        raise ParamError("--res", e.message) from None


def _choice(field: str, value: Any, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise _error(field, f"unknown {field.replace('_', ' ')} {value!r}; choose from {', '.join(choices)}")
    return value


def _flag(field: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise _error(field, f"expected True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


@dataclasses.dataclass(frozen=True)
class RunParams:
    """Everything that defines a (θ1, θ2) map run.

    Angles in radians. Times (``t_max``, ``dt``) in the run's time unit:
    ``natural`` is √(l1/g) (Wikipedia's unit; the run is integrated with l1 = g = 1
    and l2 → l2/l1, which is the same motion in that unit), ``seconds`` uses
    g and the lengths as given (SI when g = 9.81 m/s² and lengths in metres).

    The window is ``theta1 ∈ [center1 − span1, center1 + span1]`` and likewise for
    θ2, :attr:`width` × :attr:`height` pixels (pixel centres; columns sweep θ1, rows θ2); it
    must lie inside (−π, π).  ``res`` is ``N`` for an N × N map or ``(W, H)`` for one W pixels
    wide and H high (a square pair is kept as ``N``: :func:`normalise_res`).

    ``model`` names a system of :data:`dpwarp.systems.SYSTEMS` (``point``, ``rod``: the
    two-link systems, ``triple``, ``triple-rod``, ``chain-4``, ``chain-5``).  A system of
    n > 2 links takes its masses and lengths per link from ``masses`` and ``lengths`` (n
    numbers each, default all 1; ``m1, m2, l1, l2`` then follow them), and its map is a
    plane through the angle space: ``plane`` names the two angles (1-based: θ1 is 1) the window's
    θ1 and θ2 axes sweep (with ``omega1``/``omega2`` their start velocities), ``fixed`` the
    start angles of the others (n − 2 radians, default 0), every other velocity 0.
    For two links ``masses``/``lengths`` may stand for ``m1, m2``/``l1, l2``.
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
    res: int | tuple = 256
    t_max: float = 100.0
    dt: float = 0.01
    integrator: str = "rk4"
    precision: str = "float64"
    time_unit: str = "natural"
    energy_skip: bool = True
    fast_math: bool = False
    # adaptive solvers (dopri54, dop853: SOLVERS[integrator].adaptive): per-pendulum error tolerances, state
    # units (radians, radians per time unit); None: 1e-8 (float64) or 1e-5 (float32), atol = rtol/100.
    # With them --dt sets only the progress granularity.
    rtol: float | None = None
    atol: float | None = None
    masses: tuple = ()
    lengths: tuple = ()
    plane: tuple = (1, 2)
    fixed: tuple = ()
    # two-link systems: integrate the equations generated from the Lagrangian instead of the
    # hand-written kernels (the check of one against the other; systems of more links always are)
    generated: bool = False
    # a system from a file (--system FILE.py): its parameters by name, ((name, value), ...) over
    # the file's defaults, integrated as given (the chains take masses, lengths and g instead)
    values: tuple = ()

    def __post_init__(self):
        set_ = functools.partial(object.__setattr__, self)
        model = ALIASES.get(self.model, self.model) if isinstance(self.model, str) else self.model
        if isinstance(model, str) and model.endswith(".py"):
            try:
                _systems.from_file(model)
            except _systems.SystemFileError as e:
                raise _error("model", str(e)) from None
        else:
            set_("model", _choice("model", model, tuple(SYSTEMS)))
        self._links(set_)
        set_("integrator", _choice("integrator", self.integrator, tuple(SOLVERS)))
        set_("precision", _choice("precision", self.precision, PRECISIONS))
        set_("time_unit", _choice("time_unit", self.time_unit, TIME_UNITS))
        for name in ("energy_skip", "fast_math", "generated"):
            set_(name, _flag(name, getattr(self, name)))
        default_rtol = 1e-5 if self.precision == "float32" else 1e-8
        if SOLVERS[self.integrator].adaptive:
            if self.rtol is None:
                set_("rtol", default_rtol)
            set_("rtol", _positive("rtol", self.rtol))
            set_("atol", _positive("atol", self.rtol / 100 if self.atol is None else self.atol))
            eps = 2.0**-23 if self.precision == "float32" else 2.0**-52
            if self.rtol < 10 * eps:
                raise _error("rtol", f"{self.rtol:g} is below 10 ulp of {self.precision} ({10 * eps:.3g}): unreachable")
        else:
            # a fixed-step solver takes no tolerances: given ones are ignored (they must still be
            # numbers), and the defaults are kept, so the run's key does not depend on them
            for name in ("rtol", "atol"):
                if getattr(self, name) is not None:
                    _finite(name, getattr(self, name))
            set_("rtol", default_rtol)
            set_("atol", default_rtol / 100)
        for name in ("m1", "m2", "l1", "l2", "g", "t_max", "dt"):
            set_(name, _positive(name, getattr(self, name)))
        for name in ("m1", "m2"):
            if getattr(self, name) < np.finfo(np.float64).tiny:
                raise _error(name, f"{getattr(self, name):.3g} is below the smallest normal float64 "
                             f"({np.finfo(np.float64).tiny:.3g}); only m2/m1 matters: give the masses in a larger unit")
        for name in ("omega1", "omega2", "center1", "center2"):
            set_(name, _finite(name, getattr(self, name)))
        for name in ("span1", "span2"):
            set_(name, _positive(name, getattr(self, name)))
        for k in ("1", "2"):
            c, s = getattr(self, "center" + k), getattr(self, "span" + k)
            if not -math.pi < c < math.pi:
                raise _error("center" + k, f"θ{k} centre {c:.6g} lies outside (−π, π)")
            if c - s <= -math.pi or c + s >= math.pi:
                raise _error(
                    "span" + k,
                    f"window θ{k} ∈ [{c - s:.6g}, {c + s:.6g}] leaves (−π, π); shrink the span or move the centre",
                )
        set_("res", normalise_res(self.res))
        if self.dt > self.t_max:
            raise _error("dt", f"step {self.dt:.6g} is longer than t_max {self.t_max:.6g}")
        if self.t_max / self.dt > MAX_STEPS:
            raise _error("dt", f"t_max / dt = {self.t_max / self.dt:.3g} steps is beyond {MAX_STEPS:.3g}; raise dt or "
                         "lower t_max")
        self._check_coefficients()

    def _links(self, set_) -> None:
        """Check and normalise ``masses``, ``lengths``, ``plane`` and ``fixed`` for the system's n."""
        system = self.system
        n = system.n
        if n < 2:
            raise _error("model", f"a map sweeps two angles; {self.model} has {n}")
        if not system.chain:
            for name in ("masses", "lengths"):
                if getattr(self, name):
                    raise _error(name, f"{self.model} has no per-link {name}; set its parameters with --param NAME=VALUE "
                                 f"({', '.join(system.parameters)})")
        vals = self.values.items() if isinstance(self.values, dict) else self.values
        try:
            vals = tuple((str(k), v) for k, v in vals)
        except (TypeError, ValueError):
            raise _error("values", f"expected (name, value) pairs, got {self.values!r}") from None
        if vals and system.chain:
            raise _error("values", f"{self.model} takes --m, --l and --g; --param is for systems from a file")
        for k, v in vals:
            if k not in system.parameters:
                raise _error("values", f"{self.model} has no parameter {k!r} (it has {', '.join(system.parameters)})")
        set_("values", tuple(sorted((k, _positive("values", v)) for k, v in vals)))
        for name in ("masses", "lengths", "plane", "fixed"):
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__"):
                raise _error(name, f"expected a sequence of numbers, got {v!r}")
            set_(name, tuple(v))
        for name, first in (("masses", "m"), ("lengths", "l")) if system.chain else ():
            v = getattr(self, name)
            if not v:
                if n > 2:  # the first two links from m1, m2 (l1, l2), the others 1
                    set_(name, (_positive(first + "1", getattr(self, first + "1")),
                                _positive(first + "2", getattr(self, first + "2"))) + (1.0,) * (n - 2))
                continue
            if len(v) != n:
                raise _error(name, f"{self.model} has {n} links: give {n} {name}, got {len(v)}")
            vals = tuple(_positive(name, x) for x in v)
            set_(name, vals if n > 2 else ())
            set_(first + "1", vals[0])
            set_(first + "2", vals[1])
        if n > 2 and system.chain:
            m, l = self.masses, self.lengths
            for name, v in (("masses", m), ("lengths", l)):
                r = max(v) / min(v)
                if r > MASS_RANGE[1]:
                    raise _error(name, f"the {name} span a factor {r:.3g}, beyond {MASS_RANGE[1]:.3g}: give them "
                                 "nearer each other")
            if min(m) < np.finfo(np.float64).tiny:
                raise _error("masses", "a mass is below the smallest normal float64: give the masses in a larger unit")
        sw = self.plane
        if len(sw) != 2 or any(isinstance(a, (bool, np.bool_)) or not isinstance(a, numbers.Integral) for a in sw) \
                or not all(1 <= a <= n for a in sw) or sw[0] == sw[1]:
            raise _error("plane", f"expected two different angles 1 … {n} of {self.model}, got {sw!r}")
        set_("plane", (int(sw[0]), int(sw[1])))
        if n == 2 and self.plane != (1, 2):
            raise _error("plane", "a two-link map sweeps (θ1, θ2): 1,2")
        fx = self.fixed
        if fx and len(fx) != n - 2:
            raise _error("fixed", f"{self.model} has {n - 2} angle(s) besides the swept two: give {n - 2}, got {len(fx)}")
        fx = tuple(_finite("fixed", a) for a in fx) if fx else ()
        if any(not -math.pi < a < math.pi for a in fx):
            raise _error("fixed", f"fixed angles must lie inside (−π, π), got {fx!r}")
        set_("fixed", fx if any(a != 0.0 for a in fx) else ())

    @property
    def width(self) -> int:
        """Pixels across: the columns, θ1 increasing left to right."""
        return res_dims(self.res)[0]

    @property
    def height(self) -> int:
        """Pixels down: the rows, θ2 decreasing top to bottom."""
        return res_dims(self.res)[1]

    @property
    def square(self) -> bool:
        """True for an N × N map (``res`` an int)."""
        return not isinstance(self.res, tuple)

    @property
    def pixels(self) -> int:
        """``width · height``."""
        return self.width * self.height

    @property
    def map_shape(self) -> tuple[int, int]:
        """The shape ``(height, width)`` of the map's arrays (rows, columns)."""
        return (self.height, self.width)

    @property
    def system(self):
        """The :class:`~dpwarp.systems.System` this run integrates."""
        return _systems.get(self.model)

    @property
    def two_link(self) -> bool:
        """True for the hand-written two-link systems (point, rod: every map kind)."""
        return bool(self.system.hand)

    def system_values(self) -> dict:
        """The system's parameters in integration units (``{name: float}``): lengths / l1 and
        g = 1 for ``natural``; masses as given, or / m1 where m1 lies outside :data:`MASS_RANGE`."""
        n = self.system.n
        if not self.system.chain:
            return {**self.system.defaults, **dict(self.values)}
        if n == 2:
            return dict(zip(("m1", "m2", "l1", "l2", "g"), self.physical_constants()))
        scale = mass_scale(self.masses[0])
        out = {f"m{i + 1}": m * scale for i, m in enumerate(self.masses)}
        if self.time_unit == "natural":
            out.update({f"l{i + 1}": x / self.lengths[0] for i, x in enumerate(self.lengths)}, g=1.0)
        else:
            out.update({f"l{i + 1}": x for i, x in enumerate(self.lengths)}, g=self.g)
        return out

    @property
    def axis_names(self) -> tuple[str, str]:
        """ASCII names of the angles the window's axes sweep (``theta1``, ``theta3``)."""
        return tuple(f"theta{a}" for a in self.plane)

    def physics_label(self) -> str:
        """One line naming the system and its parameters (ASCII), for logs and figures."""
        if not self.system.chain:
            return f"{self.system.name}  " + " ".join(f"{k}={v:g}" for k, v in self.system_values().items())
        if self.two_link:
            gen = " (generated)" if self.generated else ""
            return f"{self.model} model{gen}  m1={self.m1:g} m2={self.m2:g} l1={self.l1:g} l2={self.l2:g}"
        n = self.system.n
        fixed = self.start_state()
        others = ", ".join(f"theta{i + 1}={fixed[i]:g}" for i in range(n) if i + 1 not in self.plane)
        return (f"{self.model}  m={','.join(f'{x:g}' for x in self.masses)} l={','.join(f'{x:g}' for x in self.lengths)}"
                f"  plane {self.axis_names[0]},{self.axis_names[1]} ({others})")

    def start_state(self) -> np.ndarray:
        """The start every pixel shares before the swept angles are set: float64 (2n,), the fixed
        angles in the coordinates not swept, zeros elsewhere."""
        n = self.system.n
        y = np.zeros(2 * n)
        others = [i for i in range(n) if i + 1 not in self.plane]
        for i, a in zip(others, self.fixed or (0.0,) * len(others)):
            y[i] = a
        return y

    def _check_coefficients(self) -> None:
        """Refuse physical constants whose equations cannot be evaluated in the run's precision
        (with the masses of :func:`integration_masses`), naming the option to change."""
        if not self.two_link:
            return
        consts = self.physical_constants()
        why = check_coefficients(self.model, self.precision, consts)
        if why is None:
            return
        m1, m2, l1, l2, g = consts
        if check_coefficients(self.model, self.precision, (1.0, 1.0, l1, l2, g)) is None:
            raise _error("m2", f"m2/m1 = {self.m2 / self.m1:.3g}: the equations' coefficients {why}; only the ratio "
                         "matters: give masses nearer each other")
        if self.time_unit == "natural":
            raise _error("l2", f"l2/l1 = {self.l2 / self.l1:.3g}: the equations' coefficients {why}; give lengths "
                         "nearer each other")
        raise _error("l1", f"l1 = {self.l1:.3g}, l2 = {self.l2:.3g}, g = {self.g:.3g}: the equations' coefficients "
                     f"{why}; use --time-unit natural (only l2/l1 matters there) or lengths and g nearer 1")

    # derived values -------------------------------------------------------------------

    @property
    def solver(self):
        """The :class:`~dpwarp.kernels.solvers.Solver` named by ``integrator`` (:data:`~dpwarp.kernels.solvers.SOLVERS`)."""
        return SOLVERS[self.integrator]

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
        if not self.system.chain:
            return self.system.time_unit
        return "sqrt(l1/g)" if self.time_unit == "natural" else "s"

    @property
    def mass_scale(self) -> float:
        """Integration masses per given mass: 1, or ``1/m1`` where ``m1`` lies outside
        :data:`MASS_RANGE` (see :func:`integration_masses`)."""
        return mass_scale(self.m1)

    def physical_constants(self) -> tuple[float, float, float, float, float]:
        """``(m1, m2, l1, l2, g)`` in the integration's units: l1 = g = 1 for ``natural``;
        the masses as given, or ``(1, m2/m1)`` where ``m1`` lies outside :data:`MASS_RANGE`
        (:func:`integration_masses`)."""
        m1, m2 = integration_masses(self.m1, self.m2)
        if self.time_unit == "natural":
            return (m1, m2, 1.0, self.l2 / self.l1, 1.0)
        return (m1, m2, self.l1, self.l2, self.g)

    def theta1_edges(self) -> tuple[float, float]:
        return (self.center1 - self.span1, self.center1 + self.span1)

    def theta2_edges(self) -> tuple[float, float]:
        return (self.center2 - self.span2, self.center2 + self.span2)

    def to_dict(self) -> dict:
        """The fields as a dict; the fields of systems of more than two links are left out
        where they hold their defaults, so two-link runs keep the keys they always had."""
        d = dataclasses.asdict(self)
        for name, default in (("masses", ()), ("lengths", ()), ("plane", (1, 2)), ("fixed", ()), ("generated", False),
                              ("values", ())):
            if d[name] == default:
                del d[name]
            elif isinstance(d[name], tuple):  # as JSON holds it (a key is compared with a saved one)
                d[name] = [list(x) if isinstance(x, tuple) else x for x in d[name]]
        if isinstance(d["res"], tuple):  # [W, H]; a square map keeps its int (its saved keys are unchanged)
            d["res"] = list(d["res"])
        if self.system.key:  # a system from a file: its Lagrangian, so an edited file is another run
            d["system_key"] = self.system.key
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RunParams":
        """The inverse of :meth:`to_dict` (a saved run's ``params``); a system file that changed
        since is refused (ParamError naming ``--system``)."""
        d = dict(d)
        key = d.pop("system_key", None)
        p = cls(**d)
        if key is not None and p.system.key != key:
            raise _error("model", f"{p.model} has changed since this run was made (its Lagrangian differs)")
        return p

    def replace(self, **changes) -> "RunParams":
        return dataclasses.replace(self, **changes)
