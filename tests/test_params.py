import math

import numpy as np
import pytest

from dpwarp.params import ParamError, RunParams, option_of


def test_defaults_are_valid():
    p = RunParams()
    assert p.model == "rod" and p.res == 256
    assert p.n_steps == 10000 and p.h == pytest.approx(0.01)


def test_step_is_never_longer_than_dt():
    p = RunParams(t_max=1.0, dt=0.3)
    assert p.n_steps == 4 and p.h == pytest.approx(0.25)


@pytest.mark.parametrize(
    "changes, option",
    [
        ({"res": 0}, "--res"),
        ({"res": -5}, "--res"),
        ({"res": 10**9}, "--res"),
        ({"res": 2.5}, "--res"),
        ({"dt": 0.0}, "--dt"),
        ({"dt": -1.0}, "--dt"),
        ({"dt": math.nan}, "--dt"),
        ({"t_max": 0.0}, "--t-max"),
        ({"t_max": math.inf}, "--t-max"),
        ({"m1": -1.0}, "--m1"),
        ({"g": math.nan}, "--g"),
        ({"model": "quadruple"}, "--system"),
        ({"model": "triple", "masses": (1.0, 2.0)}, "--m"),
        ({"model": "triple", "plane": (1, 4)}, "--plane"),
        ({"model": "triple", "fixed": (4.0,)}, "--fixed"),
        ({"model": "point", "plane": (1, 3)}, "--plane"),
        ({"integrator": "euler9"}, "--integrator"),
        ({"precision": "float16"}, "--precision"),
        ({"span1": 3.2}, "--span"),
        ({"center2": 1.0, "span2": 2.2}, "--span"),
        ({"center1": 1e308}, "--center"),  # a centre outside (−π, π) is the centre's fault, not the span's
        ({"center2": -4.0, "span2": 0.1}, "--center"),
        ({"model": "point", "m2": 1e200}, "--m2"),  # m2/m1 = 1e200: the coefficients overflow
        ({"model": "point", "m1": 1e-200, "m2": 1.0}, "--m2"),
        ({"model": "point", "m2": 1e7, "precision": "float32"}, "--m2"),  # a singular mass matrix in float32
        ({"m1": 1e-310, "m2": 1e-310}, "--m1"),  # below the smallest normal float64
        ({"l2": 1e-12, "precision": "float32"}, "--l2"),
        ({"l1": 1e200, "time_unit": "seconds"}, "--l1"),
        ({"dt": 2.0, "t_max": 1.0}, "--dt"),
    ],
)
def test_bad_values_name_their_option(changes, option):
    with pytest.raises(ParamError) as e:
        RunParams(**changes)
    assert e.value.option == option
    field = [k for k in changes if option_of(k) == option][-1]
    assert e.value.argument == field and str(e.value).startswith(field + ": ")  # the library names the argument


@pytest.mark.parametrize(
    "changes",
    [
        {"fast_math": "False"}, {"fast_math": 0}, {"energy_skip": "yes"}, {"energy_skip": None},
        {"res": True}, {"res": 64.0}, {"res": "64"}, {"m1": "1.0"}, {"t_max": True}, {"omega1": None},
        {"model": 3}, {"precision": None},
    ],
)
def test_wrong_types_are_refused_not_coerced(changes):
    (field,) = changes
    with pytest.raises(ParamError) as e:
        RunParams(**changes)
    assert e.value.argument == field


def test_numpy_scalars_are_numbers():
    p = RunParams(res=np.int64(32), t_max=np.float32(2.0), fast_math=np.bool_(False))
    assert p.res == 32 and type(p.res) is int and p.t_max == 2.0 and p.fast_math is False


def test_absurd_step_count_is_refused_in_one_short_line():
    with pytest.raises(ParamError) as e:
        RunParams(dt=1e-300)
    assert e.value.argument == "dt" and len(str(e.value)) < 120


def test_natural_units_rescale_lengths_and_gravity():
    p = RunParams(l1=2.0, l2=1.0, g=9.81, time_unit="natural")
    assert p.physical_constants() == (1.0, 1.0, 1.0, 0.5, 1.0)
    q = p.replace(time_unit="seconds")
    assert q.physical_constants() == (1.0, 1.0, 2.0, 1.0, 9.81)


def test_huge_or_tiny_equal_masses_are_integrated_as_unit_masses():
    """Only m2/m1 matters; masses far from 1 are integrated as (1, m2/m1), so the run is the
    unit-mass run bit for bit, while ordinary masses are used exactly as given."""
    for model in ("point", "rod"):
        unit = RunParams(model=model).physical_constants()
        for m in (1e200, 1e-200, 2.0**30, 1e300):
            p = RunParams(model=model, m1=m, m2=m)
            assert p.physical_constants() == unit and p.mass_scale == 1.0 / m
        assert RunParams(model=model, m1=1e30, m2=3e30).physical_constants()[:2] == (1.0, 3e30 / 1e30)
    p = RunParams(m1=3.0, m2=7.0)
    assert p.physical_constants()[:2] == (3.0, 7.0) and p.mass_scale == 1.0


def test_tolerances_are_ignored_by_fixed_step_solvers_and_checked_for_adaptive_ones():
    for rtol, atol in ((0.0, None), (-1.0, 0.0), (1e-20, 5.0)):
        for integrator in ("rk4", "dopri5", "gauss4"):
            p = RunParams(integrator=integrator, rtol=rtol, atol=atol)
            assert p == RunParams(integrator=integrator)  # the run (and its tile key) does not depend on them
    for integrator in ("dopri54", "dop853"):
        with pytest.raises(ParamError) as e:
            RunParams(integrator=integrator, rtol=0.0)
        assert e.value.option == "--rtol"
        with pytest.raises(ParamError) as e:
            RunParams(integrator=integrator, atol=-1.0)
        assert e.value.option == "--atol"
    with pytest.raises(ParamError) as e:
        RunParams(rtol="tight")  # not a number is still a mistake
    assert e.value.argument == "rtol"
