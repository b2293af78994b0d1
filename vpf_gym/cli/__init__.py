"""The ``vpf-gym`` command.

``vpf-gym run`` is the main job: one agent follows a path from camera images, the
paper's metrics are printed and a figure is written. Other subcommands are contributed
by the modules that own them through ``register_cli(subparsers)``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from vpf_gym.cli.arguments import (
    HelpFormatter,
    check_speeds,
    comma_list,
    non_negative_float,
    positive_float,
    positive_int,
)
from vpf_gym.cli.run import add_run_parser

# Modules that add subcommands; each has register_cli(subparsers).
PLUGINS = ("vpf_gym.cli.train", "vpf_gym.real.calibration", "vpf_gym.cli.sweep")


EXIT_CODES = """exit codes:
  0  the run completed the path (other commands: success)
  1  the path was lost, or not completed (step limit or --max-steps)
  2  bad input: one line 'vpf-gym: error: ...' on stderr (--debug shows the traceback)
  130  interrupted (Ctrl-C); a sweep says how many cells it saved"""


DEBUG_HELP = "show the traceback of an error instead of one line"


EXIT_INTERRUPTED = 130  # Ctrl-C, as a shell reports a process ended by SIGINT


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``vpf-gym run: error: ...``, and
    exit 2, without the usage block before it (``--help`` still shows the usage). Its
    subcommand parsers are of the same class."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


LATENCY_AGENTS = ["nc", "sc", "fc", "pid", "pure_pursuit"]
LATENCY_DELAYS = [0.0, 0.1, 0.2, 0.3, 0.4, 0.6]  # [s]


def bench_setup(args: argparse.Namespace) -> Any:
    """The :class:`~vpf_gym.experiments.paper_setup.PaperSetup` that ``bench`` runs."""
    from vpf_gym.experiments.paper_setup import PaperSetup

    overrides: dict[str, Any] = {"obs": args.obs} if args.obs else {}
    if args.on_failure:
        overrides["on_failure"] = args.on_failure
    if args.ideal_camera:
        overrides.update(webcam=None, run_variation={})
    return PaperSetup.fitted(**overrides)


def _bench(args: argparse.Namespace) -> int:
    check_speeds(args.speeds)
    if args.which == "paper":  # the paper's experiment has its agents (NC, SC, FC)
        given = [f for f, v in (("--agents", args.agents), ("--delays", args.delays)) if v]
        if given:
            verb = "apply" if len(given) > 1 else "applies"
            raise ValueError(
                f"{' and '.join(given)} {verb} to 'bench latency' only; 'bench paper' runs "
                "the paper's NC, SC and FC without delay (vpf-gym sweep runs other agents)"
            )

    setup = bench_setup(args)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    if args.which == "paper":
        from vpf_gym.experiments.paper import run_paper

        run_paper(
            args.out,
            seeds=seeds,
            workers=args.workers,
            speeds=args.speeds,
            setup=setup,
            address=args.address,
        )
        print(f"wrote {os.path.join(args.out, 'paper.md')} and paper.json, paper_runs.csv, figures")
    else:
        from vpf_gym.experiments.latency import run_latency

        run_latency(
            args.out,
            agents=args.agents or LATENCY_AGENTS,
            speeds=args.speeds,
            delays=args.delays or LATENCY_DELAYS,
            seeds=seeds,
            workers=args.workers,
            setup=setup,
            address=args.address,
        )
        print(f"wrote {os.path.join(args.out, 'latency.md')} and latency.json, latency.png")
    return 0


def _evaluation_obs(agents: Sequence[str], obs: str | None) -> str | None:
    """The observation type of an evaluation: ``--obs`` for every agent (a policy
    trained on another type is an error), or None: each agent its own (a policy's from
    its JSON sidecar, rgb for the others), as ``vpf-gym sweep`` does."""
    from vpf_gym.agents.registry import policy_spec

    trained = {a: spec.obs_type for a in agents if (spec := policy_spec(a)) is not None}
    if obs is not None:
        for agent, kind in trained.items():
            if kind != obs:
                raise ValueError(
                    f"{agent} was trained on --obs {kind} (its JSON sidecar), not --obs {obs}; "
                    "leave --obs out to run each agent on its own observation type"
                )
    return obs


def _evaluate(args: argparse.Namespace) -> int:
    from vpf_gym.experiments.runs import run_evaluation

    check_speeds(args.speeds)
    obs = _evaluation_obs(args.agents, args.obs)
    run_evaluation(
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
    parser = OneLineParser(
        prog="vpf-gym",
        description="Visual path following benchmark: run agents, rerun the paper's "
        "experiments, train RL policies, calibrate a real camera.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG level")
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True)

    add_run_parser(sub, HelpFormatter, EXIT_CODES, DEBUG_HELP)

    bench = sub.add_parser(
        "bench",
        help="rerun the paper's experiments or the latency sweep",
        formatter_class=HelpFormatter,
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
        "the vision module); features: the vision estimate as a vector",
    )
    bench.add_argument(
        "--seeds", type=positive_int, default=20, help="number of seeds per cell (0, 1, ...)"
    )
    bench.add_argument("--first-seed", type=int, default=0, help="first seed")
    bench.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="cells at once: one Ray task per cell on a local Ray instance with this many "
        "CPUs when Ray is installed (the dist extra), else worker processes (default: one "
        "per core); 1 runs every cell in this process",
    )
    bench.add_argument(
        "--address",
        default=None,
        help="run the cells on this Ray cluster (host:port, auto, or ray://host:10001) "
        "instead of a local Ray instance of their own (RAY_ADDRESS is not read)",
    )
    bench.add_argument(
        "--on-failure",
        default=None,
        choices=["saturate", "fallback"],
        help="NC/SC when infeasible (default: the paper setup's, saturate: hold u at the "
        "bound of U, section 3.2); fallback: shifted plan, then the terminal law",
    )
    bench.add_argument(
        "--ideal-camera",
        action="store_true",
        help="the ideal, rigidly mounted camera, and runs that differ only in their start "
        "(no webcam model, no per-run variation)",
    )
    bench.add_argument(
        "--speeds",
        type=comma_list(positive_float),
        default=[0.05, 0.1, 0.2],
        help="comma-separated speeds [m/s]",
    )
    bench.add_argument(
        "--agents",
        type=comma_list(str),
        default=None,
        help=f"latency only: comma-separated agent names (default: {','.join(LATENCY_AGENTS)})",
    )
    bench.add_argument(
        "--delays",
        type=comma_list(non_negative_float),
        default=None,
        help="latency only: comma-separated compute delays [s] (default: "
        f"{','.join(f'{d:g}' for d in LATENCY_DELAYS)})",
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
        description="Run every agent on every (path, speed, seed) in this process, one "
        "episode each; print a table of the paper's metrics per episode and the means per "
        "agent, and write it as OUT/STEM.md, .csv and .json. Each agent sees its own "
        "observation type (a policy's from its JSON sidecar, rgb for the others) unless "
        "--obs is given. For many seeds on several cores, use vpf-gym sweep.",
        formatter_class=HelpFormatter,
    )
    ev.add_argument(
        "--agents",
        type=comma_list(str),
        default=["fc", "pid"],
        help="comma-separated: nc, sc, fc, nc_eq, sc_eq, fc_eq, pid, pure_pursuit, "
        "distilled_fc, a shipped policy by name (ppo:state_best, see vpf_gym.shipped) or "
        "<algo>:<model.zip> (a Stable-Baselines3 policy with its JSON sidecar)",
    )
    ev.add_argument(
        "--paths", type=comma_list(str), default=["paper"], help="comma-separated paths"
    )
    ev.add_argument(
        "--speeds", type=comma_list(positive_float), default=[0.1], help="comma-separated [m/s]"
    )
    ev.add_argument(
        "--seeds", type=comma_list(int), default=[0], help="comma-separated reset seeds"
    )
    ev.add_argument(
        "--obs",
        default=None,
        choices=["rgb", "gray", "features", "state", "dict"],
        help="observation type of every agent (default: each agent its own: a policy's "
        "from its JSON sidecar, rgb for the others)",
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
    from gymnasium.error import Error as GymnasiumError

    from vpf_gym.real.camera_source import CameraError
    from vpf_gym.real.links import LinkError
    from vpf_gym.real.robot_env import ResetError

    # a camera or a link that cannot be opened is the user's to fix (which device, which
    # file), as is a bad link spec: both name what is wrong; so is a robot the camera
    # does not see on the path after the reset
    # Gymnasium's own errors (a bad seed, a missing env id) are about the input as well
    return (
        ValueError,
        TypeError,
        OSError,
        DependencyNotInstalled,
        GymnasiumError,
        CameraError,
        LinkError,
        ResetError,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``vpf-gym``; returns the exit code (see :data:`EXIT_CODES`)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    from vpf_gym.experiments.sweep.ray_backend import background_shutdown

    try:
        # Ray's shutdown after a sweep overlaps the writing of the command's outputs.
        with background_shutdown():
            return int(args.func(args) or 0)
    except _user_errors() as exc:
        if args.debug:
            raise
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"vpf-gym: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # a command that saves as it goes (sweep) says what it saved before this
        if args.debug:
            raise
        print("vpf-gym: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
