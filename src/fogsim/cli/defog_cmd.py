"""``fogsim defog``: separate fog and scene -- fit the medium across views with depth and poses
(or one image with depth), write the clear scene and render it back at other densities."""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

from fogsim.cli.common import (
    add_depth_arguments,
    finite_float,
    mor_type,
    nonnegative_int,
    positive_float,
    report_after_commit,
    warn_no_effect,
)
from fogsim.datasets.manifest import json_safe
from fogsim.errors import FogsimInputError

#: Defaults of the options that matter only for a sequence (None on the namespace: not given).
_POINTS, _SEED, _GROUND_HEIGHT_M = 6000, 0, 0.0
#: The multi-view fit needs this many correspondences (fogsim.estimate.disentangle.fit_medium).
_MIN_POINTS = 50

EPILOG = """examples:
  fogsim defog --sequence seq.json -o defogged/                 # homogeneous fog, every frame
  fogsim defog --sequence seq.json --medium height --mor-out 300 --mor-out 1000 -o defogged/
  fogsim defog foggy.png --depth dist.npy --depth-kind distance -o defogged/ --json  # one image
  fogsim defog foggy.png --depth z.npy --intrinsics 1000,1000,512,256 -o defogged/  # z-depth

seq.json (paths relative to the file):
  {"intrinsics": {"fx": 256, "fy": 256, "cx": 128, "cy": 64},
   "frames": [{"image": "f0.png", "depth": "d0.npy", "depth_kind": "distance",
               "pose": {"position_m": [0, -1.75, 1.5], "yaw_rad": 0, "pitch_rad": 0, "roll_rad": 0}},
              ...]}
  image: 8/16-bit sRGB PNG or linear .exr/.npy; depth: .npy/.npz metres, "depth_kind" "z" (default)
  or "distance" (inf: sky; NaN or 0: no measurement, left out); optional "depth_key" (an .npz's
  array), "depth_scale" (metres per unit); pose: fogsim.scene.CameraPose (world x forward, y left,
  z up; OpenCV camera axes). Unknown keys are refused. Outputs: <stem>_clear.png, <stem>_valid.png,
  <stem>_mor<M>.png and fit.json (<index>_<stem> when two frames share a stem).

The model (docs/defog.md): I = J t + A (1 - t), t = exp(-tau) of the medium along each ray. Across
views, points seen at two or more distances give the density and airlight without an image prior
(variable projection + soft-L1 least squares); one image uses fogsim estimate's fit. The clear scene
is J = (I - A (1 - t)) / t where t >= --t-min (elsewhere unknown: the mask). This is the 2.5-D
counterpart of ScatterNeRF, not the NeRF method (which needs a GPU and fills no depth holes).
"""


def _transmittance_arg(text: str) -> float:
    """argparse type of ``--t-min``: a transmittance in (0, 1)."""
    v = positive_float("--t-min")(text)
    if not v < 1:
        raise argparse.ArgumentTypeError(f"--t-min must be a transmittance in (0, 1), got {text}")
    return v


def _airlight_arg(text: str) -> str:
    """argparse type of ``--airlight``: R,G,B or one grey value, finite and > 0 (linear); the text
    is kept for messages (:func:`_airlight_values` reads it)."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (1, 3) or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"--airlight must be R,G,B (or one grey value) of finite "
                                         f"linear values > 0, got {text!r}")
    return text


def _airlight_values(text: str | None) -> list[float] | None:
    return None if text is None else [float(v) for v in text.split(",")]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("defog", help="separate fog and scene: fit the fog across views with depth, "
                       "write the clear scene, re-render it at other densities",
                       description="Fit the fog medium and airlight to foggy frames with depth and "
                       "poses (a sequence) or to one image with depth, recover the clear scene in "
                       "closed form and render it back at any density.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("image", metavar="IMAGE", nargs="?", help="one foggy image (with --depth)")
    p.add_argument("--sequence", metavar="SEQ.json", help="frames with depth and poses (see below)")
    g = p.add_argument_group("one image")
    add_depth_arguments(g)
    g.add_argument("--camera", metavar="J", help="camera JSON (Cityscapes or {fx, fy, cx, cy})")
    g.add_argument("--intrinsics", metavar="fx,fy,cx,cy", help="intrinsics in pixels")
    g.add_argument("--clear", metavar="C", help="the clear image, if known (more accurate density)")
    m = p.add_argument_group("model")
    m.add_argument("--medium", choices=("homogeneous", "height"), default="homogeneous",
                   help="homogeneous fog (default) or exponential height fog (sequences only)")
    m.add_argument("--ground-height", type=finite_float("--ground-height"), default=None, metavar="Z",
                   help=f"world height of the ground for --medium height (default {_GROUND_HEIGHT_M:g} m)")
    m.add_argument("--airlight", type=_airlight_arg, metavar="R,G,B",
                   help="known linear airlight (default: fitted)")
    m.add_argument("--airlight-model", choices=("constant", "directional"), default="constant",
                   help="one airlight colour (default, Koschmieder) or a smooth function of the ray "
                   "direction (sun-lit forward-scattering fog; sequences only)")
    m.add_argument("--points", type=nonnegative_int("--points", _MIN_POINTS, why=f" (the fit needs "
                                                    f"{_MIN_POINTS} points seen in two views)"),
                   default=None, metavar="N",
                   help=f"reference pixels tried as correspondences (sequences only; default {_POINTS}, "
                   f"at least {_MIN_POINTS})")
    m.add_argument("--sky", choices=("auto", "on", "off"), default="auto",
                   help="take pixels without depth as views of the airlight (sequences only; auto: on "
                   "for --medium homogeneous with --airlight-model constant, off otherwise)")
    m.add_argument("--denoise-px", type=nonnegative_int("--denoise-px", 0, 8),
                   default=None, metavar="R",
                   help="fit on each frame's mean over its own surface within R pixels (sequences "
                   "only; for Monte Carlo renders or noisy sensors; default 0)")
    m.add_argument("--ci", choices=("auto", "bootstrap", "none"), default="auto",
                   help="95 %% interval of the density: bootstrap (resamples of the points by "
                   "8 x 8 px tiles; about doubles a sequence's fit time), none, or auto (default: "
                   "none for a sequence, the one-image estimator's bootstrap for one IMAGE)")
    m.add_argument("--n-boot", type=nonnegative_int("--n-boot", 10), default=None, metavar="N",
                   help="resamples of the bootstrap interval (at least 10; default 50 for a "
                   "sequence, 200 for one IMAGE)")
    m.add_argument("--t-min", type=_transmittance_arg, default=0.05, metavar="T",
                   help="smallest transmittance inverted, in (0, 1) (default 0.05)")
    m.add_argument("--seed", type=nonnegative_int("--seed"), default=None,
                   help=f"seed (>= 0) of the correspondence sample (sequences only; default {_SEED})")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", "--out", dest="out", required=True, metavar="DIR", help="output folder")
    o.add_argument("--mor-out", type=mor_type("--mor-out"), action="append", default=[],
                   metavar="M", help="also render the clear scene back at MOR M metres (repeatable)")
    o.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.set_defaults(func=run)


#: the keys SEQ.json may hold (a misspelt key is refused: it would silently mean a default)
_SEQUENCE_KEYS = ("intrinsics", "frames")
_FRAME_KEYS = ("image", "depth", "depth_kind", "depth_key", "depth_scale", "pose", "intrinsics")
_INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "pixel_origin", "width", "height", "baseline_m")


def _known_keys(d: dict, known: tuple, where: str) -> None:
    """Refuse keys of a SEQ.json object that fogsim does not read (typos such as ``yaw_deg``)."""
    unknown = sorted(str(k) for k in d if k not in known)
    if unknown:
        raise FogsimInputError(f"{where}: unknown keys {unknown}; expected some of {list(known)}")


def _intrinsics_from(d: dict, where: str):
    from fogsim.camera.intrinsics import Intrinsics

    if not isinstance(d, dict):
        raise FogsimInputError(f"{where}: intrinsics {d!r}: expected {{fx, fy, cx, cy}} in pixels")
    _known_keys(d, _INTRINSICS_KEYS, f"{where}: intrinsics")
    for key in ("fx", "fy", "cx", "cy", "pixel_origin"):
        v = d.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise FogsimInputError(f"{where}: intrinsics {key}={v!r}: expected a number")
    try:
        return Intrinsics(fx=float(d["fx"]), fy=float(d["fy"]), cx=float(d["cx"]), cy=float(d["cy"]),
                          pixel_origin=float(d.get("pixel_origin", 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise FogsimInputError(f"{where}: expected intrinsics {{fx, fy, cx, cy}} in pixels ({exc})") from None


def _read_image(path: Path):
    import numpy as np

    from fogsim.io.images import read_image_raw, read_linear_rgb

    if path.suffix.lower() in (".exr", ".npy", ".npz"):
        return read_linear_rgb(path)
    img = read_image_raw(path, scale_maxval=True)
    if img.dtype not in (np.uint8, np.uint16) or img.ndim not in (2, 3) or \
            (img.ndim == 3 and img.shape[2] not in (1, 2, 3, 4)):
        raise FogsimInputError(f"{path}: expected an 8/16-bit RGB or grey image")
    if img.ndim == 3 and img.shape[2] < 3:  # grey (+ alpha)
        img = img[..., 0]
    if img.ndim == 2:  # grey: the same value in R, G and B (a grey airlight), as estimate takes it
        img = np.repeat(img[..., None], 3, axis=2)
    return img[..., :3]


def _frame_file(fr: dict, key: str, where: str, required: bool = True) -> str | None:
    """A file-name field of a sequence frame: a non-empty string (None when optional and absent)."""
    v = fr.get(key)
    if v is None and not required:
        return None
    if not isinstance(v, str) or not v.strip():
        raise FogsimInputError(f"{where}: \"{key}\" {v!r}: expected a file name (a string, relative "
                               "to the sequence file)")
    return v


def _frame_scale(fr: dict, where: str) -> float | None:
    """A frame's optional ``depth_scale``: metres per stored unit, a finite number > 0."""
    v = fr.get("depth_scale")
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
        raise FogsimInputError(f"{where}: \"depth_scale\" {v!r}: expected metres per stored unit, "
                               "a finite number > 0")
    return float(v)


def _load_sequence(path: str) -> list:
    """The frames of SEQ.json as ``(name, View, labels)``; ``labels`` names the frame's image and
    depth files for messages (``{"image": "frame 0 (seq/f0.png)", "distance_m": ...}``)."""
    import numpy as np

    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.estimate.disentangle import View
    from fogsim.io.atomic import protect_inputs
    from fogsim.splat.trajectory import pose_from_dict
    from fogsim.io.depth import read_depth

    p = Path(path)
    try:
        spec = json.loads(p.read_text())
    except FileNotFoundError:
        raise FogsimInputError(f"--sequence {path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FogsimInputError(f"--sequence {path}: not a readable JSON file ({exc})") from None
    if not isinstance(spec, dict) or not isinstance(spec.get("frames"), list) or not spec["frames"]:
        raise FogsimInputError(f"--sequence {path}: expected {{\"intrinsics\": ..., \"frames\": [...]}} "
                               "with at least one frame")
    _known_keys(spec, _SEQUENCE_KEYS, f"--sequence {path}")
    base = spec.get("intrinsics")
    views = []
    for i, fr in enumerate(spec["frames"]):
        where = f"{path} frames[{i}]"
        if not isinstance(fr, dict) or "image" not in fr or "depth" not in fr:
            raise FogsimInputError(f"{where}: expected {{image, depth, pose}}")
        _known_keys(fr, _FRAME_KEYS, where)
        image_name = _frame_file(fr, "image", where)
        depth_name = _frame_file(fr, "depth", where)
        depth_key = _frame_file(fr, "depth_key", where, required=False)
        depth_scale = _frame_scale(fr, where)
        k = _intrinsics_from(fr.get("intrinsics", base) or {}, where)
        image_path, depth_path = p.parent / image_name, p.parent / depth_name
        # the outputs never replace a frame's own files (an -o of the sequence's folder)
        protect_inputs((image_path, f"frame {i} image"), (depth_path, f"frame {i} depth"))
        img = _read_image(image_path)
        intr = fr.get("intrinsics", base) or {}
        for key, n in (("width", img.shape[1]), ("height", img.shape[0])):
            if key in intr and intr[key] != n:
                raise FogsimInputError(f"{where}: intrinsics {key}={intr[key]!r} but the image "
                                       f"{image_name} is {img.shape[1]} x {img.shape[0]} px")
        try:
            dm = read_depth(depth_path, scale_m=depth_scale, key=depth_key)
        except FogsimInputError as exc:  # the frame's JSON keys, not the one-image options
            msg = str(exc).replace("--depth-scale M", '"depth_scale": M').replace(
                "--depth-scale", '"depth_scale"').replace("--depth-key", '"depth_key"')
            raise FogsimInputError(f"{where}: {msg}") from None
        if dm.depth_m.shape != img.shape[:2]:
            raise FogsimInputError(f"{where}: depth shape {dm.depth_m.shape} does not match the image "
                                   f"{img.shape[:2]}")
        kind = fr.get("depth_kind", dm.kind or "z")  # an npz member named "distance" says so
        if kind not in ("z", "distance"):
            raise FogsimInputError(f"{where}: depth_kind {kind!r}: expected 'z' or 'distance'")
        d = np.asarray(dm.depth_m, np.float64)
        # inf is the sky (no surface: the airlight at every distance); NaN and <= 0 are holes
        # (no measurement, as stereo and LiDAR depth have), never sky
        hole = ~((np.isfinite(d) & (d > 0)) | np.isposinf(d))
        if kind == "distance":
            dist = np.where(hole, np.nan, d)
        else:  # z_depth_to_distance refuses NaN: convert the measured pixels, keep the holes NaN
            dist = np.where(hole, np.nan, z_depth_to_distance(np.where(hole, 1.0, d), k))
        labels = {"image": f"frame {i} ({image_path})", "distance_m": f"frame {i} ({depth_path})"}
        pose = pose_from_dict(fr.get("pose"), f"{where}: pose")
        views.append((image_name, View(img, dist, k, pose), labels))
    return views


def _single(args: argparse.Namespace) -> list:
    from fogsim.cli.estimate_cmd import _distance
    from fogsim.estimate.disentangle import View
    from fogsim.scene.model import CameraPose

    img = _read_image(Path(args.image))
    dist = _distance(args, img.shape[:2])
    if dist is None:
        raise FogsimInputError("IMAGE needs --depth (or --disparity) in metres")
    from fogsim.cli.estimate_cmd import _intrinsics

    k = _intrinsics(args)
    if k is None:
        from fogsim.scene.raycast import default_intrinsics

        k = default_intrinsics(img.shape[1], img.shape[0])
    depth = f"--depth {args.depth}" if args.depth else f"--disparity {args.disparity}"
    return [(Path(args.image).name, View(img, dist, k, CameraPose()),
             {"image": str(args.image), "distance_m": depth})]


def _output_stems(names: list[str]) -> list[str]:
    """The output name of each frame: its image's stem, or ``<index>_<stem>`` for every frame when
    two frames share a stem (``cam0/000.png`` and ``cam1/000.png`` of a rig)."""
    stems = [Path(n).stem for n in names]
    if len(set(stems)) == len(stems):
        return stems
    return [f"{i:03d}_{s}" for i, s in enumerate(stems)]


#: ``param:``, ``param=value:``, ``views[i].attr:`` at the start of a library message
_PARAM = re.compile(r"^(?P<name>[A-Za-z_]\w*)(?:\[(?P<i>\d+)\])?(?:\.(?P<attr>\w+))?(?:=[^:]*)?:")


def _rename(exc: FogsimInputError, args: argparse.Namespace, labels: list[dict]) -> FogsimInputError:
    """The library names its parameters (``views[0].distance_m``, ``clear``, ``airlight=...``); on
    the command line name the option or the file the user gave."""
    msg = str(exc)
    m = _PARAM.match(msg)
    if m is None:
        return exc
    name, i, attr = m["name"], m["i"], m["attr"]
    label = None
    if name == "views" and i is not None and attr and int(i) < len(labels):
        label = labels[int(i)].get(attr)
    elif i is None and attr is None:
        single = labels[0] if len(labels) == 1 and not args.sequence else {}
        label = {"views": f"--sequence {args.sequence}" if args.sequence else single.get("image"),
                 "distance_m": single.get("distance_m"), "foggy": single.get("image"),
                 "clear": f"--clear {args.clear}" if args.clear else None,
                 "airlight": f"--airlight {args.airlight}" if args.airlight else None,
                 "t_min": "--t-min", "medium": "--medium",
                 "use_sky": f"--sky {args.sky}" if getattr(args, "sky", None) else "--sky"}.get(name)
    if label is None:
        return exc
    rest = msg[m.end():].replace(" (or a smaller min_bin_pixels)", "")  # not a defog option
    rest = re.sub(r"n_points=(\d+) tried: more \(e\.g\. (\d+)\)", r"--points \1 tried: more (e.g. --points \2)", rest)
    return FogsimInputError(f"{label}:{rest}")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from fogsim.estimate.disentangle import (
        defog,
        fit_medium,
        refog,
        view_airlight,
        view_transmittance,
    )
    from fogsim.io.atomic import atomic_write_text, check_output_folder, check_output_path, protect_inputs
    from fogsim.io.images import write_image
    from fogsim.physics.color import linear_to_srgb
    from fogsim.physics.fog import Fog

    if bool(args.sequence) == bool(args.image):
        raise FogsimInputError("give one IMAGE (with --depth) or --sequence SEQ.json")
    if args.sequence and (args.depth or args.disparity or args.clear):
        raise FogsimInputError("--depth/--disparity/--clear belong to one IMAGE; a sequence names "
                               "its depth maps in SEQ.json")
    if args.sequence and (args.camera or args.intrinsics):
        raise FogsimInputError("--camera/--intrinsics belong to one IMAGE; a sequence gives its "
                               "intrinsics in SEQ.json (\"intrinsics\" at the top or per frame)")
    if args.airlight is not None and args.airlight_model != "constant":
        raise FogsimInputError("--airlight: a known airlight is one colour; it goes with "
                               "--airlight-model constant, not directional")
    protect_inputs((args.image, "IMAGE"), (args.sequence, "--sequence"), (args.depth, "--depth input"),
                   (args.clear, "--clear image"))
    out = check_output_folder(args.out, "--out")
    named = _load_sequence(args.sequence) if args.sequence else _single(args)
    views = [v for _, v, _ in named]
    labels = [lab for _, _, lab in named]
    stems = _output_stems([n for n, _, _ in named])
    # every output named before the fit: a clash with an input (a frame's own image when -o is
    # the sequence's folder) or between outputs fails now, not after the work
    for stem in stems:
        for name in (f"{stem}_clear.png", f"{stem}_valid.png", *(f"{stem}_mor{m:g}.png" for m in args.mor_out)):
            check_output_path(out / name, "--out")
    check_output_path(out / "fit.json", "--out")
    clear = None
    if args.clear:
        from fogsim.estimate.disentangle import _linear_image

        clear = _linear_image(_read_image(Path(args.clear)), f"--clear {args.clear}")
    if len(views) < 2:
        if args.airlight_model != "constant":
            raise FogsimInputError("--airlight-model directional needs a --sequence of two or more frames")
        if args.medium != "homogeneous":
            raise FogsimInputError(f"--medium {args.medium} needs a --sequence of two or more frames (one "
                                   "image cannot separate the density from its height profile)")
        unused = [o for o, v in (("--points", args.points), ("--seed", args.seed),
                                 ("--ground-height", args.ground_height),
                                 ("--denoise-px", args.denoise_px)) if v is not None]
        if args.sky != "auto":
            unused.append("--sky")
        if args.depth and args.depth_kind == "distance":
            warn_no_effect(args, ["intrinsics", "camera"], "with --depth-kind distance on one IMAGE "
                           "(the one-view fit needs only the ray distance; the intrinsics convert "
                           "z-depth)")
        if unused:
            import warnings

            warnings.warn(f"{', '.join(unused)} {'is' if len(unused) == 1 else 'are'} not used for one "
                          "IMAGE (only by the fit across the frames of a --sequence)", UserWarning,
                          stacklevel=2)
    if args.ci == "none" or (args.ci == "auto" and len(views) > 1):
        warn_no_effect(args, ["n_boot"], "without an interval (--ci bootstrap; a --sequence's "
                       "--ci auto computes none)")
    try:
        fit = fit_medium(views, medium=args.medium, airlight=_airlight_values(args.airlight),
                         n_points=_POINTS if args.points is None else args.points,
                         ground_height_m=_GROUND_HEIGHT_M if args.ground_height is None else args.ground_height,
                         clear=clear, rng=_SEED if args.seed is None else args.seed,
                         airlight_model=args.airlight_model,
                         use_sky={"auto": None, "on": True, "off": False}[args.sky]
                         if len(views) > 1 else None,
                         denoise_px=0 if args.denoise_px is None or len(views) < 2 else args.denoise_px,
                         ci=args.ci, n_boot=args.n_boot)
    except FogsimInputError as exc:
        raise _rename(exc, args, labels) from None
    # the exposure of the written images: sRGB inputs as they were, linear ones (any scale) with
    # the airlight (the brightest the fog gets) at 0.9; recorded as fit.json's "encode_scale"
    a = np.asarray(fit.airlight_rgb)
    encode_scale = 1.0
    if not all(np.asarray(v.image).dtype.kind == "u" for v in views) and float(a.max()) > 0:
        encode_scale = 0.9 / float(a.max())

    def srgb8(lin):
        x = np.nan_to_num(np.asarray(lin, np.float64) * encode_scale, nan=0.0)
        return np.clip(np.rint(linear_to_srgb(np.clip(x, 0, 1)) * 255), 0, 255).astype(np.uint8)

    rec = fit.as_dict()
    # the written PNGs are sRGB(encode_scale x linear): 1 for 8/16-bit sRGB inputs, 0.9 / max(A)
    # for linear .exr/.npy ones (their scale is arbitrary); linear = decode(png) / encode_scale
    rec["encode_scale"] = float(encode_scale)
    rec["frames"] = []
    for (name, v, _), stem in zip(named, stems):
        res = defog(v, fit, t_min=args.t_min)
        write_image(out / f"{stem}_clear.png", srgb8(res.clear_linear))
        write_image(out / f"{stem}_valid.png", (res.valid * 255).astype(np.uint8))
        fr = {"image": name, "clear": f"{stem}_clear.png", "valid": f"{stem}_valid.png",
              "valid_fraction": float(res.valid.mean()), "refogged": {}}
        for mor in args.mor_out:
            new = Fog.from_mor(mor) if args.medium == "homogeneous" else \
                type(fit.medium)(Fog.from_mor(mor), fit.medium.scale_height_m, fit.medium.ground_height_m)
            t = view_transmittance(v, new)
            # where the clear scene is not recovered, from the foggy view itself (no black holes)
            img = refog(np.where(res.valid[..., None], res.clear_linear, np.nan), t, view_airlight(v, fit),
                        foggy_linear=v.image, transmittance_in=res.transmittance)
            fname = f"{stem}_mor{mor:g}.png"
            write_image(out / fname, srgb8(img))
            fr["refogged"][f"{mor:g}"] = fname
        rec["frames"].append(fr)
    rec = json_safe(rec)
    atomic_write_text(out / "fit.json", json.dumps(rec, indent=2) + "\n")
    if args.json:
        report_after_commit(args, json.dumps(rec))
    else:
        h = f", scale height {fit.scale_height_m:.3g} m" if fit.scale_height_m else ""
        ci = fit.info.get("beta_ci95")
        ci_txt = (f", 95 % [{ci[0]:.4g}, {ci[1]:.4g}]" if ci is not None and all(map(math.isfinite, ci))
                  else "")
        report_after_commit(args, f"fog: MOR {fit.mor_m:.4g} m (beta {fit.beta_per_m:.4g} 1/m{ci_txt}{h}), airlight "
              f"({', '.join(f'{x:.3g}' for x in fit.airlight_rgb)}), {fit.method}, "
              f"{fit.n_points} points; wrote {len(named)} clear frame(s) to {out}/")
        if fit.info.get("flags"):
            report_after_commit(args, f"flags: {', '.join(fit.info['flags'])} (weak_signal: the frames barely constrain "
                  "the density; see docs/defog.md)")
    return 0
