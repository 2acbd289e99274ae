"""NanoVDB (.nvdb) fog fields through NVIDIA Warp (fogsim.io.vdb, the ``vdb`` extra).

Warp compiles its two kernels on the first use (a few seconds, then cached in ~/.cache/warp)."""

from __future__ import annotations

import builtins

import numpy as np
import pytest

from fogsim.errors import FogsimDependencyError, FogsimInputError
from fogsim.physics import Fog
from fogsim.physics.field import FogField

wp = pytest.importorskip("warp")

from fogsim.io.vdb import read_nanovdb_field, write_nanovdb_field

FOG = Fog.from_mor(80.0)


@pytest.fixture(scope="module")
def field() -> FogField:
    rng = np.random.default_rng(3)
    dens = rng.random((6, 11, 13)).astype(np.float32) * 2.0  # no side a multiple of Warp's 8^3 leaves
    return FogField(FOG, dens, (-20.0, -7.5, 0.0), (45.0, 14.5, 12.0), kind="banks")


def _rays(f: FogField):
    rng = np.random.default_rng(1)
    o = np.stack([rng.uniform(-25, -21, 16), rng.uniform(-5, 12, 16), rng.uniform(0.5, 11, 16)], axis=1)
    u = rng.normal(size=(16, 3)) * np.array([0.2, 1, 0.3]) + np.array([1.0, 0, 0])
    return o, u / np.linalg.norm(u, axis=1, keepdims=True), np.full(16, 90.0)


@pytest.mark.parametrize("codec", ["zip", "none"])
def test_round_trip_through_a_warp_written_file(field, tmp_path, codec):
    path = write_nanovdb_field(field, tmp_path / "fog.nvdb", codec=codec)
    back = read_nanovdb_field(path, FOG)
    assert back.shape == field.shape and back.kind == "vdb"
    np.testing.assert_allclose(back.bounds_min_m, field.bounds_min_m, atol=1e-9)
    np.testing.assert_allclose(back.bounds_max_m, field.bounds_max_m, atol=1e-9)
    np.testing.assert_array_equal(back.density, field.density)
    o, u, d = _rays(field)
    tau = field.optical_depth_along(o, u, d)
    assert tau.min() > 0.1
    np.testing.assert_allclose(back.optical_depth_along(o, u, d), tau, rtol=1e-9)
    # Warp reads the same file: a grid named density, active exactly over the field's voxels
    vol = wp.Volume.load_from_nvdb(path.read_bytes(), device="cpu")
    info = vol.get_grid_info()
    assert info.name == "density" and info.type_str == "float"
    np.testing.assert_allclose(vol.get_voxel_size(), field.voxel_size_m, rtol=1e-6)


def test_y_up_file_maps_to_z_up(tmp_path):
    # a file written Y-up by another tool: its (X, Y, Z) world, density rising with Y (up) and
    # a dense spot at high Z; Warp's own writer (unnamed grid, 8^3-multiple sides, unit voxels)
    arr = np.zeros((8, 16, 24), np.float32)  # Warp's numpy layout [i, j, k] = [x, y, z]
    arr += np.linspace(0.0, 1.5, 16, dtype=np.float32)[None, :, None]
    arr[2, 3, 20] = 9.0
    vol = wp.Volume.load_from_numpy(arr, min_world=(0.5, 0.5, 0.5), voxel_size=1.0, bg_value=0.0, device="cpu")
    path = tmp_path / "yup.nvdb"
    vol.save_to_nvdb(str(path))
    f = read_nanovdb_field(path, FOG, grid="", up_axis="y", scale_m=0.5)
    # file X [0, 8], Y [0, 16], Z [0, 24] units -> fogsim x [0, 4], y [-12, 0], z [0, 8] m
    np.testing.assert_allclose(f.bounds_min_m, (0.0, -12.0, 0.0))
    np.testing.assert_allclose(f.bounds_max_m, (4.0, 0.0, 8.0))
    assert f.shape == (16, 24, 8)  # (nz, ny, nx) = (file Y, file Z, file X)
    # up is up: the density rises with fogsim z
    col = f.density_at(np.stack([np.full(8, 1.0), np.full(8, -6.0), np.linspace(0.5, 7.5, 8)], axis=1))
    assert np.all(np.diff(col) > 0)
    # the spot at file voxel (2, 3, 20) (centre (2.5, 3.5, 20.5) units) is at fogsim
    # (x, -z, y) * 0.5 m = (1.25, -10.25, 1.75) m
    assert f.density_at([1.25, -10.25, 1.75]) == pytest.approx(9.0)
    assert f.density_at([1.25, 10.25, 1.75]) == 0.0  # outside: the mirror image is not it
    k, j, i = np.unravel_index(np.argmax(f.density), f.shape)
    assert (i, j, k) == (2, 24 - 1 - 20, 3)
    # the writer inverts the mapping
    out = write_nanovdb_field(f, tmp_path / "again.nvdb", up_axis="y", scale_m=0.5)
    g = read_nanovdb_field(out, FOG, up_axis="y", scale_m=0.5)
    np.testing.assert_array_equal(g.density, f.density)
    np.testing.assert_allclose(g.bounds_min_m, f.bounds_min_m, atol=1e-9)
    raw = read_nanovdb_field(out, FOG)  # read Z-up: the file's own axes
    np.testing.assert_array_equal(raw.density, np.ascontiguousarray(arr.transpose(2, 1, 0)))


def test_missing_grid_names_the_grids_present(field, tmp_path):
    path = write_nanovdb_field(field, tmp_path / "smoke.nvdb", grid="smoke")
    with pytest.raises(FogsimInputError, match=r"smoke\.nvdb: no grid named 'density'; the file has 'smoke' \(float\)"):
        read_nanovdb_field(path, FOG)
    assert read_nanovdb_field(path, FOG, grid="smoke").shape == field.shape


def test_truncated_and_foreign_files_are_one_line_errors(field, tmp_path):
    good = write_nanovdb_field(field, tmp_path / "good.nvdb", codec="none").read_bytes()
    for name, data in [("cut.nvdb", good[: len(good) // 2]), ("head.nvdb", good[:100]),
                       ("zcut.nvdb", write_nanovdb_field(field, tmp_path / "z.nvdb").read_bytes()[:-500]),
                       ("text.nvdb", b"not a grid at all\n" * 10), ("empty.nvdb", b"")]:
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(FogsimInputError) as exc:
            read_nanovdb_field(p, FOG)
        assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)
    with pytest.raises(FogsimInputError, match="no such file"):
        read_nanovdb_field(tmp_path / "nope.nvdb", FOG)


def test_limits_and_options(field, tmp_path):
    path = write_nanovdb_field(field, tmp_path / "f.nvdb")
    with pytest.raises(FogsimInputError, match="max_voxels"):
        read_nanovdb_field(path, FOG, max_voxels=100)
    with pytest.raises(FogsimInputError, match="up_axis"):
        read_nanovdb_field(path, FOG, up_axis="x")
    with pytest.raises(FogsimInputError, match="scale_m"):
        read_nanovdb_field(path, FOG, scale_m=0)


def test_rotated_transform_is_refused(tmp_path):
    tiles = wp.array(np.zeros((1, 3), np.int32), dtype=wp.int32, device="cpu")
    c, s = np.cos(0.3), np.sin(0.3)
    vol = wp.Volume.allocate_by_tiles(tiles, bg_value=0.0, transform=[[c, -s, 0], [s, c, 0], [0, 0, 1]],
                                      device="cpu")
    path = tmp_path / "rot.nvdb"
    vol.save_to_nvdb(str(path))
    with pytest.raises(FogsimInputError, match="rotated or sheared"):
        read_nanovdb_field(path, FOG, grid="")


def test_spec_loads_and_the_record_rebuilds(field, tmp_path):
    from fogsim.physics.field_spec import field_from_spec, parse_field_spec
    from fogsim.physics.medium import medium_from_dict

    path = write_nanovdb_field(field, tmp_path / "fog.nvdb", grid="smoke", up_axis="y", scale_m=0.01)
    spec = f"{path}:grid=smoke,up=y,scale_m=0.01"
    assert parse_field_spec(spec) == ("nvdb", {"path": str(path), "grid": "smoke", "up_axis": "y",
                                               "scale_m": 0.01})
    f = field_from_spec(spec, FOG)
    np.testing.assert_array_equal(f.density, field.density)
    np.testing.assert_allclose(f.bounds_max_m, field.bounds_max_m, atol=1e-9)
    rec = f.stated()
    assert rec["spec"] == spec
    again = medium_from_dict(rec)
    assert again.digest() == f.digest() and again.bounds_min_m == f.bounds_min_m
    with pytest.raises(FogsimInputError, match="unknown option 'grids'"):
        parse_field_spec(f"{path}:grids=smoke")
    with pytest.raises(FogsimInputError, match="no such file"):
        field_from_spec(str(tmp_path / "missing.nvdb"), FOG)


def test_missing_warp_is_a_dependency_error(monkeypatch, tmp_path):
    real = builtins.__import__

    def no_warp(name, *args, **kw):
        if name == "warp" or name.startswith("warp."):
            raise ImportError("No module named 'warp'")
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_warp)
    with pytest.raises(FogsimDependencyError, match=r"pip install 'fogsim\[vdb\]'"):
        read_nanovdb_field(tmp_path / "any.nvdb", FOG)
