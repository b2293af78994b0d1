"""Stable-Baselines3 baselines on VisualPathFollow-v1, measured against the paper's FC.

Two subcommands:

``train`` trains one policy (PPO or SAC; on ``state``, the ground-truth vector, or
``features``, the same vector estimated by the vision module, with SB3's MlpPolicy, or
on camera images with its CnnPolicy) on seeded random paths with
:func:`vpf_gym.rl.train`, then copies the policy, its env settings (JSON) and its
learning curves (CSV, binned by 5,000 env steps, and the paper-path evaluations) to
``--models`` and draws the curves (episode return and success rate against env steps
and wall time, plus the periodic deterministic episode on the paper path) to
``benchmarks/results/rl_<name>.png``. Checkpoints stay in ``--run-dir``.

``evaluate`` loads committed policies (no retraining) and rolls each of them, and FC
(``make_agent("fc", env)``) with the same observation type and camera, on the ``paper``
path at 0.1 m/s and on held-out random paths (reset seeds from 10_000, the training
path generator and options, no start randomization), with the paper's metrics
(:func:`vpf_gym.metrics.episode_metrics`). It writes the table between the markers
in ``benchmarks/results/rl.md`` (the rest of that file is left alone) and reports the
training wall time at which each policy first completed the paper path, FC's
completion rate there being 1 (a single deterministic episode).

The committed ``models/*_features*`` policies were trained on the ground-truth vector,
which is now called ``state`` (their sidecars say so; the file names predate the
rename): ``--obs state`` retrains them, under the name ``<algo>_state...``.

Usage:
  python benchmarks/train_rl.py train --algo ppo --obs state --steps 300000 --seed 0
  python benchmarks/train_rl.py train --algo sac --obs state --steps 100000 --seed 0
  python benchmarks/train_rl.py train --algo ppo --obs gray --camera-size 64 48 --steps 500000
  python benchmarks/train_rl.py evaluate --episodes 20
  python benchmarks/train_rl.py train --help     # every flag, with defaults

Train flags:
  --algo          ppo or sac
  --obs           state | features (MlpPolicy) | gray | rgb (CnnPolicy); default state
  --steps         env steps over all parallel envs
  --seed          seed of the model and of the training envs (env i is seeded seed + i)
  --n-envs        parallel envs in one process (default: 4 for PPO, 1 for SAC)
  --camera-size   W H camera image size [px] for gray/rgb and features (default 128 96)
  --eval-every    env steps between the deterministic paper-path episodes of the curve
  --checkpoint-every  env steps between checkpoints (in --run-dir/<name>/checkpoints)
  --resample-steps    env steps a random training path is kept (TaskConfig.path_steps)
  --vec-env           native (VisualPathFollowVectorEnv, default) or dummy (DummyVecEnv)
  --threads       torch CPU threads
  --reward-lateral, --reward-action-change, --reward-path-lost
                  training reward weights (RewardConfig fields)
  --tag           suffix of the policy name, <algo>_<obs>_<tag> (variants of one setup)
  --run-dir       scratch folder for the run (checkpoints); not committed
  --models        folder the final policy, JSON and curves are copied to
  --results       folder of the learning-curve PNG
Evaluate flags:
  --models        folder with <name>.zip + <name>.json policies (all of them are evaluated)
  --names         evaluate only these policy names (e.g. ppo_features)
  --episodes      held-out random paths per policy (seeds 10000, 10001, ...)
  --speed         forward speed [m/s] of the evaluation (training used 0.1)
  --out           Markdown file whose marked section receives the table
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import shutil
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.metrics import episode_metrics
from vpf_gym.rl import (
    ALGOS,
    DEFAULT_OBS_TYPE,
    EVAL_SEED_OFFSET,
    OBS_HELP,
    OBS_TYPES,
    TRAIN_REWARD,
    EnvSpec,
    TrainConfig,
    first_reach,
    load_policy,
    train,
)

BEGIN, END = "<!-- train_rl.py evaluate: begin -->", "<!-- train_rl.py evaluate: end -->"
METRICS = ("completed", "progress", "Z_IAE", "theta_IAE", "v_TV", "omega_TV", "max_abs_Z")


# ------------------------------------------------------------------------- train
def read_csv(filename: str) -> list[dict[str, float]]:
    with open(filename, encoding="utf-8") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_binned_curve(episodes: list[dict[str, float]], filename: str, width: int = 5_000) -> None:
    """Episodes finished in each bin of ``width`` env steps: count, mean return, success
    rate, mean length, and the training wall time [s] at the bin's last episode."""
    bins: dict[int, list[dict[str, float]]] = {}
    for e in episodes:
        bins.setdefault(int(e["timesteps"] // width), []).append(e)
    with open(filename, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["timesteps_end", "wall_time", "episodes", "mean_return", "success_rate", "mean_length"]
        )
        for b, rows in sorted(bins.items()):
            writer.writerow(
                [
                    (b + 1) * width,
                    f"{rows[-1]['wall_time']:.1f}",
                    len(rows),
                    f"{np.mean([r['return'] for r in rows]):.3f}",
                    f"{np.mean([r['success'] for r in rows]):.3f}",
                    f"{np.mean([r['length'] for r in rows]):.1f}",
                ]
            )


def plot_curves(
    name: str,
    episodes: list[dict[str, float]],
    evals: list[dict[str, float]],
    filename: str,
    window: int = 50,
) -> None:
    """Return and success rate (moving average over ``window`` episodes) and the paper
    path's completion / Z_IAE, against env steps (top) and training wall time (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(14, 7), constrained_layout=True)
    ret = np.array([e["return"] for e in episodes])
    succ = np.array([e["success"] for e in episodes])
    kernel = np.ones(min(window, max(len(ret), 1))) / min(window, max(len(ret), 1))
    smooth = (lambda x: np.convolve(x, kernel, mode="valid")) if len(ret) else (lambda x: x)
    cut = len(kernel) - 1
    for row, xkey, xlabel in ((0, "timesteps", "env steps"), (1, "wall_time", "wall time [s]")):
        x = np.array([e[xkey] for e in episodes])[cut:]
        axes[row, 0].plot(x, smooth(ret))
        axes[row, 0].set_ylabel(f"episode return ({len(kernel)}-episode mean)")
        axes[row, 1].plot(x, smooth(succ))
        axes[row, 1].set_ylabel("success rate (random paths)")
        axes[row, 1].set_ylim(-0.05, 1.05)
        ex = [e[xkey] for e in evals]
        ax = axes[row, 2]
        ax.step(ex, [e["completed"] for e in evals], where="post", label="completed", color="k")
        ax.set_ylabel("paper path completed (0/1)")
        ax.set_ylim(-0.05, 1.05)
        ax2 = ax.twinx()
        ax2.plot(ex, [e["Z_IAE"] for e in evals], "o-", color="tab:red", ms=3)
        ax2.set_ylabel("paper path Z_IAE [m s]", color="tab:red")
        for a in axes[row]:
            a.set_xlabel(xlabel)
            a.grid(alpha=0.3)
    fig.suptitle(f"{name}: learning curves (training on random paths)")
    fig.savefig(filename, dpi=100)
    plt.close(fig)


def cmd_train(args: argparse.Namespace) -> int:
    reward = {
        **TRAIN_REWARD,
        "lateral": args.reward_lateral,
        "action_change": args.reward_action_change,
        "path_lost": args.reward_path_lost,
    }
    cfg = TrainConfig(
        algo=args.algo,
        obs_type=args.obs,
        steps=args.steps,
        seed=args.seed,
        out=os.path.join(
            args.run_dir, args.algo + "_" + args.obs + (f"_{args.tag}" if args.tag else "")
        ),
        reward=reward,
        tag=args.tag,
        n_envs=args.n_envs,
        camera_size=tuple(args.camera_size) if args.camera_size else None,
        checkpoint_every=args.checkpoint_every,
        eval_every=args.eval_every,
        threads=args.threads,
        resample_steps=args.resample_steps,
        vec_env=args.vec_env,
    )
    result = train(cfg)
    print(
        f"{cfg.name}: {result.steps} env steps in {result.train_time:.0f} s "
        f"(wall time without the paper-path evaluations)"
    )
    os.makedirs(args.models, exist_ok=True)
    stem = os.path.join(cfg.out, cfg.name)
    for suffix in (".zip", ".json", "_paper_evals.csv"):
        shutil.copy(stem + suffix, os.path.join(args.models, cfg.name + suffix))
    # The per-episode log has tens of thousands of rows (early episodes last ~3 steps);
    # the committed curve is binned by env steps.
    write_binned_curve(
        read_csv(result.episodes_csv), os.path.join(args.models, cfg.name + "_curve.csv")
    )
    os.makedirs(args.results, exist_ok=True)
    png = os.path.join(args.results, f"rl_{cfg.name}.png")
    plot_curves(cfg.name, read_csv(result.episodes_csv), read_csv(result.evals_csv), png)
    print(f"policy -> {os.path.join(args.models, cfg.name)}.zip, curves -> {png}")
    return 0


# ---------------------------------------------------------------------- evaluate
def evaluate_agent(make_env: Any, agent_factory: Any, seeds: Sequence[int]) -> dict[str, float]:
    """Mean of the episode metrics over ``seeds``; ``completed`` is the completion rate."""
    rows = []
    for seed in seeds:
        env = make_env()
        agent = agent_factory(env)
        rows.append(episode_metrics(run_episode(env, agent, seed=seed)))
        env.close()
    return {k: float(np.mean([r[k] for r in rows])) for k in (*METRICS, "steps")}


def cmd_evaluate(args: argparse.Namespace) -> int:
    files = sorted(glob.glob(os.path.join(args.models, "*.zip")))
    if args.names:
        files = [f for f in files if os.path.basename(f)[:-4] in args.names]
    if not files:
        raise SystemExit(f"no policies (<name>.zip + <name>.json) in {args.models}")
    held_out = [EVAL_SEED_OFFSET + i for i in range(args.episodes)]
    rows: list[dict[str, Any]] = []
    reach: list[str] = []
    fc_cache: dict[tuple[Any, str], dict[str, float]] = {}
    for file in files:
        model, spec, meta = load_policy(file)
        name = os.path.basename(file)[:-4]
        spec = EnvSpec(spec.obs_type, args.speed, spec.camera_size)
        size = f"{spec.camera_size[0]}x{spec.camera_size[1]}" if spec.camera_size else "128x96"
        obs = spec.obs_type if spec.obs_type == "state" else f"{spec.obs_type} {size}"
        settings = {
            "paper": (lambda spec=spec: spec.make("paper"), [0]),
            f"random x{len(held_out)}": (
                lambda spec=spec, meta=meta: spec.make("random", path_options=meta["path_options"]),
                held_out,
            ),
        }
        for setting, (make_env, seeds) in settings.items():
            key = (spec, setting)
            if key not in fc_cache:
                t0 = time.perf_counter()
                fc_cache[key] = evaluate_agent(make_env, lambda env: make_agent("fc", env), seeds)
                print(f"FC, {obs}, {setting}: {time.perf_counter() - t0:.0f} s")
                rows.append(
                    {
                        "agent": "FC",
                        "obs": obs,
                        "path": setting,
                        "train steps": "-",
                        "train time [s]": "-",
                        **fc_cache[key],
                    }
                )
            res = evaluate_agent(make_env, lambda env, model=model: model, seeds)
            rows.append(
                {
                    "agent": name,
                    "obs": obs,
                    "path": setting,
                    "train steps": meta["steps"],
                    "train time [s]": meta["train_time_s"],
                    **res,
                }
            )
        fc = fc_cache[(spec, "paper")]
        evals_csv = file[:-4] + "_paper_evals.csv"
        curve = read_csv(evals_csv) if os.path.exists(evals_csv) else []
        # Completion alone can come with a sloppy Z; also: completed with FC's Z_IAE or less.
        good = [r for r in curve if r["Z_IAE"] <= fc["Z_IAE"] or r["completed"] < fc["completed"]]
        cells = []
        for hit in (
            first_reach(curve, "completed", fc["completed"]),
            first_reach(good, "completed", fc["completed"]),
        ):
            cells.append(
                f"{hit['wall_time']:.0f} s ({int(hit['timesteps'])} steps)"
                if hit
                else f"not reached within {meta['steps']} steps ({meta['train_time_s']:.0f} s)"
            )
        reach.append(
            f"| {name} | {fc['completed']:g} | {fc['Z_IAE']:.3g} | " + " | ".join(cells) + " |"
        )

    cols = ["agent", "obs", "path", "train steps", "train time [s]", *METRICS, "steps"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]) for c in cols)
            + " |"
        )
    table = "\n".join(lines)
    reach_table = "\n".join(
        [
            "| policy | FC completion on paper @ 0.1 m/s | FC Z_IAE [m s] | "
            "training wall time to first match FC's completion | ... with "
            "Z_IAE <= FC's |",
            "|---|---|---|---|---|",
            *reach,
        ]
    )
    section = (
        f"{BEGIN}\nCommand: `python benchmarks/train_rl.py evaluate --episodes "
        f"{args.episodes} --speed {args.speed:g}`; paper path: reset seed 0; held-out "
        f"random paths: reset seeds {held_out[0]}-{held_out[-1]}. Metric columns are "
        f"means over the episodes (`completed` is the completion rate).\n\n{table}\n\n"
        f"{reach_table}\n{END}"
    )
    print(section)
    text = open(args.out, encoding="utf-8").read() if os.path.exists(args.out) else ""
    if BEGIN in text and END in text:
        text = text[: text.index(BEGIN)] + section + text[text.index(END) + len(END) :]
    else:
        text = (text + "\n\n" if text else "# RL baselines\n\n") + section + "\n"
    with open(args.out, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"table -> {args.out}")
    return 0


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="See the module docstring for the full story.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    fmt = argparse.ArgumentDefaultsHelpFormatter

    t = sub.add_parser(
        "train", help="train one policy, save it and its learning curves", formatter_class=fmt
    )
    t.add_argument("--algo", default="ppo", choices=ALGOS, help="SB3 algorithm")
    t.add_argument("--obs", default=DEFAULT_OBS_TYPE, choices=OBS_TYPES, help=OBS_HELP)
    t.add_argument("--steps", type=int, default=300_000, help="env steps over all envs")
    t.add_argument("--seed", type=int, default=0, help="seed of the model and the envs")
    t.add_argument(
        "--n-envs", type=int, default=None, help="parallel envs; None: 4 for PPO, 1 for SAC"
    )
    t.add_argument(
        "--camera-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="image size [px] for image observations; None: 128 x 96",
    )
    t.add_argument(
        "--eval-every",
        type=int,
        default=10_000,
        help="env steps between deterministic paper-path episodes",
    )
    t.add_argument(
        "--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints"
    )
    t.add_argument(
        "--resample-steps", type=int, default=1_000, help="env steps a random training path is kept"
    )
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    t.add_argument(
        "--vec-env",
        default="native",
        choices=("native", "dummy"),
        help="native: VisualPathFollowVectorEnv; dummy: SB3's DummyVecEnv of single envs",
    )
    t.add_argument(
        "--reward-lateral",
        type=float,
        default=TRAIN_REWARD["lateral"],
        help="training reward weight of |Z| / 0.1 m per step (env default 0.1)",
    )
    t.add_argument(
        "--reward-action-change",
        type=float,
        default=TRAIN_REWARD["action_change"],
        help="training reward weight of |a_k - a_(k-1)| (env default 0.05)",
    )
    t.add_argument(
        "--reward-path-lost",
        type=float,
        default=10.0,
        help="training reward's one-off penalty when the path is lost (10: the value the "
        "committed policies without _lost100 were trained with; the env's default is now 100)",
    )
    t.add_argument("--tag", default="", help="suffix of the policy name: <algo>_<obs>_<tag>")
    t.add_argument("--run-dir", default="runs/rl", help="scratch folder (checkpoints)")
    t.add_argument("--models", default="models", help="where the final policy goes")
    t.add_argument("--results", default="benchmarks/results", help="where the PNG goes")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser(
        "evaluate", help="evaluate committed policies and FC, write the table", formatter_class=fmt
    )
    e.add_argument("--models", default="models", help="folder of <name>.zip + <name>.json")
    e.add_argument("--names", nargs="*", default=None, help="only these policy names")
    e.add_argument("--episodes", type=int, default=20, help="held-out random paths")
    e.add_argument("--speed", type=float, default=0.1, help="forward speed [m/s]")
    e.add_argument("--out", default="benchmarks/results/rl.md", help="Markdown file")
    e.set_defaults(func=cmd_evaluate)
    return parser.parse_args(argv)


if __name__ == "__main__":
    arguments = parse_args()
    raise SystemExit(arguments.func(arguments))
