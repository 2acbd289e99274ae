"""Visibility conventions.

docs/physics.md#visibility-mor-and-contrast, docs/physics.md#numbers-used-in-tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import (
    CONTRAST_MOR,
    CONTRAST_VISUAL_RANGE,
    FOGGY_CITYSCAPES_BETAS_PER_M,
    extinction_to_mor,
    foggy_cityscapes_beta,
    mor_to_extinction,
)

LN20 = 2.995732273553991
MINUS_LN_002 = 3.912023005428146


def test_constants():
    assert CONTRAST_MOR == 0.05
    assert CONTRAST_VISUAL_RANGE == 0.02
    assert math.log(20.0) == pytest.approx(LN20, abs=1e-15)
    # the constants appear as MOR * sigma_t
    assert extinction_to_mor(1.0) == pytest.approx(LN20, rel=1e-15)
    assert extinction_to_mor(1.0, contrast=0.02) == pytest.approx(MINUS_LN_002, rel=1e-15)
    assert mor_to_extinction(1.0) == pytest.approx(LN20, rel=1e-15)
    assert mor_to_extinction(1.0, contrast=0.02) == pytest.approx(MINUS_LN_002, rel=1e-15)


@pytest.mark.parametrize("beta, mor", [(0.005, 599.15), (0.01, 299.57), (0.02, 149.79)])
def test_foggy_cityscapes_levels(beta, mor):
    assert extinction_to_mor(beta) == pytest.approx(mor, abs=0.005)
    assert mor_to_extinction(extinction_to_mor(beta)) == pytest.approx(beta, rel=1e-14)


def test_foggy_cityscapes_presets():
    assert FOGGY_CITYSCAPES_BETAS_PER_M == {"light": 0.005, "medium": 0.01, "dense": 0.02}
    assert foggy_cityscapes_beta("dense") == 0.02
    with pytest.raises(FogsimInputError, match="thick"):
        foggy_cityscapes_beta("thick")


def test_visual_range_table():
    # V(2 %) for 0.005 / 0.01 / 0.02 is 782.4 / 391.2 / 195.6 m (docs/physics.md#visibility-mor-and-contrast)
    got = extinction_to_mor(np.array([0.005, 0.01, 0.02]), contrast=0.02)
    np.testing.assert_allclose(got, [782.4, 391.2, 195.6], atol=0.05)
    # inverse: 600/300/150 m -> 0.00499/0.00999/0.01997 (5 %) and 0.00652/0.01304/0.02608 (2 %)
    v = np.array([600.0, 300.0, 150.0])
    np.testing.assert_allclose(mor_to_extinction(v), [0.00499, 0.00999, 0.01997], atol=5e-6)
    np.testing.assert_allclose(mor_to_extinction(v, 0.02), [0.00652, 0.01304, 0.02608], atol=5e-6)


@pytest.mark.parametrize("contrast", [0.05, 0.02])
@pytest.mark.parametrize("mor", [1.0, 49.93, 150.0, 1000.0])
def test_transmittance_at_visibility_is_contrast(mor, contrast):
    sigma = mor_to_extinction(mor, contrast)
    assert math.exp(-sigma * mor) == pytest.approx(contrast, rel=1e-14)


def test_scalar_and_array_returns():
    assert isinstance(mor_to_extinction(150.0), float)
    assert isinstance(extinction_to_mor(0.02), float)
    a = extinction_to_mor([0.01, 0.02])
    assert isinstance(a, np.ndarray) and a.shape == (2,)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_mor_and_extinction_refuse_non_positive(bad):
    with pytest.raises(FogsimInputError, match="mor_m"):
        mor_to_extinction(bad)
    with pytest.raises(FogsimInputError, match="sigma_t_per_m"):
        extinction_to_mor(bad)
    with pytest.raises(FogsimInputError, match="mor_m"):
        mor_to_extinction([100.0, bad])


@pytest.mark.parametrize("contrast", [0.0, 1.0, -0.05, 5.0])
def test_contrast_out_of_range(contrast):
    with pytest.raises(FogsimInputError, match="contrast"):
        mor_to_extinction(100.0, contrast)
    with pytest.raises(FogsimInputError, match="contrast"):
        extinction_to_mor(0.01, contrast)
