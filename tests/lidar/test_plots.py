"""fogsim's LiDAR pictures: the bird's-eye view's orientation and window, the power plot's axis."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from fogsim.io.images import read_rgb  # noqa: E402
from fogsim.lidar import fog_points  # noqa: E402
from fogsim.lidar.plots import plot_fog_result, plot_power  # noqa: E402
from fogsim.physics import Fog  # noqa: E402


def _clusters(extra_far: int = 0) -> np.ndarray:
    rng = np.random.default_rng(0)
    fwd = np.column_stack([rng.normal(40, 1, 300), rng.normal(0, 1, 300)])   # x forward
    left = np.column_stack([rng.normal(0, 1, 300), rng.normal(40, 1, 300)])  # y left
    far = np.column_stack([np.full(extra_far, 100.0), np.zeros(extra_far)])
    xy = np.vstack([fwd, left, far])
    return np.column_stack([xy, np.zeros(len(xy)), np.full(len(xy), 0.5)]).astype(np.float32)


def _figures(monkeypatch):
    import matplotlib.figure

    seen = []
    save = matplotlib.figure.Figure.savefig

    def keep(self, *a, **kw):
        seen.append(self)
        return save(self, *a, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    return seen


def test_bev_has_forward_up_and_left_to_the_left(tmp_path):
    """The BEV drew x to the right and y up, rotated 90 degrees from fogsim's other top views
    (the viewer, the demo's density map)."""
    from scipy import ndimage

    pts = _clusters()
    res = fog_points(pts, Fog.from_mor(1e5), intensity_scale="unit", rng=np.random.default_rng(0))
    plot_fog_result(tmp_path / "bev.png", pts, res)
    img = read_rgb(tmp_path / "bev.png").astype(int)
    panel = img[:, : img.shape[1] // 3]  # the input's view
    grey = (np.abs(panel - 68) <= 20).all(axis=2)
    lab, n = ndimage.label(ndimage.binary_dilation(grey, iterations=3))
    sizes = ndimage.sum(grey, lab, range(1, n + 1))
    two = np.argsort(sizes)[-2:] + 1
    (r_a, c_a), (r_b, c_b) = sorted(ndimage.center_of_mass(grey, lab, two))  # upper first
    assert r_a < r_b - 20  # the upper blob ...
    assert c_b < c_a - 20  # ... is the forward one: the other (left) lies to its left


def test_bev_says_how_many_points_lie_outside_its_window(tmp_path, monkeypatch):
    figs = _figures(monkeypatch)
    pts = _clusters(extra_far=25)
    res = fog_points(pts, Fog.from_mor(1e5), intensity_scale="unit", rng=np.random.default_rng(0))
    plot_fog_result(tmp_path / "bev.png", pts, res)
    titles = [a.get_title() for a in figs[0].axes[:2]]
    assert "25 beyond +-60 m not drawn" in titles[0] and "beyond +-60 m" in titles[1], titles
    assert figs[0].axes[0].get_xlim()[0] > figs[0].axes[0].get_xlim()[1]  # +y on the left


def test_power_plot_shows_every_curve_of_its_legend(tmp_path, monkeypatch):
    """A far hard target in dense fog peaks at 1e-9: listed in the legend, below a fixed axis."""
    from fogsim.lidar.sensors import get_sensor

    figs = _figures(monkeypatch)
    plot_power(tmp_path / "p.png", Fog.from_mor(20.0), get_sensor("hdl64"), soft_gain=1.0)
    ax = figs[0].axes[0]
    lo = ax.get_ylim()[0]
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if line.get_label().startswith("hard target"):
            assert y.max() >= lo, (line.get_label(), y.max(), lo)
