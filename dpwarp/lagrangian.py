"""Equations of motion from a Lagrangian: SymPy derives them, this module writes them as Warp code.

The paper's method, for any system of ``n`` generalised coordinates ``q`` (angles, radians)
with velocities ``w = q̇`` (radians per time unit) and named constant parameters ``k``::

    L(q, w) = T(q, w) − V(q)
    d/dt ∂L/∂w_i = ∂L/∂q_i      (Euler–Lagrange, i = 1..n)

With ``M(q) = ∂²T/∂w∂w`` (the mass matrix, symmetric positive definite for a physical ``T``)
the equations are linear in the accelerations ``a = q̈``::

    M(q) a = f(q, w),    f_i = ∂L/∂q_i − Σ_j (∂²L/∂w_i∂q_j) w_j

:func:`derive` forms ``M``, ``f`` and the energy ``E = T + V`` symbolically; :func:`emit`
writes them as the source of a Python module of Warp functions (``@wp.func``, generic in the
scalar type like the hand-written models of :mod:`dpwarp.kernels.models`):

* sin and cos of each coordinate are computed once (by the project's ``sincos``, native or
  polynomial); sin and cos of a sum or difference of coordinates come from those by the
  addition theorems, as the hand-written two-link code does;
* common subexpressions are eliminated (``sympy.cse``), those of the parameters alone
  (``m2 l1 l2``) are moved into the parameter vector computed once per thread;
* ``M a = f`` is solved by an unrolled LDLᵀ factorisation (no square root, no pivoting:
  ``M`` is positive definite), one division per coordinate but the first where ``M₀₀`` is
  a product of parameters (a chain's): its inverse is in the coefficient vector;
* the tangent (variational) equations, for the FTLE and the other sensitivity maps: the
  derivative of ``f(y) = (w, a)`` along a tangent vector ``v = (δq, δw)`` is
  ``J v = (δw, δa)`` with ``M δa = r``, ``r = Σ_l (∂f/∂q_l − (∂M/∂q_l) a) δq_l + Σ_l (∂f/∂w_l) δw_l``
  (differentiating ``M a = f``).  The n×2n matrix of ``r`` is derived symbolically from the
  collected expressions (so it uses the same parameter products) with ``a`` as symbols; each of
  ``m`` tangent vectors then costs one n×2n product and one solve with the state's LDLᵀ factors.

:func:`load` writes the module to a cache folder named by a hash of the expressions and
imports it; the same Lagrangian is derived once per machine.  The built-in systems
(:mod:`dpwarp.systems`) ship their generated modules in ``dpwarp.kernels.generated``, so only
a new Lagrangian needs SymPy.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import os
import re
import sys
from pathlib import Path
from typing import Sequence

#: version of the code :func:`emit` writes; part of every cache key
EMIT_VERSION = 3


class LagrangianError(ValueError):
    """A Lagrangian this module cannot turn into equations of motion (one clear message)."""


def _sympy():
    try:
        import sympy
    except ImportError:  # pragma: no cover - sympy is in the test extra
        raise LagrangianError("deriving equations of motion needs SymPy: pip install sympy") from None
    return sympy


@dataclasses.dataclass(frozen=True)
class Lagrangian:
    """``T`` and ``V`` as SymPy expressions of the coordinates ``q``, velocities ``w`` and
    parameters (tuples of SymPy symbols, in their order on the device).

    ``name`` names the generated module; ``T`` must be quadratic in ``w`` with a positive
    definite Hessian (checked numerically by the tests, not here), ``V`` a function of ``q``
    and the parameters only.
    """

    name: str
    T: object
    V: object
    q: tuple
    w: tuple
    params: tuple

    def __post_init__(self):
        sp = _sympy()
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.name):
            raise LagrangianError(f"system name {self.name!r} must be a Python identifier")
        n = len(self.q)
        if n < 1 or len(self.w) != n:
            raise LagrangianError(f"need as many velocities as coordinates, got {n} and {len(self.w)}")
        syms = (*self.q, *self.w, *self.params)
        if not all(isinstance(s, sp.Symbol) for s in syms) or len(set(syms)) != len(syms):
            raise LagrangianError("coordinates, velocities and parameters must be distinct SymPy symbols")
        import keyword

        for p in self.params:
            if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", str(p)) or keyword.iskeyword(str(p)):
                raise LagrangianError(f"parameter name {str(p)!r} must be an ASCII identifier (it names a field)")
        for what, expr in (("T", self.T), ("V", self.V)):
            if not isinstance(expr, sp.Expr):
                raise LagrangianError(f"{what} must be a SymPy expression, got {type(expr).__name__}")
            extra = expr.free_symbols - set(syms)
            if extra:
                raise LagrangianError(f"{what} uses {', '.join(sorted(map(str, extra)))}, which is neither a "
                                      "coordinate, a velocity nor a parameter")
        if self.V.free_symbols & set(self.w):
            raise LagrangianError("V must not depend on the velocities")

    @property
    def n(self) -> int:
        return len(self.q)

    def key(self) -> str:
        """SHA-256 of the expressions, the symbols' order and :data:`EMIT_VERSION` (hex)."""
        sp = _sympy()
        text = "\n".join([f"emit {EMIT_VERSION}", self.name, sp.srepr(self.T), sp.srepr(self.V),
                          *(sp.srepr(s) for s in (*self.q, *self.w, *self.params))])
        return hashlib.sha256(text.encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class Equations:
    """``M`` (n×n SymPy Matrix), ``f`` (n-vector) and ``E`` of :func:`derive`, in the canonical
    symbols ``q0..``, ``w0..`` and the Lagrangian's parameters."""

    lagrangian: Lagrangian
    M: object
    f: object
    E: object


def derive(lag: Lagrangian) -> Equations:
    """The Euler–Lagrange equations ``M(q) q̈ = f(q, q̇)`` and the energy ``T + V`` of ``lag``."""
    sp = _sympy()
    n = lag.n
    q, w = sp.Matrix(lag.q), sp.Matrix(lag.w)
    T, V = sp.expand(lag.T), lag.V
    M = sp.hessian(T, w)
    if any(e.free_symbols & set(lag.w) for e in M):
        raise LagrangianError("T must be quadratic in the velocities (its Hessian in them depends on them)")
    if any(sp.expand(e) != 0 for e in sp.Matrix([T]).jacobian(w).subs({x: 0 for x in lag.w})):
        raise LagrangianError("T must be a quadratic form of the velocities (it has terms linear in them)")
    L = T - V
    dLdw = sp.Matrix([L]).jacobian(w).T
    f = sp.Matrix([L]).jacobian(q).T - dLdw.jacobian(q) * w
    return Equations(lag, M, sp.Matrix([sp.expand(x) for x in f]), T + V)


# --- code generation -----------------------------------------------------------------


class _Printer:
    """Warp source of SymPy expressions whose numbers become literals of the scalar type
    ``type(q0)`` (Python float literals in Warp functions are float32)."""

    def __init__(self, sp, names: dict, like: str):
        self.sp = sp
        self.names = names  # Symbol -> source name
        self.like = like  # a variable of the scalar type

    def num(self, x) -> str:
        v = float(x)
        if v == 1.0:
            return "one"
        return f"type({self.like})({v!r})"

    def __call__(self, e) -> str:
        sp = self.sp
        if e in self.names:
            return self.names[e]
        if e.is_Number:
            if e < 0:
                return f"(-{self.num(-e)})"
            return self.num(e)
        if isinstance(e, sp.Add):
            return "(" + " + ".join(self(t) for t in e.as_ordered_terms()) + ")"
        if isinstance(e, sp.Mul):
            c, rest = e.as_coeff_Mul()
            num, den = [], []
            for fac in sp.Mul.make_args(rest):
                b, x = fac.as_base_exp()
                if x.is_Integer and x < 0:
                    den.append(b if x == -1 else b ** (-x))
                else:
                    num.append(fac)
            parts = [self(f) for f in num] or ["one"]
            body = " * ".join(parts)
            if c != 1 and c != -1:
                body = f"{self.num(abs(c))} * {body}"
            if den:
                body = f"{body} / ({' * '.join(self(d) for d in den)})"
            return f"(-({body}))" if c < 0 else f"({body})"
        if isinstance(e, sp.Pow):
            b, x = e.as_base_exp()
            if x.is_Integer and x > 0:
                s = self(b)
                return "(" + " * ".join([s] * int(x)) + ")"
            if x.is_Integer and x < 0:
                return f"(one / {self(b ** (-x))})"
            if x == sp.Rational(1, 2):
                return f"wp.sqrt({self(b)})"
            return f"wp.pow({self(b)}, {self(x)})"
        for fn, name in ((sp.sin, "wp.sin"), (sp.cos, "wp.cos"), (sp.tan, "wp.tan"), (sp.exp, "wp.exp"),
                         (sp.log, "wp.log")):
            if isinstance(e, fn):
                return f"{name}({self(e.args[0])})"
        raise LagrangianError(f"cannot write {e} ({type(e).__name__}) as Warp code")


def _trig_atoms(sp, exprs, q):
    """``{sin/cos atom: expression in s_i, c_i}`` for the atoms whose argument is an integer
    combination of coordinates (addition theorems; the others stay as calls)."""
    s = [sp.Dummy(f"s{i}") for i in range(len(q))]
    c = [sp.Dummy(f"c{i}") for i in range(len(q))]
    base = {sp.sin(qi): si for qi, si in zip(q, s)} | {sp.cos(qi): ci for qi, ci in zip(q, c)}
    out = {}
    for e in exprs:
        for a in e.atoms(sp.sin, sp.cos):
            arg = a.args[0]
            poly = sp.Poly(arg, *q) if arg.free_symbols <= set(q) else None
            if poly is None or poly.total_degree() != 1 or any(not k.is_Integer for k in poly.coeffs()) \
                    or poly.coeff_monomial(1) != 0:
                continue
            out[a] = sp.expand(sp.expand_trig(a)).xreplace(base) if a not in base else base[a]
    return out, s, c


def _tangent_parts(sp, M_upper, f, upper, q, w, s, c, trig_names, trig_lines):
    """The n×2n matrix ``A`` of the tangent's right-hand side ``r = A (δq, δw)`` (see the module
    docstring), derived from the collected ``M`` (upper triangle) and ``f`` so that it uses
    their atoms and coefficient symbols, with the accelerations as the symbols ``acc``; and the
    trig lines the derivatives need beyond the state's (the sin of a difference whose cos alone
    appeared).  Returns ``(new trig lines, A as a list of n rows of 2n, acc)``."""
    n = len(q)
    back = {d: a for a, d in trig_names.items()}  # dummy -> its sin/cos atom
    back |= {si: sp.sin(qi) for si, qi in zip(s, q)} | {ci: sp.cos(qi) for ci, qi in zip(c, q)}
    forward = {a: d for d, a in back.items()}
    base = {sp.sin(qi): si for qi, si in zip(q, s)} | {sp.cos(qi): ci for qi, ci in zip(q, c)}
    acc = [sp.Dummy(f"a{i}") for i in range(n)]
    Mfull = [[None] * n for _ in range(n)]
    for (i, j), e in zip(upper, M_upper):
        Mfull[i][j] = Mfull[j][i] = e.xreplace(back)
    fq = [e.xreplace(back) for e in f]
    new_lines = []

    def to_atoms(e):
        e = sp.expand(e)
        for a in sorted(e.atoms(sp.sin, sp.cos), key=sp.default_sort_key):
            if a not in forward:
                t = sp.Dummy(f"t{len(trig_lines) + len(new_lines)}")
                new_lines.append((t, sp.expand(sp.expand_trig(a)).xreplace(base)))
                forward[a] = t
        return e.xreplace(forward)

    A = []
    for i in range(n):
        row = [to_atoms(sp.diff(fq[i], q[l]) - sum(sp.diff(Mfull[i][k], q[l]) * acc[k] for k in range(n)))
               for l in range(n)]
        row += [to_atoms(sp.diff(fq[i], w[l])) for l in range(n)]
        A.append(row)
    return new_lines, A, acc


def emit(eqs: Equations) -> str:
    """Python source of a module of Warp functions for ``eqs`` (see the module docstring).

    The module defines ``N`` (coordinates), ``PARAMS`` (parameter names), ``Params`` (a
    ``@wp.struct`` of float64 fields of those names), ``coefficient_vector(p, like)`` (the
    parameter vector in ``like``'s scalar type), ``make_rhs(sincos)`` / ``make_energy(sincos)``
    (``rhs(y, k)``: ``(w, a)`` for ``y = (q, w)``, a vector(2n); ``energy(y, k)``), and
    ``MODEL``, a :class:`~dpwarp.kernels.models.ChainModel`."""
    sp = _sympy()
    lag = eqs.lagrangian
    n, q, w, params = lag.n, lag.q, lag.w, lag.params
    upper = [(i, j) for i in range(n) for j in range(i, n)]
    exprs = [eqs.M[i, j] for i, j in upper] + list(eqs.f) + [eqs.E]

    # sin/cos of coordinates and of their sums/differences, by the addition theorems
    atoms, s, c = _trig_atoms(sp, exprs, q)
    trig_names = {}
    trig_lines = []
    for k, (a, val) in enumerate(sorted(atoms.items(), key=lambda kv: sp.default_sort_key(kv[0]))):
        if val in s or val in c:
            trig_names[a] = val
            continue
        t = sp.Dummy(f"t{len(trig_lines)}")
        trig_lines.append((t, val))
        trig_names[a] = t
    exprs = [e.xreplace(trig_names) for e in exprs]

    # Each expression is a polynomial in the state's atoms (q, w, sin, cos) whose coefficients
    # are products of parameters (m2 l1 l2): those become the coefficient vector, computed once
    # per thread, as the hand-written two-link code's a..e are.
    pset = set(params)
    atoms_z = [*q, *w, *s, *c, *(t for t, _ in trig_lines)]
    coef_of: dict = {}

    def collect(e):
        e = sp.expand(e)
        try:
            P = sp.Poly(e, *atoms_z)
        except sp.PolynomialError:
            return e
        if not all(cf.free_symbols <= pset for cf in P.coeffs()):
            return e
        out = sp.Integer(0)
        for monom, cf in P.terms():
            cf = sp.factor(cf)
            if cf.is_Number:
                k = cf
            elif -cf in coef_of:
                k = -coef_of[-cf]
            else:
                k = coef_of.setdefault(cf, sp.Dummy(f"K{len(coef_of)}"))
            out += k * sp.Mul(*(z ** d for z, d in zip(atoms_z, monom)))
        return out

    exprs = [collect(e) for e in exprs]
    # M00 of a chain is a product of parameters: its inverse, the first pivot's, is one too
    inv_m00 = None
    if exprs[0] in set(coef_of.values()):
        cf = next(k for k, v in coef_of.items() if v == exprs[0])
        inv_m00 = coef_of.setdefault(1 / cf, sp.Dummy("K_inv"))
    kvec = list(coef_of.values())
    coef_replacements, coef_reduced = sp.cse(list(coef_of.keys()), symbols=sp.numbered_symbols("u", cls=sp.Dummy),
                                            order="none")
    coef_defs = list(coef_replacements) + list(zip(kvec, coef_reduced))
    body_defs, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x", cls=sp.Dummy), order="none")
    if not kvec:  # a vector needs a component: carry the first parameter unused
        kvec = [params[0]] if params else []
        coef_defs = []

    tan_lines, A, acc = _tangent_parts(sp, exprs[:len(upper)], exprs[len(upper):len(upper) + n], upper, q, w, s, c,
                                       trig_names, trig_lines)

    names = {}
    for i in range(n):
        names[q[i]] = f"q{i}"
        names[w[i]] = f"w{i}"
    for i in range(n):
        names[s[i]] = f"s{i}"
        names[c[i]] = f"c{i}"
    for k, (t, _) in enumerate(trig_lines):
        names[t] = f"t{k}"
    for k, (sym, _) in enumerate(body_defs):
        names[sym] = f"x{k}"
    cnames = dict(names)
    for p in params:
        cnames[p] = f"p_{p}"
    for k, (sym, _) in enumerate(coef_replacements):
        cnames[sym] = f"u{k}"
    for k, (t, _) in enumerate(tan_lines):
        names[t] = f"t{len(trig_lines) + k}"
    for i, a in enumerate(acc):
        names[a] = f"a{i}"
    tan_defs, tan_reduced = sp.cse([e for row in A for e in row], symbols=sp.numbered_symbols("g", cls=sp.Dummy),
                                   order="none")
    for k, (sym, _) in enumerate(tan_defs):
        names[sym] = f"g{k}"
    for j, p in enumerate(kvec):
        names[p] = f"k{j}"
        cnames.setdefault(p, f"k{j}")
    pr, cpr = _Printer(sp, names, "q0"), _Printer(sp, cnames, "like")

    nm, nf = len(upper), n
    m_exprs, f_exprs, e_expr = reduced[:nm], reduced[nm:nm + nf], reduced[nm + nf]

    L = [f'"""Equations of motion of ``{lag.name}``, generated by dpwarp.lagrangian (do not edit).',
         "",
         f"Coordinates q0..q{n - 1} (radians), velocities w0..w{n - 1} (radians per time unit); the state",
         f"is y = (q0..q{n - 1}, w0..w{n - 1}), a vector({2 * n}) of float32 or float64.",
         "",
         "L = T - V with",
         "",
         f"    T = {sp.sstr(lag.T)}",
         f"    V = {sp.sstr(lag.V)}",
         "",
         f"    coordinates {', '.join(map(str, q))}; velocities {', '.join(map(str, w))}",
         f"    parameters {', '.join(map(str, params))}",
         '"""',
         "",
         "import functools",
         "from typing import Any",
         "",
         "import warp as wp",
         "",
         "from dpwarp.kernels.models import SINCOS, ChainModel",
         "",
         f"N = {n}",
         f"PARAMS = {tuple(str(p) for p in params)!r}",
         f"KEY = {lag.key()!r}",
         "",
         "",
         "@wp.struct",
         "class Params:",
         f'    """The parameters of ``{lag.name}`` (float64)."""',
         "",
         *[f"    {p}: wp.float64" for p in params],
         "",
         "",
         "@wp.func(inline=True)",
         "def coefficient_vector(p: Params, like: Any):",
         '    """The parameters and their products the equations use, in the scalar type of ``like``."""',
         "    one = type(like)(1.0)",
         *[f"    p_{p} = type(like)(p.{p})" for p in params],
         *[f"    {cnames[d]} = {cpr(e)}" for d, e in coef_defs],
         f"    return wp.vector({', '.join(cnames[p] for p in kvec)})",
         ""]

    def header():
        out = [f"        q{i} = y[{i}]" for i in range(n)]
        out += ["        one = type(q0)(1.0)"]
        out += [f"        k{j} = k[{j}]" for j in range(len(kvec))]
        out += [f"        w{i} = y[{n + i}]" for i in range(n)]
        for i in range(n):
            out += [f"        sc{i} = sincos(q{i})", f"        s{i} = sc{i}[0]", f"        c{i} = sc{i}[1]"]
        out += [f"        {names[t]} = {pr(v)}" for t, v in trig_lines]
        return out

    # rhs: M a = f by LDLᵀ, straight-line code
    B = [f"        {names[sym]} = {pr(e)}" for sym, e in body_defs]
    for (i, j), e in zip(upper, m_exprs):
        B.append(f"        M{i}{j} = {pr(e)}")
    for i, e in enumerate(f_exprs):
        B.append(f"        f{i} = {pr(e)}")
    Mn = lambda i, j: f"M{min(i, j)}{max(i, j)}"  # noqa: E731
    for j in range(n):
        d = Mn(j, j) + "".join(f" - L{j}{k} * L{j}{k} * D{k}" for k in range(j))
        B.append(f"        D{j} = {d}")
        B.append(f"        iD{j} = {names[inv_m00]}" if j == 0 and inv_m00 is not None else f"        iD{j} = one / D{j}")
        for i in range(j + 1, n):
            v = Mn(i, j) + "".join(f" - L{i}{k} * L{j}{k} * D{k}" for k in range(j))
            B.append(f"        L{i}{j} = ({v}) * iD{j}")

    def solve(r, z, x):  # M x = r by the factors above (forward, then backward substitution)
        lines = [f"        {z}{i} = {r[i]}" + "".join(f" - L{i}{k} * {z}{k}" for k in range(i)) for i in range(n)]
        lines += [f"        {x}{i} = {z}{i} * iD{i}" + "".join(f" - L{k}{i} * {x}{k}" for k in range(i + 1, n))
                  for i in reversed(range(n))]
        return lines

    B += solve([f"f{i}" for i in range(n)], "z", "a")
    state_out = [f"w{i}" for i in range(n)] + [f"a{i}" for i in range(n)]
    R = ["", "", "@functools.lru_cache(maxsize=None)", "def make_rhs(trig: str = 'native'):",
         '    """``@wp.func rhs(y, k)``: the time derivative ``(w, a)`` of ``y`` (``k``: coefficient_vector)."""',
         "    sincos = SINCOS[trig]", "", "    @wp.func(inline=True)", "    def rhs(y: Any, k: Any):"]
    R += header() + B
    R.append(f"        return type(y)({', '.join(state_out)})")
    R += ["", "    return rhs"]

    # the tangent: (f(y), J v_1, ..., J v_m) of z = (y, v_1..v_m), emitted for m = 1 and m = 2n
    R += ["", "", "@functools.lru_cache(maxsize=None)", "def make_rhs_tangent(trig: str = 'native', m: int = 1):",
          '    """``@wp.func rhs(z, k)`` of ``z = (y, v_1..v_m)``, a vector(2n(1 + m)): ``(f(y), J(y) v_1, ..,',
          "    J(y) v_m)`` with ``J = ∂f/∂y``, one evaluation of the state's terms and LDLᵀ factors for",
          f'    all the vectors; ``m`` is 1 (the FTLE map) or {2 * n} (the Lyapunov spectrum)."""',
          "    sincos = SINCOS[trig]"]
    for idx, m in enumerate((1, 2 * n)):
        body = header() + [f"        {names[t]} = {pr(v)}" for t, v in tan_lines] + B
        body += [f"        {names[sym]} = {pr(e)}" for sym, e in tan_defs]
        outs = list(state_out)
        for j in range(m):
            off = 2 * n * (j + 1)
            body += [f"        v{j}_{i} = y[{off + i}]" for i in range(2 * n)]
            rs = []
            for i in range(n):
                terms = [f"{pr(tan_reduced[i * 2 * n + l])} * v{j}_{l}" for l in range(2 * n)
                         if tan_reduced[i * 2 * n + l] != 0]
                body.append(f"        r{j}_{i} = {' + '.join(terms) if terms else 'type(q0)(0.0)'}")
                rs.append(f"r{j}_{i}")
            body += solve(rs, f"z{j}_", f"d{j}_")
            outs += [f"v{j}_{n + i}" for i in range(n)] + [f"d{j}_{i}" for i in range(n)]
        body.append(f"        return type(y)({', '.join(outs)})")
        R += ["", f"    {'if' if idx == 0 else 'elif'} m == {m}:", "", "        @wp.func(inline=True)",
              "        def rhs_tangent(y: Any, k: Any):"]
        R += ["    " + ln for ln in body]
    R += ["", "    else:", f"        raise ValueError(f'the tangent of {lag.name} is emitted for m = 1 and m = {2 * n}, not {{m}}')",
          "    return rhs_tangent"]

    E = ["", "", "@functools.lru_cache(maxsize=None)", "def make_energy(trig: str = 'native'):",
         '    """``@wp.func energy(y, k)``: the total energy ``T + V`` of ``y``."""',
         "    sincos = SINCOS[trig]", "", "    @wp.func(inline=True)", "    def energy(y: Any, k: Any):"]
    E += header()
    E += [f"        {names[sym]} = {pr(e)}" for sym, e in body_defs]
    E += [f"        return {pr(e_expr)}", "", "    return energy"]

    tail = ["", "", "_rhs = make_rhs()", "_energy = make_energy()", "", "",
            "@wp.func", "def rhs(y: Any, p: Params):",
            '    """The time derivative of ``y`` for the parameters ``p`` (native sin/cos)."""',
            "    return _rhs(y, coefficient_vector(p, y[0]))", "", "",
            "@wp.func", "def energy(y: Any, p: Params):",
            '    """The total energy of ``y`` for the parameters ``p``."""',
            "    return _energy(y, coefficient_vector(p, y[0]))", "", "",
            f"MODEL = ChainModel(name={lag.name!r}, n=N, parameters=PARAMS, Params=Params, rhs=rhs, energy=energy,",
            "                   coefficient_vector=coefficient_vector, coefficient_rhs=make_rhs,",
            "                   coefficient_energy=make_energy, coefficient_rhs_tangent=make_rhs_tangent)", ""]
    return "\n".join(L + R + E + tail)


def cache_folder() -> Path:
    """Where generated modules are kept: ``$DPWARP_CACHE/systems`` or ``~/.cache/dpwarp/systems``."""
    root = os.environ.get("DPWARP_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "dpwarp")
    return Path(root) / "systems"


def load(lag: Lagrangian, folder: Path | None = None):
    """The generated module of ``lag``: derived, written and imported on first use, then
    imported from the cache folder (by the hash of the expressions)."""
    key = lag.key()
    folder = Path(folder) if folder is not None else cache_folder()
    path = folder / f"{lag.name}_{key[:16]}.py"
    if not path.is_file():
        source = emit(derive(lag))
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(source, encoding="utf-8")
            os.replace(tmp, path)
        except OSError as e:
            raise LagrangianError(f"cannot write the generated equations to {folder}: {e.strerror or e}") from None
    return import_file(path, f"dpwarp_generated_{lag.name}_{key[:16]}")


def import_file(path: Path, module_name: str):
    """Import the Python file ``path`` as ``module_name`` (once per process)."""
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception:
        del sys.modules[module_name]
        raise
    return module


def symbols(n: int, params: Sequence[str] = ()):
    """``(q, w, params)``: SymPy symbols ``θ1..θn``, ``ω1..ωn`` and the named parameters (all real)."""
    sp = _sympy()
    q = sp.symbols(" ".join(f"θ{i + 1}" for i in range(n)), real=True, seq=True)
    w = sp.symbols(" ".join(f"ω{i + 1}" for i in range(n)), real=True, seq=True)
    p = sp.symbols(" ".join(params), positive=True, seq=True) if params else ()
    return tuple(q), tuple(w), tuple(p)
