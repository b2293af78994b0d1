"""The grid behind ``vpf-gym sweep``: agents x paths x speeds x platforms x obs x seeds.

Each cell is one seeded episode (:func:`sweep_cell`) run exactly as every experiment
runs one (:func:`vpf_gym.experiments.evaluation.run_cell`: ``gym.make`` with the
speed, path and observation type, :func:`~vpf_gym.agents.registry.make_agent`,
:func:`~vpf_gym.experiments.evaluation.run_episode`). :func:`run_sweep` runs the cells through
:func:`vpf_gym.experiments.sweep.run_cells` (Ray tasks by default), appends each one to
``sweep.jsonl`` as it finishes and writes ``sweep.md``: per (agent, path, speed,
platform, obs) the completion rate over seeds with its Wilson 95 % interval and the
median (interquartile range) of Z_IAE, theta_IAE, v_TV and omega_TV.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from vpf_gym.experiments.sweep.runner import CellFailure, run_cells
from vpf_gym.stats import median_iqr, wilson_interval

OBS_TYPES = ("rgb", "gray", "features", "state", "dict")
METRICS = ("Z_IAE", "theta_IAE", "v_TV", "omega_TV")
GROUP = ("agent", "path", "speed", "platform", "obs")


def sweep_cell(
    agent: str,
    path: str,
    speed: float,
    seed: int,
    platform: str,
    obs: str,
    env_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One seeded episode of agent ``agent``; the cell's arguments and its metrics
    (:func:`vpf_gym.metrics.episode_metrics`). ``platform`` ``"none"`` leaves the env's
    compute delay alone, another name prices each decision on that platform."""
    from vpf_gym.experiments.evaluation import run_cell
    from vpf_gym.metrics import episode_metrics

    env = {"speed": speed, "path": path, "obs_type": obs, **dict(env_kwargs or {})}
    trace, _ = run_cell(agent, env, seed, platform=None if platform == "none" else platform)
    cell = {"agent": agent, "path": path, "speed": float(speed), "platform": platform}
    return {**cell, "obs": obs, "seed": int(seed), **episode_metrics(trace)}


def agent_obs(agent: str, obs: Sequence[str] | None) -> tuple[list[str], dict[str, Any]]:
    """The observation types an agent runs on and the env options it needs.

    The project's agents: ``obs`` (default rgb). A saved policy: the type in its JSON
    sidecar (``obs`` must be that one, else ``ValueError``) and its camera size.
    Unknown agents raise ``ValueError``, missing policy files ``FileNotFoundError``.
    """
    from vpf_gym.agents.registry import AGENTS, policy_spec

    spec = policy_spec(agent)
    if spec is None:
        if agent not in AGENTS:
            raise ValueError(
                f"unknown agent {agent!r}; allowed: {', '.join(AGENTS)} or <algo>:<model.zip>"
            )
        return list(obs or ["rgb"]), {}
    if obs and any(o != spec.obs_type for o in obs):
        raise ValueError(
            f"{agent} was trained on obs {spec.obs_type} (its JSON sidecar), not "
            f"{','.join(obs)}; sweep it in a run with --obs {spec.obs_type} or without --obs"
        )
    size = spec.camera_size
    return [spec.obs_type], ({"camera": {"width": size[0], "height": size[1]}} if size else {})


def make_grid(
    agents: Sequence[str],
    paths: Sequence[str],
    speeds: Sequence[float],
    seeds: Sequence[int],
    platforms: Sequence[str] = ("none",),
    obs: Sequence[str] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[tuple[Any, ...]]:
    """The cells of :func:`sweep_cell`, seeds innermost; bad names raise ``ValueError``
    naming the allowed ones. ``env_kwargs`` go to every env (after a policy's camera)."""
    from vpf_gym.experiments.platform import PLATFORMS
    from vpf_gym.paths import GENERATORS

    for name, given, allowed in (
        ("path", paths, tuple(GENERATORS)),
        ("platform", platforms, PLATFORMS),
        ("obs", obs or (), OBS_TYPES),
    ):
        bad = [x for x in given if x not in allowed]
        if bad:
            raise ValueError(f"unknown {name} {bad[0]!r}; allowed: {', '.join(allowed)}")
    sizes = {"agents": len(agents), "paths": len(paths), "speeds": len(speeds), "seeds": len(seeds)}
    for name, size in sizes.items():
        if not size:
            raise ValueError(f"no {name} to sweep")
    if any(not (v > 0 and math.isfinite(v)) for v in speeds):
        raise ValueError(f"speeds must be finite numbers > 0 [m/s], got {list(speeds)}")
    cells = []
    for agent in agents:
        kinds, kwargs = agent_obs(agent, obs)
        kwargs = {**kwargs, **dict(env_kwargs or {})}
        for path in paths:
            for v in speeds:
                for platform in platforms:
                    for kind in kinds:
                        for seed in seeds:
                            cells.append((agent, path, float(v), int(seed), platform, kind, kwargs))
    return cells


def summarise(cells: Sequence[tuple[Any, ...]], results: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per (agent, path, speed, platform, obs), in grid order: seeds run and
    failed, completion rate with its Wilson 95 % interval, medians and IQRs."""
    groups: dict[tuple[Any, ...], list[tuple[tuple[Any, ...], Any]]] = {}
    for cell, result in zip(cells, results, strict=True):
        agent, path, speed, _, platform, obs = cell[:6]
        groups.setdefault((agent, path, speed, platform, obs), []).append((cell, result))
    rows = []
    for key, members in groups.items():
        runs = [r for _, r in members if not isinstance(r, CellFailure)]
        done = sum(bool(r["completed"]) for r in runs)
        row: dict[str, Any] = dict(zip(GROUP, key, strict=True))
        row["seeds"] = [cell[3] for cell, _ in members]
        row["failed_seeds"] = [cell[3] for cell, r in members if isinstance(r, CellFailure)]
        row["completed"] = done
        row["runs"] = len(runs)
        row["completion_rate"] = done / len(runs) if runs else math.nan
        row["completion_ci"] = list(wilson_interval(done, len(runs)))
        for k in (*METRICS, "compute_median_ms"):
            med, (q25, q75) = median_iqr([r.get(k, math.nan) for r in runs])
            row[f"{k}_median"], row[f"{k}_iqr"] = med, [q25, q75]
        rows.append(row)
    return rows


def _median(row: Mapping[str, Any], key: str) -> str:
    med, (q25, q75) = row[f"{key}_median"], row[f"{key}_iqr"]
    return "-" if not math.isfinite(med) else f"{med:.3g} ({q25:.3g}-{q75:.3g})"


def format_seeds(seeds: Sequence[int]) -> str:
    """``0-19`` for a run of consecutive seeds (more than two), else ``0,1``."""
    s = list(seeds)
    if s and s == list(range(s[0], s[0] + len(s))) and len(s) > 2:
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s)) or "-"


def sweep_markdown(rows: Sequence[Mapping[str, Any]], command: str) -> str:
    """The table of :func:`summarise` with the command that made it."""
    out = [
        "# Sweep",
        "",
        f"Command: `{command}`",
        "",
        "Per (agent, path, speed, platform, obs): the runs that completed the path, of "
        "the seeds that ran, with the Wilson 95 % interval of the rate; the median "
        "(interquartile range) over those seeds of Z_IAE [m s] and theta_IAE [rad s] "
        "(time integrals of |e|) and of v_TV [m/s] and omega_TV [rad/s] (sum of "
        "|u_k - u_(k-1)| of the measured commands); compute = median agent time per "
        "decision [ms]. Failed seeds are cells that raised or whose worker kept dying "
        "(their errors are in sweep.jsonl); they count in no rate.",
        "",
        "| agent | path | v [m/s] | platform | obs | seeds | completed | Z_IAE | theta_IAE "
        "| v_TV | omega_TV | compute ms | failed seeds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["completion_ci"]
        rate = f"{r['completed']}/{r['runs']} [{lo:.2f}, {hi:.2f}]" if r["runs"] else "-"
        cells = [
            r["agent"],
            r["path"],
            f"{r['speed']:g}",
            r["platform"],
            r["obs"],
            format_seeds(r["seeds"]),
            rate,
            *(_median(r, k) for k in METRICS),
            "-"
            if not math.isfinite(r["compute_median_ms_median"])
            else f"{r['compute_median_ms_median']:.2g}",
            format_seeds(r["failed_seeds"]) if r["failed_seeds"] else "",
        ]
        out.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(out) + "\n"


def run_sweep(
    out_dir: str,
    cells: Sequence[tuple[Any, ...]],
    command: str,
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    max_retries: int = 2,
    backend: str = "auto",
) -> tuple[list[dict[str, Any]], list[Any]]:
    """Run the cells of :func:`make_grid`; ``out_dir/sweep.jsonl`` gets each cell as it
    finishes (``resume`` keeps the finished ones), ``out_dir/sweep.md`` the summary.
    Returns (summary rows, per-cell results; a failed cell is a
    :class:`~vpf_gym.experiments.sweep.CellFailure`)."""
    os.makedirs(out_dir, exist_ok=True)
    results = run_cells(
        sweep_cell,
        cells,
        workers,
        desc="sweep",
        backend=backend,
        address=address,
        max_retries=max_retries,
        results_file=os.path.join(out_dir, "sweep.jsonl"),
        resume=resume,
        on_error="record",
    )
    rows = summarise(cells, results)
    with open(os.path.join(out_dir, "sweep.md"), "w", encoding="utf-8") as f:
        f.write(sweep_markdown(rows, command))
    return rows, results
