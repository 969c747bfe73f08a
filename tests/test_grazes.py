"""No flip missed inside a step: an arm that passes π and falls back between two step ends.

The three starts below are those of a 128² point-mass map (t_max 64, θ ∈ [−3, 3]²) on which
dop853 at its default tolerance reported 6.41, 9.37 and 9.52 for flips at 2.21, 6.58 and 6.20:
an arm passed π by 3e-4 … 3e-3 rad for about 0.04 time units inside a 0.1 … 0.2 step.
"""

import math

import numpy as np
import pytest
import warp as wp
from physics_reference import reference_rhs

from dpwarp.flipmap import compute_flip_map
from dpwarp.kernels.flip import hermite_graze
from dpwarp.params import RunParams

scipy_integrate = pytest.importorskip("scipy.integrate")

GRAZING = ((2.8828125, 2.8828125), (2.2734375, 2.0859375), (2.9765625, 1.7109375))


def scipy_flip(c1, c2, t_max):
    """First time |θ1| or |θ2| reaches π (DOP853 with event location, rtol 1e-12)."""
    events = []
    for i in (0, 1):
        for sign in (1.0, -1.0):
            ev = (lambda i, sign: lambda t, s: s[i] - sign * math.pi)(i, sign)
            ev.terminal = True
            events.append(ev)
    f = reference_rhs("point", RunParams(model="point").physical_constants())
    sol = scipy_integrate.solve_ivp(f, (0.0, t_max), [c1, c2, 0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12,
                                    events=events)
    return min(e[0] for e in sol.t_events if len(e))


def one_start(c1, c2, integrator, dt, device, t_max=12.0):
    span = min(0.01, (math.pi - max(abs(c1), abs(c2))) / 2)
    p = RunParams(model="point", res=1, center1=c1, center2=c2, span1=span, span2=span, t_max=t_max, dt=dt,
                  integrator=integrator)
    m = compute_flip_map(p, device=device, progress=False)
    return float(m.values[0, 0])


@pytest.mark.parametrize("k", range(3))
def test_dop853_finds_the_flips_inside_its_steps(k, device):
    c1, c2 = GRAZING[k]
    ref = scipy_flip(c1, c2, 12.0)
    got = one_start(c1, c2, "dop853", 0.01, device)
    assert got == pytest.approx(ref, abs=1e-5), (got, ref)


def test_fixed_steps_find_a_graze_inside_a_long_step(device):
    """rk4 with steps of 0.1 and 0.2: the arm's excursion past π lasts less than a step."""
    c1, c2 = GRAZING[0]
    ref = scipy_flip(c1, c2, 12.0)
    for dt, tol in ((0.1, 1e-3), (0.2, 1e-2)):
        assert one_start(c1, c2, "rk4", dt, device) == pytest.approx(ref, abs=tol), dt


@wp.kernel
def _graze_eval(a: wp.array(dtype=wp.vec4d), s: wp.array(dtype=wp.float64)):
    i = wp.tid()
    v = a[i]
    s[i] = hermite_graze(v[0], v[1], v[2], v[3])


def _graze(rows, device):
    a = wp.array(np.array(rows, dtype=np.float64), dtype=wp.vec4d, device=device)
    s = wp.zeros(len(rows), dtype=wp.float64, device=device)
    wp.launch(_graze_eval, dim=len(rows), inputs=[a, s], device=device)
    return s.numpy()


def hermite(a0, a1, b0, b1, x):
    return ((2 * x**3 - 3 * x**2 + 1) * a0 + (x**3 - 2 * x**2 + x) * b0 + (3 * x**2 - 2 * x**3) * a1
            + (x**3 - x**2) * b1)


def test_hermite_graze_finds_the_first_crossing_and_is_odd(device):
    rows = [(3.10, 3.10, 0.2, -0.2), (-3.10, -3.10, -0.2, 0.2),  # over π at mid-step, and mirrored
            (3.0, 3.0, 0.2, -0.2),  # peaks at 3.05 < π
            (3.12, 3.05, 0.3, -0.5),  # asymmetric
            (3.10, 3.10, 0.2, 0.2)]  # no turning point: no graze (an end crossing is the observer's job)
    s = _graze(rows, device)
    assert s[0] == s[1] and 0.0 < s[0] < 0.5
    assert hermite(*rows[0], s[0]) == pytest.approx(math.pi, abs=1e-12)
    assert s[2] == 2.0 and s[4] == 2.0
    assert 0.0 < s[3] < 1.0 and hermite(*rows[3], s[3]) == pytest.approx(math.pi, abs=1e-12)
    # the crossing is the first one: the cubic stays below π before it
    xs = np.linspace(0.0, s[3], 200, endpoint=False)
    assert (hermite(*rows[3], xs) < math.pi).all()
