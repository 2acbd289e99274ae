"""The fogsim command line: help, end-to-end runs, and the bad-input contract (exit 2, one line on
stderr naming the file or parameter, no output file)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import fogsim
from fogsim.camera import Intrinsics
from fogsim.cli.main import build_parser, main
from fogsim.image import compose, fog_image
from fogsim.io.images import read_rgb

H, W = 20, 28


def run(argv, capsys):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: --help, --version, usage errors
        rc = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return rc, out.out, out.err


def _write_rgb(path, img):
    assert cv2.imwrite(str(path), img[..., ::-1])
    return path


@pytest.fixture
def scene(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    img[:4] = 250  # a bright sky band
    dist = rng.uniform(5.0, 300.0, (H, W))
    dist[:4] = np.inf
    inp = tmp_path / "in"
    inp.mkdir()
    _write_rgb(inp / "clear.png", img)
    np.save(inp / "dist.npy", dist)
    out = tmp_path / "out"
    out.mkdir()
    return img, dist, inp, out


def _files(folder: Path):
    return sorted(p.name for p in folder.iterdir())


# -- help and version ---------------------------------------------------------------------------

def test_version(capsys):
    rc, out, _ = run(["--version"], capsys)
    assert rc == 0 and out.splitlines()[0] == f"fogsim {fogsim.__version__}"
    assert "numpy" in out and "extras found:" in out


def test_no_command_prints_help(capsys):
    rc, out, _ = run([], capsys)
    assert rc == 0 and "image" in out and "compose" in out


def _commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(sub.choices)


def test_core_commands_registered():
    assert {"image", "compose"} <= set(_commands())


@pytest.mark.parametrize("cmd", _commands())
def test_help_of_every_command(cmd, capsys):
    rc, out, err = run([cmd, "--help"], capsys)
    assert rc == 0 and f"fogsim {cmd}" in out and err == ""


def test_subprocess_version_and_help():
    exe = Path(sys.executable).with_name("fogsim")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "fogsim.cli.main"]
    r = subprocess.run(cmd + ["--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and fogsim.__version__ in r.stdout
    r = subprocess.run([sys.executable, "-m", "fogsim.cli.main", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "image" in r.stdout


# -- fogsim image -------------------------------------------------------------------------------

def test_image_end_to_end(scene, capsys):
    img, dist, inp, out = scene
    rc, stdout, err = run(["image", inp / "clear.png", "--depth", inp / "dist.npy",
                           "--depth-kind", "distance", "--beta", "0.01", "-o", out / "f.png"], capsys)
    assert rc == 0, err
    assert err == "" and "f.png" in stdout
    want = fog_image(img, distance_m=dist, beta=0.01, mode="physical", airlight="reference").foggy
    np.testing.assert_array_equal(read_rgb(out / "f.png"), want)
    assert _files(out) == ["f.png"]


def test_image_end_to_end_subprocess(scene):
    img, dist, inp, out = scene
    r = subprocess.run([sys.executable, "-m", "fogsim.cli.main", "image", str(inp / "clear.png"),
                        "--depth", str(inp / "dist.npy"), "--depth-kind", "distance",
                        "--mor", "150", "--mode", "reference", "--json", "-o", str(out / "f.png")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    assert rec["mode"] == "reference" and rec["refine"] == "guided"
    assert rec["mor_m"] == pytest.approx(150.0, rel=1e-12)
    want = fog_image(img, distance_m=dist, mor_m=150.0, mode="reference").foggy
    np.testing.assert_array_equal(read_rgb(out / "f.png"), want)


def test_image_z_depth_with_intrinsics_and_camera(scene, tmp_path, capsys):
    img, dist, inp, out = scene
    z = np.where(np.isfinite(dist), dist / 2, np.inf)
    np.save(inp / "z.npy", z)
    rc, _, err = run(["image", inp / "clear.png", "--depth", inp / "z.npy", "--intrinsics",
                      "30,32,13.5,9.5", "--beta", "0.02", "--airlight", "1,1,1", "-o",
                      out / "a.png"], capsys)
    assert rc == 0, err
    k = Intrinsics(fx=30.0, fy=32.0, cx=13.5, cy=9.5)
    want = fog_image(img, z, beta=0.02, intrinsics=k, airlight=1.0).foggy
    np.testing.assert_array_equal(read_rgb(out / "a.png"), want)
    cam = inp / "cam.json"
    cam.write_text(json.dumps({"fx": 30.0, "fy": 32.0, "cx": 13.5, "cy": 9.5}))
    rc, _, err = run(["image", inp / "clear.png", "--depth", inp / "z.npy", "--camera", cam,
                      "--beta", "0.02", "--airlight", "1,1,1", "-o", out / "b.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "b.png"), want)


def test_image_several_betas_placeholder_and_transmittance(scene, capsys):
    img, dist, inp, out = scene
    rc, stdout, err = run(["image", inp / "clear.png", "--depth", inp / "dist.npy",
                           "--depth-kind", "distance", "--beta", "0.005", "0.01", "0.02",
                           "--mode", "reference", "-o", out / "foggy_{beta}.png",
                           "--transmittance", out / "t_{beta}.png"], capsys)
    assert rc == 0, err
    names = [f"{p}_{b}.png" for p in ("foggy", "t") for b in ("0.005", "0.01", "0.02")]
    assert _files(out) == sorted(names)
    assert len(stdout.strip().splitlines()) == 3
    for b in (0.005, 0.01, 0.02):
        res = fog_image(img, distance_m=dist, beta=b, mode="reference")
        np.testing.assert_array_equal(read_rgb(out / f"foggy_{b:g}.png"), res.foggy)
        t = cv2.imread(str(out / f"t_{b:g}.png"), cv2.IMREAD_UNCHANGED)
        assert t.dtype == np.uint8 and t.shape == (H, W)
        np.testing.assert_array_equal(t, np.floor(res.transmittance * 255 + 0.5).astype(np.uint8))


def test_image_transmittance_npy_and_mor_placeholder(scene, capsys):
    img, dist, inp, out = scene
    rc, _, err = run(["image", inp / "clear.png", "--depth", inp / "dist.npy", "--depth-kind",
                      "distance", "--mor", "100", "300", "-o", out / "f_{mor}.png",
                      "--transmittance", out / "t_{mor}.npy"], capsys)
    assert rc == 0, err
    assert _files(out) == ["f_100.png", "f_300.png", "t_100.npy", "t_300.npy"]
    t = np.load(out / "t_300.npy")
    assert t.dtype == np.float32
    want = fog_image(img, distance_m=dist, mor_m=300.0).transmittance
    np.testing.assert_array_equal(t, want.astype(np.float32))
    assert float(np.nanmax(np.abs(t[np.isfinite(dist)] - np.exp(-np.log(20) / 300 * dist[np.isfinite(dist)])))) < 1e-6


def test_image_nan_distance_is_filled(scene, capsys):
    img, dist, inp, out = scene
    d = dist.copy()
    d[10, 10] = np.nan
    np.save(inp / "nan.npy", d)
    rc, _, err = run(["image", inp / "clear.png", "--depth", inp / "nan.npy", "--depth-kind",
                      "distance", "--beta", "0.01", "-o", out / "f.png"], capsys)
    assert rc == 0, err
    want = fog_image(img, distance_m=d, beta=0.01).foggy
    np.testing.assert_array_equal(read_rgb(out / "f.png"), want)


# -- the bad-input contract ----------------------------------------------------------------------

def _bad_cases(inp: Path, out: Path):
    (inp / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    np.save(inp / "wrongshape.npy", np.full((H + 1, W), 10.0))
    np.save(inp / "negative.npy", np.full((H, W), -10.0))
    np.save(inp / "allnan.npy", np.full((H, W), np.nan))
    np.save(inp / "relative.npy", np.full((H, W), 0.5))
    rgb, dep = inp / "clear.png", inp / "dist.npy"
    dk = ["--depth-kind", "distance"]
    o = ["-o", out / "f.png"]
    return {
        "missing rgb": (["image", inp / "nothere.png", "--depth", dep, *dk, "--beta", "0.01", *o],
                        "nothere.png"),
        "corrupt rgb": (["image", inp / "corrupt.png", "--depth", dep, *dk, "--beta", "0.01", *o],
                        "corrupt.png"),
        "missing depth": (["image", rgb, "--depth", inp / "nodepth.npy", *dk, "--beta", "0.01", *o],
                          "nodepth.npy"),
        "beta 0": (["image", rgb, "--depth", dep, *dk, "--beta", "0", *o], "--beta"),
        "beta < 0": (["image", rgb, "--depth", dep, *dk, "--beta", "-0.01", *o], "--beta"),
        "mor 0": (["image", rgb, "--depth", dep, *dk, "--mor", "0", *o], "--mor"),
        "mor < 0": (["image", rgb, "--depth", dep, *dk, "--mor", "-150", *o], "--mor"),
        "two densities": (["image", rgb, "--depth", dep, *dk, "--mor", "150", "--beta", "0.01", *o],
                          "--mor"),
        "no density": (["image", rgb, "--depth", dep, *dk, *o], "--mor"),
        "wrong shape": (["image", rgb, "--depth", inp / "wrongshape.npy", *dk, "--beta", "0.01", *o],
                        "shape"),
        "negative depth": (["image", rgb, "--depth", inp / "negative.npy", *dk, "--beta", "0.01",
                            *o], "negative.npy"),
        "all nan": (["image", rgb, "--depth", inp / "allnan.npy", *dk, "--beta", "0.01", *o],
                    "allnan.npy: depth has no valid pixel"),
        "non-metric": (["image", rgb, "--depth", inp / "relative.npy", *dk, "--beta", "0.01", *o],
                       "relative.npy"),
        "z without intrinsics": (["image", rgb, "--depth", dep, "--beta", "0.01", *o], "intrinsics"),
        "unknown mode": (["image", rgb, "--depth", dep, *dk, "--beta", "0.01", "--mode", "srgb",
                          *o], "--mode"),
        "bad airlight": (["image", rgb, "--depth", dep, *dk, "--beta", "0.01", "--airlight", "2",
                          *o], "airlight"),
        "bad intrinsics": (["image", rgb, "--depth", dep, "--intrinsics", "1,2,3", "--beta", "0.01",
                            *o], "--intrinsics"),
        "no placeholder": (["image", rgb, "--depth", dep, *dk, "--beta", "0.01", "0.02", *o],
                           "placeholder"),
        "bad t suffix": (["image", rgb, "--depth", dep, *dk, "--beta", "0.01", *o,
                          "--transmittance", out / "t.tif"], "--transmittance"),
        "bad out suffix": (["image", rgb, "--depth", dep, *dk, "--beta", "0.01", "-o",
                            out / "f.xyz"], "f.xyz"),
        "compose missing t": (["compose", rgb, inp / "t_missing.png", *o], "t_missing.png"),
        "compose corrupt t": (["compose", rgb, inp / "corrupt.png", *o], "corrupt.png"),
        "compose t shape": (["compose", rgb, inp / "wrongshape.npy", *o], "shape"),
        "compose unknown mode": (["compose", rgb, dep, "--mode", "fast", *o], "--mode"),
    }


CASES = [
    "missing rgb", "corrupt rgb", "missing depth", "beta 0", "beta < 0", "mor 0", "mor < 0",
    "two densities", "no density", "wrong shape", "negative depth", "all nan", "non-metric",
    "z without intrinsics", "unknown mode", "bad airlight", "bad intrinsics", "no placeholder",
    "bad t suffix", "bad out suffix", "compose missing t", "compose corrupt t", "compose t shape",
    "compose unknown mode",
]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_contract(case, scene, capsys):
    _, _, inp, out = scene
    argv, names = _bad_cases(inp, out)[case]
    rc, stdout, err = run(argv, capsys)
    assert rc == 2, (case, err)
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0], err
    assert names in lines[0], lines[0]
    assert "Traceback" not in err
    assert _files(out) == [], "an output file was left behind"


def test_bad_input_subprocess_one_line(scene):
    _, _, inp, out = scene
    r = subprocess.run([sys.executable, "-m", "fogsim.cli.main", "image", str(inp / "clear.png"),
                        "--depth", str(inp / "missing.npy"), "--beta", "0.01", "-o",
                        str(out / "f.png")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "missing.npy" in r.stderr
    assert _files(out) == []


# -- fogsim compose -----------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["reference", "physical"])
def test_compose_end_to_end(scene, capsys, mode):
    img, dist, inp, out = scene
    t = np.floor(np.exp(-0.01 * dist) * 255 + 0.5).astype(np.uint8)
    assert cv2.imwrite(str(inp / "t.png"), t)
    rc, stdout, err = run(["compose", inp / "clear.png", inp / "t.png", "--mode", mode, "-o",
                           out / "c.png"], capsys)
    assert rc == 0, err
    assert "c.png" in stdout
    np.testing.assert_array_equal(read_rgb(out / "c.png"), compose(img, t, "auto", mode=mode))
    # float .npy transmittance and an explicit airlight
    tf = np.exp(-0.01 * dist)
    np.save(inp / "t.npy", tf)
    rc, _, err = run(["compose", inp / "clear.png", inp / "t.npy", "--airlight", "0.9,0.9,1",
                      "--mode", mode, "-o", out / "n.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "n.png"),
                                  compose(img, tf, np.array([0.9, 0.9, 1.0]), mode=mode))
    # 16-bit PNG: t = v / 65535
    t16 = np.floor(tf * 65535 + 0.5).astype(np.uint16)
    assert cv2.imwrite(str(inp / "t16.png"), t16)
    rc, _, err = run(["compose", inp / "clear.png", inp / "t16.png", "--airlight", "dcp",
                      "--mode", mode, "-o", out / "s.png"], capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_rgb(out / "s.png"), compose(img, t16, "dcp", mode=mode))
    assert _files(out) == ["c.png", "n.png", "s.png"]
