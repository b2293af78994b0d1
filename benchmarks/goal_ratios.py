"""Issue 23's speed goals as ratios to CarRacing-v3 measured side by side, in turns.

``throughput.py`` measures every row and CarRacing-v3 minutes apart and reports the
best of a few rounds of each. This machine is shared: its speed drifts by tens of per
cent within minutes, and the compiled, vectorised loops of an image row slow more in
a slow spell than CarRacing-v3 does, so that ratio moves with the drift. Here each
goal row (the rows of ``throughput.GOALS``, random actions, resets included) and
CarRacing-v3 (random actions, the first steps of the same seeded episode each time,
as ``throughput.py`` times it) take turns in bursts, the vector env kept between its
bursts: each pair of bursts gives one ratio, over the same seconds of the machine. The
table gives per row the median ratio of the pairs, its quartiles, the share of pairs
that reach the goal with a 95 % Wilson interval, and the median rates. A goal that
names no number of threads is judged on the better of its rows, as in
``throughput.py``.

Usage:
  python benchmarks/goal_ratios.py [--rounds 10] [--car-steps 300] [--burst 50]
                                   [--seed 0] [--out benchmarks/results/goal_ratios.md]

Needs box2d for CarRacing-v3 (``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from typing import Any

import gymnasium as gym
from throughput import ENV_ID, GOALS, goal_row_envs

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.stats import wilson_interval


class _CarRacing:
    """CarRacing-v3 with random actions, each burst the same first steps of one seeded
    episode (as ``throughput.py`` times it): its cost per step changes along an
    episode (what the car sees), so only the same steps measure the machine alike."""

    def __init__(self, seed: int) -> None:
        self.env, self.seed = gym.make("CarRacing-v3"), seed
        self.burst(20)  # warm-up

    def burst(self, steps: int) -> float:
        """Steps/s over the episode's first ``steps`` steps (its reset not timed)."""
        env = self.env
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        return steps / (time.perf_counter() - t0)


class _VectorRow:
    """A goal row's native vector env, stepped a burst at a time with random actions."""

    def __init__(self, num: int, kwargs: dict[str, Any], seed: int, warmup: int) -> None:
        self.num = num
        self.envs = gym.make_vec(ENV_ID, num_envs=num, **kwargs)
        self.envs.action_space.seed(seed)
        self.envs.reset(seed=seed)
        self.burst(warmup)

    def burst(self, steps: int) -> float:
        """Robot-steps/s over ``steps`` vector steps (autoresets included)."""
        envs = self.envs
        t0 = time.perf_counter()
        for _ in range(steps):
            envs.step(envs.action_space.sample())
        return steps * self.num / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=10, help="burst pairs per row")
    p.add_argument("--car-steps", type=int, default=300, help="CarRacing-v3 steps per burst")
    p.add_argument("--burst", type=int, default=50, help="vector steps per burst")
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and the actions")
    p.add_argument("--out", default="benchmarks/results/goal_ratios.md", help="Markdown file")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.car_steps < 1 or args.burst < 1:
        p.error("--rounds, --car-steps and --burst must be >= 1")
    try:
        car = _CarRacing(args.seed)
    except (gym.error.DependencyNotInstalled, ImportError) as error:
        p.error(f"CarRacing-v3 needs box2d (pip install -e .[bench]): {error}")
    load0, t0 = os.getloadavg(), time.time()
    ratios: dict[str, list[float]] = {}
    rates: dict[str, list[float]] = {}
    car_rates: dict[str, list[float]] = {}
    for name, (num, kwargs) in goal_row_envs().items():
        row = _VectorRow(num, kwargs, args.seed, warmup=10)
        for r in range(args.rounds):  # the two take turns: car first, then the row first
            if r % 2 == 0:
                c, v = car.burst(args.car_steps), row.burst(args.burst)
            else:
                v, c = row.burst(args.burst), car.burst(args.car_steps)
            ratios.setdefault(name, []).append(v / c)
            rates.setdefault(name, []).append(v)
            car_rates.setdefault(name, []).append(c)
        row.envs.close()
    load1 = os.getloadavg()
    lines = [
        "# Issue 23's goals, each row in turns with CarRacing-v3",
        "",
        f"Command: `python benchmarks/goal_ratios.py --rounds {args.rounds} --car-steps "
        f"{args.car_steps} --burst {args.burst} --seed {args.seed}`  ",
        f"Per row {args.rounds} pairs of bursts ({args.burst} vector steps of the row, "
        f"{args.car_steps} steps of CarRacing-v3, random actions, resets included, the "
        f"order alternating), each pair one ratio. Load average (1, 5, 15 min) "
        f"{', '.join(f'{x:.2f}' for x in load0)} at the start, "
        f"{', '.join(f'{x:.2f}' for x in load1)} at the end "
        f"({(time.time() - t0) / 60:.0f} min), {os.cpu_count()} cores; Python "
        f"{platform.python_version()}.",
        "",
        "| row | goal | median ratio | quartiles | pairs at the goal (95 % interval) "
        "| median robot-steps/s | median CarRacing-v3 steps/s |",
        "|---|---|---|---|---|---|---|",
    ]
    verdicts = []
    for names, goal in GOALS:
        best = max(names, key=lambda n: statistics.median(ratios[n]))
        for name in names:
            rs = sorted(ratios[name])
            q1, med, q3 = statistics.quantiles(rs, n=4) if len(rs) > 1 else rs * 3
            hit = sum(x >= goal for x in rs)
            lo, hi = wilson_interval(hit, len(rs))
            lines.append(
                f"| {name} | {goal:,.0f}x | {statistics.median(rs):,.0f}x | "
                f"{q1:,.0f} - {q3:,.0f} | {hit}/{len(rs)} ({lo:.0%} - {hi:.0%}) | "
                f"{statistics.median(rates[name]):,.0f} | "
                f"{statistics.median(car_rates[name]):,.1f} |"
            )
        med = statistics.median(ratios[best])
        verdicts.append(
            f"- {best}: median {med:,.0f}x (goal >= {goal:,.0f}x): "
            f"{'met' if med >= goal else 'NOT met'}"
        )
    lines += ["", "Goals, on the median of the pairs (the better row where two may meet one):"]
    lines += ["", *verdicts]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out != "-":
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
