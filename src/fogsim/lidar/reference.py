r"""Reference mode: a vectorised, clean-room re-implementation of LiDAR_fog_sim's ``simulate_fog``.

Behaviour follows the reference's per-point algorithm exactly, bugs included
(docs/reference_algorithms.md#simulate_fog-per-point-algorithm), so that published numbers can be
reproduced (Hahner et al., ICCV 2021). The RNG is an explicit ``numpy.random.Generator``; pass
``numpy.random.default_rng(42)`` fresh per call to reproduce the reference's module-level stream
(one wasted integer draw, then one draw per fog point in order).

Numerics (as the reference computes them under NumPy >= 2): the range r0 and the hard intensity
round(exp(-2 alpha r0) I0) are float32 when the input is float32; the fog response
i I0 r0^2 beta / beta0, its clip at 255 and the scale factor R_tmp / r0 are float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.physics.checks import real_scalar
from fogsim.physics.fog import BACKSCATTER_K_ADVECTION, lidar_backscatter_per_m_sr
from fogsim.lidar.pulse import hahner_lookup_table

#: The lookup tables LiDAR_fog_sim ships (alpha in 1/m); the nearest one is used.
HAHNER_TABLE_ALPHAS = (0.005, 0.01, 0.02, 0.03, 0.06, 0.1, 0.12, 0.15, 0.2)
#: ``ParameterSet`` defaults.
HAHNER_GAMMA = 1e-6
HAHNER_TAU_H_S = 2e-8
HAHNER_R1_M = 0.9
HAHNER_R2_M = 1.0
#: beta of the default alpha = 0.06 that ``ParameterSet(alpha=a)`` keeps (stale-beta bug 6-1).
HAHNER_STALE_BETA = lidar_backscatter_per_m_sr(0.06, BACKSCATTER_K_ADVECTION)


@dataclass(frozen=True)
class ReferenceInfo:
    """The reference's ``info`` dict: pre-gain fog responses and the fog count."""

    min_fog_response: float
    max_fog_response: float
    num_fog_responses: int
    gain_factor: float


def hahner_beta(alpha_per_m: float, *, stale: bool = False) -> float:
    """Backscatter beta used by the reference: 0.046/MOR(alpha), or the stale 0.046/MOR(0.06).

    ``alpha_per_m`` must be a finite extinction >= 0 (1/m), also with ``stale``.
    """
    alpha = real_scalar(alpha_per_m, "alpha_per_m", lo=0.0, expected="a finite extinction >= 0 in 1/m")
    if stale:
        return HAHNER_STALE_BETA
    return lidar_backscatter_per_m_sr(alpha, BACKSCATTER_K_ADVECTION)


def nearest_table_alpha(alpha_per_m: float) -> float:
    """Alpha of the shipped table nearest to ``alpha_per_m`` (first on ties, like ``min``)."""
    return min(HAHNER_TABLE_ALPHAS, key=lambda a: abs(a - alpha_per_m))


def _table_keys(r0: np.ndarray) -> np.ndarray:
    """Key index k (R0 = k/10) = Python ``round(r0, 1)`` on the float32/float64 value, capped."""
    rounded = np.round(r0, 1)  # same dtype as r0, like np.floating.__round__
    k = np.rint(rounded.astype(np.float64) * 10.0).astype(np.int64)
    return np.clip(k, 0, 2000)


def _scalar_square(r0: np.ndarray) -> np.ndarray:
    """``r0 ** 2`` as the reference's per-point NumPy *scalar* power computes it.

    For float32 the scalar path calls libm ``powf``, which on exact ties (the float64 square lies
    half-way between two float32 values) does not always round to even as the array loop does.
    Near-ties are found vectorised and recomputed through the scalar path; all others agree.
    """
    sq = r0 * r0
    if r0.dtype != np.float32 or r0.size == 0:
        return sq
    exact = r0.astype(np.float64) ** 2
    diff = np.abs(exact - sq.astype(np.float64))
    ulp = np.spacing(sq).astype(np.float64)
    # powf works in double with ~1e-12 relative error before rounding: near-ties can differ
    ties = np.flatnonzero(np.abs(diff - ulp / 2) <= 1e-9 * exact)
    if ties.size:
        sq = sq.copy()
        for j in ties:
            sq[j] = r0[j] ** 2  # numpy scalar power, as in the reference loop
    return sq


def simulate_fog_reference(points: np.ndarray, alpha_per_m: float, *, beta: float | None = None,
                           beta_0: float = HAHNER_GAMMA / math.pi, noise: float = 10.0,
                           gain: bool = False, noise_variant: str = "v1",
                           rng: np.random.Generator | None = None, hard: bool = True,
                           soft: bool = True, snap_alpha: bool = True,
                           ) -> tuple[np.ndarray, np.ndarray, ReferenceInfo]:
    r"""LiDAR_fog_sim ``simulate_fog``, vectorised.

    As in docs/reference_algorithms.md#simulate_fog-per-point-algorithm.

    Parameters
    ----------
    points : ndarray, shape (N, F), F >= 4
        x, y, z, intensity (assumed integer 0..255, unchecked, as the reference), more columns.
    alpha_per_m : float
        Extinction alpha (the hard attenuation uses it exactly).
    beta : float, optional
        Backscatter in 1/(m sr); default ``0.046 / MOR(alpha)`` (the viewer). Pass
        :data:`HAHNER_STALE_BETA` to reproduce the batch script.
    beta_0 : float
        Hard-target differential reflectivity Gamma/pi.
    noise : float
        Noise amplitude n in metres; 0 disables range noise.
    gain : bool
        Multiply intensities by 255/ceil(max) at the end.
    noise_variant : {'v1', 'v2', 'v3', 'v4'}
        As in docs/reference_algorithms.md#simulate_fog-per-point-algorithm.
    rng : numpy.random.Generator, optional
        Needed when ``noise > 0`` (one integer draw, then one draw per fog point).
    snap_alpha : bool
        Use the table of the nearest shipped alpha (reference behaviour); False uses the exact one.

    Returns
    -------
    out : ndarray float64 (N, F)
        The reference's ``augmented`` array.
    fog_mask : ndarray bool (N,)
        Rows replaced by a fog return.
    info : ReferenceInfo
    """
    pc = np.asarray(points)
    if pc.ndim != 2 or pc.shape[1] < 4:
        raise FogsimInputError(f"points: expected an (N, F>=4) array, got shape {pc.shape}")
    if noise_variant not in ("v1", "v2", "v3", "v4"):
        raise FogsimInputError(f"noise_variant={noise_variant!r}: expected v1, v2, v3 or v4")
    if beta is None:
        beta = hahner_beta(alpha_per_m)
    n_pts = pc.shape[0]
    out = pc.astype(np.float64, copy=True)
    r0 = np.linalg.norm(pc[:, 0:3], axis=1)
    i0 = pc[:, 3]
    if hard:
        i_hard = np.round(np.exp(-2 * alpha_per_m * r0) * i0)
        out[:, 3] = i_hard
    else:
        i_hard = i0
    fog_mask = np.zeros(n_pts, dtype=bool)
    info_min, info_max, n_fog = math.inf, 0.0, 0
    if soft and n_pts:
        table_alpha = nearest_table_alpha(alpha_per_m) if snap_alpha else float(alpha_per_m)
        table = hahner_lookup_table(table_alpha, HAHNER_TAU_H_S, HAHNER_R1_M, HAHNER_R2_M)
        if noise > 0:
            if rng is None:
                raise FogsimInputError("rng: the reference mode with noise > 0 needs an explicit "
                                       "numpy.random.Generator (default_rng(42) reproduces it)")
            rng.integers(1, 20)  # the reference's wasted draw
        k = _table_keys(r0)
        r_tmp = table.fog_range_m[k]
        i_tab = table.integral[k]
        resp = i_tab * i0 * _scalar_square(r0) * beta / beta_0
        resp = np.minimum(resp, 255.0)
        fog_mask = resp > i_hard
        idx = np.flatnonzero(fog_mask)
        n_fog = int(idx.size)
        if n_fog:
            info_min = float(resp[idx].min())
            info_max = float(resp[idx].max())
            scale = r_tmp[idx] / r0[idx]
            xyz = pc[idx, 0:3] * scale[:, None]
            if noise > 0:
                r0f = r0[idx]
                if noise_variant == "v1":
                    d = rng.uniform(low=r0f - noise, high=r0f + noise)
                    s = r0f / d
                elif noise_variant == "v2":
                    s = max(1.0, noise / 5.0) ** rng.uniform(low=-1.0, high=1.0, size=n_fog)
                elif noise_variant == "v3":
                    s = max(1.0, 0.4 * noise) ** rng.uniform(low=-0.5, high=1.0, size=n_fog)
                else:
                    rt = r_tmp[idx]
                    s = (rt + 10.0 * rng.beta(2, 20, size=n_fog)) / rt
                xyz = xyz * np.asarray(s, dtype=np.float64)[:, None]
            out[idx, 0:3] = xyz
            out[idx, 3] = resp[idx]
            if out.shape[1] > 5:
                out[idx, 5:] = 0.0
    gain_factor = 1.0
    if gain:
        mx = float(np.max(out[:, 3])) if n_pts else 0.0
        if mx <= 0:
            raise FogsimInputError("reference_gain=True: every fogged intensity is 0, so the "
                                   "reference's max-based gain (255 / ceil(max)) would divide by "
                                   "zero; pass reference_gain=False")
        gain_factor = 255.0 / math.ceil(mx)
        out[:, 3] = out[:, 3] * gain_factor
    return out, fog_mask, ReferenceInfo(info_min, info_max if n_fog else -math.inf, n_fog,
                                        gain_factor)
