"""``fogsim capture``: capture linear (foggy) radiance with a camera model (docs/camera.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fogsim.cli.common import deprecated_alias, nonnegative_int, positive_float, report_after_commit
from fogsim.errors import FogsimInputError

EPILOG = """examples:
  fogsim capture foggy_mor_50.exr --camera-model automotive --seed 0 -o captured.png
  fogsim capture render.exr --camera-model cityscapes --raw raw.npy --dn dn.png -o out.png
  fogsim capture photo.png --unprocess --camera-model phone --luminance-scale 3000 -o phone.png
"""


#: Inputs that hold linear radiance (read by read_linear_rgb), never an 8-bit photo.
LINEAR_SUFFIXES = (".exr", ".npy", ".npz")

#: The capture API's parameter names and the flags of this command that set them.
_FLAGS = (("luminance_scale_cd_m2", "--luminance-scale"), ("exposure_s", "--exposure-s"))


def cli_message(msg: str, input_path: str) -> str:
    """A :func:`~fogsim.camera.camera_model.capture` message in the command's words: a leading
    ``radiance`` names the input file, the parameters in the text name their flags
    (``luminance_scale_cd_m2`` -> ``--luminance-scale``, ``exposure_s`` -> ``--exposure-s``); a
    leading ``param=value:`` is left to the CLI's own rewrite (``--iso 1e+308: ...``)."""
    head, sep, body = msg.partition(": ")
    if not sep:
        return msg
    if head == "radiance":
        head = str(input_path)
    elif head.startswith("radiance x "):  # the luminance check: radiance x luminance_scale_cd_m2
        head = f"{input_path} x {head[len('radiance x '):]}"
    for api, flag in _FLAGS:
        body = body.replace(api, flag)
        if not head.startswith(f"{api}="):  # ``exposure_s=...:`` stays for the CLI's rewrite
            head = head.replace(api, flag)
    return f"{head}{sep}{body}"


def add_parser(sub: argparse._SubParsersAction) -> None:
    try:
        from fogsim.camera.camera_model import CAMERA_PRESETS

        names = sorted(CAMERA_PRESETS)
    except Exception:  # noqa: BLE001 - the presets must never break --help
        names = ["ideal"]
    p = sub.add_parser("capture", help="capture linear radiance with a camera model (optics, "
                       "sensor noise, ISP)",
                       description="Capture linear scene radiance (EXR/.npy, e.g. a path-traced "
                       "foggy frame in cd/m^2, or fogsim's linear output) with a camera: optics "
                       "(PSF, glare, bloom, vignetting, chromatic aberration, distortion), auto "
                       "exposure, sensor (shot, read, dark, fixed-pattern noise, full well, ADC) and "
                       "ISP (white balance, demosaic, colour matrix, tone curve, denoise, sharpen, "
                       "JPEG). docs/camera.md.", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="linear RGB radiance: .exr, .npy or .npz (or an sRGB photo with "
                   "--unprocess)")
    p.add_argument("-o", "--output", required=True, help="processed image (.png, 8-bit sRGB)")
    p.add_argument("--camera-model", dest="camera", default="automotive", choices=names,
                   help="camera preset (default automotive; ideal: a perfect camera)")
    # the 0.1.0 spelling, kept for one release: every other command reads --camera as a camera JSON
    p.add_argument("--camera", dest="camera", choices=names, action=deprecated_alias("--camera-model"),
                   help=argparse.SUPPRESS)
    p.add_argument("--seed", type=nonnegative_int("--seed"), default=0,
                   help="seed of the temporal sensor noise (default 0)")
    p.add_argument("--luminance-scale", dest="luminance_scale", type=positive_float("--luminance-scale"),
                   default=None, metavar="CD_M2",
                   help="luminance of radiance 1.0 in cd/m^2 (default: 3000 with --unprocess; "
                   "else 1 for an absolute render, one whose log-average exceeds 1 cd/m^2 or "
                   "with a value above 10 (lamps, sky), and 3000 with a warning for a relative "
                   "image: give 1 for a dark render in cd/m^2)")
    p.add_argument("--exposure-s", dest="exposure_s", type=positive_float("--exposure-s"),
                   help="exposure time, s (default: the camera's auto exposure, for --iso "
                   "when given)")
    p.add_argument("--iso", type=positive_float("--iso"), help="ISO (default: the sensor's base "
                   "ISO, which the auto exposure raises once the exposure time reaches the "
                   "camera's limit; with --exposure-s it stays at the base ISO; below the base "
                   "ISO it runs at the base ISO)")
    p.add_argument("--unprocess", action="store_true",
                   help="the input is an 8-bit sRGB photo: unprocess it with the camera's ISP "
                   "first (Brooks et al. 2019)")
    p.add_argument("--raw", help="also write the normalised raw mosaic (.npy float32)")
    p.add_argument("--dn", help="also write the raw digital numbers (16-bit .png/.tif or .npy)")
    p.add_argument("--json", action="store_true", help="print the capture record as JSON")
    p.set_defaults(func=run_capture_cmd)


def run_capture_cmd(args: argparse.Namespace) -> int:
    from fogsim.camera.camera_model import camera_preset, capture
    from fogsim.io.atomic import check_output_path, protect_inputs
    from fogsim.io.images import has_image_writer, read_linear_rgb, read_rgb, write_image, write_npy

    protect_inputs((args.input, "input image"))
    outs = [(args.output, "-o")] + [(v, k) for v, k in ((args.raw, "--raw"), (args.dn, "--dn")) if v]
    seen: dict[str, tuple[str, str]] = {}
    for path, opt in outs:  # before the outputs are claimed: name both options
        key = str(Path(path).resolve())
        if key in seen:
            other_path, other = seen[key]
            raise FogsimInputError(f"{opt} {path}: the same file as {other} {other_path}; expected a "
                                   "different file name for each output")
        seen[key] = (path, opt)
    for path, opt in outs:
        check_output_path(path, opt)
    if not has_image_writer(args.output) or Path(args.output).suffix.lower() == ".npy":
        raise FogsimInputError(f"-o {args.output}: expected an image name (.png, .tif, .jpg)")
    if args.raw and not str(args.raw).lower().endswith(".npy"):
        raise FogsimInputError(f"--raw {args.raw}: expected a .npy file name")
    if args.dn and Path(args.dn).suffix.lower() not in (".png", ".tif", ".tiff", ".npy"):
        raise FogsimInputError(f"--dn {args.dn}: expected a 16-bit .png, .tif or .npy file name "
                               "(other formats keep only 8 bits of the raw numbers)")
    camera = camera_preset(args.camera)
    if args.unprocess:
        from fogsim.camera.unprocess import unprocess_to_linear

        if Path(args.input).suffix.lower() in LINEAR_SUFFIXES:
            raise FogsimInputError(f"{args.input}: --unprocess expects an 8-bit sRGB photo (.png, "
                                   f".jpg, .tif), got a linear {Path(args.input).suffix} file; "
                                   "capture linear radiance without --unprocess")
        srgb = read_rgb(args.input, "sRGB photo (--unprocess)").astype(np.float32) / 255.0
        radiance = unprocess_to_linear(srgb, camera.isp)
        from fogsim.camera.isp import apply_ccm

        radiance = apply_ccm(radiance, np.asarray(camera.isp.ccm_cam_to_srgb)).astype(np.float32)
        radiance = np.maximum(radiance, 0.0)
        if args.luminance_scale is None:  # relative by construction: no guess, no warning
            from fogsim.camera.camera_model import DEFAULT_LUMINANCE_SCALE_CD_M2

            args.luminance_scale = DEFAULT_LUMINANCE_SCALE_CD_M2
    else:
        radiance = read_linear_rgb(args.input)
    try:
        res = capture(radiance, camera, np.random.default_rng(args.seed),
                      luminance_scale_cd_m2=args.luminance_scale, exposure_s=args.exposure_s,
                      iso=args.iso)
    except FogsimInputError as exc:  # the API's "radiance" and parameters: the file and flags
        raise FogsimInputError(cli_message(str(exc), args.input)) from None
    write_image(args.output, np.clip(np.rint(res.srgb * 255.0), 0, 255).astype(np.uint8))
    if args.raw:
        write_npy(args.raw, res.raw_normalised.astype(np.float32))
    if args.dn:
        dn = res.raw_dn if res.raw_dn is not None else np.clip(
            np.rint(res.raw_normalised * 65535.0), 0, 65535).astype(np.uint16)
        if str(args.dn).lower().endswith(".npy"):
            write_npy(args.dn, dn)
        else:
            write_image(args.dn, dn.astype(np.uint16))
    rec = {"output": str(args.output), "camera": camera.name, "exposure_s": res.exposure_s,
           "iso": res.iso, **{k: v for k, v in res.info.items() if k not in ("camera", "exposure_s", "iso")}}
    if args.json:
        report_after_commit(args, json.dumps(rec))
    else:
        report_after_commit(args, f"wrote {args.output}  (camera {camera.name}, exposure "
                                  f"{res.exposure_s:.3g} s, ISO {res.iso:.0f})")
    return 0
