"""Command-line edges: the default densities take --angstrom and say when --contrast or
--fog-seed change nothing; a closed stdout during --version exits 141 quietly; an .npz member
named `distance` is read as ray distance."""

from __future__ import annotations

import io
import json
import warnings

import numpy as np
import pytest

from fogsim.cli import main as cli_main
from fogsim.cli.common import fogs_from_args
from fogsim.physics.fog import Fog


def _parsed(argv):
    parser = cli_main.build_parser()
    args = parser.parse_args(argv)
    args.given = cli_main._given_options(parser, argv)
    return args


DEFAULT = [Fog.from_beta(b) for b in (0.005, 0.01, 0.02)]


def test_default_densities_take_the_angstrom_exponent():
    args = _parsed(["cityscapes", "root", "--out", "o", "--angstrom", "1"])
    fogs = fogs_from_args(args, default=DEFAULT)
    assert [f.angstrom_exponent for f in fogs] == [1.0, 1.0, 1.0]
    assert [f.sigma_t_per_m for f in fogs] == [0.005, 0.01, 0.02]
    assert fogs_from_args(_parsed(["cityscapes", "root", "--out", "o"]), default=DEFAULT) == DEFAULT


@pytest.mark.parametrize("extra, flag", [(["--contrast", "0.02"], "--contrast"),
                                         (["--fog-seed", "3"], "--fog-seed")])
def test_options_without_effect_on_the_default_densities_warn(extra, flag):
    args = _parsed(["cityscapes", "root", "--out", "o", *extra])
    with pytest.warns(UserWarning, match=flag):
        assert fogs_from_args(args, default=DEFAULT) == DEFAULT


class _ClosedPipe(io.StringIO):
    def write(self, s):
        raise BrokenPipeError(32, "Broken pipe")


def test_version_into_a_closed_pipe_exits_141(monkeypatch, capsys):
    monkeypatch.setattr(cli_main, "_stdout_closed", lambda: 141)
    monkeypatch.setattr("sys.stdout", _ClosedPipe())
    assert cli_main.main(["--version"]) == 141


def test_npz_member_named_distance_is_ray_distance(tmp_path):
    import cv2

    rng = np.random.default_rng(1)
    d = rng.uniform(5, 200, (24, 32))
    np.savez(tmp_path / "dist.npz", distance=d)
    cv2.imwrite(str(tmp_path / "img.png"), (rng.random((24, 32, 3)) * 255).astype(np.uint8))
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 16.0, "cy": 12.0}))
    beta = np.log(20) / 150
    for extra, want in (([], d), (["--depth-kind", "distance"], d)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = cli_main.main(["image", str(tmp_path / "img.png"), "--depth", str(tmp_path / "dist.npz"),
                                "--camera", str(tmp_path / "cam.json"), "--mor", "150", "-o",
                                str(tmp_path / "f.png"), "--transmittance", str(tmp_path / "t.npy"), *extra])
        assert rc == 0
        assert np.allclose(np.load(tmp_path / "t.npy"), np.exp(-beta * want), atol=1e-6)
    # said otherwise, the user's word holds: z-depth is stretched to the ray distance
    rc = cli_main.main(["image", str(tmp_path / "img.png"), "--depth", str(tmp_path / "dist.npz"),
                        "--camera", str(tmp_path / "cam.json"), "--mor", "150", "-o",
                        str(tmp_path / "f.png"), "--transmittance", str(tmp_path / "t.npy"),
                        "--depth-kind", "z"])
    assert rc == 0
    assert (np.load(tmp_path / "t.npy") < np.exp(-beta * d) - 1e-6).any()


def test_estimate_reads_an_npz_distance_member_as_distance(tmp_path, capsys):
    import cv2

    from fogsim.image import ImageGeometry, fog_image

    rng = np.random.default_rng(2)
    d = np.tile(np.linspace(5, 150, 64), (32, 1))
    clear = (rng.random((32, 64, 3)) * 200).astype(np.uint8)
    foggy = fog_image(clear, ImageGeometry.from_distance(d), Fog.from_mor(100.0)).foggy
    cv2.imwrite(str(tmp_path / "f.png"), foggy[..., ::-1])
    cv2.imwrite(str(tmp_path / "c.png"), clear[..., ::-1])
    np.savez(tmp_path / "d.npz", distance=d)
    (tmp_path / "cam.json").write_text(json.dumps({"fx": 30.0, "fy": 30.0, "cx": 32.0, "cy": 16.0}))

    def mor(*extra):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert cli_main.main(["estimate", str(tmp_path / "f.png"), "--depth", str(tmp_path / "d.npz"),
                                  "--clear", str(tmp_path / "c.png"), "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)["mor_m"]

    implied, stated = mor(), mor("--depth-kind", "distance")
    assert implied == stated and abs(implied - 100.0) < 5.0
    assert abs(mor("--depth-kind", "z", "--camera", str(tmp_path / "cam.json")) - 100.0) > 5.0
