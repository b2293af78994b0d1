"""The leaderboard: every agent on the same settings, one row each.

Settings: the `paper` path at v = 0.1 m/s (reset seed 0), and 10 held-out random
paths (reset seeds 10000-10009, path_options length 4 m, max_curvature 1.8 1/m, the
distribution the RL policies were trained on, with seeds they never saw). Each agent
sees what it was built for: the NMPC and classical agents the camera image (rgb,
through the vision module), each RL policy the observation type recorded next to it
in models/<name>.json. Writes benchmarks/results/leaderboard.md with, per row, the
command that reproduces the paper-path numbers.

Usage:
  python benchmarks/leaderboard.py [--speed 0.1] [--seed 0] [--random-seeds 10]
                                   [--out benchmarks/results/leaderboard.md]

Flags:
  --speed         forward speed [m/s] of every run
  --seed          reset seed of the paper-path run
  --random-seeds  how many held-out random paths (seeds 10000, 10001, ...)
  --out           Markdown file to write
"""

from __future__ import annotations

import argparse
import glob
import os

import numpy as np

from vpf_gym.experiments import episode
from vpf_gym.metrics import episode_metrics
from vpf_gym.plotting import format_table
from vpf_gym.rl import read_policy_meta

CLASSICAL = ["nc", "sc", "fc", "nc_eq", "sc_eq", "fc_eq", "pid", "pure_pursuit"]
RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}
HELD_OUT_SEED = 10_000


def entries() -> list[tuple[str, str, dict]]:
    """(agent spec, obs type, env kwargs) for every agent on the board."""
    out = [(name, "rgb", {}) for name in CLASSICAL]
    for model in sorted(glob.glob("models/*.zip")):
        _, spec, meta = read_policy_meta(model)  # the sidecar models/<name>.json
        size = spec.camera_size
        kwargs = {"camera": {"width": size[0], "height": size[1]}} if size else {}
        out.append((f"{meta['algo']}:{model}", spec.obs_type, kwargs))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the paper run")
    parser.add_argument(
        "--random-seeds", type=int, default=10, help="number of held-out random paths"
    )
    parser.add_argument(
        "--out", default="benchmarks/results/leaderboard.md", help="Markdown file to write"
    )
    args = parser.parse_args()

    rows = []
    for spec, obs, env_kwargs in entries():
        trace, _, _ = episode(spec, args.speed, args.seed, obs, env_kwargs=env_kwargs)
        paper = episode_metrics(trace)
        held_out = [
            episode_metrics(
                episode(
                    spec,
                    args.speed,
                    HELD_OUT_SEED + k,
                    obs,
                    path="random",
                    env_kwargs={**env_kwargs, "path_options": RANDOM_OPTIONS},
                )[0]
            )
            for k in range(args.random_seeds)
        ]
        cmd = (
            f"vpf-gym run --agent {spec} --obs {obs} --path paper --speed {args.speed:g} "
            f"--seed {args.seed}"
        )
        if env_kwargs:
            cmd += " --camera-size {width} {height}".format(**env_kwargs["camera"])
        rows.append(
            {
                "agent": spec,
                "obs": obs,
                "paper: completed": int(paper["completed"]),
                "Z_IAE": paper["Z_IAE"],
                "theta_IAE": paper["theta_IAE"],
                "omega_TV": paper["omega_TV"],
                "max_abs_Z": paper["max_abs_Z"],
                "compute_ms": paper.get("compute_median_ms", float("nan")),
                "random: completed": float(np.mean([m["completed"] for m in held_out])),
                "random: Z_IAE": float(np.mean([m["Z_IAE"] for m in held_out])),
                "command": f"`{cmd}`",
            }
        )
        print(rows[-1])
    text = [
        "# Leaderboard",
        "",
        f"`python benchmarks/leaderboard.py --speed {args.speed:g} --seed {args.seed} "
        f"--random-seeds {args.random_seeds}`",
        "",
        f"`paper` path at v = {args.speed:g} m/s (reset seed {args.seed}); `random`: the mean "
        f"over {args.random_seeds} held-out random paths (reset seeds {HELD_OUT_SEED}..., "
        f"path_options {RANDOM_OPTIONS}). IAE = sum |e| Ts [m s, rad s]; omega_TV = sum "
        "|omega_k - omega_(k-1)| of the measured omega [rad/s]; compute_ms = median agent "
        "time per frame (image to action for rgb). `rgb` agents see the camera image; "
        "`state` agents see the env's ground truth (Z, theta_r, c, v, omega), privileged "
        "information and an easier task than acting from the image; `features` agents see "
        "the same vector with (Z, theta_r, c) estimated from the image by the vision module.",
        "",
        format_table(rows, list(rows[0])),
        "",
    ]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))


if __name__ == "__main__":
    main()
