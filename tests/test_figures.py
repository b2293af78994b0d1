"""The redrawn figures and the video (issue 24): what each panel shows, in which unit,
titles inside the figure, coinciding curves said, dodged error bars, H.264 and GIF."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.latency import plot_latency
from vpf_gym.experiments.paper import coinciding_seeds, speed_figure
from vpf_gym.experiments.plotting import episode_figure
from vpf_gym.paths import make_path


@pytest.fixture(scope="module")
def pid_run():
    env = gym.make("VisualPathFollow-v1", path="s_curve", obs_type="features")
    trace = run_episode(env, make_agent("pid", env), seed=0, max_steps=60)
    yield trace, env.unwrapped.path, env.unwrapped.camera.H
    env.close()


def test_the_control_panel_shows_the_commands_on_axes_of_their_units(pid_run):
    trace, path, H = pid_run
    fig = episode_figure(trace, path, horizon=H)
    act, v_axis = fig.axes[2], fig.axes[5]  # panels first, then the twins
    omega = act.get_lines()[0]
    np.testing.assert_array_equal(omega.get_ydata(), trace["omega_cmd"])
    assert "commanded" in omega.get_label() and "[rad/s]" in act.get_ylabel()
    v = v_axis.get_lines()[0]
    np.testing.assert_array_equal(v.get_ydata(), trace["v_cmd"])
    assert v_axis.get_ylabel() == "v [m/s]"
    # the measured odometry (a 1 degree encoder staircase) is faint, behind
    measured = act.get_lines()[1]
    np.testing.assert_array_equal(measured.get_ydata(), trace["omega"])
    assert measured.get_alpha() < 0.5
    # the commands chatter less than the odometry they are drawn over
    assert np.abs(np.diff(trace["omega_cmd"])).sum() < np.abs(np.diff(trace["omega"])).sum()


def test_the_state_panel_has_one_unit_per_axis_and_says_simulated_time(pid_run):
    trace, path, H = pid_run
    fig = episode_figure(trace, path, horizon=H)
    state, theta = fig.axes[1], fig.axes[4]
    assert state.get_ylabel() == "Z [m]" and theta.get_ylabel() == r"$\theta_r$ [rad]"
    np.testing.assert_array_equal(state.get_lines()[0].get_ydata(), trace["Z"])
    np.testing.assert_array_equal(theta.get_lines()[0].get_ydata(), trace["theta_r"])
    assert all(fig.axes[i].get_xlabel() == "simulated time [s]" for i in (1, 2, 3))
    robot = episode_figure(trace, None, horizon=H, time_label="wall-clock time [s]")
    assert robot.axes[1].get_xlabel() == "wall-clock time [s]"


def _runs(nc_equals_fc: bool) -> list[dict]:
    """Synthetic paper-experiment runs: NC, SC, FC over 3 seeds on a line."""
    t = np.arange(0.0, 10.0, 0.2)
    runs = []
    for seed in range(3):
        for agent in ("NC", "SC", "FC"):
            wiggle = 0.01 * np.sin(t + seed) * (2.0 if agent == "SC" else 1.0)
            if agent == "FC" and not (nc_equals_fc and seed != 2):
                wiggle = wiggle + 1e-3  # FC differs from NC in this seed
            trace = {
                "time": t,
                "x": 0.1 * t,
                "y": wiggle,
                "Z": wiggle,
                "theta_r": wiggle,
                "omega": wiggle,
            }
            runs.append(
                {
                    "agent": agent,
                    "speed": 0.1,
                    "reference": "zero",
                    "seed": seed,
                    "completed": True,
                    "Z_IAE": float(np.abs(wiggle).sum()),
                    "trace": trace,
                }
            )
    return runs


def test_coinciding_seeds_are_exactly_the_identical_runs():
    assert coinciding_seeds(_runs(True), 0.1, "zero", "NC", "FC") == [0, 1]
    assert coinciding_seeds(_runs(False), 0.1, "zero", "NC", "FC") == []
    assert coinciding_seeds(_runs(True), 0.2, "zero", "NC", "FC") == []  # no such speed


def _legend_text(ax) -> str:
    return " ".join(t.get_text() for t in ax.get_legend().get_texts())


def test_the_paper_figure_says_when_nc_and_fc_coincide_and_keeps_its_title_inside():
    path = make_path("line")
    fig = speed_figure(_runs(True), 0.1, "zero", path)
    assert "identical to NC in 2 of 3 seeds" in _legend_text(fig.axes[0])
    runs = [r for r in _runs(True) if r["seed"] != 2]
    every = speed_figure(runs, 0.1, "zero", path)
    assert "identical to NC in every seed" in _legend_text(every.axes[0])
    assert "(= NC)" in _legend_text(every.axes[1])
    assert "identical" not in _legend_text(speed_figure(_runs(False), 0.1, "zero", path).axes[0])
    every.draw_without_rendering()
    box, title = every.bbox, every._suptitle.get_window_extent()
    assert box.x0 <= title.x0 and title.x1 <= box.x1, (title, box)  # not cut at the edge
    assert all(ax.get_xlabel() == "simulated time [s]" for ax in every.axes[1:])


def test_latency_error_bars_are_dodged_apart(tmp_path, monkeypatch):
    summary = [
        {"agent": a, "speed": 0.1, "delay": d, "completion_rate": 1.0, "completion_ci": (0.72, 1.0)}
        for a in ("nc", "sc", "fc", "pid", "pure_pursuit")
        for d in (0.0, 0.1, 0.2)
    ]
    figures = []
    monkeypatch.setattr(
        "matplotlib.figure.Figure.savefig", lambda fig, *a, **k: figures.append(fig)
    )
    plot_latency(summary, ["nc", "sc", "fc", "pid", "pure_pursuit"], [0.1], str(tmp_path / "l.png"))
    (fig,) = figures
    xs = sorted(
        x for line in fig.axes[0].get_lines() if line.get_marker() == "o" for x in line.get_xdata()
    )
    assert len(xs) == 15
    gaps = np.diff(xs)
    assert gaps.min() >= 0.015, gaps  # bars at least 15 ms apart on a 0.1 s grid
    assert max(xs) - min(xs) < 0.2 + 0.1  # and each group stays around its delay


@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_video_is_h264_or_a_gif(tmp_path, ext):
    video = tmp_path / f"run.{ext}"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "vpf_gym.cli",
            "run",
            "--agent",
            "pid",
            "--path",
            "line",
            "--obs",
            "features",
            "--max-steps",
            "3",
            "--video",
            str(video),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 1, result.stderr  # 1: stopped by --max-steps
    assert f"wrote {video} (4 frames at 5 fps)" in result.stdout
    if ext == "mp4":
        import imageio_ffmpeg

        probe = subprocess.run(
            [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(video)],
            capture_output=True,
            text=True,
        )
        stream = next(line for line in probe.stderr.splitlines() if "Video:" in line)
        assert "h264" in stream and "yuv420p" in stream, stream
    else:
        from PIL import Image

        with Image.open(video) as gif:
            assert gif.n_frames == 4 and gif.info["duration"] == 200  # [ms]: Ts
