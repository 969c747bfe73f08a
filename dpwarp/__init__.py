"""dpwarp: integrate millions of double pendulums at once and turn them into chaos maps.

The public names, importable from ``dpwarp`` (each loaded on first use, so that
``import dpwarp`` and ``dpwarp --help`` stay quick)::

    from dpwarp import RunParams, compute_flip_map
    r = compute_flip_map(RunParams(res=256, t_max=100.0), device="auto")
    r.values, r.status        # (256, 256) float64 flip times (NaN: no flip), int32 status codes
    r.image()                 # (256, 256, 3) uint8 RGB; a notebook shows ``r`` as its labelled figure

``compute_map(kind, params, MapOptions(...))`` computes the sensitivity maps (``ftle``,
``horizon``, ``energy``, ``trust``); ``integrate``/``energies``/``derivatives`` take and
return (N, 4) arrays of states; ``MODELS`` and ``SOLVERS`` are the registries of
equations of motion and of solvers (``INTEGRATORS`` is the same registry under its older name).
"""

from __future__ import annotations

import importlib

#: public name -> module it lives in, or (module, the name there)
_PUBLIC = {
    "RunParams": "dpwarp.params",
    "ParamError": "dpwarp.params",
    "MapOptions": "dpwarp.maps",
    "compute_map": "dpwarp.maps",
    "MAP_KINDS": "dpwarp.maps",
    "compute_flip_map": "dpwarp.flipmap",
    "MapResult": "dpwarp.result",
    "RunResult": "dpwarp.engine",
    "run_map": "dpwarp.engine",
    "integrate": "dpwarp.trajectory",
    "energies": "dpwarp.trajectory",
    "derivatives": "dpwarp.trajectory",
    "MODELS": "dpwarp.kernels.models",
    "SOLVERS": "dpwarp.kernels.solvers",
    "INTEGRATORS": ("dpwarp.kernels.solvers", "SOLVERS"),
    "Status": "dpwarp.kernels.status",
}

__all__ = sorted(_PUBLIC) + ["__version__"]


from .version import __version__  # noqa: E402


def __getattr__(name: str):
    where = _PUBLIC.get(name)
    if where is None:
        raise AttributeError(f"module 'dpwarp' has no attribute {name!r}")
    module, attr = where if isinstance(where, tuple) else (where, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
