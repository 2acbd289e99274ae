"""Hostile inputs of ``fogsim image``, ``compose`` and ``capture`` and their readers, third round.

Raw numbers are never cut to 8 bits; EXIF orientation is applied on reading; a dropped alpha
channel is said; camera JSONs with huge numbers, deep nesting, unknown keys or absurd focal
lengths are refused in one line; output templates accept only plain ``{mor}``/``{beta}``; a depth
key for a non-.npz is refused; messages name the file or option the user gave; API edge cases
(empty images, booleans as densities, t outside [0, 1], huge guided radii) are refused.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.images import read_image_raw, read_rgb, write_image
from tests.cli.test_image_cli_hostile import run

H, W = 16, 24


def one_error(rc, err, *needles):
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "error:" in lines[0] and "internal" not in lines[0], err
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.fixture
def radiance(tmp_path):
    p = tmp_path / "cap.npy"
    np.save(p, np.random.default_rng(0).uniform(0.05, 0.8, (16, 16, 3)).astype(np.float32))
    return p


# -- 2: 16-bit raw numbers are never cut to 8 bits ----------------------------------------------

@pytest.mark.parametrize("suffix", [".jpg", ".webp", ".bmp"])
def test_capture_dn_with_an_8bit_format_refused_up_front(radiance, tmp_path, capsys, suffix):
    out = tmp_path / "o"
    rc, _, err = run(["capture", radiance, "-o", out / "cp.png", "--dn", out / f"dn{suffix}"], capsys)
    one_error(rc, err, "--dn", f"dn{suffix}")
    assert not out.exists()


@pytest.mark.parametrize("suffix", [".png", ".tif", ".npy"])
def test_capture_dn_16bit_formats_still_written(radiance, tmp_path, capsys, suffix):
    rc, _, err = run(["capture", radiance, "-o", tmp_path / "cp.png", "--dn", tmp_path / f"dn{suffix}"],
                     capsys)
    assert rc == 0, err
    dn = np.load(tmp_path / "dn.npy") if suffix == ".npy" else read_image_raw(tmp_path / f"dn{suffix}")
    assert dn.dtype == np.uint16 and dn.shape == (16, 16)


@pytest.mark.parametrize("suffix", [".jpg", ".jpeg", ".webp", ".bmp"])
def test_write_image_refuses_uint16_to_an_8bit_encoder(tmp_path, suffix):
    with pytest.raises(FogsimInputError, match=r"16-bit.*\.png or \.tif") as exc:
        write_image(tmp_path / f"a{suffix}", np.full((4, 4), 60000, np.uint16))
    assert f"a{suffix}" in str(exc.value)
    assert list(tmp_path.iterdir()) == []
    write_image(tmp_path / f"b{suffix}", np.full((4, 4, 3), 200, np.uint8))  # 8 bits: fine


# -- 3: EXIF orientation -----------------------------------------------------------------------

def _exif_file(path, stored, orientation):
    from PIL import Image

    im = Image.fromarray(stored)
    exif = im.getexif()
    exif[0x0112] = orientation
    im.save(path, exif=exif.tobytes(), **({"quality": 100} if path.suffix == ".jpg" else {}))
    return path


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_applied_as_viewers_show_it(tmp_path, orientation):
    from PIL import Image, ImageOps

    stored = np.random.default_rng(orientation).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    p = _exif_file(tmp_path / "o.png", stored, orientation)
    with Image.open(p) as im:
        shown = np.asarray(ImageOps.exif_transpose(im))
    assert np.array_equal(read_rgb(p), shown)


@pytest.mark.parametrize("orientation", [2, 3, 6, 8])
@pytest.mark.parametrize("kind", ["rgb", "rgba", "grey16", "float32"])
def test_tiff_orientation_applied_once(tmp_path, orientation, kind):
    """OpenCV's TIFF decoder turns the image itself: fogsim must not turn it a second time (a
    180-degree tag applied twice gave the stored pixels; a depth TIFF came out upside down)."""
    from PIL import Image

    rng = np.random.default_rng(orientation)
    stored = {"rgb": lambda: rng.integers(0, 256, (5, 7, 3), dtype=np.uint8),
              "rgba": lambda: np.dstack([rng.integers(0, 256, (5, 7, 3), dtype=np.uint8),
                                         np.full((5, 7), 255, np.uint8)]),
              "grey16": lambda: rng.integers(1, 65535, (5, 7), dtype=np.uint16),
              "float32": lambda: rng.uniform(1, 80, (5, 7)).astype(np.float32)}[kind]()
    p = tmp_path / "o.tif"
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(stored).save(p, exif=exif)
    # the TIFF/EXIF definitions: 2 mirrored, 3 turned 180, 6 and 8 turned 90 degrees
    shown = {2: stored[:, ::-1], 3: stored[::-1, ::-1], 6: np.rot90(stored, k=-1),
             8: np.rot90(stored, k=1)}[orientation]
    if kind == "rgba":
        shown = shown[..., :3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the alpha channel warning
        got = read_image_raw(p)
    assert got.shape == shown.shape and np.array_equal(got, shown)


def test_tiff_depth_turned_with_its_image(tmp_path):
    from PIL import Image

    from fogsim.io.depth import read_depth

    d = np.round(np.linspace(2, 80, 6 * 8).reshape(6, 8) * 256).astype(np.uint16)
    exif = Image.Exif()
    exif[0x0112] = 3
    Image.fromarray(d).save(tmp_path / "d.tif", exif=exif)
    got = read_depth(tmp_path / "d.tif", scale_m=1 / 256).depth_m
    assert np.allclose(got, (d / 256)[::-1, ::-1])  # top-left is the far corner: 80 m
    assert got[0, 0] == pytest.approx(80.0, abs=0.01)


def test_rotated_jpeg_pairs_with_the_depth_of_the_displayed_image(tmp_path, capsys):
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    # stored rotated by 90 degrees, tagged 6: viewers show H x W
    p = _exif_file(tmp_path / "r.jpg", np.ascontiguousarray(np.rot90(rgb, k=1)), 6)
    assert read_rgb(p).shape == (H, W, 3)
    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    rc, _, err = run(["image", p, "--depth", tmp_path / "d.npy", "--depth-kind", "distance",
                      "--mor", "50", "-o", tmp_path / "f.png"], capsys)
    assert rc == 0, err
    assert read_rgb(tmp_path / "f.png").shape == (H, W, 3)


# -- 4: a dropped alpha channel is said ---------------------------------------------------------

@pytest.mark.parametrize("channels", [2, 4])
def test_image_alpha_channel_warned_once(tmp_path, capsys, channels):
    from PIL import Image

    p = tmp_path / f"alpha{channels}.png"
    Image.fromarray(np.full((H, W, channels), 120, np.uint8), "LA" if channels == 2 else "RGBA").save(p)
    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    rc, _, err = run(["image", p, "--depth", tmp_path / "d.npy", "--depth-kind", "distance",
                      "--mor", "50", "100", "-o", tmp_path / "f_{mor}.png"], capsys)
    assert rc == 0, err
    lines = [x for x in err.splitlines() if "alpha channel" in x]
    assert len(lines) == 1 and f"alpha{channels}.png" in lines[0] and "warning:" in lines[0]


def test_no_alpha_no_warning(tmp_path):
    p = tmp_path / "rgb.png"
    write_image(p, np.full((H, W, 3), 120, np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_rgb(p)


# -- 7, 9: camera JSON -------------------------------------------------------------------------

@pytest.mark.parametrize("text, needle", [
    ('{"fx": 1' + "0" * 400 + ', "fy": 200, "cx": 1, "cy": 1}', "too large"),
    ("[" * 100000 + "]" * 100000, "nested too deeply"),
    ('{"fx": 200, "fy": 200, "cx": 1, "cy": 1, "width": 1' + "0" * 400 + "}", "too large"),
    ('{"fx": 200, "fy": 200, "cx": 8, "cy": 6, "baseline": 0.2}', "baseline"),
    ('{"intrinsic": {"fx": 200, "fy": 200, "u0": 8, "v0": 6, "f_y": 3}}', "intrinsic.f_y"),
    ('{"intrinsic": {"fx": 200, "u0": 8, "v0": 6}, "extrinsic": {"basline": 0.2}}', "extrinsic.basline"),
    ('{"fx": 1e-300, "fy": 1e-300, "cx": 8, "cy": 6}', "fx=1e-300"),
    ('{"fx": 1e30, "fy": 200, "cx": 8, "cy": 6}', "fx=1e+30"),
])
def test_camera_json_refused_in_one_line(tmp_path, capsys, text, needle):
    from fogsim.io.depth import read_camera_json

    cam = tmp_path / "cam.json"
    cam.write_text(text)
    with pytest.raises(FogsimInputError) as exc:
        read_camera_json(cam)
    msg = str(exc.value)
    assert msg.startswith(str(cam)) and needle in msg and "\n" not in msg, msg
    rgb = tmp_path / "in.png"
    write_image(rgb, np.full((H, W, 3), 100, np.uint8))
    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    rc, _, err = run(["image", rgb, "--depth", tmp_path / "d.npy", "--camera", cam, "--mor", "50",
                      "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "cam.json")


def test_real_camera_layouts_still_read(tmp_path):
    from fogsim.io.depth import read_camera_json

    cs = tmp_path / "cs.json"  # a real Cityscapes camera file
    cs.write_text(json.dumps({"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0,
                                            "x": 1.7, "y": 0.1, "yaw": -0.0195, "z": 1.22},
                              "intrinsic": {"fx": 2262.52, "fy": 2265.30, "u0": 1096.98, "v0": 513.137}}))
    k = read_camera_json(cs)
    assert (k.fx, k.baseline_m, k.pixel_origin) == (2262.52, 0.209313, 1)
    syn = tmp_path / "syn.json"  # Synscapes metadata: much else besides the camera
    syn.write_text(json.dumps({"camera": {"intrinsic": {"fx": 1590.83, "fy": 1592.79, "u0": 771.31,
                                                        "v0": 360.79, "resx": 1440, "resy": 720},
                                          "extrinsic": {"x": 1.0}},
                               "scene": {"sun_height": 3}, "instance": {}}))
    assert read_camera_json(syn).width == 1440
    own = tmp_path / "own.json"
    own.write_text(json.dumps({"fx": 30, "fy": 30, "cx": 1, "cy": 1, "pixel_origin": 0,
                               "baseline_m": 0.2, "width": 3, "height": 3}))
    assert read_camera_json(own).baseline_m == 0.2


# -- 8: output templates ------------------------------------------------------------------------

@pytest.mark.parametrize("template", ["a_{mor.real}.png", "a_{mor[0]}.png", "a_{mor!r}.png",
                                      "a_{mor:>8}.png", "a_{}.png", "a_{0}.png", "a_{beta.imag}.png"])
def test_output_template_only_plain_placeholders(tmp_path, capsys, template):
    rgb = tmp_path / "in.png"
    write_image(rgb, np.full((H, W, 3), 100, np.uint8))
    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    out = tmp_path / "o"
    rc, _, err = run(["image", rgb, "--depth", tmp_path / "d.npy", "--depth-kind", "distance",
                      "--mor", "10", "-o", out / template], capsys)
    one_error(rc, err, "only {mor} and {beta} placeholders are known")
    assert not out.exists()


def test_output_template_plain_and_escaped_braces(tmp_path):
    from fogsim.cli.common import format_output
    from fogsim.physics.fog import Fog

    f = Fog.from_mor(10)
    assert format_output("a_{mor}_{{x}}.png", f, True).name == "a_10_{x}.png"
    with pytest.raises(FogsimInputError, match="placeholder"):
        format_output("a_{{mor}}.png", f, True)  # escaped: no placeholder for several fogs


# -- 10: a depth key for a non-.npz -------------------------------------------------------------

def test_depth_key_for_a_npy_refused(tmp_path, capsys):
    from fogsim.io.depth import read_depth

    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    with pytest.raises(FogsimInputError, match=r"key='a': only an \.npz holds named arrays"):
        read_depth(tmp_path / "d.npy", key="a")
    np.savez(tmp_path / "d.npz", a=np.full((H, W), 30.0), b=np.full((H, W), 9.0))
    assert float(read_depth(tmp_path / "d.npz", key="a").depth_m[0, 0]) == 30.0
    rgb = tmp_path / "in.png"
    write_image(rgb, np.full((H, W, 3), 100, np.uint8))
    rc, _, err = run(["image", rgb, "--depth", tmp_path / "d.npy", "--depth-key", "a",
                      "--depth-kind", "distance", "--mor", "50", "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "d.npy", "only an .npz")


# -- 11: messages name the file or option -------------------------------------------------------

@pytest.fixture
def stereo_cam(tmp_path):
    cam = tmp_path / "cs.json"
    cam.write_text(json.dumps({"intrinsic": {"fx": 200, "fy": 200, "u0": 161, "v0": 81},
                               "extrinsic": {"baseline": 0.2}}))
    return cam


def test_identical_stereo_pair_names_both_files(tmp_path, capsys, stereo_cam):
    rgb = tmp_path / "left.png"
    write_image(rgb, np.random.default_rng(0).integers(0, 256, (40, 200, 3), dtype=np.uint8))
    rc, _, err = run(["image", rgb, "--right", rgb, "--camera", stereo_cam, "--mor", "50",
                      "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "left.png", "identical")


def test_all_zero_disparity_names_the_file(tmp_path, capsys, stereo_cam):
    rgb = tmp_path / "left.png"
    write_image(rgb, np.full((H, W, 3), 90, np.uint8))
    write_image(tmp_path / "disp.png", np.zeros((H, W), np.uint16))
    rc, _, err = run(["image", rgb, "--disparity", tmp_path / "disp.png", "--camera", stereo_cam,
                      "--mor", "50", "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "disp.png")


def test_stereoscopic_completion_on_a_tiny_image_names_the_image(tmp_path, capsys, stereo_cam):
    for name in ("l.png", "r.png"):
        write_image(tmp_path / name, np.random.default_rng(1).integers(0, 256, (3, 3, 3), dtype=np.uint8))
    write_image(tmp_path / "disp.png", np.full((3, 3), 500, np.uint16))
    rc, _, err = run(["image", tmp_path / "l.png", "--right", tmp_path / "r.png", "--disparity",
                      tmp_path / "disp.png", "--camera", stereo_cam, "--completion", "stereoscopic",
                      "--mor", "50", "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "l.png", "too small", "--completion nearest")
    assert "n_segments" not in err


@pytest.mark.parametrize("fog", [["--height-fog", "20"], ["--fog-field", "banks"]])
def test_heterogeneous_fog_without_intrinsics_names_the_options(tmp_path, capsys, fog):
    rgb = tmp_path / "in.png"
    write_image(rgb, np.full((H, W, 3), 100, np.uint8))
    np.save(tmp_path / "d.npy", np.full((H, W), 30.0))
    rc, _, err = run(["image", rgb, "--depth", tmp_path / "d.npy", "--depth-kind", "distance",
                      "--mor", "50", *fog, "-o", tmp_path / "f.png"], capsys)
    one_error(rc, err, "--camera", "--intrinsics")


@pytest.mark.parametrize("n", [1, 2, 3])
def test_capture_too_small_names_the_file_and_one_bound(tmp_path, capsys, n):
    p = tmp_path / f"cap{n}.npy"
    np.save(p, np.full((n, n, 3), 0.5, np.float32))
    rc, _, err = run(["capture", p, "-o", tmp_path / "c.png"], capsys)
    one_error(rc, err, f"cap{n}.npy", "H, W >= 4")


def test_capture_finite_values_beyond_float32_say_so(tmp_path, capsys):
    p = tmp_path / "big.npy"
    np.save(p, np.full((8, 8, 3), 1e300, np.float64))
    rc, _, err = run(["capture", p, "-o", tmp_path / "c.png"], capsys)
    one_error(rc, err, "big.npy", "exceed float32")


# -- 12: API edge cases ---------------------------------------------------------------------------

def test_api_edge_cases_refused():
    from fogsim.image.airlight import estimate_airlight
    from fogsim.image.pipeline import FOGGY_CITYSCAPES, ImageGeometry, fog_image, refine_transmittance
    from fogsim.physics.fog import Fog

    img = np.full((20, 30, 3), 100, np.uint8)
    geo = ImageGeometry.from_distance(np.full((20, 30), 50.0))
    with pytest.raises(FogsimInputError, match="guided_radius=1000000"):
        fog_image(img, geo, Fog.from_mor(50), FOGGY_CITYSCAPES, guided_radius=10**6)
    for shape in ((0, 0), (0, 5), (4, 0)):
        empty = np.zeros(shape + (3,), np.uint8)
        with pytest.raises(FogsimInputError, match="empty"):
            fog_image(empty, ImageGeometry.from_distance(np.zeros(shape)), Fog.from_mor(50))
        with pytest.raises(FogsimInputError, match="empty"):
            estimate_airlight(empty)
    for call in (lambda: Fog.from_beta(True), lambda: Fog.from_mor(True),
                 lambda: Fog(sigma_t_per_m=True), lambda: fog_image(img, geo, beta=True)):
        with pytest.raises(FogsimInputError, match="True"):
            call()
    with pytest.raises(FogsimInputError, match=r"\[0, 1\]"):
        refine_transmittance(np.full((20, 30), 2.0), img)
    with pytest.raises(FogsimInputError, match=r"\[0, 1\]"):
        refine_transmittance(np.full((20, 30), np.nan), img)
    # still fine: a default radius larger than a thumbnail, a valid map
    small = fog_image(img[:3, :3], ImageGeometry.from_distance(np.full((3, 3), 50.0)),
                      Fog.from_mor(50), FOGGY_CITYSCAPES)
    assert small.foggy.shape == (3, 3, 3)
    assert float(refine_transmittance(np.full((20, 30), 0.5), img).max()) == pytest.approx(0.5)
