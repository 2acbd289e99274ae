"""A fog remembers how it was stated (contrast), and height fog keeps the wavelength exponent:
names, printed lines and records round-trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fogsim.cli.main import main as fogsim_main
from fogsim.errors import FogsimInputError
from fogsim.io.images import write_image
from fogsim.physics import Fog
from fogsim.physics.heterogeneous import ExponentialHeightFog


def test_contrast_is_remembered_without_changing_the_physics():
    a = Fog.from_mor(150.0, contrast=0.02)
    assert a.contrast == 0.02 and a.stated_visibility_m == pytest.approx(150.0)
    assert a.mor_m == pytest.approx(150.0 * math.log(20) / math.log(50))  # the 5 % MOR: 114.9 m
    assert a.sigma_t_per_m == pytest.approx(math.log(50) / 150.0)
    b = Fog.from_mor(150.0)
    assert b.contrast == 0.05 and b.stated_visibility_m == pytest.approx(b.mor_m)
    assert "visibility=150 m at 2 %" in str(a)
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(FogsimInputError, match="contrast"):
            Fog(0.01, contrast=bad)


@pytest.mark.parametrize("q", [0.0, 0.7, 1.3])
def test_height_fog_keeps_angstrom_and_tends_to_homogeneous_fog(q):
    fog = Fog.from_mor(200.0, contrast=0.02, angstrom_exponent=q)
    hf = ExponentialHeightFog.from_fog(fog, scale_height_m=1e12)  # an (almost) flat profile
    assert hf.ground_fog() == fog
    d = np.array([[0.0, 10.0, 150.0, 1000.0]])
    up = np.zeros_like(d)
    t = hf.transmittance_rgb(0.0, up, d)
    want = np.exp(-d[..., None] * fog.sigma_t_rgb()) if q else np.exp(-d * fog.sigma_t_per_m)
    np.testing.assert_allclose(t, want, rtol=1e-9, atol=1e-12)
    if q:  # blue is attenuated more than red
        assert (t[..., 2] <= t[..., 0]).all() and t[0, 2, 2] < t[0, 2, 0]


def _frame(tmp_path):
    rgb = tmp_path / "a.png"
    write_image(rgb, np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8))
    np.save(tmp_path / "d.npy", np.linspace(5, 400, 24 * 32).reshape(24, 32))
    return rgb, tmp_path / "d.npy"


def test_output_names_use_the_stated_visibility(tmp_path, capsys):
    rgb, d = _frame(tmp_path)
    assert fogsim_main(["image", str(rgb), "--depth", str(d), "--depth-kind", "distance", "--mor", "150",
                        "300", "--contrast", "0.02", "-o", str(tmp_path / "c_{mor}.png")]) == 0
    assert (tmp_path / "c_150.png").is_file() and (tmp_path / "c_300.png").is_file()
    assert "visibility 150 m at 2 % contrast" in capsys.readouterr().out


def test_height_fog_honours_angstrom_and_prints_what_it_records(tmp_path, capsys):
    rgb, d = _frame(tmp_path)
    base = ["image", str(rgb), "--depth", str(d), "--intrinsics", "30,30,16,12", "--mor", "150",
            "--height-fog", "20"]
    assert fogsim_main(base + ["-o", str(tmp_path / "grey.png"), "--transmittance", str(tmp_path / "tg.npy")]) == 0
    assert fogsim_main(base + ["--angstrom", "1.3", "-o", str(tmp_path / "haze.png"), "--transmittance",
                               str(tmp_path / "th.npy"), "--json"]) == 0
    tg, th = np.load(tmp_path / "tg.npy"), np.load(tmp_path / "th.npy")
    assert tg.ndim == 2 and th.shape == tg.shape + (3,)
    assert (th[..., 2] < th[..., 0]).any(), "--angstrom was dropped with --height-fog"
    out = capsys.readouterr().out.strip().splitlines()
    rec = json.loads(out[-1])
    assert rec["angstrom_exponent"] == 1.3 and rec["mor_m"] == pytest.approx(150.0)
    assert rec["height_fog_sigma_t_ground_per_m"] == pytest.approx(rec["sigma_t_per_m"])
    assert fogsim_main(base + ["-o", str(tmp_path / "p.png")]) == 0
    line = capsys.readouterr().out
    assert f"beta {rec['sigma_t_per_m']:.4g}/m at the ground, MOR {rec['mor_m']:.1f} m" in line
