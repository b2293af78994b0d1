"""``--address``: a sweep joins a Ray cluster started apart from it (``ray start --head``),
as a user with a cluster would, and gives the sequential harness's numbers."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile

import pytest
import sweep_cells

from vpf_gym import cli
from vpf_gym.sweep import run_cells
from vpf_gym.sweep.grid import make_grid, sweep_cell

WALL_CLOCK = ("compute_median_ms", "compute_p99_ms")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster with 2 CPUs in its own process group; its address."""
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray_cli is None:
        pytest.skip("the ray command is not installed beside this Python")
    port = _free_port()
    tmp = tempfile.mkdtemp(prefix="vpfray")  # short: Ray's socket paths are length-limited
    env = dict(os.environ)
    # the nodes import the test's cell functions (tests/) like any user module
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [os.path.dirname(__file__), env.get("PYTHONPATH")])
    )
    args = [ray_cli, "start", "--head", "--block", f"--port={port}", "--num-cpus=2"]
    args += ["--include-dashboard=false", f"--temp-dir={tmp}", "--disable-usage-stats"]
    head = subprocess.Popen(
        args,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    seen = []
    for line in head.stdout:  # the head says when it is up (an event, not a sleep)
        seen.append(line)
        if "Ray runtime started" in line:
            break
    else:
        pytest.fail("ray start --head ended without starting:\n" + "".join(seen))
    try:
        yield f"127.0.0.1:{port}"
    finally:
        os.killpg(head.pid, signal.SIGTERM)  # --block: the head stops what it started
        head.wait(timeout=60)
        shutil.rmtree(tmp, ignore_errors=True)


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
