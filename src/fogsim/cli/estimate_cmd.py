"""``fogsim estimate``: how dense is the fog in an image (MOR, beta, airlight, FADE density)?"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from fogsim.cli.common import (
    add_depth_arguments,
    finite_float,
    given,
    nonnegative_int,
    parse_intrinsics,
    parse_rgb,
    positive_float,
    report_after_commit,
    warn_no_effect,
)
from fogsim.datasets.manifest import json_safe
from fogsim.errors import FogsimInputError

EPILOG = """examples:
  fogsim estimate foggy.png --depth depth.npy --camera cam.json
  fogsim estimate foggy.png --depth dist.npy --depth-kind distance --clear clear.png --json
  fogsim estimate city_foggy_beta_0.02.png --disparity city_disparity.png --camera city_camera.json \\
      --space srgb --json out.json
  fogsim estimate foggy.png                      # no depth: the FADE density only
  fogsim estimate foggy.png --method cnn         # no depth: MOR from the CNN (needs torch)
  fogsim estimate --folder foggy/ --depth-dir depth/ --camera cam.json --truth foggy/manifest.jsonl \\
      --report report.csv --plot mor.png

The estimator (docs/estimate.md): with depth, a robust fit of I = J t + A (1 - t), t = exp(-beta d),
over distance bins; with --clear the per-pixel transmittance (I - A).(J - A)/|J - A|^2, otherwise
the dark-channel profile. --space srgb for Foggy Cityscapes-style images (composed on sRGB
values), linear (default) for fogsim's physical mode, path-traced fog and real cameras.
MOR = ln(20)/beta (5 % contrast).
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("estimate", help="estimate the fog density (MOR, beta) of images",
                       description="Estimate the fog of a foggy image: extinction beta, MOR and "
                       "airlight with depth (and, optionally, the clear image), the no-reference "
                       "FADE density without; or of a folder of images, with a report and a plot "
                       "against the true MOR.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("image", metavar="IMAGE", nargs="?", help="foggy 8/16-bit RGB image")
    g = p.add_argument_group("geometry (one image; optional: without it only the FADE density)")
    add_depth_arguments(g)
    g.add_argument("--camera", metavar="J", help="camera JSON (Cityscapes, Synscapes or "
                   "{fx, fy, cx, cy, baseline_m})")
    g.add_argument("--intrinsics", metavar="fx,fy,cx,cy", help="intrinsics in pixels instead of "
                   "--camera")
    g.add_argument("--clear", metavar="C", help="the same view without fog: per-pixel "
                   "transmittance (the most accurate estimator)")
    g.add_argument("--sky-mask", metavar="M", help="8-bit mask PNG, nonzero = sky")
    f = p.add_argument_group("folder")
    f.add_argument("--folder", metavar="DIR", help="estimate every image under DIR")
    f.add_argument("--depth-dir", metavar="DIR", help="depth maps with the images' relative names "
                   "(+ --depth-suffix)")
    f.add_argument("--depth-suffix", default="", metavar="S", help="depth file name suffix, "
                   "e.g. _depth")
    f.add_argument("--clear-dir", metavar="DIR", help="clear images with the same relative names")
    f.add_argument("--lights-dir", metavar="DIR", help="--method directional at night: each image's "
                   "lights JSON with the same relative name (<name>.json; [] for none)")
    f.add_argument("--truth", metavar="T", help="true MOR: a fogsim manifest.jsonl, a UTF-8 "
                   "CSV/JSON table (file + mor_m, beta or visibility_m [+ contrast, default 0.05]; "
                   "an empty cell or null is an absent value), or 'filenames' (mor_150, beta_0.01 "
                   "in the names); a table must name at least one of the images")
    f.add_argument("--plot", metavar="PNG", help="plot of estimated vs true MOR (needs --truth; "
                   "not inside --folder, nor over an input)")
    f.add_argument("--no-progress", action="store_true", help="no progress bar")
    m = p.add_argument_group("model")
    m.add_argument("--space", choices=("linear", "srgb"), default="linear",
                   help="where the model is linear: linear light (default: fogsim physical mode, "
                   "path tracer, cameras) or sRGB values (Foggy Cityscapes / Synscapes)")
    m.add_argument("--airlight", metavar="R,G,B", help="known airlight in --space (default: "
                   "estimated)")
    m.add_argument("--ci", choices=("bootstrap", "jacobian", "none"), default="bootstrap",
                   help="95 %% interval of beta: bootstrap (default; over distance bins, image tiles with "
                   "--method directional), Jacobian (not directional), none")
    m.add_argument("--n-boot", type=nonnegative_int("--n-boot", 10), default=None, metavar="N",
                   help="bootstrap resamples (default 200)")
    m.add_argument("--seed", type=nonnegative_int("--seed"), default=0, help="bootstrap seed (default 0)")
    m.add_argument("--no-fade", action="store_true", help="skip the FADE density (next to a fit "
                   "or the CNN it is optional: where it fails, a warning and the flag fade_failed)")
    m.add_argument("--method", choices=("fit", "cnn", "directional"), default="fit",
                   help="fit: the physical fit with depth (default); cnn: MOR and a 95 %% interval "
                   "from the image alone by the shipped CNN (docs/estimate_cnn.md; needs torch); "
                   "directional: real-looking sunlit fog (directional airlight and dimming, the "
                   "wide-angle extinction of extended surfaces) with --clear, depth and the camera, "
                   "in linear light (docs/estimate.md#path-traced-fog)")
    m.add_argument("--phase-g", type=_phase_g, metavar="G",
                   help="--method directional: HG asymmetry of the fog's phase function for the "
                   "wide-angle extinction (default 0.87, fog droplets), or 'none'")
    m.add_argument("--no-wide-angle", action="store_true",
                   help="--method directional: no wide-angle extinction (surfaces fade with the full "
                   "beta: fogsim's own 2-D and NIGHT fog); --phase-g still sets the lights' phase")
    m.add_argument("--lights", metavar="L.json",
                   help="--method directional at night: the scene's lights (fogsim lights JSON, "
                   "candela; `fogsim image --night --lights`): their light scattered by the fog "
                   "enters the fit (docs/estimate.md#night)")
    m.add_argument("--white-nits", type=positive_float("--white-nits"), default=None, metavar="Y",
                   help="with --lights: luminance (cd/m^2) of the images' linear 1.0 (default 10, "
                   "as `fogsim image --night`)")
    m.add_argument("--light-gain", choices=("known", "fit"), default=None,
                   help="with --lights: intensities known (default) or right up to one fitted factor "
                   "(detected lights)")
    m.add_argument("--weights", metavar="NPZ", help="other CNN weights (scripts/train_fog_regressor.py)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", "--report", dest="output", metavar="OUT",
                   help="report file: .csv or .json (required with --folder)")
    o.add_argument("--json", nargs="?", const="-", metavar="OUT.json",
                   help="the estimate as JSON: on stdout, or into OUT.json")
    p.set_defaults(func=run)


def _phase_g(text: str) -> float | str:
    """argparse type of --phase-g: 'none', or an HG asymmetry in (-1, 1)."""
    if text.strip().lower() == "none":
        return "none"
    v = finite_float("--phase-g")(text)
    if not -1.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"--phase-g must be an HG asymmetry in (-1, 1) or 'none', got {text}")
    return v


def _intrinsics(args: argparse.Namespace):
    from fogsim.io.depth import read_camera_json

    if args.camera and args.intrinsics:
        raise FogsimInputError("give --camera or --intrinsics, not both")
    if args.camera:
        return read_camera_json(args.camera)
    return parse_intrinsics(args.intrinsics) if args.intrinsics else None


def _distance(args: argparse.Namespace, shape: tuple[int, int]):
    """Ray distance (H, W) from --depth or --disparity, or None without geometry."""
    from fogsim.estimate.batch import distance_from_depth
    from fogsim.io.depth import read_cityscapes_disparity, read_depth

    if args.depth and args.disparity:
        raise FogsimInputError("give --depth or --disparity, not both")
    k = _intrinsics(args)
    if args.depth:
        dm = read_depth(args.depth, scale_m=args.depth_scale, key=args.depth_key)
        src = args.depth
        kind = dm.resolved_kind(args.depth_kind, given(args, "depth_kind"))
    elif args.disparity:
        if k is None or k.baseline_m is None:
            raise FogsimInputError("--disparity needs --camera with a stereo baseline")
        dm = read_cityscapes_disparity(args.disparity, k)
        src, kind = args.disparity, "z"
    else:
        return None
    if dm.depth_m.shape != shape:
        raise FogsimInputError(f"{src}: depth shape {dm.depth_m.shape} does not match the image "
                               f"{args.image} {shape}")
    if kind == "z" and k is None:
        raise FogsimInputError(f"{src}: z-depth needs intrinsics (--camera J or --intrinsics "
                               "fx,fy,cx,cy); use --depth-kind distance for ray distances")
    return distance_from_depth(dm.depth_m, k, kind)


def _rename(exc: FogsimInputError, args: argparse.Namespace) -> FogsimInputError:
    """The library names its parameters; on the command line name the files."""
    from fogsim.estimate.batch import IMAGE_PARAMS, rename_inputs

    return rename_inputs(exc, {"distance_m": args.depth or args.disparity, "clear": args.clear,
                               "sky_mask": args.sky_mask, **{k: args.image for k in IMAGE_PARAMS}})


def _airlight(args: argparse.Namespace) -> list[float] | None:
    """--airlight R,G,B (or one grey value), each > 0; None when not given."""
    if args.airlight is None:
        return None
    vals = parse_rgb(args.airlight, "--airlight")
    if not all(math.isfinite(v) and v > 0 for v in vals):
        raise FogsimInputError(f"--airlight {args.airlight}: expected finite values > 0 in --space "
                               f"{args.space} (an airlight of 0 is no fog light at all)")
    return vals


def _summary(rec: dict) -> str:
    parts = []
    if rec.get("method") == "cnn":
        lo, hi = rec["mor_ci95"]
        parts.append(f"MOR {rec['mor_m']:.4g} m (95 % {lo:.4g}-{hi:.4g} m), beta "
                     f"{rec['beta_per_m']:.4g} 1/m, cnn")
    elif rec.get("mor_m") is not None:
        lo, hi = rec["mor_ci95"]
        # open ends: the MOR's upper one None (inf: no fog seen, beta at the search's lower
        # end), its lower one 0 (beta at the upper end: no fog model explains the image)
        if lo is not None and math.isfinite(lo) and hi is None:
            ci = f" (95 % >= {lo:.4g} m)"
        elif lo == 0 and hi is not None:
            ci = f" (95 % <= {hi:.4g} m)"
        elif lo is not None and math.isfinite(lo):
            ci = f" (95 % {lo:.4g}-{hi:.4g} m)"
        else:
            ci = ""
        a = ", ".join(f"{v:.3g}" for v in rec["airlight_rgb"])
        parts.append(f"MOR {rec['mor_m']:.4g} m{ci}, beta {rec['beta_per_m']:.4g} 1/m, airlight "
                     f"({a}) {rec['space']}, {rec['method']}, {rec['n_pixels']} px")
    if rec.get("flags"):
        parts.append("flags: " + ", ".join(rec["flags"]))
    if rec.get("fade_density") is not None:
        parts.append(f"FADE density {rec['fade_density']:.3f}")
    return f"{rec['file']}: " + "; ".join(parts)


def _check_outputs(args: argparse.Namespace) -> None:
    from fogsim.io.atomic import check_output_path, protect_inputs

    protect_inputs((args.image, "IMAGE"), (args.depth, "--depth input"),
                   (args.disparity, "--disparity input"), (args.camera, "--camera JSON"),
                   (args.clear, "--clear image"), (args.sky_mask, "--sky-mask input"),
                   (args.truth, "--truth input"))
    if args.output is not None:
        if Path(args.output).suffix.lower() not in (".csv", ".json"):
            raise FogsimInputError(f"-o {args.output}: expected a .csv or .json report name")
        check_output_path(args.output, "-o")
    if args.json not in (None, "-"):
        if not args.json.lower().endswith(".json"):
            raise FogsimInputError(f"--json {args.json}: expected a .json name (or no value for stdout)")
        check_output_path(args.json, "--json")
    if args.plot is not None:
        check_output_path(args.plot, "--plot")


_clean = json_safe  # NaN/inf -> None in the JSON and CSV records


def run(args: argparse.Namespace) -> int:
    if args.weights is not None and args.method != "cnn":
        raise FogsimInputError("--weights belongs to --method cnn")
    if args.folder:
        return _run_folder(args)
    if not args.image:
        raise FogsimInputError("give an IMAGE or --folder DIR")
    for opt in ("depth_dir", "clear_dir", "truth", "plot"):
        if getattr(args, opt) is not None:
            raise FogsimInputError(f"--{opt.replace('_', '-')} belongs to --folder runs")
    _check_outputs(args)
    import numpy as np

    from fogsim.estimate.batch import read_srgb_image
    from fogsim.estimate.density import estimate_fog
    from fogsim.estimate.fade import fade_density
    from fogsim.io.images import read_image_raw

    if args.method == "cnn":
        for opt in ("depth", "disparity", "clear", "sky_mask", "airlight"):
            if getattr(args, opt) is not None:
                raise FogsimInputError(f"--{opt.replace('_', '-')}: --method cnn estimates from the "
                                       "image alone; drop it (or use --method fit)")
    if args.method == "directional":
        return _run_directional(args)
    _refuse_directional_only(args)
    rgb = read_srgb_image(args.image)  # 8 or 16 bits: the estimators scale both to sRGB [0, 1]
    dist = _distance(args, rgb.shape[:2])
    rec: dict = {"file": str(args.image)}
    if args.method == "cnn":
        from fogsim.estimate.cnn import estimate_mor_cnn

        try:
            rec.update(estimate_mor_cnn(rgb, weights=args.weights).to_dict())
        except FogsimInputError as exc:
            raise _rename(exc, args) from None
    if dist is None and args.clear:
        raise FogsimInputError("--clear needs the geometry too (--depth or --disparity)")
    if dist is None:
        warn_no_effect(args, ["airlight", "space", "sky_mask", "ci", "seed", "n_boot", "depth_kind",
                              "depth_scale", "depth_key", "intrinsics", "camera"],
                       "without --depth or --disparity (the physical fit needs the geometry)")
    elif args.ci != "bootstrap":
        warn_no_effect(args, ["seed", "n_boot"], f"with --ci {args.ci} (they drive the bootstrap)")
    if args.disparity:
        warn_no_effect(args, ["depth_kind", "depth_scale", "depth_key"],
                       "with --disparity (Cityscapes disparity gives z-depth)")
    if dist is not None:
        clear = read_image_raw(args.clear, "clear image", scale_maxval=True) if args.clear else None
        sky = None
        if args.sky_mask:
            sky = read_image_raw(args.sky_mask, "sky mask")
            sky = (sky.max(axis=2) if sky.ndim == 3 else sky) > 0
        airlight = _airlight(args)
        try:
            est = estimate_fog(rgb, dist, clear=clear, sky_mask=sky, space=args.space,
                               airlight=airlight, ci=args.ci, n_boot=200 if args.n_boot is None else args.n_boot,
                               rng=np.random.default_rng(args.seed))
        except FogsimInputError as exc:
            raise _rename(exc, args) from None
        rec.update(est.to_dict())
    elif args.no_fade and args.method != "cnn":
        raise FogsimInputError("nothing to estimate: give --depth/--disparity, or keep the FADE "
                               "density (drop --no-fade)")
    if not args.no_fade and (dist is not None or args.method == "cnn"):
        _optional_fade(rec, rgb, args)
    elif not args.no_fade:  # the FADE density is the only estimate
        try:
            rec["fade_density"] = fade_density(rgb)
        except FogsimInputError as exc:
            raise _rename(exc, args) from None
    return _emit(rec, args)


def _emit(rec: dict, args: argparse.Namespace) -> int:
    """Write the record (report, JSON) and print its summary."""
    rec = {k: _clean(v) for k, v in rec.items()}
    if args.output is not None:
        _write_single(rec, args.output)
    if args.json is not None:
        text = json.dumps(rec, indent=1, sort_keys=True)
        if args.json == "-":
            report_after_commit(args, text)
        else:
            from fogsim.io.atomic import atomic_write_text

            atomic_write_text(args.json, text + "\n")
    if args.json != "-":
        report_after_commit(args, _display(_summary(rec)))
    return 0


def _display(text: str) -> str:
    """A line for the terminal: a file name that is not valid UTF-8 (lone surrogates, PEP 383)
    shows its bytes as ``\\xff`` escapes instead of failing the print on a strict stdout."""
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate that is no byte (from a JSON string)
        raw = text.encode("utf-8", "backslashreplace")
    return raw.decode("utf-8", "backslashreplace")


def _directional_options(args: argparse.Namespace) -> None:
    """Refuse the options --method directional does not use."""
    for opt in ("sky_mask", "airlight"):
        if getattr(args, opt) is not None:
            raise FogsimInputError(f"--{opt.replace('_', '-')}: not used by --method directional")
    if args.space != "linear":
        raise FogsimInputError(f"--space {args.space}: --method directional fits linear light (8-bit "
                               "sRGB images are decoded); leave --space out")
    if args.ci == "jacobian":
        raise FogsimInputError("--ci jacobian: --method directional gives a block-bootstrap interval "
                               "(--ci bootstrap, the default) or none (--ci none)")
    if args.lights is None and args.lights_dir is None:
        for opt in ("white_nits", "light_gain"):
            if getattr(args, opt) is not None:
                raise FogsimInputError(f"--{opt.replace('_', '-')}: belongs to --lights (or --lights-dir)")


def _refuse_directional_only(args: argparse.Namespace) -> None:
    """Refuse the options of --method directional with another method."""
    for opt in ("phase_g", "lights", "lights_dir", "white_nits", "light_gain"):
        if getattr(args, opt) is not None:
            raise FogsimInputError(f"--{opt.replace('_', '-')} belongs to --method directional")
    if args.no_wide_angle:
        raise FogsimInputError("--no-wide-angle belongs to --method directional")


def _phase_g_value(args: argparse.Namespace) -> float | None:
    """--phase-g: 0.87 by default, None for 'none'."""
    return 0.87 if args.phase_g is None else (None if args.phase_g == "none" else args.phase_g)


def _run_directional(args: argparse.Namespace) -> int:
    """--method directional: estimate_fog_directional with the camera's ray directions."""
    import numpy as np

    from fogsim.camera.geometry import ray_directions
    from fogsim.estimate.directional import estimate_fog_directional

    _directional_options(args)
    g = _phase_g_value(args)
    k = _intrinsics(args)
    if k is None or not args.clear:
        raise FogsimInputError("--method directional needs --clear C, the depth (--depth/--disparity) "
                               "and the camera (--camera J or --intrinsics fx,fy,cx,cy)")

    from fogsim.estimate.batch import read_directional_image

    foggy = read_directional_image(args.image, "image")  # 8/16-bit sRGB, or linear EXR
    clear = read_directional_image(args.clear, "clear image")
    k.check_shape(foggy.shape, str(args.image))  # ray directions of another image size are wrong
    dist = _distance(args, foggy.shape[:2])
    if dist is None:
        raise FogsimInputError("--method directional needs the depth (--depth D or --disparity P)")
    dirs = ray_directions(foggy.shape[:2], k)  # camera frame: the fit does not depend on it
    if args.lights_dir:
        raise FogsimInputError("--lights-dir is for --folder; one image takes --lights L.json")
    night: dict = {}
    if args.lights:
        from fogsim.image.lights import read_lights_json

        night = {"lights": read_lights_json(args.lights), "intrinsics": k,
                 "white_nits": 10.0 if args.white_nits is None else args.white_nits,
                 "light_gain": args.light_gain or "known"}
    try:
        est = estimate_fog_directional(foggy, dist, clear, dirs, pixel_angle_rad=1.0 / k.fx, phase_g=g,
                                       rng=np.random.default_rng(args.seed), ci=args.ci,
                                       n_boot=200 if args.n_boot is None else args.n_boot,
                                       wide_angle=not args.no_wide_angle, **night)
    except FogsimInputError as exc:
        raise _rename(exc, args) from None
    rec: dict = {"file": str(args.image)} | est.to_dict()
    if not args.no_fade and foggy.dtype in (np.uint8, np.uint16):  # sRGB codes, as in --method fit
        _optional_fade(rec, foggy, args)
    return _emit(rec, args)


def _optional_fade(rec: dict, rgb, args: argparse.Namespace) -> None:
    """The FADE density next to an estimate that succeeded: where it fails (an image smaller
    than two 8 x 8 patches) the estimate stands, with the flag ``fade_failed`` and a warning."""
    from fogsim.estimate.batch import FADE_FAILED
    from fogsim.estimate.fade import fade_density

    try:
        rec["fade_density"] = fade_density(rgb)
    except FogsimInputError as exc:
        rec["flags"] = list(rec.get("flags") or ()) + [FADE_FAILED]
        print(_display(f"fogsim estimate: warning: no FADE density: {_rename(exc, args)} (the "
                       "estimate stands; --no-fade skips it)"), file=sys.stderr)


def _write_single(rec: dict, path: str) -> None:
    from fogsim.estimate.batch import write_report

    row = {"file": rec["file"], "fade_density": rec.get("fade_density", ""),
           "flags": ";".join(rec.get("flags") or ())}
    if rec.get("method") == "cnn":
        lo, hi = rec["mor_ci95"]
        row.update(mor_m=rec["mor_m"], beta_per_m=rec["beta_per_m"], mor_ci_low=lo, mor_ci_high=hi,
                   beta_ci_low=math.log(20.0) / hi, beta_ci_high=math.log(20.0) / lo, space="srgb",
                   method="cnn")
    elif rec.get("mor_m") is not None:
        a = rec["airlight_rgb"]
        row.update(mor_m=rec["mor_m"], beta_per_m=rec["beta_per_m"], beta_ci_low=rec["beta_ci95"][0],
                   beta_ci_high=rec["beta_ci95"][1], mor_ci_low=rec["mor_ci95"][0],
                   mor_ci_high=rec["mor_ci95"][1], airlight_r=a[0], airlight_g=a[1], airlight_b=a[2],
                   space=rec["space"], method=rec["method"], n_pixels=rec["n_pixels"],
                   residual=rec["residual"])
    write_report([{k: ("" if v is None else v) for k, v in row.items()}], path)


def _run_folder(args: argparse.Namespace) -> int:
    if args.image:
        raise FogsimInputError("give an IMAGE or --folder DIR, not both")
    if args.method == "directional":
        _directional_options(args)
        if not (args.depth_dir and args.clear_dir and args.camera):
            raise FogsimInputError("--method directional with --folder needs --depth-dir, --clear-dir "
                                   "and --camera")
        if args.lights:
            raise FogsimInputError("--lights L.json is for one image (each frame has its own lights): "
                                   "with --folder use --lights-dir DIR")
    else:
        _refuse_directional_only(args)
    for opt in ("depth", "disparity", "clear", "sky_mask", "intrinsics"):
        if getattr(args, opt) is not None:
            raise FogsimInputError(f"--{opt.replace('_', '-')} is for one image; with --folder use "
                                   "--depth-dir / --clear-dir / --camera")
    if args.method == "cnn" and args.airlight is not None:
        raise FogsimInputError("--airlight: --method cnn estimates from the image alone; drop it (or "
                               "use --method fit)")
    if args.output is None:
        raise FogsimInputError("--folder needs --report OUT.csv (or .json)")
    if args.json not in (None, "-"):
        raise FogsimInputError("--json OUT.json is for one image; a folder writes --report OUT.json")
    _check_outputs(args)
    from fogsim.estimate.batch import FADE_FAILED, estimate_folder, median_abs_mor_error, report_record

    airlight = _airlight(args)
    if args.depth_key is not None and args.depth_dir is None:
        raise FogsimInputError("--depth-key names the array inside .npz depth files: give --depth-dir")
    if airlight is not None and args.depth_dir is None:
        raise FogsimInputError("--airlight: a known airlight is for the fit with depth: give --depth-dir")
    rows = estimate_folder(args.folder, args.depth_dir, clear_dir=args.clear_dir, camera=args.camera,
                           depth_kind=args.depth_kind if given(args, "depth_kind") else None,
                           depth_scale=args.depth_scale,
                           depth_key=args.depth_key, depth_suffix=args.depth_suffix,
                           space=args.space, airlight=airlight, truth=args.truth,
                           report=args.output, plot=args.plot, fade=not args.no_fade, ci=args.ci,
                           n_boot=200 if args.n_boot is None else args.n_boot, seed=args.seed,
                           progress=not args.no_progress, method=args.method,
                           cnn_weights=args.weights, phase_g=_phase_g_value(args),
                           lights_dir=args.lights_dir,
                           white_nits=10.0 if args.white_nits is None else args.white_nits,
                           light_gain=args.light_gain or "known",
                           wide_angle=not args.no_wide_angle)
    failed = [r for r in rows if r["error"]]
    if args.json == "-":
        report_after_commit(args, json.dumps([report_record(r) for r in rows], indent=1))  # null as in --report r.json
    med = median_abs_mor_error(rows)  # as the plot's title
    tail = f", median |MOR error| {100 * med:.1f} %" if med is not None else ""
    print(_display(f"{len(rows)} images, {len(rows) - len(failed)} estimated{tail}; report {args.output}"
                   + (f", plot {args.plot}" if args.plot else "")),
          file=sys.stderr if args.json == "-" else sys.stdout)
    for r in failed[:5]:  # naming the image (the library's message may name only a parameter)
        name, e = str(r["file"]), str(r["error"])
        print(_display(f"fogsim estimate: warning: {e if name in e else f'{name}: {e}'}"), file=sys.stderr)
    if len(failed) > 5:
        print(f"fogsim estimate: warning: ... and {len(failed) - 5} more failed images "
              "(see the report's error column)", file=sys.stderr)
    no_fade = [r for r in rows if FADE_FAILED in str(r["flags"]).split(";")]
    if no_fade:
        print(_display(f"fogsim estimate: warning: {len(no_fade)} image(s) without a FADE density "
                       f"(flag {FADE_FAILED}, e.g. {no_fade[0]['file']}: smaller than two 8x8 "
                       "patches); their estimates stand (--no-fade skips it)"), file=sys.stderr)
    return 1 if failed else 0  # as the dataset commands: 1 when any image failed (reliability.md)
