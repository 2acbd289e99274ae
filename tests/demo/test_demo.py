"""The embedded demo runs on shipped data only and writes what it promises."""

from __future__ import annotations

import json

import numpy as np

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
