"""LiDAR sensor presets with their sources.

Every number says where it comes from. Values not given in a public datasheet are marked in
``unknown`` and fall back to the assumption of Hahner et al. (2021) (20 ns half-power pulse width,
linear crossover 0.9-1.0 m), which the reference applies to every sensor.

The detection threshold (noise floor) is derived from the datasheet's detection range for a stated
target reflectivity: a Lambertian target of reflectivity ``rho_det`` at ``r_det`` is just detectable,
so the noise floor in the model's normalised units is ``rho_det / r_det**2`` (1/m^2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fogsim.errors import FogsimInputError

#: Hahner et al. (2021) / LiDAR_fog_sim ParameterSet defaults, used where a datasheet is silent.
HAHNER_DEFAULTS_SOURCE = "LiDAR_fog_sim ParameterSet default (Hahner et al. 2021); not a datasheet value"


@dataclass(frozen=True)
class SensorPreset:
    """What the fog model needs to know about a LiDAR.

    Attributes
    ----------
    name, model, dataset : str
        Preset key, sensor model, dataset it is known from.
    channels : int
        Number of beams.
    wavelength_nm : float
        Laser wavelength; the fog's extinction is evaluated there (``Fog.sigma_t_at``).
    tau_h_s : float
        Half-power pulse width, s.
    crossover_r1_m, crossover_r2_m : float
        Start and end of the linear crossover (overlap) function, m.
    max_range_m : float
        Datasheet maximum range, m; no simulated range exceeds it.
    min_range_m : float
        Closest reportable return, m (fog returns closer than this are not reported).
    range_accuracy_m : float
        Datasheet range accuracy (1 sigma assumed), m; scales the SNR-based range noise.
    detection_reflectivity, detection_range_m : float
        A target of this reflectivity is detectable up to this range (defines the noise floor).
    vertical_fov_deg : tuple of float
        (lowest, highest) elevation, degrees.
    horizontal_resolution_deg : float
        Azimuth step, degrees (used by the synthetic scan).
    intensity_scale : str
        How the sensor's datasets store intensity (see :mod:`fogsim.lidar.intensity`).
    sources : dict
        Field name -> source.
    unknown : tuple of str
        Fields whose value is not from a datasheet (an assumption, stated in ``sources``).
    """

    name: str
    model: str
    dataset: str
    channels: int
    wavelength_nm: float
    tau_h_s: float
    crossover_r1_m: float
    crossover_r2_m: float
    max_range_m: float
    min_range_m: float
    range_accuracy_m: float
    detection_reflectivity: float
    detection_range_m: float
    vertical_fov_deg: tuple[float, float]
    horizontal_resolution_deg: float
    intensity_scale: str
    sources: dict[str, str] = field(default_factory=dict, compare=False)
    unknown: tuple[str, ...] = ()

    @property
    def noise_floor_per_m2(self) -> float:
        """Noise floor ``rho_det / r_det**2`` in normalised received-power units (1/m^2)."""
        return self.detection_reflectivity / self.detection_range_m ** 2


_UNK_PULSE = ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "min_range_m")


def _common_sources(extra: dict[str, str]) -> dict[str, str]:
    base = {
        "tau_h_s": HAHNER_DEFAULTS_SOURCE + " (datasheets do not state the pulse width)",
        "crossover_r1_m": HAHNER_DEFAULTS_SOURCE,
        "crossover_r2_m": HAHNER_DEFAULTS_SOURCE,
        "min_range_m": "assumption: 1.0 m (not in the datasheet)",
    }
    base.update(extra)
    base.setdefault("detection_range_m", base.get("detection_reflectivity", "unknown"))
    return base


SENSOR_PRESETS: dict[str, SensorPreset] = {
    "hdl64": SensorPreset(
        "hdl64", "Velodyne HDL-64E (S2/S3)", "KITTI, SeeingThroughFog (S3D)", 64, 905.0, 20e-9,
        0.9, 1.0, 120.0, 1.0, 0.02, 0.10, 50.0, (-24.8, 2.0), 0.08, "unit",
        _common_sources({
            "wavelength_nm": "Velodyne HDL-64E S2 datasheet: 905 nm",
            "max_range_m": "HDL-64E S2 datasheet: 120 m (cars/foliage ~80 %), 50 m for pavement ~10 %",
            "range_accuracy_m": "HDL-64E S2 datasheet: < 2 cm",
            "detection_reflectivity": "HDL-64E S2 datasheet: 50 m for ~0.10 reflectivity (pavement)",
            "vertical_fov_deg": "HDL-64E S2 datasheet: +2 to -24.8 deg, 64 channels",
            "horizontal_resolution_deg": "KITTI (10 Hz): ~0.08 deg",
            "intensity_scale": ("KITTI velodyne/*.bin: reflectance in [0, 1] (measured; "
                                "docs/reference_algorithms.md#dataset-intensity-conventions)"),
        }), _UNK_PULSE),
    "hdl32": SensorPreset(
        "hdl32", "Velodyne HDL-32E", "nuScenes", 32, 903.0, 20e-9, 0.9, 1.0, 100.0, 1.0, 0.02,
        0.10, 50.0, (-30.67, 10.67), 0.33, "uint8",
        _common_sources({
            "wavelength_nm": "HDL-32E datasheet: 903 nm",
            "max_range_m": "HDL-32E datasheet: 80-100 m",
            "range_accuracy_m": "HDL-32E datasheet: < 2 cm",
            "detection_reflectivity": "unknown: the datasheet gives no reflectivity for the range; "
                                      "10 % at 50 m assumed like the HDL-64E",
            "vertical_fov_deg": "HDL-32E datasheet: +10.67 to -30.67 deg",
            "intensity_scale": ("nuScenes LIDAR_TOP: integers 0..255 (measured; "
                                "docs/reference_algorithms.md#dataset-intensity-conventions)"),
        }), _UNK_PULSE + ("detection_reflectivity", "detection_range_m")),
    "vlp16": SensorPreset(
        "vlp16", "Velodyne VLP-16 (Puck)", "-", 16, 903.0, 20e-9, 0.9, 1.0, 100.0, 1.0, 0.03,
        0.10, 50.0, (-15.0, 15.0), 0.2, "uint8",
        _common_sources({
            "wavelength_nm": "VLP-16 datasheet: 903 nm",
            "max_range_m": "VLP-16 datasheet: up to 100 m",
            "range_accuracy_m": "VLP-16 datasheet: +/- 3 cm (typical)",
            "detection_reflectivity": "unknown: 10 % at 50 m assumed",
            "vertical_fov_deg": "VLP-16 datasheet: +/- 15 deg",
        }), _UNK_PULSE + ("detection_reflectivity", "detection_range_m")),
    "vlp32c": SensorPreset(
        "vlp32c", "Velodyne VLP-32C (Ultra Puck)", "-", 32, 903.0, 20e-9, 0.9, 1.0, 200.0, 1.0,
        0.03, 0.10, 80.0, (-25.0, 15.0), 0.2, "uint8",
        _common_sources({
            "wavelength_nm": "VLP-32C datasheet: 903 nm",
            "max_range_m": "VLP-32C datasheet: 200 m",
            "range_accuracy_m": "VLP-32C datasheet: +/- 3 cm (typical)",
            "detection_reflectivity": "unknown: 10 % at 80 m assumed (unverified)",
            "vertical_fov_deg": "VLP-32C datasheet: +15 to -25 deg",
        }), _UNK_PULSE + ("detection_reflectivity", "detection_range_m")),
    "os1-64": SensorPreset(
        "os1-64", "Ouster OS1-64", "-", 64, 865.0, 20e-9, 0.9, 1.0, 120.0, 0.8, 0.03, 0.10, 40.0,
        (-16.6, 16.6), 0.35, "uint16",
        _common_sources({
            "wavelength_nm": "Ouster OS1 datasheet: 865 nm",
            "max_range_m": "Ouster OS1 (Gen1) datasheet: 120 m at 80 %, 40 m at 10 %",
            "detection_reflectivity": "Ouster OS1 (Gen1) datasheet: 40 m at 10 % (unverified)",
            "range_accuracy_m": "Ouster OS1 datasheet: +/- 3 cm (unverified, revision-dependent)",
            "min_range_m": "Ouster OS1 datasheet: 0.8 m minimum range (unverified)",
            "vertical_fov_deg": "Ouster OS1 datasheet: 33.2 deg (+/- 16.6)",
            "intensity_scale": "Ouster 'reflectivity'/'signal' fields: uint16 (format-dependent)",
        }), ("tau_h_s", "crossover_r1_m", "crossover_r2_m")),
    "os1-128": SensorPreset(
        "os1-128", "Ouster OS1-128", "-", 128, 865.0, 20e-9, 0.9, 1.0, 120.0, 0.8, 0.03, 0.10,
        40.0, (-22.5, 22.5), 0.35, "uint16",
        _common_sources({
            "wavelength_nm": "Ouster OS1 datasheet: 865 nm",
            "max_range_m": "Ouster OS1 datasheet: 120 m at 80 % (unverified for rev. 7)",
            "detection_reflectivity": "assumed as OS1-64: 40 m at 10 % (unverified)",
            "range_accuracy_m": "Ouster OS1 datasheet: +/- 3 cm (unverified)",
            "min_range_m": "Ouster OS1 datasheet: 0.8 m (unverified)",
            "vertical_fov_deg": "Ouster OS1-128 datasheet: 45 deg (+/- 22.5)",
        }), ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "detection_reflectivity")),
    "pandar64": SensorPreset(
        "pandar64", "Hesai Pandar64", "PandaSet", 64, 905.0, 20e-9, 0.9, 1.0, 200.0, 0.3, 0.02,
        0.10, 200.0, (-25.0, 15.0), 0.2, "uint8",
        _common_sources({
            "wavelength_nm": "Hesai Pandar64 datasheet: 905 nm",
            "max_range_m": "Hesai Pandar64 datasheet: 200 m at 10 %",
            "detection_reflectivity": "Hesai Pandar64 datasheet: 200 m at 10 %",
            "range_accuracy_m": "Hesai Pandar64 datasheet: +/- 2 cm (typical)",
            "min_range_m": "Hesai Pandar64 datasheet: 0.3 m (unverified)",
            "vertical_fov_deg": "Hesai Pandar64 datasheet: +15 to -25 deg",
            "intensity_scale": ("PandaSet: 0..255 "
                                "(docs/reference_algorithms.md#dataset-intensity-conventions)"),
        }), ("tau_h_s", "crossover_r1_m", "crossover_r2_m")),
}

_ALIASES = {"hdl-64e": "hdl64", "hdl64e": "hdl64", "kitti": "hdl64", "hdl-32e": "hdl32",
            "hdl32e": "hdl32", "nuscenes": "hdl32", "vlp-16": "vlp16", "vlp-32c": "vlp32c",
            "os1_64": "os1-64", "os164": "os1-64", "os1_128": "os1-128", "os1128": "os1-128",
            "pandar-64": "pandar64", "hesai64": "pandar64"}


def get_sensor(sensor: str | SensorPreset) -> SensorPreset:
    """Look up a preset by name (case-insensitive; aliases such as ``'HDL-64E'`` accepted)."""
    if isinstance(sensor, SensorPreset):
        return sensor
    key = str(sensor).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in SENSOR_PRESETS:
        raise FogsimInputError(f"sensor={sensor!r}: expected one of "
                               f"{', '.join(sorted(SENSOR_PRESETS))} or a SensorPreset")
    return SENSOR_PRESETS[key]
