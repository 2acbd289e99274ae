"""Export a :class:`~fogsim.scene.StreetScene` to a Mitsuba 3 scene dict.

The same procedural description drives the ray caster (:func:`fogsim.scene.render_camera`), the
LiDAR scan and this exporter, so camera, depth, labels and LiDAR agree.

Geometry (world frame of :mod:`fogsim.scene.model`: x forward, y left, z up, metres):

* :class:`~fogsim.scene.Box` -> ``cube`` with ``to_world = translate(centre) @ scale(half size)``;
* :class:`~fogsim.scene.Sphere` -> ``sphere``; :class:`~fogsim.scene.Cylinder` -> ``cylinder``
  plus two ``disk`` caps (Mitsuba's cylinder is open);
* the ground plane ``z = 0`` -> non-overlapping ``rectangle`` strips (no coplanar faces), raised
  strips (sidewalks) -> ``cube`` between ``Ground.x_min_m`` and ``x_max_m`` as in the ray caster,
  lane markings -> thin rectangles 5 mm above the road (procedural textures are not exported).

Every shape gets an explicit id ``"s00042"``; :attr:`ExportedScene.shape_labels` maps it to its
Cityscapes ``(label_id, instance_id)``, so labels never depend on Mitsuba's shape order.

Materials (linear-RGB ``albedo`` from the scene): ``diffuse`` -> Lambertian ``diffuse``;
``metal`` -> ``roughplastic`` (painted metal: vehicles, signs) or ``roughconductor`` (poles,
fences; GGX alpha 0.3); ``glass`` -> smooth ``plastic`` with the dark albedo underneath (windows
reflect the sky, the cabin stays opaque); ``emissive`` -> an ``area`` emitter (lamp heads,
head- and taillights, traffic lights).

Lighting (``lighting=``):

* ``"day"``: ``directional`` sun (``irradiance`` = ``Sun.illuminance_lux``) and an ``envmap``
  sky that is the ray caster's sky: fogsim's CIE general sky (``scene.sky``,
  :mod:`fogsim.scene.sky`) as a lat-long bitmap with its azimuth dependence (:func:`sky_bitmap`;
  not Mitsuba's ``sunsky`` plugin, which the ray caster could not share);
* ``"night"``: street lamps, head- and taillights as ``spot`` emitters (the scene's cone
  half-angle as ``cutoff_angle``, 3/4 of it as ``beam_width``, on-axis ``intensity_cd``), point
  lights as ``point``, and ``scene.night_sky`` (urban, 0.02 cd/m^2) as the envmap.

Units are photometric (docs/rendering.md#light-levels-and-exposure): radiance with luminance in
cd/m^2, intensities in cd, the sun in lux; Mitsuba is linear, so its output is in the same units.

Fog: the medium fills a box (``medium.bounds_*``) whose surface is a ``null``-BSDF interface with
the medium inside (its ``interior``; outside is clear air). A camera inside the box starts in the
medium (the sensor's ``medium``); a camera above a shallow layer (or beside the box) starts in clear
air and its rays enter the fog where they cross the box. The camera must not lie within the sensor's
near clip of the box's surface (:func:`check_camera_clear_of_volume`): rays start that far ahead of
it and would miss the crossing.

Determinism: the dict is a pure function of the scene and the arguments (insertion-ordered, no
randomness). Load it with ``optimize=False``: Mitsuba's own mesh merging (``optimize=True``) keeps
its merged meshes in a hash table keyed by object addresses, so the order of shapes and area
emitters -- and with it which light a given random number picks -- changes from load to load.
``merge_meshes=True`` merges the meshes here instead, one ``merge`` node per (plugin, BSDF):
each holds a single key, so Mitsuba's table cannot reorder it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.color import linear_to_srgb, srgb_to_linear
from fogsim.scene import labels as L
from fogsim.scene.model import (
    SPOT_BEAM_FRACTION,
    Box,
    CameraPose,
    Cylinder,
    Sphere,
    StreetScene,
    _check_intrinsics,
    _check_view,
    _image_size,
    _int,
)
from fogsim.scene.sky import sky_envmap

#: Lighting set-ups.
LIGHTINGS: tuple[str, ...] = ("day", "night")
#: Default path length limit of the volumetric path tracer (scattering events + bounces): -1,
#: unbounded. Paths end when they leave the scene, when their throughput is 0, or by Russian
#: roulette (:func:`resolve_rr_depth`). A finite limit truncates multiple scattering: in
#: a white furnace (albedo 1) a limit of 16 gives 0.84 at optical thickness 6 and 0.34 at 12
#: instead of 1 (tests/render/test_furnace.py).
DEFAULT_MAX_DEPTH = -1
#: Default ``rr_depth``: None, "auto" (:func:`resolve_rr_depth`). ``rr_depth`` is the path length
#: (scattering events + bounces) after which Russian roulette may end a path. Mitsuba's
#: ``volpath`` keeps a path with probability ``q = min(max(throughput), 0.95)``: in fog of albedo 1
#: the throughput stays 1, so from ``rr_depth`` on 5 % of the paths end at *every* scattering
#: event and the survivors carry ``1 / 0.95^n``. Unbiased, but a path that needs ``n`` more events
#: to leave a dense fog survives with ``0.95^n`` (``5e-23`` for 1000 events): at any practical spp
#: the mean sits far below the truth. With roulette from the 2nd event (the old fixed default) a
#: white furnace in the default 200 m fog layer rendered 0.01 at MOR 10 m and 0.77 at 25 m.
DEFAULT_RR_DEPTH = None
#: ``rr_depth="auto"`` of a clear view: roulette from the 2nd event. Without fog Mitsuba's
#: roulette follows the throughput (``q`` = the path's albedo product, below the 0.95 cap for
#: any real surface) and a path leaves a street in a few bounces.
RR_DEPTH_CLEAR = 2
#: Most events before roulette that ``rr_depth="auto"`` gives a foggy view: it bounds the work of a
#: path (at most this many events plus a roulette tail of 20 on average). Enough for the light of
#: the default 200 m fog layer (g = 0.87) at MOR >= 2.5 m; a denser fog warns.
RR_DEPTH_AUTO_MAX = 65536
#: Half-size (m) of the ground rectangles around the camera, in clear and foggy views alike. The
#: ray caster's ground is the infinite plane: :func:`fogsim.render.render.surface_aovs` marks its
#: ground beyond this square as sky, as the image shows it (for a camera 1.5 m up: the rays
#: less than 0.03 deg below the horizon).
GROUND_EXTENT_M = 3000.0
#: Near and far clip (m) of the ``perspective`` sensor. Mitsuba starts each camera ray
#: ``SENSOR_NEAR_CLIP_M / cos(angle to the optical axis)`` ahead of the camera and ends it at the
#: planar depth ``SENSOR_FAR_CLIP_M`` (beyond: sky, also in the distance and labels).
SENSOR_NEAR_CLIP_M = 0.01
SENSOR_FAR_CLIP_M = 1.0e5
#: Default ``albedo_levels`` of :func:`export_scene`: None, the scene's albedos exactly (BSDFs
#: with equal albedos are still shared). An int ``N`` snaps each channel to ``N`` sRGB levels
#: (:func:`quantise_albedo`), which lets the vectorised variants share BSDFs (``N = 16``: ~3x fewer
#: on a street, ~1.6x faster with ``llvm_ad_rgb``) at the price of the albedo errors that
#: :func:`albedo_quantisation_error` states (16 levels: -16 % road luminance, a grey road turned
#: magenta; the default until 0.2).
ALBEDO_LEVELS = None
#: Image block edge (px) of the ``volpath`` integrator in the scalar variant. Mitsuba seeds each
#: pixel's sampler from its block's index and, left alone (``block_size`` 0), halves its 32 px
#: blocks until there is one per thread -- so the sample sequence of a pixel, and the image, would
#: depend on the thread count. A fixed size makes them depend on the seed and the pixel only.
SCALAR_BLOCK_SIZE = 16

_MARK_Z_M = 0.005


@dataclass
class ExportedScene:
    """A Mitsuba scene dict and the explicit shape-id -> Cityscapes label map.

    Attributes
    ----------
    scene_dict : dict
        For ``mitsuba.load_dict``.
    shape_labels : dict
        Shape id -> ``(label_id, instance_id)`` for every real surface (not the fog interface).
    lighting : str
    medium : object or None
        The fog medium (:mod:`fogsim.render.media`) or None for a clear render.
    rr_depth : int
        The integrator's ``rr_depth`` (:func:`resolve_rr_depth` of the argument); 0 with a
        caller's ``integrator``.
    """

    scene_dict: dict
    shape_labels: dict[str, tuple[int, int]] = field(default_factory=dict)
    lighting: str = "day"
    medium: Any = None
    rr_depth: int = 0


def _rgb(v: Any) -> dict:
    return {"type": "rgb", "value": [float(c) for c in v]}


def camera_fov_deg(intrinsics: Intrinsics, width: int, height: int) -> float:
    """Horizontal field of view ``2 atan(W / (2 fx))`` in degrees of a centred pinhole camera.

    Raises if the pixels are not square (``fx != fy``) or the principal point is not the image
    centre, which Mitsuba's ``perspective`` sensor would need offsets for.
    """
    k = intrinsics
    if abs(k.fx - k.fy) > 1e-6 * k.fx:
        raise FogsimInputError(f"intrinsics fx={k.fx:g}, fy={k.fy:g}: the path tracer needs square "
                               "pixels (fx == fy)")
    cx0 = (width - 1) / 2.0 + k.pixel_origin
    cy0 = (height - 1) / 2.0 + k.pixel_origin
    if abs(k.cx - cx0) > 1e-3 or abs(k.cy - cy0) > 1e-3:
        raise FogsimInputError(f"intrinsics cx={k.cx:g}, cy={k.cy:g}: the path tracer needs the "
                               f"principal point at the image centre ({cx0:g}, {cy0:g})")
    return math.degrees(2.0 * math.atan(width / (2.0 * k.fx)))


def camera_to_world(mi: Any, pose: CameraPose) -> Any:
    """Mitsuba sensor ``to_world``: camera local +X left, +Y up, +Z forward (Mitsuba's convention)
    from fogsim's OpenCV axes (x right, y down, z forward): columns ``(-r_x, -r_y, r_z, position)``."""
    r = pose.rotation()
    m = np.eye(4)
    m[:3, 0] = -r[:, 0]
    m[:3, 1] = -r[:, 1]
    m[:3, 2] = r[:, 2]
    m[:3, 3] = pose.position_m
    return mi.ScalarTransform4f(m.tolist())


def sky_bitmap(scene: StreetScene, scale: float = 1.0, rows: int = 128,
               lighting: str = "day") -> np.ndarray:
    """Lat-long sky (rows, 2 rows, 3) float32 in Mitsuba's envmap layout (row 0 = zenith) for the
    exporter's ``to_world = rotate(x, 90 deg)``: ``scene.sky`` (``lighting="night"``:
    ``scene.night_sky``) with the sun in ``scene.sun.direction``, the radiance the ray caster
    gives its sky pixels (:func:`fogsim.scene.sky.sky_envmap`; below the horizon the horizon
    value of each azimuth), times ``scale``."""
    sky = scene.night_sky if lighting == "night" else scene.sky
    return sky_envmap(sky, scene.sun.direction, rows=rows, scale=scale)


def _bsdf(p: Any) -> dict:
    alb = _rgb(p.albedo)
    if p.material == "metal":
        if p.label_id in (L.POLE, L.FENCE):
            return {"type": "roughconductor", "material": "none", "alpha": 0.3,
                    "specular_reflectance": alb}
        return {"type": "roughplastic", "diffuse_reflectance": alb, "alpha": 0.08, "int_ior": 1.5}
    if p.material == "glass":
        return {"type": "plastic", "diffuse_reflectance": alb, "int_ior": 1.5}
    return {"type": "diffuse", "reflectance": alb}


def quantise_albedo(albedo: Any, levels: int) -> np.ndarray:
    """Linear albedo snapped to ``levels`` sRGB levels per channel:
    ``srgb_to_linear(round(srgb(a) (N - 1)) / (N - 1))`` with ``a`` clipped to [0, 1] (the
    opt-in ``albedo_levels`` of :func:`export_scene`; :func:`albedo_quantisation_error` gives
    what it does to the linear albedo)."""
    enc = linear_to_srgb(np.clip(np.asarray(albedo, float), 0.0, 1.0))
    return srgb_to_linear(np.round(enc * (levels - 1)) / (levels - 1))


def albedo_quantisation_error(levels: int, albedo_min: float = 0.02) -> tuple[float, float]:
    """Worst relative change ``q(a) / a - 1`` (most negative, most positive) of a linear albedo
    channel ``a`` in ``[albedo_min, 1]`` under :func:`quantise_albedo` (sampled on 200,001
    points). The error grows as ``a`` falls (a fixed sRGB step is a larger share of a dark
    colour): 16 levels -32 % / +40 % over [0.02, 1], 256 levels -2.2 % / +2.2 %; each channel
    moves by itself, so hue moves with it.

    >>> [round(e, 3) for e in albedo_quantisation_error(256)]
    [-0.022, 0.022]
    """
    levels = _int(levels, "levels", 2, expected="an int >= 2")
    a = np.linspace(float(albedo_min), 1.0, 200_001)
    rel = quantise_albedo(a, levels) / a - 1.0
    return float(rel.min()), float(rel.max())


class _Shapes:
    """Shapes with explicit ids; identical BSDFs are declared once and referenced (``ref``), so
    the vectorised variants trace one BSDF per distinct material and Mitsuba can merge the
    meshes that share it."""

    def __init__(self, albedo_levels: int | None) -> None:
        self.items: dict[str, dict] = {}
        self.labels: dict[str, tuple[int, int]] = {}
        self.bsdfs: dict[str, dict] = {}
        self._bsdf_ids: dict[str, str] = {}
        self.levels = albedo_levels

    def _quantise(self, v: Any) -> Any:
        if isinstance(v, dict) and v.get("type") == "rgb" and self.levels:
            q = quantise_albedo(v["value"], self.levels)
            return {"type": "rgb", "value": [round(float(c), 6) for c in q]}
        return v

    def add(self, shape: dict, label: int, instance: int) -> None:
        sid = f"s{len(self.items):05d}"
        bsdf = shape.get("bsdf")
        if bsdf is not None and "emitter" not in shape:
            bsdf = {k: self._quantise(v) for k, v in bsdf.items()}
            key = json.dumps(bsdf, sort_keys=True)
            if key not in self._bsdf_ids:
                bid = f"bsdf{len(self._bsdf_ids):04d}"
                self._bsdf_ids[key] = bid
                self.bsdfs[bid] = bsdf
            shape = {**shape, "bsdf": {"type": "ref", "id": self._bsdf_ids[key]}}
        self.items[sid] = shape
        self.labels[sid] = (int(label), int(instance))


def _box_dict(mi: Any, lo: Any, hi: Any) -> dict:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return {"type": "cube", "to_world": mi.ScalarTransform4f().translate(((lo + hi) / 2).tolist())
            .scale(((hi - lo) / 2).tolist())}


def _rect_dict(mi: Any, x0: float, x1: float, y0: float, y1: float, z: float) -> dict:
    return {"type": "rectangle", "to_world": mi.ScalarTransform4f()
            .translate([(x0 + x1) / 2, (y0 + y1) / 2, z]).scale([(x1 - x0) / 2, (y1 - y0) / 2, 1.0])}


def _primitive(mi: Any, out: _Shapes, p: Any) -> None:
    bsdf = _bsdf(p)
    emitter = ({"emitter": {"type": "area", "radiance": _rgb(p.emission)}}
               if p.material == "emissive" and any(c > 0 for c in p.emission) else {})
    if isinstance(p, Box):
        out.add({**_box_dict(mi, p.min_m, p.max_m), "bsdf": bsdf, **emitter}, p.label_id, p.instance_id)
    elif isinstance(p, Sphere):
        out.add({"type": "sphere", "center": list(p.center_m), "radius": p.radius_m, "bsdf": bsdf,
                 **emitter}, p.label_id, p.instance_id)
    elif isinstance(p, Cylinder):
        cx, cy = p.center_xy_m
        r = p.radius_m
        out.add({"type": "cylinder", "p0": [cx, cy, p.z_min_m], "p1": [cx, cy, p.z_max_m],
                 "radius": r, "bsdf": bsdf, **emitter}, p.label_id, p.instance_id)
        T = mi.ScalarTransform4f
        out.add({"type": "disk", "to_world": T().translate([cx, cy, p.z_max_m]).scale([r, r, 1.0]),
                 "bsdf": bsdf}, p.label_id, p.instance_id)
        out.add({"type": "disk", "to_world": T().translate([cx, cy, p.z_min_m]).rotate([1, 0, 0], 180)
                 .scale([r, r, 1.0]), "bsdf": bsdf}, p.label_id, p.instance_id)
    else:  # pragma: no cover - StreetScene only holds these three
        raise FogsimInputError(f"scene: unknown primitive {type(p).__name__}")


def _ground(mi: Any, out: _Shapes, scene: StreetScene, x0: float, x1: float, y0: float, y1: float) -> None:
    g = scene.ground
    strips = sorted(g.strips, key=lambda s: s.y_min_m)
    default = {"type": "diffuse", "reflectance": _rgb(g.default_albedo)}
    cursor = y0
    for s in strips:
        a, b = max(s.y_min_m, y0), min(s.y_max_m, y1)
        if b <= a:
            continue
        if a > cursor:
            out.add({**_rect_dict(mi, x0, x1, cursor, a, 0.0), "bsdf": default}, g.default_label_id, 0)
        bsdf = {"type": "diffuse", "reflectance": _rgb(s.albedo)}
        if s.height_m > 0:
            out.add({**_box_dict(mi, (g.x_min_m, a, 0.0), (g.x_max_m, b, s.height_m)), "bsdf": bsdf},
                    s.label_id, s.instance_id)
            if x0 < g.x_min_m:
                out.add({**_rect_dict(mi, x0, g.x_min_m, a, b, 0.0), "bsdf": bsdf}, s.label_id, s.instance_id)
            if g.x_max_m < x1:
                out.add({**_rect_dict(mi, g.x_max_m, x1, a, b, 0.0), "bsdf": bsdf}, s.label_id, s.instance_id)
        else:
            out.add({**_rect_dict(mi, x0, x1, a, b, 0.0), "bsdf": bsdf}, s.label_id, s.instance_id)
        cursor = max(cursor, b)
    if cursor < y1:
        out.add({**_rect_dict(mi, x0, x1, cursor, y1, 0.0), "bsdf": default}, g.default_label_id, 0)
    # lane markings, on the (flat) strips whose texture is "lanes"
    for m in g.markings:
        host = [s for s in strips if s.texture == "lanes" and s.height_m == 0
                and s.y_min_m <= m.y_m < s.y_max_m]
        if not host:
            continue
        bsdf = {"type": "diffuse", "reflectance": _rgb(m.albedo)}
        ya, yb = m.y_m - m.width_m / 2, m.y_m + m.width_m / 2
        lab = (host[0].label_id, host[0].instance_id)
        if m.dash_length_m <= 0:
            out.add({**_rect_dict(mi, g.x_min_m, g.x_max_m, ya, yb, _MARK_Z_M), "bsdf": bsdf}, *lab)
            continue
        period = m.dash_length_m + m.gap_length_m
        k = math.floor(g.x_min_m / period)
        while k * period < g.x_max_m:
            xa, xb = max(k * period, g.x_min_m), min(k * period + m.dash_length_m, g.x_max_m)
            if xb > xa:
                out.add({**_rect_dict(mi, xa, xb, ya, yb, _MARK_Z_M), "bsdf": bsdf}, *lab)
            k += 1


def _spot(mi: Any, s: Any) -> dict:
    pos = np.asarray(s.position_m)
    d = np.asarray(s.direction)
    up = [1.0, 0.0, 0.0] if abs(d[2]) > 0.9 else [0.0, 0.0, 1.0]
    cone = math.degrees(s.cone_half_angle_rad)
    return {"type": "spot", "to_world": mi.ScalarTransform4f().look_at(
        origin=pos.tolist(), target=(pos + d).tolist(), up=up),
        "intensity": _rgb(s.intensity_cd), "cutoff_angle": cone,
        "beam_width": SPOT_BEAM_FRACTION * cone}


def export_scene(scene: StreetScene, intrinsics: Intrinsics, pose: CameraPose | None = None, *,
                 width: int, height: int, spp: int = 64, lighting: str = "day",
                 medium: Any = None, max_depth: int = DEFAULT_MAX_DEPTH,
                 integrator: dict | None = None,
                 albedo_levels: int | None = ALBEDO_LEVELS, rr_depth: int | str | None = DEFAULT_RR_DEPTH,
                 merge_meshes: bool = False, mi: Any = None) -> ExportedScene:
    """Build the Mitsuba scene dict of a street view.

    Parameters
    ----------
    scene : StreetScene
    intrinsics : Intrinsics
        Square-pixel pinhole with the principal point at the image centre.
    pose : CameraPose or None
        Default ``scene.camera``.
    width, height : int
        Film size in pixels.
    spp : int
        Samples per pixel of the sampler (``independent``).
    lighting : {"day", "night"}
    medium : HomogeneousFog, GridFog or None
        Fog volume (:mod:`fogsim.render.media`); None renders clear air. A bare
        :class:`~fogsim.physics.Fog` is refused (it has no volume): wrap it in
        ``HomogeneousFog(fog)``.
    max_depth : int
        Longest path of the ``volpath`` integrator (-1: unlimited).
    rr_depth : int, "auto" or None
        Path length (>= 1) from which Russian roulette may end paths; None or ``"auto"``
        (default): :func:`resolve_rr_depth`, as late as the fog needs. An int from which the
        light of the fog needs many more events to leave it (:func:`warn_roulette_depth`) warns:
        the image would come out too dark at any practical spp.
    albedo_levels : int or None
        None (default): the scene's albedos exactly. An int ``N >= 2`` snaps each channel to
        ``N`` sRGB levels (:func:`quantise_albedo`): fewer distinct BSDFs, which the vectorised
        variants render faster, but each channel of the linear albedo (what the light transport
        uses) moves by up to :func:`albedo_quantisation_error` (16 levels: -32 % / +40 % over
        albedos 0.02 .. 1, a grey road turned magenta; 256 levels: +-2.2 %).
    integrator : dict or None
        Replace the ``volpath`` integrator (e.g. an ``aov`` integrator for depth / shape ids).
    merge_meshes : bool
        Group the emitter-free mesh shapes (:data:`MESH_SHAPES`) into one ``merge`` node per
        (plugin, BSDF), in a fixed order: what ``load_dict(optimize=True)`` does, but
        reproducibly. The merged shapes lose their own ids (not for
        :attr:`ExportedScene.shape_labels` lookups). Load the dict with ``optimize=False``.
    mi : module or None
        The ``mitsuba`` module with a variant set (default :func:`mitsuba_variant`).

    Returns
    -------
    ExportedScene
    """
    if mi is None:
        from fogsim.render._mitsuba import mitsuba_variant

        mi = mitsuba_variant()
    from fogsim.render.media import check_medium

    pose = _check_view(scene, _check_intrinsics(intrinsics), pose)
    if lighting not in LIGHTINGS:
        raise FogsimInputError(f"lighting={lighting!r}: expected one of {', '.join(LIGHTINGS)}")
    check_size(width, height)
    check_spp(spp)
    max_depth, rr_depth = check_depths(max_depth, rr_depth)
    medium = check_medium(medium)
    given_rr = rr_depth
    fov = camera_fov_deg(intrinsics, width, height)
    cam = np.asarray(pose.position_m)
    camera_in_fog = False
    if medium is not None:
        from fogsim.render.media import check_render_extinction

        check_render_extinction(medium)
        if abs(float(medium.bounds_min_m[2])) < 1e-3 and hasattr(medium, "padded_below"):
            medium = medium.padded_below()  # a bottom face on the ground plane (z = 0)
        camera_in_fog = check_camera_clear_of_volume(cam, medium, intrinsics, width, height)
    rr_depth = resolve_rr_depth(rr_depth, medium)
    if medium is not None and integrator is None:
        warn_roulette_depth(medium, max_depth, rr_depth, auto=given_rr is None)
    sky = check_light_levels(scene, lighting)
    # the same ground in clear and foggy views (it ended at the fog box: ground the labels and
    # depth marked at 0.7-2 km rendered as sky in a +-600 m field)
    e = GROUND_EXTENT_M
    gx0, gy0, gx1, gy1 = cam[0] - e, cam[1] - e, cam[0] + e, cam[1] + e

    albedo_levels = check_albedo_levels(albedo_levels)
    shapes = _Shapes(albedo_levels)
    for p in scene.primitives():
        _primitive(mi, shapes, p)
    _ground(mi, shapes, scene, gx0, gx1, gy0, gy1)

    sensor: dict[str, Any] = {
        "type": "perspective", "fov": fov, "fov_axis": "x", "near_clip": SENSOR_NEAR_CLIP_M,
        "far_clip": SENSOR_FAR_CLIP_M,
        "to_world": camera_to_world(mi, pose),
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }
    d: dict[str, Any] = {"type": "scene"}
    d["integrator"] = integrator if integrator is not None else {
        "type": "volpath", "max_depth": int(max_depth), "rr_depth": int(rr_depth),
        "block_size": SCALAR_BLOCK_SIZE}
    if medium is not None:
        d["fog"] = medium.to_mitsuba(mi)
        if camera_in_fog:  # else the rays start in clear air and enter the fog at the box
            sensor["medium"] = {"type": "ref", "id": "fog"}
        d["fog_volume"] = {**_box_dict(mi, medium.bounds_min_m, medium.bounds_max_m),
                           "bsdf": {"type": "null"}, "interior": {"type": "ref", "id": "fog"}}
    d["sensor"] = sensor
    n_area = sum(1 for v in shapes.items.values() if "emitter" in v)
    if float(sky.max()) > 0:  # an all-black envmap has no sampling distribution (NaN in Mitsuba)
        d["sky"] = {"type": "envmap", "bitmap": mi.Bitmap(sky),
                    "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], 90)}
    if lighting == "day":
        # emitter sampling picks lights by weight; without weights the sun and the sky would be
        # picked once in (2 + number of lamp heads and head/tail lights) and fog renders fill with
        # fireflies: by day they carry almost all the light. Between them, in proportion to the
        # illuminance each gives a horizontal surface (the sun carries ~85 % of a clear day's)
        w = 2.0 * float(max(1, n_area))
        e_sun = max(float(scene.sun.direction[2]), 0.0) * float(
            np.dot(scene.sun.illuminance_lux, (0.2126, 0.7152, 0.0722)))
        e_sky = math.pi * float(np.mean(sky[: sky.shape[0] // 2] @ np.array([0.2126, 0.7152, 0.0722])))
        tot = e_sun + e_sky
        if "sky" in d:
            d["sky"]["sampling_weight"] = w * max(e_sky / tot, 0.05) if tot > 0 else w
        if e_sun > 0:
            d["sun"] = {"type": "directional", "direction": [-c for c in scene.sun.direction],
                        "irradiance": _rgb(scene.sun.illuminance_lux),
                        "sampling_weight": w * max(e_sun / tot, 0.05)}
    else:
        for i, s in enumerate(scene.spot_lights):
            d[f"spot{i:04d}"] = _spot(mi, s)
        for i, p in enumerate(scene.point_lights):
            d[f"point{i:04d}"] = {"type": "point", "position": list(p.position_m),
                                  "intensity": _rgb(p.intensity_cd)}
    d.update(shapes.bsdfs)
    d.update(_merged(shapes.items) if merge_meshes else shapes.items)
    return ExportedScene(scene_dict=d, shape_labels=shapes.labels, lighting=lighting, medium=medium,
                         rr_depth=int(rr_depth) if integrator is None else 0)


#: Shape plugins that Mitsuba 3 builds as triangle meshes (what its ``merge`` shape can merge).
MESH_SHAPES: tuple[str, ...] = ("cube", "rectangle")


def _merged(items: dict[str, dict]) -> dict[str, dict]:
    """``items`` with the emitter-free meshes (:data:`MESH_SHAPES`) grouped per (plugin, BSDF
    reference) into ``merge`` nodes, at the place of the group's first shape; other shapes as
    they are. One plugin and one BSDF per group: all its meshes have the same merge key (BSDF,
    media, emitter, vertex attributes), so Mitsuba's hash table holds one entry per node."""
    groups: dict[tuple[str, str], dict[str, dict]] = {}
    out: dict[str, dict] = {}
    for sid, sh in items.items():
        b = sh.get("bsdf")
        if (sh.get("type") in MESH_SHAPES and "emitter" not in sh and "interior" not in sh
                and "exterior" not in sh and isinstance(b, dict) and b.get("type") == "ref"):
            key = (sh["type"], b["id"])
            g = groups.get(key)
            if g is None:
                g = groups[key] = {"type": "merge"}
                out[f"merge_{sh['type']}_{b['id']}"] = g
            g[sid] = sh
        else:
            out[sid] = sh
    return out


def _near_start_m(intrinsics: Intrinsics, width: int, height: int) -> float:
    """Farthest start (m) of a camera ray ahead of the camera: the near clip over the cosine of the
    image corner's angle to the optical axis (centred principal point)."""
    tx = width / (2.0 * intrinsics.fx)
    ty = height / (2.0 * intrinsics.fy)
    return SENSOR_NEAR_CLIP_M * math.sqrt(1.0 + tx * tx + ty * ty)


def check_camera_clear_of_volume(camera_m: Any, medium: Any, intrinsics: Intrinsics, width: int,
                                 height: int) -> bool:
    """Whether the camera lies inside the fog volume of ``medium`` (the box ``bounds_min_m`` ..
    ``bounds_max_m``); raise if it lies within twice the farthest ray start
    (:data:`SENSOR_NEAR_CLIP_M` over the corner ray's cosine) of the box's surface.

    Camera rays start that far ahead of the camera, so a crossing of the surface nearer than that
    would be missed: from inside, rays up out of a layer would stay in the fog; from outside, rays
    down into it would see none.

    Returns
    -------
    bool
        True: inside (the sensor starts in the medium); False: outside (clear air).
    """
    p = np.asarray(camera_m, np.float64)
    lo = np.asarray(medium.bounds_min_m, np.float64)
    hi = np.asarray(medium.bounds_max_m, np.float64)
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    inside = not bool(np.any(gap > 0))
    dist = float(np.min(np.minimum(p - lo, hi - p))) if inside else float(np.linalg.norm(gap))
    margin = 2.0 * _near_start_m(intrinsics, width, height)
    if dist < margin:
        fmt = lambda v: ", ".join(f"{float(c):g}" for c in v)  # noqa: E731
        raise FogsimInputError(
            f"medium: the camera at ({fmt(p)}) m lies {dist:.3g} m from the surface of the fog "
            f"volume ({fmt(lo)}) .. ({fmt(hi)}) m; expected at least {margin:.3g} m (the path "
            "tracer's rays start that far ahead of the camera and would miss it): move the fog's "
            "top (top_m) or the camera")
    return inside


def check_size(width: Any, height: Any) -> None:
    """Raise unless ``width`` and ``height`` are ints in 2 .. 16384 px."""
    _image_size(width, height, 2, 16384)


def check_spp(spp: Any) -> None:
    """Raise unless ``spp`` is an int in 1 .. 65536 samples per pixel."""
    _int(spp, "spp", 1, 65536, "samples per pixel, an int from 1 to 65536")


def check_albedo_levels(albedo_levels: Any) -> int | None:
    """``albedo_levels`` of :func:`export_scene`: None (exact albedos) or an int >= 2."""
    if albedo_levels is None:
        return None
    return _int(albedo_levels, "albedo_levels", 2, expected="None (exact albedos) or an int >= 2 "
                                                            "(sRGB levels per channel)")


def check_depths(max_depth: Any, rr_depth: Any) -> tuple[int, int | None]:
    """``max_depth`` (an int >= 1, or -1: unlimited) as an int and ``rr_depth`` (an int >= 1, or
    None / ``"auto"``: :func:`resolve_rr_depth`) as an int or None, of the ``volpath``
    integrator."""
    md = _int(max_depth, "max_depth", -1, expected="an int >= 1, or -1 (unlimited)")
    if md == 0:
        raise FogsimInputError("max_depth=0: expected an int >= 1, or -1 (unlimited)")
    if rr_depth is None or (isinstance(rr_depth, str) and rr_depth == "auto"):
        return md, None
    return md, _int(rr_depth, "rr_depth", 1, expected="'auto' or an int >= 1 (the path length from "
                                                         "which Russian roulette may end paths)")


def resolve_rr_depth(rr_depth: int | str | None, medium: Any) -> int:
    """The ``rr_depth`` a view renders with: an int as given; None or ``"auto"``:
    :data:`RR_DEPTH_CLEAR` (2) without fog, else the events after which the light of the fog
    volume has left it, ``ceil(``:func:`fogsim.render.media.roulette_free_depth```)``, between 2
    and :data:`RR_DEPTH_AUTO_MAX`: 19 at MOR 150 m in the default 200 m layer, 164 at 50 m, 656
    at 25 m, 4098 at 10 m (roulette from the 2nd event cost the foggy views nothing in expectation
    but ended the paths of dense fog long before its light came out)."""
    md, rr = check_depths(-1, rr_depth)
    if rr is not None:
        return rr
    if medium is None:
        return RR_DEPTH_CLEAR
    from fogsim.render.media import roulette_free_depth

    need = roulette_free_depth(medium)
    return int(min(max(math.ceil(need), RR_DEPTH_CLEAR), RR_DEPTH_AUTO_MAX))


#: Largest light value the path tracer takes, per RGB channel: sun illuminance (lux), lamp
#: intensity (cd), sky and emitter radiance (cd/m^2). 10^6 times the luminance of the sun's disk
#: (1.6e9 cd/m^2), far above any street; Mitsuba holds light in float32 (max 3.4e38), and a light
#: near that limit overflows on the way (a lamp's ``I / d^2`` at 1 mm is ``1e6 I``; the film adds
#: up to 65,536 samples), so a sun of 1e39 lux rendered only NaN, after the render.
MAX_RENDER_LIGHT = 1.0e15


def check_light_levels(scene: StreetScene, lighting: str) -> np.ndarray:
    """Raise unless every light the path tracer exports for ``lighting`` is at most
    :data:`MAX_RENDER_LIGHT` in every channel: by day the sun (lux) and ``scene.sky`` (cd/m^2), at
    night the spot and point lights (cd) and ``scene.night_sky``, and always the emissive
    primitives (cd/m^2). Returns the sky bitmap (:func:`sky_bitmap`), which it checks."""
    lim = MAX_RENDER_LIGHT

    def check(name: str, value: Any, unit: str) -> None:
        v = np.asarray(value, np.float64)
        worst = float(np.max(v)) if v.size else 0.0
        if not worst <= lim:
            shown = ", ".join(f"{float(c):.6g}" for c in v.ravel()) if v.size <= 3 else f"max {worst:.6g}"
            raise FogsimInputError(f"{name}=({shown}) {unit}: expected at most {lim:g} {unit} per "
                                   "channel in the path tracer (it holds light in float32)")

    with np.errstate(over="ignore", invalid="ignore"):  # a sky of 1e300 cd/m^2 is inf in float32
        sky = sky_bitmap(scene, lighting=lighting)
    which = "scene.night_sky" if lighting == "night" else "scene.sky"
    if not (np.isfinite(sky).all() and float(sky.max(initial=0.0)) <= lim):
        peak = float(np.max(sky)) if np.isfinite(sky).all() else float("inf")
        raise FogsimInputError(f"{which}: its radiance reaches {peak:.6g} cd/m^2: expected at most "
                               f"{lim:g} cd/m^2 in the path tracer (it holds light in float32)")
    if lighting == "day":
        if float(scene.sun.direction[2]) > 0:
            check("scene.sun.illuminance_lux", scene.sun.illuminance_lux, "lux")
    else:
        for i, sp in enumerate(scene.spot_lights):
            check(f"scene.spot_lights[{i}].intensity_cd", sp.intensity_cd, "cd")
        for i, pt in enumerate(scene.point_lights):
            check(f"scene.point_lights[{i}].intensity_cd", pt.intensity_cd, "cd")
    for i, p in enumerate(scene.primitives()):
        if p.material == "emissive":
            check(f"scene.primitives()[{i}] ({type(p).__name__}, label {p.label_id}, instance "
                  f"{p.instance_id}).emission", p.emission, "cd/m^2")
    return sky


def warn_roulette_depth(medium: Any, max_depth: int, rr_depth: int, auto: bool = False) -> None:
    """Warn (``RuntimeWarning``) when Russian roulette from ``rr_depth`` would end the paths of
    ``medium`` long before its light has left the fog: when ``rr_depth + 90`` (a path survives 90
    roulette events of Mitsuba's 0.95 with probability 1 %) is below
    :func:`fogsim.render.media.roulette_free_depth` and ``max_depth`` does not end the paths
    first. ``auto``: ``rr_depth`` came from :func:`resolve_rr_depth` (capped at
    :data:`RR_DEPTH_AUTO_MAX`)."""
    import warnings

    from fogsim.render.media import roulette_free_depth

    need = roulette_free_depth(medium)
    if rr_depth + 90 < need and (max_depth < 0 or max_depth > rr_depth + 90):
        what = f"rr_depth='auto' (capped at {rr_depth})" if auto else f"rr_depth={rr_depth}"
        warnings.warn(f"{what}: the light of this fog needs about {need:.3g} scattering events to "
                      "leave its volume (fogsim.render.media.roulette_free_depth); Russian roulette "
                      "from the given depth keeps almost none of those paths, so the image comes out "
                      "too dark at any practical spp; pass rr_depth (fogsim render --rr-depth) of at "
                      f"least {math.ceil(need)} (each path may then take that many events)",
                      RuntimeWarning, stacklevel=3)
