import pytest

from fogsim.scene import CameraPose, generate_street_scene


@pytest.fixture(scope="session")
def built():
    """A small procedural street's splats (256 x 128 build view, every 2nd pixel)."""
    from fogsim.splat.build import splats_from_scene

    return splats_from_scene(generate_street_scene(0), width=256, height=128, stride=2)


def off_pose(p: CameraPose) -> CameraPose:
    """The build view moved 1 m ahead and 0.3 m left and turned 0.03 rad."""
    x, y, z = p.position_m
    return CameraPose((x + 1.0, y + 0.3, z), p.yaw_rad + 0.03, p.pitch_rad, p.roll_rad)
