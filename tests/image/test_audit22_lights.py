"""Audit 22, night lights: clipped red and green lamps are detected and get their heads; a colour
label image is refused; a blob implying an impossible intensity (a far finite sky depth) is
skipped with one warning instead of failing the image."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from fogsim import Fog
from fogsim.camera.intrinsics import Intrinsics
from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.image import NIGHT, ImageGeometry, fog_image
from fogsim.image.light_detection import detect_lights
from fogsim.image.lights import LightSource
from fogsim.image.night import light_heads, pixel_solid_angles
from fogsim.physics.color import REC709_LUMINANCE_WEIGHTS, srgb_uint8_to_linear_lut

K = Intrinsics(200.0, 200.0, 127.5, 63.5)
RED, GREEN, WHITE = (255, 40, 20), (60, 255, 120), (255, 255, 255)
COLS = (40, 100, 160)  # the lamps' first columns (rows 40..45, 6x6 px)


def _lamps() -> np.ndarray:
    img = np.full((128, 256, 3), 10, np.uint8)
    for c, col in zip(COLS, (RED, GREEN, WHITE)):
        img[40:46, c:c + 6] = col
    return img


def _at(c0: int, z: float = 20.0) -> LightSource:
    """A zero-intensity light at the centre of the lamp drawn from column c0, z m away."""
    u, v = c0 + 2.5, 42.5
    return LightSource(((u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z), 0.0)


def test_clipped_red_and_green_lamps_are_detected_with_their_colour():
    found = sorted(detect_lights(_lamps(), K, depth_m=np.full((128, 256), 20.0)), key=lambda li: li.pixel[0])
    assert [li.pixel for li in found] == [(42.5, 42.5), (102.5, 42.5), (162.5, 42.5)]
    red, green, white = found
    # all three are clipped: the assumed luminance 2e5 cd/m^2 over their pixels' solid angles,
    # I = E D^2 in cd whatever the colour; the colour is the blob's own
    rows, cols = np.mgrid[40:46, 0:6]
    for li, c0 in zip(found, COLS):
        e = 2e5 * float(np.sum(pixel_solid_angles((128, 256), K, rows.ravel(), cols.ravel() + c0)))
        assert li.luminous_intensity_cd == pytest.approx(e * float(np.dot(li.position_m, li.position_m)),
                                                         rel=1e-9)
    assert red.intensity_cd[0] > 10 * max(red.intensity_cd[1:])
    assert green.intensity_cd[1] > 2 * max(green.intensity_cd[0], green.intensity_cd[2])
    np.testing.assert_allclose(white.intensity_cd, [white.luminous_intensity_cd] * 3)
    # the label filter keeps the traffic light although it is red
    labels = np.full((128, 256), 11, np.uint8)
    labels[38:48, 38:48] = 19
    (li,) = detect_lights(_lamps(), K, depth_m=np.full((128, 256), 20.0), labels=labels)
    assert li.pixel == (42.5, 42.5)


def test_an_unclipped_red_lamp_counts_by_its_brightest_channel_with_its_own_luminance():
    img = np.full((64, 64, 3), 10, np.uint8)
    img[30:33, 30:33] = (250, 0, 0)  # linear 0.956 in red (>= 0.9), luminance 0.20: not clipped
    k = Intrinsics(100.0, 100.0, 31.5, 31.5)
    (li,) = detect_lights(img, k, distance_m=np.full((64, 64), 10.0), white_nits=10.0)
    y = float(srgb_uint8_to_linear_lut()[250]) * REC709_LUMINANCE_WEIGHTS[0] * 10.0  # cd/m^2
    rows, cols = np.mgrid[30:33, 30:33]
    e = float(np.sum(y * pixel_solid_angles((64, 64), k, rows.ravel(), cols.ravel())))
    assert li.luminous_intensity_cd == pytest.approx(e * 10.0 ** 2, rel=1e-6)
    assert li.intensity_cd[1] == li.intensity_cd[2] == 0.0


def test_red_and_green_lamp_heads_against_the_sky_are_found():
    lights = [_at(c) for c in COLS]
    sky = np.full((128, 256), np.inf)
    heads = light_heads(_lamps(), sky, K, lights)
    assert (heads.irradiance > 0).any(axis=1).tolist() == [True, True, True]
    own = heads.owner_map
    for i, c in enumerate(COLS):
        assert (own[40:46, c:c + 6] == i).all() and (own == i).sum() == 36
        np.testing.assert_allclose(heads.background[i], srgb_uint8_to_linear_lut()[10])  # the dark sky
    # a clipped channel qualifies at any threshold; an unclipped bright one does not
    img = _lamps()
    img[40:46, 40:46] = (250, 0, 0)
    high = light_heads(img, sky, K, lights, threshold=5.0)
    assert (high.irradiance > 0).any(axis=1).tolist() == [False, True, True]
    # linear input: the brightest channel
    lin = srgb_uint8_to_linear_lut()[_lamps()].astype(np.float64)
    assert (light_heads(lin, sky, K, lights, threshold=0.9).irradiance > 0).any(axis=1).all()


def test_the_night_pipeline_gives_red_and_white_lamps_heads():
    img = _lamps()
    dist = np.full((128, 256), np.inf)
    geo = ImageGeometry(distance_m=dist, intrinsics=K)
    res = fog_image(img, geo, Fog.from_mor(100.0), NIGHT, lights=[_at(COLS[0]), _at(COLS[2])])
    assert res.info["night_light_heads"] == 2


def test_a_colour_label_image_is_refused():
    img = _lamps()
    colour = np.zeros((128, 256, 3), np.uint8)
    colour[..., 0] = 26
    with pytest.raises(FogsimInputError, match=r"labels: expected \(H, W\) = \(128, 256\) integer"):
        detect_lights(img, K, depth_m=np.full((128, 256), 20.0), labels=colour)
    with pytest.raises(FogsimInputError, match="labels: .*float64"):
        detect_lights(img, K, depth_m=np.full((128, 256), 20.0), labels=np.full((128, 256), 19.0))
    with pytest.raises(FogsimInputError, match="labels: .*got uint8 \\(64, 256\\)"):
        detect_lights(img, K, depth_m=np.full((128, 256), 20.0), labels=np.zeros((64, 256), np.uint8))


def test_the_cli_refuses_a_colour_light_labels_png(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "night.png"), _lamps()[..., ::-1])
    np.save(tmp_path / "depth.npy", np.full((128, 256), 20.0))
    colour = np.zeros((128, 256, 3), np.uint8)
    colour[..., 1] = 19
    cv2.imwrite(str(tmp_path / "labels.png"), colour)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["image", str(tmp_path / "night.png"), "--depth", str(tmp_path / "depth.npy"),
                   "--intrinsics", "200,200,127.5,63.5", "--mor", "100", "--night", "--light-labels",
                   str(tmp_path / "labels.png"), "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--light-labels" in err and "labels.png" in err and "(128, 256, 3)" in err
    assert not (tmp_path / "o.png").exists()


def _far_sky_blob() -> tuple[np.ndarray, np.ndarray]:
    img = np.full((128, 256, 3), 20, np.uint8)
    img[60:69, 100:109] = 255  # a lamp on the ground, 20 m
    img[20:38, 150:168] = 255  # a bright patch in a sky stored as 1e5 m
    d = np.full((128, 256), 20.0)
    d[:64] = 1e5
    return img, d


def test_a_blob_implying_an_impossible_intensity_is_skipped_with_one_warning():
    img, d = _far_sky_blob()
    k = Intrinsics(60.0, 60.0, 127.5, 63.5)
    with pytest.warns(UserWarning, match=r"skipped 1 bright blob.*pixel \(158\.5, 28\.5\), depth 100000 m: "
                                         r"8\.8\de\+13 cd"):
        found = detect_lights(img, k, distance_m=d)
    assert [li.pixel for li in found] == [(104.0, 64.0)]


def test_the_night_cli_survives_a_far_finite_sky(tmp_path, capsys):
    img, d = _far_sky_blob()
    cv2.imwrite(str(tmp_path / "blob.png"), img)
    np.save(tmp_path / "skyfar.npy", d.astype(np.float32))
    rc = main(["image", str(tmp_path / "blob.png"), "--depth", str(tmp_path / "skyfar.npy"), "--depth-kind",
               "distance", "--intrinsics", "60,60,127.5,63.5", "--mor", "200", "--night",
               "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert (tmp_path / "o.png").exists()
    assert err.count("skipped 1 bright blob") == 1 and "depth 100000 m" in err
