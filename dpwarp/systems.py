"""Systems: the one description of each pendulum's physics that the rest of dpwarp reads.

A :class:`System` is a value: its number of coordinates ``n`` (the state is ``2n`` numbers:
angles in radians, then angular velocities in radians per time unit), its named parameters
with defaults, its Lagrangian (SymPy, :mod:`dpwarp.lagrangian`), the device functions
generated from it (and, for the two-link systems, the hand-written kernels of
:mod:`dpwarp.kernels.models`, checked against the generated ones), the least energy at
which an arm can stand upright, and its natural time unit.

Built-ins (:data:`SYSTEMS`), each a chain of links hanging from a fixed pivot and swinging
in a vertical plane, angles from the downward vertical, counter-clockwise positive:

* ``point``: the paper's double pendulum, point masses m1, m2 on massless rods l1, l2;
* ``rod``: two uniform rods (Wikipedia's flip-time image);
* ``triple``: three point masses on massless rods;
* ``triple-rod``: three uniform rods;
* ``chain-N`` (N = 2..5): N point masses on massless rods.

Point masses ``m_k`` at the ends of massless rods ``l_k``: with ``μ_ij = Σ_{k ≥ max(i, j)} m_k``::

    T = ½ Σ_ij μ_ij l_i l_j ω_i ω_j cos(θ_i − θ_j)
    V = −g Σ_j l_j cos θ_j Σ_{k ≥ j} m_k

Uniform rods (mass ``m_k``, length ``l_k``, centre at ``l_k/2``, ``I = m_k l_k²/12`` about it):
rod k's centre moves with ``Σ_{j<k} l_j ω_j e_j + (l_k/2) ω_k e_k`` (``e_j`` the unit vector
normal to rod j), so::

    T = ½ Σ_k m_k |v_k|² + ½ Σ_k (m_k l_k²/12) ω_k²
    V = −g Σ_k m_k (Σ_{j<k} l_j cos θ_j + (l_k/2) cos θ_k)

Both potentials have the form ``V = −Σ_j C_j cos θ_j`` with every ``C_j > 0``, so an arm can
reach the upright ``θ_k = ±π`` only where the energy is at least
``min_k (C_k − Σ_{j≠k} C_j)`` (:meth:`System.flip_energy`; for two links ``−|d − e|``).
Parameters are given per link (``m1, m2, m3, l1, l2, l3``) and ``g``; the time unit is
``√(l1/g)`` when the tools integrate in natural units.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import math
import os
import runpy
from pathlib import Path
from typing import Callable, Mapping

from .kernels.models import MODELS as HAND_MODELS


def _chain_parameters(n: int) -> tuple[str, ...]:
    return tuple(f"m{i + 1}" for i in range(n)) + tuple(f"l{i + 1}" for i in range(n)) + ("g",)


def _chain_defaults(n: int) -> dict:
    return {**{f"m{i + 1}": 1.0 for i in range(n)}, **{f"l{i + 1}": 1.0 for i in range(n)}, "g": 9.81}


def _point_weights(n: int, v: Mapping) -> list[float]:
    """``C_j = g l_j Σ_{k≥j} m_k`` of ``V = −Σ C_j cos θ_j`` for point masses."""
    return [v["g"] * v[f"l{j + 1}"] * sum(v[f"m{k + 1}"] for k in range(j, n)) for j in range(n)]


def _rod_weights(n: int, v: Mapping) -> list[float]:
    """``C_j = g l_j (m_j/2 + Σ_{k>j} m_k)`` for uniform rods."""
    return [v["g"] * v[f"l{j + 1}"] * (0.5 * v[f"m{j + 1}"] + sum(v[f"m{k + 1}"] for k in range(j + 1, n)))
            for j in range(n)]


def chain_lagrangian(name: str, n: int, rods: bool):
    """The :class:`~dpwarp.lagrangian.Lagrangian` of a chain of ``n`` point masses or uniform
    rods (formulas in the module docstring)."""
    import sympy as sp

    from .lagrangian import Lagrangian, symbols

    q, w, p = symbols(n, _chain_parameters(n))
    m, l, g = p[:n], p[n:2 * n], p[2 * n]
    half = sp.Rational(1, 2)
    T = sp.Integer(0)
    V = sp.Integer(0)
    if not rods:
        for i in range(n):
            for j in range(n):
                mu = sum(m[k] for k in range(max(i, j), n))
                T += half * mu * l[i] * l[j] * w[i] * w[j] * sp.cos(q[i] - q[j])
            V -= g * l[i] * sp.cos(q[i]) * sum(m[k] for k in range(i, n))
    else:
        for k in range(n):
            arm = [l[j] for j in range(k)] + [half * l[k]]  # the lever of each joint on rod k's centre
            for i in range(k + 1):
                for j in range(k + 1):
                    T += half * m[k] * arm[i] * arm[j] * w[i] * w[j] * sp.cos(q[i] - q[j])
            T += half * m[k] * l[k] ** 2 / 12 * w[k] ** 2
            V -= g * m[k] * sum(arm[j] * sp.cos(q[j]) for j in range(k + 1))
    return Lagrangian(name.replace("-", "_"), T, V, q, w, p)


@dataclasses.dataclass(frozen=True)
class System:
    """One pendulum system (a value; see the module docstring).

    ``parameters`` in device order with ``defaults``; ``lagrangian()`` builds the SymPy
    description; ``module`` names the shipped generated module (``dpwarp.kernels.generated.X``)
    or is empty (generated into the cache on first use); ``hand`` names a hand-written
    two-link model of :data:`dpwarp.kernels.models.MODELS` that stands for the generated code
    where it exists (a checked fast path); ``weights(values)`` the ``C_j`` of ``V = −Σ C_j cos θ_j``
    when the potential has that form (else None: no energy skip).
    """

    name: str
    description: str
    n: int
    parameters: tuple[str, ...]
    defaults: Mapping[str, float]
    lagrangian: Callable
    module: str = ""
    hand: str = ""
    weights: Callable | None = None
    time_unit: str = "√(l1/g)"
    #: what a figure's title calls it ("triple pendulum of point masses")
    title: str = ""
    #: a chain of links with per-link masses m1.. and lengths l1.. and g (the built-ins); else
    #: its parameters are set by name (``--param k=0.3``) and integrated as given
    chain: bool = True
    #: the hash of its Lagrangian for a system from a file or from_lagrangian ("" for the
    #: built-ins): part of a run's key, so that an edited file never reuses another's tiles
    key: str = ""

    @property
    def dim(self) -> int:
        """State length 2n."""
        return 2 * self.n

    @property
    def angles(self) -> tuple[str, ...]:
        return tuple(f"θ{i + 1}" for i in range(self.n))

    def values(self, **given) -> dict:
        """Every parameter: ``given`` over the defaults (each a finite number > 0)."""
        unknown = set(given) - set(self.parameters)
        if unknown:
            raise ValueError(f"{self.name} has no parameter {', '.join(sorted(unknown))} "
                             f"(it has {', '.join(self.parameters)})")
        out = {k: float(given.get(k, v)) for k, v in self.defaults.items()}
        for k, v in out.items():
            if not math.isfinite(v) or v <= 0:
                raise ValueError(f"{k} must be a finite number > 0, got {v!r}")
        return out

    @functools.cached_property
    def generated(self):
        """The :class:`~dpwarp.kernels.models.ChainModel` generated from the Lagrangian."""
        if self.module:
            return importlib.import_module(self.module).MODEL
        from .lagrangian import load

        return load(self.lagrangian()).MODEL

    @property
    def model(self):
        """The device model the engine runs: the hand-written one where there is one."""
        return HAND_MODELS[self.hand] if self.hand else self.generated

    def flip_energy(self, values: Mapping) -> float | None:
        """Least total energy at which an arm can reach ±π (None where it is not known): below
        it no start can ever flip.  Same energy unit as the model's ``energy``."""
        if self.weights is None:
            return None
        c = self.weights(self.n, values)
        if c is None:
            return None
        return min(ck - (sum(c) - ck) for ck in c)


def _chain_system(name, description, n, rods, module="", hand=""):
    what = {2: "double pendulum", 3: "triple pendulum"}.get(n)
    title = (f"{what} of {'two ' if n == 2 and rods else ''}{'uniform rods' if rods else 'point masses'}" if what
             else f"chain of {n} {'uniform rods' if rods else 'point masses'}")
    return System(name, description, n, _chain_parameters(n), _chain_defaults(n),
                  functools.partial(chain_lagrangian, name, n, rods), module=module, hand=hand,
                  weights=_rod_weights if rods else _point_weights, title=title)


_GEN = "dpwarp.kernels.generated."
SYSTEMS: dict[str, System] = {s.name: s for s in (
    _chain_system("point", "point masses m1, m2 on massless rods l1, l2 (the paper's system)", 2, False,
                  _GEN + "point", hand="point"),
    _chain_system("rod", "uniform rods of masses m1, m2 and lengths l1, l2 (Wikipedia's flip-time image)", 2,
                  True, _GEN + "rod", hand="rod"),
    _chain_system("triple", "three point masses on massless rods (the triple pendulum)", 3, False,
                  _GEN + "triple"),
    _chain_system("triple-rod", "three uniform rods", 3, True, _GEN + "triple_rod"),
    *(_chain_system(f"chain-{k}", f"a chain of {k} point masses on massless rods", k, False,
                    _GEN + f"chain_{k}") for k in (4, 5)),
)}
"""The built-in systems by name (``chain-2`` and ``chain-3`` are ``point`` and ``triple``)."""

ALIASES = {"chain-2": "point", "chain-3": "triple"}


def get(name: str) -> System:
    """The built-in system ``name`` (or an alias), or the system a ``.py`` file defines
    (:func:`from_file`); ValueError naming the choices."""
    if isinstance(name, str) and name.endswith(".py"):
        return from_file(name)
    key = ALIASES.get(name, name)
    if key not in SYSTEMS:
        raise ValueError(f"unknown system {name!r} (choose from {', '.join([*SYSTEMS, *ALIASES])}, or a FILE.py "
                         "that defines T and V)")
    return SYSTEMS[key]


class SystemFileError(ValueError):
    """A system file that cannot be used (one clear message)."""


def _potential_weights(lag):
    """``weights(n, values)`` giving the ``C_j`` of ``V = const − Σ C_j cos θ_j`` when ``lag``'s
    potential has that form with every ``C_j`` > 0 at ``values`` (else None: no energy skip)."""
    import sympy as sp

    V = sp.expand(lag.V)
    cs = [-V.coeff(sp.cos(qi)) for qi in lag.q]
    rest = sp.expand(V + sum(c * sp.cos(qi) for c, qi in zip(cs, lag.q)))
    qset = set(lag.q)
    if rest.free_symbols & qset or any(c.free_symbols & qset for c in cs) or any(c == 0 for c in cs):
        return None
    f = sp.lambdify(lag.params, cs, "math")
    names = [str(p) for p in lag.params]

    def weights(n, values):
        c = [float(x) for x in f(*[values[k] for k in names])]
        return c if all(x > 0 and math.isfinite(x) for x in c) else None

    return weights


def from_lagrangian(name: str, T, V, q, w, params: Mapping, *, description: str = "", title: str = "",
                    time_unit: str = "time unit") -> System:
    """A :class:`System` from ``T`` and ``V`` (SymPy expressions of the coordinate symbols ``q``,
    velocity symbols ``w`` and parameter symbols, the keys of ``params`` with their default
    values, finite and > 0).  Its equations are derived, written and cached on first use
    (:func:`dpwarp.lagrangian.load`); runs integrate it in its own units (``time_unit``)."""
    from .lagrangian import Lagrangian, LagrangianError

    syms = tuple(params)
    defaults = {}
    for sym, v in params.items():
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise SystemFileError(f"parameter {sym} has default {v!r}: expected a number") from None
        if not (math.isfinite(x) and x > 0):
            raise SystemFileError(f"parameter {sym} has default {v!r}: expected a finite number > 0")
        defaults[str(sym)] = x
    try:
        lag = Lagrangian(name.replace("-", "_").replace(".", "_"), T, V, tuple(q), tuple(w), syms)
    except LagrangianError as e:
        raise SystemFileError(str(e)) from None
    return System(name, description or f"{name}, from its Lagrangian", lag.n, tuple(defaults), defaults,
                  lambda: lag, weights=_potential_weights(lag), time_unit=time_unit, title=title or name,
                  chain=False, key=lag.key())


_FILES: dict = {}


def from_file(path: str) -> System:
    """The system a Python file defines: ``q`` and ``w`` (tuples of SymPy symbols: the angles,
    radians, and their velocities), ``params`` (``{symbol: default}``), ``T`` and ``V`` (SymPy
    expressions); optional ``NAME``, ``DESCRIPTION``, ``TIME_UNIT``.  Loaded once per content
    (an edited file is read again); errors are :class:`SystemFileError` with one line."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise SystemFileError(f"cannot read {path}: {e.strerror or e}") from None
    cache_key = (os.path.abspath(p), hashlib.sha256(data).hexdigest())
    if cache_key in _FILES:
        return _FILES[cache_key]
    try:
        ns = runpy.run_path(str(p))
    except ImportError as e:
        if (e.name or "").split(".")[0] == "sympy" or "sympy" in str(e):
            raise SystemFileError(f"{path} needs SymPy to derive its equations: pip install sympy") from None
        raise SystemFileError(f"{path} failed to run: {type(e).__name__}: {e}") from None
    except Exception as e:  # the user's file: any error in it is reported in one line
        raise SystemFileError(f"{path} failed to run: {type(e).__name__}: {e}") from None
    missing = [k for k in ("q", "w", "params", "T", "V") if k not in ns]
    if missing:
        raise SystemFileError(f"{path} must define q, w, params, T and V (SymPy); it lacks {', '.join(missing)}")
    if not isinstance(ns["params"], Mapping):
        raise SystemFileError(f"{path}: params must be a dict {{symbol: default value}}")
    system = from_lagrangian(str(ns.get("NAME", p.stem)), ns["T"], ns["V"], ns["q"], ns["w"], ns["params"],
                             description=str(ns.get("DESCRIPTION", f"the system of {p.name}")),
                             time_unit=str(ns.get("TIME_UNIT", "time unit")))
    system = dataclasses.replace(system, name=str(path))  # runs name the file, so the command reproduces
    _FILES[cache_key] = system
    return system


def generated_source(system: System) -> str:
    """The source of ``system``'s generated module, derived afresh (needs SymPy)."""
    from .lagrangian import derive, emit

    return emit(derive(system.lagrangian()))
