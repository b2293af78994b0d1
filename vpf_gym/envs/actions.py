"""Action types: how a normalised Box action in [-1, 1] becomes wheel speed references.

Each type has ``space()``, ``to_command(action) -> WheelCommand`` and its inverse
``to_action(v, omega) -> action``, which agents that compute (v, omega) call. All physical
commands go through the paper's saturation of omega (eq 41) and inverse kinematics
(eq 42). Actions outside [-1, 1] are clipped; NaN or infinite actions raise
``ValueError``. The real robot env uses the same classes, so agents run unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from vpf_gym.config import RobotConfig
from vpf_gym.kinematics import forward_kinematics, inverse_kinematics, saturate_omega


@dataclass(frozen=True)
class WheelCommand:
    """The outer loop's command: body velocities and the wheel references they give."""

    v: float  # [m/s] commanded forward speed
    omega: float  # [rad/s] commanded yaw rate, after eq 41
    wheel_refs: tuple[float, float]  # [rad/s] (right, left) after eq 42
    action: np.ndarray  # [-] the normalised action after clipping to [-1, 1]


class ActionType:
    """Base: a Box in [-1, 1]^n mapped to physical units."""

    name = ""
    size = 1

    def __init__(self, robot: RobotConfig, speed: float) -> None:
        self.robot = robot
        self.speed = speed  # [m/s] fixed forward speed (omega action)

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.size,), dtype=np.float32)

    def validate(self, action: np.ndarray | float) -> np.ndarray:
        """Flatten, check the shape and finiteness, clip to [-1, 1]."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.size,):
            raise ValueError(
                f"{self.name!r} action must have {self.size} value(s) in [-1, 1], "
                f"got shape {np.shape(action)}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {action!r}")
        return np.clip(a, -1.0, 1.0)

    def to_command(self, action: np.ndarray | float) -> WheelCommand:
        raise NotImplementedError

    def validate_batch(self, actions: np.ndarray) -> np.ndarray:
        """:meth:`validate` for an (N, size) batch (row i: sub-env i); raises
        ``ValueError`` naming the shape or the sub-envs with non-finite actions."""
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim == 1 and self.size == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != self.size:
            raise ValueError(
                f"{self.name!r} actions must have shape (num_envs, {self.size}) with values "
                f"in [-1, 1], got shape {np.shape(actions)}"
            )
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            raise ValueError(
                f"actions must be finite; NaN or infinite values for sub-env(s) "
                f"{np.nonzero(bad)[0].tolist()}"
            )
        return np.clip(a, -1.0, 1.0)

    def batch_command(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`to_command` of (N, size) clipped actions, in arrays: (v [m/s] (N,),
        omega [rad/s] (N,), wheel_refs [rad/s] (2, N)), the same operations as the
        scalar path (eqs 41-42), so each row equals its :meth:`to_command` exactly."""
        raise NotImplementedError

    def _batch_from_velocities(
        self, v: np.ndarray, omega: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eq 41 then eq 42 (:func:`inverse_kinematics`) on arrays."""
        robot = self.robot
        omega = np.minimum(np.maximum(omega, -robot.omega_max), robot.omega_max)  # np.clip
        half = robot.track_width / 2.0
        refs = np.empty((2, len(v)))
        refs[0] = (v + half * omega) / robot.wheel_radius
        refs[1] = (v - half * omega) / robot.wheel_radius
        peak = np.maximum(np.abs(refs[0]), np.abs(refs[1]))
        over = peak > robot.wheel_speed_limit
        if over.any():
            refs[:, over] = refs[:, over] * (robot.wheel_speed_limit / peak[over])
        return v, omega, refs

    def to_action(self, v: float, omega: float) -> np.ndarray:
        """The normalised action (float32, clipped to [-1, 1]) that commands (v [m/s],
        omega [rad/s]): the inverse of :meth:`to_command` inside the action's range."""
        raise NotImplementedError

    @staticmethod
    def _clipped(*values: float) -> np.ndarray:
        return np.clip(np.array(values, dtype=np.float64), -1.0, 1.0).astype(np.float32)

    def _from_velocities(self, v: float, omega: float, action: np.ndarray) -> WheelCommand:
        omega = saturate_omega(omega, self.robot)
        return WheelCommand(v, omega, inverse_kinematics(v, omega, self.robot), action)


class OmegaAction(ActionType):
    """The paper's set-up: a = omega / omega_max, forward speed fixed by the task."""

    name = "omega"

    def to_command(self, action: np.ndarray | float) -> WheelCommand:
        a = self.validate(action)
        return self._from_velocities(self.speed, float(a[0]) * self.robot.omega_max, a)

    def batch_command(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = np.full(len(actions), float(self.speed))
        return self._batch_from_velocities(v, actions[:, 0] * self.robot.omega_max)

    def to_action(self, v: float, omega: float) -> np.ndarray:
        return self._clipped(omega / self.robot.omega_max)  # v is the task's, fixed


class UnicycleAction(ActionType):
    """a = (v / v_max, omega / omega_max)."""

    name = "unicycle"
    size = 2

    def to_command(self, action: np.ndarray | float) -> WheelCommand:
        a = self.validate(action)
        return self._from_velocities(
            float(a[0]) * self.robot.v_max, float(a[1]) * self.robot.omega_max, a
        )

    def batch_command(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._batch_from_velocities(
            actions[:, 0] * self.robot.v_max, actions[:, 1] * self.robot.omega_max
        )

    def to_action(self, v: float, omega: float) -> np.ndarray:
        return self._clipped(v / self.robot.v_max, omega / self.robot.omega_max)


class WheelsAction(ActionType):
    """a = (right, left) wheel speed references / wheel_speed_limit."""

    name = "wheels"
    size = 2

    def to_command(self, action: np.ndarray | float) -> WheelCommand:
        a = self.validate(action)
        w1, w2 = (float(x) * self.robot.wheel_speed_limit for x in a)
        v, omega = forward_kinematics(w1, w2, self.robot)
        return WheelCommand(v, omega, (w1, w2), a)

    def batch_command(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        refs = actions.T * self.robot.wheel_speed_limit
        v1, v2 = self.robot.wheel_radius * refs[0], self.robot.wheel_radius * refs[1]
        return 0.5 * (v1 + v2), (v1 - v2) / self.robot.track_width, refs

    def to_action(self, v: float, omega: float) -> np.ndarray:
        w1, w2 = inverse_kinematics(v, saturate_omega(omega, self.robot), self.robot)
        limit = self.robot.wheel_speed_limit
        return self._clipped(w1 / limit, w2 / limit)


ACTION_TYPES: dict[str, type[ActionType]] = {
    cls.name: cls for cls in (OmegaAction, UnicycleAction, WheelsAction)
}


def make_action_type(name: str, robot: RobotConfig, speed: float) -> ActionType:
    if name not in ACTION_TYPES:
        raise ValueError(f"unknown action_type {name!r}; allowed: {', '.join(ACTION_TYPES)}")
    return ACTION_TYPES[name](robot, speed)
