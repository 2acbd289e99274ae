"""scripts/train_fog_translator.py: the quick mode is deterministic; the unpaired mode runs."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import load_script


def _script():
    return load_script("train_fog_translator")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    pytest.importorskip("torch")
    return _script(), tmp_path_factory.mktemp("translator")


def test_quick_is_deterministic(setup):
    mod, tmp = setup
    args = ["--quick", "--cache", str(tmp / "cache"), "--model", "structured"]
    a = mod.main(args + ["--seed", "4", "--out", str(tmp / "a")], log=lambda *_: None)
    b = mod.main(args + ["--seed", "4", "--out", str(tmp / "b")], log=lambda *_: None)
    c = mod.main(args + ["--seed", "5"], log=lambda *_: None)
    la, lb, lc = a["losses"]["structured"], b["losses"]["structured"], c["losses"]["structured"]
    assert len(la) == 3 and all(np.isfinite(la))
    assert la == lb and la != lc
    za, zb = np.load(tmp / "a" / "translator_structured.npz"), np.load(tmp / "b" / "translator_structured.npz")
    assert all(np.array_equal(za[k], zb[k]) for k in za.files if k != "__meta__")


def test_unpaired_folder_runs_adversarial_and_cycle(setup):
    mod, tmp = setup
    from fogsim.io.images import write_image

    folder = tmp / "real"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        write_image(folder / f"r{i}.png", (rng.random((20, 40, 3)) * 255).astype(np.uint8))
    lines: list[str] = []
    res = mod.main(["--quick", "--cache", str(tmp / "cache"), "--unpaired", str(folder)],
                   log=lambda s: lines.append(str(s)))
    for kind in ("structured", "baseline"):
        assert len(res["losses"][kind]) == 3 and all(np.isfinite(res["losses"][kind]))
    assert any("cycle" in s and "adv" in s and s.startswith("structured") for s in lines)
    assert any("adv" in s and s.startswith("baseline") for s in lines)


def test_unpaired_empty_folder_is_one_line_error(setup, tmp_path):
    mod, tmp = setup
    from fogsim.errors import FogsimInputError

    with pytest.raises(FogsimInputError, match="no images"):
        mod.main(["--quick", "--cache", str(tmp / "cache"), "--unpaired", str(tmp_path)],
                 log=lambda *_: None)
