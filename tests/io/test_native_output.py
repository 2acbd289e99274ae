"""What libjpeg and OpenEXR print about a corrupt file is caught and reported in one line.

Before: a JPEG with stray bytes printed ``Corrupt JPEG data: ...`` on stderr next to fogsim's own
line, and a truncated EXR printed two OpenEXR lines (one on stdout) before fogsim's error.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import cv2
import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from fogsim.io.depth import read_depth
from fogsim.io.images import read_exr_channels, read_linear_rgb, read_rgb
from fogsim.io.native_output import DecoderWarning, native_output


def _jpeg(stray: int = 0) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (16, 16, 3), np.uint8))
    b = buf.tobytes()
    end = b.rindex(b"\xff\xd9")
    return b[:end] + b"\x00" * stray + b[end:]


def _exr(path, channels) -> None:
    OpenEXR = pytest.importorskip("OpenEXR")
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      channels) as f:
        f.write(str(path))


def test_capture_takes_what_native_code_writes_and_restores_the_descriptors(capfd):
    with native_output() as said:
        os.write(1, b"to stdout\n")
        os.write(2, b"to stderr\n")
        with native_output() as inner:  # nests
            os.write(2, b"inner\n")
    assert said.text == "to stdout\nto stderr\n" and inner.text == "inner\n"
    assert said.line() == "to stdout to stderr"
    os.write(2, b"after\n")
    out, err = capfd.readouterr()
    assert out == "" and err == "after\n"


def test_line_is_one_bounded_line():
    with native_output() as said:
        os.write(2, b"a\n\n  b\t" + b"x" * 1000)
    line = said.line()
    assert "\n" not in line and len(line) == 300 and line.startswith("a b x") and line.endswith("...")


def test_a_damaged_jpeg_that_decodes_warns_once_naming_the_file(tmp_path, capfd):
    p = tmp_path / "stray.jpg"
    p.write_bytes(_jpeg(stray=25))
    with pytest.warns(DecoderWarning, match=r"stray\.jpg: the decoder reported damage.*Corrupt JPEG data"):
        img = read_rgb(p)
    assert img.shape == (16, 16, 3)
    assert capfd.readouterr() == ("", "")
    p.write_bytes(_jpeg())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean JPEG: no warning
        read_rgb(p)


def test_a_truncated_exr_is_one_line_with_openexrs_reason(tmp_path, capfd):
    src = tmp_path / "d.exr"
    _exr(src, {"Z": np.full((16, 16), 3.0, np.float32)})
    bad = tmp_path / "cut.exr"
    bad.write_bytes(src.read_bytes()[:-30])
    with pytest.raises(FogsimInputError) as info:
        read_depth(bad)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{bad}: cannot read EXR (")
    assert "EXR_ERR" in msg and msg.count(str(bad)) == 1, msg  # OpenEXR's reason, the path once
    assert capfd.readouterr() == ("", "")
    assert np.array_equal(read_depth(src).depth_m, np.full((16, 16), 3.0))


def test_linear_exr_goes_through_the_pixel_limit(tmp_path, monkeypatch):
    p = tmp_path / "lin.exr"
    rgb = np.random.default_rng(1).uniform(0, 2, (5, 6, 3)).astype(np.float32)
    _exr(p, {"RGB": rgb})
    assert np.array_equal(read_linear_rgb(p), rgb)
    assert read_exr_channels(p)["RGB"].shape == (5, 6, 3)
    monkeypatch.setenv("FOGSIM_MAX_IMAGE_PIXELS", "20")
    with pytest.raises(FogsimInputError, match=r"lin\.exr.*30 pixels|lin\.exr.*6x5|lin\.exr.*limit"):
        read_linear_rgb(p)


def test_cli_prints_one_line_for_a_corrupt_exr_and_a_damaged_jpeg(tmp_path):
    src = tmp_path / "d.exr"
    _exr(src, {"Z": np.full((16, 16), 10.0, np.float32)})
    (tmp_path / "cut.exr").write_bytes(src.read_bytes()[:-30])
    (tmp_path / "c.jpg").write_bytes(_jpeg())
    (tmp_path / "stray.jpg").write_bytes(_jpeg(stray=25))

    def run(image, depth, out):
        return subprocess.run([sys.executable, "-m", "fogsim.cli.main", "image", str(tmp_path / image),
                               "--depth", str(tmp_path / depth), "--depth-kind", "distance",
                               "--mor", "50", "-o", str(tmp_path / out)],
                              capture_output=True, text=True, timeout=300)

    r = run("c.jpg", "cut.exr", "o1.png")
    assert r.returncode == 2 and r.stdout == "", (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and "cut.exr: cannot read EXR" in r.stderr, r.stderr
    r = run("stray.jpg", "d.exr", "o2.png")
    assert r.returncode == 0 and r.stdout.count("\n") == 1 and "wrote" in r.stdout, r.stdout
    assert r.stderr.count("\n") == 1 and "warning" in r.stderr and "stray.jpg" in r.stderr, r.stderr
    assert (tmp_path / "o2.png").is_file() and not (tmp_path / "o1.png").exists()
