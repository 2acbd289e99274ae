"""Hostile point-cloud files: every broken file is one FogsimInputError naming it, never a traceback.

All inputs are generated here (fogsim's own writer, then truncated / mutated / hand-written
headers); nothing is copied from ../shared.
"""

from __future__ import annotations

import tracemalloc
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.io.pointcloud import read_points, write_points
from fogsim.lidar import fog_points
from fogsim.physics import Fog

COLS = ("x", "y", "z", "intensity", "ring")


def _cloud(n: int = 12, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-40, 40, (n, 3))
    return np.hstack([xyz, rng.uniform(0, 1, (n, 1)), rng.integers(0, 64, (n, 1))]).astype(
        np.float32)


def _valid_bytes(tmp_path, kind: str) -> tuple[bytes, str]:
    """A valid file of ``kind`` written by fogsim's writer (PLY big-endian: converted from LE)."""
    pc = _cloud()
    if kind == "npy":
        return write_points(tmp_path / "valid.npy", pc).read_bytes(), ".npy"
    if kind in ("pcd-ascii", "pcd-binary"):
        p = write_points(tmp_path / "valid.pcd", pc, columns=COLS, binary=kind == "pcd-binary")
        return p.read_bytes(), ".pcd"
    p = write_points(tmp_path / "valid.ply", pc, columns=COLS, binary=kind != "ply-ascii")
    blob = p.read_bytes()
    if kind == "ply-be":
        end = blob.index(b"end_header\n") + len(b"end_header\n")
        head = blob[:end].replace(b"binary_little_endian", b"binary_big_endian")
        body = np.frombuffer(blob[end:], "<f4").astype(">f4").tobytes()
        blob = head + body
    return blob, ".ply"


def _expect_input_error(path, match: str | None = None) -> str:
    with pytest.raises(FogsimInputError) as ei:
        read_points(path)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg, msg
    if match:
        assert match.lower() in msg.lower(), msg
    return msg


@pytest.mark.parametrize("kind", ["pcd-ascii", "pcd-binary", "ply-ascii", "ply-le", "ply-be"])
def test_valid_files_round_trip(tmp_path, kind):
    blob, suffix = _valid_bytes(tmp_path, kind)
    p = tmp_path / f"v{suffix}"
    p.write_bytes(blob)
    back = read_points(p)
    np.testing.assert_array_equal(back.points.astype(np.float32), _cloud())
    assert back.points.flags.c_contiguous and back.points.dtype.isnative


# -- truncation ------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["pcd-ascii", "pcd-binary", "ply-ascii", "ply-le", "ply-be"])
def test_truncated_files(tmp_path, kind):
    blob, suffix = _valid_bytes(tmp_path, kind)
    p = tmp_path / f"cut{suffix}"
    p.write_bytes(blob[: len(blob) - 7])
    _expect_input_error(p)


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".npy"])
def test_empty_and_random_garbage(tmp_path, suffix):
    p = tmp_path / f"empty{suffix}"
    p.write_bytes(b"")
    _expect_input_error(p)
    g = tmp_path / f"garbage{suffix}"
    g.write_bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    _expect_input_error(g)


def test_an_empty_kitti_bin(tmp_path):
    # raw float32 has no header: a 0-byte .bin is a cloud of 0 points, what the writers make of
    # an empty cloud (fogsim lidar --beta 1000 loses every point), as a 0-point PCD/PLY/.npy
    p = tmp_path / "000000.bin"
    p.write_bytes(b"")
    pc = read_points(p)
    assert pc.points.shape == (0, 4) and pc.points.dtype == np.float32


# -- PCD headers -----------------------------------------------------------------------------

PCD_HEAD = ("VERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {type}\nCOUNT {count}\n"
            "WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\n"
            "DATA {data}\n")
PCD_OK = dict(fields="x y z intensity", size="4 4 4 4", type="F F F F", count="1 1 1 1",
              width="2", height="1", points="2", data="ascii")
PCD_BODY = "1 2 3 0.5\n4 5 6 0.25\n"


def _pcd(tmp_path, name="h.pcd", body: bytes | str = PCD_BODY, **kw) -> object:
    p = tmp_path / name
    head = PCD_HEAD.format(**{**PCD_OK, **kw})
    p.write_bytes(head.encode() + (body.encode() if isinstance(body, str) else body))
    return p


def test_pcd_hand_written_header_is_fine(tmp_path):
    pc = read_points(_pcd(tmp_path))
    np.testing.assert_array_equal(pc.points, [[1, 2, 3, 0.5], [4, 5, 6, 0.25]])


@pytest.mark.parametrize("kw,match", [
    ({"points": "-5"}, "POINTS"), ({"points": "abc"}, "POINTS"), ({"points": "1e3"}, "POINTS"),
    ({"points": str(10 ** 12), "width": str(10 ** 12)}, "truncated"),
    ({"width": "-1"}, "WIDTH"), ({"height": "-1"}, "HEIGHT"), ({"height": "x"}, "HEIGHT"),
    ({"width": "3"}, "WIDTH"), ({"count": "1 1 1 0"}, "COUNT"), ({"count": "1 1 1 -2"}, "COUNT"),
    ({"count": f"1 1 1 {10 ** 9}"}, "COUNT"), ({"size": "4 4 4 -4"}, "SIZE"),
    ({"size": "4 4 4 3"}, "SIZE 3"), ({"type": "F F F Q"}, "TYPE Q"),
    ({"size": "4 4 4"}, "SIZE"), ({"fields": "x y z intensity x", "size": "4 4 4 4 4",
                                   "type": "F F F F F", "count": "1 1 1 1 1"}, "twice"),
    ({"fields": "x y z"}, "FIELDS"), ({"data": "binary_compressed"}, "binary_compressed"),
    ({"data": "ascii extra"}, "DATA"), ({"points": "2 3"}, "POINTS"),
])
def test_pcd_bad_headers(tmp_path, kw, match):
    _expect_input_error(_pcd(tmp_path, **kw), match)


def test_pcd_fields_differing_only_in_case_and_missing_xyz(tmp_path):
    kw = dict(fields="x y z intensity X", size="4 4 4 4 4", type="F F F F F", count="1 1 1 1 1")
    _expect_input_error(_pcd(tmp_path, body="1 2 3 0.5 1\n4 5 6 0.25 1\n", **kw), "twice")
    _expect_input_error(_pcd(tmp_path, "n.pcd", fields="a b c intensity"), "no 'x' field")


def test_pcd_repeated_header_line_and_no_data(tmp_path):
    p = tmp_path / "rep.pcd"
    p.write_bytes(PCD_HEAD.format(**PCD_OK).replace("VIEWPOINT", "FIELDS a b c d\nVIEWPOINT")
                  .encode() + PCD_BODY.encode())
    _expect_input_error(p, "repeats FIELDS")
    q = tmp_path / "nodata.pcd"
    q.write_text("VERSION 0.7\nFIELDS x y z intensity\nhello world\n")
    _expect_input_error(q, "no DATA")


@pytest.mark.parametrize("body,match", [
    ("1 2 3 0.5\n4 5 six 0.25\n", "'six' is not a number"),
    ("1 2 3 0.5\n4 5 6\n", "point 1 has 3 values, expected 4"),
    ("1 2 3 0.5\n4 5 6 0.25 7\n", "point 1 has 5 values, expected 4"),
    ("1 2 3 0.5\n4 5 6 0.2\xe9\n".encode("latin-1"), "not ASCII"),
    ("1 2 3 0.5\n4 5 6 \u00bd\n".encode("utf-8"), "not ASCII"),
    ("", "truncated"),
])
def test_pcd_garbage_ascii_bodies(tmp_path, body, match):
    _expect_input_error(_pcd(tmp_path, body=body), match)


def test_pcd_non_ascii_header_and_comment(tmp_path):
    p = tmp_path / "u.pcd"
    p.write_bytes(PCD_HEAD.format(**PCD_OK).replace("x y z", "x y z h\u00f6he").encode("utf-8")
                  .replace(b"SIZE 4 4 4 4", b"SIZE 4 4 4 4 4") + PCD_BODY.encode())
    _expect_input_error(p, "not ASCII")
    q = tmp_path / "bad.pcd"
    q.write_bytes(b"\xff\xfe\x00F\x00I\x00E\x00L\x00D\x00S\n" + PCD_BODY.encode())
    _expect_input_error(q, "not ASCII")
    c = tmp_path / "comment.pcd"  # comments may hold any bytes
    c.write_bytes("# \u00e9crit \xff\n".encode("utf-8", "surrogateescape") +
                  PCD_HEAD.format(**PCD_OK).encode() + PCD_BODY.encode())
    assert read_points(c).points.shape == (2, 4)


def _refused_without_allocating(p, match: str) -> None:
    """A header that declares a huge cloud is refused before any large allocation."""
    tracemalloc.start()
    try:
        _expect_input_error(p, match)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000


def test_pcd_binary_huge_declared_count_allocates_nothing(tmp_path):
    n = 4_000_000_000
    p = _pcd(tmp_path, points=str(n), width=str(n), data="binary",
             body=np.zeros(8, "<f4").tobytes())
    _refused_without_allocating(p, "truncated")


def test_pcd_padding_fields_are_dropped(tmp_path):
    p = _pcd(tmp_path, fields="x y z _ intensity", size="4 4 4 4 4", type="F F F U F",
             count="1 1 1 1 1", data="binary",
             body=np.array([[1, 2, 3, 0, 0.5], [4, 5, 6, 0, 0.25]], "<f4").tobytes())
    pc = read_points(p)
    assert pc.columns == ("x", "y", "z", "intensity")
    np.testing.assert_array_equal(pc.points, [[1, 2, 3, 0.5], [4, 5, 6, 0.25]])


# -- PLY headers -----------------------------------------------------------------------------

def _ply(tmp_path, header: str, body: bytes = b"", name="h.ply"):
    p = tmp_path / name
    p.write_bytes(header.encode("utf-8") + body)
    return p


PLY_HEAD = ("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
            "property float z\nproperty float intensity\nend_header\n")


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("n,match", [("-5", "vertex count '-5'"), ("abc", "vertex count"),
                                     ("2.5", "vertex count"), (str(10 ** 12), "truncated")])
def test_ply_bad_vertex_counts(tmp_path, fmt, n, match):
    _expect_input_error(_ply(tmp_path, PLY_HEAD.format(fmt=fmt, n=n), b"1 2 3 4\n"), match)


@pytest.mark.parametrize("header,match", [
    (PLY_HEAD.format(fmt="binary_middle_endian", n=1), "format"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("format ascii 1.0\n", ""), "no format"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("end_header\n", ""), "end_header"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("float y", "float x"), "twice"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("float y", "quad y"), "unknown PLY type"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("float y", "float"), "property TYPE NAME"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("float y", "list uchar int y"), "list"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("element vertex 1", "element vertex"),
     "element NAME COUNT"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("property float z", "propertee float z"),
     "unknown PLY keyword"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("element vertex 1", "element face 1\n"
                                                "element vertex 1"), "before 'vertex'"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("element vertex 1\n", ""), "before any element"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("x\n", "h\u00f6he\n"), "not ASCII"),
    (PLY_HEAD.format(fmt="ascii", n=1).replace("end_header", "end_header now"), "end_header"),
])
def test_ply_bad_headers(tmp_path, header, match):
    _expect_input_error(_ply(tmp_path, header, b"1 2 3 0.5\n"), match)


@pytest.mark.parametrize("body,match", [
    (b"1 2 3 0.5\n4 5 6\n", "vertex 1 has 3 values"), (b"1 2 3 0.5\n4 5 6 0.5 9\n", "5 values"),
    (b"1 2 3 0.5\n4 5 x 0.5\n", "'x' is not a number"), (b"1 2 3 0.5\n", "truncated"),
    (b"1 2 3 0.5\n4 5 6 0.\xff\n", "not ASCII"), (b"1 2 3 0.5\n4 5 6 0.\xc3\xa9\n", "not ASCII"),
])
def test_ply_garbage_ascii_bodies(tmp_path, body, match):
    _expect_input_error(_ply(tmp_path, PLY_HEAD.format(fmt="ascii", n=2), body), match)


def test_ply_end_header_at_end_of_file(tmp_path):
    empty = _ply(tmp_path, PLY_HEAD.format(fmt="binary_little_endian", n=0).rstrip("\n"))
    assert read_points(empty).points.shape == (0, 4)
    _expect_input_error(_ply(tmp_path, PLY_HEAD.format(fmt="binary_little_endian", n=1)
                             .rstrip("\n"), name="one.ply"), "truncated")


def test_ply_huge_declared_count_allocates_nothing(tmp_path):
    p = _ply(tmp_path, PLY_HEAD.format(fmt="binary_little_endian", n=3_000_000_000),
             np.zeros(8, "<f4").tobytes())
    _refused_without_allocating(p, "truncated")


def test_ply_big_endian_with_other_elements_after_vertex(tmp_path):
    head = PLY_HEAD.format(fmt="binary_big_endian", n=2).replace(
        "end_header", "element face 1\nproperty list uchar int vertex_indices\nend_header")
    pts = np.array([[1, 2, 3, 0.5], [4, 5, 6, 0.25]], ">f4")
    p = _ply(tmp_path, head, pts.tobytes() + b"\x03\x00\x00\x00\x00\x00\x00\x00\x01\x00\x00\x00\x02")
    np.testing.assert_array_equal(read_points(p).points, pts.astype(np.float64))


# -- data beyond the header's records ---------------------------------------------------------

PCD_BIN_HEAD = ("VERSION .7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
                "WIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA binary\n")


@pytest.mark.parametrize("kind", ["pcd", "ply"])
def test_surplus_binary_data_is_refused_not_read_as_shifted_garbage(tmp_path, kind):
    """Records of 5 floats under a 4-float header read as shifted garbage, and records past the
    declared count were dropped, both without a word."""
    def file(name: str, n: int, data: bytes):
        head = PCD_BIN_HEAD.format(n=n) if kind == "pcd" else PLY_HEAD.format(fmt="binary_little_endian", n=n)
        p = tmp_path / f"{name}.{kind}"
        p.write_bytes(head.encode() + data)
        return p

    four = np.arange(16, dtype="<f4").reshape(4, 4)
    _expect_input_error(file("wide", 4, np.arange(20, dtype="<f4").tobytes()),  # 4 x 5 floats
                        "16 bytes more than the header declares")
    _expect_input_error(file("short_count", 2, four.tobytes()), "32 bytes more")
    ok = file("newline", 2, four[:2].tobytes() + b"\n")  # a line end after the data is not data
    np.testing.assert_array_equal(read_points(ok).points, four[:2].astype(np.float64))


def test_ply_ascii_lines_after_the_last_vertex_are_refused(tmp_path):
    body = b"1 2 3 0.5\n4 5 6 0.25\n7 8 9 0.1\n\n"
    _expect_input_error(_ply(tmp_path, PLY_HEAD.format(fmt="ascii", n=2), body),
                        "1 lines after element vertex 2")
    ok = _ply(tmp_path, PLY_HEAD.format(fmt="ascii", n=3), body, name="ok.ply")
    assert read_points(ok).points.shape == (3, 4)


# -- .npy ------------------------------------------------------------------------------------

@pytest.mark.parametrize("dtype,want", [("<f2", np.float32), (">f2", np.float32),
                                        (">f4", np.float32), ("<f4", np.float32),
                                        (">f8", np.float64), ("<i2", np.float64),
                                        (">i4", np.float64), ("|u1", np.float64),
                                        ("<u2", np.float64), ("<i8", np.float64)])
@pytest.mark.parametrize("order", ["C", "F"])
def test_npy_dtypes_become_native_contiguous_floats(tmp_path, dtype, want, order):
    pc = np.round(_cloud()[:, :4] * [1, 1, 1, 200]).astype(np.float64)
    pc[:, :3] = np.abs(pc[:, :3])  # unsigned types need non-negative values
    arr = np.asarray(pc.astype(dtype), order=order)
    np.save(tmp_path / "c.npy", arr)
    back = read_points(tmp_path / "c.npy")
    assert back.points.dtype == want and back.points.dtype.isnative
    assert back.points.flags.c_contiguous
    np.testing.assert_array_equal(back.points, arr.astype(want))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fog_points(back.points, Fog.from_mor(50.0), intensity_scale="uint8")  # no numba typing error
    assert res.labels.shape == (arr.shape[0],)


@pytest.mark.parametrize("arr,match", [
    (np.ones((5, 4), np.complex64), "complex64"), (np.ones((5, 4), bool), "bool"),
    (np.array([["a"] * 4] * 5), "<U1"), (np.zeros(5, [("x", "f4"), ("y", "f4")]), "dtype"),
    (np.ones((5, 3), np.float32), "shape"), (np.ones(8, np.float32), "shape"),
    (np.ones((2, 5, 4), np.float32), "shape"), (np.ones((5, 4), "datetime64[s]"), "datetime64"),
])
def test_npy_unsupported_arrays(tmp_path, arr, match):
    np.save(tmp_path / "bad.npy", arr)
    _expect_input_error(tmp_path / "bad.npy", match)


def test_npy_object_pickle_npz_and_truncation(tmp_path):
    obj = np.empty((3, 4), object)
    obj[:] = 1.0
    np.save(tmp_path / "obj.npy", obj, allow_pickle=True)
    _expect_input_error(tmp_path / "obj.npy", "object")
    np.savez(tmp_path / "z.npz", a=np.ones((3, 4)))
    (tmp_path / "z.npy").write_bytes((tmp_path / "z.npz").read_bytes())
    _expect_input_error(tmp_path / "z.npy", "not a readable .npy")
    np.save(tmp_path / "t.npy", np.ones((100, 4), np.float32))
    blob = (tmp_path / "t.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(blob[:-10])
    _expect_input_error(tmp_path / "t.npy", "truncated")
    (tmp_path / "h.npy").write_bytes(blob[:40])  # header cut
    _expect_input_error(tmp_path / "h.npy", "not a readable .npy")


def test_npy_negative_shape(tmp_path):
    np.save(tmp_path / "s.npy", np.ones((1, 4), np.float32))
    blob = (tmp_path / "s.npy").read_bytes()
    (tmp_path / "s.npy").write_bytes(blob.replace(b"(1, 4), }", b"(-1, 4),}"))
    _expect_input_error(tmp_path / "s.npy", "shape (-1, 4)")


def test_npy_huge_declared_shape_allocates_nothing(tmp_path):
    np.save(tmp_path / "s.npy", np.ones((1, 4), np.float32))
    blob = (tmp_path / "s.npy").read_bytes()
    hacked = blob.replace(b"(1, 4)", b"(3000000000, 4)".ljust(len(b"(3000000000, 4)")))
    hlen = int.from_bytes(hacked[8:10], "little") + len(hacked) - len(blob)
    hacked = hacked[:8] + hlen.to_bytes(2, "little") + hacked[10:]
    (tmp_path / "s.npy").write_bytes(hacked)
    tracemalloc.start()
    try:
        _expect_input_error(tmp_path / "s.npy", "truncated")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000


# -- fuzz ------------------------------------------------------------------------------------

KINDS = ["pcd-ascii", "pcd-binary", "ply-ascii", "ply-le", "ply-be", "npy"]
_VALID: dict[str, tuple[bytes, str]] = {}


def _valid_cached(tmp_path_factory, kind):
    if kind not in _VALID:
        _VALID[kind] = _valid_bytes(tmp_path_factory.mktemp("valid"), kind)
    return _VALID[kind]


def _header_len(blob: bytes) -> int:
    if blob.startswith(b"\x93NUMPY"):
        return blob.index(b"\n") + 1
    for mark in (b"DATA ascii\n", b"DATA binary\n", b"end_header\n"):
        k = blob.find(mark)
        if k >= 0:
            return k + len(mark)
    return len(blob)


@st.composite
def _mutations(draw, size: int, head: int):
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "flip_head", "insert", "delete", "number", "truncate"]))
        hi = head - 1 if kind in ("flip_head", "number") else size - 1
        ops.append((kind, draw(st.integers(0, max(hi, 0))), draw(st.integers(0, 255)),
                    draw(st.integers(1, 12)),
                    draw(st.sampled_from([b"-5", b"0", b"-1", b"999999999999", b"1e9", b"x",
                                          b"4294967297", b"\xff", b"\xc3\xa9", b"", b" ",
                                          b"\n", b"nan"]))))
    return ops


def _apply(blob: bytes, ops) -> bytes:
    b = bytearray(blob)
    for kind, pos, byte, length, token in ops:
        pos = min(pos, max(len(b) - 1, 0))
        if not b:
            break
        if kind in ("flip", "flip_head"):
            b[pos] = byte
        elif kind == "insert":
            b[pos:pos] = bytes([byte]) * length
        elif kind == "delete":
            del b[pos:pos + length]
        elif kind == "number":  # replace the digits around pos by a hostile token
            lo = hi = pos
            while lo > 0 and chr(b[lo - 1]).isalnum():
                lo -= 1
            while hi < len(b) and chr(b[hi]).isalnum():
                hi += 1
            b[lo:hi] = token
        else:
            del b[pos:]
    return bytes(b)


@pytest.mark.parametrize("kind", KINDS)
def test_fuzz_mutated_files_parse_or_raise_input_error(tmp_path_factory, kind):
    blob, suffix = _valid_cached(tmp_path_factory, kind)
    folder = tmp_path_factory.mktemp(f"fuzz-{kind}")
    path = folder / f"m{suffix}"

    @settings(max_examples=150, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_mutations(len(blob), _header_len(blob)))
    def check(ops):
        path.write_bytes(_apply(blob, ops))
        try:
            pc = read_points(path)
        except FogsimInputError as exc:
            assert "\n" not in str(exc) and str(path) in str(exc)
            return
        assert pc.points.ndim == 2 and pc.points.shape[1] >= 4
        assert pc.points.dtype.isnative and pc.points.flags.c_contiguous
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:  # whatever was parsed, fogging it is a result or a clear input error
                fog_points(pc.points, Fog.from_mor(50.0))
            except FogsimInputError as exc:
                assert "\n" not in str(exc)

    check()


def test_64bit_integer_columns_warn_and_write_back(tmp_path):
    """A uint64 nanosecond timestamp beyond 2^53 is rounded by the float64 points: said once;
    2^64 - 1 (read as the float 2^64) was refused on writing as "outside uint64"."""
    from fogsim.io.pointcloud import PrecisionWarning

    n = 3
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"),
                             ("timestamp", "<u8")])
    rec["x"] = [1, 2, 3]
    rec["timestamp"] = [1616343528200123457, 2 ** 53 - 1, 2 ** 64 - 1]
    head = PCD_BIN_HEAD.format(n=n).replace("FIELDS x y z intensity", "FIELDS x y z intensity timestamp")
    head = head.replace("SIZE 4 4 4 4", "SIZE 4 4 4 4 8").replace("TYPE F F F F", "TYPE F F F F U")
    head = head.replace("COUNT 1 1 1 1", "COUNT 1 1 1 1 1")
    p = tmp_path / "u64.pcd"
    p.write_bytes(head.encode() + rec.tobytes())
    with pytest.warns(PrecisionWarning, match=r"u64\.pcd.*timestamp.*2\^53") as rec_w:
        pc = read_points(p)
    assert len([w for w in rec_w if issubclass(w.category, PrecisionWarning)]) == 1
    out = write_points(tmp_path / "o.pcd", pc.points, columns=pc.columns, dtypes=pc.dtypes)
    back = np.frombuffer(out.read_bytes()[-n * rec.dtype.itemsize:], dtype=rec.dtype)["timestamp"]
    assert int(back[2]) == 2 ** 64 - 1 and int(back[1]) == 2 ** 53 - 1
    assert abs(int(back[0]) - 1616343528200123457) <= 256
    small = rec.copy()
    small["timestamp"] = [1, 2, 3]
    q = tmp_path / "small.pcd"
    q.write_bytes(head.encode() + small.tobytes())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_points(q)
