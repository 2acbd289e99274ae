"""``fogsim lidar --json``: a machine-readable record of the run (the fog as stated, with a
field's spec, seed and digest; the sensor, mode, seed and counts), and the one JSON cleaner
every command's records go through."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from fogsim.cli.main import main
from fogsim.datasets.manifest import json_safe
from fogsim.io.pointcloud import read_points
from fogsim.physics import Fog
from fogsim.physics.field_spec import field_from_spec


@pytest.fixture
def scan(tmp_path):
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-40, 40, (1500, 2)), rng.uniform(-1.7, 2, 1500),
                           rng.uniform(0, 1, 1500)]).astype(np.float32)
    pts.tofile(tmp_path / "s.bin")
    return tmp_path


def _record(argv, capsys) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    assert rc == 0, out.err
    lines = out.out.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0], parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_record_of_a_field_run_rebuilds_its_fog(scan, capsys):
    from fogsim.physics.medium import medium_from_dict

    rec = _record(["lidar", scan / "s.bin", "--mor", "60", "--fog-field", "banks:coverage=0.5",
                   "--fog-seed", "3", "-o", scan / "f.bin", "--json"], capsys)
    assert rec["fog"]["type"] == "FogFieldSpec" and rec["fog"]["spec"] == "banks:coverage=0.5"
    assert rec["fog"]["seed"] == 3
    rebuilt = medium_from_dict(rec["fog"])  # the record is enough to make the same fog again
    assert rebuilt.digest() == field_from_spec("banks:coverage=0.5", Fog.from_mor(60.0), 3).digest()
    assert rec["sensor_position_m"] == [0.0, 0.0, 1.73] and rec["mode"] == "physical"
    assert sum(rec["counts"].values()) == rec["points_in"] == 1500
    out = read_points(scan / "f.bin")
    assert rec["points_out"] == out.points.shape[0] == 1500 - rec["counts"]["lost"]
    assert rec["model"]["alpha_per_m"] is None  # NaN (no one extinction) is written as null


def test_record_of_a_homogeneous_run(scan, capsys):
    rec = _record(["lidar", scan / "s.bin", "--mor", "60", "--mode", "reference", "--no-noise",
                   "-o", scan / "r.bin", "--json"], capsys)
    assert rec["fog"] == {"type": "Fog", "mor_m": 60.0} and rec["seed"] is None
    assert rec["sensor_position_m"] is None and rec["model"]["config"].startswith("hahner_2021")
    assert rec["model"]["alpha_per_m"] == pytest.approx(math.log(20) / 60.0)


def test_without_json_the_summary_line(scan, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["lidar", str(scan / "s.bin"), "--mor", "60", "-o", str(scan / "p.bin")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{scan / 'p.bin'}: ") and "fog return" in out


class _TensorLike:
    """What a torch tensor offers the cleaner: tolist()."""

    def __init__(self, values):
        self._v = values

    def tolist(self):
        return self._v


def test_json_safe_cleans_every_kind_of_value():
    rec = json_safe({1: np.float32(0.5), "b": np.bool_(True), "n": float("nan"), "i": -math.inf,
                     "a": np.array([[1, 2]], np.int64), "t": (np.int16(3), "s"),
                     "x": _TensorLike([1.0, float("nan")]), "z": np.float64(2.0)})
    assert rec == {"1": 0.5, "b": True, "n": None, "i": None, "a": [[1, 2]], "t": [3, "s"],
                   "x": [1.0, None], "z": 2.0}
    json.dumps(rec, allow_nan=False)
    assert type(rec["b"]) is bool and type(rec["a"][0][0]) is int
