"""Volumetric ground truth: path-traced fog with Mitsuba 3 (optional extra ``fogsim[mitsuba]``).

Nothing here imports Mitsuba at module load; it is imported (and a variant chosen) on the first
render. ``fogsim.render.media`` is pure numpy.

>>> from fogsim.physics import Fog
>>> from fogsim.render import HomogeneousFog, render_view
>>> from fogsim.scene import generate_street_scene
>>> r = render_view(generate_street_scene(0), width=256, height=128, spp=16,
...                 medium=HomogeneousFog(Fog.from_mor(150.0)))  # doctest: +SKIP
"""

from fogsim.render._mitsuba import VARIANTS, llvm_available, mitsuba_variant
from fogsim.render.media import (FOG_KINDS, GridFog, HomogeneousFog, height_exponential_fog,
                                 make_fog_medium, noise_bank_fog)
from fogsim.render.mitsuba_scene import LIGHTINGS, ExportedScene, export_scene
from fogsim.render.render import (TONE_CURVES, RenderResult, camera_json, cityscapes_instance_ids,
                                  mitsuba_aovs, render_view, surface_aovs, tonemap, write_view)

__all__ = [
    "FOG_KINDS", "LIGHTINGS", "TONE_CURVES", "VARIANTS", "ExportedScene", "GridFog", "HomogeneousFog",
    "RenderResult", "camera_json", "cityscapes_instance_ids", "export_scene", "height_exponential_fog",
    "llvm_available", "make_fog_medium", "mitsuba_aovs", "mitsuba_variant", "noise_bank_fog",
    "render_view", "surface_aovs", "tonemap", "write_view",
]
