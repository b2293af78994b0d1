"""The paper's experiments (section 4, Tables 1-4) as rates over seeds.

Each *cell* is one agent (NC, SC, FC) at one speed with one stage-cost reference and
one seed, run with the inputs of :class:`vpf_gym.experiments.paper_setup.PaperSetup`. Per
(agent, speed, reference) the summary reports the completion rate with its Wilson 95 %
interval, the median time to loss, and the median and interquartile range of the
paper's metrics (Z_IAE, theta_IAE, v_TV, omega_TV), whole-run and over the first 60
samples (Table 3's cut). ``vpf-gym bench paper`` is the front end.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vpf_gym.config import PAPER_BOUNDS
from vpf_gym.experiments.paper_setup import REFERENCES, SPEEDS, VARIANTS, PaperSetup
from vpf_gym.experiments.sweep import run_cells, write_runs_csv
from vpf_gym.stats import median_iqr, wilson_interval

# The paper's Tables 1-3: (Z_IAE [m s], theta_IAE [rad s], v_TV [m/s], omega_TV [rad/s]).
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
PAPER_CUT = {0.05: None, 0.1: None, 0.2: 60}  # samples of each table (None: whole run)
# Table 4: FC over whole runs (0.2 m/s: 140 samples). Its 0.1 m/s row repeats Table
# 2's *SC* row, not FC's (a slip of the paper).
PAPER_TABLE4 = {
    0.05: (1.1146, 7.1702, 1.2820, 17.9080),
    0.1: (1.0228, 6.5784, 0.9650, 12.2760),
    0.2: (1.2492, 7.5438, 0.7960, 11.9040),
}
# Completed (None) or the time [s] at which the path was lost.
PAPER_LOSS: dict[float, dict[str, float | None]] = {
    0.05: {"NC": None, "SC": None, "FC": None},
    0.1: {"NC": None, "SC": None, "FC": None},
    0.2: {"NC": 14.0, "SC": 21.0, "FC": None},
}
METRICS = ("Z_IAE", "theta_IAE", "v_TV", "omega_TV")
TRACE_KEYS = ("time", "x", "y", "Z", "theta_r", "omega")  # kept per run for the figures


def paper_cell(
    variant: str,
    speed: float,
    reference: str,
    seed: int,
    setup: PaperSetup,
    configure: Callable[[Any, int], None] | None = None,
) -> dict[str, Any]:
    """Run one cell; returns its metrics, solver counts and a compact trace.

    ``configure(agent, seed)``: see :func:`vpf_gym.experiments.evaluation.run_cell`
    (``benchmarks/paper_sensitivity.py`` perturbs what the agents read with it)."""
    from vpf_gym.experiments.evaluation import run_cell
    from vpf_gym.experiments.platform import make_platform
    from vpf_gym.metrics import curvature_error, episode_metrics

    trace, agent = run_cell(
        variant.lower(),
        setup.env_kwargs(speed),
        seed,
        setup.agent_kwargs(variant, reference),
        make_platform(setup.platform),
        configure=configure,
    )
    m = episode_metrics(trace)
    c_rms, c_mean = curvature_error(trace)
    cut = {f"cut60_{k}": v for k, v in episode_metrics(trace, 60).items() if k in METRICS}
    solver = {f"solver_{k}": v for k, v in agent.controller.counters.as_dict().items()}
    delay = trace["compute_delay"] if "compute_delay" in trace else np.zeros(1)
    return {
        "agent": variant,
        "speed": float(speed),
        "reference": reference,
        "seed": int(seed),
        **m,
        **cut,
        **solver,
        # how much of the state bounds the run used: 1 = reached the nearer bound
        "limit_use": max(m["max_abs_Z"] / PAPER_BOUNDS[0], m["max_abs_theta"] / PAPER_BOUNDS[1]),
        "curvature_error_rms": c_rms,
        "curvature_error_mean": c_mean,
        "relaxation_share": solver["solver_relaxed"] / max(1, solver["solver_solves"]),
        "platform_time_median_ms": float(np.nanmedian(delay) * 1e3),
        "platform_time_max_ms": float(np.nanmax(delay) * 1e3),
        "trace": {k: trace[k].tolist() for k in TRACE_KEYS if k in trace},
    }


def summarise(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (agent, speed, reference): rates with intervals, medians with IQR."""
    keys = sorted(
        {(r["agent"], r["speed"], r["reference"]) for r in runs},
        key=lambda k: (REFERENCES.index(k[2]), k[1], VARIANTS.index(k[0])),
    )
    rows = []
    for agent, speed, ref in keys:
        rs = [r for r in runs if (r["agent"], r["speed"], r["reference"]) == (agent, speed, ref)]
        done = sum(bool(r["completed"]) for r in rs)
        losses = [r["time_to_loss"] for r in rs if not r["completed"]]
        row: dict[str, Any] = {
            "agent": agent,
            "speed": speed,
            "reference": ref,
            "seeds": sorted(r["seed"] for r in rs),
            "completion_rate": done / len(rs),
            "completion_ci": list(wilson_interval(done, len(rs))),
            "time_to_loss_median": median_iqr(losses)[0],
            "frames_dropped_median": median_iqr([r["frames_dropped"] for r in rs])[0],
            "violation_samples_median": median_iqr([r["violation_samples"] for r in rs])[0],
            "violating_runs": sum(r["violation_samples"] > 0 for r in rs),
            "relaxation_share_median": median_iqr([r["relaxation_share"] for r in rs])[0],
            "curvature_error_rms_median": median_iqr([r["curvature_error_rms"] for r in rs])[0],
            "limit_use_median": median_iqr([r["limit_use"] for r in rs])[0],
            "platform_time_median_ms": median_iqr([r["platform_time_median_ms"] for r in rs])[0],
            "solver_failure_share": float(
                np.sum([r["solver_failures"] for r in rs])
                / max(1.0, np.sum([r["solver_solves"] for r in rs]))
            ),
        }
        for prefix in ("", "cut60_"):
            for k in METRICS:
                med, (q25, q75) = median_iqr([r[prefix + k] for r in rs])
                row[f"{prefix}{k}_median"] = med
                row[f"{prefix}{k}_iqr"] = [q25, q75]
        for k in METRICS:  # the spread of the runs: coefficient of variation over seeds
            values = np.array([r[k] for r in rs], dtype=float)
            mean = float(np.mean(values))
            row[f"{k}_cv"] = float(np.std(values) / mean) if mean else math.nan
        rows.append(row)
    return rows


def run_paper(
    out_dir: str,
    seeds: Sequence[int] = tuple(range(20)),
    workers: int | None = None,
    speeds: Sequence[float] = SPEEDS,
    references: Sequence[str] = REFERENCES,
    setup: PaperSetup | None = None,
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Every cell of the paper experiment over ``seeds``; writes tables and figures.

    Writes into ``out_dir``: ``paper.json`` (the summary rows), ``paper_runs.csv`` (one
    row per run), ``paper.md`` (Tables 1-4 beside the paper's) and ``paper_v{speed}.png``
    (median run and interquartile band per agent). Returns the summary rows. The
    cells run through :func:`vpf_gym.experiments.sweep.run_cells` (Ray tasks on ``workers`` CPUs
    when Ray is installed, or on the Ray cluster at ``address``).
    """
    setup = setup or PaperSetup.fitted()
    cells = [
        (variant, float(v), ref, int(seed), setup)
        for ref in references
        for v in speeds
        for variant in VARIANTS
        for seed in seeds
    ]
    os.makedirs(out_dir, exist_ok=True)
    from vpf_gym.paths import paper_path

    figures = _FiguresAsReady(cells, references[0], paper_path(setup.curvature_scale), out_dir)
    runs = run_cells(
        paper_cell, cells, workers, desc="paper", address=address, on_result=figures.add
    )
    summary = summarise(runs)
    with open(os.path.join(out_dir, "paper.json"), "w", encoding="utf-8") as f:
        json.dump({"setup": setup.as_dict(), "rows": summary}, f, indent=1, default=_json)
    write_runs_csv(runs, os.path.join(out_dir, "paper_runs.csv"))
    with open(os.path.join(out_dir, "paper.md"), "w", encoding="utf-8") as f:
        f.write(paper_markdown(summary, setup, seeds))
    return summary


class _FiguresAsReady:
    """Writes ``paper_v{speed}.png`` (the first reference's runs) as soon as that speed's
    cells are all in: with workers, while the other cells still run, so the figures do
    not wait for the whole sweep. An ``on_result`` callback of :func:`run_cells`."""

    def __init__(self, cells: Sequence[tuple[Any, ...]], reference: str, path: Any, out_dir: str):
        self.reference, self.path, self.out_dir = reference, path, out_dir
        self.groups: dict[float, list[int]] = {}
        for i, (_, speed, ref, _, _) in enumerate(cells):
            if ref == reference:
                self.groups.setdefault(speed, []).append(i)
        self.missing = {v: set(indices) for v, indices in self.groups.items()}
        self.results: dict[int, dict[str, Any]] = {}

    def add(self, index: int, run: dict[str, Any]) -> None:
        for v, missing in self.missing.items():
            if index in missing:
                self.results[index] = run
                missing.discard(index)
                if not missing:
                    runs = [self.results[i] for i in self.groups[v]]
                    filename = os.path.join(self.out_dir, f"paper_v{v:g}.png")
                    plot_speed(runs, v, self.reference, self.path, filename)


def _json(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def format_rate(row: dict[str, Any]) -> str:
    """``0.95 [0.76, 0.99]``: the completion rate and its Wilson 95 % interval."""
    lo, hi = row["completion_ci"]
    return f"{row['completion_rate']:.2f} [{lo:.2f}, {hi:.2f}]"


def format_median(row: dict[str, Any], key: str) -> str:
    """``1.23 (1.10-1.31)``: the median and the interquartile range."""
    med, (q25, q75) = row[f"{key}_median"], row[f"{key}_iqr"]
    return "-" if not math.isfinite(med) else f"{med:.3g} ({q25:.3g}-{q75:.3g})"


def paper_markdown(
    summary: Sequence[dict[str, Any]], setup: PaperSetup, seeds: Sequence[int]
) -> str:
    """Tables 1-4 of the simulation beside the paper's."""
    seeds = list(seeds)
    seed_text = (
        f"{seeds[0]}..{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else seeds
    )
    out = [
        "# The paper's experiments (section 4) in simulation, over seeds",
        "",
        f"Command: `vpf-gym bench paper --seeds {len(seeds)}` (seeds {seed_text}). "
        "Inputs (`vpf_gym/experiments/paper_setup.py`, fitted values from "
        "`vpf_gym/paper_fit.json`): "
        f"`{json.dumps(setup.as_dict(), default=_json)}`.",
        "",
        "Each cell: completion rate over the seeds with its Wilson 95 % interval, the "
        "median time to loss of the runs that lost the path, and the median "
        "(interquartile range) of each metric over all seeds. IAE = time integral of |e| "
        "[m s, rad s]; TV = sum |u_k - u_(k-1)| of the measured v [m/s] and omega "
        "[rad/s]. `zero` is the paper's stage cost (theta_r -> 0, eq 21), `equilibrium` "
        "regulates theta_r to the curve's equilibrium -asin(H c). Agreement with the "
        "paper, criterion by criterion: `docs/paper_comparison.md`.",
        "",
    ]
    titles = {
        0.05: "Table 1 (v = 0.05 m/s, whole run)",
        0.1: "Table 2 (v = 0.1 m/s, whole run)",
        0.2: "Table 3 (v = 0.2 m/s, first 60 samples)",
    }
    speeds = sorted({r["speed"] for r in summary})
    for v in speeds:
        prefix = "cut60_" if PAPER_CUT.get(v) else ""
        out += [f"## {titles.get(v, f'v = {v:g} m/s')}", ""]
        out += [
            "| case | completed | lost after [s] | Z_IAE | theta_IAE | v_TV | omega_TV "
            "| frames dropped | platform ms |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in summary if r["speed"] == v):
            loss = r["time_to_loss_median"]
            out.append(
                f"| {r['agent']} (sim, {r['reference']}) | {format_rate(r)} | "
                f"{'-' if not math.isfinite(loss) else f'{loss:.1f}'} | "
                + " | ".join(format_median(r, prefix + k) for k in METRICS)
                + f" | {r['frames_dropped_median']:.0f} | {r['platform_time_median_ms']:.0f} |"
            )
        for variant, vals in PAPER_TABLES.get(v, {}).items():
            loss = PAPER_LOSS[v][variant]
            out.append(
                f"| {variant} (paper) | {'yes' if loss is None else 'no'} | "
                f"{'-' if loss is None else f'~{loss:g}'} | "
                + " | ".join(f"{x:.4g}" for x in vals)
                + " | | |"
            )
        out.append("")
    out += ["## Table 4 (FC, whole runs)", ""]
    out += [
        "| v [m/s] | case | completed | Z_IAE | theta_IAE | v_TV | omega_TV |",
        "|---|---|---|---|---|---|---|",
    ]
    for v in speeds:
        for r in (r for r in summary if r["speed"] == v and r["agent"] == "FC"):
            out.append(
                f"| {v:g} | sim, {r['reference']} | {format_rate(r)} | "
                + " | ".join(format_median(r, k) for k in METRICS)
                + " |"
            )
        if v in PAPER_TABLE4:
            out.append(
                f"| {v:g} | paper | yes | " + " | ".join(f"{x:.4g}" for x in PAPER_TABLE4[v]) + " |"
            )
    return "\n".join(out) + "\n"


def median_run(runs: Sequence[dict[str, Any]], key: str = "Z_IAE") -> dict[str, Any]:
    """The run whose ``key`` is the median (the lower middle one for an even count)."""
    ordered = sorted(runs, key=lambda r: (r[key], r["seed"]))
    return ordered[(len(ordered) - 1) // 2]


def coinciding_seeds(
    runs: Sequence[dict[str, Any]], v: float, ref: str, a: str, b: str
) -> list[int]:
    """The seeds in which agents ``a`` and ``b`` ran identically at speed ``v`` [m/s] with
    reference ``ref``: the same Z, theta_r and omega at every step (FC equals NC wherever
    its relaxation stays inactive), compared on every column the figures plot."""
    by_seed = {
        (r["agent"], r["seed"]): r["trace"]
        for r in runs
        if r["speed"] == v and r["reference"] == ref and r["agent"] in (a, b)
    }
    same = []
    for (agent, seed), tr in by_seed.items():
        other = by_seed.get((b, seed))
        if agent != a or other is None or len(other["time"]) != len(tr["time"]):
            continue
        if all(np.array_equal(np.asarray(tr[k]), np.asarray(other[k])) for k in TRACE_KEYS):
            same.append(seed)
    return sorted(same)


def _coincide_note(same: list[int], seeds: int) -> str:
    if not same:
        return ""
    if len(same) == seeds:
        return "\n(identical to NC in every seed: FC's relaxation never changed a command)"
    return f"\n(identical to NC in {len(same)} of {seeds} seeds)"


def plot_speed(
    runs: Sequence[dict[str, Any]], v: float, ref: str, path: Any, filename: str
) -> None:
    """Write the PNG of :func:`speed_figure` (same arguments) to ``filename``."""
    speed_figure(runs, v, ref, path).savefig(filename, dpi=100)


def speed_figure(runs: Sequence[dict[str, Any]], v: float, ref: str, path: Any) -> Any:
    """Per agent: the median run's trajectory, and Z, theta_r, omega with a q25-q75 band;
    a matplotlib ``Figure`` outside pyplot (nothing to close). Where NC's and FC's runs
    are identical (:func:`coinciding_seeds`) the legend says so."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 8), layout="constrained")
    axes = fig.subplot_mosaic([["xy", "xy", "xy"], ["Z", "theta", "omega"]], height_ratios=(1.2, 1))
    axes["xy"].plot(path.xy[:, 0], path.xy[:, 1], "k-", lw=4, alpha=0.3, label="path")
    same = coinciding_seeds(runs, v, ref, "NC", "FC")
    colors = {"NC": "tab:blue", "SC": "tab:orange", "FC": "tab:green"}
    # NC and FC coincide wherever no constraint is active: NC dashed, on top.
    styles = {"NC": "--", "SC": "-", "FC": "-"}
    order = {"NC": 3, "SC": 2, "FC": 1}
    for variant in VARIANTS:
        rs = [
            r for r in runs if r["agent"] == variant and r["speed"] == v and r["reference"] == ref
        ]
        if not rs:
            continue
        color = colors[variant]
        done = sum(bool(r["completed"]) for r in rs)
        med = median_run(rs)
        tr = med["trace"]
        axes["xy"].plot(
            tr["x"],
            tr["y"],
            styles[variant],
            color=color,
            lw=1.2,
            zorder=order[variant],
            label=f"{variant}: robot (P) in the median run; completed {done} of {len(rs)}"
            + (_coincide_note(same, len(rs)) if variant == "FC" else ""),
        )
        t_end = max(r["trace"]["time"][-1] for r in rs)
        grid = np.arange(0.0, t_end + 1e-9, 0.2)
        for key, ax_key in (("Z", "Z"), ("theta_r", "theta"), ("omega", "omega")):
            # Each run on a common time grid; a run that ended leaves the band.
            stack = np.full((len(rs), grid.size), np.nan)
            for i, r in enumerate(rs):
                t = np.asarray(r["trace"]["time"])
                y = np.asarray(r["trace"][key])
                inside = grid <= t[-1]
                stack[i, inside] = np.interp(grid[inside], t, y)
            with np.errstate(all="ignore"):
                q25, q75 = np.nanpercentile(stack, [25, 75], axis=0)
            axes[ax_key].fill_between(grid, q25, q75, color=color, alpha=0.25, lw=0)
            axes[ax_key].plot(
                tr["time"],
                tr[key],
                styles[variant],
                color=color,
                lw=1.0,
                zorder=order[variant],
                label=f"{variant} median run" + (" (= NC)" if variant == "FC" and same else ""),
            )
    axes["xy"].set_aspect("equal", adjustable="datalim")
    axes["xy"].set_xlabel("x [m]")
    axes["xy"].set_ylabel("y [m]")
    axes["xy"].legend(loc="best", fontsize=8)
    ref_text = "paper's cost (theta_r -> 0)" if ref == "zero" else "theta_r -> curve equilibrium"
    fig.suptitle(
        f"paper path, v = {v:g} m/s, {ref_text}\n"
        "bands: 25-75 % of the seeds at each time; Z and theta_r are measured at the horizon "
        "line, H ahead of P; NC dashed on top where NC and FC coincide"
    )
    for key, bound, label in (
        ("Z", 0.05, "Z [m]"),
        ("theta", 0.3, r"$\theta_r$ [rad]"),
        ("omega", None, r"measured $\omega$ [rad/s]"),
    ):
        if bound:
            axes[key].axhline(bound, ls=":", color="k", lw=0.8, label="NC/SC bound")
            axes[key].axhline(-bound, ls=":", color="k", lw=0.8)
        axes[key].set_ylabel(label)
        axes[key].set_xlabel("simulated time [s]")
    axes["Z"].legend(loc="upper left", fontsize=8)
    return fig
