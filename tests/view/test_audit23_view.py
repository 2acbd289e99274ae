"""Audit 23, fogsim view in a real browser: the dataset browser shows files whose names hold URL
delimiters ("#", "?", "%", spaces): each path segment is percent-encoded, not passed through
encodeURI (which keeps "#" and "?" and cut the path there)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("playwright")

NAMES = ("a#1", "b?2", "c%3", "d e")


@pytest.fixture(scope="module")
def odd_server(tmp_path_factory):
    pytest.importorskip("uvicorn")
    from fogsim.datasets.folders import run_folders
    from fogsim.estimate.ranking import write_ranking_page
    from fogsim.io.images import write_image
    from fogsim.view.server import ServerThread

    root = tmp_path_factory.mktemp("odd") / "served#?"
    images = root / "images"
    images.mkdir(parents=True)
    h, w = 24, 32
    yy, xx = np.mgrid[0:h, 0:w]
    for i, name in enumerate(NAMES):
        rgb = np.stack([xx * 8, yy * 10, xx + yy + 40 * i], -1).astype(np.uint8)
        write_image(images / f"{name}.png", rgb)
        np.save(images / f"{name}_distance.npy", (10.0 + xx + yy).astype(np.float32))
    run = root / "run #1"
    run_folders(images, images, run, mors=[60.0], depth_kind="distance", depth_suffix="_distance",
                workers=1, progress=False)
    write_ranking_page([run / "mor_60" / "a#1.png", run / "mor_60" / "b?2.png"], root / "rank?ing",
                       n_pairs=1, rng=0)
    srv = ServerThread(root)
    url = srv.start()
    yield url
    srv.stop()


def test_compare_images_of_odd_file_names_load(browser, odd_server):
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(odd_server + "#datasets")
        page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=60_000)
        page.wait_for_selector("#frame-grid .thumb", timeout=60_000)
        assert page.locator("#frame-grid .thumb").count() == len(NAMES)
        for name in NAMES:
            page.evaluate("(n) => [...document.querySelectorAll('#frame-grid .thumb')]"
                          ".find((t) => t.dataset.frame === n).click()", name)
            # before: /files/images/a#1.png asked the server for /files/images/a (404)
            page.wait_for_function(
                "(n) => { const c = document.getElementById('compare-clear'), "
                "f = document.getElementById('compare-foggy'); "
                "return c.getAttribute('src').includes(encodeURIComponent(n)) && "
                "f.getAttribute('src').includes(encodeURIComponent(n)) && "
                "c.complete && f.complete && c.naturalWidth === 32 && f.naturalWidth === 32; }",
                arg=name, timeout=30_000)
        # the ranking page's link: its folder name holds "?", each segment encoded
        href = page.locator("#ranking-links a").first.get_attribute("href")
        assert href.startswith("/files/rank%3Fing/")
        status = page.evaluate("async (h) => (await fetch(h)).status", href)
        assert status == 200
        assert page.evaluate("() => fileURL('x y/a#1?.png')") == "/files/x%20y/a%231%3F.png"
        assert errors == []
    finally:
        ctx.close()
