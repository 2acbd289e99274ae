"""``fogsim lidar`` and ``fogsim lidar-power``: fog on point-cloud files, power curves."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimInputError


def _fog_from_args(args):
    from fogsim.physics import Fog  # noqa: PLC0415

    if args.mor is not None and args.alpha is not None:
        raise FogsimInputError("--mor and --alpha: give one of them")
    if args.alpha is not None:
        return Fog(sigma_t_per_m=args.alpha)
    if args.mor is None:
        raise FogsimInputError("--mor: expected the meteorological optical range in metres")
    if not args.mor > 0:
        raise FogsimInputError(f"--mor={args.mor}: expected a MOR > 0 m")
    return Fog.from_mor(args.mor)


def _run_lidar(args) -> int:
    from fogsim.io.atomic import atomic_path  # noqa: PLC0415
    from fogsim.io.pointcloud import read_points, write_points  # noqa: PLC0415
    from fogsim.lidar import fog_points, get_sensor  # noqa: PLC0415

    fog = _fog_from_args(args)
    sensor = get_sensor(args.sensor)
    cloud = read_points(args.input, format=args.format)
    scale = args.intensity_scale or cloud.intensity_scale
    rng = None if args.no_noise else np.random.default_rng(args.seed)
    res = fog_points(cloud.points, fog, sensor=sensor, mode=args.mode, intensity_scale=scale,
                     rng=rng, lost="keep" if args.keep_lost else "drop",
                     return_mode=args.return_mode)
    out_scale = "uint8" if args.mode == "reference" else scale
    write_points(args.output, res.points, columns=cloud.columns, format=args.out_format,
                 intensity_scale=out_scale if out_scale != "auto" else "unit")
    if args.labels:
        with atomic_path(args.labels) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, res.labels_out)
    if args.plot:
        from fogsim.lidar.plots import plot_fog_result  # noqa: PLC0415

        plot_fog_result(args.plot, cloud.points, res,
                        title=f"{Path(args.input).name}: MOR {fog.mor_m:.0f} m, {sensor.model}, "
                              f"{args.mode} mode")
    c = res.counts()
    print(f"{args.output}: {res.points.shape[0]} points; " +
          ", ".join(f"{k} {v}" for k, v in c.items()))
    return 0


def _run_power(args) -> int:
    from fogsim.lidar import DEFAULT_SOFT_GAIN, get_sensor  # noqa: PLC0415
    from fogsim.lidar.plots import plot_power  # noqa: PLC0415

    fog = _fog_from_args(args)
    if not args.plot:
        raise FogsimInputError("--plot: expected an output .png path")
    plot_power(args.plot, fog, get_sensor(args.sensor), soft_gain=DEFAULT_SOFT_GAIN)
    print(args.plot)
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("lidar", help="add fog to a LiDAR point cloud",
                              description="Fog a point cloud (.bin, .pcd.bin, .pcd, .ply, "
                                          ".las/.laz, .npy) with the Hahner et al. 2021 model.")
    p.add_argument("input", help="input point cloud")
    p.add_argument("-o", "--output", required=True, help="output point cloud")
    p.add_argument("--mor", type=float, help="meteorological optical range, m")
    p.add_argument("--alpha", type=float, help="extinction alpha, 1/m (instead of --mor)")
    p.add_argument("--sensor", default="hdl64", help="sensor preset (default hdl64)")
    p.add_argument("--mode", choices=("physical", "reference"), default="physical")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the range noise (default 0: reproducible runs)")
    p.add_argument("--no-noise", action="store_true",
                   help="no range noise (physical mode: fog returns exactly at the soft-return peak)")
    p.add_argument("--intensity-scale", dest="intensity_scale",
                   choices=("unit", "uint8", "uint16", "waymo_tanh", "auto"),
                   help="intensity convention of the input (default: the format's)")
    p.add_argument("--return-mode", dest="return_mode", choices=("strongest", "last"),
                   default="strongest")
    p.add_argument("--keep-lost", action="store_true", help="keep lost points (intensity 0)")
    p.add_argument("--format", help="input format (default: from the name)")
    p.add_argument("--out-format", dest="out_format", help="output format (default: from name)")
    p.add_argument("--labels", help="write per-point labels (uint8 .npy) of the output rows")
    p.add_argument("--plot", help="write a PNG: BEV before/after by label + fog-range histogram")
    p.set_defaults(func=_run_lidar)

    q = subparsers.add_parser("lidar-power", help="plot received power of hard and fog returns")
    q.add_argument("--mor", type=float)
    q.add_argument("--alpha", type=float)
    q.add_argument("--sensor", default="hdl64")
    q.add_argument("--plot", required=True, help="output PNG")
    q.set_defaults(func=_run_power)
