"""Throughput benchmark: dpwarp against NumPy, PyTorch, JAX and hand-written CUDA C.

See :mod:`dpwarp.bench.cli` (``dpwarp bench``, ``scripts/bench.py``) and docs/performance.md.
"""
