"""What each input of the paper experiment does: change one at a time, run NC, SC, FC.

Starts from the fitted setup (vpf_gym.experiments.paper_setup.PaperSetup.fitted()) and changes a
single input per variant: no computer in the loop, the safe NMPC fallback instead of
the paper's saturated input, no view window, more vision noise, the slowest computer
that Tables 1 and 2 still admit (from fit.json), every action 0.19 s late, the sharp path,
the ideal camera instead of the webcam, a rigid camera mast, identical runs (no
per-run variation but the start).
Each variant runs NC, SC and FC with the paper's stage cost over ``--seeds`` seeds at
each of ``--speeds``.
The table shows which input produces which part of the paper's pattern, and what the
remaining disagreements need.

Writes benchmarks/results/ablation.json and ablation.md (read by
benchmarks/paper_comparison.py).

Usage:
  python benchmarks/paper_ablation.py [--seeds 10] [--speeds 0.05,0.2] [--workers N]

Flags:
  --seeds    seeds per agent and variant (0 .. N-1)
  --speeds   comma-separated speeds [m/s]
  --workers  worker processes (default: one per core)
  --out      output folder (default benchmarks/results)
"""

from __future__ import annotations

import argparse
import json
import math
import os
from typing import Any

from fit_paper import seed_noise  # benchmarks/fit_paper.py, beside this script

from vpf_gym.experiments.paper import format_rate, paper_cell, summarise
from vpf_gym.experiments.paper_setup import VARIANTS, PaperSetup
from vpf_gym.experiments.sweep import run_cells


def admitted_per_iteration(fit: dict[str, Any]) -> list[float]:
    """The per_iteration values [s], ascending, whose J is within the min-gain or the
    seed noise of the fit's best (fit_paper.seed_noise), the others held at their
    fitted values: the computers Tables 1 and 2 cannot tell apart."""
    best = fit["best"]
    slack = max(fit["min_gain"], seed_noise(fit))
    return sorted(
        c["values"]["per_iteration"]
        for c in fit["candidates"]
        if all(c["values"][k] == v for k, v in best["values"].items() if k != "per_iteration")
        and c["J"] <= best["J"] + slack
    )


def variants(base: PaperSetup, fit: dict[str, Any]) -> list[tuple[str, PaperSetup]]:
    """(label, setup) pairs: the fitted setup, then one input changed in each."""
    out = [("fitted setup", base), ("no computer in the loop", base.replace(platform=None))]
    if isinstance(base.platform, dict):
        slow = admitted_per_iteration(fit)[-1]  # the slowest
        platform = {**base.platform, "per_iteration": slow}
        out.append(
            (
                f"slowest computer the fit admits ({slow * 1e3:g} ms/iteration)",
                base.replace(platform=platform),
            )
        )
        # A fixed delay just under Ts on top of the solver's time: does latency
        # degrade the errors at speed? (frames drop where the sum exceeds Ts)
        late = {**base.platform, "per_frame": 0.19}
        out.append(("every frame 0.19 s late", base.replace(platform=late)))
    out += [
        ("NC/SC fall back to shifted plan / terminal law", base.replace(on_failure="fallback")),
        ("no view window (whole image)", base.replace(view_window=None)),
        ("vision noise 16 grey levels", base.replace(image_noise=16.0)),
        ("sharp path (curvature scale 1)", base.replace(curvature_scale=1.0)),
        ("ideal camera (no webcam model)", base.replace(webcam=None)),
        ("rigid camera mast", base.replace(webcam=_rigid(base.webcam))),
        ("identical runs (only the start varies)", base.replace(run_variation={})),
    ]
    return out


def _rigid(webcam: Any) -> dict[str, Any] | None:
    """The webcam with a mast that neither leans nor shakes."""
    if not webcam:
        return None
    return {**webcam, "mast_lean": 0.0, "roughness": 0.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--speeds", default="0.05,0.2")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",") if s]
    seeds = list(range(args.seeds))
    base = PaperSetup.fitted()
    with open(os.path.join(args.out, "fit.json"), encoding="utf-8") as f:
        fit = json.load(f)
    report: dict[str, Any] = {
        "command": "python benchmarks/paper_ablation.py "
        f"--seeds {args.seeds} --speeds {args.speeds}",
        "seeds": seeds,
        "variants": [],
    }
    for label, setup in variants(base, fit):
        cells = [(a, v, "zero", s, setup) for v in speeds for a in VARIANTS for s in seeds]
        rows = summarise(run_cells(paper_cell, cells, args.workers, desc=label))
        for v in speeds:
            report["variants"].append(
                {
                    "label": f"{label}, v = {v:g} m/s",
                    "speed": v,
                    "setup": setup.as_dict(),
                    "rows": [r for r in rows if r["speed"] == v],
                }
            )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "ablation.json"), "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    lines = [
        "# One input changed at a time",
        "",
        f"Command: `{report['command']}`. Completion of the seeds [Wilson 95 % interval], "
        "median time to loss [s], median frames dropped per run.",
        "",
        "| variant | NC | SC | FC |",
        "|---|---|---|---|",
    ]
    for variant in report["variants"]:
        cells = []
        for agent in VARIANTS:
            r = next(r for r in variant["rows"] if r["agent"] == agent)
            ttl = r["time_to_loss_median"]
            cells.append(
                format_rate(r)
                + ("" if not math.isfinite(ttl) else f", lost {ttl:.0f} s")
                + f", {r['frames_dropped_median']:.0f} dropped"
            )
        lines.append(f"| {variant['label']} | " + " | ".join(cells) + " |")
    with open(os.path.join(args.out, "ablation.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {os.path.join(args.out, 'ablation.md')}")


if __name__ == "__main__":
    main()
