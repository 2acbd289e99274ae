"""LiDAR part of ``fogsim demo``: an HDL-64-like scan of the procedural street, fogged at several MOR.

The scan is ray-cast (:func:`fogsim.scene.cast_rays`) against the same geometry as the camera image:
64 beams from -24.8 to +2 deg elevation (HDL-64E datasheet), 0.4 deg azimuth steps, sensor 1.73 m
above the road at the camera's position (KITTI mounting height). Intensity is a plausible
Lambertian reflectance, luminance(albedo) x |cos(incidence)|, in [0, 1] (KITTI convention).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fogsim.io.atomic import make_output_folder
from fogsim.lidar import LIDAR_WAVEFORM, fog_points, get_sensor
from fogsim.lidar.plots import plot_fog_result, plot_power
from fogsim.physics import Fog

SENSOR_HEIGHT_M = 1.73


def synthetic_scan(scene, *, sensor="hdl64", azimuth_step_deg: float = 0.4,
                   origin_m=None) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a spinning-LiDAR scan; returns (points (N, 5) float32 x y z intensity ring, label ids).

    Points are in the sensor frame (x forward, y left, z up, metres); rays without a hit or beyond
    the preset's maximum range are dropped.
    """
    from fogsim.scene import cast_rays  # noqa: PLC0415

    s = get_sensor(sensor)
    lo, hi = s.vertical_fov_deg
    el = np.deg2rad(np.linspace(lo, hi, s.channels))
    az = np.deg2rad(np.arange(-180.0, 180.0, azimuth_step_deg))
    ring = np.repeat(np.arange(s.channels)[::-1], az.size)  # ring 0 = highest beam
    e = np.repeat(el, az.size)
    a = np.tile(az, el.size)
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)
    if origin_m is None:
        cam = np.asarray(scene.camera.position_m, dtype=np.float64)
        origin_m = (cam[0], cam[1], SENSOR_HEIGHT_M)
    o = np.asarray(origin_m, dtype=np.float64)
    hits = cast_rays(scene, np.broadcast_to(o, d.shape), d)
    dist = np.asarray(hits.distance_m, dtype=np.float64)
    ok = np.isfinite(dist) & (dist > s.min_range_m) & (dist < s.max_range_m)
    xyz = d[ok] * dist[ok, None]
    alb = np.asarray(hits.albedo, dtype=np.float64)[ok]
    lum = alb @ np.array([0.2126, 0.7152, 0.0722])
    cosi = np.abs(np.sum(np.asarray(hits.normal, dtype=np.float64)[ok] * d[ok], axis=1))
    inten = np.clip(lum * cosi, 0.0, 0.99)
    pts = np.column_stack([xyz, inten, ring[ok]]).astype(np.float32)
    return pts, np.asarray(hits.label_id)[ok]


def run_lidar_demo(out_dir: Path, *, seed: int = 0, mors=(300.0, 100.0, 50.0, 25.0),
                   scene=None) -> dict:
    """Write the LiDAR demo pictures into ``out_dir``.

    Returns
    -------
    dict
        ``{"pictures": {title: relative path}, "summary": {...}}`` for the demo's index.html.
    """
    from fogsim.scene import generate_street_scene  # noqa: PLC0415

    out_dir = Path(out_dir)
    make_output_folder(out_dir)
    scene = scene if scene is not None else generate_street_scene(seed)
    pts, label_ids = synthetic_scan(scene)
    sensor = get_sensor("hdl64")
    pictures: dict[str, str] = {}
    summary: dict[str, object] = {"points": int(pts.shape[0]), "sensor": sensor.model,
                                  "per_mor": {}}
    rng = np.random.default_rng(seed)
    for mor in mors:
        fog = Fog.from_mor(float(mor))
        res = fog_points(pts, fog, sensor, LIDAR_WAVEFORM, intensity_scale="unit", rng=rng)
        name = f"lidar_mor{int(round(mor))}.png"
        plot_fog_result(out_dir / name, pts, res,
                        title=f"synthetic HDL-64 scan, MOR {mor:g} m (received-signal mode)")
        pictures[f"LiDAR, MOR {mor:g} m"] = name
        summary["per_mor"][f"{mor:g}"] = res.counts()
    plot_power(out_dir / "lidar_power_mor50.png", Fog.from_mor(50.0), sensor,
               soft_gain=0.07)
    pictures["LiDAR received power, MOR 50 m"] = "lidar_power_mor50.png"
    summary["labels_present"] = sorted({int(v) for v in np.unique(label_ids)})
    return {"pictures": pictures, "summary": summary}
