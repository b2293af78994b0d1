"""A consumer webcam on a moving robot: exposure, lag, noise, lens, mount and mast.

:class:`Webcam` forms one robot's camera images as :class:`~vpf_gym.config.WebcamConfig`
describes (the physics and the laws are in its docstring): per run it draws the mount's
error off the calibration and the exposure (:meth:`Webcam.start`, from the run's
:class:`~vpf_gym.config.RandomizationConfig` ranges); per period it moves the camera
mast's two damped modes, pitch and roll (:meth:`Webcam.advance`, an exact
discretisation: the acceleration held over the period, the roughness' white noise
through the mode's stationary covariance); per frame it renders the tape
(:mod:`vpf_gym.vision.tape_render`) through the camera at its true pose -- calibrated
pose + mount error + mast angles -- at ``blur_samples`` robot poses over the exposure
ending ``lag`` before the frame is used (the poses on the arc the robot's current v and
omega describe backwards), averages them, bends the result through the lens'
radial distortion and adds the sensor noise. The vision module and the agents keep the
calibrated camera: what differs is what they are not told.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vpf_gym.config import CameraConfig, RandomizationConfig, WebcamConfig
from vpf_gym.vision.camera import Camera, intrinsic_matrix, pose_rotation
from vpf_gym.vision.tape_render import TapeScene, render

GRAY_WEIGHTS = np.array([0.299, 0.587, 0.114], np.float32)  # OpenCV's RGB -> grey


class Webcam:
    """The webcam of one simulated robot (``config``) mounted as ``camera_config`` says
    (its calibration); ``dt`` [s] the period between frames."""

    def __init__(self, config: WebcamConfig, camera_config: CameraConfig, dt: float) -> None:
        self.config, self.camera_config, self.dt = config, camera_config, dt
        self.mount = (config.mount_pitch, config.mount_roll, config.mount_height)
        self.exposure = config.exposure  # [s] this run's
        self.mast = np.zeros((2, 2))  # rows pitch, roll: angle [rad], rate [rad/s]
        self._v = 0.0  # [m/s] forward speed at the last period's end
        wn, zeta = 2 * math.pi * config.mast_frequency, config.mast_damping
        self._transition = _oscillator_transition(wn, zeta, dt)
        self._wn = wn
        self._margin, self._maps = _lens_maps(camera_config, config.distortion)

    # ------------------------------------------------------------------ per run
    def start(self, rng: np.random.Generator, rnd: RandomizationConfig) -> None:
        """A new run: draw the mount's error and the exposure, the mast at rest."""
        cfg = self.config
        self.mount = (
            cfg.mount_pitch + float(rng.uniform(-rnd.mount_pitch, rnd.mount_pitch)),
            cfg.mount_roll + float(rng.uniform(-rnd.mount_roll, rnd.mount_roll)),
            cfg.mount_height + float(rng.uniform(-rnd.mount_height, rnd.mount_height)),
        )
        self.exposure = cfg.exposure * (1.0 + float(rng.uniform(-rnd.exposure, rnd.exposure)))
        self.mast[:] = 0.0
        self._v = 0.0

    # ------------------------------------------------------------------ per period
    def advance(self, v: float, omega: float, rng: np.random.Generator) -> None:
        """A period of ``dt`` ended with the robot at forward speed ``v`` [m/s] and turn
        rate ``omega`` [rad/s]: move the mast (acceleration held over the period)."""
        cfg = self.config
        if not (cfg.mast_lean or cfg.roughness):
            return
        a_long = (v - self._v) / self.dt  # [m/s^2]
        self._v = v
        # Forward acceleration leans the mast back (the camera looks higher: pitch < 0);
        # the centripetal v omega to the left leans it right (roll > 0, clockwise image).
        rest = np.array([-cfg.mast_lean * a_long, cfg.mast_lean * v * omega])
        phi = self._transition
        self.mast[:, 0] -= rest
        self.mast = self.mast @ phi.T
        self.mast[:, 0] += rest
        sigma = cfg.roughness * math.sqrt(abs(v))
        if sigma > 0:
            stationary = np.diag([sigma**2, (self._wn * sigma) ** 2])
            q = stationary - phi @ stationary @ phi.T  # the period's noise, exactly
            chol = np.linalg.cholesky(q + 1e-18 * np.eye(2))
            self.mast += rng.standard_normal((2, 2)) @ chol.T

    # ------------------------------------------------------------------ per frame
    def camera(self) -> Camera:
        """The true camera now (mount error and mast angles), on the lens' canvas."""
        pitch, roll, height = self.mount
        return mounted_camera(
            self.camera_config,
            pitch + self.mast[0, 0],
            roll + self.mast[1, 0],
            height,
            self._margin,
        )

    def image(
        self,
        tape: TapeScene,
        pose: np.ndarray,
        v: float,
        omega: float,
        rng: np.random.Generator,
        gray: bool,
    ) -> np.ndarray:
        """The frame used now of a robot at ``pose`` (x [m], y [m], heading [rad]) moving
        at ``v`` [m/s], ``omega`` [rad/s]: uint8 (H, W, 3) RGB or (H, W) grey."""
        cfg = self.config
        camera = self.camera()
        if self.exposure > 0:
            ages = cfg.lag + self.exposure * (np.arange(cfg.blur_samples) + 0.5) / cfg.blur_samples
        else:
            ages = np.array([cfg.lag])
        total = np.zeros((camera.height, camera.width, 3), np.float32)
        for age in ages:
            total += render(tape, pose_before(pose, v, omega, float(age)), camera)
        image = total * np.float32(1.0 / len(ages))
        if self._maps is not None:
            image = cv2.remap(image, *self._maps, interpolation=cv2.INTER_LINEAR)
        if gray:
            image = image @ GRAY_WEIGHTS
        sigma = cfg.noise * math.sqrt(cfg.exposure / self.exposure) if self.exposure else cfg.noise
        if sigma > 0:
            image = image + rng.normal(0.0, sigma, size=image.shape).astype(np.float32)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def pose_before(pose: np.ndarray, v: float, omega: float, age: float) -> np.ndarray:
    """The pose ``age`` [s] ago of a robot now at ``pose`` moving at constant ``v``
    [m/s] and ``omega`` [rad/s] (the unicycle's arc, backwards)."""
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    before = theta - omega * age
    if abs(omega) > 1e-9:
        r = v / omega
        return np.array(
            [
                x - r * (math.sin(theta) - math.sin(before)),
                y + r * (math.cos(theta) - math.cos(before)),
                before,
            ]
        )
    return np.array([x - v * age * math.cos(theta), y - v * age * math.sin(theta), before])


def mounted_camera(
    cfg: CameraConfig, pitch: float, roll: float, height: float, margin: int = 0
) -> Camera:
    """The camera of ``cfg`` pitched down by ``pitch`` [rad] more, rolled by ``roll``
    [rad] about its optical axis and ``height`` [m] higher, its image widened by
    ``margin`` [px] on every side (the same pixels, shifted by ``margin``)."""
    k = intrinsic_matrix(cfg.width, cfg.height, cfg.hfov)
    k[0, 2] += margin
    k[1, 2] += margin
    c, s = math.cos(roll), math.sin(roll)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ pose_rotation(cfg.tilt + pitch)
    t = np.array([cfg.x, cfg.y, cfg.z + height])
    g = k @ np.column_stack([rot[:, 0], rot[:, 1], -rot @ t])
    return Camera(cfg.width + 2 * margin, cfg.height + 2 * margin, g)


def _oscillator_transition(wn: float, zeta: float, dt: float) -> np.ndarray:
    """exp(A dt) of x'' + 2 zeta wn x' + wn^2 x = 0 in the state (x, x'), underdamped."""
    sigma, wd = zeta * wn, wn * math.sqrt(1.0 - zeta**2)
    e, c, s = math.exp(-sigma * dt), math.cos(wd * dt), math.sin(wd * dt)
    return e * np.array([[c + sigma / wd * s, s / wd], [-(wn**2) / wd * s, c - sigma / wd * s]])


def _lens_maps(cfg: CameraConfig, k1: float) -> tuple[int, tuple[np.ndarray, np.ndarray] | None]:
    """(margin [px], cv2.remap maps) of radial distortion k1 (OpenCV's model, r_d =
    r_u (1 + k1 r_u^2) in normalised coordinates): for each pixel of the distorted
    image, where it lies on the undistorted canvas widened by the margin."""
    if k1 == 0:
        return 0, None
    k = intrinsic_matrix(cfg.width, cfg.height, cfg.hfov)
    f, cu, cv = k[0, 0], k[0, 2], k[1, 2]
    u, v = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height))
    xd, yd = (u - cu) / f, (v - cv) / f
    rd = np.hypot(xd, yd)
    ru = rd.copy()
    for _ in range(20):  # fixed point of r_u = r_d / (1 + k1 r_u^2)
        ru = rd / (1.0 + k1 * ru**2)
    scale = np.divide(ru, rd, out=np.ones_like(rd), where=rd > 0)
    mu, mv = cu + f * xd * scale, cv + f * yd * scale
    reach = max(-mu.min(), -mv.min(), mu.max() - (cfg.width - 1), mv.max() - (cfg.height - 1))
    margin = max(math.ceil(reach) + 2, 0)
    return margin, ((mu + margin).astype(np.float32), (mv + margin).astype(np.float32))
