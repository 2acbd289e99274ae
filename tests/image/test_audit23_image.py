"""Audit 23, fogsim.image: the reference distance convention takes the calibration's pixel origin
(one camera, one image, however it is written), and a 1-pixel-thin image is refused by the
stereoscopic completion with the completion's own message."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.camera.geometry import distance_factor
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image._fused import fog_u8_fused

FX, FY, U0, V0 = 31.0, 29.5, 20.25, 11.75  # u0, v0 1-based (as a Cityscapes JSON stores them)
K1 = Intrinsics(fx=FX, fy=FY, cx=U0, cy=V0, pixel_origin=1)
K0 = Intrinsics(fx=FX, fy=FY, cx=U0 - 1, cy=V0 - 1, pixel_origin=0)  # the same camera, 0-based
SHAPE = (23, 37)


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, SHAPE + (3,), dtype=np.uint8)
    z = rng.uniform(1.0, 400.0, SHAPE)
    z[:3] = np.inf
    return img, z


def test_reference_distance_is_the_same_for_one_camera_in_both_pixel_origins():
    from fogsim.camera.geometry import reference_principal_point

    assert reference_principal_point(K1) == (U0, V0) == reference_principal_point(K0)
    f1 = distance_factor(SHAPE, K1, "reference")
    f0 = distance_factor(SHAPE, K0, "reference")
    assert np.array_equal(f0, f1)  # before: K0 used u0 - 1 against the 1-based grid
    # a 1-based (Cityscapes) camera keeps the reference's formula with u0, v0 as stored, bit for bit
    x = np.arange(1, SHAPE[1] + 1, dtype=np.float64)
    y = np.arange(1, SHAPE[0] + 1, dtype=np.float64)
    octave = np.sqrt((FX ** 2 + ((x[None, :] - U0) ** 2 + (y[:, None] - V0) ** 2)) / FX ** 2)
    assert np.array_equal(f1, octave)
    # the physical convention was already origin-aware
    assert np.array_equal(distance_factor(SHAPE, K0, "physical"), distance_factor(SHAPE, K1, "physical"))


def test_fused_reference_path_is_the_same_for_one_camera_in_both_pixel_origins():
    img, z = _scene()
    outs = []
    for k in (K0, K1):
        t = np.empty(SHAPE)
        d = np.empty(SHAPE)
        foggy, _ = fog_u8_fused(img, z, 0.02, 0.9, mode="reference", intrinsics=k, convention="reference",
                                transmittance_out=t, distance_out=d)
        outs.append((foggy, t, d))
    (a, ta, da), (b, tb, db) = outs
    assert np.array_equal(da, db) and np.array_equal(ta, tb) and np.array_equal(a, b)
    assert np.array_equal(da[np.isfinite(z)], (z * distance_factor(SHAPE, K1, "reference"))[np.isfinite(z)])


def test_cli_reference_mode_same_camera_as_intrinsics_or_fogsim_json(tmp_path):
    from fogsim.cli.main import main
    from fogsim.io.images import read_image_raw, write_image

    img, z = _scene(1)
    write_image(tmp_path / "c.png", img)
    np.save(tmp_path / "z.npy", np.where(np.isfinite(z), z, 0.0))
    cam = {"fx": FX, "fy": FY, "cx": U0, "cy": V0, "pixel_origin": 1}
    (tmp_path / "cam1.json").write_text(json.dumps(cam))
    common = [str(tmp_path / "c.png"), "--depth", str(tmp_path / "z.npy"), "--mode", "reference",
              "--beta", "0.02"]
    assert main(["image", *common, "--camera", str(tmp_path / "cam1.json"), "-o", str(tmp_path / "a.png"),
                 "--transmittance", str(tmp_path / "ta.png")]) == 0
    assert main(["image", *common, "--intrinsics", f"{FX},{FY},{U0 - 1},{V0 - 1}", "-o",
                 str(tmp_path / "b.png"), "--transmittance", str(tmp_path / "tb.png")]) == 0
    assert np.array_equal(read_image_raw(tmp_path / "ta.png"), read_image_raw(tmp_path / "tb.png"))
    assert np.array_equal(read_image_raw(tmp_path / "a.png"), read_image_raw(tmp_path / "b.png"))


@pytest.mark.parametrize("h, w", [(1, 2048), (1024, 1), (2, 2)])
def test_thin_image_is_refused_in_the_completion_terms(h, w):
    from fogsim.image.depth_completion import complete_depth_stereoscopic

    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    raw = np.full((h, w), 256 * 8 + 1, np.uint16)  # disparity 8 px
    k = Intrinsics(fx=2268.36, fy=2225.54, cx=w / 2, cy=h / 2, pixel_origin=1, baseline_m=0.22)
    with pytest.raises(FogsimInputError) as exc:
        complete_depth_stereoscopic(left, left.copy(), raw, k)
    msg = str(exc.value)
    assert msg == (f"left: a {w}x{h} image is too small for stereoscopic completion (its 2048 "
                   "superpixels need at least 2 pixels per side, 512 pixels and a grid of them); "
                   "use the nearest completion")


def test_cli_thin_image_names_the_file_and_the_completion(tmp_path, capsys):
    from fogsim.cli.main import main
    from fogsim.io.images import write_image

    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (1, 2048, 3), dtype=np.uint8)
    write_image(tmp_path / "l.png", left)
    write_image(tmp_path / "r.png", left)
    write_image(tmp_path / "disp.png", np.full((1, 2048), 256 * 8 + 1, np.uint16))
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 2268.36, "fy": 2225.54, "cx": 1024.0, "cy": 0.0,
                                                   "baseline_m": 0.22}))
    rc = main(["image", str(tmp_path / "l.png"), "--disparity", str(tmp_path / "disp.png"), "--right",
               str(tmp_path / "r.png"), "--camera", str(tmp_path / "cam.json"), "--completion",
               "stereoscopic", "--beta", "0.01", "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2
    # before: "image: image of shape (1, 2048, 3) is too small for superpixels"
    assert err.startswith(f"fogsim image: error: {tmp_path / 'l.png'}: a 2048x1 image is too small for "
                          "stereoscopic completion")
    assert "2 pixels per side" in err and "--completion nearest" in err
    assert not (tmp_path / "o.png").exists()
