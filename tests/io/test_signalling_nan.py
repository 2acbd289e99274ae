"""Signalling NaNs in input files: read as (quiet) NaN, never a numpy "invalid value" warning.

A signalling NaN (IEEE 754, top mantissa bit clear) reads as NaN, but casting it or doing any
arithmetic with it raises the floating-point "invalid" flag, which numpy reports as
``RuntimeWarning: invalid value encountered in ...``: a second stderr line in the CLI, far from the
file that caused it. The readers make such NaNs quiet (fogsim.io.npy.quiet_nans). Found by the
fuzz test of tests/io/test_images_hostile.py (a mutated float32 .npy).
"""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.depth import read_depth
from fogsim.io.npy import quiet_nans
from fogsim.io.pointcloud import read_points, write_points

SNAN32 = 0x7F800001
SNAN64 = 0x7FF0000000000001
QNAN32_LE, SNAN32_LE = struct.pack("<I", 0x7FC00000), struct.pack("<I", SNAN32)
QNAN64_LE, SNAN64_LE = struct.pack("<Q", 0x7FF8000000000000), struct.pack("<Q", SNAN64)


def _is_signalling(a: np.ndarray) -> np.ndarray:
    """True where ``a`` holds a NaN whose quiet bit is clear."""
    if a.dtype.itemsize == 4:
        bits = a.view(np.uint32)
        return np.isnan(a) & (bits & 0x00400000 == 0)
    bits = a.view(np.uint64)
    return np.isnan(a) & (bits & 0x0008000000000000 == 0)


def _depth32() -> np.ndarray:
    d = np.full((20, 30), 10.0, np.float32)
    d.view(np.uint32)[3, 4] = SNAN32
    return d


def _patch(path, quiet: bytes, signalling: bytes) -> None:
    """Turn every quiet-NaN byte pattern of a written file into a signalling one."""
    data = path.read_bytes()
    assert quiet in data, "the file should hold a NaN to patch"
    path.write_bytes(data.replace(quiet, signalling))


def test_the_test_arrays_really_are_signalling():
    # Without this, the tests below could pass on quiet NaNs (numpy never warns on those).
    d = _depth32()
    assert _is_signalling(d)[3, 4]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(RuntimeWarning, match="invalid value"):
            d.astype(np.float64)


def test_quiet_nans_keeps_values_and_copies_only_read_only_arrays():
    d = _depth32()
    out = quiet_nans(d)
    assert out is d and np.isnan(out[3, 4]) and not _is_signalling(out).any()
    assert np.array_equal(out[~np.isnan(out)], np.full(599, 10.0, np.float32))
    ro = _depth32()
    ro.flags.writeable = False
    out = quiet_nans(ro)
    assert out is not ro and _is_signalling(ro)[3, 4] and not _is_signalling(out).any()
    clean = np.ones(4)
    assert quiet_nans(clean) is clean
    ints = np.arange(4)
    assert quiet_nans(ints) is ints


@pytest.mark.parametrize("dtype", ["<f4", ">f4", "<f8", ">f8"])
@pytest.mark.parametrize("container", ["npy", "npz"])
def test_depth_arrays(tmp_path, dtype, container):
    d = np.full((20, 30), 10.0, dtype=dtype)
    native = d.astype(d.dtype.newbyteorder("="))
    native.view(np.uint32 if native.itemsize == 4 else np.uint64)[3, 4] = \
        SNAN32 if native.itemsize == 4 else SNAN64
    d = native.astype(dtype)
    assert _is_signalling(d.astype(d.dtype.newbyteorder("=")))[3, 4]
    p = tmp_path / f"d.{container}"
    if container == "npy":
        np.save(p, d)
    else:
        np.savez(p, depth=d)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dm = read_depth(p)
        assert np.isnan(dm.depth_m[3, 4]) and np.isnan(dm.depth_m).sum() == 1
        _ = dm.depth_m * 2.0 + 1.0  # arithmetic on the result raises no flag either
    assert not _is_signalling(dm.depth_m).any()


def test_depth_exr(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    d = _depth32()
    p = tmp_path / "d.exr"
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"Z": d}) as f:
        f.write(str(p))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dm = read_depth(p)
        _ = dm.depth_m * 2.0
    assert np.isnan(dm.depth_m[3, 4]) and not _is_signalling(dm.depth_m).any()


def _cloud() -> np.ndarray:
    pts = np.random.default_rng(0).uniform(1, 30, (50, 4)).astype(np.float32)
    pts[:, 3] = 0.5
    return pts


@pytest.mark.parametrize("fmt", ["kitti.bin", "nuscenes.bin", "npy", "pcd", "ply"])
def test_point_clouds(tmp_path, fmt):
    pts = _cloud()
    if fmt.endswith(".bin"):
        if fmt.startswith("nuscenes"):
            pts = np.concatenate([pts, np.zeros((50, 1), np.float32)], axis=1)
            pts[:, 3] = 100
        pts.view(np.uint32)[5, 0] = SNAN32
        pts.view(np.uint32)[6, 3] = SNAN32
        p = tmp_path / ("s.pcd.bin" if fmt.startswith("nuscenes") else "s.bin")
        pts.tofile(p)
        kw = {"format": fmt.split(".")[0]}
    elif fmt == "npy":
        pts.view(np.uint32)[5, 0] = SNAN32
        p = tmp_path / "s.npy"
        np.save(p, pts)
        kw = {}
    else:
        pts[5, 0] = np.nan  # written quiet, then patched to signalling in the file's bytes
        p = write_points(tmp_path / f"s.{fmt}", pts, columns=("x", "y", "z", "intensity"),
                         dtypes=(np.dtype(np.float32),) * 4)
        _patch(p, QNAN32_LE, SNAN32_LE)
        kw = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pc = read_points(p, **kw)
        _ = pc.points * 2.0 + 1.0
        _ = pc.points.astype(np.float64)
    assert np.isnan(pc.points[5, 0]) and not _is_signalling(pc.points).any()


def test_cli_image_and_lidar_with_signalling_nans(tmp_path, capsys):
    import cv2

    cv2.imwrite(str(tmp_path / "c.png"), np.full((20, 30, 3), 120, np.uint8))
    np.save(tmp_path / "d.npy", _depth32().astype(">f4"))
    pts = _cloud()
    pts.view(np.uint32)[5, 0] = SNAN32
    pts.tofile(tmp_path / "s.bin")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc = main(["image", str(tmp_path / "c.png"), "--depth", str(tmp_path / "d.npy"),
                   "--depth-kind", "distance", "--mor", "50", "-o", str(tmp_path / "o.png")])
        assert rc == 0
        assert capsys.readouterr().err == ""
        # fogsim lidar refuses NaN points: one line naming the file and the column, no warning
        rc = main(["lidar", str(tmp_path / "s.bin"), "--mor", "50", "--seed", "0",
                   "-o", str(tmp_path / "o.bin")])
        assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "s.bin" in err and "NaN/inf values in column 0 (x)" in err, err
    assert (tmp_path / "o.png").is_file() and not (tmp_path / "o.bin").exists()
