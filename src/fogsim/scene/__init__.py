"""Procedural urban street scenes and a fast numba ray caster.

>>> from fogsim.scene import generate_street_scene, render_camera
>>> scene = generate_street_scene(0)
>>> view = render_camera(scene, width=1024, height=512)  # doctest: +SKIP
"""

from fogsim.scene.labels import LABELS, Label, colorize_labels, label_palette
from fogsim.scene.raycast import (
    GROUND_HIT,
    NO_HIT,
    CameraRender,
    RayHits,
    cast_rays,
    default_intrinsics,
    render_camera,
)
from fogsim.scene.street import (
    MATERIALS,
    TEXTURES,
    Box,
    CameraPose,
    Cylinder,
    Ground,
    GroundStrip,
    LaneMarking,
    PointLight,
    Sphere,
    SpotLight,
    StreetScene,
    Sun,
    generate_street_scene,
)

__all__ = [
    "GROUND_HIT", "LABELS", "MATERIALS", "NO_HIT", "TEXTURES", "Box", "CameraPose", "CameraRender",
    "Cylinder", "Ground", "GroundStrip", "Label", "LaneMarking", "PointLight", "RayHits", "Sphere",
    "SpotLight", "StreetScene", "Sun", "cast_rays", "colorize_labels", "default_intrinsics",
    "generate_street_scene", "label_palette", "render_camera",
]
