"""Write tests/reference/dopri5_maps.npz: maps of the fixed-step ``dopri5`` for a fixed set of
small CPU runs.

Run from the repository root (``PYTHONPATH=$PWD python3 tests/reference/make_dopri5_reference.py``).
The file was written while ``dopri5`` still stepped with its own copy of the Dormand–Prince
tableau (commit "Tests: reference maps of the fixed-step dopri5"), before it became the
``dopri54`` pair's tableau at constant step; ``tests/test_reference_maps.py`` checks that
today's code still computes them.  Cases, run settings and the npz layout are those of
:mod:`make_reference` (``<name>/values``, ``/status``, ``/steps``).
"""

import os
import sys

try:  # as a script (tests/reference on sys.path) or as the tests' package module
    import make_reference
except ImportError:
    from . import make_reference

CASES = [
    ("dopri5_flip_rod_f64", "flip", dict(integrator="dopri5", model="rod", precision="float64"), {}),
    ("dopri5_flip_point_f32", "flip", dict(integrator="dopri5", model="point", precision="float32"), {}),
    ("dopri5_ftle_tangent_point_f64", "ftle", dict(integrator="dopri5", model="point", precision="float64"), dict(renorm=7)),
    ("dopri5_ftle_twin_rod_f32", "ftle", dict(integrator="dopri5", model="rod", precision="float32"),
     dict(ftle_method="twin", delta0=1e-3, tol=1e-1)),
    ("dopri5_energy_rod_f64", "energy", dict(integrator="dopri5", model="rod", precision="float64"), {}),
]

BASE = make_reference.BASE
params_of = make_reference.params_of
options_of = make_reference.options_of

if __name__ == "__main__":
    make_reference.write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "dopri5_maps.npz"),
                         CASES, BASE)
