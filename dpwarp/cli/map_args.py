"""The map options on the command line (shared by ``flipmap --map`` and ``atlas``): ``--map``
and every kind's own options, as each kind declares them (:mod:`dpwarp.kinds`)."""

from __future__ import annotations

from ..kinds import MAP_KINDS, MapOptions, add_map_arguments as _add_kind_arguments, options_from_args as _read


def add_map_arguments(parser, with_map: bool = True) -> None:
    """Add every map kind's options (and ``--map`` if ``with_map``) to an argparse parser."""
    g = parser.add_argument_group(f"map kinds (--map {'|'.join(MAP_KINDS)}) and their options")
    if with_map:
        g.add_argument("--map", choices=tuple(MAP_KINDS), default="flip",
                       help="; ".join(f"{k.name}: {k.title}" for k in MAP_KINDS.values()) + ". Default %(default)s")
    _add_kind_arguments(g)


def options_from_args(a) -> MapOptions:
    """Every kind's options read back from parsed arguments (each kind checks its own)."""
    return _read(a)
