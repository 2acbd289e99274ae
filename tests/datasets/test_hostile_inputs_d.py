"""Dataset runs: a list file that is not UTF-8 is one line naming it (exit 2); the warnings of a
frame are one line naming the frame, whatever the number of worker processes."""

from __future__ import annotations

import warnings

import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.datasets.engine import run_tasks
from fogsim.errors import FogsimInputError

from .test_cityscapes_dataset import make_tree


# -- 2: --list that is not UTF-8 ---------------------------------------------------------------

def test_non_utf8_list_file_is_one_line_exit_2(tmp_path, capsys):
    root = make_tree(tmp_path / "cs")
    lst = tmp_path / "l.txt"
    lst.write_bytes(b"leftImg8bit/train/aachen/aachen_000000_000019_leftImg8bit.png\n"
                    b"leftImg8bit/train/aachen/\xff\xfe_leftImg8bit.png\n")
    rc = fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "o"), "--beta", "0.01",
                      "--list", str(lst), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("fogsim cityscapes: error: --list ")
    assert f"{lst}:2" in err[0] and "UTF-8" in err[0] and "internal" not in err[0], err
    assert not (tmp_path / "o").exists()


def test_utf8_list_with_bom_and_crlf_is_read(tmp_path):
    from fogsim.datasets.cityscapes import discover_frames

    root = make_tree(tmp_path / "cs")
    lst = tmp_path / "l.txt"
    lst.write_bytes(b"\xef\xbb\xbfleftImg8bit/val/bonn/bonn_000000_000019_leftImg8bit.png\r\n")
    assert [f.frame_id for f in discover_frames(root, ("val",), lst)] == ["bonn_000000_000019"]
    lst.write_bytes(b"\x80")
    with pytest.raises(FogsimInputError, match=r"l\.txt:1: not UTF-8"):
        discover_frames(root, ("val",), lst)


# -- 4: warnings of frames, one process or several ---------------------------------------------

@pytest.mark.parametrize("workers", ["1", "2"])
def test_frame_warnings_are_one_line_naming_the_frame(tmp_path, capfd, workers):
    """Regression: with --workers 2 the workers printed Python's raw ``file.py:268: UserWarning:``
    and the source line; with either count, no line named the frame."""
    root = make_tree(tmp_path / "cs")
    rc = fogsim_main(["cityscapes", str(root), "-o", str(tmp_path / "o"), "--beta", "0.01",
                      "--split", "train", "--workers", workers, "--no-progress"])
    err = [x for x in capfd.readouterr().err.splitlines() if x.strip()]  # the workers' too
    assert rc == 0, err
    assert err, "the tiny frames warn (depth completion: no visible segment)"
    for line in err:
        assert line.startswith("fogsim cityscapes: warning: train/aachen/aachen_00000"), err
        assert ".py:" not in line and "UserWarning" not in line, err
    named = {line.split(": ")[2] for line in err}
    assert named == {"train/aachen/aachen_000000_000019", "train/aachen/aachen_000001_000019"}, err


class _OwnWarning(UserWarning):
    pass


def _warns(task: dict) -> dict:
    warnings.warn(f"odd  input\n{task['frame']}", _OwnWarning, stacklevel=1)
    warnings.warn(f"odd  input\n{task['frame']}", _OwnWarning, stacklevel=1)  # said once
    if task["frame"] == "b":
        raise FogsimInputError("b: broken")
    return {"frame": task["frame"]}


def test_run_tasks_shows_each_frames_warnings_once_with_their_category():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recs = run_tasks(_warns, [{"frame": "a"}, {"frame": "b"}], workers=1, progress=False)
    assert [r["status"] for r in recs] == ["ok", "failed"]  # a failed frame's warnings too
    assert [(w.category, str(w.message)) for w in caught] == [
        (_OwnWarning, "a: odd input a"), (_OwnWarning, "b: odd input b")]
    assert recs[0]["raised_warnings"] == [{"category": f"{__name__}._OwnWarning",
                                           "message": "odd input a"}]


@pytest.mark.parametrize("argv", [["cityscapes", "ROOT"], ["folders", "IMAGES", "DEPTH"],
                                  ["render", "--scenes", "1"]])
def test_an_empty_output_root_is_refused(tmp_path, capsys, monkeypatch, argv):
    # -o '' ran the whole dataset into the current folder
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        fogsim_main([*argv, "-o", "", "--beta", "0.01"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "-o must name the output folder" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
