"""The agents by name: ``make_agent("fc", env)``, ``make_agent("ppo:models/x.zip", env)``.

The registry holds string entry points (``"module:Class"``, Gymnasium's habit for envs),
imported only when an agent is built: naming an agent imports neither CasADi nor
Stable-Baselines3, and the registry depends on no agent's module. Each entry's class
is built with its ``from_env(env, **kwargs)``; saved Stable-Baselines3 policies are
loaded by :func:`vpf_gym.rl.load_policy` from a ``.zip`` and its JSON sidecar.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

from vpf_gym.config import CameraConfig

# name -> (entry point, keyword defaults of from_env)
AGENTS: dict[str, tuple[str, dict[str, Any]]] = {
    "nc": ("vpf_gym.mpc_agents.agent:NominalNMPC", {"reference": "zero"}),
    "sc": ("vpf_gym.mpc_agents.agent:StableNMPC", {"reference": "zero"}),
    "fc": ("vpf_gym.mpc_agents.agent:FeasibleNMPC", {"reference": "zero"}),
    # The same with the stage cost regulating theta_r to the curve's equilibrium.
    "nc_eq": ("vpf_gym.mpc_agents.agent:NominalNMPC", {"reference": "equilibrium"}),
    "sc_eq": ("vpf_gym.mpc_agents.agent:StableNMPC", {"reference": "equilibrium"}),
    "fc_eq": ("vpf_gym.mpc_agents.agent:FeasibleNMPC", {"reference": "equilibrium"}),
    "pid": ("vpf_gym.agents.baselines:PIDController", {}),
    "pure_pursuit": ("vpf_gym.agents.baselines:PurePursuit", {}),
    # FC distilled into a small MLP (vpf_gym/data/distilled_fc.npz; benchmarks/distill_fc.py).
    "distilled_fc": ("vpf_gym.agents.distilled:DistilledFC", {}),
}
POLICY_LOADER = "vpf_gym.rl:load_policy"
POLICY_META = "vpf_gym.rl:read_policy_meta"
SHIPPED_POLICIES = "vpf_gym.rl.policy_io:shipped_policies"


def entry_point(target: str) -> Any:
    """The object a ``"module:attr"`` entry point names (imported now)."""
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


SB3_ALGOS = ("ppo", "sac")  # what vpf_gym.rl trains and loads


def parse_policy_name(name: str) -> tuple[str | None, str] | None:
    """``(algo, model file)`` if ``name`` names a saved SB3 policy, else None.

    ``ppo:models/ppo_features.zip`` gives ``("ppo", "models/ppo_features.zip")``; a bare
    ``models/ppo_features.zip`` gives ``(None, ...)`` (the algorithm is then read from
    the policy's JSON sidecar). A shipped policy by name, ``ppo:features_best`` or its
    stem ``ppo_features_best``, gives ``("ppo", "features_best")`` or ``(None,
    "ppo_features_best")`` (:func:`vpf_gym.rl.policy_io.shipped_policy` finds the
    file). An unknown algorithm raises ``ValueError``.
    """
    algo, sep, model_path = name.partition(":")
    if not sep:
        if name.endswith(".zip"):
            return None, name
        shipped = entry_point(SHIPPED_POLICIES)()
        return (None, name) if name not in AGENTS and name in shipped else None
    if algo in SB3_ALGOS and not model_path:
        raise ValueError(f"{name!r} names no model file; expected {algo}:<model.zip>")
    if algo not in SB3_ALGOS:
        raise ValueError(
            f"unknown SB3 algorithm {algo!r} in {name!r}; expected <algo>:<model.zip> with "
            f"algo one of {', '.join(SB3_ALGOS)}"
        )
    return algo, model_path


def policy_spec(name: str) -> Any:
    """The :class:`vpf_gym.rl.EnvSpec` a named SB3 policy was trained with (observation
    type, camera size, speed), read from its JSON sidecar without loading the model;
    None for the project's own agents. Missing files and an ``algo:`` prefix that
    disagrees with the sidecar raise errors naming the files."""
    parsed = parse_policy_name(name)
    if parsed is None:
        return None
    return entry_point(POLICY_META)(parsed[1], parsed[0])[1]


def _check_policy_env(model_file: str, spec: Any, model: Any, env: gym.Env) -> None:
    """Raise ``ValueError`` when ``env`` does not give the policy what it was trained on.

    The observation type must be the sidecar's: ``state`` (ground truth) and ``features``
    (the vision estimate) share a layout but not a meaning, so a ``state`` policy runs on
    a ``state`` env only. Image policies also need the camera size they were trained on.
    """
    task = env.get_wrapper_attr("task_spec")
    if task.obs_type != spec.obs_type:
        raise ValueError(
            f"{model_file} was trained on obs_type {spec.obs_type!r} (its JSON sidecar), "
            f"this env has obs_type {task.obs_type!r}"
        )
    camera = task.camera
    if spec.is_image:  # a vector policy's input does not depend on the image size
        default = CameraConfig()
        want = spec.camera_size or (default.width, default.height)
        if (camera.width, camera.height) != tuple(want):
            raise ValueError(
                f"{model_file} was trained on {want[0]} x {want[1]} px images (its JSON "
                f"sidecar), this env's camera is {camera.width} x {camera.height} px"
            )
    want_action = getattr(model.action_space, "shape", None)
    if want_action != env.action_space.shape:
        raise ValueError(
            f"{model_file} acts in a space of shape {want_action}, this env's action space "
            f"is {env.action_space}"
        )


def make_agent(name: str, env: gym.Env, **kwargs: Any) -> Any:
    """Build an agent for ``env`` by name.

    ``nc``, ``sc``, ``fc`` (the paper's NMPC), ``nc_eq``, ``sc_eq``, ``fc_eq`` (the same
    regulating theta_r to the curve's equilibrium), ``pid``, ``pure_pursuit``,
    ``distilled_fc`` (FC distilled into an MLP, :mod:`vpf_gym.agents.distilled`), or a
    saved Stable-Baselines3 policy: ``<algo>:<file.zip>`` (``ppo:models/ppo.zip``) or
    just ``<file.zip>``, or a policy shipped with the package by name
    (``ppo:features_best``; :func:`vpf_gym.rl.policy_io.shipped_policies`). A policy is
    loaded by :func:`vpf_gym.rl.load_policy` from its ``.zip`` (a shipped one's ``.pt``)
    and JSON sidecar (which names the algorithm and the observation type); an
    env whose observation type, image size or action space differ from the policy's
    raises ``ValueError``, as do unknown names. ``kwargs`` go to the agent's
    constructor (to SB3's ``load`` for a policy).
    """
    parsed = parse_policy_name(name)
    if parsed is not None:
        model, spec, _ = entry_point(POLICY_LOADER)(parsed[1], parsed[0], **kwargs)
        _check_policy_env(parsed[1], spec, model, env)
        return model
    if name not in AGENTS:
        raise ValueError(
            f"unknown agent {name!r}; allowed: {', '.join(AGENTS)} or "
            "<algo>:<model.zip> for a Stable-Baselines3 model"
        )
    target, defaults = AGENTS[name]
    return entry_point(target).from_env(env, **{**defaults, **kwargs})
