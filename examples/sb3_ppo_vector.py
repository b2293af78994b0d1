"""Train Stable-Baselines3's PPO on the native vector env, with ``VecMonitor``.

Usage::

    python examples/sb3_ppo_vector.py --steps 20000 --envs 8

``gym.make_vec("VisualPathFollow-v1", num_envs=N)`` gives the native vector env (all
robots in one pymunk space); :class:`vpf_gym.rl.sb3_vec_env.GymnasiumVecEnv` hands it to
SB3, and SB3's ``VecMonitor`` records each episode's return and length. Without the
monitor SB3 logs no ``ep_rew_mean`` and ``evaluate_policy`` warns that the episodes
are not monitored (``vpf-gym train`` wraps it the same way). The agent sees the
``state`` observation (no image rendered) on short random paths, so episodes end
quickly. The defaults show the plumbing in seconds; a policy that follows paths needs
about 150,000 steps (``benchmarks/train_rl.py``).
"""

from __future__ import annotations

import argparse
import warnings

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecMonitor

import vpf_gym  # noqa: F401  (registers the ids)
from vpf_gym.rl.sb3_vec_env import GymnasiumVecEnv

PATH_OPTIONS = {"length": 1.0, "max_curvature": 1.0}  # [m], [1/m]: short episodes


def make_env(envs: int, seed: int) -> VecMonitor:
    """The native vector env of ``envs`` robots on random paths, for SB3, monitored."""
    vec = gym.make_vec(
        "VisualPathFollow-v1",
        num_envs=envs,
        obs_type="state",
        path="random",
        path_options=PATH_OPTIONS,
    )
    env = VecMonitor(GymnasiumVecEnv(vec))
    env.seed(seed)
    return env


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2048, help="env steps to train (all envs)")
    p.add_argument("--envs", type=int, default=4, help="robots in the vector env")
    p.add_argument("--eval-episodes", type=int, default=4, help="episodes to evaluate")
    p.add_argument("--seed", type=int, default=0, help="seed of PPO and the env")
    args = p.parse_args(argv)

    env = make_env(args.envs, args.seed)
    model = PPO(
        "MlpPolicy", env, n_steps=128, batch_size=128, n_epochs=2, seed=args.seed, device="cpu"
    )
    model.learn(total_timesteps=args.steps)
    episodes = len(model.ep_info_buffer)  # filled by VecMonitor
    mean_train = sum(e["r"] for e in model.ep_info_buffer) / max(episodes, 1)
    print(
        f"trained {model.num_timesteps} steps; {episodes} monitored episodes, "
        f"mean return {mean_train:.2f}"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mean, std = evaluate_policy(model, env, n_eval_episodes=args.eval_episodes)
    unmonitored = [w for w in caught if "Monitor" in str(w.message)]
    print(
        f"evaluation: mean return {mean:.2f} +- {std:.2f} over {args.eval_episodes} "
        f"episodes ({len(unmonitored)} monitor warnings)"
    )
    env.close()


if __name__ == "__main__":
    main()
