"""VisualPathFollow-v1 as a native vector env: N robots stepped together in NumPy."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vpf_gym.config import (
    CameraConfig,
    RandomizationConfig,
    RobotConfig,
    TaskConfig,
    WebcamConfig,
)
from vpf_gym.envs.core import TaskCore, checked_delay
from vpf_gym.envs.overlap import StepOverlap
from vpf_gym.envs.scene import Scene
from vpf_gym.envs.sim_backend import SCALAR_TICK_MAX, SimBackend
from vpf_gym.envs.step_info import (
    copy_info_rows,
    copy_rows,
    gymnasium_infos,
    new_obs,
    sub_env_seeds,
)
from vpf_gym.envs.vector_render import SubEnvPictures
from vpf_gym.envs.visual_path_follow import VisualPathFollowEnv
from vpf_gym.vision.threads import check_num_threads

RENDER_MODES = ["rgb_array"]
__all__ = ["SCALAR_TICK_MAX", "VisualPathFollowVectorEnv"]


class VisualPathFollowVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` robots of :class:`~vpf_gym.envs.visual_path_follow.VisualPathFollowEnv`'s
    task (read its docstring for the task, spaces, reward and episode end) stepped together
    by the same task core (:class:`~vpf_gym.envs.core.TaskCore`, over N rows) on the batched
    simulator (:class:`~vpf_gym.envs.sim_backend.SimBackend`): the N robots are N bodies of
    one ``pymunk.Space`` (no shapes, so they never collide) whose inner-loop tick (PID,
    motors, tyre forces, encoders) runs in one compiled loop over all of them
    (:class:`~vpf_gym.envs.batch_world.RobotBatch`, bit-identical to the single env's tick;
    with ``SCALAR_TICK_MAX`` = 1 robot the scalar tick runs instead, which is
    faster there), and the ground truth at the horizon line
    (:class:`~vpf_gym.envs.batch_truth.HorizonBatch`), odometry, commands and reward are
    array operations too; so are resets: the sub-envs that start an episode draw their paths
    and starts each from its own random stream, then are placed, zeroed and observed
    together (:meth:`~vpf_gym.envs.sim_backend.SimBackend.reset_rows`). The images of a step
    are drawn in one batch from each sub-env's tape geometry
    (:func:`vpf_gym.vision.tape_render.render_batch`, a few kB per sub-env whatever the
    path) and ``features`` runs the vision module on them in one batch
    (:func:`vpf_gym.vision.features.extract_batch`), both split over ``num_threads`` threads
    (the same images and estimates for any number); with more than one thread a worker
    draws some of the stepped sub-envs' images from the moment the robots have moved,
    while the ground truth, rewards and resets are computed
    (:mod:`vpf_gym.envs.overlap`). Each sub-env's path, floor and random stream are its
    public :class:`~vpf_gym.envs.scene.Scene`, ``env.scenes[i]``. Sub-env i
    behaves exactly like a single env reset with seed ``seed + i``: its own path
    (``path="random"``), randomization, random stream and episode
    (``tests/test_vector_env.py`` checks it step by step); with ``path="random",
    path_steps=k`` each sub-env keeps its path (and its tape) until k of its env steps were
    spent on it, as the single env does.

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

    ``gym.make_vec("VisualPathFollow-v1", num_envs=64, **kwargs)``, or
    ``VisualPathFollowVectorEnv(num_envs, max_episode_steps=None, **kwargs)`` with the
    single env's keyword arguments (``obs_type``, ``action_type``, ``path``, ``robot``,
    ``camera``, ``randomization``, ``task``, any ``TaskConfig`` field, ``render_mode``)
    and ``num_threads`` (threads for the images and the vision estimate: 1, the default,
    the calling thread; None one per CPU; any other int >= 1).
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
        webcam: WebcamConfig | Mapping[str, Any] | None = None,
        num_threads: int | None = 1,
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
        # The single env validates every argument (and names itself in the errors).
        first = VisualPathFollowEnv(
            obs_type=obs_type,
            action_type=action_type,
            robot=robot,
            camera=camera,
            randomization=randomization,
            task=task,
            webcam=webcam,
            **task_fields,
        )
        self.task, self.robot_config = first.task, first.robot_config
        self.randomization, self.camera = first.randomization, first.camera
        self.obs_type, self.action_type = obs_type, action_type
        self.backend = SimBackend(
            n,
            self.task,
            self.robot_config,
            self.camera,
            first.camera_config,
            self.randomization,
            batched=True,
            pictures=render_mode is not None,
            num_threads=check_num_threads(type(self).__name__, num_threads),
            webcam=first.webcam_config,
        )
        self._core = TaskCore(
            self.task,
            self.robot_config,
            self.camera,
            obs_type,
            action_type,
            type(self).__name__,
            self.backend,
            num_threads=self.backend.num_threads,
        )
        self.task_spec = self._core.spec
        self.scenes: list[Scene] = self.backend.scenes
        self.robots = self.backend.robots
        self.single_observation_space = self._core.observation_space
        self.single_action_space = self._core.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self._pictures = SubEnvPictures(self.camera, self.robot_config) if render_mode else None
        self._drawn = bool(self._core.obs.image) or self._pictures is not None
        self._elapsed = np.zeros(n, dtype=np.int64)  # env steps per episode (time limit)
        self._autoreset = np.zeros(n, dtype=bool)
        self._obs_buffer: Any = None  # the last batch of observations
        self._last_cols: dict[str, Any] = {}  # the last info columns
        self._started = False
        # a worker draws stepped rows during the rest of a step (more than one thread)
        self._overlap = (
            StepOverlap(self.backend.num_threads) if self.backend.num_threads > 1 else None
        )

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
        obs = new_obs(self.observation_space)
        cols = self._core.new_columns()
        self._reset_rows(mask, seeds, options or None, obs, cols)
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
        a = self._core.action.validate_batch(actions)
        if a.shape[0] != n:
            raise ValueError(
                f"actions must have shape {self.action_space.shape} (one row per sub-env), "
                f"got {np.shape(actions)}"
            )
        resetting = self._autoreset.copy()
        stepped = ~resetting
        self._elapsed += stepped
        self.backend.count_steps(stepped)
        obs = new_obs(self.observation_space)
        # The observations of the stepped and the reset rows in one batch at the end; on
        # more than one thread, and when images draw from no random stream, a worker
        # draws a share of the stepped rows from when the robots have moved until then
        # (vpf_gym.envs.overlap).
        overlap = self._overlap if self.backend.images_are_pure else None
        pending = int(stepped.sum())
        early = overlap.worker_rows(pending, n) if overlap is not None else 0
        threads = overlap.pending_threads(early, pending) if overlap is not None else None
        try:
            reward, terminated, _, cols = self._core.step(
                a, stepped, obs, observe=False, early=early
            )
            if resetting.any():
                self._reset_rows(resetting, [None] * n, None, obs, cols, observe=False)
            main_time = self._core.time_since_moved()
            self._core.observe_pending(obs, threads)
        except BaseException:  # (the worker ends its drawing before the error goes on)
            self._core.abandon_observing()
            raise
        drawn, worker_time = self._core.finish_observing(obs)
        if overlap is not None:
            overlap.record(main_time, drawn, worker_time)
        truncated = np.zeros(n, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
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
        return self._pictures.frames(self.scenes, self._last_cols)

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
            scene.camera_image(self.camera, (poses[i, 0], poses[i, 1], poses[i, 2]))
            for i, scene in enumerate(self.scenes)
        )

    @property
    def compute_delay(self) -> float:
        """[s] Delay d from a frame to its action taking effect, in [0, 10] s, one for
        all sub-envs (initially ``task.compute_delay``; settable between steps).

        As the single env: d < Ts runs the previous command for d (rounded to the
        inner-loop tick), the new one for the rest of the period; d >= Ts also drops
        floor(d / Ts) frames of every sub-env (listed in ``info["skipped_frames"]``).
        """
        return self._core.compute_delay

    @compute_delay.setter
    def compute_delay(self, delay: float) -> None:
        self._core.compute_delay = checked_delay(type(self).__name__, delay)

    def close_extras(self, **kwargs: Any) -> None:
        # (also reached from VectorEnv.__del__ after an __init__ that raised: Gymnasium
        # 1.2 closes there, so nothing set in __init__ may be assumed)
        pictures = getattr(self, "_pictures", None)
        if pictures is not None:
            pictures.close()

    # ------------------------------------------------------------------ internals
    def _reset_rows(
        self,
        rows: np.ndarray,
        seeds: list[int | None],
        options: dict[str, Any] | None,
        obs: Any,
        cols: dict[str, Any],
        observe: bool = True,
    ) -> None:
        """Start new episodes in ``rows``: each scene's own path, floor and start drawn
        from its random stream (reseeded with ``seeds[i]`` where given), as the single
        env's reset; then their first observations (``observe`` False: left to
        ``TaskCore.observe_pending``) and infos into ``obs`` and ``cols``."""
        indices = np.nonzero(rows)[0]
        seeded = np.array([seeds[i] is not None for i in indices.tolist()], dtype=bool)
        for i in indices.tolist():
            scene, seed = self.scenes[i], seeds[i]
            if seed is not None or scene.np_random is None:
                scene.np_random, _ = seeding.np_random(seed)
            if self._drawn:
                self.backend.share_floor(i)  # one raster for every fixed floor
        self.backend.reset_rows(indices, seeded, options)
        self._elapsed[rows] = 0
        self._core.begin(rows, obs, cols, observe)

    def _finish(self, obs: Any, cols: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        """Remember the batch (for masked resets, render); it and the infos.

        Each call returns a new batch (no copy needed); the env reads its rows again only
        for a later ``reset(options={"reset_mask": ...})`` of the other sub-envs."""
        self._obs_buffer = obs
        self._last_cols = cols
        return obs, gymnasium_infos(cols, self.num_envs)
