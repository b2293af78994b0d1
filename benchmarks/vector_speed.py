"""A/B speed of the native vector env with random actions, against a baseline tree, same run.

Runs a worker process per side, alternately (A B A B ...), each importing ``vpf_gym``
from its own source tree: side B a checkout of the baseline commit (``--baseline``, e.g.
``git worktree add /tmp/base a0de93d``), side A this tree. Each worker measures the
rows of issue 23's vector goals (``VisualPathFollow-v1``, random actions from a seeded
action space, resets included, as ``throughput.py`` measures them):

* ``rgb`` N = 64 on random paths (a new path per reset), 1 and 2 threads;
* ``features`` N = 64 on the paper path, 1 and 2 threads;
* ``rgb`` N = 256 on the paper path, 2 threads;
* ``state`` N = 1,024 on the paper path.

A row's rate is robot-steps per second (vector steps x N) over ``--steps`` vector steps
after ``--warmup`` untimed ones. Each number is the best (highest) of ``--rounds``
worker runs per side, and the speed-up A / B is formed from those; the per-round ratios
(A's run over the B run after it) are printed beside it. The two sides must give the
same observations: each worker also hashes its first row's observations, rewards and
ends, and the run fails if the hashes differ (a speed-up that changed the episodes is
not one).

Usage::

    python benchmarks/vector_speed.py --baseline /tmp/base --rounds 5

Flags: ``--baseline`` source tree of the baseline (required); ``--rounds`` worker runs
per side; ``--steps`` / ``--warmup`` vector steps per row; ``--seed`` of the resets and
the actions; ``--out`` Markdown file (``-``: print only).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import time

ENV_ID = "VisualPathFollow-v1"
# (name, num_envs, keyword arguments of gym.make_vec)
ROWS = (
    ("rgb N=64, random paths", 64, {"obs_type": "rgb", "path": "random"}),
    (
        "rgb N=64, random paths, num_threads=2",
        64,
        {"obs_type": "rgb", "path": "random", "num_threads": 2},
    ),
    ("features N=64", 64, {"obs_type": "features"}),
    ("features N=64, num_threads=2", 64, {"obs_type": "features", "num_threads": 2}),
    ("rgb N=256, num_threads=2", 256, {"obs_type": "rgb", "num_threads": 2}),
    ("state N=1024", 1024, {"obs_type": "state"}),
)


def _rate(num: int, kwargs: dict, steps: int, warmup: int, seed: int) -> tuple[float, str]:
    """Robot-steps/s of one row, and a hash of its episodes (observations, rewards,
    ends) over the timed steps."""
    import gymnasium as gym
    import numpy as np

    import vpf_gym  # noqa: F401

    envs = gym.make_vec(ENV_ID, num_envs=num, **kwargs)
    envs.action_space.seed(seed)
    actions = [envs.action_space.sample() for _ in range(warmup + steps)]
    envs.reset(seed=seed)
    for a in actions[:warmup]:
        envs.step(a)
    digest = hashlib.sha256()
    t0 = time.perf_counter()
    for a in actions[warmup:]:
        obs, reward, terminated, truncated, _ = envs.step(a)
        digest.update(np.ascontiguousarray(reward).tobytes())
        digest.update((terminated | truncated).tobytes())
        digest.update(np.ascontiguousarray(obs[:1]).tobytes())
    rate = steps * num / (time.perf_counter() - t0)
    envs.close()
    return rate, digest.hexdigest()[:16]


def worker(steps: int, warmup: int, seed: int) -> dict[str, list]:
    """Every row's [rate, hash] on this side's tree."""
    return {name: list(_rate(num, kw, steps, warmup, seed)) for name, num, kw in ROWS}


def _run_side(src: str, args: argparse.Namespace) -> dict[str, list]:
    env = {**os.environ, "PYTHONPATH": src}
    cmd = [sys.executable, os.path.abspath(__file__), "--worker"]
    cmd += ["--steps", str(args.steps), "--warmup", str(args.warmup), "--seed", str(args.seed)]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, cwd=src)
    if done.returncode != 0:
        raise RuntimeError(f"worker for {src} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _commit(src: str) -> str:
    out = subprocess.run(
        ["git", "-C", src, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    dirty = subprocess.run(
        ["git", "-C", src, "status", "--porcelain", "--untracked-files=no"],
        capture_output=True,
        text=True,
    ).stdout.strip()
    return (out.stdout.strip() or "?") + (" + uncommitted changes" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--baseline", help="source tree of the baseline commit")
    p.add_argument("--rounds", type=int, default=5, help="worker runs per side, alternating")
    p.add_argument("--steps", type=int, default=200, help="timed vector steps per row")
    p.add_argument("--warmup", type=int, default=10, help="untimed vector steps per row")
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and the actions")
    p.add_argument("--out", default="benchmarks/results/vector_speed.md", help="Markdown file")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.steps, args.warmup, args.seed)))
        return 0
    if not args.baseline:
        p.error("--baseline (a source tree of the baseline commit) is required")
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sides = {"A": here, "B": os.path.abspath(args.baseline)}
    load0, t0 = os.getloadavg(), time.time()
    runs: dict[str, list[dict[str, list]]] = {"A": [], "B": []}
    for _ in range(args.rounds):
        for side in ("A", "B"):
            runs[side].append(_run_side(sides[side], args))
    load1 = os.getloadavg()
    names = [name for name, *_ in ROWS]
    for name in names:
        hashes = {run[name][1] for side in runs for run in runs[side]}
        if len(hashes) != 1:
            print(f"{name}: the sides' episodes differ ({sorted(hashes)})", file=sys.stderr)
            return 1
    lines = [
        "# Native vector env speed with random actions, A/B in the same run",
        "",
        f"Command: `python benchmarks/vector_speed.py --baseline <checkout of "
        f"{_commit(sides['B'])}> --rounds {args.rounds} --steps {args.steps} "
        f"--warmup {args.warmup} --seed {args.seed}`  ",
        f"A = this tree ({_commit(here)}), B = baseline ({_commit(sides['B'])}); "
        f"{args.rounds} alternating worker runs per side, each number the best of them "
        f"(robot-steps/s, resets included; the episodes of both sides hashed and equal). "
        f"Load average (1, 5, 15 min) {', '.join(f'{v:.2f}' for v in load0)} at the start, "
        f"{', '.join(f'{v:.2f}' for v in load1)} at the end ({(time.time() - t0) / 60:.0f} min), "
        f"{os.cpu_count()} cores; Python {platform.python_version()}.",
        "",
        "| row | B (baseline) steps/s | A (this tree) steps/s | speed-up A / B | per round |",
        "|---|---|---|---|---|",
    ]
    for name in names:
        a = [run[name][0] for run in runs["A"]]
        b = [run[name][0] for run in runs["B"]]
        pairs = ", ".join(f"{x / y:.2f}" for x, y in zip(a, b, strict=True))
        lines.append(
            f"| {name} | {max(b):,.0f} | {max(a):,.0f} | {max(a) / max(b):.2f}x | {pairs} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out != "-":
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
