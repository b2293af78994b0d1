"""Sweeps on a real local Ray instance (2 workers, no mock): the sequential harness's
numbers, results saved as cells finish, resume, failures recorded, a killed worker,
env ids registered on the workers, and ``vpf-gym sweep`` end to end."""

from __future__ import annotations

import argparse
import json
import math
import os

import pytest
import sweep_cells

from vpf_gym import cli
from vpf_gym.cli.arguments import int_ranges
from vpf_gym.experiments.sweep import CellFailure, SweepError, cell_key, read_results, run_cells
from vpf_gym.experiments.sweep.grid import make_grid, summarise, sweep_cell

WALL_CLOCK = ("compute_median_ms", "compute_p99_ms")  # measured time, differs per run


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray instance with 2 CPUs for the whole module (start-up is seconds)."""
    pytest.importorskip("ray")
    from vpf_gym.experiments.sweep.ray_backend import ray_session

    with ray_session(2) as ray:
        yield ray


def _same(x, y):
    """Equal, bit for bit, or both NaN."""
    return x == y or (math.isnan(x) and math.isnan(y))


def _lines(filename):
    with open(filename, encoding="utf-8") as f:
        return [json.loads(line) for line in f]


def test_int_ranges_and_cell_keys():
    assert int_ranges("0,1,5-7") == [0, 1, 5, 6, 7]
    for bad in ("5-1", "a", ","):
        with pytest.raises(argparse.ArgumentTypeError):
            int_ranges(bad)
    # the same arguments give the same key; a different seed, another
    cell = ("fc", "paper", 0.1, 3, "none", "rgb", {"camera": {"width": 64, "height": 48}})
    assert cell_key(sweep_cell, cell) == cell_key(sweep_cell, tuple(cell))
    assert cell_key(sweep_cell, cell) != cell_key(sweep_cell, (*cell[:3], 4, *cell[4:]))
    assert (
        json.loads(cell_key(sweep_cell, cell))["fn"] == "vpf_gym.experiments.sweep.grid.sweep_cell"
    )


def test_env_ids_are_registered_on_the_workers(ray_local):
    out = run_cells(sweep_cells.where, [(0,), (1,), (2,), (3,)], 2, backend="ray")
    assert all(r["registered"] for r in out)
    assert [r["x"] for r in out] == [0, 1, 2, 3]
    assert all(r["obs_len"] > 0 for r in out)
    assert os.getpid() not in {r["pid"] for r in out}  # they ran on Ray workers


def test_same_numbers_as_the_sequential_harness(ray_local):
    from vpf_gym.experiments.evaluation import run_cell
    from vpf_gym.metrics import episode_metrics

    cells = make_grid(["fc", "pid"], ["paper"], [0.2], [0, 1], obs=["features"])
    on_ray = run_cells(sweep_cell, cells, 2, backend="ray")
    serial = run_cells(sweep_cell, cells, 1, backend="serial")
    for cell, a, b in zip(cells, on_ray, serial, strict=True):
        agent, path, speed, seed, _, obs, _ = cell
        trace, _ = run_cell(agent, {"speed": speed, "path": path, "obs_type": obs}, seed)
        harness = episode_metrics(trace)
        for k, v in harness.items():
            if k not in WALL_CLOCK:
                assert _same(a[k], v) and _same(b[k], v), (cell, k, a[k], b[k], v)
        assert (a["agent"], a["seed"], a["obs"]) == (agent, seed, obs)


def test_results_are_saved_as_cells_finish_and_resume_skips_them(ray_local, tmp_path):
    results = str(tmp_path / "cells.jsonl")
    cells = [(0, results), (1, results)]
    # cell 1 waits until cell 0's line is in the file: saved while the sweep still ran
    assert run_cells(sweep_cells.after_first, cells, 2, results_file=results) == [0, 1]
    assert [r["status"] for r in _lines(results)] == ["ok", "ok"]

    folder = str(tmp_path)
    first = [(x, folder) for x in range(3)]
    assert run_cells(sweep_cells.counted, first, 2, results_file=results) == [0, 1, 4]
    more = [*first, (3, folder)]
    again = run_cells(sweep_cells.counted, more, 2, results_file=results, resume=True)
    assert again == [0, 1, 4, 9]
    runs = {x: len(open(tmp_path / f"runs_{x}").readlines()) for x in range(4)}
    assert runs == {0: 1, 1: 1, 2: 1, 3: 1}  # only the new cell ran on resume
    assert len(_lines(results)) == 4  # appended, not rewritten
    assert set(read_results(results)) == {cell_key(sweep_cells.counted, c) for c in more}


def test_a_failing_cell_is_recorded_with_its_error(ray_local, tmp_path):
    results = str(tmp_path / "cells.jsonl")
    cells = [(x, 2) for x in range(4)]
    out = run_cells(sweep_cells.fail_on, cells, 2, results_file=results, on_error="record")
    assert out[:2] == [0, 1] and out[3] == 9
    assert isinstance(out[2], CellFailure)
    assert out[2].error.startswith("ValueError: cell 2 is broken")
    assert "Traceback" in out[2].error and "fail_on" in out[2].error
    saved = read_results(results)
    assert saved[cell_key(sweep_cells.fail_on, (2, 2))]["status"] == "failed"
    assert sum(r["status"] == "ok" for r in saved.values()) == 3
    # on_error="raise": every other cell still runs and is saved, then one error
    with pytest.raises(SweepError, match=r"1 cell\(s\) failed.*cell 2 is broken"):
        run_cells(sweep_cells.fail_on, cells, 2, results_file=results)
    assert sum(r["status"] == "ok" for r in _lines(results)) == 3


@pytest.mark.parametrize("backend", ["serial", "process", "ray"])
def test_on_result_gets_each_finished_cell_once_the_resumed_ones_first(backend, request, tmp_path):
    if backend == "ray":
        request.getfixturevalue("ray_local")
    results = str(tmp_path / "cells.jsonl")
    run_cells(sweep_cells.fail_on, [(0, 2), (1, 2)], 2, backend=backend, results_file=results)
    seen = []
    cells = [(x, 2) for x in range(5)]
    out = run_cells(
        sweep_cells.fail_on,
        cells,
        2,
        backend=backend,
        results_file=results,
        resume=True,
        on_error="record",
        on_result=lambda i, r: seen.append((i, r)),
    )
    assert seen[:2] == [(0, 0), (1, 1)]  # resumed, before any cell runs
    assert sorted(seen[2:]) == [(3, 9), (4, 16)]  # finished; the failed cell 2 is not passed
    assert isinstance(out[2], CellFailure)


def test_a_killed_worker_loses_no_finished_cell_and_the_sweep_completes(ray_local, tmp_path):
    results = str(tmp_path / "cells.jsonl")
    cells = [(x, str(tmp_path), results) for x in range(6)]
    out = run_cells(sweep_cells.die_once, cells, 2, results_file=results, max_retries=2)
    killed = int((tmp_path / "killed_0").read_text())
    assert [r["x"] for r in out] == list(range(6))
    assert out[0]["pid"] != killed  # cell 0 finished on a new worker
    lines = _lines(results)
    assert len(lines) == 6 and all(r["status"] == "ok" for r in lines)
    # a cell whose worker dies on every attempt is recorded as failed, not dropped
    out = run_cells(
        sweep_cells.always_die, [(7,)], 2, backend="ray", max_retries=1, on_error="record"
    )
    assert isinstance(out[0], CellFailure) and "Worker" in out[0].error


def test_summary_counts_failures_apart():
    cells = [("fc", "paper", 0.1, s, "none", "rgb", {}) for s in range(3)]
    results = [
        {"completed": 1.0, "Z_IAE": 1.0, "theta_IAE": 2.0, "v_TV": 0.1, "omega_TV": 3.0},
        {"completed": 0.0, "Z_IAE": 3.0, "theta_IAE": 4.0, "v_TV": 0.3, "omega_TV": 5.0},
        CellFailure(2, "k", "ValueError: x"),
    ]
    (row,) = summarise(cells, results)
    assert (row["completed"], row["runs"], row["failed_seeds"]) == (1, 2, [2])
    assert row["Z_IAE_median"] == 2.0 and row["Z_IAE_iqr"] == [1.5, 2.5]
    assert row["completion_ci"][0] < 0.5 < row["completion_ci"][1]


def test_cli_sweep_end_to_end(ray_local, tmp_path, capsys):
    out = str(tmp_path / "sweep")
    args = ["sweep", "--agents", "pid,fc", "--paths", "paper", "--speeds", "0.2"]
    args += ["--seeds", "0-1", "--obs", "features", "--workers", "2", "--out", out]
    assert cli.main(args) == 0
    lines = _lines(os.path.join(out, "sweep.jsonl"))
    assert len(lines) == 4 and all(r["status"] == "ok" for r in lines)
    text = open(os.path.join(out, "sweep.md")).read()
    assert "vpf-gym sweep --agents pid,fc --paths paper --speeds 0.2 --seeds 0,1" in text
    for agent in ("pid", "fc"):
        done = sum(r["result"]["completed"] for r in lines if r["result"]["agent"] == agent)
        assert f"| {agent} | paper | 0.2 | none | features | 0,1 | {done:.0f}/2 [" in text
    # --resume: nothing left to run, nothing appended
    assert cli.main([*args, "--resume"]) == 0
    assert len(_lines(os.path.join(out, "sweep.jsonl"))) == 4
    capsys.readouterr()


@pytest.mark.parametrize(
    "extra, phrase",
    [
        (["--agents", "nope"], "unknown agent 'nope'"),
        (["--paths", "moon"], "unknown path 'moon'"),
        (["--platforms", "cray"], "unknown platform 'cray'"),
        (["--obs", "sonar"], "unknown obs 'sonar'"),
    ],
)
def test_cli_sweep_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, phrase):
    assert cli.main(["sweep", "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vpf-gym: error: ") and phrase in err[0]


def test_cli_sweep_bad_seed_range_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", "--seeds", "5-1"])
    assert exc.value.code == 2
    assert "range '5-1' is empty" in capsys.readouterr().err


def test_without_ray_a_process_pool_runs_the_cells_with_a_one_line_note(monkeypatch, caplog):
    from gymnasium.error import DependencyNotInstalled

    from vpf_gym.experiments.sweep import runner

    monkeypatch.setattr(runner, "ray_available", lambda: False)
    with caplog.at_level("WARNING", logger="vpf_gym.experiments.sweep.runner"):
        assert run_cells(sweep_cells.square, [(x,) for x in range(4)], 2) == [0, 1, 4, 9]
    (note,) = [r.getMessage() for r in caplog.records]
    assert "Ray is not installed" in note and "[dist]" in note and "\n" not in note
    with pytest.raises(DependencyNotInstalled, match=r"\.\[dist\]"):
        run_cells(sweep_cells.square, [(1,), (2,)], 2, backend="ray")
