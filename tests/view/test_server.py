"""fogsim view's server, through starlette's TestClient (and one raw HTTP request on the real
server): the frame view is fogsim image's fog, requests are validated, only the served folder is
served, the dataset browser reads the run's manifest."""

from __future__ import annotations

import json
import socket
from urllib.parse import urlparse

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

import cv2  # noqa: E402


def decode(resp) -> np.ndarray:
    assert resp.status_code == 200, resp.text
    img = cv2.imdecode(np.frombuffer(resp.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None
    return img[..., ::-1] if img.ndim == 3 else img


def assert_one_line_error(resp, status: int, *words: str) -> None:
    assert resp.status_code == status, (resp.status_code, resp.text)
    assert resp.headers["content-type"].startswith("application/json")
    body = resp.json()
    assert set(body) == {"error"} and "\n" not in body["error"] and body["error"]
    for w in words:
        assert w in body["error"], body["error"]


FRAME_A = {"rgb": "images/a.png", "depth": "images/a_distance.npy", "depth_kind": "distance"}


# -- frame view ------------------------------------------------------------------------------

def test_frame_image_follows_the_mor(client, view_root):
    global FRAME_A_DIST
    FRAME_A_DIST = view_root["root"] / FRAME_A["depth"]
    thick = decode(client.get("/api/frame/image", params={**FRAME_A, "mor": "20", "fmt": "png"}))
    thin = decode(client.get("/api/frame/image", params={**FRAME_A, "mor": "2000", "fmt": "png"}))
    clear = decode(client.get("/api/frame/image", params={**FRAME_A, "mor": "20", "what": "clear",
                                                          "fmt": "png"}))
    assert thick.shape == thin.shape == clear.shape == (48, 64, 3)
    # denser fog: further from the clear image, nearer the (bright) airlight
    assert np.abs(thick.astype(int) - clear).mean() > 3 * np.abs(thin.astype(int) - clear).mean()
    t = decode(client.get("/api/frame/image", params={**FRAME_A, "mor": "500", "what": "transmittance",
                                                      "fmt": "png"}))
    dist = np.load(FRAME_A_DIST)
    want = np.where(np.isfinite(dist), np.exp(-np.log(20.0) / 500.0 * dist), 0.0)  # Koschmieder
    assert t.ndim == 2 and np.abs(t.astype(float) - 255 * want).max() <= 1.0


def test_embedded_frame_without_path(client):
    r = client.get("/api/frame/image", params={"mor": "150"})
    img = decode(r)
    assert img.shape == (512, 1024, 3) and r.headers["content-type"] == "image/jpeg"
    assert float(r.headers["x-fogsim-seconds"]) >= 0
    info = client.get("/api/frame/info", params={"mor": "150"}).json()
    assert info["embedded"] and info["command"].startswith("fogsim demo --out demo_out")
    assert "fogsim image demo_out/street/clear.png --depth demo_out/street/distance_m.npy" in info["command"]
    assert info["parameters"]["mor_m"] == pytest.approx(150.0)


@pytest.mark.parametrize("params", [
    {**FRAME_A, "mor": "57.3", "mode": "reference"},
    {**FRAME_A, "mor": "80", "airlight": "0.9,0.85,0.8", "height_fog": "6", "camera_height": "2",
     "intrinsics": "60,60,31.5,23.5"},
    {"mor": "95.5", "mode": "physical", "fog_field": "banks", "fog_seed": "2"},
], ids=["reference", "height-fog", "embedded-field"])
def test_command_reproduces_the_view(client, tmp_path, params, capsys):
    """The command shown by the page, run as a command, writes the picture the server shows."""
    from fogsim.cli.main import main
    from fogsim.io.images import read_image_raw, read_rgb

    info = client.get("/api/frame/info", params=params).json()
    argv = list(info["argv"])
    assert argv[0] == "image" and argv[argv.index("-o") + 1] == "foggy.png"
    argv[argv.index("-o") + 1] = str(tmp_path / "foggy.png")
    argv[argv.index("--transmittance") + 1] = str(tmp_path / "t.png")
    assert main(argv) == 0, capsys.readouterr().err
    got = decode(client.get("/api/frame/image", params={**params, "fmt": "png"}))
    np.testing.assert_array_equal(read_rgb(tmp_path / "foggy.png"), got)
    t = decode(client.get("/api/frame/image", params={**params, "fmt": "png", "what": "transmittance"}))
    np.testing.assert_array_equal(read_image_raw(tmp_path / "t.png"), t)
    # the shown command is the same argv (files named as fogsim demo writes them, when embedded)
    shown = info["command"].splitlines()[-1]
    assert shown.startswith("fogsim image ") and f"--mor {params['mor']}" in shown


def test_frames_list_finds_image_and_depth_pairs(client):
    frames = client.get("/api/frames").json()["frames"]
    ids = {f["id"]: f for f in frames}
    assert "embedded" in ids
    assert ids["images/a.png"]["depth"] == "images/a_distance.npy"
    assert ids["images/a.png"]["depth_kind"] == "distance"
    assert "images/c.png" not in ids  # no depth beside it


@pytest.mark.parametrize("params,words", [
    ({"mor": "nan"}, ("mor", "finite")),
    ({"mor": "inf"}, ("mor", "finite")),
    ({"mor": "-5"}, ("mor",)),
    ({"mor": "0"}, ("mor",)),
    ({"mor": "1e400"}, ("mor",)),
    ({"mor": "fog"}, ("mor", "number")),
    ({}, ("mor",)),
    ({"mor": "50", "mode": "linearish"}, ("mode",)),
    ({"mor": "50", "airlight": "1,2"}, ("airlight",)),
    ({"mor": "50", "airlight": "0.5,0.5,7"}, ("airlight",)),
    ({"mor": "50", "height_fog": "-1"}, ("height_fog",)),
    ({"mor": "50", "pitch": "4"}, ("pitch",)),
    ({"mor": "50", "fog_field": "__import__('os')"}, ("fog_field",)),
    ({"mor": "50", "fog_field": "banks", "fog_seed": "-3"}, ("fog_seed",)),
    ({"mor": "50", "night": "yes"}, ("night",)),
    ({"mor": "50", "fmt": "gif"}, ("fmt",)),
    ({"mor": "50", "quality": "1000"}, ("quality",)),
    ({**FRAME_A, "mor": "50", "depth_scale": "nan"}, ("depth_scale",)),
    ({**FRAME_A, "mor": "50", "depth_key": "a/../b"}, ("depth_key",)),
    ({"rgb": "images/a.png", "mor": "50"}, ("--depth",)),  # fogsim image's own check
    ({"mor": "50", "mode": "reference", "night": "1"}, ("night",)),
])
def test_bad_parameters_are_one_line_400(client, params, words):
    assert_one_line_error(client.get("/api/frame/image", params=params), 400, *words)


@pytest.mark.parametrize("url,params,words", [
    ("/api/lidar/scan", {"mor": "-1"}, ("mor",)),
    ("/api/lidar/scan", {"sensor": "hdl9000"}, ("sensor",)),
    ("/api/lidar/scan", {"seed": "1.5"}, ("seed",)),
    ("/api/thumb", {"path": "images/a.png", "w": "0"}, ("w",)),
    ("/api/run", {"run": "run", "status": "weird"}, ("status",)),
])
def test_bad_parameters_other_views(client, url, params, words):
    assert_one_line_error(client.get(url, params=params), 400, *words)


# -- security ------------------------------------------------------------------------------------

@pytest.mark.parametrize("url", [
    "/files/..%2f..%2fserved_secret.txt",
    "/files/%2e%2e/served_secret.txt",
    "/files/%2E%2E%2Fserved_secret.txt",
    "/files/escape.txt",                 # a symbolic link to a file outside
    "/files/escape_dir/served_secret.txt",  # a symbolic link to the parent folder
    "/files//etc/passwd",
    "/files/%2Fetc%2Fpasswd",
    "/files/images%5C..%5C..%5Cserved_secret.txt",
    "/api/thumb?path=..%2Fserved_secret.txt",
    "/api/frame/image?mor=50&rgb=../served_secret.txt&depth=images/a_distance.npy&depth_kind=distance",
    "/api/frame/image?mor=50&rgb=%2Fetc%2Fpasswd&depth=images/a_distance.npy",
    "/api/frame/image?mor=50&lights=escape.txt",
    "/api/lidar/scan?source=..%2F..%2Fetc%2Fpasswd",
    "/api/run?run=..",
])
def test_paths_outside_the_root_are_refused(client, view_root, url):
    r = client.get(url)
    assert r.status_code in (403, 404), (url, r.status_code)
    assert "outside the served folder" not in r.text or r.status_code == 403
    assert view_root["secret"].read_text() not in r.text
    if r.headers["content-type"].startswith("application/json"):
        assert set(r.json()) == {"error"}


def test_files_inside_the_root_are_served(client, view_root):
    r = client.get("/files/images/a.png")
    assert r.status_code == 200 and r.content == (view_root["root"] / "images" / "a.png").read_bytes()
    assert r.headers["x-content-type-options"] == "nosniff"
    assert client.get("/files/inside_link.png").status_code == 200  # a link that stays inside
    assert_one_line_error(client.get("/files/images/nothing.png"), 404, "nothing.png")


def test_raw_traversal_on_the_real_server(live_server, view_root):
    """Dot segments that an HTTP client would normalise, sent as raw bytes to uvicorn."""
    u = urlparse(live_server)
    for target in ("/files/../served_secret.txt", "/files/../../etc/passwd",
                   "/files/images/../../served_secret.txt", "/files/%2e%2e/%2e%2e/etc/passwd",
                   "/static/../app.py", "/static/%2e%2e/app.py"):
        with socket.create_connection((u.hostname, u.port), timeout=10) as s:
            s.sendall(f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
            data = b""
            while chunk := s.recv(65536):
                data += chunk
        status = int(data.split(b" ", 2)[1])
        assert status in (400, 403, 404), (target, data[:200])
        assert view_root["secret"].read_bytes() not in data
        assert b"root:" not in data and b"create_app" not in data


def test_foreign_host_header_is_refused(view_root):
    from starlette.testclient import TestClient

    from fogsim.view.app import create_app

    c = TestClient(create_app(view_root["root"]), base_url="http://evil.example")
    assert c.get("/api/info").status_code == 400
    c = TestClient(create_app(view_root["root"]), base_url="http://127.0.0.1:8765")
    assert c.get("/api/info").status_code == 200


def test_only_get(client):
    assert client.post("/api/frame/image?mor=50").status_code == 405


# -- dataset browser -----------------------------------------------------------------------------

def test_runs_and_frames_from_the_manifest(client, view_root):
    runs = client.get("/api/runs").json()["runs"]
    (run,) = [r for r in runs if r["run"] == "run"]
    assert run["frames"] == 3 and run["failed"] == 1 and view_root["summary"]["failed"] == 1
    assert run["densities"] == ["mor_150", "mor_40"]
    frames = client.get("/api/run", params={"run": "run"}).json()["frames"]
    by = {f["frame"]: f for f in frames}
    assert by["c"]["status"] == "failed" and "depth" in by["c"]["error"]
    assert by["a"]["clear"] == "images/a.png"  # found by content digest, outside the run
    assert {o["density"] for o in by["a"]["outputs"] if o["kind"] == "foggy"} == {"mor_40", "mor_150"}
    failed = client.get("/api/run", params={"run": "run", "status": "failed"}).json()["frames"]
    assert [f["frame"] for f in failed] == ["c"]
    dense = client.get("/api/run", params={"run": "run", "density": "mor_40"}).json()["frames"]
    assert sorted(f["frame"] for f in dense) == ["a", "b"]
    thumb = decode(client.get("/api/thumb", params={"path": "run/mor_40/a.png", "w": "32"}))
    assert thumb.shape == (24, 32, 3)


def test_ranking_page_is_found_and_served(client):
    pages = client.get("/api/info").json()["ranking_pages"]
    assert pages == ["ranking/index.html"]
    r = client.get("/files/ranking/index.html")
    assert r.status_code == 200 and "fogsim-judgements" in r.text


# -- LiDAR view ----------------------------------------------------------------------------------

def test_lidar_scan_is_fog_points(client, view_root):
    import base64

    from fogsim.lidar import fog_points
    from fogsim.physics.fog import Fog

    r = client.get("/api/lidar/scan", params={"source": "clouds/000000.bin", "mor": "30"}).json()
    want = fog_points(view_root["points"], Fog.from_mor(30.0), "hdl64", intensity_scale="unit",
                      rng=np.random.default_rng(0))
    assert r["counts"] == want.counts() and r["n_before"] == 4000
    after = np.frombuffer(base64.b64decode(r["after_xyz"]), np.float32).reshape(-1, 3)
    np.testing.assert_allclose(after, want.points[:, :3], rtol=0, atol=1e-6)
    assert r["command"].startswith("fogsim lidar ") and "--mor 30" in r["command"]
    emb = client.get("/api/lidar/scan", params={"mor": "25", "sensor": "vlp16"}).json()
    assert emb["n_before"] > 1000 and emb["counts"]["fog return"] > 0 and emb["command"] is None


def test_view_cli_help_and_bad_port(capsys):
    from fogsim.cli.main import main

    with pytest.raises(SystemExit) as e:
        main(["view", "--help"])
    assert e.value.code == 0 and "--open" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["view", "--port", "-1"])
    assert e.value.code == 2
    assert main(["view", "/nonexistent/fogsim-view-dir", "--port", "0"]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_info_is_json(client):
    info = client.get("/api/info").json()
    assert json.loads(json.dumps(info))["sensors"] and "banks" in info["field_kinds"]


# -- outside-in audit (nineteenth session) -------------------------------------------------------

@pytest.fixture()
def small_root(tmp_path):
    """A served folder with hidden files, a link to one, an HTML file and a run whose manifest
    holds NaN (Python's json module writes and reads it)."""
    from fogsim.datasets.folders import run_folders
    from fogsim.io.images import write_image

    root = tmp_path / "root"
    (root / "images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    write_image(root / "images" / "a.png", rng.integers(0, 256, (16, 24, 3), dtype=np.uint8))
    np.save(root / "images" / "a_distance.npy", np.full((16, 24), 30.0, np.float32))
    run_folders(root / "images", root / "images", root / "run", mors=[50.0], depth_kind="distance",
                depth_suffix="_distance", workers=1, progress=False)
    man = root / "run" / "manifest.jsonl"
    rec = json.loads(man.read_text().splitlines()[0])
    rec["params"]["nan_value"] = float("nan")
    man.write_text(json.dumps(rec) + "\n")
    (root / ".secret").write_text("token")
    (root / ".git").mkdir()
    (root / ".git" / "config").write_text("[core] token=abc")
    (root / "images" / ".env").write_text("KEY=1")
    (root / "visible_link").symlink_to(root / ".secret")
    (root / "page.html").write_text("<script>fetch('/files/images/a.png')</script>")
    return root


@pytest.fixture()
def small_client(small_root):
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient

    from fogsim.view.app import create_app

    with TestClient(create_app(small_root, allowed_hosts=None)) as c:
        yield c


@pytest.mark.parametrize("url", ["/files/.secret", "/files/.git/config", "/files/images/.env",
                                 "/files/visible_link", "/api/thumb?path=.secret"])
def test_hidden_files_are_not_served(small_client, url):
    # the index skipped them, but /files/ served .git/config and dot-files (.env, tokens)
    r = small_client.get(url)
    assert r.status_code == 403, (url, r.status_code, r.text)
    assert "token" not in r.text and "KEY" not in r.text


def test_served_files_cannot_run_script_on_the_apps_origin(small_client):
    r = small_client.get("/files/page.html")
    assert r.status_code == 200
    assert r.headers["content-security-policy"].startswith("sandbox")


def test_a_manifest_with_nan_is_shown_not_a_500(small_client):
    r = small_client.get("/api/run", params={"run": "run"})
    assert r.status_code == 200, r.text
    assert r.json()["frames"][0]["params"]["nan_value"] is None


def test_a_changed_input_is_fogged_again(small_client, small_root):
    from fogsim.io.images import write_image

    q = {"rgb": "images/a.png", "depth": "images/a_distance.npy", "depth_kind": "distance", "mor": "40",
         "fmt": "png"}
    first = small_client.get("/api/frame/image", params=q).content
    write_image(small_root / "images" / "a.png", np.zeros((16, 24, 3), np.uint8))
    second = small_client.get("/api/frame/image", params=q).content
    assert second != first  # was the cached picture of the old file


def test_other_loopback_addresses_keep_the_host_check():
    from fogsim.view.server import allowed_hosts_for

    assert "127.0.0.2" in allowed_hosts_for("127.0.0.2") and "evil.example" not in allowed_hosts_for("127.0.0.2")
    assert allowed_hosts_for("0.0.0.0") is None and allowed_hosts_for("192.168.1.5") is None


def test_the_gradient_fog_field_is_usable(small_client):
    # the page offered it, but every request failed: its far end could not be given
    q = {"rgb": "images/a.png", "depth": "images/a_distance.npy", "depth_kind": "distance", "mor": "40",
         "fmt": "png", "fog_field": "gradient", "intrinsics": "30,30,11.5,7.5"}
    default = decode(small_client.get("/api/frame/image", params=q))
    explicit = decode(small_client.get("/api/frame/image", params={**q, "far_mor": "1000"}))
    dense = decode(small_client.get("/api/frame/image", params={**q, "far_mor": "40"}))
    assert default.shape == (16, 24, 3) and np.array_equal(default, explicit)  # GRADIENT_FAR_MOR_M
    assert np.abs(dense.astype(int) - default).mean() > 1.0  # the far end's density shows


@pytest.mark.parametrize("host, warned", [("0.0.0.0", True), ("127.0.0.1", False)])
def test_serving_beyond_loopback_warns(small_root, monkeypatch, capsys, host, warned):
    import fogsim.view.server as srv

    class Stop:
        def run(self, sockets):
            raise KeyboardInterrupt

    real_bind = srv.bind
    monkeypatch.setattr(srv, "bind", lambda _h, p: real_bind("127.0.0.1", 0))  # never really exposed
    monkeypatch.setattr(srv, "_server", lambda app: Stop())
    with pytest.raises(KeyboardInterrupt):
        srv.serve(small_root, host=host, port=0, announce=lambda _m: None)
    err = capsys.readouterr().err
    assert ("anyone who can reach the port can read the files" in err) is warned, err
