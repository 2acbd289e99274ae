"""``fogsim render``: a paired path-traced dataset (clear + fog levels) of procedural streets."""

from __future__ import annotations

import argparse
import json
import re
import sys

from fogsim.cli.common import (add_engine_arguments, add_fog_arguments, deprecated_alias, media_from_args,
                               nonnegative_int, output_root, positive_float)
from fogsim.render._mitsuba import VARIANTS


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise argparse.ArgumentTypeError(f"--size must be WIDTHxHEIGHT with sizes >= 2 px, e.g. 1024x512, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _exposure(text: str) -> str | float:
    if text.strip().lower() == "auto":
        return "auto"
    return positive_float("--exposure")(text)


def _max_depth(text: str) -> int:
    t = text.strip().lower()
    if t in ("unlimited", "inf", "-1"):
        return -1
    try:
        v = int(t)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"--max-depth {text!r}: expected an integer >= 1, or -1 / 'unlimited'")
    return v


def _rr_depth(text: str) -> str | int:
    t = text.strip().lower()
    if t == "auto":
        return "auto"
    try:
        v = int(t)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"--rr-depth {text!r}: expected 'auto' or an integer >= 1")
    return v


def _albedo_levels(text: str) -> int | None:
    t = text.strip().lower()
    if t in ("exact", "none"):
        return None
    try:
        v = int(t)
    except ValueError:
        v = 0
    if v < 2:
        raise argparse.ArgumentTypeError(f"--albedo-levels {text!r}: expected 'exact' or an integer "
                                         ">= 2 (sRGB levels per channel)")
    return v


def _camera_names() -> list[str]:
    """The camera presets (:data:`fogsim.camera.camera_model.CAMERA_PRESETS`): ``--camera-model``'s
    choices, offered by ``fogsim completion``."""
    try:
        from fogsim.camera.camera_model import CAMERA_PRESETS

        return sorted(CAMERA_PRESETS)
    except Exception:  # noqa: BLE001 - the presets must never break --help (as fogsim capture)
        return ["ideal"]


def _camera_name(text: str) -> str:
    return text.strip().lower()  # as camera_preset: any case


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="path-trace a paired clear/foggy dataset with Mitsuba 3",
                       description="Path-trace procedural street scenes with Mitsuba 3 (volumetric "
                       "path tracer, fog from the MOR): for each scene and lighting a clear view and "
                       "one view per MOR, same scene and camera, with linear EXR, display PNG, ray "
                       "distance, Cityscapes labels/instances and camera JSON in a Cityscapes-like "
                       "layout. Without --mor/--beta/--preset: MOR 600, 300 and 150 m; without --lighting: "
                       "day. Resumable (OUT/manifest.jsonl). Needs pip install 'fogsim[mitsuba]'.",
                       epilog="example:\n  fogsim render --scenes 10 --mor 600 300 150 --lighting day "
                       "night --spp 64 --size 1024x512 --seed 0 --workers 1 -o out/",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=nonnegative_int("--scenes", 1), required=True, help="number of streets")
    add_fog_arguments(p, required=False)  # fog levels; default MOR 600 300 150 m
    p.add_argument("--lighting", nargs="+", choices=("day", "night"), default=["day"],
                   help="day (sun + sky) and/or night (street lamps, headlights); default: day")
    p.add_argument("--fog", choices=("homogeneous", "height", "banks"), default="homogeneous",
                   help="fog medium: homogeneous, height-exponential ground fog (scale height "
                   "--height-fog, default 40 m; top --fog-top, default none), 3-D noise banks")
    p.add_argument("--spp", type=nonnegative_int("--spp", 1), default=64, help="samples per pixel (default 64)")
    p.add_argument("--size", type=_size, default=(1024, 512), metavar="WxH", help="image size (default 1024x512)")
    p.add_argument("--max-depth", type=_max_depth, default=-1, metavar="N|unlimited",
                   help="path length limit (scattering events + bounces); default unlimited (-1): "
                   "unbiased in dense fog. A finite N truncates multiple scattering (darker dense fog)")
    p.add_argument("--rr-depth", type=_rr_depth, default="auto", metavar="auto|N",
                   help="path length from which Russian roulette may end paths: 'auto' (default; "
                   "as late as the fog needs, 2 in clear air, ~4100 at MOR 10 m) or N >= 1. "
                   "Mitsuba's roulette ends 5 %% of the paths at every event in white fog, so an "
                   "early start renders dense fog far too dark. Part of the resume key")
    p.add_argument("--albedo-levels", type=_albedo_levels, default=None, metavar="exact|N",
                   help="albedos exactly (default) or snapped to N sRGB levels per channel: fewer "
                   "materials, faster in the vectorised variants, less exact (16 levels: up to "
                   "-32/+40 %% per channel). Part of the resume key")
    p.add_argument("--exposure", type=_exposure, default="auto", metavar="auto|VALUE",
                   help="PNG exposure: 'auto' (default; the clear view's log-average luminance "
                   "maps to 0.18, one exposure for all fog levels of a frame) or a factor on the "
                   "radiance in cd/m^2 (e.g. 1e-4 by day)")
    p.add_argument("--variant", choices=VARIANTS,
                   help="Mitsuba variant (default: the fastest that passes a probe kernel: "
                   "cuda_ad_rgb with a GPU, llvm_ad_rgb with a working libLLVM, else scalar_rgb)")
    p.add_argument("--seed", type=nonnegative_int("--seed"), default=0, help="run seed (default 0)")
    p.add_argument("--denoise", action="store_true",
                   help="also write Intel Open Image Denoise outputs beside the raw ones "
                   "(leftImg8bit*_denoised/; biased, for viewing and training inputs; needs "
                   "pip install 'fogsim[denoise]')")
    p.add_argument("--camera-model", dest="camera", metavar="P", type=_camera_name, choices=_camera_names(),
                   help="also capture every view with a camera model (ideal, automotive, "
                   "cityscapes, phone; docs/camera.md): optics, sensor noise and ISP, one auto "
                   "exposure per frame; writes leftImg8bit[_foggy]_camera_<P>/ PNGs and raw "
                   "mosaics (raw_camera_<P>/, .npy)")
    # the 0.1.0 spelling, kept for one release: every other command reads --camera as a camera JSON
    p.add_argument("--camera", dest="camera", metavar="P", type=_camera_name, choices=_camera_names(),
                   action=deprecated_alias("--camera-model"), help=argparse.SUPPRESS)
    add_engine_arguments(p)
    p.add_argument("-o", "--output", "--out", dest="out", required=True, type=output_root,
                   help="output root")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_render_cmd, per_frame_outputs=True)


def run_render_cmd(args: argparse.Namespace) -> int:
    from fogsim.datasets.render import run_render_dataset

    from fogsim.physics.fog import Fog

    w, h = args.size
    media = media_from_args(args, default=[Fog.from_mor(m) for m in (600.0, 300.0, 150.0)])
    if args.height_fog is not None and args.fog == "banks":
        from fogsim.errors import FogsimInputError

        raise FogsimInputError("--height-fog with --fog banks: the banks have their own height "
                               "profile; use --fog height (or homogeneous) with --height-fog")
    if args.height_fog is None and args.fog == "height":  # the renderer's default ground fog
        from fogsim.physics.heterogeneous import ExponentialHeightFog
        from fogsim.render.media import DEFAULT_SCALE_HEIGHT_M

        top = args.fog_top if args.fog_top is not None else float("inf")
        media = [ExponentialHeightFog(f, DEFAULT_SCALE_HEIGHT_M, top_m=top)
                 if isinstance(f, Fog) else f for f in media]  # a --fog-field: refused below
    s = run_render_dataset(args.out, scenes=args.scenes, media=media, lightings=args.lighting,
                           spp=args.spp, width=w, height=h, seed=args.seed, fog=args.fog,
                           max_depth=args.max_depth, exposure=args.exposure, variant=args.variant,
                           workers=args.workers, engine=args.engine, ray_address=args.ray_address,
                           progress=not args.no_progress, denoise=args.denoise,
                           camera=args.camera, rr_depth=args.rr_depth,
                           albedo_levels=args.albedo_levels)
    for f in s["failures"]:
        print(f"failed: {f['frame']}: {f['error']}", file=sys.stderr)
    print(json.dumps({k: v for k, v in s.items() if k != "failures"}))
    return 1 if s["failed"] else 0
