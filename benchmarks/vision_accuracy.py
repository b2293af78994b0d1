"""Accuracy and speed of ``vpf_gym.vision.features`` on images rendered by the env.

What it does, top to bottom:

1. Builds ``VisualPathFollow-v1`` with a new seeded random path per reset
   (``max_curvature`` 2.5 1/m) and RGB observations, once with clean images and once
   with the env's noise / blur / brightness / contrast / floor-texture / tape-width
   randomization on.
2. For every path, places the robot at random poses: arc length s uniform along the
   path, Z uniform in +-``--max-offset`` m, theta_r uniform in +-``--max-heading`` rad
   (the pose is set with ``env.unwrapped.robot.reset`` exactly as the env's own reset
   does), then takes one env step with a zero turn command. The observation of that
   step and its ``info`` (Z, theta_r, curvature, path_visible: the env's ground truth
   for the same pose) are compared with :func:`vpf_gym.vision.features.extract`.
3. Reports, per image condition and curvature method, the detection rate (path seen
   when the env says it is visible), false detections, and the median / p95 of
   |Z error|, |theta_r error|, |c error| over the poses where both see the path.
4. Times every extraction and every env step in the same run, plus a bare
   ``cv2.warpPerspective`` of one frame, and reports medians / p99 and their ratios.

Usage::

    python benchmarks/vision_accuracy.py --seed 0 --samples 1000 --per-path 20

Flags:

* ``--seed`` base seed (path p of condition k is reset with seed + p; pose draws come
  from ``numpy.random.default_rng(seed)``).
* ``--samples`` number of poses per image condition (>= 1000 for the issue's table).
* ``--per-path`` poses per random path (a reset draws a new path and floor).
* ``--max-offset`` [m] and ``--max-heading`` [rad] range of the random Z and theta_r.
* ``--out`` Markdown file for the table (``-`` to print only).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import cv2
import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401 - registers VisualPathFollow-v1
from vpf_gym.vision.features import METHODS, extract

CONDITIONS = {
    "clean": {},
    "randomized": {
        "image_noise": 8.0,
        "blur": 1.0,
        "brightness": 0.3,
        "contrast": 0.4,
        "floor_texture": 10.0,
        "line_width": 0.3,
    },
}
HOT_FRAMES = 200  # frames kept for the back-to-back timing
HOT_REPEATS = 5  # passes over them
LOOKAHEAD = 3  # curvature samples ahead of P_r, checked against the path's curvature
LOOKAHEAD_STEP = 0.05  # [m] arc between samples


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--samples", type=int, default=1000, help="poses per image condition")
    p.add_argument("--per-path", type=int, default=20, help="poses per random path")
    p.add_argument(
        "--max-offset",
        type=float,
        default=0.12,
        help="[m] |Z| range of poses (the view spans Z in about -0.20..+0.10)",
    )
    p.add_argument("--max-heading", type=float, default=0.7, help="[rad] |theta_r| range")
    p.add_argument(
        "--out",
        default="benchmarks/results/vision.md",
        help="Markdown output file, '-' for stdout only",
    )
    return p.parse_args(argv)


def run_condition(name: str, args: argparse.Namespace, rng: np.random.Generator) -> dict:
    """Poses, truths, estimates and timings for one image condition."""
    env = gym.make(
        "VisualPathFollow-v1",
        path="random",
        obs_type="rgb",
        path_options={"max_curvature": 2.5, "length": 4.0, "lead": 0.1},
        randomization=CONDITIONS[name],
    )
    u = env.unwrapped
    truth, est, ahead = [], {m: [] for m in METHODS}, []
    t_extract, t_step, frames = [], [], []
    n_paths = math.ceil(args.samples / args.per_path)
    for p in range(n_paths):
        env.reset(seed=args.seed + p)
        path, cam = u.path, u.camera
        for _ in range(min(args.per_path, args.samples - p * args.per_path)):
            s = rng.uniform(0.15, path.length - 0.4)
            z = rng.uniform(-args.max_offset, args.max_offset)
            th = rng.uniform(-args.max_heading, args.max_heading)
            u.place(s, z, th)
            t0 = time.perf_counter()
            obs, _, _, _, info = env.step(np.zeros(1, np.float32))
            t_step.append(time.perf_counter() - t0)
            truth.append(
                (info["Z"], info["theta_r"], info["curvature"], float(info["path_visible"]))
            )
            for m in METHODS:
                t0 = time.perf_counter()
                f = extract(obs, cam, method=m)
                dt = time.perf_counter() - t0
                if m == "lsq":
                    t_extract.append(dt)
                est[m].append((f.Z, f.theta_r, f.curvature, float(f.visible)))
            if info["path_visible"]:
                f = extract(obs, cam, lookahead=LOOKAHEAD, lookahead_step=LOOKAHEAD_STEP)
                s_ahead = info["s"] + f.lookahead_s
                true_c = np.where(
                    s_ahead <= path.length, path.curvature(np.minimum(s_ahead, path.length)), np.nan
                )
                ahead.append(np.abs(f.lookahead_curvature - true_c))
            if len(frames) < HOT_FRAMES:
                frames.append(obs)
    # Back-to-back on stored frames (warm caches), interleaved with the bare warp.
    warp_m = np.array(cam.homography)
    t_hot, t_warp = [], []
    for _ in range(HOT_REPEATS):
        for frame in frames:
            t0 = time.perf_counter()
            extract(frame, cam)
            t_hot.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            cv2.warpPerspective(frame, warp_m, (cam.width, cam.height))
            t_warp.append(time.perf_counter() - t0)
    env.close()
    return {
        "truth": np.array(truth),
        "est": {m: np.array(v) for m, v in est.items()},
        "ahead": np.array(ahead).reshape(-1, LOOKAHEAD),
        "t_extract": np.array(t_extract),
        "t_step": np.array(t_step),
        "t_warp": np.array(t_warp),
        "t_hot": np.array(t_hot),
    }


def accuracy_rows(name: str, res: dict) -> list[str]:
    rows = []
    truth = res["truth"]
    seen = truth[:, 3] > 0
    for m, est in res["est"].items():
        vis = est[:, 3] > 0
        both = seen & vis
        err = np.abs(est[both, :3] - truth[both, :3])
        err[:, 1] = np.abs(np.angle(np.exp(1j * (est[both, 1] - truth[both, 1]))))
        med = np.median(err, axis=0)
        p95 = np.percentile(err, 95, axis=0)
        detection = 100 * both.sum() / max(seen.sum(), 1)
        rows.append(
            f"| {name} | {m} | {len(truth)} | {seen.sum()} | {detection:.1f} "
            f"| {(vis & ~seen).sum()} | {1e3 * med[0]:.2f} / {1e3 * p95[0]:.2f} "
            f"| {med[1]:.4f} / {p95[1]:.4f} | {med[2]:.3f} / {p95[2]:.3f} |"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    results = {name: run_condition(name, args, rng) for name in CONDITIONS}

    lines = [
        "# Vision: accuracy and speed of `vpf_gym.vision.features`",
        "",
        f"Command: `python benchmarks/vision_accuracy.py --seed {args.seed} --samples "
        f"{args.samples} --per-path {args.per_path} --max-offset {args.max_offset} "
        f"--max-heading {args.max_heading}`",
        "",
        'Random paths (`path="random"`, max |c| = 2.5 1/m), random poses '
        f"(|Z| <= {args.max_offset} m, |theta_r| <= {args.max_heading} rad), default 96x128 "
        "camera. Errors over poses where both the env (`info['path_visible']`) and the "
        "extractor see the path; detection = % of env-visible poses the extractor sees; "
        "false = poses the extractor sees but the env does not. "
        f"Randomized: `{CONDITIONS['randomized']}`.",
        "",
        "| images | method | poses | env-visible | detection % | false | "
        "Z err mm median / p95 | theta_r err rad median / p95 | c err 1/m median / p95 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, res in results.items():
        lines += accuracy_rows(name, res)
    lines += [
        "",
        f"Look-ahead (`lookahead={LOOKAHEAD}, lookahead_step={LOOKAHEAD_STEP}`): |c error| "
        "against the path's curvature at s(P_r) + k * step, over env-visible poses; "
        "available = % of those where the sample is not NaN (the path is seen that far).",
        "",
        "| images | k | s ahead m | available % | c err 1/m median / p95 |",
        "|---|---|---|---|---|",
    ]
    for name, res in results.items():
        for k in range(LOOKAHEAD):
            col = res["ahead"][:, k]
            ok = np.isfinite(col)
            med, p95 = (
                (np.median(col[ok]), np.percentile(col[ok], 95)) if ok.any() else (np.nan, np.nan)
            )
            lines.append(
                f"| {name} | {k + 1} | {(k + 1) * LOOKAHEAD_STEP:.2f} | "
                f"{100 * ok.mean():.1f} | {med:.3f} / {p95:.3f} |"
            )
    lines += [
        "",
        'Timing (same run, wall clock, `method="lsq"`, RGB input incl. grey conversion): '
        "*in loop* = each extraction right after its `env.step` (cold caches, as an agent "
        "sees it); *back-to-back* = the first "
        f"{HOT_FRAMES} frames extracted {HOT_REPEATS} times in a row, each followed by one "
        "bare `cv2.warpPerspective` of the same 96x128 RGB frame (the baseline).",
        "",
        "| images | in loop median / p99 us | env step median us | in loop / env step | "
        "back-to-back median / p99 us | warp median us | back-to-back / warp |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, res in results.items():
        te, ts, th, tw = (
            np.median(res[k]) * 1e6 for k in ("t_extract", "t_step", "t_hot", "t_warp")
        )
        lines.append(
            f"| {name} | {te:.0f} / {np.percentile(res['t_extract'], 99) * 1e6:.0f} "
            f"| {ts:.0f} | {te / ts:.2f} | {th:.0f} / {np.percentile(res['t_hot'], 99) * 1e6:.0f}"
            f" | {tw:.0f} | {th / tw:.1f} |"
        )
    lines += [
        "",
        f"Platform: Python {platform.python_version()}, NumPy {np.__version__}, OpenCV "
        f"{cv2.__version__}, {os.cpu_count()} CPU(s) ({platform.machine()}). Wall-clock times "
        "on a shared machine: compare the ratios, not the microseconds.",
        "",
        "Notes: the env's ground truth calls the path visible when its centreline crosses "
        "the horizon inside the image; visibility disagreements sit at the right edge of "
        "the view (Z within about a millimetre of `camera.z_limits[1]`), where the tape is "
        "cut by the image border and its centre is inferred from the inner edge. The p95 "
        "tails come mostly from poses where the tape leaves the image near the horizon, so "
        "little arc is seen on one side of P_r.",
    ]
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out != "-":
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
