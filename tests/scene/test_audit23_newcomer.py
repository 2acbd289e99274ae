"""Audit 23 (a newcomer's walk through the docs): fogsim render's distance EXR states its kind,
``fogsim image`` reports outputs only once they are committed, the camera JSON's roll reaches
height fog, boxes honour ``t_min_m`` like spheres, and malformed scene dicts are refused in one
line."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError

pytest.importorskip("OpenEXR")


def _scene_files(tmp_path, w=64, h=32):
    """A grey image and its intrinsics (wide: the corner rays are 1.5x longer than z)."""
    from fogsim.io.images import write_image

    img = tmp_path / "img.png"
    write_image(img, np.full((h, w, 3), 128, np.uint8))
    return img, "30,30,31.5,15.5"


# -- 1. a distance EXR says it holds distances ---------------------------------------------------

def test_exr_distance_channel_reads_as_distance_and_z_stays_unstated(tmp_path):
    from fogsim.io.depth import read_depth, write_exr_depth

    d = np.full((4, 6), 12.5)
    assert read_depth(write_exr_depth(tmp_path / "d.exr", d, channel="distance")).kind == "distance"
    assert read_depth(write_exr_depth(tmp_path / "z.exr", d)).kind is None  # Z: the user decides
    with pytest.raises(FogsimInputError, match="channel='depth'"):
        write_exr_depth(tmp_path / "x.exr", d, channel="depth")
    assert not (tmp_path / "x.exr").exists()


def test_fogsim_image_reads_a_distance_exr_as_distance_without_depth_kind(tmp_path, capsys):
    from fogsim.io.depth import write_exr_depth

    img, k = _scene_files(tmp_path)
    dist = np.full((32, 64), 50.0)
    exr = write_exr_depth(tmp_path / "x_distance.exr", dist, channel="distance")
    t = tmp_path / "t.npy"
    assert main(["image", str(img), "--depth", str(exr), "--intrinsics", k, "--beta", "0.02",
                 "-o", str(tmp_path / "f.png"), "--transmittance", str(t)]) == 0
    capsys.readouterr()
    # read as z-depth the corners would be exp(-0.02 * 50 * 1.56) = 0.21, not 0.37
    np.testing.assert_allclose(np.load(t), math.exp(-0.02 * 50.0), atol=1e-6)


def test_fogsim_render_writes_its_distance_exr_in_a_distance_channel(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    import OpenEXR

    from fogsim.io.depth import read_depth

    out = tmp_path / "r"
    assert main(["render", "--scenes", "1", "--mor", "150", "--lighting", "day", "--spp", "1",
                 "--size", "16x8", "-o", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    stem = "street_day/street_day_000000_000000"
    exr = out / f"distance/train/{stem}_distance.exr"
    with OpenEXR.File(str(exr)) as f:
        assert list(f.channels()) == ["distance"]
    dm = read_depth(exr)
    assert dm.kind == "distance"
    t = tmp_path / "t.npy"
    assert main(["image", str(out / f"leftImg8bit/train/{stem}_leftImg8bit.png"), "--depth", str(exr),
                 "--camera", str(out / f"camera/train/{stem}_camera.json"), "--beta", "0.02",
                 "-o", str(tmp_path / "f.png"), "--transmittance", str(t)]) == 0
    capsys.readouterr()
    fin = np.isfinite(dm.depth_m)
    assert fin.any()
    np.testing.assert_allclose(np.load(t)[fin], np.exp(-0.02 * dm.depth_m[fin]), atol=1e-6)


# -- 2. a closed stdout does not roll back outputs reported as written ----------------------------

class _ClosedPipe(io.StringIO):
    def write(self, s):  # what `| head -1` does once head has gone
        raise BrokenPipeError(32, "Broken pipe")


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_image_outputs_survive_a_reader_that_closed_stdout(tmp_path, monkeypatch, json_flag):
    img, k = _scene_files(tmp_path, 16, 8)
    np.save(tmp_path / "z.npy", np.full((8, 16), 30.0))
    monkeypatch.setattr("sys.stdout", _ClosedPipe())
    rc = main(["image", str(img), "--depth", str(tmp_path / "z.npy"), "--intrinsics", "20,20,7.5,3.5",
               "--mor", "600", "150", "-o", str(tmp_path / "f_{mor}.png"), *json_flag])
    assert rc == 141
    assert sorted(p.name for p in tmp_path.glob("f_*.png")) == ["f_150.png", "f_600.png"]


def test_image_records_are_printed_after_the_outputs_exist(tmp_path, monkeypatch):
    img, k = _scene_files(tmp_path, 16, 8)
    np.save(tmp_path / "z.npy", np.full((8, 16), 30.0))
    seen = []

    class _Check(io.StringIO):
        def write(self, s):
            if s.strip():
                rec = json.loads(s)
                seen.append((rec["output"], (tmp_path / "f_600.png").is_file(),
                             (tmp_path / "f_150.png").is_file()))
            return len(s)

    monkeypatch.setattr("sys.stdout", _Check())
    assert main(["image", str(img), "--depth", str(tmp_path / "z.npy"), "--intrinsics", "20,20,7.5,3.5",
                 "--mor", "600", "150", "-o", str(tmp_path / "f_{mor}.png"), "--json"]) == 0
    assert [s[0] for s in seen] == [str(tmp_path / "f_600.png"), str(tmp_path / "f_150.png")]
    assert all(a and b for _, a, b in seen)  # every record after the commit of both outputs


# -- 3. the camera JSON's roll reaches height fog -------------------------------------------------

def _rolled_camera(tmp_path, roll_rad):
    from fogsim.render.render import camera_json
    from fogsim.scene import CameraPose, default_intrinsics

    w, h = 64, 32
    k = default_intrinsics(w, h)
    pose = CameraPose((0.0, -1.75, 4.0), yaw_rad=0.0, pitch_rad=0.15, roll_rad=roll_rad)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(camera_json(k, pose, w, h)))
    return k, pose, cam


def test_image_height_fog_honours_the_camera_json_roll(tmp_path, capsys):
    from fogsim import Fog
    from fogsim.image import ImageGeometry, fog_image
    from fogsim.physics import ExponentialHeightFog

    k, pose, cam = _rolled_camera(tmp_path, 0.3)
    img, _ = _scene_files(tmp_path)
    z = np.full((32, 64), 40.0)
    np.save(tmp_path / "z.npy", z)
    t = tmp_path / "t.npy"
    assert main(["image", str(img), "--depth", str(tmp_path / "z.npy"), "--camera", str(cam),
                 "--mor", "50", "--height-fog", "3", "-o", str(tmp_path / "f.png"),
                 "--transmittance", str(t)]) == 0
    capsys.readouterr()
    hf = ExponentialHeightFog(Fog.from_mor(50.0), scale_height_m=3.0)
    api = fog_image(np.full((32, 64, 3), 128, np.uint8),
                    ImageGeometry.from_depth(z, k, camera_to_world=pose.to_world()), hf)
    # level horizon (roll ignored): max deviation about 0.1 here
    np.testing.assert_allclose(np.load(t), api.transmittance, atol=1e-5)


def test_camera_mount_reads_roll(tmp_path):
    import warnings

    from fogsim.datasets.cityscapes import camera_mount

    _, _, cam = _rolled_camera(tmp_path, 0.3)
    assert camera_mount(cam, roll=True)["camera_roll_rad"] == pytest.approx(0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # applied now, so nothing to warn about
        mount = camera_mount(cam)
    assert mount == pytest.approx({"camera_height_m": 4.0, "camera_pitch_rad": 0.15,
                                   "camera_roll_rad": 0.3})
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"extrinsic": {"z": 1.5, "pitch": 0.0, "roll": "x"}}))
    with pytest.raises(FogsimInputError, match="bad.json: extrinsic z / pitch / roll must be numbers"):
        camera_mount(bad)


# -- 4. boxes honour t_min_m like spheres and cylinders -------------------------------------------

def test_box_t_min_past_the_entry_gives_the_exit_face_as_spheres_do():
    from fogsim.scene import Box, Ground, Sphere, StreetScene, cast_rays
    from fogsim.scene import labels as L

    g = Ground(strips=())
    box = StreetScene(boxes=(Box((10, -1, 0), (12, 1, 2), L.BUILDING),), ground=g)
    sphere = StreetScene(spheres=(Sphere((11, 0, 1), 1.0, L.VEGETATION),), ground=g)
    for sc, label in ((box, L.BUILDING), (sphere, L.VEGETATION)):
        h = cast_rays(sc, (0.0, 0.0, 1.0), [[1.0, 0.0, 0.0]], t_min_m=11.0)
        assert h.distance_m[0] == pytest.approx(12.0) and h.label_id[0] == label
        np.testing.assert_allclose(h.normal[0], [1.0, 0.0, 0.0], atol=1e-12)  # the exit face, outward
        inside = cast_rays(sc, (11.0, 0.0, 1.0), [[1.0, 0.0, 0.0]])
        assert inside.distance_m[0] == pytest.approx(1.0) and inside.label_id[0] == label
    # the entry face is unchanged; a ray the other way sees the x = 12 face with normal +x
    h = cast_rays(box, (0.0, 0.0, 1.0), [[1.0, 0.0, 0.0]])
    assert h.distance_m[0] == pytest.approx(10.0)
    np.testing.assert_allclose(h.normal[0], [-1.0, 0.0, 0.0], atol=1e-12)
    h = cast_rays(box, (20.0, 0.0, 1.0), [[-1.0, 0.0, 0.0]], t_min_m=9.0)
    assert h.distance_m[0] == pytest.approx(10.0)
    np.testing.assert_allclose(h.normal[0], [-1.0, 0.0, 0.0], atol=1e-12)


# -- 5. malformed scene dicts: one line naming the key ---------------------------------------------

@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.__setitem__("camera", [0, 0, 1.5]), r"^scene: camera: expected a dict of CameraPose"),
    (lambda d: d.__setitem__("sun", [0, 0, 1]), r"^scene: sun: expected a dict of Sun fields"),
    (lambda d: d.__setitem__("ground", []), r"^scene: ground: expected a dict of Ground fields"),
    (lambda d: d["ground"]["strips"].__setitem__(0, [0, 1, 7]),
     r"^scene: ground\.strips\[0\]: expected a dict of GroundStrip"),
    (lambda d: d["boxes"].__setitem__(0, "box"), r"^scene: boxes\[0\]: expected a dict of Box fields"),
    (lambda d: d.__setitem__("boxes", "x"), r"^scene: boxes: expected a list of Box dicts"),
    (lambda d: d["boxes"][0].update(colour=1), r"^scene: boxes\[0\]: not a Box \(.*'colour'"),
    (lambda d: d.pop("sun"), r"^scene: sun: missing"),
    (lambda d: d.__setitem__("length_m", "abc"), r"^length_m='abc': expected a finite length"),
])
def test_street_scene_from_dict_refuses_malformed_dicts_in_one_line(mutate, match):
    from fogsim.scene import StreetScene, generate_street_scene

    base = generate_street_scene(0).to_dict()
    assert StreetScene.from_dict(json.loads(json.dumps(base))).to_dict() == base
    d = json.loads(json.dumps(base))
    mutate(d)
    with pytest.raises(FogsimInputError, match=match) as exc:
        StreetScene.from_dict(d)
    assert "\n" not in str(exc.value)


def test_fogsim_folders_reads_a_distance_exr_as_distance_without_depth_kind(tmp_path):
    """`fogsim folders` let only an .npz state its kind: a distance EXR (as fogsim render
    writes) was read as z-depth, or refused for want of --camera."""
    import numpy as np

    from fogsim.cli.main import main
    from fogsim.io.depth import write_exr_depth
    from fogsim.io.images import read_image_raw, write_image

    (tmp_path / "img").mkdir()
    (tmp_path / "depth").mkdir()
    write_image(tmp_path / "img" / "f.png", np.full((16, 32, 3), 90, np.uint8))
    write_exr_depth(tmp_path / "depth" / "f.exr", np.full((16, 32), 80.0, np.float32), channel="distance")
    out = tmp_path / "out"
    assert main(["folders", str(tmp_path / "img"), str(tmp_path / "depth"), "-o", str(out), "--mor", "100",
                 "--transmittance", "--no-progress"]) == 0
    t = read_image_raw(out / "transmittance_mor_100" / "f.png").astype(float) / 255
    want = np.exp(-np.log(20) / 100 * 80.0)
    assert np.abs(t - want).max() <= 0.5 / 255 + 1e-9  # the same everywhere: a ray distance
