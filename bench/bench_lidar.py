"""Benchmark of LiDAR fog (median of several runs). Not a test; run: python bench/bench_lidar.py
[--rounds 15]"""

from __future__ import annotations

import argparse
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from fogsim.cli.common import nonnegative_int
from fogsim.lidar import fog_points
from fogsim.physics import Fog

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lidar" / "kitti_000000.bin"


def _median_ms(cases, rounds=15):
    """Median ms of each case, measured interleaved: every case once per round (after a warm-up
    call each), so no case profits from a tight loop's warm caches or another's quiet moment."""
    for _, fn, _ in cases:
        fn()  # warm-up (JIT, cached soft-return table)
    times = {name: [] for name, _, _ in cases}
    for r in range(rounds):
        for name, fn, every in cases:
            if r % every:
                continue
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return [(name, 1e3 * float(np.median(times[name]))) for name, _, _ in cases]


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="Benchmark of LiDAR fog: median of interleaved rounds (not a test).")
    ap.add_argument("--rounds", type=nonnegative_int("--rounds", 1), default=15,
                    help="interleaved rounds (the median is reported)")
    return ap.parse_args(argv)


def main(argv=None) -> None:
    args = parse_args(argv)
    if DATA.is_file():
        pc = np.fromfile(DATA, np.float32).reshape(-1, 4)
        src = "KITTI 000000"
    else:
        rng = np.random.default_rng(0)
        pc = np.hstack([rng.uniform(-60, 60, (115384, 3)), rng.uniform(0, 0.99, (115384, 1))])
        pc = pc.astype(np.float32)
        src = "synthetic"
    n = pc.shape[0]
    try:
        cpu = [ln.split(":", 1)[1].strip() for ln in subprocess.run(
            ["lscpu"], capture_output=True, text=True).stdout.splitlines()
            if ln.startswith("Model name")][0]
    except Exception:  # noqa: BLE001
        cpu = platform.processor()
    fog = Fog.from_mor(50)
    rng_alpha = np.random.default_rng()
    cases = [  # (name, call, every k-th round: the slow reference runs less often)
        ("numpy floor: one pass (norm of xyz)",
         lambda: np.sqrt(np.einsum("ij,ij->i", pc[:, :3], pc[:, :3])), 1),
        ("physical, no noise", lambda: fog_points(pc, fog, intensity_scale="unit"), 1),
        ("physical, range noise (rng)",
         lambda: fog_points(pc, fog, intensity_scale="unit", rng=np.random.default_rng(0)), 1),
        ("physical, new alpha each call (table miss)",
         lambda: fog_points(pc, Fog(sigma_t_per_m=0.06 + 1e-6 * rng_alpha.random()),
                            intensity_scale="unit"), 1),
    ]
    for mor in (50, 20):
        f = Fog.from_mor(mor)
        cases.append((f"waveform (received signal), strongest, MOR {mor} m",
                      lambda f=f: fog_points(pc, f, config="lidar_waveform", intensity_scale="unit",
                                             rng=0), 1))
    cases += [
        ("waveform, dual returns, MOR 50 m",
         lambda: fog_points(pc, fog, config="lidar_waveform", return_mode="dual",
                            intensity_scale="unit", rng=0), 1),
        ("waveform, new alpha each call (tables rebuilt)",
         lambda: fog_points(pc, Fog(sigma_t_per_m=0.06 + 1e-6 * rng_alpha.random()),
                            config="lidar_waveform", intensity_scale="unit", rng=0), 1),
        ("reference mode (vectorised, v4, gain)",
         lambda: fog_points(pc, fog, mode="reference", intensity_scale="unit"), 3),
    ]
    rows = _median_ms(cases, args.rounds)
    print(f"# LiDAR fog benchmark: {src}, {n} points, MOR 50 m, HDL-64E preset")
    print(f"# CPU: {cpu}; numpy {np.__version__}; one thread; cases interleaved, "
          f"median of {args.rounds} rounds")
    print(f"{'case':48s} {'ms/scan':>9s} {'Mpoints/s':>10s}")
    for name, ms in rows:
        print(f"{name:48s} {ms:9.2f} {n / ms / 1e3:10.1f}")
    print(f"{'reference LiDAR_fog_sim simulate_fog (measured)':48s} {'781-951':>9s} "
          f"{n / 866 / 1e3:10.2f}")


if __name__ == "__main__":
    main()
