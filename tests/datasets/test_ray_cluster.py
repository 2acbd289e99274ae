"""A real two-node Ray cluster on this machine (head + node, separate temp dirs, started with
`ray start`): every dataset command with relative paths, compared with the local engine; a node
killed mid-run, then resumed; a node without a usable fogsim refused by the preflight.

Every Ray process the module starts is stopped at its end (found by its temp dir), never
`ray stop`, which would also stop the Ray instances of other runs on the machine.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from fogsim.io.images import write_image  # noqa: E402

from .test_cityscapes_dataset import make_tree  # noqa: E402

RAY = str(Path(sys.executable).with_name("ray"))
FOGSIM = [sys.executable, "-m", "fogsim"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(RAY_USAGE_STATS_ENABLED="0", PYTHONUNBUFFERED="1", **extra)
    return env


def _pids_using(marker: str) -> list[int]:
    """Processes whose command line names ``marker``, and all their descendants."""
    procs = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        procs[int(d.name)] = (ppid, cmd)
    found = {pid for pid, (_pp, cmd) in procs.items() if marker in cmd}
    grew = True
    while grew:
        kids = {pid for pid, (pp, _c) in procs.items() if pp in found} - found
        grew = bool(kids)
        found |= kids
    return sorted(found)


def _kill(marker: str, sig=signal.SIGKILL) -> list[int]:
    pids = _pids_using(marker)
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass
    return pids


class Cluster:
    def __init__(self) -> None:
        self.base = Path(tempfile.mkdtemp(prefix="fsray", dir="/tmp"))  # short: socket path limit
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.markers: list[str] = []

    def start_head(self) -> None:
        d = self._dir("head")
        subprocess.run([RAY, "start", "--head", f"--port={self.port}", "--num-cpus=1",
                        f"--temp-dir={d}", "--include-dashboard=false", "--disable-usage-stats"],
                       env=_env(), check=True, capture_output=True, timeout=120)

    def add_node(self, name: str, **env) -> str:
        d = self._dir(name)
        subprocess.run([RAY, "start", f"--address={self.address}", "--num-cpus=1", f"--temp-dir={d}",
                        "--disable-usage-stats"], env=_env(**env), check=True, capture_output=True,
                       timeout=120)
        self._wait_nodes()
        return d

    def _dir(self, name: str) -> str:
        d = str(self.base / name)
        os.makedirs(d, exist_ok=True)
        self.markers.append(d)
        return d

    def alive_nodes(self) -> int:
        code = ("import ray, json; ray.init(address=%r, logging_level='ERROR'); "
                "print('ALIVE_NODES=%%d' %% sum(n['Alive'] for n in ray.nodes()))" % self.address)
        p = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True,
                           timeout=120)
        # Ray may print its own warnings (lagging heartbeats on a busy machine) around the count
        counts = [ln.split("=", 1)[1] for ln in p.stdout.splitlines() if ln.startswith("ALIVE_NODES=")]
        if not counts:
            raise AssertionError(f"no node count from ray.nodes(): {p.stdout[-500:]!r} {p.stderr[-500:]!r}")
        return int(counts[-1])

    def _wait_nodes(self) -> None:
        want = len([m for m in self.markers if not m.endswith("/dead")])
        deadline = time.time() + 60
        while self.alive_nodes() < want and time.time() < deadline:
            time.sleep(0.5)

    def kill_node(self, marker: str) -> None:
        _kill(marker)
        self.markers.remove(marker)

    def stop(self) -> None:
        for m in list(self.markers):
            _kill(m, signal.SIGTERM)
        time.sleep(1.0)
        for m in list(self.markers):
            _kill(m)
        shutil.rmtree(self.base, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    c = Cluster()
    try:
        c.start_head()
        c.node = c.add_node("node")
        yield c
    finally:
        c.stop()
        left = [p for m in c.markers for p in _pids_using(m)]
        assert not left, f"Ray processes left running: {left}"


def _fogsim(args, cwd, **kw):
    return subprocess.run(FOGSIM + args, cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=kw.pop("timeout", 300), **kw)


def _digest(root: Path, pattern: str = "*") -> dict[str, str]:
    """md5 of every output file. A temporary file may remain only while its writer still runs (a
    straggler of a killed node that outlives the run, e.g. one its raylet had just started);
    a dead writer's temporaries must be gone (the run's sweeps)."""
    from fogsim.io.atomic import _HOST, _TMP_RE, _pid_alive

    out = {}
    for p in sorted(root.rglob(pattern)):
        if not p.is_file() or p.name == "manifest.jsonl":
            continue
        m = _TMP_RE.match(p.name)
        if m:
            assert m["host"] == _HOST and _pid_alive(int(m["pid"])), f"a dead writer's temporary file: {p}"
            continue
        out[str(p.relative_to(root))] = hashlib.md5(p.read_bytes()).hexdigest()
    return out


def _summary(p) -> dict:
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1, f"stdout must hold only the JSON summary, got {p.stdout!r}"
    return json.loads(lines[0])


def _nodes_used(manifest: Path) -> set[str]:
    recs = [json.loads(x) for x in manifest.read_text().splitlines() if x.strip()]
    return {r["worker"]["node"] for r in recs if r.get("worker")}


def test_cityscapes_on_two_nodes_with_relative_paths_matches_local(cluster, tmp_path):
    make_tree(tmp_path / "cs")
    base = ["cityscapes", "cs", "--beta", "0.01", "0.02", "--completion", "nearest", "--no-progress"]
    loc = _fogsim(base + ["-o", "local"], tmp_path)
    assert loc.returncode == 0, loc.stderr
    rp = _fogsim(base + ["-o", "rel/out", "--engine", "ray", "--ray-address", cluster.address], tmp_path)
    assert rp.returncode == 0, rp.stderr
    s = _summary(rp)
    assert (s["done"], s["failed"]) == (3, 0)
    assert _digest(tmp_path / "local", "*.png") == _digest(tmp_path / "rel/out", "*.png")
    assert len(_nodes_used(tmp_path / "rel/out/manifest.jsonl")) == 2


def test_folders_via_ray_address_env_matches_local(cluster, tmp_path):
    rng = np.random.default_rng(3)
    for i in range(4):
        write_image(tmp_path / "img" / f"{i}.png", rng.integers(0, 256, (24, 40, 3), dtype=np.uint8))
        (tmp_path / "dep").mkdir(exist_ok=True)
        np.save(tmp_path / "dep" / f"{i}.npy", np.full((24, 40), 20.0 + i))
    base = ["folders", "img", "dep", "--mor", "100", "--depth-kind", "distance", "--no-progress"]
    loc = _fogsim(base + ["-o", "local"], tmp_path)
    assert loc.returncode == 0, loc.stderr
    env = _env(RAY_ADDRESS=cluster.address)
    rp = subprocess.run(FOGSIM + base + ["-o", "viaenv", "--engine", "ray"], cwd=tmp_path, env=env,
                        capture_output=True, text=True, timeout=300)
    assert rp.returncode == 0, rp.stderr
    assert _summary(rp)["done"] == 4
    assert _digest(tmp_path / "local") == _digest(tmp_path / "viaenv")


def test_render_on_the_cluster_matches_local(cluster, tmp_path):
    pytest.importorskip("mitsuba")
    base = ["render", "--scenes", "2", "--mor", "150", "--size", "32x16", "--spp", "4", "--no-progress"]
    loc = _fogsim(base + ["-o", "local"], tmp_path)
    assert loc.returncode == 0, loc.stderr
    rp = _fogsim(base + ["-o", "onray", "--engine", "ray", "--ray-address", cluster.address], tmp_path)
    assert rp.returncode == 0, rp.stderr
    assert _summary(rp)["rendered"] == 2
    a, b = _digest(tmp_path / "local"), _digest(tmp_path / "onray")
    assert a == b and len(a) > 10


def _frames(tmp_path: Path, n: int) -> None:
    rng = np.random.default_rng(5)
    for i in range(n):
        write_image(tmp_path / "img" / f"{i:03d}.png", rng.integers(0, 256, (256, 512, 3), dtype=np.uint8))
        (tmp_path / "dep").mkdir(exist_ok=True)
        np.save(tmp_path / "dep" / f"{i:03d}.npy", np.full((256, 512), 30.0 + i))


def test_a_node_killed_mid_run_then_resume_loses_nothing(cluster, tmp_path):
    n = 16
    _frames(tmp_path, n)
    base = ["folders", "img", "dep", "--mor", "300", "100", "--depth-kind", "distance", "--mode",
            "reference", "--refine", "guided", "--no-progress"]
    loc = _fogsim(base + ["-o", "local"], tmp_path)
    assert loc.returncode == 0, loc.stderr
    args = FOGSIM + base + ["-o", "onray", "--engine", "ray", "--ray-address", cluster.address]
    proc = subprocess.Popen(args, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    manifest = tmp_path / "onray" / "manifest.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and not (manifest.exists() and manifest.read_text().strip()):
        time.sleep(0.05)
    cluster.kill_node(cluster.node)  # the worker node's raylet and its workers, SIGKILL
    out, err = proc.communicate(timeout=300)
    assert proc.returncode in (0, 1), err  # lost frames are retried elsewhere or recorded failed
    assert "Traceback" not in err
    again = _fogsim(base + ["-o", "onray", "--engine", "ray", "--ray-address", cluster.address], tmp_path)
    assert again.returncode == 0, again.stderr
    s = _summary(again)
    assert s["skipped"] + s["done"] == n and s["failed"] == 0
    assert _digest(tmp_path / "local") == _digest(tmp_path / "onray")
    assert not list((tmp_path / "onray").rglob("*.tmp*"))
    cluster.node = cluster.add_node("node2")  # for any later test


def test_preflight_refuses_a_node_without_a_usable_fogsim(cluster, tmp_path):
    fake = tmp_path / "fake"
    (fake / "fogsim").mkdir(parents=True)
    (fake / "fogsim" / "__init__.py").write_text("raise ImportError('simulated: fogsim not installed here')\n")
    d = cluster.add_node("broken", PYTHONPATH=str(fake))
    try:
        make_tree(tmp_path / "cs")
        p = _fogsim(["cityscapes", "cs", "-o", "o", "--beta", "0.01", "--completion", "nearest", "--no-progress",
                     "--engine", "ray", "--ray-address", cluster.address], tmp_path)
        ours = [x for x in p.stderr.splitlines() if x.startswith("fogsim ")]  # Ray may log too
        assert p.returncode == 2, p.stderr
        assert len(ours) == 1 and "preflight" in ours[0] and "not importable" in ours[0], p.stderr
        assert "simulated" in ours[0] and "shared filesystem" in ours[0]
        assert "Traceback" not in p.stderr
        assert not list((tmp_path / "o").rglob("*.png"))
    finally:
        cluster.kill_node(d)
