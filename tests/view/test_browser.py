"""fogsim view in a real browser: headless Chromium (Debian's /usr/bin/chromium) driven by
Playwright, against the server running in a thread on a free port."""

from __future__ import annotations

import pytest

pytest.importorskip("starlette")
pytest.importorskip("playwright")

# mean RGB of an <img> or <canvas>, read back through a canvas in the page
MEAN_JS = """(id) => {
  const el = document.getElementById(id);
  let c = el;
  if (el.tagName === 'IMG') {
    c = document.createElement('canvas');
    c.width = el.naturalWidth; c.height = el.naturalHeight;
    c.getContext('2d').drawImage(el, 0, 0);
  }
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let s = [0, 0, 0], coloured = 0;
  for (let i = 0; i < d.length; i += 4) {
    s[0] += d[i]; s[1] += d[i + 1]; s[2] += d[i + 2];
    if (Math.abs(d[i] - 18) + Math.abs(d[i + 1] - 22) + Math.abs(d[i + 2] - 30) > 30) coloured++;
  }
  const n = d.length / 4;
  return {w: c.width, h: c.height, mean: s.map((v) => v / n), coloured};
}"""


def _open(page, url: str, hash_: str = "") -> None:
    page.goto(url + hash_)
    page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=60_000)


def _wait_updates(page, key: str, more_than: int) -> int:
    page.wait_for_function(f"() => +(document.body.dataset.{key} || 0) > {more_than}", timeout=60_000)
    return int(page.evaluate(f"() => +document.body.dataset.{key}"))


def test_page_loads(page, live_server):
    _open(page, live_server)
    assert page.title() == "fogsim view"
    _wait_updates(page, "frameUpdates", 0)
    assert page.locator("#command").inner_text().startswith("fogsim demo --out demo_out")
    assert page.locator("#frame-error").inner_text() == ""
    assert page.errors == []


def test_mor_slider_changes_the_image(page, live_server):
    _open(page, live_server)
    n = _wait_updates(page, "frameUpdates", 0)
    light = page.evaluate(MEAN_JS, "foggy")
    assert (light["w"], light["h"]) == (1024, 512)
    page.locator("#mor").fill("80")  # the log slider: MOR 5 * 1000^(80/1000), about 8.7 m
    _wait_updates(page, "frameUpdates", n)
    dense = page.evaluate(MEAN_JS, "foggy")
    assert "MOR 8.7" in page.locator("#foggy-caption").inner_text()
    assert "--mor 8.7" in page.locator("#command").inner_text()
    # denser fog: the picture goes to the bright airlight, the transmittance to black
    assert sum(dense["mean"]) > sum(light["mean"]) + 30
    assert page.evaluate(MEAN_JS, "transmittance")["mean"][0] < 40
    assert page.errors == []


def test_lidar_canvas_draws_points(page, live_server):
    _open(page, live_server, "#lidar")
    n = _wait_updates(page, "lidarDraws", 0)
    before = page.evaluate(MEAN_JS, "lidar-bev-before")
    after = page.evaluate(MEAN_JS, "lidar-bev-after")
    assert before["coloured"] > 2000 and after["coloured"] > 2000
    assert "fog return" in page.locator("#lidar-counts").inner_text()
    persp = page.evaluate(MEAN_JS, "lidar-persp-after")
    assert persp["coloured"] > 500
    page.locator("#lidar-mor").fill("1000")  # MOR 5 km: hardly any fog returns
    _wait_updates(page, "lidarDraws", n)
    clearer = page.evaluate(MEAN_JS, "lidar-bev-after")
    assert clearer["mean"] != after["mean"]
    assert page.errors == []


def test_dataset_browser_lists_the_run(page, live_server):
    _open(page, live_server, "#datasets")
    page.wait_for_selector("#frame-grid .thumb", timeout=60_000)
    thumbs = page.locator("#frame-grid .thumb")
    assert thumbs.count() == 3
    assert page.locator("#frame-grid .thumb.failed").count() == 1
    page.select_option("#status-filter", "failed")
    page.wait_for_function("() => document.querySelectorAll('#frame-grid .thumb').length === 1")
    page.select_option("#status-filter", "")
    page.wait_for_function("() => document.querySelectorAll('#frame-grid .thumb').length === 3")
    page.locator("#frame-grid .thumb[data-frame='a']").click()
    page.wait_for_function("() => document.getElementById('compare-clear').naturalWidth > 0 && "
                           "document.getElementById('compare-foggy').naturalWidth > 0")
    assert "mor_40" in page.locator("#detail-params").inner_text()
    assert page.locator("#ranking-links a").count() == 1
    assert page.errors == []


def test_traversal_from_the_browser_is_refused(page, live_server):
    _open(page, live_server)
    status = page.evaluate("async () => (await fetch('/files/..%2f..%2fetc%2fpasswd')).status")
    assert status == 403
