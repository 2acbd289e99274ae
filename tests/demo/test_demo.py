"""The embedded demo runs on shipped data only and writes what it promises."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.io.images import read_rgb


def test_demo_quick(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "index.html" in printed
    man = json.loads((out / "manifest.json").read_text())
    assert (man["width"], man["height"]) == (320, 160) == read_rgb(out / "street/clear.png").shape[1::-1]
    assert man["parts"]["lidar"] is True and man["seed"] == 0
    titles = [s["title"] for s in man["sections"]]
    assert any("street" in t.lower() for t in titles) and any("motorcycle" in t.lower() for t in titles)
    for s in man["sections"]:
        for rel in s["images"]:
            assert (out / rel).is_file(), rel
    html = (out / "index.html").read_text()
    assert "contact_sheet.png" in html and "MOR" in html
    # the LiDAR section names the model the scan was fogged with (it said "physical mode")
    assert "received-signal LiDAR model" in html and "physical-mode LiDAR" not in html
    sheet = read_rgb(out / "contact_sheet.png")
    assert sheet.shape[0] > 100 and sheet.shape[1] > 600
    clear = read_rgb(out / "street/clear.png").astype(int)
    f600 = read_rgb(out / "street/foggy_mor600.png").astype(int)
    f60 = read_rgb(out / "street/foggy_mor60.png").astype(int)
    # denser fog lowers contrast
    assert f60.std() < f600.std() < clear.std() + 1e-9
    d = np.load(out / "street/distance_m.npy")
    assert np.isinf(d).any() and np.isfinite(d).any()


def test_demo_refuses_an_output_that_is_no_folder(tmp_path, capsys, monkeypatch):
    # '' wrote the demo into the current folder; a file gave "File exists" late
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    for out, needle in (("", "--out: expected a folder name"), ("afile", "is a file, not a folder")):
        assert main(["demo", "--quick", "--out", out]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_demo_path_traced_pictures_are_exposed(tmp_path, monkeypatch):
    # the renders are in cd/m^2: tonemapped at exposure 1 every day pixel was white (mean 255)
    mi = pytest.importorskip("mitsuba")
    from fogsim.demo import run as demo_run

    if "scalar_rgb" in mi.variants():  # no JIT: fastest at this size
        monkeypatch.setenv("FOGSIM_MITSUBA_VARIANT", "scalar_rgb")
    sec, thumbs, _caps = demo_run.path_traced_part(tmp_path, seed=0, width=48, height=24, spp=4)
    clear = read_rgb(tmp_path / "path_traced/clear.png").astype(float)
    foggy = read_rgb(tmp_path / "path_traced/foggy_mor150_median3.png").astype(float)
    assert 20.0 < clear.mean() < 200.0 and (clear >= 254).mean() < 0.2
    assert 20.0 < foggy.mean() < 235.0
    assert foggy.std() < clear.std()  # fog lowers the contrast
    assert sec.numbers["exposure"] > 0 and len(thumbs) == 3


def test_an_interrupted_demo_leaves_nothing(tmp_path, monkeypatch):
    # reliability.md: all its outputs or none, not even the folders it created (distance_m.npy
    # and street/ were left behind by a plain np.save)
    from fogsim.demo import run as demo_run

    def stop(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(demo_run, "motorcycle_part", stop)
    out = tmp_path / "new" / "demo"
    assert main(["demo", "--quick", "--no-lidar", "--out", str(out)]) == 130
    assert list(tmp_path.iterdir()) == []
