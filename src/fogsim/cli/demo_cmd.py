"""``fogsim demo``: run the embedded demo (no downloads)."""

from __future__ import annotations

import argparse

from fogsim.cli.common import given, nonnegative_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the embedded demo (procedural street, Middlebury "
                       "motorcycle, synthetic LiDAR) and write an index.html",
                       description="Run fogsim on data that ships with it: a procedural street "
                       "scene, the Middlebury motorcycle stereo pair from scikit-image, and a "
                       "synthetic LiDAR scan, fogged homogeneously, as ground fog and as a seeded 3-D "
                       "fog field seen by the camera, the LiDAR and (with Mitsuba) the path tracer, "
                       "plus the field drifting in the wind (GIF), and the street at night in fog (plain 2-D "
                       "model, the 2.5-D night model with the street's lamps, path-traced truth). Writes foggy images, "
                       "transmittance maps, a contact sheet, index.html and manifest.json.")
    p.add_argument("-o", "--output", "--out", dest="out", default="demo_out",
                   help="output folder (default: demo_out)")
    p.add_argument("--seed", type=nonnegative_int("--seed"), default=0, help="scene seed (default 0)")
    p.add_argument("--size", default="1024x512", metavar="WxH", help="street render size (default 1024x512)")
    p.add_argument("--quick", action="store_true", help="small sizes (320x160), for a fast check")
    p.add_argument("--no-lidar", action="store_true", help="skip the LiDAR part")
    p.add_argument("--no-fog-field", action="store_true",
                   help="skip the 3-D fog field part (patchy fog, drift GIF)")
    p.add_argument("--no-night", action="store_true",
                   help="skip the night part (plain 2-D model vs night model vs path-traced truth)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fogsim.demo.run import run_demo
    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import check_output_folder

    # refused before any work: '' (the current folder), an existing file, an unwritable folder
    check_output_folder(args.out, "--out")
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise FogsimInputError(f"--size {args.size!r}: expected WxH, e.g. 1024x512") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise FogsimInputError(f"--size {args.size}: width and height must be in 16..8192")
    if args.quick:
        if given(args, "size"):  # --quick set the size silently over an explicit --size
            raise FogsimInputError(f"--quick sets the size to 320x160: give --quick or --size {args.size}, "
                                   "not both")
        w, h = 320, 160
    run_demo(args.out, seed=args.seed, width=w, height=h, lidar=not args.no_lidar,
             fog_field=not args.no_fog_field, night=not args.no_night)
    return 0
