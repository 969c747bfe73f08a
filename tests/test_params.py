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
        ({"model": "triple"}, "--model"),
        ({"integrator": "euler9"}, "--integrator"),
        ({"precision": "float16"}, "--precision"),
        ({"span1": 3.2}, "--span"),
        ({"center2": 1.0, "span2": 2.2}, "--span"),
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
