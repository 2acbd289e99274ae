"""Hostile inputs to the image and array readers: decompression bombs (a small file that declares a
huge image), the pixel limit and its overrides, and depth arrays of every dtype, byte order, memory
order and shape. All inputs are generated here."""

from __future__ import annotations

import io
import resource
import struct
import zipfile
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.io.depth import read_array, read_cityscapes_disparity, read_depth, read_kitti_depth_png
from fogsim.io.images import (
    MAX_IMAGE_PIXELS,
    MAX_IMAGE_PIXELS_ENV,
    check_image_pixels,
    has_image_writer,
    image_header_size,
    max_image_pixels,
    read_image_raw,
    read_rgb,
)


@pytest.fixture(autouse=True)
def _no_env_limit(monkeypatch):
    monkeypatch.delenv(MAX_IMAGE_PIXELS_ENV, raising=False)


# -- generated bombs ------------------------------------------------------------------------------

def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bomb_png(path, width: int, height: int, *, bit_depth: int = 8, colour: int = 2, rows: int = 8):
    """A valid-looking PNG declaring width x height; only ``rows`` rows of zeros are stored, so the
    file is a few kB and writing it costs nothing."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour, 0, 0, 0)
    channels = {0: 1, 2: 3, 6: 4}[colour]
    row = b"\0" * (1 + channels * width * bit_depth // 8)
    c = zlib.compressobj(9)
    data = b"".join(c.compress(row) for _ in range(rows)) + c.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", data)
                     + _chunk(b"IEND", b""))
    return path


def npy_header_only(shape, dtype="<f8", fortran=False) -> bytes:
    """The bytes of a .npy header declaring ``shape``, with no data behind it."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": fortran,
                                               "shape": tuple(shape)})
    data = buf.getvalue()
    assert data.startswith(np.lib.format.magic(1, 0))
    return data


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


@pytest.mark.parametrize("w, h", [(20000, 20000), (12000, 9000)])
def test_png_bomb_refused_from_the_header(tmp_path, w, h):
    p = bomb_png(tmp_path / "bomb.png", w, h)
    assert p.stat().st_size < 100_000
    before = _maxrss_mb()
    with pytest.raises(FogsimInputError) as ei:
        read_rgb(p)
    grown = _maxrss_mb() - before
    msg = str(ei.value)
    assert "bomb.png" in msg and "megapixels" in msg and MAX_IMAGE_PIXELS_ENV in msg
    assert "\n" not in msg
    assert grown < 200, f"refusing the bomb allocated {grown:.0f} MB"
    if w * h < 170_000_000:  # Pillow reports the dimensions below its own bomb limit
        assert f"{w}x{h}" in msg


def test_bomb_16bit_depth_and_disparity(tmp_path):
    from fogsim.camera.intrinsics import Intrinsics

    p = bomb_png(tmp_path / "d.png", 15000, 15000, bit_depth=16, colour=0)
    before = _maxrss_mb()
    with pytest.raises(FogsimInputError, match=r"d\.png.*megapixels"):
        read_depth(p, scale_m=1 / 256)
    with pytest.raises(FogsimInputError, match=r"d\.png.*megapixels"):
        read_kitti_depth_png(p)
    k = Intrinsics(fx=2000.0, fy=2000.0, cx=10.0, cy=10.0, baseline_m=0.2)
    with pytest.raises(FogsimInputError, match=r"d\.png.*megapixels"):
        read_cityscapes_disparity(p, k)
    assert _maxrss_mb() - before < 200


def test_bomb_rgba_and_grey(tmp_path):
    for colour in (0, 6):
        p = bomb_png(tmp_path / f"b{colour}.png", 11000, 11000, colour=colour)
        with pytest.raises(FogsimInputError, match="megapixels"):
            read_image_raw(p)


def test_npy_header_bomb_refused_before_reading(tmp_path):
    p = tmp_path / "d.npy"
    p.write_bytes(npy_header_only((20000, 20000)))  # declares 3.2 GB, holds nothing
    before = _maxrss_mb()
    with pytest.raises(FogsimInputError, match=r"d\.npy.*megapixels"):
        read_depth(p)
    assert _maxrss_mb() - before < 200
    # under the limit the missing data is a clear error too, not a numpy traceback
    p.write_bytes(npy_header_only((20, 30)))
    with pytest.raises(FogsimInputError, match=r"d\.npy: cannot read"):
        read_depth(p)


def test_npz_bomb_refused_before_decompressing(tmp_path):
    p = tmp_path / "d.npz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("depth.npy", npy_header_only((30000, 30000)) + b"\0" * 4096)
    with pytest.raises(FogsimInputError, match=r"d\.npz\[depth\].*megapixels"):
        read_depth(p)


def test_exr_over_the_limit(tmp_path):
    pytest.importorskip("OpenEXR")
    from fogsim.io.depth import write_exr_depth

    write_exr_depth(tmp_path / "z.exr", np.full((6, 8), 7.0))
    assert read_depth(tmp_path / "z.exr").depth_m.shape == (6, 8)
    with pytest.raises(FogsimInputError, match=r"z\.exr.*6x8|z\.exr.*8x6"):
        read_depth(tmp_path / "z.exr", max_pixels=47)
    (tmp_path / "bad.exr").write_bytes(b"v/1\x01" + b"\0" * 40)
    with pytest.raises(FogsimInputError, match=r"bad\.exr"):
        read_depth(tmp_path / "bad.exr")


# -- the limit and its overrides -------------------------------------------------------------------

def _small_png(tmp_path, h=20, w=28, ch=3, dtype=np.uint8):
    shape = (h, w, ch) if ch > 1 else (h, w)
    a = np.random.default_rng(0).integers(0, np.iinfo(dtype).max, shape, dtype=dtype)
    p = tmp_path / f"s{h}x{w}x{ch}{np.dtype(dtype).itemsize}.png"
    assert cv2.imwrite(str(p), a)
    return p, a


def test_default_limit_documented_value():
    assert MAX_IMAGE_PIXELS == 100_000_000
    assert max_image_pixels() == MAX_IMAGE_PIXELS


def test_env_var_and_keyword(tmp_path, monkeypatch):
    p, _ = _small_png(tmp_path)  # 560 pixels
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "500")
    with pytest.raises(FogsimInputError, match=r"28x20"):
        read_rgb(p)
    assert read_rgb(p, max_pixels=560).shape == (20, 28, 3)  # the keyword wins
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "560")
    assert read_rgb(p).shape == (20, 28, 3)
    monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, "0")  # no limit
    assert max_image_pixels() is None
    assert read_rgb(p).shape == (20, 28, 3)
    with pytest.raises(FogsimInputError, match="max_pixels"):
        read_rgb(p, max_pixels=-1)
    with pytest.raises(FogsimInputError, match="max_pixels"):
        read_rgb(p, max_pixels=1.5)
    for bad in ("lots", "-3", "1e9"):
        monkeypatch.setenv(MAX_IMAGE_PIXELS_ENV, bad)
        with pytest.raises(FogsimInputError, match=MAX_IMAGE_PIXELS_ENV):
            read_rgb(p)


def test_keyword_on_depth_readers(tmp_path):
    np.save(tmp_path / "d.npy", np.full((20, 28), 10.0))
    with pytest.raises(FogsimInputError, match=r"d\.npy.*28x20"):
        read_depth(tmp_path / "d.npy", max_pixels=100)
    assert read_depth(tmp_path / "d.npy", max_pixels=0).depth_m.shape == (20, 28)
    a = np.full((20, 28), 1000, np.uint16)
    assert cv2.imwrite(str(tmp_path / "k.png"), a)
    with pytest.raises(FogsimInputError, match=r"k\.png.*28x20"):
        read_kitti_depth_png(tmp_path / "k.png", max_pixels=100)


def test_formats_pillow_cannot_identify_are_checked_after_decoding(tmp_path, monkeypatch):
    import fogsim.io.images as images

    p, _ = _small_png(tmp_path)
    monkeypatch.setattr(images, "image_header_size", lambda path: None)
    with pytest.raises(FogsimInputError, match=r"28x20"):
        read_rgb(p, max_pixels=100)
    assert read_rgb(p).shape == (20, 28, 3)


def test_header_size_and_check():
    assert check_image_pixels("x.png", "image", (10, 10), 100) is None
    with pytest.raises(FogsimInputError, match="x.png: image declares 11x10"):
        check_image_pixels("x.png", "image", (11, 10), 100)


def test_header_of_garbage_is_unknown(tmp_path):
    (tmp_path / "g.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\xff" * 50)
    assert image_header_size(tmp_path / "g.png") is None
    with pytest.raises(FogsimInputError, match=r"g\.png: cannot decode"):
        read_rgb(tmp_path / "g.png")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(FogsimInputError, match=r"empty\.png"):
        read_rgb(tmp_path / "empty.png")


# -- channel layouts and bit depths ---------------------------------------------------------------

def test_rgba_grey_and_16bit(tmp_path):
    p4, a4 = _small_png(tmp_path, ch=4)
    np.testing.assert_array_equal(read_rgb(p4), a4[..., 2::-1])  # BGRA -> RGB, alpha dropped
    pg, ag = _small_png(tmp_path, ch=1)
    np.testing.assert_array_equal(read_rgb(pg), np.repeat(ag[..., None], 3, axis=2))
    p16, a16 = _small_png(tmp_path, ch=3, dtype=np.uint16)
    raw = read_image_raw(p16)
    assert raw.dtype == np.uint16 and raw.flags.c_contiguous
    np.testing.assert_array_equal(raw, a16[..., ::-1])
    with pytest.raises(FogsimInputError, match=r"s20x28x32\.png: expected an 8-bit image, got uint16"):
        read_rgb(p16)
    p1, _ = _small_png(tmp_path, h=1, w=1)
    assert read_rgb(p1).shape == (1, 1, 3)


def test_has_image_writer():
    assert has_image_writer("a.png") and has_image_writer("a.JPG") and has_image_writer("noext")
    assert not has_image_writer("a.xyz") and not has_image_writer("a.npy")


# -- depth arrays of every kind -------------------------------------------------------------------

GOOD_DTYPES = ["<f2", ">f2", "<f4", ">f4", "<f8", ">f8", "u1", "<u2", ">u2", "<i4", ">i4", ">i8",
               "<u8", "longdouble"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(dtype=st.sampled_from(GOOD_DTYPES), order=st.sampled_from("CF"),
       h=st.integers(1, 7), w=st.integers(1, 7), trailing=st.booleans(),
       container=st.sampled_from(["npy", "npz"]), seed=st.integers(0, 2**16))
def test_any_real_dtype_becomes_native_c_float64(tmp_path, dtype, order, h, w, trailing, container, seed):
    rng = np.random.default_rng(seed)
    values = rng.integers(2, 120, (h, w)).astype(np.float64)  # exactly representable everywhere
    a = np.asarray(values.astype(dtype), order=order)
    if trailing:
        a = np.asarray(a[..., None], order=order)
    p = tmp_path / f"d.{container}"
    if container == "npy":
        np.save(p, a)
    else:
        np.savez_compressed(p, depth=a)
    integer = np.dtype(dtype).kind in "iu"
    if integer:  # a count of some unit: refused without the scale, exact with it
        with pytest.raises(FogsimInputError, match=r"d\.np[yz].*needs its scale.*--depth-scale"):
            read_depth(p)
    dm = read_depth(p, scale_m=1.0 if integer else None)
    d = dm.depth_m
    assert d.dtype == np.float64 and d.dtype.isnative and d.flags.c_contiguous and d.shape == (h, w)
    np.testing.assert_array_equal(d, values)


@pytest.mark.parametrize("make, expect", [
    (lambda: np.ones((4, 5), bool), "boolean"),
    (lambda: np.ones((4, 5), complex), "complex"),
    (lambda: np.ones((4, 5), "datetime64[s]"), "datetime"),
    (lambda: np.ones((4, 5), "timedelta64[s]"), "timedelta"),
    (lambda: np.zeros((4, 5), [("a", "f8"), ("b", "f8")]), "structured"),
    (lambda: np.full((4, 5), "x"), "string"),
    (lambda: np.ones(5), r"shape \(5,\)"),
    (lambda: np.ones((4, 5, 2)), r"shape \(4, 5, 2\)"),
    (lambda: np.ones((2, 4, 5)), r"shape \(2, 4, 5\)"),
    (lambda: np.ones((1, 4, 5, 1)), r"shape \(1, 4, 5, 1\)"),
    (lambda: np.float64(3.0), r"shape \(\)"),
    (lambda: np.ones((0, 5)), "empty"),
])
@pytest.mark.parametrize("container", ["npy", "npz"])
def test_unusable_arrays_refused_in_one_line(tmp_path, make, expect, container):
    a = make()
    p = tmp_path / f"bad.{container}"
    if container == "npy":
        np.save(p, a)
    else:
        np.savez(p, depth=a)
    with pytest.raises(FogsimInputError, match=expect) as ei:
        read_depth(p)
    assert "bad." in str(ei.value) and "\n" not in str(ei.value)


def test_object_array_refused(tmp_path):
    a = np.empty((3, 3), object)
    a[:] = 1.0
    np.save(tmp_path / "o.npy", a, allow_pickle=True)
    with pytest.raises(FogsimInputError, match=r"o\.npy.*object"):
        read_depth(tmp_path / "o.npy")


@pytest.mark.parametrize("payload", [b"", b"\x93NUMPY", b"\x93NUMPY\x01\x00\xff\xff" + b"{" * 80,
                                     b"not numpy at all", b"\x93NUMPY\x09\x00\x10\x00{}"])
def test_corrupt_npy(tmp_path, payload):
    (tmp_path / "c.npy").write_bytes(payload)
    with pytest.raises(FogsimInputError, match=r"c\.npy"):
        read_depth(tmp_path / "c.npy")


def test_corrupt_and_odd_npz(tmp_path):
    (tmp_path / "z.npz").write_bytes(b"PK\x03\x04 garbage")
    with pytest.raises(FogsimInputError, match=r"z\.npz"):
        read_depth(tmp_path / "z.npz")
    with zipfile.ZipFile(tmp_path / "e.npz", "w"):
        pass
    with pytest.raises(FogsimInputError, match=r"e\.npz.*no array"):
        read_depth(tmp_path / "e.npz")
    np.savez(tmp_path / "two.npz", a=np.ones((2, 2)) * 5, b=np.ones((2, 2)) * 6)
    with pytest.raises(FogsimInputError, match="several arrays"):
        read_depth(tmp_path / "two.npz")
    assert read_depth(tmp_path / "two.npz", key="b").depth_m[0, 0] == 6
    with pytest.raises(FogsimInputError, match="no array 'c'"):
        read_depth(tmp_path / "two.npz", key="c")
    with zipfile.ZipFile(tmp_path / "t.npz", "w") as zf:  # member truncated after its header
        buf = io.BytesIO()
        np.save(buf, np.ones((4, 4)) * 3)
        zf.writestr("depth.npy", buf.getvalue()[:-20])
    with pytest.raises(FogsimInputError, match=r"t\.npz\[depth\]: cannot read"):
        read_depth(tmp_path / "t.npz")


def test_read_array_channels_option(tmp_path):
    np.save(tmp_path / "t.npy", np.full((3, 4, 3), 0.5, ">f4", order="F"))
    a, name = read_array(tmp_path / "t.npy", "transmittance", channels=(1, 3))
    assert a.shape == (3, 4, 3) and a.dtype.isnative and a.flags.c_contiguous and name == ""
    with pytest.raises(FogsimInputError, match=r"\(H, W\) or \(H, W, 1\)"):
        read_array(tmp_path / "t.npy", "depth")


def test_negative_inf_depth_refused_inf_is_sky(tmp_path):
    d = np.full((3, 4), 20.0, ">f4")
    d[0, 0] = np.inf
    np.save(tmp_path / "sky.npy", d)
    assert np.isinf(read_depth(tmp_path / "sky.npy").depth_m[0, 0])
    d[0, 0] = -np.inf
    np.save(tmp_path / "neg.npy", d)
    with pytest.raises(FogsimInputError, match=r"neg\.npy.*negative"):
        read_depth(tmp_path / "neg.npy")


# -- mutated files: a clean one-line error or a valid result, never another exception -----------

def _valid_files() -> dict[str, bytes]:
    rng = np.random.default_rng(5)
    files = {}
    buf = io.BytesIO()
    np.save(buf, rng.uniform(1, 100, (5, 6)).astype(">f4"))
    files["d.npy"] = buf.getvalue()
    buf = io.BytesIO()
    np.savez_compressed(buf, depth=rng.uniform(1, 100, (5, 6)))
    files["d.npz"] = buf.getvalue()
    ok, png = cv2.imencode(".png", rng.integers(0, 65535, (5, 6), dtype=np.uint16))
    files["d.png"] = png.tobytes()
    ok, png = cv2.imencode(".png", rng.integers(0, 255, (5, 6, 3), dtype=np.uint8))
    files["c.png"] = png.tobytes()
    return files


VALID = _valid_files()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(VALID)), data=st.data())
def test_mutated_files_parse_or_refuse_cleanly(tmp_path, name, data):
    import warnings

    raw = bytearray(VALID[name])
    n = data.draw(st.integers(1, 6))
    for _ in range(n):
        op = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
        i = data.draw(st.integers(0, max(0, len(raw) - 1)))
        if op == "flip" and raw:
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "truncate":
            del raw[i:]
        else:
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    p = tmp_path / name
    p.write_bytes(bytes(raw))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning would be a second stderr line in the CLI
        try:
            if name == "c.png":
                out = read_rgb(p, max_pixels=10_000)
                assert out.dtype == np.uint8 and out.ndim == 3
            else:
                dm = read_depth(p, scale_m=1 / 256 if name.endswith(".png") else None,
                                max_pixels=10_000)
                assert dm.depth_m.dtype == np.float64 and dm.depth_m.flags.c_contiguous
        except FogsimInputError as exc:
            msg = str(exc)
            assert "\n" not in msg and name in msg, msg


# -- truncated and corrupt PNGs: a precise message, and libpng never reaches stderr ---------------

def _png_bytes():
    ok, buf = cv2.imencode(".png", np.random.default_rng(6).integers(0, 255, (30, 40, 3), np.uint8))
    return buf.tobytes()


@pytest.mark.parametrize("mutate, expect", [
    (lambda b: b[:200], "truncated PNG"),
    (lambda b: b[:-12], "truncated PNG"),  # IEND missing
    (lambda b: b[:8], "truncated PNG"),
    (lambda b: b[:50] + bytes([b[50] ^ 0xFF]) + b[51:], "CRC error in chunk IDAT"),
    (lambda b: b[:8] + b[33:], "first chunk is IDAT"),
])
def test_truncated_or_corrupt_png(tmp_path, mutate, expect):
    p = tmp_path / "x.png"
    p.write_bytes(mutate(_png_bytes()))
    with pytest.raises(FogsimInputError, match=r"x\.png: cannot decode image: .*" + expect):
        read_rgb(p)


def test_png_with_trailing_bytes_still_reads(tmp_path):
    p = tmp_path / "x.png"
    p.write_bytes(_png_bytes() + b"trailing junk")
    assert read_rgb(p).shape == (30, 40, 3)


@pytest.mark.parametrize("kind", ["fifo", "dir"])
def test_special_inputs_refused(tmp_path, kind):
    import os

    p = tmp_path / "in.png"
    if kind == "fifo":
        os.mkfifo(p)
        expect = "FIFO"
    else:
        p.mkdir()
        expect = "directory"
    with pytest.raises(FogsimInputError, match=r"in\.png: image: expected a .*" + expect):
        read_rgb(p)
    with pytest.raises(FogsimInputError, match="character device"):
        read_depth("/dev/null")
    with pytest.raises(FogsimInputError, match="empty file name"):
        read_rgb("")


def test_corrupt_png_subprocess_prints_one_line(tmp_path):
    import subprocess
    import sys

    (tmp_path / "t.png").write_bytes(_png_bytes()[:300])
    (tmp_path / "c.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    np.save(tmp_path / "d.npy", np.full((30, 40), 10.0))
    for name in ("t.png", "c.png"):
        r = subprocess.run([sys.executable, "-m", "fogsim.cli.main", "image", str(tmp_path / name),
                            "--depth", str(tmp_path / "d.npy"), "--depth-kind", "distance",
                            "--mor", "100", "-o", str(tmp_path / "o.png")],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2
        assert r.stderr.count("\n") == 1 and name in r.stderr, r.stderr
    assert not (tmp_path / "o.png").exists()
