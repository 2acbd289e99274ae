"""Recovery of known fog: the cases behind ``docs/estimate.md#measured-recovery`` and the tests.

* :func:`street_cases` -- procedural streets (:mod:`fogsim.scene`) fogged by
  :func:`fogsim.image.fog_image` with the Foggy Cityscapes configs (guided filter, DBF), Foggy
  Synscapes (no refinement) and the physical mode;
* :func:`cityscapes_cases` -- the real Cityscapes frame and the reference implementation's foggy
  outputs in ``../shared/data`` (read at run time, never copied; the data's licence);
* :func:`render_cache_cases` -- path-traced clear/foggy pairs of ``scripts/koschmieder_study.py``'s
  cache (``radiance``, ``distance_m``);
* :func:`recovery` -- the estimate of each case, its relative error and whether the 95 % interval
  holds the truth.

``python -m fogsim.estimate.validation [--size 512x256] [--scenes 4]`` prints the tables.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

#: Fog configs of :func:`street_cases`: name -> (fogsim config name, colour space of the model).
CONFIG_SPACES = {"foggy_cityscapes": "srgb", "foggy_cityscapes_dbf": "srgb",
                 "foggy_synscapes": "srgb", "physical": "linear"}
#: Densities of :func:`street_cases` (1/m): MOR 1500, 600, 300, 150, 100, 50 m.
STREET_BETAS = (0.002, 0.005, 0.01, 0.02, 0.03, 0.06)
#: The default location of the Koschmieder study's render cache.
RENDER_CACHE = Path("/tmp/studies/kos_cache")
#: The real Cityscapes frame in ../shared/data.
CITYSCAPES_FRAME = "hamburg_000000_046078"


def street_view(seed: int, size: tuple[int, int] = (512, 256)):
    """A procedural street's camera view (:func:`fogsim.scene.render_camera`, day)."""
    from fogsim.scene import generate_street_scene, render_camera

    return render_camera(generate_street_scene(seed), width=size[0], height=size[1])


def street_cases(seeds: Iterable[int] = (0, 1, 2, 3), betas: Iterable[float] = STREET_BETAS,
                 configs: Iterable[str] = tuple(CONFIG_SPACES), size: tuple[int, int] = (512, 256),
                 views: dict | None = None) -> Iterator[dict]:
    """Fogged streets: dicts with ``name``, ``beta``, ``foggy``, ``clear``, ``distance_m``,
    ``space`` (the distance is the render's ray distance, not the config's convention)."""
    from fogsim.image.pipeline import CONFIGS, ImageGeometry, fog_image
    from fogsim.physics.fog import Fog
    from fogsim.render.render import cityscapes_instance_ids

    for s in seeds:
        v = views[s] if views is not None and s in views else street_view(s, size)
        geo = ImageGeometry.from_depth(v.z_depth_m, v.intrinsics)
        for c in configs:
            cfg = CONFIGS[c]
            kw = {"instance_ids": cityscapes_instance_ids(v.label_ids, v.instance_ids)} \
                if cfg.refine == "dbf" else {}
            for b in betas:
                r = fog_image(v.rgb_srgb, geo, Fog.from_beta(b), cfg, **kw)
                yield {"name": f"street{s}/{c}", "config": c, "scene": s, "beta": float(b),
                       "foggy": r.foggy, "clear": v.rgb_srgb, "distance_m": v.distance_m,
                       "space": CONFIG_SPACES[c]}


def cityscapes_cases(root: str | Path) -> Iterator[dict]:
    """The reference implementation's foggy outputs of the real Cityscapes frame (guided filter
    at beta 0.01 / 0.02, DBF at 0.01) with its stereoscopically completed depth; nothing if the
    folder is absent."""
    from fogsim.camera.geometry import z_depth_to_distance
    from fogsim.io.depth import read_camera_json
    from fogsim.io.images import read_rgb

    f = Path(root) / CITYSCAPES_FRAME
    if not f.is_dir():
        return
    clear = read_rgb(f / f"{CITYSCAPES_FRAME}_leftImg8bit.png")
    k = read_camera_json(f / f"{CITYSCAPES_FRAME}_camera.json")
    z = np.load(f / "reference" / f"{CITYSCAPES_FRAME}_depth_stereoscopic_float64.npz")["depth_map"]
    dist = z_depth_to_distance(z, k, "reference")
    for sub, b in (("stereogf", 0.01), ("stereogf", 0.02), ("stereoDBF", 0.01)):
        p = f / "reference" / f"foggy_{sub}" / f"{CITYSCAPES_FRAME}_leftImg8bit_foggy_beta_{b}.png"
        yield {"name": f"cityscapes/{sub}", "config": sub, "scene": CITYSCAPES_FRAME, "beta": b,
               "foggy": read_rgb(p), "clear": clear, "distance_m": dist, "space": "srgb"}


def render_cache_cases(folder: str | Path = RENDER_CACHE, lighting: str = "day") -> Iterator[dict]:
    """Path-traced pairs of the render cache (``fog_s<i>_<lighting>_mor<M>_<W>x<H>_spp<N>.npz``
    with its ``clear_s<i>_<lighting>_<W>x<H>_spp*.npz``): linear radiance, ray distance."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    pat = re.compile(rf"fog_s(\d+)_{lighting}_mor([\d.]+)_(\d+x\d+)_spp(\d+)\.npz$")
    for p in sorted(folder.glob(f"fog_s*_{lighting}_mor*.npz")):
        m = pat.match(p.name)
        if not m:
            continue
        s, mor, size, _spp = m.groups()
        clears = sorted(folder.glob(f"clear_s{s}_{lighting}_{size}_spp*.npz"))
        if not clears:
            continue
        c, fz = np.load(clears[0]), np.load(p)
        yield {"name": f"render{s}/{lighting}/{size}", "config": f"path-traced {lighting}",
               "scene": int(s), "beta": math.log(20.0) / float(mor), "foggy": fz["radiance"],
               "clear": c["radiance"], "distance_m": c["distance_m"], "space": "linear",
               "camera": lambda s=int(s), size=size: _render_camera(s, size),
               "lights": (lambda s=int(s), size=size: _render_lights(s, size)) if lighting == "night" else None}


def _render_camera(scene: int, size: str) -> tuple[np.ndarray, float]:
    """World ray directions (H, W, 3) and the pixel angle of a render-cache view (the street's
    default camera with ``default_intrinsics``, as scripts/koschmieder_study.py renders it)."""
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = (int(v) for v in size.split("x"))
    k = default_intrinsics(w, h)
    dirs, _ = generate_street_scene(scene).camera.pixel_rays(k, w, h)
    return dirs, 1.0 / k.fx


def _render_lights(scene: int, size: str) -> tuple[list, Any]:
    """The lights of a night render-cache view (the street's lamps and headlights, and its
    emitters for the heads: :func:`fogsim.image.lights.emitter_lights`) and its intrinsics."""
    from fogsim.image.lights import emitter_lights, lights_from_scene
    from fogsim.scene import default_intrinsics, generate_street_scene

    w, h = (int(v) for v in size.split("x"))
    st = generate_street_scene(scene)
    return lights_from_scene(st, st.camera) + emitter_lights(st, st.camera), default_intrinsics(w, h)


def recovery(cases: Iterable[dict], *, with_clear: bool = True, **kw: Any) -> list[dict]:
    """:func:`~fogsim.estimate.estimate_fog` of each case: rows with ``name``, ``beta``,
    ``estimate``, ``error`` (relative), ``covered`` (the 95 % interval holds the truth), ``s``
    (seconds); a case the estimator refuses has ``error`` NaN and its message in ``refused``."""
    from fogsim.errors import FogsimInputError
    from fogsim.estimate.density import estimate_fog

    rows = []
    for c in cases:
        t0 = time.perf_counter()
        row = {k: c[k] for k in ("name", "config", "scene", "beta", "space")}
        try:
            e = estimate_fog(c["foggy"], c["distance_m"], clear=c["clear"] if with_clear else None,
                             space=c["space"], **kw)
            lo, hi = e.beta_ci95
            row.update(estimate=e.beta_per_m, error=e.beta_per_m / c["beta"] - 1.0,
                       covered=bool(lo <= c["beta"] <= hi), ci=(lo, hi), method=e.method)
        except FogsimInputError as exc:
            row.update(estimate=math.nan, error=math.nan, covered=False, refused=str(exc))
        row["s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def directional_recovery(cases: Iterable[dict], *, use_lights: bool = True, **kw: Any) -> list[dict]:
    """:func:`~fogsim.estimate.directional.estimate_fog_directional` of each render-cache case
    (linear, with the clear image and the camera; at night with the scene's lights unless
    ``use_lights`` is False): rows as :func:`recovery` (``covered``: the block-bootstrap 95 %
    interval holds the truth; False with ``ci="none"``)."""
    from fogsim.estimate.directional import estimate_fog_directional

    rows = []
    for c in cases:
        t0 = time.perf_counter()
        dirs, pix = c["camera"]()
        lk = {}
        if use_lights and c.get("lights") is not None:
            lights, k = c["lights"]()
            lk = {"lights": lights, "intrinsics": k}
        e = estimate_fog_directional(c["foggy"], c["distance_m"], c["clear"], dirs, pixel_angle_rad=pix,
                                     **lk, **kw)
        rows.append({k: c[k] for k in ("name", "config", "scene", "beta", "space")} |
                    {"estimate": e.beta_per_m, "error": e.beta_per_m / c["beta"] - 1.0,
                     "covered": bool(e.beta_ci95[0] <= c["beta"] <= e.beta_ci95[1]),
                     "at_bound": e.at_bound, "s": time.perf_counter() - t0})
    return rows


def summarize(rows: list[dict], key: str = "config") -> dict[str, dict]:
    """Per ``key``: n, median and max |error|, mean error, coverage of the intervals."""
    out: dict[str, dict] = {}
    for r in rows:
        out.setdefault(r[key], []).append(r)
    res = {}
    for k, rs in out.items():
        e = np.array([r["error"] for r in rs], float)
        ok = np.isfinite(e)
        res[k] = {"n": len(rs), "refused": int((~ok).sum()),
                  "median_abs": float(np.median(np.abs(e[ok]))) if ok.any() else math.nan,
                  "max_abs": float(np.max(np.abs(e[ok]))) if ok.any() else math.nan,
                  "mean": float(np.mean(e[ok])) if ok.any() else math.nan,
                  "coverage": float(np.mean([r["covered"] for r in rs]))}
    return res


def _table(title: str, rows: list[dict], betas: bool = True) -> str:
    lines = [f"### {title}", "", "| case | " + " | ".join(
        f"beta {b:g}" for b in sorted({r['beta'] for r in rows})) + " |"]
    bs = sorted({r["beta"] for r in rows})
    lines.append("|---|" + "---|" * len(bs))
    by: dict[str, dict] = {}
    for r in rows:
        by.setdefault(r["name"], {})[r["beta"]] = r
    for name, d in by.items():
        cells = []
        for b in bs:
            r = d.get(b)
            if r is None:
                cells.append("")
            elif not math.isfinite(r["error"]):
                cells.append("refused")
            else:
                cells.append(f"{100 * r['error']:+.1f} %" + ("" if r["covered"] else " (ci misses)"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Recovery of known fog by fogsim.estimate")
    ap.add_argument("--size", default="512x256")
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[4] / "shared" / "data"
                                            / "cityscapes"))
    ap.add_argument("--cache", default=str(RENDER_CACHE))
    a = ap.parse_args(argv)
    size = tuple(int(v) for v in a.size.lower().split("x"))
    views = {s: street_view(s, size) for s in range(a.scenes)}
    for with_clear in (True, False):
        tag = "with the clear image" if with_clear else "without the clear image"
        rows = recovery(street_cases(range(a.scenes), size=size, views=views), with_clear=with_clear)
        print(_table(f"Procedural streets {size[0]}x{size[1]}, {tag}", rows))
        for k, v in summarize(rows).items():
            print(f"  {k}: {v}")
        cs = recovery(cityscapes_cases(a.shared), with_clear=with_clear)
        if cs:
            print(_table(f"Real Cityscapes frame (reference outputs), {tag}", cs))
        for light in ("day", "night"):
            pt = recovery(render_cache_cases(a.cache, light), with_clear=with_clear, min_bin_pixels=20)
            if pt:
                print(_table(f"Path-traced ({light}, render cache), {tag}", pt))
                for k, v in summarize(pt).items():
                    print(f"  {k}: {v}")
                if with_clear:
                    runs = [(g, True) for g in (0.87, None)] + ([(0.87, False)] if light == "night" else [])
                    for g, lit in runs:
                        dr = directional_recovery(render_cache_cases(a.cache, light), phase_g=g, use_lights=lit)
                        tag_l = "" if light == "day" else (", with the lights" if lit else ", without the lights")
                        print(_table(f"Path-traced ({light}), estimate_fog_directional, phase_g={g}{tag_l}", dr))
                        for k, v in summarize(dr).items():
                            print(f"  {k}: {v}")
        print()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
