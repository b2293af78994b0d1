"""The seed study's bookkeeping (vpf_gym.rl.seeds): picking configurations, merging a
partial evaluation with the committed one, the training table. No training here."""

from __future__ import annotations

import json
import os

import pytest

from vpf_gym.rl import TrainConfig, default_hyperparams, steps_to_train
from vpf_gym.rl.seeds import (
    CONFIGS,
    HYPERPARAMS,
    agent_config,
    config_label,
    merge_rows,
    parse_commands,
    parse_training_table,
    select_configs,
    summarise_seeds,
    training_entry,
    training_row,
)

RESULTS = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results")


def test_select_configs_picks_by_algo_and_obs_in_configs_order():
    assert select_configs(None) == select_configs("all") == select_configs("") == CONFIGS
    assert select_configs("sac:gray") == (("sac", "gray", 30_000, (64, 48)),)
    picked = select_configs("sac:gray, ppo:state")
    assert [(a, o) for a, o, _, _ in picked] == [("ppo", "state"), ("sac", "gray")]
    with pytest.raises(ValueError, match=r"'sac:rgb'.*choose from"):
        select_configs("sac:rgb,ppo:state")


def test_sac_gray_trains_a_quarter_of_the_updates_and_the_defaults_stay():
    assert HYPERPARAMS == {("sac", "gray"): {"train_freq": 4, "gradient_steps": 1}}
    assert default_hyperparams("sac", "gray")["train_freq"] == 1  # the CLI's default
    cfg = TrainConfig(
        algo="sac", obs_type="gray", steps=30_000, hyperparams=HYPERPARAMS[("sac", "gray")]
    )
    assert cfg.params["train_freq"] == 4 and cfg.params["batch_size"] == 64
    assert steps_to_train(cfg) == (30_000, 4)


def test_agent_config_names_seeds_and_references_as_the_tables_do():
    assert agent_config("sac:runs/x/sac_gray_seed3/sac_gray_seed3.zip") == "SAC gray 64x48"
    assert agent_config("ppo:runs/rl_seeds/ppo_state_seed0/ppo_state_seed0.zip") == "PPO state"
    assert agent_config("fc") == "fc (reference)"
    assert config_label("ppo", "gray", (64, 48)) == "PPO gray 64x48"


def _row(agent: str, completed: bool = True, z: float = 1.0) -> dict:
    return {
        "agent": agent,
        "path": "paper",
        "speed": 0.1,
        "platform": "none",
        "completed": completed,
        "Z_IAE": z,
        "theta_IAE": 2.0,
        "omega_TV": 3.0,
    }


def test_merge_replaces_the_evaluated_configurations_and_keeps_the_others():
    old_sac = "sac:runs/old/sac_gray_seed0/sac_gray_seed0.zip"
    previous = [
        _row("ppo:runs/a/ppo_state_seed0/ppo_state_seed0.zip", z=0.2),
        _row("fc", z=0.9),
        _row(old_sac, z=5.0),
        _row("ppo:runs/a/ppo_state_seed1/ppo_state_seed1.zip", z=0.4),
    ]
    new = [_row(f"sac:runs/b/sac_gray_seed{s}/sac_gray_seed{s}.zip", s > 0, 1.0) for s in (0, 1)]
    rows = merge_rows(previous, new, {"SAC gray 64x48"})
    assert rows == [previous[0], previous[1], previous[3], *new]
    summary = summarise_seeds(rows, {r["agent"]: agent_config(r["agent"]) for r in rows})
    by_config = {s["config"]: s for s in summary}
    assert set(by_config) == {"PPO state", "fc (reference)", "SAC gray 64x48"}
    assert by_config["PPO state"]["seeds"] == 2
    assert by_config["SAC gray 64x48"]["seeds"] == 2
    assert by_config["SAC gray 64x48"]["completed"] == 0.5
    assert by_config["SAC gray 64x48"]["seeds_completing"] == 1  # its metrics: one seed's
    assert by_config["SAC gray 64x48"]["Z_IAE_ci"] == (1.0, 1.0)
    # the references re-evaluated too: their old rows go
    assert merge_rows(previous, new, {"SAC gray 64x48", "fc (reference)"})[:2] == [
        previous[0],
        previous[3],
    ]


def test_training_rows_round_trip_through_the_markdown():
    entry = training_entry(30_000, [512.3, 498.0, 611.7, 505.2, 530.9], None, seeds=range(5))
    assert entry["train_time_s"]["median"] == 512.3
    assert entry["train_time_s"]["per_seed"]["2"] == 611.7
    row = training_row("SAC gray 64x48", entry)
    assert row == "| SAC gray 64x48 | 30000 | 512 (498-612) | none completed every paper setting |"
    back = parse_training_table("text\n" + row + "\n| a | b |\n")
    assert list(back) == ["SAC gray 64x48"] and back["SAC gray 64x48"]["best"] is None
    assert training_row("SAC gray 64x48", back["SAC gray 64x48"]) == row
    best = {**entry, "best": "models/sac_gray_best.zip (seed 1)"}
    assert parse_training_table(training_row("X", best))["X"]["best"] == best["best"]
    line = "Commands: `python benchmarks/rl_seeds.py train --seeds 0-4`, then `python x`."
    assert parse_commands("a\n" + line) == ["python benchmarks/rl_seeds.py train --seeds 0-4"]


def test_the_committed_training_table_is_rl_seeds_json_s():
    with open(os.path.join(RESULTS, "rl_seeds.json"), encoding="utf-8") as f:
        results = json.load(f)
    with open(os.path.join(RESULTS, "rl.md"), encoding="utf-8") as f:
        markdown = f.read()
    assert parse_training_table(markdown) == {
        label: {**entry, "train_time_s": _rounded(entry["train_time_s"])}
        for label, entry in results["training"].items()
    }
    labels = {agent_config(row["agent"]) for row in results["runs"]}
    assert set(results["commands"]) == labels
    assert {s["config"] for s in results["summary"]} == labels
    assert set(results["training"]) == {c for c in labels if not c.endswith("(reference)")}


def _rounded(times: dict) -> dict:
    return {k: float(round(v)) for k, v in times.items() if k != "per_seed"}
