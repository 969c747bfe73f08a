"""Device code of dpwarp: Warp functions and kernels only, no I/O.

Installed as ``dpwarp.kernels`` (see ``pyproject.toml``): models (equations of
motion), integrators (time steppers) and map kernels (per-pixel updates).
"""
