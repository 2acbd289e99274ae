r"""Fog on LiDAR point clouds: the physical mode (default) and the reference mode.

:func:`fog_points` is the public entry point. One :class:`fogsim.physics.Fog` drives it, the same
object that drives the camera fog; the LiDAR sees the fog's extinction at the sensor's wavelength,
:math:`\alpha = \sigma_t(\lambda_{sensor})` (``docs/physics.md#wavelength-dependence-angstrom-law``: grey for advection fog), and
the backscatter :math:`\beta = k\,\alpha/\ln 20` (Rasshofer 2011, ``Fog.backscatter_k``), derived at
call time (no stale beta).

Physical mode (``docs/reference_algorithms.md#physical-mode-design``)
---------------------------------------------------------
Received power is expressed in *normalised units*: a Lambertian target of normalised
reflectivity :math:`\rho` (the input intensity on [0, 1]) at range :math:`r` in clear air returns
:math:`S = \rho / r^2` (1/m^2). With the Jacobian :math:`2/c` of the hard-target delta included,
hard and soft returns share this scale (``docs/reference_algorithms.md#physical-mode-design``, item 5):

* hard return in fog :math:`S_h = S_{clear}\,e^{-2\alpha r}`, with
  :math:`S_{clear} = \max(\rho/r^2,\ s_{min} S_{floor})` (a recorded point was detected in clear
  air, with at least ``clear_snr_min`` times the floor);
* soft (fog) return :math:`S_{fog} = g\,\pi\,(c/2)\,\beta\,f_{max}(\alpha, \tau_H, R_1, R_2)`, with
  :math:`f_{max}` the peak of the full-pulse soft-return integral
  (:func:`fogsim.lidar.pulse.soft_return_peak`) and :math:`g` the calibration ``soft_gain``;
  it depends on the sensor and the fog only, not on the replaced target;
* noise floor :math:`S_{floor} = \rho_{det}/r_{det}^2` from the datasheet detection range.

Per point (``return_mode='strongest'``): a **fog return** if the fog echo is separable from the
target (:math:`r - R_{fog} > c\tau_H/2`), detectable (:math:`S_{fog} \ge S_{floor}`) and wins
(:math:`S_{fog} > S_h`, or the hard echo is below the floor); otherwise **attenuated** if
:math:`S_h \ge S_{floor}`; otherwise **lost**. ``'last'`` keeps any detectable hard echo.
Fog returns sit at the soft-return peak :math:`R_{fog}` in the peak-referenced convention
(``range_convention='peak'``, raw time of flight minus :math:`c\tau_H/2`) or the reference's raw
convention (``'raw'``). Their intensity is the range-compensated :math:`S_{fog} R_{fog}^2`.

Range noise (only with an explicit ``rng``): Gaussian with
:math:`\sigma = \Delta R/\sqrt{2\,\mathrm{SNR}}` (LISA's SNR model, :math:`\Delta R` the datasheet
accuracy, SNR = S/S_floor); for hard points only the *extra* variance the fog adds
(:math:`\sigma^2_{fog} - \sigma^2_{clear}`), so zero fog is the identity. Draws are truncated to
:math:`\pm 3\sigma`; a hard point's range is clamped to ``[min(min_range_m, r), max(max_range_m,
r)]`` (a point recorded outside the nominal range stays there, as in the waveform mode) and a fog
return's to ``[min_range_m, max_range_m]``: bounded, never behind the sensor. Integer clouds are
computed in float and rounded to the nearest integer.

The ``soft_gain`` default (0.07) is a calibration, **unverified** against real fog: set for an
onset of detectable fog returns of an HDL-64E near MOR 150 m with a 20 ns pulse; with the
presets' 4 ns pulse the onset is near MOR 81 m (``hdl64``, ``hdl32``, ``vlp16``; docs/lidar.md).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import as_generator, real_scalar
from fogsim.lidar.intensity import resolve_scale, to_unit
from fogsim.lidar.pulse import SPEED_OF_LIGHT_M_PER_S, soft_return, soft_return_peak
from fogsim.lidar.reference import HAHNER_STALE_BETA, hahner_beta, simulate_fog_reference
from fogsim.lidar.sensors import SensorPreset, get_sensor
from fogsim.physics.fog import Fog, lidar_backscatter_per_m_sr

#: Per-point labels.
LABEL_UNCHANGED = 0
LABEL_ATTENUATED = 1
LABEL_FOG = 2
LABEL_LOST = 3
LABEL_NAMES = {LABEL_UNCHANGED: "unchanged", LABEL_ATTENUATED: "attenuated",
               LABEL_FOG: "fog return", LABEL_LOST: "lost"}

#: Default calibration of the soft return (see module docstring; unverified).
from fogsim.lidar.config import DEFAULT_SOFT_GAIN, LidarFogConfig, get_lidar_config  # noqa: E402
#: Points closer than this are invalid returns (e.g. nuScenes' point at 1e-5 m): passed through.
MIN_VALID_RANGE_M = 1e-3


@dataclass(frozen=True)
class LidarFogResult:
    """Output of :func:`fog_points`.

    Attributes
    ----------
    points : ndarray (M, F)
        Fogged cloud, the input's dtype and columns (physical mode); M = N unless lost points were
        dropped. Reference mode returns float64, like the reference.
    labels : ndarray uint8 (N,)
        Per *input* point: 0 unchanged, 1 attenuated, 2 fog return, 3 lost.
    kept : ndarray bool (N,)
        Input rows present in ``points`` (in order).
    info : dict
        alpha_per_m, beta_back_per_m_sr, fog_range_m, fog_intensity, noise_floor, counts, ...
    """

    points: np.ndarray
    labels: np.ndarray
    kept: np.ndarray
    info: dict = field(default_factory=dict)
    source_rows: np.ndarray | None = None
    return_index: np.ndarray | None = None
    row_labels: np.ndarray | None = None

    @property
    def labels_out(self) -> np.ndarray:
        """Labels of the rows of :attr:`points`."""
        if self.row_labels is not None:
            return self.row_labels
        return self.labels[self.kept]

    @property
    def rows_source(self) -> np.ndarray:
        """Input row of every output row (a dual-return cloud has up to two rows per beam)."""
        if self.source_rows is not None:
            return self.source_rows
        return np.flatnonzero(self.kept)

    @property
    def fog_mask(self) -> np.ndarray:
        """Input rows that became fog returns."""
        return self.labels == LABEL_FOG

    def counts(self) -> dict[str, int]:
        """Number of points per label name."""
        bc = np.bincount(self.labels, minlength=4)
        return {LABEL_NAMES[k]: int(bc[k]) for k in range(4)}


#: A cloud is refused as "not in the sensor frame" when fewer than FAR_FRACTION of its points lie
#: within FAR_RANGE_M of the sensor origin (the 1st percentile of the point ranges is beyond 1 km):
#: a LiDAR sees nothing that far, so such coordinates are georeferenced (UTM LAS, map frames).
FAR_RANGE_M = 1000.0
FAR_FRACTION = 0.01
#: Points with a coordinate beyond this (1e9 m, a million km) are refused: no LiDAR measures them
#: (a sentinel or corrupt value), and their ranges overflowed the kernels (r^2 beyond 1e154 m put
#: the fog return at the sensor; the waveform's bin index beyond 5e18 m overflowed int64).
MAX_COORDINATE_M = 1e9
_BASE_COLUMNS = ("x", "y", "z", "intensity")


def _validate_points(points: object, name: str = "points") -> np.ndarray:
    """Shape, dtype and finiteness of a cloud; returns a native-endian C-contiguous array.

    float16/float32 become float32, wider floats float64; integers keep their kind in native byte
    order; complex, bool, object, string and structured arrays are refused. NaN/inf in any column
    is refused, whatever the intensity scale.
    """
    try:
        arr = np.asarray(points)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise FogsimInputError(f"{name}: expected an (N, F) numeric array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] < 4:
        raise FogsimInputError(f"{name}: expected an (N, F) array with F >= 4 columns "
                               f"(x, y, z, intensity, ...), got shape {arr.shape}")
    if arr.dtype.fields is not None or arr.dtype.kind not in "fiu":
        raise FogsimInputError(f"{name}: expected a real float or integer array, got dtype "
                               f"{arr.dtype} (complex, bool, object, string and structured arrays "
                               "are not point clouds)")
    if arr.dtype.kind == "f":
        target = np.dtype(np.float32 if arr.dtype.itemsize <= 4 else np.float64)
    else:
        target = arr.dtype.newbyteorder("=")
    arr = np.ascontiguousarray(arr, dtype=target)
    if arr.dtype.kind == "f" and arr.shape[0]:
        finite = np.isfinite(arr)
        if not finite.all():
            bad = (~finite).sum(axis=0)
            where = ", ".join(
                f"column {k} ({_BASE_COLUMNS[k]}): {int(c)}" if k < 4 else f"column {k}: {int(c)}"
                for k, c in enumerate(bad) if c)
            raise FogsimInputError(f"{name}: NaN/inf values in {where}; expected finite values in "
                                   "every column (drop those points first)")
    return arr


def _validate_origin(origin: object) -> np.ndarray | None:
    if origin is None:
        return None
    try:
        o = np.asarray(origin, dtype=np.float64)
    except (TypeError, ValueError):
        o = np.zeros(0)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise FogsimInputError(f"sensor_origin_m={origin!r}: expected three finite numbers "
                               "(x, y, z), the sensor position in metres in the cloud's frame")
    return o


def _check_sensor_frame(arr: np.ndarray, origin: np.ndarray | None, name: str = "points") -> None:
    """Refuse clouds far from the sensor origin (see :data:`FAR_RANGE_M`); ``arr`` is finite."""
    n = arr.shape[0]
    if n == 0:
        return
    bound = max(-float(arr.min()), float(arr.max()))  # flat reductions: cheap shortcut
    if bound <= FAR_RANGE_M / math.sqrt(3.0):
        return
    xyz = arr[:, :3] if arr.dtype.kind == "f" else arr[:, :3].astype(np.float64)
    top = max(-float(xyz.min()), float(xyz.max()))  # x, y, z only: other columns may be times
    if top > MAX_COORDINATE_M:
        bad = int(np.count_nonzero((np.abs(xyz) > MAX_COORDINATE_M).any(axis=1)))
        raise FogsimInputError(f"{name}: {bad} point(s) with a coordinate beyond {MAX_COORDINATE_M:g} m "
                               f"(largest |x|, |y|, |z|: {top:.4g} m); expected metric coordinates (a "
                               "no-return sentinel or corrupt values? drop those points first)")
    with np.errstate(over="ignore", invalid="ignore"):
        r2 = np.einsum("ij,ij->i", xyz, xyz)  # float32 overflow gives inf: far, as it should
    near = int(np.count_nonzero(r2 <= FAR_RANGE_M ** 2))
    if near >= FAR_FRACTION * n:
        return
    xyz64 = arr[:, :3].astype(np.float64)  # float64: a float32 square overflows to inf -> nan
    p1_km = float(np.sqrt(np.percentile(np.einsum("ij,ij->i", xyz64, xyz64),
                                        100 * FAR_FRACTION))) / 1000.0
    frame = ("the sensor origin" if origin is None else
             f"sensor_origin_m=({', '.join(f'{v:.6g}' for v in origin)})")
    raise FogsimInputError(
        f"{name}: only {near} of {n} points lie within {FAR_RANGE_M:g} m of {frame} (1st "
        f"percentile of the ranges {p1_km:.4g} km); expected coordinates in the sensor frame. "
        "Georeferenced cloud (e.g. a UTM LAS)? Pass the sensor position in the cloud's frame: "
        "sensor_origin_m=(x, y, z) (CLI: --sensor-origin X,Y,Z)")


def _as_fog(fog: Fog | float) -> Fog:
    if isinstance(fog, Fog):
        return fog
    if isinstance(fog, dict):
        from fogsim.physics.medium import medium_from_dict

        return _as_fog(medium_from_dict(fog))
    if isinstance(fog, (int, float, np.floating, np.integer)) and not isinstance(fog, bool):
        if math.isnan(fog) or fog == -math.inf:
            what = "NaN" if math.isnan(fog) else "-inf"
            raise FogsimInputError(f"fog={fog!r}: {what} is not a MOR (only +inf means clear air); "
                                   "pass a fogsim.Fog (Fog.from_mor(50), Fog.clear())")

        warnings.warn(f"fog_points(points, {fog!r}): a bare number as the fog is deprecated (it "
                      "meant a MOR here but a beta elsewhere) and will be refused in fogsim 0.3; "
                      f"pass fogsim.Fog.from_mor({fog!r}) or Fog.from_beta(...)",
                      FutureWarning, stacklevel=3)
        return Fog.from_mor(float(fog)) if math.isfinite(fog) else Fog.clear()
    from fogsim.physics.medium import FogMedium

    if isinstance(fog, FogMedium):
        return fog
    raise FogsimInputError(f"fog={fog!r}: expected a fogsim.Fog or another FogMedium "
                           "(Fog.from_mor(50), ExponentialHeightFog, FogField)")


def _reference_fog(medium) -> Fog:
    """The homogeneous fog a medium is stated with (itself, a height fog's ground level, a
    field's reference density): albedo, backscatter constant and the record's density."""
    if isinstance(medium, Fog):
        return medium
    for attr in ("ground_fog", None):
        if attr and hasattr(medium, attr):
            return getattr(medium, attr)()
    f = getattr(medium, "fog", None)
    if isinstance(f, Fog):
        return f
    raise FogsimInputError(f"fog={type(medium).__name__}: a medium without a reference Fog")


def _sensor_to_world(pose) -> np.ndarray:
    if pose is None:
        return np.eye(4)
    expected = ("expected a finite 4x4 sensor-to-medium transform or the sensor position (x, y, z) "
                "in metres")
    try:
        raw = np.asarray(pose)
    except (TypeError, ValueError):  # ragged nested lists
        raw = np.asarray(None)
    if raw.dtype.kind not in "fiu":
        raise FogsimInputError(f"sensor_to_world={pose!r}: {expected}")
    t = raw.astype(np.float64)
    if t.shape not in ((3,), (4, 4)):
        raise FogsimInputError(f"sensor_to_world: {expected}, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise FogsimInputError(f"sensor_to_world: {int((~np.isfinite(t)).sum())} NaN/inf values; "
                               f"{expected}")
    if t.shape == (3,):
        out = np.eye(4)
        out[:3, 3] = t
        return out
    rot = t[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
        raise FogsimInputError("sensor_to_world: the rotation part is not orthonormal")
    return t


def soft_return_strength(alpha_per_m: float, beta_back_per_m_sr: float, sensor: SensorPreset,
                         soft_gain: float = DEFAULT_SOFT_GAIN,
                         range_convention: str = "peak") -> tuple[float, float]:
    r"""Fog-return range and received power in normalised units.

    :math:`S_{fog} = g\,\pi\,(c/2)\,\beta\,f_{max}` and :math:`R_{fog}` the peak range
    (Rasshofer 2011 soft target with the hard-target Jacobian, ``docs/reference_algorithms.md#pulse-model`` and ``#physical-mode-design`` item 5).

    Range gate: the receiver reports nothing closer than ``sensor.min_range_m`` (R_min). When
    the peak range (in ``range_convention``) lies inside it, the gated waveform's maximum is at
    the gate, because the soft return f(R) is unimodal and decreasing beyond its peak:
    :math:`R_{fog} = R_{min}` and :math:`S_{fog} = g\,\pi\,(c/2)\,\beta\,f(R_{min} + \delta)`,
    with :math:`\delta = c\tau_H/2` in the peak-referenced convention (the raw time-of-flight
    range of a reported R_min) and 0 in the raw convention.

    Returns
    -------
    fog_range_m, fog_power_per_m2 : float

    Raises
    ------
    FogsimInputError
        ``alpha_per_m`` or ``beta_back_per_m_sr`` not a finite number >= 0, ``soft_gain`` not a
        finite number >= 0, ``range_convention`` not 'peak' or 'raw', ``sensor`` not a preset.
    """
    alpha = real_scalar(alpha_per_m, "alpha_per_m", lo=0.0, expected="a finite extinction >= 0 in 1/m")
    beta = real_scalar(beta_back_per_m_sr, "beta_back_per_m_sr", lo=0.0,
                       expected="a finite backscatter >= 0 in 1/(m sr)")
    soft_gain = real_scalar(soft_gain, "soft_gain", lo=0.0)
    if range_convention not in ("peak", "raw"):
        raise FogsimInputError(f"range_convention={range_convention!r}: expected 'peak' or 'raw'")
    sensor = get_sensor(sensor)
    peak = soft_return_peak(alpha, sensor.tau_h_s, sensor.crossover_r1_m, sensor.crossover_r2_m)
    k = soft_gain * math.pi * (SPEED_OF_LIGHT_M_PER_S / 2.0) * beta
    peak_conv = range_convention == "peak"
    shift_m = SPEED_OF_LIGHT_M_PER_S * sensor.tau_h_s / 2.0 if peak_conv else 0.0
    r = peak.shifted_range_m if peak_conv else peak.range_m
    if r >= sensor.min_range_m:
        return r, k * peak.integral_s_per_m2
    # the peak is inside the minimum range: the gated waveform's maximum is at the gate
    gate_raw_m = sensor.min_range_m + shift_m
    f_gate = float(soft_return(np.float64(gate_raw_m), alpha, sensor.tau_h_s,
                               sensor.crossover_r1_m, sensor.crossover_r2_m))
    return float(sensor.min_range_m), k * f_gate


def fog_points(points: np.ndarray, fog: Fog | float, sensor: str | SensorPreset = "hdl64",
               config: LidarFogConfig | str | None = None, *, intensity_scale: str = "auto",
               rng: np.random.Generator | int | None = None,
               sensor_origin_m: tuple[float, float, float] | None = None,
               sensor_to_world: np.ndarray | None = None,
               mode: str | None = None, return_mode: str | None = None, lost: str | None = None,
               range_convention: str | None = None, soft_gain: float | None = None,
               clear_snr_min: float | None = None, reference_beta: str | None = None,
               reference_noise_m: float | None = None, reference_noise_variant: str | None = None,
               reference_gain: bool | None = None, field_beams: str | None = None) -> LidarFogResult:
    """Add fog to a LiDAR point cloud.

    Parameters
    ----------
    points : ndarray (N, F), F >= 4
        Columns x, y, z (metres, sensor frame unless ``sensor_origin_m`` is given), intensity,
        then any extra columns (kept). Float or integer, any byte order or memory layout
        (float16 is computed and returned as float32, wider floats as float64). Every value must
        be finite. An integer cloud keeps its dtype (physical and waveform modes): its intensity
        scale must fit it (a uint8 cloud declared ``'uint16'`` is refused: fog returns as bright
        as the scale would not fit) and every written value is rounded and clipped to the dtype.
        A cloud with fewer than 1 % of its points within 1 km of the sensor (1st percentile of
        the ranges beyond 1 km, :data:`FAR_RANGE_M`) is refused: it is not in the sensor frame
        (e.g. a georeferenced LAS); give ``sensor_origin_m``.
    fog : FogMedium
        The fog: a :class:`~fogsim.physics.Fog` (``Fog.from_mor(50)``), a heterogeneous medium
        (height fog, a 3-D field; physical mode, see ``sensor_to_world``), or a ``stated()`` dict.
        A bare number (meaning a MOR in metres; ``inf`` clear air, NaN and ``-inf`` refused) is
        deprecated.
    sensor : str or SensorPreset
        Preset name (``hdl64``, ``hdl32``, ``vlp16``, ``vlp32c``, ``os1-64``, ``os1-128``,
        ``pandar64``) or a preset.
    config : LidarFogConfig or str, optional
        The recipe (:mod:`fogsim.lidar.config`): :data:`~fogsim.lidar.config.LIDAR_PHYSICAL`
        (default) or :data:`~fogsim.lidar.config.HAHNER_2021` (or their names). The keyword
        options below override its fields.
    mode : {'physical', 'waveform', 'reference'}
        ``'physical'``: the closed form (fast; deterministic fog return at the soft-return peak).
        ``'waveform'``: the received-signal model (:data:`~fogsim.lidar.config.LIDAR_WAVEFORM`,
        :mod:`fogsim.lidar.waveform`): each beam's waveform (hard echo + range-resolved fog
        backscatter + receiver noise) sampled and detected by threshold and peak finding;
        stochastic per beam (``rng``; None means seed 0), gradual onset, clutter spread in range,
        no gain factor. The config's ``threshold_sigma``, ``ambient_lux``,
        ``electrons_at_floor``, ``range_bin_m``, ``auto_power*`` and ``intensity_kind`` options
        apply to it. ``'reference'`` reproduces LiDAR_fog_sim's ``simulate_fog`` (Hahner et al.
        2021).
    intensity_scale : {'unit', 'uint8', 'uint16', 'waymo_tanh', 'auto'}
        Convention of column 3. ``'auto'`` detects it and warns.
    rng : numpy.random.Generator or int, optional
        Source of range noise (an int is a seed >= 0). None: no range noise in physical mode; in
        reference mode None means ``default_rng(42)``, the reference's stream
        (``reference_noise_m=0`` disables its noise); in waveform mode seed 0 (its receiver noise
        is part of the model).
    return_mode : {'strongest', 'last', 'dual'}
        Which echo the sensor reports. ``'dual'`` (waveform mode): the strongest and the last
        echo when they differ, two rows for such a beam (``result.source_rows`` gives each row's
        input row, ``result.return_index`` 0 or 1).
    lost : {'drop', 'keep'}
        Drop lost points, or keep them at their position with intensity 0 (label 3).
    range_convention : {'peak', 'raw'}
        Fog-return range convention (peak-referenced default; ``'raw'`` as the reference).
    soft_gain : float
        Calibration of the soft return (unverified default, see module docstring).
    clear_snr_min : float
        SNR every recorded point is assumed to have had in clear air.
    reference_beta : {'corrected', 'stale'}
        Reference mode: beta = 0.046/MOR at call time (viewer) or the batch script's stale value.
    reference_noise_m, reference_noise_variant, reference_gain
        Reference mode: noise amplitude in m (finite, 0 disables, at most
        :data:`~fogsim.lidar.config.REFERENCE_NOISE_MAX_M` = 1000 m), variant v1-v4, max-based
        gain (a bool; a cloud whose fogged intensities are all 0 needs ``reference_gain=False``).
    sensor_to_world : (4, 4) or (3,) array, optional
        For a heterogeneous medium (:class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`,
        a 3-D fog field): the sensor-to-medium transform (the LiDAR's extrinsics in the fog's
        world frame, z up), or just the sensor position (finite numbers, metres; anything else
        is refused); default identity (the sensor at the
        medium's origin: give the mounting height for ground fog). Each beam is attenuated by
        the optical depth along it, and its fog return comes from the local density near the
        sensor (``docs/heterogeneous.md``).
    field_beams : {'auto', 'exact', 'table'}
        A 3-D fog field (:class:`~fogsim.physics.field.FogField`): the optical depth of every beam
        by the exact integrator, or from the sensor-centred optical-depth table
        (:meth:`FogField.lidar_beams <fogsim.physics.field.FogField.lidar_beams>`, its error
        bound); ``'auto'`` (default) takes the table when it is the faster.
    sensor_origin_m : (x, y, z), optional
        Sensor position in the cloud's frame (georeferenced clouds). The origin is subtracted in
        float64, the cloud fogged in the sensor frame, and the origin added back: the output is in
        the input's frame (and dtype; fogged in float64).

    Returns
    -------
    LidarFogResult
    """
    arr = _validate_points(points)
    origin = _validate_origin(sensor_origin_m)
    medium = _as_fog(fog)
    fog = _reference_fog(medium)
    heterogeneous = not isinstance(medium, Fog)
    pose = _sensor_to_world(sensor_to_world)
    sensor = get_sensor(sensor)
    cfg = get_lidar_config(config)
    if config is None and mode == "reference":
        cfg = get_lidar_config("hahner_2021")
    overrides = {k: v for k, v in (
        ("mode", mode), ("return_mode", return_mode), ("lost", lost),
        ("range_convention", range_convention), ("soft_gain", soft_gain),
        ("clear_snr_min", clear_snr_min), ("reference_beta", reference_beta),
        ("reference_noise_m", reference_noise_m), ("reference_noise_variant", reference_noise_variant),
        ("reference_gain", reference_gain), ("field_beams", field_beams)) if v is not None and getattr(cfg, k) != v}
    cfg = cfg.with_(**overrides)  # validates every option (one-line errors)
    mode, return_mode, lost, range_convention = cfg.mode, cfg.return_mode, cfg.lost, cfg.range_convention
    soft_gain, clear_snr_min = cfg.soft_gain, cfg.clear_snr_min
    rng = as_generator(rng, allow_none=True)  # None stays None: each mode says what it means
    scale = resolve_scale(intensity_scale)
    work = arr
    if origin is not None:
        work = arr.astype(np.float64, copy=True)
        work[:, :3] -= origin
    _check_sensor_frame(work, origin)
    if mode == "reference" and heterogeneous:
        raise FogsimInputError(f"fog={type(medium).__name__}: the reference mode (Hahner et al. "
                               "2021) is homogeneous; heterogeneous media need the physical mode")
    if mode == "reference":
        res = _fog_reference(work, fog, scale, rng, cfg.reference_beta, cfg.reference_noise_m,
                             cfg.reference_noise_variant, cfg.reference_gain)
    elif mode == "waveform":
        res = _fog_waveform(work, fog, sensor, scale, rng, cfg, medium if heterogeneous else None,
                            pose)
    else:
        res = _fog_physical(work, fog, sensor, scale, rng, return_mode, lost, range_convention,
                            soft_gain, clear_snr_min, medium if heterogeneous else None, pose,
                            cfg.field_beams)
    res.info["config"] = cfg.name
    res.info["fog"] = medium.stated()
    if origin is None:
        return res
    out = np.array(res.points, dtype=np.float64, copy=True)
    out[:, :3] += origin
    same = res.labels_out == 0  # unchanged rows keep their coordinates exactly ((x - o) + o is not x)
    out[same, :3] = arr[res.rows_source[same], :3]
    if mode != "reference" and arr.dtype != np.float64:
        if arr.dtype.kind in "iu":  # rounded and kept inside the dtype (nothing wraps)
            info = np.iinfo(arr.dtype)
            out = np.clip(np.rint(out), info.min, info.max)
        out = out.astype(arr.dtype)
    return LidarFogResult(out, res.labels, res.kept,
                          {**res.info, "sensor_origin_m": tuple(float(v) for v in origin)},
                          res.source_rows, res.return_index, res.row_labels)


def _fog_reference(arr, fog, scale, rng, reference_beta, noise_m, variant, gain) -> LidarFogResult:
    n = arr.shape[0]
    unit, scale = to_unit(arr[:, 3], scale)
    if scale == "waymo_tanh":  # the reference is fed the stored tanh values x 255, as released
        unit = np.asarray(arr[:, 3], dtype=np.float64)
    fed = arr.astype(np.float32, copy=True) if arr.dtype != np.float64 else arr.copy()
    if scale != "uint8":
        # as pointcloud_viewer.py: intensity * 255, rounded half to even, in the input precision
        fed[:, 3] = np.round((unit * 255.0).astype(fed.dtype))
    alpha = fog.sigma_t_per_m
    if reference_beta not in ("corrected", "stale"):
        raise FogsimInputError(f"reference_beta={reference_beta!r}: expected 'corrected' or 'stale'")
    beta = HAHNER_STALE_BETA if reference_beta == "stale" else (
        hahner_beta(alpha) if alpha > 0 else 0.0)
    if rng is None and noise_m > 0:
        rng = np.random.default_rng(42)
    if n == 0:
        return LidarFogResult(fed.astype(np.float64), np.zeros(0, np.uint8), np.zeros(0, bool),
                              {"mode": "reference", "alpha_per_m": alpha})
    if alpha == 0:
        out = fed.astype(np.float64)
        return LidarFogResult(out, np.zeros(n, np.uint8), np.ones(n, bool),
                              {"mode": "reference", "alpha_per_m": 0.0, "num_fog": 0})
    out, mask, info = simulate_fog_reference(fed, alpha, beta=beta, noise=noise_m, gain=gain,
                                             noise_variant=variant, rng=rng)
    labels = np.where(mask, LABEL_FOG, np.where(out[:, 3] == fed[:, 3], LABEL_UNCHANGED,
                                                LABEL_ATTENUATED)).astype(np.uint8)
    return LidarFogResult(out, labels, np.ones(n, bool), {
        "mode": "reference", "alpha_per_m": alpha, "beta_back_per_m_sr": beta,
        "num_fog": info.num_fog_responses, "min_fog_response": info.min_fog_response,
        "max_fog_response": info.max_fog_response, "gain_factor": info.gain_factor,
        "intensity_scale_out": "uint8"})


def _field_beams(medium, arr, sensor, sensor_to_world, soft_gain, range_convention, method):
    """_beams_through for a FogField: FogField.lidar_beams (exact or the sensor-centred table),
    then the soft-return table interpolated in one numba kernel (on a uniform grid of extinctions
    when they span less than a factor 2 -- no logarithms --, else on a log grid)."""
    from fogsim.lidar._kernel import soft_return_table_kernel

    lam = sensor.wavelength_nm
    near_m = min(sensor.crossover_r2_m, sensor.max_range_m)
    tau, alpha_near = medium.lidar_beams(arr, sensor_to_world, near_m, wavelength_nm=lam, method=method)
    n = len(tau)
    fog_r, fog_s = np.zeros(n), np.zeros(n)
    hi = float(alpha_near.max(initial=0.0))
    if hi > 0:
        lo = float(alpha_near.min())
        if not lo > 0:
            lo = float(alpha_near[alpha_near > 0].min())
        log_grid = hi > 2.0 * lo
        m = 64 if hi > lo * (1 + 1e-9) else 1
        grid = (np.geomspace if log_grid else np.linspace)(lo, hi, m)
        tab = np.array([soft_return_strength(a, 1.0, sensor, soft_gain, range_convention) for a in grid])
        tab_s = np.log(np.maximum(tab[:, 1], 1e-300)) if log_grid else tab[:, 1]
        x0, x1 = (math.log(lo), math.log(hi)) if log_grid else (lo, hi)
        inv_d = (m - 1) / (x1 - x0) if m > 1 else 0.0
        soft_return_table_kernel(alpha_near, x0, inv_d, log_grid, np.ascontiguousarray(tab[:, 0]),
                                 np.ascontiguousarray(tab_s),
                                 float(lidar_backscatter_per_m_sr(1.0, medium.fog.backscatter_k)), fog_r, fog_s)
    return tau, fog_r, fog_s, alpha_near


def _beams_through(medium, arr, sensor, sensor_to_world, soft_gain, range_convention, method="auto"):
    """Per-beam fog of a heterogeneous medium: the one-way optical depth to every point along its
    beam (the sensor at ``sensor_to_world`` in the medium's frame), and the fog return from the
    local extinction near the sensor (at the full-overlap range R2, where the soft return forms):
    the homogeneous soft-return integral at that extinction, tabulated on a log grid of 64
    extinctions and interpolated (an approximation: the density is taken as constant over the
    first metres of each beam). Returns (tau, fog_r, fog_s, alpha_near) per point."""
    lam = sensor.wavelength_nm
    near_m = min(sensor.crossover_r2_m, sensor.max_range_m)
    from fogsim.physics.field import FogField

    if isinstance(medium, FogField):  # one fused kernel: tau and alpha_near per beam
        return _field_beams(medium, arr, sensor, sensor_to_world, soft_gain, range_convention, method)
    if True:
        xyz = np.asarray(arr[:, :3], dtype=np.float64)
        r = np.sqrt(np.einsum("ij,ij->i", xyz, xyz))
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(r[:, None] > 0, xyz / np.where(r > 0, r, 1.0)[:, None], np.array([1.0, 0, 0]))
        rot, origin = sensor_to_world[:3, :3], sensor_to_world[:3, 3]
        dirs = u @ rot.T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        tau = np.asarray(medium.optical_depth_along(origin, dirs, r, wavelength_nm=lam), np.float64)
        near = origin + dirs * near_m
        alpha_near = np.asarray(medium.extinction_per_m(near, wavelength_nm=lam), np.float64)
        back_near = np.asarray(medium.backscatter_per_m_sr(near, wavelength_nm=lam), np.float64)
    n = len(tau)
    fog_r = np.zeros(n)
    fog_s = np.zeros(n)
    pos = alpha_near > 0
    if pos.any():
        every = bool(pos.all())  # the usual case: no masked copies
        a = alpha_near if every else alpha_near[pos]
        if back_near is None:  # a FogField: the backscatter is linear in the extinction
            back = a * lidar_backscatter_per_m_sr(1.0, medium.fog.backscatter_k)
        else:
            back = back_near if every else back_near[pos]
        lo, hi = float(a.min()), float(a.max())
        grid = np.geomspace(lo, hi, 64) if hi > lo * (1 + 1e-9) else np.array([lo])
        tab = np.array([soft_return_strength(a, 1.0, sensor, soft_gain, range_convention) for a in grid])
        if grid.size == 1:
            fr, fs = np.full(a.size, tab[0, 0]), np.full(a.size, tab[0, 1])
        else:
            la, lg = np.log(a), np.log(grid)
            fr = np.interp(la, lg, tab[:, 0])
            fs = np.exp(np.interp(la, lg, np.log(np.maximum(tab[:, 1], 1e-300))))
        fs *= back  # S_fog is linear in the backscatter
        if every:
            fog_r, fog_s = fr, fs
        else:
            fog_r[pos] = fr
            fog_s[pos] = fs
    return tau, fog_r, fog_s, alpha_near


def _check_intensity_range(i_min: float, i_max: float, scale: str, scale_max: float) -> None:
    """Refuse intensities outside the declared scale; warn on 'uint8' data that looks like [0, 1]."""
    if not (math.isfinite(i_min) and math.isfinite(i_max)) or i_min < 0 or i_max > scale_max:
        raise FogsimInputError(f"points: intensities in [{i_min:g}, {i_max:g}] are outside the "
                               f"declared '{scale}' scale [0, {scale_max:g}]; declare the right "
                               "intensity_scale")
    if scale in ("uint8", "uint16") and 0 < i_max <= 1.0:
        warnings.warn(f"intensity: declared '{scale}' (0..{scale_max:g}) but every value is <= 1; is "
                      "this KITTI-style [0, 1] data (intensity_scale='unit')?", stacklevel=4)


def _check_integer_scale(arr: np.ndarray, scale: str, scale_max: float) -> tuple[float, float]:
    """An integer cloud keeps its dtype: refuse an intensity scale its integers cannot hold (a
    fog return can be as bright as the scale's maximum, which would wrap around); returns the
    dtype's (min, max) the kernels clip every written value to ((-inf, inf) for floats)."""
    if arr.dtype.kind not in "iu":
        return -math.inf, math.inf
    info = np.iinfo(arr.dtype)
    if scale_max > info.max:
        raise FogsimInputError(f"points: intensity_scale '{scale}' reaches {scale_max:g}, beyond "
                               f"the cloud's {arr.dtype} (at most {info.max}); convert the cloud to "
                               "float or a wider integer type, or declare the scale it is stored in")
    return float(info.min), float(info.max)


def _fog_waveform(arr, fog, sensor, scale, rng, cfg, medium=None, sensor_to_world=None) -> LidarFogResult:
    """mode='waveform': validate the intensities, then :mod:`fogsim.lidar.received`."""
    from fogsim.lidar.intensity import INTENSITY_SCALES, detect_scale
    from fogsim.lidar.received import fog_waveform_mode

    n = arr.shape[0]
    if scale == "auto":
        to_unit(arr[:, 3], "auto")  # warns with the detected scale
        scale = detect_scale(np.asarray(arr[:, 3], dtype=np.float64))
    scale_max = INTENSITY_SCALES[scale][0]
    int_lo, int_hi = _check_integer_scale(arr, scale, scale_max)
    if n:
        _check_intensity_range(float(arr[:, 3].min()), float(arr[:, 3].max()), scale, scale_max)
    alpha = float(fog.sigma_t_at(sensor.wavelength_nm))
    base = {"mode": "waveform", "sensor": sensor.name, "intensity_scale": scale,
            "return_mode": cfg.return_mode}
    if n == 0 or (medium is None and alpha == 0.0):
        base.update(alpha_per_m=alpha, num_fog=0, num_lost=0, num_invalid=0)
        return LidarFogResult(arr.copy(), np.zeros(n, np.uint8), np.ones(n, bool), base)
    out, labels, kept, info, src, ret, row_labels = fog_waveform_mode(
        arr, fog, sensor, scale_max, np.issubdtype(arr.dtype, np.integer), rng, cfg, medium,
        sensor_to_world, (int_lo, int_hi), tanh_scale=scale == "waymo_tanh")
    info.update(base)
    if medium is not None:
        info["medium"] = medium.stated()
    n_invalid = info.get("num_invalid", 0)
    if n_invalid:
        warnings.warn(f"points: {n_invalid} points closer than {MIN_VALID_RANGE_M} m are not "
                      "valid returns; passed through unchanged (label 0)", stacklevel=3)
    return LidarFogResult(out, labels, kept, info, src, ret, row_labels)


def _fog_physical(arr, fog, sensor, scale, rng, return_mode, lost, range_convention, soft_gain,
                  clear_snr_min, medium=None, sensor_to_world=None, field_beams="auto") -> LidarFogResult:
    from fogsim.lidar._kernel import physical_kernel
    from fogsim.lidar.intensity import INTENSITY_SCALES, detect_scale

    n = arr.shape[0]
    if scale == "auto":
        to_unit(arr[:, 3], "auto")  # warns with the detected scale
        scale = detect_scale(np.asarray(arr[:, 3], dtype=np.float64))
    scale_max = INTENSITY_SCALES[scale][0]
    int_lo, int_hi = _check_integer_scale(arr, scale, scale_max)
    alpha = float(fog.sigma_t_at(sensor.wavelength_nm))
    beta_back = fog.beta_back_at(sensor.wavelength_nm)
    floor = sensor.noise_floor_per_m2
    info = {"mode": "physical", "sensor": sensor.name, "alpha_per_m": alpha,
            "beta_back_per_m_sr": beta_back, "noise_floor_per_m2": floor,
            "intensity_scale": scale, "return_mode": return_mode}
    empty = np.zeros(0)
    beams = (empty, empty, empty)
    if medium is not None and n:
        tau, fr, fs, a_near = _beams_through(medium, arr, sensor, sensor_to_world, soft_gain,
                                             range_convention, field_beams)
        beams = (tau, fr, fs)
        alpha = float(np.max(a_near, initial=0.0)) if np.any(tau > 0) or np.any(fs > 0) else 0.0
        info.update(medium=medium.stated(), alpha_per_m=math.nan, beta_back_per_m_sr=math.nan,
                    alpha_near_sensor_per_m=[float(a_near.min()), float(a_near.max())],
                    optical_depth_max=float(np.max(tau, initial=0.0)))
    if n == 0 or alpha == 0.0:
        to_unit(arr[:, 3], scale)  # validates the declared scale
        info.update(fog_range_m=math.nan, fog_power_per_m2=0.0, num_fog=0, num_lost=0,
                    num_invalid=0)
        return LidarFogResult(arr.copy(), np.zeros(n, np.uint8), np.ones(n, bool), info)
    if medium is not None:
        fog_r, fog_s, fog_possible = math.nan, math.nan, True  # per beam, in the kernel
    else:
        fog_r, fog_s = soft_return_strength(alpha, beta_back, sensor, soft_gain, range_convention)
        # soft_return_strength gates the fog return at min_range (fog_r >= min_range_m)
        fog_possible = bool(fog_s >= floor and fog_r >= sensor.min_range_m)
    info.update(fog_range_m=fog_r, fog_power_per_m2=fog_s)
    # range noise: counter-based per point, keyed by this seed and the point's own values
    seed = np.uint64(int(rng.integers(0, 2 ** 63)) if rng is not None else 0)
    src = np.ascontiguousarray(arr)
    out = np.empty_like(src)
    labels = np.empty(n, np.uint8)
    n_bad, i_min, i_max, n_fog, n_lost, n_invalid = physical_kernel(
        src, scale_max, scale == "waymo_tanh", bool(np.issubdtype(arr.dtype, np.integer)), int_lo,
        int_hi, alpha, floor, float(clear_snr_min), fog_r, fog_s, fog_possible,
        SPEED_OF_LIGHT_M_PER_S * sensor.tau_h_s / 2.0, return_mode == "strongest",
        MIN_VALID_RANGE_M, rng is not None, seed, sensor.range_accuracy_m, sensor.min_range_m, sensor.max_range_m,
        out, labels, *beams)
    if n_bad:
        raise FogsimInputError(f"points: {n_bad} points with NaN/inf coordinates; expected "
                               "finite x, y, z (drop them first)")
    _check_intensity_range(i_min, i_max, scale, scale_max)
    if lost == "drop" and n_lost:
        keep = labels != LABEL_LOST
        out = out[keep]
    else:
        keep = np.ones(n, bool)
    info.update(num_fog=int(n_fog), num_lost=int(n_lost), num_invalid=int(n_invalid))
    if n_invalid:
        warnings.warn(f"points: {n_invalid} points closer than {MIN_VALID_RANGE_M} m are not "
                      "valid returns; passed through unchanged (label 0)", stacklevel=3)
    return LidarFogResult(out, labels, keep, info)
