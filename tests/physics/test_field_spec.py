"""Fog fields from specs: parsed, seeded, rebuilt from their records, and the same field through
the camera, the LiDAR and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.errors import FogsimInputError
from fogsim.image import ImageGeometry, fog_image
from fogsim.camera.intrinsics import Intrinsics
from fogsim.io.images import read_rgb, write_image
from fogsim.lidar import fog_points
from fogsim.physics import Fog
from fogsim.physics.field_spec import field_from_spec, parse_field_spec
from fogsim.physics.medium import medium_from_dict, medium_label


def test_specs_parse_and_refuse_clearly():
    assert parse_field_spec("banks:coverage=0.4,bank_size_m=60") == \
        ("banks", {"coverage": 0.4, "bank_size_m": 60})
    assert parse_field_spec("fog.npz") == ("file", {"path": "fog.npz"})
    with pytest.raises(FogsimInputError, match="unknown kind 'smoke'"):
        parse_field_spec("smoke")
    with pytest.raises(FogsimInputError, match="not key=value"):
        parse_field_spec("banks:coverage")
    with pytest.raises(FogsimInputError, match="banks"):
        field_from_spec("banks:colour=3", Fog.from_mor(80.0))
    with pytest.raises(FogsimInputError, match="far_mor_m"):
        field_from_spec("gradient", Fog.from_mor(80.0))
    with pytest.raises(FogsimInputError, match="no such file"):
        field_from_spec("missing.npz", Fog.from_mor(80.0))


def test_a_spec_field_is_seeded_and_rebuilt_from_its_record():
    fog = Fog.from_mor(80.0)
    a = field_from_spec("banks:coverage=0.5", fog, seed=3)
    b = field_from_spec("banks:coverage=0.5", fog, seed=3)
    c = field_from_spec("banks:coverage=0.5", fog, seed=4)
    assert np.array_equal(a.density, b.density) and not np.array_equal(a.density, c.density)
    back = medium_from_dict(json.loads(json.dumps(a.stated())))
    assert np.array_equal(back.density, a.density) and back.stated() == a.stated()
    assert medium_label(a) == "mor_80_banks_coverage0.5_seed3"


def test_npz_spec_loads_a_saved_field(tmp_path):
    f = field_from_spec("patches", Fog.from_beta(0.02), seed=1)
    f.to_npz(tmp_path / "f.npz")
    g = field_from_spec(str(tmp_path / "f.npz"), Fog.from_beta(0.02))
    assert np.array_equal(g.density, f.density)


def test_camera_pose_places_the_camera_in_the_field():
    """A camera looking along +y from (0, -50, 2) through a visibility gradient along y sees the
    same optical depth as the field's own ray integral from that pose."""
    from fogsim.scene import CameraPose

    fog = Fog.from_mor(60.0)
    field = field_from_spec("gradient:far_mor_m=1000,start_m=-40,end_m=40,direction=y", fog)
    pose = CameraPose(position_m=(0.0, -50.0, 2.0), yaw_rad=np.pi / 2)
    k = Intrinsics(fx=20.0, fy=20.0, cx=7.5, cy=5.5, pixel_origin=0)
    d = np.full((12, 16), 80.0)
    geo = ImageGeometry.from_distance(d, k, camera_to_world=pose.to_world())
    img = np.full((12, 16, 3), 90, np.uint8)
    res = fog_image(img, geo, field)
    centre = pose.rotation() @ np.array([0.0, 0.0, 1.0])
    assert np.allclose(centre, [0.0, 1.0, 0.0])
    tau = field.optical_depth_along(pose.position_m, centre, 80.0)
    t_c = np.exp(-tau)
    assert res.transmittance[5:7, 7:9].mean() == pytest.approx(float(t_c), rel=0.02)
    with pytest.raises(FogsimInputError, match="camera_to_world"):
        ImageGeometry.from_distance(d, k, camera_to_world=np.ones((4, 4)))


def test_lidar_and_camera_rays_through_one_point_see_one_optical_depth():
    fog = Fog.from_mor(50.0)
    field = field_from_spec("banks:coverage=0.6,extent_m=200", fog, seed=2)
    target = np.array([[30.0, 5.0, 1.0]])
    sensor = np.array([0.0, 0.0, 1.73])
    rel = target - sensor
    r = float(np.linalg.norm(rel))
    pts = np.c_[rel, [0.8]]
    res = fog_points(pts, field, intensity_scale="unit", lost="keep", sensor_to_world=sensor)
    tau = float(field.optical_depth_along(sensor, rel[0] / r, r))
    if res.labels[0] == 1:
        assert res.points[0, 3] == pytest.approx(0.8 * np.exp(-2 * tau), rel=1e-9)
    else:
        assert res.labels[0] in (2, 3) and np.exp(-2 * tau) < 0.5


def test_fog_field_on_the_command_line(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (24, 40, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", img)
    np.save(tmp_path / "z.npy", np.linspace(3.0, 200.0, 24 * 40).reshape(24, 40))
    base = ["image", str(tmp_path / "a.png"), "--depth", str(tmp_path / "z.npy"),
            "--intrinsics", "30,30,19.5,11.5", "--mor", "80"]
    assert fogsim_main(base + ["--fog-field", "banks", "--fog-seed", "5", "-o", str(tmp_path / "f.png")]) == 0
    want = fog_image(img, ImageGeometry.from_depth(np.load(tmp_path / "z.npy"),
                                                   Intrinsics(30, 30, 19.5, 11.5, pixel_origin=0)),
                     field_from_spec("banks", Fog.from_mor(80.0), seed=5))
    np.testing.assert_array_equal(read_rgb(tmp_path / "f.png"), want.foggy)
    assert fogsim_main(base + ["--fog-field", "banks", "--height-fog", "4", "-o", str(tmp_path / "g.png")]) == 2


def test_derived_spec_fields_keep_or_drop_their_spec_honestly():
    from fogsim.physics.field import advect

    f = field_from_spec("banks", Fog.from_mor(80.0), seed=1)
    g = f.with_steps(16)
    back = medium_from_dict(g.stated())
    assert back.steps == 16 and np.array_equal(back.density, f.density)
    assert medium_label(g) == "mor_80_banks_seed1_steps16"
    moved = advect(f, (3.0, 0.0, 0.0), 10.0)
    assert moved.stated()["type"] == "FogField"  # a new grid: described, not rebuildable
    with pytest.raises(FogsimInputError, match="cannot rebuild"):
        medium_from_dict(moved.stated())


def test_field_sampler_draws_seeded_fields_for_training():
    from fogsim.augment import FogFieldSampler, UniformMOR

    s = FogFieldSampler(UniformMOR(50.0, 200.0), ["banks:coverage=0.5", "patches"])
    a = [s.sample_fog(np.random.default_rng(9)) for _ in range(2)]
    assert np.array_equal(a[0].density, a[1].density) and a[0].stated() == a[1].stated()
    rng = np.random.default_rng(1)
    draws = [s.sample_fog(rng) for _ in range(12)]
    assert len({d.kind for d in draws}) == 2  # both specs drawn
    assert len({d.stated()["digest"] for d in draws}) == 12
    assert all(50.0 <= d.ground_fog().mor_m <= 200.0 for d in draws)
    back = medium_from_dict(draws[3].stated())  # a worker rebuilds the sample's field
    assert np.array_equal(back.density, draws[3].density)
    with pytest.raises(FogsimInputError, match="unknown kind"):
        FogFieldSampler(UniformMOR(50.0, 200.0), ["smog"])
