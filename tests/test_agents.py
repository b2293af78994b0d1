"""NMPC agents and classical baselines: predict(), action mapping, closed loop in the env."""

from __future__ import annotations

import dataclasses
import importlib.util
import math

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.agents.baselines import PIDController, PurePursuit, arc_point, arc_target
from vpf_gym.config import RobotConfig
from vpf_gym.envs.task import TaskSpec
from vpf_gym.mpc_agents.agent import FeasibleNMPC, NominalNMPC, StableNMPC

HAS_VISION = importlib.util.find_spec("vpf_gym.vision.features") is not None

SPEC = TaskSpec.create(speed=0.1)  # the default task at 0.1 m/s, as a spec


def make_env(obs_type: str = "features", speed: float = 0.1, **kw):
    return gym.make("VisualPathFollow-v1", obs_type=obs_type, speed=speed, **kw)


def run(agent, env, seed: int = 0) -> tuple[dict, int]:
    obs, info = env.reset(seed=seed)
    agent.reset()
    term = trunc = False
    n = 0
    while not (term or trunc):
        action, _ = agent.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        obs, _, term, trunc, info = env.step(action)
        n += 1
    return info, n


def test_from_env_reads_camera_robot_task() -> None:
    env = make_env(speed=0.05, robot={"omega_max": 1.5})
    agent = FeasibleNMPC.from_env(env)
    assert agent.H == pytest.approx(env.unwrapped.camera.H)
    assert agent.speed == 0.05
    assert agent.config.omega_max == 1.5
    assert agent.config.dt == env.unwrapped.task.dt
    assert agent.config.variant == "FC"
    assert StableNMPC.from_env(env).config.variant == "SC"
    assert NominalNMPC.from_env(env, reference="equilibrium").config.reference == "equilibrium"


def test_predict_maps_eq40_omega_to_the_action() -> None:
    agent = FeasibleNMPC(SPEC)
    obs = np.array([0.03, 0.1, 0.8, 0.1, 0.0], dtype=np.float32)
    action, state = agent.predict(obs)
    assert state is None
    assert action.shape == (1,) and action.dtype == np.float32
    rep = agent.last_report
    assert rep is not None and rep.success
    z, th, c = (float(v) for v in obs[:3])
    om = (rep.u * math.cos(th) + c * 0.1) / (math.cos(th) - c * z)
    assert action[0] == pytest.approx(np.clip(om / 2.0, -1, 1), rel=1e-5)
    # path on the right and heading right of the tangent: turn right
    assert action[0] < 0


def test_unicycle_and_wheels_actions() -> None:
    robot = RobotConfig()
    obs = np.array([0.0, 0.0, 1.0, 0.1, 0.0])
    a_om, _ = FeasibleNMPC(TaskSpec.create(0.1, robot=robot)).predict(obs)
    a_uni, _ = FeasibleNMPC(TaskSpec.create(0.1, "unicycle", robot=robot)).predict(obs)
    a_whl, _ = FeasibleNMPC(TaskSpec.create(0.1, "wheels", robot=robot)).predict(obs)
    om = a_om[0] * robot.omega_max
    assert a_uni == pytest.approx([0.1 / robot.v_max, a_om[0]], rel=1e-5)
    right = (0.1 + robot.track_width / 2 * om) / robot.wheel_radius
    left = (0.1 - robot.track_width / 2 * om) / robot.wheel_radius
    assert a_whl == pytest.approx(np.array([right, left]) / robot.wheel_speed_limit, rel=1e-4)
    with pytest.raises(ValueError, match="action_type"):
        FeasibleNMPC(TaskSpec.create(0.1, "torque"))


@pytest.mark.parametrize("omega_max", [2.0, 1.5, 0.7, 3])
def test_action_mapper_equals_the_action_types_inverse_bit_for_bit(omega_max) -> None:
    """ActionMapper's scalar path for the omega action is OmegaAction.to_action's value."""
    from vpf_gym.agents import ActionMapper
    from vpf_gym.envs.actions import make_action_type

    robot = RobotConfig(omega_max=omega_max)
    mapper = ActionMapper("omega", robot, 0.1)
    inverse = make_action_type("omega", robot, 0.1).to_action
    rng = np.random.default_rng(0)
    omegas = [0.0, -0.0, 1e-320, -1e-320, math.inf, -math.inf, math.nan, 1e300]
    omegas += [omega_max, -omega_max, np.nextafter(omega_max, 9.0), 1.0 / 3.0]
    omegas += rng.uniform(-2 * omega_max, 2 * omega_max, 2000).tolist()
    omegas += (rng.standard_normal(500) * 1e-6).tolist()
    for om in omegas:
        a, b = mapper(float(om)), inverse(0.1, float(om))
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes(), om
    for om in (np.float32(0.3), np.float64(2.5), 1):  # other types: the inverse itself
        assert mapper(om).tobytes() == inverse(0.1, om).tobytes()  # type: ignore[arg-type]


def test_invisible_path_holds_the_last_command() -> None:
    for agent in (FeasibleNMPC(SPEC), PIDController(SPEC), PurePursuit(SPEC)):
        a1, _ = agent.predict(np.array([0.04, 0.2, 0.5, 0.1, 0.0]))
        a2, _ = agent.predict(np.array([np.nan, np.nan, np.nan, 0.1, 0.0]))
        assert a2 == pytest.approx(a1)
        assert agent.counters["not_visible"] == 1


def test_batch_of_one_and_episode_start() -> None:
    agent = FeasibleNMPC(SPEC)
    obs = np.array([[0.02, 0.05, 0.3, 0.1, 0.0]], dtype=np.float32)
    a, _ = agent.predict(obs, episode_start=np.array([True]))
    assert a.shape == (1, 1)
    with pytest.raises(ValueError, match="batch of 2"):
        agent.predict(np.zeros((2, 5), dtype=np.float32))
    agent.predict(obs[0])
    assert agent.controller._plan is not None
    agent.predict(obs[0], episode_start=True)  # reset, then one new solve
    assert agent.controller.counters.solves == 3


def test_an_agent_is_built_from_a_task_spec() -> None:
    with pytest.raises(TypeError, match=r"built from a vpf_gym.envs.task.TaskSpec.*from_env"):
        FeasibleNMPC(0.25, 0.1)  # type: ignore[arg-type]
    env = gym.make("VisualPathFollow-v1", speed=0.2, action_type="unicycle")
    spec = env.unwrapped.task_spec
    made = TaskSpec.create(0.2, "unicycle")  # the env's spec, without the env
    assert np.array_equal(made.camera.homography, spec.camera.homography)
    assert dataclasses.replace(made, camera=spec.camera) == spec
    agent = PIDController(spec)
    assert (agent.H, agent.speed, agent.dt) == (spec.camera.H, 0.2, spec.dt)


def test_arc_target_geometry() -> None:
    # straight path 2 cm to the right, aligned: the target is on the line y = -0.02
    t = arc_target(0.25, 0.02, 0.0, 0.0, 0.3)
    assert t[1] == pytest.approx(-0.02) and np.hypot(*t) == pytest.approx(0.3)
    # the circle through P_r with curvature c has radius 1/c: chord 2 R sin(c s / 2)
    p0, p1 = arc_point(0.25, 0.0, 0.0, 2.0, 0.0), arc_point(0.25, 0.0, 0.0, 2.0, math.pi / 4)
    assert np.hypot(*(p1 - p0)) == pytest.approx(2 * 0.5 * math.sin(math.pi / 4))


@pytest.mark.parametrize("speed", [0.05, 0.1, 0.2])
def test_fc_completes_the_paper_path_from_features(speed: float) -> None:
    env = make_env("features", speed)
    agent = FeasibleNMPC.from_env(env)
    info, _ = run(agent, env)
    assert info["is_success"], info
    assert agent.controller.counters.failures == 0


@pytest.mark.skipif(not HAS_VISION, reason="vpf_gym.vision.features not available")
@pytest.mark.parametrize("speed", [0.05, 0.1, 0.2])
def test_fc_completes_the_paper_path_from_images(speed: float) -> None:
    env = make_env("rgb", speed)
    agent = FeasibleNMPC.from_env(env)
    info, n = run(agent, env)
    assert info["is_success"], info
    assert agent.counters["not_visible"] == 0
    assert n * speed * env.unwrapped.task.dt > 0.9 * env.unwrapped.path.length


@pytest.mark.skipif(not HAS_VISION, reason="vpf_gym.vision.features not available")
@pytest.mark.parametrize("cls", [PIDController, PurePursuit])
def test_classical_baselines_complete_the_paper_path_from_images(cls) -> None:
    env = make_env("rgb", 0.05)
    info, _ = run(cls.from_env(env), env)
    assert info["is_success"], info


@pytest.mark.skipif(not HAS_VISION, reason="vpf_gym.vision.features not available")
def test_dict_observation_uses_the_image() -> None:
    env = make_env("dict", 0.1)
    obs, _ = env.reset(seed=0)
    agent = FeasibleNMPC.from_env(env)
    agent.predict(obs)
    seen = agent.last_observation
    assert seen is not None and seen.visible
    truth = obs["features"]
    assert seen.Z == pytest.approx(float(truth[0]), abs=5e-3)  # vision, close to the truth
    assert len(seen.points) > 0  # image path: ground points came from the vision module


def test_fc_relaxes_up_to_the_envs_view_window():
    from vpf_gym.mpc_agents.agent import FeasibleNMPC

    env = gym.make("VisualPathFollow-v1", view_window=(0.08, 0.6))
    assert FeasibleNMPC.from_env(env).config.fov == (0.08, 0.6)
    assert FeasibleNMPC.from_env(gym.make("VisualPathFollow-v1")).config.fov == (0.1, 0.8)


def test_the_classical_baselines_do_not_load_casadi():
    import subprocess
    import sys

    code = (
        "import sys, vpf_gym.agents.baselines; assert 'casadi' not in sys.modules, 'casadi loaded'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_nmpc_and_classical_agents_share_the_generic_frame_agent():
    from vpf_gym.agents import FrameAgent
    from vpf_gym.agents.baselines import PIDController, PurePursuit

    for cls in (NominalNMPC, StableNMPC, FeasibleNMPC, PIDController, PurePursuit):
        assert issubclass(cls, FrameAgent)
        assert "predict" not in cls.__dict__ and "omega" not in cls.__dict__
