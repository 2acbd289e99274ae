"""Numba kernels of the night model (:mod:`fogsim.image.night`): the light airlight image
(:func:`fogsim.image.night.light_airlight_image`), the glow and halo splat, the lights' heads,
the blur blend and the 8-bit encoder.

The airlight of every light is evaluated exactly (closed form or quadrature,
:mod:`fogsim.physics.point_airlight`) on a coarse grid of pixel rays (every ``stride``-th pixel)
at log-spaced ray lengths (only those the pixels around each ray read), summed over lights
(lights below a bounded relative threshold culled), and interpolated per pixel (bicubic in the
image, monotone cubic in log distance). Close to each light's direction (angle < ``g1``) the
airlight is peaked (~1/gamma) and is evaluated per pixel instead; a smoothstep weight blends the
two (``docs/night_fog.md#fast-evaluation``). Where a spot's cone weight changes across a cell's
interpolation stencil (its silhouette or footprint, :func:`edge_flags`), that spot is evaluated
per pixel in the cell and its share taken out of the table (:func:`edge_cells`).
Single-threaded (``parallel=False``).
"""

from __future__ import annotations

import math

import numpy as np

from fogsim._lazy_jit import LazyKernels
from fogsim.image import _fused
from fogsim.physics import point_airlight as _pa

# these kernels inline point_airlight's and _fused's: numba's cache must know (see _lazy_jit)
kernels = LazyKernels(globals(), depends_on=(_pa, _fused))
_f_urow = _t_row = _atan = _tan_vhi = _table_airlight = _point_airlight = _ray_airlight = None  # bound by compile()
_quad_piece = _cone_pieces = _ray_geometry = _phase_bound = _gl_pick = _piece_table = _table_holds = None
_behind_cancels = None
_encode_linear = None
_BOUND = ("_f_urow", "_t_row", "_atan", "_tan_vhi", "_table_airlight", "_point_airlight", "_ray_airlight",
          "_quad_piece", "_cone_pieces", "_ray_geometry", "_phase_bound", "_gl_pick", "_piece_table",
          "_table_holds", "_behind_cancels")
_BEHIND_ZERO = _pa.BEHIND_ZERO  # ... and beyond this, no airlight


def compile_kernels() -> None:
    """Compile the physics kernels, bind them here, then compile these."""
    if kernels.ready:
        return
    _pa.kernels.compile()
    g = globals()
    for name in _BOUND:
        g[name] = getattr(_pa, name)
    g["_encode_linear"] = _fused._encode_linear
    kernels.compile()


@kernels.register(inline="always")
def _smooth_w(cg, t0, t1):  # pragma: no cover - numba
    """Blend weight of the coarse table at a ray with cos(gamma) = cg from a light: a smoothstep
    in 2 tan(gamma / 2) (~gamma; no inverse cosine) from 0 at t0 = 2 tan(g0 / 2) to 1 at
    t1 = 2 tan(g1 / 2)."""
    t = (2.0 * math.sqrt(max(0.0, 1.0 - cg * cg)) / (1.0 + cg) - t0) / (t1 - t0)
    t = min(1.0, max(0.0, t))
    return t * t * (3.0 - 2.0 * t)


@kernels.register(inline="always")
def _node_weight(lx, ly, lz, dsv, ox, oy, oz, c0, c1, t0, t1, min_sin):  # pragma: no cover - numba
    """(w, cos gamma, sin gamma) of the light at l (distance dsv) on the coarse ray o: the table's
    blend weight w (0 within g0 of the light's direction, cos gamma >= c0; 1 beyond g1; the
    smoothstep :func:`_smooth_w` between) and sin gamma at least ``min_sin``."""
    cg = min(1.0, max(-1.0, (lx * ox + ly * oy + lz * oz) / dsv))
    if cg >= c0:
        return 0.0, cg, 0.0
    w = 1.0 if cg <= c1 else _smooth_w(cg, t0, t1)
    return w, cg, max(math.sqrt(max(0.0, 1.0 - cg * cg)), min_sin)


@kernels.register(inline="always")
def _spot_nodes(tab, sq, beta, g, pos, axis, co, ci, k, dsv, cg, sg, ox, oy, oz, pcs, m, dnodes, n_a, n_b,
                glx, glw, lad, dens, nmin, done, cum, lv):  # pragma: no cover - numba
    """Spot k's airlight per unit intensity and albedo along the coarse ray o at the ray lengths
    dnodes[n], n_a <= n < n_b, and at the sky (lv[N]), piece by piece over its m pieces ``pcs``
    (:func:`_cone_pieces`): weight-1 pieces from the table, the soft edge by cumulative
    Gauss-Legendre quadrature between consecutive lengths (``dens`` nodes per rad of xi', at
    least nmin; :func:`_gl_pick`). The one spot evaluation of :func:`coarse_table` and
    :func:`edge_cells`."""
    nd = dnodes.size
    tsv = beta * dsv
    a1 = tsv * sg
    a0 = beta * beta * math.exp(-tsv * cg) / (2.0 * math.pi * a1)
    h = dsv * sg
    pre = 2.0 * math.pi * a0  # beta e^{-T cos gamma} / h
    tabok = _table_holds(g, beta, dsv, cg, sg)
    ia, au = _f_urow(tab.shape[0], min(a1, 64.0))
    for p in range(m):
        done[p] = pcs[p, 0]
        cum[p] = 0.0
    for st in range(n_b - n_a + 1):
        n = n_a + st if st < n_b - n_a else nd
        xn = 0.5 * math.pi if n == nd else math.atan((dnodes[n] - dsv * cg) / h)
        vt = 0.0
        vq = 0.0
        for p in range(m):
            pa = pcs[p, 0]
            if pa >= xn:
                break
            pb = min(pcs[p, 1], xn)
            kd = pcs[p, 2]
            if kd == 1.0 and tabok:
                vt += _piece_table(tab, sq, ia, au, a1, pa, pb)
            else:
                if pb > done[p]:
                    cum[p] += _quad_piece(beta, dsv, cg, sg, pos[k, 0], pos[k, 1], pos[k, 2], ox, oy, oz,
                                          axis[k, 0], axis[k, 1], axis[k, 2], co[k] if kd == 2.0 else -2.0,
                                          ci[k], g, done[p], pb, glx, glw, lad, dens, nmin)
                    done[p] = pb
                vq += cum[p]
        lv[n] = pre * vq + a0 * vt


@kernels.register(inline="always")
def _light_at(tab, sq, use_table, beta, pos, axis, co, ci, g, k, ox, oy, oz, dvp, min_sin, glx, glw, lad,
              dens, nmin, pts, pc):  # pragma: no cover
    """Light k's airlight per unit intensity along the unit ray o to dvp (the per-ray physics of
    :func:`fogsim.physics.point_airlight._ray_airlight`)."""
    return _ray_airlight(tab, sq, use_table, beta, pos[k, 0], pos[k, 1], pos[k, 2], ox, oy, oz, dvp,
                         axis[k, 0], axis[k, 1], axis[k, 2], co[k], ci[k], g, min_sin, glx, glw, lad,
                         dens, nmin, pts, pc)


@kernels.register(inline="always")
def _behind_bound(beta, dsv, cg, g):  # pragma: no cover - numba
    """Upper bound of the sky airlight per unit intensity of a light behind the ray (cos gamma
    <= 0): d^2 >= D_sv^2 + x^2 and d >= D_sv along the ray, so L <= beta p_max e^{-T_sv}
    int_0^inf dx / (D_sv^2 + x^2) = beta p_max e^{-T_sv} pi / (2 D_sv) (p_max = the phase's
    largest value over the ray's scattering angles); for the pass-1 cull only."""
    return beta * _phase_bound(cg, g) * math.exp(-beta * dsv) / (8.0 * dsv)


@kernels.register(inline="always")
def _sky_value(tab, sq, beta, g, pos, axis, co, ci, k, dsv, cg, sg, ox, oy, oz, pts, pcs):  # pragma: no cover
    """(L, m): light k's sky airlight per unit intensity on the coarse ray o (the largest over ray
    lengths), or a bound of it, and how the table evaluates it: m = 0 from the point table, m > 0
    piece by piece over the m pieces written to ``pcs`` (a spot's :func:`_cone_pieces`, or one
    piece of quadrature where the table does not hold); m = -1: nothing reaches the ray (far
    behind it, or a spot whose cone it misses). A spot's value is bounded by the point light's
    over its pieces; where the table does not hold (g != 0 and A1 > 64) by the leading
    asymptotic term times the phase's maximum; a light behind the ray's start by
    :func:`_behind_bound`. The first pass of :func:`coarse_table` and the shares of
    :func:`edge_flags`."""
    a1 = beta * dsv * sg
    if -beta * dsv * cg > _BEHIND_ZERO:  # far behind the ray: nothing reaches it
        return 0.0, -1
    # a light (nearly straight) behind the ray: the table cancels, quadrature
    behind = _behind_cancels(beta, dsv, cg, sg)
    big = g != 0.0 and a1 > 64.0
    if co[k] > -1.0:
        m = _cone_pieces(cg, sg, pos[k, 0], pos[k, 1], pos[k, 2], dsv, ox, oy, oz, axis[k, 0], axis[k, 1],
                         axis[k, 2], co[k], ci[k], -math.atan2(cg, sg), 0.5 * math.pi, pts, pcs)
        if m == 0:
            return 0.0, -1
        if behind:  # a bound (the cone's weight <= 1): see _behind_bound
            return _behind_bound(beta, dsv, cg, g), m
        ia, au = _f_urow(tab.shape[0], min(a1, 64.0))
        acc = 0.0
        for p in range(m):
            acc += _piece_table(tab, sq, ia, au, a1, pcs[p, 0], pcs[p, 1])
        la = beta * beta * math.exp(-beta * dsv * cg) / (2.0 * math.pi * a1) * acc
        return (la * _phase_bound(cg, g) if big else la), m
    if big or behind:  # the table does not hold: quadrature over the ray (one piece)
        lo = -math.atan2(cg, sg)
        pcs[0, 0] = lo
        pcs[0, 1] = 0.5 * math.pi
        pcs[0, 2] = 3.0
        if behind:
            return _behind_bound(beta, dsv, cg, g), 1
        return (beta * beta * math.exp(-beta * dsv * cg) / (2.0 * math.pi * a1)
                * _phase_bound(cg, g) * _piece_table(tab, sq, 0, 0.0, a1, lo, 0.5 * math.pi)), 1
    return _table_airlight(tab, sq, beta, dsv, cg, sg, math.inf), 0


@kernels.register(error_model="numpy")  # no zero-division branches: loops vectorise
def coarse_table(tab, sq, beta, fx, fy, cx, cy, po, stride, ny, nx, pos, rgb, axis, co, ci, g, dnodes,
                 g0, g1, min_sin, cull, sat_tol, glx, glw, lad, dens, nmin, nocull, nrange,
                 out):  # pragma: no cover - numba
    """out (ny, nx, 3, N+1): sum over lights of w_k * L_k at the coarse rays and the ray lengths
    dnodes (N,) and inf (last).

    Per ray, a first pass over the lights takes each one's sky value (the largest over ray
    lengths, or a bound: :func:`_sky_value`, with ``tab``, ``sq`` of
    :func:`fogsim.physics.point_airlight.phase_table` for this g). A light whose value is below
    ``cull / K`` of the sum of all in every channel is skipped (the skipped sum is below
    ``cull`` of the ray's sky airlight), unless ``nocull[k]`` (the spots with edge cells,
    :func:`edge_cells`, which subtracts their share of the table). A kept point light is
    evaluated from the table at the nodes up to the length past which the rest of its
    airlight is provably below ``sat_tol`` of its sky value; the later nodes get the sky value
    (added once, prefix-summed). A spot is evaluated piece by piece (:func:`_spot_nodes`). Only
    the nodes nrange[i, j, 0] <= n < nrange[i, j, 1] that the interpolation of the pixels
    around the ray reads (:func:`node_ranges`) are evaluated (the others hold partial sums,
    never read), and the sky node always.
    """
    nk = pos.shape[0]
    nd = dnodes.size
    nu = tab.shape[0]
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    t0 = 2.0 * math.tan(0.5 * g0)
    t1 = 2.0 * math.tan(0.5 * g1)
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
    npc = np.zeros(nk, np.int64)  # pieces of the lights evaluated piece by piece (0: table)
    pc = np.empty((nk, 8, 3))
    pts = np.empty(8)
    done = np.empty(8)
    cum = np.empty(8)
    sat = np.zeros((nd + 1, 3))
    lvb = np.empty(nd + 1)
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
                w, cg, sg = _node_weight(pos[k, 0], pos[k, 1], pos[k, 2], dsv[k], ox, oy, oz, c0, c1, t0, t1,
                                         min_sin)
                if w == 0.0:
                    wk[k] = 0.0
                    continue
                sky, m = _sky_value(tab, sq, beta, g, pos, axis, co, ci, k, dsv[k], cg, sg, ox, oy, oz, pts, pc[k])
                if m < 0:
                    wk[k] = 0.0
                    continue
                npc[k] = m
                la = sky * w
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
                if (nocull[k] == 0 and la * rgb[k, 0] < thr * s0 and la * rgb[k, 1] < thr * s1
                        and la * rgb[k, 2] < thr * s2):
                    continue
                cg = cgk[k]
                sg = sgk[k]
                r0, r1, r2 = w * rgb[k, 0], w * rgb[k, 1], w * rgb[k, 2]
                tsv = beta * dsv[k]
                a1 = tsv * sg
                a0 = beta * beta * math.exp(-tsv * cg) / (2.0 * math.pi * a1)
                n_a = nrange[i, j, 0]
                if npc[k] == 0:  # a point light from the table
                    linf = la / w
                    # the rest beyond tan v = tau is int_tau^inf 4 pi p e^{-a1 t}/(1 + t^2) dt
                    # <= pb e^{-a1 tau}/a1 (pb: the phase's maximum): below sat_tol of the sky
                    # value from tau* on, i.e. from D* on
                    lq = -math.log(max(sat_tol * linf / (a0 * _phase_bound(cg, g)) * a1, 1e-300))
                    nstop = nd
                    if lq > 0.0:
                        ts = lq / a1
                        xs = 0.5 * (ts - 1.0 / ts)
                        dstar = (a1 * xs + tsv * cg) / beta
                        if dstar <= dnodes[0]:
                            nstop = 0
                        elif dstar < dnodes[nd - 1]:
                            nstop = min(nd, math.ceil((math.log(dstar) - ld0) * ilr))
                    else:
                        nstop = 0
                    big = a1 > 64.0  # g = 0 here
                    if big:
                        tlo = sg / (1.0 + cg) if cg > -1.0 else 1e300
                        elo = math.expm1(-a1 * tlo)
                        ia, au = 0, 0.0
                        flo = 0.0
                    else:
                        ia, au = _f_urow(nu, a1)
                        flo = _t_row(tab, sq, ia, au, _atan(sg / (1.0 + cg)) if cg > -1.0 else 0.5 * math.pi)
                        elo = 0.0
                    n_b = min(nrange[i, j, 1], nstop)
                    if big:
                        for n in range(n_a, n_b):
                            lvb[n] = a0 * (elo - math.expm1(-a1 * _tan_vhi((bd[n] - tsv * cg) / a1))) / a1
                    else:  # a loop without branches or calls: vectorised (gathers)
                        inv = 1.0 / a1
                        for n in range(n_a, n_b):
                            v = 0.7853981633974483 + 0.5 * _atan((bd[n] - tsv * cg) * inv)
                            lvb[n] = a0 * (_t_row(tab, sq, ia, au, v) - flo)
                    for n in range(n_a, n_b):
                        out[i, j, 0, n] += r0 * lvb[n]
                    for n in range(n_a, n_b):
                        out[i, j, 1, n] += r1 * lvb[n]
                    for n in range(n_a, n_b):
                        out[i, j, 2, n] += r2 * lvb[n]
                    sat[nstop, 0] += r0 * linf
                    sat[nstop, 1] += r1 * linf
                    sat[nstop, 2] += r2 * linf
                else:  # piece by piece: the table, and cumulative quadrature between the nodes
                    n_b = nrange[i, j, 1]
                    _spot_nodes(tab, sq, beta, g, pos, axis, co, ci, k, dsv[k], cg, sg, ox, oy, oz, pc[k], npc[k],
                                dnodes, n_a, n_b, glx, glw, lad, dens, nmin, done, cum, lvb)
                    for n in range(n_a, n_b):
                        out[i, j, 0, n] += r0 * lvb[n]
                        out[i, j, 1, n] += r1 * lvb[n]
                        out[i, j, 2, n] += r2 * lvb[n]
                    out[i, j, 0, nd] += r0 * lvb[nd]
                    out[i, j, 1, nd] += r1 * lvb[nd]
                    out[i, j, 2, nd] += r2 * lvb[nd]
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
                out[i, j, 0, n] += q0
                out[i, j, 1, n] += q1
                out[i, j, 2, n] += q2


@kernels.register(error_model="numpy")
def node_ranges(dist, stride, ny, nx, dnodes, out):  # pragma: no cover - numba
    """out (ny, nx, 2): the ray-length nodes [lo, hi) that :func:`interpolate` reads at each
    coarse ray for the pixels of the 4 x 4 cells around it (the bicubic's taps; the Hermite's
    neighbours included;
    the sky node N is always evaluated). Empty (0, 0) where no pixel has a finite length > 0."""
    h, w = dist.shape
    nd = dnodes.size
    ld0 = math.log(dnodes[0])
    ilr = 1.0 / math.log(dnodes[1] / dnodes[0])
    cmin = np.full((ny, nx), math.inf)
    cmax = np.zeros((ny, nx))
    for r in range(h):
        i = r // stride
        for c in range(w):
            d = dist[r, c]
            if d > 0.0 and d < math.inf:
                j = c // stride
                cmin[i, j] = min(cmin[i, j], d)
                cmax[i, j] = max(cmax[i, j], d)
    for i in range(ny):
        for j in range(nx):
            out[i, j, 0] = nd
            out[i, j, 1] = 0
    for i in range(ny):
        for j in range(nx):
            if not (cmin[i, j] < math.inf):
                continue
            lo = max(0, min(int((math.log(cmin[i, j]) - ld0) * ilr), nd - 2) - 1) if cmin[i, j] > dnodes[0] else 0
            if cmax[i, j] >= dnodes[nd - 1]:
                hi = nd
            elif cmax[i, j] <= dnodes[0]:
                hi = 1
            else:
                hi = min(max(int((math.log(cmax[i, j]) - ld0) * ilr), 0), nd - 2) + 3
                hi = min(hi, nd)
            for ii in range(max(i - 1, 0), min(i + 3, ny)):
                for jj in range(max(j - 1, 0), min(j + 3, nx)):
                    out[ii, jj, 0] = min(out[ii, jj, 0], lo)
                    out[ii, jj, 1] = max(out[ii, jj, 1], hi)
    for i in range(ny):
        for j in range(nx):
            if out[i, j, 1] <= out[i, j, 0]:
                out[i, j, 0] = 0
                out[i, j, 1] = 0


@kernels.register(inline="always")
def _hermite_monotone(ym, y0, y1, y2, f, lo, hi):  # pragma: no cover - numba
    """Cubic Hermite between y0 and y1 (unit spacing, f in [0, 1]) with central-difference
    tangents limited to keep the interpolant monotone (Fritsch and Carlson 1980); one-sided
    (the secant) where ``lo`` / ``hi`` marks a missing neighbour."""
    d = y1 - y0
    if d == 0.0:
        return y0
    m0 = d if lo else 0.5 * (y1 - ym)
    m1 = d if hi else 0.5 * (y2 - y0)
    a = m0 / d
    b = m1 / d
    a = max(a, 0.0)
    b = max(b, 0.0)
    r = a * a + b * b
    if r > 9.0:
        t = 3.0 / math.sqrt(r)
        a *= t
        b *= t
    f2 = f * f
    f3 = f2 * f
    return y0 + d * ((3.0 * f2 - 2.0 * f3) + a * (f3 - 2.0 * f2 + f) + b * (f3 - f2))


@kernels.register(inline="always")
def _cubic_taps(t, first, last):  # pragma: no cover - numba
    """Catmull-Rom weights of the taps -1, 0, 1, 2 at the fraction t in [0, 1); a missing tap
    (``first``: -1, ``last``: 2) is the linear extrapolation of its two neighbours (its weight
    moves onto them)."""
    t2 = t * t
    t3 = t2 * t
    wm = 0.5 * (-t3 + 2.0 * t2 - t)
    w0 = 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0)
    w1 = 0.5 * (-3.0 * t3 + 4.0 * t2 + t)
    w2 = 0.5 * (t3 - t2)
    if first:
        w0 += 2.0 * wm
        w1 -= wm
        wm = 0.0
    if last:
        w1 += 2.0 * w2
        w0 -= w2
        w2 = 0.0
    return wm, w0, w1, w2


@kernels.register(error_model="numpy")  # no zero-division branches: loops vectorise
def interpolate(table, stride, dnodes, dist, nrange, out):  # pragma: no cover - numba
    """out (H, W, 3) = the coarse table interpolated at every pixel and its ray length: bicubic
    (Catmull-Rom; the four coarse rows blended once per pixel row, at the nodes that the row of
    coarse rays evaluated, ``nrange`` of :func:`node_ranges`, and the sky node) in the image,
    monotone cubic in log D between the log-spaced nodes (:func:`_hermite_monotone`), linear to
    0 below the first node, 1/D toward the sky value beyond the last; clipped at 0 (the
    bicubic's undershoot at a spot cone's edge)."""
    h, w = dist.shape
    nd = dnodes.size
    ny = table.shape[0]
    nx = table.shape[1]
    d0 = dnodes[0]
    dl = dnodes[nd - 1]
    ld0 = math.log(d0)
    ilr = 1.0 / math.log(dnodes[1] / dnodes[0])
    rowt = np.empty((nx, 3, nd + 1))
    na = 0
    nb = 0
    cj = np.empty((w, 4), np.int64)  # the column taps and weights of every pixel column
    cw = np.empty((w, 4))
    for c in range(w):
        j = c // stride
        wm, w0, w1, w2 = _cubic_taps((c - j * stride) / stride, j == 0, j + 2 > nx - 1)
        cj[c, 0] = max(j - 1, 0)
        cj[c, 1] = j
        cj[c, 2] = j + 1
        cj[c, 3] = min(j + 2, nx - 1)
        cw[c, 0] = wm
        cw[c, 1] = w0
        cw[c, 2] = w1
        cw[c, 3] = w2
    for r in range(h):
        i = r // stride
        wm, w0, w1, w2 = _cubic_taps((r - i * stride) / stride, i == 0, i + 2 > ny - 1)
        im = max(i - 1, 0)
        i2 = min(i + 2, ny - 1)
        if r == 0 or i * stride == r:  # the nodes the pixels of this band of cells read
            na = nd
            nb = 0
            for j in range(nx):
                na = min(na, nrange[i, j, 0])
                nb = max(nb, nrange[i, j, 1])
        for j in range(nx):
            for ch in range(3):
                for n in range(na, nb):
                    rowt[j, ch, n] = (wm * table[im, j, ch, n] + w0 * table[i, j, ch, n]
                                      + w1 * table[i + 1, j, ch, n] + w2 * table[i2, j, ch, n])
                rowt[j, ch, nd] = (wm * table[im, j, ch, nd] + w0 * table[i, j, ch, nd]
                                   + w1 * table[i + 1, j, ch, nd] + w2 * table[i2, j, ch, nd])
        for c in range(w):
            ja, jb, jc, jd = cj[c, 0], cj[c, 1], cj[c, 2], cj[c, 3]
            ba, bb, bc, bd = cw[c, 0], cw[c, 1], cw[c, 2], cw[c, 3]
            d = dist[r, c]
            if not (d > 0.0):  # also NaN
                out[r, c, 0] = 0.0
                out[r, c, 1] = 0.0
                out[r, c, 2] = 0.0
                continue
            hermite, n0, n1, nm, n2, f, s0, lo, hi = _d_taps(d, nd, d0, dl, ld0, ilr)
            for ch in range(3):
                y0 = ba * rowt[ja, ch, n0] + bb * rowt[jb, ch, n0] + bc * rowt[jc, ch, n0] + bd * rowt[jd, ch, n0]
                y1 = ba * rowt[ja, ch, n1] + bb * rowt[jb, ch, n1] + bc * rowt[jc, ch, n1] + bd * rowt[jd, ch, n1]
                if hermite:
                    ym = ba * rowt[ja, ch, nm] + bb * rowt[jb, ch, nm] + bc * rowt[jc, ch, nm] + bd * rowt[jd, ch, nm]
                    y2 = ba * rowt[ja, ch, n2] + bb * rowt[jb, ch, n2] + bc * rowt[jc, ch, n2] + bd * rowt[jd, ch, n2]
                    out[r, c, ch] = _d_value(True, ym, y0, y1, y2, f, s0, lo, hi)
                else:
                    out[r, c, ch] = _d_value(False, 0.0, y0, y1, 0.0, f, s0, lo, hi)


@kernels.register(inline="always")
def _d_taps(d, nd, d0, dl, ld0, ilr):  # pragma: no cover - numba
    """How :func:`interpolate` reads the ray length d > 0 from the nodes (N = nd log-spaced lengths
    d0 .. dl, node N the sky): (hermite, n0, n1, nm, n2, f, s0, lo, hi). Sky: node N; below d0:
    s0 = d / d0 times node 0; beyond dl: linear in 1/D from node N-1 to the sky (f = 1 - dl/d);
    else the monotone cubic in log D between n0 and n1 = n0 + 1 at the fraction f, with the
    neighbours nm, n2 (``lo`` / ``hi``: missing, :func:`_hermite_monotone`)."""
    if d == math.inf:
        return False, nd, nd, nd, nd, 0.0, 1.0, False, False
    if d <= d0:
        return False, 0, 0, 0, 0, 0.0, d / d0, False, False
    if d >= dl:
        return False, nd - 1, nd, nd - 1, nd, 1.0 - dl / d, 1.0, False, False
    x = (math.log(d) - ld0) * ilr
    n0 = min(int(x), nd - 2)
    f = x - n0
    lo = n0 == 0
    hi = n0 + 2 > nd - 1
    nm = n0 if lo else n0 - 1
    n2 = n0 + 1 if hi else n0 + 2
    return True, n0, n0 + 1, nm, n2, f, 1.0, lo, hi


@kernels.register(inline="always")
def _d_value(hermite, ym, y0, y1, y2, f, s0, lo, hi):  # pragma: no cover - numba
    """The value at a ray length from the (image-interpolated) node values that :func:`_d_taps`
    named, clipped at 0."""
    if hermite:
        return max(_hermite_monotone(ym, y0, y1, y2, f, lo, hi), 0.0)
    return max(s0 * ((1.0 - f) * y0 + f * y1), 0.0)


@kernels.register(error_model="numpy")  # no zero-division branches: loops vectorise
def near_field(tab, sq, use_table, beta, fx, fy, cx, cy, po, pos, rgb, axis, co, ci, g, boxes, g0, g1,
               blend, min_sin, glx, glw, lad, dens, nmin, dist, out):  # pragma: no cover - numba
    """Add (1 - w_k) L_k per pixel inside each light's box (r0, r1, c0, c1); with blend False,
    w_k = 0 everywhere (the exact per-pixel reference over the boxes, ``use_table`` False but
    for g = 0: the closed form)."""
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    t0 = 2.0 * math.tan(0.5 * g0)
    t1 = 2.0 * math.tan(0.5 * g1)
    pts = np.empty(8)
    pc = np.empty((8, 3))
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
                        wgt = 1.0 - _smooth_w(cg, t0, t1)
                la = wgt * _light_at(tab, sq, use_table, beta, pos, axis, co, ci, g, k, ox, oy, oz, dist[r, c],
                                     min_sin, glx, glw, lad, dens, nmin, pts, pc)
                out[r, c, 0] += rgb[k, 0] * la
                out[r, c, 1] += rgb[k, 1] * la
                out[r, c, 2] += rgb[k, 2] * la


@kernels.register()
def cell_spans(dist, stride, lo, hi):  # pragma: no cover - numba
    """lo, hi (ny - 1, nx - 1): the shortest and longest ray length > 0 (sky: inf) of the pixels of
    each cell of the coarse grid (lo > hi: no such pixel)."""
    h, w = dist.shape
    for i in range(lo.shape[0]):
        for j in range(lo.shape[1]):
            lo[i, j] = math.inf
            hi[i, j] = 0.0
    for r in range(h):
        i = r // stride
        for c in range(w):
            d = dist[r, c]
            if d > 0.0:  # not NaN
                j = c // stride
                lo[i, j] = min(lo[i, j], d)
                hi[i, j] = max(hi[i, j], d)


@kernels.register(inline="always")
def _cone_max_weight(lx, ly, lz, dsv, ax, ay, az, co, ci, ox, oy, oz, dmax):  # pragma: no cover - numba
    """The largest cone weight of a spot (at l, axis a, cosines co < ci of its outer and inner
    cone) over the points x o, 0 <= x <= dmax (inf: the whole ray) of the unit ray o: the
    smoothstep weight (:func:`_pa_cone`) of the largest cosine c(x) = a.(x o - l) / |x o - l|,
    at x = 0, at dmax or at the one stationary point x* = (alpha L^2 + c0 b) / (alpha b + c0)
    (alpha = a.o, c0 = -a.l, b = o.l, L = |l|). A point of the ray at the light counts as 1."""
    alpha = ax * ox + ay * oy + az * oz
    c0 = -(ax * lx + ay * ly + az * lz)
    b = ox * lx + oy * ly + oz * lz
    l2 = dsv * dsv
    tiny = 1e-18 * l2
    cm = c0 / dsv
    if dmax == math.inf:
        cm = max(cm, alpha)
    else:
        q = dmax * dmax - 2.0 * b * dmax + l2
        cm = max(cm, (alpha * dmax + c0) / math.sqrt(q)) if q > tiny else 1.0
    den = alpha * b + c0
    if den != 0.0:
        xs = (alpha * l2 + c0 * b) / den
        if 0.0 < xs < dmax:
            q = xs * xs - 2.0 * b * xs + l2
            cm = max(cm, (alpha * xs + c0) / math.sqrt(q)) if q > tiny else 1.0
    return _pa_cone(min(cm, 1.0), co, ci)


@kernels.register(error_model="numpy")
def edge_flags(tab, sq, beta, g, fx, fy, cx, cy, po, stride, ny, nx, pos, rgb, axis, co, ci, g0, g1, min_sin,
               lo, hi, step, min_share, share, winf, flags):  # pragma: no cover - numba
    """flags[k, i, j] = 1 where the cone weight of spot k changes by more than ``step`` across
    the interpolation stencil of cell (i, j) (its 4 x 4 coarse rays, clamped at the border, as
    :func:`interpolate` reads them): the largest weight along a stencil ray
    (:func:`_cone_max_weight`) up to the cell's longest ray length ``hi`` minus the smallest
    up to its shortest ``lo`` (the caller widens both by the ray-length nodes the log-D cubic
    reads). There the spot's airlight changes faster than the interpolation can follow: a
    cone's silhouette, or its footprint on a surface, within a few cells. Only where the spot
    matters: its share of the sky
    airlight of all lights (:func:`_sky_value`, times the table's blend weight; the largest
    channel) reaches ``min_share`` at a ray of the stencil. Points (co <= -1) are never
    flagged. share (K, ny, nx), winf (ny, nx) scratch."""
    nc_i, nc_j = lo.shape
    nl = pos.shape[0]
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    t0 = 2.0 * math.tan(0.5 * g0)
    t1 = 2.0 * math.tan(0.5 * g1)
    pts = np.empty(8)
    pc = np.empty((8, 3))
    lv = np.empty((nl, 3))
    for i in range(ny):  # each light's share of the sky airlight at the coarse rays
        yv = (i * stride + po - cy) / fy
        for j in range(nx):
            xv = (j * stride + po - cx) / fx
            nrm = math.sqrt(xv * xv + yv * yv + 1.0)
            ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for k in range(nl):
                dsv = math.sqrt(pos[k, 0] ** 2 + pos[k, 1] ** 2 + pos[k, 2] ** 2)
                w, cg, sg = _node_weight(pos[k, 0], pos[k, 1], pos[k, 2], dsv, ox, oy, oz, c0, c1, t0, t1, min_sin)
                la = 0.0
                if w > 0.0:
                    sky, m = _sky_value(tab, sq, beta, g, pos, axis, co, ci, k, dsv, cg, sg, ox, oy, oz, pts, pc)
                    if m >= 0:
                        la = w * sky
                lv[k, 0] = la * rgb[k, 0]
                lv[k, 1] = la * rgb[k, 1]
                lv[k, 2] = la * rgb[k, 2]
                s0 += lv[k, 0]
                s1 += lv[k, 1]
                s2 += lv[k, 2]
            for k in range(nl):
                share[k, i, j] = max(lv[k, 0] / s0 if s0 > 0.0 else 0.0, lv[k, 1] / s1 if s1 > 0.0 else 0.0,
                                     lv[k, 2] / s2 if s2 > 0.0 else 0.0)
    for k in range(nl):
        if co[k] <= -1.0:
            continue
        lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
        ax, ay, az = axis[k, 0], axis[k, 1], axis[k, 2]
        dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
        for i in range(ny):
            yv = (i * stride + po - cy) / fy
            for j in range(nx):
                xv = (j * stride + po - cx) / fx
                nrm = math.sqrt(xv * xv + yv * yv + 1.0)
                winf[i, j] = _cone_max_weight(lx, ly, lz, dsv, ax, ay, az, co[k], ci[k], xv / nrm, yv / nrm,
                                              1.0 / nrm, math.inf)
        for i in range(nc_i):
            i0 = max(i - 1, 0)
            i3 = min(i + 2, ny - 1)
            for j in range(nc_j):
                if not (lo[i, j] <= hi[i, j]):
                    continue  # no pixel with a ray length > 0
                j0 = max(j - 1, 0)
                j3 = min(j + 2, nx - 1)
                wm = 0.0
                sh = 0.0
                for ii in range(i0, i3 + 1):
                    for jj in range(j0, j3 + 1):
                        wm = max(wm, winf[ii, jj])
                        sh = max(sh, share[k, ii, jj])
                if wm <= step or sh < min_share:
                    continue  # every weight on the stencil's rays is in [0, wm]; or the spot is negligible
                wlo = 1.0
                whi = 0.0
                for ii in range(i0, i3 + 1):
                    yv = (ii * stride + po - cy) / fy
                    for jj in range(j0, j3 + 1):
                        xv = (jj * stride + po - cx) / fx
                        nrm = math.sqrt(xv * xv + yv * yv + 1.0)
                        ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
                        wlo = min(wlo, _cone_max_weight(lx, ly, lz, dsv, ax, ay, az, co[k], ci[k], ox, oy, oz,
                                                        lo[i, j]))
                        whi = max(whi, winf[ii, jj] if hi[i, j] == math.inf else _cone_max_weight(
                            lx, ly, lz, dsv, ax, ay, az, co[k], ci[k], ox, oy, oz, hi[i, j]))
                if whi - wlo > step:
                    flags[k, i, j] = 1


@kernels.register(error_model="numpy")
def edge_cells(tab, sq, beta, fx, fy, cx, cy, po, stride, ny, nx, pos, rgb, axis, co, ci, g, dnodes, g0, g1,
               min_sin, glx, glw, lad, dens, nmin, nrange, table, cells, ptr, lid, dist,
               out):  # pragma: no cover - numba
    """Re-evaluate the pixels of the edge cells (:func:`edge_flags`): cell q = cells[q] (i, j) with
    its flagged spots lid[ptr[q]:ptr[q + 1]] (never culled in the table, :func:`coarse_table`).
    Their share w_k L_k of the table at the cell's 16 stencil rays is evaluated again by the
    table's own code (:func:`_spot_nodes`, the same nodes ``nrange``) and subtracted, the rest is
    interpolated as :func:`interpolate` does and the spots are added per pixel,
    w_k(p) L_k(p) (their near field, (1 - w_k) L_k, is :func:`near_field`'s); ``out`` is
    overwritten at those pixels."""
    h, w = dist.shape
    nd = dnodes.size
    c0 = math.cos(g0)
    c1 = math.cos(g1)
    t0 = 2.0 * math.tan(0.5 * g0)
    t1 = 2.0 * math.tan(0.5 * g1)
    d0 = dnodes[0]
    dl = dnodes[nd - 1]
    ld0 = math.log(d0)
    ilr = 1.0 / math.log(dnodes[1] / dnodes[0])
    loc = np.empty((4, 4, 3, nd + 1))
    lv = np.empty(nd + 1)
    pts = np.empty(8)
    pc = np.empty((8, 3))
    done = np.empty(8)
    cum = np.empty(8)
    ri = np.empty(4, np.int64)
    rj = np.empty(4, np.int64)
    y = np.empty(4)
    for q in range(cells.shape[0]):
        i, j = cells[q, 0], cells[q, 1]
        ri[0], ri[1], ri[2], ri[3] = max(i - 1, 0), i, i + 1, min(i + 2, ny - 1)
        rj[0], rj[1], rj[2], rj[3] = max(j - 1, 0), j, j + 1, min(j + 2, nx - 1)
        for a in range(4):  # the table without the flagged spots, at the stencil's rays
            ii = ri[a]
            yv = (ii * stride + po - cy) / fy
            for b in range(4):
                jj = rj[b]
                for ch in range(3):
                    for n in range(nd + 1):
                        loc[a, b, ch, n] = table[ii, jj, ch, n]
                xv = (jj * stride + po - cx) / fx
                nrm = math.sqrt(xv * xv + yv * yv + 1.0)
                ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
                n_a, n_b = nrange[ii, jj, 0], nrange[ii, jj, 1]
                for e in range(ptr[q], ptr[q + 1]):
                    k = lid[e]
                    lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
                    dsv = math.sqrt(lx * lx + ly * ly + lz * lz)
                    wk, cg, sg = _node_weight(lx, ly, lz, dsv, ox, oy, oz, c0, c1, t0, t1, min_sin)
                    if wk == 0.0 or -beta * dsv * cg > _BEHIND_ZERO:
                        continue
                    m = _cone_pieces(cg, sg, lx, ly, lz, dsv, ox, oy, oz, axis[k, 0], axis[k, 1], axis[k, 2],
                                     co[k], ci[k], -math.atan2(cg, sg), 0.5 * math.pi, pts, pc)
                    if m == 0:
                        continue
                    _spot_nodes(tab, sq, beta, g, pos, axis, co, ci, k, dsv, cg, sg, ox, oy, oz, pc, m, dnodes,
                                n_a, n_b, glx, glw, lad, dens, nmin, done, cum, lv)
                    for ch in range(3):
                        r = wk * rgb[k, ch]
                        for n in range(n_a, n_b):
                            loc[a, b, ch, n] -= r * lv[n]
                        loc[a, b, ch, nd] -= r * lv[nd]
        for r in range(i * stride, min((i + 1) * stride, h)):
            am, a0, a1, a2 = _cubic_taps((r - i * stride) / stride, i == 0, i + 2 > ny - 1)
            yv = (r + po - cy) / fy
            for c in range(j * stride, min((j + 1) * stride, w)):
                d = dist[r, c]
                if not (d > 0.0):
                    continue  # 0 (interpolate)
                bm, b0, b1, b2 = _cubic_taps((c - j * stride) / stride, j == 0, j + 2 > nx - 1)
                hermite, n0, n1, nm, n2, f, s0, lo, hi = _d_taps(d, nd, d0, dl, ld0, ilr)
                for ch in range(3):
                    for t in range(4 if hermite else 2):
                        n = n0 if t == 0 else (n1 if t == 1 else (nm if t == 2 else n2))
                        acc = 0.0
                        for b in range(4):
                            bw = bm if b == 0 else (b0 if b == 1 else (b1 if b == 2 else b2))
                            acc += bw * (am * loc[0, b, ch, n] + a0 * loc[1, b, ch, n] + a1 * loc[2, b, ch, n]
                                         + a2 * loc[3, b, ch, n])
                        y[t] = acc
                    out[r, c, ch] = _d_value(hermite, y[2], y[0], y[1], y[3], f, s0, lo, hi)
                xv = (c + po - cx) / fx
                nrm = math.sqrt(xv * xv + yv * yv + 1.0)
                ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
                for e in range(ptr[q], ptr[q + 1]):
                    k = lid[e]
                    lx, ly, lz = pos[k, 0], pos[k, 1], pos[k, 2]
                    cg = (lx * ox + ly * oy + lz * oz) / math.sqrt(lx * lx + ly * ly + lz * lz)
                    if cg >= c0:
                        continue  # the near field's alone
                    wp = 1.0 if cg <= c1 else _smooth_w(cg, t0, t1)
                    la = wp * _light_at(tab, sq, True, beta, pos, axis, co, ci, g, k, ox, oy, oz, d, min_sin,
                                        glx, glw, lad, dens, nmin, pts, pc)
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


@kernels.register()
def glow_splat(fx, fy, cx, cy, po, ldir, amp, prof, cscale, out):  # pragma: no cover - numba
    """out (h, w, 3) = sum_k amp_k P_k(chord) over the rays of the (reduced) image, with the chord
    |o - l_k| = 2 sin(theta / 2) between a pixel's unit ray o and the light's direction l_k and
    P_k tabulated on uniform chord nodes (``cscale`` nodes per unit chord, linear lookup)."""
    hs, ws = out.shape[0], out.shape[1]
    nk = ldir.shape[0]
    nc = prof.shape[1]
    for r in range(hs):
        yv = (r + po - cy) / fy
        for c in range(ws):
            xv = (c + po - cx) / fx
            nrm = math.sqrt(xv * xv + yv * yv + 1.0)
            ox, oy, oz = xv / nrm, yv / nrm, 1.0 / nrm
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            for k in range(nk):
                dx = ox - ldir[k, 0]
                dy = oy - ldir[k, 1]
                dz = oz - ldir[k, 2]
                x = math.sqrt(dx * dx + dy * dy + dz * dz) * cscale
                i = min(int(x), nc - 2)
                f = x - i
                p = prof[k, i] + f * (prof[k, i + 1] - prof[k, i])
                a0 += p * amp[k, 0]
                a1 += p * amp[k, 1]
                a2 += p * amp[k, 2]
            out[r, c, 0] = a0
            out[r, c, 1] = a1
            out[r, c, 2] = a2


@kernels.register(inline="always")
def _bilinear(small, m, y0, y1, by, x0, x1, bx, ch):  # pragma: no cover - numba
    return ((1.0 - by) * ((1.0 - bx) * small[m, y0, x0, ch] + bx * small[m, y0, x1, ch])
            + by * ((1.0 - bx) * small[m, y1, x0, ch] + bx * small[m, y1, x1, ch]))


@kernels.register()
def upsample_add(small, iy0, iy1, wy, ix0, ix1, wx, out):  # pragma: no cover - numba
    """out (H, W, 3) += small[0] resized bilinearly (taps of :func:`fogsim.image.night._linear_taps`,
    OpenCV's pixel-centre convention)."""
    h, w = out.shape[0], out.shape[1]
    for r in range(h):
        y0, y1, by = iy0[0, r], iy1[0, r], wy[0, r]
        for c in range(w):
            x0, x1, bx = ix0[0, c], ix1[0, c], wx[0, c]
            for ch in range(3):
                out[r, c, ch] += _bilinear(small, 0, y0, y1, by, x0, x1, bx, ch)


@kernels.register()
def blur_blend(img, tau, awg2, lv, lmap, small, iy0, iy1, wy, ix0, ix1, wx, out):  # pragma: no cover
    """out = img (1 - b) + b * blur(T) per pixel, b = 1 - exp(-awg2 T); blur(T) linear in T
    between the levels lv (T beyond the last: the last; non-finite T: the last), each level
    ``small[lmap[l]]`` upsampled bilinearly (taps as in :func:`upsample_add`, per small image)."""
    h, w = img.shape[0], img.shape[1]
    nl = lv.size
    for r in range(h):
        for c in range(w):
            t = tau[r, c]
            if not (t < math.inf):
                t = lv[nl - 1]
            b = -math.expm1(-awg2 * t)
            if t <= lv[0]:
                l0, f = 0, 0.0
            elif t >= lv[nl - 1]:
                l0, f = nl - 1, 0.0
            else:
                l0 = 0
                while l0 < nl - 2 and t >= lv[l0 + 1]:
                    l0 += 1
                f = (t - lv[l0]) / (lv[l0 + 1] - lv[l0])
            m0 = lmap[l0]
            m1 = lmap[min(l0 + 1, nl - 1)]
            y0, y1, by = iy0[m0, r], iy1[m0, r], wy[m0, r]
            x0, x1, bx = ix0[m0, c], ix1[m0, c], wx[m0, c]
            if m0 == m1 or f == 0.0:
                for ch in range(3):
                    out[r, c, ch] = img[r, c, ch] * (1.0 - b) + b * _bilinear(small, m0, y0, y1, by, x0, x1, bx, ch)
            else:
                z0, z1, cy = iy0[m1, r], iy1[m1, r], wy[m1, r]
                u0, u1, cx = ix0[m1, c], ix1[m1, c], wx[m1, c]
                for ch in range(3):
                    v = ((1.0 - f) * _bilinear(small, m0, y0, y1, by, x0, x1, bx, ch)
                         + f * _bilinear(small, m1, z0, z1, cy, u0, u1, cx, ch))
                    out[r, c, ch] = img[r, c, ch] * (1.0 - b) + b * v


@kernels.register(inline="always")
def _bright(img, clip, r, c, thr):  # pragma: no cover - numba
    """Whether pixel (r, c) can show a lamp: clipped (clip != 0), or its brightest channel >= thr
    (a red or green lamp's luminance never reaches a white threshold)."""
    return clip[r, c] != 0 or max(img[r, c, 0], img[r, c, 1], img[r, c, 2]) >= thr


@kernels.register()
def head_components(img, clip, dist, u, v, dk, rmax, thr, owner, best, stamp, bg):  # pragma: no cover - numba
    """The pixels of each light's head (:func:`fogsim.image.night.light_heads`). Light k (dk > 0,
    projection (u[k], v[k]) in array-index coordinates) is hidden when the depth map puts a
    surface in front of it at the pixel holding its projection (dist < 0.9 dk - 0.5 m). Otherwise
    its eligible pixels are the bright ones (clip != 0, or the brightest channel of img >= thr),
    not in front of it (dist >= 0.9 dk - 0.5) and within rmax[k] pixels of its projection; the
    head is the 8-connected set of eligible pixels grown from the one nearest to the projection. A pixel
    reached from several lights goes to the one whose projection is nearest (owner = k + 1, 0:
    none; best: that distance in pixels, valid where owner > 0). bg[k] = the per-channel median
    of img over the 8-neighbours of the head that are not bright (its surroundings; 0 when it has
    none). clip (H, W) uint8: the pixels clipped in the source image (all 0 for linear input).
    stamp (H, W) int64 scratch, no values in 1..K on entry. Only the pixels within rmax + 1 of a
    light are read."""
    h, w = dist.shape
    nk = u.shape[0]
    for k in range(nk):
        if not (dk[k] > 0.0):
            continue
        uc, vc, rm = u[k], v[k], rmax[k]
        dmin = 0.9 * dk[k] - 0.5
        ri, ci = int(math.floor(vc + 0.5)), int(math.floor(uc + 0.5))
        if 0 <= ri < h and 0 <= ci < w and dist[ri, ci] < dmin:
            continue  # hidden behind a nearer surface
        r0 = max(0, int(math.floor(vc - rm)))
        r1 = min(h - 1, int(math.ceil(vc + rm)))
        c0 = max(0, int(math.floor(uc - rm)))
        c1 = min(w - 1, int(math.ceil(uc + rm)))
        if r0 > r1 or c0 > c1:
            continue
        sr, sc, sd = -1, -1, math.inf
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                dd = (r - vc) ** 2 + (c - uc) ** 2
                if dd <= rm * rm and dd < sd and dist[r, c] >= dmin and _bright(img, clip, r, c, thr):
                    sr, sc, sd = r, c, dd
        if sr < 0:
            continue
        tag = k + 1
        n = (r1 - r0 + 1) * (c1 - c0 + 1)
        qr = np.empty(n, np.int64)
        qc = np.empty(n, np.int64)
        stamp[sr, sc] = tag
        qr[0] = sr
        qc[0] = sc
        m = 1
        i = 0
        while i < m:
            r, c = qr[i], qc[i]
            i += 1
            for dr in range(-1, 2):
                rr = r + dr
                if rr < r0 or rr > r1:
                    continue
                for dc in range(-1, 2):
                    cc = c + dc
                    if cc < c0 or cc > c1 or stamp[rr, cc] == tag:
                        continue
                    if ((rr - vc) ** 2 + (cc - uc) ** 2 <= rm * rm and dist[rr, cc] >= dmin
                            and _bright(img, clip, rr, cc, thr)):
                        stamp[rr, cc] = tag
                        qr[m] = rr
                        qc[m] = cc
                        m += 1
        ring = np.empty((8 * m, 3))
        nr = 0
        for j in range(m):
            r, c = qr[j], qc[j]
            dpx = math.sqrt((r - vc) ** 2 + (c - uc) ** 2)
            if owner[r, c] == 0 or dpx < best[r, c]:
                owner[r, c] = tag
                best[r, c] = dpx
            for dr in range(-1, 2):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in range(-1, 2):
                    cc = c + dc
                    if cc < 0 or cc >= w or stamp[rr, cc] == tag or _bright(img, clip, rr, cc, thr):
                        continue
                    ring[nr, 0] = img[rr, cc, 0]
                    ring[nr, 1] = img[rr, cc, 1]
                    ring[nr, 2] = img[rr, cc, 2]
                    nr += 1
        for ch in range(3):
            bg[k, ch] = np.median(ring[:nr, ch]) if nr > 0 else 0.0


@kernels.register()
def encode_u8(lin, bounds, start, out):  # pragma: no cover - numba
    """out = the 8-bit sRGB codes of the linear values lin clipped to [0, 1] (the fused path's
    encoder, :func:`fogsim.image._fused._encode_linear`: the codes of to_uint8(linear_to_srgb))."""
    a = lin.reshape(-1)
    o = out.reshape(-1)
    for i in range(a.size):
        v = a[i]
        if not (v > 0.0):
            v = 0.0
        elif v > 1.0:
            v = 1.0
        o[i] = _encode_linear(np.float64(v), bounds, start)
