"""Write docs/paper_comparison.md from the benchmark results: every number from a file.

Reads benchmarks/results/paper.json (`vpf-gym bench paper`), paper_runs.csv, fit.json
(`benchmarks/fit_paper.py`) and, when present, ablation.json (`benchmarks/paper_ablation.py`)
and sensitivity.json (`benchmarks/paper_sensitivity.py`),
checks each of the paper's findings against a stated criterion and writes the
comparison. Nothing in the document is typed by hand except the fixed text of this
template.

Usage:
  python benchmarks/paper_comparison.py [--results benchmarks/results]
                                       [--out docs/paper_comparison.md]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
from typing import Any

import numpy as np
from fit_paper import identification  # benchmarks/fit_paper.py, beside this script
from paper_ablation import admitted_per_iteration

from vpf_gym.experiments.paper import (
    PAPER_LOSS,
    PAPER_TABLE4,
    PAPER_TABLES,
    format_rate,
)

HERE = os.path.dirname(__file__)
METRICS = ("Z_IAE", "theta_IAE", "v_TV", "omega_TV")
TOLERANCE = {"Z_IAE": 1.5, "theta_IAE": 1.5, "v_TV": 2.0, "omega_TV": 2.0}  # allowed ratio


def _row(rows: list[dict[str, Any]], agent: str, speed: float, ref: str = "zero") -> dict[str, Any]:
    return next(r for r in rows if (r["agent"], r["speed"], r["reference"]) == (agent, speed, ref))


def _verdict(ok: bool) -> str:
    return "**agrees**" if ok else "**disagrees**"


def pattern_section(rows: list[dict[str, Any]]) -> tuple[list[str], list[bool]]:
    """The completion pattern, per speed and agent, with the paper's stage cost."""
    out = [
        "| v [m/s] | agent | paper | simulation: completed [95 % interval] | lost after "
        "(median) [s] | criterion | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    oks = []
    for v in (0.05, 0.1, 0.2):
        for agent in ("NC", "SC", "FC"):
            r = _row(rows, agent, v)
            loss = PAPER_LOSS[v][agent]
            ttl = r["time_to_loss_median"]
            if loss is None:
                need = 0.95 if v == 0.2 else 0.9
                ok = r["completion_rate"] >= need
                criterion = f"rate >= {need}"
            else:
                ok = (
                    r["completion_rate"] <= 0.2
                    and math.isfinite(ttl)
                    and loss / 2 <= ttl <= 2 * loss
                )
                criterion = f"rate <= 0.2 and loss within 2x of {loss:g} s"
            oks.append(ok)
            paper = "completed" if loss is None else f"lost at ~{loss:g} s"
            ttl_text = "-" if not math.isfinite(ttl) else f"{ttl:.1f}"
            out.append(
                f"| {v:g} | {agent} | {paper} | {format_rate(r)} | {ttl_text} | {criterion} | "
                f"{_verdict(ok)} |"
            )
    return out, oks


def magnitude_section(rows: list[dict[str, Any]]) -> tuple[list[str], list[bool]]:
    """Medians against the paper's numbers: every row of Tables 1-3 (Table 3's over the
    first 60 samples, before the paper's NC and SC lost the path) and Table 4's 0.2 m/s."""
    out = [
        "| table | agent | "
        + " | ".join(f"{k} sim / paper (ratio)" for k in METRICS)
        + " | verdict |",
        "|---|---|" + "---|" * len(METRICS) + "---|",
    ]
    oks = []
    cases = [("Table 1", 0.05, a, "", PAPER_TABLES[0.05][a]) for a in ("NC", "SC", "FC")]
    cases += [("Table 2", 0.1, a, "", PAPER_TABLES[0.1][a]) for a in ("NC", "SC", "FC")]
    cases += [
        ("Table 3 (60 samples)", 0.2, a, "cut60_", PAPER_TABLES[0.2][a]) for a in ("NC", "SC", "FC")
    ]
    cases += [("Table 4 (whole run)", 0.2, "FC", "", PAPER_TABLE4[0.2])]
    for table, v, agent, prefix, paper in cases:
        r = _row(rows, agent, v)
        cells, ok = [], True
        for k, p in zip(METRICS, paper, strict=True):
            sim = r[f"{prefix}{k}_median"]
            ratio = sim / p
            good = 1 / TOLERANCE[k] <= ratio <= TOLERANCE[k]
            ok = ok and good
            cells.append(f"{sim:.3g} / {p:.4g} ({ratio:.2f}{'' if good else ' ✗'})")
        oks.append(ok)
        out.append(f"| {table} | {agent} | " + " | ".join(cells) + f" | {_verdict(ok)} |")
    return out, oks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", default=os.path.join(HERE, "results"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "docs", "paper_comparison.md"))
    args = parser.parse_args()
    with open(os.path.join(args.results, "paper.json"), encoding="utf-8") as f:
        paper = json.load(f)
    with open(os.path.join(args.results, "fit.json"), encoding="utf-8") as f:
        fit = json.load(f)
    ablation = None
    path = os.path.join(args.results, "ablation.json")
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            ablation = json.load(f)
    sensitivity = None
    path = os.path.join(args.results, "sensitivity.json")
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            sensitivity = json.load(f)
    rows = paper["rows"]
    seeds = rows[0]["seeds"]
    pattern, pattern_ok = pattern_section(rows)
    magnitude, magnitude_ok = magnitude_section(rows)
    runs = read_runs(os.path.join(args.results, "paper_runs.csv"))
    claims, claims_ok = claims_section(rows, runs)
    best = fit["best"]["values"]

    def label(name: str) -> str:
        return identification(fit, name, fit["min_gain"])

    text = [
        "# Simulation against the paper: where it agrees, where it does not, and why",
        "",
        "Generated by `python benchmarks/paper_comparison.py` from "
        "`benchmarks/results/paper.json` (`vpf-gym bench paper --seeds "
        f"{len(seeds)}`, seeds {seeds[0]}..{seeds[-1]}), `fit.json` "
        "(`python benchmarks/fit_paper.py`)"
        + (", `ablation.json` (`python benchmarks/paper_ablation.py`)" if ablation else "")
        + (", `sensitivity.json` (`python benchmarks/paper_sensitivity.py`)" if sensitivity else "")
        + ". Do not edit by hand: rerun the scripts.",
        "",
        "## The inputs and the evidence for each",
        "",
        "| input | value | the paper's evidence |",
        "|---|---|---|",
        "| camera pose | x_c = y_c = 0.05 m, z_c = 0.2 m, tilt pi/4 | \"The webcam's offset "
        "pose (relative to {R}) was x_c = 0.05 m; y_c = 0.05 m; z_c = 0.2 m; theta_c = pi/4 "
        'rad" (section 4) |',
        '| view window | abs(Z) <= 0.1 m, abs(theta_r) <= 0.8 rad | "The visual system was '
        "calibrated considering the following limiting values to state errors (limits of "
        "camera's field of view): Z = +-0.1 m; Theta_r = +-0.8 rad\" (section 4) |",
        f"| path | 5.5 m, shape of `vpf_gym.paths`, curvature scale {best['curvature_scale']} "
        f"({label('curvature_scale')}), laid by hand anew per seed | "
        '"550 samples" at 0.05 m/s and Ts = 0.2 s (Table 1); "variable '
        'curvature" (section 4); NC satisfied its constraints at 0.05 m/s (section 4.1), '
        "so abs(c) <= sin(0.3)/H; the tape laid by hand: set by hand (docs/paper.md) |",
        f"| encoders | 1 degree tacho counts, speed over {best['speed_window']} inner-loop "
        f"ticks ({label('speed_window')}) | v_TV of 0.8-1.3 m/s at a constant commanded v "
        "(Tables 1-4): measured, noisy signals; the EV3's tacho resolution is 1 degree |",
        f"| vision noise | pixel noise std {best['image_noise']} grey levels "
        f"({label('image_noise')}) on top of the webcam's | "
        '"peaks in processing time that are related to the low accuracy of curvature data '
        'processed on line" (section 4.1) |',
        f"| computer | `paper_pc`: {best['per_iteration'] * 1e3:g} ms per SQP iteration "
        f'({label("per_iteration")}), a failed solve runs to the iteration limit | "not '
        "allowing the calculation of control actions by only Ts, not capturing new reference "
        'images" (section 4.4), Figs 11-12 |',
        "| webcam and runs | exposure, lag, rolling shutter, noise, lens, mount, mast; per "
        "seed the mount, the lighting, the tape and the floor (set by hand, docs/paper.md) "
        '| a "Microsoft LifeCam HD-3000" on a "Lego Mindstorms EV3" (section 4); "a '
        'perturbation on robot structure tends to be amplified in the images" (section 5) |',
        '| NC/SC when infeasible | input held at the bound of U | "the feasibility will be '
        'lost holding the control actions to the limits specified in U causing instability" '
        "(section 3.2) |",
        "",
        "The four unknowns were fitted to Tables 1 and 2 (0.05 and 0.1 m/s) and the paper's "
        "observations at those speeds, and each is labelled by how they pin it; the 0.2 m/s "
        "results below are predictions. The fit, "
        "its objective and how flat it is along each unknown: `benchmarks/results/fit.md`.",
        "",
        f"## The pattern: {sum(pattern_ok)} of {len(pattern_ok)} outcomes agree",
        "",
        "With the paper's stage cost (theta_r -> 0, eq 21), over the seeds. Criterion: at "
        "0.05 and 0.1 m/s each controller completes with rate >= 0.9; at 0.2 m/s FC "
        "completes with rate >= 0.95 while NC and SC lose the path (rate <= 0.2) within a "
        "factor of 2 of the paper's time of loss.",
        "",
        *pattern,
        "",
        f"## Magnitudes: {sum(magnitude_ok)} of {len(magnitude_ok)} rows agree",
        "",
        "Medians over the seeds against the paper's numbers, for every row of Tables 1-3 "
        "(Table 3: the first 60 samples, before the paper's NC and SC lost the path) and "
        "Table 4's 0.2 m/s row. Criterion: Z_IAE and theta_IAE within 1.5x, v_TV and "
        "omega_TV within 2x (✗ marks a ratio outside).",
        "",
        *magnitude,
        "",
        f"## Beyond completion: {sum(claims_ok)} of {len(claims_ok)} claims agree",
        "",
        "Generated criteria for what the paper says about feasibility, constraints and "
        "speed (sections 4.3-4.4), on the same runs.",
        "",
        *claims,
        "",
        *fidelity_section(rows, runs),
    ]
    if ablation:
        text += ablation_section(ablation)
    if sensitivity:
        text += sensitivity_section(sensitivity)
    if ablation:
        text += why_section(rows, ablation, fit)
    text += [
        "## Slips of the paper",
        "",
        "* Table 4's 0.1 m/s row repeats Table 2's SC row, not FC's.",
        "* Eqs 12-14 carry sign slips: from eqs 9-10 the equilibrium is sin(theta_r) = -H c "
        "and omega = c v / (cos theta_r - c Z) (`vpf_gym/mpc_agents/model.py`).",
        "* The paper labels IAE in [m] and [rad]; it is a time integral (m s, rad s), and "
        "only that reading gives plausible errors (Table 1: 1.11 m s / 110 s = a mean "
        "abs(Z) of 1 cm).",
        "",
    ]
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print(f"wrote {args.out}")


def _variant(ablation: dict[str, Any], label: str, speed: float, agent: str) -> dict[str, Any]:
    for variant in ablation["variants"]:
        if variant["label"].startswith(label) and variant["speed"] == speed:
            return next(r for r in variant["rows"] if r["agent"] == agent)
    raise KeyError(f"no ablation variant {label!r} at {speed} m/s")


def why_section(
    rows: list[dict[str, Any]], ablation: dict[str, Any], fit: dict[str, Any]
) -> list[str]:
    """The remaining disagreements, each with the numbers of the experiment behind it.

    Each item's claim is chosen from the numbers (an item whose outcome agrees with the
    paper says so), so the text cannot outlive the results it describes."""
    fc05, fc2 = _row(rows, "FC", 0.05), _row(rows, "FC", 0.2)
    sim_scale = fc2["Z_IAE_median"] / fc05["Z_IAE_median"]
    paper_scale = PAPER_TABLE4[0.2][0] / PAPER_TABLE4[0.05][0]
    nc2, sc2 = _row(rows, "NC", 0.2), _row(rows, "SC", 0.2)
    slow = next(v for v in ablation["variants"] if v["label"].startswith("slowest computer"))
    slow_label = slow["label"].split(", v =")[0]
    fastest = admitted_per_iteration(fit)[0]
    slow_sc2 = _variant(ablation, slow_label, 0.2, "SC")
    slow_sc05 = _variant(ablation, slow_label, 0.05, "SC")
    late_fc2 = _variant(ablation, "every frame 0.19 s late", 0.2, "FC")
    base_fc2 = _variant(ablation, "fitted setup", 0.2, "FC")
    sharp_nc2 = _variant(ablation, "sharp path", 0.2, "NC")
    eq = {a: _row(rows, a, 0.05, "equilibrium") for a in ("NC", "FC")}
    paper1 = PAPER_TABLES[0.05]
    eq_ok = all(
        1 / TOLERANCE[k] <= eq[a][f"{k}_median"] / paper1[a][i] <= TOLERANCE[k]
        for a in ("NC", "FC")
        for i, k in enumerate(("Z_IAE", "theta_IAE"))
    )
    items = []
    if nc2["completion_rate"] > 0.2:
        items.append(
            f"**NC does not lose the path at 0.2 m/s** (completes {format_rate(nc2)}). "
            "With the paper's failure mode NC fails only through an infeasible problem: "
            f"{nc2['solver_failure_share']:.1%} of its solves fail (SC: "
            f"{sc2['solver_failure_share']:.1%}), a median of "
            f"{nc2['frames_dropped_median']:.0f} frames dropped. The sharp path, which the "
            "paper's 0.05 m/s result rules out, leaves NC at 0.2 m/s completing "
            f"{format_rate(sharp_nc2)}."
        )
    else:
        items.append(f"NC loses the path at 0.2 m/s as in the paper ({format_rate(nc2)}).")
    ttl = slow_sc2["time_to_loss_median"]
    lost = f", losing the path after {ttl:.0f} s (the paper: ~21 s)" if math.isfinite(ttl) else ""
    if sc2["completion_rate"] > 0.2:
        if slow_sc2["completion_rate"] <= 0.2:
            verb = "loses the path"
        elif slow_sc2["completion_rate"] < sc2["completion_rate"]:
            verb = "loses the path in some runs"
        else:
            verb = "does not lose the path"
        items.append(
            f"**SC {verb} at 0.2 m/s, on the slowest computer the fit admits** "
            f"(here it completes {format_rate(sc2)}). Tables 1 and 2 cannot tell the cost of one "
            f"solver iteration apart between {fastest * 1e3:g} ms and "
            f"{slow_label.split('(')[1].split(' ms')[0]} ms (fit.md); the fit keeps "
            f"{fit['best']['values']['per_iteration'] * 1e3:g} ms. On the slowest, SC at "
            "0.2 m/s drops "
            f"{slow_sc2['frames_dropped_median']:.0f} frames per run and completes "
            f"{format_rate(slow_sc2)}{lost}; at 0.05 m/s it then completes "
            f"{format_rate(slow_sc05)}."
        )
    else:
        items.append(f"SC loses the path at 0.2 m/s as in the paper ({format_rate(sc2)}).")
    grows = sim_scale >= paper_scale / TOLERANCE["Z_IAE"]
    late = (
        f"With every action 0.19 s late FC's Z_IAE over the first 60 samples at 0.2 m/s "
        f"is {late_fc2['cut60_Z_IAE_median']:.3g} against {base_fc2['cut60_Z_IAE_median']:.3g} "
        "without (the paper: 0.3106)."
    )
    camera = ""
    try:
        ideal_fc2 = _variant(ablation, "ideal camera", 0.2, "FC")
        ideal_fc05 = _variant(ablation, "ideal camera", 0.05, "FC")
        base_fc05 = _variant(ablation, "fitted setup", 0.05, "FC")
        camera = (
            " The webcam model's share: FC's Z_IAE at 0.2 m/s over its value at 0.05 m/s "
            f"is {base_fc2['Z_IAE_median'] / base_fc05['Z_IAE_median']:.2f} with it and "
            f"{ideal_fc2['Z_IAE_median'] / ideal_fc05['Z_IAE_median']:.2f} with the ideal "
            "camera (the ablation's seeds)."
        )
    except (KeyError, StopIteration):
        pass
    items.append(
        (
            "**The errors shrink with speed in the simulation, not on the paper's robot.** "
            if not grows
            else "The errors grow with speed as on the paper's robot. "
        )
        + f"FC's Z_IAE at 0.2 m/s (whole run) is {sim_scale:.2f} times its value at "
        f"0.05 m/s here, {paper_scale:.2f} times in the paper (Table 4; the paper: the "
        "metrics 'were not reduced by half (ideal scenario)', section 4.4). " + late + camera
    )
    items.append(
        "**The stage cost's trade of lateral for heading error.** The paper's stage cost "
        "pulls theta_r to 0 while a curve needs theta_r = -asin(H c), so the optimiser "
        "keeps theta_r small and pays in Z. Regulating theta_r to the curve's equilibrium "
        f"instead gives Z_IAE {eq['NC']['Z_IAE_median']:.3g} / {eq['FC']['Z_IAE_median']:.3g} "
        f"and theta_IAE {eq['NC']['theta_IAE_median']:.3g} / "
        f"{eq['FC']['theta_IAE_median']:.3g} at 0.05 m/s (NC / FC; the paper: "
        f"{paper1['NC'][0]:.4g} / {paper1['FC'][0]:.4g} and {paper1['NC'][1]:.4g} / "
        f"{paper1['FC'][1]:.4g}), {'within' if eq_ok else 'outside'} the 1.5x criterion; "
        "the paper gives eq 21 with a zero reference, which the tables above use."
    )
    out = ["## Why the rest disagrees", ""]
    out += [f"{k}. {item}" for k, item in enumerate(items, 1)]
    return [*out, ""]


def read_runs(path: str) -> list[dict[str, Any]]:
    """The per-run rows of ``paper_runs.csv`` (numbers as floats)."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key, value in row.items():
            if key not in ("agent", "reference"):
                row[key] = float(value)
    return rows


def fidelity_section(rows: list[dict[str, Any]], runs: list[dict[str, Any]]) -> list[str]:
    """Per speed and agent: do the seeds differ, do the constraints bind, does FC's
    relaxation act, how well do the agents read the curvature (paper.json's rows;
    FC = NC from the per-run rows)."""
    out = [
        "## Do the runs differ, do the constraints bind, does FC differ from NC?",
        "",
        "Over the seeds with the paper's stage cost. *CV*: the coefficient of variation "
        "over the seeds of Z_IAE / theta_IAE / v_TV / omega_TV. *Violating runs*: runs "
        "with a sample beyond the NMPC's state bounds (abs(Z) > 0.05 m or abs(theta_r) "
        "> 0.3 rad). *Relaxed*: the median share of FC's decisions whose state bounds it "
        "moved beyond the nominal ones (eq 38). *FC = NC*: seeds on which FC's Z_IAE "
        "equals NC's to the last digit. *Curvature error*: the median over the runs of "
        "the rms error of the curvature the agent read (its three-point estimate from "
        "the image against the truth of the frame it read).",
        "",
        "| v [m/s] | agent | CV (Z, theta, v, omega) | violating runs | violating samples "
        "(median) | relaxed | FC = NC | curvature error [1/m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v in (0.05, 0.1, 0.2):
        nc = {r["seed"]: r["Z_IAE"] for r in _runs_of(runs, "NC", v)}
        for agent in ("NC", "SC", "FC"):
            row = _row(rows, agent, v)
            cv = " / ".join(f"{row[f'{k}_cv']:.3f}" for k in METRICS)
            fc = _runs_of(runs, "FC", v)
            same = f"{sum(nc.get(r['seed']) == r['Z_IAE'] for r in fc)}/{len(fc)}"
            out.append(
                f"| {v:g} | {agent} | {cv} | {row['violating_runs']}/{len(row['seeds'])} | "
                f"{row['violation_samples_median']:.0f} | "
                + (f"{row['relaxation_share_median']:.3f} | {same}" if agent == "FC" else "- | -")
                + f" | {row['curvature_error_rms_median']:.2f} |"
            )
    return [*out, ""]


def _runs_of(runs: list[dict[str, Any]], agent: str, speed: float) -> list[dict[str, Any]]:
    return [
        r for r in runs if r["agent"] == agent and r["speed"] == speed and r["reference"] == "zero"
    ]


def claims_section(
    rows: list[dict[str, Any]], runs: list[dict[str, Any]]
) -> tuple[list[str], list[bool]]:
    """The paper's claims beyond completion, each with a criterion and a verdict."""
    claims: list[tuple[str, str, str, bool]] = []  # claim, criterion, simulation, ok
    for v in (0.1, 0.2):
        fc = _row(rows, "FC", v)
        share = fc["relaxation_share_median"]
        claims.append(
            (
                f"FC relaxes its constraints at {v:g} m/s (eq 38)",
                "median relaxed share > 0",
                f"{share:.3f}",
                share > 0,
            )
        )
        nc = _row(rows, "NC", v)
        gaps = []
        for k in ("Z_IAE", "theta_IAE"):
            q25, q75 = nc[f"{k}_iqr"]
            gaps.append((k, abs(fc[f"{k}_median"] - nc[f"{k}_median"]), q75 - q25))
        claims.append(
            (
                f"FC's errors differ from NC's at {v:g} m/s",
                "median Z_IAE or theta_IAE apart by more than NC's interquartile range",
                ", ".join(f"{k}: {d:.3g} vs IQR {w:.3g}" for k, d, w in gaps),
                any(d > w for _, d, w in gaps),
            )
        )
    by = {a: _row(rows, a, 0.1) for a in ("NC", "SC", "FC")}
    n = len(by["NC"]["seeds"])
    most = all(by[a]["violating_runs"] > n / 2 for a in ("NC", "SC"))
    fewer = by["FC"]["violating_runs"] < min(by["NC"]["violating_runs"], by["SC"]["violating_runs"])
    claims.append(
        (
            'NC and SC violate the state constraints "in some moments" at 0.1 m/s, FC not '
            "(section 4.4)",
            "NC and SC: a violating sample in most runs; FC in fewer runs",
            ", ".join(f"{a} {by[a]['violating_runs']}/{n}" for a in by),
            most and fewer,
        )
    )
    lost = [r for r in runs if r["speed"] == 0.2 and r["agent"] in ("NC", "SC")]
    lost = [r for r in lost if r["reference"] == "zero" and not r["completed"]]
    dropped = float(np.median([r["frames_dropped"] for r in lost])) if lost else math.nan
    claims.append(
        (
            "frames are dropped before NC and SC lose the path at 0.2 m/s (Fig 12b)",
            "median frames dropped > 0 over the runs that lost the path",
            f"{dropped:.0f} over {len(lost)} lost runs" if lost else "no run lost the path",
            bool(lost) and dropped > 0,
        )
    )
    fc05, fc2 = _row(rows, "FC", 0.05), _row(rows, "FC", 0.2)
    trend = fc2["Z_IAE_median"] / fc05["Z_IAE_median"]
    paper = PAPER_TABLE4[0.2][0] / PAPER_TABLE4[0.05][0]
    claims.append(
        (
            f"FC's whole-run Z_IAE at 0.2 m/s over 0.05 m/s (Table 4: {paper:.2f})",
            "at least 0.6",
            f"{trend:.2f}",
            trend >= 0.6,
        )
    )
    out = [
        "| the paper's claim | criterion | simulation | verdict |",
        "|---|---|---|---|",
        *(f"| {c} | {k} | {s} | {_verdict(ok)} |" for c, k, s, ok in claims),
    ]
    return out, [ok for *_, ok in claims]


def sensitivity_section(sensitivity: dict[str, Any]) -> list[str]:
    """How large each imperfection must be for the paper's loss at 0.2 m/s, and what
    it then does at 0.05 m/s (benchmarks/paper_sensitivity.py)."""
    from paper_sensitivity import FAST, SLOW, markdown  # beside this script

    levels = sensitivity["levels"]

    def conditions(level: dict[str, Any]) -> list[bool]:
        """The paper's six outcomes: NC, SC lost and FC complete at 0.2 m/s, all three
        complete at 0.05 m/s (not run: not met)."""
        fast = {r["agent"]: r for r in level["rows"][str(FAST)]}
        slow = level["rows"].get(str(SLOW)) or []
        return [
            fast["NC"]["completion_rate"] <= 0.2,
            fast["SC"]["completion_rate"] <= 0.2,
            fast["FC"]["completion_rate"] >= 0.95,
            *(
                any(r["agent"] == a and r["completion_rate"] >= 0.9 for r in slow)
                for a in ("NC", "SC", "FC")
            ),
        ]

    def pattern(level: dict[str, Any]) -> bool:
        return all(conditions(level))

    def error(level: dict[str, Any]) -> float:
        return float(np.median([r["curvature_error_rms_median"] for r in level["rows"][str(FAST)]]))

    def losing(level: dict[str, Any]) -> bool:
        return str(SLOW) in level["rows"]

    physical = [lv for lv in levels[1:] if not lv["mechanism"].startswith("probe")]
    named = [f"{lv['mechanism']} at {lv['value']}" for lv in physical if losing(lv)]
    matched = [f"{lv['mechanism']} at {lv['value']}" for lv in levels[1:] if pattern(lv)]
    closest = max(levels[1:], key=lambda lv: sum(conditions(lv)))
    base_error = error(levels[0])
    out = [
        "## How large must an imperfection be for the paper's loss?",
        "",
        f"Command: `{sensitivity['command']}`. Each input scaled above its value set by "
        "hand, one at a time, then each unknown of the fit at the grid values it cannot "
        "tell apart from the value kept; NC, SC and FC at 0.2 m/s, and at 0.05 m/s where "
        "NC or SC lost the path in at least half the seeds. The two probes are not inputs "
        "of the model: they ask what the loop would need.",
        "",
        *markdown(sensitivity),
        "",
        f"With the setup as set, the agents read the curvature with an rms error of "
        f"{base_error:.2f} 1/m at 0.2 m/s. "
        + (
            "Of the model's inputs (those set by hand, scaled up, and the fit's unknowns "
            "across their flat ranges), these made NC or SC lose the path at 0.2 m/s in at "
            "least half the seeds: " + "; ".join(named) + ". "
            if named
            else "No input of the model, at the levels tried, made NC or SC lose the path "
            "at 0.2 m/s in half the seeds. "
        )
        + (
            "The paper's whole pattern (NC and SC lost at 0.2 m/s, FC complete, all three "
            "complete at 0.05 m/s) appears with: " + "; ".join(matched) + "."
            if matched
            else "No level reproduced the paper's whole pattern."
        )
        + f" The closest, {closest['mechanism']} at {closest['value']}, meets "
        f"{sum(conditions(closest))} of its 6 outcomes (NC and SC lost and FC complete at "
        "0.2 m/s, all three complete at 0.05 m/s) with a curvature error of "
        f"{error(closest):.2f} 1/m at 0.2 m/s, {error(closest) / base_error:.1f} times the "
        "setup's.",
        "",
    ]
    return out


def ablation_section(ablation: dict[str, Any]) -> list[str]:
    """One input changed at a time at 0.2 m/s: what each contributes to the outcome."""
    out = [
        "## What each input does (one change at a time)",
        "",
        f"Command: `{ablation['command']}`. Completion of the seeds with the Wilson 95 % "
        "interval, and the median time to loss [s].",
        "",
        "| change | NC | SC | FC |",
        "|---|---|---|---|",
    ]
    for variant in ablation["variants"]:
        cells = []
        for agent in ("NC", "SC", "FC"):
            r = next(r for r in variant["rows"] if r["agent"] == agent)
            ttl = r["time_to_loss_median"]
            cells.append(format_rate(r) + ("" if not math.isfinite(ttl) else f", lost {ttl:.0f} s"))
        out.append(f"| {variant['label']} | " + " | ".join(cells) + " |")
    out += ["", *ablation.get("notes", []), ""]
    return out


if __name__ == "__main__":
    main()
