"""Audit 24, file input/output: temporary names on clusters and near NAME_MAX, one-line PNG
errors with their reason, alpha only where the file has one (CMYK TIFF, grey + alpha), float
TIFF depth in metres, Netpbm maxval.

Every file is made here; nothing is read from ``../shared``.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import struct
import time
import warnings
import zlib

import numpy as np
import pytest
from PIL import Image

import fogsim.io.atomic as atomic
from fogsim.errors import FogsimInputError
from fogsim.io.atomic import atomic_path, atomic_write_bytes, check_output_path
from fogsim.io.depth import read_depth
from fogsim.io.images import AlphaChannelWarning, read_image_raw, read_rgb, write_image
from fogsim.io.native_output import DecoderWarning

POD_A = "fogsim-dataset-workers-5f7b9c8d4-abcde"  # two pods of one replica set
POD_B = "fogsim-dataset-workers-5f7b9c8d4-fghij"


def _atomic_on(host: str, monkeypatch):
    """A fresh copy of fogsim.io.atomic as it is on a host named ``host``."""
    monkeypatch.setattr(socket, "gethostname", lambda: host)
    spec = importlib.util.spec_from_file_location(f"_atomic_on_{abs(hash(host))}", atomic.__file__)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _dead_pid() -> int:
    pid = 400000
    while atomic._pid_alive(pid):
        pid += 1
    return pid


def _png(ihdr: bytes, idat: bytes, extra: bytes = b"") -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + extra + chunk(b"IDAT", idat)
            + chunk(b"IEND", b""))


def _alpha_warnings(fn):
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        out = fn()
    return out, [str(w.message) for w in said if issubclass(w.category, AlphaChannelWarning)]


# -- A: a host tag per host, even when host names differ only at the end ---------------------

def test_a_pod_does_not_remove_the_live_temporaries_of_its_sibling_pod(tmp_path, monkeypatch):
    pod_a, pod_b = _atomic_on(POD_A, monkeypatch), _atomic_on(POD_B, monkeypatch)
    assert pod_a._HOST != pod_b._HOST
    assert pod_a._HOST.startswith("fogsim_dataset_w") and len(pod_a._HOST) <= 32
    # pod B writes frame 7 now; its pid lives in B's pid namespace, not here
    live = tmp_path / f".f007.png.fogsim-{pod_b._HOST}-{_dead_pid()}-abc123xy.tmp.png"
    live.write_bytes(b"half-written by pod B")
    assert pod_a.remove_stale_temporaries(tmp_path) == []
    assert live.exists()
    old = time.time() - 2 * 86400  # another host's leftovers still go after a day
    os.utime(live, (old, old))
    assert pod_a.remove_stale_temporaries(tmp_path) == [live]


def test_temporaries_named_by_earlier_versions_are_cleaned_as_before(tmp_path, monkeypatch):
    dead = _dead_pid()
    short = _atomic_on("node-7", monkeypatch)  # a name the old tag kept whole: judged by its pid
    killed = tmp_path / f".x.png.fogsim-node_7-{dead}-k1ll9.tmp.png"
    killed.write_bytes(b"x")
    alive = tmp_path / f".y.png.fogsim-node_7-{os.getpid()}-l1ve9.tmp.png"
    alive.write_bytes(b"y")
    assert short.remove_stale_temporaries(tmp_path) == [killed]
    assert alive.exists()
    # a cut old tag may be a sibling pod's: it waits for the age rule instead of a pid it cannot see
    pod_a = _atomic_on(POD_A, monkeypatch)
    cut = tmp_path / f".z.png.fogsim-{pod_a._LEGACY_HOST}-{dead}-c0t99.tmp.png"
    cut.write_bytes(b"z")
    assert pod_a._LEGACY_HOST == "fogsim_dataset_workers_5f7b9c8d4"
    assert pod_a.remove_stale_temporaries(tmp_path) == []
    old = time.time() - 2 * 86400
    os.utime(cut, (old, old))
    assert pod_a.remove_stale_temporaries(tmp_path) == [cut]


# -- B: names near NAME_MAX ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["f" * 236 + ".png", "g" * 251 + ".png", "é" * 125 + ".png"])
def test_a_legal_long_output_name_is_written(tmp_path, name):
    assert len(os.fsencode(name)) <= 255
    target = tmp_path / name
    with atomic_path(target) as tmp:
        assert len(os.fsencode(tmp.name)) <= 255 and tmp.name.endswith(".tmp.png")
        m = atomic._TMP_RE.match(tmp.name)  # still a temporary a resumed run recognises
        assert m and m["host"] == atomic._HOST and int(m["pid"]) == os.getpid()
        assert tmp.name.startswith("." + name[:20])
        tmp.write_bytes(b"payload")
    assert target.read_bytes() == b"payload"
    write_image(target, np.full((2, 3, 3), 7, np.uint8))
    assert read_rgb(target)[0, 0].tolist() == [7, 7, 7]
    assert sorted(os.listdir(tmp_path)) == [name]  # no temporary left


def test_a_name_over_name_max_is_blamed_not_its_folder(tmp_path):
    name = "h" * 252 + ".png"  # 256 bytes
    with pytest.raises(FogsimInputError) as exc:
        atomic_write_bytes(tmp_path / name, b"x")
    msg = str(exc.value)
    assert "the file name is 256 bytes long, over the 255-byte limit" in msg and "\n" not in msg
    assert "cannot write in" not in msg
    with pytest.raises(FogsimInputError, match=r"^-o .*: the file name is 256 bytes long"):
        check_output_path(tmp_path / name, "-o")
    with pytest.raises(FogsimInputError, match=r"the folder name h{24}\.\.\. is 256 bytes long"):
        write_image(tmp_path / name / "x.png", np.zeros((2, 2, 3), np.uint8))
    assert os.listdir(tmp_path) == []


# -- C: a PNG whose image data is short: one line, with libpng's reason ----------------------

def test_png_with_short_image_data_is_one_line_with_the_reason(tmp_path, capfd):
    p = tmp_path / "short_idat.png"
    p.write_bytes(_png(struct.pack(">IIBBBBB", 64, 32, 8, 2, 0, 0, 0), zlib.compress(b"\0" * 100)))
    with pytest.raises(FogsimInputError,
                       match=r"short_idat\.png: cannot decode image .*Not enough image data"):
        read_rgb(p)
    assert capfd.readouterr().err == ""


def test_a_libpng_warning_on_a_decoded_png_is_one_warning_naming_the_file(tmp_path, capfd):
    rows = b"".join(b"\0" + b"\x10\x20\x30" * 4 for _ in range(3))
    p = tmp_path / "extra.png"
    p.write_bytes(_png(struct.pack(">IIBBBBB", 4, 3, 8, 2, 0, 0, 0), zlib.compress(rows + b"\0" * 50)))
    with pytest.warns(DecoderWarning, match=r"extra\.png: the PNG decoder warned .*Too much image data"):
        img = read_rgb(p)
    assert img.shape == (3, 4, 3) and img[0, 0].tolist() == [0x10, 0x20, 0x30]
    assert capfd.readouterr().err == ""


# -- D: a CMYK TIFF has no alpha -------------------------------------------------------------

def test_cmyk_tiff_reads_its_colours_without_an_alpha_warning(tmp_path):
    rgb = np.zeros((6, 5, 3), np.uint8)
    rgb[...] = (200, 40, 90)
    p = tmp_path / "cmyk.tif"
    Image.fromarray(rgb).convert("CMYK").save(p)
    got, said = _alpha_warnings(lambda: read_rgb(p))
    assert said == []
    np.testing.assert_array_equal(got, np.asarray(Image.open(p).convert("RGB")))
    assert got[0, 0].tolist() == [200, 40, 90]
    q = tmp_path / "rgba.tif"  # a TIFF that has an alpha is still warned about
    Image.fromarray(np.dstack([rgb, np.full((6, 5), 255, np.uint8)])).save(q)
    _, said = _alpha_warnings(lambda: read_rgb(q))
    assert len(said) == 1 and "rgba.tif: its alpha channel is ignored" in said[0]


# -- E: a float TIFF depth is metres, as a float array -----------------------------------------

def test_float_tiff_depth_reads_as_metres_like_the_same_array(tmp_path):
    import cv2

    d = (np.arange(12, dtype=np.float32).reshape(3, 4) + 2)
    d[0, 0] = 0.0  # 0 m, as in a float array (not "no measurement")
    assert cv2.imwrite(str(tmp_path / "metres.tif"), d)
    np.save(tmp_path / "metres.npy", d)
    tif, npy = read_depth(tmp_path / "metres.tif"), read_depth(tmp_path / "metres.npy")
    np.testing.assert_array_equal(tif.depth_m, npy.depth_m)
    np.testing.assert_array_equal(tif.invalid, npy.invalid)
    assert tif.depth_m.dtype == np.float64 and tif.depth_m[2, 3] == 13.0
    np.testing.assert_allclose(read_depth(tmp_path / "metres.tif", scale_m=0.5).depth_m, d * 0.5)
    assert cv2.imwrite(str(tmp_path / "unit.tif"), d / 20)  # the rule of float arrays: [0, 1] refused
    with pytest.raises(FogsimInputError, match=r"unit\.tif: depth values all lie in \[0, 1\]"):
        read_depth(tmp_path / "unit.tif")
    assert cv2.imwrite(str(tmp_path / "mm.tif"), (d * 1000).astype(np.uint16))  # integers: a scale
    with pytest.raises(FogsimInputError, match=r"mm\.tif: a uint16 depth image needs its scale"):
        read_depth(tmp_path / "mm.tif")


# -- F: grey + alpha is grey --------------------------------------------------------------------

def test_grey_alpha_png_reads_as_grey_with_one_alpha_warning(tmp_path):
    grey = np.random.default_rng(0).integers(0, 256, (5, 7)).astype(np.uint8)
    p = tmp_path / "la.png"
    Image.fromarray(grey).convert("LA").save(p)
    got, said = _alpha_warnings(lambda: read_image_raw(p))
    assert got.shape == (5, 7) and got.dtype == np.uint8
    np.testing.assert_array_equal(got, grey)
    assert len(said) == 1 and "la.png: its alpha channel is ignored" in said[0]
    rgb, _ = _alpha_warnings(lambda: read_rgb(p))
    np.testing.assert_array_equal(rgb, np.repeat(grey[..., None], 3, axis=2))


def test_16_bit_grey_alpha_png_and_grey_alpha_tiff_read_as_grey(tmp_path):
    v = np.array([[0, 1000, 65535], [7, 300, 40000]], ">u2")
    px = np.stack([v, np.full_like(v, 65535)], axis=-1).astype(">u2")
    rows = b"".join(b"\0" + px[i].tobytes() for i in range(2))
    p = tmp_path / "la16.png"
    p.write_bytes(_png(struct.pack(">IIBBBBB", 3, 2, 16, 4, 0, 0, 0), zlib.compress(rows)))
    got, said = _alpha_warnings(lambda: read_image_raw(p))
    assert got.dtype == np.uint16 and got.shape == (2, 3) and len(said) == 1
    np.testing.assert_array_equal(got, v.astype(np.uint16))
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    t = tmp_path / "la.tif"
    Image.fromarray(grey).convert("LA").save(t)
    got, said = _alpha_warnings(lambda: read_image_raw(t))
    np.testing.assert_array_equal(got, grey)
    assert len(said) == 1 and "la.tif" in said[0]


def test_the_alpha_warning_is_neutral_and_only_for_real_transparency(tmp_path):
    lab = np.random.default_rng(0).integers(0, 19, (4, 6)).astype(np.uint8)
    pal = Image.fromarray(lab, "P")
    pal.putpalette(list(np.random.default_rng(1).integers(0, 256, 768)))
    pal.save(tmp_path / "p.png")
    pal.save(tmp_path / "ptrns.png", transparency=0)
    Image.fromarray(lab).save(tmp_path / "ltrns.png", transparency=3)
    _, said = _alpha_warnings(lambda: read_image_raw(tmp_path / "p.png"))
    assert said == []
    for name in ("ptrns.png", "ltrns.png"):
        got, said = _alpha_warnings(lambda: read_image_raw(tmp_path / name))
        assert len(said) == 1 and f"{name}: its alpha channel is ignored" in said[0]
        assert "fog" not in said[0] and "composite" not in said[0]  # not about fogging: any caller
        if name == "ltrns.png":
            np.testing.assert_array_equal(got, lab)


# -- G: a Netpbm file's maxval is its white --------------------------------------------------

def test_netpbm_pictures_are_scaled_by_their_maxval(tmp_path):
    p5 = tmp_path / "white100.pgm"
    p5.write_bytes(b"P5\n# made by hand\n4 2\n100\n" + bytes([0, 50, 100, 100] * 2))
    assert read_image_raw(p5).ravel()[:4].tolist() == [0, 50, 100, 100]  # a label map: as stored
    assert read_image_raw(p5, scale_maxval=True).ravel()[:4].tolist() == [0, 128, 255, 255]
    assert read_rgb(p5)[0, :, 0].tolist() == [0, 128, 255, 255]  # as Pillow and viewers show it
    np.testing.assert_array_equal(read_image_raw(p5, scale_maxval=True), np.asarray(Image.open(p5)))
    p2 = tmp_path / "ascii100.pgm"  # ASCII: the same picture, the same values
    p2.write_bytes(b"P2\n4 2\n100\n0 50 100 100\n0 50 100 100\n")
    np.testing.assert_array_equal(read_rgb(p2), read_rgb(p5))
    p12 = tmp_path / "twelve.pgm"  # a 12-bit camera frame: 4095 is white
    p12.write_bytes(b"P5\n3 1\n4095\n" + np.array([0, 2048, 4095], ">u2").tobytes())
    got = read_image_raw(p12, scale_maxval=True)
    assert got.dtype == np.uint16 and got.ravel().tolist() == [0, 32776, 65535]
    assert read_image_raw(p12).ravel().tolist() == [0, 2048, 4095]
    ppm = tmp_path / "c.ppm"
    ppm.write_bytes(b"P6\n1 1\n10\n" + bytes([10, 5, 0]))
    assert read_rgb(ppm)[0, 0].tolist() == [255, 128, 0]
    pam = tmp_path / "g.pam"
    pam.write_bytes(b"P7\nWIDTH 2\nHEIGHT 1\nDEPTH 1\nMAXVAL 3\nTUPLTYPE GRAYSCALE\nENDHDR\n" + bytes([1, 3]))
    assert read_rgb(pam)[0, :, 0].tolist() == [85, 255]
    full = tmp_path / "full.pgm"  # maxval 255: unchanged
    full.write_bytes(b"P5\n2 1\n255\n" + bytes([3, 250]))
    assert read_rgb(full)[0, :, 0].tolist() == [3, 250]
    bad = tmp_path / "over.pgm"
    bad.write_bytes(b"P5\n2 1\n100\n" + bytes([100, 200]))
    with pytest.raises(FogsimInputError, match=r"over\.pgm: image has sample values up to 200, over "
                                               r"the maxval 100"):
        read_rgb(bad)


def test_rgba_tiff_colours_are_not_premultiplied(tmp_path):
    """libtiff's RGBA reader (OpenCV's 8-bit TIFF path) premultiplies unassociated alpha:
    (200, 100, 50) at alpha 128 read as (100, 50, 25); a PNG of the same pixels reads as stored."""
    import warnings

    from PIL import Image

    from fogsim.io.images import AlphaChannelWarning, read_rgb

    a = np.zeros((4, 6, 4), np.uint8)
    a[..., 0], a[..., 1], a[..., 2], a[..., 3] = 200, np.arange(6) * 30, 50, 128
    Image.fromarray(a, "RGBA").save(tmp_path / "x.tif")
    Image.fromarray(a, "RGBA").save(tmp_path / "x.png")
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        tif = read_rgb(tmp_path / "x.tif")
        png = read_rgb(tmp_path / "x.png")
    np.testing.assert_array_equal(tif, a[..., :3])
    np.testing.assert_array_equal(png, a[..., :3])
    assert sum(issubclass(w.category, AlphaChannelWarning) for w in said) == 2


def test_oriented_rgba_tiff_colours_within_one_code(tmp_path):
    import warnings

    from PIL import Image

    from fogsim.io.images import read_rgb

    a = np.zeros((4, 6, 4), np.uint8)
    a[..., 0], a[..., 1], a[..., 2], a[..., 3] = 200, np.arange(6) * 30, 50, 128
    exif = Image.Exif()
    exif[0x0112] = 3  # turned 180 degrees: the size stays
    Image.fromarray(a, "RGBA").save(tmp_path / "x.tif", exif=exif)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = read_rgb(tmp_path / "x.tif").astype(int)
    want = a[::-1, ::-1, :3].astype(int)
    assert np.abs(got - want).max() <= 1  # was (100, ..., 25): premultiplied by alpha 128
