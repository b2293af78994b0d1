"""Train RLlib's PPO on ``VisualPathFollow-v1``, named by its Gymnasium id.

Usage (in a venv of its own: ``ray[rllib]`` pins its own gymnasium, see the README)::

    python examples/rllib_ppo.py --iterations 1

It shows that the env is a plain Gymnasium env to RLlib: no wrapper class and no
``tune.register_env``, only the id and its keyword arguments as ``env_config``. Each
iteration samples ``--batch`` env steps on ``--env-runners`` Ray actors (0: in this
process), runs PPO's update, and prints the iteration's metrics. The defaults (the
``state`` observation, no image rendered; small batch and network) take seconds on a
CPU; they show the plumbing, not a trained policy.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

# RLlib's env runners are separate processes that never ran ``import vpf_gym``, so a bare
# "VisualPathFollow-v1" is unknown there. Gymnasium's "module:id" form imports the module
# (which registers the id) inside gym.make / gym.make_vec, in whichever process calls it.
ENV_ID = "vpf_gym:VisualPathFollow-v1"


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Train for ``--iterations`` and return each iteration's result dict."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=1, help="PPO iterations")
    parser.add_argument("--env-runners", type=int, default=1, help="sampling actors")
    parser.add_argument("--batch", type=int, default=400, help="env steps per iteration")
    parser.add_argument("--obs-type", default="state", help="state, features, rgb, ...")
    parser.add_argument("--seed", type=int, default=0, help="seeds envs and networks")
    args = parser.parse_args(argv)

    if not ray.is_initialized():  # a caller (e.g. a test) may have started Ray already
        ray.init(num_cpus=1 + args.env_runners, include_dashboard=False)
    config = (
        PPOConfig()
        .environment(ENV_ID, env_config={"obs_type": args.obs_type, "path": "paper"})
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=1)
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(100, args.batch),
            num_epochs=2,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[32, 32]))
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    results = []
    try:
        for _ in range(args.iterations):
            result = algo.train()
            runners = result["env_runners"]
            ret = runners.get("episode_return_mean", math.nan)  # absent: no episode ended
            print(
                f"iteration {result['training_iteration']}: "
                f"{runners['num_env_steps_sampled_lifetime']:.0f} env steps, "
                f"{runners.get('num_episodes_lifetime', 0):.0f} episodes, return mean {ret:.2f}"
            )
            results.append(result)
    finally:
        algo.stop()
    return results


if __name__ == "__main__":
    main()
