"""Fixtures of the fogsim view tests: a served folder with a tiny fogsim folders run, the server
in a thread on a free port, and headless Chromium (Debian's /usr/bin/chromium) via Playwright."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")


def chromium_path() -> str | None:
    env = os.environ.get("FOGSIM_CHROMIUM")
    for c in ((env,) if env else ()) + CHROMIUM_CANDIDATES:
        if c and os.access(c, os.X_OK):
            return c
    return shutil.which("chromium")


def make_view_root(root: Path) -> dict:
    """A folder to serve: images with distance maps, a fogsim folders run over them (two MORs,
    one frame failed: no depth), a ranking page, a point cloud, a symbolic link leaving the
    folder and a secret file beside (outside) it."""
    from fogsim.datasets.folders import run_folders
    from fogsim.estimate.ranking import write_ranking_page
    from fogsim.io.images import write_image
    from fogsim.io.pointcloud import write_points

    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    images = root / "images"
    images.mkdir()
    h, w = 48, 64
    yy, xx = np.mgrid[0:h, 0:w]
    for name, seed in (("a", 1), ("b", 2)):
        base = np.stack([xx * 4, yy * 5, (xx + yy) * 2], axis=-1) % 256
        img = np.clip(base + rng.integers(0, 40, base.shape), 0, 255).astype(np.uint8)
        write_image(images / f"{name}.png", img)
        dist = (5.0 + seed * 20.0 * (1.0 + yy[::-1] / h) + xx * 0.3).astype(np.float32)
        dist[:6] = np.inf  # sky
        np.save(images / f"{name}_distance.npy", dist)
    write_image(images / "c.png", np.full((h, w, 3), 120, np.uint8))  # no depth: a failed frame
    run = root / "run"
    summary = run_folders(images, images, run, mors=[40.0, 150.0], depth_kind="distance",
                          depth_suffix="_distance", workers=1, progress=False)
    write_ranking_page([run / "mor_40" / "a.png", run / "mor_150" / "b.png"], root / "ranking",
                       n_pairs=2, rng=0)
    pts = np.column_stack([rng.uniform(-30, 30, (4000, 2)), rng.uniform(-1.5, 1, 4000),
                           rng.uniform(0, 1, 4000)]).astype(np.float32)
    write_points(root / "clouds" / "000000.bin", pts)
    secret = root.parent / f"{root.name}_secret.txt"
    secret.write_text("outside the served folder\n")
    (root / "escape.txt").symlink_to(secret)
    (root / "escape_dir").symlink_to(root.parent, target_is_directory=True)
    (root / "inside_link.png").symlink_to(images / "a.png")
    return {"root": root, "summary": summary, "secret": secret, "points": pts}


@pytest.fixture(scope="session")
def view_root(tmp_path_factory) -> dict:
    pytest.importorskip("starlette")
    return make_view_root(tmp_path_factory.mktemp("view") / "served")


@pytest.fixture(scope="session")
def client(view_root):
    pytest.importorskip("httpx")
    from starlette.testclient import TestClient

    from fogsim.view.app import create_app

    with TestClient(create_app(view_root["root"], allowed_hosts=None)) as c:
        yield c


@pytest.fixture(scope="session")
def live_server(view_root):
    pytest.importorskip("uvicorn")
    from fogsim.view.server import ServerThread

    srv = ServerThread(view_root["root"])
    url = srv.start()
    yield url
    srv.stop()


@pytest.fixture(scope="session")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    exe = chromium_path()
    if exe is None:
        pytest.skip("no Chromium found (/usr/bin/chromium: apt-get install chromium, or set "
                    "FOGSIM_CHROMIUM); the browser tests need it")
    with sync_api.sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=exe, headless=True,
                                  args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
        except Exception as exc:  # noqa: BLE001 - a Chromium that cannot start here
            pytest.skip(f"Chromium at {exe} does not start headless: {str(exc).splitlines()[0]}")
        yield b
        b.close()


@pytest.fixture
def page(browser, live_server):
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors  # type: ignore[attr-defined]
    yield pg
    ctx.close()
