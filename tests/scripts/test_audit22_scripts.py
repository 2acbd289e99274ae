"""Audit 22, scripts/ and bench/: output paths checked before any work, render caches written
atomically (an unreadable entry is rendered again), --quick keeps explicit options, a training
time budget marks its run truncated, the benches parse their arguments."""

from __future__ import annotations

import argparse
import json
import types
import warnings

import numpy as np
import pytest

from tests.conftest import REPO, load_script


def _load_bench(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _exit_code(fn, *args) -> int:
    with pytest.raises(SystemExit) as exc:
        fn(*args)
    return exc.value.code


# -- train_fog_regressor: --out must be a .npz (the record beside it must not overwrite it) -----

def test_regressor_refuses_an_out_that_is_not_npz_before_training(tmp_path, capsys):
    pytest.importorskip("torch")
    mod = load_script("train_fog_regressor")
    out = tmp_path / "w.json"
    assert _exit_code(mod.main, ["--quick", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and ".npz" in err and "data:" not in err
    assert not out.exists()


def test_regressor_refuses_an_out_under_a_file_before_training(tmp_path, capsys):
    mod = load_script("train_fog_regressor")
    (tmp_path / "afile").write_text("x")
    assert _exit_code(mod.main, ["--quick", "--out", str(tmp_path / "afile" / "w.npz")]) == 2
    assert "is a file" in capsys.readouterr().err


def test_regressor_save_never_writes_weights_and_record_to_one_path(tmp_path):
    mod = load_script("train_fog_regressor")
    from fogsim.errors import FogsimInputError

    with pytest.raises(FogsimInputError, match=r"\.npz"):
        mod.save(None, tmp_path / "w.json", {})
    assert not (tmp_path / "w.json").exists()


# -- train_fog_translator: the time budget, --out checked before any work -------------------

def test_translator_max_minutes_defaults_to_no_limit():
    mod = load_script("train_fog_translator")
    assert mod.build_parser().parse_args([]).max_minutes == 0


def test_translator_budget_marks_the_run_truncated(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    mod = load_script("train_fog_translator")
    clock = iter(range(0, 10**6, 30))  # every reading of the clock is 30 s later: no real timing
    monkeypatch.setattr(mod, "time", types.SimpleNamespace(perf_counter=lambda: float(next(clock))))
    lines: list[str] = []
    res = mod.main(["--quick", "--model", "structured", "--steps", "50", "--max-minutes", "1",
                    "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "w")], log=lines.append)
    info = res["training"]["structured"]
    assert info["truncated"] is True and 0 < info["steps"] < 50 and info["steps_requested"] == 50
    assert mod.exit_status(res) == mod.EXIT_TRUNCATED != 0
    assert any("TRUNCATED" in s for s in lines)
    meta = json.loads(str(np.load(tmp_path / "w" / "translator_structured.npz")["__meta__"]))
    assert meta["truncated"] is True


def test_translator_full_run_is_not_truncated(tmp_path):
    pytest.importorskip("torch")
    mod = load_script("train_fog_translator")
    res = mod.main(["--quick", "--model", "structured", "--cache", str(tmp_path / "cache")],
                   log=lambda *_: None)
    assert res["training"]["structured"]["truncated"] is False and mod.exit_status(res) == 0


def test_translator_refuses_an_out_that_is_a_file(tmp_path, capsys):
    mod = load_script("train_fog_translator")
    (tmp_path / "afile").write_text("x")
    assert _exit_code(mod.main, ["--quick", "--out", str(tmp_path / "afile"), "--cache",
                                 str(tmp_path / "cache")]) == 2
    assert "is a file" in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()  # refused before any data


def test_translator_cache_entry_unreadable_is_made_again(tmp_path):
    mod = load_script("train_fog_translator")
    cache = tmp_path / "c"
    cache.mkdir()
    first = mod.raycast_views([1000], (16, 8), cache, jitter=False, tag="t")[0]
    f = cache / "rc_t_s1000_16x8.npz"
    f.write_bytes(f.read_bytes()[:40])  # truncated, as a killed in-place write left it
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = mod.raycast_views([1000], (16, 8), cache, jitter=False, tag="t")[0]
    assert np.array_equal(again["clear"], first["clear"])
    with np.load(f) as z:  # rewritten whole
        assert np.array_equal(z["clear"], first["clear"])
    assert [p.name for p in cache.iterdir()] == [f.name]  # no temporary left


# -- koschmieder_study / defog_study: atomic cache entries, unreadable ones rendered again ----

@pytest.mark.parametrize("script", ["koschmieder_study", "defog_study"])
def test_cache_entry_roundtrip_and_unreadable_entry(script, tmp_path):
    mod = load_script(script)
    p = tmp_path / "fog_s0_day_mor100_16x8_spp4.npz"
    assert mod.read_entry(p, ("radiance",)) is None  # absent: no warning
    mod.write_entry(p, radiance=np.arange(6.0), variant=np.array("scalar_rgb"))
    z = mod.read_entry(p, ("radiance",))
    assert np.array_equal(z["radiance"], np.arange(6.0)) and z["variant"] == "scalar_rgb"
    assert [q.name for q in tmp_path.iterdir()] == [p.name]  # the temporary was renamed
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.warns(RuntimeWarning, match="unreadable render cache entry"):
        assert mod.read_entry(p, ("radiance",)) is None
    np.savez_compressed(p, radiance=np.zeros(2))  # an entry older than the variant record
    assert mod.read_entry(p, ("radiance",))["variant"] is None


@pytest.mark.parametrize("script", ["koschmieder_study", "defog_study"])
def test_mixed_variants_warn(script, tmp_path):
    mod = load_script(script)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mod.warn_mixed_variants({"scalar_rgb", None}, tmp_path)  # unrecorded: no mismatch
    with pytest.warns(RuntimeWarning, match="llvm_ad_rgb, scalar_rgb"):
        mod.warn_mixed_variants({"scalar_rgb", "llvm_ad_rgb"}, tmp_path)


def test_koschmieder_rerenders_a_truncated_entry(tmp_path, monkeypatch):
    """The finding's reproducer, with the smallest render (scalar variant, 8x4 at 1 spp)."""
    pytest.importorskip("mitsuba")
    monkeypatch.setenv("FOGSIM_MITSUBA_VARIANT", "scalar_rgb")
    mod = load_script("koschmieder_study")
    args = argparse.Namespace(size=(8, 4), spp=1, scenes=1, lighting=["day"], mor=[100.0],
                              cache=str(tmp_path / "kc"))
    first = mod.render_views(args)[0]
    fk = tmp_path / "kc" / "fog_s0_day_mor100_8x4_spp1.npz"
    fk.write_bytes(fk.read_bytes()[: fk.stat().st_size // 2])
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = mod.render_views(args)[0]
    assert np.array_equal(again["truth"], first["truth"])  # deterministic for its seed
    assert again["variants"] == ["scalar_rgb"]
    with np.load(fk) as z:
        assert str(z["variant"]) == "scalar_rgb" and np.array_equal(z["radiance"], first["truth"])


def test_defog_study_has_a_cache_option(tmp_path):
    mod = load_script("defog_study")
    assert mod.build_parser().parse_args([]).cache == mod.CACHE
    assert mod.build_parser().parse_args(["--cache", str(tmp_path)]).cache == tmp_path


# -- output paths in a missing folder / under a file ------------------------------------------

def test_fit_fade_models_checks_outputs_before_work(tmp_path, capsys):
    mod = load_script("fit_fade_models")
    (tmp_path / "afile").write_text("x")
    assert _exit_code(mod.main, ["--train", "1", "--test", "1", "--size", "16x8",
                                 "--write", str(tmp_path / "afile" / "m.py")]) == 2
    err = capsys.readouterr().err
    assert "--write" in err and "is a file" in err
    same = str(tmp_path / "x.py")
    assert _exit_code(mod.main, ["--write", same, "--json", same]) == 2


def test_fit_fade_models_writes_into_a_missing_folder_without_cityscapes(tmp_path, monkeypatch):
    mod = load_script("fit_fade_models")
    # stands in for the real frame's result (../shared/data): it is printed, never stored
    monkeypatch.setattr(mod, "evaluate_cityscapes", lambda models: {"density": [0.1, 0.2], "spearman": 1.0})
    py, js = tmp_path / "no" / "m.py", tmp_path / "nodir" / "sub" / "m.json"
    assert mod.main(["--train", "1", "--test", "1", "--size", "48x24", "--write", str(py),
                     "--json", str(js)]) == 0
    assert "FOGFREE_MEAN" in py.read_text()
    rec = json.loads(js.read_text())
    assert set(rec) == {"recipe", "held_out"}


def test_lidar_validation_checks_and_creates_output_folders(tmp_path, capsys):
    mod = load_script("lidar_validation")
    (tmp_path / "afile").write_text("x")
    assert _exit_code(mod.main, ["--beams", "3", "--out", str(tmp_path / "afile" / "r.json")]) == 2
    assert "--out" in capsys.readouterr().err
    mod.clutter = lambda *a, **k: []  # the chamber part only: the fix is the output path
    out = tmp_path / "nodir" / "x" / "results.json"
    assert mod.main(["--beams", "3", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["chamber"]


# -- --quick keeps explicit options -----------------------------------------------------------

def test_study_augmentation_quick_keeps_explicit_options():
    mod = load_script("study_augmentation")
    a = mod.parse_args(["--quick", "--steps", "5", "--seeds", "1", "--size", "32x16"])
    assert (a.steps, a.seeds, a.size) == (5, 1, (32, 16))
    assert (a.batch, a.spp, a.test_mor) == (8, 4, [150.0])  # the rest from --quick
    q = mod.parse_args(["--quick"])
    assert (q.steps, q.seeds, q.size, q.test_scenes) == (60, 2, (64, 32), 1)
    d = mod.parse_args([])
    assert (d.steps, d.seeds, d.size) == (600, 3, (128, 64))


def test_translator_quick_keeps_explicit_steps(tmp_path):
    pytest.importorskip("torch")
    mod = load_script("train_fog_translator")
    res = mod.main(["--quick", "--model", "structured", "--steps", "5", "--cache", str(tmp_path)],
                   log=lambda *_: None)
    assert len(res["losses"]["structured"]) == 5  # --quick alone: 3 steps
    assert res["data_recipe"]["size"] == [32, 16]  # the rest from --quick


def test_regressor_quick_keeps_explicit_options(capsys):
    mod = load_script("train_fog_regressor")
    # an explicit --batch survives --quick (and is validated): refused before any work
    assert _exit_code(mod.main, ["--quick", "--batch", "0"]) == 2
    assert "--batch must be >= 1" in capsys.readouterr().err


# -- benches: --help and --rounds --------------------------------------------------------------

@pytest.mark.parametrize("name,rounds", [("bench_lidar", 15), ("bench_view", 21)])
def test_benches_parse_arguments(name, rounds, capsys):
    mod = _load_bench(name)
    assert _exit_code(mod.main, ["--help"]) == 0  # before any work: no benchmark, no server
    assert "--rounds" in capsys.readouterr().out
    assert mod.parse_args([]).rounds == rounds
    assert mod.parse_args(["--rounds", "3"]).rounds == 3
    assert _exit_code(mod.parse_args, ["--rounds", "0"]) == 2
