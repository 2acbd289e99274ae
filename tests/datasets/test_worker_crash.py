"""A worker process that dies (killed for memory, a crash in native code) fails only its frame, and
workers die with the coordinator (docs/scaling.md: failures are per frame)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from fogsim.datasets.engine import run_tasks

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _crash_on_bad(task: dict) -> dict:
    if task["frame"] in task.get("bad", ()):
        os.kill(os.getpid(), signal.SIGKILL)  # as the OOM killer does
    time.sleep(0.05)
    return {"frame": task["frame"], "pid": os.getpid()}


def test_a_dead_worker_fails_only_its_frame():
    # before: BrokenProcessPool ended the whole run as an internal error, 9 of 12 frames never ran
    tasks = [{"frame": f"f{i:02d}", "bad": ("f03", "f07")} for i in range(12)]
    seen: list[str] = []
    recs = run_tasks(_crash_on_bad, tasks, workers=2, progress=False, on_result=lambda r: seen.append(r["frame"]))
    by = {r["frame"]: r for r in recs}
    assert sorted(by) == [t["frame"] for t in tasks] == sorted(seen)  # every frame, once
    failed = sorted(f for f, r in by.items() if r.get("status") == "failed")
    assert failed == ["f03", "f07"]
    assert "worker process died" in by["f03"]["error"]
    assert all(by[f].get("status", "ok") == "ok" for f in by if f not in failed)


def test_a_dead_worker_with_one_frame_left_alone():
    recs = run_tasks(_crash_on_bad, [{"frame": "a", "bad": ("a",)}, {"frame": "b", "bad": ("a",)}],
                     workers=2, progress=False)
    assert {r["frame"]: r.get("status", "ok") for r in recs} == {"a": "failed", "b": "ok"}


def _sleep_long(task: dict) -> dict:
    Path(task["dir"], f"{os.getpid()}.pid").write_text("x")
    time.sleep(60)
    return {"frame": task["frame"]}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return True


def test_workers_die_with_a_killed_coordinator(tmp_path):
    # before: after kill -9 of the run, its workers went on (re-parented to init), wrote outputs
    # no manifest recorded and then blocked forever
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
        from fogsim.datasets.engine import run_tasks
        from tests.datasets.test_worker_crash import _sleep_long
        run_tasks(_sleep_long, [{{"frame": str(i), "dir": {str(tmp_path)!r}}} for i in range(4)],
                  workers=2, progress=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("*.pid"))) < 2:
            assert time.monotonic() < deadline, "the workers never started"
            assert proc.poll() is None, "the coordinator ended early"
            time.sleep(0.2)
        pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = [p for p in pids if _alive(p)]
        for p in left:
            os.kill(p, signal.SIGKILL)
        assert not left, f"workers {left} outlived the coordinator"
    finally:
        if proc.poll() is None:
            proc.kill()
