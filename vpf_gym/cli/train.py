"""``vpf-gym train``: registered by :mod:`vpf_gym.cli` through :func:`register_cli`.

Parsing needs neither Stable-Baselines3 nor torch; running the command checks for them
first (:func:`~vpf_gym.rl.policy_io.require_sb3`) and names the ``rl`` extra if missing.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from vpf_gym.cli.arguments import positive_int
from vpf_gym.rl.config import (
    ALGOS,
    DEFAULT_OBS_TYPE,
    OBS_HELP,
    OBS_TYPES,
    VEC_ENVS,
    TrainConfig,
    steps_to_train,
)
from vpf_gym.rl.policy_io import require_sb3
from vpf_gym.rl.training import train


def _train_cmd(args: argparse.Namespace) -> int:
    size = tuple(args.camera_size) if args.camera_size else None
    cfg = TrainConfig(
        algo=args.algo,
        obs_type=args.obs,
        steps=args.steps,
        seed=args.seed,
        out=args.out,
        camera_size=size,
        threads=args.threads,
        vec_env=args.vec_env,
    )
    cfg.env_spec  # noqa: B018  (validates the camera size before torch is imported)
    require_sb3("vpf-gym train")
    total, per_rollout = steps_to_train(cfg)
    if total != cfg.steps:
        print(
            f"--steps {cfg.steps}: rounded up to {total} steps, a whole number of "
            f"rollouts of {per_rollout}"
        )
        cfg = dataclasses.replace(cfg, steps=total)
    result = train(cfg)
    print(f"{cfg.name}: {result.steps} steps in {result.train_time:.0f} s -> {result.model_path}")
    return 0


def register_cli(subparsers: Any) -> None:
    """Add ``vpf-gym train`` (SB3 PPO/SAC on random paths, see :func:`vpf_gym.rl.train`)."""
    p = subparsers.add_parser(
        "train",
        help="train an SB3 policy (PPO/SAC) on random paths",
        description="Train a Stable-Baselines3 policy on VisualPathFollow-v1 random paths. "
        "benchmarks/train_rl.py runs the same training and also evaluates.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", default="ppo", choices=ALGOS, help="SB3 algorithm")
    p.add_argument("--obs", default=DEFAULT_OBS_TYPE, choices=OBS_TYPES, help=OBS_HELP)
    p.add_argument(
        "--steps",
        type=positive_int,
        default=200_000,
        help="env steps over all envs, rounded up to whole rollouts (PPO on state or "
        "features: 4 envs x 512 steps = 2048)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the model and the envs")
    p.add_argument("--out", default="runs/rl", help="output folder")
    p.add_argument(
        "--camera-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="camera image size [px] (the input of gray/rgb, what the vision module reads "
        "for features); None: 128 x 96",
    )
    p.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads")
    p.add_argument(
        "--vec-env",
        default="native",
        choices=VEC_ENVS,
        help="native: the vector env VisualPathFollowVectorEnv (one process); dummy: SB3's "
        "DummyVecEnv of single envs",
    )
    p.set_defaults(func=_train_cmd)
