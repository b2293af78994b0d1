"""Stable-Baselines3 baselines on VisualPathFollow-v0: env factories, training, model I/O.

Importing this module is cheap: Stable-Baselines3 and torch are imported inside the
functions that need them (the ``rl`` extra: ``pip install vpf_gym[rl]``), so
``vpf-gym --help`` works without them.

A trained policy is two files with the same stem: ``<name>.zip`` from SB3's
``model.save`` and ``<name>.json``, the :class:`EnvSpec` it was trained with (observation
type, camera size, speed) plus training statistics. :func:`load_policy` reads both, so
an evaluation builds exactly the env the policy expects. The loaded SB3 model has the
SB3 ``predict`` that :func:`vpf_gym.evaluation.run_episode` calls, like every other agent.

Training (:func:`train`) runs on ``path="random"`` (a new seeded random path per reset,
:data:`TRAIN_PATH_OPTIONS`), records one row per finished episode (return, length,
success, env steps, wall time) and, every ``eval_every`` env steps, one deterministic
episode on the ``paper`` path (completion, Z_IAE, theta_IAE, omega_TV): the learning
curves. Wall times exclude the time spent in those paper-path evaluations.

Signs are the env's: Z > 0 when the path crosses the horizon line on the robot's right,
theta_r = robot heading - path heading, c > 0 for left turns; the action is
a = omega / omega_max in [-1, 1] (omega > 0 turns left).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

logger = logging.getLogger(__name__)

ALGOS = ("ppo", "sac")
OBS_TYPES = ("features", "gray", "rgb")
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


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """The env settings a policy sees: observation type, speed [m/s], camera image size.

    ``camera_size`` is (width, height) [px] or None for the env's default 128 x 96.
    """

    obs_type: str = "features"
    speed: float = 0.1  # [m/s]
    camera_size: tuple[int, int] | None = None  # [px] (width, height)

    def __post_init__(self) -> None:
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {self.obs_type!r}")
        if self.camera_size is not None:
            w, h = self.camera_size
            if min(w, h) < 36:
                raise ValueError(
                    f"camera_size must be >= 36 x 36 px for SB3's NatureCNN, got {self.camera_size}"
                )
            object.__setattr__(self, "camera_size", (int(w), int(h)))

    def make(self, path: Any = "paper", **kwargs: Any) -> gym.Env:
        """``gymnasium.make("VisualPathFollow-v0", ...)`` with these settings; ``kwargs``
        go to the env (``path_options``, ``randomization``, ``reward``, ...)."""
        import vpf_gym  # noqa: F401  (registers the env)

        camera = None
        if self.camera_size is not None:
            camera = {"width": self.camera_size[0], "height": self.camera_size[1]}
        return gym.make(
            "VisualPathFollow-v0",
            obs_type=self.obs_type,
            speed=self.speed,
            path=path,
            camera=camera,
            **kwargs,
        )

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
    """SB3 constructor arguments used by :func:`train` unless overridden.

    PPO on features: 4 envs x 512 steps per update, a 64-64 MLP and a narrower initial
    action noise (std 0.6 of the [-1, 1] range) than SB3's 1.0, which mostly hits the
    clip. SAC: 128-128 MLP, one gradient step per env step. PPO on images: NatureCNN,
    fewer epochs and shorter rollouts to fit a CPU budget.
    """
    if algo == "ppo" and obs_type == "features":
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
    if algo == "sac" and obs_type == "features":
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
    if algo == "sac":
        return {
            "buffer_size": 20_000,
            "learning_starts": 1_000,
            "batch_size": 64,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "train_freq": 1,
            "gradient_steps": 1,
        }
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run. ``steps`` counts env steps over all parallel envs."""

    algo: str = "ppo"
    obs_type: str = "features"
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
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {self.obs_type!r}")
        for name in ("steps", "checkpoint_every", "eval_every", "threads", "resample_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.n_envs is not None and self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1 or None, got {self.n_envs}")

    @property
    def name(self) -> str:
        """File stem of the run's outputs, e.g. ``ppo_features`` or ``ppo_features_smooth``."""
        return f"{self.algo}_{self.obs_type}" + (f"_{self.tag}" if self.tag else "")

    @property
    def env_spec(self) -> EnvSpec:
        return EnvSpec(self.obs_type, self.speed, self.camera_size)


@dataclasses.dataclass
class TrainResult:
    """Where a run wrote its outputs, and its wall time [s] (without paper-path evals)."""

    model_path: str
    episodes_csv: str
    evals_csv: str
    train_time: float  # [s]
    steps: int


class _EpisodeLog:
    """SB3 step callback (through ``ConvertCallback``): one row per finished episode.

    Reads the ``episode`` entry that ``Monitor`` adds to ``info`` at episode end.
    """

    FIELDS = ("timesteps", "wall_time", "return", "length", "success")

    def __init__(self, clock: _Clock) -> None:
        self.clock = clock
        self.rows: list[dict[str, float]] = []

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        model = locals_["self"]
        for info in locals_.get("infos", ()):
            ep = info.get("episode")
            if ep is not None:
                self.rows.append(
                    {
                        "timesteps": model.num_timesteps,
                        "wall_time": self.clock.elapsed(),
                        "return": float(ep["r"]),
                        "length": int(ep["l"]),
                        "success": float(bool(ep.get("is_success", False))),
                    }
                )
        return True


class _Clock:
    """Training wall clock [s] that can be paused (during evaluations)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.paused = 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.paused


class _PaperEval:
    """Every ``every`` env steps, one deterministic episode on the paper path."""

    FIELDS = (
        "timesteps",
        "wall_time",
        "completed",
        "progress",
        "Z_IAE",
        "theta_IAE",
        "omega_TV",
        "steps",
    )

    def __init__(self, env: gym.Env, every: int, clock: _Clock) -> None:
        self.env, self.every, self.clock = env, every, clock
        self.next_at = every
        self.rows: list[dict[str, float]] = []

    def evaluate(self, model: Any) -> None:
        from vpf_gym.evaluation import run_episode
        from vpf_gym.metrics import episode_metrics

        t0 = time.perf_counter()
        m = episode_metrics(run_episode(self.env, model, seed=0))
        row = {"timesteps": model.num_timesteps, "wall_time": self.clock.elapsed()}
        row.update({k: m[k] for k in self.FIELDS[2:]})
        self.rows.append(row)
        self.clock.paused += time.perf_counter() - t0
        logger.info("paper eval at %d steps: %s", model.num_timesteps, row)

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        model = locals_["self"]
        if model.num_timesteps >= self.next_at:
            self.next_at += self.every
            self.evaluate(model)
        return True


class _ProgressBar:
    """A tqdm bar over env steps (SB3's own bar also needs ``rich``)."""

    def __init__(self, total: int, desc: str) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="step", smoothing=0.05)
        self.last = 0

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> bool:
        n = locals_["self"].num_timesteps
        self.bar.update(n - self.last)
        self.last = n
        return True


def _write_csv(filename: str, fields: tuple[str, ...], rows: list[dict[str, float]]) -> None:
    with open(filename, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)


class RandomPathEnv(gym.Env):
    """Random paths like ``path="random"``, each one kept for ``resample_steps`` env steps.

    ``VisualPathFollow-v0`` with ``path="random"`` draws a path *and rasterises its
    floor* at every reset (~0.1 s, 10 MB); early in training, when episodes last a few
    steps, that dominates the run time. This env draws a path from the same generator
    (:func:`vpf_gym.paths.make_path` with ``path_options``) and keeps it, in an inner env
    built with that fixed path, until ``resample_steps`` env steps were spent on it;
    then the next reset draws a new one. All randomness comes from the reset seed.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        spec: EnvSpec,
        path_options: Mapping[str, Any] | None = None,
        resample_steps: int = 1_000,
        **env_kwargs: Any,
    ) -> None:
        import numpy as np

        if resample_steps < 1:
            raise ValueError(f"resample_steps must be >= 1, got {resample_steps}")
        self.env_spec = spec
        self.path_options = dict(path_options or {})
        self.resample_steps = int(resample_steps)
        self.env_kwargs = env_kwargs
        self._rng = np.random.default_rng()
        self._inner: gym.Env | None = None
        self._steps_on_path = 0
        probe = spec.make("line", **env_kwargs)
        self.observation_space, self.action_space = probe.observation_space, probe.action_space
        probe.close()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        import numpy as np

        from vpf_gym.paths import make_path

        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self._inner is None or self._steps_on_path >= self.resample_steps:
            if self._inner is not None:
                self._inner.close()
            path = make_path("random", self._rng, self.path_options)
            self._inner = self.env_spec.make(path, **self.env_kwargs)
            self._steps_on_path = 0
        return self._inner.reset(seed=int(self._rng.integers(2**31)), options=options)

    def step(self, action: Any):
        assert self._inner is not None, "call reset() before step()"
        self._steps_on_path += 1
        return self._inner.step(action)

    def close(self) -> None:
        if self._inner is not None:
            self._inner.close()
            self._inner = None


def make_vec_env(cfg: TrainConfig) -> Any:
    """The training VecEnv: ``n_envs`` monitored :class:`RandomPathEnv`, seeded
    ``seed, seed + 1, ...`` (SB3's ``make_vec_env``), ``is_success`` in the episode log."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    spec = cfg.env_spec
    n_envs = cfg.n_envs or (4 if cfg.algo == "ppo" else 1)
    return sb3_make_vec_env(
        lambda: RandomPathEnv(
            spec,
            cfg.path_options,
            cfg.resample_steps,
            randomization=dict(cfg.randomization),
            reward=dict(cfg.reward),
        ),
        n_envs=n_envs,
        seed=cfg.seed,
        monitor_kwargs={"info_keywords": ("is_success",)},
    )


def train(cfg: TrainConfig) -> TrainResult:
    """Train ``cfg.algo`` on random paths; write ``<out>/<name>.zip``, ``.json``,
    ``_episodes.csv``, ``_paper_evals.csv`` and ``checkpoints/``. Seeded by ``cfg.seed``."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import (
        CallbackList,
        CheckpointCallback,
        ConvertCallback,
    )

    torch.set_num_threads(cfg.threads)
    os.makedirs(cfg.out, exist_ok=True)
    venv = make_vec_env(cfg)
    params = {**default_hyperparams(cfg.algo, cfg.obs_type), **dict(cfg.hyperparams)}
    policy = "MlpPolicy" if cfg.obs_type == "features" else "CnnPolicy"
    algo_cls = {"ppo": PPO, "sac": SAC}[cfg.algo]
    model = algo_cls(policy, venv, seed=cfg.seed, verbose=0, device="cpu", **params)

    clock = _Clock()
    episodes = _EpisodeLog(clock)
    paper_env = cfg.env_spec.make("paper")
    evals = _PaperEval(paper_env, cfg.eval_every, clock)
    callbacks = [
        ConvertCallback(episodes),
        ConvertCallback(evals),
        CheckpointCallback(
            save_freq=max(cfg.checkpoint_every // venv.num_envs, 1),
            save_path=os.path.join(cfg.out, "checkpoints"),
            name_prefix=cfg.name,
        ),
    ]
    bar = _ProgressBar(steps_to_train(cfg)[0], cfg.name) if cfg.progress_bar else None
    if bar is not None:
        callbacks.append(ConvertCallback(bar))
    clock.start = time.perf_counter()
    try:
        model.learn(total_timesteps=cfg.steps, callback=CallbackList(callbacks))
    finally:
        if bar is not None:
            bar.bar.close()
    train_time = clock.elapsed()
    if not evals.rows or evals.rows[-1]["timesteps"] != model.num_timesteps:
        evals.evaluate(model)  # the final policy's point on the curve

    stem = os.path.join(cfg.out, cfg.name)
    model.save(stem + ".zip")
    meta = {
        "algo": cfg.algo,
        "env": cfg.env_spec.to_dict(),
        "seed": cfg.seed,
        "steps": int(model.num_timesteps),
        "n_envs": venv.num_envs,
        "train_time_s": round(train_time, 1),
        "torch_threads": cfg.threads,
        "path_options": dict(cfg.path_options),
        "resample_steps": cfg.resample_steps,
        "randomization": dict(cfg.randomization),
        "reward": {**TRAIN_REWARD, **dict(cfg.reward)},
        "hyperparams": _jsonable(params),
    }
    with open(stem + ".json", "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2)
    _write_csv(stem + "_episodes.csv", _EpisodeLog.FIELDS, episodes.rows)
    _write_csv(stem + "_paper_evals.csv", _PaperEval.FIELDS, evals.rows)
    venv.close()
    paper_env.close()
    return TrainResult(
        stem + ".zip",
        stem + "_episodes.csv",
        stem + "_paper_evals.csv",
        train_time,
        int(model.num_timesteps),
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return repr(value)


SB3_EXTRA = 'pip install "vpf_gym[rl]"'  # what installs Stable-Baselines3 and torch


def require_sb3(purpose: str) -> None:
    """Raise :class:`gymnasium.error.DependencyNotInstalled` naming the ``rl`` extra
    unless Stable-Baselines3 and torch import; ``purpose`` says what needed them."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        raise gym.error.DependencyNotInstalled(
            f"{purpose} needs Stable-Baselines3 and torch ({exc}); {SB3_EXTRA}"
        ) from exc


def read_policy_meta(
    model_path: str | os.PathLike[str], algo: str | None = None
) -> tuple[str, EnvSpec, dict[str, Any]]:
    """The JSON sidecar of a saved policy, without loading it (no torch needed).

    ``model_path`` is ``<name>.zip`` (or ``<name>``); the sidecar is ``<name>.json``,
    written by :func:`train`, with at least ``{"algo": "ppo", "env": {"obs_type":
    "features", "speed": 0.1, "camera_size": null}}``. ``algo``, when given (as in
    ``ppo:<name>.zip``), must agree with the sidecar's. Returns (the ``.zip`` file, the
    :class:`EnvSpec` it was trained with, the whole sidecar). A missing file raises
    ``FileNotFoundError`` naming it; a sidecar that disagrees or does not parse raises
    ``ValueError`` naming the sidecar.
    """
    model_path = os.fspath(model_path)
    stem = model_path[:-4] if model_path.endswith(".zip") else model_path
    zip_file, meta_file = stem + ".zip", stem + ".json"
    if not os.path.exists(zip_file):
        raise FileNotFoundError(f"no Stable-Baselines3 model {zip_file}")
    if not os.path.exists(meta_file):
        raise FileNotFoundError(
            f"{zip_file} has no {meta_file} (written by vpf_gym.rl.train) naming the env "
            'settings it was trained with, e.g. {"algo": "ppo", "env": {"obs_type": '
            '"features", "speed": 0.1, "camera_size": null}}'
        )
    try:
        with open(meta_file, encoding="utf-8") as f:
            meta = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_file} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_file} must hold a JSON object, got {type(meta).__name__}")
    saved = meta.get("algo")
    if saved not in ALGOS:
        raise ValueError(f"{meta_file}: algo must be one of {ALGOS}, got {saved!r}")
    if algo is not None and algo != saved:
        raise ValueError(
            f"{zip_file} is a {saved.upper()} policy (algo {saved!r} in {meta_file}), "
            f"not {algo.upper()}: load it as {saved}:{model_path}"
        )
    try:
        spec = EnvSpec.from_dict(meta["env"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{meta_file}: bad 'env' entry {meta.get('env')!r}: {exc}") from None
    return zip_file, spec, meta


def load_policy(
    model_path: str | os.PathLike[str], algo: str | None = None, **load_kwargs: Any
) -> tuple[Any, EnvSpec, dict[str, Any]]:
    """Load ``<name>.zip`` and its ``<name>.json``: (SB3 model, EnvSpec, metadata).

    The one loader of saved policies (``vpf-gym run --agent ppo:<name>.zip``,
    :func:`vpf_gym.evaluation.make_agent`, the benchmarks): the algorithm and the env
    settings come from the sidecar (:func:`read_policy_meta`, which also checks an
    ``algo`` given by the caller). The model is loaded on the CPU (``load_kwargs`` go to
    SB3's ``load``); its ``predict`` is what ``run_episode`` calls. Without the ``rl``
    extra this raises ``DependencyNotInstalled`` saying how to install it.
    """
    zip_file, spec, meta = read_policy_meta(model_path, algo)
    require_sb3(f"loading the policy {zip_file}")
    from stable_baselines3 import PPO, SAC

    load_kwargs.setdefault("device", "cpu")
    algos: dict[str, type[PPO] | type[SAC]] = {"ppo": PPO, "sac": SAC}
    model = algos[meta["algo"]].load(zip_file, **load_kwargs)
    return model, spec, meta


def first_reach(
    rows: list[Mapping[str, float]], key: str, target: float
) -> Mapping[str, float] | None:
    """First row whose ``key`` is >= ``target`` (e.g. the first paper-path evaluation
    that completes), or None. Used for "wall time to reach FC's completion rate"."""
    for row in rows:
        value = float(row[key])
        if not math.isnan(value) and value >= target - 1e-9:
            return row
    return None


# ---------------------------------------------------------------------------- CLI
def steps_to_train(cfg: TrainConfig) -> tuple[int, int]:
    """(env steps :func:`train` will run, env steps per rollout) for ``cfg``.

    SB3 collects whole rollouts: PPO ``n_steps`` x ``n_envs`` env steps, SAC
    ``train_freq`` x ``n_envs``, so ``cfg.steps`` is rounded up to a whole number of them
    (PPO on features: 4 envs x 512 = 2048).
    """
    params = {**default_hyperparams(cfg.algo, cfg.obs_type), **dict(cfg.hyperparams)}
    n_envs = cfg.n_envs or (4 if cfg.algo == "ppo" else 1)  # as make_vec_env
    if cfg.algo == "ppo":
        per_rollout = int(params.get("n_steps", 2048)) * n_envs
    else:
        freq = params.get("train_freq", 1)
        if not isinstance(freq, int):  # (n, "step") or (n, "episode"): no fixed size
            freq = freq[0] if freq[1] == "step" else 1
        per_rollout = int(freq) * n_envs
    return -(-int(cfg.steps) // per_rollout) * per_rollout, per_rollout


def _train_cmd(args: argparse.Namespace) -> int:
    size = tuple(args.camera_size) if args.camera_size else None
    cfg = TrainConfig(
        algo=args.algo,
        obs_type=args.obs,
        steps=args.steps,
        seed=args.seed,
        out=args.out,
        camera_size=size,
        threads=args.threads,
    )
    cfg.env_spec  # noqa: B018  (validates the camera size before torch is imported)
    require_sb3("vpf-gym train")
    total, per_rollout = steps_to_train(cfg)
    if total != cfg.steps:
        print(
            f"--steps {cfg.steps}: rounded up to {total} steps, a whole number of "
            f"rollouts of {per_rollout}"
        )
        cfg = dataclasses.replace(cfg, steps=total)
    result = train(cfg)
    print(f"{cfg.name}: {result.steps} steps in {result.train_time:.0f} s -> {result.model_path}")
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def register_cli(subparsers: Any) -> None:
    """Add ``vpf-gym train`` (SB3 PPO/SAC on random paths, see :func:`train`)."""
    p = subparsers.add_parser(
        "train",
        help="train an SB3 policy (PPO/SAC) on random paths",
        description="Train a Stable-Baselines3 policy on VisualPathFollow-v0 random paths. "
        "benchmarks/train_rl.py runs the same training and also evaluates.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", default="ppo", choices=ALGOS, help="SB3 algorithm")
    p.add_argument(
        "--obs",
        default="features",
        choices=OBS_TYPES,
        help="features (MlpPolicy) or camera image (CnnPolicy)",
    )
    p.add_argument(
        "--steps",
        type=_positive_int,
        default=200_000,
        help="env steps over all envs, rounded up to whole rollouts (PPO on features: "
        "4 envs x 512 steps = 2048)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the model and the envs")
    p.add_argument("--out", default="runs/rl", help="output folder")
    p.add_argument(
        "--camera-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="image size [px] for image observations; None: 128 x 96",
    )
    p.add_argument("--threads", type=_positive_int, default=1, help="torch CPU threads")
    p.set_defaults(func=_train_cmd)
