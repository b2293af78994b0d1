"""Floor calibration on synthetic checkerboards rendered through a known camera."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from vpf_gym.config import CameraConfig
from vpf_gym.real.calibration import (
    Board,
    CalibrationError,
    calibrate,
    ground_points,
    register_cli,
    render_board,
)
from vpf_gym.vision.camera import Camera

TRUE = Camera.from_config(CameraConfig(width=640, height=480))
BOARD = Board(7, 5, 0.02)
PROBE = np.array([[0.15, 0.0], [0.25, 0.05], [0.4, -0.1], [0.5, 0.2]])  # [m] ground points


def test_recovers_known_camera_from_one_image() -> None:
    image = render_board(TRUE, BOARD, (0.27, 0.0))
    result = calibrate([image], [(0.27, 0.0)], BOARD)
    assert result.inliers == result.points == 35
    assert result.rms_error < 0.3
    err = np.abs(result.camera.ground_to_image(PROBE) - TRUE.ground_to_image(PROBE)).max()
    assert err < 0.5  # [px] everywhere in the view, also far from the board
    assert result.camera.H == pytest.approx(TRUE.H, abs=1e-3)
    # the paper's pose: the camera 5 cm left of the axis makes the Z limits asymmetric
    assert result.camera.z_limits == pytest.approx(TRUE.z_limits, abs=2e-3)


def test_two_placements_and_rotated_board_agree() -> None:
    rotated = Board(5, 7, 0.02)  # the same board turned by 90 degrees on the floor
    images = [render_board(TRUE, BOARD, (0.22, 0.03)), render_board(TRUE, rotated, (0.33, -0.04))]
    result = calibrate(images, [(0.22, 0.03), (0.33, -0.04)], BOARD)
    assert result.points == 70
    err = np.abs(result.camera.ground_to_image(PROBE) - TRUE.ground_to_image(PROBE)).max()
    assert err < 0.5


def test_half_turn_of_the_detected_order_gives_the_same_ground_points() -> None:
    image = render_board(TRUE, BOARD, (0.27, 0.0))
    from vpf_gym.real.calibration import find_corners

    corners = find_corners(image, BOARD)
    assert corners is not None
    a = ground_points(corners, BOARD, (0.27, 0.0)).reshape(-1, 2)
    b = ground_points(corners[::-1, ::-1], BOARD, (0.27, 0.0)).reshape(-1, 2)[::-1]
    np.testing.assert_allclose(a, b, atol=1e-12)
    # nearest corners are lowest in the image: x grows upwards, y grows leftwards
    flat = corners.reshape(-1, 2)
    assert np.corrcoef(a[:, 0], flat[:, 1])[0, 1] < -0.9
    assert np.corrcoef(a[:, 1], flat[:, 0])[0, 1] < -0.9


def test_wrong_centre_fails_loudly_and_no_board_is_an_error() -> None:
    blank = np.full((480, 640, 3), 200, np.uint8)
    with pytest.raises(CalibrationError, match="no 7x5 checkerboard"):
        calibrate([blank], [(0.27, 0.0)], BOARD)
    with pytest.raises(ValueError, match="cols != rows"):
        Board(5, 5, 0.02)
    with pytest.raises(ValueError, match="one board centre per image"):
        calibrate([blank], [], BOARD)


def test_cli_writes_a_file_the_camera_model_loads(tmp_path) -> None:  # type: ignore[no-untyped-def]
    image = render_board(TRUE, BOARD, (0.27, 0.0))
    png = tmp_path / "board.png"
    cv2.imwrite(str(png), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers())
    out = tmp_path / "cam.yaml"
    args = parser.parse_args(
        [
            "calibrate",
            str(png),
            "--pattern",
            "7x5",
            "--square",
            "0.02",
            "--centre",
            "0.27,0",
            "--size",
            "128x96",
            "--out",
            str(out),
        ]
    )
    assert args.func(args) == 0
    cam = Camera.load(out)
    assert (cam.width, cam.height) == (128, 96)
    ref = Camera.from_config()
    assert cam.H == pytest.approx(ref.H, abs=1e-3)
    err = np.abs(cam.ground_to_image(PROBE) - ref.ground_to_image(PROBE)).max()
    assert err < 0.2
