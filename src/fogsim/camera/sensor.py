r"""Image sensor in electrons: sensor-plane exposure (lux-seconds) -> raw Bayer mosaic (DN).

The middle stage of the camera capture pipeline (optics -> **sensor** -> ISP). The input is the
photometric exposure of every pixel of a raw mosaic, :math:`H` in lux-seconds, with the colour
already in the mosaic (the caller mosaics; each pixel is treated as monochrome). The output is the
raw mosaic in digital numbers (``uint16``, ``adc_bits`` significant bits) and normalised
(``float32``: 0 = black level, 1 = white level), which the ISP takes.

The noise model is the linear camera model of EMVA 1288 (Release 3.1, 'Sensitivity, Linearity,
and Noise') with the fixed-pattern and CMOS terms of Janesick, *Photon Transfer* (SPIE 2007), per
pixel (``docs/camera_sensor.md#noise-model``):

.. math::

    \mu_e &= H\,k\,(1 + \sigma_{PRNU} z_p) + (I_d + h\,I_{hot})\,2^{(T - T_{ref})/T_d}\,t_{exp}\\
    n_e &= \min(\mathrm{Poisson}(\mu_e),\ N_{FW})\\
    s_e &= n_e + \sigma_{DSNU} z_d + \sigma_{rowFPN} z_r + \sigma_{colFPN} z_c
           + \sigma_{read}\,\epsilon + \sigma_{row}\,\epsilon_r + \sigma_{col}\,\epsilon_c\\
    y &= \mathrm{clip}(\lfloor s_e / g + B + \tfrac12 \rfloor,\ 0,\ 2^{b} - 1)

with :math:`k` = ``electrons_per_lux_s``, :math:`g` the gain in e-/DN set by the ISO, :math:`B` the
black level. :math:`z_p, z_d, z_r, z_c` (standard normal) and the hot-pixel indicator :math:`h`
are the sensor's fixed pattern, drawn from ``fixed_pattern_seed`` (the same sensor gives the same
pattern in every frame, :func:`fixed_pattern`); :math:`\epsilon, \epsilon_r, \epsilon_c` and the
Poisson draw are temporal, drawn from the ``numpy.random.Generator`` passed to the call. Above a
mean of ``gaussian_above_e`` electrons (default 100) the Poisson draw is replaced by a
skewness-corrected Gaussian (Cornish-Fisher) of the same mean, variance and skewness
(``docs/camera_sensor.md#speed-and-the-gaussian-approximation``).

ISO (ISO 12232 saturation-based speed, :math:`S = 78 / H_{sat}`): at the base ISO
:math:`S_0 = 78\,k / N_{FW}` the full well fills the ADC range; at :math:`S \ge S_0` the analog
gain is :math:`S / S_0` and :math:`g = 78\,k / (S\,(2^b - 1 - B))` e-/DN, so the ADC clips at
:math:`H_{sat} = 78 / S` (``docs/camera_sensor.md#iso-gain-and-saturation``).

:func:`photon_transfer` recovers gain, read noise and full well from flat-field pairs (EMVA 1288
photon-transfer method); ``tests/camera/test_sensor.py`` closes that loop on simulated frames.
Presets (:data:`SENSOR_PRESETS`) carry a source for every value (``docs/camera_sensor.md#presets``).

>>> round(sensor_exposure_lux_s(4096.0, 1 / 128, 16.0), 4)   # EV 15 (sunny 16) at ISO 100
0.0884
>>> p = SensorParams(electrons_per_lux_s=10000.0, full_well_e=7800.0)
>>> round(p.base_iso, 6), round(p.saturation_exposure_lux_s, 6)
(100.0, 0.78)
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from fogsim._lazy_jit import LazyKernels
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar

__all__ = [
    "ISO_SATURATION_CONSTANT", "LOG_UNIFORM_FIELDS", "LUMINOUS_EFFICACY_LM_PER_W", "PHOTONS_PER_LUX_S_PER_UM2",
    "SENSOR_PRESETS", "FixedPattern", "PhotonTransferResult", "SensorParams", "SensorPreset",
    "SensorResult", "capture_raw", "electrons_per_lux_s_from_pixel", "fixed_pattern",
    "photon_transfer", "sample_sensor_params", "sensor_exposure_lux_s", "sensor_preset",
]

# -- photometric constants ---------------------------------------------------------------------

#: Luminous efficacy of 540 THz (555 nm) radiation, lm/W: exact by the SI definition of the candela.
LUMINOUS_EFFICACY_LM_PER_W = 683.0
_PLANCK_J_S = 6.62607015e-34  # exact (SI 2019)
_FREQ_555NM_HZ = 540e12       # the candela's defining frequency (lambda = 555.016 nm in vacuum)
#: Photons per um^2 per lux-second of 540 THz light: (1 / 683) W m^-2 / (h * 540 THz) * 1e-12.
PHOTONS_PER_LUX_S_PER_UM2 = 1.0 / LUMINOUS_EFFICACY_LM_PER_W / (_PLANCK_J_S * _FREQ_555NM_HZ) * 1e-12
#: ISO 12232 saturation-based speed: S = 78 / H_sat with H_sat in lux-seconds.
ISO_SATURATION_CONSTANT = 78.0


def _fail(name: str, what: str) -> FogsimInputError:
    return FogsimInputError(f"{name}: {what}")


def electrons_per_lux_s_from_pixel(pixel_pitch_um: float, quantum_efficiency: float,
                                   fill_factor: float = 1.0) -> float:
    r"""Photo-electrons per lux-second of one pixel, counting lux as 555 nm (540 THz) light.

    .. math::

        k = \eta\, F\, p^2\, \frac{1\ \mathrm{W\,m^{-2}} / 683}{h\,\nu_{540\,\mathrm{THz}}}
          = \eta\, F\, p^2 \times 4092\ \mathrm{\mu m^{-2}\,(lux\,s)^{-1}}

    Parameters
    ----------
    pixel_pitch_um : float
        Pixel pitch p, micrometres (square pixels).
    quantum_efficiency : float
        Effective quantum efficiency :math:`\eta` in (0, 1]: photo-electrons per incident photon of
        the channel, including colour filter, microlens and the spectral weighting of the light
        (for broadband light, lux counts fewer photons than 555 nm light; fold that into
        :math:`\eta`).
    fill_factor : float
        Fraction of the pixel area F that collects light, (0, 1].

    Returns
    -------
    float
        ``electrons_per_lux_s`` for :class:`SensorParams`.
    """
    p = real_scalar(pixel_pitch_um, "pixel_pitch_um", lo=0.0, lo_open=True)
    qe = real_scalar(quantum_efficiency, "quantum_efficiency", lo=0.0, hi=1.0, lo_open=True)
    ff = real_scalar(fill_factor, "fill_factor", lo=0.0, hi=1.0, lo_open=True)
    return qe * ff * p * p * PHOTONS_PER_LUX_S_PER_UM2


def sensor_exposure_lux_s(luminance_cd_m2: Any, exposure_s: float, f_number: float,
                          transmittance: float = 0.9) -> Any:
    r"""Sensor-plane photometric exposure :math:`H = \frac{\pi}{4}\,\frac{L\,t\,T}{N^2}` in lux-seconds.

    The on-axis image-plane illuminance of a lens focused at infinity, :math:`E = \pi L T / (4 N^2)`
    (Ray, *Applied Photographic Optics*, 3rd ed. 2002; ISO 12232 writes :math:`H = q L t / N^2`
    with :math:`q = \pi T v \cos^4\theta / 4` and takes q = 0.65; here vignetting v = 1 and
    :math:`\theta = 0`), times the exposure time (``docs/camera_sensor.md#exposure``).

    Parameters
    ----------
    luminance_cd_m2 : float or array_like
        Scene luminance L, cd/m^2 (>= 0, finite).
    exposure_s : float
        Exposure time t, s (> 0).
    f_number : float
        Lens f-number N (> 0).
    transmittance : float
        Lens transmittance T in (0, 1].

    Returns
    -------
    float or numpy.ndarray
        H in lux-seconds (float64), the shape of ``luminance_cd_m2``.

    Examples
    --------
    Sunny 16: EV 15 at ISO 100 (L = 2^(EV-3) = 4096 cd/m^2 for the meter constant K = 12.5),
    f/16 and 1/128 s (log2(16^2 * 128) = 15):

    >>> round(sensor_exposure_lux_s(4096.0, 1 / 128, 16.0, transmittance=0.9), 5)
    0.08836
    """
    t = real_scalar(exposure_s, "exposure_s", lo=0.0, lo_open=True, hi=MAX_EXPOSURE_S)
    n = real_scalar(f_number, "f_number", lo=0.0, lo_open=True)
    tr = real_scalar(transmittance, "transmittance", lo=0.0, hi=1.0, lo_open=True)
    scalar = isinstance(luminance_cd_m2, numbers.Real) and not isinstance(luminance_cd_m2, (bool, np.bool_))
    try:
        lum = np.asarray(luminance_cd_m2, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise _fail("luminance_cd_m2", f"expected real numbers ({exc})") from None
    if np.asarray(luminance_cd_m2).dtype.kind not in "fiu":
        raise _fail("luminance_cd_m2", f"expected real numbers, got dtype {np.asarray(luminance_cd_m2).dtype}")
    if lum.size and not np.isfinite(lum).all():
        raise _fail("luminance_cd_m2", "expected finite values (NaN or inf found)")
    if lum.size and lum.min() < 0:
        raise _fail("luminance_cd_m2", f"expected >= 0 cd/m^2, got min {lum.min():g}")
    h = (math.pi / 4.0) * lum * (t * tr / (n * n))
    return float(h) if scalar else h


# -- parameters --------------------------------------------------------------------------------

#: Limits of the exposure parameters, far beyond any camera (the longest astronomical exposures
#: are hours, the highest ISO settings a few million) and below float overflow in the kernels.
MAX_EXPOSURE_S = 1e6
MAX_ISO = 1e8
#: Most doublings of the dark current the temperature may give, (T - T_ref) / T_d (2^x overflows
#: float64 past 1024; a real sensor stays within a few tens).
MAX_DARK_DOUBLINGS = 1000.0


@dataclass(frozen=True)
class SensorParams:
    r"""A linear CMOS image sensor, in electrons (EMVA 1288 model; ``docs/camera_sensor.md``).

    Parameters
    ----------
    electrons_per_lux_s : float
        Photo-electrons per lux-second of sensor-plane exposure per pixel, k (> 0). From pixel
        pitch and quantum efficiency: :func:`electrons_per_lux_s_from_pixel`
        (:math:`\eta F p^2 \times 4092\ \mu m^{-2}`, lux counted as 555 nm light, 683 lm/W).
    full_well_e : float
        Full-well (saturation) capacity :math:`N_{FW}`, electrons (> 0).
    read_noise_e : float
        Temporal read (dark) noise :math:`\sigma_{read}`, electrons rms (>= 0), input-referred and
        the same at every ISO (a simplification: real sensors' input-referred noise falls with
        analog gain).
    dark_current_e_per_s : float
        Mean dark current :math:`I_d` at ``dark_current_reference_c``, e-/s per pixel (>= 0).
    dark_current_reference_c : float
        Temperature at which the dark currents are stated, degC.
    temperature_c : float
        Operating temperature T, degC.
    dark_current_doubling_k : float or None
        Temperature step :math:`T_d` that doubles the dark current, K (> 0); None: no temperature
        dependence.
    prnu_fraction : float
        Photo-response non-uniformity :math:`\sigma_{PRNU}`: std of the per-pixel gain, as a
        fraction of the mean (fixed pattern; [0, 0.5]).
    dsnu_e : float
        Dark-signal non-uniformity :math:`\sigma_{DSNU}`: std of a per-pixel offset, electrons
        (fixed pattern, independent of the exposure time).
    row_noise_e, column_noise_e : float
        Temporal row / column noise, electrons rms: one offset per row (column) and frame.
    row_fpn_e, column_fpn_e : float
        Fixed row / column offsets, electrons rms (fixed pattern).
    hot_pixel_fraction : float
        Fraction of pixels that are hot (fixed pattern; [0, 1]).
    hot_pixel_dark_current_e_per_s : float
        Extra dark current of a hot pixel at ``dark_current_reference_c``, e-/s (>= 0).
    adc_bits : int
        ADC resolution b, 8..16 bits; the white level is :math:`2^b - 1` DN.
    black_level_dn : int
        Black level (pedestal) B added before the ADC, DN, in [0, 2^b - 2].
    iso : float or None
        ISO 12232 saturation-based speed S (>= :attr:`base_iso`); None: the base ISO.
    exposure_s : float
        Exposure (integration) time, s (> 0): scales the dark signal. The optics stage folds it
        into the exposure H (:func:`sensor_exposure_lux_s`).
    fixed_pattern_seed : int
        Seed of the fixed pattern (PRNU, DSNU, hot pixels, row/column offsets), >= 0: the identity
        of one sensor unit.
    """

    electrons_per_lux_s: float = 9900.0
    full_well_e: float = 7900.0
    read_noise_e: float = 2.7
    dark_current_e_per_s: float = 25.0
    dark_current_reference_c: float = 25.0
    temperature_c: float = 25.0
    dark_current_doubling_k: float | None = 6.5
    prnu_fraction: float = 0.01
    dsnu_e: float = 0.0
    row_noise_e: float = 0.0
    column_noise_e: float = 0.0
    row_fpn_e: float = 0.0
    column_fpn_e: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_dark_current_e_per_s: float = 0.0
    adc_bits: int = 12
    black_level_dn: int = 64
    iso: float | None = None
    exposure_s: float = 1.0 / 60.0
    fixed_pattern_seed: int = 0

    def __post_init__(self) -> None:
        pos = {"lo": 0.0, "lo_open": True}
        nonneg = {"lo": 0.0}
        checks: dict[str, dict] = {
            "electrons_per_lux_s": pos, "full_well_e": pos, "read_noise_e": nonneg,
            "dark_current_e_per_s": nonneg, "dark_current_reference_c": {"lo": -273.15},
            "temperature_c": {"lo": -273.15}, "prnu_fraction": {"lo": 0.0, "hi": 0.5},
            "dsnu_e": nonneg, "row_noise_e": nonneg, "column_noise_e": nonneg, "row_fpn_e": nonneg,
            "column_fpn_e": nonneg, "hot_pixel_fraction": {"lo": 0.0, "hi": 1.0},
            "hot_pixel_dark_current_e_per_s": nonneg,
            "exposure_s": {"lo": 0.0, "lo_open": True, "hi": MAX_EXPOSURE_S},
        }
        for name, kw in checks.items():
            object.__setattr__(self, name, real_scalar(getattr(self, name), name, **kw))
        if self.dark_current_doubling_k is not None:
            object.__setattr__(self, "dark_current_doubling_k",
                               real_scalar(self.dark_current_doubling_k, "dark_current_doubling_k", **pos))
            doublings = (self.temperature_c - self.dark_current_reference_c) / self.dark_current_doubling_k
            if doublings > MAX_DARK_DOUBLINGS:  # 2^x overflows float64 past 1024
                raise _fail("temperature_c", f"{self.temperature_c:g} degC with dark_current_doubling_k="
                            f"{self.dark_current_doubling_k:g} K doubles the dark current {doublings:.3g} "
                            f"times from dark_current_reference_c={self.dark_current_reference_c:g} degC; "
                            f"expected (temperature_c - dark_current_reference_c) / "
                            f"dark_current_doubling_k <= {MAX_DARK_DOUBLINGS:g}")
        for rate in ("dark_current_e_per_s", "hot_pixel_dark_current_e_per_s"):
            charge = getattr(self, rate) * self.dark_current_factor * self.exposure_s
            if not math.isfinite(charge):
                raise _fail(rate, f"{getattr(self, rate):g} e-/s x the temperature factor "
                            f"{self.dark_current_factor:.3g} (temperature_c, dark_current_doubling_k) x "
                            f"exposure_s {self.exposure_s:g} s overflows float64; expected a finite dark "
                            "charge")
        bits = int_scalar(self.adc_bits, "adc_bits", lo=8, hi=16)
        object.__setattr__(self, "adc_bits", bits)
        object.__setattr__(self, "black_level_dn",
                           int_scalar(self.black_level_dn, "black_level_dn", lo=0, hi=2 ** bits - 2))
        object.__setattr__(self, "fixed_pattern_seed",
                           int_scalar(self.fixed_pattern_seed, "fixed_pattern_seed", lo=0))
        if self.iso is not None:
            iso = real_scalar(self.iso, "iso", lo=0.0, lo_open=True, hi=MAX_ISO)
            if iso < self.base_iso * (1.0 - 1e-9):
                raise _fail("iso", f"expected >= the base ISO {self.base_iso:.4g} (78 * "
                                   f"electrons_per_lux_s / full_well_e), got {iso:g}")
            object.__setattr__(self, "iso", iso)

    # -- derived quantities (docs/camera_sensor.md#iso-gain-and-saturation) --

    @property
    def base_iso(self) -> float:
        """Saturation-based ISO at unity analog gain, 78 k / N_FW: the full well fills the ADC."""
        return ISO_SATURATION_CONSTANT * self.electrons_per_lux_s / self.full_well_e

    @property
    def iso_effective(self) -> float:
        """The ISO in use: ``iso``, or the base ISO when ``iso`` is None."""
        return self.base_iso if self.iso is None else float(self.iso)

    @property
    def analog_gain(self) -> float:
        """Analog gain relative to the base ISO, S / S_0 (>= 1)."""
        return self.iso_effective / self.base_iso

    @property
    def white_level_dn(self) -> int:
        """ADC maximum, 2^adc_bits - 1 DN."""
        return 2 ** self.adc_bits - 1

    @property
    def gain_e_per_dn(self) -> float:
        """Electrons per DN, 78 k / (S (white - black)): halves when the ISO doubles."""
        return ISO_SATURATION_CONSTANT * self.electrons_per_lux_s / (
            self.iso_effective * (self.white_level_dn - self.black_level_dn))

    @property
    def conversion_gain_dn_per_e(self) -> float:
        """EMVA 1288 system gain K, DN per electron (1 / :attr:`gain_e_per_dn`)."""
        return 1.0 / self.gain_e_per_dn

    @property
    def saturation_exposure_lux_s(self) -> float:
        """Exposure that clips the output, 78 / S lux-seconds (ISO 12232)."""
        return ISO_SATURATION_CONSTANT / self.iso_effective

    @property
    def dark_current_factor(self) -> float:
        """Temperature factor of the dark currents, 2^((T - T_ref) / T_d)."""
        if self.dark_current_doubling_k is None:
            return 1.0
        return 2.0 ** ((self.temperature_c - self.dark_current_reference_c) / self.dark_current_doubling_k)

    @property
    def dark_signal_e(self) -> float:
        """Mean dark charge of a normal (not hot) pixel in one frame, electrons."""
        return self.dark_current_e_per_s * self.dark_current_factor * self.exposure_s

    @property
    def dark_noise_e(self) -> float:
        """Temporal dark noise of a normal pixel, electrons: read, row, column and dark shot noise."""
        return math.sqrt(self.read_noise_e ** 2 + self.row_noise_e ** 2 + self.column_noise_e ** 2
                         + self.dark_signal_e)

    @property
    def dynamic_range_db(self) -> float:
        """20 log10(saturation charge / temporal dark noise); the saturation charge is the full well
        at the base ISO and the ADC range (in electrons) above it."""
        sat = min(self.full_well_e, self.gain_e_per_dn * (self.white_level_dn - self.black_level_dn))
        return 20.0 * math.log10(sat / max(self.dark_noise_e, 1e-12))


def _parse_range(name: str, spec: Any, rng: np.random.Generator, *, integer: bool, log: bool) -> Any:
    if isinstance(spec, tuple):
        if len(spec) != 2:
            raise _fail(name, f"a range is a (low, high) tuple, got {spec!r}")
        lo, hi = spec
        if integer:
            lo_i, hi_i = int_scalar(lo, f"{name} (low)", lo=0), int_scalar(hi, f"{name} (high)", lo=0)
            if lo_i > hi_i:
                raise _fail(name, f"range low {lo_i} > high {hi_i}")
            return int(rng.integers(lo_i, hi_i + 1))
        lo_f = real_scalar(lo, f"{name} (low)")
        hi_f = real_scalar(hi, f"{name} (high)")
        if lo_f > hi_f:
            raise _fail(name, f"range low {lo_f:g} > high {hi_f:g}")
        if log and lo_f > 0:
            return float(math.exp(rng.uniform(math.log(lo_f), math.log(hi_f))))
        return float(rng.uniform(lo_f, hi_f))
    if isinstance(spec, list):
        if not spec:
            raise _fail(name, "an empty list of choices")
        return spec[int(rng.integers(len(spec)))]
    return spec


#: Fields that :func:`sample_sensor_params` samples log-uniformly from a (low, high) range.
LOG_UNIFORM_FIELDS = frozenset({"electrons_per_lux_s", "full_well_e", "dark_current_e_per_s",
                                "hot_pixel_dark_current_e_per_s", "hot_pixel_fraction", "iso",
                                "exposure_s"})
_INT_FIELDS = frozenset({"adc_bits", "black_level_dn", "fixed_pattern_seed"})


def sample_sensor_params(rng: np.random.Generator, base: SensorParams | None = None, *,
                         new_fixed_pattern: bool = False, **ranges: Any) -> SensorParams:
    """Draw a :class:`SensorParams` around ``base``: each keyword is one field's distribution.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    base : SensorParams, optional
        Values of the fields not named (default ``SensorParams()``).
    new_fixed_pattern : bool
        Draw a new ``fixed_pattern_seed`` (a different sensor unit). False keeps the base's seed,
        so the fixed pattern stays that of the same sensor.
    **ranges
        ``field=(low, high)``: uniform (log-uniform for :data:`LOG_UNIFORM_FIELDS` when low > 0; integers for
        ``adc_bits``, ``black_level_dn``, ``fixed_pattern_seed``); ``field=[a, b, ...]``: one of
        the choices; ``field=value``: that value. A sampled ``iso`` below the sampled sensor's base
        ISO is raised to the base ISO.

    Returns
    -------
    SensorParams

    Raises
    ------
    FogsimInputError
        Unknown field, malformed range, or a drawn value the parameters reject (the message names
        the field).
    """
    if not isinstance(rng, np.random.Generator):
        raise _fail("rng", f"expected a numpy.random.Generator, got {type(rng).__name__}")
    base = SensorParams() if base is None else base
    if not isinstance(base, SensorParams):
        raise _fail("base", f"expected SensorParams, got {type(base).__name__}")
    names = {f.name for f in fields(SensorParams)}
    values: dict[str, Any] = {}
    for name in sorted(ranges):  # sorted: the draws do not depend on keyword order
        if name not in names:
            raise _fail(name, f"not a SensorParams field (fields: {', '.join(sorted(names))})")
        values[name] = _parse_range(name, ranges[name], rng, integer=name in _INT_FIELDS,
                                    log=name in LOG_UNIFORM_FIELDS)
    if new_fixed_pattern:
        values["fixed_pattern_seed"] = int(rng.integers(0, 2 ** 63 - 1))
    iso = values.pop("iso", base.iso)
    params = replace(base, iso=None, **values)
    if iso is not None:
        iso_f = real_scalar(iso, "iso", lo=0.0, lo_open=True)
        params = replace(params, iso=max(iso_f, params.base_iso))
    return params


# -- fixed pattern -----------------------------------------------------------------------------

@dataclass(frozen=True)
class FixedPattern:
    """The fixed pattern of one sensor unit for one mosaic shape (unit-variance maps).

    Attributes
    ----------
    prnu_z, dsnu_z : numpy.ndarray
        Standard-normal (H, W) float32 maps; gain = 1 + prnu_fraction * prnu_z, offset =
        dsnu_e * dsnu_z.
    hot_u : numpy.ndarray
        Uniform [0, 1) (H, W) float32 map; a pixel is hot where hot_u < hot_pixel_fraction (raising
        the fraction keeps the hot pixels already there).
    row_z, column_z : numpy.ndarray
        Standard-normal (H,) and (W,) float32 offsets, scaled by row_fpn_e / column_fpn_e.
    """

    prnu_z: np.ndarray
    dsnu_z: np.ndarray
    hot_u: np.ndarray
    row_z: np.ndarray
    column_z: np.ndarray

    def prnu_gain(self, params: SensorParams) -> np.ndarray:
        """Per-pixel relative gain 1 + sigma_PRNU z (clipped at 0)."""
        return np.maximum(1.0 + np.float32(params.prnu_fraction) * self.prnu_z, 0.0)

    def hot_mask(self, params: SensorParams) -> np.ndarray:
        """Boolean map of the hot pixels."""
        return self.hot_u < params.hot_pixel_fraction

    def offset_e(self, params: SensorParams) -> np.ndarray:
        """Fixed offset per pixel, electrons: DSNU + row and column offsets."""
        return (np.float32(params.dsnu_e) * self.dsnu_z
                + np.float32(params.row_fpn_e) * self.row_z[:, None]
                + np.float32(params.column_fpn_e) * self.column_z[None, :])


@functools.lru_cache(maxsize=4)  # 4 x 24 MB at 2048 x 1024: the presets of a run stay cached
def _unit_pattern(seed: int, shape: tuple[int, int]) -> FixedPattern:
    g = np.random.default_rng(seed)
    h, w = shape
    prnu = g.standard_normal((h, w), dtype=np.float32)
    dsnu = g.standard_normal((h, w), dtype=np.float32)
    hot = g.random((h, w), dtype=np.float32)
    row = g.standard_normal(h, dtype=np.float32)
    col = g.standard_normal(w, dtype=np.float32)
    for a in (prnu, dsnu, hot, row, col):
        a.setflags(write=False)
    return FixedPattern(prnu, dsnu, hot, row, col)


def fixed_pattern(params: SensorParams, shape: tuple[int, int]) -> FixedPattern:
    """The fixed pattern of the sensor unit ``params.fixed_pattern_seed`` for a mosaic ``shape``.

    Drawn from ``numpy.random.default_rng(fixed_pattern_seed)`` alone (never from the capture's
    rng), so every frame of one sensor shows the same PRNU, DSNU, hot pixels and row/column offsets;
    the maps have unit scale and do not depend on the other parameters (the same unit keeps its
    pattern when, say, ``prnu_fraction`` changes). Cached for the last four (seed, shape) pairs
    (24 MB each at 2048 x 1024: a run that alternates a few cameras draws each pattern once).
    """
    if not isinstance(params, SensorParams):
        raise _fail("params", f"expected SensorParams, got {type(params).__name__}")
    if (not isinstance(shape, tuple) or len(shape) != 2
            or not all(isinstance(s, numbers.Integral) and s > 0 for s in shape)):
        raise _fail("shape", f"expected (H, W) positive integers, got {shape!r}")
    return _unit_pattern(int(params.fixed_pattern_seed), (int(shape[0]), int(shape[1])))


# -- capture -----------------------------------------------------------------------------------

kernels = LazyKernels(globals())

#: Below this mean the exact Poisson draw uses inversion (one uniform), above it PTRS (Hoermann 1993).
_POISSON_INVERSION_BELOW = 15.0


@kernels.register(inline="always")
def _poisson_inversion(lam, rng):  # pragma: no cover - compiled
    # sequential search of the CDF from 0: one uniform, about lam + 1 steps (exact for lam < 15)
    u = rng.random()
    p = math.exp(-lam)
    s = p
    k = 0.0
    while u > s and p > 0.0:
        k += 1.0
        p *= lam / k
        s += p
    return k


@kernels.register(inline="always")
def _poisson_ptrs(lam, rng):  # pragma: no cover - compiled
    # Hoermann (1993) transformed rejection with squeeze, as numpy's random_poisson_ptrs
    slam = math.sqrt(lam)
    b = 0.931 + 2.53 * slam
    a = -0.059 + 0.02483 * b
    vr = 0.9277 - 3.6224 / (b - 2.0)
    while True:
        uu = rng.random() - 0.5
        v = rng.random()
        us = 0.5 - abs(uu)
        k = float(math.floor((2.0 * a / us + b) * uu + lam + 0.43))
        if us >= 0.07 and v <= vr:
            return k
        if k < 0.0 or (us < 0.013 and v > us):
            continue
        invalpha = 1.1239 + 1.1328 / (b - 3.4)
        if (math.log(v) + math.log(invalpha) - math.log(a / (us * us) + b)
                <= -lam + k * math.log(lam) - math.lgamma(k + 1.0)):
            return k


@kernels.register(inline="always")
def _poisson(lam, rng):  # pragma: no cover - compiled
    if lam <= 0.0:
        return 0.0
    if lam < 15.0:
        return _poisson_inversion(lam, rng)
    return _poisson_ptrs(lam, rng)


@kernels.register(inline="always")
def _skewed_normal(z, var, k3_over_6var):  # pragma: no cover - compiled
    r"""Deviation of a variable of variance ``var`` and third cumulant ``k3`` from its mean, from
    one standard normal ``z`` (first-order Cornish-Fisher expansion, variance-normalised):

    .. math:: x = \sigma\,\frac{z + a (z^2 - 1)}{\sqrt{1 + 2a^2}},\qquad a = \frac{\gamma}{6}
              = \frac{\kappa_3}{6\sigma^3}

    so that :math:`E[x] = 0`, :math:`E[x^2] = \sigma^2` exactly and the skewness is
    :math:`(6a + 8a^3)/(1 + 2a^2)^{3/2} = \gamma + O(\gamma^3)`. ``1/sqrt(1 + 2a^2)`` is taken as
    ``1 - a^2`` (relative error < a^4 / 2 < 4e-8 at a <= 1/60, i.e. means >= 100 e-).
    Poisson(mu) (+ Gaussian read noise): :math:`\kappa_3 = \mu`.
    """
    sd = math.sqrt(var)
    a = k3_over_6var / sd
    return sd * (z + a * (z * z - 1.0)) * (1.0 - a * a)


@kernels.register()
def _capture_kernel(h_lux_s, prnu_z, dsnu_z, hot_u, row_off, col_off, k_e, prnu, dsnu, dark_e,
                    hot_frac, hot_e, fw, read_e, thr, inv_gain, black, white, rng,
                    dn, norm, electrons, want_e):  # pragma: no cover - compiled
    # returns the number of clipped sites: charge at the full well or DN at white (the record
    # of fogsim.camera.capture)
    hh, ww = h_lux_s.shape
    clipped = 0
    read2 = read_e * read_e
    # mu + 6 sqrt(mu) < fw  <=>  sqrt(mu) < sqrt(9 + fw) - 3
    mu_far = (math.sqrt(9.0 + fw) - 3.0) ** 2
    inv_span = 1.0 / (white - black)
    for i in range(hh):
        r_off = row_off[i]
        for j in range(ww):
            # explicit branches, not min()/max(): numba's builtins made this loop 1.7x slower
            g = 1.0 + prnu * prnu_z[i, j]
            if g < 0.0:  # noqa: PLR1730
                g = 0.0
            mu = h_lux_s[i, j] * k_e * g + dark_e
            q = 0.0  # the charge where it can reach the full well (far from it: not drawn)
            if hot_u[i, j] < hot_frac:
                mu += hot_e
            if mu >= thr:
                if mu < mu_far:
                    # far from the full well (mu + 6 sqrt(mu) < fw): one skew-corrected Gaussian
                    # for shot + read noise, cumulants mu, mu + read^2, mu (_skewed_normal)
                    s2 = mu + read2
                    e = mu + _skewed_normal(rng.standard_normal(), s2, mu / (6.0 * s2))
                else:
                    q = mu + _skewed_normal(rng.standard_normal(), mu, 1.0 / 6.0)
                    if q >= fw:
                        q = fw
                        clipped += 1
                    e = q + read_e * rng.standard_normal()
            else:
                q = _poisson(mu, rng)
                if q >= fw:
                    q = fw
                    clipped += 1
                e = q + read_e * rng.standard_normal()
            e += dsnu * dsnu_z[i, j] + r_off + col_off[j]
            d = math.floor(e * inv_gain + black + 0.5)
            if d < 0.0:
                d = 0.0
            elif d >= white:
                d = white
                if q < fw:  # not counted at the full well already
                    clipped += 1
            dn[i, j] = np.uint16(d)
            norm[i, j] = np.float32((d - black) * inv_span)
            if want_e:
                electrons[i, j] = np.float32(e)
    return clipped


@kernels.register(fastmath=True)
def _signal_sum(h_lux_s, prnu_z, k_e, prnu, fw):  # pragma: no cover - compiled
    """Sum over the sites of the expected photo-electrons min(k H max(1 + prnu z, 0), fw)
    (fastmath: the sum vectorises; float64 partial sums)."""
    hh, ww = h_lux_s.shape
    total = 0.0
    for i in range(hh):
        for j in range(ww):
            g = 1.0 + prnu * prnu_z[i, j]
            photo = h_lux_s[i, j] * k_e * max(g, 0.0)
            total += min(photo, fw)
    return total


@dataclass(frozen=True)
class SensorResult:
    r"""One captured raw mosaic.

    Attributes
    ----------
    dn : numpy.ndarray
        (H, W) uint16 digital numbers in [0, 2^adc_bits - 1], black level included.
    raw_normalised : numpy.ndarray
        (H, W) float32 (dn - black) / (white - black): 0 = black level, 1 = white level; values
        below 0 (noise around the black level) are kept for the ISP.
    electrons : numpy.ndarray or None
        (H, W) float32 signal at the ADC input referred to electrons (charge after full-well
        clipping plus offsets and read noise), when asked for.
    params : SensorParams
        The parameters of the capture.
    clipped_fraction : float
        Share of the sites that clipped: their charge reached the full well (read noise may
        then put the DN below white, as at the base ISO) or their DN the white level.
    signal_electrons_mean : float
        Mean over the sites of the expected photo-electron charge, capped at the full well:
        :math:`\min(k H (1 + \sigma_{PRNU} z_p),\ N_{FW})` (dark charge and noise excluded).
    """

    dn: np.ndarray
    raw_normalised: np.ndarray
    electrons: np.ndarray | None
    params: SensorParams = field(repr=False)
    clipped_fraction: float = 0.0
    signal_electrons_mean: float = 0.0


def _exposure_array(exposure_lux_s: Any) -> np.ndarray:
    name = "exposure_lux_s"
    if isinstance(exposure_lux_s, np.ndarray):
        arr = exposure_lux_s
    else:
        try:
            arr = np.asarray(exposure_lux_s)
        except (TypeError, ValueError) as exc:
            raise _fail(name, f"expected an (H, W) float array ({exc})") from None
    if arr.dtype.kind not in "fiu" or arr.dtype == np.float16:
        raise _fail(name, f"expected an (H, W) array of real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise _fail(name, f"expected an (H, W) mosaic (one value per pixel), got shape {arr.shape}")
    if arr.size == 0:
        raise _fail(name, f"expected a non-empty mosaic, got shape {arr.shape}")
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    arr = np.ascontiguousarray(arr)
    lo, hi = float(arr.min()), float(arr.max())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _fail(name, "expected finite lux-seconds (NaN or inf found)")
    if lo < 0:
        raise _fail(name, f"expected >= 0 lux-seconds, got min {lo:g}")
    return arr


def capture_raw(exposure_lux_s: Any, params: SensorParams, rng: np.random.Generator, *,
                return_electrons: bool = False, gaussian_above_e: float = 100.0) -> SensorResult:
    r"""Capture one raw mosaic: exposure (lux-s) -> electrons -> DN (``docs/camera_sensor.md``).

    Parameters
    ----------
    exposure_lux_s : array_like
        (H, W) sensor-plane exposure of each pixel of the mosaic, lux-seconds (>= 0, finite), e.g.
        :func:`sensor_exposure_lux_s` of the mosaicked luminance.
    params : SensorParams
        The sensor; its ``fixed_pattern_seed`` fixes PRNU, DSNU, hot pixels and row/column offsets.
    rng : numpy.random.Generator
        Source of the temporal noise (photon and dark shot noise, read, row and column noise).
    return_electrons : bool
        Also return the signal in electrons at the ADC input.
    gaussian_above_e : float
        Mean charge (electrons) from which the Poisson draw is replaced by a Gaussian of the same
        mean and variance with the Poisson skewness (first-order Cornish-Fisher; > 0; ``inf``:
        exact Poisson everywhere). Below it the draw is exact (inversion under 15 e-, Hoermann's
        PTRS above).

    Returns
    -------
    SensorResult
        ``dn`` (uint16), ``raw_normalised`` (float32), ``electrons`` (float32 or None).

    Raises
    ------
    FogsimInputError
        Wrong shape or dtype, negative or non-finite exposure, bad ``params`` / ``rng``.
    """
    h = _exposure_array(exposure_lux_s)
    if not isinstance(params, SensorParams):
        raise _fail("params", f"expected SensorParams, got {type(params).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise _fail("rng", f"expected a numpy.random.Generator, got {type(rng).__name__}")
    thr = real_scalar(gaussian_above_e, "gaussian_above_e", lo=0.0, lo_open=True, allow_inf=True)
    pat = fixed_pattern(params, h.shape)
    # temporal row / column noise of this frame, then the fixed row / column offsets
    row_t = rng.standard_normal(h.shape[0]) * params.row_noise_e
    col_t = rng.standard_normal(h.shape[1]) * params.column_noise_e
    row_off = row_t + params.row_fpn_e * pat.row_z.astype(np.float64)
    col_off = col_t + params.column_fpn_e * pat.column_z.astype(np.float64)
    dn = np.empty(h.shape, np.uint16)
    norm = np.empty(h.shape, np.float32)
    electrons = np.empty(h.shape if return_electrons else (1, 1), np.float32)
    kernels.compile()
    factor = params.dark_current_factor
    clipped = _capture_kernel(h, pat.prnu_z, pat.dsnu_z, pat.hot_u, row_off, col_off,
                              float(params.electrons_per_lux_s), float(params.prnu_fraction),
                              float(params.dsnu_e), float(params.dark_signal_e),
                              float(params.hot_pixel_fraction),
                              float(params.hot_pixel_dark_current_e_per_s * factor * params.exposure_s),
                              float(params.full_well_e), float(params.read_noise_e), float(thr),
                              float(1.0 / params.gain_e_per_dn), float(params.black_level_dn),
                              float(params.white_level_dn), rng, dn, norm, electrons, bool(return_electrons))
    return SensorResult(dn, norm, electrons if return_electrons else None, params,
                        clipped_fraction=float(clipped) / h.size,
                        signal_electrons_mean=float(_signal_sum(
                            h, pat.prnu_z, float(params.electrons_per_lux_s),
                            float(params.prnu_fraction), float(params.full_well_e))) / h.size)


# -- photon transfer ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PhotonTransferResult:
    r"""What :func:`photon_transfer` measured (EMVA 1288 photon-transfer method; ``docs/camera_sensor.md``).

    Attributes
    ----------
    conversion_gain_dn_per_e : float
        System gain K, DN/e-: slope of :math:`\sigma_y^2 - \sigma_{y.dark}^2` against
        :math:`\mu_y - \mu_{y.dark}` through the origin, fitted up to 70 % of saturation.
    gain_e_per_dn : float
        1 / K.
    read_noise_e : float
        Temporal dark noise :math:`\sigma_d = \sqrt{\sigma_{y.dark}^2 - 1/12}\,/K`, electrons
        (read noise combined with dark shot, row and column noise).
    read_noise_dn : float
        :math:`\sigma_{y.dark}`, DN.
    full_well_e : float
        Saturation capacity :math:`\mu_{e.sat}`, electrons: with exposures, responsivity / K times
        the exposure at the variance maximum (EMVA's :math:`\eta\,\mu_{p.sat}`); without, the
        dark-subtracted mean at the variance maximum over K.
    full_well_from_mean_e : float
        The dark-subtracted mean at the variance maximum over K.
    saturation_index : int
        Level of the variance maximum (the saturation point).
    saturation_reached : bool
        False when the variance maximum is the brightest level (the series did not saturate).
    responsivity_e_per_lux_s : float or None
        Photo-electrons per lux-second, when exposures are given.
    dark_mean_dn : float
        :math:`\mu_{y.dark}`, DN.
    mean_dn, variance_dn2 : numpy.ndarray
        :math:`\mu_y` and the temporal variance :math:`\sigma_y^2` of each level.
    fit_mask : numpy.ndarray
        Levels used in the gain fit.
    dynamic_range_db, snr_max_db : float
        20 log10(full_well / read_noise) and 20 log10(sqrt(full_well)).
    """

    conversion_gain_dn_per_e: float
    gain_e_per_dn: float
    read_noise_e: float
    read_noise_dn: float
    full_well_e: float
    full_well_from_mean_e: float
    saturation_index: int
    saturation_reached: bool
    responsivity_e_per_lux_s: float | None
    dark_mean_dn: float
    mean_dn: np.ndarray
    variance_dn2: np.ndarray
    fit_mask: np.ndarray
    dynamic_range_db: float
    snr_max_db: float


def _pairs(name: str, data: Any) -> np.ndarray:
    try:
        arr = np.asarray(data)
    except (TypeError, ValueError) as exc:
        raise _fail(name, f"expected image pairs ({exc})") from None
    if arr.dtype.kind not in "fiu":
        raise _fail(name, f"expected real-valued images, got dtype {arr.dtype}")
    return arr


def _mean_var(pair: np.ndarray) -> tuple[float, float]:
    a = pair[0].astype(np.float64)
    b = pair[1].astype(np.float64)
    mean = 0.5 * (a.mean() + b.mean())
    var = 0.5 * float(np.var(a - b))  # EMVA 1288: sigma_y^2 from the difference of the pair
    return float(mean), var


def photon_transfer(flat_fields_dn: Any, dark_dn: Any, *, exposures_lux_s: Any = None,
                    fit_max_fraction: float = 0.7,
                    quantisation_var_dn2: float = 1.0 / 12.0) -> PhotonTransferResult:
    r"""EMVA 1288 / Janesick photon-transfer analysis of flat-field pairs.

    For each level, the mean :math:`\mu_y` of a pair and the temporal variance from the pair's
    difference, :math:`\sigma_y^2 = \tfrac12 \mathrm{var}(y_A - y_B)` (fixed pattern cancels).
    The saturation point is the level of maximum variance; K is the slope through the origin of
    :math:`\sigma_y^2 - \sigma_{y.dark}^2` against :math:`\mu_y - \mu_{y.dark}` over the levels up
    to ``fit_max_fraction`` of the saturation signal (EMVA 1288 Release 3.1, 'Evaluation of the
    Measurements according to the Photon Transfer Method'; the EMVA1288 reference implementation,
    ``Results1288.K``).

    Parameters
    ----------
    flat_fields_dn : array_like
        (n, 2, H, W): a pair of flat fields at each of n >= 3 levels (any order).
    dark_dn : array_like
        (2, H, W) pair of dark frames, or (n, 2, H, W) one pair per level (exposure-time series).
    exposures_lux_s : array_like, optional
        (n,) exposure of each level; gives the responsivity and EMVA's saturation capacity
        (responsivity / K times the exposure at saturation).
    fit_max_fraction : float
        Upper end of the gain fit as a fraction of the saturation signal, (0, 1].
    quantisation_var_dn2 : float
        Quantisation noise subtracted from the dark variance, DN^2 (1/12 for a 1-DN step).

    Returns
    -------
    PhotonTransferResult
    """
    flats = _pairs("flat_fields_dn", flat_fields_dn)
    darks = _pairs("dark_dn", dark_dn)
    if flats.ndim != 4 or flats.shape[1] != 2:
        raise _fail("flat_fields_dn", f"expected shape (n, 2, H, W), got {flats.shape}")
    n = flats.shape[0]
    if n < 3:
        raise _fail("flat_fields_dn", f"expected at least 3 levels, got {n}")
    if darks.ndim == 3:
        if darks.shape[0] != 2:
            raise _fail("dark_dn", f"expected shape (2, H, W) or (n, 2, H, W), got {darks.shape}")
        darks = darks[None]
    if darks.ndim != 4 or darks.shape[1] != 2 or darks.shape[0] not in (1, n):
        raise _fail("dark_dn", f"expected shape (2, H, W) or ({n}, 2, H, W), got {darks.shape}")
    if darks.shape[2:] != flats.shape[2:]:
        raise _fail("dark_dn", f"frame shape {darks.shape[2:]} differs from the flat fields' {flats.shape[2:]}")
    if flats.shape[2] * flats.shape[3] < 2:
        raise _fail("flat_fields_dn", "expected frames of at least 2 pixels")
    for name, arr in (("flat_fields_dn", flats), ("dark_dn", darks)):
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise _fail(name, "expected finite values (NaN or inf found)")
    frac = real_scalar(fit_max_fraction, "fit_max_fraction", lo=0.0, hi=1.0, lo_open=True)
    s2q = real_scalar(quantisation_var_dn2, "quantisation_var_dn2", lo=0.0)
    expo = None
    if exposures_lux_s is not None:
        expo = np.asarray(exposures_lux_s, dtype=np.float64) if np.asarray(exposures_lux_s).dtype.kind in "fiu" else None
        if expo is None or expo.shape != (n,) or not np.isfinite(expo).all() or (expo < 0).any():
            raise _fail("exposures_lux_s", f"expected {n} finite exposures >= 0")

    mean = np.empty(n)
    var = np.empty(n)
    for i in range(n):
        mean[i], var[i] = _mean_var(flats[i])
    dmean = np.empty(darks.shape[0])
    dvar = np.empty(darks.shape[0])
    for i in range(darks.shape[0]):
        dmean[i], dvar[i] = _mean_var(darks[i])
    dmean_l = np.broadcast_to(dmean, (n,)) if dmean.size == 1 else dmean
    dvar_l = np.broadcast_to(dvar, (n,)) if dvar.size == 1 else dvar

    order = np.argsort(mean if expo is None else expo, kind="stable")
    x = (mean - dmean_l)[order]
    y = (var - dvar_l)[order]
    sat_sorted = int(np.argmax(var[order]))
    sat = int(order[sat_sorted])
    fit_sorted = (np.arange(n) <= sat_sorted) & (x <= frac * x[sat_sorted]) & (x > 0)
    if fit_sorted.sum() < 2:
        raise _fail("flat_fields_dn", f"fewer than 2 levels between the dark level and "
                                      f"{frac:.0%} of saturation: add darker levels")
    K = float(np.sum(x[fit_sorted] * y[fit_sorted]) / np.sum(x[fit_sorted] ** 2))
    if not (K > 0 and math.isfinite(K)):
        raise _fail("flat_fields_dn", f"the variance does not grow with the signal (K = {K:g})")
    fit_mask = np.zeros(n, bool)
    fit_mask[order[fit_sorted]] = True

    s2_dark = float(dvar.mean())
    sigma_y_dark = math.sqrt(max(s2_dark, 0.0))
    read_e = math.sqrt(max(s2_dark - s2q, 0.0)) / K
    fw_mean = float(x[sat_sorted]) / K
    resp = None
    fw = fw_mean
    if expo is not None:
        e_sorted = expo[order]
        ok = fit_sorted & (e_sorted > 0)
        if ok.sum() >= 1:
            resp_dn = float(np.sum(e_sorted[ok] * x[ok]) / np.sum(e_sorted[ok] ** 2))
            resp = resp_dn / K
            fw = resp * float(e_sorted[sat_sorted])
    return PhotonTransferResult(
        conversion_gain_dn_per_e=K, gain_e_per_dn=1.0 / K, read_noise_e=read_e,
        read_noise_dn=sigma_y_dark, full_well_e=fw, full_well_from_mean_e=fw_mean,
        saturation_index=sat, saturation_reached=sat_sorted < n - 1,
        responsivity_e_per_lux_s=resp, dark_mean_dn=float(dmean.mean()), mean_dn=mean,
        variance_dn2=var, fit_mask=fit_mask,
        dynamic_range_db=20.0 * math.log10(fw / read_e) if read_e > 0 else math.inf,
        snr_max_db=10.0 * math.log10(fw) if fw > 0 else -math.inf)


# -- presets -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorPreset:
    """A sensor preset with a source for every value (``docs/camera_sensor.md#presets``).

    Attributes
    ----------
    name, model, dataset : str
        Preset key, sensor (and mode), dataset or device it is known from.
    params : SensorParams
        The parameters.
    pixel_pitch_um : float
        Pixel pitch, micrometres.
    quantum_efficiency : float
        Effective QE used for ``electrons_per_lux_s`` where it is computed from the pitch.
    resolution : tuple of int
        (width, height) of the recorded images, pixels.
    frame_rate_hz : float
        Frame rate of the recording (0: unstated).
    sources : dict
        Field name -> source text (``params.<field>`` for the parameters).
    unknown : tuple of str
        Fields whose value is an assumption, an estimate or unverified (the source text says so).
    """

    name: str
    model: str
    dataset: str
    params: SensorParams
    pixel_pitch_um: float
    quantum_efficiency: float
    resolution: tuple[int, int]
    frame_rate_hz: float
    sources: dict[str, str] = field(default_factory=dict, compare=False)
    unknown: tuple[str, ...] = ()


_NOT_READ = "not in any document read; "
_ASSUMED_QE = ("assumption: effective QE 0.5 (channel average incl. colour filter and microlens; no "
               "QE curve read for this sensor)")
_ZERO_ASSUMED = _NOT_READ + "0 assumed (sample it with sample_sensor_params)"
_DOUBLING = ("assumption 6.5 K: 'the dark current can double for every 5 oC ... 8 oC temperature "
             "increase' (A. Theuwissen, Harvest Imaging blog, Sept. 2009, on the PTC and temperature)")
_AR0331_DS = ("ON Semiconductor AR0331 datasheet, AR0331/D Rev. 14 (March 2017): '1/3-inch CMOS "
              "digital image sensor with an active-pixel array of 2048 (H) x 1536 (V)', 2.2 um pixel")
_AR0330_DS = ("ON Semiconductor AR0330 datasheet Rev. T/U (2015), Table 1 Key Parameters: 2.2 um "
              "A-Pix pixel, responsivity 2.0 V/lux-sec, SNR_MAX 39 dB, dynamic range 69.5 dB")
_CS_README = ("cityscapesScripts README (mcordts/cityscapesScripts): 'leftImg16bit the left images in "
              "16-bit HDR format'")
_CS_PAPER = ("Cordts et al., 'The Cityscapes Dataset for Semantic Urban Scene Understanding', CVPR "
             "2016 (OnSemi AR0331, 1/3 in, 2 MP, 17 Hz as quoted in the task; the paper text itself "
             "was not read here: unverified)")
_ISET_IMX363 = ("ISETCam sensor/models/sensorIMX363.m (ISET/isetcam; 'the IMX363 model parameters "
                "used by Zheng Lyu in the calibration paper', Lyu et al. 2021, 'Validation of image "
                "systems simulation technology using a Cornell Box', Google Pixel 4a)")
_ISET_IMX490 = ("ISETCam sensor/models/sensorCreateIMX490.m (ISET/isetcam), which cites LUCID's "
                "EMVA 1288 data for its Triton IMX490 camera (LUCID's page itself not read)")


def _pitch_k(pitch_um: float, qe: float, fill: float = 1.0) -> float:
    return round(electrons_per_lux_s_from_pixel(pitch_um, qe, fill), 1)


def _cityscapes_ar0331() -> SensorPreset:
    fw = round(10 ** (39.0 / 10.0), 0)  # N_FW = SNR_max^2, SNR_max = 39 dB
    read = round(fw / 10 ** (69.5 / 20.0), 2)
    params = SensorParams(
        electrons_per_lux_s=_pitch_k(2.2, 0.5), full_well_e=fw, read_noise_e=read,
        dark_current_e_per_s=25.0, dark_current_reference_c=25.0, temperature_c=25.0,
        dark_current_doubling_k=6.5, prnu_fraction=0.01, dsnu_e=0.0, row_noise_e=0.0,
        column_noise_e=0.0, row_fpn_e=0.0, column_fpn_e=0.0, hot_pixel_fraction=0.0,
        hot_pixel_dark_current_e_per_s=0.0, adc_bits=12, black_level_dn=168, iso=None,
        exposure_s=1.0 / 60.0, fixed_pattern_seed=331)
    src = {
        "model": f"{_CS_PAPER}; {_AR0331_DS}",
        "dataset": _CS_PAPER,
        "pixel_pitch_um": _AR0331_DS,
        "quantum_efficiency": _ASSUMED_QE,
        "resolution": f"2048 x 1024 Cityscapes images ({_CS_PAPER}); the AR0331 array is 2048 x 1536",
        "frame_rate_hz": f"17 Hz ({_CS_PAPER})",
        "params.electrons_per_lux_s": "pixel pitch 2.2 um and the assumed QE 0.5: "
                                      "electrons_per_lux_s_from_pixel(2.2, 0.5)",
        "params.full_well_e": (f"derived from the AR0330 (the AR0331's 2.2 um A-Pix sibling; "
                               f"unverified for the AR0331): SNR_MAX 39 dB = sqrt(N_FW) -> "
                               f"N_FW = 10^3.9 = {fw:.0f} e- ({_AR0330_DS})"),
        "params.read_noise_e": (f"derived from the AR0330 (unverified for the AR0331): dynamic "
                                f"range 69.5 dB = N_FW / sigma_read -> {read} e- ({_AR0330_DS})"),
        "params.dark_current_e_per_s": _NOT_READ + "25 e-/s at 25 degC assumed (order of the "
                                                   "IMX490's 25.6 e-/s in ISETCam)",
        "params.dark_current_reference_c": _NOT_READ + "assumed",
        "params.temperature_c": "assumption: 25 degC (the AR0331 is rated -30 to +85 degC, datasheet)",
        "params.dark_current_doubling_k": _DOUBLING,
        "params.prnu_fraction": _NOT_READ + "1 % assumed",
        "params.dsnu_e": _ZERO_ASSUMED, "params.row_noise_e": _ZERO_ASSUMED,
        "params.column_noise_e": _ZERO_ASSUMED, "params.row_fpn_e": _ZERO_ASSUMED,
        "params.column_fpn_e": _ZERO_ASSUMED, "params.hot_pixel_fraction": _ZERO_ASSUMED,
        "params.hot_pixel_dark_current_e_per_s": _ZERO_ASSUMED,
        "params.adc_bits": (f"12-bit linear mode ({_AR0331_DS}: 'In linear mode, it outputs 12-bit "
                            f"or 10-bit A-Law compressed raw data'); the 16-bit HDR output that "
                            f"Cityscapes stores ({_CS_README}; the datasheet: 'In HiSPi mode, 12- or "
                            f"14-bit compressed, or 16-bit linearized data') merges two exposures, "
                            f"which this linear model does not"),
        "params.black_level_dn": f"data pedestal 168 (12-bit), the default with ALTM disabled ({_AR0331_DS})",
        "params.iso": "None: the base ISO (analog gain 1x; the AR0331 offers 1x to 8x, datasheet Table 8)",
        "params.exposure_s": "assumption: 1/60 s (the exposures of the Cityscapes recordings are unstated)",
        "params.fixed_pattern_seed": "arbitrary (one sensor unit)",
    }
    unknown = ("quantum_efficiency", "frame_rate_hz", "model", "dataset", "resolution",
               "params.electrons_per_lux_s", "params.full_well_e", "params.read_noise_e",
               "params.dark_current_e_per_s", "params.dark_current_reference_c",
               "params.temperature_c", "params.dark_current_doubling_k", "params.prnu_fraction",
               "params.dsnu_e", "params.row_noise_e", "params.column_noise_e", "params.row_fpn_e",
               "params.column_fpn_e", "params.hot_pixel_fraction",
               "params.hot_pixel_dark_current_e_per_s", "params.exposure_s")
    return SensorPreset("cityscapes-ar0331", "ON Semiconductor AR0331 (linear mode)", "Cityscapes",
                        params, 2.2, 0.5, (2048, 1024), 17.0, src, unknown)


def _automotive_imx490() -> SensorPreset:
    params = SensorParams(
        electrons_per_lux_s=_pitch_k(3.0, 0.5, 0.9), full_well_e=22000.0, read_noise_e=3.05,
        dark_current_e_per_s=25.6, dark_current_reference_c=25.0, temperature_c=25.0,
        dark_current_doubling_k=6.5, prnu_fraction=0.01, dsnu_e=0.0, row_noise_e=0.0,
        column_noise_e=0.0, row_fpn_e=0.0, column_fpn_e=0.0, hot_pixel_fraction=0.0,
        hot_pixel_dark_current_e_per_s=0.0, adc_bits=12, black_level_dn=240, iso=None,
        exposure_s=1.0 / 60.0, fixed_pattern_seed=490)
    src = {
        "model": (f"Sony IMX490, large sub-pixel read at low conversion gain, one of its four 12-bit "
                  f"channels ({_ISET_IMX490}: 'each sub-pixel is readout with high and low conversion "
                  f"gains giving four 12-bit channels for each pixel'); the 24-bit HDR combination is "
                  f"not modelled"),
        "dataset": "- (automotive HDR CMOS, typical of the IMX390/IMX490 class)",
        "pixel_pitch_um": f"3.0 um ({_ISET_IMX490}: 'an OI with 3 um sampling resolution ... to match the sensor')",
        "quantum_efficiency": _ASSUMED_QE,
        "resolution": _NOT_READ + "5.4 MP class (2880 x 1860) quoted from memory, unverified",
        "frame_rate_hz": "0: unstated",
        "params.electrons_per_lux_s": ("pitch 3.0 um, the assumed QE 0.5 and the large sub-pixel's "
                                       "share of the area 0.9 (ISETCam's fill factor 0.9 for "
                                       "'imx490-large'): electrons_per_lux_s_from_pixel(3.0, 0.5, 0.9)"),
        "params.full_well_e": f"22000 e- ({_ISET_IMX490}: 'voltage swing', 22000*49e-6 'well capacity * conversion gain')",
        "params.read_noise_e": f"3.05 e- at low conversion gain (0.83 e- at high) ({_ISET_IMX490})",
        "params.dark_current_e_per_s": f"25.6 e-/s ({_ISET_IMX490}; temperature unstated)",
        "params.dark_current_reference_c": _NOT_READ + "25 degC assumed",
        "params.temperature_c": "assumption: 25 degC",
        "params.dark_current_doubling_k": _DOUBLING,
        "params.prnu_fraction": _NOT_READ + "1 % assumed",
        "params.dsnu_e": _ZERO_ASSUMED, "params.row_noise_e": _ZERO_ASSUMED,
        "params.column_noise_e": _ZERO_ASSUMED, "params.row_fpn_e": _ZERO_ASSUMED,
        "params.column_fpn_e": _ZERO_ASSUMED, "params.hot_pixel_fraction": _ZERO_ASSUMED,
        "params.hot_pixel_dark_current_e_per_s": _ZERO_ASSUMED,
        "params.adc_bits": f"12 bits per channel ({_ISET_IMX490}: 'four 12-bit channels')",
        "params.black_level_dn": ("assumption: 240 DN, the 12-bit black level of Sony's IMX290 (Linux "
                                  "drivers/media/i2c/imx290.c, imx290_12bit_settings: '{ IMX290_BLKLEVEL, "
                                  "240 }'); no IMX490 document read gives its pedestal. ISETCam's "
                                  "'imx490-large' has digital black level 0, which clips the negative "
                                  "half of the read noise at the ADC (dark mean 0.24 DN instead of "
                                  "0.08, 77 % of dark pixels at 0 DN); a real sensor outputs a pedestal"),
        "params.iso": "None: the base ISO",
        "params.exposure_s": "assumption: 1/60 s (ISETCam's default exposure)",
        "params.fixed_pattern_seed": "arbitrary (one sensor unit)",
    }
    unknown = ("quantum_efficiency", "resolution", "frame_rate_hz", "params.electrons_per_lux_s",
               "params.dark_current_reference_c", "params.temperature_c",
               "params.dark_current_doubling_k", "params.prnu_fraction", "params.dsnu_e",
               "params.row_noise_e", "params.column_noise_e", "params.row_fpn_e",
               "params.column_fpn_e", "params.hot_pixel_fraction",
               "params.hot_pixel_dark_current_e_per_s", "params.black_level_dn", "params.exposure_s")
    return SensorPreset("automotive-imx490", "Sony IMX490 (large sub-pixel, low conversion gain)",
                        "-", params, 3.0, 0.5, (2880, 1860), 0.0, src, unknown)


def _phone_imx363() -> SensorPreset:
    fw, iso_unity = 6000.0, 55.0
    k = round(iso_unity * fw / ISO_SATURATION_CONSTANT, 1)
    params = SensorParams(
        electrons_per_lux_s=k, full_well_e=fw, read_noise_e=5.0, dark_current_e_per_s=0.0,
        dark_current_reference_c=25.0, temperature_c=25.0, dark_current_doubling_k=6.5,
        prnu_fraction=0.007, dsnu_e=0.0, row_noise_e=0.0, column_noise_e=0.0, row_fpn_e=0.0,
        column_fpn_e=0.0, hot_pixel_fraction=0.0, hot_pixel_dark_current_e_per_s=0.0,
        adc_bits=10, black_level_dn=64, iso=None, exposure_s=1.0 / 60.0, fixed_pattern_seed=363)
    src = {
        "model": f"Sony IMX363 ({_ISET_IMX363})",
        "dataset": "Google Pixel 4a main camera (Lyu et al. 2021, via ISETCam)",
        "pixel_pitch_um": f"1.4 um ({_ISET_IMX363}: 'pixelsize', 1.4e-6)",
        "quantum_efficiency": (f"not used for k (derived from the ISO, below); 0.5 assumed, which "
                               f"gives {_pitch_k(1.4, 0.5):.0f} e-/lux-s from the pitch, "
                               f"{abs(_pitch_k(1.4, 0.5) / k - 1):.0%} from the ISO-derived value"),
        "resolution": f"4032 x 3024 ({_ISET_IMX363}: 'rowcol', [3024 4032])",
        "frame_rate_hz": "0: unstated",
        "params.electrons_per_lux_s": (f"derived: base ISO = 78 k / N_FW with ISETCam's "
                                       f"'isounitygain' 55 ('ISO speed equivalent to analog gain "
                                       f"of 1x, for Pixel 4: ISO55'), read as a saturation-based "
                                       f"ISO (assumption) -> k = 55 * 6000 / 78 = {k} e-/lux-s"),
        "params.full_well_e": f"6000 e- ({_ISET_IMX363}: 'wellcapacity')",
        "params.read_noise_e": f"5 e- ({_ISET_IMX363}: 'readnoise')",
        "params.dark_current_e_per_s": f"0 ({_ISET_IMX363}: 'darkvoltage', 0)",
        "params.dark_current_reference_c": "irrelevant (zero dark current)",
        "params.temperature_c": "irrelevant (zero dark current)",
        "params.dark_current_doubling_k": _DOUBLING,
        "params.prnu_fraction": f"0.7 % ({_ISET_IMX363}: 'prnu', 0.7, in percent)",
        "params.dsnu_e": f"0 ({_ISET_IMX363}: 'dsnu', 0)",
        "params.row_noise_e": _ZERO_ASSUMED, "params.column_noise_e": _ZERO_ASSUMED,
        "params.row_fpn_e": _ZERO_ASSUMED, "params.column_fpn_e": _ZERO_ASSUMED,
        "params.hot_pixel_fraction": _ZERO_ASSUMED,
        "params.hot_pixel_dark_current_e_per_s": _ZERO_ASSUMED,
        "params.adc_bits": f"10 bits ({_ISET_IMX363}: 'quantization', '10 bit'; white level 1023)",
        "params.black_level_dn": f"64 DN ({_ISET_IMX363}: 'digitalblacklevel')",
        "params.iso": "None: the base ISO (ISETCam's default 'isospeed' is 270)",
        "params.exposure_s": f"1/60 s ({_ISET_IMX363}: 'exposuretime')",
        "params.fixed_pattern_seed": "arbitrary (one sensor unit)",
    }
    unknown = ("quantum_efficiency", "frame_rate_hz", "params.electrons_per_lux_s",
               "params.dark_current_doubling_k", "params.row_noise_e", "params.column_noise_e",
               "params.row_fpn_e", "params.column_fpn_e", "params.hot_pixel_fraction",
               "params.hot_pixel_dark_current_e_per_s")
    return SensorPreset("phone-imx363", "Sony IMX363", "Google Pixel 4a (Lyu et al. 2021)", params,
                        1.4, 0.5, (4032, 3024), 0.0, src, unknown)


#: Preset key -> :class:`SensorPreset`.
SENSOR_PRESETS: dict[str, SensorPreset] = {p.name: p for p in
                                           (_automotive_imx490(), _cityscapes_ar0331(), _phone_imx363())}


def sensor_preset(name: str) -> SensorPreset:
    """The preset ``name`` (a key of :data:`SENSOR_PRESETS`), or FogsimInputError naming the keys."""
    if not isinstance(name, str) or name not in SENSOR_PRESETS:
        raise _fail("name", f"unknown sensor preset {name!r}; presets: {', '.join(sorted(SENSOR_PRESETS))}")
    return SENSOR_PRESETS[name]


def _check_sources(preset: SensorPreset) -> list[str]:  # used by the tests
    needed = ["model", "dataset", "pixel_pitch_um", "quantum_efficiency", "resolution",
              "frame_rate_hz"] + [f"params.{f.name}" for f in fields(SensorParams)]
    missing = [n for n in needed if n not in preset.sources]
    return missing

