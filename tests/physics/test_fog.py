"""The Fog description: derived quantities and validation.

Conventions: docs/physics.md#visibility-mor-and-contrast,
docs/physics.md#wavelength-dependence-angstrom-law,
docs/physics.md#lidar-two-way-attenuation-and-backscatter,
docs/physics.md#numbers-used-in-tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import BACKSCATTER_K_ADVECTION, RGB_WAVELENGTHS_NM, Fog


def test_lidar_numbers():
    fog = Fog(sigma_t_per_m=0.06)
    assert fog.mor_m == pytest.approx(49.93, abs=0.005)
    assert fog.beta_back_per_m_sr == pytest.approx(9.213e-4, abs=5e-8)
    # beta_back = k / MOR
    assert fog.beta_back_per_m_sr == pytest.approx(BACKSCATTER_K_ADVECTION / fog.mor_m, rel=1e-14)
    assert BACKSCATTER_K_ADVECTION == 0.046
    assert fog.with_(backscatter_k=0.092).beta_back_per_m_sr == pytest.approx(
        2 * fog.beta_back_per_m_sr, rel=1e-14)


@pytest.mark.parametrize("beta, mor", [(0.005, 599.15), (0.01, 299.57), (0.02, 149.79)])
def test_from_beta_mor(beta, mor):
    fog = Fog.from_beta(beta)
    assert fog.sigma_t_per_m == beta
    assert fog.beta_per_m == beta
    assert fog.mor_m == pytest.approx(mor, abs=0.005)
    assert Fog.from_mor(fog.mor_m).sigma_t_per_m == pytest.approx(beta, rel=1e-14)


@pytest.mark.parametrize("contrast", [0.05, 0.02])
def test_from_mor_transmittance_at_mor(contrast):
    fog = Fog.from_mor(150.0, contrast=contrast)
    assert math.exp(-fog.sigma_t_per_m * 150.0) == pytest.approx(contrast, rel=1e-14)
    assert fog.visibility_m(contrast) == pytest.approx(150.0, rel=1e-14)
    if contrast == 0.02:
        # the same fog has a shorter 5 % MOR: ln 20 / -ln 0.02 of the 2 % range
        assert fog.mor_m == pytest.approx(150.0 * 2.995732273553991 / 3.912023005428146, rel=1e-13)


def test_clear():
    fog = Fog.clear()
    assert fog.sigma_t_per_m == 0.0
    assert fog.mor_m == math.inf
    assert fog.visibility_m(0.02) == math.inf
    assert fog.beta_back_per_m_sr == 0.0


def test_scattering_coefficient():
    fog = Fog(sigma_t_per_m=0.02, albedo=0.9)
    assert fog.sigma_s_per_m == pytest.approx(0.018, rel=1e-14)


def test_frozen_and_with():
    fog = Fog(sigma_t_per_m=0.01)
    with pytest.raises(Exception):
        fog.sigma_t_per_m = 0.02  # type: ignore[misc]
    g = fog.with_(hg_g=0.5)
    assert g.hg_g == 0.5 and fog.hg_g == 0.87 and g.sigma_t_per_m == 0.01
    with pytest.raises(FogsimInputError, match="albedo"):
        fog.with_(albedo=2.0)


@pytest.mark.parametrize("bad", [-0.01, math.nan, math.inf, -math.inf, "0.01", None])
def test_bad_extinction(bad):
    with pytest.raises(FogsimInputError, match="sigma_t_per_m"):
        Fog(sigma_t_per_m=bad)  # type: ignore[arg-type]


def test_numpy_scalar_extinction_accepted():
    fog = Fog(sigma_t_per_m=np.float32(0.01))
    assert type(fog.sigma_t_per_m) is float


@pytest.mark.parametrize("albedo", [-0.1, 1.1, math.nan])
def test_bad_albedo(albedo):
    with pytest.raises(FogsimInputError, match="albedo"):
        Fog(sigma_t_per_m=0.01, albedo=albedo)


@pytest.mark.parametrize("g", [-1.0, 1.0, 1.5, math.nan])
def test_bad_hg_g(g):
    with pytest.raises(FogsimInputError, match="hg_g"):
        Fog(sigma_t_per_m=0.01, hg_g=g)


def test_other_bad_fields():
    with pytest.raises(FogsimInputError, match="angstrom_exponent"):
        Fog(sigma_t_per_m=0.01, angstrom_exponent=math.nan)
    with pytest.raises(FogsimInputError, match="backscatter_k"):
        Fog(sigma_t_per_m=0.01, backscatter_k=0.0)
    with pytest.raises(FogsimInputError, match="reference_wavelength_nm"):
        Fog(sigma_t_per_m=0.01, reference_wavelength_nm=-550.0)


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, math.inf])
def test_from_beta_refuses(bad):
    with pytest.raises(FogsimInputError, match="beta"):
        Fog.from_beta(bad)


@pytest.mark.parametrize("bad", [0.0, -150.0, math.nan])
def test_from_mor_refuses(bad):
    with pytest.raises(FogsimInputError, match="mor_m"):
        Fog.from_mor(bad)


def test_from_mor_bad_contrast():
    with pytest.raises(FogsimInputError, match="contrast"):
        Fog.from_mor(150.0, contrast=1.5)


def test_angstrom_grey():
    fog = Fog.from_mor(150.0)
    assert fog.is_grey
    rgb = fog.sigma_t_rgb()
    assert rgb.shape == (3,) and rgb.dtype == np.float64
    assert np.all(rgb == fog.sigma_t_per_m)


@pytest.mark.parametrize("q", [0.3, 1.0, 1.3])
def test_angstrom_haze_is_blue(q):
    fog = Fog(sigma_t_per_m=0.01, angstrom_exponent=q)
    assert not fog.is_grey
    r, g, b = fog.sigma_t_rgb()
    assert b > g > r > 0
    # green sits at the reference wavelength (550 nm)
    assert RGB_WAVELENGTHS_NM[1] == 550.0
    assert g == pytest.approx(0.01, rel=1e-14)
    assert r == pytest.approx(0.01 * (615.0 / 550.0) ** -q, rel=1e-14)
    assert b == pytest.approx(0.01 * (465.0 / 550.0) ** -q, rel=1e-14)
    assert fog.sigma_t_at(550.0) == pytest.approx(0.01, rel=1e-15)
    assert isinstance(fog.sigma_t_at(500.0), float)
    assert fog.sigma_t_at(np.array([400.0, 800.0])).shape == (2,)


def test_str_mentions_mor():
    s = str(Fog.from_mor(150.0))
    assert "MOR=150 m" in s
