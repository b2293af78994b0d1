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
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

# Modules that add subcommands; each has register_cli(subparsers).
PLUGINS = ("vpf_gym.rl", "vpf_gym.real.calibration")


# What the columns of the run CSV hold: header with unit, factor from the trace's SI value.
TRACE_UNITS: dict[str, tuple[str, float]] = {
    "time": ("time [s]", 1.0),
    "Z": ("Z [m]", 1.0),
    "theta_r": ("theta_r [rad]", 1.0),
    "curvature": ("curvature [1/m]", 1.0),
    "s": ("s [m]", 1.0),
    "progress": ("progress [0-1]", 1.0),
    "v": ("v [m/s]", 1.0),
    "omega": ("omega [rad/s]", 1.0),
    "v_cmd": ("v_cmd [m/s]", 1.0),
    "omega_cmd": ("omega_cmd [rad/s]", 1.0),
    "x": ("x [m]", 1.0),
    "y": ("y [m]", 1.0),
    "heading": ("heading [rad]", 1.0),
    "path_visible": ("path_visible [0/1]", 1.0),
    "compute_delay": ("compute_delay [ms]", 1e3),
    "frames_dropped": ("frames_dropped [frames]", 1.0),
    "decision": ("decision [0/1]", 1.0),
    "compute_time": ("compute_time [ms]", 1e3),
    "platform_time": ("platform_time [ms]", 1e3),
    "solve_time": ("solve_time [ms]", 1e3),
    "cost": ("cost [-]", 1.0),
    "u": ("u [rad/s]", 1.0),
    "relax_Z": ("relax_Z [m]", 1.0),
    "relax_theta": ("relax_theta [rad]", 1.0),
    "solver_ok": ("solver_ok [0/1]", 1.0),
}

AGENT_LABELS = {
    "nc": "NC (nominal NMPC)",
    "sc": "SC (stable NMPC)",
    "fc": "FC (feasible NMPC)",
    "nc_eq": "NC (nominal NMPC, theta_r to the curve equilibrium)",
    "sc_eq": "SC (stable NMPC, theta_r to the curve equilibrium)",
    "fc_eq": "FC (feasible NMPC, theta_r to the curve equilibrium)",
    "pid": "PID",
    "pure_pursuit": "pure pursuit",
}

EXIT_CODES = """exit codes:
  0  the run completed the path (other commands: success)
  1  the path was lost, or not completed (step limit or --max-steps)
  2  bad input: one line 'vpf-gym: error: ...' on stderr (--debug shows the traceback)"""


def write_trace_csv(trace: Any, filename: str) -> None:
    """The trace's columns as CSV, headers with units (``Z [m]``), durations in ms."""
    keys = list(trace.columns)
    units = [TRACE_UNITS.get(k, (k, 1.0)) for k in keys]
    with open(filename, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow([header for header, _ in units])
        for row in zip(*(trace.columns[k] for k in keys), strict=True):
            writer.writerow([v * f for v, (_, f) in zip(row, units, strict=True)])


def agent_label(name: str) -> str:
    """A readable name of an agent spec: ``FC (feasible NMPC)``, ``PPO policy ppo_features``."""
    from vpf_gym.evaluation import parse_policy_name

    parsed = parse_policy_name(name)
    if parsed is None:
        return AGENT_LABELS.get(name, name)
    algo, file = parsed
    if algo is None:
        from vpf_gym.rl import read_policy_meta

        algo = read_policy_meta(file)[2]["algo"]
    return f"{algo.upper()} policy {os.path.splitext(os.path.basename(file))[0]}"


def _policy_settings(
    agent: str, obs: str | None, camera_size: Sequence[int] | None
) -> tuple[str, tuple[int, int] | None]:
    """(obs type, camera size) for ``run``: a policy's come from its JSON sidecar; flags
    that contradict it are an error naming both."""
    from vpf_gym.evaluation import policy_spec

    spec = policy_spec(agent)
    size = tuple(camera_size) if camera_size else None
    if spec is None:
        return obs or "rgb", size  # type: ignore[return-value]
    if obs is None:
        obs = spec.obs_type
    elif obs != spec.obs_type:
        raise ValueError(
            f"{agent} was trained on --obs {spec.obs_type} (its JSON sidecar), not --obs "
            f"{obs}; leave --obs out or pass --obs {spec.obs_type}"
        )
    if spec.obs_type != "features":
        from vpf_gym.config import CameraConfig

        default = CameraConfig()
        trained = spec.camera_size or (default.width, default.height)
        if size is not None and size != trained:
            raise ValueError(
                f"{agent} was trained on {trained[0]} x {trained[1]} px images (its JSON "
                f"sidecar), not --camera-size {size[0]} {size[1]}; leave --camera-size out"
            )
        size = trained
    return obs, size  # type: ignore[return-value]


def _outcome(trace: Any) -> str:
    """One sentence on how the run ended: completed, path lost (when, where) or stopped."""
    t, progress = trace["time"], trace["progress"]
    if trace.success:
        return f"completed the path in {t[-1]:.1f} s"
    if "path_visible" in trace:
        lost = [k for k in range(1, len(trace)) if trace["path_visible"][k] < 0.5]
        if trace.terminated and lost:
            k = lost[0]
            return f"path lost after {t[k]:.1f} s at {100 * progress[k]:.0f} % of the path"
    if trace.truncated:
        why = "the env's step limit"
    elif trace.terminated:
        why = "the env ended the episode"
    else:
        why = "--max-steps"
    return (
        f"not completed: stopped by {why} after {t[-1]:.1f} s at "
        f"{100 * progress[-1]:.0f} % of the path"
    )


def _run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import vpf_gym  # noqa: F401  (registers the env)
    from vpf_gym.evaluation import make_agent, run_episode
    from vpf_gym.metrics import episode_metrics
    from vpf_gym.plotting import format_table, plot_episode

    obs, size = _policy_settings(args.agent, args.obs, args.camera_size)
    camera = {"width": size[0], "height": size[1]} if size else None
    env = gym.make(
        "VisualPathFollow-v0",
        speed=args.speed,
        path=args.path,
        obs_type=obs,
        camera=camera,
        render_mode="rgb_array" if args.video else None,
    )
    if args.video:
        from vpf_gym.video import VideoRecorder

        env = VideoRecorder(env, args.video)
    try:
        agent = make_agent(args.agent, env)
        platform = None if args.platform == "none" else args.platform
        trace = run_episode(env, agent, seed=args.seed, max_steps=args.max_steps, platform=platform)
    finally:
        env.close()  # also finishes the video file
    metrics = episode_metrics(trace, samples=args.samples)
    label = f"{agent_label(args.agent)} on '{args.path}' at v = {args.speed:g} m/s, {obs} obs"
    if args.path == "random" or env.get_wrapper_attr("randomization").enabled:
        label += f", seed {args.seed}"  # a fixed path without randomization ignores it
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
    shown: dict[str, object] = dict(metrics)
    shown["completed"] = "yes" if metrics["completed"] else "no"
    if math.isnan(metrics["time_to_loss"]):
        shown["time_to_loss"] = "-"
    print(format_table([shown], cols))
    counters = getattr(getattr(agent, "controller", None), "counters", None)
    if counters is not None:
        print("solver events:", counters.as_dict())
    os.makedirs(args.out, exist_ok=True)
    name = os.path.splitext(os.path.basename(args.agent.partition(":")[2] or args.agent))[0]
    stem = os.path.join(args.out, f"{name}_{args.path}_v{args.speed:g}")
    write_trace_csv(trace, stem + ".csv")
    plot_episode(
        trace,
        env.get_wrapper_attr("path"),
        stem + ".png",
        title=label,
        horizon=env.get_wrapper_attr("task_spec").camera.H,
    )
    print(f"wrote {stem}.png and {stem}.csv")
    if args.video:
        frames, fps = env.get_wrapper_attr("frames"), env.get_wrapper_attr("fps")
        print(f"wrote {args.video} ({frames} frames at {fps:g} fps)")
    print(_outcome(trace))
    return 0 if trace.success else 1


DEBUG_HELP = "show the traceback of an error instead of one line"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in the help (but no "default: None"), the exit-code epilog as written."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None:
            return action.help
        return super()._get_help_string(action)


def _csv(kind: Any) -> Any:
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


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    value = float(text)
    if not value >= 0 or math.isinf(value):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def _evaluation_obs(agents: Sequence[str], obs: str | None) -> str:
    """The one observation type of an evaluation: ``--obs``, or the policies' (from
    their JSON sidecars; rgb without policies); a contradiction is an error."""
    from vpf_gym.evaluation import policy_spec

    trained = {a: spec.obs_type for a in agents if (spec := policy_spec(a)) is not None}
    if obs is None:
        kinds = sorted(set(trained.values()))
        if len(kinds) > 1:
            raise ValueError(
                f"the policies were trained on different observation types {trained}; "
                "evaluate them in separate runs"
            )
        return kinds[0] if kinds else "rgb"
    for agent, kind in trained.items():
        if kind != obs:
            raise ValueError(
                f"{agent} was trained on --obs {kind} (its JSON sidecar), not --obs {obs}"
            )
    return obs


def _evaluate(args: argparse.Namespace) -> int:
    from vpf_gym import experiments

    obs = _evaluation_obs(args.agents, args.obs)
    experiments.run_evaluation(
        args.agents,
        args.out,
        speeds=args.speeds,
        paths=args.paths,
        seeds=args.seeds,
        obs=obs,
        stem=args.stem,
    )
    stem = os.path.join(args.out, args.stem)
    with open(stem + ".md", encoding="utf-8") as f:
        print(f.read())
    print(f"wrote {stem}.md, {stem}.csv and {stem}.json")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vpf-gym",
        description="Visual path following benchmark: run agents, rerun the paper's "
        "experiments, train RL policies, calibrate a real camera.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="run one agent on a path, print metrics, write a figure",
        description="Run one agent on a path from reset(seed), print the paper's metrics "
        "and how the run ended, write a figure and a CSV of every frame (and a video).",
        epilog=EXIT_CODES,
        formatter_class=_HelpFormatter,
    )
    run.add_argument(
        "--agent",
        default="fc",
        help="nc, sc, fc (NMPC: nominal, stable, feasible), nc_eq, sc_eq, fc_eq "
        "(regulating theta_r to the curve equilibrium), pid, pure_pursuit, "
        "or <algo>:<model.zip> / <model.zip>, a Stable-Baselines3 policy with its JSON "
        "sidecar <model>.json (which names the algorithm and the observation type)",
    )
    run.add_argument(
        "--speed", type=_positive_float, default=0.1, help="forward speed v [m/s], > 0"
    )
    run.add_argument(
        "--path",
        default="paper",
        help="paper, paper_sharp, line, circle, s_curve, figure_eight or random (a new "
        "random path per seed)",
    )
    run.add_argument(
        "--obs",
        default=None,
        choices=["rgb", "gray", "features", "dict"],
        help="what the agent sees: camera image or ground-truth features (default: rgb; "
        "a policy's from its JSON sidecar)",
    )
    run.add_argument(
        "--camera-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="camera image size [px] (default 128 96; an image policy's from its JSON sidecar)",
    )
    run.add_argument(
        "--seed",
        type=int,
        default=0,
        help="reset seed (changes the run only on path random or with randomization)",
    )
    run.add_argument(
        "--samples",
        type=_positive_int,
        default=None,
        help="compute the metrics over the first N samples (N Ts of env time) only (Table 3: 60)",
    )
    run.add_argument(
        "--max-steps",
        type=_positive_int,
        default=None,
        help="stop after N decisions (agent steps)",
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
    run.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4",
        help="also write the top-down view of the whole run (with the camera inset) to "
        "this MP4 file, one frame per step at 1 / Ts fps",
    )
    run.set_defaults(func=_run)

    bench = sub.add_parser(
        "bench",
        help="rerun the paper's experiments or the latency sweep",
        formatter_class=_HelpFormatter,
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
        "--speeds",
        type=_csv(_positive_float),
        default=[0.05, 0.1, 0.2],
        help="comma-separated speeds [m/s]",
    )
    bench.add_argument(
        "--agents",
        type=_csv(str),
        default=["nc", "sc", "fc", "pid", "pure_pursuit"],
        help="latency: comma-separated agent names",
    )
    bench.add_argument(
        "--delays",
        type=_csv(_non_negative_float),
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
        formatter_class=_HelpFormatter,
    )
    ev.add_argument(
        "--agents",
        type=_csv(str),
        default=["fc", "pid"],
        help="comma-separated: nc, sc, fc, pid, pure_pursuit or <algo>:<model.zip> (a "
        "Stable-Baselines3 policy with its JSON sidecar)",
    )
    ev.add_argument("--paths", type=_csv(str), default=["paper"], help="comma-separated paths")
    ev.add_argument(
        "--speeds", type=_csv(_positive_float), default=[0.1], help="comma-separated [m/s]"
    )
    ev.add_argument("--seeds", type=_csv(int), default=[0], help="comma-separated reset seeds")
    ev.add_argument(
        "--obs",
        default=None,
        choices=["rgb", "gray", "features", "dict"],
        help="observation type of every agent (default: the policies' from their JSON "
        "sidecars, else rgb)",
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
    for command in sub.choices.values():  # --debug also after the sub-command
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP
        )
    return parser


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that report bad input (or a missing extra), not a bug: the CLI prints
    them as one line. Config validation raises ValueError/TypeError naming the field."""
    from gymnasium.error import DependencyNotInstalled

    return (ValueError, TypeError, OSError, DependencyNotInstalled)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``vpf-gym``; returns the exit code (see :data:`EXIT_CODES`)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except _user_errors() as exc:
        if args.debug:
            raise
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"vpf-gym: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
