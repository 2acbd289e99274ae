r"""Checks of the LiDAR fog models against published fog-chamber measurements.

* :func:`stf_chamber_range_m` -- the fog-chamber fit published with SeeingThroughFog
  (Bijelic et al., CVPR 2020, ``tools/DatasetFoggification/lidar_foggification.py``, MIT): a
  target of reflectivity :math:`I` is seen up to
  :math:`d_{max} = \ln((I + g_s)/n)/(2\beta)`, :math:`\beta` the extinction coefficient, with
  :math:`(n, g_s) = (0.04, 0.45)` for the Velodyne HDL-64E S3D and :math:`(0.05, 0.35)` for the
  S2; valid inside the chamber (visibility up to about 50 m, targets within about 30 m).
* :func:`detection_range_m` -- the same quantity measured on fogsim: beams towards a target of
  one reflectivity at a ladder of ranges go through :func:`fogsim.lidar.fog_points` (the real call
  path, every detection effect of the chosen mode included) and the range where half of them
  still report the target is interpolated.
"""

from __future__ import annotations

import math

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_scalar

#: Most ranges :func:`detection_range_m` puts on its ladder (``max_range_m / step_m``).
MAX_LADDER_RANGES = 100_000
#: (n, g_s) of the SeeingThroughFog chamber fit per sensor revision.
STF_CHAMBER_FIT = {"hdl64-s3d": (0.04, 0.45), "hdl64-s2": (0.05, 0.35)}


def stf_chamber_range_m(reflectivity, extinction_per_m, revision: str = "hdl64-s3d") -> np.ndarray:
    r"""Maximum detection range of the SeeingThroughFog chamber fit, m.

    :math:`d_{max} = \ln((I + g_s)/n) / (2\beta)` (Bijelic et al. 2020, MIT code
    ``lidar_foggification.py``), ``revision`` ``'hdl64-s3d'`` or ``'hdl64-s2'``.
    """
    if revision not in STF_CHAMBER_FIT:
        raise FogsimInputError(f"revision={revision!r}: expected one of {', '.join(STF_CHAMBER_FIT)}")
    n, g = STF_CHAMBER_FIT[revision]
    i = np.asarray(reflectivity, np.float64)
    b = np.asarray(extinction_per_m, np.float64)
    return np.log((i + g) / n) / (2.0 * b)


def detection_fraction(ranges_m, reflectivity: float, fog, sensor="hdl64", config="lidar_waveform",
                       *, beams: int = 400, rng=0, **options) -> np.ndarray:
    """Share of beams towards a target of ``reflectivity`` at each range that still report it.

    A beam reports the target when its return keeps the target's label (0/1: unchanged or
    attenuated, not a fog return, not lost). The targets stand in clear air as recorded (a
    chamber target is visible without fog); ``options`` go to :func:`fogsim.lidar.fog_points`.
    """
    from fogsim.lidar.simulate import LABEL_ATTENUATED, LABEL_UNCHANGED, fog_points

    try:
        r = np.asarray(ranges_m, np.float64)
    except (TypeError, ValueError):
        r = np.zeros(0)
    if r.ndim != 1 or r.size == 0 or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise FogsimInputError("ranges_m: expected a 1-D array of ranges > 0 in m")
    real_scalar(reflectivity, "reflectivity", lo=0.0, hi=1.0, expected="a reflectivity in [0, 1]")
    int_scalar(beams, "beams", lo=1, expected="a number of beams >= 1")
    # beams fanned over a small solid angle so that each is its own beam (own noise)
    m = r.size * beams
    az = np.linspace(-0.3, 0.3, beams)
    pts = np.zeros((m, 4), np.float32)
    rr = np.repeat(r, beams)
    aa = np.tile(az, r.size)
    pts[:, 0] = rr * np.cos(aa)
    pts[:, 1] = rr * np.sin(aa)
    pts[:, 3] = reflectivity
    res = fog_points(pts, fog, sensor, config, intensity_scale="unit", rng=rng, lost="keep",
                     **options)
    ok = (res.labels == LABEL_ATTENUATED) | (res.labels == LABEL_UNCHANGED)
    return ok.reshape(r.size, beams).mean(axis=1)


def detection_range_m(reflectivity: float, fog, sensor="hdl64", config="lidar_waveform", *,
                      max_range_m: float = 120.0, step_m: float = 0.25, beams: int = 400,
                      rng=0, **options) -> float:
    """Range at which half of the beams still report a target of ``reflectivity``, m.

    Measured through :func:`fogsim.lidar.fog_points` by :func:`detection_fraction` on a ladder of
    ranges from ``step_m`` to ``max_range_m``; the first 50 % crossing beyond the nearest range
    where the target is seen by most beams is linearly interpolated (nan if never seen).
    ``step_m`` and ``max_range_m`` are finite with ``0 < step_m <= max_range_m`` and at most
    :data:`MAX_LADDER_RANGES` rungs; ``beams`` is an int >= 1.
    """
    step = real_scalar(step_m, "step_m", lo=0.0, lo_open=True, expected="a finite range step > 0 m")
    top = real_scalar(max_range_m, "max_range_m", lo=step,
                      expected=f"a finite range >= step_m = {step:g} m")
    int_scalar(beams, "beams", lo=1, expected="a number of beams >= 1")
    if top / step > MAX_LADDER_RANGES:
        raise FogsimInputError(f"step_m={step_m!r}: {top / step:.3g} ranges up to max_range_m="
                               f"{max_range_m!r}; expected at most {MAX_LADDER_RANGES} (a larger step)")
    r = np.arange(step, top + step / 2, step)
    f = detection_fraction(r, reflectivity, fog, sensor, config, beams=beams, rng=rng, **options)
    seen = np.flatnonzero(f >= 0.5)
    if seen.size == 0:
        return math.nan
    j0 = int(seen[0])
    below = np.flatnonzero(f[j0:] < 0.5)
    if below.size == 0:
        return float(r[-1])
    j = j0 + int(below[0])
    f1, f2 = f[j - 1], f[j]
    return float(r[j - 1] + (f1 - 0.5) / (f1 - f2) * (r[j] - r[j - 1]))


__all__ = ["MAX_LADDER_RANGES", "STF_CHAMBER_FIT", "detection_fraction", "detection_range_m",
           "stf_chamber_range_m"]
