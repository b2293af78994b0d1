"""DAgger's data collection: episodes driven by a teacher/student mixture, labelled by the
teacher (Ross et al., 2011), for distilling an agent into :class:`DistilledFC`.

The teacher (FC for ``distilled_fc``) reads every frame in shadow; on each frame the
command sent is the teacher's with probability ``beta``, else the student's, and every
frame in which the path is visible gives one training row: the student's raw inputs
(:data:`~vpf_gym.agents.distilled.policy.INPUTS`, with the command actually sent on the
previous frame) and the teacher's command as the label. ``beta = 1`` (or no student)
is behaviour cloning.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from vpf_gym.agents.base import FrameAgent
from vpf_gym.agents.distilled.policy import INPUTS


def mixture_rollout(
    env: gym.Env,
    teacher: FrameAgent,
    student: FrameAgent | None,
    seed: int,
    beta: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """One episode from ``reset(seed=seed)``: (inputs (k, len(INPUTS)), teacher labels
    [rad/s] (k,), whether the path was completed). ``rng`` draws the mixture."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta must be a probability in [0, 1], got {beta!r}")
    driver = student or teacher
    obs, info = env.reset(seed=seed)
    teacher.reset()
    driver.reset()
    xs: list[list[float]] = []
    ys: list[float] = []
    done = False
    while not done:
        prev = driver.last_omega  # the command sent on the previous frame
        om_teacher = teacher.omega(obs)
        o = teacher.last_observation
        om_student = om_teacher if driver is teacher else driver.omega(obs)
        if o is not None and o.visible:
            xs.append([o.Z, o.theta_r, o.curvature, teacher.speed, prev])
            ys.append(om_teacher)
        om = om_teacher if rng.random() < beta else om_student
        driver.hold_command(om)  # the driver holds (and next sees) what was sent
        obs, _, terminated, truncated, info = env.step(driver.act(om))
        done = bool(terminated or truncated)
    inputs = np.array(xs, dtype=np.float64).reshape(-1, len(INPUTS))
    return inputs, np.array(ys, dtype=np.float64), bool(info.get("is_success"))
