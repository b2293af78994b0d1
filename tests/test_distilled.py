"""distilled_fc: the NumPy policy against its torch twin, the committed weights in the loop,
and clear errors for missing or corrupt weights files."""

from __future__ import annotations

import itertools
import json
import os
import re

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.agents import Observation
from vpf_gym.agents.distilled import DEFAULT_WEIGHTS, DistilledFC, MLPPolicy, WeightsError
from vpf_gym.agents.registry import make_agent
from vpf_gym.envs.task import TaskSpec
from vpf_gym.experiments.platform import Work, agent_work


def random_policy(seed: int = 0, hidden: tuple[int, ...] = (32, 32)) -> MLPPolicy:
    rng = np.random.default_rng(seed)
    inputs = ("Z", "theta_r", "curvature", "speed", "prev_omega")
    sizes = [len(inputs), *hidden, 1]
    ws = [rng.normal(0, 1 / np.sqrt(a), (b, a)) for a, b in itertools.pairwise(sizes)]
    bs = [rng.normal(0, 0.3, b) for b in sizes[1:]]
    lo = np.array([-0.1, -0.8, -5.0, 0.05, -2.0])
    hi = np.array([0.1, 0.8, 5.0, 0.2, 2.0])
    return MLPPolicy(ws, bs, inputs, rng.normal(0, 0.01, 5), rng.uniform(0.05, 2, 5), lo, hi, 2.0)


def test_numpy_forward_matches_torch_forward_on_random_inputs() -> None:
    torch = pytest.importorskip("torch")
    from vpf_gym.agents.distilled.training import from_torch, to_torch

    policy = random_policy()
    rng = np.random.default_rng(1)
    # Inputs inside and beyond the clip ranges (the clipping is part of the function).
    x = rng.uniform(-1, 1, (500, 5)) * np.array([0.2, 1.5, 8.0, 0.3, 3.0])
    net = to_torch(policy)
    with torch.no_grad():
        ref = net(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(policy.forward(x), ref, rtol=1e-12, atol=1e-12)
    per_frame = np.array([policy(list(row)) for row in x])  # the agent's fast path
    np.testing.assert_allclose(per_frame, ref, rtol=1e-10, atol=1e-12)
    back = from_torch(net, policy)
    np.testing.assert_array_equal(back.forward(x), policy.forward(x))


def test_save_load_round_trip(tmp_path) -> None:
    policy = random_policy(2, (8,))
    f = tmp_path / "p.npz"
    policy.save(str(f))
    x = np.random.default_rng(3).normal(size=(20, 5))
    np.testing.assert_array_equal(MLPPolicy.load(str(f)).forward(x), policy.forward(x))


def test_the_agent_feeds_the_policy_what_it_sees() -> None:
    policy = random_policy(4)
    agent = DistilledFC(TaskSpec.create(0.1), weights=policy)
    agent.hold_command(0.3)
    o = Observation(0.02, -0.1, 1.5, True)
    assert agent.features(o) == [0.02, -0.1, 1.5, 0.1, 0.3]
    assert agent.decide(o) == pytest.approx(
        policy.forward(np.array([[0.02, -0.1, 1.5, 0.1, 0.3]]))[0]
    )


def test_frame_and_speed_policy_sees_the_same_inputs() -> None:
    full = random_policy(5)
    four = MLPPolicy(
        [full.weights[0][:, :4], *full.weights[1:]],
        full.biases,
        full.inputs[:4],
        full.x_mean[:4],
        full.x_std[:4],
        full.x_low[:4],
        full.x_high[:4],
        full.out_scale,
    )
    agent = DistilledFC(TaskSpec.create(0.2), weights=four)
    o = Observation(-0.03, 0.2, -0.7, True)
    assert agent.decide(o) == pytest.approx(four.forward(np.array([[-0.03, 0.2, -0.7, 0.2]]))[0])


def test_missing_weights_name_the_file(tmp_path) -> None:
    missing = tmp_path / "nothing_here.npz"
    with pytest.raises(WeightsError, match=re.escape(str(missing))):
        DistilledFC(TaskSpec.create(0.1), weights=str(missing))


@pytest.mark.parametrize(
    "content", [b"not a zip file at all", None], ids=["garbage", "missing-layer"]
)
def test_corrupt_weights_name_the_file(tmp_path, content) -> None:
    bad = tmp_path / "broken_weights.npz"
    if content is None:  # a valid npz with a layer missing
        arrays = random_policy().arrays()
        del arrays["W1"]
        np.savez(bad, **arrays)
    else:
        bad.write_bytes(content)
    env = gym.make("VisualPathFollow-v1", obs_type="features")
    with pytest.raises(WeightsError, match=re.escape(str(bad))):
        make_agent("distilled_fc", env, weights=str(bad))


def test_committed_weights_have_their_sidecar() -> None:
    policy = MLPPolicy.load(DEFAULT_WEIGHTS)
    with open(os.path.splitext(DEFAULT_WEIGHTS)[0] + ".json", encoding="utf-8") as f:
        meta = json.load(f)
    assert list(policy.inputs) == meta["inputs"] and list(policy.hidden) == meta["hidden"]
    assert not set(meta["data"]["random_paths"]["reset_seeds"]) & set(range(10_000, 10_010))


def test_make_agent_follows_the_paper_path_from_images() -> None:
    """The committed weights, the paper path at 0.1 m/s, rgb observations: completed."""
    from vpf_gym.experiments.evaluation import run_episode

    env = gym.make("VisualPathFollow-v1", obs_type="rgb", speed=0.1, path="paper")
    agent = make_agent("distilled_fc", env)
    assert isinstance(agent, DistilledFC)
    trace = run_episode(env, agent, seed=0)
    assert trace.success
    assert np.max(np.abs(trace["Z"])) < 0.06  # [m] FC's own run stays within 0.041 m
    assert agent.counters["not_visible"] == 0
    assert agent_work(agent) == Work(evaluations=1)  # one policy evaluation, no SQP


def test_dagger_rows_are_the_teachers_commands_on_the_frames_it_saw() -> None:
    """beta = 1: the teacher drives, and its commands are the labels, frame by frame, as
    its own episode gives them; beta = 0: the student drives (another trajectory)."""
    import gymnasium as gym

    from vpf_gym.agents.baselines import PIDController, PurePursuit
    from vpf_gym.agents.distilled.dagger import mixture_rollout
    from vpf_gym.agents.rollout import run_episode

    def env():
        return gym.make("VisualPathFollow-v1", path="s_curve", speed=0.2, obs_type="features")

    e = env()
    x, y, completed = mixture_rollout(
        e, PIDController.from_env(e), None, 3, 1.0, np.random.default_rng(0)
    )
    trace = run_episode(env(), PIDController.from_env(e), seed=3)
    visible = trace["path_visible"][:-1] > 0  # the frames decided on, before each step
    assert x.shape == (int(visible.sum()), 5) and completed == trace.success
    # the env commands the float32 action: equal to its rounding
    np.testing.assert_allclose(y, trace["omega_cmd"][1:][visible], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(x[1:, 4], y[:-1])  # the previous command sent
    with pytest.raises(ValueError, match="beta"):
        mixture_rollout(e, PIDController.from_env(e), None, 3, 1.5, np.random.default_rng(0))
    x0, y0, _ = mixture_rollout(
        e, PIDController.from_env(e), PurePursuit.from_env(e), 3, 0.0, np.random.default_rng(0)
    )
    assert x0.shape[0] > 0 and not np.array_equal(x0[:, :3], x[: len(x0), :3])
