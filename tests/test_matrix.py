"""The full variant matrix (``-m matrix``): every solver × map kind × precision, on the product's
own SIMD lanes against one pixel per thread without refill, cut into other tiles.

Each combination compiles its own kernels (the SIMD lanes of an adaptive pair take minutes on
a 2-core CPU), so the default suite keeps each solver, kind and precision once elsewhere and
this file runs only when asked for (CI runs as much of it as its time budget allows).  Kernel
options change no bit of a pixel's arithmetic (same sin/cos), so the maps must be identical.
"""

import numpy as np
import pytest

from dpwarp.kernels.options import KernelOptions
from dpwarp.kernels.solvers import SOLVERS
from dpwarp.kernels.status import Status
from dpwarp.maps import MapOptions, compute_map
from dpwarp.params import RunParams

pytestmark = pytest.mark.matrix

CASES = {  # name: (map kind, MapOptions fields)
    "flip": ("flip", {}),
    "ftle": ("ftle", {}),
    "twin_ftle": ("ftle", dict(ftle_method="twin", delta0=1e-3)),  # float32 twins need delta0 >= 1024 ulps of pi
    "horizon": ("horizon", dict(delta0=1e-3, tol=1e-2)),
    "energy": ("energy", {}),
    "trust_flip": ("trust", dict(trust_tol=1e-6)),
    "trust_state": ("trust", dict(trust_on="state", trust_tol=1e-6)),
    "lyapunov": ("lyapunov", {}),
}


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("solver", list(SOLVERS))
def test_every_solver_kind_and_precision_gives_the_same_map_on_any_lanes(solver, case, precision, device):
    kind, fields = CASES[case]
    tol = {} if not SOLVERS[solver].adaptive else dict(rtol=1e-5 if precision == "float32" else 1e-8)
    params = RunParams(model="rod", res=12, span1=2.9, span2=2.9, t_max=3.0, dt=0.05, integrator=solver,
                       precision=precision, **tol)
    options = MapOptions(**fields)
    one = compute_map(kind, params, options, device, kernel=KernelOptions(trig="poly", lanes=1, refill=False),
                      tile_size=12)
    own = compute_map(kind, params, options, device, kernel=KernelOptions(trig="poly"), tile_size=5)
    assert not (one.status == Status.ACTIVE).any()
    np.testing.assert_array_equal(one.values, own.values)
    np.testing.assert_array_equal(one.status, own.status)
    assert one.pendulum_steps == own.pendulum_steps
