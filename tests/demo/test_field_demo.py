"""The demo's patchy-fog part: one field for every sensor, a drifting sequence, reproducible."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from PIL import Image, ImageSequence

from fogsim.demo.field_demo import (
    DEFAULT_SPEC,
    build_field,
    field_part,
    sensor_to_world,
)
from fogsim.io.images import read_rgb
from fogsim.physics import Fog

FRAMES = 4


def _run(out, **kw):
    kw = {"seed": 3, "width": 64, "height": 32, "frames": FRAMES, "frame_dt_s": 2.0,
          "wind_m_per_s": (8.0, 3.0, 0.0), "path_traced": False, "log": lambda _m: None, **kw}
    return field_part(out, **kw)


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_field_part_writes_frame_and_drift_reproducibly(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    (sec, seq), rows = _run(a)
    _run(b)
    for s in (sec, seq):
        for _cap, rel in s.images:
            assert (a / rel).is_file(), rel
    rels = {rel for _c, rel in sec.images}
    assert {"field/camera_field.png", "field/camera_mean.png", "field/lidar_field.png",
            "field/lidar_mean.png"} <= rels
    # captions state the spec, the seed, the MOR and the wind
    words = " ".join([sec.description, seq.description] + [c for c, _ in sec.images + seq.images])
    assert DEFAULT_SPEC in words and "seed 3" in words and "MOR 60 m" in words
    assert "wind (8, 3, 0) m/s" in words
    # the animated GIF: FRAMES frames, looping, and the fog drifts (frames differ)
    gif = Image.open(a / "field/drift.gif")
    assert gif.n_frames == FRAMES and gif.info.get("loop") == 0
    frames = [np.asarray(f.convert("RGB"), dtype=np.int16) for f in ImageSequence.Iterator(gif)]
    for f0, f1 in itertools.pairwise(frames):
        assert np.abs(f1 - f0).mean() > 0.05
    strip = read_rgb(a / "field/drift_strip.png")
    assert strip.shape[1] > FRAMES * 64
    assert len(rows) == 2 and all(len(th) == len(ca) > 0 for th, ca in rows)
    # same seed, same bytes (every file: pictures, LiDAR plots, GIF)
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys() and fa == fb
    # the patchy field is not its homogeneous mean
    assert sec.numbers["mean_t_field"] != sec.numbers["mean_t_homogeneous"]
    assert sec.numbers["mean_mor_m"] > sec.numbers["mor_in_bank_m"]


def test_build_field_is_the_spec_field_centred_on_the_camera():
    from fogsim.physics.field_spec import field_from_spec

    fog = Fog.from_mor(60.0)
    spec = "banks:coverage=0.5,bank_size_m=60,extent_m=100,top_m=20"
    f = build_field(spec, fog, 5, (10.0, -1.75))
    g = field_from_spec(spec, fog, 5)
    np.testing.assert_array_equal(f.density, g.density)
    assert f.bounds_min_m == (-90.0, -101.75, g.bounds_min_m[2])
    assert build_field(spec, fog, 6, (10.0, -1.75)).digest() != f.digest()
    p = build_field("patches:extent_m=100,top_m=20", fog, 1, (0.0, 4.0))
    assert p.bounds_max_m[1] == 104.0


def test_sensor_pose_is_the_camera_xy_at_lidar_height():
    from fogsim.scene import generate_street_scene

    scene = generate_street_scene(0)
    t = sensor_to_world(scene)
    np.testing.assert_array_equal(t[:3, :3], np.eye(3))
    assert tuple(t[:2, 3]) == tuple(scene.camera.position_m[:2]) and t[2, 3] == 1.73


def test_camera_is_foggier_inside_a_bank(tmp_path):
    """Controlled case: a fog bank fills the half-space left of the camera (world +y) and nothing
    is on the right; with a fixed airlight the left of the picture is pulled to it, the right is
    untouched."""
    from fogsim.physics.field import FogField
    from fogsim.scene import generate_street_scene

    cx, cy, _ = generate_street_scene(0).camera.position_m
    bank = FogField.constant(Fog.from_mor(40.0), (cx - 300.0, cy, -1.0), (cx + 300.0, cy + 300.0, 40.0))
    airlight = 0.9
    _run(tmp_path, seed=0, width=96, height=48, field=bank, airlight=(airlight,) * 3, lidar=False,
         frames=2)
    clear = read_rgb(tmp_path / "field/camera_clear.png").astype(float)
    foggy = read_rgb(tmp_path / "field/camera_field.png").astype(float)
    L = airlight * 255.0
    q = clear.shape[1] // 4
    left, right = np.s_[:, :q], np.s_[:, -q:]
    off_clear_l = np.abs(clear[left] - L).mean()
    off_fog_l = np.abs(foggy[left] - L).mean()
    assert off_fog_l < 0.6 * off_clear_l          # inside the bank: close to the airlight
    np.testing.assert_allclose(foggy[right], clear[right], atol=1.0)  # outside: clear air
    mean = read_rgb(tmp_path / "field/camera_mean.png").astype(float)
    # the homogeneous mean fogs both sides
    assert np.abs(mean[right] - L).mean() < np.abs(clear[right] - L).mean()


def test_field_part_path_traced_pair(tmp_path):
    mi = pytest.importorskip("mitsuba")
    variant = "scalar_rgb" if "scalar_rgb" in mi.variants() else None  # no JIT: fastest at this size
    (sec, _seq), _rows = _run(tmp_path, lidar=False, frames=2, path_traced=True, pt_width=32, pt_height=16,
                             spp=2, variant=variant)
    rels = {rel for _c, rel in sec.images}
    assert {"field/path_traced_field.png", "field/path_traced_mean.png"} <= rels
    for rel in rels:
        assert (tmp_path / rel).is_file()
    img = read_rgb(tmp_path / "field/path_traced_field.png")
    assert img.shape == (16, 32, 3)
    assert sec.numbers["path_traced"]["spp"] == 2
    # exposed like the ray-cast frames (cd/m^2 radiance at exposure 1 is all white)
    for rel in ("field/path_traced_field_median3.png", "field/path_traced_mean_median3.png"):
        m = read_rgb(tmp_path / rel).astype(float).mean()
        assert 20.0 < m < 220.0, (rel, m)
