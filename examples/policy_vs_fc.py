"""An RL policy against FC on the leaderboard's protocol.

Usage::

    python examples/policy_vs_fc.py --policy ppo:features_best --random-paths 10

The protocol of ``benchmarks/leaderboard.py`` (``benchmarks/results/leaderboard.md``):
each agent sees what it was built for (FC the camera image through the vision module,
a policy the observation type in its JSON sidecar), on the ``paper`` path at 0.1 m/s
(reset seed 0) and on held-out random paths (reset seeds 10000, 10001, ...; length
4 m, curvature up to 1.8 1/m, the distribution the policies were trained on, with
seeds they never saw). Per agent: the paper run's Z_IAE and omega_TV, and over the
random paths the completion rate with its Wilson 95 % interval and the mean Z_IAE of
the completed ones. The policy is one shipped with the package (``ppo:features_best``,
``ppo:features_smooth``, ``ppo:gray``) or a path to a trained ``.zip``. With
``--random-paths 10`` the rows are the leaderboard's.
"""

from __future__ import annotations

import argparse

import numpy as np

from vpf_gym.experiments.evaluation import run_cell
from vpf_gym.experiments.sweep.grid import agent_obs
from vpf_gym.metrics import episode_metrics
from vpf_gym.stats import wilson_interval

SPEED = 0.1  # [m/s]
PAPER_SEED = 0
FIRST_HELD_OUT_SEED = 10_000
RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}  # [m], [1/m]


def evaluate(agent: str, random_paths: int) -> dict[str, object]:
    """One leaderboard row of ``agent``: the paper run and the held-out random paths."""
    (obs,), env_kwargs = agent_obs(agent, None)  # a policy's from its sidecar, else rgb
    env = {"speed": SPEED, "obs_type": obs, **env_kwargs}
    trace, _ = run_cell(agent, {**env, "path": "paper"}, PAPER_SEED)
    paper = episode_metrics(trace)
    runs = []
    for seed in range(FIRST_HELD_OUT_SEED, FIRST_HELD_OUT_SEED + random_paths):
        random_path = {**env, "path": "random", "path_options": RANDOM_OPTIONS}
        trace, _ = run_cell(agent, random_path, seed)
        runs.append(episode_metrics(trace))
    done = [r for r in runs if r["completed"]]
    lo, hi = wilson_interval(len(done), len(runs))
    return {
        "agent": agent,
        "obs": obs,
        "paper completed": bool(paper["completed"]),
        "paper Z_IAE": paper["Z_IAE"],
        "paper omega_TV": paper["omega_TV"],
        "random completed": f"{len(done)}/{len(runs)} [{lo:.2f}, {hi:.2f}]",
        "random Z_IAE mean": float(np.mean([r["Z_IAE"] for r in done])) if done else np.nan,
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="ppo:features_best", help="shipped name or <algo>:<zip>")
    p.add_argument("--random-paths", type=int, default=10, help="held-out random paths")
    args = p.parse_args(argv)

    rows = [evaluate(agent, args.random_paths) for agent in ("fc", args.policy)]
    print("| " + " | ".join(rows[0]) + " |")
    print("|" + "---|" * len(rows[0]))
    for row in rows:
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in row.values()]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
