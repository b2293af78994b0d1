"""Throughput of VisualPathFollow-v0 against baselines measured in the same run.

Measures steps per second of:
  1. the default env (rgb observations, omega actions) with random actions, resets
     included, through ``gymnasium.make`` (so with Gymnasium's standard wrappers);
  2. the same env with ``obs_type="features"`` (no image);
  3. a 2-worker ``AsyncVectorEnv`` of the default env (total env steps per second);
  4. the bare ``cv2.warpPerspective`` of one camera frame of our floor (the image part
     of a step, nothing else);
  5. Gymnasium's ``CarRacing-v3`` (96 x 96 pixels) with random actions, when box2d is
     installed.
and prints them as ratios. Machines are noisy: compare ratios, not absolute numbers.

Usage:
  python benchmarks/throughput.py [--steps 3000] [--seed 0] [--out benchmarks/results/throughput.md]

Flags:
  --steps   env steps per measurement (the warp is timed over 10x as many frames)
  --seed    seed of the env resets and of the random actions
  --out     Markdown file the table is written to
"""

from __future__ import annotations

import argparse
import platform
import time

import cv2
import gymnasium as gym

import vpf_gym  # noqa: F401  (registers the env)


def steps_per_second(env: gym.Env, steps: int, seed: int) -> float:
    env.action_space.seed(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_steps_per_second(steps: int, seed: int, workers: int = 2) -> float:
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("VisualPathFollow-v0") for _ in range(workers)]
    )
    envs.action_space.seed(seed)
    envs.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps // workers):
        envs.step(envs.action_space.sample())  # autoreset inside
    rate = (steps // workers) * workers / (time.perf_counter() - t0)
    envs.close()
    return rate


def warp_per_second(frames: int, seed: int) -> float:
    env = gym.make("VisualPathFollow-v0").unwrapped
    env.reset(seed=seed)
    floor, camera = env.floor, env.camera
    m = floor.image_to_texel(camera, env.robot.pose)
    size = (camera.width, camera.height)
    t0 = time.perf_counter()
    for _ in range(frames):
        cv2.warpPerspective(
            floor.rgb,
            m,
            size,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(206, 200, 188),
        )
    return frames / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--seed", type=int, default=0, help="seed of resets and actions")
    parser.add_argument(
        "--out", default="benchmarks/results/throughput.md", help="Markdown file for the table"
    )
    args = parser.parse_args()

    rows: list[tuple[str, float]] = []
    default = steps_per_second(gym.make("VisualPathFollow-v0"), args.steps, args.seed)
    rows.append(("VisualPathFollow-v0 (rgb 96x128, omega)", default))
    rows.append(
        (
            "VisualPathFollow-v0 (features, no image)",
            steps_per_second(
                gym.make("VisualPathFollow-v0", obs_type="features"), args.steps, args.seed
            ),
        )
    )
    rows.append(
        (
            "VisualPathFollow-v0, AsyncVectorEnv x2 (total)",
            vector_steps_per_second(args.steps, args.seed),
        )
    )
    warp = warp_per_second(10 * args.steps, args.seed)
    rows.append(("bare cv2.warpPerspective of one frame", warp))
    car = None
    try:
        car = steps_per_second(gym.make("CarRacing-v3"), max(200, args.steps // 10), args.seed)
        rows.append(("CarRacing-v3 (96x96, random actions)", car))
    except gym.error.DependencyNotInstalled:
        pass

    lines = [
        "# Throughput",
        "",
        f"Command: `python benchmarks/throughput.py --steps {args.steps} --seed {args.seed}`  ",
        f"Machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
        f"cv2 {cv2.__version__}, {cv2.getNumThreads()} OpenCV threads",
        "",
        "| what | steps/s | ratio to default env |",
        "|---|---|---|",
    ]
    lines += [f"| {name} | {rate:,.0f} | {rate / default:.2f} |" for name, rate in rows]
    lines.append("")
    lines.append(f"- default env vs goal of 3,000 steps/s: {default / 3000:.2f}x")
    if car:
        lines.append(f"- default env vs CarRacing-v3: {default / car:.1f}x (goal >= 40x)")
    lines.append(f"- bare warp vs default env: {warp / default:.1f}x (goal <= 3x)")
    text = "\n".join(lines) + "\n"
    print(text)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write(text)


if __name__ == "__main__":
    main()
