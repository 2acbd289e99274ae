"""Fast ray casting and a simple camera renderer for :class:`~fogsim.scene.street.StreetScene`.

The scene's boxes, spheres and vertical cylinders (plus the raised ground strips, as boxes) are
put in a bounding-volume hierarchy; the ground is the analytic plane ``z = 0``. Traversal,
procedural textures and shading are ``numba``-compiled loops (``cache=True``), so arbitrary ray
bundles (a camera image, a LiDAR scan) are cast at a few million rays per second per core.

:func:`render_camera` shades in linear light: a Lambertian sun with hard shadows (shadow rays),
a sky ambient term with a ground bounce, sky/Fresnel reflections on glass and car paint,
emissive lamps, procedural textures (lane markings, windows, paving, foliage, noise) filtered by
the pixel footprint, and an overcast-like sky that is brightest at the horizon.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.color import linear_to_srgb
from fogsim.scene.street import MATERIALS, TEXTURES, Box, CameraPose, Cylinder, Sphere, StreetScene

#: ``RayHits.primitive_index`` of a ray that hits nothing (sky).
NO_HIT: int = -1
#: ``RayHits.primitive_index`` of a ray that hits the ground plane ``z = 0``.
GROUND_HIT: int = -2

_T_BOX, _T_SPHERE, _T_CYL = 0, 1, 2
_TEX = {name: i for i, name in enumerate(TEXTURES)}
_MAT = {name: i for i, name in enumerate(MATERIALS)}


@dataclass(frozen=True)
class RayHits:
    """Closest hits of a ray bundle (N rays).

    Attributes
    ----------
    distance_m : numpy.ndarray
        (N,) float64 distance along the unit ray direction; ``inf`` where nothing is hit (sky).
    label_id : numpy.ndarray
        (N,) uint8 Cityscapes label id; 23 (sky) where nothing is hit.
    instance_id : numpy.ndarray
        (N,) int32 instance id; 0 for stuff and sky.
    albedo : numpy.ndarray
        (N, 3) float32 linear-RGB diffuse reflectance at the hit, procedural texture included
        (0 for sky).
    normal : numpy.ndarray
        (N, 3) float32 unit geometric (outward) surface normal; 0 for sky.
    material : numpy.ndarray
        (N,) uint8 index into :data:`fogsim.scene.street.MATERIALS` (windows report "glass");
        255 for sky.
    primitive_index : numpy.ndarray
        (N,) int32 index into ``scene.primitives()`` (raised ground strips follow as extra
        boxes); :data:`GROUND_HIT` (-2) for the ground plane, :data:`NO_HIT` (-1) for sky.
    emission : numpy.ndarray
        (N, 3) float32 emitted linear radiance of emissive surfaces (0 elsewhere).
    """

    distance_m: np.ndarray
    label_id: np.ndarray
    instance_id: np.ndarray
    albedo: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    primitive_index: np.ndarray
    emission: np.ndarray

    def points_m(self, origins: ArrayLike, directions: ArrayLike) -> np.ndarray:
        """Hit points (N, 3) float64, ``origin + distance * unit direction`` (inf for sky)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = _normalize(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
        with np.errstate(invalid="ignore"):
            p = o + d * self.distance_m[:, None]
        p[~np.isfinite(self.distance_m)] = np.inf
        return p


@dataclass(frozen=True)
class CameraRender:
    """A rendered camera view (H x W).

    Attributes
    ----------
    rgb_srgb : numpy.ndarray
        (H, W, 3) uint8 sRGB-encoded image.
    rgb_linear : numpy.ndarray
        (H, W, 3) float32 linear radiance (exposure applied, not clipped).
    z_depth_m : numpy.ndarray
        (H, W) float64 planar depth along the optical axis; ``inf`` for sky.
    distance_m : numpy.ndarray
        (H, W) float64 camera-to-point ray distance; ``inf`` for sky.
    label_ids : numpy.ndarray
        (H, W) uint8 Cityscapes label ids.
    instance_ids : numpy.ndarray
        (H, W) int32 instance ids (0 for stuff).
    intrinsics : Intrinsics
        The camera the image was rendered with.
    pose : CameraPose
        The camera pose.
    """

    rgb_srgb: np.ndarray
    rgb_linear: np.ndarray
    z_depth_m: np.ndarray
    distance_m: np.ndarray
    label_ids: np.ndarray
    instance_ids: np.ndarray
    intrinsics: Intrinsics
    pose: CameraPose


# --------------------------------------------------------------------------------------------
# scene compilation (flat arrays + BVH), cached per scene object
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Compiled:
    ptype: np.ndarray      # (P,) int64
    params: np.ndarray     # (P, 6) float64
    plabel: np.ndarray     # (P,) uint8
    pinst: np.ndarray      # (P,) int32
    palbedo: np.ndarray    # (P, 3) float64
    pemission: np.ndarray  # (P, 3) float64
    pmat: np.ndarray       # (P,) int64
    ptex: np.ndarray       # (P,) int64
    nlo: np.ndarray        # (M, 3) float64 node bounds
    nhi: np.ndarray
    nleft: np.ndarray      # (M,) int64 child index (internal) or first prim (leaf)
    ncount: np.ndarray     # (M,) int64 0 for internal nodes, prim count for leaves
    naxis: np.ndarray      # (M,) int64 split axis
    order: np.ndarray      # (P,) int64 prim indices in leaf order
    extra: np.ndarray      # prim indices tested for every ray (outside the BVH)
    g_y0: np.ndarray       # ground strips
    g_y1: np.ndarray
    g_label: np.ndarray
    g_albedo: np.ndarray
    g_tex: np.ndarray
    g_default: np.ndarray  # (5,) label, tex, r, g, b
    m_params: np.ndarray   # (K, 7) markings: y, width, dash, gap, r, g, b


_CACHE: dict[int, tuple[Any, _Compiled]] = {}


def _compile(scene: StreetScene) -> _Compiled:
    hit = _CACHE.get(id(scene))
    if hit is not None and hit[0]() is scene:
        return hit[1]
    comp = _compile_uncached(scene)
    key = id(scene)
    _CACHE[key] = (weakref.ref(scene, lambda _r, k=key: _CACHE.pop(k, None)), comp)
    return comp


def _compile_uncached(scene: StreetScene) -> _Compiled:
    if not isinstance(scene, StreetScene):
        raise FogsimInputError(f"scene: expected a fogsim.scene.StreetScene, got {type(scene).__name__}")
    prims: list[Any] = list(scene.primitives())
    g = scene.ground
    for s in g.strips:
        if s.height_m > 0:
            prims.append(Box((g.x_min_m, s.y_min_m, 0.0), (g.x_max_m, s.y_max_m, s.height_m),
                             s.label_id, s.instance_id, s.albedo, s.material, s.texture, s.emission))
    n = len(prims)
    ptype = np.zeros(n, np.int64)
    params = np.zeros((n, 6))
    lo = np.zeros((max(n, 1), 3))
    hi = np.zeros((max(n, 1), 3))
    for i, p in enumerate(prims):
        if isinstance(p, Box):
            ptype[i] = _T_BOX
            params[i] = (*p.min_m, *p.max_m)
            lo[i], hi[i] = p.min_m, p.max_m
        elif isinstance(p, Sphere):
            ptype[i] = _T_SPHERE
            params[i, :4] = (*p.center_m, p.radius_m)
            lo[i] = np.subtract(p.center_m, p.radius_m)
            hi[i] = np.add(p.center_m, p.radius_m)
        elif isinstance(p, Cylinder):
            ptype[i] = _T_CYL
            cx, cy = p.center_xy_m
            params[i, :5] = (cx, cy, p.z_min_m, p.z_max_m, p.radius_m)
            lo[i] = (cx - p.radius_m, cy - p.radius_m, p.z_min_m)
            hi[i] = (cx + p.radius_m, cy + p.radius_m, p.z_max_m)
    # the raised ground strips span the whole street: tested directly, not in the BVH (their
    # huge bounds would make every BVH node overlap every ray)
    n_bvh = len(scene.primitives())
    nlo, nhi, nleft, ncount, naxis, order = _build_bvh(lo[:n_bvh], hi[:n_bvh])
    tex = lambda t: _TEX[t] if t is not None else 0  # noqa: E731
    strips = [s for s in g.strips]
    return _Compiled(
        ptype=ptype, params=params,
        plabel=np.array([p.label_id for p in prims], np.uint8).reshape(n),
        pinst=np.array([p.instance_id for p in prims], np.int32).reshape(n),
        palbedo=np.array([p.albedo for p in prims], np.float64).reshape(n, 3),
        pemission=np.array([p.emission for p in prims], np.float64).reshape(n, 3),
        pmat=np.array([_MAT[p.material] for p in prims], np.int64).reshape(n),
        ptex=np.array([tex(p.texture) for p in prims], np.int64).reshape(n),
        nlo=nlo, nhi=nhi, nleft=nleft, ncount=ncount, naxis=naxis, order=order,
        extra=np.arange(n_bvh, n, dtype=np.int64),
        g_y0=np.array([s.y_min_m for s in strips], np.float64).reshape(-1),
        g_y1=np.array([s.y_max_m for s in strips], np.float64).reshape(-1),
        g_label=np.array([s.label_id for s in strips], np.uint8).reshape(-1),
        g_albedo=np.array([s.albedo for s in strips], np.float64).reshape(-1, 3),
        g_tex=np.array([tex(s.texture) for s in strips], np.int64).reshape(-1),
        g_default=np.array([g.default_label_id, tex(g.default_texture), *g.default_albedo], np.float64),
        m_params=np.array([(m.y_m, m.width_m, m.dash_length_m, m.gap_length_m, *m.albedo)
                           for m in g.markings], np.float64).reshape(-1, 7),
    )


def _build_bvh(lo: np.ndarray, hi: np.ndarray, leaf_size: int = 3):
    """SAH-split BVH over primitive bounds; flat arrays, node 0 is the root."""
    n = lo.shape[0]
    if n == 0:
        e = np.zeros((1, 3))
        return (e + np.inf, e - np.inf, np.zeros((1, 2), np.int64), np.zeros(1, np.int64),
                np.zeros(1, np.int64), np.zeros(0, np.int64))
    cent = 0.5 * (lo + hi)
    nlo: list[Any] = []
    nhi: list[Any] = []
    child: list[list[int]] = []  # internal: [left, right]; leaf: [first, count]
    count: list[int] = []
    axis: list[int] = []
    order: list[int] = []

    def build(ids: np.ndarray) -> int:
        node = len(nlo)
        nlo.append(lo[ids].min(axis=0))
        nhi.append(hi[ids].max(axis=0))
        child.append([0, 0])
        count.append(0)
        axis.append(0)
        if ids.size <= leaf_size:
            child[node] = [len(order), int(ids.size)]
            count[node] = int(ids.size)
            order.extend(int(i) for i in ids)
            return node
        # surface-area heuristic over the sorted centroids of each axis
        best_cost, ax, srt, mid = np.inf, 0, ids, ids.size // 2
        for a in range(3):
            o_a = ids[np.argsort(cent[ids, a], kind="stable")]
            l_lo = np.minimum.accumulate(lo[o_a], axis=0)
            l_hi = np.maximum.accumulate(hi[o_a], axis=0)
            r_lo = np.minimum.accumulate(lo[o_a][::-1], axis=0)[::-1]
            r_hi = np.maximum.accumulate(hi[o_a][::-1], axis=0)[::-1]
            ext_l = l_hi[:-1] - l_lo[:-1]
            ext_r = r_hi[1:] - r_lo[1:]
            area_l = ext_l[:, 0] * ext_l[:, 1] + ext_l[:, 1] * ext_l[:, 2] + ext_l[:, 0] * ext_l[:, 2]
            area_r = ext_r[:, 0] * ext_r[:, 1] + ext_r[:, 1] * ext_r[:, 2] + ext_r[:, 0] * ext_r[:, 2]
            cnt = np.arange(1, ids.size)
            cost = area_l * cnt + area_r * (ids.size - cnt)
            i = int(np.argmin(cost))
            if cost[i] < best_cost:
                best_cost, ax, srt, mid = float(cost[i]), a, o_a, i + 1
        axis[node] = ax
        left = build(srt[:mid])
        right = build(srt[mid:])
        child[node] = [left, right]
        return node

    build(np.arange(n))
    return (np.array(nlo, np.float64), np.array(nhi, np.float64), np.array(child, np.int64),
            np.array(count, np.int64), np.array(axis, np.int64), np.array(order, np.int64))


# --------------------------------------------------------------------------------------------
# numba kernels: intersection
# --------------------------------------------------------------------------------------------

_INF = np.inf


@numba.njit(cache=True, inline="always")
def _inv(d: float) -> float:
    if abs(d) < 1e-300:
        return 1e300
    return 1.0 / d


@numba.njit(cache=True)
def _hit_prim(k, ptype, params, ox, oy, oz, dx, dy, dz, ix, iy, iz, tmin, tbest):
    """Returns (t, nx, ny, nz); t = inf on a miss or if not closer than tbest."""
    tp = ptype[k]
    if tp == 0:  # box
        t0 = (params[k, 0] - ox) * ix
        t1 = (params[k, 3] - ox) * ix
        if t0 > t1:
            t0, t1 = t1, t0
        tn, tf, ax = t0, t1, 0
        t0 = (params[k, 1] - oy) * iy
        t1 = (params[k, 4] - oy) * iy
        if t0 > t1:
            t0, t1 = t1, t0
        if t0 > tn:
            tn, ax = t0, 1
        if t1 < tf:
            tf = t1
        t0 = (params[k, 2] - oz) * iz
        t1 = (params[k, 5] - oz) * iz
        if t0 > t1:
            t0, t1 = t1, t0
        if t0 > tn:
            tn, ax = t0, 2
        if t1 < tf:
            tf = t1
        if tn <= tf and tn > tmin and tn < tbest:
            if ax == 0:
                return tn, (-1.0 if dx > 0 else 1.0), 0.0, 0.0
            if ax == 1:
                return tn, 0.0, (-1.0 if dy > 0 else 1.0), 0.0
            return tn, 0.0, 0.0, (-1.0 if dz > 0 else 1.0)
        return _INF, 0.0, 0.0, 0.0
    if tp == 1:  # sphere
        cx, cy, cz, r = params[k, 0], params[k, 1], params[k, 2], params[k, 3]
        px, py, pz = ox - cx, oy - cy, oz - cz
        b = px * dx + py * dy + pz * dz
        c = px * px + py * py + pz * pz - r * r
        disc = b * b - c
        if disc < 0:
            return _INF, 0.0, 0.0, 0.0
        sq = math.sqrt(disc)
        t = -b - sq
        if t <= tmin:
            t = -b + sq
        if t <= tmin or t >= tbest:
            return _INF, 0.0, 0.0, 0.0
        return t, (px + t * dx) / r, (py + t * dy) / r, (pz + t * dz) / r
    # vertical cylinder
    cx, cy, z0, z1, r = params[k, 0], params[k, 1], params[k, 2], params[k, 3], params[k, 4]
    px, py = ox - cx, oy - cy
    best, bnx, bny, bnz = tbest, 0.0, 0.0, 0.0
    found = False
    a = dx * dx + dy * dy
    if a > 1e-18:
        b = px * dx + py * dy
        c = px * px + py * py - r * r
        disc = b * b - a * c
        if disc >= 0:
            sq = math.sqrt(disc)
            for t in ((-b - sq) / a, (-b + sq) / a):
                if t > tmin and t < best:
                    z = oz + t * dz
                    if z0 <= z <= z1:
                        best, bnx, bny, bnz = t, (px + t * dx) / r, (py + t * dy) / r, 0.0
                        found = True
                        break
    if abs(dz) > 1e-300:
        for zc, sgn in ((z1, 1.0), (z0, -1.0)):
            t = (zc - oz) * iz
            if t > tmin and t < best:
                qx, qy = px + t * dx, py + t * dy
                if qx * qx + qy * qy <= r * r:
                    best, bnx, bny, bnz = t, 0.0, 0.0, sgn
                    found = True
    if found:
        return best, bnx, bny, bnz
    return _INF, 0.0, 0.0, 0.0


@numba.njit(cache=True, inline="always")
def _node_hit(nlo, nhi, j, ox, oy, oz, ix, iy, iz, tmin, tmax):
    t0 = (nlo[j, 0] - ox) * ix
    t1 = (nhi[j, 0] - ox) * ix
    tn = min(t0, t1)
    tf = max(t0, t1)
    t0 = (nlo[j, 1] - oy) * iy
    t1 = (nhi[j, 1] - oy) * iy
    tn = max(tn, min(t0, t1))
    tf = min(tf, max(t0, t1))
    t0 = (nlo[j, 2] - oz) * iz
    t1 = (nhi[j, 2] - oz) * iz
    tn = max(tn, min(t0, t1))
    tf = min(tf, max(t0, t1))
    return tn <= tf and tf > tmin and tn < tmax


@numba.njit(cache=True)
def _trace(o, d, tmin, tmax, any_hit, ptype, params, nlo, nhi, nchild, ncount, naxis, order,
           extra, t_out, prim_out, n_out):
    """Closest (or any) hit for every ray. Ground plane z = 0 is prim -2."""
    stack = np.empty(128, np.int64)
    nn = ncount.shape[0]
    have_prims = order.shape[0] > 0
    for r in range(o.shape[0]):
        ox, oy, oz = o[r, 0], o[r, 1], o[r, 2]
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        ix, iy, iz = _inv(dx), _inv(dy), _inv(dz)
        tlo = tmin[r]
        best = tmax[r]
        bp = -1
        bnx, bny, bnz = 0.0, 0.0, 0.0
        if dz < 0 and oz > 0:
            t = -oz / dz
            if t > tlo and t < best:
                best, bp, bnx, bny, bnz = t, -2, 0.0, 0.0, 1.0
        for q in range(extra.shape[0]):
            k = extra[q]
            t, hx, hy, hz = _hit_prim(k, ptype, params, ox, oy, oz, dx, dy, dz, ix, iy, iz, tlo, best)
            if t < best:
                best, bp, bnx, bny, bnz = t, k, hx, hy, hz
        if any_hit and bp != -1:
            t_out[r] = best
            prim_out[r] = bp
            continue
        if have_prims and nn > 0:
            sp = 0
            stack[0] = 0
            sp = 1
            while sp > 0:
                sp -= 1
                j = stack[sp]
                if not _node_hit(nlo, nhi, j, ox, oy, oz, ix, iy, iz, tlo, best):
                    continue
                cnt = ncount[j]
                if cnt > 0:
                    first = nchild[j, 0]
                    for q in range(first, first + cnt):
                        k = order[q]
                        t, hx, hy, hz = _hit_prim(k, ptype, params, ox, oy, oz, dx, dy, dz,
                                                  ix, iy, iz, tlo, best)
                        if t < best:
                            best, bp, bnx, bny, bnz = t, k, hx, hy, hz
                    if any_hit and bp >= 0:
                        break
                else:
                    left, right = nchild[j, 0], nchild[j, 1]
                    if d[r, naxis[j]] > 0:
                        stack[sp] = right
                        stack[sp + 1] = left
                    else:
                        stack[sp] = left
                        stack[sp + 1] = right
                    sp += 2
        if bp == -1:
            t_out[r] = np.inf
        else:
            t_out[r] = best
        prim_out[r] = bp
        n_out[r, 0] = bnx
        n_out[r, 1] = bny
        n_out[r, 2] = bnz


# --------------------------------------------------------------------------------------------
# numba kernels: procedural textures
# --------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _hash3(ix, iy, iz, seed):
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791) ^ (seed * 2654435761)
    h = h & 0xFFFFFFFF
    h = ((h ^ (h >> 16)) * 0x45D9F3B) & 0xFFFFFFFF
    h = ((h ^ (h >> 16)) * 0x45D9F3B) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / 16777216.0


@numba.njit(cache=True, inline="always")
def _smooth(t):
    return t * t * (3.0 - 2.0 * t)


@numba.njit(cache=True)
def _vnoise(x, y, z, seed):
    """Value noise in [0, 1] with unit cell size."""
    fx, fy, fz = math.floor(x), math.floor(y), math.floor(z)
    ix, iy, iz = np.int64(fx), np.int64(fy), np.int64(fz)
    ux, uy, uz = _smooth(x - fx), _smooth(y - fy), _smooth(z - fz)
    a = _hash3(ix, iy, iz, seed) + ux * (_hash3(ix + 1, iy, iz, seed) - _hash3(ix, iy, iz, seed))
    b = _hash3(ix, iy + 1, iz, seed) + ux * (_hash3(ix + 1, iy + 1, iz, seed) - _hash3(ix, iy + 1, iz, seed))
    c = _hash3(ix, iy, iz + 1, seed) + ux * (_hash3(ix + 1, iy, iz + 1, seed) - _hash3(ix, iy, iz + 1, seed))
    e = _hash3(ix, iy + 1, iz + 1, seed) + ux * (_hash3(ix + 1, iy + 1, iz + 1, seed)
                                                 - _hash3(ix, iy + 1, iz + 1, seed))
    ab = a + uy * (b - a)
    ce = c + uy * (e - c)
    return ab + uz * (ce - ab)


@numba.njit(cache=True)
def _fbm(x, y, z, scale_m, octaves, fp, seed):
    """Zero-mean fractal noise in about [-0.5, 0.5]; octaves finer than the footprint fade out."""
    s = scale_m
    amp = 1.0
    tot = 0.0
    norm = 0.0
    for _o in range(octaves):
        w = min(max(2.0 - 2.0 * fp / s, 0.0), 1.0)
        if w > 0:
            tot += amp * w * (_vnoise(x / s, y / s, z / s, seed + _o) - 0.5)
        norm += amp
        s *= 0.5
        amp *= 0.6
    return tot / norm * 1.6


@numba.njit(cache=True, inline="always")
def _pulse_int(x, period, a, b):
    k = math.floor(x / period)
    r = x - k * period
    return k * (b - a) + min(max(r - a, 0.0), b - a)


@numba.njit(cache=True)
def _pulse(x, fp, period, a, b):
    """Box-filtered (width fp) periodic indicator of [a, b) within each period."""
    if fp < 1e-6:
        r = x - math.floor(x / period) * period
        return 1.0 if (r >= a and r < b) else 0.0
    fp = min(fp, 8.0 * period)
    return (_pulse_int(x + 0.5 * fp, period, a, b) - _pulse_int(x - 0.5 * fp, period, a, b)) / fp


@numba.njit(cache=True, inline="always")
def _stripe(x, fp, a, b):
    if fp < 1e-6:
        return 1.0 if (x >= a and x < b) else 0.0
    return (min(max(x + 0.5 * fp, a), b) - min(max(x - 0.5 * fp, a), b)) / fp


@numba.njit(cache=True)
def _surface(o, d, t, prim, nrm, pix_rad, plabel, pinst, palbedo, pemission, pmat, ptex, params,
             g_y0, g_y1, g_label, g_albedo, g_tex, g_default, m_params,
             label_out, inst_out, alb_out, mat_out, spec_out, emis_out):
    for r in range(t.shape[0]):
        k = prim[r]
        if k == -1:
            label_out[r] = 23
            inst_out[r] = 0
            mat_out[r] = 255
            spec_out[r] = 0.0
            for c in range(3):
                alb_out[r, c] = 0.0
                emis_out[r, c] = 0.0
            continue
        tt = t[r]
        px = o[r, 0] + tt * d[r, 0]
        py = o[r, 1] + tt * d[r, 1]
        pz = o[r, 2] + tt * d[r, 2]
        nx, ny, nz = nrm[r, 0], nrm[r, 1], nrm[r, 2]
        ar, ag, ab = 0.5, 0.5, 0.5
        mat = 0
        tex = 0
        spec = 0.0
        er, eg, eb = 0.0, 0.0, 0.0
        seed = 0
        if k == -2:
            gi = -1
            for s in range(g_y0.shape[0]):
                if py >= g_y0[s] and py < g_y1[s]:
                    gi = s
                    break
            if gi >= 0:
                label_out[r] = g_label[gi]
                ar, ag, ab = g_albedo[gi, 0], g_albedo[gi, 1], g_albedo[gi, 2]
                tex = g_tex[gi]
            else:
                label_out[r] = np.uint8(g_default[0])
                tex = np.int64(g_default[1])
                ar, ag, ab = g_default[2], g_default[3], g_default[4]
            inst_out[r] = 0
            seed = 7
        else:
            label_out[r] = plabel[k]
            inst_out[r] = pinst[k]
            ar, ag, ab = palbedo[k, 0], palbedo[k, 1], palbedo[k, 2]
            er, eg, eb = pemission[k, 0], pemission[k, 1], pemission[k, 2]
            mat = pmat[k]
            tex = ptex[k]
            seed = k + 11
        # pixel footprint along the world axes (exact for axis-aligned planes)
        base = tt * pix_rad
        ndd = abs(nx * d[r, 0] + ny * d[r, 1] + nz * d[r, 2])
        ndd = max(ndd, 0.02)
        fpx = base * math.sqrt(1.0 + (d[r, 0] / ndd) ** 2)
        fpy = base * math.sqrt(1.0 + (d[r, 1] / ndd) ** 2)
        fpz = base * math.sqrt(1.0 + (d[r, 2] / ndd) ** 2)
        fpi = base / ndd
        mult = 1.0
        if tex == 1 or tex == 6:  # asphalt with lane markings
            mult = 1.0 + 0.35 * _fbm(px, py, pz, 1.5, 4, fpi, seed) \
                + 0.25 * _fbm(px * 0.2, py, pz, 6.0, 2, fpi, seed + 5)
            if tex == 1:
                cov_tot = 0.0
                mr, mg, mb = 0.0, 0.0, 0.0
                for m in range(m_params.shape[0]):
                    yc, w, dash, gap = m_params[m, 0], m_params[m, 1], m_params[m, 2], m_params[m, 3]
                    cov = _stripe(py, fpy, yc - 0.5 * w, yc + 0.5 * w)
                    if cov > 0 and dash > 0:
                        cov *= _pulse(px, fpx, dash + gap, 0.0, dash)
                    if cov > 0:
                        cov_tot += cov
                        mr += cov * m_params[m, 4]
                        mg += cov * m_params[m, 5]
                        mb += cov * m_params[m, 6]
                if cov_tot > 0:
                    cov_tot = min(cov_tot, 1.0)
                    wear = 0.85 + 0.3 * _fbm(px, py, 0.0, 0.7, 2, fpi, seed + 3)
                    ar = ar * mult * (1.0 - cov_tot) + mr * wear
                    ag = ag * mult * (1.0 - cov_tot) + mg * wear
                    ab = ab * mult * (1.0 - cov_tot) + mb * wear
                    mult = 1.0
        elif tex == 2:  # facade with windows (vertical faces only)
            mult = 1.0 + 0.12 * _fbm(px, py, pz, 2.0, 3, fpi, seed)
            if abs(nz) < 0.5:
                h = px if abs(ny) > abs(nx) else py
                fph = fpx if abs(ny) > abs(nx) else fpy
                r1 = _hash3(k, 1, 0, 3)
                r2 = _hash3(k, 2, 0, 3)
                r3 = _hash3(k, 3, 0, 3)
                r4 = _hash3(k, 4, 0, 3)
                top = params[k, 5]
                if plabel[k] == 28:  # bus: one band of windows
                    z_lo, z_hi = params[k, 2] + 1.0, top - 0.45
                    period, ww, fl, wh = 1.8 + 0.6 * r1, 1.5 + 0.4 * r1, 10.0, z_hi - z_lo
                    wz0 = z_lo
                    cov = _pulse(h, fph, period, 0.0, ww) * _stripe(pz, fpz, z_lo, z_hi)
                else:
                    fl = 3.0 + 0.7 * r1
                    period = 2.2 + 1.6 * r2
                    ww = period * (0.35 + 0.3 * r3)
                    wh = fl * (0.4 + 0.22 * r4)
                    wz0 = fl * 0.3
                    gfl = fl * 1.25  # ground floor: tall shop windows
                    off = r3 * period
                    cov = 0.0
                    if pz > gfl:
                        cov = _pulse(h + off, fph, period, 0.0, ww) * \
                            _pulse(pz - gfl, fpz, fl, wz0, wz0 + wh) * _stripe(pz, fpz, gfl, top - 0.6)
                    elif r4 > 0.35:
                        cov = _pulse(h + off, fph, 2.0 * period, 0.4, 2.0 * period - 0.4) * \
                            _stripe(pz, fpz, 0.5, gfl - 0.6)
                    # dirtier towards the ground
                    mult *= 0.8 + 0.2 * min(pz / 2.5, 1.0)
                if cov > 0:
                    cell = _hash3(np.int64(math.floor((h + 1000.0) / period)),
                                  np.int64(math.floor(pz / fl)), k, 5)
                    wv = 0.03 + 0.14 * cell * cell
                    ar = ar * mult * (1.0 - cov) + cov * wv * 0.95
                    ag = ag * mult * (1.0 - cov) + cov * wv
                    ab = ab * mult * (1.0 - cov) + cov * wv * 1.08
                    mult = 1.0
                    spec = 0.12 * cov
                    if cov > 0.5:
                        mat = 2
        elif tex == 3:  # paving stones
            if abs(nz) < 0.5:
                mult = 1.25 + 0.1 * _fbm(px, py, pz, 0.5, 2, fpi, seed)  # kerb stone
            else:
                tile = _hash3(np.int64(math.floor(px / 0.6)), np.int64(math.floor(py / 0.6)), 0, seed)
                joint = 1.0 - (1.0 - _pulse(px, fpx, 0.6, 0.0, 0.57)) - (1.0 - _pulse(py, fpy, 0.6, 0.0, 0.57))
                tw = min(max(1.5 - 1.5 * max(fpx, fpy) / 0.6, 0.0), 1.0)
                mult = (1.0 + tw * 0.16 * (tile - 0.5)) * (0.65 + 0.35 * joint) \
                    + 0.2 * _fbm(px, py, pz, 3.0, 3, fpi, seed)
        elif tex == 4:  # grass / terrain
            mult = 1.0 + 0.5 * _fbm(px, py, pz, 1.2, 4, fpi, seed) + 0.3 * _fbm(px, py, pz, 8.0, 2, fpi, seed + 9)
        elif tex == 5:  # foliage
            mult = 1.0 + 0.8 * _fbm(px, py, pz, 0.6, 3, fpi, seed)
        elif tex == 7:  # bark
            mult = 1.0 + 0.5 * _fbm(px * 4.0, py * 4.0, pz * 0.5, 0.5, 2, fpi, seed)
        else:
            mult = 1.0 + 0.06 * _fbm(px, py, pz, 1.0, 2, fpi, seed)
        mult = max(mult, 0.1)
        alb_out[r, 0] = min(ar * mult, 1.0)
        alb_out[r, 1] = min(ag * mult, 1.0)
        alb_out[r, 2] = min(ab * mult, 1.0)
        mat_out[r] = mat
        if mat == 1:
            spec = 0.06
        elif mat == 2 and spec == 0.0:
            spec = 0.06
        spec_out[r] = spec
        emis_out[r, 0] = er
        emis_out[r, 1] = eg
        emis_out[r, 2] = eb


@numba.njit(cache=True, inline="always")
def _sky(dz, hor0, hor1, hor2, zen0, zen1, zen2):
    e = max(dz, 0.0)
    w = (1.0 - e) ** 3
    return zen0 + (hor0 - zen0) * w, zen1 + (hor1 - zen1) * w, zen2 + (hor2 - zen2) * w


@numba.njit(cache=True)
def _shade(d, nrm, prim, alb, spec, emis, vis, ao, sun_d, sun_e, hor, zen, ground_alb, out):
    sx, sy, sz = sun_d[0], sun_d[1], sun_d[2]
    avg0 = 0.5 * (hor[0] + zen[0])
    avg1 = 0.5 * (hor[1] + zen[1])
    avg2 = 0.5 * (hor[2] + zen[2])
    bounce = ground_alb * (max(sz, 0.0) / math.pi)
    for r in range(d.shape[0]):
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        if prim[r] == -1:
            s0, s1, s2 = _sky(dz, hor[0], hor[1], hor[2], zen[0], zen[1], zen[2])
            out[r, 0], out[r, 1], out[r, 2] = s0, s1, s2
            continue
        nx, ny, nz = nrm[r, 0], nrm[r, 1], nrm[r, 2]
        cosv = nx * dx + ny * dy + nz * dz
        if cosv > 0:  # face the viewer
            nx, ny, nz, cosv = -nx, -ny, -nz, -cosv
        ns = nx * sx + ny * sy + nz * sz
        direct = max(ns, 0.0) * vis[r] / math.pi
        up = 0.5 + 0.5 * nz
        dn = 1.0 - up
        for c in range(3):
            avg = (avg0, avg1, avg2)[c]
            amb = ao[r] * (avg * (0.25 + 0.75 * up) * up + dn * (bounce * sun_e[c] + ground_alb * avg))
            out[r, c] = alb[r, c] * (sun_e[c] * direct + amb) + emis[r, c]
        sp = spec[r]
        if sp > 0:
            cosi = -cosv
            fres = sp + (1.0 - sp) * (1.0 - cosi) ** 5
            rz = dz + 2.0 * cosi * nz
            if rz > 0:
                s0, s1, s2 = _sky(rz, hor[0], hor[1], hor[2], zen[0], zen[1], zen[2])
            else:
                s0, s1, s2 = 0.25 * avg0, 0.25 * avg1, 0.25 * avg2
            out[r, 0] = out[r, 0] * (1.0 - fres) + fres * s0
            out[r, 1] = out[r, 1] * (1.0 - fres) + fres * s1
            out[r, 2] = out[r, 2] * (1.0 - fres) + fres * s2


# --------------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------------

def _normalize(d: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("ij,ij->i", d, d))
    if (n == 0).any() or not np.isfinite(n).all():
        raise FogsimInputError("directions: expected finite, non-zero ray directions")
    return d / n[:, None]


def _rays(origins: ArrayLike, directions: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise FogsimInputError(f"directions: expected an (N, 3) array, got shape {d.shape}")
    if o.shape == (3,):
        o = np.broadcast_to(o, d.shape)
    if o.shape != d.shape:
        raise FogsimInputError(f"origins: expected shape (N, 3) or (3,) matching directions "
                               f"{d.shape}, got {o.shape}")
    if not np.isfinite(o).all():
        raise FogsimInputError("origins: expected finite ray origins")
    return np.ascontiguousarray(o), np.ascontiguousarray(_normalize(d))


def _cast(comp: _Compiled, o: np.ndarray, d: np.ndarray, tmin: np.ndarray, tmax: np.ndarray,
          pix_rad: float):
    n = o.shape[0]
    t = np.empty(n)
    prim = np.empty(n, np.int64)
    nrm = np.zeros((n, 3))
    _trace(o, d, tmin, tmax, False, comp.ptype, comp.params, comp.nlo, comp.nhi, comp.nleft,
           comp.ncount, comp.naxis, comp.order, comp.extra, t, prim, nrm)
    label = np.empty(n, np.uint8)
    inst = np.empty(n, np.int32)
    alb = np.empty((n, 3), np.float32)
    mat = np.empty(n, np.uint8)
    spec = np.empty(n, np.float32)
    emis = np.empty((n, 3), np.float32)
    _surface(o, d, t, prim, nrm, float(pix_rad), comp.plabel, comp.pinst, comp.palbedo,
             comp.pemission, comp.pmat, comp.ptex, comp.params, comp.g_y0, comp.g_y1,
             comp.g_label, comp.g_albedo, comp.g_tex, comp.g_default, comp.m_params,
             label, inst, alb, mat, spec, emis)
    return t, prim, nrm, label, inst, alb, mat, spec, emis


def _occluded(comp: _Compiled, o: np.ndarray, d: np.ndarray, t_max: float) -> np.ndarray:
    """Any-hit test of (already unit) rays; returns a bool mask of blocked rays."""
    m = o.shape[0]
    st = np.empty(m)
    sprim = np.empty(m, np.int64)
    snrm = np.zeros((m, 3))
    _trace(np.ascontiguousarray(o), np.ascontiguousarray(d), np.zeros(m), np.full(m, float(t_max)),
           True, comp.ptype, comp.params, comp.nlo, comp.nhi, comp.nleft, comp.ncount, comp.naxis,
           comp.order, comp.extra, st, sprim, snrm)
    return sprim != -1


def cast_rays(scene: StreetScene, origins: ArrayLike, directions: ArrayLike, *,
              t_min_m: float = 0.0, t_max_m: float = math.inf,
              pixel_angle_rad: float = 0.0) -> RayHits:
    """Closest hit of every ray in the scene.

    Parameters
    ----------
    scene : StreetScene
        The scene (compiled into a BVH on first use and cached while the object lives).
    origins : array_like, (N, 3) or (3,)
        Ray origins in world metres.
    directions : array_like, (N, 3)
        Ray directions (normalised internally; distances are in metres).
    t_min_m, t_max_m : float
        Only hits with ``t_min_m < distance < t_max_m`` count (farther ones give sky).
    pixel_angle_rad : float
        Angular size of a ray's footprint, used to filter procedural textures (``0``: point
        samples). A camera uses about ``1 / fx``.

    Returns
    -------
    RayHits
    """
    if not (t_min_m >= 0 and t_max_m > t_min_m):
        raise FogsimInputError(f"t_min_m={t_min_m!r}, t_max_m={t_max_m!r}: expected 0 <= t_min_m < t_max_m")
    if not (math.isfinite(pixel_angle_rad) and pixel_angle_rad >= 0):
        raise FogsimInputError(f"pixel_angle_rad={pixel_angle_rad!r}: expected >= 0")
    comp = _compile(scene)
    o, d = _rays(origins, directions)
    n = o.shape[0]
    t, prim, nrm, label, inst, alb, mat, _spec, emis = _cast(
        comp, o, d, np.full(n, float(t_min_m)), np.full(n, float(t_max_m)), pixel_angle_rad)
    return RayHits(distance_m=t, label_id=label, instance_id=inst, albedo=alb,
                   normal=nrm.astype(np.float32), material=mat, primitive_index=prim.astype(np.int32),
                   emission=emis)


def default_intrinsics(width: int = 2048, height: int = 1024, hfov_deg: float = 48.7) -> Intrinsics:
    """A Cityscapes-like pinhole camera for a ``width`` x ``height`` image.

    Cityscapes (2048 x 1024) has fx ~= 2262 px, a horizontal field of view of about 48.7 deg;
    ``fx = fy = (width / 2) / tan(hfov / 2)`` and the principal point is the image centre
    (``pixel_origin=0``: ``cx = (width - 1) / 2``).
    """
    if not (isinstance(width, (int, np.integer)) and isinstance(height, (int, np.integer))
            and width > 0 and height > 0):
        raise FogsimInputError(f"width={width!r}, height={height!r}: expected image sizes > 0 px")
    if not (0 < hfov_deg < 179):
        raise FogsimInputError(f"hfov_deg={hfov_deg!r}: expected a field of view in (0, 179) deg")
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return Intrinsics(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0, pixel_origin=0,
                      width=int(width), height=int(height))


def render_camera(scene: StreetScene, intrinsics: Intrinsics | None = None,
                  pose: CameraPose | None = None, *, width: int | None = None,
                  height: int | None = None, shadows: bool = True,
                  ambient_occlusion: bool = True, exposure: float = 1.0) -> CameraRender:
    """Render a camera view of ``scene`` with depth, labels and instances.

    Parameters
    ----------
    scene : StreetScene
    intrinsics : Intrinsics or None
        Camera model; default :func:`default_intrinsics` for the requested size.
    pose : CameraPose or None
        Default ``scene.camera``.
    width, height : int or None
        Image size in pixels; default the intrinsics' calibrated size (1024 x 512 without one).
    shadows : bool
        Cast shadow rays towards the sun (hard shadows).
    ambient_occlusion : bool
        Darken the sky/ground ambient term where a short ray (2.5 m) along the up-tilted normal
        is blocked (under cars, at the foot of walls).
    exposure : float
        Multiplies the linear radiance before sRGB encoding.

    Returns
    -------
    CameraRender
    """
    if width is None or height is None:
        if intrinsics is not None and intrinsics.width is not None and intrinsics.height is not None:
            width, height = width or intrinsics.width, height or intrinsics.height
        else:
            width, height = width or 1024, height or 512
    if intrinsics is None:
        intrinsics = default_intrinsics(width, height)
    intrinsics.check_shape((height, width), "render size")
    if not (math.isfinite(exposure) and exposure > 0):
        raise FogsimInputError(f"exposure={exposure!r}: expected > 0")
    pose = scene.camera if pose is None else pose
    comp = _compile(scene)
    dirs, factor = pose.pixel_rays(intrinsics, width, height)
    d = np.ascontiguousarray(dirs.reshape(-1, 3))
    n = d.shape[0]
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(pose.position_m, np.float64), (n, 3)))
    pix = 1.0 / math.sqrt(intrinsics.fx * intrinsics.fy)
    t, prim, nrm, label, inst, alb, _mat, spec, emis = _cast(
        comp, o, d, np.zeros(n), np.full(n, np.inf), pix)

    sun = np.asarray(scene.sun.direction, np.float64)
    vis = np.ones(n)
    ao = np.ones(n)
    hitm = prim != -1
    nf = nrm[hitm]
    flip = np.einsum("ij,ij->i", nf, d[hitm]) > 0
    nf[flip] *= -1.0
    hit_idx = np.flatnonzero(hitm)
    th = t[hit_idx]
    p_off = o[hit_idx] + d[hit_idx] * th[:, None] + nf * (1e-3 + 1e-5 * th)[:, None]
    if shadows:
        lit = nf @ sun > 0
        if lit.any():
            vis[hit_idx[lit][_occluded(comp, p_off[lit], np.broadcast_to(sun, (int(lit.sum()), 3)),
                                       np.inf)]] = 0.0
    if ambient_occlusion and hit_idx.size:
        # one short ray along the normal tilted up: contact darkening under cars, in corners
        ad = nf + np.array([0.0, 0.0, 0.6])
        ad /= np.linalg.norm(ad, axis=1, keepdims=True)
        ao[hit_idx[_occluded(comp, p_off, ad, 2.5)]] = 0.55
    rgb = np.empty((n, 3))
    _shade(d, nrm, prim, alb, spec, emis, vis, ao, sun, np.asarray(scene.sun.irradiance_w_m2, np.float64),
           np.asarray(scene.sky_horizon_rgb, np.float64), np.asarray(scene.sky_zenith_rgb, np.float64),
           0.12, rgb)
    rgb *= exposure
    rgb_lin = rgb.reshape(height, width, 3).astype(np.float32)
    srgb = np.floor(linear_to_srgb(rgb_lin) * 255.0 + 0.5).astype(np.uint8)
    dist = t.reshape(height, width)
    with np.errstate(invalid="ignore"):
        z = dist / factor
    return CameraRender(rgb_srgb=srgb, rgb_linear=rgb_lin, z_depth_m=z, distance_m=dist,
                        label_ids=label.reshape(height, width), instance_ids=inst.reshape(height, width),
                        intrinsics=intrinsics, pose=pose)
