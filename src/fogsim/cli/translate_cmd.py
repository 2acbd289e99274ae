"""``fogsim translate``: learned fog for a clear image without depth (``fogsim.learn``, torch)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from fogsim.cli.common import mor_type, nonnegative_int, report_after_commit
from fogsim.learn.translator import MAX_WORK_SIDE, MIN_MOR_M, MOR_RANGE_M  # no torch

#: Largest ``--work-width`` (px). The U-Net's activations grow with the working area (the
#: height follows the aspect ratio, bounded alike by the translator), and its low-resolution fog
#: is upsampled to the image anyway (docs/learned_fog.md), so a working width above the image's
#: own buys nothing.
MAX_WORK_WIDTH_PX = MAX_WORK_SIDE


_mor_type = mor_type("--mor")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("translate", help="learned fog for an image without depth (needs torch)",
                       description="Fog a clear image without depth with the learned translator "
                       "(fogsim.learn, docs/learned_fog.md): a small U-Net predicts a per-pixel ray "
                       "distance, a global airlight and a bounded residual, composed as "
                       "I = t R + (1 - t) L + r, t = exp(-beta d), in linear light. Needs PyTorch "
                       "(pip install 'fogsim[learn]').",
                       epilog="example:\n  fogsim translate street.png --mor 100 -o foggy.png "
                       "--distance distance.npy --transmittance t.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("image", metavar="IMAGE", help="clear 8-bit RGB image")
    p.add_argument("--mor", type=_mor_type, required=True, metavar="M",
                   help="meteorological optical range in metres, at least "
                   f"{MIN_MOR_M:g} (trained on {MOR_RANGE_M[0]:g}-{MOR_RANGE_M[1]:g} m, a "
                   "warning outside)")
    p.add_argument("-o", "--output", metavar="OUT", help="foggy image (default: "
                   "IMAGE's folder, <stem>_translated_mor<M>.png)")
    p.add_argument("--weights", metavar="W", help="translator weights .npz from "
                   "scripts/train_fog_translator.py (default: the shipped structured translator)")
    p.add_argument("--distance", metavar="FILE", help="also write the predicted ray distance "
                   "(metres, float32 .npy)")
    p.add_argument("--transmittance", metavar="FILE", help="also write the transmittance "
                   "t = exp(-beta d): .png (8-bit, t*255) or .npy (float32)")
    p.add_argument("--work-width", type=nonnegative_int("--work-width", 8, MAX_WORK_WIDTH_PX),
                   metavar="PX", help="width the network runs at (default: the weights' training "
                   "width; at most the image width, or the training width if larger, and at most "
                   f"{MAX_WORK_WIDTH_PX}); the predicted fog is upsampled to the image's size")
    p.set_defaults(func=run)


def _check_suffix(path: str, option: str, suffixes: tuple[str, ...]) -> None:
    from fogsim.errors import FogsimInputError

    if os.path.splitext(path)[1].lower() not in suffixes:
        raise FogsimInputError(f"{option} {path}: expected a {' or '.join(suffixes)} file")


def _check_work_width(work_width: int, image_width: int, weights: str | None) -> None:
    """Refuse a ``--work-width`` above both the image width and the weights' training width
    (which is the default, so stating it explicitly stays valid)."""
    from fogsim.errors import FogsimInputError
    from fogsim.learn.translator import (DEFAULT_WEIGHTS, WORK_WIDTH, trained_work_width,
                                         weights_metadata)

    trained = WORK_WIDTH
    if weights is not None or DEFAULT_WEIGHTS.is_file():
        path = weights if weights is not None else DEFAULT_WEIGHTS
        trained = trained_work_width(weights_metadata(weights), path)
    if work_width > max(image_width, trained):
        raise FogsimInputError(f"--work-width {work_width}: expected at most "
                               f"{max(image_width, trained)} px, the larger of the image width "
                               f"({image_width} px) and the weights' training width ({trained} "
                               "px); the fog is upsampled to the image's resolution anyway")


def run(args: argparse.Namespace) -> int:
    import math
    import warnings

    import numpy as np

    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_path, protect_inputs
    from fogsim.io.images import has_image_writer, read_rgb, write_image, write_npy

    protect_inputs((args.image, "input image"), (args.weights, "weights"))
    out = args.output
    if out is None:
        src = Path(args.image)
        out = str(src.with_name(f"{src.stem}_translated_mor{args.mor:g}.png"))
    if out == "":
        raise FogsimInputError("-o '': expected a file name")
    check_output_path(out, "-o")  # first: a folder ("dir/") is named as such, not as a suffix
    if not has_image_writer(out):
        raise FogsimInputError(f"-o {out}: no image encoder for the suffix "
                               f"{os.path.splitext(out)[1]!r}; use .png (or .jpg, .tif, ...)")
    if args.distance:
        check_output_path(args.distance, "--distance")
        _check_suffix(args.distance, "--distance", (".npy",))
    if args.transmittance:
        check_output_path(args.transmittance, "--transmittance")
        _check_suffix(args.transmittance, "--transmittance", (".png", ".npy"))
    from fogsim.learn.translator import ExtrapolationWarning, translate  # torch: on use only

    rgb = read_rgb(args.image)
    if args.work_width is not None and args.work_width > rgb.shape[1]:
        _check_work_width(args.work_width, rgb.shape[1], args.weights)
    if not MOR_RANGE_M[0] <= args.mor <= MOR_RANGE_M[1]:
        warnings.warn(f"--mor {args.mor:g} lies outside the training range "
                      f"{MOR_RANGE_M[0]:g}-{MOR_RANGE_M[1]:g} m (extrapolation)", stacklevel=1)
    try:
        with warnings.catch_warnings():  # said above, in the words of the command line
            warnings.simplefilter("ignore", ExtrapolationWarning)
            res = translate(rgb, args.mor, weights=args.weights, work_width=args.work_width)
    except FogsimInputError as exc:  # the translator names the array "image": name the file
        msg = str(exc)
        if msg.startswith("image: "):
            raise FogsimInputError(f"{args.image}: {msg[len('image: '):]}") from None
        raise
    if res.kind != "structured" and (args.distance or args.transmittance):
        raise FogsimInputError(f"--weights {args.weights}: a {res.kind} translator predicts no "
                               "distance or transmittance")
    write_image(out, res.foggy)
    written = [out]
    if args.distance:
        write_npy(args.distance, res.distance_m.astype(np.float32))
        written.append(args.distance)
    if args.transmittance:
        if args.transmittance.lower().endswith(".npy"):
            write_npy(args.transmittance, res.transmittance.astype(np.float32))
        else:
            t8 = np.floor(np.clip(res.transmittance, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            write_image(args.transmittance, t8)
        written.append(args.transmittance)
    extra = ""
    if res.airlight_linear is not None and all(math.isfinite(v) for v in res.airlight_linear):
        extra = " (airlight linear " + ",".join(f"{v:.3f}" for v in res.airlight_linear) + ")"
    report_after_commit(args, f"wrote {', '.join(written)}{extra}")
    return 0
