"""A/B speed of the vision pipeline, FC's image to action and the camera image, same run.

Runs a worker process per side, alternately (A B A B ...), each importing ``vpf_gym``
from its own source tree: side B is a checkout of the baseline commit (``--baseline``,
e.g. ``git worktree add /tmp/base 189be00``), side A this tree. The frames are made
once, by this tree (rgb observations of the paper path in its newest simulator,
``VisualPathFollow-v1``, driven by ``throughput.py``'s noisy P-controller, seeded), and
handed to both sides in a temporary file; each side builds its own env of the same
camera (the baseline has only ``VisualPathFollow-v0``) and measures, on those frames:

* ``extract``: median time per frame of ``vpf_gym.vision.features.extract``;
* ``fc``: median per frame of FC's ``make_agent("fc", env).predict`` on those frames
  (vision, NMPC, wheel mapping), as ``throughput.py`` measures it;
* ``warp``: median per image of the env's camera image today,
  ``Floor.camera_image(camera, pose)`` (one ``cv2.warpPerspective`` of the floor raster);
* on side A only (new code): ``extract_batch`` per frame over batches of ``--batch``
  frames with 1 and 2 threads, and ``tape_render`` (``vpf_gym.vision.tape_render``) per
  image, one at a time (with the env's floor mottling, and without: a uniform floor)
  and in batches with 1 and 2 threads.

Each number is the best (lowest) of ``--rounds`` worker runs per side, and the ratios
B / A (speed-ups) are formed from those. Machines are noisy: compare the ratios, which
come from the same run.

Usage::

    python benchmarks/vision_speed.py --baseline /tmp/base --rounds 5

Flags:

* ``--baseline`` source tree of the baseline commit (required for the ratios).
* ``--rounds`` worker runs per side (alternating).
* ``--frames`` frames per measurement; ``--repeats`` passes over them per worker.
* ``--batch`` frames per ``extract_batch`` / ``tape_render`` batch.
* ``--seed`` seed of the env reset and the controller noise.
* ``--out`` Markdown file for the table (``-``: print only).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

ENV_IDS = ("VisualPathFollow-v1", "VisualPathFollow-v0")  # the newest this side has first


def _env(seed: int):
    """This side's newest simulator env of the paper path, reset with ``seed``."""
    import gymnasium as gym
    from gymnasium.envs.registration import registry

    import vpf_gym  # noqa: F401

    env = gym.make(next(i for i in ENV_IDS if i in registry))
    obs, info = env.reset(seed=seed)
    return env, obs, info


def _frames(n: int, seed: int):
    """n rgb frames of the paper path, their poses, and the env."""
    env, obs, info = _env(seed)
    rng = np.random.default_rng(seed)
    images, poses = [], []
    for _ in range(n):
        images.append(obs)
        poses.append(tuple(env.unwrapped.robot.pose))
        a = np.clip(-8.0 * info["Z"] - 2.0 * info["theta_r"] + rng.uniform(-0.3, 0.3), -1, 1)
        obs, _, terminated, truncated, info = env.step(np.array([a], np.float32))
        if terminated or truncated:
            obs, info = env.reset()
    return images, poses, env


def _median_us(fn, items, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        for item in items:
            t0 = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def _best_batch_us(fn, n_items: int, repeats: int) -> float:
    """[us] per item: the fastest of ``repeats`` calls of fn() on n_items items (after
    one call untimed: a first call may compile for its argument types)."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n_items * 1e6


def make_frames(path: str, frames: int, seed: int) -> None:
    """Write the frames, their poses and the camera's homography to ``path`` (.npz)."""
    images, poses, env = _frames(frames, seed)
    homography = env.unwrapped.camera.homography
    np.savez(path, images=np.stack(images), poses=np.asarray(poses), homography=homography)


def worker(path: str, repeats: int, batch: int, seed: int) -> dict[str, float]:
    """The measurements of one side, in this process's ``vpf_gym``, on the frames of
    :func:`make_frames` in ``path``."""
    try:
        from vpf_gym.agents.registry import make_agent
    except ImportError:  # a baseline from before the package's layout (189be00)
        from vpf_gym.evaluation import make_agent  # type: ignore[no-redef]
    from vpf_gym.vision.features import extract

    data = np.load(path)
    images = list(data["images"])
    poses = [tuple(p) for p in data["poses"].tolist()]
    env, _, _ = _env(seed)
    u = env.unwrapped
    camera, floor = u.camera, u.floor
    if not np.array_equal(camera.homography, data["homography"]):
        raise RuntimeError("this side's camera is not the one that took the frames")
    for image in images[:20]:  # warm-up: per-camera tables, compiled loops
        extract(image, camera)
    out = {"extract": _median_us(lambda im: extract(im, camera), images, repeats)}
    agent = make_agent("fc", env)
    agent.predict(images[0])  # warm-up: the solver
    agent.reset()
    out["fc"] = _median_us(agent.predict, images, repeats)
    floor.camera_image(camera, poses[0])
    out["warp"] = _median_us(lambda p: floor.camera_image(camera, p), poses, repeats)
    try:
        from vpf_gym.vision.features import extract_batch
        from vpf_gym.vision.tape_render import SceneBatch, TapeScene, render, render_batch
    except ImportError:  # the baseline has neither
        return out
    stack = np.stack(images[:batch])
    for threads in (1, 2):
        extract_batch(stack, camera, num_threads=threads)
        out[f"extract_batch_t{threads}"] = _best_batch_us(
            lambda t=threads: extract_batch(stack, camera, num_threads=t), len(stack), repeats
        )
    scene = TapeScene.from_path(u.path, u.task.line_width)
    render(scene, poses[0], camera)
    out["render"] = _median_us(lambda p: render(scene, p, camera), poses, repeats)
    plain = TapeScene.from_path(u.path, u.task.line_width, texture_std=0.0)
    render(plain, poses[0], camera)
    out["render_plain"] = _median_us(lambda p: render(plain, p, camera), poses, repeats)
    many = np.asarray(poses[:batch])
    scenes = SceneBatch(len(many), [scene] * len(many))  # kept across calls, as an env would
    for threads in (1, 2):
        out[f"render_batch_t{threads}"] = _best_batch_us(
            lambda t=threads: render_batch(scenes, many, camera, num_threads=t),
            len(many),
            repeats,
        )
    return out


def _run_side(src: str, args: argparse.Namespace, *flags: str) -> str:
    """Run this script with ``flags`` in a process importing ``vpf_gym`` from ``src``;
    its last line of output."""
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        *flags,
        f"--frames={args.frames}",
        f"--repeats={args.repeats}",
        f"--batch={args.batch}",
        f"--seed={args.seed}",
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, cwd=src)
    if done.returncode != 0:
        raise RuntimeError(f"worker for {src} failed:\n{done.stderr[-3000:]}")
    return done.stdout.strip().splitlines()[-1] if done.stdout.strip() else ""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--baseline", help="source tree of the baseline commit")
    p.add_argument("--rounds", type=int, default=5, help="worker runs per side, alternating")
    p.add_argument("--frames", type=int, default=300, help="frames per measurement")
    p.add_argument("--repeats", type=int, default=3, help="passes over the frames per worker")
    p.add_argument("--batch", type=int, default=64, help="frames per batch")
    p.add_argument("--seed", type=int, default=0, help="seed of the frames")
    p.add_argument("--out", default="benchmarks/results/vision_speed.md", help="Markdown file")
    p.add_argument("--worker", metavar="FILE", help=argparse.SUPPRESS)
    p.add_argument("--make-frames", metavar="FILE", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.make_frames:
        make_frames(args.make_frames, args.frames, args.seed)
        return 0
    if args.worker:
        print(json.dumps(worker(args.worker, args.repeats, args.batch, args.seed)))
        return 0
    if not args.baseline:
        p.error("--baseline (a checkout of the baseline commit) is required")
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sides = {"A": here, "B": os.path.abspath(args.baseline)}
    best: dict[str, dict[str, float]] = {"A": {}, "B": {}}
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="vision_speed_") as tmp:
        frames = os.path.join(tmp, "frames.npz")
        _run_side(here, args, f"--make-frames={frames}")  # this tree's frames, for both sides
        for _ in range(args.rounds):
            for side, src in sides.items():
                for key, us in json.loads(_run_side(src, args, f"--worker={frames}")).items():
                    best[side][key] = min(us, best[side].get(key, np.inf))
    a, b = best["A"], best["B"]

    def commit(src: str) -> str:
        done = subprocess.run(
            ["git", "-C", src, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        )
        return done.stdout.strip() or "?"

    cmd = (
        f"python benchmarks/vision_speed.py --baseline <checkout of {commit(sides['B'])}> "
        f"--rounds {args.rounds} --frames {args.frames} --repeats {args.repeats} "
        f"--batch {args.batch} --seed {args.seed}"
    )
    lines = [
        "# Vision and camera-image speed, A/B in the same run",
        "",
        f"Command: `{cmd}`  ",
        f"A = this tree ({commit(sides['A'])}), B = baseline ({commit(sides['B'])}); "
        f"{args.rounds} alternating worker runs per side, each number the best of them "
        f"(per-frame medians over {args.frames} rgb frames of the paper path, made by "
        f"A's {ENV_IDS[0]} and the same for both sides, x {args.repeats} passes; "
        f"batches of {args.batch}). Load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.2f}' for x in load_start)} at the start, "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} at the end, {os.cpu_count()} "
        f"cores; Python {platform.python_version()}.",
        "",
        "| what | B (baseline) us | A (this tree) us | speed-up B / A | goal |",
        "|---|---|---|---|---|",
    ]
    rows = [
        ("vision `extract`, one frame", "extract", "extract", ">= 2x"),
        ("FC image -> action (`predict`)", "fc", "fc", ">= 2x"),
        ("`extract_batch`, per frame, 1 thread", "extract", "extract_batch_t1", ""),
        ("`extract_batch`, per frame, 2 threads", "extract", "extract_batch_t2", ""),
        ("camera image: `tape_render`, one image", "warp", "render", ">= 3x"),
        ("camera image: `tape_render`, one image, no mottling", "warp", "render_plain", ""),
        ("camera image: `render_batch`, per image, 1 thread", "warp", "render_batch_t1", ""),
        ("camera image: `render_batch`, per image, 2 threads", "warp", "render_batch_t2", ""),
    ]
    for name, kb, ka, goal in rows:
        if kb in b and ka in a:
            lines.append(f"| {name} | {b[kb]:.1f} | {a[ka]:.1f} | {b[kb] / a[ka]:.2f}x | {goal} |")
    lines += [
        "",
        "B's camera image is today's `Floor.camera_image` (a `cv2.warpPerspective` of the "
        "20 MB floor raster); A's is `vpf_gym.vision.tape_render` drawing the tape from "
        "the path's geometry. The batch rows divide B's one-frame time by A's per-frame "
        "time in a batch. A's one-frame warp in the same run, for reference: "
        f"{a.get('warp', float('nan')):.1f} us.",
    ]
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.out != "-":
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
