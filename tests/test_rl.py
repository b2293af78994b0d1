"""RL baselines: a seeded PPO smoke training, model I/O, the committed policies."""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import vpf_gym
import vpf_gym.rl
from vpf_gym.agents.registry import make_agent
from vpf_gym.cli.train import register_cli
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.rl import (
    ALGOS,
    EnvSpec,
    RandomPathEnv,
    TrainConfig,
    default_hyperparams,
    first_reach,
    load_policy,
    policy_class,
    read_policy_meta,
    train,
)

MODELS = os.path.join(os.path.dirname(os.path.dirname(__file__)), "models")


def test_ppo_smoke_training_saves_a_model_that_loads_and_evaluates_deterministically(tmp_path):
    cfg = TrainConfig(
        algo="ppo",
        obs_type="state",
        steps=2_000,
        seed=3,
        out=str(tmp_path),
        n_envs=1,
        eval_every=1_000,
        checkpoint_every=1_000,
        progress_bar=False,
    )
    result = train(cfg)
    assert result.steps >= 2_000
    assert cfg.vec_env == "native"  # the default
    assert os.path.exists(result.model_path)
    assert os.listdir(tmp_path / "checkpoints"), "a checkpoint was due at 1,000 steps"

    model, spec, meta = load_policy(result.model_path)
    assert spec == EnvSpec("state", 0.1, None)
    assert meta["algo"] == "ppo" and meta["seed"] == 3 and meta["steps"] == result.steps

    # The learning curves: one row per finished episode, env steps never decreasing.
    with open(result.episodes_csv, encoding="utf-8") as f:
        rows = [line.split(",") for line in f.read().splitlines()[1:]]
    assert rows, "2,000 steps of a random policy finish many episodes"
    steps = [int(r[0]) for r in rows]
    assert steps == sorted(steps) and steps[-1] <= result.steps
    assert {float(r[4]) for r in rows} <= {0.0, 1.0}
    with open(result.evals_csv, encoding="utf-8") as f:
        assert len(f.read().splitlines()) - 1 >= 2  # at 1,000 and 2,000 steps (paper path)

    env = spec.make("paper")
    a = run_episode(env, model, seed=5, max_steps=60)
    b = run_episode(env, model, seed=5, max_steps=60)
    assert len(a) == len(b) > 1
    for key in ("Z", "theta_r", "omega_cmd", "x", "y"):
        np.testing.assert_array_equal(a[key], b[key])
    env.close()


@pytest.mark.parametrize("vec_env", ["native", "dummy"])
def test_same_seed_same_training(tmp_path, vec_env):
    """Two trainings with the same seed produce the same policy (CPU, 1 thread), on the
    native vector env (the default) and on SB3's DummyVecEnv."""
    out = []
    for run in ("a", "b"):
        cfg = TrainConfig(
            vec_env=vec_env,
            steps=512,
            seed=1,
            out=str(tmp_path / run),
            n_envs=1,
            eval_every=10**9,
            progress_bar=False,
            hyperparams={"n_steps": 256, "batch_size": 64, "n_epochs": 2},
        )
        model, _, _ = load_policy(train(cfg).model_path)
        obs = np.array([0.02, -0.1, 0.5, 0.1, 0.0], dtype=np.float32)
        out.append(model.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(out[0], out[1])


# The policies of benchmarks/results/rl.md's table.
REQUIRED = ["ppo_features", "ppo_features_smooth_lost100", "sac_features", "ppo_gray"]
COMMITTED = sorted(os.path.basename(f)[:-4] for f in glob.glob(os.path.join(MODELS, "*.zip")))


def test_the_tables_policies_are_committed():
    assert set(REQUIRED) <= set(COMMITTED), f"missing in {MODELS}: {set(REQUIRED) - set(COMMITTED)}"


@pytest.mark.parametrize("name", COMMITTED)
def test_committed_policy_loads_and_acts_inside_the_action_space(name):
    file = os.path.join(MODELS, name + ".zip")
    model, spec, meta = load_policy(file)
    env = spec.make("paper")
    obs, _ = env.reset(seed=0)
    shape = env.observation_space.shape
    # SB3 stores image spaces channels-first (VecTransposeImage) and transposes predict's input.
    allowed = {shape} if len(shape) == 1 else {shape, (shape[2], shape[0], shape[1])}
    assert model.observation_space.shape in allowed
    for _ in range(5):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.float32))
        obs, *_ = env.step(action)
    env.close()


def test_committed_policies_name_what_they_were_trained_on():
    """The ``*_features*`` policies of the single-seed study predate the rename: trained on
    ground truth (``state``); the ``<algo>_<obs>_best`` ones (benchmarks/rl_seeds.py)
    carry their observation type in the name."""
    for name in COMMITTED:
        _, spec, _ = read_policy_meta(os.path.join(MODELS, name + ".zip"))
        if name.endswith("_best"):
            expected = name.split("_")[1]
        else:
            expected = "gray" if name == "ppo_gray" else "state"
        assert spec.obs_type == expected, name


def test_both_vector_obs_types_get_the_mlp_and_its_hyperparams():
    for algo in ALGOS:
        mlp = default_hyperparams(algo, "state")
        assert default_hyperparams(algo, "features") == mlp != default_hyperparams(algo, "gray")
    assert [policy_class(t) for t in ("state", "features", "gray", "rgb")] == [
        "MlpPolicy",
        "MlpPolicy",
        "CnnPolicy",
        "CnnPolicy",
    ]
    assert TrainConfig().obs_type == EnvSpec().obs_type == "state"
    assert TrainConfig().name == "ppo_state"
    assert TrainConfig(obs_type="features").params == TrainConfig().params
    assert EnvSpec("features", camera_size=(32, 24)).camera_size == (32, 24)  # no CNN there
    assert not EnvSpec("features").is_image and EnvSpec("gray").is_image


def test_state_and_features_envs_share_the_space_a_vector_policy_was_trained_on():
    model, spec, _ = load_policy(os.path.join(MODELS, "ppo_features.zip"))
    for obs_type in ("state", "features"):
        env = EnvSpec(obs_type, spec.speed).make("line")
        assert env.observation_space == model.observation_space, obs_type
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.float32))
        env.close()


def test_make_agent_loads_a_state_policy_through_the_one_loader_for_a_state_env(monkeypatch):
    calls = []

    def recording_loader(*args, **kwargs):
        calls.append(args)
        return load_policy(*args, **kwargs)

    monkeypatch.setattr(vpf_gym.rl, "load_policy", recording_loader)
    file = os.path.join(MODELS, "ppo_features.zip")
    env = EnvSpec("state").make("line")
    model = make_agent(f"ppo:{file}", env)
    assert calls == [(file, "ppo")]
    trace = run_episode(env, model, seed=0, max_steps=3)
    assert len(trace) == 4
    env.close()
    features = EnvSpec("features").make("line")
    with pytest.raises(ValueError, match=r"obs_type 'state'.*has obs_type 'features'"):
        make_agent(file, features)
    features.close()


def test_random_path_env_is_seeded_and_resamples_after_the_step_budget():
    spec = EnvSpec("state")
    env_a = RandomPathEnv(spec, {"length": 2.0}, resample_steps=5)
    env_b = RandomPathEnv(spec, {"length": 2.0}, resample_steps=5)
    obs_a, _ = env_a.reset(seed=7)
    obs_b, _ = env_b.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    first = env_a._inner.unwrapped.path
    np.testing.assert_array_equal(first.xy, env_b._inner.unwrapped.path.xy)
    for _ in range(3):
        env_a.step(np.array([0.3], dtype=np.float32))
    env_a.reset()
    assert env_a._inner.unwrapped.path is first, "kept until 5 steps were spent on it"
    for _ in range(3):
        env_a.step(np.array([0.0], dtype=np.float32))
    env_a.reset()
    second = env_a._inner.unwrapped.path
    assert second is not first and not np.array_equal(second.xy[-1], first.xy[-1])
    assert second.length == pytest.approx(2.0)
    env_a.close()
    env_b.close()


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="algo must be one of"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="obs_type must be one of"):
        EnvSpec("depth")
    with pytest.raises(ValueError, match="36 x 36"):
        EnvSpec("gray", camera_size=(32, 24))
    with pytest.raises(ValueError, match="steps must be >= 1"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="resample_steps"):
        RandomPathEnv(EnvSpec(), resample_steps=0)
    with pytest.raises(ValueError, match="vec_env must be one of"):
        TrainConfig(vec_env="subproc")


def test_load_policy_needs_its_env_settings(tmp_path):
    (tmp_path / "x.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match=r"x\.json"):
        load_policy(tmp_path / "x.zip")
    (tmp_path / "x.json").write_text(json.dumps({"algo": "a2c", "env": {}}))
    with pytest.raises(ValueError, match="algo must be one of"):
        load_policy(tmp_path / "x.zip")


def test_first_reach():
    rows = [
        {"completed": 0.0, "wall_time": 1.0},
        {"completed": float("nan"), "wall_time": 2.0},
        {"completed": 1.0, "wall_time": 3.0},
        {"completed": 1.0, "wall_time": 4.0},
    ]
    assert first_reach(rows, "completed", 1.0)["wall_time"] == 3.0
    assert first_reach(rows[:2], "completed", 1.0) is None


def test_module_import_does_not_import_torch_and_cli_parses():
    code = (
        "import sys, vpf_gym.rl; assert 'torch' not in sys.modules, 'torch imported'; "
        "assert 'stable_baselines3' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["train", "--algo", "sac", "--obs", "gray", "--steps", "10", "--camera-size", "64", "48"]
    )
    assert (args.algo, args.obs, args.steps, args.camera_size) == ("sac", "gray", 10, [64, 48])
    assert parser.parse_args(["train"]).obs == "state"
    assert parser.parse_args(["train", "--obs", "features"]).obs == "features"
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--algo", "dqn"])


def test_native_training_env_keeps_paths_and_follows_sb3_seeding():
    """make_vec_env's default: the native vector env on random paths from path_options,
    each kept resample_steps steps of its sub-env; seed(s) + reset() seeds sub-env i
    with s + i; episodes are monitored (``episode`` with ``is_success``)."""
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv
    from vpf_gym.rl import make_vec_env

    cfg = TrainConfig(n_envs=3, resample_steps=50, path_options={"length": 2.0})
    venv = make_vec_env(cfg)
    native = venv.venv.venv
    assert isinstance(native, VisualPathFollowVectorEnv) and native.num_envs == 3
    assert native.task.path == "random" and native.task.path_steps == 50
    assert native.max_episode_steps == vpf_gym.MAX_EPISODE_STEPS
    venv.seed(5)
    obs = venv.reset()
    single = gym.make(
        "VisualPathFollow-v1",
        obs_type="state",
        path="random",
        path_options={"length": 2.0},
        randomization=dict(cfg.randomization),
    )
    o, _ = single.reset(seed=6)
    np.testing.assert_allclose(obs[1], o, atol=1e-6)
    assert native.scenes[1].path.length == pytest.approx(2.0)
    episodes = 0
    for _ in range(60):
        _, _, dones, infos = venv.step(np.full((3, 1), 1.0, np.float32))
        episodes += sum("episode" in info and "is_success" in info["episode"] for info in infos)
    assert episodes >= 3
    venv.close()
    single.close()
