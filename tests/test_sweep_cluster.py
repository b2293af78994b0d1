"""``--address``: a sweep joins a Ray cluster started apart from it (``ray start --head``),
as a user with a cluster would, and gives the sequential harness's numbers."""

from __future__ import annotations

import json
import os

import pytest
import sweep_cells

from vpf_gym import cli
from vpf_gym.experiments.sweep import run_cells
from vpf_gym.experiments.sweep.grid import make_grid, sweep_cell

WALL_CLOCK = ("compute_median_ms", "compute_p99_ms")


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster with 2 CPUs in its own process group; its address."""
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    from vpf_gym.experiments.sweep.local_cluster import local_cluster

    # the nodes import the test's cell functions (tests/) like any user module
    with local_cluster(2, pythonpath=[os.path.dirname(__file__)]) as address:
        yield address


def test_cells_run_on_the_clusters_workers(cluster):
    out = run_cells(sweep_cells.where, [(0,), (1,)], 2, address=cluster)
    assert all(r["registered"] for r in out)
    assert os.getpid() not in {r["pid"] for r in out}


def test_cli_sweep_on_the_cluster_gives_the_sequential_numbers(cluster, tmp_path, capsys):
    out = str(tmp_path / "sweep")
    args = ["sweep", "--agents", "pid", "--paths", "paper", "--speeds", "0.2", "--seeds", "0-1"]
    args += ["--obs", "features", "--address", cluster, "--out", out]
    assert cli.main(args) == 0
    with open(os.path.join(out, "sweep.jsonl"), encoding="utf-8") as f:
        rows = [json.loads(line)["result"] for line in f]
    cells = make_grid(["pid"], ["paper"], [0.2], [0, 1], obs=["features"])
    serial = run_cells(sweep_cell, cells, 1, backend="serial")
    assert len(rows) == 2
    for row, want in zip(sorted(rows, key=lambda r: r["seed"]), serial, strict=True):
        for k, v in want.items():
            if k not in WALL_CLOCK:
                assert row[k] == v or (v != v and row[k] != row[k]), k
    assert f"--address {cluster}" in open(os.path.join(out, "sweep.md")).read()
    capsys.readouterr()


def test_without_address_a_sweep_starts_ray_of_its_own_beside_a_cluster(cluster, monkeypatch):
    # ray.init() alone would join the running cluster (RAY_ADDRESS) and refuse num_cpus
    monkeypatch.setenv("RAY_ADDRESS", cluster)
    out = run_cells(sweep_cells.where, [(0,), (1,), (2,)], 2, backend="ray")
    assert [r["x"] for r in out] == [0, 1, 2]
