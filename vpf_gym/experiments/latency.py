"""How late may the action be? Completion rate against a fixed compute delay, over seeds.

Every agent runs the paper experiment's inputs (:class:`vpf_gym.experiments.paper_setup.PaperSetup`:
path, vision noise, start spread, NC/SC failure mode) with the env's ``compute_delay``
fixed instead of the platform model: each action takes effect ``delay`` seconds after
its frame, and delays >= Ts drop floor(delay / Ts) frames. The outcome can flip with
the seed and is not monotonic in the delay, so each (agent, speed, delay) is reported
as a completion rate with its Wilson 95 % interval. ``vpf-gym bench latency`` is the
front end.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from vpf_gym.experiments.paper_setup import SPEEDS, PaperSetup
from vpf_gym.experiments.sweep import run_cells, write_runs_csv
from vpf_gym.stats import median_iqr, wilson_interval

AGENTS = ("nc", "sc", "fc", "pid", "pure_pursuit")
DELAYS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.6)  # [s]
NMPC = {"nc": "NC", "sc": "SC", "fc": "FC"}


def latency_cell(
    name: str, speed: float, delay: float, seed: int, setup: PaperSetup
) -> dict[str, Any]:
    """One seeded episode of agent ``name`` with a fixed compute delay [s]."""
    from vpf_gym.experiments.evaluation import run_cell
    from vpf_gym.metrics import episode_metrics

    env = {"compute_delay": delay, **setup.env_kwargs(speed)}
    kwargs = setup.agent_kwargs(NMPC[name], "zero") if name in NMPC else {}
    trace, _ = run_cell(name, env, seed, kwargs)
    m = episode_metrics(trace)
    return {"agent": name, "speed": float(speed), "delay": float(delay), "seed": int(seed), **m}


def summarise(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (agent, speed, delay): completion rate with interval, medians."""
    keys = sorted(
        {(r["agent"], r["speed"], r["delay"]) for r in runs},
        key=lambda k: (AGENTS.index(k[0]) if k[0] in AGENTS else 99, k[1], k[2]),
    )
    rows = []
    for agent, speed, delay in keys:
        rs = [r for r in runs if (r["agent"], r["speed"], r["delay"]) == (agent, speed, delay)]
        done = sum(bool(r["completed"]) for r in rs)
        rows.append(
            {
                "agent": agent,
                "speed": speed,
                "delay": delay,
                "seeds": sorted(r["seed"] for r in rs),
                "completion_rate": done / len(rs),
                "completion_ci": list(wilson_interval(done, len(rs))),
                "progress_median": median_iqr([r["progress"] for r in rs])[0],
                "Z_IAE_median": median_iqr([r["Z_IAE"] for r in rs])[0],
                "time_to_loss_median": median_iqr(
                    [r["time_to_loss"] for r in rs if not r["completed"]]
                )[0],
            }
        )
    return rows


def run_latency(
    out_dir: str,
    agents: Sequence[str] = AGENTS,
    speeds: Sequence[float] = SPEEDS,
    delays: Sequence[float] = DELAYS,
    seeds: Sequence[int] = tuple(range(10)),
    workers: int | None = None,
    setup: PaperSetup | None = None,
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Every (agent, speed, delay, seed); writes ``latency.md/.json``, runs CSV and a figure."""
    from vpf_gym.agents.registry import AGENTS as KNOWN
    from vpf_gym.agents.registry import parse_policy_name

    unknown = [a for a in agents if a not in KNOWN and parse_policy_name(a) is None]
    if unknown:  # before any cell runs (a cell's error would be recorded, not raised)
        raise ValueError(
            f"unknown agent {unknown[0]!r}; allowed: {', '.join(KNOWN)} or <algo>:<model.zip>"
        )
    setup = setup or PaperSetup.fitted()
    cells = [
        (a, float(v), float(d), int(s), setup)
        for a in agents
        for v in speeds
        for d in delays
        for s in seeds
    ]
    runs = run_cells(latency_cell, cells, workers, desc="latency", address=address)
    summary = summarise(runs)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "latency.json"), "w", encoding="utf-8") as f:
        json.dump({"setup": setup.as_dict(), "rows": summary}, f, indent=1)
    write_runs_csv(runs, os.path.join(out_dir, "latency_runs.csv"))
    with open(os.path.join(out_dir, "latency.md"), "w", encoding="utf-8") as f:
        f.write(latency_markdown(summary, agents, speeds, delays, seeds))
    plot_latency(summary, agents, speeds, os.path.join(out_dir, "latency.png"))
    return summary


def latency_markdown(
    summary: Sequence[dict[str, Any]],
    agents: Sequence[str],
    speeds: Sequence[float],
    delays: Sequence[float],
    seeds: Sequence[int],
) -> str:
    """Completion (successes of seeds) per agent and speed (rows) and delay (columns)."""
    n = len(seeds)
    out = [
        "# Compute latency: how late may the action be?",
        "",
        f"Command: `vpf-gym bench latency --seeds {n}`. Each action takes effect `delay` "
        "seconds after its frame (the env's `compute_delay`); delays >= Ts = 0.2 s drop "
        "floor(delay / Ts) camera frames. Paper experiment inputs "
        "(`vpf_gym/experiments/paper_setup.py`); NC, SC, FC with the paper's stage cost. "
        "Each cell: "
        f"runs that completed the path, of {n} seeds, and the Wilson 95 % interval of the "
        "rate.",
        "",
        "| agent | v [m/s] | " + " | ".join(f"{d:g} s" for d in delays) + " |",
        "|---|---|" + "---|" * len(delays),
    ]
    for a in agents:
        for v in speeds:
            cells = []
            for d in delays:
                r = next(r for r in summary if (r["agent"], r["speed"], r["delay"]) == (a, v, d))
                lo, hi = r["completion_ci"]
                done = round(r["completion_rate"] * len(r["seeds"]))
                cells.append(f"{done}/{len(r['seeds'])} [{lo:.2f}, {hi:.2f}]")
            out.append(f"| {a} | {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def plot_latency(
    summary: Sequence[dict[str, Any]], agents: Sequence[str], speeds: Sequence[float], filename: str
) -> None:
    """Completion rate against delay, one panel per speed, Wilson intervals as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(speeds), figsize=(5 * len(speeds), 4.4), sharey=True, constrained_layout=True
    )
    axes = np.atleast_1d(axes)
    delays = sorted({r["delay"] for r in summary})
    gap = min(np.diff(delays)) if len(delays) > 1 else 0.1  # [s] between delays
    width = 0.7 * gap  # [s] each delay's group of agents spans this much
    step = width / max(len(agents) - 1, 1)
    for ax, v in zip(axes, speeds, strict=True):
        for i, a in enumerate(agents):
            rs = sorted(
                (r for r in summary if r["agent"] == a and r["speed"] == v),
                key=lambda r: r["delay"],
            )
            # dodged: the agents side by side around each delay, so no bar hides another
            d = np.array([r["delay"] for r in rs]) + step * (i - (len(agents) - 1) / 2)
            rate = np.array([r["completion_rate"] for r in rs])
            ci = np.array([r["completion_ci"] for r in rs])
            ax.errorbar(
                d,
                rate,
                yerr=[rate - ci[:, 0], ci[:, 1] - rate],
                marker="o",
                ms=4,
                lw=1.0,
                elinewidth=2.0,
                alpha=0.9,
                capsize=0,
                label=a,
            )
        ax.axvline(0.2, ls=":", color="k", lw=0.8, label="Ts: longer delays drop frames")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xticks(delays)
        ax.set_title(f"v = {v:g} m/s")
        ax.set_xlabel("compute delay [s] (agents side by side at each delay)")
    axes[0].set_ylabel("completion rate over seeds (95 % interval)")
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside upper center", ncol=len(agents) + 1
    )
    fig.savefig(filename, dpi=100)
    plt.close(fig)
