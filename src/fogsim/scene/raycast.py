"""Fast ray casting against a :class:`~fogsim.scene.model.StreetScene`, and a camera view from it.

The scene's boxes, spheres and vertical cylinders (plus the raised ground strips, as boxes) are
put in a bounding-volume hierarchy; the ground is the analytic plane ``z = 0``. Traversal and
ray/primitive intersection are ``numba``-compiled loops (``cache=True``), so arbitrary ray
bundles (a camera image, a LiDAR scan) are cast at a few million rays per second per core.

* :func:`cast_rays` -- closest hit of every ray, with the hit surface's label, instance and
  material (the ray caster behind the LiDAR simulation and :func:`fogsim.render.surface_aovs`);
* :func:`render_camera` -- a camera view: primary rays cast here, shadow and occlusion rays
  cast here, colour from :mod:`fogsim.scene.shading` (materials, textures and lighting).

Distances are along unit ray directions (ray distance, not z-depth:
docs/physics.md#z-depth-and-ray-distance).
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
from fogsim.scene.model import (
    Box,
    CameraPose,
    Cylinder,
    Sphere,
    StreetScene,
    _check_view,
    _image_size,
    _real,
)
from fogsim.scene.shading import (
    _MAT,
    _TEX,
    _encode_srgb8,
    _shade_hits,
    _surface_at_hits,
)

#: ``RayHits.primitive_index`` of a ray that hits nothing (sky).
NO_HIT: int = -1
#: ``RayHits.primitive_index`` of a ray that hits the ground plane ``z = 0``.
GROUND_HIT: int = -2

_T_BOX, _T_SPHERE, _T_CYL = 0, 1, 2

__all__ = ["GROUND_HIT", "NO_HIT", "CameraRender", "RayHits", "cast_rays", "default_intrinsics",
           "render_camera"]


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
        (N,) uint8 index into :data:`fogsim.scene.model.MATERIALS` (windows report "glass");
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
        (H, W, 3) float32 linear radiance times :attr:`exposure` (not clipped); with
        ``exposure == 1`` the luminance is in cd/m^2 (docs/rendering.md#light-levels-and-exposure).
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
    exposure : float
        The exposure applied (the auto exposure's value when asked for ``"auto"``).
    """

    rgb_srgb: np.ndarray
    rgb_linear: np.ndarray
    z_depth_m: np.ndarray
    distance_m: np.ndarray
    label_ids: np.ndarray
    instance_ids: np.ndarray
    intrinsics: Intrinsics
    pose: CameraPose
    exposure: float = 1.0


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
    depth: int             # depth of the BVH (root 0): the traversal stack holds depth + 2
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
    nlo, nhi, nleft, ncount, naxis, order, depth = _build_bvh(lo[:n_bvh], hi[:n_bvh])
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
        nlo=nlo, nhi=nhi, nleft=nleft, ncount=ncount, naxis=naxis, order=order, depth=int(depth),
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


#: Deepest level at which a BVH node is split by the surface-area heuristic; deeper nodes are
#: split at the median (object count), so no scene makes the tree deeper than this plus
#: ``log2(n)``, however its primitives are placed (the traversal stack is sized from the depth).
_SAH_MAX_DEPTH = 48
#: SAH costs within this relative margin of the minimum count as a tie; among tied splits a more
#: balanced one is taken (coincident primitives would otherwise peel off one at a time).
_SAH_TIE_RTOL = 1e-9


def _sah_split(lo: np.ndarray, hi: np.ndarray, cent: np.ndarray, ids: np.ndarray
               ) -> tuple[int, np.ndarray, int]:
    """Split axis, ``ids`` sorted along it and the size of the left part, by the surface-area
    heuristic over the sorted centroids of each axis; of tied splits, the most balanced
    (the first one found when equally balanced)."""
    best_cost, ax, srt, mid = np.inf, 0, ids, ids.size // 2
    cnt = np.arange(1, ids.size)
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
        cost = area_l * cnt + area_r * (ids.size - cnt)
        i = int(np.argmin(cost))
        tied = np.flatnonzero(cost <= cost[i] * (1.0 + _SAH_TIE_RTOL))
        if tied.size > 1:  # equal costs (coincident primitives): the more balanced split
            j = int(tied[np.argmin(np.abs(2 * (tied + 1) - ids.size))])
            if abs(2 * (j + 1) - ids.size) < abs(2 * (i + 1) - ids.size):
                i = j
        if cost[i] < best_cost:
            best_cost, ax, srt, mid = float(cost[i]), a, o_a, i + 1
    return ax, srt, mid


def _median_split(cent: np.ndarray, ids: np.ndarray) -> tuple[int, np.ndarray, int]:
    """Object-count median split along the axis of the largest centroid spread."""
    c = cent[ids]
    ax = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
    return ax, ids[np.argsort(c[:, ax], kind="stable")], ids.size // 2


def _build_bvh(lo: np.ndarray, hi: np.ndarray, leaf_size: int = 3):
    """SAH-split BVH over primitive bounds; flat arrays, node 0 is the root, nodes in depth-first
    (pre-)order; the last item is the tree's depth (root 0), which sizes the traversal stack.

    Built with an explicit work list (no Python recursion); nodes deeper than
    :data:`_SAH_MAX_DEPTH` and tied SAH costs fall back to median splits, so the depth is at most
    ``_SAH_MAX_DEPTH + log2(n)``.
    """
    n = lo.shape[0]
    if n == 0:
        e = np.zeros((1, 3))
        return (e + np.inf, e - np.inf, np.zeros((1, 2), np.int64), np.zeros(1, np.int64),
                np.zeros(1, np.int64), np.zeros(0, np.int64), 0)
    cent = 0.5 * (lo + hi)
    nlo: list[Any] = []
    nhi: list[Any] = []
    child: list[list[int]] = []  # internal: [left, right]; leaf: [first, count]
    count: list[int] = []
    axis: list[int] = []
    order: list[int] = []
    max_depth = 0
    todo: list[tuple[np.ndarray, int, int, int]] = [(np.arange(n), -1, 0, 0)]  # ids, parent, side, depth
    while todo:
        ids, parent, side, depth = todo.pop()
        node = len(nlo)
        if parent >= 0:
            child[parent][side] = node
        max_depth = max(max_depth, depth)
        nlo.append(lo[ids].min(axis=0))
        nhi.append(hi[ids].max(axis=0))
        child.append([0, 0])
        count.append(0)
        axis.append(0)
        if ids.size <= leaf_size:
            child[node] = [len(order), int(ids.size)]
            count[node] = int(ids.size)
            order.extend(int(i) for i in ids)
            continue
        if depth < _SAH_MAX_DEPTH:
            ax, srt, mid = _sah_split(lo, hi, cent, ids)
        else:
            ax, srt, mid = _median_split(cent, ids)
        axis[node] = ax
        todo.append((srt[mid:], node, 1, depth + 1))  # the left part is built first (pre-order)
        todo.append((srt[:mid], node, 0, depth + 1))
    return (np.array(nlo, np.float64), np.array(nhi, np.float64), np.array(child, np.int64),
            np.array(count, np.int64), np.array(axis, np.int64), np.array(order, np.int64),
            max_depth)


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
        tn, tf, ax, fax = t0, t1, 0, 0
        t0 = (params[k, 1] - oy) * iy
        t1 = (params[k, 4] - oy) * iy
        if t0 > t1:
            t0, t1 = t1, t0
        if t0 > tn:
            tn, ax = t0, 1
        if t1 < tf:
            tf, fax = t1, 1
        t0 = (params[k, 2] - oz) * iz
        t1 = (params[k, 5] - oz) * iz
        if t0 > t1:
            t0, t1 = t1, t0
        if t0 > tn:
            tn, ax = t0, 2
        if t1 < tf:
            tf, fax = t1, 2
        if tn > tf:
            return _INF, 0.0, 0.0, 0.0
        # the entry face; past t_min (an origin inside the box, or t_min beyond the entry) the
        # exit face, as for spheres and cylinders, with its outward normal
        s = -1.0
        if tn <= tmin:
            tn, ax, s = tf, fax, 1.0
        if tn > tmin and tn < tbest:
            if ax == 0:
                return tn, (s if dx > 0 else -s), 0.0, 0.0
            if ax == 1:
                return tn, 0.0, (s if dy > 0 else -s), 0.0
            return tn, 0.0, 0.0, (s if dz > 0 else -s)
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
           extra, depth, t_out, prim_out, n_out):
    """Closest (or any) hit for every ray. Ground plane z = 0 is prim -2.

    ``depth`` is the BVH's depth: depth-first traversal keeps at most one pending sibling per
    level, so ``depth + 2`` stack entries always suffice."""
    stack = np.empty(depth + 2, np.int64)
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
# public API
# --------------------------------------------------------------------------------------------

def _normalize(d: np.ndarray) -> np.ndarray:
    """Unit rows of (N, 3) directions. C order first: einsum's summation order (hence the last
    bit of a distance) followed the caller's memory layout. Rows whose squared norm would overflow
    or underflow (|d| beyond 1e100 or below 1e-100) are scaled by their largest component first;
    other rows are normalised as they are, bit for bit."""
    d = np.ascontiguousarray(d, dtype=np.float64)
    if not np.isfinite(d).all():
        raise FogsimInputError("directions: expected finite, non-zero ray directions (NaN or inf found)")
    n = np.sqrt(np.einsum("ij,ij->i", d, d))
    odd = ~((n > 1e-100) & (n < 1e100))
    if odd.any():
        m = np.abs(d[odd]).max(axis=1)
        if (m == 0).any():
            raise FogsimInputError(f"directions: {int(np.count_nonzero(m == 0))} zero ray direction(s); "
                                   "expected finite, non-zero ray directions")
        d = d.copy()
        d[odd] /= m[:, None]
        n[odd] = np.sqrt(np.einsum("ij,ij->i", d[odd], d[odd]))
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
           comp.ncount, comp.naxis, comp.order, comp.extra, comp.depth, t, prim, nrm)
    label, inst, alb, mat, spec, emis = _surface_at_hits(comp, o, d, t, prim, nrm, pix_rad)
    return t, prim, nrm, label, inst, alb, mat, spec, emis


def _occluded(comp: _Compiled, o: np.ndarray, d: np.ndarray, t_max: float) -> np.ndarray:
    """Any-hit test of (already unit) rays; returns a bool mask of blocked rays."""
    m = o.shape[0]
    st = np.empty(m)
    sprim = np.empty(m, np.int64)
    snrm = np.zeros((m, 3))
    _trace(np.ascontiguousarray(o), np.ascontiguousarray(d), np.zeros(m),
           np.ascontiguousarray(np.broadcast_to(np.asarray(t_max, np.float64), (m,))),
           True, comp.ptype, comp.params, comp.nlo, comp.nhi, comp.nleft, comp.ncount, comp.naxis,
           comp.order, comp.extra, comp.depth, st, sprim, snrm)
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
        Only hits with ``t_min_m < distance < t_max_m`` count (farther ones give sky). Every
        solid (box, sphere, cylinder) is a closed surface: where ``t_min_m`` lies past a ray's
        entry (or the origin is inside), the ray hits the exit face, with its outward normal.
    pixel_angle_rad : float
        Angular size of a ray's footprint, used to filter procedural textures (``0``: point
        samples). A camera uses about ``1 / fx``.

    Returns
    -------
    RayHits

    Examples
    --------
    A box 10 m ahead on a road; rays forward, down and up from 1 m above the road:

    >>> from fogsim.scene import Box, Ground, GroundStrip, StreetScene, cast_rays
    >>> from fogsim.scene import labels as L
    >>> scene = StreetScene(boxes=(Box((10, -1, 0), (12, 1, 3), L.BUILDING),),
    ...                     ground=Ground(strips=(GroundStrip(-3.5, 3.5, L.ROAD),)))
    >>> hits = cast_rays(scene, (0.0, 0.0, 1.0), [[1, 0, 0], [0, 0, -1], [0, 0, 1]])
    >>> hits.distance_m.tolist()
    [10.0, 1.0, inf]
    >>> hits.label_id.tolist() == [L.BUILDING, L.ROAD, L.SKY]
    True
    >>> hits.primitive_index.tolist()  # box 0, the ground plane (GROUND_HIT), sky (NO_HIT)
    [0, -2, -1]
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

    Examples
    --------
    >>> from fogsim.scene import default_intrinsics
    >>> k = default_intrinsics(2048, 1024)
    >>> round(k.fx, 1), k.cx, k.cy
    (2262.6, 1023.5, 511.5)
    """
    width, height = _image_size(width, height)
    hfov_deg = _real(hfov_deg, "hfov_deg", "a field of view in (0, 179) deg", lambda v: 0 < v < 179)
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return Intrinsics(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0, pixel_origin=0,
                      width=int(width), height=int(height))


def render_camera(scene: StreetScene, intrinsics: Intrinsics | None = None,
                  pose: CameraPose | None = None, *, width: int | None = None,
                  height: int | None = None, shadows: bool = True,
                  ambient_occlusion: bool = True, exposure: float | str = "auto",
                  lighting: str = "day") -> CameraRender:
    """Render a camera view of ``scene`` with depth, labels and instances.

    Parameters
    ----------
    scene : StreetScene
    intrinsics : Intrinsics or None
        Camera model; default :func:`default_intrinsics` for the requested size.
    pose : CameraPose or None
        Default ``scene.camera``.
    width, height : int or None
        Image size in pixels (ints >= 1); None: the intrinsics' calibrated size (1024 x 512
        without one).
    shadows : bool
        Cast shadow rays towards the sun (hard shadows).
    ambient_occlusion : bool
        Darken the sky/ground ambient term where a short ray (2.5 m) along the up-tilted normal
        is blocked (under cars, at the foot of walls).
    exposure : float or "auto"
        Multiplies the linear radiance (cd/m^2) before sRGB encoding; ``"auto"`` (default):
        :func:`fogsim.render.exposure.auto_exposure` of the view (log-average to 0.18, at most
        the 99th-percentile luminance to 1).
    lighting : {"day", "night"}
        ``"day"``: sun and ``scene.sky``; ``"night"``: ``scene.night_sky``, the spot and point
        lights (as :func:`fogsim.render.mitsuba_scene.export_scene` lights the scene).

    Returns
    -------
    CameraRender

    Examples
    --------
    >>> import numpy as np
    >>> from fogsim.scene import generate_street_scene, render_camera
    >>> view = render_camera(generate_street_scene(0), width=64, height=32)
    >>> view.rgb_srgb.shape, view.rgb_srgb.dtype
    ((32, 64, 3), dtype('uint8'))
    >>> bool(np.all(view.distance_m >= view.z_depth_m))  # ray distance >= z-depth; sky: inf
    True
    """
    pose = _check_view(scene, intrinsics, pose)
    calibrated = intrinsics is not None and intrinsics.width is not None and intrinsics.height is not None
    if width is None:
        width = intrinsics.width if calibrated else 1024
    if height is None:
        height = intrinsics.height if calibrated else 512
    width, height = _image_size(width, height)
    if intrinsics is None:
        intrinsics = default_intrinsics(width, height)
    intrinsics.check_shape((height, width), "render size")
    from fogsim.render.exposure import auto_exposure, resolve_exposure

    auto = isinstance(exposure, str)
    exp_value = 1.0 if auto else resolve_exposure(exposure, None)
    if auto:
        resolve_exposure(exposure, np.zeros((1, 3)))  # validates the string
    comp = _compile(scene)
    dirs, factor = pose.pixel_rays(intrinsics, width, height)
    d = np.ascontiguousarray(dirs.reshape(-1, 3))
    n = d.shape[0]
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(pose.position_m, np.float64), (n, 3)))
    pix = 1.0 / math.sqrt(intrinsics.fx * intrinsics.fy)
    t, prim, nrm, label, inst, alb, _mat, spec, emis = _cast(
        comp, o, d, np.zeros(n), np.full(n, np.inf), pix)
    rgb = _shade_hits(scene, o, d, t, prim, nrm, alb, spec, emis,
                      lambda p, u, t_max: _occluded(comp, p, u, t_max),
                      shadows=shadows, ambient_occlusion=ambient_occlusion, exposure=1.0,
                      lighting=lighting)
    if auto:  # the sRGB encoding clips: keep the brightest 1 % (sky) from saturating
        exp_value = auto_exposure(rgb, white_percentile=99.0)
    rgb_lin = (rgb * exp_value).reshape(height, width, 3).astype(np.float32)
    srgb = _encode_srgb8(rgb_lin)
    dist = t.reshape(height, width)
    with np.errstate(invalid="ignore"):
        z = dist / factor
    return CameraRender(rgb_srgb=srgb, rgb_linear=rgb_lin, z_depth_m=z, distance_m=dist,
                        label_ids=label.reshape(height, width), instance_ids=inst.reshape(height, width),
                        intrinsics=intrinsics, pose=pose, exposure=float(exp_value))
