"""LiDAR fog against fog-chamber measurements and as clutter on real scans (docs/lidar_validation.md).

1. Fog chamber: detection range of 10 % and 90 % targets at MOR 20/30/50 m, fogsim (every mode)
   against the SeeingThroughFog chamber fit d = ln((I + g_s)/n)/(2 beta).
2. Clutter: share and range distribution of fog returns per MOR on real scans
   (../shared/data/lidar; skipped when absent), per mode.
3. SeeingThroughFog splits (optional, ``--stf-root``): fog clutter of the recorded dense/light fog
   frames (extracted as SeeingThroughFog's ``extract_fog.py`` does: 1.75-10 m, z > -1 m, the ego
   box removed) against fogsim applied to the clear frames, per visibility bin.

Run: ``python scripts/lidar_validation.py [--out results.json] [--figure docs/figures/lidar_clutter.png]
[--stf-root ~/datasets/DENSE/SeeingThroughFog]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from fogsim.lidar import fog_points
from fogsim.lidar.validation import detection_range_m, stf_chamber_range_m
from fogsim.physics import Fog

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lidar"
MORS_CHAMBER = (20, 30, 50)
MORS_CLUTTER = (300, 200, 150, 100, 80, 50, 30, 20)
#: (preset, config, return mode, chamber fit)
CHAMBER_RUNS = (
    ("hdl64", "lidar_waveform", "strongest", "hdl64-s2"),
    ("hdl64-s3d", "lidar_waveform", "strongest", "hdl64-s3d"),
    ("hdl64", "lidar_physical", "strongest", "hdl64-s2"),
)


def chamber(beams: int = 300) -> list[dict]:
    rows = []
    for preset, config, ret, fit in CHAMBER_RUNS:
        for mor in MORS_CHAMBER:
            fog = Fog.from_mor(mor)
            for rho in (0.1, 0.9):
                d = detection_range_m(rho, fog, preset, config, beams=beams, step_m=0.25,
                                      return_mode=ret)
                ref = float(stf_chamber_range_m(rho, fog.sigma_t_per_m, fit))
                rows.append({"preset": preset, "config": config, "return_mode": ret, "fit": fit,
                             "mor_m": mor, "reflectivity": rho, "fogsim_m": d, "chamber_fit_m": ref,
                             "error": d / ref - 1.0})
    return rows


def _scans() -> list[tuple[str, np.ndarray, str, str]]:
    from fogsim.io.pointcloud import read_points

    out = []
    for name, sensor in (("kitti_000000.bin", "hdl64"),
                         ("n015-2018-07-24-11-22-45+0800__LIDAR_TOP__1532402927647951.pcd.bin", "hdl32")):
        p = DATA / name
        if p.is_file():
            pc = read_points(p)
            out.append((name, pc.points, sensor, pc.intensity_scale))
    return out


def clutter(seed: int = 0) -> list[dict]:
    rows = []
    for name, pts, sensor, scale in _scans():
        for config in ("lidar_waveform", "lidar_physical", "hahner_2021"):
            for mor in MORS_CLUTTER:
                t = time.perf_counter()
                res = fog_points(pts, Fog.from_mor(mor), sensor, config, intensity_scale=scale,
                                 rng=seed)
                dt = time.perf_counter() - t
                fog = res.labels_out == 2
                r = np.linalg.norm(res.points[fog, :3].astype(np.float64), axis=1)
                hist, edges = np.histogram(r, bins=np.arange(0, 15.5, 0.5))
                rows.append({"scan": name, "sensor": sensor, "config": config, "mor_m": mor,
                             "share": float(fog.mean()) if fog.size else 0.0,
                             "lost": float(np.mean(res.labels == 3)),
                             "range_p5_p50_p95_m": ([float(v) for v in np.percentile(r, [5, 50, 95])]
                                                    if r.size else None),
                             "hist": hist.tolist(), "edges": edges.tolist(), "seconds": dt})
    return rows


def max_step(rows: list[dict], scan: str, config: str) -> float:
    """Largest ratio of fog-return shares between neighbouring MOR 100/80/50/30."""
    s = {r["mor_m"]: r["share"] for r in rows if r["scan"] == scan and r["config"] == config}
    seq = [s[m] for m in (100, 80, 50, 30)]
    steps = [b / a if a > 0 else (math.inf if b > 0 else 1.0) for a, b in zip(seq, seq[1:])]
    return max(steps)


# ---------------------------------------------------------------- SeeingThroughFog harness


def stf_fog_points(points: np.ndarray) -> np.ndarray:
    """Fog clutter of one SeeingThroughFog frame, as ``extract_fog.py``: points at 1.75-10 m,
    z > -1 m, outside the ego box (|x| < 2.5 m and |y| < 1.2 m)."""
    r = np.linalg.norm(points[:, :3], axis=1)
    ego = (np.abs(points[:, 0]) < 2.5) & (np.abs(points[:, 1]) < 1.2)
    return points[(r >= 1.75) & (r <= 10.0) & (points[:, 2] > -1.0) & ~ego]


def read_stf_split(root: Path, split: str, limit: int | None = None) -> list[np.ndarray]:
    """Frames of a SeeingThroughFog split file (``splits/<split>.txt``: ``<sequence>,<frame>`` per
    line) from ``lidar_hdl64_strongest/<sequence>_<frame>.bin`` (float32 x, y, z, intensity, ring)."""
    lines = (root / "splits" / f"{split}.txt").read_text().split()
    frames = []
    for line in lines[:limit]:
        seq, frame = line.strip().split(",")
        p = root / "lidar_hdl64_strongest" / f"{seq}_{frame}.bin"
        if p.is_file():
            frames.append(np.fromfile(p, np.float32).reshape(-1, 5))
    return frames


def stf_compare(root: Path, limit: int = 50, seed: int = 0) -> dict:
    """Clutter counts and range/intensity histograms: recorded fog splits against fogsim on the
    clear split, at the visibility each fog split stands for (dense: MOR 30 m, light: 100 m --
    SeeingThroughFog's labels give visibility ranges, not one value per frame)."""
    out = {}
    bins_r = np.arange(1.75, 10.25, 0.5)
    bins_i = np.linspace(0, 1, 21)
    clear = read_stf_split(root, "clear_day", limit)
    for split, mor in (("dense_fog_day", 30.0), ("light_fog_day", 100.0)):
        rec = [stf_fog_points(f) for f in read_stf_split(root, split, limit)]
        sim = [stf_fog_points(fog_points(f, Fog.from_mor(mor), "hdl64-s3d", "lidar_waveform",
                                         intensity_scale="uint8", rng=seed).points) for f in clear]
        for tag, clouds in (("recorded", rec), ("fogsim", sim)):
            if not clouds:
                continue
            allp = np.concatenate(clouds)
            r = np.linalg.norm(allp[:, :3], axis=1)
            inten = allp[:, 3] / (255.0 if allp[:, 3].max(initial=0) > 1 else 1.0)
            out[f"{split}/{tag}"] = {"frames": len(clouds), "points_per_frame": len(allp) / len(clouds),
                                     "range_hist": np.histogram(r, bins_r)[0].tolist(),
                                     "intensity_hist": np.histogram(inten, bins_i)[0].tolist()}
    return out


# ---------------------------------------------------------------- report


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scans = sorted({r["scan"] for r in rows})
    if not scans:
        return
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    scan = scans[0]
    for ax, config in zip(axes, ("lidar_waveform", "lidar_physical", "hahner_2021")):
        for r in rows:
            if r["scan"] == scan and r["config"] == config and r["mor_m"] in (100, 50, 30, 20):
                e = np.asarray(r["edges"])
                ax.step(e[:-1], r["hist"], where="post", label=f"MOR {r['mor_m']} m ({100 * r['share']:.1f} %)")
        ax.set_title(f"{config}: fog returns on {scan.split('.')[0]}")
        ax.set_xlabel("range of fog returns, m")
        ax.set_ylabel("points per 0.5 m")
        ax.legend(fontsize=8)
    from fogsim.io.atomic import atomic_path

    with atomic_path(path) as tmp:  # creates a missing folder; the PNG appears whole or not at all
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".").lower() or "png")
    plt.close(fig)


def check_outputs(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse, before any work, an ``--out`` / ``--figure`` path that cannot be written (a folder,
    a file in the way of its folder, a read-only folder); a missing folder is created when the
    file is written (atomically)."""
    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_path

    try:
        for opt, p in (("--out", args.out), ("--figure", args.figure)):
            if p is not None:
                check_output_path(p, opt)
    except FogsimInputError as exc:
        ap.error(str(exc))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None, help="results as JSON")
    ap.add_argument("--figure", type=Path, default=None, help="clutter histograms (PNG)")
    ap.add_argument("--beams", type=int, default=300, help="beams per range in the chamber check")
    ap.add_argument("--stf-root", type=Path, default=None,
                    help="SeeingThroughFog root (splits/, lidar_hdl64_strongest/)")
    ap.add_argument("--stf-frames", type=int, default=50)
    args = ap.parse_args(argv)
    check_outputs(ap, args)
    ch = chamber(args.beams)
    print("| preset | mode | fit | MOR m | reflectivity | fogsim m | chamber fit m | error |")
    print("|---|---|---|---|---|---|---|---|")
    for r in ch:
        print(f"| {r['preset']} | {r['config']} ({r['return_mode']}) | {r['fit']} | {r['mor_m']} | "
              f"{r['reflectivity']:.1f} | {r['fogsim_m']:.2f} | {r['chamber_fit_m']:.2f} | "
              f"{100 * r['error']:+.0f} % |")
    cl = clutter()
    if cl:
        print("\n| scan | mode | MOR m | fog returns | lost | fog range p5/p50/p95 m | s |")
        print("|---|---|---|---|---|---|---|")
        for r in cl:
            p = r["range_p5_p50_p95_m"]
            pr = "/".join(f"{v:.2f}" for v in p) if p else "-"
            print(f"| {r['scan'][:12]} | {r['config']} | {r['mor_m']} | {100 * r['share']:.2f} % | "
                  f"{100 * r['lost']:.1f} % | {pr} | {r['seconds'] * 1e3:.0f} ms |")
        for scan in sorted({r["scan"] for r in cl}):
            for config in ("lidar_waveform", "lidar_physical", "hahner_2021"):
                print(f"largest step MOR 100/80/50/30, {scan[:12]}, {config}: "
                      f"{max_step(cl, scan, config):.2f}x")
        if args.figure:
            figure(cl, args.figure)
    else:
        print("clutter: skipped (no scans in ../shared/data/lidar)")
    stf = stf_compare(args.stf_root, args.stf_frames) if args.stf_root else None
    if stf:
        print(json.dumps(stf, indent=1))
    if args.out:
        from fogsim.io.atomic import atomic_write_text

        atomic_write_text(args.out, json.dumps({"chamber": ch, "clutter": cl, "stf": stf}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
