"""The fused fast path (fogsim.image._fused.fog_u8_fused) against the unfused pieces, bit for bit."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fogsim.camera.geometry import z_depth_to_distance
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image import _fused
from fogsim.image._fused import fog_u8_fused
from fogsim.image.compose import _BOUNDS, MODES, compose_fog
from fogsim.physics.transmittance import transmittance
from tests.conftest import shared_path

# compose_fog's name of the linear-light mode ("linear" before it became "physical")
PHYS = "physical" if "physical" in MODES else "linear"
CONV = {"linear": "physical", "reference": "reference"}
K0 = Intrinsics(fx=31.0, fy=29.5, cx=20.3, cy=11.7, pixel_origin=0)
K1 = Intrinsics(fx=2268.36, fy=2225.54, cx=1048.64, cy=519.277, pixel_origin=1)


def unfused(clear, z, beta, L, mode, k=None, convention=None, is_distance=False):
    """What the pipeline computes today: distance, transmittance, compose_fog."""
    d = np.asarray(z, np.float64) if is_distance else z_depth_to_distance(z, k, convention or CONV[mode])
    b = np.asarray(beta, np.float64).reshape(-1)
    t = transmittance(d, float(b[0]) if b.size == 1 or np.all(b == b[0]) else b)
    return compose_fog(clear, t, L, mode=PHYS if mode == "linear" else "reference"), t, d


def scene(h=23, w=37, seed=0, dtype=np.float64, sky_rows=3):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    img[0, :5] = (0, 0, 0)
    img[1, :5] = (255, 255, 255)
    z = rng.uniform(0.0, 900.0, (h, w))
    z[:sky_rows] = np.inf
    z[-1, :4] = 0.0
    z[-1, 4:8] = rng.uniform(0.0, 1e-3, 4)
    return img, z.astype(dtype)


# ---- the 8-bit encoder ------------------------------------------------------------------------
@numba.njit
def _encode_all(v):
    out = np.empty(v.shape[0], np.uint8)
    for i in range(v.shape[0]):
        out[i] = _fused._encode_linear(v[i], _fused._BOUNDS256, _fused._CELL_START)
    return out


def test_encoder_cells_hold_at_most_one_boundary():
    cells = _BOUNDS.view(np.uint64) >> _fused._CELL_SHIFT
    assert np.all(np.diff(cells) > 0)  # consecutive boundaries fall in distinct cells
    assert _fused._CELL_START[0] == 0 and _fused._CELL_START[-1] == 255


def test_encoder_equals_searching_the_boundaries():
    rng = np.random.default_rng(1)
    edges = (np.arange(1, int(_fused._LAST_CELL) + 1, dtype=np.uint64) << _fused._CELL_SHIFT).view(np.float64)
    v = np.concatenate([rng.uniform(0, 1, 1 << 18), rng.uniform(0, 1e-3, 1 << 14), _BOUNDS,
                        np.nextafter(_BOUNDS, 0), np.nextafter(_BOUNDS, 2), edges[::7],
                        np.nextafter(edges[::7], 0), [0.0, 5e-324, 1e-300, 1.0, 1 + 2**-52, 1 + 2**-51]])
    want = np.searchsorted(_BOUNDS, v, side="right")  # the code: boundaries at or below v
    np.testing.assert_array_equal(_encode_all(v), want)
    assert _encode_all(np.array([2.0, np.inf, np.nan, -1.0])).dtype == np.uint8  # no stray reads


# ---- bit identity with the unfused pipeline ---------------------------------------------------
@pytest.mark.parametrize("mode", ["linear", "reference"])
@pytest.mark.parametrize("convention", ["physical", "reference"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("beta", [0.013, (0.02, 0.013, 0.008), (0.0, 0.01, 0.02), 0.0, 2.5])
@pytest.mark.parametrize("k", [K0, K1], ids=["origin0", "origin1"])
def test_matches_unfused(mode, convention, dtype, beta, k):
    img, z = scene(dtype=dtype)
    L = np.array([0.82, 0.85, 0.9])
    b3 = np.broadcast_to(np.asarray(beta, float), (3,))
    got, stats = fog_u8_fused(img, z, b3, L, mode=mode, intrinsics=k, convention=convention)
    want, _, _ = unfused(img, z, beta, L, mode, k, convention)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.uint8 and got.shape == img.shape
    zf = z[np.isfinite(z)].astype(np.float64)
    assert stats == (0, 0.0, float(zf.max()))


@pytest.mark.parametrize("mode", ["linear", "reference", "physical"])
def test_distance_input_and_extra_outputs(mode):
    img, d = scene(h=17, w=64, seed=2)
    m = "linear" if mode == "physical" else mode
    for beta in (0.01, (0.03, 0.02, 0.01)):
        want, t, _ = unfused(img, d, beta, 0.7, m, is_distance=True)
        t3 = t if t.ndim == 3 else np.repeat(t[..., None], 3, axis=2)
        for dt in (np.float64, np.float32):
            tout = np.full(img.shape, -1.0, dt)
            dout = np.full(d.shape, -1.0, dt)
            got, _ = fog_u8_fused(img, d, np.broadcast_to(beta, (3,)), 0.7, mode=mode,
                                  depth_is_distance=True, transmittance_out=tout, distance_out=dout)
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(tout, t3.astype(dt))
            np.testing.assert_array_equal(dout, d.astype(dt))
    t2 = np.empty(d.shape)
    fog_u8_fused(img, d, 0.01, 0.7, mode=mode, depth_is_distance=True, transmittance_out=t2)
    np.testing.assert_array_equal(t2, transmittance(d, 0.01))


def test_distance_out_is_z_depth_to_distance():
    img, z = scene(seed=3)
    for conv in ("physical", "reference"):
        d = np.empty(z.shape)
        fog_u8_fused(img, z, 0.01, 0.5, mode="linear", intrinsics=K1, convention=conv, distance_out=d)
        np.testing.assert_array_equal(d, z_depth_to_distance(z, K1, conv))


def test_out_buffer_reused():
    a, za = scene(seed=4)
    b, zb = scene(seed=5)
    out = np.zeros_like(a)
    for mode in ("linear", "reference"):
        for img, z, beta in ((a, za, 0.01), (b, zb, 0.05), (a, za, 0.01)):
            got, _ = fog_u8_fused(img, z, beta, (0.6, 0.7, 0.8), mode=mode, intrinsics=K0, out=out)
            assert got is out
            fresh, _ = fog_u8_fused(img, z, beta, (0.6, 0.7, 0.8), mode=mode, intrinsics=K0)
            np.testing.assert_array_equal(out, fresh)


def test_blocks_and_wide_rows_give_the_same_result(monkeypatch):
    img, z = scene(h=50, w=300, seed=6)
    want, _ = fog_u8_fused(img, z, 0.02, 0.8, mode="linear", intrinsics=K1)
    for block in (1, 300, 301, 3 * 300 * 7):
        monkeypatch.setattr(_fused, "_BLOCK_VALUES", block)
        got, _ = fog_u8_fused(img, z, 0.02, 0.8, mode="linear", intrinsics=K1)
        np.testing.assert_array_equal(got, want)
        got, _ = fog_u8_fused(img, z, (0.02, 0.01, 0.03), 0.8, mode="reference", intrinsics=K1,
                              convention="reference")
        np.testing.assert_array_equal(got, unfused(img, z, (0.02, 0.01, 0.03), 0.8, "reference", K1)[0])


def test_exp_underflow_range_matches_numpy():
    # beta * D from 700 to 760: subnormal and zero transmittance
    img, _ = scene(h=8, w=64, seed=7)
    d = np.linspace(700.0, 760.0, 8 * 64).reshape(8, 64)
    for mode in ("linear", "reference"):
        t = np.empty(d.shape)
        got, _ = fog_u8_fused(img, d, 1.0, 0.0, mode=mode, depth_is_distance=True, transmittance_out=t)
        np.testing.assert_array_equal(t, np.exp(-d))
        np.testing.assert_array_equal(got, unfused(img, d, 1.0, 0.0, mode, is_distance=True)[0])


def test_noncontiguous_inputs():
    img, z = scene(seed=8)
    want, st_ = fog_u8_fused(img, z, 0.01, 0.5, mode="linear", intrinsics=K0)
    bgr = np.ascontiguousarray(img[..., ::-1])[..., ::-1]  # a view with negative strides
    got, st2 = fog_u8_fused(bgr, np.asfortranarray(z), 0.01, 0.5, mode="linear", intrinsics=K0)
    np.testing.assert_array_equal(got, want)
    assert st2 == st_
    got, _ = fog_u8_fused(img, z.astype(">f8"), 0.01, 0.5, mode="linear", intrinsics=K0)
    np.testing.assert_array_equal(got, want)
    zi = np.round(np.where(np.isfinite(z), z, 0)).astype(np.int32)
    got, _ = fog_u8_fused(img, zi, 0.01, 0.5, mode="linear", intrinsics=K0)
    np.testing.assert_array_equal(got, unfused(img, zi, 0.01, 0.5, "linear", K0)[0])


# ---- depth statistics -------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_stats_nan_negative_inf(dtype):
    img, z = scene(seed=9)
    z = z.astype(np.float64)
    z[5, 5] = np.nan
    z[6, 7] = np.nan
    z[7, 1] = -2.5
    z[8, 2] = -np.inf
    z[9, 3] = 1e30
    z = z.astype(dtype)
    for mode in ("linear", "reference"):
        got, (nan, lo, hi) = fog_u8_fused(img, z, 0.01, 0.5, mode=mode, intrinsics=K0)
        assert got.shape == img.shape  # written (meaningless there), without error
        assert nan == 2
        assert lo == -np.inf
        assert hi == float(np.float64(dtype(1e30)))
    z[8, 2] = 4.0
    _, (nan, lo, hi) = fog_u8_fused(img, z, 0.01, 0.5, mode="linear", intrinsics=K0)
    assert (nan, lo) == (2, -2.5)


def test_stats_edge_cases():
    img = np.zeros((2, 3, 3), np.uint8)
    k = Intrinsics(5.0, 5.0, 1.0, 0.5)
    assert fog_u8_fused(img, np.full((2, 3), np.inf), 0.1, 1.0, mode="linear", intrinsics=k)[1] == (
        0, np.inf, -np.inf)
    assert fog_u8_fused(img, np.full((2, 3), np.nan), 0.1, 1.0, mode="linear", intrinsics=k)[1] == (
        6, np.inf, -np.inf)
    z = np.array([[0.0, -0.0, 3.0], [np.inf, 2.0, np.nan]], np.float32)
    nan, lo, hi = fog_u8_fused(img, z, 0.1, 1.0, mode="reference", intrinsics=k)[1]
    assert (nan, lo, hi) == (1, 0.0, 3.0) and not lo < 0


# ---- argument checks --------------------------------------------------------------------------
def test_argument_errors():
    img, z = scene(h=4, w=9)
    ok = {"mode": "linear", "intrinsics": K0}
    bad = [
        ({"mode": "srgb"}, "mode"),
        ({"convention": "opencv"}, "convention"),
        ({"intrinsics": None}, "intrinsics"),
        ({"intrinsics": Intrinsics(1.0, 1.0, 0.0, 0.0, width=10, height=4)}, "calibration"),
        ({"out": np.empty((4, 9, 3), np.float32)}, "out"),
        ({"out": np.empty((4, 9, 3), np.uint8)[:, ::-1]}, "out"),
        ({"transmittance_out": np.empty((4, 9), np.int32)}, "transmittance_out"),
        ({"distance_out": np.empty((4, 9, 3))}, "distance_out"),
    ]
    for kw, match in bad:
        with pytest.raises(FogsimInputError, match=match):
            fog_u8_fused(img, z, 0.01, 0.5, **{**ok, **kw})
    with pytest.raises(FogsimInputError, match="non-grey|shape"):
        fog_u8_fused(img, z, (0.01, 0.02, 0.03), 0.5, transmittance_out=np.empty((4, 9)), **ok)
    for beta in (-0.01, np.nan, (0.1, 0.2), np.inf):
        with pytest.raises(FogsimInputError, match="beta"):
            fog_u8_fused(img, z, beta, 0.5, **ok)
    for L in (1.5, (0.1, 0.2), np.nan):
        with pytest.raises(FogsimInputError, match="airlight"):
            fog_u8_fused(img, z, 0.01, L, **ok)
    with pytest.raises(FogsimInputError, match="image"):
        fog_u8_fused(img.astype(np.float64), z, 0.01, 0.5, **ok)
    with pytest.raises(FogsimInputError, match="depth"):
        fog_u8_fused(img, z[:-1], 0.01, 0.5, **ok)
    with pytest.raises(FogsimInputError, match="depth"):
        fog_u8_fused(img, z.astype(np.complex128), 0.01, 0.5, **ok)


# ---- property test ----------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(data=st.data(), mode=st.sampled_from(["linear", "reference"]),
       conv=st.sampled_from(["physical", "reference"]), grey=st.booleans(),
       dtype=st.sampled_from([np.float32, np.float64]))
def test_property_matches_unfused(data, mode, conv, grey, dtype):
    h = data.draw(st.integers(1, 9))
    w = data.draw(st.integers(1, 19))
    img = data.draw(hnp.arrays(np.uint8, (h, w, 3)))
    z = data.draw(hnp.arrays(dtype, (h, w), elements=st.one_of(
        st.floats(0, 5000, width=32), st.just(np.inf), st.just(0.0))))
    beta = data.draw(st.lists(st.floats(0, 0.5), min_size=1 if grey else 3, max_size=1 if grey else 3))
    L = data.draw(st.lists(st.floats(0, 1), min_size=3, max_size=3))
    got, stats = fog_u8_fused(img, z, np.broadcast_to(beta, (3,)), L, mode=mode, intrinsics=K0,
                              convention=conv)
    np.testing.assert_array_equal(got, unfused(img, z, beta, L, mode, K0, conv)[0])
    assert stats[0] == 0 and stats[1] == float(z.min())


# ---- golden data ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def synscapes():
    from fogsim.io.depth import read_camera_json, read_depth
    from fogsim.io.images import read_rgb

    root = shared_path("synscapes", "1")
    z32 = np.load(root / "1_depth_float32.npz")["depth"]  # float32 as stored (Fortran order)
    return (root, read_rgb(root / "1_rgb.png"), read_camera_json(root / "camera.json"),
            read_depth(root / "1_depth_float32.npz").depth_m, z32)


@pytest.mark.golden
@pytest.mark.parametrize("beta", [0.005, 0.01, 0.02, 0.03, 0.06])
def test_golden_synscapes_reference(synscapes, beta):
    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.io.images import read_rgb

    root, rgb, cam, z, z32 = synscapes
    L = estimate_airlight_reference(rgb).value
    got, stats = fog_u8_fused(rgb, z, beta, L, mode="reference", intrinsics=cam, convention="reference")
    want, _, _ = unfused(rgb, z, beta, L, "reference", cam, "reference")
    np.testing.assert_array_equal(got, want)
    assert stats[0] == 0 and stats[1] >= 0
    assert z32.dtype == np.float32
    np.testing.assert_array_equal(
        fog_u8_fused(rgb, z32, beta, L, mode="reference", intrinsics=cam, convention="reference")[0], got)
    png = root / "reference" / f"1_foggy_beta_{beta}.png"
    if png.exists():  # the Foggy Synscapes reference output itself
        ref = read_rgb(png)
        assert np.array_equal(got, ref), f"{int((got != ref).sum())} values differ"


@pytest.mark.golden
@pytest.mark.parametrize("mode", ["linear", "reference"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_golden_cityscapes_frame(mode, dtype):
    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb

    frame = "hamburg_000000_046078"
    root = shared_path("cityscapes", frame)
    rgb = read_rgb(root / f"{frame}_leftImg8bit.png")
    cam = read_camera_json(root / f"{frame}_camera.json")
    z = np.load(root / "reference" / f"{frame}_depth_stereoscopic_float64.npz")["depth_map"].astype(dtype)
    L = estimate_airlight_reference(rgb).value
    for beta in (0.005, 0.02, (0.012, 0.01, 0.008)):
        got, _ = fog_u8_fused(rgb, z, np.broadcast_to(beta, (3,)), L, mode=mode, intrinsics=cam,
                              convention=CONV[mode])
        want, _, _ = unfused(rgb, z, beta, L, mode, cam)
        assert np.array_equal(got, want), f"{int((got != want).sum())} values differ"


# ---- the faster uint8 airlight estimator (image/airlight.py) ----------------------------------
def test_airlight_uint8_path_matches_float_path():
    """The row-major candidate selection of the uint8 estimator picks the pixel of the generic
    (float, np.partition + lexsort) path, ties included."""
    from fogsim.image.airlight import dark_channel, estimate_airlight_reference

    rng = np.random.default_rng(11)
    for trial in range(60):
        h, w = (int(v) for v in rng.integers(1, 90, 2))
        kind = trial % 5
        if kind == 0:
            img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        elif kind == 1:  # one value everywhere: every pixel ties
            img = np.full((h, w, 3), rng.integers(0, 256), np.uint8)
        elif kind == 2:  # few levels: large ties at the threshold
            img = (rng.integers(0, 4, (h, w, 3)) * 85).astype(np.uint8)
        elif kind == 3:  # a saturated sky
            img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            img[: h // 2] = 255
        else:
            img = rng.integers(250, 256, (h, w, 3), dtype=np.uint8)
        a = estimate_airlight_reference(img)
        b = estimate_airlight_reference(img / 255.0)
        assert (a.row, a.col) == (b.row, b.col), (trial, h, w)
        np.testing.assert_array_equal(a.value, b.value)
        np.testing.assert_array_equal(dark_channel(img), dark_channel(img[:, ::-1])[:, ::-1])  # a view
