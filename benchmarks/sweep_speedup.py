"""Sweep speed-up: the paper experiment sequential (--workers 1) against Ray (--workers 2).

Runs `vpf-gym bench paper --seeds N` in fresh processes, in four ways, alternately:

* sequential: `--workers 1`, every cell in one process;
* Ray: `--workers W`, one Ray task per cell on a local Ray instance with W CPUs,
  started and shut down inside the run (the default of `--workers`);
* standing: the same with `--address`, on a local Ray instance with W CPUs started
  before the run (`ray start --head`) and stopped after it, untimed, as for repeated
  sweeps: the run does not pay Ray's start and shutdown;
* split: W independent `--workers 1` processes started together, each on its own
  contiguous share of the seeds, no coordination at all: what W cores of this machine
  give for this workload with no sweep engine (two busy cores of a virtual machine on a
  shared host are often each slower than one busy core).

Each is timed from process start to exit (Ray's start-up included). The Ray runs must
write the same numbers as the sequential one: paper.json (the summary rows) byte for
byte, and paper_runs.csv (every run) in every column but the measured wall-clock
compute time; the split runs' rows together must equal the sequential rows. The
machine's load average is recorded before and after each run. Writes
benchmarks/results/sweep.md.

Usage:
  python benchmarks/sweep_speedup.py [--seeds 20] [--workers 2] [--repeats 1]
                                     [--out benchmarks/results/sweep.md]

Flags:
  --seeds    seeds per cell of the paper experiment (cells = 18 x seeds)
  --workers  Ray workers of the parallel run (and processes of the split run)
  --repeats  rounds; each round runs the four ways, in a rotated order
  --out      Markdown file to write
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import itertools
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

from vpf_gym.experiments.sweep.local_cluster import local_cluster

WALL_CLOCK = ("compute_median_ms", "compute_p99_ms")  # measured agent time: differs per run
MODES = ("sequential", "ray", "standing", "split")


def bench_command(
    seeds: int, first_seed: int, workers: int, out: str, address: str | None = None
) -> list[str]:
    return [
        sys.executable,
        "-m",
        "vpf_gym.cli",
        "bench",
        "paper",
        "--seeds",
        str(seeds),
        "--first-seed",
        str(first_seed),
        "--workers",
        str(workers),
        "--out",
        out,
        *(["--address", address] if address else []),
    ]


def seed_shares(seeds: int, parts: int) -> list[tuple[int, int]]:
    """(first seed, count) of ``parts`` contiguous shares of ``range(seeds)``."""
    bounds = [round(k * seeds / parts) for k in range(parts + 1)]
    return [(a, b - a) for a, b in itertools.pairwise(bounds) if b > a]


def timed_run(commands: list[list[str]], log: str) -> tuple[float, float, float]:
    """(wall time [s], load average before, after) of commands started together; their
    output (progress bars) goes to the file ``log``, shown if one fails."""
    before = os.getloadavg()[0]
    with open(log, "w", encoding="utf-8") as out:
        t0 = time.perf_counter()
        procs = [subprocess.Popen(c, stdout=out, stderr=subprocess.STDOUT) for c in commands]
        codes = [p.wait() for p in procs]
        wall = time.perf_counter() - t0
    if any(codes):
        with open(log, encoding="utf-8") as f:
            tail = f.read()[-3000:]
        raise SystemExit(f"a benchmark run failed (exit codes {codes}): {commands}\n{tail}")
    return wall, before, os.getloadavg()[0]


def _rows(filename: str) -> list[dict[str, str]]:
    with open(filename, encoding="utf-8", newline="") as f:
        return [{k: v for k, v in r.items() if k not in WALL_CLOCK} for r in csv.DictReader(f)]


def same_file(a: str, b: str) -> bool:
    """Whether two output files hold the same numbers (a CSV: but its wall-clock columns)."""
    if a.endswith(".csv"):
        return _rows(a) == _rows(b)
    with open(a, encoding="utf-8") as fa, open(b, encoding="utf-8") as fb:
        return fa.read() == fb.read()


def same_rows(whole: str, parts: list[str]) -> bool:
    """Whether the rows of the ``parts`` runs files together equal those of ``whole``."""

    def key(r: dict[str, str]) -> tuple[str, ...]:
        return (r["agent"], r["speed"], r["reference"], r["seed"])

    merged = [r for p in parts for r in _rows(p)]
    return sorted(_rows(whole), key=key) == sorted(merged, key=key)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per cell")
    parser.add_argument("--workers", type=int, default=2, help="Ray workers of the parallel run")
    parser.add_argument("--repeats", type=int, default=1, help="rounds of the four ways")
    parser.add_argument("--out", default="benchmarks/results/sweep.md", help="Markdown file")
    args = parser.parse_args()
    if args.seeds < args.workers or args.workers < 2 or args.repeats < 1:
        parser.error("need --workers >= 2, --seeds >= --workers and --repeats >= 1")

    w = args.workers
    tmp = tempfile.mkdtemp(prefix="vpf_sweep_speedup_")
    shares = seed_shares(args.seeds, w)
    # Rotate the order each round so that a load that drifts hurts every way alike.
    order = [MODES[(r + k) % len(MODES)] for r in range(args.repeats) for k in range(len(MODES))]
    times: dict[str, list[float]] = {m: [] for m in MODES}
    table = []
    outs: dict[str, list[str]] = {}
    for k, mode in enumerate(order):
        base = os.path.join(tmp, f"run{k}_{mode}")
        dirs = [f"{base}_{first}" for first, _ in shares] if mode == "split" else [base]
        # A standing instance is up only for its own run (started and stopped untimed),
        # so that its idle processes share the machine with no other way's run.
        cluster = local_cluster(w) if mode == "standing" else contextlib.nullcontext()
        with cluster as address:
            if mode == "split":
                commands = [
                    bench_command(n, first, 1, d)
                    for (first, n), d in zip(shares, dirs, strict=True)
                ]
            else:
                workers = 1 if mode == "sequential" else w
                commands = [bench_command(args.seeds, 0, workers, base, address)]
            wall, before, after = timed_run(commands, base + ".log")
        times[mode].append(wall)
        outs.setdefault(mode, dirs)
        table.append(f"| {k + 1} | {mode} | {wall:.1f} | {before:.2f} -> {after:.2f} |")
        print(f"{mode}: {wall:.1f} s", flush=True)

    seq = outs["sequential"][0]
    checks = {
        f"{label} `{name}`": same_file(os.path.join(seq, name), os.path.join(outs[m][0], name))
        for m, label in (("ray", "Ray's"), ("standing", "the standing Ray's"))
        for name in ("paper.json", "paper_runs.csv")
    }
    checks["the split runs' `paper_runs.csv` rows together"] = same_rows(
        os.path.join(seq, "paper_runs.csv"),
        [os.path.join(d, "paper_runs.csv") for d in outs["split"]],
    )
    med = {m: statistics.median(times[m]) for m in MODES}
    ratio = {m: med["sequential"] / med[m] for m in MODES}

    def per_round(mode: str) -> str:
        """Each round's sequential time over its ``mode`` time."""
        pairs = zip(times["sequential"], times[mode], strict=True)
        return ", ".join(f"{a / b:.2f}" for a, b in pairs)

    text = [
        "# Sweep speed-up: the paper experiment on Ray",
        "",
        f"Command: `python benchmarks/sweep_speedup.py --seeds {args.seeds} --workers {w} "
        f"--repeats {args.repeats}`. Each run is `vpf-gym bench paper` ({18 * args.seeds} "
        "cells: NC, SC, FC x 3 speeds x 2 references x seeds) in fresh processes, timed "
        "from process start to exit (imports, Ray's start and shutdown, the cells, the "
        "tables and the figures):",
        "",
        f"* **sequential**: `--seeds {args.seeds} --workers 1`, every cell in one process;",
        f"* **ray**: `--seeds {args.seeds} --workers {w}`, one Ray task per cell on a local "
        f"Ray instance with {w} CPUs, started and shut down inside the run (what "
        "`--workers` does by default);",
        f"* **standing**: the same with `--address`, on a local Ray instance with {w} CPUs "
        "started before the run (`ray start --head`) and stopped after it, untimed, as for "
        "repeated sweeps: the run does not pay Ray's start and shutdown;",
        f"* **split**: {w} independent `--workers 1` processes started together, on the "
        "seed shares "
        + ", ".join(f"{first}-{first + n - 1}" for first, n in shares)
        + ": no sweep engine and no coordination, each with the fixed costs of a "
        "sequential run. It measures what this machine's cores give for this workload.",
        "",
        f"The order rotates each round. Machine: {os.cpu_count()} cores, "
        f"{platform.platform()}, Python {platform.python_version()}; the 1-minute load "
        "average before -> after each run is in the table.",
        "",
        "| # | run | wall time [s] | load average |",
        "|---|---|---|---|",
        *table,
        "",
        "| | " + " | ".join(MODES) + " |",
        "|---|" + "---|" * len(MODES),
        "| median wall time [s] | " + " | ".join(f"{med[m]:.1f}" for m in MODES) + " |",
        "| speed-up over sequential | " + " | ".join(f"{ratio[m]:.2f}x" for m in MODES) + " |",
        "",
        f"* Speed-up of Ray over sequential, ratio of the medians: **{ratio['ray']:.2f}x** "
        f"(goal >= 1.8x); per round: {per_round('ray')}.",
        f"* On a standing Ray instance: {ratio['standing']:.2f}x (per round: "
        f"{per_round('standing')}); {med['ray'] - med['standing']:+.1f} s for Ray's start and "
        "shutdown inside the run.",
        f"* Split over sequential: {ratio['split']:.2f}x (per round: {per_round('split')}): "
        f"what {w} cores of this machine give for this workload without a sweep engine; "
        f"the standing Ray instance takes {med['standing'] - med['split']:+.1f} s more (its "
        "dispatch and its own processes' CPU time).",
        "",
        "Same numbers: "
        + "; ".join(f"{name} {'identical' if ok else 'DIFFERENT'}" for name, ok in checks.items())
        + " (paper.json byte for byte; paper_runs.csv every column but the measured agent "
        f"compute time {', '.join(WALL_CLOCK)}, which is wall-clock and differs between any "
        "two runs).",
        "",
    ]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print("\n".join(text))
    if not all(checks.values()):
        raise SystemExit("the runs wrote different numbers: see " + tmp)


if __name__ == "__main__":
    main()
