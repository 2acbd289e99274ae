"""A rendered camera JSON read back by the Cityscapes reader (a conventions audit)."""

from __future__ import annotations

import pytest


def test_a_rendered_camera_json_reads_back_its_pitch(tmp_path):
    # camera_json wrote fogsim's pitch (positive up) where camera_mount reads Cityscapes' sign
    # (positive down): a rendered camera pitched up read back pitched down
    import json

    from fogsim.camera import Intrinsics
    from fogsim.datasets.cityscapes import camera_mount
    from fogsim.render.render import camera_json
    from fogsim.scene import CameraPose

    pose = CameraPose(position_m=(0.0, -1.75, 1.5), pitch_rad=0.05)
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(camera_json(Intrinsics(20, 18, 15.5, 11.5), pose, 32, 24)))
    mount = camera_mount(p)
    assert mount["camera_pitch_rad"] == pytest.approx(0.05) and mount["camera_height_m"] == pytest.approx(1.5)
