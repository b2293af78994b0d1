"""The leaderboard: every agent on the same settings, one row each, run as a sweep.

Settings: the `paper` path at v = 0.1 m/s (reset seed 0), and 10 held-out random
paths (reset seeds 10000-10009, path_options length 4 m, max_curvature 1.8 1/m, the
distribution the RL policies were trained on, with seeds they never saw). Each agent
sees what it was built for: the NMPC and classical agents the camera image (rgb,
through the vision module), each RL policy the observation type recorded next to it
in models/<name>.json. Every (agent, path, seed) is one cell of
vpf_gym.experiments.sweep.run_cells (Ray tasks on --workers CPUs when Ray is installed). Per agent:
the paper-path run's metrics and the command that reproduces it; over the held-out
paths the completion rate with its Wilson 95 % interval and the mean of Z_IAE and
omega_TV over the paths the agent completed, with a 95 % bootstrap interval of the
mean (2000 resamples, seeded); one `vpf-gym sweep` command reproduces those runs.
Writes benchmarks/results/leaderboard.md.

Usage:
  python benchmarks/leaderboard.py [--speed 0.1] [--seed 0] [--random-seeds 10]
                                   [--workers N] [--out benchmarks/results/leaderboard.md]

Flags:
  --speed         forward speed [m/s] of every run
  --seed          reset seed of the paper-path run
  --random-seeds  how many held-out random paths (seeds 10000, 10001, ...)
  --workers       cells at once (default: one per core)
  --out           Markdown file to write
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import shlex

import numpy as np

from vpf_gym.experiments.plotting import format_table
from vpf_gym.experiments.sweep import CellFailure, run_cells
from vpf_gym.experiments.sweep.grid import format_seeds, make_grid, sweep_cell
from vpf_gym.rl import read_policy_meta
from vpf_gym.stats import wilson_interval

CLASSICAL = ["nc", "sc", "fc", "nc_eq", "sc_eq", "fc_eq", "pid", "pure_pursuit", "distilled_fc"]
RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}
HELD_OUT_SEED = 10_000
BOOTSTRAP = 2000  # resamples of the mean's 95 % interval (seeded: the table is reproducible)


def agents() -> list[str]:
    """Every agent on the board: the classical ones, then each saved policy."""
    out = list(CLASSICAL)
    for model in sorted(glob.glob("models/*.zip")):
        _, _, meta = read_policy_meta(model)  # the sidecar models/<name>.json
        out.append(f"{meta['algo']}:{model}")
    return out


def mean_interval(values: list[float], seed: int = 0) -> str:
    """``mean [lo, hi]``: the mean and its 95 % bootstrap percentile interval; ``-``
    for no values."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return "-"
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, a.size, size=(BOOTSTRAP, a.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return f"{a.mean():.3g} [{lo:.3g}, {hi:.3g}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    parser.add_argument("--seed", type=int, default=0, help="reset seed of the paper run")
    parser.add_argument(
        "--random-seeds", type=int, default=10, help="number of held-out random paths"
    )
    parser.add_argument("--workers", type=int, default=None, help="cells at once")
    parser.add_argument(
        "--out", default="benchmarks/results/leaderboard.md", help="Markdown file to write"
    )
    args = parser.parse_args()

    names = agents()
    held_out = [HELD_OUT_SEED + k for k in range(args.random_seeds)]
    random_kwargs = {"path_options": RANDOM_OPTIONS}
    cells = make_grid(names, ["paper"], [args.speed], [args.seed])
    cells += make_grid(names, ["random"], [args.speed], held_out, env_kwargs=random_kwargs)
    results = run_cells(sweep_cell, cells, args.workers, desc="leaderboard", on_error="record")
    failed = [(c, r) for c, r in zip(cells, results, strict=True) if isinstance(r, CellFailure)]
    for cell, failure in failed:
        print(f"failed: {cell[:4]}: {failure.error.splitlines()[0]}")

    rows = []
    for name in names:
        mine = [(c, r) for c, r in zip(cells, results, strict=True) if c[0] == name]
        paper = next((r for c, r in mine if c[1] == "paper"), None)
        if isinstance(paper, CellFailure) or paper is None:
            paper = {}
        runs = [r for c, r in mine if c[1] == "random" and not isinstance(r, CellFailure)]
        done = [r for r in runs if r["completed"]]
        lo, hi = wilson_interval(len(done), len(runs))
        first_cell = mine[0][0]
        obs, size = first_cell[5], first_cell[6].get("camera")
        cmd = (
            f"vpf-gym run --agent {name} --obs {obs} --path paper --speed {args.speed:g} "
            f"--seed {args.seed}"
        )
        if size:
            cmd += f" --camera-size {size['width']} {size['height']}"
        rows.append(
            {
                "agent": name,
                "obs": obs,
                "paper: completed": "yes" if paper.get("completed") else "no",
                "Z_IAE": paper.get("Z_IAE", math.nan),
                "theta_IAE": paper.get("theta_IAE", math.nan),
                "omega_TV": paper.get("omega_TV", math.nan),
                "max_abs_Z": paper.get("max_abs_Z", math.nan),
                "compute_ms": paper.get("compute_median_ms", math.nan),
                "random: completed [95 %]": f"{len(done)}/{len(runs)} [{lo:.2f}, {hi:.2f}]",
                "random: Z_IAE mean [95 %]": mean_interval([r["Z_IAE"] for r in done]),
                "random: omega_TV mean [95 %]": mean_interval([r["omega_TV"] for r in done]),
                "command": f"`{cmd}`",
            }
        )
    seeds = format_seeds(held_out)
    sweep_cmd = shlex.join(
        [
            "vpf-gym", "sweep", "--agents", ",".join(names), "--paths", "random",
            "--speeds", f"{args.speed:g}", "--seeds", seeds,
            "--path-options", json.dumps(RANDOM_OPTIONS),
        ]
    )  # fmt: skip
    text = [
        "# Leaderboard",
        "",
        f"`python benchmarks/leaderboard.py --speed {args.speed:g} --seed {args.seed} "
        f"--random-seeds {args.random_seeds}`",
        "",
        f"`paper`: the paper path at v = {args.speed:g} m/s (reset seed {args.seed}), "
        "reproduced by the row's command. `random`: "
        f"{args.random_seeds} held-out random paths (reset seeds {seeds}, path_options "
        f"{RANDOM_OPTIONS}): the paths completed with the Wilson 95 % interval of the "
        "rate, and the mean Z_IAE and omega_TV over the completed paths with a 95 % "
        f"bootstrap interval of the mean ({BOOTSTRAP} resamples, seed 0); the runs: "
        f"`{sweep_cmd}`. IAE = sum |e| Ts [m s, rad s]; omega_TV = sum "
        "|omega_k - omega_(k-1)| of the measured omega [rad/s]; compute_ms = median agent "
        "time per frame (image to action for rgb). `rgb` agents see the camera image; "
        "`state` agents see the env's ground truth (Z, theta_r, c, v, omega), privileged "
        "information and an easier task than acting from the image; `features` agents see "
        "the same vector with (Z, theta_r, c) estimated from the image by the vision module.",
        "",
        format_table(rows, list(rows[0])),
        "",
    ]
    if failed:
        text += [f"Failed cells (not counted): {[c[:4] for c, _ in failed]}", ""]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
