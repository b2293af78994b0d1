"""What ``RealRobotEnv(source=..., calibration=...)`` opens: the camera model and source.

* :func:`load_camera`: a ``vpf-gym calibrate`` file, a :class:`Camera`, or (None) the
  ideal camera of ``CameraConfig()`` for dry runs;
* :func:`open_source`: a webcam index or ``/dev/video*``, a video file, a recording
  ``FILE.npz`` (:mod:`vpf_gym.real.recording`, replayed frame by frame), ``"sim"`` (the
  simulated robot's view of the simulator's floor) or a ready :class:`FrameSource`.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from vpf_gym.config import TaskConfig
from vpf_gym.paths import Path
from vpf_gym.real.camera_source import FrameSource, VideoFileSource
from vpf_gym.real.links import Link, SimLink
from vpf_gym.vision.camera import Camera

logger = logging.getLogger(__name__)


def is_sim(source: object) -> bool:
    """``source`` names the synthetic camera (``"sim"``)."""
    return isinstance(source, str) and source.strip().lower() == "sim"


def is_recording(source: object) -> bool:
    """``source`` names a recording to replay (a ``.npz`` file)."""
    return isinstance(source, str) and source.endswith(".npz")


def load_camera(calibration: str | Camera | None) -> Camera:
    """The camera model of a calibration file, a Camera, or the ideal one (None)."""
    if calibration is None:
        logger.warning(
            "RealRobotEnv: no calibration given, using the ideal camera of "
            "CameraConfig() (fine for dry runs, not for a real robot)"
        )
        return Camera.from_config()
    if isinstance(calibration, Camera):
        return calibration
    try:
        return Camera.load(calibration)
    # OpenCV's YAML parser on a malformed file raises cv2.error, or (from the
    # FileStorage constructor) a SystemError wrapping it
    except (cv2.error, SystemError) as exc:
        detail = " ".join(str(exc).split())[:160]
        raise ValueError(
            f"calibration file {calibration!r} is not a valid calibration YAML ({detail})"
        ) from exc


def open_source(
    source: int | str | FrameSource, model: Camera, link: Link, task: TaskConfig
) -> tuple[FrameSource, Path | None]:
    """The frame source ``source`` names, and the path of a dry run (else None).

    ``model`` is the camera model (its size is the webcam's requested mode), ``link``
    the env's link (``"sim"`` needs a :class:`SimLink` to look at), ``task`` gives the
    dry run's path.
    """
    if isinstance(source, FrameSource):
        return source, None
    if isinstance(source, bool) or not isinstance(source, (int, str)):
        raise TypeError(
            "source must be a webcam index, a video file path, a recording FILE.npz, 'sim' "
            f"or a FrameSource, got {source!r}"
        )
    if is_sim(source):
        return _synthetic(model, link, task)
    if isinstance(source, str) and not source.startswith("/dev/"):
        return VideoFileSource(source), None
    from vpf_gym.real.camera_source import WebcamSource

    # the driver may pick another mode: one of another aspect ratio than the
    # calibration is a CameraError (naming both sizes), never a silent resize
    webcam = WebcamSource(
        source, width=model.width, height=model.height, fps=30, size_source="calibration's"
    )
    return webcam, None


def _synthetic(model: Camera, link: Link, task: TaskConfig) -> tuple[FrameSource, Path]:
    """``source="sim"``: the SimLink robot's view of the simulator's floor of ``task.path``
    (the same tape, mottling seed and tape width as ``VisualPathFollow-v1``)."""
    from vpf_gym.paths import make_path
    from vpf_gym.real.camera_source import SyntheticSource
    from vpf_gym.vision.tape_render import TapeScene

    if not isinstance(link, SimLink):
        raise ValueError(
            'source="sim" renders the simulated robot of link="sim" (a SimLink); '
            f"with link {link!r} pass a webcam index, a video file or a FrameSource"
        )
    path = make_path(task.path, np.random.default_rng(0), task.path_options)
    width = path.line_width or task.line_width
    floor = TapeScene.from_path(path, width, seed=0)  # the env's fixed floor (seed 0)
    # One image now: the renderer's first call after an install compiles it (30-45 s),
    # which must not happen in the camera's thread, on the clock of the frame timeout.
    floor.camera_image(model, (0.0, 0.0, 0.0))
    return SyntheticSource(link.drive, model, floor), path
