"""The ``vpf-gym`` command.

``vpf-gym run`` is the main job: one agent follows a path from camera images, the
paper's metrics are printed and a figure is written. Other subcommands are contributed
by the modules that own them through ``register_cli(subparsers)``.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from typing import Any

# Modules that add subcommands; each has register_cli(subparsers).
PLUGINS = ("vpf_gym.rl", "vpf_gym.real.calibration")


def _run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import vpf_gym  # noqa: F401  (registers the env)
    from vpf_gym.evaluation import make_agent, run_episode
    from vpf_gym.metrics import episode_metrics
    from vpf_gym.plotting import format_table, plot_episode

    camera = (
        {"width": args.camera_size[0], "height": args.camera_size[1]} if args.camera_size else None
    )
    env = gym.make(
        "VisualPathFollow-v0", speed=args.speed, path=args.path, obs_type=args.obs, camera=camera
    )
    agent = make_agent(args.agent, env)
    platform = None if args.platform == "none" else args.platform
    trace = run_episode(env, agent, seed=args.seed, max_steps=args.max_steps, platform=platform)
    metrics = episode_metrics(trace, samples=args.samples)
    label = (
        f"{args.agent.upper()} on '{args.path}' at v = {args.speed} m/s, {args.obs} obs, "
        f"seed {args.seed}"
    )
    if platform is not None:
        label += f", compute time of platform '{platform}'"
    print(label)
    cols = [
        "steps",
        "completed",
        "progress",
        "Z_IAE",
        "theta_IAE",
        "v_TV",
        "omega_TV",
        "max_abs_Z",
        "Z_violations",
        "theta_violations",
        "time_to_loss",
        "frames_dropped",
        "compute_median_ms",
        "compute_p99_ms",
    ]
    print(format_table([metrics], cols))
    counters = getattr(getattr(agent, "controller", None), "counters", None)
    if counters is not None:
        print("solver events:", counters.as_dict())
    os.makedirs(args.out, exist_ok=True)
    name = os.path.splitext(os.path.basename(args.agent.partition(":")[2] or args.agent))[0]
    stem = os.path.join(args.out, f"{name}_{args.path}_v{args.speed:g}")
    with open(stem + ".csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        keys = list(trace.columns)
        writer.writerow(keys)
        writer.writerows(zip(*(trace.columns[k] for k in keys), strict=True))
    plot_episode(trace, env.unwrapped.path, stem + ".png", title=label)
    print(f"wrote {stem}.png and {stem}.csv")
    env.close()
    return 0 if trace.success else 1


def _csv(kind: type) -> Any:
    return lambda text: [kind(x) for x in text.split(",") if x]


def _bench(args: argparse.Namespace) -> int:
    from vpf_gym.paper_setup import PaperSetup

    overrides = {"obs": args.obs} if args.obs else {}
    if args.on_failure:
        overrides["on_failure"] = args.on_failure
    setup = PaperSetup.fitted(**overrides)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    if args.which == "paper":
        from vpf_gym.paper_experiment import run_paper

        run_paper(args.out, seeds=seeds, workers=args.workers, speeds=args.speeds, setup=setup)
        print(f"wrote {os.path.join(args.out, 'paper.md')} and paper.json, paper_runs.csv, figures")
    else:
        from vpf_gym.latency_experiment import run_latency

        run_latency(
            args.out,
            agents=args.agents,
            speeds=args.speeds,
            delays=args.delays,
            seeds=seeds,
            workers=args.workers,
            setup=setup,
        )
        print(f"wrote {os.path.join(args.out, 'latency.md')} and latency.json, latency.png")
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _evaluate(args: argparse.Namespace) -> int:
    from vpf_gym import experiments

    experiments.run_evaluation(
        args.agents,
        args.out,
        speeds=args.speeds,
        paths=args.paths,
        seeds=args.seeds,
        obs=args.obs,
        stem=args.stem,
    )
    with open(os.path.join(args.out, f"{args.stem}.md"), encoding="utf-8") as f:
        print(f.read())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vpf-gym",
        description="Visual path following benchmark: run agents, rerun the paper's "
        "experiments, train RL policies, calibrate a real camera.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="run one agent on a path, print metrics, write a figure",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    run.add_argument(
        "--agent",
        default="fc",
        help="nc, sc, fc (NMPC: nominal, stable, feasible), nc_eq, sc_eq, fc_eq "
        "(regulating theta_r to the curve equilibrium), pid, pure_pursuit, "
        "or <algo>:<model.zip> (Stable-Baselines3)",
    )
    run.add_argument("--speed", type=float, default=0.1, help="forward speed v [m/s]")
    run.add_argument(
        "--path", default="paper", help="paper, line, circle, s_curve, figure_eight or random"
    )
    run.add_argument(
        "--obs",
        default="rgb",
        choices=["rgb", "gray", "features", "dict"],
        help="what the agent sees: camera image or ground-truth features",
    )
    run.add_argument(
        "--camera-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="camera image size [px] (default 128 96); a policy trained on "
        "images needs the size it was trained with",
    )
    run.add_argument("--seed", type=int, default=0, help="reset seed")
    run.add_argument(
        "--samples",
        type=int,
        default=None,
        help="compute the metrics over the first N samples (N Ts of env time) only (Table 3: 60)",
    )
    run.add_argument(
        "--max-steps", type=int, default=None, help="stop after N decisions (agent steps)"
    )
    from vpf_gym.platform import PLATFORMS

    run.add_argument(
        "--platform",
        default="none",
        choices=list(PLATFORMS),
        help="the computer in the loop: each decision's solver work is priced on it "
        "(vpf_gym.platform) and delays its action; compute time beyond Ts drops camera "
        "frames. none: no delay; paper_pc: the paper's PC (fitted, vpf_gym/paper_fit.json)",
    )
    run.add_argument("--out", default="vpf_gym_out", help="folder for the figure and the CSV")
    run.set_defaults(func=_run)

    bench = sub.add_parser(
        "bench",
        help="rerun the paper's experiments or the latency sweep",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    bench.add_argument(
        "which",
        choices=["paper", "latency"],
        help="paper: NC/SC/FC at 0.05, 0.1, 0.2 m/s (Tables 1-4, figures); "
        "latency: completion against compute delay and speed",
    )
    bench.add_argument(
        "--obs",
        default=None,
        choices=["rgb", "features"],
        help="what the agents see (default: the paper setup's, rgb: camera images through "
        "the vision module); features: ground truth",
    )
    bench.add_argument(
        "--seeds", type=_positive_int, default=20, help="number of seeds per cell (0, 1, ...)"
    )
    bench.add_argument("--first-seed", type=int, default=0, help="first seed")
    bench.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="worker processes (default: one per core)",
    )
    bench.add_argument(
        "--on-failure",
        default=None,
        choices=["saturate", "fallback"],
        help="NC/SC when infeasible (default: the paper setup's, saturate: hold u at the "
        "bound of U, section 3.2); fallback: shifted plan, then the terminal law",
    )
    bench.add_argument(
        "--speeds", type=_csv(float), default=[0.05, 0.1, 0.2], help="comma-separated speeds [m/s]"
    )
    bench.add_argument(
        "--agents",
        type=_csv(str),
        default=["nc", "sc", "fc", "pid", "pure_pursuit"],
        help="latency: comma-separated agent names",
    )
    bench.add_argument(
        "--delays",
        type=_csv(float),
        default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.6],
        help="latency: comma-separated compute delays [s]",
    )
    bench.add_argument(
        "--out",
        default=os.path.join("vpf_gym_out", "bench"),
        help="output folder (benchmarks/paper.py and latency.py write benchmarks/results)",
    )
    bench.set_defaults(func=_bench)

    ev = sub.add_parser(
        "evaluate",
        help="evaluate agents on paths, speeds and seeds",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ev.add_argument(
        "--agents",
        type=_csv(str),
        default=["fc", "pid"],
        help="comma-separated: nc, sc, fc, pid, pure_pursuit or <algo>:<model.zip>",
    )
    ev.add_argument("--paths", type=_csv(str), default=["paper"], help="comma-separated paths")
    ev.add_argument("--speeds", type=_csv(float), default=[0.1], help="comma-separated [m/s]")
    ev.add_argument("--seeds", type=_csv(int), default=[0], help="comma-separated reset seeds")
    ev.add_argument(
        "--obs",
        default="rgb",
        choices=["rgb", "gray", "features", "dict"],
        help="observation type (must match what a loaded model was trained on)",
    )
    ev.add_argument("--out", default="vpf_gym_out", help="output folder")
    ev.add_argument("--stem", default="evaluation", help="file name stem of the outputs")
    ev.set_defaults(func=_evaluate)

    for name in PLUGINS:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:  # an optional extra is missing
            logging.getLogger(__name__).debug("subcommands of %s unavailable: %s", name, exc)
            continue
        module.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
