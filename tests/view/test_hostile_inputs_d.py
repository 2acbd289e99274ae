"""fogsim view started as the command line starts it (``fogsim view --port 0``): the embedded
frame's files appear while it serves; over-long or looping request paths are a one-line 404."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")


def _get(url: str, timeout: float = 120.0) -> tuple[int, str, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:  # noqa: S310 - a local test server
            return r.status, r.headers.get("content-type", ""), r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers.get("content-type", ""), exc.read()


@pytest.fixture
def cli_server(tmp_path):
    """``python -m fogsim view --port 0`` (the CLI's own run path: cli/main.py's ``_run``), its
    temporary files under ``tmp_path``; yields (base URL, tmp_path, stderr lines)."""
    env = {**os.environ, "TMPDIR": str(tmp_path), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "fogsim", "view", "--port", "0"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err: list[str] = []
    threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True).start()
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout=60)
    try:
        assert lines and " at http://" in lines[0], (lines, err)
        url = lines[0].split(" at ", 1)[1].split()[0].rstrip("/")
        t0 = time.monotonic()  # the socket listens before the announce; wait for uvicorn
        while True:
            try:
                if _get(url + "/api/info", timeout=5)[0] == 200:
                    break
            except OSError:
                pass
            assert proc.poll() is None and time.monotonic() - t0 < 30, err
            time.sleep(0.05)
        yield url, tmp_path, err
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_cli_view_serves_its_embedded_frame(cli_server):
    """Regression: the CLI ran ``view`` inside its all-or-nothing transaction, so the embedded
    frame's clear.png stayed a ``.clear.png.fogsim-...tmp.png`` until the server stopped: 400
    "image file not found" for the frame, a 500 with a traceback for /api/frame/input."""
    url, tmp, err = cli_server
    status, ctype, body = _get(url + "/api/frame/image?mor=150")
    assert status == 200 and ctype == "image/jpeg", body[:300]
    status, ctype, body = _get(url + "/api/frame/input/clear.png")
    assert status == 200 and ctype == "image/png" and body.startswith(b"\x89PNG"), body[:300]
    status, _ctype, body = _get(url + "/api/frame/input/distance_m.npy")
    assert status == 200 and body.startswith(b"\x93NUMPY")
    street = [p for p in tmp.glob("fogsim-view-*/street/*")]
    assert sorted(p.name for p in street) == ["clear.png", "distance_m.npy"], street
    assert not any("Traceback" in line for line in err), "".join(err)


def test_long_and_looping_paths_are_404_not_500(view_root, client):
    """Regression: a 5000-character path raised OSError ENAMETOOLONG: a 500 "internal error"."""
    long = "a" * 5000
    deep = "/".join(["a" * 255] * 20)
    for url in (f"/files/{long}", f"/files/{deep}", f"/api/thumb?path={long}",
                f"/api/thumb?path={deep}", f"/api/frame/image?mor=50&rgb={long}&depth={long}",
                f"/api/lidar/scan?source={long}", f"/api/run?run={long}"):
        r = client.get(url)
        assert r.status_code == 404, (url[:60], r.status_code, r.text[:300])
        msg = r.json()["error"]
        assert "\n" not in msg and "internal error" not in msg and len(msg) < 600, msg


def test_symbolic_link_loop_is_404(tmp_path):
    from fogsim.view.paths import PathMissing, resolve_under

    root = tmp_path.resolve()
    (root / "loop").symlink_to(root / "loop")
    for rel in ("loop", "loop/x.png"):
        with pytest.raises(PathMissing, match="no such file"):
            resolve_under(root, rel, "path")
    with pytest.raises(PathMissing, match=r"\(File name too long\)|no such file"):
        resolve_under(root, "b" * 5000, "path")


def test_long_path_error_is_json_one_line(client):
    r = client.get("/files/" + "c" * 5000)
    body = json.loads(r.text)
    assert set(body) == {"error"} and "5000 characters" in body["error"]
