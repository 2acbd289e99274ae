"""Volumetric ground truth: path-traced fog with Mitsuba 3 (optional extra ``fogsim[mitsuba]``).

Nothing here imports Mitsuba at module load; it is imported (and a variant chosen) on the first
render. ``fogsim.render.media`` is pure numpy.

>>> from fogsim.physics import Fog
>>> from fogsim.render import HomogeneousFog, render_view
>>> from fogsim.scene import generate_street_scene
>>> r = render_view(generate_street_scene(0), width=256, height=128, spp=16,
...                 medium=HomogeneousFog(Fog.from_mor(150.0)))  # doctest: +SKIP
"""

import lazy_loader as _lazy

# Lazy (SPEC 1): submodules and names are imported on first attribute access, so importing the
# package stays cheap (no numba kernels, SciPy, OpenCV or optional extras until needed).
__getattr__, __dir__, _ = _lazy.attach(
    __name__,
    submodules=["_mitsuba", "cache", "denoise", "exposure", "media", "mitsuba_scene", "render"],
    submod_attrs={
        "_mitsuba": [
            "VARIANTS", "llvm_available", "mitsuba_variant",
        ],
        "exposure": [
            "auto_exposure", "exposure_from_ev",
        ],
        "media": [
            "FOG_KINDS", "GridFog", "HomogeneousFog", "height_exponential_fog", "make_fog_medium",
            "noise_bank_fog",
        ],
        "denoise": [
            "DENOISE_QUALITIES", "feature_buffers",
        ],
        "mitsuba_scene": [
            "LIGHTINGS", "ExportedScene", "export_scene",
        ],
        "render": [
            "TONE_CURVES", "RenderResult", "camera_json", "cityscapes_instance_ids", "mitsuba_aovs",
            "relative_standard_error", "render_view", "surface_aovs", "tonemap", "write_view",
        ],
    },
)

__all__ = [
    "DENOISE_QUALITIES", "FOG_KINDS", "auto_exposure", "exposure_from_ev", "LIGHTINGS", "TONE_CURVES", "VARIANTS", "ExportedScene",
    "GridFog", "HomogeneousFog", "RenderResult", "camera_json", "cityscapes_instance_ids",
    "denoise", "export_scene", "feature_buffers", "height_exponential_fog", "llvm_available",
    "make_fog_medium", "mitsuba_aovs", "mitsuba_variant", "noise_bank_fog",
    "relative_standard_error", "render_view", "surface_aovs", "tonemap", "write_view",
]
