"""The ``vpf-gym`` command as a new user meets it: errors, outcomes, files, exit codes.

Most tests run the real entry point in a subprocess (``python -m vpf_gym.cli``).
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from vpf_gym import cli
from vpf_gym.cli import run as cli_run
from vpf_gym.metrics import Trace

MODELS = os.path.join(os.path.dirname(os.path.dirname(__file__)), "models")
PPO_FEATURES = os.path.join(MODELS, "ppo_features.zip")
FAST = ["--path", "line", "--obs", "features", "--max-steps", "3"]


def run_cli(*args: str, cwd: str | os.PathLike[str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vpf_gym.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def assert_one_line_error(result: subprocess.CompletedProcess, *phrases: str) -> str:
    """Exit 2, no traceback, stderr one line 'vpf-gym: error: ...' containing phrases."""
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("vpf-gym: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], result.stderr
    for phrase in phrases:
        assert phrase in errors[0], errors[0]
    return errors[0]


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("args", "phrases"),
    [
        (["--speed", "100"], ["TaskConfig.speed", "100"]),
        (["--path", "nosuchpath"], ["unknown path 'nosuchpath'", "allowed"]),
        (["--agent", "nosuch"], ["unknown agent 'nosuch'", "pid"]),
        (["--camera-size", "0", "0"], ["CameraConfig.width", "got 0"]),
        (["--agent", "ppo:missing.zip"], ["no Stable-Baselines3 model missing.zip"]),
        (["--agent", "trpo:x.zip"], ["unknown SB3 algorithm 'trpo'"]),
    ],
)
def test_run_bad_input_is_one_line_and_exit_2(tmp_path, args, phrases):
    result = run_cli("run", *FAST, *args, "--out", str(tmp_path))
    line = assert_one_line_error(result, *phrases)
    assert "missing.zip.zip" not in line
    assert not list(tmp_path.iterdir()), "nothing written for bad input"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--speed", "-1"], "argument --speed: must be a number > 0, got -1"),
        (["--speed", "0"], "argument --speed: must be a number > 0, got 0"),
        (["--max-steps", "-5"], "argument --max-steps: must be an integer >= 1, got -5"),
        (["--samples", "0"], "argument --samples: must be an integer >= 1, got 0"),
    ],
)
def test_run_rejects_what_makes_no_sense(tmp_path, args, message):
    result = run_cli("run", "--path", "line", *args, "--out", str(tmp_path))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.splitlines()[-1] == f"vpf-gym run: error: {message}"


@pytest.mark.parametrize(
    ("args", "phrases"),
    [
        (["evaluate", "--agents", "nosuch", "--paths", "line"], ["unknown agent 'nosuch'"]),
        (["evaluate", "--agents", "pid", "--paths", "nosuchpath"], ["unknown path"]),
        (["bench", "latency", "--agents", "nosuch", "--seeds", "1"], ["nosuch"]),
        (["train", "--obs", "gray", "--camera-size", "8", "8"], ["36 x 36"]),
        (["calibrate", "--centre", "0.3,0", "--out", "c.json", "nosuch.png"], ["nosuch.png"]),
    ],
)
def test_every_sub_command_reports_bad_input_in_one_line(tmp_path, args, phrases):
    if args[0] == "train":
        pytest.importorskip("stable_baselines3")
    if args[0] in ("evaluate", "bench", "train"):
        args = [*args, "--out", str(tmp_path)]
    assert_one_line_error(run_cli(*args, cwd=tmp_path), *phrases)


def test_bench_and_evaluate_reject_non_positive_speeds(tmp_path):
    for command in (["bench", "paper"], ["evaluate"]):
        result = run_cli(*command, "--speeds", "0.1,0", "--out", str(tmp_path))
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert "--speeds: must be a number > 0, got 0" in result.stderr.splitlines()[-1]


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_shows_the_traceback(tmp_path, where):
    args = ["run", *FAST, "--speed", "100", "--out", str(tmp_path)]
    args = ["--debug", *args] if where == "before" else [*args, "--debug"]
    result = run_cli(*args)
    assert result.returncode == 1
    assert "Traceback" in result.stderr
    assert result.stderr.splitlines()[-1].startswith("ValueError: TaskConfig.speed")


def test_help_documents_the_exit_codes():
    for args in (["run", "--help"], ["--help"]):
        out = run_cli(*args).stdout
        assert "exit codes:" in out
        assert re.search(r"^\s+0\s+the run completed the path", out, re.M), out
        assert re.search(r"^\s+1\s+the path was lost, or not completed", out, re.M), out
        assert re.search(r"^\s+2\s+bad input", out, re.M), out
        assert "--debug" in out


# --------------------------------------------------------------------------- SB3 policies
def test_policy_obs_type_comes_from_its_sidecar(tmp_path):
    pytest.importorskip("stable_baselines3")
    result = run_cli(
        "run",
        "--agent",
        f"ppo:{PPO_FEATURES}",
        "--path",
        "line",
        "--max-steps",
        "3",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 1, result.stderr  # not completed in 3 steps
    first = result.stdout.splitlines()[0]
    assert first == "PPO policy ppo_features on 'line' at v = 0.1 m/s, state obs"
    assert (tmp_path / "ppo_features_line_v0.1.png").exists()


def test_policy_flags_that_contradict_the_sidecar_are_named(tmp_path):
    result = run_cli(
        "run",
        "--agent",
        f"ppo:{PPO_FEATURES}",
        "--obs",
        "rgb",
        "--path",
        "line",
        "--out",
        str(tmp_path),
    )
    assert_one_line_error(result, "trained on --obs state", "not --obs rgb")
    gray = os.path.join(MODELS, "ppo_gray.zip")
    result = run_cli(
        "run",
        "--agent",
        f"ppo:{gray}",
        "--camera-size",
        "128",
        "96",
        "--path",
        "line",
        "--out",
        str(tmp_path),
    )
    assert_one_line_error(result, "64 x 48 px", "--camera-size 128 96")
    result = run_cli(
        "run", "--agent", f"sac:{PPO_FEATURES}", "--path", "line", "--out", str(tmp_path)
    )
    assert_one_line_error(result, "is a PPO policy", "ppo_features.json", "not SAC")


def test_missing_sidecar_and_model_are_named(tmp_path):
    from vpf_gym.agents.registry import policy_spec

    with pytest.raises(FileNotFoundError, match=r"no Stable-Baselines3 model .*nothere\.zip$"):
        policy_spec(f"ppo:{tmp_path / 'nothere.zip'}")
    (tmp_path / "bare.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match=r"bare\.json"):
        policy_spec(str(tmp_path / "bare.zip"))
    (tmp_path / "bare.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"bare\.json is not valid JSON"):
        policy_spec(str(tmp_path / "bare.zip"))


def test_make_agent_checks_the_env_against_the_sidecar():
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.agents.registry import make_agent

    env = gym.make("VisualPathFollow-v1", path="line")  # rgb
    with pytest.raises(ValueError, match=r"trained on obs_type 'state'.*has obs_type 'rgb'"):
        make_agent(f"ppo:{PPO_FEATURES}", env)
    with pytest.raises(ValueError, match="is a PPO policy"):
        make_agent(f"sac:{PPO_FEATURES}", env)
    gray = gym.make("VisualPathFollow-v1", path="line", obs_type="gray")  # 128 x 96
    with pytest.raises(ValueError, match=r"64 x 48 px images.*128 x 96 px"):
        make_agent(os.path.join(MODELS, "ppo_gray.zip"), gray)
    env.close()
    gray.close()


def test_without_the_rl_extra_the_error_says_what_to_install(monkeypatch, capsys):
    import gymnasium as gym

    import vpf_gym  # noqa: F401
    from vpf_gym.agents.registry import make_agent

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails
    env = gym.make("VisualPathFollow-v1", obs_type="state", path="line")
    with pytest.raises(gym.error.DependencyNotInstalled, match=r'pip install "vpf_gym\[rl\]"'):
        make_agent(f"ppo:{PPO_FEATURES}", env)
    env.close()
    # --obs left out: the policy's sidecar names it
    assert cli.main(["run", "--agent", f"ppo:{PPO_FEATURES}", "--path", "line"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vpf-gym: error: loading the policy") and "\n" not in err
    assert err.endswith('pip install "vpf_gym[rl]"')


# --------------------------------------------------------------------------- outcomes
def _read_csv(filename):
    with open(filename, encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def _table_row(stdout: str) -> dict[str, str]:
    lines = [line for line in stdout.splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    values = [c.strip() for c in lines[2].strip("|").split("|")]
    return dict(zip(header, values, strict=True))


def test_completed_run_says_so_and_writes_a_csv_with_units(tmp_path):
    result = run_cli(
        "run", "--agent", "pid", "--path", "line", "--obs", "features", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    last = result.stdout.splitlines()[-1]
    match = re.fullmatch(r"completed the path in (\d+\.\d) s", last)
    assert match, last
    row = _table_row(result.stdout)
    assert row["completed"] == "yes" and row["time_to_loss"] == "-"
    assert "seed" not in result.stdout.splitlines()[0], "a fixed path ignores the seed"

    header, data = _read_csv(tmp_path / "pid_line_v0.1.csv")
    for name in ("time [s]", "Z [m]", "theta_r [rad]", "x [m]", "compute_time [ms]"):
        assert name in header
    col = {name: data[:, k] for k, name in enumerate(header)}
    assert float(match.group(1)) == pytest.approx(col["time [s]"][-1], abs=0.05)
    # compute_time in ms, as the table's median (decision rows after the reset row).
    decisions = col["decision [0/1]"][1:] > 0.5
    median = float(np.median(col["compute_time [ms]"][1:][decisions]))
    assert float(row["compute_median_ms"]) == pytest.approx(median, rel=1e-3)


def test_lost_run_says_when_and_where_and_exits_1(tmp_path):
    result = run_cli(
        "run",
        "--agent",
        "sc",
        "--speed",
        "0.3",
        "--path",
        "paper_sharp",
        "--obs",
        "features",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 1, result.stderr
    last = result.stdout.splitlines()[-1]
    match = re.fullmatch(r"path lost after (\d+\.\d) s at (\d+) % of the path", last)
    assert match, last
    row = _table_row(result.stdout)
    assert row["completed"] == "no"
    header, data = _read_csv(tmp_path / "sc_paper_sharp_v0.3.csv")
    col = {name: data[:, k] for k, name in enumerate(header)}
    lost = int(np.nonzero(col["path_visible [0/1]"][1:] < 0.5)[0][0]) + 1
    assert float(match.group(1)) == pytest.approx(col["time [s]"][lost], abs=0.05)
    assert int(match.group(2)) == round(100 * col["progress [0-1]"][lost])
    assert float(row["time_to_loss"]) == pytest.approx(col["time [s]"][lost], abs=0.05)


def _trace(visible, success=False, terminated=False, truncated=False):
    trace = Trace(dt=0.2)
    for k, vis in enumerate(visible):
        trace.record({"time": 0.2 * k, "progress": 0.1 * k, "path_visible": vis})
    trace.success, trace.terminated, trace.truncated = success, terminated, truncated
    return trace


def test_outcome_sentences():
    assert cli_run._outcome(_trace([1, 1, 1], success=True, terminated=True)) == (
        "completed the path in 0.4 s"
    )
    assert cli_run._outcome(_trace([1, 1, 0], terminated=True)) == (
        "path lost after 0.4 s at 20 % of the path"
    )
    assert cli_run._outcome(_trace([1, 1, 1, 1], truncated=True)) == (
        "not completed: stopped by the env's step limit after 0.6 s at 30 % of the path"
    )
    assert cli_run._outcome(_trace([1, 1])) == (
        "not completed: stopped by --max-steps after 0.2 s at 10 % of the path"
    )


def test_seed_is_in_the_title_only_when_it_matters(tmp_path):
    result = run_cli(
        "run",
        "--agent",
        "pid",
        "--path",
        "random",
        "--obs",
        "features",
        "--seed",
        "3",
        "--max-steps",
        "2",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 1, result.stderr
    assert result.stdout.splitlines()[0].endswith("features obs, seed 3")


def test_agent_labels_are_readable():
    assert cli_run.agent_label("fc") == "FC (feasible NMPC)"
    assert cli_run.agent_label(f"ppo:{PPO_FEATURES}") == "PPO policy ppo_features"
    assert cli_run.agent_label(PPO_FEATURES) == "PPO policy ppo_features"  # algo from sidecar


# --------------------------------------------------------------------------- files
def test_evaluate_prints_where_it_wrote(tmp_path):
    out = tmp_path / "ev"
    result = run_cli(
        "evaluate", "--agents", "pid", "--paths", "line", "--obs", "features", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    stem = os.path.join(str(out), "evaluation")
    assert f"wrote {stem}.md, {stem}.csv and {stem}.json" in result.stdout
    for ext in (".md", ".csv", ".json"):
        assert os.path.exists(stem + ext)


def test_bench_keeps_its_default_output_folder():
    args = cli.build_parser().parse_args(["bench", "paper"])
    assert args.out == os.path.join("vpf_gym_out", "bench")


def test_video_of_the_run(tmp_path):
    import cv2
    import gymnasium as gym

    import vpf_gym  # noqa: F401

    video = tmp_path / "clips" / "run.mp4"
    result = run_cli("run", "--agent", "pid", *FAST, "--video", str(video), "--out", str(tmp_path))
    assert result.returncode == 1, result.stderr
    assert f"wrote {video} (4 frames at 5 fps)" in result.stdout

    env = gym.make("VisualPathFollow-v1", path="line", obs_type="features", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    env.close()
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(5.0)
    cap.release()
    assert len(frames) == 4, "reset plus 3 steps"
    assert frames[0].shape == first.shape
    # The top-down render (lossy MP4): the reset frame matches the env's own render.
    diff = np.abs(frames[0].astype(float) - first.astype(float)).mean()
    assert diff < 8.0, diff


def test_video_file_must_be_mp4(tmp_path):
    result = run_cli("run", *FAST, "--video", str(tmp_path / "x.avi"), "--out", str(tmp_path))
    assert_one_line_error(result, "must end in .mp4")


# --------------------------------------------------------------------------- train
def test_train_rounds_up_visibly_and_the_bar_shows_the_real_total(tmp_path):
    pytest.importorskip("stable_baselines3")
    result = run_cli("train", "--steps", "1024", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert (
        "--steps 1024: rounded up to 2048 steps, a whole number of rollouts of 2048"
        in result.stdout
    )
    meta = json.loads((tmp_path / "ppo_state.json").read_text())  # the default obs type
    assert meta["steps"] == 2048
    totals = {int(t) for t in re.findall(r"\d+/(\d+) \[", result.stderr)}
    assert totals == {2048}, result.stderr[-500:]
    assert "2048/2048" in result.stderr


def test_steps_to_train():
    from vpf_gym.rl import TrainConfig, steps_to_train

    assert steps_to_train(TrainConfig(steps=1024)) == (2048, 2048)  # 4 envs x 512
    assert steps_to_train(TrainConfig(steps=4096)) == (4096, 2048)
    assert steps_to_train(TrainConfig(steps=300, n_envs=1, hyperparams={"n_steps": 256})) == (
        512,
        256,
    )
    assert steps_to_train(TrainConfig(algo="sac", steps=1001)) == (1001, 1)
    assert steps_to_train(TrainConfig(algo="sac", steps=1001, n_envs=2)) == (1002, 2)


# --------------------------------------------------------------------------- the robot
def test_run_on_the_robot_stack_records_and_replays(tmp_path):
    """``--link sim --source sim`` is a dry run of the robot stack; ``--record`` saves
    it and ``--source FILE.npz`` replays it with the same agent."""
    file = str(tmp_path / "dry.npz")
    common = ["--agent", "pid", "--link", "sim", "--max-steps", "4", "--out", str(tmp_path)]
    result = run_cli("run", *common, "--source", "sim", "--record", file)
    assert result.returncode == 1, result.stderr  # 4 steps do not complete a path
    assert "robot link sim" in result.stdout.splitlines()[0]
    assert f"wrote {file} (5 frames)" in result.stdout
    assert os.path.exists(tmp_path / "pid_paper_v0.1.png")
    replay = run_cli("run", *common, "--source", file)
    assert replay.returncode == 1, replay.stderr
    rows = list(csv.DictReader(open(tmp_path / "pid_paper_v0.1.csv", encoding="utf-8")))
    recorded = np.load(file)["Z"]
    assert np.allclose([float(r["Z [m]"]) for r in rows], recorded[: len(rows)], atol=1e-12)


@pytest.mark.parametrize(
    ("args", "phrases"),
    [
        (["--source", "0"], ["--source and --calibration", "need --link"]),
        (["--link", "sim", "--video", "x.mp4"], ["--video", "--record"]),
        (["--link", "sim", "--record", "x.txt"], [".npz file", "x.txt"]),
        (["--link", "sim", "--obs", "state"], ["'state'", "ground truth", "features"]),
        (["--link", "sim", "--source", "nofile.npz"], ["cannot read the recording"]),
        (["--link", "nosuch:port"], ["link"]),
    ],
)
def test_robot_run_bad_input_is_one_line_and_exit_2(tmp_path, args, phrases):
    assert_one_line_error(
        run_cli("run", "--agent", "pid", "--max-steps", "2", "--out", str(tmp_path), *args),
        *phrases,
    )


def test_a_dry_run_of_the_robot_stack_completes_the_path_like_the_simulator(tmp_path):
    """The dry run knows its simulated robot's pose on the path, so it ends at the
    tape's end with the simulator's rule: completed, exit 0 (not "path lost")."""
    result = run_cli(
        "run",
        *("--agent", "pid", "--link", "sim", "--source", "sim"),
        *("--path", "s_curve", "--speed", "0.2", "--out", str(tmp_path)),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "completed the path" in result.stdout


def test_bench_runs_the_webcam_setup_unless_asked_for_the_ideal_camera():
    from vpf_gym.cli import bench_setup, build_parser
    from vpf_gym.experiments.paper_setup import RUN_VARIATION, WEBCAM

    parser = build_parser()
    setup = bench_setup(parser.parse_args(["bench", "paper"]))
    assert setup.webcam == WEBCAM and setup.run_variation == RUN_VARIATION
    ideal = bench_setup(parser.parse_args(["bench", "paper", "--ideal-camera"]))
    assert ideal.webcam is None and ideal.run_variation == {}
    assert ideal.env_kwargs(0.1)["webcam"] == {}
