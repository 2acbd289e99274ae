"""The drifting-fog sequence driver (fogsim.physics.drift): scene voxelisation, and 2 frames of a
tiny field through the camera, LiDAR, a custom (splat-like) renderer and the path tracer."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.physics import Fog
from fogsim.physics.drift import (
    DriftFrame,
    bev_picture,
    camera_renderer,
    lidar_renderer,
    path_tracer_renderer,
    render_sequence,
    solid_from_scene,
)
from fogsim.physics.field import FieldSequence, FogField, divergence_free_wind
from fogsim.scene import labels as L
from fogsim.scene.model import Box, Cylinder, Ground, GroundStrip, Sphere, StreetScene

FOG = Fog.from_mor(40.0)


def _scene() -> StreetScene:
    return StreetScene(boxes=(Box((12.0, -6.0, 0.0), (16.0, -3.0, 6.0), L.BUILDING),
                              Box((8.0, 1.0, 0.0), (12.5, 2.8, 1.5), L.CAR, instance_id=1)),
                       cylinders=(Cylinder((6.0, -4.0), 0.0, 5.0, 1.1, L.POLE),),
                       spheres=(Sphere((6.0, 4.0, 3.0), 1.5, L.VEGETATION),),
                       ground=Ground(strips=(GroundStrip(-3.5, 3.5, L.ROAD),)))


def _field() -> FogField:
    rng = np.random.default_rng(0)
    return FogField(FOG, rng.uniform(0.2, 1.0, (8, 16, 24)).astype(np.float32), (-8.0, -8.0, 0.0),
                    (28.0, 8.0, 8.0))


def test_solid_from_scene_voxelises_the_solid_primitives():
    f = _field()
    m = solid_from_scene(_scene(), f)
    x, y, z = f.cell_centres()
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    want = ((X >= 12) & (X <= 16) & (Y >= -6) & (Y <= -3) & (Z <= 6)) | \
           ((X >= 8) & (X <= 12.5) & (Y >= 1) & (Y <= 2.8) & (Z <= 1.5)) | \
           (((X - 6) ** 2 + (Y + 4) ** 2 <= 1.1 ** 2) & (Z <= 5))
    np.testing.assert_array_equal(m, want.transpose(2, 1, 0))
    assert m.any()
    with_trees = solid_from_scene(_scene(), f, exclude_labels=())
    assert with_trees.sum() > m.sum()  # the foliage sphere only when asked
    with pytest.raises(FogsimInputError, match="scene"):
        solid_from_scene("street", f)


def test_the_driver_renders_two_frames_through_every_renderer():
    scene, f = _scene(), _field()
    solid = solid_from_scene(scene, f)
    wind = divergence_free_wind(f, (3.0, 1.0, 0.0), solid=solid)
    seq = FieldSequence(f, wind, solid=solid, diffusion_m2_per_s=0.5, clock_s=0.5)
    seen = []

    def splat_like(frame: DriftFrame):  # the hook another renderer plugs into
        seen.append((frame.index, frame.time_s, frame.field.digest()))
        return frame.field.mean_density

    renderers = {"camera": camera_renderer(scene, 48, 24), "lidar": lidar_renderer(scene, azimuth_step_deg=4.0),
                 "splat": splat_like}
    out = list(render_sequence(seq, [0.0, 2.0], renderers))
    assert [fr.index for fr, _ in out] == [0, 1] and [fr.time_s for fr, _ in out] == [0.0, 2.0]
    (f0, r0), (f1, r1) = out
    assert list(r0) == ["camera", "lidar", "splat"]
    assert np.all(f1.field.density[solid] == 0)
    assert f0.field.digest() != f1.field.digest()  # the fog moved
    # every renderer saw the frame's field
    assert seen == [(0, 0.0, f0.field.digest()), (1, 2.0, f1.field.digest())]
    for fr, r in out:
        assert r["camera"].foggy.shape == (24, 48, 3)
        assert r["camera"].parameters()["medium"]["digest"] == fr.field.digest()
        assert r["lidar"].points.shape[0] > 0
    assert not np.array_equal(r0["camera"].transmittance, r1["camera"].transmittance)
    pic = bev_picture(r1["lidar"].points, r1["lidar"].labels_out, extent_m=30.0, width=64, height=32)
    assert pic.shape == (32, 64, 3) and pic.any()
    with pytest.raises(FogsimInputError, match="renderers"):
        next(render_sequence(seq, [0.0], {"bad": 3}))


def test_the_path_tracer_renders_the_frame_field():
    pytest.importorskip("mitsuba")
    scene, f = _scene(), _field()
    seq = FieldSequence(f, (2.0, 0.0, 0.0), boundary="closed", clock_s=1.0)
    ((_fr, r),) = list(render_sequence(seq, [1.0], {"pt": path_tracer_renderer(scene, 16, 8, spp=2)}))
    img = np.asarray(r["pt"].radiance_linear)
    assert img.shape[:2] == (8, 16) and np.isfinite(img).all() and img.max() > 0


def test_the_splat_renderer_fogs_the_splats_with_each_frame_field():
    from fogsim.physics.drift import splat_renderer

    scene, f = _scene(), _field()
    solid = solid_from_scene(scene, f)
    wind = divergence_free_wind(f, (3.0, 1.0, 0.0), solid=solid)
    seq = FieldSequence(f, wind, solid=solid, clock_s=0.5)
    out = list(render_sequence(seq, [0.0, 2.0], {"splat": splat_renderer(scene, 48, 24),
                                                 "camera": camera_renderer(scene, 48, 24)}))
    (_, r0), (_, r1) = out
    s0, s1 = r0["splat"], r1["splat"]
    assert s0.foggy_rgb_linear.shape == (24, 48, 3)
    assert not np.allclose(s0.foggy_rgb_linear, s1.foggy_rgb_linear)  # the fog moved
    assert np.array_equal(s0.rgb_linear, s1.rgb_linear)  # the scene did not
    # fog dims the scene towards the airlight: the foggy splat view differs from the clear one
    assert np.abs(s0.foggy_rgb_linear - s0.rgb_linear).mean() > 0
