"""A write that the disk (or a file-size limit) cuts short fails loudly and leaves nothing under
the final name: numpy's ``tofile`` did not report a short final write, so a full disk left an
empty or truncated PNG / KITTI .bin reported as written, and the manifest kept a half line."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

resource = pytest.importorskip("resource")

_PRELUDE = """
import resource, signal, sys
import numpy as np
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit raises EFBIG instead
resource.setrlimit(resource.RLIMIT_FSIZE, (1024, 1024))
out = sys.argv[1]
"""


def _run(tmp_path, body: str) -> subprocess.CompletedProcess:
    script = tmp_path / "w.py"
    script.write_text(_PRELUDE + textwrap.dedent(body))
    return subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True,
                          timeout=120)


def test_png_cut_short_is_an_error_and_no_file(tmp_path):
    r = _run(tmp_path, """
        from fogsim.io.images import write_image
        img = np.random.default_rng(0).integers(0, 256, (30, 30, 3), dtype=np.uint8)  # ~2.8 kB PNG:
        # under stdio's buffer, so tofile wrote it all at its close and lost the error
        try:
            write_image(out + "/f.png", img)
        except OSError as exc:
            print("raised", type(exc).__name__)
    """)
    assert "raised" in r.stdout, r.stdout + r.stderr
    assert not (tmp_path / "f.png").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["w.py"]  # no temporary left


def test_kitti_bin_cut_short_is_an_error_and_no_file(tmp_path):
    r = _run(tmp_path, """
        from fogsim.io.pointcloud import write_points
        pts = np.random.default_rng(0).uniform(-20, 20, (150, 4)).astype(np.float32)  # 2.4 kB
        try:
            write_points(out + "/f.bin", pts)
        except OSError as exc:
            print("raised", type(exc).__name__)
    """)
    assert "raised" in r.stdout, r.stdout + r.stderr
    assert not (tmp_path / "f.bin").exists()


def test_manifest_record_cut_short_leaves_the_complete_lines(tmp_path):
    r = _run(tmp_path, """
        from fogsim.datasets.manifest import Manifest
        m = Manifest(out + "/manifest.jsonl")
        m.append({"frame": "a", "status": "ok"})
        before = open(out + "/manifest.jsonl", "rb").read()
        try:
            m.append({"frame": "b", "status": "ok", "pad": "x" * 2000})
        except OSError as exc:
            print("raised", type(exc).__name__)
        print("same", open(out + "/manifest.jsonl", "rb").read() == before)
    """)
    assert "raised" in r.stdout and "same True" in r.stdout, r.stdout + r.stderr


# -- two small refusals from the same sweep ---------------------------------------------------------

def test_truth_table_with_a_repeated_file_is_refused(tmp_path):
    from fogsim.errors import FogsimInputError
    from fogsim.estimate.batch import read_truth

    t = tmp_path / "truth.csv"
    t.write_text("file,mor_m\na.png,80\nb.png,120\na.png,300\n")
    with pytest.raises(FogsimInputError, match=r"record 3 repeats a\.png \(record 1 gives it already\)"):
        read_truth(t)


def test_evaluate_data_range_beyond_float64_squares_is_refused():
    import numpy as np

    from fogsim.errors import FogsimInputError
    from fogsim.metrics import psnr

    a = np.zeros((8, 8))
    with pytest.raises(FogsimInputError, match=r"data_range=1e\+300"):
        psnr(a, a + 10.0, data_range=1e300)
    assert np.isfinite(psnr(a, a + 10.0, data_range=1e30))


@pytest.mark.parametrize("scale", ["uint8", "uint16"])
def test_integer_intensity_scale_over_unit_data_warns(tmp_path, capsys, scale):
    """[0, 1] (KITTI-style) intensities declared uint16 turned nearly every point into a fog
    return without a word; uint8 warned."""
    import numpy as np

    from fogsim.cli.main import main
    from fogsim.io.pointcloud import write_points

    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-30, 30, (300, 3)), rng.uniform(0, 1, 300)]).astype(np.float32)
    src = write_points(tmp_path / "in.bin", pts)
    assert main(["lidar", str(src), "--mor", "50", "--sensor", "hdl64", "--seed", "1",
                 "--intensity-scale", scale, "-o", str(tmp_path / "out.bin")]) == 0
    err = capsys.readouterr().err
    assert f"declared '{scale}'" in err and "every value is <= 1" in err
