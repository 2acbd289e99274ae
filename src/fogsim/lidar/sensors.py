"""LiDAR sensor presets with their sources.

Every number says where it comes from (``sources``: field -> source text). Fields whose value is
not taken from a document that was actually read (an assumption, an estimate, or a value quoted
from memory that could not be re-checked, marked 'unverified') are listed in ``unknown``.
``docs/lidar_sensors.md`` tabulates every preset with its sources.

Where a datasheet is silent the presets fall back to the assumptions of Hahner et al. (2021)
(20 ns half-power pulse width, linear crossover 0.9-1.0 m), which the reference applies to every
sensor. The existing presets keep Hahner's 20 ns (the closed-form mode is calibrated on it) and
state the maker's pulse width in ``sources``; only new presets (``'hdl64-s3d'``) carry the maker's
value.

The detection threshold (noise floor) is derived from the datasheet's detection range for a stated
target reflectivity: a Lambertian target of reflectivity ``rho_det`` at ``r_det`` is just detectable,
so the noise floor in the model's normalised units is ``rho_det / r_det**2`` (1/m^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar
from fogsim.recipes import plain_numbers

#: Hahner et al. (2021) / LiDAR_fog_sim ParameterSet defaults, used where a datasheet is silent.
HAHNER_DEFAULTS_SOURCE = "LiDAR_fog_sim ParameterSet default (Hahner et al. 2021); not a datasheet value"

#: Reference SNR at which a datasheet's single range accuracy is read as the 1-sigma precision
#: (assumption). Ouster's Gen1 OS1 datasheet gives +/-3 cm (1 sigma) at SNR 100, the same size as
#: the 2-3 cm accuracies Velodyne and Hesai state without an SNR.
ASSUMED_REFERENCE_SNR = 100.0

#: Velodyne VLS-128 beam divergence (the only Velodyne divergence read for this table), rad.
VLS128_DIVERGENCE_H_RAD = 3.0e-3
VLS128_DIVERGENCE_V_RAD = 1.5e-3


def equal_area_divergence(horizontal_rad: float, vertical_rad: float) -> float:
    """Full angle of the circular beam with the solid angle of an elliptical one: sqrt(h * v)."""
    return math.sqrt(horizontal_rad * vertical_rad)


def mean_channel_pitch_rad(vertical_fov_deg: tuple[float, float], channels: int) -> float:
    """Mean vertical spacing of the channels, rad: (highest - lowest) / (channels - 1)."""
    lo, hi = vertical_fov_deg
    return math.radians((hi - lo) / (channels - 1))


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

    Received-signal (waveform) model (:mod:`fogsim.lidar.waveform`, ``docs/lidar.md``):

    revision : str
        Hardware revision the values hold for (e.g. ``'S3D'``, ``'Gen1'``, ``'Rev 6'``).
    beam_divergence_rad : float
        Full-angle divergence of one transmitted beam, rad.
    receiver_fov_rad : float
        Full-angle field of view of one receiver channel, rad.
    tx_rx_baseline_m : float
        Lateral offset between the transmitter and the receiver optical axes (biaxial
        parallax), m; with the divergence and the field of view it sets the overlap function.
    exit_aperture_m : float
        Diameter of the transmitted beam at the window, m.
    receiver_aperture_m : float
        Diameter of the receiver's entrance pupil, m (0: the exit aperture).
    detection_probability : float
        Probability of detection the datasheet's detection range holds for (0.5 where unstated).
    detection_ambient : str
        Conditions of the datasheet's detection range (e.g. ``'100 klx sunlight'``, ``'unstated'``).
    accuracy_snr : tuple of (snr, sigma_m)
        Range precision (1 sigma) against signal-to-noise ratio, from the datasheet where it gives
        one (Ouster), else ``((snr_ref, range_accuracy_m),)`` with an assumed reference SNR.
    return_modes : tuple of str
        Return modes the sensor offers (``'strongest'``, ``'last'``, ``'dual'``).
    intensity_kind : str
        What the datasets store: ``'reflectance'`` (range-compensated, calibrated) or ``'raw'``
        (received signal, falls with range).
    auto_power : bool
        The sensor raises its laser power when echoes are weak (HDL-64E S3D).

    Every field is checked when a preset is made (or copied with ``dataclasses.replace``): finite
    numbers (Python or NumPy, not bools), ranges, widths and the detection range > 0 (accuracies,
    apertures and the baseline >= 0), ``0 <= crossover_r1_m < crossover_r2_m``,
    ``0 <= min_range_m < max_range_m``, ``0 < detection_probability < 1``; a bad field raises a
    one-line :class:`~fogsim.errors.FogsimInputError` naming it.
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
    revision: str = "unstated"
    beam_divergence_rad: float = 3e-3
    receiver_fov_rad: float = 4e-3
    tx_rx_baseline_m: float = 0.05
    exit_aperture_m: float = 0.01
    receiver_aperture_m: float = 0.0
    detection_probability: float = 0.5
    detection_ambient: str = "unstated"
    accuracy_snr: tuple[tuple[float, float], ...] = ()
    return_modes: tuple[str, ...] = ("strongest", "last", "dual")
    intensity_kind: str = "reflectance"
    auto_power: bool = False

    def __post_init__(self) -> None:
        """Every field checked (one-line FogsimInputError naming it): a preset with a NaN, zero or
        negative value would give NaN coordinates or divide by zero deep in a mode."""
        for key in ("name", "model", "dataset", "revision", "detection_ambient"):
            if not isinstance(getattr(self, key), str):
                raise FogsimInputError(f"{key}={getattr(self, key)!r}: expected a string")
        int_scalar(self.channels, "channels", lo=1, expected="a number of beams >= 1")
        real_scalar(self.wavelength_nm, "wavelength_nm", lo=100.0, hi=20000.0,
                    expected="a finite wavelength in [100, 20000] nm")
        real_scalar(self.tau_h_s, "tau_h_s", lo=0.0, lo_open=True, hi=1e-6,
                    expected="a finite half-power pulse width in (0, 1e-06] s")
        r1 = real_scalar(self.crossover_r1_m, "crossover_r1_m", lo=0.0, expected="a finite range >= 0 m")
        real_scalar(self.crossover_r2_m, "crossover_r2_m", lo=r1, lo_open=True,
                    expected=f"a finite range beyond crossover_r1_m = {r1:g} m")
        r_max = real_scalar(self.max_range_m, "max_range_m", lo=0.0, lo_open=True,
                            expected="a finite range > 0 m")
        real_scalar(self.min_range_m, "min_range_m", lo=0.0, hi=r_max, hi_open=True,
                    expected=f"a finite range >= 0 m below max_range_m = {r_max:g} m")
        real_scalar(self.range_accuracy_m, "range_accuracy_m", lo=0.0, expected="a finite accuracy >= 0 m")
        real_scalar(self.detection_reflectivity, "detection_reflectivity", lo=0.0, lo_open=True,
                    expected="a finite reflectivity > 0")
        real_scalar(self.detection_range_m, "detection_range_m", lo=0.0, lo_open=True,
                    expected="a finite range > 0 m")
        fov = self.vertical_fov_deg
        if not (isinstance(fov, (tuple, list)) and len(fov) == 2):
            raise FogsimInputError(f"vertical_fov_deg={fov!r}: expected (lowest, highest) in degrees")
        lo = real_scalar(fov[0], "vertical_fov_deg[0]", lo=-90.0, hi=90.0,
                         expected="an elevation in [-90, 90] deg")
        real_scalar(fov[1], "vertical_fov_deg[1]", lo=lo, hi=90.0,
                    expected=f"an elevation in [{lo:g}, 90] deg (not below vertical_fov_deg[0])")
        real_scalar(self.horizontal_resolution_deg, "horizontal_resolution_deg", lo=0.0,
                    lo_open=True, hi=360.0, expected="a finite azimuth step in (0, 360] deg")
        from fogsim.lidar.intensity import INTENSITY_SCALES  # noqa: PLC0415

        if self.intensity_scale not in INTENSITY_SCALES:
            raise FogsimInputError(f"intensity_scale={self.intensity_scale!r}: expected one of "
                                   f"{', '.join(INTENSITY_SCALES)}")
        for key in ("beam_divergence_rad", "receiver_fov_rad", "tx_rx_baseline_m", "exit_aperture_m",
                    "receiver_aperture_m"):
            real_scalar(getattr(self, key), key, lo=0.0)
        real_scalar(self.detection_probability, "detection_probability", lo=0.0, hi=1.0,
                    lo_open=True, hi_open=True, expected="a probability in (0, 1)")
        pairs = self.accuracy_snr
        if not isinstance(pairs, (tuple, list)) or not all(
                isinstance(q, (tuple, list)) and len(q) == 2 for q in pairs):
            raise FogsimInputError(f"accuracy_snr={pairs!r}: expected (snr, sigma_m) pairs")
        for k, (snr, sig) in enumerate(pairs):
            real_scalar(snr, f"accuracy_snr[{k}][0]", lo=0.0, lo_open=True, expected="a finite SNR > 0")
            real_scalar(sig, f"accuracy_snr[{k}][1]", lo=0.0, lo_open=True,
                        expected="a finite precision > 0 m")
        modes = self.return_modes
        if not isinstance(modes, (tuple, list)) or not modes or \
                any(m not in ("strongest", "last", "dual") for m in modes):
            raise FogsimInputError(f"return_modes={modes!r}: expected one or more of 'strongest', "
                                   "'last', 'dual'")
        if self.intensity_kind not in ("reflectance", "raw"):
            raise FogsimInputError(f"intensity_kind={self.intensity_kind!r}: expected 'reflectance' "
                                   "or 'raw'")
        if not isinstance(self.auto_power, (bool, np.bool_)):
            raise FogsimInputError(f"auto_power={self.auto_power!r}: expected True or False")
        plain_numbers(self, ("channels", "wavelength_nm", "tau_h_s", "crossover_r1_m", "crossover_r2_m",
                             "max_range_m", "min_range_m", "range_accuracy_m", "detection_reflectivity",
                             "detection_range_m", "horizontal_resolution_deg", "beam_divergence_rad",
                             "receiver_fov_rad", "tx_rx_baseline_m", "exit_aperture_m",
                             "receiver_aperture_m", "detection_probability", "auto_power"))

    @property
    def noise_floor_per_m2(self) -> float:
        """Noise floor ``rho_det / r_det**2`` in normalised received-power units (1/m^2)."""
        return self.detection_reflectivity / self.detection_range_m ** 2


# -- source texts shared by several presets ----------------------------------------------------

_HAHNER_TAU = ("LiDAR_fog_sim ParameterSet (Hahner et al. 2021; fog_simulation.py: tau_h = 2e-8 s): "
               "20 ns, the reference's assumption for every sensor, not a datasheet value")
_VELODYNE_PULSE = ("Velodyne, 'Concept' page (velodyne.com/lidar/technology/concept.aspx): 'The "
                   "HDL-64E operates by pulsing a laser diode for a short duration (typically 4 "
                   "nanoseconds)'")
_HDL64_TAU = (f"4 ns ({_VELODYNE_PULSE}), read as the half-power width; Hahner et al. assumed "
              f"20 ns ({_HAHNER_TAU})")
_VELODYNE_FAMILY_PULSE = ("assumed as the HDL-64E: no pulse width found for this model; Velodyne's "
                          "905/903 nm pulsed-diode sensors share the design (unverified)")
_NO_PULSE = ("no pulse width found in the documents read for this sensor; 20 ns kept as Hahner's "
             "assumption for the closed-form mode (" + _HAHNER_TAU + ")")
_CROSSOVER = HAHNER_DEFAULTS_SOURCE + " (linear crossover 0.9-1.0 m; no datasheet gives one)"
_VLS128_DIV = ("Velodyne VLS-128 User Manual, App. F 'Laser Pulse', F.2.3 Beam Divergence, Table "
               "F-1: horizontal 3.0 mrad (0.18 deg), vertical 1.5 mrad (0.09 deg)")
_VELODYNE_DIV = (f"assumed as the VLS-128 (unverified for this model): {_VLS128_DIV}; combined to "
                 f"one full angle as the equal-area circle sqrt(3.0 x 1.5) = 2.12 mrad")
_RX_FOV_RULE = ("estimate (not published): the mean vertical channel pitch, (highest - lowest "
                "elevation) / (channels - 1), as an upper bound for a receiver channel that does not "
                "see its neighbours' spots")
_ASSUMED_SNR = (f"assumed: the datasheet range accuracy read as the 1-sigma precision at SNR "
                f"{ASSUMED_REFERENCE_SNR:g} (ASSUMED_REFERENCE_SNR; Ouster's Gen1 datasheet gives "
                f"3 cm at SNR 100); the datasheet gives no SNR dependence")
_UNSTATED_PD = ("unstated in the documents read; 0.5 assumed (the detection range read as the "
                "50 % point)")
_UNSTATED_AMBIENT = "unstated in the documents read"
_EXIT_PLACEHOLDER = ("placeholder 10 mm (unverified: not published for this sensor; Ouster's Gen1 "
                     "OS1 datasheet states 10 mm for its beam, used as the order of magnitude)")
_NO_AUTO_POWER = "no automatic power control stated in the documents read (unverified)"

# Velodyne / Ouster / Hesai documents actually read (quoted where used):
_HDL64_S3_MANUAL = "Velodyne HDL-64E S3 User's Manual and Programming Guide 63-HDL64ES3 Rev K (2019)"
_S3_RETURNS = (f"{_HDL64_S3_MANUAL}, p. 37, status byte F9 'Multiple Return Status: 0 = Strongest, "
               f"1 = Last, 2 = Both'")
_S3_POWER = (f"{_HDL64_S3_MANUAL}, p. 37, status byte F8 'Power Level Status: A8, A0, n8 (n from 0 "
             f"to 7)'; decoded by the 'velodyne' Rust crate (hdl64::PowerLevel) as 'AutoNormalized: "
             f"automatically selected laser power with normalized intensity returns', 'AutoRaw', "
             f"'Manual(0..7)'")
_STF_README = ("SeeingThroughFog README (princeton-computational-imaging/SeeingThroughFog): "
               "'lidar_hdl64_strongest / lidar_hdl64_last: Lidar pointcloud acquired from the "
               "Velodyne HDL64-S3D containing the strongest / last echo'")
_VLP16_MANUAL = "Velodyne VLP-16 User Manual 63-9243 Rev D (2018)"
_VELODYNE_REFLECTIVITY = (f"{_VLP16_MANUAL}, sec. 9.3: 'Data packets contain the 3D data measured "
                          f"by the sensor as well as the calibrated reflectivity of the surface'")
_OUSTER_GEN1 = ("Ouster OS1 datasheet, Gen1 edition (850 nm; Ouster Inc., 350 Treat Ave; copy at "
                "scribd.com/document/672435817)")
_OUSTER_REV06 = ("Ouster OS1 Rev 06 datasheet v2.4 (datasheet-rev06-v2p4-os1.pdf, the OS1 family "
                 "sheet) as quoted in the comments of NVIDIA Isaac Sim's OS1-32 lidar-profile "
                 "generator script (secondary source; the PDF itself not read)")
_OUSTER_BASELINE = ("estimate (not published): the OS1 has separate transmit and receive lenses side "
                    "by side behind its window; for an 85 mm housing their axes are assumed about "
                    "25 mm apart")
_OUSTER_INTENSITY = (f"Ouster gives both a raw 'signal'/'intensity' (photon counts, falls with "
                     f"range) and a calibrated 'reflectivity' ({_OUSTER_GEN1}: 'Data Per Point: "
                     f"Range, intensity, reflectivity, ambient'; Ouster SDK: 'range/signal/near_ir/"
                     f"reflectivity'); 'raw' assumed for clouds whose intensity column is the "
                     f"signal -- check which field a dataset stores")
_PANDAR64_MANUAL = "Hesai Pandar64 User Manual (doc 640-en-240410)"


def _velodyne_div() -> float:
    return equal_area_divergence(VLS128_DIVERGENCE_H_RAD, VLS128_DIVERGENCE_V_RAD)


def _waveform_defaults(vfov: tuple[float, float], channels: int) -> dict:
    """Receiver FOV from the channel pitch (estimate); used by every preset."""
    return {"receiver_fov_rad": mean_channel_pitch_rad(vfov, channels)}


#: The HDL-64E receiver geometry is not published; these three values were fitted (on a grid:
#: baseline 2.5-3.5 cm, field of view 9.5-11.5 mrad, receiver aperture 2.5-4 cm) so that the
#: received-signal mode's detection ranges of 10 % and 90 % targets at MOR 20/30/50 m match the
#: SeeingThroughFog fog-chamber fit for the S2 (scripts/lidar_validation.py, docs/lidar_validation.md).
_HDL64_FIT = ("fitted, not published: the received-signal mode's detection ranges of 10 % / 90 % "
              "targets at MOR 20/30/50 m against the SeeingThroughFog chamber fit (S2); "
              "docs/lidar_validation.md")
_HDL64_GEOMETRY = {"tx_rx_baseline_m": 0.03, "receiver_fov_rad": 10.5e-3, "receiver_aperture_m": 0.03}


def _hdl64_common_sources(tau_source: str) -> dict[str, str]:
    return {
        "channels": "Velodyne HDL-64E: 64 lasers (model name; upper and lower blocks of 32, "
                    f"{_HDL64_S3_MANUAL}, p. 20 'Laser Firing Sequence and Timing')",
        "wavelength_nm": "HDL-64E S2 datasheet: 905 nm (unverified: not re-read here)",
        "tau_h_s": tau_source,
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "max_range_m": ("HDL-64E S2 datasheet: 120 m (cars/foliage ~80 %), 50 m for pavement ~10 % "
                        "(unverified: not re-read here)"),
        "range_accuracy_m": ("HDL-64E S2 datasheet: < 2 cm (unverified: not re-read here; Velodyne's "
                             "'accuracy' is not stated as a 1-sigma precision in the documents read)"),
        "detection_reflectivity": ("HDL-64E S2 datasheet: 50 m for ~0.10 reflectivity (pavement) "
                                   "(unverified: not re-read here)"),
        "detection_range_m": "HDL-64E S2 datasheet: 50 m at ~0.10 (unverified: not re-read here)",
        "vertical_fov_deg": "HDL-64E S2 datasheet: +2 to -24.8 deg, 64 channels (unverified: not re-read here)",
        "beam_divergence_rad": _VELODYNE_DIV,
        "receiver_fov_rad": (f"{_HDL64_FIT}: 10.5 mrad (the channel pitch, {_RX_FOV_RULE}, "
                             "gives 7.4 mrad; the per-laser 'focal_distance' of 10.5-24 m in "
                             "MRPT's default HDL-64E S3 calibration is the same size as the fitted "
                             "geometry's full overlap, 8.3 m)"),
        "tx_rx_baseline_m": (f"{_HDL64_FIT}: 3 cm (each 32-laser block has its emitters on both "
                             "sides of a central detector lens, HDL-64E S2 manual App. H, so the "
                             "axes are a few cm apart)"),
        "receiver_aperture_m": f"{_HDL64_FIT}: 3 cm",
        "exit_aperture_m": _EXIT_PLACEHOLDER,
        "detection_probability": _UNSTATED_PD,
        "detection_ambient": _UNSTATED_AMBIENT,
        "accuracy_snr": _ASSUMED_SNR,
        "return_modes": _S3_RETURNS,
    }


def _velodyne_puck_sources(model: str, manual: str) -> dict[str, str]:
    """Sources shared by the VLP-16 and VLP-32C."""
    return {
        "tau_h_s": _VELODYNE_FAMILY_PULSE,
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "min_range_m": "assumption: 1.0 m (unverified)",
        "beam_divergence_rad": _VELODYNE_DIV,
        "tx_rx_baseline_m": (f"estimate (not published): the {model} has one transmit and one "
                             f"receive lens side by side behind its window; axes assumed 3 cm apart"),
        "exit_aperture_m": _EXIT_PLACEHOLDER,
        "detection_probability": _UNSTATED_PD,
        "detection_ambient": _UNSTATED_AMBIENT,
        "accuracy_snr": _ASSUMED_SNR,
        "intensity_kind": (f"Velodyne's calibrated reflectivity ({_VELODYNE_REFLECTIVITY}; assumed "
                           f"the same for the {model}, unverified)" if model != "VLP-16"
                           else f"Velodyne's calibrated reflectivity ({_VELODYNE_REFLECTIVITY})"),
        "auto_power": _NO_AUTO_POWER,
        "revision": f"model {model}; no hardware revision distinguished ({manual})",
    }


_WAVEFORM_UNKNOWN = ("receiver_fov_rad", "tx_rx_baseline_m", "exit_aperture_m", "receiver_aperture_m")


def _hdl64() -> SensorPreset:
    vfov = (-24.8, 2.0)
    src = _hdl64_common_sources(_HDL64_TAU)
    src.update({
        "min_range_m": "assumption: 1.0 m (not in the documents read)",
        "horizontal_resolution_deg": "KITTI (10 Hz): ~0.08 deg (unverified)",
        "intensity_scale": ("KITTI velodyne/*.bin: reflectance in [0, 1] (measured; "
                            "docs/reference_algorithms.md#dataset-intensity-conventions)"),
        "revision": ("S2/S3: the revision of KITTI's unit is not stated in the documents read "
                     "(unverified)"),
        "return_modes": (f"{_S3_RETURNS} (S3; unverified for the S2; KITTI stores one return)"),
        "intensity_kind": ("KITTI calls its values 'reflectance' in [0, 1] (calibrated, range-"
                           "compensated assumed; the S3 manual's App. F 'Intensity Compensation vs "
                           "Distance' is the step that makes raw HDL-64E intensity so -- whether "
                           "KITTI applied it is unverified)"),
        "auto_power": (f"False kept: the closed-form mode has no power control; the S3 can select "
                       f"its power automatically ({_S3_POWER}) -- KITTI's setting is unverified"),
    })
    return SensorPreset(
        "hdl64", "Velodyne HDL-64E (S2/S3)", "KITTI", 64, 905.0, 4e-9,
        0.9, 1.0, 120.0, 1.0, 0.02, 0.10, 50.0, vfov, 0.08, "unit", src,
        ("crossover_r1_m", "crossover_r2_m", "min_range_m", "wavelength_nm",
         "max_range_m", "range_accuracy_m", "detection_reflectivity", "detection_range_m",
         "vertical_fov_deg", "horizontal_resolution_deg", "revision", "beam_divergence_rad",
         *_WAVEFORM_UNKNOWN, "detection_probability", "detection_ambient", "accuracy_snr",
         "return_modes", "intensity_kind", "auto_power"),
        revision="S2/S3 (KITTI)", beam_divergence_rad=_velodyne_div(),
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.02),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=False, **_HDL64_GEOMETRY)


def _hdl64_s3d() -> SensorPreset:
    vfov = (-24.8, 2.0)
    src = _hdl64_common_sources(f"Velodyne: 'typically 4 nanoseconds' ({_VELODYNE_PULSE}); read as "
                                f"the half-power width")
    src.update({
        "min_range_m": ("SeeingThroughFog tools/DatasetFoggification/lidar_foggification.py, "
                        "sensor_type 'VelodyneHDLS3D': 'dmin = 2 # Minimal detectable distance' "
                        "(the dataset authors' value, not a datasheet)"),
        "horizontal_resolution_deg": ("0.1728 deg = 360/2083 azimuth cells at 10 Hz, as a third-party "
                                      "HDL-64E S3 configuration (splatsim) states (unverified)"),
        "intensity_scale": ("SeeingThroughFog lidar_hdl64_*/*.bin: 0..255 (measured; "
                            "docs/reference_algorithms.md#dataset-intensity-conventions)"),
        "revision": f"S3D, the unit of SeeingThroughFog ({_STF_README}); S3 manual applies",
        "return_modes": f"{_S3_RETURNS}; SeeingThroughFog stores strongest and last ({_STF_README})",
        "intensity_kind": (f"reflectance assumed: with automatic power the S3 reports 'normalized "
                           f"intensity' unless set to raw ({_S3_POWER}); the setting used for "
                           f"SeeingThroughFog is unverified"),
        "auto_power": (f"the S3 family selects its laser power automatically ({_S3_POWER}); "
                       f"that it raises the power for weak echoes, and that SeeingThroughFog ran "
                       f"with automatic power, are unverified"),
    })
    return SensorPreset(
        "hdl64-s3d", "Velodyne HDL-64E S3D", "SeeingThroughFog (DENSE)", 64, 905.0, 4e-9,
        0.9, 1.0, 120.0, 2.0, 0.02, 0.10, 50.0, vfov, 0.1728, "uint8", src,
        ("crossover_r1_m", "crossover_r2_m", "min_range_m", "wavelength_nm", "max_range_m",
         "range_accuracy_m", "detection_reflectivity", "detection_range_m", "vertical_fov_deg",
         "horizontal_resolution_deg", "beam_divergence_rad", *_WAVEFORM_UNKNOWN,
         "detection_probability", "detection_ambient", "accuracy_snr", "intensity_kind",
         "auto_power"),
        revision="S3D", beam_divergence_rad=_velodyne_div(),
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.02),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=True, **_HDL64_GEOMETRY)


def _hdl32() -> SensorPreset:
    vfov = (-30.67, 10.67)
    hdl32_manual = "Velodyne HDL-32E User's Manual (manualsonline copy), p. 10 'Laser Firing Sequence'"
    src = {
        "channels": f"32 lasers ({hdl32_manual}: DSR 0-31)",
        "wavelength_nm": "HDL-32E datasheet: 903 nm (unverified: not re-read here)",
        "tau_h_s": _VELODYNE_FAMILY_PULSE,
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "max_range_m": "HDL-32E datasheet: 80-100 m (unverified: not re-read here)",
        "min_range_m": "assumption: 1.0 m (not in the documents read)",
        "range_accuracy_m": "HDL-32E datasheet: < 2 cm (unverified: not re-read here)",
        "detection_reflectivity": ("unverified: no reflectivity for the range in the documents read; "
                                   "10 % at 50 m assumed like the HDL-64E"),
        "detection_range_m": "unverified: 50 m assumed like the HDL-64E",
        "vertical_fov_deg": f"{hdl32_manual}: vertical angles -30.67 (DSR 0) to +10.67 deg (DSR 31)",
        "horizontal_resolution_deg": "0.33 deg (unverified; nuScenes records at 20 Hz)",
        "intensity_scale": ("nuScenes LIDAR_TOP: integers 0..255 (measured; "
                            "docs/reference_algorithms.md#dataset-intensity-conventions)"),
        "revision": "model HDL-32E; no hardware revision distinguished (nuScenes)",
        "beam_divergence_rad": _VELODYNE_DIV,
        "receiver_fov_rad": f"{_RX_FOV_RULE}: 41.34 deg / 31 = 1.33 deg = 23 mrad",
        "tx_rx_baseline_m": ("estimate (not published): separate transmit and receive lenses side "
                             "by side; axes assumed 3 cm apart"),
        "exit_aperture_m": _EXIT_PLACEHOLDER,
        "detection_probability": _UNSTATED_PD,
        "detection_ambient": _UNSTATED_AMBIENT,
        "accuracy_snr": _ASSUMED_SNR,
        "return_modes": ("unverified for the HDL-32E (the VLP-16/VLP-32C manuals list strongest, "
                         "last and dual; nuScenes stores one return)"),
        "intensity_kind": (f"Velodyne's calibrated reflectivity ({_VELODYNE_REFLECTIVITY}; assumed "
                           f"the same for the HDL-32E, unverified)"),
        "auto_power": _NO_AUTO_POWER,
    }
    return SensorPreset(
        "hdl32", "Velodyne HDL-32E", "nuScenes", 32, 903.0, 4e-9, 0.9, 1.0, 100.0, 1.0, 0.02,
        0.10, 50.0, vfov, 0.33, "uint8", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "min_range_m", "wavelength_nm",
         "max_range_m", "range_accuracy_m", "detection_reflectivity", "detection_range_m",
         "horizontal_resolution_deg", "beam_divergence_rad", *_WAVEFORM_UNKNOWN,
         "detection_probability", "detection_ambient", "accuracy_snr", "return_modes",
         "intensity_kind", "auto_power"),
        revision="HDL-32E", beam_divergence_rad=_velodyne_div(),
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.02),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=False, **_HDL64_GEOMETRY)


def _vlp16() -> SensorPreset:
    vfov = (-15.0, 15.0)
    src = _velodyne_puck_sources("VLP-16", _VLP16_MANUAL)
    src.update({
        "channels": f"16 lasers ({_VLP16_MANUAL}, Table 9-1, laser IDs 0-15)",
        "wavelength_nm": "VLP-16 datasheet: 903 nm (unverified: not re-read here)",
        "max_range_m": ("VLP-16 datasheet: up to 100 m (unverified; ros-drivers/velodyne issue #60 "
                        "quotes the manual: 'range from 1m to 100m')"),
        "range_accuracy_m": ("VLP-16 datasheet: +/- 3 cm (typical) (unverified: not re-read here; "
                             "'typical', not stated as 1 sigma)"),
        "detection_reflectivity": "unverified: 10 % at 50 m assumed",
        "detection_range_m": "unverified: 50 m assumed",
        "vertical_fov_deg": f"{_VLP16_MANUAL}, Table 9-1: vertical angles -15 to +15 deg",
        "horizontal_resolution_deg": "0.2 deg (unverified; 10 Hz)",
        "intensity_scale": ("0..255: the one-byte reflectivity of Velodyne data packets "
                            "(unverified: packet layout not re-read)"),
        "receiver_fov_rad": f"{_RX_FOV_RULE}: 30 deg / 15 = 2 deg = 35 mrad",
        "return_modes": f"{_VLP16_MANUAL}, sec. 10.2.3.8 'Set Return Type (Strongest, Last, Dual)'",
    })
    return SensorPreset(
        "vlp16", "Velodyne VLP-16 (Puck)", "-", 16, 903.0, 4e-9, 0.9, 1.0, 100.0, 1.0, 0.03,
        0.10, 50.0, vfov, 0.2, "uint8", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "min_range_m", "wavelength_nm",
         "max_range_m", "range_accuracy_m", "detection_reflectivity", "detection_range_m",
         "horizontal_resolution_deg", "beam_divergence_rad", *_WAVEFORM_UNKNOWN,
         "detection_probability", "detection_ambient", "accuracy_snr", "auto_power",
         "intensity_scale"),
        revision="VLP-16", beam_divergence_rad=_velodyne_div(),
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.03),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=False, **_HDL64_GEOMETRY)


def _vlp32c() -> SensorPreset:
    vfov = (-25.0, 15.0)
    manual = "Velodyne VLP-32C User Manual 63-9325 Rev C (2019)"
    src = _velodyne_puck_sources("VLP-32C", manual)
    src.update({
        "channels": f"32 lasers ({manual}, Table 9-6 'VLP-32C Azimuth Offsets by Elevation')",
        "wavelength_nm": "VLP-32C datasheet: 903 nm (unverified: not re-read here)",
        "max_range_m": "VLP-32C datasheet: 200 m (unverified: not re-read here)",
        "range_accuracy_m": "VLP-32C datasheet: +/- 3 cm (typical) (unverified: not re-read here)",
        "detection_reflectivity": "unverified: 10 % at 80 m assumed",
        "detection_range_m": "unverified: 80 m assumed",
        "vertical_fov_deg": (f"VLP-32C datasheet: +15 to -25 deg (unverified; {manual}, Table 9-6 "
                             f"shows the top elevation 15.000 deg)"),
        "horizontal_resolution_deg": "0.2 deg (unverified; 10 Hz)",
        "intensity_scale": ("0..255: the one-byte reflectivity of Velodyne data packets "
                            "(unverified: packet layout not re-read)"),
        "receiver_fov_rad": f"{_RX_FOV_RULE}: 40 deg / 31 = 1.29 deg = 22.5 mrad",
        "return_modes": (f"{manual}, sec. 8.2.4: 'Single Return Mode (Strongest, Last)', "
                         f"'Dual Return Mode'"),
    })
    return SensorPreset(
        "vlp32c", "Velodyne VLP-32C (Ultra Puck)", "-", 32, 903.0, 4e-9, 0.9, 1.0, 200.0, 1.0,
        0.03, 0.10, 80.0, vfov, 0.2, "uint8", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "min_range_m", "wavelength_nm",
         "max_range_m", "range_accuracy_m", "detection_reflectivity", "detection_range_m",
         "vertical_fov_deg", "horizontal_resolution_deg", "beam_divergence_rad",
         *_WAVEFORM_UNKNOWN, "detection_probability", "detection_ambient", "accuracy_snr",
         "auto_power", "intensity_scale", "intensity_kind"),
        revision="VLP-32C", beam_divergence_rad=_velodyne_div(),
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.03),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=False, **_HDL64_GEOMETRY)


#: Ouster Gen1 OS1 datasheet: range repeatability (1 sigma) against SNR.
OUSTER_GEN1_ACCURACY_SNR = ((250.0, 0.015), (100.0, 0.03), (12.0, 0.10))


def _os1_gen1(channels: int) -> SensorPreset:
    vfov = (-16.6, 16.6) if channels in (16, 64) else (-22.5, 22.5)
    div_deg = 0.13 if channels in (16, 64) else 0.18
    fov_txt = ("+16.6 to -16.6 deg (33.2 deg) for 64 and 16 channel" if channels in (16, 64)
               else "+22.5 to -22.5 deg (45 deg) for 128 channel")
    src = {
        "channels": f"{_OUSTER_GEN1}: 'Vertical Resolution 128, 64, or 16 beams'",
        "wavelength_nm": f"{_OUSTER_GEN1}: 'Laser Wavelength 850 nm'",
        "tau_h_s": _NO_PULSE,
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "max_range_m": (f"{_OUSTER_GEN1}: 'Range 0.8 m - 120 m @ 80% reflective lambertian target, "
                        f"100 klx sunlight, false positive rate of 1/10,000'"),
        "min_range_m": f"{_OUSTER_GEN1}: range from 0.8 m",
        "range_accuracy_m": (f"{_OUSTER_GEN1}: 'Range Accuracy: Zero bias for lambertian targets'; "
                             f"the 1-sigma repeatability at SNR 100 (+/- 3 cm) used"),
        "detection_reflectivity": (f"{_OUSTER_GEN1}: '0.8 m - 40 m @ 10% reflective lambertian "
                                   f"target, 100 klx sunlight'"),
        "detection_range_m": f"{_OUSTER_GEN1}: 40 m at 10 % (100 klx sunlight)",
        "vertical_fov_deg": f"{_OUSTER_GEN1}: 'Field of View Vertical: {fov_txt}'",
        "horizontal_resolution_deg": (f"{_OUSTER_GEN1}: 'Horizontal Resolution 2048, 1024, or 512 "
                                      f"(configurable)'; 360/1024 = 0.35 deg"),
        "intensity_scale": ("Ouster 'reflectivity'/'signal' fields: uint16 (format-dependent; "
                            "unverified: the packet profiles were not read)"),
        "revision": ("Gen1 (850 nm edition of the datasheet; the OS-1 Software User Guide v1.12.0, "
                     "May 2019: 'The OS-1-16 and OS-1-64 ... operate in the 850nm band')"),
        "beam_divergence_rad": (f"{_OUSTER_GEN1}: 'Beam Divergence 0.13 deg (FWHM; 64 and 16 "
                                f"channel), 0.18 deg (FWHM; 128 channel)': {div_deg} deg full angle"),
        "receiver_fov_rad": (f"{_RX_FOV_RULE}: {vfov[1] - vfov[0]:g} deg / {channels - 1} = "
                             f"{math.degrees(mean_channel_pitch_rad(vfov, channels)):.3f} deg"),
        "tx_rx_baseline_m": _OUSTER_BASELINE,
        "exit_aperture_m": f"{_OUSTER_GEN1}: 'Beam Diameter Exiting Sensor 10 mm'",
        "detection_probability": (f"{_OUSTER_GEN1} states a false-positive rate (1/10,000), not a "
                                  f"probability of detection; 0.5 assumed"),
        "detection_ambient": f"{_OUSTER_GEN1}: '100 klx sunlight, false positive rate of 1/10,000'",
        "accuracy_snr": (f"{_OUSTER_GEN1}: 'Range Repeatability (1 sigma / standard deviation): "
                         f"SNR >250: +/- 1.5 cm; SNR 100: +/- 3 cm; SNR 12: +/- 10 cm'"),
        "return_modes": f"{_OUSTER_GEN1}: '# of Returns 1 (strongest)'",
        "intensity_kind": _OUSTER_INTENSITY,
        "auto_power": _NO_AUTO_POWER,
    }
    return SensorPreset(
        f"os1-{channels}-gen1", f"Ouster OS1-{channels} (Gen1)", "-", channels, 850.0, 20e-9,
        0.9, 1.0, 120.0, 0.8, 0.03, 0.10, 40.0, vfov, 0.35, "uint16", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", *_WAVEFORM_UNKNOWN[:2],
         "detection_probability", "intensity_kind", "auto_power", "intensity_scale"),
        revision="Gen1", beam_divergence_rad=math.radians(div_deg), tx_rx_baseline_m=0.025,
        exit_aperture_m=0.010, detection_probability=0.5,
        detection_ambient="100 klx sunlight, false-positive rate 1/10,000",
        accuracy_snr=OUSTER_GEN1_ACCURACY_SNR, return_modes=("strongest",),
        intensity_kind="raw", auto_power=False, **_waveform_defaults(vfov, channels))


def _os1_rev06(channels: int) -> SensorPreset:
    vfov = (-22.5, 22.5)
    div_deg = 0.13 if channels == 64 else 0.18
    src = {
        "channels": f"OS1-{channels} (model name)",
        "wavelength_nm": (f"{_OUSTER_REV06}: 'Laser Wavelength 865 nm'; OS1 User Guide v1.14.0 "
                          f"(Sep 2020): 'the OS1 utilizes an 865nm infrared laser'"),
        "tau_h_s": _NO_PULSE + " (the Isaac Sim profile's 'pulseTimeNs: 6' is uncommented, i.e. not "
                               "from the datasheet)",
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "max_range_m": (f"{_OUSTER_REV06}: 'Range 100 m @ >90% detection probability, 100 klx "
                        f"sunlight; 120 m @ >50% detection probability, 100 klx sunlight' "
                        f"(80 % Lambertian row)"),
        "min_range_m": f"{_OUSTER_REV06}: 'Minimum Range 0.3 m for point cloud data'",
        "range_accuracy_m": (f"{_OUSTER_REV06}: 'Range Accuracy +/-3 cm for lambertian targets, "
                             f"+/-10 cm for retroreflectors'"),
        "detection_reflectivity": (f"{_OUSTER_REV06}: 'Range (10% Lambertian reflectivity, 1024 @ "
                                   f"10 Hz mode)'"),
        "detection_range_m": (f"{_OUSTER_REV06}: '45 m @ >90% detection probability, 100 klx "
                              f"sunlight; 55 m @ >50% detection probability' at 10 %"),
        "vertical_fov_deg": ("+/-22.5 deg (45 deg) (unverified for Rev 06: a third-party profile "
                             "table gives -22.5..22.5 deg for the Rev 05 OS1-64 "
                             "(datasheet-rev05-v2p1-os1.pdf), a third-party note says revisions "
                             "before Rev 7 list 45 deg, the Rev 06 OS1-32 example beam angles span "
                             "+/-22.1 deg; Rev 7 lists 42.4 deg, +/-21.2 deg)"),
        "horizontal_resolution_deg": "360/1024 = 0.35 deg (1024 x 10 Hz mode of the range spec)",
        "intensity_scale": ("Ouster 'reflectivity'/'signal' fields: uint16 (format-dependent; "
                            "unverified: the packet profiles were not read)"),
        "revision": f"Rev 06 ({_OUSTER_REV06})",
        "beam_divergence_rad": (f"{div_deg} deg FWHM taken from the Gen1 datasheet ({_OUSTER_GEN1}) "
                                f"for the same channel count (unverified for Rev 06)"),
        "receiver_fov_rad": (f"{_RX_FOV_RULE}: 45 deg / {channels - 1} = "
                             f"{math.degrees(mean_channel_pitch_rad(vfov, channels)):.3f} deg"),
        "tx_rx_baseline_m": _OUSTER_BASELINE,
        "exit_aperture_m": (f"10 mm as the Gen1 datasheet ({_OUSTER_GEN1}: 'Beam Diameter Exiting "
                            f"Sensor 10 mm') (unverified for Rev 06)"),
        "detection_probability": f"{_OUSTER_REV06}: '>90% detection probability' (45 m at 10 %)",
        "detection_ambient": f"{_OUSTER_REV06}: '100 klx sunlight', 1024 x 10 Hz mode",
        "accuracy_snr": (f"{_ASSUMED_SNR} (the Rev 06 datasheet's range-dependent precision was not "
                         f"read; the Gen1 SNR table is not carried over)"),
        "return_modes": ("strongest, plus a second return with newer firmware (unverified: the "
                         "Isaac Sim Rev 06 profile sets maxReturns 2 without a datasheet comment; "
                         "Ouster's second return is the second strongest, not the last)"),
        "intensity_kind": _OUSTER_INTENSITY,
        "auto_power": _NO_AUTO_POWER,
    }
    return SensorPreset(
        f"os1-{channels}", f"Ouster OS1-{channels} (Rev 06)", "-", channels, 865.0, 20e-9,
        0.9, 1.0, 120.0, 0.3, 0.03, 0.10, 45.0, vfov, 0.35, "uint16", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "vertical_fov_deg",
         "beam_divergence_rad", *_WAVEFORM_UNKNOWN, "accuracy_snr", "return_modes",
         "intensity_kind", "auto_power", "intensity_scale"),
        revision="Rev 06", beam_divergence_rad=math.radians(div_deg), tx_rx_baseline_m=0.025,
        exit_aperture_m=0.010, detection_probability=0.9,
        detection_ambient="100 klx sunlight, >90 % detection probability (1024 x 10 Hz)",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.03),), return_modes=("strongest", "dual"),
        intensity_kind="raw", auto_power=False, **_waveform_defaults(vfov, channels))


def _pandar64() -> SensorPreset:
    vfov = (-25.0, 15.0)
    src = {
        "channels": f"64 channels ({_PANDAR64_MANUAL}, title '64-Channel Mechanical Lidar')",
        "wavelength_nm": "Hesai Pandar64 datasheet: 905 nm (unverified: not re-read here)",
        "tau_h_s": _NO_PULSE,
        "crossover_r1_m": _CROSSOVER,
        "crossover_r2_m": _CROSSOVER,
        "max_range_m": "Hesai Pandar64 datasheet: 200 m at 10 % (unverified: not re-read here)",
        "min_range_m": "Hesai Pandar64 datasheet: 0.3 m (unverified)",
        "range_accuracy_m": "Hesai Pandar64 datasheet: +/- 2 cm (typical) (unverified: not re-read here)",
        "detection_reflectivity": "Hesai Pandar64 datasheet: 200 m at 10 % (unverified: not re-read here)",
        "detection_range_m": "Hesai Pandar64 datasheet: 200 m at 10 % (unverified: not re-read here)",
        "vertical_fov_deg": "Hesai Pandar64 datasheet: +15 to -25 deg (unverified: not re-read here)",
        "horizontal_resolution_deg": "0.2 deg (unverified; 10 Hz)",
        "intensity_scale": ("PandaSet: 0..255 "
                            "(docs/reference_algorithms.md#dataset-intensity-conventions)"),
        "revision": "model Pandar64; no hardware revision distinguished (PandaSet)",
        "beam_divergence_rad": "placeholder 3 mrad (unverified: no Hesai divergence read)",
        "receiver_fov_rad": f"{_RX_FOV_RULE}: 40 deg / 63 = 0.63 deg = 11 mrad",
        "tx_rx_baseline_m": ("estimate (not published): separate transmit and receive lenses side "
                             "by side; axes assumed 4 cm apart"),
        "exit_aperture_m": _EXIT_PLACEHOLDER,
        "detection_probability": _UNSTATED_PD,
        "detection_ambient": _UNSTATED_AMBIENT,
        "accuracy_snr": _ASSUMED_SNR,
        "return_modes": (f"{_PANDAR64_MANUAL}, sec. 4.2.2: 'Return Mode: Single Return - "
                         f"Last/Strongest; Dual Return - Last and Strongest'"),
        "intensity_kind": (f"{_PANDAR64_MANUAL}, sec. 3.1.2: 'Reflectivity 1 byte, Range: 0 to 255; "
                           f"the mapping relation between this field and target reflectivity can be "
                           f"selected' (linear mapping by default, per the PandarXT manuals)"),
        "auto_power": _NO_AUTO_POWER,
    }
    return SensorPreset(
        "pandar64", "Hesai Pandar64", "PandaSet", 64, 905.0, 20e-9, 0.9, 1.0, 200.0, 0.3, 0.02,
        0.10, 200.0, vfov, 0.2, "uint8", src,
        ("tau_h_s", "crossover_r1_m", "crossover_r2_m", "wavelength_nm", "max_range_m",
         "min_range_m", "range_accuracy_m", "detection_reflectivity", "detection_range_m",
         "vertical_fov_deg", "horizontal_resolution_deg", "beam_divergence_rad",
         *_WAVEFORM_UNKNOWN, "detection_probability", "detection_ambient", "accuracy_snr",
         "auto_power"),
        revision="Pandar64", beam_divergence_rad=3e-3, tx_rx_baseline_m=0.04,
        exit_aperture_m=0.01, detection_probability=0.5, detection_ambient="unstated",
        accuracy_snr=((ASSUMED_REFERENCE_SNR, 0.02),), return_modes=("strongest", "last", "dual"),
        intensity_kind="reflectance", auto_power=False, **_waveform_defaults(vfov, 64))


_RX_APERTURE_UNPUBLISHED = ("not published: 0 = the receiver aperture is taken equal to the exit "
                            "aperture (the overlap then starts later than a real sensor's)")


def _with_rx_aperture_source(p: SensorPreset) -> SensorPreset:
    if "receiver_aperture_m" not in p.sources:
        p.sources["receiver_aperture_m"] = _RX_APERTURE_UNPUBLISHED
    return p


_FAMILY_GEOMETRY = ("assumed as the HDL-64E's fitted receiver geometry (same maker and design; "
                    "not published for this model): ")


def _velodyne_family(p: SensorPreset) -> SensorPreset:
    for key in ("tx_rx_baseline_m", "receiver_fov_rad", "receiver_aperture_m"):
        p.sources[key] = _FAMILY_GEOMETRY + f"{getattr(p, key):g} ({_HDL64_FIT})"
    return p


SENSOR_PRESETS: dict[str, SensorPreset] = {p.name: _with_rx_aperture_source(p) for p in (
    _hdl64(), _hdl64_s3d(), _velodyne_family(_hdl32()), _velodyne_family(_vlp16()),
    _velodyne_family(_vlp32c()), _os1_rev06(64), _os1_rev06(128),
    _os1_gen1(64), _os1_gen1(128), _pandar64())}

_ALIASES = {"hdl-64e": "hdl64", "hdl64e": "hdl64", "kitti": "hdl64",
            "hdl-64e-s3d": "hdl64-s3d", "hdl64e-s3d": "hdl64-s3d", "hdl64s3d": "hdl64-s3d",
            "stf": "hdl64-s3d", "seeingthroughfog": "hdl64-s3d", "dense": "hdl64-s3d",
            "hdl-32e": "hdl32", "hdl32e": "hdl32", "nuscenes": "hdl32", "vlp-16": "vlp16",
            "vlp-32c": "vlp32c",
            "os1_64": "os1-64", "os164": "os1-64", "os1-64-rev6": "os1-64", "os1-64-rev06": "os1-64",
            "os1_128": "os1-128", "os1128": "os1-128", "os1-128-rev6": "os1-128",
            "os1-128-rev06": "os1-128", "os1_64_gen1": "os1-64-gen1", "os1_128_gen1": "os1-128-gen1",
            "pandar-64": "pandar64", "hesai64": "pandar64", "pandaset": "pandar64"}


def get_sensor(sensor: str | SensorPreset) -> SensorPreset:
    """Look up a preset by name (case-insensitive; aliases such as ``'HDL-64E'`` accepted)."""
    if isinstance(sensor, SensorPreset):
        return sensor
    key = str(sensor).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in SENSOR_PRESETS:
        raise FogsimInputError(f"sensor={sensor!r}: expected one of "
                               f"{', '.join(sorted(SENSOR_PRESETS))} (aliases: "
                               f"{', '.join(sorted(_ALIASES))}) or a SensorPreset")
    return SENSOR_PRESETS[key]
