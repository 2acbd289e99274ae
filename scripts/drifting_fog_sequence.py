"""Fog that moves: a short sequence of patchy fog drifting down a procedural street, seen by the
camera, the LiDAR and (with Mitsuba installed) the path tracer, frame by frame.

The fog is a :class:`~fogsim.physics.field.FogField` of fBm banks centred on the street; the
wind -- uniform along and across the street, made divergence-free around the buildings and cars
(:func:`~fogsim.physics.field.divergence_free_wind`) -- carries it with turbulent diffusion and
the droplets' Stokes settling (10 um radius) through the mass-conserving transport
(:class:`~fogsim.physics.field.FieldSequence`, obstacles voxelised from the scene by
:func:`fogsim.physics.drift.solid_from_scene`). :func:`fogsim.physics.drift.render_sequence`
runs the camera, LiDAR and path-tracer renderers on each frame's field; the per-frame panels go
side by side into a contact sheet and an animated GIF (``--out``, default ``docs/figures/drift``),
with ``drift.json`` (the settings, the fog's mass budget per frame). Everything is seeded.

Usage::

    python scripts/drifting_fog_sequence.py [--frames 8] [--dt 2] [--no-path-tracer]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def build_field(fog, seed: int, center_xy_m: tuple[float, float]):
    """fBm banks over a 240 m x 96 m x 24 m box around the street (1.5 x 1.5 x 1 m voxels)."""
    from fogsim.physics.field import FogField, fbm_banks

    cx, cy = center_xy_m
    banks = fbm_banks(fog, np.random.default_rng(seed), bank_size_m=30.0, coverage=0.5, scale_height_m=None,
                      top_m=24.0, bottom_m=0.0, extent_m=120.0, center_xy_m=(cx + 60.0, cy),
                      shape=(24, 160, 160), background=0.1)
    j0 = 48  # keep the middle 64 rows of y (96 m)
    lo, hi = banks.bounds_min_m, banks.bounds_max_m
    vy = banks.voxel_size_m[1]
    return FogField(fog, banks.density[:, j0:j0 + 64], (lo[0], lo[1] + j0 * vy, lo[2]),
                    (hi[0], lo[1] + (j0 + 64) * vy, hi[2]), kind="banks")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "drift", help="output folder")
    ap.add_argument("--seed", type=int, default=0, help="street scene and fog seed")
    ap.add_argument("--frames", type=int, default=8, help="number of frames")
    ap.add_argument("--dt", type=float, default=2.0, help="seconds between frames")
    ap.add_argument("--mor", type=float, default=40.0, help="MOR inside a bank (m)")
    ap.add_argument("--wind", type=str, default="4,1.5,0", help="wind x,y,z (m/s) before the projection")
    ap.add_argument("--diffusion", type=float, default=0.5, help="turbulent diffusivity (m^2/s)")
    ap.add_argument("--size", type=str, default="256x128", help="camera size WxH")
    ap.add_argument("--pt-size", type=str, default="128x64", help="path-traced size WxH")
    ap.add_argument("--spp", type=int, default=16, help="path-tracer samples per pixel")
    ap.add_argument("--no-path-tracer", action="store_true", help="skip the Mitsuba view")
    args = ap.parse_args(argv)

    from fogsim.demo.field_demo import write_gif
    from fogsim.io.atomic import atomic_path
    from fogsim.io.images import write_image
    from fogsim.physics import Fog
    from fogsim.physics.drift import (
        bev_picture,
        camera_renderer,
        splat_renderer,
        lidar_renderer,
        path_tracer_renderer,
        render_sequence,
        solid_from_scene,
    )
    from fogsim.physics.field import (
        FieldSequence,
        divergence_free_wind,
        stokes_settling_velocity_m_per_s,
    )
    from fogsim.scene import generate_street_scene
    from fogsim.viz.pictures import contact_sheet

    t0 = time.perf_counter()
    W, H = (int(v) for v in args.size.split("x"))
    pw, ph = (int(v) for v in args.pt_size.split("x"))
    wind = tuple(float(v) for v in args.wind.split(","))
    scene = generate_street_scene(args.seed)
    field = build_field(Fog.from_mor(args.mor), args.seed, tuple(scene.camera.position_m[:2]))
    solid = solid_from_scene(scene, field)
    settling = float(stokes_settling_velocity_m_per_s(10e-6))
    w = divergence_free_wind(field, wind, solid=solid, boundary="clamp")
    seq = FieldSequence(field, w, solid=solid, boundary="clamp", diffusion_m2_per_s=args.diffusion,
                        settling_m_per_s=settling, clock_s=0.5)
    renderers = {"camera": camera_renderer(scene, W, H), "lidar": lidar_renderer(scene, seed=args.seed),
                 "splat": splat_renderer(scene, W, H)}
    if not args.no_path_tracer:
        try:
            import mitsuba  # noqa: F401
        except ImportError:
            print("mitsuba not installed: no path-traced view", file=sys.stderr)
        else:
            renderers["path traced"] = path_tracer_renderer(scene, pw, ph, spp=args.spp, seed=args.seed)
    times = [i * args.dt for i in range(args.frames)]
    tiles, caps, rows, records = [], [], [], []
    exposure = None
    for frame, out in render_sequence(seq, times, renderers):
        cam = out["camera"].foggy
        bev = bev_picture(out["lidar"].points, out["lidar"].labels_out, extent_m=40.0, width=W, height=H)
        from fogsim.splat.render import encode_srgb8

        row = [cam, encode_srgb8(out["splat"].foggy_rgb_linear), bev]
        if "path traced" in out:
            import cv2

            from fogsim.render import tonemap

            rad = out["path traced"].radiance_linear
            if exposure is None:  # one exposure for the whole sequence, from the first frame
                from fogsim.render.exposure import resolve_exposure

                exposure = resolve_exposure("auto", np.asarray(rad, np.float64), "clip")
            pt = np.ascontiguousarray(tonemap(rad, exposure=exposure))
            row.append(cv2.resize(cv2.medianBlur(pt, 3), (W, H), interpolation=cv2.INTER_NEAREST))
        t = frame.time_s
        strip = np.concatenate([np.pad(im, ((0, 0), (0, 4), (0, 0))) for im in row], axis=1)
        rows.append(strip)
        tiles += row
        caps += [f"t={t:g}s camera", f"t={t:g}s splats", f"t={t:g}s LiDAR BEV", f"t={t:g}s path traced"][:len(row)]
        counts = out["lidar"].counts()
        records.append({"t_s": t, "mass_m3": round(seq.mass_m3(t), 3), "inflow_m3": round(seq.inflow_m3(t), 3),
                        "mean_transmittance": round(float(np.mean(out["camera"].transmittance)), 4),
                        "lidar": counts, "digest": frame.field.digest()})
        print(f"frame {frame.index}: t = {t:g} s, mass {records[-1]['mass_m3']:.1f} m^3, "
              f"mean t {records[-1]['mean_transmittance']:.3f}, {time.perf_counter() - t0:.1f} s", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    ncol = 4 if "path traced" in renderers else 3
    sheet = contact_sheet(tiles, caps, ncols=ncol, thumb_width=W)
    write_image(args.out / "drift_sequence.png", sheet)
    write_gif(args.out / "drift.gif", rows, duration_ms=400)
    meta = {"seed": args.seed, "frames": args.frames, "dt_s": args.dt, "mor_in_bank_m": args.mor,
            "wind_m_per_s": wind, "diffusion_m2_per_s": args.diffusion, "settling_m_per_s": settling,
            "field": {"shape": list(field.shape), "bounds_min_m": list(field.bounds_min_m),
                      "bounds_max_m": list(field.bounds_max_m), "solid_voxels": int(solid.sum())},
            "renderers": list(renderers), "camera_size": [W, H], "path_traced_size": [pw, ph], "spp": args.spp,
            "frames_record": records, "seconds": round(time.perf_counter() - t0, 1)}
    with atomic_path(args.out / "drift.json") as tmp:
        Path(tmp).write_text(json.dumps(meta, indent=1))
    total = sum(p.stat().st_size for p in args.out.iterdir())
    print(f"wrote {args.out} ({total / 1e6:.2f} MB) in {meta['seconds']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
