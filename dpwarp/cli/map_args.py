"""The sensitivity-map options on the command line (shared by ``flipmap --map`` and ``atlas``)."""

from __future__ import annotations

from ..map_kinds import MAP_KINDS
from ..map_options import ENERGY_SCALES, FTLE_METHODS, TRUST_ON, TRUST_REFS, TWIN_OFFSETS, MapOptions


def add_map_arguments(parser, with_map: bool = True) -> None:
    """Add the sensitivity-map options (and ``--map`` if ``with_map``) to an argparse parser."""
    from .common import finite_float

    g = parser.add_argument_group("sensitivity maps (--map ftle|horizon|energy|trust)")
    if with_map:
        g.add_argument("--map", choices=tuple(MAP_KINDS), default="flip",
                       help="flip: flip time; ftle: largest finite-time Lyapunov exponent (1/time unit); horizon: "
                       "time until a twin --delta0 away leaves --tol; energy: max energy error / scale; trust: "
                       "where dt and dt/2 (or fp32 and fp64) agree. Default %(default)s")
    d = MapOptions()
    g.add_argument("--delta0", type=finite_float, default=d.delta0,
                   help="twin offset in theta1, rad (horizon, --ftle-method twin; default %(default)g). For the twin "
                   "FTLE 1e-7 is more accurate: below it, rounding of the states is a visible part of the separation "
                   "on fast-turning starts (measured: |lambda error| up to 7e-3 at 1e-9, 5e-5 at 1e-7)")
    g.add_argument("--tol", type=finite_float, default=d.tol,
                   help="horizon tolerance: angle-space distance in rad, delta0 < tol < pi (default %(default)g)")
    g.add_argument("--renorm", type=int, default=d.renorm,
                   help="FTLE renormalisation period in steps (default %(default)s)")
    g.add_argument("--ftle-method", choices=FTLE_METHODS, default=d.ftle_method,
                   help="tangent: variational equations (exact Jacobian); twin: renormalised twin (default %(default)s)")
    g.add_argument("--twin-offset", choices=TWIN_OFFSETS, default=d.twin_offset,
                   help="outward: twin moved away from theta1 = 0 (mirror-symmetric map); plus: +delta0 everywhere "
                   "(default %(default)s)")
    g.add_argument("--energy-scale", choices=ENERGY_SCALES, default=d.energy_scale,
                   help="range: divide by max V - min V = 2(d+e); absolute: model energy unit (default %(default)s)")
    g.add_argument("--trust-on", choices=TRUST_ON, default=d.trust_on,
                   help="compare the flip times or the final state (default %(default)s)")
    g.add_argument("--trust-ref", choices=TRUST_REFS, default=d.trust_ref,
                   help="halfdt: against dt/2 in the same precision; fp64: float32 run against float64 at the same "
                   "dt (default %(default)s)")
    g.add_argument("--trust-tol", type=finite_float, default=d.trust_tol,
                   help="agreement tolerance: time units (--trust-on flip) or rad (state) (default %(default)g)")


def options_from_args(a) -> MapOptions:
    return MapOptions(delta0=a.delta0, tol=a.tol, renorm=a.renorm, ftle_method=a.ftle_method,
                      twin_offset=a.twin_offset, energy_scale=a.energy_scale, trust_on=a.trust_on,
                      trust_ref=a.trust_ref, trust_tol=a.trust_tol)
