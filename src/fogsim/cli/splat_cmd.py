"""``fogsim splat``: render 3D Gaussian splats (a 3DGS .ply or a procedural street) in fog."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
import time
from pathlib import Path

from fogsim.cli.common import (
    add_fog_arguments,
    finite_float,
    given,
    media_from_args,
    nonnegative_int,
    parse_intrinsics,
    positive_float,
    report_after_commit,
    warn_no_effect,
)

#: Largest ``--size`` side (px): bounds the frame buffers (a 16384x16384 float32 RGB frame: 3 GiB).
MAX_SIZE_PX = 16384


#: largest linear radiance accepted for --airlight / --background (float32 frames hold it)
_MAX_RADIANCE = 1e9
#: GIF/mp4 frame rates: a GIF stores a frame's duration in centiseconds (1 / 100 s .. 655 s)
_FPS_MIN, _FPS_MAX = 0.01, 100.0
#: farthest a straight trajectory may travel (metres): beyond it positions lose their meaning
_MAX_TRAVEL_M = 1e6
#: largest turn of a straight trajectory (radians, about 160 000 turns): beyond it a float's yaw
#: loses its precision
_MAX_TURN_RAD = 1e6


def _metres_per_unit(text: str) -> float:
    from fogsim.splat.frame import METRES_PER_UNIT_RANGE

    lo, hi = METRES_PER_UNIT_RANGE
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not lo <= v <= hi:  # NaN too
        raise argparse.ArgumentTypeError(f"--metres-per-unit must be metres per scene unit in "
                                         f"[{lo:g}, {hi:g}], got {text!r}")
    return v


def _fps(text: str) -> float:
    try:
        v = finite_float("--fps")(text)
    except argparse.ArgumentTypeError:
        v = math.nan
    if not _FPS_MIN <= v <= _FPS_MAX:  # NaN too
        raise argparse.ArgumentTypeError(f"--fps must be in [{_FPS_MIN:g}, {_FPS_MAX:g}] frames per "
                                         f"second (a GIF frame lasts 1/100 s .. 655 s), got {text!r}")
    return v


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise argparse.ArgumentTypeError(f"--size must be WIDTHxHEIGHT with sizes >= 2 px, e.g. "
                                         f"1024x512, got {text!r}")
    if int(m.group(1)) > MAX_SIZE_PX or int(m.group(2)) > MAX_SIZE_PX:
        raise argparse.ArgumentTypeError(f"--size must be at most {MAX_SIZE_PX}x{MAX_SIZE_PX} px, "
                                         f"got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _rgb(name: str, allow_auto: bool = True):
    def parse(text: str):
        if text == "auto" and allow_auto:
            return "auto"
        try:
            v = [float(x) for x in text.split(",")]
        except ValueError:
            v = []
        if len(v) not in (1, 3) or not all(math.isfinite(x) and 0 <= x <= _MAX_RADIANCE for x in v):
            what = "'auto', one value" if allow_auto else "one value"
            raise argparse.ArgumentTypeError(f"{name} must be {what} or R,G,B (linear, 0 .. "
                                             f"{_MAX_RADIANCE:g}), got {text!r}")
        return v * 3 if len(v) == 1 else v
    return parse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("splat", help="render Gaussian splats (3DGS .ply or a procedural street) in fog",
                       description="Render 3D Gaussian splats with fog along a camera trajectory "
                       "(CPU EWA tile rasteriser; fog composited through the splats for homogeneous, "
                       "height and 3-D field fog, one transmittance per splat or per pixel and "
                       "splat, or the screen-space blend; docs/splatting.md). "
                       "Writes frames (PNG), clear frames, depth, labels, manifest.jsonl and an "
                       "animated GIF.",
                       epilog="examples:\n  fogsim splat --procedural 0 --frames 8 --mor 150 -o out/\n"
                       "  fogsim splat scene.ply --poses cameras.json --up=-y --metres-per-unit 0.4 "
                       "--mor 80 --height-fog 20 -o out/\n"
                       "  fogsim splat --procedural 3 --write-ply street3.ply --frames 1 -o out/",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ply", nargs="?", metavar="PLY", help="3DGS .ply (INRIA layout, or SuperSplat's / "
                   "gsplat's compressed one)")
    src = p.add_argument_group("source and camera")
    src.add_argument("--procedural", type=nonnegative_int("--procedural"), metavar="SEED",
                     help="build splats from the procedural street of this seed instead of a .ply")
    src.add_argument("--stride", type=nonnegative_int("--stride", 1), default=2, metavar="K",
                     help="procedural: every K-th pixel of the build view becomes a splat (default 2)")
    src.add_argument("--size", type=_size, default=(1024, 512), metavar="WxH",
                     help="image size (default 1024x512, at most 16384 per side; Cityscapes-like "
                     "camera, 48.7 deg; with a cameras.json: the cameras' size, their focal lengths "
                     "scaled to a --size given)")
    src.add_argument("--intrinsics", metavar="fx,fy,cx,cy", help="pinhole camera in pixels (pixel "
                     "centres at integers) for every frame, instead of the default camera or a "
                     "cameras.json's")
    src.add_argument("--frames", type=nonnegative_int("--frames", 1), default=1, metavar="N",
                     help="frames along a straight line from the start pose (default 1)")
    src.add_argument("--step", type=finite_float("--step"), default=1.0, metavar="M",
                     help="metres between frames along the heading (default 1)")
    src.add_argument("--yaw-step", type=finite_float("--yaw-step"), default=0.0, metavar="RAD",
                     help="turn between frames (default 0; at most 1e6 rad over the trajectory)")
    src.add_argument("--start", metavar="x,y,z[,yaw]", help="start pose (default: the procedural "
                     "scene's camera, else 0,0,1.5 looking along +x)")
    src.add_argument("--poses", metavar="JSON", help="camera poses (a list of CameraPose records in "
                     "metres, fogsim's frame; or an INRIA 3DGS cameras.json: its cameras' poses, "
                     "focal lengths and size, moved with --up/--metres-per-unit; docs/splatting.md); "
                     "replaces --frames/--start")
    src.add_argument("--up", choices=("x", "y", "z", "-x", "-y", "-z"), metavar="AXIS",
                     help=".ply: the scene's up axis, x, y, z, -x, -y or -z (write --up=-y), rotated "
                     "to fogsim's z (height fog, --fog-top and --start are in fogsim's frame; "
                     "default z; COLMAP scenes: often -y)")
    src.add_argument("--metres-per-unit", type=_metres_per_unit, metavar="S",
                     help=".ply: metres per scene unit, 1e-6 .. 1e6 (default 1; a COLMAP "
                     "reconstruction has its own scale: fog distances are metres)")
    src.add_argument("--ground-height", type=finite_float("--ground-height"), metavar="Z",
                     help=".ply: fogsim z (metres, after --up/--metres-per-unit) of the ground that "
                     "--height-fog, --fog-top and a --fog-field stand on (default 0: the scene's "
                     "origin; a trained scene's ground is seldom there)")
    add_fog_arguments(p, multiple=False, required=False)
    g = p.add_argument_group("fog rendering")
    g.add_argument("--method", choices=("per_splat", "exact", "screen_space"), default="per_splat",
                   help="per_splat (default): one fog transmittance per splat, to its centre, folded "
                   "into its colour and composited through the splats; exact: the transmittance per "
                   "pixel and splat (the reference, slower; within 1-2 codes of per_splat); "
                   "screen_space: the blend on the expected depth (an approximation)")
    g.add_argument("--max-distance", type=positive_float("--max-distance"), default=1000.0,
                   metavar="M", help="screen_space: depth clamp (default 1000 m)")
    g.add_argument("--airlight", type=_rgb("--airlight"), default="auto", metavar="auto|R,G,B",
                   help="linear airlight; auto (default): a procedural street's horizon sky "
                   "radiance (Koschmieder's airlight; the scene's sky model); for a .ply scene "
                   "its --background (the sky it gives), else estimated from the splats of the "
                   "first clear view (dark channel, at 1024 px on the long side; refused when "
                   "no splats show or it is near black); kept for the sequence")
    g.add_argument("--background", type=_rgb("--background", allow_auto=False), default=None, metavar="R,G,B",
                   help=".ply: linear background behind the splats (default black; procedural: "
                   "the scene's sky)")
    o = p.add_argument_group("output")
    o.add_argument("-o", "--output", "--out", dest="out", required=True, metavar="OUT",
                   help="output folder")
    o.add_argument("--depth-format", choices=("npy", "png"), default="npy",
                   help="npy: float32 metres, inf for sky (default); png: 16-bit KITTI-style, "
                   "value = 256 x metres, 0 = none (sky, and distances beyond 255.996 m: warned)")
    o.add_argument("--write-ply", metavar="PATH", help="also write the splats (procedural: the "
                   "built ones) as a 3DGS .ply")
    o.add_argument("--no-gif", action="store_true", help="do not write animation.gif")
    o.add_argument("--mp4", action="store_true", help="also write animation.mp4 (OpenCV's writer)")
    o.add_argument("--fps", type=_fps, default=10.0,
                   help=f"GIF/mp4 frame rate, {_FPS_MIN:g} .. {_FPS_MAX:g} (default 10)")
    o.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _start_pose(args, scene):
    """The first pose of a straight trajectory: ``--start x,y,z[,yaw]`` (finite: metres,
    radians), else the procedural scene's camera, else (0, 0, 1.5) looking along +x."""
    from fogsim.errors import FogsimInputError
    from fogsim.scene.model import CameraPose

    if args.start is None:
        return scene.camera if scene is not None else CameraPose((0.0, 0.0, 1.5))
    try:
        v = [float(x) for x in args.start.split(",")]
    except ValueError:
        v = []
    if len(v) not in (3, 4) or not all(math.isfinite(x) for x in v):
        raise FogsimInputError(f"--start {args.start!r}: expected x,y,z or x,y,z,yaw (finite numbers: "
                               "metres, radians)")
    try:
        return CameraPose(tuple(v[:3]), v[3] if len(v) == 4 else 0.0)
    except FogsimInputError as exc:
        raise FogsimInputError(f"--start {args.start!r}: {exc}") from None


#: The largest ray distance a ``--depth-format png`` depth holds, m (65535 / 256).
PNG_DEPTH_MAX_M = 65535.0 / 256.0


def _write_depth(path: Path, d, fmt: str) -> tuple[Path, int]:
    """The frame's depth file, and how many finite distances it could not hold (PNG: beyond
    :data:`PNG_DEPTH_MAX_M`, written as 0 = none, as the sky; they were clipped to 255.996 m)."""
    import numpy as np

    from fogsim.io.images import write_image, write_npy

    if fmt == "npy":
        return write_npy(path.with_suffix(".npy"), d.astype(np.float32)), 0
    v = np.where(np.isfinite(d), np.round(d * 256.0), 0.0)
    far = v > 65535.0
    v[far] = 0.0
    return write_image(path.with_suffix(".png"), v.astype(np.uint16)), int(far.sum())


def _forget_previous_run(out: Path) -> None:
    """A run into a folder that holds an earlier run: that run's files which this one does not
    write again (more frames, the clear/ folder of a foggy run, an animation) are removed when
    this run succeeds, so the folder holds one run (its manifest.jsonl lists every file); the
    temporary files of killed runs are swept now."""
    from fogsim.io.atomic import remove_on_commit, remove_stale_temporaries

    if not out.is_dir():
        return
    remove_stale_temporaries(out)
    old = out / "manifest.jsonl"
    if not old.is_file():
        return
    root = os.path.realpath(out)
    for line in old.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            files = json.loads(line).get("files") or {}
        except (ValueError, AttributeError):
            continue
        for rel in files.values() if isinstance(files, dict) else ():
            p = os.path.realpath(out / str(rel))
            if p.startswith(root + os.sep):  # only files inside the output folder
                remove_on_commit(p)
    for name in ("animation.gif", "animation.mp4"):
        remove_on_commit(out / name)


class _GifStream:
    """An animated GIF written frame by frame (GIF89a, loop forever): each frame is quantised by
    Pillow's GIF encoder on its own (its own colour table, as Pillow's multi-frame writer gives
    frames whose palettes differ) and appended, so no frame is kept once it is written (Pillow's
    ``save_all`` holds every frame until the end)."""

    def __init__(self, f, fps: float) -> None:
        self.f = f
        self.delay_cs = max(1, min(65535, round(100.0 / fps)))  # GIF: centiseconds
        self.frames = 0

    def add(self, frame) -> None:
        import io
        import struct

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(frame).save(buf, format="GIF")
        b = buf.getvalue()
        w, h, packed = struct.unpack_from("<HHB", b, 6)
        pos = 13
        table = b""
        if packed & 0x80:  # Pillow's single-frame GIF: the palette is the global colour table
            size = 3 << ((packed & 7) + 1)
            table, pos = b[pos:pos + size], pos + size
        while b[pos] == 0x21:  # extensions (none expected): dropped, the delay is ours
            pos += 2
            while b[pos]:
                pos += b[pos] + 1
            pos += 1
        if b[pos] != 0x2C or b[-1] != 0x3B:
            raise RuntimeError("Pillow wrote an unexpected GIF layout")
        desc = bytearray(b[pos:pos + 10])
        if table:  # the frame's colour table becomes a local one
            desc[9] = (desc[9] & 0x40) | 0x80 | (packed & 7)
        pos += 10
        if self.frames == 0:  # header: no global colour table; NETSCAPE2.0: loop forever
            self.f.write(b"GIF89a" + struct.pack("<HHBBB", w, h, 0x70, 0, 0)
                         + b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00")
        # graphic control extension: disposal 1 (leave in place), the frame's delay
        self.f.write(b"\x21\xf9\x04\x04" + struct.pack("<H", self.delay_cs) + b"\x00\x00")
        self.f.write(bytes(desc) + table + b[pos:-1])
        self.frames += 1

    def close(self) -> None:
        self.f.write(b"\x3b")
        self.f.close()


@contextlib.contextmanager
def _animations(out: Path, width: int, height: int, fps: float, gif: bool, mp4: bool):
    """Yield ``add(frame)``, which appends an (H, W, 3) uint8 sRGB frame to ``animation.gif``
    and/or ``animation.mp4`` as it comes (nothing is kept: a run of any length holds one frame);
    both appear with the run's other files. OpenCV's mp4 writer failing to open is a warning and
    no ``animation.mp4``."""
    import numpy as np

    from fogsim.io.atomic import atomic_path

    with contextlib.ExitStack() as stack:
        sinks = []
        if gif:
            tmp = stack.enter_context(atomic_path(out / "animation.gif"))
            g = _GifStream(open(tmp, "wb"), fps)
            stack.callback(g.f.close)
            sinks.append(g.add)
        if mp4:
            import cv2

            sub = contextlib.ExitStack()
            stack.enter_context(sub)
            tmp = sub.enter_context(atomic_path(out / "animation.mp4"))
            wr = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            if wr.isOpened():
                sub.callback(wr.release)  # before the temporary file is renamed
                sinks.append(lambda f: wr.write(np.ascontiguousarray(f[..., ::-1])))
            else:  # remove the temporary file; no animation.mp4
                sub.__exit__(_NoMp4, _NoMp4(), None)
                print("fogsim splat: warning: OpenCV cannot write mp4 here; animation.mp4 skipped",
                      file=sys.stderr)

        def add(frame) -> None:
            for sink in sinks:
                sink(frame)

        yield add
        if gif:
            g.close()


class _NoMp4(Exception):
    """OpenCV's mp4 writer did not open (internal: discards the temporary file)."""


def _on_ground(medium, ground_m: float):
    """The medium moved up by ``ground_m`` (its ground at fogsim z = ``ground_m`` instead of 0):
    a height fog's ground and top, a field's box and ground; homogeneous fog as it is."""
    from dataclasses import replace

    from fogsim.physics.field import FogField
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(medium, ExponentialHeightFog):
        return replace(medium, ground_height_m=medium.ground_height_m + ground_m,
                       top_m=medium.top_m + ground_m)
    if isinstance(medium, FogField):
        lo, hi = medium.bounds_min_m, medium.bounds_max_m
        return replace(medium, bounds_min_m=(lo[0], lo[1], lo[2] + ground_m),
                       bounds_max_m=(hi[0], hi[1], hi[2] + ground_m),
                       ground_height_m=(medium.ground_height_m or 0.0) + ground_m)
    return medium


def _airlight(args, medium, built, splats, poses, k, w: int, h: int, near_m: float):
    """The sequence's one airlight (linear RGB), where it came from (``"given"``: --airlight;
    ``"horizon_sky"``: the procedural street's sky; ``"background"``: a .ply's --background;
    ``"estimated"``: from the splats of the first view) and the estimate's record; all ``None``
    without fog. A .ply scene's estimate comes from its splats alone
    (:func:`fogsim.splat.fog.estimate_splat_airlight`), never from the black background: no splats
    in view, or a near-black estimate, is refused (one line asking for --airlight or --background)."""
    import numpy as np

    from fogsim.errors import FogsimInputError
    from fogsim.splat.fog import estimate_splat_airlight

    if medium is None:
        return None, None, None
    if args.airlight != "auto":
        return np.asarray(args.airlight, np.float64), "given", None
    if built is not None:  # the known sky's horizon
        return np.asarray(built.horizon_radiance(), np.float64), "horizon_sky", None
    if args.background is not None:  # a .ply's given sky
        return np.asarray(args.background, np.float64), "background", None
    try:
        est = estimate_splat_airlight(splats, k, poses[0], width=w, height=h, near_m=near_m)
    except FogsimInputError as exc:
        raise FogsimInputError(f"{args.ply}: --airlight auto: frame 0: {exc}; give --airlight R,G,B "
                               "(linear) or --background R,G,B (the sky)") from None
    return est.airlight_linear, "estimated", {"frame": 0, **est.record()}


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from fogsim.errors import FogsimInputError
    from fogsim.io.atomic import atomic_write_text, check_output_folder, check_output_path, protect_inputs
    from fogsim.io.images import write_image
    from fogsim.scene.raycast import default_intrinsics
    from fogsim.splat.fog import render_fog
    from fogsim.splat.ply import read_ply, write_ply
    from fogsim.splat.render import NEAR_M, encode_srgb8, render_splats
    from fogsim.splat.frame import SceneFrame
    from fogsim.splat.trajectory import (
        cameras_from_json,
        pose_to_dict,
        straight_trajectory,
    )

    if (args.ply is None) == (args.procedural is None):
        raise FogsimInputError("give a .ply file or --procedural SEED (one of them)")
    media = media_from_args(args, default=[]) if any(
        getattr(args, n) is not None for n in ("mor", "beta", "preset")) else []
    if not media and (args.height_fog or args.fog_field or args.fog_top):
        raise FogsimInputError("--height-fog/--fog-field need a density: --mor, --beta or --preset")
    medium = media[0] if media else None
    given_medium = None  # the medium as given, when --ground-height moved it
    if args.procedural is not None:
        warn_no_effect(args, ["background"], "with --procedural (the scene's own sky is the background)")
        warn_no_effect(args, ["up", "metres_per_unit"], "with --procedural (the street is in metres, z up)")
        warn_no_effect(args, ["ground_height"], "with --procedural (the street's ground is z = 0)")
    elif args.ground_height is not None:
        if medium is None or not (args.height_fog or args.fog_field):
            warn_no_effect(args, ["ground_height"], "without --height-fog or --fog-field (homogeneous "
                           "fog has no ground)")
        else:  # the record keeps the medium as given (a spec rebuilds it) and the ground it stood on
            given_medium = medium.stated()
            medium = _on_ground(medium, args.ground_height)
    # fogsim's own street is in metres, z up: the frame options do not apply to it (nor to
    # the cameras.json poses given with it)
    frame = SceneFrame() if args.procedural is not None else \
        SceneFrame(up=args.up or "z", metres_per_unit=args.metres_per_unit or 1.0)
    near_m = NEAR_M * frame.metres_per_unit  # 3DGS's near plane: 0.2 of the scene's units
    if args.method != "screen_space":
        warn_no_effect(args, ["max_distance"], f"with --method {args.method} (it is screen_space's "
                       "depth clamp)")
    if args.no_gif and not args.mp4:
        warn_no_effect(args, ["fps"], "with --no-gif and without --mp4")
    if medium is None:
        warn_no_effect(args, ["method", "airlight", "max_distance"], "without a fog density (--mor, "
                       "--beta or --preset): the frames are clear")
    if args.poses is not None:
        warn_no_effect(args, ["start", "frames", "step", "yaw_step"], "with --poses (the poses give "
                       "the frames)")
    out = check_output_folder(args.out, "-o")
    _forget_previous_run(out)
    w, h = args.size
    protect_inputs((args.ply, "PLY input"), (args.poses, "--poses input"))
    given_k = None if args.intrinsics is None else parse_intrinsics(args.intrinsics)
    cams = None
    if args.poses is not None:
        poses, cams = cameras_from_json(args.poses, frame)
        if cams is not None and not given(args, "size"):  # the cameras' size
            sizes = sorted({(c.width, c.height) for c in cams})
            if len(sizes) > 1:
                raise FogsimInputError(f"--poses {args.poses}: cameras of {len(sizes)} sizes "
                                       f"({', '.join(f'{a}x{b}' for a, b in sizes[:3])}); give --size "
                                       "WxH (each camera's focal lengths are scaled to it)")
            try:
                w, h = _size(f"{sizes[0][0]}x{sizes[0][1]}")
            except argparse.ArgumentTypeError:
                raise FogsimInputError(f"--poses {args.poses}: cameras of {sizes[0][0]}x{sizes[0][1]} px; "
                                       f"give --size WxH (2 .. {MAX_SIZE_PX} px a side; the focal "
                                       "lengths are scaled to it)") from None
    # the build camera and that of every frame: --intrinsics, else the default one, or a
    # cameras.json's cameras (their focal lengths scaled to the image size)
    k = given_k if given_k is not None else default_intrinsics(w, h)
    frame_ks = None
    if cams is not None and given_k is None:
        frame_ks = []
        for i, c in enumerate(cams):
            try:
                frame_ks.append(c.intrinsics(w, h))
            except FogsimInputError as exc:  # a focal length out of range at this size
                raise FogsimInputError(f"--poses {args.poses}: camera {i} at {w}x{h} px: {exc}") from None
    if args.write_ply is not None:
        if not args.write_ply.strip():
            raise FogsimInputError("--write-ply: expected a file name, got an empty string")
        if os.path.realpath(args.write_ply) == os.path.realpath(out):
            raise FogsimInputError(f"--write-ply {args.write_ply}: is the -o folder; expected a .ply file name")
        check_output_path(args.write_ply, "--write-ply")
    if args.procedural is not None and args.stride > min(w, h) // 2:
        raise FogsimInputError(f"--stride {args.stride}: at most {min(w, h) // 2} for --size {w}x{h} "
                               "(the build view keeps every K-th pixel)")
    if args.poses is None and not abs(args.step) * max(args.frames - 1, 0) <= _MAX_TRAVEL_M:
        raise FogsimInputError(f"--step {args.step:g}: {args.frames} frames would travel more than "
                               f"{_MAX_TRAVEL_M:g} m")
    if args.poses is None and not abs(args.yaw_step) * max(args.frames - 1, 0) <= _MAX_TURN_RAD:
        raise FogsimInputError(f"--yaw-step {args.yaw_step:g}: {args.frames} frames would turn more "
                               f"than {_MAX_TURN_RAD:g} rad")
    if args.poses is None and args.start is not None:
        _start_pose(args, None)  # checked before the scene is read
    built = scene = None
    if args.procedural is not None:
        from fogsim.scene.street import generate_street_scene
        from fogsim.splat.build import splats_from_scene

        scene = generate_street_scene(args.procedural)
        built = splats_from_scene(scene, intrinsics=k, width=w, height=h, stride=args.stride)
        splats = built.splats
    else:
        splats = frame.splats(read_ply(args.ply))
        if len(splats) == 0:
            print(f"fogsim splat: warning: {args.ply} holds no splats; the frames show only the "
                  "background" + ("" if args.background is not None else " (black: no --background)"),
                  file=sys.stderr)
    if args.poses is None:
        poses = straight_trajectory(_start_pose(args, scene), args.frames, step_m=args.step,
                                    yaw_step_rad=args.yaw_step)
    airlight, airlight_source, airlight_estimate = _airlight(args, medium, built, splats, poses,
                                                             frame_ks[0] if frame_ks else k, w, h, near_m)
    if args.write_ply:
        write_ply(args.write_ply, splats)
    from tqdm import tqdm

    lines: list[str] = []
    far_px = 0  # --depth-format png: distances it cannot hold, written as 0
    disable = True if args.no_progress else None
    with _animations(out, w, h, args.fps, gif=not args.no_gif, mp4=args.mp4) as animate:
        for i, pose in enumerate(tqdm(poses, desc="splat", unit="frame", disable=disable)):
            t0 = time.perf_counter()
            if frame_ks is not None:
                k = frame_ks[i]
            if built is not None:
                bg = built.background(pose, k, w, h)
            else:
                bg = None if args.background is None else np.asarray(args.background, np.float32)
            if medium is None:
                r = render_splats(splats, k, pose, width=w, height=h, background=bg, near_m=near_m)
            else:
                r = render_fog(splats, medium, k, pose, airlight=airlight, width=w, height=h,
                               background=bg, method=args.method, max_distance_m=args.max_distance,
                               near_m=near_m)
            name = f"frame_{i:04d}"
            files = {}
            img = r.rgb_srgb if medium is None else encode_srgb8(r.foggy_rgb_linear)
            files["image"] = str(write_image(out / "frames" / f"{name}.png", img).relative_to(out))
            if medium is not None:
                files["clear"] = str(write_image(out / "clear" / f"{name}.png", r.rgb_srgb).relative_to(out))
            dpath, beyond = _write_depth(out / "depth" / name, r.distance_m, args.depth_format)
            files["depth"] = str(dpath.relative_to(out))
            far_px += beyond
            if r.label_ids is not None:
                files["labels"] = str(write_image(out / "labels" / f"{name}.png", r.label_ids).relative_to(out))
            animate(img)
            rec = {"frame": i, "pose": pose_to_dict(pose), "files": files, "width": w, "height": h,
                   "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "splats": len(splats),
                   "visible": r.n_visible,
                   "medium": None if medium is None else medium.stated(),
                   **({"medium_given": given_medium, "ground_height_m": args.ground_height}
                      if given_medium is not None else {}),
                   "method": None if medium is None else args.method,
                   "source": ({"procedural_seed": args.procedural, "stride": args.stride}
                              if args.procedural is not None else
                              {"ply": str(args.ply), "up": frame.up,
                               "metres_per_unit": frame.metres_per_unit}),
                   "background_linear": None if args.background is None or args.procedural is not None
                   else [float(v) for v in args.background],
                   "max_distance_m": args.max_distance if args.method == "screen_space" and medium is not None
                   else None,
                   "airlight_linear": None if airlight is None else [float(v) for v in np.broadcast_to(airlight, 3)],
                   "airlight_source": airlight_source,
                   **({"airlight_estimate": airlight_estimate} if airlight_estimate is not None else {}),
                   "depth": ("expected ray distance, metres" if args.depth_format == "npy" else
                             "expected ray distance: value / 256 m, 0 = none (sky, or beyond "
                             f"{PNG_DEPTH_MAX_M:.3f} m)"),
                   **({"depth_beyond_png_range_px": beyond} if args.depth_format == "png" else {}),
                   "time_s": round(time.perf_counter() - t0, 4)}
            lines.append(json.dumps(rec))
    atomic_write_text(out / "manifest.jsonl", "\n".join(lines) + "\n")
    if far_px:
        print(f"fogsim splat: warning: --depth-format png holds at most {PNG_DEPTH_MAX_M:.3f} m: "
              f"{far_px} pixels farther than that are written as 0 (none); --depth-format npy "
              "keeps them", file=sys.stderr)
    report_after_commit(args, json.dumps({"frames": len(poses), "splats": len(splats), "output": str(out)}))
    return 0
