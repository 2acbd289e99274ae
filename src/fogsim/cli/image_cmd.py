"""``fogsim image``: fog one camera image from its depth, disparity or stereo pair."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from fogsim.cli.common import (
    add_depth_arguments,
    add_fog_arguments,
    add_mode_argument,
    finite_float,
    format_output,
    given,
    media_from_args,
    nonnegative_int,
    parse_intrinsics,
    positive_float,
    warn_no_effect,
)
from fogsim.errors import FogsimInputError

EPILOG = """examples:
  fogsim image left.png --depth depth.npy --intrinsics 2262,2265,1096,513 --mor 150 -o foggy.png
  fogsim image city_leftImg8bit.png --disparity city_disparity.png --camera city_camera.json \\
      --beta 0.005 0.01 0.02 --mode reference -o out/foggy_{beta}.png --transmittance out/t_{beta}.png
  fogsim image left.png --right right.png --camera cam.json --mor 300 -o foggy.png
  fogsim image img.png --depth kitti_depth.png --depth-scale 0.00390625 --camera cam.json --mor 80 -o f.png
  fogsim image night.png --depth depth.npy --intrinsics 2262,2265,1096,513 --mor 60 --night -o f.png
  fogsim image night.png --depth depth.npy --camera cam.json --mor 60 --lights lights.json -o f.png
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("image", help="fog a camera image from metric depth or disparity",
                       description="Fog a clear RGB image with the atmospheric scattering model "
                       "I = t R + (1 - t) L, t = exp(-beta d), from metric depth, a Cityscapes "
                       "disparity PNG or a rectified stereo pair.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rgb", metavar="RGB", help="clear 8-bit RGB image (left image of a stereo pair)")
    src = p.add_argument_group("geometry (give one of --depth, --disparity, --right)")
    add_depth_arguments(src)
    src.add_argument("--right", metavar="R", help="right image of a rectified stereo pair; "
                     "disparity by OpenCV SGBM (needs --camera with baseline)")
    src.add_argument("--completion", choices=("nearest", "stereoscopic"), default="nearest",
                     help="filling invalid disparity: nearest (the Foggy Cityscapes baseline, "
                     "default) or stereoscopic (SLIC + RANSAC planes as Foggy Cityscapes; needs "
                     "--disparity and --right)")
    src.add_argument("--completion-preset", choices=("reference", "physical"), default="reference",
                     help="stereoscopic completion: as published, or with planes in inverse depth "
                     "and clamped segments refilled")
    src.add_argument("--seed", type=nonnegative_int("--seed"), default=0,
                     help="run seed of the stereoscopic completion's RANSAC, >= 0 (default 0); with the "
                     "frame id from the file name it gives the generator `fogsim cityscapes` uses")
    src.add_argument("--camera", metavar="J", help="camera JSON (Cityscapes, Synscapes or "
                     "{fx, fy, cx, cy, baseline_m})")
    src.add_argument("--intrinsics", metavar="fx,fy,cx,cy", help="intrinsics in pixels "
                     "(0-based principal point) instead of --camera")
    src.add_argument("--baseline", type=positive_float("--baseline"), metavar="B",
                     help="stereo baseline in metres (overrides the camera JSON)")
    add_fog_arguments(p)
    g = p.add_argument_group("model")
    add_mode_argument(g)
    g.add_argument("--refine", choices=("guided", "dbf", "none"), help="transmittance refinement "
                   "(default: guided in reference mode, none in physical mode; dbf: Foggy "
                   "Cityscapes-DBF, needs --instance-ids)")
    g.add_argument("--instance-ids", metavar="PATH", help="Cityscapes gtFine_instanceIds 16-bit "
                   "PNG: the semantic reference of --refine dbf")
    g.add_argument("--camera-height", type=finite_float("--camera-height"), default=1.5,
                   metavar="M",
                   help="camera height above the fog's ground (its ground_height_m; world z 0 for "
                   "a field without one) for --height-fog / --fog-field (default: the --camera "
                   "JSON's extrinsic z, else 1.5 m)")
    g.add_argument("--pitch", type=finite_float("--pitch"), default=0.0, metavar="RAD",
                   help="camera pitch for --height-fog / --fog-field, radians, positive looks up "
                   "(default: the --camera JSON's extrinsic pitch, Cityscapes sign, else 0)")
    g.add_argument("--airlight", default="auto", metavar="auto|dcp|R,G,B",
                   help="atmospheric light: auto (Foggy Cityscapes estimator), dcp, or sRGB values in [0,1]")
    n = p.add_argument_group("night and dense fog (docs/night_fog.md)")
    n.add_argument("--night", action="store_true",
                   help="the night model of the NIGHT config: airlight of the light sources (Sun et "
                   "al. 2005, the fog's HG phase), the lamps' heads and their small-angle halo; "
                   "without --lights the lights are detected in the image (bright blobs with "
                   "depth). Example: --night --mor 60")
    n.add_argument("--glow", action="store_true",
                   help="with --night: add the APSF glow (off by default: against the path tracer it "
                   "lowered the scores, docs/night_fog.md); the lamps' heads then keep a halo only "
                   "for what they show beyond their light")
    n.add_argument("--blur", action="store_true",
                   help="with --night: add the multiple-scattering blur (off by default, as --glow)")
    n.add_argument("--lights", metavar="L.json", help="light sources (implies --night): a JSON list "
                   "of {\"position_m\": [x, y, z] (camera frame: x right, y down, z forward), "
                   "\"intensity_cd\": 5000, \"kind\": \"point\"|\"spot\", \"direction\", "
                   "\"cone_half_angle_deg\", \"falloff_deg\"}")
    n.add_argument("--light-labels", metavar="PATH", help="Cityscapes labelIds PNG: detect lights "
                   "only on traffic lights (19) and vehicles (26-33)")
    n.add_argument("--white-nits", type=positive_float("--white-nits"), default=10.0, metavar="Y",
                   help="exposure: luminance in cd/m^2 that maps to white (default 10)")
    c = p.add_argument_group("camera (docs/camera.md)")
    c.add_argument("--camera-model", dest="camera_model", metavar="P",
                   help="capture the fog with a camera model (fogsim capture's presets: ideal, "
                   "automotive, cityscapes, phone): the clear photo is unprocessed to radiance "
                   "with the camera's ISP (Brooks et al. 2019), fogged there, then captured "
                   "(optics, auto exposure, sensor noise, ISP)")
    c.add_argument("--camera-seed", dest="camera_seed", type=nonnegative_int("--camera-seed"),
                   default=0, help="seed of the camera's sensor noise (default 0)")
    c.add_argument("--luminance-scale", dest="luminance_scale", type=positive_float("--luminance-scale"),
                   metavar="CD_M2", help="with --camera-model: luminance of a white pixel of the "
                   "photo, cd/m^2 (default 3000 by day; --white-nits with --night)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="foggy image (.png); use {mor} or {beta} with several densities")
    o.add_argument("--transmittance", metavar="T", help="also write the transmittance: .png "
                   "(round(255 t)) or .npy (float32)")
    o.add_argument("--json", action="store_true", help="print a JSON record per output on stdout")
    p.set_defaults(func=run)


def _intrinsics(args: argparse.Namespace):
    from fogsim.camera.intrinsics import Intrinsics
    from fogsim.io.depth import read_camera_json

    if args.camera and args.intrinsics:
        raise FogsimInputError("give --camera or --intrinsics, not both")
    k = read_camera_json(args.camera) if args.camera else (
        parse_intrinsics(args.intrinsics) if args.intrinsics else None)
    if k is not None and args.baseline is not None:
        k = Intrinsics(**{**k.__dict__, "baseline_m": args.baseline})
    return k


def _geometry(args: argparse.Namespace, rgb: np.ndarray):
    """Return (depth_m or None, distance_m or None, intrinsics, source description)."""
    from fogsim.camera.geometry import disparity_to_depth
    from fogsim.camera.stereo import disparity_sgbm
    from fogsim.io.depth import read_cityscapes_disparity, read_depth
    from fogsim.io.images import read_rgb

    sources = [n for n in ("depth", "disparity", "right") if getattr(args, n)]
    stereo_completion = args.completion == "stereoscopic"
    if stereo_completion:
        if not (args.disparity and args.right) or args.depth:
            raise FogsimInputError("--completion stereoscopic needs --disparity (Cityscapes PNG) and "
                                   "--right (the right image, for the photo-consistency check)")
    elif len(sources) != 1:
        raise FogsimInputError("give exactly one of --depth, --disparity or --right")
    k = _intrinsics(args)
    if args.depth:
        dm = read_depth(args.depth, scale_m=args.depth_scale, key=args.depth_key)
        if dm.depth_m.shape != rgb.shape[:2]:
            raise FogsimInputError(f"{args.depth}: depth shape {dm.depth_m.shape} does not match the "
                                   f"image {args.rgb} {rgb.shape[:2]}")
        if not (dm.depth_m > 0).any():  # NaN and 0 are holes (no measurement); inf is sky
            raise FogsimInputError(f"{args.depth}: depth has no valid pixel (every value is NaN or "
                                   "0: no measurement) to fill the holes from")
        if dm.resolved_kind(args.depth_kind, given(args, "depth_kind")) == "distance":
            return None, dm.depth_m, k, dm.source
        if k is None:
            raise FogsimInputError(f"{args.depth}: z-depth needs intrinsics (--camera J or "
                                   "--intrinsics fx,fy,cx,cy); use --depth-kind distance if the "
                                   "values are camera-to-point distances")
        return dm.depth_m, None, k, dm.source
    if k is None or k.baseline_m is None:
        raise FogsimInputError("--disparity/--right need --camera with a stereo baseline "
                               "(or --baseline)")
    if args.disparity:
        dm = read_cityscapes_disparity(args.disparity, k)
        if dm.depth_m.shape != rgb.shape[:2]:
            raise FogsimInputError(f"{args.disparity}: disparity shape {dm.depth_m.shape} does not "
                                   f"match the image {args.rgb} {rgb.shape[:2]}")
        if stereo_completion:
            from fogsim.image.depth_completion import complete_depth_stereoscopic
            from fogsim.io.images import read_image_raw

            right = read_rgb(args.right, "right image")
            if right.shape != rgb.shape:
                raise FogsimInputError(f"stereo pair: left {args.rgb} {rgb.shape} and right "
                                       f"{args.right} {right.shape} differ in shape; a rectified "
                                       "pair has equal sizes")
            raw = read_image_raw(args.disparity, "disparity")
            from fogsim.datasets.cityscapes import completion_rng, frame_id_of

            fid = frame_id_of(args.rgb)  # the same generator as `fogsim cityscapes`
            if dm.invalid.all():
                raise FogsimInputError(f"{args.disparity}: every disparity pixel is 0 (no "
                                       "measurement); no depth to complete from")
            try:
                res = complete_depth_stereoscopic(rgb, right, raw, k,
                                                  rng=completion_rng(args.seed, fid),
                                                  preset=args.completion_preset)
            except FogsimInputError as exc:
                msg = str(exc)
                if msg.startswith("left: a "):  # the image is too small: name it
                    raise FogsimInputError(f"{args.rgb}: {msg[len('left: '):]} "
                                           "(--completion nearest)") from None
                raise
            return res.depth_m, None, k, (f"{dm.source}, stereoscopic completion (seed {args.seed}, "
                                          f"frame {fid})")
        if dm.invalid.all():
            raise FogsimInputError(f"{args.disparity}: every disparity pixel is 0 (no measurement); "
                                   "no depth to fill from")
        return dm.depth_m, None, k, dm.source
    right = read_rgb(args.right, "right image")
    disp = disparity_sgbm(rgb, right, left_name=str(args.rgb), right_name=str(args.right))
    if not np.any(disp > 0):  # 0 is a match at infinity; nothing nearer: no pair
        raise FogsimInputError(f"stereo pair: left {args.rgb} and right {args.right}: SGBM matched "
                               "no pixel with a disparity > 0 (identical images, or not a "
                               "rectified left/right pair?)")
    depth = disparity_to_depth(np.nan_to_num(disp, nan=0.0), k.baseline_m, k.fx)
    depth[np.isnan(disp)] = np.nan
    return depth, None, k, f"{Path(args.right).name} (SGBM)"


def protect_and_plan_outputs(args: argparse.Namespace, fogs: list) -> list[tuple[Path, Path | None]]:
    """Protect the inputs of the call and validate every output name before any work.

    Returns ``(image output, transmittance output or None)`` per fog. Refused (one-line
    :class:`FogsimInputError`): a folder or unwritable folder as output, an output that is an
    input, two outputs that resolve to the same file (also once the ``{mor}``/``{beta}``
    placeholders are filled), a suffix OpenCV has no encoder for.
    """
    from fogsim.io.atomic import check_not_a_folder_name, check_output_path, protect_inputs
    from fogsim.io.images import has_image_writer

    protect_inputs((args.rgb, "RGB image"), (args.depth, "--depth input"),
                   (args.disparity, "--disparity input"), (args.right, "--right image"),
                   (args.camera, "--camera JSON"), (args.instance_ids, "--instance-ids input"),
                   (getattr(args, "lights", None), "--lights JSON"),
                   (getattr(args, "light_labels", None), "--light-labels input"))
    if args.output == "":
        raise FogsimInputError("-o '': expected a file name")
    check_not_a_folder_name(args.output, "-o")
    if args.transmittance is not None:
        check_not_a_folder_name(args.transmittance, "--transmittance")
    if args.transmittance is not None and not args.transmittance.lower().endswith((".png", ".npy")):
        raise FogsimInputError(f"--transmittance {args.transmittance}: expected a .png or .npy name")
    many = len(fogs) > 1
    plan: list[tuple[Path, Path | None]] = []

    def fill(template: str, fog, param: str) -> Path:
        try:
            return format_output(template, fog, many)
        except FogsimInputError as exc:  # format_output speaks of -o; name the right option
            msg = str(exc)
            raise FogsimInputError(param + msg[2:] if msg.startswith("-o ") else msg) from None

    for fog in fogs:
        out = fill(args.output, fog, "-o")
        if not has_image_writer(out):
            raise FogsimInputError(f"-o {out}: no image encoder for the suffix {out.suffix!r}; "
                                   "use .png (or .jpg, .tif, .webp, ...)")
        check_output_path(out, "-o")  # claimed: a second output onto it is refused
        tpath = None
        if args.transmittance is not None:
            tpath = fill(args.transmittance, fog, "--transmittance")
            check_output_path(tpath, "--transmittance")
        plan.append((out, tpath))
    return plan


def _mor_text(mor_m: float) -> str:
    """A MOR for a line of text: one decimal in the usual range, else 4 significant digits
    (1e308 printed 300 digits, 1e-30 printed 0.0)."""
    return f"{mor_m:.1f}" if 0.1 <= mor_m < 1e6 else f"{mor_m:.4g}"


def _captured(args: argparse.Namespace, rgb: np.ndarray, res) -> tuple[np.ndarray, dict]:
    """``--camera-model``: the clear photo unprocessed to camera radiance with the camera's ISP,
    fogged there with the result's transmittance and airlight (the night model's output is
    unprocessed as a whole), captured by the camera: uint8 sRGB, and the capture's record."""
    from fogsim.camera.camera_model import camera_preset, capture
    from fogsim.camera.isp import apply_ccm
    from fogsim.camera.unprocess import unprocess_to_linear

    cam = camera_preset(args.camera_model)
    if res.config.night is not None:
        radiance = unprocess_to_linear(res.foggy.astype(np.float32) / 255.0, cam.isp)
        scale = args.luminance_scale or args.white_nits
    else:
        clear = unprocess_to_linear(rgb.astype(np.float32) / 255.0, cam.isp)
        a = np.asarray(res.airlight.value, np.float32).reshape(1, 1, 3)
        air = unprocess_to_linear(np.broadcast_to(a, (2, 2, 3)).copy(), cam.isp)[0, 0]
        t = np.asarray(res.transmittance, np.float32)
        t = t[..., None] if t.ndim == 2 else t
        radiance = clear * t + air * (1.0 - t)
        scale = args.luminance_scale or 3000.0
    radiance = np.maximum(apply_ccm(radiance, np.asarray(cam.isp.ccm_cam_to_srgb)), 0.0)
    out = capture(radiance.astype(np.float32), cam, np.random.default_rng(args.camera_seed),
                  luminance_scale_cd_m2=scale)
    record = {"model": cam.name, "seed": args.camera_seed, "luminance_scale_cd_m2": float(scale),
              "exposure_s": float(out.exposure_s),
              "iso": float(out.iso) if np.isfinite(out.iso) else None}  # None: the ideal sensor
    return np.clip(np.rint(out.srgb * 255.0), 0, 255).astype(np.uint8), record


def _check_options(args: argparse.Namespace) -> None:
    """Cheap consistency checks of the options, before any file is read."""
    if getattr(args, "camera_model", None):
        from fogsim.camera.camera_model import camera_preset

        try:
            camera_preset(args.camera_model)
        except FogsimInputError as exc:
            raise FogsimInputError(f"--camera-model {args.camera_model}: {exc}") from None
    elif getattr(args, "luminance_scale", None) is not None:
        raise FogsimInputError("--luminance-scale: only with --camera-model")
    refine = args.refine
    if args.instance_ids and refine != "dbf":
        raise FogsimInputError(f"--instance-ids {args.instance_ids}: only used by --refine dbf "
                               f"(refine is {refine or 'the default'})")
    if refine == "dbf" and not args.instance_ids:
        raise FogsimInputError("--refine dbf needs --instance-ids PATH (Cityscapes gtFine_instanceIds PNG)")
    _warn_unused_options(args)


def _warn_unused_options(args: argparse.Namespace) -> None:
    """One warning per group of options given where they change nothing (a flag must have an
    effect or say that it has none)."""
    if not (args.night or args.lights):
        warn_no_effect(args, ["white_nits", "light_labels", "glow", "blur"], "without --night or --lights")
    elif args.lights:
        warn_no_effect(args, ["light_labels"], "with --lights (the labels steer the light detection)")
    if not getattr(args, "camera_model", None):
        warn_no_effect(args, ["camera_seed"], "without --camera-model")
    if args.depth:
        warn_no_effect(args, ["completion", "completion_preset", "seed", "baseline"],
                       "with --depth (they turn --disparity / --right into depth)")
    else:
        warn_no_effect(args, ["depth_kind", "depth_scale", "depth_key"],
                       "with --disparity / --right (Cityscapes disparity gives z-depth)")
        if args.completion != "stereoscopic":
            warn_no_effect(args, ["completion_preset", "seed"], "without --completion stereoscopic")
    if args.height_fog is None and not args.fog_field:
        warn_no_effect(args, [("camera_height", "--camera-height"), ("pitch", "--pitch")],
                       "in homogeneous fog (they place the camera in --height-fog or --fog-field)")


def camera_mount_from_args(args: argparse.Namespace) -> dict:
    """The camera's height, pitch and roll (:class:`~fogsim.image.pipeline.ImageGeometry`
    keywords) of a parsed ``fogsim image`` command line: ``--camera-height`` / ``--pitch`` where
    given, else, for a heterogeneous medium, the ``--camera`` JSON's extrinsic
    (:func:`~fogsim.datasets.cityscapes.camera_mount`, the reading of ``fogsim cityscapes`` and
    ``fogsim folders``: its roll too, ``camera_roll_rad``), else 1.5 m and level. The height is
    above the medium's ground (:func:`~fogsim.image.pipeline.ground_height_m`).
    ``--camera-height`` and ``--pitch`` together replace the JSON's mount, roll included (the
    file is not read)."""
    mount = {"camera_height_m": args.camera_height, "camera_pitch_rad": args.pitch}
    heterogeneous = args.height_fog is not None or bool(getattr(args, "fog_field", None))
    if heterogeneous and getattr(args, "camera", None) and not (given(args, "camera_height")
                                                                and given(args, "pitch")):
        from fogsim.datasets.cityscapes import camera_mount

        try:
            from_file = camera_mount(args.camera)
        except FogsimInputError as exc:
            raise FogsimInputError(f"{exc}; or give --camera-height and --pitch") from None
        if given(args, "camera_height"):
            from_file["camera_height_m"] = args.camera_height
        if given(args, "pitch"):
            from_file["camera_pitch_rad"] = args.pitch
        return from_file
    return mount


def fog_config_from_args(args: argparse.Namespace, airlight_rgb):
    """The image plan's config (mode, refinement, airlight, night) and the given lights of a
    parsed ``fogsim image`` command line: one definition for the command and for ``fogsim view``.

    With ``--night`` / ``--lights`` the base is ``NIGHT``, named after what differs from it
    (``night+night.glow=True,refine=guided``; the record's ``night`` entry holds every field)."""
    from fogsim.image.pipeline import FOGGY_CITYSCAPES, NIGHT, PHYSICAL

    night_on = bool(args.night or getattr(args, "lights", None))
    if night_on and args.mode == "reference":
        raise FogsimInputError("--night/--lights: the night model is linear light; use --mode physical")
    base = NIGHT if night_on else FOGGY_CITYSCAPES if args.mode == "reference" else PHYSICAL
    config = base.with_(**({"refine": args.refine} if args.refine and args.refine != base.refine else {}))
    config = config.with_(airlight=airlight_rgb, name=config.name)
    lights = None
    if night_on:
        import dataclasses

        night = dataclasses.replace(NIGHT.night, white_nits=args.white_nits,
                                    glow=bool(getattr(args, "glow", False)) or NIGHT.night.glow,
                                    blur=bool(getattr(args, "blur", False)) or NIGHT.night.blur)
        config = config.with_(night=night)
        if args.lights:
            from fogsim.image.lights import read_lights_json

            lights = read_lights_json(args.lights)
    return config, lights


def run(args: argparse.Namespace) -> int:
    from fogsim.cli.common import report_after_commit
    from fogsim.image.airlight import estimate_airlight
    from fogsim.image.pipeline import ImageGeometry, fog_image
    from fogsim.io.images import read_rgb, write_image, write_npy

    media = media_from_args(args)
    plan = protect_and_plan_outputs(args, media)  # before any compute: bad names cost nothing
    _check_options(args)
    rgb = read_rgb(args.rgb)
    depth, distance, k, source = _geometry(args, rgb)
    mount = camera_mount_from_args(args)

    def geometry_for(medium) -> ImageGeometry:
        """The image geometry: the camera stands ``camera_height_m`` over the medium's ground."""
        return ImageGeometry(depth_m=depth, distance_m=distance, intrinsics=k, **mount)

    airlight = "reference" if args.airlight == "auto" else args.airlight
    L = estimate_airlight(rgb, airlight)  # once for all densities
    config, lights = fog_config_from_args(args, L)
    light_labels = None
    if (args.night or args.lights) and args.light_labels:
        from fogsim.io.images import read_image_raw

        light_labels = read_image_raw(args.light_labels, "light labels")
        # a colour PNG would pick channel values as label ids
        if light_labels.shape != rgb.shape[:2] or not np.issubdtype(light_labels.dtype, np.integer):
            raise FogsimInputError(f"--light-labels {args.light_labels}: expected a grey "
                                   f"{rgb.shape[1]}x{rgb.shape[0]} PNG of label ids, got "
                                   f"{light_labels.dtype} shape {light_labels.shape}")
    instance_ids = None
    if args.instance_ids:
        from fogsim.io.images import read_image_raw

        instance_ids = read_image_raw(args.instance_ids, "instance ids")
        if instance_ids.shape != rgb.shape[:2]:
            raise FogsimInputError(f"--instance-ids {args.instance_ids}: expected a grey "
                                   f"{rgb.shape[1]}x{rgb.shape[0]} PNG, got shape {instance_ids.shape}")
    results = []
    for medium, (out, tpath) in zip(media, plan):  # compute everything first, then write
        t0 = time.perf_counter()
        res = fog_image(rgb, geometry_for(medium), medium, config, instance_ids=instance_ids, lights=lights,
                        light_labels=light_labels)
        results.append((res, out, tpath, time.perf_counter() - t0))
    if args.camera_model:
        results = [(res, out, tpath, secs, _captured(args, rgb, res)) for res, out, tpath, secs in results]
    else:
        results = [(res, out, tpath, secs, None) for res, out, tpath, secs in results]
    for res, out, tpath, secs, captured in results:
        captured, camera_rec = captured if captured is not None else (None, None)
        write_image(out, res.foggy if captured is None else captured)
        if tpath is not None:
            if tpath.suffix.lower() == ".npy":
                write_npy(tpath, res.transmittance.astype(np.float32))
            else:
                write_image(tpath, res.transmittance_uint8())
        rec = {"output": str(out), "transmittance": str(tpath) if tpath else None,
               "depth_source": source, "seconds": round(secs, 4), **res.parameters()}
        if args.lights:  # the given lights (their count is night_lights)
            rec["lights_file"] = str(args.lights)
        if camera_rec is not None:  # the output went through this camera
            rec["camera_model"] = camera_rec
        if args.json:
            report_after_commit(args, json.dumps(rec))
        else:
            rf = res.fog  # the same numbers as the --json record
            vis = "" if rf.contrast == 0.05 else \
                f", visibility {rf.stated_visibility_m:.4g} m at {100 * rf.contrast:g} % contrast"
            ground = " at the ground" if args.height_fog is not None else ""
            cam = "" if camera_rec is None else (
                f", camera {camera_rec['model']} (seed {camera_rec['seed']}, "
                f"{camera_rec['exposure_s']:.3g} s"
                + ("" if camera_rec["iso"] is None else f", ISO {camera_rec['iso']:.4g}") + ")")
            report_after_commit(args, f"wrote {out}  (beta {rf.sigma_t_per_m:.4g}/m{ground}, MOR {_mor_text(rf.mor_m)} m{vis}, "
                  f"mode {res.mode}, refine {res.refine}, airlight "
                  f"{np.round(res.airlight.value, 3).tolist()}{cam})"
                  + (f" and {tpath}" if tpath else ""))
    return 0
