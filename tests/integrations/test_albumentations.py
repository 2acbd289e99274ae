"""fogsim.integrations.albumentations.PhysicalFog produces what fogsim.image.fog_image produces."""

from __future__ import annotations

import numpy as np
import pytest

A = pytest.importorskip("albumentations")

from fogsim.augment import FixedBeta, LogUniformBeta, UniformMOR, cmada_curriculum  # noqa: E402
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
    aug = A.Compose([PhysicalFog(UniformMOR(150, 600), depth_type="z", intrinsics=K, mode=mode, p=1.0)],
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
    mk = lambda: A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(FixedBeta(0.02), depth_type="distance", p=1.0)],  # noqa: E731
                           additional_targets={"depth": "mask"}, seed=5)
    a, b = mk()(image=img, depth=depth), mk()(image=img, depth=depth)
    assert np.array_equal(a["image"], b["image"])
    ref = fog_image(img[:, ::-1].copy(), distance_m=depth[:, ::-1].copy(), beta=0.02)
    assert np.array_equal(a["image"], ref.foggy)


def test_curriculum_stage_and_probability():
    img, depth = _data(2)
    cur = cmada_curriculum()
    t = PhysicalFog(cur, depth_type="distance", p=1.0)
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
    aug = A.Compose([PhysicalFog(0.01, depth_type="distance", p=1.0)], seed=0)
    with pytest.raises(FogsimInputError, match="depth: missing"):
        aug(image=img)
    with pytest.raises(FogsimInputError, match="does not match the image"):
        aug(image=img, depth=depth[:-1])
    with pytest.raises(FogsimInputError, match="expected float metres"):
        aug(image=img, depth=np.nan_to_num(depth, posinf=0).astype(np.uint16))
    with pytest.raises(FogsimInputError, match="intrinsics"):
        PhysicalFog(0.01, depth_type="z")
    with pytest.raises(FogsimInputError, match="give the fog density once"):
        PhysicalFog(0.01, mor_range=(100, 200), depth_type="distance")
    with pytest.raises(FogsimInputError, match="invalid='error'"):
        A.Compose([PhysicalFog(0.01, depth_type="distance", p=1.0, invalid="error")])(
            image=img, depth=np.where(depth > 300, np.nan, depth))


def test_p_defaults_as_albumentations_transforms():
    assert PhysicalFog(0.01, depth_type="distance").p == A.RandomFog().p == 0.5


def _rt(aug):
    return A.from_dict(A.to_dict(aug))


@pytest.mark.parametrize("spec", [
    {"beta": UniformMOR(150, 600)},
    {"beta": {"type": "UniformMOR", "low_m": 150, "high_m": 600}},
    {"mor_range": (150, 600)},
    {"beta_range": (0.005, 0.02)},
    {"beta": LogUniformBeta(0.002, 0.05, contrast=0.02)},
    {"beta": cmada_curriculum()},
])
def test_to_dict_from_dict_keeps_every_setting(spec):
    img, depth = _data(4)
    t = PhysicalFog(**spec, depth_type="z", intrinsics=K, mode="reference", refine="none",
                    angstrom_exponent=0.5, zero_is_invalid=False, p=0.8)
    aug = A.Compose([t], additional_targets={"depth": "mask"}, seed=7, save_applied_params=True)
    back = _rt(aug)
    t2 = back.transforms[0]
    assert type(t2) is PhysicalFog and t2 is not t
    assert t2.sampler.config() == t.sampler.config()
    assert t2.intrinsics == K and t2.depth_type == "z" and t2.mode == "reference"
    assert (t2.p, t2.angstrom_exponent, t2.refine, t2.zero_is_invalid) == (0.8, 0.5, "none", False)
    # the restored pipeline draws and applies what the original does
    back = A.Compose(back.transforms, additional_targets={"depth": "mask"}, seed=7, save_applied_params=True)
    a, b = aug(image=img, depth=depth), back(image=img, depth=depth)
    assert np.array_equal(a["image"], b["image"])
    assert a["applied_transforms"] == b["applied_transforms"]


def test_uniform_mor_round_trips_as_itself_not_the_preset():
    t = _rt(A.Compose([PhysicalFog(UniformMOR(150, 600), depth_type="distance")])).transforms[0]
    assert isinstance(t.sampler, UniformMOR) and (t.sampler.low_m, t.sampler.high_m) == (150, 600)


def test_yaml_save_load_and_yaml_sampler(tmp_path):
    yaml = pytest.importorskip("yaml")
    aug = A.Compose([A.HorizontalFlip(), PhysicalFog(mor_range=(150, 600), depth_type="z", intrinsics=K)],
                    additional_targets={"depth": "mask"})
    path = tmp_path / "aug.yaml"
    A.save(aug, str(path), data_format="yaml")
    t = A.load(str(path), data_format="yaml").transforms[1]
    assert isinstance(t.sampler, UniformMOR) and t.intrinsics == K and t.mor_range == (150, 600)
    # a hand-written YAML with a plain-dict sampler and list intrinsics
    doc = yaml.safe_load(path.read_text())
    doc["transform"]["transforms"][1].update(mor_range=None, beta={"type": "LogUniformBeta",
                                             "low_per_m": 0.002, "high_per_m": 0.05},
                                             intrinsics=[60.0, 60.0, 30.0, 20.0])
    path.write_text(yaml.safe_dump(doc))
    t = A.load(str(path), data_format="yaml").transforms[1]
    assert t.sampler.config()["distribution"] == "LogUniformBeta" and t.intrinsics.fx == 60.0


def test_replay_applies_the_same_fog_to_another_samples_depth():
    img, depth = _data(5)
    img2, depth2 = _data(6)
    aug = A.ReplayCompose([A.HorizontalFlip(p=0.5), PhysicalFog(mor_range=(150, 600),
                                                                depth_type="distance", p=1.0)],
                          additional_targets={"depth": "mask"})
    out = aug(image=img, depth=depth)
    rec = out["replay"]["transforms"][1]
    assert rec["applied"] and "depth" not in str(sorted(rec["params"]))  # only the fog is saved
    again = A.ReplayCompose.replay(out["replay"], image=img, depth=depth)
    assert np.array_equal(again["image"], out["image"])
    other = A.ReplayCompose.replay(out["replay"], image=img2, depth=depth2)
    flip = out["replay"]["transforms"][0]["applied"]
    f = (lambda a: a[:, ::-1].copy()) if flip else (lambda a: a)
    ref = fog_image(f(img2), distance_m=f(depth2), beta=rec["params"]["beta_per_m"])
    assert np.array_equal(other["image"], ref.foggy)


def test_images_batch_takes_one_depth_per_image_or_a_shared_one():
    img, depth = _data(7)
    img2, depth2 = _data(8)
    aug = A.Compose([PhysicalFog(0.02, depth_type="distance", p=1.0)], seed=0, save_applied_params=True)
    out = aug(images=np.stack([img, img2]), depth=np.stack([depth, depth2]))
    for i, (im, d) in enumerate([(img, depth), (img2, depth2)]):
        assert np.array_equal(out["images"][i], fog_image(im, distance_m=d, beta=0.02).foggy)
    assert len(dict(out["applied_transforms"])["PhysicalFog"]["airlight"]) == 2
    shared = aug(images=np.stack([img, img2]), depth=depth)
    assert np.array_equal(shared["images"][1], fog_image(img2, distance_m=depth, beta=0.02).foggy)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float_images_are_srgb_encoded_and_stay_float(dtype):
    from fogsim.image import compose_fog, estimate_airlight_reference

    img, depth = _data(9)
    x = (img / 255.0).astype(dtype)
    out = A.Compose([PhysicalFog(0.01, depth_type="distance", p=1.0)], seed=0)(image=x, depth=depth)["image"]
    assert out.dtype == dtype and out.shape == x.shape
    L = estimate_airlight_reference(x).value
    ref = compose_fog(x, np.exp(-0.01 * depth), L, mode="physical", output="float")
    assert np.abs(out - ref).max() < 1e-5
    # and agrees with the uint8 path within 8-bit rounding
    u8 = A.Compose([PhysicalFog(0.01, depth_type="distance", p=1.0)], seed=0)(image=img, depth=depth)["image"]
    assert np.abs(out * 255.0 - u8).max() <= 1.0


def test_zero_depth_is_no_measurement_by_default():
    img, depth = _data(10)
    sparse = depth.copy()
    sparse[::2, ::2] = 0.0  # LiDAR-projected: holes
    aug = lambda **kw: A.Compose([PhysicalFog(0.02, depth_type="distance", p=1.0, **kw)], seed=0)  # noqa: E731
    out = aug()(image=img, depth=sparse)["image"]
    filled = fog_image(img, distance_m=np.where(sparse == 0, np.nan, sparse), beta=0.02).foggy
    assert np.array_equal(out, filled)
    as_metres = aug(zero_is_invalid=False)(image=img, depth=sparse)["image"]
    assert np.array_equal(as_metres[::2, ::2], img[::2, ::2])  # 0 m: no fog at those pixels


def test_an_unregistered_depth_in_a_compose_is_warned_once():
    """albumentations passes an unregistered key through: a flip before the fog moved the image
    but not its depth, and the fog followed the unflipped depth without a word."""
    import warnings

    img, depth = _data(11)
    aug = A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(0.02, depth_type="distance", p=1.0)], seed=0)
    with pytest.warns(UserWarning, match=r"depth: not a registered target.*additional_targets"):
        aug(image=img, depth=depth)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        aug(image=img, depth=depth)  # once per instance
        ok = A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(0.02, depth_type="distance", p=1.0)],
                       additional_targets={"depth": "mask"}, seed=0)
        out = ok(image=img, depth=depth)
        want = fog_image(np.ascontiguousarray(img[:, ::-1]), distance_m=depth[:, ::-1].copy(),
                         beta=0.02).foggy
        assert np.array_equal(out["image"], want)
        PhysicalFog(0.02, depth_type="distance", p=1.0)(image=img, depth=depth)  # alone: no flip


def test_normalised_depth_is_refused_as_on_the_torch_path():
    img, _ = _data(12)
    aug = A.Compose([PhysicalFog(0.02, depth_type="distance", p=1.0)],
                    additional_targets={"depth": "mask"}, seed=0)
    with pytest.raises(FogsimInputError, match=r"depth: every finite value is <= 1.*metres"):
        aug(image=img, depth=np.full(img.shape[:2], 0.5))


def test_a_depth_in_the_built_in_mask_target_is_not_warned():
    import warnings

    img, depth = _data(13)
    aug = A.Compose([A.HorizontalFlip(p=1.0), PhysicalFog(0.02, depth_key="mask",
                                                          depth_type="distance", p=1.0)], seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = aug(image=img, mask=depth)
    want = fog_image(np.ascontiguousarray(img[:, ::-1]), distance_m=depth[:, ::-1].copy(), beta=0.02).foggy
    assert np.array_equal(out["image"], want)
