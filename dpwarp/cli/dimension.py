"""``dimension``: the fractal dimension of a flip map's boundaries (uncertainty exponent), written as JSON + a log-log figure.

Reads a flip map written by ``dpwarp flipmap --out NAME`` (``--from NAME``: NAME.npy and
NAME.json) or computes one with the flipmap's physics, window and integration options,
counts the fraction f(ε) of start pairs ε apart whose outcome differs (flipped by t_max,
or the flip-time band), fits ln f against ln ε (slope α) and reports D = 2 − α with a
t-interval (see :mod:`dpwarp.boundary`).  Writes OUT.json and OUT.png, all or nothing.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np

from ..boundary import OUTCOMES
from ..output import OutputPlan, check_writable, encode_png, json_bytes, parse_json
from ..params import ParamError, RunParams
from ..kinds.base import finite_float
from .common import CleanParser, add_integration, add_physics, add_window, check_tile, given_options, params_from_args, run_cli

PROG = "dpwarp dimension"
#: most starts the --fine-windows integrate (a 16384² map's worth)
FINE_STARTS = 1 << 28

#: options that still apply with --from (the map's physics, window and integration come from NAME.json;
#: --device runs the --fine-windows)
_ANALYSIS_DESTS = {"from_map", "outcome", "k_min", "k_max", "lags", "eps_min", "eps_max", "fine_windows",
                   "fine_res", "fine_ratio", "seed", "confidence", "out", "quiet", "device", "help"}


def build_parser() -> CleanParser:
    p = CleanParser(
        prog=PROG,
        description="Fractal dimension of the flip map's boundaries by the uncertainty exponent (Grebogi, "
        "McDonald, Ott, Yorke 1983): the fraction f(eps) of starts whose outcome changes when moved by eps "
        "(radians) scales as eps^alpha, and the boundary's dimension is D = 2 - alpha. Writes OUT.json (alpha, "
        "D, their interval, the f(eps) table, the fit range, the outcome) and OUT.png (f(eps) on log-log axes "
        "with the fitted line).",
    )
    g = p.add_argument_group("the map")
    g.add_argument("--from", dest="from_map", default=None, metavar="NAME",
                   help="read the flip map NAME.npy + NAME.json written by 'dpwarp flipmap --out NAME' (NAME.npy "
                   "or NAME.json also name it) instead of computing one; its parameters come from NAME.json")
    add_physics(p)
    add_window(p, default_res=256)
    add_integration(p, default_t_max=100.0)
    g = p.add_argument_group("the uncertainty exponent")
    g.add_argument("--outcome", choices=OUTCOMES, default="flipped",
                   help="flipped: whether the start flipped by t_max; bands: the flip image's time bands "
                   "(<= 10, <= 100, <= 1000, <= 10000 time units, no flip). Default %(default)s")
    g.add_argument("--k-min", type=int, default=1, help="smallest pixel lag of the grid pairs (default 1)")
    g.add_argument("--k-max", type=int, default=None,
                   help="largest pixel lag of the grid pairs (default res/16, at least k-min + 2)")
    g.add_argument("--lags", type=int, default=12,
                   help="about this many lags, geometric from k-min to k-max (default 12)")
    g.add_argument("--eps-min", type=finite_float, default=None,
                   help="fit only separations >= this, rad (default: every row of the table)")
    g.add_argument("--eps-max", type=finite_float, default=None, help="fit only separations <= this, rad")
    g.add_argument("--fine-windows", type=int, default=0, metavar="N",
                   help="also measure below the pixel: N windows (rounded up to a square number) of --fine-res "
                   "px of pitch pixel/--fine-ratio at random places, integrated with the map's parameters "
                   "(default 0: grid pairs only, eps down to one pixel)")
    g.add_argument("--fine-res", type=int, default=32, help="edge of each fine window, px (default 32)")
    g.add_argument("--fine-ratio", type=int, default=16, help="map pixel / fine window pitch (default 16)")
    g.add_argument("--seed", type=int, default=0, help="seed of the fine windows' places (default 0)")
    g.add_argument("--confidence", type=finite_float, default=0.95, help="level of the t-interval (default 0.95)")
    g = p.add_argument_group("output")
    g.add_argument("--out", default="dimension",
                   help="output prefix: writes OUT.json and OUT.png (default %(default)s)")
    g.add_argument("--quiet", action="store_true", help="no progress messages")
    return p


def _given(argv: list[str] | None) -> set[str]:
    """The destinations of the options written on the command line (defaults left out)."""
    return given_options(build_parser, argv)


def map_prefix(text: str) -> Path:
    """``--from``'s NAME: ``NAME``, ``NAME.npy`` or ``NAME.json`` all name NAME."""
    p = Path(text).expanduser()
    if p.suffix in (".npy", ".json"):
        p = p.with_suffix("")
    return p


def load_flip_map(text: str) -> tuple[np.ndarray, RunParams, dict]:
    """``(t_flip, params, meta)`` of the flip map ``--from`` names: float64 (H, W) flip times
    (time units, NaN = no flip), its :class:`~dpwarp.params.RunParams` and its JSON.  Any fault
    is a :class:`~dpwarp.params.ParamError` naming ``--from``."""
    prefix = map_prefix(text)
    npy, js = Path(str(prefix) + ".npy"), Path(str(prefix) + ".json")
    for f in (npy, js):
        if not f.is_file():
            raise ParamError("--from", f"no flip map at {str(prefix)!r}: {str(f)!r} is missing (write one with "
                             f"'dpwarp flipmap --out {prefix}')")
    try:
        meta = parse_json(js.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ParamError("--from", f"{str(js)!r}: unreadable ({e})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("params"), dict):
        raise ParamError("--from", f"{str(js)!r} holds no map parameters: not written by dpwarp flipmap")
    if meta.get("map") != "flip_time":
        raise ParamError("--from", f"{str(js)!r} is a {meta.get('map')!r} map, not a flip map (dpwarp flipmap "
                         "without --map)")
    try:
        params = RunParams.from_dict(meta["params"])
    except (ParamError, TypeError) as e:
        raise ParamError("--from", f"{str(js)!r}: bad parameters ({e})") from None
    try:
        t = np.load(npy, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise ParamError("--from", f"{str(npy)!r}: unreadable ({e})") from None
    if t.shape != params.map_shape or t.dtype != np.float64:
        raise ParamError("--from", f"{str(npy)!r} holds a {t.dtype} array of shape {t.shape}; its JSON says a "
                         f"float64 {params.map_shape} flip map")
    bad = ~np.isnan(t) & ~((t >= 0) & (t <= params.t_max * (1 + 1e-9)))
    if bad.any():
        raise ParamError("--from", f"{str(npy)!r}: {int(bad.sum())} values are not flip times in [0, t_max = "
                         f"{params.t_max:g}] or NaN")
    return t, params, meta


def _check_analysis(a, res: int) -> None:
    """Check the analysis options for a map whose shorter side is ``res`` px (the lags run along both axes)."""
    if a.k_min < 1:
        raise ParamError("--k-min", f"must be at least 1, got {a.k_min}")
    if a.k_max is not None and not a.k_min <= a.k_max:
        raise ParamError("--k-max", f"must be at least --k-min ({a.k_min}), got {a.k_max}")
    k_max = a.k_max if a.k_max is not None else max(a.k_min + 2, res // 16)
    if k_max >= res:
        raise ParamError("--k-max" if a.k_max is not None else "--res",
                         f"a lag of {k_max} px does not fit a {res} px map: at most {res - 1}")
    if not 3 <= a.lags <= 1000:
        raise ParamError("--lags", f"must be between 3 and 1000 (the fit needs three points), got {a.lags}")
    for name in ("eps_min", "eps_max"):
        v = getattr(a, name)
        if v is not None and not v > 0:
            raise ParamError("--" + name.replace("_", "-"), f"must be a separation > 0 rad, got {v:g}")
    if a.eps_min is not None and a.eps_max is not None and a.eps_min > a.eps_max:
        raise ParamError("--eps-max", f"{a.eps_max:g} rad is below --eps-min {a.eps_min:g} rad")
    if not 0.0 < a.confidence < 1.0:
        raise ParamError("--confidence", f"must lie strictly between 0 and 1, got {a.confidence:g}")
    if not 0 <= a.seed < 2**63:
        raise ParamError("--seed", f"must be a whole number from 0 to 2^63 - 1, got {a.seed}")
    if not 0 <= a.fine_windows <= 65536:
        raise ParamError("--fine-windows", f"must be between 0 and 65536, got {a.fine_windows}")
    if not 4 <= a.fine_res <= 1024:
        raise ParamError("--fine-res", f"must be between 4 and 1024 px, got {a.fine_res}")
    if not 2 <= a.fine_ratio <= 2**20:
        raise ParamError("--fine-ratio", f"must be between 2 and {2**20}, got {a.fine_ratio}")
    starts = math.ceil(math.sqrt(a.fine_windows)) ** 2 * a.fine_res ** 2
    if starts > FINE_STARTS:
        raise ParamError("--fine-windows", f"{a.fine_windows} windows of {a.fine_res}² px are {starts:.3g} starts, "
                         f"more than {FINE_STARTS:.3g}: fewer windows or a smaller --fine-res")
    a.k_max = k_max


def _check_fine(a, params: RunParams, pitch: tuple[float, float]) -> float:
    """The fine windows' pitch (radians), once they are known to fit the map's window."""
    fine_pitch = math.sqrt(pitch[0] * pitch[1]) / a.fine_ratio
    if a.fine_windows and a.fine_res * fine_pitch >= min(2 * params.span1, 2 * params.span2):
        raise ParamError("--fine-res", f"a window of {a.fine_res} px of {fine_pitch:.3g} rad is "
                         f"{a.fine_res * fine_pitch:.3g} rad wide, wider than the map's window: lower --fine-res "
                         "or raise --fine-ratio")
    return fine_pitch


def main(argv: list[str] | None = None) -> int:
    from .. import boundary, figure
    from ..grid import pixel_size

    p = build_parser()
    a = p.parse_args(argv)
    check_tile(a)
    if a.from_map is not None:
        extra = sorted(_given(argv) - _ANALYSIS_DESTS)
        if extra:
            opts = ", ".join("--" + d.replace("_", "-") for d in extra)
            raise ParamError("--from", f"the map's parameters come from its JSON; leave out {opts} (or leave out "
                             "--from to compute a map)")
        t_flip, params, _ = load_flip_map(a.from_map)
        source = {"from": str(map_prefix(a.from_map))}
    else:
        params = params_from_args(a)
        t_flip, source = None, {"computed": True}
    _check_analysis(a, min(params.width, params.height))
    fine_pitch = _check_fine(a, params, pixel_size(params))
    prefix = check_writable(a.out)
    if a.from_map is not None and os.path.abspath(prefix) == os.path.abspath(map_prefix(a.from_map)):
        raise ParamError("--out", f"{str(prefix)!r} is the flip map's own prefix: OUT.json would replace its JSON; "
                         "pick another --out")
    say = (lambda msg: None) if a.quiet else (lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    with OutputPlan(prefix, [prefix.name + ".json", prefix.name + ".png"]) as plan:
        if t_flip is None:
            from ..flipmap import compute_flip_map

            say(f"computing a {params.width}x{params.height} flip map, t_max {params.t_max:g} {params.time_unit_label}")
            t_flip = compute_flip_map(params, a.device, tile_size=a.tile, progress=not a.quiet).values
        pitch = pixel_size(params)
        lags = boundary.geometric_lags(a.k_min, a.k_max, a.lags)
        scaling = boundary.grid_scaling(boundary.outcome_classes(t_flip, a.outcome), pitch, lags)
        fine = None
        if a.fine_windows:
            side = math.ceil(math.sqrt(a.fine_windows))
            flags = boundary.geometric_lags(1, a.fine_res // 2, max(3, round(2 * math.log2(a.fine_res // 2))))
            say(f"integrating {side * side} windows of {a.fine_res}x{a.fine_res} px, pitch {fine_pitch:.3g} rad")
            scaling = scaling + boundary.window_scaling(params, fine_pitch, a.fine_res, a.fine_windows, flags,
                                                        a.outcome, a.seed, a.device, progress=not a.quiet)
            fine = {"windows": side * side, "res": a.fine_res, "pitch_rad": fine_pitch, "seed": a.seed,
                    "lags": [int(k) for k in flags]}
        if not (scaling.changed > 0).any():
            raise ParamError("--from" if a.from_map is not None else "--t-max",
                             f"every start has the same outcome ({a.outcome}) at every separation: the map has no "
                             "boundary to measure (raise --t-max or move the window)")
        try:
            fit = boundary.fit_exponent(scaling, a.eps_min, a.eps_max, a.confidence)
        except ValueError as e:
            raise ParamError("--eps-min" if a.eps_min is not None or a.eps_max is not None else "--lags",
                             str(e)) from None
        result = {
            "program": PROG,
            "method": "uncertainty exponent (Grebogi, McDonald, Ott, Yorke 1983): f(eps) ~ eps^alpha, D = 2 - alpha; "
                      "least squares of ln f on ln eps, Student-t interval from the residuals",
            "outcome": a.outcome,
            **fit.to_dict(),
            "fit_range": {"eps_min": fit.eps_range[0], "eps_max": fit.eps_range[1], "asked_eps_min": a.eps_min,
                          "asked_eps_max": a.eps_max, "units": "rad"},
            "grid_lags": {"k_min": a.k_min, "k_max": a.k_max, "pixel_rad": list(pitch)},
            "fine_windows": fine,
            "table": [dict(row, in_fit=bool(u)) for row, u in zip(scaling.rows(), fit.used)],
            "map": {**source, "params": params.to_dict(), "time_unit": params.time_unit_label},
        }
        title = f"Uncertainty exponent of the flip map's boundary (outcome: {a.outcome})"
        img = boundary.dimension_figure(scaling, fit, title, figure.figure_subtitle(params))
        plan.write(prefix.name + ".json", json_bytes(result))
        plan.write(prefix.name + ".png", encode_png(img))
        written = plan.commit()
    lo, hi = fit.dimension_interval
    print(f"{PROG}: D = {fit.dimension:.4f}, {100 * fit.confidence:g}% interval [{lo:.4f}, {hi:.4f}] "
          f"(alpha = {fit.alpha:.4f}; {int(fit.used.sum())} separations from {fit.eps_range[0]:.3g} to "
          f"{fit.eps_range[1]:.3g} rad, outcome {a.outcome})")
    say("wrote " + ", ".join(str(w) for w in written))
    return 0


def entry(argv: list[str] | None = None) -> int:
    return run_cli(PROG, main, argv)


if __name__ == "__main__":
    sys.exit(entry())
