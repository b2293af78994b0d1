"""The distilled policy: a small MLP (NumPy, compiled per frame), and its weights file.

:class:`MLPPolicy` is the net with its input clipping and standardisation:
``omega = out_scale * (W_L h_(L-1) + b_L)``, ``h_i = tanh(W_i h_(i-1) + b_i)``,
``h_0 = (clip(x, x_low, x_high) - x_mean) / x_std``; :meth:`MLPPolicy.save` / :meth:`MLPPolicy.load`
write and read it as an ``.npz`` file of plain arrays (no pickles). A missing or
malformed file raises :class:`WeightsError` naming it. Its inputs are named (one of
:data:`INPUTS` each), so the agent (:mod:`vpf_gym.agents.distilled.agent`) builds them by name.
Nothing here imports torch (training does: :mod:`vpf_gym.agents.distilled.training`).
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vpf_gym.compiled import compiled

# The shipped weights, package data vpf_gym/data/distilled_fc.npz (written by
# benchmarks/distill_fc.py), so an installed package has them too.
DEFAULT_WEIGHTS = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
    "data",
    "distilled_fc.npz",
)
# What the policy may read: the frame's features [m, rad, 1/m], the agent's speed v
# [m/s] and its previous command [rad/s].
INPUTS: tuple[str, ...] = ("Z", "theta_r", "curvature", "speed", "prev_omega")
ACTIVATIONS: tuple[str, ...] = ("tanh",)


class WeightsError(ValueError):
    """A weights file that is missing, unreadable or not a valid :class:`MLPPolicy`."""


class MLPPolicy:
    """A fully connected net: ``tanh`` hidden layers and a linear scalar output.

    ``weights[i]`` has shape (n_out, n_in) (torch's ``nn.Linear.weight`` layout),
    ``biases[i]`` shape (n_out,); the last layer has one output. ``inputs`` names the
    input features (see the module docstring), ``x_low``/``x_high`` clip and
    ``x_mean``/``x_std`` standardise them, ``out_scale`` [rad/s] scales the output.
    """

    def __init__(
        self,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        inputs: tuple[str, ...],
        x_mean: np.ndarray,
        x_std: np.ndarray,
        x_low: np.ndarray,
        x_high: np.ndarray,
        out_scale: float,
        activation: str = "tanh",
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        unknown = [n for n in inputs if n not in INPUTS]
        if unknown or not inputs:
            raise ValueError(f"inputs must be a non-empty subset of {INPUTS}, got {inputs!r}")
        if len(weights) != len(biases) or not weights:
            raise ValueError("need as many bias vectors as weight matrices, at least one")
        n = len(inputs)
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            if w.ndim != 2 or w.shape[1] != n or b.shape != (w.shape[0],):
                raise ValueError(
                    f"layer {i}: weight {w.shape} / bias {b.shape} do not take {n} inputs"
                )
            n = w.shape[0]
        if n != 1:
            raise ValueError(f"the last layer must have one output, has {n}")
        d = len(inputs)
        for name, a in (("x_mean", x_mean), ("x_std", x_std), ("x_low", x_low), ("x_high", x_high)):
            if np.shape(a) != (d,):
                raise ValueError(f"{name} must have shape ({d},), got {np.shape(a)}")
        arrays = [*weights, *biases, x_mean, x_std, x_low, x_high, np.array([out_scale])]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ValueError("weights, biases and scalings must be finite")
        if np.any(np.asarray(x_std) <= 0) or np.any(np.asarray(x_low) > np.asarray(x_high)):
            raise ValueError("x_std must be > 0 and x_low <= x_high")
        self.weights = [np.ascontiguousarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float64) for b in biases]
        self.inputs = tuple(inputs)
        self.x_mean = np.asarray(x_mean, dtype=np.float64)
        self.x_std = np.asarray(x_std, dtype=np.float64)
        self.x_low = np.asarray(x_low, dtype=np.float64)
        self.x_high = np.asarray(x_high, dtype=np.float64)
        self.out_scale = float(out_scale)
        self.activation = activation
        # The per-frame path (__call__): the standardisation folded into the first layer,
        # the output scale into the last, each bias as a last weight column acting on a
        # constant 1, in one compiled call (NumPy calls cost ~1 us each at this size).
        w0 = self.weights[0] / self.x_std
        ws = [w0, *self.weights[1:]]
        bs = [self.biases[0] - w0 @ self.x_mean, *self.biases[1:]]
        ws[-1], bs[-1] = ws[-1] * self.out_scale, bs[-1] * self.out_scale
        aug = [np.hstack([w, b[:, None]]) for w, b in zip(ws, bs, strict=True)]
        self._hidden_layers = tuple(aug[:-1])
        self._last = np.ascontiguousarray(aug[-1][0])

    @property
    def hidden(self) -> tuple[int, ...]:
        """Widths of the hidden layers."""
        return tuple(w.shape[0] for w in self.weights[:-1])

    def forward(self, x: np.ndarray) -> np.ndarray:
        """omega [rad/s] for a batch ``x`` of shape (n, len(inputs)) (raw, unclipped).

        The reference computation, layer by layer as the module docstring says.
        """
        h = np.clip(np.asarray(x, dtype=np.float64), self.x_low, self.x_high) - self.x_mean
        h = h / self.x_std
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = np.tanh(h @ w.T + b)
        return (h @ self.weights[-1].T + self.biases[-1])[:, 0] * self.out_scale

    def __call__(self, x: Sequence[float]) -> float:
        """omega [rad/s] for one input vector (the agent's per-frame call).

        The same function as :meth:`forward` (to rounding), compiled.
        """
        return _forward(
            tuple(map(float, x)), self.x_low, self.x_high, self._hidden_layers, self._last
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays :meth:`save` writes (and :meth:`load` reads)."""
        out: dict[str, np.ndarray] = {
            "inputs": np.array(self.inputs),
            "activation": np.array(self.activation),
            "x_mean": self.x_mean,
            "x_std": self.x_std,
            "x_low": self.x_low,
            "x_high": self.x_high,
            "out_scale": np.array(self.out_scale),
            "n_layers": np.array(len(self.weights)),
        }
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"W{i}"], out[f"b{i}"] = w, b
        return out

    def save(self, path: str) -> None:
        """Write the policy to ``path`` (``.npz``)."""
        np.savez(path, **self.arrays())  # type: ignore[arg-type]

    @classmethod
    def from_arrays(cls, data: Mapping[str, Any]) -> MLPPolicy:
        n = int(data["n_layers"])
        return cls(
            weights=[np.asarray(data[f"W{i}"]) for i in range(n)],
            biases=[np.asarray(data[f"b{i}"]) for i in range(n)],
            inputs=tuple(str(s) for s in np.asarray(data["inputs"]).reshape(-1)),
            x_mean=np.asarray(data["x_mean"]),
            x_std=np.asarray(data["x_std"]),
            x_low=np.asarray(data["x_low"]),
            x_high=np.asarray(data["x_high"]),
            out_scale=float(data["out_scale"]),
            activation=str(data["activation"]),
        )

    @classmethod
    def load(cls, path: str) -> MLPPolicy:
        """Read a policy written by :meth:`save`; :class:`WeightsError` names a bad file."""
        if not os.path.isfile(path):
            raise WeightsError(
                f"distilled FC weights not found: {path} (train them with "
                "`python benchmarks/distill_fc.py`, or pass weights=<file.npz>)"
            )
        try:
            with np.load(path, allow_pickle=False) as data:
                return cls.from_arrays(data)
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
            raise WeightsError(f"{path} is not a valid distilled FC weights file: {exc}") from exc


@compiled
def _forward(
    x: tuple[float, ...],
    low: np.ndarray,
    high: np.ndarray,
    hidden: tuple[np.ndarray, ...],
    last: np.ndarray,
) -> float:
    """The net on one input: clip, then each augmented layer [W | b] on [h, 1]."""
    n = len(x)
    v = np.empty(n + 1)
    for i in range(n):
        v[i] = min(max(x[i], low[i]), high[i])
    v[n] = 1.0
    for w in hidden:
        h = np.empty(w.shape[0] + 1)
        for r in range(w.shape[0]):
            s = 0.0
            for c in range(w.shape[1]):
                s += w[r, c] * v[c]
            h[r] = np.tanh(s)
        h[-1] = 1.0
        v = h
    s = 0.0
    for c in range(last.size):
        s += last[c] * v[c]
    return s
