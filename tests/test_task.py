"""The task both backends share: description, reward on floats and arrays, placement."""

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.config import RewardConfig
from vpf_gym.envs.ground_truth import horizon_truth
from vpf_gym.envs.task import pose_on_path, reward_terms


def test_reward_terms_on_arrays_equal_the_terms_of_each_step():
    w = RewardConfig()
    rng = np.random.default_rng(0)
    ds, z, th, da = rng.normal(size=(4, 16)) * [[0.02], [0.05], [0.3], [0.5]]
    lost = rng.random(16) < 0.3
    batch = reward_terms(w, (0.1, 0.8), ds, z, th, np.abs(da), lost)
    for i in range(16):
        one = reward_terms(w, (0.1, 0.8), ds[i], z[i], th[i], abs(da[i]), bool(lost[i]))
        assert all(isinstance(v, float) for v in one.values())
        for key, value in one.items():
            assert batch[key][i] == pytest.approx(value, abs=1e-15)
    # the scale is where a penalty reaches its weight
    at_edge = reward_terms(w, (0.1, 0.8), 0.0, 0.1, 0.8, 0.0, False)
    assert at_edge["lateral"] == pytest.approx(-w.lateral)
    assert at_edge["heading"] == pytest.approx(-w.heading)
    assert reward_terms(w, (0.1, 0.8), 0.0, 0.0, 0.0, 0.0, True)["path_lost"] == -w.path_lost


@pytest.mark.parametrize(("z", "theta_r"), [(0.0, 0.0), (0.04, -0.2), (-0.07, 0.3)])
def test_pose_on_path_gives_the_asked_errors(z, theta_r):
    env = gym.make("VisualPathFollow-v1", path="s_curve", obs_type="features")
    env.reset(seed=0)
    base = env.unwrapped
    s = 0.9
    base.robot.reset(*pose_on_path(base.path, s, base.camera.H, z, theta_r))
    truth = horizon_truth(base.path, base.robot.pose, base.camera, base.task.view_window)
    assert truth["Z"] == pytest.approx(z, abs=1e-6)
    assert truth["theta_r"] == pytest.approx(theta_r, abs=1e-6)
    assert truth["s"] == pytest.approx(s, abs=2e-3)


def test_both_envs_describe_the_task_alike_through_wrappers():
    from vpf_gym.real.robot_env import RealRobotEnv

    sim = gym.make("VisualPathFollow-v1", speed=0.08, view_window=(0.09, 0.7))
    spec = sim.get_wrapper_attr("task_spec")
    assert (spec.speed, spec.dt, spec.action_type, spec.view_window) == (
        0.08,
        0.2,
        "omega",
        (0.09, 0.7),
    )
    assert spec.camera.H == pytest.approx(0.25, abs=0.01)
    with RealRobotEnv(link="sim", source="sim", speed=0.08) as real:
        other = real.task_spec
        assert (other.speed, other.dt, other.action_type) == (0.08, 0.2, "omega")
        assert other.camera.H == pytest.approx(spec.camera.H)
        assert other.reward_scale == (0.1, 0.8)


def test_the_dry_run_camera_sees_the_simulators_floor():
    """``source="sim"`` renders the simulator's floor: the same first frame."""
    from vpf_gym.real.robot_env import RealRobotEnv

    sim = gym.make("VisualPathFollow-v1", path="paper", start_offset=0.02)
    sim_obs, _ = sim.reset(seed=0)
    with RealRobotEnv(link="sim", source="sim", path="paper", start_offset=0.02) as real:
        real_obs, info = real.reset(seed=0)
    assert np.array_equal(real_obs, sim_obs)
    assert info["Z"] == pytest.approx(0.02, abs=0.003)  # the vision estimate


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [("VisualPathFollow-v1", {}), ("vpf_gym/RealRobot-v0", {"link": "sim", "source": "sim"})],
)
def test_an_fc_agent_from_env_runs_unchanged_on_both_backends(env_id, kwargs):
    from vpf_gym.mpc_agents import FeasibleNMPC

    env = gym.make(env_id, path="paper", **kwargs)
    try:
        agent = FeasibleNMPC.from_env(env, compile=False)
        obs, info = env.reset(seed=0)
        for _ in range(15):  # 3 s on the paper path's first bend
            obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
            assert not (terminated or truncated)
            assert abs(info["Z"]) < 0.03 and abs(info["theta_r"]) < 0.3
        assert agent.controller.counters.as_dict()["failures"] == 0
    finally:
        env.close()


def test_one_validation_for_both_envs():
    """The task core validates both envs alike; the robot refuses the simulator's truth."""
    from vpf_gym.real.robot_env import RealRobotEnv

    with pytest.raises(ValueError, match=r"VisualPathFollowEnv: speed .*v_max = 0\.3"):
        gym.make("VisualPathFollow-v1", speed=0.5)
    with pytest.raises(ValueError, match=r"RealRobotEnv: speed .*v_max = 0\.3"):
        RealRobotEnv(link="sim", source="sim", speed=0.5)
    with pytest.raises(ValueError, match=r"'state' is the simulator's ground truth"):
        RealRobotEnv(link="sim", source="sim", obs_type="state")
