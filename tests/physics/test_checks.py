"""The shared validators of numeric parameters (fogsim.physics.checks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_array, real_scalar


@pytest.mark.parametrize("value", [2, 2.0, np.int64(2), np.int8(2), np.float32(2.0), np.float64(2.0),
                                   np.array(2.0), np.array([2]), np.array([[2.0]])])
def test_real_scalar_accepts_python_and_numpy_numbers(value):
    x = real_scalar(value, "h")
    assert x == 2.0 and type(x) is float


@pytest.mark.parametrize("value", [True, False, np.bool_(True), None, "2", b"2", 2j, [2.0], (2.0,),
                                   np.array([1.0, 2.0]), np.array(["2"]), np.array([True]),
                                   math.nan, np.float32("nan"), math.inf, -math.inf, 10 ** 400])
def test_real_scalar_refuses_with_one_line_naming_the_parameter(value):
    pattern = r"^height_m=.*: expected a finite number( \(a single real number\))?$"
    with pytest.raises(FogsimInputError, match=pattern) as e:
        real_scalar(value, "height_m")
    assert "\n" not in str(e.value)


def test_real_scalar_range_and_inf():
    assert real_scalar(0.0, "a", lo=0.0) == 0.0
    with pytest.raises(FogsimInputError, match=r"^a=0.0: expected a finite number > 0$"):
        real_scalar(0.0, "a", lo=0.0, lo_open=True)
    with pytest.raises(FogsimInputError, match=r"in \[0, 1\]$"):
        real_scalar(1.5, "a", lo=0.0, hi=1.0)
    with pytest.raises(FogsimInputError, match=r"in \(-1, 1\)$"):
        real_scalar(1.0, "g", lo=-1.0, hi=1.0, lo_open=True, hi_open=True)
    assert real_scalar(math.inf, "top_m", lo=0.0, allow_inf=True) == math.inf
    with pytest.raises(FogsimInputError, match="top_m"):
        real_scalar(-math.inf, "top_m", lo=0.0, allow_inf=True)
    with pytest.raises(FogsimInputError, match=r"^x=-1: expected what I said$"):
        real_scalar(-1, "x", lo=0.0, expected="what I said")


def test_int_scalar():
    assert int_scalar(np.int64(3), "w", lo=1) == 3 and type(int_scalar(np.int64(3), "w")) is int
    for bad in (True, 2.0, 2.5, "3", None, np.array([1, 2]), np.float64(3.0)):
        with pytest.raises(FogsimInputError, match=r"^w=.*: expected an integer"):
            int_scalar(bad, "w", lo=1)
    with pytest.raises(FogsimInputError, match=r"^w=0: expected an integer >= 1$"):
        int_scalar(0, "w", lo=1)


def test_real_array():
    a = real_array([1, 2, np.inf], "d", lo=0.0, allow_inf=True)
    assert a.dtype == np.float64 and a.tolist() == [1.0, 2.0, np.inf]
    assert real_array(np.ones(2, np.float32), "x", keep_float=True).dtype == np.float32
    for bad, match in [([1.0, np.nan], "contains 1 NaN"), ([1.0, -np.inf], "infinite"),
                       ([-1.0, 2.0], "values from -1 to 2"), (np.array([True]), "bool"),
                       (None, "d=None"), ("1", "d='1'"), ([[1.0], [1.0, 2.0]], "array of numbers"),
                       (-2.0, r"^d=-2.0: expected a finite number >= 0$")]:
        with pytest.raises(FogsimInputError, match=match):
            real_array(bad, "d", lo=0.0)
    with pytest.raises(FogsimInputError, match="1-D"):
        real_array([[1.0]], "s", max_ndim=1)
    assert np.isnan(real_array([np.nan, 1.0], "t", lo=0.0, hi=1.0, allow_nan=True)[0])
