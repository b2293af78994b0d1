"""One simulated robot's world: its path, its floor, its start and its random stream.

A :class:`Scene` is what a sub-env of the simulator has of its own (the single env has
one, the vector env one per sub-env): the path on the floor (a new one per reset for
``path="random"``), the floor's recipe (tape width, texture, mottling seed), the tape
drawn from it (:attr:`tape`, a :class:`~vpf_gym.vision.tape_render.TapeScene` of a few
kB that renders the camera images straight from the path's geometry), the seeded random
stream every draw of the episode comes from (start noise, camera jitter, image noise,
the wheels' true radii :attr:`wheel_radii`), the trail of the robot's positions and the
last image observed (for ``render``). The top-down floor raster (:attr:`floor`, ~20 MB
for a 5 m path) is drawn only when a human view (``render``) asks for it. It is
public: a user or a test reads ``scene.path``, ``scene.tape`` and ``scene.np_random``
instead of an env's internals.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpf_gym.config import (
    CameraConfig,
    RandomizationConfig,
    RobotConfig,
    TaskConfig,
    WebcamConfig,
)
from vpf_gym.draws import uniform
from vpf_gym.envs.ground import Floor, floor_recipe, perturb_image
from vpf_gym.envs.webcam import Webcam
from vpf_gym.paths import Path, make_path
from vpf_gym.paths.laid import laid_by_hand
from vpf_gym.vision.camera import Camera
from vpf_gym.vision.tape_render import TapeScene, render

FIXED_FLOOR_SEED = 0  # floor mottling of fixed paths: the same floor for every episode
RESET_OPTIONS = ("start_s", "start_offset", "start_heading")  # reset(options=...) keys


class Scene:
    """Path, floor, random stream, trail and last image of one simulated robot.

    ``path`` is the task's fixed path (shared between scenes) or, for
    ``task.path == "random"``, replaced at :meth:`reset`. ``np_random`` is the
    episode's random stream: set by the env before :meth:`reset` (a seeded reset gives
    a new one, as ``gymnasium.Env.reset(seed=...)`` does). ``wheel_radii`` [m]
    (right, left): the true rolling radii of the episode's robot, drawn at
    :meth:`reset` with ``randomization.wheel_radius`` (else ``robot.wheel_radius``).
    """

    def __init__(
        self,
        task: TaskConfig,
        randomization: RandomizationConfig,
        camera_config: CameraConfig,
        path: Path,
        webcam: WebcamConfig | None = None,
        robot: RobotConfig | None = None,
    ) -> None:
        self.task, self.randomization, self.camera_config = task, randomization, camera_config
        self.nominal_wheel_radius = (robot or RobotConfig()).wheel_radius  # [m]
        self.wheel_radii = (self.nominal_wheel_radius, self.nominal_wheel_radius)
        # the webcam's image formation, when it differs from the ideal camera's
        self.webcam = Webcam(webcam, camera_config, task.dt) if webcam and webcam.enabled else None
        self.random_path = isinstance(task.path, str) and task.path == "random"
        self.design = path  # the path as designed; `path` is the tape as laid
        self.path = path
        self.np_random: np.random.Generator | None = None
        self.recipe: tuple[float, float, int] | None = None  # tape width, texture, seed
        self._floor: Floor | None = None
        self._tape: TapeScene | None = None
        self._floor_owner: Scene | None = None  # the scene whose raster this one shares
        self.path_steps_used = 0  # env steps on the current random path (path_steps)
        self.trail: list[tuple[float, float]] = []  # [m] robot positions this episode
        self.observed_image: np.ndarray | None = None  # the last observed camera image

    @property
    def floor_varies(self) -> bool:
        """Whether resets draw new floors (random paths, tape width, texture or laying)."""
        return self.random_path or self._randomized_floor

    @property
    def _randomized_floor(self) -> bool:
        """Whether every reset draws the floor anew whatever the path (tape width,
        texture, the tape laid by hand)."""
        rnd = self.randomization
        return rnd.floor_texture > 0 or rnd.line_width > 0 or rnd.tape_deviation > 0

    def reset(self, seeded: bool, options: dict[str, Any] | None) -> tuple[float, float, float]:
        """A new episode's path and floor as the task asks; returns the start (s [m],
        Z [m], theta_r [rad]) with its noise, drawn from :attr:`np_random`.

        ``seeded``: the reset was given a seed (a random path is then always new).
        ``options``: :data:`RESET_OPTIONS` overriding the task's start.
        """
        task = self.task
        start = {k: getattr(task, k) for k in RESET_OPTIONS}
        if options:
            unknown = sorted(set(options) - set(RESET_OPTIONS))
            if unknown:
                raise ValueError(
                    f"unknown reset option(s) {unknown}; allowed: {', '.join(RESET_OPTIONS)}"
                )
            start.update(options)
        rng, rnd = self.rng, self.randomization
        # The floor is redrawn only when something about it is random. Its recipe is
        # drawn now, so the random stream does not depend on whether images are used.
        kept = self.recipe is not None and self.path_steps_used < self.task.path_steps
        new_path = self.random_path and (seeded or not kept)
        varies = new_path or self._randomized_floor
        if new_path:
            self.design = self.path = make_path("random", rng, self.task.path_options)
            self.path_steps_used = 0
        if rnd.tape_deviation > 0:  # the tape laid anew along the design
            self.path = laid_by_hand(self.design, rng, rnd.tape_deviation)
        if self.recipe is None or varies:
            self.new_floor_recipe(rng if varies else None)
        z0 = start["start_offset"] + uniform(rng, -rnd.start_offset, rnd.start_offset)
        th0 = start["start_heading"] + uniform(rng, -rnd.start_heading, rnd.start_heading)
        if self.webcam is not None:
            self.webcam.start(rng, rnd)
        # The tyres' true rolling radii, drawn last (and only when randomized), so every
        # configuration without them keeps its random stream.
        r = self.nominal_wheel_radius
        if rnd.wheel_radius > 0:
            u_right, u_left = rng.uniform(-rnd.wheel_radius, rnd.wheel_radius, 2).tolist()
            self.wheel_radii = (r * (1.0 + u_right), r * (1.0 + u_left))
        else:
            self.wheel_radii = (r, r)
        return float(start["start_s"]), z0, th0

    @property
    def rng(self) -> np.random.Generator:
        if self.np_random is None:
            raise RuntimeError("the scene has no random stream: reset the env first")
        return self.np_random

    def new_floor_recipe(self, rng: np.random.Generator | None) -> None:
        """Draw tape width, floor texture and mottling seed; ``None``: the fixed floor."""
        width = self.path.line_width or self.task.line_width
        self.recipe = floor_recipe(width, self.randomization, rng, FIXED_FLOOR_SEED)
        self._floor = self._tape = self._floor_owner = None

    def share_floor(self, other: Scene) -> None:
        """Use ``other``'s tape and floor raster (same path and fixed recipe): one for all."""
        if other.recipe is None:
            other.new_floor_recipe(None)
        self.recipe = other.recipe
        self._tape = other.tape
        self._floor_owner = other

    @property
    def tape(self) -> TapeScene:
        """The tape on the floor of the current path, what the camera images are drawn
        from (built on first use: ~0.1 ms, a few kB)."""
        if self._tape is None:
            width, texture, seed = self._checked_recipe()
            self._tape = TapeScene.from_path(self.path, width, texture_std=texture, seed=seed)
        return self._tape

    @property
    def floor(self) -> Floor:
        """The top-down raster of the floor (2 mm texels), for the human view of
        ``render`` only: drawn when first asked for."""
        if self._floor_owner is not None:
            return self._floor_owner.floor
        if self._floor is None:
            width, texture, seed = self._checked_recipe()
            self._floor = Floor(self.path, width, np.random.default_rng(seed), texture)
        return self._floor

    def _checked_recipe(self) -> tuple[float, float, int]:
        if self.recipe is None:
            raise RuntimeError("call reset() first")
        return self.recipe

    def start_episode(self, position: tuple[float, float]) -> None:
        """The robot was placed at ``position`` [m]: a new trail, nothing observed."""
        self.trail = [position]
        self.observed_image = None

    def moved(self, position: tuple[float, float]) -> None:
        """One period ended with the robot at ``position`` [m]: the last image is stale."""
        self.trail.append(position)
        self.observed_image = None

    def draw(self, camera: Camera, pose: tuple[float, float, float], gray: bool) -> np.ndarray:
        """The ideal camera's image at ``pose`` by the task's renderer (no randomness)."""
        if self.task.renderer == "raster":
            return self.floor.camera_image(camera, pose, gray=gray)
        return render(self.tape, pose, camera, gray=gray)

    def observe(
        self,
        camera: Camera,
        pose: tuple[float, float, float],
        gray: bool,
        motion: tuple[float, float] = (0.0, 0.0),
    ) -> np.ndarray:
        """The observed camera image at ``pose`` of a robot moving at ``motion`` (v
        [m/s], omega [rad/s]): the webcam's if one is configured, with the configured
        camera jitter and photometric randomization drawn from :attr:`np_random`; kept
        for :meth:`camera_image` until the robot moves."""
        rnd = self.randomization
        if self.webcam is not None:
            image = self.webcam.image(self.tape, np.asarray(pose), *motion, self.rng, gray)
        else:
            if rnd.camera_jitter > 0:
                rng, cfg = self.rng, self.camera_config
                camera = Camera.from_config(
                    cfg.replace(
                        z=max(1e-3, cfg.z + rng.normal(0.0, rnd.camera_jitter)),
                        tilt=float(
                            np.clip(cfg.tilt + rng.normal(0.0, rnd.camera_jitter), 0.05, 1.5)
                        ),
                    )
                )
            image = self.draw(camera, pose, gray)
        if rnd.image_noise or rnd.blur or rnd.brightness or rnd.contrast:
            image = perturb_image(
                image, self.rng, rnd.image_noise, rnd.blur, rnd.brightness, rnd.contrast
            )
        self.observed_image = image
        return image

    def camera_image(self, camera: Camera, pose: tuple[float, float, float]) -> np.ndarray:
        """RGB uint8 (h, w, 3), a copy: the last observed image (a grey one as RGB) if
        the robot has not moved since, else the noise-free view at ``pose`` through
        ``camera``. Draws nothing from :attr:`np_random`."""
        image = self.observed_image
        if image is None:
            return self.draw(camera, pose, False)
        if image.ndim == 2:
            return np.repeat(image[:, :, None], 3, axis=2)
        return image.copy()
