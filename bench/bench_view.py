"""Benchmark of ``fogsim view``'s update (median of interleaved runs). Not a test; run:
python bench/bench_view.py [--rounds 21]

One update of the frame view at 1024 x 512 (the embedded street) is the request the page sends
when the MOR slider moves: ``GET /api/frame/image`` (fog + JPEG) over HTTP to the real server
(uvicorn in a thread, a keep-alive connection), then the transmittance and the info JSON of the
same view (cached). Every request has a new MOR, so nothing of the fog is cached; the frame and
its airlight are (loaded once). Baseline: the plain fog call, fogsim.image.pipeline.fog_image on
the same arrays, as ``fogsim image`` calls it.
"""

from __future__ import annotations

import argparse
import http.client
import platform
import time
from urllib.parse import urlencode, urlparse

import numpy as np

from fogsim.cli.common import nonnegative_int


def _median_ms(cases, rounds=21):
    """Median ms of each case, interleaved: every case once per round (after warm-up calls)."""
    for _, fn in cases:
        fn()
        fn()
    times = {name: [] for name, _ in cases}
    for _ in range(rounds):
        for name, fn in cases:
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return [(name, 1e3 * float(np.median(times[name])), 1e3 * float(np.percentile(times[name], 90)))
            for name, _ in cases]


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Benchmark of fogsim view's update: median of interleaved "
                                 "rounds (not a test).")
    ap.add_argument("--rounds", type=nonnegative_int("--rounds", 1), default=21,
                    help="interleaved rounds (median and p90 reported)")
    return ap.parse_args(argv)


def main(argv=None) -> None:
    args = parse_args(argv)
    from fogsim.image.airlight import estimate_airlight
    from fogsim.image.pipeline import FOGGY_CITYSCAPES, PHYSICAL, ImageGeometry, fog_image
    from fogsim.io.images import read_rgb
    from fogsim.physics.fog import Fog
    from fogsim.view.server import ServerThread

    srv = ServerThread(None)
    url = urlparse(srv.start())
    conn = http.client.HTTPConnection(url.hostname, url.port, timeout=60)
    counter = iter(range(10**9))

    def get(path: str, **q) -> bytes:
        conn.request("GET", f"{path}?{urlencode(q)}")
        r = conn.getresponse()
        body = r.read()
        if r.status != 200:
            raise RuntimeError(f"{path}: HTTP {r.status}: {body[:200]!r}")
        return body

    def new_mor() -> str:  # a MOR never asked before: no render cache hit
        return repr(100.0 + 1e-6 * next(counter))

    def update(mode: str) -> None:
        q = {"mor": new_mor(), "mode": mode}
        get("/api/frame/image", what="foggy", **q)
        get("/api/frame/image", what="transmittance", **q)
        get("/api/frame/info", **q)

    get("/api/frame/image", mor="100")  # the embedded frame: render once, then cached
    fr = next(iter(srv.app.state.frames._frames.values()))
    rgb = read_rgb(fr.key[0][1])
    geo = ImageGeometry(distance_m=fr.distance_m, intrinsics=fr.intrinsics)
    L = estimate_airlight(rgb, "reference")
    cfg_p = PHYSICAL.with_(airlight=L, name=PHYSICAL.name)
    cfg_r = FOGGY_CITYSCAPES.with_(airlight=L, name=FOGGY_CITYSCAPES.name)
    cases = [
        ("baseline: fog_image, physical", lambda: fog_image(rgb, geo, Fog.from_mor(float(new_mor())), cfg_p)),
        ("GET foggy JPEG, physical", lambda: get("/api/frame/image", mor=new_mor(), mode="physical")),
        ("update (foggy + t + info), physical", lambda: update("physical")),
        ("baseline: fog_image, reference", lambda: fog_image(rgb, geo, Fog.from_mor(float(new_mor())), cfg_r)),
        ("GET foggy JPEG, reference", lambda: get("/api/frame/image", mor=new_mor(), mode="reference")),
        ("update (foggy + t + info), reference", lambda: update("reference")),
        ("LiDAR scan JSON (embedded HDL-64, 57k points)",
         lambda: get("/api/lidar/scan", mor=new_mor())),
    ]
    rows = _median_ms(cases, args.rounds)
    srv.stop()
    print(f"fogsim view update, 1024x512 embedded street, {platform.python_implementation()} "
          f"{platform.python_version()}, {platform.machine()}; median and p90 of {args.rounds} interleaved rounds")
    print(f"{'case':48s} {'median ms':>10s} {'p90 ms':>8s}")
    for name, med, p90 in rows:
        print(f"{name:48s} {med:10.1f} {p90:8.1f}")


if __name__ == "__main__":
    main()
