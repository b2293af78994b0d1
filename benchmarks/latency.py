"""Compute latency sweep: completion rate against a fixed compute delay, over seeds.

Every agent (NC, SC, FC, PID, pure pursuit by default) runs the paper experiment's
inputs with each action applied `delay` seconds after its frame (the env's
compute_delay); delays >= Ts drop camera frames. Writes benchmarks/results/latency.md
(completions of the seeds with Wilson 95 % intervals, per agent, speed and delay),
latency.json, latency_runs.csv and latency.png.

Usage:
  python benchmarks/latency.py [--seeds 10] [--workers N] [--speeds 0.05,0.1,0.2]
                               [--delays 0,0.1,0.2,0.3,0.4,0.6]
                               [--agents nc,sc,fc,pid,pure_pursuit]

Flags: see `vpf-gym bench --help`; they are the same (default --out benchmarks/results).
"""

import sys

from vpf_gym.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--seeds" not in args:
        args += ["--seeds", "10"]
    if "--out" not in args:
        args += ["--out", "benchmarks/results"]
    sys.exit(main(["bench", "latency", *args]))
