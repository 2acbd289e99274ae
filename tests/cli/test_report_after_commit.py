"""Every single-call command prints the lines that report its outputs ("wrote X", ``--json``
records) only once those outputs are committed (fogsim.cli.common.report_after_commit), so a
reader that closes stdout early (``fogsim compose ... | head -1``) gets exit status 141 with the
outputs in place instead of rolling them back."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from fogsim.cli.main import main
from fogsim.io.pointcloud import write_points


class _ClosedPipe(io.StringIO):
    def write(self, s):  # what `| head -1` does once head has gone
        raise BrokenPipeError(32, "Broken pipe")


class _Snapshot(io.StringIO):
    """stdout that records, for each line printed, which of ``paths`` existed at that moment."""

    def __init__(self, paths):
        super().__init__()
        self.paths, self.seen = paths, []

    def write(self, s):
        if s.strip():
            self.seen.append(tuple(p.exists() for p in self.paths))
        return len(s)


def _rgb(path, w=16, h=8):
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(path)
    return path


def _compose(tmp):
    t = tmp / "t.npy"
    np.save(t, np.full((8, 16), 0.5, np.float32))
    out = tmp / "f.png"
    return ["compose", str(_rgb(tmp / "c.png")), str(t), "-o", str(out)], [out]


def _capture(tmp):
    lin = tmp / "lin.npy"
    np.save(lin, np.full((8, 16, 3), 0.2, np.float32))
    out = tmp / "cap.png"
    return ["capture", str(lin), "-o", str(out), "--raw", str(tmp / "raw.npy"), "--json"], \
        [out, tmp / "raw.npy"]


def _lidar(tmp):
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-30, 30, (500, 3)), rng.uniform(0, 1, 500)]).astype(np.float32)
    src = write_points(tmp / "in.bin", pts)
    out = tmp / "out.bin"
    return ["lidar", str(src), "--mor", "50", "--sensor", "hdl64", "--seed", "1", "-o", str(out),
            "--labels", str(tmp / "l.npy")], [out, tmp / "l.npy"]


def _lidar_json(tmp):
    argv, outs = _lidar(tmp)
    return [*argv, "--json"], outs


def _estimate(tmp):
    z = np.tile(np.linspace(10, 120, 64, dtype=np.float32), (32, 1))
    np.save(tmp / "z.npy", z)
    clear = np.random.default_rng(2).uniform(0.1, 0.6, (32, 64, 3))
    t = np.exp(-0.02 * z)[..., None]
    foggy = clear * t + 0.8 * (1 - t)
    Image.fromarray(np.uint8(np.round(clear * 255))).save(tmp / "clear.png")
    Image.fromarray(np.uint8(np.round(foggy * 255))).save(tmp / "foggy.png")
    rep = tmp / "rep.json"
    return ["estimate", str(tmp / "foggy.png"), "--depth", str(tmp / "z.npy"), "--intrinsics",
            "40,40,31.5,15.5", "--clear", str(tmp / "clear.png"), "--ci", "none", "--no-fade",
            "--json", str(rep)], [rep]


def _splat(tmp):
    out = tmp / "o"
    return ["splat", "--procedural", "1", "--size", "24x12", "--frames", "1", "--mor", "80",
            "--no-gif", "--no-progress", "-o", str(out)], [out / "manifest.jsonl"]


COMMANDS = {"compose": _compose, "capture": _capture, "lidar": _lidar, "lidar --json": _lidar_json,
            "estimate": _estimate, "splat": _splat}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_outputs_survive_a_reader_that_closed_stdout(tmp_path, monkeypatch, name):
    argv, outs = COMMANDS[name](tmp_path)
    monkeypatch.setattr("sys.stdout", _ClosedPipe())
    assert main(argv) == 141
    assert all(p.exists() for p in outs), [p for p in outs if not p.exists()]


@pytest.mark.parametrize("name", list(COMMANDS))
def test_report_lines_follow_the_commit(tmp_path, monkeypatch, name):
    argv, outs = COMMANDS[name](tmp_path)
    snap = _Snapshot(outs)
    monkeypatch.setattr("sys.stdout", snap)
    assert main(argv) == 0
    assert snap.seen, "the command reported nothing on stdout"
    assert all(all(s) for s in snap.seen), snap.seen


def test_lidar_power_plot_reported_after_it_exists(tmp_path, monkeypatch):
    plot = tmp_path / "power.png"
    monkeypatch.setattr("sys.stdout", _ClosedPipe())
    assert main(["lidar-power", "--mor", "50", "--sensor", "hdl64", "--plot", str(plot)]) == 141
    assert plot.stat().st_size > 1000
