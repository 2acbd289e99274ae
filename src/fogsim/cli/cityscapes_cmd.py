"""``fogsim cityscapes`` and ``fogsim folders``: resumable, parallel dataset generation."""

from __future__ import annotations

import argparse
import json
import sys

from fogsim.cli.common import (add_engine_arguments, add_fog_arguments, add_mode_argument,
                               deprecated_alias, fogs_from_args, media_from_args, nonnegative_int,
                               output_root, positive_float, warn_deprecations, warn_no_effect)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cityscapes", help="generate Foggy Cityscapes(-DBF) from the official layout",
                       description="Regenerate Foggy Cityscapes / Foggy Cityscapes-DBF (or new betas) "
                       "from a Cityscapes root (leftImg8bit, rightImg8bit, disparity, camera, gtFine), "
                       "writing the released layout and names. Without --beta/--mor: the released betas "
                       "0.005, 0.01 and 0.02 /m. Grey fog only (--angstrom 0: the released layout). "
                       "Resumable: a re-run skips frames "
                       "whose outputs are complete and whose parameters match (OUT/manifest.jsonl).",
                       epilog="example:\n  fogsim cityscapes /data/cityscapes --out /data/foggy "
                       "--beta 0.005 0.01 0.02 --refine guided dbf --list refined.txt --workers 8\n"
                       "  fogsim cityscapes /data/cityscapes --out /data/banks --mor 150 "
                       "--fog-field banks:coverage=0.5 --fog-seed 3",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", metavar="ROOT", help="Cityscapes root folder")
    p.add_argument("-o", "--output", "--out", dest="out", required=True, type=output_root,
                   help="output root")
    # default: the released 0.005 0.01 0.02; --preset reference|physical: the 0.1 completion preset
    add_fog_arguments(p, required=False,
                      legacy_preset={"dest": "completion_preset", "choices": ("reference", "physical"),
                                     "new": "--completion-preset"})
    p.add_argument("--refine", nargs="+", choices=("guided", "dbf", "none"), default=None,
                   help="guided: Foggy Cityscapes (IJCV; the default with --completion "
                   "stereoscopic); dbf: Foggy Cityscapes-DBF (ECCV); none: t as computed, written "
                   "to leftImg8bit_foggyUnrefined/ (the default with --completion nearest: the "
                   "reference's nearest baseline has no filtering)")
    p.add_argument("--split", nargs="+", default=["train", "val", "test"],
                   help="splits to process (train val test train_extra)")
    p.add_argument("--list", metavar="FILE", help="only the frames in this list "
                   "(lines leftImg8bit/<split>/<city>/<id>_leftImg8bit.png, e.g. the refined 550)")
    p.add_argument("--completion", dest="depth", choices=("stereoscopic", "nearest"),
                   default="stereoscopic", help="depth completion: stereoscopic (reference, "
                   "default) or the nearest baseline (as `fogsim image --completion`)")
    p.add_argument("--completion-preset", dest="completion_preset", choices=("reference", "physical"),
                   default="reference", help="stereoscopic completion: reference (planes linear in "
                   "depth, clamped planes left fog-free, as published) or physical (planes linear "
                   "in inverse depth, clamped segments refilled)")
    # spellings of 0.1.0, kept for one release (CHANGELOG: deprecation policy)
    p.add_argument("--depth", dest="depth", choices=("stereoscopic", "nearest"),
                   action=deprecated_alias("--completion"), help=argparse.SUPPRESS)
    p.add_argument("--seed", type=nonnegative_int("--seed"), default=0, help="run seed; frame seeds derive from it and the frame id")
    add_engine_arguments(p)
    p.add_argument("--limit", type=nonnegative_int("--limit", 1), help="only the first N frames (for a try-out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_cityscapes_cmd, per_frame_outputs=True)

    q = sub.add_parser("folders", help="fog paired image/depth folders of any dataset",
                       description="Fog every image under IMAGES with the depth file of the same "
                       "relative name under DEPTH, at each MOR. Resumable (OUT/manifest.jsonl).")
    q.add_argument("images", metavar="IMAGES")
    q.add_argument("depth", metavar="DEPTH")
    q.add_argument("-o", "--output", "--out", dest="out", required=True, type=output_root,
                   help="output root")
    add_fog_arguments(q)
    q.add_argument("--camera", help="camera JSON shared by all frames (needed for z-depth and for "
                   "--height-fog / --fog-field: its extrinsic z and pitch, Cityscapes convention, "
                   "place the camera in the fog; 1.5 m and level where it has none)")
    q.add_argument("--depth-scale", type=positive_float("--depth-scale"), metavar="S",
                   help="metres per stored unit, a finite number > 0: required for 16-bit "
                   "PNG/TIFF and integer .npy/.exr depth, and it multiplies float depth too "
                   "(a DEPTH folder mixing the two is refused)")
    q.add_argument("--depth-kind", choices=("z", "distance"), default="z",
                   help="z: z-depth along the optical axis (needs --camera), distance: "
                   "camera-to-point ray distance, for every file; default: z, except an .npz "
                   "member or EXR channel named distance (or an .npz member z) says its kind, as "
                   "`fogsim image` reads it")
    q.add_argument("--depth-suffix", default="", help="suffix of depth names, e.g. _depth")
    add_mode_argument(q)
    q.add_argument("--refine", choices=("guided", "none"),
                   help="transmittance refinement; default none: with --mode reference that is "
                   "Foggy Synscapes (synthetic depth, no refinement), guided gives Foggy Cityscapes' "
                   "guided filter (fogsim image --mode reference refines by default)")
    q.add_argument("--transmittance", action="store_true", help="also write transmittance PNGs")
    add_engine_arguments(q)
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.set_defaults(func=run_folders_cmd, per_frame_outputs=True)


def _report(summary: dict) -> int:
    for f in summary["failures"]:
        print(f"failed: {f['frame']}: {f['error']}", file=sys.stderr)
    print(json.dumps({k: v for k, v in summary.items() if k != "failures"}))
    return 1 if summary["failed"] else 0


def run_cityscapes_cmd(args: argparse.Namespace) -> int:
    from fogsim.datasets.cityscapes import run_cityscapes

    from fogsim.physics.fog import Fog
    from fogsim.physics.visibility import FOGGY_CITYSCAPES_BETAS_PER_M

    warn_deprecations(args)
    if args.depth == "nearest":
        warn_no_effect(args, ["completion_preset"], "with --completion nearest (it is the "
                       "stereoscopic completion's preset)")
    released = [Fog.from_beta(b) for b in sorted(FOGGY_CITYSCAPES_BETAS_PER_M.values())]
    if any(getattr(args, n, None) is not None for n in ("fog_field", "height_fog", "fog_top")):
        fogs = media_from_args(args, default=released)  # heterogeneous: traced per pixel
    else:
        fogs = fogs_from_args(args, default=released)
    refine = args.refine or (["none"] if args.depth == "nearest" else ["guided"])
    return _report(run_cityscapes(args.root, args.out, media=fogs, refinements=refine,
                                  splits=tuple(args.split), list_file=args.list, depth_method=args.depth,
                                  seed=args.seed, workers=args.workers, engine=args.engine,
                                  completion_preset=args.completion_preset,
                                  ray_address=args.ray_address, progress=not args.no_progress,
                                  limit=args.limit))


def run_folders_cmd(args: argparse.Namespace) -> int:
    from fogsim.cli.common import given
    from fogsim.datasets.folders import run_folders

    # not given: each file's own kind where it states one (an .npz member named `distance`), as
    # `fogsim image` reads it, else z
    kind = args.depth_kind if given(args, "depth_kind") else None
    return _report(run_folders(args.images, args.depth, args.out, media=media_from_args(args), camera=args.camera,
                               depth_scale=args.depth_scale, depth_kind=kind,
                               depth_suffix=args.depth_suffix, mode=args.mode, refine=args.refine,
                               transmittance=args.transmittance, workers=args.workers,
                               engine=args.engine, ray_address=args.ray_address,
                               progress=not args.no_progress))
