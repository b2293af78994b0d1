"""Agent evaluation: named agents on paths, speeds and seeds, and one-episode runs.

The paper's experiments live in :mod:`vpf_gym.experiments.paper` and the latency sweep
in :mod:`vpf_gym.experiments.latency`. :func:`run_evaluation` runs seeded episodes
through :func:`vpf_gym.experiments.evaluation.run_episode`, computes
:func:`vpf_gym.metrics.episode_metrics` and writes Markdown, CSV and JSON to an output
folder; ``benchmarks/evaluate.py`` and ``vpf-gym evaluate`` are its front ends.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.experiments.evaluation import run_cell
from vpf_gym.experiments.plotting import format_table
from vpf_gym.metrics import episode_metrics


def _progress(items: Sequence[Any], desc: str) -> Iterable[Any]:
    """A tqdm progress bar when tqdm is installed, else the items themselves."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return items
    return tqdm(items, desc=desc, leave=False)


def _write_rows(rows: list[dict[str, Any]], stem: str) -> None:
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("agent", "speed"), k))
    with open(stem + ".csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    with open(stem + ".json", "w", encoding="utf-8") as f:
        json.dump(rows, f, indent=1, default=float)


# ---------------------------------------------------------------------------- evaluate
def run_evaluation(
    agents: Sequence[str],
    out_dir: str,
    speeds: Sequence[float] = (0.1,),
    paths: Sequence[str] = ("paper",),
    seeds: Sequence[int] = (0,),
    obs: str | None = "rgb",
    stem: str = "evaluation",
) -> list[dict[str, Any]]:
    """Every agent on every (path, speed, seed); one row each, plus per-agent means.

    Agents are names for :func:`vpf_gym.agents.registry.make_agent` (``fc``, ``pid``, ...,
    or ``ppo:models/x.zip`` for a Stable-Baselines3 model). ``obs``: the observation
    type of every agent, or None for each agent its own (a policy's from its JSON
    sidecar, with its camera size; rgb for the others), as :mod:`vpf_gym.experiments.sweep` does.
    Writes ``{stem}.md/.csv/.json`` into ``out_dir``.
    """
    from vpf_gym.experiments.sweep.grid import agent_obs

    settings = {a: agent_obs(a, None if obs is None else [obs]) for a in agents}
    os.makedirs(out_dir, exist_ok=True)
    rows = []
    jobs = [(a, p, v, s) for a in agents for p in paths for v in speeds for s in seeds]
    for name, path, v, seed in _progress(jobs, "evaluate"):
        kinds, env_kwargs = settings[name]
        env = {"speed": v, "path": path, "obs_type": kinds[0], **env_kwargs}
        trace, _ = run_cell(name, env, seed)
        rows.append(
            {
                "agent": name,
                "path": path,
                "speed": v,
                "seed": seed,
                "obs": kinds[0],
                **episode_metrics(trace),
            }
        )
    _write_rows(rows, os.path.join(out_dir, stem))
    summary = []
    for name in agents:
        rs = [r for r in rows if r["agent"] == name]
        summary.append(
            {
                "agent": name,
                "episodes": len(rs),
                **{
                    k: float(np.mean([r[k] for r in rs]))
                    for k in (
                        "completed",
                        "progress",
                        "Z_IAE",
                        "theta_IAE",
                        "omega_TV",
                        "compute_median_ms",
                    )
                },
            }
        )
    text = [
        "# Evaluation",
        "",
        f"Paths {list(paths)}, speeds {list(speeds)}, seeds {list(seeds)}, obs "
        + (f"`{obs}`." if obs is not None else "per agent (a policy's from its sidecar)."),
        "",
        "## Means per agent",
        "",
        format_table(summary, list(summary[0])),
        "",
        "## All episodes",
        "",
        format_table(
            rows,
            [
                "agent",
                "obs",
                "path",
                "speed",
                "seed",
                "completed",
                "progress",
                "Z_IAE",
                "theta_IAE",
                "v_TV",
                "omega_TV",
                "compute_median_ms",
            ],
        ),
        "",
    ]
    with open(os.path.join(out_dir, f"{stem}.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    return rows
