"""Exit codes and one-line errors of the CLI: OSError, internal errors, broken pipes, signals."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fogsim.cli.compose_cmd as compose_cmd
import fogsim.io.atomic as atomic
from fogsim.cli.main import main as fogsim_main
from fogsim.io.images import write_image


def _clear_and_t(tmp_path: Path):
    rgb = tmp_path / "clear.png"
    t = tmp_path / "t.png"
    write_image(rgb, np.random.default_rng(0).integers(0, 256, (32, 48, 3), dtype=np.uint8))
    write_image(t, np.full((32, 48), 128, np.uint8))
    return rgb, t


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_internal_error_is_one_line_rc1_and_debug_shows_the_traceback(tmp_path, capsys, monkeypatch):
    def boom(args):
        raise ZeroDivisionError("division by zero in a kernel")

    monkeypatch.setattr(compose_cmd, "run", boom)
    rgb, t = _clear_and_t(tmp_path)
    argv = ["compose", str(rgb), str(t), "-o", str(tmp_path / "f.png")]
    assert fogsim_main(argv) == 1
    line = _one_line(capsys)
    assert "internal error: ZeroDivisionError" in line and "--debug" in line
    assert fogsim_main(argv + ["--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "boom" in err
    assert fogsim_main(["--debug"] + argv) == 1
    assert "Traceback" in capsys.readouterr().err


def test_full_disk_is_one_line_rc2_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o" / "f.png"
    real_replace = os.replace

    def full(src, dst):
        # atomic.os is the os module itself: fail only the output's rename, so that
        # other writers in the process (numba's cache of a first-time compile, in a
        # fresh clone) still work
        if Path(dst).parent == out.parent:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real_replace(src, dst)

    rgb, t = _clear_and_t(tmp_path)
    monkeypatch.setattr(atomic.os, "replace", full)
    assert fogsim_main(["compose", str(rgb), str(t), "-o", str(out)]) == 2
    line = _one_line(capsys)
    assert "No space left on device" in line and "f.png" in line
    assert not out.exists() and not list(tmp_path.rglob("*.tmp*"))


@pytest.mark.parametrize("target", ["dir", ".", "file_parent"])
def test_output_that_cannot_be_a_file(tmp_path, capsys, monkeypatch, target):
    monkeypatch.chdir(tmp_path)
    rgb, t = _clear_and_t(tmp_path)
    (tmp_path / "dir").mkdir()
    (tmp_path / "afile").write_text("")
    out = {"dir": "dir", ".": ".", "file_parent": "afile/f.png"}[target]
    assert fogsim_main(["compose", str(rgb), str(t), "-o", out]) == 2
    line = _one_line(capsys)
    assert "f.png" in line or "folder" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "clear.png", "dir", "t.png"]


def test_broken_pipe_exits_quietly_with_141(tmp_path):
    rgb, t = _clear_and_t(tmp_path)
    r, w = os.pipe()
    os.close(r)  # nobody reads stdout
    p = subprocess.run([sys.executable, "-m", "fogsim", "compose", str(rgb), str(t), "-o",
                        str(tmp_path / "f.png")], stdout=w, stderr=subprocess.PIPE, text=True,
                       timeout=120)
    os.close(w)
    assert p.returncode == 141, p.stderr
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr


def test_every_command_takes_dash_o():
    from fogsim.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, sp in sub.choices.items():
        if name in ("lidar-power", "completion", "view"):
            continue  # writes only --plot / prints a script / serves pages, writes nothing
        opts = {o for a in sp._actions for o in a.option_strings}
        assert {"-o", "--output"} <= opts, name


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig, rc, word", [(signal.SIGTERM, 143, "terminated"),
                                           (signal.SIGHUP, 129, "hung up")])  # SIGHUP: left workers
def test_sigterm_stops_a_parallel_run_like_ctrl_c(tmp_path, sig, rc, word):
    """SIGTERM (and SIGHUP, a closed terminal): workers end, no output appears afterwards, the
    manifest is valid JSON lines, rc 143 (129); a resumed run then completes with nothing lost."""
    imgs, deps = tmp_path / "img", tmp_path / "dep"
    rng = np.random.default_rng(0)
    n = 24
    for i in range(n):
        write_image(imgs / f"{i:03d}.png", rng.integers(0, 256, (384, 768, 3), dtype=np.uint8))
        deps.mkdir(exist_ok=True)
        np.save(deps / f"{i:03d}.npy", np.full((384, 768), 50.0))
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "fogsim", "folders", str(imgs), str(deps), "-o", str(out),
            "--mor", "300", "150", "80", "--depth-kind", "distance", "--mode", "reference",
            "--refine", "guided", "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    manifest = out / "manifest.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (manifest.exists() and manifest.read_text().count("\n") >= 1):
        time.sleep(0.05)
    workers = _children(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == rc, err
    assert word in err and "Traceback" not in err
    time.sleep(0.5)
    assert not [w for w in workers if _alive(w)], "workers outlived the run"
    snapshot = sorted(str(p) for p in out.rglob("*"))
    time.sleep(1.0)
    assert sorted(str(p) for p in out.rglob("*")) == snapshot, "files appeared after the run ended"
    lines = [json.loads(x) for x in manifest.read_text().splitlines() if x.strip()]
    done = {r["frame"] for r in lines if r["status"] == "ok"}
    assert 0 < len(done) < n
    pngs = {str(p.relative_to(out)) for p in out.rglob("*.png")}
    # every recorded frame has all its outputs; a frame a worker finished at the instant of the
    # signal may have them without its record yet (complete, never partial): resume redoes it
    assert {f"mor_{m}/{f}.png" for f in done for m in ("300", "150", "80")} <= pngs
    on_disk = {p.split("/")[1][:-4] for p in pngs}
    assert pngs == {f"mor_{m}/{f}.png" for f in on_disk for m in ("300", "150", "80")}
    p2 = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert p2.returncode == 0, p2.stderr
    s = json.loads(p2.stdout.strip().splitlines()[-1])
    assert s["skipped"] == len(done) and s["done"] == n - len(done)  # unrecorded frames redone
    assert not list(out.rglob("*.tmp*"))


@pytest.mark.parametrize("argv, want", [
    (["--iso", "1e308"], "--iso 1e+308: expected a finite ISO in (0, 1e+08]"),        # was ZeroDivisionError
    (["--exposure-s", "1e308"], "--exposure-s 1e+308: expected a finite exposure time in (0, 1e+06] s"),  # was garbage
])
def test_library_errors_name_the_option_given(tmp_path, capsys, argv, want):
    # the library says iso=..., exposure_s=...: on the command line the option is named
    np.save(tmp_path / "lin.npy", np.full((8, 12, 3), 50.0))
    rc = fogsim_main(["capture", str(tmp_path / "lin.npy"), "-o", str(tmp_path / "c.png"), *argv])
    assert rc == 2
    assert _one_line(capsys) == f"fogsim capture: error: {want}"
    assert not (tmp_path / "c.png").exists()
