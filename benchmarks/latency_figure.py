"""Redraw benchmarks/results/latency.png from latency.json, without rerunning the sweep.

The figure is a function of the summary rows alone (completion rate and Wilson
interval per agent, speed and delay), which ``vpf-gym bench latency`` writes to
latency.json next to it; this draws them again with the current
:func:`vpf_gym.experiments.latency.plot_latency` (the agents and speeds in the order of
the table in latency.md).

Usage:
  python benchmarks/latency_figure.py [--results benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import os

from vpf_gym.experiments.latency import plot_latency


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default="benchmarks/results", help="folder of latency.json")
    args = p.parse_args()
    with open(os.path.join(args.results, "latency.json"), encoding="utf-8") as f:
        rows = json.load(f)["rows"]
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    speeds = sorted({r["speed"] for r in rows})
    out = os.path.join(args.results, "latency.png")
    plot_latency(rows, agents, speeds, out)
    print(f"wrote {out} from {len(rows)} rows of latency.json")


if __name__ == "__main__":
    main()
