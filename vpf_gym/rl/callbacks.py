"""What a training run records as it goes: episodes, paper-path evaluations, progress.

Each recorder is an SB3 step callback in function form, ``(locals, globals) -> bool``,
wrapped in SB3's ``ConvertCallback`` by :func:`vpf_gym.rl.train`. Wall times come from a
:class:`Clock` that is paused during the paper-path evaluations, so the learning curves'
wall times are training time only.
"""

from __future__ import annotations

import csv
import logging
import math
import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

logger = logging.getLogger(__name__)


class Clock:
    """Training wall clock [s] that can be paused (during evaluations)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.paused = 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.paused


class EpisodeLog:
    """One row per finished episode: env steps, wall time, return, length, success.

    Reads the ``episode`` entry that ``Monitor`` adds to ``info`` at episode end.
    """

    FIELDS = ("timesteps", "wall_time", "return", "length", "success")

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.rows: list[dict[str, float]] = []

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        model = locals_["self"]
        for info in locals_.get("infos", ()):
            ep = info.get("episode")
            if ep is not None:
                self.rows.append(
                    {
                        "timesteps": model.num_timesteps,
                        "wall_time": self.clock.elapsed(),
                        "return": float(ep["r"]),
                        "length": int(ep["l"]),
                        "success": float(bool(ep.get("is_success", False))),
                    }
                )
        return True


class PaperEval:
    """Every ``every`` env steps, one deterministic episode on the paper path."""

    FIELDS = (
        "timesteps",
        "wall_time",
        "completed",
        "progress",
        "Z_IAE",
        "theta_IAE",
        "omega_TV",
        "steps",
    )

    def __init__(self, env: gym.Env, every: int, clock: Clock) -> None:
        self.env, self.every, self.clock = env, every, clock
        self.next_at = every
        self.rows: list[dict[str, float]] = []

    def evaluate(self, model: Any) -> None:
        from vpf_gym.agents.rollout import run_episode
        from vpf_gym.metrics import episode_metrics

        t0 = time.perf_counter()
        m = episode_metrics(run_episode(self.env, model, seed=0))
        row = {"timesteps": model.num_timesteps, "wall_time": self.clock.elapsed()}
        row.update({k: m[k] for k in self.FIELDS[2:]})
        self.rows.append(row)
        self.clock.paused += time.perf_counter() - t0
        logger.info("paper eval at %d steps: %s", model.num_timesteps, row)

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        model = locals_["self"]
        if model.num_timesteps >= self.next_at:
            self.next_at += self.every
            self.evaluate(model)
        return True


class ProgressBar:
    """A tqdm bar over env steps (SB3's own bar also needs ``rich``)."""

    def __init__(self, total: int, desc: str) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="step", smoothing=0.05)
        self.last = 0

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        n = locals_["self"].num_timesteps
        self.bar.update(n - self.last)
        self.last = n
        return True


def write_csv(filename: str, fields: tuple[str, ...], rows: list[dict[str, float]]) -> None:
    """A recorder's rows as CSV with the columns ``fields`` (a header even without rows)."""
    with open(filename, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)


def first_reach(
    rows: list[Mapping[str, float]], key: str, target: float
) -> Mapping[str, float] | None:
    """First row whose ``key`` is >= ``target`` (e.g. the first paper-path evaluation
    that completes), or None. Used for "wall time to reach FC's completion rate"."""
    for row in rows:
        value = float(row[key])
        if not math.isnan(value) and value >= target - 1e-9:
            return row
    return None
