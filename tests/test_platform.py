import json
import types
from importlib import resources

import gymnasium as gym
import numpy as np
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.platform import NO_DELAY, PlatformModel, Work, agent_work, make_platform
from vpf_gym.metrics import episode_metrics

MODEL = PlatformModel(
    name="test_pc",
    per_frame=0.03,
    per_iteration=0.004,
    per_stage=0.01,
    failed_iterations=30,
    per_evaluation=0.002,
)


def report(success, iterations, stages=1):
    return types.SimpleNamespace(success=success, iterations=iterations, stages=stages)


def test_compute_time_prices_the_work():
    assert MODEL.compute_time(Work()) == pytest.approx(0.03)
    assert MODEL.compute_time(Work(iterations=7, stages=2)) == pytest.approx(
        0.03 + 2 * 0.01 + 7 * 0.004
    )
    assert MODEL.compute_time(Work(evaluations=1)) == pytest.approx(0.032)
    # A failed solve runs to the platform solver's iteration limit.
    assert MODEL.compute_time(Work(iterations=7, stages=2, failed=True)) == pytest.approx(
        0.03 + 2 * 0.01 + 30 * 0.004
    )


@pytest.mark.parametrize("spec", ["paper_pc", MODEL])
def test_an_infeasible_solve_costs_more_than_a_feasible_one(spec):
    model = make_platform(spec)
    for iterations in (0, 3, 10):
        ok = model.compute_time(Work(iterations=iterations, stages=1))
        failed = model.compute_time(Work(iterations=iterations, stages=1, failed=True))
        assert failed > ok


def test_agent_work_reads_the_solver_report_or_counts_one_evaluation():
    assert agent_work(object()) == Work(evaluations=1)
    assert agent_work(types.SimpleNamespace(last_report=None)) == Work()
    nmpc = types.SimpleNamespace(last_report=report(True, 4, 2))
    assert agent_work(nmpc) == Work(iterations=4, stages=2)
    nmpc.last_report = report(False, -1)  # an exception inside the solver
    assert agent_work(nmpc) == Work(stages=1, failed=True)
    nmpc.last_report = report(True, -1)
    with pytest.raises(ValueError, match="could not count them"):
        agent_work(nmpc)


def test_agent_work_of_real_agents():
    env = gym.make("VisualPathFollow-v1", obs_type="features")
    pid = make_agent("pid", env)
    assert agent_work(pid) == Work(evaluations=1)
    nc = make_agent("nc", env)
    # |theta_r| near its bound on a sharp curve: NC's hard constraints are infeasible
    # (c > sin(0.3) / H ~ 1.18 1/m, see DESIGN.md); a gentle error is solved.
    for features, failed in (([0.02, 0.1, 0.5], False), ([0.045, 0.29, 3.0], True)):
        nc.predict(np.array([*features, 0.1, 0.0], np.float32), episode_start=np.array([True]))
        work = agent_work(nc)
        assert work.failed is failed and work.stages == 1 and work.evaluations == 0
        assert work.iterations == nc.last_report.iterations >= 1


def test_compute_time_beyond_the_period_drops_frames_through_run_episode():
    env = gym.make("VisualPathFollow-v1", path="line", obs_type="features")
    agent = make_agent("pid", env)
    slow = {"name": "slow", "per_frame": 0.2, "per_evaluation": 0.05}  # 0.25 s a decision
    trace = run_episode(env, agent, seed=0, max_steps=10, platform=slow)
    assert len(trace) == 1 + 10 * 2  # each decision misses one frame
    decision = trace["decision"]
    assert decision.tolist() == [1.0] + [0.0, 1.0] * 10
    assert np.allclose(trace["time"], 0.2 * np.arange(21))
    rows = decision[1:] > 0.5
    assert np.allclose(trace["platform_time"][1:][rows], 0.25)
    assert np.allclose(trace["compute_delay"][1:][rows], 0.25)
    assert np.all(trace["frames_dropped"][1:][rows] == 1)
    m = episode_metrics(trace)
    assert m["steps"] == 20 and m["frames_dropped"] == 10
    assert env.unwrapped.compute_delay == 0.0  # the env's own delay is restored


def test_platform_none_gives_zero_delay():
    def run(platform):
        env = gym.make("VisualPathFollow-v1", path="s_curve", obs_type="features")
        return run_episode(env, make_agent("sc", env), seed=1, max_steps=15, platform=platform)

    plain, none = run(None), run("none")
    assert make_platform(None) is NO_DELAY and make_platform("none") is NO_DELAY
    assert np.all(none["platform_time"] == 0.0) and np.all(none["compute_delay"][1:] == 0.0)
    assert "platform_time" not in plain
    for key in ("time", "x", "y", "Z", "theta_r", "omega_cmd"):
        assert np.array_equal(plain[key], none[key])


def test_paper_pc_comes_from_the_package_data():
    fitted = json.loads(
        resources.files("vpf_gym").joinpath("paper_fit.json").read_text(encoding="utf-8")
    )["platform"]
    model = make_platform("paper_pc")
    assert model.name == "paper_pc"
    for key, value in fitted.items():
        assert getattr(model, key) == value


def test_missing_fit_file_raises_a_clear_error(monkeypatch):
    from vpf_gym import paper_fit

    monkeypatch.setattr(paper_fit, "FIT_FILE", "no_such_fit.json")
    with pytest.raises(FileNotFoundError, match=r"no_such_fit\.json \(written by benchmarks"):
        make_platform("paper_pc")


def test_bad_platform_specs_raise():
    with pytest.raises(ValueError, match="unknown platform 'laptop'; allowed: none, paper_pc"):
        make_platform("laptop")
    with pytest.raises(TypeError, match="unknown PlatformModel key"):
        make_platform({"per_frame": 0.01, "per_frmae": 0.02})
    with pytest.raises(ValueError, match=r"PlatformModel.per_iteration must be in \[0.0, inf\)"):
        make_platform({"per_iteration": -0.001})
    with pytest.raises(ValueError, match=r"PlatformModel\.per_frame"):
        PlatformModel(per_frame=float("nan"))
    with pytest.raises(ValueError, match="name must be a non-empty str"):
        PlatformModel(name="")
    with pytest.raises(TypeError, match="platform must be a name"):
        make_platform(0.2)
    with pytest.raises(ValueError, match=r"Work\.iterations must be an int >= 0"):
        Work(iterations=-1)
    env = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="needs an env with a compute_delay"):
        run_episode(env, make_agent("pid", gym.make("VisualPathFollow-v1")), platform=MODEL)
