"""What the vector env's ``render()`` draws of each sub-env, kept as the single env keeps it.

:class:`SubEnvPictures` draws each sub-env's frame from its
:class:`~vpf_gym.envs.scene.Scene` (the trail of the robot's positions since its reset
and the last observed camera image, the inset) with the single env's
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
from vpf_gym.envs.scene import Scene
from vpf_gym.vision.camera import Camera

if TYPE_CHECKING:
    from vpf_gym.envs.rendering import TopDownRenderer


class SubEnvPictures:
    """The renderers of the sub-envs' frames, seen through ``camera``."""

    def __init__(self, camera: Camera, robot: RobotConfig) -> None:
        self.camera, self.robot = camera, robot
        self._renderers: dict[int, TopDownRenderer] = {}  # by id() of the floor drawn

    def frames(self, scenes: list[Scene], cols: dict[str, Any]) -> tuple[np.ndarray, ...]:
        """One RGB frame per sub-env (``rgb_array``), from the info columns ``cols`` of
        the last step or reset (pose, Z, path_visible) and each sub-env's scene."""
        from vpf_gym.envs.rendering import TopDownRenderer

        frames = []
        for i, scene in enumerate(scenes):
            floor = scene.floor
            renderer = self._renderers.get(id(floor))
            if renderer is None or renderer.floor is not floor:
                renderer = TopDownRenderer(floor, scene.path, self.robot, "rgb_array")
                self._renderers[id(floor)] = renderer
            pose = (float(cols["pose"][i, 0]), float(cols["pose"][i, 1]), float(cols["pose"][i, 2]))
            truth = {"visible": bool(cols["path_visible"][i]), "Z": float(cols["Z"][i])}
            inset = scene.camera_image(self.camera, pose)
            frames.append(renderer.draw(pose, scene.trail, self.camera, inset, truth))
        # Random paths bring new floors: forget the renderers of floors no longer drawn.
        used = {id(scene.floor) for scene in scenes}
        for key in [key for key in self._renderers if key not in used]:
            self._renderers.pop(key).close()
        return tuple(frames)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
