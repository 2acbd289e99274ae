"""Camera-image fog: transmittance, refinement, atmospheric light, composition, the one-call API."""

from fogsim.image.airlight import (
    AirlightEstimate,
    dark_channel,
    estimate_airlight,
    estimate_airlight_dcp,
    estimate_airlight_reference,
)
from fogsim.image.compose import compose_fog, to_uint8
from fogsim.image.dbf import dbf_labels_from_instance_ids, dual_bilateral_filter
from fogsim.image.depth_completion import (
    CompletionResult,
    complete_depth_nearest,
    complete_depth_stereoscopic,
    photo_consistency_mask,
)
from fogsim.image.depth_fill import fill_invalid_nearest
from fogsim.image.guided_filter import guided_filter
from fogsim.image.lab import rgb_to_lab_matlab
from fogsim.image.light_detection import detect_lights
from fogsim.image.lights import LightSource, lights_from_scene, read_lights_json
from fogsim.image.night import NightConfig
from fogsim.image.pipeline import (CONFIGS, FOGGY_CITYSCAPES, FOGGY_CITYSCAPES_DBF, FOGGY_SYNSCAPES,
                                   NIGHT, PHYSICAL, FogConfig, FogImageResult, ImageGeometry, compose,
                                   fog_image, get_config, refine_transmittance)
from fogsim.image.slic import slic_achanta

__all__ = [
    "CONFIGS", "FOGGY_CITYSCAPES", "FOGGY_CITYSCAPES_DBF", "FOGGY_SYNSCAPES", "NIGHT", "PHYSICAL",
    "LightSource", "NightConfig", "detect_lights", "lights_from_scene", "read_lights_json",
    "FogConfig", "ImageGeometry", "get_config",
    "AirlightEstimate", "CompletionResult", "FogImageResult", "complete_depth_nearest",
    "complete_depth_stereoscopic", "compose", "compose_fog", "dark_channel",
    "dbf_labels_from_instance_ids", "dual_bilateral_filter",
    "estimate_airlight", "estimate_airlight_dcp", "estimate_airlight_reference",
    "fill_invalid_nearest", "fog_image", "guided_filter", "photo_consistency_mask",
    "refine_transmittance", "rgb_to_lab_matlab", "slic_achanta", "to_uint8",
]
