"""The paper experiment over seeds: schema, determinism across workers, the setup's inputs."""

import itertools
import json
import math

import gymnasium as gym
import pytest

import vpf_gym  # noqa: F401
from vpf_gym.agents.registry import make_agent
from vpf_gym.experiments.evaluation import run_episode
from vpf_gym.experiments.latency import latency_cell
from vpf_gym.experiments.latency import summarise as summarise_latency
from vpf_gym.experiments.paper import median_run, paper_cell, run_paper
from vpf_gym.experiments.paper_setup import PaperSetup
from vpf_gym.experiments.platform import make_platform
from vpf_gym.metrics import episode_metrics

SETUP = PaperSetup.fitted()


def test_a_cell_is_the_plain_episode_with_the_setups_inputs():
    row = paper_cell("FC", 0.2, "zero", 3, SETUP)
    env = gym.make("VisualPathFollow-v1", **SETUP.env_kwargs(0.2))
    agent = make_agent("fc", env, **SETUP.agent_kwargs("FC", "zero"))
    trace = run_episode(env, agent, seed=3, platform=make_platform(SETUP.platform))
    m = episode_metrics(trace)
    for key in ("Z_IAE", "theta_IAE", "v_TV", "omega_TV", "completed", "steps"):
        assert row[key] == m[key]
    assert row["trace"]["Z"] == trace["Z"].tolist()


def test_run_paper_schema_and_same_numbers_on_one_or_two_workers(tmp_path):
    kwargs = {"seeds": [0, 1], "speeds": (0.2,), "references": ("zero",), "setup": SETUP}
    one = run_paper(str(tmp_path / "one"), workers=1, **kwargs)
    two = run_paper(str(tmp_path / "two"), workers=2, **kwargs)
    assert one == two
    rows = json.loads((tmp_path / "two" / "paper.json").read_text())["rows"]
    assert [r["agent"] for r in rows] == ["NC", "SC", "FC"]
    for r in rows:
        assert r["seeds"] == [0, 1] and r["reference"] == "zero" and r["speed"] == 0.2
        lo, hi = r["completion_ci"]
        assert 0.0 <= lo <= r["completion_rate"] <= hi <= 1.0
        for k in ("Z_IAE", "theta_IAE", "v_TV", "omega_TV"):
            q25, q75 = r[f"{k}_iqr"]
            assert q25 <= r[f"{k}_median"] <= q75
        assert "time_to_loss_median" in r
        for k in ("Z_IAE", "theta_IAE", "v_TV", "omega_TV"):
            assert r[f"{k}_cv"] >= 0.0  # the spread over the seeds
        assert r["violating_runs"] in (0, 1, 2) and r["violation_samples_median"] >= 0
        assert 0.0 <= r["relaxation_share_median"] <= 1.0
        assert r["agent"] == "FC" or r["relaxation_share_median"] == 0.0
        assert r["frames_dropped_median"] >= 0 and r["curvature_error_rms_median"] > 0
        assert 0.0 < r["limit_use_median"]
    assert (tmp_path / "two" / "paper_v0.2.png").stat().st_size > 10_000
    assert "Table 3" in (tmp_path / "two" / "paper.md").read_text()


def test_each_speeds_figure_is_written_once_its_cells_are_in(tmp_path, monkeypatch):
    from vpf_gym.experiments import paper as paper_experiment

    drawn = []
    monkeypatch.setattr(
        paper_experiment,
        "plot_speed",
        lambda runs, v, ref, path, filename: drawn.append((v, ref, [r["i"] for r in runs])),
    )
    grid = itertools.product(("zero", "equilibrium"), (0.1, 0.2), ("NC", "FC"), (0, 1))
    cells = [(agent, v, ref, seed, SETUP) for ref, v, agent, seed in grid]
    figures = paper_experiment._FiguresAsReady(cells, "zero", None, str(tmp_path))
    first_speed = [i for i, c in enumerate(cells) if c[1] == 0.1 and c[2] == "zero"]
    for i in reversed(first_speed):
        assert not drawn
        figures.add(i, {"i": i})
    assert drawn == [(0.1, "zero", first_speed)]  # in cell order, as soon as the last is in
    for i in range(len(cells)):
        if i not in first_speed:
            figures.add(i, {"i": i})
    assert [d[0] for d in drawn] == [0.1, 0.2]  # one figure per speed, none for "equilibrium"


def test_seeds_spread_the_start_pose_within_a_few_mm_and_mrad():
    env = gym.make("VisualPathFollow-v1", **{**SETUP.env_kwargs(0.1), "obs_type": "features"})
    starts = [env.reset(seed=s)[1] for s in range(6)]
    assert len({round(i["Z"], 9) for i in starts}) == 6  # each seed its own start
    assert max(abs(i["Z"]) for i in starts) <= SETUP.start_offset + 1e-6
    assert max(abs(i["theta_r"]) for i in starts) <= SETUP.start_heading + 1e-6


def test_median_run_is_the_middle_one():
    runs = [{"Z_IAE": z, "seed": s} for s, z in enumerate([3.0, 1.0, 2.0, 5.0])]
    assert median_run(runs)["Z_IAE"] == 2.0


def test_latency_cell_drops_frames_and_summary_counts_rates():
    slow = latency_cell("pid", 0.1, 0.45, 0, SETUP)
    assert slow["frames_dropped"] > 0
    fast = latency_cell("pid", 0.1, 0.0, 0, SETUP)
    assert fast["frames_dropped"] == 0
    rows = summarise_latency([slow, fast, {**fast, "seed": 1, "completed": 0.0}])
    by_delay = {r["delay"]: r for r in rows}
    assert by_delay[0.0]["completion_rate"] == pytest.approx(fast["completed"] / 2)
    assert by_delay[0.0]["seeds"] == [0, 1]


def test_setup_rejects_bad_inputs():
    with pytest.raises(ValueError, match="on_failure must be one of"):
        SETUP.replace(on_failure="hold")
    with pytest.raises(ValueError, match="curvature_scale must be in"):
        SETUP.replace(curvature_scale=math.inf)
    with pytest.raises(ValueError, match="variant must be one of"):
        SETUP.agent_kwargs("XC", "zero")


class _Bias:
    """A ``configure`` hook: the agent reads every curvature ``bias`` [1/m] too high."""

    def __init__(self, bias: float) -> None:
        self.bias = bias

    def __call__(self, agent, seed):
        import dataclasses

        read = agent.reader
        agent.reader = lambda obs: dataclasses.replace(
            read(obs), curvature=read(obs).curvature + self.bias
        )


def test_configure_changes_what_the_agents_read_and_the_error_shows_it():
    plain = paper_cell("FC", 0.2, "zero", 1, SETUP)
    biased = paper_cell("FC", 0.2, "zero", 1, SETUP, _Bias(0.5))
    shift = biased["curvature_error_mean"] - plain["curvature_error_mean"]
    assert shift == pytest.approx(0.5, abs=0.1)  # the trajectories differ a little
    assert biased["Z_IAE"] != plain["Z_IAE"]
