"""What a map kind is: :class:`MapKind`, its own options (:class:`KindOptions`, one frozen
validated dataclass a kind, each field declared with :func:`option`), the colour scale
(:class:`ColorScale`) and the helpers the kinds share.

A kind's options say, field by field, how they are given on the command line and checked
(:class:`OptionSpec` in the field's metadata), so the commands add them to their parsers and
read them back without knowing the kind, and the user-facing :class:`~dpwarp.kinds.MapOptions`
is built from the fields of every kind.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Callable

import numpy as np

from .. import typeset
from ..params import ParamError, RunParams
from ..render import scalar_to_bgr

#: The key of a field's :class:`OptionSpec` in its dataclass metadata.
SPEC = "dpwarp_option"

#: A twin offset must be at least this many ulps of π in the state's precision (offset
#: rounding then changes it by < 1/2048 relative).
DELTA0_ULPS = 1024


@dataclasses.dataclass(frozen=True)
class OptionSpec:
    """How one option of a map kind is given and checked.

    ``help``: the command-line help (argparse's ``%(default)s`` may appear); ``choices``:
    the names it may take, or else ``number``: ``"float"`` (a finite number > 0, stored as
    float), ``"float0"`` (a finite number ≥ 0, stored as float: a time that may be none) or
    ``"int"`` (a whole number ≥ 1 and below 2**30, in ``unit``s).  The flag is
    ``--`` + the field name with ``-`` for ``_``.
    """

    help: str
    choices: tuple[str, ...] = ()
    number: str = ""
    unit: str = ""

    def __post_init__(self):
        if bool(self.choices) == bool(self.number) or self.number not in ("", "float", "float0", "int"):
            raise ValueError("an option takes either choices or a number (float or int)")

    def checked(self, name: str, x):
        """``x`` checked and normalised (float / int); raises ParamError naming the flag."""
        flag = flag_of(name)
        if self.choices:
            if x not in self.choices:
                raise ParamError(flag, f"unknown value {x!r}; choose from {', '.join(self.choices)}")
            return x
        if self.number == "float":
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x <= 0:
                raise ParamError(flag, f"must be a finite number > 0, got {x!r}")
            return float(x)
        if self.number == "float0":
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0:
                raise ParamError(flag, f"must be a finite number ≥ 0, got {x!r}")
            return float(x)
        unit = f" of {self.unit}" if self.unit else ""
        if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 1:
            raise ParamError(flag, f"must be a whole number{unit} ≥ 1, got {x!r}")
        if x >= 2**30:
            raise ParamError(flag, f"must be below 2**30{' ' + self.unit if self.unit else ''}, got {x!r}")
        return int(x)

    def add_to(self, group, name: str, default) -> None:
        """Add this option (``--name``, default ``default``) to an argparse parser or group."""
        kw = {"choices": self.choices} if self.choices else {"type": int if self.number == "int" else finite_float}
        group.add_argument(flag_of(name), dest=name, default=default, help=self.help, **kw)


def finite_float(text: str) -> float:
    """argparse type of a finite number (the commands' physical options use it too)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return x


def flag_of(name: str) -> str:
    """The command-line flag of option field ``name``: ``trust_tol`` → ``--trust-tol``."""
    return "--" + name.replace("_", "-")


def option(default, help: str, choices=(), number: str = "", unit: str = ""):
    """A field of a kind's options: its default and its :class:`OptionSpec`."""
    return dataclasses.field(default=default, metadata={SPEC: OptionSpec(help, tuple(choices), number, unit)})


def spec_of(field: dataclasses.Field) -> OptionSpec:
    return field.metadata[SPEC]


@dataclasses.dataclass(frozen=True)
class KindOptions:
    """The options of one map kind: a frozen dataclass whose fields are :func:`option`\\ s.

    Construction checks every field (its :class:`OptionSpec`) and then :meth:`check`
    (checks across fields); a bad value raises :class:`~dpwarp.params.ParamError` naming
    the command-line flag.  :meth:`store_key` is what the kind's tiles depend on (the
    tile-store key holds it and nothing of the other kinds).
    """

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, spec_of(f).checked(f.name, getattr(self, f.name)))
        self.check()

    def check(self) -> None:
        """Checks across fields (none here)."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def store_key(self) -> dict:
        """The options the kind's values depend on, JSON-able (default: all of them)."""
        return self.to_dict()

    @classmethod
    def of(cls, options=None) -> "KindOptions":
        """This kind's options read from ``options``: an object with (at least) these fields
        (the user-facing MapOptions, or this kind's own options), a dict holding them (keys of
        other kinds are ignored, missing ones take their default), or None (the defaults)."""
        if isinstance(options, cls):
            return options
        names = [f.name for f in dataclasses.fields(cls)]
        if options is None:
            return cls()
        if isinstance(options, dict):
            return cls(**{k: options[k] for k in names if k in options})
        return cls(**{k: getattr(options, k) for k in names})


@dataclasses.dataclass(frozen=True)
class NoOptions(KindOptions):
    """The options of a kind that takes none."""


@dataclasses.dataclass(frozen=True)
class ColorScale:
    """How values become colours: ``lo``/``hi`` in the map's units, ``log`` (base 10)."""

    lo: float
    hi: float
    log: bool
    colormap: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def time_label(params: RunParams) -> str:
    return params.time_unit_label


# --- what a kind is -----------------------------------------------------------------------


def _no_details(params, options) -> dict:
    return {}


def _no_subtitle(params, options) -> list:
    return []


def _no_check(params, options) -> None:
    return None


def _one_channel(params) -> int:
    return 1


def _no_extras(values, status, params, options, scale, name) -> tuple[dict, dict]:
    return {}, {}


def headline(values: np.ndarray) -> np.ndarray:
    """The channel a map is scaled and drawn by: ``values`` itself for a map of one value a
    pixel (rows, cols), channel 0 of a map of several (rows, cols, C)."""
    return values[..., 0] if values.ndim == 3 else values


def _no_summary(slabs, params, options) -> dict:
    return {}


def _no_mirror(options) -> str:
    return "the kind declares no symmetry"


def always_mirrored(options) -> None:
    """A kind's ``mirror`` for a map point-symmetric whatever its options."""
    return None


def _all_values(finite: np.ndarray) -> np.ndarray:
    return finite


def _categorical(*args):
    return ColorScale(0.0, 1.0, False, "")


def _any_range(lo: float, hi: float) -> str:
    return ""


def scalar_image(values, status, scale, miss):
    """Values through the scale's colormap (log10 if the scale is), NaN in ``miss``."""
    return scalar_to_bgr(values, scale.lo, scale.hi, scale.colormap, log=scale.log, missing_color=miss)


def categorical_image(status: np.ndarray, palette, other=(128, 128, 128)) -> np.ndarray:
    """(rows, cols, 3) uint8 BGR: each status code in its palette colour (``palette``:
    ``(code, bgr, label)`` entries), unknown codes grey."""
    img = np.empty(status.shape + (3,), dtype=np.uint8)
    img[:] = other
    for code, color, _ in palette:
        img[status == code] = color
    return img


@dataclasses.dataclass(frozen=True)
class MapKind:
    """One kind of map: everything dpwarp needs to compute it, show it and offer it.

    ``name`` (the ``--map`` value), ``title`` (figure titles, lower case, ASCII),
    ``quantity`` (a short ASCII name, for the explorer).  ``options``: the
    :class:`KindOptions` subclass of its own options (its command-line arguments come from
    its fields).  ``job(options)`` gives the engine's ``(params, tile, device)`` factory of
    its tiles (it takes a ``kernel=`` :class:`~dpwarp.kernels.options.KernelOptions`
    keyword).  ``units(params, options)``: the value unit (ASCII, as the JSON files keep
    it); ``nan_means``: what a NaN value means; ``status_codes``: the codes its status can
    take (IntEnum members).

    Showing it: ``scale`` ``linear`` / ``log`` / ``categorical``, ``colormap`` the default
    (empty for a categorical map), ``missing_color`` (BGR) and ``missing_label`` (typeset)
    of NaN pixels; ``symbol``: the quantity as its key's title names it, typeset (``λ``;
    default ``quantity``), and ``key_head(unit, options)``, where given, the whole title of
    its key from the typeset unit (see :meth:`key_title`); ``fit(finite, params, cmap)`` /
    ``fit_range(lo, hi, params, cmap)`` give the :class:`ColorScale` from all finite values
    / from their range only, and ``scale_values(finite)`` picks the values a range is taken
    over (e.g. positive only for a log scale of errors); ``image(values, status, scale,
    missing_color)`` the BGR uint8 image; ``legend(params, options)``: for a categorical
    map the ``(code, bgr, label)`` entries of its key (what figures, the JSON and the
    explorer draw beside it), exactly the codes a map of run ``params`` with these options
    can give (e.g. a step limit only with adaptive steps), else None (a colourbar);
    ``renders``: the image modes it can be drawn in (``log``: through the scale;
    ``bands``: Wikipedia's flip-time bands).

    Describing it: ``details(params, options)`` its own JSON fields; ``subtitle(params, options)``
    the settings a figure's subtitle lists, as ``(option name, typeset text)`` pairs (an
    atlas leaves out those whose option is swept); ``check(params, options)`` its
    cross-checks against a run (raises ParamError); ``explore_fields``: the options the
    explorer offers for it (query keys); ``explore_by``, where one of them decides which of
    the others a map reads: ``(name, ((value, fields), ...))``, the fields (of
    ``explore_fields``, ``name`` among them) a map with option ``name`` at ``value`` reads,
    one entry for each of the option's choices (:meth:`explore_fields_of`: the explorer
    shows and takes only those).

    Values a pixel: ``channels(params)`` (default 1): a map of C > 1 values a pixel is
    (H, W, C) float64 (NAME.npy too); it is scaled and drawn by its channel 0 (the
    headline, :func:`headline`: ``fit``, ``image`` and the tile store's finite range see that
    channel), and ``extras(values, status, params, options, scale, name)`` gives what else
    the commands write beside ``name`` (the output prefix's file name): ``({suffix: bytes},
    {JSON key: value})`` (e.g. images of the other channels, a derived map and its
    statistics; default none).
    ``summary(slabs, params, options)``: JSON fields computed from the finished map, read
    as ``(values, status)`` slabs that together cover it once (bounded memory at any
    size), e.g. the fraction of starts a threshold classifies; default none.

    Symmetry: ``mirror(options)`` is None when the map with these options is point-symmetric
    bit for bit under (θ1, θ2) → (−θ1, −θ2) at rest (pixel (i, j) holds exactly the value
    and status of (H−1−i, W−1−j) on a centred grid of W × H), else why not (a phrase); a run may
    then compute half of it and mirror the rest (:func:`dpwarp.kinds.mirror_refusal`).
    The default declares no symmetry.
    """

    name: str
    title: str
    quantity: str
    options: type
    job: Callable
    units: Callable
    nan_means: str
    scale: str
    colormap: str
    missing_color: tuple
    status_codes: tuple
    missing_label: str = ""
    symbol: str = ""
    key_head: Callable | None = None
    fit: Callable = _categorical
    fit_range: Callable = _categorical
    scale_values: Callable = _all_values
    image: Callable = scalar_image
    legend: Callable | None = None
    renders: tuple = ("log",)
    details: Callable = _no_details
    summary: Callable = _no_summary
    subtitle: Callable = _no_subtitle
    check: Callable = _no_check
    explore_fields: tuple = ()
    explore_by: tuple = ()
    #: ``(name, field, ((value, choices), ...))``: the choices of option ``field`` a map with
    #: option ``name`` at ``value`` can take (the explorer offers only those), or ()
    explore_choices_by: tuple = ()
    #: whether it is built for every system (False: for the two-link systems only, a kind
    #: that needs what only their hand-written kernels have)
    any_system: bool = True
    mirror: Callable = _no_mirror
    #: ``scale_limits(lo, hi)``: what keeps a fixed scale [lo, hi] from being drawn as given
    #: (a sentence), or "" (any lo < hi, lo > 0 on a log scale, is drawn as given)
    scale_limits: Callable = _any_range
    channels: Callable = _one_channel
    extras: Callable = _no_extras
    #: the suffixes of the files ``extras`` gives (checked before any work, like the others)
    extra_files: tuple = ()

    def __post_init__(self):
        if self.scale not in ("linear", "log", "categorical"):
            raise ValueError(f"{self.name}: scale must be linear, log or categorical, got {self.scale!r}")
        if (self.legend is not None) != self.categorical:
            raise ValueError(f"{self.name}: a categorical map, and only one, has a legend")
        if not (isinstance(self.options, type) and issubclass(self.options, KindOptions)):
            raise ValueError(f"{self.name}: options must be a KindOptions subclass")
        if self.explore_by:
            name, table = self.explore_by[0], dict(self.explore_by[1])
            spec = next((spec_of(f) for f in self.option_fields() if f.name == name), None)
            if spec is None or not spec.choices or set(table) != set(spec.choices):
                raise ValueError(f"{self.name}: explore_by needs an option with choices and the fields of each choice")
            for fields in table.values():
                if name not in fields or not set(fields) <= set(self.explore_fields):
                    raise ValueError(f"{self.name}: explore_by's fields must hold {name} and be explore_fields")
        if self.explore_choices_by:
            name, field, table = self.explore_choices_by
            specs = {f.name: spec_of(f) for f in self.option_fields()}
            if name not in specs or field not in specs or set(dict(table)) != set(specs[name].choices) or \
                    not all(c and set(c) <= set(specs[field].choices) for _, c in table):
                raise ValueError(f"{self.name}: explore_choices_by needs two options with choices and, for each "
                                 f"choice of the first, some of the second's")

    @property
    def categorical(self) -> bool:
        return self.scale == "categorical"

    def key_title(self, units: str, options=None) -> str:
        """The title of the map's key (colourbar or legend), typeset: the quantity and, where
        it means something, its unit (``units``: dpwarp's ASCII unit name, as
        :attr:`units` gives it; :func:`dpwarp.typeset.unit` typesets it)."""
        unit = typeset.unit(units)
        if self.key_head is not None:
            return self.key_head(unit, self.options_of(options))
        name = self.symbol or self.quantity
        return f"{name} [{unit}]" if unit else name

    def explore_fields_of(self, options=None) -> tuple:
        """The options the explorer offers for a map of this kind with ``options`` (read as
        :meth:`options_of` reads them): ``explore_fields``, or those ``explore_by`` gives
        for the deciding option's value, in ``explore_fields``' order."""
        if not self.explore_by:
            return self.explore_fields
        name, table = self.explore_by
        read = dict(table)[getattr(self.options_of(options), name)]
        return tuple(f for f in self.explore_fields if f in read)

    def options_of(self, options=None) -> KindOptions:
        """This kind's own options read from ``options`` (see :meth:`KindOptions.of`)."""
        return self.options.of(options)

    def option_fields(self) -> tuple:
        return dataclasses.fields(self.options)

    def add_arguments(self, group, skip: set | None = None) -> None:
        """Add this kind's options to an argparse parser or group (those named in ``skip``
        are left out, and the added ones are put in it: options two kinds share go once)."""
        defaults = self.options()
        for f in self.option_fields():
            if skip is not None:
                if f.name in skip:
                    continue
                skip.add(f.name)
            spec_of(f).add_to(group, f.name, getattr(defaults, f.name))

    def options_from_args(self, namespace) -> KindOptions:
        """This kind's options read back from parsed arguments (checked)."""
        return self.options.of(namespace)

    def store_key(self, params: RunParams, options=None) -> dict:
        """What a tile of this kind depends on: the kind, ``params`` and its own options only."""
        return {"map": self.name, "params": params.to_dict(), "options": self.options_of(options).store_key()}


# --- helpers the kinds share --------------------------------------------------------------


#: Largest growth exponent assumed between renormalisations (λ · renorm · dt must keep ‖v‖ finite).
_LAMBDA_BOUND = 10.0
_MAX_RENORM_TIME = {"float64": 700.0 / _LAMBDA_BOUND / 2.0, "float32": 88.0 / _LAMBDA_BOUND / 2.0}


def renorm_option():
    """The renormalisation period shared by the tangent maps (ftle, lyapunov, megno): one ``--renorm``."""
    return option(10, "renormalisation period of the tangent vectors in steps (ftle, megno; the lyapunov map's QR "
                  "period; default %(default)s)", number="int", unit="steps")


def check_renorm(params: RunParams, renorm: int) -> None:
    """``renorm`` fixed steps between renormalisations must not let a tangent vector overflow
    the state's precision (ParamError naming --renorm).  Adaptive steps are not checked:
    renorm counts accepted steps, whose length the tolerance sets, and a tangent that
    overflows ends its pixel with NONFINITE."""
    if params.solver.adaptive:
        return
    span = renorm * params.h
    limit = _MAX_RENORM_TIME[params.precision]
    if span > limit:
        raise ParamError("--renorm", f"{renorm} steps of {params.h:g} = {span:g} time units between "
                         f"renormalisations may overflow {params.precision}; keep it ≤ {limit:g}")


def delta0_option():
    return option(1e-9, "twin offset in theta1, rad (horizon, --ftle-method twin; default %(default)g). For the twin "
                  "FTLE 1e-7 is more accurate: below it, rounding of the states is a visible part of the separation "
                  "on fast-turning starts (measured: |lambda error| up to 7e-3 at 1e-9, 5e-5 at 1e-7)", number="float")


TWIN_OFFSETS = ("outward", "plus")


def twin_offset_option():
    return option("outward", "outward: twin moved away from theta1 = 0 (mirror-symmetric map); plus: +delta0 everywhere "
                  "(default %(default)s)", choices=TWIN_OFFSETS)


def twin_mirror(twin_offset: str) -> str | None:
    """``mirror`` of a map with a twin: outward twins are mirrored with their starts, a +δ0
    twin everywhere is not (the mirrored start's twin would sit at −δ0)."""
    if twin_offset == "outward":
        return None
    return "its twin is displaced by +delta0 everywhere (--twin-offset plus), not mirrored with its start"


def check_twin_offset(params: RunParams, delta0: float) -> None:
    """A twin ``delta0`` rad away must be resolved by the run's precision (ParamError naming --delta0)."""
    eps = float(np.finfo(np.float32 if params.precision == "float32" else np.float64).eps)
    need = DELTA0_ULPS * eps * math.pi
    if delta0 < need:
        raise ParamError("--delta0", f"{delta0:g} rad is too small for {params.precision} states "
                         f"(at least {need:.1e} rad, {DELTA0_ULPS} ulps of π); raise it or use --precision float64")


def time_scale(floor, first):
    """``(fit, fit_range)`` of a log time scale [smallest time, t_max] (flip, horizon):
    ``floor(params)`` is its lowest bottom, ``first(params)`` its bottom without values."""

    def fit(finite, params, cmap):
        lo = float(finite.min()) if finite.size else first(params)
        return ColorScale(max(min(lo, params.t_max * 0.999), floor(params)), params.t_max, True, cmap)

    def fit_range(lo, hi, params, cmap):
        return fit(np.array([lo]) if lo is not None else np.empty(0), params, cmap)

    return fit, fit_range

