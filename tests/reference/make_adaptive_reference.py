"""Write tests/reference/adaptive_maps.npz: adaptive (embedded-pair) flip and trust maps of a
fixed set of small CPU runs.

Run from the repository root (``PYTHONPATH=$PWD python3 tests/reference/make_adaptive_reference.py``).
The file was written by the flip-only adaptive kernels as they stood before adaptive steps
moved onto the advance driver (commit "Tests: reference maps of the flip-only adaptive
kernels"); ``tests/test_reference_maps.py`` checks that today's code still computes them.

Rewritten once since, when flips inside a step (an arm passing π and falling back between two
step ends) came to be found: of the nine cases two changed, both dop853 at rtol 1e-5 in float32.
In ``aflip_dop853_point_f32`` six pixels changed (three mirrored pairs): two flips that had been
missed and one found 3.1 time units late now agree with SciPy's DOP853 event location at rtol
1e-12 (4.8552 against 4.8553, 10.2955 against 10.2950, 6.4254 against 6.4255); in
``atrust_dop853_point_fp64ref`` six pixels changed status with them (four now trusted, two
untrusted by 2e-3 where both runs had missed the flip).  Every other case is bitwise as before.
Each case of :data:`CASES` is (name, kind, RunParams fields, MapOptions fields); the npz
holds ``<name>/values`` (float64), ``<name>/status`` (int32), ``<name>/steps`` (int64,
accepted pendulum-steps) and ``<name>/rejected`` (int64, rejected steps).
"""

import os
import sys

try:  # as a script (tests/reference on sys.path) or as the tests' package module
    import make_reference
except ImportError:
    from . import make_reference

CASES = [
    # flip: both pairs, both models, both precisions
    ("aflip_dopri54_point_f64", "flip", dict(integrator="dopri54", model="point", precision="float64", rtol=1e-9, atol=1e-11), {}),
    ("aflip_dopri54_rod_f32", "flip", dict(integrator="dopri54", model="rod", precision="float32", rtol=1e-5, atol=1e-7), {}),
    ("aflip_dop853_point_f32", "flip", dict(integrator="dop853", model="point", precision="float32", rtol=1e-5, atol=1e-7), {}),
    ("aflip_dop853_rod_f64", "flip", dict(integrator="dop853", model="rod", precision="float64", rtol=1e-10, atol=1e-12), {}),
    ("aflip_dopri54_rod_f64", "flip", dict(integrator="dopri54", model="rod", precision="float64"), {}),
    ("aflip_dop853_point_f64", "flip", dict(integrator="dop853", model="point", precision="float64"), {}),
    # trust (flip mode): rtol against rtol/10, and float32 against float64 at the same rtol
    ("atrust_dopri54_point_f64", "trust", dict(integrator="dopri54", model="point", precision="float64", rtol=1e-8, atol=1e-10), dict(trust_tol=1e-5)),
    ("atrust_dop853_rod_f32", "trust", dict(integrator="dop853", model="rod", precision="float32", rtol=1e-5, atol=1e-7), dict(trust_tol=1e-3)),
    ("atrust_dop853_point_fp64ref", "trust", dict(integrator="dop853", model="point", precision="float32", rtol=1e-5, atol=1e-7), dict(trust_ref="fp64", trust_tol=1e-3)),
]

#: Shared run settings: 24² pixels over most of the window, 12 time units in progress
#: segments of 0.5 (launch granularity only: adaptive maps do not depend on it).
BASE = dict(res=24, span1=2.9, span2=2.9, t_max=12.0, dt=0.5)


def params_of(case):
    return make_reference.params_of(case, BASE)


options_of = make_reference.options_of

if __name__ == "__main__":
    make_reference.write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "adaptive_maps.npz"),
                         CASES, BASE, rejected=True)
