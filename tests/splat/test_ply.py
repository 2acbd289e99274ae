"""fogsim.splat.ply: round trips (SH degree 0..3, binary and ASCII) and hostile inputs."""

import struct

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.splat.model import SH_C0, Splats, eval_sh, rgb_to_sh_dc
from fogsim.splat.ply import read_ply, write_ply


def _random_splats(rng, n, k, labels=True, color_space="srgb"):
    return Splats(rng.normal(size=(n, 3)) * 10, np.exp(rng.normal(size=(n, 3)) - 2),
                  rng.normal(size=(n, 4)), rng.uniform(0.01, 0.99, n),
                  rng.normal(size=(n, k, 3)) * 0.3,
                  rng.integers(0, 34, n) if labels else None, color_space)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip(tmp_path, degree, ascii):
    rng = np.random.default_rng(degree)
    s = _random_splats(rng, 57, (degree + 1) ** 2, color_space="linear")
    p = write_ply(tmp_path / "s.ply", s, ascii=ascii)
    r = read_ply(p)
    assert len(r) == 57 and r.sh_degree == degree and r.color_space == "linear"
    np.testing.assert_allclose(r.positions_m, s.positions_m, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r.scales, s.scales, rtol=1e-5)
    np.testing.assert_allclose(np.abs(np.sum(r.rotations * s.rotations, axis=1)), 1.0, atol=1e-6)
    np.testing.assert_allclose(r.opacity, s.opacity, atol=1e-6)
    np.testing.assert_allclose(r.sh, s.sh, atol=1e-6)
    np.testing.assert_array_equal(r.labels, s.labels)


def test_inria_layout_channel_major(tmp_path):
    """f_rest_* holds red's higher coefficients first, then green's, then blue's (INRIA)."""
    sh = np.zeros((1, 4, 3), np.float32)
    sh[0, 1:, 0] = [1, 2, 3]      # red
    sh[0, 1:, 1] = [10, 20, 30]   # green
    sh[0, 1:, 2] = [100, 200, 300]
    s = Splats(np.zeros((1, 3)), np.ones((1, 3)), [[1.0, 0, 0, 0]], [0.5], sh)
    p = write_ply(tmp_path / "s.ply", s)
    data = p.read_bytes()
    head, body = data.split(b"end_header\n")
    names = [ln.split()[-1] for ln in head.decode().splitlines() if ln.startswith("property")]
    vals = struct.unpack("<" + "f" * len(names), body)
    rec = dict(zip(names, vals))
    assert [rec[f"f_rest_{i}"] for i in range(9)] == [1, 2, 3, 10, 20, 30, 100, 200, 300]
    assert rec["opacity"] == pytest.approx(0.0, abs=1e-6)   # logit(0.5)
    assert rec["scale_0"] == pytest.approx(0.0, abs=1e-7)   # log(1)
    assert "label" not in rec


def test_sh_degree0_colour_and_directions():
    c = np.array([[0.2, 0.5, 0.9]])
    assert rgb_to_sh_dc(c)[0, 0] == pytest.approx((0.2 - 0.5) / SH_C0)
    sh = np.zeros((1, 4, 3))
    sh[0, 0] = rgb_to_sh_dc(c)[0]
    sh[0, 3] = 0.1  # the x term of degree 1 (sign -C1 x in the INRIA basis)
    plus = eval_sh(sh, [[1.0, 0, 0]])
    minus = eval_sh(sh, [[-1.0, 0, 0]])
    np.testing.assert_allclose(plus, c - 0.4886025119029199 * 0.1, atol=1e-6)
    np.testing.assert_allclose(minus, c + 0.4886025119029199 * 0.1, atol=1e-6)


def _header(props, n, fmt="binary_little_endian", extra=""):
    lines = ["ply", f"format {fmt} 1.0", extra, f"element vertex {n}"]
    lines += [f"property {t} {name}" for t, name in props] + ["end_header"]
    return ("\n".join(ln for ln in lines if ln) + "\n").encode()


_PROPS = ([("float", n) for n in ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity")]
          + [("float", f"scale_{i}") for i in range(3)] + [("float", f"rot_{i}") for i in range(4)])


def test_other_orders_types_and_big_endian(tmp_path):
    # reversed order, doubles, big endian, an extra property, a face element after the vertices
    props = [("double", n) for _, n in reversed(_PROPS)] + [("uchar", "whatever")]
    vals = {"x": 1.0, "y": 2.0, "z": 3.0, "f_dc_0": 0.0, "f_dc_1": 1.0, "f_dc_2": -1.0,
            "opacity": 0.0, "scale_0": np.log(0.5), "scale_1": np.log(0.25), "scale_2": 0.0,
            "rot_0": 2.0, "rot_1": 0.0, "rot_2": 0.0, "rot_3": 0.0}
    body = b"".join(struct.pack(">d", vals[n]) for _, n in props[:-1]) + b"\x07"
    p = tmp_path / "b.ply"
    p.write_bytes(_header(props, 1, "binary_big_endian").replace(
        b"end_header", b"element face 0\nproperty list uchar int vertex_indices\nend_header") + body)
    s = read_ply(p)
    np.testing.assert_allclose(s.positions_m, [[1, 2, 3]])
    np.testing.assert_allclose(s.scales, [[0.5, 0.25, 1.0]])
    np.testing.assert_allclose(s.rotations, [[1, 0, 0, 0]])
    assert s.opacity[0] == pytest.approx(0.5)
    assert s.sh.shape == (1, 1, 3) and s.labels is None and s.color_space == "srgb"


def test_ascii_hand_written(tmp_path):
    p = tmp_path / "a.ply"
    p.write_bytes(_header(_PROPS, 2, "ascii") + b"0 0 1 0 0 0 5 -1 -1 -1 1 0 0 0\n"
                  b"1 1 1 0 0 0 -5 0 0 0 0 1 0 0\n")
    s = read_ply(p)
    assert len(s) == 2 and s.opacity[0] > 0.99 and s.opacity[1] < 0.01


@pytest.mark.parametrize("make, match", [
    (lambda h, b: b"", "not a PLY"),
    (lambda h, b: b"hello world\n", "not a PLY"),
    (lambda h, b: h[:30], "not a PLY"),
    (lambda h, b: h + b[:-5], "truncated"),
    (lambda h, b: h.replace(b"binary_little_endian", b"binary_middle_endian") + b, "format"),
    (lambda h, b: h.replace(b"property float opacity\n", b"property float opacityx\n") + b,
     "'opacity'"),
    (lambda h, b: h.replace(b"property float rot_3\n", b"") + b[:-4], "'rot_3'"),
    (lambda h, b: h.replace(b"element vertex 3", b"element vertex 99999999999") + b, "vertices"),
    (lambda h, b: h.replace(b"property float x", b"property quaternion x") + b, "property"),
    (lambda h, b: h + b[:4 * 14] + struct.pack("<f", np.nan) + b[4 * 15:], "'x'"),
])
def test_hostile_inputs(tmp_path, make, match):
    h = _header(_PROPS, 3)
    b = struct.pack("<" + "f" * 42, *([0.5] * 42))
    p = tmp_path / "bad.ply"
    p.write_bytes(make(h, b))
    with pytest.raises(FogsimInputError, match=match) as ei:
        read_ply(p)
    msg = str(ei.value)
    assert "bad.ply" in msg and "\n" not in msg


def test_bad_sh_count_and_zero_quaternion(tmp_path):
    props = _PROPS + [("float", f"f_rest_{i}") for i in range(5)]
    p = tmp_path / "sh.ply"
    p.write_bytes(_header(props, 1) + struct.pack("<" + "f" * 19, *([0.1] * 19)))
    with pytest.raises(FogsimInputError, match="f_rest"):
        read_ply(p)
    q = tmp_path / "q.ply"
    vals = [0.1] * 10 + [0.0] * 4  # rot_0..3 = 0
    q.write_bytes(_header(_PROPS, 1) + struct.pack("<" + "f" * 14, *vals))
    with pytest.raises(FogsimInputError, match="rot"):
        read_ply(q)
    with pytest.raises(FogsimInputError, match="no such"):
        read_ply(tmp_path / "missing.ply")


def test_splats_validation():
    with pytest.raises(FogsimInputError, match="opacity"):
        Splats(np.zeros((1, 3)), np.ones((1, 3)), [[1, 0, 0, 0]], [1.5], np.zeros((1, 1, 3)))
    with pytest.raises(FogsimInputError, match="sh"):
        Splats(np.zeros((1, 3)), np.ones((1, 3)), [[1, 0, 0, 0]], [0.5], np.zeros((1, 5, 3)))
    with pytest.raises(FogsimInputError, match="scales"):
        Splats(np.zeros((1, 3)), -np.ones((1, 3)), [[1, 0, 0, 0]], [0.5], np.zeros((1, 1, 3)))
