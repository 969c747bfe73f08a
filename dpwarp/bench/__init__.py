"""Throughput benchmark: dpwarp against NumPy, PyTorch, JAX and hand-written CUDA C.

See :mod:`dpwarp.bench.cli` (``scripts/bench.py``) and docs/performance.md.
"""
