"""PPO's training wall time to reach FC's Z_IAE on the paper path, per training VecEnv.

FC's target: ``make_agent("fc", env)`` on ``rgb`` images at 0.1 m/s, one deterministic
episode on the paper path (seed 0, no start randomization): its completion and Z_IAE.
PPO: :class:`vpf_gym.rl.TrainConfig`'s defaults (``state`` obs, 0.1 m/s, 4 envs x 512
steps per rollout, random training paths kept 1,000 steps), trained with
``vec_env="native"`` (the vector env, the default) and ``"dummy"`` (SB3's DummyVecEnv of
single envs) from the same seed. After every ``eval_every`` env steps one
deterministic paper-path episode (as :class:`vpf_gym.rl.callbacks.PaperEval`); "reached"
is the first evaluation that completes as FC does *and* has Z_IAE <= FC's (the last
column of benchmarks/results/rl.md), and the run stops there. Wall time is training
time without the evaluations (``Clock``), 1 torch thread. The two VecEnvs draw the same
distributions from different random streams, so their runs are not step-identical.

Used by ``benchmarks/throughput.py --ppo``; alone: ``python benchmarks/ppo_reach.py``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.metrics import episode_metrics
from vpf_gym.rl import EnvSpec, TrainConfig, make_vec_env
from vpf_gym.rl.callbacks import Clock


def fc_target(speed: float = 0.1) -> dict[str, float]:
    """FC on rgb images on the paper path: ``completed`` and ``Z_IAE`` [m s]."""
    env = EnvSpec("rgb", speed).make("paper")
    m = episode_metrics(run_episode(env, make_agent("fc", env), seed=0))
    env.close()
    return {"completed": float(m["completed"]), "Z_IAE": float(m["Z_IAE"])}


def ppo_reach(
    vec_env: str,
    target: dict[str, float],
    seed: int = 0,
    max_steps: int = 200_000,
    eval_every: int = 2_048,
) -> dict[str, Any]:
    """Train PPO on ``state`` until it reaches ``target``; the wall time [s] and steps."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import ConvertCallback

    torch.set_num_threads(1)
    cfg = TrainConfig(obs_type="state", seed=seed, vec_env=vec_env, steps=max_steps)
    venv = make_vec_env(cfg)
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", **cfg.params)
    paper = cfg.env_spec.make("paper")
    clock = Clock()
    state: dict[str, Any] = {"next_at": eval_every, "reached": None, "evals": 0}

    def callback(locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        if model.num_timesteps < state["next_at"]:
            return True
        state["next_at"] += eval_every
        t0 = time.perf_counter()
        m = episode_metrics(run_episode(paper, model, seed=0))
        clock.paused += time.perf_counter() - t0
        state["evals"] += 1
        if m["completed"] >= target["completed"] - 1e-9 and m["Z_IAE"] <= target["Z_IAE"]:
            state["reached"] = {
                "wall_time_s": clock.elapsed(),
                "steps": int(model.num_timesteps),
                "Z_IAE": float(m["Z_IAE"]),
            }
            return False
        return True

    clock.start = time.perf_counter()
    model.learn(total_timesteps=max_steps, callback=ConvertCallback(callback))
    total = clock.elapsed()
    venv.close()
    paper.close()
    return {
        "vec_env": vec_env,
        "reached": state["reached"],
        "train_time_s": total,
        "steps": int(model.num_timesteps),
        "evals": state["evals"],
    }


def markdown(target: dict[str, float], runs: list[dict[str, Any]], seed: int) -> list[str]:
    """The throughput.md section of :func:`ppo_reach` results."""
    lines = [
        "## PPO: training wall time to reach FC's Z_IAE on the paper path",
        "",
        f"FC on rgb at 0.1 m/s: completed {target['completed']:g}, Z_IAE "
        f"{target['Z_IAE']:.3f} m s. PPO on `state` (TrainConfig defaults, seed {seed}, 4 "
        "envs, 1 torch thread), a deterministic paper-path episode after every rollout "
        "(2,048 env steps); reached = the first that completes with Z_IAE <= FC's; wall "
        "time without the evaluations. Goal: <= 20 s.",
        "",
        "| training VecEnv | reached at [s] | env steps | Z_IAE then [m s] | steps/s of training |",
        "|---|---|---|---|---|",
    ]
    names = {"native": "native vector env (GymnasiumVecEnv)", "dummy": "SB3 DummyVecEnv"}
    for run in runs:
        rate = run["steps"] / max(run["train_time_s"], 1e-9)
        r = run["reached"]
        if r is None:
            cells = f"not within {run['steps']:,} steps ({run['train_time_s']:.0f} s) | - | -"
        else:
            cells = f"{r['wall_time_s']:.1f} | {r['steps']:,} | {r['Z_IAE']:.3f}"
        lines.append(f"| {names[run['vec_env']]} | {cells} | {rate:,.0f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=200_000)
    args = parser.parse_args()
    target = fc_target()
    runs = [ppo_reach(v, target, args.seed, args.max_steps) for v in ("native", "dummy")]
    print("\n".join(markdown(target, runs, args.seed)))


if __name__ == "__main__":
    main()
