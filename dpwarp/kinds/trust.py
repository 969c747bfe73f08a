"""The numerical trust map: where the run at dt and a reference agree, as a mask of status codes.

``--trust-on`` names what is compared.  ``flip`` and ``state`` judge the flip map (its flip
times; the final angles of a run to t_max) against dt/2 or float64 (rtol/10 for adaptive
steps).  ``ftle``, ``lyapunov`` and ``megno`` judge a value map: the trust map is the
named map computed twice, by that map's own tile job and kernels, at the run's settings
(run A) and at a reference (run B), compared pixel by pixel:

* ``--trust-ref halfdt``: B takes steps of dt/2 (the same renormalisation *times*: its
  ``--renorm`` is doubled, so only the integration differs); with adaptive steps B is the
  same pair at rtol/10 (same atol, same ``--renorm`` in accepted steps);
* ``fp64``: B is float64 at the same dt (or tolerances); A must be float32;
* ``renorm``: B renormalises half as often (``--renorm`` doubled, same dt): the
  exponents and MEGNO do not depend on the renormalisation period in exact arithmetic
  (tangent method: the tangent equations are linear; QR of the product of the steps'
  matrices has the product of their R diagonals), so B differs from A by rounding, or,
  for the twin FTLE, by the twin's nonlinearity.

The comparison and its tolerance ``--trust-tol`` (absolute) are in the value's unit:

* ``ftle``: |λ_A − λ_B| ≤ tol, 1/time unit (default 1e-3: a hundredth of the smallest
  exponent of the chaotic sea, λ ≈ 0.1–1, that the maps tell from regular starts, whose
  λ(T) goes to 0 like 1/T);
* ``lyapunov``: max over the 2n exponents, column by column of the QR (both runs take the
  same columns), |λ_A,j − λ_B,j| ≤ tol, 1/time unit;
* ``megno``: both runs classify the start alike at ``--megno-threshold`` (chaotic where
  the value exceeds it) **and** |Y_A − Y_B| ≤ tol (dimensionless).  Both, because MEGNO is
  read two ways: as the classification the map's JSON counts, which a pair straddling
  the threshold contradicts however close its values are, and as the number drawn, whose
  colour a change beyond tol moves although both runs agree on the class (a chaotic
  start's ⟨Y⟩ ≈ λt/2 differs between runs that have separated while both stay above 3).

Codes: ``TRUSTED`` / ``UNTRUSTED`` where both runs reached t_max (``DONE``), the value
being the difference compared; ``NONFINITE`` where either run's state or tangent became
non-finite; ``STEP_LIMIT`` where either adaptive run hit its minimum step.  The key (figure,
atlas, explorer, the JSON's palette) lists the codes the run can give (:func:`legend_codes`:
the step limit with adaptive steps only).  The explorer offers the judged map's options only
where ``trust_on`` names that map (the kind's ``explore_by``).

Why trust_on values of the one trust kind and not a kind of their own: the question, the
codes, the palette, the reference runs and the option names (``--trust-ref``,
``--trust-tol``) are the trust map's, and only what is compared changes; one kind keeps
``--map trust`` the one answer to "can this map be believed", with the judged map named by
``--trust-on``.  The judged map's own options (``--renorm``, ``--ftle-method``,
``--delta0``, ``--twin-offset``, ``--megno-value``, ``--megno-threshold``) are fields of
this kind too (shared with that kind: same flag, default and check), so they enter the
trust map's tile-store key where they are read; its tile job is the judged kind's job
twice (:class:`ValueTrustTile`), so a new value kind is judged by one entry in
:data:`VALUE_TRUST` (and, where it has options of its own, their fields here).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import numpy as np

from ..kernels.options import KernelOptions
from ..kernels.status import MapStatus, Status
from ..map_jobs import PairTile, TrustTile, flip_energy_bound, is_adaptive, transient_start
from ..params import ParamError
from ..tile_job import TileResult
from ..typeset import number
from .base import KindOptions, MapKind, always_mirrored, categorical_image, check_renorm, option, time_label
from .ftle import FTLE, FTLEOptions
from .lyapunov import LYAPUNOV, LyapunovOptions
from .megno import MEGNO, MEGNOOptions

TRUSTED_CODES = (int(MapStatus.TRUSTED), int(MapStatus.TRUSTED_NO_FLIP), int(Status.LOW_ENERGY))
#: the codes a trust map compared on the final state (``trust_on="state"``) or on a value
#: map's values can take with fixed steps (adaptive steps add STEP_LIMIT: :func:`legend_codes`)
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
    (int(Status.STEP_LIMIT), (170, 60, 150), "step limit: an adaptive step fell below its minimum"),
)


def _abs_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a − b| (rows, cols), or its largest channel for maps of several values (rows, cols, C);
    NaN where either is NaN."""
    d = np.abs(a - b)
    return d.max(axis=-1) if d.ndim == 3 else d  # (max keeps a NaN)


def _megno_chaotic(values: np.ndarray, options) -> np.ndarray:
    """The MEGNO map's class (rows, cols) bool: chaotic where the value exceeds the threshold
    (NaN: False; such a pixel is not compared)."""
    return values > options.megno_threshold


@dataclasses.dataclass(frozen=True)
class ValueTrust:
    """How the trust map compares a value map: ``kind`` (its MapKind: job, options, checks,
    mirror), ``distance(a, b)`` per pixel (rows, cols) float64 from two maps of its values,
    in the kind's units (tol is absolute in them); ``classify(values, options)`` (or
    None): a boolean class per pixel both runs must agree on besides; ``reads``: the
    options outside the kind's store key that the comparison reads; ``head``: what agrees,
    typeset, for the key's title; ``rule``: the comparison, ASCII, for the JSON."""

    kind: MapKind
    distance: Callable
    head: str
    rule: str
    classify: Callable | None = None
    reads: tuple = ()


#: The value maps a trust map can judge, by ``--trust-on`` name.
VALUE_TRUST = {
    "ftle": ValueTrust(FTLE, _abs_difference, "FTLE λ agrees", "|lambda_A - lambda_B| <= trust_tol (1/time unit)"),
    "lyapunov": ValueTrust(LYAPUNOV, _abs_difference, "every exponent λⱼ agrees",
                           "max over j of |lambda_j,A - lambda_j,B| <= trust_tol (1/time unit), j = 1..2n, "
                           "column by column of the QR"),
    "megno": ValueTrust(MEGNO, _abs_difference, "MEGNO class and value agree",
                        "(Y_A > megno_threshold) == (Y_B > megno_threshold) and |Y_A - Y_B| <= trust_tol "
                        "(dimensionless), Y the map's value (--megno-value)",
                        classify=_megno_chaotic, reads=("megno_threshold",)),
}

TRUST_ON = ("flip", "state") + tuple(VALUE_TRUST)
TRUST_REFS = ("halfdt", "fp64", "renorm")


def trust_refs(on: str) -> tuple:
    """The references a comparison ``on`` can have: ``renorm`` (the renormalisation period
    doubled) only for a value map, which has one."""
    return TRUST_REFS if on in VALUE_TRUST else tuple(r for r in TRUST_REFS if r != "renorm")


def _shared(options: type, name: str):
    """Field ``name`` of another kind's options, declared again here (same default and spec:
    one flag for both kinds)."""
    f = next(f for f in dataclasses.fields(options) if f.name == name)
    return dataclasses.field(default=f.default, metadata=f.metadata)


@dataclasses.dataclass(frozen=True)
class TrustOptions(KindOptions):
    """``trust_on``: compare ``flip`` times, the final ``state``, or the values of the
    ``ftle``, ``lyapunov`` or ``megno`` map; ``trust_ref``: the reference run, ``halfdt``
    (dt/2, same precision; rtol/10 for adaptive steps), ``fp64`` (same dt in float64; needs
    float32) or ``renorm`` (value maps: the renormalisation period doubled); ``trust_tol``:
    agreement tolerance, absolute, in the compared quantity's unit: time units (flip), rad
    (state), 1/time unit (ftle, lyapunov), dimensionless (megno).  The judged value map's
    own options follow (read only where ``trust_on`` names that map): ``renorm`` (steps),
    ``ftle_method``, ``delta0`` (rad), ``twin_offset``, ``megno_value``,
    ``megno_threshold`` (dimensionless), ``spectrum_norm`` and ``transient`` (lyapunov, time
    units)."""

    trust_on: str = option("flip", "compare the flip times, the final state, or the values of the ftle, lyapunov or "
                           "megno map (default %(default)s)", choices=TRUST_ON)
    trust_ref: str = option("halfdt", "halfdt: against dt/2 in the same precision (value maps: renormalised at the "
                            "same times); fp64: float32 run against float64 at the same dt; renorm (value maps): "
                            "against the renormalisation period doubled (default %(default)s)", choices=TRUST_REFS)
    trust_tol: float = option(1e-3, "agreement tolerance, absolute: time units (--trust-on flip), rad (state), "
                              "1/time unit (ftle, lyapunov: each exponent), dimensionless (megno, besides the same "
                              "class at --megno-threshold) (default %(default)g)", number="float")
    renorm: int = _shared(FTLEOptions, "renorm")
    ftle_method: str = _shared(FTLEOptions, "ftle_method")
    delta0: float = _shared(FTLEOptions, "delta0")
    twin_offset: str = _shared(FTLEOptions, "twin_offset")
    megno_value: str = _shared(MEGNOOptions, "megno_value")
    megno_threshold: float = _shared(MEGNOOptions, "megno_threshold")
    spectrum_norm: str = _shared(LyapunovOptions, "spectrum_norm")
    transient: float = _shared(LyapunovOptions, "transient")

    def store_key(self) -> dict:
        """The comparison and, for a value map, beside it that map's own store key and the
        options the comparison reads (one flat dict of scalars; the flip and state
        comparisons read no other option)."""
        d = {"trust_on": self.trust_on, "trust_ref": self.trust_ref, "trust_tol": self.trust_tol}
        vt = VALUE_TRUST.get(self.trust_on)
        if vt is not None:
            d.update(vt.kind.options_of(self).store_key(), **{k: getattr(self, k) for k in vt.reads})
        return d


def judged_options(options: TrustOptions) -> KindOptions:
    """The judged value map's own options (run A's), read from ``options``."""
    return VALUE_TRUST[options.trust_on].kind.options_of(options)


def reference(params, options: TrustOptions) -> tuple[KindOptions, dict, int]:
    """Run B of a value map's trust map: ``(its kind options, ObserverTile keywords
    (precision, substeps, rtol), substeps a global step)``."""
    own = judged_options(options)
    if options.trust_ref == "fp64":
        return own, {"precision": "float64"}, 1
    if options.trust_ref == "renorm":
        return dataclasses.replace(own, renorm=2 * own.renorm), {}, 1
    if is_adaptive(params):
        return own, {"rtol": params.rtol / 10}, 1
    # dt/2, renormalised at the same times as run A
    return dataclasses.replace(own, renorm=2 * own.renorm), {"substeps": 2}, 2


def value_trust_status(options: TrustOptions, a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """``(status int32, diff float64)`` (rows, cols) of a value map's trust map from runs
    ``a`` and ``b``, each ``(values, status)`` as the judged map's tiles give them.

    Where both are ``DONE``: diff = the :class:`ValueTrust` distance (the map's units),
    ``TRUSTED`` if diff ≤ ``trust_tol`` (and both classified alike, for a map with a
    class), else ``UNTRUSTED``; ``NONFINITE`` where either run is (or the distance is not
    finite); ``STEP_LIMIT`` where either adaptive run hit its minimum step."""
    vt = VALUE_TRUST[options.trust_on]
    (va, sa), (vb, sb) = a, b
    diff = vt.distance(va, vb)
    done = (sa == int(MapStatus.DONE)) & (sb == int(MapStatus.DONE))
    with np.errstate(invalid="ignore"):
        agree = diff <= options.trust_tol
        if vt.classify is not None:
            agree &= vt.classify(va, options) == vt.classify(vb, options)
    status = np.where(agree, int(MapStatus.TRUSTED), int(MapStatus.UNTRUSTED))
    bad = (sa == int(Status.NONFINITE)) | (sb == int(Status.NONFINITE)) | (done & ~np.isfinite(diff))
    status = np.where(bad, int(Status.NONFINITE), status)
    limit = (sa == int(Status.STEP_LIMIT)) | (sb == int(Status.STEP_LIMIT))
    status = np.where(limit, int(Status.STEP_LIMIT), status)
    # (a run that ended otherwise: ACTIVE, never at t_max; kept as A's code)
    status = np.where(done | bad | limit, status, sa).astype(np.int32)
    return status, diff


class ValueTrustTile(PairTile):
    """The trust map of a value map: that map's own tile job at the run's settings (``a``)
    and at the reference (``b``, :func:`reference`), on the same tile, compared by
    :func:`value_trust_status`; the value is the difference where ``TRUSTED`` or
    ``UNTRUSTED``, NaN elsewhere.  ``steps`` (and rejected steps, rhs evaluations) count
    both runs."""

    def __init__(self, params, tile, device, options: TrustOptions, kernel: KernelOptions = KernelOptions()):
        self.params, self.tile, self.device, self.options = params, tile, device, options
        kind = VALUE_TRUST[options.trust_on].kind
        own_b, run_b, sub = reference(params, options)
        self._pair(kind.job(judged_options(options))(params, tile, device, kernel=kernel),
                   kind.job(own_b)(params, tile, device, kernel=kernel, **run_b), sub)

    def result(self) -> TileResult:
        ra, rb = self.a.result(), self.b.result()
        status, diff = value_trust_status(self.options, (ra.values, ra.status), (rb.values, rb.status))
        compared = (status == int(MapStatus.TRUSTED)) | (status == int(MapStatus.UNTRUSTED))
        return TileResult(np.where(compared, diff, np.nan), status, ra.steps + rb.steps,
                          ra.rejected + rb.rejected, ra.rhs_evaluations + rb.rhs_evaluations)


def _job(options: TrustOptions):
    tile_job = ValueTrustTile if options.trust_on in VALUE_TRUST else TrustTile
    return functools.partial(tile_job, options=options)


def _check(params, options: TrustOptions) -> None:
    if options.trust_ref == "fp64" and params.precision != "float32":
        raise ParamError("--trust-ref", "fp64 compares a float32 run with float64; it needs --precision float32")
    vt = VALUE_TRUST.get(options.trust_on)
    if vt is None:
        if options.trust_ref not in trust_refs(options.trust_on):
            raise ParamError("--trust-ref", f"renorm doubles the renormalisation period of a value map (--trust-on "
                             f"{', '.join(VALUE_TRUST)}); --trust-on {options.trust_on} has none")
        return
    kind = vt.kind
    if not (kind.any_system or params.two_link):
        raise ParamError("--trust-on", f"the {kind.name} map is built for the two-link systems, not for {params.model}")
    kind.check(params, judged_options(options))
    if options.trust_ref == "renorm":
        try:
            check_renorm(params, 2 * options.renorm)
        except ParamError as e:
            raise ParamError("--trust-ref", f"renorm runs the reference with --renorm {2 * options.renorm}: "
                             f"{e.message}") from None
        start = transient_start(params.h, options.renorm, options.transient)
        if options.trust_on == "lyapunov" and options.transient and start % (2 * options.renorm):
            raise ParamError("--trust-ref", f"renorm runs the reference with --renorm {2 * options.renorm}, whose QR "
                             f"times miss the transient's start t = {start * params.h:g}: give a --transient that is "
                             f"a multiple of {2 * options.renorm * params.h:g}")


#: the legend's labels where they depend on what is compared (else :data:`TRUST_PALETTE`'s)
_LABELS = {
    "flip": {int(MapStatus.TRUSTED): "trusted: same flip time",
             int(MapStatus.UNTRUSTED): "untrusted: flip times differ"},
    "state": {int(MapStatus.TRUSTED): "trusted: same final angles",
              int(MapStatus.UNTRUSTED): "untrusted: angles differ"},
    "ftle": {int(MapStatus.TRUSTED): "trusted: same FTLE",
             int(MapStatus.UNTRUSTED): "untrusted: FTLE differs"},
    "lyapunov": {int(MapStatus.TRUSTED): "trusted: same exponents",
                 int(MapStatus.UNTRUSTED): "untrusted: an exponent differs"},
    "megno": {int(MapStatus.TRUSTED): "trusted: same MEGNO and class",
              int(MapStatus.UNTRUSTED): "untrusted: MEGNO or class differs"},
}


def legend_codes(params, options: TrustOptions) -> tuple[int, ...]:
    """The status codes a trust map of run ``params`` with ``options`` can give, in
    :data:`TRUST_PALETTE`'s order.

    Flip times (``trust_on="flip"``): trusted, trusted without a flip, untrusted, only one
    run flipped, non-finite, and ``LOW_ENERGY`` only where the run skips starts below the
    flip energy (``params.energy_skip`` and a system with a flip bound:
    :func:`~dpwarp.map_jobs.flip_energy_bound` > −inf).  Final states and value maps:
    trusted, untrusted, non-finite.  Either, with an adaptive solver: ``STEP_LIMIT`` (a
    fixed-step run has no step to fall below a minimum)."""
    if options.trust_on == "flip":
        codes = {int(MapStatus.TRUSTED), int(MapStatus.TRUSTED_NO_FLIP), int(MapStatus.UNTRUSTED),
                 int(MapStatus.UNTRUSTED_ONE_FLIP), int(Status.NONFINITE)}
        if flip_energy_bound(params) > float("-inf"):
            codes.add(int(Status.LOW_ENERGY))
    else:
        codes = set(TRUST_STATE_CODES)
    if is_adaptive(params):
        codes.add(int(Status.STEP_LIMIT))
    return tuple(c for c, _, _ in TRUST_PALETTE if c in codes)


def legend(params, options: TrustOptions) -> tuple:
    """The ``(code, bgr, label)`` entries of the trust mask's key: the codes
    :func:`legend_codes` says a run of ``params`` with ``options`` can give, each labelled
    for the comparison made."""
    labels = _LABELS[options.trust_on]
    codes = legend_codes(params, options)
    return tuple((c, color, labels.get(c, label)) for c, color, label in TRUST_PALETTE if c in codes)


def _key_head(unit: str, options: TrustOptions) -> str:
    """The tolerance is where the trust map's unit means something."""
    vt = VALUE_TRUST.get(options.trust_on)
    if vt is not None:
        return f"{vt.head} within {number(options.trust_tol)}" + (f" {unit}" if unit else "")
    what = "flip times" if options.trust_on == "flip" else "final angles"
    return f"{what} agree within {number(options.trust_tol)} {unit}"


_REF_TEXT = {"halfdt": "reference: half the step", "fp64": "reference: float64",
             "renorm": "reference: renormalised half as often"}


def _subtitle(params, options: TrustOptions) -> list:
    vt = VALUE_TRUST.get(options.trust_on)
    text = _REF_TEXT[options.trust_ref]
    if options.trust_ref == "halfdt" and is_adaptive(params):  # an adaptive pair's reference: the tolerance / 10
        text = "reference: rtol/10"
    ref = [("trust_ref", text)]
    return ref if vt is None else ref + vt.kind.subtitle(params, judged_options(options))


def _image(values, status, scale, miss):
    return categorical_image(status, TRUST_PALETTE)


def _units(params, options: TrustOptions) -> str:
    vt = VALUE_TRUST.get(options.trust_on)
    if vt is not None:
        return vt.kind.units(params, judged_options(options))
    return time_label(params) if options.trust_on == "flip" else "rad"


def _value_details(params, options: TrustOptions) -> dict:
    vt = VALUE_TRUST[options.trust_on]
    own_b, run_b, sub = reference(params, options)
    if is_adaptive(params):
        run = {"integrator": params.integrator, "rtol": params.rtol, "atol": params.atol}
    else:
        run = {"integrator": params.integrator, "dt": params.h}
    ref = dict(run)
    if "substeps" in run_b:
        ref["dt"] = params.h / sub
    if "rtol" in run_b:
        ref["rtol"] = run_b["rtol"]
    run["precision"], ref["precision"] = params.precision, run_b.get("precision", params.precision)
    run["renorm_steps"], ref["renorm_steps"] = judged_options(options).renorm, own_b.renorm
    unit = _units(params, options)
    what = {"halfdt": "rtol/10" if is_adaptive(params) else "dt/2, renorm doubled (the same renormalisation times)",
            "fp64": "float64", "renorm": "renorm doubled"}[options.trust_ref]
    return {"definition": (f"the {vt.kind.name} map computed twice, run A at the run's settings and reference B "
                           f"({what}), compared per pixel where both reached t_max: trusted where {vt.rule}; the "
                           "value is the difference compared"),
            "trust_on": options.trust_on, "trust_ref": options.trust_ref, "trust_tol": options.trust_tol,
            "trust_tol_units": unit, "compared_map": vt.kind.name,
            "compared_options": {**judged_options(options).store_key(), **{k: getattr(options, k) for k in vt.reads}},
            "run": run, "reference": ref,
            "trusted_codes": [int(MapStatus.TRUSTED)],
            "palette_bgr": {label: list(color) for _, color, label in legend(params, options)}}


def _details(params, options: TrustOptions) -> dict:
    if options.trust_on in VALUE_TRUST:
        return _value_details(params, options)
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
            "palette_bgr": {label: list(color) for _, color, label in legend(params, options)}}


def _mirror(options: TrustOptions) -> str | None:
    """Both runs of the flip and state comparisons are mirrored with the start (the wrapped
    angle difference is odd bit for bit); a value map's trust map mirrors where that map
    does (both runs are that map, the distance is taken pixel by pixel)."""
    vt = VALUE_TRUST.get(options.trust_on)
    if vt is None:
        return always_mirrored(options)
    why = vt.kind.mirror(judged_options(options))
    return None if why is None else f"the compared {vt.kind.name} map is not: {why}"


#: the options the explorer offers for the trust map: the comparison's, then the judged value
#: maps' own (the fields of their options and those the comparison reads)
_EXPLORE_FIELDS = ("trust_on", "trust_ref", "trust_tol", "renorm", "ftle_method", "delta0", "twin_offset",
                   "megno_value", "megno_threshold", "spectrum_norm", "transient")


def _read_by(on: str) -> tuple:
    """The options a trust map with ``trust_on=on`` reads: the comparison's three, and for a
    value map that map's own options and those the comparison reads (``megno_threshold``)."""
    vt = VALUE_TRUST.get(on)
    judged = () if vt is None else {f.name for f in vt.kind.option_fields()} | set(vt.reads)
    return tuple(f for f in _EXPLORE_FIELDS if f in ("trust_on", "trust_ref", "trust_tol") or f in judged)


TRUST = MapKind(
    "trust", "numerical trust", "trust", TrustOptions, _job, _units,
    nan_means="not compared (no flip in one or both runs, low energy, non-finite, or a step limit)",
    scale="categorical", colormap="", missing_color=(0, 0, 0),
    status_codes=(Status.ACTIVE, Status.LOW_ENERGY, Status.NONFINITE, Status.STEP_LIMIT, MapStatus.TRUSTED,
                  MapStatus.TRUSTED_NO_FLIP, MapStatus.UNTRUSTED, MapStatus.UNTRUSTED_ONE_FLIP),
    image=_image, legend=legend, details=_details, check=_check,
    key_head=_key_head, subtitle=_subtitle,
    explore_fields=_EXPLORE_FIELDS, explore_by=("trust_on", tuple((on, _read_by(on)) for on in TRUST_ON)),
    explore_choices_by=("trust_on", "trust_ref", tuple((on, trust_refs(on)) for on in TRUST_ON)),
    mirror=_mirror,
)
