"""Saved policies: the JSON sidecar beside each SB3 ``.zip``, and the one loader.

A trained policy is two files with the same stem: ``<name>.zip`` from SB3's
``model.save`` and ``<name>.json``, the :class:`~vpf_gym.rl.config.EnvSpec` it was
trained with (observation type, camera size, speed) plus training statistics, written by
:func:`vpf_gym.rl.train`. :func:`read_policy_meta` reads the sidecar without torch;
:func:`load_policy` also loads the model. Every caller that loads a saved policy (the
CLI, :func:`vpf_gym.agents.registry.make_agent`, the benchmarks) goes through them.

*Shipped* policies travel with the package (package data in ``vpf_gym/data/policies``,
exported by ``benchmarks/export_agents.py`` from the leaderboard's best): inference
only, SB3's ``policy.save`` of the network that acts (PPO's actor-critic policy, SAC's
actor), no optimizer state and no replay buffer, as ``<stem>.pt`` with the training
sidecar ``<stem>.json``. They load by name: ``ppo:features_best`` (or the stem
``ppo_features_best``) finds ``vpf_gym/data/policies/ppo_features_best.pt``; a name
that is an existing file or has a directory part is a path, as before.
"""

from __future__ import annotations

import json
import os
from typing import Any

import gymnasium as gym

from vpf_gym.rl.config import ALGOS, EnvSpec

SB3_EXTRA = 'pip install "vpf_gym[rl]"'  # what installs Stable-Baselines3 and torch
SHIPPED_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "policies")
# The SB3 classes a shipped policy may be (its sidecar's "policy_class"): nothing else
# is imported by name from a file.
POLICY_CLASSES = (
    "stable_baselines3.common.policies.ActorCriticPolicy",
    "stable_baselines3.common.policies.ActorCriticCnnPolicy",
    "stable_baselines3.sac.policies.Actor",
)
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


def shipped_policies() -> dict[str, str]:
    """The policies shipped with the package: {stem: ``.pt`` file}, e.g.
    ``{"ppo_features_best": ".../vpf_gym/data/policies/ppo_features_best.pt"}``."""
    if not os.path.isdir(SHIPPED_DIR):
        return {}
    return {
        name[:-3]: os.path.join(SHIPPED_DIR, name)
        for name in sorted(os.listdir(SHIPPED_DIR))
        if name.endswith(".pt")
    }


def shipped_policy(name: str, algo: str | None = None) -> str | None:
    """The ``.pt`` file of the shipped policy ``name`` (``features_best`` with ``algo``
    ``"ppo"``, or the stem ``ppo_features_best``), or None when there is none or when
    ``name`` is a path (it exists, has a directory part or ends in ``.zip``/``.pt``)."""
    if os.path.exists(name) or os.path.dirname(name) or name.endswith((".zip", ".pt")):
        return None
    shipped = shipped_policies()
    for stem in ([f"{algo}_{name}"] if algo else []) + [name]:
        if stem in shipped:
            return shipped[stem]
    return None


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
    model_path = shipped_policy(model_path, algo) or model_path
    suffix = ".pt" if model_path.endswith(".pt") else ".zip"
    stem = model_path[: -len(suffix)] if model_path.endswith(suffix) else model_path
    zip_file, meta_file = stem + suffix, stem + ".json"
    if not os.path.exists(zip_file):
        if os.path.dirname(model_path) or model_path.endswith((".zip", ".pt")):
            raise FileNotFoundError(f"no Stable-Baselines3 model {zip_file}")
        names = ", ".join(shipped_names()) or "none"  # a name, not a path: say which exist
        raise FileNotFoundError(
            f"no Stable-Baselines3 model {zip_file} and no shipped policy {model_path!r} "
            f"(shipped: {names})"
        )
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
    if zip_file.endswith(".pt"):  # a shipped, inference-only policy
        return _policy_class(meta, zip_file).load(zip_file, **load_kwargs), spec, meta
    algos: dict[str, type[PPO] | type[SAC]] = {"ppo": PPO, "sac": SAC}
    model = algos[meta["algo"]].load(zip_file, **load_kwargs)
    return model, spec, meta


def shipped_names() -> list[str]:
    """The shipped policies as ``--agent`` names: ``ppo:features_best``, ..."""
    names = []
    for stem in shipped_policies():
        algo, _, rest = stem.partition("_")
        names.append(f"{algo}:{rest}" if algo in ALGOS and rest else stem)
    return names


def _policy_class(meta: dict[str, Any], pt_file: str) -> Any:
    """The SB3 class named by a shipped policy's sidecar (one of :data:`POLICY_CLASSES`)."""
    import importlib

    name = meta.get("policy_class")
    if name not in POLICY_CLASSES:
        raise ValueError(
            f"{pt_file}: policy_class must be one of {POLICY_CLASSES} (its JSON sidecar), "
            f"got {name!r}"
        )
    module, _, cls = name.rpartition(".")
    return getattr(importlib.import_module(module), cls)
