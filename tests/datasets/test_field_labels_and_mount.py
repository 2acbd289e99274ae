"""Output names of fog fields tell distinct fields apart, and every path that fogs a frame in a
heterogeneous medium places the camera where its camera JSON says (an outside-in audit: two
``--fog-field banks:coverage=...`` runs into one root overwrote each other's frames, a saved
``.npz`` field was named like the generated one, and ``fogsim image`` / ``fogsim folders``
ignored the camera JSON's height and pitch that ``fogsim cityscapes`` reads)."""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.physics import Fog
from fogsim.physics.field_spec import field_from_spec
from fogsim.physics.medium import medium_label

FOG = Fog.from_mor(80.0)


def _label(spec: str, seed: int = 0) -> str:
    return medium_label(field_from_spec(spec, FOG, seed))


def test_generator_defaults_keep_their_label():
    assert _label("banks") == "mor_80_banks_seed0"
    assert _label("banks", 3) == "mor_80_banks_seed3"
    assert _label("ground") == "mor_80_height_seed0"


def test_options_are_part_of_the_label():
    a, b = _label("banks:coverage=0.3"), _label("banks:coverage=0.8")
    assert a != b and a == "mor_80_banks_coverage0.3_seed0"
    assert _label("gradient:far_mor_m=600") != _label("gradient:far_mor_m=900")


def test_one_field_stated_two_ways_has_one_label():
    assert _label("banks:coverage=0.30,bank_size_m=60") == _label("banks:bank_size_m=60.0,coverage=0.3")


def test_saved_fields_are_told_apart_by_their_grid(tmp_path):
    field_from_spec("banks:coverage=0.3", FOG).to_npz(tmp_path / "a.npz")
    field_from_spec("banks:coverage=0.8", FOG).to_npz(tmp_path / "b.npz")
    la, lb = _label(str(tmp_path / "a.npz")), _label(str(tmp_path / "b.npz"))
    assert la != lb and la != _label("banks")
    assert la.startswith("mor_80_banks_file") and la.endswith("_seed0")
    # the same grid under another file name: the same field, the same name
    (tmp_path / "c.npz").write_bytes((tmp_path / "a.npz").read_bytes())
    assert _label(str(tmp_path / "c.npz")) == la


def test_labels_are_file_name_safe():
    lab = _label("banks:coverage=0.3,bank_size_m=1.5e2,background=-0")
    assert all(c.isalnum() or c in "._+-" for c in lab), lab


def test_one_run_accepts_two_fields_that_differ_in_an_option():
    from fogsim.datasets.cityscapes import check_unique_names

    media = [field_from_spec(s, FOG) for s in ("banks:coverage=0.3", "banks:coverage=0.8")]
    check_unique_names(media, medium_label, "fog")  # no collision any more
    with pytest.raises(FogsimInputError, match="both give the file name"):
        check_unique_names([media[0], field_from_spec("banks:coverage=0.30", FOG)], medium_label, "fog")


@pytest.fixture
def frames(tmp_path):
    rng = np.random.default_rng(0)
    img, dep = tmp_path / "img", tmp_path / "dep"
    img.mkdir()
    dep.mkdir()
    cv2.imwrite(str(img / "a.png"), rng.integers(0, 256, (24, 32, 3)).astype(np.uint8))
    yy, xx = np.mgrid[0:24, 0:32]
    np.save(dep / "a.npy", (8.0 + 2.0 * yy + 0.5 * xx).astype(np.float32))
    cam = {"intrinsic": {"fx": 30.0, "fy": 30.0, "u0": 16.0, "v0": 12.0},
           "extrinsic": {"x": 0.0, "y": 0.0, "z": 6.0, "pitch": 0.15, "yaw": 0.0, "roll": 0.0,
                         "baseline": 0.2}}
    (tmp_path / "cam.json").write_text(json.dumps(cam))
    return tmp_path


def _run(argv, capsys) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return out.out


def test_two_field_runs_into_one_root_keep_both(frames, capsys):
    base = ["folders", frames / "img", frames / "dep", "-o", frames / "out", "--mor", "80",
            "--depth-kind", "distance", "--camera", frames / "cam.json", "--no-progress"]
    _run(base + ["--fog-field", "banks:coverage=0.3"], capsys)
    first = (frames / "out" / "mor_80_banks_coverage0.3_seed0" / "a.png").read_bytes()
    _run(base + ["--fog-field", "banks:coverage=0.8"], capsys)
    assert (frames / "out" / "mor_80_banks_coverage0.3_seed0" / "a.png").read_bytes() == first
    second = (frames / "out" / "mor_80_banks_coverage0.8_seed0" / "a.png").read_bytes()
    assert second != first


def test_folders_refuses_a_heterogeneous_medium_without_a_camera(frames, capsys):
    rc = main([str(a) for a in ["folders", frames / "img", frames / "dep", "-o", frames / "out",
                                "--mor", "80", "--height-fog", "5", "--depth-kind", "distance"]])
    err = capsys.readouterr().err
    assert rc == 2 and "needs --camera" in err and len(err.strip().splitlines()) == 1
    assert not (frames / "out" / "manifest.jsonl").exists()  # refused before any frame


def _image_record(frames, capsys, *extra) -> dict:
    out = _run(["image", frames / "img" / "a.png", "--depth", frames / "dep" / "a.npy",
                "--depth-kind", "distance", "--mor", "80", "--height-fog", "4", "--json",
                "-o", frames / "i.png", *extra], capsys)
    return json.loads(out)


def test_image_places_the_camera_where_its_json_says(frames, capsys):
    rec = _image_record(frames, capsys, "--camera", frames / "cam.json")
    assert rec["camera_height_m"] == pytest.approx(6.0)
    assert rec["camera_pitch_rad"] == pytest.approx(-0.15)  # Cityscapes pitch down = fogsim's up
    # given options win over the file
    rec = _image_record(frames, capsys, "--camera", frames / "cam.json", "--camera-height", "1.5")
    assert rec["camera_height_m"] == pytest.approx(1.5) and rec["camera_pitch_rad"] == pytest.approx(-0.15)
    rec = _image_record(frames, capsys, "--camera", frames / "cam.json", "--pitch", "0")
    assert rec["camera_height_m"] == pytest.approx(6.0) and rec["camera_pitch_rad"] == 0.0
    # no camera JSON: the defaults
    rec = _image_record(frames, capsys, "--intrinsics", "30,30,16,12")
    assert rec["camera_height_m"] == pytest.approx(1.5) and rec["camera_pitch_rad"] == 0.0


def test_image_folders_and_cityscapes_mount_agree(frames, capsys):
    from fogsim.datasets.cityscapes import camera_mount
    from fogsim.io.images import read_rgb

    _image_record(frames, capsys, "--camera", frames / "cam.json")
    _run(["folders", frames / "img", frames / "dep", "-o", frames / "out", "--mor", "80",
          "--height-fog", "4", "--depth-kind", "distance", "--camera", frames / "cam.json",
          "--no-progress"], capsys)
    a, b = read_rgb(frames / "i.png"), read_rgb(frames / "out" / "mor_80_height4" / "a.png")
    np.testing.assert_array_equal(a, b)
    # and the mount is what changed the picture: the default mount gives another image
    _run(["image", frames / "img" / "a.png", "--depth", frames / "dep" / "a.npy", "--depth-kind",
          "distance", "--mor", "80", "--height-fog", "4", "--intrinsics", "30,30,16,12",
          "-o", frames / "level.png"], capsys)
    assert not np.array_equal(read_rgb(frames / "level.png"), a)
    assert camera_mount(frames / "cam.json") == {"camera_height_m": 6.0, "camera_pitch_rad": -0.15}


def test_the_viewer_records_given_options_like_the_command(frames):
    from fogsim.view.frame import FrameViewer

    viewer = FrameViewer(frames)
    q = {"rgb": "img/a.png", "depth": "dep/a.npy", "depth_kind": "distance", "camera": "cam.json",
         "mor": "80", "height_fog": "4"}
    args = viewer.parse(viewer.argv(q)[0])
    assert "camera_height" not in args.given and "camera" in args.given
    args = viewer.parse(viewer.argv({**q, "camera_height": "2"})[0])
    assert "camera_height" in args.given


def test_a_camera_json_outside_the_mount_range_can_be_overridden(frames, capsys):
    cam = json.loads((frames / "cam.json").read_text())
    cam["extrinsic"]["z"] = 150.0  # a drone: beyond camera_mount's road-vehicle range
    (frames / "drone.json").write_text(json.dumps(cam))
    argv = ["image", frames / "img" / "a.png", "--depth", frames / "dep" / "a.npy", "--depth-kind",
            "distance", "--mor", "80", "--height-fog", "4", "--camera", frames / "drone.json",
            "-o", frames / "d.png"]
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert "drone.json" in err and "--camera-height and --pitch" in err
    rec = _image_record(frames, capsys, "--camera", frames / "drone.json", "--camera-height", "150",
                        "--pitch", "-0.2")
    assert rec["camera_height_m"] == 150.0 and rec["camera_pitch_rad"] == -0.2
