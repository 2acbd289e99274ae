r"""Capture scene radiance with a camera: optics -> exposure -> sensor -> ISP.

fogsim composes fog in linear light (scene radiance); this module is the camera that looks at it
(docs/camera.md). The stages are the modules of :mod:`fogsim.camera`:

1. optics (:func:`fogsim.camera.optics.apply_optics`): PSF, defocus, motion blur, veiling glare,
   bloom of saturated lamps, vignetting, lateral chromatic aberration, lens distortion;
2. exposure: the exposure time (and, when it runs out, the ISO) from the scene's log-average
   luminance (Reinhard et al. 2002, :func:`fogsim.render.exposure.log_average_luminance`) so that
   it sits at ``key`` of the sensor's saturation exposure, or given;
3. colour filter: linear sRGB radiance to camera RGB (inverse colour matrix) and raw channel
   response (inverse white balance), then the Bayer mosaic;
4. sensor (:func:`fogsim.camera.sensor.capture_raw`): sensor-plane exposure
   :math:`H = \pi L t T / (4 N^2)` (:func:`~fogsim.camera.sensor.sensor_exposure_lux_s`), photon
   shot noise, dark current, fixed-pattern noise, read and row noise, full well, ADC;
5. ISP (:func:`fogsim.camera.isp.process`): white balance, demosaic, colour matrix, tone curve,
   denoise, sharpening, JPEG.

:func:`capture` runs them; :class:`CameraModel` holds one camera; :data:`CAMERA_PRESETS` has
sourced presets (``ideal`` is a perfect camera: no optics, no noise); :func:`sample_camera` draws
a camera for augmentation (seeded). Radiance is linear RGB (Rec. 709 primaries): absolute
(cd/m^2, the path tracer's output) or relative with ``luminance_scale_cd_m2`` (the luminance of
1.0: unprocessed photos, :func:`fogsim.camera.unprocess.unprocess_to_linear`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fogsim._lazy_jit import LazyKernels
from fogsim.camera.isp import ISPParams, check_float32_range, invert_ccm, process
from fogsim.camera.optics import OpticsParams, _optics
from fogsim.camera.sensor import (
    MAX_EXPOSURE_S,
    MAX_ISO,
    SensorParams,
    capture_raw,
    sensor_exposure_lux_s,
    sensor_preset,
)
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import as_generator, native, real_scalar
from fogsim.recipes import plain_numbers

#: Luminance of relative radiance 1.0 when nothing says otherwise: a white surface in overcast
#: daylight (about 10 klx, white Lambertian: 10,000 / pi cd/m^2), an assumption.
DEFAULT_LUMINANCE_SCALE_CD_M2 = 3000.0
#: Without a stated scale, radiance whose largest value exceeds this (or whose log-average
#: exceeds 1) is taken as absolute cd/m^2: relative radiance lies in [0, 1].
ABSOLUTE_MAX_CD_M2 = 10.0
#: SensorParams' default exposure time: a camera's sensor keeps it (the camera sets the time).
_SENSOR_DEFAULT_EXPOSURE_S = SensorParams.__dataclass_fields__["exposure_s"].default


class RelativeRadianceWarning(UserWarning):
    """:func:`capture` took radiance without a stated scale as relative (x 3000 cd/m^2)."""


@dataclass(frozen=True)
class CameraModel:
    """One camera: lens, sensor, ISP and exposure control.

    Attributes
    ----------
    name : str
    optics : OpticsParams
        The lens effects (defaults: none). Its ``bloom_threshold`` is read relative to the
        luminance of a grey that clips the raw mosaic at the chosen exposure and ISO (1: what
        clips blooms), :func:`bloom_level_cd_m2`.
    sensor : SensorParams or None
        The sensor; None: an ideal sensor (no noise, no quantisation, no clipping below 1). The
        camera sets its ISO and exposure time per frame: its ``iso`` must be None and its
        ``exposure_s`` the default (set ``iso`` and ``exposure`` here instead).
    isp : ISPParams
        The processing from the raw mosaic to sRGB.
    f_number : float
        Aperture (sets the exposure with the exposure time).
    lens_transmittance : float
        Share of the light the lens passes.
    exposure : 'auto' or float
        ``'auto'``: exposure time (then ISO) from the scene, else the exposure time in s.
    iso : float, optional
        The ISO (finite, > 0; below the sensor's base ISO it runs at the base ISO). With
        ``exposure='auto'`` it fixes the gain and the meter chooses the time for it (as
        ``capture(iso=...)``); None: the base ISO, raised by the auto exposure once the time
        reaches ``max_exposure_s``; with a given exposure time, the base ISO.
    key : float
        Auto exposure: the log-average luminance lands at ``key`` of the saturation exposure.
    max_exposure_s : float
        Longest exposure of the auto exposure (a video camera: its frame time).
    max_iso : float
        Highest ISO the auto exposure raises the gain to once the exposure time runs out.
    sources : dict
        Field -> where its value comes from.
    """

    name: str = "custom"
    optics: OpticsParams = field(default_factory=OpticsParams)
    sensor: SensorParams | None = None
    isp: ISPParams = field(default_factory=ISPParams)
    f_number: float = 2.0
    lens_transmittance: float = 0.9
    exposure: Any = "auto"
    iso: float | None = None
    key: float = 0.18
    max_exposure_s: float = 1.0 / 30.0
    max_iso: float = 6400.0
    sources: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for key in ("f_number", "key"):
            real_scalar(getattr(self, key), key, lo=0.0, lo_open=True)
        # the sensor's limits (fogsim.camera.sensor.MAX_EXPOSURE_S, MAX_ISO), for every sensor
        real_scalar(self.max_exposure_s, "max_exposure_s", lo=0.0, lo_open=True, hi=MAX_EXPOSURE_S,
                    expected=f"a finite exposure time in (0, {MAX_EXPOSURE_S:g}] s")
        real_scalar(self.max_iso, "max_iso", lo=0.0, lo_open=True, hi=MAX_ISO,
                    expected=f"a finite ISO in (0, {MAX_ISO:g}]")
        real_scalar(self.lens_transmittance, "lens_transmittance", lo=0.0, hi=1.0, lo_open=True,
                    expected="a share of the light in (0, 1]")
        e = self.exposure
        if not (isinstance(e, str) and e == "auto"):
            real_scalar(e, "exposure", lo=0.0, lo_open=True, hi=MAX_EXPOSURE_S,
                        expected=f"'auto' or a finite exposure time in (0, {MAX_EXPOSURE_S:g}] s")
        if self.iso is not None:
            real_scalar(self.iso, "iso", lo=0.0, lo_open=True, hi=MAX_ISO,
                        expected=f"None or a finite ISO in (0, {MAX_ISO:g}]")
        for key, kind in (("optics", OpticsParams), ("isp", ISPParams)):
            if not isinstance(getattr(self, key), kind):
                raise FogsimInputError(f"{key}={getattr(self, key)!r}: expected a {kind.__name__}")
        if self.sensor is not None and not isinstance(self.sensor, SensorParams):
            raise FogsimInputError(f"sensor={self.sensor!r}: expected a SensorParams or None (ideal)")
        if self.sensor is not None:  # the camera sets both per frame: never silently replaced
            if self.sensor.iso is not None:
                raise FogsimInputError(f"sensor.iso={self.sensor.iso:g}: the camera sets the sensor's ISO "
                                       f"per frame; expected sensor.iso=None and CameraModel(iso="
                                       f"{self.sensor.iso:g}) (or capture(iso=...))")
            if self.sensor.exposure_s != _SENSOR_DEFAULT_EXPOSURE_S:
                raise FogsimInputError(f"sensor.exposure_s={self.sensor.exposure_s:g}: the camera sets "
                                       "the exposure time per frame; expected the SensorParams default "
                                       f"and CameraModel(exposure={self.sensor.exposure_s:g}) (or "
                                       "capture(exposure_s=...))")
        plain_numbers(self, ("f_number", "lens_transmittance", "exposure", "iso", "key",
                             "max_exposure_s", "max_iso"))

    def with_(self, **changes: Any) -> CameraModel:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class CaptureResult:
    """What :func:`capture` produced.

    Attributes
    ----------
    srgb : ndarray (H, W, 3) float32 in [0, 1]
        The processed image.
    raw_normalised : ndarray (H, W) float32
        The raw mosaic, 0 = black level, 1 = white level.
    raw_dn : ndarray (H, W) uint16 or None
        Digital numbers (None for the ideal sensor).
    exposure_s, iso : float
        The exposure the camera chose (the ideal camera: the ISO its normalisation to the
        saturation exposure uses, 100 unless given).
    info : dict
        The capture record: ``camera`` (name), ``f_number``, ``luminance_scale_cd_m2``,
        ``exposure_s``, ``iso``; ``clipped_fraction``: the share of the raw sites that clipped
        (charge at the full well, where read noise may leave the DN just below white, or DN at
        the white level; the ideal sensor: raw >= 1); ``signal_electrons_mean`` (real sensors):
        the mean expected photo-electron charge per site, ``min(k H (1 + prnu z), full well)``
        (dark charge and noise excluded; :class:`~fogsim.camera.sensor.SensorResult`).
    """

    srgb: np.ndarray
    raw_normalised: np.ndarray
    raw_dn: np.ndarray | None
    exposure_s: float
    iso: float
    info: dict


def _check_radiance(radiance: Any) -> tuple[np.ndarray, float]:
    a = native(np.asarray(radiance))
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < MIN_CAPTURE_SIZE or a.shape[1] < MIN_CAPTURE_SIZE:
        raise FogsimInputError(f"radiance: expected an (H, W, 3) linear RGB image with H, W >= "
                               f"{MIN_CAPTURE_SIZE} (the camera's Bayer mosaic), got shape {a.shape}")
    if a.dtype.kind != "f":
        raise FogsimInputError(f"radiance: expected linear float radiance, got dtype {a.dtype} "
                               "(an sRGB photo? unprocess it first: "
                               "fogsim.camera.unprocess.unprocess_to_linear)")
    # min and max propagate NaN and show +-inf: two reductions, no boolean temporaries
    lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 0.0)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0:
        raise FogsimInputError("radiance: expected finite values >= 0")
    check_float32_range(hi, "radiance")
    a = a.astype(np.float32, copy=False)
    return np.ascontiguousarray(a), hi


#: Smallest image a camera captures: the Bayer mosaic and its demosaic need 4x4 pixels.
MIN_CAPTURE_SIZE = 4


kernels = LazyKernels(globals())


@kernels.register(error_model="numpy")
def _response_kernel(r, g, b, m, tile, out):  # pragma: no cover - numba
    """``out[y, x] = max(0, m[c] . (r, g, b)[y, x])`` with ``c = tile[y % 2, x % 2]`` (float32) on
    three (H, W) channel planes (or the strided channel views of one (H, W, 3) image). Returns
    the number of sites whose value is not finite in float32 (NaN or an overflow: the caller
    refuses them; ``max`` alone would have turned a NaN into black)."""
    h, w = out.shape
    top = np.float32(np.finfo(np.float32).max)
    bad = 0
    for y in range(h):
        ca = tile[y % 2, 0]
        cb = tile[y % 2, 1]
        a0, a1, a2 = np.float32(m[ca, 0]), np.float32(m[ca, 1]), np.float32(m[ca, 2])
        b0, b1, b2 = np.float32(m[cb, 0]), np.float32(m[cb, 1]), np.float32(m[cb, 2])
        rr, gg, bb = r[y], g[y], b[y]
        dst = out[y]
        for x in range(w):
            if x % 2 == 0:
                v = rr[x] * a0 + gg[x] * a1 + bb[x] * a2
            else:
                v = rr[x] * b0 + gg[x] * b1 + bb[x] * b2
            if not abs(v) <= top:
                bad += 1
            dst[x] = max(np.float32(0.0), v)
    return bad


def _response_matrix(isp: ISPParams) -> np.ndarray:
    """(3, 3) float64: linear sRGB -> the raw response of each colour (inverse colour matrix, then
    inverse white balance)."""
    return invert_ccm(np.asarray(isp.ccm_cam_to_srgb, np.float64)) / \
        np.asarray(isp.wb_gains_rgb, np.float64)[:, None]


def _camera_response(radiance_cd_m2: np.ndarray | tuple[np.ndarray, ...], isp: ISPParams,
                     scale: float = 1.0) -> tuple[np.ndarray, int]:
    """Linear sRGB radiance -> the raw response of each Bayer site (the inverse of the ISP's
    colour matrix and white balance, no clipping), in the radiance's units times ``scale``
    (the sensor-plane exposure per cd/m^2, folded into the matrix): each site computes
    only its own colour's row of the inverse matrix (the same numbers as ``mosaic(apply_ccm(...)
    / wb)``, a quarter of the work), in one compiled pass. ``radiance_cd_m2`` is (H, W, 3) or
    its three (H, W) planes. Returns the response and the number of its sites that are not
    finite in float32."""
    from fogsim.camera.isp import bayer_channel_tile

    m = _response_matrix(isp) * float(scale)
    tile = np.ascontiguousarray(bayer_channel_tile(isp.bayer_pattern), dtype=np.int64)
    m32 = np.ascontiguousarray(m, np.float32)
    kernels.compile()
    if isinstance(radiance_cd_m2, tuple):
        r, g, b = (np.ascontiguousarray(c, dtype=np.float32) for c in radiance_cd_m2)
    else:
        rad = np.ascontiguousarray(radiance_cd_m2, dtype=np.float32)
        r, g, b = rad[..., 0], rad[..., 1], rad[..., 2]
    out = np.empty(r.shape, np.float32)
    bad = _response_kernel(r, g, b, m32, tile, out)
    return out, int(bad)


def auto_exposure_s(radiance_cd_m2: np.ndarray, camera: CameraModel) -> tuple[float, float]:
    r"""Exposure time and ISO of the auto exposure.

    The log-average luminance :math:`\bar L` (Reinhard et al. 2002, between the 1st and 99th
    percentile) is placed at ``key`` of the saturation exposure :math:`H_{sat} = 78/S`
    (ISO 12232): :math:`t = k\,H_{sat} / (\pi \bar L T / (4N^2))`; beyond ``max_exposure_s`` the
    ISO rises (up to ``max_iso``) and past that the image is dark.
    """
    return _auto_exposure(_meter(radiance_cd_m2, 1.0), camera)


def _meter(radiance: np.ndarray, scale: float) -> float:
    """The log-average luminance of ``radiance * scale`` over every 4th pixel in each direction
    (the meter's estimate; 1/16 the work) when both sides are >= 64 px, else over all pixels."""
    from fogsim.render.exposure import log_average_luminance

    sub = radiance[::4, ::4] if min(radiance.shape[:2]) >= 64 else radiance
    return log_average_luminance(sub * np.float32(scale) if scale != 1.0 else sub)


def _auto_exposure(lavg: float, camera: CameraModel, iso: float | None = None) -> tuple[float, float]:
    """:func:`auto_exposure_s` from the metered log-average luminance ``lavg`` (cd/m^2); with
    ``iso`` given, the time for that ISO (its H_sat = 78 / S), at most ``max_exposure_s``."""
    sensor = camera.sensor
    lavg = max(lavg, 1e-9)
    per_s = float(sensor_exposure_lux_s(lavg, 1.0, camera.f_number, camera.lens_transmittance))
    base = sensor.base_iso if sensor is not None else 100.0
    if iso is not None:
        s = max(float(iso), base) if sensor is not None else float(iso)
        return min(camera.key * (78.0 / s) / per_s, camera.max_exposure_s), s
    h_sat = 78.0 / base
    t = camera.key * h_sat / per_s
    if t <= camera.max_exposure_s:
        return t, base
    iso = min(base * t / camera.max_exposure_s, max(camera.max_iso, base))
    return camera.max_exposure_s, iso


#: Largest finite float32 (the camera's working type).
_F32_MAX = float(np.finfo(np.float32).max)


def check_luminance_range(rad_max: float, scale: float, dtype: Any = np.float32) -> None:
    """Refuse radiance whose luminance ``rad_max * scale`` (cd/m^2) ``dtype`` (the camera's working
    type) cannot hold (the meter and the lens would see inf), naming ``luminance_scale_cd_m2``."""
    top = float(np.finfo(dtype).max)
    lum = rad_max * scale
    if lum > top:
        raise FogsimInputError(f"radiance x luminance_scale_cd_m2: luminances up to {lum:.3g} cd/m^2 "
                               f"(radiance up to {rad_max:.3g} x {scale:.3g}) exceed "
                               f"{np.dtype(dtype).name} (at most {top:.3g}); expected a lower "
                               "luminance_scale_cd_m2")


def bloom_level_cd_m2(camera: CameraModel, exposure_s: float, iso: float) -> float:
    r"""The luminance (cd/m^2) of a grey that clips the raw mosaic at ``exposure_s`` and ``iso``:
    what ``optics.bloom_threshold = 1`` means.

    The sensor saturates at :math:`H_{sat} = 78 / S` lux-s (ISO 12232; the ideal sensor is
    normalised to it); a grey of luminance :math:`L` gives site colour :math:`c` the raw response
    :math:`L\,\sum_j R_{cj}` (:math:`R` the inverse colour matrix and white balance, whose row sums
    are :math:`1/g_c` for a colour matrix with rows summing to 1), so the first site clips at

    .. math:: L_{sat} = rac{78 / S}{(\pi t T / 4 N^2)\ \max_c \sum_j R_{cj}}

    (with the default ISP: the luminance that saturates; with white-balance gains ``g``:
    ``min(g)`` times it, where the least amplified channel clips).
    """
    per_cd_m2 = float(sensor_exposure_lux_s(1.0, exposure_s, camera.f_number, camera.lens_transmittance))
    most = float(_response_matrix(camera.isp).sum(1).max())
    return (78.0 / float(iso)) / per_cd_m2 / most


def check_exposure_range(rad_max: float, scale: float, t: float, h_per_cd_m2: float,
                         camera: CameraModel, gain: float = 1.0) -> None:
    """Refuse an exposure whose sensor-plane exposure (times ``gain``: the ideal sensor's
    normalisation) float32 cannot hold: at most ``rad_max * scale`` cd/m^2 times ``h_per_cd_m2``
    (lux-s per cd/m^2 at the exposure ``t``) times the largest row sum of the colour filter."""
    bound = rad_max * scale * h_per_cd_m2 * gain * float(np.abs(_response_matrix(camera.isp)).sum(1).max())
    if bound > _F32_MAX:
        raise FogsimInputError(f"exposure_s={t:.3g}: the sensor-plane exposure of luminances up to "
                               f"{rad_max * scale:.3g} cd/m^2 (radiance x luminance_scale_cd_m2) over "
                               f"{t:.3g} s exceeds float32 ({bound:.3g} > {_F32_MAX:.3g}); expected a "
                               "shorter exposure_s or a lower luminance_scale_cd_m2")


#: Longest exposure the angular-velocity motion blur takes (OpticsParams.exposure_s's limit).
MAX_SHAKE_EXPOSURE_S = 60.0


def frame_optics(optics: OpticsParams, exposure_s: float) -> OpticsParams:
    """``optics`` for a frame exposed ``exposure_s`` seconds: a camera turning at
    ``optics.angular_velocity_rad_s`` blurs over the frame's exposure, so that exposure replaces
    ``optics.exposure_s`` (which only :func:`~fogsim.camera.optics.apply_optics` alone reads);
    ``optics`` itself when the camera does not turn."""
    if not any(optics.angular_velocity_rad_s):
        return optics
    t = float(exposure_s)
    if t > MAX_SHAKE_EXPOSURE_S:
        raise FogsimInputError(f"exposure_s={t:.3g}: the motion blur of optics.angular_velocity_rad_s "
                               f"takes exposures up to {MAX_SHAKE_EXPOSURE_S:g} s; expected a shorter "
                               "exposure or no angular velocity")
    return dataclasses.replace(optics, exposure_s=t)


def capture(radiance: Any, camera: CameraModel | str = "ideal",
            rng: np.random.Generator | int | None = None, *,
            luminance_scale_cd_m2: float | None = None, intrinsics=None, depth_m=None,
            exposure_s: float | None = None, iso: float | None = None) -> CaptureResult:
    """Capture linear scene radiance with ``camera`` (module docstring).

    Parameters
    ----------
    radiance : ndarray (H, W, 3) float
        Linear RGB radiance (Rec. 709 primaries); cd/m^2 when ``luminance_scale_cd_m2`` is 1.
    camera : CameraModel or str
        A camera or a name of :data:`CAMERA_PRESETS`.
    rng : numpy.random.Generator or int, optional
        Temporal sensor noise (the fixed pattern comes from the sensor's ``fixed_pattern_seed``).
        None: seed 0.
    luminance_scale_cd_m2 : float, optional
        Luminance of radiance 1.0. None: 1 when the image looks absolute (a log-average above 1
        or a value above :data:`ABSOLUTE_MAX_CD_M2`: lamps, sky), else
        :data:`DEFAULT_LUMINANCE_SCALE_CD_M2` (relative radiance of an unprocessed photo), with a
        :class:`RelativeRadianceWarning` (a dark render in cd/m^2 needs the scale 1 stated).
    intrinsics, depth_m : optional
        For vignetting/distortion and depth-dependent defocus (:func:`apply_optics`).
    exposure_s, iso : float, optional
        Override the camera's exposure control (in (0, ``MAX_EXPOSURE_S``] s and (0, ``MAX_ISO``]
        of :mod:`fogsim.camera.sensor`; a bad value is refused in one line).

    A turning camera (``optics.angular_velocity_rad_s``) blurs over the exposure chosen here
    (:func:`frame_optics`). Radiance whose luminance or sensor-plane exposure float32 cannot
    hold, or a response that is not finite after the lens, is refused naming
    ``luminance_scale_cd_m2`` / ``exposure_s`` (never turned into black).
    """
    if isinstance(camera, str):
        camera = camera_preset(camera)
    if not isinstance(camera, CameraModel):
        raise FogsimInputError(f"camera={camera!r}: expected a CameraModel or one of "
                               f"{', '.join(sorted(CAMERA_PRESETS))}")
    rng = as_generator(rng, default_seed=0)  # None: seed 0
    # the checked floats are used from here on (a one-element array reads as its number)
    if luminance_scale_cd_m2 is not None:
        luminance_scale_cd_m2 = real_scalar(luminance_scale_cd_m2, "luminance_scale_cd_m2", lo=0.0,
                                            lo_open=True, expected="a finite luminance (cd/m^2) > 0")
    if exposure_s is not None:
        exposure_s = real_scalar(exposure_s, "exposure_s", lo=0.0, lo_open=True, hi=MAX_EXPOSURE_S,
                                 expected=f"a finite exposure time in (0, {MAX_EXPOSURE_S:g}] s")
    if iso is not None:
        iso = real_scalar(iso, "iso", lo=0.0, lo_open=True, hi=MAX_ISO,
                          expected=f"a finite ISO in (0, {MAX_ISO:g}]")
    rad, rad_max = _check_radiance(radiance)
    if luminance_scale_cd_m2 is None:
        lavg = _meter(rad, 1.0)
        # relative radiance (an unprocessed photo) lies in [0, 1]; a render in cd/m^2 has a
        # log-average above 1 by day and lamps or sky far above 1 at night
        absolute = lavg > 1.0 or rad_max > ABSOLUTE_MAX_CD_M2
        scale = 1.0 if absolute else DEFAULT_LUMINANCE_SCALE_CD_M2
        if not absolute:
            import warnings

            warnings.warn(f"radiance: log-average {lavg:.3g} and max {rad_max:.3g}: taken as relative "
                          f"radiance, 1.0 = {DEFAULT_LUMINANCE_SCALE_CD_M2:g} cd/m^2; give "
                          "luminance_scale_cd_m2=1 if it is in cd/m^2 (a dark render)",
                          RelativeRadianceWarning, stacklevel=2)
    else:
        scale = float(luminance_scale_cd_m2)
    check_luminance_range(rad_max, scale)
    # everything but the meter and the bloom threshold is linear in the radiance: the scale to
    # cd/m^2 is folded into the colour filter's matrix and the threshold (no full-frame multiply)
    if camera.exposure == "auto" and exposure_s is None:
        # a given ISO (the call's, else the camera's) fixes the gain: the meter then chooses the
        # time for it
        t, s_iso = _auto_exposure(_meter(rad, scale), camera, iso=iso if iso is not None else camera.iso)
    else:
        t = float(exposure_s if exposure_s is not None else camera.exposure)
        s_iso = camera.iso or (camera.sensor.base_iso if camera.sensor is not None else 100.0)
    if iso is not None:
        s_iso = float(iso)
    if camera.sensor is not None:  # the sensor runs at base ISO at least (below: raised)
        s_iso = max(s_iso, camera.sensor.base_iso)
    per_cd_m2 = float(sensor_exposure_lux_s(1.0, t, camera.f_number, camera.lens_transmittance))
    check_exposure_range(rad_max, scale, t, per_cd_m2, camera, s_iso / 78.0 if camera.sensor is None else 1.0)
    optics = frame_optics(camera.optics, t)  # a turning camera blurs over this frame's exposure
    if math.isfinite(optics.bloom_threshold):  # relative to the grey that clips the raw mosaic
        l_sat = bloom_level_cd_m2(camera, t, s_iso)
        optics = dataclasses.replace(optics, bloom_threshold=float(optics.bloom_threshold) * l_sat / scale)
    lum = _optics(rad, rad_max, optics, intrinsics=intrinsics, depth_m=depth_m, planar=True)
    # H = pi L t T / (4 N^2) is linear in L: folded into the colour filter's matrix (one pass)
    h, bad = _camera_response(lum, camera.isp, scale * per_cd_m2)
    if bad:  # NaN from the lens or an overflow: refused (max(0, NaN) would have been black)
        raise FogsimInputError(
            f"radiance: {bad} sensor-plane exposures are not finite in float32 (radiance up to "
            f"{rad_max:.3g}, luminance_scale_cd_m2 {scale:.3g}, exposure {t:.3g} s); lower "
            "luminance_scale_cd_m2 or exposure_s")
    info = {"camera": camera.name, "f_number": camera.f_number, "luminance_scale_cd_m2": scale}
    if camera.sensor is None:  # ideal: normalised to the saturation exposure at the ISO
        raw = (np.asarray(h, np.float32) * np.float32(s_iso / 78.0)).astype(np.float32)
        dn = None
        info["clipped_fraction"] = float(np.mean(raw >= 1.0))
        raw = np.minimum(raw, 1.0) if camera.isp.clip_highlights else raw
        s_iso_out = s_iso
    else:
        sp = dataclasses.replace(camera.sensor, exposure_s=t, iso=s_iso)  # >= base ISO above
        res = capture_raw(np.asarray(h, np.float32), sp, rng)
        raw, dn = res.raw_normalised, res.dn
        # sites at the full well (read noise may leave their DN below white) or at white, and
        # the expected photo-electrons capped at the full well (SensorResult)
        info["clipped_fraction"] = res.clipped_fraction
        info["signal_electrons_mean"] = res.signal_electrons_mean
        s_iso_out = sp.iso_effective
    srgb = process(raw, camera.isp)
    info.update(exposure_s=t, iso=s_iso_out)
    return CaptureResult(srgb, raw, dn, float(t), float(s_iso_out), info)


# ------------------------------------------------------------------------------------- presets


def _preset_cameras() -> dict[str, CameraModel]:
    assumed = "assumption (typical of the class; not from a datasheet)"
    cams = {"ideal": CameraModel("ideal", sources={"all": "a perfect camera: no optics, no noise, "
                                                          "sRGB tone curve"})}
    auto = sensor_preset("automotive-imx490") if _has_sensor("automotive-imx490") else None
    cs = sensor_preset("cityscapes-ar0331") if _has_sensor("cityscapes-ar0331") else None
    phone = sensor_preset("phone-imx363") if _has_sensor("phone-imx363") else None
    if auto is not None:
        cams["automotive"] = CameraModel(
            "automotive", OpticsParams(psf_sigma_px=0.7, natural_vignetting=True,
                                       lateral_ca_fraction=(0.0008, -0.0008), bloom_threshold=1.0,
                                       bloom_fraction=0.5, glare_psf_fraction=0.01,
                                       glare_uniform_fraction=0.002),
            auto.params, ISPParams(demosaic_method="edge_aware", sharpen_amount=0.3),
            f_number=1.8, max_exposure_s=1.0 / 30.0, max_iso=12800.0,
            sources={"sensor": f"fogsim.camera.sensor preset {auto.name}", "optics": assumed,
                     "isp": assumed, "f_number": assumed, "max_exposure_s": "30 fps video"})
    if cs is not None:
        cams["cityscapes"] = CameraModel(
            "cityscapes", OpticsParams(psf_sigma_px=0.6, natural_vignetting=True, bloom_threshold=1.0,
                                       bloom_fraction=0.3, glare_psf_fraction=0.005),
            cs.params, ISPParams(demosaic_method="edge_aware"), f_number=2.0,
            max_exposure_s=1.0 / 17.0,
            sources={"sensor": f"fogsim.camera.sensor preset {cs.name}", "optics": assumed,
                     "isp": assumed, "max_exposure_s": "Cityscapes: 17 Hz"})
    if phone is not None:
        cams["phone"] = CameraModel(
            "phone", OpticsParams(psf_sigma_px=0.8, natural_vignetting=True,
                                  lateral_ca_fraction=(0.001, -0.001), bloom_threshold=1.0,
                                  bloom_fraction=0.3, glare_psf_fraction=0.005),
            phone.params, ISPParams(demosaic_method="edge_aware", denoise_method="bilateral",
                                    sharpen_amount=0.5, jpeg_quality=90),
            f_number=1.7, max_exposure_s=1.0 / 15.0, max_iso=6400.0,
            sources={"sensor": f"fogsim.camera.sensor preset {phone.name}", "optics": assumed,
                     "isp": assumed, "f_number": assumed})
    return cams


def _has_sensor(name: str) -> bool:
    from fogsim.camera.sensor import SENSOR_PRESETS

    return name in SENSOR_PRESETS


#: The camera presets by name (built at import, about 1 ms: listing them needs no first call).
CAMERA_PRESETS: dict[str, CameraModel] = _preset_cameras()


def camera_preset(name: str) -> CameraModel:
    """The camera preset ``name`` (a key of :data:`CAMERA_PRESETS`)."""
    key = str(name).strip().lower()
    if key not in CAMERA_PRESETS:
        raise FogsimInputError(f"camera={name!r}: expected one of {', '.join(sorted(CAMERA_PRESETS))}")
    return CAMERA_PRESETS[key]


def sample_camera(rng: np.random.Generator, base: CameraModel | str = "automotive", *,
                  optics: bool = True, sensor: bool = True, isp: bool = True) -> CameraModel:
    """A camera drawn around ``base`` for augmentation: its optics, sensor and ISP parameters
    sampled (:func:`~fogsim.camera.optics.sample_optics_params`,
    :func:`~fogsim.camera.sensor.sample_sensor_params`,
    :func:`~fogsim.camera.unprocess.sample_isp_params`) from ``rng`` (seeded: reproducible).
    The sensor is another unit of the base's model: a new fixed pattern, read noise x [0.7,
    1.4], dark current x [0.5, 2] (log-uniform), PRNU x [0.5, 1.5] and a temperature 10 C below
    to 20 C above the base's; its sensitivity, full well, ADC and black level are the model's."""
    from fogsim.camera.optics import sample_optics_params
    from fogsim.camera.sensor import sample_sensor_params
    from fogsim.camera.unprocess import sample_isp_params

    if not isinstance(rng, np.random.Generator):
        raise FogsimInputError(f"rng={rng!r}: expected a numpy.random.Generator")
    cam = camera_preset(base) if isinstance(base, str) else base
    changes: dict[str, Any] = {"name": f"{cam.name}~sampled"}
    if optics:  # the lens sampled; the base camera's bloom (relative to saturation) kept
        changes["optics"] = dataclasses.replace(
            sample_optics_params(rng), bloom_threshold=cam.optics.bloom_threshold,
            bloom_fraction=cam.optics.bloom_fraction)
    if sensor and cam.sensor is not None:  # another unit of the same sensor model
        b = cam.sensor
        changes["sensor"] = sample_sensor_params(
            rng, b, new_fixed_pattern=True,
            read_noise_e=(0.7 * b.read_noise_e, 1.4 * b.read_noise_e),
            dark_current_e_per_s=(0.5 * b.dark_current_e_per_s, 2.0 * b.dark_current_e_per_s)
            if b.dark_current_e_per_s > 0 else b.dark_current_e_per_s,
            prnu_fraction=(0.5 * b.prnu_fraction, min(0.5, 1.5 * b.prnu_fraction)),
            temperature_c=(b.temperature_c - 10.0, b.temperature_c + 20.0))
    if isp:
        s = sample_isp_params(rng)
        changes["isp"] = dataclasses.replace(
            s, demosaic_method=cam.isp.demosaic_method, denoise_method=cam.isp.denoise_method,
            sharpen_amount=cam.isp.sharpen_amount, jpeg_quality=cam.isp.jpeg_quality)
    return dataclasses.replace(cam, **changes)


__all__ = ["CAMERA_PRESETS", "DEFAULT_LUMINANCE_SCALE_CD_M2", "CameraModel", "CaptureResult",
           "ABSOLUTE_MAX_CD_M2", "RelativeRadianceWarning", "auto_exposure_s", "bloom_level_cd_m2",
           "camera_preset", "capture", "frame_optics", "sample_camera"]
