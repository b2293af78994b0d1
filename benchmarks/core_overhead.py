"""What the task core's one step loop costs: env step rates of this tree against a baseline.

Runs each measurement in a fresh process of this tree and of a baseline checkout (for
example the commit before the core owned the step: ``git worktree add /tmp/base
189be00``), alternating A B A B; each process steps four rounds and reports its best
(the first warms the caches up), and each side keeps its best process (machines here
are shared and noisy). Every measurement steps with random actions in [-1, 1] from a seeded
stream, resets included (an episode ends within a few steps), or with zero actions
(long episodes). Prints a Markdown table of robot-steps/s and the ratios, and writes it
to ``--out``.

Usage:
  python benchmarks/core_overhead.py --baseline /tmp/base [--rounds 3]
                                      [--out benchmarks/results/core_overhead.md]

Flags:
  --baseline  a checkout of the package to compare with (its folder, holding vpf_gym/)
  --rounds    alternations of A and B per measurement (the best of each side is kept)
  --out       Markdown file to write
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# (label, env kind, obs type, sub-envs, steps per round, actions)
CASES = (
    ("single env, state, random actions", "single", "state", 1, 400, "random"),
    ("single env, rgb, random actions", "single", "rgb", 1, 400, "random"),
    ("vector env, state N = 1,024, zero actions", "vector", "state", 1024, 20, "zero"),
    ("vector env, state N = 1,024, random actions", "vector", "state", 1024, 20, "random"),
    ("vector env, rgb N = 64, zero actions", "vector", "rgb", 64, 20, "zero"),
)

WORKER = """
import sys, time, numpy as np, gymnasium as gym
import vpf_gym  # noqa: F401
kind, obs, mode = sys.argv[1], sys.argv[2], sys.argv[5]
n, steps = int(sys.argv[3]), int(sys.argv[4])
rng = np.random.default_rng(0)
if kind == "single":
    env = gym.make("VisualPathFollow-v1", obs_type=obs)
else:
    env = gym.make_vec("VisualPathFollow-v1", num_envs=n, obs_type=obs)
env.reset(seed=0)
best = 0.0
for _ in range(4):  # the first round warms the caches up; the best is kept
    t = time.perf_counter()
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 1)) if mode == "random" else np.zeros((n, 1))
        if kind == "single":
            _, _, terminated, truncated, _ = env.step(a[0].astype(np.float32))
            if terminated or truncated:
                env.reset()
        else:
            env.step(a.astype(np.float32))
    best = max(best, n * steps / (time.perf_counter() - t))
print(best)
"""


def rate(tree: str, case: tuple) -> float:
    """Robot-steps/s of one measurement in a fresh process of ``tree``."""
    _, kind, obs, n, steps, mode = case
    env = {**os.environ, "PYTHONPATH": tree}
    args = [sys.executable, "-c", WORKER, kind, obs, str(n), str(steps), mode]
    # cwd: the tree itself, since ``python -c`` puts the working folder first on sys.path
    out = subprocess.run(args, env=env, cwd=tree, capture_output=True, text=True, check=True)
    check = [sys.executable, "-c", "import vpf_gym, os; print(os.path.dirname(vpf_gym.__file__))"]
    where = subprocess.run(check, env=env, cwd=tree, capture_output=True, text=True, check=True)
    if os.path.dirname(where.stdout.strip()) != tree:
        raise RuntimeError(f"{tree} imported vpf_gym from {where.stdout.strip()}")
    return float(out.stdout.split()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", required=True, help="a checkout of the package to compare")
    p.add_argument("--rounds", type=int, default=3, help="A/B alternations per measurement")
    p.add_argument("--out", default=os.path.join(HERE, "benchmarks", "results", "core_overhead.md"))
    args = p.parse_args()
    base = os.path.abspath(args.baseline)
    commits = [
        subprocess.run(
            ["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        or "?"
        for tree in (base, HERE)
    ]
    rows = []
    for case in CASES:
        a = b = 0.0
        for _ in range(args.rounds):
            a = max(a, rate(HERE, case))
            b = max(b, rate(base, case))
        rows.append(f"| {case[0]} | {b:,.0f} | {a:,.0f} | {a / b:.2f} |")
        print(rows[-1], flush=True)
    text = "\n".join(
        [
            "# The task core's cost: env step rates, this tree against a baseline",
            "",
            f"Command: `python benchmarks/core_overhead.py --baseline {args.baseline} "
            f"--rounds {args.rounds}` (baseline {commits[0]}, this tree {commits[1]}); "
            f"robot-steps/s, best of {args.rounds} alternating rounds per side, each in a "
            "fresh process; seeded actions (reset seed 0).",
            "",
            "| measurement | baseline | this tree | ratio |",
            "|---|---|---|---|",
            *rows,
            "",
        ]
    )
    with open(args.out, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
