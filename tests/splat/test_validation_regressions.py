"""Regressions of the input audit (fogsim.splat): Splats owns its arrays, labels are integers,
sizes and labels of a render are checked as given, a .ply never gets an infinity, and the
build's stride and horizon sampling name their parameter."""

import math
import os
import tempfile

import numpy as np
import pytest

from fogsim.camera import Intrinsics
from fogsim.scene import generate_street_scene
from fogsim.splat import Splats, read_ply, render_splats, write_ply
from fogsim.splat.build import BuiltSplats, splats_from_scene
from tests.checks import refused

K = Intrinsics(fx=20.0, fy=20.0, cx=4.0, cy=2.0, width=8, height=4)


def _refused(fn, name):
    return refused(fn, match=name)


def _arrays(n=2):
    return (np.tile([10.0, 0.0, 0.0], (n, 1)), np.full((n, 3), 0.5), np.tile([1.0, 0, 0, 0], (n, 1)),
            np.full(n, 0.5), np.zeros((n, 1, 3), np.float32), np.arange(n, dtype=np.uint8))


def _splats(n=2):
    return Splats(*_arrays(n), color_space="linear")


# -- bug 10: a frozen set does not follow the caller's arrays ----------------------------------------

def test_splats_copy_the_callers_arrays():
    p, s, q, o, sh, lab = _arrays()
    sp = Splats(p, s, q, o, sh, lab)
    for a in (p, s, q, o, sh, lab):
        a[...] = 7
    assert sp.positions_m[0].tolist() == [10.0, 0.0, 0.0] and sp.scales[0, 0] == 0.5
    assert sp.rotations[0].tolist() == [1.0, 0, 0, 0] and sp.opacity.tolist() == [0.5, 0.5]
    assert not sp.sh.any() and sp.labels.tolist() == [0, 1]
    for name in ("positions_m", "scales", "rotations", "opacity", "sh", "labels"):
        assert getattr(sp, name).flags.c_contiguous


def test_subset_and_concatenate_are_independent_sets():
    sp = _splats(3)
    sub = sp.subset([0, 2])
    both = Splats.concatenate([sp, sub])
    sub.positions_m[0, 0] = -1.0
    assert sp.positions_m[0, 0] == 10.0 and both.positions_m[3, 0] == 10.0
    assert len(both) == 5 and both.labels.tolist() == [0, 1, 2, 0, 2]
    assert len(sp.subset(np.array([True, False, True]))) == 2 and len(sp.subset([])) == 0
    _refused(lambda: sp.subset([5]), "index")
    _refused(lambda: sp.subset(np.array([True, False])), "index")


# -- bug 27: labels, render sizes and labels, float32 range of a .ply --------------------------------

@pytest.mark.parametrize("labels", [[float("nan"), 1.0], [1.7, 1.0], [1.0, 256.0], [-1, 0],
                                    ["a", "b"], [True, False]])
def test_splats_refuse_non_integer_labels(labels):
    p, s, q, o, sh, _ = _arrays()
    _refused(lambda: Splats(p, s, q, o, sh, np.asarray(labels)), "labels")


def test_splats_take_integral_float_labels():
    p, s, q, o, sh, _ = _arrays()
    assert Splats(p, s, q, o, sh, [3.0, 4.0]).labels.tolist() == [3, 4]


@pytest.mark.parametrize("label", [float("nan"), 1.7, 256, -1, True, "23"])
def test_render_refuses_a_bad_background_label(label):
    _refused(lambda: render_splats(_splats(), width=8, height=4, background_label=label),
             "background_label=")


@pytest.mark.parametrize("kw, name", [({"width": 0, "height": 0}, "width=0"),
                                      ({"width": 8, "height": 0}, "height=0"),
                                      ({"width": -8}, "width=-8"), ({"width": 8.0}, "width=8.0")])
def test_render_refuses_sizes_below_one(kw, name):
    _refused(lambda: render_splats(_splats(), K, **kw), name)


def test_render_takes_numpy_label_and_sizes():
    r = render_splats(_splats(), K, width=np.int64(8), height=4, background_label=np.uint8(23))
    assert r.label_ids.shape == (4, 8)


def test_write_ply_refuses_values_beyond_float32():
    p, s, q, o, sh, lab = _arrays()
    p[1, 2] = 1e39
    path = os.path.join(tempfile.mkdtemp(), "s.ply")
    msg = _refused(lambda: write_ply(path, Splats(p, s, q, o, sh, lab)), "positions_m")
    assert "float32" in msg and not os.path.exists(path)
    p[1, 2] = 3e38  # within range: written and read back
    write_ply(path, Splats(p, s, q, o, sh, lab))
    assert read_ply(path).positions_m[1, 2] == pytest.approx(3e38, rel=1e-6)


# -- bug 30: the build's stride and horizon sampling ---------------------------------------------

def test_build_stride_beyond_the_camera_names_stride():
    msg = _refused(lambda: splats_from_scene(generate_street_scene(0), width=16, height=8, stride=100),
                   "stride=100")
    assert "width=0" not in msg and "15" in msg


def test_horizon_radiance_refuses_no_azimuth():
    built = BuiltSplats(splats=_splats(), scene=generate_street_scene(0), intrinsics=K, poses=[],
                        exposure=1.0)
    _refused(lambda: built.horizon_radiance(n_azimuths=0), "n_azimuths=0")
    _refused(lambda: built.horizon_radiance(n_azimuths=2.5), "n_azimuths=2.5")
    _refused(lambda: built.horizon_radiance(elevation_deg=float("nan")), "elevation_deg=nan")
    rad = built.horizon_radiance(n_azimuths=np.int64(4))
    assert rad.shape == (3,) and all(math.isfinite(v) for v in rad)
