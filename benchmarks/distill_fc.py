"""Distil the paper's FC NMPC into a small MLP (behaviour cloning + DAgger), and evaluate it.

Training (the default): iteration 0 rolls out FC itself and records, for every frame in
which the path is visible, the policy's inputs (:mod:`vpf_gym.agents.distilled`: Z, theta_r,
c from the vision module, the speed v) and FC's command omega on that frame (behaviour
cloning). Each later iteration rolls out the current student, mixed with FC: at each
step FC's command is applied with probability beta = ``--beta`` ** iteration, the
student's otherwise. FC runs in shadow on every frame the student sees (the same camera
image through the same vision module; its own warm start carried along the student's
trajectory), and its decision labels that frame. The frames of all iterations are
aggregated and the MLP retrained (warm started) after each one (DAgger, Ross et al.
2011). The episodes of an iteration are

* the ``paper`` path (:class:`vpf_gym.experiments.paper_setup.PaperSetup`: its curvature scale,
  wheel-speed window, the paper's three-point curvature estimate) at 0.05, 0.1 and
  0.2 m/s, reset seeds ``--seed`` * 1000 + 100 + k;
* random paths (``path="random"``, length 4 m, max curvature 1.8 1/m, the RL training
  distribution) at the same speeds, reset seeds ``--seed`` * 1000 + 500 + k: disjoint
  from the held-out evaluation paths 10000-10009 and the evaluation seeds 0-9;

all from rgb observations, with start offsets and headings drawn uniformly within
``--start-offset`` and ``--start-heading`` so that the student sees recoveries, and the
vision's curvature method alternating between ``three_point`` and ``lsq`` from episode
to episode (FC and the student use the same one). Training uses torch on the CPU with
one thread; running the result needs NumPy only. Writes ``--out`` (``.npz``) and its
JSON sidecar (same name, ``.json``: data, iterations, seeds, command).

Evaluation (``--evaluate``): FC and distilled_fc on the same seeded episodes, written
to ``--results``. The paper path at 0.05, 0.1 and 0.2 m/s as in the paper experiment
(:class:`~vpf_gym.experiments.paper_setup.PaperSetup`, start pose noise +-3 mm / +-5 mrad, the
``paper_pc`` platform in the loop) over reset seeds 0 .. ``--eval-seeds`` - 1; the 10
held-out random paths (reset seeds 10000-10009, never used in training) at the same
speeds as the leaderboard runs them (default env, lsq vision, no platform). Per setting:
completion rate with its Wilson 95 % interval, median Z_IAE, theta_IAE and omega_TV, and
compute per decision: the wall time of ``predict`` (image to action; median and p99),
its decision-only part (FC's ``decide``, the NMPC solve, against the MLP's) and the
rest (the vision module and the action mapping, shared by both).

Usage:
  python benchmarks/distill_fc.py                      # train -> vpf_gym/data/distilled_fc.npz
  python benchmarks/distill_fc.py --evaluate           # -> benchmarks/results/distilled_fc.md

Flags:
  --iterations     DAgger iterations after the behaviour-cloning one (iteration 0)
  --paper-episodes paper-path episodes per speed per iteration
  --random-episodes  random-path episodes per speed per iteration
  --beta           mixture base: FC acts with probability beta ** iteration
  --start-offset   [m] start Z drawn uniformly in +- this (training episodes)
  --start-heading  [rad] start theta_r drawn uniformly in +- this (training episodes)
  --hidden         widths of the hidden tanh layers, comma separated
  --inputs         the policy's inputs, comma separated (see vpf_gym.agents.distilled.INPUTS)
  --epochs         Adam epochs over the aggregated data after each iteration
  --lr             Adam learning rate
  --batch          minibatch size
  --seed           seed of the episode seeds, the weight init and the mixture draws
  --out            weights file to write (.npz; the sidecar is the same name, .json)
  --evaluate       evaluate --out against FC instead of training
  --eval-seeds     paper-path reset seeds 0 .. N-1 in the evaluation
  --results        Markdown file the evaluation writes
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.agents.distilled import INPUTS, DistilledFC, MLPPolicy
from vpf_gym.agents.distilled.dagger import mixture_rollout
from vpf_gym.agents.distilled.training import columns, fit, init_policy
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.paper_setup import SPEEDS, PaperSetup
from vpf_gym.experiments.platform import make_platform
from vpf_gym.metrics import episode_metrics
from vpf_gym.mpc_agents.agent import FeasibleNMPC
from vpf_gym.stats import wilson_interval

RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}  # the RL training distribution
HELD_OUT = tuple(range(10_000, 10_010))  # evaluation only: never a training seed
VISION = ("three_point", "lsq")
# Input ranges the policy clips to (the vision window, the NMPC's c_max, the speeds,
# omega_max): beyond them it was never trained.
RANGES = {
    "Z": (-0.1, 0.1),  # [m]
    "theta_r": (-0.8, 0.8),  # [rad]
    "curvature": (-5.0, 5.0),  # [1/m]
    "speed": (0.05, 0.2),  # [m/s]
    "prev_omega": (-2.0, 2.0),  # [rad/s]
}


# ---------------------------------------------------------------------- environments
def make_env(path: str, speed: float, offset: float, heading: float) -> gym.Env:
    """The rgb env of a training episode on ``path`` (``"paper"`` or ``"random"``)."""
    setup = PaperSetup.fitted(start_offset=offset, start_heading=heading)
    kwargs = setup.env_kwargs(speed)
    if path == "random":
        kwargs["path"], kwargs["path_options"] = "random", dict(RANDOM_OPTIONS)
    return gym.make("VisualPathFollow-v1", **kwargs)


# ---------------------------------------------------------------------- rollouts
def rollout(
    env: gym.Env,
    seed: int,
    vision: str,
    student: MLPPolicy | None,
    beta: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """One DAgger episode (:func:`vpf_gym.agents.distilled.dagger.mixture_rollout`) with FC
    as the teacher and, given weights, the distilled student."""
    fc = FeasibleNMPC.from_env(env, vision_method=vision)
    agent = DistilledFC.from_env(env, vision_method=vision, weights=student) if student else None
    return mixture_rollout(env, fc, agent, seed, beta, rng)


# ---------------------------------------------------------------------- training
def teacher_backend() -> str:
    """How FC solves here: ``sqp-compiled`` with a C compiler, else ``sqp``."""
    env = make_env("paper", 0.1, 0.0, 0.0)
    backend = FeasibleNMPC.from_env(env).controller.backend
    env.close()
    return backend


def train(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    inputs = tuple(args.inputs.split(","))
    hidden = tuple(int(h) for h in args.hidden.split(","))
    rng = np.random.default_rng(args.seed)  # the mixture draws
    paper_seeds = [args.seed * 1000 + 100 + k for k in range(args.paper_episodes)]
    random_seeds = [args.seed * 1000 + 500 + k for k in range(args.random_episodes)]
    used = {s + 37 * i for s in paper_seeds + random_seeds for i in range(args.iterations + 1)}
    if used & set(HELD_OUT) or used & set(range(args.eval_seeds)):
        raise SystemExit("training reset seeds overlap the evaluation seeds; change --seed")
    x_all = np.zeros((0, len(INPUTS)))
    y_all = np.zeros(0)
    policy: MLPPolicy | None = None
    log: list[dict[str, Any]] = []
    for it in range(args.iterations + 1):
        t0 = time.perf_counter()
        beta = 1.0 if it == 0 else args.beta**it
        episodes = done = frames = 0
        # Each iteration draws fresh start poses: the seeds shift with the iteration.
        for speed in SPEEDS:
            for path, seeds in (("paper", paper_seeds), ("random", random_seeds)):
                env = make_env(path, speed, args.start_offset, args.start_heading)
                for k, seed in enumerate(seeds):
                    vision = VISION[(episodes + k) % len(VISION)]
                    x, y, ok = rollout(env, seed + 37 * it, vision, policy, beta, rng)
                    x_all, y_all = np.vstack([x_all, x]), np.concatenate([y_all, y])
                    frames += len(y)
                    done += ok
                episodes += len(seeds)
                env.close()
        t_roll = time.perf_counter() - t0
        if policy is None:  # the input scalings come from the behaviour-cloning data
            policy = init_policy(
                inputs, hidden, columns(x_all, inputs), RANGES, args.omega_scale, args.seed
            )
        policy, losses = fit(
            policy, columns(x_all, inputs), y_all, args.epochs, args.lr, args.batch, args.seed
        )
        row = {
            "iteration": it,
            "beta": beta,
            "episodes": episodes,
            "completed": done,
            "frames": frames,
            "aggregated": len(y_all),
            **losses,
            "rollout_s": round(t_roll, 1),
            "fit_s": round(time.perf_counter() - t0 - t_roll, 1),
        }
        log.append(row)
        print(json.dumps(row), flush=True)
    assert policy is not None
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    policy.save(args.out)
    import torch

    iters = range(args.iterations + 1)
    meta = {
        "agent": "distilled_fc",
        "teacher": "fc: FeasibleNMPC.from_env(env, vision_method=...), reference zero, "
        f"on_failure fallback, solver backend {teacher_backend()}",
        "command": " ".join(["python benchmarks/distill_fc.py", *sys.argv[1:]]),
        "args": vars(args),
        "inputs": list(inputs),
        "hidden": list(hidden),
        "activation": "tanh",
        "input_ranges": {n: RANGES[n] for n in inputs},
        "data": {
            "observations": "rgb through the vision module (curvature method alternating "
            + " / ".join(VISION)
            + " per episode), frames with the path visible",
            "labels": "FC's omega on the same frame, FC run in shadow with its own warm start",
            "paper_path": {
                "setup": "PaperSetup.fitted(start_offset, start_heading)",
                "reset_seeds": sorted({s + 37 * i for s in paper_seeds for i in iters}),
            },
            "random_paths": {
                "path_options": RANDOM_OPTIONS,
                "reset_seeds": sorted({s + 37 * i for s in random_seeds for i in iters}),
            },
            "reset_seed_of_iteration": "base seed + 37 * iteration",
            "speeds": list(SPEEDS),
            "start_offset_m": args.start_offset,
            "start_heading_rad": args.start_heading,
            "held_out_never_used": list(HELD_OUT),
        },
        "dagger": {
            "iterations": args.iterations,
            "beta": "1 at iteration 0 (behaviour cloning), then beta ** iteration",
            "log": log,
        },
        "seed": args.seed,
        "train_time_s": round(time.perf_counter() - t_start, 1),
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "torch": torch.__version__,
        },
    }
    with open(os.path.splitext(args.out)[0] + ".json", "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=1)
    print(f"weights -> {args.out} ({meta['train_time_s']} s)")
    return 0


# ---------------------------------------------------------------------- evaluation
def timed_decide(agent: Any) -> list[float]:
    """Record the wall time [s] of each of ``agent``'s ``decide`` calls into a list."""
    times: list[float] = []
    inner = agent.decide

    def decide(o: Any) -> float:
        t0 = time.perf_counter()
        out = inner(o)
        times.append(time.perf_counter() - t0)
        return out

    agent.decide = decide
    return times


def eval_episode(
    name: str,
    make: Callable[[], gym.Env],
    seed: int,
    agent_kwargs: dict[str, Any],
    plat: Any,
) -> dict[str, Any]:
    """One episode of the registered agent ``name``; metrics and per-decision times."""
    env = make()
    agent = make_agent(name, env, **agent_kwargs)
    decide = timed_decide(agent)
    trace = run_episode(env, agent, seed=seed, platform=plat)
    env.close()
    wall = trace["compute_time"][1:]
    modelled = trace["platform_time"][1:] if "platform_time" in trace else np.zeros(1)
    return {
        **episode_metrics(trace),
        "wall": wall[np.isfinite(wall)].tolist(),
        "decide": decide,
        "modelled": modelled[np.isfinite(modelled)].tolist(),
    }


def evaluate(args: argparse.Namespace) -> int:
    setup = PaperSetup.fitted()
    fc_paper = setup.agent_kwargs("FC", "zero")  # as the paper experiment runs FC
    paper_kwargs = {
        "fc": fc_paper,
        "distilled_fc": {"vision_method": setup.vision_method, "weights": args.out},
    }
    random_kwargs: dict[str, dict[str, Any]] = {"fc": {}, "distilled_fc": {"weights": args.out}}
    settings: list[tuple[str, float, Callable[[], gym.Env], list[int], Any, Any]] = []
    for speed in SPEEDS:
        settings.append(
            (
                "paper",
                speed,
                lambda v=speed: gym.make("VisualPathFollow-v1", **setup.env_kwargs(v)),
                list(range(args.eval_seeds)),
                paper_kwargs,
                make_platform(setup.platform),
            )
        )
    for speed in SPEEDS:
        settings.append(
            (
                "held-out random",
                speed,
                lambda v=speed: gym.make(
                    "VisualPathFollow-v1",
                    speed=v,
                    path="random",
                    obs_type="rgb",
                    path_options=dict(RANDOM_OPTIONS),
                ),
                list(HELD_OUT),
                random_kwargs,
                None,
            )
        )
    rows, goal = [], []
    summary: list[tuple[bool, float, float]] = []
    for path, speed, make, seeds, kwargs, plat in settings:
        res: dict[str, list[dict[str, Any]]] = {"fc": [], "distilled_fc": []}
        for seed in seeds:  # interleaved, so that both see the same machine load
            for name in res:
                res[name].append(eval_episode(name, make, seed, kwargs[name], plat))
        cell: dict[str, dict[str, float]] = {}
        for name, runs in res.items():
            n_ok = int(sum(r["completed"] >= 1.0 for r in runs))
            lo, hi = wilson_interval(n_ok, len(runs))
            wall = np.concatenate([r["wall"] for r in runs]) * 1e3
            dec = np.concatenate([r["decide"] for r in runs]) * 1e3
            cell[name] = {
                "ok": n_ok,
                "n": len(runs),
                "lo": lo,
                "hi": hi,
                "wall_med": float(np.median(wall)),
                "wall_p99": float(np.percentile(wall, 99)),
                "dec_med": float(np.median(dec)),
                "dec_p99": float(np.percentile(dec, 99)),
                "rest_med": float(np.median(wall) - np.median(dec)),
                "model_med": float(np.median(np.concatenate([r["modelled"] for r in runs]))) * 1e3,
                **{
                    k: float(np.median([r[k] for r in runs]))
                    for k in ("Z_IAE", "theta_IAE", "omega_TV")
                },
            }
        fc = cell["fc"]
        for name, c in cell.items():
            rows.append(
                f"| {path} | {speed:g} | {name} | {c['ok']}/{c['n']} "
                f"[{c['lo']:.2f}, {c['hi']:.2f}] | {c['Z_IAE']:.3g} | {c['theta_IAE']:.3g} | "
                f"{c['omega_TV']:.3g} | {c['wall_med']:.3f} / {c['wall_p99']:.3f} | "
                f"{c['dec_med'] * 1e3:.1f} / {c['dec_p99'] * 1e3:.1f} | {c['rest_med']:.3f} | "
                f"{c['wall_med'] / fc['wall_med']:.2f} | {c['dec_med'] / fc['dec_med']:.3f} | "
                + (f"{c['model_med']:.1f} |" if plat is not None else "- |")
            )
        d = cell["distilled_fc"]
        goal.append(
            f"| {path} | {speed:g} | {'yes' if d['ok'] >= fc['ok'] else 'NO'} "
            f"({d['ok']} vs {fc['ok']} of {fc['n']}) | "
            f"{'yes' if d['dec_med'] <= fc['dec_med'] / 10 else 'NO'} "
            f"({d['dec_med'] / fc['dec_med']:.3f}) | "
            f"{'yes' if d['wall_med'] <= fc['wall_med'] / 10 else 'NO'} "
            f"({d['wall_med'] / fc['wall_med']:.2f}) | "
            + (
                f"{'yes' if d['model_med'] <= fc['model_med'] / 10 else 'NO'} "
                f"({d['model_med']:.1f} vs {fc['model_med']:.1f} ms) |"
                if plat is not None
                else "- |"
            )
        )
        summary.append(
            (d["ok"] >= fc["ok"], d["dec_med"] / fc["dec_med"], d["wall_med"] / fc["wall_med"])
        )
        print(rows[-2], rows[-1], sep="\n", flush=True)
    with open(os.path.splitext(args.out)[0] + ".json", encoding="utf-8") as f:
        meta = json.load(f)
    text = [
        "# distilled_fc: FC distilled into an MLP",
        "",
        f"Written by `python benchmarks/distill_fc.py --evaluate --eval-seeds {args.eval_seeds}"
        f" --out {args.out}`. Policy: `{args.out}` (inputs {', '.join(meta['inputs'])}; "
        f"hidden {meta['hidden']} tanh), trained by `{meta['command']}` in "
        f"{meta['train_time_s']} s ({meta['dagger']['iterations']} DAgger iterations after "
        f"behaviour cloning, {meta['dagger']['log'][-1]['aggregated']} labelled frames, seed "
        f"{meta['seed']}; see `{os.path.splitext(args.out)[0]}.json`).",
        "",
        "Settings. **paper**: the paper experiment's setup (`PaperSetup.fitted()`: rgb, "
        "three-point curvature, start pose noise +-3 mm / +-5 mrad, the `paper_pc` "
        f'platform in the loop; FC with the experiment\'s `on_failure="saturate"`), reset '
        f"seeds 0-{args.eval_seeds - 1}. **held-out random**: "
        "10 random paths (length 4 m, max curvature 1.8 1/m) with reset seeds 10000-10009, "
        "never used in training, as the leaderboard runs them (rgb, lsq curvature, no "
        "platform, no start noise). Both agents run the same episodes, interleaved.",
        "",
        "Columns: completed episodes with the Wilson 95 % interval; medians over episodes of "
        "Z_IAE [m s], theta_IAE [rad s], omega_TV [rad/s]; compute per decision: the wall "
        "time of `predict` (image to action) median / p99 [ms]; its decision-only part "
        "(`decide`: FC's NMPC solve, the MLP's forward pass) median / p99 [us]; the rest "
        "(vision module and action mapping, shared by both; median wall minus median "
        "decide) [ms]; and the ratios to FC of the median wall time and of the median "
        "decision time. On the `paper_pc` platform model the MLP is one policy evaluation "
        "(`Work(evaluations=1)`, priced 0 s there) against FC's SQP iterations: the last "
        "column is the median modelled compute time per decision on that platform.",
        "",
        "| path | v [m/s] | agent | completed [95 % CI] | Z_IAE | theta_IAE | omega_TV | "
        "wall med / p99 [ms] | decide med / p99 [us] | rest [ms] | wall / FC | decide / FC | "
        "paper_pc model [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "## The goal: completes at least as often as FC, at <= 1/10 of FC's compute per step",
        "",
        "| path | v [m/s] | completes >= FC | decision <= FC / 10 | whole step <= FC / 10 | "
        "paper_pc model <= FC / 10 |",
        "|---|---|---|---|---|---|",
        *goal,
        "",
        f"Completion: at least FC's on {sum(s[0] for s in summary)} of {len(summary)} "
        f"settings. Decision-only compute (the MLP against FC's NMPC solve, median wall "
        f"time): {min(s[1] for s in summary):.3f}-{max(s[1] for s in summary):.3f} of FC's. "
        f"Whole step (image to action): {min(s[2] for s in summary):.2f}-"
        f"{max(s[2] for s in summary):.2f} of FC's: the vision module, which both agents run "
        "on every frame, is most of a step, and distillation does not touch it.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, shared; Python "
        f"{platform.python_version()}; FC runs its compiled SQP when a C compiler is found. "
        "Wall times are noisy on a shared machine; the ratios come from the same run.",
        "",
    ]
    os.makedirs(os.path.dirname(os.path.abspath(args.results)), exist_ok=True)
    with open(args.results, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print(f"-> {args.results}")
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=6, help="DAgger iterations after BC")
    p.add_argument(
        "--paper-episodes", type=int, default=3, help="paper-path episodes per speed per iteration"
    )
    p.add_argument(
        "--random-episodes",
        type=int,
        default=8,
        help="random-path episodes per speed per iteration",
    )
    p.add_argument("--beta", type=float, default=0.5, help="FC acts w.p. beta ** iteration")
    p.add_argument("--start-offset", type=float, default=0.03, help="[m] start Z +- this")
    p.add_argument("--start-heading", type=float, default=0.2, help="[rad] start theta_r +-")
    p.add_argument("--hidden", default="32,32", help="hidden tanh layer widths")
    p.add_argument(
        "--inputs",
        default="Z,theta_r,curvature,speed",
        help=f"policy inputs, comma separated, from {','.join(INPUTS)}",
    )
    p.add_argument("--omega-scale", type=float, default=2.0, help="[rad/s] output scale")
    p.add_argument("--epochs", type=int, default=60, help="Adam epochs per iteration")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate")
    p.add_argument("--batch", type=int, default=256, help="minibatch size")
    p.add_argument("--seed", type=int, default=0, help="seed of episodes, init, mixture")
    p.add_argument("--out", default="vpf_gym/data/distilled_fc.npz", help="weights file (.npz)")
    p.add_argument("--evaluate", action="store_true", help="evaluate --out against FC")
    p.add_argument("--eval-seeds", type=int, default=10, help="paper-path seeds 0..N-1")
    p.add_argument(
        "--results",
        default="benchmarks/results/distilled_fc.md",
        help="Markdown file of the evaluation",
    )
    args = p.parse_args()
    return evaluate(args) if args.evaluate else train(args)


if __name__ == "__main__":
    sys.exit(main())
