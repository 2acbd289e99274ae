"""fogsim.integrations.albumentations.PhysicalFog produces what fogsim.image.fog_image produces."""

from __future__ import annotations

import numpy as np
import pytest

A = pytest.importorskip("albumentations")

from fogsim.augment import FixedBeta, UniformMOR, cmada_curriculum  # noqa: E402
from fogsim.camera.intrinsics import Intrinsics  # noqa: E402
from fogsim.errors import FogsimInputError  # noqa: E402
from fogsim.image import fog_image  # noqa: E402
from fogsim.integrations.albumentations import PhysicalFog  # noqa: E402

K = Intrinsics(fx=60.0, fy=60.0, cx=30.0, cy=20.0)


def _data(seed=0, h=40, w=60):
    rng = np.random.default_rng(seed)
    img = (rng.random((h, w, 3)) * 255).astype(np.uint8)
    depth = rng.uniform(4.0, 400.0, (h, w))
    depth[:5] = np.inf
    return img, depth


@pytest.mark.parametrize("mode", ["physical", "reference"])
def test_matches_fog_image_with_the_applied_beta(mode):
    img, depth = _data()
    aug = A.Compose([PhysicalFog(UniformMOR(150, 600), depth_type="z", intrinsics=K, mode=mode)],
                    additional_targets={"depth": "mask"}, seed=3, save_applied_params=True)
    out = aug(image=img, depth=depth)
    (name, params), = out["applied_transforms"]
    assert name == "PhysicalFog" and 150 <= params["mor_m"] <= 600
    ref = fog_image(img, depth, beta=params["beta_per_m"], intrinsics=K, mode=mode)
    assert np.array_equal(out["image"], ref.foggy)
    assert params["airlight"] == [float(v) for v in ref.airlight.value]
    assert np.array_equal(out["depth"], depth)  # the depth passes through unchanged


def test_seeded_and_moves_with_spatial_transforms():
    img, depth = _data(1)
    mk = lambda: A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(FixedBeta(0.02), depth_type="distance")],  # noqa: E731
                           additional_targets={"depth": "mask"}, seed=5)
    a, b = mk()(image=img, depth=depth), mk()(image=img, depth=depth)
    assert np.array_equal(a["image"], b["image"])
    ref = fog_image(img[:, ::-1].copy(), distance_m=depth[:, ::-1].copy(), beta=0.02)
    assert np.array_equal(a["image"], ref.foggy)


def test_curriculum_stage_and_probability():
    img, depth = _data(2)
    cur = cmada_curriculum()
    t = PhysicalFog(cur, depth_type="distance")
    aug = A.Compose([t], seed=0)
    aug(image=img, depth=depth)
    assert t.params["beta_per_m"] == 0.005
    cur.set_stage(2)
    aug(image=img, depth=depth)
    assert t.params["beta_per_m"] == 0.02
    off = A.Compose([PhysicalFog(0.02, depth_type="distance", p=0.0)], seed=0)
    assert np.array_equal(off(image=img, depth=depth)["image"], img)


def test_bad_input():
    img, depth = _data(3)
    aug = A.Compose([PhysicalFog(0.01, depth_type="distance")], seed=0)
    with pytest.raises(FogsimInputError, match="depth: missing"):
        aug(image=img)
    with pytest.raises(FogsimInputError, match="does not match the image"):
        aug(image=img, depth=depth[:-1])
    with pytest.raises(FogsimInputError, match="expected float metres"):
        aug(image=img, depth=np.nan_to_num(depth, posinf=0).astype(np.uint16))
    with pytest.raises(FogsimInputError, match="intrinsics"):
        PhysicalFog(0.01, depth_type="z")
