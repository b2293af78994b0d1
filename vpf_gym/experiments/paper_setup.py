"""The inputs of the paper's experiments (section 4) in one place, each with its evidence.

:class:`PaperSetup` says how one cell of the paper experiment (an agent, a speed, a
stage-cost reference and a seed) is run: which path, which observation, how much
vision noise, which computer is in the loop and what NC and SC do when their problem
becomes infeasible. Every input rests on a sentence of the paper:

* **Path** ``paper``: 5.5 m ("550 samples" at 0.05 m/s, Ts = 0.2 s, Table 1), "variable
  curvature" (section 4), NC feasible at 0.05 m/s ("the constraints have been
  satisfied", section 4.1). Its one free number, the curvature scale, is fitted.
* **View window**: "The visual system was calibrated considering the following limiting
  values to state errors (limits of camera's field of view): Z = +-0.1 m; Theta_r =
  +-0.8 rad" (section 4); the env's default ``view_window``.
* **Measured v and omega**: the paper's v_TV of 0.8-1.3 m/s at a constant commanded v
  (Tables 1-4) are measured signals; the robot's encoders (1 degree tacho counts, the
  EV3's resolution) are part of :class:`vpf_gym.config.RobotConfig`. How many
  inner-loop ticks the speed estimate spans is not published: fitted.
* **Curvature estimate**: "this curvature is obtained with reasonable accuracy through
  the use of 2 points near to the main point and calculating the radius of the circle
  passing through these three points" (section 2, Fig 3): the vision module's
  ``three_point`` method, not its more accurate default least-squares fit.
* **Vision noise**: "peaks in processing time that are related to the low accuracy of
  curvature data processed on line" (section 4.1): Gaussian pixel noise on the camera
  image, its level fitted.
* **The computer in the loop**: "the approach that provides guarantees for this
  characteristic suffers from too high a computational cost, not allowing the
  calculation of control actions by only Ts, not capturing new reference images"
  (section 4.4): the ``paper_pc`` platform compute model of :mod:`vpf_gym.experiments.platform`,
  its per-unit costs fitted.
* **NC and SC when infeasible**: "the feasibility will be lost holding the control
  actions to the limits specified in U causing instability" (section 3.2):
  ``on_failure="saturate"``.
* **The webcam** (:data:`WEBCAM`): "a webcam Microsoft LifeCam HD-3000 [...] was
  installed on a robot [...] built with Lego Mindstorms EV3" (section 4); "a
  perturbation on robot structure tends to be amplified in the images" and
  "imperfections of surface, camera and mobile robots" (section 5). The paper gives no
  number for any of these: exposure, lag, rolling shutter, sensor noise, lens
  distortion and the camera mast's mode, lean and floor roughness are **set by hand**
  to values plausible for such a camera on such a robot (each commented below).
* **What differs between runs** (:data:`RUN_VARIATION`, drawn per seed): the robot
  placed on the tape by hand (``start_offset``, ``start_heading``), the camera
  re-seated on its mount (pitch, roll, height), the room's lighting through the auto
  exposure, the tape's width, the floor's texture and each tyre's rolling radius.
  **Set by hand**, the same at every speed: so that outcomes are rates over runs that
  differ as real ones do. One of them is not a difference between the paper's runs but
  an unknown of its floor: the tape as laid by hand along the drawn path
  (``tape_deviation``, :mod:`vpf_gym.paths.laid`), laid anew per seed, so that the
  rates also cover how the one tape of the paper may have deviated.

How each input is labelled: ``curvature_scale``, ``speed_window`` and
``per_iteration`` are **fitted** to Tables 1 and 2 where the fit's objective pins them
and **unidentified** where it is flat along their grid or rises by no more than its
seed noise (``benchmarks/results/fit.md`` says which, and the value kept);
``image_noise`` likewise; the platform's ``failed_iterations`` (the solver's iteration
limit), the view window (the paper's), the vision method (the paper's) and everything
of the webcam and the runs are set by hand or taken from the paper's text. The fitted values live in
``vpf_gym/paper_fit.json``, written by ``benchmarks/fit_paper.py`` from Tables 1 and 2.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from vpf_gym.config import PAPER_VIEW_WINDOW
from vpf_gym.paper_fit import fitted_paper_values

# The Microsoft LifeCam HD-3000 on the LEGO EV3 of section 4, as WebcamConfig fields.
# The paper gives none of these numbers: each is set by hand to a physically plausible
# value for such a camera and robot (docs/paper.md, "The webcam and the runs").
WEBCAM: dict[str, Any] = {
    "exposure": 0.02,  # [s] indoor auto exposure at 30 fps (10-30 ms with RUN_VARIATION)
    "blur_samples": 3,
    "lag": 0.05,  # [s] capture to use: 1.5 frames of a UVC webcam at 30 fps
    "readout": 0.03,  # [s] rolling shutter: a 30 fps CMOS sensor reads its rows in ~30 ms
    "shutter_bands": 6,
    "noise": 2.0,  # [grey levels] sensor noise at 20 ms
    "distortion": -0.08,  # [-] mild barrel of a 68.5 deg webcam lens, not corrected
    "mast_frequency": 6.0,  # [Hz] a 0.2 m LEGO Technic camera mast
    "mast_damping": 0.1,  # [-]
    "mast_lean": 0.02,  # [rad per m/s^2] 1.1 deg of lean per m/s^2
    "roughness": 0.02,  # [rad per sqrt(m/s)] 0.5 deg rms at 0.2 m/s, 0.25 deg at 0.05
}
# What differs between two runs of the platform (RandomizationConfig fields, drawn per
# seed); set by hand, the same at every speed.
RUN_VARIATION: dict[str, Any] = {
    "mount_pitch": 0.02,  # [rad] +-1.1 deg: the camera re-seated on its LEGO mount
    "mount_roll": 0.015,  # [rad] +-0.9 deg
    "mount_height": 0.003,  # [m] +-3 mm
    "exposure": 0.5,  # [-] exposure x (1 +- 0.5): the room's lighting, auto exposure
    "line_width": 0.05,  # [-] tape width 19 mm +- 5 %: another roll, stretched when laid
    "floor_texture": 4.0,  # [grey levels] extra floor mottling: another floor patch
    "tape_deviation": 0.0015,  # [m] rms: the tape laid by hand along the drawn path
    # [-] each tyre's rolling radius within +-0.5 % of the nominal 28 mm (moulding, seating
    # on the hub, compression under the brick): the two differ by up to 1 %
    "wheel_radius": 0.005,
}

VARIANTS = ("NC", "SC", "FC")
SPEEDS = (0.05, 0.1, 0.2)  # [m/s] the paper's Tables 1-3
REFERENCES = ("zero", "equilibrium")
ON_FAILURE = ("saturate", "fallback")


@dataclasses.dataclass(frozen=True)
class PaperSetup:
    """How to run one cell of the paper experiment; :meth:`fitted` gives the defaults."""

    curvature_scale: float  # [-] of the ``paper`` path's shape (fitted)
    image_noise: float  # [grey levels] std of the camera's pixel noise (fitted)
    speed_window: int  # [ticks] encoder count-difference window of the wheel speeds (fitted)
    platform: Mapping[str, Any] | str | None  # compute model spec for vpf_gym.experiments.platform
    obs: str = "rgb"  # what the agents see: the camera image, through the vision module
    on_failure: str = "saturate"  # NC/SC when infeasible: the paper's, or "fallback"
    start_offset: float = 0.01  # [m] start Z drawn uniformly in +- this per seed (by hand)
    start_heading: float = 0.05  # [rad] start theta_r uniformly in +- this per seed (by hand)
    view_window: tuple[float, float] | None = PAPER_VIEW_WINDOW  # [m, rad] see TaskConfig
    vision_method: str = "three_point"  # the paper's curvature estimate (Fig 3), or "lsq"
    # The webcam on the moving robot (WebcamConfig fields) and what differs between two
    # runs (RandomizationConfig fields, per seed); both set by hand (module docstring).
    # None / {}: the ideal, rigidly mounted camera and identical runs but the start.
    webcam: Mapping[str, Any] | None = dataclasses.field(default_factory=lambda: dict(WEBCAM))
    run_variation: Mapping[str, Any] = dataclasses.field(
        default_factory=lambda: dict(RUN_VARIATION)
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.curvature_scale) and 0.0 <= self.curvature_scale <= 2.0):
            raise ValueError(f"curvature_scale must be in [0, 2], got {self.curvature_scale!r}")
        if not (math.isfinite(self.image_noise) and 0.0 <= self.image_noise <= 128.0):
            raise ValueError(
                f"image_noise must be in [0, 128] grey levels, got {self.image_noise!r}"
            )
        if isinstance(self.speed_window, bool) or not isinstance(self.speed_window, int):
            raise TypeError(f"speed_window must be an int, got {self.speed_window!r}")
        if self.on_failure not in ON_FAILURE:
            raise ValueError(f"on_failure must be one of {ON_FAILURE}, got {self.on_failure!r}")
        if self.vision_method not in ("lsq", "three_point"):
            raise ValueError(
                f"vision_method must be lsq or three_point, got {self.vision_method!r}"
            )
        if self.obs not in ("rgb", "gray", "features", "dict"):
            raise ValueError(f"obs must be rgb, gray, features or dict, got {self.obs!r}")

    @classmethod
    def fitted(cls, **overrides: Any) -> PaperSetup:
        """The setup with the values fitted to Tables 1 and 2, and any field overridden."""
        fit = fitted_paper_values()
        values: dict[str, Any] = {
            "curvature_scale": float(fit["path"]["curvature_scale"]),
            "image_noise": float(fit["vision"]["image_noise"]),
            "speed_window": int(fit["robot"]["speed_window"]),
            "platform": dict(fit["platform"]),
        }
        values.update(overrides)
        return cls(**values)

    def replace(self, **changes: Any) -> PaperSetup:
        return dataclasses.replace(self, **changes)

    def env_kwargs(self, speed: float) -> dict[str, Any]:
        """Keyword arguments of ``gym.make("VisualPathFollow-v1", **...)`` for one speed."""
        return {
            "speed": float(speed),
            "path": "paper",
            "path_options": {"curvature_scale": self.curvature_scale},
            "obs_type": self.obs,
            "robot": {"speed_window": self.speed_window},
            "view_window": self.view_window,
            "randomization": {
                "image_noise": self.image_noise,
                "start_offset": self.start_offset,
                "start_heading": self.start_heading,
                **self.run_variation,
            },
            "webcam": dict(self.webcam or {}),
        }

    def agent_kwargs(self, variant: str, reference: str) -> dict[str, Any]:
        """Keyword arguments of the NMPC agent ``variant`` (NC, SC, FC)."""
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
        return {
            "reference": reference,
            "on_failure": self.on_failure,
            "vision_method": self.vision_method,
        }

    def as_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["platform"] = (
            dict(self.platform) if isinstance(self.platform, Mapping) else self.platform
        )
        out["webcam"] = dict(self.webcam or {})
        out["run_variation"] = dict(self.run_variation)
        return out
