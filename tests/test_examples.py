"""Every script in ``examples/`` runs as a user runs it (a subprocess, from a folder
outside the clone) and prints what its docstring promises. Each takes well under a
minute with the arguments here (the RLlib one has its own venv: test_rllib_example.py).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "examples")


def run_example(name: str, *args: str, cwd: os.PathLike[str]) -> str:
    result = subprocess.run(
        [sys.executable, os.path.join(EXAMPLES, name), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    return result.stdout


def test_every_example_has_a_test():
    tested = {"rllib_ppo.py"}  # tests/test_rllib_example.py, in an RLlib venv
    source = open(__file__, encoding="utf-8").read()
    tested |= set(re.findall(r'run_example\(\s*"(\w+\.py)"', source))
    assert tested == {f for f in os.listdir(EXAMPLES) if f.endswith(".py")}


def test_sb3_ppo_on_the_native_vector_env_is_monitored(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = run_example("sb3_ppo_vector.py", "--steps", "1024", "--envs", "4", cwd=tmp_path)
    trained = re.search(r"trained (\d+) steps; (\d+) monitored episodes", out)
    assert trained and int(trained[1]) >= 1024 and int(trained[2]) > 0, out
    assert re.search(r"over 4 episodes \(0 monitor warnings\)", out), out


def test_a_custom_agent_from_the_task_spec_completes_a_path(tmp_path):
    out = run_example("custom_agent.py", "--path", "s_curve", cwd=tmp_path)
    assert "H = 0.250 m, v = 0.1 m/s, Ts = 0.2 s" in out
    assert "completed: True" in out


def test_a_policy_against_fc_on_the_leaderboard_protocol(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = run_example("policy_vs_fc.py", "--random-paths", "2", cwd=tmp_path)
    rows = {line.split("|")[1].strip(): line for line in out.splitlines()[2:]}
    # FC's paper row is the leaderboard's (benchmarks/results/leaderboard.md)
    board = os.path.join(EXAMPLES, "..", "benchmarks", "results", "leaderboard.md")
    with open(board, encoding="utf-8") as f:
        fc = next(line for line in f if line.startswith("| fc |")).split("|")
    z_iae, omega_tv = fc[4].strip(), fc[6].strip()  # agent, obs, completed, Z_IAE, theta, omega
    assert f"| fc | rgb | True | {z_iae} | {omega_tv} |" in rows["fc"], out
    assert "| ppo:features_best | features | True |" in rows["ppo:features_best"], out
    assert re.search(r"\| \d/2 \[0\.\d\d, \d\.\d\d\] \|", rows["ppo:features_best"]), out


def test_a_robot_dry_run_is_recorded_and_replayed(tmp_path):
    out = run_example("robot_dry_run.py", "--steps", "8", "--out", "dry.npz", cwd=tmp_path)
    assert "recorded 9 frames of 128 x 96 px to dry.npz" in out
    assert "replayed 9 frames to PID; vision estimates equal FC's: True" in out
    assert (tmp_path / "dry.npz").exists()


def test_writing_a_new_path(tmp_path):
    out = run_example("new_path.py", "--out", "arcs.png", cwd=tmp_path)
    assert "arcs: 2.90 m, max |c| 1.40 1/m (hard bounds infeasible for NC/SC" in out
    assert "wave: 2.55 m" in out and "(hard bounds feasible for NC/SC" in out
    assert out.count("FC completed: True") == 2, out
    assert (tmp_path / "arcs.png").stat().st_size > 10_000
