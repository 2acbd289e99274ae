"""Regression tests of the fog-density estimation audit (F1-F7): each failed before its fix."""

from __future__ import annotations

import csv
import json
import math
import re
import urllib.parse
import warnings
from pathlib import Path

import numpy as np
import pytest

from fogsim.errors import FogsimInputError
from tests.estimate.conftest import street


def _physical(seed, w, beta):
    from fogsim import Fog
    from fogsim.image import PHYSICAL, ImageGeometry, fog_image

    v = street(seed, w, w // 2)
    return fog_image(v.rgb_srgb, ImageGeometry.from_distance(v.distance_m), Fog.from_beta(beta),
                     PHYSICAL).foggy, v


# F1 ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("beta", [0.02, 0.06])
def test_small_image_no_clear_estimate_is_not_biased_by_the_far_margin(beta):
    """Street 0 at 128 x 64 without the clear image: the fixed 20 px far-side margin gave
    -31 % / -41 % (interval missing the truth at 0.06); the size-aware margin is within 10 %."""
    from fogsim.estimate import estimate_fog

    foggy, v = _physical(0, 128, beta)
    e = estimate_fog(foggy, v.distance_m, ci="jacobian")
    assert abs(e.beta_per_m / beta - 1) < 0.10
    assert e.beta_ci95[0] <= beta <= e.beta_ci95[1]


def test_auto_far_margin_scales_with_the_image_and_keeps_20_px_on_large_ones():
    from fogsim.estimate.density import REFINE_REACH_PX, auto_far_margin

    assert auto_far_margin((64, 128)) == 5
    assert auto_far_margin((128, 256)) == REFINE_REACH_PX
    assert auto_far_margin((256, 512)) == auto_far_margin((1024, 2048)) == REFINE_REACH_PX


def test_margins_shrink_one_pixel_at_a_time_not_by_half():
    """The old rule halved both margins (20 -> 10 -> 5) once fewer than 25 % of the pixels
    remained: ten NaN columns flipped it (2045 -> 4340 pixels). Now the margin shrinks 1 px at a
    time: the largest one that keeps a quarter."""
    from fogsim.estimate import density

    steps = list(density._margin_steps(2, 4))
    assert steps == [(2, 4), (2, 3), (2, 2), (2, 1), (2, 0), (1, 0), (0, 0)]


# F3 ------------------------------------------------------------------------------------------

def test_clear_image_as_foggy_gives_an_open_mor_interval(tmp_path, capsys):
    """beta at the lower search bound: the MOR interval's upper end is inf (API), null (JSON),
    empty (CSV), not the zero-width [221356, 221356]."""
    from fogsim.cli.main import main
    from fogsim.estimate import estimate_fog
    from fogsim.io.images import write_image, write_npy

    v = street(1, 128, 64)
    e = estimate_fog(v.rgb_srgb, v.distance_m, clear=v.rgb_srgb)
    assert "beta_at_bound" in e.flags
    lo, hi = e.mor_ci95
    assert math.isfinite(lo) and hi == math.inf
    assert e.beta_ci95[0] == 0.0
    write_image(tmp_path / "c.png", v.rgb_srgb)
    write_npy(tmp_path / "d.npy", v.distance_m)
    args = ["estimate", str(tmp_path / "c.png"), "--depth", str(tmp_path / "d.npy"),
            "--depth-kind", "distance", "--clear", str(tmp_path / "c.png"), "--no-fade"]
    assert main(args + ["--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["mor_ci95"][1] is None and rec["mor_ci95"][0] > 1e5
    assert main(args + ["-o", str(tmp_path / "r.csv")]) == 0
    row = next(csv.DictReader(open(tmp_path / "r.csv")))
    assert row["mor_ci_high"] == "" and float(row["mor_ci_low"]) > 1e5
    assert "(95 % >=" in capsys.readouterr().out


# F4 ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, want", [
    ("tumor_3_beta_0.02.png", math.log(20) / 0.02),
    ("armor2_000123.png", None),
    ("frame_mor_1e3.png", 1000.0),
    ("street_mor_150.png", 150.0),
    ("mor150/a.png", 150.0),
    ("x_beta_2e-2.png", math.log(20) / 0.02),
    ("mor_0.png", None),
])
def test_truth_from_names_reads_tokens_and_exponents(name, want):
    from fogsim.estimate.batch import truth_from_names

    got = truth_from_names(name)
    assert (got is None) if want is None else got == pytest.approx(want)


# F5 ------------------------------------------------------------------------------------------

def test_truth_row_with_an_empty_or_null_value_is_no_truth(tmp_path):
    from fogsim.estimate.batch import read_truth

    p = tmp_path / "t.csv"
    p.write_text("file,mor_m\na.png,300\nb.png,\n")
    assert read_truth(p) == {"a.png": 300.0}
    j = tmp_path / "t.json"
    j.write_text(json.dumps([{"file": "a.png", "mor_m": 300}, {"file": "b.png", "mor_m": None}]))
    assert read_truth(j) == {"a.png": 300.0}
    j.write_text(json.dumps({"a.png": 300, "b.png": None}))
    assert read_truth(j) == {"a.png": 300.0}


def test_truth_row_with_conflicting_mor_and_beta_is_refused_naming_it(tmp_path):
    from fogsim.estimate.batch import read_truth

    p = tmp_path / "t.csv"
    p.write_text(f"file,mor_m,beta\na.png,150,{math.log(20) / 150!r}\nb.png,300,0.5\n")
    with pytest.raises(FogsimInputError, match=r"record 2: conflicting truth") as ei:
        read_truth(p)
    assert "\n" not in str(ei.value)
    p.write_text(f"file,mor_m,beta\na.png,300,{math.log(20) / 300!r}\n")
    assert read_truth(p)["a.png"] == pytest.approx(300.0)


def test_folder_run_with_an_absent_truth_cell_runs(tmp_path):
    from fogsim.estimate.batch import estimate_folder
    from fogsim.io.images import write_image

    v = street(1, 128, 64)
    (tmp_path / "img").mkdir()
    for n in ("a", "b"):
        write_image(tmp_path / "img" / f"{n}.png", v.rgb_srgb)
    (tmp_path / "t.csv").write_text("file,mor_m\na.png,300\nb.png,\n")
    rows = estimate_folder(tmp_path / "img", truth=tmp_path / "t.csv", progress=False)
    by = {r["file"]: r for r in rows}
    assert by["a.png"]["true_mor_m"] == 300.0 and by["b.png"]["true_mor_m"] == ""


# F6 ------------------------------------------------------------------------------------------

def test_ranking_page_url_encodes_sources_and_skips_failed_loads(tmp_path, monkeypatch):
    from fogsim.estimate import ranking
    from fogsim.io.images import write_image

    img = np.full((4, 4, 3), 128, np.uint8)
    names = ["fog #1.png", "50%.png", "a?b.png"]
    for n in names:
        write_image(tmp_path / n, img)
    calls = []
    import fogsim.io.atomic as atomic

    real = atomic.atomic_write_text
    monkeypatch.setattr(atomic, "atomic_write_text", lambda p, t: calls.append(p) or real(p, t))
    page = ranking.write_ranking_page([tmp_path / n for n in names], tmp_path / "page", n_pairs=3)
    assert calls and Path(calls[-1]) == page
    tr = ranking.read_trials(page)
    for im in tr["images"]:
        u = urllib.parse.urlsplit(urllib.parse.urljoin(page.as_uri(), im["src"]))
        assert not u.query and not u.fragment
        assert Path(urllib.parse.unquote(u.path)).is_file()
        assert (page.parent / urllib.parse.unquote(im["src"])).is_file()
    html = page.read_text()
    # a failed load no longer settles the trial as if it had loaded: it is recorded as skipped
    assert "L.onerror = R.onerror = loaded" not in html
    assert re.search(r'choice: "skipped"', html)
    # ... and read_judgements leaves those records out
    (tmp_path / "j.json").write_text(json.dumps([
        {"trial": 0, "left": "a", "right": "b", "choice": "skipped", "rt_ms": 0},
        {"trial": 1, "left": "a", "right": "b", "choice": "left", "rt_ms": 5}]))
    got = ranking.read_judgements(tmp_path / "j.json")
    assert [j["choice"] for j in got] == ["left"]


# F7 ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from fogsim.io.images import write_image, write_npy

    d = tmp_path_factory.mktemp("f7")
    foggy, v = _physical(1, 128, 0.03)
    write_image(d / "f8.png", foggy)
    write_image(d / "f16.png", foggy.astype(np.uint16) * 257)
    write_image(d / "c16.png", v.rgb_srgb.astype(np.uint16) * 257)
    write_image(d / "grey.png", foggy.mean(axis=2).round().astype(np.uint8))
    write_npy(d / "d.npy", v.distance_m)
    k = v.intrinsics
    (d / "cam.json").write_text(json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
    return d


def test_directional_reports_fade_for_16_bit_input_too(files, capsys):
    from fogsim.cli.main import main

    for f in ("f8.png", "f16.png"):
        assert main(["estimate", str(files / f), "--clear", str(files / "c16.png"), "--depth",
                     str(files / "d.npy"), "--depth-kind", "distance", "--camera",
                     str(files / "cam.json"), "--method", "directional", "--no-wide-angle",
                     "--ci", "none", "--json"]) == 0
        assert json.loads(capsys.readouterr().out).get("fade_density") is not None, f


def test_defog_accepts_a_grey_image_and_warns_about_unused_intrinsics(files, tmp_path, capsys):
    from fogsim.cli.main import main

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        rc = main(["defog", str(files / "grey.png"), "--depth", str(files / "d.npy"),
                   "--depth-kind", "distance", "--intrinsics", "100,100,64,32", "--ci", "none",
                   "-o", str(tmp_path / "out")])
    assert rc == 0 and (tmp_path / "out" / "grey_clear.png").is_file()
    said = capsys.readouterr().err + " ".join(str(x.message) for x in w)
    assert "--intrinsics has no effect" in said


def test_defog_and_translate_refuse_mor_below_1_m_alike(files, tmp_path, capsys):
    from fogsim.cli.main import main

    msgs = []
    for argv in (["defog", str(files / "f8.png"), "--depth", str(files / "d.npy"), "--depth-kind",
                  "distance", "--mor-out", "1e-9", "-o", str(tmp_path / "o")],
                 ["translate", str(files / "f8.png"), "--mor", "1e-9", "-o", str(tmp_path / "t.png")]):
        with pytest.raises(SystemExit) as ei:
            main(argv)
        assert ei.value.code == 2
        msgs.append(re.search(r"must be >= .*", capsys.readouterr().err).group(0))
    assert msgs[0].split(" (see")[0] == msgs[1].split(" (see")[0] == \
        "must be >= 1 m (no fog is that dense), got 1e-9"


# plot ----------------------------------------------------------------------------------------

def test_batch_plot_has_no_minor_log_labels(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fogsim.estimate import batch

    rows = [{"true_mor_m": t, "mor_m": t * 1.05, "mor_ci_low": t * 0.9, "mor_ci_high": t * 1.2}
            for t in (250.0, 300.0, 350.0, 420.0)]
    seen = {}
    real_close = plt.close

    def keep(fig):
        ax = fig.axes[0]
        fig.canvas.draw()
        seen["minor"] = [t.get_text() for t in ax.xaxis.get_minorticklabels() if t.get_text()]
        seen["major"] = [t.get_text() for t in ax.xaxis.get_majorticklabels() if t.get_text()]
        real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    batch.plot_mor(rows, tmp_path / "m.png")
    assert seen["minor"] == []
    assert seen["major"] and all("10^" not in s and "times" not in s for s in seen["major"])


def test_truth_columns_rounded_as_printed_agree(tmp_path):
    from fogsim.estimate.batch import read_truth

    p = tmp_path / "truth.csv"
    p.write_text("file,mor_m,beta_per_m\na.png,150,0.01997\nb.png,300,0.01\n")
    assert read_truth(p) == {"a.png": 150.0, "b.png": 300.0}  # the MOR column, as stated
