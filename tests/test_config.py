import math

import pytest

from vpf_gym.config import CameraConfig, RandomizationConfig, RobotConfig, TaskConfig


def test_defaults_are_the_papers_platform():
    cam = CameraConfig()
    assert (cam.x, cam.y, cam.z, cam.tilt) == (0.05, 0.05, 0.2, math.pi / 4)
    assert (cam.width, cam.height) == (128, 96)
    assert TaskConfig().dt == 0.2
    assert RobotConfig().control_rate >= 100


def test_unknown_key_names_the_key_and_the_allowed_ones():
    with pytest.raises(TypeError, match=r"unknown RobotConfig key\(s\) \['mas'\].*mass"):
        RobotConfig.from_dict({"mas": 1.0})


@pytest.mark.parametrize(
    ("cls", "field", "value", "pattern"),
    [
        (TaskConfig, "speed", -0.1, r"TaskConfig.speed must be in \[0.0, 10.0\] m/s, got -0.1"),
        (RobotConfig, "mass", 0.0, r"RobotConfig.mass must be in \(0.0, 100.0\] kg"),
        (RobotConfig, "control_rate", 50.0, r"control_rate must be in \[100.0"),
        (CameraConfig, "tilt", 2.0, r"CameraConfig.tilt"),
        (RandomizationConfig, "blur", float("nan"), r"RandomizationConfig.blur"),
    ],
)
def test_out_of_range_values_raise_naming_field_and_range(cls, field, value, pattern):
    with pytest.raises(ValueError, match=pattern):
        cls(**{field: value})


def test_non_numbers_and_cross_field_checks():
    with pytest.raises(TypeError, match="must be a number"):
        TaskConfig(speed="fast")
    with pytest.raises(ValueError, match="wheel_speed_limit must be <= motor_no_load_speed"):
        RobotConfig(wheel_speed_limit=20.0)
    with pytest.raises(ValueError, match="top image row must look below the true horizon"):
        CameraConfig(tilt=0.3)


def test_replace_and_coerce_validate():
    task = TaskConfig().replace(speed=0.2)
    assert task.speed == 0.2
    with pytest.raises(TypeError, match="unknown TaskConfig key"):
        TaskConfig().replace(sped=0.2)
    assert RobotConfig.coerce({"mass": 1.5}).mass == 1.5
    with pytest.raises(TypeError, match="expected RobotConfig"):
        RobotConfig.coerce(3)
