"""What the vector env's ``render()`` draws of each sub-env, kept as the single env keeps it.

:class:`SubEnvPictures` holds per sub-env what :meth:`VisualPathFollowEnv.render
<vpf_gym.envs.visual_path_follow.VisualPathFollowEnv.render>` reads from the single env:
the trail of the robot's positions since its reset and the last observed camera image
(the inset), and draws the frames with the single env's
:class:`~vpf_gym.envs.rendering.TopDownRenderer`, one per floor raster (shared by the
sub-envs on one floor). The pose and the truth drawn are the sub-env's at the end of its
last step (its info), so a sub-env whose episode ended among dropped frames is drawn
where it ended, as the single env draws it, although its robot in the batch ticked on.
Nothing here draws from a random stream, so rendering never changes an episode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from vpf_gym.config import RobotConfig
from vpf_gym.vision.camera import Camera

if TYPE_CHECKING:
    from vpf_gym.envs.ground import Floor
    from vpf_gym.envs.rendering import TopDownRenderer
    from vpf_gym.envs.visual_path_follow import VisualPathFollowEnv


class SubEnvPictures:
    """Trails, insets and renderers of ``num`` sub-envs seen through ``camera``."""

    def __init__(self, num: int, camera: Camera, robot: RobotConfig) -> None:
        self.camera, self.robot = camera, robot
        self.trails: list[list[tuple[float, float]]] = [[] for _ in range(num)]  # [m]
        # The last observed image per sub-env (RGB (h, w, 3) or grey (h, w) uint8, as
        # observed); None: nothing observed (``state``), the inset is then the noise-free
        # view at the pose, as the single env's camera_image() makes it.
        self.images: list[np.ndarray | None] = [None] * num
        self._renderers: dict[int, TopDownRenderer] = {}  # by id() of the floor drawn

    def start(self, i: int, env: VisualPathFollowEnv) -> None:
        """Sub-env ``i`` was reset through the single env ``env``: take its trail and image."""
        self.trails[i] = list(env._trail)
        image = env._observed_image
        self.images[i] = None if image is None else image.copy()

    def moved(self, poses: np.ndarray, rows: np.ndarray) -> None:
        """One period Ts ended for the sub-envs in ``rows`` (N,) bool, now at ``poses``."""
        for i in np.nonzero(rows)[0]:
            self.trails[i].append((float(poses[i, 0]), float(poses[i, 1])))
            self.images[i] = None  # the robot moved: the last image is stale

    def observed(self, i: int, image: np.ndarray) -> None:
        """Sub-env ``i`` observed ``image`` (copied: the caller's batch goes to the user)."""
        self.images[i] = image.copy()

    def camera_image(self, i: int, floor: Floor, pose: tuple[float, float, float]) -> np.ndarray:
        """Sub-env ``i``'s inset, RGB uint8 (h, w, 3): the last observed image (a grey one
        as RGB) or, with none since the robot moved, the noise-free view at ``pose``."""
        image = self.images[i]
        if image is None:
            return floor.camera_image(self.camera, pose)
        if image.ndim == 2:
            return np.repeat(image[:, :, None], 3, axis=2)
        return image.copy()

    def frames(
        self, envs: list[VisualPathFollowEnv], cols: dict[str, Any]
    ) -> tuple[np.ndarray, ...]:
        """One RGB frame per sub-env (``rgb_array``), from the info columns ``cols`` of
        the last step or reset (pose, Z, path_visible) and each sub-env's floor."""
        from vpf_gym.envs.rendering import TopDownRenderer

        frames = []
        for i, env in enumerate(envs):
            floor = env.floor
            renderer = self._renderers.get(id(floor))
            if renderer is None or renderer.floor is not floor:
                renderer = TopDownRenderer(floor, env.path, self.robot, "rgb_array")
                self._renderers[id(floor)] = renderer
            pose = (float(cols["pose"][i, 0]), float(cols["pose"][i, 1]), float(cols["pose"][i, 2]))
            truth = {"visible": bool(cols["path_visible"][i]), "Z": float(cols["Z"][i])}
            inset = self.camera_image(i, floor, pose)
            frames.append(renderer.draw(pose, self.trails[i], self.camera, inset, truth))
        # Random paths bring new floors: forget the renderers of floors no longer drawn.
        used = {id(env.floor) for env in envs}
        for key in [key for key in self._renderers if key not in used]:
            self._renderers.pop(key).close()
        return tuple(frames)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
