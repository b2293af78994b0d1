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
from vpf_gym.vision.camera import Camera, intrinsic_matrix
from vpf_gym.vision.tape_render import GRID, TapeScene, render_view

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
        self._canvas = Camera(  # the calibrated camera on the lens' canvas
            camera_config.width + 2 * self._margin,
            camera_config.height + 2 * self._margin,
            mounted_homography(camera_config, 0.0, 0.0, 0.0, self._margin),
        )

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
    def homography(self, age: float = 0.0) -> np.ndarray:
        """The true camera's ground {R} -> pixel homography ``age`` [s] ago (mount error,
        mast angles then), on the lens' canvas."""
        pitch, roll, height = self.mount
        mast = self.mast[:, 0]
        # The mast's free motion about zero, backwards in time. A simplification: the
        # motion is about the leaning rest, so the angle then is off by up to the lean
        # (mast_lean x the period's acceleration: about 1 mrad in the paper's turns,
        # more in the first period's start-up).
        if age > 0 and self.mast.any():
            back = _oscillator_transition(self._wn, self.config.mast_damping, -age)
            mast = self.mast @ back[0]
        return mounted_homography(
            self.camera_config,
            pitch + float(mast[0]),
            roll + float(mast[1]),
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
        canvas = self._canvas
        h, w = canvas.height, canvas.width
        samples = cfg.blur_samples if self.exposure > 0 else 1
        bands = cfg.shutter_bands if cfg.readout > 0 else 1
        edges = np.linspace(0, h, bands + 1).round().astype(int)
        image: np.ndarray = np.zeros((h, w, 3), np.float32)
        for b in range(bands):
            top, bottom = int(edges[b]), int(edges[b + 1])
            # the band's readout: the last row is read `lag` before use, the top one
            # `readout` earlier
            read = cfg.lag + cfg.readout * (1.0 - (top + bottom) / (2.0 * h))
            # drawn from a GRID-aligned row at least GRID above to one at least GRID
            # below, a whole number of GRID rows: the floor's mottle is interpolated on
            # a grid of GRID px, which then sits where the whole image's does
            lo = max((top // GRID - 1) * GRID, 0)
            hi = h if bands == 1 else lo + -(-(bottom + GRID - lo) // GRID) * GRID
            for j in range(samples):
                age = read + self.exposure * (j + 0.5) / samples
                at = pose_before(pose, v, omega, age)
                band = render_view(tape, at, self.homography(age), canvas, (lo, hi))
                image[top:bottom] += band[top - lo : bottom - lo]
        image *= np.float32(1.0 / samples)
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


def mounted_homography(
    cfg: CameraConfig, pitch: float, roll: float, height: float, margin: int = 0
) -> np.ndarray:
    """The ground {R} -> pixel homography of the camera of ``cfg`` pitched down by
    ``pitch`` [rad] more, rolled by ``roll`` [rad] about its optical axis and ``height``
    [m] higher, its image widened by ``margin`` [px] on every side (the same pixels,
    shifted by ``margin``)."""
    k = intrinsic_matrix(cfg.width, cfg.height, cfg.hfov)
    k[0, 2] += margin
    k[1, 2] += margin
    # vision.camera.pose_rotation(tilt) in closed form (rows: right, down, optical),
    # then the roll about the optical axis
    st, ct = math.sin(cfg.tilt + pitch), math.cos(cfg.tilt + pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rot = np.array(
        [[sr * st, -cr, sr * ct], [-cr * st, -sr, -cr * ct], [ct, 0.0, -st]]
    )  # [[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]] @ [[0, -1, 0], [-st, 0, -ct], [ct, 0, -st]]
    t = np.array([cfg.x, cfg.y, cfg.z + height])
    g = np.empty((3, 3))
    g[:, 0], g[:, 1], g[:, 2] = rot[:, 0], rot[:, 1], -(rot @ t)
    return k @ g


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
