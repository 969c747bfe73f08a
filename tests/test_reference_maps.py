"""Every map kind reproduces the reference outputs saved before the device layer was redesigned.

``tests/reference/maps.npz`` holds the values, status codes and pendulum-step counts of a
fixed set of small CPU runs (every map kind, both models, float32 and float64; see
``tests/reference/make_reference.py``), written by the pre-redesign kernels.  Those
kernels used the polynomial sin/cos for the CPU flip map and the platform sin/cos for
every sensitivity map, so the maps computed with the same trig (the default for flip,
``KernelOptions(trig="native")`` for the others) must match them bitwise: values,
statuses and step counts.
"""

import os

import numpy as np
import pytest

from dpwarp.kernels.options import KernelOptions
from dpwarp.maps import compute_map

from reference.make_reference import CASES, options_of, params_of

REF = np.load(os.path.join(os.path.dirname(__file__), "reference", "maps.npz"))


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


# one pixel per thread (with refill): the CPU lanes compute the same bits (test_optimised_kernels)
# and, with library sin/cos in them, take minutes to compile
NATIVE = KernelOptions(trig="native", lanes=1)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_map_matches_reference_bitwise(case):
    """The driver with refill and the platform sin/cos: the old bits.

    The trust map now runs the judged map's own kernels twice and compares afterwards, so
    its reference run is no longer stopped early: its step count is larger, its values
    and statuses are the same."""
    name, kind = case[0], case[1]
    kernel = KernelOptions() if kind == "flip" else NATIVE
    r = compute_map(kind, params_of(case), options_of(case), "cpu", kernel=kernel, tile_size=16)
    assert _same(r.status, REF[name + "/status"])
    assert _same(r.values, REF[name + "/values"])
    if kind == "trust":
        assert r.pendulum_steps >= int(REF[name + "/steps"])
    else:
        assert r.pendulum_steps == int(REF[name + "/steps"])


from reference import make_adaptive_reference as adaptive_reference  # noqa: E402

AREF = np.load(os.path.join(os.path.dirname(__file__), "reference", "adaptive_maps.npz"))


@pytest.mark.parametrize("case", adaptive_reference.CASES, ids=[c[0] for c in adaptive_reference.CASES])
def test_adaptive_map_matches_reference_bitwise(case):
    """Adaptive flip and trust maps (the default CPU kernels): the bits of the reference
    written before adaptive steps moved onto the advance driver, values, statuses, accepted
    and rejected step counts.  The per-pixel arithmetic (attempt, controller, dense-output
    root) is unchanged, so nothing less than bitwise equality is accepted."""
    name, kind = case[0], case[1]
    r = compute_map(kind, adaptive_reference.params_of(case), adaptive_reference.options_of(case), "cpu",
                    tile_size=16)
    assert _same(r.status, AREF[name + "/status"])
    assert _same(r.values, AREF[name + "/values"])
    assert r.pendulum_steps == int(AREF[name + "/steps"])
    assert r.rejected_steps == int(AREF[name + "/rejected"])


from reference import make_dopri5_reference as dopri5_reference  # noqa: E402

DREF = np.load(os.path.join(os.path.dirname(__file__), "reference", "dopri5_maps.npz"))


@pytest.mark.parametrize("case", dopri5_reference.CASES, ids=[c[0] for c in dopri5_reference.CASES])
def test_fixed_step_dopri5_map_matches_reference_bitwise(case):
    """Fixed-step dopri5 maps (the default CPU kernels): the bits written while dopri5 had its own
    copy of the Dormand–Prince tableau; it is now the dopri54 pair's tableau at constant step,
    the same coefficients summed in the same order, so nothing less than bitwise equality."""
    name, kind = case[0], case[1]
    r = compute_map(kind, dopri5_reference.params_of(case), dopri5_reference.options_of(case), "cpu", tile_size=16)
    assert _same(r.status, DREF[name + "/status"])
    assert _same(r.values, DREF[name + "/values"])
    assert r.pendulum_steps == int(DREF[name + "/steps"])
