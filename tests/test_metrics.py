import math

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.evaluation import make_agent, run_episode
from vpf_gym.metrics import Trace, episode_metrics, iae, total_variation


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
    assert m["max_abs_Z"] == pytest.approx(0.06)
    assert m["time_to_loss"] == pytest.approx(0.6)
    assert m["compute_median_ms"] == pytest.approx(2.0)
    cut = episode_metrics(make_trace(), samples=1)
    assert cut["steps"] == 1 and cut["Z_IAE"] == pytest.approx(0.06 * 0.2)
    assert math.isnan(cut["time_to_loss"])


def test_harness_is_deterministic_per_seed():
    def once(seed):
        env = gym.make(
            "VisualPathFollow-v0", path="random", speed=0.2, path_options={"length": 1.5}
        )
        trace = run_episode(env, make_agent("fc", env), seed=seed, max_steps=25)
        return {k: v for k, v in trace.columns.items() if k not in ("compute_time", "solve_time")}

    a, b, c = once(5), once(5), once(6)
    assert a == b
    assert a["x"] != c["x"]


def test_make_agent_rejects_unknown_names():
    env = gym.make("VisualPathFollow-v0")
    with pytest.raises(ValueError, match="unknown agent 'mpc'; allowed: nc, sc, fc"):
        make_agent("mpc", env)
    with pytest.raises(ValueError, match="unknown SB3 algorithm 'trpo'"):
        make_agent("trpo:model.zip", env)


def test_trace_records_nmpc_reports():
    env = gym.make("VisualPathFollow-v0", obs_type="features")
    trace = run_episode(env, make_agent("sc", env), seed=0, max_steps=5)
    assert len(trace) == 6 and np.all(np.isfinite(trace["cost"][1:]))
    assert np.all(trace["solve_time"][1:] > 0)
