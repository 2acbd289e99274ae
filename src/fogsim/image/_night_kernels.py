"""Numba kernels of the light airlight image (:func:`fogsim.image.night.light_airlight_image`).

The airlight of every light is evaluated exactly (closed form or quadrature,
:mod:`fogsim.physics.point_airlight`) on a coarse grid of pixel rays (every ``stride``-th pixel)
at log-spaced ray lengths, summed over lights, and interpolated per pixel (bilinear in the image,
linear in log distance). Close to each light's direction (angle < ``gamma1``) the airlight is
peaked (~1/gamma) and is evaluated per pixel instead; a smoothstep weight in the angle blends the
two (``docs/night_fog.md#fast-evaluation``). Single-threaded (``parallel=False``).
"""

from __future__ import annotations

import math

import numpy as np

from fogsim._lazy_jit import LazyKernels
from fogsim.physics import point_airlight as _pa

kernels = LazyKernels(globals())
_f_urow = _f_row = _atan = _tan_vhi = _iso_airlight = _quad_segment = _quad_airlight = None  # bound by compile()


def compile_kernels() -> None:
    """Compile the physics kernels, bind them here, then compile these."""
    if kernels.ready:
        return
    _pa.kernels.compile()
    g = globals()
    for name in ("_f_urow", "_f_row", "_atan", "_tan_vhi", "_iso_airlight", "_quad_segment",
                 "_quad_airlight"):
        g[name] = getattr(_pa, name)
    kernels.compile()


@kernels.register(inline="always")
def _smooth_w(gam, g0, g1):  # pragma: no cover - numba
    if gam <= g0:
        return 0.0
    if gam >= g1:
        return 1.0
    t = (gam - g0) / (g1 - g0)
    return t * t * (3.0 - 2.0 * t)


@kernels.register(inline="always")
def _light_at(tab, beta, pos, axis, co, ci, quad, g, k, ox, oy, oz, dvp, min_sin, gx, gw):  # pragma: no cover
    lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
    if quad[k]:
        return _quad_airlight(beta, lx, ly, lz, ox, oy, oz, dvp, axis[k, 0], axis[k, 1], axis[k, 2],
                              co[k], ci[k], g, min_sin, gx, gw)
    dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
    cg = (lx * ox + ly * oy + lz * oz) / dsv
    cg = min(1.0, max(-1.0, cg))
    sg = math.sqrt(max(0.0, 1.0 - cg * cg))
    if sg < min_sin:
        sg = min_sin
        cg = math.copysign(math.sqrt(1.0 - sg * sg), cg)
    return _iso_airlight(tab, beta, dsv, cg, sg, dvp)


@kernels.register()
def coarse_table(tab, beta, fx, fy, cx, cy, po, stride, ny, nx, pos, rgb, axis, co, ci, quad, g,
                 phase_max, dnodes, g0, g1, min_sin, cull, sat_tol, gx_seg, gw_seg, out):  # pragma: no cover
    """out (ny, nx, N+1, 3): sum over lights of w_k * L_k at the coarse rays and the ray lengths
    dnodes (N,) and inf (last).

    Per ray, a first pass over the lights takes each one's sky value (the largest over ray
    lengths; for quadrature lights the closed form times ``phase_max``, an upper bound); a light
    whose bound is below ``cull / K`` of the sum of all in every channel is skipped (the skipped
    sum is below ``cull`` of the ray's sky airlight). A kept point light is evaluated at the
    nodes up to the length past which the rest of its airlight is provably below ``sat_tol`` of
    its sky value; the later nodes get the sky value (added once, prefix-summed).
    """
    nk = pos.shape[0]
    nd = dnodes.size
    nu = tab.shape[0]
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    ld0 = math.log(dnodes[0])
    ilr = 1.0 / math.log(dnodes[1] / dnodes[0])
    bd = beta * dnodes
    dsv = np.empty(nk)
    for k in range(nk):
        dsv[k] = math.sqrt(pos[k, 0] ** 2 + pos[k, 1] ** 2 + pos[k, 2] ** 2)
    cgk = np.empty(nk)
    sgk = np.empty(nk)
    wk = np.empty(nk)
    lk = np.empty(nk)  # w * sky value (or its bound)
    sat = np.zeros((nd + 1, 3))
    thr = cull / max(nk, 1)
    for i in range(ny):
        yv = (i * stride + po - cy) / fy
        for j in range(nx):
            xv = (j * stride + po - cx) / fx
            nrm = math.sqrt(xv * xv + yv * yv + 1.0)
            ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for k in range(nk):  # pass 1: blend weights and sky values
                cg = min(1.0, max(-1.0, (pos[k, 0] * ox + pos[k, 1] * oy + pos[k, 2] * oz) / dsv[k]))
                if cg >= c0:
                    wk[k] = 0.0
                    continue
                w = 1.0 if cg <= c1 else _smooth_w(math.acos(cg), g0, g1)
                sg = max(math.sqrt(max(0.0, 1.0 - cg * cg)), min_sin)
                la = w * _iso_airlight(tab, beta, dsv[k], cg, sg, math.inf)
                if quad[k]:
                    la *= phase_max
                wk[k] = w
                cgk[k] = cg
                sgk[k] = sg
                lk[k] = la
                s0 += la * rgb[k, 0]
                s1 += la * rgb[k, 1]
                s2 += la * rgb[k, 2]
            for k in range(nk):  # pass 2: the kept lights at the nodes
                w = wk[k]
                if w == 0.0:
                    continue
                la = lk[k]
                if la * rgb[k, 0] < thr * s0 and la * rgb[k, 1] < thr * s1 and la * rgb[k, 2] < thr * s2:
                    continue
                cg = cgk[k]
                sg = sgk[k]
                r0, r1, r2 = w * rgb[k, 0], w * rgb[k, 1], w * rgb[k, 2]
                if not quad[k]:
                    tsv = beta * dsv[k]
                    a1 = tsv * sg
                    linf = la / w
                    a0 = beta * beta * math.exp(-tsv * cg) / (2.0 * math.pi * a1)
                    # the rest beyond tan v = tau is int_tau^inf e^{-a1 t}/(1 + t^2) dt <= e^{-a1 tau}/a1:
                    # below sat_tol of the sky value from tau* on, i.e. from D* on
                    lq = -math.log(max(sat_tol * linf / a0 * a1, 1e-300))
                    nstop = nd
                    if lq > 0.0:
                        ts = lq / a1
                        xs = 0.5 * (ts - 1.0 / ts)
                        dstar = (a1 * xs + tsv * cg) / beta
                        if dstar <= dnodes[0]:
                            nstop = 0
                        elif dstar < dnodes[nd - 1]:
                            nstop = min(nd, int(math.ceil((math.log(dstar) - ld0) * ilr)))
                    else:
                        nstop = 0
                    big = a1 > 64.0
                    if big:
                        tlo = sg / (1.0 + cg) if cg > -1.0 else 1e300
                        elo = math.expm1(-a1 * tlo)
                        ia, au = 0, 0.0
                        flo = 0.0
                    else:
                        ia, au = _f_urow(nu, a1)
                        flo = _f_row(tab, ia, au, 0.5 * math.atan2(sg, cg))
                        elo = 0.0
                    for n in range(nstop):
                        x = (bd[n] - tsv * cg) / a1
                        if big:
                            lv = a0 * (elo - math.expm1(-a1 * _tan_vhi(x))) / a1
                        else:
                            lv = a0 * (_f_row(tab, ia, au, 0.7853981633974483 + 0.5 * _atan(x)) - flo)
                        out[i, j, n, 0] += r0 * lv
                        out[i, j, n, 1] += r1 * lv
                        out[i, j, n, 2] += r2 * lv
                    sat[nstop, 0] += r0 * linf
                    sat[nstop, 1] += r1 * linf
                    sat[nstop, 2] += r2 * linf
                else:  # cumulative quadrature over the segments between the ray lengths
                    lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
                    h = dsv[k] * sg
                    pre = beta * math.exp(-beta * dsv[k] * cg) / h
                    xa = -math.atan2(cg, sg)
                    acc = 0.0
                    for n in range(nd + 1):
                        if n == nd:
                            xb = 0.5 * math.pi
                        else:
                            xb = math.atan((dnodes[n] - dsv[k] * cg) / h)
                        if xb > xa:
                            acc += _quad_segment(beta, dsv[k], cg, sg, lx, ly, lz, ox, oy, oz, axis[k, 0],
                                                 axis[k, 1], axis[k, 2], co[k], ci[k], g, xa, xb,
                                                 gx_seg, gw_seg)
                            xa = xb
                        lv = pre * acc
                        out[i, j, n, 0] += r0 * lv
                        out[i, j, n, 1] += r1 * lv
                        out[i, j, n, 2] += r2 * lv
            q0 = 0.0
            q1 = 0.0
            q2 = 0.0
            for n in range(nd + 1):
                q0 += sat[n, 0]
                q1 += sat[n, 1]
                q2 += sat[n, 2]
                sat[n, 0] = 0.0
                sat[n, 1] = 0.0
                sat[n, 2] = 0.0
                out[i, j, n, 0] += q0
                out[i, j, n, 1] += q1
                out[i, j, n, 2] += q2


@kernels.register()
def interpolate(table, stride, dnodes, dist, out):  # pragma: no cover - numba
    """out (H, W, 3) = the coarse table interpolated at every pixel and its ray length (bilinear
    in the image, linear in log D; linear to 0 below the first node, 1/D toward the sky value
    beyond the last)."""
    h, w = dist.shape
    nd = dnodes.size
    d0 = dnodes[0]
    dl = dnodes[nd - 1]
    ld0 = math.log(d0)
    ilr = 1.0 / math.log(dnodes[1] / dnodes[0])
    for r in range(h):
        i = r // stride
        a = (r - i * stride) / stride
        for c in range(w):
            j = c // stride
            b = (c - j * stride) / stride
            d = dist[r, c]
            if d <= 0.0:
                out[r, c, 0] = 0.0
                out[r, c, 1] = 0.0
                out[r, c, 2] = 0.0
                continue
            if d == math.inf:
                n0, n1, f, s0 = nd, nd, 0.0, 1.0
            elif d <= d0:
                n0, n1, f, s0 = 0, 0, 0.0, d / d0
            elif d >= dl:
                n0, n1, f, s0 = nd - 1, nd, 1.0 - dl / d, 1.0
            else:
                x = (math.log(d) - ld0) * ilr
                n0 = min(int(x), nd - 2)
                n1 = n0 + 1
                f = x - n0
                s0 = 1.0
            w00 = (1 - a) * (1 - b)
            w01 = (1 - a) * b
            w10 = a * (1 - b)
            w11 = a * b
            for ch in range(3):
                v0 = (w00 * table[i, j, n0, ch] + w01 * table[i, j + 1, n0, ch]
                      + w10 * table[i + 1, j, n0, ch] + w11 * table[i + 1, j + 1, n0, ch])
                v1 = (w00 * table[i, j, n1, ch] + w01 * table[i, j + 1, n1, ch]
                      + w10 * table[i + 1, j, n1, ch] + w11 * table[i + 1, j + 1, n1, ch])
                out[r, c, ch] = s0 * ((1.0 - f) * v0 + f * v1)


@kernels.register()
def near_field(tab, beta, fx, fy, cx, cy, po, pos, rgb, axis, co, ci, quad, g, boxes, g0, g1, blend,
               min_sin, gx, gw, dist, out):  # pragma: no cover - numba
    """Add (1 - w_k) L_k per pixel inside each light's box (r0, r1, c0, c1); with blend False,
    w_k = 0 everywhere (the exact per-pixel reference over the boxes)."""
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    for k in range(pos.shape[0]):
        lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
        dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
        for r in range(boxes[k, 0], boxes[k, 1]):
            yv = (r + po - cy) / fy
            for c in range(boxes[k, 2], boxes[k, 3]):
                xv = (c + po - cx) / fx
                nrm = math.sqrt(xv * xv + yv * yv + 1.0)
                ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
                wgt = 1.0
                if blend:
                    cg = (lx * ox + ly * oy + lz * oz) / dsv
                    if cg <= c1:
                        continue
                    if cg < c0:
                        wgt = 1.0 - _smooth_w(math.acos(cg), g0, g1)
                la = wgt * _light_at(tab, beta, pos, axis, co, ci, quad, g, k, ox, oy, oz, dist[r, c],
                                     min_sin, gx, gw)
                out[r, c, 0] += rgb[k, 0] * la
                out[r, c, 1] += rgb[k, 1] * la
                out[r, c, 2] += rgb[k, 2] * la


@kernels.register()
def surface_ratio(fx, fy, cx, cy, po, pos, rgb, axis, co, ci, beta, dist, normals, out):  # pragma: no cover
    """out (H, W) = sum_k I_k(psi) cos(theta) e^{-beta d}/d^2 / sum_k I_k(psi) cos(theta)/d^2 at each
    surface point (1 where no light reaches it)."""
    h, w = dist.shape
    nk = pos.shape[0]
    for r in range(h):
        yv = (r + po - cy) / fy
        for c in range(w):
            d = dist[r, c]
            if not (d < math.inf) or d <= 0.0:
                out[r, c] = 1.0
                continue
            xv = (c + po - cx) / fx
            nrm = math.sqrt(xv * xv + yv * yv + 1.0)
            px, py, pz = d * xv / nrm, d * yv / nrm, d / nrm
            nx, ny, nz = normals[r, c, 0], normals[r, c, 1], normals[r, c, 2]
            num = 0.0
            den = 0.0
            for k in range(nk):
                vx, vy, vz = pos[k, 0] - px, pos[k, 1] - py, pos[k, 2] - pz
                dd = vx * vx + vy * vy + vz * vz
                ds = math.sqrt(dd)
                ct = (vx * nx + vy * ny + vz * nz) / ds
                if ct <= 0.0:
                    continue
                iw = rgb[k, 1]
                if co[k] > -1.0:
                    cp = -(vx * axis[k, 0] + vy * axis[k, 1] + vz * axis[k, 2]) / ds
                    iw *= _pa_cone(cp, co[k], ci[k])
                e = iw * ct / dd
                den += e
                num += e * math.exp(-beta * ds)
            out[r, c] = num / den if den > 0.0 else 1.0


@kernels.register(inline="always")
def _pa_cone(cp, co, ci):  # pragma: no cover - numba
    if cp >= ci:
        return 1.0
    if cp <= co:
        return 0.0
    t = (cp - co) / (ci - co)
    return t * t * (3.0 - 2.0 * t)
