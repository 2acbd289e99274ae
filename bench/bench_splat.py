"""Benchmark and accuracy study of fogsim.splat (docs/splatting.md).

Not a test. ``python bench/bench_splat.py [--reps 7]``: 121k splats (the procedural street 0 built
at 1024x512, every 2nd pixel) rendered at 1024x512 on all cores numba uses (2 here), clear (the
baseline), with homogeneous fog, with height fog, with a 3-D field and with wavelength-dependent
fog, each per splat (``method="per_splat"``, the default) and exact, interleaved per round;
median of the rounds. ``--threads 1``: on one numba thread (on a shared VM the two-thread ratios
drift by 10-20 % between runs; one thread is steadier). ``--accuracy``: the renderer vs the ray caster (PSNR at the build view and
off it) and the screen-space blend vs the exact form at several MORs, per pixel class, as markdown
tables, and ``method="per_splat"`` vs the exact form (and docs/figures/splat/*.png with
``--figures``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
A_LIN = np.array([0.78, 0.85, 0.97])  # linear airlight (about the horizon sky of street 0)


def _built(width=1024, height=512, stride=2):
    from fogsim.scene import generate_street_scene
    from fogsim.splat.build import splats_from_scene

    return splats_from_scene(generate_street_scene(0), width=width, height=height, stride=stride)


def _media():
    from fogsim.physics import Fog
    from fogsim.physics.field import fbm_banks
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    fog = Fog.from_mor(150.0)
    return {"fog MOR 150": fog, "height fog H 10 m": ExponentialHeightFog(fog, 10.0),
            "fBm banks field": fbm_banks(fog, np.random.default_rng(0)),
            "Angstrom fog MOR 150 (q 1.3)": Fog.from_mor(150.0, angstrom_exponent=1.3)}


def bench(reps: int) -> None:
    import numba

    from fogsim.splat.fog import render_fog
    from fogsim.splat.render import render_splats

    b = _built()
    pose = b.poses[0]
    bg = b.background(pose)
    media = _media()
    cases = {"clear (baseline)": lambda: render_splats(b.splats, b.intrinsics, pose, background=bg)}
    for name, m in media.items():
        cases[name + ", per splat (default)"] = (lambda m=m: render_fog(
            b.splats, m, b.intrinsics, pose, airlight=A_LIN, background=bg, method="per_splat"))
    for name, m in media.items():
        cases[name + ", exact"] = (lambda m=m: render_fog(b.splats, m, b.intrinsics, pose, airlight=A_LIN,
                                                          background=bg, method="exact"))
    cases["screen space, MOR 150"] = lambda: render_fog(b.splats, media["fog MOR 150"], b.intrinsics, pose,
                                                        airlight=A_LIN, background=bg, method="screen_space")
    for f in cases.values():  # compile and warm up
        f()
    times = {k: [] for k in cases}
    for _ in range(reps):
        for k, f in cases.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    base = float(np.median(times["clear (baseline)"]))
    clear = np.asarray(times["clear (baseline)"])
    print(f"# {len(b.splats)} splats, 1024x512, {numba.get_num_threads()} numba threads, "
          f"{reps} interleaved rounds; {platform.processor() or platform.machine()}, "
          f"load {os.getloadavg()[0]:.1f}, python {sys.version.split()[0]}, numba {numba.__version__}")
    print("| case | median s | vs clear | vs clear, median of the rounds' ratios |\n|---|---|---|---|")
    for k, v in times.items():
        med = float(np.median(v))
        print(f"| {k} | {med:.3f} | {med / base:.2f}x | {float(np.median(np.asarray(v) / clear)):.2f}x |")


def _psnr_u8(a, b, mask=None):
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    if mask is not None:
        a, b = a[mask], b[mask]
    mse = np.mean((a - b) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def _pixel_classes(r):
    """Masks of a render's sky (alpha < 0.5), splat edges (splat distances spread by > 5 %) and the
    rest."""
    sky = r.alpha < 0.5
    edge = ~sky & (np.sqrt(r.distance_var_m2) > 0.05 * r.distance_m)
    return sky, edge, ~sky & ~edge


def accuracy(figures: bool) -> None:
    from fogsim.metrics.image import psnr
    from fogsim.physics import Fog
    from fogsim.scene import CameraPose
    from fogsim.splat.fog import render_fog
    from fogsim.splat.model import Splats
    from fogsim.splat.render import encode_srgb8, render_splats

    b = _built()
    p0 = b.poses[0]
    x, y, z = p0.position_m
    views = {"build view": p0, "1 m ahead, 0.3 m left, 1.7 deg": CameraPose((x + 1, y + 0.3, z), 0.03),
             "4 m ahead": CameraPose((x + 4, y, z))}
    print(f"## renderer vs ray caster ({len(b.splats)} splats, 1024x512, sRGB 8-bit)\n")
    print("| view | PSNR dB | PSNR off edges dB | labels agree | median distance rel. error |")
    print("|---|---|---|---|---|")
    for name, pose in views.items():
        ref = b.reference(pose)
        r = render_splats(b.splats, b.intrinsics, pose, background=b.background(pose))
        d = ref.distance_m
        lab = ref.label_ids
        edge = np.zeros(d.shape, bool)  # within 1 px of a label or a > 5 % depth step
        for ax in (0, 1):
            for sh in (1, -1):
                dd = np.roll(d, sh, ax)
                e = (np.roll(lab, sh, ax) != lab) | ~(np.abs(dd - d) <= 0.05 * np.minimum(dd, d))
                edge |= e
        hit = np.isfinite(d) & np.isfinite(r.median_distance_m)
        rel = np.median(np.abs(r.median_distance_m[hit] / d[hit] - 1))
        print(f"| {name} | {psnr(r.rgb_srgb, ref.rgb_srgb):.2f} | "
              f"{_psnr_u8(r.rgb_srgb, ref.rgb_srgb, ~edge):.2f} | {(r.label_ids == lab).mean():.3f} | "
              f"{rel:.1e} |")
        if figures and name == "build view":
            from fogsim.io.images import write_image

            out = ROOT / "docs" / "figures" / "splat"
            write_image(out / "raycaster_vs_splats.png",
                        np.concatenate([ref.rgb_srgb[::2, ::2], r.rgb_srgb[::2, ::2]], axis=0))
    print("\n## exact fog through the splats vs the ray caster's fogged image (build view)\n")
    print("| MOR m | PSNR dB | max abs error (8-bit) |\n|---|---|---|")
    ref = b.reference(p0)
    bg = b.background(p0)
    for mor in (1000, 300, 150, 50, 20):
        fog = Fog.from_mor(float(mor))
        r = render_fog(b.splats, fog, b.intrinsics, p0, airlight=A_LIN, background=bg, method="exact")
        t = np.exp(-fog.sigma_t_per_m * ref.distance_m)[..., None]
        rc = encode_srgb8(ref.rgb_linear * t + A_LIN * (1 - t))
        ex = r.foggy_rgb_srgb
        print(f"| {mor} | {psnr(ex, rc):.2f} | {np.abs(ex.astype(int) - rc).max()} |")
    print("\n## screen-space blend vs the exact form (build view; 8-bit sRGB)\n")
    variants = {"opaque splats": b.splats,
                "opacity x 0.5": Splats(b.splats.positions_m, b.splats.scales, b.splats.rotations,
                                        0.5 * b.splats.opacity, b.splats.sh, b.splats.labels, "linear")}
    print("| splats | MOR m | clamp m | PSNR all | PSNR edges | PSNR sky | PSNR rest | max err |")
    print("|---|---|---|---|---|---|---|---|")
    for vname, s in variants.items():
        for mor in (3000, 1000, 300, 100, 30):
            fog = Fog.from_mor(float(mor))
            ex = render_fog(s, fog, b.intrinsics, p0, airlight=A_LIN, background=bg, method="exact")
            for clamp in (1000.0, 200.0):
                ss = render_fog(s, fog, b.intrinsics, p0, airlight=A_LIN, background=bg,
                                method="screen_space", max_distance_m=clamp)
                e8, s8 = ex.foggy_rgb_srgb, ss.foggy_rgb_srgb
                sky, edge, rest = _pixel_classes(ex)
                print(f"| {vname} | {mor} | {clamp:g} | {_psnr_u8(e8, s8):.1f} | {_psnr_u8(e8, s8, edge):.1f} | "
                      f"{_psnr_u8(e8, s8, sky):.1f} | {_psnr_u8(e8, s8, rest):.1f} | "
                      f"{np.abs(e8.astype(int) - s8).max()} |")
                if figures and vname == "opaque splats" and mor == 1000 and clamp == 200.0:
                    from fogsim.io.images import write_image

                    err = np.abs(e8.astype(np.int16) - s8).max(axis=-1)
                    err = np.clip(err * 8, 0, 255).astype(np.uint8)
                    write_image(ROOT / "docs" / "figures" / "splat" / "exact_vs_screen_space.png",
                                np.concatenate([e8[::2, ::2], s8[::2, ::2],
                                                np.repeat(err[::2, ::2, None], 3, -1)], axis=0))


def accuracy_per_splat() -> None:
    """``method="per_splat"`` (one transmittance per splat, to its centre) vs the exact form."""
    from fogsim.physics import Fog
    from fogsim.splat.fog import render_fog
    from fogsim.splat.model import Splats

    b = _built()
    p0 = b.poses[0]
    bg = b.background(p0)
    media = _media()
    variants = {"opaque": b.splats,
                "opacity x 0.5": Splats(b.splats.positions_m, b.splats.scales, b.splats.rotations,
                                        0.5 * b.splats.opacity, b.splats.sh, b.splats.labels, "linear")}
    cases = [(f"MOR {m}", Fog.from_mor(float(m))) for m in (3000, 1000, 300, 100, 30)]
    cases += [(k, v) for k, v in media.items() if k != "fog MOR 150"]
    print("\n## per-splat fog vs the exact form (build view; 8-bit sRGB)\n")
    print("| splats | medium | PSNR all | PSNR edges | PSNR sky | PSNR rest | max err | pixels > 1 code |")
    print("|---|---|---|---|---|---|---|---|")
    for vname, s in variants.items():
        for mname, fog in cases:
            ex = render_fog(s, fog, b.intrinsics, p0, airlight=A_LIN, background=bg, method="exact")
            ps = render_fog(s, fog, b.intrinsics, p0, airlight=A_LIN, background=bg, method="per_splat")
            e8, s8 = ex.foggy_rgb_srgb, ps.foggy_rgb_srgb
            sky, edge, rest = _pixel_classes(ex)
            err = np.abs(e8.astype(int) - s8).max(axis=-1)
            print(f"| {vname} | {mname} | {_psnr_u8(e8, s8):.1f} | {_psnr_u8(e8, s8, edge):.1f} | "
                  f"{_psnr_u8(e8, s8, sky):.1f} | {_psnr_u8(e8, s8, rest):.1f} | {err.max()} | "
                  f"{100 * (err > 1).mean():.2f} % |")
    big = _built(stride=8)  # 16x fewer, larger splats: more depth within one splat
    for mname, fog in cases[1:4] + cases[5:6]:
        ex = render_fog(big.splats, fog, big.intrinsics, p0, airlight=A_LIN, background=bg, method="exact")
        ps = render_fog(big.splats, fog, big.intrinsics, p0, airlight=A_LIN, background=bg, method="per_splat")
        e8, s8 = ex.foggy_rgb_srgb, ps.foggy_rgb_srgb
        err = np.abs(e8.astype(int) - s8).max(axis=-1)
        print(f"| {len(big.splats)} larger (every 8th pixel) | {mname} | {_psnr_u8(e8, s8):.1f} | | | | "
              f"{err.max()} | {100 * (err > 1).mean():.2f} % |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    ap.add_argument("--accuracy", action="store_true", help="print the accuracy tables instead")
    ap.add_argument("--figures", action="store_true", help="with --accuracy: write docs/figures/splat")
    args = ap.parse_args()
    if args.threads is not None:
        import numba

        numba.set_num_threads(args.threads)
    if args.accuracy:
        accuracy(args.figures)
        accuracy_per_splat()
    else:
        bench(args.reps)


if __name__ == "__main__":
    main()
