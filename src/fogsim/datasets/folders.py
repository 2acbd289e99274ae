"""Generic paired folders: ``IMAGES/<rel>.png`` + ``DEPTH/<rel>.<npy|npz|png|exr>`` -> foggy images.

For datasets other than Cityscapes (KITTI, your own captures): each image is matched with the
depth file of the same relative path and stem (optionally with a suffix such as ``_depth``).
Outputs: ``OUT/mor_<M>/<rel>.png`` (and ``OUT/transmittance_mor_<M>/<rel>.png`` when asked),
plus ``OUT/manifest.jsonl``; resumable like the Cityscapes generator.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np

from fogsim import __version__
from fogsim.errors import FogsimInputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".npy", ".npz", ".png", ".exr", ".tif", ".tiff")
#: The note a frame's record carries when its image has an alpha channel (dropped).
ALPHA_NOTE = "its alpha channel is ignored (fog is applied to the colour; composite it yourself)"


def _files_below(root: Path) -> list[Path]:
    """Every regular file under ``root``, sorted by folder, following symlinked folders (a
    dataset assembled from links: ``Path.rglob`` skipped them without a word).

    A linked folder is walked under its own name, also when it aliases another folder of the tree
    (``images/b -> a`` gives frames ``b/...`` beside ``a/...``, as ``ls -R`` shows them); only a
    real loop is cut: a folder whose real path is the real path of one of its own ancestors
    (``images/a/up -> ..``), which would otherwise repeat forever."""
    files: list[Path] = []
    stack: list[tuple[Path, frozenset[str]]] = [(root, frozenset())]
    while stack:  # depth first, each folder's entries in name order
        top, ancestors = stack.pop()
        real = os.path.realpath(top)
        if real in ancestors:  # a link to a folder above it: a loop
            continue
        try:
            entries = sorted(os.scandir(top), key=lambda e: e.name)
        except OSError:  # an unreadable folder: os.walk skipped it the same way
            continue
        below = ancestors | {real}
        subdirs = []
        for e in entries:
            try:
                if e.is_dir():  # follows links
                    subdirs.append(Path(top) / e.name)
                elif e.is_file():
                    files.append(Path(top) / e.name)
            except OSError:
                continue
        stack.extend((d, below) for d in reversed(subdirs))
    return files


def files_named(folder: Path, name: str, suffixes: tuple[str, ...] = DEPTH_SUFFIXES,
                cache: dict | None = None) -> list[Path]:
    """The files ``<name><suffix>`` in ``folder`` for each of ``suffixes`` (lower case), the
    suffix's case ignored (``F.NPY`` as ``F.npy``, as image suffixes are), in the order of
    ``suffixes``; the name itself is matched exactly (``F`` and ``f`` are two frames). ``cache``
    (a dict) lists each folder once across calls."""
    cache = {} if cache is None else cache
    key = (folder, suffixes)
    if key not in cache:
        by_name: dict[str, list[Path]] = {}
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError:  # no such folder: no file there
            entries = []
        for e in entries:
            stem, dot, suf = e.name.rpartition(".")
            if dot and f".{suf.lower()}" in suffixes:
                try:
                    if e.is_file():
                        by_name.setdefault(stem, []).append(folder / e.name)
                except OSError:
                    continue
        cache[key] = by_name
    found = cache[key].get(name, [])
    return sorted(found, key=lambda c: suffixes.index(c.suffix.lower()))


def pair_folders(images: Path, depth: Path, depth_suffix: str = "") -> list[tuple[str, Path, Path | None]]:
    """(relative stem, image path, depth path or None) for every image under ``images``."""
    if not images.is_dir():
        raise FogsimInputError(f"{images}: image folder not found")
    if not depth.is_dir():
        raise FogsimInputError(f"{depth}: depth folder not found")
    pairs = []
    stems: dict[str, Path] = {}
    listed: dict = {}  # each depth folder listed once
    for img in sorted(p for p in _files_below(images) if p.suffix.lower() in IMAGE_SUFFIXES):
        rel = img.relative_to(images).with_suffix("")
        # an image is never its own depth, nor is its twin in another case (F.png beside F.PNG:
        # two images, refused below as one name)
        cands = [c for c in files_named(depth / rel.parent, f"{rel.name}{depth_suffix}", DEPTH_SUFFIXES, listed)
                 if not (c.parent == img.parent and c.stem == img.stem
                         and c.suffix.lower() == img.suffix.lower())]
        found = cands[0] if cands else None
        twins = [c for c in cands if c.suffix.lower() == found.suffix.lower()] if found else []
        if len(twins) > 1:  # f.npy and f.NPY: which one is meant cannot be told
            raise FogsimInputError(f"{twins[0]} and {twins[1].name}: two depth files for {img.name} whose "
                                   "names differ only in the case of the suffix; keep one")
        pairs.append((rel.as_posix(), img, found))
    # images and depth in one folder: a frame's depth PNG (f0_depth.png next to f0.png) is not
    # a frame of its own
    depths = {d for _, _, d in pairs if d is not None}
    pairs = [t for t in pairs if t[1] not in depths]
    for rel, img, _ in pairs:
        if rel in stems:  # a.png and a.jpg would write the same outputs
            raise FogsimInputError(f"{stems[rel]} and {img}: same name apart from the "
                                   "suffix, so both would write the same foggy outputs; rename one")
        stems[rel] = img
    if not pairs:  # a run over nothing "succeeds" silently: most likely the wrong folder
        raise FogsimInputError(f"{images}: no image found (expected files ending in "
                               f"{', '.join(sorted(IMAGE_SUFFIXES))}, in this folder or below)")
    return pairs


def _check_output_outside(out: Path, folder: Path, option: str) -> None:
    """Refuse an output root equal to or inside an input folder: the next run would read its
    own outputs back as frames."""
    if out == folder or folder in out.parents:
        raise FogsimInputError(f"-o {out}: the output root is {'the' if out == folder else 'inside the'} "
                               f"{option} folder {folder}; later runs would read the foggy outputs "
                               "as input frames. Choose an output folder outside it")


def _check_outputs_outside_inputs(tasks: list[dict], out: Path, media: list, transmittance: bool,
                                  manifest: Path, roots: list[Path]) -> None:
    """Before any work: refuse an output folder that resolves into IMAGES or DEPTH (a symlinked
    ``OUT/mor_100 -> ../images/a`` would let one frame's output replace another frame's input),
    and give each frame the input roots, so that a link made during the run is refused when the
    frame writes (:func:`fogsim.io.atomic.all_or_nothing`)."""
    from fogsim.io.atomic import check_outputs_outside_inputs, input_areas
    from fogsim.physics.medium import medium_label

    files = [f for t in tasks for f in (t["image"], t["depth"]) if f]
    areas = input_areas(roots, files)
    labels = [medium_label(m) for m in media]
    folders = labels + ([f"transmittance_{lab}" for lab in labels] if transmittance else [])
    cameras = {t["input_files"]["camera"] for t in tasks if t["input_files"].get("camera")}
    check_outputs_outside_inputs(  # each distinct folder resolved once
        [manifest] + [str(out / f / f"{t['rel']}.png") for f in folders for t in tasks], areas,
        files=files + sorted(cameras))
    for t in tasks:
        t["input_areas"] = [str(r) for r in roots]


def _check_one_depth_storage(depths: list[str], depth_scale: float) -> None:
    """One ``--depth-scale`` cannot suit a DEPTH folder that mixes depth images (integer units,
    e.g. 1/256 m) and arrays or EXR (usually metres already): refused before any frame, naming
    one file of each kind."""
    images = [d for d in depths if Path(d).suffix.lower() in (".png", ".tif", ".tiff")]
    others = [d for d in depths if Path(d).suffix.lower() not in (".png", ".tif", ".tiff")]
    if images and others:
        raise FogsimInputError(
            f"--depth-scale {depth_scale:g}: DEPTH mixes depth images ({len(images)}, e.g. "
            f"{Path(images[0]).name}) and arrays or EXR ({len(others)}, e.g. {Path(others[0]).name}); "
            "the scale multiplies both, so one of them would be wrong: store the depth in one "
            "format, or run the two kinds as separate folders")


def process_pair(task: dict) -> dict:
    from fogsim.datasets.fingerprint import inputs_record
    from fogsim.image.pipeline import (
        FOGGY_SYNSCAPES,
        PHYSICAL,
        ImageGeometry,
        fog_image,
    )
    from fogsim.io.depth import read_camera_json, read_depth
    from fogsim.io.images import AlphaChannelWarning, read_rgb, write_image
    from fogsim.physics.medium import medium_from_dict, medium_label

    t0 = time.perf_counter()
    p = task["params"]
    inputs = inputs_record(task["input_files"])  # content digests: the resume key
    if task["depth"] is None:
        raise FogsimInputError(f"{task['image']}: no depth file with the same name in the depth folder")
    with warnings.catch_warnings(record=True) as caught:  # reported once per run, not per frame
        warnings.simplefilter("always", AlphaChannelWarning)
        rgb = read_rgb(task["image"])
    for w in caught:
        if not issubclass(w.category, AlphaChannelWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    alpha = any(issubclass(w.category, AlphaChannelWarning) for w in caught)
    dm = read_depth(task["depth"], scale_m=p["depth_scale"])
    if tuple(dm.depth_m.shape[:2]) != tuple(rgb.shape[:2]):  # name the file, not just the frame
        raise FogsimInputError(f"{task['depth']}: depth of shape {tuple(dm.depth_m.shape)} does not "
                               f"match the image {task['image']} ({rgb.shape[0]}x{rgb.shape[1]} "
                               "pixels); expected one depth value per pixel")
    # as `fogsim image` reads it: the kind stated (--depth-kind), else the file's own (an .npz
    # member named `distance` or `z`), else z-depth
    kind = dm.resolved_kind(p["depth_kind"], not p.get("depth_kind_from_file", False))
    k = read_camera_json(p["camera"]) if p["camera"] else None
    if kind == "z" and k is None:
        raise FogsimInputError(f"{task['depth']}: holds z-depth ({dm.source}), which needs --camera "
                               "to become ray distance; give --camera, or --depth-kind distance if "
                               "the values are camera-to-point distances")
    out = Path(task["out"])
    written = []
    geo = ImageGeometry(**({"distance_m": dm.depth_m} if kind == "distance" else
                           {"depth_m": dm.depth_m}), intrinsics=k, **(p.get("mount") or {}))
    base = FOGGY_SYNSCAPES if p["mode"] == "reference" else PHYSICAL  # exact depth: no completion
    config = base.with_(**({"refine": p["refine"]} if p["refine"] and p["refine"] != base.refine else {}))
    for stated in p["media"]:
        medium = medium_from_dict(stated)
        res = fog_image(rgb, geo, medium, config)
        label = medium_label(medium)
        rel = f"{label}/{task['rel']}.png"
        write_image(out / rel, res.foggy)
        written.append(rel)
        if p["transmittance"]:
            trel = f"transmittance_{label}/{task['rel']}.png"
            write_image(out / trel, res.transmittance_uint8())
            written.append(trel)
    rec = {"frame": task["frame"], "status": "ok", "params": p, "params_hash": task["params_hash"],
           "outputs": written, "fogsim_version": __version__, "inputs": inputs, "depth_kind": kind,
           "timings_s": {"total": round(time.perf_counter() - t0, 4)}}
    if alpha:
        rec["warnings"] = [ALPHA_NOTE]
    return rec


def run_folders(images: str | Path, depth: str | Path, out: str | Path, *,
                media: list | None = None, mors: list[float] | None = None, camera: str | None = None, depth_scale: float | None = None, depth_kind: str | None = None,
                depth_suffix: str = "", mode: str = "physical", refine: str | None = None,
                transmittance: bool = False, workers: int | None = None, engine: str = "local",
                ray_address: str | None = None, progress: bool = True) -> dict:
    """Fog every image of a paired folder with each medium; returns a summary like run_cityscapes.

    ``media`` are :class:`~fogsim.physics.medium.FogMedium` (or their ``stated()`` dicts);
    ``mors`` is the shorthand for ``[Fog.from_mor(m) for m in mors]``. Each medium writes into a
    folder named as the user stated it (:func:`~fogsim.physics.medium.medium_label`: ``mor_150``,
    ``beta_0.01``, ...). ``mode="reference"`` is Foggy Synscapes' recipe (exact depth).

    Checked before any frame, each a one-line :class:`~fogsim.FogsimInputError` naming the
    parameter: ``mors`` a list of numbers > 0 (not a bool, a string or a lone number),
    ``depth_kind`` None, ``"z"`` or ``"distance"``, ``refine`` None, ``"guided"``, ``"dbf"`` or
    ``"none"``, ``transmittance`` a bool, ``workers`` an int >= 1 (or None), a heterogeneous
    medium needs ``camera``.

    ``depth_kind`` says what the depth values are, as ``fogsim image --depth-kind`` does: ``"z"``
    (planar z-depth along the optical axis; needs ``camera``) or ``"distance"`` (camera-to-point
    ray distance), for every file. None (the default): each file's own kind where it states one,
    an ``.npz`` member named ``distance`` (ray distance) or ``z``, else z-depth. Each frame's
    manifest record names the kind it was read as (``depth_kind``).

    Heterogeneous media (height fog, fog fields) see the camera where the camera JSON's
    ``extrinsic`` puts it (:func:`~fogsim.datasets.cityscapes.camera_mount`: height ``z`` above the
    ground, Cityscapes pitch, and roll; 1.5 m and level where the file has none), as ``fogsim cityscapes``
    and ``fogsim image --camera`` do."""
    from fogsim.datasets.cityscapes import check_unique_names
    from fogsim.datasets.engine import run_tasks
    from fogsim.datasets.fingerprint import inputs_unchanged
    from fogsim.datasets.manifest import Manifest, check_output_root, params_hash
    from fogsim.image.compose import normalize_mode
    from fogsim.io.atomic import remove_stale_temporaries
    from fogsim.io.images import AlphaChannelWarning
    from fogsim.physics.fog import Fog
    from fogsim.physics.medium import FogMedium, medium_from_dict, medium_label

    from fogsim.io.depth import check_depth_scale, read_camera_json

    images, depth, out = Path(images).resolve(), Path(depth).resolve(), check_output_root(out)
    _check_output_outside(out, images, "IMAGES")
    _check_output_outside(out, depth, "DEPTH")
    from fogsim.datasets.cityscapes import value_list
    from fogsim.physics.checks import int_scalar, real_scalar

    if depth_scale is not None:
        check_depth_scale(depth_scale, "--depth-scale")
    if depth_kind is not None and depth_kind not in ("z", "distance"):  # else silently z-depth
        raise FogsimInputError(f"depth_kind={depth_kind!r}: expected 'z', 'distance' or None "
                               "(the file's own kind, else z)")
    if not isinstance(transmittance, (bool, np.bool_)):  # "no" would be true
        raise FogsimInputError(f"transmittance={transmittance!r}: expected True or False")
    if not isinstance(depth_suffix, str):
        raise FogsimInputError(f"depth_suffix={depth_suffix!r}: expected a string")
    if refine is not None:
        from fogsim.image.pipeline import REFINEMENTS

        if refine not in REFINEMENTS:  # else every frame would fail with the same message
            raise FogsimInputError(f"refine={refine!r}: expected one of {', '.join(REFINEMENTS)}")
    if workers is not None:
        workers = int_scalar(workers, "workers", lo=1)
    if depth_kind == "z" and camera is None:
        raise FogsimInputError("--camera is needed to turn z-depth into ray distance "
                               "(or pass --depth-kind distance)")
    if (media is None) == (mors is None):
        raise FogsimInputError("give the fog once: media= (FogMedium list) or mors= (metres)")
    if mors is not None:
        mors = [real_scalar(m, "mors", lo=0, lo_open=True, expected="a MOR > 0 m")
                for m in value_list(mors, "mors", "MORs (m)", allow_empty=True)]
        media = [Fog.from_mor(m) for m in mors]
    media = [medium_from_dict(m) if isinstance(m, dict) else m
             for m in value_list(media, "media", "fog media", allow_empty=True)]
    for m in media:
        if not isinstance(m, FogMedium):
            raise FogsimInputError(f"media: {m!r} is not a fog medium (fogsim.Fog, ExponentialHeightFog)")
        medium_from_dict(m.stated())  # the workers rebuild it from its record: refuse what can't be
    if not media:
        raise FogsimInputError("media: expected at least one fog")
    check_unique_names(media, medium_label, "fog (--mor/--beta/--preset)")
    mode = normalize_mode(mode)
    if camera is not None:
        camera = str(Path(camera).resolve())
        if not Path(camera).is_file():
            raise FogsimInputError(f"--camera {camera}: camera JSON not found")
        read_camera_json(camera)  # a bad camera file is refused before any frame, not per frame
    mount = None
    if any(not isinstance(m, Fog) for m in media):  # heterogeneous: each pixel's ray in the world
        if camera is None:  # else every frame would fail with the same message
            raise FogsimInputError("a heterogeneous medium (--fog-field, --height-fog) needs --camera J: "
                                   "its intrinsics say where each pixel's ray goes, its extrinsic "
                                   "the camera's height and pitch")
        from fogsim.datasets.cityscapes import camera_mount

        mount = camera_mount(camera)  # the same reading as the cityscapes run's
    params = {"media": [m.stated() for m in media], "camera": camera, "depth_scale": depth_scale,
              "depth_kind": depth_kind or "z", "depth_suffix": depth_suffix, "mode": mode,
              "refine": refine, "transmittance": bool(transmittance), **({"mount": mount} if mount else {})}
    # Only an .npz (a "distance"/"z" member) or an EXR (a "distance" channel, as fogsim render
    # writes) can state its own kind, so only there does it matter whether --depth-kind was
    # given: those frames carry the flag in their parameters (their resume key); every other
    # frame keeps the key of earlier versions (their outputs are the same)
    from_file = {**params, "depth_kind_from_file": True}
    hashes = {id(params): params_hash(params), id(from_file): params_hash(from_file)}
    tasks = []
    for rel, img, d in pair_folders(images, depth, depth_suffix):
        p = from_file if depth_kind is None and d is not None and d.suffix.lower() in (".npz", ".exr") \
            else params
        tasks.append({"frame": rel, "rel": rel, "image": str(img), "depth": None if d is None else str(d),
                      "out": str(out), "params": p, "params_hash": hashes[id(p)],
                      "input_files": {"image": str(img), "depth": None if d is None else str(d),
                                      "camera": camera}})
    if camera is None and depth_kind is None:  # z-depth frames would all fail with one message
        z_files = [t["depth"] for t in tasks if t["depth"] and not t["params"].get("depth_kind_from_file")]
        if z_files:
            raise FogsimInputError(f"--camera is needed to turn z-depth into ray distance ({len(z_files)} "
                                   f"depth file(s), e.g. {Path(z_files[0]).name}; or pass --depth-kind "
                                   "distance)")
    if depth_scale is not None:
        _check_one_depth_storage([t["depth"] for t in tasks if t["depth"]], depth_scale)
    manifest = Manifest(out / "manifest.jsonl")
    _check_outputs_outside_inputs(tasks, out, media, bool(transmittance), manifest.path,
                                  [images, depth])
    prev = manifest.load()
    remove_stale_temporaries(out)
    todo = [t for t in tasks if not (Manifest.is_complete(prev.get(t["frame"]), t["params_hash"], out) and
                                     inputs_unchanged(prev[t["frame"]].get("inputs"), t["input_files"]))]
    t0 = time.perf_counter()
    recs = run_tasks(process_pair, todo, workers=workers, engine=engine, ray_address=ray_address,
                     progress=progress,
                     desc="fog", on_result=manifest.append,
                     input_roots={"image folder": str(images), "depth folder": str(depth),
                                  **({"camera": camera} if camera else {})},
                     output_root=str(out))
    failed = [r for r in recs if r.get("status") != "ok"]
    alpha = sorted(r["frame"] for r in recs if ALPHA_NOTE in (r.get("warnings") or ()))
    if alpha:  # one line per run, whatever the number of frames and workers
        warnings.warn(f"{images}: {len(alpha)} image(s) have an alpha channel, ignored (fog is "
                      f"applied to the colour; composite it yourself), e.g. {alpha[0]}",
                      AlphaChannelWarning, stacklevel=2)
    return {"frames": len(tasks), "skipped": len(tasks) - len(todo), "done": len(recs) - len(failed),
            "failed": len(failed), "failures": [{"frame": r["frame"], "error": r.get("error")} for r in failed],
            "seconds": round(time.perf_counter() - t0, 2), "manifest": str(manifest.path)}
