"""The first hour's error reports (issue 24), each through the real entry point.

Every test runs ``python -m vpf_gym.cli`` in a subprocess, as a user's shell would: bad
input is one line on stderr and exit 2, Ctrl-C during a sweep is exit 130 with the
line that says how many cells are saved, and no traceback anywhere.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PPO_STATE = os.path.join(ROOT, "models", "ppo_features.zip")  # trained on obs "state"


def run_cli(*args: str, cwd: str | os.PathLike[str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vpf_gym.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def one_line(result: subprocess.CompletedProcess) -> str:
    """The only line on stderr, with exit 2 and no traceback."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_a_negative_seed_is_one_line_not_a_gymnasium_traceback(tmp_path):
    line = one_line(run_cli("run", "--seed", "-1", "--max-steps", "2", "--out", str(tmp_path)))
    assert line == "vpf-gym run: error: argument --seed: must be an integer >= 0, got -1"
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["--speed", "-1"], "vpf-gym run: error: argument --speed: must be a number > 0, got -1"),
        (
            ["--obs", "depth"],
            "vpf-gym run: error: argument --obs: invalid choice: 'depth' (choose from "
            "'rgb', 'gray', 'features', 'state', 'dict')",
        ),
        (["--no-such-flag"], "vpf-gym: error: unrecognized arguments: --no-such-flag"),
    ],
)
def test_argparse_errors_are_one_line_without_the_usage_block(tmp_path, args, line):
    assert one_line(run_cli("run", *args, "--out", str(tmp_path))) == line


def test_a_missing_subcommand_is_one_line():
    line = one_line(run_cli())
    assert line.startswith("vpf-gym: error: the following arguments are required: command")


@pytest.mark.parametrize("speed", ["5", "100"])
def test_both_too_fast_speeds_name_the_same_limit(tmp_path, speed):
    line = one_line(run_cli("run", "--speed", speed, "--max-steps", "2", "--out", str(tmp_path)))
    limit = "TaskConfig.speed must be in (0, robot.v_max = 0.3] m/s"
    assert line == f"vpf-gym: error: {limit}, got {speed}"


def test_bench_speeds_beyond_the_robot_are_refused_before_anything_runs(tmp_path):
    line = one_line(run_cli("bench", "paper", "--speeds", "0.1,5", "--out", str(tmp_path)))
    assert line.endswith("robot.v_max = 0.3] m/s, got 5")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("args", "flags"),
    [
        (["--agents", "foo"], "--agents applies"),
        (["--delays", "0.1"], "--delays applies"),
        (["--agents", "pid", "--delays", "0"], "--agents and --delays apply"),
    ],
)
def test_bench_paper_refuses_the_latency_only_flags(tmp_path, args, flags):
    result = run_cli("bench", "paper", *args, "--seeds", "1", "--out", str(tmp_path))
    assert one_line(result) == (
        f"vpf-gym: error: {flags} to 'bench latency' only; 'bench paper' runs the paper's NC, "
        "SC and FC without delay (vpf-gym sweep runs other agents)"
    )
    assert not list(tmp_path.iterdir())


def test_evaluate_gives_each_agent_its_own_observation_type(tmp_path):
    pytest.importorskip("stable_baselines3")
    common = ["--paths", "line", "--speeds", "0.1", "--seeds", "0"]
    mixed = run_cli(
        "evaluate", "--agents", f"pid,ppo:{PPO_STATE}", *common, "--out", str(tmp_path / "a")
    )
    assert mixed.returncode == 0, mixed.stderr
    alone = run_cli("evaluate", "--agents", "pid", *common, "--out", str(tmp_path / "b"))
    assert alone.returncode == 0, alone.stderr

    def rows(folder: str) -> dict[str, dict[str, str]]:
        with open(tmp_path / folder / "evaluation.csv", encoding="utf-8") as f:
            return {r["agent"]: r for r in csv.DictReader(f)}

    both, pid = rows("a"), rows("b")
    assert both["pid"]["obs"] == "rgb" and both[f"ppo:{PPO_STATE}"]["obs"] == "state"
    # PID beside a state policy runs exactly as it runs alone (from camera images)
    assert both["pid"]["omega_TV"] == pid["pid"]["omega_TV"]
    assert both["pid"]["Z_IAE"] == pid["pid"]["Z_IAE"]
    # and --obs for every agent still refuses a policy trained on another type
    line = one_line(
        run_cli("evaluate", "--agents", f"pid,ppo:{PPO_STATE}", "--obs", "rgb", *common)
    )
    assert "was trained on --obs state (its JSON sidecar), not --obs rgb" in line


def test_help_texts_describe_the_command_and_show_defaults_as_typed():
    evaluate = run_cli("evaluate", "--help").stdout
    assert "each agent sees its own" in " ".join(evaluate.split()).lower()
    sweep = run_cli("sweep", "--help").stdout
    assert "%%" not in sweep and "Wilson 95 % interval" in " ".join(sweep.split())
    bench = " ".join(run_cli("bench", "--help").stdout.split())
    assert "(default: 0.05,0.1,0.2)" in bench and "(default: 0,0.1,0.2,0.3,0.4,0.6)" in bench
    assert "[" not in bench.partition("options:")[2].replace("[m/s]", "").replace("[s]", "")


def _interactive_sigint() -> None:
    # a shell starting the tests in the background hands them SIGINT ignored; a user's
    # terminal does not: give the command Python's own Ctrl-C handling
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("backend", ["auto", "process"])
def test_ctrl_c_during_a_sweep_says_what_is_saved_and_resume_finishes_it(tmp_path, backend):
    if backend == "auto":
        pytest.importorskip("ray")  # auto: Ray, the dist extra, as in CI
    out = tmp_path / "sweep"
    grid = ["--agents", "pid", "--paths", "line", "--speeds", "0.1", "--seeds", "0-39"]
    grid += ["--obs", "state", "--workers", "2", "--backend", backend, "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "vpf_gym.cli", "sweep", *grid],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: Ctrl-C reaches the whole group
        preexec_fn=_interactive_sigint,
    )
    results = out / "sweep.jsonl"
    deadline = time.monotonic() + 120
    try:
        # the event: the first finished cell is on disk
        while not (results.exists() and results.read_text(encoding="utf-8").count("\n") >= 1):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no cell finished in 120 s"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    saved = sum(json.loads(line)["status"] == "ok" for line in results.read_text().splitlines())
    assert 1 <= saved < 40
    last = [line for line in stderr.splitlines() if line.strip()][-1]
    assert last == (
        f"vpf-gym: interrupted: {saved} of 40 cells saved in {results}; rerun the same "
        "command with --resume to run the others"
    )
    resumed = run_cli("sweep", *grid, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    keys = {json.loads(line)["key"] for line in results.read_text().splitlines()}
    assert len(keys) == 40  # nothing lost, nothing twice
