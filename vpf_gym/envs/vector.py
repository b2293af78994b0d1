"""VisualPathFollow-v0 as a native vector env: N robots stepped together in NumPy."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vpf_gym.config import CameraConfig, RandomizationConfig, RobotConfig, TaskConfig
from vpf_gym.envs.batch_truth import HorizonBatch
from vpf_gym.envs.batch_world import RobotBatch, ScalarRobots
from vpf_gym.envs.core import checked_delay
from vpf_gym.envs.ground import Floor
from vpf_gym.envs.task import reward_terms
from vpf_gym.envs.vector_io import (
    copy_info_rows,
    copy_rows,
    frame_info,
    gymnasium_infos,
    info_columns,
    new_obs,
    period_columns,
    put_info,
    put_obs,
    put_step_info,
    sub_env_seeds,
)
from vpf_gym.envs.vector_observe import observe_rows
from vpf_gym.envs.vector_render import SubEnvPictures
from vpf_gym.envs.visual_path_follow import VisualPathFollowEnv

# Up to this many sub-envs the robots run the scalar tick one by one (ScalarRobots):
# below it NumPy's per-call cost makes the batched tick dearer (same trajectories).
SCALAR_TICK_MAX = 12  # measured: scalar 1.5x faster at N = 8, equal at N = 16
RENDER_MODES = ["rgb_array"]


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

    The compute delay d = :attr:`compute_delay` [s] is the single env's, one value for
    all sub-envs: each action takes effect d after its frame, and with d >= Ts every
    sub-env misses floor(d / Ts) frames per step (whole periods on its previous command,
    rewards summed, each frame in ``info["skipped_frames"]``), the same count for all.
    A sub-env whose episode ends among them ends there (its observation, reward and
    info are those of that period, as in the single env), while the others run on.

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
    ``camera``, ``randomization``, ``task``, any ``TaskConfig`` field, ``render_mode``).
    ``render_mode="rgb_array"``: :meth:`render` returns a tuple of N frames, frame i
    the single env's ``render()`` of sub-env i (as Gymnasium's ``SyncVectorEnv``);
    ``"human"`` is refused (one window for N robots: watch a single env instead).

    ``info`` holds (N,) arrays (``pose`` (N, 3), ``wheel_speeds`` and ``wheel_refs``
    (N, 2)) of the single env's keys ``Z``, ``theta_r``, ``curvature``, ``s``,
    ``progress``, ``path_visible``, ``v``, ``omega``, ``is_success``, ``v_cmd``,
    ``omega_cmd``, ``time``, ``pose``, ``wheel_speeds``, ``wheel_refs`` and
    ``reward_terms`` (a dict of arrays), each with its ``_key`` mask (all True). The
    terms inside ``reward_terms`` and the single env's step-only keys ``compute_delay``
    [s] (float), ``frames_dropped`` (int) and ``skipped_frames`` (an object array,
    element i sub-env i's list of dicts) are masked to the sub-envs that stepped: one
    reset by the autoreset reports the reset's info, which has none of them. Keys and
    masks are those of Gymnasium's ``SyncVectorEnv`` of single envs (tested). ``time``
    [s] counts the periods Ts run, dropped ones included; the time limit counts steps.

    ## Version History

    * v0: initial version.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES}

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
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"VisualPathFollowVectorEnv: render_mode must be None or 'rgb_array' (render() "
                f"returns one frame per sub-env), got {render_mode!r}; 'human' shows one "
                "window, so watch a single VisualPathFollowEnv with render_mode='human'"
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
        self.envs = [first] + [VisualPathFollowEnv(**kwargs) for _ in range(n - 1)]
        for env in self.envs[1:]:
            env.path = first.path  # a fixed path is one object (random ones are redrawn)
        self.camera, self.task_spec = first.camera, first.task_spec
        self.obs_type, self.action_type = obs_type, action_type
        self._core = first._core
        self._action = first._core.action
        self._obs = first._core.obs
        self.compute_delay = self.task.compute_delay
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self._pictures = SubEnvPictures(n, self.camera, self.robot_config) if render_mode else None

        robots = ScalarRobots if n <= SCALAR_TICK_MAX else RobotBatch
        self.robots: RobotBatch | ScalarRobots = robots(n, self.robot_config)
        self.truth = HorizonBatch(n, self.camera, self.task.view_window)
        rnd = first.randomization
        self._floor_varies = first._random_path or rnd.floor_texture > 0 or rnd.line_width > 0
        self._shared_floor: Floor | None = None
        self._texel_maps = np.zeros((n, 3, 3))  # each sub-env's floor: world -> texel
        # Per sub-env, zeroed by its reset: periods Ts run (info["time"]) and env steps
        # taken (the time limit) in the episode, which differ once frames are dropped.
        self._steps = np.zeros(n, dtype=np.int64)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._path_steps = np.zeros(n, dtype=np.int64)  # env steps on each random path
        self._prev_s = np.zeros(n)  # [m]
        self._prev_action = np.zeros((n, self.single_action_space.shape[0]))
        # The command driving each robot, for the info of dropped frames: v [m/s],
        # omega [rad/s], wheel refs [rad/s] (2, N); zero (at rest) after a reset.
        self._command = (np.zeros(n), np.zeros(n), np.zeros((2, n)))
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
        seeds = sub_env_seeds(seed, n)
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
            copy_info_rows(cols, self._last_cols, keep)
        self._autoreset[mask] = False
        self._started = True
        return self._finish(obs, cols)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step(): no episode has started")
        n = self.num_envs
        a = self._action.validate_batch(actions)
        if a.shape[0] != n:
            raise ValueError(
                f"actions must have shape {self.action_space.shape} (one row per sub-env), "
                f"got {np.shape(actions)}"
            )
        command = self._action.batch_command(a)
        resetting = self._autoreset.copy()
        stepped = ~resetting
        running = stepped.copy()  # the sub-envs whose step has not ended yet
        self._elapsed += stepped
        self._path_steps += stepped
        # As the single env: the agent was busy for d = compute_delay, so the floor(d / Ts)
        # frames captured meanwhile are dropped (whole periods on the previous command),
        # then the new command takes effect d mod Ts into the next period. The count is
        # the same for every sub-env; only where an episode ends differs.
        robots, dt, delay = self.robots, self.task.dt, self._compute_delay
        total = robots.ticks_in(dt)
        dropped = math.floor(delay / dt + 1e-9)  # the tolerance keeps 0.6 / 0.2 at 3
        late = min(robots.ticks_in(max(delay - dropped * dt, 0.0)), total)
        obs = self._new_obs()
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        skipped: list[list[dict[str, Any]]] = [[] for _ in range(n)] if dropped else []
        ended_early: dict[str, Any] | None = None  # info columns of episodes ended there
        for _ in range(dropped):
            if not running.any():
                break
            robots.advance_ticks(total)
            # The previous action again: no action change within dropped frames.
            period, truth, r, ended = self._period(self._prev_action, running, self._command)
            reward[running] += r[running]
            ended &= running
            if ended.any():  # these episodes ended before the new command took effect
                if ended_early is None:
                    ended_early = info_columns(n)
                self._observe(obs, truth, period["pose"], ended)
                copy_info_rows(ended_early, period, ended)
                terminated |= ended
                running &= ~ended
            for i in np.nonzero(running)[0]:
                skipped[i].append(frame_info(period, int(i)))
        cols = ended_early
        if running.any():
            robots.advance_ticks(late)
            robots.set_wheel_refs(command[2], mask=running)
            robots.advance_ticks(total - late)
            for mine, new in zip(self._command, command, strict=True):
                mine[..., running] = new[..., running]
            period, truth, r, ended = self._period(a, running, command)
            reward[running] += r[running]
            terminated |= ended & running
            self._observe(obs, truth, period["pose"], running)
            if cols is None:
                cols = period  # every sub-env that stepped ended its step here
            else:
                copy_info_rows(cols, period, running)
        if cols is None:  # every sub-env was reset, or ended among the dropped frames
            cols = info_columns(n)
        put_step_info(cols, stepped, delay, skipped)
        truncated = np.zeros(n, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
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

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per sub-env, as Gymnasium's ``SyncVectorEnv.render`` returns them.

        With ``render_mode="rgb_array"`` a tuple of N RGB uint8 frames, frame i what the
        single env's :meth:`~VisualPathFollowEnv.render` returns for sub-env i (a
        top-down view of floor, path, trail and robot with the camera image inset) at
        the end of its last step or reset. Draws nothing from any random stream, so it
        never changes an episode. Without a ``render_mode`` it warns and returns None.
        """
        if self._pictures is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if not self._started:
            raise RuntimeError("call reset() before render(): there is no episode to draw")
        return self._pictures.frames(self.envs, self._last_cols)

    def camera_images(self) -> tuple[np.ndarray, ...]:
        """Each sub-env's camera image, RGB uint8 (height, width, 3): the render insets,
        as the single env's :meth:`~VisualPathFollowEnv.camera_image` (the last observed
        image, a grey one as RGB, noise included; for ``state`` observations the
        noise-free view at the robot's pose). Copies, drawn from no random stream. Needs
        ``render_mode="rgb_array"``: only then does the env keep the observed images."""
        if self._pictures is None:
            raise RuntimeError(
                "camera_images() needs render_mode='rgb_array': without it the vector env "
                "does not keep the observed images"
            )
        if not self._started:
            raise RuntimeError("call reset() first: there is no camera image yet")
        poses = self._last_cols["pose"]
        return tuple(
            self._pictures.camera_image(i, env.floor, (poses[i, 0], poses[i, 1], poses[i, 2]))
            for i, env in enumerate(self.envs)
        )

    @property
    def compute_delay(self) -> float:
        """[s] Delay d from a frame to its action taking effect, in [0, 10] s, one for
        all sub-envs (initially ``task.compute_delay``; settable between steps).

        As the single env: d < Ts runs the previous command for d (rounded to the
        inner-loop tick), the new one for the rest of the period; d >= Ts also drops
        floor(d / Ts) frames of every sub-env (listed in ``info["skipped_frames"]``).
        """
        return self._compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._compute_delay = checked_delay(type(self).__name__, delay)

    def close_extras(self, **kwargs: Any) -> None:
        # (also reached from VectorEnv.__del__ after an __init__ that raised: Gymnasium
        # 1.2 closes there, so nothing set in __init__ may be assumed)
        pictures = getattr(self, "_pictures", None)
        if pictures is not None:
            pictures.close()
        for env in getattr(self, "envs", ()):
            env.close()

    # ------------------------------------------------------------------ internals
    def _reset_one(
        self, i: int, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset sub-env i (its own path, floor recipe, start) and load it into the batch."""
        env = self.envs[i]
        drawn = self._obs.image or self._pictures is not None
        if drawn and not self._floor_varies and env._floor_recipe is None:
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
        if self._pictures is not None:
            self._pictures.start(i, env)
        self.robots.reset(i, *env.robot.pose)
        self.truth.set_path(i, env.path)
        self._steps[i] = 0
        self._elapsed[i] = 0
        self._prev_s[i] = env._last["s"]
        self._prev_action[i] = 0.0
        for part in self._command:
            part[..., i] = 0.0
        self._odometry[:, i] = 0.0
        self._measured[:, i] = 0.0
        return obs, info

    def _period(
        self, action: np.ndarray, rows: np.ndarray, command: tuple[np.ndarray, ...]
    ) -> tuple[dict[str, Any], dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Close one period Ts of the sub-envs in ``rows`` (N,) bool, driven by ``action``
        (N, n) and ``command`` (v, omega, wheel refs): the single env's ``_end_period``.

        Returns the period's info columns and ground truth (all rows; the caller keeps
        those of ``rows``), the reward (N,) and whether each episode ended (N,) bool.
        The state of the sub-envs outside ``rows`` (episodes ended or being reset) is left
        as it was; their robots tick on in the batch, but are reset before they count.
        """
        dt = self.task.dt
        poses = self.robots.poses()
        self._measure_velocity(rows)
        truth = self.truth.compute(poses)
        self._steps[rows] += 1
        s, prev_s = truth["s"], self._prev_s
        lengths = self.truth._length
        success = (s >= lengths - self.task.end_tolerance) & (prev_s >= 0.5 * lengths)
        lost = ~truth["visible"]
        # A jump of P_r between branches of a self-crossing path is not progress.
        max_ds = 2.0 * self.robot_config.wheel_speed_max * dt
        ds = np.clip(s - prev_s, -max_ds, max_ds)
        change = np.abs(action - self._prev_action).sum(axis=1)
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
        self._prev_s[rows] = s[rows]
        self._prev_action[rows] = action[rows]
        if self._pictures is not None:
            self._pictures.moved(poses, rows)
        cols = period_columns(
            truth,
            poses,
            self.truth._length,
            success,
            self._measured,
            self.robots.wheel_speeds,
            command,
            terms,
            self._steps * dt,
        )
        return cols, truth, reward, success | lost

    def _measure_velocity(self, rows: np.ndarray) -> None:
        """The host's odometry of the sub-envs in ``rows``, as the single env's."""
        angles = self.robots.measured_angles
        rates = (angles - self._odometry) / self.task.dt
        cfg = self.robot_config
        v1, v2 = cfg.wheel_radius * rates[0], cfg.wheel_radius * rates[1]
        measured = np.stack([0.5 * (v1 + v2), (v1 - v2) / cfg.track_width])
        self._measured[:, rows] = measured[:, rows]
        self._odometry[:, rows] = angles[:, rows]

    def _observe(
        self, obs: Any, truth: dict[str, np.ndarray], poses: np.ndarray, rows: np.ndarray
    ) -> None:
        """Write the observations of the sub-envs in ``rows`` (N,) bool into ``obs``."""
        observe_rows(self, obs, truth, poses, rows)

    def _new_obs(self) -> Any:
        return new_obs(self.observation_space)  # every row is written before it is returned

    def _finish(self, obs: Any, cols: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        """Remember the batch (for masked resets, render); it and the infos.

        Each call returns a new batch (no copy needed); the env reads its rows again only
        for a later ``reset(options={"reset_mask": ...})`` of the other sub-envs."""
        self._obs_buffer = obs
        self._last_cols = cols
        return obs, gymnasium_infos(cols, self.num_envs)
