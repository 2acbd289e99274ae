r"""Fog that moves, seen by every sensor: the sequence driver.

One drifting fog (:class:`fogsim.physics.field.FieldSequence`: a :class:`~fogsim.physics.field.FogField`
carried by the wind, diffused, kept out of the obstacles) is rendered frame by frame by any set of
*renderers* -- callables ``renderer(frame) -> output`` of one :class:`DriftFrame` (the frame's index,
time and field) -- so the camera image, the LiDAR scan and the path-traced view of a frame all see
the very same fog:

* :func:`camera_renderer` -- the ray-marched camera image (:func:`fogsim.image.fog_image` with the
  scene camera's pose in the field's world frame; the clear image and depth are rendered once);
* :func:`lidar_renderer` -- :func:`fogsim.lidar.fog_points` of a synthetic scan of the scene with
  the field as the medium (sensor at the camera's (x, y), 1.73 m up);
* :func:`path_tracer_renderer` -- :func:`fogsim.render.render_view` with the field exported to
  Mitsuba (:meth:`FogField.to_mitsuba`); needs the ``render`` extra;
* anything else with the same signature (``renderers={"splat": my_splat_renderer}``): the hook a
  Gaussian-splat renderer plugs into; this module imports no renderer of its own at load.

:func:`solid_from_scene` voxelises a procedural street scene (:mod:`fogsim.scene.model` boxes,
cylinders and spheres) into the obstacle mask the transport keeps fog out of.

Physics: ``docs/heterogeneous.md#fog-that-moves`` (why fog is a passive scalar: droplets of
5-20 um settle at 0.3-5 cm/s and have Stokes numbers << 1 at street scales).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.field import FieldSequence, FogField

#: LiDAR mounting height (KITTI), as in :mod:`fogsim.demo.lidar_demo`.
SENSOR_HEIGHT_M = 1.73
#: Cityscapes label ids the voxeliser leaves out by default: vegetation (a porous canopy the fog
#: drifts through).
POROUS_LABELS = (21,)


@dataclass(frozen=True)
class DriftFrame:
    """One frame of a drifting-fog sequence: what every renderer gets."""

    index: int
    time_s: float
    field: FogField


Renderer = Callable[[DriftFrame], Any]


def solid_from_scene(scene: Any, field: FogField, *, exclude_labels: Iterable[int] = POROUS_LABELS) -> np.ndarray:
    """Obstacle mask (nz, ny, nx) bool of ``field``'s grid: the cells whose centre lies inside a
    box, vertical cylinder or sphere of ``scene`` (:class:`fogsim.scene.model.StreetScene`) whose
    label is not in ``exclude_labels`` (default: vegetation). The ground is the box floor (the
    transport's bottom face); objects thinner than a cell may fall between the centres."""
    from fogsim.scene.model import StreetScene

    if not isinstance(scene, StreetScene):
        raise FogsimInputError(f"scene: expected a fogsim.scene.model.StreetScene, got {type(scene).__name__}")
    if not isinstance(field, FogField):
        raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
    skip = {int(v) for v in exclude_labels}
    x, y, z = field.cell_centres()
    mask = np.zeros(field.shape, bool)

    def span(c: np.ndarray, lo: float, hi: float) -> slice:
        return slice(int(np.searchsorted(c, lo, "left")), int(np.searchsorted(c, hi, "right")))

    for b in scene.boxes:
        if b.label_id not in skip:
            mask[span(z, b.min_m[2], b.max_m[2]), span(y, b.min_m[1], b.max_m[1]),
                 span(x, b.min_m[0], b.max_m[0])] = True
    for c in scene.cylinders:
        if c.label_id in skip:
            continue
        (cx, cy), r = c.center_xy_m, c.radius_m
        sz, sy, sx = span(z, c.z_min_m, c.z_max_m), span(y, cy - r, cy + r), span(x, cx - r, cx + r)
        inside = (x[sx][None, :] - cx) ** 2 + (y[sy][:, None] - cy) ** 2 <= r * r
        mask[sz, sy, sx] |= inside[None]
    for s in scene.spheres:
        if s.label_id in skip:
            continue
        (cx, cy, cz), r = s.center_m, s.radius_m
        sz, sy, sx = span(z, cz - r, cz + r), span(y, cy - r, cy + r), span(x, cx - r, cx + r)
        inside = ((x[sx][None, None, :] - cx) ** 2 + (y[sy][None, :, None] - cy) ** 2
                  + (z[sz][:, None, None] - cz) ** 2) <= r * r
        mask[sz, sy, sx] |= inside
    return mask


def render_sequence(sequence: FieldSequence, times_s: Iterable[float],
                    renderers: Mapping[str, Renderer]) -> Iterator[tuple[DriftFrame, dict[str, Any]]]:
    """Step the drifting fog to each frame time and run every renderer on that frame.

    Parameters
    ----------
    sequence : FieldSequence
        The fog over time (the same object for every renderer: one fog).
    times_s : iterable of float
        Frame times (s, >= 0; in order is cheapest: the transport keeps its latest state).
    renderers : mapping of str to callable
        ``name -> renderer(frame)``; the built-in ones are :func:`camera_renderer`,
        :func:`lidar_renderer`, :func:`path_tracer_renderer` and :func:`splat_renderer`; any callable of a
        :class:`DriftFrame` (a Gaussian-splat renderer, a depth writer, ...) joins them.

    Yields
    ------
    (DriftFrame, dict)
        The frame and ``{name: output}`` in the order of ``renderers``.
    """
    if not isinstance(sequence, FieldSequence):
        raise FogsimInputError(f"sequence: expected a FieldSequence, got {type(sequence).__name__}")
    if not isinstance(renderers, Mapping) or not all(callable(r) for r in renderers.values()):
        raise FogsimInputError("renderers: expected a mapping of names to callables renderer(frame)")
    for i, t in enumerate(times_s):
        frame = DriftFrame(i, float(t), sequence.at(float(t)))
        yield frame, {name: r(frame) for name, r in renderers.items()}


def camera_renderer(scene: Any, width: int = 320, height: int = 160, *, airlight: Any = None) -> Renderer:
    """Renderer of the scene camera's foggy image (:class:`fogsim.image.FogImageResult`): the
    clear image and distances are ray cast once, each frame fogs them with its field (exact
    optical depth through the field along each pixel's ray, the camera's pose in the field's
    frame; airlight: the Foggy Cityscapes estimate of the clear image unless given)."""
    from fogsim.image import ImageGeometry
    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.image.pipeline import fog_image
    from fogsim.scene import default_intrinsics, render_camera

    k = default_intrinsics(width, height)
    clear = render_camera(scene, k, width=width, height=height)
    light = airlight if airlight is not None else estimate_airlight_reference(clear.rgb_srgb)
    geo = ImageGeometry.from_distance(clear.distance_m, k, camera_to_world=scene.camera.to_world())

    def render(frame: DriftFrame):
        return fog_image(clear.rgb_srgb, geo, frame.field, airlight=light)

    render.clear = clear  # type: ignore[attr-defined]
    return render


def splat_renderer(scene: Any, width: int = 320, height: int = 160, *, stride: int = 1,
                   airlight: Any = None) -> Renderer:
    """Renderer of the scene camera's view of the scene's Gaussian splats in each frame's fog
    (:func:`fogsim.splat.render_fog`, the exact form through the splats with the field's optical
    depth tabulated per pixel): the splats are built once from the ray caster's view
    (:func:`fogsim.splat.splats_from_scene`), each frame fogs them with its field. Airlight: the
    linear radiance of the scene's horizon sky (:meth:`fogsim.splat.BuiltSplats.horizon_radiance`)
    unless given. Returns :class:`fogsim.splat.SplatRender`."""
    from fogsim.splat import render_fog, splats_from_scene

    built = splats_from_scene(scene, scene.camera, width=width, height=height, stride=stride)
    pose = built.poses[0]
    bg = built.background(pose, width=width, height=height)
    light = airlight if airlight is not None else built.horizon_radiance()

    def render(frame: DriftFrame):
        return render_fog(built.splats, frame.field, built.intrinsics, pose, airlight=light,
                          width=width, height=height, background=bg, method="exact")

    render.built = built  # type: ignore[attr-defined]
    return render


def lidar_sensor_to_world(scene: Any) -> np.ndarray:
    """The synthetic LiDAR's pose: at the camera's (x, y), 1.73 m up, axes along the world's."""
    cam = np.asarray(scene.camera.position_m, dtype=np.float64)
    t = np.eye(4)
    t[:3, 3] = (cam[0], cam[1], SENSOR_HEIGHT_M)
    return t


def lidar_renderer(scene: Any, sensor: str = "hdl64", *, seed: int = 0, azimuth_step_deg: float = 0.4) -> Renderer:
    """Renderer of a LiDAR scan through the frame's field (:class:`fogsim.lidar.LidarFogResult`):
    the clear scan is ray cast once (:func:`fogsim.demo.lidar_demo.synthetic_scan`), each frame
    runs :func:`fogsim.lidar.fog_points` with the field as the medium (seeded per frame:
    ``seed + frame.index``). ``render.clear_points`` is the clear scan."""
    from fogsim.demo.lidar_demo import synthetic_scan
    from fogsim.lidar import fog_points

    pts, _labels = synthetic_scan(scene, sensor=sensor, azimuth_step_deg=azimuth_step_deg)
    pose = lidar_sensor_to_world(scene)

    def render(frame: DriftFrame):
        return fog_points(pts, frame.field, sensor, sensor_to_world=pose, intensity_scale="unit",
                          rng=np.random.default_rng(int(seed) + frame.index))

    render.clear_points = pts  # type: ignore[attr-defined]
    return render


def path_tracer_renderer(scene: Any, width: int = 160, height: int = 80, *, spp: int = 8, seed: int = 0,
                         variant: str | None = None) -> Renderer:
    """Renderer of the path-traced view (:class:`fogsim.render.RenderResult`) of the scene inside
    the frame's field (exported as a Mitsuba grid volume, :meth:`FogField.to_mitsuba`). Raises
    the render extra's ImportError on the first frame when Mitsuba is not installed."""
    from fogsim.scene import default_intrinsics

    k = default_intrinsics(width, height)

    def render(frame: DriftFrame):
        from fogsim.render import render_view

        return render_view(scene, k, width=width, height=height, spp=spp, seed=seed, medium=frame.field,
                           variant=variant)

    return render


def bev_picture(points: np.ndarray, labels: np.ndarray | None = None, *, extent_m: float = 50.0,
                width: int = 256, height: int = 128) -> np.ndarray:
    """Bird's-eye map (height, width, 3) uint8 of a LiDAR cloud in the sensor frame: x (forward)
    to the right over ``-extent_m .. extent_m``, y (left) up at the same scale, one pixel per
    point on black -- grey unchanged, blue attenuated, red fog returns, amber lost points
    (``labels``: :attr:`LidarFogResult.labels_out`; None: all grey)."""
    from fogsim.lidar.plots import LABEL_COLOURS

    p = np.asarray(points)
    img = np.zeros((int(height), int(width), 3), np.uint8)
    lab = np.zeros(len(p), np.int64) if labels is None else np.asarray(labels)
    scale = width / (2.0 * extent_m)  # pixels per metre
    col = np.floor((p[:, 0] + extent_m) * scale).astype(np.int64)
    row = np.floor(height / 2.0 - p[:, 1] * scale).astype(np.int64)
    ok = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    for k in (0, 1, 3, 2):  # fog returns drawn last
        m = ok & (lab == k)
        hexc = LABEL_COLOURS[k].lstrip("#")
        img[row[m], col[m]] = [170, 170, 170] if k == 0 else [int(hexc[i:i + 2], 16) for i in (0, 2, 4)]
    return img


__all__ = [
    "POROUS_LABELS",
    "DriftFrame",
    "Renderer",
    "bev_picture",
    "camera_renderer",
    "lidar_renderer",
    "lidar_sensor_to_world",
    "path_tracer_renderer",
    "render_sequence",
    "solid_from_scene",
    "splat_renderer",
]
