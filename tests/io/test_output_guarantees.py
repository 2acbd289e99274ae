"""The output guarantees of fogsim.io.atomic: atomic, all-or-nothing, umask, special files,
inputs never overwritten, colliding names refused, stale temporaries cleaned."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fogsim.errors import FogsimInputError
from fogsim.io.atomic import (all_or_nothing, atomic_path, atomic_write_text, check_output_path,
                              remove_stale_temporaries)
from fogsim.io.images import write_image, write_npy


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_plain_write_is_atomic_and_leaves_no_temporary(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "hello")
    assert listing(tmp_path) == ["a.txt"]
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "b.txt") as tmp:
            tmp.write_text("partial")
            raise RuntimeError("writer died")
    assert listing(tmp_path) == ["a.txt"]


def test_transaction_defers_every_rename_to_the_end(tmp_path):
    with all_or_nothing():
        write_image(tmp_path / "x.png", np.zeros((4, 4), np.uint8))
        assert not (tmp_path / "x.png").exists()  # not yet visible
        write_npy(tmp_path / "sub" / "y.npy", np.ones(3))
    assert listing(tmp_path) == ["sub", "sub/y.npy", "x.png"]


def test_a_late_failure_leaves_nothing_not_even_new_folders(tmp_path):
    (tmp_path / "keep.txt").write_text("old")
    with pytest.raises(ValueError):
        with all_or_nothing():
            write_image(tmp_path / "new" / "deep" / "x.png", np.zeros((4, 4), np.uint8))
            atomic_write_text(tmp_path / "keep.txt", "new")
            raise ValueError("second density failed")
    assert listing(tmp_path) == ["keep.txt"]
    assert (tmp_path / "keep.txt").read_text() == "old"


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with all_or_nothing():
            write_image(tmp_path / "b.png", np.zeros((2, 2), np.uint8))
    finally:
        os.umask(old)
    for n in ("a.txt", "b.png"):
        assert stat.S_IMODE((tmp_path / n).stat().st_mode) == mode


def test_dev_null_stays_a_device():
    before = os.stat(os.devnull)
    with all_or_nothing():
        write_image(os.devnull, np.zeros((2, 2), np.uint8))  # suffix-less: default PNG encoder
    after = os.stat(os.devnull)
    assert stat.S_ISCHR(after.st_mode) and after.st_ino == before.st_ino


def test_fifo_receives_the_bytes(tmp_path):
    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    got = {}

    def reader():
        with open(fifo, "rb") as f:
            got["data"] = f.read()

    th = threading.Thread(target=reader)
    th.start()
    atomic_write_text(fifo, "through the pipe")
    th.join(10)
    assert got["data"] == b"through the pipe"
    assert stat.S_ISFIFO(fifo.stat().st_mode)


def test_an_input_is_never_an_output(tmp_path):
    src = tmp_path / "in.png"
    write_image(src, np.full((3, 3), 7, np.uint8))
    data = src.read_bytes()
    link = tmp_path / "alias.png"
    link.symlink_to(src)
    hard = tmp_path / "hard.png"
    os.link(src, hard)
    for target in (src, tmp_path / "." / "in.png", link, hard):
        with pytest.raises(FogsimInputError, match="input"):
            with all_or_nothing([(src, "input image")]):
                write_image(target, np.zeros((3, 3), np.uint8))
        assert src.read_bytes() == data


def test_two_outputs_with_one_name_are_refused_before_any_is_written(tmp_path):
    with pytest.raises(FogsimInputError, match="collide"):
        with all_or_nothing():
            check_output_path(tmp_path / "f_150.png", "-o")
            check_output_path(tmp_path / "sub" / ".." / "f_150.png", "-o")
    with pytest.raises(FogsimInputError, match="collide"):
        with all_or_nothing():
            write_image(tmp_path / "g.png", np.zeros((2, 2), np.uint8))
            write_image(tmp_path / "g.png", np.ones((2, 2), np.uint8))
    assert listing(tmp_path) == []


@pytest.mark.parametrize("bad", [".", "..", ""])
def test_folder_names_are_not_outputs(tmp_path, bad, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FogsimInputError, match="folder"):
        check_output_path(bad, "-o")
    (tmp_path / "d").mkdir()
    with pytest.raises(FogsimInputError, match="folder"):
        check_output_path(tmp_path / "d", "-o")
    with pytest.raises(FogsimInputError, match="folder"):
        atomic_write_text(tmp_path / "d", "x")


def test_a_file_in_the_way_of_the_folder(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(FogsimInputError, match="not a folder"):
        check_output_path(tmp_path / "f" / "x.png", "-o")
    with pytest.raises(FogsimInputError):
        atomic_write_text(tmp_path / "f" / "x.png", "x")


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(["a.png", "b.png", "s/a.png", "s/../a.png", "./b.png"]),
                min_size=1, max_size=5))
def test_all_or_nothing_property(tmp_path_factory, names):
    """Whatever the names: either every distinct file is written, or nothing is."""
    root = tmp_path_factory.mktemp("aon")
    distinct = {os.path.realpath(root / n) for n in names}
    try:
        with all_or_nothing():
            for n in names:
                atomic_write_text(root / n, n)
        ok = True
    except FogsimInputError:
        ok = False
    files = [p for p in root.rglob("*") if p.is_file()]
    assert ok == (len(distinct) == len(names))
    assert len(files) == (len(distinct) if ok else 0)


def test_stale_temporaries_of_dead_processes_are_removed_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    from fogsim.io.atomic import _HOST

    stale = tmp_path / "a" / f".x.png.fogsim-{_HOST}-{dead}-abc123.tmp.png"
    live = tmp_path / f".y.png.fogsim-{_HOST}-{os.getpid()}-def456.tmp.png"
    other = tmp_path / ".z.png.fogsim-otherhost-1-zz.tmp.png"
    unrelated = tmp_path / ".hidden.tmp.png"
    for p in (stale, live, other, unrelated):
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
    removed = remove_stale_temporaries(tmp_path)
    assert removed == [stale]
    assert live.exists() and other.exists() and unrelated.exists()
    os.utime(other, (0, 0))  # another node's file, days old
    assert remove_stale_temporaries(tmp_path) == [other]


def test_a_zombie_writers_temporaries_are_stale(tmp_path):
    """A writer killed but not yet reaped (a zombie: SIGKILLed cluster workers whose parent died in
    a container whose init does not reap) still answers kill(pid, 0); its files are stale."""
    import signal
    import time

    from fogsim.io.atomic import _HOST, _pid_alive

    if not Path("/proc/self/stat").exists():
        pytest.skip("needs Linux /proc to see a zombie's state")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        tmp = tmp_path / f".f.png.fogsim-{_HOST}-{child.pid}-q1.tmp.png"
        tmp.write_bytes(b"x")
        assert _pid_alive(child.pid) and remove_stale_temporaries(tmp_path) == []  # running: kept
        os.kill(child.pid, signal.SIGKILL)
        deadline = time.time() + 10  # not waited for: a zombie until reaped below
        while time.time() < deadline and "Z" not in Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1][:3]:
            time.sleep(0.01)
        os.kill(child.pid, 0)  # the zombie still answers
        assert not _pid_alive(child.pid)
        assert remove_stale_temporaries(tmp_path) == [tmp]
    finally:
        child.kill()
        child.wait()


def test_temporary_names_are_recognised(tmp_path):
    """The writer's temporary names match what the cleaner looks for."""
    seen = {}
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "frame_0001.png") as tmp:
            seen["name"] = tmp.name
            raise RuntimeError
    from fogsim.io.atomic import _TMP_RE

    assert _TMP_RE.match(seen["name"]) and seen["name"].endswith(".png")
