"""Package discovery for dpwarp; everything else is declared in pyproject.toml.

Every package under ``dpwarp/`` is found automatically, and the top-level ``kernels/``
folder (device code only) ships as ``dpwarp.kernels``, with any subpackage it gains.
A top-level ``kernels`` package would clash with another PyPI project of that name.
pyproject.toml cannot say both at once: its ``packages.find`` names packages after
their folders.
"""

from setuptools import find_packages, setup

# a source checkout may hold the link dpwarp/kernels -> ../kernels (for PYTHONPATH use): skip it
host = find_packages(include=["dpwarp", "dpwarp.*"], exclude=["dpwarp.kernels", "dpwarp.kernels.*"])
device = ["dpwarp.kernels"] + [f"dpwarp.kernels.{p}" for p in find_packages("kernels")]

setup(packages=host + device, package_dir={"dpwarp.kernels": "kernels"})
