"""Beer-Lambert transmittance.

Conventions: docs/physics.md#beer-lambert-transmittance, docs/physics.md#numbers-used-in-tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import Fog, mor_to_extinction, optical_depth, transmittance


@pytest.mark.parametrize("contrast", [0.05, 0.02])
def test_t_at_mor(contrast):
    sigma = mor_to_extinction(150.0, contrast)
    assert float(transmittance(150.0, sigma)) == pytest.approx(contrast, rel=1e-14)


def test_mor_of_fog_is_5_percent():
    fog = Fog.from_beta(0.02)
    assert float(transmittance(fog.mor_m, fog.sigma_t_per_m)) == pytest.approx(0.05, rel=1e-14)


def test_values_and_limits():
    d = np.array([[0.0, 10.0], [100.0, np.inf]])
    t = transmittance(d, 0.01)
    assert t.dtype == np.float64 and t.shape == d.shape
    assert t[0, 0] == 1.0
    assert t[1, 1] == 0.0
    assert t[0, 1] == pytest.approx(math.exp(-0.1), rel=1e-15)
    assert t[1, 0] == pytest.approx(math.exp(-1.0), rel=1e-15)


def test_clear_air_is_one_even_at_infinity():
    d = np.array([0.0, 5.0, np.inf])
    np.testing.assert_array_equal(transmittance(d, 0.0), [1.0, 1.0, 1.0])
    t = transmittance(d, np.array([0.0, 0.01, 0.0]))
    assert t.shape == (3, 3)
    np.testing.assert_array_equal(t[:, 0], 1.0)
    np.testing.assert_array_equal(t[:, 2], 1.0)
    assert t[2, 1] == 0.0 and t[0, 1] == 1.0


def test_per_channel():
    d = np.full((2, 3), 50.0)
    s = np.array([0.01, 0.02, 0.03])
    t = transmittance(d, s)
    assert t.shape == (2, 3, 3)
    np.testing.assert_allclose(t[0, 0], np.exp(-50.0 * s), rtol=1e-15)


def test_optical_depth():
    np.testing.assert_allclose(optical_depth([1.0, 2.0], 0.5), [0.5, 1.0])


@pytest.mark.parametrize("d", [[1.0, np.nan], [-1.0, 2.0]])
def test_bad_distance_names_parameter(d):
    with pytest.raises(FogsimInputError, match="^mydist"):
        transmittance(np.array(d), 0.01, name="mydist")


@pytest.mark.parametrize("s", [-0.01, np.nan, np.inf, [0.01, -1.0, 0.0]])
def test_bad_extinction(s):
    with pytest.raises(FogsimInputError, match="sigma_t_per_m"):
        transmittance(np.ones(3), s)
