"""Sweep speed-up: the paper experiment sequential (--workers 1) against Ray (--workers 2).

Runs `vpf-gym bench paper --seeds N` in fresh processes, with --workers 1 (every cell
in one process) and with --workers 2, alternately (a local Ray instance with 2 CPUs,
started and shut down inside the run), times each from process start to exit (Ray's
start-up included), and checks that the two runs wrote the same numbers: paper.json
(the summary rows) byte for byte and paper_runs.csv (every run) in every column
but the measured wall-clock compute time. The machine's load average is recorded
before and after each run, since other work may share the cores. Writes benchmarks/results/sweep.md.

Usage:
  python benchmarks/sweep_speedup.py [--seeds 20] [--workers 2] [--repeats 1]
                                     [--out benchmarks/results/sweep.md]

Flags:
  --seeds    seeds per cell of the paper experiment (cells = 18 x seeds)
  --workers  Ray workers of the parallel run
  --repeats  runs of each, alternated (1, N, N, 1, ...); the medians are compared
  --out      Markdown file to write
"""

from __future__ import annotations

import argparse
import csv
import difflib
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time


def timed_run(args: list[str]) -> tuple[float, tuple[float, float, float], tuple[float, ...]]:
    """(wall time [s], load average before, after) of one `vpf-gym` run."""
    before = os.getloadavg()
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "vpf_gym.cli", *args], check=True)
    return time.perf_counter() - t0, before, os.getloadavg()


WALL_CLOCK = ("compute_median_ms", "compute_p99_ms")  # measured agent time: differs per run


def _lines(filename: str) -> list[str]:
    """The file's lines; for a CSV without its wall-clock columns."""
    with open(filename, encoding="utf-8", newline="") as f:
        if not filename.endswith(".csv"):
            return f.readlines()
        rows = list(csv.DictReader(f))
    keep = [k for k in rows[0] if k not in WALL_CLOCK]
    return [",".join(keep) + "\n"] + [",".join(r[k] for k in keep) + "\n" for r in rows]


def same_file(a: str, b: str) -> tuple[bool, str]:
    """Whether two files are identical, and the first lines of their diff if not."""
    la, lb = _lines(a), _lines(b)
    if la == lb:
        return True, ""
    return False, "".join(list(difflib.unified_diff(la, lb, a, b, n=0))[:20])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per cell")
    parser.add_argument("--workers", type=int, default=2, help="Ray workers of the parallel run")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each, alternated")
    parser.add_argument("--out", default="benchmarks/results/sweep.md", help="Markdown file")
    args = parser.parse_args()

    tmp = tempfile.mkdtemp(prefix="vpf_sweep_speedup_")
    # Alternate the two (1, N, N, 1, ...) so a load that drifts hurts both alike.
    order = [w for r in range(args.repeats) for w in ((1, args.workers), (args.workers, 1))[r % 2]]
    runs: dict[int, list[tuple[float, tuple[float, ...], tuple[float, ...]]]] = {
        1: [],
        args.workers: [],
    }
    outs = {}
    for k, workers in enumerate(order):
        out = os.path.join(tmp, f"run{k}_workers{workers}")
        cmd = ["bench", "paper", "--seeds", str(args.seeds), "--workers", str(workers)]
        runs[workers].append(timed_run([*cmd, "--out", out]))
        outs.setdefault(workers, out)
        print(f"--workers {workers}: {runs[workers][-1][0]:.1f} s", flush=True)
    out1, outn = outs[1], outs[args.workers]
    checks = {
        name: same_file(os.path.join(out1, name), os.path.join(outn, name))
        for name in ("paper.json", "paper_runs.csv")
    }
    t1 = statistics.median(t for t, _, _ in runs[1])
    tn = statistics.median(t for t, _, _ in runs[args.workers])
    ratio = t1 / tn
    cells = 18 * args.seeds

    def load(a: tuple[float, ...], b: tuple[float, ...]) -> str:
        return f"{a[0]:.2f} -> {b[0]:.2f}"

    table = []
    for k, workers in enumerate(order):
        t, before, after = runs[workers][sum(w == workers for w in order[:k])]
        kind = "sequential" if workers == 1 else "Ray"
        table.append(
            f"| {k + 1} | `--workers {workers}` ({kind}) | {t:.1f} | {load(before, after)} |"
        )
    text = [
        "# Sweep speed-up: the paper experiment on Ray",
        "",
        f"Command: `python benchmarks/sweep_speedup.py --seeds {args.seeds} --workers "
        f"{args.workers} --repeats {args.repeats}`: `vpf-gym bench paper --seeds "
        f"{args.seeds}` ({cells} cells: NC, "
        "SC, FC x 3 speeds x 2 references x seeds) run in fresh processes, alternately, with "
        f"`--workers 1` (sequential, in one process) and `--workers {args.workers}` (one "
        f"Ray task per cell on a local Ray instance with {args.workers} CPUs, started and "
        "shut down inside the run). Wall time from process start to exit: imports, Ray's "
        "start-up, the cells, the tables and the figures.",
        "",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}, Python "
        f"{platform.python_version()}. The machine was shared with other work during the "
        "measurement; the 1-minute load average before -> after each run is in the table "
        "(a load above the core count means the runs competed for the cores).",
        "",
        "| # | run | wall time [s] | load average |",
        "|---|---|---|---|",
        *table,
        "",
        f"Median wall time: `--workers 1` {t1:.1f} s, `--workers {args.workers}` {tn:.1f} s; "
        f"speed-up **{ratio:.2f}x** (goal >= 1.8x).",
        "",
        "Same numbers: "
        + "; ".join(
            f"`{name}` {'identical' if ok else 'DIFFERENT'}" for name, (ok, _) in checks.items()
        )
        + f" (paper.json byte for byte; paper_runs.csv every column but the measured agent "
        f"compute time {', '.join(WALL_CLOCK)}, which is wall-clock and differs between any "
        "two runs).",
        "",
    ]
    for name, (ok, diff) in checks.items():
        if not ok:
            text += [f"First lines of the diff of {name}:", "", "```", diff, "```", ""]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
