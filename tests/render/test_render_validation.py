"""Bad input to the path-tracer front end (fogsim.render) is refused with a one-line
FogsimInputError naming the parameter, before any render; numpy scalars are numbers."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from fogsim.physics.fog import Fog
from fogsim.render import (HomogeneousFog, cityscapes_instance_ids, export_scene, exposure_from_ev,
                           feature_buffers, height_exponential_fog, render_view)
from fogsim.render.exposure import EV100_RANGE, ev100_from_luminance
from fogsim.scene import CameraPose, default_intrinsics, generate_street_scene
from tests.checks import refused

HAVE_MITSUBA = importlib.util.find_spec("mitsuba") is not None
W, H = 8, 4


@pytest.fixture(scope="module")
def street():
    return generate_street_scene(0)


def _refused(name: str, fn, *args, **kw) -> str:
    return refused(fn, *args, match=name, **kw)


# --- cityscapes_instance_ids (bug 9) -------------------------------------------------------

def test_instance_ids_need_the_label_map_shape():
    msg = _refused("instance_ids", cityscapes_instance_ids, np.array([[26, 26, 26]]), np.array([[1]]))
    assert "(1, 1)" in msg and "(1, 3)" in msg
    _refused("instance_ids", cityscapes_instance_ids, np.array([26, 26]), np.array([[1, 2]]))
    _refused("label_ids", cityscapes_instance_ids, np.array([[26.5]]), np.array([[1]]))
    out = cityscapes_instance_ids(np.array([[26, 26, 7]], np.uint8), np.array([[1, 2, 0]], np.int32))
    assert out.tolist() == [[26001, 26002, 7]] and out.dtype == np.uint16


# --- exposure_from_ev (bug 24) -------------------------------------------------------------

@pytest.mark.parametrize("ev", [1e6, -1e6, math.inf, math.nan, "15", None, True, 1000.5, -1000.5])
def test_exposure_value_outside_its_range_is_refused(ev):
    _refused("ev100", exposure_from_ev, ev)


def test_exposure_value_range_ends_are_finite_and_positive():
    for ev in EV100_RANGE:
        k = exposure_from_ev(ev)
        assert math.isfinite(k) and k > 0 and math.isfinite(1.0 / k)
    assert exposure_from_ev(np.float32(15)) == exposure_from_ev(15.0)
    _refused("luminance_cd_m2", ev100_from_luminance, "1")


# --- HomogeneousFog: numpy scalars (bug 30) --------------------------------------------------

def test_fog_volume_takes_numpy_scalars():
    fog = Fog.from_mor(100.0)
    m = HomogeneousFog(fog, top_m=np.float32(200), extent_m=np.int64(50), center_xy_m=np.array([1.0, 2.0]))
    assert m.bounds_max_m == (51.0, 52.0, 200.0)
    assert type(m.top_m) is float and type(m.extent_m) is float
    hf = height_exponential_fog(fog, top_m=np.float32(100), extent_m=np.float64(50), nz=np.int64(4))
    assert hf.top_m == 100.0
    _refused("top_m", HomogeneousFog, fog, top_m=True)
    _refused("top_m", HomogeneousFog, fog, top_m="200")
    _refused("extent_m", HomogeneousFog, fog, extent_m=-1.0)
    _refused("center_xy_m", HomogeneousFog, fog, center_xy_m=(0.0,))
    _refused("nz", height_exponential_fog, fog, nz=2.0)


# --- render_view / feature_buffers / export_scene arguments (bugs 15, 16, 29) ---------------

@pytest.mark.parametrize("medium, hint", [(Fog.from_mor(100.0), "HomogeneousFog(fog"),
                                          ("fog", "make_fog_medium"),
                                          ("homogeneous", "make_fog_medium('homogeneous'"),
                                          (0.02, "fogsim.render.media")])
def test_medium_that_is_not_a_fog_volume_is_refused(street, medium, hint):
    msg = _refused("medium", render_view, street, width=W, height=H, spp=1, medium=medium)
    assert hint in msg
    k = default_intrinsics(W, H)
    _refused("medium", feature_buffers, street, k, street.camera, W, H, medium=medium)
    if HAVE_MITSUBA:
        _refused("medium", export_scene, street, k, width=W, height=H, medium=medium)


@pytest.mark.parametrize("rr", [0, -1, 1.5, True, "2"])
def test_rr_depth_must_be_an_int_ge_1(street, rr):
    _refused("rr_depth", render_view, street, width=W, height=H, spp=1, rr_depth=rr)
    if HAVE_MITSUBA:
        _refused("rr_depth", export_scene, street, default_intrinsics(W, H), width=W, height=H, rr_depth=rr)


@pytest.mark.parametrize("md", [0, -2, 2.0, True])
def test_max_depth_must_be_an_int_ge_1_or_minus_1(street, md):
    _refused("max_depth", render_view, street, width=W, height=H, spp=1, max_depth=md)


def test_view_arguments_of_the_wrong_type_are_refused(street):
    msg = _refused("pose", render_view, street, pose=(0.0, 0.0, 1.0), width=W, height=H, spp=1)
    assert "CameraPose" in msg
    _refused("scene", render_view, "street", width=W, height=H, spp=1)
    _refused("scene", render_view, None, width=W, height=H, spp=1)
    _refused("intrinsics", render_view, street, (100.0, 100.0, 4.0, 2.0), width=W, height=H, spp=1)
    _refused("threads", render_view, street, width=W, height=H, spp=1, threads=0)
    _refused("seed", render_view, street, width=W, height=H, spp=1, seed=-1)
    _refused("pose", feature_buffers, street, default_intrinsics(W, H), (0, 0, 1), W, H)
    _refused("width", feature_buffers, street, default_intrinsics(W, H), street.camera, 0, H)
    _refused("subpixels", feature_buffers, street, default_intrinsics(W, H), street.camera, W, H,
             subpixels=1.5)


@pytest.mark.skipif(not HAVE_MITSUBA, reason="needs mitsuba")
def test_valid_arguments_still_render(street):
    fog = HomogeneousFog(Fog.from_mor(100.0), top_m=np.float32(50), extent_m=200.0,
                         center_xy_m=street.camera.position_m[:2])
    r = render_view(street, width=W, height=H, spp=1, medium=fog, rr_depth=1, max_depth=np.int64(4),
                    variant="scalar_rgb", pose=CameraPose(street.camera.position_m))
    assert r.radiance_linear.shape == (H, W, 3) and np.isfinite(r.radiance_linear).all()
