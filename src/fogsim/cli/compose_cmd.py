"""``fogsim compose``: foggy image from a clear image and a given transmittance map."""

from __future__ import annotations

import argparse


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
                   "16-bit PNG (t = v/65535) or .npy float in [0, 1]")
    p.add_argument("--airlight", default="auto", metavar="auto|dcp|R,G,B",
                   help="atmospheric light: auto (Foggy Cityscapes estimator), dcp, or sRGB in [0,1]")
    p.add_argument("--mode", choices=("reference", "linear"), default="reference",
                   help="reference: on sRGB values like Foggy Cityscapes (default); linear: in linear light")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="foggy image (.png)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from fogsim.errors import FogsimInputError
    from fogsim.image.pipeline import compose
    from fogsim.io.images import read_image_raw, read_rgb, write_image

    rgb = read_rgb(args.rgb)
    if args.transmittance.lower().endswith(".npy"):
        try:
            t = np.load(args.transmittance, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise FogsimInputError(f"{args.transmittance}: cannot read ({exc})") from None
    else:
        t = read_image_raw(args.transmittance, "transmittance")
        if t.ndim == 3:
            t = t[..., 0]
    airlight = "reference" if args.airlight == "auto" else args.airlight
    foggy = compose(rgb, t, airlight, mode=args.mode)
    write_image(args.output, foggy)
    print(f"wrote {args.output}")
    return 0
