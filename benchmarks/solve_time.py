"""Solve time of the NMPC agents (NC, SC, FC) and their closed-loop behaviour.

Read top to bottom:

1. For each variant and stage-cost reference, drive ``VisualPathFollow-v1`` (the
   ``paper`` path, ``features`` observations) with the compiled agent and record every
   solve's wall time and the (Z, theta_r, c) it was given.
2. Replay exactly those inputs, in order (so warm starts evolve the same way), through
   the uncompiled SQP and through IPOPT, measured in the same run as the baseline.
3. Time the whole agent step from images (vision + NMPC + action mapping) for FC.
4. Closed-loop table: completion and the paper's metrics (IAE of Z and theta_r, TV of
   omega) per variant, reference and speed, from features and (FC) from images.

Writes ``benchmarks/results/solve_time.md``. Flags:

  --seed N          env reset seed (default 0)
  --speed V         forward speed of the timing runs [m/s] (default 0.1)
  --speeds LIST     speeds of the closed-loop table (default 0.05,0.1,0.2)
  --variants LIST   subset of NC,SC,FC (default all)
  --out PATH        output Markdown file (default benchmarks/results/solve_time.md)

Usage: ``python benchmarks/solve_time.py --seed 0``
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import vpf_gym  # noqa: F401 - registers the env
from vpf_gym.mpc_agents.agent import FeasibleNMPC, NominalNMPC, StableNMPC
from vpf_gym.mpc_agents.codegen import find_compiler
from vpf_gym.mpc_agents.nmpc import make_controller
from vpf_gym.vision.features import extract

AGENTS = {"NC": NominalNMPC, "SC": StableNMPC, "FC": FeasibleNMPC}
REFERENCES = ("zero", "equilibrium")


def closed_loop(cls, speed: float, obs_type: str, seed: int, **kw) -> dict:
    """One episode; returns metrics, the solve inputs and per-step timings."""
    env = gym.make("VisualPathFollow-v1", obs_type=obs_type, speed=speed)
    agent = cls.from_env(env, **kw)
    obs, info = env.reset(seed=seed)
    dt = env.unwrapped.task.dt
    inputs, solve_t, step_t, zs, ths, oms = [], [], [], [], [], []
    term = trunc = False
    while not (term or trunc):
        t0 = time.perf_counter()
        action, _ = agent.predict(obs)
        step_t.append(time.perf_counter() - t0)
        rep, o = agent.last_report, agent.last_observation
        if rep is not None and o is not None:
            solve_t.append(rep.solve_time)
            inputs.append((o.Z, o.theta_r, o.curvature))
        obs, _, term, trunc, info = env.step(action)
        zs.append(info["Z"])
        ths.append(info["theta_r"])
        oms.append(info["omega_cmd"] if "omega_cmd" in info else info["omega"])
    env.close()
    c = agent.controller.counters
    return {
        "success": bool(info["is_success"]),
        "steps": len(zs),
        "progress": float(info["progress"]),
        "iae_z": float(np.sum(np.abs(zs)) * dt),
        "iae_th": float(np.sum(np.abs(ths)) * dt),
        "tv_omega": float(np.sum(np.abs(np.diff(oms)))),
        "max_z": float(np.max(np.abs(zs))),
        "max_th": float(np.max(np.abs(ths))),
        "failures": c.failures,
        "relaxed": c.relaxed,
        "rescue": c.ipopt_rescue,
        "inputs": inputs,
        "solve_t": np.array(solve_t),
        "step_t": np.array(step_t),
        "backend": agent.controller.backend,
        "H": agent.H,
    }


def replay(
    variant: str, reference: str, inputs: list, speed: float, H: float, **kw
) -> tuple[np.ndarray, int]:
    """Solve the recorded inputs in order with another backend; times and failures."""
    ctl = make_controller(variant, reference=reference, **kw)  # type: ignore[arg-type]
    times = []
    for z, th, c in inputs:
        times.append(ctl.solve((z, th), c, speed, H).solve_time)
    return np.array(times), ctl.counters.failures


def us(x: np.ndarray, q: float) -> str:
    return f"{np.percentile(x, q) * 1e6:.1f}" if x.size else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=0.1)
    ap.add_argument("--speeds", default="0.05,0.1,0.2")
    ap.add_argument("--variants", default="NC,SC,FC")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "solve_time.md"))
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",")]
    speeds = [float(s) for s in args.speeds.split(",")]

    lines = [
        "# NMPC solve time and closed loop",
        "",
        f"Command: `python benchmarks/solve_time.py {' '.join(argv or sys.argv[1:])}`"
        f" (seed {args.seed}).",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(shared with other jobs: p99 values are noisy), Python "
        f"{platform.python_version()}, C compiler: {find_compiler() or 'none'}.",
        "",
        f"## Solve time per sample (closed loop on `paper`, features obs, v = {args.speed} m/s)",
        "",
        "The compiled run is the closed loop itself; the uncompiled SQP and IPOPT "
        "replay the same inputs in the same order in the same process. Times are the "
        "wall time of the whole NMPC computation of one sample (bounds, SQP, KKT check; "
        "FC's retries included). Goals: compiled median < 50 us, uncompiled < 200 us.",
        "",
        "| variant | reference | samples | compiled median / p99 [us] | uncompiled "
        "median / p99 [us] | IPOPT median / p99 [us] | IPOPT / compiled | IPOPT / "
        "uncompiled | failures (comp / uncomp / IPOPT) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for var in variants:
        for ref in REFERENCES:
            run = closed_loop(AGENTS[var], args.speed, "features", args.seed, reference=ref)
            t_c = run["solve_t"]
            t_u, f_u = replay(var, ref, run["inputs"], args.speed, run["H"], compile=False)
            t_i, f_i = replay(var, ref, run["inputs"], args.speed, run["H"], solver="ipopt")
            r_c = np.median(t_i) / np.median(t_c)
            r_u = np.median(t_i) / np.median(t_u)
            lines.append(
                f"| {var} | {ref} | {t_c.size} | {us(t_c, 50)} / {us(t_c, 99)} | "
                f"{us(t_u, 50)} / {us(t_u, 99)} | {us(t_i, 50)} / {us(t_i, 99)} | "
                f"{r_c:.0f}x | {r_u:.0f}x | {run['failures']} / {f_u} / {f_i} |"
            )
            print(lines[-1], flush=True)

    lines += [
        "",
        "## Whole agent step from images (FC, vision + NMPC + action)",
        "",
        "| v [m/s] | steps | agent step median / p99 [us] | of which vision median "
        "[us] | NMPC median [us] |",
        "|---|---|---|---|---|",
    ]
    for v in speeds:
        run = closed_loop(FeasibleNMPC, v, "rgb", args.seed)
        env = gym.make("VisualPathFollow-v1", obs_type="rgb", speed=v)
        img, _ = env.reset(seed=args.seed)
        cam = env.unwrapped.camera
        vis = []
        for _ in range(200):
            t0 = time.perf_counter()
            extract(img, cam)
            vis.append(time.perf_counter() - t0)
        env.close()
        lines.append(
            f"| {v} | {run['steps']} | {us(run['step_t'], 50)} / "
            f"{us(run['step_t'], 99)} | {us(np.array(vis), 50)} | "
            f"{us(run['solve_t'], 50)} |"
        )
        print(lines[-1], flush=True)

    lines += [
        "",
        "## Closed loop on the `paper` path (5.5 m)",
        "",
        "IAE = sum |e| Ts, TV = sum |omega_k - omega_(k-1)| (commanded omega), as in "
        "the paper's tables. `failures` counts samples where the solver failed and the "
        "fallback (shifted plan, then terminal law) drove the robot; `relaxed` counts "
        "FC samples with bounds beyond the paper's; `rescue` FC samples solved by the "
        "IPOPT last resort.",
        "",
        "| variant | reference | obs | v [m/s] | completed | progress | steps | "
        "IAE Z [m s] | IAE theta_r [rad s] | TV omega [rad/s] | max abs Z [m] | "
        "max abs theta_r [rad] | failures | relaxed | rescue |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for var in variants:
        for ref in REFERENCES:
            for v in speeds:
                for obs_type in ("features", "rgb") if var == "FC" else ("features",):
                    r = closed_loop(AGENTS[var], v, obs_type, args.seed, reference=ref)
                    lines.append(
                        f"| {var} | {ref} | {obs_type} | {v} | {'yes' if r['success'] else 'no'}"
                        f" | {r['progress']:.2f} | {r['steps']} | {r['iae_z']:.3f} | "
                        f"{r['iae_th']:.3f} | {r['tv_omega']:.2f} | {r['max_z']:.3f} | "
                        f"{r['max_th']:.3f} | {r['failures']} | {r['relaxed']} | "
                        f"{r['rescue']} |"
                    )
                    print(lines[-1], flush=True)
    lines += [
        "",
        "## How to read this",
        "",
        "* SC solves its terminal region one branch at a time (see `nmpc.py`); when "
        "the branch predicted from the last sample is infeasible it tries the other "
        "three, so its time grows with its failure rate.",
        "* `failures` of NC and SC are samples where the hard constraints (|u| <= 0.2 "
        "rad/s, |Z| <= 0.05 m, |theta_r| <= 0.3 rad, SC's terminal region) had no "
        "solution: on curves with |c| > sin(0.3)/H, about 1.18 1/m, |theta_r| <= 0.3 "
        "cannot hold in steady state. FC relaxes instead and never fails.",
        "* With the paper's stage cost (`zero`), theta_r still has to settle at the "
        "curve's equilibrium -asin(H c), and the optimum trades it for a lateral offset "
        "Z; `equilibrium` removes that offset (smaller IAE Z, larger IAE theta_r, "
        "which then measures the curvature, not an error).",
        "* Solve times are wall times on a shared 2-core machine; medians are stable "
        "between runs, p99 values are not.",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
