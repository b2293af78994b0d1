"""RL over training seeds: one cell per (algorithm, observation, seed), evaluated alike.

:func:`train_cell` trains one seeded SB3 run (:func:`vpf_gym.rl.train`) and
:func:`evaluation_cells` lists the evaluation episodes of every trained policy and of
the reference agents; both run through :func:`vpf_gym.sweep.run_cells` (Ray tasks when
Ray is installed), so a crash or Ctrl-C loses no finished run and ``resume`` picks up.
:func:`summarise_seeds` reports, per configuration and setting, the interquartile mean
over seeds with a 95 % percentile-bootstrap interval (:mod:`vpf_gym.stats`) and the
completion rate with a Wilson interval over all its episodes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from vpf_gym.stats import bootstrap_interval, iqm, wilson_interval

# (algorithm, obs type, env steps, camera size or None): the configurations trained.
# Budgets follow the single-seed study (benchmarks/results/rl.md, earlier env): PPO on
# vectors reached FC's Z IAE at 80-120k steps, SAC completed the paper path at 20k, PPO
# on 64 x 48 grey images at 425k.
CONFIGS: tuple[tuple[str, str, int, tuple[int, int] | None], ...] = (
    ("ppo", "state", 150_000, None),
    ("ppo", "features", 150_000, None),
    ("sac", "state", 30_000, None),
    ("sac", "features", 30_000, None),
    ("ppo", "gray", 250_000, (64, 48)),
)
SPEEDS = (0.05, 0.1, 0.2)  # [m/s] paper path
HELD_OUT = tuple(range(10_000, 10_010))  # reset seeds of the held-out random paths
RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}  # the training distribution
METRICS = ("Z_IAE", "theta_IAE", "omega_TV")


def run_name(algo: str, obs: str, seed: int) -> str:
    """``ppo_state_seed3``: the file stem of one training run."""
    return f"{algo}_{obs}_seed{seed}"


def train_cell(
    algo: str, obs: str, seed: int, steps: int, camera_size: Sequence[int] | None, out: str
) -> dict[str, Any]:
    """Train one seeded run into ``out/<run_name>/``; its model path, steps and time."""
    from vpf_gym.rl import TrainConfig, train

    cfg = TrainConfig(
        algo=algo,
        obs_type=obs,
        steps=int(steps),
        seed=int(seed),
        camera_size=tuple(camera_size) if camera_size else None,  # type: ignore[arg-type]
        out=os.path.join(out, run_name(algo, obs, seed)),
        progress_bar=False,
        tag=f"seed{seed}",
        eval_every=25_000,
        # the study's runs were trained on SB3's DummyVecEnv over RandomPathEnv (before
        # the native vector env became the default); kept so that every seed is alike
        vec_env="dummy",
    )
    result = train(cfg)
    return {
        "algo": algo,
        "obs": obs,
        "seed": int(seed),
        "model": result.model_path,
        "steps": int(result.steps),
        "train_time": float(result.train_time),
    }


def evaluation_cells(
    agents: Sequence[tuple[str, str, Mapping[str, Any]]],
) -> list[tuple[Any, ...]]:
    """:func:`vpf_gym.sweep.grid.sweep_cell` arguments for every agent and setting.

    ``agents``: (agent spec, obs type, env kwargs). Settings: the paper path at each of
    :data:`SPEEDS`; at 0.1 m/s with the paper's platform latency (``paper_pc``); the
    :data:`HELD_OUT` random paths at 0.1 m/s. Episodes start from the task's start
    (reset seed 0 on the fixed path): the spread comes from the training seeds.
    """
    cells: list[tuple[Any, ...]] = []
    for agent, obs, kwargs in agents:
        for speed in SPEEDS:
            cells.append((agent, "paper", speed, 0, "none", obs, dict(kwargs)))
        cells.append((agent, "paper", 0.1, 0, "paper_pc", obs, dict(kwargs)))
        random_kwargs = {**kwargs, "path_options": RANDOM_OPTIONS}
        for seed in HELD_OUT:
            cells.append((agent, "random", 0.1, seed, "none", obs, random_kwargs))
    return cells


def setting(row: Mapping[str, Any]) -> str:
    """The evaluation setting of a result row: ``paper 0.1 m/s``, ``... paper_pc``, ``held-out``."""
    if row["path"] == "random":
        return "held-out random x10"
    label = f"paper {row['speed']:g} m/s"
    return label + (f", {row['platform']}" if row["platform"] != "none" else "")


def summarise_seeds(
    rows: Sequence[Mapping[str, Any]], config_of: Mapping[str, str]
) -> list[dict[str, Any]]:
    """Per (configuration, setting): completion rate [Wilson 95 %] over all episodes and,
    per metric, the IQM over seeds of the per-seed mean over *completed* episodes (a run
    that loses the path early has a small IAE) with a 95 % bootstrap interval.

    ``config_of`` maps an agent spec to its configuration label (all seeds of one
    configuration share a label; a reference agent is its own configuration).
    """
    groups: dict[tuple[str, str], dict[str, list[Mapping[str, Any]]]] = {}
    for row in rows:
        key = (config_of[row["agent"]], setting(row))
        groups.setdefault(key, {}).setdefault(row["agent"], []).append(row)
    out = []
    for (config, where), per_agent in groups.items():
        episodes = [r for runs in per_agent.values() for r in runs]
        done = sum(bool(r["completed"]) for r in episodes)
        lo, hi = wilson_interval(done, len(episodes))
        summary: dict[str, Any] = {
            "config": config,
            "setting": where,
            "seeds": len(per_agent),
            "episodes": len(episodes),
            "completed": done / len(episodes),
            "completed_ci": (lo, hi),
        }
        for metric in METRICS:
            # over completed episodes: a run that lost the path early has a small IAE
            per_seed = [
                _mean([r[metric] for r in runs if r["completed"]]) for runs in per_agent.values()
            ]
            summary[metric] = iqm(per_seed)
            summary[f"{metric}_ci"] = bootstrap_interval(per_seed)
        out.append(summary)
    return out


def _mean(values: Sequence[float]) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(finite) / len(finite) if finite else math.nan
