r"""Fused fast path of homogeneous image fog: from z-depth to the foggy 8-bit image in one pass.

For a uint8 RGB image and a float z-depth (or ray distance) map, row by row: the ray distance
:math:`D = z\,f(x, y)` with the distance factor computed on the fly from per-column and per-row
terms (the floating-point operations of :func:`fogsim.camera.geometry.distance_factor`, so that D
is bit-identical to :func:`~fogsim.camera.geometry.z_depth_to_distance`), the transmittance
:math:`t = \exp(-\beta D)` (one exp per pixel for grey fog, three otherwise), the composition
:math:`I = tR + (1 - t)L` and the 8-bit encoding (the operations of
:func:`fogsim.image.compose.compose_fog`), plus the NaN count, minimum and largest finite value of
the input depth for validation. No (H, W) map is made; the image, the depth and the output are
each touched once.

The exponential is ``np.exp`` itself, so that t is bit-identical to what
:func:`fogsim.physics.transmittance.transmittance` gives on every platform (on x86-64 Linux with
AVX-512, numpy's float64 exp is its bundled SVML routine, and numba's ``exp``, libm's, differs
from it in the last bit for about 5 % of the values): rows are processed in blocks of about
1 MiB of exp arguments; one kernel writes a block's exp arguments (and the depth statistics),
``np.exp`` runs in place on that cache-resident block, and a second kernel composes the block's
rows. The kernels and np.exp release the GIL.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from fogsim.camera.geometry import reference_principal_point
from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.image.compose import _BOUNDS, _LUT, _UNIT
from fogsim.physics.color import srgb_to_linear

__all__ = ["fog_u8_fused"]

# 8-bit sRGB encoder of linear values: the cell of v is its float bits >> 45 (exponent and the top
# 7 mantissa bits); each cell holds at most one code boundary (tests check it). _CELL_START[i] is
# the code at the left edge of cell i (128 KiB, of which the cells of the usual values, 2^-9 .. 1,
# take 1 KiB); _BOUNDS256[k] is where code k becomes k + 1, with a sentinel above 1 for k = 255.
_CELL_SHIFT = np.uint64(45)
_LAST_CELL = np.uint64(np.float64(1.0).view(np.uint64) >> _CELL_SHIFT)
_CELL_START = np.searchsorted(
    _BOUNDS, (np.arange(int(_LAST_CELL) + 1, dtype=np.uint64) << _CELL_SHIFT).view(np.float64),
    side="right").astype(np.uint8)
_BOUNDS256 = np.append(_BOUNDS, 2.0)
_BLOCK_VALUES = 1 << 17  # exp arguments per block (1 MiB of float64: stays in L2)


# ---- row kernels ------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True, inline="always")
def _stat_step(b, absm, expm, sh, kinf, kninf, nan, lo, hi):  # pragma: no cover - numba
    """One depth value as the integer b of its float bits: key = b ^ ((b >> sign) & abs) orders
    all non-NaN floats as the floats do; NaN is |b| > exp_mask, finite |b| < exp_mask. (Integer
    min/max vectorise; float min/max that skip NaN do not.)"""
    a = b & absm
    key = b ^ ((b >> sh) & absm)
    return (nan + (a > expm), min(lo, key if a <= expm else kinf),
            max(hi, key if a < expm else kninf))


@numba.njit(cache=True, nogil=True, inline="always")
def _distance_row(zr, br, W, conv, colv, rv, fx2, s, dst, m, acc):  # pragma: no cover - numba
    """dst[x] = s * D(x) (s = 1: D itself; s = -beta: the argument of exp), and the depth stats of
    the row (br: its float bits) into acc = (NaN count, min key, largest finite key); m = the key
    masks. D: the operations of distance_factor, times z as z_depth_to_distance does:
    conv 0 (physical): sqrt((1 + ((x - cx)/fx)^2) + ((y - cy)/fy)^2), colv = 1 + ((x - cx)/fx)^2;
    conv 1 (reference): sqrt((fx^2 + ((x - cx)^2 + (y - cy)^2)) / fx^2), colv = (x - cx)^2;
    conv 2: the depth is the ray distance. (The stats ride along the sqrt-bound loop.)"""
    absm = m[0]
    expm = m[1]
    sh = m[2]
    kinf = m[3]
    kninf = m[4]
    nan = 0
    lo = kinf
    hi = kninf
    if conv == 0:
        for x in range(W):
            nan, lo, hi = _stat_step(br[x], absm, expm, sh, kinf, kninf, nan, lo, hi)
            dst[x] = s * (np.float64(zr[x]) * np.sqrt(colv[x] + rv))
    elif conv == 1:
        for x in range(W):
            nan, lo, hi = _stat_step(br[x], absm, expm, sh, kinf, kninf, nan, lo, hi)
            dst[x] = s * (np.float64(zr[x]) * np.sqrt((fx2 + (colv[x] + rv)) / fx2))
    else:
        for x in range(W):
            nan, lo, hi = _stat_step(br[x], absm, expm, sh, kinf, kninf, nan, lo, hi)
            dst[x] = s * np.float64(zr[x])
    acc[0] += nan
    acc[1] = min(acc[1], np.int64(lo))
    acc[2] = max(acc[2], np.int64(hi))


@numba.njit(cache=True, nogil=True)
def _block_args(depth, bits, m, acc, y0, y1, conv, colv, rowv, fx2, nb3, nt, targ, want_d,
                d_out):  # pragma: no cover - numba
    """Rows y0 .. y1 - 1: depth stats, and the exp arguments -beta_c * D of row y, channel c in
    targ[(y - y0) * nt + c] (0 where beta_c == 0: t = 1 exactly, also at infinite distance, as
    transmittance() gives); D into d_out when wanted."""
    W = depth.shape[1]
    drow = np.empty(W)
    for y in range(y0, y1):
        r0 = (y - y0) * nt
        if nt == 1 and not want_d:  # grey: the argument straight away
            tr = targ[r0]
            _distance_row(depth[y], bits[y], W, conv, colv, rowv[y], fx2, nb3[0], tr, m, acc)
            if nb3[0] == 0.0:
                tr[:] = 0.0
            continue
        _distance_row(depth[y], bits[y], W, conv, colv, rowv[y], fx2, 1.0, drow, m, acc)
        if want_d:
            for x in range(W):
                d_out[y, x] = drow[x]
        for c in range(nt):
            nb = nb3[c]
            tr = targ[r0 + c]
            if nb == 0.0:
                tr[:] = 0.0
            else:
                for x in range(W):
                    tr[x] = nb * drow[x]


@intrinsic
def _f64_bits(typingctx, x):  # pragma: no cover - numba
    """The IEEE bits of a float64, as uint64."""
    sig = types.uint64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _encode_linear(v, bounds, start):  # pragma: no cover - numba
    """8-bit sRGB code of linear v in [0, 1 + 2 ulp]: the code at the left edge of v's cell, plus
    one past the cell's code boundary. The codes of the former compose._compose_linear_u8 (which clamped v to
    [0, 1] first: the same code) with fewer floating-point operations (no scaling, no float ->
    int conversion); the cell index is clamped, so any v reads inside the table."""
    k = start[min(_f64_bits(v) >> _CELL_SHIFT, _LAST_CELL)]
    return np.uint8(k + np.uint8(v >= bounds[k]))


@numba.njit(cache=True, nogil=True)
def _block_compose(img, out, y0, y1, targ, nt, L, mode, lut, bounds, start, t3, L3, want_t,
                   t_out):  # pragma: no cover - numba
    """Rows y0 .. y1 - 1 of the foggy image from t = exp(arguments) in targ (see _block_args).
    Reference mode: t3 (3W,) is a row buffer, L3 (3W,) the airlight repeated along a row."""
    H, W = out.shape[0], out.shape[1]
    fi = img.reshape(H, 3 * W)
    fo = out.reshape(H, 3 * W)
    L0 = L[0]
    L1 = L[1]
    L2 = L[2]
    for y in range(y0, y1):
        r0 = (y - y0) * nt
        ta = targ[r0]
        tb = targ[r0 + 1] if nt == 3 else ta
        tc = targ[r0 + 2] if nt == 3 else ta
        fir = fi[y]
        for_ = fo[y]
        if mode == 0:
            # linear light (the one compose kernel; the table lookups keep
            # the loop scalar). t is clamped to [0, 1] (a no-op for valid depth; NaN gives 0), so
            # that v stays in [0, 1 + 2 ulp] whatever the input.
            if nt == 1:
                for x in range(W):
                    j = 3 * x
                    tv = min(1.0, max(0.0, ta[x]))
                    om = 1.0 - tv
                    for_[j] = _encode_linear(tv * lut[fir[j]] + om * L0, bounds, start)
                    for_[j + 1] = _encode_linear(tv * lut[fir[j + 1]] + om * L1, bounds, start)
                    for_[j + 2] = _encode_linear(tv * lut[fir[j + 2]] + om * L2, bounds, start)
            else:
                for x in range(W):
                    j = 3 * x
                    t0 = min(1.0, max(0.0, ta[x]))
                    t1 = min(1.0, max(0.0, tb[x]))
                    t2 = min(1.0, max(0.0, tc[x]))
                    for_[j] = _encode_linear(t0 * lut[fir[j]] + (1.0 - t0) * L0, bounds, start)
                    for_[j + 1] = _encode_linear(t1 * lut[fir[j + 1]] + (1.0 - t1) * L1, bounds,
                                                 start)
                    for_[j + 2] = _encode_linear(t2 * lut[fir[j + 2]] + (1.0 - t2) * L2, bounds,
                                                 start)
        else:
            # sRGB code values (the reference's float64 operations), over the
            # interleaved row with t spread to the channels, so that the loop vectorises
            for x in range(W):
                t3[3 * x] = ta[x]
                t3[3 * x + 1] = tb[x]
                t3[3 * x + 2] = tc[x]
            for j in range(3 * W):
                tv = t3[j]
                v = tv * (np.float64(fir[j]) / 255.0) + (1.0 - tv) * L3[j]
                xx = min(max(v * 255.0, 0.0), 255.0)  # NaN: int32() gives some code, no lookup
                f = np.int32(xx)
                for_[j] = np.uint8(f + np.int32(xx - f >= 0.5))
        if want_t:
            for c in range(t_out.shape[2]):
                tr = targ[r0 + (c if nt == 3 else 0)]
                for x in range(W):
                    t_out[y, x, c] = tr[x]


# ---- depth statistics on the float bits -------------------------------------------------------
def _key_masks(dtype) -> np.ndarray:
    """(abs mask, exponent mask, sign shift, key(+inf), key(-inf)) for the float bits of dtype."""
    it, ab, ex, sh = ((np.int64, 0x7FFFFFFFFFFFFFFF, 0x7FF0000000000000, 63)
                      if dtype == np.float64 else (np.int32, 0x7FFFFFFF, 0x7F800000, 31))
    inf = np.array([np.inf, -np.inf], dtype).view(it)
    keys = inf ^ ((inf >> sh) & it(ab))
    return np.array([ab, ex, sh, keys[0], keys[1]], it)


_MASKS = {np.dtype(np.float64): _key_masks(np.float64), np.dtype(np.float32): _key_masks(np.float32)}


def _key_to_float(key: int, dtype) -> float:
    m = _MASKS[np.dtype(dtype)]
    b = np.array([key], m.dtype)
    b ^= (b >> m[2]) & m[0]
    return float(b.view(dtype)[0])


# ---- Python wrapper ---------------------------------------------------------------------------
_NO_ROW = np.empty(0)  # placeholders for buffers not asked for
_NO_D = np.empty((0, 0))
_NO_T = np.empty((0, 0, 0))


def check_buffer(buf, shapes, name, dtypes):
    if (not isinstance(buf, np.ndarray) or buf.shape not in shapes or buf.dtype not in dtypes
            or not buf.flags.c_contiguous or not buf.flags.writeable):
        got = f"{buf.dtype} {buf.shape}" if isinstance(buf, np.ndarray) else type(buf).__name__
        raise FogsimInputError(f"{name}: expected a writeable C-contiguous "
                               f"{' or '.join(np.dtype(d).name for d in dtypes)} array of shape "
                               f"{' or '.join(str(s) for s in shapes)}, got {got}")
    return buf


def fog_u8_fused(clear, depth, beta_rgb, airlight_srgb, *, mode, intrinsics=None,
                 convention="physical", depth_is_distance=False, out=None,
                 transmittance_out=None, distance_out=None):
    """Foggy uint8 image from a clear uint8 image and z-depth (or ray distance), fused.

    Parameters
    ----------
    clear : ndarray (H, W, 3) uint8
        Clear image, sRGB-encoded (C-contiguous, else it is copied first).
    depth : ndarray (H, W) float32 or float64
        Planar z-depth in metres (``inf`` = sky), or the ray distance when ``depth_is_distance``.
        Read as it is (no float64 copy); another dtype or a non-C-contiguous array is copied.
    beta_rgb : array_like (3,) or float
        Extinction per channel in 1/m (finite, >= 0). All equal: grey fog, one exp per pixel.
    airlight_srgb : array_like (3,) or float
        Airlight in [0, 1], sRGB-encoded.
    mode : {"physical", "linear", "reference"}
        As :func:`fogsim.image.compose.compose_fog`: ``"physical"`` (``"linear"`` is the same)
        decodes sRGB, composes in linear light and encodes; ``"reference"`` composes on code
        values / 255 and rounds half away from zero.
    intrinsics : Intrinsics, optional
        Needed unless ``depth_is_distance``.
    convention : {"physical", "reference"}
        Distance-factor convention of :func:`fogsim.camera.geometry.distance_factor`.
    depth_is_distance : bool
        ``depth`` is already the camera-to-point distance.
    out : ndarray (H, W, 3) uint8, optional
        Buffer to write the foggy image into (reused between calls: no allocation).
    transmittance_out : ndarray (H, W), (H, W, 1) or (H, W, 3) float32/float64, optional
        Also fill t = exp(-beta D): (H, W, 3) per channel; (H, W) and (H, W, 1) for grey fog only.
    distance_out : ndarray (H, W) float32/float64, optional
        Also fill the ray distance D.

    Returns
    -------
    foggy : ndarray (H, W, 3) uint8
        ``out`` when given.
    stats : (int, float, float)
        NaN count, minimum and largest finite value of the input ``depth`` (``inf`` and ``-inf``
        when there is none), gathered in the same pass, for the caller to refuse NaN or negative
        depth afterwards (the output is then meaningless, but it was written safely).

    Notes
    -----
    For valid depth (no NaN, >= 0) the result is bit-identical to
    ``compose_fog(clear, transmittance(D, beta), L, mode=mode)`` with ``D =
    z_depth_to_distance(depth, intrinsics, convention)`` (or ``D = depth``), ``beta`` a scalar for
    grey fog, and transmittance_out / distance_out to ``t`` and ``D`` (cast to their dtype).
    """
    if mode in ("physical", "linear"):
        mode_i = 0
    elif mode == "reference":
        mode_i = 1
    else:
        raise FogsimInputError(f"mode={mode!r}: expected 'physical' (or 'linear') or 'reference'")
    img = clear
    if (not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3
            or img.shape[2] != 3):
        got = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        raise FogsimInputError(f"image: expected an (H, W, 3) uint8 array, got {got}")
    img = np.ascontiguousarray(img)
    H, W = img.shape[:2]
    z = depth
    if not isinstance(z, np.ndarray) or z.shape != (H, W):
        got = z.shape if isinstance(z, np.ndarray) else type(z).__name__
        raise FogsimInputError(f"depth: expected an ndarray of shape {(H, W)}, got {got}")
    if z.dtype not in (np.float32, np.float64) or not z.dtype.isnative:
        if not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
            raise FogsimInputError(f"depth: expected a real numeric array in metres, got {z.dtype}")
        z = z.astype(np.float64)
    z = np.ascontiguousarray(z)
    b = np.asarray(beta_rgb, dtype=np.float64).reshape(-1)
    if b.size == 1:
        b = np.repeat(b, 3)
    if b.shape != (3,) or not np.isfinite(b).all() or (b < 0).any():
        raise FogsimInputError(f"beta_rgb={beta_rgb!r}: expected 3 finite extinctions >= 0 (1/m)")
    L = np.asarray(airlight_srgb, dtype=np.float64).reshape(-1)
    if L.size == 1:
        L = np.repeat(L, 3)
    if L.shape != (3,) or not np.isfinite(L).all() or L.min() < 0 or L.max() > 1:
        raise FogsimInputError(f"airlight={airlight_srgb!r}: expected 3 values in [0, 1]")
    grey = bool(b[0] == b[1] == b[2])
    nt = 1 if grey else 3
    nb3 = -b  # the exp argument (-beta) * D == -(beta * D), as transmittance() computes it
    Lk, lut = (srgb_to_linear(L), _LUT) if mode_i == 0 else (L, _UNIT)

    # per-column and per-row terms of distance_factor, with its very operations
    fx2 = 1.0
    if depth_is_distance:
        conv = 2
        colv = np.zeros(W)
        rowv = np.zeros(H)
    else:
        if not isinstance(intrinsics, Intrinsics):
            raise FogsimInputError("depth: z-depth needs camera intrinsics= to become ray distance "
                                   "(or depth_is_distance=True for camera-to-point distances)")
        intrinsics.check_shape((H, W), "depth")
        k = intrinsics
        if convention == "reference":
            conv = 1
            fx2 = float(k.fx ** 2)
            u0, v0 = reference_principal_point(k)
            colv = (np.arange(1, W + 1, dtype=np.float64) - u0) ** 2
            rowv = (np.arange(1, H + 1, dtype=np.float64) - v0) ** 2
        elif convention == "physical":
            conv = 0
            x = np.arange(W, dtype=np.float64) + k.pixel_origin
            y = np.arange(H, dtype=np.float64) + k.pixel_origin
            colv = 1.0 + ((x - k.cx) / k.fx) ** 2
            rowv = ((y - k.cy) / k.fy) ** 2
        else:
            raise FogsimInputError(f"convention={convention!r}: expected 'reference' or 'physical'")

    fl = (np.float32, np.float64)
    if out is None:
        out = np.empty((H, W, 3), np.uint8)
    else:
        check_buffer(out, ((H, W, 3),), "out", (np.uint8,))
    t_arg, d_arg = _NO_T, _NO_D
    if transmittance_out is not None:
        shapes = ((H, W), (H, W, 1), (H, W, 3)) if grey else ((H, W, 3),)
        t_arg = check_buffer(transmittance_out, shapes, "transmittance_out", fl).reshape(H, W, -1)
    if distance_out is not None:
        d_arg = check_buffer(distance_out, ((H, W),), "distance_out", fl)

    m = _MASKS[z.dtype]
    bits = z.view(m.dtype)
    acc = np.array([0, m[3], m[4]], np.int64)
    rows = max(1, min(H, _BLOCK_VALUES // (W * nt)))
    targ = np.empty((rows * nt, W))
    t3, L3 = (np.empty(3 * W), np.tile(Lk, W)) if mode_i == 1 else (_NO_ROW, _NO_ROW)
    want_t = transmittance_out is not None
    want_d = distance_out is not None
    for y0 in range(0, H, rows):
        y1 = min(H, y0 + rows)
        _block_args(z, bits, m, acc, y0, y1, conv, colv, rowv, fx2, nb3, nt, targ, want_d, d_arg)
        blk = targ[: (y1 - y0) * nt]
        np.exp(blk, out=blk)
        _block_compose(img, out, y0, y1, targ, nt, Lk, mode_i, lut, _BOUNDS256, _CELL_START, t3,
                       L3, want_t, t_arg)
    return out, (int(acc[0]), _key_to_float(acc[1], z.dtype), _key_to_float(acc[2], z.dtype))


def compose_u8(clear: np.ndarray, t: np.ndarray, airlight_srgb: np.ndarray, mode: str) -> np.ndarray:
    """Foggy uint8 image from a given transmittance map with the same compose kernel as the
    fused path (:func:`fogsim.image.compose.compose_fog` runs this for uint8 in and out).

    ``clear`` (H, W, 3) uint8 C-contiguous; ``t`` (H, W, 1) or (H, W, 3) float64 in [0, 1];
    ``airlight_srgb`` (3,) in [0, 1]; ``mode`` "physical" or "reference"."""
    H, W = clear.shape[:2]
    nt = t.shape[2]
    mode_i = 0 if mode == "physical" else 1
    L = np.asarray(airlight_srgb, dtype=np.float64).reshape(3)
    Lk, lut = (srgb_to_linear(L), _LUT) if mode_i == 0 else (L, _UNIT)
    # the kernel reads t row by row and channel by channel: (H * nt, W)
    targ = np.ascontiguousarray(t.transpose(0, 2, 1)).reshape(H * nt, W)
    t3, L3 = (np.empty(3 * W), np.tile(Lk, W)) if mode_i == 1 else (_NO_ROW, _NO_ROW)
    out = np.empty((H, W, 3), np.uint8)
    _block_compose(np.ascontiguousarray(clear), out, 0, H, targ, nt, Lk, mode_i, lut, _BOUNDS256,
                   _CELL_START, t3, L3, False, _NO_T)
    return out

