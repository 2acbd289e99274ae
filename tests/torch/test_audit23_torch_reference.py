"""The torch reference convention takes the principal point as the numpy pipeline does: one
camera written 0-based or 1-based gives one distance map."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsim.camera import Intrinsics  # noqa: E402
from fogsim.camera.geometry import distance_factor as np_distance_factor  # noqa: E402
from fogsim.torch.functional import distance_factor, intrinsics_tensor  # noqa: E402


@pytest.mark.parametrize("origin", [0, 1])
def test_torch_reference_distance_factor_matches_numpy_in_both_pixel_origins(origin):
    k = Intrinsics(fx=40.0, fy=41.0, cx=15.3, cy=7.7, pixel_origin=origin)
    want = np_distance_factor((16, 32), k, "reference")
    kt, o = intrinsics_tensor(k, 1, "cpu")
    got = distance_factor(16, 32, kt, o, "reference")[0, 0].numpy()
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)


def test_one_camera_both_ways_is_one_map():
    a = Intrinsics(fx=40.0, fy=41.0, cx=15.0, cy=7.0, pixel_origin=0)
    b = Intrinsics(fx=40.0, fy=41.0, cx=16.0, cy=8.0, pixel_origin=1)
    ka, oa = intrinsics_tensor(a, 1, "cpu")
    kb, ob = intrinsics_tensor(b, 1, "cpu")
    np.testing.assert_array_equal(distance_factor(8, 20, ka, oa, "reference").numpy(),
                                  distance_factor(8, 20, kb, ob, "reference").numpy())
