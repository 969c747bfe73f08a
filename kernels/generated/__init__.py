"""Device functions generated from the built-in systems' Lagrangians by :mod:`dpwarp.lagrangian`.

One module per system of :data:`dpwarp.systems.SYSTEMS`; rewrite them with
``python -m tools.generate_systems`` (a test checks they are up to date).
"""
