"""NC and FC over the ``paper_family`` paths: how peak curvature and curvature rate matter.

For each (c_peak, curvature_rate) of a small grid and each seed, the path is
``paper_family`` with that seed as its shape seed (so one seed is one shape at every
grid point), and NC and FC run on it at each speed with the paper experiment's inputs
(``PaperSetup.fitted()``: camera images through the vision module, the fitted vision
noise, encoders and computer in the loop, the paper's stage cost; the same seed is the
env's reset seed, i.e. the start jitter). The fitted ``paper`` path runs beside the
grid as the baseline of the same run.

Per (path, speed, agent) the table gives, over the seeds: completions, the median time
to loss, the medians of max |Z| / 0.05 m and max |theta_r| / 0.3 rad (the NMPC state
constraints; above 1 is a violation, the camera's view ends at 2 and 2.67), the median
count of samples violating a constraint, the share of decisions in which FC relaxed
its state bounds (eqs 38-39; NC never relaxes) and the share of solves that failed
(NC then holds the input at its bound, the paper's "feasibility will be lost"), and on
FC's rows the median over seeds of FC's Z_IAE and theta_IAE over NC's on the same path,
speed and seed (1.000: FC ran exactly as NC did).
The seeds and the command are written with the table.

Writes benchmarks/results/path_family.md and path_family.json.

Usage:
  python benchmarks/path_family.py [--seeds 5] [--first-seed 0] [--c-peaks 0.6,0.7,0.8,0.9]
      [--rates 2,4,8] [--speeds 0.05,0.1,0.2] [--workers 2] [--out benchmarks/results]

Flags:
  --seeds       number of seeds (shape and start), first-seed .. first-seed + N - 1
  --first-seed  the first seed
  --c-peaks     comma-separated peak curvatures c_peak [1/m]
  --rates       comma-separated curvature rates |dc/ds| [1/m^2]
  --speeds      comma-separated speeds [m/s]
  --workers     worker processes (default: one per core)
  --out         output folder (default benchmarks/results)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from vpf_gym.config import PAPER_BOUNDS
from vpf_gym.experiments.paper_setup import PaperSetup
from vpf_gym.experiments.sweep import run_cells
from vpf_gym.paths import C_PEAK_RANGE, CURVATURE_RATE_RANGE

AGENTS = ("NC", "FC")
Z_MAX, THETA_MAX = PAPER_BOUNDS  # [m, rad] the NMPC state constraints


def family_cell(
    agent: str, speed: float, c_peak: float | None, rate: float | None, seed: int
) -> dict[str, Any]:
    """One episode of ``agent`` at ``speed`` on ``paper_family`` (``c_peak``, ``rate``,
    shape seed ``seed``), or on the fitted ``paper`` path when ``c_peak`` is None."""
    from vpf_gym.experiments.evaluation import run_cell
    from vpf_gym.experiments.platform import make_platform
    from vpf_gym.metrics import episode_metrics

    setup = PaperSetup.fitted()
    env_kwargs = setup.env_kwargs(speed)
    if c_peak is not None:
        env_kwargs["path"] = "paper_family"
        env_kwargs["path_options"] = {"c_peak": c_peak, "curvature_rate": rate, "seed": seed}
    trace, bot = run_cell(
        agent.lower(),
        env_kwargs,
        seed,
        setup.agent_kwargs(agent, "zero"),
        make_platform(setup.platform),
    )
    m = episode_metrics(trace)
    counters = bot.controller.counters
    decided = np.array(trace["decision"] > 0.5)
    decided[0] = False  # the reset's row
    relaxed = (trace["relax_Z"] > 0) | (trace["relax_theta"] > 0)
    return {
        "agent": agent,
        "speed": speed,
        "c_peak": c_peak,
        "rate": rate,
        "seed": seed,
        "completed": bool(m["completed"]),
        "time_to_loss": m["time_to_loss"],
        "z_ratio": m["max_abs_Z"] / Z_MAX,
        "theta_ratio": m["max_abs_theta"] / THETA_MAX,
        "violations": m["Z_violations"] + m["theta_violations"],
        "relaxed_share": float(np.count_nonzero(relaxed & decided) / max(1, decided.sum())),
        "failed_share": counters.failures / max(1, counters.solves),
        "Z_IAE": m["Z_IAE"],
        "theta_IAE": m["theta_IAE"],
    }


def pair_fc_with_nc(runs: Sequence[dict[str, Any]]) -> None:
    """Give each FC run its Z_IAE and theta_IAE over NC's on the same path, speed and
    seed (``fc_nc_Z``, ``fc_nc_theta``; 1: FC ran as NC did); NaN on NC runs."""
    nc = {(r["c_peak"], r["rate"], r["speed"], r["seed"]): r for r in runs if r["agent"] == "NC"}
    for r in runs:
        twin = nc.get((r["c_peak"], r["rate"], r["speed"], r["seed"]))
        for key, metric in (("fc_nc_Z", "Z_IAE"), ("fc_nc_theta", "theta_IAE")):
            ok = r["agent"] == "FC" and twin is not None and twin[metric] > 0
            r[key] = r[metric] / twin[metric] if ok else math.nan


def summarise(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (path, speed, agent): completions and medians over the seeds."""
    pair_fc_with_nc(runs)
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r["c_peak"], r["rate"], r["speed"], r["agent"]), []).append(r)
    rows = []
    for (c_peak, rate, speed, agent), rs in groups.items():
        losses = [r["time_to_loss"] for r in rs if not r["completed"]]
        row = {"c_peak": c_peak, "rate": rate, "speed": speed, "agent": agent, "runs": len(rs)}
        row["completed"] = sum(r["completed"] for r in rs)
        row["time_to_loss"] = float(np.median(losses)) if losses else math.nan
        for key in (
            "z_ratio",
            "theta_ratio",
            "violations",
            "relaxed_share",
            "failed_share",
            "fc_nc_Z",
            "fc_nc_theta",
        ):
            row[key] = float(np.median([r[key] for r in rs]))
        row["violating_runs"] = sum(r["violations"] > 0 for r in rs)
        rows.append(row)
    return rows


def by_peak(runs: Sequence[dict[str, Any]]) -> list[str]:
    """Markdown lines: per speed and agent, for each c_peak over all rates and seeds,
    the runs violating a constraint and the largest max |Z| / 0.05 m."""
    peaks = sorted({r["c_peak"] for r in runs if r["c_peak"] is not None})
    lines = [
        "| v [m/s] | agent | " + " | ".join(f"c_peak {c:g}" for c in peaks) + " |",
        "|---|---|" + "---|" * len(peaks),
    ]
    for speed in sorted({r["speed"] for r in runs}):
        for agent in AGENTS:
            cells = []
            for c in peaks:
                rs = [r for r in runs if (r["speed"], r["agent"], r["c_peak"]) == (speed, agent, c)]
                bad = sum(r["violations"] > 0 for r in rs)
                cells.append(f"{bad}/{len(rs)} ({max(r['z_ratio'] for r in rs):.2f})")
            lines.append(f"| {speed:g} | {agent} | " + " | ".join(cells) + " |")
    return lines


def markdown(
    rows: Sequence[dict[str, Any]],
    runs: Sequence[dict[str, Any]],
    command: str,
    seeds: Sequence[int],
    secs: float,
) -> str:
    """The results page: the command and seeds, the key facts, then every row."""

    def name(row: dict[str, Any]) -> str:
        if row["c_peak"] is None:
            return "`paper` (fitted)"
        return f"{row['c_peak']:g} / {row['rate']:g}"

    def in_range(row: dict[str, Any]) -> bool:
        c, r = row["c_peak"], row["rate"]
        return c is not None and (
            C_PEAK_RANGE[0] <= c <= C_PEAK_RANGE[1]
            and CURVATURE_RATE_RANGE[0] <= r <= CURVATURE_RATE_RANGE[1]
        )

    lines = [
        "# NC and FC on the `paper_family` paths",
        "",
        f"Command: `{command}` (seeds {seeds[0]}-{seeds[-1]}: each is the path's shape seed "
        f"and the env's reset seed; {secs:.0f} s). Written by `benchmarks/path_family.py`; "
        "do not edit by hand.",
        "",
        f"Default ranges of the family (set by hand, see `vpf_gym/paths/family.py`): "
        f"c_peak {C_PEAK_RANGE[0]:g}-{C_PEAK_RANGE[1]:g} 1/m, curvature rate "
        f"{CURVATURE_RATE_RANGE[0]:g}-{CURVATURE_RATE_RANGE[1]:g} 1/m^2.",
        "",
        "## Over the default ranges",
        "",
        "| v [m/s] | agent | completed | runs violating a constraint | "
        "median max Z / 0.05 m (range) | median max theta_r / 0.3 rad (range) | "
        "relaxed decisions (median share) | failed solves (median share) | "
        "FC / NC Z_IAE (range) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for speed in sorted({r["speed"] for r in rows}):
        for agent in AGENTS:
            sel = [r for r in rows if r["speed"] == speed and r["agent"] == agent and in_range(r)]
            if not sel:
                continue
            n = sum(r["runs"] for r in sel)
            done = sum(r["completed"] for r in sel)
            viol = sum(r["violating_runs"] for r in sel)
            zs, ths = [r["z_ratio"] for r in sel], [r["theta_ratio"] for r in sel]
            twins = [r["fc_nc_Z"] for r in sel if math.isfinite(r["fc_nc_Z"])]
            twin = f"{min(twins):.2f}-{max(twins):.2f}" if twins else "-"
            lines.append(
                f"| {speed:g} | {agent} | {done}/{n} | {viol}/{n} | "
                f"{min(zs):.2f}-{max(zs):.2f} | {min(ths):.2f}-{max(ths):.2f} | "
                f"{np.median([r['relaxed_share'] for r in sel]):.3f} | "
                f"{np.median([r['failed_share'] for r in sel]):.3f} | {twin} |"
            )
    lines += [
        "",
        "(ranges: the smallest and largest of the per-grid-point medians inside the default "
        "ranges)",
        "",
        "## Constraint violations by peak curvature",
        "",
        "Runs with at least one sample beyond |Z| <= 0.05 m or |theta_r| <= 0.3 rad, of all "
        "runs at that c_peak (every rate and seed), and in brackets the largest max |Z| / "
        "0.05 m among them.",
        "",
        *by_peak(runs),
        "",
        "## Every grid point",
        "",
        "Medians over the seeds; Z and theta_r ratios are of the largest |value| of a run to "
        "the NMPC bound (1: at the constraint; the view window ends at 2 and 2.67).",
        "",
        "| c_peak [1/m] / rate [1/m^2] | v [m/s] | agent | completed | lost at [s] | "
        "max Z / 0.05 | max theta_r / 0.3 | violating samples | relaxed share | "
        "failed-solve share | FC / NC Z_IAE | FC / NC theta_IAE |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def order(row: dict[str, Any]) -> tuple[float, float, float, int]:
        c = -1.0 if row["c_peak"] is None else row["c_peak"]
        r = -1.0 if row["rate"] is None else row["rate"]
        return (c, r, row["speed"], AGENTS.index(row["agent"]))

    for r in sorted(rows, key=order):
        ttl = "-" if not math.isfinite(r["time_to_loss"]) else f"{r['time_to_loss']:.1f}"
        lines.append(
            f"| {name(r)} | {r['speed']:g} | {r['agent']} | {r['completed']}/{r['runs']} | "
            f"{ttl} | {r['z_ratio']:.2f} | {r['theta_ratio']:.2f} | {r['violations']:.0f} | "
            f"{r['relaxed_share']:.3f} | {r['failed_share']:.3f} | "
            f"{_ratio(r['fc_nc_Z'])} | {_ratio(r['fc_nc_theta'])} |"
        )
    return "\n".join(lines) + "\n"


def _ratio(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.3f}"


def _no_nan(value: Any) -> Any:
    """``value`` with NaN floats as None (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_nan(v) for v in value]
    return value


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--c-peaks", default="0.6,0.7,0.8,0.9")
    parser.add_argument("--rates", default="2,4,8")
    parser.add_argument("--speeds", default="0.05,0.1,0.2")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = parser.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    speeds, c_peaks, rates = floats(args.speeds), floats(args.c_peaks), floats(args.rates)
    grid: list[tuple[float | None, float | None]] = [(None, None)]
    grid += [(c, r) for c in c_peaks for r in rates]
    cells = [(a, v, c, r, s) for c, r in grid for v in speeds for a in AGENTS for s in seeds]
    start = time.perf_counter()
    runs = run_cells(family_cell, cells, args.workers, desc="path family")
    secs = time.perf_counter() - start
    rows = summarise(runs)
    command = (
        f"python benchmarks/path_family.py --seeds {args.seeds} --first-seed {args.first_seed} "
        f"--c-peaks {args.c_peaks} --rates {args.rates} --speeds {args.speeds}"
    )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "path_family.json"), "w", encoding="utf-8") as f:
        report = {"command": command, "seeds": seeds, "seconds": secs, "rows": rows, "runs": runs}
        json.dump(_no_nan(report), f, indent=1)
    with open(os.path.join(args.out, "path_family.md"), "w", encoding="utf-8") as f:
        f.write(markdown(rows, runs, command, seeds, secs))
    print(f"wrote {os.path.join(args.out, 'path_family.md')} ({secs:.0f} s)")


if __name__ == "__main__":
    main()
