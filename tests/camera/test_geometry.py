"""Camera geometry: distance factor, z <-> distance, disparity conventions, intrinsics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fogsim.camera import (
    Intrinsics,
    cityscapes_disparity_to_depth,
    disparity_to_depth,
    distance_factor,
    distance_to_z_depth,
    middlebury_disparity_to_depth,
    z_depth_to_distance,
)
from fogsim.errors import FogsimInputError


@pytest.mark.parametrize("origin", [0, 1])
def test_physical_factor_is_one_at_principal_point(origin):
    # principal point on pixel (row 3, col 5) in 0-based indices
    k = Intrinsics(fx=10.0, fy=20.0, cx=5 + origin, cy=3 + origin, pixel_origin=origin)
    f = distance_factor((7, 11), k)
    assert f.shape == (7, 11)
    assert f[3, 5] == 1.0
    assert np.all(f >= 1.0)
    assert np.argmin(f) == 3 * 11 + 5
    # one pixel right: sqrt(1 + (1/fx)^2); one pixel down: sqrt(1 + (1/fy)^2)
    assert f[3, 6] == pytest.approx(math.sqrt(1 + 0.01), rel=1e-15)
    assert f[4, 5] == pytest.approx(math.sqrt(1 + 1 / 400), rel=1e-15)
    assert f[0, 0] == pytest.approx(math.sqrt(1 + (5 / 10) ** 2 + (3 / 20) ** 2), rel=1e-15)


def test_reference_factor_is_spec_formula():
    k = Intrinsics(fx=2262.52, fy=2265.30, cx=1096.98, cy=513.137, pixel_origin=1)
    h, w = 9, 13
    f = distance_factor((h, w), k, "reference")
    for r in range(h):
        for c in range(w):
            X, Y = c + 1, r + 1  # 1-based
            want = math.sqrt((k.fx ** 2 + (X - k.cx) ** 2 + (Y - k.cy) ** 2) / k.fx ** 2)
            assert f[r, c] == pytest.approx(want, rel=1e-15)


def test_reference_uses_fx_for_both_axes():
    a = Intrinsics(fx=100.0, fy=100.0, cx=3.0, cy=3.0, pixel_origin=1)
    b = Intrinsics(fx=100.0, fy=50.0, cx=3.0, cy=3.0, pixel_origin=1)
    np.testing.assert_array_equal(distance_factor((6, 6), a, "reference"),
                                  distance_factor((6, 6), b, "reference"))
    assert not np.array_equal(distance_factor((6, 6), a), distance_factor((6, 6), b))
    # reference ignores pixel_origin: (1-based) pixel X=cx, Y=cy gives 1
    assert distance_factor((6, 6), a, "reference")[2, 2] == 1.0


def test_unknown_convention():
    k = Intrinsics(fx=1.0, fy=1.0, cx=0.0, cy=0.0)
    with pytest.raises(FogsimInputError, match="convention"):
        distance_factor((2, 2), k, "opencv")


@pytest.mark.parametrize("conv", ["physical", "reference"])
def test_round_trip_and_inf(conv):
    rng = np.random.default_rng(1)
    k = Intrinsics(fx=30.0, fy=35.0, cx=10.2, cy=6.7)
    z = rng.uniform(0.5, 200.0, (12, 20))
    z[0, 0] = np.inf
    z[1, 1] = 0.0
    d = z_depth_to_distance(z, k, conv)
    assert d[0, 0] == np.inf and d[1, 1] == 0.0
    fin = np.isfinite(z) & (z > 0)
    assert np.all(d[fin] >= z[fin])
    back = distance_to_z_depth(d, k, conv)
    np.testing.assert_allclose(back[fin], z[fin], rtol=1e-14)
    assert back[0, 0] == np.inf and back[1, 1] == 0.0


def test_depth_validation():
    k = Intrinsics(fx=10.0, fy=10.0, cx=1.0, cy=1.0, width=4, height=3)
    with pytest.raises(FogsimInputError, match="NaN"):
        z_depth_to_distance(np.full((3, 4), np.nan), k)
    with pytest.raises(FogsimInputError, match="negative"):
        z_depth_to_distance(-np.ones((3, 4)), k)
    with pytest.raises(FogsimInputError, match=r"\(H, W\)"):
        z_depth_to_distance(np.ones(4), k)
    with pytest.raises(FogsimInputError, match="calibration 4x3"):
        z_depth_to_distance(np.ones((4, 3)), k)
    with pytest.raises(FogsimInputError, match="^mydepth"):
        z_depth_to_distance(np.full((3, 4), np.nan), k, name="mydepth")


def test_disparity_to_depth():
    z = disparity_to_depth(np.array([0.0, 1.0, 2.0, np.nan]), 0.5, 1000.0)
    assert z[0] == np.inf
    assert z[1] == 500.0 and z[2] == 250.0
    assert np.isnan(z[3])
    with pytest.raises(FogsimInputError, match="negative"):
        disparity_to_depth(np.array([1.0, -1.0]), 0.5, 1000.0)
    with pytest.raises(FogsimInputError, match="baseline"):
        disparity_to_depth(np.ones(2), 0.0, 1000.0)
    with pytest.raises(FogsimInputError, match="fx"):
        disparity_to_depth(np.ones(2), 0.5, -1.0)


def test_cityscapes_disparity_conventions():
    k = Intrinsics(fx=2262.52, fy=2265.30, cx=1096.98, cy=513.137, pixel_origin=1, baseline_m=0.209313)
    raw = np.array([[0, 1, 257], [513, 2, 65535]], dtype=np.uint16)
    depth, invalid = cityscapes_disparity_to_depth(raw, k)
    np.testing.assert_array_equal(invalid, [[True, False, False], [False, False, False]])
    assert depth[0, 0] == np.inf and depth[0, 1] == np.inf
    assert depth[0, 2] == pytest.approx(0.209313 * 2262.52, rel=1e-15)  # d = 1 px
    assert depth[1, 0] == pytest.approx(0.209313 * 2262.52 / 2, rel=1e-15)  # d = 2 px
    assert depth[1, 1] == pytest.approx(0.209313 * 2262.52 * 256, rel=1e-15)  # d = 1/256 px
    assert depth[1, 2] == pytest.approx(0.209313 * 2262.52 * 256 / 65534, rel=1e-15)


def test_cityscapes_disparity_errors():
    k = Intrinsics(fx=1.0, fy=1.0, cx=0.0, cy=0.0, baseline_m=0.2)
    with pytest.raises(FogsimInputError, match="uint16"):
        cityscapes_disparity_to_depth(np.ones((2, 2), np.uint8), k)
    with pytest.raises(FogsimInputError, match="baseline"):
        cityscapes_disparity_to_depth(np.ones((2, 2), np.uint16),
                                      Intrinsics(fx=1.0, fy=1.0, cx=0.0, cy=0.0))


def test_middlebury():
    z = middlebury_disparity_to_depth(np.array([10.0, np.inf, np.nan]), 0.2, 1000.0, 10.0)
    assert z[0] == pytest.approx(10.0)
    assert np.isnan(z[1]) and np.isnan(z[2])


@pytest.mark.parametrize("kw, name", [
    (dict(fx=0.0), "fx"), (dict(fy=-1.0), "fy"), (dict(fx=math.nan), "fx"),
    (dict(fx=math.inf), "fx"), (dict(cx=math.nan), "cx"), (dict(cy=math.inf), "cy"),
    (dict(pixel_origin=2), "pixel_origin"), (dict(baseline_m=0.0), "baseline_m"),
    (dict(baseline_m=-0.2), "baseline_m"), (dict(fx="100"), "fx"),
])
def test_intrinsics_validation(kw, name):
    base = dict(fx=100.0, fy=100.0, cx=5.0, cy=5.0)
    with pytest.raises(FogsimInputError, match=name):
        Intrinsics(**{**base, **kw})


def test_intrinsics_scaled_keeps_principal_point_centre():
    k = Intrinsics(fx=100.0, fy=80.0, cx=9.5, cy=4.5, width=20, height=10)  # exact centre, 0-based
    s = k.scaled(0.5)
    assert (s.fx, s.fy, s.width, s.height) == (50.0, 40.0, 10, 5)
    assert (s.cx, s.cy) == (4.5, 2.0)
    k1 = Intrinsics(fx=100.0, fy=80.0, cx=10.5, cy=5.5, pixel_origin=1)  # same centre, 1-based
    s1 = k1.scaled(0.5)
    assert (s1.cx, s1.cy) == (5.5, 3.0)
    k.check_shape((10, 20))
    with pytest.raises(FogsimInputError, match="does not match"):
        k.check_shape((20, 10))


def test_distance_to_z_depth_checks_the_calibrated_size():
    """z_depth_to_distance refused a map of the wrong size; its inverse returned wrong depths."""
    import numpy as np
    import pytest

    from fogsim.camera.geometry import distance_to_z_depth
    from fogsim.camera.intrinsics import Intrinsics
    from fogsim.errors import FogsimInputError

    k = Intrinsics(fx=2262.5, fy=2265.3, cx=1023.5, cy=511.5, width=2048, height=1024)
    with pytest.raises(FogsimInputError, match=r"distance: size 512x256 does not match the camera calibration"):
        distance_to_z_depth(np.full((256, 512), 40.0), k)
    assert distance_to_z_depth(np.full((1024, 2048), 40.0), k).shape == (1024, 2048)
