"""scripts/study_augmentation.py (docs/study_augmentation.md): the quick mode end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.conftest import load_script


def _script():
    return load_script("study_augmentation")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    for name in ("torch", "mitsuba", "albumentations", "matplotlib"):
        pytest.importorskip(name)
    mod = _script()
    tmp = tmp_path_factory.mktemp("study")
    args = ["--quick", "--out", str(tmp / "out"), "--cache", str(tmp / "cache")]
    assert mod.main(args) == 0
    first = json.loads((tmp / "out" / "results.json").read_text())
    return mod, tmp, args, first


def test_reduced_labels_merge_cityscapes_classes():
    mod = _script()
    from fogsim.scene import labels as L

    ids = np.array([[L.ROAD, L.WALL, L.TRAFFIC_SIGN, L.TERRAIN, L.BUS, L.UNLABELED, L.SKY, L.PERSON]],
                   np.uint8)
    names = list(mod.CLASSES)
    got = mod.reduced_labels(ids)[0].tolist()
    assert got == [names.index("road"), names.index("building"), names.index("pole+sign"),
                   names.index("vegetation"), names.index("vehicle"), 255, names.index("sky"),
                   names.index("person")]


def test_bad_arguments_exit_2():
    mod = _script()
    for bad in (["--bank", "4"], ["--size", "10x5"], ["--p-fog", "1.5"], ["--train-mor", "500", "100"]):
        with pytest.raises(SystemExit) as exc:
            mod.parse_args(bad)
        assert exc.value.code == 2


def test_quick_results_structure_and_ranges(quick):
    mod, tmp, _args, res = quick
    out = tmp / "out"
    for f in ("results.json", "table.md", "miou_vs_mor.png", "examples.png"):
        assert (out / f).stat().st_size > 0
    assert res["complete"] is True
    conds = set(mod.CONDITIONS)
    assert set(res["summary"]) == conds
    assert len(res["runs"]) == len(conds) * len(res["seeds"]) and len(res["seeds"]) >= 2
    mors = res["test_mor"]
    expected = {f"{li}/{c}" for li in mod.LIGHTINGS
                for c in ["clear_raycast", "clear", *(f"mor{m:g}" for m in mors)]}
    assert set(res["cells"]) == expected
    for r in res["runs"]:
        assert set(r["test"]) == expected
        for cell in r["test"].values():
            assert 0.0 <= cell["miou"] <= 1.0 and 0.0 <= cell["pixel_acc"] <= 1.0
            assert set(cell["class_iou"]) == set(mod.CLASSES)
            assert all(math.isnan(v) or 0.0 <= v <= 1.0 for v in cell["class_iou"].values())
            conf = np.asarray(cell["conf"])
            assert conf.shape == (len(mod.CLASSES), len(mod.CLASSES) + 1) and conf.sum() > 0
    for s in res["summary"].values():
        for c in expected:
            v = s["cells"][c]
            assert 0.0 <= v["mean"] <= 1.0 and v["std"] >= 0.0
            assert v["mean"] == pytest.approx(np.mean(v["per_seed"]), abs=1e-4)
    cur = res["cmada_curriculum"]
    assert cur["distribution"] == "Curriculum" and len(cur["stages"]) == 3
    cm = [r for r in res["runs"] if r["condition"] == "cmada"]
    assert all(len(r["curriculum"]["fogged_samples_per_stage"]) == 3 for r in cm)  # every stage trained
    nc = next(iter(res["noise_check"].values()))
    assert nc["spp"][1] == 4 * nc["spp"][0] and 0.0 <= nc["pixel_agreement"] <= 1.0
    assert "| clear |" in (out / "table.md").read_text()


def test_quick_clear_model_beats_chance_on_clear_frames(quick):
    _mod, _tmp, _args, res = quick
    chance = res["chance_miou"]["max"]
    assert 0.0 < chance < 0.5
    clear = [r for r in res["runs"] if r["condition"] == "clear"]
    for cell in ("day/clear_raycast", "night/clear_raycast", "day/clear", "night/clear"):
        scores = [r["test"][cell]["miou"] for r in clear]
        assert min(scores) > chance, (cell, scores, chance)
        assert np.mean(scores) > chance + 0.1, (cell, scores, chance)


def test_quick_resumes_from_the_cache(quick):
    mod, tmp, args, first = quick
    assert mod.main(args) == 0
    again = json.loads((tmp / "out" / "results.json").read_text())
    for a, b in zip(first["runs"], again["runs"]):
        assert (a["condition"], a["seed"], a["train_s"]) == (b["condition"], b["seed"], b["train_s"])
        assert {c: v["miou"] for c, v in a["test"].items()} == {c: v["miou"] for c, v in b["test"].items()}
