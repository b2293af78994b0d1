"""Throughput of VisualPathFollow-v1, single and vectorised, against baselines in the same run.

Measures env steps per second (robot-steps for vector envs: vector steps x N) of:
  1. the single env through ``gymnasium.make`` (so with Gymnasium's standard wrappers):
     ``rgb`` (the default, 96 x 128 x 3 images), ``state`` (ground truth, no image) and
     ``features`` (a grey image and the vision module);
  2. the native vector env (``gym.make_vec``, :class:`VisualPathFollowVectorEnv`) at
     N = 1, 8, 64, 256 with ``state`` (also 1024) and ``rgb``, ``rgb`` N = 256 with
     ``num_threads=2`` (both cores), ``features`` at N = 64 (1 and 2 threads), and on
     random paths (``path="random"``, a new path per reset): ``rgb`` N = 64 (1 and 2
     threads), ``rgb`` N = 256 on 2 threads and ``state`` N = 1024;
  3. Gymnasium's ``SyncVectorEnv`` (N = 8) and ``AsyncVectorEnv`` (2 workers) of the
     single env, ``state`` and ``rgb``;
  4. the bare ``cv2.warpPerspective`` of one camera frame of the floor raster (the
     human view's image; v1's camera images are drawn from the tape's geometry);
  5. Gymnasium's ``CarRacing-v3`` (96 x 96 pixels) with random actions, if box2d is
     installed (``pip install -e .[bench]``; the table says so otherwise): the baseline
     of every ratio and of the goals of issue 23;
  6. the vision front end: the median time per frame of ``vision.features.extract`` and
     of FC's image-to-action (``make_agent("fc", env).predict`` on the rgb frame: vision,
     NMPC with the compiled solver when a C compiler is present, and the wheel mapping),
     over frames of the paper path, each as a ratio to the bare warp's time per frame.
It also reports memory: the Python/NumPy memory allocated per sub-env (tracemalloc,
N = 16) on a fixed and on random paths, and the resident set size (RSS) of a fresh
process holding N = 1,024 rgb sub-envs on random paths after a reset and some steps,
against one holding N = 1 (their difference per sub-env).

Every VisualPathFollow row is measured under two policies, each from ``--seed``:
  * random actions (``action_space.sample()``, Gymnasium's usual benchmark convention, as
    an RL user starts): episodes last a few steps (the view window is soon left), so
    resets dominate;
  * a proportional controller on the true errors in ``info`` (a = clip(-8 Z - 2 theta_r
    + noise, -1, 1), uniform noise of +-0.3): episodes last as for a working agent, to
    the path's end.
Resets are included in both. Machines are noisy: compare the ratios, measured in the
same run (the load average is printed).

Usage:
  python benchmarks/throughput.py [--steps 3000] [--seed 0] [--repeats 2]
                                  [--out benchmarks/results/throughput.md] [--ppo]

Flags:
  --steps   env steps per single-env measurement; vector envs run max(20, 2 x steps / N)
            vector steps; the warp is timed over 10x as many frames
  --seed    seed of the env resets, the random actions and the policy noise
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
POLICIES = ("random", "P-control")  # random actions; P-control on the true errors
CAR = "CarRacing-v3 (96x96, random actions)"
# Issue 23's goals: (the rows that may meet it, the ratio to CarRacing-v3 with random
# actions it must reach). Where the issue names no number of threads, the goal is met
# by the faster of one thread and both cores (num_threads=2, what a user on this 2-core
# machine sets); both rows are reported.
GOALS = (
    (
        (
            "native vector env N=64, rgb, random paths",
            "native vector env N=64, rgb, random paths, num_threads=2",
        ),
        150.0,
    ),
    (("native vector env N=1024, state",), 600.0),
    (("native vector env N=256, rgb, num_threads=2",), 200.0),
    (
        ("native vector env N=64, features", "native vector env N=64, features, num_threads=2"),
        150.0,
    ),
)
MEMORY_GOAL_MB = 2.0  # [MB] per sub-env on random paths
# The native vector env's rows beyond the plain sizes: (N, gym.make_vec's keywords).
VECTOR_ROWS: dict[str, tuple[int, dict[str, Any]]] = {
    "native vector env N=256, rgb, num_threads=2": (256, {"obs_type": "rgb", "num_threads": 2}),
    "native vector env N=64, features": (64, {"obs_type": "features"}),
    "native vector env N=64, features, num_threads=2": (
        64,
        {"obs_type": "features", "num_threads": 2},
    ),
    "native vector env N=64, rgb, random paths": (64, {"obs_type": "rgb", "path": "random"}),
    "native vector env N=64, rgb, random paths, num_threads=2": (
        64,
        {"obs_type": "rgb", "path": "random", "num_threads": 2},
    ),
    "native vector env N=256, rgb, random paths, num_threads=2": (
        256,
        {"obs_type": "rgb", "path": "random", "num_threads": 2},
    ),
    "native vector env N=1024, state, random paths": (
        1024,
        {"obs_type": "state", "path": "random"},
    ),
}


def goal_row_envs() -> dict[str, tuple[int, dict[str, Any]]]:
    """(N, ``gym.make_vec`` keywords) of every row named in :data:`GOALS`."""
    plain = {f"native vector env N={n}, state": (n, {"obs_type": "state"}) for n in STATE_SIZES}
    known = {**plain, **VECTOR_ROWS}
    return {name: known[name] for names, _ in GOALS for name in names}


def _p_control(info: dict[str, Any], rng: np.random.Generator, shape: tuple[int, ...]) -> Any:
    """P-control on the true (Z, theta_r) of ``info`` plus noise (scalar or batched)."""
    z, th = np.asarray(info.get("Z", 0.0)), np.asarray(info.get("theta_r", 0.0))
    a = -8.0 * z - 2.0 * th
    return np.clip(a.reshape(shape) + rng.uniform(-0.3, 0.3, shape), -1, 1).astype(np.float32)


def _actions(policy: str, env: Any, seed: int) -> Callable[[dict[str, Any]], Any]:
    """The policy as a function of the last info: ``random`` samples the (seeded) action
    space, ``P-control`` is :func:`_p_control` with noise from ``seed``."""
    if policy == "random":
        env.action_space.seed(seed)
        return lambda info: env.action_space.sample()
    rng, shape = np.random.default_rng(seed), env.action_space.shape
    return lambda info: _p_control(info, rng, shape)


def single_rate(make: Callable[[], gym.Env], steps: int, seed: int, policy: str) -> float:
    """Steps/s of one env, resets included."""
    env = make()
    act = _actions(policy, env, seed)
    _, info = env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(act(info))
        if terminated or truncated:
            _, info = env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def vector_rate(
    make: Callable[[], gym.vector.VectorEnv], steps: int, seed: int, policy: str
) -> float:
    """Robot-steps/s (vector steps x N) of a vector env with its own autoreset."""
    envs = make()
    act = _actions(policy, envs, seed)
    _, info = envs.reset(seed=seed)
    n_steps = max(20, 2 * steps // envs.num_envs)
    _, _, _, _, info = envs.step(act(info))  # warm-up: first images, caches
    t0 = time.perf_counter()
    for _ in range(n_steps):
        _, _, _, _, info = envs.step(act(info))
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
        obs, _, terminated, truncated, info = env.step(_p_control(info, rng, (1,)))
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


RSS_PROBE = """
import sys, gymnasium as gym, numpy as np, vpf_gym
n, seed = int(sys.argv[1]), int(sys.argv[2])
envs = gym.make_vec("VisualPathFollow-v1", num_envs=n, obs_type="rgb", path="random")
envs.action_space.seed(seed)
envs.reset(seed=seed)
for _ in range(10):  # random actions: every sub-env resets (new path, new tape) a few times
    envs.step(envs.action_space.sample())
status = open("/proc/self/status").read()
print(int(status.split("VmRSS:")[1].split()[0]) * 1024)
"""


def rss_bytes(num: int, seed: int) -> int | None:
    """[B] Resident set size of a fresh process holding ``num`` rgb sub-envs on random
    paths after a reset and 10 steps of random actions (None without /proc)."""
    import subprocess
    import sys

    if not os.path.exists("/proc/self/status"):
        return None
    out = subprocess.run(
        [sys.executable, "-c", RSS_PROBE, str(num), str(seed)],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(out.stdout.split()[-1])


def _load(avg: tuple[float, float, float]) -> str:
    return ", ".join(f"{x:.2f}" for x in avg)


def _rows(steps: int, seed: int) -> list[tuple[str, Callable[[str], float | None]]]:
    """Every measured row: its name and its measurement for a policy."""

    def single(obs_type: str) -> Callable[[str], float]:
        return lambda policy: single_rate(
            lambda: gym.make(ENV_ID, obs_type=obs_type), steps, seed, policy
        )

    def vec(n: int, **kwargs: Any) -> Callable[[str], float]:
        return lambda policy: vector_rate(
            lambda: gym.make_vec(ENV_ID, num_envs=n, **kwargs), steps, seed, policy
        )

    rows: list[tuple[str, Callable[[str], float | None]]] = [
        ("single env, rgb 96x128", single("rgb")),
        ("single env, state (no image)", single("state")),
        ("single env, features (grey image + vision)", single("features")),
    ]
    for obs_type, sizes in (("state", STATE_SIZES), ("rgb", NATIVE_SIZES)):
        rows += [(f"native vector env N={n}, {obs_type}", vec(n, obs_type=obs_type)) for n in sizes]
    rows += [(name, vec(n, **kwargs)) for name, (n, kwargs) in VECTOR_ROWS.items()]
    for obs_type in ("state", "rgb"):
        for mode, n in (("sync", 8), ("async", 2)):
            name = f"{'Sync' if mode == 'sync' else 'Async'}VectorEnv N={n}, {obs_type}"
            rows.append((name, vec(n, vectorization_mode=mode, obs_type=obs_type)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    parser.add_argument("--seed", type=int, default=0, help="seed of resets, actions, noise")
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
    rows = _rows(steps, seed)
    load_start = os.getloadavg()
    started = time.time()
    # Rounds over all measurements, best of each: a loaded machine slows some runs.
    best: dict[str, dict[str, float | None]] = {name: {} for name, _ in rows}
    best[CAR] = {}
    best["bare cv2.warpPerspective of one frame"] = {}
    vision: dict[str, float] = {}  # [s] per frame, best (lowest) median of the rounds

    def keep(name: str, policy: str, rate: float | None) -> None:
        previous = best[name].get(policy)
        best[name][policy] = rate if previous is None or (rate or 0) > previous else previous

    for _ in range(args.repeats):
        keep(CAR, "random", car_racing_rate(max(200, steps // 10), seed))
        keep("bare cv2.warpPerspective of one frame", "-", warp_rate(10 * steps, seed))
        for name, measure in rows:
            for policy in POLICIES:
                keep(name, policy, measure(policy))
        for name, t in vision_times(max(300, steps // 10), seed).items():
            vision[name] = min(t, vision.get(name, t))
    load_end = os.getloadavg()
    minutes = (time.time() - started) / 60.0
    car = best[CAR]["random"]
    warp = best["bare cv2.warpPerspective of one frame"]["-"] or 0.0
    memory = {
        "fixed path (paper), rgb": memory_per_sub_env(16, seed, obs_type="rgb"),
        "random paths, rgb": memory_per_sub_env(16, seed, obs_type="rgb", path="random"),
        "fixed path (paper), state": memory_per_sub_env(16, seed, obs_type="state"),
    }
    rss = {n: rss_bytes(n, seed) for n in (1, 1024)}

    def ratio(rate: float | None) -> str:
        return f"{rate / car:,.0f}x" if rate and car else "-"

    lines = [
        "# Throughput",
        "",
        f"Command: `python benchmarks/throughput.py {flags}`  ",
        f"Machine: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}, cv2 {cv2.__version__}, {cv2.getNumThreads()} OpenCV "
        f"threads, on {os.cpu_count()} cores; one process (AsyncVectorEnv: 2 workers; "
        "num_threads=2: two threads for images and vision). Load average (1, 5, 15 min) "
        f"{_load(load_start)} at the start, {_load(load_end)} at the end of the speed rows "
        f"({minutes:.0f} min); the machine is shared, so compare ratios, not rates.",
        "",
        "Steps are robot-steps (a vector step of N sub-envs counts N), resets included; "
        "each row the best of "
        f"{args.repeats} rounds. Ratios are to CarRacing-v3 with random actions in the same "
        f"run ({car:,.1f} steps/s)."
        if car
        else "CarRacing-v3: not measured, box2d is not installed (`pip install -e .[bench]`).",
        "",
        "| what | random actions [steps/s] | x CarRacing-v3 | P-control [steps/s] "
        "| x CarRacing-v3 |",
        "|---|---|---|---|---|",
    ]
    for name, _ in rows:
        r, p = best[name]["random"], best[name]["P-control"]
        lines.append(f"| {name} | {r:,.0f} | {ratio(r)} | {p:,.0f} | {ratio(p)} |")
    lines.append(f"| {CAR} | {car:,.1f} | 1x | - | - |" if car else f"| {CAR} | - | - | - | - |")
    lines.append(f"| bare cv2.warpPerspective of one frame | {warp:,.0f} | {ratio(warp)} | - | - |")
    goals: dict[str, dict[str, Any]] = {}
    lines += ["", "Issue 23's goals (random actions, ratio to CarRacing-v3 in this run):", ""]
    for names, goal in GOALS:
        ratios = {n: best[n]["random"] / car if best[n]["random"] and car else None for n in names}
        got = max((r for r in ratios.values() if r is not None), default=None)
        met = got is not None and got >= goal
        goals[names[0]] = {"ratio": got, "goal": goal, "met": met, "rows": ratios}
        shown = "; ".join(
            f"{n}: {r:,.0f}x" if r is not None else f"{n}: -" for n, r in ratios.items()
        )
        lines.append(f"- {shown} (goal >= {goal:,.0f}x): {'met' if met else 'NOT met'}")
    per_sub_env = memory["random paths, rgb"]
    goals["memory per sub-env, random paths"] = {
        "mb": per_sub_env,
        "goal": MEMORY_GOAL_MB,
        "met": per_sub_env <= MEMORY_GOAL_MB,
    }
    lines.append(
        f"- memory per sub-env on random paths (tracemalloc, N = 16): {per_sub_env:.2f} MB "
        f"(goal <= {MEMORY_GOAL_MB:g} MB): "
        f"{'met' if per_sub_env <= MEMORY_GOAL_MB else 'NOT met'}"
    )
    if rss[1] is not None and rss[1024] is not None:
        lines.append(
            f"- RSS of N = 1,024 rgb sub-envs on random paths (a fresh process, after a reset "
            f"and 10 steps of random actions): {rss[1024] / 1e6:,.0f} MB; N = 1: "
            f"{rss[1] / 1e6:,.0f} MB; the difference per sub-env: "
            f"{(rss[1024] - rss[1]) / 1023 / 1e6:.3f} MB"
        )
    warp_s = 1.0 / warp if warp else float("nan")
    lines += [
        "",
        f"Vision, median per frame over {max(300, steps // 10)} rgb frames of the paper path "
        f"(best of {args.repeats} rounds), as a ratio to the bare warp "
        f"({warp_s * 1e6:.0f} us per frame in this run):",
        "",
        f"- `vision.features.extract`: {vision['extract'] * 1e6:.0f} us, "
        f"{vision['extract'] / warp_s:.1f}x the warp",
        f"- FC image to action (`make_agent('fc', env).predict`, vision + NMPC + mapping): "
        f"{vision['fc'] * 1e6:.0f} us, {vision['fc'] / warp_s:.1f}x the warp",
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
                "load_average": {"start": load_start, "end": load_end},
                "steps_per_s": best,
                "baseline": CAR,
                "goals": goals,
                "memory_mb_per_sub_env": memory,
                "rss_bytes": {str(n): v for n, v in rss.items()},
                "vision_median_s": vision,
                "warp_s_per_frame": warp_s,
                "ppo_reach": ppo,
            },
            f,
            indent=2,
        )


if __name__ == "__main__":
    main()
