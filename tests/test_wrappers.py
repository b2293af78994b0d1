import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

import vpf_gym  # noqa: F401
from vpf_gym.config import TaskConfig
from vpf_gym.envs.wrappers import ComputeLatency
from vpf_gym.kinematics import inverse_kinematics

NEW_INFO_KEYS = {"compute_delay", "frames_dropped", "skipped_frames"}


def make(**kwargs):
    return gym.make("VisualPathFollow-v1", **kwargs)


def assert_same_info(a, b):
    assert set(a) == set(b)
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert np.array_equal(a[key], b[key]), key
        else:
            assert a[key] == b[key], key


def test_compute_delay_is_a_validated_property_settable_through_wrappers():
    env = make(path="line", compute_delay=0.3)
    wrappers, layer = [], env
    while isinstance(layer, gym.Wrapper):
        wrappers.append(type(layer))
        layer = layer.env
    assert {TimeLimit, OrderEnforcing, PassiveEnvChecker} <= set(wrappers)
    assert env.unwrapped.compute_delay == 0.3 and env.get_wrapper_attr("compute_delay") == 0.3
    assert env.set_wrapper_attr("compute_delay", np.float32(0.5), force=False)
    assert env.unwrapped.compute_delay == 0.5
    layer = env
    while isinstance(layer, gym.Wrapper):  # set on the core, not stored on a wrapper
        assert "compute_delay" not in vars(layer)
        layer = layer.env
    for bad in (-0.1, float("nan"), float("inf"), 10.5):
        with pytest.raises(ValueError, match=r"compute_delay must be in \[0.0, 10.0\] s"):
            env.set_wrapper_attr("compute_delay", bad)
    with pytest.raises(TypeError, match="compute_delay must be a number"):
        env.set_wrapper_attr("compute_delay", "0.1")
    assert env.unwrapped.compute_delay == 0.5
    with pytest.raises(ValueError, match=r"TaskConfig.compute_delay must be in \[0.0, 10.0\] s"):
        TaskConfig(compute_delay=-1.0)
    assert not hasattr(env.unwrapped, "set_action_delay")


def test_delay_within_the_period_runs_the_previous_command_for_exactly_the_delay():
    delayed = ComputeLatency(make(path="line"), fixed=0.05)
    delayed.reset(seed=0)
    _, _, _, _, info = delayed.step(np.array([0.5], np.float32))
    assert info["compute_delay"] == 0.05 and info["frames_dropped"] == 0
    assert info["skipped_frames"] == [] and info["time"] == pytest.approx(0.2)

    ref = make(path="line").unwrapped
    ref.reset(seed=0)
    cfg = ref.robot_config
    ref.robot.advance_ticks(5)  # 50 ms at 100 Hz on the previous command: at rest after reset
    ref.robot.set_wheel_refs(*inverse_kinematics(0.1, 0.5 * cfg.omega_max, cfg))
    ref.robot.advance_ticks(15)
    assert info["pose"].tolist() == list(ref.robot.pose)


def test_delays_beyond_the_period_drop_frames_on_the_previous_command():
    a0, a1 = np.array([0.05], np.float32), np.array([-0.1], np.float32)
    env = make(path="s_curve")
    env.reset(seed=0)
    env.step(a0)
    env.set_wrapper_attr("compute_delay", 0.45)
    obs, reward, terminated, _, info = env.step(a1)
    assert info["frames_dropped"] == 2 and info["compute_delay"] == 0.45
    assert info["time"] == pytest.approx(0.8) and not terminated
    assert [f["time"] for f in info["skipped_frames"]] == pytest.approx([0.4, 0.6])

    # The same periods one frame at a time: a0 twice more, then a1 from 50 ms in.
    ref = make(path="s_curve")
    ref.reset(seed=0)
    ref.step(a0)
    periods = [ref.step(a0), ref.step(a0)]
    ref.set_wrapper_attr("compute_delay", 0.05)
    periods.append(ref.step(a1))
    for frame, (_, _, _, _, ref_info) in zip(info["skipped_frames"], periods[:2], strict=True):
        assert "skipped_frames" not in frame
        assert_same_info(frame, {k: v for k, v in ref_info.items() if k not in NEW_INFO_KEYS})
    obs_ref, _, _, _, info_ref = periods[2]
    assert np.array_equal(obs, obs_ref) and info["pose"].tolist() == info_ref["pose"].tolist()
    assert info["v_cmd"] == info_ref["v_cmd"] and info["omega_cmd"] == info_ref["omega_cmd"]
    assert reward == pytest.approx(sum(p[1] for p in periods), rel=1e-12)


def test_an_episode_ending_among_the_dropped_frames_ends_there():
    env = make(path="line")
    env.reset(seed=0)
    _, _, _, _, first = env.step(np.array([0.15], np.float32))  # turning off the line
    env.set_wrapper_attr("compute_delay", 5.0)  # 25 frames
    _, _, terminated, _, info = env.step(np.array([-0.15], np.float32))
    assert terminated and not info["path_visible"] and not info["is_success"]
    dropped = info["frames_dropped"]
    assert 2 <= dropped < 24 and len(info["skipped_frames"]) == dropped
    assert info["time"] == pytest.approx(0.2 * (dropped + 2))
    assert info["omega_cmd"] == first["omega_cmd"] > 0  # the new command never took effect


def test_measured_delay_scales_the_agents_time_on_the_clock():
    now = [0.0]
    env = ComputeLatency(make(path="line"), slowdown=10.0, clock=lambda: now[0])
    env.reset(seed=0)
    now[0] += 0.03125  # the agent computes 31.25 ms on a 10x slower computer: 312.5 ms
    _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert info["compute_delay"] == 0.3125 and info["frames_dropped"] == 1
    now[0] += 0.001
    _, _, _, _, info = env.step(np.array([0.0], np.float32))
    assert info["compute_delay"] == pytest.approx(0.01) and info["frames_dropped"] == 0


def test_bad_latency_arguments():
    with pytest.raises(ValueError, match=r"fixed delay must be in \[0, 10.0\] s"):
        ComputeLatency(make(), fixed=-1.0)
    with pytest.raises(ValueError, match="slowdown must be >= 0"):
        ComputeLatency(make(), slowdown=float("nan"))
    with pytest.raises(TypeError, match="needs an env with a compute_delay"):
        ComputeLatency(gym.make("CartPole-v1"), fixed=0.1)
