"""Audit 22 regressions of ``fogsim.splat`` and ``fogsim splat``: the CLI keeps no frames in
memory, huge splats are drawn, gsplat refuses non-CUDA devices in one line, compressed PLYs are
read, and trained scenes get their units, up axis and INRIA cameras.json."""

import gc
import io
import json
import math
import struct
import weakref

import numpy as np
import pytest
from PIL import Image

from fogsim.cli.main import main
from fogsim.errors import FogsimInputError
from fogsim.scene import CameraPose
from fogsim.scene.raycast import default_intrinsics
from fogsim.splat import Splats, read_ply, render_splats, rgb_to_sh_dc, write_ply
from fogsim.splat.model import quaternion_to_matrix


def _few_splats(n=12, seed=0, degree=0):
    """``n`` splats 6-12 m ahead of the default CLI start (0, 0, 1.5), looking along +x."""
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(6, 12, n), rng.uniform(-2, 2, n), rng.uniform(0.5, 2.5, n)], axis=1)
    k = (degree + 1) ** 2
    sh = np.zeros((n, k, 3))
    sh[:, 0] = rgb_to_sh_dc(rng.uniform(0.1, 0.9, (n, 3)))
    sh[:, 1:] = rng.normal(0, 0.3, (n, k - 1, 3))
    return Splats(pos, rng.uniform(0.1, 0.5, (n, 3)), rng.normal(size=(n, 4)), rng.uniform(0.5, 0.95, n),
                  sh, color_space="linear")


# 1. the CLI kept every frame in memory (for the GIF) even with --no-gif

@pytest.mark.parametrize("flags", [["--no-gif"], [], ["--mp4", "--no-gif"], ["--mp4"]])
def test_splat_cli_holds_no_earlier_frame(tmp_path, monkeypatch, flags):
    import fogsim.splat.render as R

    real = R.encode_srgb8
    alive: list = []
    peak = [0]

    def encode(x):
        gc.collect()
        peak[0] = max(peak[0], sum(r() is not None for r in alive))
        a = real(x)
        alive.append(weakref.ref(a))
        return a

    monkeypatch.setattr(R, "encode_srgb8", encode)
    ply = tmp_path / "s.ply"
    write_ply(ply, _few_splats())
    out = tmp_path / "out"
    n = 10
    assert main(["splat", str(ply), "--size", "32x16", "--frames", str(n), "--step", "0.3",
                 "--fps", "4", "--no-progress", *flags, "-o", str(out)]) == 0
    assert len(alive) == n
    assert peak[0] <= 2  # the frame being written (and the one before, until rebound); not all
    if "--no-gif" in flags:
        assert not (out / "animation.gif").exists()
    else:
        gif = Image.open(out / "animation.gif")
        assert gif.n_frames == n and gif.info["loop"] == 0
        for i in (0, 4, n - 1):
            gif.seek(i)
            assert gif.info["duration"] == 250
            png = Image.open(out / "frames" / f"frame_{i:04d}.png").convert("RGB")
            buf = io.BytesIO()
            png.save(buf, format="GIF")  # the frame as Pillow's GIF encoder quantises it
            want = np.asarray(Image.open(buf).convert("RGB"))
            np.testing.assert_array_equal(np.asarray(gif.convert("RGB")), want)
    if "--mp4" in flags:
        import cv2

        cap = cv2.VideoCapture(str(out / "animation.mp4"))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n
        cap.release()
    else:
        assert not (out / "animation.mp4").exists()


def test_splat_cli_mp4_writer_that_cannot_open_leaves_no_file(tmp_path, monkeypatch, capsys):
    import cv2

    class Closed:
        def __init__(self, *a):
            pass

        def isOpened(self):  # noqa: N802 - OpenCV's name
            return False

    monkeypatch.setattr(cv2, "VideoWriter", Closed)
    ply = tmp_path / "s.ply"
    write_ply(ply, _few_splats(4))
    out = tmp_path / "out"
    assert main(["splat", str(ply), "--size", "16x8", "--frames", "2", "--mp4", "--no-progress",
                 "-o", str(out)]) == 0
    assert "animation.mp4 skipped" in capsys.readouterr().err
    assert not (out / "animation.mp4").exists() and Image.open(out / "animation.gif").n_frames == 2
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left


# 2. an int32 screen radius wrapped: splats of 1e8 m vanished (1e15 m came back)

@pytest.mark.parametrize("scale", [0.9e8, 1.0e8, 3e9, 1e15, 1e30])
@pytest.mark.parametrize("centre", [(10.0, 0.0, 0.0), (10.0, 1e5, 0.0)])  # ahead; far off to the side
def test_huge_splat_covers_the_image(scale, centre):
    s = Splats([centre], [[scale] * 3], [[1.0, 0, 0, 0]], [0.5],
               rgb_to_sh_dc([[0.9, 0.3, 0.1]])[:, None, :], color_space="linear")
    r = render_splats(s, None, CameraPose((0.0, 0.0, 0.0)), width=64, height=32)
    assert r.n_visible == 1
    np.testing.assert_allclose(r.alpha, 0.5, atol=1e-6)
    np.testing.assert_allclose(r.rgb_linear, np.broadcast_to([0.45, 0.15, 0.05], (32, 64, 3)), atol=1e-6)


# 3. render_fog_gsplat(device="cpu") failed with gsplat's bare IndexError

@pytest.mark.parametrize("device", ["cpu", "meta", "bogus", None, "cpu:0"])
def test_gsplat_refuses_a_device_that_is_not_cuda(device):
    pytest.importorskip("gsplat")
    pytest.importorskip("torch")
    from fogsim.physics import Fog
    from fogsim.splat.gsplat_backend import render_fog_gsplat

    with pytest.raises(FogsimInputError, match=r"device=") as e:
        render_fog_gsplat(_few_splats(2), Fog.from_mor(80.0), airlight=0.5, width=16, height=8,
                          device=device)
    assert "\n" not in str(e.value)


def test_gsplat_refuses_a_torch_cpu_device():
    pytest.importorskip("gsplat")
    torch = pytest.importorskip("torch")
    from fogsim.physics import Fog
    from fogsim.splat.gsplat_backend import render_fog_gsplat

    with pytest.raises(FogsimInputError, match="runs only on CUDA"):
        render_fog_gsplat(_few_splats(2), Fog.from_mor(80.0), airlight=0.5, width=16, height=8,
                          device=torch.device("cpu"))


# 4. compressed PLY (SuperSplat / gsplat "ply_compressed") was refused as "missing 'x'"

def test_read_ply_decodes_gsplats_compressed_ply(tmp_path):
    torch = pytest.importorskip("torch")
    exporter = pytest.importorskip("gsplat.exporter")
    g = torch.Generator().manual_seed(0)
    n = 600  # three chunks, the last one partly full
    means = torch.randn(n, 3, generator=g) * 5
    log_s = torch.randn(n, 3, generator=g) * 0.5 - 2
    quats = torch.randn(n, 4, generator=g)
    logit = torch.randn(n, generator=g) * 2
    sh0 = torch.randn(n, 1, 3, generator=g) * 0.5
    shn = torch.randn(n, 15, 3, generator=g) * 0.3
    for fmt, name in (("ply_compressed", "c.ply"), ("ply", "u.ply")):
        exporter.export_splats(means, log_s, quats, logit, sh0, shn, format=fmt, save_to=str(tmp_path / name))
    c, u = read_ply(tmp_path / "c.ply"), read_ply(tmp_path / "u.ply")
    keep = u.opacity > 1 / 255  # gsplat's compressed writer drops the others
    u = u.subset(keep)
    assert len(c) == len(u) == int(keep.sum()) and c.sh.shape == u.sh.shape == (len(u), 16, 3)
    # gsplat reorders the splats (Morton order): match them by position
    j = np.argmin(((c.positions_m[:, None] - u.positions_m[None]) ** 2).sum(-1), axis=1)
    assert len(set(j.tolist())) == len(c)
    span = u.positions_m.max(0) - u.positions_m.min(0)
    assert (np.abs(c.positions_m - u.positions_m[j]) <= span / 1023 / 2 + 1e-5).all()
    ls = np.log(u.scales)
    assert (np.abs(np.log(c.scales) - ls[j]) <= (ls.max(0) - ls.min(0)) / 1023 / 2 + 1e-5).all()
    assert np.abs(np.abs((c.rotations * u.rotations[j]).sum(1)) - 1).max() < 1e-5
    assert np.abs(c.opacity - u.opacity[j]).max() <= 0.5 / 255 + 1e-6
    dc = 0.5 + 0.28209479177387814 * u.sh[:, 0]
    assert (np.abs(c.sh[:, 0] - u.sh[j, 0]) * 0.28209479177387814
            <= (dc.max(0) - dc.min(0)) / 255 / 2 + 1e-5).all()
    assert np.abs(c.sh[:, 1:] - u.sh[j, 1:]).max() <= 8 / 256 / 2 + 1e-6
    assert c.color_space == "srgb"


def _compressed_ply(path, chunk, packed, sh_bytes=None, colour_bounds=True):
    """A compressed PLY by hand: ``chunk`` the 12 (or 18) bounds, ``packed`` (N, 4) uint32."""
    names = ["min_x", "min_y", "min_z", "max_x", "max_y", "max_z", "min_scale_x", "min_scale_y",
             "min_scale_z", "max_scale_x", "max_scale_y", "max_scale_z"]
    if colour_bounds:
        names += ["min_r", "min_g", "min_b", "max_r", "max_g", "max_b"]
    n = len(packed)
    head = ["ply", "format binary_little_endian 1.0", "element chunk 1"]
    head += [f"property float {p}" for p in names]
    head += [f"element vertex {n}"] + [f"property uint packed_{p}" for p in ("position", "rotation",
                                                                             "scale", "color")]
    if sh_bytes is not None:
        head += [f"element sh {n}"] + [f"property uchar f_rest_{i}" for i in range(sh_bytes.shape[1])]
    head.append("end_header")
    body = struct.pack(f"<{len(names)}f", *chunk) + np.asarray(packed, "<u4").tobytes()
    if sh_bytes is not None:
        body += np.asarray(sh_bytes, np.uint8).tobytes()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)
    return path


def test_read_ply_decodes_a_hand_packed_compressed_ply(tmp_path):
    bounds = [0.0, -1.0, 2.0, 2047.0, 1.0, 4.0, -3.0, -2.0, -1.0, -1.0, 0.0, 1.0]
    pos = (2047 << 21) | (0 << 11) | 1023        # x at its max, y at its min, z 1023 / 2047 of the way
    scale = (0 << 21) | (1023 << 11) | 2047      # log scales: min_x, max_y, max_z
    mid = 512                                    # (512 / 1023 - 0.5) sqrt 2 ~ 6.9e-4: near 0
    rot = (2 << 30) | (mid << 20) | (mid << 10) | mid  # largest component y: 180 deg about y
    colour = (255 << 24) | (0 << 16) | (51 << 8) | 204  # r max, g min, b 0.2 of the way; opacity 0.8
    sh = np.array([[0, 255, 128, 64, 1, 2, 3, 4, 5]], np.uint8)  # degree 1: 3 x 3, channel-major
    p = _compressed_ply(tmp_path / "h.ply", bounds + [0.1, 0.2, 0.3, 0.5, 0.6, 0.8],
                        [[pos, rot, scale, colour]], sh)
    s = read_ply(p)
    np.testing.assert_allclose(s.positions_m[0], [2047.0, -1.0, 2.0 + 2.0 * 1023 / 2047], atol=1e-9)
    np.testing.assert_allclose(np.log(s.scales[0]), [-3.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(s.rotations[0], [0, 0, 1, 0], atol=2e-3)
    assert np.argmax(np.abs(s.rotations[0])) == 2
    np.testing.assert_allclose(s.opacity, [0.8], atol=1e-9)
    rgb = 0.5 + 0.28209479177387814 * s.sh[0, 0].astype(float)
    np.testing.assert_allclose(rgb, [0.5, 0.2, 0.3 + 0.5 * 51 / 255], atol=1e-6)
    f = ((sh[0].astype(float) + 0.5) / 256 - 0.5) * 8   # red's 3, green's 3, blue's 3
    np.testing.assert_allclose(s.sh[0, 1:], f.reshape(3, 3).T, atol=1e-6)
    # SuperSplat's older files: no colour bounds, the colour as is
    q = _compressed_ply(tmp_path / "o.ply", bounds, [[pos, rot, scale, colour]], colour_bounds=False)
    o = read_ply(q)
    np.testing.assert_allclose(0.5 + 0.28209479177387814 * o.sh[0, 0].astype(float), [1.0, 0.0, 0.2],
                               atol=1e-6)
    assert o.sh.shape == (1, 1, 3)


def test_compressed_ply_problems_are_one_line(tmp_path):
    bounds = [0.0] * 6 + [-1.0] * 6
    p = _compressed_ply(tmp_path / "x.ply", bounds, [[0, 0, 0, 255]], colour_bounds=False)
    data = p.read_bytes().replace(b"element chunk 1", b"element chunk 2")
    (tmp_path / "y.ply").write_bytes(data + b"\0" * 48)
    with pytest.raises(FogsimInputError, match="2 chunks for 1 splats"):
        read_ply(tmp_path / "y.ply")
    (tmp_path / "z.ply").write_bytes(p.read_bytes()[:-3])
    with pytest.raises(FogsimInputError, match="truncated"):
        read_ply(tmp_path / "z.ply")


# 5. trained scenes: units, up axis, the camera of an INRIA cameras.json

def test_pose_from_rotation_inverts_camera_pose():
    from fogsim.splat.frame import pose_from_rotation

    rng = np.random.default_rng(5)
    poses = [CameraPose((1.0, 2.0, 3.0), *rng.uniform(-3, 3, 1), *rng.uniform(-1.5, 1.5, 1),
                        *rng.uniform(-3, 3, 1)) for _ in range(20)]
    poses += [CameraPose((0.0, 0.0, 9.0), 0.7, -math.pi / 2, 0.2),  # straight down, straight up
              CameraPose((0.0, 0.0, 9.0), 0.0, math.pi / 2, 1.0)]
    for p in poses:
        q = pose_from_rotation(p.position_m, p.rotation())
        np.testing.assert_allclose(q.rotation(), p.rotation(), atol=1e-9)
        assert q.position_m == p.position_m
    with pytest.raises(FogsimInputError, match="rotation"):
        pose_from_rotation((0, 0, 0), np.diag([1.0, 1.0, -1.0]))


@pytest.mark.parametrize("up", ["y", "-y", "x", "-x", "-z"])
def test_up_axis_goes_to_z(up):
    from fogsim.splat.frame import SceneFrame

    axis = {"x": 0, "y": 1, "z": 2}[up[-1]]
    v = np.zeros(3)
    v[axis] = -1.0 if up.startswith("-") else 1.0
    np.testing.assert_allclose(SceneFrame(up=up).point(v), [0, 0, 1])
    r = SceneFrame(up=up).rotation()
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_transformed_splats_look_the_same_from_the_moved_camera():
    """SH degree 3 view-dependent colours, rotated with the scene: the moved camera sees the image
    the original one saw; ray distances scale with the units."""
    from fogsim.splat.frame import pose_from_rotation

    s = _few_splats(30, seed=2, degree=3)
    k = default_intrinsics(48, 24)
    pose = CameraPose((0.5, -0.3, 1.4), yaw_rad=0.1, pitch_rad=0.05, roll_rad=-0.03)
    a = render_splats(s, k, pose, width=48, height=24)
    rng = np.random.default_rng(9)
    q = rng.normal(size=(1, 4))
    rot = quaternion_to_matrix(q / np.linalg.norm(q))[0]
    t = s.transformed(rot, 2.5)
    moved = pose_from_rotation(rot @ np.asarray(pose.position_m) * 2.5, rot @ pose.rotation())
    b = render_splats(t, k, moved, width=48, height=24)
    assert a.alpha.max() > 0.5
    np.testing.assert_allclose(b.rgb_linear, a.rgb_linear, atol=2e-5)
    np.testing.assert_allclose(b.alpha, a.alpha, atol=2e-5)
    fin = np.isfinite(a.distance_m) & (a.alpha > 0.1)
    np.testing.assert_allclose(b.distance_m[fin], 2.5 * a.distance_m[fin], rtol=1e-4)
    with pytest.raises(FogsimInputError, match="rotation"):
        s.transformed(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(FogsimInputError, match="scale"):
        s.transformed(None, 0.0)


def _inria_cameras(poses, k, size, frame):
    """cameras.json entries of fogsim poses in ``frame``, by the INRIA code's own steps:
    COLMAP's world-to-camera [R | t] of the scene-frame camera, inverted (``camera_to_JSON``)."""
    u, m = frame.rotation(), frame.metres_per_unit
    out = []
    for i, p in enumerate(poses):
        c2w = u.T @ p.rotation()                      # scene frame, OpenCV camera axes
        centre = u.T @ np.asarray(p.position_m) / m
        r_wc = c2w.T
        rt = np.eye(4)
        rt[:3, :3] = r_wc
        rt[:3, 3] = -r_wc @ centre
        w2c = np.linalg.inv(rt)                       # INRIA names the camera-to-world "W2C"
        out.append({"id": i, "img_name": f"{i:05d}", "width": size[0], "height": size[1],
                    "position": w2c[:3, 3].tolist(), "rotation": [x.tolist() for x in w2c[:3, :3]],
                    "fy": k.fy, "fx": k.fx})
    return out


def test_cli_renders_a_trained_scene_from_its_cameras_json(tmp_path):
    """A procedural street's splats moved into a y-up frame of 0.5 m units, seen from a
    cameras.json made from fogsim poses: with --up/--metres-per-unit the same foggy frames (and
    depths) as the metric splats from the fogsim poses; at half the cameras' size too."""
    from fogsim.splat.frame import SceneFrame

    from fogsim.scene import generate_street_scene
    from fogsim.splat.build import splats_from_scene

    built = splats_from_scene(generate_street_scene(1), width=64, height=32, stride=2)
    metric = tmp_path / "metric.ply"
    write_ply(metric, built.splats)
    p0 = built.poses[0]
    poses = [p0, CameraPose((p0.position_m[0] + 2.0, p0.position_m[1] + 0.3, p0.position_m[2] + 0.2),
                            p0.yaw_rad + 0.1, -0.05, 0.02)]
    (tmp_path / "poses.json").write_text(json.dumps([
        {"position_m": list(p.position_m), "yaw_rad": p.yaw_rad, "pitch_rad": p.pitch_rad,
         "roll_rad": p.roll_rad} for p in poses]))
    frame = SceneFrame(up="-y", metres_per_unit=0.5)
    scene = tmp_path / "scene.ply"
    write_ply(scene, built.splats.transformed(frame.rotation().T, 1 / frame.metres_per_unit))
    cams = tmp_path / "cameras.json"
    cams.write_text(json.dumps(_inria_cameras(poses, default_intrinsics(128, 64), (128, 64), frame)))
    fog = ["--mor", "60", "--height-fog", "4", "--background", "0.5", "--no-gif", "--no-progress"]
    for size in ([], ["--size", "64x32"]):
        want = "128x64" if not size else "64x32"
        a, b = tmp_path / f"a{want}", tmp_path / f"b{want}"
        assert main(["splat", str(metric), "--poses", str(tmp_path / "poses.json"), "--size", want,
                     *fog, "-o", str(a)]) == 0
        assert main(["splat", str(scene), "--poses", str(cams), "--up=-y", "--metres-per-unit", "0.5",
                     *size, *fog, "-o", str(b)]) == 0
        recs = [json.loads(x) for x in (b / "manifest.jsonl").read_text().splitlines()]
        assert recs[0]["width"] == int(want.split("x")[0])
        assert recs[0]["source"]["up"] == "-y" and recs[0]["source"]["metres_per_unit"] == 0.5
        np.testing.assert_allclose(recs[1]["pose"]["position_m"], poses[1].position_m, atol=1e-9)
        for i in range(2):
            fa = np.asarray(Image.open(a / "frames" / f"frame_{i:04d}.png")).astype(int)
            fb = np.asarray(Image.open(b / "frames" / f"frame_{i:04d}.png")).astype(int)
            assert fa.std() > 5 and np.abs(fa - fb).max() <= 1
            da, db = np.load(a / "depth" / f"frame_{i:04d}.npy"), np.load(b / "depth" / f"frame_{i:04d}.npy")
            assert (np.isfinite(da) == np.isfinite(db)).all()
            np.testing.assert_allclose(db[np.isfinite(da)], da[np.isfinite(da)], rtol=1e-4)
    # without the frame options the same scene is not the same picture
    c = tmp_path / "c"
    assert main(["splat", str(scene), "--poses", str(cams), *fog, "-o", str(c)]) == 0
    fc = np.asarray(Image.open(c / "frames" / "frame_0000.png")).astype(int)
    fa = np.asarray(Image.open(tmp_path / "a128x64" / "frames" / "frame_0000.png")).astype(int)
    assert np.abs(fa - fc).mean() > 5


def _fails(argv, capsys):
    """``fogsim`` with ``argv``: its exit code and its stderr (one line expected)."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        rc = exc.code
    return rc, capsys.readouterr().err


def test_cli_intrinsics_option(tmp_path, capsys):
    ply = tmp_path / "s.ply"
    write_ply(ply, _few_splats(8))
    k = default_intrinsics(32, 16)
    base = ["splat", str(ply), "--size", "32x16", "--no-gif", "--no-progress"]
    assert main(base + ["-o", str(tmp_path / "a")]) == 0
    same = f"{k.fx!r},{k.fy!r},{k.cx!r},{k.cy!r}"  # the default camera, given
    assert main(base + ["--intrinsics", same, "-o", str(tmp_path / "b")]) == 0
    assert main(base + ["--intrinsics", "20,20,10,8", "-o", str(tmp_path / "c")]) == 0
    img = {n: np.asarray(Image.open(tmp_path / n / "frames" / "frame_0000.png")).astype(int) for n in "abc"}
    np.testing.assert_array_equal(img["a"], img["b"])
    assert np.abs(img["a"] - img["c"]).max() > 20
    rec = json.loads((tmp_path / "c" / "manifest.jsonl").read_text())
    assert (rec["fx"], rec["fy"], rec["cx"], rec["cy"]) == (20.0, 20.0, 10.0, 8.0)
    rc, err = _fails(base + ["--intrinsics", "20,20,10", "-o", str(tmp_path / "d")], capsys)
    assert rc == 2 and "--intrinsics '20,20,10': expected four numbers" in err and err.count("\n") == 1


def test_cli_cameras_json_problems(tmp_path, capsys):
    from fogsim.splat.frame import SceneFrame

    ply = tmp_path / "s.ply"
    write_ply(ply, _few_splats(4))
    good = _inria_cameras([CameraPose((0.0, 0.0, 1.5))], default_intrinsics(32, 16), (32, 16), SceneFrame())
    cases = [
        ([{k: v for k, v in good[0].items() if k != "fx"}], "camera 0: missing 'fx'"),
        ([good[0], {**good[0], "width": 40}], "2 sizes"),
        ([{**good[0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}], "not a proper rotation"),
        ([{**good[0], "fy": -3}], "fy=-3"),
    ]
    for data, match in cases:
        (tmp_path / "c.json").write_text(json.dumps(data))
        rc, err = _fails(["splat", str(ply), "--poses", str(tmp_path / "c.json"), "--no-progress",
                          "-o", str(tmp_path / "o")], capsys)
        assert rc == 2 and match in err and err.count("\n") == 1, err
    # different sizes with --size: each camera scaled to it
    (tmp_path / "c.json").write_text(json.dumps([good[0], {**good[0], "width": 64, "height": 32,
                                                           "fx": 2 * good[0]["fx"]}]))
    assert main(["splat", str(ply), "--poses", str(tmp_path / "c.json"), "--size", "32x16", "--no-gif",
                 "--no-progress", "-o", str(tmp_path / "o")]) == 0
    recs = [json.loads(x) for x in (tmp_path / "o" / "manifest.jsonl").read_text().splitlines()]
    assert recs[0]["fx"] == pytest.approx(recs[1]["fx"]) == pytest.approx(good[0]["fx"])


def test_cli_frame_options_warn_with_procedural(tmp_path, capsys):
    assert main(["splat", "--procedural", "0", "--size", "16x8", "--up=y", "--metres-per-unit", "2",
                 "--no-gif", "--no-progress", "-o", str(tmp_path / "o")]) == 0
    assert "--up, --metres-per-unit have no effect with --procedural" in capsys.readouterr().err


# review: the near plane stays 0.2 scene units, and --procedural ignores the frame options

def _near_setup(tmp_path):
    write_ply(tmp_path / "near.ply", Splats([[0, 0, 0.3]], [[0.02] * 3], [[1, 0, 0, 0]], [0.99],
                                            np.full((1, 1, 3), 2.0)))
    (tmp_path / "cam.json").write_text(json.dumps([
        {"id": 0, "img_name": "a", "width": 64, "height": 48, "fx": 60.0, "fy": 60.0,
         "position": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}]))


@pytest.mark.parametrize("mpu", ["1", "0.4", "3"])
def test_metres_per_unit_does_not_change_what_is_drawn(tmp_path, mpu):
    """A splat 0.3 units ahead of the training camera (3DGS draws it: beyond its 0.2-unit near
    plane) is drawn at every scale: the near plane scales with the units."""
    _near_setup(tmp_path)
    out = tmp_path / f"o{mpu}"
    assert main(["splat", str(tmp_path / "near.ply"), "--poses", str(tmp_path / "cam.json"),
                 "--up=-y", "--metres-per-unit", mpu, "-o", str(out), "--no-progress", "--no-gif"]) == 0
    img = np.asarray(Image.open(out / "frames" / "frame_0000.png"))
    rec = json.loads((out / "manifest.jsonl").read_text().splitlines()[0])
    assert rec["visible"] == 1 and img.max() > 200


def test_near_plane_is_an_option_of_the_renderers():
    s = Splats([[0.3, 0, 0]], [[0.02] * 3], [[1, 0, 0, 0]], [0.99], np.full((1, 1, 3), 2.0),
               color_space="linear")
    pose = CameraPose((0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    k = default_intrinsics(32, 16)
    assert render_splats(s, k, pose).n_visible == 1
    assert render_splats(s, k, pose, near_m=0.5).n_visible == 0
    with pytest.raises(FogsimInputError, match="near_m"):
        render_splats(s, k, pose, near_m=0.0)


def test_procedural_ignores_up_for_its_cameras_json(tmp_path, capsys):
    (tmp_path / "cam1.json").write_text(json.dumps([
        {"id": 0, "img_name": "a", "width": 64, "height": 32, "fx": 40.0, "fy": 40.0,
         "position": [0, -1.5, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}]))
    poses = []
    for up in ("z", "-y"):
        out = tmp_path / f"p{up}"
        assert main(["splat", "--procedural", "0", "--poses", str(tmp_path / "cam1.json"), f"--up={up}",
                     "-o", str(out), "--no-progress", "--no-gif"]) == 0
        poses.append(json.loads((out / "manifest.jsonl").read_text().splitlines()[0])["pose"])
    assert poses[0] == poses[1]
    assert "--up has no effect" in capsys.readouterr().err
