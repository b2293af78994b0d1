"""The train loop: one SB3 run on random paths, saved as a policy, its sidecar and curves."""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Mapping
from typing import Any

from vpf_gym.rl.callbacks import Clock, EpisodeLog, PaperEval, ProgressBar, write_csv
from vpf_gym.rl.config import TRAIN_REWARD, TrainConfig, policy_class, steps_to_train
from vpf_gym.rl.random_path_env import make_vec_env


@dataclasses.dataclass
class TrainResult:
    """Where a run wrote its outputs, and its wall time [s] (without paper-path evals)."""

    model_path: str
    episodes_csv: str
    evals_csv: str
    train_time: float  # [s]
    steps: int


def train(cfg: TrainConfig) -> TrainResult:
    """Train ``cfg.algo`` on random paths; write ``<out>/<name>.zip``, ``.json``,
    ``_episodes.csv``, ``_paper_evals.csv`` and ``checkpoints/``. Seeded by ``cfg.seed``."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        ConvertCallback,
    )

    torch.set_num_threads(cfg.threads)
    os.makedirs(cfg.out, exist_ok=True)
    venv = make_vec_env(cfg)
    params = cfg.params
    algo_cls = {"ppo": PPO, "sac": SAC}[cfg.algo]
    model = algo_cls(
        policy_class(cfg.obs_type), venv, seed=cfg.seed, verbose=0, device="cpu", **params
    )

    clock = Clock()
    episodes = EpisodeLog(clock)
    paper_env = cfg.env_spec.make("paper")
    evals = PaperEval(paper_env, cfg.eval_every, clock)
    callbacks = [
        ConvertCallback(episodes),
        ConvertCallback(evals),
        CheckpointCallback(
            save_freq=max(cfg.checkpoint_every // venv.num_envs, 1),
            save_path=os.path.join(cfg.out, "checkpoints"),
            name_prefix=cfg.name,
        ),
    ]
    bar = ProgressBar(steps_to_train(cfg)[0], cfg.name) if cfg.progress_bar else None
    if bar is not None:
        callbacks.append(ConvertCallback(bar))
    clock.start = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.steps, callback=CallbackList(callbacks))
    finally:
        if bar is not None:
            bar.bar.close()
    train_time = clock.elapsed()
    if not evals.rows or evals.rows[-1]["timesteps"] != model.num_timesteps:
        evals.evaluate(model)  # the final policy's point on the curve

    stem = os.path.join(cfg.out, cfg.name)
    model.save(stem + ".zip")
    meta = {
        "algo": cfg.algo,
        "env": cfg.env_spec.to_dict(),
        "seed": cfg.seed,
        "steps": int(model.num_timesteps),
        "n_envs": venv.num_envs,
        "vec_env": cfg.vec_env,
        "train_time_s": round(train_time, 1),
        "torch_threads": cfg.threads,
        "path_options": dict(cfg.path_options),
        "resample_steps": cfg.resample_steps,
        "randomization": dict(cfg.randomization),
        "reward": {**TRAIN_REWARD, **dict(cfg.reward)},
        "hyperparams": _jsonable(params),
    }
    with open(stem + ".json", "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2)
    write_csv(stem + "_episodes.csv", EpisodeLog.FIELDS, episodes.rows)
    write_csv(stem + "_paper_evals.csv", PaperEval.FIELDS, evals.rows)
    venv.close()
    paper_env.close()
    return TrainResult(
        stem + ".zip",
        stem + "_episodes.csv",
        stem + "_paper_evals.csv",
        train_time,
        int(model.num_timesteps),
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return repr(value)
