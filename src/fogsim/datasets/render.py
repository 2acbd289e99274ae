"""Paired path-traced datasets: clear + each fog level, same scene and camera, Cityscapes-like.

The generator behind ``fogsim render``; the renderer itself is :mod:`fogsim.render` (this module
was ``fogsim.render.dataset`` before 0.2, an alias kept for one release).

Layout under ``OUT`` (``<id> = street_<lighting>_<scene:06d>_000000``, city ``street_<lighting>``)::

    leftImg8bit/train/<city>/<id>_leftImg8bit.png                     clear, display-referred
    leftImg8bitHDR/train/<city>/<id>_leftImg8bit.exr                  clear, linear HDR
    leftImg8bit_foggy/train/<city>/<id>_leftImg8bit_foggy_mor_<m>.png  path-traced fog
    leftImg8bitHDR_foggy/train/<city>/<id>_leftImg8bit_foggy_mor_<m>.exr
    gtFine/train/<city>/<id>_gtFine_labelIds.png | _instanceIds.png | _color.png
    distance/train/<city>/<id>_distance.exr                           ray distance (m), channel "distance"
    camera/train/<city>/<id>_camera.json
    stderr/train/<city>/<id>_leftImg8bit_stderr.exr                   standard error of each
    stderr/train/<city>/<id>_leftImg8bit_foggy_mor_<m>_stderr.exr       pixel's mean (linear RGB)
    manifest.jsonl

With ``denoise=True`` (``fogsim render --denoise``) also the OIDN-denoised views, beside the raw
ones (which are always kept; denoised images are biased, for viewing and training inputs)::

    leftImg8bit_denoised/train/<city>/<id>_leftImg8bit_denoised.png
    leftImg8bitHDR_denoised/train/<city>/<id>_leftImg8bit_denoised.exr
    leftImg8bit_foggy_denoised/train/<city>/<id>_leftImg8bit_foggy_mor_<m>_denoised.png
    leftImg8bitHDR_foggy_denoised/train/<city>/<id>_leftImg8bit_foggy_mor_<m>_denoised.exr

Each manifest record holds ``rel_stderr`` (per view, the mean relative standard error,
:func:`fogsim.render.render.relative_standard_error`) and ``denoised``.

One task per (scene, lighting); frame seeds come from :func:`fogsim.datasets.seeding.frame_rng`
(the run seed and the frame id), so results do not depend on worker count or order. A re-run
skips frames whose manifest record is ``ok`` with the same parameters and whose outputs exist.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from fogsim import __version__
from fogsim.datasets.engine import run_tasks
from fogsim.datasets.manifest import Manifest, params_hash
from fogsim.datasets.seeding import frame_rng
from fogsim.errors import FogsimInputError
from fogsim.render.media import FOG_KINDS
from fogsim.render.mitsuba_scene import (ALBEDO_LEVELS, DEFAULT_RR_DEPTH, LIGHTINGS, check_albedo_levels,
                                         check_depths, check_size, check_spp)

__all__ = ["SPLIT", "frame_id", "frame_outputs", "mor_str", "process_frame", "run_render_dataset"]

SPLIT = "train"


def mor_str(mor_m: float) -> str:
    """File-name form of a MOR: ``600``, ``62.5``.

    Examples
    --------
    >>> mor_str(600.0), mor_str(62.5)
    ('600', '62.5')
    """
    return f"{mor_m:g}"


def frame_id(scene_index: int, lighting: str) -> str:
    """Cityscapes-style frame id of a (scene, lighting) pair.

    Examples
    --------
    >>> frame_id(3, "night")
    'street_night_000003_000000'
    """
    return f"street_{lighting}_{scene_index:06d}_000000"


def frame_outputs(fid: str, lighting: str, labels: list, *, denoise: bool = False,
                  camera: str | None = None) -> dict[str, str]:
    """Relative output paths of a frame, by role; ``labels`` are the fog media's file-name labels
    (:func:`~fogsim.physics.medium.medium_label`, e.g. ``mor_150``) or MOR values in metres.

    Examples
    --------
    >>> outs = frame_outputs(frame_id(0, "day"), "day", ["mor_150"])
    >>> outs["foggy_png_mor_150"]
    'leftImg8bit_foggy/train/street_day/street_day_000000_000000_leftImg8bit_foggy_mor_150.png'
    >>> outs["distance"]
    'distance/train/street_day/street_day_000000_000000_distance.exr'
    """
    city = f"street_{lighting}"

    def rel(folder: str, suffix: str) -> str:
        return f"{folder}/{SPLIT}/{city}/{fid}_{suffix}"

    out = {"clear_png": rel("leftImg8bit", "leftImg8bit.png"),
           "clear_exr": rel("leftImg8bitHDR", "leftImg8bit.exr"),
           "labels": rel("gtFine", "gtFine_labelIds.png"),
           "instances": rel("gtFine", "gtFine_instanceIds.png"),
           "color": rel("gtFine", "gtFine_color.png"),
           "distance": rel("distance", "distance.exr"),
           "camera": rel("camera", "camera.json"),
           "clear_stderr": rel("stderr", "leftImg8bit_stderr.exr")}
    if camera:
        out["clear_png_camera"] = rel(f"leftImg8bit_camera_{camera}", f"leftImg8bit_camera_{camera}.png")
        out["clear_raw_camera"] = rel(f"raw_camera_{camera}", f"leftImg8bit_camera_{camera}_raw.npy")
        for lab in labels:
            out[f"foggy_png_camera_{lab}"] = rel(f"leftImg8bit_foggy_camera_{camera}",
                                                 f"leftImg8bit_foggy_{lab}_camera_{camera}.png")
            out[f"foggy_raw_camera_{lab}"] = rel(f"raw_camera_{camera}",
                                                 f"leftImg8bit_foggy_{lab}_camera_{camera}_raw.npy")
    if denoise:
        out["clear_png_denoised"] = rel("leftImg8bit_denoised", "leftImg8bit_denoised.png")
        out["clear_exr_denoised"] = rel("leftImg8bitHDR_denoised", "leftImg8bit_denoised.exr")
    for lab in labels:
        lab = lab if isinstance(lab, str) else f"mor_{mor_str(lab)}"
        out[f"foggy_png_{lab}"] = rel("leftImg8bit_foggy", f"leftImg8bit_foggy_{lab}.png")
        out[f"foggy_exr_{lab}"] = rel("leftImg8bitHDR_foggy", f"leftImg8bit_foggy_{lab}.exr")
        out[f"foggy_stderr_{lab}"] = rel("stderr", f"leftImg8bit_foggy_{lab}_stderr.exr")
        if denoise:
            out[f"foggy_png_denoised_{lab}"] = rel("leftImg8bit_foggy_denoised", f"leftImg8bit_foggy_{lab}_denoised.png")
            out[f"foggy_exr_denoised_{lab}"] = rel("leftImg8bitHDR_foggy_denoised", f"leftImg8bit_foggy_{lab}_denoised.exr")
    return out


def frame_fog_medium(kind: str, medium: Any, seed: int, scene_index: int, center_xy_m: Any) -> Any:
    """The fog volume of one fog level of a street: the medium exports itself; the fog-volume box
    and the banks' noise are the renderer's.

    The banks' noise is drawn from a Generator keyed by the run seed and the street only, not by
    the fog level or the lighting: every density of a street (and its day and night frames) sees
    the *same* banks, scaled (``FogField.fog`` carries the level's extinction, the grid is shared),
    so a paired dataset varies the density alone.
    """
    from fogsim.render.media import make_fog_medium

    return make_fog_medium(kind, medium, center_xy_m=center_xy_m,
                           rng=frame_rng(seed, f"scene{int(scene_index):06d}_fog"))


def process_frame(task: dict) -> dict:
    """Render one (scene, lighting) frame: clear and every MOR; write its outputs atomically."""
    from fogsim.io.depth import write_exr_depth
    from fogsim.io.images import write_image, write_npy
    from fogsim.io.atomic import atomic_write_text
    from fogsim.physics.medium import medium_from_dict, medium_label
    from fogsim.render.render import (camera_json, cityscapes_instance_ids, render_view, tonemap,
                                      write_exr_rgb)
    from fogsim.scene import colorize_labels, default_intrinsics, generate_street_scene

    p = task["params"]
    root = Path(task["out"])
    media = [medium_from_dict(m) for m in p["media"]]
    labels = [medium_label(m) for m in media]
    dn = bool(p.get("denoise", False))
    cam_name = p.get("camera")
    outs = frame_outputs(task["frame"], p["lighting"], labels, denoise=dn, camera=cam_name)
    rng = frame_rng(p["seed"], f"scene{p['scene']:06d}")  # the same street for day and night
    scene_seed = int(rng.integers(0, 2**31 - 1))
    render_seed = int(frame_rng(p["seed"], task["frame"]).integers(0, 2**31 - 1))
    scene = generate_street_scene(scene_seed)
    w, h = p["width"], p["height"]
    k = default_intrinsics(w, h)
    from fogsim.render.exposure import resolve_exposure

    night = p["lighting"] == "night"
    kw = dict(width=w, height=h, spp=p["spp"], lighting=p["lighting"], seed=render_seed,
              max_depth=p["max_depth"], variant=p.get("variant"),
              # records older than these keys rendered with roulette from 2 and 16 albedo levels
              rr_depth=p.get("rr_depth", 2), albedo_levels=p.get("albedo_levels", 16),
              threads=task.get("threads", p.get("threads")),  # older tasks had it in params
              denoise=dn)
    timings: dict[str, float] = {}
    rel_se: dict[str, float] = {}
    t0 = time.perf_counter()
    clear = render_view(scene, k, **kw)
    timings["clear"] = round(time.perf_counter() - t0, 3)
    # one exposure for the frame: the clear view's (auto), so fog's darkening / brightening shows
    curve = "reinhard" if night else "clip"
    exposure = resolve_exposure(p["exposure"], clear.radiance_linear, curve)
    tone = {"exposure": exposure, "curve": curve}
    write_exr_rgb(root / outs["clear_exr"], clear.radiance_linear)
    write_image(root / outs["clear_png"], tonemap(clear.radiance_linear, **tone))
    write_exr_rgb(root / outs["clear_stderr"], clear.standard_error)
    rel_se["clear"] = _json_float(clear.mean_relative_standard_error)
    rr_used = {"clear": clear.rr_depth}
    if dn:
        write_exr_rgb(root / outs["clear_exr_denoised"], clear.radiance_denoised)
        write_image(root / outs["clear_png_denoised"], tonemap(clear.radiance_denoised, **tone))
    camera_exposure = None
    if cam_name:  # the frame's camera: one exposure (the clear view's auto exposure) for all views
        from fogsim.camera.camera_model import auto_exposure_s, camera_preset, capture

        cam = camera_preset(cam_name)
        camera_exposure = auto_exposure_s(clear.radiance_linear.astype(np.float32), cam)

        def _capture(radiance, key: str, lab: str) -> None:
            crng = frame_rng(p["seed"], f"{task['frame']}/camera/{lab}")
            res = capture(np.asarray(radiance, np.float32), cam, crng, luminance_scale_cd_m2=1.0,
                          intrinsics=k, exposure_s=camera_exposure[0], iso=camera_exposure[1])
            write_image(root / outs[f"{key}_png_camera" + ("" if key == "clear" else f"_{lab}")],
                        np.clip(np.rint(res.srgb * 255.0), 0, 255).astype(np.uint8))
            write_npy(root / outs[f"{key}_raw_camera" + ("" if key == "clear" else f"_{lab}")],
                      res.raw_normalised.astype(np.float32))

        _capture(clear.radiance_linear, "clear", "clear")
    write_image(root / outs["labels"], clear.label_ids)
    write_image(root / outs["instances"], cityscapes_instance_ids(clear.label_ids, clear.instance_ids))
    write_image(root / outs["color"], colorize_labels(clear.label_ids))
    write_exr_depth(root / outs["distance"], clear.distance_m.astype(np.float32), channel="distance")
    atomic_write_text(root / outs["camera"], json.dumps(camera_json(k, scene.camera, w, h), indent=1))
    cam_xy = scene.camera.position_m[:2]
    for med, lab in zip(media, labels):
        t1 = time.perf_counter()
        medium = frame_fog_medium(_medium_kind(p["fog"]), med, p["seed"], p["scene"], cam_xy)
        foggy = render_view(scene, k, medium=medium, **kw)
        timings[lab] = round(time.perf_counter() - t1, 3)
        write_exr_rgb(root / outs[f"foggy_exr_{lab}"], foggy.radiance_linear)
        write_image(root / outs[f"foggy_png_{lab}"], tonemap(foggy.radiance_linear, **tone))
        write_exr_rgb(root / outs[f"foggy_stderr_{lab}"], foggy.standard_error)
        rel_se[lab] = _json_float(foggy.mean_relative_standard_error)
        rr_used[lab] = foggy.rr_depth
        if cam_name:
            _capture(foggy.radiance_linear, "foggy", lab)
        if dn:
            write_exr_rgb(root / outs[f"foggy_exr_denoised_{lab}"], foggy.radiance_denoised)
            write_image(root / outs[f"foggy_png_denoised_{lab}"], tonemap(foggy.radiance_denoised, **tone))
    timings["total"] = round(time.perf_counter() - t0, 3)
    return {"frame": task["frame"], "status": "ok", "params": p, "params_hash": task["params_hash"],
            "outputs": sorted(outs.values()), "timings_s": timings, "scene_seed": scene_seed,
            "render_seed": render_seed, "variant": clear.variant, "fogsim_version": __version__,
            "rel_stderr": rel_se, "denoised": dn, "exposure": exposure, "rr_depth": rr_used,
            "worker": {"threads": task.get("threads", p.get("threads"))},
            **({"camera": cam_name, "camera_exposure_s": camera_exposure[0],
                "camera_iso": camera_exposure[1]} if cam_name else {})}


def _medium_kind(fog: str) -> str:
    """The :func:`~fogsim.render.media.make_fog_medium` kind of a params ``fog``: a run of fog
    fields records ``"field"`` (each field exports itself, whatever the kind)."""
    return "homogeneous" if fog == "field" else fog


def _check_camera_outside_fog_faces(media: list, fog: str, seed: int, width: int, height: int) -> None:
    """Refuse, before any frame, a fog volume whose surface lies within the path tracer's near
    clip of the generator's camera (what every frame's foggy view would refuse after its clear
    view, e.g. ``--fog height --fog-top 1.5`` at the 1.5 m camera): the volumes of the first
    street's frame (the generator's camera height is the same in every street, and the volumes
    of homogeneous, height and bank fog are centred on the camera)."""
    from fogsim.render.mitsuba_scene import check_camera_clear_of_volume
    from fogsim.scene import default_intrinsics, generate_street_scene

    scene_seed = int(frame_rng(seed, f"scene{0:06d}").integers(0, 2**31 - 1))  # as process_frame
    cam = generate_street_scene(scene_seed).camera.position_m
    k = default_intrinsics(width, height)
    for m in media:
        vol = frame_fog_medium(_medium_kind(fog), m, seed, 0, cam[:2])
        if abs(float(vol.bounds_min_m[2])) < 1e-3 and hasattr(vol, "padded_below"):
            vol = vol.padded_below()  # as export_scene
        check_camera_clear_of_volume(cam, vol, k, width, height)


def _json_float(x: float) -> float | None:
    """A manifest number: rounded, None for NaN (spp 1 has no variance estimate)."""
    return round(float(x), 6) if np.isfinite(x) else None


def run_render_dataset(out: str | os.PathLike[str], *, scenes: int, mors=None, media=None,
                       lightings=("day", "night"), spp: int = 64, width: int = 1024,
                       height: int = 512, seed: int = 0, fog: str = "homogeneous",
                       max_depth: int = -1, exposure: float | str = "auto", variant: str | None = None,
                       workers: int | None = None, engine: str = "local", ray_address: str | None = None,
                       progress: bool = True, denoise: bool = False,
                       camera: str | None = None, rr_depth: int | str | None = DEFAULT_RR_DEPTH,
                       albedo_levels: int | None = ALBEDO_LEVELS) -> dict[str, Any]:
    """Render ``scenes`` streets x ``lightings``, each clear and at every MOR, into ``out``.

    Parameters
    ----------
    out : path
        Output root (Cityscapes-like layout, see the module doc).
    scenes : int
        Number of procedural streets (>= 1).
    media : sequence of FogMedium
        Fog levels: :class:`~fogsim.physics.fog.Fog` (or their ``stated()`` dicts), or
        :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (then ``fog`` is
        ``"height"``). Files are named as each was stated (``mor_150``, ``beta_0.01``).
    mors : sequence of float
        Shorthand: ``[Fog.from_mor(m) for m in mors]`` (default 600, 300, 150 m).
    lightings : sequence of {"day", "night"}
    spp, width, height :
        Samples per pixel and image size.
    seed : int
        Run seed; scene and sampler seeds derive from it and the frame id.
    fog : {"homogeneous", "height", "banks"}
        Fog medium (:mod:`fogsim.render.media`; ground-level MOR for the heterogeneous ones).
        Fog fields (``media`` built from a spec) render with their own shape: the manifest records
        ``"field"``.
    max_depth : int
        Path length limit of the volumetric path tracer; -1 (default): unlimited (unbiased).
    rr_depth : int, "auto" or None
        Path length from which Russian roulette may end paths; ``"auto"`` / None (default): as
        late as each view's fog needs (:func:`~fogsim.render.mitsuba_scene.resolve_rr_depth`;
        the value used per view is in the record's ``rr_depth``). Part of the resume key
        (``"auto"`` or the int).
    albedo_levels : int or None
        None (default): exact albedos; ``N``: snapped to ``N`` sRGB levels (faster in the
        vectorised variants, less exact; :func:`~fogsim.render.mitsuba_scene.export_scene`).
        Part of the resume key.
    exposure : "auto" or float
        Exposure of the display-referred PNGs (radiance is in cd/m^2; night PNGs use the
        Reinhard curve). ``"auto"`` (default): the clear view's
        :func:`~fogsim.render.exposure.auto_exposure`, used for every fog level of the frame
        (fog's darkening and brightening stay visible); recorded as ``exposure`` in the
        manifest record.
    workers, engine, ray_address, progress :
        As :func:`fogsim.datasets.engine.run_tasks`; each of the ``min(workers, frames to do)``
        processes renders with ``cores / min(workers, frames to do)`` threads (one frame left:
        all the cores).
    denoise : bool
        Also write OIDN-denoised views beside the raw ones (``pip install 'fogsim[denoise]'``;
        biased, see :mod:`fogsim.render.denoise`). Part of the resume key.
    camera : str, optional
        Also capture every view with this camera preset (:mod:`fogsim.camera.camera_model`: optics,
        sensor noise, ISP; the clear view's auto exposure for the whole frame, noise seeded per
        frame and view): ``leftImg8bit[_foggy]_camera_<P>/`` PNGs and ``raw_camera_<P>/`` raw
        mosaics (.npy float32). Part of the resume key.

    Returns
    -------
    dict
        ``{"frames", "skipped", "done", "failed", "failures", "seconds", "manifest"}`` like the
        other dataset commands' summaries, plus ``rendered`` (the same number as ``done``) and
        ``out`` (the output root), kept for old callers.
    """
    from fogsim.datasets.cityscapes import value_list
    from fogsim.physics.checks import int_scalar, real_scalar

    scenes = int_scalar(scenes, "scenes", lo=1)  # never a bool or a float
    seed = int_scalar(seed, "seed", lo=0)  # 1.5 or True would silently be seed 1
    max_depth, rr_depth = check_depths(max_depth, rr_depth)  # 2.5 would silently be 2
    albedo_levels = check_albedo_levels(albedo_levels)
    if workers is not None:
        workers = int_scalar(workers, "workers", lo=1)
    from fogsim.physics.fog import Fog
    from fogsim.physics.heterogeneous import ExponentialHeightFog
    from fogsim.physics.medium import medium_from_dict, medium_label

    if mors is not None and media is not None:
        raise FogsimInputError("give the fog once: mors= or media=")
    if media is None:
        mors = [600.0, 300.0, 150.0] if mors is None else \
            [real_scalar(m, "mors", lo=0, lo_open=True, expected="a MOR > 0 m")
             for m in value_list(mors, "mors", "MORs (m)")]
        media = [Fog.from_mor(m) for m in mors]
    media = [medium_from_dict(m) if isinstance(m, dict) else m
             for m in value_list(media, "media", "fog levels", allow_empty=True)]
    if not media:
        raise FogsimInputError("media: expected one or more fog levels")
    for m in media:
        if isinstance(m, ExponentialHeightFog):
            if fog == "homogeneous":
                fog = "height"
            if fog != "height":
                raise FogsimInputError(f"fog={fog!r} with a height fog medium: expected 'height'")
        elif not isinstance(m, Fog) and m.stated().get("type") != "FogFieldSpec":
            raise FogsimInputError(f"media: {type(m).__name__}: expected fogsim.Fog, "
                                   "ExponentialHeightFog or a field built from a spec "
                                   "(fogsim.physics.field_spec.field_from_spec; the workers rebuild it)")
        elif not isinstance(m, Fog) and fog not in ("homogeneous", "field"):  # the manifest would say `fog`
            raise FogsimInputError(f"--fog {fog} with --fog-field (fog={fog!r} with a fog field): "
                                   "the field is rendered with its own 3-D shape, not as "
                                   f"{fog} fog; give one of them")
    lightings = value_list(lightings, "lightings", f"lightings ({', '.join(LIGHTINGS)})", allow_empty=True)
    bad = [x for x in lightings if x not in LIGHTINGS]
    if bad or not lightings:
        raise FogsimInputError(f"lighting={bad or lightings!r}: expected one or more of {', '.join(LIGHTINGS)}")
    fields = [not isinstance(m, (Fog, ExponentialHeightFog)) for m in media]
    if any(fields) and not all(fields):  # one params "fog" for the run: it must say what each is
        raise FogsimInputError("media: fog fields mixed with homogeneous or height fog levels: the "
                               "manifest's fog would not say what was rendered; render them in two runs")
    if all(fields) and fog in ("homogeneous", "field"):
        fog = "field"  # the manifest says what was rendered: each field's own 3-D shape
    elif fog not in FOG_KINDS:
        raise FogsimInputError(f"fog={fog!r}: expected one of {', '.join(FOG_KINDS)}")
    check_size(width, height)
    check_spp(spp)
    from fogsim.render.exposure import resolve_exposure

    exposure = "auto" if isinstance(exposure, str) and resolve_exposure(exposure, [[1.0] * 3]) \
        else resolve_exposure(exposure, None)
    from fogsim.datasets.cityscapes import check_unique_names
    from fogsim.io.atomic import remove_stale_temporaries

    check_unique_names(media, medium_label, "fog (--mor/--beta/--preset)")
    from fogsim.render.media import check_render_extinction

    for m in media:  # a fog too dense for Mitsuba's float32: one error before any frame
        check_render_extinction(m)
    # a fog volume's face at the camera (--fog-top 1.5): one error before any frame, not one per
    # frame after its clear view
    _check_camera_outside_fog_faces(media, fog, seed, int(width), int(height))
    if len(set(lightings)) != len(lightings):
        raise FogsimInputError(f"lighting={lightings!r}: each lighting once")
    from fogsim.datasets.manifest import check_output_root

    root = check_output_root(out)  # before the Mitsuba probe: a bad root is one line, at once
    # Decide the Mitsuba variant once, here: it is part of every frame's resume key and reaches
    # the workers (local processes inherit the environment, Ray workers get it forwarded).
    from fogsim.render._mitsuba import mitsuba_variant

    variant = mitsuba_variant(variant).variant()
    if denoise:
        from fogsim.render.denoise import _pyoidn

        _pyoidn()  # missing denoiser: one error before any frame, not one per frame
    if camera:
        from fogsim.camera.camera_model import camera_preset

        camera = camera_preset(camera).name  # an unknown camera: one error before any frame
    if engine != "ray":  # with Ray the engine creates it once the cluster answered (a refused
        try:  # address leaves no empty folder)
            root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FogsimInputError(f"{root}: cannot create the output folder ({exc.strerror})") from None
    manifest = Manifest(root / "manifest.jsonl")
    done = manifest.load()
    remove_stale_temporaries(root)
    tasks, skipped = [], 0
    for i in range(scenes):
        for light in lightings:
            fid = frame_id(i, light)
            params = {"scene": i, "lighting": light, "media": [m.stated() for m in media], "spp": int(spp), "width": int(width),
                      "height": int(height), "seed": int(seed), "fog": fog, "max_depth": int(max_depth),
                      "exposure": exposure, "variant": variant,
                      "rr_depth": "auto" if rr_depth is None else int(rr_depth),
                      "albedo_levels": albedo_levels}
            if denoise:  # only when set: earlier runs keep their resume keys
                params["denoise"] = True
            if camera:
                params["camera"] = camera
            ph = params_hash(params)
            if Manifest.is_complete(done.get(fid), ph, root):
                skipped += 1
                continue
            # the thread count is not a parameter of the outputs (they are the same whatever it
            # is): it travels beside the params, and is recorded with the worker fields
            tasks.append({"frame": fid, "out": str(root), "params": params, "params_hash": ph})
    # the cores are shared by the frames that run at once: never more than there are frames to do
    # (the last frame of a resumed run gets every core; None: Mitsuba's default, all of them)
    running = min(workers or 1, len(tasks))
    threads = max(1, (os.cpu_count() or 1) // running) if engine == "local" and running > 1 else None
    for t in tasks:
        t["threads"] = threads
    t0 = time.perf_counter()
    recs = run_tasks(process_frame, tasks, workers=workers, engine=engine, ray_address=ray_address,
                     env={"FOGSIM_MITSUBA_VARIANT": variant},
                     progress=progress, desc="render", on_result=manifest.append,
                     output_root=str(root))
    failures = [r for r in recs if r.get("status") != "ok"]
    return {"frames": scenes * len(lightings), "skipped": skipped, "done": len(recs) - len(failures),
            "failed": len(failures),
            "failures": [{"frame": r.get("frame"), "error": r.get("error")} for r in failures],
            "seconds": round(time.perf_counter() - t0, 2), "manifest": str(manifest.path),
            "rendered": len(recs) - len(failures), "out": str(root)}
