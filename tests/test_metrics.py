import math

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.metrics import Trace, curvature_error, episode_metrics, iae, total_variation


def test_iae_and_tv_against_hand_computed_series():
    assert iae([0.1, -0.2, 0.3], dt=0.2) == pytest.approx((0.1 + 0.2 + 0.3) * 0.2)
    assert total_variation([0.0, 1.0, 0.5, 0.5, -1.0]) == pytest.approx(1 + 0.5 + 0 + 1.5)
    assert total_variation([3.0]) == 0.0 and iae([], 0.2) == 0.0


def make_trace() -> Trace:
    trace = Trace(dt=0.2)
    series = [  # (Z, theta_r, v, omega, visible, progress)
        (0.0, 0.0, 0.0, 0.0, 1, 0.0),
        (0.06, 0.1, 0.1, 0.2, 1, 0.1),
        (-0.02, -0.4, 0.1, -0.1, 1, 0.2),
        (0.03, 0.2, 0.1, 0.1, 0, 0.3),
    ]
    for k, (z, th, v, om, vis, prog) in enumerate(series):
        trace.record(
            {
                "time": 0.2 * k,
                "Z": z,
                "theta_r": th,
                "v": v,
                "omega": om,
                "path_visible": vis,
                "progress": prog,
            },
            {"compute_time": 0.001 * k},
        )
    return trace


def test_episode_metrics_of_a_known_trace():
    m = episode_metrics(make_trace())
    assert m["steps"] == 3
    assert m["Z_IAE"] == pytest.approx((0.06 + 0.02 + 0.03) * 0.2)
    assert m["theta_IAE"] == pytest.approx((0.1 + 0.4 + 0.2) * 0.2)
    assert m["Z_sum"] == pytest.approx(0.11)
    assert m["v_TV"] == pytest.approx(0.1)
    assert m["omega_TV"] == pytest.approx(0.2 + 0.3 + 0.2)
    assert m["Z_violations"] == 1 and m["theta_violations"] == 1
    assert m["violation_samples"] == 2  # one row beyond each bound
    assert m["max_abs_Z"] == pytest.approx(0.06)
    assert m["time_to_loss"] == pytest.approx(0.6)
    assert m["compute_median_ms"] == pytest.approx(2.0)
    assert m["frames_dropped"] == 0
    cut = episode_metrics(make_trace(), samples=1)
    assert cut["steps"] == 1 and cut["Z_IAE"] == pytest.approx(0.06 * 0.2)
    assert math.isnan(cut["time_to_loss"])


def test_iae_weighs_each_row_by_the_env_time_it_covers():
    # Rows at 0, 0.2, 0.8, 1.0 s: the third row covers three periods (two frames dropped
    # and not recorded), so its error counts three times.
    trace = Trace(dt=0.2)
    for t, z, vis in ((0.0, 0.0, 1), (0.2, 0.01, 1), (0.8, 0.04, 1), (1.0, 0.02, 0)):
        trace.record({"time": t, "Z": z, "theta_r": -z, "v": 0.1, "omega": z, "path_visible": vis})
    m = episode_metrics(trace)
    assert m["Z_IAE"] == pytest.approx(0.01 * 0.2 + 0.04 * 0.6 + 0.02 * 0.2)
    assert m["theta_IAE"] == pytest.approx(m["Z_IAE"])
    assert m["steps"] == 5 and m["frames_dropped"] == 2
    assert m["time_to_loss"] == pytest.approx(1.0)
    cut = episode_metrics(trace, samples=3)  # time <= 0.6 s: the 0.8 s row is out
    assert cut["steps"] == 1 and cut["Z_IAE"] == pytest.approx(0.01 * 0.2)
    assert iae([0.1, 0.2], [0.2, 0.6]) == pytest.approx(0.02 + 0.12)


def test_trace_has_one_row_per_frame():
    trace = Trace(dt=0.2)
    trace.record({"time": 0.0, "Z": 0.0}, {"compute_time": 0.0})
    skipped = [{"time": 0.2, "Z": 0.01, "pose": [1.0, 2.0, 0.5]}, {"time": 0.4, "Z": 0.02}]
    trace.record(
        {"time": 0.6, "Z": 0.03, "frames_dropped": 2, "skipped_frames": skipped},
        {"compute_time": 0.005, "solver_ok": 1.0},
    )
    assert trace["time"].tolist() == pytest.approx([0.0, 0.2, 0.4, 0.6])
    assert trace["decision"].tolist() == [1.0, 0.0, 0.0, 1.0]
    assert np.isnan(trace["compute_time"][1:3]).all() and trace["compute_time"][3] == 0.005
    # A column first seen late is NaN before; one a row lacks is NaN there.
    assert np.isnan(trace["solver_ok"][:3]).all() and np.isnan(trace["x"][[0, 2, 3]]).all()
    assert trace["x"][1] == 1.0 and trace["frames_dropped"][3] == 2
    assert len({len(v) for v in trace.columns.values()}) == 1
    for name in ("theta_r", "v", "omega"):
        trace.columns[name] = [0.0] * 4
    assert episode_metrics(trace)["frames_dropped"] == 2


def test_metrics_of_a_run_that_drops_frames_equal_those_of_its_full_record():
    # The agent needs 0.45 s a decision: two of every three frames are never processed.
    kwargs = dict(path="paper", speed=0.05, obs_type="features", action_type="wheels")
    env = gym.make("VisualPathFollow-v1", **kwargs)
    delayed = run_episode(
        env, make_agent("pid", env), seed=0, max_steps=60, platform={"per_frame": 0.45}
    )

    # The same run one frame at a time, recording every frame: the previous command
    # (at rest after reset) for two periods, then the new one from 50 ms into the third.
    ref = gym.make("VisualPathFollow-v1", **kwargs)
    agent = make_agent("pid", ref)
    obs, info = ref.reset(seed=0)
    full = Trace(dt=0.2)
    full.record(info)
    agent.reset()
    previous, done = np.zeros(2, np.float32), False
    for k in range(60):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]), deterministic=True)
        for delay, a in ((0.0, previous), (0.0, previous), (0.05, action)):
            ref.set_wrapper_attr("compute_delay", delay)
            obs, _, terminated, truncated, info = ref.step(a)
            full.record(info)
            done = terminated or truncated
            if done:
                break
        previous = action
        if done:
            break

    assert len(delayed) == len(full) > 60  # 20 decisions at least, dropped frames among them
    for key in ("time", "Z", "theta_r", "v", "omega", "x", "y", "path_visible"):
        assert np.array_equal(delayed[key], full[key]), key
    for samples in (None, 60):
        a, b = episode_metrics(delayed, samples), episode_metrics(full, samples)
        assert a["frames_dropped"] == 2 * b["steps"] // 3
        for key in b:
            if key != "frames_dropped":
                assert a[key] == pytest.approx(b[key], rel=1e-12, nan_ok=True), key


def test_harness_is_deterministic_per_seed():
    def once(seed):
        env = gym.make(
            "VisualPathFollow-v1", path="random", speed=0.2, path_options={"length": 1.5}
        )
        trace = run_episode(env, make_agent("fc", env), seed=seed, max_steps=25)
        return {k: v for k, v in trace.columns.items() if k not in ("compute_time", "solve_time")}

    a, b, c = once(5), once(5), once(6)
    assert a == b
    assert a["x"] != c["x"]


def test_make_agent_rejects_unknown_names():
    env = gym.make("VisualPathFollow-v1")
    with pytest.raises(ValueError, match="unknown agent 'mpc'; allowed: nc, sc, fc"):
        make_agent("mpc", env)
    with pytest.raises(ValueError, match="unknown SB3 algorithm 'trpo'"):
        make_agent("trpo:model.zip", env)


def test_trace_records_nmpc_reports():
    env = gym.make("VisualPathFollow-v1", obs_type="features")
    trace = run_episode(env, make_agent("sc", env), seed=0, max_steps=5)
    assert len(trace) == 6 and np.all(np.isfinite(trace["cost"][1:]))
    assert np.all(trace["solve_time"][1:] > 0)


def test_curvature_error_compares_each_reading_with_the_frame_it_read():
    trace = Trace(dt=0.2)
    trace.record({"time": 0.0, "curvature": 1.0})  # the reset's frame
    # decision 1 read the reset's frame (1.0) and saw 1.5; a frame is dropped while it
    # computes; decision 2 read decision 1's frame (2.0) and saw 1.0
    trace.record(
        {"time": 0.4, "curvature": 2.0, "skipped_frames": [{"time": 0.2, "curvature": 9.0}]},
        {"seen_curvature": 1.5},
    )
    trace.record({"time": 0.6, "curvature": 3.0}, {"seen_curvature": 1.0})
    rms, mean = curvature_error(trace)
    assert mean == pytest.approx((0.5 - 1.0) / 2)
    assert rms == pytest.approx(math.sqrt((0.25 + 1.0) / 2))
    assert all(math.isnan(x) for x in curvature_error(make_trace()))  # no readings


def test_frame_agents_record_the_curvature_they_read():
    env = gym.make("VisualPathFollow-v1", obs_type="state", path="paper")
    agent = make_agent("pid", env)
    trace = run_episode(env, agent, seed=0, max_steps=60)
    rms, _ = curvature_error(trace)
    assert np.ptp(trace["curvature"]) > 0.1  # the reading is compared on a curving path
    # the state observation is the truth of its frame (in float32)
    assert rms == pytest.approx(0.0, abs=1e-6)
