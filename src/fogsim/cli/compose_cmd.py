"""``fogsim compose``: foggy image from a clear image and a given transmittance map."""

from __future__ import annotations

import argparse
import os

from fogsim.cli.common import MODE_HELP_COMPOSE, add_mode_argument, report_after_commit


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compose", help="foggy image from a clear image and a transmittance PNG",
                       description="Compose I = t R + (1 - t) L from a clear image and a "
                       "transmittance map, e.g. the official Foggy Cityscapes "
                       "leftImg8bit_transmittance PNGs (t = value/255).",
                       epilog="example:\n  fogsim compose aachen_000000_000019_leftImg8bit.png "
                       "aachen_000000_000019_leftImg8bit_transmittance_beta_0.02.png -o foggy.png",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rgb", metavar="RGB", help="clear 8-bit RGB image")
    p.add_argument("transmittance", metavar="T", help="transmittance: 8-bit PNG (t = v/255), "
                   "16-bit PNG (t = v/65535), or .npy/.npz: float in [0, 1], uint8 or uint16")
    p.add_argument("--airlight", default="auto", metavar="auto|dcp|R,G,B",
                   help="atmospheric light: auto (Foggy Cityscapes estimator), dcp, or sRGB in [0,1]")
    add_mode_argument(p, default="reference", modes=MODE_HELP_COMPOSE)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="foggy image (.png)")
    p.set_defaults(func=run)


def _read_transmittance(path: str, shape: tuple[int, int], image: str):
    """The transmittance map of ``path`` for an image of ``shape``, validated (one-line errors
    naming the file): (H, W) or (H, W, 3); uint8 (v/255), uint16 (v/65535) or float in [0, 1]."""
    from fogsim.errors import FogsimInputError
    from fogsim.io.images import read_image_raw

    if path.lower().endswith((".npy", ".npz")):
        from fogsim.io.depth import read_array

        t, _ = read_array(path, "transmittance", keys=("transmittance", "t"),
                          key_option="the name 'transmittance' (or use a .npy)", channels=(1, 3))
        if t.ndim == 3 and t.shape[2] == 1:
            t = t[..., 0]
    else:
        t = read_image_raw(path, "transmittance", scale_maxval=True)
        if t.ndim == 3 and (t == t[..., :1]).all():  # grey stored as RGB
            t = t[..., 0]
    if t.shape[:2] != shape:
        raise FogsimInputError(f"{path}: transmittance of {t.shape[1]}x{t.shape[0]} px does not "
                               f"match the image {image} of {shape[1]}x{shape[0]} px")
    from fogsim.image.compose import check_transmittance

    return check_transmittance(t, shape, name=path)  # dtype, finite, in [0, 1]: one check


def run(args: argparse.Namespace) -> int:
    from fogsim.errors import FogsimInputError
    from fogsim.image.pipeline import compose
    from fogsim.io.atomic import check_output_path, protect_inputs
    from fogsim.io.images import has_image_writer, read_rgb, write_image

    protect_inputs((args.rgb, "RGB image"), (args.transmittance, "transmittance input"))
    if args.output == "":
        raise FogsimInputError("-o '': expected a file name")
    if not has_image_writer(args.output):
        raise FogsimInputError(f"-o {args.output}: no image encoder for the suffix "
                               f"{os.path.splitext(args.output)[1]!r}; use .png (or .jpg, .tif, ...)")
    check_output_path(args.output, "-o")  # before any work
    rgb = read_rgb(args.rgb)
    t = _read_transmittance(args.transmittance, rgb.shape[:2], args.rgb)
    airlight = "reference" if args.airlight == "auto" else args.airlight
    foggy = compose(rgb, t, airlight, mode=args.mode)
    write_image(args.output, foggy)
    report_after_commit(args, f"wrote {args.output}")
    return 0
