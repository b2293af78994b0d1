"""Agents that install: the distilled FC and the leaderboard's best RL policies are
package data, inference-only, load by name, act exactly as their training files, and
run from a wheel installed outside the clone."""

from __future__ import annotations

import glob
import importlib.util
import json
import os
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym
from vpf_gym.agents.distilled import DEFAULT_WEIGHTS
from vpf_gym.agents.registry import make_agent, parse_policy_name
from vpf_gym.rl.policy_io import SHIPPED_DIR, shipped_policies

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.dirname(os.path.abspath(vpf_gym.__file__))


def _export_script():
    spec = importlib.util.spec_from_file_location(
        "export_agents", os.path.join(ROOT, "benchmarks", "export_agents.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_shipped_weights_live_in_the_package():
    assert os.path.commonpath([DEFAULT_WEIGHTS, PACKAGE]) == PACKAGE
    assert os.path.exists(DEFAULT_WEIGHTS)
    assert SHIPPED_DIR.startswith(PACKAGE) and shipped_policies()


def test_the_shipped_policies_are_the_leaderboards_best_per_observation_type():
    export = _export_script()
    rows = export.leaderboard_rows(os.path.join(ROOT, "benchmarks/results/leaderboard.md"))
    picks = export.best_policies(rows)
    want = {os.path.splitext(os.path.basename(r["agent"]))[0] for r in picks.values()}
    assert set(shipped_policies()) == want
    for obs, row in picks.items():
        stem = os.path.splitext(os.path.basename(row["agent"]))[0]
        with open(os.path.join(SHIPPED_DIR, stem + ".json"), encoding="utf-8") as f:
            meta = json.load(f)
        assert meta["env"]["obs_type"] == obs and meta["inference_only"] is True
        assert meta["source"] == row["agent"].partition(":")[2]


def test_names_resolve_to_shipped_files_and_paths_stay_paths():
    assert parse_policy_name("ppo:features_best") == ("ppo", "features_best")
    assert parse_policy_name("ppo_features_best") == (None, "ppo_features_best")
    assert parse_policy_name("fc") is None and parse_policy_name("nosuch") is None
    assert parse_policy_name("models/x.zip") == (None, "models/x.zip")
    from vpf_gym.agents.registry import policy_spec

    with pytest.raises(FileNotFoundError, match=r"no shipped policy 'nosuch' \(shipped: ppo:"):
        policy_spec("ppo:nosuch")
    assert policy_spec("ppo:features_best").obs_type == "features"  # the sidecar, no torch


@pytest.mark.parametrize("stem", sorted(shipped_policies()))
def test_a_shipped_policy_acts_as_its_training_file_without_optimizer_state(stem):
    torch = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    saved = torch.load(shipped_policies()[stem], map_location="cpu", weights_only=False)
    assert set(saved) == {"state_dict", "data"}  # SB3's policy.save: no optimizer
    assert not any("optimizer" in key for key in saved["state_dict"])
    with open(os.path.join(SHIPPED_DIR, stem + ".json"), encoding="utf-8") as f:
        meta = json.load(f)
    with zipfile.ZipFile(os.path.join(ROOT, meta["source"])) as z:
        assert "policy.optimizer.pth" in z.namelist()  # what the training file has more

    algo = meta["algo"]
    env_kwargs = {"obs_type": meta["env"]["obs_type"], "path": "paper"}
    if meta["env"]["camera_size"]:
        w, h = meta["env"]["camera_size"]
        env_kwargs["camera"] = {"width": w, "height": h}
    env = gym.make("VisualPathFollow-v1", **env_kwargs)
    shipped = make_agent(f"{algo}:{stem.partition('_')[2]}", env)
    trained = make_agent(f"{algo}:{os.path.join(ROOT, meta['source'])}", env)
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(10):
        a, _ = shipped.predict(obs, deterministic=True)
        b, _ = trained.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a, b)
        actions.append(a)
        obs, *_ = env.step(a)
    env.close()
    assert np.ptp(np.array(actions)) > 0  # the policy acts, it does not hold one value


@pytest.mark.slow
def test_a_wheel_installed_outside_the_clone_runs_the_shipped_agents(tmp_path):
    """Build the wheel, install it (no deps: they are this venv's) into a fresh venv and
    run ``vpf-gym run`` with the distilled FC and a shipped PPO policy by name from a
    folder outside the clone."""
    pytest.importorskip("stable_baselines3")
    wheels = tmp_path / "wheels"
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
            str(wheels),
            ROOT,
        ],
        check=True,
    )
    (wheel,) = glob.glob(str(wheels / "*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert "vpf_gym/data/distilled_fc.npz" in names
    assert {f"vpf_gym/data/policies/{s}.pt" for s in shipped_policies()} <= names
    assert not any(n.startswith(("models/", "tests/")) for n in names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    # the dependencies (numpy, torch, SB3, ...) are this venv's: a .pth file puts its
    # site-packages after the fresh venv's own, where the wheel's vpf_gym goes
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    ours = [p for p in sys.path if p.endswith("site-packages") and os.path.isdir(p)]
    with open(os.path.join(site, "deps_of_the_test_venv.pth"), "w", encoding="utf-8") as f:
        f.write("\n".join(ours) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", wheel],
        check=True,
    )
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    where = subprocess.run(
        [str(python), "-c", "import vpf_gym; print(vpf_gym.__file__)"],
        capture_output=True,
        text=True,
        check=True,
        cwd=outside,
    ).stdout.strip()
    assert where.startswith(site), where  # the installed wheel, not the clone
    for agent in ("distilled_fc", "ppo:features_best"):
        result = subprocess.run(
            [
                str(venv / "bin" / "vpf-gym"),
                "run",
                "--agent",
                agent,
                "--path",
                "paper",
                "--speed",
                "0.1",
                "--max-steps",
                "5",
                "--out",
                "out",
            ],
            capture_output=True,
            text=True,
            cwd=outside,
            timeout=300,
        )
        assert result.returncode == 1, result.stderr  # 1: stopped by --max-steps
        assert "stopped by --max-steps after 1.0 s" in result.stdout, result.stdout
        assert len(list((outside / "out").glob("*.png"))) >= 1
