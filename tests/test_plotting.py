"""The episode figure of ``vpf-gym run``: what it draws, where its legends sit, its ticks."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.plotting import episode_figure, format_table, plot_episode


@pytest.fixture(scope="module")
def completed_run():
    """PID on the straight line from ground truth: completes in about 150 steps."""
    env = gym.make("VisualPathFollow-v1", path="line", obs_type="features")
    trace = run_episode(env, make_agent("pid", env), seed=0)
    assert trace.success
    yield trace, env.unwrapped.path, env.unwrapped.camera.H
    env.close()


def _line(ax, prefix):
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith(prefix)]
    assert len(lines) == 1, [ln.get_label() for ln in ax.get_lines()]
    return lines[0]


def test_the_look_ahead_point_reaches_the_end_while_the_robot_is_h_behind(completed_run):
    trace, path, H = completed_run
    fig = episode_figure(trace, path, horizon=H)
    ax = fig.axes[0]
    end = path.xy[-1]
    robot = _line(ax, "robot P").get_xydata()
    ahead = _line(ax, "look-ahead point").get_xydata()
    # Z and progress are measured at P + H x_R: that point, not P, ends at the path end.
    assert np.linalg.norm(ahead[-1] - end) < 0.05
    assert np.linalg.norm(robot[-1] - end) == pytest.approx(H, abs=0.05)
    np.testing.assert_allclose(
        ahead - robot,
        H * np.column_stack([np.cos(trace["theta"]), np.sin(trace["theta"])]),
        atol=1e-12,
    )
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(f"H = {H:.3g} m" in t and "measured here" in t for t in labels), labels


def test_the_bounds_have_a_legend_entry(completed_run):
    trace, path, H = completed_run
    fig = episode_figure(trace, path, horizon=H, z_bound=0.05, theta_bound=0.3)
    texts = " ".join(t.get_text() for t in fig.axes[1].get_legend().get_texts())
    assert "NC/SC bounds |Z| <= 0.05 m" in texts and "<= 0.3 rad" in texts

    # Z's bounds on the state panel's own axis [m], theta_r's on its twin [rad] (axes[4])
    def dotted(ax):
        return sorted(ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":")

    assert dotted(fig.axes[1]) == pytest.approx([-0.05, 0.05])
    assert fig.axes[4].get_shared_x_axes().joined(fig.axes[4], fig.axes[1])
    assert dotted(fig.axes[4]) == pytest.approx([-0.3, 0.3])
    assert fig.axes[1].get_ylabel() == "Z [m]" and "[rad]" in fig.axes[4].get_ylabel()


def _display_points(line, n=200):
    """Points of a line in display coordinates, densified (axhline has two points)."""
    xy = np.asarray(line.get_xydata(), dtype=float)
    if len(xy) >= 2:
        k = np.linspace(0.0, len(xy) - 1, max(n, len(xy)))
        xy = np.column_stack([np.interp(k, np.arange(len(xy)), xy[:, i]) for i in (0, 1)])
    return line.get_transform().transform(xy)


def test_no_legend_sits_on_the_data(completed_run):
    trace, path, H = completed_run
    fig = episode_figure(trace, path, title="PID on 'line'", horizon=H)
    fig.draw_without_rendering()
    checked = 0
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        box = legend.get_window_extent()
        for line in ax.get_lines():
            pts = _display_points(line)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            inside = (
                (pts[:, 0] > box.x0)
                & (pts[:, 0] < box.x1)
                & (pts[:, 1] > box.y0)
                & (pts[:, 1] < box.y1)
            )
            assert not inside.any(), f"legend of {ax.get_ylabel()!r} covers {line.get_label()!r}"
        checked += 1
    assert checked == 3


def _tick_labels(ax):
    lo, hi = ax.get_ylim()
    return [
        (tick.get_loc(), tick.label1.get_text())
        for tick in ax.yaxis.get_major_ticks() + ax.yaxis.get_minor_ticks()
        if lo <= tick.get_loc() <= hi and tick.label1.get_visible() and tick.label1.get_text()
    ]


@pytest.mark.parametrize("spread", [1.5, 100.0])
def test_compute_time_ticks_are_plain_milliseconds(completed_run, spread):
    trace, path, H = completed_run
    trace = copy.deepcopy(trace)
    n = len(trace)
    trace.columns["compute_time"] = list(np.geomspace(2e-4, 2e-4 * spread, n))  # [s]
    fig = episode_figure(trace, path, horizon=H)
    ax = fig.axes[3]
    fig.draw_without_rendering()
    assert ax.get_yscale() == ("log" if spread > 10 else "linear")
    assert "[ms]" in ax.get_ylabel()
    labels = _tick_labels(ax)
    assert len(labels) >= 2, labels
    for loc, text in labels:
        assert "times" not in text and "^" not in text and "$" not in text, text
        assert "e" not in text, text
        assert float(text.replace("\u2212", "-")) == pytest.approx(loc)


def test_plot_episode_writes_a_png(completed_run, tmp_path):
    trace, path, H = completed_run
    plot_episode(trace, path, tmp_path / "run.png", title="t", horizon=H)
    assert (tmp_path / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_format_table():
    table = format_table([{"a": 1.23456, "b": "yes", "c": float("nan")}], ["a", "b", "c"])
    assert table.splitlines() == ["| a | b | c |", "|---|---|---|", "| 1.235 | yes | nan |"]
