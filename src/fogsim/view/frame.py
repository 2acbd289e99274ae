"""The frame view: a clear image with depth, fogged live with ``fogsim image``'s own call path.

A view is a ``fogsim image`` command line. The query parameters of a request are validated
(:mod:`fogsim.view.params`), turned into that command's arguments and parsed by the command's own
argparse parser (:func:`fogsim.cli.image_cmd.add_parser`), so every option means what it means on
the command line. The frame is read once per input set with the command's loaders
(:func:`fogsim.cli.image_cmd._geometry`: ``--depth``, ``--disparity``, ``--right``, ``--camera``,
``--intrinsics``) and cached; each update then runs what ``fogsim image`` runs -- the media of the
fog options (:func:`fogsim.cli.common.media_from_args`), the airlight
(:func:`fogsim.image.airlight.estimate_airlight`, cached per frame), the mode's recipe and
:func:`fogsim.image.pipeline.fog_image`. :meth:`FrameViewer.command` gives the command line that
writes the same picture.

Without files the view shows the embedded default frame: the street of ``fogsim demo`` (seed 0,
1024 x 512, :func:`fogsim.scene.render_camera`), written once into a private folder as
``street/clear.png`` and ``street/distance_m.npy`` -- the very files ``fogsim demo --out demo_out``
writes, so the command shown names ``demo_out/street/...``.
"""

from __future__ import annotations

import argparse
import os
import shlex
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fogsim.view.params import BadParameter, choice, flag, integer, number, number_text
from fogsim.view.paths import FileIndex, resolve_under

#: The embedded default frame: ``fogsim demo``'s street (its defaults).
EMBEDDED_SEED = 0
EMBEDDED_WIDTH, EMBEDDED_HEIGHT = 1024, 512
#: Where ``fogsim demo --out demo_out`` writes the embedded frame's files (shown in commands).
EMBEDDED_DISPLAY_DIR = "demo_out/street"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".npy", ".npz", ".exr", ".png", ".tif", ".tiff")
#: File options of ``fogsim image`` a request may name (paths relative to the served root).
FILE_OPTIONS = ("rgb", "depth", "disparity", "right", "camera", "lights")
FIELD_KINDS = ("banks", "patches", "ground", "valley", "gradient")
MAX_MOR_M = 1e6
#: The far end of the ``gradient`` fog field when a request gives no ``far_mor`` (m).
GRADIENT_FAR_MOR_M = 1000.0


class _RaisingParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # never exit the server: a one-line 400 instead
        raise BadParameter(message)


def image_parser() -> argparse.ArgumentParser:
    """``fogsim image``'s own parser (errors raise :class:`BadParameter`)."""
    from fogsim.cli import image_cmd

    p = _RaisingParser(prog="fogsim", add_help=False)
    sub = p.add_subparsers(dest="command", parser_class=_RaisingParser)
    image_cmd.add_parser(sub)
    return p


@dataclass
class LoadedFrame:
    """A frame read by ``fogsim image``'s loaders (cached by the viewer)."""

    key: tuple
    rgb: np.ndarray
    depth_m: np.ndarray | None
    distance_m: np.ndarray | None
    intrinsics: Any
    source: str
    airlight: dict = field(default_factory=dict)
    pictures: dict = field(default_factory=dict)

    @property
    def geometry_m(self) -> np.ndarray:
        return self.depth_m if self.depth_m is not None else self.distance_m


@dataclass
class Rendered:
    """One update: the foggy image, its transmittance and what was applied."""

    argv: list[str]
    foggy: np.ndarray
    transmittance_u8: np.ndarray
    parameters: dict
    seconds: float


def encode(image: np.ndarray, fmt: str = "jpeg", quality: int = 90) -> bytes:
    """RGB/grey uint8 -> JPEG or PNG bytes (OpenCV)."""
    import cv2

    a = np.asarray(image)
    if a.ndim == 3:
        a = a[..., ::-1]
    a = np.ascontiguousarray(a)
    if fmt == "png":
        ok, buf = cv2.imencode(".png", a, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always has both encoders
        raise RuntimeError(f"OpenCV could not encode a {fmt} image")
    return buf.tobytes()


class EmbeddedScene:
    """``fogsim demo``'s street (seed 0): the scene, its camera frame (written once as files) and
    its LiDAR scans, made on first use."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._scene = None
        self._scans: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.intrinsics = None

    def scene(self):
        with self._lock:
            if self._scene is None:
                from fogsim.scene import generate_street_scene

                self._scene = generate_street_scene(EMBEDDED_SEED)
            return self._scene

    def files(self) -> tuple[Path, Path, str]:
        """(clear.png, distance_m.npy, ``fx,fy,cx,cy``) of the embedded camera frame."""
        from fogsim.scene import default_intrinsics, render_camera

        scene = self.scene()
        with self._lock:
            if self._tmp is None:
                from fogsim.io.images import write_image, write_npy

                tmp = tempfile.TemporaryDirectory(prefix="fogsim-view-")
                k = default_intrinsics(EMBEDDED_WIDTH, EMBEDDED_HEIGHT)
                r = render_camera(scene, k, width=EMBEDDED_WIDTH, height=EMBEDDED_HEIGHT)
                street = Path(tmp.name) / "street"
                street.mkdir()
                write_image(street / "clear.png", r.rgb_srgb)  # as fogsim.demo.run.street_part
                write_npy(street / "distance_m.npy", r.distance_m.astype(np.float32))
                self._tmp, self.intrinsics = tmp, k
            street = Path(self._tmp.name) / "street"
            k = self.intrinsics
        return (street / "clear.png", street / "distance_m.npy",
                ",".join(repr(float(v)) for v in (k.fx, k.fy, k.cx, k.cy)))

    def scan(self, sensor: str) -> tuple[np.ndarray, np.ndarray]:
        """The street's synthetic scan for a sensor preset (:func:`fogsim.demo.lidar_demo.synthetic_scan`)."""
        from fogsim.demo.lidar_demo import synthetic_scan

        scene = self.scene()
        with self._lock:
            if sensor not in self._scans:
                self._scans[sensor] = synthetic_scan(scene, sensor=sensor)
            return self._scans[sensor]

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _airlight_text(raw: str | None) -> str:
    if raw in (None, "", "auto", "dcp"):
        return raw or "auto"
    parts = raw.split(",")
    if len(parts) != 3:
        raise BadParameter(f"airlight: expected auto, dcp or R,G,B in [0, 1], got {raw[:40]!r}")
    vals = [number({"airlight": p}, "airlight", lo=0.0, hi=1.0) for p in parts]
    return ",".join(number_text(v) for v in vals)


def _intrinsics_text(raw: str) -> str:
    parts = raw.split(",")
    if len(parts) != 4:
        raise BadParameter(f"intrinsics: expected fx,fy,cx,cy in pixels, got {raw[:60]!r}")
    vals = [number({"intrinsics": p}, "intrinsics", lo=-1e6, hi=1e6) for p in parts]
    if not (vals[0] > 0 and vals[1] > 0):
        raise BadParameter("intrinsics: fx and fy must be > 0")
    return ",".join(number_text(v) for v in vals)


class FrameViewer:
    """Frames under a root (or the embedded one) fogged with ``fogsim image``'s call path."""

    def __init__(self, root: Path | None, embedded: EmbeddedScene | None = None,
                 index: FileIndex | None = None, cache_frames: int = 4, cache_renders: int = 16) -> None:
        self.root = root
        self.embedded = embedded or EmbeddedScene()
        self.index = index if index is not None else (FileIndex(root) if root else None)
        self._parser = image_parser()
        self._frames: OrderedDict[tuple, LoadedFrame] = OrderedDict()
        self._renders: OrderedDict[tuple, Rendered] = OrderedDict()
        self._n_frames, self._n_renders = cache_frames, cache_renders
        self._lock = threading.RLock()

    # -- the command line ------------------------------------------------------------------
    def _file(self, q, name: str, opt: str) -> list[str]:
        rel = q.get(name)
        if not rel:
            return []
        if self.root is None:
            raise BadParameter(f"{name}: no folder is served (start fogsim view with a PATH)")
        return [opt, str(resolve_under(self.root, rel, name))]

    def frame_argv(self, q) -> tuple[list[str], list[str]]:
        """(argv, argv as shown) of the frame's inputs: the positional image and the geometry."""
        if not q.get("rgb"):
            rgb, dist, k = self.embedded.files()
            argv = [str(rgb), "--depth", str(dist), "--depth-kind", "distance", "--intrinsics", k]
            shown = [f"{EMBEDDED_DISPLAY_DIR}/clear.png", "--depth",
                     f"{EMBEDDED_DISPLAY_DIR}/distance_m.npy", "--depth-kind", "distance",
                     "--intrinsics", k]
            for name in ("depth", "disparity", "right", "camera", "intrinsics"):
                if q.get(name):
                    raise BadParameter(f"{name}: only with rgb= (the embedded frame has its own geometry)")
            return argv, shown
        argv = self._file(q, "rgb", "")[1:]
        for name in ("depth", "disparity", "right", "camera"):
            argv += self._file(q, name, f"--{name}")
        if q.get("intrinsics"):
            argv += ["--intrinsics", _intrinsics_text(q["intrinsics"])]
        if q.get("depth"):
            scale = number(q, "depth_scale", lo=0.0, hi=1e6, lo_open=True)
            if scale is not None:
                argv += ["--depth-scale", number_text(scale)]
            argv += ["--depth-kind", choice(q, "depth_kind", ("z", "distance"), "z")]
            key = q.get("depth_key")
            if key:
                if not key.replace("_", "").isalnum() or len(key) > 64:
                    raise BadParameter(f"depth_key: expected an array name (letters, digits, _), got {key[:40]!r}")
                argv += ["--depth-key", key]
        baseline = number(q, "baseline", lo=0.0, hi=1e3, lo_open=True)
        if baseline is not None:
            argv += ["--baseline", number_text(baseline)]
        return argv, list(argv)  # absolute paths: the command runs from any folder

    def fog_argv(self, q) -> list[str]:
        """The fog and model options of a request, as ``fogsim image`` options."""
        mor = number(q, "mor", lo=0.0, hi=MAX_MOR_M, lo_open=True)
        if mor is None:
            raise BadParameter("mor: expected the MOR in metres, e.g. mor=150")
        argv = ["--mor", number_text(mor)]
        mode = choice(q, "mode", ("physical", "reference"), "physical")
        argv += ["--mode", mode]
        refine = choice(q, "refine", ("default", "guided", "none"), "default")
        if refine != "default":
            argv += ["--refine", refine]
        air = _airlight_text(q.get("airlight"))
        if air != "auto":
            argv += ["--airlight", air]
        h = number(q, "height_fog", lo=0.0, hi=1e4, lo_open=True)
        top = number(q, "fog_top", lo=0.0, hi=1e5, lo_open=True)
        kind = choice(q, "fog_field", ("none",) + FIELD_KINDS, "none")
        if h is not None:
            argv += ["--height-fog", number_text(h)]
        if top is not None:
            argv += ["--fog-top", number_text(top)]
        far = number(q, "far_mor", lo=0.0, hi=MAX_MOR_M, lo_open=True)
        if kind == "gradient":  # its far end: far_mor (default GRADIENT_FAR_MOR_M)
            argv += ["--fog-field", f"gradient:far_mor_m={number_text(GRADIENT_FAR_MOR_M if far is None else far)}"]
        elif kind != "none":
            argv += ["--fog-field", kind]
        if kind != "none":
            seed = integer(q, "fog_seed", lo=0, hi=2**31 - 1, default=0)
            if seed:
                argv += ["--fog-seed", str(seed)]
        ch = number(q, "camera_height", lo=-1e3, hi=1e4)
        if ch is not None and ch != 1.5:
            argv += ["--camera-height", number_text(ch)]
        pitch = number(q, "pitch", lo=-1.5707963267948966, hi=1.5707963267948966)
        if pitch:
            argv += ["--pitch", number_text(pitch)]
        if flag(q, "night"):
            argv += ["--night"]
            wn = number(q, "white_nits", lo=0.0, hi=1e6, lo_open=True)
            if wn is not None and wn != 10.0:
                argv += ["--white-nits", number_text(wn)]
        argv += self._file(q, "lights", "--lights")
        return argv

    def argv(self, q) -> tuple[list[str], list[str]]:
        """(argv, shown argv) of ``fogsim image`` for a request, without the outputs."""
        frame, shown = self.frame_argv(q)
        fog = self.fog_argv(q)
        return ["image", *frame, *fog], ["image", *shown, *fog]

    def command(self, q, output: str = "foggy.png", transmittance: str | None = "transmittance.png") -> dict:
        """The ``fogsim image`` command that writes this view (``argv``: runnable here, with the
        real paths; ``command``: as shown, one shell line)."""
        argv, shown = self.argv(q)
        outs = ["-o", output] + (["--transmittance", transmittance] if transmittance else [])
        text = "fogsim " + shlex.join(shown + outs)
        if not q.get("rgb"):
            text = (f"fogsim demo --out {EMBEDDED_DISPLAY_DIR.split('/')[0]}   # writes "
                    f"{EMBEDDED_DISPLAY_DIR}/clear.png and distance_m.npy\n" + text)
        return {"argv": argv + outs, "command": text}

    def parse(self, argv: list[str]) -> argparse.Namespace:
        from fogsim.cli.main import _given_options

        with self._lock:  # _given_options swaps the shared parser's defaults for a moment
            args = self._parser.parse_args([*argv, "-o", "view.png"])
            args.given = _given_options(self._parser, [*argv, "-o", "view.png"])  # as fogsim image
        args.deprecations = []
        return args

    # -- loading and fogging -------------------------------------------------------------
    def load(self, args: argparse.Namespace) -> LoadedFrame:
        """The frame of a parsed command (cached by its input options)."""
        from fogsim.cli.image_cmd import _geometry
        from fogsim.io.images import read_rgb

        key = tuple((n, getattr(args, n)) for n in (
            "rgb", "depth", "depth_scale", "depth_key", "depth_kind", "disparity", "right",
            "completion", "completion_preset", "seed", "camera", "intrinsics", "baseline"))
        stamp = tuple(_stamp(v) for n, v in key if n in ("rgb", "depth", "disparity", "right", "camera"))
        key = key + (stamp,)
        with self._lock:
            hit = self._frames.get(key)
            if hit is not None:
                self._frames.move_to_end(key)
                return hit
            rgb = read_rgb(args.rgb)
            depth, distance, k, source = _geometry(args, rgb)
            fr = LoadedFrame(key, rgb, depth, distance, k, source)
            self._frames[key] = fr
            while len(self._frames) > self._n_frames:
                self._frames.popitem(last=False)
            return fr

    def render(self, q) -> Rendered:
        """Fog the frame of a request as ``fogsim image`` does (cached by the command line)."""
        argv, _ = self.argv(q)
        # the inputs' stamps too: a file changed since the last render is fogged again
        key = tuple(argv) + tuple(_stamp(a) for a in argv if not a.startswith("-") and os.path.isfile(a))
        with self._lock:
            hit = self._renders.get(key)
            if hit is not None:
                self._renders.move_to_end(key)
                return hit
            args = self.parse(argv)
            t0 = time.perf_counter()
            res = self._fog(args)
            secs = time.perf_counter() - t0
            out = Rendered(argv, res.foggy, res.transmittance_uint8(), _jsonable(res.parameters()), secs)
            self._renders[key] = out
            while len(self._renders) > self._n_renders:
                self._renders.popitem(last=False)
            return out

    def _fog(self, args: argparse.Namespace):
        """``fogsim image``'s run (fogsim.cli.image_cmd.run) for one medium, with the frame and
        its airlight from the cache."""
        from fogsim.cli.common import media_from_args
        from fogsim.cli.image_cmd import _check_options, camera_mount_from_args, fog_config_from_args
        from fogsim.image.airlight import estimate_airlight
        from fogsim.image.pipeline import ImageGeometry, fog_image

        media = media_from_args(args)
        _check_options(args)
        fr = self.load(args)
        mount = camera_mount_from_args(args)  # over the medium's ground, as in `fogsim image`
        geo = ImageGeometry(depth_m=fr.depth_m, distance_m=fr.distance_m, intrinsics=fr.intrinsics,
                            **mount)
        airlight = "reference" if args.airlight == "auto" else args.airlight
        if airlight not in fr.airlight:
            fr.airlight[airlight] = estimate_airlight(fr.rgb, airlight)
        config, lights = fog_config_from_args(args, fr.airlight[airlight])
        return fog_image(fr.rgb, geo, media[0], config, lights=lights)

    def picture(self, q, what: str) -> np.ndarray:
        """``clear`` or ``depth`` (inverse-depth colours) of a request's frame."""
        argv, _ = self.argv(q)
        args = self.parse(argv)
        fr = self.load(args)
        if what == "clear":
            return fr.rgb
        if "depth" not in fr.pictures:
            from fogsim.viz.pictures import colorize_depth

            g = fr.geometry_m
            finite = g[np.isfinite(g) & (g > 0)]
            near = float(max(0.1, np.percentile(finite, 2))) if finite.size else 1.0
            fr.pictures["depth"] = colorize_depth(g, near)
        return fr.pictures["depth"]

    def frames(self) -> list[dict]:
        """The embedded frame and the image + geometry pairs found under the root."""
        out: list[dict] = [{"id": "embedded", "label": "embedded street (fogsim demo, seed 0)"}]
        if self.index is None:
            return out
        files = self.index.all()
        have = set(files)
        for rel in files:
            if not rel.lower().endswith(IMAGE_SUFFIXES) or "transmittance" in rel or "foggy" in rel:
                continue
            spec = _pair_for(rel, have)
            if spec is not None:
                out.append({"id": rel, "label": rel, **spec})
            if len(out) > 500:
                break
        return out


def _pair_for(rel: str, have: set[str]) -> dict | None:
    """A guess of the geometry files of an image (same stem, the demo's names, Cityscapes)."""
    p = Path(rel)
    d, stem = p.parent, p.stem
    cams = [c for c in ((d / "camera.json").as_posix(), (d / f"{stem}_camera.json").as_posix(),
                        (d / f"{stem}.json").as_posix()) if c in have]
    if stem.endswith("_leftImg8bit") and len(p.parts) >= 4:  # Cityscapes layout
        base = stem[: -len("_leftImg8bit")]
        tail = Path(*p.parts[-3:-1])
        top = Path(*p.parts[:-4])
        disp = (top / "disparity" / tail / f"{base}_disparity.png").as_posix()
        cam = (top / "camera" / tail / f"{base}_camera.json").as_posix()
        if disp in have and cam in have:
            return {"rgb": rel, "disparity": disp, "camera": cam}
        return None
    cands = [f"{stem}{s}" for s in DEPTH_SUFFIXES if s != p.suffix.lower()]
    cands += [f"{stem}_{n}{s}" for n in ("depth", "distance", "distance_m", "depth_m") for s in DEPTH_SUFFIXES]
    if stem in ("clear", "rgb", "image", "left"):
        cands += [f"{n}{s}" for n in ("distance_m", "depth_m", "depth", "distance") for s in (".npy", ".npz", ".exr")]
    for c in cands:
        full = (d / c).as_posix()
        if full in have:
            kind = "distance" if "distance" in c else "z"
            if kind == "z" and not cams:
                continue
            spec = {"rgb": rel, "depth": full, "depth_kind": kind}
            if cams:
                spec["camera"] = cams[0]
            return spec
    return _folders_pair(p, have)


#: Folder names of the ``fogsim folders`` layout: IMAGES/<sub>/x.png beside DEPTH/<sub>/x.npy
_IMAGE_DIRS = ("images", "image", "rgb", "img", "clear")
_DEPTH_DIRS = ("depth", "depths", "depth_m", "distance", "distances", "distance_m")


def _folders_pair(p: Path, have: set[str]) -> dict | None:
    """The ``fogsim folders`` layout: an image under a folder named like ``images`` whose sibling
    folder (``depth``, ``distance``, ...) holds the same relative stem as a metric array or EXR;
    distances need nothing more, z-depth a ``camera.json`` beside the image, in the sibling depth
    folder or in their common parent."""
    parts = p.parts[:-1]
    for i in range(len(parts) - 1, -1, -1):
        if parts[i].lower() not in _IMAGE_DIRS:
            continue
        top, sub = Path(*parts[:i]), Path(*parts[i + 1:], p.stem)
        for dname in _DEPTH_DIRS:
            for suffix in (".npy", ".npz", ".exr"):
                full = (top / dname / sub).as_posix() + suffix
                if full not in have:
                    continue
                spec = {"rgb": p.as_posix(), "depth": full,
                        "depth_kind": "distance" if dname.startswith("distance") else "z"}
                cams = [c for c in ((p.parent / "camera.json").as_posix(),
                                    (Path(full).parent / "camera.json").as_posix(),
                                    (top / "camera.json").as_posix()) if c in have]
                if cams:
                    spec["camera"] = cams[0]
                elif spec["depth_kind"] == "z":
                    continue
                return spec
    return None


def _stamp(path: str | None):
    if not path:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_size, st.st_mtime_ns)


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.generic,)):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return str(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)
