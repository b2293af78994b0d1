import hashlib
import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import vpf_gym
from vpf_gym.envs.observations import FEATURE_NAMES
from vpf_gym.envs.step_info import INFO_SCHEMA
from vpf_gym.kinematics import forward_kinematics
from vpf_gym.paths import circle_path, line_path

INFO_KEYS = set(INFO_SCHEMA)  # every env reports the one schema


def make(**kwargs):
    return gym.make("VisualPathFollow-v1", **kwargs)


# The env kinds of the make_any fixture (conftest.py) for long closed-loop runs: a 1-env
# vector env (the others' sub-envs would triple the cost; a sub-env among others is
# checked step by step against the single env in test_vector_env.py).
LONG_KINDS = ("single", "vector1")


def pd_action(info, kz=4.0, kt=1.5):
    """A ground-truth PD steering law: turn right (omega < 0) when Z > 0 or theta_r > 0."""
    return np.clip([-(kz * info["Z"] + kt * info["theta_r"])], -1, 1).astype(np.float32)


OBS_TYPES, ACTION_TYPES = (
    ("rgb", "gray", "features", "state", "dict"),
    ("omega", "unicycle", "wheels"),
)
CHECKED = [  # (env kind, obs_type, action_type): every pair on the single env; on the
    # vector env's sub-envs every obs type and every action type (time: not every pair)
    *(("single", obs, act) for obs in OBS_TYPES for act in ACTION_TYPES),
    *((kind, obs, "omega") for kind in ("vector1", "vector3") for obs in OBS_TYPES),
    *((kind, "state", act) for kind in ("vector1", "vector3") for act in ACTION_TYPES[1:]),
]


@pytest.mark.parametrize(("make_any", "obs_type", "action_type"), CHECKED, indirect=["make_any"])
def test_env_checkers_pass_without_warnings(obs_type, action_type, monkeypatch, make_any):
    # check_env also builds the env in human mode: headless on purpose, not by accident
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = make_any(obs_type=obs_type, action_type=action_type, render_mode="rgb_array")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)


def test_public_env_import_is_the_registered_class_and_lazy():
    from vpf_gym.envs import VisualPathFollowEnv

    assert type(make().unwrapped) is VisualPathFollowEnv
    assert gym.spec("VisualPathFollow-v1").entry_point == (
        f"{VisualPathFollowEnv.__module__}:{VisualPathFollowEnv.__name__}"
    )
    code = (
        "import sys, vpf_gym.envs; "
        "assert 'vpf_gym.envs.visual_path_follow' not in sys.modules, 'env module loaded'; "
        "from vpf_gym.envs import VisualPathFollowEnv"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_public_vector_env_is_the_registered_vector_entry_point_and_lazy():
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv

    vec = gym.make_vec("VisualPathFollow-v1", num_envs=2, obs_type="state")
    assert type(vec.unwrapped) is VisualPathFollowVectorEnv
    assert gym.spec("VisualPathFollow-v1").vector_entry_point == (
        f"{VisualPathFollowVectorEnv.__module__}:{VisualPathFollowVectorEnv.__name__}"
    )
    code = (
        "import sys, vpf_gym, vpf_gym.envs; "
        "assert 'vpf_gym.envs.vector' not in sys.modules, 'vector env module loaded'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_spaces_and_info(make_any):
    env = make_any(speed=0.1, path="paper", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs.shape == (96, 128, 3) and obs.dtype == np.uint8
    assert INFO_KEYS <= set(info)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert INFO_KEYS <= set(info) and set(info["reward_terms"]) == {
        "progress",
        "lateral",
        "heading",
        "action_change",
        "path_lost",
    }
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert env.unwrapped.camera.H == pytest.approx(0.25)
    assert env.unwrapped.path.length == pytest.approx(5.5)
    gray = make_any(obs_type="gray", camera={"width": 64, "height": 48})
    assert gray.observation_space.shape == (48, 64, 1)
    assert env.spec.max_episode_steps == vpf_gym.MAX_EPISODE_STEPS


def test_state_observation_is_the_ground_truth(make_any):
    env = make_any(obs_type="state", path="circle")
    obs, info = env.reset(seed=0)
    for _ in range(5):
        obs, *_, info = env.step(np.array([0.2], np.float32))
    expected = [info[k] for k in ("Z", "theta_r", "curvature", "v", "omega")]
    assert obs.dtype == np.float32 and len(obs) == len(FEATURE_NAMES)
    assert np.allclose(obs, expected, atol=1e-6)
    assert obs[2] == pytest.approx(1 / 0.6, rel=1e-5)


def test_features_observation_is_the_vision_estimate(make_any):
    """``features`` is what the vision module makes of the frame, as on the real robot."""
    from vpf_gym.vision.features import extract

    env = make_any(obs_type="features", path="circle", start_offset=0.03, start_heading=0.1)
    obs, info = env.reset(seed=0)
    for _ in range(5):
        # a proportional law on the truth keeps the tape in view
        a = np.clip(-(5.0 * info["Z"] + info["theta_r"]), -1, 1)
        obs, *_, info = env.step(np.array([a], np.float32))
        gray = env.unwrapped.scene.tape.camera_image(env.unwrapped.camera, info["pose"], gray=True)
        f = extract(gray, env.unwrapped.camera, window=env.unwrapped.task.view_window)
        assert f.visible
        assert np.allclose(obs[:3], [f.Z, f.theta_r, f.curvature], atol=1e-6)
        assert np.allclose(obs[3:], [info["v"], info["omega"]], atol=1e-6)
        # an estimate, not the truth: close to it, not equal
        assert abs(obs[0] - info["Z"]) < 0.01 and abs(obs[1] - info["theta_r"]) < 0.05
    assert obs[0] != pytest.approx(info["Z"], abs=1e-7)


def test_features_hold_the_last_estimate_while_the_path_is_out_of_view(make_any):
    env = make_any(obs_type="features", path="line", view_window=None)
    obs, _ = env.reset(seed=0)
    held = None
    for _ in range(60):  # full turn: the tape leaves the image
        obs, _, terminated, _, info = env.step(np.array([1.0], np.float32))
        if not info["path_visible"]:
            held = obs[:3].copy() if held is None else held
            assert np.array_equal(obs[:3], held)
        if terminated:
            break
    assert held is not None and terminated


def rollout_digest(seed: int, steps: int = 15, **kwargs) -> str:
    env = make(path="random", randomization={"image_noise": 4.0, "start_offset": 0.02}, **kwargs)
    obs, info = env.reset(seed=seed)
    h = hashlib.sha256(obs.tobytes())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, size=1).astype(np.float32))
        h.update(obs.tobytes())
        h.update(repr(sorted((k, np.asarray(v).tolist()) for k, v in info.items())).encode())
        h.update(repr(r).encode())
        if term or trunc:
            break
    return h.hexdigest()


def test_same_seed_same_actions_are_byte_identical_also_across_processes():
    from vector_views import vector_rollout_digest

    here, vector_here = rollout_digest(7), vector_rollout_digest(7)
    assert rollout_digest(7) == here and vector_rollout_digest(7) == vector_here
    assert rollout_digest(8) != here and vector_rollout_digest(8) != vector_here
    code = (
        "from tests.test_env import rollout_digest; "
        "from tests.vector_views import vector_rollout_digest; "
        "print(rollout_digest(7), vector_rollout_digest(7))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=str(__import__("pathlib").Path(__file__).parents[1]),
    )
    assert out.stdout.split() == [here, vector_here]


def test_env_pickles_mid_episode(make_any):
    env = make_any(path="s_curve").unwrapped
    env.reset(seed=3)
    env.step(np.array([0.3], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([-0.2], np.float32))
    b = clone.step(np.array([-0.2], np.float32))
    assert np.array_equal(a[0], b[0]) and a[4]["pose"].tolist() == b[4]["pose"].tolist()


def test_error_model_matches_the_simulated_kinematics(make_any):
    """Eqs 9-10 integrated over one step predict the simulator's next (Z, theta_r)."""
    # Z drifts to ~0.103 m by the last step: past the paper's window, still in the image.
    env = make_any(obs_type="features", path=circle_path(0.6, turns=2), view_window=None).unwrapped
    _, info = env.reset(seed=0)
    H, c = env.camera.H, 1 / 0.6
    for _ in range(2):  # settle the inner loop at a constant command
        _, *_, info = env.step(np.array([0.1], np.float32))
    for _ in range(8):
        z, th = info["Z"], info["theta_r"]
        before = env.robot.wheel_angles
        _, *_, next_info = env.step(np.array([0.1], np.float32))
        # The true mean (v, omega) over the step, from the wheel angles (no tyre slips
        # here), not info["v"], info["omega"]: those are quantised encoder readings.
        rates = [(a - b) / env.task.dt for a, b in zip(env.robot.wheel_angles, before, strict=True)]
        v, om = forward_kinematics(*rates, env.robot_config)
        x = np.array([z, th])
        n = 200
        for _ in range(n):  # fine Euler integration of eqs 9-10 over Ts
            zdot = om * H + (om * x[0] + v) * math.tan(x[1])
            thdot = om - c * (v + om * x[0]) / math.cos(x[1])
            x = x + (env.task.dt / n) * np.array([zdot, thdot])
        info = next_info
        assert info["path_visible"]
        assert info["Z"] == pytest.approx(x[0], abs=2e-4)
        assert info["theta_r"] == pytest.approx(x[1], abs=1e-3)


@pytest.mark.parametrize("make_any", LONG_KINDS, indirect=True)
def test_curve_equilibrium_is_minus_asin_hc(make_any):
    """On a circle a converged controller holds sin(theta_r) = -H c, whatever Z.

    This is eq 14 with the sign that eqs 9-10 imply (the paper prints +H c). A PD that
    pulls theta_r to 0 needs a stiff Z gain here, or the Z offset it accepts in exchange
    for theta_r leaves the field of view.
    """
    env = make_any(obs_type="features", path=circle_path(0.6, turns=2), speed=0.1)
    _, info = env.reset(seed=0)
    for _ in range(200):
        _, _, term, _, info = env.step(pd_action(info, kz=10.0, kt=1.0))
        assert not term
    assert info["theta_r"] == pytest.approx(-math.asin(0.25 / 0.6), abs=5e-3)


def test_steering_away_loses_the_path(make_any):
    env = make_any(path="line")
    _, info = env.reset(seed=0)
    for step in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([1.0], np.float32))
        if terminated:
            break
    assert terminated and not info["is_success"] and not info["path_visible"]
    assert info["reward_terms"]["path_lost"] < 0 and step < 20
    assert info["Z"] > 0  # turned left, so the path is now to the right


def test_leaving_the_paper_window_loses_the_path(make_any):
    """Z = -0.1 m is well inside the image (down to -0.2 m) but the paper's limit."""
    env = make_any(path="line", obs_type="features").unwrapped
    assert env.task.view_window == (0.1, 0.8)
    env.reset(seed=0)
    # Placed just inside, turning right: the path on the left drifts further left.
    _, info = env.place(0.5, -0.095, 0.0)
    assert info["path_visible"]
    for step in range(30):
        prev = info
        _, reward, terminated, truncated, info = env.step(np.array([-0.03], np.float32))
        if terminated:
            break
    assert terminated and not truncated and not info["is_success"] and step > 0
    assert not info["path_visible"] and info["reward_terms"]["path_lost"] == -100.0
    assert prev["path_visible"] and -0.1 <= prev["Z"] < -0.095  # lost on the first step out
    assert -0.12 < info["Z"] < -0.1
    # Placed just beyond: lost at once. Past |theta_r| = 0.8 rad likewise.
    _, info = env.place(0.5, -0.105, 0.0)
    assert not info["path_visible"]
    _, _, terminated, _, info = env.step(np.array([0.0], np.float32))
    assert terminated and info["reward_terms"]["path_lost"] < 0
    _, info = env.place(0.5, 0.0, 0.85)
    assert not info["path_visible"]


def test_without_a_window_the_whole_image_counts(make_any):
    env = make_any(path="line", obs_type="features", view_window=None).unwrapped
    assert env.task.view_window is None
    env.reset(seed=0)
    _, info = env.place(0.5, -0.095, 0.0)
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.array([-0.03], np.float32))
        assert not terminated and info["path_visible"]
    assert info["Z"] < -0.12  # well past the paper's window, still seen
    _, info = env.place(0.5, -0.105, 0.0)
    _, _, terminated, _, info = env.step(np.array([0.0], np.float32))
    assert info["path_visible"] and not terminated
    assert env.place(0.5, 0.0, 0.85)[1]["path_visible"]
    # A wider window of one's own.
    wide = make_any(path="line", obs_type="features", task={"view_window": (0.15, 1.0)}).unwrapped
    wide.reset(seed=0)
    assert wide.place(0.5, -0.12, 0.9)[1]["path_visible"]
    assert not wide.place(0.5, -0.16, 0.0)[1]["path_visible"]


def test_good_controller_reaches_the_end_of_a_line(make_any):
    env = make_any(path=line_path(1.0), speed=0.2, randomization={"start_offset": 0.03})
    _, info = env.reset(seed=0)
    total = 0.0
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(pd_action(info))
        total += reward
        if terminated or truncated:
            break
    assert terminated and info["is_success"]
    assert info["s"] >= 1.0 - env.unwrapped.task.end_tolerance
    assert total > 5.0  # about 10 per metre of progress, minus small penalties


@pytest.mark.parametrize("make_any", LONG_KINDS, indirect=True)
def test_pd_on_ground_truth_completes_the_paper_path(make_any):
    env = make_any(path="paper", speed=0.1, obs_type="features")
    _, info = env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(pd_action(info))
        if terminated or truncated:
            break
    assert info["is_success"]


def episode_return(reward, lost_at_once, jitter=0.1, make_env=make):
    """Return of one paper-path episode at 0.1 m/s: steering hard left from the start
    (the path is lost at once) or the ground-truth PD law with an alternating +-jitter
    added to the action (completes, but pays the action-change penalty every step)."""
    env = make_env(path="paper", speed=0.1, obs_type="features", reward=reward)
    _, info = env.reset(seed=0)
    total = 0.0
    for k in range(400):
        if lost_at_once:
            action = np.array([1.0], np.float32)
        else:
            action = np.clip(pd_action(info) + jitter * (-1) ** k, -1, 1).astype(np.float32)
        _, r, terminated, truncated, info = env.step(action)
        total += r
        if terminated or truncated:
            break
    return total, info["is_success"], k + 1


@pytest.mark.parametrize(
    ("make_any", "weights"),
    [("single", "env"), ("single", "rl_training"), ("vector1", "rl_training")],
    indirect=["make_any"],
)
def test_losing_the_path_at_once_scores_below_a_jittery_completion(weights, make_any):
    """The default path_lost penalty closes the trap the RL study fell into
    (benchmarks/results/rl.md): at the old 10, with the training weights of
    vpf_gym.rl.TRAIN_REWARD, losing the path at once beat a jittery completion."""
    from vpf_gym.rl import TRAIN_REWARD

    reward = {} if weights == "env" else dict(TRAIN_REWARD)  # path_lost: the default
    lost, lost_success, lost_steps = episode_return(reward, True, make_env=make_any)
    done, done_success, done_steps = episode_return(reward, False, make_env=make_any)
    assert not lost_success and lost_steps <= 5
    assert done_success and done_steps > 200
    assert lost < done
    assert lost < -90.0  # the one-off penalty dominates a run that gives up at once
    # The same episodes under the old default of 10 fall into the trap with the
    # training weights: the scenario is the one the RL study saw.
    old = {**reward, "path_lost": 10.0}
    old_lost, _, _ = episode_return(old, True, make_env=make_any)
    old_done, _, _ = episode_return(old, False, make_env=make_any)
    assert old_done == pytest.approx(done)  # a completion never pays path_lost
    if weights == "rl_training":
        assert old_lost > old_done


def test_step_and_render_before_reset_raise_clear_errors(make_any):
    env = make_any(render_mode="rgb_array").unwrapped  # no OrderEnforcing wrapper
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step(env.action_space.sample())
    with pytest.raises(RuntimeError, match=r"call reset\(\) before render\(\)"):
        env.render()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env.render().ndim == 3


def test_reset_options_and_place_set_the_starting_errors(make_any):
    env = make_any(path="circle", obs_type="features").unwrapped
    _, info = env.reset(
        seed=0, options={"start_s": 1.0, "start_offset": 0.04, "start_heading": -0.2}
    )
    assert (info["s"], info["Z"], info["theta_r"]) == pytest.approx((1.0, 0.04, -0.2), abs=1e-6)
    _, info = env.place(2.0, -0.05, 0.1)
    assert (info["s"], info["Z"], info["theta_r"]) == pytest.approx((2.0, -0.05, 0.1), abs=1e-6)
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['pose'\]"):
        env.reset(options={"pose": (0, 0, 0)})


def test_random_path_changes_with_the_reset_seed(make_any):
    env = make_any(path="random", path_options={"length": 3.0, "max_curvature": 1.0}).unwrapped
    env.reset(seed=1)
    a = env.path.xy.copy()
    env.reset(seed=2)
    assert not np.array_equal(a, env.path.xy)
    env.reset(seed=1)
    assert np.array_equal(a, env.path.xy) and env.path.length == pytest.approx(3.0)


def test_randomization_changes_images_deterministically(make_any):
    clean = make_any(path="line")
    noisy = make_any(
        path="line",
        randomization={
            "image_noise": 8,
            "blur": 1.5,
            "brightness": 0.2,
            "contrast": 0.2,
            "camera_jitter": 0.005,
        },
    )
    a, _ = clean.reset(seed=0)
    b, _ = noisy.reset(seed=0)
    c, _ = noisy.reset(seed=0)
    assert np.array_equal(b, c) and not np.array_equal(a, b)
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 2


def test_bad_input_raises_clear_errors(make_any):
    with pytest.raises(TypeError, match=r"unknown VisualPathFollowEnv argument\(s\) \['sped'\]"):
        make_any(sped=0.1)
    with pytest.raises(ValueError, match=r"TaskConfig.speed must be in \[0.0"):
        make_any(speed=-0.1)
    with pytest.raises(ValueError, match=r"speed must be in \[0, robot.v_max"):
        make_any(speed=0.5)
    with pytest.raises(TypeError, match=r"unknown RobotConfig key"):
        make_any(robot={"weight": 1})
    with pytest.raises(ValueError, match="unknown obs_type 'depth'"):
        make_any(obs_type="depth")
    with pytest.raises(ValueError, match="unknown action_type"):
        make_any(action_type="torque")
    for bad in [(0.1,), (0.1, 0.8, 1.0), (0.0, 0.8), (0.1, -0.8), (0.1, math.inf), 0.1, "ab"]:
        with pytest.raises(ValueError, match=r"TaskConfig\.view_window must be None or a pair"):
            make_any(view_window=bad)
    with pytest.raises(ValueError, match=r"TaskConfig\.view_window"):
        make_any(task={"view_window": (math.nan, 0.8)})
    assert make_any(view_window=[0.2, 1]).unwrapped.task.view_window == (0.2, 1.0)
    env = make_any()
    env.reset(seed=0)
    # (the vector env's messages speak of the batch: "actions must be finite ... sub-env(s)")
    with pytest.raises(ValueError, match=r"actions? must be finite"):
        env.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match=r"'omega' actions? must have"):
        env.step(np.array([0.1, 0.2], np.float32))
    # Out-of-range actions are clipped, not rejected.
    _, _, _, _, info = env.step(np.array([5.0], np.float32))
    assert info["omega_cmd"] == pytest.approx(2.0)


def test_measured_speeds_are_odometry_over_the_period(make_any):
    # The host differences the 1 degree tacho counts once per frame: within one count
    # per wheel of the true distance rolled over the period.
    env = make_any(path="line", speed=0.1, obs_type="features")
    env.reset(seed=0)
    base = env.unwrapped
    cfg = base.robot_config
    quantum = cfg.encoder_resolution * cfg.wheel_radius / base.task.dt  # [m/s] per count
    for _ in range(15):
        before = base.robot.wheel_angles
        _, _, _, _, info = env.step(np.array([0.0], np.float32))
        after = base.robot.wheel_angles
        true_v = cfg.wheel_radius * ((after[0] - before[0]) + (after[1] - before[1])) / 2
        assert abs(info["v"] - true_v / base.task.dt) <= quantum + 1e-12
    ideal = make_any(path="line", speed=0.1, robot={"encoder_resolution": 0.0})
    ideal.reset(seed=0)
    for _ in range(15):
        _, _, _, _, info_ideal = ideal.step(np.array([0.0], np.float32))
    assert info_ideal["v"] == pytest.approx(0.1, abs=1e-3)
