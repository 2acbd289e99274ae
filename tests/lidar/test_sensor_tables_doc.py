"""docs/lidar_sensors.md's per-preset tables are what SENSOR_PRESETS holds: they were written once
and went stale when the Velodyne presets took the 4 ns pulse and the fitted receiver geometry
(20 ns, 7.4 mrad, 5 cm and a full overlap of 19 m on the page; 4 ns, 10.5 mrad, 3 cm, 4.8 m in
the code). Regenerate with ``python scripts/lidar_sensor_tables.py --write``."""

from __future__ import annotations

from tests.conftest import load_script


def _script():
    return load_script("lidar_sensor_tables")


def test_the_page_shows_the_presets():
    mod = _script()
    assert mod.documented() == mod.section().rstrip("\n") + "\n", (
        "docs/lidar_sensors.md and SENSOR_PRESETS disagree: run python scripts/lidar_sensor_tables.py --write")


def test_the_tables_carry_the_values_that_drifted():
    from fogsim.lidar import SENSOR_PRESETS

    text = _script().section()
    hdl64 = text[text.index("### `hdl64` "):text.index("### `hdl64-s3d`")]
    assert "| tau_h_s | 4 ns |" in hdl64 and "| receiver_fov_rad | 10.50 mrad |" in hdl64
    assert "| tx_rx_baseline_m | 3 cm |" in hdl64 and "| receiver_aperture_m | 30 mm |" in hdl64
    assert "full-overlap range" in hdl64 and ": 4.8 m." in hdl64
    assert text.count("### `") == len(SENSOR_PRESETS)
