"""Validated, frozen configuration dataclasses with physical units.

Every field carries its unit in its comment. Construction validates each value and
raises ``ValueError`` naming the field and the allowed range; building a config from
a mapping (``RobotConfig.from_dict``) raises ``TypeError`` naming an unknown key and
listing the allowed ones, so a typo never passes silently.

The defaults model the paper's platform: a LEGO EV3 differential-drive robot with a
Microsoft LifeCam HD-3000 mounted at x_c = 0.05 m, y_c = 0.05 m, z_c = 0.2 m, tilted
down by pi/4 (section 4 of the paper).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, TypeVar

C = TypeVar("C", bound="Config")


def check_range(
    owner: str,
    name: str,
    value: float,
    lo: float,
    hi: float,
    unit: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise ``ValueError`` unless ``lo <= value <= hi`` (open ends where asked) and finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{owner}.{name} must be a number, got {type(value).__name__}")
    ok = math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo)
    ok = ok and (value < hi if hi_open else value <= hi)
    if not ok:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(
            f"{owner}.{name} must be in {left}{lo}, {hi}{right}{' ' + unit if unit else ''}, "
            f"got {value!r}"
        )


class Config:
    """Mixin: construction from a mapping with unknown-key detection, and range checks."""

    # field name -> (lo, hi, unit, lo_open, hi_open)
    _ranges: dict[str, tuple[float, float, str, bool, bool]] = {}

    def __post_init__(self) -> None:
        for name, (lo, hi, unit, lo_open, hi_open) in self._ranges.items():
            check_range(
                type(self).__name__, name, getattr(self, name), lo, hi, unit, lo_open, hi_open
            )
        self._validate()

    def _validate(self) -> None:
        """Cross-field checks; overridden where needed."""

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls: type[C], values: Mapping[str, Any]) -> C:
        """Build from a mapping; unknown keys raise ``TypeError`` listing the allowed ones."""
        allowed = cls.field_names()
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            raise TypeError(
                f"unknown {cls.__name__} key(s) {unknown}; allowed keys: {', '.join(allowed)}"
            )
        return cls(**values)  # type: ignore[call-arg]

    @classmethod
    def coerce(cls: type[C], value: C | Mapping[str, Any] | None) -> C:
        """Accept an instance, a mapping of overrides, or ``None`` (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            return cls.from_dict(value)
        raise TypeError(f"expected {cls.__name__}, a dict of its fields or None, got {value!r}")

    def replace(self: C, **changes: Any) -> C:
        """A copy with some fields changed (validated like a new instance)."""
        unknown = sorted(set(changes) - set(self.field_names()))
        if unknown:
            raise TypeError(
                f"unknown {type(self).__name__} key(s) {unknown}; "
                f"allowed keys: {', '.join(self.field_names())}"
            )
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def field_range(lo: float, hi: float, unit: str = "", lo_open: bool = False, hi_open: bool = False):
    """A :attr:`Config._ranges` entry: the field must lie in [lo, hi] (``unit`` for the
    messages; ``lo_open`` / ``hi_open`` exclude the ends)."""
    return (lo, hi, unit, lo_open, hi_open)


INF = math.inf
# [m, rad] |Z|, |theta_r| limits of the paper's calibrated visual system (section 4)
PAPER_VIEW_WINDOW = (0.1, 0.8)
# [m, rad] the nominal |Z|, |theta_r| bounds of the paper's NC and SC (section 4)
PAPER_BOUNDS = (0.05, 0.3)


def check_view_window(owner: str, name: str, value: Any) -> tuple[float, float] | None:
    """``None`` or a pair of finite numbers > 0 ([m, rad]); returns it as a float tuple.

    Raises ``ValueError`` naming ``owner.name`` otherwise.
    """
    if value is None:
        return None
    ok = (
        isinstance(value, (tuple, list))
        and len(value) == 2
        and all(
            not isinstance(e, bool) and isinstance(e, numbers.Real) and 0 < float(e) < INF
            for e in value
        )
    )
    if not ok:
        raise ValueError(
            f"{owner}.{name} must be None or a pair (|Z| [m], |theta_r| [rad]) of finite "
            f"numbers > 0, got {value!r}"
        )
    return (float(value[0]), float(value[1]))


@dataclasses.dataclass(frozen=True)
class RobotConfig(Config):
    """The differential-drive robot, modelled on the paper's LEGO EV3 platform.

    The drive axle passes through the centre of mass P (the paper's kinematic point).
    Wheel 1 is the right wheel and wheel 2 the left one, as in eqs 2-3 and 42.
    """

    wheel_radius: float = 0.028  # [m] LEGO 56 x 28 mm tyre
    track_width: float = 0.12  # [m] l, distance between the wheel contact points
    mass: float = 0.9  # [kg] EV3 brick, two large motors, wheels, webcam, Arduino
    inertia: float = 0.0035  # [kg m^2] about the vertical axis through P (0.18 x 0.12 m box)
    motor_no_load_speed: float = 17.5  # [rad/s] EV3 large motor, ~170 rpm at nominal voltage
    motor_stall_torque: float = 0.40  # [N m] EV3 large motor stall torque at the wheel
    motor_time_constant: float = 0.05  # [s] unloaded mechanical time constant (sets rotor inertia)
    wheel_speed_limit: float = 15.0  # [rad/s] reference saturation, headroom below no-load speed
    v_max: float = 0.3  # [m/s] forward speed limit of the outer loop
    omega_max: float = 2.0  # [rad/s] |omega| saturation of eq 41 (omega_min = -omega_max)
    friction: float = 0.8  # [-] tyre-floor Coulomb friction coefficient
    control_rate: float = 100.0  # [Hz] inner-loop PID rate (the paper's Arduino), >= 100
    pid_kp: float = 0.12  # [PWM per rad/s] proportional gain of the wheel-speed PID
    pid_ki: float = 2.0  # [PWM per rad] integral gain
    pid_kd: float = 0.0  # [PWM s per rad] derivative gain
    # [rad] per tacho count (EV3: 1 deg); 0 = ideal encoders (true wheel speeds measured)
    encoder_resolution: float = math.radians(1.0)
    speed_window: int = 1  # [ticks] count-difference window of the speed estimate

    _ranges = {
        "wheel_radius": field_range(0.0, 0.5, "m", lo_open=True),
        "track_width": field_range(0.0, 2.0, "m", lo_open=True),
        "mass": field_range(0.0, 100.0, "kg", lo_open=True),
        "inertia": field_range(0.0, 100.0, "kg m^2", lo_open=True),
        "motor_no_load_speed": field_range(0.0, 1000.0, "rad/s", lo_open=True),
        "motor_stall_torque": field_range(0.0, 100.0, "N m", lo_open=True),
        "motor_time_constant": field_range(0.0, 10.0, "s", lo_open=True),
        "wheel_speed_limit": field_range(0.0, 1000.0, "rad/s", lo_open=True),
        "v_max": field_range(0.0, 10.0, "m/s", lo_open=True),
        "omega_max": field_range(0.0, 100.0, "rad/s", lo_open=True),
        "friction": field_range(0.0, 5.0, "", lo_open=True),
        "control_rate": field_range(100.0, 10000.0, "Hz"),
        "pid_kp": field_range(0.0, INF, "PWM/(rad/s)"),
        "pid_ki": field_range(0.0, INF, "PWM/rad"),
        "pid_kd": field_range(0.0, INF, "PWM s/rad"),
        "encoder_resolution": field_range(0.0, 0.5, "rad"),
    }

    def _validate(self) -> None:
        w = self.speed_window
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise ValueError(
                f"RobotConfig.speed_window must be an int in [1, inf) ticks, got {w!r}"
            )
        if self.wheel_speed_limit > self.motor_no_load_speed:
            raise ValueError(
                f"RobotConfig.wheel_speed_limit must be <= motor_no_load_speed "
                f"({self.motor_no_load_speed} rad/s), got {self.wheel_speed_limit}"
            )

    @property
    def wheel_speed_max(self) -> float:
        """Largest wheel rim speed the references may ask for [m/s]."""
        return self.wheel_speed_limit * self.wheel_radius

    @property
    def rotor_inertia(self) -> float:
        """Wheel-side rotor + gear inertia implied by the motor time constant [kg m^2]."""
        return self.motor_time_constant * self.motor_stall_torque / self.motor_no_load_speed


@dataclasses.dataclass(frozen=True)
class CameraConfig(Config):
    """Pinhole camera intrinsics and its pose in the robot frame {R}.

    {R}: x forward, y left, z up, origin at P on the floor. The camera looks forward and
    is pitched down by ``tilt`` with no roll or yaw. Defaults: the paper's pose, and a
    Microsoft LifeCam HD-3000 (68.5 deg diagonal field of view) in 4:3 capture, i.e. a
    57.2 deg horizontal field of view, square pixels, principal point at the centre.
    """

    width: int = 128  # [px] image width
    height: int = 96  # [px] image height
    hfov: float = math.radians(57.154)  # [rad] horizontal field of view
    x: float = 0.05  # [m] camera centre ahead of P (x_c)
    y: float = 0.05  # [m] camera centre left of P (y_c)
    z: float = 0.2  # [m] camera centre above the floor (z_c)
    tilt: float = math.pi / 4  # [rad] downward pitch of the optical axis (theta_c)

    _ranges = {
        "hfov": field_range(0.0, math.radians(170.0), "rad", lo_open=True),
        "x": field_range(-1.0, 1.0, "m"),
        "y": field_range(-1.0, 1.0, "m"),
        "z": field_range(0.0, 5.0, "m", lo_open=True),
        "tilt": field_range(0.0, math.pi / 2, "rad", lo_open=True),
    }

    def _validate(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 8 <= value <= 4096:
                raise ValueError(
                    f"CameraConfig.{name} must be an int in [8, 4096] px, got {value!r}"
                )
        vfov_half = math.atan(math.tan(self.hfov / 2) * self.height / self.width)
        if vfov_half >= self.tilt:
            raise ValueError(
                "CameraConfig: the top image row must look below the true horizon; "
                f"need tilt > vertical half field of view ({vfov_half:.3f} rad), "
                f"got tilt={self.tilt}"
            )


@dataclasses.dataclass(frozen=True)
class RewardConfig(Config):
    """Weights of the reward terms; each term is reported in ``info["reward_terms"]``.

    ``path_lost`` is 100, not the 10 of earlier versions: at 10, with heavier
    ``lateral`` / ``action_change`` weights as for RL training, losing the path at once
    scored better than completing the paper path with a jittery omega, and PPO sat on
    that plateau for 100k-400k steps (``benchmarks/results/rl.md``). Pass
    ``reward={"path_lost": 10.0}`` to reproduce results made with the old default.
    """

    progress: float = 10.0  # [1/m] reward per metre of progress of P_r along the path
    lateral: float = 0.1  # [-] penalty per step at |Z| = 0.1 m (linear in |Z|)
    heading: float = 0.05  # [-] penalty per step at |theta_r| = 0.8 rad (linear)
    action_change: float = 0.05  # [-] penalty per unit change of the normalised action
    path_lost: float = 100.0  # [-] one-off penalty when the path leaves the view

    _ranges = {
        name: field_range(0.0, INF)
        for name in ("progress", "lateral", "heading", "action_change", "path_lost")
    }


@dataclasses.dataclass(frozen=True)
class TaskConfig(Config):
    """What the robot is asked to do: the path, the speed, the control period."""

    speed: float = 0.1  # [m/s] forward speed v for action_type="omega"
    dt: float = 0.2  # [s] Ts, the control (camera) period of one env step
    path: Any = "paper"  # name, vpf_gym.paths.Path or (N, 2) waypoints [m]
    path_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # generator kwargs
    # [env steps] with path="random", a drawn path (and its floor raster) is kept for
    # resets until this many env steps were spent on it; 0: a new path every reset
    path_steps: int = 0
    line_width: float = 0.019  # [m] width of the tape on the floor
    start_s: float = 0.05  # [m] arc length where the horizon line first crosses the path
    start_offset: float = 0.0  # [m] initial Z (positive: path to the right)
    start_heading: float = 0.0  # [rad] initial theta_r
    end_tolerance: float = 0.05  # [m] success when P_r is this close to the path's end
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    # [m, rad] (|Z|, |theta_r|) limits within which the path counts as visible; None:
    # wherever the horizon line crosses it inside the image. The paper (section 4): "The
    # visual system was calibrated considering the following limiting values to state
    # errors (limits of camera's field of view): Z = +-0.1 m; Theta_r = +-0.8 rad."
    view_window: tuple[float, float] | None = PAPER_VIEW_WINDOW
    # [s] delay from a frame to its action taking effect; >= Ts drops frames
    compute_delay: float = 0.0
    # how camera images are drawn: "tape" from the path's geometry (VisualPathFollow-v1),
    # "raster" warped from a 2 mm top-down floor raster (VisualPathFollow-v1, release 0.2)
    renderer: str = "tape"

    _ranges = {
        "speed": field_range(0.0, 10.0, "m/s"),
        "dt": field_range(0.0, 10.0, "s", lo_open=True),
        "line_width": field_range(0.002, 0.2, "m"),
        "start_s": field_range(0.0, INF, "m"),
        "start_offset": field_range(-1.0, 1.0, "m"),
        "start_heading": field_range(-math.pi / 2, math.pi / 2, "rad", lo_open=True, hi_open=True),
        "end_tolerance": field_range(0.0, 1.0, "m", lo_open=True),
        "compute_delay": field_range(0.0, 10.0, "s"),
    }

    def _validate(self) -> None:
        if not isinstance(self.path_options, Mapping):
            raise TypeError(f"TaskConfig.path_options must be a mapping, got {self.path_options!r}")
        steps = self.path_steps
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 0:
            raise ValueError(f"TaskConfig.path_steps must be an integer >= 0, got {steps!r}")
        object.__setattr__(self, "path_steps", int(steps))
        window = check_view_window("TaskConfig", "view_window", self.view_window)
        object.__setattr__(self, "view_window", window)
        object.__setattr__(self, "reward", RewardConfig.coerce(self.reward))
        if self.renderer not in RENDERERS:
            raise ValueError(
                f"TaskConfig.renderer must be one of {RENDERERS}, got {self.renderer!r}"
            )


RENDERERS = ("tape", "raster")


@dataclasses.dataclass(frozen=True)
class RandomizationConfig(Config):
    """Seeded domain randomization; everything is off (zero) by default.

    Image terms are drawn every step from the env's ``np_random``; floor, line width,
    start-pose, mount, exposure and wheel-radius terms once per reset.
    """

    image_noise: float = 0.0  # [grey levels] std of additive Gaussian pixel noise (0-255 scale)
    blur: float = 0.0  # [px] max Gaussian blur sigma, drawn uniformly in [0, blur] per step
    brightness: float = 0.0  # [-] max relative brightness change, uniform in [-b, b] per step
    contrast: float = 0.0  # [-] max relative contrast change, uniform in [-c, c] per step
    floor_texture: float = 0.0  # [grey levels] extra std of the floor texture, per reset
    line_width: float = 0.0  # [-] max relative tape-width change, per reset
    camera_jitter: float = 0.0  # [m and rad] std of camera height and tilt jitter per step
    start_offset: float = 0.0  # [m] initial Z drawn uniformly in start_offset +- this
    start_heading: float = 0.0  # [rad] initial theta_r drawn uniformly in +- this
    # The run's mount and lighting (WebcamConfig), per reset: the camera's true pitch,
    # roll and height off its calibration by a uniform draw in +- these, and the
    # exposure time scaled by a uniform draw in 1 +- exposure (auto exposure under
    # another lighting); only with a WebcamConfig that forms images (webcam.enabled).
    mount_pitch: float = 0.0  # [rad]
    mount_roll: float = 0.0  # [rad]
    mount_height: float = 0.0  # [m]
    exposure: float = 0.0  # [-]
    # [m] rms lateral deviation of the tape as laid by hand from the designed path,
    # drawn per reset (vpf_gym.paths.laid): wiggles 0.2-1 m long
    tape_deviation: float = 0.0
    # [-] relative tolerance of each tyre's rolling radius, per reset: the right and the
    # left wheel each roll on RobotConfig.wheel_radius * (1 + u), u uniform in +- this,
    # drawn independently (tyre compression, moulding). Only the simulated physics
    # rolls on them; the host (odometry, agents, action mapping) keeps the nominal
    # radius, so equal wheel speeds curve by (r1 - r2) w / track_width.
    wheel_radius: float = 0.0

    _ranges = {
        "image_noise": field_range(0.0, 128.0, "grey levels"),
        "blur": field_range(0.0, 10.0, "px"),
        "brightness": field_range(0.0, 0.9, ""),
        "contrast": field_range(0.0, 0.9, ""),
        "floor_texture": field_range(0.0, 64.0, "grey levels"),
        "line_width": field_range(0.0, 0.9, ""),
        "camera_jitter": field_range(0.0, 0.05, "m / rad"),
        "start_offset": field_range(0.0, 0.2, "m"),
        "start_heading": field_range(0.0, 1.0, "rad"),
        "mount_pitch": field_range(0.0, 0.2, "rad"),
        "mount_roll": field_range(0.0, 0.2, "rad"),
        "mount_height": field_range(0.0, 0.05, "m"),
        "exposure": field_range(0.0, 0.9, ""),
        "tape_deviation": field_range(0.0, 0.05, "m"),
        "wheel_radius": field_range(0.0, 0.1, ""),
    }

    @property
    def enabled(self) -> bool:
        return any(getattr(self, f) for f in self.field_names())


@dataclasses.dataclass(frozen=True)
class WebcamConfig(Config):
    """How a consumer webcam on a moving robot forms its image; all off by default
    (the ideal pinhole camera of :class:`CameraConfig`: instantaneous, noise-free, on
    its calibrated pose, rigidly mounted). The vision module and the agents keep the
    calibrated camera; only the images change (:mod:`vpf_gym.envs.webcam`).

    * Exposure: the image averages ``blur_samples`` views over the last ``exposure``
      seconds before capture (motion blur: the robot moves v x exposure meanwhile).
    * Lag: the capture happens ``lag`` seconds before the frame is used (USB transfer
      and the driver's buffer): the image shows the robot's pose of then.
    * Rolling shutter: the sensor's rows are read out one after the other over
      ``readout`` seconds, top row first, each row exposed for ``exposure`` before its
      readout; the image is drawn in ``shutter_bands`` bands of rows, each at its own
      time (the robot's pose and the mast's angles then). A turning or shaking camera
      bends straight lines.
    * Sensor noise: Gaussian, std ``noise`` grey levels at the nominal exposure and
      ``noise * sqrt(exposure / e)`` at exposure e (auto exposure: the same mean level
      from fewer photons, shot-noise limited).
    * Lens: radial distortion ``distortion`` (k1 in normalised image coordinates,
      < 0 barrel) that the vision does not correct.
    * Mount: the camera's true pitch, roll and height off its calibration
      (``mount_*``; drawn per run by RandomizationConfig).
    * Structure: the camera mast is a damped oscillator in pitch and roll (natural
      frequency ``mast_frequency``, damping ratio ``mast_damping``). It leans by
      ``mast_lean`` rad per m/s^2 of the robot's acceleration (pitch: forward
      acceleration, roll: lateral v omega) and is shaken by the floor's roughness: an
      elevation spectrum proportional to n^-2 (ISO 8608's shape) rolled over at v
      drives it with white noise of intensity proportional to v, so its angles' std is
      ``roughness * sqrt(v)`` [rad] in steady state.
    """

    exposure: float = 0.0  # [s] exposure time; 0: an instantaneous image
    blur_samples: int = 4  # [-] views averaged over the exposure
    lag: float = 0.0  # [s] capture to use (from the readout of the last row)
    readout: float = 0.0  # [s] rolling shutter: top to bottom row readout time; 0: global
    shutter_bands: int = 8  # [-] bands of rows drawn at their own time
    noise: float = 0.0  # [grey levels] sensor noise std at the nominal exposure
    distortion: float = 0.0  # [-] radial k1, normalised coordinates (x / f)
    mount_pitch: float = 0.0  # [rad] true tilt minus calibrated (> 0: looks lower)
    mount_roll: float = 0.0  # [rad] about the optical axis (> 0: image turns clockwise)
    mount_height: float = 0.0  # [m] true height minus calibrated
    mast_frequency: float = 6.0  # [Hz] first mode of the camera mast
    mast_damping: float = 0.1  # [-] its damping ratio
    mast_lean: float = 0.0  # [rad per m/s^2] static lean per acceleration
    roughness: float = 0.0  # [rad per sqrt(m/s)] mast angle std at 1 m/s

    _ranges = {
        "exposure": field_range(0.0, 0.2, "s"),
        "lag": field_range(0.0, 1.0, "s"),
        "readout": field_range(0.0, 0.2, "s"),
        "noise": field_range(0.0, 64.0, "grey levels"),
        "distortion": field_range(-0.5, 0.5, ""),
        "mount_pitch": field_range(-0.3, 0.3, "rad"),
        "mount_roll": field_range(-0.3, 0.3, "rad"),
        "mount_height": field_range(-0.1, 0.1, "m"),
        "mast_frequency": field_range(0.5, 100.0, "Hz"),
        "mast_damping": field_range(0.01, 0.99, ""),
        "mast_lean": field_range(0.0, 1.0, "rad s^2/m"),
        "roughness": field_range(0.0, 1.0, "rad/sqrt(m/s)"),
    }

    def _validate(self) -> None:
        for name in ("blur_samples", "shutter_bands"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not 1 <= int(n) <= 32:
                raise ValueError(f"WebcamConfig.{name} must be an int in [1, 32], got {n!r}")

    @property
    def enabled(self) -> bool:
        """Whether images differ from the ideal camera's (anything but the mast's mode)."""
        return any(
            getattr(self, name)
            for name in (
                "exposure",
                "lag",
                "readout",
                "noise",
                "distortion",
                "mount_pitch",
                "mount_roll",
                "mount_height",
                "mast_lean",
                "roughness",
            )
        )
