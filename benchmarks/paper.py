"""Rerun the paper's experiments (section 4) over seeds: NC, SC, FC on the `paper` path.

Produces benchmarks/results/paper.md (Tables 1-4 beside the paper's numbers: completion
rates with Wilson 95 % intervals, medians and interquartile ranges of the metrics, for
both stage-cost references), paper.json (the summary rows), paper_runs.csv (every run)
and the figures paper_v{0.05,0.1,0.2}.png (median run and 25-75 % band per agent).
The inputs are vpf_gym.experiments.paper_setup.PaperSetup.fitted() (benchmarks/fit_paper.py).

Usage:
  python benchmarks/paper.py [--seeds 20] [--workers N] [--obs rgb|features]
                             [--on-failure saturate|fallback] [--speeds 0.05,0.1,0.2]

Flags:
  --seeds       number of seeds per cell (seeds 0 .. N-1; --first-seed moves them)
  --workers     worker processes (default: one per core)
  --obs         what the agents see: camera images through the vision module (rgb,
                default) or the env's ground-truth features
  --on-failure  NC/SC when their problem is infeasible: the paper's saturated input
                (default) or the shifted-plan / terminal-law fallback
  --out         output folder (default benchmarks/results)
"""

import sys

from vpf_gym.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--out" not in args:
        args += ["--out", "benchmarks/results"]
    sys.exit(main(["bench", "paper", *args]))
