"""Audit 24 regressions of ``fogsim.splat`` and ``fogsim splat``: a .ply scene's automatic
airlight comes from its splats (not the black background, not the output size) or is refused,
the PLY reader finds ``end_header`` as its own line and reads pipes, and the CLI and API
messages name the option, file or parameter."""

import json
import os
import threading

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.physics import Fog
from fogsim.physics.color import srgb_to_linear
from fogsim.scene import CameraPose
from fogsim.splat import Splats, read_ply, render_fog, rgb_to_sh_dc, write_ply


def _wall(srgb, x_m=15.0):
    """An opaque wall of one sRGB colour ``x_m`` ahead of the CLI's default start (0, 0, 1.5),
    filling the middle of the default view (a 3DGS .ply's sRGB colours)."""
    ys, zs = np.meshgrid(np.arange(-4, 4, 0.2), np.arange(-1.0, 4.0, 0.2))
    pos = np.stack([np.full(ys.size, x_m), ys.ravel(), zs.ravel()], 1)
    n = len(pos)
    return Splats(pos, np.tile([0.01, 0.15, 0.15], (n, 1)), [[1.0, 0, 0, 0]] * n, [0.95] * n,
                  rgb_to_sh_dc([srgb] * n)[:, None, :])


def _run(argv, capsys):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's refusal of an option's value
        rc = exc.code
    return rc, capsys.readouterr().err


def _record(out):
    return json.loads((out / "manifest.jsonl").read_text().splitlines()[0])


# 1. --airlight auto on a .ply without --background: from the splats, or refused

def test_auto_airlight_of_a_saturated_scene_is_refused_not_black(tmp_path, capsys):
    # a green wall (blue 0): the estimate over the black background was linear (0, 0, 0) and the
    # "fog" darkened the frame
    ply = write_ply(tmp_path / "green.ply", _wall([0.2, 0.7, 0.0]))
    rc, err = _run(["splat", ply, "--mor", "50", "--size", "64x32", "--no-gif", "--no-progress",
                    "-o", tmp_path / "o"], capsys)
    assert rc == 2
    line = err.strip().splitlines()[-1]
    assert str(ply) in line and "near black" in line and "--airlight R,G,B" in line \
        and "--background R,G,B" in line
    assert not (tmp_path / "o" / "manifest.jsonl").exists()


def test_auto_airlight_without_visible_splats_is_refused(tmp_path, capsys):
    wall = _wall([0.5, 0.5, 0.5])
    empty = wall.subset(np.zeros(len(wall), bool))
    ply = write_ply(tmp_path / "empty.ply", empty)
    rc, err = _run(["splat", ply, "--mor", "50", "--size", "32x16", "--no-gif", "--no-progress",
                    "-o", tmp_path / "o"], capsys)
    assert rc == 2
    assert "shows no splats" in err and "--airlight R,G,B" in err
    # the airlight given: the empty scene renders (its background, fogged)
    rc, err = _run(["splat", ply, "--mor", "50", "--airlight", "0.7", "--size", "32x16", "--no-gif",
                    "--no-progress", "-o", tmp_path / "o"], capsys)
    assert rc == 0, err
    assert _record(tmp_path / "o")["airlight_source"] == "given"


def test_auto_airlight_is_the_splats_colour_at_any_size(tmp_path, capsys):
    ply = write_ply(tmp_path / "wall.ply", _wall([0.6, 0.5, 0.4]))
    recs = []
    for size in ("48x24", "160x80"):
        out = tmp_path / size
        rc, err = _run(["splat", ply, "--mor", "50", "--size", size, "--no-gif", "--no-progress",
                        "-o", out], capsys)
        assert rc == 0, err
        recs.append(_record(out))
    a0, a1 = (np.asarray(r["airlight_linear"]) for r in recs)
    np.testing.assert_array_equal(a0, a1)  # the same view: the same airlight, whatever --size
    # the wall's own colour (8-bit sRGB), not the black background around it
    np.testing.assert_allclose(a0, srgb_to_linear(np.array([0.6, 0.5, 0.4])), atol=0.004)
    for r in recs:
        assert r["airlight_source"] == "estimated"
        est = r["airlight_estimate"]
        assert est["frame"] == 0 and est["view_px"] == [1024, 512]  # the long side: 1024 px
        assert est["splat_pixels"] > 0


def test_manifest_says_where_the_airlight_came_from(tmp_path, capsys):
    ply = write_ply(tmp_path / "wall.ply", _wall([0.6, 0.5, 0.4]))
    base = ["splat", ply, "--size", "32x16", "--no-gif", "--no-progress"]
    cases = {"given": ["--mor", "50", "--airlight", "0.5,0.6,0.7"],
             "background": ["--mor", "50", "--background", "0.3"]}
    for want, extra in cases.items():
        rc, err = _run(base + extra + ["-o", tmp_path / want], capsys)
        assert rc == 0, err
        rec = _record(tmp_path / want)
        assert rec["airlight_source"] == want and "airlight_estimate" not in rec
    assert _record(tmp_path / "given")["airlight_linear"] == [0.5, 0.6, 0.7]
    rc, err = _run(base + ["-o", tmp_path / "clear"], capsys)
    assert rc == 0, err
    rec = _record(tmp_path / "clear")
    assert rec["airlight_source"] is None and rec["airlight_linear"] is None


def test_estimate_splat_airlight_api(tmp_path):
    from fogsim.splat.fog import estimate_splat_airlight

    s = _wall([0.6, 0.5, 0.4])
    pose = CameraPose((0.0, 0.0, 1.5))
    e = estimate_splat_airlight(s, None, pose, width=40, height=20)
    assert e.view_px == (1024, 512) and e.splat_pixels > 0
    np.testing.assert_allclose(e.airlight_linear, srgb_to_linear(np.array([0.6, 0.5, 0.4])), atol=0.004)
    with pytest.raises(FogsimInputError, match="shows no splats"):  # looking away from the wall
        estimate_splat_airlight(s, None, CameraPose((0.0, 0.0, 1.5), yaw_rad=np.pi), width=40, height=20)


# 2. a header comment holding the word end_header

def _ply_bytes(comment):
    names = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1",
             "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    head = ("ply\nformat binary_little_endian 1.0\n" + (f"comment {comment}\n" if comment else "")
            + "element vertex 1\n" + "".join(f"property float {n}\n" for n in names) + "end_header\n")
    row = np.array([10, 0, 1.5, 0.2, 0.3, 0.4, 2.0, -1, -1, -1, 1, 0, 0, 0], "<f4")
    return head.encode() + row.tobytes()


def test_ply_end_header_in_a_comment(tmp_path):
    p = tmp_path / "c.ply"
    p.write_bytes(_ply_bytes("see end_header below"))
    s = read_ply(p)
    assert len(s) == 1 and s.positions_m[0].tolist() == [10.0, 0.0, 1.5]
    p.write_bytes(_ply_bytes("end_header"))  # the word alone, after "comment"
    assert read_ply(p).positions_m.tolist() == s.positions_m.tolist()
    p.write_bytes(_ply_bytes("").replace(b"end_header\n", b"end_headerX\n"))
    with pytest.raises(FogsimInputError, match="no end_header"):
        read_ply(p)


# 3. a pipe (process substitution) or a device as the PLY

@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_ply_read_from_a_pipe(tmp_path):
    fifo = tmp_path / "p.ply"
    os.mkfifo(fifo)
    data = _ply_bytes("a pipe")

    def feed():
        with open(fifo, "wb") as f:
            f.write(data)

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    s = read_ply(fifo)
    t.join(10)
    assert len(s) == 1 and s.positions_m[0].tolist() == [10.0, 0.0, 1.5]


@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="no /dev/null")
def test_ply_device_is_not_a_regular_file(tmp_path):
    with pytest.raises(FogsimInputError, match=r"/dev/null: not a regular file \(a character device\)"):
        read_ply("/dev/null")
    with pytest.raises(FogsimInputError, match="no such PLY file"):
        read_ply(tmp_path / "none.ply")


# 4. CLI messages name the option or the file (and the camera)

def test_cli_start_not_finite_names_start(tmp_path, capsys):
    ply = write_ply(tmp_path / "w.ply", _wall([0.6, 0.5, 0.4]))
    rc, err = _run(["splat", ply, "--start", "nan,0,1", "--size", "32x16", "-o", tmp_path / "o"], capsys)
    assert rc == 2 and "--start 'nan,0,1'" in err and "finite" in err


def test_cli_yaw_step_checked_before_the_scene_is_read(tmp_path, capsys):
    # a missing .ply: the --yaw-step limit is checked first (before reading, before rendering)
    rc, err = _run(["splat", tmp_path / "none.ply", "--yaw-step", "1e308", "--frames", "3",
                    "--size", "32x16", "-o", tmp_path / "o"], capsys)
    assert rc == 2 and "--yaw-step 1e+308" in err and "3 frames" in err


def test_cli_metres_per_unit_absurd_names_the_option(tmp_path, capsys):
    ply = write_ply(tmp_path / "w.ply", _wall([0.6, 0.5, 0.4]))
    for v in ("1e300", "1e-300"):
        rc, err = _run(["splat", ply, "--metres-per-unit", v, "--mor", "50", "--size", "32x16",
                        "-o", tmp_path / "o"], capsys)
        assert rc == 2 and "--metres-per-unit" in err and "[1e-06, 1e+06]" in err


def _camera_json(path, fx, width=64, height=32):
    path.write_text(json.dumps([{"id": 0, "img_name": "a", "width": width, "height": height,
                                 "fx": fx, "fy": 50.0, "position": [0, 0, 0],
                                 "rotation": [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]}]))
    return path


def test_cli_camera_focal_length_names_file_and_camera(tmp_path, capsys):
    ply = write_ply(tmp_path / "w.ply", _wall([0.6, 0.5, 0.4]))
    cams = _camera_json(tmp_path / "cameras.json", 1e-300)
    rc, err = _run(["splat", ply, "--poses", cams, "--no-progress", "-o", tmp_path / "o"], capsys)
    assert rc == 2 and f"{cams}: camera 0: intrinsics fx=1e-300" in err
    # valid at its own size, below Intrinsics' range once scaled to --size
    cams = _camera_json(tmp_path / "cameras2.json", 0.0015)
    rc, err = _run(["splat", ply, "--poses", cams, "--size", "32x16", "--no-progress",
                    "-o", tmp_path / "o"], capsys)
    assert rc == 2 and f"--poses {cams}: camera 0 at 32x16 px: intrinsics fx=" in err


def test_cli_poses_directory_names_the_file(tmp_path, capsys):
    ply = write_ply(tmp_path / "w.ply", _wall([0.6, 0.5, 0.4]))
    d = tmp_path / "posesdir"
    d.mkdir()
    rc, err = _run(["splat", ply, "--poses", d, "--size", "32x16", "-o", tmp_path / "o"], capsys)
    assert rc == 2 and f"{d}: expected a JSON poses file, found a directory" in err
    from fogsim.splat.frame import read_inria_cameras

    with pytest.raises(FogsimInputError, match="expected a JSON cameras file, found a directory"):
        read_inria_cameras(d)


def test_api_trajectory_and_frame_limits_name_the_parameter():
    from fogsim.splat.frame import SceneFrame
    from fogsim.splat.trajectory import straight_trajectory

    with pytest.raises(FogsimInputError, match="yaw_step_rad=1e\\+308: 3 frames"):
        straight_trajectory(CameraPose(), 3, yaw_step_rad=1e308)
    with pytest.raises(FogsimInputError, match="step_m=1e\\+308: 3 frames"):
        straight_trajectory(CameraPose(), 3, step_m=1e308)
    with pytest.raises(FogsimInputError, match="step_m='1'"):
        straight_trajectory(CameraPose(), 3, step_m="1")
    with pytest.raises(FogsimInputError, match="metres_per_unit=1e\\+300"):
        SceneFrame(metres_per_unit=1e300)
    assert SceneFrame(metres_per_unit=1e6).metres_per_unit == 1e6


# 5. public API: type checks first, one-line FogsimInputError naming the parameter

def test_api_type_errors_name_the_parameter():
    s = Splats([[10.0, 0, 1.5]], [[0.5] * 3], [[1.0, 0, 0, 0]], [0.9], np.zeros((1, 1, 3)))
    with pytest.raises(FogsimInputError, match=r"concatenate: parts\[1\]: expected fogsim.splat.Splats, got str"):
        Splats.concatenate([s, "x"])
    with pytest.raises(FogsimInputError, match="concatenate: parts: expected a list"):
        Splats.concatenate(s)
    assert len(Splats.concatenate((s, s))) == 2
    with pytest.raises(FogsimInputError, match="max_distance_m='100'"):
        render_fog(s, Fog.from_mor(50.0), None, airlight=1.0, width=16, height=8,
                   method="screen_space", max_distance_m="100")
    with pytest.raises(FogsimInputError, match="path=3: expected a .ply file name"):
        read_ply(3)
