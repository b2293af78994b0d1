"""RL that can be believed: PPO and SAC over 5 training seeds, evaluated like the NMPC agents.

Trains every configuration of ``vpf_gym.rl.seeds.CONFIGS`` (PPO and SAC on the ``state``
and ``features`` vectors, PPO on 64 x 48 grey images) for each seed, as cells of
``vpf_gym.sweep.run_cells`` (Ray tasks when Ray is installed; ``--resume`` skips runs
already finished), then evaluates every policy and the reference agents (FC, PID,
distilled_fc, from camera images) on the paper path at 0.05, 0.1 and 0.2 m/s, at
0.1 m/s under the paper PC's latency, and on 10 held-out random paths. Writes the
table between the markers of benchmarks/results/rl.md, benchmarks/results/rl_seeds.json,
and copies the best seed of each configuration (lowest Z_IAE on the paper path at 0.1 m/s
among the runs that complete every paper setting) to models/<algo>_<obs>_best.zip with
its sidecar.

Usage:
  python benchmarks/rl_seeds.py train    [--seeds 0-4] [--workers 2] [--resume] [--out DIR]
  python benchmarks/rl_seeds.py evaluate [--seeds 0-4] [--workers 2] [--resume] [--out DIR]

Flags:
  --seeds    training seeds (comma list or range a-b)
  --workers  parallel cells (Ray tasks or processes); each training uses one torch thread
  --resume   keep finished cells of an earlier (interrupted) run of the same command
  --out      folder of the training runs and the sweeps' JSON-lines files (runs/rl_seeds)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time

from vpf_gym.plotting import format_table
from vpf_gym.rl import read_policy_meta
from vpf_gym.rl.seeds import (
    CONFIGS,
    METRICS,
    evaluation_cells,
    run_name,
    summarise_seeds,
    train_cell,
)
from vpf_gym.sweep import run_cells
from vpf_gym.sweep.grid import sweep_cell

REFERENCES = (("fc", "rgb"), ("pid", "rgb"), ("distilled_fc", "rgb"))
RESULTS = "benchmarks/results"
BEGIN, END = "<!-- rl_seeds: begin -->", "<!-- rl_seeds: end -->"


def parse_seeds(text: str) -> list[int]:
    if "-" in text and "," not in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",") if x]


def train_all(args: argparse.Namespace) -> None:
    # the longest runs first, so the last worker is not left with a long one alone
    cells = [
        (algo, obs, seed, steps, size, args.out)
        for algo, obs, steps, size in sorted(
            CONFIGS, key=lambda c: -c[2] * (4 if c[0] == "sac" else 1)
        )
        for seed in args.seeds
    ]
    os.makedirs(args.out, exist_ok=True)
    start = time.perf_counter()
    runs = run_cells(
        train_cell,
        cells,
        args.workers,
        desc="train",
        results_file=os.path.join(args.out, "train.jsonl"),
        resume=args.resume,
    )
    print(f"trained {len(runs)} runs in {time.perf_counter() - start:.0f} s")


def evaluate_all(args: argparse.Namespace) -> None:
    agents, config_of, runs = [], {}, {}
    for algo, obs, _, size in CONFIGS:
        for seed in args.seeds:
            name = run_name(algo, obs, seed)
            model = os.path.join(args.out, name, f"{algo}_{obs}_seed{seed}.zip")
            if not os.path.exists(model):  # not trained (yet): the table counts the seeds
                print(f"missing {model}: left out")
                continue
            _, spec, meta = read_policy_meta(model)
            kwargs = {"camera": {"width": size[0], "height": size[1]}} if size else {}
            agents.append((f"{algo}:{model}", spec.obs_type, kwargs))
            label = f"{algo.upper()} {obs}" + (f" {size[0]}x{size[1]}" if size else "")
            config_of[f"{algo}:{model}"] = label
            runs[f"{algo}:{model}"] = (label, meta)
    for agent, obs in REFERENCES:
        agents.append((agent, obs, {}))
        config_of[agent] = f"{agent} (reference)"
    start = time.perf_counter()
    rows = run_cells(
        sweep_cell,
        evaluation_cells(agents),
        args.workers,
        desc="evaluate",
        results_file=os.path.join(args.out, "evaluate.jsonl"),
        resume=args.resume,
    )
    print(f"evaluated {len(rows)} episodes in {time.perf_counter() - start:.0f} s")
    summary = summarise_seeds(rows, config_of)
    with open(os.path.join(RESULTS, "rl_seeds.json"), "w", encoding="utf-8") as f:
        json.dump({"summary": summary, "runs": rows}, f, indent=1, default=float)
    best = copy_best(rows, runs)
    write_markdown(summary, runs, best, args)


def copy_best(rows: list[dict], runs: dict) -> dict[str, str]:
    """The best seed of each configuration to models/<algo>_<obs>_best.zip (+ sidecar)."""
    best: dict[str, tuple[float, str]] = {}
    for agent, (label, _) in runs.items():
        paper = [r for r in rows if r["agent"] == agent and r["path"] == "paper"]
        if not paper or not all(r["completed"] for r in paper):
            continue
        z = next(r["Z_IAE"] for r in paper if r["speed"] == 0.1 and r["platform"] == "none")
        if label not in best or z < best[label][0]:
            best[label] = (z, agent)
    chosen = {}
    for label, (z, agent) in sorted(best.items()):
        model = agent.partition(":")[2]
        stem = os.path.basename(model).rsplit("_seed", 1)[0]
        target = os.path.join("models", f"{stem}_best")
        shutil.copyfile(model, target + ".zip")
        with open(model[: -len(".zip")] + ".json", encoding="utf-8") as f:
            meta = json.load(f)
        meta["selected"] = (
            f"best of training seeds {run_seeds(runs, label)} by Z_IAE on the paper path at "
            f"0.1 m/s ({z:.4g} m s) among the seeds completing every paper setting "
            "(benchmarks/rl_seeds.py evaluate)"
        )
        with open(target + ".json", "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=2)
        chosen[label] = f"{target}.zip (seed {meta['seed']})"
    return chosen


def run_seeds(runs: dict, label: str) -> str:
    seeds = sorted(meta["seed"] for lab, meta in runs.values() if lab == label)
    return ", ".join(str(s) for s in seeds)


def interval(value: float, ci: tuple[float, float]) -> str:
    return f"{value:.3g} [{ci[0]:.3g}, {ci[1]:.3g}]"


def write_markdown(summary: list[dict], runs: dict, best: dict, args: argparse.Namespace) -> None:
    times: dict[str, list[float]] = {}
    for label, meta in runs.values():
        times.setdefault(label, []).append(float(meta["train_time_s"]))
    table = [
        {
            "configuration": s["config"],
            "setting": s["setting"],
            "seeds": s["seeds"],
            "completed [95 % CI]": interval(s["completed"], s["completed_ci"]),
            **{f"{m} IQM [95 % CI]": interval(s[m], s[f"{m}_ci"]) for m in METRICS},
        }
        for s in sorted(summary, key=lambda s: (s["setting"], s["config"]))
    ]
    flags = f"--seeds {min(args.seeds)}-{max(args.seeds)} --workers {args.workers}"
    lines = [
        BEGIN,
        f"Commands: `python benchmarks/rl_seeds.py train {flags}`, then "
        f"`python benchmarks/rl_seeds.py evaluate {flags}`. "
        "Completion: rate over all episodes of the configuration (seeds x paths) with a "
        "Wilson 95 % interval. Metrics: interquartile mean over training seeds of each "
        "seed's mean over its *completed* episodes, with a 95 % percentile-bootstrap "
        "interval (10,000 resamples, seeded; `vpf_gym.stats`). Reference agents have one "
        "'seed' (they are deterministic), so their interval is a point.",
        "",
        format_table(table, list(table[0])),
        "",
        "| configuration | env steps | training wall time per seed [s], median (min-max) "
        "| best seed, committed |",
        "|---|---|---|---|",
    ]
    steps = {}
    for label, meta in runs.values():
        steps[label] = meta["steps"]
    for label in sorted(times):
        t = sorted(times[label])
        lines.append(
            f"| {label} | {steps[label]} | {t[len(t) // 2]:.0f} ({t[0]:.0f}-{t[-1]:.0f}) | "
            f"{best.get(label, 'none completed every paper setting')} |"
        )
    lines.append(END)
    path = os.path.join(RESULTS, "rl.md")
    text = open(path, encoding="utf-8").read()
    if BEGIN in text:
        head, rest = text.split(BEGIN, 1)
        text = head + "\n".join(lines) + rest.split(END, 1)[1]
    else:
        text = text + "\n" + "\n".join(lines) + "\n"
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    print(f"wrote {path} and {RESULTS}/rl_seeds.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=["train", "evaluate"])
    parser.add_argument("--seeds", type=parse_seeds, default=list(range(5)), help="training seeds")
    parser.add_argument("--workers", type=int, default=2, help="parallel cells")
    parser.add_argument("--resume", action="store_true", help="keep finished cells")
    parser.add_argument("--out", default="runs/rl_seeds", help="folder of the runs")
    args = parser.parse_args()
    (train_all if args.command == "train" else evaluate_all)(args)


if __name__ == "__main__":
    main()
