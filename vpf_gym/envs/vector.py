"""VisualPathFollow-v0 as a native vector env: N robots stepped together in NumPy."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vpf_gym.config import CameraConfig, RandomizationConfig, RobotConfig, TaskConfig
from vpf_gym.envs.batch_truth import HorizonBatch
from vpf_gym.envs.batch_world import RobotBatch, ScalarRobots
from vpf_gym.envs.ground import FLOOR_RGB, Floor
from vpf_gym.envs.task import reward_terms
from vpf_gym.envs.vector_io import (
    copy_rows,
    gymnasium_infos,
    info_columns,
    new_obs,
    put_info,
    put_obs,
)
from vpf_gym.envs.visual_path_follow import VisualPathFollowEnv
from vpf_gym.vision.raster import image_to_texel_batch

# Up to this many sub-envs the robots run the scalar tick one by one (ScalarRobots):
# below it NumPy's per-call cost makes the batched tick dearer (same trajectories).
SCALAR_TICK_MAX = 12  # measured: scalar 1.5x faster at N = 8, equal at N = 16


class VisualPathFollowVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` copies of :class:`~vpf_gym.envs.visual_path_follow.VisualPathFollowEnv`
    (read its docstring for the task, spaces, reward and episode end) stepped together:
    the N robots are N bodies of one ``pymunk.Space`` (no shapes, so they never
    collide) whose inner-loop tick (PID, motors, tyre forces, encoders) runs in NumPy
    over all of them (:class:`~vpf_gym.envs.batch_world.RobotBatch`, bit-identical to
    the single env's tick; up to ``SCALAR_TICK_MAX`` = 12 robots the scalar tick runs
    per robot instead, which is faster there), and the ground truth at the horizon line
    (:class:`~vpf_gym.envs.batch_truth.HorizonBatch`), odometry, commands and reward
    (:func:`~vpf_gym.envs.task.reward_terms`) are array operations too. Images are one
    ``warpPerspective`` per sub-env through a floor raster shared by all sub-envs when
    the floor does not vary (fixed path, no floor randomization); ``features`` also
    runs the vision module per sub-env. Sub-env i behaves exactly like a single env
    reset with seed ``seed + i``: its own path (``path="random"``), randomization,
    random stream and episode (``tests/test_vector_env.py`` checks it step by step);
    with ``path="random", path_steps=k`` each sub-env keeps its path (and floor raster)
    until k of its env steps were spent on it, as the single env does.

    ## Action Space

    ``Box(-1, 1, (num_envs, n))`` float32, row i the action of sub-env i, of the
    single env's ``action_type``. Values outside [-1, 1] are clipped; NaN or infinite
    values raise ``ValueError`` naming the sub-envs.

    ## Observation Space

    The single env's ``obs_type`` batched: ``(num_envs, ...)`` arrays (for ``dict``, a
    dict of them), new arrays at every step and reset (the env keeps a reference to
    the last batch only to return the rows it does not reset under ``reset_mask``).

    ## Rewards

    As the single env, per sub-env; ``info["reward_terms"]`` holds each term as an
    (N,) array.

    ## Starting State

    As the single env. ``reset(seed=s)`` seeds sub-env i with ``s + i`` (a list of N
    seeds is also accepted); ``options`` go to every sub-env's reset, except
    ``reset_mask`` ((N,) bool: reset only those sub-envs; the others keep running and
    report their last observation).

    ## Episode End

    Per sub-env as the single env (``terminated``), plus ``truncated`` after
    ``max_episode_steps`` steps (given by ``gym.make_vec``: 2000 for the registered
    id). Autoreset follows Gymnasium's default, ``metadata["autoreset_mode"] =
    AutoresetMode.NEXT_STEP``: the step *after* a sub-env's episode ends resets it,
    ignores its action and returns its first observation with reward 0,
    ``terminated = truncated = False`` and the reset's info; the final observation is
    the one returned with ``terminated`` or ``truncated``.

    ## Arguments

    ``gym.make_vec("VisualPathFollow-v0", num_envs=64, **kwargs)``, or
    ``VisualPathFollowVectorEnv(num_envs, max_episode_steps=None, **kwargs)`` with the
    single env's keyword arguments (``obs_type``, ``action_type``, ``path``, ``robot``,
    ``camera``, ``randomization``, ``task``, any ``TaskConfig`` field). Not supported:
    ``render_mode`` (use the single env to render) and ``compute_delay >= dt``
    (dropped frames; delays below Ts work as in the single env).

    ``info`` holds (N,) arrays (``pose`` (N, 3), ``wheel_speeds`` and ``wheel_refs``
    (N, 2)) of the single env's keys ``Z``, ``theta_r``, ``curvature``, ``s``,
    ``progress``, ``path_visible``, ``v``, ``omega``, ``is_success``, ``v_cmd``,
    ``omega_cmd``, ``time``, ``pose``, ``wheel_speeds``, ``wheel_refs`` and
    ``reward_terms`` (a dict of arrays), each with its ``_key`` mask (all True).

    ## Version History

    * v0: initial version.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        obs_type: str = "rgb",
        action_type: str = "omega",
        robot: RobotConfig | Mapping[str, Any] | None = None,
        camera: CameraConfig | Mapping[str, Any] | None = None,
        randomization: RandomizationConfig | Mapping[str, Any] | None = None,
        task: TaskConfig | Mapping[str, Any] | None = None,
        **task_fields: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, (int, np.integer))
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}"
            )
        if render_mode is not None:
            raise ValueError(
                f"VisualPathFollowVectorEnv does not render (render_mode must be None, got "
                f"{render_mode!r}); render a single VisualPathFollowEnv instead"
            )
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        kwargs = dict(
            obs_type=obs_type,
            action_type=action_type,
            robot=robot,
            camera=camera,
            randomization=randomization,
            task=task,
            **task_fields,
        )
        first = VisualPathFollowEnv(**kwargs)  # validates every argument
        self.task, self.robot_config = first.task, first.robot_config
        if self.task.compute_delay >= self.task.dt - 1e-9:
            raise ValueError(
                f"VisualPathFollowVectorEnv supports compute_delay in [0, dt = "
                f"{self.task.dt}) s (no dropped frames), got {self.task.compute_delay}; "
                "use the single env for longer delays"
            )
        self.envs = [first] + [VisualPathFollowEnv(**kwargs) for _ in range(n - 1)]
        for env in self.envs[1:]:
            env.path = first.path  # a fixed path is one object (random ones are redrawn)
        self.camera, self.task_spec = first.camera, first.task_spec
        self.obs_type, self.action_type = obs_type, action_type
        self._core = first._core
        self._action = first._core.action
        self._obs = first._core.obs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = None

        robots = ScalarRobots if n <= SCALAR_TICK_MAX else RobotBatch
        self.robots: RobotBatch | ScalarRobots = robots(n, self.robot_config)
        self.truth = HorizonBatch(n, self.camera, self.task.view_window)
        rnd = first.randomization
        self._floor_varies = first._random_path or rnd.floor_texture > 0 or rnd.line_width > 0
        self._shared_floor: Floor | None = None
        self._steps = np.zeros(n, dtype=np.int64)
        self._path_steps = np.zeros(n, dtype=np.int64)  # env steps on each random path
        self._texel_maps = np.zeros((n, 3, 3))  # each sub-env's floor: world -> texel
        self._prev_s = np.zeros(n)  # [m]
        self._prev_action = np.zeros((n, self.single_action_space.shape[0]))
        self._odometry = np.zeros((2, n))  # [rad] encoder angles at the last frame
        self._measured = np.zeros((2, n))  # [m/s, rad/s] (v, omega) over the last period
        self._autoreset = np.zeros(n, dtype=bool)
        self._obs_buffer: Any = None  # the last batch of observations
        self._last_cols: dict[str, Any] = {}  # the last info columns
        self._started = False

    # ------------------------------------------------------------------ gym API
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset(seed=...) needs an int or {n} seeds, got {len(seeds)}")
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(n, dtype=bool)))
        if mask.shape != (n,) or mask.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({n},), got {mask!r}")
        if not self._started and not mask.all():
            raise ValueError("the first reset() must reset every sub-env (no reset_mask)")
        obs = self._new_obs()
        cols = info_columns(self.num_envs)
        for i in np.nonzero(mask)[0]:
            o, info = self._reset_one(int(i), seeds[i], options or None)
            put_obs(obs, int(i), o)
            put_info(cols, int(i), info)
        keep = ~mask
        if keep.any():
            copy_rows(obs, self._obs_buffer, keep)
            for key, col in self._last_cols.items():
                if key == "reward_terms":
                    for name, values in col.items():
                        cols[key][name][keep] = values[keep]
                else:
                    col_new = cols[key]
                    col_new[keep] = col[keep]
        self._autoreset[mask] = False
        self._started = True
        return self._finish(obs, cols)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step(): no episode has started")
        a = self._action.validate_batch(actions)
        if a.shape[0] != self.num_envs:
            raise ValueError(
                f"actions must have shape {self.action_space.shape} (one row per sub-env), "
                f"got {np.shape(actions)}"
            )
        v_cmd, omega_cmd, refs = self._action.batch_command(a)
        resetting = self._autoreset.copy()
        active = ~resetting
        robots, dt = self.robots, self.task.dt
        total = robots.ticks_in(dt)
        late = min(robots.ticks_in(max(self._core.compute_delay, 0.0)), total)
        robots.advance_ticks(late)  # the previous command, for the compute delay
        robots.set_wheel_refs(refs, mask=active)
        robots.advance_ticks(total - late)

        poses = robots.poses()
        self._measure_velocity()
        truth = self.truth.compute(poses)
        self._steps += 1
        self._path_steps += active
        s, prev_s = truth["s"], self._prev_s
        lengths = self.truth._length
        success = (s >= lengths - self.task.end_tolerance) & (prev_s >= 0.5 * lengths)
        lost = ~truth["visible"]
        max_ds = 2.0 * self.robot_config.wheel_speed_max * dt
        ds = np.clip(s - prev_s, -max_ds, max_ds)
        change = np.abs(a - self._prev_action).sum(axis=1)
        terms = reward_terms(
            self.task.reward,
            self.task_spec.reward_scale,
            ds,
            truth["Z"],
            truth["theta_r"],
            change,
            lost & ~success,
        )
        reward = np.zeros(self.num_envs)
        for values in terms.values():
            reward = reward + values
        terminated = success | lost
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._steps >= self.max_episode_steps
        self._prev_s = s.copy()
        self._prev_action = a

        obs = self._observe(truth, poses, active)
        cols = self._step_info(truth, poses, success, v_cmd, omega_cmd, refs, terms)
        for i in np.nonzero(resetting)[0]:
            o, info = self._reset_one(int(i), None, None)
            put_obs(obs, int(i), o)
            put_info(cols, int(i), info)
        reward[resetting] = 0.0
        terminated[resetting] = False
        truncated[resetting] = False
        self._autoreset = terminated | truncated
        obs, infos = self._finish(obs, cols)
        return obs, reward, terminated, truncated, infos

    @property
    def compute_delay(self) -> float:
        """[s] Delay d in [0, dt) from a frame to its action taking effect (all sub-envs)."""
        return self._core.compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        if not 0.0 <= float(delay) < self.task.dt - 1e-9:
            raise ValueError(
                f"compute_delay must be in [0, dt = {self.task.dt}) s for the vector env, "
                f"got {delay}"
            )
        self._core.compute_delay = delay

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ internals
    def _reset_one(
        self, i: int, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset sub-env i (its own path, floor recipe, start) and load it into the batch."""
        env = self.envs[i]
        if self._obs.image and not self._floor_varies and env._floor_recipe is None:
            # One raster for every sub-env: draw it once, hand it to the others.
            env._new_floor_recipe(None)
            if self._shared_floor is None:
                self._shared_floor = env.floor
            env._floor = self._shared_floor
        env._path_steps_used = int(self._path_steps[i])  # path_steps: steps on its path
        obs, info = env.reset(seed=seed, options=options)
        self._path_steps[i] = env._path_steps_used
        if self._obs.image:
            self._texel_maps[i] = env.floor.world_to_texel
        self.robots.reset(i, *env.robot.pose)
        self.truth.set_path(i, env.path)
        self._steps[i] = 0
        self._prev_s[i] = env._last["s"]
        self._prev_action[i] = 0.0
        self._odometry[:, i] = 0.0
        self._measured[:, i] = 0.0
        return obs, info

    def _measure_velocity(self) -> None:
        """The host's odometry per sub-env, as the single env's ``_measure_velocity``."""
        angles = self.robots.measured_angles
        rates = (angles - self._odometry) / self.task.dt
        cfg = self.robot_config
        v1, v2 = cfg.wheel_radius * rates[0], cfg.wheel_radius * rates[1]
        self._measured = np.stack([0.5 * (v1 + v2), (v1 - v2) / cfg.track_width])
        self._odometry = angles

    def _observe(self, truth: dict[str, np.ndarray], poses: np.ndarray, active: np.ndarray) -> Any:
        """The observations of the sub-envs in ``active`` (the others are filled by reset)."""
        obs = self._new_obs()
        measured = self._measured
        if self._obs.name == "state":
            vector = np.stack(
                [truth["Z"], truth["theta_r"], truth["curvature"], measured[0], measured[1]],
                axis=1,
            ).astype(np.float32)
            space = self.single_observation_space
            obs[:] = np.clip(vector, space.low, space.high)  # type: ignore[attr-defined]
            return obs
        kind, estimate = self._obs.image, self._obs.estimate
        rnd = self.envs[0].randomization
        plain = not (rnd.camera_jitter or rnd.image_noise or rnd.blur or rnd.brightness)
        if plain and not rnd.contrast and self._obs.name in ("rgb", "gray"):
            # The single env's warp (Floor.camera_image), written straight into the batch.
            gray, camera = kind == "gray", self.camera
            size, flags = (camera.width, camera.height), cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            maps = image_to_texel_batch(self._texel_maps, camera, poses)
            for i in np.nonzero(active)[0]:
                floor = self.envs[i].floor
                raster, border = (floor.gray, floor.floor_gray) if gray else (floor.rgb, FLOOR_RGB)
                dst = obs[i, :, :, 0] if gray else obs[i]
                m = maps[i]
                cv2.warpPerspective(
                    raster,
                    m,
                    size,
                    dst=dst,
                    flags=flags,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=border,
                )
            return obs
        for i in np.nonzero(active)[0]:
            env = self.envs[i]
            image = env._camera_image(kind == "gray", tuple(poses[i]))
            if estimate:
                env._core.estimate(image)
            true = (truth["Z"][i], truth["theta_r"][i], truth["curvature"][i])
            o = env._core.observe(image, (measured[0, i], measured[1, i]), true)
            put_obs(obs, int(i), o)
        return obs

    def _new_obs(self) -> Any:
        return new_obs(self.observation_space)  # every row is written before it is returned

    def _step_info(
        self,
        truth: dict[str, np.ndarray],
        poses: np.ndarray,
        success: np.ndarray,
        v_cmd: np.ndarray,
        omega_cmd: np.ndarray,
        refs: np.ndarray,
        terms: dict[str, np.ndarray],
    ) -> dict[str, Any]:
        cols = {
            "Z": truth["Z"],
            "theta_r": truth["theta_r"],
            "curvature": truth["curvature"],
            "s": truth["s"],
            "progress": truth["s"] / self.truth._length,
            "path_visible": truth["visible"].copy(),
            "v": self._measured[0].copy(),
            "omega": self._measured[1].copy(),
            "is_success": success.copy(),
            "v_cmd": np.asarray(v_cmd, dtype=float).copy(),
            "omega_cmd": np.asarray(omega_cmd, dtype=float).copy(),
            "time": self._steps * self.task.dt,
            "pose": poses.copy(),
            "wheel_speeds": self.robots.wheel_speeds.T.copy(),
            "wheel_refs": refs.T.copy(),
            "reward_terms": {name: np.array(values, dtype=float) for name, values in terms.items()},
        }
        return cols

    def _finish(self, obs: Any, cols: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        """Remember the batch (for masked resets); it and the infos.

        Each call returns a new batch (no copy needed); the env reads its rows again only
        for a later ``reset(options={"reset_mask": ...})`` of the other sub-envs."""
        self._obs_buffer = obs
        self._last_cols = cols
        return obs, gymnasium_infos(cols, self.num_envs)
