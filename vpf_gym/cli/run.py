"""``vpf-gym run``: one agent on the simulator or on the robot, metrics, figure, CSV.

The main job of the command: one episode of one agent from ``reset(seed)``, the paper's
metrics printed, a figure and a CSV of every frame written. ``--link`` (and
``--source``, ``--calibration``) runs the same agent on ``vpf_gym/RealRobot-v0`` (with
``--link sim --source sim`` a dry run of the whole robot stack); ``--record FILE.npz``
saves every frame with the state, the action and the timings (:mod:`vpf_gym.real.recording`)
and ``--source FILE.npz`` replays such a file.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from vpf_gym.cli.arguments import check_speeds, non_negative_int, positive_float, positive_int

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
    "theta": ("theta [rad]", 1.0),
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
    # the robot's health (vpf_gym.real.health)
    "fault_code": ("fault [0 none/1 link/2 camera/3 overrun]", 1.0),
    "rtt": ("rtt [ms]", 1e3),
    "overrun": ("overrun [ms]", 1e3),
    "frame_age": ("frame_age [ms]", 1e3),
    "odometry_age": ("odometry_age [ms]", 1e3),
    "link_timeouts": ("link_timeouts [count]", 1.0),
    "crc_errors": ("crc_errors [count]", 1.0),
    "reconnects": ("reconnects [count]", 1.0),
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
    from vpf_gym.agents.registry import parse_policy_name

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
    from vpf_gym.agents.registry import policy_spec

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
    if spec.obs_type not in ("features", "state"):  # image policies fix the size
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


def _source_argument(text: str | None, link: str) -> int | str:
    """``--source``: a webcam index (digits), a file, ``sim``; default per link."""
    if text is None:
        return "sim" if link == "sim" else 0
    return int(text) if text.isdigit() else text


def make_run_env(args: argparse.Namespace, obs: str, size: tuple[int, int] | None) -> gym.Env:
    """The env of ``vpf-gym run``: the simulator, or the robot when ``--link`` is given."""
    import vpf_gym  # noqa: F401  (registers the ids)

    if args.link is None:
        if args.source is not None or args.calibration is not None:
            raise ValueError(
                "--source and --calibration choose the robot's camera and need --link "
                "(ev3:PORT, bridge:PORT or sim); the simulator renders its own camera"
            )
        camera = {"width": size[0], "height": size[1]} if size else None
        env = gym.make(
            "VisualPathFollow-v1",
            speed=args.speed,
            path=args.path,
            obs_type=obs,
            camera=camera,
            render_mode="rgb_array" if args.video else None,
        )
    else:
        if args.video:
            raise ValueError(
                "--video draws the simulator's top-down view; on the robot (--link) "
                "record the camera frames with --record FILE.npz"
            )
        env = gym.make(
            "vpf_gym/RealRobot-v0",
            link=args.link,
            source=_source_argument(args.source, args.link),
            calibration=args.calibration,
            speed=args.speed,
            path=args.path,
            obs_type=obs,
        )
        spec = env.get_wrapper_attr("task_spec")
        if size is not None and size != (spec.camera.width, spec.camera.height):
            env.close()
            raise ValueError(
                f"the agent needs {size[0]} x {size[1]} px images but the camera "
                f"(calibration) gives {spec.camera.width} x {spec.camera.height}"
            )
    if args.video:
        from vpf_gym.cli.video import VideoRecorder

        env = VideoRecorder(env, args.video)
    if args.record:
        from vpf_gym.real.recording import Recorder

        try:
            env = Recorder(env, args.record)
        except ValueError:
            env.close()
            raise
    return env


def _outcome(trace: Any) -> str:
    """One sentence on how the run ended: completed, path lost (when, where) or stopped."""
    t = trace["time"]
    progress = trace["progress"] if "progress" in trace else None

    def where(k: int) -> str:  # the robot has no map: no progress to report
        return "" if progress is None else f" at {100 * progress[k]:.0f} % of the path"

    if trace.success:
        return f"completed the path in {t[-1]:.1f} s"
    if "path_visible" in trace:
        lost = [k for k in range(1, len(trace)) if trace["path_visible"][k] < 0.5]
        if trace.terminated and lost:
            k = lost[0]
            return f"path lost after {t[k]:.1f} s{where(k)}"
    faults = {
        1: "the link to the wheels was lost",
        2: "the camera stopped delivering",
        3: "the control loop kept overrunning its period",
    }
    code = int(trace["fault_code"][-1]) if "fault_code" in trace else 0
    if trace.truncated and code in faults:
        why = f"the robot env: {faults[code]} (fault columns in the CSV)"
    elif trace.truncated and progress is None:
        why = "the robot env (its step limit)"
    elif trace.truncated:
        why = "the env's step limit"
    elif trace.terminated:
        why = "the env ended the episode"
    else:
        why = "--max-steps"
    return f"not completed: stopped by {why} after {t[-1]:.1f} s{where(-1)}"


def run_command(args: argparse.Namespace) -> int:
    """``vpf-gym run``: one episode of one agent; exit code 0 when it completed."""
    from vpf_gym.agents.registry import make_agent
    from vpf_gym.experiments.evaluation import run_episode
    from vpf_gym.experiments.plotting import format_table, plot_episode
    from vpf_gym.metrics import episode_metrics

    check_speeds(args.speed)
    obs, size = _policy_settings(args.agent, args.obs, args.camera_size)
    env = make_run_env(args, obs, size)
    try:
        agent = make_agent(args.agent, env)
        platform = None if args.platform == "none" else args.platform
        started = time.perf_counter()
        trace = run_episode(env, agent, seed=args.seed, max_steps=args.max_steps, platform=platform)
        wall = time.perf_counter() - started  # [s]
        health = env.get_wrapper_attr("last_info") if args.link is not None else None
    finally:
        env.close()  # also finishes the video file
    metrics = episode_metrics(trace, samples=args.samples)
    label = f"{agent_label(args.agent)} on '{args.path}' at v = {args.speed:g} m/s, {obs} obs"
    if args.link is not None:
        label += f", robot link {args.link}, source {args.source or 'default'}"
    elif args.path == "random" or env.get_wrapper_attr("randomization").enabled:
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
    for key in ("time_to_loss", "progress"):  # no loss; no map (the robot)
        if math.isnan(metrics[key]):
            shown[key] = "-"
    print(format_table([shown], cols))
    counters = getattr(getattr(agent, "controller", None), "counters", None)
    if counters is not None:
        print("solver events:", counters.as_dict())
    os.makedirs(args.out, exist_ok=True)
    name = os.path.splitext(os.path.basename(args.agent.partition(":")[2] or args.agent))[0]
    stem = os.path.join(args.out, f"{name}_{args.path}_v{args.speed:g}")
    write_trace_csv(trace, stem + ".csv")
    path = env.get_wrapper_attr("path" if args.link is None else "sim_path")
    plot_episode(
        trace,
        path,  # None on the robot: it has no map
        stem + ".png",
        title=label,
        horizon=env.get_wrapper_attr("task_spec").camera.H,
        time_label="simulated time [s]" if args.link is None else "wall-clock time [s]",
    )
    print(f"wrote {stem}.png and {stem}.csv")
    if args.video:
        frames, fps = env.get_wrapper_attr("frames"), env.get_wrapper_attr("fps")
        print(f"wrote {args.video} ({frames} frames at {fps:g} fps)")
    if args.record:
        print(f"wrote {args.record} ({env.get_wrapper_attr('frames')} frames)")
    print(_clock(trace, args.link is None, wall, env.get_wrapper_attr("task_spec").dt))
    if health:
        from vpf_gym.real.health import run_summary

        print(run_summary(health))
    print(_outcome(trace))
    return 0 if trace.success else 1


def _clock(trace: Any, simulated: bool, wall: float, dt: float) -> str:
    """Which clock the run's times are on: the simulator's, or the robot's wall clock;
    ``wall`` [s] the run's wall-clock time, ``dt`` [s] the control period Ts."""
    steps = len(trace) - 1
    if not simulated:
        return f"times are wall-clock time on the robot ({steps} steps of Ts = {dt:g} s)"
    return (
        f"times are simulated time ({steps} steps of Ts = {dt:g} s); the run took "
        f"{wall:.1f} s of wall-clock time"
    )


def add_run_parser(
    sub: Any, formatter: type[argparse.HelpFormatter], exit_codes: str, debug_help: str
) -> None:
    """Add the ``run`` subcommand to ``sub`` (the ``vpf-gym`` subparsers)."""
    from vpf_gym.rl.policy_io import shipped_names  # no torch: the names of the files

    run = sub.add_parser(
        "run",
        help="run one agent on a path, print metrics, write a figure",
        description="Run one agent on a path from reset(seed), print the paper's metrics "
        "and how the run ended, write a figure and a CSV of every frame (and a video).",
        epilog=exit_codes,
        formatter_class=formatter,
    )
    run.add_argument(
        "--agent",
        default="fc",
        help="nc, sc, fc (NMPC: nominal, stable, feasible), nc_eq, sc_eq, fc_eq "
        "(regulating theta_r to the curve equilibrium), pid, pure_pursuit, distilled_fc "
        "(FC distilled into an MLP, shipped with the package), a policy shipped with the "
        f"package by name ({', '.join(shipped_names()) or 'none'}), "
        "or <algo>:<model.zip> / <model.zip>, a Stable-Baselines3 policy with its JSON "
        "sidecar <model>.json (which names the algorithm and the observation type)",
    )
    run.add_argument("--speed", type=positive_float, default=0.1, help="forward speed v [m/s], > 0")
    run.add_argument(
        "--path",
        default="paper",
        help="paper, paper_sharp, paper_family (its default member), line, circle, "
        "s_curve, figure_eight or random (a new random path per seed)",
    )
    run.add_argument(
        "--obs",
        default=None,
        choices=["rgb", "gray", "features", "state", "dict"],
        help="what the agent sees: the camera image (rgb, gray), the vision estimate of "
        "the path's features (features), the simulator's ground truth (state), or image "
        "and features (dict) (default: rgb; a policy's from its JSON sidecar)",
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
        type=non_negative_int,
        default=0,
        help="reset seed, an integer >= 0 (changes the run only on path random or with "
        "randomization)",
    )
    run.add_argument(
        "--samples",
        type=positive_int,
        default=None,
        help="compute the metrics over the first N samples (N Ts of env time) only (Table 3: 60)",
    )
    run.add_argument(
        "--max-steps",
        type=positive_int,
        default=None,
        help="stop after N decisions (agent steps)",
    )
    from vpf_gym.experiments.platform import PLATFORMS

    run.add_argument(
        "--platform",
        default="none",
        choices=list(PLATFORMS),
        help="the computer in the loop: each decision's solver work is priced on it "
        "(vpf_gym.experiments.platform) and delays its action; compute time beyond Ts drops camera "
        "frames. none: no delay; paper_pc: the paper's PC (fitted, vpf_gym/paper_fit.json)",
    )
    run.add_argument("--out", default="vpf_gym_out", help="folder for the figure and the CSV")
    run.add_argument(
        "--video",
        default=None,
        metavar="FILE.mp4|FILE.gif",
        help="also write the top-down view of the whole run (with the camera inset) to "
        "this H.264 MP4 (the video extra: imageio-ffmpeg) or GIF file, one frame per step "
        "at 1 / Ts fps",
    )
    run.add_argument(
        "--link",
        default=None,
        metavar="SPEC",
        help="run on the robot (vpf_gym/RealRobot-v0) over this link: ev3:PORT (EV3 "
        "direct commands, e.g. ev3:/dev/rfcomm0), bridge:PORT (the Arduino bridge) or sim "
        "(a simulated robot; with --source sim a dry run of the whole robot stack)",
    )
    run.add_argument(
        "--source",
        "--camera",  # its former name, still accepted
        dest="source",
        default=None,
        metavar="SRC",
        help="with --link: the image source: a webcam index (0), a video file, a recording "
        "FILE.npz (replayed frame by frame) or sim (default: sim for --link sim, else 0)",
    )
    run.add_argument(
        "--calibration",
        default=None,
        metavar="FILE",
        help="with --link: the camera calibration of vpf-gym calibrate (default: the "
        "ideal camera, for dry runs)",
    )
    run.add_argument(
        "--record",
        default=None,
        metavar="FILE.npz",
        help="save every camera frame with the state, the action and the timings "
        "(replay it with --link sim --source FILE.npz)",
    )
    run.set_defaults(func=run_command)
