"""Fog in 3D Gaussian-splatting scenes (numpy/numba, CPU; docs/splatting.md).

* :mod:`fogsim.splat.model` -- :class:`Splats` (3DGS Gaussians, SH colour, labels);
* :mod:`fogsim.splat.ply` -- fogsim's own reader/writer of the 3DGS ``.ply`` layout;
* :mod:`fogsim.splat.build` -- splats of a procedural street (:func:`splats_from_scene`);
* :mod:`fogsim.splat.trajectory` -- camera poses along a path, or from a JSON file;
* :mod:`fogsim.splat.frame` -- a trained scene's units and up axis -> fogsim's frame
  (:class:`SceneFrame`), INRIA 3DGS ``cameras.json``;
* :mod:`fogsim.splat.render` -- the EWA tile rasteriser (:func:`render_splats`);
* :mod:`fogsim.splat.fog` -- fog composited through the splats for any fog medium (one
  transmittance per splat by default, per pixel and splat with ``method="exact"``), and the
  screen-space approximation (:func:`render_fog`).

>>> from fogsim.splat import render_fog, splats_from_scene
>>> from fogsim.scene import generate_street_scene
>>> from fogsim.physics import Fog
>>> built = splats_from_scene(generate_street_scene(0), width=64, height=32)
>>> r = render_fog(built.splats, Fog.from_mor(100.0), built.intrinsics, built.poses[0],
...                airlight=0.8, background=built.background(built.poses[0]))
>>> r.foggy_rgb_linear.shape
(32, 64, 3)
"""

import lazy_loader as _lazy

__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["build", "fog", "frame", "model", "ply", "render", "trajectory"],
    submod_attrs={
        "build": ["BuiltSplats", "splats_from_scene"],
        "frame": ["SceneFrame", "read_inria_cameras"],
        "fog": ["fog_terms", "fog_screen_space", "render_fog"],
        "model": ["SH_C0", "Splats", "eval_sh", "rgb_to_sh_dc"],
        "ply": ["read_ply", "write_ply"],
        "render": ["SplatRender", "render_splats"],
        "trajectory": ["cameras_from_json", "poses_from_json", "straight_trajectory"],
    },
)

__all__ = [
    "SH_C0", "BuiltSplats", "SceneFrame", "SplatRender", "Splats", "cameras_from_json", "eval_sh",
    "fog_screen_space", "fog_terms", "poses_from_json", "read_inria_cameras", "read_ply",
    "render_fog", "render_splats", "rgb_to_sh_dc", "splats_from_scene", "straight_trajectory",
    "write_ply",
]
