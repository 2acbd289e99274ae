"""Pictures of LiDAR fog: bird's-eye view before/after by label, fog-range histogram, power curves."""

from __future__ import annotations

import os

import numpy as np

from fogsim.io.atomic import atomic_path
from fogsim.lidar.pulse import SPEED_OF_LIGHT_M_PER_S, soft_return
from fogsim.lidar.sensors import SensorPreset

LABEL_COLOURS = {0: "#7f7f7f", 1: "#1f77b4", 2: "#d62728", 3: "#ffbf00"}
#: Colours of the power plot's hard-target curves: matplotlib's tab10 without the fog's red
#: (LABEL_COLOURS[2]) and the greys and black of the noise floor (cycled for more targets).
HARD_TARGET_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2",
                       "#bcbd22", "#17becf")
#: Smallest span of the fog-range histogram, m: fog returns on one shell (no range noise)
#: differ by a few ulp, too little for 60 finite-sized bins.
MIN_HIST_SPAN_M = 0.1


def _hist_range(r: np.ndarray) -> tuple[float, float]:
    """(lo, hi) of the fog-range histogram: the data's range, widened about its middle to
    :data:`MIN_HIST_SPAN_M` when narrower."""
    lo, hi = float(np.min(r)), float(np.max(r))
    if hi - lo < MIN_HIST_SPAN_M:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - MIN_HIST_SPAN_M / 2, mid + MIN_HIST_SPAN_M / 2
    return lo, hi


def _plt():
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _outside(xy: np.ndarray, extent_m: float) -> int:
    """Points of a bird's-eye view outside its +-extent_m window (or not finite)."""
    xy = np.asarray(xy[:, :2], dtype=np.float64)
    return int(np.sum(~(np.isfinite(xy).all(axis=1) & (np.abs(xy) <= extent_m).all(axis=1))))


def plot_fog_result(path: str | os.PathLike[str], before: np.ndarray, result, *,
                    title: str = "", extent_m: float = 60.0) -> None:
    """BEV of the input, BEV of the output coloured by label, histogram of fog-return ranges.

    The bird's-eye views are drawn as fogsim's other top views: forward (+x) up and left (+y)
    to the left, the sensor at the centre of a +-``extent_m`` window; points outside it are
    counted in the panel's title."""
    from fogsim.lidar.simulate import LABEL_NAMES  # noqa: PLC0415

    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(16, 5.4))
    # screen (horizontal, vertical) = (y on a reversed axis, x): forward up, left to the left
    ax[0].scatter(before[:, 1], before[:, 0], s=0.3, c="#444444", linewidths=0)
    out0 = _outside(before, extent_m)
    ax[0].set_title(f"input ({before.shape[0]} points"
                    + (f"; {out0} beyond +-{extent_m:g} m not drawn)" if out0 else ")"))
    pts = result.points
    lab = result.labels_out
    for k, col in LABEL_COLOURS.items():
        m = lab == k
        if m.any():
            ax[1].scatter(pts[m, 1], pts[m, 0], s=0.3 if k != 2 else 1.5, c=col, linewidths=0,
                          label=f"{LABEL_NAMES[k]} ({int(m.sum())})")
    lost = result.labels == 3
    if lost.any() and not result.kept[lost].any():
        ax[1].scatter(before[lost, 1], before[lost, 0], s=0.3, c=LABEL_COLOURS[3], linewidths=0,
                      label=f"lost, dropped ({int(lost.sum())})")
    ax[1].legend(loc="upper right", markerscale=8, fontsize=8)
    out1 = _outside(pts, extent_m)
    ax[1].set_title("fogged, coloured by label"
                    + (f" ({out1} beyond +-{extent_m:g} m not drawn)" if out1 else ""))
    for a in ax[:2]:
        a.set_xlim(extent_m, -extent_m)  # the horizontal axis is y: +y (left) on the left
        a.set_ylim(-extent_m, extent_m)
        a.set_aspect("equal")
        a.set_xlabel("y [m] (left +)")
        a.set_ylabel("x [m] (forward +)")
    fog = lab == 2
    r = np.linalg.norm(pts[fog, :3].astype(np.float64), axis=1)
    r = r[np.isfinite(r)]
    if r.size:
        ax[2].hist(r, bins=60, range=_hist_range(r), color=LABEL_COLOURS[2])
    ax[2].set_xlabel("fog-return range [m]")
    ax[2].set_ylabel("points")
    ax[2].set_title(f"fog returns: {int(fog.sum())}")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def plot_power(path: str | os.PathLike[str], fog, sensor: SensorPreset, *,
               soft_gain: float, targets_m=(10.0, 20.0, 40.0, 80.0),
               reflectivity: float = 0.1) -> None:
    """Received power (normalised units, 1/m^2) of hard targets and the fog against range."""
    import math  # noqa: PLC0415

    plt = _plt()
    alpha = float(fog.sigma_t_at(sensor.wavelength_nm))
    beta = fog.beta_back_at(sensor.wavelength_nm)
    c = SPEED_OF_LIGHT_M_PER_S
    ctau = c * sensor.tau_h_s
    rr = np.linspace(0.0, max(targets_m) + ctau + 5.0, 3000)
    fig, ax = plt.subplots(figsize=(9, 5))
    soft = soft_gain * math.pi * (c / 2.0) * beta * soft_return(
        rr, alpha, sensor.tau_h_s, sensor.crossover_r1_m, sensor.crossover_r2_m)
    ax.semilogy(rr, np.maximum(soft, 1e-12), color=LABEL_COLOURS[2], label="fog (soft target)")
    for k, r0 in enumerate(targets_m):
        shape = np.where((rr >= r0) & (rr <= r0 + ctau), np.sin(np.pi * (rr - r0) / ctau) ** 2, 0)
        hard = reflectivity / r0 ** 2 * math.exp(-2 * alpha * r0) * shape
        colour = HARD_TARGET_COLOURS[k % len(HARD_TARGET_COLOURS)]
        ax.semilogy(rr, np.maximum(hard, 1e-12), color=colour,
                    label=f"hard target {r0:g} m, rho={reflectivity}")
    ax.axhline(sensor.noise_floor_per_m2, color="k", ls="--", label="noise floor")
    # down to the faintest curve's peak: a far target in dense fog (1e-9 and below) was in the
    # legend but below a fixed 1e-7 axis
    peaks = [float(np.max(soft))] + [reflectivity / r0 ** 2 * math.exp(-2 * alpha * r0)
                                     for r0 in targets_m]
    low = min([1e-7, 0.1 * sensor.noise_floor_per_m2] + [0.3 * v for v in peaks if v > 0])
    ax.set_ylim(max(low, 1e-14), 1e-1)
    ax.set_xlabel("range c t / 2 [m] (raw time of flight)")
    ax.set_ylabel("received power [normalised, 1/m^2]")
    ax.set_title(f"{sensor.model}: MOR {fog.mor_m:.4g} m (alpha {alpha:.4g}/m)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
