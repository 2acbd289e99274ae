"""Screenshots of ``fogsim view`` (frame, LiDAR, dataset browser) for docs/viewer.md.

Runs the viewer in a thread on a free port over a small served folder made here (three street
frames of fogsim.scene with their distance maps, a ``fogsim folders`` run at two MORs with one
failed frame, a ranking page), drives headless Chromium (Debian's /usr/bin/chromium, or
$FOGSIM_CHROMIUM) with Playwright, and writes docs/figures/viewer/{frame,lidar,datasets}.png,
down-scaled and palette-quantised to stay under 200 KB each.

    python scripts/viewer_screenshots.py [--out docs/figures/viewer]
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MAX_BYTES = 200_000


def make_root(root: Path) -> None:
    from fogsim.datasets.folders import run_folders
    from fogsim.estimate.ranking import write_ranking_page
    from fogsim.io.images import write_image
    from fogsim.scene import default_intrinsics, generate_street_scene, render_camera

    images = root / "images"
    images.mkdir(parents=True)
    w, h = 384, 192
    k = default_intrinsics(w, h)
    for seed in (1, 2, 3):
        r = render_camera(generate_street_scene(seed), k, width=w, height=h)
        write_image(images / f"street_{seed}.png", r.rgb_srgb)
        np.save(images / f"street_{seed}_distance.npy", r.distance_m.astype(np.float32))
    write_image(images / "street_4.png", np.full((h, w, 3), 128, np.uint8))  # no depth: fails
    run_folders(images, images, root / "run", mors=[60.0, 200.0], depth_kind="distance",
                depth_suffix="_distance", workers=1, progress=False)
    write_ranking_page(sorted((root / "run").glob("mor_*/*.png")), root / "ranking", n_pairs=4, rng=0)


def shrink_png(png: bytes, width: int = 1100) -> bytes:
    """Down-scale to ``width`` and quantise to an adaptive palette until under MAX_BYTES."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    if img.width > width:
        img = img.resize((width, round(img.height * width / img.width)), Image.LANCZOS)
    for colors in (256, 128, 64, 32):
        buf = io.BytesIO()
        img.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
        if buf.tell() <= MAX_BYTES:
            break
    return buf.getvalue()


def chromium() -> str:
    for c in (os.environ.get("FOGSIM_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")):
        if c and os.access(c, os.X_OK):
            return c
    raise SystemExit("no Chromium: apt-get install chromium (or set FOGSIM_CHROMIUM)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "figures" / "viewer"))
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    from fogsim.io.atomic import atomic_write_bytes
    from fogsim.view.server import ServerThread

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fogsim-shots-") as tmp:
        root = Path(tmp) / "served"
        make_root(root)
        with ServerThread(root) as url, sync_playwright() as p:
            b = p.chromium.launch(executable_path=chromium(), headless=True,
                                  args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
            page = b.new_page(viewport={"width": 1440, "height": 980})
            page.goto(url)
            page.wait_for_function("() => +(document.body.dataset.frameUpdates || 0) > 0", timeout=120_000)
            n = int(page.evaluate("() => +document.body.dataset.frameUpdates"))
            page.locator("#mor").fill(str(round(1000 * np.log(60 / 5) / np.log(1000))))
            page.wait_for_function(f"() => +document.body.dataset.frameUpdates > {n}", timeout=60_000)
            page.wait_for_timeout(300)
            shots = {"frame": page.screenshot(full_page=True)}
            page.locator("#tabs button[data-tab=lidar]").click()
            page.wait_for_function("() => +(document.body.dataset.lidarDraws || 0) > 0", timeout=60_000)
            page.wait_for_function("() => document.getElementById('lidar-camera').naturalWidth > 0")
            shots["lidar"] = page.screenshot(full_page=True)
            page.locator("#tabs button[data-tab=datasets]").click()
            page.wait_for_selector("#frame-grid .thumb img")
            page.locator("#frame-grid .thumb").first.click()
            page.wait_for_function("() => document.getElementById('compare-foggy').naturalWidth > 0 && "
                                   "document.getElementById('compare-clear').naturalWidth > 0")
            page.locator("#compare-slider").fill("45")
            page.wait_for_timeout(300)
            shots["datasets"] = page.screenshot(full_page=True)
            b.close()
    for name, png in shots.items():
        data = shrink_png(png)
        atomic_write_bytes(out / f"{name}.png", data)
        print(f"{out / f'{name}.png'}: {len(data) // 1024} KB")


if __name__ == "__main__":
    main()
