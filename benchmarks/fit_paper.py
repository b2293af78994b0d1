"""Fit the paper experiment's unknown inputs to Tables 1 and 2 (v = 0.05 and 0.1 m/s).

The paper does not publish four inputs its results depend on. Each gets a grid of
values the paper's evidence allows, and this script picks them against Tables 1 and 2
(Table 4's first two rows are Table 1's FC row and a repeat of Table 2's SC row)
and
the paper's observations at those speeds, so that the 0.2 m/s results (Table 3 and
Table 4's last row) are predictions:

* ``curvature_scale`` of the ``paper`` path's shape (vpf_gym.paths): its peak |c| must
  stay below sin(0.3)/H = 1.18 1/m, since NC satisfied its constraints at 0.05 m/s
  (section 4.1); the grid stops at 0.55 (peak 1.1 1/m).
* ``image_noise`` [grey levels], Gaussian pixel noise of the camera: the paper ties its
  processing-time peaks to noisy curvature estimates (section 4.1).
* ``speed_window`` [inner-loop ticks] of the inner loop's count-difference wheel-speed
  estimate (1 degree EV3 tacho counts): how much the PID dithers the wheels, which shows
  in the measured v and omega (the paper's v_TV of about 1.1-1.3 m/s at a constant
  command). Windows of 10 ticks or more delay the PID's feedback enough to make the
  wheels oscillate (v_TV 30 times the paper's), so the grid stops at 5.
* ``per_iteration`` [s] of the ``paper_pc`` platform compute model (vpf_gym.experiments.platform):
  the time of one SQP iteration on the paper's PC; a failed solve is charged the
  solver's iteration limit (NMPCConfig.max_iter), nothing else is charged.

Objective (smaller is better), from NC, SC and FC with the paper's stage cost at
0.05 and 0.1 m/s over ``--seeds`` seeds:

    J = mean over the 2 speeds x 3 agents x 4 metrics of log(median_sim / paper)^2
        + 10 * sum over speeds and agents of max(0, 0.9 - completion_rate)^2
        + 10 * (the observations' shortfalls, squared)

(the paper completed the path with all three at both speeds; the metrics are Z_IAE,
theta_IAE, v_TV, omega_TV). The observations, each a shortfall of the median *limit
use* (a run's largest abs(Z) / 0.05 m or abs(theta_r) / 0.3 rad: above 1, a state
constraint was violated), continuous so that J does not jump with how many of a few
seeds violate:

* 0.05 m/s, NC "in despite of the constraints have been satisfied, the states reached
  values close to the platform's limits" (section 4.1): NC's limit use in [0.8, 1];
* 0.1 m/s, "the state error constraints were violated in some moments for the Nominal
  and Stable Cases. The same can not be said for the Feasible Case" (section 4.4): NC's
  and SC's limit use above 1, FC's at most 1.

Search: coordinate descent over the grids from the first grid value of
each unknown (the simplest input: the least noise, the cheapest computer), one unknown
at a time in the order above, ``--rounds`` rounds (until nothing moves). Along each
unknown, with the others held, every grid value is tried and the *first* (simplest)
value whose J is within ``--min-gain`` of the smallest is kept: where Tables 1 and 2
cannot tell values apart, the simplest one is chosen (that is reported, not hidden).

Writes benchmarks/results/fit.md and fit.json (every candidate and its J) and the
fitted values to vpf_gym/paper_fit.json, which vpf_gym.experiments.paper_setup.PaperSetup.fitted()
and the ``paper`` path read.

Usage:
  python benchmarks/fit_paper.py [--seeds 4] [--rounds 2] [--workers N] [--min-gain 0.01]

Flags:
  --seeds     seeds per agent and candidate (0 .. N-1)
  --rounds    coordinate-descent rounds
  --workers   worker processes (default: one per core)
  --min-gain  smallest decrease of J that moves an unknown off its current value
  --out       folder for fit.md and fit.json (default benchmarks/results)
  --dry-run   do not write vpf_gym/paper_fit.json
  --recheck   only re-evaluate the fit in --out on as many unused seeds (its seed noise)
  --neighbours  only run, at the fit in --out, each unknown's neighbouring grid values
              that its search ran with other values of the rest (a coordinate pass
              profiles an unknown before the later ones move): the labels then test J
              on both sides of the fitted point itself
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

from vpf_gym.experiments.paper import PAPER_TABLES, paper_cell, summarise
from vpf_gym.experiments.paper_setup import VARIANTS, PaperSetup
from vpf_gym.experiments.sweep import run_cells

GRIDS: dict[str, list[Any]] = {
    "curvature_scale": [0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55],
    "image_noise": [0.0, 4.0, 8.0, 16.0, 32.0],
    "speed_window": [1, 2, 3, 5],
    "per_iteration": [0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
}
METRICS = ("Z_IAE", "theta_IAE", "v_TV", "omega_TV")
FIT_SPEEDS = (0.05, 0.1)  # [m/s] Tables 1 and 2
FIT_FILE = os.path.join(os.path.dirname(__file__), "..", "vpf_gym", "paper_fit.json")


def platform(per_iteration: float, max_iter: int) -> dict[str, Any]:
    """The paper_pc compute model: SQP iterations only; a failed solve runs to the limit."""
    return {
        "name": "paper_pc",
        "per_frame": 0.0,
        "per_iteration": per_iteration,
        "per_stage": 0.0,
        "failed_iterations": max_iter,
        "per_evaluation": 0.0,
    }


def make_setup(values: dict[str, Any]) -> PaperSetup:
    from vpf_gym.mpc_agents.nmpc import NMPCConfig

    return PaperSetup(
        curvature_scale=values["curvature_scale"],
        image_noise=values["image_noise"],
        speed_window=values["speed_window"],
        platform=platform(values["per_iteration"], NMPCConfig().max_iter),
    )


def objective(summary: list[dict[str, Any]]) -> tuple[float, dict[str, float]]:
    """J and its terms: the log ratio of each speed's and agent's metric, the completion
    shortfalls and the observations' shortfalls (the module docstring)."""
    terms: dict[str, float] = {}
    penalty = 0.0
    for row in summary:
        paper = dict(zip(METRICS, PAPER_TABLES[row["speed"]][row["agent"]], strict=True))
        for k in METRICS:
            med = row[f"{k}_median"]
            name = f"{row['speed']:g}_{row['agent']}_{k}"
            terms[name] = math.log(med / paper[k]) if med > 0 else math.inf
        penalty += max(0.0, 0.9 - row["completion_rate"]) ** 2
    observed = observations(summary)
    j = sum(t * t for t in terms.values()) / len(terms) + 10.0 * penalty
    j += 10.0 * sum(v * v for v in observed.values())
    return j, {**terms, **{f"shortfall {k}": v for k, v in observed.items()}}


def observations(summary: list[dict[str, Any]]) -> dict[str, float]:
    """The shortfall of each of the paper's observations at 0.05 and 0.1 m/s, from the
    median limit use (the run's largest abs(Z) / 0.05 m or abs(theta_r) / 0.3 rad;
    above 1: a state constraint violated): continuous, so that J does not jump with
    the count of violating runs among a few seeds."""
    use = {(r["speed"], r["agent"]): r["limit_use_median"] for r in summary}
    near = use[0.05, "NC"]
    return {
        "NC near its limits at 0.05 m/s": max(0.0, 0.8 - near) + max(0.0, near - 1.0),
        "NC violating at 0.1 m/s": max(0.0, 1.0 - use[0.1, "NC"]),
        "SC violating at 0.1 m/s": max(0.0, 1.0 - use[0.1, "SC"]),
        "FC not violating at 0.1 m/s": max(0.0, use[0.1, "FC"] - 1.0),
    }


def evaluate(values: dict[str, Any], seeds: list[int], workers: int | None) -> dict[str, Any]:
    """J of one candidate over ``seeds``, with its terms, rates and medians."""
    setup = make_setup(values)
    cells = [(a, v, "zero", s, setup) for v in FIT_SPEEDS for a in VARIANTS for s in seeds]
    summary = summarise(run_cells(paper_cell, cells, workers, desc=f"fit {values}"))
    j, terms = objective(summary)
    return {
        "values": dict(values),
        "seeds": list(seeds),
        "J": j,
        "terms": terms,
        "completion": {f"{r['speed']:g} {r['agent']}": r["completion_rate"] for r in summary},
        "medians": {
            f"{r['speed']:g} {r['agent']}": {k: r[f"{k}_median"] for k in METRICS} for r in summary
        },
        "observations": observations(summary),
    }


def recheck_seeds(seeds: list[int]) -> list[int]:
    """As many seeds after ``seeds``, not used by the search: J there is its seed noise."""
    return list(range(max(seeds) + 1, max(seeds) + 1 + len(seeds)))


def write_report(out: str, report: dict[str, Any]) -> None:
    """``report`` as ``out``/fit.json and its table as fit.md."""
    with open(os.path.join(out, "fit.json"), "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(out, "fit.md"), "w", encoding="utf-8") as f:
        f.write(fit_markdown(report))


def recheck(out: str, workers: int | None) -> None:
    """Re-evaluate the fit in ``out``/fit.json on seeds its search did not use and
    rewrite fit.json and fit.md with it (the fitted values stay as they are)."""
    path = os.path.join(out, "fit.json")
    with open(path, encoding="utf-8") as f:
        report = json.load(f)
    report["recheck"] = evaluate(report["best"]["values"], recheck_seeds(report["seeds"]), workers)
    write_report(out, report)
    print(f"J = {report['recheck']['J']:.4f} on seeds {report['recheck']['seeds']}")


def neighbours(out: str, workers: int | None) -> None:
    """Run each unknown's grid neighbours of the fit in ``out``/fit.json with the other
    unknowns at their fitted values, where the search has not (on the fit's seeds), add
    them to its candidates and rewrite fit.json and fit.md (the fitted values stay)."""
    path = os.path.join(out, "fit.json")
    with open(path, encoding="utf-8") as f:
        report = json.load(f)
    best, t0 = report["best"]["values"], time.perf_counter()
    done = {tuple(c["values"][k] for k in GRIDS) for c in report["candidates"]}
    for name, grid in report["grids"].items():
        i = grid.index(best[name])
        for value in grid[max(i - 1, 0) : i + 2]:
            values = {**best, name: value}
            key = tuple(values[k] for k in GRIDS)
            if key in done:  # (the fitted point itself, and what the search ran)
                continue
            done.add(key)
            report["candidates"].append(evaluate(values, report["seeds"], workers))
            print(f"J = {report['candidates'][-1]['J']:.4f} at {values}", flush=True)
    report["neighbours"] = True
    report["elapsed_s"] += time.perf_counter() - t0  # (fit.md: all candidates' time)
    write_report(out, report)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--min-gain", type=float, default=0.01)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    parser.add_argument("--dry-run", action="store_true")
    parser.add_argument("--recheck", action="store_true")
    parser.add_argument("--neighbours", action="store_true")
    args = parser.parse_args()
    if args.recheck or args.neighbours:
        (recheck if args.recheck else neighbours)(args.out, args.workers)
        return
    seeds = list(range(args.seeds))
    cache: dict[tuple[Any, ...], dict[str, Any]] = {}
    t0 = time.perf_counter()

    def cached(values: dict[str, Any]) -> dict[str, Any]:
        key = tuple(values[k] for k in GRIDS)
        if key not in cache:
            cache[key] = evaluate(values, seeds, args.workers)
            print(f"J = {cache[key]['J']:.4f} at {values}", flush=True)
        return cache[key]

    current = {k: grid[0] for k, grid in GRIDS.items()}
    for _ in range(args.rounds):
        moved = False
        for name, grid in GRIDS.items():
            trials = [cached({**current, name: value}) for value in grid]
            lowest = min(t["J"] for t in trials)
            chosen = next(t for t in trials if t["J"] <= lowest + args.min_gain)
            if chosen["values"][name] != current[name]:
                current, moved = dict(chosen["values"]), True
        if not moved:
            break
    best = cached(current)
    elapsed = time.perf_counter() - t0

    os.makedirs(args.out, exist_ok=True)
    report = {
        "seeds": seeds,
        "rounds": args.rounds,
        "min_gain": args.min_gain,
        "grids": GRIDS,
        "best": best,
        "candidates": list(cache.values()),
        "elapsed_s": elapsed,
        "recheck": evaluate(current, recheck_seeds(seeds), args.workers),
    }
    write_report(args.out, report)
    if not args.dry_run:
        fitted = {
            "comment": "Written by benchmarks/fit_paper.py (the values fitted to the paper's "
            "Tables 1 and 2); do not edit by hand.",
            "path": {"curvature_scale": current["curvature_scale"]},
            "vision": {"image_noise": current["image_noise"]},
            "robot": {"speed_window": current["speed_window"]},
            "platform": make_setup(current).platform,
        }
        with open(FIT_FILE, "w", encoding="utf-8") as f:
            json.dump(fitted, f, indent=1)
            f.write("\n")
    print(f"best J = {best['J']:.4f} at {current} ({len(cache)} candidates, {elapsed:.0f} s)")


def profile(report: dict[str, Any], name: str) -> tuple[list[float], bool]:
    """J along the grid of ``name`` [one value per grid point, NaN where not run] with
    the other unknowns held: at their fitted values where that pass was run, else at
    the values of the pass that set ``name`` (the one with the most grid points run
    through the fitted value); and whether it is the fitted values' pass."""
    best = report["best"]["values"]
    grid = report["grids"][name]
    passes: dict[tuple[Any, ...], dict[Any, float]] = {}
    for c in report["candidates"]:
        others = tuple(sorted((k, v) for k, v in c["values"].items() if k != name))
        passes.setdefault(others, {})[c["values"][name]] = c["J"]
    final = tuple(sorted((k, v) for k, v in best.items() if k != name))
    through = [o for o, js in passes.items() if best[name] in js]
    chosen = max(through, key=lambda o: (len(passes[o]), o == final))
    if len(passes.get(final, {})) > 1:
        chosen = final
    return [passes[chosen].get(v, math.nan) for v in grid], chosen == final


def seed_noise(report: dict[str, Any]) -> float:
    """How much J moved when the fitted values were run on unused seeds (0 if not
    rechecked): the resolution of J at this many seeds."""
    again = report.get("recheck")
    return abs(again["J"] - report["best"]["J"]) if again else 0.0


def identification(report: dict[str, Any], name: str, min_gain: float) -> str:
    """How Tables 1 and 2 pin the unknown ``name``, from J along its grid
    (:func:`profile`): *fitted* where J rises from the value kept to each neighbouring
    grid value by at least ``min_gain`` and by more than the seed noise
    (:func:`seed_noise`; *at the grid's edge* where the value kept is an end of the
    grid, which then may not hold the best value); *unidentified* where it does not
    (the search kept the simplest value within ``min_gain``)."""
    js, final = profile(report, name)
    grid = report["grids"][name]
    i = grid.index(report["best"]["values"][name])
    sides = [js[k] for k in (i - 1, i + 1) if 0 <= k < len(js) and math.isfinite(js[k])]
    where = "" if final else " (J along it in the pass that set it)"
    noise = seed_noise(report)
    if not sides:
        return "not evaluated beside its value"
    if any(js[i] - j > max(min_gain, noise) for j in sides):
        return "not a minimum: J falls towards a neighbour (another round would move it)" + where
    if any(j - js[i] < min_gain for j in sides):
        return "unidentified: J within the min-gain of a neighbour" + where
    if any(j - js[i] <= noise for j in sides):
        return f"unidentified: J within the seed noise ({noise:.2g}) of a neighbour" + where
    return ("fitted, at the grid's edge" if i in (0, len(grid) - 1) else "fitted") + where


def fit_markdown(report: dict[str, Any]) -> str:
    best = report["best"]
    min_gain = report["min_gain"]
    flags = f"--seeds {len(report['seeds'])} --rounds {report['rounds']} --min-gain {min_gain}"
    out = [
        "# Fit of the paper experiment's unknown inputs to Tables 1 and 2 (0.05, 0.1 m/s)",
        "",
        f"Command: `python benchmarks/fit_paper.py {flags}` ({report['elapsed_s']:.0f} s, "
        f"{len(report['candidates'])} candidates). Objective and search: the script's "
        "docstring. The fitted values are in `vpf_gym/paper_fit.json`.",
        "",
        "## Fitted values",
        "",
        "| unknown | grid | value | label |",
        "|---|---|---|---|",
    ]
    for name, grid in report["grids"].items():
        out.append(
            f"| {name} | {grid} | {best['values'][name]} | "
            f"{identification(report, name, min_gain)} |"
        )
    out += ["", f"J = {best['J']:.4f} (seeds {report['seeds']})."]
    again = report.get("recheck")
    if again:
        out += [
            "",
            f"The seed noise: J at the fitted values on seeds {again['seeds']}, which the "
            f"search did not use, is {again['J']:.4f} (`python benchmarks/fit_paper.py "
            "--recheck`). A rise of J along a grid no larger than the difference is as "
            "much the seeds' as the tables': the labels count such an unknown as "
            "unidentified.",
        ]
    if report.get("neighbours"):
        out += [
            "",
            "Each unknown's grid neighbours were then run with the others at the fitted "
            "values (`python benchmarks/fit_paper.py --neighbours`), so each label tests J "
            "on both sides of the fitted point itself.",
        ]
    out += ["", "## Tables 1 and 2 at the fitted values", ""]
    out += [
        "| v [m/s] | agent | completed | "
        + " | ".join(f"{k} (sim / paper)" for k in METRICS)
        + " |"
    ]
    out += ["|---|---|---|" + "---|" * len(METRICS)]
    for v in FIT_SPEEDS:
        for a in VARIANTS:
            med, key = best["medians"][f"{v:g} {a}"], f"{v:g} {a}"
            cells = [
                f"{med[k]:.3g} / {p:.4g}" for k, p in zip(METRICS, PAPER_TABLES[v][a], strict=True)
            ]
            out.append(
                f"| {v:g} | {a} | {best['completion'][key]:.2f} | " + " | ".join(cells) + " |"
            )
    out += ["", "The paper's observations at the fitted values (shortfall: 0 = as observed):", ""]
    out += [f"* {k}: {v:.2f}" for k, v in best["observations"].items()]
    out += [
        "",
        "## How J varies along each unknown",
        "",
        "With the others at the fitted values where that was run, else at their values "
        "in the coordinate pass that set it ('-': not run).",
        "",
    ]
    for name, grid in report["grids"].items():
        js, final = profile(report, name)
        row = [
            f"{v}: {j:.3f}" if math.isfinite(j) else f"{v}: -"
            for v, j in zip(grid, js, strict=True)
        ]
        out.append(f"* `{name}`{'' if final else ' (the pass that set it)'}: " + ", ".join(row))
    out += [
        "",
        "An unknown whose J changes by less than the min-gain along its grid is not "
        "identified by Tables 1 and 2, and the search keeps its simplest value; one "
        "whose J changes by no more than the seed noise is labelled unidentified too, at "
        "the value the search kept.",
    ]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
