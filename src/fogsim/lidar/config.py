"""How a point cloud is fogged (everything but the fog and the sensor): the named LiDAR recipes.

:func:`fogsim.lidar.fog_points` ``(points, medium, sensor, config)`` is the LiDAR plan, as
:func:`fogsim.image.fog_image` ``(clear, geometry, medium, config)`` is the camera's:

* :data:`LIDAR_PHYSICAL` -- the corrected physical mode (attenuation applied once, soft-return
  integral with the hard-target Jacobian, peak-referenced fog-return range;
  ``docs/reference_algorithms.md#physical-mode-design``);
* :data:`HAHNER_2021` -- LiDAR_fog_sim's ``simulate_fog`` as released (Hahner et al., ICCV 2021),
  with the backscatter computed at call time (the viewer's; ``reference_beta="stale"`` gives the
  batch script's).

Examples
--------
>>> LIDAR_PHYSICAL.mode, HAHNER_2021.mode
('physical', 'reference')
>>> LIDAR_PHYSICAL.with_(return_mode="last").return_mode
'last'
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar
from fogsim.recipes import NamedRecipe, lookup, plain_numbers

#: Calibration of the soft (fog) return of the physical mode (unverified default).
DEFAULT_SOFT_GAIN = 0.07
#: Largest reference-mode noise amplitude ``reference_noise_m`` accepted, m: beyond any LiDAR's
#: range (the reference's tables end at 200 m; its default is 10 m), so a larger value is a unit
#: mistake, and the v2/v3 noise factors ``max(1, n/5)**u`` would overflow for absurd ones.
REFERENCE_NOISE_MAX_M = 1000.0


@dataclass(frozen=True)
class LidarFogConfig(NamedRecipe):
    """The options of :func:`fogsim.lidar.fog_points` (see its docstring for each).

    Every field is checked when the config is made (one-line FogsimInputError naming it):
    numbers are real scalars (Python or NumPy, not bools) and finite; ``soft_gain >= 0``,
    ``clear_snr_min > 0``, ``0 <= reference_noise_m <= REFERENCE_NOISE_MAX_M`` (1000 m);
    ``reference_gain`` is a bool.
    """

    name: str = "lidar_physical"
    mode: str = "physical"
    return_mode: str = "strongest"
    lost: str = "drop"
    range_convention: str = "peak"
    soft_gain: float = DEFAULT_SOFT_GAIN
    clear_snr_min: float = 2.0
    reference_beta: str = "corrected"
    reference_noise_m: float = 10.0
    reference_noise_variant: str = "v4"
    reference_gain: bool = True
    field_beams: str = "auto"
    threshold_sigma: float = 5.0
    ambient_lux: float | None = None
    electrons_at_floor: float = 100.0
    range_bin_m: float | None = None
    auto_power: bool | None = None
    auto_power_max_gain: float = 4.0
    auto_power_level: float = 10.0
    intensity_kind: str | None = None
    raw_scale_m2: float | None = None

    def __post_init__(self) -> None:
        for key, allowed in (("mode", ("physical", "reference", "waveform")),
                             ("return_mode", ("strongest", "last", "dual")),
                             ("lost", ("drop", "keep")), ("range_convention", ("peak", "raw")),
                             ("reference_beta", ("corrected", "stale")),
                             ("reference_noise_variant", ("v1", "v2", "v3", "v4")),
                             ("field_beams", ("auto", "exact", "table")),
                             ("intensity_kind", (None, "reflectance", "raw"))):
            v = getattr(self, key)
            if v not in allowed:
                raise FogsimInputError(f"{key}={v!r}: expected " + " or ".join(repr(a) for a in allowed))
        real_scalar(self.soft_gain, "soft_gain", lo=0.0)
        real_scalar(self.clear_snr_min, "clear_snr_min", lo=0.0, lo_open=True)
        real_scalar(self.reference_noise_m, "reference_noise_m", lo=0.0, hi=REFERENCE_NOISE_MAX_M,
                    expected=f"a finite noise amplitude in [0, {REFERENCE_NOISE_MAX_M:g}] m")
        if not isinstance(self.reference_gain, (bool, np.bool_)):
            raise FogsimInputError(f"reference_gain={self.reference_gain!r}: expected True or False")
        if self.return_mode == "dual" and self.mode != "waveform":
            raise FogsimInputError("return_mode='dual': only the received-signal mode "
                                   "(mode='waveform') reports two returns per beam")
        for key in ("threshold_sigma", "electrons_at_floor", "auto_power_level"):
            real_scalar(getattr(self, key), key, lo=0.0, lo_open=True)
        real_scalar(self.auto_power_max_gain, "auto_power_max_gain", lo=1.0)
        if self.ambient_lux is not None:
            real_scalar(self.ambient_lux, "ambient_lux", lo=0.0,
                        expected="None or a finite illuminance >= 0 lux")
        if self.range_bin_m is not None:
            real_scalar(self.range_bin_m, "range_bin_m", lo=0.0, lo_open=True,
                        expected="None or a finite bin width > 0 m")
        if self.raw_scale_m2 is not None:
            real_scalar(self.raw_scale_m2, "raw_scale_m2", lo=0.0, lo_open=True,
                        expected="None or a finite raw-signal scale > 0 m^2")
        if self.auto_power is not None and not isinstance(self.auto_power, (bool, np.bool_)):
            raise FogsimInputError(f"auto_power={self.auto_power!r}: expected True, False or None")
        plain_numbers(self, ("soft_gain", "clear_snr_min", "reference_noise_m", "reference_gain",
                             "threshold_sigma", "ambient_lux", "electrons_at_floor", "range_bin_m",
                             "auto_power", "auto_power_max_gain", "auto_power_level"))

    def to_dict(self) -> dict:
        return asdict(self)


#: The physical mode, closed form (default; the fast option).
LIDAR_PHYSICAL = LidarFogConfig()
#: The received-signal mode: sampled waveform, receiver noise, threshold and peak detection.
LIDAR_WAVEFORM = LidarFogConfig("lidar_waveform", mode="waveform")
#: LiDAR_fog_sim ``simulate_fog`` (Hahner et al. 2021) as released.
HAHNER_2021 = LidarFogConfig("hahner_2021", mode="reference")
#: The named configs by name.
LIDAR_CONFIGS = {c.name: c for c in (LIDAR_PHYSICAL, LIDAR_WAVEFORM, HAHNER_2021)}


def get_lidar_config(config: LidarFogConfig | str | None) -> LidarFogConfig:
    """A :class:`LidarFogConfig`, or one of :data:`LIDAR_CONFIGS` by name (None: physical)."""
    return lookup(config, LidarFogConfig, LIDAR_CONFIGS, LIDAR_PHYSICAL)


__all__ = ["DEFAULT_SOFT_GAIN", "HAHNER_2021", "LIDAR_CONFIGS", "LIDAR_PHYSICAL", "LIDAR_WAVEFORM",
           "LidarFogConfig", "REFERENCE_NOISE_MAX_M",
           "get_lidar_config"]
