"""Benchmark of heterogeneous fog fields (median of several runs, one thread). Not a test; run:
``python bench/bench_field.py`` (``--quick`` for fewer repetitions).

Cases (the targets of issue 11, one core):

* camera: the optical depth of every pixel ray of a 2048 x 1024 image through a 128^3 field
  (fBm banks over a 600 m x 600 m x 121 m box; a pinhole camera 1.5 m above the ground, ground
  distances up to 300 m, the sky to the box exit) -- 64-step march <= 150 ms;
* LiDAR: 115,200 beams (64 x 1800, -24.9 .. +2 deg) through the same field, ground hits up to
  120 m -- <= 10 ms; and the whole ``fog_points`` on the KITTI 000000 scan through the field (the
  fused beam kernel) against the generic per-beam path and the homogeneous fog, interleaved;
* advection: one semi-Lagrangian step of the 128^3 field -- <= 20 ms;
* transport (issue 19, ``--advection`` runs only these): one mass-conserving step (flux-form,
  non-uniform wind: solid-body rotation plus a vertical wave, with diffusion) of the 128^3 field
  -- <= 50 ms on the 2 cores -- interleaved with the uniform-wind semi-Lagrangian step and a
  ``scipy.ndimage.map_coordinates`` (order 1) backtrace of the same non-uniform wind.

Baselines in the same run: the numpy midpoint march the path tracer's GridFog used before
(half-voxel steps; on a 1/32 row subset of the image, scaled), and ``scipy.ndimage.shift``
(order 1) for advection.
"""

from __future__ import annotations

import os

# the kernels are single-threaded; only the transport step (prange) may use a second thread
os.environ.setdefault("NUMBA_NUM_THREADS", "2")  # (before numba is imported)

import argparse
import time

import numpy as np

from fogsim.cpuinfo import cpu_name
from fogsim.physics import Fog
from fogsim.physics.field import FogField, advect, fbm_banks


def _median_ms(fn, reps: int) -> float:
    fn()  # warm-up (JIT / numba cache load)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def numpy_march(field: FogField, o: np.ndarray, u: np.ndarray, d: np.ndarray,
                steps: int | None = None) -> np.ndarray:
    """The former ``GridFog._march`` (numpy midpoint rule in steps of half the smallest voxel,
    trilinear by scipy map_coordinates): the baseline; ``steps``: that many steps per ray instead
    (the same work as the kernel's march)."""
    from scipy.ndimage import map_coordinates

    lo, hi = np.asarray(field.bounds_min_m), np.asarray(field.bounds_max_m)
    step = 0.5 * float(((hi - lo) / np.asarray(field.density.shape[::-1])).min())
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u
        t0 = np.where(u != 0, (lo - o) * inv, -np.inf)
        t1 = np.where(u != 0, (hi - o) * inv, np.inf)
    inside_axis = (u != 0) | ((o >= lo) & (o <= hi))
    tn = np.maximum(np.max(np.where(inside_axis, np.minimum(t0, t1), np.inf), axis=-1), 0.0)
    tf = np.minimum(np.min(np.where(inside_axis, np.maximum(t0, t1), -np.inf), axis=-1), d)
    length = np.where(tf > tn, tf - tn, 0.0)
    n_steps = steps or max(1, int(np.ceil(float(length.max(initial=0.0)) / step)))
    frac = (np.arange(n_steps) + 0.5) / n_steps
    pts = o[:, None, :] + (tn[:, None] + frac[None, :] * length[:, None])[..., None] * u[:, None, :]
    uu = (pts.reshape(-1, 3) - lo) / (hi - lo)
    nz, ny, nx = field.density.shape
    coords = np.stack([uu[:, 2] * nz - 0.5, uu[:, 1] * ny - 0.5, uu[:, 0] * nx - 0.5])
    v = map_coordinates(field.density, coords, order=1, mode="nearest").reshape(pts.shape[:-1])
    return field.fog.sigma_t_per_m * v.sum(axis=1) * length / n_steps


def camera_rays(width: int = 2048, height: int = 1024):
    from fogsim.camera import Intrinsics
    from fogsim.image import ImageGeometry

    k = Intrinsics(fx=2262.0, fy=2262.0, cx=(width - 1) / 2, cy=(height - 1) / 2)
    geo = ImageGeometry.from_distance(np.zeros((height, width)), k, camera_height_m=1.5)
    u = geo.world_directions((height, width))
    with np.errstate(divide="ignore"):
        d = np.where(u[..., 2] < 0, np.minimum(1.5 / -u[..., 2], 300.0), np.inf)
    return geo.origin_m, np.ascontiguousarray(u), d


def lidar_beams():
    el = np.deg2rad(np.linspace(-24.9, 2.0, 64))
    az = np.linspace(-np.pi, np.pi, 1800, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    u = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    with np.errstate(divide="ignore"):
        d = np.where(u[:, 2] < 0, np.minimum(1.7 / -u[:, 2], 120.0), 120.0)
    return np.array([0.0, 0.0, 1.7]), np.ascontiguousarray(u), d


KITTI = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data", "lidar",
                     "kitti_000000.bin")


class _Generic:
    """The field seen only through the FogMedium protocol (no ``lidar_beams``): fog_points' generic
    per-beam path (numpy directions, ``optical_depth_along``, ``extinction_per_m`` and
    ``backscatter_per_m_sr`` at the near points) -- the path every field took before the fused
    kernel: the baseline."""

    def __init__(self, field: FogField) -> None:
        self._f = field

    def __getattr__(self, name: str):
        if name == "lidar_beams":
            raise AttributeError(name)
        return getattr(self._f, name)


def lidar_scan_rows(field: FogField, reps: int) -> list[tuple[str, float, str, str]]:
    """The whole ``fog_points`` on the KITTI 000000 scan (115,384 points; a synthetic cloud of the
    same size without the file), sensor 1.73 m up, HDL-64E: through the field (the fused beam
    kernel, ``FogField.lidar_beams``), through the same field by the generic path, and the
    homogeneous fog -- interleaved (one call of each in turn), median of all the calls; CPU time of
    this thread (the machine is shared)."""
    from fogsim.lidar import fog_points

    if os.path.isfile(KITTI):
        pc = np.fromfile(KITTI, np.float32).reshape(-1, 4)
    else:
        rng = np.random.default_rng(0)
        pc = np.c_[rng.uniform(-60, 60, (115384, 2)), rng.uniform(-1.7, 1.0, 115384),
                   rng.uniform(0, 0.99, 115384)].astype(np.float32)
    pose = (0.0, 0.0, 1.73)
    cases = {"LiDAR scan: fog_points through the field (auto: table)": lambda: fog_points(
                 pc, field, intensity_scale="unit", sensor_to_world=pose),
             "LiDAR scan: fog_points, field_beams='table'": lambda: fog_points(
                 pc, field, intensity_scale="unit", sensor_to_world=pose, field_beams="table"),
             "LiDAR scan: fog_points, field_beams='exact'": lambda: fog_points(
                 pc, field, intensity_scale="unit", sensor_to_world=pose, field_beams="exact"),
             "LiDAR scan: the same, generic path (before)": lambda: fog_points(
                 pc, _Generic(field), intensity_scale="unit", sensor_to_world=pose),
             "LiDAR scan: fog_points, homogeneous fog": lambda: fog_points(
                 pc, field.fog, intensity_scale="unit")}
    for fn in cases.values():
        fn()  # warm-up
    ts: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(3 * reps):
        for k, fn in cases.items():
            t = time.thread_time()
            fn()
            ts[k].append(time.thread_time() - t)
    rows = [(k, 1e3 * float(np.median(v)), f"{pc.shape[0]}", "<= 10" if i == 0 else "")
            for i, (k, v) in enumerate(ts.items())]
    t = np.eye(4)
    t[:3, 3] = pose
    ex = field.lidar_beams(pc, t, 1.0, method="exact")[0]
    e = np.abs(field.lidar_beams(pc, t, 1.0, method="table")[0] - ex)
    print(f"# LiDAR table vs exact, |tau error| p99 {np.quantile(e, 0.99):.1e} max {e.max():.1e}")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--advection", action="store_true", help="only the transport cases (issue 19)")
    args = ap.parse_args()
    if args.advection:
        return
    reps = 3 if args.quick else 7
    fog = Fog.from_mor(150.0)
    field = fbm_banks(fog, np.random.default_rng(0), shape=(128, 128, 128), extent_m=300.0, top_m=120.0)
    m64 = field.with_steps(64)
    rows: list[tuple[str, float, str, str]] = []

    o, u, d = camera_rays()
    n_px = d.size
    rows.append(("camera 2048x1024: 64-step march", _median_ms(lambda: m64.optical_depth_along(o, u, d), reps),
                 f"{n_px}", "<= 150"))
    rows.append(("camera 2048x1024: exact (cell DDA)", _median_ms(lambda: field.optical_depth_along(o, u, d), 2),
                 f"{n_px}", ""))
    sub = slice(None, None, 32)  # every 32nd row: 1/32 of the rays, in the numpy baseline's memory
    us, ds = u[sub].reshape(-1, 3), d[sub].reshape(-1)
    oo = np.broadcast_to(o, us.shape)
    t_np = _median_ms(lambda: numpy_march(field, oo, us, ds), 1) * (n_px / ds.size)
    rows.append(("camera: numpy march (old GridFog, 1/32 scaled)", t_np, f"{n_px}", ""))
    t_np64 = _median_ms(lambda: numpy_march(field, oo, us, ds, 64), 1) * (n_px / ds.size)
    rows.append(("camera: numpy 64-step march (1/32 scaled)", t_np64, f"{n_px}", ""))
    ref = field.optical_depth_along(oo, us, ds)
    err64 = np.abs(m64.optical_depth_along(oo, us, ds) - ref).max()
    errnp = np.abs(numpy_march(field, oo, us, ds) - ref).max()

    ol, ul, dl = lidar_beams()
    rows.append(("LiDAR 115k beams: 64-step march", _median_ms(lambda: m64.optical_depth_along(ol, ul, dl), reps),
                 f"{dl.size}", "<= 10"))
    rows.append(("LiDAR 115k beams: exact (cell DDA)", _median_ms(lambda: field.optical_depth_along(ol, ul, dl), reps),
                 f"{dl.size}", "<= 10"))
    m16 = field.with_steps(16)
    rows.append(("LiDAR 115k beams: 16-step march", _median_ms(lambda: m16.optical_depth_along(ol, ul, dl), reps),
                 f"{dl.size}", ""))
    olb = np.broadcast_to(ol, ul.shape)
    rows.append(("LiDAR: numpy march (old GridFog)", _median_ms(lambda: numpy_march(field, olb, ul, dl), 1),
                 f"{dl.size}", ""))
    rows.append(("LiDAR: numpy 64-step march", _median_ms(lambda: numpy_march(field, olb, ul, dl, 64), 3),
                 f"{dl.size}", ""))

    rows += lidar_scan_rows(field, reps)

    wind = np.array([3.0, 1.0, 0.0])
    rows.append(("advect 128^3, one step (0.1 s)", _median_ms(lambda: advect(field, wind, 0.1), reps),
                 f"{field.density.size}", "<= 20"))
    rows.append(("advect 128^3 + diffusion 0.5 m^2/s", _median_ms(lambda: advect(field, wind, 0.1, 0.5), reps),
                 f"{field.density.size}", ""))

    def scipy_shift():
        from scipy.ndimage import shift

        vx, vy, _ = field.voxel_size_m
        return shift(field.density, (0.0, 0.1 * wind[1] / vy, 0.1 * wind[0] / vx), order=1, mode="nearest")

    rows.append(("advect: scipy.ndimage.shift (order 1)", _median_ms(scipy_shift, reps),
                 f"{field.density.size}", ""))

    print("# Heterogeneous fog field benchmark (fogsim.physics.field)")
    print(f"# CPU: {cpu_name()}; numpy {np.__version__}; NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}")
    print(f"# field: fbm_banks 128^3 over {field.bounds_min_m} .. {field.bounds_max_m}, "
          f"voxel {tuple(round(v, 2) for v in field.voxel_size_m)} m")
    print(f"{'case':50s} {'ms':>9s} {'items':>9s} {'target ms':>10s}")
    for name, ms, n, target in rows:
        print(f"{name:50s} {ms:9.1f} {n:>9s} {target:>10s}")
    print(f"# camera subset, max |tau - exact|: 64-step {err64:.2e}, numpy march {errnp:.2e}")


if __name__ == "__main__":
    main()


# ---------------------------------------------------------------------------------------------
# Fast camera path (fogsim.physics._field_image.optical_depth_image; docs/heterogeneous.md#fast-camera-path)
# ---------------------------------------------------------------------------------------------
# The camera case again, through the image-plane path (coarse ray tables every 4th pixel, 64
# samples each, blended bilinearly) against the 64-step march and the exact integrator, in one
# run: interleaved (image, march, exact, one distance map after the other, each call after a
# 64 MiB cache-evicting pass), over 3 distance maps; the median of all the calls of a method.
# Set FOGSIM_BENCH_FIELD_ACCURACY=1 to also print the accuracy table of the generators' fields.

def street_distances(u: np.ndarray, height_m: float = 1.5) -> np.ndarray:
    """A street of facades 10 .. 150 m ahead (3 .. 40 m tall, 64 columns wide), the ground below,
    the sky above: a distance map with depth edges."""
    w = u.shape[1]
    rng = np.random.default_rng(5)
    nb = -(-w // 64)
    D = np.repeat(rng.uniform(10, 150, nb), 64)[None, :w]
    h = np.repeat(rng.uniform(3, 40, nb), 64)[None, :w]
    ux, uz = u[..., 0], u[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(uz < 0, height_m / -uz, np.inf)
        facade = np.where((height_m + D * uz / ux <= h) & (ux > 0), D / ux, np.inf)
    return np.minimum(ground, facade)


def camera_distance_maps(u: np.ndarray, d: np.ndarray) -> dict[str, np.ndarray]:
    """The 3 maps: the road (ground up to 300 m, the sky), a near wall (ground up to 80 m), the
    street of facades."""
    return {"road": d, "near80": np.where(np.isinf(d), np.inf, np.minimum(d, 80.0)),
            "street": street_distances(u)}


def _t_err(tau: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    e = np.abs(np.exp(-tau) - np.exp(-ref))
    return float(e.max()), float(np.quantile(e, 0.99))


def fast_camera_main() -> None:
    import sys

    from fogsim.physics._field_image import optical_depth_image

    quick = "--quick" in sys.argv
    if "--advection" in sys.argv:
        return
    reps = 3 if quick else 7
    fog = Fog.from_mor(150.0)
    field = fbm_banks(fog, np.random.default_rng(0), shape=(128, 128, 128), extent_m=300.0, top_m=120.0)
    m64 = field.with_steps(64)
    o, u, d = camera_rays()
    maps = camera_distance_maps(u, d)
    evict = np.zeros(64 << 17)  # 64 MiB

    def image(dist, uu=u):
        return optical_depth_image(field, o, uu, dist, stride=4, samples=64)

    methods = {"fast image path (stride 4, 64 samples)": image,
               "64-step march": lambda dist, uu=u: m64.optical_depth_along(o, uu, dist),
               "exact (cell DDA)": lambda dist, uu=u: field.optical_depth_along(o, uu, dist)}
    for fn in methods.values():  # warm-up (JIT / numba cache load)
        fn(d[:8], u[:8])
    times = {name: {m: [] for m in maps} for name in methods}
    results: dict[tuple[str, str], np.ndarray] = {}
    for rep in range(reps):
        for mname, dist in maps.items():
            for name, fn in methods.items():
                if name.startswith("exact") and rep > 0:
                    continue  # 2.6 s a call: once per map
                evict += 1.0
                t = time.perf_counter()
                tau = fn(dist)
                times[name][mname].append(time.perf_counter() - t)
                results.setdefault((name, mname), tau)
    print()
    print("# Fast camera path: 2048x1024 through the same field, interleaved, 64 MiB evicted before each call")
    print(f"{'case':50s} {'ms':>9s} " + " ".join(f"{m:>9s}" for m in maps) + f" {'target ms':>10s}")
    for name in methods:
        allt = [t for m in maps for t in times[name][m]]
        per = " ".join(f"{1e3 * float(np.median(times[name][m])):9.1f}" for m in maps)
        target = "<= 150" if name.startswith("fast") else ""
        print(f"{'camera: ' + name:50s} {1e3 * float(np.median(allt)):9.1f} {per} {target:>10s}")
    exact = "exact (cell DDA)"
    for name in list(methods)[:2]:
        errs = "; ".join(f"{m} {e[0]:.1e} / {e[1]:.1e}" for m in maps
                         for e in [_t_err(results[(name, m)], results[(exact, m)])])
        print(f"# {name}: max / p99 |t - t_exact|: {errs}")
    if os.environ.get("FOGSIM_BENCH_FIELD_ACCURACY"):
        fast_camera_accuracy(o, u, maps)


def fast_camera_accuracy(o: np.ndarray, u: np.ndarray, maps: dict[str, np.ndarray]) -> None:
    """max / p99 |t - t_exact| of the fast path (a few strides and sample counts) and of the
    64-step march on each generator's field, each distance map (about a minute)."""
    from fogsim.physics._field_image import optical_depth_image
    from fogsim.physics.field import ground_fog, visibility_gradient, worley_patches

    fog = Fog.from_mor(150.0)
    fields = {"fbm_banks (bench)": fbm_banks(fog, np.random.default_rng(0), shape=(128, 128, 128),
                                             extent_m=300.0, top_m=120.0),
              "worley_patches": worley_patches(fog, np.random.default_rng(1)),
              "ground_fog H=8 m, top 40 m": ground_fog(fog, 8.0, 40.0),
              "visibility_gradient 100 -> 600 m": visibility_gradient(Fog.from_mor(100.0), Fog.from_mor(600.0))}
    cfgs = [(4, 64), (8, 64), (4, 128), (2, 64)]
    print()
    print("# accuracy: max / p99 |t - t_exact| over 2048x1024")
    print(f"{'field':34s} {'map':7s} {'64-step march':>17s} " + " ".join(f"{f'{s}/{n}':>17s}" for s, n in cfgs))
    for fname, f in fields.items():
        for mname, dist in maps.items():
            ref = f.optical_depth_along(o, u, dist)
            cols = [_t_err(f.with_steps(64).optical_depth_along(o, u, dist), ref)]
            cols += [_t_err(optical_depth_image(f, o, u, dist, stride=s, samples=n), ref) for s, n in cfgs]
            print(f"{fname:34s} {mname:7s} " + " ".join(f"{a:8.1e}/{b:8.1e}" for a, b in cols))


if __name__ == "__main__":
    fast_camera_main()


# ---------------------------------------------------------------------------------------------
# Fog that moves (issue 19): the mass-conserving transport step (docs/heterogeneous.md#fog-that-moves)
# ---------------------------------------------------------------------------------------------
def rotating_wind(field: FogField, speed_m_per_s: float = 5.0):
    """Solid-body rotation about the box centre (``speed_m_per_s`` at the box's half width) plus a
    vertical wave of 0.3 m/s along x: a non-uniform wind, divergence-free on the faces."""
    lo, hi = np.asarray(field.bounds_min_m), np.asarray(field.bounds_max_m)
    c = 0.5 * (lo + hi)
    om = speed_m_per_s / (0.5 * (hi[0] - lo[0]))

    def wind(x, y, z):
        return (-om * (y - c[1]) + 0 * x, om * (x - c[0]) + 0 * y, 0.3 * np.sin(2 * np.pi * x / 150.0) + 0 * z)
    return wind


def advection_main() -> None:
    """Interleaved rounds (each case once per round, the case order rotated), median wall time
    (and the process CPU time) per case: the conservative step of the prepared transport (one and
    two numba threads), the one-shot ``advect(..., scheme="conservative")`` (the wind put on the
    faces each call), the uniform-wind semi-Lagrangian step (+ diffusion), and the scipy
    ``map_coordinates`` backtrace of the same non-uniform wind (no diffusion, not conservative)."""
    import sys

    import numba
    from scipy.ndimage import map_coordinates

    from fogsim.physics.field import FogTransport

    reps = 5 if "--quick" in sys.argv else 11
    fog = Fog.from_mor(150.0)
    field = fbm_banks(fog, np.random.default_rng(0), shape=(128, 128, 128), extent_m=300.0, top_m=120.0)
    dt, kappa = 0.1, 0.5
    wind = rotating_wind(field)
    tr1 = FogTransport(field, wind, diffusion_m2_per_s=kappa, boundary="clamp", threads=1)
    tr2 = FogTransport(field, wind, diffusion_m2_per_s=kappa, boundary="clamp",
                       threads=min(2, numba.config.NUMBA_NUM_THREADS))
    # the scipy baseline: the departure points of the same wind at the cell centres, precomputed
    x, y, z = field.cell_centres()
    u, v, w = (np.broadcast_to(np.asarray(a, np.float64), field.shape)
               for a in wind(x[None, None, :], y[None, :, None], z[:, None, None]))
    vx, vy, vz = field.voxel_size_m
    nz, ny, nx = field.shape
    gz, gy, gx = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    coords = np.stack([gz - w * dt / vz, gy - v * dt / vy, gx - u * dt / vx])
    uniform = np.array([3.0, 1.0, 0.0])
    cases = {
        "transport step, non-uniform wind + diffusion, 1 thread": lambda: tr1.step(field, dt),
        f"transport step, the same, {tr2.threads} threads": lambda: tr2.step(field, dt),
        "advect(scheme='conservative'), wind to faces each call": lambda: advect(
            field, wind, dt, kappa, scheme="conservative"),
        "advect, uniform wind + diffusion (semi-Lagrangian)": lambda: advect(field, uniform, dt, kappa),
        "scipy map_coordinates backtrace (order 1), no diffusion": lambda: map_coordinates(
            field.density, coords, order=1, mode="nearest"),
    }
    for fn in cases.values():
        fn()  # warm-up (JIT / numba cache load)
    wall: dict[str, list[float]] = {k: [] for k in cases}
    cpu: dict[str, list[float]] = {k: [] for k in cases}
    names = list(cases)
    for r in range(reps):
        for k in names[r % len(names):] + names[:r % len(names)]:
            t, c = time.perf_counter(), time.process_time()
            cases[k]()
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    m0 = tr1.mass(tr1.initial(field))
    rho, q = tr1.step_density(tr1.initial(field), dt)
    print()
    print("# Fog that moves: one 0.1 s step of the 128^3 field (fbm_banks, voxels "
          f"{tuple(round(v, 2) for v in field.voxel_size_m)} m), kappa {kappa} m^2/s, {reps} interleaved rounds")
    print(f"# CPU: {cpu_name()}; load average {os.getloadavg()[0]:.1f}; substeps {tr1.substeps(dt)}")
    print(f"{'case':58s} {'wall ms':>9s} {'cpu ms':>9s} {'target ms':>10s}")
    for i, k in enumerate(names):
        target = "<= 50" if i < 2 else ("<= 20" if k.startswith("advect, uniform") else "")
        print(f"{k:58s} {1e3 * np.median(wall[k]):9.1f} {1e3 * np.median(cpu[k]):9.1f} {target:>10s}")
    print(f"# mass budget of one step: (M1 - M0 - inflow) / M0 = {(tr1.mass(rho) - m0 - q) / m0:.1e}")


if __name__ == "__main__":
    advection_main()
