"""Where the scene names live: the model (fogsim.scene.model), the generator (fogsim.scene.street),
ray casting (fogsim.scene.raycast) and shading (fogsim.scene.shading); the pre-0.2 module paths
keep importing the same objects."""

from __future__ import annotations

from pathlib import Path

from fogsim import scene
from fogsim.scene import model, raycast, shading, street

MODEL_NAMES = ["MATERIALS", "TEXTURES", "Box", "CameraPose", "Cylinder", "Ground", "GroundStrip",
               "LaneMarking", "PointLight", "Sphere", "SpotLight", "StreetScene", "Sun"]
RAYCAST_NAMES = ["GROUND_HIT", "NO_HIT", "CameraRender", "RayHits", "cast_rays", "default_intrinsics",
                 "render_camera"]


def test_old_street_path_reexports_the_model():
    for name in MODEL_NAMES:
        assert getattr(street, name) is getattr(model, name) is getattr(scene, name), name
    assert street.generate_street_scene is scene.generate_street_scene


def test_raycast_keeps_its_public_names():
    for name in RAYCAST_NAMES:
        assert getattr(raycast, name) is getattr(scene, name), name
    assert sorted(raycast.__all__) == sorted(RAYCAST_NAMES)


def test_layering_model_knows_no_renderer():
    # the model imports neither the ray caster nor the shading kernels (nor numba)
    src = Path(model.__file__).read_text(encoding="utf-8")
    for mod in ("raycast", "shading", "street", "numba"):
        assert f"import {mod}" not in src and f".{mod} import" not in src, mod
    # shading casts no rays itself: it only asks the caller's occlusion callable
    src = Path(shading.__file__).read_text(encoding="utf-8")
    assert "from fogsim.scene.raycast" not in src.split("if TYPE_CHECKING:")[0]
