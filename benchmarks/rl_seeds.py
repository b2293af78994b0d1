"""RL that can be believed: PPO and SAC over 5 training seeds, evaluated like the NMPC agents.

Trains every configuration of ``vpf_gym.rl.seeds.CONFIGS`` (PPO and SAC on the ``state``
and ``features`` vectors and on 64 x 48 grey images; SAC on images with the SB3
arguments of ``vpf_gym.rl.seeds.HYPERPARAMS``) for each seed, as cells of
``vpf_gym.experiments.sweep.run_cells`` (Ray tasks when Ray is installed; ``--resume`` skips runs
already finished), then evaluates every policy and the reference agents (FC, PID,
distilled_fc, from camera images) on the paper path at 0.05, 0.1 and 0.2 m/s, at
0.1 m/s under the paper PC's latency, and on 10 held-out random paths. Writes the
table between the markers of benchmarks/results/rl.md, benchmarks/results/rl_seeds.json,
and copies the best seed of each evaluated configuration (lowest Z_IAE on the paper path
at 0.1 m/s among the runs that complete every paper setting) to
models/<algo>_<obs>_best.zip with its sidecar.

``--configs`` trains or evaluates only some configurations. ``evaluate --configs``
replaces those configurations' rows in benchmarks/results/rl_seeds.json and keeps every
other configuration's rows, training times and commands from it (the reference agents
too: they are re-evaluated only without ``--configs`` or when rl_seeds.json has none),
then summarises all rows together; the Markdown names the commands behind each row.

Usage:
  python benchmarks/rl_seeds.py train    [--seeds 0-4] [--workers 2] [--configs LIST]
                                         [--resume] [--out DIR]
  python benchmarks/rl_seeds.py evaluate [--seeds 0-4] [--workers 2] [--configs LIST]
                                         [--resume] [--out DIR]

Flags:
  --seeds    training seeds (comma list or range a-b)
  --workers  parallel cells (Ray tasks or processes); each training uses one torch thread
  --configs  configurations, comma list of algo:obs (e.g. sac:gray); default all of CONFIGS
  --resume   keep finished cells of an earlier (interrupted) run of the same command
  --out      folder of the training runs and the sweeps' JSON-lines files (runs/rl_seeds)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from typing import Any

from vpf_gym.experiments.plotting import format_table
from vpf_gym.experiments.sweep import run_cells
from vpf_gym.experiments.sweep.grid import sweep_cell
from vpf_gym.rl import read_policy_meta
from vpf_gym.rl.seeds import (
    CONFIGS,
    HYPERPARAMS,
    METRICS,
    agent_config,
    config_label,
    evaluation_cells,
    merge_rows,
    parse_commands,
    parse_training_table,
    run_name,
    select_configs,
    summarise_seeds,
    train_cell,
    training_entry,
    training_row,
)

REFERENCES = (("fc", "rgb"), ("pid", "rgb"), ("distilled_fc", "rgb"))
RESULTS = "benchmarks/results"
OUT = "runs/rl_seeds"  # --out's default
BEGIN, END = "<!-- rl_seeds: begin -->", "<!-- rl_seeds: end -->"


def parse_seeds(text: str) -> list[int]:
    if "-" in text and "," not in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",") if x]


def parse_configs(text: str) -> tuple:
    try:
        return select_configs(text)
    except ValueError as exc:  # argparse shows an ArgumentTypeError's message
        raise argparse.ArgumentTypeError(str(exc)) from None


def train_all(args: argparse.Namespace) -> None:
    # the longest runs first, so the last worker is not left with a long one alone
    cells = [
        (algo, obs, seed, steps, size, args.out, HYPERPARAMS.get((algo, obs), {}))
        for algo, obs, steps, size in sorted(
            args.configs, key=lambda c: -c[2] * (4 if c[0] == "sac" else 1)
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
    previous = read_previous()
    agents, runs = [], {}
    for algo, obs, _, size in args.configs:
        for seed in args.seeds:
            name = run_name(algo, obs, seed)
            model = os.path.join(args.out, name, f"{algo}_{obs}_seed{seed}.zip")
            if not os.path.exists(model):  # not trained (yet): the table counts the seeds
                print(f"missing {model}: left out")
                continue
            _, spec, meta = read_policy_meta(model)
            kwargs = {"camera": {"width": size[0], "height": size[1]}} if size else {}
            agents.append((f"{algo}:{model}", spec.obs_type, kwargs))
            runs[f"{algo}:{model}"] = (config_label(algo, obs, size), meta)
    # the references are re-evaluated with every configuration, else reused when there
    have = {agent_config(row["agent"]) for row in previous["runs"]}
    everything = set(args.configs) == set(CONFIGS)
    for agent, obs in REFERENCES:
        if everything or agent_config(agent) not in have:
            agents.append((agent, obs, {}))
    evaluated = {agent_config(agent) for agent, _, _ in agents}
    start = time.perf_counter()
    new_rows = run_cells(
        sweep_cell,
        evaluation_cells(agents),
        args.workers,
        desc="evaluate",
        results_file=os.path.join(args.out, "evaluate.jsonl"),
        resume=args.resume,
    )
    print(f"evaluated {len(new_rows)} episodes in {time.perf_counter() - start:.0f} s")
    kept = sorted({agent_config(row["agent"]) for row in previous["runs"]} - evaluated)
    if kept:
        print(f"kept from {RESULTS}/rl_seeds.json: {', '.join(kept)}")
    rows = merge_rows(previous["runs"], new_rows, evaluated)
    summary = summarise_seeds(rows, {row["agent"]: agent_config(row["agent"]) for row in rows})
    best = copy_best(rows, runs)
    training = {
        label: previous["training"][label] for label in kept if label in previous["training"]
    }
    for label in sorted({label for label, _ in runs.values()}):
        metas = [meta for lab, meta in runs.values() if lab == label]
        training[label] = training_entry(
            metas[0]["steps"],
            [float(meta["train_time_s"]) for meta in metas],
            best.get(label),
            seeds=[meta["seed"] for meta in metas],
        )
    commands = {label: previous["commands"][label] for label in kept}
    for label in evaluated:
        commands[label] = this_run_commands(args)
    with open(os.path.join(RESULTS, "rl_seeds.json"), "w", encoding="utf-8") as f:
        json.dump(
            {"summary": summary, "runs": rows, "training": training, "commands": commands},
            f,
            indent=1,
            default=float,
        )
    write_markdown(summary, training, commands)


def read_previous() -> dict[str, Any]:
    """benchmarks/results/rl_seeds.json as written by the last ``evaluate`` (empty if
    there is none). One written before it carried "training" and "commands" gets them
    from rl.md's training table and Commands line, which were written with it."""
    path = os.path.join(RESULTS, "rl_seeds.json")
    if not os.path.exists(path):
        return {"summary": [], "runs": [], "training": {}, "commands": {}}
    with open(path, encoding="utf-8") as f:
        previous = json.load(f)
    if "training" not in previous or "commands" not in previous:
        with open(os.path.join(RESULTS, "rl.md"), encoding="utf-8") as f:
            text = f.read()
        block = text.split(BEGIN, 1)[1].split(END, 1)[0] if BEGIN in text else ""
        previous.setdefault("training", parse_training_table(block))
        old = parse_commands(block)
        labels = {agent_config(row["agent"]) for row in previous["runs"]}
        previous.setdefault("commands", {label: old for label in labels})
    return previous


def this_run_commands(args: argparse.Namespace) -> list[str]:
    """The train and evaluate commands with this run's flags (``--resume`` left out: it
    changes no result)."""
    flags = f"--seeds {min(args.seeds)}-{max(args.seeds)} --workers {args.workers}"
    if set(args.configs) != set(CONFIGS):
        flags += " --configs " + ",".join(f"{algo}:{obs}" for algo, obs, _, _ in args.configs)
    if args.out != OUT:
        flags += f" --out {args.out}"
    return [f"python benchmarks/rl_seeds.py {cmd} {flags}" for cmd in ("train", "evaluate")]


def copy_best(rows: list[dict], runs: dict) -> dict[str, str]:
    """The best seed of each configuration in ``runs`` (those evaluated now) to
    models/<algo>_<obs>_best.zip (+ sidecar); no other file in models/ is touched."""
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


def write_markdown(
    summary: list[dict], training: dict[str, dict], commands: dict[str, list[str]]
) -> None:
    table = [
        {
            "configuration": s["config"],
            "setting": s["setting"],
            "seeds": s["seeds"]
            if s["seeds_completing"] == s["seeds"]
            else f"{s['seeds']} ({s['seeds_completing']} completing)",
            "completed [95 % CI]": interval(s["completed"], s["completed_ci"]),
            **{f"{m} IQM [95 % CI]": interval(s[m], s[f"{m}_ci"]) for m in METRICS},
        }
        for s in sorted(summary, key=lambda s: (s["setting"], s["config"]))
    ]
    # one sentence per set of commands, naming its configurations when there are several
    groups: dict[tuple[str, ...], list[str]] = {}
    for label in sorted(commands):
        groups.setdefault(tuple(commands[label]), []).append(label)
    said = []
    for cmds, labels in groups.items():
        text = ", then ".join(f"`{c}`" for c in cmds)
        said.append(text + (f" ({', '.join(labels)})" if len(groups) > 1 else ""))
    lines = [
        BEGIN,
        f"Commands: {'; '.join(said)}. "
        "Completion: rate over all episodes of the configuration (seeds x paths) with a "
        "Wilson 95 % interval. Metrics: interquartile mean over training seeds of each "
        "seed's mean over its *completed* episodes, with a 95 % percentile-bootstrap "
        "interval (10,000 resamples, seeded; `vpf_gym.stats`), so over the seeds that "
        "completed at least one episode of the setting: `5 (2 completing)` says the "
        "metrics come from 2 of the 5 seeds (from 1 seed the interval is a point). "
        "Reference agents have one 'seed' (they are deterministic), so their interval is "
        "a point.",
        "",
        format_table(table, list(table[0])),
        "",
        "| configuration | env steps | training wall time per seed [s], median (min-max) "
        "| best seed, committed |",
        "|---|---|---|---|",
        *(training_row(label, training[label]) for label in sorted(training)),
        END,
    ]
    path = os.path.join(RESULTS, "rl.md")
    with open(path, encoding="utf-8") as f:
        text = f.read()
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
    parser.add_argument("--out", default=OUT, help="folder of the runs")
    parser.add_argument(
        "--configs",
        type=parse_configs,
        default=CONFIGS,
        help="configurations, comma list of algo:obs (e.g. sac:gray); default all",
    )
    args = parser.parse_args()
    (train_all if args.command == "train" else evaluate_all)(args)


if __name__ == "__main__":
    main()
