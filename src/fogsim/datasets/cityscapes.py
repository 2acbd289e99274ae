"""Foggy Cityscapes / Foggy Cityscapes-DBF at dataset scale.

Input: the official Cityscapes layout under ``ROOT``::

    leftImg8bit/<split>/<city>/<id>_leftImg8bit.png       rightImg8bit/.../<id>_rightImg8bit.png
    disparity/<split>/<city>/<id>_disparity.png           camera/.../<id>_camera.json
    gtFine/<split>/<city>/<id>_gtFine_instanceIds.png     (DBF only)

Output: the released layout and names (``docs/reference_algorithms.md#output-layout``)::

    leftImg8bit_foggy/<split>/<city>/<id>_leftImg8bit_foggy_beta_<b>.png            (guided)
    leftImg8bit_transmittance/<split>/<city>/<id>_leftImg8bit_transmittance_beta_<b>.png
    leftImg8bit_foggyDBF/..., leftImg8bit_transmittanceDBF/...                        (dbf)
    leftImg8bit_foggyUnrefined/..., leftImg8bit_transmittanceUnrefined/...            (none)
    depth_stereoscopic/<split>/<city>/<id>_depth_stereoscopic.npz                     (cache)
    manifest.jsonl

``<b>`` is formatted as MATLAB ``num2str`` does (0.005, 0.01, 0.02). The completed depth is cached
per frame and reused across betas, refinements and re-runs with the same completion parameters.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fogsim import __version__
from fogsim.errors import FogsimInputError
from fogsim.io.atomic import atomic_path

SPLITS = ("train", "val", "test", "train_extra")
REFINE_FOLDERS = {"guided": ("leftImg8bit_foggy", "leftImg8bit_transmittance"),
                  "dbf": ("leftImg8bit_foggyDBF", "leftImg8bit_transmittanceDBF"),
                  # t0 as it is: with the nearest completion, the reference's `nearest` baseline
                  # (its batch driver's variant; not a released dataset, so fogsim names it)
                  "none": ("leftImg8bit_foggyUnrefined", "leftImg8bit_transmittanceUnrefined")}
DEPTH_METHODS = ("stereoscopic", "nearest")


@dataclass(frozen=True)
class CityscapesFrame:
    split: str
    city: str
    frame_id: str  # e.g. aachen_000000_000019

    def rel(self, folder: str, suffix: str) -> str:
        return f"{folder}/{self.split}/{self.city}/{self.frame_id}_{suffix}"


def completion_rng(seed: int, frame_id: str):
    """The stereoscopic completion's RANSAC generator of a frame: from the run seed and the
    Cityscapes frame id alone (e.g. ``hamburg_000000_046078``), so ``fogsim cityscapes`` and
    ``fogsim image --completion stereoscopic`` give the same pixels for the same frame and seed,
    whatever folder the files sit in."""
    from fogsim.datasets.seeding import frame_rng

    return frame_rng(seed, frame_id)


def frame_id_of(left_image: str | Path) -> str:
    """The Cityscapes frame id of a left image: its name without ``_leftImg8bit.png`` (any other
    name: its stem)."""
    name = Path(left_image).name
    for suffix in ("_leftImg8bit.png", "_leftImg8bit.jpg"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return Path(name).stem


def beta_str(beta: float) -> str:
    """Format beta as MATLAB num2str (up to 5 significant digits, no trailing zeros)."""
    return f"{beta:.5g}"


def discover_frames(root: str | Path, splits: tuple[str, ...] = ("train", "val", "test"),
                    list_file: str | Path | None = None) -> list[CityscapesFrame]:
    """Frames of the official layout under ``root`` (sorted), optionally only those in a list file
    (lines ``leftImg8bit/<split>/<city>/<id>_leftImg8bit.png``, as the refined-550 list)."""
    root = Path(root)
    if not root.exists():
        raise FogsimInputError(f"{root}: Cityscapes root not found")
    if not root.is_dir():
        raise FogsimInputError(f"{root}: is a file; expected the Cityscapes root folder")
    if not (root / "leftImg8bit").is_dir():
        raise FogsimInputError(f"{root}: no leftImg8bit/ folder; expected the official Cityscapes layout")
    for s in splits:
        if s not in SPLITS:
            raise FogsimInputError(f"--split {s}: expected one of {', '.join(SPLITS)}")
    splits = tuple(dict.fromkeys(splits))  # `--split train train`: each frame once
    frames = []
    if list_file is not None:
        lp = Path(list_file)
        if not lp.is_file():
            raise FogsimInputError(f"{lp}: list file not found")
        data = lp.read_bytes()
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            n = data[:exc.start].count(b"\n") + 1
            raise FogsimInputError(f"--list {lp}:{n}: not UTF-8 text (byte {data[exc.start]:#04x}); "
                                   "expected lines leftImg8bit/<split>/<city>/<id>_leftImg8bit.png") from None
        for n, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line:
                continue
            parts = line.split("/")
            if len(parts) != 4 or parts[0] != "leftImg8bit" or not parts[3].endswith("_leftImg8bit.png"):
                raise FogsimInputError(f"{lp}:{n}: {line[:80]!r}: expected "
                                       "leftImg8bit/<split>/<city>/<id>_leftImg8bit.png")
            f = CityscapesFrame(parts[1], parts[2], parts[3][: -len("_leftImg8bit.png")])
            if f.split in splits:
                frames.append(f)
        return sorted(set(frames), key=lambda f: (f.split, f.city, f.frame_id))
    for s in splits:
        for p in sorted((root / "leftImg8bit" / s).glob("*/*_leftImg8bit.png")):
            frames.append(CityscapesFrame(s, p.parent.name, p.name[: -len("_leftImg8bit.png")]))
    return frames


def fog_name(fog: float | str) -> str:
    """File-name part of one fog level: ``beta_0.01`` for a homogeneous beta (the released names),
    the medium's label (:func:`fogsim.physics.medium.medium_label`, e.g. ``mor_80_banks_seed3``)
    for a heterogeneous one."""
    return f"beta_{beta_str(fog)}" if isinstance(fog, (int, float)) else str(fog)


def output_names(frame: CityscapesFrame, refinement: str, beta: float | str) -> tuple[str, str]:
    """(foggy, transmittance) paths of one frame, refinement and fog level (a beta, or a
    heterogeneous medium's label), relative to the output root, in the released layout."""
    foggy_dir, t_dir = REFINE_FOLDERS[refinement]
    n = fog_name(beta)
    return (frame.rel(foggy_dir, f"leftImg8bit_foggy_{n}.png"),
            frame.rel(t_dir, f"leftImg8bit_transmittance_{n}.png"))


def frame_outputs(frame: CityscapesFrame, betas: list, refinements: list[str]) -> list[str]:
    """Every output of a frame, in the order process_frame writes them (``betas``: betas or
    heterogeneous media labels)."""
    return [n for r in refinements for b in betas for n in output_names(frame, r, b)]


#: Smallest |roll| (rad) that :func:`camera_mount` treats as a roll (below it: level).
ROLL_TOLERANCE_RAD = 1e-6


def camera_mount(path: str | Path, *, roll: bool = False) -> dict[str, float]:
    """Camera height above the road, pitch and roll of a Cityscapes / Synscapes camera JSON, as
    :class:`fogsim.image.pipeline.ImageGeometry` keywords.

    The ``extrinsic`` block gives the camera in the vehicle frame (x forward, y left, z up, metres;
    Cityscapes' csCalibration): ``z`` is the height of the camera above the ground plane the
    vehicle stands on; ``pitch`` is a rotation about the vehicle's y (left) axis, so a positive
    pitch tilts the optical axis *down* (Cityscapes 0.038-0.05 rad: the horizon lies above the
    image centre). fogsim's ``camera_pitch_rad`` is positive *up*, hence the sign. ``roll`` is a
    rotation about the vehicle's x (forward) axis, positive lifting the left side (the image turns
    clockwise as the camera sees it): the sign of :class:`fogsim.scene.CameraPose`'s
    ``roll_rad``, which ``fogsim render`` writes unchanged. Missing extrinsics give the defaults
    (1.5 m, level) -- only heterogeneous fog uses them.

    Parameters
    ----------
    path : path
        The camera JSON.
    roll : bool
        Always return ``"camera_roll_rad"``; by default it is there only for a roll with
        ``|roll| > ROLL_TOLERANCE_RAD`` (a level camera's keywords, and so the resume keys of
        ``fogsim folders`` runs, stay those of earlier versions).

    Returns
    -------
    dict
        ``camera_height_m``, ``camera_pitch_rad`` (and ``camera_roll_rad``): ImageGeometry
        keywords, so height fog and fog fields are seen with the camera's tilted horizon.
    """
    try:
        obj = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FogsimInputError(f"{path}: not a readable camera JSON ({exc})") from None
    ext = (obj.get("camera", {}) if isinstance(obj, dict) and "camera" in obj else obj)
    ext = ext.get("extrinsic", {}) if isinstance(ext, dict) else {}
    if not isinstance(ext, dict):
        ext = {}
    try:
        z = float(ext.get("z", 1.5))
        pitch = float(ext.get("pitch", 0.0))
        roll_rad = float(ext.get("roll", 0.0))
    except (TypeError, ValueError):
        raise FogsimInputError(f"{path}: extrinsic z / pitch / roll must be numbers") from None
    if not (np.isfinite(z) and 0 < z < 100 and np.isfinite(pitch) and abs(pitch) < 1.5):
        raise FogsimInputError(f"{path}: extrinsic z={z!r} m / pitch={pitch!r} rad out of range "
                               "(expected a camera 0..100 m above the road, |pitch| < 1.5 rad)")
    if not (np.isfinite(roll_rad) and abs(roll_rad) <= np.pi):
        raise FogsimInputError(f"{path}: extrinsic roll={roll_rad!r} rad out of range (expected "
                               "|roll| <= pi)")
    out = {"camera_height_m": z, "camera_pitch_rad": -pitch}
    if roll or abs(roll_rad) > ROLL_TOLERANCE_RAD:
        out["camera_roll_rad"] = roll_rad
    return out


def value_list(values, name: str, what: str, *, allow_empty: bool = False) -> list:
    """``values`` (a list, tuple, numpy array or other iterable of values) as a list, or a one-line
    :class:`FogsimInputError` naming ``name``: a lone string or number (``refinements="guided"``
    would otherwise be read letter by letter), and an empty list unless ``allow_empty``."""
    from fogsim.physics.checks import show

    if isinstance(values, (str, bytes, dict)) or not hasattr(values, "__iter__"):
        raise FogsimInputError(f"{name}={show(values)}: expected a list of {what}, e.g. [{show(values)}]")
    out = list(values)
    if not out and not allow_empty:
        raise FogsimInputError(f"{name}=[]: expected one or more {what}")
    return out


def check_unique_names(values, fmt, what: str) -> None:
    """Refuse parameter values whose file-name forms collide (they would overwrite each other)."""
    def show(v) -> str:
        if isinstance(v, (int, float)):
            return f"{v:.10g}"
        stated = v.stated() if hasattr(v, "stated") else {"value": v}
        return "(" + ", ".join(f"{k}={x}" for k, x in stated.items() if k != "type") + ")"

    seen: dict[str, object] = {}
    for v in values:
        name = fmt(v)
        if name in seen:
            raise FogsimInputError(f"{what} {show(seen[name])} and {show(v)} both give the file name "
                                   f"part {name!r}; give distinct values")
        seen[name] = v


def frame_input_files(root: Path, f: CityscapesFrame, depth_method: str,
                      refinements: list[str]) -> dict[str, str]:
    """Every input file a frame's outputs depend on, by role."""
    files = {"left": f.rel("leftImg8bit", "leftImg8bit.png"),
             "disparity": f.rel("disparity", "disparity.png"),
             "camera": f.rel("camera", "camera.json")}
    if depth_method == "stereoscopic":
        files["right"] = f.rel("rightImg8bit", "rightImg8bit.png")
    if "dbf" in refinements:
        files["instance_ids"] = f.rel("gtFine", "gtFine_instanceIds.png")
    return {k: str(root / v) for k, v in files.items()}


def make_tasks(root: Path, out: Path, frames: list[CityscapesFrame], *, betas: list[float],
               refinements: list[str], depth_method: str, seed: int,
               completion_preset: str = "reference", media: list | None = None) -> list[dict]:
    """One task per frame: its ``params_hash`` covers every parameter that changes the outputs;
    the worker records the content digest of every input file (:func:`frame_input_files`), and a
    resumed run redoes a frame whose parameters or input contents changed."""
    from fogsim.physics.checks import int_scalar, real_scalar

    refinements = value_list(refinements, "refinements", "refinements (guided, dbf, none)")
    betas = value_list(betas, "betas", "extinction coefficients (1/m)", allow_empty=media is not None)
    if media is not None:
        media = value_list(media, "media", "fog media")
    for r in refinements:
        if r not in REFINE_FOLDERS:
            raise FogsimInputError(f"--refine {r}: expected guided, dbf or none")
    if len(set(refinements)) != len(refinements):
        raise FogsimInputError(f"--refine {' '.join(refinements)}: each refinement once")
    if depth_method not in DEPTH_METHODS:
        raise FogsimInputError(f"depth_method={depth_method!r} (--completion): expected one of "
                               f"{', '.join(DEPTH_METHODS)}")
    betas = [real_scalar(b, "--beta", lo=0, lo_open=True,
                         expected="an extinction coefficient > 0 in 1/m") for b in betas]
    check_unique_names(betas, beta_str, "fog (--mor/--beta/--preset): beta")
    if completion_preset not in ("reference", "physical"):
        raise FogsimInputError(f"completion_preset={completion_preset!r} (--completion-preset): "
                               "expected reference or physical")
    seed = int_scalar(seed, "seed", lo=0)  # 1.5 or True would silently be seed 1
    from fogsim.datasets.manifest import params_hash

    tasks = []
    hetero = None
    if media is not None:  # heterogeneous media: stated dicts, named by their labels
        from fogsim.physics.medium import medium_label

        check_unique_names(media, medium_label, "fog")
        hetero = [m.stated() for m in media]
    for f in frames:
        params = {"betas": [float(b) for b in betas], "refinements": list(refinements),
                  "depth_method": depth_method, "seed": int(seed), "mode": "reference",
                  "seed_key": "frame_id"}
        if hetero is not None:
            params["betas"] = []
            params["media"] = hetero
        if completion_preset != "reference":
            params["completion_preset"] = completion_preset
        tasks.append({"frame": f"{f.split}/{f.city}/{f.frame_id}", "root": str(root), "out": str(out),
                      "split": f.split, "city": f.city, "frame_id": f.frame_id, "params": params,
                      "input_files": frame_input_files(root, f, depth_method, list(refinements)),
                      "params_hash": params_hash(params)})
    return tasks


def _load_or_complete_depth(task: dict, frame: CityscapesFrame, rgb: np.ndarray, timings: dict,
                            digests: dict[str, str]):
    from fogsim.io.depth import read_camera_json, read_cityscapes_disparity

    root, out = Path(task["root"]), Path(task["out"])
    p = task["params"]
    cam = read_camera_json(root / frame.rel("camera", "camera.json"))
    cache = out / frame.rel("depth_stereoscopic" if p["depth_method"] == "stereoscopic" else "depth_nearest",
                            "depth_stereoscopic.npz" if p["depth_method"] == "stereoscopic" else "depth_nearest.npz")
    preset = p.get("completion_preset", "reference")
    # the cache is valid only for the same method, seed, preset and the same input bytes
    used = ("left", "right", "disparity", "camera") if p["depth_method"] == "stereoscopic" else \
        ("disparity", "camera")
    key = json.dumps({"method": p["depth_method"], "seed": p["seed"], "v": 3, "preset": preset,
                      "inputs": {r: digests.get(r) for r in used}}, sort_keys=True)
    if cache.is_file():
        try:
            with np.load(cache, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    timings["depth_cached"] = True
                    return z["depth_m"], cam, str(cache.relative_to(out))
        except Exception:  # noqa: BLE001 - a corrupt cache is recomputed
            pass
    t0 = time.perf_counter()
    dm = read_cityscapes_disparity(root / frame.rel("disparity", "disparity.png"), cam)
    if p["depth_method"] == "nearest":
        from fogsim.image.depth_fill import fill_invalid_nearest

        depth = fill_invalid_nearest(dm.depth_m)
    else:
        from fogsim.image.depth_completion import complete_depth_stereoscopic
        from fogsim.io.images import read_image_raw, read_rgb

        right = read_rgb(root / frame.rel("rightImg8bit", "rightImg8bit.png"), "right image")
        raw = read_image_raw(root / frame.rel("disparity", "disparity.png"), "disparity")
        res = complete_depth_stereoscopic(rgb, right, raw, cam, rng=completion_rng(p["seed"], frame.frame_id),
                                          preset=preset)
        depth = res.depth_m
    timings["depth"] = round(time.perf_counter() - t0, 4)
    with atomic_path(cache) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, depth_m=depth, key=np.asarray(key))
    return depth, cam, str(cache.relative_to(out))


def is_frame_done(record: dict | None, task: dict, out: Path) -> bool:
    """A frame is skipped on resume only if its last record is ``ok`` for the same parameters,
    its outputs exist and every input still has the recorded content."""
    from fogsim.datasets.fingerprint import inputs_unchanged
    from fogsim.datasets.manifest import Manifest

    return Manifest.is_complete(record, task["params_hash"], out) and \
        inputs_unchanged(record.get("inputs"), task["input_files"])


def process_frame(task: dict) -> dict:
    """Fog one Cityscapes frame at every beta and refinement of the task; write atomically."""
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.image.airlight import estimate_airlight_reference
    from fogsim.image.pipeline import FOGGY_CITYSCAPES, FOGGY_CITYSCAPES_DBF, ImageGeometry, fog_image
    from fogsim.io.images import read_image_raw, read_rgb, write_image
    from fogsim.physics.fog import Fog

    t_start = time.perf_counter()
    frame = CityscapesFrame(task["split"], task["city"], task["frame_id"])
    root, out = Path(task["root"]), Path(task["out"])
    p = task["params"]
    timings: dict = {}
    from fogsim.datasets.fingerprint import inputs_record

    inputs = inputs_record(task["input_files"])  # content digests: the resume and cache keys
    rgb = read_rgb(root / frame.rel("leftImg8bit", "leftImg8bit.png"))
    depth, cam, depth_rel = _load_or_complete_depth(task, frame, rgb, timings,
                                                    {r: v["digest"] for r, v in inputs.items()})
    if depth.shape != rgb.shape[:2]:
        raise FogsimInputError(f"{task['frame']}: depth {depth.shape} and image {rgb.shape[:2]} differ")
    # the shared steps once per frame: distance, airlight, DBF labels; then the one image plan
    if p.get("media"):  # heterogeneous: each pixel's ray in the world (camera height and pitch)
        from fogsim.physics.medium import medium_from_dict, medium_label

        levels = [medium_from_dict(m) for m in p["media"]]
        names = [medium_label(m) for m in levels]
        mount = camera_mount(root / frame.rel("camera", "camera.json"))
        geo = ImageGeometry.from_distance(z_depth_to_distance(depth, cam, "reference"),
                                          intrinsics=cam, **mount)
    else:
        levels = [Fog.from_beta(b) for b in p["betas"]]
        names = list(p["betas"])
        geo = ImageGeometry.from_distance(z_depth_to_distance(depth, cam, "reference"))
    L = estimate_airlight_reference(rgb)
    configs = {"guided": FOGGY_CITYSCAPES.with_(airlight=L, name=FOGGY_CITYSCAPES.name),
               "dbf": FOGGY_CITYSCAPES_DBF.with_(airlight=L, name=FOGGY_CITYSCAPES_DBF.name),
               "none": FOGGY_CITYSCAPES.with_(refine="none", airlight=L,
                                              name=f"{FOGGY_CITYSCAPES.name}+refine=none")}
    labels = None
    if "dbf" in p["refinements"]:
        from fogsim.image.dbf import dbf_labels_from_instance_ids

        inst = read_image_raw(root / frame.rel("gtFine", "gtFine_instanceIds.png"), "instance ids")
        labels = dbf_labels_from_instance_ids(inst)
    written = []
    t0 = time.perf_counter()
    for r in p["refinements"]:
        for medium, name in zip(levels, names):
            res = fog_image(rgb, geo, medium, configs[r], labels=labels if r == "dbf" else None)
            fo, to = output_names(frame, r, name)
            write_image(out / fo, res.foggy)
            write_image(out / to, res.transmittance_uint8())
            written += [fo, to]
    timings["fog"] = round(time.perf_counter() - t0, 4)
    timings["total"] = round(time.perf_counter() - t_start, 4)
    return {"frame": task["frame"], "status": "ok", "params": p, "params_hash": task["params_hash"],
            "outputs": written, "depth_cache": depth_rel, "fogsim_version": __version__,
            "inputs": inputs,
            "airlight": [float(v) for v in L.value], "airlight_pixel_rc": [L.row, L.col],
            "timings_s": timings}


#: The folders of the official layout that a run reads: no output may resolve into them.
INPUT_FOLDERS = ("leftImg8bit", "rightImg8bit", "disparity", "camera", "gtFine")


def _check_outputs_outside_inputs(root: Path, out: Path, frames: list[CityscapesFrame],
                                  tasks: list[dict], manifest: Path) -> None:
    """Before any work: refuse an output (folder) that resolves into the input folders (the
    output root may be the input root itself, the released layout puts the foggy folders beside
    ``leftImg8bit``; but a symlinked ``leftImg8bit_foggy -> leftImg8bit`` must not let outputs
    replace inputs); and give each frame those folders, so that a link made during the run is
    refused when the frame writes (:func:`fogsim.io.atomic.all_or_nothing`)."""
    from fogsim.io.atomic import check_outputs_outside_inputs, input_areas

    roots = [root / d for d in INPUT_FOLDERS if (root / d).exists()]
    files = [f for t in tasks for f in t["input_files"].values()]
    areas = input_areas(roots, files)
    outputs = [manifest]
    if tasks:  # every task has the same parameters
        p = tasks[0]["params"]
        names = p["betas"]
        if p.get("media"):
            from fogsim.physics.medium import medium_from_dict, medium_label

            names = [medium_label(medium_from_dict(m)) for m in p["media"]]
        cache = "depth_stereoscopic" if p["depth_method"] == "stereoscopic" else "depth_nearest"
        for f in frames:
            outputs += [str(out / o) for o in frame_outputs(f, names, p["refinements"])]
            outputs.append(str(out / f.rel(cache, f"{cache}.npz")))
    check_outputs_outside_inputs(outputs, areas, files=files)
    for t in tasks:
        t["input_areas"] = [str(r) for r in roots]


def run_cityscapes(root: str | Path, out: str | Path, *, betas=None, media=None,
                   refinements=None, splits=("train", "val", "test"), list_file=None,
                   depth_method: str = "stereoscopic", seed: int = 0, workers: int | None = None,
                   completion_preset: str = "reference",
                   engine: str = "local", ray_address: str | None = None, progress: bool = True,
                   limit: int | None = None) -> dict:
    """Generate Foggy Cityscapes(-DBF) for every frame; resumable through ``OUT/manifest.jsonl``.

    The fog is ``media`` (homogeneous grey :class:`~fogsim.physics.fog.Fog`, stated as MOR or
    beta) or the shorthand ``betas`` (1/m); default the released 0.005, 0.01, 0.02. The released
    layout names files by beta, whatever the statement. Heterogeneous media (height fog,
    :class:`~fogsim.physics.field.FogField` from ``--fog-field``) are traced per pixel through the
    world with the camera height and pitch of each frame's camera JSON (:func:`camera_mount`), the
    same refinement and airlight as the released pipeline, and named by
    :func:`~fogsim.physics.medium.medium_label` (``leftImg8bit_foggy_mor_150_banks_seed0.png``).

    ``refinements``: ``"guided"`` (Foggy Cityscapes), ``"dbf"`` (Foggy Cityscapes-DBF) and/or
    ``"none"`` (t unrefined); default ``["guided"]``, or ``["none"]`` with
    ``depth_method="nearest"``: the reference's nearest baseline, which has no filtering.

    ``betas``, ``media``, ``refinements`` and ``splits`` are lists (a lone string or number is
    refused, not read letter by letter) and may not be empty; ``seed`` is an int >= 0, ``workers``
    and ``limit`` ints >= 1 (or None): anything else is a one-line
    :class:`~fogsim.FogsimInputError` naming the parameter, before any frame. A split given twice
    counts once. A root (or ``list_file``) without a frame of the splits is refused the same way,
    naming it, the splits and the layout expected (a resumed run whose frames are all done is not
    empty: it skips them).

    Returns a summary dict: counts of done / skipped / failed frames, the failures and timings.
    """
    from fogsim.datasets.engine import run_tasks
    from fogsim.datasets.manifest import Manifest

    from fogsim.io.atomic import remove_stale_temporaries

    from fogsim.datasets.manifest import check_output_root

    from fogsim.physics.fog import Fog

    if betas is not None and media is not None:
        raise FogsimInputError("give the fog once: betas= or media=")
    hetero = None
    if media is not None:
        media = value_list(media, "media", "fog media (fogsim.Fog, ExponentialHeightFog, FogField)")
        if all(isinstance(m, Fog) for m in media):
            for m in media:
                if not m.is_grey:
                    raise FogsimInputError(f"fog {m}: Foggy Cityscapes' layout is grey fog "
                                           "(--angstrom 0); wavelength-dependent fog goes through "
                                           "`fogsim image` or `fogsim folders`")
            betas = [m.sigma_t_per_m for m in media]
        else:
            for m in media:
                if not hasattr(m, "optical_depth_along") or not hasattr(m, "stated"):
                    raise FogsimInputError(f"fog {m!r}: expected a fogsim fog medium (Fog, "
                                           "ExponentialHeightFog, FogField)")
            hetero = list(media)
            betas = []
    if betas is None:
        betas = (0.005, 0.01, 0.02)
    if refinements is None:
        refinements = ["none"] if depth_method == "nearest" else ["guided"]
    splits = value_list(splits, "splits", "splits (train, val, test, train_extra)")
    if workers is not None:
        from fogsim.physics.checks import int_scalar

        workers = int_scalar(workers, "workers", lo=1)
    if limit is not None:
        from fogsim.physics.checks import int_scalar

        limit = int_scalar(limit, "limit", lo=1)  # -1 would silently drop the last frame
    root, out = Path(root).resolve(), check_output_root(out)
    frames = discover_frames(root, tuple(splits), list_file)
    if not frames:  # a run over nothing "succeeds" silently: most likely the wrong root or split
        shown = " ".join(dict.fromkeys(splits))
        raise FogsimInputError(
            f"--list {list_file}: no line of --split {shown} (expected lines "
            "leftImg8bit/<split>/<city>/<id>_leftImg8bit.png)" if list_file is not None else
            f"{root}: no frame of --split {shown} (expected "
            "leftImg8bit/<split>/<city>/<id>_leftImg8bit.png under it)")
    if limit is not None:
        frames = frames[:limit]
    tasks = make_tasks(root, out, frames, betas=betas, refinements=refinements,
                       depth_method=depth_method, seed=seed, completion_preset=completion_preset,
                       media=hetero)
    manifest = Manifest(out / "manifest.jsonl")
    _check_outputs_outside_inputs(root, out, frames, tasks, manifest.path)
    previous = manifest.load()
    remove_stale_temporaries(out)  # leftovers of a killed run (never those of a live one)
    todo = [t for t in tasks if not is_frame_done(previous.get(t["frame"]), t, out)]
    t0 = time.perf_counter()
    records = run_tasks(process_frame, todo, workers=workers, engine=engine, ray_address=ray_address,
                        progress=progress, desc="Foggy Cityscapes", on_result=manifest.append,
                        input_roots={"input root": str(root)},
                     output_root=str(out))
    failed = [r for r in records if r.get("status") != "ok"]
    secs = time.perf_counter() - t0
    return {"frames": len(tasks), "skipped": len(tasks) - len(todo), "done": len(records) - len(failed),
            "failed": len(failed), "failures": [{"frame": r["frame"], "error": r.get("error")} for r in failed],
            "seconds": round(secs, 2),
            "frames_per_hour": round(3600 * (len(records) - len(failed)) / secs, 1) if records and secs > 0 else None,
            "manifest": str(manifest.path)}


__all__ = ["CityscapesFrame", "beta_str", "camera_mount", "discover_frames", "fog_name", "frame_outputs", "make_tasks",
           "output_names", "process_frame", "run_cityscapes"]
