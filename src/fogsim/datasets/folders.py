"""Generic paired folders: ``IMAGES/<rel>.png`` + ``DEPTH/<rel>.<npy|npz|png|exr>`` -> foggy images.

For datasets other than Cityscapes (KITTI, your own captures): each image is matched with the
depth file of the same relative path and stem (optionally with a suffix such as ``_depth``).
Outputs: ``OUT/mor_<M>/<rel>.png`` (and ``OUT/transmittance_mor_<M>/<rel>.png`` when asked),
plus ``OUT/manifest.jsonl``; resumable like the Cityscapes generator.
"""

from __future__ import annotations

import time
from pathlib import Path

from fogsim import __version__
from fogsim.errors import FogsimInputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".npy", ".npz", ".png", ".exr", ".tif", ".tiff")


def pair_folders(images: Path, depth: Path, depth_suffix: str = "") -> list[tuple[str, Path, Path | None]]:
    """(relative stem, image path, depth path or None) for every image under ``images``."""
    if not images.is_dir():
        raise FogsimInputError(f"{images}: image folder not found")
    if not depth.is_dir():
        raise FogsimInputError(f"{depth}: depth folder not found")
    pairs = []
    stems: dict[str, Path] = {}
    for img in sorted(p for p in images.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()):
        rel = img.relative_to(images).with_suffix("")
        if rel.as_posix() in stems:  # a.png and a.jpg would write the same outputs
            raise FogsimInputError(f"{stems[rel.as_posix()]} and {img}: same name apart from the "
                                   "suffix, so both would write the same foggy outputs; rename one")
        stems[rel.as_posix()] = img
        found = None
        for suf in DEPTH_SUFFIXES:
            cand = depth / rel.parent / f"{rel.name}{depth_suffix}{suf}"
            if cand.is_file():
                found = cand
                break
        pairs.append((rel.as_posix(), img, found))
    return pairs


def process_pair(task: dict) -> dict:
    from fogsim.image.pipeline import fog_image
    from fogsim.io.depth import read_camera_json, read_depth
    from fogsim.io.images import read_rgb, write_image
    from fogsim.physics.fog import Fog

    from fogsim.datasets.fingerprint import inputs_record

    t0 = time.perf_counter()
    p = task["params"]
    inputs = inputs_record(task["input_files"])  # content digests: the resume key
    if task["depth"] is None:
        raise FogsimInputError(f"{task['image']}: no depth file with the same name in the depth folder")
    rgb = read_rgb(task["image"])
    dm = read_depth(task["depth"], scale_m=p["depth_scale"])
    k = read_camera_json(p["camera"]) if p["camera"] else None
    out = Path(task["out"])
    written = []
    for mor in p["mors"]:
        kw = {"distance_m": dm.depth_m} if p["depth_kind"] == "distance" else {"depth_m": dm.depth_m}
        res = fog_image(rgb, fog=Fog.from_mor(mor), intrinsics=k, mode=p["mode"], refine=p["refine"], **kw)
        rel = f"mor_{mor:g}/{task['rel']}.png"
        write_image(out / rel, res.foggy)
        written.append(rel)
        if p["transmittance"]:
            trel = f"transmittance_mor_{mor:g}/{task['rel']}.png"
            write_image(out / trel, res.transmittance_uint8())
            written.append(trel)
    return {"frame": task["frame"], "status": "ok", "params": p, "params_hash": task["params_hash"],
            "outputs": written, "fogsim_version": __version__, "inputs": inputs,
            "timings_s": {"total": round(time.perf_counter() - t0, 4)}}


def run_folders(images: str | Path, depth: str | Path, out: str | Path, *, mors: list[float],
                camera: str | None = None, depth_scale: float | None = None, depth_kind: str = "z",
                depth_suffix: str = "", mode: str = "linear", refine: str | None = None,
                transmittance: bool = False, workers: int | None = None, engine: str = "local",
                ray_address: str | None = None, progress: bool = True) -> dict:
    """Fog every image of a paired folder at each MOR; returns a summary like run_cityscapes."""
    from fogsim.datasets.engine import run_tasks
    from fogsim.datasets.manifest import Manifest, params_hash

    from fogsim.datasets.cityscapes import check_unique_names
    from fogsim.datasets.fingerprint import inputs_unchanged
    from fogsim.io.atomic import remove_stale_temporaries

    from fogsim.datasets.manifest import check_output_root

    images, depth, out = Path(images).resolve(), Path(depth).resolve(), check_output_root(out)
    if depth_kind == "z" and camera is None:
        raise FogsimInputError("--camera is needed to turn z-depth into ray distance "
                               "(or pass --depth-kind distance)")
    mors = [float(m) for m in mors]
    for m in mors:
        if not (m > 0 and m < float("inf")):
            raise FogsimInputError(f"--mor {m}: expected a MOR > 0 m")
    check_unique_names(mors, lambda m: f"{m:g}", "--mor")
    if camera is not None:
        camera = str(Path(camera).resolve())
        if not Path(camera).is_file():
            raise FogsimInputError(f"--camera {camera}: camera JSON not found")
    params = {"mors": mors, "camera": camera, "depth_scale": depth_scale,
              "depth_kind": depth_kind, "depth_suffix": depth_suffix, "mode": mode, "refine": refine,
              "transmittance": bool(transmittance)}
    ph = params_hash(params)
    tasks = [{"frame": rel, "rel": rel, "image": str(img), "depth": None if d is None else str(d),
              "out": str(out), "params": params, "params_hash": ph,
              "input_files": {"image": str(img), "depth": None if d is None else str(d), "camera": camera}}
             for rel, img, d in pair_folders(images, depth, depth_suffix)]
    manifest = Manifest(out / "manifest.jsonl")
    prev = manifest.load()
    remove_stale_temporaries(out)
    todo = [t for t in tasks if not (Manifest.is_complete(prev.get(t["frame"]), ph, out) and
                                     inputs_unchanged(prev[t["frame"]].get("inputs"), t["input_files"]))]
    t0 = time.perf_counter()
    recs = run_tasks(process_pair, todo, workers=workers, engine=engine, ray_address=ray_address,
                     progress=progress,
                     desc="fog", on_result=manifest.append,
                     input_roots={"image folder": str(images), "depth folder": str(depth),
                                  **({"camera": camera} if camera else {})},
                     output_root=str(out))
    failed = [r for r in recs if r.get("status") != "ok"]
    return {"frames": len(tasks), "skipped": len(tasks) - len(todo), "done": len(recs) - len(failed),
            "failed": len(failed), "failures": [{"frame": r["frame"], "error": r.get("error")} for r in failed],
            "seconds": round(time.perf_counter() - t0, 2), "manifest": str(manifest.path)}
