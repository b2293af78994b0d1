"""Throughput of VisualPathFollow-v1, single and vectorised, against baselines in the same run.

Measures env steps per second (robot-steps for vector envs: vector steps x N) of:
  1. the single env through ``gymnasium.make`` (so with Gymnasium's standard wrappers):
     ``rgb`` (the default, 96 x 128 x 3 images; the baseline of every ratio), ``state``
     (ground truth, no image) and ``features`` (a grey image and the vision module);
  2. the native vector env (``gym.make_vec``, :class:`VisualPathFollowVectorEnv`) at
     N = 1, 8, 64, 256 with ``state`` (also 1024) and ``rgb``, and ``features`` at N = 64;
  3. Gymnasium's ``SyncVectorEnv`` (N = 8) and ``AsyncVectorEnv`` (2 workers) of the
     single env, ``state`` and ``rgb``;
  4. the bare ``cv2.warpPerspective`` of one camera frame of our floor (the image part
     of a step, nothing else);
  5. Gymnasium's ``CarRacing-v3`` (96 x 96 pixels) with random actions, if box2d is
     installed (``pip install -e .[bench]``; the table says so otherwise);
  6. the vision front end: the median time per frame of ``vision.features.extract`` and
     of FC's image-to-action (``make_agent("fc", env).predict`` on the rgb frame: vision,
     NMPC with the compiled solver when a C compiler is present, and the wheel mapping),
     over frames of the paper path, each as a ratio to the bare warp's time per frame.
It also reports the memory allocated per sub-env of the native vector env (tracemalloc:
the floor raster is shared on a fixed path, one per sub-env on random paths).

Every VisualPathFollow env is driven by the same policy: a proportional controller on
the true errors in ``info`` (a = clip(-8 Z - 2 theta_r + noise, -1, 1), uniform noise of
+-0.3 from ``--seed``), so episodes last as they do for a working agent (to the path's
end, then reset) rather than a few steps of random actions; resets are included.
Machines are noisy: compare the ratios, which are measured in the same run.

Usage:
  python benchmarks/throughput.py [--steps 3000] [--seed 0] [--repeats 2]
                                  [--out benchmarks/results/throughput.md] [--ppo]

Flags:
  --steps   env steps per single-env measurement; vector envs run max(20, 2 x steps / N)
            vector steps; the warp is timed over 10x as many frames
  --seed    seed of the env resets and of the policy noise
  --repeats rounds over all measurements; each row reports its best round (load noise)
  --out     Markdown file for the table (a .json with the same numbers beside it)
  --ppo     also PPO's training wall time to reach FC's Z_IAE on the paper path, on the
            native vector env and on SB3's DummyVecEnv (benchmarks/ppo_reach.py)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the env)

ENV_ID = "VisualPathFollow-v1"
NATIVE_SIZES = (1, 8, 64, 256)
STATE_SIZES = (*NATIVE_SIZES, 1024)  # state obs is cheap enough to try a larger batch


def _policy(info: dict[str, Any], rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """P-control on the true (Z, theta_r) of ``info`` plus noise (scalar or batched)."""
    z, th = np.asarray(info.get("Z", 0.0)), np.asarray(info.get("theta_r", 0.0))
    a = -8.0 * z - 2.0 * th
    return np.clip(a.reshape(shape) + rng.uniform(-0.3, 0.3, shape), -1, 1).astype(np.float32)


def single_rate(make: Callable[[], gym.Env], steps: int, seed: int) -> float:
    """Steps/s of one env, resets included."""
    env = make()
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    shape = env.action_space.shape
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(_policy(info, rng, shape))
        if terminated or truncated:
            _, info = env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vector_rate(make: Callable[[], gym.vector.VectorEnv], steps: int, seed: int) -> float:
    """Robot-steps/s (vector steps x N) of a vector env with its own autoreset."""
    envs = make()
    rng = np.random.default_rng(seed)
    _, info = envs.reset(seed=seed)
    shape = envs.action_space.shape
    n_steps = max(20, 2 * steps // envs.num_envs)
    envs.step(_policy(info, rng, shape))  # warm-up: first images, caches
    t0 = time.perf_counter()
    for _ in range(n_steps):
        _, _, _, _, info = envs.step(_policy(info, rng, shape))
    rate = n_steps * envs.num_envs / (time.perf_counter() - t0)
    envs.close()
    return rate


def warp_rate(frames: int, seed: int) -> float:
    env = gym.make(ENV_ID).unwrapped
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


def vision_times(frames: int, seed: int) -> dict[str, float]:
    """[s] Median per frame of ``extract`` and of FC's ``predict`` (image to action)."""
    from vpf_gym.agents.registry import make_agent
    from vpf_gym.vision.features import extract

    env = gym.make(ENV_ID)  # rgb frames of the paper path
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    images = []
    for _ in range(frames):
        images.append(obs)
        obs, _, terminated, truncated, info = env.step(_policy(info, rng, (1,)))
        if terminated or truncated:
            obs, info = env.reset()
    camera = env.unwrapped.camera
    for image in images[:20]:  # warm-up: per-camera tables
        extract(image, camera)
    t_extract = []
    for image in images:
        t0 = time.perf_counter()
        extract(image, camera)
        t_extract.append(time.perf_counter() - t0)
    agent = make_agent("fc", env)
    agent.predict(images[0])  # warm-up: the solver (compiled and cached on first use)
    agent.reset()
    t_fc = []
    for image in images:
        t0 = time.perf_counter()
        agent.predict(image)
        t_fc.append(time.perf_counter() - t0)
    env.close()
    return {"extract": float(np.median(t_extract)), "fc": float(np.median(t_fc))}


def car_racing_rate(steps: int, seed: int) -> float | None:
    try:
        env = gym.make("CarRacing-v3")
    except (gym.error.DependencyNotInstalled, ImportError):
        return None
    env.action_space.seed(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def memory_per_sub_env(num: int, seed: int, **kwargs: Any) -> float:
    """[MB] Python/NumPy memory allocated per sub-env by building and resetting the
    native vector env (tracemalloc peak over the construction and a reset)."""
    tracemalloc.start()
    envs = gym.make_vec(ENV_ID, num_envs=num, **kwargs)
    envs.reset(seed=seed)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    envs.close()
    return peak / num / 1e6


def _load(avg: tuple[float, float, float]) -> str:
    return ", ".join(f"{x:.2f}" for x in avg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--seed", type=int, default=0, help="seed of resets and policy noise")
    parser.add_argument("--repeats", type=int, default=2, help="rounds; best of each row")
    parser.add_argument(
        "--out", default="benchmarks/results/throughput.md", help="Markdown file for the table"
    )
    parser.add_argument(
        "--ppo",
        action="store_true",
        help="also PPO's wall time to reach FC's Z_IAE, native vector env vs DummyVecEnv",
    )
    args = parser.parse_args()
    steps, seed = args.steps, args.seed
    flags = f"--steps {steps} --seed {seed} --repeats {args.repeats}" + (
        " --ppo" if args.ppo else ""
    )

    def single(obs_type: str) -> Callable[[], float]:
        return lambda: single_rate(lambda: gym.make(ENV_ID, obs_type=obs_type), steps, seed)

    def vec(n: int, **kwargs: Any) -> Callable[[], float]:
        return lambda: vector_rate(lambda: gym.make_vec(ENV_ID, num_envs=n, **kwargs), steps, seed)

    measurements: list[tuple[str, Callable[[], float | None]]] = [
        ("single env, rgb 96x128 (baseline)", single("rgb")),
        ("single env, state (no image)", single("state")),
        ("single env, features (grey image + vision)", single("features")),
    ]
    for obs_type, sizes in (("state", STATE_SIZES), ("rgb", NATIVE_SIZES)):
        measurements += [
            (f"native vector env N={n}, {obs_type}", vec(n, obs_type=obs_type)) for n in sizes
        ]
    measurements.append(("native vector env N=64, features", vec(64, obs_type="features")))
    for obs_type in ("state", "rgb"):
        for mode, n in (("sync", 8), ("async", 2)):
            name = f"{'Sync' if mode == 'sync' else 'Async'}VectorEnv N={n}, {obs_type}"
            measurements.append((name, vec(n, vectorization_mode=mode, obs_type=obs_type)))
    measurements.append(
        ("bare cv2.warpPerspective of one frame", lambda: warp_rate(10 * steps, seed))
    )
    measurements.append(
        (
            "CarRacing-v3 (96x96, random actions)",
            lambda: car_racing_rate(max(200, steps // 10), seed),
        )
    )
    load_start = os.getloadavg()
    # Rounds over all measurements, best of each: a loaded machine slows some runs.
    best: dict[str, float | None] = {}
    vision: dict[str, float] = {}  # [s] per frame, best (lowest) median of the rounds
    for _ in range(args.repeats):
        for name, measure in measurements:
            rate = measure()
            previous = best.get(name)
            best[name] = rate if previous is None or (rate or 0) > previous else previous
        for name, t in vision_times(max(300, steps // 10), seed).items():
            vision[name] = min(t, vision.get(name, t))
    rows = list(best.items())
    baseline = best["single env, rgb 96x128 (baseline)"] or 1.0
    warp = best["bare cv2.warpPerspective of one frame"] or 0.0
    car = best["CarRacing-v3 (96x96, random actions)"]
    native = {
        o: {n: best[f"native vector env N={n}, {o}"] or 0.0 for n in sizes}
        for o, sizes in (("state", STATE_SIZES), ("rgb", NATIVE_SIZES))
    }
    memory = {
        "fixed path (paper), rgb": memory_per_sub_env(16, seed, obs_type="rgb"),
        "random paths, rgb": memory_per_sub_env(16, seed, obs_type="rgb", path="random"),
        "fixed path (paper), state": memory_per_sub_env(16, seed, obs_type="state"),
    }

    best_state = max(native["state"].values())
    best_rgb = max(native["rgb"].values())
    lines = [
        "# Throughput",
        "",
        f"Command: `python benchmarks/throughput.py {flags}`  ",
        f"Machine: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, cv2 {cv2.__version__}, {cv2.getNumThreads()} OpenCV "
        "threads, one process (AsyncVectorEnv: 2 workers); load average (1, 5, 15 min) "
        f"{_load(load_start)} at the start, {_load(os.getloadavg())} at the end of the "
        f"speed rows, on {os.cpu_count()} cores",
        "",
        "Steps are robot-steps (a vector step of N sub-envs counts N); resets included; "
        "policy: P-control on the true errors plus noise (see the script's docstring); "
        f"each row the best of {args.repeats} rounds.",
        "",
        "| what | steps/s | ratio to single env rgb |",
        "|---|---|---|",
    ]
    for name, rate in rows:
        if rate is None:
            lines.append(f"| {name} | box2d not installed | - |")
        else:
            lines.append(f"| {name} | {rate:,.0f} | {rate / baseline:.2f} |")
    lines += [
        "",
        f"- native vector env, best N, state: {best_state:,.0f} steps/s "
        f"({best_state / 100_000:.2f}x the goal of 100,000)",
        f"- native vector env, best N, rgb: {best_rgb:,.0f} steps/s "
        f"({best_rgb / 15_000:.2f}x the goal of 15,000)",
    ]
    if car:
        lines += [
            f"- native vector env state (best N) vs CarRacing-v3: {best_state / car:,.0f}x",
            f"- native vector env rgb (best N) vs CarRacing-v3: {best_rgb / car:,.0f}x "
            "(goal >= 100x)",
        ]
    else:
        lines.append(
            "- CarRacing-v3: not measured, box2d is not installed (`pip install -e .[bench]`)"
        )
    lines.append(f"- bare warp vs single env rgb: {warp / baseline:.1f}x")
    warp_s = 1.0 / warp if warp else float("nan")
    lines += [
        "",
        f"Vision, median per frame over {max(300, steps // 10)} rgb frames of the paper path "
        f"(best of {args.repeats} rounds), as a ratio to the bare warp "
        f"({warp_s * 1e6:.0f} us per frame in this run):",
        "",
        f"- `vision.features.extract`: {vision['extract'] * 1e6:.0f} us, "
        f"{vision['extract'] / warp_s:.1f}x the warp (goal <= 100 us)",
        f"- FC image to action (`make_agent('fc', env).predict`, vision + NMPC + mapping): "
        f"{vision['fc'] * 1e6:.0f} us, {vision['fc'] / warp_s:.1f}x the warp (goal <= 300 us)",
    ]
    lines += ["", "Memory allocated per sub-env (N = 16, tracemalloc peak of build + reset):", ""]
    lines += [f"- {name}: {mb:.2f} MB" for name, mb in memory.items()]
    ppo: dict[str, Any] = {}
    if args.ppo:
        from ppo_reach import fc_target, markdown, ppo_reach

        target = fc_target()
        runs = [ppo_reach(v, target, seed) for v in ("native", "dummy")]
        ppo = {"fc": target, "runs": runs}
        lines += ["", *markdown(target, runs, seed)]
    text = "\n".join(lines) + "\n"
    print(text)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write(text)
    with open(args.out.rsplit(".", 1)[0] + ".json", "w", encoding="utf-8") as f:
        json.dump(
            {
                "command": f"python benchmarks/throughput.py {flags}",
                "steps_per_s": {name: rate for name, rate in rows},
                "baseline": "single env, rgb 96x128 (baseline)",
                "memory_mb_per_sub_env": memory,
                "vision_median_s": vision,
                "warp_s_per_frame": warp_s,
                "ppo_reach": ppo,
            },
            f,
            indent=2,
        )


if __name__ == "__main__":
    main()
