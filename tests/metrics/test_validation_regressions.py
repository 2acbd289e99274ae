"""Regressions of the input audit (fogsim.metrics): SSIM's window, constants and channel axis,
CIEDE2000's weighting factors and confusion matrices of uint64 labels."""

import warnings

import numpy as np
import pytest

from fogsim.metrics import ciede2000, confusion_matrix, ssim
from tests.checks import refused

RNG = np.random.default_rng(0)
A = RNG.random((32, 32, 3))
B = RNG.random((32, 32, 3))


def _refused(fn, name):
    return refused(fn, match=name)


@pytest.mark.parametrize("kw, name", [
    ({"win_size": -3}, "win_size=-3"), ({"win_size": 1}, "win_size=1"), ({"win_size": 4}, "win_size=4"),
    ({"win_size": 5.0}, "win_size=5.0"), ({"win_size": True}, "win_size=True"),
    ({"K1": 0}, "K1=0"), ({"K1": float("nan")}, "K1=nan"), ({"K1": -0.01}, "K1=-0.01"),
    ({"K2": 0}, "K2=0"), ({"K2": float("inf")}, "K2=inf"), ({"K2": "0.03"}, "K2='0.03'"),
    ({"sigma": True}, "sigma=True"), ({"sigma": 0}, "sigma=0"),
    ({"channel_axis": 5}, "channel_axis=5"), ({"channel_axis": -4}, "channel_axis=-4"),
    ({"channel_axis": "x"}, "channel_axis='x'"), ({"channel_axis": 1.0}, "channel_axis=1.0"),
])
def test_ssim_refuses_bad_parameters(kw, name):
    _refused(lambda: ssim(A, B, data_range=1.0, **kw), name)


def test_ssim_constant_images_with_zero_constants_refused_not_nan():
    one = np.ones((32, 32))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _refused(lambda: ssim(one, one, data_range=1.0, K1=0, K2=0), "K1=0")


def test_ssim_takes_numpy_scalars():
    ref = ssim(A, B, data_range=1.0)
    assert ssim(A, B, data_range=np.float32(1.0), sigma=np.float32(1.5), K1=np.float64(0.01),
                K2=np.float32(0.03), channel_axis=np.int64(-1)) == pytest.approx(ref, rel=1e-6)
    plain = ssim(A, B, data_range=1.0, gaussian_weights=False, win_size=7)
    assert ssim(A, B, data_range=1.0, gaussian_weights=False, win_size=np.int64(7)) == plain
    assert ssim(A, B, data_range=1.0, channel_axis=2) == ref


@pytest.mark.parametrize("kw, name", [({"kL": 0}, "kL=0"), ({"kL": -1}, "kL=-1"),
                                      ({"kC": float("nan")}, "kC=nan"), ({"kH": float("inf")}, "kH=inf"),
                                      ({"kH": "1"}, "kH='1'"), ({"kL": True}, "kL=True")])
def test_ciede2000_refuses_bad_weighting_factors(kw, name):
    _refused(lambda: ciede2000(A, B, data_range=1.0, **kw), name)


def test_ciede2000_takes_numpy_weighting_factors():
    ref = ciede2000(A, B, data_range=1.0, kL=2.0)
    assert ciede2000(A, B, data_range=1.0, kL=np.float32(2.0), kC=np.int64(1)) == pytest.approx(ref)


def test_confusion_matrix_reports_the_true_uint64_value():
    big = 2**63 + 1
    msg = _refused(lambda: confusion_matrix(np.array([big], np.uint64), np.array([0], np.uint64), 3),
                   "pred:")
    assert str(big) in msg
    msg = _refused(lambda: confusion_matrix(np.array([0], np.uint64), np.array([2**64 - 1], np.uint64), 3,
                                            ignore_index=-1), "gt:")  # not wrapped onto -1 and ignored
    assert str(2**64 - 1) in msg
    assert confusion_matrix(np.array([0, 1], np.uint64), np.array([1, 1], np.uint64), 2).tolist() == \
        [[0, 0, 0], [1, 1, 0]]
