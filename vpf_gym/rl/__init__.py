"""Stable-Baselines3 baselines on VisualPathFollow-v1: env factories, training, model I/O.

Importing this package is cheap: Stable-Baselines3 and torch are imported inside the
functions that need them (the ``rl`` extra: ``pip install vpf_gym[rl]``), so
``vpf-gym --help`` works without them.

Observation types (:data:`OBS_TYPES`): ``state``, the simulator's ground truth
``[Z, theta_r, c, v, omega]`` (privileged information, for privileged training; the
default, and what the committed ``models/*_features*`` policies were trained on);
``features``, the same layout with Z, theta_r, c estimated by the vision module from
the camera image (as on the real robot; a render and a vision pass per env step); both
get an MlpPolicy. ``gray`` and ``rgb`` are the camera image (CnnPolicy).

A trained policy is two files with the same stem: ``<name>.zip`` from SB3's
``model.save`` and ``<name>.json``, the :class:`EnvSpec` it was trained with (observation
type, camera size, speed) plus training statistics. :func:`load_policy` reads both, so
an evaluation builds exactly the env the policy expects. The loaded SB3 model has the
SB3 ``predict`` that :func:`vpf_gym.agents.rollout.run_episode` calls, like every other
agent.

Training (:func:`train`) runs on ``path="random"`` (a new seeded random path per reset,
:data:`TRAIN_PATH_OPTIONS`), records one row per finished episode (return, length,
success, env steps, wall time) and, every ``eval_every`` env steps, one deterministic
episode on the ``paper`` path (completion, Z_IAE, theta_IAE, omega_TV): the learning
curves. Wall times exclude the time spent in those paper-path evaluations.

Signs are the env's: Z > 0 when the path crosses the horizon line on the robot's right,
theta_r = robot heading - path heading, c > 0 for left turns; the action is
a = omega / omega_max in [-1, 1] (omega > 0 turns left).

Modules: :mod:`~vpf_gym.rl.config` (observation types, :class:`EnvSpec`,
:class:`TrainConfig`, hyper-parameters), :mod:`~vpf_gym.rl.random_path_env` (the
training envs), :mod:`~vpf_gym.rl.callbacks` (episode log, paper-path evaluations,
progress bar), :mod:`~vpf_gym.rl.training` (:func:`train`),
:mod:`~vpf_gym.rl.policy_io` (the sidecar and the one loader), :mod:`~vpf_gym.cli.train`
(``vpf-gym train``).
"""

from __future__ import annotations

from vpf_gym.rl.callbacks import first_reach
from vpf_gym.rl.config import (
    ALGOS,
    DEFAULT_OBS_TYPE,
    EVAL_SEED_OFFSET,
    IMAGE_OBS_TYPES,
    OBS_HELP,
    OBS_TYPES,
    TRAIN_PATH_OPTIONS,
    TRAIN_RANDOMIZATION,
    TRAIN_REWARD,
    VECTOR_OBS_TYPES,
    EnvSpec,
    TrainConfig,
    default_hyperparams,
    policy_class,
    steps_to_train,
)
from vpf_gym.rl.policy_io import SB3_EXTRA, load_policy, read_policy_meta, require_sb3
from vpf_gym.rl.random_path_env import RandomPathEnv, make_vec_env
from vpf_gym.rl.training import TrainResult, train

__all__ = [
    "ALGOS",
    "DEFAULT_OBS_TYPE",
    "EVAL_SEED_OFFSET",
    "IMAGE_OBS_TYPES",
    "OBS_HELP",
    "OBS_TYPES",
    "SB3_EXTRA",
    "TRAIN_PATH_OPTIONS",
    "TRAIN_RANDOMIZATION",
    "TRAIN_REWARD",
    "VECTOR_OBS_TYPES",
    "EnvSpec",
    "RandomPathEnv",
    "TrainConfig",
    "TrainResult",
    "default_hyperparams",
    "first_reach",
    "load_policy",
    "make_vec_env",
    "policy_class",
    "read_policy_meta",
    "require_sb3",
    "steps_to_train",
    "train",
]
