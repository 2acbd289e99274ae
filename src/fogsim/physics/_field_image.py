r"""Fast optical depth of every pixel of a camera image through a :class:`~fogsim.physics.field.FogField`.

All the rays of a pinhole image leave one origin, and neighbouring pixels' rays are nearly
parallel, so :func:`optical_depth_image` integrates the field only along a **coarse grid of
rays** (every ``stride``-th pixel in both directions, plus the last row and column), tabulating
each one's cumulative density integral :math:`F_k(s)` at ``samples + 1`` distances, and gives
every pixel the bilinear blend (in the image plane) of its four surrounding coarse rays' tables,
each read at the pixel's own distance (``docs/heterogeneous.md#fast-camera-path``).

Pass 1 (per pixel)
    The pixel's path in the box, ``[tn, s*]`` with ``s* = min(d, box exit)`` (a point-in-box
    test when its surface point is in the box with the camera, else a slab test; ``s* = 0``:
    no path -- ``d = 0``, or the ray misses the box -- and ``tau = 0``). The sky (``d = inf``)
    is the path to the box exit, so ``tau(inf)`` is the total through the box, in the pixel's own
    geometry. Each coarse ray collects the range ``[a, e]`` of the paths of the pixels it serves
    (non-zero bilinear weight: ``a`` the nearest entry, 0 with the camera in the box, ``e`` the
    farthest end) and their nearest end.
Coarse tables (two coarse rows at a time, numba, ``nogil``, ``cache=True``)
    The ``samples``-step midpoint march over ``[a, e]`` along the coarse ray, with the float32
    sample positions and trilinear arithmetic of ``FogField.with_steps(samples)``, of the field's
    **clamped extension** (the grid coordinates clamped: across a face of the box the field
    continues as its value at the face), cumulative at the nodes (float64), linear in ``s``
    between them. The extension makes :math:`F(\mathbf{u}, s)` smooth in the direction ``u``
    where the box cuts the rays (a pixel's path ends on the ground face of a ground fog, or at the
    top of the box, while its neighbour's path goes on): the blend stays second order there. The
    nodes before the nearest end served are only summed (vectorised), not stored.
Pass 2 (per pixel)
    :math:`\tau_p = \sigma \sum_k w_k\,[F_k(s^*) - F_k(tn)]` (``F_k(0) = 0``: with the camera in
    the box, ``tau = sigma sum_k w_k F_k(s*)``). A pixel whose surrounding tables are more than
    ``_KAPPA`` (2) times coarser than its own ``samples``-step march (a near surface beside far
    ones served by the same coarse rays: a depth edge) is marched on its own instead -- the
    field's march; in a scene with many depth edges the cost tends to the march's.

Hence a constant field is exact (``sigma * (s* - tn)``, to rounding: a linear function is
interpolated exactly), for every ray; ``stride=1`` is the field's ``samples``-step march (to the
float32 rounding of its sums); and the error is second order in the coarse rays' angular spacing
(``stride / focal length``) and in the table spacing. The field's own ``steps`` is not used.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim._lazy_jit import LazyKernels
from fogsim.errors import FogsimInputError
from fogsim.physics import field as _field

_KERNELS = LazyKernels(globals(), depends_on=(_field,))  # inlines the field's slab test
_kernel = _KERNELS.register  # marks a kernel (compiled on first use by _jit)
_REASSOC = _field._REASSOC
_clip: Any = None  # the field's slab test (fogsim.physics.field._clip), bound by _jit()


def _jit() -> None:
    """Compile the kernels; the slab test ``_clip`` is the field's own (one box clip)."""
    _field._jit()
    globals()["_clip"] = _field._clip
    _KERNELS.compile()

# |sqrt(n2) - 1| < 1e-6 (the field's unit-direction test) without a square root
_N2_LO = (1.0 - 1e-6) ** 2
_N2_HI = (1.0 + 1e-6) ** 2

#: a coarse ray's table: its origin, 1 / step, first stored node; the cumulative values follow
_A, _INV, _NP, _H = range(4)
_NMETA = 4


@_kernel(fastmath=_REASSOC)
def _march_sum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, k0, k1):
    """Sum (float64) of the trilinear density at the float32 grid points g0 + k dg, k0 <= k < k1:
    the samples of the field's march, the same arithmetic (a reduction, vectorised by LLVM with
    gathers; the sample is written out here and in _march_cum: an inlined helper is not)."""
    sy = nx
    sz = nx * ny
    mx = np.float32(nx - 1)
    my = np.float32(ny - 1)
    mz = np.float32(nz - 1)
    zero = np.float32(0.0)
    acc = 0.0
    for k in range(k0, k1):
        kk = np.float32(k)
        gx = min(max(gx0 + kk * dx, zero), mx)
        gy = min(max(gy0 + kk * dy, zero), my)
        gz = min(max(gz0 + kk * dz, zero), mz)
        ix = min(np.int32(gx), np.int32(nx - 2))
        iy = min(np.int32(gy), np.int32(ny - 2))
        iz = min(np.int32(gz), np.int32(nz - 2))
        fx = gx - np.float32(ix)
        fy = gy - np.float32(iy)
        fz = gz - np.float32(iz)
        b = iz * sz + iy * sy + ix
        a0 = flat[b] + fx * (flat[b + 1] - flat[b])
        a1 = flat[b + sy] + fx * (flat[b + sy + 1] - flat[b + sy])
        a2 = flat[b + sz] + fx * (flat[b + sz + 1] - flat[b + sz])
        a3 = flat[b + sz + sy] + fx * (flat[b + sz + sy + 1] - flat[b + sz + sy])
        b0 = a0 + fy * (a1 - a0)
        b1 = a2 + fy * (a3 - a2)
        acc += np.float64(b0 + fz * (b1 - b0))
    return acc


@_kernel(fastmath={"contract"})
def _march_cum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, k0, k1, ds, acc, tab, q):
    """tab[q + 1 + k - k0] = acc + ds * (sum of the samples k0 .. k), k0 <= k < k1 (the table's
    cumulative values; scalar: a store in the loop keeps LLVM from vectorising the gathers)."""
    sy = nx
    sz = nx * ny
    mx = np.float32(nx - 1)
    my = np.float32(ny - 1)
    mz = np.float32(nz - 1)
    zero = np.float32(0.0)
    for k in range(k0, k1):
        kk = np.float32(k)
        gx = min(max(gx0 + kk * dx, zero), mx)
        gy = min(max(gy0 + kk * dy, zero), my)
        gz = min(max(gz0 + kk * dz, zero), mz)
        ix = min(np.int32(gx), np.int32(nx - 2))
        iy = min(np.int32(gy), np.int32(ny - 2))
        iz = min(np.int32(gz), np.int32(nz - 2))
        fx = gx - np.float32(ix)
        fy = gy - np.float32(iy)
        fz = gz - np.float32(iz)
        b = iz * sz + iy * sy + ix
        a0 = flat[b] + fx * (flat[b + 1] - flat[b])
        a1 = flat[b + sy] + fx * (flat[b + sy + 1] - flat[b + sy])
        a2 = flat[b + sz] + fx * (flat[b + sz + 1] - flat[b + sz])
        a3 = flat[b + sz + sy] + fx * (flat[b + sz + sy + 1] - flat[b + sz + sy])
        b0 = a0 + fy * (a1 - a0)
        b1 = a2 + fy * (a3 - a2)
        acc += ds * np.float64(b0 + fz * (b1 - b0))
        tab[q + 1 + k - k0] = acc
    return acc


@_kernel(inline="always")
def _march_setup(ox, oy, oz, ux, uy, uz, t0, t1, nsteps, geo):
    """Float32 start and step (grid units) of the nsteps midpoint march over [t0, t1], computed
    exactly as the field's march computes them; and the step length (m)."""
    ds = (t1 - t0) / nsteps
    s0 = t0 + 0.5 * ds
    gx0 = np.float32((ox + s0 * ux - geo[0]) * geo[6] - 0.5)
    gy0 = np.float32((oy + s0 * uy - geo[1]) * geo[7] - 0.5)
    gz0 = np.float32((oz + s0 * uz - geo[2]) * geo[8] - 0.5)
    return (gx0, gy0, gz0, np.float32(ds * ux * geo[6]), np.float32(ds * uy * geo[7]),
            np.float32(ds * uz * geo[8]), ds)


@_kernel()
def _march(ox, oy, oz, ux, uy, uz, t0, t1, nsteps, flat, nz, ny, nx, geo):
    """Density integral over [t0, t1] by the nsteps midpoint march (the field's march)."""
    gx0, gy0, gz0, dx, dy, dz, ds = _march_setup(ox, oy, oz, ux, uy, uz, t0, t1, nsteps, geo)
    return ds * _march_sum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, 0, nsteps)


@_kernel()
def _build_table(ox, oy, oz, ux, uy, uz, a, smin, e, n, flat, nz, ny, nx, geo, tab, b):
    """The table of one coarse ray in tab[b:]: the n-step midpoint march over [a, e] of the
    field's clamped extension (the march's arithmetic; the grid coordinates clamped, so outside
    the box the field continues constant across the faces), cumulative at the nodes npre .. n
    (from b + _NMETA); the nodes before the nearest distance served (smin) are only summed
    (vectorised)."""
    if not e > a:  # serves no pixel ray inside the box
        tab[b + _A] = a
        tab[b + _INV] = 0.0
        tab[b + _NP] = 0.0
        tab[b + _H] = 0.0
        tab[b + _NMETA] = 0.0
        tab[b + _NMETA + 1] = 0.0
        return
    gx0, gy0, gz0, dx, dy, dz, ds = _march_setup(ox, oy, oz, ux, uy, uz, a, e, n, geo)
    inv = 1.0 / ds
    npre = max(min(int((smin - a) * inv), n - 1), 0)
    acc = 0.0
    if npre > 0:
        acc = ds * _march_sum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, 0, npre)
    tab[b + _NMETA] = acc
    _march_cum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, npre, n, ds, acc, tab, b + _NMETA)
    tab[b + _A] = a
    tab[b + _INV] = inv
    tab[b + _NP] = npre
    tab[b + _H] = ds


@_kernel(inline="always")
def _interp(s, a, inv, npf, top, tab, q0):
    """Cumulative density integral at s of the coarse table with origin a, 1 / step inv, first
    stored node npf (float) and values from tab[q0 + npf]; linear between the nodes (clamped to
    its intervals npf .. top = n - 1: outside it, the end interval's line)."""
    x = (s - a) * inv
    j = int(min(max(x, npf), top))
    q = q0 + j
    t0 = tab[q]
    return t0 + (x - j) * (tab[q + 1] - t0)


@_kernel(inline="always")
def _far_end(ox, oy, oz, ux, uy, uz, dv, geo, inside):
    """(s*, tn) of a pixel ray: its path in the box is [tn, s*], s* = min(d, box exit); s* = 0:
    none (d = 0, or the ray misses the box)."""
    if dv == 0.0:
        return 0.0, 0.0
    if inside:
        px, py, pz = ox + dv * ux, oy + dv * uy, oz + dv * uz
        if geo[0] <= px <= geo[3] and geo[1] <= py <= geo[4] and geo[2] <= pz <= geo[5]:
            return dv, 0.0
    tn, tf = _clip(ox, oy, oz, ux, uy, uz, dv, geo)
    if tf > tn:
        return tf, tn
    return 0.0, 0.0


@_kernel()
def _k_image(o, u, d, dens, geo, rows, cols, i0row, fyrow, fxcol, n, kappa, sigma, out):
    """Optical depth of every pixel ray (out (H, W)). Returns 0 or an error code: 1 non-unit
    direction, 2 bad distance (< 0 or NaN), 3 non-finite origin."""
    H = d.shape[0]
    nI, nJ = rows.shape[0], cols.shape[0]
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    ox, oy, oz = o[0], o[1], o[2]
    if not (math.isfinite(ox) and math.isfinite(oy) and math.isfinite(oz)):
        return 3
    inside = geo[0] <= ox <= geo[3] and geo[1] <= oy <= geo[4] and geo[2] <= oz <= geo[5]
    # pass 1: each pixel's far end s* (into out), and for each coarse ray the range [a, e] of the
    # paths in the box of the pixels it serves (non-zero bilinear weight; a = 0 with the camera
    # inside) and their nearest end smin
    na = np.full((nI, nJ), math.inf)
    nmin = np.full((nI, nJ), math.inf)
    nmax = np.full((nI, nJ), -math.inf)
    ra = np.empty(nJ)   # this row's, per coarse column
    rmin = np.empty(nJ)
    rmax = np.empty(nJ)
    bad_u = False
    bad_d = False
    for r in range(H):
        ra[:] = math.inf
        rmin[:] = math.inf
        rmax[:] = -math.inf
        for cj in range(nJ):
            # the coarse column itself (served by cj alone), then the columns up to the next one
            # (served by cj and cj + 1)
            c0 = cols[cj]
            c1 = cols[cj + 1] if cj + 1 < nJ else c0 + 1
            for part in range(2):
                lo = c0 if part == 0 else c0 + 1
                hi = c0 + 1 if part == 0 else c1
                amin = math.inf
                smin = math.inf
                smax = -math.inf
                for c in range(lo, hi):
                    ux, uy, uz = u[r, c, 0], u[r, c, 1], u[r, c, 2]
                    bad_u |= not (_N2_LO < ux * ux + uy * uy + uz * uz < _N2_HI)
                    dv = d[r, c]
                    bad_d |= not (dv >= 0.0)
                    s, tn = _far_end(ox, oy, oz, ux, uy, uz, dv, geo, inside)
                    out[r, c] = s
                    if s > 0.0:
                        amin = min(amin, tn)
                        smin = min(smin, s)
                        smax = max(smax, s)
                ra[cj] = min(ra[cj], amin)
                rmin[cj] = min(rmin[cj], smin)
                rmax[cj] = max(rmax[cj], smax)
                if part == 1 and hi > lo:
                    ra[cj + 1] = min(ra[cj + 1], amin)
                    rmin[cj + 1] = min(rmin[cj + 1], smin)
                    rmax[cj + 1] = max(rmax[cj + 1], smax)
        if bad_u:
            return 1
        if bad_d:
            return 2
        # row r is served by coarse row i0row[r] (weight 1 - fy) and i0row[r] + 1 (weight fy)
        fy = fyrow[r]
        for ii in range(2):
            if (ii == 0 and fy < 1.0) or (ii == 1 and fy > 0.0):
                i = i0row[r] + ii
                for j in range(nJ):
                    na[i, j] = min(na[i, j], ra[j])
                    nmin[i, j] = min(nmin[i, j], rmin[j])
                    nmax[i, j] = max(nmax[i, j], rmax[j])
    # pass 2: coarse rows' tables two at a time, then the pixel rows between them
    rl = _NMETA + n + 1
    tab = np.zeros(2 * nJ * rl)
    top = n - 1.0
    for ci in range(nI):
        slot = ci % 2
        rr = rows[ci]
        for cj in range(nJ):
            cc = cols[cj]
            e = nmax[ci, cj]
            a = na[ci, cj] if e > 0.0 else 0.0
            # with the camera outside the box the entries are looked up too: store from a
            smin = nmin[ci, cj] if inside else a
            _build_table(ox, oy, oz, u[rr, cc, 0], u[rr, cc, 1], u[rr, cc, 2], a, smin, e, n, flat,
                         nz, ny, nx, geo, tab, (slot * nJ + cj) * rl)
        if ci == 0 and nI > 1:
            continue
        # the pixel rows of the band [rows[ci - 1], rows[ci]) (and the last row with the last band)
        i0 = ci - 1 if nI > 1 else 0
        r0 = rows[i0] if nI > 1 else 0
        r1 = rows[ci] + 1 if ci == nI - 1 else rows[ci]
        b0 = (i0 % 2) * nJ * rl
        b1 = (ci % 2) * nJ * rl if nI > 1 else b0
        for r in range(r0, r1):
            fy = fyrow[r]
            wy0 = 1.0 - fy
            for cj in range(max(nJ - 1, 1)):
                # the cell between coarse columns cj and cj + 1 (the last one: with the last column)
                cj1 = cj + 1 if nJ > 1 else cj
                c0 = cols[cj]
                c1 = cols[cj1] + 1 if cj1 == nJ - 1 else cols[cj1]
                if c1 <= c0:
                    c1 = c0 + 1
                q00 = b0 + cj * rl
                q01 = b0 + cj1 * rl
                q10 = b1 + cj * rl
                q11 = b1 + cj1 * rl
                a00, i00, p00, h00 = tab[q00 + _A], tab[q00 + _INV], tab[q00 + _NP], tab[q00 + _H]
                a01, i01, p01, h01 = tab[q01 + _A], tab[q01 + _INV], tab[q01 + _NP], tab[q01 + _H]
                a10, i10, p10, h10 = tab[q10 + _A], tab[q10 + _INV], tab[q10 + _NP], tab[q10 + _H]
                a11, i11, p11, h11 = tab[q11 + _A], tab[q11 + _INV], tab[q11 + _NP], tab[q11 + _H]
                g00 = q00 + _NMETA - int(p00)
                g01 = q01 + _NMETA - int(p01)
                g10 = q10 + _NMETA - int(p10)
                g11 = q11 + _NMETA - int(p11)
                # the coarsest table around (over the rays with a non-zero weight), per side
                hl = max(h00 if wy0 > 0.0 else 0.0, h10 if fy > 0.0 else 0.0)
                hr = max(h01 if wy0 > 0.0 else 0.0, h11 if fy > 0.0 else 0.0)
                for c in range(c0, c1):
                    s = out[r, c]
                    if s == 0.0:
                        continue
                    fx = fxcol[c]
                    wx0 = 1.0 - fx
                    v00 = _interp(s, a00, i00, p00, top, tab, g00)
                    v01 = _interp(s, a01, i01, p01, top, tab, g01)
                    v10 = _interp(s, a10, i10, p10, top, tab, g10)
                    v11 = _interp(s, a11, i11, p11, top, tab, g11)
                    tn = 0.0
                    if not inside:
                        tn = _clip(ox, oy, oz, u[r, c, 0], u[r, c, 1], u[r, c, 2], d[r, c], geo)[0]
                        v00 -= _interp(tn, a00, i00, p00, top, tab, g00)
                        v01 -= _interp(tn, a01, i01, p01, top, tab, g01)
                        v10 -= _interp(tn, a10, i10, p10, top, tab, g10)
                        v11 -= _interp(tn, a11, i11, p11, top, tab, g11)
                    hm = max(hl if wx0 > 0.0 else 0.0, hr if fx > 0.0 else 0.0)
                    if hm * n > kappa * (s - tn):
                        # a table much coarser than this ray's own march (a near surface beside
                        # far ones): march it
                        out[r, c] = sigma * _march(ox, oy, oz, u[r, c, 0], u[r, c, 1], u[r, c, 2], tn, s,
                                                   n, flat, nz, ny, nx, geo)
                    else:
                        out[r, c] = sigma * (wy0 * (wx0 * v00 + fx * v01) + fy * (wx0 * v10 + fx * v11))
    return 0


def _coarse_axis(n: int, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coarse indices (every stride-th, and the last), and for each pixel its lower coarse index
    and fraction towards the next."""
    idx = np.arange(0, n, stride, dtype=np.int64)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    px = np.arange(n, dtype=np.int64)
    if idx.size == 1:
        return idx, np.zeros(n, np.int64), np.zeros(n)
    lo = np.minimum(np.searchsorted(idx, px, side="right") - 1, idx.size - 2)
    frac = (px - idx[lo]) / (idx[lo + 1] - idx[lo])
    return idx, lo.astype(np.int64), frac.astype(np.float64)


#: a pixel whose surrounding tables' step exceeds _KAPPA times its own march's step is marched
_KAPPA = 2.0


def _count(name: str, v: Any, hi: int) -> int:
    if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 1 <= v <= hi):
        raise FogsimInputError(f"{name}={v!r}: expected an int in 1..{hi}")
    return int(v)


_ERRORS = {1: "directions: expected unit vectors (|u| = 1)",
           2: "distance_m: expected distances >= 0 m (inf for no surface), no NaN",
           3: "origin_m: expected finite coordinates in metres"}


def optical_depth_image(field: Any, origin_m: ArrayLike, directions: ArrayLike, distance_m: ArrayLike,
                        wavelength_nm: float | None = None, *, stride: int = 4, samples: int = 64) -> np.ndarray:
    """Optical depth (H, W) of every pixel ray of a camera through a ``FogField``.

    Parameters
    ----------
    field : FogField
    origin_m : (3,) array
        The camera centre in the field's world frame (every ray starts there).
    directions : (H, W, 3) array
        Unit world directions of the pixel rays (``ImageGeometry.world_directions``).
    distance_m : (H, W) array
        Distance along each ray to its surface, metres ``>= 0``; ``inf`` for the sky (the ray's
        optical depth through the whole box).
    wavelength_nm : float, optional
        Scales by the field's Angstrom law (``None``: its reference wavelength).
    stride : int
        Spacing of the coarse rays in pixels (both directions; the last row and column are
        coarse too). ``1``: every pixel is its own coarse ray (the ``samples``-step march).
    samples : int
        Steps of each coarse ray's table (``samples + 1`` nodes over the distances it serves).

    Returns
    -------
    numpy.ndarray
        (H, W) float64 optical depth (module docstring for the method).

    Notes
    -----
    With the defaults on a 2048 x 1024 camera (0.44 mrad a pixel) the transmittance is as close to
    the exact integrator's as the 64-step march's (max |dt| ~5e-4 on the benchmark fBm field) at
    about a fifth of its cost (``docs/heterogeneous.md#fast-camera-path``). The error grows as
    ``(stride / focal length)^2``: keep ``stride`` pixels to about 2 mrad.

    Examples
    --------
    >>> import numpy as np
    >>> from fogsim.physics import Fog
    >>> from fogsim.physics.field import FogField
    >>> f = FogField.constant(Fog.from_mor(150.0), (-500, -500, 0), (500, 500, 100))
    >>> u = np.zeros((2, 3, 3)); u[..., 0] = 1.0  # every ray along +x
    >>> tau = optical_depth_image(f, (0.0, 0.0, 1.5), u, np.full((2, 3), 150.0))
    >>> np.round(np.exp(-tau), 6)  # a constant field is a Fog
    array([[0.05, 0.05, 0.05],
           [0.05, 0.05, 0.05]])
    """
    from fogsim.physics.field import FogField
    from fogsim.physics.medium import angstrom_ratio

    if not isinstance(field, FogField):
        raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
    stride = _count("stride", stride, 1 << 16)
    samples = _count("samples", samples, 1 << 12)
    try:
        o = np.asarray(origin_m, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FogsimInputError(f"origin_m={origin_m!r}: expected (3,) world coordinates in metres") from None
    if o.shape != (3,):
        raise FogsimInputError(f"origin_m: expected (3,) world coordinates, got shape {np.shape(origin_m)}")
    u = np.asarray(directions)
    d = np.asarray(distance_m)
    if u.ndim != 3 or u.shape[2] != 3 or d.shape != u.shape[:2]:
        raise FogsimInputError(f"directions, distance_m: expected (H, W, 3) and (H, W), got shapes "
                               f"{u.shape} and {d.shape}")
    if u.dtype.kind not in "fiu" or d.dtype.kind not in "fiu":
        raise FogsimInputError("directions, distance_m: expected real numeric arrays")
    u = np.ascontiguousarray(u, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64)
    H, W = d.shape
    out = np.empty((H, W))
    if H == 0 or W == 0:
        return out
    rows, i0row, fyrow = _coarse_axis(H, stride)
    cols, _, fxcol = _coarse_axis(W, stride)
    sigma = field.fog.sigma_t_per_m * angstrom_ratio(field, wavelength_nm)
    _jit()
    err = _k_image(o, u, d, field.density, field._geo, rows, cols, i0row, fyrow, fxcol, samples,
                   _KAPPA, float(sigma), out)
    if err:
        raise FogsimInputError(_ERRORS[err])
    return out


__all__ = ["optical_depth_image"]
