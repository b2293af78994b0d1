"""RL over training seeds: one cell per (algorithm, observation, seed), evaluated alike.

:func:`train_cell` trains one seeded SB3 run (:func:`vpf_gym.rl.train`) and
:func:`evaluation_cells` lists the evaluation episodes of every trained policy and of
the reference agents; both run through :func:`vpf_gym.experiments.sweep.run_cells` (Ray tasks when
Ray is installed), so a crash or Ctrl-C loses no finished run and ``resume`` picks up.
:func:`summarise_seeds` reports, per configuration and setting, the interquartile mean
over seeds with a 95 % percentile-bootstrap interval (:mod:`vpf_gym.stats`) and the
completion rate with a Wilson interval over all its episodes. :func:`select_configs`,
:func:`merge_rows` and the training-table helpers let some configurations be trained and
evaluated on their own and merged with the committed results (``--configs``).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from typing import Any

from vpf_gym.stats import bootstrap_interval, iqm, wilson_interval

# (algorithm, obs type, env steps, camera size or None): the configurations trained.
# Budgets follow the single-seed study (benchmarks/results/rl.md, earlier env): PPO on
# vectors reached FC's Z IAE at 80-120k steps, SAC completed the paper path at 20k, PPO
# on 64 x 48 grey images at 425k. SAC on images has SAC on vectors' budget.
CONFIGS: tuple[tuple[str, str, int, tuple[int, int] | None], ...] = (
    ("ppo", "state", 150_000, None),
    ("ppo", "features", 150_000, None),
    ("sac", "state", 30_000, None),
    ("sac", "features", 30_000, None),
    ("ppo", "gray", 250_000, (64, 48)),
    ("sac", "gray", 30_000, (64, 48)),
)
# SB3 arguments over vpf_gym.rl.default_hyperparams for one configuration's runs (the
# others train on the defaults). SAC's CnnPolicy costs ~35-70 ms per gradient step on
# one thread, so one gradient step per env step would be ~30-40 min per seed: the study
# gives it one gradient step every 4 env steps (~7.25k updates in 30k env steps after
# the 1k warm-up): 10 min per seed on a free core, 16-20 min measured on a loaded one.
HYPERPARAMS: dict[tuple[str, str], dict[str, Any]] = {
    ("sac", "gray"): {"train_freq": 4, "gradient_steps": 1},
}
SPEEDS = (0.05, 0.1, 0.2)  # [m/s] paper path
HELD_OUT = tuple(range(10_000, 10_010))  # reset seeds of the held-out random paths
RANDOM_OPTIONS = {"length": 4.0, "max_curvature": 1.8}  # the training distribution
METRICS = ("Z_IAE", "theta_IAE", "omega_TV")


def run_name(algo: str, obs: str, seed: int) -> str:
    """``ppo_state_seed3``: the file stem of one training run."""
    return f"{algo}_{obs}_seed{seed}"


def config_label(algo: str, obs: str, camera_size: Sequence[int] | None = None) -> str:
    """``PPO gray 64x48``: a configuration's name in the tables (all its seeds share it)."""
    size = f" {camera_size[0]}x{camera_size[1]}" if camera_size else ""
    return f"{algo.upper()} {obs}{size}"


def select_configs(
    text: str | None,
) -> tuple[tuple[str, str, int, tuple[int, int] | None], ...]:
    """The :data:`CONFIGS` named by ``text``, a comma list of ``algo:obs`` (``sac:gray``);
    all of them for None, ``""`` or ``"all"``. An unknown name raises ``ValueError``
    listing the valid ones."""
    if not text or text == "all":
        return CONFIGS
    known = {f"{algo}:{obs}": (algo, obs) for algo, obs, _, _ in CONFIGS}
    wanted = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in wanted if name not in known]
    if unknown:
        raise ValueError(f"unknown configuration(s) {unknown}: choose from {sorted(known)}")
    keys = {known[name] for name in wanted}
    return tuple(c for c in CONFIGS if (c[0], c[1]) in keys)


def train_cell(
    algo: str,
    obs: str,
    seed: int,
    steps: int,
    camera_size: Sequence[int] | None,
    out: str,
    hyperparams: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train one seeded run into ``out/<run_name>/``; its model path, steps and time.
    ``hyperparams``: SB3 arguments over the defaults (:data:`HYPERPARAMS`)."""
    from vpf_gym.rl import TrainConfig, train

    cfg = TrainConfig(
        algo=algo,
        obs_type=obs,
        steps=int(steps),
        seed=int(seed),
        camera_size=tuple(camera_size) if camera_size else None,  # type: ignore[arg-type]
        out=os.path.join(out, run_name(algo, obs, seed)),
        progress_bar=False,
        tag=f"seed{seed}",
        eval_every=25_000,
        # the study's runs were trained on SB3's DummyVecEnv over RandomPathEnv (before
        # the native vector env became the default); kept so that every seed is alike
        vec_env="dummy",
        hyperparams=dict(hyperparams or {}),
    )
    result = train(cfg)
    return {
        "algo": algo,
        "obs": obs,
        "seed": int(seed),
        "model": result.model_path,
        "steps": int(result.steps),
        "train_time": float(result.train_time),
    }


def evaluation_cells(
    agents: Sequence[tuple[str, str, Mapping[str, Any]]],
) -> list[tuple[Any, ...]]:
    """:func:`vpf_gym.experiments.sweep.grid.sweep_cell` arguments for every agent and setting.

    ``agents``: (agent spec, obs type, env kwargs). Settings: the paper path at each of
    :data:`SPEEDS`; at 0.1 m/s with the paper's platform latency (``paper_pc``); the
    :data:`HELD_OUT` random paths at 0.1 m/s. Episodes start from the task's start
    (reset seed 0 on the fixed path): the spread comes from the training seeds.
    """
    cells: list[tuple[Any, ...]] = []
    for agent, obs, kwargs in agents:
        for speed in SPEEDS:
            cells.append((agent, "paper", speed, 0, "none", obs, dict(kwargs)))
        cells.append((agent, "paper", 0.1, 0, "paper_pc", obs, dict(kwargs)))
        random_kwargs = {**kwargs, "path_options": RANDOM_OPTIONS}
        for seed in HELD_OUT:
            cells.append((agent, "random", 0.1, seed, "none", obs, random_kwargs))
    return cells


def setting(row: Mapping[str, Any]) -> str:
    """The evaluation setting of a result row: ``paper 0.1 m/s``, ``... paper_pc``, ``held-out``."""
    if row["path"] == "random":
        return "held-out random x10"
    label = f"paper {row['speed']:g} m/s"
    return label + (f", {row['platform']}" if row["platform"] != "none" else "")


def summarise_seeds(
    rows: Sequence[Mapping[str, Any]], config_of: Mapping[str, str]
) -> list[dict[str, Any]]:
    """Per (configuration, setting): completion rate [Wilson 95 %] over all episodes and,
    per metric, the IQM over seeds of the per-seed mean over *completed* episodes (a run
    that loses the path early has a small IAE) with a 95 % bootstrap interval, so over
    the ``seeds_completing`` seeds with at least one completed episode.

    ``config_of`` maps an agent spec to its configuration label (all seeds of one
    configuration share a label; a reference agent is its own configuration).
    """
    groups: dict[tuple[str, str], dict[str, list[Mapping[str, Any]]]] = {}
    for row in rows:
        key = (config_of[row["agent"]], setting(row))
        groups.setdefault(key, {}).setdefault(row["agent"], []).append(row)
    out = []
    for (config, where), per_agent in groups.items():
        episodes = [r for runs in per_agent.values() for r in runs]
        done = sum(bool(r["completed"]) for r in episodes)
        lo, hi = wilson_interval(done, len(episodes))
        summary: dict[str, Any] = {
            "config": config,
            "setting": where,
            "seeds": len(per_agent),
            # the metrics' IQM is over these: a seed with no completed episode has none
            "seeds_completing": sum(
                any(bool(r["completed"]) for r in runs) for runs in per_agent.values()
            ),
            "episodes": len(episodes),
            "completed": done / len(episodes),
            "completed_ci": (lo, hi),
        }
        for metric in METRICS:
            # over completed episodes: a run that lost the path early has a small IAE
            per_seed = [
                _mean([r[metric] for r in runs if r["completed"]]) for runs in per_agent.values()
            ]
            summary[metric] = iqm(per_seed)
            summary[f"{metric}_ci"] = bootstrap_interval(per_seed)
        out.append(summary)
    return out


def _mean(values: Sequence[float]) -> float:
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return sum(finite) / len(finite) if finite else math.nan


def agent_config(agent: str) -> str:
    """The configuration label of an evaluated agent spec: ``sac:<dir>/sac_gray_seed3.zip``
    -> ``SAC gray 64x48`` (its camera size from :data:`CONFIGS`); a reference agent
    (``fc``) is its own configuration, ``fc (reference)``."""
    algo, sep, model = agent.partition(":")
    if not sep:
        return f"{agent} (reference)"
    stem = os.path.basename(model)
    stem = stem[: -len(".zip")] if stem.endswith(".zip") else stem
    obs = stem.rsplit("_seed", 1)[0][len(algo) + 1 :]
    sizes = {(a, o): size for a, o, _, size in CONFIGS}
    return config_label(algo, obs, sizes.get((algo, obs)))


def merge_rows(
    previous: Sequence[Mapping[str, Any]],
    new: Sequence[Mapping[str, Any]],
    evaluated: Sequence[str] | set[str],
) -> list[Mapping[str, Any]]:
    """Result rows of an evaluation of some configurations merged with an earlier one:
    the ``previous`` rows of every configuration not in ``evaluated`` (labels, as
    :func:`agent_config`), in their order, then the ``new`` rows."""
    keep = [row for row in previous if agent_config(row["agent"]) not in set(evaluated)]
    return [*keep, *new]


def training_entry(
    steps: int, times: Sequence[float], best: str | None, seeds: Sequence[int] | None = None
) -> dict[str, Any]:
    """One configuration's line of the training table: env steps per seed, training wall
    time [s] per seed (median = the middle of the sorted times, min, max) and the
    committed best policy (None: no seed completed every paper setting)."""
    t = sorted(float(x) for x in times)
    entry: dict[str, Any] = {
        "steps": int(steps),
        "train_time_s": {"median": t[len(t) // 2], "min": t[0], "max": t[-1]},
        "best": best,
    }
    if seeds is not None:
        entry["train_time_s"]["per_seed"] = dict(zip([str(s) for s in seeds], times, strict=True))
    return entry


_NO_BEST = "none completed every paper setting"


def training_row(label: str, entry: Mapping[str, Any]) -> str:
    """The Markdown row of :func:`training_entry` (the inverse of :func:`parse_training_table`)."""
    t = entry["train_time_s"]
    return (
        f"| {label} | {entry['steps']} | {t['median']:.0f} ({t['min']:.0f}-{t['max']:.0f}) | "
        f"{entry['best'] or _NO_BEST} |"
    )


def parse_training_table(markdown: str) -> dict[str, dict[str, Any]]:
    """The training table of ``rl.md`` (``| label | steps | median (min-max) | best |``
    rows, as :func:`training_row` writes them) as :func:`training_entry` dicts: how the
    entries of configurations evaluated before ``rl_seeds.json`` carried them are read
    back (their times are the table's whole seconds)."""
    out: dict[str, dict[str, Any]] = {}
    pattern = re.compile(r"^\| (.+?) \| (\d+) \| (\d+) \((\d+)-(\d+)\) \| (.+?) \|$")
    for line in markdown.splitlines():
        m = pattern.match(line.strip())
        if m:
            label, steps, med, lo, hi, best = m.groups()
            out[label] = {
                "steps": int(steps),
                "train_time_s": {"median": float(med), "min": float(lo), "max": float(hi)},
                "best": None if best == _NO_BEST else best,
            }
    return out


def parse_commands(markdown: str) -> list[str]:
    """The backquoted ``python benchmarks/rl_seeds.py ...`` commands of ``rl.md``'s
    ``Commands:`` line, in order (for results evaluated before ``rl_seeds.json`` named
    them)."""
    line = next((s for s in markdown.splitlines() if s.startswith("Commands:")), "")
    return re.findall(r"`(python benchmarks/rl_seeds\.py [^`]+)`", line)
