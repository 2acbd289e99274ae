"""``fogsim lidar`` and ``fogsim lidar-power``: fog on point-cloud files, power curves.

Every output path is validated before any work (format from the name, picture format, not an
input, not another output of the same call); ``main`` runs the call inside
:func:`fogsim.io.atomic.all_or_nothing`, so a failure late in the call leaves no output at all.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from fogsim.cli.common import (
    finite_float, given, nonnegative_int, positive_float, report_after_commit, warn_no_effect,
)
from fogsim.errors import FogsimInputError

EPILOG = """examples:
  fogsim lidar 000000.bin --mor 50 --sensor hdl64 -o foggy.bin --labels labels.npy --plot fog.png
  fogsim lidar survey.las --mor 80 --sensor-origin=500123.4,4182345.6,12.3 -o foggy.las
  fogsim lidar 000000.bin --mor 60 --fog-field banks:coverage=0.5 --fog-seed 3 -o banks.bin --json
  fogsim lidar lidar/SEGMENT.parquet --frame 0 --mor 50 --sensor hdl64 -o waymo.pcd
  fogsim lidar sensors/lidar/315966265259836000.feather --mor 50 --sensor vlp32c -o foggy.feather
  fogsim lidar 1616343528200.bin --format once --mor 50 -o foggy.bin
  fogsim lidar stf_scan.bin --columns 5 --intensity-scale uint8 --sensor hdl64-s3d --mor 50 --out-format nuscenes -o foggy.bin
  fogsim lidar seq/lidar/00.pkl.gz --trust-pickle --mor 50 --sensor pandar64 -o foggy.ply
  fogsim lidar-power --mor 50 --sensor hdl64 --plot power.png
"""


def _xyz_option(option: str):
    """argparse type of ``OPTION X,Y,Z`` (three finite metres); errors name ``option``."""

    def parse(text: str) -> tuple[float, float, float]:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            vals = ()
        if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{option} {text!r}: expected three finite numbers "
                                             f"X,Y,Z in metres (negative first value: "
                                             f"{option}=-1,2,3)")
        return vals  # type: ignore[return-value]

    return parse


#: ``--sensor-origin X,Y,Z`` (metres, in the cloud's frame).
_sensor_origin = _xyz_option("--sensor-origin")


def _fog_from_args(args):
    """The fog, from the fog arguments every command shares (--mor/--beta/--preset, --contrast,
    --angstrom: the extinction at the sensor's wavelength follows the Angstrom law; height fog
    and 3-D fields where the command takes them)."""
    from fogsim.cli.common import fogs_from_args, media_from_args, warn_deprecations  # noqa: PLC0415

    warn_deprecations(args)
    if hasattr(args, "height_fog"):
        return media_from_args(args)[0]
    return fogs_from_args(args)[0]


def _sensor_from_args(args):
    from fogsim.lidar import SENSOR_PRESETS, get_sensor  # noqa: PLC0415

    try:
        return get_sensor(args.sensor)
    except FogsimInputError:
        raise FogsimInputError(f"--sensor {args.sensor}: unknown sensor preset; expected one of "
                               f"{', '.join(sorted(SENSOR_PRESETS))}") from None


#: Picture formats matplotlib writes by itself (Agg, PDF, PS, SVG backends): no external tool.
#: PGF is left out (it needs a TeX installation, xelatex by default), like any format the local
#: matplotlib does not list.
PLOT_FORMATS = ("png", "pdf", "svg", "svgz", "jpg", "jpeg", "tif", "tiff", "webp", "eps", "ps",
                "raw", "rgba")


def _check_plot_path(path: str, param: str = "--plot") -> None:
    from matplotlib.figure import Figure  # noqa: PLC0415

    from fogsim.io.atomic import check_output_path  # noqa: PLC0415

    supported = Figure().canvas.get_supported_filetypes()
    kinds = [k for k in PLOT_FORMATS if k in supported]
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in kinds:
        if not ext:
            what = "no extension"
        elif ext in supported:
            what = f"picture format {ext!r} needs tools outside matplotlib (pgf: a TeX installation)"
        else:
            what = f"picture format {ext!r} is not supported by matplotlib"
        raise FogsimInputError(f"{param} {path}: {what}; expected a name ending in "
                               f"{', '.join('.' + k for k in kinds)}")
    check_output_path(path, param)


#: ``--seed`` when not given: the reference mode draws from the reference's own stream
#: (``default_rng(42)``, as ``fog_points(..., rng=None)``), the other modes from seed 0.
REFERENCE_SEED = 42
DEFAULT_SEED = 0


def _seed_used(args) -> int | None:
    """The seed of the run's noise: None with --no-noise; --seed if given; else 42 (the
    reference's own stream) in reference mode and 0 in the other modes."""
    if args.no_noise:
        return None
    if args.seed is not None:
        return int(args.seed)
    return REFERENCE_SEED if args.mode == "reference" else DEFAULT_SEED


#: Raw .bin formats whose column count --columns sets.
_RAW_BIN_FORMATS = ("kitti", "nuscenes")


def _columns_arg(args, fmt: str | None) -> tuple[str, ...] | None:
    """Column names for ``--columns N`` of a raw .bin: x, y, z, intensity, then ring when N >= 5
    (nuScenes and SeeingThroughFog both store the ring fifth), then c5, c6, ... up to N; None
    without --columns."""
    from fogsim.io.pointcloud import KITTI_COLUMNS, NUSCENES_COLUMNS  # noqa: PLC0415

    n = getattr(args, "columns", None)
    if n is None:
        return None
    if fmt not in _RAW_BIN_FORMATS:
        raise FogsimInputError(f"--columns {n}: only raw float32 .bin files (--format kitti or "
                               f"nuscenes) have no column count of their own; {args.input} is "
                               f"{fmt or 'of unknown format'}")
    base = NUSCENES_COLUMNS if n >= len(NUSCENES_COLUMNS) else KITTI_COLUMNS
    return tuple(base) + tuple(f"c{k}" for k in range(len(base), n))


def _check_mode_options(args, sensor) -> None:
    """The options that depend on --mode and --sensor, checked before the input is read and
    worded with the CLI's flags: --return-mode against the mode and the sensor's return modes;
    a warning for each option the chosen mode ignores."""
    if args.return_mode == "dual" and args.mode != "waveform":
        raise FogsimInputError(f"--return-mode dual: only --mode waveform (the received-signal "
                               f"mode) reports two returns per beam, not --mode {args.mode}")
    modes = tuple(getattr(sensor, "return_modes", ()) or ())
    if args.mode == "waveform" and modes and args.return_mode not in modes:
        raise FogsimInputError(f"--return-mode {args.return_mode}: --sensor {args.sensor} "
                               f"({sensor.model}) reports {' or '.join(modes)} returns only")
    if args.mode == "reference":
        # the reference (Hahner et al. 2021) takes the extinction at 550 nm, its own fixed
        # sensor parameters, reports one return and never loses a point
        warn_no_effect(args, ["angstrom", "return_mode", "keep_lost", "sensor"],
                       "with --mode reference (LiDAR_fog_sim's own sensor, extinction at 550 nm, "
                       "one return, no point lost)")
    if args.mode != "waveform":
        warn_no_effect(args, ["raw_scale"], f"with --mode {args.mode} (only --mode waveform "
                       "models the raw signal)")
    elif sensor.intensity_kind != "raw":
        warn_no_effect(args, ["raw_scale"], f"for --sensor {args.sensor}, whose intensities are "
                       f"{sensor.intensity_kind} (only raw-signal presets use it)")


def _check_outputs(args) -> str:
    """Validate every output of ``fogsim lidar`` before any work; returns the output format."""
    from fogsim.io.atomic import check_output_path, protect_inputs  # noqa: PLC0415
    from fogsim.io.pointcloud import WRITE_FORMATS, _laspy, detect_format  # noqa: PLC0415

    protect_inputs((args.input, "input point cloud"))
    out_fmt = args.out_format
    if out_fmt is None:
        try:
            out_fmt = detect_format(args.output)
        except FogsimInputError:
            out_fmt = None
        if out_fmt not in WRITE_FORMATS:
            what = (f"format {out_fmt!r} is read-only" if out_fmt else "unknown point-cloud format "
                    f"{Path(args.output).suffix or '(no extension)'}")
            raise FogsimInputError(f"-o {args.output}: {what}; expected a name ending in .bin, "
                                   ".pcd.bin, .pcd, .ply, .las, .laz, .npy or .feather (or give "
                                   "--out-format)")
    check_output_path(args.output, "-o")
    if out_fmt == "las":
        _laspy()  # the missing dependency is reported now, not after the work
    if out_fmt == "argoverse2":
        from fogsim.io.lidar_datasets import pyarrow_modules  # noqa: PLC0415

        pyarrow_modules()
    if args.labels:
        if not str(args.labels).lower().endswith(".npy"):
            raise FogsimInputError(f"--labels {args.labels}: expected a .npy file name (the labels "
                                   "are written as a uint8 .npy array)")
        check_output_path(args.labels, "--labels")
    if args.plot:
        _check_plot_path(args.plot)
    from fogsim.view.rerun_export import check_rerun_output  # noqa: PLC0415

    check_rerun_output(args)  # --rerun: the name and the SDK, before any work
    return out_fmt


def _run_lidar(args) -> int:
    from fogsim.io.atomic import atomic_path  # noqa: PLC0415
    from fogsim.io.pointcloud import (_FORMAT_NAMES, conform_to_format, read_points,  # noqa: PLC0415
                                      write_points)
    from fogsim.cli.common import ground_fog  # noqa: PLC0415
    from fogsim.lidar import fog_points  # noqa: PLC0415
    from fogsim.physics.fog import Fog  # noqa: PLC0415

    if args.no_noise and args.mode == "waveform":
        raise FogsimInputError("--no-noise: the received-signal mode (--mode waveform) is "
                               "stochastic by design (receiver noise decides detection); drop "
                               "--no-noise and give --seed for a reproducible run")
    out_fmt = _check_outputs(args)
    fog = _fog_from_args(args)
    sensor = _sensor_from_args(args)
    _check_mode_options(args, sensor)
    if isinstance(fog, Fog):
        warn_no_effect(args, ["sensor_position"], "in homogeneous fog (it places the sensor in "
                       "--height-fog or --fog-field)")
    if args.no_noise:
        warn_no_effect(args, ["seed"], "with --no-noise")
    if args.trust_pickle:
        from fogsim.io.pointcloud import detect_format  # noqa: PLC0415

        try:
            fmt = args.format or detect_format(args.input)
        except FogsimInputError:
            fmt = None  # read_points says why below
        if fmt is not None and fmt != "pandaset":
            warn_no_effect(args, ["trust_pickle"], f"for a {fmt} file (only PandaSet .pkl.gz files "
                           "are pickles)")
    from fogsim.io.pointcloud import detect_format  # noqa: PLC0415

    try:
        in_fmt = args.format or detect_format(args.input)
    except FogsimInputError:
        in_fmt = None  # read_points says why below
    cloud = read_points(args.input, format=args.format, frame=args.frame,
                        timestamp=args.frame_timestamp, trust_pickle=args.trust_pickle,
                        lasers=args.laser, columns=_columns_arg(args, in_fmt))
    scale = args.intensity_scale or cloud.intensity_scale
    # the file's own sensor position (Waymo vehicle frame, Argoverse 2 ego frame) unless given
    origin_m = args.sensor_origin if args.sensor_origin is not None else cloud.sensor_origin_m
    # several Waymo lasers: each laser's points are fogged from its own position
    per_laser = args.sensor_origin is None and len(getattr(cloud, "laser_origins_m", None) or {}) > 1
    seed = _seed_used(args)
    # reference mode without --seed: None, i.e. the reference's own default_rng(42) stream
    rng = None if args.no_noise or (args.mode == "reference" and args.seed is None) \
        else np.random.default_rng(seed)
    # reference mode: its range noise is the reference's v4 noise; --no-noise switches it off
    # (the reference would otherwise draw from its own default_rng(42) stream)
    ref_noise = 0.0 if args.no_noise and args.mode == "reference" else None
    config = None
    if args.mode == "waveform":
        from fogsim.lidar import LIDAR_WAVEFORM  # noqa: PLC0415

        try:
            config = LIDAR_WAVEFORM.with_(ambient_lux=args.ambient_lux)
        except FogsimInputError as exc:
            raise FogsimInputError(f"--ambient-lux {args.ambient_lux}: {exc}") from None
        if args.raw_scale is not None and sensor.intensity_kind == "raw":
            try:
                config = config.with_(raw_scale_m2=args.raw_scale)
            except FogsimInputError as exc:
                raise FogsimInputError(f"--raw-scale {args.raw_scale}: {exc}") from None
    elif args.ambient_lux is not None:
        raise FogsimInputError("--ambient-lux: only the received-signal mode (--mode waveform) "
                               "models background light")
    position = None if isinstance(fog, Fog) else args.sensor_position
    if per_laser and position is not None and not given(args, "sensor_position"):
        position = (0.0, 0.0, 0.0)  # the vehicle frame on the ground; each laser at its extrinsic
    fog_kw = dict(sensor=sensor, config=config, mode=args.mode, intensity_scale=scale,
                  lost="keep" if args.keep_lost else "drop", return_mode=args.return_mode,
                  reference_noise_m=ref_noise, sensor_to_world=position)
    try:
        if per_laser:
            from fogsim.io.lidar_datasets import fog_per_laser  # noqa: PLC0415

            res = fog_per_laser(cloud, fog, rng=rng, **fog_kw)
        else:
            res = fog_points(cloud.points, fog, rng=rng, sensor_origin_m=origin_m, **fog_kw)
    except FogsimInputError as exc:  # about the file's points: name the file
        hint = ""
        if in_fmt in _RAW_BIN_FORMATS and args.columns is None and "intensit" in str(exc):
            # a raw .bin of another column count can divide into 4-column records
            hint = (f"; or, if {args.input} has another number of float32 columns, give "
                    "--columns N")
        raise FogsimInputError(f"{args.input}: {exc}{hint}") from None
    # the convention of the fogged intensities: the reference writes 0..255, the other modes
    # the input's (resolved when it was detected); the output is written in its format's
    out_scale = "uint8" if args.mode == "reference" else res.info.get("intensity_scale", scale)
    if out_scale == "auto":
        from fogsim.lidar.intensity import detect_scale  # noqa: PLC0415

        out_scale = detect_scale(np.asarray(cloud.points[:, 3], dtype=np.float64))
    rows = conform_to_format(out_fmt, res.points, cloud.columns, cloud.dtypes, out_scale)
    if rows.dropped or rows.filled:
        import warnings  # noqa: PLC0415

        fmt_name = _FORMAT_NAMES.get(out_fmt, out_fmt)
        what = "; ".join(x for x in (
            f"column(s) {', '.join(rows.dropped)} not written" if rows.dropped else "",
            f"column(s) {', '.join(rows.filled)} filled with 0" if rows.filled else "") if x)
        warnings.warn(f"-o {args.output}: {fmt_name} holds {', '.join(rows.columns)}: {what}",
                      UserWarning, stacklevel=2)
    if origin_m is not None and out_fmt != "pcd" and tuple(float(v) for v in origin_m) != (0.0, 0.0, 0.0):
        import warnings  # noqa: PLC0415

        warnings.warn(f"-o {args.output}: {_FORMAT_NAMES.get(out_fmt, out_fmt)} has no place for "
                      f"the sensor position {tuple(float(v) for v in origin_m)} m: it is not written "
                      "(fogging the output again needs --sensor-origin; a .pcd keeps it as its "
                      "VIEWPOINT)", UserWarning, stacklevel=2)
    write_points(args.output, rows.points, columns=rows.columns, format=out_fmt,
                 intensity_scale=rows.intensity_scale, dtypes=rows.dtypes,
                 # PCD keeps the sensor's position (VIEWPOINT); the other formats have no field
                 sensor_origin_m=origin_m if out_fmt == "pcd" else None,
                 # a LAS 1.4 input is written back as LAS 1.4 (its classes 32..255, returns 8..15)
                 las_point_format=cloud.las_point_format if out_fmt == "las" else None,
                 sensor_orientation_wxyz=cloud.sensor_orientation_wxyz if out_fmt == "pcd" else None,
                 las_header=cloud.las_header if out_fmt == "las" else None)
    if args.labels:
        with atomic_path(args.labels) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, res.labels_out)
    if args.plot:
        from fogsim.lidar.plots import plot_fog_result  # noqa: PLC0415

        before, shown = cloud.points, res
        if origin_m is not None:  # the picture is drawn in the sensor frame
            origin = np.asarray(origin_m, dtype=np.float64)
            before = cloud.points.astype(np.float64, copy=True)
            before[:, :3] -= origin
            after = res.points.astype(np.float64, copy=True)
            after[:, :3] -= origin
            shown = dataclasses.replace(res, points=after)
        plot_fog_result(args.plot, before, shown,
                        title=f"{Path(args.input).name}: MOR {ground_fog(fog).mor_m:.4g} m"
                              f"{'' if isinstance(fog, Fog) else ' ' + type(fog).__name__}, {sensor.model}, "
                              f"{args.mode} mode")
    if args.rerun:
        from fogsim.view.rerun_export import export_lidar_cli  # noqa: PLC0415

        export_lidar_cli(args, cloud, res, sensor, origin_m)
    c = res.counts()
    if getattr(args, "json", False):
        import json  # noqa: PLC0415

        from fogsim import __version__  # noqa: PLC0415
        from fogsim.datasets.manifest import json_safe  # noqa: PLC0415

        info = {k: v for k, v in res.info.items() if k not in ("fog", "medium")}
        rec = {"input": str(args.input), "output": str(args.output), "format": out_fmt,
               "mode": args.mode, "sensor": sensor.name, "fog": fog.stated(),
               "seed": seed, "return_mode": args.return_mode,
               "sensor_origin_m": None if origin_m is None else [float(v) for v in origin_m],
               "sensor_position_m": None if position is None else [float(v) for v in position],
               "points_in": int(cloud.points.shape[0]), "points_out": int(res.points.shape[0]),
               "counts": c, "labels": args.labels, "plot": args.plot, "model": info,
               "fogsim_version": __version__}
        report_after_commit(args, json.dumps(json_safe(rec), allow_nan=False))
    else:
        report_after_commit(args, f"{args.output}: {res.points.shape[0]} points; " +
                            ", ".join(f"{k} {v}" for k, v in c.items()))
    return 0


def _run_power(args) -> int:
    from fogsim.lidar import DEFAULT_SOFT_GAIN  # noqa: PLC0415
    from fogsim.lidar.plots import plot_power  # noqa: PLC0415

    _check_plot_path(args.plot)
    fog = _fog_from_args(args)
    plot_power(args.plot, fog, _sensor_from_args(args), soft_gain=DEFAULT_SOFT_GAIN)
    report_after_commit(args, str(args.plot))
    return 0


def _add_fog_args(p: argparse.ArgumentParser, heterogeneous: bool = True) -> None:
    from fogsim.cli.common import add_fog_arguments, deprecated_alias  # noqa: PLC0415

    add_fog_arguments(p, multiple=False, height=heterogeneous)
    if heterogeneous:
        p.add_argument("--sensor-position", dest="sensor_position", type=_xyz_option("--sensor-position"),
                       default=(0.0, 0.0, 1.73), metavar="X,Y,Z",
                       help="where the sensor sits in the fog's world frame (z up, ground at 0), "
                       "for --height-fog / --fog-field (default 0,0,1.73: KITTI's mounting height); "
                       "for a Waymo cloud of several lasers, where the vehicle frame's origin sits "
                       "(default 0,0,0: on the ground; each laser at its extrinsic position)")
    # 0.1.0 spelling (the LiDAR papers' alpha), kept for one release
    p.add_argument("--alpha", dest="beta", type=positive_float("--alpha"),
                   action=deprecated_alias("--beta"), help=argparse.SUPPRESS)
    p.add_argument("--sensor", default="hdl64", help="sensor preset (default hdl64)")


def add_parser(subparsers) -> None:
    from fogsim.io.pointcloud import FORMATS, WRITE_FORMATS  # noqa: PLC0415

    p = subparsers.add_parser("lidar", help="add fog to a LiDAR point cloud",
                              description="Fog a point cloud (.bin, .pcd.bin, .pcd, .ply, "
                                          ".las/.laz, .npy; Waymo v2 .parquet, Argoverse 2 "
                                          ".feather, ONCE .bin, PandaSet .pkl.gz) with the Hahner "
                                          "et al. 2021 model. Every column is written back with "
                                          "its dtype (PCD, PLY, .feather); formats: "
                                          "docs/lidar_formats.md.",
                              epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="input point cloud")
    p.add_argument("-o", "--output", required=True, help="output point cloud")
    _add_fog_args(p)
    p.add_argument("--mode", choices=("physical", "waveform", "reference"), default="physical",
                   help="physical: closed form (fast, default); waveform: received-signal model "
                        "(sampled waveform, receiver noise, threshold and peak detection; "
                        "docs/lidar.md); reference: LiDAR_fog_sim (Hahner et al. 2021) as released")
    p.add_argument("--ambient-lux", dest="ambient_lux", type=finite_float("--ambient-lux"),
                   default=None, metavar="LUX",
                   help="waveform mode: ambient illuminance (background light noise; default: "
                        "the datasheet's conditions)")
    p.add_argument("--raw-scale", dest="raw_scale", type=positive_float("--raw-scale"),
                   default=None, metavar="M2",
                   help="waveform mode, a raw-signal preset (the Ouster presets): stored intensity "
                        "(on 0-1, the stored value over its full scale) per unit received signal "
                        "(1/m^2), m^2 (default: the preset's, one uint16 count per photo-electron; "
                        "30.9 for os1-64; docs/lidar.md)")
    p.add_argument("--laser", action="append", default=None, metavar="NAME",
                   help="Waymo v2: read only this laser (TOP, FRONT, SIDE_LEFT, SIDE_RIGHT, REAR; "
                        "repeatable; default all five); each laser's points are fogged from its "
                        "own position (its extrinsic translation) unless --sensor-origin is given")
    p.add_argument("--seed", type=nonnegative_int("--seed"), default=None,
                   help="seed of the noise (default: 0, reproducible runs; with --mode reference "
                        "the reference's own stream default_rng(42), so a plain run reproduces "
                        "the reference); the --json record states the seed used")
    p.add_argument("--columns", type=nonnegative_int("--columns", lo=4), default=None,
                   metavar="N",
                   help="raw float32 .bin input (--format kitti or nuscenes): N columns per point "
                        "(x, y, z, intensity, then ring for N >= 5, then c5, c6, ...; e.g. 5 for a "
                        "SeeingThroughFog .bin); default 4 (KITTI), 5 (.pcd.bin)")
    p.add_argument("--no-noise", action="store_true",
                   help="no range noise (physical mode: fog returns exactly at the soft-return "
                        "peak; reference mode: its noise amplitude set to 0; refused with --mode "
                        "waveform, whose receiver noise is part of the model: use --seed)")
    p.add_argument("--intensity-scale", dest="intensity_scale",
                   choices=("unit", "uint8", "uint16", "waymo_tanh", "auto"),
                   help="intensity convention of the input (default: the format's)")
    p.add_argument("--return-mode", dest="return_mode", choices=("strongest", "last", "dual"),
                   default="strongest",
                   help="which echo is reported; dual (waveform mode): strongest and last, two "
                        "points for a beam where they differ")
    p.add_argument("--keep-lost", action="store_true", help="keep lost points (intensity 0)")
    p.add_argument("--sensor-origin", dest="sensor_origin", type=_sensor_origin,
                   metavar="X,Y,Z",
                   help="sensor position in the cloud's frame, metres (georeferenced clouds, e.g. "
                        "UTM LAS: required when fewer than 1%% of the points lie within 1 km of "
                        "the origin; default: the file's own where it says, i.e. each Waymo "
                        "laser's position or an Argoverse 2 sweep's with its calibration); "
                        "given, it is used for every point; output stays "
                        "in the input frame. Negative X: --sensor-origin=-1,2,3")
    p.add_argument("--format", choices=FORMATS,
                   help="input format (default: from the name; .parquet waymo, .feather "
                        "argoverse2, .pkl.gz pandaset; ONCE .bin needs --format once)")
    p.add_argument("--out-format", dest="out_format", choices=WRITE_FORMATS,
                   help="output format (default: from the name)")
    p.add_argument("--frame", type=nonnegative_int("--frame"),
                   help="Waymo v2 .parquet: which frame (0-based, in timestamp order; needed when "
                        "the file holds several); PandaSet: its index in poses.json (default: "
                        "the number in the file name)")
    p.add_argument("--frame-timestamp", dest="frame_timestamp", type=nonnegative_int(
                   "--frame-timestamp"), metavar="MICROS",
                   help="Waymo v2 .parquet: the frame by its key.frame_timestamp_micros")
    p.add_argument("--trust-pickle", dest="trust_pickle", action="store_true",
                   help="PandaSet .pkl.gz: allow unpickling the file (a pickle can run code when "
                        "loaded: only for files from a trusted source)")
    p.add_argument("--labels", help="write per-point labels (uint8 .npy) of the output rows")
    p.add_argument("--json", action="store_true", help="print the run's record as one JSON line "
                   "instead of the summary: input, output, the fog as stated (a field's spec, seed "
                   "and digest), sensor, mode, seed, sensor position, counts and the model's numbers")
    p.add_argument("--plot", help="write a picture (.png, .pdf, .svg, .jpg, ...; not .pgf, which "
                                  "needs TeX): BEV before/after by label + fog-range histogram")
    p.add_argument("--rerun", metavar="OUT.rrd", help="also write a Rerun recording: the scan "
                   "before and after fog by label, range images (pip install 'fogsim[rerun]'; "
                   "docs/viewer.md)")
    p.add_argument("--rerun-camera", dest="rerun_camera", metavar="IMG",
                   help="with --rerun: a camera frame of the same sample to log beside the scan")
    p.set_defaults(func=_run_lidar)

    q = subparsers.add_parser("lidar-power", help="plot received power of hard and fog returns")
    _add_fog_args(q, heterogeneous=False)
    q.add_argument("--plot", required=True, help="output picture (.png, .pdf, .svg, ...)")
    q.set_defaults(func=_run_power)
