"""Write tests/reference/maps.npz: every map kind's output for a fixed set of small CPU runs.

Run from the repository root (``PYTHONPATH=$PWD python3 tests/reference/make_reference.py``).
The file was written by the device code as it stood before the one-driver redesign
(commit "Tests: reference maps of the pre-driver kernels"); ``tests/test_reference_maps.py``
checks that today's code still computes them.  Each case is a (name, kind, RunParams
fields, MapOptions fields) entry of :data:`CASES`; the npz holds ``<name>/values``
(float64), ``<name>/status`` (int32) and ``<name>/steps`` (int64, pendulum-steps).
"""

import os
import sys

import numpy as np

CASES = [
    # flip: both models, both precisions
    ("flip_point_f64", "flip", dict(model="point", precision="float64"), {}),
    ("flip_rod_f32", "flip", dict(model="rod", precision="float32"), {}),
    ("flip_rod_f64", "flip", dict(model="rod", precision="float64"), {}),
    ("flip_point_f32", "flip", dict(model="point", precision="float32"), {}),
    # FTLE: tangent and twin
    ("ftle_tangent_point_f64", "ftle", dict(model="point", precision="float64"), dict(renorm=7)),
    ("ftle_tangent_rod_f32", "ftle", dict(model="rod", precision="float32"), {}),
    ("ftle_twin_rod_f64", "ftle", dict(model="rod", precision="float64"), dict(ftle_method="twin", delta0=1e-7)),
    ("ftle_twin_point_f32", "ftle", dict(model="point", precision="float32"), dict(ftle_method="twin", delta0=1e-3, tol=1e-1)),
    # horizon
    ("horizon_rod_f64", "horizon", dict(model="rod", precision="float64"), dict(delta0=1e-3, tol=3e-3)),
    ("horizon_point_f32", "horizon", dict(model="point", precision="float32"), dict(delta0=1e-3, tol=3e-2, twin_offset="plus")),
    # energy
    ("energy_rod_f64", "energy", dict(model="rod", precision="float64"), {}),
    ("energy_point_f32", "energy", dict(model="point", precision="float32"), dict(energy_scale="absolute")),
    # trust: flip/state, halfdt/fp64
    ("trust_flip_halfdt_point_f64", "trust", dict(model="point", precision="float64"), dict(trust_tol=1e-6)),
    ("trust_flip_halfdt_rod_f32", "trust", dict(model="rod", precision="float32"), dict(trust_tol=1e-5)),
    ("trust_state_halfdt_rod_f64", "trust", dict(model="rod", precision="float64"), dict(trust_on="state", trust_tol=1e-8)),
    ("trust_flip_fp64_point_f32", "trust", dict(model="point", precision="float32"), dict(trust_ref="fp64", trust_tol=1e-5)),
    ("trust_state_fp64_rod_f32", "trust", dict(model="rod", precision="float32"), dict(trust_on="state", trust_ref="fp64", trust_tol=1e-4)),
]

#: Shared run settings: 24² pixels over most of the window, 6 time units at dt 0.02 (300
#: steps): long enough that most maps have pixels in every state, short enough for seconds.
BASE = dict(res=24, span1=2.9, span2=2.9, t_max=6.0, dt=0.02)


def params_of(case, base=BASE):
    from dpwarp.params import RunParams

    _, _, run, _ = case
    return RunParams(**{**base, **run})


def options_of(case):
    from dpwarp.maps import MapOptions

    return MapOptions(**case[3])


def write(path, cases=CASES, base=BASE, rejected=False):
    """Compute every case on the CPU (16² tiles) and save the npz; ``rejected``: also the
    rejected steps (adaptive runs)."""
    from dpwarp.maps import compute_map

    out = {}
    for case in cases:
        name, kind = case[0], case[1]
        r = compute_map(kind, params_of(case, base), options_of(case), "cpu", tile_size=16)
        out[name + "/values"] = r.values
        out[name + "/status"] = r.status
        out[name + "/steps"] = np.int64(r.pendulum_steps)
        if rejected:
            out[name + "/rejected"] = np.int64(r.rejected_steps)
        print(name, "statuses", dict(zip(*np.unique(r.status, return_counts=True))), "steps", r.pendulum_steps,
              "rejected", r.rejected_steps, "rhs", r.rhs_evaluations, file=sys.stderr)
    np.savez_compressed(path, **out)


if __name__ == "__main__":
    write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "maps.npz"))
