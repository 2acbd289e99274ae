"""Shading of ray hits: what a surface looks like where a ray hits it, and how it is lit.

Two halves, both ``numba``-compiled loops (``cache=True``) over a bundle of hits that
:mod:`fogsim.scene.raycast` found:

* **materials** -- :func:`_surface_at_hits`: label, instance, linear-RGB albedo, material code,
  specular weight and emission at each hit, with the procedural textures (lane markings,
  windows, paving, grass, foliage, bark, asphalt noise) box-filtered by the ray's pixel footprint;
* **lighting** -- :func:`_shade_hits`: a Lambertian sun with hard shadows (shadow rays), the
  sky's irradiance on each normal (the CIE sky of :mod:`fogsim.scene.sky`, the one the path
  tracer's envmap holds, integrated over the hemisphere; a uniform ground of the scene's
  bounce albedo below the horizon) with contact occlusion, sky/Fresnel reflections on glass and
  car paint, emissive surfaces; at night (``lighting="night"``) the night sky and the spot and
  point lights (``I f(theta) cos / d^2``, hard shadows) instead of the sun.

Everything is linear light in photometric units (luminance in cd/m^2,
docs/rendering.md#light-levels-and-exposure); :func:`_encode_srgb8` encodes the result for
display (docs/physics.md#srgb-and-linear-light). Shadow and occlusion rays are asked of the caller
(an ``occluded(points, directions, t_max)`` callable), so this module casts no rays itself.

These are the building blocks of :func:`fogsim.scene.render_camera` and
:func:`fogsim.scene.cast_rays` (private: their signatures follow the ray caster's arrays).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numba
import numpy as np

from fogsim.physics.color import linear_to_srgb
from fogsim.errors import FogsimInputError
from fogsim.scene.model import MATERIALS, TEXTURES, StreetScene, spot_falloff
from fogsim.scene.sky import irradiance_table, lookup_irradiance

if TYPE_CHECKING:
    from fogsim.scene.raycast import _Compiled

#: Texture and material codes of the compiled scene (index in :data:`TEXTURES` / :data:`MATERIALS`).
_TEX = {name: i for i, name in enumerate(TEXTURES)}
_MAT = {name: i for i, name in enumerate(MATERIALS)}

#: Diffuse albedo of the ground seen by the ambient "ground bounce" term.
_GROUND_BOUNCE_ALBEDO = 0.12


# --------------------------------------------------------------------------------------------
# numba kernels: procedural materials and textures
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


# --------------------------------------------------------------------------------------------
# numba kernels: lighting
# --------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _shade(d, nrm, prim, alb, spec, emis, vis, sun_d, sun_e, sky_rgb, amb, out):
    """``sky_rgb``: the sky along the ray (sky pixels) or along the mirror direction (hits);
    ``amb``: irradiance / pi from the sky, the ground and the lamps (per hit)."""
    sx, sy, sz = sun_d[0], sun_d[1], sun_d[2]
    for r in range(d.shape[0]):
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        if prim[r] == -1:
            out[r, 0], out[r, 1], out[r, 2] = sky_rgb[r, 0], sky_rgb[r, 1], sky_rgb[r, 2]
            continue
        nx, ny, nz = nrm[r, 0], nrm[r, 1], nrm[r, 2]
        cosv = nx * dx + ny * dy + nz * dz
        if cosv > 0:  # face the viewer
            nx, ny, nz, cosv = -nx, -ny, -nz, -cosv
        ns = nx * sx + ny * sy + nz * sz
        direct = max(ns, 0.0) * vis[r] / math.pi
        for c in range(3):
            out[r, c] = alb[r, c] * (sun_e[c] * direct + amb[r, c]) + emis[r, c]
        sp = spec[r]
        if sp > 0:
            cosi = -cosv
            fres = sp + (1.0 - sp) * (1.0 - cosi) ** 5
            for c in range(3):
                out[r, c] = out[r, c] * (1.0 - fres) + fres * sky_rgb[r, c]


# --------------------------------------------------------------------------------------------
# array-level entry points
# --------------------------------------------------------------------------------------------

def _surface_at_hits(comp: _Compiled, o: np.ndarray, d: np.ndarray, t: np.ndarray, prim: np.ndarray,
                     nrm: np.ndarray, pix_rad: float):
    """Material attributes of N hits (``prim`` as from the ray caster; -1 sky, -2 ground).

    Returns ``(label uint8, instance int32, albedo (N, 3) float32, material uint8,
    specular float32, emission (N, 3) float32)``.
    """
    n = o.shape[0]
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
    return label, inst, alb, mat, spec, emis


def _shade_hits(scene: StreetScene, o: np.ndarray, d: np.ndarray, t: np.ndarray, prim: np.ndarray,
                nrm: np.ndarray, alb: np.ndarray, spec: np.ndarray, emis: np.ndarray,
                occluded: Callable[[np.ndarray, np.ndarray, float], np.ndarray], *,
                shadows: bool = True, ambient_occlusion: bool = True,
                exposure: float = 1.0, lighting: str = "day") -> np.ndarray:
    """Linear radiance (N, 3) float64 (luminance in cd/m^2) towards the ray origins, times
    ``exposure``.

    ``occluded(points, unit_directions, t_max)`` returns a bool mask of the rays that hit
    something closer than ``t_max`` (a float or one per ray): shadow rays towards the sun or the
    lamps (``shadows``) and short (2.5 m) rays along the up-tilted normal (``ambient_occlusion``).
    """
    if lighting not in ("day", "night"):
        raise FogsimInputError(f"lighting={lighting!r}: expected one of day, night")
    night = lighting == "night"
    n = d.shape[0]
    sun = np.asarray(scene.sun.direction, np.float64)
    sun_e = np.zeros(3) if night else np.asarray(scene.sun.illuminance_lux, np.float64)
    sky = scene.night_sky if night else scene.sky
    vis = np.ones(n)
    ao = np.ones(n)
    hitm = prim != -1
    nf = nrm[hitm]
    flip = np.einsum("ij,ij->i", nf, d[hitm]) > 0
    nf[flip] *= -1.0
    hit_idx = np.flatnonzero(hitm)
    th = t[hit_idx]
    p_off = o[hit_idx] + d[hit_idx] * th[:, None] + nf * (1e-3 + 1e-5 * th)[:, None]
    if shadows and not night:
        lit = nf @ sun > 0
        if lit.any():
            vis[hit_idx[lit][occluded(p_off[lit], np.broadcast_to(sun, (int(lit.sum()), 3)),
                                      np.inf)]] = 0.0
    if ambient_occlusion and hit_idx.size:
        # one short ray along the normal tilted up: contact darkening under cars, in corners
        ad = nf + np.array([0.0, 0.0, 0.6])
        ad /= np.linalg.norm(ad, axis=1, keepdims=True)
        ao[hit_idx[occluded(p_off, ad, 2.5)]] = 0.55
    # ground below the horizon: Lambertian, lit by the sun and the sky (horizontal illuminance)
    ground, table = _ambient(sky, tuple(float(v) for v in sun), tuple(float(v) for v in sun_e))
    sky_rgb = np.zeros((n, 3))
    amb = np.zeros((n, 3))
    sky_rgb[~hitm] = sky.radiance(d[~hitm], sun)
    if hit_idx.size:
        amb[hit_idx] = ao[hit_idx, None] * lookup_irradiance(table, nf) / math.pi
        if night:
            amb[hit_idx] += _lamp_irradiance(scene, p_off, nf, occluded, shadows) / math.pi
        sp = spec[hit_idx] > 0
        if sp.any():
            dd = d[hit_idx[sp]]
            nn = nf[sp]
            rd = dd - 2.0 * np.einsum("ij,ij->i", dd, nn)[:, None] * nn
            refl = np.broadcast_to(ground, rd.shape).copy()
            up = rd[:, 2] > 0
            refl[up] = sky.radiance(rd[up], sun)
            sky_rgb[hit_idx[sp]] = refl
    rgb = np.empty((n, 3))
    _shade(d, nrm, prim, alb, spec, emis, vis, sun, sun_e, sky_rgb, amb, rgb)
    rgb *= exposure
    return rgb


@functools.lru_cache(maxsize=16)
def _ambient(sky, sun: tuple, sun_e: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Ground radiance (3,) below the horizon and the irradiance table
    (:func:`fogsim.scene.sky.irradiance_table`) of a sky, sun direction and sun illuminance."""
    e_h = np.asarray(sun_e) * max(sun[2], 0.0)
    e_sky = irradiance_table(sky, sun, np.zeros(3), n_theta=2, n_phi=1, rows=64)[0, 0]
    ground = _GROUND_BOUNCE_ALBEDO * (e_h + e_sky) / math.pi
    table = irradiance_table(sky, sun, ground, rows=64)
    ground.setflags(write=False)
    table.setflags(write=False)
    return ground, table


def _lamp_irradiance(scene: StreetScene, p: np.ndarray, nf: np.ndarray,
                     occluded: Callable[[np.ndarray, np.ndarray, float], np.ndarray],
                     shadows: bool) -> np.ndarray:
    """Irradiance (M, 3) lux at points ``p`` of normal ``nf`` from the scene's spot and point
    lights: ``I f(theta) max(n . l, 0) / d^2`` (:func:`fogsim.scene.model.spot_falloff`, the
    profile the path tracer's ``spot`` has), with hard shadows."""
    out = np.zeros((p.shape[0], 3))
    lights = [(np.asarray(s.position_m), np.asarray(s.direction), s.cone_half_angle_rad,
               np.asarray(s.intensity_cd)) for s in scene.spot_lights]
    lights += [(np.asarray(q.position_m), None, None, np.asarray(q.intensity_cd))
               for q in scene.point_lights]
    for pos, axis, cone, inten in lights:
        v = pos[None, :] - p
        dist = np.linalg.norm(v, axis=1)
        ldir = v / np.maximum(dist, 1e-9)[:, None]
        cos_s = np.einsum("ij,ij->i", nf, ldir)
        f = np.ones(p.shape[0])
        if axis is not None:
            f = spot_falloff(np.arccos(np.clip(-(ldir @ axis), -1.0, 1.0)), cone)
        w = np.where((cos_s > 0) & (dist > 1e-6), f * cos_s / np.maximum(dist, 1e-9) ** 2, 0.0)
        idx = np.flatnonzero(w > 0)
        if shadows and idx.size:
            blocked = occluded(p[idx], ldir[idx], dist[idx] * (1.0 - 1e-4))
            w[idx[blocked]] = 0.0
        out += w[:, None] * inten[None, :]
    return out


def _encode_srgb8(rgb_linear: np.ndarray) -> np.ndarray:
    """uint8 sRGB code values of linear radiance (clipped to [0, 1], rounded half up)."""
    return np.floor(linear_to_srgb(rgb_linear) * 255.0 + 0.5).astype(np.uint8)
