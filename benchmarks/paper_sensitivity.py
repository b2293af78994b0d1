"""How large must each imperfection be for NC and SC to lose the path at 0.2 m/s?

The paper loses NC after ~14 s and SC after ~21 s at 0.2 m/s, while all three complete
at 0.05 and 0.1 m/s; the fitted setup completes them all (docs/paper_comparison.md).
This script scales one input at a time above the value set by hand in
``vpf_gym.experiments.paper_setup`` (WEBCAM, RUN_VARIATION, the fitted computer) and
runs NC, SC and FC at 0.2 m/s over ``--seeds`` seeds. A level at which NC or SC lose
the path in at least half the seeds also runs at 0.05 m/s, where the paper's pattern
needs all three to complete. Each row also gives the median rms error of the
curvature the agents read (their vision's three-point estimate against the truth of
the frame they read), the quantity the paper ties to its failures ("low accuracy of
curvature data", section 4.1).

Then each unknown of the fit runs at the other grid values that the fit cannot tell apart
from the value it kept (J within its seed noise, benchmarks/results/fit.md): how the
predictions move across that flat range. Two rows are probes, not inputs of the
model: a fixed processing time per frame, and an error added to the curvature the
agents read, Gaussian with std k v (k in 1/m per m/s). They ask what the loop would
need, not what the platform has.

Writes benchmarks/results/sensitivity.json and sensitivity.md (read by
benchmarks/paper_comparison.py).

Usage:
  python benchmarks/paper_sensitivity.py [--seeds 4] [--workers N]

Flags:
  --seeds    seeds per agent and level (0 .. N-1)
  --workers  worker processes (default: one per core)
  --out      output folder (default benchmarks/results)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from collections.abc import Callable
from typing import Any

import numpy as np
from fit_paper import profile, seed_noise  # benchmarks/fit_paper.py, beside this script

from vpf_gym.agents.base import Observation
from vpf_gym.config import RandomizationConfig
from vpf_gym.experiments.paper import format_rate, paper_cell, summarise
from vpf_gym.experiments.paper_setup import VARIANTS, PaperSetup
from vpf_gym.experiments.sweep import run_cells

FAST, SLOW = 0.2, 0.05  # [m/s] where the paper loses NC and SC; where all complete


class NoisyCurvature:
    """A feature reader whose curvature (and look-ahead) gets Gaussian noise of std
    ``sigma`` [1/m], drawn from its own stream (the probe, not a model input)."""

    def __init__(self, reader: Callable[[Any], Observation], sigma: float, seed: int) -> None:
        self.reader, self.sigma = reader, sigma
        self.rng = np.random.default_rng([seed, 7])

    def __call__(self, obs: Any) -> Observation:
        o = self.reader(obs)
        if o.visible:
            noise = float(self.rng.normal(0.0, self.sigma))
            o = dataclasses.replace(
                o,
                curvature=o.curvature + noise,
                preview=None if o.preview is None else o.preview + noise,
            )
        return o


@dataclasses.dataclass(frozen=True)
class CurvatureProbe:
    """``configure`` hook of :func:`paper_cell`: the agents' curvature reading gets an
    error of std ``per_speed`` x v [1/m] (``per_speed`` in 1/m per m/s)."""

    per_speed: float

    def __call__(self, agent: Any, seed: int) -> None:
        agent.reader = NoisyCurvature(agent.reader, self.per_speed * agent.speed, seed)


@dataclasses.dataclass(frozen=True)
class Level:
    mechanism: str
    value: str  # as printed
    setup: PaperSetup
    probe: CurvatureProbe | None = None


def _webcam(base: PaperSetup, **changes: float) -> PaperSetup:
    return base.replace(webcam={**(base.webcam or {}), **changes})


def _runs(base: PaperSetup, **changes: float) -> PaperSetup:
    return base.replace(run_variation={**base.run_variation, **changes})


def flat_ranges(base: PaperSetup, fit: dict[str, Any]) -> list[Level]:
    """The fitted setup with each unknown of the fit at the other grid values its J
    does not tell apart from the value kept (J within the seed noise along its profile,
    fit_paper.profile and seed_noise): how the predictions move across that range."""
    noise = seed_noise(fit)
    out = []
    for name, grid in fit["grids"].items():
        js, _ = profile(fit, name)
        kept = fit["best"]["values"][name]
        top = js[grid.index(kept)] + noise
        for value, j in zip(grid, js, strict=True):
            if value == kept or not (math.isfinite(j) and j <= top):
                continue
            if name == "per_iteration":
                assert isinstance(base.platform, dict)
                setup = base.replace(platform={**base.platform, name: value})
                shown = f"{value * 1e3:g} ms"
            else:
                setup, shown = base.replace(**{name: value}), f"{value:g}"
            out.append(Level(f"fit's flat range: {name} (kept {kept:g})", shown, setup))
    return out


def levels(base: PaperSetup, fit: dict[str, Any]) -> list[Level]:
    """The fitted setup, each mechanism above its value set by hand, the fit's
    unknowns across their flat ranges, then the probes."""
    cam, runs = dict(base.webcam or {}), dict(base.run_variation)
    out = [Level("fitted setup", "as set", base)]

    def scaled(name: str, unit: str, build: Callable[[float], PaperSetup], values: list[float]):
        for x in values:
            out.append(Level(name, f"{x:g} {unit}".strip(), build(x)))

    scaled(
        f"mast vibration (roughness; set {cam['roughness']:g})",
        "rad/sqrt(m/s)",
        lambda x: _webcam(base, roughness=x),
        [3 * cam["roughness"], 10 * cam["roughness"]],
    )
    scaled(
        f"capture-to-use lag (set {cam['lag']:g} s)",
        "s",
        lambda x: _webcam(base, lag=x),
        [0.1, 0.2],
    )
    scaled(
        f"exposure (set {cam['exposure']:g} s)",
        "s",
        lambda x: _webcam(base, exposure=x, blur_samples=5),
        [0.04, 0.066],
    )
    scaled(
        f"rolling-shutter readout (set {cam['readout']:g} s)",
        "s",
        lambda x: _webcam(base, readout=x),
        [0.066],
    )
    scaled(
        f"lens distortion k1 (set {cam['distortion']:g})",
        "",
        lambda x: _webcam(base, distortion=x),
        [-0.2, -0.35],
    )
    scaled(
        f"sensor noise (set {cam['noise']:g} grey levels)",
        "grey levels",
        lambda x: _webcam(base, noise=x),
        [8.0, 24.0],
    )
    mount = ("mount_pitch", "mount_roll", "mount_height")
    scaled(
        "camera mount tolerance (x the set pitch, roll, height)",
        "x",
        lambda x: _runs(base, **{k: x * runs[k] for k in mount}),
        [3.0, 8.0],
    )
    scaled(
        f"tape laid by hand (set {runs['tape_deviation'] * 1e3:g} mm rms)",
        "mm",
        lambda x: _runs(base, tape_deviation=x / 1e3),
        [4.5, 15.0],
    )
    if "wheel_radius" in RandomizationConfig.field_names():
        scaled(
            f"wheel radii (set +-{runs.get('wheel_radius', 0.0) * 100:g} %)",
            "%",
            lambda x: _runs(base, wheel_radius=x / 100),
            [2.0, 5.0],
        )
    flat = flat_ranges(base, fit)
    out += flat
    if isinstance(base.platform, dict):
        platform = dict(base.platform)
        covered = {lv.value for lv in flat if "per_iteration" in lv.mechanism}
        scaled(
            f"computer: cost per SQP iteration (fitted {platform['per_iteration'] * 1e3:g} ms)",
            "ms",
            lambda x: base.replace(platform={**platform, "per_iteration": x / 1e3}),
            [x for x in (20.0, 40.0) if f"{x:g} ms" not in covered],  # not run twice
        )
        scaled(
            "probe: a fixed processing time per frame",
            "s",
            lambda x: base.replace(platform={**platform, "per_frame": x}),
            [0.1, 0.19],
        )
    for k in (2.5, 7.5):
        out.append(
            Level(
                "probe: curvature reading error, std k v",
                f"k = {k:g} 1/m per m/s",
                base,
                CurvatureProbe(k),
            )
        )
    return out


def run_level(level: Level, speed: float, seeds: list[int], workers: int | None) -> list[dict]:
    cells = [(a, speed, "zero", s, level.setup, level.probe) for a in VARIANTS for s in seeds]
    runs = run_cells(paper_cell, cells, workers, desc=f"{level.mechanism} {level.value} v={speed}")
    for r in runs:
        r.pop("trace", None)
    return summarise(runs)


def loses(rows: list[dict[str, Any]]) -> bool:
    """NC or SC lost the path in at least half the seeds."""
    return any(r["completion_rate"] <= 0.5 for r in rows if r["agent"] in ("NC", "SC"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    report: dict[str, Any] = {
        "command": f"python benchmarks/paper_sensitivity.py --seeds {args.seeds}",
        "seeds": seeds,
        "levels": [],
    }
    with open(
        os.path.join(os.path.dirname(__file__), "results", "fit.json"), encoding="utf-8"
    ) as f:
        fit = json.load(f)
    for level in levels(PaperSetup.fitted(), fit):
        fast = run_level(level, FAST, seeds, args.workers)
        slow = run_level(level, SLOW, seeds, args.workers) if loses(fast) else None
        report["levels"].append(
            {
                "mechanism": level.mechanism,
                "value": level.value,
                "setup": level.setup.as_dict(),
                "probe": None if level.probe is None else level.probe.per_speed,
                "rows": {str(FAST): fast, **({str(SLOW): slow} if slow else {})},
            }
        )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "sensitivity.json"), "w", encoding="utf-8") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(args.out, "sensitivity.md"), "w", encoding="utf-8") as f:
        header = [
            "# How large must each imperfection be for the paper's loss at 0.2 m/s?",
            "",
            f"Command: `{report['command']}` (seeds {seeds[0]}..{seeds[-1]}). One input "
            "changed at a time; completion [Wilson 95 % interval], median time to loss.",
            "",
        ]
        f.write("\n".join(header + markdown(report)) + "\n")
    print(f"wrote {os.path.join(args.out, 'sensitivity.md')}")


def _cell(rows: list[dict[str, Any]], agent: str) -> str:
    r = next(r for r in rows if r["agent"] == agent)
    ttl = r["time_to_loss_median"]
    return format_rate(r) + ("" if not math.isfinite(ttl) else f", lost {ttl:.0f} s")


def markdown(report: dict[str, Any]) -> list[str]:
    """The table of ``report``: completion at 0.2 m/s, and at 0.05 m/s where NC or SC
    lost the path at 0.2."""
    lines = [
        "| mechanism | level | curvature error rms at 0.2 m/s [1/m] | NC at 0.2 | SC at 0.2 | "
        "FC at 0.2 | all three at 0.05 |",
        "|---|---|---|---|---|---|---|",
    ]
    for level in report["levels"]:
        fast = level["rows"][str(FAST)]
        slow = level["rows"].get(str(SLOW))
        error = float(np.median([r["curvature_error_rms_median"] for r in fast]))
        at_slow = (
            "not run (no loss at 0.2)"
            if slow is None
            else ", ".join(f"{r['agent']} {format_rate(r)}" for r in slow)
        )
        lines.append(
            f"| {level['mechanism']} | {level['value']} | {error:.2f} | "
            + " | ".join(_cell(fast, a) for a in VARIANTS)
            + f" | {at_slow} |"
        )
    return lines


if __name__ == "__main__":
    main()
