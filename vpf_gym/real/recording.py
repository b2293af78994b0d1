"""Recordings of runs: every camera frame with the state, the action and the timings.

:class:`Recorder` wraps either env (``VisualPathFollow-v1`` or ``vpf_gym/RealRobot-v0``)
and, on :meth:`~Recorder.close`, writes one compressed ``.npz`` file:

* ``images`` (N, H, W, 3) uint8: the camera frame of each row, row 0 from ``reset``;
* ``action`` (N, A) float32: the action that led to the row (NaN in row 0);
* ``wall_time`` (N,) [s]: monotonic wall-clock time the row was recorded;
* one float column per numeric ``info`` key (``Z``, ``theta_r``, ``curvature``, ``v``,
  ``omega``, ``path_visible``, ``time`` [s], ``overrun``, ...), NaN where a row lacks it;
* ``homography`` (3, 3) and ``image_size`` (width, height): the camera model;
* ``meta``: JSON of the env id and its task (speed, Ts, action and observation types).

:class:`~vpf_gym.real.replay.ReplayBackend` replays a recording (``RealRobotEnv(source=
"run.npz")``, ``vpf-gym run --link sim --source run.npz``): one recorded row per step,
with its frame, odometry and calibration, so a run on the robot can be re-evaluated
offline, frame for frame, by any agent and compared with the simulator on the same
images.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from vpf_gym.real.camera_source import CameraError
from vpf_gym.vision.camera import Camera


class Recorder(gym.Wrapper):
    """Record every frame of ``env`` with its info and action; write ``filename`` on close.

    The frame is the env's ``camera_image()`` (the image the agent saw, RGB). Frames the
    simulator drops under ``compute_delay`` are never seen by the agent and are not
    recorded (their ground truth is in ``info["skipped_frames"]``).
    """

    def __init__(self, env: gym.Env, filename: str | os.PathLike[str]) -> None:
        super().__init__(env)
        # not ``path``: get_wrapper_attr("path") must still find the env's Path
        self.filename = os.fspath(filename)
        if not self.filename.endswith(".npz"):
            raise ValueError(f"a recording is an .npz file, got {self.filename!r}")
        folder = os.path.dirname(os.path.abspath(self.filename))
        if not os.path.isdir(folder):
            raise ValueError(f"the folder of the recording {self.filename!r} does not exist")
        self._images: list[np.ndarray] = []
        self._rows: list[dict[str, float]] = []
        self._actions: list[np.ndarray] = []
        self.saved = False

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._record(info, None)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record(info, action)
        return obs, reward, terminated, truncated, info

    def _record(self, info: dict[str, Any], action: Any) -> None:
        self._images.append(np.asarray(self.env.get_wrapper_attr("camera_image")()))
        shape = self.env.action_space.shape or (1,)
        a = np.full(shape, np.nan) if action is None else np.asarray(action, float)
        self._actions.append(a.reshape(shape))
        row = {"wall_time": time.monotonic()}
        for key, value in info.items():
            if isinstance(value, (bool, int, float, np.number, np.bool_)):
                row[key] = float(value)
        self._rows.append(row)

    @property
    def frames(self) -> int:
        """Frames recorded so far."""
        return len(self._images)

    def save(self) -> None:
        """Write the recording now (``close`` does it too)."""
        if not self._images:
            raise RuntimeError("nothing recorded: call reset() first")
        keys = sorted({k for row in self._rows for k in row})
        columns = {k: np.array([row.get(k, np.nan) for row in self._rows]) for k in keys}
        spec = self.env.get_wrapper_attr("task_spec")
        env_id = self.env.spec.id if self.env.spec is not None else ""
        meta = {
            "env_id": env_id,
            "speed": spec.speed,
            "dt": spec.dt,
            "action_type": spec.action_type,
            "obs_type": spec.obs_type,
            "view_window": spec.view_window,
        }
        arrays: dict[str, Any] = {
            **columns,
            "images": np.stack(self._images),
            "action": np.stack(self._actions).astype(np.float32),
            "homography": spec.camera.homography,
            "image_size": np.array([spec.camera.width, spec.camera.height]),
            "meta": np.array(json.dumps(meta)),
        }
        np.savez_compressed(self.filename, **arrays)
        self.saved = True

    def close(self) -> None:
        try:
            if self._images and not self.saved:
                self.save()
        finally:
            super().close()


class Recording:
    """A recording read back: ``images``, ``action``, ``columns``, ``camera``, ``meta``."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        try:
            with np.load(self.path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise CameraError(f"cannot read the recording {self.path!r}: {exc}") from exc
        missing = {"images", "action", "homography", "image_size", "meta"} - set(arrays)
        if missing:
            raise CameraError(f"{self.path!r} is not a vpf_gym recording (no {sorted(missing)})")
        self.images: np.ndarray = arrays.pop("images")
        self.action: np.ndarray = arrays.pop("action")
        width, height = (int(n) for n in arrays.pop("image_size"))
        self.camera = Camera.from_homography(arrays.pop("homography"), width, height)
        self.meta: dict[str, Any] = json.loads(str(arrays.pop("meta")))
        self.columns: dict[str, np.ndarray] = arrays

    def __len__(self) -> int:
        return len(self.images)
