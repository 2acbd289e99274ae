"""`fogsim image --completion stereoscopic` on the real Cityscapes frame (statistical vs the reference)."""

from __future__ import annotations

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.images import read_image_raw
from tests.conftest import shared_path

FRAME = "hamburg_000000_046078"


@pytest.mark.golden
def test_stereoscopic_completion_from_the_cli(tmp_path):
    d = shared_path("cityscapes", FRAME)
    rc = main(["image", str(d / f"{FRAME}_leftImg8bit.png"), "--disparity", str(d / f"{FRAME}_disparity.png"),
               "--right", str(d / f"{FRAME}_rightImg8bit.png"), "--completion", "stereoscopic",
               "--camera", str(d / f"{FRAME}_camera.json"), "--beta", "0.01", "--mode", "reference",
               "-o", str(tmp_path / "f.png"), "--transmittance", str(tmp_path / "t.png")])
    assert rc == 0
    ours = read_image_raw(tmp_path / "t.png").astype(int)
    ref = read_image_raw(d / "reference" / "transmittance_stereogf"
                         / f"{FRAME}_leftImg8bit_transmittance_beta_0.01.png").astype(int)
    diff = np.abs(ours - ref)
    assert (diff / 255).mean() <= 0.01 and (diff > 1).mean() <= 0.10


def test_stereoscopic_completion_needs_disparity_and_right(tmp_path, capsys):
    img = tmp_path / "a.png"
    from fogsim.io.images import write_image

    write_image(img, np.zeros((8, 8, 3), np.uint8))
    rc = main(["image", str(img), "--right", str(img), "--completion", "stereoscopic", "--beta", "0.01",
               "-o", str(tmp_path / "o.png")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--completion stereoscopic needs --disparity" in err[0]
    assert not (tmp_path / "o.png").exists()
