"""The per-preset tables of docs/lidar_sensors.md ("Waveform-model fields per preset"), generated
from ``fogsim.lidar.SENSOR_PRESETS`` so that the page says what the presets hold.

Run: python scripts/lidar_sensor_tables.py            # print the section
     python scripts/lidar_sensor_tables.py --write    # replace it in docs/lidar_sensors.md
``tests/lidar/test_sensor_tables_doc.py`` fails when the page and the presets disagree.
"""

from __future__ import annotations

import argparse
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "lidar_sensors.md"
HEADER = "## Waveform-model fields per preset"
#: the rows of each table, in order: (field, how its value is shown)
FIELDS = ("revision", "wavelength_nm", "tau_h_s", "detection_reflectivity", "detection_range_m",
          "detection_probability", "detection_ambient", "accuracy_snr", "beam_divergence_rad",
          "receiver_fov_rad", "tx_rx_baseline_m", "receiver_aperture_m", "exit_aperture_m",
          "return_modes", "intensity_kind", "auto_power")


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _value(preset, name: str) -> str:
    v = getattr(preset, name)
    if name == "wavelength_nm":
        return f"{v:g} nm"
    if name == "tau_h_s":
        return f"{v * 1e9:g} ns"
    if name == "detection_range_m":
        return f"{v:g} m"
    if name in ("beam_divergence_rad", "receiver_fov_rad"):
        return f"{v * 1e3:.2f} mrad"
    if name == "tx_rx_baseline_m":
        return f"{v * 100:g} cm"
    if name == "exit_aperture_m":
        return f"{v * 1e3:g} mm"
    if name == "receiver_aperture_m":
        return f"{v * 1e3:g} mm" if v > 0 else "= exit aperture"
    if name == "accuracy_snr":
        return ", ".join(f"SNR {snr:g}: {acc * 100:g} cm" for snr, acc in v)
    if name == "return_modes":
        return ", ".join(v)
    return _cell(v)


def section() -> str:
    """The generated section, from its header to the end of the page."""
    from fogsim.lidar import SENSOR_PRESETS, ReceiverGeometry

    out = [HEADER, "",
           "Generated from `SENSOR_PRESETS` by `python scripts/lidar_sensor_tables.py --write`"
           " (`tests/lidar/test_sensor_tables_doc.py` fails when they disagree). \"unknown: yes\"",
           "means the field is in `preset.unknown`.", ""]
    for key, p in SENSOR_PRESETS.items():
        overlap = ReceiverGeometry.of(p).full_overlap_m
        out += [f"### `{key}` — {p.model}", "",
                f"Dataset: {p.dataset}. Model full-overlap range (`ReceiverGeometry.full_overlap_m`, "
                f"from the baseline, fields of view and apertures): {overlap:.1f} m.", "",
                "| field | value | unknown | source |", "|---|---|---|---|"]
        for name in FIELDS:
            unknown = "yes" if name in p.unknown else ""
            out.append(f"| {name} | {_value(p, name)} | {unknown} | {_cell(p.sources.get(name, ''))} |")
        out.append("")
    return "\n".join(out)


def documented() -> str:
    """The section as docs/lidar_sensors.md has it."""
    text = DOC.read_text(encoding="utf-8")
    at = text.index(HEADER)
    return text[at:].rstrip("\n") + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"replace the section in {DOC.name}")
    args = ap.parse_args()
    new = section().rstrip("\n") + "\n"
    if not args.write:
        print(new, end="")
        return
    text = DOC.read_text(encoding="utf-8")
    DOC.write_text(text[:text.index(HEADER)] + new, encoding="utf-8")
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
