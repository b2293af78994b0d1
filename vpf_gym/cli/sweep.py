"""``vpf-gym sweep``: a grid of seeded episodes as Ray tasks, saved as they finish."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from typing import Any

from vpf_gym.cli.arguments import (
    HelpFormatter,
    comma_list,
    int_ranges,
    positive_float,
    positive_int,
)
from vpf_gym.experiments.sweep.runner import BACKENDS, CellFailure

EXAMPLE = (
    "example: vpf-gym sweep --agents fc,pid --paths paper --speeds 0.1 --seeds 0-19 "
    "--obs rgb --workers 2 --out runs/sweep"
)


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def command_line(args: argparse.Namespace) -> str:
    """The ``vpf-gym sweep`` command that reruns this grid (written to sweep.md)."""
    from vpf_gym.experiments.sweep.grid import format_seeds

    parts = ["vpf-gym", "sweep", "--agents", ",".join(args.agents), "--paths", ",".join(args.paths)]
    parts += [
        "--speeds",
        ",".join(f"{v:g}" for v in args.speeds),
        "--seeds",
        format_seeds(args.seeds),
    ]
    parts += ["--platforms", ",".join(args.platforms)]
    if args.obs:
        parts += ["--obs", ",".join(args.obs)]
    if args.path_options:
        parts += ["--path-options", json.dumps(args.path_options)]
    if args.workers:
        parts += ["--workers", str(args.workers)]
    if args.address:
        parts += ["--address", args.address]
    return shlex.join([*parts, "--out", args.out])


EXIT_INTERRUPTED = 130  # Ctrl-C, as a shell reports a process ended by SIGINT


def interrupted_line(out: str, cells: int) -> str:
    """What a sweep stopped by Ctrl-C says: how many cells are saved, how to go on."""
    from vpf_gym.experiments.sweep.runner import read_results

    results = os.path.join(out, "sweep.jsonl")
    saved = sum(r.get("status") == "ok" for r in read_results(results).values())
    return (
        f"vpf-gym: interrupted: {saved} of {cells} cells saved in {results}; rerun the same "
        "command with --resume to run the others"
    )


def json_object(text: str) -> dict[str, Any]:
    """A JSON object (``'{"length": 4.0}'``)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object {{...}}, got {text!r}")
    return value


def _sweep(args: argparse.Namespace) -> int:
    from vpf_gym.experiments.sweep.grid import make_grid, run_sweep

    env_kwargs = {"path_options": args.path_options} if args.path_options else None
    cells = make_grid(
        args.agents, args.paths, args.speeds, args.seeds, args.platforms, args.obs, env_kwargs
    )
    command = command_line(args)
    try:
        _, results = run_sweep(
            args.out,
            cells,
            command,
            workers=args.workers,
            address=args.address,
            resume=args.resume,
            max_retries=args.max_retries,
            backend=args.backend,
        )
    except KeyboardInterrupt:
        if getattr(args, "debug", False):
            raise
        print(interrupted_line(args.out, len(cells)), file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [r for r in results if isinstance(r, CellFailure)]
    print(f"wrote {os.path.join(args.out, 'sweep.md')} and sweep.jsonl ({len(cells)} cells)")
    if failed:
        first = failed[0].error.strip().splitlines()[0]
        print(
            f"vpf-gym: {len(failed)} of {len(cells)} cells failed (errors in sweep.jsonl; "
            f"--resume reruns them); first: {first}",
            file=sys.stderr,
        )
        return 1
    return 0


def register_cli(subparsers: Any) -> None:
    """Add ``vpf-gym sweep`` (see :mod:`vpf_gym.experiments.sweep.grid`)."""

    p = subparsers.add_parser(
        "sweep",
        help="run a grid of agents, paths, speeds, seeds as Ray tasks",
        description="Every (agent, path, speed, platform, obs, seed) is one seeded episode "
        "and one Ray task (local Ray with --workers CPUs, or the cluster at --address; a "
        "process pool when Ray is not installed). Each finished cell is appended to "
        "OUT/sweep.jsonl at once; --resume skips those already there. OUT/sweep.md: "
        "completion rate with Wilson 95 % interval and median (IQR) of the metrics over "
        "seeds. Exit code 1 when cells failed (recorded with their errors).",
        epilog=EXAMPLE,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--agents",
        type=comma_list(str),
        default="fc,pid",
        help="comma-separated: nc, sc, fc, nc_eq, sc_eq, fc_eq, pid, pure_pursuit or "
        "<algo>:<model.zip> (an SB3 policy with its JSON sidecar)",
    )
    p.add_argument(
        "--paths", type=comma_list(str), default="paper", help="comma-separated path names"
    )
    p.add_argument(
        "--speeds", type=comma_list(positive_float), default="0.1", help="comma-separated [m/s]"
    )
    p.add_argument(
        "--seeds", type=int_ranges, default="0", help="reset seeds: comma list and ranges (0-19)"
    )
    p.add_argument(
        "--platforms",
        type=comma_list(str),
        default="none",
        help="comma-separated: none (the env's delay), paper_pc (each decision's compute "
        "time modelled on the paper's PC)",
    )
    p.add_argument(
        "--obs",
        type=comma_list(str),
        default=None,
        help="comma-separated observation types (rgb, gray, features, state, dict); "
        "default: each policy's from its sidecar, rgb for the other agents",
    )
    p.add_argument(
        "--path-options",
        type=json_object,
        default=None,
        help='options of the path generators, a JSON object (random: \'{"length": 4.0, '
        '"max_curvature": 1.8}\')',
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="cells at once: Ray CPUs of the local instance (default: one per core)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="join this Ray cluster (host:port, auto, or ray://host:10001) instead of "
        "starting one of its own (RAY_ADDRESS is not read)",
    )
    p.add_argument("--backend", default="auto", choices=BACKENDS, help="how the cells run")
    p.add_argument("--out", default=os.path.join("vpf_gym_out", "sweep"), help="output folder")
    p.add_argument(
        "--resume", action="store_true", help="keep the finished cells of OUT/sweep.jsonl"
    )
    p.add_argument(
        "--max-retries",
        type=non_negative_int,
        default=2,
        help="reruns of a cell whose worker process died",
    )
    p.set_defaults(func=_sweep)
