"""Expected mistakes on the robot path of ``vpf-gym``, through the real entry point in a
subprocess: each prints one line ``vpf-gym: error: ...`` and exits 2 (issue 22)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest


def vpf_gym(*args: str, stdin: str | None = None, cwd: Path | None = None):
    """The installed ``vpf-gym`` script (``python -m vpf_gym.cli`` if it is not on disk)."""
    script = Path(sys.executable).with_name("vpf-gym")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "vpf_gym.cli"]
    return subprocess.run(
        [*cmd, *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        input=stdin,
        stdin=subprocess.DEVNULL if stdin is None else None,
    )


def one_line_error(result: subprocess.CompletedProcess, *phrases: str) -> str:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) >= 1 and lines[-1].startswith("vpf-gym: error: "), result.stderr
    assert sum(line.startswith("vpf-gym: error: ") for line in lines) == 1, result.stderr
    for phrase in phrases:
        assert phrase in lines[-1], lines[-1]
    return lines[-1]


RUN = ["run", "--agent", "pid", "--obs", "features", "--path", "line", "--max-steps", "3"]


def test_a_silent_ev3_port_is_an_error_at_open(tmp_path: Path) -> None:
    # a pty nobody answers on: used to run one step and exit 1 with "see the CSV"
    master, slave = os.openpty()
    try:
        result = vpf_gym(*RUN, "--link", f"ev3:{os.ttyname(slave)}", "--out", str(tmp_path))
    finally:
        os.close(master)
        os.close(slave)
    one_line_error(result, "no EV3 brick answers", "paired")
    assert not list(tmp_path.iterdir())  # no run, no CSV


def test_a_malformed_yaml_calibration(tmp_path: Path) -> None:
    bad = tmp_path / "cal.yaml"
    bad.write_text("%YAML:1.0\nhomography: [1, 2\n  width: ]]\n", encoding="utf-8")
    result = vpf_gym(*RUN, "--link", "sim", "--calibration", str(bad), "--out", str(tmp_path))
    one_line_error(result, "cal.yaml", "not a valid calibration YAML")


def test_calibrate_into_a_missing_folder_fails_before_the_fit(tmp_path: Path) -> None:
    out = tmp_path / "missing" / "cal.yaml"
    image = tmp_path / "board.png"
    cv2.imwrite(str(image), np.zeros((96, 128, 3), np.uint8))
    result = vpf_gym("calibrate", str(image), "--centre", "0.25,0", "--out", str(out))
    one_line_error(result, "does not exist", "create it first")


@pytest.fixture
def black_video(tmp_path: Path) -> Path:
    """A camera that never sees the path: 20 black frames."""
    path = tmp_path / "black.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (128, 96))
    for _ in range(20):
        writer.write(np.zeros((96, 128, 3), np.uint8))
    writer.release()
    return path


def test_the_operator_prompt_without_stdin(black_video: Path, tmp_path: Path) -> None:
    # a camera other than "sim" asks the operator to place the robot; stdin is closed
    result = vpf_gym(*RUN, "--link", "sim", "--camera", str(black_video), "--out", str(tmp_path))
    one_line_error(result, "stdin is closed")


def test_the_camera_does_not_see_the_path_after_the_reset(
    black_video: Path, tmp_path: Path
) -> None:
    args = [*RUN, "--link", "sim", "--camera", str(black_video), "--out", str(tmp_path)]
    result = vpf_gym(*args, stdin="\n")
    one_line_error(result, "the path is not visible after the reset routine")


def test_a_real_run_ends_with_a_health_line_and_health_columns(tmp_path: Path) -> None:
    result = vpf_gym(*RUN, "--link", "sim", "--source", "sim", "--out", str(tmp_path))
    assert result.returncode in (0, 1), result.stderr
    (line,) = [x for x in result.stdout.splitlines() if x.startswith("robot: ")]
    assert line.startswith("robot: 3 steps, ") and "overruns" in line and "rtt median" in line
    (csv_file,) = tmp_path.glob("*.csv")
    header = csv_file.read_text(encoding="utf-8").splitlines()[0].split(",")
    for column in ("fault [0 none/1 link/2 camera/3 overrun]", "rtt [ms]", "odometry_age [ms]"):
        assert column in header, header
