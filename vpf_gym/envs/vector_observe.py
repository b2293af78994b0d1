"""The vector env's observations: the single env's, written row by row into a batch."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from vpf_gym.envs.ground import FLOOR_RGB
from vpf_gym.envs.vector_io import put_obs
from vpf_gym.vision.raster import image_to_texel_batch

if TYPE_CHECKING:
    from vpf_gym.envs.vector import VisualPathFollowVectorEnv


def observe_rows(
    venv: VisualPathFollowVectorEnv,
    obs: Any,
    truth: dict[str, np.ndarray],
    poses: np.ndarray,
    rows: np.ndarray,
) -> None:
    """Write the observations of ``venv``'s sub-envs in ``rows`` (N,) bool into ``obs``.

    ``truth`` is the period's ground truth (arrays (N,)), ``poses`` (N, 3) [m, m, rad]
    the robots' poses. Each row is what the single env's ``_observe`` returns at that
    pose, drawing from the sub-env's own random stream where the single env draws
    (camera jitter, image noise) and running its vision estimate for ``features``.
    The images observed are handed to the env's render state when it renders.
    """
    measured, spec, pictures = venv._measured, venv._obs, venv._pictures
    if spec.name == "state":
        vector = np.stack(
            [truth["Z"], truth["theta_r"], truth["curvature"], measured[0], measured[1]],
            axis=1,
        ).astype(np.float32)
        space = venv.single_observation_space
        obs[rows] = np.clip(vector[rows], space.low, space.high)  # type: ignore[attr-defined]
        return
    kind, estimate = spec.image, spec.estimate
    rnd = venv.envs[0].randomization
    plain = not (rnd.camera_jitter or rnd.image_noise or rnd.blur or rnd.brightness)
    if plain and not rnd.contrast and spec.name in ("rgb", "gray"):
        # The single env's warp (Floor.camera_image), written straight into the batch.
        gray, camera = kind == "gray", venv.camera
        size, flags = (camera.width, camera.height), cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        maps = image_to_texel_batch(venv._texel_maps, camera, poses)
        for i in np.nonzero(rows)[0]:
            floor = venv.envs[i].floor
            raster, border = (floor.gray, floor.floor_gray) if gray else (floor.rgb, FLOOR_RGB)
            dst = obs[i, :, :, 0] if gray else obs[i]
            cv2.warpPerspective(
                raster,
                maps[i],
                size,
                dst=dst,
                flags=flags,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=border,
            )
            if pictures is not None:
                pictures.observed(int(i), dst)
        return
    for i in np.nonzero(rows)[0]:
        env = venv.envs[i]
        image = env._camera_image(kind == "gray", tuple(poses[i]))
        if estimate:
            env._core.estimate(image)
        true = (truth["Z"][i], truth["theta_r"][i], truth["curvature"][i])
        o = env._core.observe(image, (measured[0, i], measured[1, i]), true)
        put_obs(obs, int(i), o)
        if pictures is not None:
            pictures.observed(int(i), image)
