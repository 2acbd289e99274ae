r"""The splat model: 3-D Gaussians with opacity and spherical-harmonic colour (3DGS conventions).

A splat :math:`i` is a Gaussian :math:`G_i(\mathbf{x}) = \exp(-\tfrac12 (\mathbf{x}-\mu_i)^T
\Sigma_i^{-1} (\mathbf{x}-\mu_i))` with :math:`\Sigma_i = R_i S_i S_i^T R_i^T` (rotation from a
unit quaternion :math:`(w, x, y, z)`, :math:`S_i = \mathrm{diag}(s_i)` in metres), an opacity
:math:`o_i \in [0, 1]` and a view-dependent colour from real spherical harmonics of degree
:math:`\le 3` (Kerbl et al. 2023, ``computeColorFromSH`` of the INRIA rasteriser):

.. math:: c(\mathbf{d}) = \max(0,\; 0.5 + \sum_{l,m} Y_{lm}(\mathbf{d})\, k_{lm}),
   \qquad Y_{00} = C_0 = 0.28209479177387814,

with :math:`\mathbf{d}` the unit direction from the camera centre to the splat and the signs and
constants of the INRIA code (:data:`SH_C1`, :data:`SH_C2`, :data:`SH_C3`).

References
----------
.. [1] B. Kerbl, G. Kopanas, T. Leimkuehler, G. Drettakis, "3D Gaussian Splatting for Real-Time
       Radiance Field Rendering", ACM TOG 42(4), 2023 (and its reference code, forward.cu).
.. [2] P.-P. Sloan, "Stupid Spherical Harmonics (SH) Tricks", GDC 2008 (the real SH basis).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from fogsim.errors import FogsimInputError

#: :math:`Y_{00}`, degree 0 of the real SH basis.
SH_C0 = 0.28209479177387814
#: Degree 1 constant.
SH_C1 = 0.4886025119029199
#: Degree 2 constants (order of the INRIA code).
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
         0.5462742152960396)
#: Degree 3 constants (order of the INRIA code).
SH_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
         -0.4570457994644658, 1.445305721320277, -0.5900435899266435)

#: Number of SH coefficients per channel of degrees 0..3.
SH_COEFFS = {0: 1, 1: 4, 2: 9, 3: 16}
COLOR_SPACES = ("linear", "srgb")

__all__ = ["COLOR_SPACES", "SH_C0", "SH_C1", "SH_C2", "SH_C3", "Splats", "eval_sh", "quaternion_to_matrix",
           "rgb_to_sh_dc", "sh_degree", "sh_rotation"]


def sh_degree(n_coeffs: int) -> int:
    """SH degree of ``n_coeffs`` coefficients per channel (1, 4, 9 or 16)."""
    for d, k in SH_COEFFS.items():
        if k == n_coeffs:
            return d
    raise FogsimInputError(f"sh: {n_coeffs} coefficients per channel; expected 1, 4, 9 or 16 "
                           "(SH degree 0..3)")


def rgb_to_sh_dc(rgb: ArrayLike) -> np.ndarray:
    r"""The degree-0 coefficient that gives colour ``rgb``: :math:`k_{00} = (c - 0.5)/C_0`."""
    return (np.asarray(rgb, dtype=np.float64) - 0.5) / SH_C0


def eval_sh(sh: ArrayLike, directions: ArrayLike) -> np.ndarray:
    r"""Colour of splats seen along unit ``directions`` (camera to splat), 3DGS's SH evaluation.

    Parameters
    ----------
    sh : array_like, (N, K, 3)
        Coefficients, K = 1, 4, 9 or 16 (degree 0..3), coefficient-major per channel.
    directions : array_like, (N, 3)
        Unit directions from the camera centre to each splat (world frame).

    Returns
    -------
    numpy.ndarray
        (N, 3) float32 colour :math:`\max(0, 0.5 + \sum Y_{lm} k_{lm})`.

    Examples
    --------
    >>> import numpy as np
    >>> sh = rgb_to_sh_dc([[0.2, 0.4, 0.9]])[:, None, :]
    >>> eval_sh(sh, [[1.0, 0.0, 0.0]]).astype(float).round(6).tolist()
    [[0.2, 0.4, 0.9]]
    """
    k = np.asarray(sh, dtype=np.float32)
    d = np.asarray(directions, dtype=np.float32)
    deg = sh_degree(k.shape[1])
    res = SH_C0 * k[:, 0]
    if deg > 0:
        x, y, z = d[:, 0:1], d[:, 1:2], d[:, 2:3]
        res = res - SH_C1 * y * k[:, 1] + SH_C1 * z * k[:, 2] - SH_C1 * x * k[:, 3]
        if deg > 1:
            xx, yy, zz = x * x, y * y, z * z
            xy, yz, xz = x * y, y * z, x * z
            res = (res + SH_C2[0] * xy * k[:, 4] + SH_C2[1] * yz * k[:, 5]
                   + SH_C2[2] * (2.0 * zz - xx - yy) * k[:, 6] + SH_C2[3] * xz * k[:, 7]
                   + SH_C2[4] * (xx - yy) * k[:, 8])
            if deg > 2:
                res = (res + SH_C3[0] * y * (3.0 * xx - yy) * k[:, 9]
                       + SH_C3[1] * xy * z * k[:, 10]
                       + SH_C3[2] * y * (4.0 * zz - xx - yy) * k[:, 11]
                       + SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * k[:, 12]
                       + SH_C3[4] * x * (4.0 * zz - xx - yy) * k[:, 13]
                       + SH_C3[5] * z * (xx - yy) * k[:, 14]
                       + SH_C3[6] * x * (xx - 3.0 * yy) * k[:, 15])
    return np.maximum(res + 0.5, 0.0).astype(np.float32)


def _sh_basis(directions: np.ndarray, k: int) -> np.ndarray:
    """(N, k) the real SH basis of :func:`eval_sh` (its signs and constants) at unit
    ``directions`` (N, 3), float64: ``eval_sh(sh, d) = max(0, 0.5 + basis @ sh)``."""
    d = np.asarray(directions, dtype=np.float64)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    xx, yy, zz = x * x, y * y, z * z
    cols = [np.full_like(x, SH_C0), -SH_C1 * y, SH_C1 * z, -SH_C1 * x,
            SH_C2[0] * x * y, SH_C2[1] * y * z, SH_C2[2] * (2.0 * zz - xx - yy), SH_C2[3] * x * z,
            SH_C2[4] * (xx - yy),
            SH_C3[0] * y * (3.0 * xx - yy), SH_C3[1] * x * y * z, SH_C3[2] * y * (4.0 * zz - xx - yy),
            SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy), SH_C3[4] * x * (4.0 * zz - xx - yy),
            SH_C3[5] * z * (xx - yy), SH_C3[6] * x * (xx - 3.0 * yy)]
    return np.stack(cols[:k], axis=1)


def sh_rotation(rotation: ArrayLike, k: int) -> np.ndarray:
    r"""(k, k) matrix :math:`D` that rotates SH coefficients (``k`` = 1, 4, 9 or 16 per channel)
    with the scene: coefficients ``D @ sh[i]`` seen along :math:`R\mathbf{d}` give the colour
    ``sh[i]`` gave along :math:`\mathbf{d}`. Block-diagonal, one block per degree (each degree's
    functions map onto themselves under a rotation), fitted exactly on 64 fixed directions.

    Examples
    --------
    >>> import numpy as np
    >>> r = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    >>> (sh_rotation(r, 4)[1:, 1:].round(12) + 0.0).tolist()  # degree 1: (-y, z, -x), a vector
    [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]
    """
    r = np.asarray(rotation, dtype=np.float64)
    sh_degree(k)
    d = np.random.default_rng(0).normal(size=(64, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    b_new = _sh_basis(d @ r.T, k)   # the basis at the rotated directions R d
    b_old = _sh_basis(d, k)
    out = np.zeros((k, k))
    lo = 0
    for deg in range(sh_degree(k) + 1):
        hi = (deg + 1) ** 2
        # b_new[:, lo:hi] @ D = b_old[:, lo:hi]: the new coefficients D @ c give at R d what c gave at d
        out[lo:hi, lo:hi] = np.linalg.lstsq(b_new[:, lo:hi], b_old[:, lo:hi], rcond=None)[0]
        lo = hi
    return out


def quaternion_to_matrix(q: ArrayLike) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) ``(w, x, y, z)`` (3DGS order)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quaternion(m: ArrayLike) -> np.ndarray:
    """Unit quaternions (N, 4) ``(w, x, y, z)`` of proper rotation matrices (N, 3, 3)
    (Shepperd's method, the numerically stable branch per matrix)."""
    m = np.asarray(m, dtype=np.float64)
    n = m.shape[0]
    q = np.empty((n, 4))
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    for c in range(4):
        s = k == c
        if not s.any():
            continue
        a = m[s]
        if c == 0:
            t = np.sqrt(1.0 + tr[s]) * 2
            q[s] = np.stack([0.25 * t, (a[:, 2, 1] - a[:, 1, 2]) / t, (a[:, 0, 2] - a[:, 2, 0]) / t,
                             (a[:, 1, 0] - a[:, 0, 1]) / t], axis=1)
        elif c == 1:
            t = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / t, 0.25 * t, (a[:, 0, 1] + a[:, 1, 0]) / t,
                             (a[:, 0, 2] + a[:, 2, 0]) / t], axis=1)
        elif c == 2:
            t = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / t, (a[:, 0, 1] + a[:, 1, 0]) / t, 0.25 * t,
                             (a[:, 1, 2] + a[:, 2, 1]) / t], axis=1)
        else:
            t = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2
            q[s] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / t, (a[:, 0, 2] + a[:, 2, 0]) / t,
                             (a[:, 1, 2] + a[:, 2, 1]) / t, 0.25 * t], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q


def _own(value: ArrayLike, dtype, name: str) -> np.ndarray:
    """``value`` as a new C-contiguous array of ``dtype``: always a copy (one: a conversion
    copies already), never a view of the caller's array."""
    try:
        return np.array(value, dtype=dtype, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise FogsimInputError(f"{name}: expected an array of numbers "
                               f"({' '.join(str(exc).split())})") from None


@dataclass(frozen=True)
class Splats:
    """A set of N 3-D Gaussian splats (world frame, metres; fogsim's x forward, y left, z up for
    the procedural scenes, any right-handed frame for a ``.ply``).

    Parameters
    ----------
    positions_m : (N, 3) float
        Centres :math:`\\mu_i`.
    scales : (N, 3) float
        Standard deviations along the splat's own axes, metres (> 0; the ``.ply`` stores logs).
    rotations : (N, 4) float
        Quaternions ``(w, x, y, z)``; normalised here (a zero quaternion is an error).
    opacity : (N,) float
        In [0, 1] (the ``.ply`` stores logits).
    sh : (N, K, 3) float
        SH coefficients, K = 1, 4, 9 or 16 (:func:`eval_sh`).
    labels : (N,) uint8 or None
        Cityscapes label ids 0..255 (optional; integer values: 1.7 or NaN is refused).
    color_space : {"srgb", "linear"}
        What the SH colours mean: ``"srgb"`` display-encoded values in [0, 1] (what 3DGS learns
        from photographs; decoded to linear light per splat before compositing), ``"linear"``
        linear radiance (the procedural builds: exposed radiance, may exceed 1).

    The arrays are copied on construction (once, converted to their dtype on the way), so the
    set does not change when the caller's arrays do.
    """

    positions_m: np.ndarray
    scales: np.ndarray
    rotations: np.ndarray
    opacity: np.ndarray
    sh: np.ndarray
    labels: np.ndarray | None = None
    color_space: str = "srgb"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        p = _own(self.positions_m, np.float64, "positions_m")
        if p.ndim != 2 or p.shape[1] != 3:
            raise FogsimInputError(f"positions_m: expected an (N, 3) array, got shape {p.shape}")
        n = p.shape[0]

        def arr(name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
            a = _own(getattr(self, name), dtype, name)
            if a.shape != shape:
                raise FogsimInputError(f"{name}: expected shape {shape}, got {a.shape}")
            if dtype != np.uint8 and not np.isfinite(a).all():
                raise FogsimInputError(f"{name}: contains NaN or infinite values")
            return a

        if not np.isfinite(p).all():
            raise FogsimInputError("positions_m: contains NaN or infinite values")
        s = arr("scales", (n, 3))
        if (s <= 0).any():
            raise FogsimInputError("scales: expected standard deviations > 0 m")
        q = arr("rotations", (n, 4))
        qn = np.linalg.norm(q, axis=1)
        if (qn < 1e-12).any():
            raise FogsimInputError(f"rotations: {int((qn < 1e-12).sum())} zero quaternions; "
                                   "expected (w, x, y, z) rotations")
        o = arr("opacity", (n,))
        if (o < 0).any() or (o > 1).any():
            raise FogsimInputError("opacity: expected values in [0, 1]")
        sh = _own(self.sh, np.float32, "sh")
        if sh.ndim != 3 or sh.shape[0] != n or sh.shape[2] != 3:
            raise FogsimInputError(f"sh: expected an (N, K, 3) array with N={n}, got {sh.shape}")
        sh_degree(sh.shape[1])
        if not np.isfinite(sh).all():
            raise FogsimInputError("sh: contains NaN or infinite values")
        lab = None
        if self.labels is not None:
            lab = np.asarray(self.labels)
            if lab.shape != (n,):
                raise FogsimInputError(f"labels: expected shape ({n},), got {lab.shape}")
            if lab.dtype.kind not in "uif" or lab.dtype == np.bool_:
                raise FogsimInputError(f"labels: expected integer label ids 0..255, got dtype {lab.dtype}")
            if lab.size:
                lo, hi = lab.min(), lab.max()
                if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or hi > 255:  # NaN fails too
                    raise FogsimInputError("labels: expected label ids in 0..255 (no NaN or inf)")
                if lab.dtype.kind == "f" and (lab != np.round(lab)).any():
                    raise FogsimInputError("labels: expected integer label ids 0..255, got "
                                           f"fractional values such as {lab[lab != np.round(lab)][0]:g}")
            lab = _own(lab, np.uint8, "labels")
        if self.color_space not in COLOR_SPACES:
            raise FogsimInputError(f"color_space={self.color_space!r}: expected one of {COLOR_SPACES}")
        object.__setattr__(self, "positions_m", p)
        object.__setattr__(self, "scales", s)
        q /= qn[:, None]  # in place: q is this set's own copy
        object.__setattr__(self, "rotations", q)
        object.__setattr__(self, "opacity", o)
        object.__setattr__(self, "sh", sh)
        object.__setattr__(self, "labels", lab)

    def __len__(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def sh_degree(self) -> int:
        """SH degree (0..3)."""
        return sh_degree(self.sh.shape[1])

    def colors(self, camera_center_m: ArrayLike, index: ArrayLike | None = None) -> np.ndarray:
        """(N, 3) float32 colours seen from ``camera_center_m`` (:func:`eval_sh`); with ``index``
        (indices or a boolean mask), of those splats only."""
        p, sh = (self.positions_m, self.sh) if index is None else (self.positions_m[index], self.sh[index])
        d = p - np.asarray(camera_center_m, dtype=np.float64)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        return eval_sh(sh, d)

    def covariances(self) -> np.ndarray:
        r"""(N, 3, 3) world covariances :math:`\Sigma = R S S^T R^T`."""
        r = quaternion_to_matrix(self.rotations)
        rs = r * self.scales[:, None, :]
        return rs @ np.transpose(rs, (0, 2, 1))

    def transformed(self, rotation: ArrayLike | None = None, scale: float = 1.0) -> Splats:
        r"""The splats in another frame: :math:`\mu' = s R \mu`, standard deviations times
        ``s``, orientations :math:`R R_i`, SH colours rotated with the scene
        (:func:`sh_rotation`), so that a camera moved the same way sees the same image.

        Parameters
        ----------
        rotation : (3, 3) array_like or None
            A proper rotation (orthonormal, determinant +1); ``None``: the identity.
        scale : float
            Metres per unit of the splats' frame (> 0), e.g. a COLMAP scene's scale.

        Returns
        -------
        Splats

        Examples
        --------
        >>> s = Splats([[1.0, 2.0, 3.0]], [[0.1, 0.2, 0.3]], [[1.0, 0, 0, 0]], [0.5], np.zeros((1, 1, 3)))
        >>> up_y = [[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]  # scene y (up) -> z
        >>> t = s.transformed(up_y, 2.0); t.positions_m.tolist(), t.scales.tolist()
        ([[2.0, -6.0, 4.0]], [[0.2, 0.4, 0.6]])
        """
        r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.isfinite(r).all() or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) \
                or not np.linalg.det(r) > 0:
            raise FogsimInputError("rotation: expected a proper 3 x 3 rotation matrix (orthonormal, "
                                   "determinant +1)")
        if isinstance(scale, bool) or not isinstance(scale, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(scale) and scale > 0):
            raise FogsimInputError(f"scale={scale!r}: expected metres per unit > 0 (finite)")
        k = self.sh.shape[1]
        sh = self.sh.astype(np.float64)
        if k > 1:
            sh = np.einsum("jk,nkc->njc", sh_rotation(r, k), sh)
        q = matrix_to_quaternion(r @ quaternion_to_matrix(self.rotations)) if len(self) else self.rotations
        return Splats(self.positions_m @ r.T * float(scale), self.scales * float(scale), q,
                      self.opacity, sh, self.labels, self.color_space, dict(self.meta))

    def subset(self, index: ArrayLike) -> Splats:
        """The splats selected by ``index`` (a boolean mask or indices)."""
        i = np.asarray(index)
        if i.size == 0 and i.dtype != np.bool_:
            i = i.astype(np.intp)  # [] selects nothing
        if i.dtype == np.bool_ and i.shape != (len(self),):
            raise FogsimInputError(f"index: a boolean mask of shape {i.shape} for {len(self)} splats")
        if not (i.dtype == np.bool_ or i.dtype.kind in "iu") or i.ndim != 1:
            raise FogsimInputError(f"index: expected a boolean mask or a 1-D array of indices, got "
                                   f"{i.dtype} of shape {i.shape}")
        if i.dtype != np.bool_ and i.size and not -len(self) <= int(i.min()) <= int(i.max()) < len(self):
            raise FogsimInputError(f"index: indices from {int(i.min())} to {int(i.max())} for "
                                   f"{len(self)} splats")
        # fancy indexing copies: the validated values, owned by the new set alone
        return Splats._from_valid(positions_m=self.positions_m[i], scales=self.scales[i],
                                  rotations=self.rotations[i], opacity=self.opacity[i], sh=self.sh[i],
                                  labels=None if self.labels is None else self.labels[i],
                                  color_space=self.color_space, meta=self.meta)

    @classmethod
    def _from_valid(cls, **fields) -> Splats:
        """A set from arrays of validated sets, freshly made (indexed or concatenated) and owned
        by no caller: neither checked nor copied again (large scenes: one copy, not two)."""
        s = object.__new__(cls)
        for name, value in fields.items():
            object.__setattr__(s, name, value)
        return s

    @staticmethod
    def concatenate(parts: list[Splats]) -> Splats:
        """One set of splats from several (same colour space and SH degree)."""
        if isinstance(parts, (Splats, str, bytes, dict)) or not hasattr(parts, "__iter__"):
            raise FogsimInputError(f"concatenate: parts: expected a list of fogsim.splat.Splats, got "
                                   f"{type(parts).__name__}")
        parts = list(parts)
        if not parts:
            raise FogsimInputError("concatenate: expected at least one set of splats")
        bad = [i for i, p in enumerate(parts) if not isinstance(p, Splats)]
        if bad:
            raise FogsimInputError(f"concatenate: parts[{bad[0]}]: expected fogsim.splat.Splats, got "
                                   f"{type(parts[bad[0]]).__name__}")
        cs = {p.color_space for p in parts}
        if len(cs) != 1:
            raise FogsimInputError(f"concatenate: mixed colour spaces {sorted(cs)}")
        k = max(p.sh.shape[1] for p in parts)
        sh = [np.pad(p.sh, ((0, 0), (0, k - p.sh.shape[1]), (0, 0))) for p in parts]
        labels = None
        if all(p.labels is not None for p in parts):
            labels = np.concatenate([p.labels for p in parts])
        # np.concatenate makes new arrays of valid values: no second copy
        return Splats._from_valid(positions_m=np.concatenate([p.positions_m for p in parts]),
                                  scales=np.concatenate([p.scales for p in parts]),
                                  rotations=np.concatenate([p.rotations for p in parts]),
                                  opacity=np.concatenate([p.opacity for p in parts]),
                                  sh=np.concatenate(sh), labels=labels,
                                  color_space=parts[0].color_space, meta=dict(parts[0].meta))
