#!/usr/bin/env python
"""Path-tracer throughput (Mitsuba 3 volpath): samples per second and seconds per frame.

Cases: homogeneous and heterogeneous (height-exponential) fog, day and night, MOR 150 m, at
``--size`` (default 1024x512) and ``--spp`` (default 64); plus the acceptance case, a 512x256
homogeneous day frame at 64 spp (<= 15 s on 2 cores). Times are the median of ``--repeat`` runs
of the render call (scene export and loading excluded; one warm-up render first compiles the
LLVM kernels). Prints a Markdown table.

Usage::

    python bench/bench_render.py [--size 1024x512] [--spp 64] [--repeat 3] [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1024x512")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="256x128 at 16 spp, one repeat")
    args = ap.parse_args()
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        print("bench_render: skipped (Mitsuba 3 not installed: pip install 'fogsim[mitsuba]')")
        return
    from fogsim.physics.fog import Fog
    from fogsim.render import HomogeneousFog, height_exponential_fog, render_view
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = (int(v) for v in args.size.lower().split("x"))
    spp, rep = args.spp, args.repeat
    if args.quick:
        w, h, spp, rep = 256, 128, 16, 1
    scene = generate_street_scene(0)
    xy = scene.camera.position_m[:2]
    fog = Fog.from_mor(150.0)
    media = {"homogeneous": HomogeneousFog(fog, center_xy_m=xy),
             "heterogeneous (height)": height_exponential_fog(fog, center_xy_m=xy)}
    cases = [(m, light, w, h) for m in media for light in ("day", "night")]
    cases.append(("homogeneous", "day", 512, 256))
    rows = []
    warm = render_view(scene, default_intrinsics(64, 32), width=64, height=32, spp=4,
                       medium=media["homogeneous"])
    for mname, light, cw, ch in cases:
        k = default_intrinsics(cw, ch)
        ts = []
        for r in range(rep):
            res = render_view(scene, k, width=cw, height=ch, spp=spp, lighting=light,
                              medium=media[mname], seed=r)
            ts.append(res.seconds)
        t = statistics.median(ts)
        rows.append((mname, light, f"{cw}x{ch}", spp, t, cw * ch * spp / t / 1e6))
        print(f"  {mname:24s} {light:5s} {cw}x{ch} {spp} spp: {t:.2f} s", flush=True)
    print(f"\nMitsuba {mitsuba.__version__}, variant {warm.variant}, {os.cpu_count()} cores, "
          f"{platform.processor() or platform.machine()}, Python {platform.python_version()}\n")
    print("| fog | lighting | size | spp | s / frame | Msamples / s |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.2f} | {r[5]:.3f} |")


if __name__ == "__main__":
    main()
