r"""Heterogeneous 3-D fog fields: a :class:`~fogsim.physics.fog.Fog` times a voxel density grid.

A :class:`FogField` is the extinction field

.. math::  \sigma_t(\mathbf{x}, \lambda) = \sigma_{t,\mathrm{ref}}\,(\lambda/\lambda_0)^{-q}\,\rho(\mathbf{x})

with the reference :class:`~fogsim.physics.fog.Fog` (its extinction is the one where the relative
density :math:`\rho = 1`; albedo, HG ``g``, Angstrom exponent ``q``, LiDAR backscatter ``k`` and the
contrast its visibility was stated at are the field's) and :math:`\rho` an ``(nz, ny, nx)`` float32
grid :math:`\geq 0` spanning a world box (metres, ``z`` up). :math:`\rho` is trilinear with Mitsuba's
``gridvolume`` convention: voxel values sit at the cell centres, the field is clamped (constant)
in the half cells at the faces, and it is 0 outside the box. It satisfies
:class:`~fogsim.physics.medium.FogMedium`, so the image plan (:func:`fogsim.image.fog_image`), the
LiDAR plan and the path tracer (:meth:`FogField.mitsuba_medium`) all see the same fog; the path
tracer's :class:`fogsim.render.media.GridFog` *is* this class.

Optical depth (``docs/heterogeneous.md#the-integrator``)
--------------------------------------------------------
Each ray is clipped to the box (slab test), then integrated by one of two numba kernels
(``nogil``, ``cache=True``):

* ``steps=None`` (default) -- **exact**: a 3-D DDA walks the ray through the cells of the dual
  grid (the boxes between neighbouring cell centres, and the clamped half cells at the faces).
  Inside one such cell the trilinear field along the ray is a cubic polynomial in the distance
  ``s``, which 2-point Gauss-Legendre integrates exactly; the result is the exact integral of the
  trilinear field up to floating-point rounding (a constant field gives ``sigma_t * length`` to
  ~1e-15), at a cost proportional to the number of cells crossed.
* ``steps=n`` -- a fixed ``n``-step midpoint march over the clipped segment (the "64-step march"
  of real-time renderers): exact for a constant field, second-order otherwise, a fixed cost per
  ray, vectorised (float32 samples, float64 sums).

:meth:`FogField.sample_distance_m` inverts the cumulative optical depth of the same integrator
(Newton on the exact quartic inside the cell for ``steps=None``; linear inside the step for the
march). The ambient light model of the image plan is unchanged: uniform in-scattered airlight, for
which :math:`I = tR + (1 - t)L` with :math:`t = e^{-\tau}` is exact for any extinction field
(``docs/physics.md#atmospheric-scattering-model-koschmieder``).

Generators and time
-------------------
:func:`fbm_banks` (fBm value noise thresholded into banks), :func:`worley_patches` (cellular
patches), :func:`ground_fog` (exponential with a top: the voxelised
:class:`~fogsim.physics.heterogeneous.ExponentialHeightFog`), :func:`valley_fog` (fog pooled in a
valley of a terrain ``z_ground(x, y)``) and :func:`visibility_gradient` (a horizontal ramp between
two fogs) each return a :class:`FogField`; randomness comes only from an explicit
:class:`numpy.random.Generator`. :func:`advect` moves a field with the wind and diffuses it:
a uniform wind by a semi-Lagrangian shift, a wind field (array, callable or
:class:`StaggeredWind`), obstacles (``solid``), closed boxes and droplet settling by the
mass-conserving flux-form transport :class:`FogTransport` (``docs/heterogeneous.md#fog-that-moves``;
:func:`divergence_free_wind` turns a wind around the obstacles); :class:`FieldSequence` gives the
field at frame times so the frames of a sequence see the same drifting fog
(:mod:`fogsim.physics.drift` renders them for every sensor).

Numba is imported, and the kernels compiled (or loaded from numba's cache), on first use:
importing this module costs numpy only.

Examples
--------
>>> import numpy as np
>>> from fogsim.physics import Fog
>>> from fogsim.physics.field import FogField
>>> f = FogField(Fog.from_mor(150.0), np.ones((2, 2, 2), np.float32), (-500, -500, 0), (500, 500, 100))
>>> o, u = np.array([0.0, 0.0, 1.5]), np.array([1.0, 0.0, 0.0])
>>> round(float(np.exp(-f.optical_depth_along(o, u, 150.0))), 6)  # a constant field is a Fog
0.05
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import weakref
import zipfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fogsim._lazy_jit import LazyKernels
from fogsim.errors import FogsimInputError
from fogsim.physics.checks import int_scalar, real_array, real_scalar
from fogsim.physics.fog import Fog, lidar_backscatter_per_m_sr
from fogsim.physics.medium import angstrom_ratio, as_distances, as_points, check_rng, ray_batch

#: Format tag of :meth:`FogField.to_npz` files.
NPZ_FORMAT = "fogsim.FogField"
NPZ_VERSION = 1
#: Largest grid :meth:`FogField.from_npz` loads (voxels), against hostile headers.
MAX_NPZ_VOXELS = 512 ** 3
#: At most this many lattice points in one octave of :func:`fbm_banks`' value noise (800 MB).
MAX_NOISE_LATTICE_POINTS = 100_000_000
#: At most this many feature points in :func:`worley_patches`.
MAX_WORLEY_POINTS = 5_000_000

#: Largest size (m) of a generator's box (extent, centre, bottom, top, valley transition): a
#: bound well beyond any scene, so that huge finite values are refused instead of overflowing.
MAX_BOX_M = 1e7
#: LiDAR optical-depth table (FogField.lidar_beams(method="table")): the farthest point is at most
#: this many voxels (of the smaller horizontal size, and of the vertical size) from a table ray.
TABLE_LATERAL_VOXELS = 1.0
#: ... and the range nodes of a table ray are this many (smallest) voxels apart.
TABLE_STEP_VOXELS = 4.0
#: ... and at most this many metres apart (coarse grids: a node every 4 voxels of 5 m missed
#: the kinks of the trilinear field between them).
TABLE_STEP_M = 4.0
#: ... and a table cell whose centre ray's optical depth differs from the blend of its four
#: directions by more than this (at any range node) has its points traced exactly.
TABLE_TOLERANCE = 1e-3
#: ... and "auto" uses the table from this many points on (and when the points are at least twice
#: the table directions).
TABLE_MIN_POINTS = 4096

_GL = 0.5773502691896257  # 1/sqrt(3): 2-point Gauss-Legendre nodes at mid +- half/sqrt(3)

# ---------------------------------------------------------------------------------------------
# numba kernels, compiled on first use (importing this module does not import numba)
# ---------------------------------------------------------------------------------------------
_KERNELS = LazyKernels(globals())
_kernel = _KERNELS.register  # marks a kernel (compiled on first use by _jit)
_jit = _KERNELS.compile
# the transport kernels (fog that moves) compile separately, on the first conservative step
_TRANSPORT = LazyKernels(globals())
_tkernel = _TRANSPORT.register
_prange = range  # numba.prange once the transport kernels are compiled (parallel=True)


def _jit_transport() -> None:
    """Compile (or load) the transport kernels once; ``_prange`` becomes ``numba.prange`` first."""
    if not _TRANSPORT.ready:
        import numba

        globals()["_prange"] = numba.prange
    _TRANSPORT.compile()


_REASSOC = {"reassoc", "contract", "nsz", "arcp"}  # vectorised sums; inf and NaN keep their meaning


def _over_threads(n: int, run: Any) -> int:
    """``run(lo, hi)`` (a ray kernel on rays lo..hi, returning an error code) over all n rays: in
    chunks of 1024 on the threads numba uses, since the kernels release the GIL (many chunks, not
    one per thread: rays into the sky end early, rays to the ground late); the largest error code."""
    import numba

    threads = max(1, min(int(numba.get_num_threads()), n // 2048))
    if threads == 1:
        return run(0, n)
    from concurrent.futures import ThreadPoolExecutor

    cuts = list(range(0, n, 1024)) + [n]
    with ThreadPoolExecutor(threads) as ex:
        return max(ex.map(run, cuts[:-1], cuts[1:]))


@_kernel()
def _check_rays(o, u, d):
    """0, or an error code: 1 non-unit direction, 2 bad distance (< 0 or NaN), 3 non-finite
    origin (branch-free reductions over each array's own rows, so they vectorise)."""
    bad = False
    for i in range(u.shape[0]):
        ux, uy, uz = u[i, 0], u[i, 1], u[i, 2]
        bad |= not (abs(math.sqrt(ux * ux + uy * uy + uz * uz) - 1.0) < 1e-6)
    if bad:
        return 1
    for i in range(d.shape[0]):
        bad |= not (d[i] >= 0.0)
    if bad:
        return 2
    for i in range(o.shape[0]):
        bad |= not (math.isfinite(o[i, 0]) and math.isfinite(o[i, 1]) and math.isfinite(o[i, 2]))
    if bad:
        return 3
    return 0


@_kernel()
def _clip(ox, oy, oz, ux, uy, uz, d, geo):
    """[tn, tf] of the ray [0, d] inside the box (slab test; tf <= tn: it misses)."""
    tn = 0.0
    tf = d
    for a in range(3):
        o_a = ox if a == 0 else (oy if a == 1 else oz)
        u_a = ux if a == 0 else (uy if a == 1 else uz)
        lo, hi = geo[a], geo[3 + a]
        if u_a != 0.0:
            inv = 1.0 / u_a
            t0 = (lo - o_a) * inv
            t1 = (hi - o_a) * inv
            if t0 > t1:
                t0, t1 = t1, t0
            tn = max(tn, t0)
            tf = min(tf, t1)
        elif o_a < lo or o_a > hi:
            return 0.0, -1.0
    return tn, tf


@_kernel()
def _piece(A, B, t, n):
    """Index of the dual cell (between cell centres c and c + 1; -1 and n - 1 are the clamped
    half cells) that the line g = A + B s occupies just after s = t."""
    g = A + B * t
    c = math.ceil(g) - 1.0 if B < 0.0 else math.floor(g)
    c = max(c, -1.0)
    c = min(c, n - 1.0)
    return int(c)


@_kernel()
def _next_crossing(A, invB, B, c, n):
    """Distance at which g = A + B s leaves dual cell c (inf: it never does); invB = 1 / B."""
    if B > 0.0:
        if c + 1 <= n - 1:
            return (c + 1 - A) * invB
        return math.inf
    if B < 0.0:
        if c >= 0:
            return (c - A) * invB
        return math.inf
    return math.inf


@_kernel()
def _frac(A, B, i, s):
    f = A + B * s - i
    if f < 0.0:
        return 0.0
    if f > 1.0:
        return 1.0
    return f


@_kernel()
def _cell_value(s, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz):
    """Trilinear value at distance s from the 8 corners cc of one cell."""
    fx = _frac(Ax, Bx, ix, s)
    fy = _frac(Ay, By, iy, s)
    fz = _frac(Az, Bz, iz, s)
    a0 = cc[0] + fx * (cc[1] - cc[0])
    a1 = cc[2] + fx * (cc[3] - cc[2])
    a2 = cc[4] + fx * (cc[5] - cc[4])
    a3 = cc[6] + fx * (cc[7] - cc[6])
    b0 = a0 + fy * (a1 - a0)
    b1 = a2 + fy * (a3 - a2)
    return b0 + fz * (b1 - b0)


@_kernel()
def _gl2(t0, t1, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz):
    """Exact integral over [t0, t1] of the cubic trilinear restriction (2-point Gauss-Legendre)."""
    h = 0.5 * (t1 - t0)
    m = t0 + h
    off = h * _GL
    return h * (_cell_value(m - off, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz) +
                _cell_value(m + off, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz))


@_kernel(fastmath={"contract"})
def _solve_in_cell(t, te, r, seg, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz):
    """s in [t, te] with the integral over [t, s] equal to r (0 <= r <= seg): safeguarded Newton
    on the exact quartic (the integral by Gauss-Legendre, the derivative the field value)."""
    lo, hi = t, te
    s = t + (te - t) * (r / seg) if seg > 0.0 else t
    for _ in range(60):
        F = _gl2(t, s, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz)
        diff = F - r
        if diff < 0.0:
            lo = s
        else:
            hi = s
        if abs(diff) <= 1e-14 * r or hi - lo <= 1e-13 * (te - t):
            break
        f = _cell_value(s, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz)
        sn = s - diff / f if f > 0.0 else 0.5 * (lo + hi)
        if not (lo < sn < hi):
            sn = 0.5 * (lo + hi)
        s = sn
    return s


@_kernel(fastmath={"contract"})
def _exact_ray(ox, oy, oz, ux, uy, uz, t, tf, flat, nz, ny, nx, geo, target, rec_s=None, rec=None):
    """Integral of the density along the ray over [t, tf] (cell-exact DDA); with target >= 0 it
    stops where the integral reaches target and returns (target, s), else (integral, inf). flat:
    the (nz, ny, nx) grid raveled. With rec_s (sorted distances in [t, tf]) it also records, for
    each, the integral from t and the density there: rec[j, 0], rec[j, 1] (the LiDAR's
    sensor-centred table; numba prunes the recording when rec_s is None).

    The one DDA of the module (optical depths, free-flight sampling, LiDAR beams). Branch-free
    stepping: every axis whose crossing is reached advances (a select, not a branch: which axis
    comes next is data, a branch on it mispredicts); cell indices as floats (no int round trips),
    the grid read through an unsigned flat index (no negative-index wraparound); FMA contraction."""
    Ax = (ox - geo[0]) * geo[6] - 0.5
    Ay = (oy - geo[1]) * geo[7] - 0.5
    Az = (oz - geo[2]) * geo[8] - 0.5
    Bx, By, Bz = ux * geo[6], uy * geo[7], uz * geo[8]
    iBx = 1.0 / Bx if Bx != 0.0 else 0.0
    iBy = 1.0 / By if By != 0.0 else 0.0
    iBz = 1.0 / Bz if Bz != 0.0 else 0.0
    cx, cy, cz = _piece(Ax, Bx, t, nx), _piece(Ay, By, t, ny), _piece(Az, Bz, t, nz)
    tx = _next_crossing(Ax, iBx, Bx, cx, nx)
    ty = _next_crossing(Ay, iBy, By, cy, ny)
    tz = _next_crossing(Az, iBz, Bz, cz, nz)
    # the crossing out of dual cell c is at (c + k) / B (k = 1 - A going up, -A going down); past
    # the last cell that is beyond the box, so beyond tf (the ray is clipped to the box)
    stx = 1.0 if Bx > 0.0 else -1.0
    sty = 1.0 if By > 0.0 else -1.0
    stz = 1.0 if Bz > 0.0 else -1.0
    kx = (1.0 if Bx > 0.0 else 0.0) - Ax
    ky = (1.0 if By > 0.0 else 0.0) - Ay
    kz = (1.0 if Bz > 0.0 else 0.0) - Az
    fx, fy, fz = np.float64(cx), np.float64(cy), np.float64(cz)
    mx, my, mz = nx - 2.0, ny - 2.0, nz - 2.0
    sy = np.float64(nx)
    sz = np.float64(nx * ny)
    uy_, uz_, one = np.uint64(nx), np.uint64(nx * ny), np.uint64(1)
    acc = 0.0
    j = 0
    while True:
        te = min(min(tx, ty), min(tz, tf))
        ix = min(max(fx, 0.0), mx)
        iy = min(max(fy, 0.0), my)
        iz = min(max(fz, 0.0), mz)
        b = np.uint64(iz * sz + iy * sy + ix)
        cc = (np.float64(flat[b]), np.float64(flat[b + one]),
              np.float64(flat[b + uy_]), np.float64(flat[b + uy_ + one]),
              np.float64(flat[b + uz_]), np.float64(flat[b + uz_ + one]),
              np.float64(flat[b + uz_ + uy_]), np.float64(flat[b + uz_ + uy_ + one]))
        seg = _gl2(t, te, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz) if te > t else 0.0
        if rec_s is not None:
            while j < rec_s.shape[0] and (rec_s[j] <= te or te >= tf):
                sj = min(max(rec_s[j], t), te)
                rec[j, 0] = acc + (_gl2(t, sj, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz) if sj > t else 0.0)
                rec[j, 1] = _cell_value(sj, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz)
                j += 1
        if target >= 0.0 and acc + seg >= target:
            return target, _solve_in_cell(t, te, target - acc, seg, cc, Ax, Bx, ix, Ay, By, iy, Az, Bz, iz)
        acc += seg
        if te >= tf:
            break
        t = max(t, te)
        px, py, pz = tx <= te, ty <= te, tz <= te
        fx = fx + stx if px else fx
        fy = fy + sty if py else fy
        fz = fz + stz if pz else fz
        tx = (fx + kx) * iBx if px else tx
        ty = (fy + ky) * iBy if py else ty
        tz = (fz + kz) * iBz if pz else tz
    return acc, math.inf


@_kernel(fastmath=_REASSOC)
def _march_sum(flat, nz, ny, nx, gx0, gy0, gz0, dx, dy, dz, nsteps):
    """Sum of the trilinear density (``flat``: the (nz, ny, nx) grid raveled) at g0 + k dg,
    k < nsteps (float32 samples, float64 sum; vectorised by LLVM with gathers)."""
    sy = nx
    sz = nx * ny
    mx = np.float32(nx - 1)
    my = np.float32(ny - 1)
    mz = np.float32(nz - 1)
    zero = np.float32(0.0)
    acc = np.float32(0.0)
    for k in range(nsteps):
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
        acc += b0 + fz * (b1 - b0)
    return np.float64(acc)


@_kernel()
def _k_tau(o, u, d, dens, geo, nsteps, out):
    """Density integral of every ray (out[i]); nsteps 0: exact, else an nsteps midpoint march.
    o, u, d have 1 or len(out) rows. Returns 0 or an error code (_check_rays)."""
    err = _check_rays(o, u, d)
    if err != 0:
        return err
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    n = out.shape[0]
    mo, mu, md = o.shape[0] > 1, u.shape[0] > 1, d.shape[0] > 1
    for i in range(n):
        io = i if mo else 0
        iu = i if mu else 0
        ox, oy, oz = o[io, 0], o[io, 1], o[io, 2]
        ux, uy, uz = u[iu, 0], u[iu, 1], u[iu, 2]
        tn, tf = _clip(ox, oy, oz, ux, uy, uz, d[i if md else 0], geo)
        if not tf > tn:
            out[i] = 0.0
            continue
        if nsteps == 0:
            out[i] = _exact_ray(ox, oy, oz, ux, uy, uz, tn, tf, flat, nz, ny, nx, geo, -1.0)[0]
        else:
            ds = (tf - tn) / nsteps
            s0 = tn + 0.5 * ds
            gx0 = np.float32((ox + s0 * ux - geo[0]) * geo[6] - 0.5)
            gy0 = np.float32((oy + s0 * uy - geo[1]) * geo[7] - 0.5)
            gz0 = np.float32((oz + s0 * uz - geo[2]) * geo[8] - 0.5)
            out[i] = ds * _march_sum(flat, nz, ny, nx, gx0, gy0, gz0, np.float32(ds * ux * geo[6]),
                                     np.float32(ds * uy * geo[7]), np.float32(ds * uz * geo[8]), nsteps)
    return 0


@_kernel()
def _k_tau_profile(o, u, s, dens, geo, out, rs, rec):
    """Density integral from the origin o (1 row) along every ray u[i] to each of the sorted
    distances s (one exact DDA per ray, recording at the distances): out[i, k]. rs (K,) and
    rec (K, 2) are scratch. Returns 0 or an error code (_check_rays)."""
    err = _check_rays(o, u, s)
    if err != 0:
        return err
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    ns = s.shape[0]
    ox, oy, oz = o[0, 0], o[0, 1], o[0, 2]
    for i in range(u.shape[0]):
        ux, uy, uz = u[i, 0], u[i, 1], u[i, 2]
        tn, tf = _clip(ox, oy, oz, ux, uy, uz, s[ns - 1], geo)
        if not tf > tn:
            out[i, :] = 0.0
            continue
        for k in range(ns):
            rs[k] = min(max(s[k], tn), tf)
        _exact_ray(ox, oy, oz, ux, uy, uz, tn, tf, flat, nz, ny, nx, geo, -1.0, rs, rec)
        for k in range(ns):
            out[i, k] = rec[k, 0] if s[k] > tn else 0.0
    return 0


@_kernel()
def _trilinear_point(dens, gx, gy, gz):
    nz, ny, nx = dens.shape
    gx = min(max(gx, 0.0), nx - 1.0)
    gy = min(max(gy, 0.0), ny - 1.0)
    gz = min(max(gz, 0.0), nz - 1.0)
    ix = min(int(gx), nx - 2)
    iy = min(int(gy), ny - 2)
    iz = min(int(gz), nz - 2)
    fx, fy, fz = gx - ix, gy - iy, gz - iz
    a0 = dens[iz, iy, ix] + fx * (np.float64(dens[iz, iy, ix + 1]) - dens[iz, iy, ix])
    a1 = dens[iz, iy + 1, ix] + fx * (np.float64(dens[iz, iy + 1, ix + 1]) - dens[iz, iy + 1, ix])
    a2 = dens[iz + 1, iy, ix] + fx * (np.float64(dens[iz + 1, iy, ix + 1]) - dens[iz + 1, iy, ix])
    a3 = dens[iz + 1, iy + 1, ix] + fx * (np.float64(dens[iz + 1, iy + 1, ix + 1]) - dens[iz + 1, iy + 1, ix])
    b0 = a0 + fy * (a1 - a0)
    b1 = a2 + fy * (a3 - a2)
    return b0 + fz * (b1 - b0)


@_kernel()
def _trilinear_point_zero(dens, gx, gy, gz):
    """Trilinear at index point (gx, gy, gz) with 0 in the ghost cells beyond the faces."""
    nz, ny, nx = dens.shape
    fx, fy, fz = math.floor(gx), math.floor(gy), math.floor(gz)
    tx, ty, tz = gx - fx, gy - fy, gz - fz
    x0, y0, z0 = int(fx), int(fy), int(fz)
    acc = 0.0
    for dz in range(2):
        zi = z0 + dz
        if zi < 0 or zi > nz - 1:
            continue
        wz = tz if dz else 1.0 - tz
        for dy in range(2):
            yi = y0 + dy
            if yi < 0 or yi > ny - 1:
                continue
            wy = ty if dy else 1.0 - ty
            for dx in range(2):
                xi = x0 + dx
                if xi < 0 or xi > nx - 1:
                    continue
                wx = tx if dx else 1.0 - tx
                acc += wz * wy * wx * dens[zi, yi, xi]
    return acc


@_kernel()
def _k_sample(o, u, target, dens, geo, nsteps, out):
    """Distance along each ray where the density integral reaches target[i] (inf: never)."""
    err = _check_rays(o, u, np.zeros(1))
    if err != 0:
        return err
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    n = out.shape[0]
    mo, mu = o.shape[0] > 1, u.shape[0] > 1
    for i in range(n):
        io = i if mo else 0
        iu = i if mu else 0
        ox, oy, oz = o[io, 0], o[io, 1], o[io, 2]
        ux, uy, uz = u[iu, 0], u[iu, 1], u[iu, 2]
        tn, tf = _clip(ox, oy, oz, ux, uy, uz, math.inf, geo)
        out[i] = math.inf
        if not tf > tn:
            continue
        if nsteps == 0:
            out[i] = _exact_ray(ox, oy, oz, ux, uy, uz, tn, tf, flat, nz, ny, nx, geo, target[i])[1]
            continue
        ds = (tf - tn) / nsteps
        acc = 0.0
        for k in range(nsteps):
            s = tn + (k + 0.5) * ds
            v = _trilinear_point(dens, (ox + s * ux - geo[0]) * geo[6] - 0.5,
                                 (oy + s * uy - geo[1]) * geo[7] - 0.5,
                                 (oz + s * uz - geo[2]) * geo[8] - 0.5)
            if acc + v * ds >= target[i] and v > 0.0:
                out[i] = tn + k * ds + (target[i] - acc) / v
                break
            acc += v * ds
    return 0


@_kernel()
def _density_point(x, y, z, dens, geo):
    """Trilinear density at a world point, 0 outside the box (faces included)."""
    if not (geo[0] <= x <= geo[3] and geo[1] <= y <= geo[4] and geo[2] <= z <= geo[5]):
        return 0.0
    return _trilinear_point(dens, (x - geo[0]) * geo[6] - 0.5, (y - geo[1]) * geo[7] - 0.5,
                            (z - geo[2]) * geo[8] - 0.5)


@_kernel()
def _k_points(p, dens, geo, out):
    """Trilinear density at points (N, 3), 0 outside the box (faces included)."""
    for i in range(p.shape[0]):
        out[i] = _density_point(p[i, 0], p[i, 1], p[i, 2], dens, geo)


@_kernel()
def _k_beams(p, rot, org, s_near, sigma, dens, geo, tau, alpha):
    """LiDAR beams in one pass: point i (row i of p, sensor frame, any real dtype) is the beam
    from the sensor at org (world frame) along rot @ p_i / |rot @ p_i| (rot @ (1, 0, 0) for the
    origin) to distance |p_i|. tau[i] = sigma * the exact density integral along it
    (_exact_ray; 0 outside the box), alpha[i] = sigma * the density s_near along it."""
    ox, oy, oz = org[0], org[1], org[2]
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    for i in range(p.shape[0]):
        ux, uy, uz, r = _beam_dir(p, i, rot)
        tn, tf = _clip(ox, oy, oz, ux, uy, uz, r, geo)
        tau[i] = sigma * _exact_ray(ox, oy, oz, ux, uy, uz, tn, tf, flat, nz, ny, nx, geo, -1.0)[0] if tf > tn else 0.0
        alpha[i] = sigma * _density_point(ox + s_near * ux, oy + s_near * uy, oz + s_near * uz, dens, geo)


@_kernel()
def _beam_dir(p, i, rot):
    """World direction (unit) and range of point i (sensor frame): rot @ p_i / |p_i|."""
    x, y, z = np.float64(p[i, 0]), np.float64(p[i, 1]), np.float64(p[i, 2])
    r = math.sqrt(x * x + y * y + z * z)
    if not r > 0.0:
        x, y, z = 1.0, 0.0, 0.0
    ux = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2] * z
    uy = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2] * z
    uz = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2] * z
    inv = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    return ux * inv, uy * inv, uz * inv, r


@_kernel()
def _k_table_dirs(p, rot, org, geo, pa, pz, pr):
    """Table pass 1: per point the pseudo-azimuth of its world direction (the 'diamond angle'
    in [0, 4): one division, no atan2), its z component and its range inside the box (the beam
    clipped at the box exit). Returns (min z, max z, max range)."""
    zlo, zhi, rmax = math.inf, -math.inf, 0.0
    for i in range(p.shape[0]):
        ux, uy, uz, r = _beam_dir(p, i, rot)
        tn, tf = _clip(org[0], org[1], org[2], ux, uy, uz, r, geo)
        r = tf if tf > tn else 0.0
        ax, ay = abs(ux), abs(uy)
        sxy = ax + ay
        q = 0.0
        if sxy > 0.0:  # quadrant 0: ay, 1: 1 + ax, 2: 2 + ay, 3: 3 + ax (over ax + ay)
            q = (ay / sxy) if uy >= 0.0 and ux >= 0.0 else (
                1.0 + ax / sxy if uy >= 0.0 else (2.0 + ay / sxy if ux < 0.0 else 3.0 + ax / sxy))
        pa[i] = q
        pz[i] = uz
        pr[i] = r
        zlo = min(zlo, uz)
        zhi = max(zhi, uz)
        rmax = max(rmax, r)
    return zlo, zhi, rmax


@_kernel()
def _k_table_bins(pa, pz, pr, na, ne, z0, idz, base, rneed, crange):
    """Table pass 2: per point the table cell (base = row * (na + 1) + column; pa, pz become
    the fractional position in it), the range each table direction must reach (the farthest
    point in the four cells around it) and the farthest point of each cell (crange[base])."""
    sa = na * 0.25
    nc = na + 1  # columns: the last one is the first again (pseudo-azimuth 4 = 0), no wrap
    for i in range(pa.shape[0]):
        ga = pa[i] * sa
        ia = min(int(ga), na - 1)
        gz = (pz[i] - z0) * idz
        iz = min(max(int(gz), 0), ne - 2)
        pa[i] = min(max(ga - ia, 0.0), 1.0)
        pz[i] = min(max(gz - iz, 0.0), 1.0)
        d0 = iz * nc + ia
        base[i] = d0
        r = pr[i]
        crange[d0] = max(crange[d0], r)
        rneed[d0] = max(rneed[d0], r)
        rneed[d0 + 1] = max(rneed[d0 + 1], r)
        rneed[d0 + nc] = max(rneed[d0 + nc], r)
        rneed[d0 + nc + 1] = max(rneed[d0 + nc + 1], r)


@_kernel()
def _table_direction(d, na, z0, dz):
    """The world direction of table node d (row d // (na + 1) at z = z0 + row dz, column
    d % (na + 1) at pseudo-azimuth 4 column / na; column na is column 0 again)."""
    row = d // (na + 1)
    return _table_direction_at(4.0 * (d - row * (na + 1)) / na, z0 + row * dz)


@_kernel()
def _table_direction_at(q, uz):
    """The world direction of pseudo-azimuth q in [0, 4] (4 is 0 again) and z component uz."""
    q = q if q < 4.0 else 0.0
    uz = min(max(uz, -1.0), 1.0)
    quad = min(int(q), 3)
    f = q - quad
    if quad == 0:
        x, y = 1.0 - f, f
    elif quad == 1:
        x, y = -f, 1.0 - f
    elif quad == 2:
        x, y = f - 1.0, -f
    else:
        x, y = f, f - 1.0
    c = math.sqrt(max(1.0 - uz * uz, 0.0)) / math.sqrt(x * x + y * y)
    return x * c, y * c, uz


@_kernel()
def _k_table_build(rneed, na, z0, dz, org, step, s_near, sigma, dens, geo, offs, tend, alpha_d):
    """Table pass 3: trace every needed table direction from the sensor once with the exact DDA
    (_exact_ray, recording), up to its rneed (or the box exit): sigma * the optical depth and
    sigma * the density at the range nodes 0, step, 2 step, ... and at the end (tend[d]); node k
    of direction d is row offs[d] + k. alpha_d: sigma * the density s_near along it."""
    ox, oy, oz = org[0], org[1], org[2]
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    nd = rneed.shape[0]
    offs[0] = 0
    kmax = 0
    for d in range(nd):
        n = 0
        tend[d] = 0.0
        if rneed[d] > 0.0:  # a direction some point uses: at least 2 nodes (0 beyond the box)
            ux, uy, uz = _table_direction(d, na, z0, dz)
            tn, tf = _clip(ox, oy, oz, ux, uy, uz, rneed[d], geo)
            n = 2
            if tf > tn:
                tend[d] = tf
                n = max(int(math.ceil(tf / step)) + 1, 2)
        offs[d + 1] = offs[d] + n
        kmax = max(kmax, n)
    tab = np.empty((offs[nd], 2))
    rs = np.empty(kmax)
    for d in range(nd):
        n = offs[d + 1] - offs[d]
        ux, uy, uz = _table_direction(d, na, z0, dz)
        alpha_d[d] = sigma * _density_point(ox + s_near * ux, oy + s_near * uy, oz + s_near * uz, dens, geo)
        if n == 0:
            continue
        tf = tend[d]
        o = offs[d]
        rec = tab[o:o + n]
        if not tf > 0.0:
            rec[:] = 0.0
            continue
        for k in range(n):
            rs[k] = min(k * step, tf)
        _exact_ray(ox, oy, oz, ux, uy, uz, 0.0, tf, flat, nz, ny, nx, geo, -1.0, rs[:n], rec)
        for k in range(n):
            rec[k, 0] *= sigma
            rec[k, 1] *= sigma
    return tab


@_kernel()
def _table_tau(d, r, offs, tab, tend, step, istep):
    """sigma * the optical depth to range r along table direction d: cubic Hermite between the
    range nodes (values and derivatives: the optical depth and the extinction), the end node at
    the direction's exit; beyond it (a point's own beam leaves the box later) continued with the
    extinction at the exit, so that the blend of four directions stays smooth across the face."""
    o = offs[d]
    te = tend[d]
    s = min(r, te)
    ex = max(r - te, 0.0)
    k = min(int(s * istep), offs[d + 1] - o - 2)  # branch-free (the loop vectorises): n >= 2
    s0 = k * step
    h = min(s0 + step, te) - s0
    t = min(max((s - s0) / max(h, 1e-300), 0.0), 1.0)
    t2 = t * t
    t3 = t2 * t
    j = o + k
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * tab[j, 0] + (t3 - 2.0 * t2 + t) * h * tab[j, 1] +
            (3.0 * t2 - 2.0 * t3) * tab[j + 1, 0] + ((t3 - t2) * h + ex) * tab[j + 1, 1])


@_kernel()
def _k_table_lookup(pr, base, fa, fz, na, offs, tab, tend, step, alpha_d, tau, alpha):
    """Table pass 4: per point the bilinear blend (in pseudo-azimuth and z) of the four table
    directions around it, each at the point's range (_table_tau); alpha the same blend of
    alpha_d."""
    istep = 1.0 / step
    nc = na + 1
    for i in range(pr.shape[0]):
        d0 = base[i]
        d1 = d0 + 1
        a, b = fa[i], fz[i]
        w00, w01 = (1.0 - a) * (1.0 - b), a * (1.0 - b)
        w10, w11 = (1.0 - a) * b, a * b
        r = pr[i]
        tau[i] = (w00 * _table_tau(d0, r, offs, tab, tend, step, istep) +
                  w01 * _table_tau(d1, r, offs, tab, tend, step, istep) +
                  w10 * _table_tau(d0 + nc, r, offs, tab, tend, step, istep) +
                  w11 * _table_tau(d1 + nc, r, offs, tab, tend, step, istep))
        alpha[i] = w00 * alpha_d[d0] + w01 * alpha_d[d1] + w10 * alpha_d[d0 + nc] + w11 * alpha_d[d1 + nc]


@_kernel()
def _k_table_check(crange, na, z0, dz, org, step, sigma, dens, geo, offs, tab, tend, tol, bad):
    """Table pass 5 (the error estimate): per table cell that holds points, trace the ray
    through its centre (the point of the cell farthest from its four directions, where the
    bilinear blend's error is largest) with the exact DDA up to the cell's farthest point and
    compare its optical depth at every range node, every midpoint between two (where the cubic
    Hermite in range errs most) and that point with the blend the lookup gives there; bad[c] = 1 where they differ by more than tol (those points are traced
    exactly). Returns the number of bad cells."""
    ox, oy, oz = org[0], org[1], org[2]
    nz, ny, nx = dens.shape
    flat = dens.ravel()
    nc = na + 1
    istep = 1.0 / step
    kmax = 2
    for c in range(crange.shape[0]):  # sized by the traced length (clipped to the box), not the range
        if crange[c] > 0.0:
            row = c // nc
            ux, uy, uz = _table_direction_at(4.0 * (c - row * nc + 0.5) / na, z0 + (row + 0.5) * dz)
            tn, tf = _clip(ox, oy, oz, ux, uy, uz, crange[c], geo)
            if tf > tn:
                kmax = max(kmax, int(math.ceil(2.0 * tf / step)) + 2)
    rs = np.empty(kmax)
    rec = np.empty((kmax, 2))
    nbad = 0
    for c in range(crange.shape[0]):
        bad[c] = 0
        r = crange[c]
        if not r > 0.0:
            continue
        row = c // nc
        ux, uy, uz = _table_direction_at(4.0 * (c - row * nc + 0.5) / na, z0 + (row + 0.5) * dz)
        tn, tf = _clip(ox, oy, oz, ux, uy, uz, r, geo)
        n = 1
        if tf > tn:  # the range nodes and the midpoints between them (the Hermite's error)
            n = max(int(math.ceil(2.0 * tf / step)) + 1, 2)
            for k in range(n):
                rs[k] = min(0.5 * k * step, tf)
            _exact_ray(ox, oy, oz, ux, uy, uz, 0.0, tf, flat, nz, ny, nx, geo, -1.0, rs[:n], rec[:n])
        else:
            rs[0] = 0.0
            rec[0, 0] = 0.0
        worst = 0.0
        for k in range(n + 1):  # the nodes, then the cell's farthest point (beyond the exit: flat)
            s = rs[k] if k < n else r
            exact = sigma * rec[min(k, n - 1), 0]
            blend = 0.25 * (_table_tau(c, s, offs, tab, tend, step, istep) +
                            _table_tau(c + 1, s, offs, tab, tend, step, istep) +
                            _table_tau(c + nc, s, offs, tab, tend, step, istep) +
                            _table_tau(c + nc + 1, s, offs, tab, tend, step, istep))
            worst = max(worst, abs(blend - exact))
        if worst > tol:
            bad[c] = 1
            nbad += 1
    return nbad


@_kernel()
def _k_shift_x(src, j, w, x0, x1, off, out):
    """One axis of the semi-Lagrangian backtrace of a uniform displacement, along x (the last
    axis): out[z, y, x] = w[x, 0] src[z, y, j[x, 0]] + w[x, 1] src[z, y, j[x, 1]]; on the
    interior x0 <= x < x1 the taps are x + off, x + off + 1 with the weights of x0 (contiguous)."""
    nz, ny, nx = out.shape
    a, b = w[x0, 0], w[x0, 1]
    for z in range(nz):
        for y in range(ny):
            row, dst = src[z, y], out[z, y]
            for x in range(x0):
                dst[x] = w[x, 0] * row[j[x, 0]] + w[x, 1] * row[j[x, 1]]
            for x in range(x0, x1):
                dst[x] = a * row[x + off] + b * row[x + off + 1]
            for x in range(x1, nx):
                dst[x] = w[x, 0] * row[j[x, 0]] + w[x, 1] * row[j[x, 1]]


@_kernel()
def _k_shift_rows(src, j, w, axis, out):
    """The same along y (axis 1) or z (axis 0): whole rows of x at a time (contiguous)."""
    nz, ny, nx = out.shape
    for z in range(nz):
        for y in range(ny):
            i = z if axis == 0 else y
            j0, j1, w0, w1 = j[i, 0], j[i, 1], w[i, 0], w[i, 1]
            z0, y0 = (j0, y) if axis == 0 else (z, j0)
            z1, y1 = (j1, y) if axis == 0 else (z, j1)
            if w1 == 0.0:
                for x in range(nx):
                    out[z, y, x] = w0 * src[z0, y0, x]
            else:
                for x in range(nx):
                    out[z, y, x] = w0 * src[z0, y0, x] + w1 * src[z1, y1, x]


@_kernel()
def _k_backtrace(src, disp, mode, out):
    """out at each cell centre = src trilinear at (centre - disp[cell]) in index units; mode 0
    clamp, 1 zero outside the box, 2 periodic (a spatially varying wind)."""
    nz, ny, nx = out.shape
    for z in range(nz):
        for y in range(ny):
            for x in range(nx):
                gz = z - disp[z, y, x, 2]
                gy = y - disp[z, y, x, 1]
                gx = x - disp[z, y, x, 0]
                if mode == 1:  # clear air in ghost cells beyond the faces (as _taps)
                    out[z, y, x] = _trilinear_point_zero(src, gx, gy, gz)
                elif mode == 2:
                    fx, fy, fz = math.floor(gx), math.floor(gy), math.floor(gz)
                    tx, ty, tz = gx - fx, gy - fy, gz - fz
                    x0, y0, z0 = int(fx) % nx, int(fy) % ny, int(fz) % nz
                    x1, y1, z1 = (x0 + 1) % nx, (y0 + 1) % ny, (z0 + 1) % nz
                    a0 = src[z0, y0, x0] + tx * (src[z0, y0, x1] - src[z0, y0, x0])
                    a1 = src[z0, y1, x0] + tx * (src[z0, y1, x1] - src[z0, y1, x0])
                    a2 = src[z1, y0, x0] + tx * (src[z1, y0, x1] - src[z1, y0, x0])
                    a3 = src[z1, y1, x0] + tx * (src[z1, y1, x1] - src[z1, y1, x0])
                    b0 = a0 + ty * (a1 - a0)
                    b1 = a2 + ty * (a3 - a2)
                    out[z, y, x] = b0 + tz * (b1 - b0)
                else:
                    out[z, y, x] = _trilinear_point(src, gx, gy, gz)


@_kernel()
def _k_diffuse(src, cz, cy, cx, periodic, out):
    """One explicit (FTCS) diffusion step, out = src + sum_a c_a * second difference along a;
    zero-flux (Neumann) faces, or periodic ones."""
    nz, ny, nx = src.shape
    for z in range(nz):
        zm = z - 1 if z > 0 else (nz - 1 if periodic else 0)
        zp = z + 1 if z < nz - 1 else (0 if periodic else nz - 1)
        for y in range(ny):
            ym = y - 1 if y > 0 else (ny - 1 if periodic else 0)
            yp = y + 1 if y < ny - 1 else (0 if periodic else ny - 1)
            for x in range(nx):
                xm = x - 1 if x > 0 else (nx - 1 if periodic else 0)
                xp = x + 1 if x < nx - 1 else (0 if periodic else nx - 1)
                c = src[z, y, x]
                out[z, y, x] = (c + cx * (src[z, y, xm] + src[z, y, xp] - 2.0 * c)
                                + cy * (src[z, ym, x] + src[z, yp, x] - 2.0 * c)
                                + cz * (src[zm, y, x] + src[zp, y, x] - 2.0 * c))


@_tkernel(inline="always")
def _mc(dl, dr):
    """Monotonized-central limited slope (van Leer 1977): 0 at an extremum, else the smallest of
    2|dl|, 2|dr|, |dl + dr| / 2 with their sign (branch-free)."""
    a = min(2.0 * abs(dl), 2.0 * abs(dr), 0.5 * abs(dl + dr))
    return 0.5 * (math.copysign(1.0, dl) + math.copysign(1.0, dr)) * a


@_tkernel(inline="always")
def _ffsl(u, c, a2, a1, b1, b2):
    """Flux (density x m/s) through the face between cells a1 | b1 (a2 left of a1, b2 right of b1)
    of normal wind ``u``, ``c = dt / h``: ``u`` times the mean of the upwind cell's limited linear
    profile over the part of it that crosses the face in ``dt`` (Courant number ``|u| c <= 1``)."""
    if u >= 0.0:
        return u * (a1 + 0.5 * (1.0 - u * c) * _mc(a1 - a2, b1 - a1))
    return u * (b1 - 0.5 * (1.0 + u * c) * _mc(b1 - a1, b2 - b1))


@_tkernel(inline="always")
def _nb(i, n, periodic):
    """Index of neighbour ``i`` (possibly outside 0 .. n-1): wrapped when periodic, else the edge
    cell (the caller zeroes the ghosts of clear-air inflow)."""
    if periodic:
        return i % n
    return min(max(i, 0), n - 1)


@_tkernel(parallel=True)
def _k_ffsl_step(src, U, V, W, solid, use_solid, ghost_zero, periodic, dt, hx, hy, hz, kx, ky, kz, out):
    """One explicit step of the unsplit flux-form transport (docs/heterogeneous.md#fog-that-moves):
    out = src - dt div(F) + diffusion, F the face fluxes of :func:`_ffsl`. An x or y face's flux
    is computed once per row and used by both cells it separates, a z face's by both slabs from
    the same values (bitwise equal), so the update conserves the mass to rounding. Ghosts beyond
    the box: wrapped (``periodic``), the edge cell, or 0 (``ghost_zero``: clear air flows in);
    diffusion has zero-flux faces at the box (unless periodic) and at solid cells (``use_solid``:
    ``solid`` (nz, ny, nx) uint8, where nothing changes)."""
    nz, ny, nx = src.shape
    cx, cy, cz = dt / hx, dt / hy, dt / hz
    gz = 0.0 if ghost_zero else 1.0
    for z in _prange(nz):
        pad = np.empty(nx + 4)
        dpad = np.empty(nx + 2)
        fx = np.empty(nx + 1)
        fylo = np.empty(nx)
        fyhi = np.empty(nx)
        spad = np.zeros(nx + 2, np.uint8)
        iz = np.empty(5, np.int64)
        wz = np.empty(5)
        for k in range(5):
            j = z + k - 2
            iz[k] = _nb(j, nz, periodic)
            wz[k] = 1.0 if (periodic or (0 <= j < nz)) else gz
        w0, w1, w3, w4 = wz[0], wz[1], wz[3], wz[4]
        dzm = _nb(z - 1, nz, periodic)
        dzp = _nb(z + 1, nz, periodic)
        srow = szm = szp = sym = syp = solid[0, 0]  # typed; used only with use_solid
        for y in range(ny):
            ym2, ym1, yp1, yp2 = (_nb(y - 2, ny, periodic), _nb(y - 1, ny, periodic),
                                  _nb(y + 1, ny, periodic), _nb(y + 2, ny, periodic))
            v0 = 1.0 if (periodic or y >= 2) else gz
            v1 = 1.0 if (periodic or y >= 1) else gz
            v3 = 1.0 if (periodic or y + 1 < ny) else gz
            v4 = 1.0 if (periodic or y + 2 < ny) else gz
            row = src[z, y]
            for x in range(nx):
                pad[x + 2] = row[x]
                dpad[x + 1] = row[x]
            for k in range(2):
                if periodic:
                    pad[k] = row[nx - 2 + k]
                    pad[nx + 2 + k] = row[k]
                else:
                    pad[k] = row[0] * gz
                    pad[nx + 2 + k] = row[nx - 1] * gz
            dpad[0] = row[nx - 1] if periodic else row[0]
            dpad[nx + 1] = row[0] if periodic else row[nx - 1]
            Ur = U[z, y]
            for f in range(nx + 1):  # face f between cells f - 1 and f
                fx[f] = _ffsl(Ur[f], cx, pad[f], pad[f + 1], pad[f + 2], pad[f + 3])
            ra, rb, rd, re = src[z, ym2], src[z, ym1], src[z, yp1], src[z, yp2]
            if y == 0:  # the row's lower y faces; later rows take the previous row's upper ones
                Vlo = V[z, y]
                for x in range(nx):
                    fylo[x] = _ffsl(Vlo[x], cy, ra[x] * v0, rb[x] * v1, row[x], rd[x] * v3)
            else:
                fylo, fyhi = fyhi, fylo
            Vhi = V[z, y + 1]
            for x in range(nx):
                fyhi[x] = _ffsl(Vhi[x], cy, rb[x] * v1, row[x], rd[x] * v3, re[x] * v4)
            z0, z1, z3, z4 = src[iz[0], y], src[iz[1], y], src[iz[3], y], src[iz[4], y]
            Wlo, Whi = W[z, y], W[z + 1, y]
            dzmr, dzpr, dymr, dypr = src[dzm, y], src[dzp, y], src[z, ym1], src[z, yp1]
            o = out[z, y]
            if use_solid:
                srow = solid[z, y]
                for x in range(nx):
                    spad[x + 1] = srow[x]
                spad[0] = srow[nx - 1] if periodic else srow[0]
                spad[nx + 1] = srow[0] if periodic else srow[nx - 1]
                szm, szp, sym, syp = solid[dzm, y], solid[dzp, y], solid[z, ym1], solid[z, yp1]
                for x in range(nx):
                    c = row[x]
                    if spad[x + 1]:
                        o[x] = c  # inside an obstacle nothing moves (its faces are closed)
                        continue
                    fz = (_ffsl(Whi[x], cz, z1[x] * w1, c, z3[x] * w3, z4[x] * w4)
                          - _ffsl(Wlo[x], cz, z0[x] * w0, z1[x] * w1, c, z3[x] * w3))
                    lx = (1 - spad[x]) * (dpad[x] - c) + (1 - spad[x + 2]) * (dpad[x + 2] - c)
                    ly = (1 - sym[x]) * (dymr[x] - c) + (1 - syp[x]) * (dypr[x] - c)
                    lz = (1 - szm[x]) * (dzmr[x] - c) + (1 - szp[x]) * (dzpr[x] - c)
                    o[x] = (c - cx * (fx[x + 1] - fx[x]) - cy * (fyhi[x] - fylo[x]) - cz * fz
                            + kx * lx + ky * ly + kz * lz)
            else:
                for x in range(nx):
                    c = row[x]
                    fz = (_ffsl(Whi[x], cz, z1[x] * w1, c, z3[x] * w3, z4[x] * w4)
                          - _ffsl(Wlo[x], cz, z0[x] * w0, z1[x] * w1, c, z3[x] * w3))
                    o[x] = (c - cx * (fx[x + 1] - fx[x]) - cy * (fyhi[x] - fylo[x]) - cz * fz
                            + kx * (dpad[x] + dpad[x + 2] - 2.0 * c) + ky * (dymr[x] + dypr[x] - 2.0 * c)
                            + kz * (dzmr[x] + dzpr[x] - 2.0 * c))


# ---------------------------------------------------------------------------------------------
# the medium
# ---------------------------------------------------------------------------------------------
def _check_fog(fog: Any) -> Fog:
    if not isinstance(fog, Fog):
        raise FogsimInputError(f"fog: expected a fogsim.physics.Fog, got {type(fog).__name__}")
    return fog


def _rows(a: np.ndarray, tail: tuple[int, ...], batch: tuple[int, ...], n: int) -> np.ndarray:
    """``a`` (..., *tail) as a writable C-contiguous float64 (1 or n, *tail) array for a kernel
    (one row when it does not vary over the batch; a view where possible)."""
    core = a.shape[:a.ndim - len(tail)]
    if math.prod(core) == 1:
        return np.array(a.reshape((1,) + tail), dtype=np.float64, order="C")
    if core != batch:
        a = np.broadcast_to(a, batch + tail)
    r = a.reshape((n,) + tail)
    if r.dtype != np.float64 or not r.flags.c_contiguous or not r.flags.writeable:
        r = np.array(r, dtype=np.float64, order="C")
    return r


_RAY_ERRORS = {1: "directions: expected unit vectors (|u| = 1)",
               2: "distances_m: expected distances >= 0 m (inf for no surface), no NaN",
               3: "origins_m: expected finite coordinates in metres"}


#: The density grids FogFields made (read-only copies), by id: shared by fields derived from one
#: another (``with_steps``), never by the caller's own arrays.
_OWNED_GRIDS: dict[int, weakref.ref] = {}


def _owned_grid(a: np.ndarray) -> bool:
    ref = _OWNED_GRIDS.get(id(a))
    return ref is not None and ref() is a


def _own_grid(a: np.ndarray) -> np.ndarray:
    """A read-only float32 C-order copy of ``a``, registered as a field's own grid."""
    dens = np.array(a, dtype=np.float32, order="C", copy=True)
    dens.flags.writeable = False
    _OWNED_GRIDS[id(dens)] = weakref.ref(dens, lambda _r, k=id(dens): _OWNED_GRIDS.pop(k, None))
    return dens


#: A field's ``kind`` (it goes into output folder and file names, :func:`~fogsim.physics.medium_label`):
#: letters, digits, ``_`` and ``-``, at most this many characters.
MAX_KIND_CHARS = 64
_KIND_RE = None


def _check_kind(kind: Any) -> str:
    import re

    global _KIND_RE
    if _KIND_RE is None:
        _KIND_RE = re.compile(r"[A-Za-z0-9_-]{1,%d}" % MAX_KIND_CHARS)
    if not isinstance(kind, str) or not _KIND_RE.fullmatch(kind):
        raise FogsimInputError(f"kind={kind!r}: expected a plain name (letters, digits, '_', '-'; at most "
                               f"{MAX_KIND_CHARS} characters): it names output folders and files")
    return kind


def _check_density_values(d: np.ndarray) -> None:
    """A one-line error saying what is wrong with a grid's values (NaN, inf, negative, beyond float32)."""
    a = np.asarray(d)
    lo, hi = a.min(), a.max()  # NaN propagates
    big = float(np.finfo(np.float32).max)
    if np.isfinite(lo) and np.isfinite(hi) and lo >= 0 and float(hi) <= big:
        return
    if a.dtype.kind == "f":
        nan = int(np.count_nonzero(np.isnan(a)))
        if nan:
            raise FogsimInputError(f"density: {nan} NaN value(s) in the {a.shape} grid; expected finite "
                                   "values >= 0")
        inf = int(np.count_nonzero(np.isinf(a)))
        if inf:
            raise FogsimInputError(f"density: {inf} infinite value(s) in the {a.shape} grid; expected "
                                   "finite values >= 0")
    if lo < 0:
        raise FogsimInputError(f"density: negative values in the {a.shape} grid (min {float(lo):g}, "
                               f"{int(np.count_nonzero(a < 0))} voxel(s)); expected values >= 0")
    hi = float(hi)
    if hi > big:
        raise FogsimInputError(f"density: max {hi:g} is beyond float32 (the grid's storage, max "
                               f"{big:.4g}); expected relative densities (1 = the reference fog)")


def _restore_field(cls: type, state: dict) -> FogField:
    """A pickled or deep-copied :class:`FogField` (:meth:`FogField.__reduce__`)."""
    out = cls.__new__(cls)
    out.__dict__.update(state)
    object.__setattr__(out, "density", _own_grid(state["density"]))
    return out


@dataclass(frozen=True, eq=False)
class FogField:
    """A heterogeneous fog: ``sigma_t(x) = fog.sigma_t_per_m * density(x)`` on a voxel grid.

    Parameters
    ----------
    fog : Fog
        The reference fog: ``sigma_t_per_m`` is the extinction where ``density == 1``; albedo,
        HG g, Angstrom exponent, LiDAR backscatter k and stated contrast are the field's.
    density : numpy.ndarray
        (nz, ny, nx) relative density >= 0 at the voxel centres (stored as float32; every size
        >= 2), trilinear like Mitsuba's ``gridvolume`` (clamped at the faces), 0 outside the box.
    bounds_min_m, bounds_max_m : tuple of 3 float
        World box (x, y, z) the grid spans, metres.
    kind : str
        What built it (``"banks"``, ``"height"``, ``"worley"``, ...); for records.
    steps : int or None
        ``None``: exact cell-by-cell integration (DDA + Gauss-Legendre, exact for the trilinear
        field); an int ``n >= 1``: a fixed ``n``-step midpoint march per ray (faster for long
        rays through fine grids; exact for a constant field).
    ground_height_m : float or None
        World ``z`` of the ground the field stands on (:func:`ground_fog` sets its ground), from
        which an image camera's height is measured (:class:`fogsim.image.pipeline.ImageGeometry`);
        ``None``: world ``z = 0``.
    """

    fog: Fog
    density: np.ndarray
    bounds_min_m: tuple[float, float, float]
    bounds_max_m: tuple[float, float, float]
    kind: str = "field"
    steps: int | None = None
    ground_height_m: float | None = None

    def __post_init__(self) -> None:
        _check_fog(self.fog)
        d = np.asarray(self.density)
        if d.dtype.kind not in "fiu":
            raise FogsimInputError(f"density: expected a real numeric (nz, ny, nx) grid, got dtype {d.dtype}")
        if d.ndim != 3 or min(d.shape) < 2:
            raise FogsimInputError(f"density: expected an (nz, ny, nx) grid of finite values >= 0 "
                                   f"with every size >= 2, got shape {d.shape}")
        if d.dtype != np.float32:
            _check_density_values(d)  # before the cast: a value beyond float32 would become inf
            d = np.asarray(d, np.float32)
        else:
            _check_density_values(d)
        try:
            lo = tuple(float(v) for v in self.bounds_min_m)
            hi = tuple(float(v) for v in self.bounds_max_m)
        except (TypeError, ValueError):
            raise FogsimInputError(f"bounds_min_m={self.bounds_min_m!r}, bounds_max_m={self.bounds_max_m!r}: "
                                   "expected 3 numbers each") from None
        if len(lo) != 3 or len(hi) != 3 or not all(math.isfinite(a) and math.isfinite(b) and a < b
                                                   for a, b in zip(lo, hi)):
            raise FogsimInputError(f"bounds_min_m={lo}, bounds_max_m={hi}: expected finite min < max on every axis")
        if self.steps is not None and not (isinstance(self.steps, (int, np.integer)) and
                                           not isinstance(self.steps, bool) and 1 <= self.steps <= 1 << 20):
            raise FogsimInputError(f"steps={self.steps!r}: expected None (exact) or an int >= 1")
        _check_kind(self.kind)
        # A field is a value: it holds its own read-only copy of the grid, so that writing to the
        # caller's array later cannot change its optical depths behind its cached mean and digest
        # (a float32 grid was kept as a view of the caller's array). The grid of another field
        # (``with_steps``, ``replace``) is shared, not copied: nobody can write to it.
        object.__setattr__(self, "density", d if _owned_grid(d) else _own_grid(d))
        object.__setattr__(self, "bounds_min_m", lo)
        object.__setattr__(self, "bounds_max_m", hi)
        if self.steps is not None:
            object.__setattr__(self, "steps", int(self.steps))
        if self.ground_height_m is not None:
            object.__setattr__(self, "ground_height_m", real_scalar(
                self.ground_height_m, "ground_height_m", expected="a finite height in metres"))
        n = np.asarray(d.shape[::-1], np.float64)
        size = np.asarray(hi) - np.asarray(lo)
        object.__setattr__(self, "_geo", np.concatenate([lo, hi, n / size]).astype(np.float64))

    def __reduce__(self):
        # pickle and deepcopy bring the grid back writable, next to the cached digest and mean
        # of the original: restore it read-only (and owned), as __post_init__ makes it
        return (_restore_field, (type(self), dict(self.__dict__)))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def constant(cls, fog: Fog, bounds_min_m: tuple, bounds_max_m: tuple, value: float = 1.0,
                 **kw: Any) -> FogField:
        """A homogeneous field (2 x 2 x 2 voxels of ``value``): ``fog`` inside the box."""
        return cls(fog, np.full((2, 2, 2), value, np.float32), bounds_min_m, bounds_max_m, **kw)

    @classmethod
    def from_function(cls, fog: Fog, density_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], ArrayLike],
                      bounds_min_m: tuple, bounds_max_m: tuple, shape: tuple[int, int, int],
                      **kw: Any) -> FogField:
        """Sample ``density_fn(x, y, z)`` (broadcast world coordinates of the cell centres,
        shapes (1, 1, nx), (1, ny, 1), (nz, 1, 1)) on an (nz, ny, nx) grid."""
        shape = _check_shape(shape)
        x, y, z = _centres(bounds_min_m, bounds_max_m, shape)
        dens = np.broadcast_to(np.asarray(density_fn(x[None, None, :], y[None, :, None], z[:, None, None]),
                                          np.float64), shape)
        return cls(fog, dens.astype(np.float32), bounds_min_m, bounds_max_m, **kw)

    def with_(self, **changes: Any) -> FogField:
        """A copy with fields changed (``fog``, ``density``, ``steps``, ...)."""
        return replace(self, **changes)

    def with_steps(self, steps: int | None) -> FogField:
        """The same field integrated exactly (``None``) or with a fixed ``steps``-step march."""
        return replace(self, steps=steps)

    # -- geometry -------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.density.shape)  # type: ignore[return-value]

    @property
    def voxel_size_m(self) -> tuple[float, float, float]:
        """Cell size (x, y, z) in metres."""
        return tuple(float(v) for v in 1.0 / self._geo[6:9])  # type: ignore[return-value]

    @property
    def top_m(self) -> float:
        """Height of the box top: clear air above."""
        return self.bounds_max_m[2]

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World coordinates of the cell centres along x (nx,), y (ny,), z (nz,)."""
        return _centres(self.bounds_min_m, self.bounds_max_m, self.shape)

    # -- the reference fog ------------------------------------------------------------------------
    def ground_fog(self) -> Fog:
        """The reference :class:`Fog` (extinction where ``density == 1``); the name the plans use
        for a heterogeneous medium's homogeneous part (:class:`~fogsim.image.FogImageResult`)."""
        return self.fog

    @property
    def mean_density(self) -> float:
        """Volume mean of the trilinear density over the box: exactly the mean of the voxels (each
        axis' clamped piecewise-linear interpolant integrates to the plain sum of its values;
        computed once: a field is a value, and ``stated()`` records it on every LiDAR scan)."""
        cached = self.__dict__.get("_mean_density")
        if cached is None:
            cached = float(np.mean(self.density, dtype=np.float64))
            object.__setattr__(self, "_mean_density", cached)
        return cached

    @property
    def density_integral_m3(self) -> float:
        """Integral of the relative density over the box (m^3 of density-1 fog): the mass the
        conservative transport keeps, ``sum(density) * voxel volume`` (= mean x box volume)."""
        return self.mean_density * float(np.prod(np.asarray(self.bounds_max_m) - np.asarray(self.bounds_min_m)))

    def mean_extinction_per_m(self, wavelength_nm: float | None = None) -> float:
        """Volume-mean extinction over the box (1/m): the homogeneous model of the same mean."""
        return self.fog.sigma_t_per_m * self.mean_density * angstrom_ratio(self, wavelength_nm)

    def mean_fog(self) -> Fog:
        """The homogeneous :class:`Fog` of the same mean extinction (and the same optics)."""
        return self.fog.with_(sigma_t_per_m=self.fog.sigma_t_per_m * self.mean_density)

    def digest(self) -> str:
        """Content digest (sha256, 16 hex digits) of what places the fog in the world: the grid's
        shape and bytes, its box (``bounds_min_m``, ``bounds_max_m``) and ``ground_height_m``
        (computed once). The reference fog, ``kind`` and ``steps`` are not in it (labels and
        records name them separately)."""
        cached = self.__dict__.get("_digest")
        if cached is None:
            h = self._grid_hash()
            h.update(np.asarray(self.bounds_min_m + self.bounds_max_m, "<f8").tobytes())
            h.update(repr(self.ground_height_m).encode())
            cached = h.hexdigest()[:16]
            object.__setattr__(self, "_digest", cached)
        return cached

    def _grid_hash(self):
        h = hashlib.sha256(repr(self.shape).encode())
        h.update(memoryview(self.density).cast("B"))
        return h

    def grid_digest(self) -> str:
        """The digest of the grid alone (shape and bytes): :meth:`digest` before 2026-12-17, which
        records written then carry (:func:`fogsim.physics.field_spec.rebuild` accepts it for
        them)."""
        return self._grid_hash().hexdigest()[:16]

    # -- the FogMedium protocol (fogsim.physics.medium) --------------------------------------------
    albedo = property(lambda self: self.fog.albedo)
    hg_g = property(lambda self: self.fog.hg_g)
    angstrom_exponent = property(lambda self: self.fog.angstrom_exponent)
    reference_wavelength_nm = property(lambda self: self.fog.reference_wavelength_nm)
    contrast = property(lambda self: self.fog.contrast)
    is_homogeneous = property(lambda self: False)

    def _sigma(self, wavelength_nm: float | None) -> float:
        return self.fog.sigma_t_per_m * angstrom_ratio(self, wavelength_nm)

    def density_at(self, points_m: ArrayLike) -> np.ndarray:
        """Relative density at world points (..., 3) -> (...): trilinear, 0 outside the box."""
        p = as_points(points_m)
        flat = _rows(p, (3,), p.shape[:-1], math.prod(p.shape[:-1]))
        out = np.empty(flat.shape[0])
        _jit()
        _k_points(flat, self.density, self._geo, out)
        return out.reshape(p.shape[:-1])

    def sigma_t_at(self, points_m: ArrayLike) -> np.ndarray:
        """Extinction (N,) in 1/m at world points (N, 3) at the reference wavelength (the path
        tracer's name; :meth:`extinction_per_m` keeps the batch shape)."""
        return self.density_at(np.asarray(points_m, np.float64).reshape(-1, 3)) * self.fog.sigma_t_per_m

    def extinction_per_m(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        """Extinction at world points (..., 3) -> (...), 1/m."""
        return self.density_at(points_m) * self._sigma(wavelength_nm)

    def backscatter_per_m_sr(self, points_m: ArrayLike, wavelength_nm: float | None = None) -> np.ndarray:
        """LiDAR backscatter from the local extinction, ``k sigma_t(x) / ln 20``
        (:func:`~fogsim.physics.fog.lidar_backscatter_per_m_sr`)."""
        return np.asarray(lidar_backscatter_per_m_sr(self.extinction_per_m(points_m, wavelength_nm),
                                                     self.fog.backscatter_k), np.float64)

    def density_integral_along(self, origins_m: ArrayLike, directions: ArrayLike,
                               distances_m: ArrayLike, steps: int | None = ...) -> np.ndarray:  # type: ignore[assignment]
        """Integral of the relative density (metres) along each ray [0, d] (``steps``: override
        :attr:`steps`)."""
        o = as_points(origins_m, "origins_m")
        u = as_points(directions, "directions")
        d = as_distances(distances_m)
        batch = ray_batch(o, u, d)
        n = math.prod(batch)
        out = np.empty(n)
        if n == 0:
            return out.reshape(batch)
        nsteps = self.steps if steps is ... else steps
        _jit()
        ro, ru, rd = _rows(o, (3,), batch, n), _rows(u, (3,), batch, n), _rows(d, (), batch, n)
        ns = 0 if nsteps is None else int(nsteps)

        def run(lo: int, hi: int) -> int:
            def part(a: np.ndarray) -> np.ndarray:
                return a[lo:hi] if a.shape[0] > 1 else a

            return int(_k_tau(part(ro), part(ru), part(rd), self.density, self._geo, ns, out[lo:hi]))

        err = _over_threads(n, run)
        if err:
            raise FogsimInputError(_RAY_ERRORS[err])
        return out.reshape(batch)

    def optical_depth_along(self, origins_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                            wavelength_nm: float | None = None) -> np.ndarray:
        """Optical depth of each ray through the field, any batch shape (origins (..., 3), unit
        directions (..., 3), distances (...) >= 0, ``inf`` allowed): exact per cell
        (``steps=None``) or an ``steps``-step march (module docstring)."""
        sigma = self._sigma(wavelength_nm)
        tau = self.density_integral_along(origins_m, directions, distances_m)
        return tau * sigma if sigma != 1.0 else tau

    def optical_depth_profile(self, origin_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                              wavelength_nm: float | None = None) -> np.ndarray:
        """Optical depth from one origin along each ray to each of a sorted set of distances:
        (..., K) for directions (..., 3) and distances (K,) non-decreasing, >= 0, ``inf``
        allowed -- the same numbers as ``optical_depth_along(origin, u[..., None, :], d)``, from
        one exact DDA per ray that records the running integral at the distances (the splat
        renderer's per-pixel tables). With :attr:`steps` set, the march of ``optical_depth_along``."""
        o = as_points(origin_m, "origin_m")
        if o.shape != (3,):
            raise FogsimInputError(f"origin_m: expected one point (3,), got shape {o.shape}")
        u = as_points(directions, "directions")
        s = np.ascontiguousarray(real_array(distances_m, "distances_m", allow_inf=True, allow_nan=True,
                                            expected="distances >= 0 m (inf allowed)"))
        if s.ndim != 1 or s.size == 0 or np.isnan(s).any() or (s < 0).any() or (np.diff(s) < 0).any():
            raise FogsimInputError("distances_m: expected a non-empty 1-D array of non-decreasing "
                                   "distances >= 0 m (inf allowed)")
        if self.steps is not None:
            return self.optical_depth_along(o, u[..., None, :], s, wavelength_nm)
        batch = u.shape[:-1]
        rows = np.ascontiguousarray(u.reshape(-1, 3), dtype=np.float64)
        out = np.empty((rows.shape[0], s.size))
        n = rows.shape[0]
        if n:
            _jit()
            o1 = o.reshape(1, 3).astype(np.float64)

            def run(lo: int, hi: int) -> int:
                return int(_k_tau_profile(o1, rows[lo:hi], s, self.density, self._geo, out[lo:hi],
                                          np.empty(s.size), np.empty((s.size, 2))))

            err = _over_threads(n, run)
            if err:
                raise FogsimInputError(_RAY_ERRORS[err])
        sigma = self._sigma(wavelength_nm)
        if sigma != 1.0:
            out *= sigma
        return out.reshape(*batch, s.size)

    def transmittance_along(self, origins_m: ArrayLike, directions: ArrayLike, distances_m: ArrayLike,
                            wavelength_nm: float | None = None) -> np.ndarray:
        """``exp(-optical depth)`` of each ray."""
        return np.exp(-self.optical_depth_along(origins_m, directions, distances_m, wavelength_nm))

    def lidar_beams(self, points_m: ArrayLike, sensor_to_world: ArrayLike, near_m: float,
                    wavelength_nm: float | None = None, method: str = "auto") -> tuple[np.ndarray, np.ndarray]:
        """The LiDAR's view of the field in one pass (``fogsim.lidar.fog_points``): for points
        (N, >= 3) in the sensor frame (x, y, z first; any real dtype; finite) and the 4 x 4
        sensor-to-world transform (orthonormal rotation), the optical depth from the sensor to
        each point along its beam and the extinction ``near_m`` along the beam, each (N,)
        (``steps`` is not used). ``method``:

        * ``"exact"`` -- per beam the exact integrator, ``optical_depth_along(origin, R p/|p|,
          |p|)``, and ``extinction_per_m`` at the near point (one numba kernel; the reference);
        * ``"table"`` -- a **sensor-centred optical-depth table**: all beams start at the sensor,
          so a grid of directions (pseudo-azimuth x z of the direction, spaced so that the
          farthest point is at most one voxel from a table ray, :data:`TABLE_LATERAL_VOXELS`)
          is traced once with the same exact DDA, each up to the farthest point around it,
          recording the optical depth and the extinction every :data:`TABLE_STEP_VOXELS` voxels
          of range and at the box exit; each point blends the four directions around it
          (bilinear) at its own range (cubic Hermite in range, exact at the exit); range nodes
          at most :data:`TABLE_STEP_M` apart. Each table cell's centre ray is traced too: where
          the blend misses it by more than :data:`TABLE_TOLERANCE` (at any range node or
          midpoint) the cell's points are traced exactly. Needs the sensor inside the box. Error
          (``docs/heterogeneous.md#lidar-beams``): max |tau - exact| 9e-4 on the benchmark field,
          9e-4 / 1.1e-3 on the fbm_banks / worley_patches defaults (two-way transmittance 1.1e-3);
        * ``"auto"`` (default) -- the table when the sensor is inside the box and there are at
          least twice as many points as table directions (then it is the faster), else exact.
        """
        p = np.asarray(points_m)
        t = np.ascontiguousarray(np.asarray(sensor_to_world, np.float64))
        if p.ndim != 2 or p.shape[1] < 3 or t.shape != (4, 4):
            raise FogsimInputError(f"lidar_beams: expected points (N, >= 3) and a 4 x 4 transform, got "
                                   f"{p.shape} and {t.shape}")
        if method not in ("auto", "exact", "table"):
            raise FogsimInputError(f"method={method!r}: expected 'auto', 'exact' or 'table'")
        if p.dtype.kind not in "biuf":
            raise FogsimInputError(f"lidar_beams: points of dtype {p.dtype}; expected real numbers")
        if p.dtype not in (np.float32, np.float64) or not p.dtype.isnative:
            # the kernels read native float32/float64 clouds in place (any column count); others
            # (float16, integers, bool, big-endian) as a float64 copy of x, y, z
            p = np.ascontiguousarray(p[:, :3], np.float64)
        near_m = real_scalar(near_m, "near_m", lo=0.0)
        if not np.isfinite(t).all():
            raise FogsimInputError("sensor_to_world: expected a finite 4 x 4 transform")
        n = p.shape[0]
        tau, alpha = np.empty(n), np.empty(n)
        if not n:
            return tau, alpha
        xyz = p[:, :3]
        if not (np.isfinite(xyz.min()) and np.isfinite(xyz.max())):  # min/max propagate NaN
            bad = int(np.count_nonzero(~np.isfinite(xyz).all(axis=1)))
            raise FogsimInputError(f"lidar_beams: {bad} point(s) with NaN or inf coordinates; expected "
                                   "finite x, y, z")
        _jit()
        rot, org = np.ascontiguousarray(t[:3, :3]), np.ascontiguousarray(t[:3, 3])
        sigma = self._sigma(wavelength_nm)
        inside = bool(np.all(org >= self._geo[:3]) and np.all(org <= self._geo[3:6]))
        if method == "table" and not inside:
            raise FogsimInputError("lidar_beams(method='table'): the sensor is outside the field's box; "
                                   "use method='exact'")
        if method == "exact" or (method == "auto" and (not inside or n < TABLE_MIN_POINTS)):
            _k_beams(p, rot, org, float(near_m), sigma, self.density, self._geo, tau, alpha)
            return tau, alpha
        pa, pz = np.empty(n), np.empty(n)
        zlo, zhi, rmax = _k_table_dirs(p, rot, org, self._geo, pa, pz, tau)  # tau: the ranges for now
        na, ne = self._table_grid(zlo, zhi, rmax)
        if method == "auto" and na * ne * 2 > n:
            _k_beams(p, rot, org, float(near_m), sigma, self.density, self._geo, tau, alpha)
            return tau, alpha
        dz = max((zhi - zlo) / (ne - 1), 1e-12)
        base = np.empty(n, np.int64)
        nd = (na + 1) * ne
        rneed, crange = np.zeros(nd), np.zeros(nd)
        _k_table_bins(pa, pz, tau, na, ne, zlo, 1.0 / dz, base, rneed, crange)
        offs = np.empty(nd + 1, np.int64)
        tend, alpha_d = np.empty(nd), np.empty(nd)
        step = min(TABLE_STEP_VOXELS * min(self.voxel_size_m), TABLE_STEP_M)
        tab = _k_table_build(rneed, na, zlo, dz, org, step, float(near_m), sigma, self.density, self._geo,
                             offs, tend, alpha_d)
        bad = np.empty(nd, np.uint8)
        nbad = _k_table_check(crange, na, zlo, dz, org, step, sigma, self.density, self._geo, offs, tab,
                              tend, TABLE_TOLERANCE, bad)
        _k_table_lookup(tau, base, pa, pz, na, offs, tab, tend, step, alpha_d, tau, alpha)
        if nbad:  # the cells where the blend misses its tolerance: those points traced exactly
            idx = np.flatnonzero(bad[base])
            if idx.size:
                te, ae = np.empty(idx.size), np.empty(idx.size)
                _k_beams(p[idx], rot, org, float(near_m), sigma, self.density, self._geo, te, ae)
                tau[idx] = te
                alpha[idx] = ae
        return tau, alpha

    def _table_grid(self, zlo: float, zhi: float, rmax: float) -> tuple[int, int]:
        """Columns (pseudo-azimuth, a multiple of 4) and rows (direction z) of the LiDAR table:
        a table ray at most TABLE_LATERAL_VOXELS voxels from any point at range rmax."""
        vx, vy, vz = self.voxel_size_m
        r = max(rmax, 1e-3)
        # one unit of pseudo-azimuth is at most 2 rad: 4 / na units <= lateral / r rad / 2
        na = 4 * max(1, math.ceil(2.0 * r / (TABLE_LATERAL_VOXELS * min(vx, vy))))
        ne = max(2, math.ceil((zhi - zlo) * r / (TABLE_LATERAL_VOXELS * vz)) + 1)
        return min(na, 1 << 14), min(ne, 1 << 12)

    def sample_distance_m(self, origins_m: ArrayLike, directions: ArrayLike, rng: np.random.Generator,
                          wavelength_nm: float | None = None) -> np.ndarray:
        r"""Free-flight distances with density :math:`\sigma_t(s) e^{-\tau(s)}`: the distance where
        the cumulative optical depth of the integrator reaches :math:`-\ln(1 - \xi)`; ``inf`` when
        the ray leaves the box first."""
        o = as_points(origins_m, "origins_m")
        u = as_points(directions, "directions")
        batch = ray_batch(o, u)
        n = math.prod(batch)
        xi = check_rng(rng).random(batch)
        sigma = self._sigma(wavelength_nm)
        if sigma == 0.0 or n == 0:
            return np.full(batch, np.inf)
        target = np.ascontiguousarray((-np.log1p(-xi) / sigma).reshape(n))
        out = np.empty(n)
        _jit()
        err = _k_sample(_rows(o, (3,), batch, n), _rows(u, (3,), batch, n), target, self.density,
                        self._geo, 0 if self.steps is None else self.steps, out)
        if err:
            raise FogsimInputError(_RAY_ERRORS[err])
        return out.reshape(batch)

    def stated(self) -> dict:
        """A description for records: the reference fog, the box, the grid's shape, mean and
        content digest, ``steps`` (``None``: exact; always recorded, so a record rebuilds the
        integrator it names, not a file's) and ``ground_height_m`` where set (a grid is data:
        this does not rebuild it; :meth:`to_npz` does)."""
        out: dict[str, Any] = {"type": "FogField", "kind": self.kind,
                               "fog": {k: v for k, v in self.fog.stated().items() if k != "type"},
                               "shape": list(self.shape), "bounds_min_m": list(self.bounds_min_m),
                               "bounds_max_m": list(self.bounds_max_m),
                               "mean_density": self.mean_density, "digest": self.digest(),
                               "steps": self.steps}
        if self.ground_height_m is not None:
            out["ground_height_m"] = self.ground_height_m
        return out

    def mitsuba_medium(self, mi: Any, bounds_min_m: tuple = (), bounds_max_m: tuple = ()) -> dict:
        """The field exported to Mitsuba in its own box (the caller's bounds are not used):
        :meth:`to_mitsuba`."""
        return self.to_mitsuba(mi)

    def padded_below(self) -> FogField:
        """The same field with one more voxel layer under its bottom (a copy of the bottom
        layer: the same density wherever the field had one, through the clamped trilinear
        lookup): a box whose bottom face lies on the ground plane makes the path tracer's rays
        pass the null face and miss the coplanar ground (road pixels showed the sky)."""
        import dataclasses

        d = self.density
        dz = (self.bounds_max_m[2] - self.bounds_min_m[2]) / d.shape[0]
        lo = (self.bounds_min_m[0], self.bounds_min_m[1], self.bounds_min_m[2] - dz)
        return dataclasses.replace(self, density=np.concatenate([d[:1], d], axis=0), bounds_min_m=lo)

    def to_mitsuba(self, mi: Any) -> dict:
        """Mitsuba ``heterogeneous`` medium: a ``gridvolume`` of the relative density (the very
        float32 bytes of :attr:`density`) over the box, ``scale`` = the reference extinction,
        the ``hg`` phase; a fog with an Angstrom exponent exports three channels, the density
        times each channel's extinction relative to the reference (``sigma_t_rgb``)."""
        lo, hi = np.asarray(self.bounds_min_m), np.asarray(self.bounds_max_m)
        to_world = mi.ScalarTransform4f().translate(lo.tolist()).scale((hi - lo).tolist())
        f = self.fog
        if f.is_grey or f.sigma_t_per_m == 0.0:  # clear air: no channel ratio to take
            grid = mi.VolumeGrid(self.density[..., None])
        else:
            rel = np.asarray(f.sigma_t_rgb(), np.float64) / float(f.sigma_t_per_m)
            grid = mi.VolumeGrid(np.ascontiguousarray(
                self.density[..., None] * rel.astype(np.float32)[None, None, None, :]))
        return {"type": "heterogeneous", "albedo": float(f.albedo), "scale": float(f.sigma_t_per_m),
                "sigma_t": {"type": "gridvolume", "grid": grid, "to_world": to_world,
                            "filter_type": "trilinear"},
                "phase": {"type": "hg", "g": float(f.hg_g)}}

    # -- files --------------------------------------------------------------------------------
    def to_npz(self, path: str | os.PathLike[str]) -> None:
        """Write the field (grid, box, reference fog, kind, steps, ground_height_m) to an ``.npz``
        file, atomically (:func:`fogsim.io.atomic.atomic_path`); :meth:`from_npz` reads it back
        equal."""
        from fogsim.io.atomic import atomic_path

        meta = {"format": NPZ_FORMAT, "version": NPZ_VERSION, "fog": self.fog.stated(),
                "kind": self.kind, "steps": self.steps}
        if self.ground_height_m is not None:  # files without it read back as None (world z = 0)
            meta["ground_height_m"] = self.ground_height_m
        arrays = {"density": self.density, "bounds_min_m": np.asarray(self.bounds_min_m),
                  "bounds_max_m": np.asarray(self.bounds_max_m),
                  "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)}
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
            f.flush()
            os.fsync(f.fileno())

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str], *, max_voxels: int = MAX_NPZ_VOXELS) -> FogField:
        """Read a field written by :meth:`to_npz`; anything else (missing keys, wrong shape or
        dtype, NaN, negative density, bad bounds, a huge declared grid) is a one-line
        :class:`~fogsim.errors.FogsimInputError` naming the file."""
        return _read_npz(cls, str(path), max_voxels)

    def __repr__(self) -> str:
        return (f"FogField(kind={self.kind!r}, shape={self.shape}, bounds_min_m={self.bounds_min_m}, "
                f"bounds_max_m={self.bounds_max_m}, fog={self.fog}, steps={self.steps})")


def _read_npz(cls: type, where: str, max_voxels: int) -> FogField:
    from fogsim.io.npy import read_npy_header
    from fogsim.physics.medium import medium_from_dict

    want = {"density": 3, "bounds_min_m": 1, "bounds_max_m": 1, "meta": 1}
    try:
        zf = zipfile.ZipFile(where)
    except FileNotFoundError:
        raise FogsimInputError(f"{where}: no such file") from None
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise FogsimInputError(f"{where}: not a FogField .npz file ({' '.join(str(exc).split())})") from None
    arrays: dict[str, np.ndarray] = {}
    with zf:
        names = set(zf.namelist())
        missing = [k for k in want if f"{k}.npy" not in names]
        if missing:
            raise FogsimInputError(f"{where}: not a FogField .npz file (missing {', '.join(missing)})")
        for key, ndim in want.items():
            try:
                with zf.open(f"{key}.npy") as fp:
                    shape, dtype, _ = read_npy_header(fp, f"{where}[{key}]")
                    kinds = "u" if key == "meta" else "fiu"
                    if len(shape) != ndim or dtype.kind not in kinds or dtype.fields is not None \
                            or dtype.subdtype is not None:
                        raise FogsimInputError(f"{where}: {key} has shape {shape} dtype {dtype}; expected "
                                               f"a {ndim}-d {'uint8' if key == 'meta' else 'real'} array")
                    if key in ("bounds_min_m", "bounds_max_m") and shape != (3,):
                        raise FogsimInputError(f"{where}: {key} has shape {shape}; expected (3,)")
                    if key == "density" and math.prod(shape) > max_voxels:
                        raise FogsimInputError(f"{where}: density grid {shape} has more than "
                                               f"{max_voxels} voxels (max_voxels=)")
                    if key == "meta" and shape[0] > 1 << 20:
                        raise FogsimInputError(f"{where}: meta is {shape[0]} bytes; expected a short record")
                with zf.open(f"{key}.npy") as fp:
                    arrays[key] = np.lib.format.read_array(fp, allow_pickle=False)
            except FogsimInputError:
                raise
            except Exception as exc:  # noqa: BLE001 - zlib, zipfile, numpy errors of a damaged file
                raise FogsimInputError(f"{where}: {key} is unreadable ({' '.join(str(exc).split())})") from None
    try:
        meta = json.loads(arrays["meta"].astype(np.uint8).tobytes().decode())
        if not isinstance(meta, dict) or meta.get("format") != NPZ_FORMAT:
            raise TypeError("not a FogField record")
        if meta.get("version") != NPZ_VERSION:
            raise ValueError(f"version {meta.get('version')!r}, this fogsim reads {NPZ_VERSION}")
        fog = medium_from_dict(meta["fog"])
        if not isinstance(fog, Fog):
            raise TypeError("the reference fog is not a Fog")
        kind, steps = meta.get("kind", "field"), meta.get("steps")
        ground = meta.get("ground_height_m")
        _check_kind(kind)
    except FogsimInputError as exc:
        if str(exc).startswith("kind="):
            raise FogsimInputError(f"{where}: stored {exc}") from None
        raise FogsimInputError(f"{where}: bad fog record ({exc})") from None
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise FogsimInputError(f"{where}: bad meta record ({' '.join(str(exc).split())})") from None
    dens = arrays["density"]
    if not np.isfinite(dens).all():
        raise FogsimInputError(f"{where}: density contains NaN or inf")
    if (dens < 0).any():
        raise FogsimInputError(f"{where}: density contains negative values (min {float(dens.min()):g})")
    try:
        return cls(fog, dens, tuple(arrays["bounds_min_m"].tolist()), tuple(arrays["bounds_max_m"].tolist()),
                   kind=kind, steps=steps, ground_height_m=ground)
    except FogsimInputError as exc:
        raise FogsimInputError(f"{where}: {exc}") from None


# ---------------------------------------------------------------------------------------------
# helpers of the generators
# ---------------------------------------------------------------------------------------------
def _check_shape(shape: Any) -> tuple[int, int, int]:
    try:
        ok = len(shape) == 3 and all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 2
                                     for s in shape)
    except TypeError:
        ok = False
    if not ok:
        raise FogsimInputError(f"shape={shape!r}: expected (nz, ny, nx) ints with every size >= 2")
    out = tuple(int(s) for s in shape)
    _check_voxels(math.prod(out), f"shape={'x'.join(map(str, out))}")
    return out  # type: ignore[return-value]


def _check_voxels(n: int, what: str) -> None:
    """A generator's grid of ``n`` voxels within :data:`MAX_NPZ_VOXELS` (the largest grid a file
    may hold), refused before anything is allocated."""
    if n > MAX_NPZ_VOXELS:
        raise FogsimInputError(f"{what}: {n} voxels; expected at most {MAX_NPZ_VOXELS} (512^3, the "
                               "largest field fogsim reads from a file)")


def _centres(lo: tuple, hi: tuple, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nz, ny, nx = shape
    return tuple(float(lo[a]) + (np.arange(n) + 0.5) * (float(hi[a]) - float(lo[a])) / n
                 for a, n in zip(range(3), (nx, ny, nz)))  # type: ignore[return-value]


def _xy_box(extent_m: float, center_xy_m: tuple[float, float], bottom_m: float,
            top_m: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    ext = real_scalar(extent_m, "extent_m", lo=0.0, lo_open=True, hi=MAX_BOX_M)
    try:
        cx, cy = (float(v) for v in center_xy_m)
    except (TypeError, ValueError):
        raise FogsimInputError(f"center_xy_m={center_xy_m!r}: expected (x, y) in metres") from None
    if not (math.isfinite(cx) and math.isfinite(cy) and max(abs(cx), abs(cy)) <= MAX_BOX_M):
        raise FogsimInputError(f"center_xy_m={center_xy_m!r}: expected finite (x, y), each within "
                               f"{MAX_BOX_M:g} m of the origin")
    b = real_scalar(bottom_m, "bottom_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    t = real_scalar(top_m, "top_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    if not t > b:
        raise FogsimInputError(f"top_m={top_m!r}: expected a top above bottom_m={bottom_m!r}")
    return (cx - ext, cy - ext, b), (cx + ext, cy + ext, t)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0) if e1 > e0 else (x >= e0).astype(np.float64)
    return t * t * (3.0 - 2.0 * t)


def _height_profile(z: np.ndarray, scale_height_m: float | None, ground_m: float = 0.0) -> np.ndarray:
    if scale_height_m is None:
        return np.ones_like(z)
    h = real_scalar(scale_height_m, "scale_height_m", lo=0.0, lo_open=True)
    return np.exp(-np.maximum(z - ground_m, 0.0) / h)


def _value_noise_3d(shape: tuple[int, int, int], cells: tuple[int, int, int],
                    rng: np.random.Generator) -> np.ndarray:
    """Smooth value noise in [0, 1] on a grid: random lattice values, cubic-spline blend."""
    from scipy.ndimage import zoom

    lattice = rng.random(tuple(c + 1 for c in cells))
    out = zoom(lattice, [s / (c + 1) for s, c in zip(shape, cells)], order=3, mode="nearest",
               grid_mode=True)
    return out[: shape[0], : shape[1], : shape[2]]


# ---------------------------------------------------------------------------------------------
# generators
# ---------------------------------------------------------------------------------------------
def fbm_banks(fog: Fog, rng: np.random.Generator, *, bank_size_m: float = 80.0, coverage: float = 0.55,
              scale_height_m: float | None = 40.0, top_m: float = 120.0, extent_m: float = 1200.0,
              center_xy_m: tuple[float, float] = (0.0, 0.0), shape: tuple[int, int, int] = (24, 96, 96),
              background: float = 0.15, octaves: int = 3, softness: float = 0.15,
              bottom_m: float = -1.0, kind: str = "banks") -> FogField:
    """Patchy fog banks: 3-D fBm value noise thresholded into banks, times a height profile.

    ``density = (background + (1 - background) * smoothstep(c - s, c + s, fbm)) * exp(-z / H)``
    with ``c = 1 - coverage`` and ``s = softness``; ``fbm`` sums ``octaves`` octaves of value noise
    (feature sizes ``bank_size_m``, /2, /4, ...; vertical features 4x smaller, amplitudes halving)
    normalised to [0, 1]. Inside a bank the extinction reaches ``fog.sigma_t_per_m``; between banks
    it is ``background`` times that. (The path tracer's :func:`fogsim.render.media.noise_bank_fog`
    is this generator.)

    Parameters
    ----------
    fog : Fog
    rng : numpy.random.Generator
        The only source of randomness (explicit seed).
    bank_size_m : float
        Typical horizontal size of a bank (m).
    coverage : float
        How much of the volume the banks fill (0..1): the smoothstep's centre sits at
        ``1 - coverage`` of the min-max normalised fBm, whose values bunch around 0.5, so the
        fraction of voxels with bank density above one half is *not* ``coverage``: on the default
        grid, 0.2 -> under 1 %, 0.35 -> 9-13 %, 0.55 -> 56-63 %, 0.75 -> 95-97 % (seeds 0-3).
        :func:`worley_patches` reaches its coverage exactly (a quantile threshold).
    scale_height_m : float or None
        e-folding height of the profile (None: none); the box spans ``bottom_m .. top_m`` and
        ``+-extent_m`` around ``center_xy_m``.
    shape : tuple of 3 int
        Grid (nz, ny, nx).
    background : float
        Relative density between banks (0..1).
    """
    _check_fog(fog)
    check_rng(rng)
    size = real_scalar(bank_size_m, "bank_size_m", lo=0.0, lo_open=True)
    h = None if scale_height_m is None else real_scalar(scale_height_m, "scale_height_m", lo=0.0, lo_open=True)
    top = real_scalar(top_m, "top_m", lo=0.0, lo_open=True)
    lo, hi = _xy_box(extent_m, center_xy_m, bottom_m, top)
    coverage = real_scalar(coverage, "coverage", lo=0.0, hi=1.0)
    background = real_scalar(background, "background", lo=0.0, hi=1.0)
    soft = real_scalar(softness, "softness", lo=0.0, lo_open=True)
    octaves = int_scalar(octaves, "octaves", lo=1, hi=12)
    nz, ny, nx = _check_shape(shape)
    ext = float(extent_m)
    dims_m = (top - float(bottom_m), 2 * ext, 2 * ext)
    lattices = []  # the noise lattice of every octave, checked before any is drawn
    for octave in range(int(octaves)):
        feat = size / 2 ** octave
        n = [d / (feat if i else feat / 4) for i, d in enumerate(dims_m)]
        points = math.prod(max(1.0, v) + 1.0 for v in n)
        if not points <= MAX_NOISE_LATTICE_POINTS:  # inf and NaN too
            raise FogsimInputError(
                f"bank_size_m={bank_size_m!r}: with extent_m={extent_m!r}, top_m={top_m!r} and "
                f"octaves={octaves!r} the finest noise lattice has ~{points:.3g} points; expected at "
                f"most {MAX_NOISE_LATTICE_POINTS:.3g} (a larger bank_size_m, a smaller box or fewer "
                "octaves)")
        lattices.append(tuple(max(1, round(v)) for v in n))
    fbm = np.zeros((nz, ny, nx))
    amp_sum = 0.0
    for octave, cells in enumerate(lattices):
        amp = 0.5 ** octave
        fbm += amp * _value_noise_3d((nz, ny, nx), cells, rng)
        amp_sum += amp
    fbm /= amp_sum
    fbm = (fbm - fbm.min()) / max(float(np.ptp(fbm)), 1e-12)
    c = 1.0 - coverage
    x = np.clip((fbm - (c - soft)) / (2 * soft), 0.0, 1.0)
    bank = x * x * (3 - 2 * x)
    zc = lo[2] + (np.arange(nz) + 0.5) * (hi[2] - lo[2]) / nz
    prof = np.exp(-np.maximum(zc, 0.0) / h) if h is not None else np.ones(nz)
    dens = ((background + (1 - background) * bank) * prof[:, None, None]).astype(np.float32)
    return FogField(fog, dens, lo, hi, kind=kind)


def worley_patches(fog: Fog, rng: np.random.Generator, *, patch_size_m: float = 60.0,
                   coverage: float = 0.35, aspect: float = 0.25, softness: float = 0.3,
                   background: float = 0.05, scale_height_m: float | None = None, top_m: float = 60.0,
                   extent_m: float = 600.0, center_xy_m: tuple[float, float] = (0.0, 0.0),
                   bottom_m: float = -1.0, shape: tuple[int, int, int] = (16, 96, 96)) -> FogField:
    """Cellular (Worley) fog patches: blobs around random feature points.

    Feature points are scattered uniformly (one per ``patch_size_m`` cube on average, in a space
    whose vertical axis is stretched by ``1 / aspect``, over the box and a one-patch margin);
    ``F1`` is the distance of each voxel to the nearest one. The ``coverage`` fraction of the
    voxels nearest to a point is inside a patch (the threshold is that quantile of ``F1``), with a
    smooth edge ``softness`` (relative to the threshold) wide:
    ``density = background + (1 - background) * (1 - smoothstep(F1 / thr, 1 - s, 1 + s))``,
    times ``exp(-z / H)`` when ``scale_height_m`` is given.

    Parameters
    ----------
    fog : Fog
    rng : numpy.random.Generator
        The only source of randomness.
    patch_size_m : float
        Mean spacing of the feature points (horizontal, m).
    coverage : float
        Fraction of the voxels inside patches (0..1).
    aspect : float
        Vertical over horizontal size of a patch (fog patches are flat).
    """
    from scipy.spatial import cKDTree

    _check_fog(fog)
    check_rng(rng)
    size = real_scalar(patch_size_m, "patch_size_m", lo=0.0, lo_open=True)
    asp = real_scalar(aspect, "aspect", lo=0.0, lo_open=True)
    soft = real_scalar(softness, "softness", lo=0.0, hi=1.0)
    coverage = real_scalar(coverage, "coverage", lo=0.0, hi=1.0)
    background = real_scalar(background, "background", lo=0.0, hi=1.0)
    lo, hi = _xy_box(extent_m, center_xy_m, bottom_m, real_scalar(top_m, "top_m"))
    shape = _check_shape(shape)
    # work in a space with z stretched by 1/aspect, where patches are round
    stretch = np.array([1.0, 1.0, 1.0 / asp])
    lo_s = np.asarray(lo) * stretch - size
    hi_s = np.asarray(hi) * stretch + size
    n_float = float(np.prod((hi_s - lo_s) / size))
    if not n_float <= MAX_WORLEY_POINTS:  # inf and NaN too
        raise FogsimInputError(f"patch_size_m={patch_size_m!r}, aspect={aspect!r}: ~{n_float:.3g} "
                               f"feature points (the box, stretched vertically by 1/aspect, over "
                               f"patch_size_m cubes); expected at most {MAX_WORLEY_POINTS:.3g}: a "
                               "larger patch_size_m or aspect, or a smaller box")
    n_pts = max(1, round(n_float))
    pts = lo_s + rng.random((n_pts, 3)) * (hi_s - lo_s)
    x, y, z = _centres(lo, hi, shape)
    grid = np.stack(np.meshgrid(z / asp, y, x, indexing="ij"), axis=-1)[..., ::-1].reshape(-1, 3)
    f1, _ = cKDTree(pts).query(grid, k=1)
    f1 = f1.reshape(shape)
    if coverage <= 0.0:
        patch = np.zeros(shape)
    else:
        thr = max(float(np.quantile(f1, coverage)), 1e-12)
        patch = 1.0 - _smoothstep(1.0 - soft, 1.0 + soft, f1 / thr) if soft > 0 else (f1 <= thr) * 1.0
    prof = _height_profile(z, scale_height_m)[:, None, None]
    dens = ((background + (1.0 - background) * patch) * prof).astype(np.float32)
    return FogField(fog, dens, lo, hi, kind="worley")


def ground_fog(fog: Any, scale_height_m: float | None = None, top_m: float | None = None, *,
               ground_height_m: float | None = None, extent_m: float = 3000.0,
               center_xy_m: tuple[float, float] = (0.0, 0.0), nz: int = 64,
               bottom_m: float | None = None) -> FogField:
    r"""Ground fog: :math:`\rho(z) = e^{-(z - z_g)/H}` up to a top, constant in x and y -- the
    voxelised :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` (the one height model;
    ``fog`` may be one, or its ground-level :class:`Fog` with ``scale_height_m``).

    The box spans ``bottom_m`` (the ground, by default) to the top (``top_m``, or the height
    fog's own top; ``z_g + 14 H`` where the profile has fallen below 1e-6 if neither is finite)
    with ``nz`` voxels along z and 2 along x and y; below the ground the density is the ground's.
    The trilinear profile is piecewise linear between the cell centres (and constant in the half
    cells at the bottom and the top, so the top is sharp), so the optical depth converges to the
    closed form as :math:`O(\Delta z^2)`; the relative error is about
    :math:`(\Delta z / H)^2 / 12` on rays above the lowest cell centre. A ray that ends on the
    ground crosses the clamped bottom half cell, which holds :math:`e^{-\Delta z/2H}` rather than
    1: its error is first order, about :math:`\Delta z / 4H` times the share of its optical
    depth below :math:`\Delta z / 2` (measured 3.9e-3 relative for H = 8 m, top 40 m, nz = 64);
    ``bottom_m = z_g - (top - z_g) / (2 nz - 1)`` puts the lowest cell centre on the ground and
    brings that to the second-order error (5.0e-4) (``docs/heterogeneous.md#accuracy``).
    """
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    if isinstance(fog, ExponentialHeightFog):
        hf = fog
        if scale_height_m is not None or ground_height_m is not None:
            raise FogsimInputError("ground_fog: an ExponentialHeightFog carries its own scale height and "
                                   "ground; give scale_height_m=/ground_height_m= only with a Fog")
    else:
        if scale_height_m is None:
            raise FogsimInputError("ground_fog: give scale_height_m= (m) with a Fog")
        zg = 0.0 if ground_height_m is None else real_scalar(ground_height_m, "ground_height_m")
        hf = ExponentialHeightFog(_check_fog(fog), real_scalar(scale_height_m, "scale_height_m", lo=0.0,
                                                               lo_open=True), ground_height_m=zg)
    zg, H = hf.ground_height_m, hf.scale_height_m
    top = hf.top_m if top_m is None else min(real_scalar(top_m, "top_m"), hf.top_m)
    if not math.isfinite(top):
        top = zg + 14.0 * H
        if not abs(top) <= MAX_BOX_M:  # the default top, not one the user gave
            raise FogsimInputError(f"scale_height_m={H:g}: the box's default top, ground_height_m + "
                                   f"14 scale heights = {top:.3g} m, is beyond {MAX_BOX_M:g} m; expected "
                                   "a smaller scale height, or give top_m=")
    bottom = zg if bottom_m is None else real_scalar(bottom_m, "bottom_m")
    nz = int_scalar(nz, "nz", lo=2)
    _check_voxels(4 * nz, f"nz={nz} (an nz x 2 x 2 grid)")
    lo, hi = _xy_box(extent_m, center_xy_m, bottom, top)
    return FogField(hf.ground_fog(), hf.density_grid(lo, hi, int(nz)), lo, hi, kind="height",
                    ground_height_m=float(zg))


def valley_terrain(depth_m: float = 40.0, half_width_m: float = 150.0, along: str = "x",
                   floor_m: float = 0.0) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    r"""A valley-shaped ground :math:`z_g = z_0 + D\,(1 - e^{-(c/w)^2})`, ``c`` the coordinate
    across the valley (``y`` for a valley running along ``x``): ``z_g(x, y)`` for
    :func:`valley_fog`."""
    D, z0 = real_scalar(depth_m, "depth_m"), real_scalar(floor_m, "floor_m")
    w = real_scalar(half_width_m, "half_width_m", lo=0.0, lo_open=True)
    if along not in ("x", "y"):
        raise FogsimInputError(f"along={along!r}: expected 'x' or 'y'")

    def z_ground(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = np.asarray(y if along == "x" else x, np.float64)
        return z0 + D * (1.0 - np.exp(-(c / w) ** 2)) + 0.0 * np.asarray(x if along == "x" else y)

    return z_ground


def valley_fog(fog: Fog, terrain: Callable[[np.ndarray, np.ndarray], ArrayLike] | None = None, *,
               pool_height_m: float = 15.0, transition_m: float = 6.0, hill_fog: float = 0.2,
               hill_scale_height_m: float = 4.0, extent_m: float = 400.0,
               center_xy_m: tuple[float, float] = (0.0, 0.0), top_m: float | None = None,
               shape: tuple[int, int, int] = (32, 96, 96)) -> FogField:
    r"""Valley fog: fog pooled below a level ``pool_height_m`` over a terrain ``z_g(x, y)``, with
    a thin ground-hugging layer over the hills above it.

    .. math:: \rho = \max\Big(1 - \mathrm{smoothstep}(z_p - \tfrac{w}{2}, z_p + \tfrac{w}{2}, z),\;
              f_h\, e^{-\max(z - z_g(x, y), 0)/h}\Big)

    (``w = transition_m``, ``f_h = hill_fog``, ``h = hill_scale_height_m``). Inside the ground the
    density is that of the ground surface above (rays stop at the surface). ``terrain`` is a
    function of world x, y arrays (metres) returning the ground height; by default
    :func:`valley_terrain` (a valley 40 m deep along x). The box spans from the lowest ground
    (less one voxel) to ``top_m`` (default: above the pool and the hill layer).
    """
    _check_fog(fog)
    zp = real_scalar(pool_height_m, "pool_height_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    tr = real_scalar(transition_m, "transition_m", lo=0.0, lo_open=True, hi=MAX_BOX_M)
    fh = real_scalar(hill_fog, "hill_fog", lo=0.0, hi=1.0)
    hh = real_scalar(hill_scale_height_m, "hill_scale_height_m", lo=0.0, lo_open=True)
    shape = _check_shape(shape)
    z_ground = valley_terrain() if terrain is None else terrain
    if not callable(z_ground):
        raise FogsimInputError(f"terrain={terrain!r}: expected a function z_ground(x, y) -> heights (m)")
    lo2, hi2 = _xy_box(extent_m, center_xy_m, 0.0, 1.0)
    nz, ny, nx = shape
    x, y, _ = _centres(lo2, hi2, (2, ny, nx))
    zg = np.asarray(z_ground(x[None, :], y[:, None]))
    if zg.dtype.kind not in "iuf":
        raise FogsimInputError(f"terrain: returned {zg.dtype} values; expected heights in metres")
    try:
        zg = np.broadcast_to(zg.astype(np.float64, copy=False), (ny, nx))
    except ValueError:
        raise FogsimInputError(f"terrain: returned heights of shape {zg.shape}; expected ({ny}, {nx}) "
                               f"for x of shape (1, {nx}) and y of shape ({ny}, 1) (or a shape that "
                               "broadcasts to it)") from None
    if not np.isfinite(zg).all():
        raise FogsimInputError("terrain: returned non-finite heights")
    zmin, zmax = float(zg.min()), float(zg.max())
    top = max(zp + tr, zmax + (5 * hh if fh > 0 else 0.0)) + 1.0 if top_m is None else \
        real_scalar(top_m, "top_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    bottom = zmin - (top - zmin) / max(nz - 1, 1)
    if not top > bottom:
        raise FogsimInputError(f"top_m={top_m!r}: expected a top above the lowest ground ({zmin:g} m)")
    lo, hi = (lo2[0], lo2[1], bottom), (hi2[0], hi2[1], top)
    _, _, z = _centres(lo, hi, shape)
    zz = np.maximum(z[:, None, None], zg[None])  # inside the ground: the surface's density
    pool = 1.0 - _smoothstep(zp - 0.5 * tr, zp + 0.5 * tr, zz)
    layer = fh * np.exp(-np.maximum(zz - zg[None], 0.0) / hh)
    return FogField(fog, np.maximum(pool, layer).astype(np.float32), lo, hi, kind="valley")


def visibility_gradient(fog_near: Fog, fog_far: Fog, *, direction: Any = "x", start_m: float = 0.0,
                        end_m: float = 300.0, ramp: str = "log", extent_m: float = 600.0,
                        center_xy_m: tuple[float, float] = (0.0, 0.0), top_m: float = 100.0,
                        bottom_m: float = -1.0, shape: tuple[int, int, int] | None = None) -> FogField:
    r"""Fog whose extinction ramps along a horizontal direction: ``fog_near`` up to ``start_m``,
    ``fog_far`` beyond ``end_m`` (positions along the unit ``direction`` from the world origin),
    geometric in between (``ramp="log"``: the visibility changes by the same factor per metre) or
    linear in extinction (``"linear"``; used when one of the fogs is clear). Constant in height up
    to ``top_m``.

    The two fogs must share their optics (albedo, g, Angstrom exponent, backscatter k); the
    reference fog is ``fog_near`` (``fog_far`` when ``fog_near`` is clear). ``direction`` is
    ``"x"``, ``"y"``, ``"-x"``, ``"-y"`` or an (x, y) vector; ``shape`` defaults to
    (2, 2, 128) along x, (2, 128, 2) along y and (2, 128, 128) otherwise.
    """
    a, b = _check_fog(fog_near), _check_fog(fog_far)
    for name in ("albedo", "hg_g", "angstrom_exponent", "backscatter_k", "reference_wavelength_nm"):
        if getattr(a, name) != getattr(b, name):
            raise FogsimInputError(f"visibility_gradient: fog_near and fog_far differ in {name} "
                                   f"({getattr(a, name)!r} vs {getattr(b, name)!r}); one field has one optics")
    named = {"x": (1.0, 0.0), "-x": (-1.0, 0.0), "y": (0.0, 1.0), "-y": (0.0, -1.0)}
    if isinstance(direction, str):
        if direction not in named:
            raise FogsimInputError(f"direction={direction!r}: expected 'x', 'y', '-x', '-y' or an (x, y) vector")
        dx, dy = named[direction]
    else:
        try:
            dx, dy = (float(v) for v in direction)
        except (TypeError, ValueError):
            raise FogsimInputError(f"direction={direction!r}: expected an (x, y) vector") from None
        nrm = math.hypot(dx, dy)
        if not (math.isfinite(nrm) and nrm > 0):
            raise FogsimInputError(f"direction={direction!r}: expected a non-zero horizontal vector")
        dx, dy = dx / nrm, dy / nrm
    s0 = real_scalar(start_m, "start_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    s1 = real_scalar(end_m, "end_m", lo=-MAX_BOX_M, hi=MAX_BOX_M)
    if not s1 > s0:
        raise FogsimInputError(f"end_m={end_m!r}: expected end_m > start_m={start_m!r}")
    if ramp not in ("log", "linear"):
        raise FogsimInputError(f"ramp={ramp!r}: expected 'log' or 'linear'")
    if shape is None:
        shape = (2, 2, 128) if dy == 0 else (2, 128, 2) if dx == 0 else (2, 128, 128)
    shape = _check_shape(shape)
    lo, hi = _xy_box(extent_m, center_xy_m, bottom_m, top_m)
    ref = a if a.sigma_t_per_m > 0 else b
    if ref.sigma_t_per_m == 0:
        return FogField(ref, np.zeros(shape, np.float32), lo, hi, kind="gradient")
    ratio = max(a.sigma_t_per_m, b.sigma_t_per_m) / ref.sigma_t_per_m  # the largest density
    if not ratio <= float(np.finfo(np.float32).max):
        raise FogsimInputError(f"fog_far: extinction {b.sigma_t_per_m:.3g}/m is {ratio:.3g} times "
                               f"fog_near's ({a.sigma_t_per_m:.3g}/m); expected a ratio within float32 "
                               "(3.4e38: the relative density's storage)")
    x, y, _ = _centres(lo, hi, shape)
    s = dx * x[None, :] + dy * y[:, None]
    t = np.clip((s - s0) / (s1 - s0), 0.0, 1.0)
    sa, sb = a.sigma_t_per_m, b.sigma_t_per_m
    sig = sa * (sb / sa) ** t if ramp == "log" and sa > 0 and sb > 0 else sa + (sb - sa) * t
    dens = np.broadcast_to((sig / ref.sigma_t_per_m)[None], shape).astype(np.float32)
    return FogField(ref, dens, lo, hi, kind="gradient")


# ---------------------------------------------------------------------------------------------
# time: advection and diffusion
# ---------------------------------------------------------------------------------------------
_BOUNDARIES = ("clamp", "zero", "periodic")


def _taps(n: int, shift: float, boundary: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis trilinear taps of the backtrace ``i - shift`` (index units): (n, 2) indices and
    weights. ``zero``: clear air in ghost cells beyond the faces, the taps outside weigh 0 (a
    linear ramp from the edge voxel to 0 over one cell). Keeping the field's clamped half cells
    instead made every step below half a voxel bring in no clear air at all, so a loop of small
    per-frame steps behaved as ``clamp`` for ever."""
    g = np.arange(n, dtype=np.float64) - shift
    if boundary == "clamp":
        g = np.clip(g, 0.0, n - 1.0)
    f0 = np.floor(g)
    w1 = g - f0
    i0 = f0.astype(np.int64)
    idx = np.stack([i0, i0 + 1], axis=1)
    w = np.stack([1.0 - w1, w1], axis=1)
    if boundary == "periodic":
        idx %= n
    else:
        if boundary == "zero":
            w[(idx < 0) | (idx > n - 1)] = 0.0
        idx = np.clip(idx, 0, n - 1)
    return np.ascontiguousarray(idx), np.ascontiguousarray(w)


def _diffuse(dens: np.ndarray, diffusion_m2: float, voxel_m: tuple[float, float, float], periodic: bool) -> np.ndarray:
    """Diffuse by kappa*t = diffusion_m2 (m^2): explicit steps while few are needed, else the exact
    spectral solution of the discrete heat equation (DCT for zero-flux faces, FFT periodic)."""
    hx, hy, hz = voxel_m
    lam = 2.0 * (1 / hx ** 2 + 1 / hy ** 2 + 1 / hz ** 2)  # explicit stability: kappa dt lam <= 1
    n_sub = max(1, math.ceil(diffusion_m2 * lam / 0.9))
    if n_sub <= 8:
        k = diffusion_m2 / n_sub
        src = np.array(dens, np.float64)
        out = np.empty_like(src)
        _jit()
        for _ in range(n_sub):
            _k_diffuse(src, k / hz ** 2, k / hy ** 2, k / hx ** 2, periodic, out)
            src, out = out, src
        return src
    import scipy.fft as sfft

    nz, ny, nx = dens.shape
    axes_h = ((0, nz, hz), (1, ny, hy), (2, nx, hx))
    if periodic:
        spec = sfft.fftn(dens)
        lam_t = 0.0
        for ax, n, h in axes_h:
            k = np.arange(n)
            lam_a = (2.0 / h ** 2) * (1.0 - np.cos(2.0 * np.pi * k / n))
            lam_t = lam_t + lam_a.reshape([-1 if i == ax else 1 for i in range(3)])
        return np.real(sfft.ifftn(spec * np.exp(-diffusion_m2 * lam_t)))
    spec = sfft.dctn(dens, type=2, norm="ortho")
    lam_t = 0.0
    for ax, n, h in axes_h:
        k = np.arange(n)
        lam_a = (2.0 / h ** 2) * (1.0 - np.cos(np.pi * k / n))
        lam_t = lam_t + lam_a.reshape([-1 if i == ax else 1 for i in range(3)])
    return sfft.idctn(spec * np.exp(-diffusion_m2 * lam_t), type=2, norm="ortho")


def _transport(field: FogField, displacement_m: np.ndarray, diffusion_m2: float, boundary: str) -> FogField:
    if boundary not in _BOUNDARIES:
        raise FogsimInputError(f"boundary={boundary!r}: expected one of {', '.join(_BOUNDARIES)}")
    src = field.density
    vx, vy, vz = field.voxel_size_m
    _jit()
    if displacement_m.ndim == 1:
        # a uniform displacement: the trilinear backtrace is the tensor product of three 1-D
        # two-tap interpolations, done as three passes (float64 in between)
        out = src
        shifts = (displacement_m[2] / vz, displacement_m[1] / vy, displacement_m[0] / vx)
        for axis, (n, shift) in enumerate(zip(src.shape, shifts)):
            if shift == 0.0:
                continue
            j, w = _taps(n, shift, boundary)
            nxt = np.empty(src.shape)
            if axis == 2:
                x = np.arange(n)
                m = n // 2
                off = int(j[m, 0] - m)
                run = (j[:, 0] == x + off) & (j[:, 1] == x + off + 1) & (w[:, 0] == w[m, 0]) & \
                    (w[:, 1] == w[m, 1])
                x0 = m
                while x0 > 0 and run[x0 - 1]:
                    x0 -= 1
                x1 = m + 1 if run[m] else m
                while run[m] and x1 < n and run[x1]:
                    x1 += 1
                if not run[m]:
                    x0 = x1 = 0
                _k_shift_x(out, j, w, x0, x1, off, nxt)
            else:
                _k_shift_rows(out, j, w, axis, nxt)
            out = nxt
    else:
        disp = np.ascontiguousarray(displacement_m / np.array([vx, vy, vz]), np.float64)
        out = np.empty(src.shape)
        _k_backtrace(src, disp, _BOUNDARIES.index(boundary), out)
    if diffusion_m2 > 0:
        out = np.maximum(_diffuse(out, diffusion_m2, (vx, vy, vz), boundary == "periodic"), 0.0)
    # non-negative weights keep the density >= 0 (the spectral diffusion is clipped at 0 above)
    return replace(field, density=np.asarray(out, np.float32))


# -- fog that moves: mass-conserving transport (docs/heterogeneous.md#fog-that-moves) ---------------
#: Boundaries of the conservative scheme: the three above (open faces: what flows in is the edge
#: cell's fog, clear air, or the other side's) and ``"closed"`` (no flux through the box faces).
_CONSERVATIVE_BOUNDARIES = ("clamp", "zero", "periodic", "closed")
#: Substeps keep sum_a (3 C_a + 2 D dt / h_a^2) <= this (C_a the largest Courant number along
#: axis a): the bound under which the update is positive (each cell loses at most what it has).
_POSITIVE_BUDGET = 1.0

#: FogTransport uses numba's threads from this many voxels on (one thread below).
PARALLEL_MIN_VOXELS = 1 << 20

#: Physical constants of the settling velocity (SI): liquid water, air at 10 degC, 1013 hPa.
WATER_DENSITY_KG_M3 = 999.7
AIR_DENSITY_KG_M3 = 1.247
AIR_VISCOSITY_PA_S = 1.76e-5
GRAVITY_M_S2 = 9.80665


def stokes_settling_velocity_m_per_s(radius_m: ArrayLike, *, water_density_kg_m3: float = WATER_DENSITY_KG_M3,
                                     air_density_kg_m3: float = AIR_DENSITY_KG_M3,
                                     viscosity_pa_s: float = AIR_VISCOSITY_PA_S,
                                     gravity_m_s2: float = GRAVITY_M_S2) -> np.ndarray:
    r"""Terminal (Stokes) fall speed of a fog droplet of radius ``radius_m`` in still air.

    .. math::  v_s = \frac{2 r^2 (\rho_w - \rho_a) g}{9 \mu}

    (Stokes drag balancing gravity less buoyancy; valid for a droplet Reynolds number
    :math:`2 r v_s \rho_a / \mu \ll 1`, i.e. r below ~30 um; Pruppacher & Klett, *Microphysics of
    Clouds and Precipitation*, 2nd ed. 1997, sec. 10.2). Fog droplets, r = 5 / 10 / 20 um: 0.31 /
    1.2 / 4.9 cm/s.
    """
    r = np.asarray(radius_m, np.float64)
    if not (np.isfinite(r).all() and (r > 0).all()):
        raise FogsimInputError("radius_m: expected droplet radii > 0 m")
    return 2.0 * r ** 2 * (water_density_kg_m3 - air_density_kg_m3) * gravity_m_s2 / (9.0 * viscosity_pa_s)


def stokes_number(radius_m: ArrayLike, speed_m_per_s: ArrayLike, length_m: ArrayLike, *,
                  water_density_kg_m3: float = WATER_DENSITY_KG_M3,
                  viscosity_pa_s: float = AIR_VISCOSITY_PA_S) -> np.ndarray:
    r"""Stokes number of a droplet in a flow of speed ``speed_m_per_s`` around an obstacle of size
    ``length_m``: its response time over the flow's time scale,

    .. math::  \mathrm{St} = \frac{\tau_p U}{L}, \qquad \tau_p = \frac{2 \rho_w r^2}{9 \mu}

    (``St << 1``: the droplet follows the streamlines, a passive scalar; Crowe et al., *Multiphase
    Flows with Droplets and Particles*, 2nd ed. 2011, sec. 3.4). A 10 um droplet: tau_p = 1.3 ms,
    St = 0.006 in a 5 m/s wind around a 1 m obstacle.
    """
    r = np.asarray(radius_m, np.float64)
    u = np.asarray(speed_m_per_s, np.float64)
    L = np.asarray(length_m, np.float64)
    if not (np.isfinite(r).all() and (r > 0).all() and np.isfinite(u).all() and (L > 0).all()):
        raise FogsimInputError("stokes_number: expected radius_m > 0, finite speed_m_per_s, length_m > 0")
    return 2.0 * water_density_kg_m3 * r ** 2 / (9.0 * viscosity_pa_s) * np.abs(u) / L


@dataclass(frozen=True, eq=False)
class StaggeredWind:
    """A wind on the faces of a field's grid (the MAC grid): the normal component on every face.

    ``u_m_per_s`` (nz, ny, nx + 1) on the x faces (face ``i`` between cells ``i - 1`` and ``i``;
    0 and nx are the box faces), ``v_m_per_s`` (nz, ny + 1, nx), ``w_m_per_s`` (nz + 1, ny, nx).
    What :func:`divergence_free_wind` returns; every transport function takes it as a wind.
    """

    u_m_per_s: np.ndarray
    v_m_per_s: np.ndarray
    w_m_per_s: np.ndarray

    def __post_init__(self) -> None:
        arrs = [np.asarray(a, np.float64) for a in (self.u_m_per_s, self.v_m_per_s, self.w_m_per_s)]
        if any(a.ndim != 3 for a in arrs):
            raise FogsimInputError("StaggeredWind: expected three 3-D face arrays (u, v, w)")
        nz, ny, nx1 = arrs[0].shape
        want = [(nz, ny, nx1), (nz, ny + 1, nx1 - 1), (nz + 1, ny, nx1 - 1)]
        if [a.shape for a in arrs] != want or not all(np.isfinite(a).all() for a in arrs):
            raise FogsimInputError(f"StaggeredWind: expected finite faces {want}, got {[a.shape for a in arrs]}")
        for name, a in zip(("u_m_per_s", "v_m_per_s", "w_m_per_s"), arrs):
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @property
    def shape(self) -> tuple[int, int, int]:
        """The grid (nz, ny, nx) of cells it belongs to."""
        nz, ny, nx1 = self.u_m_per_s.shape
        return nz, ny, nx1 - 1

    def divergence_per_s(self, voxel_size_m: tuple[float, float, float]) -> np.ndarray:
        """Discrete divergence (nz, ny, nx), 1/s: the net outflow of each cell over its volume."""
        hx, hy, hz = voxel_size_m
        return (np.diff(self.u_m_per_s, axis=2) / hx + np.diff(self.v_m_per_s, axis=1) / hy
                + np.diff(self.w_m_per_s, axis=0) / hz)


def _face_axes(field: FogField) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """World (x, y, z) coordinate vectors of the x, y and z face centres (each a 3-tuple)."""
    x, y, z = field.cell_centres()
    lo, hi = field.bounds_min_m, field.bounds_max_m
    nz, ny, nx = field.shape
    xf, yf, zf = (np.linspace(lo[i], hi[i], n + 1) for i, n in enumerate((nx, ny, nz)))
    return (xf, y, z), (x, yf, z), (x, y, zf)


def _is_uniform(w: np.ndarray) -> bool:
    return w.ndim == 1 or bool(np.all(w == w.reshape(-1, 3)[0]))


def _as_cell_wind(field: FogField, wind: Any) -> np.ndarray | None:
    """A (3,) or (nz, ny, nx, 3) cell-centred wind from the accepted forms; None for a callable
    or a StaggeredWind (handled on the faces)."""
    if callable(wind) or isinstance(wind, StaggeredWind):
        return None
    w = np.asarray(wind, np.float64)
    if w.shape == (3,) + field.shape and w.shape != field.shape + (3,):
        w = np.moveaxis(w, 0, -1)
    if w.shape != (3,) and w.shape != field.shape + (3,):
        raise FogsimInputError(f"wind_m_per_s: expected (3,) m/s (x, y, z), a cell field {field.shape + (3,)} "
                               f"or {(3,) + field.shape}, a StaggeredWind or a callable wind(x, y, z), got "
                               f"shape {w.shape}")
    if not np.isfinite(w).all():
        raise FogsimInputError("wind_m_per_s: expected finite values")
    return w


def _check_solid(field: FogField, solid: Any) -> np.ndarray | None:
    if solid is None:
        return None
    m = np.asarray(solid)
    if m.shape != field.shape or m.dtype.kind not in "biu":
        raise FogsimInputError(f"solid: expected a boolean (nz, ny, nx) = {field.shape} obstacle mask, got "
                               f"{m.dtype} {m.shape}")
    m = np.ascontiguousarray(m != 0)
    return m if m.any() else None


def _faces_from(field: FogField, wind: Any, boundary: str, dtype: type = np.float64) -> list[np.ndarray]:
    """The face-normal wind [U, V, W] (new arrays of ``dtype``) of any accepted wind form."""
    nz, ny, nx = field.shape
    shapes = [(nz, ny, nx + 1), (nz, ny + 1, nx), (nz + 1, ny, nx)]
    if isinstance(wind, StaggeredWind):
        if wind.shape != field.shape:
            raise FogsimInputError(f"wind_m_per_s: a StaggeredWind of grid {wind.shape}, the field is {field.shape}")
        return [np.array(a, dtype) for a in (wind.u_m_per_s, wind.v_m_per_s, wind.w_m_per_s)]
    if callable(wind):
        faces = []
        for comp, (xs, ys, zs) in enumerate(_face_axes(field)):
            try:
                val = wind(xs[None, None, :], ys[None, :, None], zs[:, None, None])
                a = np.broadcast_to(np.asarray(val[comp], np.float64), shapes[comp]).copy()
            except FogsimInputError:
                raise
            except Exception as exc:  # noqa: BLE001 - a user callable: say what was expected
                raise FogsimInputError(f"wind_m_per_s: a callable wind(x, y, z) must return (u, v, w) "
                                       f"broadcastable to the grid ({type(exc).__name__}: {exc})") from None
            if not np.isfinite(a).all():
                raise FogsimInputError("wind_m_per_s: the callable returned non-finite values")
            faces.append(a.astype(dtype))
        return faces
    w = _as_cell_wind(field, wind)
    if w.ndim == 1:
        return [np.full(sh, w[i], dtype) for i, sh in enumerate(shapes)]
    faces = []
    for axis, comp in ((2, 0), (1, 1), (0, 2)):
        c = w[..., comp]
        n = c.shape[axis]
        first = np.take(c, [0], axis=axis)
        last = np.take(c, [n - 1], axis=axis)
        mid = 0.5 * (np.take(c, range(n - 1), axis=axis) + np.take(c, range(1, n), axis=axis))
        if boundary == "periodic":
            first = last = 0.5 * (first + last)
        faces.append(np.concatenate([first, mid, last], axis=axis).astype(dtype))
    return faces


def _open_faces(shape: tuple[int, int, int], solid: np.ndarray | None, boundary: str) -> list[np.ndarray]:
    """Boolean masks of the faces wind may cross: not touching an obstacle, and not a box face
    when the boundary is closed."""
    nz, ny, nx = shape
    out = []
    for axis, fshape in ((2, (nz, ny, nx + 1)), (1, (nz, ny + 1, nx)), (0, (nz + 1, ny, nx))):
        m = np.ones(fshape, bool)
        if solid is not None:
            s = solid
            pad = [(0, 0)] * 3
            pad[axis] = (1, 0)
            lo_side = np.pad(s, pad, mode="wrap" if boundary == "periodic" else "constant")
            pad[axis] = (0, 1)
            hi_side = np.pad(s, pad, mode="wrap" if boundary == "periodic" else "constant")
            m &= ~(lo_side | hi_side)
        if boundary == "closed":
            idx = [slice(None)] * 3
            idx[axis] = 0
            m[tuple(idx)] = False
            idx[axis] = -1
            m[tuple(idx)] = False
        out.append(m)
    return out


def face_winds(field: FogField, wind_m_per_s: Any, *, solid: ArrayLike | None = None, boundary: str = "clamp",
               settling_m_per_s: float = 0.0) -> StaggeredWind:
    """The wind the transport uses, on the faces of ``field``'s grid.

    ``wind_m_per_s``: (3,) uniform; a cell-centred field (nz, ny, nx, 3) or (3, nz, ny, nx) (each
    face the mean of its two cells, a box face its cell's); a callable ``wind(x, y, z) -> (u, v, w)``
    of world coordinates (broadcast; evaluated at the face centres, so a solenoidal function gives
    a discretely divergence-free wind); or a :class:`StaggeredWind`. Then the wind is 0 on every
    face touching a ``solid`` cell (and on the box faces with ``boundary="closed"``), and the
    droplets' settling ``settling_m_per_s`` (>= 0, e.g.
    :func:`stokes_settling_velocity_m_per_s`) is subtracted from the vertical wind on the open
    faces (at an open ground face it is deposition).
    """
    if not isinstance(field, FogField):
        raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
    return StaggeredWind(*_face_winds(field, wind_m_per_s, _check_solid(field, solid), boundary,
                                      settling_m_per_s, np.float64))


def _face_winds(field: FogField, wind: Any, solid: np.ndarray | None, boundary: str, settling_m_per_s: float,
                dtype: type) -> list[np.ndarray]:
    if boundary not in _CONSERVATIVE_BOUNDARIES:
        raise FogsimInputError(f"boundary={boundary!r}: expected one of {', '.join(_CONSERVATIVE_BOUNDARIES)}")
    vs = real_scalar(settling_m_per_s, "settling_m_per_s")
    if vs < 0:
        raise FogsimInputError(f"settling_m_per_s={settling_m_per_s!r}: expected a fall speed >= 0 m/s")
    faces = _faces_from(field, wind, boundary, dtype)
    if vs:
        faces[2] -= vs
    if solid is not None or boundary == "closed":
        for f, ok in zip(faces, _open_faces(field.shape, solid, boundary)):
            f[~ok] = 0.0
    if boundary == "periodic":  # the two box faces of an axis are one face
        faces[0][..., -1] = faces[0][..., 0]
        faces[1][:, -1] = faces[1][:, 0]
        faces[2][-1] = faces[2][0]
    return faces


def divergence_free_wind(field: FogField, wind_m_per_s: Any, *, solid: ArrayLike | None = None,
                         boundary: str = "clamp", rtol: float = 1e-8) -> StaggeredWind:
    r"""The nearest divergence-free wind that does not blow into the obstacles (a potential-flow
    correction): ``w' = w - grad(phi)`` with :math:`\nabla^2\phi = \nabla\cdot\mathbf{w}` on the
    open cells (the Helmholtz-Hodge projection of the MAC grid: Harlow & Welch 1965, Chorin 1968).

    The faces of :func:`face_winds` (solid faces 0) are kept on the box sides and the ground;
    with open boundaries (``"clamp"``, ``"zero"``) the box top is open (``phi = 0``: air may go
    over the buildings), with ``"closed"`` no face is, with ``"periodic"`` the box wraps. Solved by
    conjugate gradients (scipy, Jacobi preconditioner) to ``rtol``. A uniform wind along a
    street of buildings stays almost uniform; in front of a car it turns over and around it, so
    the transport does not pile fog up against the car's upwind face.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import LinearOperator, cg

    m = _check_solid(field, solid)
    sw = face_winds(field, wind_m_per_s, solid=m, boundary=boundary)
    faces = [np.array(a) for a in (sw.u_m_per_s, sw.v_m_per_s, sw.w_m_per_s)]
    hx, hy, hz = field.voxel_size_m
    fluid = np.ones(field.shape, bool) if m is None else ~m
    idx = -np.ones(field.shape, np.int64)
    idx[fluid] = np.arange(int(fluid.sum()))
    n = int(fluid.sum())
    opened = _open_faces(field.shape, m, boundary)
    rows, cols, vals = [], [], []
    diag = np.zeros(n)
    for axis, h, ok in ((2, hx, opened[0]), (1, hy, opened[1]), (0, hz, opened[2])):
        sl_lo = [slice(None)] * 3
        sl_hi = [slice(None)] * 3
        sl_lo[axis] = slice(None, -1)
        sl_hi[axis] = slice(1, None)
        # interior faces between cells k-1 and k along the axis
        face_inner = [slice(None)] * 3
        face_inner[axis] = slice(1, -1)
        okf = ok[tuple(face_inner)]
        a = idx[tuple(sl_lo)][okf]
        b = idx[tuple(sl_hi)][okf]
        pairs = [(a, b)]
        if boundary == "periodic":
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[axis] = 0
            last[axis] = -1
            okw = ok[tuple(first)]
            pairs.append((idx[tuple(last)][okw], idx[tuple(first)][okw]))
        c = 1.0 / h ** 2
        for a, b in pairs:
            rows += [a, b]
            cols += [b, a]
            vals += [np.full(a.size, -c), np.full(a.size, -c)]
            np.add.at(diag, a, c)
            np.add.at(diag, b, c)
    top_open = boundary in ("clamp", "zero")
    if top_open:  # phi = 0 one cell above the box top
        top = idx[-1][fluid[-1] & opened[2][-1]]
        np.add.at(diag, top, 1.0 / hz ** 2)
    A = sp.csr_matrix((np.concatenate(vals + [diag]), (np.concatenate(rows + [np.arange(n)]),
                                                       np.concatenate(cols + [np.arange(n)]))), shape=(n, n))
    div = sw.divergence_per_s(field.voxel_size_m)[fluid]
    rhs = -div
    if not top_open:
        rhs = rhs - rhs.mean()  # singular (phi up to a constant): keep the right side in its range
    inv = 1.0 / np.where(diag > 0, diag, 1.0)
    pre = LinearOperator((n, n), matvec=lambda v: inv * v)
    phi_v, info = cg(A, rhs, rtol=rtol, atol=0.0, maxiter=20000, M=pre)
    if info != 0:
        raise FogsimInputError(f"divergence_free_wind: the pressure solve did not converge (info {info})")
    phi = np.zeros(field.shape)
    phi[fluid] = phi_v
    for axis, h, f, ok in ((2, hx, faces[0], opened[0]), (1, hy, faces[1], opened[1]), (0, hz, faces[2], opened[2])):
        grad = np.diff(phi, axis=axis) / h
        face_inner = [slice(None)] * 3
        face_inner[axis] = slice(1, -1)
        f[tuple(face_inner)] -= np.where(ok[tuple(face_inner)], grad, 0.0)
        if boundary == "periodic":
            first = [slice(None)] * 3
            last = [slice(None)] * 3
            first[axis] = 0
            last[axis] = -1
            g = (np.take(phi, 0, axis=axis) - np.take(phi, -1, axis=axis)) / h
            f[tuple(first)] -= np.where(ok[tuple(first)], g, 0.0)
            f[tuple(last)] = f[tuple(first)]
    if top_open:
        f = faces[2]
        f[-1] -= np.where(opened[2][-1], (0.0 - phi[-1]) / hz, 0.0)
    return StaggeredWind(*faces)


def _ffsl_np(u: np.ndarray, c: float, a2, a1, b1, b2) -> np.ndarray:
    """numpy twin of the kernel's face flux (for the boundary budget)."""
    def mc(dl, dr):
        return 0.5 * (np.copysign(1.0, dl) + np.copysign(1.0, dr)) * np.minimum(
            np.minimum(2.0 * np.abs(dl), 2.0 * np.abs(dr)), 0.5 * np.abs(dl + dr))
    pos = u * (a1 + 0.5 * (1.0 - u * c) * mc(a1 - a2, b1 - a1))
    neg = u * (b1 - 0.5 * (1.0 + u * c) * mc(b1 - a1, b2 - b1))
    return np.where(u >= 0.0, pos, neg)


class FogTransport:
    r"""Mass-conserving transport of a fog density by a (spatially varying) wind, with diffusion,
    settling and obstacles: the operator :func:`advect` (``scheme="conservative"``) and
    :class:`FieldSequence` step with.

    .. math::  \partial_t\rho + \nabla\cdot(\mathbf{w}\rho) = \kappa\nabla^2\rho

    in flux form on the field's grid (finite volumes; ``docs/heterogeneous.md#fog-that-moves``):
    the wind on the cell faces (:func:`face_winds`; 0 on faces touching an obstacle), the flux
    through each face the 1-D flux-form semi-Lagrangian flux -- the mass of the upwind cell's
    piecewise-linear profile (monotonized-central limited slope, van Leer 1977) that the wind
    carries across the face in ``dt`` (Lin & Rood 1996, *Mon. Wea. Rev.* 124, 2046; Leonard,
    Lock & MacVean 1996) -- summed over the three axes (unsplit), plus the explicit diffusive
    fluxes over the open faces. What leaves a cell enters its neighbour, so the mass changes only
    by what crosses the open box faces (:meth:`boundary_inflow`), to rounding; obstacles keep
    density 0 (nothing crosses their faces). Each call substeps so that
    :math:`\sum_a (3 C_a + 2\kappa\,\Delta t/h_a^2) \le 1`, under which the update is positive.
    Deterministic: every cell is computed from the old state only (numba, ``prange`` over z).

    Parameters
    ----------
    field : FogField
        The grid (shape and box) the transport works on.
    wind_m_per_s, solid, boundary, settling_m_per_s :
        As :func:`face_winds` (``boundary`` also ``"closed"``).
    diffusion_m2_per_s : float
        Turbulent diffusivity :math:`\kappa` (m^2/s, >= 0).
    threads : int or None
        numba threads of the step (the same result for any count); None: numba's default from
        :data:`PARALLEL_MIN_VOXELS` voxels on, one thread below (where starting threads costs
        more than it saves).
    """

    def __init__(self, field: FogField, wind_m_per_s: Any, *, diffusion_m2_per_s: float = 0.0,
                 solid: ArrayLike | None = None, boundary: str = "clamp", settling_m_per_s: float = 0.0,
                 threads: int | None = None) -> None:
        if not isinstance(field, FogField):
            raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise FogsimInputError(f"threads={threads!r}: expected None or an int >= 1")
        self.threads = threads
        self.shape = field.shape
        self.voxel_size_m = field.voxel_size_m
        self.boundary = boundary
        self.diffusion_m2_per_s = real_scalar(diffusion_m2_per_s, "diffusion_m2_per_s")
        if self.diffusion_m2_per_s < 0:
            raise FogsimInputError(f"diffusion_m2_per_s={diffusion_m2_per_s!r}: expected >= 0")
        self.solid = _check_solid(field, solid)
        self._faces32 = [np.ascontiguousarray(a) for a in
                         _face_winds(field, wind_m_per_s, self.solid, boundary, settling_m_per_s, np.float32)]
        self._open = None  # face masks, for gusts
        self._solid_u8 = (np.zeros((1, 1, 1), np.uint8) if self.solid is None
                          else np.ascontiguousarray(self.solid, np.uint8))
        self._cmax = [float(np.abs(a).max(initial=0.0)) / h for a, h in zip(self._faces32, self.voxel_size_m)]
        self.cell_volume_m3 = float(np.prod(self.voxel_size_m))

    @property
    def wind(self) -> StaggeredWind:
        """The face wind the transport uses (:func:`face_winds`, stored as float32)."""
        return StaggeredWind(*self._faces32)

    def substeps(self, dt_s: float, gust_m_per_s: ArrayLike | None = None) -> int:
        """How many explicit substeps one step of ``dt_s`` takes (positivity bound)."""
        g = np.zeros(3) if gust_m_per_s is None else np.abs(np.asarray(gust_m_per_s, np.float64))
        load = sum(3.0 * (c + gi / h) * dt_s + 2.0 * self.diffusion_m2_per_s * dt_s / h ** 2
                   for c, gi, h in zip(self._cmax, g, self.voxel_size_m))
        return max(1, math.ceil(load / _POSITIVE_BUDGET - 1e-12))

    def _faces(self, gust: np.ndarray | None) -> list[np.ndarray]:
        if gust is None or not np.any(gust):
            return self._faces32
        if self._open is None:
            self._open = _open_faces(self.shape, self.solid, self.boundary)
        return [np.ascontiguousarray(f + np.float32(g) * ok, np.float32)
                for f, g, ok in zip(self._faces32, gust, self._open)]

    def initial(self, field: FogField) -> np.ndarray:
        """The field's density as the transport's float64 state (0 inside the obstacles)."""
        if not isinstance(field, FogField) or field.shape != self.shape:
            raise FogsimInputError(f"field: expected a FogField of grid {self.shape}")
        rho = np.array(field.density, np.float64)
        if self.solid is not None:
            rho[self.solid] = 0.0
        return rho

    def mass(self, rho: np.ndarray) -> float:
        """Total fog: sum of the relative density times the cell volume (m^3 of density-1 fog)."""
        return float(np.sum(rho, dtype=np.float64)) * self.cell_volume_m3

    def boundary_inflow(self, rho: np.ndarray, dt_s: float, gust_m_per_s: ArrayLike | None = None) -> float:
        """Net fog (m^3 of density 1) one *explicit substep* of ``dt_s`` from ``rho`` brings in
        through the open box faces (inflow minus outflow); 0 for closed or periodic boxes."""
        if self.boundary in ("closed", "periodic"):
            return 0.0
        U, V, W = self._faces(None if gust_m_per_s is None else np.asarray(gust_m_per_s, np.float64))
        gz = 0.0 if self.boundary == "zero" else 1.0
        hx, hy, hz = self.voxel_size_m
        total = 0.0
        for axis, F, h, area in ((2, U, hx, hy * hz), (1, V, hy, hx * hz), (0, W, hz, hx * hy)):
            t = np.moveaxis(rho, axis, 0)
            f = np.moveaxis(np.asarray(F, np.float64), axis, 0)
            c = dt_s / h
            e0, e1 = t[0], t[1] if t.shape[0] > 1 else t[0]
            flo = _ffsl_np(f[0], c, gz * e0, gz * e0, e0, e1)
            l0, l1 = t[-1], t[-2] if t.shape[0] > 1 else t[-1]
            fhi = _ffsl_np(f[-1], c, l1, l0, gz * l0, gz * l0)
            total += float(np.sum(flo - fhi)) * dt_s * area
        return total

    def step_density(self, rho: np.ndarray, dt_s: float, gust_m_per_s: ArrayLike | None = None
                     ) -> tuple[np.ndarray, float]:
        """``rho`` (float64 state) ``dt_s`` seconds later, and the net fog that came in through
        the box faces meanwhile (m^3 of density 1; the mass changes by exactly that, to rounding)."""
        dt = real_scalar(dt_s, "dt_s")
        if dt < 0:
            raise FogsimInputError(f"dt_s={dt_s!r}: expected >= 0")
        if dt == 0:
            return rho.copy(), 0.0
        gust = None if gust_m_per_s is None else np.asarray(gust_m_per_s, np.float64)
        n = self.substeps(dt, gust)
        h = dt / n
        U, V, W = self._faces(gust)
        hx, hy, hz = self.voxel_size_m
        k = self.diffusion_m2_per_s * h
        src = np.ascontiguousarray(rho, np.float64)
        out = np.empty_like(src)
        inflow = 0.0
        budget = self.boundary in ("clamp", "zero")
        _jit_transport()
        import numba

        before = numba.get_num_threads()
        threads = self.threads or (before if src.size >= PARALLEL_MIN_VOXELS else 1)
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            for i in range(n):
                if budget:
                    inflow += self.boundary_inflow(src, h, gust)
                _k_ffsl_step(src, U, V, W, self._solid_u8, self.solid is not None, self.boundary == "zero",
                             self.boundary == "periodic", h, hx, hy, hz, k / hx ** 2, k / hy ** 2, k / hz ** 2,
                             out)
                if i == 0:
                    src = out
                    out = np.empty_like(src)
                else:
                    src, out = out, src
        finally:
            numba.set_num_threads(before)
        return src, inflow

    def step(self, field: FogField, dt_s: float) -> FogField:
        """The field ``dt_s`` seconds later (float32 density, clipped at 0 against rounding)."""
        rho, _ = self.step_density(self.initial(field), dt_s)
        return replace(field, density=np.maximum(rho, 0.0, out=rho).astype(np.float32))


def _scheme(field: FogField, wind: Any, scheme: str, solid: Any, boundary: str, settling: float) -> str:
    if scheme not in ("auto", "semi-lagrangian", "conservative"):
        raise FogsimInputError(f"scheme={scheme!r}: expected 'auto', 'semi-lagrangian' or 'conservative'")
    if scheme != "auto":
        return scheme
    if solid is not None or boundary == "closed" or settling or callable(wind) or isinstance(wind, StaggeredWind):
        return "conservative"
    w = _as_cell_wind(field, wind)
    return "semi-lagrangian" if _is_uniform(w) else "conservative"


def advect(field: FogField, wind_m_per_s: Any, dt_s: float, diffusion_m2_per_s: float = 0.0, *,
           boundary: str = "clamp", scheme: str = "auto", solid: ArrayLike | None = None,
           settling_m_per_s: float = 0.0) -> FogField:
    r"""The field ``dt_s`` seconds later, carried by the wind and diffused.

    Two schemes (``scheme``; ``"auto"``, the default, takes the first for a uniform wind without
    obstacles, closed faces or settling, else the second):

    * ``"semi-lagrangian"`` -- each voxel takes the trilinear value of the old field at the point
      the wind brought it from, :math:`\rho'(\mathbf{x}) = \rho(\mathbf{x} - \mathbf{w}\,\Delta t)`
      (numba; unconditionally stable, no CFL limit). A uniform wind is a pure shift (three 1-D
      passes): a constant field stays constant, the mass in the interior is conserved exactly,
      and :class:`FieldSequence` takes one step per frame from the initial field, so nothing
      accumulates. A per-voxel wind (first-order backtrace) is **not** mass-conserving.
    * ``"conservative"`` -- :class:`FogTransport`: the flux-form (finite-volume) semi-Lagrangian
      transport, mass-conserving for any wind (the mass changes by what crosses the open box
      faces only), with obstacles (``solid``: a boolean (nz, ny, nx) mask; no fog enters them, no
      wind crosses their faces), closed boxes (``boundary="closed"``) and droplet settling
      (``settling_m_per_s``). Explicit: substeps within its positivity bound.

    ``wind_m_per_s``: (3,) (x, y, z) m/s; a cell-centred field (nz, ny, nx, 3) or (3, nz, ny,
    nx); a callable ``wind(x, y, z) -> (u, v, w)``; or a :class:`StaggeredWind` (e.g. from
    :func:`divergence_free_wind`). ``boundary``: what flows in at the faces -- ``"clamp"`` (the
    edge voxels' fog, default), ``"zero"`` (clear air), ``"periodic"`` (wrap around) or
    ``"closed"`` (conservative scheme only).

    Diffusion ``diffusion_m2_per_s`` :math:`\kappa > 0`, :math:`\partial_t\rho = \kappa\nabla^2\rho`:
    with the semi-Lagrangian scheme explicit (FTCS) sub-steps within their stability limit when
    few are needed, else the exact solution of the discretised equation (DCT/FFT); in the
    conservative scheme in the same explicit update as the advection (zero-flux at the box faces
    unless periodic, and at the obstacles). Either way diffusion conserves the mass.
    """
    if not isinstance(field, FogField):
        raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
    dt = real_scalar(dt_s, "dt_s")
    kappa = real_scalar(diffusion_m2_per_s, "diffusion_m2_per_s")
    if dt < 0 or kappa < 0:
        raise FogsimInputError(f"dt_s={dt_s!r}, diffusion_m2_per_s={diffusion_m2_per_s!r}: expected >= 0")
    settling = real_scalar(settling_m_per_s, "settling_m_per_s")
    if _scheme(field, wind_m_per_s, scheme, solid, boundary, settling) == "conservative":
        return FogTransport(field, wind_m_per_s, diffusion_m2_per_s=kappa, solid=solid, boundary=boundary,
                            settling_m_per_s=settling).step(field, dt)
    if callable(wind_m_per_s) or isinstance(wind_m_per_s, StaggeredWind):
        raise FogsimInputError("wind_m_per_s: a callable or staggered wind needs scheme='conservative'")
    if boundary not in _BOUNDARIES:
        raise FogsimInputError(f"boundary={boundary!r}: expected one of {', '.join(_BOUNDARIES)} "
                               "('closed' needs scheme='conservative')")
    w = _as_cell_wind(field, wind_m_per_s)
    if w.ndim > 1 and _is_uniform(w) and scheme == "auto":
        w = w.reshape(-1, 3)[0].copy()
    return _transport(field, w * dt, kappa * dt, boundary)


class FieldSequence:
    r"""The fog of a sequence of frames: one field drifting with the wind (optionally gusty) and
    diffusing, evaluated at any frame time.

    Two ways, chosen as :func:`advect` chooses its scheme (``scheme="auto"``):

    * a **uniform** wind without obstacles, closed faces or settling: ``at(t)`` is the initial
      field moved by the wind's displacement up to ``t`` and diffused for ``t``, in *one*
      semi-Lagrangian step from the initial field (a uniform wind is a shift, so no numerical
      smoothing accumulates over frames);
    * otherwise (a wind field or callable, ``solid`` obstacles, ``boundary="closed"``,
      ``settling_m_per_s``): the mass-conserving :class:`FogTransport` stepped on a fixed clock of
      ``clock_s`` seconds from the initial field (the state at the latest clock node reached is
      kept, so frames in order cost one clock interval each); :meth:`inflow_m3` is the fog that
      came in through the open box faces, so ``mass_m3(t) = mass_m3(0) + inflow_m3(t)``.

    Either way the field at a time does not depend on which frames were asked for before. Gusts
    (``gust_m_per_s > 0``) are an Ornstein-Uhlenbeck perturbation of the wind (uniform in space)
    with correlation time ``gust_time_s``, drawn from ``rng`` on the clock (piecewise linear in
    between): the same seed gives the same drift.

    Examples
    --------
    >>> import numpy as np
    >>> from fogsim.physics import Fog
    >>> f0 = fbm_banks(Fog.from_mor(100.0), np.random.default_rng(0), shape=(8, 32, 32))
    >>> seq = FieldSequence(f0, wind_m_per_s=(3.0, 0.0, 0.0))
    >>> frames = list(seq.frames([0.0, 0.1, 0.2]))  # 10 fps
    >>> [round(float(seq.displacement_m(t)[0]), 2) for t in (0.0, 0.1, 0.2)]
    [0.0, 0.3, 0.6]
    """

    def __init__(self, field: FogField, wind_m_per_s: Any, *, diffusion_m2_per_s: float = 0.0,
                 gust_m_per_s: float = 0.0, gust_time_s: float = 5.0, rng: np.random.Generator | None = None,
                 clock_s: float = 0.1, boundary: str = "clamp", solid: ArrayLike | None = None,
                 settling_m_per_s: float = 0.0, scheme: str = "auto") -> None:
        if not isinstance(field, FogField):
            raise FogsimInputError(f"field: expected a FogField, got {type(field).__name__}")
        self.field = field
        self.diffusion_m2_per_s = real_scalar(diffusion_m2_per_s, "diffusion_m2_per_s")
        self.gust_m_per_s = real_scalar(gust_m_per_s, "gust_m_per_s")
        if self.diffusion_m2_per_s < 0 or self.gust_m_per_s < 0:
            raise FogsimInputError("diffusion_m2_per_s, gust_m_per_s: expected values >= 0")
        self.gust_time_s = real_scalar(gust_time_s, "gust_time_s", lo=0.0, lo_open=True)
        self.clock_s = real_scalar(clock_s, "clock_s", lo=0.0, lo_open=True)
        settling = real_scalar(settling_m_per_s, "settling_m_per_s")
        self.scheme = _scheme(field, wind_m_per_s, scheme, solid, boundary, settling)
        self.boundary = boundary
        self._transport: FogTransport | None = None
        if self.scheme == "conservative":
            self._transport = FogTransport(field, wind_m_per_s, diffusion_m2_per_s=self.diffusion_m2_per_s,
                                           solid=solid, boundary=boundary, settling_m_per_s=settling)
            w = None if callable(wind_m_per_s) or isinstance(wind_m_per_s, StaggeredWind) \
                else _as_cell_wind(field, wind_m_per_s)
            self.wind_m_per_s = w if w is not None and w.ndim == 1 else None
            self._node = (0, self._transport.initial(field), 0.0)  # clock node, state, inflow so far
        else:
            if boundary not in _BOUNDARIES:
                raise FogsimInputError(f"boundary={boundary!r}: expected one of {', '.join(_BOUNDARIES)}")
            w = _as_cell_wind(field, wind_m_per_s)
            if not _is_uniform(w):
                raise FogsimInputError("wind_m_per_s: a wind field needs scheme='conservative'")
            self.wind_m_per_s = w.reshape(-1, 3)[0].copy()
        if self.gust_m_per_s > 0:
            self._rng = check_rng(rng)
        elif rng is not None:
            check_rng(rng)
        # gust velocity at the clock nodes, and the displacement it carried up to each node
        self._gust = [np.zeros(3)]
        self._gust_disp = [np.zeros(3)]

    def _extend(self, k: int) -> None:
        a = math.exp(-self.clock_s / self.gust_time_s)
        sd = self.gust_m_per_s * math.sqrt(1.0 - a * a)
        while len(self._gust) <= k:
            g0 = self._gust[-1]
            g1 = a * g0 + sd * self._rng.standard_normal(3) * np.array([1.0, 1.0, 0.2])
            self._gust.append(g1)
            self._gust_disp.append(self._gust_disp[-1] + 0.5 * (g0 + g1) * self.clock_s)

    def _check_t(self, t_s: float) -> float:
        t = real_scalar(t_s, "t_s")
        if t < 0:
            raise FogsimInputError(f"t_s={t_s!r}: expected a time >= 0 s")
        return t

    def gust_displacement_m(self, t_s: float) -> np.ndarray:
        """How far the gusts alone have moved the fog at ``t_s`` (s): (3,) metres (0 without)."""
        t = self._check_t(t_s)
        if self.gust_m_per_s <= 0:
            return np.zeros(3)
        k = int(t // self.clock_s)
        self._extend(k + 1)
        frac = t - k * self.clock_s
        g0, g1 = self._gust[k], self._gust[k + 1]
        gt = g0 + (g1 - g0) * (frac / self.clock_s)
        return self._gust_disp[k] + 0.5 * (g0 + gt) * frac

    def displacement_m(self, t_s: float) -> np.ndarray:
        """How far the fog has moved at time ``t_s`` (s, >= 0): (3,) metres (a uniform wind)."""
        t = self._check_t(t_s)
        if self.wind_m_per_s is None:
            raise FogsimInputError("displacement_m: the wind is not uniform (no single displacement)")
        return self.wind_m_per_s * t + self.gust_displacement_m(t)

    def _state(self, t: float) -> tuple[np.ndarray, float]:
        """Conservative path: the float64 state at ``t`` and the inflow up to it."""
        tr = self._transport
        k = math.floor(t / self.clock_s + 1e-9)
        rest = t - k * self.clock_s
        if rest < 1e-9 * self.clock_s:
            rest = 0.0
        node, rho, inflow = self._node
        if node > k:
            node, rho, inflow = 0, tr.initial(self.field), 0.0
        while node < k:
            rho, q = tr.step_density(rho, self.clock_s, self._mean_gust(node * self.clock_s, self.clock_s))
            node, inflow = node + 1, inflow + q
        self._node = (node, rho, inflow)
        if rest > 0.0:
            rho, q = tr.step_density(rho, rest, self._mean_gust(k * self.clock_s, rest))
            inflow += q
        return rho, inflow

    def _mean_gust(self, t0: float, dt: float) -> np.ndarray | None:
        if self.gust_m_per_s <= 0:
            return None
        return (self.gust_displacement_m(t0 + dt) - self.gust_displacement_m(t0)) / dt

    def at(self, t_s: float) -> FogField:
        """The field at time ``t_s`` (s) after the initial one."""
        t = self._check_t(t_s)
        if self._transport is None:
            return _transport(self.field, self.displacement_m(t), self.diffusion_m2_per_s * t, self.boundary)
        rho, _ = self._state(t)
        return replace(self.field, density=np.maximum(rho, 0.0).astype(np.float32))

    def mass_m3(self, t_s: float) -> float:
        """Total fog at ``t_s``: the sum of the relative density times the cell volume (m^3 of
        density-1 fog; the conservative path's float64 state)."""
        t = self._check_t(t_s)
        if self._transport is None:
            return self.at(t).density_integral_m3
        return self._transport.mass(self._state(t)[0])

    def inflow_m3(self, t_s: float) -> float:
        """Net fog that came in through the open box faces from 0 to ``t_s`` (m^3 of density-1
        fog; conservative path only)."""
        t = self._check_t(t_s)
        if self._transport is None:
            raise FogsimInputError("inflow_m3: only the conservative scheme keeps a mass budget")
        return self._state(t)[1]

    def frames(self, times_s: Iterable[float]) -> Iterator[FogField]:
        """The field at each of the frame times (s)."""
        for t in times_s:
            yield self.at(t)

    def __call__(self, t_s: float) -> FogField:
        return self.at(t_s)


__all__ = ["FieldSequence", "FogField", "FogTransport", "StaggeredWind", "advect", "divergence_free_wind",
           "face_winds", "fbm_banks", "ground_fog", "stokes_number", "stokes_settling_velocity_m_per_s",
           "valley_fog", "valley_terrain", "visibility_gradient", "worley_patches"]
