"""How the geometry-drawn camera image (``vision.tape_render``) differs from today's raster warp.

What it does, top to bottom:

1. Builds ``VisualPathFollow-v1`` (clean rgb images) with a new seeded random path per
   reset (``max_curvature`` 2.5 1/m, as ``vision_accuracy.py``), and for each path a
   :class:`~vpf_gym.vision.tape_render.TapeScene` of it with the env's tape width and
   floor texture strength.
2. Places the robot at random poses exactly as ``vision_accuracy.py`` does (arc length
   s uniform along the path, Z uniform in +-``--max-offset`` m, theta_r uniform in
   +-``--max-heading`` rad, then one env step with a zero turn command: ``info`` is the
   ground truth at the pose), and makes the camera image at that pose twice: today's
   ``Floor.camera_image`` (the warp of the 2 mm floor raster) and ``tape_render.render``
   (the tape drawn from the path's geometry), the latter both with the nominal tape
   width and with the raster's (rounded to whole 2 mm texels).
3. Reports the mean absolute pixel difference between the images (all pixels, and the
   pixels within 3 px of the tape's edges in either image), and per renderer the vision
   estimate's detection rate and median / p95 errors against the ground truth, over the
   same poses.

Usage::

    python benchmarks/tape_render.py --seed 0 --samples 1000 --per-path 20

Flags:

* ``--seed`` base seed (path p is reset with seed + p; pose draws from
  ``numpy.random.default_rng(seed)``).
* ``--samples`` number of poses; ``--per-path`` poses per random path.
* ``--max-offset`` [m] and ``--max-heading`` [rad] range of the random Z and theta_r.
* ``--out`` Markdown file for the table (``-`` to print only).
"""

from __future__ import annotations

import argparse
import math
import sys

import cv2
import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401 - registers VisualPathFollow-v1
from vpf_gym.envs.ground import FLOOR_TEXTURE_STD, RESOLUTION
from vpf_gym.vision.features import extract
from vpf_gym.vision.tape_render import TapeScene, render

RENDERERS = ("raster warp (today)", "tape_render, raster's width", "tape_render, nominal width")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--samples", type=int, default=1000, help="poses")
    p.add_argument("--per-path", type=int, default=20, help="poses per random path")
    p.add_argument("--max-offset", type=float, default=0.12, help="[m] |Z| range of poses")
    p.add_argument("--max-heading", type=float, default=0.7, help="[rad] |theta_r| range")
    p.add_argument("--out", default="benchmarks/results/tape_render.md", help="Markdown file")
    return p.parse_args(argv)


def run(args: argparse.Namespace) -> dict:
    env = gym.make(
        "VisualPathFollow-v1",
        path="random",
        obs_type="rgb",
        path_options={"max_curvature": 2.5, "length": 4.0, "lead": 0.1},
    )
    u = env.unwrapped
    rng = np.random.default_rng(args.seed)
    truth, est = [], {r: [] for r in RENDERERS}
    diff_all, diff_edge = {r: [] for r in RENDERERS[1:]}, {r: [] for r in RENDERERS[1:]}
    n_paths = math.ceil(args.samples / args.per_path)
    for p in range(n_paths):
        env.reset(seed=args.seed + p)
        path, cam, floor = u.path, u.camera, u.floor
        width = path.line_width or u.task.line_width
        drawn = max(1, round(width / RESOLUTION)) * RESOLUTION
        seed = int(rng.integers(2**32))
        scenes = {
            RENDERERS[1]: TapeScene.from_path(
                path, drawn, texture_std=FLOOR_TEXTURE_STD, seed=seed
            ),
            RENDERERS[2]: TapeScene.from_path(
                path, width, texture_std=FLOOR_TEXTURE_STD, seed=seed
            ),
        }
        for _ in range(min(args.per_path, args.samples - p * args.per_path)):
            s = rng.uniform(0.15, path.length - 0.4)
            z = rng.uniform(-args.max_offset, args.max_offset)
            th = rng.uniform(-args.max_heading, args.max_heading)
            u.place(s, z, th)
            _, _, _, _, info = env.step(np.zeros(1, np.float32))
            pose = tuple(u.robot.pose)
            truth.append(
                (info["Z"], info["theta_r"], info["curvature"], float(info["path_visible"]))
            )
            images = {RENDERERS[0]: floor.camera_image(cam, pose)}
            for name, scene in scenes.items():
                images[name] = render(scene, pose, cam)
            ref = images[RENDERERS[0]].astype(np.int16)
            for name in RENDERERS[1:]:
                d = np.abs(images[name].astype(np.int16) - ref).mean(axis=2)
                diff_all[name].append(float(d.mean()))
                # pixels near a tape edge in either image (where the renderers differ most)
                dark = [(im.mean(axis=2) < 120).astype(np.uint8) for im in (images[name], ref)]
                edges = sum(
                    cv2.morphologyEx(m, cv2.MORPH_GRADIENT, np.ones((7, 7), np.uint8)) for m in dark
                )
                if edges.any():
                    diff_edge[name].append(float(d[edges > 0].mean()))
            for name, image in images.items():
                f = extract(image, cam)
                est[name].append((f.Z, f.theta_r, f.curvature, float(f.visible)))
    env.close()
    return {
        "truth": np.array(truth),
        "est": {k: np.array(v) for k, v in est.items()},
        "diff_all": {k: np.array(v) for k, v in diff_all.items()},
        "diff_edge": {k: np.array(v) for k, v in diff_edge.items()},
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    res = run(args)
    truth = res["truth"]
    seen = truth[:, 3] > 0
    lines = [
        "# Geometry-drawn camera image vs today's raster warp",
        "",
        f"Command: `python benchmarks/tape_render.py --seed {args.seed} --samples "
        f"{args.samples} --per-path {args.per_path} --max-offset {args.max_offset} "
        f"--max-heading {args.max_heading}`",
        "",
        'Random paths (`path="random"`, max |c| = 2.5 1/m, 4 m), clean rgb images, random '
        f"poses (|Z| <= {args.max_offset} m, |theta_r| <= {args.max_heading} rad), the same "
        f"poses for every renderer; floor mottling {FLOOR_TEXTURE_STD:g} grey levels in "
        "all (the raster's and the hashed field are different random fields). Errors of "
        "`vision.features.extract` against the env's ground truth over the poses where "
        "both see the path; detection = % of env-visible poses the extractor sees.",
        "",
        "| renderer | poses | env-visible | detection % | false | "
        "Z err mm median / p95 | theta_r err rad median / p95 | c err 1/m median / p95 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in RENDERERS:
        est = res["est"][name]
        vis = est[:, 3] > 0
        both = seen & vis
        err = np.abs(est[both, :3] - truth[both, :3])
        med, p95 = np.median(err, axis=0), np.percentile(err, 95, axis=0)
        lines.append(
            f"| {name} | {len(truth)} | {seen.sum()} | {100 * both.sum() / max(seen.sum(), 1):.1f} "
            f"| {(vis & ~seen).sum()} | {1e3 * med[0]:.2f} / {1e3 * p95[0]:.2f} "
            f"| {med[1]:.4f} / {p95[1]:.4f} | {med[2]:.3f} / {p95[2]:.3f} |"
        )
    ref = res["est"][RENDERERS[0]]
    lines += [
        "",
        "Image agreement with the raster warp (mean absolute difference over the RGB "
        "channels, grey levels; *edges*: the pixels within 3 px of a tape edge in either "
        "image), and the estimate's difference between the two renderers on the poses "
        "where both see the path:",
        "",
        "| renderer | all pixels mean / p95 | edge pixels mean / p95 | same visibility % | "
        "|dZ| mm median / p95 | |d theta_r| rad median / p95 |",
        "|---|---|---|---|---|---|",
    ]
    for name in RENDERERS[1:]:
        est = res["est"][name]
        a, e = res["diff_all"][name], res["diff_edge"][name]
        both = (est[:, 3] > 0) & (ref[:, 3] > 0)
        dz = np.abs(est[both, 0] - ref[both, 0]) * 1e3
        dth = np.abs(est[both, 1] - ref[both, 1])
        same = 100 * np.mean((est[:, 3] > 0) == (ref[:, 3] > 0))
        lines.append(
            f"| {name} | {a.mean():.2f} / {np.percentile(a, 95):.2f} | {e.mean():.2f} / "
            f"{np.percentile(e, 95):.2f} | {same:.1f} | {np.median(dz):.2f} / "
            f"{np.percentile(dz, 95):.2f} | {np.median(dth):.4f} / {np.percentile(dth, 95):.4f} |"
        )
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out != "-":
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
