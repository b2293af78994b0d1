"""A/B speed of the native vector env with random actions, against a baseline tree, same run.

Runs one worker process per side, each importing ``vpf_gym`` from its own source tree:
side B a checkout of the baseline commit (``--baseline``, e.g. ``git worktree add
/tmp/base a0de93d``), side A this tree. Each worker builds the rows of issue 23's vector
goals (``VisualPathFollow-v1``, random actions from a seeded action space, resets
included, as ``throughput.py`` measures them):

* ``rgb`` N = 64 on random paths (a new path per reset), 1 and 2 threads;
* ``features`` N = 64 on the paper path, 1 and 2 threads;
* ``rgb`` N = 256 on the paper path, 2 threads;
* ``state`` N = 1,024 on the paper path.

Then the two sides take turns in short bursts of ``--burst`` vector steps of one row
(A B, then B A, ...), ``--rounds`` bursts per row and side, so that both meet the
machine as it is within a fraction of a second: on a shared machine whose speed drifts
by tens of percent over seconds, ratios of whole runs taken one after the other are
noise. A burst's rate is robot-steps per second (vector steps x N, resets included);
a row's speed-up is the median over its rounds of A's burst rate over B's in the same
round, with the spread of those ratios (quartiles) and each side's best burst beside
it. The two sides must give the same episodes: each worker hashes every row's
observations (first sub-env), rewards and ends over all its bursts, and the run fails
if the hashes differ (a speed-up that changed the episodes is not one).

Usage::

    python benchmarks/vector_speed.py --baseline /tmp/base --rounds 15

Flags: ``--baseline`` source tree of the baseline (required); ``--rounds`` bursts per
row and side; ``--burst`` / ``--warmup`` vector steps per burst / before the first;
``--seed`` of the resets and the actions; ``--out`` Markdown file (``-``: print only).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time

ENV_ID = "VisualPathFollow-v1"
# (name, num_envs, keyword arguments of gym.make_vec)
ROWS = (
    ("rgb N=64, random paths", 64, {"obs_type": "rgb", "path": "random"}),
    (
        "rgb N=64, random paths, num_threads=2",
        64,
        {"obs_type": "rgb", "path": "random", "num_threads": 2},
    ),
    ("features N=64", 64, {"obs_type": "features"}),
    ("features N=64, num_threads=2", 64, {"obs_type": "features", "num_threads": 2}),
    ("rgb N=256, num_threads=2", 256, {"obs_type": "rgb", "num_threads": 2}),
    ("state N=1024", 1024, {"obs_type": "state"}),
)


class _Row:
    """One row's vector env on this side, stepped a burst at a time through one seeded
    sequence of random actions, hashing its episodes as it goes."""

    def __init__(self, num: int, kwargs: dict, warmup: int, seed: int) -> None:
        import gymnasium as gym

        import vpf_gym  # noqa: F401

        self.num = num
        self.envs = gym.make_vec(ENV_ID, num_envs=num, **kwargs)
        self.envs.action_space.seed(seed)
        self.envs.reset(seed=seed)
        for _ in range(warmup):
            self.envs.step(self.envs.action_space.sample())
        self.digest = hashlib.sha256()

    def burst(self, steps: int) -> float:
        """Robot-steps/s over ``steps`` vector steps (the actions drawn beforehand)."""
        import numpy as np

        actions = [self.envs.action_space.sample() for _ in range(steps)]
        t0 = time.perf_counter()
        for a in actions:
            obs, reward, terminated, truncated, _ = self.envs.step(a)
            self.digest.update(np.ascontiguousarray(reward).tobytes())
            self.digest.update((terminated | truncated).tobytes())
            self.digest.update(np.ascontiguousarray(obs[:1]).tobytes())
        return steps * self.num / (time.perf_counter() - t0)


def _selected(only: str | None) -> list[tuple[str, int, dict]]:
    """The rows whose name contains ``only`` (all without it)."""
    return [row for row in ROWS if only is None or only in row[0]]


def worker(warmup: int, seed: int, only: str | None) -> None:
    """Serve the parent on stdin / stdout, one JSON line each way: ``["burst", row,
    steps]`` answers the burst's rate, ``["hashes"]`` every row's hash."""
    rows = [_Row(num, kw, warmup, seed) for _, num, kw in _selected(only)]
    print(json.dumps("ready"), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        if request[0] == "burst":
            answer: object = rows[request[1]].burst(request[2])
        else:
            answer = [row.digest.hexdigest()[:16] for row in rows]
        print(json.dumps(answer), flush=True)


class _Side:
    """A worker process on one side's source tree."""

    def __init__(self, src: str, args: argparse.Namespace) -> None:
        env = {**os.environ, "PYTHONPATH": src}
        cmd = [sys.executable, os.path.abspath(__file__), "--worker"]
        cmd += ["--warmup", str(args.warmup), "--seed", str(args.seed)]
        cmd += [] if args.only is None else ["--only", args.only]
        self.src = src
        self.proc = subprocess.Popen(
            cmd, env=env, cwd=src, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self._read()  # "ready": every row built and warmed up

    def ask(self, *request: object) -> object:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def _read(self) -> object:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait()
            raise RuntimeError(f"the worker for {self.src} failed (exit {self.proc.returncode})")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def _commit(src: str) -> str:
    out = subprocess.run(
        ["git", "-C", src, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    code = ["vpf_gym", "benchmarks/vector_speed.py"]  # what runs: the package, this script
    dirty = subprocess.run(
        ["git", "-C", src, "status", "--porcelain", "--untracked-files=no", "--", *code],
        capture_output=True,
        text=True,
    ).stdout.strip()
    return (out.stdout.strip() or "?") + (" + uncommitted changes" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--baseline", help="source tree of the baseline commit")
    p.add_argument("--rounds", type=int, default=15, help="bursts per row and side")
    p.add_argument("--burst", type=int, default=25, help="vector steps per burst")
    p.add_argument("--warmup", type=int, default=10, help="untimed vector steps per row")
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and the actions")
    p.add_argument("--out", default="benchmarks/results/vector_speed.md", help="Markdown file")
    p.add_argument("--only", help="only the rows whose name contains this text")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args.warmup, args.seed, args.only)
        return 0
    if not args.baseline:
        p.error("--baseline (a source tree of the baseline commit) is required")
    if args.rounds < 1 or args.burst < 1 or args.warmup < 0:
        p.error("--rounds and --burst must be >= 1 and --warmup >= 0")
    rows = _selected(args.only)
    if not rows:
        p.error(f"--only {args.only!r} names no row; the rows: {[name for name, *_ in ROWS]}")
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    load0, t0 = os.getloadavg(), time.time()
    sides = {"A": _Side(here, args), "B": _Side(os.path.abspath(args.baseline), args)}
    rates: dict[str, list[list[float]]] = {side: [[] for _ in rows] for side in sides}
    try:
        for r in range(args.rounds):
            for i in range(len(rows)):
                for side in ("A", "B") if r % 2 == 0 else ("B", "A"):
                    rate = sides[side].ask("burst", i, args.burst)
                    rates[side][i].append(float(rate))  # type: ignore[arg-type]
        hashes = {side: sides[side].ask("hashes") for side in sides}
    finally:
        for side in sides.values():
            side.close()
    load1 = os.getloadavg()
    for i, (name, *_) in enumerate(rows):
        if hashes["A"][i] != hashes["B"][i]:  # type: ignore[index]
            print(f"{name}: the sides' episodes differ", file=sys.stderr)
            return 1
    base, this = _commit(sides["B"].src), _commit(here)
    lines = [
        "# Native vector env speed with random actions, A/B in the same run",
        "",
        f"Command: `python benchmarks/vector_speed.py --baseline <checkout of {base}> "
        f"--rounds {args.rounds} --burst {args.burst} --warmup {args.warmup} "
        f"--seed {args.seed}" + ("" if args.only is None else f" --only '{args.only}'") + "`  ",
        f"A = this tree ({this}), B = baseline ({base}); per row {args.rounds} rounds of "
        f"one burst of {args.burst} vector steps per side, the sides taking turns (A B, "
        f"then B A); robot-steps/s, resets included; the episodes of both sides hashed and "
        f"equal. Load average (1, 5, 15 min) {', '.join(f'{v:.2f}' for v in load0)} at the "
        f"start, {', '.join(f'{v:.2f}' for v in load1)} at the end "
        f"({(time.time() - t0) / 60:.0f} min), {os.cpu_count()} cores; Python "
        f"{platform.python_version()}.",
        "",
        "| row | speed-up A / B (median of rounds) | quartiles of the rounds' ratios "
        "| B best burst [steps/s] | A best burst [steps/s] |",
        "|---|---|---|---|---|",
    ]
    for i, (name, *_) in enumerate(rows):
        a, b = rates["A"][i], rates["B"][i]
        ratios = sorted(x / y for x, y in zip(a, b, strict=True))
        q1, _, q3 = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
        lines.append(
            f"| {name} | {statistics.median(ratios):.2f}x | {q1:.2f} - {q3:.2f} "
            f"| {max(b):,.0f} | {max(a):,.0f} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out != "-":
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
