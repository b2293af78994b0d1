"""NMPC sensitivity to rounding: how far each controller's decision moves when its
measured state moves by 1e-15 (relative), the size of a rounding change in the vision.

Runs one closed-loop episode per agent (NC, SC, FC; the leaderboard's paper cell: paper
path, v = 0.1 m/s, seed 0, rgb observations), records every input the controller got
(state, curvature, speed, horizon distance), then replays the inputs open loop through
two fresh controllers of the same configuration: one gets them as recorded, the other
with the state multiplied by (1 + 1e-15 n), n standard normal (seed 0). A well-posed
controller moves its command by about 1e-15 rad/s; a jump of 1e-3 rad/s or more is
a decision that follows rounding noise. For SC the table also counts the samples after
which the two controllers solve on different terminal-region branches.

Usage:
  python benchmarks/nmpc_sensitivity.py [--out benchmarks/results/nmpc_sensitivity.md]
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401  (registers the env)
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.mpc_agents.nmpc import NMPCController

REL = 1e-15  # relative perturbation of the measured state
JUMP = 1e-3  # [rad/s] a command difference that no rounding explains


def record_inputs(agent_name: str, speed: float, seed: int) -> tuple[list[tuple], Any]:
    """The controller inputs (x0, c, v, H) of one closed-loop episode, and its config."""
    env = gym.make("VisualPathFollow-v1", speed=speed, path="paper", obs_type="rgb")
    agent = make_agent(agent_name, env)
    controller = agent.controller
    solve = controller.solve
    inputs: list[tuple] = []

    def recording(x0: Any, c: Any, v: float, H: float) -> Any:
        inputs.append((np.array(x0, float), np.array(c, float), v, H))
        return solve(x0, c, v, H)

    controller.solve = recording  # this agent's controller only
    try:
        run_episode(env, agent, seed=seed)
    finally:
        env.close()
    return inputs, agent.controller.config


def replay(inputs: list[tuple], cfg: Any, seed: int) -> dict[str, Any]:
    """Open-loop replay, exact and perturbed: the command differences [rad/s]."""
    exact, perturbed = NMPCController(cfg), NMPCController(cfg)
    rng = np.random.default_rng(seed)
    diffs, branch_splits = [], 0
    for x0, c, v, H in inputs:
        a = exact.solve(x0, c, v, H)
        b = perturbed.solve(x0 * (1 + REL * rng.standard_normal(2)), c, v, H)
        diffs.append(abs(a.omega - b.omega))
        branch_splits += exact._branch != perturbed._branch
    d = np.array(diffs)
    return {
        "samples": d.size,
        "max": float(d.max()),
        "median": float(np.median(d)),
        "jumps": int(np.sum(d >= JUMP)),
        "first_jump": int(np.argmax(d >= JUMP)) if np.any(d >= JUMP) else None,
        "branch_splits": branch_splits if cfg.variant == "SC" else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/nmpc_sensitivity.md")
    args = parser.parse_args()
    speed, seed = 0.1, 0
    rows = []
    for name in ("nc", "sc", "fc"):
        inputs, cfg = record_inputs(name, speed, seed)
        r = replay(inputs, cfg, seed)
        splits = "-" if r["branch_splits"] is None else str(r["branch_splits"])
        first = "-" if r["first_jump"] is None else str(r["first_jump"])
        rows.append(
            f"| {cfg.variant} | {r['samples']} | {r['max']:.2e} | {r['median']:.1e} | "
            f"{r['jumps']} | {first} | {splits} |"
        )
        print(rows[-1], flush=True)
    text = [
        "# NMPC sensitivity to rounding",
        "",
        "Command: `python benchmarks/nmpc_sensitivity.py`. Inputs of one closed-loop "
        f"episode per agent (paper path, v = {speed:g} m/s, seed {seed}, rgb "
        "observations), replayed open loop through two fresh controllers: as recorded, "
        f"and with the measured state times (1 + {REL:g} n), n standard normal (seed "
        f"{seed}). Command differences |omega_a - omega_b| [rad/s]; a jump is >= "
        f"{JUMP:g} rad/s.",
        "",
        "| agent | samples | max | median | jumps | first jump (sample) | SC branch splits |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        "SC chooses its terminal-region branch (the signs of theta_T and Z_T, "
        "`NMPCController._solve_sc_branches`) from the previous predicted terminal "
        "state. Where the terminal constraint is active at the vertex theta_T = Z_T = 0, "
        "those signs are the solver's rounding (values of 1e-17), so a change in the "
        "last bit of the input selects another branch, and the first branch that "
        "solves is kept although another one may cost less. NC and FC have no branches.",
        "",
    ]
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
