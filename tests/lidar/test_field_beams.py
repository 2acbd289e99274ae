"""The LiDAR through a 3-D fog field: the fused beam kernel (FogField.lidar_beams) is the exact
integrator along every beam, and fog_points through it equals the generic per-beam path."""

import numpy as np
import pytest

from fogsim.lidar import fog_points
from fogsim.physics import Fog
from fogsim.physics.field import FogField, fbm_banks


def _pose(rng):
    a, b = rng.uniform(-np.pi, np.pi, 2)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    t = np.eye(4)
    t[:3, :3] = rz @ ry
    t[:3, 3] = rng.uniform(-30, 30, 3) * [1, 1, 0.1] + [0, 0, 2]
    return t


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_lidar_beams_are_the_exact_optical_depth_along_each_beam(dtype):
    rng = np.random.default_rng(3)
    field = fbm_banks(Fog.from_mor(80.0), rng, shape=(24, 32, 40), extent_m=60.0, top_m=20.0)
    t = _pose(rng)
    n = 3000
    pts = np.c_[rng.normal(0, 40, (n, 3)), rng.uniform(0, 1, n)].astype(dtype)
    pts[:5, :3] = 0.0  # the origin: a zero-length beam along rot @ x
    tau, alpha = field.lidar_beams(pts, t, 1.0, wavelength_nm=905.0)
    p = pts[:, :3].astype(np.float64)
    r = np.linalg.norm(p, axis=1)
    u = np.where(r[:, None] > 0, p / np.where(r > 0, r, 1)[:, None], [1.0, 0, 0]) @ t[:3, :3].T
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ref = field.optical_depth_along(t[:3, 3], u, r, wavelength_nm=905.0)
    np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-15)
    assert (tau[:5] == 0).all() and (ref > 0).mean() > 0.5  # most beams see fog
    np.testing.assert_allclose(alpha, field.extinction_per_m(t[:3, 3] + u, wavelength_nm=905.0),
                               rtol=1e-12, atol=1e-18)


def test_lidar_beams_through_a_constant_field_are_the_homogeneous_fog():
    fog = Fog.from_mor(70.0)
    field = FogField.constant(fog, (-200, -200, -5), (200, 200, 50))
    rng = np.random.default_rng(1)
    n = 5000
    pts = np.c_[rng.uniform(-100, 100, (n, 2)), rng.uniform(-3, 3, n), rng.uniform(0, 1, n)]
    t = np.eye(4)
    t[2, 3] = 1.7
    tau, alpha = field.lidar_beams(pts, t, 1.0)
    r = np.linalg.norm(pts[:, :3], axis=1)
    np.testing.assert_allclose(tau, fog.sigma_t_per_m * r, rtol=1e-6)
    np.testing.assert_allclose(alpha, fog.sigma_t_per_m, rtol=1e-6)
    # the whole plan: the field gives the homogeneous fog's cloud
    a = fog_points(pts, field, intensity_scale="unit", lost="keep", sensor_to_world=(0, 0, 1.7))
    b = fog_points(pts, fog, intensity_scale="unit", lost="keep")
    assert (a.labels != b.labels).sum() <= 2  # decisions at exact ties may flip by an ulp
    same = a.labels == b.labels
    np.testing.assert_allclose(a.points[same], b.points[same], rtol=1e-6, atol=1e-9)


class _Generic:
    """A FogField seen only through the FogMedium protocol (no lidar_beams): the generic path."""

    def __init__(self, field):
        self._f = field

    def __getattr__(self, name):
        if name == "lidar_beams":
            raise AttributeError(name)
        return getattr(self._f, name)


def test_fused_field_path_equals_the_generic_per_beam_path():
    rng = np.random.default_rng(7)
    field = fbm_banks(Fog.from_mor(40.0), rng, shape=(32, 32, 32), extent_m=80.0, top_m=30.0)
    n = 4000
    pts = np.c_[rng.normal(0, 25, (n, 3)) * [1, 1, 0.1], rng.uniform(0, 1, n)].astype(np.float32)
    t = _pose(rng)
    a = fog_points(pts, field, intensity_scale="unit", lost="keep", sensor_to_world=t)
    b = fog_points(pts, _Generic(field), intensity_scale="unit", lost="keep", sensor_to_world=t)
    assert (a.labels != b.labels).sum() <= 2
    same = a.labels == b.labels
    np.testing.assert_allclose(a.points[same], b.points[same], rtol=1e-6)
    assert a.counts()["fog return"] + a.counts()["attenuated"] > 0


def _scan(rng, n=60000):
    """A KITTI-like scan: 64 rings -24.9 .. +2 deg, ground at -1.73 m, walls up to 80 m."""
    el = np.deg2rad(rng.uniform(-24.9, 2.0, n))
    az = rng.uniform(-np.pi, np.pi, n)
    u = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    with np.errstate(divide="ignore"):
        r = np.where(u[:, 2] < 0, np.minimum(1.73 / -u[:, 2], rng.uniform(3, 80, n)), rng.uniform(3, 80, n))
    return np.c_[u * r[:, None], rng.uniform(0, 1, n)].astype(np.float32)


@pytest.mark.parametrize("rough", [False, True])
def test_the_sensor_centred_table_is_within_its_error_bound_of_the_exact_beams(rough):
    rng = np.random.default_rng(11)
    field = fbm_banks(Fog.from_mor(150.0), np.random.default_rng(0), shape=(64, 64, 64), extent_m=150.0,
                      top_m=60.0)
    if rough:  # white-noise voxels: the worst case
        field = field.with_(density=rng.uniform(0, 1, field.shape).astype(np.float32))
    pts = _scan(rng)
    t = np.eye(4)
    t[2, 3] = 1.73
    te, ae = field.lidar_beams(pts, t, 1.0, method="exact")
    tt, at = field.lidar_beams(pts, t, 1.0, method="table")
    e = np.abs(tt - te)
    bound, p99 = (0.1, 2e-2) if rough else (1e-2, 1e-3)  # measured 6.6e-2, 1.2e-2 and 6.1e-3
    assert e.max() <= bound and np.quantile(e, 0.99) <= p99
    np.testing.assert_allclose(at, ae, rtol=2e-3)
    auto = field.lidar_beams(pts, t, 1.0)[0]
    np.testing.assert_array_equal(auto, tt)  # many points: auto takes the table


def test_table_needs_the_sensor_in_the_box_and_auto_falls_back_to_exact():
    from fogsim.errors import FogsimInputError

    field = fbm_banks(Fog.from_mor(80.0), np.random.default_rng(3), shape=(16, 16, 16), extent_m=50.0, top_m=20.0)
    pts = _scan(np.random.default_rng(2), 8000)
    t = np.eye(4)
    t[:3, 3] = (200.0, 0.0, 1.73)  # outside the box
    with pytest.raises(FogsimInputError, match="outside"):
        field.lidar_beams(pts, t, 1.0, method="table")
    np.testing.assert_array_equal(field.lidar_beams(pts, t, 1.0)[0], field.lidar_beams(pts, t, 1.0, method="exact")[0])
    t[:3, 3] = (0.0, 0.0, 1.73)
    few = pts[:100]
    np.testing.assert_array_equal(field.lidar_beams(few, t, 1.0)[0], field.lidar_beams(few, t, 1.0, method="exact")[0])
    with pytest.raises(FogsimInputError, match="method"):
        field.lidar_beams(pts, t, 1.0, method="fast")


def test_fog_points_field_beams_option():
    field = fbm_banks(Fog.from_mor(60.0), np.random.default_rng(4), shape=(32, 64, 64), extent_m=100.0, top_m=30.0)
    pts = _scan(np.random.default_rng(5), 30000)
    a = fog_points(pts, field, intensity_scale="unit", lost="keep", sensor_to_world=(0, 0, 1.73), field_beams="exact")
    b = fog_points(pts, field, intensity_scale="unit", lost="keep", sensor_to_world=(0, 0, 1.73), field_beams="table")
    assert (a.labels != b.labels).mean() < 2e-3
    same = a.labels == b.labels
    np.testing.assert_allclose(a.points[same], b.points[same], rtol=1e-2, atol=1e-3)
