"""Ship the leaderboard's best RL policies with the package, inference-only.

Reads benchmarks/results/leaderboard.md and picks, for each observation type an RL
policy was trained on (state, features, gray), the policy that completed every
held-out random path with the lowest mean Z_IAE over them. Each is loaded from its
training file models/<stem>.zip and saved as vpf_gym/data/policies/<stem>.pt with SB3's
``policy.save``: only the network that acts (PPO's actor-critic policy, SAC's actor),
no optimizer state and no replay buffer. Its sidecar <stem>.json is the training
sidecar plus ``policy_class``, ``source`` and the leaderboard row it was picked by.
The distilled FC (vpf_gym/data/distilled_fc.npz) ships already. Writes
benchmarks/results/shipped_agents.md: the files, their sizes, and with --wheel the size
of the wheel built from this tree (``pip wheel --no-deps``).

Usage:
  python benchmarks/export_agents.py [--leaderboard benchmarks/results/leaderboard.md]
                                     [--wheel] [--out benchmarks/results/shipped_agents.md]

Flags:
  --leaderboard  the leaderboard table to pick from
  --wheel        also build the wheel (into a temporary folder) and state its size
  --out          Markdown file to write
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, "vpf_gym", "data", "policies")
OBS_TYPES = ("state", "features", "gray", "rgb")


def leaderboard_rows(filename: str) -> list[dict[str, str]]:
    """The leaderboard's table as dicts keyed by its header."""
    with open(filename, encoding="utf-8") as f:
        lines = [line.strip() for line in f if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return [
        dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=True))
        for line in lines[2:]
    ]


def best_policies(rows: list[dict[str, str]]) -> dict[str, dict[str, str]]:
    """{obs type: row} of the RL policy that completed every held-out path with the
    lowest mean Z_IAE there, per observation type."""
    best: dict[str, dict[str, str]] = {}
    for row in rows:
        if ":models/" not in row["agent"]:
            continue  # not a trained policy
        done, total = row["random: completed [95 %]"].split()[0].split("/")
        if done != total:
            continue
        z = float(row["random: Z_IAE mean [95 %]"].split()[0])
        if row["obs"] not in best or z < float(
            best[row["obs"]]["random: Z_IAE mean [95 %]"].split()[0]
        ):
            best[row["obs"]] = row
    return {k: best[k] for k in OBS_TYPES if k in best}


def export(row: dict[str, str]) -> tuple[str, str]:
    """Save the row's policy inference-only into vpf_gym/data/policies; (stem, name)."""
    from stable_baselines3 import PPO, SAC

    algo, _, model_file = row["agent"].partition(":")
    stem = os.path.splitext(os.path.basename(model_file))[0]
    model = {"ppo": PPO, "sac": SAC}[algo].load(os.path.join(ROOT, model_file), device="cpu")
    net = model.policy if algo == "ppo" else model.actor  # what predict() runs
    cls = type(net)
    os.makedirs(SHIPPED, exist_ok=True)
    net.save(os.path.join(SHIPPED, stem + ".pt"))
    with open(os.path.join(ROOT, os.path.splitext(model_file)[0] + ".json"), encoding="utf-8") as f:
        meta = json.load(f)
    meta.update(
        policy_class=f"{cls.__module__}.{cls.__name__}",
        source=model_file,
        inference_only=True,
        leaderboard={k: row[k] for k in row if k != "command"},
    )
    with open(os.path.join(SHIPPED, stem + ".json"), "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    return stem, f"{algo}:{stem.partition('_')[2]}"


def wheel_size() -> int:
    """Bytes of the wheel ``pip wheel --no-deps`` builds from this tree."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "wheel",
                "--no-deps",
                "--no-build-isolation",
                "-q",
                "-w",
                tmp,
                ROOT,
            ],
            check=True,
        )
        (wheel,) = glob.glob(os.path.join(tmp, "*.whl"))
        return os.path.getsize(wheel)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--leaderboard", default=os.path.join(ROOT, "benchmarks/results/leaderboard.md"))
    p.add_argument("--wheel", action="store_true", help="also build the wheel and state its size")
    p.add_argument("--out", default=os.path.join(ROOT, "benchmarks/results/shipped_agents.md"))
    args = p.parse_args()

    for old in glob.glob(os.path.join(SHIPPED, "*")):  # only the current picks ship
        os.remove(old)
    picks = best_policies(leaderboard_rows(args.leaderboard))
    lines = [
        "# Shipped agents",
        "",
        "`python benchmarks/export_agents.py" + (" --wheel`" if args.wheel else "`"),
        "",
        "Package data that installs with `pip install vpf_gym` (no clone needed): the "
        "distilled FC and, per observation type, the RL policy of the "
        "[leaderboard](leaderboard.md) that completed every held-out random path with the "
        "lowest mean Z_IAE there. The policies are inference-only (SB3's `policy.save` of "
        "the network that acts: no optimizer state, no replay buffer); `vpf-gym run "
        "--agent NAME` loads them by name.",
        "",
        "| name (`--agent`) | obs | trained file | random: Z_IAE mean [95 %] | "
        "training file [KiB] | shipped file [KiB] |",
        "|---|---|---|---|---|---|",
    ]
    distilled = os.path.join(ROOT, "vpf_gym", "data", "distilled_fc.npz")
    lines.append(
        f"| `distilled_fc` | rgb | vpf_gym/data/distilled_fc.npz | - | - | "
        f"{os.path.getsize(distilled) / 1024:.0f} |"
    )
    for obs, row in picks.items():
        stem, name = export(row)
        source = os.path.join(ROOT, row["agent"].partition(":")[2])
        lines.append(
            f"| `{name}` | {obs} | {row['agent'].partition(':')[2]} | "
            f"{row['random: Z_IAE mean [95 %]']} | {os.path.getsize(source) / 1024:.0f} | "
            f"{os.path.getsize(os.path.join(SHIPPED, stem + '.pt')) / 1024:.0f} |"
        )
    if args.wheel:
        lines += ["", f"The wheel (`pip wheel --no-deps .`): {wheel_size() / 1024**2:.2f} MiB."]
    with open(args.out, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {args.out} and {len(picks)} policies to {SHIPPED}")


if __name__ == "__main__":
    main()
