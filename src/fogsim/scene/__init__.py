"""Procedural urban street scenes and a fast numba ray caster.

* :mod:`fogsim.scene.model` -- the scene model: objects, materials, lights, camera pose;
* :mod:`fogsim.scene.street` -- the procedural generator (:func:`generate_street_scene`);
* :mod:`fogsim.scene.raycast` -- ray casting (:func:`cast_rays`, used by the LiDAR simulation and
  by :mod:`fogsim.render`) and the camera view :func:`render_camera`;
* :mod:`fogsim.scene.shading` -- materials, procedural textures and lighting of ray hits;
* :mod:`fogsim.scene.labels` -- Cityscapes label ids and colours.

>>> from fogsim.scene import generate_street_scene, render_camera
>>> scene = generate_street_scene(0)
>>> view = render_camera(scene, width=128, height=64)
>>> view.rgb_srgb.shape, view.label_ids.shape, view.distance_m.dtype
((64, 128, 3), (64, 128), dtype('float64'))
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["labels", "model", "raycast", "shading", "sky", "street"],
    submod_attrs={
        "labels": [
            "LABELS", "Label", "colorize_labels", "label_palette",
        ],
        "raycast": [
            "GROUND_HIT", "NO_HIT", "CameraRender", "RayHits", "cast_rays", "default_intrinsics",
            "render_camera",
        ],
        "model": [
            "MATERIALS", "TEXTURES", "Box", "CameraPose", "Cylinder", "Ground", "GroundStrip",
            "LaneMarking", "PointLight", "Sphere", "SpotLight", "StreetScene", "Sun",
        ],
        "sky": [
            "Sky",
        ],
        "street": [
            "generate_street_scene",
        ],
    },
)

__all__ = [
    "GROUND_HIT", "LABELS", "MATERIALS", "NO_HIT", "TEXTURES", "Box", "CameraPose", "CameraRender",
    "Cylinder", "Ground", "GroundStrip", "Label", "LaneMarking", "PointLight", "RayHits", "Sphere",
    "Sky", "SpotLight", "StreetScene", "Sun", "cast_rays", "colorize_labels", "default_intrinsics",
    "generate_street_scene", "label_palette", "render_camera",
]
