"""What a training run is: observation types, env settings, hyper-parameters, step counts.

Nothing here imports Stable-Baselines3 or torch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

ALGOS = ("ppo", "sac")
VEC_ENVS = ("native", "dummy")  # the training VecEnv (TrainConfig.vec_env)
# The vector observations, float32 [Z, theta_r, c, v, omega] (MlpPolicy): ``state`` has
# the simulator's ground truth (privileged information, what the committed policies were
# trained on), ``features`` the vision module's estimate from the camera image (as on
# the real robot; a render and a vision pass per step).
VECTOR_OBS_TYPES = ("state", "features")
IMAGE_OBS_TYPES = ("gray", "rgb")  # the camera image (CnnPolicy)
OBS_TYPES = (*VECTOR_OBS_TYPES, *IMAGE_OBS_TYPES)
DEFAULT_OBS_TYPE = "state"
OBS_HELP = (  # the --obs help of the training commands
    "state: ground-truth [Z, theta_r, c, v, omega] (privileged; MlpPolicy); features: the "
    "same vector with Z, theta_r, c from the vision module (a render + vision per step; "
    "MlpPolicy); gray, rgb: the camera image (CnnPolicy)"
)
# Random training paths: as long as and as curved as the paper path's sharper parts
# (it peaks at 2.0 1/m), but never seen as a whole during training.
TRAIN_PATH_OPTIONS: dict[str, Any] = {"length": 4.0, "max_curvature": 1.8}
# Mild start randomization so that the policy sees recoveries from small initial errors.
TRAIN_RANDOMIZATION: dict[str, float] = {"start_offset": 0.02, "start_heading": 0.1}
# Reward weights for training (RewardConfig fields). The env's defaults make a jittery
# policy almost free (0.05 per unit of action change, against 0.2 per step of progress);
# a larger action-change weight asks for a smooth omega, a larger lateral weight for a
# small Z. The benchmark's judge is the paper's metrics, not the reward.
TRAIN_REWARD: dict[str, float] = {"lateral": 0.3, "action_change": 1.0}
EVAL_SEED_OFFSET = 10_000  # held-out random paths use reset seeds from here on


def _check_obs_type(obs_type: str) -> None:
    if obs_type not in OBS_TYPES:
        raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")


def policy_class(obs_type: str) -> str:
    """SB3's policy for ``obs_type``: ``MlpPolicy`` for vectors, ``CnnPolicy`` for images."""
    _check_obs_type(obs_type)
    return "CnnPolicy" if obs_type in IMAGE_OBS_TYPES else "MlpPolicy"


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """The env settings a policy sees: observation type, speed [m/s], camera image size.

    ``camera_size`` is (width, height) [px] or None for the env's default 128 x 96: the
    policy's input for image observations, the image the vision module reads for
    ``features``; ``state`` renders no image.
    """

    obs_type: str = DEFAULT_OBS_TYPE
    speed: float = 0.1  # [m/s]
    camera_size: tuple[int, int] | None = None  # [px] (width, height)

    def __post_init__(self) -> None:
        _check_obs_type(self.obs_type)
        if self.camera_size is not None:
            w, h = self.camera_size
            if self.is_image and min(w, h) < 36:
                raise ValueError(
                    f"camera_size must be >= 36 x 36 px for SB3's NatureCNN, got {self.camera_size}"
                )
            object.__setattr__(self, "camera_size", (int(w), int(h)))

    @property
    def is_image(self) -> bool:
        """True for image observations (CnnPolicy), False for vectors (MlpPolicy)."""
        return self.obs_type in IMAGE_OBS_TYPES

    def make(self, path: Any = "paper", **kwargs: Any) -> gym.Env:
        """``gymnasium.make("VisualPathFollow-v1", ...)`` with these settings; ``kwargs``
        go to the env (``path_options``, ``randomization``, ``reward``, ...)."""
        import vpf_gym  # noqa: F401  (registers the env)

        return gym.make("VisualPathFollow-v1", **self._env_kwargs(path), **kwargs)

    def make_vec(self, num_envs: int, path: Any = "paper", **kwargs: Any) -> Any:
        """``gymnasium.make_vec("VisualPathFollow-v1", num_envs, ...)`` with these settings:
        the native :class:`~vpf_gym.envs.vector.VisualPathFollowVectorEnv`."""
        import vpf_gym  # noqa: F401  (registers the env)

        return gym.make_vec(
            "VisualPathFollow-v1",
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            **self._env_kwargs(path),
            **kwargs,
        )

    def _env_kwargs(self, path: Any) -> dict[str, Any]:
        camera = None
        if self.camera_size is not None:
            camera = {"width": self.camera_size[0], "height": self.camera_size[1]}
        return {"obs_type": self.obs_type, "speed": self.speed, "path": path, "camera": camera}

    def to_dict(self) -> dict[str, Any]:
        return {
            "obs_type": self.obs_type,
            "speed": self.speed,
            "camera_size": list(self.camera_size) if self.camera_size else None,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnvSpec:
        size = data.get("camera_size")
        return cls(
            obs_type=data["obs_type"],
            speed=float(data["speed"]),
            camera_size=tuple(size) if size else None,
        )


def default_hyperparams(algo: str, obs_type: str) -> dict[str, Any]:
    """SB3 constructor arguments used by :func:`vpf_gym.rl.train` unless overridden.

    PPO on vectors (``state``, ``features``): 4 envs x 512 steps per update, a 64-64 MLP
    and a narrower initial action noise (std 0.6 of the [-1, 1] range) than SB3's 1.0,
    which mostly hits the clip. SAC on vectors: 128-128 MLP, one gradient step per env
    step. On images: NatureCNN, fewer epochs and shorter rollouts (PPO) and a smaller
    replay buffer (SAC) to fit a CPU budget.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    vector = policy_class(obs_type) == "MlpPolicy"
    if algo == "ppo" and vector:
        return {
            "n_steps": 512,
            "batch_size": 256,
            "n_epochs": 10,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -0.5},
        }
    if algo == "ppo":
        return {
            "n_steps": 256,
            "batch_size": 256,
            "n_epochs": 4,
            "learning_rate": 2.5e-4,
            "gamma": 0.99,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "policy_kwargs": {"log_std_init": -0.5},
        }
    if vector:
        return {
            "buffer_size": 100_000,
            "learning_starts": 1_000,
            "batch_size": 256,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "tau": 0.005,
            "train_freq": 1,
            "gradient_steps": 1,
            "policy_kwargs": {"net_arch": [128, 128]},
        }
    return {
        "buffer_size": 20_000,
        "learning_starts": 1_000,
        "batch_size": 64,
        "learning_rate": 3e-4,
        "gamma": 0.99,
        "train_freq": 1,
        "gradient_steps": 1,
    }


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. ``steps`` counts env steps over all parallel envs."""

    algo: str = "ppo"
    obs_type: str = DEFAULT_OBS_TYPE
    steps: int = 200_000
    seed: int = 0
    out: str = "runs/rl"  # folder for the model, its JSON, the curves and checkpoints
    n_envs: int | None = None  # None: 4 for PPO, 1 for SAC
    camera_size: tuple[int, int] | None = None  # [px] (width, height), None: 128 x 96
    speed: float = 0.1  # [m/s]
    checkpoint_every: int = 50_000  # [env steps]
    eval_every: int = 10_000  # [env steps] deterministic paper-path episode
    threads: int = 1  # torch CPU threads
    resample_steps: int = 1_000  # [env steps] a training path is kept this long
    # "native": VisualPathFollowVectorEnv (one process, N robots stepped in NumPy) through
    # GymnasiumVecEnv; "dummy": SB3's DummyVecEnv of RandomPathEnv (the earlier default)
    vec_env: str = "native"
    path_options: Mapping[str, Any] = dataclasses.field(
        default_factory=lambda: dict(TRAIN_PATH_OPTIONS)
    )
    randomization: Mapping[str, float] = dataclasses.field(
        default_factory=lambda: dict(TRAIN_RANDOMIZATION)
    )
    reward: Mapping[str, float] = dataclasses.field(default_factory=lambda: dict(TRAIN_REWARD))
    hyperparams: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # overrides
    progress_bar: bool = True
    tag: str = ""  # appended to the name: <algo>_<obs>_<tag>

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        _check_obs_type(self.obs_type)
        for name in ("steps", "checkpoint_every", "eval_every", "threads", "resample_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        if self.n_envs is not None and self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1 or None, got {self.n_envs}")

    @property
    def name(self) -> str:
        """File stem of the run's outputs, e.g. ``ppo_state`` or ``ppo_state_smooth``."""
        return f"{self.algo}_{self.obs_type}" + (f"_{self.tag}" if self.tag else "")

    @property
    def env_spec(self) -> EnvSpec:
        return EnvSpec(self.obs_type, self.speed, self.camera_size)

    @property
    def num_envs(self) -> int:
        """Parallel training envs: ``n_envs``, or 4 for PPO and 1 for SAC."""
        return self.n_envs or (4 if self.algo == "ppo" else 1)

    @property
    def params(self) -> dict[str, Any]:
        """SB3 constructor arguments: :func:`default_hyperparams` with ``hyperparams`` over them."""
        return {**default_hyperparams(self.algo, self.obs_type), **dict(self.hyperparams)}


def steps_to_train(cfg: TrainConfig) -> tuple[int, int]:
    """(env steps :func:`vpf_gym.rl.train` will run, env steps per rollout) for ``cfg``.

    SB3 collects whole rollouts: PPO ``n_steps`` x ``n_envs`` env steps, SAC
    ``train_freq`` x ``n_envs``, so ``cfg.steps`` is rounded up to a whole number of them
    (PPO on a vector observation: 4 envs x 512 = 2048).
    """
    params = cfg.params
    if cfg.algo == "ppo":
        per_rollout = int(params.get("n_steps", 2048)) * cfg.num_envs
    else:
        freq = params.get("train_freq", 1)
        if not isinstance(freq, int):  # (n, "step") or (n, "episode"): no fixed size
            freq = freq[0] if freq[1] == "step" else 1
        per_rollout = int(freq) * cfg.num_envs
    return -(-int(cfg.steps) // per_rollout) * per_rollout, per_rollout
