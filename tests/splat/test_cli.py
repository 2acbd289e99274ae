"""``fogsim splat`` end to end on a tiny scene, trajectories and the procedural build."""

import json

import numpy as np
import pytest
from PIL import Image

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.scene import CameraPose, generate_street_scene
from fogsim.splat.build import splats_from_scene
from fogsim.splat.ply import read_ply
from fogsim.splat.trajectory import poses_from_json, straight_trajectory


def test_cli_procedural_fog_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    ply = tmp_path / "street.ply"
    rc = main(["splat", "--procedural", "1", "--size", "96x48", "--frames", "3", "--step", "2",
               "--mor", "80", "--height-fog", "10", "--write-ply", str(ply), "--depth-format", "png",
               "--no-progress", "-o", str(out)])
    assert rc == 0
    recs = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in recs] == [0, 1, 2]
    assert recs[1]["pose"]["position_m"][0] - recs[0]["pose"]["position_m"][0] == pytest.approx(2.0)
    assert recs[0]["medium"]["type"] == "ExponentialHeightFog"
    for sub in ("frames", "clear", "labels"):
        assert len(list((out / sub).glob("*.png"))) == 3
    depth = np.asarray(Image.open(out / "depth" / "frame_0000.png"))
    assert depth.dtype == np.uint16 and depth.max() > 0
    gif = Image.open(out / "animation.gif")
    assert gif.n_frames == 3
    foggy = np.asarray(Image.open(out / "frames" / "frame_0000.png")).astype(float)
    clear = np.asarray(Image.open(out / "clear" / "frame_0000.png")).astype(float)
    assert foggy.std() < clear.std()  # fog lowers the contrast
    # --airlight auto on a procedural street: its horizon sky (not a lamp picked from the frame)
    from fogsim.scene.raycast import default_intrinsics

    b = splats_from_scene(generate_street_scene(1), intrinsics=default_intrinsics(96, 48))
    np.testing.assert_allclose(recs[0]["airlight_linear"], b.horizon_radiance(), rtol=1e-9)
    s = read_ply(ply)
    assert s.color_space == "linear" and s.labels is not None and len(s) == recs[0]["splats"]
    # the exported splats, rendered from given poses
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({"poses": [recs[0]["pose"], recs[2]["pose"]]}))
    out2 = tmp_path / "out2"
    assert main(["splat", str(ply), "--poses", str(poses), "--size", "96x48", "--no-gif",
                 "--no-progress", "-o", str(out2)]) == 0
    assert len((out2 / "manifest.jsonl").read_text().splitlines()) == 2
    d = np.load(out2 / "depth" / "frame_0000.npy")
    assert d.dtype == np.float32 and np.isfinite(d).mean() > 0.3


@pytest.mark.parametrize("argv, match", [
    (["--procedural", "0", "x.ply"], "one of them"),
    ([], "one of them"),
    (["missing.ply"], "no such PLY"),
    (["--procedural", "0", "--height-fog", "5"], "density"),
    (["--procedural", "0", "--poses", "nope.json"], "poses"),
    (["--procedural", "0", "--background", "auto"], "background"),
    (["--procedural", "0", "--fps", "0.0001"], "--fps"),
    (["--procedural", "0", "--fps", "1e9"], "--fps"),
    (["--procedural", "0", "--stride", "100000"], "--stride 100000"),
    (["--procedural", "0", "--frames", "3", "--step", "1e308"], "--step"),
    (["--procedural", "0", "--background", "1e300"], "--background"),
    (["--procedural", "0", "--write-ply", ""], "--write-ply"),
])
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, argv, match):
    try:
        rc = main(["splat", *argv, "--size", "32x16", "--no-progress", "-o", str(tmp_path / "o")])
    except SystemExit as exc:  # argparse's usage errors (one line too)
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1


def test_cli_corrupt_ply(tmp_path, capsys):
    p = tmp_path / "bad.ply"
    p.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\n"
                  b"end_header\n\x00\x00")
    assert main(["splat", str(p), "--no-progress", "-o", str(tmp_path / "o")]) == 2
    assert "bad.ply" in capsys.readouterr().err


def test_cli_help():
    with pytest.raises(SystemExit) as e:
        main(["splat", "--help"])
    assert e.value.code == 0


def test_trajectory_and_poses_json(tmp_path):
    ps = straight_trajectory(CameraPose((0, 0, 1.5), yaw_rad=np.pi / 2), 3, step_m=1.5)
    np.testing.assert_allclose([p.position_m[1] for p in ps], [0.0, 1.5, 3.0], atol=1e-12)
    f = tmp_path / "p.json"
    f.write_text(json.dumps([{"position_m": [1, 2, 3], "yaw_rad": 0.5}]))
    assert poses_from_json(f)[0].yaw_rad == 0.5
    f.write_text(json.dumps([{"position": [1, 2, 3]}]))
    with pytest.raises(FogsimInputError, match="pose 0"):
        poses_from_json(f)
    f.write_text("{nope")
    with pytest.raises(FogsimInputError, match="JSON"):
        poses_from_json(f)


def test_build_counts_labels_and_second_view():
    scene = generate_street_scene(2)
    one = splats_from_scene(scene, width=128, height=64, stride=2)
    ref = one.reference(one.poses[0], width=64, height=32,
                        intrinsics=one.intrinsics.scaled(0.5))
    n_hits = int(np.isfinite(ref.distance_m).sum())
    assert abs(len(one.splats) - n_hits) <= 0.05 * n_hits  # one splat per hit sample
    assert set(np.unique(one.splats.labels)) <= set(np.unique(ref.label_ids)) | {0}
    p0 = one.poses[0]
    two = splats_from_scene(scene, [p0, CameraPose((p0.position_m[0] + 3, *p0.position_m[1:]))],
                            width=128, height=64, stride=2)
    added = len(two.splats) - len(one.splats)
    assert 0 < added < 0.5 * len(one.splats)  # the second view adds what the first did not see
    with pytest.raises(FogsimInputError, match="stride"):
        splats_from_scene(scene, stride=0)


def test_cli_per_splat_method_matches_exact_closely(tmp_path):
    """--method per_splat writes the same clear frame and a foggy one close to the exact form;
    the manifest records the method. (At 96 x 48 the splats are large: the distant road, seen at
    a grazing angle, spans metres of depth within one splat, and MOR 60 m is dense: measured mean
    1.9, max 9 codes; at 1024 x 512 max 2, docs/splatting.md.)"""
    frames = {}
    for method in ("exact", "per_splat"):
        out = tmp_path / method
        assert main(["splat", "--procedural", "2", "--size", "96x48", "--mor", "60", "--airlight",
                     "0.8,0.85,0.9", "--method", method, "--no-gif", "--no-progress", "-o", str(out)]) == 0
        rec = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
        assert rec["method"] == method
        frames[method] = [np.asarray(Image.open(out / sub / "frame_0000.png")).astype(int)
                          for sub in ("frames", "clear")]
    (fe, ce), (fp, cp) = frames["exact"], frames["per_splat"]
    np.testing.assert_array_equal(cp, ce)
    diff = np.abs(fp - fe)
    assert 0 < diff.max() <= 14 and diff.mean() < 3.0


def test_cli_ply_airlight_auto_is_the_given_sky(tmp_path):
    """A .ply scene has no sky model: --airlight auto takes its --background (the sky it is
    given), so distant splats fade into it."""
    from fogsim.splat.ply import write_ply

    b = splats_from_scene(generate_street_scene(0), width=96, height=48)
    ply = tmp_path / "s.ply"
    write_ply(ply, b.splats)
    out = tmp_path / "o"
    assert main(["splat", str(ply), "--size", "96x48", "--frames", "1", "--mor", "60",
                 "--background", "0.6,0.65,0.7", "--no-gif", "--no-progress", "-o", str(out)]) == 0
    rec = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
    assert rec["airlight_linear"] == pytest.approx([0.6, 0.65, 0.7])


def test_cli_never_overwrites_its_inputs(tmp_path, capsys):
    # --write-ply onto the PLY read, or onto the -o folder: refused before any frame
    from fogsim.splat.ply import write_ply

    ply = tmp_path / "in.ply"
    write_ply(ply, splats_from_scene(generate_street_scene(0), width=32, height=16, stride=4).splats)
    before = ply.read_bytes()
    assert main(["splat", str(ply), "--write-ply", str(ply), "--size", "32x16", "--no-progress",
                 "-o", str(tmp_path / "o")]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
    assert ply.read_bytes() == before and not (tmp_path / "o").exists()
    out = tmp_path / "o2"
    assert main(["splat", str(ply), "--write-ply", str(out), "--size", "32x16", "--no-progress",
                 "-o", str(out)]) == 2
    assert "is the -o folder" in capsys.readouterr().err


def test_cli_empty_ply_warns(tmp_path, capsys):
    from fogsim.splat.ply import write_ply

    full = splats_from_scene(generate_street_scene(0), width=32, height=16, stride=4).splats
    ply = tmp_path / "empty.ply"
    write_ply(ply, full.subset(np.zeros(len(full), bool)))
    assert main(["splat", str(ply), "--mor", "100", "--airlight", "0.8", "--size", "32x16", "--no-gif", "--no-progress",
                 "-o", str(tmp_path / "o")]) == 0
    assert "holds no splats" in capsys.readouterr().err


def test_a_second_run_into_the_same_folder_leaves_one_run(tmp_path, capsys):
    # frames, clear/ and the animation of an earlier, longer foggy run stayed beside a shorter
    # clear one, which its manifest did not list
    out = tmp_path / "S"
    base = ["splat", "--procedural", "0", "--size", "64x32", "--no-progress", "-o", str(out)]
    assert main(base + ["--frames", "3", "--mor", "150"]) == 0
    assert (out / "clear" / "frame_0002.png").is_file() and (out / "animation.gif").is_file()
    from fogsim.io.atomic import _HOST

    (out / "frames" / f".frame_0009.png.fogsim-{_HOST}-999999-x.tmp.png").write_bytes(b"x")  # a killed run's
    assert main(base + ["--frames", "2", "--no-gif"]) == 0
    capsys.readouterr()
    listed = set()
    for line in (out / "manifest.jsonl").read_text().splitlines():
        listed.update(json.loads(line)["files"].values())
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {"manifest.jsonl"}
    assert on_disk == listed and len(listed) == 6  # 2 x (frame, depth, labels)
    assert not (out / "clear").exists()


def test_a_failed_run_keeps_the_earlier_one(tmp_path, capsys, monkeypatch):
    out = tmp_path / "S"
    base = ["splat", "--procedural", "0", "--size", "64x32", "--no-progress", "--no-gif", "-o", str(out)]
    assert main(base + ["--frames", "2"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    import fogsim.splat.render as sr

    def boom(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sr, "render_splats", boom)
    assert main(base + ["--frames", "1"]) == 130
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_options_without_effect_say_so(tmp_path, capsys):
    rc = main(["splat", "--procedural", "0", "--size", "32x16", "--no-progress", "--no-gif", "--method", "exact",
               "-o", str(tmp_path / "o")])
    assert rc == 0
    assert "--method has no effect without a fog density" in capsys.readouterr().err


def test_png_depth_beyond_its_range_is_none_and_said(tmp_path, capsys):
    """Distances beyond 255.996 m were clipped to 255.996 m (a wrong depth, no warning)."""
    out = tmp_path / "out"
    assert main(["splat", "--procedural", "0", "--size", "128x64", "--frames", "1", "--mor", "100",
                 "--depth-format", "png", "--no-gif", "--no-progress", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    rec = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
    n = rec["depth_beyond_png_range_px"]
    assert n > 0 and f"{n} pixels farther" in err and "--depth-format npy" in err
    assert "0 = none" in rec["depth"]
    png = np.asarray(Image.open(out / "depth" / "frame_0000.png"))
    assert (png == 65535).sum() == 0
    assert main(["splat", "--procedural", "0", "--size", "128x64", "--frames", "1", "--mor", "100",
                 "--no-gif", "--no-progress", "-o", str(tmp_path / "npy")]) == 0
    d = np.load(tmp_path / "npy" / "depth" / "frame_0000.npy")
    far = np.isfinite(d) & (d > 65535 / 256)
    assert int(far.sum()) == n and (png[far] == 0).all()
