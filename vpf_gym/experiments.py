"""The benchmark harness: the paper's experiments, the latency sweep, agent evaluation.

Every function runs seeded episodes through :func:`vpf_gym.evaluation.run_episode`,
computes :func:`vpf_gym.metrics.episode_metrics` and writes Markdown, CSV and JSON
(and figures) to an output folder. ``benchmarks/paper.py``, ``benchmarks/latency.py``
and ``benchmarks/evaluate.py`` and the ``vpf-gym bench`` / ``vpf-gym evaluate``
commands are thin front ends to these functions.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.envs.wrappers import ComputeLatency
from vpf_gym.evaluation import make_agent, run_episode
from vpf_gym.metrics import Trace, episode_metrics
from vpf_gym.plotting import format_table

# The paper's Tables 1-3: (Z_IAE [m], theta_IAE [rad], v_TV [m/s], omega_TV [rad/s]).
# Table 1: v = 0.05 m/s, 550 samples; Table 2: 0.1 m/s, 275 samples; Table 3: 0.2 m/s,
# the first 60 samples (NC lost the path after ~14 s, SC after ~21 s, FC completed).
PAPER_TABLES: dict[float, dict[str, tuple[float, float, float, float]]] = {
    0.05: {
        "NC": (1.1126, 7.2840, 1.1400, 17.7760),
        "SC": (1.1828, 7.5952, 1.3390, 20.1809),
        "FC": (1.1146, 7.1702, 1.2820, 17.9080),
    },
    0.1: {
        "NC": (1.0124, 6.4820, 0.8170, 15.8300),
        "SC": (1.0228, 6.5784, 0.9650, 12.2760),
        "FC": (1.1088, 7.1316, 0.9190, 13.2920),
    },
    0.2: {
        "NC": (0.4698, 2.6262, 0.5730, 11.8430),
        "SC": (0.4196, 2.3476, 0.5290, 11.3650),
        "FC": (0.3106, 1.7324, 0.4160, 3.0770),
    },
}
PAPER_SAMPLES = {0.05: None, 0.1: None, 0.2: 60}
# Table 4: FC over whole runs. Its 0.1 m/s row repeats Table 2's *SC* row, not FC's.
PAPER_TABLE4 = {
    0.05: (1.1146, 7.1702, 1.2820, 17.9080),
    0.1: (1.0228, 6.5784, 0.9650, 12.2760),
    0.2: (1.2492, 7.5438, 0.7960, 11.9040),
}
PAPER_OUTCOME = {
    0.05: {"NC": "completed", "SC": "completed", "FC": "completed"},
    0.1: {"NC": "completed", "SC": "completed", "FC": "completed"},
    0.2: {"NC": "lost at ~14 s", "SC": "lost at ~21 s", "FC": "completed"},
}
METRIC_COLUMNS = ["Z_IAE", "theta_IAE", "v_TV", "omega_TV"]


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


def episode(
    agent_name: str,
    speed: float,
    seed: int = 0,
    obs: str = "rgb",
    path: Any = "paper",
    latency: float | None = None,
    max_steps: int | None = None,
    agent_kwargs: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> tuple[Trace, Any, gym.Env]:
    """One seeded episode of a named agent; ``latency`` [s] adds a fixed compute delay."""
    env = gym.make(
        "VisualPathFollow-v0", speed=speed, path=path, obs_type=obs, **(env_kwargs or {})
    )
    agent = make_agent(agent_name, env, **(agent_kwargs or {}))
    if latency:
        env = ComputeLatency(env, fixed=latency)
    trace = run_episode(env, agent, seed=seed, max_steps=max_steps)
    return trace, agent, env


# ---------------------------------------------------------------------------- paper
def run_paper(
    out_dir: str,
    obs: str = "rgb",
    seed: int = 0,
    speeds: Sequence[float] = (0.05, 0.1, 0.2),
    references: Sequence[str] = ("zero", "equilibrium"),
) -> list[dict[str, Any]]:
    """NC, SC and FC on the ``paper`` path at each speed with each stage-cost reference.

    Writes ``paper.md`` (Tables 1-4 side by side with the paper's numbers), ``paper.csv``
    / ``paper.json`` and figures ``paper_v{speed}.png`` (path, trajectories, states with
    bounds, omega, compute time, like Figs 6-10) and ``paper_internals_v0.2.png``
    (J_min and u, like Fig 11) into ``out_dir``.
    """
    os.makedirs(out_dir, exist_ok=True)
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, float, str], Trace] = {}
    path = None
    jobs = [
        (ref, v, variant) for ref in references for v in speeds for variant in ("NC", "SC", "FC")
    ]
    for ref, v, variant in _progress(jobs, "paper"):
        trace, agent, env = episode(variant.lower(), v, seed, obs, agent_kwargs={"reference": ref})
        path = env.unwrapped.path
        traces[(variant, v, ref)] = trace
        full = episode_metrics(trace)
        row = {
            "agent": variant,
            "speed": v,
            "reference": ref,
            "seed": seed,
            "obs": obs,
            **full,
            **{
                f"cut60_{k}": val
                for k, val in episode_metrics(trace, 60).items()
                if k in METRIC_COLUMNS
            },
            **{f"solver_{k}": val for k, val in agent.controller.counters.as_dict().items()},
        }
        rows.append(row)
    _write_rows(rows, os.path.join(out_dir, "paper"))
    for v in speeds:
        _plot_paper_speed(
            traces, v, references[0], path, os.path.join(out_dir, f"paper_v{v:g}.png")
        )
    if 0.2 in speeds:
        _plot_internals(
            traces, 0.2, references[0], os.path.join(out_dir, "paper_internals_v0.2.png")
        )
    with open(os.path.join(out_dir, "paper.md"), "w", encoding="utf-8") as f:
        f.write(_paper_markdown(rows, obs, seed, speeds, references))
    return rows


def _paper_markdown(
    rows: list[dict[str, Any]],
    obs: str,
    seed: int,
    speeds: Sequence[float],
    references: Sequence[str],
) -> str:
    out = [
        "# The paper's experiments (section 4) in simulation",
        "",
        f"Command: `vpf-gym bench paper --obs {obs} --seed {seed}` "
        f"(equivalently `python benchmarks/paper.py --obs {obs} --seed {seed}`).",
        "NC, SC, FC on the `paper` path, Ts = 0.2 s, Tp = Tc = 3, Q = diag(10, 1), R = 0.2, "
        "|u| <= 0.2 rad/s, |Z| <= 0.05 m, |theta_r| <= 0.3 rad; SC: P = diag(100, 100), "
        f"alpha = 2. Observations: `{obs}` (features from the camera image through the "
        "vision module for `rgb`). IAE = time integral of |e| (sum |e_k| Ts); TV = sum "
        "|u_k - u_(k-1)| of the measured v and omega. `reference=zero` is the paper's stage "
        "cost (theta_r -> 0, eq 21); `equilibrium` regulates theta_r to the curve's "
        "equilibrium -asin(H c). Where and why these numbers differ from the paper's: "
        "`docs/paper_comparison.md`.",
        "",
    ]
    names = {
        0.05: "Table 1 (v = 0.05 m/s)",
        0.1: "Table 2 (v = 0.1 m/s)",
        0.2: "Table 3 (v = 0.2 m/s, first 60 samples)",
    }
    for v in speeds:
        cut = PAPER_SAMPLES.get(v)
        out += [f"## {names.get(v, f'v = {v} m/s')}", ""]
        table = []
        for ref in references:
            for r in (r for r in rows if r["speed"] == v and r["reference"] == ref):
                vals = {k: r[f"cut60_{k}"] if cut else r[k] for k in METRIC_COLUMNS}
                outcome = "completed" if r["completed"] else f"lost at {r['time_to_loss']:.1f} s"
                table.append(
                    {
                        "case": f"{r['agent']} (sim, {ref})",
                        **vals,
                        "outcome": outcome,
                        "steps": int(r["steps"]),
                        "max_abs_Z": r["max_abs_Z"],
                        "Z_viol": int(r["Z_violations"]),
                        "theta_viol": int(r["theta_violations"]),
                        "compute_ms": r.get("compute_median_ms", math.nan),
                    }
                )
        for variant, vals in PAPER_TABLES.get(v, {}).items():
            table.append(
                {
                    "case": f"{variant} (paper)",
                    **dict(zip(METRIC_COLUMNS, vals, strict=True)),
                    "outcome": PAPER_OUTCOME[v][variant],
                }
            )
        out += [
            format_table(
                table,
                [
                    "case",
                    *METRIC_COLUMNS,
                    "outcome",
                    "steps",
                    "max_abs_Z",
                    "Z_viol",
                    "theta_viol",
                    "compute_ms",
                ],
            ),
            "",
        ]
    out += ["## Table 4 (FC, whole runs)", ""]
    table = []
    for v in speeds:
        for ref in references:
            for r in (
                r for r in rows if r["speed"] == v and r["reference"] == ref and r["agent"] == "FC"
            ):
                table.append(
                    {
                        "v [m/s]": v,
                        "case": f"sim, {ref}",
                        **{k: r[k] for k in METRIC_COLUMNS},
                        "steps": int(r["steps"]),
                    }
                )
        if v in PAPER_TABLE4:
            table.append(
                {
                    "v [m/s]": v,
                    "case": "paper",
                    **dict(zip(METRIC_COLUMNS, PAPER_TABLE4[v], strict=True)),
                }
            )
    out += [format_table(table, ["v [m/s]", "case", *METRIC_COLUMNS, "steps"]), ""]
    return "\n".join(out) + "\n"


def _plot_paper_speed(traces, v: float, ref: str, path, filename: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplot_mosaic(
        [["xy", "xy", "xy"], ["Z", "theta", "omega"]],
        figsize=(14, 8),
        constrained_layout=True,
        height_ratios=(1.2, 1),
    )
    axes["xy"].plot(path.xy[:, 0], path.xy[:, 1], "k-", lw=4, alpha=0.4, label="path")
    for variant, color in (("NC", "tab:blue"), ("SC", "tab:orange"), ("FC", "tab:green")):
        tr = traces.get((variant, v, ref))
        if tr is None:
            continue
        outcome = "completed" if tr.success else "lost"
        axes["xy"].plot(tr["x"], tr["y"], color=color, lw=1.2, label=f"{variant} ({outcome})")
        axes["Z"].plot(tr["time"], tr["Z"], color=color, label=variant)
        axes["theta"].plot(tr["time"], tr["theta_r"], color=color, label=variant)
        axes["omega"].plot(tr["time"], tr["omega"], color=color, label=variant)
    axes["xy"].set_aspect("equal", adjustable="datalim")
    axes["xy"].legend()
    axes["xy"].set_title(f"paper path, v = {v} m/s, stage cost reference '{ref}'")
    for key, bound, label in (
        ("Z", 0.05, "Z [m]"),
        ("theta", 0.3, r"$\theta_r$ [rad]"),
        ("omega", None, r"$\omega$ [rad/s]"),
    ):
        if bound:
            axes[key].axhline(bound, ls=":", color="k")
            axes[key].axhline(-bound, ls=":", color="k")
        axes[key].set_ylabel(label)
        axes[key].set_xlabel("time [s]")
    axes["Z"].legend()
    fig.savefig(filename, dpi=100)
    plt.close(fig)


def _plot_internals(traces, v: float, ref: str, filename: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    for variant, color in (("NC", "tab:blue"), ("SC", "tab:orange"), ("FC", "tab:green")):
        tr = traces.get((variant, v, ref))
        if tr is None:
            continue
        axes[0].semilogy(tr["time"], tr["cost"], color=color, label=variant)
        axes[1].plot(tr["time"], tr["u"], color=color, label=variant)
        axes[2].semilogy(
            tr["time"][1:], 1e3 * tr["compute_time"][1:], ".", ms=2, color=color, label=variant
        )
    axes[0].set_ylabel(r"$J_{min}$")
    axes[1].set_ylabel(r"optimal $u = \dot\theta_r$ [rad/s]")
    axes[2].set_ylabel("compute time per frame [ms]")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.legend()
    fig.suptitle(f"optimisation internals at v = {v} m/s (cf. paper Figs 11-12)")
    fig.savefig(filename, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------- latency
def run_latency(
    out_dir: str,
    agents: Sequence[str] = ("nc", "sc", "fc", "pid", "pure_pursuit"),
    speeds: Sequence[float] = (0.05, 0.1, 0.2),
    delays: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8),
    obs: str = "rgb",
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Completion and IAE of each agent against a fixed compute delay [s] and speed.

    Writes ``latency.md`` (the full table and, per agent and speed, the largest delay
    with which the path is still completed), ``latency.csv/json`` and ``latency.png``.
    """
    os.makedirs(out_dir, exist_ok=True)
    rows = []
    jobs = [(a, v, d) for a in agents for v in speeds for d in delays]
    for name, v, delay in _progress(jobs, "latency"):
        trace, _, _ = episode(name, v, seed, obs, latency=delay)
        m = episode_metrics(trace)
        rows.append({"agent": name, "speed": v, "delay": delay, "seed": seed, "obs": obs, **m})
    _write_rows(rows, os.path.join(out_dir, "latency"))
    tolerated = []
    for name in agents:
        entry: dict[str, Any] = {"agent": name}
        for v in speeds:
            ok = [
                r["delay"]
                for r in rows
                if r["agent"] == name and r["speed"] == v and r["completed"]
            ]
            # The tolerated latency is the largest delay below the first failure.
            failures = [
                r["delay"]
                for r in rows
                if r["agent"] == name and r["speed"] == v and not r["completed"]
            ]
            first_fail = min(failures) if failures else math.inf
            good = [d for d in ok if d < first_fail]
            entry[f"v={v:g}"] = f"{max(good):g} s" if good else "none"
        tolerated.append(entry)
    table = [
        {
            "agent": r["agent"],
            "v": r["speed"],
            "delay [s]": r["delay"],
            "completed": int(r["completed"]),
            "progress": r["progress"],
            "Z_IAE": r["Z_IAE"],
            "theta_IAE": r["theta_IAE"],
            "omega_TV": r["omega_TV"],
            "time_to_loss": r["time_to_loss"],
        }
        for r in rows
    ]
    text = [
        "# Compute latency: how late may the action be?",
        "",
        f"Command: `vpf-gym bench latency --obs {obs} --seed {seed}` (equivalently "
        f"`python benchmarks/latency.py --obs {obs} --seed {seed}`).",
        "Each action takes effect `delay` seconds after its frame (ComputeLatency, fixed "
        "delay); delays >= Ts = 0.2 s drop floor(delay / Ts) camera frames per action. "
        "`paper` path.",
        "",
        "## Largest delay each controller tolerates (completes the path)",
        "",
        format_table(tolerated, ["agent", *[f"v={v:g}" for v in speeds]]),
        "",
        "## All runs",
        "",
        format_table(table, list(table[0])),
        "",
    ]
    with open(os.path.join(out_dir, "latency.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    _plot_latency(rows, agents, speeds, os.path.join(out_dir, "latency.png"))
    return rows


def _plot_latency(rows, agents, speeds, filename: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(speeds), figsize=(5 * len(speeds), 4), sharey=True, constrained_layout=True
    )
    for ax, v in zip(np.atleast_1d(axes), speeds, strict=True):
        for name in agents:
            rs = sorted(
                (r for r in rows if r["agent"] == name and r["speed"] == v),
                key=lambda r: r["delay"],
            )
            ax.plot([r["delay"] for r in rs], [r["progress"] for r in rs], "o-", label=name)
        ax.set_title(f"v = {v} m/s")
        ax.set_xlabel("compute delay [s]")
        ax.axvline(0.2, ls=":", color="k")
    np.atleast_1d(axes)[0].set_ylabel("path progress before loss (1 = completed)")
    np.atleast_1d(axes)[0].legend()
    fig.savefig(filename, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------- evaluate
def run_evaluation(
    agents: Sequence[str],
    out_dir: str,
    speeds: Sequence[float] = (0.1,),
    paths: Sequence[str] = ("paper",),
    seeds: Sequence[int] = (0,),
    obs: str = "rgb",
    stem: str = "evaluation",
) -> list[dict[str, Any]]:
    """Every agent on every (path, speed, seed); one row each, plus per-agent means.

    Agents are names for :func:`vpf_gym.evaluation.make_agent` (``fc``, ``pid``, ...,
    or ``ppo:models/x.zip`` for a Stable-Baselines3 model). Writes
    ``{stem}.md/.csv/.json`` into ``out_dir``.
    """
    os.makedirs(out_dir, exist_ok=True)
    rows = []
    jobs = [(a, p, v, s) for a in agents for p in paths for v in speeds for s in seeds]
    for name, path, v, seed in _progress(jobs, "evaluate"):
        trace, _, _ = episode(name, v, seed, obs, path=path)
        rows.append(
            {
                "agent": name,
                "path": path,
                "speed": v,
                "seed": seed,
                "obs": obs,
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
        f"Paths {list(paths)}, speeds {list(speeds)}, seeds {list(seeds)}, obs `{obs}`.",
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
