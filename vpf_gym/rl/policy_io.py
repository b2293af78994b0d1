"""Saved policies: the JSON sidecar beside each SB3 ``.zip``, and the one loader.

A trained policy is two files with the same stem: ``<name>.zip`` from SB3's
``model.save`` and ``<name>.json``, the :class:`~vpf_gym.rl.config.EnvSpec` it was
trained with (observation type, camera size, speed) plus training statistics, written by
:func:`vpf_gym.rl.train`. :func:`read_policy_meta` reads the sidecar without torch;
:func:`load_policy` also loads the model. Every caller that loads a saved policy (the
CLI, :func:`vpf_gym.agents.registry.make_agent`, the benchmarks) goes through them.
"""

from __future__ import annotations

import json
import os
from typing import Any

import gymnasium as gym

from vpf_gym.rl.config import ALGOS, EnvSpec

SB3_EXTRA = 'pip install "vpf_gym[rl]"'  # what installs Stable-Baselines3 and torch
_SIDECAR_EXAMPLE = (
    '{"algo": "ppo", "env": {"obs_type": "state", "speed": 0.1, "camera_size": null}}'
)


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
    written by :func:`vpf_gym.rl.train`, with at least ``{"algo": "ppo", "env":
    {"obs_type": "state", "speed": 0.1, "camera_size": null}}``. ``algo``, when given (as
    in ``ppo:<name>.zip``), must agree with the sidecar's. Returns (the ``.zip`` file, the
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
            f"settings it was trained with, e.g. {_SIDECAR_EXAMPLE}"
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
    :func:`vpf_gym.agents.registry.make_agent`, the benchmarks): the algorithm and the env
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
