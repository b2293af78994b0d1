"""The generic agent: one camera frame -> features -> omega -> the env's action.

Every agent of the project that acts on the path's features (the paper's NMPC agents in
:mod:`vpf_gym.mpc_agents.agent`, the classical controllers in :mod:`vpf_gym.agents.baselines`)
is a :class:`FrameAgent`: it reads an observation with :class:`FeatureReader`, decides a
rotational speed omega [rad/s] (:meth:`FrameAgent.decide`, the one method a subclass
writes), saturates it to ``robot.omega_max`` (eq 41) and maps it to the env's
normalised action with :class:`ActionMapper`, behind a Stable-Baselines3-style
``predict``. This module imports neither CasADi nor the NMPC.

Observations accepted (single, or a batch of one):

* ``features`` vectors ``[Z, theta_r, c, ...]`` (m, rad, 1/m);
* images (H x W x 3 RGB or H x W x 1 / H x W grey, uint8), through
  :func:`vpf_gym.vision.features.extract` with the env's camera;
* ``dict`` observations ``{"image", "features"}``: the image is used (a vision-based
  controller must not see the env's ground truth), unless ``source="features"``.

When the path is not visible (or the features are not finite, or the vision module
raised) the agent holds its last command (zero rotation before the first valid frame):
there is nothing to regulate, and holding keeps turning the way it was turning, the
likeliest way to bring the path back into view. Such frames are counted in
``counters["not_visible"]``.

Action mapping: the env's action type's own inverse
(:meth:`vpf_gym.envs.actions.ActionType.to_action`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vpf_gym.config import PAPER_VIEW_WINDOW, RobotConfig, check_view_window
from vpf_gym.envs.actions import ACTION_TYPES as _ACTION_CLASSES
from vpf_gym.envs.actions import OmegaAction, make_action_type
from vpf_gym.envs.task import TaskSpec

LOG = logging.getLogger(__name__)

ACTION_TYPES: tuple[str, ...] = tuple(_ACTION_CLASSES)
SOURCES: tuple[str, ...] = ("auto", "image", "features")
VISION_METHODS: tuple[str, ...] = ("lsq", "three_point")


@dataclass
class Observation:
    """Features of one frame as the agents use them."""

    Z: float  # [m]
    theta_r: float  # [rad]
    curvature: float  # [1/m]
    visible: bool
    preview: np.ndarray | None = None  # [1/m] curvature at the next samples, if known
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # [m] ground pts


class ActionMapper:
    """(v, omega) -> the env's normalised action: the action type's own inverse.

    For the paper's ``"omega"`` action and a float omega the inverse,
    ``clip(omega / omega_max, -1, 1)`` as float32, is computed here in scalar math
    (its ``np.clip`` of one value costs more than the rest of the mapping); the result
    is the action type's own bit for bit (``tests/test_agents.py`` checks it).
    """

    def __init__(self, action_type: str, robot: RobotConfig, speed: float) -> None:
        if action_type not in ACTION_TYPES:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
        self.action_type = action_type
        self.robot = robot
        self.speed = speed
        kind = make_action_type(action_type, robot, speed)
        self._inverse = kind.to_action
        self._omega_max = robot.omega_max if type(kind) is OmegaAction else None

    def __call__(self, omega: float) -> np.ndarray:
        om_max = self._omega_max
        if om_max is None or type(omega) is not float:
            return self._inverse(self.speed, omega)
        a = omega / om_max
        if a > 1.0:  # np.clip's min(max(a, -1), 1); NaN stays NaN
            a = 1.0
        elif a < -1.0:
            a = -1.0
        return np.array((a,), dtype=np.float32)


class FeatureReader:
    """Turns an observation into :class:`Observation` (vision for images).

    ``window`` [m, rad] is the (|Z|, |theta_r|) view window passed to ``extract``
    (default the paper's; None: the whole image); it does not filter feature vectors.
    ``method`` is the vision module's curvature estimate: ``"lsq"`` (a circle fitted to
    all tape points near P_r, the default) or ``"three_point"`` (the paper's: the circle
    through P_r and two points around it, Fig 3; noisier).
    """

    def __init__(
        self,
        camera: Any = None,
        source: str = "auto",
        preview: int = 0,
        preview_step: float = 0.02,
        window: tuple[float, float] | None = PAPER_VIEW_WINDOW,
        method: str = "lsq",
    ) -> None:
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        if method not in VISION_METHODS:
            raise ValueError(f"method must be one of {VISION_METHODS}, got {method!r}")
        self.method = method
        self.camera = camera
        self.source = source
        self.preview = preview
        self.preview_step = preview_step
        self.window = check_view_window("FeatureReader", "window", window)
        self._extract: Any = None  # vision.features.extract, imported on the first image

    def __call__(self, obs: Any) -> Observation:
        if isinstance(obs, dict):
            if self.source == "features" or "image" not in obs:
                return self._features(obs["features"])
            return self._image(obs["image"])
        arr = np.asarray(obs)
        if (arr.ndim >= 2 and arr.dtype == np.uint8) or arr.ndim == 3:
            if self.source == "features":
                raise ValueError("source='features' but the observation is an image")
            return self._image(arr)
        if self.source == "image":
            raise ValueError("source='image' but the observation is a feature vector")
        return self._features(arr)

    @staticmethod
    def _features(vec: Any) -> Observation:
        a = np.asarray(vec, dtype=np.float64).reshape(-1)
        if a.size < 3:
            raise ValueError(f"a features observation needs [Z, theta_r, c, ...], got {a!r}")
        ok = bool(np.all(np.isfinite(a[:3])))
        return Observation(float(a[0]), float(a[1]), float(a[2]), ok)

    def _image(self, image: np.ndarray) -> Observation:
        if self.camera is None:
            raise ValueError(
                "image observations need the camera: build the agent with "
                "from_env(env) or pass camera="
            )
        extract = self._extract
        if extract is None:  # vision is optional for feature obs: imported on first use
            from vpf_gym.vision.features import extract

            self._extract = extract
        if self.preview > 0:
            f = extract(
                image,
                self.camera,
                lookahead=self.preview,
                lookahead_step=self.preview_step,
                window=self.window,
                method=self.method,  # type: ignore[arg-type]
            )
        else:
            f = extract(image, self.camera, window=self.window, method=self.method)  # type: ignore[arg-type]
        ok = bool(
            f.visible
            and math.isfinite(f.Z)
            and math.isfinite(f.theta_r)
            and math.isfinite(f.curvature)
        )
        prev = None
        if ok and self.preview > 0:
            la = np.asarray(f.lookahead_curvature, dtype=np.float64)
            prev = np.concatenate([[f.curvature], la])
            for i in range(1, prev.size):  # fill invisible look-ahead with the last seen
                if not math.isfinite(prev[i]):
                    prev[i] = prev[i - 1]
        return Observation(f.Z, f.theta_r, f.curvature, ok, prev, np.asarray(f.points))


def check_spec(owner: str, spec: Any) -> None:
    """``TypeError`` naming ``owner`` unless ``spec`` is a :class:`TaskSpec`."""
    if not isinstance(spec, TaskSpec):
        raise TypeError(
            f"{owner} is built from a vpf_gym.envs.task.TaskSpec (the env's task_spec, or "
            f"TaskSpec.create(...)), got {type(spec).__name__}; use {owner}.from_env(env) "
            "for an env"
        )


class FrameAgent:
    """Base of the frame-by-frame agents: reading, holding, saturation, ``predict``.

    Built from the task's :class:`~vpf_gym.envs.task.TaskSpec` alone (``spec``: camera
    and its H, robot, speed, Ts, action type, view window, as the env exposes it in
    ``task_spec``; :meth:`from_env` only fetches it), with no speed or Ts of its own.
    ``source`` ("auto", "image", "features") which part of an observation to read,
    ``vision_method`` the curvature estimate for image observations (``"lsq"`` or the
    paper's ``"three_point"``), ``preview`` [samples] of curvature look-ahead to read
    and ``preview_step`` [m] between them. Subclasses write :meth:`decide`.
    """

    def __init__(
        self,
        spec: TaskSpec,
        source: str = "auto",
        vision_method: str = "lsq",
        preview: int = 0,
        preview_step: float = 0.02,
    ) -> None:
        check_spec(type(self).__name__, spec)
        self.spec = spec
        self.H = float(spec.camera.H)  # [m]
        self.speed = float(spec.speed)  # [m/s]
        self.dt = float(spec.dt)  # [s]
        self.robot = spec.robot
        self.view_window = spec.view_window
        self.reader = FeatureReader(
            spec.camera, source, preview, preview_step, spec.view_window, vision_method
        )
        self.act = ActionMapper(spec.action_type, self.robot, self.speed)
        self.last_observation: Observation | None = None
        self._last_omega = 0.0
        self.counters: dict[str, int] = {"steps": 0, "not_visible": 0}

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> Any:
        """Build from an env's ``task_spec`` (through wrappers); keywords are the agent's
        own options."""
        return cls(env.get_wrapper_attr("task_spec"), **kwargs)

    def decide(self, o: Observation) -> float:
        """The rotational speed [rad/s] for a visible frame (before saturation)."""
        raise NotImplementedError

    def hold(self) -> None:
        """Called on a frame where the path is not visible (the command is held)."""

    def reset(self) -> None:
        """Start a new episode: forget the held command."""
        self._last_omega = 0.0

    @property
    def last_omega(self) -> float:
        """[rad/s] The command held: the last one sent (0 after a reset)."""
        return self._last_omega

    def hold_command(self, omega: float) -> None:
        """Another controller sent ``omega`` [rad/s] on this frame (DAgger's mixture):
        hold it, as if this agent had sent it, on frames where the path is not seen."""
        self._last_omega = float(omega)

    def omega(self, obs: Any) -> float:
        """The saturated rotational speed command [rad/s] for one observation."""
        self.counters["steps"] += 1
        try:
            o = self.reader(obs)
        except ValueError:
            raise
        except Exception as exc:  # vision trouble must not end the rollout
            LOG.debug("feature extraction raised %r; holding the last command", exc)
            o = Observation(math.nan, math.nan, math.nan, False)
        self.last_observation = o
        if not o.visible:
            self.counters["not_visible"] += 1
            self.hold()
            return self._last_omega
        om = self.decide(o)
        om_max = self.robot.omega_max
        if type(om) is float:  # eq 41 in scalar math: np.clip's min(max(.)), NaN stays NaN
            if om > om_max:
                om = om_max
            elif om < -om_max:
                om = -om_max
            om = float(om)
        else:  # NumPy scalars keep NumPy's own rules (a float32 clips in float32)
            om = float(np.clip(om, -om_max, om_max))
        self._last_omega = om
        return om

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3-style: ``(action, state)`` for one observation (or a batch of one).

        ``episode_start`` (bool or array of one bool) resets the agent. The agents are
        deterministic; ``deterministic`` is accepted for API compatibility.
        """
        obs, batched = _unbatch(observation)
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.reset()
        action = self.act(self.omega(obs))
        return (action[None, :] if batched else action), state


def _unbatch(observation: Any) -> tuple[Any, bool]:
    """Strip a leading batch axis of size one (SB3 vectorised envs); refuse larger ones."""
    if isinstance(observation, dict):
        img = np.asarray(observation.get("image", np.zeros((1, 1, 1))))
        if img.ndim == 4:
            if img.shape[0] != 1:
                raise ValueError(f"one agent drives one env; got a batch of {img.shape[0]}")
            return {k: np.asarray(v)[0] for k, v in observation.items()}, True
        return observation, False
    if type(observation) is np.ndarray and observation.ndim == 3:  # one image
        return observation, False
    arr = np.asarray(observation)
    if arr.ndim == 4 or (arr.ndim == 2 and arr.dtype != np.uint8 and arr.shape[0] == 1):
        if arr.shape[0] != 1:
            raise ValueError(f"one agent drives one env; got a batch of {arr.shape[0]}")
        return arr[0], True
    if arr.ndim == 2 and arr.dtype != np.uint8:
        raise ValueError(f"one agent drives one env; got a batch of {arr.shape[0]}")
    return observation, False
